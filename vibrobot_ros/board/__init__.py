"""
The motor board: where the platform's fast loop runs (ROS-free).

Speed control, phase lock and synchronous start, revolution counting, angle
stops, the watchdog and a queue of blocks (:mod:`.program`) run in
:class:`~.firmware.MotorBoard` on the board's own clock.  The simulator runs
it inside the physics integration (:class:`~.simulated.BoardSimulation`), the
board emulator over a serial line; a host (the driver node, the hardware
bridge) sends programs and setpoints and reads :class:`~.status.BoardStatus`.
"""

from .config import BoardConfig
from .firmware import BoardOutput, MotorBoard, SPEED_SOURCES
from .limits import classify_pattern, PATTERNS, SpeedLimits
from .program import Block, MAX_BLOCKS, Program
from .simulated import BoardSimulation
from .status import BoardStatus, EVENTS, FAULTS, STATES

__all__ = [
    'Block', 'BoardConfig', 'BoardOutput', 'BoardSimulation', 'BoardStatus', 'EVENTS',
    'FAULTS', 'MAX_BLOCKS', 'MotorBoard', 'PATTERNS', 'Program', 'SPEED_SOURCES', 'STATES',
    'SpeedLimits', 'classify_pattern',
]
