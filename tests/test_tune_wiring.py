"""The design search's wiring, without a flight or an LMI: where tasks run (this process, a Dask
cluster faked by hand), the samplers and their seeds, a task's retries, what the search hands
its tasks, the trials' records, ``cadc tune``'s record and files, and the flights' sets."""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import warnings
from types import SimpleNamespace

import numpy as np
import optuna
import pytest

from cadc.errors import ConfigError
from cadc.inner.synthesis import paper_gains
from cadc.params import QuadrotorParams
from cadc.tune import command, flights, pool, search, space
from cadc.tune.flights import load_set
from cadc.tune.pool import DaskPool, Pool, open_pool
from cadc.tune.search import Trial, tune


@pytest.fixture(scope="module")
def plans():
    return load_set(["train-hover", "train-step"])


# -- where tasks run ------------------------------------------------------------------------------


def test_the_pool_in_this_process_runs_each_task_when_submitted_and_keeps_its_error():
    p = Pool()
    assert (p.where, p.workers) == ("this process", 1)
    obj = object()
    assert p.share(obj) is obj
    ran = []
    err = ValueError("no")

    def boom():
        ran.append("boom")
        raise err

    assert p.submit(lambda a, b: ran.append("add") or a + b, 1, 2) == 0
    assert ran == ["add"]  # run when submitted
    assert p.submit(boom) == 1
    assert p.submit(int, "7") == 2
    assert p.next() == (0, True, 3)
    assert p.next() == (1, False, err)
    assert p.next() == (2, True, 7)
    assert p.close() is None


def test_open_pool_picks_this_process_local_workers_or_a_scheduler(monkeypatch):
    made = []

    class Dask:
        def __init__(self, n, scheduler):
            made.append((n, scheduler))

    monkeypatch.setattr(pool, "DaskPool", Dask)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert type(open_pool(1)) is Pool and made == []
    with pytest.raises(ConfigError, match=r"^--workers: expected at least 1, got 0$"):
        open_pool(0)
    with pytest.raises(ConfigError, match=r"got -2$"):
        open_pool(-2, "tcp://s:1")
    assert isinstance(open_pool(2), Dask) and made.pop() == (2, None)
    for cores in (1, None):
        monkeypatch.setattr(pool.os, "cpu_count", lambda c=cores: c)
        assert type(open_pool()) is Pool and made == []
    monkeypatch.setattr(pool.os, "cpu_count", lambda: 3)
    assert isinstance(open_pool(), Dask) and made.pop() == (3, None)  # all cores by default
    assert isinstance(open_pool(1, "tcp://s:1"), Dask) and made.pop() == (1, "tcp://s:1")
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://env:2")
    open_pool(1)
    assert made.pop() == (1, "tcp://env:2")
    open_pool(1, "tcp://s:1")  # the argument before the environment
    assert made.pop() == (1, "tcp://s:1")
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "")
    assert type(open_pool(1)) is Pool


class _Future:
    def __init__(self, value, ok=True):
        self.value, self.ok = value, ok

    def result(self):
        if not self.ok:
            raise self.value
        return self.value

    def cancel(self):
        self.log.append(("cancel", self.value))


class _Client:
    """Distributed's Client, by hand: runs each task when submitted."""

    def __init__(self, log, where, timeout=None):
        if where == "tcp://down:1":
            raise OSError("refused")
        if where == "tcp://slow:1":
            raise TimeoutError("timed out")
        self.log = log
        log.append(("client", where, timeout))

    def scatter(self, obj, **kw):
        self.log.append(("scatter", kw))
        return ("scattered", obj)

    def submit(self, fn, *args, **kw):
        self.log.append(("submit", kw))
        try:
            fut = _Future(fn(*args))
        except Exception as exc:
            fut = _Future(exc, ok=False)
        fut.log = self.log
        return fut

    def wait_for_workers(self, n, **kw):
        self.log.append(("wait_for_workers", n, kw))

    def scheduler_info(self):
        return {"workers": {"a": {"nthreads": 2}, "b": {"nthreads": 3}}}

    def close(self):
        self.log.append("client closed")


def _fake_dask(monkeypatch):
    import dask
    import distributed

    log = []

    class Cluster:
        def __init__(self, **kw):
            env = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
            log.append(("cluster", kw, dask.config.get(env)))

        def close(self):
            log.append("cluster closed")

    def wait(futures, return_when):
        log.append(("wait", return_when))
        return SimpleNamespace(done=set(futures))

    monkeypatch.setattr(distributed, "LocalCluster", Cluster)
    monkeypatch.setattr(distributed, "Client", lambda where, **kw: _Client(log, where, **kw))
    monkeypatch.setattr(distributed, "wait", wait)
    return log, Cluster


def test_a_local_dask_pool_starts_single_threaded_workers_and_hands_back_tasks_in_id_order(
    monkeypatch,
):
    log, cluster = _fake_dask(monkeypatch)
    p = DaskPool(3, None)
    (_, kw, trim), (_, where, timeout) = log[0], log[1]
    assert kw == {
        "n_workers": 3,
        "threads_per_worker": 1,
        "processes": True,
        "host": "127.0.0.1",
        "dashboard_address": None,
        "silence_logs": logging.ERROR,
    }
    assert trim is None  # glibc's default malloc trim on the workers
    assert isinstance(where, cluster) and timeout is None
    assert p.where == "a local Dask cluster of 3 worker processes" and p.workers == 3
    assert p.share([1]) == ("scattered", [1])
    assert log[2] == ("scatter", {"broadcast": True, "hash": False})
    err = RuntimeError("worker died")

    def fails():
        raise err

    assert [p.submit(int, "5"), p.submit(fails), p.submit(max, 1, 4)] == [0, 1, 2]
    keys = [e[1] for e in log if e[0] == "submit"]
    # each task to the worker with the most free threads (a: 2, b: 3), the first such on a tie
    pins = [{"workers": [w], "allow_other_workers": True} for w in "bab"]
    assert keys == [{"pure": False, "key": f"cadc-tune-{i}"} | pins[i] for i in range(3)]
    # every future done: the smallest id first
    assert [p.next(), p.next(), p.next()] == [(0, True, 5), (1, False, err), (2, True, 4)]
    assert log[-1] == ("wait", "FIRST_COMPLETED")
    # five threads in all: a sixth task in flight goes wherever the scheduler sends it
    assert [p.submit(int, str(i)) for i in range(6)] == list(range(3, 9))
    keys = [e[1] for e in log if e[0] == "submit"][3:]
    assert [k.get("workers") for k in keys] == [["b"], ["a"], ["b"], ["a"], ["b"], None]
    assert all(k["allow_other_workers"] for k in keys[:5])
    # a task cancelled frees its thread and is not handed back
    p.cancel(4)
    assert log[-1] == ("cancel", 1)  # (the fake future logs its value: task 4 is int("1"))
    p.submit(int, "9")
    assert [e[1] for e in log if e[0] == "submit"][-1]["workers"] == ["a"]
    assert [p.next()[0] for _ in range(6)] == [3, 5, 6, 7, 8, 9]
    p.close()
    assert log[-2:] == ["client closed", "cluster closed"]


def test_the_pool_in_this_process_cancels_a_task_by_its_id_alone():
    p = Pool()
    err = ValueError("no")

    def boom():
        raise err

    # ids 0 to 3; task 1 succeeded (its ok flag True, which equals 1) and task 2 failed
    ids = [p.submit(str, "a"), p.submit(str, "b"), p.submit(boom), p.submit(str, "d")]
    assert ids == [0, 1, 2, 3]
    p.cancel(1)
    p.cancel(7)  # an id it never gave: nothing to forget
    assert p.next() == (0, True, "a")
    p.cancel(3)
    assert p.next() == (2, False, err)
    with pytest.raises(IndexError):  # nothing left: task 3 was cancelled
        p.next()


def test_a_dask_pool_that_knows_no_worker_yet_sends_tasks_unpinned_and_cancels_them(
    monkeypatch,
):
    log, _ = _fake_dask(monkeypatch)
    monkeypatch.setattr(_Client, "scheduler_info", lambda self: {"workers": {}})
    p = DaskPool(2, None)
    assert p.workers == 2
    assert [p.submit(str, "x"), p.submit(str, "y")] == [0, 1]
    assert [e[1] for e in log if e[0] == "submit"] == [
        {"pure": False, "key": "cadc-tune-0"},
        {"pure": False, "key": "cadc-tune-1"},
    ]
    p.cancel(0)  # a task on no worker of its own
    assert log[-1] == ("cancel", "x")
    assert p.next() == (1, True, "y")


def test_a_dask_pool_on_a_scheduler_counts_its_threads_and_says_why_it_cannot_connect(monkeypatch):
    log, _ = _fake_dask(monkeypatch)
    p = DaskPool(1, "tcp://s:1")
    assert log[:2] == [("client", "tcp://s:1", "20s"), ("wait_for_workers", 1, {"timeout": 60})]
    assert p.workers == 5 and p.where == "the Dask cluster at tcp://s:1, 5 worker threads"
    p.close()
    assert log[-1] == "client closed"  # and no cluster of its own to close
    for url, why in (("tcp://down:1", "refused"), ("tcp://slow:1", "timed out")):
        with pytest.raises(ConfigError, match=rf"^--scheduler {url}: cannot connect \({why}\)$"):
            DaskPool(1, url)


# -- the samplers, the storage, the driver --------------------------------------------------------


def _draws(sampler, n=3):
    st = optuna.create_study(sampler=sampler)
    for _ in range(n):
        st.optimize(lambda t: t.suggest_float("x", 0.0, 1.0), n_trials=1)
    return [t.params["x"] for t in st.trials]


def test_each_batch_draws_from_a_sampler_seeded_by_the_search_seed_and_its_number(monkeypatch):
    s = int(np.random.SeedSequence([3, 2]).generate_state(1)[0])
    assert type(search._sampler("random", 3, 2)) is optuna.samplers.RandomSampler
    got = _draws(search._sampler("random", 3, 2))
    assert got == _draws(optuna.samplers.RandomSampler(seed=s))
    assert got != _draws(search._sampler("random", 3, 1))
    assert got != _draws(search._sampler("random", 4, 2))
    tpe = optuna.samplers.TPESampler
    assert type(search._sampler("tpe", 3, 2)) is tpe and search.TPE_STARTUP == 10
    got = _draws(search._sampler("tpe", 3, 2), 12)
    assert got == _draws(tpe(seed=s, n_startup_trials=10), 12)
    assert got != _draws(tpe(seed=s, n_startup_trials=11), 12)
    monkeypatch.setitem(sys.modules, "cmaes", None)  # not installed: import fails
    with pytest.raises(ConfigError, match=r"^--sampler cmaes: needs the cmaes package \(pip "):
        search._sampler("cmaes", 3, 2)
    made = []

    class Cma:
        def __init__(self, **kw):
            made.append(kw)

    monkeypatch.setitem(sys.modules, "cmaes", SimpleNamespace())
    monkeypatch.setattr(optuna.samplers, "CmaEsSampler", Cma)
    assert isinstance(search._sampler("cmaes", 3, 2), Cma)
    assert made == [{"seed": s, "warn_independent_sampling": False}]


def test_a_process_is_alive_unless_it_is_not_found(monkeypatch):
    assert search._alive(os.getpid())

    def kill(pid, sig, exc=None):
        assert sig == 0
        if exc:
            raise exc

    for exc, alive in ((None, True), (PermissionError(), True), (ProcessLookupError(), False)):
        monkeypatch.setattr(search.os, "kill", lambda p, s, e=exc: kill(p, s, e))
        assert search._alive(123) is alive


def _fake(monkeypatch, prepare=None, fly=None):
    """Fake tasks that note their arguments; each design flies 0.1 per flight unless ``fly``."""
    calls = {"prepare": [], "fly": [], "synth": [], "share": []}

    def prep(*args):
        calls["prepare"].append(args)
        if prepare is not None:
            return prepare(*args)
        return {"gains": ("g", len(calls["prepare"])), "gain_budget": 10.0, "noise_budget": 1.0}

    def fl(*args):
        calls["fly"].append(args)
        return fly(*args) if fly is not None else [(0.1, "") for _ in args[2]]

    monkeypatch.setattr(search, "prepare_task", prep)
    monkeypatch.setattr(search, "fly_task", fl)
    monkeypatch.setattr(
        search, "synthesize_design", lambda *a: calls["synth"].append(a) or paper_gains()
    )
    return calls


class _Spy(Pool):
    def __init__(self, calls):
        super().__init__()
        self.calls = calls
        self.closed = 0

    def share(self, obj):
        self.calls["share"].append(obj)
        return ("handle", obj)

    def close(self):
        self.closed += 1


def test_the_search_hands_its_tasks_the_model_the_budgets_the_sensors_and_the_engine(
    plans, monkeypatch
):
    calls = _fake(monkeypatch)
    p = QuadrotorParams(mass=0.6)
    sensors = {"position_noise": 0.01}
    spy = _Spy(calls)
    got = tune(
        "se3",
        plans,
        flights=1,
        trials=2,
        batch=2,
        max_gain=99.0,
        params=p,
        sensors=sensors,
        pool=spy,
        engine="python",
    )
    assert spy.closed == 0  # a pool it was given stays open
    d0 = space.default_designs("se3")[0]
    assert calls["prepare"][0] == ("se3", d0, p, 99.0, sensors)
    assert [c[0] for c in calls["prepare"]] == ["se3", "se3"]
    assert all(c[2:] == (p, 99.0, sensors) for c in calls["prepare"])
    (shared,) = calls["share"]
    assert [x.controllers for x in shared] == [["se3"], ["se3"]]  # flights of the family alone
    assert [x.campaign.name for x in shared] == ["train-hover", "train-step"]
    assert all(c[0][0] == "handle" and c[0][1] is shared for c in calls["fly"])
    assert {c[1] for c in calls["fly"]} == {("g", 1), ("g", 2)}  # each trial's own gains
    assert [c[2:] for c in calls["fly"]] == [([(0, 0), (1, 0)], "python")] * 2
    best = got[0]
    assert calls["synth"] == [("se3", best.design, p, 99.0)] and best.gains is not None
    # the campaigns' own model when none is given; a pool of its own is closed
    opened = []
    monkeypatch.setattr(
        search, "open_pool", lambda w, s: opened.append((w, s, _Spy(calls))) or opened[-1][2]
    )
    tune("se3", plans, flights=1, trials=1, batch=1, max_gain=99.0, workers=3, scheduler="x")
    assert opened[0][:2] == (3, "x") and opened[0][2].closed == 1
    assert calls["prepare"][-1][2] == QuadrotorParams()
    assert calls["prepare"][-1][4] is None and calls["fly"][-1][3] == "compiled"


def test_a_task_that_fails_is_tried_three_times_in_all(plans, monkeypatch):
    tries = {"n": 0}

    def prepare(*args):
        tries["n"] += 1
        if tries["n"] <= 2:
            raise RuntimeError(f"worker lost {tries['n']}")
        return {"gains": "g", "gain_budget": 10.0, "noise_budget": 1.0}

    def fly(handle, gains, fl, engine):
        if len(calls["fly"]) <= 2 or tries["n"] == 6:
            raise RuntimeError("x" * 400)
        return [(0.2, "") for _ in fl]

    calls = _fake(monkeypatch, prepare, fly)
    seen = []
    got = tune("se3", plans, flights=1, trials=1, batch=1, max_gain=99.0, progress=seen.append)
    assert tries["n"] == 3 and len(calls["fly"]) == 3  # twice failed, then done
    assert got[0].state == "complete" and got[0].median_rmse == 0.2
    assert got[0].note == ""  # every flight completed: nothing to say
    assert [(t.slot, t.state) for t in seen] == [(0, "complete")]
    tries["n"] = -10
    calls["fly"].clear()
    seen.clear()
    assert (
        tune("se3", plans, flights=1, trials=1, batch=1, max_gain=99.0, progress=seen.append) == []
    )
    assert tries["n"] == -7  # three tries: the trial failed, and is no finished trial
    (t,) = seen
    assert (t.state, t.median_rmse, t.slot) == ("failed", math.inf, 0)
    assert t.note == "a task failed 3 times: RuntimeError('worker lost -7')"
    tries["n"] = 5
    calls["fly"].clear()
    seen.clear()
    tune("se3", plans, flights=1, trials=1, batch=1, max_gain=99.0, progress=seen.append)
    assert seen[0].note == ("a task failed 3 times: RuntimeError('" + "x" * 400)[:300]
    assert search.TASK_TRIES == 3


def test_a_trial_records_its_fields_by_name():
    t = Trial(
        "se3", {"kp": 1.0}, 20.0, 2.5, 0.3, [0.3, math.inf, 0.2], "n", ["why"], None, 4, "complete"
    )
    assert t.record() == {
        "trial": 4,
        "family": "se3",
        "state": "complete",
        "design": {"kp": 1.0},
        "gain_budget": 20.0,
        "noise_budget_rad_s": 2.5,
        "median_tracking_rmse_m": 0.3,
        "completed": 2,
        "flown": 3,
        "note": "n",
        "not_completed": ["why"],
    }
    assert t.record()["not_completed"] is not t.not_completed
    fresh = Trial("chadc", {})
    assert (fresh.slot, fresh.state, fresh.note, fresh.rmses, fresh.gains) == (-1, "", "", [], None)
    assert math.isnan(fresh.gain_budget) and math.isnan(fresh.noise_budget)
    assert fresh.median_rmse == math.inf and fresh.not_completed == []
    assert fresh.rmses is not Trial("chadc", {}).rmses


def test_finished_trials_are_those_below_the_count_best_first_a_missing_gain_last():
    st = optuna.create_study()
    recs = [
        (0, 0.2, 30.0, "complete"),
        (1, 0.2, math.nan, "pruned"),
        (2, 0.2, 10.0, "complete"),
        (3, 0.1, 50.0, "complete"),
        (4, 0.05, 1.0, "complete"),
    ]
    for slot, rmse, gain, state in recs:
        t = st.ask()
        r = Trial("se3", {"a": float(slot)}, gain, 1.0, rmse, [rmse], f"n{slot}", [f"w{slot}"],
                  slot=slot, state=state).record()  # fmt: skip
        t.set_user_attr("record", r)
        if slot != 2:
            t.set_user_attr("rmses", [rmse, 9.0])
        if state == "complete":
            st.tell(t, rmse)
        else:
            st.tell(t, state=optuna.trial.TrialState.PRUNED)
    st.tell(st.ask(), state=optuna.trial.TrialState.FAIL)  # no record, not finished
    st.tell(st.ask(), 1.0)  # finished, but not a trial of the search (no record)
    got = search.finished_trials(st, "se3", 4)
    assert [t.slot for t in got] == [3, 2, 0, 1]
    assert got[0].rmses == [0.1, 9.0] and got[0].design == {"a": 3.0} and got[0].family == "se3"
    assert (got[0].gain_budget, got[0].noise_budget, got[0].state) == (50.0, 1.0, "complete")
    assert got[3].state == "pruned" and got[1].rmses == []  # no rmses stored: none
    assert (got[0].note, got[0].not_completed, got[0].median_rmse) == ("n3", ["w3"], 0.1)
    assert [t.slot for t in search.finished_trials(st, "se3")] == [4, 3, 2, 0, 1]
    assert search._nan_last(math.nan) == math.inf and search._nan_last(2.0) == 2.0


def test_a_search_in_memory_takes_no_driver_and_a_driver_elsewhere_or_this_one_is_no_bar(
    plans, tmp_path, monkeypatch
):
    import socket

    _fake(monkeypatch)
    kw = {"flights": 1, "trials": 1, "batch": 1, "max_gain": 99.0}
    url = f"sqlite:///{tmp_path / 'd'}.db"
    tune("se3", plans, **kw, storage=url)
    st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    assert st.user_attrs["driver"] is None
    for host, pid in (("elsewhere", os.getppid()), (socket.gethostname(), os.getpid())):
        st.set_user_attr("driver", {"host": host, "pid": pid})
        assert len(tune("se3", plans, **kw, storage=url)) == 1
    seen = {}
    real = search._open_study

    def spy(*a):
        seen["study"] = real(*a)
        return seen["study"]

    monkeypatch.setattr(search, "_open_study", spy)
    tune("se3", plans, **kw)
    assert "driver" not in seen["study"].user_attrs
    assert seen["study"].study_name == "cadc-tune-se3"
    assert seen["study"].user_attrs["settings"]["max_noise"] is None
    assert isinstance(seen["study"].pruner, optuna.pruners.MedianPruner)
    assert seen["study"].pruner._n_startup_trials == search.PRUNE_STARTUP == 5
    with pytest.raises(ConfigError, match=r"^--storage redis://x: ValueError: RedisStorage is"):
        tune("se3", plans, **kw, storage="redis://x")
    # a URL the database layer cannot parse, or a database it cannot open (it raised, uncaught)
    with pytest.raises(ConfigError, match=r"^--storage notaurl: ArgumentError: Could not parse"):
        tune("se3", plans, **kw, storage="notaurl")
    bad = f"sqlite:///{tmp_path / 'no' / 'such' / 'x.db'}"
    with pytest.raises(ConfigError, match=rf"^--storage {bad}: OperationalError: "):
        tune("se3", plans, **kw, storage=bad)


def test_without_a_noise_bound_the_noise_constraint_is_met(plans, monkeypatch):
    _fake(monkeypatch)
    seen = {}
    real = search._open_study
    monkeypatch.setattr(search, "_open_study", lambda *a: seen.setdefault("st", real(*a)))
    tune("se3", plans, flights=1, trials=1, batch=1, max_gain=40.0)
    (t,) = seen["st"].trials
    assert t.constraints == {"gain": 10.0 / 40.0 - 1.0, "noise": -1.0}


# -- cadc tune's record and files ---------------------------------------------------------------


def _opts(tmp_path, **over):
    return {
        "controller": ["chadc", "chadc"],
        "campaign": ["train-hover"],
        "flights": 1,
        "seed": 40,
        "trials": 2,
        "batch": 2,
        "search_seed": 1,
        "sampler": "random",
        "prune": False,
        "max_gain": 154.0,
        "max_noise": 30.0,
        "validate": ["validation-hop"],
        "validate_flights": 2,
        "storage": None,
        "study": "w",
        "workers": 1,
        "scheduler": None,
        "out": tmp_path / "out",
    } | over


def test_cadc_tune_records_every_family_writes_the_best_and_validates_it(tmp_path, monkeypatch):
    def fly(handle, gains, fl, engine):  # the second trial never completes a flight
        return [(math.inf, f"{c}/{k}: diverged") if gains[1] == 2 else (0.3, "") for c, k in fl]

    calls = _fake(monkeypatch, fly=fly)
    validated = []

    def val_fly(handle, gains, fl, engine):
        validated.append((handle, gains, list(fl), engine))
        return [(0.5, "") for _ in fl]

    monkeypatch.setattr(command, "fly_task", val_fly)
    spies = []
    monkeypatch.setattr(
        command, "open_pool", lambda w, s: spies.append((w, s, _Spy(calls))) or spies[-1][2]
    )
    lines = []
    opts = _opts(tmp_path, flights=4)
    doc, found = command.run_tune(opts, command="cadc tune (t)", echo=lines.append)
    out = tmp_path / "out"
    assert found and spies[0][:2] == (1, None) and spies[0][2].closed == 1
    db = f"sqlite:///{(out / 'tune.db').resolve()}"
    assert json.loads((out / "record.json").read_text()) == json.loads(json.dumps(doc))
    assert doc["command"] == "cadc tune (t)" and doc["storage"] == db and doc["study"] == "w"
    assert doc["training"] == {
        "campaigns": [{"name": "train-hover", "seed": 40}],
        "sources": ["train-hover"],
        "flights_per_campaign": 4,
    }
    assert doc["validation"]["campaigns"][0]["name"] == "validation-hop"
    assert doc["validation"]["sources"] == ["validation-hop"]
    assert doc["validation"]["flights_per_campaign"] == 2
    assert doc["budgets"] == {"max_gain": 154.0, "max_noise_rad_s": 30.0}
    assert doc["search"] == {
        "trials": 2,
        "batch": 2,
        "sampler": "random",
        "search_seed": 1,
        "prune": False,
    }
    assert list(doc["families"]) == ["chadc"]  # named twice, searched once
    fam = doc["families"]["chadc"]
    assert (fam["finished"], fam["complete"], fam["pruned"], fam["failed"]) == (2, 2, 0, 0)
    assert [t["trial"] for t in fam["trials"]] == [0, 1] and fam["best"]["trial"] == 0
    assert fam["file"] == str(out / "chadc.toml") and (out / "chadc.toml").is_file()
    assert 'command = "cadc tune (t)"' in (out / "chadc.toml").read_text()
    assert fam["validation"]["flown"] == 2 and fam["validation"]["median_tracking_rmse_m"] == 0.5
    assert {v[3] for v in validated} == {"compiled"}
    assert [v[2] for v in validated] == [[(0, 0)], [(0, 1)]]
    assert validated[0][0][1][0].controllers == ["chadc"] and validated[0][1] is not None
    study = optuna.load_study(study_name="w-chadc", storage=db)
    assert len(study.trials) == 2 and study.user_attrs["settings"]["seed"] == 1
    assert study.user_attrs["settings"]["sampler"] == "random"
    assert study.user_attrs["settings"]["batch"] == 2 and not study.user_attrs["settings"]["prune"]
    assert study.user_attrs["settings"]["max_noise"] == 30.0
    assert [c[0] for c in calls["prepare"]] == ["chadc", "chadc"]
    assert calls["prepare"][0][3:] == (154.0, None) and calls["prepare"][0][2] == QuadrotorParams()
    t0, t1 = sorted(search.finished_trials(study, "chadc"), key=lambda t: t.slot)
    assert t1.median_rmse == math.inf and len(t1.not_completed) == 4
    assert lines == [
        f"searching on this process; studies in {db}",
        command.trial_line(t0),
        command.trial_line(t1),
        "  0/0: diverged",
        "  0/1: diverged",
        "  0/2: diverged",  # three of its four
        f"chadc: best {command.trial_line(t0)}",
        "chadc: validation median RMSE 0.5000 m",
    ]


def test_cadc_tune_keeps_its_options_the_storage_given_and_no_validation_when_asked(
    tmp_path, monkeypatch
):
    _fake(monkeypatch)
    monkeypatch.setattr(command, "fly_task", lambda *a: pytest.fail("validated"))
    url = f"sqlite:///{tmp_path / 'given.db'}"
    opts = _opts(
        tmp_path,
        controller=[],
        storage=url,
        validate_flights=0,
        seed=None,
        validate=["validation-hop", "validation-climb"],
    )
    doc, found = command.run_tune(opts, command="c", echo=lambda s: None)
    assert found and doc["storage"] == url and not (tmp_path / "out" / "tune.db").exists()
    assert list(doc["families"]) == ["chadc"]  # none named: CHADC
    assert "validation" not in doc["families"]["chadc"]
    assert doc["training"]["campaigns"] == [{"name": "train-hover", "seed": 101}]  # its file's
    assert [c["name"] for c in doc["validation"]["campaigns"]] == [
        "validation-hop",
        "validation-climb",
    ]
    assert doc["validation"]["flights_per_campaign"] == 0
    with pytest.raises(ConfigError, match=r"^--validate-flights: expected >= 0, got -1$"):
        command.run_tune(_opts(tmp_path, validate_flights=-1), command="c")
    with pytest.raises(ConfigError, match=r"^--controller: expected one of \['chadc', 'hinf-in"):
        command.run_tune(_opts(tmp_path, controller=["chadc", "pid"]), command="c")
    with pytest.raises(ConfigError, match=r"^--flights 1000000: validation-hop has \d+ flights"):
        command.run_tune(_opts(tmp_path, validate_flights=10**6), command="c")
    with pytest.raises(ConfigError, match=r"^--flights 1000000: train-hover has \d+ flights"):
        command.run_tune(_opts(tmp_path / "x", flights=10**6), command="c")
    assert not (tmp_path / "x").exists()  # checked before anything is written


def test_a_trial_line_and_the_family_counts():
    t = Trial("se3", {}, 12.345, 3.21, 0.123456, [], "note", slot=7, state="pruned")
    assert command.trial_line(t) == (
        "se3 #7   pruned   max|K|    12.3  noise   3.21 rad/s  median RMSE 0.1235 m  note"
    )
    t.note = ""
    assert command.trial_line(t).endswith("median RMSE 0.1235 m")
    trials = [
        Trial("se3", {}, slot=s, state=st)
        for s, st in ((2, "complete"), (0, "pruned"), (1, "failed"), (3, "complete"))
    ]
    r = command._family_record("se3", trials)
    assert (r["finished"], r["complete"], r["pruned"], r["failed"]) == (4, 2, 1, 1)
    assert r["best"]["trial"] == 2 and [x["trial"] for x in r["trials"]] == [0, 1, 2, 3]
    assert command._family_record("se3", [])["best"] is None


# -- the sets and flights ------------------------------------------------------------------------


def test_sets_seeds_rounds_and_a_shared_model(plans):
    import dataclasses

    with pytest.raises(ConfigError, match=r"^--campaign: expected at least one campaign or set$"):
        flights.expand_sets([])
    with pytest.raises(ConfigError, match=r"^--campaign: a is named twice; name each"):
        flights.expand_sets(["b", "a", "b", "a"])
    assert flights.expand_sets(["x", "validation"]) == ["x", *flights.SETS["validation"]]
    p = flights.with_seed(plans[0], np.int64(9))
    assert p.campaign.seed == 9 and type(p.campaign.seed) is int
    assert p.campaign.name == plans[0].campaign.name and plans[0].campaign.seed != 9
    assert [q.campaign.seed for q in load_set(["train-hover", "train-step"])] == [
        q.campaign.seed for q in plans
    ]
    assert flights.controller_model(plans) == QuadrotorParams()
    heavy = dataclasses.replace(
        plans[1], base_raw=plans[1].base_raw | {"vehicle": QuadrotorParams(mass=0.7).model_dump()}
    )
    with pytest.raises(
        ConfigError,
        match=r"^--campaign: train-step's \[vehicle\] differs from "
        r"train-hover's; the designs",
    ):
        flights.controller_model([plans[0], heavy])
    assert flights.controller_model([heavy]) == QuadrotorParams(mass=0.7)
    with pytest.raises(
        ConfigError,
        match=r"^--flights: expected a positive number per "
        r"campaign, got 0$",
    ):
        flights.rounds(plans, 0)
    n = plans[0].flights
    assert flights.rounds(plans, n)[-1] == [(0, n - 1), (1, n - 1)]
    assert flights.rounds(plans, 1) == [[(0, 0), (1, 0)]]
    assert flights.rounds([], 2) == [[], []]


def test_a_row_scores_its_rmse_or_inf_and_why():
    assert flights.score({"status": "completed", "tracking_rmse_m": 0.5}, "L") == (0.5, "")
    assert flights.score({"status": "completed", "tracking_rmse_m": None}, "L") == (
        math.inf,
        "L: completed with a non-finite tracking RMSE (None)",
    )
    assert flights.score({"status": "completed", "tracking_rmse_m": math.inf}, "L") == (
        math.inf,
        "L: completed with a non-finite tracking RMSE (inf)",
    )
    assert flights.score({"status": "diverged", "message": "m", "tracking_rmse_m": 1.0}, "L") == (
        math.inf,
        "L: diverged: m",
    )
    assert flights.score({}, "L") == (math.inf, "L: None: None")


def test_fly_designs_flies_the_family_alone_and_says_why(plans, monkeypatch):
    seen = []

    def fly(own, gains, fl, engine):
        seen.append((own, gains, list(fl), engine))
        return [(0.1, "") if k != 3 else (math.inf, "f3: diverged") for _, k in fl]

    monkeypatch.setattr(flights, "fly_task", fly)
    why = ["before"]
    assert flights.fly_designs(plans[1], range(2, 5), "se3", "G", why) == [0.1, math.inf, 0.1]
    assert why == ["before", "f3: diverged"]
    ((own, gains, fl, engine),) = seen
    assert [p.controllers for p in own] == [["se3"]] and own[0].campaign.name == "train-step"
    assert (gains, fl, engine) == ("G", [(0, 2), (0, 3), (0, 4)], "compiled")
    assert flights.fly_designs(plans[1], [3], "se3", "G") == [math.inf]


def test_an_se3_design_must_have_positive_finite_gains():
    d = space.default_designs("se3")[0]
    g = space.synthesize_design("se3", d, QuadrotorParams())
    np.testing.assert_array_equal(g.kp, [d["kp_xy"], d["kp_xy"], d["kp_z"]])
    np.testing.assert_array_equal(g.kOmega, [d["kOmega_rp"], d["kOmega_rp"], d["kOmega_yaw"]])
    assert g.kp.dtype == np.float64
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ConfigError, match=r"^se3 design: gains must be positive and finite"):
            space.synthesize_design("se3", d | {"kv_z": bad}, QuadrotorParams())


# -- the study: its settings, its driver, resuming ------------------------------------------------


def _spy_study(monkeypatch):
    seen = []
    real = search._open_study
    monkeypatch.setattr(search, "_open_study", lambda *a: seen.append(real(*a)) or seen[-1])
    return seen


def test_a_study_stores_every_setting_of_its_search_as_json(plans, tmp_path, monkeypatch):
    _fake(monkeypatch)
    url = f"sqlite:///{tmp_path / 'set'}.db"
    p = QuadrotorParams(mass=0.6)
    sensors = {"position_noise": 0.01, "faults": np.array([1.0, 2.0])}  # an array as a list
    tune("se3", plans, flights=1, trials=1, batch=1, max_gain=50.0, max_noise=3.0, seed=4,
         sampler="random", storage=url, study="s", prune=False, params=p, sensors=sensors,
         engine="python")  # fmt: skip
    st = optuna.load_study(study_name="s-se3", storage=url)
    assert st.direction == optuna.study.StudyDirection.MINIMIZE
    assert st.user_attrs["settings"] == {
        "family": "se3",
        "campaigns": [q.fingerprint() for q in plans],
        "flights": 1,
        "max_gain": 50.0,
        "max_noise": 3.0,
        "sensors": {"position_noise": 0.01, "faults": [1.0, 2.0]},
        "params": json.loads(json.dumps(p.model_dump())),
        "sampler": "random",
        "seed": 4,
        "batch": 1,
        "prune": False,
        "engine": "python",
    }
    # a study whose settings hold a key this search does not: named in the refusal
    st.set_user_attr("settings", st.user_attrs["settings"] | {"old": 1})
    with pytest.raises(ConfigError) as info:
        tune("se3", plans, flights=1, trials=1, batch=1, max_gain=50.0, max_noise=3.0, seed=4,
             sampler="tpe", storage=url, study="s", prune=False, params=p, sensors=sensors,
             engine="python")  # fmt: skip
    assert str(info.value) == (
        f"--study s: {url} holds s-se3 searched with other old, sampler; give the same options "
        "to resume it, or another --study"
    )


def test_a_running_search_names_its_host_and_process_and_refuses_a_second(
    plans, tmp_path, monkeypatch
):
    import socket

    _fake(monkeypatch)
    url = f"sqlite:///{tmp_path / 'drv'}.db"
    during = []

    def progress(t):
        st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
        during.append(st.user_attrs["driver"])

    tune("se3", plans, flights=1, trials=1, batch=1, max_gain=50.0, storage=url, progress=progress)
    assert during == [{"host": socket.gethostname(), "pid": os.getpid()}]
    st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    st.set_user_attr("driver", {"host": socket.gethostname(), "pid": os.getppid()})
    with pytest.raises(ConfigError) as info:
        tune("se3", plans, flights=1, trials=2, batch=1, max_gain=50.0, storage=url)
    assert str(info.value) == (
        f"--study cadc-tune: process {os.getppid()} on this host is searching cadc-tune-se3; "
        "wait for it, or give another --study"
    )


def test_a_resumed_search_keeps_its_pruned_trials_and_returns_only_the_trials_asked_for(
    plans, tmp_path, monkeypatch
):
    calls = _fake(
        monkeypatch,
        prepare=lambda f, d, *a: {
            "gains": "g",
            "gain_budget": 10.0 if d["kp_xy"] < 14 else 99.0,
            "noise_budget": 1.0,
        },
    )
    url = f"sqlite:///{tmp_path / 'r'}.db"
    kw = {"flights": 1, "batch": 2, "max_gain": 50.0, "storage": url}
    first = tune("se3", plans, trials=4, **kw)
    assert "pruned" in {t.state for t in first} and "complete" in {t.state for t in first}
    n = len(calls["prepare"])
    again = tune("se3", plans, trials=4, **kw)
    assert len(calls["prepare"]) == n  # nothing re-run, pruned or complete
    assert [t.record() for t in again] == [t.record() for t in first]
    fewer = tune("se3", plans, trials=3, **kw)
    assert sorted(t.slot for t in fewer) == [0, 1, 2] and len(calls["prepare"]) == n
    st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    assert all(d.log for t in st.trials for d in t.distributions.values())  # log-uniform


def test_a_trial_of_the_study_that_is_not_the_search_s_is_left_alone(plans, tmp_path, monkeypatch):
    def fly(handle, gains, fl, engine):
        return [(0.1 + k, "") for _, k in fl]

    calls = _fake(monkeypatch, fly=fly)
    url = f"sqlite:///{tmp_path / 'o'}.db"
    st = optuna.create_study(storage=url, study_name="cadc-tune-se3")
    for value in (0.5, 0.6):  # someone's own trials: no slot, no batch
        st.tell(st.ask(), value)
    got = tune("se3", plans, flights=3, trials=7, batch=7, max_gain=50.0, storage=url)
    assert sorted(t.slot for t in got) == list(range(7))
    st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    assert len(st.trials) == 9 and [t.value for t in st.trials[:2]] == [0.5, 0.6]
    n = len(calls["prepare"])
    again = tune("se3", plans, flights=3, trials=7, batch=7, max_gain=50.0, storage=url)
    assert len(calls["prepare"]) == n and len(again) == 7  # found behind the others' trials


def test_a_stopped_search_s_running_trials_are_failed_quietly_and_run_again(
    plans, tmp_path, monkeypatch
):
    calls = _fake(monkeypatch)
    url = f"sqlite:///{tmp_path / 'q'}.db"

    def stop(t):
        raise KeyboardInterrupt

    kw = {"flights": 1, "trials": 2, "batch": 2, "max_gain": 50.0, "storage": url}
    with pytest.raises(KeyboardInterrupt):
        tune("se3", plans, **kw, progress=stop)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no complaint from Optuna about a missing value
        assert len(tune("se3", plans, **kw)) == 2 and len(calls["prepare"]) == 3
    st = optuna.load_study(study_name="cadc-tune-se3", storage=url)
    assert [t.state.name for t in st.trials] == ["COMPLETE", "FAIL", "COMPLETE"]


def test_pruning_compares_with_earlier_batches_only_however_the_tasks_finish(plans, monkeypatch):
    failed = []

    def fly(handle, gains, fl, engine):
        slot = gains[1] - 1
        if slot == 6 and not failed:  # its first round is lost once, and runs last
            failed.append(slot)
            raise RuntimeError("worker died")
        return [(0.1 if slot < 6 else 1.0, "") for _ in fl]

    _fake(monkeypatch, fly=fly)
    got = tune("se3", plans, flights=2, trials=7, batch=7, max_gain=50.0)
    assert failed == [6] and [t.state for t in got] == ["complete"] * 7


def test_a_trial_is_pruned_at_the_latest_round_s_running_median(plans, monkeypatch):
    # the first batch: a bad first round, then good ones; the second: 0.8 every round, better
    # than the first batch after one round, worse after two (Optuna's median rule compares a
    # trial's best running median with the others' at its latest step)
    def fly(handle, gains, fl, engine):
        slot = gains[1] - 1
        return [((1.0 if k == 0 else 0.01) if slot < 6 else 0.8, "") for _, k in fl]

    _fake(monkeypatch, fly=fly)
    seen = _spy_study(monkeypatch)
    got = {t.slot: t for t in tune("se3", plans, flights=3, trials=12, batch=6, max_gain=50.0)}
    for s in range(6, 12):
        assert got[s].state == "pruned", s
        assert got[s].note == "pruned after 4 of 6 flights (running median 0.8000 m)"
    trials = {t.user_attrs["slot"]: t for t in seen[0].trials}
    assert trials[0].intermediate_values == {2: 1.0, 4: 0.505}  # the last round is the score
    assert trials[6].intermediate_values == {2: 0.8, 4: 0.8}
    assert trials[0].value == 0.01 and trials[6].state == optuna.trial.TrialState.PRUNED


def test_the_search_asks_for_each_batch_s_sampler_and_knows_the_equal_budget_design(
    plans, monkeypatch
):
    _fake(monkeypatch)
    asked = []
    real = search._sampler
    monkeypatch.setattr(search, "_sampler", lambda *a: asked.append(a) or real(*a))
    tune("se3", plans, flights=1, trials=5, batch=2, max_gain=50.0, sampler="random", seed=9)
    assert asked == [("random", 9, 0), ("random", 9, 1), ("random", 9, 2)]
    b = dict(space.BUDGET_RADIUS)
    fixed = {k: v for k, v in b.items() if k != "radius_search"} | {"radius": 12.0}
    assert search._budget_radius(fixed)
    assert not search._budget_radius(fixed | {"radius": 11.0})
    assert not search._budget_radius(fixed | {"decay": 0.6})
    assert not search._budget_radius({"radius": 12.0})
    assert not search._budget_radius(space.default_designs("hinf-integral")[0])


# -- the tasks, the designs, the command's pieces ------------------------------------------------


def test_the_design_task_synthesises_and_measures_both_budgets_with_the_trial_s_settings(
    monkeypatch,
):
    seen = []
    monkeypatch.setattr(flights, "synthesize_design", lambda *a: seen.append(("s", a)) or "G")
    monkeypatch.setattr(flights, "gain_budget", lambda *a: seen.append(("g", a)) or 12.0)
    monkeypatch.setattr(flights, "noise_budget", lambda *a, **k: seen.append(("n", a, k)) or 3.0)
    p, sensors = QuadrotorParams(mass=0.7), {"position_noise": 0.1}
    got = flights.prepare_task("se3", {"kp_xy": 1.0}, p, 80.0, sensors)
    assert got == {"gains": "G", "gain_budget": 12.0, "noise_budget": 3.0}
    assert seen == [
        ("s", ("se3", {"kp_xy": 1.0}, p, 80.0)),
        ("g", ("G", p)),
        ("n", ("G", p), {"sensors": sensors}),
    ]


def test_a_flight_task_flies_each_flight_through_the_campaign_engine(plans, monkeypatch):
    from cadc.campaign.run import gain_key as key_of

    seen = []

    def batch(plan, ks, keys, out, engine):
        seen.append((plan, ks, keys, out, engine))
        return {"rows": [{"status": "completed", "tracking_rmse_m": 0.1 * ks[0]}]}

    monkeypatch.setattr(flights, "fly_batch", batch)
    own = flights.for_family(plans, "se3")
    got = flights.fly_task(own, "G", [(1, 2), (0, 3)], "python")
    assert got == [(pytest.approx(0.2), ""), (pytest.approx(0.3), "")]
    for (plan, ks, keys, out, engine), (c, k) in zip(seen, [(1, 2), (0, 3)], strict=True):
        assert plan is own[c] and ks == [k] and out is None and engine == "python"
        assert keys == {key_of(own[c].scenario(own[c].draw(k)).with_controller("se3")): "G"}


def test_the_default_designs_are_the_shipped_ones(monkeypatch):
    from cadc.inner.synthesis.files import shipped_gains
    from cadc.settings import Se3Settings

    s = Se3Settings()
    assert space.default_designs("se3") == [
        {"kp_xy": s.kp[0], "kp_z": s.kp[2], "kv_xy": s.kv[0], "kv_z": s.kv[2],
         "kR_rp": s.kR[0], "kR_yaw": s.kR[2], "kOmega_rp": s.kOmega[0],
         "kOmega_yaw": s.kOmega[2]}
    ]  # fmt: skip
    c = shipped_gains("chadc")
    assert space.default_designs("chadc") == [
        {"gamma": c.gamma, "lam": c.lam,
         "observer_translational": c.design["observer_translational_decay"],
         "observer_rotational": c.design["observer_rotational_decay"],
         "decay": c.design["decay"], "radius": c.design["radius"]}
    ]  # fmt: skip
    b = shipped_gains("hinf-integral")
    assert space.default_designs("hinf-integral") == [
        {"gamma_slack": b.design["gamma_slack"], "integral_weight": b.integral_weight,
         "decay": b.design["decay"], "radius": b.design["radius"]},
        {"gamma_slack": 0.1, "integral_weight": 0.3, "decay": 0.5, "radius_search": 12.0},
    ]  # fmt: skip
    with pytest.raises(ConfigError, match=r"^family: expected one of \['chadc', 'hinf-integral'"):
        space.default_designs("pid")


def test_a_baseline_radius_at_twice_its_decay_is_raised_and_se3_gains_are_floats():
    d = space.draw_design(
        "hinf-integral", lambda k, lo, hi: {"decay": 2.0, "radius": 4.0}.get(k, lo)
    )
    assert (d["decay"], d["radius"]) == (2.0, 5.0)
    d = space.draw_design(
        "hinf-integral", lambda k, lo, hi: {"decay": 2.0, "radius": 4.5}.get(k, lo)
    )
    assert d["radius"] == 4.5
    d = space.draw_design("chadc", lambda k, lo, hi: {"decay": 2.0, "radius": 3.0}.get(k, lo))
    assert d["radius"] == 3.0  # only the baseline's
    ints = {"kp_xy": 1, "kp_z": 2, "kv_xy": 3, "kv_z": 4, "kR_rp": 5, "kR_yaw": 6,
            "kOmega_rp": 7, "kOmega_yaw": 8}  # fmt: skip
    g = space.se3_gains(ints)
    for name, want in (("kp", [1, 1, 2]), ("kv", [3, 3, 4]), ("kR", [5, 5, 6]),
                       ("kOmega", [7, 7, 8])):  # fmt: skip
        got = getattr(g, name)
        assert got.dtype == np.float64 and got.tolist() == want, name


def test_the_synth_command_s_families_and_its_option_pairs_as_floats(monkeypatch):
    from cadc.inner.synthesis import lmi

    for bad in ("se3", "pid"):
        with pytest.raises(ConfigError) as info:
            command.synthesize_named(bad, 0.5)
        assert str(info.value) == (
            f"--controller: {bad} has no synthesised gains (the SE(3) controller's are the "
            "[inner.se3] table); synth takes chadc or hinf-integral"
        )
    seen = []
    monkeypatch.setattr(lmi, "synthesize_chadc", lambda *a, **k: seen.append(k) or "C")
    command.synthesize_named("chadc", 0.5, gamma=0.5, lam=1.0, observer_translational=(1, 4),
                             observer_rotational=[2, 8])  # fmt: skip
    for key in ("observer_translational", "observer_rotational"):
        assert all(type(x) is float for x in seen[0][key]), key
    assert command._pair([1, None]) is None and command._pair([]) is None
    assert command._pair(None) is None and command._pair(("3", 4)) == (3.0, 4.0)


def test_validation_stops_at_a_failed_task_and_the_seeds_must_differ(plans):
    from cadc.tune.flights import with_seed

    class Failing(Pool):
        def submit(self, fn, *args):
            return super().submit(lambda: 1 / 0)

    with pytest.raises(ZeroDivisionError):
        command.validate("se3", plans, 1, "G", Failing())
    with pytest.raises(ConfigError) as info:
        command._other_seeds(plans, [with_seed(plans[0], 3), with_seed(plans[1], 102)])
    assert str(info.value) == (
        "--validate: train-step with seed 102 is also a training campaign; validate on other "
        "seeds (--seed S draws training from S, S + 1, ...)"
    )
    command._other_seeds(plans, [with_seed(plans[0], 3), with_seed(plans[1], 101)])


def test_cadc_tune_writes_a_deep_output_folder_again_and_an_se3_table(tmp_path, monkeypatch):
    _fake(monkeypatch)
    out = tmp_path / "deep" / "er"
    opts = _opts(tmp_path, controller=["se3"], out=out, validate_flights=0)
    doc, _ = command.run_tune(opts, command="c", echo=lambda s: None)
    doc, found = command.run_tune(opts, command="c", echo=lambda s: None)  # the same folder
    assert found
    assert (out / "record.json").read_text() == json.dumps(doc, indent=1) + "\n"
    d = space.default_designs("se3")[0]
    path = command.write_design(tmp_path / "se3.toml", space.se3_gains(d), "cadc tune x")
    text = path.read_text()
    assert text.startswith("# cadc tune x\n# lay this [inner] table over a scenario's\n[inner]\n")
    import tomllib

    assert tomllib.loads(text) == {"inner": {"controller": "se3", "se3": {
        "kp": [d["kp_xy"], d["kp_xy"], d["kp_z"]], "kv": [d["kv_xy"], d["kv_xy"], d["kv_z"]],
        "kR": [d["kR_rp"], d["kR_rp"], d["kR_yaw"]],
        "kOmega": [d["kOmega_rp"], d["kOmega_rp"], d["kOmega_yaw"]]}}}  # fmt: skip


def test_pruning_compares_with_the_completed_trials_of_earlier_batches_not_the_pruned(
    plans, monkeypatch
):
    # batch 0 scores 0.1, batch 1 is pruned at 10, batch 2 scores 0.5: worse than every
    # completed trial, better than the pruned ones (with them the median would be 5.05)
    def fly(handle, gains, fl, engine):
        slot = gains[1] - 1
        return [(0.1 if slot < 5 else 10.0 if slot < 10 else 0.5, "") for _ in fl]

    _fake(monkeypatch, fly=fly)
    got = {t.slot: t for t in tune("se3", plans, flights=2, trials=15, batch=5, max_gain=50.0)}
    assert [got[s].state for s in range(15)] == ["complete"] * 5 + ["pruned"] * 10
    assert got[12].note == "pruned after 2 of 4 flights (running median 0.5000 m)"


def test_the_search_defaults_to_seed_0_and_batches_of_8(plans, monkeypatch):
    _fake(monkeypatch)
    seen = _spy_study(monkeypatch)
    tune("se3", plans, flights=1, trials=1, max_gain=50.0)
    settings = seen[0].user_attrs["settings"]
    assert (settings["seed"], settings["batch"], settings["sampler"]) == (0, 8, "tpe")
    assert settings["prune"] is True and settings["engine"] == "compiled"
