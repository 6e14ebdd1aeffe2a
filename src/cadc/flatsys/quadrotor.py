"""The quadrotor as a :class:`~cadc.flatsys.system.FlatSystem`, by delegation.

Every member calls the quadrotor's own code, so each equation keeps one home:

- flat outputs ``(x, y, z, psi)``, flat order 4 (the attitude's rates and accelerations read jerk
  and snap), state of eq. (6), inputs ``[thrust, u_phi, u_theta, u_psi]``, the six lumped
  disturbance channels (:mod:`cadc.indices`);
- the flat maps, eqs. (17)-(18): :func:`cadc.flat.flatness.flat_to_state_input`; a state's
  position, velocity, yaw and yaw rate: :func:`cadc.flat.flatness.measured_flat_state`;
- the rows of set (20): :func:`cadc.outer.rows.constraint_rows` (tilt rows refined, thrust floor
  and ceiling on the coarse hull, as :func:`cadc.outer.build.build_qp` imposes them);
- the hover linearisation of eq. (6) with ``Bd`` of eq. (7):
  :func:`cadc.models.hover_linearisation`, :func:`cadc.models.output_matrix`, with the paper's
  split ``d_1 = (d_z, d_phi, d_theta, d_psi)`` matched, ``d_2 = (d_x, d_y)`` mismatched;
- the plant: the nominal model of eq. (6), :func:`cadc.models.nominal_dynamics`, and for the
  compiled engine its twin ``nominal_dynamics_nb`` (through :func:`quadrotor_plant_nb`, in the
  plant signature of :class:`~cadc.flatsys.system.CompiledPlant`); the flat maps take a trailing
  time axis one instant at a time.

What the generic layers do not reproduce, and why (the quadrotor's stack keeps them): the rows
shifted by the disturbance estimate (``disturbance_rows``: a :class:`FlatRow` has a constant
bound; here the undisturbed rows, which the quadrotor's MPC flies without an estimate too), the
``"samples"`` constraint form, the eased and relaxed re-solves and the fallback chain of
:class:`~cadc.outer.mpc.FlatnessMPC`, and the hierarchical inner loop (the coordinate shift
(41)-(42) and its ``B3`` in LMI (50)): :class:`~cadc.flatsys.control.CompositeController`
compensates the mismatched channels by a static gain instead.
"""

from __future__ import annotations

import numba
import numpy as np

from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flat.flatness import flat_to_state_input, measured_flat_state
from cadc.flatsys.mpc import FlatMpcSettings
from cadc.flatsys.system import FlatRow, LinearModel
from cadc.indices import (
    DIST_NAMES,
    DPHI_D,
    DPSI_D,
    DTHETA_D,
    DZ,
    INPUT_NAMES,
    PSI,
    STATE_NAMES,
    X,
    Y,
    Z,
)
from cadc.models import hover_linearisation, nominal_dynamics, output_matrix
from cadc.models.nominal import nominal_dynamics_nb
from cadc.outer.rows import ROW_NAMES, TILT_ROWS, constraint_rows
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

#: the paper's matched channels ``d_1 = (d_z, d_phi, d_theta, d_psi)`` (section 5)
MATCHED = (DZ, DPHI_D, DTHETA_D, DPSI_D)


@numba.njit(cache=True, nogil=True)
def quadrotor_plant_nb(t, x, u, d, p, out):  # pragma: no cover - compiled
    """Eq. (6) into ``out`` (12,) for ``p = [mass kg, g m/s^2]``: ``nominal_dynamics_nb`` in
    the compiled engine's plant signature ``f(t, x, u, d, p, out)`` (time-invariant)."""
    nominal_dynamics_nb(x, u, d, p[0], p[1], out)


def flat_mpc_settings(settings: MpcSettings) -> FlatMpcSettings:
    """The :class:`~cadc.flatsys.mpc.FlatMpcSettings` of the quadrotor's ``[mpc]`` settings:
    horizon, re-plan interval, degree, knots, continuity, weights, refinement, solver.

    Parameters
    ----------
    settings : MpcSettings

    Raises
    ------
    ConfigError
        For ``constraint_form = "samples"``: the generic MPC imposes rows on hulls only.
    """
    if settings.constraint_form != "continuous":
        raise ConfigError(
            f"mpc.constraint_form {settings.constraint_form!r}: the generic MPC imposes its rows "
            "on the hull of the spline only; use 'continuous'"
        )
    tail = settings.hull_refinement_tail
    return FlatMpcSettings(
        horizon=settings.horizon,
        replan_interval=settings.replan_interval,
        degree=settings.degree,
        interior_knots=settings.interior_knots,
        continuity=settings.continuity,
        terminal_weight=settings.terminal_weight,
        tracking_weight=settings.tracking_weight,
        acceleration_weight=settings.acceleration_weight,
        hull_refinement=settings.hull_refinement,
        hull_refinement_tail=settings.hull_refinement if tail is None else tail,
        solver=settings.solver,
    )


class FlatQuadrotor:
    """The quadrotor of eq. (6) (:class:`~cadc.flatsys.system.FlatSystem`).

    Parameters
    ----------
    params : QuadrotorParams, optional — the controller's model of the vehicle
    settings : MpcSettings, optional — the tilt bound, feedback and thrust margins of the rows
    """

    output_names = ("x", "y", "z", "psi")
    state_names = STATE_NAMES
    input_names = INPUT_NAMES
    disturbance_names = DIST_NAMES
    flat_order = 4
    #: the plant's compiled twin (:class:`~cadc.flatsys.system.CompiledPlant`)
    compiled_dynamics = staticmethod(quadrotor_plant_nb)

    def __init__(
        self, params: QuadrotorParams | None = None, settings: MpcSettings | None = None
    ) -> None:
        self.params = params or QuadrotorParams()
        self.settings = settings or MpcSettings()

    def flat_to_state_input(self, sigma: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Eqs. (17)-(18): state (12,) and input (4,) [N, rad/s^2]
        (:func:`cadc.flat.flatness.flat_to_state_input`).

        Parameters
        ----------
        sigma : (4, 5) or (4, 5, N) ndarray — x, y, z [m], psi [rad] and their derivatives
            0 .. 4 (with a trailing time axis: state (12, N), input (4, N))
        """
        s = np.asarray(sigma, dtype=float)
        if s.ndim == 2:
            return flat_to_state_input(s, self.params)
        pairs = [flat_to_state_input(s[..., i], self.params) for i in range(s.shape[-1])]
        return np.stack([x for x, _ in pairs], -1), np.stack([u for _, u in pairs], -1)

    @property
    def plant_parameters(self) -> FloatArray:
        """(2,) ``[mass kg, g m/s^2]``: what :func:`quadrotor_plant_nb` reads."""
        return np.array([self.params.mass, self.params.gravity])

    def state_to_flat(self, x: FloatArray) -> FloatArray:
        """(4, 2) position, yaw [m, rad] and their rates [m/s, rad/s] of a state: what it fixes
        (the acceleration needs the thrust, an input). The first two columns of
        :func:`cadc.flat.flatness.measured_flat_state` (which do not read the thrust).

        Parameters
        ----------
        x : (12,) ndarray — state of eq. (6)
        """
        return measured_flat_state(x, self.params.hover_thrust, self.params, 2)[:, :2]

    def outputs(self, x: FloatArray) -> FloatArray:
        """(4,) ``x, y, z`` [m], ``psi`` [rad] of a state (``C x``).

        Parameters
        ----------
        x : (12,) ndarray — state
        """
        return np.asarray(x, dtype=float)[[X, Y, Z, PSI]]

    def constraint_rows(self) -> tuple[FlatRow, ...]:
        """Set (20) on the acceleration, unshifted (:func:`cadc.outer.rows.constraint_rows`):
        four tilt rows on the refined hull, thrust floor and ceiling on the coarse one."""
        C, b = constraint_rows(self.settings, self.params)
        return tuple(
            FlatRow(2, tuple(float(v) for v in C[r]), float(b[r]), ROW_NAMES[r], r in TILT_ROWS)
            for r in range(C.shape[0])
        )

    def linearisation(self) -> LinearModel:
        """Eq. (6) at hover with ``Bd`` of eq. (7) (:func:`cadc.models.hover_linearisation`),
        tracked outputs ``x, y, z, psi``; ``d_z`` and the rotational channels matched,
        ``d_x, d_y`` mismatched (the paper's split)."""
        A, B, Bd = hover_linearisation(self.params)
        return LinearModel(A, B, Bd, output_matrix(), matched=MATCHED)

    def dynamics(self, t: float, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """Eq. (6): ``x'`` (12,) (:func:`cadc.models.nominal_dynamics`).

        Parameters
        ----------
        t : float — [s] time (unused: the model is time-invariant)
        x : (12,) ndarray — state
        u : (4,) ndarray — [thrust N, u_phi, u_theta, u_psi rad/s^2]
        d : (6,) ndarray — lumped disturbance [m/s^2 (3), rad/s^2 (3)]
        """
        return nominal_dynamics(x, u, d, self.params)
