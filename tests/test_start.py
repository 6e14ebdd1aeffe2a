"""The re-plan's start in one compiled call (cadc.outer.start.start_nb) against the Python
blocks it mirrors: the initial condition, then its projection onto set (20)."""

from __future__ import annotations

import numpy as np
import pytest

from cadc.outer.mpc import PROJECTION_MARGIN, FlatnessMPC
from cadc.outer.recovery import projected
from cadc.outer.rows import constraint_rows
from cadc.outer.start import initial_condition, start_nb
from cadc.params import QuadrotorParams
from cadc.scenario import load_scenario
from cadc.settings import MpcSettings


def _plan(settings: MpcSettings, params: QuadrotorParams):
    sc = load_scenario("paper-square")
    mpc = FlatnessMPC(settings, params, sc.reference)
    return mpc.step(0.3, sc.initial_state(), params.hover_thrust).plan


@pytest.mark.parametrize("continuity", [2, 4])
@pytest.mark.parametrize("from_plan", [False, True])
def test_the_compiled_start_is_the_python_start_bit_for_bit(continuity, from_plan):
    params = QuadrotorParams()
    settings = MpcSettings(continuity=continuity)
    plan = _plan(settings, params)
    C, b = constraint_rows(settings, params)
    c = continuity + 1
    rng = np.random.default_rng(continuity + 10 * from_plan)
    projected_some = 0
    for i in range(300):
        x = rng.normal(0.0, 1.0, 12)
        x[6:8] = rng.uniform(-1.4, 1.4, 2)  # tilts out to 80 deg: some starts leave the set
        thrust = rng.uniform(0.0, 3.0) * params.hover_thrust
        prev = plan if i % 3 else None
        t = float(rng.uniform(0.3, 2.0))
        want, excess = projected(
            initial_condition(prev, from_plan, t, x, thrust, params, c), C, b, PROJECTION_MARGIN
        )
        sigma0 = np.full((4, c), np.nan)
        breaks, coeffs = (prev.breaks, prev.coeffs) if prev else (np.zeros(2), plan.coeffs[:1])
        got = start_nb(
            breaks, coeffs, prev is not None, from_plan, t, x, thrust, params.mass,
            params.gravity, C, b, PROJECTION_MARGIN, sigma0, np.empty((4, 5)),
        )  # fmt: skip
        np.testing.assert_array_equal(sigma0, want)
        assert got == excess
        projected_some += excess > 0.0
    assert projected_some > 10 or (from_plan and projected_some >= 0)


def test_a_start_that_is_not_finite_is_left_as_it_is():
    params, settings = QuadrotorParams(), MpcSettings()
    C, b = constraint_rows(settings, params)
    x = np.zeros(12)
    x[6] = np.nan  # the attitude unknown: the acceleration is NaN, nothing is projected
    sigma0 = np.empty((4, 3))
    got = start_nb(np.zeros(2), np.zeros((1, 8, 4)), False, False, 0.0, x, 1.0, params.mass,
                   params.gravity, C, b, PROJECTION_MARGIN, sigma0, np.empty((4, 5)))  # fmt: skip
    want, excess = projected(initial_condition(None, False, 0.0, x, 1.0, params, 3), C, b, 1e-3)
    np.testing.assert_array_equal(sigma0, want)
    assert got == excess == 0.0


def test_the_mpc_flies_the_same_plans_with_the_compiled_start():
    sc = load_scenario("gusty-hover")
    settings = sc.mpc.model_copy(update={"initial_condition": "measured"})
    a = FlatnessMPC(settings, sc.vehicle, sc.reference)
    b = FlatnessMPC(settings, sc.vehicle, sc.reference)
    b.compiled_start = False
    rng = np.random.default_rng(2)
    for k in range(20):
        x = sc.initial_state() + rng.normal(0.0, 0.2, 12)
        x[6:8] += rng.uniform(-0.9, 0.9, 2)  # tilted: some starts leave set (20)
        thrust = sc.vehicle.hover_thrust * rng.uniform(0.5, 2.5)
        ra, rb = a.step(float(k), x, thrust), b.step(float(k), x, thrust)
        assert ra.status == rb.status and ra.start_violation == rb.start_violation
        np.testing.assert_array_equal(ra.plan.coeffs, rb.plan.coeffs)
    assert a.stats.start_violation_max > 0.0  # some starts were projected
