"""python-control models of cadc's loops (extra cadc[control]): names, and the H-inf norm."""

import numpy as np
import pytest
import scipy.linalg

ct = pytest.importorskip("control", reason="python-control missing: pip install 'cadc[control]'")

from cadc.indices import DIST_NAMES, INPUT_NAMES, STATE_NAMES  # noqa: E402
from cadc.inner.synthesis import (  # noqa: E402
    IntegralHinfGains,
    hinf_norm,
    integral_augmentation,
    paper_gains,
)
from cadc.interop.control import (  # noqa: E402
    augmented_chadc_system,
    baseline_loop,
    broken_loop,
    chadc_loop,
    hover_system,
)
from cadc.models import hover_linearisation  # noqa: E402
from cadc.params import QuadrotorParams  # noqa: E402

P = QuadrotorParams()


def _lqr_baseline(params):
    """A stabilising baseline gain without cvxpy (LQR on the integral augmentation)."""
    Aa, Ba, _, Ca = integral_augmentation(params)
    X = scipy.linalg.solve_continuous_are(Aa, Ba, Ca.T @ Ca + 1e-2 * np.eye(16), np.eye(4))
    K = -Ba.T @ X
    poles = np.linalg.eigvals(Aa + Ba @ K)
    return IntegralHinfGains(
        K=K, gamma=np.nan, hinf_norm=np.nan, poles=poles, integral_weight=0.3,
        source="lqr (test)", mass=params.mass,
    )  # fmt: skip


def _square(sys):
    """Zero outputs padded so that p = m: python-control 0.10.2's scipy L-inf norm builds
    R = gamma^2 I_p - D^T D (I_p should be I_m) and fails on non-square systems; the zero rows
    leave the norm unchanged."""
    p, m = sys.noutputs, sys.ninputs
    if p >= m:
        return sys
    C = np.vstack([sys.C, np.zeros((m - p, sys.nstates))])
    D = np.vstack([sys.D, np.zeros((m - p, m))])
    return ct.ss(sys.A, sys.B, C, D)


def test_hover_system_is_named_and_equals_the_linearisation():
    sys = hover_system(P)
    A, B, Bd = hover_linearisation(P)
    assert sys.input_labels == [*INPUT_NAMES, *DIST_NAMES]
    assert sys.output_labels == list(STATE_NAMES) == sys.state_labels
    assert np.array_equal(sys.A, A) and np.array_equal(sys.B, np.hstack([B, Bd]))


def test_loops_have_named_signals_and_are_stable():
    chadc = chadc_loop(paper_gains(P), P)
    base = baseline_loop(_lqr_baseline(P), P)
    for sys, n in ((chadc, 18), (base, 16)):
        assert sys.nstates == n
        assert sys.input_labels == list(DIST_NAMES)
        assert sys.output_labels == ["x", "y", "z", "psi"]
        assert np.max(np.linalg.eigvals(sys.A).real) < 0.0
    assert any(s.startswith("observer_") for s in chadc.state_labels)
    assert any(s.startswith("integrator_") for s in base.state_labels)


def test_chadc_loop_matches_the_augmented_system_poles():
    """Plant + observer + law joined by name has the poles of eqs. (46)-(48)."""
    g = paper_gains(P)
    a = np.sort_complex(np.linalg.eigvals(chadc_loop(g, P).A))
    b = np.sort_complex(np.linalg.eigvals(augmented_chadc_system(g, P).A))
    assert np.allclose(a, b, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("which", ["chadc_loop", "augmented", "baseline_loop"])
def test_hinf_norm_agrees_with_python_control(which):
    if which == "chadc_loop":
        sys = chadc_loop(paper_gains(P), P)
    elif which == "augmented":
        sys = augmented_chadc_system(paper_gains(P), P)
    else:
        sys = baseline_loop(_lqr_baseline(P), P)
    ours = hinf_norm(sys.A, sys.B, sys.C, sys.D, tol=1e-9)
    theirs = ct.system_norm(_square(sys), p="inf", tol=1e-9, method="scipy")
    assert ours == pytest.approx(theirs, rel=1e-6)


def test_broken_loops_give_margins():
    g = paper_gains(P)
    for channel in INPUT_NAMES:
        _gm, pm, *_ = ct.stability_margins(broken_loop(g, P, channel))
        assert pm > 30.0, channel
    with pytest.raises(ValueError, match="channel"):
        broken_loop(g, P, "u_x")


def test_loops_name_the_gains_they_expect():
    chadc, base = paper_gains(P), _lqr_baseline(P)
    with pytest.raises(ValueError, match="gains: expected ChadcGains, got IntegralHinfGains"):
        chadc_loop(base, P)
    with pytest.raises(ValueError, match="gains: expected IntegralHinfGains, got ChadcGains"):
        baseline_loop(chadc, P)
    with pytest.raises(ValueError, match="expected ChadcGains or IntegralHinfGains, got dict"):
        broken_loop({"K": chadc.K}, P)
    # the baseline's loop opened at one input: its margins are read the same way
    _gm, pm, *_ = ct.stability_margins(broken_loop(base, P, "u_theta"))
    assert pm > 30.0
