"""cadc in other people's tools: python-control models (:mod:`cadc.interop.control`, extra
``cadc[control]``) and a RotorPy controller (:mod:`cadc.interop.rotorpy`, extra
``cadc[rotorpy]``). Each module imports its library on first use and says how to install it."""

from __future__ import annotations

import importlib
from types import ModuleType

from cadc.errors import SolverUnavailableError


def require(module: str, extra: str) -> ModuleType:
    """Import the optional library ``module``, or raise :class:`SolverUnavailableError` with the
    command that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise SolverUnavailableError(
            f"{module} is not installed ({exc}): pip install 'cadc[{extra}]'"
        ) from None
