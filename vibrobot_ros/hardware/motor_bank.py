"""
Three voltage-driven DC vibration motors (Eq. 10-11) advanced in time, without the platform.

The board emulator's motors, and the hardware bridge's speed estimate where a
board senses no speeds.  Eq. 11 does not depend on the platform's motion, so
the motors can be integrated on their own; the right-hand side is the core's
(:func:`vibrobot_ros.physics.motor.motor_acceleration_on`, with the
parameter vector of :func:`vibrobot_ros.physics.model.build_parameter_vector`),
not a copy of it.

Integration: classical RK4 at a fixed step of at most ``max_step`` (default
20 us, ~290 steps per revolution at 10,000 rpm) on the Coulomb branch the
motor is on at the start of the step.  A motor whose speed crosses zero within
a step is stopped there (speed 0) and sticks while the drive
|(k_T/R) V(theta) - m g r sin(theta)| does not exceed the Coulomb torque c; so a stop
is located to within one step, not to ~1e-13 of a step as the core's guard
functions locate it: ample for a stand-in of a board, and for an estimate.
"""

import math

import numpy as np

from ..physics._jit import jit
from ..physics.model import build_parameter_vector, I_C
from ..physics.motor import motor_acceleration_on, motor_drive, motor_sense, motor_torque

__all__ = ['DEFAULT_MAX_STEP', 'MotorBank']

DEFAULT_MAX_STEP = 2e-5   # s


@jit
def _advance(P, th, om, stuck, V, duration, max_step):
    """
    Advance the three motors by ``duration`` s under constant inputs V (in place).

    V (9,): voltages of D, E, F, then their angle-locked sin and cos terms [V].
    """
    n = max(1, int(math.ceil(duration / max_step)))
    h = duration / n
    for i in range(3):
        t0, w0, v, vs, vc = th[i], om[i], V[i], V[3 + i], V[6 + i]
        for _ in range(n):
            if stuck[i] != 0:
                if abs(motor_drive(P, t0, v, vs, vc)) <= P[I_C]:
                    continue
                stuck[i] = 0
            sense = motor_sense(P, t0, w0, v, vs, vc)
            a1 = motor_acceleration_on(P, t0, w0, v, vs, vc, sense)
            a2 = motor_acceleration_on(P, t0 + 0.5 * h * w0, w0 + 0.5 * h * a1, v, vs, vc,
                                       sense)
            a3 = motor_acceleration_on(P, t0 + 0.5 * h * (w0 + 0.5 * h * a1),
                                       w0 + 0.5 * h * a2, v, vs, vc, sense)
            a4 = motor_acceleration_on(P, t0 + h * (w0 + 0.5 * h * a2), w0 + h * a3, v, vs, vc,
                                       sense)
            t1 = t0 + h * (w0 + h * (a1 + a2 + a3) / 6.0)
            w1 = w0 + h * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
            if w1 * sense < 0.0:    # the speed crossed zero: Coulomb stop within the step
                w1 = 0.0
                if abs(motor_drive(P, t1, v, vs, vc)) <= P[I_C]:
                    stuck[i] = 1
            t0, w0 = t1, w1
        th[i], om[i] = t0, w0


class MotorBank:
    """Motors D, E, F under piecewise-constant inputs; ``advance(dt)`` integrates Eq. 11."""

    def __init__(self, params, max_step=DEFAULT_MAX_STEP):
        if not max_step > 0.0:
            raise ValueError(f'max_step must be > 0, got {max_step!r}')
        self.params = params
        self.max_step = float(max_step)
        self._P = build_parameter_vector(params)
        self.theta = np.zeros(3)
        self.omega = np.zeros(3)
        self._stuck = np.ones(3, dtype=np.int64)
        self.volts = np.zeros(3)
        self.sin_term = np.zeros(3)
        self.cos_term = np.zeros(3)
        self.t = 0.0
        # load (or compile) the kernel now, not at the first real-time step
        _advance(self._P, np.zeros(3), np.zeros(3), np.ones(3, dtype=np.int64), np.zeros(9),
                 self.max_step, self.max_step)

    def reset(self, theta=(0.0, 0.0, 0.0)):
        """Put the motors at rest at the angles ``theta`` [rad], 0 V, time 0."""
        self.theta = np.array(theta, dtype=float)
        self.omega = np.zeros(3)
        self._stuck[:] = 1
        self.volts = np.zeros(3)
        self.sin_term = np.zeros(3)
        self.cos_term = np.zeros(3)
        self.t = 0.0

    def set_voltages(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Set the armature voltages [V] of D, E, F (they hold until the next call).

        Motor i gets volts[i] + sin_term[i] sin(theta_i) + cos_term[i] cos(theta_i).
        """
        arrays = []
        for name, values in (('voltages', volts), ('sin_term', sin_term),
                             ('cos_term', cos_term)):
            a = np.array(values, dtype=float).reshape(-1)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f'{name} must be 3 finite numbers, got {a!r}')
            arrays.append(a)
        self.volts, self.sin_term, self.cos_term = arrays

    def advance(self, duration):
        """Integrate for ``duration`` >= 0 s."""
        if duration < 0.0 or not math.isfinite(duration):
            raise ValueError(f'duration must be finite and >= 0, got {duration!r}')
        if duration > 0.0:
            _advance(self._P, self.theta, self.omega, self._stuck,
                     np.concatenate([self.volts, self.sin_term, self.cos_term]),
                     float(duration), self.max_step)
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
