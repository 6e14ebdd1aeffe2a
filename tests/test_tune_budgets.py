"""The budgets by hand (the noise budget's hover, its settling window, the measured state,
dropouts and slow rotors; the gain budget of each family) and a design's way to its synthesis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cadc.errors import CadcError
from cadc.inner.se3 import Se3Gains, se3_hover_gain
from cadc.inner.synthesis import paper_gains
from cadc.models.actuators import pseudo_to_wrench, rotor_speeds_squared
from cadc.params import QuadrotorParams
from cadc.scenario import Scenario
from cadc.sim.simulator import simulate
from cadc.tune import budgets, command, space
from cadc.tune.space import BUDGET_RADIUS


def test_the_noise_budget_by_hand_on_a_short_hover():
    g, params, seed = paper_gains(), QuadrotorParams(), 4
    got = budgets.noise_budget(g, params, seed=seed, duration=1.6)
    sc = Scenario.model_validate(
        {
            "name": "hand",
            "duration": 1.6,
            "seed": seed,
            "vehicle": params.model_dump(),
            "initial": {"position": [0.0, 0.0, -5.0]},
            "reference": {"kind": "step", "position": [0.0, 0.0, -5.0]},
            "inner": {"controller": "chadc", "gains": "paper"},
            "sensors": dict(budgets.DEFAULT_NOISE),
        }
    )
    res = simulate(sc, gains=g)
    keep = res.t >= 1.0  # the settling second left out
    assert keep.sum() == 600 and np.isfinite(res.x_meas).all()
    omega = np.array(
        [
            np.sqrt(np.maximum(rotor_speeds_squared(pseudo_to_wrench(x, u, params), params), 0))
            for x, u in zip(res.x_meas[keep], res.u_cmd[keep], strict=True)
        ]
    )  # the commanded rotor speeds at the *measured* state
    dev = omega - omega.mean(axis=0)
    assert got == pytest.approx(math.sqrt(float(np.mean(dev**2))), rel=1e-12)
    # the settling window and the measured state matter at this precision
    omega_true = np.array(
        [
            np.sqrt(np.maximum(rotor_speeds_squared(pseudo_to_wrench(x, u, params), params), 0))
            for x, u in zip(res.x[keep], res.u_cmd[keep], strict=True)
        ]
    )
    dev_true = omega_true - omega_true.mean(axis=0)
    assert abs(got - math.sqrt(float(np.mean(dev_true**2)))) > 1e-6 * got


def test_the_noise_budget_of_the_paper_gains_is_pinned():
    # measured with this code (python -c "from cadc.tune import noise_budget; from
    # cadc.inner.synthesis import paper_gains; print(noise_budget(paper_gains()))")
    assert budgets.noise_budget(paper_gains()) == pytest.approx(PAPER_NOISE, rel=1e-6)


# rad/s; on the envelope scheme (the default; 20.098729077269788 on the paper's linear law)

PAPER_NOISE = 20.128017199519796


def _spy_synthesis(monkeypatch):
    from cadc.inner.synthesis import baseline, lmi

    calls = []
    monkeypatch.setattr(lmi, "synthesize_chadc", lambda *a, **k: calls.append(("c", a, k)) or "C")
    monkeypatch.setattr(
        baseline, "synthesize_integral_hinf", lambda *a, **k: calls.append(("b", a, k)) or "B"
    )
    return calls


def test_a_design_reaches_the_synthesis_as_its_parameters(monkeypatch):
    calls = _spy_synthesis(monkeypatch)
    p = QuadrotorParams(mass=0.6)
    d = {"gamma": 0.4, "lam": 1.5, "observer_translational": 2.0, "observer_rotational": 5.0}
    d |= {"decay": 1.2, "radius": 9.0}
    assert space.synthesize_design("chadc", d, p, 100.0) == "C"
    assert calls.pop() == (
        "c",
        (p,),
        {
            "gamma": 0.4,
            "lam": 1.5,
            "decay": 1.2,
            "radius": 9.0,
            "observer_translational": (2.0, 8.0),  # radius = 4 x decay
            "observer_rotational": (5.0, 20.0),
        },
    )
    b = {"gamma_slack": 0.2, "integral_weight": 0.7, "decay": 0.4, "radius": 6.0}
    assert space.synthesize_design("hinf-integral", b, p, 100.0) == "B"
    kw = {"integral_weight": 0.7, "gamma_slack": 0.2, "decay": 0.4}
    assert calls.pop() == ("b", (p,), kw | {"radius": 6.0, "max_gain": None})
    # the budget-radius design: its radius searched up to the gain budget (if finite)
    assert space.synthesize_design("hinf-integral", dict(BUDGET_RADIUS), p, 100.0) == "B"
    kw = {"integral_weight": 0.3, "gamma_slack": 0.1, "decay": 0.5}
    assert calls.pop() == ("b", (p,), kw | {"radius": 12.0, "max_gain": 100.0})
    space.synthesize_design("hinf-integral", dict(BUDGET_RADIUS), p, math.inf)
    assert calls.pop()[2]["max_gain"] is None
    space.synthesize_design("hinf-integral", {**kw, "radius_search": 9.0}, p, 100.0)
    assert calls.pop()[2] == kw | {"radius": 9.0, "max_gain": 100.0}
    space.synthesize_design("hinf-integral", dict(kw), p, 100.0)  # neither: radius 12
    assert calls.pop()[2] == kw | {"radius": 12.0, "max_gain": None}


def test_synth_command_passes_its_options(monkeypatch):
    calls = _spy_synthesis(monkeypatch)
    assert command.synthesize_named("chadc", 0.7, gamma=0.5, lam=1.0, decay=None, radius=9.0,
                                    observer_translational=(1.0, 4.0),
                                    observer_rotational=(2, 8))  == "C"  # fmt: skip
    _, args, kw = calls.pop()
    assert args == (QuadrotorParams(mass=0.7),)
    assert kw == {
        "gamma": 0.5, "lam": 1.0, "observer_translational": (1.0, 4.0),
        "observer_rotational": (2.0, 8.0), "radius": 9.0,
    }  # fmt: skip
    command.synthesize_named("chadc", 0.5, gamma=0.5, lam=1.0, observer_translational=(None, None))
    assert calls.pop()[2]["observer_translational"] is None
    command.synthesize_named("chadc", 0.5, gamma=0.5, lam=1.0, observer_rotational=())
    assert calls.pop()[2]["observer_rotational"] is None
    assert command.synthesize_named("hinf-integral", 0.5, integral_weight=0.2, gamma_slack=0.3,
                                    decay=0.4) == "B"  # fmt: skip
    _, args, kw = calls.pop()
    assert args == (QuadrotorParams(),)
    assert kw == {"integral_weight": 0.2, "gamma_slack": 0.3, "decay": 0.4}


def test_budgets_by_hand(monkeypatch):
    from cadc.inner.synthesis.files import shipped_gains

    g = paper_gains()
    assert budgets.gain_budget(g) == float(np.max(np.abs(g.K))) == 154.0
    with pytest.raises(CadcError, match=r"duration: expected > 1.0 s, got 1.0"):
        budgets.noise_budget(g, duration=1.0)
    flown = []
    real = budgets.simulate
    monkeypatch.setattr(
        budgets, "simulate", lambda sc, gains: flown.append((sc, gains)) or real(sc, gains=gains)
    )
    b = shipped_gains("hinf-integral")
    budgets.noise_budget(b, QuadrotorParams(mass=0.55), duration=1.1, seed=8, sensors={})
    sc, passed = flown[-1]
    assert passed is b  # the gains under test fly, not the scenario's
    assert sc.inner.controller == "hinf-integral" and sc.seed == 8 and sc.duration == 1.1
    assert sc.name == "noise-budget-hover" and sc.inner.gains == "paper"
    assert sc.vehicle == QuadrotorParams(mass=0.55) and sc.sensors.position_noise == 0.0
    assert sc.wind is None and sc.disturbances == () and sc.plant.motors is None
    budgets.noise_budget(g, duration=1.1)
    sc, passed = flown[-1]
    assert passed is g
    assert sc.inner.controller == "chadc" and sc.seed == 0 and sc.vehicle == QuadrotorParams()
    assert sc.sensors.position_noise == budgets.DEFAULT_NOISE["position_noise"]
    assert sc.sensors.rate_noise_deg == budgets.DEFAULT_NOISE["rate_noise_deg"]
    np.testing.assert_array_equal(sc.initial_state()[:3], [0.0, 0.0, -5.0])


def _budget_by_hand(g, params, sensors, seed, duration):
    sc = Scenario.model_validate(
        {
            "name": "hand",
            "duration": duration,
            "seed": seed,
            "vehicle": params.model_dump(),
            "initial": {"position": [0.0, 0.0, -5.0]},
            "reference": {"kind": "step", "position": [0.0, 0.0, -5.0]},
            "inner": {"controller": "chadc", "gains": "paper"},
            "sensors": sensors,
        }
    )
    res = simulate(sc, gains=g)
    keep = res.t >= 1.0
    # a missing measurement (NaN): the true state in its place
    xs = np.where(np.isfinite(res.x_meas), res.x_meas, res.x)[keep]
    sq = [rotor_speeds_squared(pseudo_to_wrench(x, u, params), params) for x, u in
          zip(xs, res.u_cmd[keep], strict=True)]  # fmt: skip
    omega = np.sqrt(np.maximum(np.array(sq), 0.0))
    return math.sqrt(float(np.mean((omega - omega.mean(axis=0)) ** 2))), res


def test_the_noise_budget_with_dropouts_and_with_rotors_below_one_rad_s():
    g = paper_gains()
    sensors = {"position_noise": 0.02, "attitude_noise_deg": 0.3, "dropout_probability": 0.3}
    want, res = _budget_by_hand(g, QuadrotorParams(), sensors, 2, 1.3)
    assert not np.isfinite(res.x_meas).all()  # some measurements were dropped
    assert budgets.noise_budget(g, sensors=sensors, seed=2, duration=1.3) == pytest.approx(
        want, rel=1e-12
    )
    # the same vehicle with rotors 5e5 times stronger and slower: it hovers at 0.904 rad/s
    d, f = QuadrotorParams(), 5e5
    strong = QuadrotorParams(
        thrust_coefficient=d.thrust_coefficient * f,
        torque_coefficient=d.torque_coefficient * f,
        max_rotor_speed=d.max_rotor_speed / math.sqrt(f),
    )
    want, res = _budget_by_hand(g, strong, dict(budgets.DEFAULT_NOISE), 0, 1.3)
    assert res.ok and 0.0 < want < 0.1
    assert budgets.noise_budget(g, strong, duration=1.3) == pytest.approx(want, rel=1e-12)


def test_the_se3_gain_budget_is_its_hover_linearisation_and_its_noise_flies_se3(monkeypatch):
    d = space.default_designs("se3")[0]
    g = space.synthesize_design("se3", d, QuadrotorParams())
    assert isinstance(g, Se3Gains)
    np.testing.assert_array_equal(g.kp, [d["kp_xy"], d["kp_xy"], d["kp_z"]])
    np.testing.assert_array_equal(g.kOmega, [d["kOmega_rp"], d["kOmega_rp"], d["kOmega_yaw"]])
    heavy = QuadrotorParams(mass=0.7)
    for p in (QuadrotorParams(), heavy):
        K = se3_hover_gain(g, p)
        assert budgets.gain_budget(g, p) == float(np.max(np.abs(K)))
    # the default gains: kR kp / g = 310 x 14.625 / 9.81, the largest entry (docs: 462)
    assert budgets.gain_budget(g) == pytest.approx(310.0 * 14.625 / 9.81, rel=1e-3)
    assert budgets.gain_budget(g) == pytest.approx(462.2, abs=0.1)
    # a vertical gain large enough to lead: m kp_z scales with the mass
    tall = space.synthesize_design("se3", {**d, "kp_z": 2000.0, "kR_rp": 10.0}, heavy)
    assert budgets.gain_budget(tall, heavy) == pytest.approx(0.7 * 2000.0)
    with pytest.raises(CadcError, match="positive and finite"):
        space.synthesize_design("se3", {**d, "kv_z": -1.0}, heavy)
    flown = []
    real = budgets.simulate
    monkeypatch.setattr(
        budgets, "simulate", lambda sc, gains: flown.append((sc, gains)) or real(sc, gains=gains)
    )
    assert budgets.noise_budget(g, duration=1.2) > 0
    assert flown[-1][0].inner.controller == "se3" and flown[-1][1] is g
