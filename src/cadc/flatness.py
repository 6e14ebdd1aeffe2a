"""Public alias of :mod:`cadc.flat.flatness` (docs/reference/api.md:
``cadc.flatness.flat_to_state_input``)."""

from cadc.flat.flatness import flat_to_state_input, measured_flat_state

__all__ = ["flat_to_state_input", "measured_flat_state"]
