"""Simulated vehicles with one stepping method: the rigid body (default) and eq. (6).

Both take the squared rotor speeds that the actuator chain applied (held over the step, as the
motors would) and the body-frame disturbance force and torque, and integrate with RK4.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.indices import ATT, DPHI, DPSI, DTHETA, PHI, PSI, RATE, VEL, VX, VY, VZ
from cadc.models.actuators import wrench_from_rotors, wrench_to_pseudo
from cadc.models.drag import DragModel, body_drag, body_drag_nb
from cadc.models.integrate import rk4_step
from cadc.models.nominal import nominal_dynamics, nominal_dynamics_nb
from cadc.models.rigid_body import (
    from_flat_state,
    lumped_disturbance,
    rigid_body_dynamics,
    rigid_body_dynamics_nb,
    to_flat_state,
)
from cadc.models.rotation import (
    body_rates_nb,
    body_rates_to_euler_rates_nb,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_dot_times_nb,
)
from cadc.params import P_GRAVITY, P_MASS, QuadrotorParams


class Plant(Protocol):
    """A simulated vehicle."""

    params: QuadrotorParams

    @property
    def x(self) -> FloatArray:
        """(12,) state of eq. (6) [m, m/s, rad, rad/s]."""
        ...

    def step(
        self,
        rotor_sq: FloatArray,
        force_dist: FloatArray,
        torque_dist: FloatArray,
        dt: float,
        wind: FloatArray | None = None,
        rotor_speeds: FloatArray | None = None,
    ) -> FloatArray:
        """Advance by ``dt`` [s] with the squared rotor speeds that give thrust (4,), the body
        disturbance (3,), (3,), the wind (3,) NED [m/s] and the actual rotor speeds (4,) [rad/s]
        that drive the drag; return the new (12,) state of eq. (6)."""
        ...


class RigidBodyPlant:
    """Eqs. (1)-(4): the rigid body driven by its four rotors (docs/guide/conventions.md).

    With ``drag`` (``[plant.drag]``) the drag of the airspeed ``R^T (v - w)`` adds to the body
    force and torque at every RK4 stage (:func:`cadc.models.drag.body_drag`).
    """

    def __init__(
        self, params: QuadrotorParams, x0: FloatArray, drag: DragModel | None = None
    ) -> None:
        self.params = params
        self.drag = drag
        self._s = from_flat_state(np.asarray(x0, dtype=float))

    @property
    def x(self) -> FloatArray:
        return to_flat_state(self._s)

    @property
    def s(self) -> FloatArray:
        """(12,) the rigid-body state [p, v, eta, Omega]."""
        return self._s.copy()

    def step(
        self,
        rotor_sq: FloatArray,
        force_dist: FloatArray,
        torque_dist: FloatArray,
        dt: float,
        wind: FloatArray | None = None,
        rotor_speeds: FloatArray | None = None,
    ) -> FloatArray:
        wrench = wrench_from_rotors(rotor_sq, self.params)
        self._s = rk4_step(
            lambda s: plant_derivative(
                s, wrench, force_dist, torque_dist, self.params, self.drag, wind, rotor_speeds
            ),
            self._s,
            dt,
        )
        return self.x


def plant_derivative(
    s: FloatArray,
    wrench: FloatArray,
    force_dist: FloatArray,
    torque_dist: FloatArray,
    params: QuadrotorParams,
    drag: DragModel | None = None,
    wind: FloatArray | None = None,
    rotor_speeds: FloatArray | None = None,
) -> FloatArray:
    """:func:`rigid_body_dynamics` with the drag of ``drag`` (if any) added to the disturbance.

    ``wind`` (3,) NED [m/s] at the vehicle (zero if None), ``rotor_speeds`` (4,) [rad/s].
    """
    if drag is None:
        return rigid_body_dynamics(s, wrench, force_dist, torque_dist, params)
    w = np.zeros(3) if wind is None else wind
    fd = body_drag(s, w, rotor_speeds if rotor_speeds is not None else np.zeros(4), drag)
    return rigid_body_dynamics(s, wrench, force_dist + fd[0:3], torque_dist + fd[3:6], params)


class NominalPlant:
    """Eq. (6) as the plant; the rotors' wrench is turned into pseudo-controls at the step start.

    Drag (``[plant.drag]``) is evaluated at the step start and held, like the disturbance.
    """

    def __init__(
        self, params: QuadrotorParams, x0: FloatArray, drag: DragModel | None = None
    ) -> None:
        self.params = params
        self.drag = drag
        self._x = np.asarray(x0, dtype=float).copy()

    @property
    def x(self) -> FloatArray:
        return self._x.copy()

    def step(
        self,
        rotor_sq: FloatArray,
        force_dist: FloatArray,
        torque_dist: FloatArray,
        dt: float,
        wind: FloatArray | None = None,
        rotor_speeds: FloatArray | None = None,
    ) -> FloatArray:
        force, torque = held_drag(self._x, force_dist, torque_dist, self.drag, wind, rotor_speeds)
        u = wrench_to_pseudo(self._x, wrench_from_rotors(rotor_sq, self.params), self.params)
        d = lumped_disturbance(self._x, force, torque, self.params)
        self._x = rk4_step(lambda x: nominal_dynamics(x, u, d, self.params), self._x, dt)
        return self.x


def held_drag(
    x: FloatArray,
    force_dist: FloatArray,
    torque_dist: FloatArray,
    drag: DragModel | None,
    wind: FloatArray | None,
    rotor_speeds: FloatArray | None,
) -> tuple[FloatArray, FloatArray]:
    """The body force and torque (3,), (3,) on eq. (6)'s state ``x``: disturbance plus drag."""
    if drag is None:
        return force_dist, torque_dist
    fd = body_drag(
        from_flat_state(x),
        np.zeros(3) if wind is None else wind,
        rotor_speeds if rotor_speeds is not None else np.zeros(4),
        drag,
    )
    return force_dist + fd[0:3], torque_dist + fd[3:6]


def true_lumped_disturbance(
    x: FloatArray,
    rotor_sq: FloatArray,
    u_applied: FloatArray,
    force: FloatArray,
    torque: FloatArray,
    plant_params: QuadrotorParams,
    model_params: QuadrotorParams,
    rigid: bool,
    drag: DragModel | None = None,
    wind: FloatArray | None = None,
    rotor_speeds: FloatArray | None = None,
) -> FloatArray:
    """(6,) what the plant's accelerations differ by from eq. (6) of the controller's model.

    This is the lumped ``d`` the observer estimates: external forces and torques and any
    mismatch between the plant and the controller's model, but not the rotor saturation (the
    observer sees the applied input).

    Parameters
    ----------
    x : (12,) ndarray — state of eq. (6) at the step start
    rotor_sq : (4,) ndarray — squared rotor speeds the plant receives [rad^2/s^2]
    u_applied : (4,) ndarray — the input the controller's actuator model applied
    force, torque : (3,) ndarray — body-frame disturbance [N], [N m]
    plant_params, model_params : QuadrotorParams — the simulated vehicle and the controller's model
    rigid : bool — the plant is the rigid body (else eq. 6)
    drag, wind, rotor_speeds : the plant's drag (None: none), the wind [m/s] and rotor speeds
        [rad/s] it acts with; drag counts in ``d`` like any external force
    """
    nominal = nominal_dynamics(x, u_applied, np.zeros(6), model_params)
    if not rigid:
        force, torque = held_drag(x, force, torque, drag, wind, rotor_speeds)
        d = lumped_disturbance(x, force, torque, plant_params)
        wrench = wrench_from_rotors(rotor_sq, plant_params)
        u_plant = wrench_to_pseudo(x, wrench, plant_params)
        actual = nominal_dynamics(x, u_plant, d, plant_params)
    else:
        eta, eta_dot = x[ATT], x[RATE]
        Psi = euler_rate_matrix(eta)
        s = x.copy()
        s[RATE] = Psi @ eta_dot
        sdot = plant_derivative(
            s, wrench_from_rotors(rotor_sq, plant_params), force, torque, plant_params, drag,
            wind, rotor_speeds,
        )  # fmt: skip
        actual = nominal.copy()
        actual[VEL] = sdot[VEL]
        actual[RATE] = np.linalg.solve(
            Psi, sdot[RATE] - euler_rate_matrix_dot(eta, eta_dot) @ eta_dot
        )
    return np.concatenate([actual[VEL] - nominal[VEL], actual[RATE] - nominal[RATE]])


# ---------------------------------------------------------------------------------------------
# Compiled twins. The first RK4 stage ``k1`` (the plant's derivative at the step start) is an
# input: the loop computes it once and uses it for the felt disturbance too.
# ---------------------------------------------------------------------------------------------


#: the zero lumped disturbance (read-only; numba freezes it into the kernels)
ZERO6 = np.zeros(6)


@twin
def rk4_combine_nb(s, k1, k2, k3, k4, dt):  # pragma: no cover - compiled
    """``s += dt/6 (k1 + 2 k2 + 2 k3 + k4)`` in place: :func:`rk4_step`'s last line."""
    for i in range(s.shape[0]):
        s[i] = s[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


class PlantWork(NamedTuple):
    """Work arrays of the compiled plant step (:func:`plant_work` allocates them)."""

    k2: FloatArray
    k3: FloatArray
    k4: FloatArray
    st: FloatArray
    tmp: FloatArray
    R: FloatArray
    va: FloatArray
    fd: FloatArray
    fm: FloatArray
    sr: FloatArray


def plant_work() -> PlantWork:
    """Fresh work arrays for :func:`rigid_body_step_nb` and :func:`held_drag_nb`."""
    e = np.empty
    return PlantWork(e(12), e(12), e(12), e(12), e(3), e((3, 3)), e(3), e(6), e(6), e(12))


@twin
def plant_derivative_nb(
    s, w, F, M, pp, drag_on, drag, wind, rotor_speeds, out, pw
):  # pragma: no cover
    """:func:`plant_derivative` into ``out`` (12,); ``drag`` a :class:`DragModel` (used when
    ``drag_on``), ``pw`` a :class:`PlantWork`."""
    if drag_on:
        body_drag_nb(s, wind, rotor_speeds, drag.parasitic, drag.rotor, drag.positions, pw.fd,
                     pw.R, pw.va)  # fmt: skip
        for i in range(3):
            pw.fm[i] = F[i] + pw.fd[i]
            pw.fm[3 + i] = M[i] + pw.fd[3 + i]
        rigid_body_dynamics_nb(s, w, pw.fm[0:3], pw.fm[3:6], pp, out, pw.tmp)
    else:
        rigid_body_dynamics_nb(s, w, F, M, pp, out, pw.tmp)


@twin
def rigid_body_step_nb(
    s, w, F, M, pp, dt, k1, drag_on, drag, wind, rotor_speeds, pw
):  # pragma: no cover
    """:meth:`RigidBodyPlant.step` on the rigid-body state ``s`` (12,), in place.

    ``w`` (4,) wrench from the rotors, ``F``, ``M`` (3,) body-frame disturbance, ``k1`` (12,) the
    derivative at ``s`` (:func:`plant_derivative_nb`); drag as there; ``pw`` a :class:`PlantWork`.
    """
    st = pw.st
    for i in range(12):
        st[i] = s[i] + 0.5 * dt * k1[i]
    plant_derivative_nb(st, w, F, M, pp, drag_on, drag, wind, rotor_speeds, pw.k2, pw)
    for i in range(12):
        st[i] = s[i] + 0.5 * dt * pw.k2[i]
    plant_derivative_nb(st, w, F, M, pp, drag_on, drag, wind, rotor_speeds, pw.k3, pw)
    for i in range(12):
        st[i] = s[i] + dt * pw.k3[i]
    plant_derivative_nb(st, w, F, M, pp, drag_on, drag, wind, rotor_speeds, pw.k4, pw)
    rk4_combine_nb(s, k1, pw.k2, pw.k3, pw.k4, dt)


@twin
def held_drag_nb(x, F, M, drag_on, drag, wind, rotor_speeds, pw):  # pragma: no cover
    """:func:`held_drag` into ``pw.fm`` (6,): [force (3), torque (3)] on eq. (6)'s state ``x``."""
    if drag_on:
        for i in range(9):
            pw.sr[i] = x[i]
        body_rates_nb(x, pw.tmp)
        pw.sr[9], pw.sr[10], pw.sr[11] = pw.tmp[0], pw.tmp[1], pw.tmp[2]
        body_drag_nb(pw.sr, wind, rotor_speeds, drag.parasitic, drag.rotor, drag.positions,
                     pw.fd, pw.R, pw.va)  # fmt: skip
        for i in range(3):
            pw.fm[i] = F[i] + pw.fd[i]
            pw.fm[3 + i] = M[i] + pw.fd[3 + i]
    else:
        for i in range(3):
            pw.fm[i] = F[i]
            pw.fm[3 + i] = M[i]


@twin
def nominal_step_nb(x, u, d, pp, dt, k1, k2, k3, k4, st):  # pragma: no cover - compiled
    """:meth:`NominalPlant.step` with the pseudo-controls ``u`` (4,) and lumped ``d`` (6,) held.

    ``k1`` (12,) the derivative at ``x``; ``k2``, ``k3``, ``k4``, ``st`` (12,) work arrays.
    """
    m, g = pp[P_MASS], pp[P_GRAVITY]
    for i in range(12):
        st[i] = x[i] + 0.5 * dt * k1[i]
    nominal_dynamics_nb(st, u, d, m, g, k2)
    for i in range(12):
        st[i] = x[i] + 0.5 * dt * k2[i]
    nominal_dynamics_nb(st, u, d, m, g, k3)
    for i in range(12):
        st[i] = x[i] + dt * k3[i]
    nominal_dynamics_nb(st, u, d, m, g, k4)
    rk4_combine_nb(x, k1, k2, k3, k4, dt)


@twin
def true_lumped_disturbance_nb(x, k1, rigid, u_applied, cp, out, dn, tmp, tmp2):  # pragma: no cover
    """:func:`true_lumped_disturbance` into ``out`` (6,) from the plant's derivative ``k1`` (12,).

    ``cp``: the controller model's packed parameters; ``dn`` (12,), ``tmp``, ``tmp2`` (3,) work
    arrays.
    """
    nominal_dynamics_nb(x, u_applied, ZERO6, cp[P_MASS], cp[P_GRAVITY], dn)
    out[0], out[1], out[2] = k1[VX] - dn[VX], k1[VY] - dn[VY], k1[VZ] - dn[VZ]
    if rigid:
        euler_rate_matrix_dot_times_nb(x, tmp)
        body_rates_to_euler_rates_nb(
            x[PHI], x[PSI], k1[DPHI] - tmp[0], k1[DTHETA] - tmp[1], k1[DPSI] - tmp[2], tmp2
        )
        out[3], out[4], out[5] = tmp2[0] - dn[DPHI], tmp2[1] - dn[DTHETA], tmp2[2] - dn[DPSI]
    else:
        out[3], out[4], out[5] = k1[DPHI] - dn[DPHI], k1[DTHETA] - dn[DTHETA], k1[DPSI] - dn[DPSI]
