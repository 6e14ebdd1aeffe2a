"""Crane scenario files (``system = "crane"``): they load, bad input names its key, every setting
reaches the block it sets, the verdict is true, and ``cadc run`` flies them."""

from __future__ import annotations

import json
import math
from pathlib import Path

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

    real = sim_crane.synthesize_linear_chadc

    def fake_synth(model, **kw):
        synth.update(kw, model=model)
        synth["gains"] = real(model, **kw)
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


def test_an_infeasible_design_names_the_scenario_and_its_table():
    from cadc.errors import SynthesisError

    sc = CraneScenario.model_validate(_raw(inner={"gamma": 1e-4, "radius": 1.0}))
    with pytest.raises(SynthesisError, match=r"^t: inner \(chadc\): \S"):
        build_controller(sc, GantryCrane())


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
