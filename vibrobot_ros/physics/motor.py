"""
DC vibration motor driven by voltage (Eq. 10-11), with Coulomb and viscous friction.

Eq. 11, with the Coulomb term acting against the sense of rotation (the
printed Eq. 11 drops the sign function)::

    J theta'' = -(k_T^2/R) theta' - m g r sin(theta) - c sgn(theta') - b theta' + (k_T/R) V

At rest (theta' = 0) the motor sticks while the drive |(k_T/R) V - m g r sin theta|
does not exceed c, and otherwise starts in the direction of the drive: exact
Coulomb stick-slip, like the legs.  Torque and current follow Eq. 10:
i = (V - k_T theta') / R and T = k_T i.
"""

import math

from ._jit import jit
from .model import I_B, I_C, I_g, I_J, I_KT, I_m, I_R, I_r

__all__ = [
    'applied_voltage', 'gravity_compensation_voltage', 'motor_acceleration',
    'motor_acceleration_on', 'motor_drive', 'motor_sense', 'motor_torque', 'steady_state_speed',
    'time_constant', 'voltage_for_speed',
]


@jit
def applied_voltage(theta, V, Vs, Vc):
    """Armature voltage at shaft angle theta: V + V_s sin(theta) + V_c cos(theta) [V]."""
    if Vs == 0.0 and Vc == 0.0:
        return V
    return V + Vs * math.sin(theta) + Vc * math.cos(theta)


@jit
def motor_drive(P, theta, V, Vs, Vc):
    """Torque available to start the motor from rest: (k_T/R) V(theta) - m g r sin(theta) [N m]."""
    s = math.sin(theta)       # one sine for the gravity torque and the sin term
    drive = P[I_KT] / P[I_R] * (V + Vs * s) - P[I_m] * P[I_g] * P[I_r] * s
    if Vc != 0.0:
        drive += P[I_KT] / P[I_R] * Vc * math.cos(theta)
    return drive


@jit
def motor_sense(P, theta, omega, V, Vs, Vc):
    """Sense (+1/-1) of the Coulomb torque's branch: the rotation's, or the drive's at rest."""
    if omega > 0.0:
        return 1.0
    if omega < 0.0:
        return -1.0
    return 1.0 if motor_drive(P, theta, V, Vs, Vc) > 0.0 else -1.0


@jit
def motor_acceleration_on(P, theta, omega, V, Vs, Vc, sense):
    """Eq. 11 with the Coulomb torque on a fixed branch ``sense`` (within an integration step)."""
    kT = P[I_KT]
    return (motor_drive(P, theta, V, Vs, Vc) - kT * kT / P[I_R] * omega - sense * P[I_C]
            - P[I_B] * omega) / P[I_J]


@jit
def motor_acceleration(P, theta, omega, V, Vs, Vc, stuck):
    """Angular acceleration theta'' of one motor from Eq. 11 [rad/s^2] (0 if stuck)."""
    if stuck:
        return 0.0
    return motor_acceleration_on(P, theta, omega, V, Vs, Vc,
                                 motor_sense(P, theta, omega, V, Vs, Vc))


@jit
def motor_torque(P, omega, V):
    """Electromagnetic torque T = k_T i with i = (V - k_T omega)/R (Eq. 10) [N m]."""
    return P[I_KT] * (V - P[I_KT] * omega) / P[I_R]


def gravity_compensation_voltage(params):
    """
    Angle-locked sin(theta) voltage that cancels Eq. 11's gravity torque [V].

    (k_T/R) V_s sin(theta) = m g r sin(theta) gives V_s = (R/k_T) m g r, the
    same for either sense of rotation (Eq. 11; Table 1-2 values: 0.127 V).
    ``params``: :class:`vibrobot_ros.params.Params` (platform m, g, r and motor).
    """
    p, mo = params.platform, params.motor
    return mo.R / mo.k_T * p.m * p.g * p.r


def steady_state_speed(motor, V):
    """
    Cycle-averaged steady speed of Eq. 11 for a constant voltage V [rad/s].

    The m g r sin(theta) term averages to zero over a revolution, so
    omega = ((k_T/R)|V| - c) / (k_T^2/R + b), signed like V, or 0 below the
    starting voltage.
    """
    drive = motor.k_T / motor.R * abs(V) - motor.c
    if drive <= 0.0:
        return 0.0
    return math.copysign(drive / (motor.k_T ** 2 / motor.R + motor.b), V)


def voltage_for_speed(motor, omega):
    """Voltage whose steady speed (Eq. 11) is omega [V]; 0 for omega = 0."""
    if omega == 0.0:
        return 0.0
    torque = motor.c + (motor.k_T ** 2 / motor.R + motor.b) * abs(omega)
    return math.copysign(torque * motor.R / motor.k_T, omega)


def time_constant(motor):
    """Mechanical time constant J / (k_T^2/R + b) of Eq. 11 linearised [s]."""
    return motor.J / (motor.k_T ** 2 / motor.R + motor.b)
