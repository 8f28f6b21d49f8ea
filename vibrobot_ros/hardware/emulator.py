"""
Motor-board emulator: the board of ``docs/hardware_protocol.md`` behind a pseudo-terminal.

:class:`BoardCore` is the board, bytes in / bytes out at given times, so
tests can drive it without a wall clock.  It runs the firmware the simulator
runs (:class:`~vibrobot_ros.board.firmware.MotorBoard`: speed loop, phase
lock, revolution count, angle stops, watchdog, block queue) on its own
clock, one tick per control period (``BoardConfig.rate_hz``), against three
DC motors of Eq. 11 (:class:`~.motor_bank.MotorBank`): at each tick the
board samples the motor angles and speeds, its output (voltages with the
angle-locked terms) holds for one period, and the motors are integrated
over it -- cut exactly where the PWM stage's angle compare (``BoardOutput.
stop``) stops every motor, as :class:`~vibrobot_ros.board.simulated.
BoardSimulation` does with the platform physics.

Board time is ticks times the period, from power-on.  :meth:`BoardCore.poll`
and :meth:`BoardCore.receive` take the time ``now`` of a clock (the wall
clock when served on a pty) and run the ticks due by then; a board that
falls further behind than ``max_lag_s`` (a host too loaded to run it in real
time) drops the backlog instead of racing through it, so its board time
runs slower than the clock but every tick is whole (``slipped_s`` says by
how much).

Sessions (HELLO negotiates the version):

- version 3 with angle sensing: the board loop (HELLO_ACK capability
  BOARD_LOOP): SET_SPEEDS, SET_VOLTAGES (pass-through with the angle-locked
  terms, refused by the firmware above its limits), STOP, programs as
  PROGRAM_BEGIN / PROGRAM_BLOCKS / PROGRAM_COMMIT (each ACKed, or ERROR
  naming what is wrong: a block missing, another program's frame, a wrong
  checksum, a block the firmware refuses), a STATUS report for every report
  of the firmware (periodic and events; STATUS_TEXT with the rest of a long
  message of an event; events are numbered, and a host that missed some asks
  for them again with REPLAY, answered from the last :data:`REPLAY_DEPTH`).
  The watchdog is the firmware's: an open-ended motion
  with no command for the command timeout (HELLO ``watchdog_ms``) is a
  WATCHDOG fault; a finite program runs to its end.
- versions 1-2, or a board without sensing (``speed_sensing=False``): a
  voltage pass-through as before version 3: SET_VOLTAGES (clamped to
  ``v_max``, the angle terms of version 2 only with angle sensing) and the
  link watchdog: no valid frame for ``watchdog_ms`` -> 0 V (STATE flag
  WATCHDOG, one ERROR WATCHDOG) until the next SET_VOLTAGES.

Every session: HELLO -> HELLO_ACK, ENABLE, HEARTBEAT -> ACK, STATE every
report period (angles, speeds, currents where sensed), ERROR for what it
refuses.  Fault injection: ``hold_motor`` (0-2, D-F): that motor's driver
stage is dead, its motor gets 0 V whatever the board drives (the board does
not know; its phase lock or stall guard finds out); for the host's decoder
``corrupt_every`` N flips a CRC bit of every N-th frame sent,
``garbage_every`` N sends 5-40 random bytes (sync bytes included) after every
N-th frame, ``drop_every`` N skips every N-th frame after numbering it.

:class:`BoardEmulator` serves a core on the master side of a pty pair
(``os.openpty``) in real time; the host opens the slave side, or a stable
symlink to it (``link``), since a new emulator gets a new ``/dev/pts/N``.
The emulator keeps the slave open itself, so the master never sees a hang-up
when a host closes or dies, and writes without blocking: what the pty does
not take at once waits in a transmit buffer of :data:`TX_BUFFER_BYTES` (a
host that stalls for a while loses nothing), and frames beyond it are
dropped whole (counted in ``tx_dropped``).
"""

from collections import deque
import errno
import math
import os
import random
import select
import threading
import time
import tty

from . import protocol as P
from .motor_bank import MotorBank
from ..board.config import BoardConfig
from ..board.firmware import MotorBoard
from ..board.program import Block, MAX_BLOCKS, Program
from ..board.status import EV_FAULT, EV_PERIODIC, EV_PROGRAM_DONE, EV_REJECTED

__all__ = ['BOARD_ID', 'BoardCore', 'BoardEmulator', 'DEFAULT_REPORT_PERIOD_S',
           'MAX_LAG_S']

DEFAULT_REPORT_PERIOD_S = 0.005
#: Link watchdog of a pass-through session when the HELLO asks for the default [s].
DEFAULT_LINK_WATCHDOG_S = 0.2
REPORT_PERIOD_RANGE_US = (500, 60000)
LINK_WATCHDOG_RANGE_MS = (20, 5000)
COMMAND_TIMEOUT_RANGE_MS = (20, 60000)
#: A board further behind its clock than this drops the backlog [s].
MAX_LAG_S = 0.05
#: Bytes the emulator holds for a host that does not read (about 4 s of reports); frames
#: beyond it are dropped whole.
TX_BUFFER_BYTES = 65536
BOARD_ID = 'VBEMU-3'
#: Event reports the board keeps for REPLAY.
REPLAY_DEPTH = 64
_ZERO = (0.0, 0.0, 0.0)


class BoardCore:
    """
    The motor board at explicit times: ``receive(data, now)``, ``poll(now)`` (see the module doc).

    ``params``: platform and motor parameters (the motors' Eq. 11 and the
    firmware's model); ``board_config``: the firmware's
    :class:`~vibrobot_ros.board.config.BoardConfig` (its ``voltage_limit`` is
    the board's ``v_max``, unless ``v_max`` is given); ``watchdog_s``: the
    default watchdog a HELLO gets when it asks for 0 (None: the config's
    ``command_timeout`` for the board loop, 0.2 s for a pass-through
    session); ``max_version``: the newest protocol version spoken (1 or 2:
    an older board).
    """

    def __init__(self, params, board_config=None, speed_sensing=True, watchdog_s=None,
                 report_period_s=DEFAULT_REPORT_PERIOD_S, v_max=None, corrupt_every=0,
                 garbage_every=0, drop_every=0, seed=0, log=None,
                 max_version=P.PROTOCOL_VERSION, hold_motor=None, max_lag_s=MAX_LAG_S):
        config = BoardConfig() if board_config is None else board_config
        for name, value in (('report_period_s', report_period_s), ('max_lag_s', max_lag_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        if watchdog_s is not None and not (isinstance(watchdog_s, (int, float))
                                           and math.isfinite(watchdog_s) and watchdog_s > 0):
            raise ValueError(f'watchdog_s must be a finite number > 0 or None, got '
                             f'{watchdog_s!r}')
        if v_max is not None:
            config = config.replace(voltage_limit=v_max)
        for name, value in (('corrupt_every', corrupt_every), ('garbage_every', garbage_every),
                            ('drop_every', drop_every)):
            if not isinstance(value, int) or value < 0:
                raise ValueError(f'{name} must be an integer >= 0, got {value!r}')
        self.versions = tuple(v for v in P.SUPPORTED_VERSIONS
                              if isinstance(max_version, int) and v <= max_version)
        if not self.versions:
            raise ValueError(f'max_version must be an integer >= {P.SUPPORTED_VERSIONS[0]}, '
                             f'got {max_version!r}')
        self.config = config
        self.board = MotorBoard(params, config, 'dc')
        self.motors = MotorBank(params)
        self.speed_sensing = bool(speed_sensing)
        self.capabilities = (P.CAP_SPEED | P.CAP_POSITION | P.CAP_CURRENT
                             if self.speed_sensing else 0)
        self.default_watchdog_s = watchdog_s
        self.default_report_period_s = float(report_period_s)
        self.v_max = config.voltage_limit
        self.max_lag_s = float(max_lag_s)
        self.corrupt_every, self.garbage_every, self.drop_every = (
            corrupt_every, garbage_every, drop_every)
        self._held = [False, False, False]
        if hold_motor is not None:
            self.hold(hold_motor)
        self._rng = random.Random(seed)
        self._log_sink = log
        self.decoder = P.FrameDecoder()
        self.encoder = P.FrameEncoder()
        self.malformed = 0          # valid frames holding no valid message
        self.sent = 0
        self.statuses_sent = 0
        self.programs_loaded = 0    # programs committed and handed to the firmware
        self.event_seq = 0          # number of the newest event report (wraps at 2^16)
        self._events = deque(maxlen=REPLAY_DEPTH)   # the newest event reports, for REPLAY
        self.replayed = 0
        self.t0 = None              # clock time of board time 0
        self.slipped_s = 0.0        # clock time the board dropped, being too far behind
        self._dt = config.dt
        self._max_lag_ticks = max(1, int(round(self.max_lag_s / self._dt)))
        self._out = bytearray()
        self._disconnect()

    def _disconnect(self):
        """Back to the power-on session state: no host, disabled, 0 V."""
        self.configured = False
        self.enabled = False
        self.loop = False
        self.watchdog_tripped = False
        self.version = self.versions[-1]
        self.watchdog_s = DEFAULT_LINK_WATCHDOG_S
        self.report_period_s = self.default_report_period_s
        self.last_rx = None
        self.last_host_seq = 0
        self.next_report = None
        self.upload = None          # the program being received: id, n, append, records
        self._last_commit = None    # (program_id, n_blocks, checksum) of the last commit
        self._legacy = (_ZERO, _ZERO, _ZERO)
        self._applied = [0.0, 0.0, 0.0]
        self.board.stop('no host session')
        self.board.pop_reports()

    def _log(self, text):
        if self._log_sink is not None:
            self._log_sink(f'[board time {self.t:.3f} s] {text}')

    # -- fault injection -----------------------------------------------------------------
    def hold(self, index, held=True):
        """Kill (or revive) the driver stage of motor ``index`` (0-2, D-F): it gets 0 V."""
        if index not in (0, 1, 2):
            raise ValueError(f'motor index must be 0, 1 or 2 (D, E, F), got {index!r}')
        self._held[index] = bool(held)

    @property
    def held_motors(self):
        """Names of the motors whose driver stage is dead."""
        return ''.join(m for m, held in zip('DEF', self._held) if held)

    # -- counters and time ---------------------------------------------------------------
    @property
    def rx_errors(self):
        """Frames rejected by the board: bad CRC or length, or no valid message."""
        return self.decoder.rejected + self.malformed

    @property
    def t(self):
        """Board time [s]: ticks times the control period, from power-on."""
        return self.board.t

    @property
    def angle_terms(self):
        """True if this session applies angle-locked terms (capability bit 3)."""
        return bool(self.session_capabilities & P.CAP_ANGLE_TERMS)

    @property
    def session_capabilities(self):
        """Capabilities advertised in HELLO_ACK for the negotiated version."""
        caps = self.capabilities
        if caps & P.CAP_POSITION and self.version >= P.ANGLE_TERMS_VERSION:
            caps |= P.CAP_ANGLE_TERMS
        if caps & P.CAP_POSITION and self.version >= P.BOARD_LOOP_VERSION:
            caps |= P.CAP_BOARD_LOOP
        return caps

    def _advance(self, now):
        """Run the ticks due at clock time ``now`` (dropping a backlog beyond max_lag_s)."""
        if self.t0 is None:
            self.t0 = now
        due = int(math.floor((now - self.t0 - self.slipped_s) / self._dt + 1e-9))
        behind = due - self.board.ticks
        if behind > self._max_lag_ticks:
            self.slipped_s += (behind - self._max_lag_ticks) * self._dt
            behind = self._max_lag_ticks
        for _ in range(behind):
            self._tick()

    def next_deadline(self):
        """Clock time of the next tick (None before the first call of poll or receive)."""
        if self.t0 is None:
            return None
        return self.t0 + self.slipped_s + (self.board.ticks + 1) * self._dt

    # -- the board loop --------------------------------------------------------------------
    def _tick(self):
        motors = self.motors
        out = self.board.tick(motors.theta.tolist(), motors.omega.tolist())
        stop = None
        if not self.enabled:
            volts = sin_term = cos_term = _ZERO
        elif self.loop:
            volts, sin_term, cos_term, stop = out.volts, out.sin_term, out.cos_term, out.stop
        elif self.watchdog_tripped:
            volts = sin_term = cos_term = _ZERO
        else:
            volts, sin_term, cos_term = self._legacy
        if stop != motors.angle_stop:
            motors.set_angle_stop(stop)
        self._applied = [0.0] * 3 if motors.angle_stop_latched else list(volts)
        if any(self._held):
            held = self._held
            volts = [0.0 if h else v for v, h in zip(volts, held)]
            sin_term = [0.0 if h else v for v, h in zip(sin_term, held)]
            cos_term = [0.0 if h else v for v, h in zip(cos_term, held)]
        motors.drive(volts, sin_term, cos_term)
        motors.advance(self._dt)
        self._reports()
        if not self.configured:
            return
        if (not self.loop and self.enabled and not self.watchdog_tripped
                and self.t - self.last_rx > self.watchdog_s):
            self._legacy = (_ZERO, _ZERO, _ZERO)
            self.watchdog_tripped = True
            self._log(f'watchdog: no frame from the host for {self.watchdog_s * 1e3:g} ms: '
                      'motors 0 V')
            self._error(P.ErrorCode.WATCHDOG)
        if self.t >= self.next_report - 1e-9:
            self._send(self.state())
            self.next_report += self.report_period_s
            if self.next_report <= self.t:     # far behind: no backlog of reports
                self.next_report = self.t + self.report_period_s

    # -- output ------------------------------------------------------------------------------
    def _send(self, message):
        """Encode a message, apply the fault injection, queue the bytes."""
        data = self.encoder.encode(message)
        n = self.encoder.frames
        if self.drop_every and n % self.drop_every == 0:
            return
        if self.corrupt_every and n % self.corrupt_every == 0:
            data = data[:-1] + bytes([data[-1] ^ 0x01])
        if self.garbage_every and n % self.garbage_every == 0:
            junk = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(5, 41)))
            data += junk[:2] + P.SYNC + junk[2:]   # a sync word in it: the decoder must resync
        self.sent += 1
        self._out += data

    def _error(self, code, frame=None, detail=0):
        self._send(P.Error(code, frame.type if frame else 0, frame.seq if frame else 0,
                           detail))

    def _ack(self, frame):
        self._send(P.Ack(frame.type, frame.seq, P.ErrorCode.OK))

    def _status(self, report):
        if report.event != EV_PERIODIC:
            self.event_seq = (self.event_seq + 1) & 0xFFFF
        status = P.Status(
            int(round(report.t * 1e6)), report.state, report.fault, report.event,
            report.program_id, report.block_index, report.block_id, report.blocks_done,
            report.blocks_total, report.revolutions, report.speed, report.setpoint,
            report.voltage, report.phase_error, report.message, event_seq=self.event_seq)
        if report.event != EV_PERIODIC:
            self._events.append(status)
        if report.event in (EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED):
            self._log(('fault: ' if report.event == EV_FAULT else
                       'rejected: ' if report.event == EV_REJECTED else '') + report.message)
        self._send_status(status)

    def _send_status(self, status):
        """Send a STATUS frame and, for an event, the STATUS_TEXT frames of its message."""
        seq = self.encoder.seq
        self._send(status)
        self.statuses_sent += 1
        if status.event != EV_PERIODIC:
            for text in P.split_message(status, seq):
                self._send(text)

    def _reports(self):
        """Send the firmware's reports made since the last call (STATUS, in a loop session)."""
        reports = self.board.pop_reports()
        if self.configured and self.loop:
            for report in reports:
                self._status(report)

    def _take_output(self):
        data, self._out = bytes(self._out), bytearray()
        return data

    def state(self):
        """Return the STATE message of now."""
        m = self.motors
        board = self.board
        if self.loop:
            tripped = board.state == 'fault' and board.fault == 'watchdog'
        else:
            tripped = self.watchdog_tripped
        flags = ((P.FLAG_ENABLED if self.enabled else 0) | (P.FLAG_WATCHDOG if tripped else 0))
        if self.speed_sensing:
            flags |= P.FLAG_SPEED_VALID | P.FLAG_POSITION_VALID | P.FLAG_CURRENT_VALID
            positions = tuple(P.angle_to_counts(th) for th in m.theta)
            speeds, currents = tuple(m.omega.tolist()), tuple(m.currents().tolist())
        else:
            positions, speeds, currents = (0, 0, 0), (math.nan,) * 3, (math.nan,) * 3
        board_us = int(round(self.t * 1e6))
        return P.State(board_us, flags, self.last_host_seq, self.rx_errors,
                       tuple(self._applied), positions, speeds, currents)

    # -- input ---------------------------------------------------------------------------------
    def receive(self, data, now):
        """Process bytes from the host at clock time ``now``; return the bytes to send back."""
        self._advance(now)
        for frame in self.decoder.feed(data):
            self._handle(frame)
            self._reports()         # an answer's report (ACCEPTED, REJECTED) goes out at once
        return self._take_output()

    def poll(self, now):
        """Run the board up to clock time ``now``; return the bytes to send."""
        self._advance(now)
        return self._take_output()

    def _handle(self, frame):
        versions = (self.version,) if self.configured else self.versions
        try:
            msg = P.decode_message(frame, versions)
        except P.ProtocolError as exc:
            self.malformed += 1
            self._log(f'rejected frame: {exc}')
            return self._error(exc.code, frame)
        if frame.type >= 0x80:          # a board-to-host message sent to the board
            self.malformed += 1
            return self._error(P.ErrorCode.UNKNOWN_TYPE, frame)
        if isinstance(msg, P.Hello):
            return self._hello(msg, frame)
        if not self.configured:
            return self._error(P.ErrorCode.NOT_CONFIGURED, frame)
        self.last_rx = self.t           # every valid frame feeds the link watchdog
        self.last_host_seq = frame.seq
        handler = self._HANDLERS.get(type(msg))
        if handler is not None:
            handler(self, msg, frame)

    def _hello(self, msg, frame):
        version = P.negotiate_version(msg.min_version, msg.max_version, self.versions)
        if version is None:
            self._log(f'HELLO for versions {msg.min_version}-{msg.max_version}: unsupported')
            return self._error(P.ErrorCode.UNSUPPORTED_VERSION, frame, self.versions[-1])
        self._disconnect()
        self.configured = True
        self.version = version
        self.encoder.version = version
        self.loop = bool(self.session_capabilities & P.CAP_BOARD_LOOP)
        if msg.report_period_us:
            lo, hi = REPORT_PERIOD_RANGE_US
            self.report_period_s = min(max(msg.report_period_us, lo), hi) * 1e-6
        if self.loop:
            watchdog_ms = self._command_timeout(msg.watchdog_ms)
        else:
            default = self.default_watchdog_s or DEFAULT_LINK_WATCHDOG_S
            lo, hi = LINK_WATCHDOG_RANGE_MS
            asked = (default * 1e3 if msg.watchdog_ms == 0 else msg.watchdog_ms)
            watchdog_ms = int(round(min(max(asked, lo), hi)))
            self.watchdog_s = watchdog_ms * 1e-3
        self.last_rx = self.t
        self.last_host_seq = frame.seq
        self.next_report = self.t + self.report_period_s
        self._log(f'host connected: protocol version {version}, '
                  f'{"board loop" if self.loop else "voltage pass-through"}, report period '
                  f'{self.report_period_s * 1e3:g} ms, '
                  f'{"command timeout" if self.loop else "link watchdog"} '
                  f'{"off" if watchdog_ms == P.WATCHDOG_OFF else f"{watchdog_ms} ms"}, '
                  f'angle-locked terms {"on" if self.angle_terms else "off"}'
                  + (f', dead driver stage: {self.held_motors}' if any(self._held) else ''))
        self._send(P.HelloAck(version, 3, self.session_capabilities,
                              int(round(self.report_period_s * 1e6)), watchdog_ms,
                              self.v_max, BOARD_ID))

    def _command_timeout(self, asked_ms):
        """Set the firmware's command timeout from a HELLO; return the ms to acknowledge."""
        if asked_ms == P.WATCHDOG_OFF:
            timeout = 0.0
        elif asked_ms == 0:
            timeout = (self.config.command_timeout if self.default_watchdog_s is None
                       else self.default_watchdog_s)
        else:
            lo, hi = COMMAND_TIMEOUT_RANGE_MS
            timeout = min(max(asked_ms, lo), hi) * 1e-3
        self.board.set_command_timeout(timeout)
        return P.WATCHDOG_OFF if timeout == 0.0 else int(round(timeout * 1e3))

    def _on_heartbeat(self, msg, frame):
        self._ack(frame)

    def _on_enable(self, msg, frame):
        self.enabled = msg.enable
        self._legacy = (_ZERO, _ZERO, _ZERO)
        self.watchdog_tripped = False
        if self.loop:
            self.board.stop('motors enabled' if msg.enable else 'motors disabled')
        self._log('motors enabled' if msg.enable else 'motors disabled (0 V)')
        self._ack(frame)

    def _on_set_voltages(self, msg, frame):
        if not self.enabled:
            return self._error(P.ErrorCode.NOT_ENABLED, frame)
        values = [tuple(float(x) for x in v) for v in (msg.volts, msg.sin_term, msg.cos_term)]
        if not all(math.isfinite(x) for v in values for x in v):
            self.malformed += 1
            return self._error(P.ErrorCode.OUT_OF_RANGE, frame)
        if msg.has_terms and not self.angle_terms:
            self.malformed += 1
            self._log('rejected SET_VOLTAGES: angle-locked terms without angle sensing')
            return self._error(P.ErrorCode.OUT_OF_RANGE, frame)
        if self.loop:
            self.board.command_voltages(*values)   # a refusal is a STATUS REJECTED report
            return
        self._legacy = P.clamp_voltages(*values, self.v_max)
        if self.watchdog_tripped:
            self._log('commands resumed after the watchdog')
        self.watchdog_tripped = False

    def _on_set_speeds(self, msg, frame):
        if not self.loop:
            return self._error(P.ErrorCode.NOT_SUPPORTED, frame)
        if not self.enabled:
            return self._error(P.ErrorCode.NOT_ENABLED, frame)
        omega = tuple(float(w) for w in msg.omega)
        if not all(math.isfinite(w) for w in omega):
            self.malformed += 1
            return self._error(P.ErrorCode.OUT_OF_RANGE, frame)
        self.board.command_speeds(omega)            # a refusal is a STATUS REJECTED report

    def _on_stop(self, msg, frame):
        if self.loop:
            self.board.stop('stop from the host')
        self._legacy = (_ZERO, _ZERO, _ZERO)
        self._ack(frame)

    def _on_replay(self, msg, frame):
        if not self.loop:
            return self._error(P.ErrorCode.NOT_SUPPORTED, frame)
        for status in self._events:
            if P.event_seq_diff(status.event_seq, msg.from_event_seq) >= 0:
                self.replayed += 1
                self._send_status(status)

    def _on_program_begin(self, msg, frame):
        if not self.loop:
            return self._error(P.ErrorCode.NOT_SUPPORTED, frame)
        if msg.n_blocks > MAX_BLOCKS:
            return self._error(P.ErrorCode.OUT_OF_RANGE, frame, MAX_BLOCKS)
        self._last_commit = None
        self.upload = {'program_id': msg.program_id, 'n': msg.n_blocks,
                       'append': msg.append, 'records': [None] * msg.n_blocks}
        self._ack(frame)

    def _on_program_blocks(self, msg, frame):
        if not self.loop:
            return self._error(P.ErrorCode.NOT_SUPPORTED, frame)
        up = self.upload
        if up is None or up['program_id'] != msg.program_id:
            return self._error(P.ErrorCode.PROGRAM_SEQUENCE, frame,
                               0xFFFFFFFF if up is None else up['program_id'])
        if msg.first_index + len(msg.records) > up['n']:
            return self._error(P.ErrorCode.PROGRAM_SEQUENCE, frame, up['n'])
        for k, record in enumerate(msg.records):
            up['records'][msg.first_index + k] = record
        self._ack(frame)

    def _on_program_commit(self, msg, frame):
        if not self.loop:
            return self._error(P.ErrorCode.NOT_SUPPORTED, frame)
        if not self.enabled:
            return self._error(P.ErrorCode.NOT_ENABLED, frame)
        up = self.upload
        if up is None and self._last_commit == (msg.program_id, msg.n_blocks, msg.checksum):
            return self._ack(frame)     # a commit resent because its ACK was lost
        if up is None or up['program_id'] != msg.program_id or up['n'] != msg.n_blocks:
            return self._error(P.ErrorCode.PROGRAM_SEQUENCE, frame,
                               0xFFFFFFFF if up is None else up['n'])
        pid = msg.program_id
        missing = [k for k, r in enumerate(up['records']) if r is None]
        if missing:        # the upload stays open: the host may send them and commit again
            self.board.reject(f'program {pid}: {len(missing)} of {up["n"]} blocks missing '
                              f'(first: {missing[0]}); not run')
            return self._error(P.ErrorCode.PROGRAM_INCOMPLETE, frame, missing[0])
        self.upload = None
        checksum = P.block_checksum(up['records'])
        if checksum != msg.checksum:
            self.board.reject(f'program {pid}: block checksum 0x{checksum:04X} does not match '
                              f'the one of the commit, 0x{msg.checksum:04X}; not run')
            return self._error(P.ErrorCode.PROGRAM_CHECKSUM, frame, checksum)
        blocks = []
        for k, record in enumerate(up['records']):
            omega, revolutions, phase, block_id = P.unpack_block(record)
            try:
                blocks.append(Block(omega, revolutions, phase, block_id))
            except ValueError as exc:
                self.board.reject(f'program {pid} block {k}: {exc}')
                return self._error(P.ErrorCode.PROGRAM_REFUSED, frame, k)
        try:
            program = Program(tuple(blocks), pid)
        except ValueError as exc:
            self.board.reject(f'program {pid}: {exc}')
            return self._error(P.ErrorCode.PROGRAM_REFUSED, frame, 0xFFFFFFFF)
        if blocks or up['append']:
            reason = self.board.load_program(program, append=up['append'])
        else:
            reason = self.board.stop(f'stopped by program {pid}')
        if reason:                      # the firmware reported it (STATUS REJECTED)
            return self._error(P.ErrorCode.PROGRAM_REFUSED, frame, 0xFFFFFFFF)
        self._last_commit = (pid, msg.n_blocks, msg.checksum)
        self.programs_loaded += 1
        self._log(f'program {pid}: {len(blocks)} blocks'
                  f'{" appended" if up["append"] else ""}, {program.revolutions} revolutions')
        self._ack(frame)

    _HANDLERS = {
        P.Heartbeat: _on_heartbeat, P.Enable: _on_enable, P.SetVoltages: _on_set_voltages,
        P.SetSpeeds: _on_set_speeds, P.Stop: _on_stop, P.Replay: _on_replay,
        P.ProgramBegin: _on_program_begin,
        P.ProgramBlocks: _on_program_blocks, P.ProgramCommit: _on_program_commit,
    }


class BoardEmulator:
    """A :class:`BoardCore` served on a pseudo-terminal, paced by ``clock``."""

    def __init__(self, core, link=None, clock=time.monotonic):
        self.core = core
        self.link = link
        self.clock = clock
        self.master = self.slave = None
        self.device = None
        self.tx_dropped = 0
        self._pending = bytearray()     # bytes the pty has not taken yet
        self._lock = threading.Lock()

    def open(self):
        """Create the pty pair (and the symlink); return the path the host should open."""
        master, slave = os.openpty()
        self._pending = bytearray()
        tty.setraw(slave)               # binary: no echo, no CR/LF translation
        os.set_blocking(master, False)
        self.master, self.slave = master, slave
        self.device = os.ttyname(slave)
        if self.link:
            tmp = f'{self.link}.{os.getpid()}.tmp'
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.device, tmp)
            os.replace(tmp, self.link)  # atomic: a host never sees a missing link
        return self.link or self.device

    def close(self):
        """Remove the symlink (if it is still ours) and close the pty."""
        if self.link and os.path.islink(self.link):
            try:
                if os.readlink(self.link) == self.device:
                    os.unlink(self.link)
            except OSError:
                pass
        for fd in (self.master, self.slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = None

    def _write(self, data):
        """Queue ``data`` and write what the pty takes now (a UART's TX FIFO, never blocking)."""
        pending = self._pending
        if data:
            if len(pending) + len(data) > TX_BUFFER_BYTES:
                self.tx_dropped += 1        # nobody reads: these frames are lost, whole
            else:
                pending += data
        if not pending:
            return
        try:
            n = os.write(self.master, pending)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise
            n = 0
        del pending[:n]

    def step(self, max_wait=0.001):
        """Wait up to ``max_wait`` s for input or the next tick, then serve once."""
        core = self.core
        now = self.clock()
        deadline = core.next_deadline()
        wait = max_wait if deadline is None else min(max(deadline - now, 0.0), max_wait)
        ready, _, _ = select.select([self.master], [], [], wait)
        data = b''
        if ready:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, InterruptedError):
                data = b''
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                data = b''
        with self._lock:
            now = self.clock()
            out = core.receive(data, now) if data else core.poll(now)
        self._write(out)

    def serve(self, stop):
        """Serve until the threading.Event ``stop`` is set."""
        while not stop.is_set():
            self.step()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
