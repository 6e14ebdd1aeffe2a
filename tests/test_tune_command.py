"""``cadc tune``'s command, the flights' sets and the families' spaces, against what the mutation
run of ``cadc/tune/command.py``, ``flights.py`` and ``space.py`` found untested: every option
handed to each family's search and to its pool, a family that finished no trial, an impossible
draw's flight, the whole refusal of two vehicle models, the SE(3) defaults read axis by axis and
small positive SE(3) gains. Nothing flies and nothing is synthesised."""

from __future__ import annotations

import dataclasses
import json
import math
from types import SimpleNamespace

import pytest

from cadc.errors import ConfigError
from cadc.inner.synthesis import load_gains, paper_gains
from cadc.params import QuadrotorParams
from cadc.tune import command, flights, space
from cadc.tune.flights import load_set
from cadc.tune.pool import Pool
from cadc.tune.search import Trial


class _Pool(Pool):
    where = "a stand-in"

    def __init__(self):
        super().__init__()
        self.closed = 0

    def close(self):
        self.closed += 1


def test_cadc_tune_hands_each_search_every_option_and_its_pool_and_fails_a_family_without_trials(
    tmp_path, monkeypatch
):
    opened, searched = [], []
    monkeypatch.setattr(
        command, "open_pool", lambda w, s: opened.append((w, s, _Pool())) or opened[-1][2]
    )
    best = Trial("chadc", {"gamma": 0.8}, 154.0, 20.0, 0.25, [0.25], slot=0, state="complete")
    best.gains = paper_gains()

    def search(family, plans, **kw):
        searched.append((family, plans, kw))
        return [best] if family == "chadc" else []  # se3 finishes no trial

    monkeypatch.setattr(command, "tune", search)
    monkeypatch.setattr(command, "fly_task", lambda *a: pytest.fail("validated"))
    out = tmp_path / "out"
    opts = {
        "controller": ["se3", "chadc"],
        "campaign": ["train-hover"],
        "flights": 3,
        "seed": 7,
        "trials": 5,
        "batch": 4,
        "search_seed": 11,
        "sampler": "random",
        "prune": True,
        "max_gain": 120.0,
        "max_noise": 25.0,
        "validate": ["validation-hop"],
        "validate_flights": 0,
        "storage": None,
        "study": "s",
        "workers": 3,
        "scheduler": "tcp://sched:8786",
        "out": out,
    }
    doc, found = command.run_tune(opts, command="cadc tune (t)", echo=lambda s: None)
    assert found is False  # se3 found no design
    ((workers, scheduler, pool),) = opened
    assert (workers, scheduler, pool.closed) == (3, "tcp://sched:8786", 1)
    db = f"sqlite:///{(out / 'tune.db').resolve()}"
    assert [f for f, _, _ in searched] == ["se3", "chadc"]
    for _, plans, kw in searched:
        assert [(p.campaign.name, p.campaign.seed) for p in plans] == [("train-hover", 7)]
        assert callable(kw.pop("progress")) and kw.pop("pool") is pool
        assert kw == {
            "flights": 3,
            "trials": 5,
            "max_gain": 120.0,
            "max_noise": 25.0,
            "seed": 11,
            "batch": 4,
            "sampler": "random",
            "storage": db,
            "study": "s",
            "prune": True,
        }
    se3 = doc["families"]["se3"]
    assert se3 == {
        "best": None, "finished": 0, "complete": 0, "pruned": 0, "failed": 0, "trials": []
    }  # fmt: skip
    chadc = doc["families"]["chadc"]
    assert chadc["best"] == best.record() and chadc["file"] == str(out / "chadc.toml")
    assert load_gains(out / "chadc.toml").K.tolist() == paper_gains().K.tolist()
    assert json.loads((out / "record.json").read_text()) == json.loads(json.dumps(doc))
    # a search that finished no trial at all: no design, nothing written but the record
    monkeypatch.setattr(command, "tune", lambda family, plans, **kw: [])
    doc, found = command.run_tune(opts | {"controller": ["chadc"], "out": tmp_path / "none"},
                                  command="c", echo=lambda s: None)  # fmt: skip
    assert found is False and doc["families"]["chadc"]["best"] is None
    assert sorted(p.name for p in (tmp_path / "none").iterdir()) == ["record.json"]


def test_a_flight_task_hands_the_engine_no_gains_for_an_impossible_draw(monkeypatch):
    seen = []

    def batch(plan, ks, keys, out, engine):
        seen.append((plan, ks, keys, out, engine))
        return {"rows": [{"status": "error", "message": "ConfigError: bad draw"}]}

    def scenario(draw):
        raise ConfigError("bad draw")

    plan = SimpleNamespace(
        controllers=["se3"], campaign=SimpleNamespace(name="c"), draw=lambda k: k, scenario=scenario
    )
    monkeypatch.setattr(flights, "fly_batch", batch)
    got = flights.fly_task([plan], "G", [(0, 4)], "python")
    assert got == [(math.inf, "c flight 4: error: ConfigError: bad draw")]
    ((p, ks, keys, out, engine),) = seen
    assert p is plan and ks == [4] and out is None and engine == "python"
    assert type(keys) is dict and keys == {}  # a dict of gains, as fly_batch takes: empty


def test_two_vehicle_models_are_refused_with_the_whole_message():
    plans = load_set(["train-hover", "train-step"])
    heavy = dataclasses.replace(
        plans[1], base_raw=plans[1].base_raw | {"vehicle": QuadrotorParams(mass=0.7).model_dump()}
    )
    with pytest.raises(ConfigError) as info:
        flights.controller_model([plans[0], heavy])
    assert str(info.value) == (
        "--campaign: train-step's [vehicle] differs from train-hover's; the designs of one "
        "search are synthesised for one vehicle model (vary [plant] keys for a mismatched vehicle)"
    )


def test_the_se3_default_design_reads_x_for_horizontal_and_roll_for_roll_and_pitch(monkeypatch):
    import cadc.settings
    from cadc.settings import Se3Settings

    # every axis its own default, so each entry shows which axis it was read from
    odd = Se3Settings(kp=(1, 2, 3), kv=(4, 5, 6), kR=(7, 8, 9), kOmega=(10, 11, 12))
    monkeypatch.setattr(cadc.settings, "Se3Settings", lambda: odd)
    assert space.default_designs("se3") == [
        {"kp_xy": 1.0, "kp_z": 3.0, "kv_xy": 4.0, "kv_z": 6.0,
         "kR_rp": 7.0, "kR_yaw": 9.0, "kOmega_rp": 10.0, "kOmega_yaw": 12.0}
    ]  # fmt: skip


def test_an_se3_design_at_its_space_s_low_corner_and_below_one_is_accepted():
    low = {k: lo for k, (lo, _) in space.SE3_SPACE.items()}
    high = {k: hi for k, (_, hi) in space.SE3_SPACE.items()}
    assert low["kv_xy"] == 0.5  # a gain below 1 in the space
    for design in (low, dict.fromkeys(low, 1e-3), high):
        g = space.synthesize_design("se3", design, QuadrotorParams())
        assert g.matrix.tolist() == space.se3_gains(design).matrix.tolist()


def test_one_validation_flight_is_flown_and_its_seeds_checked(tmp_path, monkeypatch):
    best = Trial("se3", {}, 1.0, 1.0, 0.25, [0.25], slot=0, state="complete")
    best.gains = space.se3_gains(space.default_designs("se3")[0])
    monkeypatch.setattr(command, "open_pool", lambda w, s: _Pool())
    monkeypatch.setattr(command, "tune", lambda family, plans, **kw: [best])
    flown = []
    monkeypatch.setattr(
        command, "fly_task", lambda own, g, fl, engine: flown.append(list(fl)) or [(0.5, "")]
    )
    opts = {
        "controller": ["se3"], "campaign": ["train-hover"], "flights": 1, "seed": None,
        "trials": 1, "batch": 1, "search_seed": 0, "sampler": "random", "prune": False,
        "max_gain": 500.0, "max_noise": None, "validate": ["validation-hop"],
        "validate_flights": 1, "storage": None, "study": "v", "workers": 1, "scheduler": None,
        "out": tmp_path / "out",
    }  # fmt: skip
    doc, found = command.run_tune(opts, command="c", echo=lambda s: None)
    assert found is True and flown == [[(0, 0)]]
    assert doc["families"]["se3"]["validation"]["flown"] == 1
    # one validation flight is enough to refuse validating on the training campaign's seeds
    with pytest.raises(ConfigError, match=r"^--validate: train-hover with seed 101 is also a"):
        command.run_tune(opts | {"validate": ["train-hover"]}, command="c")
