"""
What the motor board reports: its state, faults and the progress of a program (ROS-free).

The codes are those of ``vibrobot_interfaces/msg/BoardStatus`` and of the
serial protocol's STATUS frame (docs/hardware_protocol.md).
"""

from dataclasses import dataclass

__all__ = [
    'BoardStatus', 'EVENTS', 'FAULTS', 'STATES',
    'EV_ACCEPTED', 'EV_BLOCK_DONE', 'EV_BLOCK_STARTED', 'EV_FAULT', 'EV_PERIODIC',
    'EV_PROGRAM_DONE', 'EV_REJECTED', 'EV_STATE', 'EV_STOPPED',
    'FAULT_COLLISION', 'FAULT_FELL', 'FAULT_LINK', 'FAULT_NONE', 'FAULT_OVERSPEED',
    'FAULT_PHASE_LOCK', 'FAULT_STALL',
    'FAULT_WATCHDOG',
    'ST_COAST', 'ST_FAULT', 'ST_IDLE', 'ST_RUN', 'ST_SYNC', 'ST_VOLTAGE',
]

# states
ST_IDLE, ST_VOLTAGE, ST_SYNC, ST_RUN, ST_COAST, ST_FAULT = 0, 1, 2, 3, 4, 5
STATES = ('idle', 'voltage', 'sync', 'run', 'coast', 'fault')

# faults (FAULT_LINK: the host's, when the board does not answer; a board never sends it;
# FAULT_COLLISION, FAULT_FELL: the simulated world's, its contact and table-edge checks)
(FAULT_NONE, FAULT_PHASE_LOCK, FAULT_WATCHDOG, FAULT_OVERSPEED, FAULT_STALL, FAULT_LINK,
 FAULT_COLLISION, FAULT_FELL) = range(8)
FAULTS = ('none', 'phase_lock', 'watchdog', 'overspeed', 'stall', 'link', 'collision', 'fell')

# why a report was made
(EV_PERIODIC, EV_ACCEPTED, EV_REJECTED, EV_BLOCK_STARTED, EV_BLOCK_DONE, EV_PROGRAM_DONE,
 EV_FAULT, EV_STATE, EV_STOPPED) = range(9)
EVENTS = ('periodic', 'accepted', 'rejected', 'block_started', 'block_done', 'program_done',
          'fault', 'state', 'stopped')


@dataclass(frozen=True)
class BoardStatus:
    """
    One status report of the board.

    ``t``: board time [s]; ``state`` / ``fault`` / ``event``: codes above;
    ``program_id``: the program running or last run (0 for a speed or voltage
    command); ``block_index`` (0-based) and ``block_id`` of the block running
    or last run; ``blocks_done`` / ``blocks_total`` of the program;
    ``revolutions``: the reference motor's revolutions counted in the current
    block since its release [-]; ``speed``: revolution-averaged speeds [rad/s];
    ``setpoint``: the speed loop's setpoints [rad/s]; ``voltage``: the output
    [V]; ``phase_error``: phase errors of the locked group [rad];
    ``message``: the reason of a fault or a rejection, or a note.
    """

    t: float
    state: int
    fault: int
    event: int
    program_id: int
    block_index: int
    block_id: int
    blocks_done: int
    blocks_total: int
    revolutions: float
    speed: tuple
    setpoint: tuple
    voltage: tuple
    phase_error: tuple
    message: str = ''

    @property
    def state_name(self):
        """Name of the state ('idle', 'run', ...)."""
        return STATES[self.state]

    @property
    def fault_name(self):
        """Name of the fault ('none', 'phase_lock', ...)."""
        return FAULTS[self.fault]

    @property
    def event_name(self):
        """Name of the event of this report."""
        return EVENTS[self.event]
