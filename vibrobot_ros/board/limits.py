"""
What the motor board accepts: motion patterns, speed limits and voltage limits (ROS-free).

One checker for every place a command enters (the board, the driver node,
the hardware bridge, the planner): each function returns a reason in words,
or '' when the command is accepted.  Speeds are signed rad/s (positive
counterclockwise seen from above), motors in the order D, E, F.

Speed limits.  A translation (two motors in opposite senses, the third off)
must stay ``speed_margin`` below omega_tip (:func:`~vibrobot_ros.analysis.
critical_speeds.omega_tip`, the moment balance of Eq. 29-31); a rotation
(all three in one sense) below omega_hop (Eq. 33); any other pattern below
the smaller of the two.  A speed the voltage limit cannot reach in the
steady state of Eq. 11 is refused as well.  A voltage command is held to the
same limits through its steady speed (Eq. 11), so no command can drive the
platform into tipping or hopping.
"""

import math

from ..analysis.critical_speeds import omega_hop, omega_tip, RPM
from ..physics.motor import steady_state_speed, voltage_for_speed

__all__ = [
    'MOTORS', 'PATTERNS', 'SpeedLimits', 'check_vector3', 'classify_pattern',
]

MOTORS = ('D', 'E', 'F')
#: Motion patterns of a command (see :func:`classify_pattern`).
PATTERNS = ('stopped', 'translation', 'rotation', 'other')


def check_vector3(name, values):
    """
    Return ``(list of 3 floats, '')`` or ``(None, reason)`` for a field of 3 finite numbers.

    ``name`` names the field in the reason (e.g. ``'omega'``).
    """
    try:
        items = list(values)
    except TypeError:
        return None, f'{name} must be 3 numbers (motors D, E, F), got {values!r}'
    if len(items) != 3:
        return None, f'{name} must have 3 values (motors D, E, F), got {len(items)}'
    out = []
    for i, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, (int, float)) and not hasattr(
                item, '__float__'):
            return None, f'{name}[{i}] (motor {MOTORS[i]}) must be a number, got {item!r}'
        value = float(item)
        if not math.isfinite(value):
            return None, f'{name}[{i}] (motor {MOTORS[i]}) must be finite, got {value!r}'
        out.append(value)
    return out, ''


def classify_pattern(speeds):
    """
    Return the motion pattern of signed motor speeds D, E, F (0 = motor off).

    'translation': exactly two motors run, in opposite senses (Sec. 3, 7.2);
    'rotation': all three run in the same sense; 'stopped': none runs;
    'other': anything else.
    """
    running = [w for w in speeds if w != 0.0]
    if not running:
        return 'stopped'
    if len(running) == 2 and running[0] * running[1] < 0.0:
        return 'translation'
    if len(running) == 3 and (all(w > 0.0 for w in running) or all(w < 0.0 for w in running)):
        return 'rotation'
    return 'other'


class SpeedLimits:
    """
    Speed and voltage limits of one platform and motor board setting.

    ``params``: :class:`vibrobot_ros.params.Params`; ``speed_margin``: the
    fraction below omega_tip / omega_hop [-]; ``voltage_limit``: the largest
    |V| of a motor [V] (1.5 V: the single cell of Sec. 10).
    """

    def __init__(self, params, speed_margin, voltage_limit):
        self.params = params
        self.speed_margin = float(speed_margin)
        self.voltage_limit = float(voltage_limit)
        self.omega_tip = float(omega_tip(params.platform))
        self.omega_hop = float(omega_hop(params.platform))
        self.omega_reach = steady_state_speed(params.motor, self.voltage_limit)

    def critical(self, pattern):
        """Return (critical speed [rad/s], its name) of a pattern."""
        if pattern == 'translation':
            return self.omega_tip, 'omega_tip'
        if pattern == 'rotation':
            return self.omega_hop, 'omega_hop'
        if self.omega_tip <= self.omega_hop:
            return self.omega_tip, 'omega_tip'
        return self.omega_hop, 'omega_hop'

    def speed_limit(self, pattern):
        """Largest |omega| of a pattern's motors [rad/s]: the margin below its critical speed."""
        return (1.0 - self.speed_margin) * self.critical(pattern)[0]

    def speeds_reason(self, speeds):
        """
        Return why signed motor speeds [rad/s] are refused, or '' if they are accepted.

        Refused: a speed above the pattern's limit (the margin below omega_tip
        for a translation, omega_hop for a rotation) or above the steady
        speed of ``voltage_limit`` (Eq. 11).
        """
        pattern = classify_pattern(speeds)
        limit = self.speed_limit(pattern)
        name = self.critical(pattern)[1]
        for i, w in enumerate(speeds):
            if abs(w) > limit:
                return (f'motor {MOTORS[i]}: {w:.6g} rad/s ({w / RPM:.0f} rpm) exceeds the '
                        f'{pattern} speed limit {limit:.6g} rad/s ({limit / RPM:.0f} rpm, '
                        f'{100.0 * self.speed_margin:g} % below {name} '
                        f'{self.critical(pattern)[0] / RPM:.0f} rpm)')
            if abs(w) > self.omega_reach:
                return (f'motor {MOTORS[i]}: {w:.6g} rad/s ({w / RPM:.0f} rpm) is more than '
                        f'the voltage limit {self.voltage_limit:g} V can reach '
                        f'({self.omega_reach / RPM:.0f} rpm, Eq. 11)')
        return ''

    def voltages_reason(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Return why voltages [V] with angle-locked terms are refused, or '' if accepted.

        Refused: a peak |V| + hypot(sin_term, cos_term) above ``voltage_limit``,
        and a voltage whose steady speed (Eq. 11) exceeds the pattern's speed
        limit (:meth:`speeds_reason`).
        """
        for i in range(3):
            peak = abs(volts[i]) + math.hypot(sin_term[i], cos_term[i])
            if peak > self.voltage_limit:
                return (f'motor {MOTORS[i]}: peak voltage {peak:.6g} V (value '
                        f'{volts[i]:g} V, angle terms {sin_term[i]:g} / {cos_term[i]:g} V) '
                        f'exceeds the voltage limit {self.voltage_limit:g} V')
        motor = self.params.motor
        speeds = [steady_state_speed(motor, v) for v in volts]
        pattern = classify_pattern(speeds)
        limit = self.speed_limit(pattern)
        cap = voltage_for_speed(motor, limit)
        for i, v in enumerate(volts):
            if abs(v) > cap:
                return (f'motor {MOTORS[i]}: {v:g} V exceeds {cap:.4g} V, the steady-state '
                        f'voltage (Eq. 11) of the {pattern} speed limit {limit / RPM:.0f} rpm '
                        f'({100.0 * self.speed_margin:g} % below '
                        f'{self.critical(pattern)[1]})')
        return ''

    def voltage_cap(self, pattern):
        """Return the steady-state voltage of a pattern's speed limit, <= voltage_limit [V]."""
        return min(self.voltage_limit, voltage_for_speed(self.params.motor,
                                                         self.speed_limit(pattern)))
