"""A gantry crane with a hoist, as a :class:`~cadc.flatsys.system.FlatSystem`.

Planar model (x along the rail, y up; the rail at y = 0). A trolley at ``x_c`` carries a rope of
length ``l`` with a point load at its end, swung by ``theta`` from the vertical (positive: the
load ahead of the trolley). The drives are acceleration-controlled (servo drives with inner speed
loops, the usual crane model): inputs ``u = [a_c, a_l]``, the trolley's acceleration and the
rope's length acceleration [m/s^2]. The disturbance is a horizontal force on the load (wind) per
unit load mass, ``w`` [m/s^2]. The load's equation along the swing direction,

    l theta'' + 2 l' theta' + a_c cos(theta) + g sin(theta) = w cos(theta),

with state ``x = [x_c, l, theta, x_c', l', theta']`` (the rope stays taut: its tension
``m sqrt(x_L''^2 + (y_L'' + g)^2) > 0``; the radial equation gives the tension, not motion).

Flat outputs: the load's position ``sigma = (x_L, y_L) = (x_c + l sin(theta), -l cos(theta))``.
The load is accelerated by the rope's tension alone (and gravity), so the rope points along
``(-x_L'', y_L'' + g)``:

    theta = atan2(-x_L'', y_L'' + g),   l = -y_L / cos(theta),   x_c = x_L - l sin(theta)
          = x_L - y_L x_L'' / (y_L'' + g),

and the inputs need the 4th derivatives (flat order 4), computed with jets
(:mod:`cadc.flatsys.jet`). The swing limit ``|theta| <= theta_max`` is, with a taut rope
(``y_L'' + g > 0``), exactly the pair of rows ``+-x_L'' - tan(theta_max) y_L'' <=
tan(theta_max) g``, linear in the load's acceleration as the quadrotor's tilt rows are (set 20).

The plant has a compiled twin, :func:`crane_dynamics_nb` (the optional
:class:`~cadc.flatsys.system.CompiledPlant` members ``compiled_dynamics`` and
``plant_parameters``), for the compiled engine of :func:`cadc.sim.flatsys.simulate_flat`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.errors import ConfigError
from cadc.flatsys.jet import Jet, atan2
from cadc.flatsys.system import FlatRow, LinearModel

XC, ROPE, THETA, DXC, DROPE, DTHETA = range(6)


@dataclass(frozen=True)
class CraneParams:
    """The crane and its limits [SI].

    Attributes
    ----------
    gravity : float — [m/s^2] g
    design_rope : float — [m] rope length the inner loop's linearisation is taken at
    max_swing_deg : float — [deg] |theta| the plan keeps
    min_rope : float — [m] the load stays at least this far below the rail (``y_L <= -min_rope``)
    tension_margin : float — [m/s^2] ``y_L'' >= -g + margin``: the rope stays taut
    max_lift_accel : float — [m/s^2] ``y_L'' <= max_lift_accel`` (hoist's acceleration)
    """

    gravity: float = 9.81
    design_rope: float = 2.75
    max_swing_deg: float = 8.0
    min_rope: float = 1.0
    tension_margin: float = 2.0
    max_lift_accel: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.max_swing_deg < 90.0:
            raise ConfigError(f"max_swing_deg must be in (0, 90), got {self.max_swing_deg}")
        for name in ("gravity", "design_rope", "min_rope", "tension_margin", "max_lift_accel"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")


#: index of the gravity in :attr:`GantryCrane.plant_parameters`
P_GRAVITY = 0


@twin
def crane_dynamics_nb(
    t: float, x: FloatArray, u: FloatArray, d: FloatArray, p: FloatArray, out: FloatArray
) -> None:
    """Twin of :meth:`GantryCrane.dynamics`: writes ``x'`` (6,) into ``out``.

    Parameters
    ----------
    t : float — [s] time (unused)
    x : (6,) ndarray — state
    u : (2,) ndarray — ``[a_c, a_l]`` [m/s^2]
    d : (1,) ndarray — wind ``[w]`` [m/s^2]
    p : (1,) ndarray — :attr:`GantryCrane.plant_parameters`, ``[g]`` [m/s^2]
    out : (6,) ndarray — ``x'``
    """
    rope, th, drope, dth = x[ROPE], x[THETA], x[DROPE], x[DTHETA]
    s, c = math.sin(th), math.cos(th)
    out[XC], out[ROPE], out[THETA] = x[DXC], drope, dth
    out[DXC], out[DROPE] = u[0], u[1]
    out[DTHETA] = (-u[0] * c - p[P_GRAVITY] * s - 2.0 * drope * dth + d[0] * c) / rope


class GantryCrane:
    """The crane of this module (:class:`~cadc.flatsys.system.FlatSystem`).

    Parameters
    ----------
    params : CraneParams, optional
    """

    output_names: tuple[str, ...] = ("x_load", "y_load")
    state_names: tuple[str, ...] = ("x_trolley", "rope", "swing", "dx_trolley", "drope", "dswing")
    input_names: tuple[str, ...] = ("a_trolley", "a_rope")
    disturbance_names: tuple[str, ...] = ("wind_accel",)
    flat_order: int = 4
    #: the plant's compiled twin (:class:`~cadc.flatsys.system.CompiledPlant`)
    compiled_dynamics = staticmethod(crane_dynamics_nb)

    def __init__(self, params: CraneParams | None = None) -> None:
        self.params = params or CraneParams()

    @property
    def plant_parameters(self) -> FloatArray:
        """(1,) ``[g]`` [m/s^2]: the parameter vector :func:`crane_dynamics_nb` reads."""
        return np.array([self.params.gravity])

    # ------------------------------------------------------------------ flat maps
    def flat_jets(self, sigma: FloatArray) -> tuple[Jet, Jet, Jet]:
        """The jets (order 2) of ``x_c``, ``l``, ``theta``.

        Parameters
        ----------
        sigma : (2, 5) or (2, 5, N) ndarray — load position and its derivatives up to the 4th
            [m .. m/s^4] (of ``N`` instants with a trailing axis)
        """
        s = np.asarray(sigma, dtype=float)
        xL, yL = Jet.from_derivatives(s[0]), Jet.from_derivatives(s[1])
        ax, ay = Jet(xL.shift().shift().c), Jet(yL.shift().shift().c)  # order 2
        vert = ay + self.params.gravity
        theta = atan2(-ax, vert)
        xL2, yL2 = xL.truncate(2), yL.truncate(2)
        rope = -yL2 * (ax * ax + vert * vert).sqrt() / vert  # -y_L / cos(theta)
        trolley = xL2 - yL2 * ax / vert  # x_L - l sin(theta)
        return trolley, rope, theta

    def flat_to_state_input(self, sigma: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Flat outputs -> state (6,) [m, m, rad, m/s, m/s, rad/s], input (2,) [m/s^2].

        With a trailing time axis, ``sigma`` (2, 5, N) gives (6, N) and (2, N).

        Parameters
        ----------
        sigma : (2, 5) ndarray — load position and its derivatives up to the 4th [m .. m/s^4]
        """
        xc, rope, theta = self.flat_jets(sigma)
        dxc, drope, dth = xc.derivatives(), rope.derivatives(), theta.derivatives()
        x = np.array([dxc[0], drope[0], dth[0], dxc[1], drope[1], dth[1]])
        return x, np.array([dxc[2], drope[2]])

    def state_to_flat(self, x: FloatArray) -> FloatArray:
        """(2, 2) load position and velocity [m, m/s] of a state ((2, 2, N) of ``N`` states).

        Parameters
        ----------
        x : (6,) or (6, N) ndarray — state
        """
        xc, rope, th, dxc, drope, dth = np.asarray(x, dtype=float)
        s, c = (math.sin(th), math.cos(th)) if np.ndim(th) == 0 else (np.sin(th), np.cos(th))
        return np.array(
            [
                [xc + rope * s, dxc + drope * s + rope * c * dth],
                [-rope * c, -drope * c + rope * s * dth],
            ]
        )

    def outputs(self, x: FloatArray) -> FloatArray:
        """(2,) load position [m] of a state ((2, N) of ``N`` states).

        Parameters
        ----------
        x : (6,) or (6, N) ndarray — state
        """
        return self.state_to_flat(x)[:, 0]

    # ------------------------------------------------------------------ constraints
    def constraint_rows(self) -> tuple[FlatRow, ...]:
        """Swing (exact with a taut rope), taut rope, hoist acceleration, shortest rope."""
        p = self.params
        t, g = math.tan(math.radians(p.max_swing_deg)), p.gravity
        return (
            FlatRow(2, (1.0, -t), t * g, "swing+"),
            FlatRow(2, (-1.0, -t), t * g, "swing-"),
            FlatRow(2, (0.0, -1.0), g - p.tension_margin, "taut rope"),
            FlatRow(2, (0.0, 1.0), p.max_lift_accel, "hoist"),
            FlatRow(0, (0.0, 1.0), -p.min_rope, "shortest rope"),
        )

    def swing_of(self, sigma: FloatArray) -> float:
        """[rad] the swing angle ``atan2(-x_L'', y_L'' + g)`` a plan gives.

        Parameters
        ----------
        sigma : (2, >= 3) ndarray — load position and derivatives
        """
        return math.atan2(-sigma[0, 2], sigma[1, 2] + self.params.gravity)

    # ------------------------------------------------------------------ inner loop, plant
    def linearisation(self) -> LinearModel:
        """At rest with rope ``design_rope``: ``theta'' = (-a_c - g theta + w) / l0``; tracked
        outputs the load's position to first order, ``(x_c + l0 theta, -l)``. The wind enters
        the swing row only, outside the range of ``B``: it is mismatched."""
        g, l0 = self.params.gravity, self.params.design_rope
        A = np.zeros((6, 6))
        A[XC, DXC] = A[ROPE, DROPE] = A[THETA, DTHETA] = 1.0
        A[DTHETA, THETA] = -g / l0
        B = np.zeros((6, 2))
        B[DXC, 0], B[DROPE, 1], B[DTHETA, 0] = 1.0, 1.0, -1.0 / l0
        Bd = np.zeros((6, 1))
        Bd[DTHETA, 0] = 1.0 / l0
        C = np.zeros((2, 6))
        C[0, XC], C[0, THETA], C[1, ROPE] = 1.0, l0, -1.0
        return LinearModel(A, B, Bd, C)

    def dynamics(self, t: float, x: FloatArray, u: FloatArray, d: FloatArray) -> FloatArray:
        """``x'`` (6,) of the crane.

        Parameters
        ----------
        t : float — [s] time (unused: the plant is time-invariant)
        x : (6,) ndarray — state
        u : (2,) ndarray — ``[a_c, a_l]`` [m/s^2]
        d : (1,) ndarray — wind ``[w]`` [m/s^2]
        """
        _, rope, th, dxc, drope, dth = x
        s, c = math.sin(th), math.cos(th)
        ddth = (-u[0] * c - self.params.gravity * s - 2.0 * drope * dth + d[0] * c) / rope
        return np.array([dxc, drope, dth, u[0], u[1], ddth])
