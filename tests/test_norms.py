"""Checks of the H-infinity norm and of the synthesis that would catch a wrong answer.

The norm: systems with a feedthrough D whose peak is away from w = 0, against a dense sweep
refined by a scalar optimiser (the Hamiltonian's B R^-1 D^T C coupling matters only there).
The synthesis: LMI (50) itself solved for the paper's gains, an infeasible gamma that reaches the
solver, the post-solve check, the SCS fallback and the gain-budget search giving up.
"""

from __future__ import annotations

import sys
import warnings

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from cadc import QuadrotorParams, SynthesisError
from cadc.errors import ConfigError, ShapeError
from cadc.synthesis import (
    PAPER_K,
    PAPER_L,
    chadc_lmi,
    hinf_norm,
    synthesize_chadc,
    synthesize_integral_hinf,
)


def _sigma(A, B, C, D, w):
    G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
    return np.linalg.svd(G, compute_uv=False)[0]


def _peak(A, B, C, D):
    """(peak gain, its frequency): dense log sweep, then Brent's method around the best point."""
    w = np.concatenate([[0.0], np.logspace(-3, 3, 6000), np.abs(np.linalg.eigvals(A).imag)])
    s = np.array([_sigma(A, B, C, D, wi) for wi in w])
    i = int(np.argmax(s))
    lo, hi = (w[i] * 0.98, w[i] * 1.02) if w[i] > 0 else (0.0, 1e-3)
    res = minimize_scalar(
        lambda x: -_sigma(A, B, C, D, x), bounds=(lo, hi), method="bounded",
        options={"xatol": 1e-10},
    )  # fmt: skip
    return (max(s[i], -res.fun), res.x if -res.fun > s[i] else w[i])


def test_feedthrough_with_a_resonant_peak():
    # G = wn^2 / (s^2 + 2 zeta wn s + wn^2) + d: the peak is near wn, far from w = 0.
    wn, zeta, d = 4.0, 0.1, 0.7
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    B = np.array([[0.0], [wn**2]])
    C = np.array([[1.0, 0.0]])
    D = np.array([[d]])
    peak, w_peak = _peak(A, B, C, D)
    assert w_peak > 3.0
    assert peak > 1.0 + d  # far above the DC gain 1 + d
    h = hinf_norm(A, B, C, D, tol=1e-8)
    assert peak <= h * (1 + 1e-9)
    assert h == pytest.approx(peak, rel=1e-6)


def test_feedthrough_mimo_peak_away_from_dc():
    rng = np.random.default_rng(7)
    A = np.array(
        [[-0.2, 3.0, 0.0, 0.0], [-3.0, -0.2, 0.0, 0.0], [0.0, 0.0, -1.0, 0.5], [0, 0, 0, -2.0]]
    )
    B = rng.normal(size=(4, 2))
    C = rng.normal(size=(3, 4))
    D = rng.normal(size=(3, 2))
    peak, w_peak = _peak(A, B, C, D)
    assert w_peak > 1.0
    h = hinf_norm(A, B, C, D, tol=1e-8)
    assert h == pytest.approx(peak, rel=1e-6)


def test_feedthrough_only_and_zero_input():
    D = np.array([[3.0, 4.0]])
    assert hinf_norm(np.array([[-1.0]]), np.zeros((1, 2)), np.array([[1.0]]), D) == 5.0
    assert hinf_norm(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[2.0]]) == 2.0


# ---------------------------------------------------------------- LMI (50) for the paper's gains


def _lmi50_feasible(K, L, lam, params=None):
    """Is there V1 > 0, W2 > 0 (and any gamma) with LMI (50) < 0 for these fixed K, L?"""
    p = QuadrotorParams() if params is None else params
    V1 = cp.Variable((12, 12), symmetric=True)
    W2 = cp.Variable((6, 6), symmetric=True)
    g2 = cp.Variable(nonneg=True)
    M = chadc_lmi(V1, W2, K @ V1, W2 @ L, p, g2, lam)
    eps = 1e-6
    problem = cp.Problem(
        cp.Minimize(g2), [M << -eps * np.eye(54), V1 >> eps * np.eye(12), W2 >> eps * np.eye(6)]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "inaccurate" is read from the status
        problem.solve(solver="CLARABEL")
    return problem.status


def test_paper_gains_have_no_lyapunov_certificate_for_lmi50_at_lam_2():
    """With K, L fixed at the paper's, (50) is linear in V1, W2, gamma^2: no V1, W2 exist at
    lambda = 2 for any gamma; at lambda = 1 they do (the test can tell the two apart), and the
    synthesised gains pass at lambda = 2."""
    assert _lmi50_feasible(PAPER_K, PAPER_L, 2.0) in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
    assert _lmi50_feasible(PAPER_K, PAPER_L, 1.0) == cp.OPTIMAL
    g = synthesize_chadc(QuadrotorParams())
    assert _lmi50_feasible(g.K, g.L, 2.0) == cp.OPTIMAL


# ---------------------------------------------------------------- synthesis failure paths


def _patch_everywhere(monkeypatch, name, original, replacement):
    """Replace ``name`` in every loaded cadc module that holds ``original`` (robust to moves)."""
    hit = 0
    for mod_name, mod in list(sys.modules.items()):
        if mod_name.startswith("cadc") and getattr(mod, name, None) is original:
            monkeypatch.setattr(mod, name, replacement)
            hit += 1
    assert hit, f"{name} is not used by any cadc module"


@pytest.fixture
def solver_calls(monkeypatch):
    """cvxpy's solve with a switchboard: {solver: "error" | "ok" | "clarabel"}; records calls."""
    calls: list[str] = []
    plan: dict[str, str] = {}
    original = cp.Problem.solve

    def solve(self, *args, solver=None, **kwargs):
        calls.append(solver)
        what = plan.get(solver, "ok")
        if what == "error":
            raise cp.error.SolverError(f"{solver} disabled by the test")
        if what == "clarabel":  # stand in for SCS, which needs its 30 s limit on these LMIs
            return original(self, solver="CLARABEL")
        return original(self, *args, solver=solver, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", solve)
    return calls, plan


def test_infeasible_gamma_is_refused_by_the_solve_not_a_pre_check(solver_calls):
    calls, plan = solver_calls
    plan["SCS"] = "error"  # SCS would spend its 5 000 iterations to say the same
    with pytest.raises(SynthesisError, match=r"has no solution for gamma = 0\.02") as exc:
        synthesize_chadc(QuadrotorParams(mass=0.501), gamma=0.02)
    assert "cannot hold" not in str(exc.value)  # the arithmetic pre-check is not what refused
    assert calls[0] == "CLARABEL"  # the LMI was handed to the solver
    # and the same solve succeeds at a feasible gamma
    synthesize_chadc(QuadrotorParams(mass=0.501), gamma=0.2)


def test_scs_fallback_when_the_first_solver_errors(solver_calls):
    calls, plan = solver_calls
    plan["CLARABEL"] = "error"
    plan["SCS"] = "clarabel"
    g = synthesize_chadc(QuadrotorParams(mass=0.502), gamma=0.8)
    assert calls == ["CLARABEL", "SCS"]
    assert g.hinf_norm <= 0.8 and np.max(g.controller_poles.real) < 0


def test_both_solvers_failing_is_a_synthesis_error(solver_calls):
    calls, plan = solver_calls
    plan["CLARABEL"] = plan["SCS"] = "error"
    with pytest.raises(SynthesisError, match=r"CLARABEL/SCS returned status 'solver error'"):
        synthesize_chadc(QuadrotorParams(mass=0.503), gamma=0.8)
    with pytest.raises(SynthesisError, match="solver error"):
        synthesize_integral_hinf(QuadrotorParams(mass=0.503))
    assert calls.count("SCS") == 2


def test_post_solve_check_rejects_a_norm_above_gamma(monkeypatch):
    _patch_everywhere(monkeypatch, "hinf_norm", hinf_norm, lambda *a, **k: 10.0)
    with pytest.raises(SynthesisError, match=r"H-infinity norm 10 exceeds gamma = 0\.8"):
        synthesize_chadc(QuadrotorParams(mass=0.504), gamma=0.8)
    with pytest.raises(SynthesisError, match=r"baseline H-infinity norm 10 exceeds"):
        synthesize_integral_hinf(QuadrotorParams(mass=0.504))


def test_post_solve_check_rejects_unstable_gains(monkeypatch):
    """A solver answer whose poles are not in the left half-plane is refused (here the
    eigenvalues the check reads are made unstable)."""
    real_eigvals = np.linalg.eigvals

    def shifted(M):
        return real_eigvals(M) + (100.0 if M.shape[0] in (12, 16) else 0.0)

    monkeypatch.setattr(np.linalg, "eigvals", shifted)
    with pytest.raises(SynthesisError, match="not Hurwitz"):
        synthesize_chadc(QuadrotorParams(mass=0.505), gamma=0.8)
    with pytest.raises(SynthesisError, match="does not stabilise"):
        synthesize_integral_hinf(QuadrotorParams(mass=0.505))


def test_gain_budget_search_gives_up_below_the_smallest_region():
    with pytest.raises(SynthesisError, match=r"max \|K\| <= 1 found.*raise max_gain"):
        synthesize_integral_hinf(QuadrotorParams(), max_gain=1.0)


# ------------------------------------------------------------- hinf_norm: inputs, edges, its search
# (names contain "hinf": tools/mutation.py selects this module's tests with -k "hinf or ...")


def _lag():
    """G = 1 / (s + 1): the peak 1 is at w = 0."""
    return np.array([[-1.0]]), np.array([[1.0]]), np.array([[1.0]])


def test_hinf_norm_reads_text_input_as_floats():
    A, B, C, D = *_test_mimo(), np.array([[0.5, -0.25], [0.0, 1.0], [2.0, 0.0]])
    expected = hinf_norm(A, B, C, D)

    def text(M):
        return [[repr(float(v)) for v in row] for row in M]

    assert hinf_norm(text(A), text(B), text(C), text(D)) == expected


def _test_mimo():
    A = np.array([[-0.2, 3.0, 0.0], [-3.0, -0.2, 0.0], [0.0, 0.0, -1.0]])
    B = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0], [1.0, -1.0, 0.0]])
    return A, B, C


def test_hinf_norm_errors():
    shapes = (
        r"^hinf_norm: inconsistent shapes A \(1,\), B \(1, 1\), C \(1, 1\); "
        r"expected A \(n, n\), B \(n, m\), C \(p, n\)$"
    )
    with pytest.raises(ShapeError, match=shapes):
        hinf_norm(np.array([-1.0]), np.ones((1, 1)), np.ones((1, 1)))  # A a vector
    with pytest.raises(ShapeError, match=r"^hinf_norm: expected D of shape \(1, 1\), got \(2,\)$"):
        hinf_norm(*_lag(), np.zeros(2))
    with pytest.raises(ConfigError, match=r"^hinf_norm: A, B, C must be finite$"):
        hinf_norm(np.array([[np.nan]]), np.ones((1, 1)), np.ones((1, 1)))


def test_hinf_norm_of_poles_on_the_imaginary_axis_is_infinite():
    assert hinf_norm(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1))) == np.inf  # integrator
    osc = np.array([[0.0, 1.0], [-1.0, 0.0]])  # undamped oscillator
    assert hinf_norm(osc, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])) == np.inf


def test_hinf_norm_without_inputs_or_outputs_is_zero():
    A = np.array([[-1.0]])
    assert hinf_norm(A, np.zeros((1, 0)), np.ones((1, 1))) == 0.0
    assert hinf_norm(A, np.ones((1, 1)), np.zeros((0, 1))) == 0.0


def test_hinf_norm_of_a_zero_transfer_with_nonzero_b_and_c():
    # input to state 1 only, output from state 2 only: G = 0, though B and C are not zero
    A = np.diag([-1.0, -2.0])
    h = hinf_norm(A, np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]]))
    assert 0.0 < h < 1e-11


def test_hinf_norm_first_bound_at_the_peak_gives_one_hamiltonian_check(monkeypatch):
    seen = []
    _spy_frequencies(monkeypatch, seen)
    # the peak 1 of the lag is its DC gain: H at gamma = (1 + 2 tol) has real eigenvalues only
    assert hinf_norm(*_lag(), tol=0.01) == pytest.approx(1.02, rel=1e-14)
    assert seen == [0.0, 1.0]  # w = 0 and the pole's |p|; no midpoint evaluated


def test_hinf_norm_first_bound_at_the_least_damped_pole(monkeypatch):
    seen = []
    _spy_frequencies(monkeypatch, seen)

    # a real pole first, then a lightly damped pair at 2 rad/s, then a damped one at 20 rad/s
    A = np.zeros((5, 5))
    A[0, 0] = -1.0
    A[1:3, 1:3] = _pair(2.0, 0.05)
    A[3:5, 3:5] = _pair(20.0, 0.5)
    B, C = np.ones((5, 1)), np.ones((1, 5))
    assert abs(np.abs(np.linalg.eigvals(A)[0]) - 2.0) > 0.5  # not the first pole numpy returns
    h = hinf_norm(A, B, C, tol=1e-8)
    assert seen[:2] == [0.0, pytest.approx(2.0, rel=1e-12)]
    peak, _ = _peak(A, B, C, np.zeros((1, 1)))
    assert h == pytest.approx(peak, rel=1e-6)


def _resonance():
    """wn^2 / (s^2 + 2 zeta wn s + wn^2), wn 4, zeta 0.1; its peak 1 / (2 zeta sqrt(1 - zeta^2))."""
    wn, zeta = 4.0, 0.1
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    return A, np.array([[0.0], [wn**2]]), np.array([[1.0, 0.0]]), 1.0 / (0.2 * np.sqrt(0.99))


def _spy_sigma(monkeypatch, fake=None):
    from cadc.inner.synthesis import norms

    seen = []
    real = norms._sigma_max

    def spy(A, B, C, D, w):
        seen.append(real(A, B, C, D, w) if fake is None else fake(len(seen)))
        return seen[-1]

    monkeypatch.setattr(norms, "_sigma_max", spy)
    return seen


def test_hinf_norm_stops_when_a_midpoint_no_longer_raises_the_bound(monkeypatch):
    # tol = 1e-13: near the peak H's eigenvalues are judged imaginary only numerically; the
    # search stops there and returns (1 + 2 tol) times the largest gain it evaluated
    A, B, C, peak = _resonance()
    seen = _spy_sigma(monkeypatch)
    tol = 1e-13
    h = hinf_norm(A, B, C, tol=tol)
    assert h == (1.0 + 2.0 * tol) * max(seen)
    assert seen[-1] <= max(seen[:-1]) * (1.0 + tol)  # the last midpoint did not raise it
    assert peak * (1.0 - 1e-15) <= h <= peak * (1.0 + 2.5 * tol)


def test_hinf_norm_search_stops_after_100_steps(monkeypatch):
    # every gain evaluated 1 % above the last and far below the peak: the search never
    # converges and returns the bound after its 100th Hamiltonian step
    A, B, C, peak = _resonance()
    seen = _spy_sigma(monkeypatch, fake=lambda k: 1e-3 * 1.01**k)
    h = hinf_norm(A, B, C, tol=1e-3)
    assert len(seen) == 2 + 100  # w = 0 and the pole, then one midpoint per step
    assert h == (1.0 + 2e-3) * seen[-1] and h < peak


def test_hinf_norm_stops_at_a_gain_within_tol_of_the_bound(monkeypatch):
    # made-up gains: w = 0 and the pole give a; the first midpoint gives a (1 + tol), which does
    # not raise the bound by more than tol: the search stops there
    A, B, C, _ = _resonance()
    a, tol = 1e-3, 1e-3
    seen = _spy_sigma(monkeypatch, fake=lambda k: [a, a, a * (1.0 + tol)][k] if k < 3 else 2 * a)
    h = hinf_norm(A, B, C, tol=tol)
    assert len(seen) == 3 and h == (1.0 + 2.0 * tol) * (a * (1.0 + tol))
    seen.clear()
    half = [a, a, a * (1.0 + tol / 2)]
    _spy_sigma(monkeypatch, fake=lambda k: half[k] if k < 3 else 2 * a)
    assert hinf_norm(A, B, C, tol=tol) == (1.0 + 2.0 * tol) * (a * (1.0 + tol / 2))


def test_hinf_norm_evaluates_the_midpoints_of_consecutive_crossings(monkeypatch):
    freqs = []
    _spy_frequencies(monkeypatch, freqs)

    # the least damped pair (2 rad/s) starts the search below the higher peak at 20 rad/s:
    # gamma then crosses the gain twice near each peak, and the midpoints are near 2, between
    # the peaks, and near 20
    A = np.zeros((4, 4))
    A[0:2, 0:2] = _pair(2.0, 0.04)
    A[2:4, 2:4] = _pair(20.0, 0.05)
    B, C = np.ones((4, 1)), np.array([[1.0, 0.0, 20.0, 0.0]])
    h = hinf_norm(A, B, C, tol=1e-8)
    assert freqs[1] == pytest.approx(2.0, rel=1e-12)
    first = freqs[2:5]  # the first step's three midpoints
    assert first[0] == pytest.approx(2.0, rel=0.05) and first[2] == pytest.approx(20.0, rel=0.05)
    assert 5.0 < first[1] < 15.0
    peak, _ = _peak(A, B, C, np.zeros((1, 1)))
    assert h == pytest.approx(peak, rel=1e-6)


def _threshold_point(y):
    """x with x == 1e-8 * 1.0 * (1.0 + |x + iy|) in floating point (the lag's scale is 1)."""
    x = 1e-8 * (1.0 + y)
    for _ in range(50):
        x = 1e-8 * 1.0 * (1.0 + np.abs(complex(x, y)))
    assert np.abs(x) == 1e-8 * 1.0 * (1.0 + np.abs(np.array([complex(x, y)])))[0]
    return x


@pytest.mark.parametrize(
    ("eig", "imaginary"),
    [
        (1.5e-8 + 0.1j, False),  # |Re| 1.5e-8 above 1e-8 (1 + 0.1): a genuine off-axis pair
        (0.5e-8 + 0.1j, True),  # below it: on the axis, numerically
        (0.5e-8 + 0.0j, True),  # a real pair that small: a crossing at w = 0
        (_threshold_point(0.1) + 0.1j, False),  # exactly on the threshold: not below it
    ],
)
def test_hinf_norm_imaginary_eigenvalue_threshold(monkeypatch, eig, imaginary):
    # the lag (max|A| = 1) with H's eigenvalues replaced: which count as imaginary decides
    # whether the search evaluates their midpoint
    real_eigvals = np.linalg.eigvals

    def eigvals(M):
        if M.shape == (2, 2):  # H
            if eig.imag == 0.0:  # a real pair
                return np.array([eig, -eig])
            return np.array([eig, -eig.conjugate(), eig.conjugate(), -eig])  # a quadruple
        return real_eigvals(M)

    monkeypatch.setattr(np.linalg, "eigvals", eigvals)
    freqs = []
    _spy_frequencies(monkeypatch, freqs)
    hinf_norm(*_lag(), tol=1e-6)
    assert freqs == ([0.0, 1.0, eig.imag] if imaginary else [0.0, 1.0])


def _pair(wn, zeta):
    """A lightly damped 2 x 2 block with poles -zeta wn +- j wn sqrt(1 - zeta^2)."""
    wd = wn * np.sqrt(1 - zeta**2)
    return np.array([[-zeta * wn, wd], [-wd, -zeta * wn]])


def _spy_frequencies(monkeypatch, freqs):
    from cadc.inner.synthesis import norms

    real = norms._sigma_max

    def spy(A, B, C, D, w):
        freqs.append(w)
        return real(A, B, C, D, w)

    monkeypatch.setattr(norms, "_sigma_max", spy)
