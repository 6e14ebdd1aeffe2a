"""What the flights of a campaign share, built once (docs/guide/campaigns.md): the same numbers
as building it per flight, and no flight's state leaking into another's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cadc.errors import ConfigError
from cadc.outer.build import build_qp, shared_qp
from cadc.outer.mpc import FlatnessMPC
from cadc.scenario import Scenario, load_scenario
from cadc.sim.result import StepLog
from cadc.sim.simulator import LogScratch, flight_inputs, simulate

ARRAYS = ("x", "x_ref", "u_cmd", "u_applied", "d_true", "d_hat", "flags", "wind", "x_meas")


def _windy(duration: float = 1.5) -> Scenario:
    """The windy square's world (turbulence, noise, motors, drag) with a gust, short."""
    raw = load_scenario("windy-square").model_dump(mode="json")
    raw.update(duration=duration, name="windy-short", seed=11)
    raw["disturbances"] = [{"kind": "gust", "start": 0.5, "duration": 0.5, "force": [2, -1, 1]}]
    return Scenario(**raw)


def _same(a, b) -> None:
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    timing = {"wall_time_s": 0, "realtime_factor": 0}
    ma, mb = a.metrics.to_dict() | timing, b.metrics.to_dict() | timing
    ma["mpc"]["solve_time_us"] = mb["mpc"]["solve_time_us"] = None  # times, not numbers
    assert ma == mb


@pytest.mark.parametrize("controller", ["chadc", "hinf-integral", "se3"])
def test_a_flights_inputs_drawn_once_fly_every_controller_as_drawn_anew(controller):
    # the inputs drawn from the scenario with another controller: bit for bit the same flight
    sc = _windy()
    inputs = flight_inputs(sc.with_controller("chadc" if controller != "chadc" else "se3"))
    alone = simulate(sc.with_controller(controller))
    shared = simulate(sc.with_controller(controller), inputs=inputs)
    _same(alone, shared)
    assert alone.status.value == "completed" and np.isfinite(alone.x_meas).any()


def test_inputs_of_another_length_are_refused_naming_them():
    sc = _windy()
    with pytest.raises(ConfigError, match="inputs"):
        simulate(sc, inputs=flight_inputs(_windy(duration=1.0)))


def test_a_refilled_log_gives_the_flight_a_fresh_one_gives():
    sc = _windy(duration=1.0)
    scratch = LogScratch()
    first = simulate(sc.with_controller("hinf-integral"), scratch=scratch)
    held = scratch.log
    assert held is not None and np.shares_memory(first.x, held.x)
    again = simulate(sc.with_controller("chadc"), scratch=scratch)
    assert scratch.log is held  # the same arrays, refilled
    _same(again, simulate(sc.with_controller("chadc")))
    assert first.metrics.tracking_rmse_m != again.metrics.tracking_rmse_m
    # another length: a new log, the old one left alone
    simulate(_windy(duration=0.5), scratch=scratch)
    assert scratch.log is not held and scratch.log.x.shape[0] == 500


def test_a_reused_log_is_refilled_as_a_new_one_is_made():
    for sensing in (True, False):
        fresh = StepLog.empty(7, sensing)
        dirty = StepLog.empty(7, sensing)
        for a in dirty:
            a[...] = 3
        got = StepLog.empty(7, sensing, reuse=dirty)
        assert got is dirty
        for name, a, b in zip(StepLog._fields, got, fresh, strict=True):
            np.testing.assert_array_equal(a, b, err_msg=name)
        assert (got.meas is got.x) == (not sensing)
    # another layout or length: a new log
    dirty = StepLog.empty(7, True)
    assert StepLog.empty(7, False, reuse=dirty) is not dirty
    assert StepLog.empty(8, True, reuse=dirty) is not dirty


def test_the_shared_qp_is_build_qp_with_arrays_of_its_own():
    sc = load_scenario("paper-square")
    ref = build_qp(sc.mpc, sc.vehicle)
    a, b = shared_qp(sc.mpc, sc.vehicle), shared_qp(sc.mpc, sc.vehicle)
    for f in dataclasses.fields(ref):
        va, vb, vr = getattr(a, f.name), getattr(b, f.name), getattr(ref, f.name)
        if isinstance(vr, np.ndarray):
            if f.name != "acc":  # a scratch buffer (np.empty), whatever its contents
                np.testing.assert_array_equal(va, vr, err_msg=f.name)
            assert va is not vb and not np.shares_memory(va, vb), f.name
    a.b_rows[:] = -1.0  # an MPC moves its bounds in place: no other one sees it
    assert np.array_equal(shared_qp(sc.mpc, sc.vehicle).b_rows, ref.b_rows)
    heavier = sc.vehicle.model_copy(update={"mass": sc.vehicle.mass * 1.2})
    assert not np.array_equal(shared_qp(sc.mpc, heavier).b_rows, ref.b_rows)


def test_two_mpcs_of_one_shared_qp_shift_their_rows_apart():
    sc = load_scenario("windy-square")
    settings = sc.mpc.model_copy(update={"disturbance_rows": True})
    one = FlatnessMPC(settings, sc.vehicle, sc.reference)
    two = FlatnessMPC(settings, sc.vehicle, sc.reference)
    base = two._b_rows.copy()
    one.set_disturbance(np.array([0.8, -0.5, 0.3, 0.0, 0.0, 0.0]))
    assert not np.array_equal(one._b_rows, base)
    np.testing.assert_array_equal(two._b_rows, base)


def test_the_held_observer_discretisation_is_the_matrix_exponential():
    from cadc.inner import observer

    rng = np.random.default_rng(5)
    M, N = rng.normal(size=(6, 6)), rng.normal(size=(6, 16))
    phi, gam = observer._zoh(M, N, 1e-3)
    want = observer._zoh_expm(M, N, 1e-3)
    np.testing.assert_array_equal(phi, want[0])
    np.testing.assert_array_equal(gam, want[1])
    phi[:] = 0.0  # the caller's copy: the held one is untouched
    np.testing.assert_array_equal(observer._zoh(M, N, 1e-3)[0], want[0])
    assert not np.array_equal(observer._zoh(M, N, 2e-3)[0], want[0])  # the step is in the key


def test_a_batch_flies_with_blas_held_to_one_thread(monkeypatch):
    from threadpoolctl import threadpool_info

    from cadc.campaign import flight, load_campaign

    seen: list[list[int]] = []

    def spy(plan, k, gains, **kw):
        seen.append([p["num_threads"] for p in threadpool_info()])
        return []

    monkeypatch.setattr(flight, "fly_flight", spy)
    monkeypatch.setattr(flight, "warm_kernels", lambda *a: None)
    plan = load_campaign("robustness-square", flights=2)
    flight.fly_batch(plan, [0, 1], {}, None, "compiled")
    assert len(seen) == 2 and all(n == [1] * len(n) for n in seen), seen


def test_a_campaign_row_is_the_flight_flown_alone():
    # flight k's rows (its world drawn once for both controllers, the log refilled between
    # them) hold the metrics of each controller's scenario simulated on its own
    from cadc.campaign import load_campaign
    from cadc.campaign.flight import fly_flight, gain_key, resolve_campaign_gains

    plan = load_campaign("robustness-square", flights=3)
    plan = dataclasses.replace(plan, base_raw={**plan.base_raw, "duration": 1.0})
    gains = resolve_campaign_gains(plan, [0, 1, 2])
    fly_flight(plan, 1, gains)  # another flight first: its log is the one refilled
    rows = fly_flight(plan, 2, gains)
    sc = plan.scenario(plan.draw(2))
    for row in rows:
        s = sc.with_controller(row["controller"])
        alone = simulate(s, gains=gains[gain_key(s)]).metrics
        assert row["status"] == alone.status
        assert row["tracking_rmse_m"] == alone.tracking_rmse_m, row["controller"]
        assert row["attitude_max_deg.roll"] == alone.attitude_max_deg.roll


def test_threads_of_one_worker_fly_their_flights_apart():
    # a Dask worker with two threads flies two batches at once: each thread refills its own
    # log, and the shared builds are taken under a lock; the rows are the serial ones
    from concurrent.futures import ThreadPoolExecutor

    from cadc.campaign import load_campaign
    from cadc.campaign.flight import fly_flight, resolve_campaign_gains

    plan = load_campaign("robustness-square", flights=6)
    plan = dataclasses.replace(plan, base_raw={**plan.base_raw, "duration": 1.0})
    gains = resolve_campaign_gains(plan, list(range(6)))

    def clean(rows):
        return [{k: v for k, v in r.items() if not k.startswith("timing.")} for r in rows]

    serial = [clean(fly_flight(plan, k, gains)) for k in range(6)]
    with ThreadPoolExecutor(2) as pool:
        threaded = list(pool.map(lambda k: clean(fly_flight(plan, k, gains)), range(6)))
    assert threaded == serial
