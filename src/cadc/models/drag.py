"""Aerodynamic drag of the airframe and the rotors: the only way wind reaches the vehicle.

Everything is in body axes (forward-right-down). The airspeed is ``v_a = R^T (v - w)`` with v the
vehicle's and w the wind's NED velocity; at a hub r_i it is ``v_a,i = v_a + Omega x r_i``.

- Parasitic (airframe) drag, quadratic: ``F_p = -|v_a| diag(c) v_a``.
- Linear rotor drag at each hub (Faessler, Franchi and Scaramuzza, "Differential flatness of
  quadrotor dynamics subject to rotor drag for accurate tracking of high-speed trajectories",
  IEEE RA-L 3(2), 2018; in the per-rotor form of RotorPy): ``H_i = -omega_i diag(k) v_a,i`` with
  ``k = [k_d, k_d, k_z]`` — k_d the in-plane blade-flapping / induced drag, k_z the induced inflow
  (a thrust change with the axial airspeed) — and the moment ``r_i x H_i`` about the centre of
  mass.

Defaults for a 0.5 kg vehicle are RotorPy's AscTec Hummingbird set (``hummingbird_params.py``):
c = [5e-3, 5e-3, 1e-2] N/(m/s)^2, k_d = 1.19e-4, k_z = 2.32e-4 N/((m/s)(rad/s)).

Rotor positions follow cadc's mixing (after eq. 2, :attr:`cadc.QuadrotorParams.mixing`): rotor 1
behind, 2 right, 3 ahead, 4 left, each at the arm length l, in the rotor plane (z = 0).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cadc._numba import twin
from cadc._typing import FloatArray
from cadc.models.rotation import rotation_matrix, rotation_matrix_nb

__all__ = [
    "HUMMINGBIRD_PARASITIC",
    "HUMMINGBIRD_ROTOR",
    "DragModel",
    "airspeed_body",
    "airspeed_body_nb",
    "body_drag",
    "body_drag_nb",
    "drag_wrench",
    "drag_wrench_nb",
    "rotor_positions",
]

HUMMINGBIRD_PARASITIC = (5e-3, 5e-3, 1e-2)
"""[N/(m/s)^2] RotorPy's Hummingbird c_Dx, c_Dy, c_Dz (0.5 kg vehicle)."""
HUMMINGBIRD_ROTOR = (1.19e-4, 1.19e-4, 2.32e-4)
"""[N/((m/s)(rad/s))] RotorPy's Hummingbird k_d, k_d, k_z."""


def rotor_positions(arm_length: float) -> FloatArray:
    """Hub positions (4, 3) [m] in body axes, in the order of cadc's mixing matrix."""
    ell = float(arm_length)
    return np.array([[-ell, 0.0, 0.0], [0.0, ell, 0.0], [ell, 0.0, 0.0], [0.0, -ell, 0.0]])


def airspeed_body(R: FloatArray, velocity: FloatArray, wind: FloatArray) -> FloatArray:
    """``v_a = R^T (v - w)`` (3,) [m/s], body axes.

    Parameters
    ----------
    R : (3, 3) ndarray — rotation body -> NED (docs/guide/conventions.md)
    velocity : (3,) ndarray — vehicle velocity, NED [m/s]
    wind : (3,) ndarray — wind at the vehicle, NED [m/s]
    """
    return np.asarray(R, float).T @ (np.asarray(velocity, float) - np.asarray(wind, float))


@twin
def airspeed_body_nb(
    R: FloatArray, velocity: FloatArray, wind: FloatArray, out: FloatArray
) -> FloatArray:
    """Twin of :func:`airspeed_body`, into ``out`` (3,) (returned)."""
    for j in range(3):
        out[j] = 0.0
        for i in range(3):
            out[j] += R[i, j] * (velocity[i] - wind[i])
    return out


def drag_wrench(
    v_air: FloatArray,
    omega: FloatArray,
    rotor_speeds: FloatArray,
    parasitic: FloatArray,
    rotor: FloatArray,
    positions: FloatArray,
) -> FloatArray:
    """Drag force and moment on the vehicle, body axes.

    Parameters
    ----------
    v_air : (3,) ndarray — airspeed v_a at the centre of mass, body axes [m/s]
    omega : (3,) ndarray — body rates Omega [rad/s]
    rotor_speeds : (4,) ndarray — actual rotor speeds omega_i >= 0 [rad/s]
    parasitic : (3,) ndarray — c [N/(m/s)^2]
    rotor : (3,) ndarray — k = [k_d, k_d, k_z] [N/((m/s)(rad/s))]
    positions : (4, 3) ndarray — hub positions r_i [m] (:func:`rotor_positions`)

    Returns
    -------
    (6,) ndarray — [F (3) N, M (3) N m], body axes
    """
    va = np.asarray(v_air, dtype=float)
    om = np.asarray(omega, dtype=float)
    out = np.zeros(6)
    out[0:3] = -np.linalg.norm(va) * np.asarray(parasitic, float) * va
    k = np.asarray(rotor, dtype=float)
    for i in range(4):
        r = positions[i]
        v_hub = va + np.cross(om, r)
        H = -rotor_speeds[i] * k * v_hub
        out[0:3] += H
        out[3:6] += np.cross(r, H)
    return out


@twin
def drag_wrench_nb(
    v_air: FloatArray,
    omega: FloatArray,
    rotor_speeds: FloatArray,
    parasitic: FloatArray,
    rotor: FloatArray,
    positions: FloatArray,
    out: FloatArray,
) -> FloatArray:
    """Twin of :func:`drag_wrench`, into ``out`` (6,) (returned)."""
    speed = math.sqrt(v_air[0] ** 2 + v_air[1] ** 2 + v_air[2] ** 2)
    for j in range(3):
        out[j] = -speed * parasitic[j] * v_air[j]
        out[3 + j] = 0.0
    for i in range(4):
        rx, ry, rz = positions[i, 0], positions[i, 1], positions[i, 2]
        vx = v_air[0] + omega[1] * rz - omega[2] * ry
        vy = v_air[1] + omega[2] * rx - omega[0] * rz
        vz = v_air[2] + omega[0] * ry - omega[1] * rx
        hx = -rotor_speeds[i] * rotor[0] * vx
        hy = -rotor_speeds[i] * rotor[1] * vy
        hz = -rotor_speeds[i] * rotor[2] * vz
        out[0] += hx
        out[1] += hy
        out[2] += hz
        out[3] += ry * hz - rz * hy
        out[4] += rz * hx - rx * hz
        out[5] += rx * hy - ry * hx
    return out


class DragModel(NamedTuple):
    """The plant's drag coefficients (``[plant.drag]``) and hub positions, as arrays.

    parasitic : (3,) c [N/(m/s)^2]; rotor : (3,) [k_d, k_d, k_z] [N/((m/s)(rad/s))];
    positions : (4, 3) hub positions [m] (:func:`rotor_positions`)
    """

    parasitic: FloatArray
    rotor: FloatArray
    positions: FloatArray


def body_drag(
    s: FloatArray, wind: FloatArray, rotor_speeds: FloatArray, drag: DragModel
) -> FloatArray:
    """Drag force and moment (6,) [N, N m] in body axes on the rigid-body state ``s``.

    ``s`` = [p, v, eta, Omega] (12,); ``wind`` (3,) NED [m/s] at the vehicle; ``rotor_speeds``
    (4,) actual [rad/s]. The airspeed is ``R(eta)^T (v - w)`` (:func:`airspeed_body`).
    """
    va = airspeed_body(rotation_matrix(s[6:9]), s[3:6], wind)
    return drag_wrench(va, s[9:12], rotor_speeds, drag.parasitic, drag.rotor, drag.positions)


@twin
def body_drag_nb(
    s, wind, rotor_speeds, parasitic, rotor, positions, out, R, va
):  # pragma: no cover
    """:func:`body_drag` into ``out`` (6,); ``R`` (3, 3) and ``va`` (3,) work arrays."""
    rotation_matrix_nb(s[6], s[7], s[8], R)
    airspeed_body_nb(R, s[3:6], wind, va)
    drag_wrench_nb(va, s[9:12], rotor_speeds, parasitic, rotor, positions, out)
