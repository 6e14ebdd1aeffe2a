"""The flat-system interface: jets, the generic MPC, CHADC on a linear model, the double
integrator (a system of a few lines that uses nothing of the quadrotor) and the gantry crane."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numba
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import quad

from cadc.flat.bspline import BSplineBasis
from cadc.flatsys import (
    CompositeController,
    CraneParams,
    FlatMpc,
    FlatMpcSettings,
    FlatRow,
    GantryCrane,
    IntegralController,
    LinearModel,
    PlanStatus,
    check_system,
    compensation_gain,
    integral_lqr,
)
from cadc.flatsys.jet import Jet, atan2, sin_cos
from cadc.outer.spline import output_cost
from cadc.sim.flatsys import simulate_flat

t = sp.symbols("t")


def _derivs(f, t0: float, K: int) -> np.ndarray:
    return np.array([float(sp.diff(f, t, k).subs(t, t0)) for k in range(K + 1)])


# ---------------------------------------------------------------------------------- jets
def test_jet_operations_agree_with_symbolic_differentiation():
    fa, fb = sp.sin(t) + 2 + t**3 / 7, sp.exp(t / 3) * sp.cos(2 * t) + 1.5
    a, b = (Jet.from_derivatives(_derivs(f, 0.37, 5)) for f in (fa, fb))
    cases = [
        (a * b, fa * fb),
        (a / b, fa / fb),
        (a.sqrt(), sp.sqrt(fa)),
        (3 - a, 3 - fa),
        (atan2(a, b), sp.atan2(fa, fb)),
        (sin_cos(a)[0], sp.sin(fa)),
        (sin_cos(a)[1], sp.cos(fa)),
        (2 / b, 2 / fb),
    ]
    for jet, f in cases:
        np.testing.assert_allclose(jet.derivatives(), _derivs(f, 0.37, 5), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------- QP pieces
def test_output_cost_is_the_integral_it_claims():
    """P' H0 P - 2 P' G r + const against scipy quadrature of eq. (21) for one output."""
    basis = BSplineBasis.clamped(7, (0.2, 0.5))
    T, wq, wr, ws = 4.0, 2.0, 1.5, 0.3
    H0, G, nodes = output_cost(basis, T, wq, wr, ws)
    rng = np.random.default_rng(3)
    P = rng.normal(size=basis.n)

    def r(tt):
        return 0.3 * tt**2 - tt + 1.0  # polynomial: the node rule is exact for it

    def s(tt, k=0):
        return float(basis.evaluate(tt / T, k) @ P) / T**k

    pts = list(basis.spans * T)
    track = quad(lambda tt: (s(tt) - r(tt)) ** 2, 0, T, points=pts, epsabs=1e-12)[0]
    accel = quad(lambda tt: s(tt, 2) ** 2, 0, T, points=pts, epsabs=1e-12)[0]
    J = wq * (s(T) - r(T)) ** 2 + wr * track + ws * accel
    const = wq * r(T) ** 2 + wr * quad(lambda tt: r(tt) ** 2, 0, T)[0]
    np.testing.assert_allclose(P @ H0 @ P - 2 * P @ G @ r(nodes) + const, J, rtol=1e-9)


# ------------------------------------------------------------------ double integrator
@numba.njit(cache=True)
def double_integrator_nb(t, x, u, d, p, out):
    """The compiled twin of DoubleIntegrator.dynamics (CompiledPlant.compiled_dynamics)."""
    out[0] = x[1]
    out[1] = u[0] + d[0]


class DoubleIntegrator:
    """p'' = u + d, |p''| <= 1: the test system (nothing of the quadrotor), compiled plant too."""

    output_names, state_names, input_names = ("p",), ("p", "v"), ("a",)
    disturbance_names, flat_order = ("d",), 2
    compiled_dynamics, plant_parameters = staticmethod(double_integrator_nb), np.zeros(0)

    def flat_to_state_input(self, sigma):
        return np.array([sigma[0, 0], sigma[0, 1]]), np.array([sigma[0, 2]])

    def state_to_flat(self, x):
        return np.array([[x[0], x[1]]])

    def constraint_rows(self):
        return (FlatRow(2, (1.0,), 1.0, "a+"), FlatRow(2, (-1.0,), 1.0, "a-"))

    def linearisation(self):
        return LinearModel(
            np.array([[0, 1.0], [0, 0]]),
            np.array([[0], [1.0]]),
            np.array([[0], [1.0]]),
            np.array([[1.0, 0]]),
        )

    def dynamics(self, t, x, u, d):
        return np.array([x[1], u[0] + d[0]])

    def outputs(self, x):
        return x[:1]


def _step(value, q=1):
    return lambda ts: np.full((np.size(ts), q), value, dtype=float)


def test_double_integrator_plan_keeps_its_bound_on_a_1ms_grid_and_reaches_the_target():
    system = DoubleIntegrator()
    check_system(system)
    mpc = FlatMpc(system, FlatMpcSettings(horizon=6.0, replan_interval=0.5))
    res = mpc.solve(0.0, np.zeros((1, 5)), _step(4.0))
    assert res.status is PlanStatus.SOLVED
    grid = np.arange(0.0, 6.0, 1e-3)
    acc = np.array([res.plan.evaluate(tt, 2)[0, 2] for tt in grid])
    assert np.abs(acc).max() <= 1.0 + 1e-9
    assert np.abs(acc).max() > 0.95  # the bound is active: the check means something
    # the initial condition is matched to the 4th derivative
    np.testing.assert_allclose(res.plan.evaluate(0.0, 4), np.zeros((1, 5)), atol=1e-9)


def test_double_integrator_closed_loop_rejects_a_matched_disturbance():
    system = DoubleIntegrator()
    model = system.linearisation()
    assert model.matched == (0,) and model.mismatched == ()
    K = np.array([[-4.0, -4.0]])  # poles -2, -2
    L = np.array([[0.0, 3.0]])  # observer pole -3
    ctl = CompositeController(model, K, L, 1e-3)
    np.testing.assert_allclose(ctl.Kd, [[-1.0]], atol=1e-12)  # matched: cancel, -B^+ Bd
    run = simulate_flat(
        system,
        FlatMpc(system),
        ctl,
        _step(2.0),
        12.0,
        np.zeros(2),
        lambda tt: np.array([0.4 if tt >= 1.0 else 0.0]),
    )
    assert abs(run.x[-1, 0] - 2.0) < 1e-3 and abs(run.x[-1, 1]) < 1e-3
    assert abs(run.d_hat[-1, 0] - 0.4) < 1e-3
    assert all(s is PlanStatus.SOLVED for s in run.statuses)


def test_flatsys_imports_nothing_of_the_quadrotor():
    """The interface and its layers, statically: the quadrotor's model, parameters, flat maps
    and MPC are never reached from cadc.flatsys or cadc.sim.flatsys."""
    src = Path(__file__).resolve().parents[1] / "src"
    quadrotor = (
        "cadc.params",
        "cadc.models",
        "cadc.flat.flatness",
        "cadc.flat.plan",
        "cadc.outer.build",
        "cadc.outer.mpc",
        "cadc.outer.rows",
        "cadc.settings",
    )

    def deps(mod: str) -> set[str]:
        path = src / (mod.replace(".", "/") + ".py")
        if not path.exists():
            path = src / mod.replace(".", "/") / "__init__.py"
        out = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cadc"):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    has = (src / (sub.replace(".", "/") + ".py")).exists()
                    out.add(sub if has else node.module)
        return out

    seen, todo = (
        set(),
        [
            "cadc.flatsys.crane",
            "cadc.flatsys.mpc",
            "cadc.flatsys.control",
            "cadc.sim.flatsys",
            "cadc.inner.synthesis.linear",
        ],
    )
    while todo:
        m = todo.pop()
        if m not in seen and m.count(".") >= 1:
            seen.add(m)
            todo += [d for d in deps(m) if d != "cadc.inner.synthesis"]  # its lazy __init__
    assert not [m for m in seen if m.startswith(quadrotor)], sorted(seen)


# ---------------------------------------------------------------------------------- crane
def _crane_symbolic(xL, yL, g):
    theta = sp.atan2(-sp.diff(xL, t, 2), sp.diff(yL, t, 2) + g)
    rope = -yL / sp.cos(theta)
    xc = xL - rope * sp.sin(theta)
    return xc, rope, theta


@pytest.mark.parametrize("t0", [0.0, 0.7, 1.9])
def test_crane_flat_maps_agree_with_symbolic_differentiation(t0):
    g = 9.81
    xL = 2 * sp.sin(0.8 * t) + 0.3 * t**2
    yL = -3 + 0.4 * sp.cos(1.3 * t) + 0.1 * t
    crane = GantryCrane(CraneParams(gravity=g))
    sigma = np.array([_derivs(xL, t0, 4), _derivs(yL, t0, 4)])
    x, u = crane.flat_to_state_input(sigma)
    xc, rope, theta = _crane_symbolic(xL, yL, g)
    want_x = [
        float(e.subs(t, t0))
        for e in (xc, rope, theta, sp.diff(xc, t), sp.diff(rope, t), sp.diff(theta, t))
    ]
    want_u = [float(sp.diff(e, t, 2).subs(t, t0)) for e in (xc, rope)]
    np.testing.assert_allclose(x, want_x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u, want_u, rtol=0, atol=1e-9)
    # the map's state obeys the plant with no wind: theta'' of the plant = theta'' symbolic
    ddth = float(sp.diff(theta, t, 2).subs(t, t0))
    assert abs(crane.dynamics(t0, x, u, np.zeros(1))[5] - ddth) < 1e-9
    np.testing.assert_allclose(crane.state_to_flat(x), sigma[:, :2], atol=1e-12)


def test_crane_swing_rows_are_exactly_the_swing_limit():
    crane = GantryCrane()
    rows = [r for r in crane.constraint_rows() if r.name.startswith("swing")]
    rng = np.random.default_rng(0)
    lim = math.radians(crane.params.max_swing_deg)
    for _ in range(2000):
        sigma = np.zeros((2, 3))
        sigma[:, 2] = rng.normal(scale=[2.0, 3.0])
        sigma[1, 2] = max(sigma[1, 2], -crane.params.gravity + 0.1)  # a taut rope
        inside = all(r.value(sigma) <= 0 for r in rows)
        assert inside == (abs(crane.swing_of(sigma)) <= lim)


def test_crane_plan_keeps_every_row_between_samples_on_a_1ms_grid():
    crane = GantryCrane()
    mpc = FlatMpc(crane)
    start = np.zeros((2, 5))
    start[1, 0] = -3.0
    res = mpc.solve(
        0.0,
        start,
        lambda ts: np.column_stack([np.full(np.size(ts), 12.0), np.full(np.size(ts), -2.0)]),
    )
    assert res.status is PlanStatus.SOLVED
    grid = np.arange(0.0, mpc.settings.horizon + 1e-12, 1e-3)
    sig = np.array([res.plan.evaluate(tt, 4) for tt in grid])
    swing = np.degrees([abs(crane.swing_of(s)) for s in sig])
    assert swing.max() <= crane.params.max_swing_deg + 1e-9
    assert swing.max() > crane.params.max_swing_deg - 0.2  # the swing bound is active
    worst = max(mpc.row_values(s).max() for s in sig)
    assert worst <= 1e-9


CRANE_PATH = np.array([[0, 0, -3], [1.5, 0, -2.5], [6.5, 10, -2.5], [8, 10, -3], [16, 10, -3.0]])


def crane_reference(ts):
    ts = np.atleast_1d(ts)
    return np.column_stack(
        [
            np.interp(ts, CRANE_PATH[:, 0], CRANE_PATH[:, 1]),
            np.interp(ts, CRANE_PATH[:, 0], CRANE_PATH[:, 2]),
        ]
    )


def crane_wind(tt):
    return np.array([0.5 if 2.0 <= tt < 10.0 else (-0.3 if tt >= 11.0 else 0.0)])


@pytest.mark.slow
def test_crane_chadc_tracks_a_transfer_in_wind_better_than_the_baseline():
    from cadc.inner.synthesis import synthesize_linear_chadc

    crane = GantryCrane()
    model = crane.linearisation()
    assert model.mismatched == (0,)  # the wind on the load is mismatched
    gains = synthesize_linear_chadc(model, gamma=0.8, lam=0.2, decay=0.5, radius=4.0)
    K, Ki = integral_lqr(model, np.diag([10, 10, 10, 1, 1, 1.0]), np.eye(2), 3 * np.eye(2))
    x0 = np.array([0, 3, 0, 0, 0, 0.0])
    runs = {
        name: simulate_flat(crane, FlatMpc(crane), ctl, crane_reference, 16.0, x0, crane_wind)
        for name, ctl in (
            ("chadc", CompositeController(model, gains.K, gains.L, 1e-3)),
            ("baseline", IntegralController(model, K, Ki, 1e-3)),
        )
    }
    swing = {k: np.degrees(np.abs(r.x[:, 2]).max()) for k, r in runs.items()}
    to_plan = {
        k: np.sqrt(np.mean(np.sum((r.outputs - r.sigma[:, :, 0]) ** 2, 1))) for k, r in runs.items()
    }
    assert to_plan["chadc"] < to_plan["baseline"]
    assert swing["chadc"] < crane.params.max_swing_deg < swing["baseline"]
    assert runs["chadc"].rmse() < runs["baseline"].rmse()
    # the observer finds the wind (within the model error of the transfer)
    i = np.searchsorted(runs["chadc"].t, 9.5)
    assert abs(runs["chadc"].d_hat[i, 0] - 0.5) < 0.1


def test_compensation_gain_removes_the_offset_of_a_constant_mismatched_disturbance():
    model = GantryCrane().linearisation()
    K = np.array([[-6.0, 0, 17.0, -7.0, 0, -8.0], [0, -0.5, 0, 0, -1.0, 0]])
    Kd = compensation_gain(model, K)
    x_star = -np.linalg.solve(model.A + model.B @ K, (model.B @ Kd + model.Bd) @ [0.7])
    np.testing.assert_allclose(model.C @ x_star, 0.0, atol=1e-12)
    assert abs(x_star[2] - 0.7 / 9.81) < 1e-12  # the load hangs at atan(w / g), linearised
