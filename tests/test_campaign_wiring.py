"""The campaign runner's wiring without flying (``cadc/campaign/run.py``, ``flight.py``).

``simulate``, ``flight_inputs`` and the gains' synthesis are replaced by fakes whose results are
known from the scenario alone, the clock by a counter, and Dask's ``distributed`` by a stand-in
that runs each task when its result is asked for; the rows, files, batches and calls are then
checked against values written out here. tests/test_campaign.py flies real campaigns (serial, on a
local Dask cluster and on a real scheduler) and compares them with each other.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import threading
import types
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cadc.campaign import flight as campaign_flight
from cadc.campaign import load_campaign
from cadc.campaign import run as campaign_run
from cadc.errors import CadcError, ConfigError
from cadc.scenario import Scenario
from cadc.sim.result import log_columns, to_json
from cadc.sim.simulator import LogScratch

CAMPAIGN = """name = "wiring"
description = "H∞ against µ"
flights = 3
seed = 11
controllers = ["hinf-integral", "chadc"]

[scenario]
extends = "paper-square"
duration = 2.0

[scenario.mpc]
replan_interval = 0.5

[[vary]]
key = "plant.mass"
distribution = "uniform"
low = 0.4
high = 0.6

[[vary]]
key = "plant.inertia"
mode = "scale"
distribution = "uniform"
low = 0.9
high = 1.1
"""


def _plan(tmp_path: Path, text: str = CAMPAIGN, **kw: Any):
    path = tmp_path / "wiring.toml"
    path.write_text(text, encoding="utf-8")
    return load_campaign(path, **kw)


def _with_vary(key: str, values: str) -> str:
    head = CAMPAIGN.split("[[vary]]")[0]
    return head + f'[[vary]]\nkey = "{key}"\ndistribution = "choice"\nvalues = {values}\n'


# -- the fakes -----------------------------------------------------------------------------------


class _Clock:
    """``time`` with a ``perf_counter`` that advances by ``step`` at each call."""

    def __init__(self, start: float = 10.0, step: float = 1.0) -> None:
        self.values = itertools.count(start, step)

    def perf_counter(self) -> float:
        return float(next(self.values))


@dataclasses.dataclass
class _Status:
    value: str


class _Metrics:
    def __init__(self, sc: Scenario) -> None:
        self.sc = sc

    def to_dict(self) -> dict[str, Any]:
        return _metrics_of(self.sc)


def _metrics_of(sc: Scenario) -> dict[str, Any]:
    return {
        "scenario": sc.name,
        "controller": sc.inner.controller,
        "status": "ignored",
        "tracking_rmse_m": float(sc.plant.mass) / 10,
        "attitude_max_deg": {"roll": 1.5, "pitch": 2},
        "wall_time_s": 0.25,
        "realtime_factor": 4.0,
        "mpc": {"failures": 1, "solve_time_us": {"median": 12.0, "p99": 30.0}},
        "events": [{"t": 1.0}],
    }


def _log_of(sc: Scenario) -> np.ndarray:
    return np.arange(2 * 65, dtype=float).reshape(2, 65) + float(sc.plant.mass)


class _Result:
    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.status = _Status("completed")
        self.message = f"flew {sc.name} with {sc.inner.controller}"
        self.metrics = _Metrics(sc)

    def log_array(self) -> np.ndarray:
        return _log_of(self.sc)


def _gains_of(inner: Any, vehicle: Any) -> tuple[str, str, float]:
    return ("gains", inner.controller, vehicle.mass)


@dataclasses.dataclass
class _Fakes:
    simulated: list[tuple[Scenario, dict[str, Any]]] = dataclasses.field(default_factory=list)
    inputs: list[Scenario] = dataclasses.field(default_factory=list)
    solved: list[tuple[Any, Any]] = dataclasses.field(default_factory=list)
    fail: dict[tuple[str, str], Exception] = dataclasses.field(default_factory=dict)


@pytest.fixture
def fakes(monkeypatch: pytest.MonkeyPatch) -> _Fakes:
    rec = _Fakes()

    def simulate(sc: Scenario, **kw: Any) -> _Result:
        rec.simulated.append((sc, kw))
        exc = rec.fail.get((sc.name, sc.inner.controller))
        if exc is not None:
            raise exc
        return _Result(sc)

    def flight_inputs(sc: Scenario) -> tuple[str, str]:
        rec.inputs.append(sc)
        return ("inputs", sc.name)

    def resolve_gains(inner: Any, vehicle: Any) -> tuple[str, str, float]:
        rec.solved.append((inner, vehicle))
        return _gains_of(inner, vehicle)

    monkeypatch.setattr(campaign_flight, "simulate", simulate)
    monkeypatch.setattr(campaign_flight, "flight_inputs", flight_inputs)
    monkeypatch.setattr(campaign_flight, "resolve_gains", resolve_gains)
    monkeypatch.setattr(campaign_flight, "_WARMED", set())
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    return rec


def _gains(plan: Any, flights: list[int]) -> dict[str, Any]:
    out = {}
    for k in flights:
        sc = plan.scenario(plan.draw(k))
        for name in plan.controllers:
            s = sc.with_controller(name)
            out[campaign_flight.gain_key(s)] = _gains_of(s.inner, s.vehicle)
    return out


def _expected_row(plan: Any, k: int, name: str) -> dict[str, Any]:
    """Flight ``k``'s row for ``name`` without its ``timing.row_s``, written out by hand."""
    draw = plan.draw(k)
    sc = plan.scenario(draw).with_controller(name)
    mass, inertia = draw.draws
    return {
        "flight": k,
        "seed": draw.seed,
        "vary.plant.mass": float(mass),
        "vary.plant.inertia.0": float(inertia[0]),
        "vary.plant.inertia.1": float(inertia[1]),
        "vary.plant.inertia.2": float(inertia[2]),
        "controller": name,
        "status": "completed",
        "message": f"flew {plan.base_raw['name']}#{k} with {name}",
        "tracking_rmse_m": float(sc.plant.mass) / 10,
        "attitude_max_deg.roll": 1.5,
        "attitude_max_deg.pitch": 2,
        "timing.wall_time_s": 0.25,
        "timing.realtime_factor": 4.0,
        "mpc.failures": 1,
        "timing.mpc.solve_time_us.median": 12.0,
        "timing.mpc.solve_time_us.p99": 30.0,
        "events": to_json([{"t": 1.0}]),
    }


def _without_row_s(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "timing.row_s"} for r in rows]


# -- one flight: pure helpers ----------------------------------------------------------------------


def test_gain_key_is_the_inner_and_vehicle_tables_as_json(tmp_path):
    plan = _plan(tmp_path)
    sc = Scenario(**plan.base_raw)
    want = f"{sc.inner.model_dump_json()}|{sc.vehicle.model_dump_json()}"
    assert campaign_flight.gain_key(sc) == want
    # the plant (what a flight draws) is not in the key; the controller and the vehicle are
    heavier = sc.model_copy(update={"plant": sc.plant.model_copy(update={"mass": 0.9})})
    assert campaign_flight.gain_key(heavier) == want
    assert campaign_flight.gain_key(sc.with_controller("chadc")) != campaign_flight.gain_key(
        sc.with_controller("hinf-integral")
    )


def test_flatten_spells_out_nested_tables_number_lists_and_records():
    obj = {
        "a": 1,
        "t": {"x": 2.5, "u": {"v": None}},
        "nums": [1, 2.5, 3],
        "pair": (4, 5),
        "flags": [True, False],
        "mixed": [1, "b"],
        "empty": [],
        "records": [{"t": 1.0}, {"t": 2.0}],
        "text": "s",
    }
    assert campaign_flight._flatten(obj) == {
        "a": 1,
        "t.x": 2.5,
        "t.u.v": None,
        "nums.0": 1,
        "nums.1": 2.5,
        "nums.2": 3,
        "pair.0": 4,
        "pair.1": 5,
        "flags": to_json([True, False]),
        "mixed": to_json([1, "b"]),
        "empty": "[]",
        "records": to_json([{"t": 1.0}, {"t": 2.0}]),
        "text": "s",
    }
    assert campaign_flight._flatten({"b": [1, 2]}, "pre.") == {"pre.b.0": 1, "pre.b.1": 2}
    assert campaign_flight._flatten({"r": ({"k": 1},)}) == {"r": to_json([{"k": 1}])}


def test_metric_cells_drop_the_names_and_mark_the_timings():
    metrics = {
        "scenario": "s",
        "controller": "c",
        "status": "completed",
        "wall_time_s": 1.0,
        "wall_time_s_total": 2.0,
        "realtime_factor": 3.0,
        "mpc": {"solve_time_us": 4.0, "solve_time_usage": 5.0, "iters": 6},
        "timing": {"solve_time_us": 7.0},
    }
    want = {
        "timing.wall_time_s": 1.0,
        "wall_time_s_total": 2.0,
        "timing.realtime_factor": 3.0,
        "timing.mpc.solve_time_us": 4.0,
        "mpc.solve_time_usage": 5.0,
        "mpc.iters": 6,
        "timing.solve_time_us": 7.0,
    }
    assert campaign_flight._metric_cells(metrics) == want

    class WithToDict:
        def to_dict(self):
            return dict(metrics, realtime_factor=8.0)

        def items(self):  # a mapping view that is not the metrics' own
            return [("wrong", 0)]

        def keys(self):
            return ["wrong"]

        def __getitem__(self, key):
            return 0

    assert campaign_flight._metric_cells(WithToDict()) == {**want, "timing.realtime_factor": 8.0}


def test_each_thread_keeps_one_log_scratch():
    campaign_flight._SCRATCH.__dict__.pop("log", None)
    first = campaign_flight._scratch()
    assert isinstance(first, LogScratch) and campaign_flight._scratch() is first
    other: list[LogScratch] = []
    t = threading.Thread(target=lambda: other.append(campaign_flight._scratch()))
    t.start()
    t.join()
    assert isinstance(other[0], LogScratch) and other[0] is not first


# -- one flight ------------------------------------------------------------------------------------


def test_a_flight_is_one_row_per_controller_of_the_same_world(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    gains = _gains(plan, [2])
    monkeypatch.setattr(campaign_flight, "time", _Clock(start=10.0, step=1.0))
    rows = campaign_flight.fly_flight(plan, 2, gains, engine="numpy")
    assert _without_row_s(rows) == [_expected_row(plan, 2, n) for n in plan.controllers]
    # the clock: read once before the scenario, then after each row
    assert [r["timing.row_s"] for r in rows] == [1.0, 1.0]
    assert [r["controller"] for r in rows] == ["hinf-integral", "chadc"]
    # the world is drawn once from the flight's own scenario; both controllers fly it
    assert [s.name for s in fakes.inputs] == [plan.scenario(plan.draw(2)).name]
    assert fakes.inputs[0] == plan.scenario(plan.draw(2))
    assert len(fakes.simulated) == 2
    scratch = campaign_flight._scratch()
    for (sc, kw), name in zip(fakes.simulated, plan.controllers, strict=True):
        assert sc == plan.scenario(plan.draw(2)).with_controller(name)
        assert kw == {
            "gains": _gains_of(sc.inner, sc.vehicle),
            "engine": "numpy",
            "inputs": ("inputs", sc.name),
            "scratch": scratch,
        }


def test_a_flight_row_times_from_the_end_of_the_previous_row(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    clock = _Clock(start=0.0, step=0.0)
    stamps = iter([10.0, 13.0, 20.0])
    clock.perf_counter = lambda: next(stamps)  # type: ignore[method-assign]
    monkeypatch.setattr(campaign_flight, "time", clock)
    rows = campaign_flight.fly_flight(plan, 0, _gains(plan, [0]))
    assert [r["timing.row_s"] for r in rows] == [3.0, 7.0]
    # the default engine
    assert [kw["engine"] for _, kw in fakes.simulated] == ["compiled", "compiled"]


def test_a_flight_writes_each_controllers_log_when_asked(tmp_path, fakes):
    plan = _plan(tmp_path)
    logs = tmp_path / "logs"
    logs.mkdir()
    campaign_flight.fly_flight(plan, 1, _gains(plan, [1]), logs=logs)
    names = sorted(p.name for p in logs.iterdir())
    assert names == ["flight-000001-chadc.parquet", "flight-000001-hinf-integral.parquet"]
    sc = plan.scenario(plan.draw(1))
    for name in plan.controllers:
        t = pq.read_table(logs / f"flight-000001-{name}.parquet")
        assert t.schema.names == log_columns()
        got = np.column_stack([t.column(c).to_numpy() for c in t.schema.names])
        np.testing.assert_array_equal(got, _log_of(sc.with_controller(name)))
    # no logs folder: nothing written
    campaign_flight.fly_flight(plan, 1, _gains(plan, [1]))
    assert sorted(p.name for p in logs.iterdir()) == names


def test_a_flight_records_each_failure_as_an_error_row(tmp_path, fakes):
    plan = _plan(tmp_path)
    gains = _gains(plan, [0])
    sc = plan.scenario(plan.draw(0))
    fakes.fail[(sc.name, "hinf-integral")] = RuntimeError("boom")
    rows = campaign_flight.fly_flight(plan, 0, gains)
    assert rows[0]["status"] == "error" and rows[0]["message"] == "RuntimeError: boom"
    assert "tracking_rmse_m" not in rows[0] and rows[0]["seed"] == plan.draw(0).seed
    assert _without_row_s(rows[1:]) == [_expected_row(plan, 0, "chadc")]
    # a synthesis that failed is kept as its message
    chadc = campaign_flight.gain_key(sc.with_controller("chadc"))
    rows = campaign_flight.fly_flight(plan, 0, {**gains, chadc: "SynthesisError: infeasible"})
    assert rows[1]["status"] == "error"
    assert rows[1]["message"] == "CadcError: gains: SynthesisError: infeasible"
    assert set(rows[1]) == {*_expected_row(plan, 0, "chadc"), "timing.row_s"} - set(
        _metrics_cells_only()
    )


def _metrics_cells_only() -> list[str]:
    return [
        "tracking_rmse_m",
        "attitude_max_deg.roll",
        "attitude_max_deg.pitch",
        "timing.wall_time_s",
        "timing.realtime_factor",
        "mpc.failures",
        "timing.mpc.solve_time_us.median",
        "timing.mpc.solve_time_us.p99",
        "events",
    ]


def test_a_flight_whose_scenario_or_world_fails_is_an_error_row_each(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    gains = _gains(plan, [0])

    def no_world(sc):
        raise ValueError("no wind here")

    monkeypatch.setattr(campaign_flight, "flight_inputs", no_world)
    rows = campaign_flight.fly_flight(plan, 0, gains)
    common = {k: v for k, v in _expected_row(plan, 0, "chadc").items() if k.startswith("vary.")}
    for row, name in zip(rows, plan.controllers, strict=True):
        assert {k: v for k, v in row.items() if k != "timing.row_s"} == {
            "flight": 0,
            "seed": plan.draw(0).seed,
            **common,
            "controller": name,
            "status": "error",
            "message": "CadcError: ValueError: no wind here",
        }
    assert fakes.simulated == []

    def no_scenario(self, draw):
        raise ConfigError("invalid Scenario: too heavy")

    monkeypatch.setattr(type(plan), "scenario", no_scenario)
    rows = campaign_flight.fly_flight(plan, 0, gains)
    assert [r["message"] for r in rows] == [
        "CadcError: ConfigError: invalid Scenario: too heavy"
    ] * 2


# -- gains ---------------------------------------------------------------------------------------


def test_gains_of_a_campaign_that_varies_no_model_are_the_base_scenarios(
    tmp_path, fakes, monkeypatch
):
    plan = _plan(tmp_path)
    monkeypatch.setattr(type(plan), "scenario", lambda self, d: pytest.fail("drew a flight"))
    gains = campaign_flight.resolve_campaign_gains(plan, [0, 1, 2])
    base = Scenario(**plan.base_raw)
    want = {
        campaign_flight.gain_key(base.with_controller(n)): _gains_of(
            base.with_controller(n).inner, base.vehicle
        )
        for n in plan.controllers
    }
    assert gains == want and len(want) == 2
    assert [i.controller for i, _ in fakes.solved] == ["hinf-integral", "chadc"]


@pytest.mark.parametrize(
    ("key", "values"), [("vehicle.mass", "[0.5, 0.6, 0.5]"), ("inner.gamma", "[0.8, 0.9]")]
)
def test_gains_are_solved_once_per_distinct_model_the_flights_fly(tmp_path, fakes, key, values):
    plan = _plan(tmp_path, _with_vary(key, values), flights=8)
    flights = [0, 1, 2, 3, 4, 5]
    gains = campaign_flight.resolve_campaign_gains(plan, flights)
    want = _gains(plan, flights)
    assert gains == want and len(want) == 4  # two values, two controllers
    assert len(fakes.solved) == len(want)  # each model once


def test_gains_skip_a_flight_whose_scenario_is_invalid(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, _with_vary("vehicle.mass", "[0.5, 0.6]"), flights=8)
    real = type(plan).scenario
    masses = {k: float(plan.draw(k).draws[0]) for k in range(8)}
    bad = next(k for k in range(8) if masses[k] == 0.6)

    def rejects(self, draw):
        if draw.flight == bad:
            raise ConfigError("invalid Scenario")
        return real(self, draw)

    monkeypatch.setattr(type(plan), "scenario", rejects)
    gains = campaign_flight.resolve_campaign_gains(plan, [bad, *(k for k in range(8) if k != bad)])
    assert {g[2] for g in gains.values()} == set(masses.values())  # the others still count
    only_bad = campaign_flight.resolve_campaign_gains(plan, [bad])
    assert only_bad == {}

    def breaks(self, draw):
        raise RuntimeError("not a campaign error")

    monkeypatch.setattr(type(plan), "scenario", breaks)
    with pytest.raises(RuntimeError, match="not a campaign error"):
        campaign_flight.resolve_campaign_gains(plan, [0])


def test_a_synthesis_that_raises_is_kept_as_its_message(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)

    def solve(inner, vehicle):
        if inner.controller == "chadc":
            raise RuntimeError("LMIs infeasible")
        return "ok"

    monkeypatch.setattr(campaign_flight, "resolve_gains", solve)
    gains = campaign_flight.resolve_campaign_gains(plan, [0])
    assert sorted(gains.values()) == ["RuntimeError: LMIs infeasible", "ok"]


# -- warming -------------------------------------------------------------------------------------


def test_warming_flies_one_replan_of_the_base_scenario_once_per_engine(tmp_path, fakes):
    plan = _plan(tmp_path)
    assert Scenario(**plan.base_raw).disturbances  # the base has some; warming flies none
    short = Scenario(**{**plan.base_raw, "duration": 0.5, "disturbances": []})
    gains = _gains(plan, [0])
    chadc = campaign_flight.gain_key(short.with_controller("chadc"))
    gains[chadc] = "SynthesisError: infeasible"
    campaign_flight.warm_kernels(plan, gains, "numpy")
    assert len(fakes.simulated) == 2
    for (sc, kw), name in zip(fakes.simulated, plan.controllers, strict=True):
        assert sc == short.with_controller(name)
        g = gains.get(campaign_flight.gain_key(sc))
        assert kw == {"gains": None if isinstance(g, str) else g, "engine": "numpy"}
    assert fakes.simulated[0][1]["gains"] is not None and fakes.simulated[1][1]["gains"] is None
    assert campaign_flight._WARMED == {"numpy"}
    campaign_flight.warm_kernels(plan, gains, "numpy")
    assert len(fakes.simulated) == 2  # once per process and engine
    campaign_flight.warm_kernels(plan, gains, "compiled")
    assert len(fakes.simulated) == 4 and campaign_flight._WARMED == {"numpy", "compiled"}


def test_warming_without_mpc_settings_flies_one_second_and_swallows_errors(tmp_path, fakes):
    plan = _plan(tmp_path)
    raw = {k: v for k, v in plan.base_raw.items() if k != "mpc"}
    plan = dataclasses.replace(plan, base_raw=raw)
    campaign_flight.warm_kernels(plan, {}, "compiled")
    assert [sc.duration for sc, _ in fakes.simulated] == [1.0, 1.0]
    # a warming flight that raises is skipped, and the engine still counts as warmed
    fakes.simulated.clear()
    fakes.fail[(plan.base_raw["name"], "hinf-integral")] = RuntimeError("boom")
    campaign_flight.warm_kernels(plan, {}, "numpy")
    assert len(fakes.simulated) == 1 and "numpy" in campaign_flight._WARMED


def test_a_batch_warms_then_flies_each_flight_and_times_it(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    calls: list[tuple[Any, ...]] = []
    monkeypatch.setattr(campaign_flight, "warm_kernels", lambda *a: calls.append(("warm", *a)))

    def fly(p, k, g, *, logs, engine):
        calls.append(("fly", p, k, g, logs, engine))
        return [{"flight": k, "n": 1}, {"flight": k, "n": 2}]

    monkeypatch.setattr(campaign_flight, "fly_flight", fly)
    stamps = itertools.chain([1.0, 3.0, 10.0, 14.5], itertools.count(20.0))
    monkeypatch.setattr(
        campaign_flight, "time", types.SimpleNamespace(perf_counter=lambda: next(stamps))
    )
    gains = {"k": "g"}
    out = campaign_flight.fly_batch(plan, [4, 2], gains, str(tmp_path), "numpy")
    assert out == {
        "flights": [4, 2],
        "rows": [
            {"flight": 4, "n": 1},
            {"flight": 4, "n": 2},
            {"flight": 2, "n": 1},
            {"flight": 2, "n": 2},
        ],
        "times": [2.0, 4.5],
    }
    assert calls == [
        ("warm", plan, gains, "numpy"),
        ("fly", plan, 4, gains, tmp_path, "numpy"),
        ("fly", plan, 2, gains, tmp_path, "numpy"),
    ]
    calls.clear()
    campaign_flight.fly_batch(plan, [0], gains, None, "compiled")
    assert calls[1] == ("fly", plan, 0, gains, None, "compiled")
    calls.clear()
    campaign_flight.fly_batch(plan, [0], gains, "", "compiled")
    assert calls[1] == ("fly", plan, 0, gains, None, "compiled")


# -- tables --------------------------------------------------------------------------------------


def test_columns_are_the_fixed_the_varied_the_status_then_the_rest_sorted(tmp_path):
    plan = _plan(tmp_path)
    rows = [
        {"zeta": 1, "message": "m", "controller": "c", "alpha": 2},
        {"vary.plant.inertia.1": 0.5, "flight": 0, "status": "s", "beta": 3},
    ]
    assert campaign_run._columns(rows, plan) == [
        "flight",
        "controller",
        "seed",  # always, even where no row has one
        "vary.plant.inertia.1",  # the varied columns that some row has, in the plan's order
        "status",
        "message",
        "alpha",
        "beta",
        "zeta",
    ]
    assert campaign_run._columns([], plan) == ["flight", "controller", "seed"]


def test_table_fills_missing_cells_with_nulls():
    t = campaign_run._table([{"a": 1, "b": "x"}, {"a": 2}], ["b", "a"])
    assert t.schema.names == ["b", "a"]
    assert t.to_pydict() == {"b": ["x", None], "a": [1, 2]}


def test_a_table_is_written_to_a_hidden_temporary_then_renamed(tmp_path, monkeypatch):
    written: list[Path] = []
    real = pq.write_table

    def spy(table, where):
        written.append(Path(where))
        assert not (tmp_path / "flights.parquet").exists()  # the name appears only when whole
        real(table, where)

    monkeypatch.setattr(campaign_run.pq, "write_table", spy)
    table = pa.table({"a": [1, 2]})
    campaign_run._write_atomic(table, tmp_path / "flights.parquet")
    (tmp,) = written
    assert tmp.parent == tmp_path
    assert re.fullmatch(r"\.flights\.parquet\.[0-9a-f]{32}\.tmp", tmp.name), tmp.name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flights.parquet"]
    assert pq.read_table(tmp_path / "flights.parquet").equals(table)


def _write_parts(out: Path, parts: dict[str, list[dict[str, Any]]]) -> None:
    (out / "parts").mkdir(parents=True, exist_ok=True)
    for name, rows in parts.items():
        pq.write_table(pa.Table.from_pylist(rows), out / "parts" / name)


def test_parts_are_read_in_the_order_of_their_names(tmp_path):
    _write_parts(
        tmp_path,
        {
            "part-000002-000002.parquet": [{"flight": 2}],
            "part-000000-000001.parquet": [{"flight": 0}, {"flight": 1}],
            "other-000003.parquet": [{"flight": 3}],
            ".part-000004-000004.parquet.tmp": [{"flight": 4}],
        },
    )
    (tmp_path / "part-000005-000005.parquet").write_bytes(b"not in parts/")
    assert campaign_run._read_parts(tmp_path) == [{"flight": 0}, {"flight": 1}, {"flight": 2}]
    assert campaign_run._read_parts(tmp_path / "none") == []


def _row(k: int, name: str, **more: Any) -> dict[str, Any]:
    return {"flight": k, "controller": name, "seed": 100 + k, "status": "completed", **more}


def test_write_table_sorts_by_flight_and_the_plans_controller_order(tmp_path):
    plan = _plan(tmp_path)  # controllers: hinf-integral, chadc
    rows = [
        _row(1, "chadc", x=1.0, **{"timing.b": 1.0, "timing.a": 2.0}),
        _row(0, "chadc", x=2.0, **{"timing.b": 3.0, "timing.a": 4.0}),
        _row(1, "hinf-integral", x=3.0, **{"timing.b": 5.0, "timing.a": 6.0}),
        _row(0, "hinf-integral", x=4.0, **{"timing.b": 7.0, "timing.a": 8.0}),
    ]
    table = campaign_run.write_table(rows, plan, tmp_path)
    assert table.to_pydict() == {
        "flight": [0, 0, 1, 1],
        "controller": ["hinf-integral", "chadc", "hinf-integral", "chadc"],
        "seed": [100, 100, 101, 101],
        "status": ["completed"] * 4,
        "x": [4.0, 2.0, 3.0, 1.0],
    }
    assert pq.read_table(tmp_path / "flights.parquet").equals(table)
    assert pq.read_table(tmp_path / "timings.parquet").to_pydict() == {
        "flight": [0, 0, 1, 1],
        "controller": ["hinf-integral", "chadc", "hinf-integral", "chadc"],
        "timing.a": [8.0, 4.0, 6.0, 2.0],
        "timing.b": [7.0, 3.0, 5.0, 1.0],
    }
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "flights.parquet",
        "timings.parquet",
        "wiring.toml",
    ]


def test_collect_keeps_each_rows_first_copy_and_the_plans_flights(tmp_path):
    plan = _plan(tmp_path)  # 3 flights
    _write_parts(
        tmp_path,
        {
            "part-000000-000001.parquet": [_row(0, "chadc", x=1.0), _row(1, "chadc", x=2.0)],
            # flight 1 re-flown after its first result was written
            "part-000001-000002.parquet": [_row(1, "chadc", x=9.0), _row(2, "chadc", x=3.0)],
            "part-000003-000003.parquet": [_row(3, "chadc", x=4.0)],  # beyond the plan's flights
        },
    )
    table = campaign_run.collect(plan, tmp_path)
    assert table.to_pydict()["flight"] == [0, 1, 2]
    assert table.to_pydict()["x"] == [1.0, 2.0, 3.0]
    assert pq.read_table(tmp_path / "flights.parquet").equals(table)
    # one controller's row of a flight is enough for the flight to count as flown
    _write_parts(tmp_path, {"part-000004-000004.parquet": [_row(0, "hinf-integral", x=5.0)]})
    assert campaign_run.collect(plan, tmp_path).to_pydict()["x"] == [5.0, 1.0, 2.0, 3.0]


def test_collect_counts_only_the_plans_flights_as_missing(tmp_path):
    plan = _plan(tmp_path)
    _write_parts(
        tmp_path,
        {"part-000003-000009.parquet": [_row(k, "chadc") for k in (3, 9)] + [_row(1, "chadc")]},
    )
    with pytest.raises(CadcError) as err:
        campaign_run.collect(plan, tmp_path)
    assert str(err.value) == f"{tmp_path}: 2 flights not flown yet; complete them with --resume"
    assert not (tmp_path / "flights.parquet").exists()


# -- batches -------------------------------------------------------------------------------------


def test_a_batcher_measures_with_single_flights_first():
    b = campaign_run._Batcher([5, 3, 8], 4, 1.0)
    assert b.size() == 1 and b.times == [] and b.workers == 4 and b.target_s == 1.0
    assert b.next() == [5] and b.next() == [3] and b.next() == [8] and b.next() is None
    assert b.next() is None


def test_a_batcher_aims_at_the_target_from_the_median_of_the_last_200_flights():
    b = campaign_run._Batcher(list(range(1000)), 1, 6.0)
    b.record([5.0])
    b.record((1.0,) * 100)
    b.record([2.0] * 100)
    assert len(b.times) == 201
    # the last 200: median 1.5, 6 / 1.5 = 4 (with the 5.0 or one fewer, the median is 2)
    assert b.size() == 4
    assert b.next() == [0, 1, 2, 3] and b.pending[0] == 4 and len(b.pending) == 996


def test_a_batcher_rounds_its_size_and_takes_at_least_one_flight():
    b = campaign_run._Batcher(list(range(100)), 1, 2.0)
    b.record([0.8])
    assert b.size() == 2  # round(2.5)
    b.record([0.8, 0.8])
    assert b.size() == 2
    slow = campaign_run._Batcher(list(range(100)), 1, 1.0)
    slow.record([10.0])
    assert slow.size() == 1
    instant = campaign_run._Batcher(list(range(100)), 1, 1e-5)
    instant.record([0.0])
    assert instant.size() == 10  # a flight of no time counts as 1e-6 s


def test_a_batcher_shares_the_last_flights_among_the_workers():
    b = campaign_run._Batcher(list(range(20)), 3, 100.0)
    b.record([0.1])
    assert b.size() == 3  # 20 // (2 * 3)
    few = campaign_run._Batcher([7], 4, 100.0)
    few.record([0.1])
    assert few.size() == 1 and few.next() == [7]


# -- the output folder ---------------------------------------------------------------------------


def test_a_fresh_output_folder_gets_its_parts_folder_and_manifest(tmp_path):
    plan = _plan(tmp_path)
    out = tmp_path / "a" / "b"
    assert campaign_run._prepare_out(plan, out, resume=False) == set()
    assert (out / "parts").is_dir()
    assert (out / "campaign.json").read_text(encoding="utf-8") == to_json(plan.fingerprint()) + "\n"
    assert json.loads((out / "campaign.json").read_text()) == json.loads(
        to_json(plan.fingerprint())
    )
    # nothing flown yet: the same campaign starts afresh, with or without --resume
    assert campaign_run._prepare_out(plan, out, resume=False) == set()
    assert campaign_run._prepare_out(plan, out, resume=True) == set()
    # a file in parts/ that is not a part does not count as started
    (out / "parts" / ".part-000000-000000.parquet.tmp").write_bytes(b"")
    assert campaign_run._prepare_out(plan, out, resume=False) == set()


def test_a_started_folder_needs_resume_and_gives_the_flights_flown(tmp_path):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    campaign_run._prepare_out(plan, out, resume=False)
    _write_parts(out, {"part-000000-000002.parquet": [_row(0, "chadc"), _row(2, "chadc")]})
    with pytest.raises(ConfigError) as err:
        campaign_run._prepare_out(plan, out, resume=False)
    assert str(err.value) == (
        f"--out {out}: holds a campaign already; pass --resume to complete it, "
        "or choose another --out"
    )
    assert campaign_run._prepare_out(plan, out, resume=True) == {0, 2}


def test_a_folder_of_another_campaign_is_refused(tmp_path):
    plan = _plan(tmp_path)
    other = _plan(tmp_path, flights=5)
    out = tmp_path / "out"
    campaign_run._prepare_out(plan, out, resume=False)
    with pytest.raises(ConfigError) as err:
        campaign_run._prepare_out(other, out, resume=True)
    assert str(err.value) == (
        f"--out {out}: holds another campaign (or other --flights); --resume needs the "
        "same campaign file and --flights"
    )
    with pytest.raises(ConfigError, match="holds a campaign already"):
        campaign_run._prepare_out(other, out, resume=False)
    assert (out / "campaign.json").read_text(encoding="utf-8") == to_json(plan.fingerprint()) + "\n"


def test_a_part_is_named_by_its_lowest_and_highest_flight(tmp_path):
    plan = _plan(tmp_path)
    (tmp_path / "parts").mkdir()
    rows = [_row(12, "chadc", x=1.0), _row(3, "chadc", x=2.0), _row(7, "chadc")]
    campaign_run._write_part({"rows": rows, "flights": [12, 3, 7]}, plan, tmp_path)
    path = tmp_path / "parts" / "part-000003-000012.parquet"
    t = pq.read_table(path)
    assert t.schema.names == ["flight", "controller", "seed", "status", "x"]
    assert t.to_pydict()["x"] == [1.0, 2.0, None]
    assert [p.name for p in (tmp_path / "parts").iterdir()] == [path.name]


# -- the driver, serial --------------------------------------------------------------------------


def _spy_batchers(monkeypatch: Any) -> list[tuple[list[int], int, float]]:
    """The (pending flights, workers, target batch seconds) of every ``_Batcher`` made."""
    batchers: list[tuple[list[int], int, float]] = []
    real = campaign_run._Batcher

    class Spy(real):  # type: ignore[misc, valid-type]
        def __init__(self, pending, workers, target_s):
            batchers.append((list(pending), workers, target_s))
            super().__init__(pending, workers, target_s)

    monkeypatch.setattr(campaign_run, "_Batcher", Spy)
    return batchers


def _expected_table(plan: Any, flights: list[int]) -> dict[str, list[Any]]:
    rows = [_expected_row(plan, k, n) for k in flights for n in plan.controllers]
    names = ["flight", "controller", "seed", *plan.vary_columns(), "status", "message"]
    rest = sorted(k for k in rows[0] if k not in names and not k.startswith("timing."))
    return {c: [r[c] for r in rows] for c in names + rest}


def test_a_serial_campaign_flies_every_flight_and_writes_its_tables(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    seen: list[tuple[int, int]] = []
    batchers = _spy_batchers(monkeypatch)
    monkeypatch.setattr(campaign_run, "time", _Clock(start=100.0, step=0.5))
    outcome = campaign_run.run_campaign(
        plan, out, workers=1, progress=lambda d, n: seen.append((d, n)), target_batch_s=1e-9
    )
    assert outcome.table is not None
    assert outcome.table.to_pydict() == _expected_table(plan, [0, 1, 2])
    assert pq.read_table(out / "flights.parquet").equals(outcome.table)
    assert (outcome.out, outcome.flights, outcome.flown, outcome.skipped) == (out, 3, 3, 0)
    assert outcome.workers == 1 and outcome.where == "serial (this process)"
    assert outcome.wall_s == 0.5  # the driver's clock, read twice
    assert outcome.lost == [] and outcome.lost_message == ""
    assert seen == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert batchers == [([0, 1, 2], 1, 1e-9)]
    assert len(outcome.flight_times_s) == 3 and all(t > 0 for t in outcome.flight_times_s)
    parts = sorted(p.name for p in (out / "parts").iterdir())
    assert parts == [f"part-{k:06d}-{k:06d}.parquet" for k in range(3)]
    assert not (out / "logs").exists()
    # gains solved once per model, for the flights to fly
    assert len(fakes.solved) == 2
    # every flight flew on this process's default engine, after one warming per engine
    engines = {kw["engine"] for _, kw in fakes.simulated}
    assert engines == {"compiled"} and len(fakes.simulated) == 2 + 3 * 2


def test_a_campaign_stopped_after_some_batches_resumes_where_it_stopped(
    tmp_path, fakes, monkeypatch
):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    first = campaign_run.run_campaign(plan, out, workers=1, max_batches=2, target_batch_s=1e-9)
    assert first.table is None and first.flown == 2 and first.skipped == 0
    assert len(first.flight_times_s) == 2
    assert not (out / "flights.parquet").exists()
    fakes.solved.clear()
    seen: list[tuple[int, int]] = []
    second = campaign_run.run_campaign(
        plan, out, workers=1, resume=True, progress=lambda d, n: seen.append((d, n))
    )
    assert (second.flown, second.skipped) == (1, 2)
    assert seen == [(2, 3), (3, 3)]
    assert second.table is not None
    assert second.table.to_pydict() == _expected_table(plan, [0, 1, 2])
    # a finished campaign resumed: nothing to fly, no gains, the table again
    fakes.solved.clear()
    monkeypatch.setattr(
        campaign_run, "_execute", lambda *a: pytest.fail("flew with nothing pending")
    )
    third = campaign_run.run_campaign(plan, out, workers=1, resume=True)
    assert (third.flown, third.skipped) == (0, 3) and fakes.solved == []
    assert third.table is not None and third.table.equals(second.table)


def test_one_batch_of_a_campaign_stops_there(tmp_path, fakes):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    one = campaign_run.run_campaign(plan, out, workers=1, max_batches=1, target_batch_s=1e-9)
    assert one.flown == 1 and one.table is None
    assert [p.name for p in (out / "parts").iterdir()] == ["part-000000-000000.parquet"]


def test_a_campaign_with_logs_writes_them_in_its_folder(tmp_path, fakes):
    plan = _plan(tmp_path, flights=1)
    out = tmp_path / "out"
    campaign_run.run_campaign(plan, out, workers=1, logs=True, engine="numpy")
    assert sorted(p.name for p in (out / "logs").iterdir()) == [
        "flight-000000-chadc.parquet",
        "flight-000000-hinf-integral.parquet",
    ]
    assert {kw["engine"] for _, kw in fakes.simulated} == {"numpy"}
    # the folder may exist already (a resumed campaign)
    campaign_run.run_campaign(plan, out, workers=1, logs=True, resume=True)


def test_the_driver_refuses_no_workers(tmp_path, fakes):
    plan = _plan(tmp_path)
    with pytest.raises(ConfigError) as err:
        campaign_run.run_campaign(plan, tmp_path / "out", workers=0)
    assert str(err.value) == "--workers: expected at least 1, got 0"
    assert not (tmp_path / "out").exists()


def test_the_driver_picks_serial_or_dask_from_workers_and_scheduler(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=1)
    calls: list[tuple[Any, ...]] = []

    def execute(plan_, pending, gains, logs, engine, scheduler, workers, target_s, outcome):
        calls.append((pending, logs, engine, scheduler, workers, target_s, outcome.workers))
        return iter(())

    monkeypatch.setattr(campaign_run, "_execute", execute)
    monkeypatch.setattr(os, "cpu_count", lambda: 3)
    campaign_run.run_campaign(plan, tmp_path / "a", target_batch_s=2.5)
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    campaign_run.run_campaign(plan, tmp_path / "b")
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://env:1")
    campaign_run.run_campaign(plan, tmp_path / "c", workers=2, engine="numpy")
    campaign_run.run_campaign(plan, tmp_path / "d", scheduler="tcp://arg:2", logs=True)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "")
    campaign_run.run_campaign(plan, tmp_path / "e", workers=2)
    assert calls == [
        ([0], None, "compiled", None, 3, 2.5, 3),
        ([0], None, "compiled", None, 1, 1.0, 1),
        ([0], None, "numpy", "tcp://env:1", 2, 1.0, 2),
        ([0], tmp_path / "d" / "logs", "compiled", "tcp://arg:2", 1, 1.0, 1),
        ([0], None, "compiled", None, 2, 1.0, 2),
    ]


# -- the driver on Dask (a stand-in for distributed) ---------------------------------------------


class KilledWorError(Exception):
    pass


KilledWorError.__name__ = "KilledWorker"


class _Future:
    def __init__(self, key: str, run: Any, lost: bool) -> None:
        self.key, self._run, self._lost = key, run, lost

    def result(self) -> Any:
        if self._lost:
            raise KilledWorError("worker died")
        return self._run()


class _AsCompleted:
    def __init__(self, log: list[Any]) -> None:
        self.queue: deque[_Future] = deque()
        self.log = log

    def add(self, fut: _Future) -> None:
        self.queue.append(fut)

    def __iter__(self):
        while self.queue:
            fut = self.queue.popleft()
            self.log.append(("result", fut.key))
            yield fut


class _Scattered:
    def __init__(self, obj: Any) -> None:
        self.obj = obj


_TRIM = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
_METHOD = "distributed.worker.multiprocessing-method"


class _FakeDistributed:
    """``distributed``'s Client, LocalCluster and as_completed, noting what they are asked."""

    def __init__(self, lose: set[int] = frozenset(), connect: Exception | None = None) -> None:
        self.log: list[Any] = []
        self.lose, self.connect = lose, connect
        fake = self

        class LocalCluster:
            def __init__(self, **kw: Any) -> None:
                import dask

                fake.log.append(("cluster", kw))
                fake.config = {
                    "trim": dask.config.get(_TRIM, "unset"),
                    "method": dask.config.get(_METHOD, "unset"),
                }
                fake.cluster = self

            def close(self) -> None:
                fake.log.append(("cluster.close",))

        class Client:
            def __init__(self, address: Any, **kw: Any) -> None:
                fake.log.append(("client", address, kw))
                if isinstance(address, str) and fake.connect is not None:
                    raise fake.connect

            def wait_for_workers(self, n: int, **kw: Any) -> None:
                fake.log.append(("wait", n, kw))

            def scheduler_info(self) -> dict[str, Any]:
                return {"workers": {"w1": {"nthreads": 1}, "w2": {"nthreads": 2}}}

            def scatter(self, obj: Any, **kw: Any) -> _Scattered:
                fake.log.append(("scatter", type(obj).__name__, kw))
                return _Scattered(obj)

            def submit(self, fn: Any, *args: Any, **kw: Any) -> _Future:
                plan_f, batch, gains_f, logs, engine = args
                assert isinstance(plan_f, _Scattered) and isinstance(gains_f, _Scattered)
                fake.log.append(("submit", fn, list(batch), logs, engine, kw))

                def run() -> Any:
                    return fn(plan_f.obj, batch, gains_f.obj, logs, engine)

                return _Future(kw["key"], run, batch[0] in fake.lose)

            def close(self) -> None:
                fake.log.append(("client.close",))

        self.module = types.ModuleType("distributed")
        self.module.Client = Client  # type: ignore[attr-defined]
        self.module.LocalCluster = LocalCluster  # type: ignore[attr-defined]
        self.module.as_completed = lambda: _AsCompleted(self.log)  # type: ignore[attr-defined]

    def install(self, monkeypatch: pytest.MonkeyPatch) -> _FakeDistributed:
        monkeypatch.setitem(__import__("sys").modules, "distributed", self.module)
        return self

    def kinds(self) -> list[str]:
        return [e[0] for e in self.log]

    def submits(self) -> list[tuple[Any, ...]]:
        return [e for e in self.log if e[0] == "submit"]


def test_a_local_dask_cluster_is_forked_and_fed_two_batches_per_worker(
    tmp_path, fakes, monkeypatch
):
    plan = _plan(tmp_path, flights=6)
    dist = _FakeDistributed().install(monkeypatch)
    warmed: list[tuple[Any, ...]] = []
    real_warm = campaign_run.warm_kernels
    monkeypatch.setattr(campaign_run, "warm_kernels", lambda *a: warmed.append(a) or real_warm(*a))
    monkeypatch.setattr(campaign_run, "WORKER_START", "fork")
    out = tmp_path / "out"
    import dask

    before = dask.config.get(_TRIM, "unset"), dask.config.get(_METHOD, "unset")
    outcome = campaign_run.run_campaign(
        plan, out, workers=2, logs=True, engine="numpy", target_batch_s=1e-9
    )
    gains = _gains(plan, list(range(6)))
    assert warmed == [(plan, gains, "numpy")]  # before the workers are forked
    assert dist.config == {"trim": None, "method": "fork"}
    assert dist.log[0] == (
        "cluster",
        {
            "n_workers": 2,
            "threads_per_worker": 1,
            "processes": True,
            "host": "127.0.0.1",
            "dashboard_address": None,
            "silence_logs": 40,
        },
    )
    assert dist.log[1] == ("client", dist.cluster, {})
    assert dist.log[2:4] == [
        ("scatter", "CampaignPlan", {"broadcast": True, "hash": False}),
        ("scatter", "dict", {"broadcast": True, "hash": False}),
    ]
    # two batches per worker in flight, then one more as each finishes
    assert dist.kinds()[4:] == ["submit"] * 4 + ["result", "submit"] * 2 + ["result"] * 4 + [
        "client.close",
        "cluster.close",
    ]
    logs = str(out / "logs")
    for e, k in zip(dist.submits(), range(6), strict=True):
        assert e[:5] == ("submit", campaign_flight.fly_batch, [k], logs, "numpy")
        assert set(e[5]) == {"pure", "key"} and e[5]["pure"] is False
        assert re.fullmatch(rf"cadc-flights-{k}-[0-9a-f]{{8}}", e[5]["key"]), e[5]["key"]
    assert len({e[5]["key"] for e in dist.submits()}) == 6
    assert outcome.where == "local Dask cluster, 2 worker processes (forked)"
    assert outcome.workers == 2 and outcome.flown == 6 and outcome.lost == []
    assert outcome.table is not None
    assert outcome.table.to_pydict() == _expected_table(plan, list(range(6)))
    assert len(list((out / "logs").iterdir())) == 12
    # the settings hold for the cluster's start only
    assert (dask.config.get(_TRIM, "unset"), dask.config.get(_METHOD, "unset")) == before


def test_a_local_dask_cluster_sizes_its_batches_from_the_workers(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=6)
    _FakeDistributed().install(monkeypatch)
    batchers = _spy_batchers(monkeypatch)
    campaign_run.run_campaign(plan, tmp_path / "out", workers=3, target_batch_s=0.25)
    assert batchers == [(list(range(6)), 3, 0.25)]


@pytest.mark.parametrize("start", ["spawn", "forkserver-or-none"])
def test_workers_that_cannot_be_forked_are_spawned_without_warming(
    tmp_path, fakes, monkeypatch, start
):
    plan = _plan(tmp_path, flights=2)
    dist = _FakeDistributed().install(monkeypatch)
    monkeypatch.setattr(campaign_run, "warm_kernels", lambda *a: pytest.fail("warmed"))
    monkeypatch.setattr(campaign_run, "WORKER_START", start)
    outcome = campaign_run.run_campaign(plan, tmp_path / "out", workers=2)
    assert dist.config["method"] == "spawn"
    assert outcome.where == "local Dask cluster, 2 worker processes (spawned)"
    assert outcome.table is not None


def test_a_lost_batch_is_noted_and_the_rest_fly(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=4)
    dist = _FakeDistributed(lose={1}).install(monkeypatch)
    outcome = campaign_run.run_campaign(plan, tmp_path / "out", workers=1, scheduler="tcp://h:1")
    assert outcome.lost == [1]
    assert outcome.lost_message == "KilledWorker: worker died"
    assert outcome.flown == 3 and outcome.table is None
    # the lost batch's slot is refilled: every other flight is flown
    flown = sorted(p.name for p in (tmp_path / "out" / "parts").iterdir())
    assert flown == [f"part-{k:06d}-{k:06d}.parquet" for k in (0, 2, 3)]
    assert dist.kinds().count("submit") == 4


def test_a_dask_scheduler_is_used_with_its_workers_threads(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=8)
    dist = _FakeDistributed().install(monkeypatch)
    monkeypatch.setattr(campaign_run, "warm_kernels", lambda *a: pytest.fail("warmed here"))
    outcome = campaign_run.run_campaign(plan, tmp_path / "out", workers=5, scheduler="tcp://h:1")
    assert dist.log[:2] == [
        ("client", "tcp://h:1", {"timeout": "20s"}),
        ("wait", 1, {"timeout": 60}),
    ]
    assert "cluster" not in dist.kinds() and dist.kinds()[-1] == "client.close"
    assert outcome.workers == 3  # 1 + 2 threads, whatever --workers says
    assert outcome.where == "Dask cluster at tcp://h:1, 3 worker threads"
    assert dist.kinds()[4:10] == ["submit"] * 6  # two per worker thread
    assert outcome.table is not None


@pytest.mark.parametrize("exc", [OSError("refused"), TimeoutError("too slow")])
def test_a_scheduler_that_cannot_be_reached_is_a_config_error(tmp_path, fakes, monkeypatch, exc):
    plan = _plan(tmp_path, flights=1)
    _FakeDistributed(connect=exc).install(monkeypatch)
    with pytest.raises(ConfigError) as err:
        campaign_run.run_campaign(plan, tmp_path / "out", scheduler="tcp://h:1")
    assert str(err.value) == f"--scheduler tcp://h:1: cannot connect ({exc})"
    assert err.value.__cause__ is None and err.value.__suppress_context__


def test_a_dask_run_stopped_early_closes_its_client_and_cluster(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=6)
    dist = _FakeDistributed().install(monkeypatch)
    outcome = campaign_run.run_campaign(
        plan, tmp_path / "out", workers=2, max_batches=1, target_batch_s=1e-9
    )
    assert outcome.flown == 1
    assert dist.kinds()[-2:] == ["client.close", "cluster.close"]


# -- one flight alone ----------------------------------------------------------------------------


def test_flight_k_alone_is_its_rows_as_a_table(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path)
    warmed: list[tuple[Any, ...]] = []
    monkeypatch.setattr(campaign_run, "warm_kernels", lambda *a: warmed.append(a))
    out = tmp_path / "a" / "b"
    table = campaign_run.flight_rows(plan, 2, out)
    assert table.to_pydict() == _expected_table(plan, [2])
    assert pq.read_table(out / "flights.parquet").equals(table)
    assert warmed == [(plan, _gains(plan, [2]), "compiled")]
    assert {kw["engine"] for _, kw in fakes.simulated} == {"compiled"}
    campaign_run.flight_rows(plan, 1, out)  # the folder may exist


def test_flight_k_refuses_a_campaigns_folder_and_a_flight_out_of_range(tmp_path, fakes):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    campaign_run._prepare_out(plan, out, resume=False)
    with pytest.raises(ConfigError) as err:
        campaign_run.flight_rows(plan, 0, out)
    assert str(err.value) == f"--out {out}: holds a whole campaign; give --flight another --out"
    with pytest.raises(ConfigError, match="--flight 3: expected 0 <= K < 3"):
        campaign_run.flight_rows(plan, 3, tmp_path / "other")
    assert fakes.solved == [] and not (tmp_path / "other").exists()


# -- found by the mutation run -------------------------------------------------------------------


def test_without_resume_a_folder_without_a_manifest_counts_nothing_as_flown(tmp_path):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    _write_parts(out, {"part-000000-000000.parquet": [_row(0, "chadc")]})
    assert campaign_run._prepare_out(plan, out, resume=False) == set()
    assert (out / "campaign.json").is_file()
    assert campaign_run._prepare_out(plan, out, resume=True) == {0}


def test_a_started_campaign_is_not_resumed_unless_asked(tmp_path, fakes):
    plan = _plan(tmp_path)
    out = tmp_path / "out"
    campaign_run.run_campaign(plan, out, workers=1, max_batches=1, target_batch_s=1e-9)
    with pytest.raises(ConfigError, match="pass --resume to complete it"):
        campaign_run.run_campaign(plan, out, workers=1)


def test_the_driver_and_flight_k_solve_the_gains_of_the_flights_they_fly(tmp_path, fakes):
    plan = _plan(tmp_path, _with_vary("vehicle.mass", "[0.5, 0.6, 0.7]"), flights=8)
    masses = [float(plan.draw(k).draws[0]) for k in range(8)]
    campaign_run.flight_rows(plan, 3, tmp_path / "alone")
    assert {v.mass for _, v in fakes.solved} == {masses[3]} and len(fakes.solved) == 2
    fakes.solved.clear()
    out = tmp_path / "out"
    campaign_run.run_campaign(plan, out, workers=1, max_batches=1, target_batch_s=1e-9)
    assert {v.mass for _, v in fakes.solved} == set(masses)
    # resumed: the gains of the flights still to fly only
    fakes.solved.clear()
    campaign_run.run_campaign(plan, out, workers=1, resume=True)
    assert {v.mass for _, v in fakes.solved} == set(masses[1:])  # flight 0 flew


def test_every_lost_batch_is_noted(tmp_path, fakes, monkeypatch):
    plan = _plan(tmp_path, flights=4)
    _FakeDistributed(lose={1, 2}).install(monkeypatch)
    outcome = campaign_run.run_campaign(plan, tmp_path / "out", workers=1, scheduler="tcp://h:1")
    assert outcome.lost == [1, 2] and outcome.flown == 2


def test_a_batch_holds_blas_to_one_thread_whatever_it_was(tmp_path, monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    plan = _plan(tmp_path)
    seen: list[list[int]] = []

    def fly(p, k, g, **kw):
        seen.append([pool["num_threads"] for pool in threadpool_info()])
        return []

    monkeypatch.setattr(campaign_flight, "fly_flight", fly)
    monkeypatch.setattr(campaign_flight, "warm_kernels", lambda *a: None)
    with threadpool_limits(limits=2):
        # (SCS's bundled OpenBLAS, once loaded, is built single-threaded: it stays at 1)
        assert any(pool["num_threads"] == 2 for pool in threadpool_info())
        campaign_flight.fly_batch(plan, [0, 1], {}, None, "compiled")
    assert len(seen) == 2 and seen[0] and all(n == [1] * len(n) for n in seen), seen
