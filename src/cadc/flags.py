"""The per-step status bits of the closed loop (the ``flags`` column of the log), defined once.

:class:`StepFlag` is what Python code uses; the compiled twins read the plain ``int`` constants
below (numba freezes module-level integers into the kernels), which are derived from it.
"""

from __future__ import annotations

import enum


class StepFlag(enum.IntFlag):
    """Bits in the per-step ``flags`` column of the log."""

    NONE = 0
    MPC_FALLBACK = 1  # the MPC's last solve failed: flying the previous (or a hold) plan
    MEASUREMENT_REJECTED = 2  # non-finite measurement: feed-forward only, observer held
    SATURATED = 4  # a rotor hit 0 or omega_max: applied != commanded
    COMMAND_REJECTED = 8  # non-finite command: hover thrust applied
    REFERENCE_SINGULAR = 16  # the plan's flat map was singular: hold-hover reference used
    HOLD_PLAN = 32  # re-plans failed beyond the previous plan's horizon: hover-and-hold plan
    EASE_FAILED = 64  # the eased re-solve failed: flying the fallback chain's plan instead
    RECOVERY = 128  # the envelope law levels the vehicle first (tilt beyond its recovery bound)


FLAG_MPC_FALLBACK = int(StepFlag.MPC_FALLBACK)
FLAG_MEASUREMENT_REJECTED = int(StepFlag.MEASUREMENT_REJECTED)
FLAG_SATURATED = int(StepFlag.SATURATED)
FLAG_COMMAND_REJECTED = int(StepFlag.COMMAND_REJECTED)
FLAG_REFERENCE_SINGULAR = int(StepFlag.REFERENCE_SINGULAR)
FLAG_HOLD_PLAN = int(StepFlag.HOLD_PLAN)
FLAG_EASE_FAILED = int(StepFlag.EASE_FAILED)
FLAG_RECOVERY = int(StepFlag.RECOVERY)
