"""``write_run_outputs``' wiring, without drawing: which files it writes, in what order, with what
arguments, on each of its paths (figures in a forked process or here, a log streamed, written
meanwhile or not at all), and the figure process's failures. The figures are a spy that writes
empty files; ``tests/test_outputs.py`` draws the real ones."""

from __future__ import annotations

import gc
import multiprocessing
import os
import sys
import threading
import types
from pathlib import Path

import numpy as np
import pytest

from cadc.errors import ConfigError
from cadc.report import outputs
from cadc.world import WindSettings

FORKS = sys.platform.startswith("linux")
needs_fork = pytest.mark.skipif(not FORKS, reason="no fork here (not Linux)")

#: the spy's figures, in file order (not in the order of their names: the returned paths must
#: follow ``_file_order``, not sort by name)
NAMES = ["pitch.png", "roll.png", "position.png", "inputs.png", "wind.png"]


class View:
    """What ``SimulationResult.decimated`` returns, as far as the spy is concerned."""

    def __init__(self, every: int) -> None:
        self.every = every


class FakeResult:
    """A result of ``n`` steps that records what is asked of it."""

    def __init__(self, n: int = 100) -> None:
        self.t = np.zeros(n)
        self.calls: list[tuple] = []

    def write_metrics(self, path) -> None:
        self.calls.append(("metrics", Path(path)))
        Path(path).write_text("{}\n", encoding="utf-8")

    def decimated(self, every: int) -> View:
        self.calls.append(("decimated", every))
        return View(every)

    def write_log(self, path, fmt=None, every=1) -> Path:
        self.calls.append(("log", Path(path), fmt, every))
        Path(path).write_text(f"{fmt} {every}\n", encoding="utf-8")
        return Path(path)


class Drawer:
    """A spy for ``outputs._draw``: each call (in this process or the figure process) is noted
    in ``notes`` (a file: the child's memory is its own); ``take`` hands out figures by rank.
    The figures must go into ``folder`` (an AssertionError otherwise, raised in either process);
    ``orders`` notes the arguments of each ``outputs._file_order`` (called in this process)."""

    def __init__(self, folder: Path, monkeypatch) -> None:
        self.folder = folder
        self.notes = folder / "notes.txt"
        self.orders: list[tuple] = []
        monkeypatch.setattr(outputs, "_draw", self)
        monkeypatch.setattr(outputs, "_file_order", self.file_order)

    def file_order(self, view, bound_deg, wind) -> list[str]:
        self.orders.append((view.every, bound_deg, wind))
        return list(NAMES)

    def __call__(self, view, out, bound_deg, wind, take=None):
        assert out == self.folder, f"figures into {out!r}"
        me = multiprocessing.current_process()
        ranks = iter(range(len(NAMES))) if take is None else iter(take, None)
        drawn = []
        for rank in ranks:
            if rank >= len(NAMES):
                break
            drawn.append(Path(out) / NAMES[rank])
            drawn[-1].write_bytes(b"")
        with self.notes.open("a", encoding="utf-8") as f:
            f.write(
                f"{os.getpid()} {me.name} {me.daemon} {gc.get_freeze_count() > 0} "
                f"{view.every} {bound_deg} {wind is None} {take is None} "
                f"{','.join(p.name for p in drawn)}\n"
            )
        return drawn

    def calls(self) -> list[list[str]]:
        if not self.notes.exists():
            return []
        return [line.split(" ") for line in self.notes.read_text(encoding="utf-8").splitlines()]


def test_the_defaults_write_metrics_figures_and_every_row_of_a_parquet_log(tmp_path, monkeypatch):
    drawer = Drawer(tmp_path, monkeypatch)
    r = FakeResult(100)
    paths = outputs.write_run_outputs(r, tmp_path, fork=False)
    assert paths == [tmp_path / "metrics.json", *(tmp_path / n for n in NAMES),
                     tmp_path / "log.parquet"]  # fmt: skip
    assert ("log", tmp_path / "log.parquet", "parquet", 1) in r.calls
    assert r.calls[0] == ("metrics", tmp_path / "metrics.json")
    ((pid, _, _, _, every, bound, no_wind, alone, drawn),) = drawer.calls()
    assert int(pid) == os.getpid() and every == "1" and bound == "45.0"
    assert no_wind == "True" and alone == "True" and drawn == ",".join(NAMES)


def test_the_figures_use_at_most_figure_samples_points_a_line(tmp_path, monkeypatch):
    Drawer(tmp_path, monkeypatch)
    k = outputs.FIGURE_SAMPLES
    assert k == 20000
    for n, every in ((10, 1), (k - 1, 1), (k, 1), (2 * k - 1, 1), (2 * k, 2), (7 * k + 3, 7)):
        r = FakeResult(n)
        outputs.write_run_outputs(r, tmp_path, log=None, fork=False)
        assert ("decimated", every) in r.calls, (n, r.calls)


def test_the_arguments_reach_the_log_and_the_figures(tmp_path, monkeypatch):
    drawer = Drawer(tmp_path, monkeypatch)
    r = FakeResult(100)
    wind = WindSettings()
    paths = outputs.write_run_outputs(
        r, tmp_path, log="csv", log_every=7, bound_deg=30.0, wind=wind, fork=False
    )
    assert paths[-1] == tmp_path / "log.csv"
    assert ("log", tmp_path / "log.csv", "csv", 7) in r.calls
    ((*_, bound, no_wind, _, _),) = drawer.calls()
    assert bound == "30.0" and no_wind == "False"


def test_no_figures_and_no_log(tmp_path, monkeypatch):
    drawer = Drawer(tmp_path, monkeypatch)
    r = FakeResult()
    assert outputs.write_run_outputs(r, tmp_path, figures=False) == [
        tmp_path / "metrics.json",
        tmp_path / "log.parquet",
    ]
    assert drawer.calls() == [] and not any(c[0] == "decimated" for c in r.calls)
    assert outputs.write_run_outputs(r, tmp_path, log=None, figures=False) == [
        tmp_path / "metrics.json"
    ]
    paths = outputs.write_run_outputs(r, tmp_path, log=None, fork=False)
    assert paths == [tmp_path / "metrics.json", *(tmp_path / n for n in NAMES)]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["metrics.json", "log.parquet", "notes.txt", *NAMES]
    )


class Stream:
    """A log stream that was written while the flight ran: ``close`` gives its path."""

    def __init__(self, path: Path) -> None:
        self.path, self.closed = path, 0

    def close(self) -> Path:
        self.closed += 1
        return self.path


@pytest.mark.parametrize("fork", [False, pytest.param(True, marks=needs_fork)])
def test_a_streamed_log_is_closed_first_and_no_other_log_is_written(tmp_path, monkeypatch, fork):
    Drawer(tmp_path, monkeypatch)
    r = FakeResult()
    stream = Stream(tmp_path / "streamed.parquet")
    for figures in (True, False):
        paths = outputs.write_run_outputs(
            r, tmp_path, log="csv", log_every=3, figures=figures, fork=fork, log_stream=stream
        )
        assert paths[0] == tmp_path / "metrics.json" and paths[-1] == stream.path
        assert len(paths) == (7 if figures else 2)
    assert stream.closed == 2
    assert not any(c[0] == "log" for c in r.calls)


def test_an_unknown_log_format_stops_before_anything_is_written(tmp_path, monkeypatch):
    drawer = Drawer(tmp_path, monkeypatch)
    stream = Stream(tmp_path / "streamed.parquet")
    with pytest.raises(ConfigError) as info:
        outputs.write_run_outputs(FakeResult(), tmp_path, log="xml", log_stream=stream)
    assert str(info.value) == "log format: expected one of parquet, csv, got 'xml'"
    assert stream.closed == 0 and drawer.calls() == [] and list(tmp_path.iterdir()) == []


def test_a_log_written_beside_the_figures_here_raises_its_error(tmp_path, monkeypatch):
    # no fork: the log is written in a thread named cadc-log while the figures are drawn
    Drawer(tmp_path, monkeypatch)
    r = FakeResult()
    names = []

    def write_log(path, fmt=None, every=1):
        names.append(threading.current_thread().name)
        raise OSError(28, "No space left on device", str(path))

    r.write_log = write_log
    with pytest.raises(OSError, match="No space left"):
        outputs.write_run_outputs(r, tmp_path, fork=False)
    assert len(names) == 1 and names[0].startswith("cadc-log")


@needs_fork
def test_the_two_processes_draw_each_figure_once_and_return_them_in_file_order(
    tmp_path, monkeypatch
):
    drawer = Drawer(tmp_path, monkeypatch)
    r = FakeResult(100)
    wind = WindSettings()
    before = gc.get_freeze_count()
    paths = outputs.write_run_outputs(
        r, tmp_path, log="csv", log_every=3, fork=True, bound_deg=20.0, wind=wind
    )
    assert gc.get_freeze_count() == before  # the parent's objects are not left frozen
    assert paths == [tmp_path / "metrics.json", *(tmp_path / n for n in NAMES),
                     tmp_path / "log.csv"]  # fmt: skip
    assert ("log", tmp_path / "log.csv", "csv", 3) in r.calls
    assert drawer.orders == [(1, 20.0, wind)]  # the file order of this flight's figures
    calls = drawer.calls()
    assert sorted(int(c[0]) == os.getpid() for c in calls) == [False, True]
    for pid, name, daemon, frozen, every, bound, no_wind, alone, _ in calls:
        assert every == "1" and bound == "20.0" and no_wind == "False" and alone == "False"
        if int(pid) != os.getpid():  # the child: named, a daemon, forked with the gc frozen
            assert (name, daemon, frozen) == ("cadc-figures", "True", "True")
    drawn = [n for c in calls for n in c[-1].split(",") if n]
    assert sorted(drawn) == sorted(NAMES)  # each once, by one of the two
    assert not multiprocessing.active_children()


@needs_fork
def test_a_figure_process_that_dies_is_logged_and_its_figures_drawn_here(
    tmp_path, monkeypatch, caplog
):
    drawer = Drawer(tmp_path, monkeypatch)
    parent = os.getpid()

    def dies_in_the_child(view, out, bound_deg, wind, take=None):
        if os.getpid() != parent:
            os._exit(3)
        return drawer(view, out, bound_deg, wind, take)

    monkeypatch.setattr(outputs, "_draw", dies_in_the_child)
    with caplog.at_level("WARNING", logger="cadc"):
        paths = outputs.write_run_outputs(
            FakeResult(), tmp_path, log=None, fork=True, bound_deg=20.0, wind=WindSettings()
        )
    assert caplog.messages == [
        "the figure process ended with exit code 3 before it had drawn the figures; "
        "drawing them in this process"
    ]
    assert paths == [tmp_path / "metrics.json", *(tmp_path / n for n in NAMES)]
    # this process drew its share with the count, then all of them alone
    (*_, alone_first, _), (*_, bound, no_wind, alone, drawn) = drawer.calls()
    assert (alone_first, alone, drawn) == ("False", "True", ",".join(NAMES))
    assert (bound, no_wind) == ("20.0", "False")


@needs_fork
def test_what_the_figure_process_raised_is_raised_here(tmp_path, monkeypatch):
    parent = os.getpid()
    drawer = Drawer(tmp_path, monkeypatch)

    def fails_in_the_child(view, out, bound_deg, wind, take=None):
        if os.getpid() != parent:
            raise OSError(28, "No space left on device", "pitch.png")
        return drawer(view, out, bound_deg, wind, take)

    monkeypatch.setattr(outputs, "_draw", fails_in_the_child)
    with pytest.raises(OSError, match="No space left") as info:
        outputs.write_run_outputs(FakeResult(), tmp_path, log=None, fork=True)
    assert info.value.errno == 28 and not multiprocessing.active_children()


@needs_fork
def test_a_figure_process_still_running_is_stopped_when_this_one_fails(tmp_path, monkeypatch):
    import time

    parent = os.getpid()
    Drawer(tmp_path, monkeypatch)

    def slow_in_the_child(view, out, bound_deg, wind, take=None):
        if os.getpid() != parent:
            time.sleep(60)
        raise KeyboardInterrupt  # here: the user's ^C while the child still draws

    monkeypatch.setattr(outputs, "_draw", slow_in_the_child)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        outputs.write_run_outputs(FakeResult(), tmp_path, log=None, fork=True)
    assert time.monotonic() - start < 30 and not multiprocessing.active_children()


def test_the_figure_process_sends_its_paths_or_its_failure(tmp_path, monkeypatch):
    # _child, called here with a pipe: what the parent receives in each case
    ctx = multiprocessing.get_context()
    ranks = iter(range(100))
    wind = WindSettings()

    def child(draw):
        monkeypatch.setattr(outputs, "_draw", draw)
        receive, send = ctx.Pipe(duplex=False)
        outputs._child(send, View(1), tmp_path, 45.0, wind, lambda: next(ranks))
        assert send.closed
        message = receive.recv()
        receive.close()
        return message

    seen = []

    def draws(view, out, bound_deg, wind, take):
        seen.append((view.every, out, bound_deg, wind, take()))
        return [out / "pitch.png"]

    assert child(draws) == (True, [tmp_path / "pitch.png"])
    assert seen == [(1, tmp_path, 45.0, wind, 0)]

    def raises(*args):
        raise OSError(28, "No space left on device", "pitch.png")

    ok, exc = child(raises)
    assert ok is False and isinstance(exc, OSError) and exc.errno == 28

    def interrupted(*args):
        raise KeyboardInterrupt

    ok, exc = child(interrupted)
    assert ok is False and isinstance(exc, KeyboardInterrupt)

    class UnpicklableError(Exception):
        def __reduce__(self):
            raise TypeError("no")

    def odd(*args):
        raise UnpicklableError("odd failure")

    ok, exc = child(odd)
    assert ok is False and type(exc) is RuntimeError
    assert str(exc) == "drawing the figures failed: UnpicklableError: odd failure"


def test_the_figure_count_is_shared_and_gives_up_on_a_dead_holder(monkeypatch):
    ctx = multiprocessing.get_context()
    take = outputs._Tickets(ctx)
    assert [take() for _ in range(4)] == [0, 1, 2, 3]
    assert outputs._Tickets.WAIT == 10.0
    monkeypatch.setattr(outputs._Tickets, "WAIT", 0.05)
    # the count's lock held elsewhere (by a process that died holding it, say): here a thread
    held, done = threading.Event(), threading.Event()

    def hold():
        with take._count.get_lock():
            held.set()
            done.wait(30)

    holder = threading.Thread(target=hold)
    holder.start()
    try:
        assert held.wait(30)
        assert take() == sys.maxsize
    finally:
        done.set()
        holder.join()
    assert take() == 4  # the count is unchanged by the call that gave up


def test_can_fork_needs_linux_fork_one_thread_and_no_daemon(monkeypatch):
    if not FORKS:
        pytest.skip("needs Linux's fork")
    # one thread, as a command's process has: in the suite, earlier tests may leave threads
    # running (a Dask client's, a log writer's), and each case below sets what it tests
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    assert outputs.can_fork()
    with monkeypatch.context() as m:
        m.setattr(sys, "platform", "darwin")
        assert not outputs.can_fork()
    with monkeypatch.context() as m:
        m.setattr(sys, "platform", "linux2")  # what Python 2 called it: a prefix is enough
        assert outputs.can_fork()
    with monkeypatch.context() as m:
        m.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn", "forkserver"])
        assert not outputs.can_fork()
    with monkeypatch.context() as m:
        m.setattr(threading, "active_count", lambda: 2)
        assert not outputs.can_fork()
    with monkeypatch.context() as m:
        m.setattr(multiprocessing.current_process(), "daemon", True, raising=False)
        assert not outputs.can_fork()
    assert outputs.can_fork()


@needs_fork
def test_without_fork_set_can_fork_decides(tmp_path, monkeypatch):
    drawer = Drawer(tmp_path, monkeypatch)
    monkeypatch.setattr(outputs, "can_fork", lambda: False)
    outputs.write_run_outputs(FakeResult(), tmp_path, log=None)
    assert [int(c[0]) for c in drawer.calls()] == [os.getpid()]
    monkeypatch.setattr(outputs, "can_fork", lambda: True)
    outputs.write_run_outputs(FakeResult(), tmp_path, log=None)
    assert len(drawer.calls()) == 3  # one here, then one here and one in the child


@pytest.mark.parametrize(
    ("log", "streamed", "fork"),
    [
        ("csv", False, False),  # the log written in a thread while the figures are drawn
        (None, False, False),  # no log: the figures alone
        ("csv", True, False),  # the log streamed: the figures alone
        pytest.param("csv", False, True, marks=needs_fork),
        pytest.param(None, False, True, marks=needs_fork),
    ],
)
def test_the_arguments_reach_the_log_and_the_figures_on_every_path(
    tmp_path, monkeypatch, log, streamed, fork
):
    drawer = Drawer(tmp_path, monkeypatch)
    wind = WindSettings()
    stream = Stream(tmp_path / "streamed.parquet") if streamed else None
    for figures in (False, True):
        r = FakeResult(100)
        paths = outputs.write_run_outputs(
            r, tmp_path, log=log, log_every=7, figures=figures, bound_deg=30.0, wind=wind,
            fork=fork, log_stream=stream,
        )  # fmt: skip
        logs = [c for c in r.calls if c[0] == "log"]
        if log is None or streamed:
            assert logs == []
        else:
            assert logs == [("log", tmp_path / "log.csv", "csv", 7)]
            assert paths[-1] == tmp_path / "log.csv"
    calls = drawer.calls()
    assert len(calls) == (2 if fork else 1)
    for *_, every, bound, no_wind, _, _ in calls:
        assert (every, bound, no_wind) == ("1", "30.0", "False")
    assert drawer.orders == ([(1, 30.0, wind)] if fork else [])


@needs_fork
def test_the_figure_process_is_forked_whatever_the_default_start_method(tmp_path, monkeypatch):
    # a program that made "spawn" its default: the child still shares this process's memory (the
    # spy, the flight), and is not a fresh interpreter that would have to import and pickle it
    drawer = Drawer(tmp_path, monkeypatch)
    before = multiprocessing.get_start_method(allow_none=True)
    multiprocessing.set_start_method("spawn", force=True)
    try:
        paths = outputs.write_run_outputs(FakeResult(), tmp_path, log=None, fork=True)
    finally:
        multiprocessing.set_start_method(before, force=True)
    assert paths == [tmp_path / "metrics.json", *(tmp_path / n for n in NAMES)]
    names = sorted(c[1] for c in drawer.calls())
    assert names == ["MainProcess", "cadc-figures"]


class FakePlots(types.ModuleType):
    """``cadc.report.plots`` without matplotlib: notes the arguments of its two functions."""

    def __init__(self) -> None:
        super().__init__("cadc.report.plots")
        self.calls: list[tuple] = []

    def run_figures(self, *args):
        self.calls.append(("run_figures", *args))
        return [args[1] / "pitch.png", args[1] / "roll.png"]

    def run_figure_jobs(self, *args):
        self.calls.append(("run_figure_jobs", *args))
        return [("roll.png", None, 1.0), ("pitch.png", None, 2.0), ("inputs.png", None, 0.5)]


def test_draw_and_file_order_hand_their_arguments_to_the_plots(tmp_path, monkeypatch):
    plots = FakePlots()
    monkeypatch.setitem(sys.modules, "cadc.report.plots", plots)
    view, wind = View(3), WindSettings()

    def take():
        return 0

    drawn = outputs._draw(view, tmp_path, 30.0, wind, take)
    assert drawn == [tmp_path / "pitch.png", tmp_path / "roll.png"]
    assert outputs._draw(view, tmp_path, 30.0, None) == drawn
    assert outputs._file_order(view, 30.0, wind) == ["roll.png", "pitch.png", "inputs.png"]
    assert plots.calls == [
        ("run_figures", view, tmp_path, 30.0, wind, take),
        ("run_figures", view, tmp_path, 30.0, None, None),
        ("run_figure_jobs", view, 30.0, wind),
    ]
