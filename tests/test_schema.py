"""Every key of a scenario or campaign file is documented once, in its model's Field.

The documentation's scenario reference is generated from :mod:`cadc.schema`; these tests make
sure that what it generates is complete: every key has a description, every number a unit, and
the tables reach every key the built-in scenarios use.
"""

from __future__ import annotations

import tomllib
from importlib import resources

import pytest

from cadc.schema import campaign_tables, crane_scenario_tables, scenario_tables, split_unit

TABLES = scenario_tables() + campaign_tables() + crane_scenario_tables()
KEYS = [k for t in TABLES for k in t.keys]


def _leaf_paths(raw: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for name, value in raw.items():
        path = f"{prefix}{name}"
        if isinstance(value, dict):
            out |= _leaf_paths(value, path + ".")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                out |= _leaf_paths(item, path + "[].")
        else:
            out.add(path)
    return out


def test_the_walk_reaches_every_table():
    headers = {t.header for t in scenario_tables()}
    for h in ("[vehicle]", "[plant]", "[plant.drag]", "[plant.motors]", "[initial]", "[mpc]",
              "[inner]", "[wind]", "[sensors]", "[faults]", "[[faults.rotor]]"):  # fmt: skip
        assert h in headers
    for kind in ("step", "waypoints", "circle"):
        assert f'[reference] (kind = "{kind}")' in headers
    for kind in ("step", "sine", "gust"):
        assert f'[[disturbances]] (kind = "{kind}")' in headers
    assert {t.header for t in campaign_tables()} == {"", "[[vary]]"}


@pytest.mark.parametrize("key", KEYS, ids=[k.path for k in KEYS])
def test_every_key_has_a_description(key):
    assert key.description.strip(), f"{key.path}: add a Field(description=...) to its model"


@pytest.mark.parametrize("key", [k for k in KEYS if k.numeric], ids=lambda k: k.path)
def test_every_number_has_a_unit(key):
    assert key.unit, f'{key.path}: start its description with its unit, e.g. "[m] ..." or "[-]"'


def test_degree_keys_say_degrees():
    for key in KEYS:
        if key.name.endswith("_deg"):
            assert key.unit.startswith("deg"), key.path


@pytest.mark.parametrize("name", ["paper-square", "windy-square", "gusty-hover", "smooth-step20"])
def test_the_reference_lists_every_key_a_builtin_scenario_uses(name):
    raw = tomllib.loads((resources.files("cadc.scenarios") / f"{name}.toml").read_text())
    documented = {k.path for t in scenario_tables() for k in t.keys}
    used = _leaf_paths(raw)
    assert used <= documented, sorted(used - documented)


def test_the_crane_tables_list_every_key_its_built_ins_use():
    headers = {t.header for t in crane_scenario_tables()}
    assert {"", "[crane]", "[initial]", "[reference]", "[mpc]", "[inner]"} <= headers
    assert {'[[wind]] (kind = "step")', '[[wind]] (kind = "gust")'} <= headers
    documented = {k.path for t in crane_scenario_tables() for k in t.keys}
    for name in ("crane-transfer", "crane-gusts"):
        raw = tomllib.loads((resources.files("cadc.scenarios") / f"{name}.toml").read_text())
        used = _leaf_paths(raw)
        assert used <= documented, sorted(used - documented)


def test_split_unit():
    assert split_unit("[m/s] NED") == ("m/s", "NED")
    assert split_unit("no unit here") == ("", "no unit here")
    assert split_unit(None) == ("", "")


def test_a_planted_undocumented_key_is_caught():
    from cadc._config import FrozenModel
    from cadc.schema import _tables

    class Planted(FrozenModel):
        """A table."""

        speed: float = 1.0

    (table,) = _tables(Planted, "[planted]", "planted", "planted")
    (key,) = table.keys
    assert key.numeric and not key.unit and not key.description
