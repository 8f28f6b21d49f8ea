"""
Three voltage-driven DC vibration motors (Eq. 10-11) advanced in time, without the platform.

The board emulator's motors, and the hardware bridge's speed estimate where a
board senses no speeds.  Eq. 11 does not depend on the platform's motion, so
the motors can be integrated on their own; the right-hand side is the core's
(:func:`vibrobot_ros.physics.motor.motor_acceleration_on`, with the
parameter vector of :func:`vibrobot_ros.physics.model.build_parameter_vector`),
not a copy of it.

Integration: classical RK4 at a fixed step of at most ``max_step`` (default
20 us, ~290 steps per revolution at 10,000 rpm), the three motors side by
side, on the Coulomb branch each motor is on at the start of the step.  A
motor whose speed crosses zero within a step is stopped there (speed 0) and
sticks while the drive |(k_T/R) V(theta) - m g r sin(theta)| does not exceed
the Coulomb torque c; so a Coulomb stop is located to within one step, not to
~1e-13 of a step as the core's guard functions locate it: ample for a
stand-in of a board.

Angle stop (the PWM stage's angle compare, as
:meth:`~vibrobot_ros.physics.simulation.PlatformSimulator.set_angle_stop`):
once motor ``motor`` has turned in the sense ``sense`` to ``angle`` (its
unwrapped angle) every motor gets 0 V, angle-locked terms included, for as
long as the same stop is set.  The step in which the stop motor reaches the
angle is cut there: the fraction of the step is found by regula falsi on the
RK4 step itself to :data:`STOP_TOLERANCE_RAD`, and the rest of the step runs
at 0 V.
"""

import math

import numpy as np

from ..physics._jit import jit
from ..physics.angle_stop import AngleStop, check_stop_spec
from ..physics.model import build_parameter_vector, I_C
from ..physics.motor import motor_acceleration_on, motor_drive, motor_sense, motor_torque

__all__ = ['DEFAULT_MAX_STEP', 'MotorBank', 'STOP_TOLERANCE_RAD']

DEFAULT_MAX_STEP = 2e-5   # s
#: The cut of an angle stop lands this close to the stop angle (or past it by less) [rad].
STOP_TOLERANCE_RAD = 1e-9
_STOP_ITERATIONS = 60


@jit
def _step(P, th, om, stuck, V, h):
    """One RK4 step of length ``h`` of the three motors under the inputs V (in place)."""
    for i in range(3):
        t0, w0, v, vs, vc = th[i], om[i], V[i], V[3 + i], V[6 + i]
        if stuck[i] != 0:
            if abs(motor_drive(P, t0, v, vs, vc)) <= P[I_C]:
                continue
            stuck[i] = 0
        sense = motor_sense(P, t0, w0, v, vs, vc)
        a1 = motor_acceleration_on(P, t0, w0, v, vs, vc, sense)
        a2 = motor_acceleration_on(P, t0 + 0.5 * h * w0, w0 + 0.5 * h * a1, v, vs, vc, sense)
        a3 = motor_acceleration_on(P, t0 + 0.5 * h * (w0 + 0.5 * h * a1), w0 + 0.5 * h * a2,
                                   v, vs, vc, sense)
        a4 = motor_acceleration_on(P, t0 + h * (w0 + 0.5 * h * a2), w0 + h * a3, v, vs, vc,
                                   sense)
        t1 = t0 + h * (w0 + h * (a1 + a2 + a3) / 6.0)
        w1 = w0 + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        if w1 * sense < 0.0:    # the speed crossed zero: Coulomb stop within the step
            w1 = 0.0
            if abs(motor_drive(P, t1, v, vs, vc)) <= P[I_C]:
                stuck[i] = 1
        th[i], om[i] = t1, w1


@jit
def _restore(th, om, stuck, save, save_stuck):
    for i in range(3):
        th[i], om[i], stuck[i] = save[i], save[3 + i], save_stuck[i]


@jit
def _advance(P, th, om, stuck, V, duration, max_step, stop_sense, stop_motor, stop_angle,
             save, save_stuck):
    """
    Advance the motors by ``duration`` s under constant inputs V (in place).

    V (9,): voltages of D, E, F, then their angle-locked sin and cos terms
    [V].  ``stop_sense`` != 0: the angle stop (see the module docstring);
    returns the time into the interval at which it cut (V is then zeroed,
    and ``save[6:9]`` holds the angles at the cut), or -1.  ``save`` (9,)
    and ``save_stuck`` (3,): scratch.
    """
    n = max(1, int(math.ceil(duration / max_step)))
    h = duration / n
    cut_at = -1.0
    for k in range(n):
        if stop_sense == 0.0 or cut_at >= 0.0:
            _step(P, th, om, stuck, V, h)
            continue
        for i in range(3):
            save[i], save[3 + i], save_stuck[i] = th[i], om[i], stuck[i]
        _step(P, th, om, stuck, V, h)
        f1 = stop_sense * (th[stop_motor] - stop_angle)
        if f1 < 0.0:
            continue
        # the stop motor reached the angle within this step: find the fraction of the step
        f0 = stop_sense * (save[stop_motor] - stop_angle)
        lo, hi, f_lo, f_hi = 0.0, 1.0, f0, f1
        side = 0
        for _ in range(_STOP_ITERATIONS):
            if f_hi <= STOP_TOLERANCE_RAD:
                break
            u = lo + (hi - lo) * (-f_lo) / (f_hi - f_lo)
            _restore(th, om, stuck, save, save_stuck)
            _step(P, th, om, stuck, V, h * u)
            f = stop_sense * (th[stop_motor] - stop_angle)
            if f >= 0.0:
                hi, f_hi = u, f
                if side == 1:
                    f_lo *= 0.5     # Illinois: neither end stays put for long
                side = 1
            else:
                lo, f_lo = u, f
                if side == -1:
                    f_hi *= 0.5
                side = -1
        _restore(th, om, stuck, save, save_stuck)
        _step(P, th, om, stuck, V, h * hi)
        cut_at = (k + hi) * h
        for i in range(9):
            V[i] = 0.0
        for i in range(3):
            save[6 + i] = th[i]
            if om[i] == 0.0:    # a motor at rest starts stuck at 0 V; the step frees it
                stuck[i] = 1
        rest = h * (1.0 - hi)
        if rest > 0.0:
            _step(P, th, om, stuck, V, rest)
    return cut_at


class MotorBank:
    """Motors D, E, F under piecewise-constant inputs; ``advance(dt)`` integrates Eq. 11."""

    def __init__(self, params, max_step=DEFAULT_MAX_STEP):
        if not max_step > 0.0:
            raise ValueError(f'max_step must be > 0, got {max_step!r}')
        self.params = params
        self.max_step = float(max_step)
        self._P = build_parameter_vector(params)
        self._inputs = np.zeros(9)
        self._save = np.zeros(9)
        self._save_stuck = np.zeros(3, dtype=np.int64)
        self._stop = AngleStop()
        self.reset()
        # load (or compile) the kernel now, not at the first real-time step
        _advance(self._P, np.zeros(3), np.zeros(3), np.ones(3, dtype=np.int64), np.zeros(9),
                 self.max_step, self.max_step, 1.0, 0, 1.0, self._save, self._save_stuck)

    def reset(self, theta=(0.0, 0.0, 0.0)):
        """Put the motors at rest at the angles ``theta`` [rad], 0 V, no stop, time 0."""
        self.theta = np.array(theta, dtype=float)
        self.omega = np.zeros(3)
        self._stuck = np.ones(3, dtype=np.int64)
        self._inputs[:] = 0.0
        self._stop.clear()
        self.stop_cut = None
        self.t = 0.0

    # the inputs, as views of one array the kernel takes
    @property
    def volts(self):
        """Armature voltages V of D, E, F [V] (0 while an angle stop holds)."""
        return self._inputs[0:3]

    @property
    def sin_term(self):
        """Angle-locked sin(theta) terms [V]."""
        return self._inputs[3:6]

    @property
    def cos_term(self):
        """Angle-locked cos(theta) terms [V]."""
        return self._inputs[6:9]

    def set_voltages(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Set the armature voltages [V] of D, E, F (they hold until the next call).

        Motor i gets volts[i] + sin_term[i] sin(theta_i) + cos_term[i] cos(theta_i);
        0 V while an angle stop holds.  ValueError unless each holds 3 finite numbers.
        """
        arrays = []
        for name, values in (('voltages', volts), ('sin_term', sin_term),
                             ('cos_term', cos_term)):
            a = np.array(values, dtype=float).reshape(-1)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f'{name} must be 3 finite numbers, got {a!r}')
            arrays.append(a)
        self.drive(*arrays)

    def drive(self, volts, sin_term, cos_term):
        """As :meth:`set_voltages` from a trusted source (3 finite floats each; no checks)."""
        inp = self._inputs
        if self._stop.latched:
            inp[:] = 0.0
            return
        inp[0], inp[1], inp[2] = volts
        inp[3], inp[4], inp[5] = sin_term
        inp[6], inp[7], inp[8] = cos_term

    def set_angle_stop(self, stop):
        """
        Set the angle stop ``(sense, motor, angle)`` of the PWM stage, or None (no stop).

        The same stop keeps its state (armed, or holding at 0 V); another one
        is armed afresh, and holds at once if the motor is already at or past
        its angle.  ValueError for an invalid stop.
        """
        if stop is not None:
            spec, reason = check_stop_spec(*stop)
            if reason:
                raise ValueError(reason)
            stop = spec
        if stop != self._stop.spec:
            self._stop.set(stop)
            self.stop_cut = None
            if self._stop.update(self.theta):
                self._cut(self.t)

    def _cut(self, t):
        self._inputs[:] = 0.0
        self.stop_cut = (t, self.theta.copy())
        for i in range(3):
            if self.omega[i] == 0.0:
                self._stuck[i] = 1

    @property
    def angle_stop(self):
        """The angle stop set, or None."""
        return self._stop.spec

    @property
    def angle_stop_latched(self):
        """True while the angle stop holds every motor at 0 V."""
        return self._stop.latched

    def advance(self, duration):
        """Integrate for ``duration`` >= 0 s (cut at the angle stop if it is reached)."""
        if duration < 0.0 or not math.isfinite(duration):
            raise ValueError(f'duration must be finite and >= 0, got {duration!r}')
        if duration == 0.0:
            return
        stop = self._stop
        if stop.armed:
            sense, motor, angle = stop.spec
            cut_at = _advance(self._P, self.theta, self.omega, self._stuck, self._inputs,
                              float(duration), self.max_step, float(sense), int(motor),
                              float(angle), self._save, self._save_stuck)
            if cut_at >= 0.0:
                stop.latch()
                self.stop_cut = (self.t + cut_at, self._save[6:9].copy())
        else:
            _advance(self._P, self.theta, self.omega, self._stuck, self._inputs,
                     float(duration), self.max_step, 0.0, 0, 0.0, self._save, self._save_stuck)
        self.t += duration

    def applied(self):
        """Armature voltages at the present angles, angle-locked terms included [V]."""
        return self.volts + self.sin_term * np.sin(self.theta) + self.cos_term * np.cos(self.theta)

    def torques(self):
        """Electromagnetic torques k_T i of Eq. 10 [N m]."""
        return np.array([motor_torque(self._P, float(w), float(v))
                         for w, v in zip(self.omega, self.applied())])

    def currents(self):
        """Armature currents i = (V - k_T omega)/R of Eq. 10 [A]."""
        m = self.params.motor
        return (self.applied() - m.k_T * self.omega) / m.R
