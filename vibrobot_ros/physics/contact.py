"""
Normal forces at legs A, B, C from the rigid-body balance (Sec. 5.3, replacing Eq. 29-31).

The legs carry the weight M g of the base, the weights m g of the eccentric
masses and their vertical forces; the tangential motor forces act at the
height h_o of the motor axes (Fig. 4), the axis moments n_i of Eq. 6 act on
the base.  The base is taken to move in its plane only: its own centre of
mass is taken at ground level (the paper gives no height), so friction and
the base's inertia add no tipping moment and the normal forces follow from
the motor state alone.  Three equations, three unknowns:

    N_A + N_B + N_C                 = M g - sum f_iz
    sum y_j N_j  + sum (y_i f_iz - h_o f_iy + n_ix) = 0     (moment about x)
    -sum x_j N_j + sum (h_o f_ix - x_i f_iz + n_iy) = 0     (moment about y)

A leg whose normal force reaches zero lifts off: that is the tipping (one or
two legs) or hopping (all three) of Sec. 5.3; the simulation stops there.
"""

from ._jit import jit
from .model import I_AX, I_g, I_GINV, I_ho, I_M, I_MOT, I_TAN

__all__ = ['normal_forces']


@jit
def normal_forces(P, s, fz, n, N):
    """Fill N (3) with the normal forces of legs A, B, C [N] for motor loads s, fz, n."""
    h = P[I_ho]
    r0 = P[I_M] * P[I_g]
    r1 = 0.0
    r2 = 0.0
    for i in range(3):
        fx = s[i] * P[I_TAN + 2 * i]
        fy = s[i] * P[I_TAN + 2 * i + 1]
        xi = P[I_MOT + 2 * i]
        yi = P[I_MOT + 2 * i + 1]
        nx = n[i] * P[I_AX + 2 * i]
        ny = n[i] * P[I_AX + 2 * i + 1]
        r0 -= fz[i]
        r1 -= yi * fz[i] - h * fy + nx
        r2 += h * fx - xi * fz[i] + ny
    for j in range(3):
        N[j] = (P[I_GINV + 3 * j] * r0 + P[I_GINV + 3 * j + 1] * r1
                + P[I_GINV + 3 * j + 2] * r2)
