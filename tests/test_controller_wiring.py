"""cadc.Controller's wiring, fast (tools/mutation.py's "controller" entry): every field of every
command against the blocks stepped by hand, what the MPC is given at each re-plan, the
argument checks and their exact messages, the state a reset clears, the times of the re-plans.

Short: re-plans every 10 ms on a 1 ms step, a few dozen steps per controller."""

import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

import cadc.controller as controller_module
from cadc.controller import Command, Controller, as_reference
from cadc.errors import ConfigError, ShapeError, format_validation_error
from cadc.flags import StepFlag
from cadc.flat.plan import reference_at
from cadc.inner.build import build_inner_controller
from cadc.inner.control import CompositeController, InnerOutput
from cadc.inner.synthesis import load_gains, paper_gains
from cadc.outer.mpc import FlatnessMPC
from cadc.params import QuadrotorParams
from cadc.references import Reference, StepReference
from cadc.scenario import Scenario, load_scenario
from cadc.settings import InnerSettings, MpcSettings

#: the baseline's gains (tests/test_controller.py: the synthesis takes 20 s)
BASELINE_GAINS = load_gains(Path(__file__).parent / "data" / "baseline_gains.toml")
FIELDS = (
    "rotor_speeds", "rotor_speeds_sq", "torques", "u", "u_commanded", "x_ref", "u_ref",
    "ref_accel", "d_hat",
)  # fmt: skip
SHAPES = {"rotor_speeds": 4, "rotor_speeds_sq": 4, "torques": 3, "u": 4, "u_commanded": 4,
          "x_ref": 12, "u_ref": 4, "ref_accel": 3, "d_hat": 6}  # fmt: skip


def _scenario(controller="chadc", **mpc):
    """paper-step20 re-planning every 10 ms from the measured state (the thrust matters)."""
    raw = load_scenario("paper-step20").model_dump()
    raw["mpc"].update(replan_interval=0.01, initial_condition="measured", **mpc)
    raw["inner"]["controller"] = controller
    return Scenario.model_validate(raw)


def _gains(sc):
    return BASELINE_GAINS if sc.inner.controller == "hinf-integral" else None


def _measurements(n, seed=3):
    """A flight's measurements: small states, a NaN first one, text, a wrong shape, a NaN."""
    rng = np.random.default_rng(seed)
    ys: list[object] = [0.02 * rng.standard_normal(12) for _ in range(n)]
    ys[0] = np.full(12, np.nan)
    ys[5] = "garbage"
    ys[12] = np.zeros(3)
    ys[17] = np.where(np.arange(12) == 4, np.nan, 0.01)
    return ys


def _by_hand(sc, times, ys):
    """The blocks stepped as docs/guide/embedding.md says the Controller steps them: plan at
    the first step from the measurement and the hover thrust, start the law on the measurement
    (on the plan's reference where it is not finite), re-plan half a step before each interval
    from the measurement, the thrust applied last and the estimate held last; the command is
    the inner loop's step on the plan's reference."""
    params = sc.vehicle
    mpc = FlatnessMPC(sc.mpc, params, sc.reference)
    inner = build_inner_controller(sc.inner, params, sc.dt, _gains(sc))
    composite = isinstance(inner, CompositeController)
    rows, thrust, d_hat, next_replan, mpc_flag, plan = [], params.hover_thrust, None, 0.0, 0, None
    for t, y in zip(times, ys, strict=True):
        try:
            x = np.asarray(y, dtype=float).reshape(12)
        except ValueError:
            x = np.full(12, np.nan)
        replanned = plan is None or t >= next_replan - 0.5 * sc.dt
        if replanned:
            mpc.set_disturbance(d_hat if composite else None)
            res = mpc.step(t, x, thrust)
            first = plan is None
            plan, mpc_flag, next_replan = res.plan, res.step_flags, t + sc.mpc.replan_interval
            if first:
                start_ref = reference_at(plan, t, params)[0]
                inner.reset(x if np.all(np.isfinite(x)) else start_ref, start_ref)
        x_ref, u_ref, acc, ref_flag = reference_at(plan, t, params)
        out = inner.step(x, x_ref, u_ref)
        thrust, d_hat = float(out.u_applied[0]), out.d_hat
        wrench = params.mixing @ out.rotor_sq_applied
        rows.append(
            {
                "rotor_speeds": np.sqrt(out.rotor_sq_applied),
                "rotor_speeds_sq": out.rotor_sq_applied,
                "thrust": wrench[0],
                "torques": wrench[1:],
                "u": out.u_applied,
                "u_commanded": out.u_commanded,
                "x_ref": x_ref,
                "u_ref": u_ref,
                "ref_accel": acc,
                "d_hat": out.d_hat,
                "flags": out.flags | mpc_flag | ref_flag,
                "replanned": replanned,
                "plan": plan,
            }
        )
    return rows


def _assert_command(cmd, row, where):
    assert isinstance(cmd, Command), where
    for name in FIELDS:
        value = getattr(cmd, name)
        assert value.shape == (SHAPES[name],), (where, name)
        assert value.dtype == np.float64, (where, name)
        assert not value.flags.writeable, (where, name)
        assert np.allclose(value, row[name], rtol=1e-9, atol=1e-9, equal_nan=True), (where, name)
    assert type(cmd.thrust) is float and cmd.thrust == pytest.approx(row["thrust"], abs=1e-9)
    assert type(cmd.flags) is StepFlag and int(cmd.flags) == row["flags"], where
    assert cmd.replanned is row["replanned"], where


@pytest.mark.parametrize("start", ["nan", "measured"])
@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.parametrize("controller", ["chadc", "hinf-integral", "se3"])
def test_every_command_is_the_blocks_stepped_by_hand(controller, compiled, start):
    sc = _scenario(controller)
    n = 36
    times = [k * sc.dt for k in range(n)]
    ys = _measurements(n)
    if start == "measured":  # the law starts on the measurement, not on the plan
        ys[0] = np.full(12, 0.03)
    expected = _by_hand(sc, times, ys)
    ctl = Controller.from_scenario(sc, compiled=compiled, gains=_gains(sc))
    assert ctl.compiled is compiled and ctl.plan is None and ctl.last_replan is None
    for k, (t, y) in enumerate(zip(times, ys, strict=True)):
        cmd = ctl.update(t, y)
        _assert_command(cmd, expected[k], k)
        plan = expected[k]["plan"]
        assert np.array_equal(ctl.plan.breaks, plan.breaks), k
        assert np.allclose(ctl.plan.coeffs, plan.coeffs, rtol=1e-9, atol=1e-9), k
        assert ctl.last_replan.plan is ctl.plan
    assert [r["replanned"] for r in expected].count(True) == 4  # 0, 10, 20, 30 ms
    if start == "nan":
        assert expected[0]["flags"] & StepFlag.MPC_FALLBACK  # a start with nothing measured
    assert expected[17]["flags"] == StepFlag.MEASUREMENT_REJECTED


def _spied(ctl):
    """The MPC's calls of ``ctl``: ("d", estimate copy or None) and ("step", t, x, thrust)."""
    calls = []
    step, set_disturbance = ctl.mpc.step, ctl.mpc.set_disturbance

    def spy_step(t, x, thrust):
        calls.append(("step", t, np.array(x), thrust))
        return step(t, x, thrust)

    def spy_disturbance(d_hat):
        calls.append(("d", None if d_hat is None else np.array(d_hat)))
        return set_disturbance(d_hat)

    ctl.mpc.step, ctl.mpc.set_disturbance = spy_step, spy_disturbance
    return calls


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.parametrize("controller", ["chadc", "hinf-integral"])
def test_each_replan_gets_the_measurement_the_thrust_applied_and_the_estimate_held(
    controller, compiled
):
    sc = _scenario(controller, disturbance_rows=True)
    ctl = Controller.from_scenario(sc, compiled=compiled, gains=_gains(sc))
    calls = _spied(ctl)
    x0 = np.full(12, 0.01)
    ctl.reset(0.25, x0)
    assert calls[0] == ("d", None)  # nothing estimated before the first plan
    assert calls[1][0] == "step" and calls[1][1] == 0.25 and np.array_equal(calls[1][2], x0)
    assert type(calls[1][3]) is float and calls[1][3] == sc.vehicle.hover_thrust
    del calls[:]
    cmds, ys = [], _measurements(25, seed=5)
    for k, y in enumerate(ys):
        cmds.append(ctl.update(0.25 + k * sc.dt, y))
    replans = [k for k, c in enumerate(cmds) if c.replanned]
    assert replans == [10, 20]
    assert len(calls) == 4
    for i, k in enumerate(replans):
        (d, estimate), (s, t, x, thrust) = calls[2 * i], calls[2 * i + 1]
        assert d == "d" and s == "step" and t == 0.25 + k * sc.dt
        assert np.array_equal(x, np.asarray(ys[k], dtype=float))
        assert type(thrust) is float and thrust == cmds[k - 1].u[0]  # the thrust applied last
        if controller == "chadc":
            assert estimate.shape == (6,) and np.array_equal(estimate, cmds[k - 1].d_hat)
            assert np.all(np.isfinite(estimate)) and np.any(estimate != 0.0)
        elif compiled:  # the compiled baseline holds a NaN estimate, which moves no row
            assert estimate.shape == (6,) and np.all(np.isnan(estimate))
        else:
            assert estimate is None


def test_a_garbage_measurement_at_a_replan_is_given_to_the_mpc_as_nan():
    ctl = Controller.from_scenario(_scenario())
    ctl.reset(0.0, np.zeros(12))
    calls = _spied(ctl)
    ctl.update(ctl.replan_interval, "garbage")
    x = calls[1][2]
    assert x.shape == (12,) and x.dtype == np.float64 and np.all(np.isnan(x))


@pytest.mark.parametrize("rows", [False, True], ids=["rows", "shifted-rows"])
@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
@pytest.mark.parametrize("controller", ["chadc", "hinf-integral"])
def test_a_reset_after_a_flight_flies_as_a_fresh_controller(controller, compiled, rows):
    # with mpc.disturbance_rows on, the flight before leaves the rows shifted toward its
    # estimate: the reset puts them back, and plans with no estimate, as a new controller
    sc = _scenario(controller, disturbance_rows=rows)
    used = Controller.from_scenario(sc, compiled=compiled, gains=_gains(sc))
    used.reset(0.0, np.zeros(12))
    for k, y in enumerate(_measurements(25, seed=7)[1:]):
        used.update(k * sc.dt, y)
    if rows and controller == "chadc":  # (the baseline has no estimate to shift the rows by)
        assert np.any(used.mpc.shift != 0.0)
    fresh = Controller.from_scenario(sc, compiled=compiled, gains=_gains(sc))
    x0 = np.full(12, 0.02)
    used.reset(1.0, x0)
    fresh.reset(1.0, x0)
    # a rejected measurement first: the estimate held is the start's (zero), not the flight's
    ys = [np.full(12, np.nan), *_measurements(20, seed=8)[1:]]
    for k, y in enumerate(ys):
        a, b = used.update(1.0 + k * sc.dt, y), fresh.update(1.0 + k * sc.dt, y)
        for name in (*FIELDS, "thrust", "flags", "replanned"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), (k, name)
    assert np.array_equal(used.plan.coeffs, fresh.plan.coeffs)


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_the_start_holds_a_zero_estimate_for_chadc_and_nan_for_the_baseline(compiled):
    for controller, held in (("chadc", 0.0), ("hinf-integral", np.nan)):
        sc = _scenario(controller)
        ctl = Controller.from_scenario(sc, compiled=compiled, gains=_gains(sc))
        ctl.reset(0.0, np.zeros(12))
        cmd = ctl.update(0.0, np.full(12, np.nan))
        assert np.array_equal(cmd.d_hat, np.full(6, held), equal_nan=True), controller


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_replans_start_half_a_step_before_the_interval(compiled):
    sc = _scenario()
    dt, delta = sc.dt, sc.mpc.replan_interval
    for t, replans in ((0.3 + delta - 0.5 * dt, True), (0.3 + delta - 0.5 * dt - 1e-12, False)):
        ctl = Controller.from_scenario(sc, compiled=compiled)
        ctl.reset(0.3, np.zeros(12))
        assert ctl.update(0.3, np.zeros(12)).replanned is False
        assert ctl.update(t, np.zeros(12)).replanned is replans, t
        if replans:  # the next interval counts from that re-plan's time
            later = t + delta - 0.5 * dt
            assert ctl.update(later - 1e-12, np.zeros(12)).replanned is False
            assert ctl.update(later, np.zeros(12)).replanned is True
        else:
            assert ctl.update(0.3 + delta - 0.5 * dt, np.zeros(12)).replanned is True


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_a_bad_time_is_one_step_after_the_last_call_or_zero_at_the_first(compiled):
    sc = _scenario()
    y = np.full(12, 0.01)
    for bad in (math.nan, math.inf, -math.inf, "soon", None):
        ctl = Controller.from_scenario(sc, compiled=compiled)
        assert ctl.update(bad, y).replanned and ctl.plan.breaks[0] == 0.0, bad
        ctl.update(0.0042, y)
        got = ctl.update(bad, y)
        twins = {}
        for t in (0.0042 - sc.dt, 0.0042 + sc.dt):
            twin = Controller.from_scenario(sc, compiled=compiled)
            twin.update(0.0, y)
            twin.update(0.0042, y)
            twins[t] = twin.update(t, y)
        assert not np.array_equal(twins[0.0042 - sc.dt].x_ref, twins[0.0042 + sc.dt].x_ref)
        assert np.array_equal(got.x_ref, twins[0.0042 + sc.dt].x_ref), bad
        assert np.array_equal(got.u, twins[0.0042 + sc.dt].u), bad
    ctl = Controller.from_scenario(sc, compiled=compiled)
    ctl.reset(2.0, np.zeros(12))
    got = ctl.update(math.nan, y)
    twin = Controller.from_scenario(sc, compiled=compiled)
    twin.reset(2.0, np.zeros(12))
    assert np.array_equal(got.x_ref, twin.update(2.0 + sc.dt, y).x_ref)


@pytest.mark.parametrize("compiled", [False, True], ids=["python", "compiled"])
def test_measurements_as_lists_text_numbers_and_none_entries(compiled):
    sc = _scenario()
    ref = Controller.from_scenario(sc, compiled=compiled)
    ref.reset(0.0, np.zeros(12))
    expected = ref.update(0.0, np.full(12, 0.01))
    for y in ([0.01] * 12, ["0.01"] * 12, np.full((3, 4), 0.01)):
        ctl = Controller.from_scenario(sc, compiled=compiled)
        ctl.reset(0.0, np.zeros(12))
        cmd = ctl.update(0.0, y)
        assert np.array_equal(cmd.u, expected.u) and cmd.flags == expected.flags, y
    ctl = Controller.from_scenario(sc, compiled=compiled)
    ctl.reset(0.0, np.zeros(12))
    cmd = ctl.update(0.0, [None] * 12)
    assert cmd.flags & StepFlag.MEASUREMENT_REJECTED and np.all(np.isfinite(cmd.u))


def test_a_pending_reference_is_set_once():
    sc = _scenario()
    ctl = Controller.from_scenario(sc)
    calls = []
    set_reference = ctl.mpc.set_reference
    ctl.mpc.set_reference = lambda r: (calls.append(r), set_reference(r))[1]
    ctl.reset(0.0, np.zeros(12))
    goal = StepReference(start_position=(0, 0, 0), position=(0, 0, -1))
    ctl.set_reference(goal)
    assert calls == []
    for k in range(25):
        ctl.update(k * sc.dt, np.zeros(12))
    assert calls == [goal]  # at the re-plan of 10 ms, not again at 20 ms


def test_construction_passes_the_solver_gains_dt_and_compiled_on(monkeypatch):
    sc = _scenario()
    seen = {}

    def mpc_spy(settings, params, reference, solver=None):
        seen["mpc"] = (settings, params, reference, solver)
        return FlatnessMPC(settings, params, reference, solver=solver)

    def inner_spy(settings, params, dt, gains):
        seen["inner"] = (settings, params, dt, gains)
        return build_inner_controller(settings, params, dt, gains)

    monkeypatch.setattr(controller_module, "FlatnessMPC", mpc_spy)
    monkeypatch.setattr(controller_module, "build_inner_controller", inner_spy)
    gains = paper_gains(sc.vehicle)
    ctl = Controller.from_scenario(sc, solver="quadprog", gains=gains, compiled=False)
    assert seen["mpc"] == (sc.mpc, sc.vehicle, sc.reference, "quadprog")
    assert seen["inner"] == (sc.inner, sc.vehicle, sc.dt, gains)
    assert ctl.compiled is False and ctl.mpc is not None and ctl.params is sc.vehicle
    assert ctl.dt == sc.dt and ctl.replan_interval == 0.01
    mpc = sc.mpc.model_copy(update={"replan_interval": 1.0})
    ctl = Controller(sc.vehicle, mpc, sc.inner, sc.reference, 1)  # an int step: 1 s
    assert ctl.compiled is True and seen["mpc"][3] is None and seen["inner"][3] is None
    assert type(ctl.dt) is float and ctl.dt == 1.0 and seen["inner"][2] == 1.0
    assert Controller.from_scenario(sc).compiled is True


def test_from_parts_flies_the_given_blocks_on_the_python_path_by_default():
    sc = _scenario()
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    inner = build_inner_controller(sc.inner, sc.vehicle, sc.dt)
    ctl = Controller.from_parts(mpc, inner, 1)
    assert ctl.mpc is mpc and ctl.inner is inner and ctl.compiled is False
    assert type(ctl.dt) is float and ctl.dt == 1.0 and ctl.params is mpc.params
    assert Controller.from_parts(mpc, inner, 0.001, compiled=True).compiled is True


class _WholeNumbers:
    """A user's own inner controller (:class:`cadc.inner.control.InnerController`) that
    answers in integers: the real law's output, rounded."""

    def __init__(self, inner):
        self.inner, self.params = inner, inner.params

    def reset(self, x, x_ref):
        self.inner.reset(x, x_ref)

    def step(self, x, x_ref, u_ref):
        out = self.inner.step(x, x_ref, u_ref)
        arrays = (out.u_commanded, out.u_applied, out.rotor_sq_commanded, out.rotor_sq_applied)
        whole = [np.rint(a).astype(np.int64) for a in arrays]
        return InnerOutput(*whole, np.arange(6), out.flags)


def test_commands_of_a_users_inner_controller_are_float_copies():
    sc = _scenario()
    mpc = FlatnessMPC(sc.mpc, sc.vehicle, sc.reference)
    inner = _WholeNumbers(build_inner_controller(sc.inner, sc.vehicle, sc.dt))
    ctl = Controller.from_parts(mpc, inner, sc.dt)
    ctl.reset(0.0, np.zeros(12))
    cmd = ctl.update(0.0, np.full(12, 0.01))
    twin = Controller.from_scenario(sc, compiled=False)
    twin.reset(0.0, np.zeros(12))
    real = twin.update(0.0, np.full(12, 0.01))
    for name in FIELDS:
        value = getattr(cmd, name)
        assert value.dtype == np.float64 and not value.flags.writeable, name
    assert np.array_equal(cmd.u, np.rint(real.u)) and np.array_equal(cmd.d_hat, np.arange(6))
    assert np.array_equal(cmd.rotor_speeds_sq, np.rint(real.rotor_speeds_sq))
    assert np.array_equal(cmd.u_commanded, np.rint(real.u_commanded))
    assert np.array_equal(cmd.x_ref, real.x_ref) and np.array_equal(cmd.u_ref, real.u_ref)


def _controller(**kw):
    sc = _scenario()
    args = dict(params=sc.vehicle, mpc=sc.mpc, inner=sc.inner, reference=sc.reference, dt=sc.dt)
    args.update(kw)
    return Controller(**args)


def _message(exc_type, fn, *args, **kw):
    with pytest.raises(exc_type) as info:
        fn(*args, **kw)
    return str(info.value)


def test_the_step_must_divide_the_replan_interval_within_1e_9_of_it():
    # replan_interval 0.5 s: 500 steps of 1 ms, off by (steps dt - delta) / delta
    mpc = _scenario().mpc.model_copy(update={"replan_interval": 0.5})
    assert _controller(mpc=mpc, dt=0.001 * (1 + 0.5e-9)).dt == 0.001 * (1 + 0.5e-9)
    assert _controller(mpc=mpc, dt=0.5).dt == 0.5  # one step per interval
    for dt in (0.001 * (1 + 1.5e-9), 0.001 * (1 - 1.5e-9), 0.3, 0.6, 1.5, 2.0):
        msg = f"dt: {dt} s must divide mpc.replan_interval (0.5 s) a whole number of times"
        assert _message(ConfigError, _controller, mpc=mpc, dt=dt) == msg


def test_a_step_off_by_exactly_1e_9_of_the_interval_divides_it():
    # (found by search: 1e-9 delta is 2^-30 and so is delta - 1000 dt, both exactly)
    delta, dt = 0.9313225746154785, 0.0009313225736841559
    assert abs(delta - 1000 * dt) == 1e-9 * delta == 2.0**-30
    mpc = _scenario().mpc.model_copy(update={"replan_interval": delta})
    assert _controller(mpc=mpc, dt=dt).dt == dt


def test_the_step_must_be_a_positive_finite_number():
    for dt in (0.0, -0.001, math.inf, -math.inf, math.nan):
        msg = f"dt: expected a positive finite step [s], got {dt!r}"
        assert _message(ConfigError, _controller, dt=dt) == msg
    for dt in ("fast", None, [0.001]):
        assert _message(ConfigError, _controller, dt=dt) == (
            f"dt: expected a step in seconds, got {dt!r}"
        )
    assert _controller(dt="0.001").dt == 0.001


def test_settings_errors_name_their_section_exactly():
    assert _message(ConfigError, _controller, mpc=3) == (
        "mpc: expected MpcSettings or a dict of its keys, got 3"
    )
    assert _message(ConfigError, _controller, inner=None) == (
        "inner: expected InnerSettings or a dict of its keys, got None"
    )
    assert _message(ConfigError, _controller, params="x500") == (
        "params: expected QuadrotorParams or a dict of its keys, got 'x500'"
    )
    for name, cls, bad in (
        ("params", QuadrotorParams, {"mass": -1.0}),
        ("mpc", MpcSettings, {"horizon": math.inf}),
        ("inner", InnerSettings, {"controller": "pid"}),
    ):
        with pytest.raises(ConfigError) as direct:
            cls(**bad)
        assert _message(ConfigError, _controller, **{name: bad}) == f"{name}: {direct.value}"
    vehicle = _scenario().vehicle
    ctl = _controller(params=vehicle.model_dump(), inner=InnerSettings().model_dump())
    assert type(ctl.params) is QuadrotorParams and ctl.params == vehicle
    assert ctl.inner.K.shape == (4, 12)


def test_a_scenario_is_required_by_name():
    assert _message(ConfigError, Controller.from_scenario, {"name": "x"}) == (
        "scenario: expected a cadc.Scenario (cadc.load_scenario), got dict"
    )


def test_reset_checks_the_state_and_time_exactly():
    ctl = _controller()
    assert _message(ShapeError, ctl.reset, 0.0, np.zeros(11)) == (
        "state: expected shape (12,), got (11,)"
    )
    assert _message(ConfigError, ctl.reset, 0.0, np.full(12, np.inf)) == (
        "state: entries must be finite to start from it"
    )
    for t in (math.inf, math.nan):
        assert _message(ConfigError, ctl.reset, t, np.zeros(12)) == (
            f"t: expected a finite time [s], got {t!r}"
        )
    assert _message(ConfigError, ctl.reset, 0.0, [None] * 12) == (
        "state: entries must be finite to start from it"
    )
    assert ctl.plan is None  # nothing started
    ctl.reset(1, ["0"] * 12)  # numbers as text, as numpy reads them
    assert ctl.plan.breaks[0] == 1.0


class _Recorder:
    """A reference that notes the times it is asked for and returns ``value`` rows."""

    def __init__(self, value):
        self.value = value
        self.asked = []

    def evaluate_many(self, ts):
        self.asked.append(np.array(ts))
        return self.value(np.asarray(ts))


def test_as_reference_probes_t_0_and_1_for_finite_k_by_4_values():
    ok = _Recorder(lambda ts: np.zeros((len(ts), 4)))
    assert as_reference(ok) is ok
    assert len(ok.asked) == 1 and np.array_equal(ok.asked[0], [0.0, 1.0])
    assert ok.asked[0].dtype == np.float64
    as_text = _Recorder(lambda ts: [["0", "1", "2", "3"]] * len(ts))  # numbers, written out
    assert as_reference(as_text) is as_text
    for t_bad in (0.0, 1.0):
        bad = _Recorder(
            lambda ts, t_bad=t_bad: np.where((ts == t_bad)[:, None], np.nan, 0.0) * np.ones(4)
        )
        assert _message(ConfigError, as_reference, bad) == (
            "reference: evaluate_many returned non-finite values at t = 0, 1 s"
        )
    nones = _Recorder(lambda ts: [[None] * 4] * len(ts))
    assert _message(ConfigError, as_reference, nones, "goal") == (
        "goal: evaluate_many returned non-finite values at t = 0, 1 s"
    )
    for shape in ((2, 3), (2, 5), (3, 4), (2,), (8,)):
        wrong = _Recorder(lambda ts, shape=shape: np.zeros(shape))
        assert _message(ShapeError, as_reference, wrong) == (
            f"reference: evaluate_many(ts (2,)) must return (2, 4) [x, y, z, psi], got {shape}"
        )


def test_as_reference_messages():
    class Raises:
        def evaluate_many(self, ts):
            raise KeyError("no such waypoint")

    assert _message(ConfigError, as_reference, Raises(), "goal") == (
        "goal: evaluate_many failed: KeyError: 'no such waypoint'"
    )
    msg = (
        "expected a reference (StepReference, WaypointsReference, CircleReference or its table "
        "as a dict with 'kind') or an object with evaluate_many(ts) -> (k, 4), got "
    )
    assert _message(ConfigError, as_reference, 3.0) == "reference: " + msg + "float"
    assert _message(ConfigError, as_reference, object(), "goal") == "goal: " + msg + "object"

    class NotCallable:
        evaluate_many = 3

    assert _message(ConfigError, as_reference, NotCallable()) == "reference: " + msg + "NotCallable"
    bad = {"kind": "spiral"}
    with pytest.raises(ValidationError) as direct:
        TypeAdapter(Reference).validate_python(bad)
    assert _message(ConfigError, as_reference, bad, "goal") == (
        f"goal: {format_validation_error(direct.value)}"
    )
    ref = as_reference({"kind": "step", "start_position": [0, 0, 0], "position": [1, 0, 0]})
    assert ref == StepReference(start_position=(0, 0, 0), position=(1, 0, 0))


def test_set_reference_checks_and_names_its_argument():
    ctl = _controller()
    assert _message(ConfigError, ctl.set_reference, 3).startswith("reference: expected a reference")
