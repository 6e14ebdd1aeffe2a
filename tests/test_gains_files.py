"""Gains files (``cadc synth --out``, ``inner.gains = PATH``): the baseline's round trip and
the errors that name the file and the key."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from cadc.errors import ConfigError
from cadc.inner.synthesis import IntegralHinfGains, load_gains, paper_gains, save_gains
from cadc.inner.synthesis.files import DESIGNS_DIR, shipped_gains


def test_baseline_gains_round_trip_through_a_file(tmp_path):
    g = shipped_gains("hinf-integral")
    assert isinstance(g, IntegralHinfGains)
    back = load_gains(save_gains(tmp_path / "b.toml", g, command="cadc tune ..."))
    assert isinstance(back, IntegralHinfGains)
    np.testing.assert_array_equal(back.K, g.K)
    assert back.integral_weight == g.integral_weight and back.design == g.design
    assert back.hinf_norm == pytest.approx(g.hinf_norm, rel=1e-9)  # recomputed, same answer
    data = tomllib.loads((tmp_path / "b.toml").read_text())
    assert data["kind"] == "hinf-integral" and data["command"] == "cadc tune ..."


def test_save_and_shipped_gains_reject_what_they_do_not_know(tmp_path):
    with pytest.raises(ConfigError, match="save_gains: expected ChadcGains or IntegralHinfGains"):
        save_gains(tmp_path / "x.toml", {"K": np.zeros((4, 12))})
    assert not (tmp_path / "x.toml").exists()
    with pytest.raises(ConfigError, match="controller: expected 'chadc' or 'hinf-integral'"):
        shipped_gains("pid")


CONTEST = Path(__file__).parents[1] / "docs" / "data" / "contest"


@pytest.mark.parametrize("family", ["chadc", "hinf-integral"])
def test_shipped_designs_are_the_contests_chosen_ones(family):
    """The shipped file is the contest's, byte for byte, with the search's command in it; its
    gains are the chosen trial's (gain budget and design parameters as contest.json reports)."""
    shipped = (DESIGNS_DIR / f"{family}.toml").read_bytes()
    assert shipped == (CONTEST / f"{family}.toml").read_bytes()
    contest = json.loads((CONTEST / "contest.json").read_text(encoding="utf-8"))
    chosen = contest["families"][family]["chosen"]
    g = shipped_gains(family)
    assert float(np.max(np.abs(g.K))) == pytest.approx(chosen["gain_budget"], rel=1e-12)
    assert float(np.max(np.abs(g.K))) <= contest["budgets"]["max_gain"]
    record = json.loads((CONTEST / "record.json").read_text(encoding="utf-8"))
    assert tomllib.loads(shipped.decode())["command"] == record["command"]
    assert "--search-seed 24" in record["command"]


def _edited(tmp_path, **changes):
    path = save_gains(tmp_path / "g.toml", paper_gains())
    data = tomllib.loads(path.read_text())
    data.update(changes)
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"design": 3.0}, "key 'design' must be a table of numbers"),
        ({"design": {"decay": "fast"}}, "key 'design.decay' must be a number, got 'fast'"),
        ({"K": "zeros"}, "key 'K' must be a list of rows of numbers"),
        ({"K": [[1.0] * 12] * 3 + [[1.0] * 11]}, "key 'K' has rows of different lengths"),
        ({"L": [[0.0] * 12] * 5}, r"key 'L': expected shape \(6, 12\), got \(5, 12\)"),
    ],
)
def test_a_bad_gains_file_names_the_key(tmp_path, changes, message):
    path = _edited(tmp_path, **changes)
    with pytest.raises(ConfigError, match=message) as info:
        load_gains(path)
    assert "g.toml" in str(info.value)
