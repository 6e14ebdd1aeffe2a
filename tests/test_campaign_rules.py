"""A campaign's rules against independent computations, without flying: the seed rule and the
paired verdict (win rate with ties, median ratio, bootstrap intervals) on small tables."""

from __future__ import annotations

import copy

import numpy as np
import pyarrow as pa
import pytest
from scipy import stats

from cadc.campaign import load_campaign, summarize
from cadc.campaign.summary import BOOTSTRAP_RESAMPLES, verdict
from cadc.errors import ConfigError
from cadc.scenario import Scenario
from cadc.sim.setup import build_world
from cadc.world import STREAMS

RULES = """
name = "rules"
flights = 4
seed = 7
controllers = ["chadc", "hinf-integral"]

[scenario]
extends = "paper-step20"
duration = 0.5

[scenario.sensors]
position_noise = 0.02
velocity_noise = 0.05
attitude_noise_deg = 0.3
rate_noise_deg = 0.6

[[vary]]
key = "plant.mass"
mode = "scale"
distribution = "uniform"
low = 0.8
high = 1.2

[[vary]]
key = "plant.inertia"
mode = "scale"
distribution = "normal"
mean = 1.0
std = 0.1
low = 0.7
high = 1.3

[[vary]]
key = "mpc.horizon"
distribution = "loguniform"
low = 4.0
high = 8.0
"""


@pytest.fixture(scope="module")
def plan(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("rules") / "rules.toml"
    path.write_text(RULES, encoding="utf-8")
    return load_campaign(path)


def _by_hand(seed: int, flights: int, k: int):
    """Flight k's draws and seed, by the documented rule: ``SeedSequence(seed).spawn(flights)
    [k]``, whose first child samples the [[vary]] entries in file order and whose second gives
    the flight's seed (63 bits of its first 64-bit word)."""
    child = np.random.SeedSequence(seed).spawn(flights)[k]
    sampling, seeding = child.spawn(2)
    rng = np.random.default_rng(sampling)
    mass = rng.uniform(0.8, 1.2)
    lo, hi = stats.norm.cdf([(0.7 - 1.0) / 0.1, (1.3 - 1.0) / 0.1])
    inertia = 1.0 + 0.1 * stats.norm.ppf(rng.uniform(lo, hi, 3))
    horizon = float(np.exp(rng.uniform(np.log(4.0), np.log(8.0))))
    seed_k = int(seeding.generate_state(1, np.uint64)[0]) >> 1
    return (mass, inertia, horizon), seed_k


@pytest.mark.parametrize("k", [0, 1, 3])
def test_flight_k_draws_from_the_kth_child_first_samples_second_seeds(plan, k):
    (mass, inertia, horizon), seed_k = _by_hand(7, 4, k)
    draw = plan.draw(k)
    assert draw.flight == k and draw.seed == seed_k
    assert draw.draws[0] == pytest.approx(mass, rel=1e-15)
    np.testing.assert_allclose(draw.draws[1], inertia, rtol=1e-12)
    assert draw.draws[2] == pytest.approx(horizon, rel=1e-15)
    # flight k's scenario carries them: scaled, set, and its own seed and name
    sc = plan.scenario(draw)
    base = Scenario(**plan.base_raw)
    assert sc.seed == seed_k and sc.name == f"{base.name}#{k}"
    assert sc.plant_params().mass == pytest.approx(mass * base.vehicle.mass, rel=1e-15)
    np.testing.assert_allclose(sc.plant_params().inertia, inertia * np.array(base.vehicle.inertia))
    assert sc.mpc.horizon == pytest.approx(horizon, rel=1e-15)


def test_flight_k_is_the_same_whatever_the_number_of_flights(tmp_path):
    path = tmp_path / "rules.toml"
    path.write_text(RULES, encoding="utf-8")
    many = load_campaign(path, flights=50)
    (mass, _, _), seed_k = _by_hand(7, 50, 3)
    assert many.draw(3).seed == seed_k == _by_hand(7, 4, 3)[1]
    assert many.draw(3).draws[0] == pytest.approx(mass, rel=1e-15)
    # and the flights differ from each other
    assert len({many.draw(k).seed for k in range(50)}) == 50


def test_flight_k_world_is_drawn_from_its_own_seed(plan):
    # the world's streams: SeedSequence(flight seed).spawn(len(STREAMS)), one per name in
    # order; the sensor noise is standard normal (n, 12) times the sigma of each group
    k = 2
    _, seed_k = _by_hand(7, 4, k)
    sc = plan.scenario(plan.draw(k))
    world = build_world(sc)
    child = np.random.SeedSequence(seed_k).spawn(len(STREAMS))[STREAMS.index("sensor_noise")]
    z = np.random.default_rng(child).standard_normal((sc.n_steps, 12))
    sig = np.repeat([0.02, 0.05, np.radians(0.3), np.radians(0.6)], 3)
    np.testing.assert_allclose(world.noise, z * sig, rtol=1e-15)


# -- the paired verdict on small tables worked by hand -------------------------------------------


def _table(rows: list[tuple[int, str, str, float | None]]) -> pa.Table:
    flight, ctrl, status, rmse = zip(*rows, strict=True)
    return pa.table(
        {
            "flight": list(flight),
            "controller": list(ctrl),
            "status": list(status),
            "tracking_rmse_m": list(rmse),
        }
    )


def _rows(a: list, b: list) -> list:
    out = []
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        for name, v in (("chadc", x), ("hinf-integral", y)):
            if v is None:
                out.append((k, name, "diverged", None))
            else:
                out.append((k, name, "completed", v))
    return out


A = [1.0, 2.0, 3.0, 4.0, None, 0.5, None, 2.0]
B = [2.0, 2.0, 1.0, 5.0, 3.0, None, None, 2.5]
# by hand: per flight, a's score (a win 1, a tie 1/2, a loss 0; not completed = infinitely bad):
# 1, 1/2, 0, 1, 0 (a diverged, b not), 1 (b diverged), left out (neither), 1
SCORES = [1.0, 0.5, 0.0, 1.0, 0.0, 1.0, 1.0]
# ratios a/b over the flights both completed: 0.5, 1, 3, 0.8, 0.8 -> median 0.8
RATIOS = [0.5, 1.0, 3.0, 0.8, 0.8]


def test_win_rate_with_ties_and_median_ratio_worked_by_hand():
    doc = summarize(_table(_rows(A, B)), ["chadc", "hinf-integral"], seed=11)
    p = doc["pairs"]["chadc vs hinf-integral"]
    assert p["paired_flights"] == 7 and p["both_completed"] == 5
    assert p["win_rate"] == pytest.approx(4.5 / 7, rel=1e-15)
    assert p["median_ratio_tracking_rmse"] == pytest.approx(0.8, rel=1e-15)
    assert doc["controllers"]["chadc"]["status"] == {"completed": 6, "diverged": 2}
    assert doc["controllers"]["hinf-integral"]["status"] == {"completed": 6, "diverged": 2}
    # a tie alone is half a win, whichever side
    tie = summarize(_table(_rows([1.0], [1.0])), ["chadc", "hinf-integral"], seed=0)
    assert tie["pairs"]["chadc vs hinf-integral"]["win_rate"] == 0.5


def test_the_intervals_are_scipy_percentile_bootstraps_of_the_same_resamples():
    seed = 11
    doc = summarize(_table(_rows(A, B)), ["chadc", "hinf-integral"], seed=seed)
    p = doc["pairs"]["chadc vs hinf-integral"]
    # the documented generator: SeedSequence(seed, spawn_key=(2**31,)), first the win rate's
    # resamples, then the ratio's; scipy draws its resamples the same way from that generator
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
    kw = {"n_resamples": BOOTSTRAP_RESAMPLES, "method": "percentile", "confidence_level": 0.95}
    win = stats.bootstrap((np.array(SCORES),), np.mean, rng=rng, **kw).confidence_interval
    rat = stats.bootstrap((np.array(RATIOS),), np.median, rng=rng, **kw).confidence_interval
    np.testing.assert_allclose(p["win_rate_ci95"], [win.low, win.high], rtol=1e-12)
    np.testing.assert_allclose(p["median_ratio_ci95"], [rat.low, rat.high], rtol=1e-12)
    assert p["win_rate_ci95"][0] < 4.5 / 7 < p["win_rate_ci95"][1]


def test_the_win_rate_interval_agrees_with_the_binomial_one():
    # without ties the win rate is a binomial proportion; 200 flights, 120 wins: the
    # percentile bootstrap's 95 % interval lies within 0.01 of the exact (Clopper-Pearson) one
    wins = np.zeros(200, dtype=bool)
    wins[np.random.default_rng(5).permutation(200)[:120]] = True
    a = [1.0 if w else 2.0 for w in wins]
    doc = summarize(_table(_rows(a, [1.5] * 200)), ["chadc", "hinf-integral"], seed=3)
    p = doc["pairs"]["chadc vs hinf-integral"]
    exact = stats.binomtest(120, 200)
    assert p["win_rate"] == exact.statistic == 0.6
    ci = exact.proportion_ci(0.95, method="exact")
    np.testing.assert_allclose(p["win_rate_ci95"], [ci.low, ci.high], atol=0.01)
    # an 80 % interval would be 0.025 narrower at each end: this check tells them apart
    narrow = exact.proportion_ci(0.80, method="exact")
    assert (
        p["win_rate_ci95"][0] < narrow.low - 0.015 and p["win_rate_ci95"][1] > narrow.high + 0.015
    )


def test_the_verdict_sentence_carries_the_pair_numbers():
    doc = summarize(_table(_rows(A, B)), ["chadc", "hinf-integral"], seed=11)
    p = doc["pairs"]["chadc vs hinf-integral"]
    lo, hi = p["median_ratio_ci95"]
    assert doc["verdict"] == (
        f"CHADC tracked better than the integral H∞ baseline in {100 * 4.5 / 7:.0f} % of 7 "
        f"paired flights, median tracking-RMSE ratio chadc/hinf-integral 0.80 [{lo:.2f}, "
        f"{hi:.2f}]; not completed: chadc 2, hinf-integral 2."
    )
    # the other way round: the baseline named first when it wins most
    flipped = summarize(_table(_rows(B, A)), ["chadc", "hinf-integral"], seed=11)
    assert flipped["verdict"].startswith(
        f"The integral H∞ baseline tracked better than CHADC in {100 * 4.5 / 7:.0f} % of 7"
    )
    assert verdict(doc, ["chadc", "hinf-integral"]) == doc["verdict"]


# -- the table's cells, the fingerprint, the built-in list, the error messages -------------------

CELLS = """
name = "cells"
flights = 2
seed = 1
controllers = ["chadc"]
scenario = "paper-step20"

[[vary]]
key = "plant.mass"
mode = "scale"
distribution = "uniform"
low = 0.9
high = 1.1

[[vary]]
key = "plant.inertia"
distribution = "uniform"
low = [1e-3, 2e-3, 3e-3]
high = [2e-3, 3e-3, 4e-3]

[[vary]]
key = "reference.position"
distribution = "choice"
values = [[1.0, 0.0, -5.0], [0.0, 2.0, -5.0]]
"""


@pytest.fixture(scope="module")
def cells(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("cells") / "cells.toml"
    path.write_text(CELLS, encoding="utf-8")
    return load_campaign(path)


def test_the_table_cells_of_a_draw(cells):
    assert cells.vary_columns() == [
        "vary.plant.mass",
        "vary.plant.inertia.0",
        "vary.plant.inertia.1",
        "vary.plant.inertia.2",
        "vary.reference.position",
    ]
    mass, inertia, force = cells.vary
    assert mass.record(1.05) == {"vary.plant.mass": 1.05}
    rec = inertia.record(np.array([1.5e-3, 2.5e-3, 3.5e-3]))
    assert rec == {
        "vary.plant.inertia.0": 1.5e-3,
        "vary.plant.inertia.1": 2.5e-3,
        "vary.plant.inertia.2": 3.5e-3,
    }
    assert all(type(v) is float for v in rec.values())
    assert force.record([0.0, 2.0, -5.0]) == {"vary.reference.position": "[0.0, 2.0, -5.0]"}
    assert force.record(np.array([0.0, 2.0, -5.0])) == {
        "vary.reference.position": "[0.0, 2.0, -5.0]"
    }
    # scale multiplies the base value; set takes the draw as it is
    base_mass = Scenario(**cells.base_raw).vehicle.mass
    assert mass.apply(1.1) == pytest.approx(1.1 * base_mass, rel=1e-15)
    assert type(mass.apply(np.float64(1.1))) is float
    assert inertia.apply(np.array([1.0, 2.0, 3.0])) == [1.0, 2.0, 3.0]
    sc = cells.scenario(cells.draw(1))
    d = cells.draw(1)
    assert list(sc.reference.position) == d.draws[2]
    np.testing.assert_array_equal(sc.plant_params().inertia, d.draws[1])


def test_the_fingerprint_names_the_campaign_its_flights_and_its_base(cells, tmp_path):
    fp = cells.fingerprint()
    assert fp == {
        "campaign": cells.campaign.model_dump(mode="json"),
        "flights": 2,
        "base": cells.base_raw,
    }
    path = tmp_path / "cells.toml"
    path.write_text(CELLS, encoding="utf-8")
    assert load_campaign(path, flights=3).fingerprint()["flights"] == 3
    other = load_campaign(path)
    assert other.fingerprint() == fp


def test_the_builtin_campaigns_and_their_descriptions_read_by_hand():
    import tomllib
    from importlib import resources

    from cadc.campaign.spec import builtin_campaigns

    folder = resources.files("cadc.campaigns")
    want = {
        e.name.removesuffix(".toml"): tomllib.loads(e.read_text(encoding="utf-8"))["description"]
        for e in folder.iterdir()
        if e.name.endswith(".toml")
    }
    got = builtin_campaigns()
    assert got == want and list(got) == sorted(want)


BAD_FIELDS = [
    (
        '[[vary]]\nkey = "plant.mass"\ndistribution = "uniform"\nlow = 0.4\nhigh = 0.6\n'
        '[[vary]]\nkey = "plant.inertia"\ndistribution = "uniform"\nlow = "x"\nhigh = 1.0\n',
        "vary[1].low: Input should be a valid number, unable to parse string as a number "
        "(got 'x'); vary[1].low: Input should be a valid list (got 'x')",
    ),
    ("bogus = 1\n", "bogus: unknown key (check the spelling against the documented keys)"),
    ("seed = -1\n", "seed: Input should be greater than or equal to 0 (got -1)"),
    (
        'controllers = ["chadc", "pid"]\n',
        "controllers[1]: Input should be 'chadc', 'hinf-integral' or 'se3' (got 'pid')",
    ),
    (
        '[[vary]]\nkey = "plant.mass"\ndistribution = "uniform"\nlow = {a = 1}\nhigh = 0.6\n',
        "vary[0].low: Input should be a valid number; vary[0].low: Input should be a valid list",
    ),
]


@pytest.mark.parametrize(("body", "message"), BAD_FIELDS)
def test_field_errors_name_the_key_as_the_file_writes_it(tmp_path, body, message):
    path = tmp_path / "c.toml"
    path.write_text(f'name = "c"\nscenario = "paper-step20"\nflights = 3\n{body}', "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    assert str(info.value) == f"{path}: {message}"


def test_a_scenario_of_the_wrong_type_names_no_union_member(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('name = "c"\nscenario = 5\nflights = 3\n', "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    assert str(info.value) == (
        f"{path}: scenario: Input should be a valid string (got 5); "
        "scenario: Input should be a valid dictionary (got 5)"
    )


def test_per_controller_quantiles_by_hand():
    rows = [(k, "chadc", "completed", v) for k, v in enumerate([0.1, 0.4, 0.2, 0.3, 1.0])]
    rows += [(5, "chadc", "diverged", 9.0), (6, "chadc", "completed", None)]
    t = _table(rows)
    doc = summarize(t, ["chadc"], seed=0)
    q = doc["controllers"]["chadc"]["metrics"]["tracking_rmse_m"]
    v = np.array([0.1, 0.4, 0.2, 0.3, 1.0])  # the completed flights with a value only
    assert q == {
        "p50": 0.3,
        "p90": pytest.approx(0.4 + 0.6 * 0.6, rel=1e-12),  # linear between 0.4 and 1.0
        "p99": pytest.approx(0.4 + 0.96 * 0.6, rel=1e-12),
        "max": 1.0,
    }
    assert q["p90"] == pytest.approx(float(np.percentile(v, 90)), rel=1e-15)
    assert doc["controllers"]["chadc"] == {
        "flights": 7,
        "status": {"completed": 6, "diverged": 1},
        "metrics": {"tracking_rmse_m": q},
    }
    assert list(doc["controllers"]["chadc"]["status"]) == ["completed", "diverged"]
    assert doc["flights"] == 7


_V = '[[vary]]\nkey = "{key}"\ndistribution = "{dist}"\n'
SUPPORT_ERRORS = [
    (
        _V.format(key="plant.mas", dist="uniform") + "low = 0.4\nhigh = 0.6\n",
        "vary key 'plant.mas': the scenario has no key 'plant.mas' (keys there: arm_length, drag,"
        " gravity, inertia, mass, max_rotor_speed, model, motors, thrust_coefficient,"
        " torque_coefficient)",
    ),
    (
        _V.format(key="plant.mass", dist="normal") + "mean = 0.5\nstd = 0.05\n",
        "vary[0] plant.mass: the normal distribution reaches -49.5 at the unbounded lower tail"
        " (no low), which the scenario rejects: plant.mass: Input should be greater than 0"
        " (got -49.5); truncate it with low / high",
    ),
    (
        _V.format(key="plant.mass", dist="normal") + "mean = 0.5\nstd = 0.05\nlow = 0.0\n",
        "vary[0] plant.mass: the normal distribution reaches 0.0 at low, which the scenario"
        " rejects: plant.mass: Input should be greater than 0 (got 0.0)",
    ),
    (
        _V.format(key="plant.mass", dist="uniform") + "low = -0.1\nhigh = 0.6\n",
        "vary[0] plant.mass: the uniform distribution reaches -0.1 at low, which the scenario"
        " rejects: plant.mass: Input should be greater than 0 (got -0.1)",
    ),
    (
        _V.format(key="plant.mass", dist="choice") + "values = [0.5, -1.0]\n",
        "vary[0] plant.mass: the choice distribution reaches -1.0 at value -1.0, which the"
        " scenario rejects: plant.mass: Input should be greater than 0 (got -1.0)",
    ),
    (
        _V.format(key="mpc.horizon", dist="uniform") + "low = 0.5\nhigh = 3\n",
        "vary[0] mpc.horizon: the uniform distribution reaches 0.5 at low, which the scenario"
        " rejects: mpc: replan_interval (1.0 s) must not exceed the horizon (0.5 s): the plan"
        " would run out before the next re-plan",
    ),
    (
        _V.format(key="reference.position.7", dist="uniform") + "low = 0.5\nhigh = 2\n",
        "vary key 'reference.position.7': no item 'reference.position.7': reference.position"
        " has 3 item(s), indexed from 0",
    ),
    (
        _V.format(key="plant.inertia", dist="uniform") + "low = [1e-3, 1e-3]\nhigh = 1e-2\n",
        "vary key 'plant.inertia': parameter lists of length 2 for a vector of 3",
    ),
    (
        _V.format(key="plant.mass", dist="uniform") + "low = [0.4, 0.4]\nhigh = [0.6, 0.6]\n",
        "vary key 'plant.mass': parameter lists of length 2 for a scalar",
    ),
    (
        _V.format(key="mpc.horizon", dist="loguniform") + "low = 0\nhigh = 2\n",
        "vary[0]: loguniform needs low > 0 (vary key 'mpc.horizon')",
    ),
]


@pytest.mark.parametrize(("body", "message"), SUPPORT_ERRORS)
def test_each_vary_error_is_one_exact_line(tmp_path, body, message):
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\nscenario = "paper-step20"\nflights = 3\n{body}', "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    assert str(info.value) == f"{path}: {message}"


def test_the_support_ends_of_each_distribution():
    from cadc.campaign.spec import UNBOUNDED_STDS, Vary

    u = Vary(key="k", distribution="uniform", low=1.0, high=2.0)
    assert u.support_ends() == [("low", 1.0), ("high", 2.0)]
    n = Vary(key="k", distribution="normal", mean=1.0, std=0.5)
    assert n.support_ends() == [
        ("the unbounded lower tail (no low)", 1.0 - UNBOUNDED_STDS * 0.5),
        ("the unbounded upper tail (no high)", 1.0 + UNBOUNDED_STDS * 0.5),
    ]
    t = Vary(key="k", distribution="normal", mean=1.0, std=0.5, high=1.5)
    assert t.support_ends() == [("the unbounded lower tail (no low)", 1.0 - 500.0), ("high", 1.5)]
    c = Vary(key="k", distribution="choice", values=["a", 2])
    assert c.support_ends() == [("value 'a'", "a"), ("value 2", 2)]
    assert Vary(key="k", distribution="uniform", low=[1.0, 1.0], high=2.0).param_length() == 2
    assert u.param_length() is None


def test_an_untruncated_normal_and_a_choice_draw_by_hand():
    from cadc.campaign.spec import Vary

    n = Vary(key="k", distribution="normal", mean=[1.0, 2.0], std=[0.1, 0.2])
    got = n.sample(np.random.default_rng(3), 2)
    np.testing.assert_array_equal(got, np.random.default_rng(3).normal([1.0, 2.0], [0.1, 0.2]))
    assert got.dtype == np.float64
    one = Vary(key="k", distribution="normal", mean=1.0, std=0.1).sample(
        np.random.default_rng(3), None
    )
    assert type(one) is float and one == float(np.random.default_rng(3).normal(1.0, 0.1))
    c = Vary(key="k", distribution="choice", values=["a", "b", "c"])
    picks = [c.sample(np.random.default_rng(s), None) for s in range(20)]
    assert picks == [["a", "b", "c"][int(np.random.default_rng(s).integers(3))] for s in range(20)]
    # a normal truncated on one side only: the other side unbounded
    h = Vary(key="k", distribution="normal", mean=0.0, std=1.0, high=0.5)
    x = h.sample(np.random.default_rng(9), 2000)
    assert x.max() <= 0.5 and x.min() < -2.0
    u = np.random.default_rng(9).uniform(0.0, stats.norm.cdf(0.5), 2000)
    np.testing.assert_allclose(x, stats.norm.ppf(u), rtol=1e-9, atol=1e-12)


def test_a_zero_rmse_is_no_ratio_and_an_even_score_names_the_first_controller():
    # b's zero RMSE gives no ratio (a / 0); the flight still scores (a lost)
    doc = summarize(_table(_rows([1.0, 2.0, 0.5], [0.0, 1.0, 1.0])), C2, seed=2)
    p = doc["pairs"]["chadc vs hinf-integral"]
    assert p["win_rate"] == pytest.approx(1 / 3) and p["both_completed"] == 2
    assert p["median_ratio_tracking_rmse"] == pytest.approx(1.25)
    assert all(np.isfinite(p["median_ratio_ci95"]))
    tie = summarize(_table(_rows([1.0, 2.0], [2.0, 1.0])), C2, seed=0)
    assert tie["pairs"]["chadc vs hinf-integral"]["win_rate"] == 0.5
    assert tie["verdict"].startswith("CHADC tracked better than the integral H∞ baseline in 50 %")
    assert "not completed" not in tie["verdict"]


def test_a_table_without_tracking_rmse_counts_every_flight_as_not_scored():
    t = pa.table({"flight": [0, 0], "controller": C2, "status": ["completed", "completed"]})
    doc = summarize(t, C2, seed=0)
    p = doc["pairs"]["chadc vs hinf-integral"]
    assert p["paired_flights"] == 0 and p["win_rate"] is None
    assert doc["controllers"]["chadc"]["metrics"] == {}
    assert doc["verdict"] == "No flight of 1 completed with either chadc or hinf-integral."


def test_three_controllers_give_three_pairs_in_order():
    rows = _rows([1.0, 2.0], [2.0, 1.0])
    rows += [(0, "x", "completed", 3.0), (1, "x", "completed", 0.5)]
    doc = summarize(_table(rows), [*C2, "x"], seed=0)
    assert list(doc["pairs"]) == ["chadc vs hinf-integral", "chadc vs x", "hinf-integral vs x"]
    assert doc["pairs"]["chadc vs x"]["win_rate"] == 0.5
    assert doc["pairs"]["hinf-integral vs x"]["win_rate"] == 0.5
    assert doc["pairs"]["chadc vs x"]["median_ratio_tracking_rmse"] == pytest.approx(
        np.median([1 / 3, 4.0])
    )


C2 = ["chadc", "hinf-integral"]


def test_the_bootstrap_generator_is_the_documented_one_on_a_continuous_table():
    # medians of continuous ratios: the 2.5 / 97.5 % points depend on the resamples drawn,
    # so matching scipy's with the documented generator pins it (and the seed reaches it)
    r = np.random.default_rng(4)
    a, b = list(r.uniform(0.5, 1.5, 40)), list(r.uniform(0.5, 1.5, 40))
    ratios = np.array(a) / np.array(b)
    scores = np.where(np.array(a) < np.array(b), 1.0, 0.0)
    kw = {"n_resamples": BOOTSTRAP_RESAMPLES, "method": "percentile", "confidence_level": 0.95}
    for seed in (11, 12):
        p = summarize(_table(_rows(a, b)), C2, seed=seed)["pairs"]["chadc vs hinf-integral"]
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
        win = stats.bootstrap((scores,), np.mean, rng=rng, **kw).confidence_interval
        rat = stats.bootstrap((ratios,), np.median, rng=rng, **kw).confidence_interval
        np.testing.assert_allclose(p["win_rate_ci95"], [win.low, win.high], rtol=1e-12)
        np.testing.assert_allclose(p["median_ratio_ci95"], [rat.low, rat.high], rtol=1e-12)
    s11 = summarize(_table(_rows(a, b)), C2, seed=11)["pairs"]["chadc vs hinf-integral"]
    s12 = summarize(_table(_rows(a, b)), C2, seed=12)["pairs"]["chadc vs hinf-integral"]
    assert s11["median_ratio_ci95"] != s12["median_ratio_ci95"]


def test_a_flight_one_controller_lacks_is_not_paired():
    rows = [r for r in _rows([1.0, 2.0, 3.0], [2.0, 1.0, 4.0]) if r[:2] != (1, "hinf-integral")]
    p = summarize(_table(rows), C2, seed=0)["pairs"]["chadc vs hinf-integral"]
    assert p["paired_flights"] == 2 and p["win_rate"] == 1.0
    assert p["median_ratio_tracking_rmse"] == pytest.approx(np.median([0.5, 0.75]))


def test_verdicts_of_controllers_without_a_long_name_and_without_rmse():
    rows = [(0, "x", "completed", 1.0), (0, "y", "completed", 2.0)]
    doc = summarize(_table(rows), ["x", "y"], seed=0)
    assert doc["verdict"].startswith("X tracked better than y in 100 % of 1 paired flights")
    flipped = summarize(_table(rows), ["y", "x"], seed=0)
    assert flipped["verdict"].startswith("X tracked better than y in 100 % of 1 paired flights")
    assert "ratio y/x 2.00" in flipped["verdict"]
    one = summarize(_table(rows[:1]), ["x"], seed=0)
    assert one["verdict"] == "x completed 1 of 1 flights, median tracking RMSE 1.000 m."
    t = pa.table({"flight": [0], "controller": ["chadc"], "status": ["completed"]})
    assert summarize(t, ["chadc"], seed=0)["verdict"] == "CHADC completed 1 of 1 flights."


def _load_text(tmp_path, text: str, **kw):
    path = tmp_path / "c.toml"
    path.write_text(text, encoding="utf-8")
    return path, load_campaign(path, **kw)


def test_keys_through_lists_and_tables_and_their_errors(tmp_path):
    head = 'name = "c"\nflights = 2\nseed = 3\n'
    scen = (
        '[scenario]\nextends = "paper-step20"\n[scenario.mpc]\nhorizon = 5.0\n'
        '[[scenario.disturbances]]\nkind = "step"\nstart = 1.0\nforce = [0.5, 0.0, 0.0]\n'
    )
    vary = (
        _V.format(key="disturbances.0.force.1", dist="uniform") + "low = 0.1\nhigh = 0.2\n"
        + _V.format(key="reference.position.1", dist="uniform") + "low = 1.0\nhigh = 2.0\n"
        + _V.format(key="plant.inertia", dist="uniform")
        + "mode = \"scale\"\nlow = 0.9\nhigh = 1.1\n"
        + _V.format(key="inner.baseline_max_gain", dist="uniform") + "low = 50\nhigh = 60\n"
    )  # fmt: skip
    path, plan = _load_text(tmp_path, head + vary + scen)
    base = plan.base_raw
    step20 = Scenario(**plan.base_raw)
    # [scenario.mpc] merged key by key over paper-step20's [mpc]
    from cadc.scenario import load_scenario

    paper = load_scenario("paper-step20")
    assert step20.mpc.horizon == 5.0 and step20.mpc.degree == paper.mpc.degree
    assert step20.mpc.interior_knots == paper.mpc.interior_knots
    before = copy.deepcopy(base)
    d = plan.draw(1)
    sc = plan.scenario(d)
    assert plan.base_raw == before  # a flight's scenario leaves the base as it was
    assert sc.disturbances[0].force == (0.5, d.draws[0], 0.0)
    assert sc.reference.position == (paper.reference.position[0], d.draws[1],
                                     paper.reference.position[2])  # fmt: skip
    assert np.asarray(d.draws[2]).shape == (3,) and len(set(d.draws[2])) == 3
    np.testing.assert_allclose(
        sc.plant_params().inertia, np.array(paper.vehicle.inertia) * d.draws[2]
    )
    assert sc.inner.baseline_max_gain == d.draws[3] and plan.label == str(path)
    errors = [
        ("mpc.bogus.x",
         "vary key 'mpc.bogus.x': the scenario has no key 'mpc.bogus' (keys there: "),
        ("reference.position.3", "vary key 'reference.position.3': no item 'reference.position.3'"
         ": reference.position has 3 item(s), indexed from 0"),
        ("reference.position.x", "vary key 'reference.position.x': no item 'reference.position.x'"
         ": reference.position has 3 item(s), indexed from 0"),
        ("name", "vary key 'name': the campaign sets it per flight"),
    ]  # fmt: skip
    for key, message in errors:
        body = head + 'scenario = "paper-step20"\n' + _V.format(key=key, dist="uniform")
        p = tmp_path / "e.toml"
        p.write_text(body + "low = 0.1\nhigh = 0.2\n", "utf-8")
        with pytest.raises(ConfigError) as info:
            load_campaign(p)
        assert str(info.value).startswith(f"{p}: {message}"), str(info.value)
    p = tmp_path / "t.toml"
    p.write_text(head + 'scenario = "paper-step20"\n' + _V.format(key="wind", dist="uniform")
                 + "low = 0.1\nhigh = 0.2\n" + _V.format(key="plant", dist="uniform")
                 + "low = 1\nhigh = 2\n", "utf-8")  # fmt: skip
    with pytest.raises(ConfigError) as info:
        load_campaign(p)
    assert "vary key 'plant' is a table; vary one of its keys: plant.model, plant.mass, " in str(
        info.value
    )


def test_loading_errors_name_the_file(tmp_path):
    from cadc.campaign.spec import builtin_campaigns

    with pytest.raises(ConfigError) as info:
        load_campaign("no-such-campaign")
    names = ", ".join(sorted(builtin_campaigns()))
    assert str(info.value) == (
        f"no campaign 'no-such-campaign': not a built-in name ({names}) and no file there"
    )
    p = tmp_path / "bad.toml"
    p.write_text("name = \n", "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(p)
    assert str(info.value).startswith(f"{p}: invalid TOML: ")
    p.write_text('name = "c"\nflights = 3\nscenario = "nope.toml"\n', "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(p)
    assert str(info.value).startswith(f"{p}: scenario: ")
    _, one = _load_text(tmp_path, 'name = "c"\nflights = 3\nscenario = "paper-step20"\n', flights=1)
    assert one.flights == 1
    plan = load_campaign("robustness-square-ideal")
    assert (
        plan.label == "robustness-square-ideal" and plan.campaign.name == "robustness-square-ideal"
    )
    body = 'name = "c"\nflights = 3\nscenario = "paper-step20"\n'
    body += _V.format(key="plant.inertia", dist="uniform") + 'low = [0.1, "x"]\nhigh = [1, 1]\n'
    p.write_text(body, "utf-8")
    with pytest.raises(ConfigError) as info:
        load_campaign(p)
    assert "vary[0].low[1]: Input should be a valid number" in str(info.value)


def test_vector_draws_with_scalar_parameters_and_a_normal_cut_below(tmp_path):
    from cadc.campaign.spec import Vary

    lg = Vary(key="k", distribution="loguniform", low=0.5, high=2.0)
    x = lg.sample(np.random.default_rng(1), 3)
    want = np.exp(np.random.default_rng(1).uniform(np.log(0.5), np.log(2.0), 3))
    assert x.shape == (3,) and np.array_equal(x, want)
    n = Vary(key="k", distribution="normal", mean=1.0, std=0.2)
    assert np.array_equal(n.sample(np.random.default_rng(1), 3),
                          np.random.default_rng(1).normal(1.0, 0.2, 3))  # fmt: skip
    lo = Vary(key="k", distribution="normal", mean=0.0, std=1.0, low=-0.5)
    x = lo.sample(np.random.default_rng(9), 2000)
    u = np.random.default_rng(9).uniform(stats.norm.cdf(-0.5), 1.0, 2000)
    np.testing.assert_allclose(x, stats.norm.ppf(u), rtol=1e-9, atol=1e-12)
    assert x.min() >= -0.5 and x.max() > 2.0
    both = Vary(key="k", distribution="normal", mean=0.0, std=1.0, low=-0.5, high=0.5)
    assert np.all(np.abs(both.sample(np.random.default_rng(2), 500)) <= 0.5)


def test_the_support_check_leaves_the_base_and_an_inline_scenario_needs_no_parent(tmp_path):
    from cadc.scenario import load_scenario

    body = 'name = "c"\nflights = 2\nscenario = "paper-step20"\n'
    body += _V.format(key="reference.position.1", dist="uniform") + "low = 1.0\nhigh = 2.0\n"
    _, plan = _load_text(tmp_path, body)
    paper = load_scenario("paper-step20")
    assert plan.base_raw["reference"]["position"] == list(paper.reference.position)
    inline = 'name = "c"\nflights = 1\n[scenario]\nname = "own"\nduration = 1.0\n'
    inline += '[scenario.reference]\nkind = "step"\nposition = [0.0, 0.0, -1.0]\n'
    _, own = _load_text(tmp_path, inline)
    assert own.base_raw["name"] == "own" and own.base_raw["duration"] == 1.0
    p = tmp_path / "d.toml"
    body = 'name = "c"\nflights = 1\nscenario = "paper-step20"\n'
    p.write_text(
        body + _V.format(key="plant.drag", dist="uniform") + "low = 1\nhigh = 2\n", "utf-8"
    )
    with pytest.raises(ConfigError) as info:
        load_campaign(p)
    assert str(info.value).startswith(f"{p}: vary key 'plant.drag': the scenario has no key 'drag'")


def test_a_two_sided_truncated_normal_is_scipys_truncnorm_of_the_same_uniforms():
    from cadc.campaign.spec import Vary

    v = Vary(key="k", distribution="normal", mean=1.0, std=0.5, low=0.6, high=1.9)
    x = v.sample(np.random.default_rng(4), 1000)
    alpha, beta = (0.6 - 1.0) / 0.5, (1.9 - 1.0) / 0.5
    a, b = stats.norm.cdf(alpha), stats.norm.cdf(beta)
    q = (np.random.default_rng(4).uniform(a, b, 1000) - a) / (b - a)
    want = stats.truncnorm.ppf(q, alpha, beta, loc=1.0, scale=0.5)
    np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-12)
    assert x.min() >= 0.6 and x.max() <= 1.9


class _EdgeUniform:
    """A generator whose uniform draws are the two ends of its range, ``[low, high]``: numpy's
    uniform lies in ``[low, high)`` and may return ``high`` by rounding (its documentation)."""

    def uniform(self, low, high, shape):
        assert shape == (2,)
        return np.array([float(low), float(high)])


def test_a_truncated_normal_drawn_at_the_ends_of_its_uniform_is_its_truncation_points():
    # mean 1, std 0.5 cut to [-1.0, 1.8]: the inverse CDF of the CDF at each end overshoots it
    # by rounding (-1.0 - 4e-16 and 1.8 + 2e-16); scipy's truncnorm puts its 0 and 1 quantiles
    # on the points themselves, and so must the draws
    from scipy.special import ndtr, ndtri

    from cadc.campaign.spec import Vary

    lo, hi = -1.0, 1.8
    assert 1.0 + 0.5 * ndtri(ndtr((lo - 1.0) / 0.5)) < lo  # the rounding this test needs
    assert 1.0 + 0.5 * ndtri(ndtr((hi - 1.0) / 0.5)) > hi
    want = stats.truncnorm.ppf([0.0, 1.0], (lo - 1.0) / 0.5, (hi - 1.0) / 0.5, 1.0, 0.5)
    assert list(want) == [lo, hi]
    v = Vary(key="k", distribution="normal", mean=1.0, std=0.5, low=lo, high=hi)
    assert list(v.sample(_EdgeUniform(), 2)) == [lo, hi]


@pytest.mark.parametrize(
    ("low", "high"),
    [(-40.0, -39.0), (9.0, 10.0), (39.0, 40.0)],
    ids=["lower-cdf-underflows-to-0", "upper-cdf-rounds-to-1", "both-cdfs-round-to-1"],
)
def test_a_normal_truncated_far_in_a_tail_stays_between_its_bounds(low, high):
    # where the normal CDF of both truncation points rounds to 0 (or to 1), the uniform draw
    # between them is 0 (or 1) and its inverse CDF -inf (or inf): the draws must still be
    # finite and inside [low, high] (scipy's truncnorm puts them there too)
    from cadc.campaign.spec import Vary

    lo, hi = 1.0 + 0.5 * low, 1.0 + 0.5 * high
    v = Vary(key="k", distribution="normal", mean=1.0, std=0.5, low=lo, high=hi)
    x = v.sample(np.random.default_rng(0), 50)
    ref = stats.truncnorm.rvs(low, high, loc=1.0, scale=0.5, size=50, random_state=0)
    assert np.all(np.isfinite(ref)) and ref.min() >= lo and ref.max() <= hi
    assert np.all(np.isfinite(x)) and x.min() >= lo and x.max() <= hi
    one = v.sample(np.random.default_rng(0), None)
    assert lo <= one <= hi
    # one-sided: the same with the other side unbounded
    side = {"low": lo} if low > 0 else {"high": hi}
    w = Vary(key="k", distribution="normal", mean=1.0, std=0.5, **side)
    y = w.sample(np.random.default_rng(0), 50)
    assert np.all(np.isfinite(y)) and (y.min() >= lo if low > 0 else y.max() <= hi)


def test_a_builtin_campaign_without_a_description_lists_an_empty_one(monkeypatch, tmp_path):
    from cadc.campaign import spec

    (tmp_path / "plain.toml").write_text('name = "plain"\nflights = 1\n', "utf-8")
    (tmp_path / "told.toml").write_text('name = "told"\ndescription = "d"\n', "utf-8")
    monkeypatch.setattr(
        spec, "_builtin_files", lambda: {p.stem: p for p in sorted(tmp_path.glob("*.toml"))}
    )
    assert spec.builtin_campaigns() == {"plain": "", "told": "d"}


def test_campaign_files_are_read_as_utf8_whatever_the_locale(monkeypatch, tmp_path):
    # Python reads a text file without an encoding in the locale's codec: simulate a Latin-1
    # locale, under which a UTF-8 file with non-ASCII text decodes wrongly unless it is asked
    # for as UTF-8
    import pathlib

    from cadc.campaign import spec

    real = pathlib.Path.read_text

    def locale_read_text(self, encoding=None, errors=None):
        return real(self, encoding="latin-1" if encoding is None else encoding, errors=errors)

    text = 'name = "ĉ"\ndescription = "H∞ vs µ"\nflights = 1\nscenario = "paper-step20"\n'
    folder = tmp_path / "builtin"
    folder.mkdir()
    (folder / "uni.toml").write_text(text, encoding="utf-8")
    monkeypatch.setattr(pathlib.Path, "read_text", locale_read_text)
    assert (folder / "uni.toml").read_text() != text  # the simulated locale is not UTF-8
    monkeypatch.setattr(spec, "_builtin_files", lambda: {"uni": folder / "uni.toml"})
    assert spec.builtin_campaigns() == {"uni": "H∞ vs µ"}
    plan = spec.load_campaign("uni")
    assert plan.campaign.name == "ĉ" and plan.campaign.description == "H∞ vs µ"
    own = tmp_path / "own.toml"
    own.write_text(text, encoding="utf-8")
    plan = spec.load_campaign(own)
    assert plan.campaign.name == "ĉ" and plan.campaign.description == "H∞ vs µ"
