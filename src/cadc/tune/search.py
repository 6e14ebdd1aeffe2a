"""The design search of docs/guide/fairness.md: Optuna over each family's design space, under
the same budgets, on the same flights.

One Optuna study per family (``{study}-{family}``), in ``storage`` (a database URL; SQLite by
default in ``cadc tune``'s output folder), so that a search that stops is resumed by running it
again. Each trial

1. draws a design (TPE by default, seeded; the family's default designs first,
   :func:`~cadc.tune.space.default_designs`), synthesises it and measures its gain budget
   (:func:`~cadc.tune.budgets.gain_budget`) and noise budget
   (:func:`~cadc.tune.budgets.noise_budget`). A design over either bound, or whose synthesis
   fails, never flies: it is a pruned trial, infeasible for the sampler, with the reason in its
   ``note``;
2. flies its flights (:func:`~cadc.tune.flights.rounds`) through the campaign engine, a round at
   a time, and reports the running median after each round; Optuna's median rule prunes a
   trial whose running median is worse than the median of earlier trials at the same point;
3. scores the median tracking RMSE over its flights, a flight that did not complete counting as
   inf; each such flight is named in its ``not_completed`` (campaign, flight, status, message),
   so a score of inf always says why.

**Batches.** Trials are drawn ``batch`` at a time; a batch's trials run together (their tasks
on every worker), and the next batch is drawn when it is done, from a sampler seeded by the
search seed and the batch's number. Pruning compares with trials of earlier batches only. So the
designs, their scores and what is pruned depend on the seed, the batch size and the flights,
never on the number of workers or the order in which tasks finish.

**Resuming.** Every finished trial is told to the storage as soon as it finishes. Run again, the
search keeps the finished trials and re-runs the trials a stopped search left unfinished, with
their designs; the study's settings are checked against the stored ones first. One search runs
a study at a time (a second process on this host is refused).
"""

from __future__ import annotations

import json
import math
import os
import socket
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna

from cadc.campaign import CampaignPlan
from cadc.errors import ConfigError
from cadc.params import QuadrotorParams
from cadc.tune.flights import controller_model, fly_task, for_family, prepare_task, rounds
from cadc.tune.pool import Pool, open_pool
from cadc.tune.space import FAMILIES, Gains, default_designs, draw_design, synthesize_design

SAMPLERS = ("tpe", "random", "cmaes")
#: trials drawn at random before TPE models the space
TPE_STARTUP = 10
#: completed trials (of earlier batches) before the median rule prunes
PRUNE_STARTUP = 5
#: a task whose worker died is tried this many times in all
TASK_TRIES = 3


@dataclass
class Trial:
    """One searched design: its parameters, budgets and training score."""

    family: str
    design: dict[str, float]
    gain_budget: float = math.nan
    noise_budget: float = math.nan
    median_rmse: float = math.inf
    rmses: list[float] = field(default_factory=list)
    note: str = ""
    #: one line per training flight that scored inf: campaign, flight, status and message
    not_completed: list[str] = field(default_factory=list)
    gains: Gains | None = field(default=None, repr=False)
    #: its place in the search (0, 1, ...) and how it ended: complete, pruned or failed
    slot: int = -1
    state: str = ""

    def record(self) -> dict[str, Any]:
        return {
            "trial": self.slot,
            "family": self.family,
            "state": self.state,
            "design": self.design,
            "gain_budget": self.gain_budget,
            "noise_budget_rad_s": self.noise_budget,
            "median_tracking_rmse_m": self.median_rmse,
            "completed": int(sum(math.isfinite(r) for r in self.rmses)),
            "flown": len(self.rmses),
            "note": self.note,
            "not_completed": list(self.not_completed),
        }


@dataclass
class _Run:
    """A trial in flight."""

    trial: optuna.Trial
    rec: Trial
    batch: int
    gains: Any = None
    done_rounds: int = 0
    values: dict[int, float] = field(default_factory=dict)
    #: failed tries per task (round; -1: the budgets)
    tries: dict[int, int] = field(default_factory=dict)
    #: the rounds handed out (those done, the one flying, and any flown ahead of time)
    submitted: int = 0
    #: results of rounds flown ahead of time, kept until the rounds before them are counted
    ahead: dict[int, Any] = field(default_factory=dict)
    ended: bool = False


@dataclass
class _Context:
    study: optuna.Study
    family: str
    plan_handle: Any
    rounds: list[list[tuple[int, int]]]
    params: QuadrotorParams
    max_gain: float
    max_noise: float | None
    sensors: dict[str, Any] | None
    pool: Pool
    prune: bool
    engine: str
    progress: Callable[[Trial], None] | None


class _EarlierBatches:
    """The study as the pruner sees it: the trials of batches before ``batch``."""

    def __init__(self, study: optuna.Study, batch: int) -> None:
        self._study, self._batch, self.direction = study, batch, study.direction

    def get_trials(self, deepcopy: bool = False, states: Any = None) -> list[Any]:
        got = self._study.get_trials(deepcopy=False, states=states)
        return [t for t in got if t.user_attrs.get("batch", math.inf) < self._batch]


@dataclass
class _Progress:
    """A running trial as the pruner reads it."""

    intermediate_values: dict[int, float]

    @property
    def last_step(self) -> int | None:
        return max(self.intermediate_values) if self.intermediate_values else None


def tune(
    family: str,
    plans: Sequence[CampaignPlan],
    *,
    flights: int,
    trials: int,
    max_gain: float,
    max_noise: float | None = None,
    seed: int = 0,
    batch: int = 8,
    sampler: str = "tpe",
    storage: str | None = None,
    study: str = "cadc-tune",
    prune: bool = True,
    params: QuadrotorParams | None = None,
    sensors: dict[str, Any] | None = None,
    pool: Pool | None = None,
    workers: int | None = 1,
    scheduler: str | None = None,
    engine: str = "compiled",
    progress: Callable[[Trial], None] | None = None,
) -> list[Trial]:
    """Search ``family``'s design space: every finished trial, the best first.

    Ordered by training median RMSE, then by the smaller gain budget, then by slot; the best
    carries its ``gains`` (None when no trial scored).

    Parameters
    ----------
    family : "chadc", "hinf-integral" or "se3"
    plans : sequence of CampaignPlan
        The training campaigns (:func:`~cadc.tune.flights.load_set`); each trial flies the
        first ``flights`` flights of each.
    flights, trials : int
        Flights per campaign per trial; trials in the search (a resumed search with more
        trials goes on to that many).
    max_gain : float
        Gain budget: designs with a larger gain budget never fly.
    max_noise : float, optional
        Noise budget [rad/s]: designs above it never fly (use it where sensors are noisy).
    seed, batch, sampler : int, int, str
        The sampler's seed; trials drawn together; "tpe" (default), "random" or "cmaes"
        (needs the ``cmaes`` package).
    storage, study : str
        Optuna storage URL (None: in memory, not resumable) and the study name's prefix.
    prune : bool
        Prune trials by the median rule after each round of flights.
    params : QuadrotorParams, optional
        The controller's model; the campaigns' ``[vehicle]`` when omitted.
    sensors : dict, optional
        ``[sensors]`` noise of the noise budget.
    pool, workers, scheduler
        Where tasks run (:func:`~cadc.tune.pool.open_pool`); a given ``pool`` is reused.
    engine : str
        The simulation engine of the flights.
    progress : callable, optional
        Called with each trial as it finishes.
    """
    _check(family, flights, trials, max_gain, batch, sampler)
    plans = list(plans)
    schedule = rounds(plans, flights)
    params = controller_model(plans) if params is None else params
    st = _open_study(family, plans, storage, study, sampler, seed, batch, prune, flights,
                     max_gain, max_noise, sensors, params, engine)  # fmt: skip
    own = pool is None
    pool = open_pool(workers, scheduler) if pool is None else pool
    try:
        ctx = _Context(st, family, pool.share(for_family(plans, family)), schedule,
                       params, max_gain, max_noise, sensors, pool, prune, engine,
                       progress)  # fmt: skip
        _search(ctx, trials, batch, sampler, seed)
    finally:
        if own:
            pool.close()
        if storage is not None:
            st.set_user_attr("driver", None)
    found = finished_trials(st, family, trials)
    if found and math.isfinite(found[0].median_rmse):
        found[0].gains = synthesize_design(family, found[0].design, params, max_gain)
    return found


def _check(
    family: str, flights: int, trials: int, max_gain: float, batch: int, sampler: str
) -> None:
    if family not in FAMILIES:
        raise ConfigError(f"family: expected one of {list(FAMILIES)}, got {family!r}")
    if flights < 1 or trials < 1:
        raise ConfigError("flights and trials: expected positive numbers")
    if not max_gain > 0:
        raise ConfigError(f"max_gain: expected > 0, got {max_gain!r}")
    if batch < 1:
        raise ConfigError(f"--batch: expected at least 1, got {batch}")
    if sampler not in SAMPLERS:
        raise ConfigError(f"--sampler: expected one of {list(SAMPLERS)}, got {sampler!r}")


def _open_study(
    family: str, plans: list[CampaignPlan], storage: str | None, name: str, sampler: str,
    seed: int, batch: int, prune: bool, flights: int, max_gain: float,
    max_noise: float | None, sensors: dict[str, Any] | None, params: QuadrotorParams,
    engine: str,
) -> optuna.Study:  # fmt: skip
    """The family's study, created or loaded; its stored settings must be these."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    settings = {
        "family": family,
        "campaigns": [p.fingerprint() for p in plans],
        "flights": flights,
        "max_gain": max_gain,
        "max_noise": max_noise,
        "sensors": sensors,
        "params": params.model_dump(),
        "sampler": sampler,
        "seed": seed,
        "batch": batch,
        "prune": prune,
        "engine": engine,
    }
    settings = json.loads(json.dumps(settings, default=list))
    from sqlalchemy.exc import SQLAlchemyError  # optuna's database layer: a URL it cannot use

    try:
        st = optuna.create_study(
            storage=storage, study_name=f"{name}-{family}", direction="minimize",
            load_if_exists=True, pruner=optuna.pruners.MedianPruner(PRUNE_STARTUP),
        )  # fmt: skip
    except (ImportError, ValueError, SQLAlchemyError, optuna.exceptions.OptunaError) as exc:
        raise ConfigError(f"--storage {storage}: {type(exc).__name__}: {exc}") from None
    old = st.user_attrs.get("settings")
    if old is None:
        st.set_user_attr("settings", settings)
    elif old != settings:
        diff = sorted(k for k in settings.keys() | old.keys() if settings.get(k) != old.get(k))
        raise ConfigError(
            f"--study {name}: {storage} holds {name}-{family} searched with other "
            f"{', '.join(diff)}; give the same options to resume it, or another --study"
        )
    if storage is not None:
        driver = st.user_attrs.get("driver")
        here = socket.gethostname()
        if driver and driver["host"] == here and driver["pid"] != os.getpid():
            if _alive(driver["pid"]):
                raise ConfigError(
                    f"--study {name}: process {driver['pid']} on this host is searching "
                    f"{name}-{family}; wait for it, or give another --study"
                )
        st.set_user_attr("driver", {"host": here, "pid": os.getpid()})
    return st


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sampler(kind: str, seed: int, batch: int) -> optuna.samplers.BaseSampler:
    s = int(np.random.SeedSequence([seed, batch]).generate_state(1)[0])
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=s)
    if kind == "cmaes":
        try:
            import cmaes  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--sampler cmaes: needs the cmaes package (pip install cmaes)"
            ) from None
        return optuna.samplers.CmaEsSampler(seed=s, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=s, n_startup_trials=TPE_STARTUP)


def _search(ctx: _Context, trials: int, batch: int, sampler: str, seed: int) -> None:
    st = ctx.study
    finished: set[int] = set()
    unfinished: dict[int, Any] = {}
    for t in st.get_trials(deepcopy=False):
        slot = t.user_attrs.get("slot")
        if slot is None:
            continue
        if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED):
            finished.add(slot)
        elif t.params:
            unfinished[slot] = t
        if t.state == optuna.trial.TrialState.RUNNING:  # its search stopped: re-run below
            st.tell(t.number, state=optuna.trial.TrialState.FAIL)
    defaults = default_designs(ctx.family)
    for b in range(math.ceil(trials / batch)):
        slots = [s for s in range(b * batch, min(trials, (b + 1) * batch)) if s not in finished]
        if not slots:
            continue
        base = _sampler(sampler, seed, b)
        runs = []
        for s in slots:
            fixed: dict[str, float] | None = None
            attrs: dict[str, Any] = {}
            if s in unfinished:
                fixed = dict(unfinished[s].params)
                attrs = {"rerun_of": unfinished[s].number}
            elif s < len(defaults):
                fixed = {k: v for k, v in defaults[s].items() if k != "radius_search"}
                if "radius_search" in defaults[s]:
                    fixed["radius"] = defaults[s]["radius_search"]
            with warnings.catch_warnings():  # PartialFixedSampler is "experimental" since 2.4
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                st.sampler = optuna.samplers.PartialFixedSampler(fixed, base) if fixed else base
            ot = st.ask()
            design = draw_design(
                ctx.family, lambda k, lo, hi, ot=ot: ot.suggest_float(k, lo, hi, log=True)
            )
            if ctx.family == "hinf-integral" and fixed and _budget_radius(fixed):
                design = {k: v for k, v in design.items() if k != "radius"}
                design["radius_search"] = fixed["radius"]
            for k, v in {"slot": s, "batch": b, "design": design, **attrs}.items():
                ot.set_user_attr(k, v)
            runs.append(_Run(ot, Trial(ctx.family, design, slot=s), b))
        st.sampler = base
        _run_batch(ctx, runs)


def _budget_radius(fixed: dict[str, float]) -> bool:
    """Whether a baseline trial's fixed parameters are :data:`BUDGET_RADIUS`'s."""
    from cadc.tune.space import BUDGET_RADIUS

    return all(fixed.get(k) == v for k, v in BUDGET_RADIUS.items() if k != "radius_search") and (
        fixed.get("radius") == BUDGET_RADIUS["radius_search"]
    )


def _run_batch(ctx: _Context, runs: list[_Run]) -> None:
    """Run a batch's trials together until each is told to the study.

    The pool gets a task per worker at a time, in the order they were asked for: the designs'
    budgets (the long tasks: a synthesis) before any round, so that the batch ends on short
    tasks. A trial's rounds are counted in order, each deciding whether the next is flown
    (pruning). When a worker would idle (the batch's last trials), a trial's next round flies
    ahead of time, before the round in flight is counted; its result waits for that round, and
    is dropped (its task cancelled) if the trial ends first. So neither changes a result: only
    when the batch ends."""
    waiting: list[tuple[_Run, int]] = []  # not handed out yet: (trial, round; -1: budgets)
    tasks: dict[int, tuple[_Run, int]] = {}  # handed out: task id -> (trial, round)

    def submit(run: _Run, r: int) -> None:
        waiting.append((run, r))
        run.submitted = max(run.submitted, r + 1)

    def end(run: _Run, state: str, note: str) -> None:
        run.ended = True
        waiting[:] = [w for w in waiting if w[0] is not run]
        for tid in [t for t, (other, _) in tasks.items() if other is run]:
            del tasks[tid]
            ctx.pool.cancel(tid)
        _tell(ctx, run, state, note)

    def hand_out() -> None:
        while len(tasks) < ctx.pool.workers:
            if not waiting:
                ahead = [u for u in runs if not u.ended and u.gains is not None
                         and u.done_rounds < u.submitted < len(ctx.rounds)]  # fmt: skip
                if not ahead:
                    return
                u = min(ahead, key=lambda u: u.submitted)
                submit(u, u.submitted)
            run, r = waiting.pop(0)
            if r < 0:
                tid = ctx.pool.submit(prepare_task, ctx.family, run.rec.design, ctx.params,
                                      ctx.max_gain, ctx.sensors)  # fmt: skip
            else:
                tid = ctx.pool.submit(fly_task, ctx.plan_handle, run.gains, ctx.rounds[r],
                                      ctx.engine)  # fmt: skip
            tasks[tid] = (run, r)

    for run in runs:
        submit(run, -1)
    hand_out()
    while tasks:
        tid, ok, res = ctx.pool.next()
        run, r = tasks.pop(tid)
        if not ok:
            run.tries[r] = run.tries.get(r, 0) + 1
            if run.tries[r] < TASK_TRIES:
                submit(run, r)
                hand_out()
                continue
            res = _Failed(f"a task failed {TASK_TRIES} times: {res!r}"[:300])
        if r < 0 and isinstance(res, _Failed):
            end(run, "failed", res.note)
        elif r < 0:
            note = _budgets(ctx, run, res)
            if note:
                end(run, "pruned", note)
            else:
                run.gains = res["gains"]
                submit(run, 0)
        else:
            run.ahead[r] = res
            while not run.ended and run.done_rounds in run.ahead:
                _count(ctx, run, run.ahead.pop(run.done_rounds), end)
            if not run.ended and run.submitted == run.done_rounds:
                submit(run, run.done_rounds)
        hand_out()


@dataclass
class _Failed:
    """A task that failed every try (a round flown ahead fails the trial when its turn comes)."""

    note: str


def _count(ctx: _Context, run: _Run, res: Any, end: Callable[[_Run, str, str], None]) -> None:
    """Count a trial's next round: its score when it was the last, else prune it or go on."""
    if isinstance(res, _Failed):
        end(run, "failed", res.note)
        return
    run.rec.rmses += [x for x, _ in res]
    run.rec.not_completed += [n for _, n in res if n]
    run.done_rounds += 1
    median = float(np.median(run.rec.rmses))
    if run.done_rounds == len(ctx.rounds):
        run.rec.median_rmse = median
        n, flown = len(run.rec.not_completed), len(run.rec.rmses)
        end(run, "complete", f"{n} of {flown} flights not completed" if n else "")
        return
    step = len(run.rec.rmses)
    run.trial.report(median, step)
    run.values[step] = median
    if ctx.prune and ctx.study.pruner.prune(
        _EarlierBatches(ctx.study, run.batch),  # type: ignore[arg-type]
        _Progress(run.values),  # type: ignore[arg-type]
    ):
        total = sum(len(x) for x in ctx.rounds)
        end(run, "pruned", f"pruned after {step} of {total} flights "
            f"(running median {median:.4f} m)")  # fmt: skip


def _budgets(ctx: _Context, run: _Run, res: dict[str, Any]) -> str:
    """Record the budgets; why the design may not fly (empty: it flies)."""
    if "error" in res:
        run.trial.set_constraint("synthesis", 1.0)
        return str(res["error"])
    run.rec.gain_budget, run.rec.noise_budget = res["gain_budget"], res["noise_budget"]
    over_gain = run.rec.gain_budget / ctx.max_gain - 1.0
    run.trial.set_constraint("gain", over_gain)
    over_noise = -1.0 if ctx.max_noise is None else run.rec.noise_budget / ctx.max_noise - 1.0
    run.trial.set_constraint("noise", over_noise)
    if over_gain > 1e-9:  # 1e-9 of slack: a radius searched up to the budget
        return f"over the gain budget ({run.rec.gain_budget:.1f} > {ctx.max_gain:g})"
    if over_noise > 0:
        return f"over the noise budget ({run.rec.noise_budget:.2f} > {ctx.max_noise:g} rad/s)"
    return ""


def _tell(ctx: _Context, run: _Run, state: str, note: str) -> None:
    rec, t = run.rec, run.trial
    rec.state, rec.note = state, note
    if state != "complete":
        rec.median_rmse = math.inf
    t.set_user_attr("record", rec.record())
    t.set_user_attr("rmses", rec.rmses)
    states = optuna.trial.TrialState
    if state == "complete":
        ctx.study.tell(t, rec.median_rmse)
    else:
        ctx.study.tell(t, state=states.PRUNED if state == "pruned" else states.FAIL)
    if ctx.progress is not None:
        ctx.progress(rec)


def finished_trials(study: optuna.Study, family: str, trials: int | None = None) -> list[Trial]:
    """The study's finished trials (slots below ``trials``), the best first."""
    out = []
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    for ft in study.get_trials(deepcopy=False, states=done):
        r = ft.user_attrs.get("record")
        if r is None or (trials is not None and r["trial"] >= trials):
            continue
        rec = Trial(family, r["design"], r["gain_budget"], r["noise_budget_rad_s"],
                    r["median_tracking_rmse_m"], [], r["note"], list(r["not_completed"]),
                    slot=r["trial"], state=r["state"])  # fmt: skip
        rec.rmses = list(ft.user_attrs.get("rmses", []))
        out.append(rec)
    out.sort(key=lambda t: (t.median_rmse, _nan_last(t.gain_budget), t.slot))
    return out


def _nan_last(x: float) -> float:
    return math.inf if math.isnan(x) else x
