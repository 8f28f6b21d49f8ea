"""
What the hardware bridge decides, without ROS: commands to the board, its reports back.

:class:`BridgeCore` owns a backend (:class:`~.serial_backend.SerialBackend`
or a test's fake) and is driven from two threads:

- the node's callbacks hand it checked host commands (:meth:`BridgeCore.
  submit_command`, :meth:`BridgeCore.submit_program`): held to the board's
  limits (:class:`~vibrobot_ros.board.limits.SpeedLimits`, the one checker:
  the driver's and the firmware's); a refusal becomes a status report with
  event REJECTED and the reason, as the simulated board reports it;
- the I/O thread calls :meth:`BridgeCore.cycle` in a loop: (re)connect,
  read the board's reports, send the queued commands, keep the link alive;
  it returns what to publish (:class:`CycleOutput`): the board's status
  reports, the joint states of its STATE reports, log lines.

A board that runs the fast loop (protocol version 3, capability BOARD_LOOP)
takes everything and reports its own status.  A voltage pass-through (a
board of version 1 or 2, or one without angle sensing) takes VOLTAGE
commands only: OMEGA commands and step programs are refused with the reason
(no control loop runs on the host), an OMEGA of all zeros goes out as 0 V;
a pass-through board has no command watchdog of its own, so the bridge cuts
a voltage command that is not renewed within ``board.command_timeout`` (as
the firmware does: a WATCHDOG fault); its status is made from its STATE
reports (:class:`PassThroughStatus`).  A link that fails is a status report
with fault ``FAULT_LINK`` (state FAULT), repeated while the bridge
reconnects; the board's own reports follow once it answers again (a new
session: the board stopped, a program that ran is gone).
"""

from collections import deque
from dataclasses import dataclass, field
import math
import threading
import time

import numpy as np

from .backend import BackendState, ProgramCommand, ReturnType, SpeedCommand, VoltageCommand
from .motor_bank import MotorBank
from ..board.limits import SpeedLimits
from ..board.status import (
    BoardStatus, EV_FAULT, EV_PERIODIC, EV_REJECTED, EV_STATE, FAULT_LINK, FAULT_NONE,
    FAULT_WATCHDOG, ST_FAULT, ST_IDLE, ST_VOLTAGE,
)

__all__ = ['BridgeCore', 'CycleOutput', 'FAULT_LINK', 'JointEstimator', 'PassThroughStatus',
           'SPEED_SOURCES', 'body_twist', 'link_status']

#: Values of the bridge's ``speed_source``.
SPEED_SOURCES = ('sensed', 'model')
#: While the link is down, the FAULT_LINK report is repeated this often [s, host clock].
LINK_STATUS_PERIOD_S = 0.5
READ_WAIT_S = 0.002
#: A refusal of the same kind is logged at most this often (each one is reported) [s].
LOG_THROTTLE_S = 1.0
_ZERO = (0.0, 0.0, 0.0)


def link_status(t, message, event=EV_FAULT):
    """Return the BoardStatus of a lost link at board time ``t``: FAULT, FAULT_LINK."""
    return BoardStatus(t=t, state=ST_FAULT, fault=FAULT_LINK, event=event, program_id=0,
                       block_index=-1, block_id=0, blocks_done=0, blocks_total=0,
                       revolutions=0.0, speed=_ZERO, setpoint=_ZERO, voltage=_ZERO,
                       phase_error=_ZERO, message=message)


def body_twist(previous, current):
    """
    Return the twist (vx, vy, wz) in base_link between two planar poses, or None.

    ``previous``, ``current``: ``(t, x, y, yaw)`` of an external pose sensor
    [s, m, m, rad]; the velocity is the finite difference, turned into the
    body frame at the current heading; the heading change is wrapped to
    (-pi, pi].  None without a previous pose or without time between them.
    """
    if previous is None or not current[0] > previous[0]:
        return None
    t0, x0, y0, yaw0 = previous
    t, x, y, yaw = current
    dt = t - t0
    vx, vy = (x - x0) / dt, (y - y0) / dt
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx + s * vy, -s * vx + c * vy, math.remainder(yaw - yaw0, 2.0 * math.pi) / dt


@dataclass
class CycleOutput:
    """What one :meth:`BridgeCore.cycle` gives the node to publish."""

    statuses: list = field(default_factory=list)   # BoardStatus, for board/status
    joints: list = field(default_factory=list)     # (stamp, theta, omega, effort, sensed)
    logs: list = field(default_factory=list)       # (level 'info'/'warn'/'error', text)
    state_changed: bool = False                    # the link's state changed (diagnostics)
    connected: bool = False                        # the backend is ACTIVE after the cycle


class JointEstimator:
    """
    Joint angles, speeds and torques of the STATE reports, sensed or estimated.

    Sensed (the board's) where the board senses them and ``speed_source`` is
    'sensed'; otherwise the Eq. 11 model (:class:`~.motor_bank.MotorBank`)
    integrates the voltages the board reported as applied (and the angle
    terms it was given) from report to report.  Torque: k_T i from the
    sensed current, or Eq. 10 at the voltage applied at the motor angle.
    """

    def __init__(self, params, speed_source='sensed'):
        if speed_source not in SPEED_SOURCES:
            raise ValueError(f'speed_source must be one of {SPEED_SOURCES}, got '
                             f'{speed_source!r}')
        self.params = params
        self.speed_source = speed_source
        self.model = MotorBank(params)
        self.reset()

    def reset(self):
        """Start afresh (a new connection): the model at rest at 0, no previous report."""
        self.model.reset()
        self._t = None

    def update(self, st, sent_terms=(_ZERO, _ZERO)):
        """Return ``(theta, omega, effort, sensed)`` of the report ``st`` (MotorStates)."""
        model = self.model
        if self._t is not None:
            model.advance(max(st.stamp - self._t, 0.0))
        self._t = st.stamp
        sensed = self.speed_source == 'sensed' and st.velocities is not None
        if sensed:
            omega = np.array(st.velocities, dtype=float)
            theta = (np.array(st.positions, dtype=float) if st.positions is not None
                     else model.theta.copy())
        else:
            omega, theta = model.omega.copy(), model.theta.copy()
        volts = np.array(st.voltages, dtype=float)
        if st.enabled and not st.watchdog_tripped:
            sin_term, cos_term = (np.array(t, dtype=float) for t in sent_terms)
        else:
            sin_term, cos_term = np.zeros(3), np.zeros(3)
        model.set_voltages(volts, sin_term, cos_term)   # held until the next report
        m = self.params.motor
        if sensed and st.currents is not None:
            effort = m.k_T * np.array(st.currents)
        else:
            applied = volts + sin_term * np.sin(theta) + cos_term * np.cos(theta)
            effort = m.k_T * (applied - m.k_T * omega) / m.R
        return theta, omega, effort, sensed


class PassThroughStatus:
    """
    The BoardStatus of a voltage pass-through board, made from its STATE reports.

    State VOLTAGE while it drives a voltage, IDLE at 0 V, FAULT (WATCHDOG)
    while its link watchdog or the bridge's command timeout holds it at 0 V;
    a report at every change and every ``1 / rate_hz`` of board time.
    """

    def __init__(self, rate_hz, note=''):
        self.period = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.note = note
        self.reset()

    def reset(self):
        """Start afresh (a new session)."""
        self._state = None
        self._next = -math.inf
        self.fault = FAULT_NONE
        self.message = self.note

    def status(self, st, event):
        """Return a report of the STATE report ``st`` (MotorStates) with ``event``."""
        speed = tuple(st.velocities) if st.velocities is not None else _ZERO
        return BoardStatus(t=st.board_time, state=self._state, fault=self.fault, event=event,
                           program_id=0, block_index=-1, block_id=0, blocks_done=0,
                           blocks_total=0, revolutions=0.0, speed=speed, setpoint=_ZERO,
                           voltage=tuple(st.voltages), phase_error=_ZERO,
                           message=self.message)

    def update(self, st, host_watchdog=False):
        """Return the reports due at the STATE report ``st`` (a list, often empty)."""
        if st.watchdog_tripped or host_watchdog:
            state = ST_FAULT
            self.fault = FAULT_WATCHDOG
        else:
            state = ST_VOLTAGE if st.enabled and any(st.voltages) else ST_IDLE
            if state == ST_VOLTAGE:
                self.fault = FAULT_NONE
        out = []
        if state != self._state:
            self._state = state
            if state == ST_FAULT:
                self.message = ('watchdog: no command renewed the voltages in time; motors '
                                '0 V')
                out.append(self.status(st, EV_FAULT))
            else:
                self.message = self.note
                out.append(self.status(st, EV_STATE))
            self._next = st.board_time + self.period
        elif st.board_time >= self._next:
            out.append(self.status(st, EV_PERIODIC))
            self._next = max(self._next + self.period, st.board_time)
        return out


class BridgeCore:
    """
    The hardware bridge's decisions (see the module docstring).

    ``backend``: a :class:`~.backend.SystemBackend` with ``reconnect()``,
    ``port``, ``reconnect_period_s``, ``board_time``, ``sent_terms`` and
    ``frame_counters`` (as :class:`~.serial_backend.SerialBackend`);
    ``params``: platform parameters; ``board_config``: the board settings
    the commands are held to (``speed_margin``, ``voltage_limit``) and whose
    ``command_timeout`` bounds a pass-through board's voltage command;
    ``clock``: the host's monotonic clock.
    """

    def __init__(self, backend, params, board_config, speed_source='sensed',
                 clock=time.monotonic):
        self.backend = backend
        self.clock = clock
        self.joints = JointEstimator(params, speed_source)
        self.set_limits(params, board_config)
        self._lock = threading.Lock()
        self._inbox = deque()
        self._outbox = []               # the bridge's own reports (refusals)
        self._last_board_state = (ST_IDLE, FAULT_NONE)
        self._voltage_t = None          # host time of the newest moving voltage command
        self._host_watchdog = False
        self._pass = PassThroughStatus(board_config.status_rate_hz)
        self._last_state = None
        self._link_status_t = -math.inf
        self._logged_error = ('', -math.inf)
        self._refusal_logged = {}       # kind -> host time of its last log line
        self.refused = 0
        self.last_refusal = ''
        self.command_timeouts = 0
        self.speed_source = 'none'
        self.speed_reason = 'not connected'

    def set_limits(self, params, board_config):
        """Hold commands to these limits from now on."""
        self.params = params
        self.board_config = board_config
        self.limits = SpeedLimits(params, board_config.speed_margin, board_config.voltage_limit)

    # -- host side (executor thread) ------------------------------------------------------
    def _rejected(self, what, reason):
        state, fault = self._last_board_state
        text = f'{what}: {reason}'
        with self._lock:
            self.refused += 1
            self.last_refusal = text
            self._outbox.append(BoardStatus(
                t=self.backend.board_time, state=state, fault=fault, event=EV_REJECTED,
                program_id=0, block_index=-1, block_id=0, blocks_done=0, blocks_total=0,
                revolutions=0.0, speed=_ZERO, setpoint=_ZERO, voltage=_ZERO,
                phase_error=_ZERO, message=f'hardware bridge refused {text}'))
        return text

    def refuse(self, what, reason):
        """Report a message refused before it got here (bytes that do not decode, a field)."""
        return self._rejected(what, reason)

    def submit_command(self, mode, values, sin_term=_ZERO, cos_term=_ZERO):
        """
        Queue a checked MotorCommand (``mode`` 'voltage' or 'omega'); return '' or the reason.

        Held to the voltage limit (peak, terms included) and the speed limits
        (also through a voltage's steady speed).
        """
        values = tuple(float(v) for v in values)
        if mode == 'voltage':
            sin_term = tuple(float(v) for v in sin_term)
            cos_term = tuple(float(v) for v in cos_term)
            reason = self.limits.voltages_reason(values, sin_term, cos_term)
            command = VoltageCommand(values, sin_term, cos_term)
        elif mode == 'omega':
            reason = self.limits.speeds_reason(values)
            command = SpeedCommand(values)
        else:
            raise ValueError(f"mode must be 'voltage' or 'omega', got {mode!r}")
        if reason:
            return self._rejected('MotorCommand', reason)
        with self._lock:
            self._inbox.append(command)
        return ''

    def submit_program(self, program, append=False):
        """Queue a checked :class:`~vibrobot_ros.board.program.Program`; return '' or why not."""
        for k, block in enumerate(program.blocks):
            reason = self.limits.speeds_reason(block.omega)
            if reason:
                return self._rejected(f'StepProgram {program.program_id}',
                                      f'blocks[{k}] (id {block.block_id}): {reason}')
        with self._lock:
            self._inbox.append(ProgramCommand(program, bool(append)))
        return ''

    # -- the I/O thread ------------------------------------------------------------------------
    def _take(self):
        with self._lock:
            commands, self._inbox = list(self._inbox), deque()
            own, self._outbox = self._outbox, []
        return commands, own

    def cycle(self, wait=READ_WAIT_S):
        """One pass of the I/O loop (see the module docstring); return a :class:`CycleOutput`."""
        b = self.backend
        out = CycleOutput()
        if b.state is not BackendState.ACTIVE:
            if b.reconnect():
                self._connected(out)
            else:
                self._disconnected(out)
                self._note_state(out)
                return out
        rc, reports = b.read(wait)
        if rc is ReturnType.ERROR:
            self._lost(out)
            return out
        self._take_reports(reports, out)
        commands, own = self._take()
        out.statuses.extend(own)
        for command in commands:
            if not self._send(command, out):
                return out
        if not self._expire(out):
            return out
        rc, _ = b.write(None)
        if rc is ReturnType.ERROR:
            self._lost(out)
            return out
        self._note_state(out)
        out.connected = True
        return out

    def _note_state(self, out):
        state = self.backend.state
        if state is not self._last_state:
            self._last_state = state
            out.state_changed = True

    def _connected(self, out):
        info = self.backend.info
        self.joints.reset()
        self._pass = PassThroughStatus(
            self.board_config.status_rate_hz,
            f'voltage pass-through board {info.board_id!r} (protocol version '
            f'{info.protocol_version}): no board loop')
        self._voltage_t = None
        self._host_watchdog = False
        self._logged_error = ('', -math.inf)
        self._last_board_state = (ST_IDLE, FAULT_NONE)
        with self._lock:
            stale = len(self._inbox)
            self._inbox.clear()         # commands from before the outage are stale
        if self.joints.speed_source == 'model':
            self.speed_source, self.speed_reason = 'estimated', 'speed_source is model'
        elif info.speed_sensing:
            self.speed_source, self.speed_reason = 'sensed', 'the board senses speeds'
        else:
            self.speed_source = 'estimated'
            self.speed_reason = 'the board senses no speeds: Eq. 11 estimate'
            out.logs.append(('warn', f'board {info.board_id!r} senses no speeds: '
                                     'joint_states carries the Eq. 11 estimate'))
        out.logs.append(('info', (
            f'connected to board {info.board_id!r} on {self.backend.port}: protocol version '
            f'{info.protocol_version}, {info.kind}, reports every '
            f'{info.report_period_s * 1e3:g} ms, '
            f'{"command timeout" if info.board_loop else "link watchdog"} '
            f'{"off" if info.watchdog_s == 0 else f"{info.watchdog_s * 1e3:g} ms"}, v_max '
            f'{info.v_max:g} V, speeds {self.speed_source}, angle-locked voltage terms '
            f'{self.angle_terms_text()}'
            + (f'; {stale} command(s) from before dropped' if stale else ''))))
        if not info.board_loop:
            out.logs.append(('warn', (
                f'board {info.board_id!r} is a voltage pass-through (protocol version '
                f'{info.protocol_version}): OMEGA commands and step programs will be refused')))

    def _disconnected(self, out):
        b = self.backend
        commands, own = self._take()
        out.statuses.extend(own)
        for command in commands:
            what = 'StepProgram' if isinstance(command, ProgramCommand) else 'MotorCommand'
            self._rejected(what, f'no link to the motor board '
                                 f'({b.last_error or "not connected"}); reconnecting')
        out.statuses.extend(self._take_own())
        now = self.clock()
        if b.state is BackendState.ERROR and now - self._link_status_t >= LINK_STATUS_PERIOD_S:
            self._link_status_t = now
            out.statuses.append(link_status(b.board_time, self._link_text(), EV_PERIODIC))
            text, when = self._logged_error
            if b.last_error != text or now - when >= 10.0:
                out.logs.append(('warn', f'cannot connect to the motor board: {b.last_error}; '
                                         f'retrying every {b.reconnect_period_s:g} s'))
                self._logged_error = (b.last_error, now)

    def _link_text(self):
        b = self.backend
        return (f'link to the motor board on {b.port} lost: {b.last_error}; motors commanded '
                f'0 V, reconnecting every {b.reconnect_period_s:g} s')

    def _lost(self, out):
        b = self.backend
        self._link_status_t = self.clock()
        self._logged_error = (b.last_error, self._link_status_t)
        out.statuses.extend(self._flush_backend())
        out.statuses.append(link_status(b.board_time, self._link_text()))
        out.logs.append(('error', self._link_text()))
        self._note_state(out)

    def _flush_backend(self):
        """Return the reports the backend still holds (a status waiting for its text)."""
        assembler = getattr(self.backend, 'assembler', None)
        return assembler.flush() if assembler is not None else []

    def _take_reports(self, reports, out):
        b = self.backend
        for status in reports.statuses:
            self._last_board_state = (status.state, status.fault)
        out.statuses.extend(reports.statuses)
        for st in reports.states:
            theta, omega, effort, sensed = self.joints.update(st, b.sent_terms)
            out.joints.append((st.stamp, theta, omega, effort, sensed))
            if not b.info.board_loop:
                new = self._pass.update(st, self._host_watchdog)
                for status in new:
                    self._last_board_state = (status.state, status.fault)
                out.statuses.extend(new)

    def _send(self, command, out):
        """Send one command; False if the link failed."""
        b = self.backend
        rc, reason = b.write(command)
        if rc is ReturnType.ERROR:
            self._lost(out)
            return False
        if reason:
            what = ('StepProgram' if isinstance(command, ProgramCommand) else
                    'MotorCommand')
            self._rejected(what, reason)
            out.statuses.extend(self._take_own())
            now = self.clock()
            if now - self._refusal_logged.get(what, -math.inf) >= LOG_THROTTLE_S:
                self._refusal_logged[what] = now
                out.logs.append(('warn', f'refused {what}: {reason}'))
        elif isinstance(command, VoltageCommand):
            self._voltage_t = self.clock() if command.moving else None
            if command.moving:
                self._host_watchdog = False
        elif ((isinstance(command, SpeedCommand) and not any(command.omega))
              or (isinstance(command, ProgramCommand) and not command.program.blocks)):
            self._voltage_t = None      # a stop
        return True

    def _take_own(self):
        with self._lock:
            own, self._outbox = self._outbox, []
        return own

    def _expire(self, out):
        """Set 0 V if a pass-through board's voltage is not renewed in time; False: link lost."""
        timeout = self.board_config.command_timeout
        if (self.backend.info.board_loop or self._voltage_t is None or timeout <= 0.0
                or self.clock() - self._voltage_t < timeout):
            return True
        self._voltage_t = None
        self._host_watchdog = True
        self.command_timeouts += 1
        out.logs.append(('warn', f'no command renewed the voltages for {timeout:g} s '
                                 '(board.command_timeout): pass-through board set to 0 V'))
        rc, _ = self.backend.write(VoltageCommand(_ZERO))
        if rc is ReturnType.ERROR:
            self._lost(out)
            return False
        return True

    # -- diagnostics ------------------------------------------------------------------------
    def angle_terms_text(self):
        """How the board handles the angle-locked voltage terms, in words."""
        info = self.backend.info
        if info.angle_terms:
            return 'applied'
        if not info.protocol_version:
            return 'none (not connected)'
        if info.protocol_version < 2:
            why = f'protocol v{info.protocol_version}'
        elif not info.position_sensing:
            why = 'no angle sensing'
        else:
            why = 'no capability bit 3'
        return f'not supported by the board ({why})'

    def diagnostics(self):
        """Return ``(level, message, values)``: level 'ok', 'warn' or 'error'; values: dict."""
        b = self.backend
        info = b.info
        state = b.state
        active = state is BackendState.ACTIVE
        board_state, board_fault = self._last_board_state
        if state is BackendState.ERROR:
            level, text = 'error', f'link error: {b.last_error}; motors 0 V, reconnecting'
        elif not active:
            level, text = 'warn', f'{state.value}: connecting to {b.port}'
        elif board_state == ST_FAULT:
            level, text = 'warn', 'board in FAULT (see board/status)'
        else:
            level, text = 'ok', f'active; {info.kind}; speeds {self.speed_source}'
        with self._lock:
            refused, last = self.refused, self.last_refusal
        values = {
            'link state': state.value,
            'port': b.port,
            'board': info.board_id,
            'protocol_version': str(info.protocol_version),
            'board kind': info.kind,
            'capabilities': ', '.join(name for name, on in (
                ('speed', info.speed_sensing), ('position', info.position_sensing),
                ('current', info.current_sensing), ('angle terms', info.angle_terms),
                ('board loop', info.board_loop)) if on) or 'none',
            'report period [s]': f'{info.report_period_s:g}',
            'board watchdog [s]': f'{info.watchdog_s:g}',
            'v_max [V]': f'{info.v_max:g}',
            'speed_source': self.speed_source if active else 'none',
            'speed_source_reason': self.speed_reason,
            'angle terms': self.angle_terms_text() if active else 'none (not connected)',
            'board time [s]': f'{b.board_time:.6f}',
            'connections': str(getattr(b, 'configurations', 0)),
            'link errors': str(b.errors),
            'last error': b.last_error,
            'last board error': getattr(b, 'last_board_error', ''),
            'refused commands': str(refused),
            'last refusal': last,
            'command timeouts': str(self.command_timeouts),
        }
        values.update({k: str(v) for k, v in getattr(b, 'frame_counters', {}).items()})
        return level, text, values
