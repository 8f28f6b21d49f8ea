"""
The backend contract over a serial port (pyserial), speaking protocol versions 1 and 2.

:class:`SerialBackend` implements :class:`~.backend.SystemBackend`:

- ``on_configure``: opens ``port`` (8N1, ``baud``; a pty or USB CDC port
  ignores the rate), flushes stale input, sends HELLO (version range,
  requested report period and watchdog) every 0.1 s until HELLO_ACK, for at
  most ``handshake_timeout_s``.  The board picks the newest common version;
  the acknowledged version and capabilities say whether the board senses
  speeds and whether it applies angle-locked voltage terms (version 2 and
  capability bit 3: ``info.angle_terms``).
- ``on_activate`` / ``on_deactivate``: ENABLE 1 / SET_VOLTAGES 0 + ENABLE 0,
  each confirmed by an ACK.
- ``read``: takes what the port has (waiting up to ``timeout``), decodes
  frames (:class:`~.protocol.FrameDecoder`, which counts rejected frames and
  resyncs), returns the newest STATE as :class:`~.backend.MotorStates`
  (angles unwrapped from the wire's 1/65536-turn counts; stamped with the
  board's sampling time on the host clock, see ``_sample_time``).  No valid frame
  for ``link_timeout_s``, or the port failing (a vanished pty reads EIO), is
  an error; so is a write that cannot go out within ``link_timeout_s``
  (the board does not read).
- ``write(volts, sin_term, cos_term)``: drops the angle-locked terms if the
  board cannot apply them (counted in ``angle_terms_dropped``), clamps as the
  board does (V to +-``v_max``, then the terms' amplitude so that |V| +
  hypot(S, C) <= ``v_max``; counted in ``clamped``), sends SET_VOLTAGES (in
  the negotiated version's layout) when the values change (or the board
  reports its watchdog tripped) and otherwise a HEARTBEAT every
  ``heartbeat_period_s``, so the board's watchdog stays fed; INACTIVE, it
  sends heartbeats only.  ``sent_terms`` holds the (sin, cos) terms the
  board was last given (zeros whenever it holds 0 V).
- ``on_error`` (via the base class): best effort SET_VOLTAGES 0 + ENABLE 0,
  then the port is closed.

Reconnection: :meth:`SerialBackend.reconnect` retries ``on_configure`` and
``on_activate`` at most every ``reconnect_period_s``; the port is opened by
its path each time, so a symlink that now points at a new pty (the board
emulator's ``--link``) or a re-enumerated USB device is found again.
"""

import math
import os
import select
import time

from . import protocol as P
from .backend import BackendState, BoardInfo, CallbackReturn, HardwareError, MotorStates
from .backend import SystemBackend

__all__ = ['SerialBackend']

HELLO_RETRY_S = 0.1
_ZERO = (0.0, 0.0, 0.0)
#: How fast the board-to-host clock offset may grow [s/s]: crystal drift (100 ppm).
CLOCK_DRIFT = 1e-4


def _serial():
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - pyserial is a declared dependency
        raise HardwareError(f'pyserial is not installed ({exc}): run scripts/setup.sh') from exc
    return serial


class SerialBackend(SystemBackend):
    """The motor board on a serial port."""

    def __init__(self, port, baud=460800, heartbeat_period_s=0.05, link_timeout_s=0.25,
                 report_period_s=0.002, watchdog_s=0.2, handshake_timeout_s=1.0,
                 reconnect_period_s=1.0, clock=time.monotonic):
        super().__init__()
        self.port = port
        self.baud = int(baud)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.link_timeout_s = float(link_timeout_s)
        self.report_period_s = float(report_period_s)
        self.watchdog_s = float(watchdog_s)
        self.handshake_timeout_s = float(handshake_timeout_s)
        self.reconnect_period_s = float(reconnect_period_s)
        self.clock = clock
        self._serial = None
        self.decoder = P.FrameDecoder()
        self.encoder = P.FrameEncoder()
        self._unwrap = [P.PositionUnwrapper() for _ in range(3)]
        self._last_sent = None
        self.sent_terms = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._last_tx = -math.inf
        self._last_rx = -math.inf
        self._last_board_seq = None
        self._last_attempt = -math.inf
        self._acks = []
        self.configurations = 0
        self.counters = dict(frames_sent=0, reports=0, malformed=0, sequence_gaps=0,
                             board_rx_errors=0, board_errors=0, heartbeats=0, clamped=0,
                             angle_terms_dropped=0)
        self.last_board_error = ''
        self.latest = None
        self._reset_clock()

    def _reset_clock(self):
        self._board_raw = None          # last STATE board_time_us (wraps at 2^32)
        self._board_s = 0.0             # board time since the first report [s]
        self._offset = None             # host clock - board time, smallest seen [s]

    def _sample_time(self, raw, received):
        """
        Return the host-clock time at which the board sampled a report.

        The board's own time stamp plus the smallest host-minus-board offset
        seen (the least delayed report), allowed to grow by CLOCK_DRIFT: a
        report that the host reads late (a busy machine) keeps the time it
        was sampled, so speeds from successive stamps are not distorted.
        """
        if self._board_raw is not None:
            step = ((raw - self._board_raw) & 0xFFFFFFFF) * 1e-6
        else:
            step = 0.0
        self._board_raw = raw
        self._board_s += step
        candidate = received - self._board_s
        if self._offset is None:
            self._offset = candidate
        else:
            self._offset = min(self._offset + CLOCK_DRIFT * step, candidate)
        return self._board_s + self._offset

    # -- link --------------------------------------------------------------------------------
    def _open(self):
        serial = _serial()
        if not os.path.exists(self.port):
            raise HardwareError(f'port {self.port} does not exist')
        try:
            self._serial = serial.Serial(self.port, self.baud, timeout=0,
                                         write_timeout=self.link_timeout_s,
                                         exclusive=True)
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            self._serial = None
            raise HardwareError(f'cannot open {self.port}: {exc}') from exc
        self.decoder.reset()
        self.encoder = P.FrameEncoder()
        self._last_board_seq = None
        self._acks = []

    def _close(self):
        port, self._serial = self._serial, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 -- closing a dead port may fail
                pass

    def _send(self, message):
        if self._serial is None:
            raise HardwareError('port not open')
        data = self.encoder.encode(message)
        try:
            self._serial.write(data)
        except Exception as exc:  # noqa: BLE001 -- SerialException, timeout, OSError
            raise HardwareError(f'write to {self.port} failed: {exc}') from exc
        self.counters['frames_sent'] += 1
        self._last_tx = self.clock()

    def _receive(self, timeout):
        """Read what arrives within ``timeout`` s; return the decoded messages."""
        port = self._serial
        if port is None:
            raise HardwareError('port not open')
        try:
            ready, _, _ = select.select([port.fileno()], [], [], max(timeout, 0.0))
            data = port.read(max(port.in_waiting, 1)) if ready else b''
        except Exception as exc:  # noqa: BLE001 -- SerialException, OSError (EIO)
            raise HardwareError(f'read from {self.port} failed: {exc}') from exc
        if ready and not data:
            raise HardwareError(f'{self.port} hung up')
        messages = []
        for frame in self.decoder.feed(data):
            if self._last_board_seq is not None:
                self.counters['sequence_gaps'] += P.sequence_gap(self._last_board_seq,
                                                                 frame.seq)
            self._last_board_seq = frame.seq
            self._last_rx = self.clock()
            versions = ((self.info.protocol_version,) if self.info.protocol_version
                        else P.SUPPORTED_VERSIONS)
            try:
                messages.append(P.decode_message(frame, versions))
            except P.ProtocolError:
                self.counters['malformed'] += 1
        return messages

    def _note(self, msg):
        """Book-keeping of ERROR and ACK messages."""
        if isinstance(msg, P.Error):
            self.counters['board_errors'] += 1
            self.last_board_error = (f'{msg.name} (type 0x{msg.offending_type:02X}, '
                                     f'seq {msg.offending_seq})')
        elif isinstance(msg, P.Ack):
            self._acks.append(msg)

    def _await(self, predicate, timeout, what, resend=None):
        """Receive until ``predicate(msg)`` holds for a message; return that message."""
        deadline = self.clock() + timeout
        next_send = self.clock() + HELLO_RETRY_S
        while True:
            for msg in self._receive(0.01):
                self._note(msg)
                if isinstance(msg, P.Error) and msg.code == P.ErrorCode.UNSUPPORTED_VERSION:
                    raise HardwareError(f'{self.port}: the board speaks no protocol version in '
                                        f'{P.SUPPORTED_VERSIONS[0]}-{P.PROTOCOL_VERSION} '
                                        f'(its newest: {msg.detail})')
                if predicate(msg):
                    return msg
            now = self.clock()
            if now >= deadline:
                raise HardwareError(f'{self.port}: no {what} within {timeout:g} s')
            if resend is not None and now >= next_send:
                self._send(resend)
                next_send = now + HELLO_RETRY_S

    def _acked(self, message, timeout=0.5):
        seq = self.encoder.seq
        self._send(message)
        ack = self._await(lambda m: isinstance(m, (P.Ack, P.Error)) and (
            m.acked_seq == seq if isinstance(m, P.Ack) else m.offending_seq == seq),
            timeout, f'ACK of {type(message).__name__}')
        if isinstance(ack, P.Error) or ack.status != P.ErrorCode.OK:
            code = ack.code if isinstance(ack, P.Error) else ack.status
            raise HardwareError(f'{self.port}: {type(message).__name__} refused: '
                                f'{P.ERROR_NAMES.get(code, code)}')

    # -- hooks -----------------------------------------------------------------------------
    def _configure(self):
        self._open()
        try:
            hello = P.Hello(P.SUPPORTED_VERSIONS[0], P.PROTOCOL_VERSION,
                            int(round(self.report_period_s * 1e6)),
                            int(round(self.watchdog_s * 1e3)))
            self.info = BoardInfo()
            self._send(hello)
            ack = self._await(lambda m: isinstance(m, P.HelloAck), self.handshake_timeout_s,
                              'HELLO_ACK (is a board running this protocol on the port?)',
                              resend=hello)
            if ack.version not in P.SUPPORTED_VERSIONS:
                raise HardwareError(f'{self.port}: the board chose protocol version '
                                    f'{ack.version}, not one of the offered '
                                    f'{P.SUPPORTED_VERSIONS[0]}-{P.PROTOCOL_VERSION}')
        except HardwareError:
            self._close()
            raise
        self.encoder.version = ack.version
        for u in self._unwrap:
            u.reset()
        self._reset_clock()
        self._last_sent = None
        self.sent_terms = (_ZERO, _ZERO)
        self._last_rx = self.clock()
        self.configurations += 1
        return BoardInfo(board_id=ack.board_id, protocol_version=ack.version,
                         n_motors=ack.n_motors,
                         speed_sensing=bool(ack.capabilities & P.CAP_SPEED),
                         position_sensing=bool(ack.capabilities & P.CAP_POSITION),
                         current_sensing=bool(ack.capabilities & P.CAP_CURRENT),
                         angle_terms=(ack.version >= P.ANGLE_TERMS_VERSION
                                      and bool(ack.capabilities & P.CAP_ANGLE_TERMS)),
                         report_period_s=ack.report_period_us * 1e-6,
                         watchdog_s=ack.watchdog_ms * 1e-3, v_max=ack.v_max)

    def _activate(self):
        self._acked(P.Enable(True))
        self._last_sent = (_ZERO, _ZERO, _ZERO)
        self.sent_terms = (_ZERO, _ZERO)

    def _deactivate(self):
        self._send(P.SetVoltages(_ZERO))
        self._last_sent = (_ZERO, _ZERO, _ZERO)
        self.sent_terms = (_ZERO, _ZERO)
        self._acked(P.Enable(False))

    def _cleanup(self):
        self._close()

    def _safe_state(self):
        if self._serial is not None:
            for message in (P.SetVoltages(_ZERO), P.Enable(False)):
                try:
                    self._send(message)
                except HardwareError:
                    break
        self._last_sent = None
        self.sent_terms = (_ZERO, _ZERO)
        self._close()

    def _read(self, timeout):
        newest = None
        for msg in self._receive(timeout):
            if isinstance(msg, P.State):
                newest = msg
                self.counters['reports'] += 1
            else:
                self._note(msg)
        if newest is None:
            if self.clock() - self._last_rx > self.link_timeout_s:
                raise HardwareError(f'no frame from the board on {self.port} for '
                                    f'{self.link_timeout_s:g} s')
            return None
        self.latest = self._states(newest)
        if self.latest.watchdog_tripped:
            self._last_sent = None      # the board holds 0 V until the next SET_VOLTAGES
            self.sent_terms = (_ZERO, _ZERO)
        return self.latest

    def _states(self, msg):
        flags = msg.flags
        self.counters['board_rx_errors'] = msg.board_rx_errors
        positions = velocities = currents = None
        if flags & P.FLAG_POSITION_VALID:
            positions = tuple(u.update(raw) for u, raw in zip(self._unwrap, msg.positions))
        if flags & P.FLAG_SPEED_VALID:
            velocities = tuple(float(v) for v in msg.speeds)
        if flags & P.FLAG_CURRENT_VALID:
            currents = tuple(float(v) for v in msg.currents)
        return MotorStates(stamp=self._sample_time(msg.board_time_us, self.clock()),
                           voltages=tuple(float(v) for v in msg.voltages),
                           positions=positions, velocities=velocities, currents=currents,
                           enabled=bool(flags & P.FLAG_ENABLED),
                           watchdog_tripped=bool(flags & P.FLAG_WATCHDOG),
                           fault=bool(flags & P.FLAG_FAULT),
                           extra={'board_time_us': msg.board_time_us,
                                  'last_host_seq': msg.last_host_seq})

    def _write(self, volts, sin_term, cos_term):
        volts = tuple(float(v) for v in volts)
        terms = (tuple(float(x) for x in sin_term), tuple(float(x) for x in cos_term))
        if not self.info.angle_terms:
            if any(x != 0.0 for t in terms for x in t):
                self.counters['angle_terms_dropped'] += 1
            terms = (_ZERO, _ZERO)
        asked = (volts,) + terms
        if math.isfinite(self.info.v_max):
            out = P.clamp_voltages(*asked, self.info.v_max)
            self.counters['clamped'] += sum(
                a != b for row_a, row_b in zip(asked, out) for a, b in zip(row_a, row_b))
        else:
            out = asked
        if self.state is BackendState.ACTIVE and out != self._last_sent:
            self._send(P.SetVoltages(*out))
            self._last_sent = out
            self.sent_terms = out[1:]
        elif self.clock() - self._last_tx >= self.heartbeat_period_s:
            self._send(P.Heartbeat(int(self.clock() * 1e3) & 0xFFFFFFFF))
            self.counters['heartbeats'] += 1

    # -- reconnection ------------------------------------------------------------------------
    def reconnect(self):
        """
        From UNCONFIGURED or ERROR, try to configure and activate (at most every period).

        Returns True when the backend is ACTIVE afterwards.
        """
        if self.state is BackendState.ACTIVE:
            return True
        now = self.clock()
        if now - self._last_attempt < self.reconnect_period_s:
            return False
        self._last_attempt = now
        if self.state in (BackendState.UNCONFIGURED, BackendState.ERROR):
            if self.on_configure() is not CallbackReturn.SUCCESS:
                return False
        if self.state is BackendState.INACTIVE:
            return self.on_activate() is CallbackReturn.SUCCESS
        return False

    @property
    def frame_counters(self):
        """Every counter of the link, for diagnostics."""
        d = self.decoder
        return dict(frames_received=d.frames, crc_errors=d.crc_errors,
                    length_errors=d.length_errors, rejected_frames=d.rejected,
                    discarded_bytes=d.discarded_bytes, **self.counters)
