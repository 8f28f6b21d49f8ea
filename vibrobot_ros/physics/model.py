"""
Geometry and parameter vector of the 3-DOF platform model.

Body frame ``base_link`` (Fig. 4): origin at the centre of mass (the centroid
of the equilateral base), x forward, z up.  Legs A, B, C and motors D, E, F
lie on the rays at phi = 60, 180 and -60 deg (Eq. 6): legs at the vertices,
2H/3 from the centre; motors at 2aH (a = d2/H).  Motor i spins its eccentric
mass in the vertical plane spanned by z and the tangent t_i = (-sin phi_i,
cos phi_i); its axis is the ray direction (cos phi_i, sin phi_i).

The kernels take every constant from one float64 vector built here, indexed
by the module-level constants below.
"""

import math

import numpy as np

__all__ = [
    'LEG_NAMES', 'MOTOR_NAMES', 'PHI', 'build_parameter_vector', 'leg_positions',
    'motor_positions',
]

LEG_NAMES = ('A', 'B', 'C')
MOTOR_NAMES = ('D', 'E', 'F')
PHI = np.radians([60.0, 180.0, -60.0])  # ray angles of legs/motors, Eq. 6

# indices into the parameter vector
I_m, I_r, I_g, I_M, I_mu, I_ho = 0, 1, 2, 3, 4, 5
I_MH, I_IROT, I_J, I_R, I_KT, I_C, I_B = 6, 7, 8, 9, 10, 11, 12
I_LEG = 13      # legs: x, y for A, B, C (6 values)
I_MOT = 19      # motor positions: x, y for D, E, F
I_TAN = 25      # tangents t_i = (-sin phi, cos phi)
I_AX = 31       # axes (cos phi, sin phi)
I_GINV = 37     # inverse of the 3x3 normal-force matrix, row major
I_RM = 46       # motor radius 2aH
I_LSCALE = 47   # length scale for twists: leg radius 2H/3
I_LEGS = 48     # legs in units of the leg radius: X (3) then Y (3)
N_PARAM = 54


def leg_positions(platform):
    """Positions (3, 2) of legs A, B, C in base_link [m]."""
    rho = platform.leg_radius
    return np.column_stack([rho * np.cos(PHI), rho * np.sin(PHI)])


def motor_positions(platform):
    """Positions (3, 2) of motors D, E, F in base_link [m]."""
    rho = platform.motor_radius
    return np.column_stack([rho * np.cos(PHI), rho * np.sin(PHI)])


def build_parameter_vector(params):
    """Pack :class:`~vibrobot_ros.params.Params` into the kernels' float64 vector."""
    p, mo = params.platform, params.motor
    P = np.zeros(N_PARAM)
    P[I_m], P[I_r], P[I_g], P[I_M], P[I_mu], P[I_ho] = p.m, p.r, p.g, p.M, p.mu, p.h_o
    P[I_MH] = p.horizontal_inertia
    P[I_IROT] = p.rotational_inertia
    P[I_J], P[I_R], P[I_KT], P[I_C], P[I_B] = mo.J, mo.R, mo.k_T, mo.c, mo.b
    legs = leg_positions(p)
    P[I_LEG:I_LEG + 6] = legs.ravel()
    P[I_MOT:I_MOT + 6] = motor_positions(p).ravel()
    P[I_TAN:I_TAN + 6] = np.column_stack([-np.sin(PHI), np.cos(PHI)]).ravel()
    P[I_AX:I_AX + 6] = np.column_stack([np.cos(PHI), np.sin(PHI)]).ravel()
    # Normal forces N solve G N = rhs: vertical force balance and the moments
    # about the x and y axes through the ground point below the CM.
    G = np.vstack([np.ones(3), legs[:, 1], legs[:, 0]])
    P[I_GINV:I_GINV + 9] = np.linalg.inv(G).ravel()
    P[I_RM] = p.motor_radius
    P[I_LSCALE] = p.leg_radius
    P[I_LEGS:I_LEGS + 3] = legs[:, 0] / p.leg_radius
    P[I_LEGS + 3:I_LEGS + 6] = legs[:, 1] / p.leg_radius
    if not math.isfinite(P.sum()):
        raise ValueError('parameters give a non-finite model')
    return P
