"""
Exact Coulomb friction at the three legs: stick test, impending motion, slip direction.

Law (what resolves the statically indeterminate stuck platform, Sec. 4.2):
rigid-body Coulomb friction with the principle of maximum dissipation, i.e.
the complementarity formulation of Moreau.  Static and kinetic coefficients
are equal (mu).  Leg j carries the normal force N_j and can transmit any
friction force inside the disk |f_j| <= c_j = mu N_j.

* A platform at rest stays at rest iff the planar load W = (Fx, Fy, Mz) of
  the motors lies in the limit set L = {sum_j J_j^T f_j : |f_j| <= c_j}, where
  J_j maps a twist u = (vx, vy, wz) to the velocity of leg j.  We compute the
  gauge phi(W) = min{s : W in s L}; the platform sticks while phi <= 1.
  Its support function is the friction power h(u) = sum_j c_j |J_j u|, so
  phi(W) = max_u (W . u) / h(u) = 1 / min{h(u) : W . u = 1}: a convex problem
  whose minimiser is the twist of impending motion (max dissipation).
  h has kinks where one leg is at rest: the minimiser is either a pivot about
  leg A, B or C (checked in closed form) or a smooth point where all three
  legs slide (found by Newton's method on the plane W . u = 1).
* A sliding leg feels f_j = -c_j v_j / |v_j|; a leg at rest while the others
  move is a pivot; if the pivot cannot hold, it slips in the direction that
  makes its acceleration parallel to its own friction (``slip_direction``).

This reaches the five motion states of Sec. 7.1: stuck, sliding, pivot about
A, B or C.  There is no smoothing: friction is set-valued at zero velocity.

All kernels work in scaled twist coordinates (vx, vy, L wz) and wrench
coordinates (Fx, Fy, Mz / L) with L the leg radius, for conditioning.
"""

import math

from ._jit import jit
from .model import I_LEGS, I_LSCALE

__all__ = ['GAUGE_WORK', 'KIND_NONE', 'KIND_SMOOTH', 'slip_direction', 'stick_gauge']

KIND_NONE = -2      # no load: phi = 0
KIND_SMOOTH = -1    # impending motion with all three legs sliding
# 0, 1, 2: impending pivot about leg A, B, C

_PIVOT_TOL = 1e-12
GAUGE_WORK = 48     # size of the workspace vector of stick_gauge (21 + 24 of _leave_kink)


@jit
def _friction_power(X, Y, c, u):
    """Friction power h(u) = sum c_j |J_j u| in scaled coordinates."""
    h = 0.0
    for j in range(3):
        vx = u[0] - u[2] * Y[j]
        vy = u[1] + u[2] * X[j]
        h += c[j] * math.sqrt(vx * vx + vy * vy)
    return h


@jit
def _grad_hess(X, Y, c, u, g, Hm):
    """Return h(u); fill its gradient g (3) and Hessian Hm (3, 3)."""
    h = 0.0
    for a in range(3):
        g[a] = 0.0
        for b in range(3):
            Hm[a, b] = 0.0
    for j in range(3):
        vx = u[0] - u[2] * Y[j]
        vy = u[1] + u[2] * X[j]
        sp = math.sqrt(vx * vx + vy * vy)
        h += c[j] * sp
        if sp <= 0.0 or c[j] <= 0.0:
            continue
        nx = vx / sp
        ny = vy / sp
        # J_j^T n and J_j^T n_perp with n_perp = (-ny, nx)
        t0 = -ny
        t1 = nx
        t2 = X[j] * nx + Y[j] * ny
        g[0] += c[j] * nx
        g[1] += c[j] * ny
        g[2] += c[j] * (X[j] * ny - Y[j] * nx)
        w = c[j] / sp
        Hm[0, 0] += w * t0 * t0
        Hm[0, 1] += w * t0 * t1
        Hm[0, 2] += w * t0 * t2
        Hm[1, 1] += w * t1 * t1
        Hm[1, 2] += w * t1 * t2
        Hm[2, 2] += w * t2 * t2
    Hm[1, 0] = Hm[0, 1]
    Hm[2, 0] = Hm[0, 2]
    Hm[2, 1] = Hm[1, 2]
    return h


@jit
def _pivot_candidate(X, Y, c, Ws, j, u_out, f_out):
    """
    Test impending pivot about leg j; return its gauge s, or -1 if it is not the optimum.

    Rotation about leg j is the twist e_j = (Y_j, -X_j, 1); the other legs
    move perpendicular to their radius from j, so their friction is at the
    limit in a known direction and s follows from the moment about leg j.
    The pivot is the optimum iff the force left for leg j fits its disk.
    """
    hj = 0.0
    for k in range(3):
        if k != j:
            dx = X[k] - X[j]
            dy = Y[k] - Y[j]
            hj += c[k] * math.sqrt(dx * dx + dy * dy)
    if hj <= 0.0:
        return -1.0
    p = Y[j] * Ws[0] - X[j] * Ws[1] + Ws[2]   # moment of the load about leg j
    if p == 0.0:
        return -1.0
    sigma = 1.0 if p > 0.0 else -1.0
    s = abs(p) / hj
    fx = Ws[0]
    fy = Ws[1]
    for k in range(3):
        f_out[2 * k] = 0.0
        f_out[2 * k + 1] = 0.0
        if k == j:
            continue
        dx = X[k] - X[j]
        dy = Y[k] - Y[j]
        d = math.sqrt(dx * dx + dy * dy)
        # leg k moves along sigma * z x (r_k - r_j)
        ex = -sigma * dy / d
        ey = sigma * dx / d
        f_out[2 * k] = s * c[k] * ex
        f_out[2 * k + 1] = s * c[k] * ey
        fx -= f_out[2 * k]
        fy -= f_out[2 * k + 1]
    f_out[2 * j] = fx
    f_out[2 * j + 1] = fy
    if math.sqrt(fx * fx + fy * fy) > s * c[j] * (1.0 + _PIVOT_TOL) + 1e-300:
        return -1.0
    u_out[0] = sigma * Y[j]
    u_out[1] = -sigma * X[j]
    u_out[2] = sigma
    return s


@jit
def _smooth_minimum(X, Y, c, Ws, u, g, Hm, trial):
    """Minimise h(u) on the plane Ws . u = 1 by Newton's method from ``u`` (in place)."""
    # orthonormal basis (e1, e2) of the plane's tangent space
    wn = math.sqrt(Ws[0] ** 2 + Ws[1] ** 2 + Ws[2] ** 2)
    w0 = Ws[0] / wn
    w1 = Ws[1] / wn
    w2 = Ws[2] / wn
    if abs(w0) <= abs(w1) and abs(w0) <= abs(w2):
        a0, a1, a2 = 1.0, 0.0, 0.0
    elif abs(w1) <= abs(w2):
        a0, a1, a2 = 0.0, 1.0, 0.0
    else:
        a0, a1, a2 = 0.0, 0.0, 1.0
    e10 = w1 * a2 - w2 * a1
    e11 = w2 * a0 - w0 * a2
    e12 = w0 * a1 - w1 * a0
    en = math.sqrt(e10 * e10 + e11 * e11 + e12 * e12)
    e10 /= en
    e11 /= en
    e12 /= en
    e20 = w1 * e12 - w2 * e11
    e21 = w2 * e10 - w0 * e12
    e22 = w0 * e11 - w1 * e10
    h = 0.0
    for _ in range(80):
        h = _grad_hess(X, Y, c, u, g, Hm)
        b1 = e10 * g[0] + e11 * g[1] + e12 * g[2]
        b2 = e20 * g[0] + e21 * g[1] + e22 * g[2]
        gn = math.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
        if math.sqrt(b1 * b1 + b2 * b2) <= 1e-13 * gn:
            break
        # reduced Hessian B^T H B
        he1_0 = Hm[0, 0] * e10 + Hm[0, 1] * e11 + Hm[0, 2] * e12
        he1_1 = Hm[1, 0] * e10 + Hm[1, 1] * e11 + Hm[1, 2] * e12
        he1_2 = Hm[2, 0] * e10 + Hm[2, 1] * e11 + Hm[2, 2] * e12
        he2_0 = Hm[0, 0] * e20 + Hm[0, 1] * e21 + Hm[0, 2] * e22
        he2_1 = Hm[1, 0] * e20 + Hm[1, 1] * e21 + Hm[1, 2] * e22
        he2_2 = Hm[2, 0] * e20 + Hm[2, 1] * e21 + Hm[2, 2] * e22
        a11 = e10 * he1_0 + e11 * he1_1 + e12 * he1_2
        a12 = e10 * he2_0 + e11 * he2_1 + e12 * he2_2
        a22 = e20 * he2_0 + e21 * he2_1 + e22 * he2_2
        det = a11 * a22 - a12 * a12
        if det > 1e-300 * (a11 * a22 + 1e-300) and det > 0.0:
            z1 = -(a22 * b1 - a12 * b2) / det
            z2 = -(-a12 * b1 + a11 * b2) / det
        else:  # degenerate curvature: steepest descent
            z1 = -b1
            z2 = -b2
        d0 = e10 * z1 + e20 * z2
        d1 = e11 * z1 + e21 * z2
        d2 = e12 * z1 + e22 * z2
        slope = g[0] * d0 + g[1] * d1 + g[2] * d2
        if slope >= 0.0:
            d0, d1, d2 = -e10 * b1 - e20 * b2, -e11 * b1 - e21 * b2, -e12 * b1 - e22 * b2
            slope = g[0] * d0 + g[1] * d1 + g[2] * d2
        t = 1.0
        accepted = False
        for _ls in range(60):
            trial[0] = u[0] + t * d0
            trial[1] = u[1] + t * d1
            trial[2] = u[2] + t * d2
            if _friction_power(X, Y, c, trial) <= h + 1e-4 * t * slope:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break
        step = t * math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        u[0] = trial[0]
        u[1] = trial[1]
        u[2] = trial[2]
        if step <= 1e-15 * math.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2):
            break
    return _friction_power(X, Y, c, u)


@jit
def _tangential_residual(X, Y, c, Ws, u, g, Hm):
    """Relative size of the gradient of h tangent to the plane Ws . u = 1 (KKT residual)."""
    _grad_hess(X, Y, c, u, g, Hm)
    ww = Ws[0] ** 2 + Ws[1] ** 2 + Ws[2] ** 2
    gw = (g[0] * Ws[0] + g[1] * Ws[1] + g[2] * Ws[2]) / ww
    r = 0.0
    for a in range(3):
        r += (g[a] - gw * Ws[a]) ** 2
    gn = math.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
    return math.sqrt(r) / gn if gn > 0.0 else 0.0


@jit
def _cross(a, b, out):
    """Cross product out = a x b of 3-vectors (as np.cross evaluates it)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@jit
def _leave_kink(X, Y, c, Ws, j, u, lw):
    """
    Put ``u`` on the descent ray from the kink of leg j, at the ray's minimum.

    Newton's method can be drawn into the cone point where leg j is at rest
    although the pivot is not optimal.  At the kink u_k the other legs'
    gradient g_s is fixed; a tangent step that gives leg j the velocity w
    changes h by (q . w) + c_j |w| to first order, so the steepest descent
    moves leg j along -q / |q|.  h is convex along that ray: minimise it there.
    lw: scratch space of 24 floats (no allocation in the kernel).
    """
    e0 = Y[j]
    e1 = -X[j]
    e2 = 1.0
    p = e0 * Ws[0] + e1 * Ws[1] + e2 * Ws[2]
    if p == 0.0:
        return
    uk = lw[0:3]
    w = lw[3:6]
    ax = lw[6:9]
    b1 = lw[9:12]
    b2 = lw[12:15]
    gs = lw[15:18]
    d = lw[18:21]
    trial = lw[21:24]
    uk[0] = e0 / p
    uk[1] = e1 / p
    uk[2] = e2 / p
    # tangent basis of the plane
    wn = math.sqrt(Ws[0] ** 2 + Ws[1] ** 2 + Ws[2] ** 2)
    for a in range(3):
        w[a] = Ws[a] / wn
    amin = 0
    for a in range(1, 3):
        if abs(w[a]) < abs(w[amin]):
            amin = a
    for a in range(3):
        ax[a] = 0.0
    ax[amin] = 1.0
    _cross(w, ax, b1)
    bn = math.sqrt(b1[0] ** 2 + b1[1] ** 2 + b1[2] ** 2)
    for a in range(3):
        b1[a] /= bn
    _cross(w, b1, b2)
    # gradient of the two moving legs at the kink
    for a in range(3):
        gs[a] = 0.0
    for k in range(3):
        if k == j:
            continue
        vx = uk[0] - uk[2] * Y[k]
        vy = uk[1] + uk[2] * X[k]
        sp = math.sqrt(vx * vx + vy * vy)
        if sp > 0.0:
            gs[0] += c[k] * vx / sp
            gs[1] += c[k] * vy / sp
            gs[2] += c[k] * (X[k] * vy - Y[k] * vx) / sp
    # leg-j velocity produced by the tangent basis: M2 = J_j [b1 b2]
    m00 = b1[0] - b1[2] * Y[j]
    m10 = b1[1] + b1[2] * X[j]
    m01 = b2[0] - b2[2] * Y[j]
    m11 = b2[1] + b2[2] * X[j]
    det = m00 * m11 - m01 * m10
    if det == 0.0:
        return
    g1 = gs[0] * b1[0] + gs[1] * b1[1] + gs[2] * b1[2]
    g2 = gs[0] * b2[0] + gs[1] * b2[1] + gs[2] * b2[2]
    # q = M2^-T (B^T gs)
    q0 = (m11 * g1 - m10 * g2) / det
    q1 = (-m01 * g1 + m00 * g2) / det
    qn = math.sqrt(q0 * q0 + q1 * q1)
    if qn <= c[j]:
        for a in range(3):
            u[a] = uk[a]
        return
    wx = -q0 / qn
    wy = -q1 / qn
    z1 = (m11 * wx - m01 * wy) / det
    z2 = (-m10 * wx + m00 * wy) / det
    for a in range(3):
        d[a] = b1[a] * z1 + b2[a] * z2
    # bracket the minimum of the convex h along uk + t d, then golden section
    scale = math.sqrt(uk[0] ** 2 + uk[1] ** 2 + uk[2] ** 2) / math.sqrt(
        d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    lo = 0.0
    hi = 1e-6 * scale
    f_prev = _friction_power(X, Y, c, uk)
    for _ in range(80):
        for a in range(3):
            trial[a] = uk[a] + hi * d[a]
        f_hi = _friction_power(X, Y, c, trial)
        if f_hi >= f_prev:
            break
        lo = 0.5 * hi if hi > 1e-6 * scale else 0.0
        f_prev = f_hi
        hi *= 2.0
    gr = 0.5 * (math.sqrt(5.0) - 1.0)
    a_ = lo
    b_ = hi
    for _ in range(100):
        t1 = b_ - gr * (b_ - a_)
        t2 = a_ + gr * (b_ - a_)
        for a in range(3):
            trial[a] = uk[a] + t1 * d[a]
        f1 = _friction_power(X, Y, c, trial)
        for a in range(3):
            trial[a] = uk[a] + t2 * d[a]
        f2 = _friction_power(X, Y, c, trial)
        if f1 <= f2:
            b_ = t2
        else:
            a_ = t1
        if b_ - a_ <= 1e-12 * hi:
            break
    t = 0.5 * (a_ + b_)
    for a in range(3):
        u[a] = uk[a] + t * d[a]


@jit
def stick_gauge(P, W, c, u_warm, u_out, f_out, gw):
    """
    Gauge phi of the load W in the friction limit set; the platform sticks iff phi < 1.

    W: planar load (Fx, Fy, Mz) in base_link; c: friction limits mu N_j.
    u_warm: previous impending twist (scaled coordinates) or zeros, for a warm start.
    gw: workspace of GAUGE_WORK floats.
    Fills u_out with the impending twist (scaled coordinates, (vx, vy, L wz)) and
    f_out (6) with the leg forces (x, y per leg) that hold W at equal utilisation
    phi: sum_j J_j^T f_j = W and |f_j| <= phi c_j.  The friction the ground applies
    to the platform is -f.  Returns (phi, kind): kind 0..2 = pivot leg, -1 = all
    legs slide, -2 = no load.
    """
    L = P[I_LSCALE]
    X = P[I_LEGS:I_LEGS + 3]
    Y = P[I_LEGS + 3:I_LEGS + 6]
    Ws = gw[0:3]
    u = gw[3:6]
    g = gw[6:9]
    Hm = gw[9:18].reshape((3, 3))
    trial = gw[18:21]
    Ws[0] = W[0]
    Ws[1] = W[1]
    Ws[2] = W[2] / L
    wn = math.sqrt(Ws[0] ** 2 + Ws[1] ** 2 + Ws[2] ** 2)
    if wn == 0.0:
        for k in range(6):
            f_out[k] = 0.0
        u_out[0] = 0.0
        u_out[1] = 0.0
        u_out[2] = 0.0
        return 0.0, KIND_NONE
    for j in range(3):
        s = _pivot_candidate(X, Y, c, Ws, j, u_out, f_out)
        if s >= 0.0:
            return s, j
    # smooth case: start from the warm twist if it points along the load
    dot = u_warm[0] * Ws[0] + u_warm[1] * Ws[1] + u_warm[2] * Ws[2]
    if dot > 0.0:
        for a in range(3):
            u[a] = u_warm[a] / dot
    else:
        # viscous analogue: K u = W with K = sum c_j J_j^T J_j (Cramer's rule)
        k00 = c[0] + c[1] + c[2]
        k11 = k00
        k02 = -(c[0] * Y[0] + c[1] * Y[1] + c[2] * Y[2])
        k12 = c[0] * X[0] + c[1] * X[1] + c[2] * X[2]
        k22 = 0.0
        for j in range(3):
            k22 += c[j] * (X[j] * X[j] + Y[j] * Y[j])
        det = k00 * (k11 * k22 - k12 * k12) - k02 * k02 * k11
        u[0] = ((k11 * k22 - k12 * k12) * Ws[0] + k02 * k12 * Ws[1] - k02 * k11 * Ws[2]) / det
        u[1] = (k02 * k12 * Ws[0] + (k00 * k22 - k02 * k02) * Ws[1] - k00 * k12 * Ws[2]) / det
        u[2] = (-k02 * k11 * Ws[0] - k00 * k12 * Ws[1] + k00 * k11 * Ws[2]) / det
        dot = u[0] * Ws[0] + u[1] * Ws[1] + u[2] * Ws[2]
        for a in range(3):
            u[a] = u[a] / dot
    h = _smooth_minimum(X, Y, c, Ws, u, g, Hm, trial)
    for _restart in range(3):
        if _tangential_residual(X, Y, c, Ws, u, g, Hm) <= 1e-9:
            break
        # not converged: the iterates were drawn into the kink of the leg at rest
        jmin = 0
        smin = math.inf
        for j in range(3):
            vx = u[0] - u[2] * Y[j]
            vy = u[1] + u[2] * X[j]
            sp = math.sqrt(vx * vx + vy * vy)
            if sp < smin:
                smin = sp
                jmin = j
        _leave_kink(X, Y, c, Ws, jmin, u, gw[21:45])
        h = _smooth_minimum(X, Y, c, Ws, u, g, Hm, trial)
    phi = 1.0 / h
    r0 = Ws[0]
    r1 = Ws[1]
    r2 = Ws[2]
    for j in range(3):
        vx = u[0] - u[2] * Y[j]
        vy = u[1] + u[2] * X[j]
        sp = math.sqrt(vx * vx + vy * vy)
        if sp > 0.0:
            f_out[2 * j] = phi * c[j] * vx / sp
            f_out[2 * j + 1] = phi * c[j] * vy / sp
        else:
            f_out[2 * j] = 0.0
            f_out[2 * j + 1] = 0.0
        r0 -= f_out[2 * j]
        r1 -= f_out[2 * j + 1]
        r2 -= X[j] * f_out[2 * j + 1] - Y[j] * f_out[2 * j]
    # Newton stops where h no longer decreases in floating point (~1e-10 of the
    # load); remove that residual of sum J_j^T f_j = W by the least-norm change
    # f_j += J_j K^-1 r, K = sum J_j^T J_j (the forces move by ~1e-10 of phi c_j)
    k02 = -(Y[0] + Y[1] + Y[2])
    k12 = X[0] + X[1] + X[2]
    k22 = 0.0
    for j in range(3):
        k22 += X[j] * X[j] + Y[j] * Y[j]
    det = 3.0 * (3.0 * k22 - k12 * k12) - k02 * k02 * 3.0
    q0 = ((3.0 * k22 - k12 * k12) * r0 + k02 * k12 * r1 - k02 * 3.0 * r2) / det
    q1 = (k02 * k12 * r0 + (3.0 * k22 - k02 * k02) * r1 - 3.0 * k12 * r2) / det
    q2 = (-k02 * 3.0 * r0 - 3.0 * k12 * r1 + 9.0 * r2) / det
    for j in range(3):
        f_out[2 * j] += q0 - q2 * Y[j]
        f_out[2 * j + 1] += q1 + q2 * X[j]
    for a in range(3):
        u_out[a] = u[a]
    return phi, KIND_SMOOTH


@jit
def slip_direction(g00, g01, g11, b0, b1, cj):
    """
    Direction d of a leg that starts to slip from rest while the body moves.

    The leg's acceleration is b - cj G d for a unit slip direction d (G: the
    leg's 2x2 inverse-mass matrix, b: its acceleration with no friction at
    the leg); Coulomb's law with maximum dissipation needs it parallel to d:
    (lam I + cj G) d = b with lam >= 0 and |d| = 1.  |d(lam)| decreases
    monotonically, so lam is bracketed by [0, |b|] and found by bisection.
    Returns (d0, d1, lam); lam = 0 means the leg does not slip.
    """
    bn = math.sqrt(b0 * b0 + b1 * b1)
    lo = 0.0
    hi = bn
    d0 = 0.0
    d1 = 0.0
    for _ in range(200):
        lam = 0.5 * (lo + hi)
        a00 = lam + cj * g00
        a01 = cj * g01
        a11 = lam + cj * g11
        det = a00 * a11 - a01 * a01
        d0 = (a11 * b0 - a01 * b1) / det
        d1 = (-a01 * b0 + a00 * b1) / det
        if d0 * d0 + d1 * d1 > 1.0:
            lo = lam
        else:
            hi = lam
        if hi - lo <= 1e-15 * bn:
            break
    lam = 0.5 * (lo + hi)
    dn = math.sqrt(d0 * d0 + d1 * d1)
    if dn > 0.0:
        d0 /= dn
        d1 /= dn
    return d0, d1, lam
