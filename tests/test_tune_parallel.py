"""A batch on several workers, with fake tasks (no LMIs, no flights): a task per worker at a
time, the designs' budgets first, rounds flown ahead of time when a worker would idle, and the
same trials whatever order the tasks finish in."""

from __future__ import annotations

import random

import pytest

from cadc.tune import search
from cadc.tune.flights import load_set
from cadc.tune.pool import Pool
from cadc.tune.search import tune


@pytest.fixture(scope="module")
def plans():
    return load_set(["train-hover", "train-step"])


class _Workers(Pool):
    """``workers`` workers by hand: a task runs when :meth:`next` picks it, the oldest, the
    newest or one at random (seeded) of those in flight."""

    def __init__(self, workers=2, pick="oldest", seed=0):
        super().__init__()
        self.workers, self.pick = workers, pick
        self.rng = random.Random(seed)
        self.flying: dict[int, tuple] = {}
        self.log: list[tuple] = []  # ("submit", id, kind, round) and ("cancel", id)
        self.most = 0

    def submit(self, fn, *args):
        tid = self._next
        self._next += 1
        self.flying[tid] = (fn, args)
        self.most = max(self.most, len(self.flying))
        r = _round(args[2]) if fn is search.fly_task else -1
        self.log.append(("submit", tid, fn.__name__, r))
        return tid

    def cancel(self, tid):
        self.log.append(("cancel", tid))
        del self.flying[tid]

    def next(self):
        ids = sorted(self.flying)
        tid = {"oldest": ids[0], "newest": ids[-1]}.get(self.pick) or self.rng.choice(ids)
        fn, args = self.flying.pop(tid)
        try:
            return tid, True, fn(*args)
        except Exception as exc:
            return tid, False, exc


def _round(flights):
    (k,) = {k for _, k in flights}  # round r: flight r of every campaign
    return k


def _tasks(monkeypatch, score, fail=lambda design, r: False):
    """Budgets that pass; a round's flights score ``score(design, r)`` (``fail``: it raises)."""

    def prepare(family, design, *rest):
        return {"gains": dict(design), "gain_budget": 10.0, "noise_budget": 1.0}

    def fly(handle, gains, flights, engine):
        r = _round(flights)
        if fail(gains, r):
            raise RuntimeError(f"worker lost on round {r}")
        return [(score(gains, r), "") for _ in flights]

    monkeypatch.setattr(search, "prepare_task", prepare)
    monkeypatch.setattr(search, "fly_task", fly)
    monkeypatch.setattr(search, "synthesize_design", lambda *a: None)


def _records(got):
    return sorted((t.record() for t in got), key=lambda r: r["trial"])


def _bad_then_good(design, r):
    # a design's rounds: the larger its first gain, the worse, so some trials are pruned
    return min(design.values()) * (3.0 if r == 0 else 1.0) + 0.01 * r


def test_the_same_trials_on_one_worker_or_two_whatever_order_the_tasks_finish(plans, monkeypatch):
    _tasks(monkeypatch, _bad_then_good)
    kw = {"flights": 3, "trials": 18, "batch": 6, "max_gain": 50.0, "seed": 3}
    serial = _records(tune("se3", plans, pool=Pool(), **kw))
    assert {r["state"] for r in serial} == {"complete", "pruned"}  # the pruner had work
    for pick, seed in (("oldest", 0), ("newest", 0), ("random", 1), ("random", 2)):
        for workers in (2, 3):
            pool = _Workers(workers, pick, seed)
            assert _records(tune("se3", plans, pool=pool, **kw)) == serial, (pick, seed, workers)
            assert pool.most == workers  # never more tasks in flight than workers


def test_budgets_go_out_first_and_a_round_flies_ahead_only_for_an_idle_worker(plans, monkeypatch):
    _tasks(monkeypatch, lambda d, r: 0.1)
    pool = _Workers(2)
    tune("se3", plans, flights=3, trials=3, batch=3, max_gain=50.0, prune=False, pool=pool)
    subs = [(kind[:3], r) for _, _, kind, r in (e for e in pool.log if e[0] == "submit")]
    # two workers: two designs' budgets, the third's when one is done (before any round), then
    # rounds in the order the trials are ready; once no round waits, the oldest trial's next
    # round flies ahead while its current one is in flight
    assert subs[:3] == [("pre", -1)] * 3
    assert sorted(subs[3:]) == [("fly", 0)] * 3 + [("fly", 1)] * 3 + [("fly", 2)] * 3
    assert pool.most == 2
    one = _Workers(1)
    tune("se3", plans, flights=3, trials=3, batch=3, max_gain=50.0, prune=False, pool=one)
    subs = [(kind[:3], r) for _, _, kind, r in (e for e in one.log if e[0] == "submit")]
    # one worker: nothing flies ahead, and each trial's rounds wait for the budgets of all
    assert subs == [("pre", -1)] * 3 + [("fly", r) for r in (0, 0, 0, 1, 1, 1, 2, 2, 2)]


def _counted(monkeypatch, late=6, fail_round=None):
    """Budgets that number the designs (1, 2, ... in the order they are prepared); designs up
    to ``late - 1`` score 0.1 a flight, the later ones 1.0 (worse than the median: pruned),
    and a later design's round ``fail_round`` fails every try."""
    made = []

    def prepare(family, design, *rest):
        made.append(design)
        return {"gains": len(made), "gain_budget": 10.0, "noise_budget": 1.0}

    def fly(handle, n, flights, engine):
        r = _round(flights)
        if n >= late and r == fail_round:
            raise RuntimeError("worker lost")
        return [(1.0 if n >= late else 0.1, "") for _ in flights]

    monkeypatch.setattr(search, "prepare_task", prepare)
    monkeypatch.setattr(search, "fly_task", fly)
    monkeypatch.setattr(search, "synthesize_design", lambda *a: None)
    return made


def test_a_trial_pruned_with_a_round_in_flight_cancels_it_and_its_result_is_not_counted(
    plans, monkeypatch
):
    made = _counted(monkeypatch)
    kw = {"flights": 3, "trials": 6, "batch": 5, "max_gain": 50.0}
    told = {}
    for pool in (Pool(), _Workers(2, "oldest"), _Workers(2, "newest")):
        made.clear()
        seen = []
        tune("se3", plans, pool=pool, progress=seen.append, **kw)
        told[(pool.workers, getattr(pool, "pick", ""))] = [t.record() for t in seen]
    serial = sorted(told.pop((1, "")), key=lambda r: r["trial"])
    last = serial[-1]
    assert (last["state"], last["flown"]) == ("pruned", 2)
    assert last["note"] == "pruned after 2 of 6 flights (running median 1.0000 m)"
    for got in told.values():
        assert sorted(got, key=lambda r: r["trial"]) == serial
    # the oldest task first: the sixth trial's second round was in flight when its first
    # pruned it, and was cancelled; newest first, it was done, and its result dropped
    pool = _Workers(2, "oldest")
    made.clear()
    tune("se3", plans, pool=pool, **kw)
    ahead = [e[1] for e in pool.log if e[0] == "submit" and e[3] == 1][-1]
    assert [e[1] for e in pool.log if e[0] == "cancel"] == [ahead]
    assert not pool.flying


@pytest.mark.parametrize("prune", [True, False])
def test_a_round_flown_ahead_that_fails_fails_its_trial_only_when_its_turn_comes(
    plans, monkeypatch, prune
):
    # the sixth trial's first round scores 1.0 (the median rule prunes it, when on) and its
    # second round's task fails every try
    made = _counted(monkeypatch, fail_round=1)
    kw = {"flights": 2, "trials": 6, "batch": 5, "max_gain": 50.0, "prune": prune}
    told = {}
    for pool in (Pool(), _Workers(2, "newest")):
        made.clear()
        seen = []
        tune("se3", plans, pool=pool, progress=seen.append, **kw)
        told[pool.workers] = [t.record() for t in seen if t.slot == 5]
        subs = [e for e in getattr(pool, "log", []) if e[0] == "submit" and e[3] == 1]
        # on two workers the sixth trial's second round flew ahead, and was tried three times
        assert len(subs) == (0 if pool.workers == 1 else 5 + 3)
    assert told[1] == told[2]
    (last,) = told[2]
    if prune:  # pruned after its first round: the failure ahead of it is never counted
        assert (last["state"], last["flown"]) == ("pruned", 2)
        assert last["note"].startswith("pruned after 2 of 4 flights")
    else:  # its second round's turn came: it failed, with the task's error
        assert (last["state"], last["flown"]) == ("failed", 2)
        assert last["note"] == "a task failed 3 times: RuntimeError('worker lost')"
