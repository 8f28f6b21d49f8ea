"""
Settings of the motor board firmware (ROS-free): one frozen, validated dataclass.

The board's defaults live here and in ``config/board.yaml`` (the same values,
commented); the simulator node, the board emulator and the planner's block
model read the same keys, so the planner predicts what the board does.
"""

from dataclasses import dataclass, fields
import math

__all__ = ['BoardConfig', 'load_board_config']


@dataclass(frozen=True)
class BoardConfig:
    """
    Settings of :class:`~vibrobot_ros.board.firmware.MotorBoard` (SI units).

    rate_hz: the board's control loop rate [Hz, board clock]: speed loop,
        phase lock, revolution count and status all run once per tick.
    voltage_limit: largest |V| per motor, angle terms included [V] (1.5 V:
        the single-cell battery of Sec. 10).
    speed_margin: speed limit as a fraction below omega_tip / omega_hop [-].
    ramp_rate: largest |dV/dt| of the speed loop's output [V/s].
    command_timeout: watchdog: an open-ended motion (a voltage command, a
        speed command or a block "until stopped") ends with a WATCHDOG fault
        this long after the last message from the host [s]; 0 = off.  A
        program of finite blocks is bounded by itself and runs to its end.
    tracking_time_constant: closed-loop time constant of the speed loop [s].
    phase_time_constant: time constant of the phase lock [s].
    phase_authority: largest slow-down of the phase lock while running, as a
        fraction of the speed [-].
    sync_tolerance: a group is in step when every phase error is within
        this [rad].
    sync_timeout: a group not in step this long after its start is a
        PHASE_LOCK fault: the block is aborted, the motors stop [s].
    phase_fault: while running, a phase error beyond this is a PHASE_LOCK
        fault (the group lost step) [rad].
    gravity_compensation: gain on the angle-locked sin(theta) term that
        cancels Eq. 11's gravity torque of a speed-controlled motor, 1 = the
        model's (R/k_T) m g r, 0 = off [-].
    stopped_speed: a motor slower than this counts as stopped [rad/s].
    status_rate_hz: rate of the periodic status reports [Hz, board clock]
        (every change of state is reported at once as well).
    """

    rate_hz: float = 1000.0
    voltage_limit: float = 1.5
    speed_margin: float = 0.03
    ramp_rate: float = 20.0
    command_timeout: float = 0.5
    tracking_time_constant: float = 0.02
    phase_time_constant: float = 0.05
    phase_authority: float = 0.05
    sync_tolerance: float = 0.02
    sync_timeout: float = 2.0
    phase_fault: float = 0.5
    gravity_compensation: float = 1.0
    stopped_speed: float = 1.0
    status_rate_hz: float = 10.0

    # name -> (low, high, low inclusive, unit, description for parameter descriptors)
    RANGES = {
        'rate_hz': (100.0, 100000.0, True, 'Hz', 'control loop rate of the motor board'),
        'voltage_limit': (0.0, 100.0, False, 'V', 'largest |V| per motor, angle terms '
                          'included (1.5 V: the single cell of Sec. 10)'),
        'speed_margin': (0.0, 1.0, True, '-', 'speed limit as a fraction below omega_tip '
                         '(translation) / omega_hop (rotation)'),
        'ramp_rate': (0.0, 1e6, False, 'V/s', 'largest |dV/dt| of the speed loop'),
        'command_timeout': (0.0, 1e6, True, 's', 'watchdog of open-ended motions (voltage, '
                            'speed and until-stopped commands); 0 = off'),
        'tracking_time_constant': (0.0, 10.0, False, 's', 'closed-loop time constant of '
                                   'the speed loop'),
        'phase_time_constant': (0.0, 10.0, False, 's', 'time constant of the phase lock'),
        'phase_authority': (0.0, 0.5, True, '-', 'largest slow-down of the phase lock '
                            'while running, fraction of the speed'),
        'sync_tolerance': (0.0, math.pi, False, 'rad', 'phase errors within this: the '
                           'group is in step'),
        'sync_timeout': (0.0, 1e6, False, 's', 'a group not in step this long is a '
                         'phase-lock fault'),
        'phase_fault': (0.0, math.pi, False, 'rad', 'a phase error beyond this while '
                        'running is a phase-lock fault'),
        'gravity_compensation': (0.0, 2.0, True, '-', 'gain on the angle-locked term '
                                 'that cancels the gravity torque of Eq. 11'),
        'stopped_speed': (0.0, 1e3, False, 'rad/s', 'below this a motor counts as '
                          'stopped'),
        'status_rate_hz': (0.0, 100000.0, False, 'Hz', 'rate of periodic status reports'),
    }

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise ValueError naming the setting and its allowed range if a value is invalid."""
        for f in fields(self):
            value = getattr(self, f.name)
            low, high, low_inclusive, unit, _ = self.RANGES[f.name]
            text = f'{"[" if low_inclusive else "("}{low:g}, {high:g}] {unit}'
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'board setting {f.name!r} must be a number, got {value!r}')
            ok = (value >= low if low_inclusive else value > low) and value <= high
            if not (math.isfinite(value) and ok):
                raise ValueError(f'board setting {f.name!r} = {value!r} is out of range; '
                                 f'allowed {text}')
        if self.status_rate_hz > self.rate_hz:
            raise ValueError(f'board setting status_rate_hz = {self.status_rate_hz:g} Hz must '
                             f'not exceed rate_hz = {self.rate_hz:g} Hz')

    def replace(self, **changes):
        """Return a validated copy with some settings changed (unknown names: ValueError)."""
        values = self.as_dict()
        unknown = sorted(set(changes) - set(values))
        if unknown:
            raise ValueError(f'unknown board setting(s) {unknown}; known: {list(values)}')
        values.update(changes)
        return BoardConfig(**values)

    def as_dict(self):
        """Return the settings as a dict name -> value."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def dt(self):
        """Control period [s]."""
        return 1.0 / self.rate_hz


def load_board_config(path=None, overrides=()):
    """
    Read the board settings: the ``board:`` section of a parameter file, then ``overrides``.

    ``path``: a ROS 2 parameter file such as ``config/platform.yaml`` (default:
    the shipped one), whose ``board`` mapping holds settings by name (the
    nodes' ``board.<name>`` parameters); keys missing there keep their
    defaults.  ``overrides``: (name, value) pairs.  Unknown names, values out
    of range and malformed YAML raise ValueError.
    """
    from ..params import BOARD_SECTION, default_config_path, read_yaml_mapping
    path = path or default_config_path()
    section = read_yaml_mapping(path).get(BOARD_SECTION) or {}
    if not isinstance(section, dict):
        raise ValueError(f'{path}: {BOARD_SECTION!r} must be a mapping of board settings')
    values = dict(section)
    values.update(dict(overrides))
    try:
        return BoardConfig().replace(**values)
    except TypeError as exc:
        raise ValueError(f'{path}: board settings: {exc}') from None
