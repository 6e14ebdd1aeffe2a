"""Shared printing for the benchmark scripts."""

import json
import sys

from cadc.bench.suite import machine_info


def header(title: str) -> None:
    m = machine_info()
    print(f"# {title}\n# machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}")


def dump(obj: object) -> None:
    json.dump(obj, sys.stdout, indent=2)
    print()
