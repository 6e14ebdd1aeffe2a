"""Metrics recomputed independently: from the written ``log.csv`` with plain numpy, and
``disturbance_events`` on hand-built error traces whose answers are known in closed form."""

from __future__ import annotations

import dataclasses
import inspect
import json

import numpy as np
import pytest

from cadc import QuadrotorParams, load_scenario
from cadc.scenario import Scenario
from cadc.settings import MpcSettings
from cadc.sim import simulate
from cadc.sim.metrics import RECOVERY_THRESHOLD_M, compute_metrics
from cadc.sim.metrics import disturbance_events as _disturbance_events

SATURATED = 4  # the documented flag bit (README: flags column of log.csv)


def _as_dict(m):
    return m.to_dict() if hasattr(m, "to_dict") else m


def disturbance_events(t, err, times):
    """The events as the dicts of metrics.json (the function may return typed records)."""
    out = []
    for e in _disturbance_events(t, err, times):
        out.append(dataclasses.asdict(e) if dataclasses.is_dataclass(e) else e)
    return out


def _run_and_write(out):
    """A 10 s square: disturbance on at 1 s and off at 3 s (not recovered before 3 s: the
    recovery takes about 4 s), then a recovery after the switch-off within the run."""
    raw = load_scenario("paper-square").model_dump()
    raw["duration"] = 10.0
    raw["disturbances"] = [
        {"kind": "step", "start": 1.0, "stop": 3.0, "force": [1.0, 1.0, 1.0],
         "torque": [0.1, -0.1, 0.1]},
    ]  # fmt: skip
    sc = Scenario.model_validate(raw)
    r = simulate(sc)
    r.write_csv(out / "log.csv")
    r.write_metrics(out / "metrics.json")
    return sc, r


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("metrics")
    sc, r = _run_and_write(root)
    log = np.genfromtxt(root / "log.csv", delimiter=",", names=True)
    metrics = json.loads((root / "metrics.json").read_text())
    return sc, r, log, metrics


def _cols(log, prefix, names):
    return np.column_stack([log[prefix + n] for n in names])


def test_rmse_and_maxima_from_the_log(written):
    sc, r, log, m = written
    assert r.ok and m == json.loads(json.dumps(m))
    t = log["time"]
    assert t.size == sc.n_steps
    pos = _cols(log, "", ("x", "y", "z"))
    ref = _cols(log, "ref_", ("x", "y", "z"))
    trk = np.sqrt(((pos - ref) ** 2).sum(axis=1))
    # the user's reference is not in the log: evaluate it at the logged times
    user = np.asarray(sc.reference.evaluate_many(t))[:, 0:3]
    perr = np.sqrt(((pos - user) ** 2).sum(axis=1))
    rtol = 1e-6  # the log is written with 9 significant digits
    assert m["tracking_rmse_m"] == pytest.approx(np.sqrt(np.mean(trk**2)), rel=rtol)
    assert m["tracking_error_max_m"] == pytest.approx(trk.max(), rel=rtol)
    assert m["position_rmse_m"] == pytest.approx(np.sqrt(np.mean(perr**2)), rel=rtol)
    assert m["position_error_max_m"] == pytest.approx(perr.max(), rel=rtol)
    assert m["final_position_error_m"] == pytest.approx(perr[-1], rel=1e-5)
    # an RMSE is not a mean: on this run they differ by far more than the tolerance
    assert abs(np.sqrt(np.mean(trk**2)) - trk.mean()) > 1e-3 * trk.mean()
    assert m["simulated_s"] == pytest.approx(t[-1] + (t[1] - t[0]), rel=1e-12)


def test_attitude_thrust_and_saturation_from_the_log(written):
    _, _, log, m = written
    att = np.degrees(_cols(log, "", ("phi", "theta")))
    ref = np.degrees(_cols(log, "ref_", ("phi", "theta")))
    for i, axis in enumerate(("roll", "pitch")):
        assert m["attitude_max_deg"][axis] == pytest.approx(np.abs(att[:, i]).max(), rel=1e-6)
        assert m["reference_attitude_max_deg"][axis] == pytest.approx(
            np.abs(ref[:, i]).max(), rel=1e-6
        )
        assert m["reference_attitude_min_deg"][axis] == pytest.approx(ref[:, i].min(), rel=1e-6)
        assert m["attitude_tracking_error_max_deg"][axis] == pytest.approx(
            np.abs(att[:, i] - ref[:, i]).max(), rel=1e-5, abs=1e-9
        )
    excess = max(np.abs(att).max() - 45.0, 0.0)
    assert m["attitude_envelope_excess_deg"] == pytest.approx(excess, abs=1e-9)
    thrust = log["applied_thrust"]
    assert m["thrust_range_n"] == pytest.approx([thrust.min(), thrust.max()], rel=1e-6)
    sat = (log["flags"].astype(np.int64) & SATURATED) != 0
    assert m["rotor_saturation_fraction"] == pytest.approx(sat.mean(), abs=1e-12)


def _events_by_hand(t, err, event_times):
    """A second implementation: walk each window backwards to the last sample above."""
    dt = t[1] - t[0]
    out = []
    edges = sorted(set(event_times))
    for i, start in enumerate(edges):
        stop = edges[i + 1] if i + 1 < len(edges) else np.inf
        idx = [k for k in range(t.size) if start <= t[k] < stop]
        if not idx:
            continue
        peak = max(err[k] for k in idx)
        last_above = None
        for k in reversed(idx):
            if err[k] > RECOVERY_THRESHOLD_M:
                last_above = k
                break
        if last_above is None:
            rec = 0.0
        elif last_above == idx[-1]:
            rec = None  # still above at the end of its window
        else:
            rec = t[last_above] + dt - start
        out.append((start, peak, rec))
    return out


def test_disturbance_events_from_the_log(written):
    _, _, log, m = written
    t = log["time"]
    trk = np.sqrt(
        ((_cols(log, "", ("x", "y", "z")) - _cols(log, "ref_", ("x", "y", "z"))) ** 2).sum(axis=1)
    )
    expected = _events_by_hand(t, trk, [1.0, 3.0])
    events = m["disturbance_events"]
    assert [e["time_s"] for e in events] == [1.0, 3.0]
    # the first window ends with the error still above 5 cm: not recovered
    assert events[0]["recovery_time_s"] is None and expected[0][2] is None
    assert events[1]["recovery_time_s"] is not None
    for e, (start, peak, rec) in zip(events, expected, strict=True):
        assert e["time_s"] == start
        assert e["peak_tracking_error_m"] == pytest.approx(peak, rel=1e-6)
        if rec is None:
            assert e["recovery_time_s"] is None
        else:
            assert e["recovery_time_s"] == pytest.approx(rec, abs=1.5e-3)
    assert 0.05 < events[0]["peak_tracking_error_m"] < 1.0


# ------------------------------------------------------------- disturbance_events by hand

DT = 0.01
T = np.arange(100) * DT  # 0 .. 0.99 s


def test_events_closed_form():
    err = np.zeros(T.size)
    err[20:30] = 0.2  # after the change at 0.2 s: above until 0.29 s, recovered at 0.30 s
    err[25] = 0.4
    err[60:] = 0.1  # after the change at 0.5 s: above from 0.6 s to the end: not recovered
    ev = disturbance_events(T, err, [0.5, 0.2, 0.2, 5.0])  # unsorted, duplicate, beyond the run
    assert len(ev) == 2
    assert ev[0]["time_s"] == 0.2 and ev[1]["time_s"] == 0.5
    assert ev[0]["peak_tracking_error_m"] == 0.4
    assert ev[0]["recovery_time_s"] == pytest.approx(0.1, abs=1e-12)
    assert ev[1]["peak_tracking_error_m"] == pytest.approx(0.1)
    assert ev[1]["recovery_time_s"] is None


def test_events_never_above_recover_at_once_and_only_the_last_excursion_counts():
    err = np.zeros(T.size)
    ev = disturbance_events(T, err, [0.3])
    assert ev == [{"time_s": 0.3, "peak_tracking_error_m": 0.0, "recovery_time_s": 0.0}]
    err[35] = 0.06
    err[70] = RECOVERY_THRESHOLD_M  # at the threshold is recovered (strictly above is not)
    err[50] = 0.07  # a second excursion: recovery counts from the last one
    ev = disturbance_events(T, err, [0.3])
    assert ev[0]["recovery_time_s"] == pytest.approx(0.51 - 0.3, abs=1e-12)
    assert ev[0]["peak_tracking_error_m"] == 0.07


def test_events_window_stops_at_the_next_change():
    err = np.zeros(T.size)
    err[40:60] = 0.3  # spans the change at 0.5 s
    ev = disturbance_events(T, err, [0.3, 0.5])
    assert ev[0]["recovery_time_s"] is None  # still above at 0.49 s, its window's last sample
    assert ev[1]["recovery_time_s"] == pytest.approx(0.6 - 0.5, abs=1e-12)
    assert disturbance_events(T, err, []) == []


# ------------------------------------------------------------- compute_metrics on made-up data


def _synthetic(k=6, t0=2.0, wall=0.25):
    rng = np.random.default_rng(11)
    t = t0 + np.arange(k) * 0.01
    x = rng.normal(size=(k, 12))
    x[:, 6:9] = np.radians(rng.uniform(-30, 30, size=(k, 3)))
    x[:, 8] = np.radians(170.0)  # a large yaw, which no attitude metric may read
    x[min(2, k - 1), 7] = np.radians(50.0)  # 5 deg beyond the 45 deg envelope
    x_ref = rng.normal(size=(k, 12))
    x_ref[:, 6:9] = np.radians(rng.uniform(-20, 20, size=(k, 3)))
    x_ref[:, 8] = np.radians(-170.0)
    y_ref = rng.normal(size=(k, 4))
    acc = np.zeros((k, 3))
    acc[min(1, k - 1), 0] = 30.0  # beyond tan(45 deg) g
    u = rng.uniform(2.0, 8.0, size=(k, 4))
    u[:, 1:] = 100.0 + rng.uniform(size=(k, 3))  # other columns far from the thrust's range
    flags = np.array(([4, 0, 1, 5, 12, 130] + [0] * k)[:k], dtype=np.int64)  # 130: recovery
    times = np.array([3e-6, 1e-6, 2e-6, 10e-6, 4e-6])
    kwargs = dict(
        scenario="s", controller="c", status="completed", t=t, x=x, x_ref=x_ref,
        y_ref=y_ref, ref_accel=acc, u_applied=u, flags=flags, duration_s=9.0,
        mpc_solve_times_s=times, mpc_failures=2, wall_time_s=wall,
        mpc_settings=MpcSettings(feedback_margin_deg=0.0), params=QuadrotorParams(),
        event_times=[t0 + 0.02],
    )  # fmt: skip
    accepted = inspect.signature(compute_metrics).parameters
    if "mpc_events" in accepted:
        kwargs["mpc_events"] = [(3.0, "solver_error", "planted")]
    if "engine" in accepted:
        kwargs["engine"] = "compiled"
    return kwargs


def test_compute_metrics_every_key_by_hand():
    kw = _synthetic()
    m = _as_dict(compute_metrics(**kw))
    t, x, xr, yr, u = kw["t"], kw["x"], kw["x_ref"], kw["y_ref"], kw["u_applied"]
    pe = np.sqrt(((x[:, :3] - yr[:, :3]) ** 2).sum(axis=1))
    te = np.sqrt(((x[:, :3] - xr[:, :3]) ** 2).sum(axis=1))
    d = np.degrees
    us = kw["mpc_solve_times_s"] * 1e6
    simulated = t[-1] + 0.01
    expected = {
        "scenario": "s",
        "controller": "c",
        "status": "completed",
        "duration_s": 9.0,
        "simulated_s": simulated,
        "position_rmse_m": np.sqrt(np.mean(pe**2)),
        "position_error_max_m": pe.max(),
        "final_position_error_m": pe[-1],
        "tracking_rmse_m": np.sqrt(np.mean(te**2)),
        "tracking_error_max_m": te.max(),
        "attitude_max_deg": {"roll": d(np.abs(x[:, 6])).max(), "pitch": d(np.abs(x[:, 7])).max()},
        "reference_attitude_max_deg": {
            "roll": d(np.abs(xr[:, 6])).max(),
            "pitch": d(np.abs(xr[:, 7])).max(),
        },
        "reference_attitude_min_deg": {"roll": d(xr[:, 6]).min(), "pitch": d(xr[:, 7]).min()},
        "attitude_tracking_error_max_deg": {
            "roll": d(np.abs(x[:, 6] - xr[:, 6])).max(),
            "pitch": d(np.abs(x[:, 7] - xr[:, 7])).max(),
        },
        "attitude_envelope_excess_deg": 5.0,
        "tilt_within_bound_fraction": float(
            np.mean(np.maximum(np.abs(x[:, 6]), np.abs(x[:, 7])) <= np.radians(45.0))
        ),
        "recovery_fraction": float(np.mean((kw["flags"] & 128) != 0)),
        "reference_constraint_violation": 30.0 - QuadrotorParams().gravity,
        "thrust_range_n": [u[:, 0].min(), u[:, 0].max()],
        "rotor_saturation_fraction": 3 / 6,  # flags 4, 5 and 12 have the saturation bit
        "mpc": {
            "solves": 5,
            "failures": 2,
            "solve_time_us": {
                "median": 3.0,
                "p99": float(np.sort(us)[-2] + 0.96 * (np.sort(us)[-1] - np.sort(us)[-2])),
                "max": 10.0,
            },
            # issue 14: no MpcStats given, so the defaults
            "relaxed": 0,
            "fallbacks": {"previous": 0, "hold": 0},
            "start_violation_max": 0.0,
            "slack_max": 0.0,
            "eased": 0,
            "ease_failed": 0,
        },
        "disturbance_events": [
            {
                "time_s": t[2],
                "peak_tracking_error_m": te[2:].max(),
                "recovery_time_s": None,  # still above the threshold at the end
            }
        ],
        "wall_time_s": 0.25,
        "realtime_factor": simulated / 0.25,
    }
    assert te[-1] > RECOVERY_THRESHOLD_M
    if "engine" in kw:
        expected["engine"] = "compiled"
    if "mpc_events" in kw:
        expected["mpc"]["events"] = [{"time_s": 3.0, "status": "solver_error", "detail": "planted"}]
    assert set(m) == set(expected)
    for key, value in expected.items():
        if isinstance(value, str):
            assert m[key] == value, key
        elif key == "mpc":
            assert m[key]["solves"] == 5 and m[key]["failures"] == 2
            assert m[key]["solve_time_us"] == pytest.approx(value["solve_time_us"], rel=1e-12)
            assert set(m[key]) == set(value)
            assert m[key].get("events") == value.get("events")
        elif key == "reference_constraint_violation":
            assert m[key] == pytest.approx(value, abs=1e-5)  # bounds tightened by 1e-6
        elif key == "disturbance_events":
            assert m[key][0]["time_s"] == value[0]["time_s"]
            assert m[key][0]["peak_tracking_error_m"] == pytest.approx(
                value[0]["peak_tracking_error_m"], rel=1e-12
            )
            assert m[key][0]["recovery_time_s"] is None and len(m[key]) == 1
        else:
            assert m[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key


def test_compute_metrics_edge_cases():
    # no wall time: no real-time factor; no solves: zero statistics
    kw = _synthetic(wall=0.0)
    kw["mpc_solve_times_s"] = np.zeros(0)
    m = _as_dict(compute_metrics(**kw))
    assert m["realtime_factor"] is None
    assert m["mpc"]["solve_time_us"] == {"median": 0.0, "p99": 0.0, "max": 0.0}
    # one solve
    kw["mpc_solve_times_s"] = np.array([7e-6])
    m = _as_dict(compute_metrics(**kw))
    assert m["mpc"]["solve_time_us"] == pytest.approx({"median": 7.0, "p99": 7.0, "max": 7.0})
    # a run that stopped after its first step has simulated nothing
    one = _synthetic(k=1, wall=0.5)
    m = _as_dict(compute_metrics(**one))
    assert m["simulated_s"] == 0.0 and m["realtime_factor"] == 0.0
    assert m["rotor_saturation_fraction"] == 1.0  # its one step saturated
    two = _synthetic(k=2, wall=0.5)
    assert _as_dict(compute_metrics(**two))["simulated_s"] == pytest.approx(2.02, rel=1e-12)
    # inside the envelope: no excess
    calm = _synthetic()
    calm["x"][:, 6:8] = np.radians(10.0)
    assert _as_dict(compute_metrics(**calm))["attitude_envelope_excess_deg"] == 0.0
    # a sub-second wall time still gives a factor
    m = _as_dict(compute_metrics(**_synthetic(wall=0.5)))
    assert m["realtime_factor"] == pytest.approx((2.05 + 0.01) / 0.5, rel=1e-12)


def test_events_off_zero_times_and_the_sample_at_the_change():
    t = 7.0 + np.arange(50) * 0.02  # a log that does not start at t = 0
    err = np.zeros(t.size)
    err[10] = 0.9  # the sample at the change itself is the peak
    err[18] = 0.1  # above on the window's second-to-last sample: recovered on the last
    ev = disturbance_events(t, err, [float(t[10]), float(t[20])])
    assert ev[0]["peak_tracking_error_m"] == 0.9
    assert ev[0]["recovery_time_s"] == pytest.approx(t[18] + 0.02 - t[10], abs=1e-12)
    assert ev[1]["recovery_time_s"] == 0.0


def test_events_sample_at_the_next_change_and_empty_windows():
    err = np.zeros(T.size)
    err[50] = 0.3  # only the sample at the second change is above
    ev = disturbance_events(T, err, [float(T[30]), float(T[50])])
    assert ev[0] == {"time_s": T[30], "peak_tracking_error_m": 0.0, "recovery_time_s": 0.0}
    assert ev[1]["peak_tracking_error_m"] == 0.3
    # two changes with no sample between them: the empty window is skipped, not the rest
    ev = disturbance_events(T, err, [0.301, 0.302, float(T[50])])
    assert [e["time_s"] for e in ev] == [0.302, T[50]]


def test_compute_metrics_reads_the_mpc_stats():
    from cadc.outer.mpc import MpcStats

    kw = _synthetic()
    stats = MpcStats(
        relaxed=3,
        fallbacks_previous=4,
        fallbacks_hold=7,
        start_violation_max=0.25,
        slack_max=1.5,
        eased=2,
        ease_failed=5,
    )
    m = compute_metrics(**kw, mpc_stats=stats)
    assert _as_dict(m)["mpc"] | {"events": None, "solve_time_us": None} == {
        "solves": 5,
        "failures": 2,
        "solve_time_us": None,
        "events": None,
        "relaxed": 3,
        "fallbacks": {"previous": 4, "hold": 7},
        "start_violation_max": 0.25,
        "slack_max": 1.5,
        "eased": 2,
        "ease_failed": 5,
    }
    assert (
        type(m.mpc.eased) is int
        and type(m.mpc.ease_failed) is int
        and type(m.mpc.fallbacks.previous) is int
        and type(m.mpc.fallbacks.hold) is int
    )


def test_metrics_is_a_read_only_mapping_of_its_dict():
    m = compute_metrics(**_synthetic())
    d = m.to_dict()
    assert list(m) == list(d) and len(m) == len(d) == 25
    for key in d:
        assert m[key] == d[key], key
    assert m["mpc"]["fallbacks"] == {"previous": 0, "hold": 0}  # nested records as dicts
    assert m["position_rmse_m"] == m.position_rmse_m
    with pytest.raises(KeyError) as err:
        m["no_such_key"]
    assert err.value.args == ("no_such_key",)
    with pytest.raises(KeyError):
        m["to_dict"]  # an attribute, not an entry


def test_reference_violation_reduced_block_by_block(monkeypatch):
    # a long log is handed to constraint_violation_max in blocks of _BLOCK rows, each row
    # once; the largest violation is that of the whole log
    from cadc.sim import metrics as mod

    seen = []
    real = mod.constraint_violation_max

    def spy(acc, settings, params):
        seen.append(len(acc))
        return real(acc, settings, params)

    monkeypatch.setattr(mod, "constraint_violation_max", spy)
    monkeypatch.setattr(mod, "_BLOCK", 4)
    kw = _synthetic(k=10)
    kw["ref_accel"][8, 0] = 40.0  # in the last block
    m = compute_metrics(**kw)
    assert seen == [4, 4, 2]
    g = QuadrotorParams().gravity
    assert m.reference_constraint_violation == pytest.approx(40.0 - g, abs=1e-5)
    monkeypatch.setattr(mod, "_BLOCK", 1)  # one row: one block of one row
    seen.clear()
    compute_metrics(**_synthetic(k=1))
    assert seen == [1]


def test_violation_max_is_the_largest_entry_of_the_per_sample_violation():
    # one reduction over the samples: the same number as the per-sample form's maximum, bit for
    # bit (a maximum rounds nothing), NaN when a sample is NaN, 0 inside the set
    from cadc.outer.rows import constraint_violation, constraint_violation_max
    from cadc.settings import MpcSettings

    rng = np.random.default_rng(3)
    settings, params = MpcSettings(), QuadrotorParams()
    acc = rng.normal(0.0, 12.0, (500, 4))
    assert (
        constraint_violation_max(acc, settings, params)
        == constraint_violation(acc, settings, params).max()
    )
    assert constraint_violation_max(acc, settings, params) > 0.0
    assert constraint_violation_max(acc * 1e-3, settings, params) == 0.0
    acc[7, 1] = np.nan
    assert np.isnan(constraint_violation_max(acc, settings, params))
    assert constraint_violation_max(np.zeros((0, 3)), settings, params) == 0.0


def test_distance_is_numpys_norm_bit_for_bit():
    # compute_metrics' errors, from (k,) temporaries: the same numbers as np.linalg.norm
    from cadc.sim.metrics import _distance

    rng = np.random.default_rng(7)
    for n in (1, 5, 10001):
        a = rng.normal(size=(n, 3)) * rng.uniform(1e-9, 1e3, size=(n, 1))
        b = rng.normal(size=(n, 3))
        assert np.array_equal(_distance(a, b), np.linalg.norm(a - b, axis=1))
        assert np.array_equal(_distance(a[:, :3], a[:, :3]), np.zeros(n))


def test_distance_allocates_two_rows_of_k_and_wants_two_k_by_3_arrays():
    # what it is for: a long flight's metrics allocate (k,) arrays, never (k, 3) temporaries
    import tracemalloc

    from cadc.sim.metrics import _distance

    n = 200_000
    a, b = np.ones((n, 3)), np.zeros((n, 3))
    tracemalloc.start()
    try:
        _distance(a, b)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 2 * 8 * n <= peak < 2.5 * 8 * n  # d and the sum, each (k,); a third would be a copy
    with pytest.raises(ValueError, match="two"):
        _distance(a, np.zeros((n, 4)))
    with pytest.raises(ValueError, match="two"):
        _distance(a[:, :2], b[:, :2])


@pytest.mark.parametrize("nan_row", [None, 0, 17])
def test_the_compiled_pass_is_the_numpy_expressions_bit_for_bit(nan_row):
    # the errors and the attitude's extrema of compute_metrics from one compiled pass: the
    # numbers of the numpy expressions they replaced, a NaN propagating as in np.max
    from cadc.flags import FLAG_RECOVERY, FLAG_SATURATED
    from cadc.sim.metrics import _attitude_pass_nb, _distance, _distance_nb

    rng = np.random.default_rng(11 if nan_row is None else nan_row)
    k = 400
    x, x_ref = rng.normal(0.0, 0.6, (k, 12)), rng.normal(0.0, 0.6, (k, 12))
    flags = rng.integers(0, 512, k)
    if nan_row is not None:
        x[nan_row, 6] = np.nan
    for a, b in ((x[:, 0:3], x_ref[:, 0:3]), (x[:, 0:3], x_ref[:, 3:6])):
        got = np.empty(k)
        _distance_nb(a, b, got)
        np.testing.assert_array_equal(got, _distance(a, b))
    out = np.empty(9)
    tilt = np.radians(30.0)
    _attitude_pass_nb(x, x_ref, flags, tilt, FLAG_SATURATED, FLAG_RECOVERY, out)
    deg = np.degrees
    want = [
        np.max(np.abs(deg(x[:, 6]))), np.max(np.abs(deg(x[:, 7]))),
        np.max(np.abs(deg(x_ref[:, 6]))), np.max(np.abs(deg(x_ref[:, 7]))),
        np.max(np.abs(deg(x[:, 6] - x_ref[:, 6]))), np.max(np.abs(deg(x[:, 7] - x_ref[:, 7]))),
        np.count_nonzero(np.maximum(np.abs(x[:, 6]), np.abs(x[:, 7])) <= tilt),
        np.count_nonzero((flags & FLAG_SATURATED) != 0),
        np.count_nonzero(flags & FLAG_RECOVERY),
    ]  # fmt: skip
    np.testing.assert_array_equal(out, np.array(want, dtype=float))
    assert np.isnan(out[0]) == (nan_row is not None) and 0 < out[6] < k
