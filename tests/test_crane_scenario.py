"""Crane scenario files (``system = "crane"``): they load, bad input names its key, every setting
reaches the block it sets, the verdict is true, and ``cadc run`` flies them."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cadc import ConfigError
from cadc.cli import app
from cadc.crane_scenario import CraneScenario, GustWind, StepWind
from cadc.flatsys import CompositeController, GantryCrane, IntegralController, integral_lqr
from cadc.flatsys.mpc import FlatMpcSettings
from cadc.report.crane import crane_log_columns
from cadc.scenario import builtin_scenarios, load_any_scenario, load_scenario
from cadc.sim import crane as sim_crane
from cadc.sim.crane import build_controller, crane_verdict, fly_crane, rope_tension
from cadc.sim.flatsys import FlatRun, rk4

runner = CliRunner()

SHORT = """\
system = "crane"
name = "short"
duration = {duration}

[reference]
times = [0.0, 1.0]
points = [[0.0, -3.0], [0.5, -3.0]]

[inner]
controller = "{controller}"

[[wind]]
kind = "step"
start = 0.2
accel = {wind}
"""


def _short(tmp_path: Path, duration=1.0, controller="integral-lqr", wind=0.5, name="s.toml"):
    path = tmp_path / name
    path.write_text(SHORT.format(duration=duration, controller=controller, wind=wind))
    return path


def _raw(**changes):
    raw = {
        "system": "crane",
        "name": "t",
        "duration": 2.0,
        "reference": {"times": [0.0, 1.0], "points": [[0.0, -3.0], [1.0, -3.0]]},
    }
    return {**raw, **changes}


# -- loading ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["crane-transfer", "crane-gusts"])
def test_the_crane_builtins_load_as_crane_scenarios(name):
    sc = load_any_scenario(name)
    assert isinstance(sc, CraneScenario) and sc.name == name
    assert sc.description == builtin_scenarios()[name] and sc.description.startswith("crane: ")
    assert sc.dt == 0.001 and sc.n_steps == 16000 and sc.inner.controller == "chadc"


def test_a_quadrotor_loader_refuses_a_crane_file_naming_its_system():
    with pytest.raises(ConfigError, match=r"^crane-transfer: system = 'crane': a crane scenario"):
        load_scenario("crane-transfer")


def test_a_quadrotor_scenario_may_say_its_system(tmp_path):
    text = load_any_scenario("paper-step20")
    path = tmp_path / "q.toml"
    source = Path(__file__).parents[1] / "src/cadc/scenarios/paper-step20.toml"
    path.write_text('system = "quadrotor"\n' + source.read_text())
    assert load_any_scenario(path) == text == load_scenario(path)


def test_an_unknown_system_is_named(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text('system = "boat"\nname = "x"\n')
    msg = f"{path}: system: unknown system 'boat': expected one of 'quadrotor', 'crane'"
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(path)
    assert str(exc.value) == msg


@pytest.mark.parametrize(
    ("changes", "culprit"),
    [
        ({"dt": 0.003}, "must be an integer multiple of dt"),
        ({"duration": 0.0001}, "must be at least one step"),
        ({"mpc": {"replan_interval": 7.0}}, "must not exceed mpc.horizon"),
        ({"mpc": {"interior_knots": [0.5, 0.2]}}, "mpc: interior_knots must increase"),
        ({"initial": {"rope": 0.5}}, "initial: the load starts 0.5 m below the rail"),
        ({"initial": {"swing_deg": 9.0}}, "initial.swing_deg (9.0) is beyond"),
        ({"crane": {"max_swing_deg": 95.0}}, "crane.max_swing_deg"),
        ({"inner": {"controller": "se3"}}, "inner.controller"),
        ({"inner": {"input_weight": [1.0, 0.0]}}, "inner.input_weight"),
        ({"inner": {"state_weight": [1.0] * 5}}, "inner.state_weight"),
        ({"wind": [{"kind": "step"}]}, "wind[0].accel: required key missing"),
        ({"wind": [{"kind": "step", "accel": 1.0, "start": 3, "stop": 2}]}, "stop (2.0) must be"),
        ({"wind": [{"kind": "breeze"}]}, "wind[0].kind: unknown kind 'breeze'"),
        ({"wind": [{"kind": "gust", "sigma": 1.0}]}, "wind[0].time_constant: required"),
        ({"reference": {"times": [1.0, 0.5], "points": [[0, -3], [0, -3]]}}, "times must incr"),
        ({"reference": {"times": [0.0], "points": [[0, -3], [0, -3]]}}, "same length"),
        ({"seed": 3}, "seed"),
        ({"reference": {"times": [0.0], "points": [[0, -0.5]]}}, "reference.points[0]: y = -0.5"),
    ],
)
def test_a_bad_crane_file_names_its_culprit(tmp_path, changes, culprit):
    import tomli_w

    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(_raw(**changes)))
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(path)
    assert str(exc.value).startswith(f"{path}: ") and culprit in str(exc.value)
    assert "\n" not in str(exc.value)


# -- the wind ---------------------------------------------------------------------------------


def test_step_wind_acts_on_its_half_open_window():
    t = np.array([0.0, 0.999, 1.0, 1.5, 2.0, 9.0])
    np.testing.assert_array_equal(
        StepWind(start=1.0, stop=2.0, accel=0.5).sample(t), [0, 0, 0.5, 0.5, 0, 0]
    )
    np.testing.assert_array_equal(StepWind(start=1.0, accel=-1).sample(t), [0, 0, -1, -1, -1, -1])


def test_gusts_follow_their_recursion_from_their_seed():
    g = GustWind(sigma=0.3, time_constant=0.7, seed=5)
    t = np.arange(50) * 0.01
    n = np.random.default_rng(5).standard_normal(50)
    a = math.exp(-0.01 / 0.7)
    want = [0.3 * n[0]]
    for i in range(1, 50):
        want.append(a * want[-1] + 0.3 * math.sqrt(1 - a * a) * n[i])
    np.testing.assert_allclose(g.sample(t), want, rtol=1e-12, atol=1e-15)
    assert not np.allclose(GustWind(sigma=0.3, time_constant=0.7, seed=6).sample(t), want)


def test_gusts_have_their_standard_deviation_and_correlation_time():
    w = GustWind(sigma=0.4, time_constant=0.5, seed=1).sample(np.arange(400_000) * 0.01)
    assert abs(w.std() / 0.4 - 1) < 0.05
    lag = 50  # one time constant
    rho = np.corrcoef(w[:-lag], w[lag:])[0, 1]
    assert abs(rho - math.exp(-1)) < 0.05


def test_the_wind_samples_sum_the_entries_on_the_inner_grid():
    sc = load_any_scenario("crane-gusts")
    assert isinstance(sc, CraneScenario)
    t = np.arange(sc.n_steps) * sc.dt
    want = sum(w.sample(t) for w in sc.wind)
    np.testing.assert_array_equal(sc.wind_samples()[:, 0], want)
    assert sc.wind_samples().shape == (16000, 1)


# -- wiring -----------------------------------------------------------------------------------


def test_every_table_reaches_its_block(monkeypatch):
    sc = CraneScenario.model_validate(
        _raw(
            dt=0.002,
            crane={"max_swing_deg": 5.0, "design_rope": 2.0, "gravity": 9.7},
            mpc={"horizon": 4.0, "replan_interval": 0.4, "hull_refinement": 3},
            inner={
                "controller": "chadc",
                "gamma": 0.9,
                "lam": 0.3,
                "decay": 0.6,
                "radius": 5,
                "observer_decay": 0.7,
                "observer_radius": 7.0,
            },
            initial={"trolley": 0.25, "rope": 2.5, "swing_deg": 2.0, "swing_rate_deg": 3.0},
            wind=[{"kind": "step", "accel": 0.4}],
        )
    )
    seen = {}

    def spy(system, mpc, controller, reference, duration, x0, disturbance, dt, engine):
        seen.update(system=system, mpc=mpc, ctl=controller, x0=x0, dt=dt, duration=duration)
        seen["engine"] = engine
        seen["d"] = [disturbance(t)[0] for t in (0.0, 0.5, 1.998, 5.0)]
        seen["ref"] = reference(np.array([0.5]))
        raise KeyboardInterrupt

    synth = {}

    def fake_synth(model, **kw):  # (no LMI solve: the solvers hang in mutmut's forked runs)
        synth.update(kw, model=model)
        K, _ = integral_lqr(model, np.eye(6), np.eye(2), np.eye(2))  # a stabilising K
        synth["gains"] = SimpleNamespace(K=K, L=np.array([[0.0, 0, 0, 0, 0, 2.5]]))
        return synth["gains"]

    monkeypatch.setattr(sim_crane, "simulate_flat", spy)
    monkeypatch.setattr(sim_crane, "synthesize_linear_chadc", fake_synth)
    with pytest.raises(KeyboardInterrupt):
        fly_crane(sc, engine="compiled")
    assert seen["engine"] == "compiled"
    crane = seen["system"]
    assert crane.params.max_swing_deg == 5.0 and crane.params.gravity == 9.7
    assert crane.params.design_rope == 2.0 and synth["model"].A[5, 2] == -9.7 / 2.0
    names = ("gamma", "lam", "decay", "radius", "observer_decay", "observer_radius")
    assert {k: synth[k] for k in names} == {
        "gamma": 0.9,
        "lam": 0.3,
        "decay": 0.6,
        "radius": 5.0,
        "observer_decay": 0.7,
        "observer_radius": 7.0,
    }
    s = seen["mpc"].settings
    assert (s.horizon, s.replan_interval, s.hull_refinement) == (4.0, 0.4, 3)
    assert isinstance(seen["ctl"], CompositeController)
    np.testing.assert_array_equal(seen["ctl"].K, synth["gains"].K)
    np.testing.assert_array_equal(seen["ctl"].L, synth["gains"].L)
    assert seen["dt"] == 0.002 and seen["duration"] == 2.0
    np.testing.assert_allclose(seen["x0"], [0.25, 2.5, math.radians(2), 0, 0, math.radians(3)])
    assert seen["d"] == [0.4, 0.4, 0.4, 0.4]  # held after the last sample
    np.testing.assert_allclose(seen["ref"], [[0.5, -3.0]])


def test_the_baseline_gets_the_scenario_s_weights():
    sc = CraneScenario.model_validate(
        _raw(
            inner={
                "controller": "integral-lqr",
                "state_weight": [5, 4, 3, 2, 1, 1],
                "input_weight": [2, 3],
                "integral_weight": [4, 1],
            }
        )
    )
    crane = GantryCrane(sc.crane.params())
    ctl = build_controller(sc, crane)
    K, Ki = integral_lqr(
        crane.linearisation(), np.diag([5.0, 4, 3, 2, 1, 1]), np.diag([2.0, 3]), np.diag([4.0, 1])
    )
    assert isinstance(ctl, IntegralController) and ctl.dt == sc.dt
    np.testing.assert_array_equal(ctl.K, K)
    np.testing.assert_array_equal(ctl.Ki, Ki)


def test_the_mpc_table_is_the_flat_mpc_s_settings():
    sc = CraneScenario.model_validate(_raw())
    assert sc.mpc.settings() == FlatMpcSettings()


# -- the verdict ------------------------------------------------------------------------------


def _run(n=10, dt=0.1):
    x = np.tile([0.0, 3.0, 0.0, 0.0, 0.0, 0.0], (n, 1))
    zeros2 = np.zeros((n, 2))
    return FlatRun(
        t=np.arange(n) * dt,
        x=x,
        x_ref=x.copy(),
        u=zeros2.copy(),
        sigma=np.zeros((n, 2, 5)),
        outputs=zeros2.copy(),
        reference=zeros2.copy(),
        d=np.zeros((n, 1)),
        d_hat=np.zeros((n, 1)),
        statuses=(),
    )


def test_a_flight_at_rest_completes():
    assert crane_verdict(GantryCrane(), _run()) == ("completed", "completed", 10)


@pytest.mark.parametrize(
    ("spoil", "why", "at"),
    [
        (lambda r: r.x.__setitem__((6, 3), np.nan), "the state or the input is not finite", 6),
        (lambda r: r.u.__setitem__((4, 0), np.inf), "the state or the input is not finite", 4),
        (lambda r: r.u.__setitem__((3, 1), 9.81), "the rope went slack (tension <= 0)", 3),
        (lambda r: r.x.__setitem__((7, 2), -math.pi / 2), "the load swung beyond 90 degrees", 7),
    ],
)
def test_the_verdict_names_the_first_step_that_went_wrong(spoil, why, at):
    run = _run()
    spoil(run)
    run.u[8, 1] = 50.0  # a later slack rope is not the first thing that went wrong
    assert crane_verdict(GantryCrane(), run) == (
        "diverged",
        f"diverged at t = {at / 10:.3f} s: {why}",
        at,
    )


def test_the_rope_tension_is_the_load_s_acceleration_along_the_rope():
    # independent: integrate the plant, differentiate the load's velocity numerically, and take
    # the force per unit mass the rope must supply: a_load - gravity - wind
    crane, dt = GantryCrane(), 1e-4
    x = np.array([0.0, 3.0, 0.3, 0.5, -0.2, -0.4])
    u, d = np.array([1.2, -0.7]), np.array([0.6])
    xs = [x]
    for _ in range(2):
        xs.append(rk4(crane.dynamics, 0.0, xs[-1], u, d, dt))
    v = [crane.state_to_flat(xi)[:, 1] for xi in xs]
    a_load = (v[2] - v[0]) / (2 * dt)
    rope_force = a_load - np.array([0.6, -crane.params.gravity])
    s, c = math.sin(xs[1][2]), math.cos(xs[1][2])
    along = -(rope_force @ np.array([s, -c]))  # pulls the load towards the trolley
    T = rope_tension(crane, xs[1][None, :], u[None, :], d[None, :])[0]
    assert T == pytest.approx(along, rel=1e-6)
    assert rope_force @ np.array([c, s]) == pytest.approx(0.0, abs=1e-6)  # no shear in a rope


# -- cadc run ---------------------------------------------------------------------------------


def test_cadc_run_flies_a_crane_and_writes_its_files(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(_short(tmp_path)), "--out", str(out), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("short (integral-lqr): completed; tracking RMSE ")
    assert sorted(p.name for p in out.iterdir()) == ["log.parquet", "metrics.json"]
    m = json.loads((out / "metrics.json").read_text())
    assert m["system"] == "crane" and m["status"] == "completed" and m["mpc"]["solves"] == 2
    log = pq.read_table(out / "log.parquet")
    assert log.column_names == crane_log_columns() and log.num_rows == 1000
    wind = log.column("wind_accel").to_numpy()
    assert wind[199] == 0.0 and wind[200] == 0.5
    x = log.column("x_load").to_numpy()
    plan = log.column("x_load_plan").to_numpy()
    trolley, rope, swing = (log.column(k).to_numpy() for k in ("x_trolley", "rope", "swing"))
    np.testing.assert_allclose(x, trolley + rope * np.sin(swing), rtol=0, atol=1e-12)
    assert m["tracking_rmse_m"] > 0 and x[-1] - plan[-1] > 0.05  # the wind pushes it ahead


@pytest.mark.parametrize("controller", ["chadc", "integral-lqr"])
def test_cadc_run_s_engines_fly_a_crane_alike(tmp_path, controller):
    out = {}
    for engine in ("numpy", "compiled"):
        args = ["run", str(_short(tmp_path, controller=controller)), "--engine", engine]
        res = runner.invoke(app, [*args, "--out", str(tmp_path / engine), "--no-figures"])
        assert res.exit_code == 0, res.output
        out[engine] = json.loads((tmp_path / engine / "metrics.json").read_text())
    for key in ("tracking_rmse_m", "plan_rmse_m", "max_swing_deg", "min_rope_tension"):
        assert out["compiled"][key] == pytest.approx(out["numpy"][key], rel=1e-10), key
    a, b = (pq.read_table(tmp_path / e / "log.parquet").to_pandas().to_numpy() for e in out)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11)


def test_cadc_run_of_a_crane_takes_controller_and_log_options(tmp_path):
    out = tmp_path / "o"
    args = ["run", str(_short(tmp_path)), "-c", "chadc", "--log", "csv", "--log-every", "10"]
    res = runner.invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["crane.png", "log.csv", "metrics.json"]
    assert json.loads((out / "metrics.json").read_text())["controller"] == "chadc"
    lines = (out / "log.csv").read_text().splitlines()
    assert len(lines) == 101 and lines[0].replace('"', "").split(",") == crane_log_columns()


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["-c", "se3"], "short: --controller se3: a crane flies chadc or integral-lqr"),
        (["-c", "hinf-integral"], "short: --controller hinf-integral: a crane flies chadc or"),
        (["--report"], "short: --report and --animate draw quadrotor flights"),
        (["--animate"], "short: --report and --animate draw quadrotor flights"),
    ],
)
def test_cadc_run_of_a_crane_refuses_what_it_cannot_do(tmp_path, args, msg):
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(_short(tmp_path)), *args, "--out", str(out)])
    assert res.exit_code == 2 and msg in res.output and not out.exists()


def test_a_quadrotor_refuses_the_crane_s_baseline(tmp_path):
    res = runner.invoke(app, ["run", "paper-step20", "-c", "integral-lqr", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert "paper-step20: --controller integral-lqr is the crane's baseline" in res.output


def test_a_crane_that_loses_its_load_exits_1_with_a_true_verdict(tmp_path):
    out = tmp_path / "o"
    path = _short(tmp_path, wind=80.0)
    res = runner.invoke(app, ["run", str(path), "--out", str(out), "--no-figures"])
    assert res.exit_code == 1, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["message"].startswith("diverged at t = 0.")
    assert m["message"] in res.output


def test_a_crane_file_without_its_system_is_told_to_say_it(tmp_path):
    import tomli_w

    raw = {k: v for k, v in _raw(crane={"max_swing_deg": 5.0}).items() if k != "system"}
    path = tmp_path / "nosys.toml"
    path.write_text(tomli_w.dumps(raw))
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(path)
    assert str(exc.value).endswith(' (a crane scenario? add system = "crane" at the top)')
    quadrotor = tmp_path / "q.toml"
    quadrotor.write_text('name = "q"\nduration = 1.0\n[mpc]\nhorizn = 3.0\n')
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(quadrotor)
    assert "add system" not in str(exc.value)


def test_simulate_refuses_a_crane_scenario_naming_what_flies_it():
    import cadc

    with pytest.raises(ConfigError, match=r"^simulate flies quadrotor scenarios, got a Crane"):
        cadc.simulate(load_any_scenario("crane-transfer"))


def test_an_infeasible_design_names_the_scenario_and_its_table(monkeypatch):
    from cadc.errors import SynthesisError

    def infeasible(model, **kw):  # (no LMI solve: the solvers hang in mutmut's forked runs)
        raise SynthesisError("LMI (50) has no solution for gamma = 0.0001")

    monkeypatch.setattr(sim_crane, "synthesize_linear_chadc", infeasible)
    sc = CraneScenario.model_validate(_raw(name="tight"))
    with pytest.raises(SynthesisError) as exc:
        build_controller(sc, GantryCrane())
    assert str(exc.value) == "tight: inner (chadc): LMI (50) has no solution for gamma = 0.0001"
    assert isinstance(exc.value, ConfigError) is False and exc.value.__cause__ is None


def test_the_metrics_are_the_run_s_recomputed_by_hand():
    crane, run = GantryCrane(), _run(n=6)
    run.x[:, 2] = np.radians([0.0, 2.0, 9.0, -8.0, 8.5, 1.0])  # the limit is 8 deg
    run.outputs[:] = [[0.0, -3.0]] * 6
    run.reference[:] = [[0.3, -3.0]] * 6
    run.sigma[:, 0, 0], run.sigma[:, 1, 0] = 0.1, -3.0
    run.sigma[3, 0, 2] = -crane.params.gravity * math.tan(math.radians(5.0))  # a 5 deg plan
    sc = CraneScenario.model_validate(_raw())
    m = sim_crane.crane_metrics(sc, crane, run, 0.5)
    assert m["tracking_rmse_m"] == pytest.approx(0.3) and m["plan_rmse_m"] == pytest.approx(0.1)
    assert m["max_swing_deg"] == pytest.approx(9.0)
    assert m["swing_within_limit_fraction"] == pytest.approx(4 / 6)
    assert m["plan_max_swing_deg"] == pytest.approx(5.0)
    assert m["realtime_factor"] == 4.0 and m["wall_time_s"] == 0.5
    g, th = crane.params.gravity, run.x[:, 2]
    assert m["min_rope_tension"] == pytest.approx(np.min(g * np.cos(th)))


def test_the_least_tension_counts_the_step_the_rope_went_slack():
    run = _run()
    run.u[3, 1] = 12.0  # l'' beyond g: slack at step 3
    m = sim_crane.crane_metrics(CraneScenario.model_validate(_raw()), GantryCrane(), run, 1.0)
    assert m["status"] == "diverged" and m["min_rope_tension"] == pytest.approx(9.81 - 12.0)
    assert m["max_swing_deg"] == 0.0  # the steps before it


def test_the_metrics_are_a_frozen_object_whose_dict_is_the_file():
    import dataclasses

    m = sim_crane.crane_metrics(CraneScenario.model_validate(_raw()), GantryCrane(), _run(), 0.0)
    d = m.to_dict()
    assert list(d)[:4] == ["system", "scenario", "controller", "status"] and d["system"] == "crane"
    assert d["mpc"] == {"solves": 0, "failures": 0, "statuses": {}}
    assert d["realtime_factor"] is None and m["wall_time_s"] == 0.0
    assert json.loads(json.dumps(d, allow_nan=False)) == d  # strict JSON
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.status = "completed"  # type: ignore[misc]


# -- mutation-tested wiring (tools/mutation.py crane-scenario) ------------------------------------


def _busy_run(n=12, dt=0.1, seed=7, statuses=()):
    """A synthetic FlatRun with distinct, plausible numbers in every column (a taut rope, small
    swings): each metric and each log column can only come from its own array."""
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [
            rng.uniform(-1, 1, n),
            rng.uniform(2.5, 3.5, n),
            rng.uniform(-0.1, 0.1, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-0.2, 0.2, n),
            rng.uniform(-0.3, 0.3, n),
        ]
    )
    return FlatRun(
        t=np.arange(n) * dt,
        x=x,
        x_ref=x + rng.uniform(-0.1, 0.1, x.shape),
        u=rng.uniform(-1, 1, (n, 2)),
        sigma=rng.uniform(-0.5, 0.5, (n, 2, 5)),
        outputs=rng.uniform(-1, 1, (n, 2)),
        reference=rng.uniform(-1, 1, (n, 2)),
        d=rng.uniform(-0.5, 0.5, (n, 1)),
        d_hat=rng.uniform(-0.5, 0.5, (n, 1)),
        statuses=statuses,
    )


def _tension_by_hand(g, x, u, d):
    # T/m = g cos(theta) + l theta'^2 - l'' - a_c sin(theta) + w sin(theta), row by row
    return [
        g * math.cos(xi[2]) + xi[1] * xi[5] ** 2 - ui[1] - ui[0] * math.sin(xi[2])
        + di[0] * math.sin(xi[2])
        for xi, ui, di in zip(x, u, d, strict=True)
    ]  # fmt: skip


def _rms_by_hand(a, b):
    return math.sqrt(sum(math.hypot(*(p - q)) ** 2 for p, q in zip(a, b, strict=True)) / len(a))


def _metrics_by_hand(sc, crane, run, wall, good):
    from cadc.flatsys import PlanStatus

    g = crane.params.gravity
    rows = range(max(good, 1))
    upto = slice(0, min(good + 1, run.t.size))
    plan = run.sigma[:, :, 0]
    planned = [math.atan(-s[0, 2] / (s[1, 2] + g)) for s in run.sigma]  # ÿ + g > 0 here
    names = [s.value for s in run.statuses]
    return {
        "scenario": sc.name,
        "system": "crane",
        "controller": sc.inner.controller,
        "duration_s": sc.duration,
        "tracking_rmse_m": _rms_by_hand(run.outputs[rows], run.reference[rows]),
        "plan_rmse_m": _rms_by_hand(run.outputs[rows], plan[rows]),
        "max_swing_deg": max(abs(math.degrees(run.x[i, 2])) for i in rows),
        "swing_within_limit_fraction": sum(
            abs(math.degrees(run.x[i, 2])) <= crane.params.max_swing_deg for i in rows
        )
        / len(rows),
        "plan_max_swing_deg": max(abs(math.degrees(p)) for p in planned),
        "swing_limit_deg": crane.params.max_swing_deg,
        "min_rope_tension": min(  # with the step that went wrong
            _tension_by_hand(g, run.x[upto], run.u[upto], run.d[upto])
        ),
        "mpc": {
            "solves": len(names),
            "failures": sum(v != PlanStatus.SOLVED.value for v in names),
            "statuses": {v: names.count(v) for v in sorted(set(names))},
        },
        "wall_time_s": wall,
    }


def _assert_metrics(m, want):
    for key, value in want.items():
        if isinstance(value, float) and not isinstance(value, bool):
            assert m[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert m[key] == value, key


def test_the_metrics_are_the_run_s_numbers_recomputed_by_hand():
    from cadc.flatsys import PlanStatus
    from cadc.flatsys.crane import CraneParams

    S, Q, Inf = PlanStatus.SOLVED, PlanStatus.QP_FAILED, PlanStatus.INFEASIBLE_START
    run = _busy_run(statuses=(S, Q, S, Inf, S, Q, S))
    crane = GantryCrane(CraneParams(gravity=9.7, max_swing_deg=6.5))
    sc = CraneScenario.model_validate(_raw(name="by-hand", duration=1.25))
    m = sim_crane.crane_metrics(sc, crane, run, 0.5)
    assert list(m.to_dict()) == [
        "system",
        "scenario",
        "controller",
        "status",
        "message",
        "duration_s",
        "tracking_rmse_m",
        "plan_rmse_m",
        "max_swing_deg",
        "swing_within_limit_fraction",
        "plan_max_swing_deg",
        "swing_limit_deg",
        "min_rope_tension",
        "mpc",
        "wall_time_s",
        "realtime_factor",
    ]
    assert (m["status"], m["message"]) == ("completed", "completed")
    _assert_metrics(m, _metrics_by_hand(sc, crane, run, 0.5, 12))
    assert m["mpc"] == {
        "solves": 7,
        "failures": 3,
        "statuses": {"infeasible_start": 1, "qp_failed": 2, "solved": 4},
    }
    assert list(m["mpc"]["statuses"]) == ["infeasible_start", "qp_failed", "solved"]
    assert m["realtime_factor"] == 2.5 and m["swing_limit_deg"] == 6.5
    assert sim_crane.crane_metrics(sc, crane, run, 0.0)["realtime_factor"] is None
    assert sim_crane.crane_metrics(sc, crane, run, 2.0)["realtime_factor"] == 0.625


@pytest.mark.parametrize("at", [0, 1, 5])
def test_a_diverged_flight_s_metrics_cover_the_steps_flown_well(at):
    run = _busy_run()
    run.x[at, 2] = math.pi / 2  # beyond 90 degrees here, and later rows ruined
    run.x[at + 1 :, 2] = 1.4
    run.outputs[at + 1 :] = 50.0
    run.u[at + 1 :, 1] = 30.0
    crane = GantryCrane()
    sc = CraneScenario.model_validate(_raw())
    m = sim_crane.crane_metrics(sc, crane, run, 1.0)
    assert m["status"] == "diverged"
    assert m["message"] == f"diverged at t = {at / 10:.3f} s: the load swung beyond 90 degrees"
    _assert_metrics(m, _metrics_by_hand(sc, crane, run, 1.0, at))


def test_a_rope_just_taut_and_a_swing_just_short_of_90_degrees_complete():
    run = _run()
    run.u[3, 1] = 9.0  # tension 0.81 m/s^2
    run.x[5, 2] = np.nextafter(math.pi / 2, 0.0)
    run.x[6, 2] = -1.2  # 69 degrees: a large swing, not a lost load
    assert crane_verdict(GantryCrane(), run) == ("completed", "completed", 10)


def test_the_verdict_takes_gravity_and_the_wind_from_the_crane_and_the_run():
    from cadc.flatsys.crane import CraneParams

    run = _run()
    run.u[2, 1] = 9.0  # slack on a crane of g = 8.9
    assert crane_verdict(GantryCrane(CraneParams(gravity=8.9)), run)[2] == 2
    run = _run()
    run.x[4, 2] = 0.5
    run.d[4, 0] = -9.81 / math.tan(0.5) - 1.0  # a gust against the swing slackens the rope
    assert crane_verdict(GantryCrane(), run) == (
        "diverged",
        "diverged at t = 0.400 s: the rope went slack (tension <= 0)",
        4,
    )


def test_the_rope_tension_of_several_rows_by_hand():
    run = _busy_run()
    crane = GantryCrane()
    np.testing.assert_allclose(
        rope_tension(crane, run.x, run.u, run.d),
        _tension_by_hand(9.81, run.x, run.u, run.d),
        rtol=1e-13,
    )


class _Clock:
    def __init__(self, *times):
        self.times = list(times)

    def perf_counter(self):
        return self.times.pop(0)


def test_fly_crane_hands_over_what_the_flight_returns(monkeypatch):
    from cadc.flatsys.crane import CraneParams

    run = _busy_run()
    sc = CraneScenario.model_validate(
        _raw(name="handed", crane={"gravity": 9.6, "max_swing_deg": 7.0})
    )
    engines = []

    def flown(*args, engine):
        engines.append(engine)
        return run

    monkeypatch.setattr(sim_crane, "simulate_flat", flown)
    monkeypatch.setattr(sim_crane, "time", _Clock(10.0, 12.5))
    flight = fly_crane(sc, controller="integral-lqr")
    assert flight.run is run and flight.scenario.inner.controller == "integral-lqr"
    assert flight.scenario == sc.with_controller("integral-lqr")
    assert flight.crane.params == CraneParams(gravity=9.6, max_swing_deg=7.0)
    want = sim_crane.crane_metrics(flight.scenario, flight.crane, run, 2.5)
    assert flight.metrics == want and flight.metrics["wall_time_s"] == 2.5
    assert flight.ok and flight.message == "completed"
    monkeypatch.setattr(sim_crane, "time", _Clock(1.0, 1.5))
    lqr = sc.with_controller("integral-lqr")  # (no LMI solve: it hangs in mutmut's forks)
    assert fly_crane(lqr).scenario is lqr  # no controller given: the scenario's own
    assert engines == ["numpy", "numpy"]  # the default engine


def test_fly_crane_s_wind_is_the_scenario_s_samples_by_step(monkeypatch):
    sc = CraneScenario.model_validate(
        _raw(
            dt=0.01,
            duration=0.5,
            wind=[{"kind": "gust", "sigma": 1.0, "time_constant": 0.2}],
            inner={"controller": "integral-lqr"},
        )
    )
    samples = sc.wind_samples()
    seen = {}

    def spy(system, mpc, controller, reference, duration, x0, disturbance, dt, engine):
        seen["d"] = [disturbance(t) for t in (0.0, 0.01, 0.13, 0.2449, 0.49, 0.5, 3.0)]
        raise KeyboardInterrupt

    monkeypatch.setattr(sim_crane, "simulate_flat", spy)
    with pytest.raises(KeyboardInterrupt):
        fly_crane(sc)
    want = [samples[i] for i in (0, 1, 13, 24, 49, 49, 49)]
    np.testing.assert_array_equal(seen["d"], want)
    assert all(d.shape == (1,) for d in seen["d"])
    assert len(set(samples[:, 0])) == 50  # the samples all differ


def test_chadc_s_controller_runs_at_the_scenario_s_step(monkeypatch):
    sc = CraneScenario.model_validate(_raw(dt=0.002, inner={"controller": "chadc"}))
    crane = GantryCrane(sc.crane.params())
    seen = {}

    class Spy:
        def __init__(self, model, K, L, dt):
            seen.update(model=model, K=K, L=L, dt=dt)

    gains = SimpleNamespace(K=np.ones((2, 6)), L=np.ones((1, 6)))
    monkeypatch.setattr(sim_crane, "CompositeController", Spy)
    monkeypatch.setattr(sim_crane, "synthesize_linear_chadc", lambda model, **kw: gains)
    assert isinstance(build_controller(sc, crane), Spy)
    assert seen["dt"] == 0.002 and seen["model"].A[5, 2] == -9.81 / 2.75
    assert seen["K"] is gains.K and seen["L"] is gains.L


def test_the_scenario_s_tables_default_to_the_blocks_defaults():
    from cadc.flatsys.crane import CraneParams

    sc = CraneScenario.model_validate(_raw())
    assert sc.crane.params() == CraneParams()
    assert sc.mpc.settings() == FlatMpcSettings()
    assert sc.dt == 0.001 and sc.description == "" and sc.wind == () and sc.n_steps == 2000
    np.testing.assert_array_equal(sc.initial.state(), [0.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    assert sc.inner.model_dump() == {
        "controller": "chadc",
        "gamma": 0.8,
        "lam": 0.2,
        "decay": 0.5,
        "radius": 4.0,
        "observer_decay": 0.5,
        "observer_radius": 6.0,
        "state_weight": (10.0, 10.0, 10.0, 1.0, 1.0, 1.0),
        "input_weight": (1.0, 1.0),
        "integral_weight": (3.0, 3.0),
    }
    np.testing.assert_array_equal(sc.wind_samples(), np.zeros((2000, 1)))


def test_the_initial_state_maps_every_field():
    from cadc.crane_scenario import CraneInitial

    ini = CraneInitial(
        trolley=0.5, rope=2.5, swing_deg=3.0, trolley_speed=-0.2, rope_speed=0.1, swing_rate_deg=-4
    )
    np.testing.assert_array_equal(
        ini.state(), [0.5, 2.5, math.radians(3), -0.2, 0.1, math.radians(-4)]
    )
    assert ini.state().dtype == np.float64


def test_the_reference_interpolates_each_coordinate_and_holds_its_ends():
    from cadc.crane_scenario import CraneReference

    ref = CraneReference(times=(1.0, 2.0, 4.0), points=((0.0, -3.0), (2.0, -2.0), (3.0, -4.0)))
    got = ref(np.array([0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 9.0]))
    want = [[0, -3], [0, -3], [1, -2.5], [2, -2], [2.5, -3], [3, -4], [3, -4]]
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(ref(1.5), [[1.0, -2.5]])  # a scalar time: one row
    np.testing.assert_array_equal(ref(np.array([3], dtype=int)), [[2.5, -3.0]])


def test_gusts_of_one_and_two_samples():
    g = GustWind(sigma=0.3, time_constant=0.7, seed=5)
    n = np.random.default_rng(5).standard_normal(2)
    np.testing.assert_array_equal(g.sample(np.array([0.0])), [0.3 * n[0]])
    a = math.exp(-0.25 / 0.7)
    np.testing.assert_allclose(
        g.sample(np.array([0.0, 0.25])),
        [0.3 * n[0], a * 0.3 * n[0] + 0.3 * math.sqrt(1 - a * a) * n[1]],
        rtol=1e-14,
    )


def test_with_controller_names_its_table():
    sc = CraneScenario.model_validate(_raw())
    assert sc.with_controller("integral-lqr").inner.controller == "integral-lqr"
    assert sc.with_controller("integral-lqr").inner.gamma == sc.inner.gamma
    with pytest.raises(ConfigError, match=r"^inner\.controller: Input should be 'chadc' or"):
        sc.with_controller("se3")


# -- the loaders' words -----------------------------------------------------------------------


def test_a_quadrotor_loader_refuses_a_crane_file_word_for_word():
    with pytest.raises(ConfigError) as exc:
        load_scenario("crane-transfer")
    assert str(exc.value) == (
        "crane-transfer: system = 'crane': a crane scenario, not a quadrotor's "
        "(`cadc run` flies it; campaigns and the design search fly quadrotors)"
    )


def test_invalid_toml_is_named_with_tomllib_s_words(tmp_path):
    import tomllib

    path = tmp_path / "broken.toml"
    text = 'system = "crane"\nname = \n'
    path.write_text(text)
    with pytest.raises(tomllib.TOMLDecodeError) as toml_exc:
        tomllib.loads(text)
    for load in (load_any_scenario, load_scenario):
        with pytest.raises(ConfigError) as exc:
            load(path)
        assert str(exc.value) == f"{path}: invalid TOML: {toml_exc.value}"


def test_a_system_that_is_not_a_string_is_named(tmp_path):
    path = tmp_path / "n.toml"
    path.write_text('system = 3\nname = "x"\n')
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(path)
    msg = f"{path}: system: unknown system 3: expected one of 'quadrotor', 'crane'"
    assert str(exc.value) == msg


def test_a_bad_crane_file_s_error_is_the_label_and_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SHORT.format(duration=-1.0, controller="chadc", wind=0.5))
    with pytest.raises(ConfigError) as exc:
        load_any_scenario(path)
    assert str(exc.value) == f"{path}: duration: Input should be greater than 0 (got -1.0)"


def test_load_any_scenario_reads_a_crane_file_s_every_table(tmp_path):
    sc = load_any_scenario(_short(tmp_path, duration=0.75, controller="chadc", wind=0.25))
    assert isinstance(sc, CraneScenario)
    assert (sc.name, sc.duration, sc.inner.controller) == ("short", 0.75, "chadc")
    assert sc.wind == (StepWind(start=0.2, accel=0.25),)
    assert sc.reference.points == ((0.0, -3.0), (0.5, -3.0))


# -- the outputs ------------------------------------------------------------------------------


def _flight(n=12, **metrics):
    sc = CraneScenario.model_validate(_raw())
    crane = GantryCrane()
    run = _busy_run(n)
    m = sim_crane.crane_metrics(sc, crane, run, 0.25)
    return sim_crane.CraneFlight(sc, crane, run, dataclasses.replace(m, **metrics))


def test_the_log_s_columns_are_the_run_s_arrays():
    from cadc.report import crane as report_crane

    flight = _flight()
    r = flight.run
    table = report_crane._table(flight, 1)
    states = ["x_trolley", "rope", "swing", "dx_trolley", "drope", "dswing"]
    assert table.column_names == [
        "t",
        *states,
        *(f"ref_{s}" for s in states),
        "a_trolley",
        "a_rope",
        "x_load",
        "y_load",
        "x_load_plan",
        "y_load_plan",
        "x_load_ref",
        "y_load_ref",
        "wind_accel",
        "wind_accel_hat",
    ]
    want = {"t": r.t, "a_trolley": r.u[:, 0], "a_rope": r.u[:, 1]}
    for i, s in enumerate(states):
        want[s], want[f"ref_{s}"] = r.x[:, i], r.x_ref[:, i]
    for i, axis in enumerate("xy"):
        want[f"{axis}_load"] = r.outputs[:, i]
        want[f"{axis}_load_plan"] = r.sigma[:, i, 0]
        want[f"{axis}_load_ref"] = r.reference[:, i]
    want["wind_accel"], want["wind_accel_hat"] = r.d[:, 0], r.d_hat[:, 0]
    assert set(want) == set(table.column_names)
    for name, column in want.items():
        np.testing.assert_array_equal(table.column(name).to_numpy(), column, err_msg=name)
    every3 = report_crane._table(flight, 3)
    assert every3.num_rows == 4
    np.testing.assert_array_equal(every3.column("t").to_numpy(), r.t[::3])
    np.testing.assert_array_equal(every3.column("wind_accel_hat").to_numpy(), r.d_hat[::3, 0])


def _no_figure(monkeypatch):
    from cadc.report import crane as report_crane

    drawn = []

    def plot(flight):
        drawn.append(flight)
        return "figure"

    def save(fig, path):
        assert fig == "figure"
        path.write_bytes(b"png")
        return path

    monkeypatch.setattr(report_crane, "plot_crane", plot)
    monkeypatch.setattr(report_crane, "save", save)
    return drawn


def test_write_crane_outputs_writes_the_metrics_the_log_and_the_figure(tmp_path, monkeypatch):
    import pyarrow.csv as pacsv

    from cadc.report import crane as report_crane

    drawn = _no_figure(monkeypatch)
    flight = _flight(n=7)
    paths = report_crane.write_crane_outputs(flight, tmp_path)  # the defaults
    assert paths == [tmp_path / "metrics.json", tmp_path / "log.parquet", tmp_path / "crane.png"]
    assert drawn == [flight]
    text = (tmp_path / "metrics.json").read_text(encoding="utf-8")
    assert text == json.dumps(flight.metrics.to_dict(), indent=2) + "\n"
    assert pq.read_table(tmp_path / "log.parquet").equals(report_crane._table(flight, 1))
    out = tmp_path / "csv"
    out.mkdir()
    paths = report_crane.write_crane_outputs(flight, out, log="csv", log_every=2, figures=False)
    assert paths == [out / "metrics.json", out / "log.csv"] and len(drawn) == 1
    csv = pacsv.read_csv(out / "log.csv")
    assert csv.column_names == crane_log_columns() and csv.num_rows == 4
    np.testing.assert_allclose(csv.column("x_load_plan").to_numpy(), flight.run.sigma[::2, 0, 0])
    none = tmp_path / "none"
    none.mkdir()
    assert report_crane.write_crane_outputs(flight, none, log=None) == [
        none / "metrics.json",
        none / "crane.png",
    ]
    assert sorted(p.name for p in none.iterdir()) == ["crane.png", "metrics.json"]


@pytest.mark.parametrize(
    ("kwargs", "msg"),
    [
        ({"log": "json"}, "log: expected 'parquet', 'csv' or none, got 'json'"),
        ({"log_every": 0}, "log_every must be >= 1, got 0"),
        ({"log_every": -3}, "log_every must be >= 1, got -3"),
    ],
)
def test_write_crane_outputs_refuses_word_for_word(tmp_path, monkeypatch, kwargs, msg):
    from cadc.report import crane as report_crane

    _no_figure(monkeypatch)
    with pytest.raises(ConfigError) as exc:
        report_crane.write_crane_outputs(_flight(), tmp_path, **kwargs)
    assert str(exc.value) == msg and not list(tmp_path.iterdir())


def test_the_verdict_of_a_blown_up_state_warns_of_nothing():
    import warnings

    run = _run()
    run.x[6, 2] = np.inf  # sin(inf): numpy's "invalid value" warning, silenced
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert crane_verdict(GantryCrane(), run)[2] == 6


def test_fly_crane_silences_a_diverging_flight_s_floating_point_warnings(monkeypatch):
    import warnings

    run = _busy_run()

    def overflowing(*args, **kwargs):
        # an overflow and an invalid value, as in a diverging flight
        assert np.float64(1e308) * 10.0 == np.inf
        assert np.isnan(np.float64(0.0) / 0.0)
        return run

    monkeypatch.setattr(sim_crane, "simulate_flat", overflowing)
    sc = CraneScenario.model_validate(_raw(inner={"controller": "integral-lqr"}))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fly_crane(sc).run is run


def test_gusts_take_their_step_from_a_grid_that_does_not_start_at_zero():
    g = GustWind(sigma=0.3, time_constant=0.7, seed=5)
    t0 = np.arange(20) * 0.05
    np.testing.assert_allclose(g.sample(1.0 + t0), g.sample(t0), rtol=1e-12)  # the same a


def test_the_reference_takes_times_of_any_real_type():
    from fractions import Fraction

    ref = CraneScenario.model_validate(_raw()).reference
    np.testing.assert_array_equal(ref([Fraction(1, 4), Fraction(3, 2)]), [[0.25, -3], [1, -3]])


def test_a_bad_quadrotor_file_names_its_path_through_either_loader(tmp_path):
    path = tmp_path / "q.toml"
    source = Path(__file__).parents[1] / "src/cadc/scenarios/paper-step20.toml"
    path.write_text(source.read_text().replace("duration = ", "duration = -", 1))
    msgs = []
    for load in (load_scenario, load_any_scenario):
        with pytest.raises(ConfigError) as exc:
            load(path)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1] == f"{path}: duration: Input should be greater than 0 (got -15.0)"


def test_a_flight_lost_at_its_first_step_has_no_least_tension():
    run = _run()
    run.x[0, 1] = np.nan  # the rope's length is not finite from the start
    m = sim_crane.crane_metrics(CraneScenario.model_validate(_raw()), GantryCrane(), run, 1.0)
    assert m["status"] == "diverged" and m["min_rope_tension"] is None


def test_the_metrics_of_a_blown_up_step_warn_of_nothing():
    import warnings

    run = _run()
    run.x[4, 2] = np.inf  # cos(inf) in the tension: numpy's "invalid value", silenced
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = sim_crane.crane_metrics(CraneScenario.model_validate(_raw()), GantryCrane(), run, 1.0)
    assert m["message"].startswith("diverged at t = 0.400 s") and m["min_rope_tension"] == 9.81


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_fly_crane_loads_the_compiled_engine_before_its_clock_starts(monkeypatch, engine):
    import sys

    monkeypatch.delitem(sys.modules, "cadc.sim.flatsys_numba", raising=False)
    loaded = []

    class Clock:
        def perf_counter(self):
            loaded.append("cadc.sim.flatsys_numba" in sys.modules)
            return float(len(loaded))

    monkeypatch.setattr(sim_crane, "time", Clock())
    monkeypatch.setattr(sim_crane, "simulate_flat", lambda *a, **k: _run())
    sc = CraneScenario.model_validate(_raw(inner={"controller": "integral-lqr"}))
    fly_crane(sc, engine=engine)
    assert loaded == [engine == "compiled"] * 2


def test_seeded_gusts_fly_the_same_on_both_engines_and_differ_by_seed(tmp_path):
    def flown(engine, seed):
        sc = CraneScenario.model_validate(
            _raw(
                duration=1.0,
                inner={"controller": "integral-lqr"},
                wind=[{"kind": "gust", "sigma": 0.4, "time_constant": 0.3, "seed": seed}],
            )
        )
        return fly_crane(sc, engine=engine).run

    a, b, c = flown("numpy", 3), flown("compiled", 3), flown("compiled", 4)
    np.testing.assert_array_equal(a.d, b.d)
    np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-11)
    assert not np.allclose(c.d, b.d) and np.abs(c.x - b.x).max() > 1e-6
