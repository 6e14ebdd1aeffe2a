"""Run-time failure paths of the closed loop, in both engines: a state that becomes non-finite,
a singular reference, a rejected command, a failed QP, the compiled kernel's rejected
measurement; and the ``[inner]`` gains settings that pick the gains."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from cadc import ConfigError, QuadrotorParams, load_scenario
from cadc.scenario import Scenario
from cadc.sim import SimStatus, simulate
from cadc.synthesis import paper_gains, save_gains, synthesize_integral_hinf

# the documented bits of the flags column (README, "Run-time safety")
MPC_FALLBACK, MEASUREMENT_REJECTED, SATURATED, COMMAND_REJECTED, REFERENCE_SINGULAR = (
    1, 2, 4, 8, 16,
)  # fmt: skip
ENGINES = ("python", "compiled")
P = QuadrotorParams()


def _hover(duration=0.3, **changes):
    raw = load_scenario("paper-step20").model_dump()
    raw["duration"] = duration
    raw["reference"]["position"] = (0.0, 0.0, 0.0)
    raw["disturbances"] = []
    for key, value in changes.items():
        raw[key] = value
    return Scenario.model_validate(raw)


def _mpc_class():
    return importlib.import_module("cadc.sim.simulator").FlatnessMPC


def _patch_plans(monkeypatch, edit):
    """Every re-plan returns the real plan with its coefficients edited by ``edit``."""
    cls = _mpc_class()
    original = cls.step

    def step(self, t, x, thrust):
        res = original(self, t, x, thrust)
        plan = res.plan
        coeffs = np.array(plan.coeffs)
        edit(coeffs)
        return res._replace(plan=type(plan)(plan.t0, plan.horizon, plan.breaks, coeffs))

    monkeypatch.setattr(cls, "step", step)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("engine", ENGINES)
def test_non_finite_state_is_a_status(engine):
    # a force no float can integrate: the first step overflows to inf
    sc = _hover(disturbances=[{"kind": "step", "start": 0.0, "force": [1e308, 0.0, 0.0]}])
    r = simulate(sc, engine=engine)
    assert r.status is SimStatus.NON_FINITE
    assert "non-finite" in r.message and r.t.size == 1
    assert r.metrics["status"] == "non_finite_state"


@pytest.mark.parametrize("engine", ENGINES)
def test_singular_reference_flies_a_hold_hover_reference(engine, monkeypatch):
    g = P.gravity

    def free_fall(coeffs):  # z'' = g: the thrust direction of eq. (17) is undefined
        coeffs[:, 2:, :] = 0.0
        coeffs[:, 1, :] = 0.0
        coeffs[:, 2, 2] = g / 2

    _patch_plans(monkeypatch, free_fall)
    r = simulate(_hover(0.2), engine=engine)
    assert r.ok
    assert np.all(r.flags & REFERENCE_SINGULAR)
    t = r.t - r.t[0]
    np.testing.assert_allclose(r.x_ref[:, 2], g / 2 * t**2, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(r.x_ref[:, 3:8], 0.0)  # no velocity, level attitude
    np.testing.assert_allclose(r.ref_accel[:, 2], g, rtol=1e-12)  # the plan's own z''
    assert r.metrics["reference_constraint_violation"] > 0.0  # and the metric sees it


@pytest.mark.parametrize("engine", ENGINES)
def test_non_finite_command_is_replaced_by_hover_thrust(engine, monkeypatch):
    def nan_position(coeffs):  # a finite flat map of the attitude, but x_ref[0] is NaN
        coeffs[:, 0, 0] = np.nan

    _patch_plans(monkeypatch, nan_position)
    r = simulate(_hover(0.1), engine=engine)
    assert np.all(r.flags & COMMAND_REJECTED)
    np.testing.assert_allclose(r.u_cmd, np.tile([P.hover_thrust, 0, 0, 0], (r.t.size, 1)))
    assert np.all(np.isfinite(r.x))  # hover thrust keeps the vehicle where it is
    np.testing.assert_allclose(r.x[-1, 0:3], 0.0, atol=1e-9)


def test_both_engines_flag_the_same_steps(monkeypatch):
    def nan_position(coeffs):
        coeffs[:, 0, 0] = np.nan

    _patch_plans(monkeypatch, nan_position)
    a = simulate(_hover(0.05), engine="python")
    b = simulate(_hover(0.05), engine="compiled")
    np.testing.assert_array_equal(a.flags, b.flags)


@pytest.mark.parametrize("engine", ENGINES)
def test_failed_qp_keeps_the_previous_plan_and_is_flagged(engine, monkeypatch):
    cls = _mpc_class()
    original = cls.step

    def step(self, t, x, thrust):
        before = self.plan
        res = original(self, t, x, thrust)
        if before is None:
            return res
        # every later re-plan fails: what FlatnessMPC.step records after a solver error
        self.plan = before
        self.stats.failures += 1
        self.stats.events.append((t, "solver_error", "planted"))
        return res._replace(plan=before, status=type(res.status)("solver_error"), fallback=True)

    monkeypatch.setattr(cls, "step", step)
    r = simulate(_hover(1.5), engine=engine)
    k = round(1.0 / 1e-3)
    assert np.all(r.flags[:k] & MPC_FALLBACK == 0)
    assert np.all(r.flags[k:] & MPC_FALLBACK)
    assert r.metrics["mpc"]["failures"] == 1
    assert r.metrics["mpc"]["events"][0]["status"] == "solver_error"


# ---------------------------------------------------------------- the MPC's SOLVER_ERROR


def _first_module(*names):
    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise AssertionError(f"none of {names} imports")


def _mpc(compiled):
    sc = load_scenario("paper-step20")
    return _mpc_class()(sc.mpc, P, sc.reference, compiled=compiled)


def test_mpc_solver_error_numpy_path(monkeypatch):
    qp = _first_module("cadc.qp", "cadc.outer.qp")
    mpc = _mpc(compiled=False)
    good = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    bad = qp.QpSolution(None, qp.QpStatus.SOLVER_ERROR, 7, "planted failure")
    monkeypatch.setattr(mpc.backend, "solve", lambda *a, **k: bad)
    res = mpc.step(1.0, np.zeros(12), P.hover_thrust)
    assert res.status.value == "solver_error" and res.fallback
    assert res.plan is good.plan and res.iterations == 7 and res.detail == "planted failure"
    assert mpc.stats.failures == 1
    assert mpc.stats.events == [(1.0, "solver_error", "planted failure")]
    # an infeasible QP is told apart from an error: it is re-solved relaxed (issue 14)
    monkeypatch.setattr(
        mpc.backend, "solve", lambda *a, **k: bad._replace(status=qp.QpStatus.INFEASIBLE)
    )
    relaxed = mpc.step(2.0, np.zeros(12), P.hover_thrust)
    assert relaxed.status.value == "relaxed" and not relaxed.fallback


def test_mpc_solver_error_fused_path(monkeypatch):
    mpc = _mpc(compiled=True)
    if mpc._workspace is None or not mpc._workspace.ready:
        pytest.skip("the fused DAQP path is not in use (see test_daqp.py)")
    good = mpc.step(0.0, np.zeros(12), P.hover_thrust)
    mod = sys.modules[type(mpc).__module__]
    fused = "replan_fused" if hasattr(mod, "replan_fused") else "_replan_fused"
    solved = mod.SOLVED if hasattr(mod, "SOLVED") else mod._SOLVED
    real = getattr(mod, fused)

    def failing(*args):
        violation = real(*args)[3]
        return solved, -3, 11, violation  # DAQP exit -3 (cycling): a solver error

    monkeypatch.setattr(mod, fused, failing)
    res = mpc.step(1.0, np.zeros(12), P.hover_thrust)
    assert res.status.value == "solver_error" and res.fallback and res.plan is good.plan
    assert "exitflag -3" in res.detail and res.iterations == 11


# ---------------------------------------------------------------- the compiled NaN branch


def _kernel():
    return _first_module("cadc.sim.kernel", "cadc.sim.engine_numba")


def test_kernel_rejects_a_non_finite_measurement_like_the_python_controller():
    """simulate() ends a run when the state turns non-finite, so it never feeds the kernel a
    NaN measurement: call the kernel directly, and compare with CompositeController."""
    from cadc.sim.result import StepLog
    from cadc.sim.setup import build_inner_controller

    kern = _kernel()
    sc = _hover(0.1, plant={"model": "nominal"})  # the plant state is the eq. (6) state
    inner = build_inner_controller(sc.inner, P, sc.dt)
    rng = np.random.default_rng(3)
    xi0, dh_prev = rng.normal(size=6), rng.normal(size=6)
    x_bad = np.zeros(12)
    x_bad[4] = np.nan
    plan_cls = _first_module("cadc.plan", "cadc.flat.plan").Plan
    hold = plan_cls.hold(0.0, 6.0, np.array([0.0, 0.0, 0.0]), 0.0)
    u_ref = np.array([P.hover_thrust, 0.0, 0.0, 0.0])

    inner.observer.xi = xi0.copy()
    inner._d_hat = dh_prev.copy()  # the estimate the previous step left
    py = inner.step(x_bad, np.zeros(12), u_ref)

    from cadc.models.plants import plant_work
    from cadc.sim.setup import build_world

    world = build_world(sc)  # the scenario's (ideal) sensors, wind and motors
    data, state = kern.loop_data(sc, inner, np.zeros((1, 3)), np.zeros((1, 3)), world)
    state.s[:] = x_bad
    state.xi[:] = xi0
    state.d_hat[:] = dh_prev
    log = StepLog.empty(1)
    breaks, coeffs = np.ascontiguousarray(hold.breaks), np.ascontiguousarray(hold.coeffs)
    status, k = kern.run_segment(0, 1, breaks, coeffs, 0, data, world, state, log, plant_work())
    assert log.flags[0] & MEASUREMENT_REJECTED and py.flags & MEASUREMENT_REJECTED
    np.testing.assert_allclose(log.u_cmd[0], u_ref)  # feed-forward only
    np.testing.assert_allclose(log.u_cmd[0], py.u_commanded)
    np.testing.assert_allclose(log.u_applied[0], py.u_applied)
    np.testing.assert_array_equal(state.xi, xi0)  # the observer is held
    np.testing.assert_array_equal(log.d_hat[0], dh_prev)  # and reports its last estimate
    np.testing.assert_array_equal(py.d_hat, dh_prev)
    assert status == kern.STATUS_NON_FINITE and k == 1  # and the NaN state ends the segment


# ---------------------------------------------------------------- [inner] gains settings


def _square(**inner):
    raw = load_scenario("paper-square").model_dump()
    raw["duration"] = 0.5
    raw["inner"].update(inner)
    return Scenario.model_validate(raw)


def test_gains_file_for_chadc(tmp_path):
    from cadc.sim.setup import resolve_gains

    g = paper_gains(P)
    path = save_gains(tmp_path / "g.toml", g)
    sc = _square(gains=str(path))
    got = resolve_gains(sc.inner, P)
    np.testing.assert_array_equal(got.K, g.K)
    np.testing.assert_array_equal(got.L, g.L)
    a, b = simulate(sc), simulate(_square(gains="paper"))
    np.testing.assert_array_equal(a.x, b.x)  # the same gains fly the same run


def test_gains_file_of_the_other_controller_is_an_error(tmp_path):
    base = synthesize_integral_hinf(P)
    path = save_gains(tmp_path / "base.toml", base)
    with pytest.raises(ConfigError, match=r"inner\.gains.*another controller.*'chadc'"):
        simulate(_square(gains=str(path)))
    chadc = save_gains(tmp_path / "chadc.toml", paper_gains(P))
    with pytest.raises(ConfigError, match=r"another controller.*'hinf-integral'"):
        simulate(_square(gains=str(chadc), controller="hinf-integral"))
    r = simulate(_square(gains=str(path), controller="hinf-integral"))
    assert r.ok and r.controller == "hinf-integral"


@pytest.mark.slow
def test_baseline_max_gain_sets_the_budget():
    from cadc.sim.setup import resolve_gains

    sc = _square(controller="hinf-integral", baseline_max_gain=60.0)
    g = resolve_gains(sc.inner, P)
    assert np.max(np.abs(g.K)) <= 60.0
    default = resolve_gains(_square(controller="hinf-integral").inner, P)
    assert np.max(np.abs(default.K)) > 100.0  # the paper's 154 by default
    assert np.max(np.abs(default.K)) <= 154.0
