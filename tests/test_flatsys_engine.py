"""The compiled engine of simulate_flat against the numpy engine (crane in wind, double
integrator), its twins against their Python originals, and its configuration errors."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from cadc.errors import ConfigError
from cadc.flatsys import (
    CompositeController,
    FlatMpc,
    FlatSystem,
    GantryCrane,
    IntegralController,
    integral_lqr,
    lqr,
)
from cadc.flatsys.control import linear_law_step_nb
from cadc.flatsys.crane import crane_dynamics_nb
from cadc.flatsys.jet import Jet, atan2, sin_cos
from cadc.flatsys.system import CompiledPlant
from cadc.sim.flatsys import rk4, simulate_flat
from cadc.sim.flatsys_numba import rk4_nb
from test_flatsys import DoubleIntegrator, crane_reference, double_integrator_nb

TOL = {"rtol": 1e-9, "atol": 1e-9}  # per field: relative to the value, absolute near zero
FIELDS = ("x", "u", "x_ref", "sigma", "d_hat", "outputs", "d", "t", "reference")


def _crane_controllers(dt: float = 1e-3):
    crane = GantryCrane()
    model = crane.linearisation()
    K = lqr(model.A, model.B, np.diag([10, 10, 10, 1, 1, 1.0]), np.eye(2))
    L = np.zeros((1, 6))
    L[0, 5] = 3.0 * crane.params.design_rope  # observer pole -3 (L Bd = 3)
    Ki_K, Ki = integral_lqr(model, np.diag([10, 10, 10, 1, 1, 1.0]), np.eye(2), 3 * np.eye(2))
    return crane, (
        lambda: CompositeController(model, K, L, dt),
        lambda: IntegralController(model, Ki_K, Ki, dt),
    )


def _di_controllers(dt: float = 1e-3):
    model = DoubleIntegrator().linearisation()
    return (
        lambda: CompositeController(model, np.array([[-4.0, -4.0]]), np.array([[0.0, 3.0]]), dt),
        lambda: IntegralController(model, np.array([[-6.0, -5.0]]), np.array([[-4.0]]), dt),
    )


def _crane_wind(tt):
    return np.array([0.5 if tt >= 0.5 else 0.0])


def _di_push(tt):
    return np.array([0.4 if tt >= 0.7 else 0.0])


def _step_reference(ts):
    return np.full((np.size(ts), 1), 2.0)


def _both_engines(system, make, reference, duration, x0, disturbance):
    out = {}
    for engine in ("numpy", "compiled"):
        ctl = make()
        run = simulate_flat(
            system, FlatMpc(system), ctl, reference, duration, x0, disturbance, engine=engine
        )
        out[engine] = (run, ctl)
    return out


@pytest.fixture(scope="module")
def crane_runs():
    crane, makers = _crane_controllers()
    x0 = np.array([0, 3, 0, 0, 0, 0.0])
    return [_both_engines(crane, m, crane_reference, 2.0, x0, _crane_wind) for m in makers]


@pytest.fixture(scope="module")
def di_runs():
    return [
        _both_engines(DoubleIntegrator(), m, _step_reference, 2.0, np.zeros(2), _di_push)
        for m in _di_controllers()
    ]


def _assert_same_flight(pair):
    (a, ca), (b, cb) = pair["numpy"], pair["compiled"]
    for name in FIELDS:
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), **TOL, err_msg=name)
    assert a.statuses == b.statuses
    # the controller is left as the numpy engine leaves it
    for attr in ("xi", "z", "d_hat"):
        if hasattr(ca, attr):
            np.testing.assert_allclose(getattr(cb, attr), getattr(ca, attr), **TOL, err_msg=attr)


@pytest.mark.parametrize("which", [0, 1], ids=["chadc", "integral"])
def test_compiled_engine_flies_the_crane_in_wind_as_the_numpy_engine(crane_runs, which):
    pair = crane_runs[which]
    _assert_same_flight(pair)
    run = pair["compiled"][0]
    assert np.abs(run.x[:, 2]).max() > 1e-3  # the load swings: the comparison means something
    if which == 0:
        assert run.d_hat[-1, 0] > 0.2  # the observer has found the wind


@pytest.mark.parametrize("which", [0, 1], ids=["chadc", "integral"])
def test_compiled_engine_flies_the_double_integrator_as_the_numpy_engine(di_runs, which):
    pair = di_runs[which]
    _assert_same_flight(pair)
    assert pair["compiled"][0].x[-1, 0] > 0.5  # it moved towards the target


# ------------------------------------------------------------------------------- twins
def test_crane_dynamics_twin_agrees_with_dynamics_on_random_states():
    crane = GantryCrane()
    rng = np.random.default_rng(5)
    out = np.empty(6)
    for _ in range(200):
        x = rng.normal(size=6)
        x[1] = rng.uniform(0.5, 5.0)  # a rope length
        u, d = rng.normal(size=2), rng.normal(size=1)
        crane_dynamics_nb(0.3, x, u, d, crane.plant_parameters, out)
        np.testing.assert_allclose(out, crane.dynamics(0.3, x, u, d), rtol=1e-12, atol=1e-15)


@numba.njit(cache=True)
def _rk4_crane_nb(p, t, x, u, d, dt, work):
    # the plant as a global (inlined): cached, unlike a call from Python with a function argument
    rk4_nb(crane_dynamics_nb, p, t, x, u, d, dt, work)


def test_rk4_twin_agrees_with_rk4_on_the_crane():
    crane = GantryCrane()
    rng = np.random.default_rng(6)
    work = np.empty((5, 6))
    for _ in range(20):
        x = rng.normal(size=6)
        x[1] = rng.uniform(0.5, 5.0)
        u, d = rng.normal(size=2), rng.normal(size=1)
        want = rk4(crane.dynamics, 0.1, x, u, d, 1e-2)
        got = x.copy()
        _rk4_crane_nb(crane.plant_parameters, 0.1, got, u, d, 1e-2, work)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("which", [0, 1], ids=["chadc", "integral"])
def test_linear_law_twin_steps_as_the_controller_does(which):
    _, makers = _crane_controllers(dt=1e-2)
    ref, twin = makers[which](), makers[which]()
    rng = np.random.default_rng(7 + which)
    e0 = rng.normal(size=6)
    ref.reset(e0)
    twin.reset(e0)
    law = twin.linear_law()
    xi, z = twin.law_state()
    u, d_hat, work = np.empty(2), np.empty(1), np.empty(6 + 2 + xi.size)
    for _ in range(10):
        x, x_ref, u_ref = rng.normal(size=6), rng.normal(size=6), rng.normal(size=2)
        want = ref.step(x, x_ref, u_ref)
        linear_law_step_nb(law, x, x_ref, u_ref, xi, z, u, d_hat, work)
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d_hat, ref.d_hat, rtol=1e-12, atol=1e-12)
    twin.load_law_state(xi, z, d_hat)
    for attr in ("xi", "z", "d_hat"):
        if hasattr(ref, attr):
            np.testing.assert_allclose(getattr(twin, attr), getattr(ref, attr), rtol=1e-12)


# ------------------------------------------------------------------ vectorised pieces
def test_plan_evaluate_many_is_evaluate_at_each_instant_past_the_end_too():
    crane = GantryCrane()
    start = np.zeros((2, 5))
    start[1, 0] = -3.0
    mpc = FlatMpc(crane)
    plan = mpc.solve(1.0, start, crane_reference).plan
    times = np.concatenate([[0.5, 1.0], np.linspace(1.0, 8.0, 37), [7.0, 9.5]])  # 7 s: the end
    many = plan.evaluate_many(times, 4)
    assert many.shape == (2, 5, times.size)
    for j, tt in enumerate(times):
        np.testing.assert_allclose(many[:, :, j], plan.evaluate(tt, 4), rtol=1e-12, atol=1e-12)


def test_jets_with_a_trailing_time_axis_are_the_jets_of_each_instant():
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(5, 7)), rng.normal(size=(5, 7))
    b[0] += 3.0  # away from zero: quotients and roots
    A, B = Jet(a), Jet(b)
    cases = [
        lambda P, Q: P * Q,
        lambda P, Q: P / Q,
        lambda P, Q: Q.sqrt(),
        lambda P, Q: 2.0 - P,
        lambda P, Q: atan2(P, Q),
        lambda P, Q: sin_cos(P)[0],
        lambda P, Q: sin_cos(P)[1],
        lambda P, Q: P.shift().integrate(P.c[0]),
        lambda P, Q: Jet.from_derivatives(P.derivatives()),
    ]
    for op in cases:
        many = op(A, B).c
        for j in range(7):
            one = op(Jet(a[:, j]), Jet(b[:, j])).c
            np.testing.assert_allclose(many[:, j], one, rtol=1e-13, atol=1e-13)


# ------------------------------------------------------------------ configuration errors
def test_an_unknown_engine_is_a_config_error_naming_it_and_the_choices():
    with pytest.raises(ConfigError, match="engine: expected one of numpy, compiled, got 'jax'"):
        simulate_flat(
            DoubleIntegrator(), None, None, _step_reference, 1.0, np.zeros(2), engine="jax"
        )


def test_a_system_without_a_compiled_plant_is_a_config_error_naming_it_and_the_member():
    members = {
        k: v
        for k, v in vars(DoubleIntegrator).items()
        if k not in ("compiled_dynamics", "plant_parameters")
    }
    bare = type("BareIntegrator", (), members)()
    assert isinstance(bare, FlatSystem) and not isinstance(bare, CompiledPlant)
    assert isinstance(DoubleIntegrator(), CompiledPlant)
    ctl = _di_controllers()[0]()
    with pytest.raises(ConfigError, match="BareIntegrator lacks compiled_dynamics, plant_param"):
        simulate_flat(
            bare, FlatMpc(bare), ctl, _step_reference, 0.1, np.zeros(2), engine="compiled"
        )
    bare.compiled_dynamics, bare.plant_parameters = (lambda *a: None), np.zeros(0)
    with pytest.raises(ConfigError, match="expected a numba-jitted function"):
        simulate_flat(
            bare, FlatMpc(bare), ctl, _step_reference, 0.1, np.zeros(2), engine="compiled"
        )


def test_a_controller_without_a_linear_law_is_a_config_error_naming_it():
    class Opaque:
        d_hat = np.zeros(1)

        def reset(self, e):
            pass

        def step(self, x, x_ref, u_ref):
            return u_ref

    system = DoubleIntegrator()
    with pytest.raises(ConfigError, match="Opaque lacks linear_law, law_state, load_law_state"):
        simulate_flat(
            system, FlatMpc(system), Opaque(), _step_reference, 0.1, np.zeros(2), engine="compiled"
        )


def test_flat_maps_without_a_trailing_time_axis_are_a_config_error():
    class Scalar(DoubleIntegrator):
        def flat_to_state_input(self, sigma):
            return np.array([np.mean(sigma[0, 0]), 0.0]), np.zeros(1)  # one instant only

    system = Scalar()
    with pytest.raises(ConfigError, match=r"Scalar.flat_to_state_input given sigma \(1, 3, 100\)"):
        simulate_flat(
            system,
            FlatMpc(system),
            _di_controllers()[0](),
            _step_reference,
            0.1,
            np.zeros(2),
            engine="compiled",
        )


@numba.njit(cache=True)
def _five_argument_plant_nb(t, x, u, d, out):  # no parameter vector p
    out[0] = x[1]
    out[1] = u[0] + d[0]


def _compiled_flight(system, controller=None, dt=1e-3):
    ctl = controller if controller is not None else _di_controllers()[0]()
    return simulate_flat(
        system, FlatMpc(system), ctl, _step_reference, 0.1, np.zeros(2), dt=dt, engine="compiled"
    )


def test_a_plant_of_the_wrong_signature_is_a_config_error_naming_the_member():
    class FiveArguments(DoubleIntegrator):
        compiled_dynamics = staticmethod(_five_argument_plant_nb)

    with pytest.raises(ConfigError) as exc:
        _compiled_flight(FiveArguments())
    assert str(exc.value).startswith(
        "FiveArguments.compiled_dynamics: does not compile as f(t, x, u, d, p, out) with t a "
        "float64 and five float64 1-D arrays, returning nothing: "
    )


def test_a_plant_bound_as_a_method_is_told_to_be_a_staticmethod():
    class Bound(DoubleIntegrator):
        compiled_dynamics = double_integrator_nb  # a method once looked up on an instance

    with pytest.raises(ConfigError) as exc:
        _compiled_flight(Bound())
    assert str(exc.value) == (
        "Bound.compiled_dynamics: expected a numba-jitted function f(t, x, u, d, p, out), got "
        "method: in a class body write compiled_dynamics = staticmethod(f)"
    )


def test_flat_maps_that_fail_on_a_time_axis_are_a_config_error_naming_them():
    class Floats(DoubleIntegrator):
        def flat_to_state_input(self, sigma):
            return np.array([float(sigma[0, 0]), float(sigma[0, 1])]), np.zeros(1)

    with pytest.raises(ConfigError) as exc:
        _compiled_flight(Floats())
    assert str(exc.value).startswith(
        'engine="compiled": Floats.flat_to_state_input must take sigma with a trailing time '
        "axis, (1, 3, 100), and failed on it: "
    )


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_a_controller_built_for_another_step_is_a_config_error(engine):
    system = DoubleIntegrator()
    ctl = _di_controllers()[0]()  # built for 1 ms
    with pytest.raises(ConfigError) as exc:
        simulate_flat(
            system, FlatMpc(system), ctl, _step_reference, 0.1, np.zeros(2), dt=2e-3, engine=engine
        )
    assert str(exc.value) == (
        f"{type(ctl).__name__} was built for steps of 0.001 s, the loop's dt is 0.002 s: "
        "build it with the loop's dt"
    )
