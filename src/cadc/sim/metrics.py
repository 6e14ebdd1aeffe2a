"""Metrics of a run (docs/reference/cli.md), computed from its time series, as one frozen typed
object.

:class:`Metrics` holds what ``metrics.json`` holds (:meth:`Metrics.to_dict` gives its keys, units
in the names, angles in degrees); ``metrics["key"]`` reads a top-level entry as in that file.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.flags import FLAG_RECOVERY, FLAG_SATURATED
from cadc.indices import PHI, POS, THETA, THRUST
from cadc.outer.rows import constraint_violation_max
from cadc.params import QuadrotorParams
from cadc.settings import MpcSettings

#: rows per block where the metrics reduce a long log
_BLOCK = 65536

#: [m] a disturbance event has recovered when the tracking error is back below this
RECOVERY_THRESHOLD_M = 0.05


@dataclass(frozen=True, slots=True)
class RollPitch:
    """A roll and a pitch value [deg]."""

    roll: float
    pitch: float


@dataclass(frozen=True, slots=True)
class TimeStats:
    """Median, 99th percentile and maximum of a set of durations [µs]."""

    median: float
    p99: float
    max: float

    @classmethod
    def of(cls, times_s: FloatArray) -> TimeStats:
        """Statistics of durations given in seconds (zeros when there are none)."""
        if times_s.size == 0:
            return cls(0.0, 0.0, 0.0)
        us = times_s * 1e6
        return cls(float(np.median(us)), float(np.percentile(us, 99)), float(np.max(us)))


@dataclass(frozen=True, slots=True)
class MpcEvent:
    """A re-plan that did not return a fresh optimal plan: when, its status, what happened."""

    time_s: float
    status: str
    detail: str


@dataclass(frozen=True, slots=True)
class MpcFallbacks:
    """Failed re-plans by what was flown instead: the previous plan, or a hover-and-hold plan."""

    previous: int = 0
    hold: int = 0


@dataclass(frozen=True, slots=True)
class MpcMetrics:
    """The outer loop's re-plans: how many, how many failed, their solve times, the events."""

    solves: int
    failures: int
    solve_time_us: TimeStats
    events: tuple[MpcEvent, ...]
    relaxed: int = 0  # re-plans solved with the rows on the fixed control points relaxed
    fallbacks: MpcFallbacks = MpcFallbacks()
    start_violation_max: float = 0.0  # [m/s^2] largest start outside set (20), projected
    slack_max: float = 0.0  # [m/s^2] largest relaxation of a relaxed re-plan
    eased: int = 0  # relaxed re-plans flown from an eased start (its jerk and snap scaled down)
    ease_failed: int = 0  # failed re-plans whose eased re-solve failed (a fallback was flown)


@dataclass(frozen=True, slots=True)
class DisturbanceEvent:
    """Per change of the disturbance: the peak tracking error until the next change [m], and the
    time after the change until the error is back below the threshold for good [s] (``None``:
    not recovered before the next change or the end)."""

    time_s: float
    peak_tracking_error_m: float
    recovery_time_s: float | None


def disturbance_events(
    t: FloatArray, tracking_err: FloatArray, event_times: Sequence[float]
) -> tuple[DisturbanceEvent, ...]:
    """Per change of the disturbance: peak tracking error until the next change, and the time
    after the change until the error is back below :data:`RECOVERY_THRESHOLD_M` for good."""
    out = []
    edges = [*sorted(set(event_times)), float("inf")]
    for start, stop in itertools.pairwise(edges):
        sel = (t >= start) & (t < stop)
        if not np.any(sel):
            continue
        err, tt = tracking_err[sel], t[sel]
        above = np.nonzero(err > RECOVERY_THRESHOLD_M)[0]
        recovery = 0.0 if above.size == 0 else float(tt[above[-1]] - start + (t[1] - t[0]))
        recovered = above.size == 0 or above[-1] < err.size - 1
        out.append(
            DisturbanceEvent(
                time_s=float(start),
                peak_tracking_error_m=float(err.max()),
                recovery_time_s=recovery if recovered else None,
            )
        )
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Metrics(Mapping[str, Any]):
    """The metrics of a run (docs/reference/cli.md): ``position_*`` against the user's reference,
    ``tracking_*`` against the MPC's plan, ``reference_*`` of the plan on the dt grid.

    Read-only; as a mapping it reads the entries of :meth:`to_dict` (``metrics["mpc"]`` is a
    dict there, ``metrics.mpc`` the typed object).
    """

    scenario: str
    controller: str
    status: str
    duration_s: float
    simulated_s: float
    position_rmse_m: float
    position_error_max_m: float
    final_position_error_m: float
    tracking_rmse_m: float
    tracking_error_max_m: float
    attitude_max_deg: RollPitch
    reference_attitude_max_deg: RollPitch
    reference_attitude_min_deg: RollPitch
    attitude_tracking_error_max_deg: RollPitch
    attitude_envelope_excess_deg: float
    tilt_within_bound_fraction: float
    recovery_fraction: float
    reference_constraint_violation: float
    thrust_range_n: tuple[float, float]
    rotor_saturation_fraction: float
    mpc: MpcMetrics
    disturbance_events: tuple[DisturbanceEvent, ...]
    wall_time_s: float
    realtime_factor: float | None
    engine: str

    def to_dict(self) -> dict[str, Any]:
        """The ``metrics.json`` dictionary (nested dicts and lists, in the file's key order)."""
        out: dict[str, Any] = _plain(self)
        return out

    def __getitem__(self, key: str) -> Any:
        if key not in _FIELDS:
            raise KeyError(key)
        return _plain(getattr(self, key))

    def __iter__(self) -> Iterator[str]:
        return iter(_FIELDS)

    def __len__(self) -> int:
        return len(_FIELDS)


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    return obj


_FIELDS = tuple(f.name for f in dataclasses.fields(Metrics))


def _distance(a: FloatArray, b: FloatArray) -> FloatArray:
    """(k,) the distance between the rows of two (k, 3) arrays: ``np.linalg.norm(a - b, axis=1)``
    bit for bit (the squares summed in column order), from (k,) temporaries, not (k, 3) ones."""
    if a.shape != b.shape or a.shape[1:] != (3,):
        raise ValueError(f"distance: expected two (k, 3) arrays, got {a.shape} and {b.shape}")
    d = np.subtract(a[:, 0], b[:, 0])
    acc = d * d
    for j in (1, 2):
        np.subtract(a[:, j], b[:, j], out=d)
        acc += np.multiply(d, d, out=d)
    return np.sqrt(acc, out=acc)


#: np.degrees' factor (its loop multiplies by 180 / pi, this double)
_DEG = 180.0 / math.pi
assert THETA == PHI + 1  # the pass reads roll and pitch as two neighbouring columns


@twin
def _max_nb(m, v):  # pragma: no cover - compiled
    """``max(m, v)`` as numpy's maximum reduces: a NaN, once met, stays."""
    if m != m:
        return m
    if v != v or v > m:
        return v
    return m


@twin
def _distance_nb(a, b, out):  # pragma: no cover - compiled
    """:func:`_distance` into ``out`` (k,), bit for bit (the same operations in the same order)."""
    for i in range(a.shape[0]):
        d = a[i, 0] - b[i, 0]
        acc = d * d
        d = a[i, 1] - b[i, 1]
        acc += d * d
        d = a[i, 2] - b[i, 2]
        acc += d * d
        out[i] = math.sqrt(acc)


@twin
def _attitude_pass_nb(x, x_ref, flags, tilt_rad, saturated, recovery, out):  # pragma: no cover
    """One pass over a flight's rows for :func:`compute_metrics`, the numbers of its numpy
    expressions bit for bit (maxima round nothing; NaN propagates as in ``np.max``). ``out``
    (9,): the largest ``|roll|``, ``|pitch|`` of ``x`` [deg], of ``x_ref``, of ``x - x_ref``;
    the rows with both within ``tilt_rad`` [rad], with the ``saturated`` flag, with the
    ``recovery`` flag (counts, as floats)."""
    n = x.shape[0]
    for j in range(6):
        out[j] = -1.0
    within = 0
    sat = 0
    rec = 0
    for i in range(n):
        for c in range(2):
            k = PHI + c
            out[c] = _max_nb(out[c], abs(x[i, k] * _DEG))
            out[2 + c] = _max_nb(out[2 + c], abs(x_ref[i, k] * _DEG))
            out[4 + c] = _max_nb(out[4 + c], abs((x[i, k] - x_ref[i, k]) * _DEG))
        a, b = abs(x[i, PHI]), abs(x[i, THETA])
        if a == a and b == b and max(a, b) <= tilt_rad:
            within += 1
        if flags[i] & saturated:
            sat += 1
        if flags[i] & recovery:
            rec += 1
    out[6], out[7], out[8] = within, sat, rec


def compute_metrics(
    *,
    scenario: str,
    controller: str,
    status: str,
    t: FloatArray,
    x: FloatArray,
    x_ref: FloatArray,
    y_ref: FloatArray,
    ref_accel: FloatArray,
    u_applied: FloatArray,
    flags: np.ndarray,
    duration_s: float,
    mpc_solve_times_s: FloatArray,
    mpc_failures: int,
    mpc_events: Sequence[tuple[float, str, str]],
    wall_time_s: float,
    mpc_stats: Any = None,
    mpc_settings: MpcSettings,
    params: QuadrotorParams,
    event_times: Sequence[float],
    engine: str,
) -> Metrics:
    """The metrics of a run from its time series (one row per inner step)."""
    # one compiled pass over the rows for the errors and the attitude's extrema: the numbers
    # of the numpy expressions they replace, bit for bit (tests/test_metrics.py)
    pos_err, trk_err = np.empty(len(x)), np.empty(len(x))
    _distance_nb(x[:, POS], y_ref[:, 0:3], pos_err)
    _distance_nb(x[:, POS], x_ref[:, POS], trk_err)
    ext = np.empty(9)
    tilt = math.radians(mpc_settings.max_tilt_deg)
    _attitude_pass_nb(x, x_ref, flags, tilt, FLAG_SATURATED, FLAG_RECOVERY, ext)
    deg = np.degrees

    def roll_pitch(f: Any, reduce: Any = np.max) -> RollPitch:
        return RollPitch(roll=float(reduce(f(PHI))), pitch=float(reduce(f(THETA))))

    att = RollPitch(roll=float(ext[0]), pitch=float(ext[1]))
    violation = max(
        constraint_violation_max(ref_accel[i : i + _BLOCK], mpc_settings, params)
        for i in range(0, max(len(ref_accel), 1), _BLOCK)
    )
    n = max(t.size, 1)
    simulated = float(t[-1] + (t[1] - t[0])) if t.size > 1 else 0.0

    return Metrics(
        scenario=scenario,
        controller=controller,
        status=status,
        duration_s=float(duration_s),
        simulated_s=simulated,
        position_rmse_m=float(np.sqrt(np.mean(pos_err**2))),
        position_error_max_m=float(pos_err.max()),
        final_position_error_m=float(pos_err[-1]),
        tracking_rmse_m=float(np.sqrt(np.mean(trk_err**2))),
        tracking_error_max_m=float(trk_err.max()),
        attitude_max_deg=att,
        reference_attitude_max_deg=RollPitch(roll=float(ext[2]), pitch=float(ext[3])),
        # a minimum may meet -0.0 and 0.0, whose order numpy's reduction decides: numpy's
        reference_attitude_min_deg=roll_pitch(lambda i: deg(x_ref[:, i]), np.min),
        attitude_tracking_error_max_deg=RollPitch(roll=float(ext[4]), pitch=float(ext[5])),
        attitude_envelope_excess_deg=float(
            max(max(att.roll, att.pitch) - mpc_settings.max_tilt_deg, 0.0)
        ),
        tilt_within_bound_fraction=float(int(ext[6]) / n),
        recovery_fraction=float(int(ext[8]) / n),
        reference_constraint_violation=violation,
        thrust_range_n=(float(u_applied[:, THRUST].min()), float(u_applied[:, THRUST].max())),
        rotor_saturation_fraction=float(int(ext[7]) / n),
        mpc=MpcMetrics(
            solves=int(mpc_solve_times_s.size),
            failures=int(mpc_failures),
            solve_time_us=TimeStats.of(mpc_solve_times_s),
            events=tuple(MpcEvent(float(a), str(b), str(c)) for a, b, c in mpc_events),
            **_mpc_extra(mpc_stats),
        ),
        disturbance_events=disturbance_events(t, trk_err, event_times),
        wall_time_s=float(wall_time_s),
        realtime_factor=float(simulated / wall_time_s) if wall_time_s > 0 else None,
        engine=engine,
    )


def _mpc_extra(stats: Any) -> dict[str, Any]:
    """The MpcMetrics fields read from a :class:`cadc.outer.mpc.MpcStats` (none: defaults)."""
    if stats is None:
        return {}
    return {
        "relaxed": int(stats.relaxed),
        "fallbacks": MpcFallbacks(int(stats.fallbacks_previous), int(stats.fallbacks_hold)),
        "start_violation_max": float(stats.start_violation_max),
        "slack_max": float(stats.slack_max),
        "eased": int(stats.eased),
        "ease_failed": int(stats.ease_failed),
    }
