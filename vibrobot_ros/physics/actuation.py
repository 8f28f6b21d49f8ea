"""
Eccentric-mass actuation forces and moments (Eq. 6, with Eq. 40's acceleration terms).

For motor i at angle theta (measured from the downward vertical, signed by
the sense of rotation), speed omega = d theta/dt and acceleration alpha:

    tangential force  s_i = m r (omega^2 sin theta - alpha cos theta)     (Eq. 40)
    force on base     f_i = s_i t_i  (t_i = (-sin phi_i, cos phi_i))     (Eq. 6/40)
    vertical force    f_iz = -m g - m r (alpha sin theta + omega^2 cos theta)
    axis moment       n_i = -m g r sin theta  along (cos phi_i, sin phi_i)  (Eq. 6)

Signs follow Sec. 7.2: omega_D = -w, omega_F = +w translates along +x;
omega_D = +w, omega_E = -w translates at 120 deg; all three at +w rotate the
platform counterclockwise.  The planar wrench about the CM is
(sum f_i, sum 2aH s_i) because t_i is perpendicular to the ray of motor i.
"""

import math

from ._jit import jit
from .model import I_g, I_m, I_r, I_RM, I_TAN

__all__ = ['motor_loads', 'planar_wrench']


@jit
def motor_loads(P, theta, omega, alpha, s, fz, n):
    """Fill per-motor tangential force s, vertical force fz and axis moment n (Eq. 6/40)."""
    m, r, g = P[I_m], P[I_r], P[I_g]
    for i in range(3):
        st = math.sin(theta[i])
        ct = math.cos(theta[i])
        w2 = omega[i] * omega[i]
        s[i] = m * r * (w2 * st - alpha[i] * ct)
        fz[i] = -m * g - m * r * (alpha[i] * st + w2 * ct)
        n[i] = -m * g * r * st


@jit
def planar_wrench(P, s, W):
    """Planar wrench (Fx, Fy, Mz) in base_link of the tangential forces ``s``."""
    W[0] = 0.0
    W[1] = 0.0
    W[2] = 0.0
    for i in range(3):
        W[0] += s[i] * P[I_TAN + 2 * i]
        W[1] += s[i] * P[I_TAN + 2 * i + 1]
        W[2] += s[i] * P[I_RM]
