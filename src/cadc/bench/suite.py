"""The benchmarks of ``cadc bench`` and ``benchmarks/`` (timings live here, never in tests).

Every figure is a median (and a 99th percentile) over many repetitions, measured side by side in
one process; the machine is reported with the numbers. Optional peers (qpOASES through CasADi,
OSQP, proxsuite and the other qpsolvers backends, the CasADi/IPOPT nonlinear MPC) are skipped
with a note when their package is missing (``pip install 'cadc[bench]'``).
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from cadc._typing import FloatArray
from cadc.errors import SolverUnavailableError
from cadc.outer.daqp_c import c_interface_available
from cadc.outer.mpc import FlatnessMPC, MpcStatus
from cadc.outer.qp import available_backends
from cadc.scenario import Scenario, load_scenario
from cadc.settings import MpcSettings


def machine_info() -> dict[str, Any]:
    """CPU model and core count (and the Python and numpy versions)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count() or 1,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def _stats(samples_s: list[float] | FloatArray) -> dict[str, float]:
    us = np.asarray(samples_s) * 1e6
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "n": int(us.size)}


def replan_sequence(settings: MpcSettings, scenario: Scenario) -> list[tuple[float, FloatArray]]:
    """The re-plan instants and initial conditions of the scenario's receding horizon.

    The MPC is run on its own plan (``initial_condition = "plan"``) from the initial state; the
    benchmark replays these re-plans, so consecutive solves differ as they do in flight.
    """
    mpc = FlatnessMPC(settings, scenario.vehicle, scenario.reference)
    x0 = scenario.initial_state()
    out = []
    n = round(scenario.duration / settings.replan_interval)
    for k in range(n):
        t = k * settings.replan_interval
        sigma0 = mpc.initial_condition(t, x0, scenario.vehicle.hover_thrust)
        out.append((t, sigma0.copy()))
        mpc.step(t, x0, scenario.vehicle.hover_thrust)
    return out


class _ReplanRunner:
    """One backend's MPC replaying a recorded re-plan sequence, timed a pass at a time.

    One re-plan = previous plan at t (initial condition) + vector update + solve + plan.
    """

    def __init__(
        self,
        scenario: Scenario,
        solver: str,
        settings: MpcSettings,
        seq: list[Any],
        daqp_interface: str = "auto",
    ) -> None:
        self.mpc = FlatnessMPC(
            settings, scenario.vehicle, scenario.reference, solver=solver,
            daqp_interface=daqp_interface,
        )  # fmt: skip
        self.x0, self.thrust = scenario.initial_state(), scenario.vehicle.hover_thrust
        self.mpc.step(0.0, self.x0, self.thrust)  # setup, warm
        self.seq = seq
        self.times: list[float] = []
        #: [s] DAQP's own clock of each timed re-plan's solve (the fused path; else empty)
        self.daqp_times: list[float] = []
        self.plans: list[Any] = []

    def run_pass(self, timed: bool = True) -> None:
        mpc, x0, thrust = self.mpc, self.x0, self.thrust
        record = timed and not self.plans
        clock = time.perf_counter
        for t, sigma0 in self.seq:
            start = clock()
            mpc.initial_condition(t, x0, thrust)  # from the previous plan (timed, then replaced
            res = mpc.solve(t, sigma0)  # by the recorded one so every backend sees one sequence)
            mpc.plan = res.plan
            if timed:
                self.times.append(clock() - start)
                own = mpc.daqp_solve_time
                if own is not None and res.status is MpcStatus.OPTIMAL:
                    self.daqp_times.append(own)
            if record:
                self.plans.append(res.plan if res.status is MpcStatus.OPTIMAL else None)


def bench_replan(
    scenario: Scenario,
    solver: str = "daqp",
    repeats: int = 200,
    settings: MpcSettings | None = None,
) -> tuple[dict[str, float], list[Any]]:
    """One backend's re-plan timing statistics [us] and the plans of the first pass."""
    settings = settings or scenario.mpc
    runner = _ReplanRunner(scenario, solver, settings, replan_sequence(settings, scenario))
    for _ in range(repeats):
        runner.run_pass()
    return _stats(runner.times), runner.plans


def _plan_difference(a: list[Any], b: list[Any], horizon: float) -> float:
    worst = 0.0
    for pa, pb in zip(a, b, strict=True):
        if pa is None or pb is None:
            return float("inf")
        for t in np.linspace(pa.t0, pa.t0 + horizon, 61):
            worst = max(worst, float(np.abs(pa.evaluate(t)[:3, 0] - pb.evaluate(t)[:3, 0]).max()))
    return worst


def bench_backends(
    scenario: Scenario, repeats: int, settings: MpcSettings | None = None
) -> tuple[dict[str, dict[str, float]], dict[str, str]]:
    """Every available backend on the same QP sequence; plans checked against DAQP's.

    ``daqp_python`` is DAQP through its Python layer (the re-plan in several calls), measured
    when the C interface makes the default a single compiled call.
    The backends take turns of ten passes over the sequence (the slowest solvers one pass, a
    tenth of the work), so that a slow spell of the machine falls on all of them alike and the
    ratios are side by side. Each turn starts with an untimed pass that warms the caches the
    previous backend used, so the figures are those of a control loop's steady state.
    """
    settings = settings or scenario.mpc
    seq = replan_sequence(settings, scenario)
    notes: dict[str, str] = {}
    runners: dict[str, tuple[_ReplanRunner, int]] = {}
    names = available_backends()
    if c_interface_available():  # DAQP through its Python layer: the re-plan without fusing
        names.insert(1, "daqp_python")
    for name in names:
        try:
            solver, interface = ("daqp", "python") if name == "daqp_python" else (name, "auto")
            runner = _ReplanRunner(scenario, solver, settings, seq, interface)
        except SolverUnavailableError as exc:
            notes[name] = str(exc)
            continue
        fast = name in ("daqp", "daqp_python", "qpoases", "proxqp", "quadprog")
        runners[name] = (runner, 10 if fast else 1)
    for _ in range(max(repeats // 10, 1)):
        for runner, passes in runners.values():
            runner.run_pass(timed=False)  # warm the caches the previous backend used
            for _ in range(passes):
                runner.run_pass()
    ref_plans = runners["daqp"][0].plans
    out: dict[str, dict[str, Any]] = {}
    for name, (runner, _) in runners.items():
        diff = _plan_difference(ref_plans, runner.plans, settings.horizon)
        out[name] = {**_stats(runner.times), "max_plan_difference_m": diff}
        if runner.daqp_times and len(runner.daqp_times) == len(runner.times):
            own = np.asarray(runner.daqp_times)
            out[name]["daqp_solve"] = _stats(own)  # DAQP's own clock, the solve alone
            out[name]["overhead"] = _stats(np.asarray(runner.times) - own)  # the rest
    for missing in ("qpoases", "osqp", "proxqp"):
        if missing not in out and missing not in notes:
            notes[missing] = "not installed: pip install 'cadc[bench]'"
    return out, notes


def bench_inner_step(
    blocks: int = 300, steps: int = 100, controller: str = "chadc"
) -> dict[str, Any]:
    """One inner-loop step (plan evaluation, flatness maps, observer, control law, actuator chain,
    RK4 of the rigid body, logging) in the compiled kernel, and in the Python blocks; with
    ``controller`` ("chadc", "hinf-integral", "se3") as the inner loop."""
    from cadc.flat.plan import reference_at
    from cadc.models.plants import plant_work
    from cadc.sim.engine_numba import loop_data, run_segment, warm_up
    from cadc.sim.result import StepLog
    from cadc.sim.setup import build_inner_controller, build_plant, empty_world

    sc = load_scenario("paper-square").with_controller(controller)
    params = sc.vehicle
    mpc = FlatnessMPC(sc.mpc, params, sc.reference)
    x0 = sc.initial_state()
    plan = mpc.step(0.0, x0, params.hover_thrust).plan
    inner = build_inner_controller(sc.inner, params, sc.dt)
    inner.reset(x0, reference_at(plan, 0.0, params)[0])
    warm_up()
    n = blocks * steps
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    force[:, :] = (1.0, 1.0, 1.0)
    log = StepLog.empty(n)
    world = empty_world(1)
    data, state = loop_data(sc, inner, force, torque, world)
    pw = plant_work()
    data = data._replace(diverged_m=1e9, diverged_tilt=10.0)
    observer = getattr(inner, "observer", None)  # CHADC's starts from its reset; others: none
    s0, xi0 = state.s.copy(), (state.xi if observer is None else observer.xi).copy()
    per_step: list[float] = []
    # two passes over the log, the second timed: a step's first write to a page of the log
    # faults it in, and what a fault costs depends on the machine's memory (with transparent
    # huge pages, a 2 MB page zeroed and perhaps compacted), not on the step; in a flight, the
    # log's pages are written once, as in the first pass
    for b in range(2 * blocks):
        k0 = (b % blocks) * steps
        state.s[:] = s0
        state.xi[:] = xi0
        start = time.perf_counter()
        run_segment(k0, k0 + steps, plan.breaks, plan.coeffs, 0, data, world, state, log, pw)
        if b >= blocks:
            per_step.append((time.perf_counter() - start) / steps)
    compiled = _stats(per_step)
    # the numpy engine's blocks, same work per step
    plant = build_plant(sc)
    py: list[float] = []
    x = plant.x
    for k in range(min(2000, n)):
        start = time.perf_counter()
        t = k * sc.dt
        x_ref, u_ref, _, _ = reference_at(plan, t, params)
        out = inner.step(x, x_ref, u_ref)
        x = plant.step(out.rotor_sq_applied, force[k], torque[k], sc.dt)
        py.append(time.perf_counter() - start)
    return {**compiled, "python": _stats(py)}


def bench_controller_update(steps: int = 5000, compiled: bool = True) -> dict[str, Any]:
    """:meth:`cadc.Controller.update` on paper-square against the rigid-body plant: per call
    [us], median and p99, the mean (re-plans amortised) and the re-plan calls on their own;
    with ``compiled`` the default path, and under ``"python"`` the Python blocks' median."""
    from cadc.controller import Controller
    from cadc.models.plants import RigidBodyPlant

    sc = load_scenario("paper-square")
    ctl = Controller.from_scenario(sc, compiled=compiled)
    plant = RigidBodyPlant(sc.plant_params(), sc.initial_state())
    force = np.array([1.0, 1.0, 1.0])
    torque = np.array([0.1, -0.1, 0.1])
    ctl.reset(0.0, plant.x)
    ctl.update(0.0, plant.x)  # warm
    per_call: list[float] = []
    replans: list[float] = []
    for k in range(1, steps + 1):
        x = plant.x
        start = time.perf_counter()
        cmd = ctl.update(k * sc.dt, x)
        elapsed = time.perf_counter() - start
        (replans if cmd.replanned else per_call).append(elapsed)
        plant.step(cmd.rotor_speeds_sq, force, torque, sc.dt)
    every = per_call + replans
    out: dict[str, Any] = {
        **_stats(every),
        "mean": float(np.mean(every) * 1e6),
        "replan": _stats(replans),
        "scenario": "paper-square",
    }
    if compiled:
        py = bench_controller_update(max(steps // 5, 1000), compiled=False)
        out["python"] = {k: py[k] for k in ("median", "p99", "mean", "n")}
    return out


def bench_replan_in_loop(name: str = "paper-square") -> dict[str, float]:
    """[us] one re-plan as the compiled closed loop makes it (the disturbance's rows, then
    :meth:`~cadc.outer.mpc.FlatnessMPC.step`, between two segments of the compiled inner loop):
    median and p99 over a whole flight of ``name``."""
    from cadc.sim.engine_numba import run_numba, warm_up
    from cadc.sim.result import StepLog
    from cadc.sim.setup import build_inner_controller
    from cadc.sim.simulator import flight_inputs

    class Timed(FlatnessMPC):
        times: list[float]

        def set_disturbance(self, d_hat: Any) -> None:
            self._t0 = time.perf_counter()
            super().set_disturbance(d_hat)

        def step(self, t: float, x: Any, thrust: float) -> Any:
            res = super().step(t, x, thrust)
            self.times.append(time.perf_counter() - self._t0)
            return res

    sc = load_scenario(name)
    warm_up()
    samples: list[float] = []
    for _ in range(2):  # the first flight loads what it calls; the second is timed
        mpc = Timed(sc.mpc, sc.vehicle, sc.reference, grid_dt=sc.dt)
        mpc.times = []
        inner = build_inner_controller(sc.inner, sc.vehicle, sc.dt)
        inputs = flight_inputs(sc)
        log = StepLog.empty(sc.n_steps, inputs.world.sensing)
        run_numba(sc, mpc, inner, inputs.force, inputs.torque, log, None, inputs.world)
        samples = mpc.times[1:]  # the first re-plan starts the flight
    return _stats(samples)


def bench_closed_loop(name: str = "paper-square", repeats: int = 3) -> dict[str, Any]:
    """Real-time factor of a whole closed-loop run (compiled engine), median of ``repeats``."""
    from cadc.sim import simulate

    sc = load_scenario(name)
    simulate(sc)  # warm: compile or load the kernel, synthesise nothing twice
    walls, rtf = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        r = simulate(sc)
        walls.append(time.perf_counter() - start)
        rtf.append(r.metrics["realtime_factor"])
    return {
        "scenario": name,
        "duration_s": sc.duration,
        "realtime_factor": float(np.median(rtf)),
        "realtime_factor_including_setup": float(sc.duration / np.median(walls)),
    }


def bench_closed_loops(
    names: tuple[str, ...] = ("paper-square", "windy-square"), repeats: int = 3
) -> dict[str, dict[str, Any]]:
    """:func:`bench_closed_loop` of several scenarios, their runs taking turns (same machine
    state for all: the real world's cost is read against the ideal world's)."""
    from cadc.sim import simulate

    scenarios = {n: load_scenario(n) for n in names}
    for sc in scenarios.values():
        simulate(sc)  # warm
    rtf: dict[str, list[float]] = {n: [] for n in names}
    walls: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(repeats):
        for n, sc in scenarios.items():
            start = time.perf_counter()
            r = simulate(sc)
            walls[n].append(time.perf_counter() - start)
            rtf[n].append(r.metrics["realtime_factor"])
    return {
        n: {
            "scenario": n,
            "duration_s": sc.duration,
            "realtime_factor": float(np.median(rtf[n])),
            "realtime_factor_including_setup": float(sc.duration / np.median(walls[n])),
        }
        for n, sc in scenarios.items()
    }


def bench_scaling(
    control_points: tuple[int, ...] = (10, 20, 40), repeats: int = 100
) -> list[dict[str, Any]]:
    """Re-plan time against the number of control points per output (paper's degree 7,
    uniform interior knots, continuity 2, convex-hull constraints with 4 knots per span)."""
    base = load_scenario("paper-step20")
    out = []
    for n in control_points:
        k = n - base.mpc.degree - 1
        knots = tuple(float(v) for v in np.linspace(0.0, 1.0, k + 2)[1:-1])
        settings = base.mpc.model_copy(update={"interior_knots": knots, "hull_refinement": 4})
        settings = MpcSettings(**settings.model_dump())
        mpc = FlatnessMPC(settings, base.vehicle, base.reference)
        stats, _ = bench_replan(base, "daqp", repeats, settings)
        out.append(
            {
                "control_points": n,
                "variables": int(mpc.A.shape[1]),
                "constraint_rows": int(mpc.A.shape[0]),
                "median_us": stats["median"],
                "p99_us": stats["p99"],
            }
        )
    return out


def bench_nmpc(quick: bool = False) -> dict[str, Any]:
    """The CasADi/IPOPT multiple-shooting NMPC on paper-step20, and cadc's closed loop on it."""
    from cadc.bench.nmpc import run_receding_horizon
    from cadc.sim import simulate

    sc = load_scenario("paper-step20")
    duration = 3.0 if quick else sc.duration
    run = run_receding_horizon(
        sc.vehicle, sc.reference, duration=duration, replan_interval=sc.mpc.replan_interval,
        horizon=sc.mpc.horizon, intervals=30,
    )  # fmt: skip
    ours = simulate(sc.model_copy(update={"duration": duration})).metrics
    return {
        **_stats(run.solve_times_s),
        "failures": run.failures,
        "position_rmse_m": run.position_rmse_m,
        "final_position_error_m": run.final_position_error_m,
        "max_pitch_deg": run.max_pitch_deg,
        "duration_s": duration,
        "cadc_position_rmse_m": ours["position_rmse_m"],
        "cadc_final_position_error_m": ours["final_position_error_m"],
        "cadc_mpc_solve_time_us": ours["mpc"]["solve_time_us"],
    }


def run_all(quick: bool = False, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every benchmark; the dictionary ``cadc bench --json`` writes."""
    say = progress or (lambda _msg: None)
    repeats = 20 if quick else 300
    result: dict[str, Any] = {"machine": machine_info(), "quick": quick, "notes": {}}
    say("MPC re-plan, paper configuration, all backends")
    paper = load_scenario("paper-step20")
    result["mpc_replan_us"], notes = bench_backends(paper, repeats)
    result["notes"].update(notes)
    say("MPC re-plan, cadc's default configuration")
    result["mpc_replan_default_us"], _ = bench_backends(load_scenario("smooth-step20"), repeats)
    say("inner-loop step")
    result["inner_step_us"] = bench_inner_step(blocks=30 if quick else 300)
    say("embedded controller, Controller.update")
    result["controller_update_us"] = bench_controller_update(steps=2000 if quick else 10000)
    say("re-plan in the compiled loop and through Controller.update")
    in_loop = bench_replan_in_loop()
    embedded = result["controller_update_us"]["replan"]
    result["replan_paths_us"] = {
        "in_loop": in_loop,
        "controller_update": embedded,
        "controller_over_loop": embedded["median"] / in_loop["median"],
    }
    say("closed loop, paper-square and windy-square in turns")
    loops = bench_closed_loops(repeats=1 if quick else 9)
    cl, windy = loops["paper-square"], loops["windy-square"]
    result["closed_loop_realtime_factor"] = cl["realtime_factor"]
    result["closed_loop"] = cl
    result["closed_loop_windy"] = windy
    say("scaling")
    result["scaling"] = bench_scaling(repeats=10 if quick else 100)
    say("nonlinear MPC peer (CasADi + IPOPT)")
    try:
        result["nmpc_ipopt_replan_us"] = bench_nmpc(quick)
    except SolverUnavailableError as exc:
        result["notes"]["nmpc_ipopt"] = str(exc)
    d = result["mpc_replan_us"]["daqp"]["median"]
    ratios: dict[str, float] = {}
    if "qpoases" in result["mpc_replan_us"]:
        ratios["qpoases_over_daqp"] = result["mpc_replan_us"]["qpoases"]["median"] / d
    if "nmpc_ipopt_replan_us" in result:
        ratios["nmpc_ipopt_over_daqp"] = result["nmpc_ipopt_replan_us"]["median"] / d
    ratios["windy_over_paper_realtime"] = windy["realtime_factor"] / cl["realtime_factor"]
    own = result["mpc_replan_us"]["daqp"].get("daqp_solve")
    if own is not None:  # the re-plan's work around DAQP's own solve, against that solve
        ratios["daqp_overhead_over_solve"] = (
            result["mpc_replan_us"]["daqp"]["overhead"]["median"] / own["median"]
        )
    result["ratios"] = ratios
    return result
