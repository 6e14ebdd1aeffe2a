"""A campaign's ``report.html`` (docs/guide/campaigns.md): its tables against numpy on the
campaign's own ``flights.parquet``, and the page in headless Chromium at 1280 px (no horizontal
overflow, every figure with a title and axis labels, no script error).

A tiny campaign is flown once through the command line: the windy square for 2 s, with the mass,
the inertia, the turbulence level and a step force varied; the strong forces make some flights
fail, so the failures table has rows.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cadc.campaign import summarize
from cadc.cli import app
from cadc.report.campaign import write_report
from cadc.report.campaign_tables import (
    FAILURES_SHOWN,
    controller_rows,
    failure_rows,
    parameter_groups,
    varied_columns,
)

TINY = """
name = "tiny-report"
flights = 8
seed = 3
controllers = ["chadc", "hinf-integral", "se3"]

[scenario]
extends = "windy-square"
duration = 2.0

[[scenario.disturbances]]
kind = "step"
start = 0.5
force = [0.0, 0.0, 0.0]

[[vary]]
key = "plant.mass"
mode = "scale"
distribution = "uniform"
low = 0.8
high = 1.2

[[vary]]
key = "plant.inertia"
mode = "scale"
distribution = "uniform"
low = 0.9
high = 1.1

[[vary]]
key = "wind.turbulence"
distribution = "choice"
values = ["light", "moderate", "severe"]

[[vary]]
key = "disturbances.0.force"
distribution = "uniform"
low = -12.0
high = 12.0
"""
CONTROLLERS = ["chadc", "hinf-integral", "se3"]


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("tiny-report")
    (folder / "tiny.toml").write_text(TINY, encoding="utf-8")
    out = folder / "out"
    res = CliRunner().invoke(
        app, ["campaign", str(folder / "tiny.toml"), "--workers", "1", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    return out


def _columns(out: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(out / "flights.parquet")
    return {n: np.asarray(t.column(n).to_numpy(zero_copy_only=False)) for n in t.schema.names}


def test_the_flown_campaign_has_failures_and_varied_parameters(flown):
    d = _columns(flown)
    assert (d["status"] != "completed").any() and (d["status"] == "completed").any()
    assert len(varied_columns(pq.read_table(flown / "flights.parquet"))) == 8


def test_controller_table_against_numpy(flown):
    table = pq.read_table(flown / "flights.parquet")
    d = _columns(flown)
    summary = json.loads((flown / "summary.json").read_text())
    rows = controller_rows(table, CONTROLLERS, seed=3)
    assert [r.controller for r in rows] == CONTROLLERS
    for r in rows:
        mine = d["controller"] == r.controller
        ok = mine & (d["status"] == "completed")
        assert r.flights == mine.sum() == 8
        assert r.completed == ok.sum()
        assert r.completed_fraction == pytest.approx(ok.sum() / mine.sum(), abs=1e-12)
        statuses, counts = np.unique(d["status"][mine & ~ok], return_counts=True)
        assert r.not_completed == dict(zip(statuses.tolist(), counts.tolist(), strict=True))
        v = d["tracking_rmse_m"][ok].astype(float)
        if v.size == 0:
            assert r.median_rmse is None and r.median_rmse_ci95 is None
            continue
        assert r.median_rmse == pytest.approx(np.median(v), rel=1e-12)
        assert r.p90_rmse == pytest.approx(np.percentile(v, 90), rel=1e-12)
        q = summary["controllers"][r.controller]["metrics"]["tracking_rmse_m"]  # the same numbers
        assert r.median_rmse == pytest.approx(q["p50"], rel=1e-12)
        assert r.p90_rmse == pytest.approx(q["p90"], rel=1e-12)
        # a percentile-bootstrap interval lies within the data and holds the estimate
        for est, ci in ((r.median_rmse, r.median_rmse_ci95), (r.p90_rmse, r.p90_rmse_ci95)):
            assert ci is not None
            assert v.min() <= ci[0] <= est <= ci[1] <= v.max()
        lo, hi = r.completed_ci95 or (np.nan, np.nan)
        assert 0.0 <= lo <= r.completed_fraction <= hi <= 1.0
    assert controller_rows(table, CONTROLLERS, seed=3) == rows  # seeded: reproducible


def test_parameter_groups_against_numpy(flown):
    table = pq.read_table(flown / "flights.parquet")
    d = _columns(flown)
    ok = d["status"] == "completed"
    # a categorical parameter: one group per level, alphabetical
    g = parameter_groups(table, "vary.wind.turbulence", CONTROLLERS)
    levels = sorted(set(d["vary.wind.turbulence"].tolist()))
    assert not g.binned and g.labels == levels and g.name == "wind.turbulence"
    for c in CONTROLLERS:
        for k, level in enumerate(levels):
            sel = (d["controller"] == c) & (d["vary.wind.turbulence"] == level)
            assert g.flights[c][k] == sel.sum()
            assert g.completed[c][k] == (sel & ok).sum()
            assert g.completed_pct[c][k] == pytest.approx(100 * (sel & ok).sum() / sel.sum())
            v = d["tracking_rmse_m"][sel & ok].astype(float)
            assert g.median_rmse[c][k] == (pytest.approx(np.median(v)) if v.size else None)
    # a continuous parameter: bins of about equal counts at the per-flight quantiles
    g = parameter_groups(table, "vary.plant.mass", CONTROLLERS)
    x = d["vary.plant.mass"].astype(float)
    per_flight = x[d["controller"] == "chadc"]
    edges = np.quantile(per_flight, np.linspace(0, 1, round(np.sqrt(8)) + 1))
    assert g.binned and len(g.labels) == 3 and g.labels[-1].endswith("]")
    for c in CONTROLLERS:
        assert sum(g.flights[c]) == 8
        for k in range(3):
            inside = (x >= edges[k]) & ((x < edges[k + 1]) | (k == 2))
            sel = (d["controller"] == c) & inside
            assert g.flights[c][k] == sel.sum()
            assert g.completed[c][k] == (sel & ok).sum()
            v = d["tracking_rmse_m"][sel & ok].astype(float)
            assert g.p90_rmse[c][k] == (pytest.approx(np.percentile(v, 90)) if v.size else None)


def test_failures_table_against_the_parquet(flown):
    table = pq.read_table(flown / "flights.parquet")
    bad = table.filter(pa.compute.not_equal(table.column("status"), "completed")).to_pylist()
    rows, more = failure_rows(table)
    assert more == 0 and len(rows) == len(bad) > 0
    for r, b in zip(rows, bad, strict=True):
        assert (r.flight, r.controller, r.status, r.message) == (
            b["flight"], b["controller"], b["status"], b["message"]
        )  # fmt: skip
    page = (flown / "report.html").read_text(encoding="utf-8")
    assert f"{len(bad)} flights (one row per flight and controller) did not complete" in page


def _hand_table(n: int) -> pa.Table:
    """``n`` flights of two controllers; the second always diverges, with a numeric level."""
    return pa.table({
        "flight": [k for k in range(n) for _ in range(2)],
        "controller": ["chadc", "se3"] * n,
        "seed": [0] * (2 * n),
        "vary.sensors.delay_steps": [k % 3 for k in range(n) for _ in range(2)],
        "vary.plant.mass": [None if k == 0 else 0.4 + 0.01 * k for k in range(n) for _ in range(2)],
        "status": ["completed", "diverged"] * n,
        "message": ["completed", "diverged at t = 1 s <here>"] * n,
        "tracking_rmse_m": [0.1 + 0.001 * (i % 2) for i in range(2 * n)],
    })  # fmt: skip


def test_failures_are_capped_and_numeric_levels_are_not_binned(tmp_path):
    table = _hand_table(FAILURES_SHOWN + 20)
    rows, more = failure_rows(table)
    assert len(rows) == FAILURES_SHOWN and more == 20
    assert [r.flight for r in rows] == list(range(FAILURES_SHOWN))
    g = parameter_groups(table, "vary.sensors.delay_steps", ["chadc", "se3"])
    assert not g.binned and g.labels == ["0", "1", "2"]
    assert g.completed_pct["se3"] == [0.0, 0.0, 0.0] and g.median_rmse["se3"] == [None] * 3
    g = parameter_groups(table, "vary.plant.mass", ["chadc", "se3"])  # flight 0 has no value
    assert g.binned and sum(g.flights["chadc"]) == FAILURES_SHOWN + 19
    doc = summarize(table, ["chadc", "se3"], 0)
    page = write_report(table, doc, ["chadc", "se3"], "hand", tmp_path / "r.html").read_text()
    assert "… and 20 more, not shown" in page
    assert page.count("diverged at t = 1 s &lt;here&gt;") == FAILURES_SHOWN  # escaped
    assert "CHADC tracked better than the SE(3) controller in 100 % of 70" in page


def test_the_page_puts_the_tables_first_and_the_raw_summary_last(flown):
    page = (flown / "report.html").read_text(encoding="utf-8")
    assert "<script src=" not in page and page.count("<script") >= 2  # plotly.js inlined
    order = ["class='verdict'", "Per controller", "Paired comparisons", "Against each varied",
             "Flights that did not complete", "<details>", '"verdict"']  # fmt: skip
    at = [page.index(s) for s in order]
    assert at == sorted(at), dict(zip(order, at, strict=True))
    table = pq.read_table(flown / "flights.parquet")
    for r in controller_rows(table, CONTROLLERS, seed=3):  # the cli seeds with the campaign's
        row = page.split(f"<th>{r.controller}</th>", 1)[1].split("</tr>", 1)[0]
        assert f"<td class='num'>{r.completed}</td>" in row
        if r.median_rmse is not None and r.median_rmse_ci95 is not None:
            lo, hi = r.median_rmse_ci95
            assert f"{r.median_rmse:.3f} <span class='ci'>[{lo:.3f}, {hi:.3f}]</span>" in row


# -- in the browser ------------------------------------------------------------------------------

_PROBE = """<script>
window.__errors = [];
window.addEventListener("error", e => window.__errors.push("error: " + e.message));
window.addEventListener("load", () => setTimeout(() => {
  const figures = [...document.querySelectorAll(".js-plotly-plot")].map(gd => {
    const axes = {};
    for (const k of Object.keys(gd.layout)) {
      if (/^[xy]axis[0-9]*$/.test(k)) axes[k] = ((gd.layout[k] || {}).title || {}).text || null;
    }
    return {title: (gd.layout.title || {}).text || null, axes: axes};
  });
  const out = {innerWidth: window.innerWidth,
               scrollWidth: document.documentElement.scrollWidth,
               figures: figures, errors: window.__errors};
  const p = document.createElement("pre"); p.id = "probe";
  p.textContent = JSON.stringify(out); document.body.appendChild(p);
}, 1000));
</script>"""


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    return None


def test_the_report_fits_1280_px_and_every_figure_is_labelled(flown, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium)")
    text = (flown / "report.html").read_text(encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("<head>", "<head>\n" + _PROBE, 1), encoding="utf-8")
    proc = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--hide-scrollbars",
         "--window-size=1280,900", f"--user-data-dir={tmp_path / 'profile'}",
         "--virtual-time-budget=15000", "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    found = proc.stdout.split('<pre id="probe">', 1)
    assert len(found) == 2, "the page's load event never fired"
    import html

    got = json.loads(html.unescape(found[1].split("</pre>", 1)[0]))
    assert got["errors"] == []
    assert got["innerWidth"] == 1280
    assert got["scrollWidth"] <= got["innerWidth"], got["scrollWidth"]
    figures = got["figures"]
    n_varied = len(varied_columns(pq.read_table(flown / "flights.parquet")))
    assert len(figures) == 1 + n_varied  # the CDF, then one figure per varied parameter
    for f in figures:
        assert f["title"], f
        assert {"xaxis", "yaxis"} <= set(f["axes"]), f
        assert all(f["axes"].values()), f  # every axis of every subplot has its label
