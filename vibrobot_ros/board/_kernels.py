"""
The board's per-tick arithmetic, compiled with numba (see :mod:`vibrobot_ros.physics._jit`).

:class:`~.firmware.MotorBoard` keeps its state machine in Python and calls
these once per control tick: the revolution-averaged speeds
(:func:`meter_add`), the phase lock (:func:`phase_lock`) and the speed
loop (:func:`speed_loop`).  They work in place on the board's small arrays
and call nothing in other modules (numba's cache checks only this file).
"""

import math

from ..physics._jit import jit

__all__ = ['meter_add', 'phase_lock', 'speed_loop', 'voltage_for_speed']

_TWO_PI = 2.0 * math.pi


@jit
def meter_add(hist, ints, avg, theta, omega, dt):
    """
    Add one tick's sample; update ``avg``, the revolution-averaged speeds [rad/s].

    The eccentric mass's gravity torque (Eq. 11's m g r sin(theta)) ripples
    a voltage-driven motor's speed within every revolution (about +-0.5 % at
    10,000 rpm without the angle-locked compensation); a loop on the
    instantaneous speed would fight that ripple, and the step per cycle
    (Eq. 38-39) depends on the mean speed over a revolution.  Ticks are
    counted as whole numbers, so the arithmetic does not depend on when a
    revolution happens.

    ``hist`` (cap, 3): ring buffer of angles; ``ints``: [count, head, back_D,
    back_E, back_F] (samples held, next slot, and per motor how many samples
    back from the newest the last whole revolution was found).  Per motor:
    omega_avg = 2 pi / (time since the angle was a whole revolution behind),
    the crossing interpolated linearly between two ticks; the sampled speed
    until a revolution is held.
    """
    cap = hist.shape[0]
    head = ints[1]
    for i in range(3):
        hist[head, i] = theta[i]
    newest = head
    ints[1] = (head + 1) % cap
    if ints[0] < cap:
        ints[0] += 1
    n = ints[0]
    for i in range(3):
        th = theta[i]
        avg[i] = omega[i]
        if n < 2:
            continue
        back = min(max(ints[2 + i] + 1, 1), n - 1)
        if abs(th - hist[(newest - back) % cap, i]) >= _TWO_PI:
            while back > 1 and abs(th - hist[(newest - back + 1) % cap, i]) >= _TWO_PI:
                back -= 1
        else:
            while back <= n - 1 and abs(th - hist[(newest - back) % cap, i]) < _TWO_PI:
                back += 1
            if back > n - 1:
                ints[2 + i] = n - 1
                continue
        ints[2 + i] = back
        d0 = th - hist[(newest - back) % cap, i]         # |d0| >= 2 pi
        d1 = th - hist[(newest - back + 1) % cap, i]     # |d1| < 2 pi
        a0, a1 = abs(d0), abs(d1)
        u = (a0 - _TWO_PI) / (a0 - a1) if a0 != a1 else 0.0
        span = (back - u) * dt
        if span > 0.0:
            avg[i] = (_TWO_PI if d0 > 0.0 else -_TWO_PI) / span


@jit
def phase_lock(theta, omega, group, level, authority, tau, errors, slow):
    """
    Phase errors of the group and the leaders' slow-down; return the largest |error|.

    ``group`` (3,): 1 for the motors held together.  With senses s_i the
    phases s_i theta_i should be equal (Fig. 16); error_i = circular mean -
    s_i theta_i wrapped to (-pi, pi]; a motor ahead of the most lagging one
    runs (lag - error_i) / ``tau`` slower, at most ``authority`` x ``level``.
    """
    sx = 0.0
    sy = 0.0
    for i in range(3):
        errors[i] = 0.0
        slow[i] = 0.0
        if group[i]:
            p = theta[i] if omega[i] > 0.0 else -theta[i]
            sx += math.cos(p)
            sy += math.sin(p)
    mean = math.atan2(sy, sx)
    lag = -1e300
    worst = 0.0
    for i in range(3):
        if group[i]:
            p = theta[i] if omega[i] > 0.0 else -theta[i]
            e = mean - p
            e -= _TWO_PI * math.floor((e + math.pi) / _TWO_PI)
            errors[i] = e
            lag = max(lag, e)
            worst = max(worst, abs(e))
    for i in range(3):
        if group[i]:
            slow[i] = min((lag - errors[i]) / tau, authority * level)
    return worst


@jit
def voltage_for_speed(omega, c, k_T, R, b):
    """Voltage whose steady speed (Eq. 11, cycle-averaged) is ``omega`` [V]; 0 for 0."""
    if omega == 0.0:
        return 0.0
    v = (c + (k_T * k_T / R + b) * abs(omega)) * R / k_T
    return v if omega > 0.0 else -v


@jit
def speed_loop(setpoint, avg, slow, volts, terms, integral, kp, ki, dt, step, vlim, v_gravity,
               limit, c, k_T, R, b):
    """
    One step of the speed loop: setpoints [rad/s] to voltages and sin terms [V], in place.

    Feed-forward (Eq. 11's steady state) + PI on the revolution average;
    |V| at most the steady-state voltage of ``limit`` minus the motor's
    phase-lock slow-down (so no overshoot passes the limit), at most
    ``step`` [V] of change per tick; the integrator holds while the output is
    limited in the direction the error pushes; the gravity term
    ``v_gravity`` gets what the voltage leaves of ``vlim``.
    """
    for i in range(3):
        w = setpoint[i]
        if w == 0.0:
            volts[i] = 0.0
            terms[i] = 0.0
            integral[i] = 0.0
            continue
        error = w - avg[i]
        desired = voltage_for_speed(w, c, k_T, R, b) + kp * error + integral[i]
        cap = min(vlim, voltage_for_speed(max(limit - slow[i], 0.0), c, k_T, R, b))
        limited = max(-cap, min(cap, desired))
        v = volts[i] + max(-step, min(step, limited - volts[i]))
        if not (abs(desired - v) > 1e-12 and error * (desired - v) > 0.0):
            integral[i] = max(-vlim, min(vlim, integral[i] + ki * error * dt))
        volts[i] = v
        terms[i] = min(v_gravity, max(vlim - abs(v), 0.0))
