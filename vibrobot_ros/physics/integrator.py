"""
Event-driven integration of the platform: rigid body, exact Coulomb legs, motors.

The platform is a hybrid system with the five motion states of Sec. 7.1
(Fig. 10-11) plus a terminal tipped state:

    STUCK     all legs at rest; the load lies inside the friction limit set
    SLIDE     all three legs slide: f_j = -mu N_j v_j / |v_j|
    PIVOT_A/B/C  one leg at rest, the base rotates about it
    TIPPED    a leg lost contact (tipping or hopping): the platform is frozen

Within a state the equations of motion are smooth and are integrated with the
classical 4th-order Runge-Kutta method at a fixed fraction of the motor
period.  Every switching condition is a guard function that is positive while
the state holds:

    stick -> slip     1 - phi(W)          (phi: gauge of the load, friction.py)
    slip -> stop      v_j(t) . v_j(t0)    (leg j's velocity reverses)
    pivot reverses    wz(t) wz(t0)
    pivot leg slips   mu N_j - |f_j required|
    contact loss      min_j N_j
    motor stops       omega_i(t) omega_i(t0)   (voltage input)

When a guard changes sign within a step, its root is found by Illinois
(modified regula falsi) on the length of a re-integrated RK4 step from the
step start, to ~1e-13 of the step, and the new state is chosen by the
friction law (friction.py) at the event.  Nothing is smoothed.

A start from rest follows the impending twist of the quasi-static gauge.  Where
that choice contradicts itself at the friction limit (the pivot it picks needs
more than its leg's friction and the slide it then resolves to stops at once),
events repeat without time advancing; after STALL_LIMIT of them the state is
chosen by Gauss's principle with Coulomb friction instead (_dynamic_start, the
unique consistent start) and a 'cascade' event is logged.  A cascade that
persists (CASCADE_LIMIT in a row) raises an error rather than going on.

The kernel is written for numba (see _jit.py) and advances the state arrays
in place; simulation.py wraps it in a Python class.
"""

import math

import numpy as np

from ._jit import jit, jit_alloc
from .actuation import motor_loads, planar_wrench
from .contact import normal_forces
from .friction import GAUGE_WORK, slip_direction, stick_gauge
from .model import I_C, I_IROT, I_LEG, I_LEGS, I_LSCALE, I_MH, I_mu
from .motor import motor_acceleration, motor_acceleration_on, motor_drive, motor_sense

__all__ = [
    'EVENT_NAMES', 'MODE_NAMES', 'advance', 'advance_sampled', 'contact_report', 'new_state',
    'new_workspace',
]

# motion states (Sec. 7.1 numbering: 0 stuck, 1 sliding, 2-4 pivot about A-C)
STUCK, SLIDE, PIVOT_A, PIVOT_B, PIVOT_C, TIPPED = 0, 1, 2, 3, 4, 5
MODE_NAMES = ('stuck', 'sliding', 'pivot_A', 'pivot_B', 'pivot_C', 'tipped')

# motor input
INPUT_IDEAL, INPUT_VOLTAGE = 0, 1

# continuous state y
X, Y, PSI, VX, VY, WZ, TH, OM, EAPP, EFRIC = 0, 1, 2, 3, 4, 5, 6, 9, 12, 13
NY = 14
# integer state ist
I_MODE, I_INPUT, I_STUCK, I_TIPKIND, I_REF, I_STATUS = 0, 1, 2, 5, 6, 7
NI = 8
# float auxiliaries aux
A_T, A_PIV, A_WARM, A_CYC_NEXT, A_CYC_BASE, A_VSCALE, A_SPC, A_HMAX = 0, 1, 3, 6, 7, 8, 9, 10
NA = 12

# events
EV_SLIP, EV_STICK, EV_REVERSE, EV_PIVOT, EV_PIVOT_SLIP, EV_LEG_SLIP = 0, 1, 2, 3, 4, 5
EV_TIP, EV_HOP, EV_MOTOR_STOP, EV_MOTOR_START, EV_CASCADE = 6, 7, 8, 9, 10
EVENT_NAMES = ('slip', 'stick', 'reverse', 'pivot', 'pivot_slip', 'leg_slip', 'tip', 'hop',
               'motor_stop', 'motor_start', 'cascade')
N_EVENT_KINDS = 11

# guards
G_LEG, G_STICK, G_REV, G_TIP, G_MOT = 0, 3, 4, 5, 6
NG = 9

STATUS_OK, STATUS_ZENO, STATUS_NONFINITE = 0, 1, 2
DERIV_WORK = 21        # scratch floats of _deriv (the tail of the gauge workspace)
_SEED = 1e-12          # velocity seed after a start from rest, relative to A_VSCALE
_SEED_MOVING = 1e-8    # seed of a leg that starts while others move, relative to their speed
_STOP_TOL = 1e-6       # a leg is at rest below this fraction of the step's leg speeds
STOP_SPEED = 1e-8      # ... or below this fraction of one step's velocity change
STOP_AIM = 0.999       # steps end this fraction of the way to a predicted stop
STALL_STEP = 1e-9      # a step shorter than this fraction of the nominal one makes no progress
STALL_LIMIT = 50       # events or steps in a row without progress: an event cascade
CASCADE_LIMIT = 100    # cascades in a row, without progress in between, before giving up


def new_state():
    """Allocate zeroed state arrays (y, ist, aux) for the kernel."""
    y = np.zeros(NY)
    ist = np.zeros(NI, dtype=np.int64)
    ist[I_REF] = -1
    aux = np.zeros(NA)
    aux[A_SPC] = 128.0
    aux[A_HMAX] = 1e-3
    aux[A_VSCALE] = 1e-3
    return y, ist, aux


_S6 = math.sqrt(6.0)
# Radau IIA, 3 stages, order 5, L-stable (Hairer & Wanner, Solving ODEs II, IV.5)
RA11, RA12, RA13 = (88.0 - 7.0 * _S6) / 360.0, (296.0 - 169.0 * _S6) / 1800.0, \
    (-2.0 + 3.0 * _S6) / 225.0
RA21, RA22, RA23 = (296.0 + 169.0 * _S6) / 1800.0, (88.0 + 7.0 * _S6) / 360.0, \
    (-2.0 - 3.0 * _S6) / 225.0
RA31, RA32, RA33 = (16.0 - _S6) / 36.0, (16.0 + _S6) / 36.0, 1.0 / 9.0
RC1, RC2 = (4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0
RADAU_A = np.array([[RA11, RA12, RA13], [RA21, RA22, RA23], [RA31, RA32, RA33]])
RADAU_C = np.array([RC1, RC2, 1.0])


@jit
def _drive(P, y, inp, i):
    """Return the starting torque of motor i at rest (motor_drive with its input of inp)."""
    return motor_drive(P, y[TH + i], inp[i], inp[3 + i], inp[6 + i])


@jit
def _motor_accels(P, th, om, ist, inp, al):
    """Motor accelerations: the ideal input, or Eq. 11 for voltage input."""
    for i in range(3):
        if ist[I_INPUT] == INPUT_IDEAL:
            al[i] = inp[i]
        else:
            al[i] = motor_acceleration(P, th[i], om[i], inp[i], inp[3 + i], inp[6 + i],
                                       ist[I_STUCK + i] != 0)


@jit
def _motor_at(P, y0, ist, inp, tau, th, om, al):
    """
    Motor angles, speeds and accelerations tau after the state y0.

    The motors do not feel the platform (Eq. 11), so they are integrated on
    their own: exactly for ideal inputs (constant acceleration), by one RK4
    step of length tau for voltage input.
    """
    if ist[I_INPUT] == INPUT_IDEAL:
        for i in range(3):
            a = inp[i]
            th[i] = y0[TH + i] + y0[OM + i] * tau + 0.5 * a * tau * tau
            om[i] = y0[OM + i] + a * tau
            al[i] = a
        return
    for i in range(3):
        t0 = y0[TH + i]
        w0 = y0[OM + i]
        if ist[I_STUCK + i] != 0:
            th[i] = t0
            om[i] = 0.0
            al[i] = 0.0
            continue
        V, Vs, Vc = inp[i], inp[3 + i], inp[6 + i]
        # the Coulomb torque keeps the branch of the step start, so that a stop
        # inside the step is a smooth zero of omega for the motor-stop guard
        sense = motor_sense(P, t0, w0, V, Vs, Vc)
        a1 = motor_acceleration_on(P, t0, w0, V, Vs, Vc, sense)
        if tau == 0.0:
            # the state itself (what the RK4 formulas below give for tau = 0)
            th[i] = t0
            om[i] = w0
            al[i] = a1
            continue
        a2 = motor_acceleration_on(P, t0 + 0.5 * tau * w0, w0 + 0.5 * tau * a1, V, Vs, Vc,
                                   sense)
        a3 = motor_acceleration_on(P, t0 + 0.5 * tau * (w0 + 0.5 * tau * a1),
                                   w0 + 0.5 * tau * a2, V, Vs, Vc, sense)
        a4 = motor_acceleration_on(P, t0 + tau * (w0 + 0.5 * tau * a2), w0 + tau * a3, V,
                                   Vs, Vc, sense)
        th[i] = t0 + tau * w0 + tau * tau / 6.0 * (a1 + a2 + a3)
        om[i] = w0 + tau / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        al[i] = motor_acceleration_on(P, th[i], om[i], V, Vs, Vc, sense)


@jit
def _platform_loads(P, th, om, al, s, fz, n, N, c, W):
    """Actuation wrench W (base_link), normal forces N and friction limits c = mu N."""
    motor_loads(P, th, om, al, s, fz, n)
    planar_wrench(P, s, W)
    normal_forces(P, s, fz, n, N)
    mu = P[I_mu]
    for j in range(3):
        c[j] = mu * N[j] if N[j] > 0.0 else 0.0


@jit
def _loads(P, y, ist, inp, s, fz, n, N, c, W, al):
    """Compute the loads at the state y (motor accelerations into al)."""
    _motor_accels(P, y[TH:TH + 3], y[OM:OM + 3], ist, inp, al)
    _platform_loads(P, y[TH:TH + 3], y[OM:OM + 3], al, s, fz, n, N, c, W)


@jit
def _slide_rhs(P, u, c, W, du, Jm, want_jac, fr, ref):
    """
    Body-frame equations of the sliding platform; returns (applied power, friction power).

    u = (vx, vy, wz) in base_link.  Mh (v' + wz z x v) = W_xy + sum f_j,
    Iz wz' = W_z + sum r_j x f_j, with f_j = -c_j v_j/|v_j|.  With want_jac,
    Jm (3, 3) receives d du / d u (the friction part is -c_j/|v_j| (I - n n^T)
    per leg: stiff as |v_j| -> 0, hence the implicit integrator).

    ref (6) holds the leg velocities at the step start.  Inside a step each
    leg keeps the friction branch it started on: f_j = -c_j sigma_j v_j/|v_j|
    with sigma_j = -1 once v_j has passed through zero (nearly anti-parallel
    to ref_j), else 1.  That is the exact law up to the instant a leg stops
    and continues it smoothly through the stop, so a step across a stop has a
    solution and the stop guard v_j . ref_j finds the instant as a plain
    root; a leg that only turns keeps the plain law.  Pass ref = 0 for the
    plain law.
    """
    Mh = P[I_MH]
    Iz = P[I_IROT]
    vbx = u[0]
    vby = u[1]
    wz = u[2]
    Fx = W[0]
    Fy = W[1]
    Mz = W[2]
    pf = 0.0
    if want_jac:
        for a in range(3):
            for b in range(3):
                Jm[a, b] = 0.0
    for j in range(3):
        xj = P[I_LEG + 2 * j]
        yj = P[I_LEG + 2 * j + 1]
        lvx = vbx - wz * yj
        lvy = vby + wz * xj
        spd = math.sqrt(lvx * lvx + lvy * lvy)
        fx = 0.0
        fy = 0.0
        if spd > 0.0:
            cj = c[j]
            dot = lvx * ref[2 * j] + lvy * ref[2 * j + 1]
            if dot < 0.0 and abs(lvx * ref[2 * j + 1] - lvy * ref[2 * j]) <= -0.5 * dot:
                cj = -cj      # passed through zero (nearly anti-parallel): continue
            nx = lvx / spd
            ny = lvy / spd
            fx = -cj * nx
            fy = -cj * ny
            if want_jac:
                # d f / d lv = -(c/spd) (I - n n^T); d lv / d u = [[1, 0, -yj], [0, 1, xj]]
                k = -cj / spd
                q00 = k * (1.0 - nx * nx)
                q01 = -k * nx * ny
                q11 = k * (1.0 - ny * ny)
                # df/du rows (fx, fy)
                dfx0 = q00
                dfx1 = q01
                dfx2 = -q00 * yj + q01 * xj
                dfy0 = q01
                dfy1 = q11
                dfy2 = -q01 * yj + q11 * xj
                Jm[0, 0] += dfx0 / Mh
                Jm[0, 1] += dfx1 / Mh
                Jm[0, 2] += dfx2 / Mh
                Jm[1, 0] += dfy0 / Mh
                Jm[1, 1] += dfy1 / Mh
                Jm[1, 2] += dfy2 / Mh
                Jm[2, 0] += (xj * dfy0 - yj * dfx0) / Iz
                Jm[2, 1] += (xj * dfy1 - yj * dfx1) / Iz
                Jm[2, 2] += (xj * dfy2 - yj * dfx2) / Iz
        fr[2 * j] = fx
        fr[2 * j + 1] = fy
        Fx += fx
        Fy += fy
        Mz += xj * fy - yj * fx
        pf += fx * lvx + fy * lvy
    du[0] = Fx / Mh + wz * vby
    du[1] = Fy / Mh - wz * vbx
    du[2] = Mz / Iz
    if want_jac:
        Jm[0, 1] += wz
        Jm[0, 2] += vby
        Jm[1, 0] -= wz
        Jm[1, 2] -= vbx
    return W[0] * vbx + W[1] * vby + W[2] * wz, pf


@jit
def _pivot_rhs(P, j, wz, c, W, fr, sense):
    """
    Rotation about leg j: returns (wz', acx, acy, applied power, friction power).

    (Iz + Mh |r_j|^2) wz' = moment of the load about leg j minus the Coulomb
    moments of the two sliding legs; (acx, acy) is the CM acceleration in
    base_link; fr receives the friction of the sliding legs and the force the
    pivot leg must supply.  ``sense`` fixes the friction's branch (+-1; 0: the
    sign of wz), as within an integration step.
    """
    Mh = P[I_MH]
    Iz = P[I_IROT]
    xj = P[I_LEG + 2 * j]
    yj = P[I_LEG + 2 * j + 1]
    if sense != 0.0:
        sg = sense       # the branch of the step start (see _step_pivot)
    else:
        sg = 1.0 if wz > 0.0 else -1.0
    Mp = W[2] - (xj * W[1] - yj * W[0])
    fsx = 0.0
    fsy = 0.0
    pf = 0.0
    for k in range(3):
        if k == j:
            continue
        dxk = P[I_LEG + 2 * k] - xj
        dyk = P[I_LEG + 2 * k + 1] - yj
        d = math.sqrt(dxk * dxk + dyk * dyk)
        fx = c[k] * sg * dyk / d          # -c_k sg z x (r_k - r_j) / d
        fy = -c[k] * sg * dxk / d
        fr[2 * k] = fx
        fr[2 * k + 1] = fy
        fsx += fx
        fsy += fy
        Mp -= c[k] * sg * d
        pf -= c[k] * sg * wz * d
    wdot = Mp / (Iz + Mh * (xj * xj + yj * yj))
    acx = wdot * yj + wz * wz * xj
    acy = -wdot * xj + wz * wz * yj
    fr[2 * j] = Mh * acx - W[0] - fsx
    fr[2 * j + 1] = Mh * acy - W[1] - fsy
    return wdot, acx, acy, wz * (W[0] * yj - W[1] * xj + W[2]), pf


@jit
def _deriv(P, mode, y, ist, inp, dy, s, fz, n, N, c, W, al, fr, tmp):
    """
    Compute loads and friction at the state y; dy receives the world-frame derivative.

    fr (6) receives the friction forces on the base (base_link, per leg); in a
    pivot the entry of the pivot leg is the force it must supply.  tmp: scratch
    space of DERIV_WORK floats.
    """
    _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
    for i in range(3):
        dy[TH + i] = y[OM + i]
        dy[OM + i] = al[i]
    for k in range(6):
        dy[k] = 0.0
        fr[k] = 0.0
    dy[EAPP] = 0.0
    dy[EFRIC] = 0.0
    if mode == STUCK or mode == TIPPED:
        return
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    dy[X] = y[VX]
    dy[Y] = y[VY]
    dy[PSI] = y[WZ]
    if mode == SLIDE:
        u = tmp[0:3]
        du = tmp[3:6]
        Jm = tmp[6:15].reshape((3, 3))
        ref0 = tmp[15:21]
        for k in range(6):
            ref0[k] = 0.0
        u[0] = cp * y[VX] + sp * y[VY]
        u[1] = -sp * y[VX] + cp * y[VY]
        u[2] = y[WZ]
        pa, pf = _slide_rhs(P, u, c, W, du, Jm, False, fr, ref0)
        # world acceleration = R (body derivative + wz z x v_b)
        abx = du[0] - u[2] * u[1]
        aby = du[1] + u[2] * u[0]
        dy[VX] = cp * abx - sp * aby
        dy[VY] = sp * abx + cp * aby
        dy[WZ] = du[2]
    else:
        wdot, acx, acy, pa, pf = _pivot_rhs(P, mode - PIVOT_A, y[WZ], c, W, fr, 0.0)
        dy[VX] = cp * acx - sp * acy
        dy[VY] = sp * acx + cp * acy
        dy[WZ] = wdot
    dy[EAPP] = pa
    dy[EFRIC] = pf


@jit
def _project_pivot(P, mode, y, aux):
    """Enforce the pivot constraint exactly: leg j fixed at the stored world point."""
    j = mode - PIVOT_A
    xj = P[I_LEG + 2 * j]
    yj = P[I_LEG + 2 * j + 1]
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    y[X] = aux[A_PIV] - (cp * xj - sp * yj)
    y[Y] = aux[A_PIV + 1] - (sp * xj + cp * yj)
    bx = y[WZ] * yj
    by = -y[WZ] * xj
    y[VX] = cp * bx - sp * by
    y[VY] = sp * bx + cp * by


@jit
def _solve_dense(A, b, n):
    """Solve A x = b in place (b <- x) by Gaussian elimination with partial pivoting."""
    for k in range(n):
        piv = k
        big = abs(A[k, k])
        for r in range(k + 1, n):
            if abs(A[r, k]) > big:
                big = abs(A[r, k])
                piv = r
        if big == 0.0:
            return False
        if piv != k:
            for q in range(n):
                tmp = A[k, q]
                A[k, q] = A[piv, q]
                A[piv, q] = tmp
            tmp = b[k]
            b[k] = b[piv]
            b[piv] = tmp
        for r in range(k + 1, n):
            f = A[r, k] / A[k, k]
            if f != 0.0:
                for q in range(k, n):
                    A[r, q] -= f * A[k, q]
                b[r] -= f * b[k]
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for q in range(k + 1, n):
            acc -= A[k, q] * b[q]
        b[k] = acc / A[k, k]
    return True


# layout of the Radau/RK4 work vector rw
RW_Z, RW_U, RW_F, RW_JAC, RW_PA, RW_PF, RW_CS, RW_WS = 0, 9, 18, 27, 54, 57, 60, 69
RW_DU, RW_TH, RW_OM, RW_AL, RW_MAT, RW_RHS, RW_U0, RW_PSI, RW_TMP = \
    78, 81, 84, 87, 90, 171, 180, 183, 186
N_RW = 200
STIFF_RK4 = 2.0    # explicit RK4 while h * (friction stiffness) <= this (|R(-2)| = 1/3)
STUCK_STRIDE = 2.0  # steps while stuck are this much longer (only motors move)
RADAU_STRIDE = 2.0
ROOT_ITERS = 200   # root-finder iterations: Illinois, bisecting at least every third


@jit
def _store_motors(y1, th, om):
    """Copy motor angles and speeds into the state vector."""
    for i in range(3):
        y1[TH + i] = th[i]
        y1[OM + i] = om[i]


@jit
def _leg_decay(P, c, j, spd):
    """Decay rate of leg j's sliding-direction perturbations, c_j (1/Mh + r_j^2/I) / |v_j|."""
    if spd <= 0.0:
        return math.inf
    xj = P[I_LEG + 2 * j]
    yj = P[I_LEG + 2 * j + 1]
    return c[j] * (1.0 / P[I_MH] + (xj * xj + yj * yj) / P[I_IROT]) / spd


@jit
def _friction_stiffness(P, u, c):
    """Largest decay rate of sliding-direction perturbations over the legs (_leg_decay)."""
    lam = 0.0
    for j in range(3):
        lvx = u[0] - u[2] * P[I_LEG + 2 * j + 1]
        lvy = u[1] + u[2] * P[I_LEG + 2 * j]
        lam = max(lam, _leg_decay(P, c, j, math.sqrt(lvx * lvx + lvy * lvy)))
    return lam


@jit
def _body_twist(y, u):
    """World velocities of y -> body twist u (vx, vy, wz in base_link)."""
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    u[0] = cp * y[VX] + sp * y[VY]
    u[1] = -sp * y[VX] + cp * y[VY]
    u[2] = y[WZ]


@jit
def _step_slide_rk4(P, y0, h, ist, inp, y1, wk, ref, rw, u0, cs0, ws0):
    """Explicit RK4 step of the sliding platform (body twist, world pose), non-stiff case."""
    s = wk[0, :3]
    fz = wk[1, :3]
    n = wk[2, :3]
    N = wk[3, :3]
    fr = wk[4, :6]
    th = rw[RW_TH:RW_TH + 3]
    om = rw[RW_OM:RW_OM + 3]
    al = rw[RW_AL:RW_AL + 3]
    du = rw[RW_DU:RW_DU + 3]
    Jm = rw[RW_JAC:RW_JAC + 9].reshape((3, 3))
    ut = rw[RW_TMP:RW_TMP + 3]
    cm = rw[RW_CS + 3:RW_CS + 6]
    wm = rw[RW_WS + 3:RW_WS + 6]
    ce = rw[RW_CS + 6:RW_CS + 9]
    we = rw[RW_WS + 6:RW_WS + 9]
    _motor_at(P, y0, ist, inp, 0.5 * h, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, cm, wm)
    _motor_at(P, y0, ist, inp, h, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, ce, we)
    psi0 = y0[PSI]
    # stage 1
    pa1, pf1 = _slide_rhs(P, u0, cs0, ws0, du, Jm, False, fr, ref)
    d10, d11, d12 = du[0], du[1], du[2]
    c_ = math.cos(psi0)
    s_ = math.sin(psi0)
    x1 = c_ * u0[0] - s_ * u0[1]
    y1_ = s_ * u0[0] + c_ * u0[1]
    # stage 2
    for a in range(3):
        ut[a] = u0[a] + 0.5 * h * du[a]
    psi2 = psi0 + 0.5 * h * u0[2]
    pa2, pf2 = _slide_rhs(P, ut, cm, wm, du, Jm, False, fr, ref)
    d20, d21, d22 = du[0], du[1], du[2]
    c_ = math.cos(psi2)
    s_ = math.sin(psi2)
    x2 = c_ * ut[0] - s_ * ut[1]
    y2 = s_ * ut[0] + c_ * ut[1]
    w2 = ut[2]
    # stage 3
    ut[0] = u0[0] + 0.5 * h * d20
    ut[1] = u0[1] + 0.5 * h * d21
    ut[2] = u0[2] + 0.5 * h * d22
    psi3 = psi0 + 0.5 * h * w2
    pa3, pf3 = _slide_rhs(P, ut, cm, wm, du, Jm, False, fr, ref)
    d30, d31, d32 = du[0], du[1], du[2]
    c_ = math.cos(psi3)
    s_ = math.sin(psi3)
    x3 = c_ * ut[0] - s_ * ut[1]
    y3 = s_ * ut[0] + c_ * ut[1]
    w3 = ut[2]
    # stage 4
    ut[0] = u0[0] + h * d30
    ut[1] = u0[1] + h * d31
    ut[2] = u0[2] + h * d32
    psi4 = psi0 + h * w3
    pa4, pf4 = _slide_rhs(P, ut, ce, we, du, Jm, False, fr, ref)
    c_ = math.cos(psi4)
    s_ = math.sin(psi4)
    x4 = c_ * ut[0] - s_ * ut[1]
    y4 = s_ * ut[0] + c_ * ut[1]
    w4 = ut[2]
    h6 = h / 6.0
    ub0 = u0[0] + h6 * (d10 + 2.0 * d20 + 2.0 * d30 + du[0])
    ub1 = u0[1] + h6 * (d11 + 2.0 * d21 + 2.0 * d31 + du[1])
    ub2 = u0[2] + h6 * (d12 + 2.0 * d22 + 2.0 * d32 + du[2])
    y1[X] = y0[X] + h6 * (x1 + 2.0 * x2 + 2.0 * x3 + x4)
    y1[Y] = y0[Y] + h6 * (y1_ + 2.0 * y2 + 2.0 * y3 + y4)
    y1[PSI] = psi0 + h6 * (u0[2] + 2.0 * w2 + 2.0 * w3 + w4)
    y1[EAPP] = y0[EAPP] + h6 * (pa1 + 2.0 * pa2 + 2.0 * pa3 + pa4)
    y1[EFRIC] = y0[EFRIC] + h6 * (pf1 + 2.0 * pf2 + 2.0 * pf3 + pf4)
    c_ = math.cos(y1[PSI])
    s_ = math.sin(y1[PSI])
    y1[VX] = c_ * ub0 - s_ * ub1
    y1[VY] = s_ * ub0 + c_ * ub1
    y1[WZ] = ub2
    _store_motors(y1, th, om)
    return True


@jit
def _step_slide(P, y0, h, ist, inp, aux, y1, wk, ref, rw, implicit):
    """
    One step of the sliding platform: explicit RK4 or Radau IIA (order 5).

    Coulomb friction makes the sliding direction stiff at low speed (decay
    rate ~ c_j / (m |v_j|)), which an explicit method cannot follow: the step
    switches to the L-stable implicit Radau IIA method (``implicit``) when h
    times that rate exceeds STIFF_RK4 (as LSODA-type codes switch; the caller
    decides once per step so root finding sees one method).  Radau uses Newton's
    method with the exact Jacobian on the 9 stage unknowns; motor states at
    the stage times come from _motor_at; positions, heading and the work
    integrals use the collocation quadrature.  Returns False if Newton does
    not converge (no solution of the step: the caller shortens it).
    """
    s = wk[0, :3]
    fz = wk[1, :3]
    n = wk[2, :3]
    N = wk[3, :3]
    fr = wk[4, :6]
    Z = rw[RW_Z:RW_Z + 9]
    U = rw[RW_U:RW_U + 9].reshape((3, 3))
    F = rw[RW_F:RW_F + 9].reshape((3, 3))
    Jac = rw[RW_JAC:RW_JAC + 27].reshape((3, 3, 3))
    PA = rw[RW_PA:RW_PA + 3]
    PF = rw[RW_PF:RW_PF + 3]
    CS = rw[RW_CS:RW_CS + 9].reshape((3, 3))
    WS = rw[RW_WS:RW_WS + 9].reshape((3, 3))
    du = rw[RW_DU:RW_DU + 3]
    th = rw[RW_TH:RW_TH + 3]
    om = rw[RW_OM:RW_OM + 3]
    al = rw[RW_AL:RW_AL + 3]
    Mat = rw[RW_MAT:RW_MAT + 81].reshape((9, 9))
    rhs = rw[RW_RHS:RW_RHS + 9]
    u0 = rw[RW_U0:RW_U0 + 3]
    psi_st = rw[RW_PSI:RW_PSI + 3]
    _body_twist(y0, u0)
    # loads at the step start (for the stiffness test and RK4 stage 1)
    c0 = wk[5, :3]
    w0 = wk[6, :3]
    _motor_at(P, y0, ist, inp, 0.0, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, c0, w0)
    if not implicit:
        return _step_slide_rk4(P, y0, h, ist, inp, y1, wk, ref, rw, u0, c0, w0)
    cst = (RC1, RC2, 1.0)
    for i in range(3):
        _motor_at(P, y0, ist, inp, cst[i] * h, th, om, al)
        _platform_loads(P, th, om, al, s, fz, n, N, CS[i], WS[i])
    # initial guess: explicit extrapolation with the derivative at u0
    _slide_rhs(P, u0, c0, w0, du, Jac[0], False, fr, ref)
    for i in range(3):
        for a in range(3):
            Z[3 * i + a] = cst[i] * h * du[a]
    scale = abs(u0[0]) + abs(u0[1]) + abs(u0[2]) * P[I_LSCALE] + 1e-30
    # absolute floor: the rounding level of a step's velocity change (a grazing start
    # changes the velocity by little more than that)
    floor = 1e-14 * h * (abs(WS[2, 0]) + abs(WS[2, 1]) + CS[2, 0] + CS[2, 1] + CS[2, 2]) \
        / P[I_MH]
    converged = False
    for _it in range(25):
        for i in range(3):
            for a in range(3):
                U[i, a] = u0[a] + Z[3 * i + a]
            PA[i], PF[i] = _slide_rhs(P, U[i], CS[i], WS[i], F[i], Jac[i], True, fr, ref)
        # residual G = Z - h A F and Newton matrix I - h A (x) J
        for i in range(3):
            for a in range(3):
                acc = Z[3 * i + a]
                for jj in range(3):
                    acc -= h * RADAU_A[i, jj] * F[jj, a]
                rhs[3 * i + a] = -acc
                for jj in range(3):
                    for b in range(3):
                        Mat[3 * i + a, 3 * jj + b] = -h * RADAU_A[i, jj] * Jac[jj, a, b]
                Mat[3 * i + a, 3 * i + a] += 1.0
        if not _solve_dense(Mat, rhs, 9):
            return False
        dn = 0.0
        zn = 0.0
        for q in range(9):
            Z[q] += rhs[q]
            dn = max(dn, abs(rhs[q]))
            zn = max(zn, abs(Z[q]))
        if not math.isfinite(dn):
            return False
        if dn <= 1e-13 * (scale + zn) + floor:
            converged = True
            break
    if not converged:
        return False
    for i in range(3):
        for a in range(3):
            U[i, a] = u0[a] + Z[3 * i + a]
        PA[i], PF[i] = _slide_rhs(P, U[i], CS[i], WS[i], F[i], Jac[i], False, fr, ref)
    # quadratures: heading at the stages, then position and work
    for i in range(3):
        acc = 0.0
        for jj in range(3):
            acc += RADAU_A[i, jj] * U[jj, 2]
        psi_st[i] = y0[PSI] + h * acc
    xw = 0.0
    yw = 0.0
    ea = 0.0
    ef = 0.0
    for jj in range(3):
        b = RADAU_A[2, jj]
        c_ = math.cos(psi_st[jj])
        s_ = math.sin(psi_st[jj])
        xw += b * (c_ * U[jj, 0] - s_ * U[jj, 1])
        yw += b * (s_ * U[jj, 0] + c_ * U[jj, 1])
        ea += b * PA[jj]
        ef += b * PF[jj]
    y1[X] = y0[X] + h * xw
    y1[Y] = y0[Y] + h * yw
    y1[PSI] = psi_st[2]
    c_ = math.cos(psi_st[2])
    s_ = math.sin(psi_st[2])
    y1[VX] = c_ * U[2, 0] - s_ * U[2, 1]
    y1[VY] = s_ * U[2, 0] + c_ * U[2, 1]
    y1[WZ] = U[2, 2]
    y1[EAPP] = y0[EAPP] + h * ea
    y1[EFRIC] = y0[EFRIC] + h * ef
    _store_motors(y1, th, om)   # the last stage (c = 1) left the motor state at h there
    return True


@jit
def _step_pivot(P, mode, y0, h, ist, inp, aux, y1, wk):
    """One RK4 step of the rotation about a pivot leg (not stiff: friction of fixed size)."""
    s = wk[0, :3]
    fz = wk[1, :3]
    n = wk[2, :3]
    N = wk[3, :3]
    fr = wk[4, :6]
    c = wk[5, :3]
    W = wk[6, :3]
    th = wk[7, :3]
    om = wk[8, :3]
    al = wk[9, :3]
    j = mode - PIVOT_A
    # stage loads at 0, h/2, h
    _motor_at(P, y0, ist, inp, 0.0, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, c, W)
    w0 = y0[WZ]
    # the friction keeps the branch of the step start, so that a reversal inside
    # the step is a smooth zero of wz for the reversal guard (an RK4 stage that
    # flipped the sign could make the step bounce back over the stop unseen)
    sense = 1.0 if w0 > 0.0 else -1.0
    d1, _ax, _ay, pa1, pf1 = _pivot_rhs(P, j, w0, c, W, fr, sense)
    _motor_at(P, y0, ist, inp, 0.5 * h, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, c, W)
    w2 = w0 + 0.5 * h * d1
    d2, _ax, _ay, pa2, pf2 = _pivot_rhs(P, j, w2, c, W, fr, sense)
    w3 = w0 + 0.5 * h * d2
    d3, _ax, _ay, pa3, pf3 = _pivot_rhs(P, j, w3, c, W, fr, sense)
    _motor_at(P, y0, ist, inp, h, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, c, W)
    w4 = w0 + h * d3
    d4, _ax, _ay, pa4, pf4 = _pivot_rhs(P, j, w4, c, W, fr, sense)
    y1[PSI] = y0[PSI] + h / 6.0 * (w0 + 2.0 * w2 + 2.0 * w3 + w4)
    y1[WZ] = w0 + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
    y1[EAPP] = y0[EAPP] + h / 6.0 * (pa1 + 2.0 * pa2 + 2.0 * pa3 + pa4)
    y1[EFRIC] = y0[EFRIC] + h / 6.0 * (pf1 + 2.0 * pf2 + 2.0 * pf3 + pf4)
    _store_motors(y1, th, om)
    _project_pivot(P, mode, y1, aux)
    return True


@jit
def _step(P, mode, y0, h, ist, inp, aux, y1, wk, ref, rw):
    """Advance y0 by h in a fixed motion state into y1; False if the step failed."""
    if mode == SLIDE:
        return _step_slide(P, y0, h, ist, inp, aux, y1, wk, ref, rw, ref[11] != 0.0)
    if PIVOT_A <= mode <= PIVOT_C:
        return _step_pivot(P, mode, y0, h, ist, inp, aux, y1, wk)
    th = wk[7, :3]
    om = wk[8, :3]
    al = wk[9, :3]
    for a in range(NY):
        y1[a] = y0[a]
    _motor_at(P, y0, ist, inp, h, th, om, al)
    _store_motors(y1, th, om)
    return True


@jit
def _leg_velocity(P, y, j):
    """Velocity of leg j in base_link."""
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    vbx = cp * y[VX] + sp * y[VY]
    vby = -sp * y[VX] + cp * y[VY]
    return vbx - y[WZ] * P[I_LEG + 2 * j + 1], vby + y[WZ] * P[I_LEG + 2 * j]


@jit
def _guards(P, mode, y, ist, inp, aux, ref, g, dy, s, fz, n, N, c, W, al, fr, u_tmp, f_tmp,
            gw):
    """Evaluate all guards at y (positive while the state holds); loads at y into N, c, W."""
    _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
    for k in range(NG):
        g[k] = 1.0
    if mode == TIPPED:
        pass
    else:
        wsum = N[0] + N[1] + N[2]
        g[G_TIP] = min(N[0], min(N[1], N[2])) / (abs(wsum) + 1e-300)
        if mode == STUCK:
            phi, _kind = stick_gauge(P, W, c, aux[A_WARM:A_WARM + 3], u_tmp, f_tmp, gw)
            g[G_STICK] = 1.0 - phi
        elif mode == SLIDE:
            for j in range(3):
                lvx, lvy = _leg_velocity(P, y, j)
                g[G_LEG + j] = lvx * ref[2 * j] + lvy * ref[2 * j + 1]
        else:
            j = mode - PIVOT_A
            _pivot_rhs(P, j, y[WZ], c, W, fr, 0.0)
            g[G_REV] = y[WZ] * ref[6]
            fj = math.sqrt(fr[2 * j] ** 2 + fr[2 * j + 1] ** 2)
            g[G_STICK] = (c[j] - fj) / (c[j] + fj + 1e-300)
    if ist[I_INPUT] == INPUT_VOLTAGE:
        for i in range(3):
            if ist[I_STUCK + i] == 0:
                g[G_MOT + i] = y[OM + i] * ref[7 + i]


@jit
def _set_reference(P, mode, y, ist, inp, ref):
    """Store the reference values of the sign-change guards at a step start."""
    for j in range(3):
        lvx, lvy = _leg_velocity(P, y, j)
        ref[2 * j] = lvx
        ref[2 * j + 1] = lvy
    ref[6] = y[WZ]
    vmax = 0.0
    for j in range(3):
        vmax = max(vmax, math.sqrt(ref[2 * j] ** 2 + ref[2 * j + 1] ** 2))
    ref[10] = vmax
    for i in range(3):
        if y[OM + i] != 0.0:
            ref[7 + i] = 1.0 if y[OM + i] > 0.0 else -1.0
        else:
            ref[7 + i] = 1.0 if _drive(P, y, inp, i) > 0.0 else -1.0


@jit
def _log_event(t, kind, leg, ev_t, ev_kind, ev_leg, ev_n, ev_counts):
    """Append an event to the ring buffer and count it."""
    cap = ev_t.shape[0]
    if cap > 0:
        k = ev_n[0] % cap
        ev_t[k] = t
        ev_kind[k] = kind
        ev_leg[k] = leg
    ev_n[0] += 1
    ev_counts[kind] += 1


@jit
def _seed_twist(P, y, ub0, ub1, wz, eps):
    """Set a body twist direction (ub0, ub1, wz) scaled so the fastest leg moves at eps."""
    vmax = 0.0
    for j in range(3):
        lvx = ub0 - wz * P[I_LEG + 2 * j + 1]
        lvy = ub1 + wz * P[I_LEG + 2 * j]
        vmax = max(vmax, math.sqrt(lvx * lvx + lvy * lvy))
    if vmax <= 0.0:
        return
    k = eps / vmax
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    bx = k * ub0
    by = k * ub1
    y[VX] = cp * bx - sp * by
    y[VY] = sp * bx + cp * by
    y[WZ] = k * wz


@jit
def _start_from_rest(P, y, ist, aux, kind, u):
    """Leave rest along the impending twist u of the gauge (scaled coordinates)."""
    eps = _SEED * aux[A_VSCALE]
    L = P[I_LSCALE]
    if kind >= 0:
        j = kind
        ist[I_MODE] = PIVOT_A + j
        cp = math.cos(y[PSI])
        sp = math.sin(y[PSI])
        xj = P[I_LEG + 2 * j]
        yj = P[I_LEG + 2 * j + 1]
        aux[A_PIV] = y[X] + cp * xj - sp * yj
        aux[A_PIV + 1] = y[Y] + sp * xj + cp * yj
        _seed_twist(P, y, u[0], u[1], u[2] / L, eps)
        _project_pivot(P, PIVOT_A + j, y, aux)
    else:
        ist[I_MODE] = SLIDE
        _seed_twist(P, y, u[0], u[1], u[2] / L, eps)


@jit
def _dynamic_start(P, c, W, fr, u, gw):
    """
    Start from rest by Gauss's principle with Coulomb friction; returns the kind.

    At rest the accelerations a (scaled coordinates (ax, ay, L aw)) minimise the
    strictly convex F(a) = a.Ms a / 2 - Ws.a + sum_j c_j |J_j a|, with Ms =
    diag(Mh, Mh, Iz / L^2) and Ws = (Fx, Fy, Mz / L); the leg accelerations J_j a
    give the directions in which the legs start, the minimiser is unique and
    every leg force satisfies Coulomb's law.  Either a pivot about leg j solves
    it (its required force fits in c_j: the minimiser lies on that kink), or
    all three legs slide and Newton's method on the smooth F finds it.  u
    receives the direction of a.  Returns 0..2 (pivot leg), -1 (slide) or -2
    (no motion: F is minimal at rest, or undecided at a kink).

    The impending twist of the quasi-static gauge (stick_gauge) picks the start
    almost always, at a fraction of the cost; this is the fallback where that
    start contradicts itself (an event cascade, see advance).
    """
    Mh = P[I_MH]
    Iz = P[I_IROT]
    L = P[I_LSCALE]
    X = P[I_LEGS:I_LEGS + 3]
    Y = P[I_LEGS + 3:I_LEGS + 6]
    for j in range(3):
        xj = P[I_LEG + 2 * j]
        yj = P[I_LEG + 2 * j + 1]
        mp = W[2] - (xj * W[1] - yj * W[0])
        cm = 0.0
        for k in range(3):
            if k != j:
                cm += c[k] * math.hypot(P[I_LEG + 2 * k] - xj, P[I_LEG + 2 * k + 1] - yj)
        if abs(mp) <= cm:
            continue          # the load cannot turn the platform about leg j
        sg = 1.0 if mp > 0.0 else -1.0
        _pivot_rhs(P, j, 0.0, c, W, fr, sg)
        if math.hypot(fr[2 * j], fr[2 * j + 1]) <= c[j]:
            u[0] = sg * yj
            u[1] = -sg * xj
            u[2] = sg * L
            return j
    # all legs slide: Newton's method on F with |v| smoothed to sqrt(|v|^2 + e^2), e
    # shrinking to 1e-12 of the acceleration scale (each level warm-starts the next)
    ms = gw[0:3]
    wv = gw[3:6]
    r = gw[6:9]
    Hm = gw[9:18].reshape((3, 3))
    tr = gw[18:21]
    dd = gw[21:24]
    ms[0] = Mh
    ms[1] = Mh
    ms[2] = Iz / (L * L)
    wv[0] = W[0]
    wv[1] = W[1]
    wv[2] = W[2] / L
    for a in range(3):
        u[a] = wv[a] / ms[a]
    scale = math.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2)
    if scale == 0.0:
        return -2
    e = scale
    for _level in range(13):
        f = _smoothed_gauss(X, Y, c, ms, wv, u, e, r, Hm, True)
        for _it in range(50):
            for a in range(3):
                dd[a] = -r[a]
            if not _solve_dense(Hm, dd, 3):     # Newton step (Hm is recomputed below)
                break
            d0 = dd[0]
            d1 = dd[1]
            d2 = dd[2]
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= 1e-15 * scale:
                break
            step = 1.0
            ft = f
            for _ls in range(60):
                tr[0] = u[0] + step * d0
                tr[1] = u[1] + step * d1
                tr[2] = u[2] + step * d2
                ft = _smoothed_gauss(X, Y, c, ms, wv, tr, e, r, Hm, False)
                if ft <= f:
                    break
                step *= 0.5
            if ft > f:
                break         # no descent left: at the minimum to rounding
            u[0] = tr[0]
            u[1] = tr[1]
            u[2] = tr[2]
            f = _smoothed_gauss(X, Y, c, ms, wv, u, e, r, Hm, True)
        e *= 0.1
    if f >= 0.0:
        return -2             # F(0) = 0 is the minimum: the platform stays at rest
    for j in range(3):
        if math.hypot(u[0] - u[2] * Y[j], u[1] + u[2] * X[j]) <= 1e-9 * scale:
            return -2         # at a kink the pivot test rejected: undecided
    return -1


@jit
def _smoothed_gauss(X, Y, c, ms, wv, u, e, r, Hm, derivs):
    """F(u) of _dynamic_start, |v| -> sqrt(|v|^2 + e^2); with derivs its gradient r, Hessian Hm."""
    f = 0.0
    for a in range(3):
        f += 0.5 * ms[a] * u[a] * u[a] - wv[a] * u[a]
    if derivs:
        for a in range(3):
            r[a] = ms[a] * u[a] - wv[a]
            for b in range(3):
                Hm[a, b] = 0.0
            Hm[a, a] = ms[a]
    for j in range(3):
        vx = u[0] - u[2] * Y[j]
        vy = u[1] + u[2] * X[j]
        sp = math.sqrt(vx * vx + vy * vy + e * e)
        f += c[j] * sp
        if not derivs:
            continue
        # J_j = [[1, 0, -Y_j], [0, 1, X_j]]; d sp / d v = v / sp
        gx = c[j] * vx / sp
        gy = c[j] * vy / sp
        r[0] += gx
        r[1] += gy
        r[2] += -Y[j] * gx + X[j] * gy
        k = c[j] / sp
        hxx = k * (1.0 - vx * vx / (sp * sp))
        hxy = -k * vx * vy / (sp * sp)
        hyy = k * (1.0 - vy * vy / (sp * sp))
        Hm[0, 0] += hxx
        Hm[0, 1] += hxy
        Hm[1, 1] += hyy
        Hm[0, 2] += -Y[j] * hxx + X[j] * hxy
        Hm[1, 2] += -Y[j] * hxy + X[j] * hyy
        Hm[2, 2] += Y[j] * Y[j] * hxx - 2.0 * X[j] * Y[j] * hxy + X[j] * X[j] * hyy
    if derivs:
        Hm[1, 0] = Hm[0, 1]
        Hm[2, 0] = Hm[0, 2]
        Hm[2, 1] = Hm[1, 2]
    return f


@jit
def _rest(P, y, ist, inp, aux, t, evlog, ev_t, ev_kind, ev_leg, ev_n, ev_counts,
          s, fz, n, N, c, W, al, u_tmp, f_tmp, gw):
    """Bring the platform to rest: it sticks, or starts again at once (locomotion)."""
    y[VX] = 0.0
    y[VY] = 0.0
    y[WZ] = 0.0
    _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
    phi, kind = stick_gauge(P, W, c, aux[A_WARM:A_WARM + 3], u_tmp, f_tmp, gw)
    if phi < 1.0:
        ist[I_MODE] = STUCK
        if evlog:
            _log_event(t, EV_STICK, -1, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
    else:
        for a in range(3):
            aux[A_WARM + a] = u_tmp[a]
        _start_from_rest(P, y, ist, aux, kind, u_tmp)
        if evlog:
            _log_event(t, EV_REVERSE, kind, ev_t, ev_kind, ev_leg, ev_n, ev_counts)


@jit
def _slip_leg(P, y, ist, aux, j, c, W):
    """
    Leg j (at rest while the body moves) cannot hold: start it sliding.

    Its direction d solves (lam I + c_j G) d = b (friction.slip_direction) with
    G = J_j M^-1 J_j^T and b the leg's acceleration without its own friction;
    the leg is given a seed velocity along d.
    """
    Mh = P[I_MH]
    Iz = P[I_IROT]
    cp = math.cos(y[PSI])
    sp = math.sin(y[PSI])
    vbx = cp * y[VX] + sp * y[VY]
    vby = -sp * y[VX] + cp * y[VY]
    wz = y[WZ]
    xj = P[I_LEG + 2 * j]
    yj = P[I_LEG + 2 * j + 1]
    Fx = W[0]
    Fy = W[1]
    Mz = W[2]
    for k in range(3):
        if k == j:
            continue
        xk = P[I_LEG + 2 * k]
        yk = P[I_LEG + 2 * k + 1]
        lvx = vbx - wz * yk
        lvy = vby + wz * xk
        spd = math.sqrt(lvx * lvx + lvy * lvy)
        if spd > 0.0:
            fx = -c[k] * lvx / spd
            fy = -c[k] * lvy / spd
            Fx += fx
            Fy += fy
            Mz += xk * fy - yk * fx
    ax = Fx / Mh
    ay = Fy / Mh
    aw = Mz / Iz
    b0 = ax - aw * yj - wz * wz * xj
    b1 = ay + aw * xj - wz * wz * yj
    g00 = 1.0 / Mh + yj * yj / Iz
    g01 = -xj * yj / Iz
    g11 = 1.0 / Mh + xj * xj / Iz
    d0, d1, lam = slip_direction(g00, g01, g11, b0, b1, c[j])
    # give leg j (at rest) the seed velocity eps along d: a translation of the
    # body by eps d (the other legs, which move, change negligibly).  The seed
    # must stand well above the rounding of the body velocity (the state holds
    # world velocities of the moving legs' size), else its direction is noise.
    vmax = 0.0
    for k in range(3):
        lvx, lvy = _leg_velocity(P, y, k)
        vmax = max(vmax, math.sqrt(lvx * lvx + lvy * lvy))
    eps = max(_SEED * aux[A_VSCALE], _SEED_MOVING * vmax)
    y[VX] += eps * (cp * d0 - sp * d1)
    y[VY] += eps * (sp * d0 + cp * d1)
    ist[I_MODE] = SLIDE


@jit
def _resolve(P, y, ist, inp, aux, t, h, g, ref, ev_t, ev_kind, ev_leg, ev_n, ev_counts,
             dy, s, fz, n, N, c, W, al, fr, u_tmp, f_tmp, gw):
    """Choose the new state after the guards in g fired (g <= 0)."""
    mode = ist[I_MODE]
    if g[G_TIP] <= 0.0 and mode != TIPPED:
        _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
        wsum = abs(N[0]) + abs(N[1]) + abs(N[2]) + 1e-300
        hop = max(N[0], max(N[1], N[2])) <= 1e-6 * wsum
        ist[I_MODE] = TIPPED
        ist[I_TIPKIND] = 2 if hop else 1
        y[VX] = 0.0
        y[VY] = 0.0
        y[WZ] = 0.0
        jmin = 0
        for j in range(3):
            if N[j] < N[jmin]:
                jmin = j
        _log_event(t, EV_HOP if hop else EV_TIP, jmin, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
        mode = TIPPED
    if ist[I_INPUT] == INPUT_VOLTAGE:
        for i in range(3):
            if g[G_MOT + i] <= 0.0 and ist[I_STUCK + i] == 0:
                y[OM + i] = 0.0
                if abs(_drive(P, y, inp, i)) <= P[I_C]:
                    ist[I_STUCK + i] = 1
                _log_event(t, EV_MOTOR_STOP, i, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
    if mode == TIPPED:
        return
    if mode == STUCK:
        if g[G_STICK] <= 0.0:
            _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
            phi, kind = stick_gauge(P, W, c, aux[A_WARM:A_WARM + 3], u_tmp, f_tmp, gw)
            if phi >= 1.0:
                for a in range(3):
                    aux[A_WARM + a] = u_tmp[a]
                _start_from_rest(P, y, ist, aux, kind, u_tmp)
                _log_event(t, EV_SLIP, kind, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
        return
    if mode == SLIDE:
        fired = False
        for j in range(3):
            if g[G_LEG + j] <= 0.0:
                fired = True
        if not fired:
            return
        vref = ref[10]   # leg speeds and one step's velocity change at the step start
        nstop = 0
        jstop = -1
        for j in range(3):
            # at rest: slow, and slowing down (a leg that has just started from rest
            # is as slow, but speeding up: it must not be stopped again)
            lvx, lvy = _leg_velocity(P, y, j)
            sp_now = math.sqrt(lvx * lvx + lvy * lvy)
            sp_ref = math.sqrt(ref[2 * j] ** 2 + ref[2 * j + 1] ** 2)
            if sp_now <= _STOP_TOL * vref and sp_now <= sp_ref:
                nstop += 1
                jstop = j
        if nstop >= 2:
            _rest(P, y, ist, inp, aux, t, True, ev_t, ev_kind, ev_leg, ev_n, ev_counts,
                  s, fz, n, N, c, W, al, u_tmp, f_tmp, gw)
        elif nstop == 1:
            j = jstop
            # the leg is at rest: remove its residual velocity (pivot twist)
            cp = math.cos(y[PSI])
            sp = math.sin(y[PSI])
            xj = P[I_LEG + 2 * j]
            yj = P[I_LEG + 2 * j + 1]
            aux[A_PIV] = y[X] + cp * xj - sp * yj
            aux[A_PIV + 1] = y[Y] + sp * xj + cp * yj
            _project_pivot(P, PIVOT_A + j, y, aux)
            _deriv(P, PIVOT_A + j, y, ist, inp, dy, s, fz, n, N, c, W, al, fr,
                   gw[GAUGE_WORK - DERIV_WORK:])
            fj = math.sqrt(fr[2 * j] ** 2 + fr[2 * j + 1] ** 2)
            if fj <= c[j]:
                ist[I_MODE] = PIVOT_A + j
                _log_event(t, EV_PIVOT, j, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
            else:
                _slip_leg(P, y, ist, aux, j, c, W)
                _log_event(t, EV_LEG_SLIP, j, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
        return
    # pivot about leg j
    j = mode - PIVOT_A
    if g[G_REV] <= 0.0:
        _rest(P, y, ist, inp, aux, t, True, ev_t, ev_kind, ev_leg, ev_n, ev_counts,
              s, fz, n, N, c, W, al, u_tmp, f_tmp, gw)
    elif g[G_STICK] <= 0.0:
        _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
        _slip_leg(P, y, ist, aux, j, c, W)
        _log_event(t, EV_PIVOT_SLIP, j, ev_t, ev_kind, ev_leg, ev_n, ev_counts)


@jit
def _hermite(t, h, p0, v0, p1, v1):
    """Cubic Hermite interpolation at t in [0, h]."""
    s = t / h
    s2 = s * s
    s3 = s2 * s
    return ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * v0
            + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * v1)


@jit
def _log_cycles(y0, y1, h, t0, ist, aux, cyc, cyc_n):
    """Record the pose each time the reference motor completes a revolution."""
    i = ist[I_REF]
    if i < 0 or h <= 0.0:
        return
    base = aux[A_CYC_BASE]
    sg = 1.0 if y1[OM + i] + y0[OM + i] >= 0.0 else -1.0
    a1 = sg * (y1[TH + i] - base)
    while a1 >= aux[A_CYC_NEXT]:
        target = aux[A_CYC_NEXT]
        a0 = sg * (y0[TH + i] - base)
        w0 = sg * y0[OM + i]
        w1 = sg * y1[OM + i]
        tau = h * (target - a0) / (a1 - a0) if a1 > a0 else h
        for _ in range(30):
            f = _hermite(tau, h, a0, w0, a1, w1) - target
            s = tau / h
            df = ((6 * s * s - 6 * s) * a0 / h + (3 * s * s - 4 * s + 1) * w0
                  + (-6 * s * s + 6 * s) * a1 / h + (3 * s * s - 2 * s) * w1)
            if df == 0.0:
                break
            step = f / df
            tau = min(max(tau - step, 0.0), h)
            if abs(step) <= 1e-15 * h:
                break
        k = cyc_n[0]
        if k < cyc.shape[0]:
            cyc[k, 0] = t0 + tau
            for a in range(3):
                cyc[k, 1 + a] = _hermite(tau, h, y0[a], y0[VX + a], y1[a], y1[VX + a])
        cyc_n[0] += 1
        aux[A_CYC_NEXT] += 2.0 * math.pi


@jit
def _motor_guards(P, mode, y0, tau, ist, inp, aux, wk, u_tmp, f_tmp, gw):
    """
    Evaluate the guards that depend on the motors alone, tau after y0.

    Returns (contact guard, stick margin).

    Normal forces and the load do not depend on the platform's own motion,
    so these guards can be checked inside a step cheaply (see advance).
    """
    s = wk[0, :3]
    fz = wk[1, :3]
    n = wk[2, :3]
    N = wk[3, :3]
    c = wk[5, :3]
    W = wk[6, :3]
    th = wk[7, :3]
    om = wk[8, :3]
    al = wk[9, :3]
    _motor_at(P, y0, ist, inp, tau, th, om, al)
    _platform_loads(P, th, om, al, s, fz, n, N, c, W)
    wsum = N[0] + N[1] + N[2]
    g_tip = min(N[0], min(N[1], N[2])) / (abs(wsum) + 1e-300)
    g_stick = 1.0
    if mode == STUCK:
        phi, _kind = stick_gauge(P, W, c, aux[A_WARM:A_WARM + 3], u_tmp, f_tmp, gw)
        g_stick = 1.0 - phi
    return g_tip, g_stick


@jit
def _interior_dip(a, b, c):
    """
    Fraction in (0, 1) where a guard sampled a, b, c at 0, 1/2, 1 may dip to <= 0 inside.

    Returns -1 if the parabola through the samples stays positive; the caller
    checks the guard there (a window shorter than a step must not be missed).
    """
    if b <= 0.0:
        return 0.5
    A = 2.0 * a - 4.0 * b + 2.0 * c
    B = -3.0 * a + 4.0 * b - c
    if A <= 0.0:
        return -1.0
    ts = -B / (2.0 * A)
    if not (0.0 < ts < 1.0):
        return -1.0
    if a + B * ts + A * ts * ts <= 0.0:
        return ts
    return -1.0


@jit
def _emit_samples(y0, y1, h, t0, smp_t, smp_out, smp_n):
    """
    Fill the samples in (t0, t0 + h] by dense output.

    Cubic Hermite on positions and angles (from their rates), linear on
    rates and work integrals.
    """
    if h <= 0.0:
        return
    while smp_n[0] < smp_t.shape[0] and smp_t[smp_n[0]] <= t0 + h:
        k = smp_n[0]
        tau = min(max(smp_t[k] - t0, 0.0), h)
        w = tau / h
        for a in range(3):
            smp_out[k, X + a] = _hermite(tau, h, y0[X + a], y0[VX + a], y1[X + a], y1[VX + a])
            smp_out[k, VX + a] = (1.0 - w) * y0[VX + a] + w * y1[VX + a]
            smp_out[k, TH + a] = _hermite(tau, h, y0[TH + a], y0[OM + a], y1[TH + a],
                                          y1[OM + a])
            smp_out[k, OM + a] = (1.0 - w) * y0[OM + a] + w * y1[OM + a]
        smp_out[k, EAPP] = (1.0 - w) * y0[EAPP] + w * y1[EAPP]
        smp_out[k, EFRIC] = (1.0 - w) * y0[EFRIC] + w * y1[EFRIC]
        smp_n[0] += 1


@jit
def _quiet(y, ist, inp):
    """Tell whether nothing can change: platform at rest or tipped, motors not moving."""
    if ist[I_MODE] != STUCK and ist[I_MODE] != TIPPED:
        return False
    for i in range(3):
        if ist[I_INPUT] == INPUT_IDEAL:
            if y[OM + i] != 0.0 or inp[i] != 0.0:
                return False
        elif ist[I_STUCK + i] == 0:
            return False
    return True


@jit
def _last_good_step(P, mode, y, lo, hi, ist, inp, aux, y1, yt, wk, ref, rw):
    """Largest step in [lo, hi) that the integrator can take (bisection); state into y1."""
    h = hi - lo if hi > lo else hi
    if lo > 0.0:
        if not _step(P, mode, y, lo, ist, inp, aux, y1, wk, ref, rw):
            lo = 0.0
    good = lo
    for _ in range(200):
        if hi - good <= 1e-13 * h:
            break
        mid = 0.5 * (good + hi)
        if _step(P, mode, y, mid, ist, inp, aux, yt, wk, ref, rw):
            good = mid
            for a in range(NY):
                y1[a] = yt[a]
        else:
            hi = mid
    return good


N_WS = 500   # size of the kernel workspace (see advance)


def new_workspace():
    """Workspace vector for :func:`advance` (reused across calls: no allocation per call)."""
    return np.zeros(N_WS)


@jit
def advance(P, y, ist, aux, inp, t_end, ev_t, ev_kind, ev_leg, ev_n, ev_counts, cyc, cyc_n,
            ws, smp_t, smp_out, smp_n):
    """
    Integrate the platform in place from aux[A_T] to t_end; return a status code.

    Inputs inp (9,): motor accelerations [rad/s^2] (ideal speeds; the rest 0)
    or voltages V, V_s, V_c [V] of D, E, F (the angle-locked terms in inp[3:9]).
    Events go to the ring buffer (ev_t, ev_kind, ev_leg) with totals in ev_n
    and per-kind counts in ev_counts; revolutions of motor ist[I_REF] to cyc.
    ws: workspace from new_workspace().  Sample times smp_t (increasing, may be
    empty) are filled into smp_out[k] by dense output within the steps, from
    index smp_n[0] on (so sampling does not shorten the steps).
    """
    y1 = ws[0:14]
    k1 = ws[14:28]
    yt = ws[28:42]
    ylo = ws[42:56]
    dyt = ws[56:70]
    s = ws[70:73]
    fz = ws[73:76]
    n = ws[76:79]
    N = ws[79:82]
    c = ws[82:85]
    W = ws[85:88]
    al = ws[88:91]
    fr = ws[91:97]
    u_tmp = ws[97:100]
    f_tmp = ws[100:106]
    ref = ws[106:118]
    g0 = ws[118:127]
    g1 = ws[127:136]
    gt = ws[136:145]
    glo = ws[145:154]
    ut0 = ws[154:157]
    dut = ws[157:160]
    Jdum = ws[160:169].reshape((3, 3))
    wk = ws[169:249].reshape((10, 8))
    rw = ws[249:249 + N_RW]
    gw = ws[249 + N_RW:249 + N_RW + GAUGE_WORK]
    for q in range(106, 118):
        ref[q - 106] = 0.0
    # motors that were stuck may start under a new voltage
    if ist[I_INPUT] == INPUT_VOLTAGE:
        for i in range(3):
            if ist[I_STUCK + i] != 0 and abs(_drive(P, y, inp, i)) > P[I_C]:
                ist[I_STUCK + i] = 0
                y[OM + i] = 0.0
                _log_event(aux[A_T], EV_MOTOR_START, i, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
    stalls = 0
    cascades = 0         # event cascades resolved without progress since (see below)
    need_check = True
    have_g = False
    prev_t = -math.inf
    fresh = False        # a resolution just seeded velocities: no stop test this step
    prev_s1 = ws[169 + 80 + N_RW + GAUGE_WORK:169 + 80 + N_RW + GAUGE_WORK + 3]
    while aux[A_T] < t_end:
        t0 = aux[A_T]
        if stalls > STALL_LIMIT:
            # An event cascade: the resolution and the stop test disagree at this instant,
            # so time no longer advances.  Seen where the platform creeps from rest at the
            # friction limit: the impending twist of the quasi-static gauge says "pivot",
            # the pivot needs more than its leg's friction, and the slide it resolves to
            # stops again at once.  Start from rest by Gauss's principle instead (the
            # exact Coulomb start, _dynamic_start): at rest if it says so, and a start
            # it cannot decide cascades again, towards the error below.
            cascades += 1
            if cascades > CASCADE_LIMIT:
                ist[I_STATUS] = STATUS_ZENO
                return STATUS_ZENO
            y[VX] = 0.0
            y[VY] = 0.0
            y[WZ] = 0.0
            _loads(P, y, ist, inp, s, fz, n, N, c, W, al)
            kind = _dynamic_start(P, c, W, fr, u_tmp, gw)
            if kind == -2:
                ist[I_MODE] = STUCK
            else:
                _start_from_rest(P, y, ist, aux, kind, u_tmp)
            fresh = True
            _log_event(t0, EV_CASCADE, kind, ev_t, ev_kind, ev_leg, ev_n, ev_counts)
            stalls = 0
            have_g = False
            need_check = True
        if _quiet(y, ist, inp):
            while smp_n[0] < smp_t.shape[0] and smp_t[smp_n[0]] <= t_end:
                for a in range(NY):
                    smp_out[smp_n[0], a] = y[a]
                smp_n[0] += 1
            aux[A_T] = t_end
            break
        mode = ist[I_MODE]
        wmax = 0.0
        for i in range(3):
            wmax = max(wmax, abs(y[OM + i]))
        h = aux[A_HMAX]
        if wmax > 0.0:
            h = min(h, 2.0 * math.pi / (aux[A_SPC] * wmax))
        if mode == STUCK or mode == TIPPED:
            h *= STUCK_STRIDE
        h_full = h           # the step before it is shortened to meet an event
        if t_end - t0 < h:
            h = t_end - t0
        _set_reference(P, mode, y, ist, inp, ref)
        reuse = have_g
        have_g = False
        if reuse:
            # the guards at the end of the last step hold here; only the sign-change
            # guards are re-based on this step's reference values
            for k in range(NG):
                g0[k] = g1[k]
            if mode == SLIDE:
                for j in range(3):
                    g0[G_LEG + j] = ref[2 * j] ** 2 + ref[2 * j + 1] ** 2
            elif PIVOT_A <= mode <= PIVOT_C:
                g0[G_REV] = y[WZ] * ref[6]
            if ist[I_INPUT] == INPUT_VOLTAGE:
                for i in range(3):
                    if ist[I_STUCK + i] == 0:
                        g0[G_MOT + i] = y[OM + i] * ref[7 + i]
        else:
            _guards(P, mode, y, ist, inp, aux, ref, g0, k1, s, fz, n, N, c, W, al, fr,
                    u_tmp, f_tmp, gw)
        if mode == STUCK and g0[G_STICK] > 0.0:
            for a in range(3):
                aux[A_WARM + a] = u_tmp[a]
        if need_check:
            # a state that does not hold at the step start switches at once
            fire = False
            for k in range(NG):
                if g0[k] <= 0.0 and k != G_REV and not (G_LEG <= k < G_LEG + 3) \
                        and not (G_MOT <= k < G_MOT + 3):
                    fire = True
            if fire:
                for q in range(3):
                    g0[G_LEG + q] = 1.0
                    g0[G_MOT + q] = 1.0
                g0[G_REV] = 1.0
                _resolve(P, y, ist, inp, aux, t0, h, g0, ref, ev_t, ev_kind, ev_leg, ev_n,
                         ev_counts, dyt, s, fz, n, N, c, W, al, fr, u_tmp, f_tmp, gw)
                fresh = True
                stalls += 1
                continue
        ref[11] = 0.0
        if mode == SLIDE:
            _body_twist(y, ut0)
            if h * _friction_stiffness(P, ut0, c) > STIFF_RK4:
                ref[11] = 1.0
                h = min(h * RADAU_STRIDE, t_end - t0)
        if mode == SLIDE:
            # Aim each step at the next leg stop predicted from the leg's velocity
            # and acceleration, never across it: the iteration converges like
            # Newton's method on the stop time; a leg whose speed is below STOP_SPEED
            # of one step's velocity change has stopped.
            _body_twist(y, ut0)
            _slide_rhs(P, ut0, c, W, dut, Jdum, False, fr, ref)
            stopped = False
            h_nom = h
            quad = reuse and t0 > prev_t   # last step accepted in this state: rates known
            for j in range(3):
                xj = P[I_LEG + 2 * j]
                yj = P[I_LEG + 2 * j + 1]
                ajx = dut[0] - dut[2] * yj
                ajy = dut[1] + dut[2] * xj
                vjx = ref[2 * j]
                vjy = ref[2 * j + 1]
                sv = math.sqrt(vjx * vjx + vjy * vjy)
                sa = math.sqrt(ajx * ajx + ajy * ajy)
                ref[10] = max(ref[10], sa * h_nom)
                va = vjx * ajx + vjy * ajy
                # speed along the track: s' = a . v / |v|, s'' from the last step
                s1 = va / sv if sv > 0.0 else 0.0
                s2 = (s1 - prev_s1[j]) / (t0 - prev_t) if quad else 0.0
                prev_s1[j] = s1
                if va < 0.0 and sv <= STOP_SPEED * sa * h_nom and not fresh:
                    stopped = True
                elif va < 0.0:
                    tau = -sv / s1
                    err = tau * wmax      # error of the linear prediction ~ tau omega
                    disc = s1 * s1 - 2.0 * s2 * sv
                    if quad and disc >= 0.0:
                        tau = 2.0 * sv / (-s1 + math.sqrt(disc))
                        err = err * err   # the quadratic one errs by ~ (tau omega)^2
                    if tau < h:
                        # stay short of the predicted stop by the prediction's error
                        h = tau * max(0.5, min(STOP_AIM, 1.0 - err))
            prev_t = t0
            if ref[11] == 0.0 and not stopped:
                # the stiffness test above holds at the step start; a leg that slows
                # down within the step ends it stiffer (the rate grows as 1/|v_j|)
                lam_end = 0.0
                for j in range(3):
                    if prev_s1[j] < 0.0:
                        v_end = math.sqrt(ref[2 * j] ** 2 + ref[2 * j + 1] ** 2) + \
                            prev_s1[j] * h
                        lam_end = max(lam_end, _leg_decay(P, c, j, v_end))
                if h * lam_end > STIFF_RK4:
                    ref[11] = 1.0
            if stopped:
                for k in range(NG):
                    g0[k] = 1.0
                for j in range(3):
                    g0[G_LEG + j] = 0.0
                _resolve(P, y, ist, inp, aux, t0, h_nom, g0, ref, ev_t, ev_kind, ev_leg, ev_n,
                         ev_counts, dyt, s, fz, n, N, c, W, al, fr, u_tmp, f_tmp, gw)
                need_check = True
                fresh = True
                stalls += 1
                continue
        ok = _step(P, mode, y, h, ist, inp, aux, y1, wk, ref, rw)
        forced = False
        if not ok:
            # The implicit step has no solution across a friction reversal (a leg
            # stops inside the step): take the last step that exists, which ends
            # at the stop to ~1e-13 of the step, and resolve it as a stop.
            h = _last_good_step(P, mode, y, 0.0, h, ist, inp, aux, y1, yt, wk, ref, rw)
            if h <= 0.0:
                ist[I_STATUS] = STATUS_NONFINITE
                return STATUS_NONFINITE
            forced = True
        _guards(P, mode, y1, ist, inp, aux, ref, g1, dyt, s, fz, n, N, c, W, al, fr,
                u_tmp, f_tmp, gw)
        if mode != TIPPED and not forced:
            # a motor-driven guard may dip below zero and recover within the step
            gmt, gms = _motor_guards(P, mode, y, 0.5 * h, ist, inp, aux, wk, u_tmp, f_tmp, gw)
            split = 2.0
            if g0[G_TIP] > 0.0 and g1[G_TIP] > 0.0:
                ts = _interior_dip(g0[G_TIP], gmt, g1[G_TIP])
                if ts > 0.0:
                    split = ts
            if mode == STUCK and g0[G_STICK] > 0.0 and g1[G_STICK] > 0.0:
                ts = _interior_dip(g0[G_STICK], gms, g1[G_STICK])
                if 0.0 < ts < split:
                    split = ts
            if split < 1.0:
                gmt, gms = _motor_guards(P, mode, y, split * h, ist, inp, aux, wk, u_tmp, f_tmp,
                                         gw)
                if gmt <= 0.0 or gms <= 0.0:
                    # the window is real: end the step there, the root finder takes over
                    h = split * h
                    if not _step(P, mode, y, h, ist, inp, aux, y1, wk, ref, rw):
                        h = _last_good_step(P, mode, y, 0.0, h, ist, inp, aux, y1, yt, wk,
                                            ref, rw)
                        forced = True
                    _guards(P, mode, y1, ist, inp, aux, ref, g1, dyt, s, fz, n, N, c, W, al,
                            fr, u_tmp, f_tmp, gw)
        first = -1
        best = 2.0
        for k in range(NG):
            if g0[k] > 0.0 and g1[k] <= 0.0:
                frac = g0[k] / (g0[k] - g1[k])
                if frac < best:
                    best = frac
                    first = k
        if first < 0 and not forced:
            _emit_samples(y, y1, h, t0, smp_t, smp_out, smp_n)
            _log_cycles(y, y1, h, t0, ist, aux, cyc, cyc_n)
            for a in range(NY):
                y[a] = y1[a]
            aux[A_T] = t0 + h
            if not math.isfinite(y[X] + y[Y] + y[PSI] + y[VX] + y[VY] + y[WZ]):
                ist[I_STATUS] = STATUS_NONFINITE
                return STATUS_NONFINITE
            need_check = False
            have_g = True
            if h > STALL_STEP * h_full:
                # time advances: no cascade (steps aimed at a predicted stop that shrink
                # to nothing, repeated after each event, are one)
                stalls = 0
                cascades = 0
            else:
                stalls += 1
            fresh = False
            continue
        hi = h
        if first >= 0:
            # locate the earliest root by Illinois on the step length
            lo = 0.0
            for a in range(NG):
                glo[a] = g0[a]
            k = first
            side = 0
            wlo = 1.0
            whi = 1.0
            hi_ok = True
            lo_stop = False
            w_mark = hi - lo
            for it in range(ROOT_ITERS):
                if hi - lo <= 1e-13 * h:
                    break
                if mode == SLIDE and k < 3 and lo > 0.0:
                    # a leg stop: the lower bracket already has the leg at rest (slow,
                    # and slower than at the step start: a leg that has just started
                    # from rest is as slow, but its stop lies ahead)
                    lvx, lvy = _leg_velocity(P, ylo, k)
                    sp_lo = math.sqrt(lvx * lvx + lvy * lvy)
                    if sp_lo <= STOP_SPEED * ref[10] and \
                            sp_lo <= math.sqrt(ref[2 * k] ** 2 + ref[2 * k + 1] ** 2):
                        lo_stop = True
                        break
                a_lo = wlo * glo[k]
                a_hi = whi * g1[k]
                tau = (lo * a_hi - hi * a_lo) / (a_hi - a_lo) if hi_ok else 0.5 * (lo + hi)
                if it % 3 == 2:
                    # safeguard: Illinois creeps from one side where the guard spans
                    # orders of magnitude (a guard scaled by a seed velocity, a bent
                    # guard); bisect unless the last three steps halved the bracket
                    if hi - lo > 0.5 * w_mark:
                        tau = 0.5 * (lo + hi)
                    w_mark = hi - lo
                if not (lo < tau < hi):
                    tau = 0.5 * (lo + hi)
                step_ok = _step(P, mode, y, tau, ist, inp, aux, yt, wk, ref, rw)
                crossed = not step_ok
                if step_ok:
                    _guards(P, mode, yt, ist, inp, aux, ref, gt, dyt, s, fz, n, N, c, W, al,
                            fr, u_tmp, f_tmp, gw)
                    for q in range(NG):
                        if g0[q] > 0.0 and gt[q] <= 0.0:
                            crossed = True
                if crossed:
                    hi = tau
                    hi_ok = step_ok
                    if step_ok:
                        for a in range(NG):
                            g1[a] = gt[a]
                    if side == -1:
                        wlo *= 0.5
                    side = -1
                    whi = 1.0
                else:
                    lo = tau
                    for a in range(NY):
                        ylo[a] = yt[a]
                    for a in range(NG):
                        glo[a] = gt[a]
                    if side == 1:
                        whi *= 0.5
                    side = 1
                    wlo = 1.0
                # follow the guard that now crosses earliest in [lo, hi]
                nbest = 2.0
                for q in range(NG):
                    if g0[q] > 0.0 and glo[q] > 0.0 and g1[q] <= 0.0:
                        fq = glo[q] / (glo[q] - g1[q])
                        if fq < nbest:
                            nbest = fq
                            if q != k:
                                k = q
                                wlo = 1.0
                                whi = 1.0
                                side = 0
            forced = False
            if lo_stop:
                hi = lo
                for a in range(NY):
                    y1[a] = ylo[a]
                forced = True
            elif not _step(P, mode, y, hi, ist, inp, aux, y1, wk, ref, rw):
                hi = _last_good_step(P, mode, y, lo, hi, ist, inp, aux, y1, yt, wk, ref, rw)
                if hi <= 0.0:
                    ist[I_STATUS] = STATUS_NONFINITE
                    return STATUS_NONFINITE
                forced = True
            _guards(P, mode, y1, ist, inp, aux, ref, g1, dyt, s, fz, n, N, c, W, al, fr,
                    u_tmp, f_tmp, gw)
        # accept the state just past the root (or at the last step that exists)
        _emit_samples(y, y1, hi, t0, smp_t, smp_out, smp_n)
        _log_cycles(y, y1, hi, t0, ist, aux, cyc, cyc_n)
        for a in range(NY):
            y[a] = y1[a]
        aux[A_T] = t0 + hi
        for q in range(NG):
            if g0[q] <= 0.0:
                g1[q] = 1.0
        if forced and mode == SLIDE:
            for j in range(3):
                g1[G_LEG + j] = 0.0
        _resolve(P, y, ist, inp, aux, aux[A_T], h, g1, ref, ev_t, ev_kind, ev_leg, ev_n,
                 ev_counts, dyt, s, fz, n, N, c, W, al, fr, u_tmp, f_tmp, gw)
        need_check = True
        fresh = True
        if hi <= STALL_STEP * h_full:
            stalls += 1
        else:
            stalls = 0
            cascades = 0
    return STATUS_OK


@jit_alloc
def contact_report(P, y, ist, inp, aux, N_out, f_out, sliding):
    """
    Report normal forces, friction forces on the base (base_link) and sliding flags.

    Stuck: the equal-utilisation distribution of the gauge (friction.py);
    sliding/pivot: Coulomb forces of the moving legs and the force the pivot
    leg supplies.  Returns the gauge phi in the stuck state, else -1.
    """
    dy = np.empty(NY)
    s = np.empty(3)
    fz = np.empty(3)
    n = np.empty(3)
    c = np.empty(3)
    W = np.empty(3)
    al = np.empty(3)
    u_tmp = np.empty(3)
    f_tmp = np.empty(6)
    gw = np.empty(GAUGE_WORK)
    mode = ist[I_MODE]
    _deriv(P, mode, y, ist, inp, dy, s, fz, n, N_out, c, W, al, f_out,
           gw[GAUGE_WORK - DERIV_WORK:])
    phi = -1.0
    for j in range(3):
        sliding[j] = False
    if mode == STUCK:
        phi, _kind = stick_gauge(P, W, c, aux[A_WARM:A_WARM + 3], u_tmp, f_tmp, gw)
        for k in range(6):
            f_out[k] = -f_tmp[k]
    elif mode == SLIDE:
        for j in range(3):
            sliding[j] = True
    elif mode == TIPPED:
        for k in range(6):
            f_out[k] = 0.0
    else:
        for j in range(3):
            sliding[j] = j != mode - PIVOT_A
    return phi


@jit_alloc
def advance_sampled(P, y, ist, aux, inp, times, out, ev_t, ev_kind, ev_leg, ev_n, ev_counts,
                    cyc, cyc_n, ws):
    """Advance to times[-1], filling out[k] with the (dense-output) state at times[k]."""
    done = np.zeros(1, dtype=np.int64)
    while done[0] < times.shape[0] and times[done[0]] <= aux[A_T]:
        for a in range(NY):
            out[done[0], a] = y[a]
        done[0] += 1
    if times.shape[0] == 0:
        return STATUS_OK, 0
    status = advance(P, y, ist, aux, inp, times[times.shape[0] - 1], ev_t, ev_kind, ev_leg,
                     ev_n, ev_counts, cyc, cyc_n, ws, times, out, done)
    return status, done[0]
