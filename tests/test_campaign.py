"""Campaigns (docs/guide/campaigns.md): files, sampling, reproducible tables whatever runs them,
resume, errors."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cadc.campaign import flight as campaign_flight
from cadc.campaign import load_campaign, run_campaign, summarize
from cadc.campaign.run import flight_rows
from cadc.cli import app

SHORT = """
name = "short"
flights = 4
seed = 7
controllers = ["chadc", "hinf-integral"]

[scenario]
extends = "paper-step20"
duration = 1.5

[[vary]]
key = "plant.mass"
mode = "scale"
distribution = "uniform"
low = 0.8
high = 1.2

[[vary]]
key = "plant.inertia"
mode = "scale"
distribution = "normal"
mean = 1.0
std = 0.1
low = 0.7
high = 1.3
"""

runner = CliRunner()


@pytest.fixture(scope="module")
def short_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "short.toml"
    path.write_text(SHORT, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def serial(short_file: Path, tmp_path_factory: pytest.TempPathFactory):
    plan = load_campaign(short_file)
    out = tmp_path_factory.mktemp("serial")
    outcome = run_campaign(plan, out, workers=1)
    return plan, outcome.table


def test_table_has_one_row_per_flight_and_controller(serial):
    plan, table = serial
    assert table.num_rows == 4 * 2
    names = table.schema.names
    assert names[:3] == ["flight", "controller", "seed"]
    for col in ("vary.plant.mass", "vary.plant.inertia.2", "status", "message", "mpc.failures"):
        assert col in names
    assert not any(n.startswith("timing.") or n == "wall_time_s" for n in names)
    d = table.to_pydict()
    assert d["flight"] == [0, 0, 1, 1, 2, 2, 3, 3]
    assert d["controller"][:2] == ["chadc", "hinf-integral"]
    # paired: both controllers fly the same draws
    assert d["vary.plant.mass"][0] == d["vary.plant.mass"][1]
    assert all(0.7 <= v <= 1.3 for v in d["vary.plant.inertia.0"])
    assert set(d["status"]) == {"completed"}
    doc = summarize(table, plan.controllers, plan.campaign.seed)
    assert doc["controllers"]["chadc"]["status"] == {"completed": 4}
    pair = doc["pairs"]["chadc vs hinf-integral"]
    assert pair["paired_flights"] == 4 and len(pair["median_ratio_ci95"]) == 2
    assert "paired flights" in doc["verdict"]


def test_flight_draws_do_not_depend_on_the_number_of_flights(short_file):
    a, b = load_campaign(short_file), load_campaign(short_file, flights=50)
    assert a.draw(3).seed == b.draw(3).seed
    child = np.random.SeedSequence(7).spawn(4)[3]
    # the seed is the second grandchild's (tests/test_campaign_rules.py checks the whole rule)
    assert a.draw(3).seed == int(child.spawn(2)[1].generate_state(1, np.uint64)[0]) >> 1
    assert a.draw(3).draws[0] == b.draw(3).draws[0]


def test_local_dask_cluster_gives_the_serial_table(serial, tmp_path):
    plan, table = serial
    outcome = run_campaign(plan, tmp_path, workers=2)
    assert "Dask" in outcome.where
    # on Linux the workers are forked from this process, its kernels loaded
    assert ("(forked)" in outcome.where) == sys.platform.startswith("linux")
    assert outcome.table.equals(table)


def test_killed_then_resumed_gives_the_same_table(serial, tmp_path):
    plan, table = serial
    first = run_campaign(plan, tmp_path, workers=1, max_batches=2, target_batch_s=1e-9)
    assert first.table is None and first.flown == 2  # as if killed after two batches
    with pytest.raises(Exception, match="--resume"):
        run_campaign(plan, tmp_path, workers=1)
    second = run_campaign(plan, tmp_path, workers=1, resume=True)
    assert second.skipped == 2 and second.flown == 2
    assert second.table.equals(table)


def test_flight_k_reproduces_its_rows(serial, tmp_path):
    plan, table = serial
    alone = flight_rows(plan, 2, tmp_path)
    full = table.filter(np.array(table.column("flight").to_pylist()) == 2)
    assert alone.equals(full.select(alone.schema.names))
    assert pq.read_table(tmp_path / "flights.parquet").equals(alone)


def test_a_raising_flight_is_recorded_and_the_rest_fly(short_file, tmp_path, monkeypatch):
    plan = load_campaign(short_file, flights=3)
    real = campaign_flight.simulate

    def flaky(scenario, **kw):
        if scenario.name.endswith("#1") and scenario.inner.controller == "chadc":
            raise RuntimeError("boom")
        return real(scenario, **kw)

    monkeypatch.setattr(campaign_flight, "simulate", flaky)
    d = run_campaign(plan, tmp_path, workers=1).table.to_pydict()
    assert d["status"] == ["completed", "completed", "error", "completed", "completed", "completed"]
    assert d["message"][2] == "RuntimeError: boom"
    assert d["tracking_rmse_m"][2] is None


def test_cli_writes_every_output(short_file, tmp_path):
    res = runner.invoke(app, ["campaign", str(short_file), "--flights", "2", "--workers", "1",
                              "--out", str(tmp_path), "--logs"])  # fmt: skip
    assert res.exit_code == 0, res.output
    for name in ("flights.parquet", "summary.json", "report.html", "cdf_tracking_rmse.png",
                 "metrics_vs_parameters.png", "failures.png"):  # fmt: skip
        assert (tmp_path / name).is_file(), name
    assert len(list((tmp_path / "logs").glob("*.parquet"))) == 4
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "tracked better" in html and "<script src=" not in html  # JS inlined
    assert "verdict" in json.loads((tmp_path / "summary.json").read_text())


BAD = [
    ('flights = 3\nbogus = 1\n', "bogus"),
    ('flights = 3\n[[vary]]\nkey = "plant.mas"\ndistribution = "uniform"\nlow = 0.4\nhigh = 0.6\n',
     "plant.mas"),
    ('flights = 3\n[[vary]]\nkey = "plant.mass"\ndistribution = "normal"\nmean = 0.5\nstd = 0.05\n',
     "plant.mass"),
    ('flights = 3\n[[vary]]\nkey = "plant.mass"\ndistribution = "uniform"\nlow = -0.1\n'
     'high = 0.6\n',
     "plant.mass"),
    ('flights = 3\n[[vary]]\nkey = "disturbances.5.force"\ndistribution = "uniform"\nlow = 0\n'
     'high = 1\n', "disturbances.5"),
    ('flights = 3\n[[vary]]\nkey = "plant.inertia"\ndistribution = "uniform"\nlow = [1e-3, 1e-3]\n'
     'high = 1e-2\n', "plant.inertia"),
    ('flights = 3\n[[vary]]\nkey = "mpc.horizon"\ndistribution = "loguniform"\nlow = 0\nhigh = 2\n',
     "vary[0]"),
    ('flights = 0\n', "flights"),
]  # fmt: skip


@pytest.mark.parametrize(("body", "named"), BAD)
def test_bad_campaign_files_exit_2_naming_the_key(tmp_path, body, named):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\nscenario = "paper-step20"\n{body}', encoding="utf-8")
    out = tmp_path / "out"
    res = runner.invoke(app, ["campaign", str(path), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert named in res.output and "Traceback" not in res.output
    assert not out.exists()


def test_builtin_campaign_loads():
    plan = load_campaign("robustness-square")
    assert plan.flights == 1000 and plan.controllers == ["chadc", "hinf-integral", "se3"]
    sc = plan.scenario(plan.draw(0))
    assert sc.disturbances[0].kind == "gust" and sc.wind is not None and sc.sensors is not None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_a_real_dask_scheduler_gives_the_serial_table(serial, tmp_path):
    plan, table = serial
    port = _free_port()
    bindir = Path(sys.executable).parent
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen(
        [bindir / "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker = subprocess.Popen(
        [bindir / "dask", "worker", f"tcp://127.0.0.1:{port}", "--nworkers", "2",
         "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(1.0)
        outcome = run_campaign(plan, tmp_path, scheduler=f"tcp://127.0.0.1:{port}")
        assert "127.0.0.1" in outcome.where
        assert outcome.table.equals(table)
    finally:
        for p in (worker, sched):
            p.terminate()
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
