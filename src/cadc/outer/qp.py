"""QP backends for the MPC: ``min 1/2 v'Hv + f'v  s.t.  lower <= A v <= upper``.

``H`` and ``A`` never change between re-plans, so a backend is built once with them and each
``solve`` passes only the vectors. DAQP (a dual active-set solver for small dense MPC QPs) is the
default and keeps its factorisation and active set between solves (warm start). Other solvers
come through ``qpsolvers`` (extra ``cadc[solvers]``) and qpOASES, the paper's solver, through
CasADi's ``conic`` interface (extra ``cadc[bench]``).
"""

from __future__ import annotations

import contextlib
import enum
import importlib.util
import os
import sys
from collections.abc import Iterator
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np
from scipy.sparse import csc_matrix

from cadc._typing import FloatArray
from cadc.errors import ConfigError, SolverUnavailableError
from cadc.outer import daqp_c

#: DAQP's warm-started solve, callable from compiled code (:func:`cadc.outer.daqp_c.solve_warm`)
daqp_solve_warm = daqp_c.solve_warm

#: magnitude that DAQP treats as an absent bound
INFINITY = 1e30


class QpStatus(enum.Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"


class QpSolution(NamedTuple):
    x: FloatArray | None
    status: QpStatus
    iterations: int = 0
    detail: str = ""


class QpBackend(Protocol):
    name: str

    def solve(self, f: FloatArray, upper: FloatArray, lower: FloatArray) -> QpSolution: ...


class DaqpBackend:
    """DAQP with a persistent workspace: setup once, then update ``f`` and bounds, warm start.

    ``interface``: ``"c"`` calls DAQP's C library directly (:mod:`cadc.outer.daqp_c`, what the
    compiled re-plan uses), ``"python"`` its Python layer; ``"auto"`` takes the C interface
    when the installed DAQP supports it. Both give the same answers.
    """

    name = "daqp"
    _FLAGS: ClassVar[dict[int, QpStatus]] = {
        1: QpStatus.OPTIMAL,
        2: QpStatus.OPTIMAL,  # soft optimal
        -1: QpStatus.INFEASIBLE,
        -6: QpStatus.INFEASIBLE,  # initial active set infeasible
    }  # anything else is a solver error, "optimal, inexact" (4: a row violated by more than
    # the tolerance) too: the MPC keeps its previous plan rather than fly a violating one

    def __init__(
        self, H: FloatArray, A: FloatArray, primal_tol: float = 1e-9, interface: str = "auto"
    ) -> None:
        if interface not in ("auto", "c", "python"):
            raise ConfigError(f"daqp interface must be auto, c or python, not {interface!r}")
        if interface == "c" and not daqp_c.c_interface_available():
            raise SolverUnavailableError(
                "DAQP's C interface needs daqp " + " or ".join(daqp_c.SUPPORTED_VERSIONS)
            )
        self.interface = (
            "c" if interface == "c" or (interface == "auto" and daqp_c.c_interface_available())
            else "python"
        )  # fmt: skip
        if interface == "auto" and self.interface == "python":
            daqp_c.warn_python_layer()  # no silent slow path
        self._H = np.ascontiguousarray(H, dtype=float)
        self._A = np.ascontiguousarray(A, dtype=float)
        self._primal_tol = primal_tol
        self.workspace: Any = None  # cadc.outer.daqp_c.DaqpWorkspace once set up (C interface)
        self._model: Any = None  # daqp.Model once set up (Python interface)

    def prepare(
        self, lower: FloatArray, f: FloatArray | None = None, upper: FloatArray | None = None
    ) -> Any:
        """The C workspace, set up with the fixed lower bounds (check its ``ready``); ``f`` and
        ``upper`` are buffers for DAQP to read, which a compiled caller fills. None (and the
        Python layer from then on) if DAQP's workspace does not look as expected."""
        if self.workspace is None:
            try:
                self.workspace = daqp_c.DaqpWorkspace(
                    self._H, self._A, lower, self._primal_tol, f, upper
                )
            except RuntimeError:  # DAQP's workspace is not laid out as expected: its Python layer
                self.interface = "python"
                return None
        elif (f is not None and f is not self.workspace.f) or (
            upper is not None and upper is not self.workspace.upper
        ):
            raise ValueError("the DAQP workspace is already set up with other buffers")
        return self.workspace

    def solve(self, f: FloatArray, upper: FloatArray, lower: FloatArray) -> QpSolution:
        workspace = self.prepare(lower) if self.interface == "c" else None
        if workspace is not None:
            flag, iterations = workspace.solve(f, upper)
            x = workspace.x.copy()
        else:
            flag, iterations, x = self._solve_python(f, upper, lower)
        if flag in daqp_c.ACCEPTED_FLAGS and np.isfinite(x).all():  # optimal, soft optimal
            return QpSolution(x, QpStatus.OPTIMAL, iterations)
        self.reset()  # a failed solve leaves a stale active set: start the next one afresh
        status = QpStatus.SOLVER_ERROR if flag in daqp_c.ACCEPTED_FLAGS else self.qp_status(flag)
        return QpSolution(None, status, iterations, f"daqp exitflag {flag}")

    @staticmethod
    def accepts(flag: int) -> bool:
        """Whether DAQP's exit flag is a usable solution (optimal, or soft optimal)."""
        return flag in daqp_c.ACCEPTED_FLAGS

    def compiled_handle(self) -> tuple[Any, ...] | None:
        """What a compiled caller passes to :func:`daqp_solve_warm` after filling the buffers:
        (addresses, result words, flag index, iteration index, solution x); None without a
        C workspace."""
        ws = self.workspace
        if ws is None:
            return None
        return ws.addresses, ws.result_ints, daqp_c.RESULT_FLAG_AT, daqp_c.RESULT_ITER_AT, ws.x

    @classmethod
    def qp_status(cls, flag: int) -> QpStatus:
        """The status of DAQP's exit flag."""
        return cls._FLAGS.get(flag, QpStatus.SOLVER_ERROR)

    def reset(self) -> None:
        """Forget the active set: the next solve starts from scratch."""
        if self.workspace is not None:
            self.workspace.reset()
        self._model = None

    def _solve_python(
        self, f: FloatArray, upper: FloatArray, lower: FloatArray
    ) -> tuple[int, int, FloatArray]:
        if self._model is None:
            import daqp

            model = daqp.Model()
            flag, _ = model.setup(self._H, f, self._A, upper, lower)
            if flag < 0:
                return int(flag), 0, np.full(self._H.shape[0], np.nan)
            model.settings = {"primal_tol": self._primal_tol}
            self._model = model
        else:
            flag = self._model.update(f=f, bupper=upper)  # H, A, lower bounds never change
            if flag < 0:  # DAQP keeps the previous solution: report the failed update instead
                return int(flag), 0, np.full(self._H.shape[0], np.nan)
        x, _, flag, info = self._model.solve()
        return int(flag), int(info["iterations"]), x


class QpsolversBackend:
    """Any solver of ``qpsolvers`` (``G v <= h`` form: two-sided rows are split)."""

    #: tolerances that make each solver agree with DAQP to 1e-6 on the plan
    _OPTIONS: ClassVar[dict[str, dict[str, Any]]] = {
        "osqp": {
            "eps_abs": 1e-10,
            "eps_rel": 1e-10,
            "max_iter": 200000,
            "polishing": True,
            "raise_error": False,
            "verbose": False,
        },
        "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
        "cvxopt": {"abstol": 1e-11, "reltol": 1e-11, "feastol": 1e-11},
        "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
        "highs": {
            "primal_feasibility_tolerance": 1e-10,
            "dual_feasibility_tolerance": 1e-10,
            "qp_regularization_value": 0.0,
            "output_flag": False,
        },
        "quadprog": {},
        "scs": {"eps_abs": 1e-11, "eps_rel": 1e-11, "max_iters": 200000},
        "daqp": {},
    }

    _SPARSE: ClassVar[frozenset[str]] = frozenset({"clarabel", "highs", "osqp", "scs", "piqp"})

    def __init__(self, name: str, H: FloatArray, A: FloatArray) -> None:
        if importlib.util.find_spec("qpsolvers") is None:
            raise SolverUnavailableError(
                f"solver {name!r} needs qpsolvers: pip install 'cadc[solvers]'"
            )
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise SolverUnavailableError(
                f"QP solver {name!r} is not installed; available: "
                f"{', '.join(sorted(qpsolvers.available_solvers))} (pip install 'cadc[solvers]')"
            )
        self.name = name
        self._qps = qpsolvers
        self._H = np.asarray(H, dtype=float)
        self._A = np.asarray(A, dtype=float)

    def solve(self, f: FloatArray, upper: FloatArray, lower: FloatArray) -> QpSolution:
        up = upper < INFINITY
        lo = lower > -INFINITY
        G = np.vstack([self._A[up], -self._A[lo]])
        h = np.concatenate([upper[up], -lower[lo]])
        H = self._H
        if self.name in self._SPARSE:
            H, G = csc_matrix(H), csc_matrix(G)
        try:
            with _quiet_stdout():  # some solvers print from C even when asked not to
                x = self._qps.solve_qp(
                    H, f, G, h, solver=self.name, **self._OPTIONS.get(self.name, {})
                )
        except Exception as exc:  # a third-party solver may raise anything
            return QpSolution(None, QpStatus.SOLVER_ERROR, 0, f"{self.name}: {exc}")
        if x is None or not np.all(np.isfinite(x)):
            return QpSolution(None, QpStatus.INFEASIBLE, 0, f"{self.name} found no solution")
        return QpSolution(np.asarray(x, dtype=float), QpStatus.OPTIMAL)


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence a C library's banner on file descriptor 1 (qpOASES prints one when built)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class QpoasesBackend:
    """qpOASES (the paper's solver) through CasADi's ``conic`` plugin, as a Python user calls it."""

    name = "qpoases"

    def __init__(self, H: FloatArray, A: FloatArray) -> None:
        if importlib.util.find_spec("casadi") is None:
            raise SolverUnavailableError("solver 'qpoases' needs CasADi: pip install 'cadc[bench]'")
        import casadi

        self._H = casadi.DM(H)
        self._A = casadi.DM(A)
        self._quiet_first = True
        with _quiet_stdout():
            self._solver = casadi.conic(
                "mpc_qp",
                "qpoases",
                {"h": self._H.sparsity(), "a": self._A.sparsity()},
                {"printLevel": "none", "error_on_fail": False},
            )

    def solve(self, f: FloatArray, upper: FloatArray, lower: FloatArray) -> QpSolution:
        if self._quiet_first:  # the first call prints qpOASES' licence banner
            self._quiet_first = False
            with _quiet_stdout():
                return self.solve(f, upper, lower)
        out = self._solver(
            h=self._H,
            g=f,
            a=self._A,
            lba=np.maximum(lower, -INFINITY),
            uba=np.minimum(upper, INFINITY),
        )
        stats = self._solver.stats()
        if not stats.get("success", False):
            return QpSolution(None, QpStatus.INFEASIBLE, 0, str(stats.get("return_status")))
        return QpSolution(np.asarray(out["x"]).ravel(), QpStatus.OPTIMAL)


def make_backend(
    name: str, H: FloatArray, A: FloatArray, daqp_interface: str = "auto"
) -> QpBackend:
    """Build a backend by name: ``daqp``, ``qpoases`` or any ``qpsolvers`` solver name
    (``daqp_interface``: see :class:`DaqpBackend`)."""
    name = name.lower()
    if name == "daqp":
        return DaqpBackend(H, A, interface=daqp_interface)
    if name == "qpoases":
        return QpoasesBackend(H, A)
    if not name.isidentifier():
        raise ConfigError(f"mpc.solver: unknown QP solver {name!r}")
    return QpsolversBackend(name, H, A)


def available_backends() -> list[str]:
    """Names of the QP backends that can be built here (daqp first)."""
    names = ["daqp"]
    if importlib.util.find_spec("casadi") is not None:
        names.append("qpoases")
    if importlib.util.find_spec("qpsolvers") is not None:
        import qpsolvers

        names += [s for s in sorted(qpsolvers.available_solvers) if s not in names]
    return names
