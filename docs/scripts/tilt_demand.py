"""What the wind asks of the tilt bound, and what a lighter vehicle's rotors can give.

1. ``robustness-square``, every ``--every``-th flight: the share of steps in which the roll or
   the pitch is beyond the 45° bound of set (20), three ways, per controller and turbulence:

   - flown: the vehicle's roll and pitch (the metric ``tilt_within_bound_fraction`` counts the
     steps inside);
   - needed to fly the plan against the disturbance that acted: the thrust direction
     ``u = R e3 ~ g e3 + d - a_ref`` (NED; ``d`` the true lumped disturbance of the log,
     ``a_ref`` the plan's acceleration), its roll and pitch at the flown yaw (ZYX angles:
     rotated by ``-psi``, ``phi = asin(-u_y)``, ``theta = atan2(u_x, u_z)``);
   - needed against the wind's drag alone: ``u ~ m g e3 + F``, ``F`` the drag of the plant's
     model (parasitic and rotor drag) at the plan's velocity less the wind the vehicle met, on a
     level vehicle with its rotors at hover speed (an underestimate: a tilted vehicle's rotors
     spin faster, and their drag grows with them).

2. ``paper-square``'s reversed steps at 20 s (force (-1, -1, -1) N, torque (-0.1, 0.1, -0.1)
   N m): the least rotor thrust that holds the plan's hover against them (a static balance:
   the inertia does not enter), for the plant's mass 0.7-1.3 times the model's. Below zero, no
   controller can hold the plan.

    python docs/scripts/tilt_demand.py --every 10
"""

from __future__ import annotations

import argparse
import collections
import math
from typing import Any

import numpy as np

from cadc.campaign import load_campaign
from cadc.flat.flatness import attitude_for_acceleration
from cadc.models.actuators import rotor_speeds_squared
from cadc.models.drag import drag_wrench, rotor_positions
from cadc.scenario import load_scenario
from cadc.sim import simulate

BOUND_DEG = 45.0


def roll_pitch(u: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[deg] the ZYX roll and pitch whose body axis ``R e3`` is along ``u`` (n, 3), at yaw
    ``psi`` (n,) [rad]: eqs. (17a)-(17b) over whole arrays, checked against cadc's own
    :func:`~cadc.flat.flatness.attitude_for_acceleration` in :func:`_check`."""
    u = u / np.linalg.norm(u, axis=1)[:, None]
    c, s = np.cos(psi), np.sin(psi)
    ux, uy = c * u[:, 0] + s * u[:, 1], -s * u[:, 0] + c * u[:, 1]
    return np.degrees(np.arcsin(np.clip(-uy, -1.0, 1.0))), np.degrees(np.arctan2(ux, u[:, 2]))


def _check(u: np.ndarray, psi: np.ndarray, va: np.ndarray, f: np.ndarray, sc: Any) -> None:
    """The vectorised maps against cadc's per-step functions on a few rows: the attitude
    (``attitude_for_acceleration``, untrimmed, in the yaw frame) and, on a level vehicle with
    its rotors at hover speed, the drag (``drag_wrench``)."""
    g, m = sc.vehicle.gravity, sc.plant.mass or sc.vehicle.mass
    kf = sc.plant.thrust_coefficient or sc.vehicle.thrust_coefficient
    phi, theta = roll_pitch(u[:5], psi[:5])
    hover = np.full(4, np.sqrt(m * g / (4.0 * kf)))
    d = sc.plant.drag
    for i in range(5):
        c, s_ = np.cos(psi[i]), np.sin(psi[i])
        a = -u[i] / np.linalg.norm(u[i]) * g  # a specific force along -u, yaw frame below
        a_yaw = np.array([c * a[0] + s_ * a[1], -s_ * a[0] + c * a[1], a[2] + g])
        want = attitude_for_acceleration(a_yaw, g, math.inf, -math.inf)
        assert np.allclose(np.radians([phi[i], theta[i]]), want[:2], atol=1e-9)
        w = drag_wrench(va[i], np.zeros(3), hover, np.array(d.parasitic), np.array(d.rotor),
                        rotor_positions(sc.vehicle.arm_length))  # fmt: skip
        assert np.allclose(w[:3], f[i], rtol=1e-9, atol=1e-12)


def outside(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    return (np.abs(phi) > BOUND_DEG) | (np.abs(theta) > BOUND_DEG)


def wind_demand(every: int, controllers: list[str]) -> None:
    plan = load_campaign("robustness-square")
    acc: dict[tuple[str, str], np.ndarray] = collections.defaultdict(lambda: np.zeros(4))
    for k in range(0, plan.flights, every):
        draw = plan.draw(k)
        sc = plan.scenario(draw)
        turbulence = next(v for v in draw.draws if isinstance(v, str))
        g, m = sc.vehicle.gravity, sc.plant.mass or sc.vehicle.mass
        kf = sc.plant.thrust_coefficient or sc.vehicle.thrust_coefficient
        for c in controllers:
            r = simulate(sc.with_controller(c))
            n = int(np.isfinite(r.x[:, 0]).sum())
            psi = r.x[:n, 8]
            u = np.array([0.0, 0.0, g]) + r.d_true[:n, :3] - r.ref_accel[:n]
            ok = np.isfinite(u).all(axis=1) & np.isfinite(psi)
            flown = outside(np.degrees(r.x[:n, 6][ok]), np.degrees(r.x[:n, 7][ok]))
            need = outside(*roll_pitch(u[ok], psi[ok]))
            va = (r.x_ref[:n, 3:6] - r.wind[:n])[ok]
            drag = sc.plant.drag
            f = -np.linalg.norm(va, axis=1)[:, None] * np.array(drag.parasitic) * va
            f -= 4.0 * np.sqrt(m * g / (4.0 * kf)) * np.array(drag.rotor) * va
            if k == 0:
                _check(u[ok], psi[ok], va, f, sc)
            wind = outside(*roll_pitch(m * np.array([0.0, 0.0, g]) + f, psi[ok]))
            acc[(c, turbulence)] += [ok.sum(), flown.sum(), need.sum(), wind.sum()]
    print(f"robustness-square, every {every}th flight: steps with roll or pitch beyond 45 deg")
    print(f"{'controller':10s} {'turbulence':10s} {'steps':>9s} {'flown':>8s} {'plan':>8s} "
          f"{'wind':>8s}")  # fmt: skip
    for c in controllers:
        for t in ("light", "moderate", "severe", "all"):
            rows = [v for (cc, tt), v in acc.items() if cc == c and t in (tt, "all")]
            n, fl, nd, wd = np.sum(rows, axis=0)
            print(f"{c:10s} {t:10s} {int(n):9d} {100 * fl / n:7.2f}% {100 * nd / n:7.2f}% "
                  f"{100 * wd / n:7.2f}%")  # fmt: skip


def authority() -> None:
    sc = load_scenario("paper-square")
    v = sc.vehicle
    print("paper-square after 20 s: the least rotor thrust that holds the plan's hover")
    for scale in (0.7, 0.85, 1.0, 1.3):
        p = v.model_copy(update={"mass": v.mass * scale})
        # NED: the body force -1 N along z lifts; the torque step (-0.1, 0.1, -0.1) N m
        wrench = np.array([p.mass * p.gravity - 1.0, -0.1, 0.1, -0.1])
        least = float(rotor_speeds_squared(wrench, p).min() * p.thrust_coefficient)
        print(f"  mass x {scale:4.2f} ({p.mass:.3f} kg): thrust {wrench[0]:.2f} N, "
              f"least rotor {least:+.3f} N")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=10, help="fly every N-th of the 1000 flights")
    ap.add_argument("--controllers", nargs="+", default=["chadc", "se3"])
    args = ap.parse_args()
    wind_demand(args.every, args.controllers)
    authority()


if __name__ == "__main__":
    main()
