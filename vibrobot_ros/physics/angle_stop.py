"""
The angle stop of the motor board's PWM stage (ROS-free).

A block of motor revolutions ends at a motor angle (the board's stop phase,
:mod:`vibrobot_ros.board.program`): the board gives its PWM stage an *angle
stop* ``(sense, motor, angle)``, and the stage cuts every motor to 0 V (0
rad/s for ideal speed sources), angle-locked terms included, the instant
motor ``motor`` has turned in the sense ``sense`` (+1 counterclockwise, -1
clockwise) to ``angle`` or past it (its unwrapped shaft angle [rad]) -- an
angle compare, between two control ticks -- and holds them there for as long
as the same stop is set.  Another stop, or none, releases it.  The latch
matters: a motor that coasts to rest may swing back a little (the eccentric
mass's gravity), and must not then be driven again.

:class:`AngleStop` is that latch; the physics core
(:class:`~vibrobot_ros.physics.simulation.PlatformSimulator`, which finds
the crossing within its integration) and the board emulator's motors use it.
"""

import math
import numbers

__all__ = ['AngleStop', 'check_stop_spec', 'describe_stop', 'NO_STOP']

#: The "no stop" specification.
NO_STOP = None


def check_stop_spec(sense, motor, angle):
    """
    Return ``(spec, reason)``: the stop ``(sense, motor, angle)`` or None, and '' if valid.

    ``sense`` 0 is no stop (``spec`` None; the other fields are ignored);
    otherwise ``sense`` must be +1 or -1, ``motor`` 0, 1 or 2 and ``angle`` a
    finite number.  On failure ``spec`` is None and ``reason`` names the
    MotorCommand field.
    """
    if (isinstance(sense, bool) or not isinstance(sense, numbers.Integral)
            or sense not in (-1, 0, 1)):
        return None, f"field 'stop_sense' = {sense!r} must be -1, 0 or 1"
    if sense == 0:
        return None, ''
    if (isinstance(motor, bool) or not isinstance(motor, numbers.Integral)
            or motor not in (0, 1, 2)):
        return None, f"field 'stop_motor' = {motor!r} must be 0, 1 or 2 (D, E, F)"
    if isinstance(angle, bool) or not isinstance(angle, numbers.Real) or not math.isfinite(
            angle):
        return None, f"field 'stop_angle' = {angle!r} must be a finite angle [rad]"
    return (int(sense), int(motor), float(angle)), ''


def describe_stop(spec):
    """Describe a stop ``(sense, motor, angle)`` (or None) for logs and /diagnostics."""
    if spec is None:
        return 'none'
    sense, motor, angle = spec
    return (f'motor {"DEF"[motor]} at {angle:.4f} rad '
            f'({"counterclockwise" if sense > 0 else "clockwise"})')


class AngleStop:
    """
    Latch of one angle stop: armed by :meth:`set`, latched once the angle is reached.

    ``set(spec)`` with the spec of every command (None for no stop): the same
    spec keeps the state (armed or latched), another one arms it afresh.
    ``update(theta)`` with the motors' angles (3,) [rad]; returns True while
    latched (the motors must be driven at 0).
    """

    def __init__(self):
        self._spec = NO_STOP
        self._latched = False

    def set(self, spec):
        """Take the stop of a command (``(sense, motor, angle)`` or None); return latched."""
        if spec != self._spec:
            self._spec = spec
            self._latched = False
        return self._latched

    def clear(self):
        """Forget the stop (e.g. on a reset or a watchdog stop)."""
        self._spec = NO_STOP
        self._latched = False

    @property
    def spec(self):
        """The current stop ``(sense, motor, angle)``, or None."""
        return self._spec

    @property
    def latched(self):
        """True once the stop angle was reached (until another stop is set)."""
        return self._latched

    @property
    def armed(self):
        """True while a stop is set and not yet reached."""
        return self._spec is not None and not self._latched

    def remaining(self, theta):
        """Angle [rad] the stop motor has still to turn, in the stop's sense (<= 0: reached)."""
        if self._spec is None:
            return math.inf
        sense, motor, angle = self._spec
        return sense * (angle - float(theta[motor]))

    def latch(self):
        """Latch now (the caller found the stop angle reached, within its tolerance)."""
        if self._spec is not None:
            self._latched = True

    def update(self, theta):
        """Latch if the stop motor reached the stop angle; return latched."""
        if self.armed and self.remaining(theta) <= 0.0:
            self._latched = True
        return self._latched
