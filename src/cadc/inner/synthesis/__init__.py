"""Gain synthesis for the inner loop: Theorem 5.1 (CHADC) and the integral H-infinity baseline.

The package keeps its dependencies apart, so that flying a gains file or the paper's gains never
imports cvxpy:

- :mod:`~cadc.inner.synthesis.model`: eqs. (43)-(48) with the corrected ``B3``
(docs/guide/paper.md, erratum 3), the
  integral augmentation of the baseline (docs/guide/paper.md, erratum 8);
- :mod:`~cadc.inner.synthesis.norms`: the H-infinity norm (Hamiltonian iteration, no LMI), the
  independent check of every synthesised gain;
- :mod:`~cadc.inner.synthesis.gains`: the checked gain objects and the paper's printed gains;
- :mod:`~cadc.inner.synthesis.files`: gains files (TOML) and the report that ``cadc synth`` prints;
- :mod:`~cadc.inner.synthesis.lmi` and :mod:`~cadc.inner.synthesis.baseline` (cvxpy, imported
  on first use): LMI (50)-(51) for CHADC, the bounded real lemma for the baseline;
- :mod:`~cadc.inner.synthesis.linear` (cvxpy): LMI (50)-(51) for any system's linearisation.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from cadc.inner.synthesis.files import format_report, load_gains, save_gains
from cadc.inner.synthesis.gains import (
    PAPER_K,
    PAPER_L,
    ChadcGains,
    IntegralHinfGains,
    paper_gains,
)
from cadc.inner.synthesis.model import closed_loop_chadc, corrected_B3, integral_augmentation
from cadc.inner.synthesis.norms import hinf_norm

if TYPE_CHECKING:
    from cadc.inner.synthesis.baseline import synthesize_integral_hinf
    from cadc.inner.synthesis.linear import synthesize_linear_chadc
    from cadc.inner.synthesis.lmi import chadc_lmi, synthesize_chadc

__all__ = [
    "PAPER_K",
    "PAPER_L",
    "ChadcGains",
    "IntegralHinfGains",
    "chadc_lmi",
    "closed_loop_chadc",
    "corrected_B3",
    "format_report",
    "hinf_norm",
    "integral_augmentation",
    "load_gains",
    "paper_gains",
    "save_gains",
    "synthesize_chadc",
    "synthesize_integral_hinf",
    "synthesize_linear_chadc",
]

_LAZY = {
    "chadc_lmi": "cadc.inner.synthesis.lmi",
    "synthesize_chadc": "cadc.inner.synthesis.lmi",
    "synthesize_integral_hinf": "cadc.inner.synthesis.baseline",
    "synthesize_linear_chadc": "cadc.inner.synthesis.linear",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'cadc.inner.synthesis' has no attribute {name!r}")
