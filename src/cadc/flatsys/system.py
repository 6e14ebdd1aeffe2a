"""What a differentially flat system supplies to cadc's layers: the :class:`FlatSystem` protocol.

A system is flat when its state ``x`` and input ``u`` are functions of ``q`` flat outputs
``sigma`` and their derivatives up to some order ``k``:
``x = X(sigma, sigma', ..., sigma^(k))``, ``u = U(sigma, ..., sigma^(k))`` (eqs. 17-18 for the
quadrotor: four outputs, ``k = 4``). The scheme needs five things from it:

1. its flat outputs (names, count ``q``) and the derivative order ``k`` its maps read;
2. the maps from flat outputs to state and input (:meth:`FlatSystem.flat_to_state_input`);
3. its constraints as rows ``sum_j a_j sigma_j^(r)(t) <= b``, linear in one derivative of the
   flat outputs (:class:`FlatRow`), or a documented convex inner approximation of a nonlinear
   limit by such rows (the quadrotor's tilt, set 20; the crane's swing);
4. the linearisation its inner loop is designed on, ``x' = A x + B u + Bd d``, ``y = C x``, and
   which disturbance channels are matched (``Bd`` columns in the range of ``B``: cancelled by the
   input) or mismatched (compensated through the states they reach) (:class:`LinearModel`);
5. its plant for the simulator: ``x' = f(t, x, u, d)`` (:meth:`FlatSystem.dynamics`).

Optionally, for the simulator's compiled engine (``simulate_flat(..., engine="compiled")``), the
plant in compiled form (:class:`CompiledPlant`, a protocol of its own so that a system without it
is still a :class:`FlatSystem`): ``compiled_dynamics``, a numba-jitted twin of ``dynamics`` with
the signature ``f(t, x, u, d, p, out) -> None`` writing ``x'`` into ``out`` (float64, 1-D
C-contiguous arrays; it may not allocate), and ``plant_parameters``, the vector ``p`` it reads.
That engine also evaluates :meth:`FlatSystem.flat_to_state_input` for many instants at once,
``sigma`` (q, k + 1, N) -> (n, N), (m, N), and :meth:`FlatSystem.outputs`, ``x`` (n, N) ->
(q, N): a map written with :class:`~cadc.flatsys.jet.Jet` and numpy operations on the leading
axes does this as written.

The generic planner (:class:`cadc.flatsys.mpc.FlatMpc`), composite controller
(:mod:`cadc.flatsys.control`) and closed loop (:func:`cadc.sim.flatsys.simulate_flat`) take any
object with these members; they import nothing of the quadrotor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError


@dataclass(frozen=True)
class FlatRow:
    """One constraint row ``sum_j coeffs[j] sigma_j^(order)(t) <= bound`` on the flat outputs.

    Attributes
    ----------
    order : int — r, the derivative the row reads (0 position, 2 acceleration, ...)
    coeffs : tuple of float — (q,) ``a_j``, one per flat output [bound's unit / output's unit
        per s^r]
    bound : float — b
    name : str — what the row limits (reports, errors)
    refined : bool — imposed on the refined control polygon of ``sigma^(order)`` (True, tight
        where the row binds) or on its own control points (False: a conservative hull with fewer
        QP rows, for a row that rarely binds, as the quadrotor's thrust rows)
    """

    order: int
    coeffs: tuple[float, ...]
    bound: float
    name: str = ""
    refined: bool = True

    def __post_init__(self) -> None:
        if self.order < 0:
            raise ConfigError(f"FlatRow {self.name!r}: order must be >= 0, got {self.order}")
        if not all(np.isfinite(self.coeffs)) or not np.isfinite(self.bound):
            raise ConfigError(f"FlatRow {self.name!r}: coefficients and bound must be finite")

    def value(self, sigma: FloatArray) -> float:
        """``a . sigma[:, order] - b`` (<= 0 where the row holds).

        Parameters
        ----------
        sigma : (q, >= order + 1) ndarray — flat outputs and derivatives
        """
        return float(np.dot(self.coeffs, np.asarray(sigma)[:, self.order]) - self.bound)


@dataclass(frozen=True, eq=False)
class LinearModel:
    """The linearisation an inner loop is designed on: ``x' = A x + B u + Bd d``, ``y = C x``.

    ``x`` and ``u`` are deviations from the reference pair the flat maps give; ``d`` is the
    lumped disturbance the observer estimates [its unit per s^(order of the row it enters)].

    Attributes
    ----------
    A : (n, n) ndarray
    B : (n, m) ndarray
    Bd : (n, l) ndarray — disturbance input; the observer needs ``Bd`` of full column rank
    C : (p, n) ndarray — tracked outputs (the flat outputs' positions, to first order)
    matched : tuple of int — indices of the columns of ``Bd`` in the range of ``B`` (the input
        cancels them: ``u = -B^+ Bd d``); the others are mismatched (computed by
        :func:`disturbance_split` when left empty)
    """

    A: FloatArray
    B: FloatArray
    Bd: FloatArray
    C: FloatArray
    matched: tuple[int, ...] = field(default=())

    def __post_init__(self) -> None:
        n = np.asarray(self.A).shape[0]
        shapes = {"A": (n, n), "B": (n, None), "Bd": (n, None), "C": (None, n)}
        for name, want in shapes.items():
            M = np.asarray(getattr(self, name), dtype=float)
            if M.ndim != 2 or any(
                w is not None and s != w for s, w in zip(M.shape, want, strict=True)
            ):
                raise ConfigError(f"LinearModel.{name}: expected shape {want}, got {M.shape}")
            object.__setattr__(self, name, M)
        if not self.matched:
            object.__setattr__(self, "matched", disturbance_split(self.B, self.Bd)[0])

    @property
    def mismatched(self) -> tuple[int, ...]:
        """Indices of the columns of ``Bd`` outside the range of ``B``."""
        return tuple(i for i in range(self.Bd.shape[1]) if i not in self.matched)


def disturbance_split(
    B: FloatArray, Bd: FloatArray, tol: float = 1e-9
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The matched and mismatched columns of ``Bd``: column ``i`` is matched when
    ``|| (I - B B^+) Bd[:, i] || <= tol || Bd[:, i] ||`` (it lies in the range of ``B``).

    Parameters
    ----------
    B : (n, m) ndarray
    Bd : (n, l) ndarray
    tol : float — relative tolerance of the range test
    """
    proj = np.eye(B.shape[0]) - B @ np.linalg.pinv(B)
    resid = np.linalg.norm(proj @ Bd, axis=0)
    scale = np.maximum(np.linalg.norm(Bd, axis=0), 1e-300)
    matched = tuple(int(i) for i in np.flatnonzero(resid <= tol * scale))
    return matched, tuple(i for i in range(Bd.shape[1]) if i not in matched)


@runtime_checkable
class FlatSystem(Protocol):
    """A differentially flat system, as the generic planner, controller and simulator use it.

    Attributes
    ----------
    output_names : tuple of str — the q flat outputs, in order
    state_names : tuple of str — the n states, in order
    input_names : tuple of str — the m inputs, in order
    disturbance_names : tuple of str — the l disturbance channels of the plant and of ``Bd``
    flat_order : int — k, the highest derivative of the flat outputs the maps read
    """

    output_names: tuple[str, ...]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    flat_order: int

    def flat_to_state_input(self, sigma: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Flat outputs and derivatives -> state (n,), input (m,).

        Parameters
        ----------
        sigma : (q, k + 1) ndarray — flat outputs and derivatives ``0 .. k``; the compiled
            engine passes (q, k + 1, N), ``N`` instants, and reads (n, N), (m, N) back
        """
        ...

    def state_to_flat(self, x: FloatArray) -> FloatArray:
        """(q, c) the flat outputs' derivatives ``0 .. c-1`` that a state fixes (a measured
        start; ``c`` is what the state determines, at least 1).

        Parameters
        ----------
        x : (n,) ndarray — state
        """
        ...

    def constraint_rows(self) -> tuple[FlatRow, ...]:
        """The constraints as rows linear in one derivative of the flat outputs."""
        ...

    def linearisation(self) -> LinearModel:
        """The model the inner loop is designed on, at the system's design point."""
        ...

    def dynamics(self, t: float, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """The plant: ``x'`` (n,).

        Parameters
        ----------
        t : float — [s] time
        x : (n,) ndarray — state
        u : (m,) ndarray — input
        d : (l,) ndarray — disturbance
        """
        ...

    def outputs(self, x: FloatArray) -> FloatArray:
        """The flat outputs' values (q,) of a state: what tracking is measured on.

        Parameters
        ----------
        x : (n,) ndarray — state; the compiled engine passes (n, N) and reads (q, N) back
        """
        ...


@runtime_checkable
class CompiledPlant(Protocol):
    """The optional members of a :class:`FlatSystem` the compiled engine flies: its plant as a
    numba twin of :meth:`FlatSystem.dynamics`.

    Attributes
    ----------
    compiled_dynamics : numba-jitted function ``f(t, x, u, d, p, out) -> None`` — writes
        ``x'`` (n,) into ``out`` for ``t`` [s], ``x`` (n,), ``u`` (m,), ``d`` (l,) and the
        parameters ``p``; float64 1-D C-contiguous arrays (``numba.njit(cache=True)``; it should
        not allocate: it runs four times per step). In a class body, ``compiled_dynamics =
        staticmethod(f)``
    plant_parameters : (r,) ndarray — ``p``
    """

    compiled_dynamics: Callable[..., None]
    plant_parameters: FloatArray


def check_system(system: FlatSystem) -> None:
    """Raise :class:`~cadc.errors.ConfigError` unless ``system`` is a consistent
    :class:`FlatSystem`: the members are present, the rows have one coefficient per output and
    an order within ``flat_order``, and the linearisation's shapes match the names.

    Parameters
    ----------
    system : FlatSystem
    """
    if not isinstance(system, FlatSystem):
        raise ConfigError(f"{type(system).__name__} lacks members of FlatSystem")
    q = len(system.output_names)
    for row in system.constraint_rows():
        if len(row.coeffs) != q or row.order > system.flat_order:
            raise ConfigError(
                f"row {row.name!r}: expected {q} coefficients and order <= "
                f"{system.flat_order}, got {len(row.coeffs)} and {row.order}"
            )
    lin = system.linearisation()
    n, m = len(system.state_names), len(system.input_names)
    if lin.A.shape != (n, n) or lin.B.shape != (n, m):
        raise ConfigError(
            f"linearisation: expected A ({n}, {n}) and B ({n}, {m}), "
            f"got {lin.A.shape} and {lin.B.shape}"
        )
