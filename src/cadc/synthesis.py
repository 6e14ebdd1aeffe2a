"""Public alias of :mod:`cadc.inner.synthesis` (docs/reference/api.md:
``cadc.synthesis.synthesize_chadc``).

The LMI solvers (cvxpy) are imported on first use of ``synthesize_chadc``,
``synthesize_integral_hinf`` or ``chadc_lmi``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from cadc.inner import synthesis as _impl

if TYPE_CHECKING:
    pass

__all__ = _impl.__all__


def __getattr__(name: str) -> Any:
    return getattr(_impl, name)
