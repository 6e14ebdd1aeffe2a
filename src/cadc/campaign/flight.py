"""One flight of a campaign, and a batch of them: what a worker runs.

A worker rebuilds each flight's scenario from the plan (sampling is a pure function of the
flight number), draws the flight's world once (:func:`cadc.sim.simulator.flight_inputs`: every
controller flies the same wind, noise and disturbance), flies every controller on it with the
gains the client synthesised, and returns one row per controller. Whatever the flights share is
built once per process: the kernels (:func:`warm_kernels`), the MPC's matrices
(:func:`cadc.outer.build.shared_qp`), the observers' holds, and the latest flight's log, which the
next one refills (:class:`cadc.sim.simulator.LogScratch`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from cadc.campaign.spec import CampaignPlan
from cadc.errors import CadcError
from cadc.scenario import Scenario
from cadc.sim.result import log_columns, to_json
from cadc.sim.setup import resolve_gains
from cadc.sim.simulator import FlightInputs, LogScratch, flight_inputs, simulate

TIMING_KEYS = ("wall_time_s", "realtime_factor", "mpc.solve_time_us")

Gains = Any  # ChadcGains | IntegralHinfGains | str (the message of a synthesis that raised)


# -- one flight ----------------------------------------------------------------------------------


def gain_key(scenario: Scenario) -> str:
    """What the gains of a scenario depend on: its ``[inner]`` and ``[vehicle]`` tables."""
    return f"{scenario.inner.model_dump_json()}|{scenario.vehicle.model_dump_json()}"


def _flatten(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{name}."))
        elif (
            isinstance(v, list | tuple)
            and v
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ):
            out.update({f"{name}.{i}": x for i, x in enumerate(v)})
        elif isinstance(v, list | tuple):  # records (disturbance events, MPC events): JSON text
            out[name] = to_json(list(v))
        else:
            out[name] = v
    return out


def _metric_cells(metrics: Any) -> dict[str, Any]:
    m = metrics.to_dict() if hasattr(metrics, "to_dict") else dict(metrics)
    m = {k: v for k, v in m.items() if k not in ("scenario", "controller", "status")}
    cells = {}
    for k, v in _flatten(m).items():
        timing = any(k == t or k.startswith(f"{t}.") for t in TIMING_KEYS)
        cells[f"timing.{k}" if timing else k] = v
    return cells


#: the latest flight's log in each thread, refilled by its next flight of the same layout (a
#: Dask worker with several threads flies a batch in each)
_SCRATCH = threading.local()


def _scratch() -> LogScratch:
    held: LogScratch | None = getattr(_SCRATCH, "log", None)
    if held is None:
        held = _SCRATCH.log = LogScratch()
    return held


def fly_flight(
    plan: CampaignPlan,
    k: int,
    gains: dict[str, Gains],
    *,
    logs: Path | None = None,
    engine: str = "compiled",
) -> list[dict[str, Any]]:
    """Fly flight ``k`` with every controller: one row each; never raises for a flight."""
    draw = plan.draw(k)
    common: dict[str, Any] = {"flight": k, "seed": draw.seed}
    for v, d in zip(plan.vary, draw.draws, strict=True):
        common.update(v.record(d))
    rows = []
    scenario: Scenario | None = None
    inputs: FlightInputs | None = None
    problem = ""
    start = time.perf_counter()
    try:
        scenario = plan.scenario(draw)
        inputs = flight_inputs(scenario)  # drawn once: every controller flies the same world
    except Exception as exc:  # an impossible combination of draws: recorded, the rest goes on
        problem = f"{type(exc).__name__}: {exc}"
    for name in plan.controllers:
        row: dict[str, Any] = {**common, "controller": name}
        try:
            if scenario is None or inputs is None:
                raise CadcError(problem)
            sc = scenario.with_controller(name)
            g = gains.get(gain_key(sc))
            if isinstance(g, str):
                raise CadcError(f"gains: {g}")
            kw: dict[str, Any] = {"engine": engine, "inputs": inputs, "scratch": _scratch()}
            result = simulate(sc, gains=g, **kw)
            row.update(status=result.status.value, message=result.message)
            row.update(_metric_cells(result.metrics))
            if logs is not None:
                cols = log_columns()
                arr = result.log_array()
                table = pa.table({c: arr[:, i] for i, c in enumerate(cols)})
                pq.write_table(table, logs / f"flight-{k:06d}-{name}.parquet")
        except Exception as exc:
            row.update(status="error", message=f"{type(exc).__name__}: {exc}")
        now = time.perf_counter()
        row["timing.row_s"] = now - start
        start = now
        rows.append(row)
    return rows


# -- gains, once per distinct controller model ---------------------------------------------------


def resolve_campaign_gains(plan: CampaignPlan, flights: Sequence[int]) -> dict[str, Gains]:
    """Gains for every distinct ``[inner]`` x ``[vehicle]`` the flights fly, each solved once.

    A synthesis that raises is kept as its message: the flights that need it are recorded as
    errors and the campaign goes on.
    """
    touches = any(v.path[0] in ("vehicle", "inner") for v in plan.vary)
    scenarios: list[Scenario] = []
    if touches:
        for k in flights:
            try:
                scenarios.append(plan.scenario(plan.draw(k)))
            except CadcError:
                continue  # recorded by the flight itself
    else:
        scenarios.append(Scenario(**plan.base_raw))
    out: dict[str, Gains] = {}
    for sc in scenarios:
        for name in plan.controllers:
            s = sc.with_controller(name)
            key = gain_key(s)
            if key in out:
                continue
            try:
                out[key] = resolve_gains(s.inner, s.vehicle)
            except Exception as exc:
                out[key] = f"{type(exc).__name__}: {exc}"
    return out


# -- workers -------------------------------------------------------------------------------------

_WARMED: set[str] = set()


def warm_kernels(plan: CampaignPlan, gains: dict[str, Gains], engine: str) -> None:
    """Load the compiled kernels once per process: a one-re-plan flight of the base scenario."""
    key = f"{engine}"
    if key in _WARMED:
        return
    raw = dict(plan.base_raw)
    raw["duration"] = raw.get("mpc", {}).get("replan_interval", 1.0)
    raw["disturbances"] = []
    try:
        sc = Scenario(**raw)
        for name in plan.controllers:
            s = sc.with_controller(name)
            g = gains.get(gain_key(s))
            simulate(s, gains=None if isinstance(g, str) else g, engine=engine)  # type: ignore[arg-type]
    except Exception:  # warming is an optimisation; a real flight reports any problem
        pass
    _WARMED.add(key)


def fly_batch(
    plan: CampaignPlan,
    flights: list[int],
    gains: dict[str, Gains],
    logs: str | None,
    engine: str,
) -> dict[str, Any]:
    """A task: warm once per worker, then fly ``flights``; their rows and per-flight times.

    The BLAS and OpenMP thread pools are held to one thread meanwhile (threadpoolctl): cadc's
    kernels are serial, so a serial run uses one core and each worker its own; a pool's idle
    threads would otherwise spin on the other cores.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        warm_kernels(plan, gains, engine)
        rows: list[dict[str, Any]] = []
        times: list[float] = []
        for k in flights:
            t0 = time.perf_counter()
            rows += fly_flight(plan, k, gains, logs=Path(logs) if logs else None, engine=engine)
            times.append(time.perf_counter() - t0)
    return {"flights": flights, "rows": rows, "times": times}
