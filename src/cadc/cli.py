"""The ``cadc`` command line (docs/reference/cli.md). Thin: it parses, calls the library, prints.

A bad argument or scenario exits 2 with one line on standard error and writes nothing; a run
that went wrong at run time (diverged, non-finite state) exits 1 after writing what it has.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.markup import escape

import cadc
from cadc.cli_support import LazyProgress, staging
from cadc.errors import CadcError

if TYPE_CHECKING:
    from cadc.crane_scenario import CraneScenario

# Arrow's default allocator, mimalloc, commits its arenas up front: ~16 MB resident in `cadc run`
# for the few hundred kB the Parquet writer asks of it; malloc holds what is used
# (benchmarks/outputs.py, cadc run's peak). Read when pyarrow is first imported, after this.
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

app = typer.Typer(
    name="cadc",
    help="Constrained anti-disturbance control of quadrotors (flatness MPC + CHADC).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True)
# wide enough for the result tables when the output goes to a file or a pipe
out = Console(width=None if sys.stdout.isatty() else 160, markup=False)  # text as it is


class Controller(StrEnum):
    chadc = "chadc"
    hinf_integral = "hinf-integral"
    se3 = "se3"  # flies (cadc run); its gains are a table, not synthesised (synth, tune: exit 2)


class RunController(StrEnum):  # cadc run: the quadrotor's, and the crane's baseline
    chadc = "chadc"
    hinf_integral = "hinf-integral"
    se3 = "se3"
    integral_lqr = "integral-lqr"  # a quadrotor scenario: exit 2


class LogFormat(StrEnum):
    parquet = "parquet"
    csv = "csv"
    none = "none"


class AnimationFormat(StrEnum):
    mp4 = "mp4"
    gif = "gif"


class Engine(StrEnum):
    compiled = "compiled"
    numpy = "numpy"
    python = "python"  # alias of numpy


def _fail(message: str, code: int = 2) -> typer.Exit:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


@contextmanager
def _errors() -> Iterator[None]:
    """CadcError -> one line on stderr and exit status 2 (no traceback)."""
    try:
        yield
    except CadcError as exc:
        raise _fail(str(exc)) from None
    except OSError as exc:
        if exc.strerror is None:  # not a file's error (a closed connection, say): its own words
            raise _fail(f"{type(exc).__name__}: {exc}") from None
        raise _fail(f"{exc.filename or ''}: {exc.strerror}".strip(": ")) from None


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cadc {cadc.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Constrained anti-disturbance control of quadrotors."""


@app.command()
def scenarios() -> None:
    """List the built-in scenarios, then the campaigns and the campaign sets, a line each."""
    from cadc.campaign import builtin_campaigns
    from cadc.campaigns import SETS
    from cadc.scenario import builtin_scenarios

    with _errors():
        sets = {name: "cadc tune: " + ", ".join(names) for name, names in SETS.items()}
        groups = {"": builtin_scenarios(), "campaigns:": builtin_campaigns(), "sets:": sets}
    width = max(len(n) for items in groups.values() for n in items)
    for head, items in groups.items():
        typer.echo(f"\n{head}" if head else "", nl=bool(head))
        for name, desc in items.items():
            typer.echo(f"{name:<{width}}  {desc}")


@app.command()
def run(
    scenario: str = typer.Argument(..., help="A built-in scenario name or a TOML file."),
    controller: RunController | None = typer.Option(
        None,
        "--controller",
        "-c",
        help="Override the scenario's inner.controller (a crane: chadc or integral-lqr).",
    ),
    out_dir: Path = typer.Option(Path("cadc-out"), "--out", "-o", help="Output folder."),
    engine: Engine = typer.Option(Engine.compiled, "--engine", help="Simulation engine."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write PNG figures."),
    log: LogFormat = typer.Option(
        LogFormat.parquet, "--log", help="Log file: log.parquet, log.csv, or none."
    ),
    log_every: int = typer.Option(
        1, "--log-every", min=1, help="Log every N-th inner step (1: every step)."
    ),
    no_csv: bool = typer.Option(
        False, "--no-csv", help="Write no log (same as --log none; kept for old scripts)."
    ),
    report: bool = typer.Option(
        False, "--report", help="Write report.html: metrics, interactive plots, the scenario."
    ),
    animate: bool = typer.Option(False, "--animate", help="Write an animation of the flight."),
    animate_format: AnimationFormat = typer.Option(
        AnimationFormat.mp4, "--animate-format", help="flight.mp4 or flight.gif."
    ),
    animate_seconds: float | None = typer.Option(
        None, "--animate-seconds", min=0.05, help="Video length [s] (default: flight, ≤ 20 s)."
    ),
    animate_fps: float = typer.Option(20.0, "--animate-fps", min=1.0, help="Frames per second."),
) -> None:
    """Run a scenario: write metrics.json, the log, figures (a report, an animation) to --out.

    A crane scenario (system = "crane") writes metrics.json, its log and crane.png.
    """
    from cadc.crane_scenario import CraneScenario
    from cadc.scenario import load_any_scenario
    from cadc.sim.simulator import simulate

    bar = LazyProgress(err)
    with _errors():
        sc = load_any_scenario(scenario)
        if isinstance(sc, CraneScenario):
            log_format = None if log is LogFormat.none or no_csv else log.value
            name = None if controller is None else controller.value
            if name not in (None, "chadc", "integral-lqr"):
                raise CadcError(
                    f"{sc.name}: --controller {name}: a crane flies chadc or integral-lqr"
                )
            if report or animate:
                raise CadcError(
                    f"{sc.name}: --report and --animate draw quadrotor flights; a crane run "
                    "writes metrics.json, its log and crane.png"
                )
            return _run_crane(sc, name, out_dir, engine, figures, log_format, log_every)
        if controller is RunController.integral_lqr:
            raise CadcError(
                f"{sc.name}: --controller integral-lqr is the crane's baseline; a quadrotor "
                "flies chadc, hinf-integral or se3"
            )
        if figures:  # imported now, its pages are shared with the process that draws them
            import cadc.report.plots  # noqa: F401
        log_format = None if log is LogFormat.none or no_csv else log.value
        with staging(out_dir) as stage:
            from cadc.report.outputs import write_run_outputs
            from cadc.sim.logfile import ParquetStream

            # log.parquet is written while the flight runs (a thread on the second core)
            stream = (
                ParquetStream(stage / "log.parquet", log_every) if log_format == "parquet" else None
            )
            try:
                result = simulate(
                    sc,
                    controller=controller.value if controller else None,
                    engine=engine.value,
                    progress=bar.callback(sc.name),
                    log_stream=stream,
                )
            except BaseException:
                if stream is not None:
                    stream.discard()
                raise
            finally:
                bar.close()
            # metrics.json, the figures (in two processes), the log (closed, or written now)
            write_run_outputs(
                result,
                stage,
                log=log_format,
                log_every=log_every,
                figures=figures,
                bound_deg=sc.mpc.max_tilt_deg,
                wind=sc.wind,
                log_stream=stream,
            )
            if report:
                from cadc.report.html import scenario_to_toml, write_flight_report

                write_flight_report(
                    result, stage / "report.html", scenario_to_toml(sc), sc.mpc.max_tilt_deg
                )
            if animate:
                from cadc.report.animate import write_animation

                plant = sc.plant_params()
                write_animation(
                    result,
                    stage / f"flight.{animate_format.value}",
                    fps=animate_fps,
                    seconds=animate_seconds,
                    mass=plant.mass,
                    arm_length=plant.arm_length,
                )
    m = result.metrics
    out.print(
        f"{m['scenario']} ({m['controller']}): {m['status']}; position RMSE "
        f"{m['position_rmse_m']:.3f} m, tracking RMSE {m['tracking_rmse_m']:.3f} m, max pitch "
        f"{m['attitude_max_deg']['pitch']:.1f}°, MPC {m['mpc']['solves']} solves / "
        f"{m['mpc']['failures']} failures, {m['realtime_factor']:.0f}x real time -> {out_dir}",
        highlight=False,
    )
    if not result.ok:
        raise _fail(result.message, code=1)


def _run_crane(
    sc: CraneScenario,
    controller: str | None,
    out_dir: Path,
    engine: Engine,
    figures: bool,
    log_format: str | None,
    log_every: int,
) -> None:
    """``cadc run`` of a crane scenario (:mod:`cadc.sim.crane`, :mod:`cadc.report.crane`)."""
    from cadc.report.crane import write_crane_outputs
    from cadc.sim.crane import fly_crane

    flight = fly_crane(sc, controller, "numpy" if engine is Engine.python else engine.value)
    with staging(out_dir) as stage:
        write_crane_outputs(flight, stage, log=log_format, log_every=log_every, figures=figures)
    m = flight.metrics
    out.print(
        f"{m['scenario']} ({m['controller']}): {m['status']}; tracking RMSE "
        f"{m['tracking_rmse_m']:.3f} m, to the plan {m['plan_rmse_m']:.3f} m, largest swing "
        f"{m['max_swing_deg']:.2f}° (limit {m['swing_limit_deg']:g}°), MPC {m['mpc']['solves']} "
        f"solves / {m['mpc']['failures']} failures, {m['realtime_factor']:.0f}x real time "
        f"-> {out_dir}",
        highlight=False,
    )
    if not flight.ok:
        raise _fail(flight.message, code=1)


@app.command()
def reproduce(
    out_dir: Path = typer.Option(Path("results"), "--out", "-o", help="Output folder."),
    engine: Engine = typer.Option(Engine.compiled, "--engine", help="Simulation engine."),
    report: bool = typer.Option(
        False, "--report", help="Also write report.html: every figure and the summary, one page."
    ),
) -> None:
    """Run the paper's section 6 and the smooth steps; write the figures and summary.json."""
    from cadc.report import plots
    from cadc.report.reproduce import reproduce_figures, run_studies, square_event_times, summary

    bar = LazyProgress(err)
    start = time.perf_counter()
    with _errors():
        try:
            res = run_studies(on_run=bar.update, engine=engine.value)
        finally:
            bar.close()
        events = square_event_times()
        with staging(out_dir) as stage:
            figs = reproduce_figures(res, events)
            for name, draw, _ in figs:
                plots.save(draw(), stage / name)
            doc = summary(res)
            doc["wall_time_s"] = time.perf_counter() - start
            from cadc.sim.result import to_json

            (stage / "summary.json").write_text(to_json(doc) + "\n", encoding="utf-8")
            if report:
                from cadc.report.html import write_summary_report

                write_summary_report(
                    [stage / name for name, _, _ in figs],
                    doc,
                    stage / "report.html",
                    title="cadc reproduce: the paper's section 6 and the smooth steps",
                    captions={name: cap for name, _, cap in figs},
                )
    from cadc.report.console import print_summary

    print_summary(out, res)
    also = " and report.html" if report else ""
    out.print(
        f"wrote fig03..fig13, pareto.png, summary.json{also} to {out_dir} "
        f"in {doc['wall_time_s']:.1f} s"
    )
    bad = [k for k, r in res.items() if not r.ok]
    if bad:
        raise _fail(f"runs that did not complete: {', '.join(bad)}", code=1)


_HELP = {
    "decay": "Feedback pole region Re(s) <= -DECAY [1/s] (CHADC 1, baseline 0.5).",
    "radius": "Feedback pole region |s| <= RADIUS [1/s] (CHADC 12, baseline 5).",
    "trans": "CHADC: region DECAY RADIUS [1/s] of the d_x, d_y, d_z observer eigenvalues.",
    "rot": "CHADC: region DECAY RADIUS [1/s] of the d_phi, d_theta, d_psi observer eigenvalues.",
    "slack": "Baseline: slack above its smallest γ spent on smaller gains.",
    "campaign": "Training campaigns or sets (built-in names or files); repeatable.",
    "noise": "Noise budget [rad/s] (hover rotor-speed noise RMS), where sensors are noisy.",
    "val": "Validation flights per campaign for each best design (0: none).",
    "fam": "Family: chadc, hinf-integral, se3; repeatable (same trials, same flights).",
    "seed": "Draw training campaign i from root seed SEED + i (default: the files' seeds).",
    "batch": "Trials drawn together (the designs depend on it, not on --workers).",
    "prune": "Prune trials by the median rule after each round of flights.",
    "vset": "Validation campaigns or sets; repeatable.",
    "storage": "Optuna storage URL (default: sqlite:///OUT/tune.db); a shared database.",
    "workers": "Local worker processes (default: all cores; 1: this process).",
    "scheduler": "Dask scheduler tcp://host:port (default: $DASK_SCHEDULER_ADDRESS, else local).",
    "tout": "Output folder: record.json, FAMILY.toml, tune.db.",
    "cval": "Flights of each validation campaign, every design on each.",
    "rob": "Flights of robustness-square (the first N of its 1000; 0: none).",
    "cstorage": "The search's Optuna storage URL (default: the one in record.json).",
    "cout": "Output folder: contest.json, contest.md, figures/ (default: FOLDER).",
}


@app.command()
def synth(
    mass: float = typer.Option(0.5, "--mass", help="Vehicle mass [kg]."),
    gamma: float = typer.Option(0.8, "--gamma", help="H∞ level γ of Theorem 5.1."),
    lam: float = typer.Option(2.0, "--lam", help="λ of Theorem 5.1."),
    controller: Controller = typer.Option(Controller.chadc, "--controller", "-c"),
    integral_weight: float = typer.Option(0.3, "--integral-weight", help="Baseline only: w."),
    decay: float | None = typer.Option(None, "--decay", help=_HELP["decay"]),
    radius: float | None = typer.Option(None, "--radius", help=_HELP["radius"]),
    observer_translational: tuple[float, float] | None = typer.Option(
        None, "--observer-translational", help=_HELP["trans"]
    ),
    observer_rotational: tuple[float, float] | None = typer.Option(
        None, "--observer-rotational", help=_HELP["rot"]
    ),
    gamma_slack: float = typer.Option(0.1, "--gamma-slack", help=_HELP["slack"]),
    out_file: Path | None = typer.Option(None, "--out", "-o", help="Write a gains TOML file."),
) -> None:
    """Solve the LMIs of Theorem 5.1 (or the baseline's); print and optionally save the gains."""
    from cadc.inner.synthesis import format_report, save_gains
    from cadc.tune.command import synthesize_named

    with _errors():
        gains = synthesize_named(
            controller.value,
            mass,
            gamma=gamma,
            lam=lam,
            integral_weight=integral_weight,
            decay=decay,
            radius=radius,
            observer_translational=observer_translational,
            observer_rotational=observer_rotational,
            gamma_slack=gamma_slack,
        )
        typer.echo(format_report(gains))
        if out_file is not None:
            save_gains(out_file, gains, command=" ".join(["cadc", *sys.argv[1:]]))
            typer.echo(f"wrote {out_file}")


@app.command()
def tune(
    controller: list[Controller] = typer.Option(["chadc"], "--controller", "-c", help=_HELP["fam"]),
    campaign: list[str] = typer.Option(["training"], "--campaign", help=_HELP["campaign"]),
    flights: int = typer.Option(2, "--flights", help="Flights per campaign per trial."),
    seed: int | None = typer.Option(None, "--seed", help=_HELP["seed"]),
    trials: int = typer.Option(48, "--trials", help="Trials per family (designs searched)."),
    batch: int = typer.Option(8, "--batch", help=_HELP["batch"]),
    search_seed: int = typer.Option(0, "--search-seed", help="Seed of the sampler."),
    sampler: str = typer.Option("tpe", "--sampler", help="tpe, random or cmaes."),
    prune: bool = typer.Option(True, "--prune/--no-prune", help=_HELP["prune"]),
    max_gain: float = typer.Option(154.0, "--max-gain", help="Gain budget: largest |K| entry."),
    max_noise: float | None = typer.Option(None, "--max-noise", help=_HELP["noise"]),
    validate: list[str] = typer.Option(["validation"], "--validate", help=_HELP["vset"]),
    validate_flights: int = typer.Option(0, "--validate-flights", help=_HELP["val"]),
    storage: str | None = typer.Option(None, "--storage", help=_HELP["storage"]),
    study: str = typer.Option("cadc-tune", "--study", help="Study name prefix (+ -FAMILY)."),
    workers: int | None = typer.Option(None, "--workers", help=_HELP["workers"]),
    scheduler: str | None = typer.Option(None, "--scheduler", help=_HELP["scheduler"]),
    out_dir: Path = typer.Option(Path("cadc-tune"), "--out", "-o", help=_HELP["tout"]),
) -> None:
    """Search each family's design under the budgets on the training set (Optuna; resumable)."""
    from cadc.tune.command import run_tune

    opts = dict(locals()) | {"out": out_dir}
    with _errors():
        _, found = run_tune(opts, command=" ".join(["cadc", *sys.argv[1:]]), echo=out.print)
    if not found:
        raise _fail(f"a family found no design within the budgets (every trial: {out_dir})", 1)


@app.command()
def contest(
    folder: Path = typer.Argument(..., help="A finished search: cadc tune's --out folder."),
    validate_flights: int = typer.Option(100, "--validate-flights", help=_HELP["cval"]),
    robustness_flights: int = typer.Option(200, "--robustness-flights", help=_HELP["rob"]),
    storage: str | None = typer.Option(None, "--storage", help=_HELP["cstorage"]),
    workers: int | None = typer.Option(None, "--workers", help=_HELP["workers"]),
    scheduler: str | None = typer.Option(None, "--scheduler", help=_HELP["scheduler"]),
    out_dir: Path | None = typer.Option(None, "--out", "-o", help=_HELP["cout"]),
) -> None:
    """The contest of a search's chosen designs: Pareto fronts, generalisation, paired verdicts."""
    from cadc.report.contest import run_contest

    with _errors():
        run_contest(dict(locals()) | {"out": out_dir}, echo=out.print)


@app.command()
def campaign(
    source: str = typer.Argument(..., help="A campaign TOML file or a built-in name."),
    flights: int | None = typer.Option(None, "--flights", help="Override the file's flights."),
    workers: int | None = typer.Option(
        None, "--workers", help="Local worker processes (default: all cores; 1: this process)."
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        help="Dask scheduler tcp://host:port (default: $DASK_SCHEDULER_ADDRESS, else local).",
    ),
    out_dir: Path = typer.Option(Path("cadc-campaign"), "--out", "-o", help="Output folder."),
    resume: bool = typer.Option(False, "--resume", help="Complete a campaign started in --out."),
    flight: int | None = typer.Option(None, "--flight", help="Re-fly flight K alone."),
    logs: bool = typer.Option(False, "--logs", help="Per-flight logs in --out/logs."),
) -> None:
    """Fly a Monte Carlo campaign: flights.parquet, summary.json, figures, report.html."""
    from cadc.campaign import flight_rows, load_campaign, run_campaign, summarize
    from cadc.sim.result import to_json

    with _errors():
        plan = load_campaign(source, flights=flights)
        if flight is not None:
            flight_rows(plan, flight, out_dir)
            out.print(f"flight {flight}: rows written to {out_dir / 'flights.parquet'}")
            return
        from cadc.report.progress import FlightsBar

        bar = FlightsBar(plan.flights, plan.campaign.name, err)
        try:
            outcome = run_campaign(
                plan,
                out_dir,
                workers=workers,
                scheduler=scheduler,
                resume=resume,
                logs=logs,
                progress=bar.update,
            )
        except KeyboardInterrupt:
            bar.close()
            raise _fail(
                f"interrupted: the finished batches are in {out_dir / 'parts'}; "
                f"run the same command with --resume to complete the campaign",
                code=130,
            ) from None
        finally:
            bar.close()
        if outcome.table is None:
            raise _fail(
                f"{len(outcome.lost)} flights lost with their workers ({outcome.lost_message}); "
                f"the finished batches are in {out_dir / 'parts'}: run again with --resume",
                code=1,
            )
        doc = summarize(outcome.table, plan.controllers, plan.campaign.seed)
        doc["wall_time_s"] = outcome.wall_s
        doc["where"] = outcome.where
        (out_dir / "summary.json").write_text(to_json(doc) + "\n", encoding="utf-8")
        from cadc.report.campaign import write_figures, write_report

        write_figures(outcome.table, plan.controllers, out_dir)
        name, seed = plan.campaign.name, plan.campaign.seed
        write_report(outcome.table, doc, plan.controllers, name, out_dir / "report.html", seed)
    out.print(doc["verdict"], highlight=False)
    out.print(
        f"{plan.flights} flights ({outcome.flown} flown now, {outcome.skipped} resumed) on "
        f"{outcome.where} in {outcome.wall_s:.1f} s -> {out_dir}",
        highlight=False,
    )


@app.command()
def bench(
    quick: bool = typer.Option(
        False, "--quick", help="Few repetitions (seconds, for a smoke test)."
    ),
    json_file: Path | None = typer.Option(None, "--json", help="Write the results as JSON."),
) -> None:
    """Benchmarks: MPC re-plan per QP backend, the NMPC peer, inner step, closed loop, scaling."""
    from cadc.bench.suite import run_all
    from cadc.sim.result import to_json

    with _errors():
        res = run_all(quick=quick, progress=lambda msg: err.print(f"[dim]bench:[/] {escape(msg)}"))
    from cadc.report.console import print_bench

    print_bench(out, res)
    if json_file is not None:
        with _errors():
            json_file.parent.mkdir(parents=True, exist_ok=True)
            json_file.write_text(to_json(res) + "\n", encoding="utf-8")
        out.print(f"wrote {json_file}")


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)
