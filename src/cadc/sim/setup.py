"""What both engines start from: gains, the inner controller, the plant, the run's limits."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cadc._typing import BoolArray, FloatArray, IntArray
from cadc.flags import FLAG_SATURATED
from cadc.indices import POS

# the inner controller's construction lives with the inner loop (cadc.Controller shares it)
from cadc.inner.build import build_inner_controller as build_inner_controller
from cadc.inner.build import resolve_gains as resolve_gains
from cadc.models.actuators import rotor_speeds_squared
from cadc.models.drag import DragModel, rotor_positions
from cadc.models.plants import NominalPlant, Plant, RigidBodyPlant
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.result import StepLog
from cadc.world import draw_world

#: [m] the run is declared diverged when the vehicle is this far from the plan
DIVERGED_TRACKING_M = 25.0
#: [rad] ... or when roll or pitch pass this angle (eq. 6 and Psi are meaningless beyond)
DIVERGED_TILT_RAD = float(np.radians(85.0))


def build_plant(scenario: Scenario, drag: DragModel | None = None) -> Plant:
    """The numpy engine's plant, with ``drag`` (``[plant.drag]`` as arrays) if any."""
    params = scenario.plant_params()
    x0 = scenario.initial_state()
    if scenario.plant.model == "rigid-body":
        return RigidBodyPlant(params, x0, drag)
    return NominalPlant(params, x0, drag)


def disturbance_event_times(scenario: Scenario) -> list[float]:
    """Times at which the disturbance changes (starts and stops) within the run."""
    out = []
    for d in scenario.disturbances:
        start = float(d.start)
        out.append(start)
        stop = getattr(d, "stop", None)
        if stop is None and hasattr(d, "duration"):
            stop = start + float(d.duration)
        if stop is not None:
            out.append(float(stop))
    return sorted(t for t in set(out) if 0.0 <= t < scenario.duration)


class World(NamedTuple):
    """What the real world adds to the plant side of the loop (docs/real-world.md), as arrays for
    both
    engines; every random number is drawn here, before the flight (:func:`cadc.world.draw_world`).

    ``sensing``: the controllers see :func:`~cadc.models.sensors.sensor_reading` (noise (n, 12),
    bias (12,), dropped (n,), channel faults (n, 12), delay) instead of the true state.
    ``motors``: first-order rotor speeds (tau, min/max speed) and per-rotor thrust scales (base
    (4,), rotor faults). ``windy``: mean wind at 20 ft (3,) with shear, Dryden turbulence (w20,
    airspeed floor, white noise (n + 1, 5)). ``drag_on``: the plant's drag. Absent tables give
    ``False`` flags and the loop flies exactly as without them.
    """

    sensing: bool
    noise: FloatArray
    bias: FloatArray
    dropped: BoolArray
    faults: FloatArray
    delay: int
    motors: bool
    tau: float
    min_speed: float
    max_speed: float
    base_scale: FloatArray
    fault_rotor: IntArray
    fault_at: FloatArray
    fault_scale: FloatArray
    windy: bool
    mean20: FloatArray
    shear: bool
    w20: float
    min_airspeed: float
    turbulent: bool
    turbulence: FloatArray
    drag_on: bool
    drag: DragModel
    qp_failures: BoolArray


def build_world(scenario: Scenario) -> World:
    """The :class:`World` of a scenario: its tables as arrays and its random draws (``seed``)."""
    n = scenario.n_steps
    n_replans = -(-n // scenario.steps_per_replan)
    draws = draw_world(
        scenario.seed, n, n_replans, scenario.wind, scenario.sensors, scenario.faults
    )
    sensors, faults, wind = scenario.sensors, scenario.faults, scenario.wind
    motors, drag = scenario.plant.motors, scenario.plant.drag
    plant = scenario.plant_params()
    rotor_faults = faults.rotor_arrays() if faults is not None else (
        np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    )  # fmt: skip
    channel = draws.channel_faults
    sensing = sensors is not None or (channel is not None and faults is not None
                                      and faults.nan_probability > 0.0)  # fmt: skip
    zeros12 = np.zeros((n if sensing else 1, 12))
    return World(
        sensing=sensing,
        noise=draws.sensor_noise if draws.sensor_noise is not None else zeros12,
        bias=sensors.bias() if sensors is not None else np.zeros(12),
        dropped=(
            draws.dropped if draws.dropped is not None else np.zeros(len(zeros12), dtype=bool)
        ),
        faults=channel if channel is not None and sensing else zeros12,
        delay=sensors.delay_steps if sensors is not None else 0,
        motors=motors is not None or rotor_faults[0].size > 0,
        tau=motors.time_constant if motors is not None else 0.0,
        min_speed=motors.min_speed if motors is not None else 0.0,
        max_speed=float(
            motors.max_speed if motors is not None and motors.max_speed else plant.max_rotor_speed
        ),
        base_scale=np.asarray(motors.thrust_scale if motors is not None else (1.0,) * 4, float),
        fault_rotor=rotor_faults[0],
        fault_at=rotor_faults[1],
        fault_scale=rotor_faults[2],
        windy=wind is not None,
        mean20=np.asarray(wind.mean if wind is not None else (0.0, 0.0, 0.0), float),
        shear=wind is not None and wind.shear == "log",
        w20=wind.w20_mps if wind is not None else 0.0,
        min_airspeed=wind.min_airspeed if wind is not None else 1.0,
        turbulent=draws.turbulence is not None,
        turbulence=draws.turbulence if draws.turbulence is not None else np.zeros((1, 5)),
        drag_on=drag is not None,
        drag=DragModel(
            np.asarray(drag.parasitic if drag else (0.0,) * 3, float),
            np.asarray(drag.rotor if drag else (0.0,) * 3, float),
            rotor_positions(plant.arm_length),
        ),
        qp_failures=(
            draws.qp_failures if draws.qp_failures is not None else np.zeros(n_replans, bool)
        ),
    )


def empty_world(n_steps: int) -> World:
    """A :class:`World` with no table (the paper's ideal world), typed as :func:`build_world`'s."""
    return World(
        False, np.zeros((1, 12)), np.zeros(12), np.zeros(1, dtype=bool), np.zeros((1, 12)), 0,
        False, 0.0, 0.0, 1.0, np.ones(4), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0),
        False, np.zeros(3), False, 0.0, 1.0, False, np.zeros((1, 5)),
        False, DragModel(np.zeros(3), np.zeros(3), np.zeros((4, 3))), np.zeros(n_steps, bool),
    )  # fmt: skip


def hover_rotor_speeds(params: QuadrotorParams) -> FloatArray:
    """(4,) [rad/s] the rotor speeds that hold ``params``' vehicle in hover (motors start there)."""
    wrench = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    return np.sqrt(np.maximum(rotor_speeds_squared(wrench, params), 0.0))


#: [s] the window before a divergence in which sustained rotor saturation is looked for
AUTHORITY_WINDOW_S = 0.2
#: fraction of the window's steps with a saturated rotor that counts as sustained
AUTHORITY_SATURATED_FRACTION = 0.5


def authority_verdict(log: StepLog, k_end: int, dt: float) -> str | None:
    """Why a run diverged, when the rotors could not have prevented it; else None.

    Beyond authority: in the :data:`AUTHORITY_WINDOW_S` before the divergence at step
    ``k_end``, a rotor was saturated in at least :data:`AUTHORITY_SATURATED_FRACTION` of the
    steps while the tracking error grew. The message names the axis the error grew along.
    """
    k0 = max(k_end - max(round(AUTHORITY_WINDOW_S / dt), 2), 0)
    flags = log.flags[k0:k_end]
    if flags.size < 2:
        return None
    saturated = float(np.count_nonzero(flags & FLAG_SATURATED)) / flags.size
    err = log.x[k0:k_end, POS] - log.x_ref[k0:k_end, POS]
    size = np.linalg.norm(err, axis=1)
    if not (np.isfinite(size).all() and saturated >= AUTHORITY_SATURATED_FRACTION):
        return None
    if size[-1] <= size[0]:
        return None  # the error did not grow: saturation alone is not a verdict
    axis = "xyz"[int(np.argmax(np.abs(err[-1])))]
    return (
        f"beyond authority at t = {k_end * dt:.3f} s: the rotors were saturated in "
        f"{100.0 * saturated:.0f}% of the last {(k_end - k0) * dt:.1f} s while the tracking "
        f"error grew from {size[0]:.2f} m to {size[-1]:.1f} m, along {axis}: saturated axis "
        f"{axis}: the manoeuvre or the disturbance exceeds what the rotors can balance"
    )
