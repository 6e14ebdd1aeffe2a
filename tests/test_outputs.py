"""Outputs (issue 16): Parquet and CSV logs, report.html in a real browser, the animation.

Short flights only; the 600 s circle's timings and memory are in benchmarks/outputs.py.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import cadc
from cadc.cli import app
from cadc.errors import ConfigError
from cadc.scenario import Scenario
from cadc.sim.logfile import read_log, write_csv, write_log, write_parquet
from cadc.sim.result import log_columns

SHORT = """
name = "short-square"
duration = 6.0
[reference]
kind = "waypoints"
times = [0.0, 2.0, 6.0]
points = [[0.0, 0.0, 0.0], [0.0, 0.0, -2.0], [3.0, 1.0, -2.0]]
[[disturbances]]
kind = "step"
start = 1.0
force = [0.4, -0.2, 0.0]
"""


@pytest.fixture(scope="module")
def flight():
    import tomllib

    sc = Scenario.validate_raw(tomllib.loads(SHORT))
    return sc, cadc.simulate(sc)


#: the fork tests pass fork=True: they fork even where earlier tests left threads running (a
#: Dask cluster's, say), where ``can_fork()`` would say no
_FORKS = sys.platform.startswith("linux")


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def test_csv_is_byte_for_byte_what_savetxt_wrote(flight, tmp_path):
    # the format before issue 16: np.savetxt of the whole log with fmt %.9g
    _, r = flight
    for every in (1, 7):
        old = tmp_path / f"old{every}.csv"
        np.savetxt(old, r.log_array()[::every], delimiter=",", header=",".join(log_columns()),
                   comments="", fmt="%.9g")  # fmt: skip
        new = write_csv(r, tmp_path / f"new{every}.csv", every=every)
        assert new.read_bytes() == old.read_bytes()


def test_parquet_equals_csv_column_by_column(flight, tmp_path):
    _, r = flight
    pq = read_log(write_parquet(r, tmp_path / "log.parquet"))
    csv = read_log(write_csv(r, tmp_path / "log.csv"))
    assert list(pq) == list(csv) == log_columns()
    for name in log_columns():
        assert len(pq[name]) == len(csv[name]) == len(r.t), name
        # CSV keeps 9 significant digits: the Parquet value rounded the same way is the CSV value
        rounded = np.array([float(f"{v:.9g}") for v in pq[name].tolist()])
        assert _same(rounded, csv[name]), name
    assert pq["flags"].dtype == np.int64 and _same(pq["flags"], r.flags)
    # Parquet is lossless: every column equals the engine's array bit for bit
    assert _same(np.column_stack([pq[n] for n in log_columns()]), r.log_array())


def test_parquet_row_groups_reuse_their_buffers_losslessly(flight, tmp_path, monkeypatch):
    # each row group is copied into the same buffers: what was written must not change with them
    import pyarrow.parquet as pq

    import cadc.sim.logfile as logfile

    _, r = flight
    monkeypatch.setattr(logfile, "ROWS_PER_CHUNK", 1000)
    for every in (1, 3):
        path = write_parquet(r, tmp_path / f"log{every}.parquet", every=every)
        assert pq.ParquetFile(path).metadata.num_row_groups == -(-len(r.t[::every]) // 1000)
        log = read_log(path)
        assert _same(np.column_stack([log[n] for n in log_columns()]), r.log_array()[::every])


def test_without_sensors_the_measured_state_is_the_state_array():
    # the controllers measure the truth: x_meas is x (one array, not a copy); with sensors not
    import tomllib

    sc = Scenario.validate_raw(tomllib.loads(SHORT.replace("duration = 6.0", "duration = 0.5")))
    for engine in ("compiled", "numpy"):
        r = cadc.simulate(sc, engine=engine)
        assert np.shares_memory(r.x_meas, r.x) and _same(r.x_meas, r.x)
        assert np.all(r.wind == 0.0)
    noisy = sc.model_copy(update={"sensors": cadc.world.SensorSettings()})
    r = cadc.simulate(noisy)
    assert not np.shares_memory(r.x_meas, r.x)


def test_a_3d_figure_keeps_the_pixels_savefig_draws(flight, tmp_path):
    # a figure that keeps its layout engine (3-D axes): plots.save lays it out once and pins
    # its "best" legends, and the pixels are those of a plain savefig
    import matplotlib.image as mpimg

    from cadc.report import plots

    _, r = flight
    plots.plot_trajectory_3d([r]).savefig(tmp_path / "plain.png", dpi=plots.DPI)
    plots.save(plots.plot_trajectory_3d([r]), tmp_path / "saved.png")
    plain = mpimg.imread(tmp_path / "plain.png")
    assert np.array_equal(mpimg.imread(tmp_path / "saved.png"), plain)


def _figures(sc, r):
    from cadc.report import plots
    from cadc.report.wind import wind_figure

    t = np.arange(4096) * 0.01
    gust = np.column_stack([np.sin(t), 1e-4 * np.cos(3 * t), -1234.5 + t])  # long tick labels
    return {
        "pitch": plots.plot_attitude(r, "pitch", sc.mpc.max_tilt_deg),
        "position": plots.plot_components([r], events=[1.0]),
        "inputs": plots.plot_inputs(r),
        "disturbance": plots.plot_disturbance_estimate(r),
        "positions": plots.plot_positions([r, r], axis=2),
        "xy": plots.plot_trajectory_xy([r]),
        "wind": wind_figure(t, gust, np.array([5.0, 0.0, 0.0]), 3.0, 5.0, 5.0),
    }


def test_grid_figures_have_every_text_inside_and_clear_of_the_other_axes(flight):
    # the fixed margins of plots._fixed_layout replace a layout engine's measurements: every
    # text (titles, axis and tick labels, legends) lies inside the canvas, and no axes' texts
    # reach into another axes' frame
    from cadc.report import plots

    sc, r = flight
    for name, fig in _figures(sc, r).items():
        assert plots._fixed_layout(fig), name
        fig.set_dpi(plots.DPI)
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        canvas = fig.bbox
        boxes = {
            f"{ax.get_title()}{ax.get_ylabel()}": ax.get_tightbbox(renderer) for ax in fig.axes
        }
        if fig._suptitle is not None:
            boxes["suptitle"] = fig._suptitle.get_window_extent(renderer)
        for what, box in boxes.items():  # ticks, labels, titles, legends: all drawn texts
            inside = (
                box.x0 >= canvas.x0 - 0.5
                and box.x1 <= canvas.x1 + 0.5
                and box.y0 >= canvas.y0 - 0.5
                and box.y1 <= canvas.y1 + 0.5
            )
            assert inside, (name, what, box, canvas.bounds)
        for ax in fig.axes:
            mine = ax.get_tightbbox(renderer)
            for other in fig.axes:
                assert other is ax or not mine.overlaps(other.bbox), (name, ax.get_ylabel())
        plots.plt.close(fig)


def test_figures_drawn_in_a_forked_process_are_those_drawn_here(flight, tmp_path):
    from cadc.report.outputs import write_run_outputs

    if not _FORKS:
        pytest.skip("no fork here (not Linux)")
    _, r = flight
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    forked = write_run_outputs(r, tmp_path / "a", log="csv", fork=True)
    here = write_run_outputs(r, tmp_path / "b", log="csv", fork=False)
    assert [p.name for p in forked] == [p.name for p in here]
    assert [p.parent for p in forked] == [tmp_path / "a"] * len(forked)
    for a, b in zip(forked, here, strict=True):
        if a.suffix in (".png", ".csv"):  # metrics.json holds the flight's wall time
            assert a.read_bytes() == b.read_bytes(), a.name


def test_a_failing_figure_process_raises_its_error_here(flight, tmp_path, monkeypatch):
    # what the child raised comes back (an OSError stays one: the CLI reports it, exit 2);
    # an exception that will not pickle comes back in words
    import multiprocessing
    import os

    from cadc.report import outputs

    if not _FORKS:
        pytest.skip("no fork here (not Linux)")
    _, r = flight
    parent, draw = os.getpid(), outputs._draw

    def failing_in_the_child(failure):
        def fails(*args):
            if os.getpid() != parent:
                raise failure
            return draw(*args)

        return fails

    full = OSError(28, "No space left on device", "pitch.png")
    monkeypatch.setattr(outputs, "_draw", failing_in_the_child(full))
    with pytest.raises(OSError, match="No space left") as err:
        outputs.write_run_outputs(r, tmp_path, log="csv", fork=True)
    assert err.value.errno == 28 and err.value.filename == "pitch.png"

    class UnpicklableError(Exception):
        def __reduce__(self):
            raise TypeError("no")

    monkeypatch.setattr(outputs, "_draw", failing_in_the_child(UnpicklableError("odd failure")))
    with pytest.raises(RuntimeError, match="UnpicklableError: odd failure"):
        outputs.write_run_outputs(r, tmp_path, log="csv", fork=True)
    assert not multiprocessing.active_children()


def test_the_two_processes_share_the_figures_costliest_first(flight, tmp_path, monkeypatch):
    # each figure is drawn once, by one of the two; the count hands them out by cost
    import os

    from cadc.report import outputs, plots

    if not _FORKS:
        pytest.skip("no fork here (not Linux)")
    _, r = flight
    log = tmp_path / "who.txt"
    save = plots.save

    def noting(fig, path):
        with log.open("a") as f:
            f.write(f"{os.getpid()} {Path(path).name}\n")
        return save(fig, path)

    monkeypatch.setattr(plots, "save", noting)
    paths = outputs.write_run_outputs(r, tmp_path, log="csv", fork=True)
    drawn = [line.split() for line in log.read_text().splitlines()]
    names = [name for _, name in drawn]
    assert sorted(names) == sorted(p.name for p in paths if p.suffix == ".png")
    assert len(set(names)) == len(names)  # none twice
    assert [p.name for p in paths if p.suffix == ".png"] == [
        "pitch.png", "roll.png", "position.png", "inputs.png", "disturbance.png",
    ]  # fmt: skip
    # each process took its figures costliest first (which process finishes first is a race)
    rank = {"disturbance.png": 0, "position.png": 1, "inputs.png": 2, "pitch.png": 3, "roll.png": 4}
    for pid in {who for who, _ in drawn}:
        mine = [rank[name] for who, name in drawn if who == pid]
        assert mine == sorted(mine), (pid, mine)

    # one process alone draws them in file order, costliest first with a count
    count = iter(range(100))
    (tmp_path / "b").mkdir()
    alone = plots.run_figures(r, tmp_path / "b", 45.0, take=lambda: next(count))
    assert [p.name for p in alone] == [p.name for p in paths if p.suffix == ".png"]


def test_a_figure_process_that_dies_is_logged_and_the_figures_drawn_here(
    flight, tmp_path, monkeypatch, caplog
):
    import os

    from cadc.report import outputs

    if not _FORKS:
        pytest.skip("no fork here (not Linux)")
    _, r = flight
    parent, draw = os.getpid(), outputs._draw

    def dies_in_the_child(*args):
        if os.getpid() != parent:
            os._exit(3)  # killed, say: no word back
        return draw(*args)

    monkeypatch.setattr(outputs, "_draw", dies_in_the_child)
    with caplog.at_level("WARNING", logger="cadc"):
        paths = outputs.write_run_outputs(r, tmp_path, log="csv", fork=True)
    assert "exit code 3" in caplog.text
    assert {p.name for p in paths} >= {"pitch.png", "disturbance.png"}
    assert all(p.exists() for p in paths)


def test_a_failing_log_stops_the_figure_process(flight, tmp_path, monkeypatch):
    import multiprocessing

    from cadc.report import outputs

    if not _FORKS:
        pytest.skip("no fork here (not Linux)")
    _, r = flight

    def broken(*args, **kw):
        raise OSError(5, "Input/output error", "log.parquet")

    monkeypatch.setattr(type(r), "write_log", broken)
    with pytest.raises(OSError, match="Input/output"):
        outputs.write_run_outputs(r, tmp_path, log="parquet", fork=True)
    assert not multiprocessing.active_children()


def test_no_fork_beside_other_threads():
    import threading

    from cadc.report.outputs import can_fork

    before = can_fork()
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not can_fork()  # a fork would copy this thread's locks, not the thread
    finally:
        stop.set()
        other.join()
    assert can_fork() == before


def test_run_outputs_write_the_log_beside_the_figures(flight, tmp_path):
    from cadc.report.outputs import write_run_outputs

    _, r = flight
    paths = write_run_outputs(r, tmp_path, log="parquet", log_every=5, bound_deg=45.0)
    assert {p.name for p in paths} == {p.name for p in tmp_path.iterdir()} == {
        "metrics.json", "log.parquet", "pitch.png", "roll.png", "position.png", "inputs.png",
        "disturbance.png",
    }  # fmt: skip
    assert _same(read_log(tmp_path / "log.parquet")["time"], r.t[::5])
    bad = tmp_path / "bad"
    bad.mkdir()
    with pytest.raises(ConfigError, match="log format"):  # the log thread's error reaches here
        write_run_outputs(r, bad, log="xml", figures=False)


def test_log_every_keeps_every_nth_step(flight, tmp_path):
    _, r = flight
    log = read_log(write_log(r, tmp_path / "log.parquet", every=250))
    assert len(log["time"]) == -(-len(r.t) // 250)
    assert _same(log["time"], r.t[::250]) and _same(log["theta"], r.x[::250, 7])
    assert _same(log["est_d_x"], r.d_hat[::250, 0])


def test_bad_log_arguments_are_config_errors(flight, tmp_path):
    _, r = flight
    with pytest.raises(ConfigError, match="log format"):
        write_log(r, tmp_path / "log.txt")
    with pytest.raises(ConfigError, match="every"):
        write_log(r, tmp_path / "log.csv", every=0)
    assert not list(tmp_path.iterdir())


def test_cli_default_log_is_parquet_and_options_work(tmp_path):
    toml = tmp_path / "short.toml"
    toml.write_text(SHORT.replace("duration = 6.0", "duration = 2.0"))
    runner = CliRunner()
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(toml), "--out", str(out), "--no-figures",
                              "--log-every", "10"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert not (out / "log.csv").exists()
    log = read_log(out / "log.parquet")
    assert list(log) == log_columns() and len(log["time"]) == 200
    out2 = tmp_path / "o2"
    res = runner.invoke(app, ["run", str(toml), "--out", str(out2), "--no-figures", "--no-csv"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out2.iterdir()} == {"metrics.json"}
    res = runner.invoke(app, ["run", str(toml), "--out", str(out2), "--log", "xml"])
    assert res.exit_code == 2


# --- report.html in headless Chromium ------------------------------------------------------------

_CATCH = """<script>
window.__errors = [];
window.addEventListener("error", e => window.__errors.push("error: " + e.message));
const __ce = console.error;
console.error = (...a) => { window.__errors.push(a.join(" ")); __ce(...a); };
window.addEventListener("load", () => setTimeout(() => {
  const p = document.createElement("pre"); p.id = "caught-errors";
  p.textContent = JSON.stringify(window.__errors); document.body.appendChild(p);
}, 500));
</script>"""


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    return None


def test_report_renders_in_headless_chromium_without_errors(flight, tmp_path):
    from cadc.report.html import scenario_to_toml, write_flight_report

    sc, r = flight
    page = write_flight_report(r, tmp_path / "report.html", scenario_to_toml(sc), 45.0)
    text = page.read_text()
    assert "<script src=" not in text  # everything inlined: opens offline
    assert 'name = "short-square"' in text and "position_rmse_m" in text
    browser = _chromium()
    if browser is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium)")
    probe = tmp_path / "probe.html"  # the report with an error catcher in front of everything
    probe.write_text(text.replace("<head>", "<head>\n" + _CATCH, 1))
    proc = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--enable-unsafe-swiftshader", f"--user-data-dir={tmp_path / 'ud'}",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=15000", "--dump-dom",
         probe.as_uri()],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    dom = proc.stdout
    assert proc.returncode == 0, proc.stderr[-2000:]
    caught = dom.split('<pre id="caught-errors">', 1)
    assert len(caught) == 2, "the page's load event never fired"
    assert json.loads(caught[1].split("</pre>", 1)[0]) == []
    console = [ln for ln in proc.stderr.splitlines() if "CONSOLE" in ln]
    assert not [ln for ln in console if "Uncaught" in ln or "Error" in ln], console
    # every plot drew: five figures (position, attitude, inputs, disturbance, 3-D path)
    assert dom.count('class="plot-container plotly"') == 5
    assert dom.count('class="main-svg"') >= 10
    assert dom.count('class="scatterlayer') >= 4  # the 2-D figures' traces
    assert "gl-container" in dom  # the 3-D scene


# --- the animation -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", ["mp4", "gif"])
def test_animation_has_the_frames_and_shows_the_vehicle(flight, tmp_path, suffix):
    import imageio.v3 as iio

    from cadc.report.animate import ROTOR_COLOR, write_animation

    _, r = flight
    anim = write_animation(r, tmp_path / f"flight.{suffix}", fps=8, seconds=1.5)
    assert anim.frames == 12 and anim.path.stat().st_size > 1000
    frames = iio.imread(anim.path, index=None)
    assert frames.shape == (12, anim.size[1], anim.size[0], 3)
    rotor = np.array([int(ROTOR_COLOR[i : i + 2], 16) for i in (1, 3, 5)])
    for k in (0, 6, 11):
        col, row = np.round(anim.vehicle_px[k]).astype(int)
        box = frames[k, max(row - 40, 0) : row + 40, max(col - 40, 0) : col + 40].astype(int)
        near = np.abs(box - rotor).max(axis=2) < 40
        assert near.sum() > 30, f"frame {k}: no rotor pixels around the vehicle at {col, row}"
        corner = frames[k, -60:, -60:].astype(int)  # bottom right: axes and background only
        assert (np.abs(corner - rotor).max(axis=2) < 40).sum() == 0


def test_animation_bad_arguments(flight, tmp_path):
    from cadc.report.animate import write_animation

    _, r = flight
    with pytest.raises(ConfigError, match="animation format"):
        write_animation(r, tmp_path / "flight.avi")
    with pytest.raises(ConfigError, match="fps"):
        write_animation(r, tmp_path / "flight.gif", fps=0.0)
    assert not list(Path(tmp_path).iterdir())


def test_wind_is_drawn_where_the_result_has_it(flight, tmp_path):
    # the wind columns arrive with the real-world tables (docs/real-world.md); until the result
    # carries
    # them, a result with a ``wind`` attribute stands in (not thinned: ``decimated`` carries
    # dataclass fields, which the real one will be)
    import dataclasses

    import imageio.v3 as iio

    from cadc.report.animate import write_animation
    from cadc.report.html import flight_report_html

    _, r = flight
    windy = dataclasses.replace(r)
    windy.wind = np.tile([3.0, -1.0, 0.0], (len(r.t), 1))
    assert "<h2>Wind</h2>" in flight_report_html(windy, max_points=len(r.t))
    assert "<h2>Wind</h2>" not in flight_report_html(r, max_points=500)
    anim = write_animation(windy, tmp_path / "w.gif", fps=4, seconds=1.0)
    assert iio.imread(anim.path, index=None).shape[0] == 4
