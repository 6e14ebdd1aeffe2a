"""The geometric SE(3) controller (cadc.inner.se3): its maths, its twin, its hover gain, and
an independent check of the NED signs against RotorPy's own SE3Control (ENU, body FLU)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cadc import QuadrotorParams
from cadc.errors import ConfigError
from cadc.flags import StepFlag
from cadc.flat.flatness import flat_to_state_input
from cadc.inner.build import build_inner_controller, resolve_gains
from cadc.inner.control import LAW_SE3, error_state
from cadc.inner.se3 import (
    Se3Controller,
    Se3Gains,
    se3_feedback,
    se3_feedback_nb,
    se3_hover_gain,
    se3_wrench,
)
from cadc.inner.step import law_arrays, law_feedback_nb
from cadc.models.actuators import pseudo_to_wrench
from cadc.models.rotation import euler_rate_matrix, rotation_matrix
from cadc.scenario import load_scenario
from cadc.settings import InnerSettings, Se3Settings

P = QuadrotorParams()
G = Se3Gains.from_settings(Se3Settings())
HOVER_U = np.array([P.hover_thrust, 0.0, 0.0, 0.0])


def vec(n, lo=-3.0, hi=3.0):
    return st.lists(st.floats(lo, hi), min_size=n, max_size=n).map(np.array)


@st.composite
def states(draw, tilt=1.0):
    x = draw(vec(12))
    x[6:9] = draw(vec(3, -tilt, tilt))
    return x


@st.composite
def flat_references(draw):
    """A reference pair from the flat maps of random flat outputs (a tilted, turning flight)."""
    sigma = np.zeros((4, 5))
    sigma[:, 0] = draw(vec(4))
    sigma[:, 1:] = draw(vec(16, -2.0, 2.0)).reshape(4, 4)
    return flat_to_state_input(sigma, P)


def test_defaults_are_rotorpys_scaled_and_must_be_positive():
    """RotorPy's SE3Control gains (kp 6.5, 6.5, 15; kd 4, 4, 9; kp_att 310; kd_att 57) at 1.5
    times its position bandwidth and half its yaw bandwidth."""
    s = Se3Settings()
    np.testing.assert_allclose(s.kp, np.array([6.5, 6.5, 15.0]) * 1.5**2)
    np.testing.assert_allclose(s.kv, np.array([4.0, 4.0, 9.0]) * 1.5)
    np.testing.assert_allclose(s.kR, np.array([310.0, 310.0, 310.0 * 0.25]))
    np.testing.assert_allclose(s.kOmega, np.array([57.0, 57.0, 57.0 * 0.5]))
    with pytest.raises(ConfigError, match="kR"):
        Se3Settings(kR=(1.0, -1.0, 1.0))
    with pytest.raises(ConfigError, match="kp"):
        InnerSettings(controller="se3", se3={"kp": (1.0, 2.0)})


@settings(deadline=None, max_examples=60)
@given(flat_references())
def test_zero_error_flies_exactly_the_feed_forward(ref):
    """On the reference (any attitude and rates of the flat maps) the law adds nothing: R_c =
    R_ref, Omega_c = Omega_ref, and the torque is the one of the plan's angular acceleration."""
    x_ref, u_ref = ref
    np.testing.assert_allclose(se3_feedback(x_ref, x_ref, u_ref, G, P), 0.0, atol=1e-9)
    # and the wrench is the plan's own, through Remark 1
    np.testing.assert_allclose(
        se3_wrench(x_ref, x_ref, u_ref, G, P), pseudo_to_wrench(x_ref, u_ref, P), atol=1e-9
    )


def test_hover_gain_matches_central_differences():
    x_ref = np.zeros(12)
    x_ref[2] = -5.0
    K = se3_hover_gain(G, P)
    h = 1e-6
    fd = np.empty((4, 12))
    for j in range(12):
        e = np.zeros(12)
        e[j] = h
        fd[:, j] = (
            se3_feedback(x_ref + e, x_ref, HOVER_U, G, P)
            - se3_feedback(x_ref - e, x_ref, HOVER_U, G, P)
        ) / (2 * h)
    np.testing.assert_allclose(K, fd, rtol=1e-6, atol=1e-6)
    # the budget, in CHADC's units: the pitch command per metre of x error, kR kp_x / g
    assert np.max(np.abs(K)) == pytest.approx(310.0 * 14.625 / P.gravity)
    assert np.max(np.abs(K)) == pytest.approx(462.16, abs=0.01)


def test_a_vehicle_north_of_the_plan_pitches_to_fly_back():
    x = np.zeros(12)
    x[0] = 0.1  # 10 cm north (NED x) of the plan
    u = se3_feedback(x, np.zeros(12), HOVER_U, G, P)
    assert u[2] > 0.0  # pitch up ...
    R = rotation_matrix(np.array([0.0, 0.05, 0.0]))
    assert (-R @ np.array([0.0, 0.0, 1.0]))[0] < 0.0  # ... tilts the thrust -u R e3 south


@settings(deadline=None, max_examples=60)
@given(states(), flat_references())
def test_twin_matches_the_python_law(x, ref):
    x_ref, u_ref = ref
    u_nb, work = np.empty(4), np.empty(64)
    se3_feedback_nb(x, x_ref, u_ref, G.matrix, P.packed, u_nb, work)
    np.testing.assert_allclose(u_nb, se3_feedback(x, x_ref, u_ref, G, P), rtol=1e-10, atol=1e-9)
    # through the law dispatcher of the compiled loop: the same, and no estimate
    u2, d2 = np.empty(4), np.empty(6)
    flags = law_feedback_nb(False, LAW_SE3, x, x_ref, u_ref, error_state(x, x_ref), np.zeros(6),
                            np.zeros(4), G.matrix, np.zeros((6, 12)), np.zeros((2, 2)),
                            np.zeros(16), np.zeros(4), P.packed, u2, d2, work,
                            np.empty(64))  # fmt: skip
    assert flags == 0
    np.testing.assert_array_equal(u2, u_nb)
    assert np.isnan(d2).all()


def test_controller_builds_from_settings_and_steps_through_the_chain():
    inner = InnerSettings(controller="se3", se3={"kR": (200.0, 200.0, 100.0)})
    gains = resolve_gains(inner, P)
    assert isinstance(gains, Se3Gains) and gains.kR.tolist() == [200.0, 200.0, 100.0]
    ctl = build_inner_controller(inner, P, 1e-3)
    assert isinstance(ctl, Se3Controller)
    arrays = law_arrays(ctl)
    assert arrays.law == LAW_SE3 and arrays.K.shape == (4, 3) and not arrays.K.flags.writeable
    x_ref = np.zeros(12)
    out = ctl.step(x_ref, x_ref, HOVER_U)
    np.testing.assert_allclose(out.u_applied, HOVER_U, atol=1e-12)
    assert np.isnan(out.d_hat).all() and out.flags == 0
    # a bad measurement flies the feed-forward, flagged, as CHADC does
    bad = x_ref.copy()
    bad[3] = np.nan
    out = ctl.step(bad, x_ref, HOVER_U)
    assert out.flags & StepFlag.MEASUREMENT_REJECTED
    np.testing.assert_allclose(out.u_commanded, HOVER_U)
    # a large error saturates the rotors, flagged by the same chain
    far = x_ref.copy()
    far[6] = 0.8
    out = ctl.step(far, x_ref, HOVER_U)
    assert out.flags & StepFlag.SATURATED
    with pytest.raises(ConfigError, match="gains"):
        build_inner_controller(InnerSettings(controller="chadc"), P, 1e-3, gains=gains)


# -- independent check: RotorPy's SE3Control in ENU / FLU ------------------------------------

_W = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # NED <-> ENU
_B = np.diag([1.0, -1.0, -1.0])  # FRD <-> FLU
#: RotorPy's own gains, as cadc's law takes them
G_ROTORPY = Se3Gains(
    np.array([6.5, 6.5, 15.0]), np.array([4.0, 4.0, 9.0]), np.full(3, 310.0), np.full(3, 57.0)
)


def _rotorpy_se3():
    rotorpy = pytest.importorskip("rotorpy")
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.hummingbird_params import quad_params

    del rotorpy
    qp = dict(quad_params)
    qp.update(mass=P.mass, Ixx=P.inertia[0], Iyy=P.inertia[1], Izz=P.inertia[2])
    qp.update(Ixy=0.0, Ixz=0.0, Iyz=0.0, kp_att=310.0, kd_att=57.0)
    ctl = SE3Control(qp)
    ctl.g = P.gravity
    return ctl


@pytest.mark.parametrize("axis", [0, 1])
def test_agrees_with_rotorpys_se3control_in_a_plane(axis):
    """About hover, errors in one vertical plane: RotorPy's controller (ENU world, FLU body)
    and cadc's (NED, FRD) give the same thrust and the same torques, mapped between frames."""
    from scipy.spatial.transform import Rotation

    ctl = _rotorpy_se3()
    rng = np.random.default_rng(axis)
    checked = 0
    for _ in range(30):
        x = np.zeros(12)
        x[2] = -5.0
        x[axis] = rng.normal(0.0, 0.5)
        x[3 + axis] = rng.normal(0.0, 0.5)
        x[2], x[5] = -5.0 + rng.normal(0.0, 0.3), rng.normal(0.0, 0.3)
        tilt = 7 - axis  # pitch for an error in x, roll for one in y
        x[tilt] = rng.normal(0.0, 0.2)
        x[tilt + 3] = rng.normal(0.0, 0.5)
        x_ref = np.zeros(12)
        x_ref[2] = -5.0
        ours = se3_wrench(x, x_ref, HOVER_U, G_ROTORPY, P)
        if ours[0] <= 0.0:
            continue  # asked to push down: the two resolve the flipped attitude differently
        checked += 1
        R = rotation_matrix(x[6:9])
        omega = euler_rate_matrix(x[6:9]) @ x[9:12]
        state = {
            "x": _W @ x[0:3],
            "v": _W @ x[3:6],
            "q": Rotation.from_matrix(_W @ R @ _B).as_quat(),
            "w": _B @ omega,
        }
        flat = {"x": _W @ x_ref[0:3], "x_dot": np.zeros(3), "x_ddot": np.zeros(3),
                "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3), "yaw": np.pi / 2,
                "yaw_dot": 0.0}  # fmt: skip
        theirs = ctl.update(0.0, state, flat)
        assert theirs["cmd_thrust"] == pytest.approx(ours[0], rel=1e-9)
        np.testing.assert_allclose(_B @ theirs["cmd_moment"], ours[1:4], rtol=1e-7, atol=1e-9)
    assert checked >= 20


# -- the command line and campaigns ----------------------------------------------------------


def test_cli_flies_se3_and_synth_refuses_it(tmp_path):
    import json

    from typer.testing import CliRunner

    from cadc.cli import app

    runner = CliRunner()
    path = tmp_path / "hover.toml"
    path.write_text(
        'name = "hover"\nduration = 1.0\n[reference]\nkind = "step"\nposition = [0, 0, -1]\n'
        "[inner.se3]\nkp = [10.0, 10.0, 20.0]\n"
    )
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(path), "-c", "se3", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controller"] == "se3" and metrics["status"] == "completed"
    # SE(3) has no LMIs to solve: its gains are [inner.se3] (cadc tune searches them:
    # tests/test_tune_search.py)
    res = runner.invoke(app, ["synth", "-c", "se3"])
    assert res.exit_code == 2 and "[inner.se3]" in res.output, res.output


def test_campaign_files_take_se3():
    from cadc.campaign.spec import Campaign

    spec = Campaign(name="c", scenario="paper-step20", flights=2, controllers=["chadc", "se3"])
    assert spec.controllers == ["chadc", "se3"]
    with pytest.raises(ConfigError, match="controllers"):
        Campaign(name="c", scenario="paper-step20", flights=2, controllers=["lqr"])


@pytest.mark.parametrize(
    ("name", "bound"), [("windy-square", 0.45), ("paper-square", 0.35), ("gusty-hover", 0.4)]
)
def test_flies_the_built_in_scenarios(name, bound):
    """The default gains complete the three scenarios of docs/guide/extra/se3.md (there: 0.326,
    0.226 and 0.293 m tracking RMSE), and the law is what flew."""
    from cadc.sim import simulate

    r = simulate(load_scenario(name), controller="se3")
    assert r.status.value == "completed", r.message
    assert r.controller == "se3" and np.isnan(r.d_hat).all()
    assert r.metrics.tracking_rmse_m < bound
