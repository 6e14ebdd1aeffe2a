"""Named indices into the state, input, flat-output and disturbance vectors
(docs/guide/conventions.md).

State (eq. 6): ``x = [x, y, z, vx, vy, vz, phi, theta, psi, phi_dot, theta_dot, psi_dot]`` (12,),
SI units, NED (z down). Input: ``u = [thrust, u_phi, u_theta, u_psi]`` [N, rad/s^2].
Lumped disturbance: ``d = [d_x, d_y, d_z, d_phi, d_theta, d_psi]`` [m/s^2, rad/s^2].
"""

from __future__ import annotations

X, Y, Z, VX, VY, VZ, PHI, THETA, PSI, DPHI, DTHETA, DPSI = range(12)
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATE = slice(9, 12)
N_STATE = 12

THRUST, U_PHI, U_THETA, U_PSI = range(4)
N_INPUT = 4

DX, DY, DZ, DPHI_D, DTHETA_D, DPSI_D = range(6)
N_DIST = 6

FLAT_X, FLAT_Y, FLAT_Z, FLAT_PSI = range(4)
N_FLAT = 4
N_FLAT_DERIV = 5  # derivatives 0..4 (position .. snap)

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "dphi", "dtheta", "dpsi")
INPUT_NAMES = ("thrust", "u_phi", "u_theta", "u_psi")
DIST_NAMES = ("d_x", "d_y", "d_z", "d_phi", "d_theta", "d_psi")
