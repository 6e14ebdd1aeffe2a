"""Gain synthesis: paper gains, the H-infinity norm, Theorem 5.1 LMIs, the baseline, gains files."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import ConfigError, QuadrotorParams, SynthesisError
from cadc.inner.synthesis import (
    PAPER_K,
    PAPER_L,
    ChadcGains,
    IntegralHinfGains,
    chadc_lmi,
    closed_loop_chadc,
    corrected_B3,
    format_report,
    hinf_norm,
    integral_augmentation,
    load_gains,
    paper_gains,
    save_gains,
    synthesize_chadc,
    synthesize_integral_hinf,
)
from cadc.models import hover_linearisation

MASSES = (0.3, 0.5, 1.0, 2.0)


def sweep_norm(A, B, C, D=None, w=None):
    """sigma_max of C (jwI - A)^-1 B + D on a dense log grid."""
    w = np.logspace(-3, 3, 4000) if w is None else w
    n = A.shape[0]
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else D
    return max(
        np.linalg.svd(C @ np.linalg.solve(1j * wi * np.eye(n) - A, B) + D, compute_uv=False)[0]
        for wi in w
    )


def has_pair(poles, s, tol=2e-3):
    return np.min(np.abs(poles - s)) < tol and np.min(np.abs(poles - np.conj(s))) < tol


# ---------------------------------------------------------------- model pieces


def test_paper_matrices_layout():
    assert PAPER_K.shape == (4, 12) and PAPER_L.shape == (6, 12)
    assert PAPER_K[1, 6] == -154 and PAPER_K[2, 7] == -154 and PAPER_K[3, 11] == -2.37
    assert np.all(PAPER_L[:, [0, 1, 2, 6, 7, 8]] == 0)
    assert PAPER_L[0, 3] == 0.8690 and PAPER_L[3, 9] == 5.0085 and PAPER_L[0, 10] == 0.0464
    with pytest.raises(ValueError):
        PAPER_K[0, 0] = 1.0  # read-only


def test_corrected_B3_rows():
    B3 = corrected_B3(QuadrotorParams())
    expected = np.zeros((12, 2))
    expected[10, 0] = -1 / 9.81
    expected[9, 1] = 1 / 9.81
    np.testing.assert_array_equal(B3, expected)


def test_closed_loop_shapes_and_blocks():
    p = QuadrotorParams()
    Abar, Bbar, Cm = closed_loop_chadc(PAPER_K, PAPER_L, p)
    _, _, Bd = hover_linearisation(p)
    assert Abar.shape == (18, 18) and Bbar.shape == (18, 8) and Cm.shape == (4, 18)
    np.testing.assert_allclose(Abar[:12, 12:], Bd)
    np.testing.assert_allclose(Abar[12:, 12:], -PAPER_L @ Bd)
    np.testing.assert_array_equal(Abar[12:, :12], 0)
    np.testing.assert_array_equal(Bbar[12:, 2:], np.eye(6))
    with pytest.raises(ConfigError, match=r"K: expected shape \(4, 12\)"):
        closed_loop_chadc(np.zeros((4, 11)), PAPER_L, p)


# ------------------------------------------ paper gains (docs/guide/paper.md, erratum 6)


@pytest.mark.parametrize("mass", [0.1, 0.5, 1.0, 2.0])
def test_paper_gains_poles_and_norm(mass):
    g = paper_gains(QuadrotorParams(mass=mass))
    cp_ = g.controller_poles
    for s in (-6.005 + 8.434j, -1.695 + 1.792j, -1.185 + 3.794j):
        assert has_pair(cp_, s)
    assert np.max(cp_.real) < 0 and np.max(g.observer_poles.real) < 0
    assert g.hinf_norm == pytest.approx(0.27, abs=0.01)  # erratum 6: about 0.27 < 0.8
    assert g.hinf_norm < 0.8
    assert g.source == "paper" and g.certified_gamma is None


def test_paper_gains_dc_gain_from_delta_f_exceeds_one_over_lambda():
    """docs/guide/paper.md, erratum 6: (50) with lambda = 2 bounds the gain from Delta f to z by
    1/lambda = 0.5; the
    printed gains have DC gain 44.5/66.5 = 0.67 from Delta f on the x row to x. The LMI itself
    is solved for these gains in test_norms.py."""
    p = QuadrotorParams()
    A, B, _ = hover_linearisation(p)
    Acl = A + B @ PAPER_K
    dc = -np.linalg.solve(Acl, np.eye(12))[0, 0]
    assert dc == pytest.approx(44.5 / 66.5, rel=1e-6)
    assert dc > 1 / 2.0


# ---------------------------------------------------------------- hinf_norm


def test_hinf_first_order_closed_form():
    # G(s) = b c / (s + a): peak at w = 0, |G| = b c / a.
    a, b, c = 2.0, 3.0, 0.5
    assert hinf_norm(np.array([[-a]]), np.array([[b]]), np.array([[c]])) == pytest.approx(
        b * c / a, rel=3e-6
    )


def test_hinf_second_order_resonance_closed_form():
    # G = wn^2 / (s^2 + 2 zeta wn s + wn^2): peak 1 / (2 zeta sqrt(1 - zeta^2)) for zeta < 1/sqrt2.
    wn, zeta = 3.0, 0.05
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    B = np.array([[0.0], [wn**2]])
    C = np.array([[1.0, 0.0]])
    expected = 1 / (2 * zeta * math.sqrt(1 - zeta**2))
    assert hinf_norm(A, B, C) == pytest.approx(expected, rel=1e-5)


def test_hinf_with_feedthrough():
    # G = 1/(s+1) + 1: peak 2 at w = 0.
    assert hinf_norm(
        np.array([[-1.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]])
    ) == pytest.approx(2.0, rel=3e-6)


def test_hinf_unstable_is_inf():
    assert hinf_norm(np.array([[0.1]]), np.array([[1.0]]), np.array([[1.0]])) == math.inf


def test_hinf_matches_sweep_on_paper_closed_loop():
    Abar, Bbar, Cm = closed_loop_chadc(PAPER_K, PAPER_L, QuadrotorParams())
    h = hinf_norm(Abar, Bbar, Cm)
    s = sweep_norm(Abar, Bbar, Cm)
    assert s <= h * (1 + 1e-6)  # the sweep can only find less
    assert h == pytest.approx(s, rel=1e-3)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6), m=st.integers(1, 3))
def test_hinf_matches_sweep_random(seed, n, m):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.1, 2.0)) * np.eye(n)
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(2, n))
    h = hinf_norm(A, B, C, tol=1e-8)
    # Sweep densely, and also right at the lightly damped pole frequencies.
    w = np.concatenate([np.logspace(-3, 3, 3000), np.abs(np.linalg.eigvals(A).imag)])
    s = sweep_norm(A, B, C, w=w)
    assert s <= h * (1 + 1e-6)
    assert h == pytest.approx(s, rel=2e-3)


# ---------------------------------------------------------------- CHADC synthesis


@pytest.fixture(scope="module", params=MASSES, ids=lambda m: f"m={m}")
def synthesized(request):
    return synthesize_chadc(QuadrotorParams(mass=request.param), gamma=0.8, lam=2.0)


def test_synthesized_gains_check(synthesized):
    g = synthesized
    assert isinstance(g, ChadcGains) and g.source == "synthesized"
    assert g.K.shape == (4, 12) and g.L.shape == (6, 12)
    assert np.max(g.controller_poles.real) < 0
    assert np.max(g.observer_poles.real) < 0
    assert g.hinf_norm <= g.gamma
    assert np.max(np.abs(g.K)) <= 1540  # 10x the paper's 154
    # Recompute the norm from scratch, by a sweep.
    Abar, Bbar, Cm = closed_loop_chadc(g.K, g.L, QuadrotorParams(mass=g.mass))
    assert sweep_norm(Abar, Bbar, Cm) <= g.hinf_norm * (1 + 1e-6)


def test_synthesized_pole_region(synthesized):
    g = synthesized
    tol = 1e-6
    assert np.max(g.controller_poles.real) <= -1.0 + tol
    assert np.max(np.abs(g.controller_poles)) <= 12.0 + tol
    assert np.max(g.observer_poles.real) <= -0.5 + tol
    assert np.max(np.abs(g.observer_poles)) <= 6.0 + tol
    # L reads only the rows the disturbance enters.
    assert np.all(g.L[:, [0, 1, 2, 6, 7, 8]] == 0)


def test_lmi50_negative_definite_at_solution(synthesized):
    g = synthesized
    p = QuadrotorParams(mass=g.mass)
    assert g.V1 is not None and g.W2 is not None
    assert np.min(np.linalg.eigvalsh(g.V1)) > 0 and np.min(np.linalg.eigvalsh(g.W2)) > 0
    M = chadc_lmi(g.V1, g.W2, g.K @ g.V1, g.W2 @ g.L, p, g.gamma**2, g.lam)
    assert M.shape == (54, 54)
    np.testing.assert_allclose(M, M.T, atol=0)
    assert np.max(np.linalg.eigvalsh(M)) < 0


def test_synthesis_is_cached():
    p = QuadrotorParams()
    assert synthesize_chadc(p) is synthesize_chadc(QuadrotorParams())


def test_synthesized_gains_are_readonly():
    g = synthesize_chadc(QuadrotorParams())
    with pytest.raises(ValueError):
        g.K[0, 0] = 0.0


def test_gamma_below_the_margin_is_refused_before_solving():
    # the arithmetic pre-check; an infeasible gamma that reaches the solver: test_norms.py
    with pytest.raises(SynthesisError, match="cannot hold"):
        synthesize_chadc(QuadrotorParams(), gamma=1e-4)


def test_infeasible_lam_raises_with_status():
    with pytest.raises(SynthesisError, match=r"gamma.*lam|status"):
        synthesize_chadc(QuadrotorParams(), gamma=0.8, lam=50.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": -1.0}, "gamma"),
        ({"gamma": float("nan")}, "gamma"),
        ({"gamma": float("inf")}, "gamma"),
        ({"lam": 0.0}, "lam"),
        ({"lam": float("nan")}, "lam"),
        ({"radius": -1.0}, "radius"),
        ({"U": np.zeros((12, 11))}, "U"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        synthesize_chadc(QuadrotorParams(), **kwargs)


def test_bad_mass_is_params_error():
    with pytest.raises(ConfigError, match="mass"):
        synthesize_chadc(QuadrotorParams(mass=-1.0))


# ---------------------------------------------------------------- integral H-infinity baseline


def test_integral_augmentation_shapes():
    Aa, Ba, Bda, Ca = integral_augmentation(QuadrotorParams(), 0.3)
    assert Aa.shape == (16, 16) and Ba.shape == (16, 4) and Bda.shape == (16, 6)
    assert Ca.shape == (8, 16)
    np.testing.assert_allclose(Ca[4:, 12:], 0.3 * np.eye(4))
    assert Aa[12, 0] == 1 and Aa[15, 8] == 1  # d/dt int e_x = x, d/dt int e_psi = psi
    with pytest.raises(ConfigError, match="integral_weight"):
        integral_augmentation(QuadrotorParams(), 0.0)


@pytest.fixture(scope="module")
def baseline():
    return synthesize_integral_hinf(QuadrotorParams(), integral_weight=0.3)


def test_baseline_checks(baseline):
    b = baseline
    assert isinstance(b, IntegralHinfGains) and b.K.shape == (4, 16)
    assert np.max(b.poles.real) < 0
    assert b.hinf_norm <= b.gamma
    Aa, Ba, Bda, Ca = integral_augmentation(QuadrotorParams(), 0.3)
    assert sweep_norm(Aa + Ba @ b.K, Bda, Ca) <= b.hinf_norm * (1 + 1e-6)
    integral = np.abs(b.K[:, 12:])
    # Each input acts on its own integral: z on int e_z, roll on y, pitch on x, yaw on psi.
    for row, col in ((0, 2), (1, 1), (2, 0), (3, 3)):
        assert integral[row, col] > 1.0
    assert np.max(np.abs(b.K)) <= 1540


# ---------------------------------------------------------------- gains files


def test_chadc_round_trip(tmp_path, synthesized):
    path = save_gains(tmp_path / "g.toml", synthesized)
    back = load_gains(path)
    assert isinstance(back, ChadcGains)
    np.testing.assert_array_equal(back.K, synthesized.K)
    np.testing.assert_array_equal(back.L, synthesized.L)
    assert back.gamma == synthesized.gamma and back.lam == synthesized.lam
    assert back.mass == synthesized.mass
    assert back.hinf_norm == pytest.approx(synthesized.hinf_norm, rel=1e-9)
    assert back.source == str(path)


def test_paper_round_trip(tmp_path):
    back = load_gains(save_gains(tmp_path / "p.toml", paper_gains()))
    np.testing.assert_array_equal(back.K, PAPER_K)
    assert back.certified_gamma is None


def test_baseline_round_trip(tmp_path, baseline):
    back = load_gains(save_gains(tmp_path / "b.toml", baseline))
    assert isinstance(back, IntegralHinfGains)
    np.testing.assert_array_equal(back.K, baseline.K)
    assert back.integral_weight == baseline.integral_weight
    assert back.gamma == baseline.gamma


def _good_chadc() -> dict:
    return {
        "kind": "chadc",
        "version": 1,
        "mass": 0.5,
        "gamma": 0.8,
        "lam": 2.0,
        "K": PAPER_K.tolist(),
        "L": PAPER_L.tolist(),
    }


def _write(tmp_path, data):
    path = tmp_path / "bad.toml"
    with path.open("wb") as f:
        tomli_w.dump(data, f)
    return path


def test_good_hand_written_file(tmp_path):
    g = load_gains(_write(tmp_path, _good_chadc()))
    assert g.hinf_norm == pytest.approx(0.27, abs=0.01)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"kind": "lqr"}, "kind"),
        ({"K": [[1.0] * 12] * 3}, "K"),
        ({"L": [[1.0] * 11] * 6}, "L"),
        ({"K": [[float("nan")] * 12] * 4}, "K"),
        ({"gamma": float("nan")}, "gamma"),
        ({"mass": -1.0}, "mass"),
        ({"lam": "two"}, "lam"),
        ({"extra": 1}, "extra"),
        ({"version": 7}, "version"),
    ],
)
def test_bad_gains_file(tmp_path, change, key):
    path = _write(tmp_path, {**_good_chadc(), **change})
    with pytest.raises(ConfigError, match=key) as exc:
        load_gains(path)
    assert "bad.toml" in str(exc.value)


def test_gains_file_missing_key(tmp_path):
    data = _good_chadc()
    del data["L"]
    with pytest.raises(ConfigError, match="'L'"):
        load_gains(_write(tmp_path, data))


def test_gains_file_missing_or_garbled(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml"):
        load_gains(tmp_path / "nope.toml")
    path = tmp_path / "garbled.toml"
    path.write_text("kind = [unclosed")
    with pytest.raises(ConfigError, match=r"garbled\.toml"):
        load_gains(path)


# ---------------------------------------------------------------- report


def test_report_mentions_everything(synthesized, baseline):
    text = format_report(synthesized)
    for word in ("K (4x12)", "L (6x12)", "certified gamma", "H-infinity norm", "poles"):
        assert word in text
    assert "not certified" in format_report(paper_gains())
    assert "K (4x16)" in format_report(baseline)
