"""Settings of the outer loop (``[mpc]``) and the inner loop (``[inner]``) of a scenario
(docs/reference/scenarios.md).

Frozen, validated; unknown keys are errors. The defaults are cadc's configuration; the
``paper-*`` scenarios pin the paper's values (docs/guide/paper.md).
"""

from __future__ import annotations

import itertools
import math
from typing import Literal

from pydantic import Field, PositiveFloat, field_validator, model_validator

from cadc._config import FrozenModel

PAPER_INTERIOR_KNOTS = (0.3, 0.6)
DEFAULT_INTERIOR_KNOTS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)


class MpcSettings(FrozenModel):
    """The flatness B-spline MPC of section 4."""

    horizon: PositiveFloat = Field(6.0, description="[s] prediction horizon T")
    replan_interval: PositiveFloat = Field(1.0, description="[s] sampling interval delta")
    degree: int = Field(7, ge=4, le=15, description="[-] B-spline degree mu (snap needs >= 4)")
    interior_knots: tuple[float, ...] = Field(
        DEFAULT_INTERIOR_KNOTS,
        description="[-] interior knots, fractions of the horizon in (0, 1), increasing",
    )
    terminal_weight: float = Field(1.0, ge=0.0, description="[-] Q in eq. (21), times identity")
    tracking_weight: PositiveFloat = Field(1.0, description="[-] R in eq. (21), times identity")
    acceleration_weight: float = Field(1.0, ge=0.0, description="[-] S in eq. (21), times identity")
    max_tilt_deg: float = Field(45.0, gt=0.0, lt=90.0, description="[deg] |phi|, |theta| bound")
    solver: str = Field("daqp", description="QP backend: daqp, qpoases, or a qpsolvers name")
    initial_condition: Literal["plan", "measured"] = Field(
        "plan",
        description='where a re-plan starts: "plan" continues the previous plan at the re-plan '
        'instant, "measured" starts from the measured state',
    )
    continuity: Literal[2, 4] = Field(
        4, description="derivatives matched at a re-plan: 2 (the paper's eq. 34) or 4"
    )
    constraint_form: Literal["continuous", "samples"] = Field(
        "continuous",
        description='"continuous": set (20) holds at every instant; "samples": at sample points '
        "only (the paper's form)",
    )
    samples: int = Field(
        40, ge=2, le=1000, description="[-] sample points (constraint_form=samples)"
    )
    hull_refinement: int = Field(
        4,
        ge=0,
        le=64,
        description="[-] knots inserted per span to tighten the convex hull, in the spans that "
        "overlap the first replan_interval (the part of each plan that is flown)",
    )
    hull_refinement_tail: int | None = Field(
        None,
        ge=0,
        le=64,
        description="[-] knots inserted per span in the later spans (default: hull_refinement)",
    )
    vertical_accel_margin: PositiveFloat = Field(
        0.5, description="[m/s^2] epsilon in z'' <= g - epsilon (thrust floor m epsilon)"
    )
    disturbance_rows: bool = Field(
        True,
        description="bound the thrust the vehicle must fly, the plan's acceleration minus the "
        "observer's force estimate, instead of the plan's alone (docs/guide/extra/envelope.md); "
        "False: the paper's rows (set 20 on the plan)",
    )
    feedback_margin_deg: float = Field(
        5.0,
        ge=0.0,
        lt=45.0,
        description="[deg] tilt kept for the inner loop's feedback: the rows bound the planned "
        "tilt at max_tilt_deg - feedback_margin_deg",
    )
    disturbance_step: PositiveFloat = Field(
        1.0,
        description="[m/s^2] the largest change of the rows' force estimate from one re-plan to "
        "the next (disturbance_rows)",
    )

    @field_validator("interior_knots")
    @classmethod
    def _knots_increasing(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not (0.0 < k < 1.0) for k in v):
            raise ValueError("interior knots must lie strictly inside (0, 1)")
        if any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError("interior knots must be strictly increasing")
        return v

    @field_validator("solver")
    @classmethod
    def _solver_name(cls, v: str) -> str:
        if not v or not v.replace("_", "").replace("-", "").isalnum():
            raise ValueError("expected a solver name such as 'daqp', 'qpoases' or 'osqp'")
        return v.lower()

    @model_validator(mode="after")
    def _consistent(self) -> MpcSettings:
        if self.replan_interval > self.horizon:
            raise ValueError(
                f"replan_interval ({self.replan_interval} s) must not exceed the horizon "
                f"({self.horizon} s): the plan would run out before the next re-plan"
            )
        if self.continuity >= self.degree:
            raise ValueError(
                f"continuity {self.continuity} needs a B-spline degree above it, got {self.degree}"
            )
        # so degree + 1 + len(interior_knots) control points always exceed the continuity + 1
        # that the initial condition fixes: something is left to optimise
        return self

    @property
    def n_control_points(self) -> int:
        """Control points per flat output: degree + 1 + number of interior knots."""
        return self.degree + 1 + len(self.interior_knots)

    @property
    def tan_tilt(self) -> float:
        return math.tan(math.radians(self.max_tilt_deg))

    @property
    def plan_tan_tilt(self) -> float:
        """tan of the planned tilt bound, ``max_tilt_deg - feedback_margin_deg``."""
        return math.tan(math.radians(self.max_tilt_deg - self.feedback_margin_deg))


def hover_feasibility_problem(settings: MpcSettings, mass: float, gravity: float,
                              max_thrust: float) -> str | None:  # fmt: skip
    """Why set (20) with the thrust bounds of docs/guide/paper.md, erratum 4 excludes hover, or
    None when it does not.

    The thrust ceiling ``z'' >= g - u_max / (m sqrt(1 + 2 tan^2 alpha))`` admits ``z'' = 0`` only
    when ``u_max >= sqrt(1 + 2 tan^2 alpha) m g``; the floor ``z'' <= g - eps`` needs ``eps < g``.
    """
    factor = math.sqrt(1.0 + 2.0 * settings.tan_tilt**2)
    need = factor * mass * gravity
    if max_thrust < need:
        return (
            f"the vehicle cannot hold hover inside the MPC's constraints: with max_tilt_deg = "
            f"{settings.max_tilt_deg:g} the thrust bound of set (20) needs "
            f"4 rho w_max^2 >= {factor:.3f} m g = {need:.2f} N, got {max_thrust:.2f} N; lower "
            "mpc.max_tilt_deg or vehicle.mass, or raise vehicle.max_rotor_speed"
        )
    if settings.vertical_accel_margin >= gravity:
        return (
            f"mpc.vertical_accel_margin ({settings.vertical_accel_margin:g} m/s^2) must be below "
            f"g = {gravity:g} m/s^2: z'' <= g - margin would forbid hover"
        )
    return None


Vector3 = tuple[PositiveFloat, PositiveFloat, PositiveFloat]


class Se3Settings(FrozenModel):
    """Gains of the geometric SE(3) tracking controller (Lee, Leok & McClamroch 2010), per axis.

    Normalised as RotorPy's ``SE3Control``: the desired force is ``m (-kp e_x - kv e_v + ...)``
    and the torque ``J (-kR e_R - kOmega e_Omega) + ...``, so the gains are the squared natural
    frequencies and the damping rates of the error dynamics and carry over between vehicles.

    The defaults are RotorPy's gains (its Hummingbird has cadc's 0.5 kg) tuned for cadc's
    vehicle: the position loop at 1.5 times RotorPy's bandwidth (kp x 2.25, kv x 1.5, the same
    damping), roll and pitch as RotorPy's, yaw at half its bandwidth (kR x 0.25, kOmega x 0.5),
    chosen by ``docs/scripts/se3_gains.py`` and two 40-flight campaigns
    (docs/guide/extra/se3.md). Their gain budget read from the linearisation at hover is 462
    (:func:`cadc.inner.se3.se3_hover_gain`).
    """

    kp: Vector3 = Field(
        (14.625, 14.625, 33.75), description="[1/s^2] position gain per unit mass (x, y, z; NED)"
    )
    kv: Vector3 = Field(
        (6.0, 6.0, 13.5), description="[1/s] velocity gain per unit mass (x, y, z; NED)"
    )
    kR: Vector3 = Field(
        (310.0, 310.0, 77.5), description="[1/s^2] attitude gain per unit inertia (body FRD)"
    )
    kOmega: Vector3 = Field(
        (57.0, 57.0, 28.5), description="[1/s] body-rate gain per unit inertia (body FRD)"
    )


class InnerSettings(FrozenModel):
    """The inner loop of section 5, the integral H-infinity baseline, or the SE(3) controller."""

    controller: Literal["chadc", "hinf-integral", "se3"] = Field(
        "chadc",
        description="the inner loop: CHADC, the integral H-infinity baseline or the geometric "
        "SE(3) controller",
    )
    gains: str = Field(
        "cadc",
        description='"cadc" (cadc\'s tuned designs, shipped), "paper" (the printed gains; the '
        'baseline at their gain budget), "synthesize" or a gains TOML path',
    )
    gamma: PositiveFloat = Field(0.8, description="[-] H-infinity level gamma of Theorem 5.1")
    lam: PositiveFloat = Field(2.0, description="[-] lambda of Theorem 5.1")
    integral_weight: PositiveFloat = Field(
        0.3, description="[-] w on the error integrals in z of the baseline"
    )
    baseline_max_gain: PositiveFloat | None = Field(
        None,
        description="[SI] hinf-integral only: bound on the largest gain entry of the synthesised "
        "baseline; default: the largest entry of the CHADC gains of the same gains setting",
    )
    observer_enabled: bool = Field(
        True, description="CHADC only: False turns the disturbance observer off (ablation)"
    )
    scheme: Literal["envelope", "linear"] = Field(
        "envelope",
        description='"envelope": the law\'s feedback and compensation mapped through the exact '
        "flatness inverse, exact observer velocity rows, attitude-first rotor allocation and a "
        "recovery mode (docs/guide/extra/envelope.md); "
        '"linear": the paper\'s hover-linearised law (44) with plain rotor clipping (the paper-* '
        "scenarios pin it)",
    )
    max_tilt_deg: float = Field(
        70.0,
        gt=0.0,
        lt=90.0,
        description="[deg] envelope scheme: the largest tilt the inner loop may ask for, past "
        "the plan's bound so that the feedback can hold the plan in a gust; below "
        "recovery_tilt_deg",
    )
    recovery_tilt_deg: float = Field(
        75.0,
        gt=0.0,
        lt=90.0,
        description="[deg] envelope scheme: beyond this measured tilt the vehicle is levelled "
        "first (flag RECOVERY)",
    )
    thrust_floor: PositiveFloat = Field(
        0.25,
        description="[m/s^2] envelope scheme: the smallest upward specific force the law asks "
        "for (no free fall, no inverted flight); below the MPC's vertical_accel_margin, so "
        "that every plan is flown as planned",
    )
    se3: Se3Settings = Field(
        default_factory=Se3Settings, description="se3 only: the gains of the SE(3) controller"
    )

    @field_validator("gains")
    @classmethod
    def _gains_nonempty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError('expected "cadc", "paper", "synthesize" or the path of a gains file')
        return v

    @model_validator(mode="after")
    def _tilts_ordered(self) -> InnerSettings:
        if self.max_tilt_deg >= self.recovery_tilt_deg:
            raise ValueError(
                f"max_tilt_deg ({self.max_tilt_deg:g} deg) must be below recovery_tilt_deg "
                f"({self.recovery_tilt_deg:g} deg): the law would ask for a tilt that the "
                "recovery mode levels"
            )
        return self
