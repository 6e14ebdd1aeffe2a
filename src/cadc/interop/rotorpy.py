"""cadc as a RotorPy controller (extra ``cadc[rotorpy]``): frames, parameters, a flight.

RotorPy's world frame has z up and its body frame is forward-left-up (thrust along +z_body);
quaternions are scalar-last ``[i, j, k, w]`` (body -> world). cadc's are NED and forward-right-
down with Euler angles ``R = Ry(theta) Rx(phi) Rz(psi)`` (docs/guide/conventions.md). A half turn
about x,
``F = diag(1, -1, -1)``, maps both RotorPy frames onto cadc's: ``p_ned = F p_world``,
``R_cadc = F R_rotorpy F``, ``Omega_frd = F Omega_flu``, ``M_flu = F M_frd``; the thrust
magnitude is the same (both push along "up" in the body).

:class:`RotorpyController` has RotorPy's controller interface, ``update(t, state,
flat_output) -> dict``, and commands RotorPy through collective thrust and body moments
(``control_abstraction="cmd_ctbm"``), so RotorPy's own rotor geometry does the mixing. It
flies cadc's own plan of its reference: RotorPy's ``flat_output`` is not used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cadc._typing import FloatArray
from cadc.controller import Command, Controller
from cadc.errors import ConfigError
from cadc.flags import StepFlag
from cadc.indices import PHI, THETA
from cadc.interop import require
from cadc.models.rotation import body_rates_to_euler_rates, euler_rate_matrix, rotation_matrix
from cadc.params import QuadrotorParams
from cadc.settings import InnerSettings, MpcSettings

__all__ = [
    "FLIP",
    "RotorpyController",
    "RotorpyFlight",
    "RotorpyReference",
    "euler_from_rotation",
    "fly",
    "params_from_rotorpy",
    "state_from_rotorpy",
    "state_to_rotorpy",
]

#: The half turn about x that maps RotorPy's z-up world and FLU body onto NED and FRD
FLIP = np.diag([1.0, -1.0, -1.0])

_REQUIRED = ("mass", "Ixx", "Iyy", "Izz", "k_eta", "k_m", "rotor_speed_max", "rotor_pos")


def euler_from_rotation(R: FloatArray) -> FloatArray:
    """``[phi, theta, psi]`` [rad] of a body -> NED rotation ``R = Ry(theta) Rx(phi) Rz(psi)``.

    Parameters
    ----------
    R : (3, 3) ndarray
        The rotation matrix, body -> NED.
    """
    phi = math.asin(max(-1.0, min(1.0, -R[1, 2])))
    theta = math.atan2(R[0, 2], R[2, 2])
    psi = math.atan2(R[1, 0], R[1, 1])
    return np.array([phi, theta, psi])


def state_from_rotorpy(state: Mapping[str, Any]) -> FloatArray:
    """RotorPy's state dict (``x``, ``v``, ``q`` [i, j, k, w], ``w``) -> cadc's state (12,).

    Parameters
    ----------
    state : mapping
        RotorPy's state (world z-up, body forward-left-up).
    """
    x = np.empty(12)
    x[0:3] = FLIP @ np.asarray(state["x"], dtype=float)
    x[3:6] = FLIP @ np.asarray(state["v"], dtype=float)
    R = FLIP @ Rotation.from_quat(np.asarray(state["q"], dtype=float)).as_matrix() @ FLIP
    eta = euler_from_rotation(R)
    x[6:9] = eta
    x[9:12] = body_rates_to_euler_rates(eta, FLIP @ np.asarray(state["w"], dtype=float))
    return x


def state_to_rotorpy(x: FloatArray) -> dict[str, FloatArray]:
    """cadc's state (12,) -> RotorPy's ``x``, ``v``, ``q`` [i, j, k, w], ``w`` (the inverse).

    Parameters
    ----------
    x : (12,) ndarray
        cadc's state (NED, FRD, Euler angles).
    """
    x = np.asarray(x, dtype=float)
    R = FLIP @ rotation_matrix(x[6:9]) @ FLIP
    return {
        "x": FLIP @ x[0:3],
        "v": FLIP @ x[3:6],
        "q": Rotation.from_matrix(R).as_quat(),
        "w": FLIP @ (euler_rate_matrix(x[6:9]) @ x[9:12]),
    }


def params_from_rotorpy(quad_params: Mapping[str, Any], gravity: float = 9.81) -> QuadrotorParams:
    """cadc's vehicle model from a RotorPy parameter dict (``rotorpy.vehicles.*_params``).

    cadc's mixing is the + layout of eq. (2) with arm ``l``. For an X layout (rotors at 45 deg,
    RotorPy's Hummingbird and Crazyflie), ``l = sqrt(2) d`` gives the + model the X frame's
    roll and pitch torque per unit of differential rotor speed squared (d: hub distance), so
    the model's torque-to-rotor map is right about hover; its rotor limits are then those of a
    + frame (the X frame can reach more roll and pitch torque). Drag, rotor drag and the motor
    lag are not in cadc's model: the disturbance observer takes them as disturbance.

    Raises ConfigError naming the key when one is missing, non-finite or not what cadc models
    (off-diagonal inertia, a rotor count other than 4, rotors not in the body plane).

    Parameters
    ----------
    quad_params : mapping
        A RotorPy parameter dict.
    gravity : float
        [m/s^2] g, which RotorPy's dict does not hold.
    """
    missing = [k for k in _REQUIRED if k not in quad_params]
    if missing:
        raise ConfigError(f"quad_params: missing key(s) {missing} (a rotorpy.vehicles dict)")
    for key in ("Ixy", "Ixz", "Iyz"):
        if abs(float(quad_params.get(key, 0.0))) > 0.0:
            raise ConfigError(f"quad_params.{key}: cadc models a diagonal inertia, got {key} != 0")
    if int(quad_params.get("num_rotors", 4)) != 4:
        raise ConfigError(
            f"quad_params.num_rotors: cadc models 4 rotors, got {quad_params['num_rotors']}"
        )
    pos = np.array([np.asarray(v, dtype=float) for v in quad_params["rotor_pos"].values()])
    if pos.shape != (4, 3) or not np.all(np.isfinite(pos)) or np.any(np.abs(pos[:, 2]) > 1e-9):
        raise ConfigError(
            "quad_params.rotor_pos: expected 4 finite hub positions in the body plane"
        )
    d = float(np.mean(np.linalg.norm(pos[:, :2], axis=1)))
    angles = np.degrees(np.arctan2(pos[:, 1], pos[:, 0])) % 90.0
    x_layout = bool(np.all(np.abs(angles - 45.0) < 1.0))
    return QuadrotorParams(
        mass=float(quad_params["mass"]),
        inertia=(float(quad_params["Ixx"]), float(quad_params["Iyy"]), float(quad_params["Izz"])),
        arm_length=math.sqrt(2.0) * d if x_layout else d,
        thrust_coefficient=float(quad_params["k_eta"]),
        torque_coefficient=float(quad_params["k_m"]),
        max_rotor_speed=float(quad_params["rotor_speed_max"]),
        gravity=gravity,
    )


class RotorpyReference:
    """A cadc (NED) reference as a RotorPy trajectory: ``update(t)`` -> flat-output dict in
    RotorPy's frame (position and yaw; derivatives by central differences). RotorPy logs it
    and checks the flight against it; the cadc controller plans from the reference itself.

    Parameters
    ----------
    reference : Reference or object
        A scenario's reference, or an object with ``evaluate_many``.
    h : float
        [s] step of the central differences.
    """

    def __init__(self, reference: Any, h: float = 1e-3) -> None:
        self.reference = reference
        self.h = h

    def update(self, t: float) -> dict[str, Any]:
        """The flat outputs at ``t`` in RotorPy's frame.

        Parameters
        ----------
        t : float
            [s] time.
        """
        h = self.h
        y = self.reference.evaluate_many(np.array([t - h, t, t + h]))
        pos = FLIP @ y[1, :3]
        vel = FLIP @ (y[2, :3] - y[0, :3]) / (2 * h)
        acc = FLIP @ (y[2, :3] - 2 * y[1, :3] + y[0, :3]) / h**2
        return {
            "x": pos, "x_dot": vel, "x_ddot": acc, "x_dddot": np.zeros(3),
            "x_ddddot": np.zeros(3), "yaw": -float(y[1, 3]),
            "yaw_dot": -float(y[2, 3] - y[0, 3]) / (2 * h), "yaw_ddot": 0.0,
        }  # fmt: skip


class RotorpyController:
    """cadc's controller behind RotorPy's interface (use ``control_abstraction="cmd_ctbm"``).

    ``update`` never raises: a state it cannot read is a rejected measurement (NaN), as in
    cadc's simulator. ``commands`` keeps every :class:`~cadc.controller.Command`.

    Parameters
    ----------
    quad_params : dict
        RotorPy's vehicle parameters (:func:`params_from_rotorpy`).
    reference : Reference or object
        A scenario's reference (NED, as cadc's scenarios) or an object with ``evaluate_many``.
    dt : float
        [s] RotorPy's step, ``1 / sim_rate``; divides ``mpc.replan_interval``.
    mpc : MpcSettings, optional
        The outer loop (cadc's defaults).
    inner : InnerSettings, optional
        Default: CHADC with gains synthesised for the vehicle.
    """

    def __init__(
        self,
        quad_params: Mapping[str, Any],
        reference: Any,
        dt: float,
        *,
        mpc: MpcSettings | None = None,
        inner: InnerSettings | None = None,
    ) -> None:
        self.params = params_from_rotorpy(quad_params)
        inner = inner if inner is not None else InnerSettings(gains="synthesize")
        self.controller = Controller(
            self.params, mpc if mpc is not None else MpcSettings(), inner, reference, dt
        )
        # RotorPy's own allocation, to report the motor speeds that ctbm will ask for
        pos = np.array([np.asarray(v, dtype=float) for v in quad_params["rotor_pos"].values()])
        k = float(quad_params["k_m"]) / float(quad_params["k_eta"])
        f_to_tm = np.vstack([
            np.ones(4), np.cross(pos, [0.0, 0.0, 1.0])[:, :2].T,
            k * np.asarray(quad_params["rotor_directions"], dtype=float),
        ])  # fmt: skip
        self._tm_to_f = np.linalg.inv(f_to_tm)
        self._k_eta = float(quad_params["k_eta"])
        self.commands: list[Command] = []
        self.states: list[FloatArray] = []

    def update(self, t: float, state: Mapping[str, Any], flat_output: Any = None) -> dict[str, Any]:
        """RotorPy's controller step: its state dict -> ``cmd_thrust`` [N], ``cmd_moment``
        (3,) [N m, FLU body], ``cmd_q`` [i, j, k, w] (the reference attitude), ``cmd_w``,
        ``cmd_motor_speeds`` and ``cmd_motor_thrusts`` (RotorPy's allocation).

        Parameters
        ----------
        t : float
            [s] RotorPy's time.
        state : mapping
            RotorPy's state dict; one it cannot read is a rejected measurement.
        flat_output : dict, optional
            RotorPy's reference; unused (cadc plans from its own reference).
        """
        try:
            x = state_from_rotorpy(state)
        except Exception:  # a malformed state dict: a rejected measurement, never a crash
            x = np.full(12, np.nan)
        cmd = self.controller.update(t, x)
        self.commands.append(cmd)
        self.states.append(x)
        moment = FLIP @ cmd.torques
        thrusts = self._tm_to_f @ np.array([cmd.thrust, *moment])
        speeds = np.sign(thrusts) * np.sqrt(np.abs(thrusts) / self._k_eta)
        ref = state_to_rotorpy(cmd.x_ref) if np.all(np.isfinite(cmd.x_ref)) else None
        return {
            "cmd_thrust": cmd.thrust,
            "cmd_moment": moment,
            "cmd_q": ref["q"] if ref else np.array([0.0, 0.0, 0.0, 1.0]),
            "cmd_w": ref["w"] if ref else np.zeros(3),
            "cmd_v": ref["v"] if ref else np.zeros(3),
            "cmd_motor_thrusts": thrusts,
            "cmd_motor_speeds": speeds,
        }


@dataclass(frozen=True)
class RotorpyFlight:
    """A RotorPy flight of cadc: arrays over the steps; NED/FRD and cadc's Euler angles.

    Attributes
    ----------
    t : (n,) ndarray
        [s] time of each step.
    x, x_ref : (n, 12) ndarray
        The state as cadc reads it, and the reference state the inner loop followed.
    y_ref : (n, 4) ndarray
        The user's reference ``[x, y, z, psi]``.
    flags : (n,) ndarray
        :class:`~cadc.flags.StepFlag` bits.
    exit_status : str
        RotorPy's exit status.
    non_finite_commands : int
        Steps whose command was not finite.
    extras : dict
        The vehicle model, the number of re-plans and of failed ones.
    """

    t: FloatArray  # (n,) [s]
    x: FloatArray  # (n, 12) state as cadc reads it
    x_ref: FloatArray  # (n, 12) the reference state the inner loop followed
    y_ref: FloatArray  # (n, 4) the user's reference [x, y, z, psi]
    flags: np.ndarray  # (n,) StepFlag bits
    exit_status: str
    non_finite_commands: int
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def tracking_rmse_m(self) -> float:
        """[m] RMS distance to the user's reference position."""
        e = self.x[:, 0:3] - self.y_ref[:, 0:3]
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    @property
    def plan_rmse_m(self) -> float:
        """[m] RMS distance to the MPC's plan (what the inner loop was asked to follow)."""
        e = self.x[:, 0:3] - self.x_ref[:, 0:3]
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

    @property
    def max_tilt_deg(self) -> float:
        """[deg] largest angle between the body's thrust axis and the vertical."""
        c = np.cos(self.x[:, PHI]) * np.cos(self.x[:, THETA])
        return float(np.degrees(np.max(np.arccos(np.clip(c, -1.0, 1.0)))))

    @property
    def measurement_rejections(self) -> int:
        return int(np.count_nonzero(self.flags & int(StepFlag.MEASUREMENT_REJECTED)))


def fly(
    quad_params: Mapping[str, Any],
    reference: Any,
    duration: float,
    *,
    wind: Any = None,
    sim_rate: float = 200.0,
    mpc: MpcSettings | None = None,
    inner: InnerSettings | None = None,
    initial_state: FloatArray | None = None,
    aero: bool = True,
) -> RotorpyFlight:
    """Fly cadc in RotorPy's simulator (``rotorpy.environments.Environment``, its Multirotor
    with aerodynamics and motor lag, ``cmd_ctbm``) for ``duration`` seconds.

    Parameters
    ----------
    quad_params : mapping
        RotorPy's vehicle parameters (``rotorpy.vehicles.*_params``).
    reference : Reference or object
        NED, as cadc's scenarios.
    duration : float
        [s] flight time.
    wind : object, optional
        A RotorPy wind profile (e.g. ``rotorpy.wind.default_winds.ConstantWind``); none by
        default.
    sim_rate : float
        [Hz] RotorPy's step rate, which is also the controller's.
    mpc, inner : MpcSettings, InnerSettings, optional
        The outer and inner loops (defaults: cadc's; CHADC with gains for the vehicle).
    initial_state : (12,) ndarray, optional
        The cadc state to start from (hover at the origin by default).
    aero : bool
        RotorPy's aerodynamics (frame and rotor drag) on.
    """
    require("rotorpy", "rotorpy")
    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.world import World

    dt = 1.0 / float(sim_rate)
    ctl = RotorpyController(quad_params, reference, dt, mpc=mpc, inner=inner)
    x0 = np.zeros(12) if initial_state is None else np.asarray(initial_state, dtype=float)
    hover = math.sqrt(ctl.params.hover_thrust / (4.0 * float(quad_params["k_eta"])))
    start = {**state_to_rotorpy(x0), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    vehicle = Multirotor(
        quad_params, initial_state=start, control_abstraction="cmd_ctbm", aero=aero
    )
    ts = np.arange(0.0, duration, dt)
    y = np.asarray(reference.evaluate_many(ts), dtype=float)
    lo = np.min(FLIP @ y[:, :3].T, axis=1) - 10.0
    hi = np.max(FLIP @ y[:, :3].T, axis=1) + 10.0
    world = World.empty([lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
    env = Environment(
        vehicle=vehicle, controller=ctl, trajectory=RotorpyReference(reference), wind_profile=wind,
        world=world, sim_rate=sim_rate,
    )  # fmt: skip
    result = env.run(t_final=duration, terminate=False, plot=False, animate_bool=False)
    cmds = ctl.commands
    n = len(cmds)
    t = np.asarray(result["time"], dtype=float)[:n]
    non_finite = sum(
        1 for c in cmds if not (np.all(np.isfinite(c.rotor_speeds)) and math.isfinite(c.thrust)
                                and np.all(np.isfinite(c.torques)))
    )  # fmt: skip
    return RotorpyFlight(
        t=t,
        x=np.array(ctl.states),
        x_ref=np.array([c.x_ref for c in cmds]),
        y_ref=np.asarray(reference.evaluate_many(t), dtype=float),
        flags=np.array([int(c.flags) for c in cmds]),
        exit_status=str(result["exit"].value),
        non_finite_commands=non_finite,
        extras={"params": ctl.params, "replans": ctl.controller.mpc.stats.solves,
                "mpc_failures": ctl.controller.mpc.stats.failures},
    )  # fmt: skip
