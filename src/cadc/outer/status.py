"""What one re-plan of :class:`cadc.outer.mpc.FlatnessMPC` returns and what the MPC counts:
its status, its result (the plan to fly and the fallback that gave it), the running counts."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import NamedTuple

from cadc.flags import FLAG_EASE_FAILED, FLAG_HOLD_PLAN, FLAG_MPC_FALLBACK
from cadc.flat.plan import Plan

__all__ = ["SOLVED_STATUSES", "MpcResult", "MpcStats", "MpcStatus"]


class MpcStatus(enum.Enum):
    OPTIMAL = "optimal"
    INFEASIBLE_START = "infeasible_start"  # the initial condition alone violates a constraint
    INVALID_INPUT = "invalid_input"  # a non-finite initial condition (a bad measurement)
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"
    FORCED_FAILURE = "forced_failure"  # injected by [faults] qp_failure_probability
    # a new plan, with the rows on the fixed control points relaxed by the least slack (the
    # plain QP was infeasible); not a failure (docs/recursive-feasibility.md)
    RELAXED = "relaxed"
    # the relaxed re-plan left set (20) (or found no plan) and the eased re-solve failed too:
    # a failure; the fallback chain flies the previous plan, then a hold plan
    EASE_FAILED = "ease_failed"


#: statuses that give a new plan
SOLVED_STATUSES = (MpcStatus.OPTIMAL, MpcStatus.RELAXED)


class MpcResult(NamedTuple):
    """Outcome of one re-plan: the plan to fly now, and what happened (immutable)."""

    plan: Plan
    status: MpcStatus
    fallback: bool  # True when ``plan`` is the previous (or a hold) plan, not a new solution
    solve_time_s: float
    iterations: int = 0
    detail: str = ""
    hold: bool = False  # ``plan`` is a hover-and-hold plan (no previous plan covers the interval)
    start_violation: float = 0.0  # [m/s^2] how far outside set (20) the start was (projected)
    slack: float = 0.0  # [m/s^2] relaxation of the rows on the fixed control points (RELAXED)
    eased: bool = False  # RELAXED from an eased start: its jerk and snap scaled toward rest

    @property
    def step_flags(self) -> int:
        """The :class:`cadc.flags.StepFlag` bits of the steps flown on this result's plan."""
        flags = (FLAG_MPC_FALLBACK if self.fallback else 0) | (FLAG_HOLD_PLAN if self.hold else 0)
        return flags | (FLAG_EASE_FAILED if self.status is MpcStatus.EASE_FAILED else 0)


@dataclass
class MpcStats:
    solves: int = 0
    failures: int = 0
    relaxed: int = 0  # re-plans solved with relaxed rows on the fixed control points
    fallbacks_previous: int = 0  # failed re-plans that kept flying the previous plan
    fallbacks_hold: int = 0  # failed re-plans that flew a hover-and-hold plan
    start_violation_max: float = 0.0  # [m/s^2] largest start outside set (20), projected
    slack_max: float = 0.0  # [m/s^2] largest relaxation of a RELAXED re-plan
    eased: int = 0  # RELAXED re-plans flown from an eased start (jerk and snap scaled down)
    ease_failed: int = 0  # failed re-plans whose eased re-solve failed (EASE_FAILED)
    relaxations: list[tuple[float, str]] = field(default_factory=list)  # (t, detail)
    solve_times_s: list[float] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (t, status, detail)
