"""
ROS-free motor control of the platform: limits, feed-forward and PI speed tracking.

:mod:`vibrobot_ros.control.motor_controller` turns voltage or speed commands for
motors D, E, F into armature voltages (Eq. 11's feed-forward plus PI feedback on
the revolution-averaged speed), within a voltage limit, a pattern-aware speed
limit below omega_tip / omega_hop, a ramp rate and a command watchdog.  The
``driver`` node (:mod:`vibrobot_ros.nodes.driver`) is a thin adapter over it.
"""

from .motor_controller import (
    classify_pattern, CommandReport, ControllerConfig, MotorController, PATTERNS,
    RevolutionAverager,
)

__all__ = [
    'CommandReport', 'ControllerConfig', 'MotorController', 'PATTERNS', 'RevolutionAverager',
    'classify_pattern',
]
