"""
The backend contract over a serial port (pyserial), speaking protocol versions 1-3.

:class:`SerialBackend` implements :class:`~.backend.SystemBackend`:

- ``on_configure``: opens ``port`` (8N1, ``baud``; a pty or USB CDC port
  ignores the rate), flushes stale input, sends HELLO (versions 1-3, the
  requested report period and watchdog) every 0.1 s until HELLO_ACK, for at
  most ``handshake_timeout_s``.  The board picks the newest common version;
  the acknowledged version and capabilities say what it is: a board that
  runs the fast loop (version 3, capability BOARD_LOOP: ``info.board_loop``)
  or a voltage pass-through (versions 1-2, or a board without angle
  sensing), whether it senses speeds, whether it applies angle-locked
  voltage terms (``info.angle_terms``).
- ``on_activate`` / ``on_deactivate``: ENABLE 1 / STOP (or SET_VOLTAGES 0) +
  ENABLE 0, each confirmed by an ACK.
- ``read``: takes what the port has (waiting up to ``timeout``), decodes
  frames (:class:`~.protocol.FrameDecoder`, which counts rejected frames and
  resyncs) and returns every STATE as :class:`~.backend.MotorStates` (angles
  unwrapped from the wire's 1/65536-turn counts, stamped with the board's
  sampling time on the host clock, see ``_sample_time``) and every STATUS as
  a :class:`~vibrobot_ros.board.status.BoardStatus` (its message completed
  from the STATUS_TEXT frames that follow, :class:`StatusAssembler`), the
  event reports in the board's order with none missing: a gap in their
  numbers is asked for again with REPLAY (:class:`EventSequencer`).  No
  valid frame for ``link_timeout_s``, or the port failing (a vanished pty
  reads EIO), is an error; so is a write that cannot go out within
  ``link_timeout_s`` (the board does not read), and a frame that needs an
  acknowledgement getting none after ``ack_retries`` tries.
- ``write(command)``: a :class:`~.backend.SpeedCommand` goes as SET_SPEEDS, a
  :class:`~.backend.VoltageCommand` as SET_VOLTAGES (to a pass-through board
  clamped as it clamps, the angle terms dropped where it cannot apply them,
  both counted), a :class:`~.backend.StopCommand` as STOP (SET_VOLTAGES 0 to
  a board of version 1-2), a :class:`~.backend.ProgramCommand` as
  PROGRAM_BEGIN, PROGRAM_BLOCKS (5 blocks a frame) and PROGRAM_COMMIT, each
  frame acknowledged and resent when its acknowledgement does not come
  within ``ack_timeout_s`` (every one of them is idempotent).  Speeds and
  programs to a pass-through board are refused with the reason, as is a
  program the board refuses (its STATUS REJECTED report says why).  With no
  command a HEARTBEAT goes out when nothing was sent for
  ``heartbeat_period_s``: it keeps the link alive (and a pass-through
  board's link watchdog fed), but not a board loop's command timeout, which
  only commands feed.
- ``on_error`` (via the base class): best effort STOP / SET_VOLTAGES 0 +
  ENABLE 0, then the port is closed.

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
from .backend import ProgramCommand, Reports, SpeedCommand, StopCommand, SystemBackend
from .backend import VoltageCommand
from ..board.status import BoardStatus, EV_PERIODIC

__all__ = ['SerialBackend', 'StatusAssembler']

HELLO_RETRY_S = 0.1
_ZERO = (0.0, 0.0, 0.0)
#: How fast the board-to-host clock offset may grow [s/s]: crystal drift (100 ppm).
CLOCK_DRIFT = 1e-4
#: Appended to a message whose STATUS_TEXT frames were lost.
TRUNCATED = '...'


class _NoAnswer(HardwareError):
    """No answer to a frame within its time (the link may still be fine: resend)."""


def _serial():
    try:
        import serial
    except ImportError as exc:  # pragma: no cover - pyserial is a declared dependency
        raise HardwareError(f'pyserial is not installed ({exc}): run scripts/setup.sh') from exc
    return serial


def status_report(msg, message):
    """Return the :class:`BoardStatus` of a STATUS frame ``msg`` with the whole ``message``."""
    return BoardStatus(
        t=msg.board_time_us * 1e-6, state=msg.state, fault=msg.fault, event=msg.event,
        program_id=msg.program_id, block_index=msg.block_index, block_id=msg.block_id,
        blocks_done=msg.blocks_done, blocks_total=msg.blocks_total,
        revolutions=msg.revolutions, speed=tuple(msg.speed), setpoint=tuple(msg.setpoint),
        voltage=tuple(msg.voltage), phase_error=tuple(msg.phase_error), message=message)


class StatusAssembler:
    """
    STATUS frames (and the STATUS_TEXT frames completing their messages) to BoardStatus.

    ``feed(seq, msg)`` with every message received, in order (``seq``: its
    frame's SEQ); returns the reports completed.  A STATUS whose message is
    longer than its frame holds waits for its STATUS_TEXT frames; any other
    frame in between ends the wait (the text was lost: the report goes out
    with what arrived and ``...``).  A periodic report (which gets no
    STATUS_TEXT) takes the last whole message when that begins with its 40
    bytes and has its length.
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget a report waiting for its text (a new session)."""
        self._pending = None        # (seq, Status, bytearray)
        self._last_full = b''
        self.truncated = 0

    def _emit_pending(self, out):
        if self._pending is not None:
            _, msg, text = self._pending
            self._pending = None
            self.truncated += 1
            out.append((msg, status_report(msg, text.decode('utf-8', 'ignore') + TRUNCATED)))

    def flush(self):
        """Return the report still waiting for its text, if any (with what arrived)."""
        out = []
        self._emit_pending(out)
        return [report for _, report in out]

    def feed(self, seq, msg):
        """
        Take one received message; return the reports completed by it.

        A list of ``(Status, BoardStatus)``: the STATUS frame (its ``event`` and
        ``event_seq``) and its report with the whole message.
        """
        out = []
        if isinstance(msg, P.StatusText):
            pending = self._pending
            if pending is None or msg.status_seq != pending[0]:
                return out
            _, status, text = pending
            if msg.offset != len(text):
                self._emit_pending(out)
                return out
            text += msg.chunk
            if len(text) >= status.message_len:
                self._pending = None
                self._last_full = bytes(text)
                out.append((status, status_report(status, text.decode('utf-8', 'replace'))))
            return out
        self._emit_pending(out)
        if not isinstance(msg, P.Status):
            return out
        head = msg.raw_message
        if len(head) >= msg.message_len:
            self._last_full = head
            out.append((msg, status_report(msg, head.decode('utf-8', 'replace'))))
        elif msg.event == EV_PERIODIC:
            last = self._last_full
            if len(last) == msg.message_len and last.startswith(head):
                out.append((msg, status_report(msg, last.decode('utf-8', 'replace'))))
            else:
                out.append((msg, status_report(msg, head.decode('utf-8', 'ignore')
                                               + TRUNCATED)))
        else:
            self._pending = (seq, msg, bytearray(head))
        return out


class EventSequencer:
    """
    The board's event reports in order, none lost: gaps are asked for again (REPLAY).

    ``take(frame, report, now)`` with each STATUS (the :class:`~.protocol.
    Status` frame and its report) returns the reports to pass on: a periodic
    one at once; an event report when it is the next event number, with the
    ones held behind it.  An event number missing (a later event, or a
    periodic report naming a newer event than the last one taken) opens a
    gap: :meth:`replay_from` says from which number to ask the board again
    (at most every ``retry_s``), and the events after the gap wait for it;
    after ``give_up_s`` the gap is skipped (``lost`` counts the events that
    never came) and the waiting ones go on.  Events that come twice (a
    replay of one already passed on) are dropped.
    """

    def __init__(self, give_up_s=0.5, retry_s=0.1):
        self.give_up_s = float(give_up_s)
        self.retry_s = float(retry_s)
        self.lost = 0
        self.recovered = 0
        self.reset()

    def reset(self):
        """Start afresh (a new session): the next STATUS sets where the numbering stands."""
        self._next = None           # the number of the next event to pass on
        self._newest = None         # the newest event number the board has named
        self._held = {}             # event number -> report waiting for a gap
        self._gap_since = None
        self._asked = -math.inf

    @property
    def gap(self):
        """True while an event is missing."""
        return self._next is not None and self._newest is not None and \
            P.event_seq_diff(self._newest, self._next) >= 0

    def _update_gap(self, now):
        if self.gap:
            if self._gap_since is None:
                self._gap_since = now
        else:
            self._gap_since = None
            self._asked = -math.inf

    def take(self, frame, report, now):
        """Take one STATUS; return the reports to pass on now, in order."""
        seq = frame.event_seq
        if frame.event == EV_PERIODIC:
            if self._next is None:
                self._next = (seq + 1) & 0xFFFF
            if self._newest is None or P.event_seq_diff(seq, self._newest) > 0:
                self._newest = seq
            self._update_gap(now)
            return [report]
        if self._next is None:
            self._next = seq
        ahead = P.event_seq_diff(seq, self._next)
        if ahead < 0 or seq in self._held:
            return []                # had it already (a replay)
        if self._newest is None or P.event_seq_diff(seq, self._newest) > 0:
            self._newest = seq
        if self._gap_since is not None and ahead == 0:
            self.recovered += 1
        self._held[seq] = report
        out = self._release()
        self._update_gap(now)
        return out

    def _release(self):
        out = []
        while self._next in self._held:
            out.append(self._held.pop(self._next))
            self._next = (self._next + 1) & 0xFFFF
        return out

    def replay_from(self, now):
        """Return the event number to ask the board for again now, or None."""
        if not self.gap or now - self._asked < self.retry_s:
            return None
        self._asked = now
        return self._next

    def expire(self, now):
        """Skip a gap open for longer than ``give_up_s``; return the reports that then go on."""
        if self._gap_since is None or now - self._gap_since < self.give_up_s:
            return []
        out = []
        while self.gap:
            if self._next in self._held:
                out += self._release()
            else:
                self.lost += 1
                self._next = (self._next + 1) & 0xFFFF
        self._gap_since = None
        self._asked = -math.inf
        return out


class SerialBackend(SystemBackend):
    """The motor board on a serial port."""

    def __init__(self, port, baud=460800, heartbeat_period_s=0.05, link_timeout_s=0.25,
                 report_period_s=0.005, watchdog_s=0.5, handshake_timeout_s=1.0,
                 reconnect_period_s=1.0, ack_timeout_s=0.5, ack_retries=3,
                 clock=time.monotonic):
        super().__init__()
        self.port = port
        self.baud = int(baud)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.link_timeout_s = float(link_timeout_s)
        self.report_period_s = float(report_period_s)
        self.watchdog_s = float(watchdog_s)
        self.handshake_timeout_s = float(handshake_timeout_s)
        self.reconnect_period_s = float(reconnect_period_s)
        self.ack_timeout_s = float(ack_timeout_s)
        self.ack_retries = int(ack_retries)
        self.clock = clock
        self._serial = None
        self.decoder = P.FrameDecoder()
        self.encoder = P.FrameEncoder()
        self.assembler = StatusAssembler()
        self.events = EventSequencer()
        self._unwrap = [P.PositionUnwrapper() for _ in range(3)]
        self.sent_terms = (_ZERO, _ZERO)
        self._last_tx = -math.inf
        self._last_rx = -math.inf
        self._last_board_seq = None
        self._last_attempt = -math.inf
        self._acks = []
        self._reports = Reports()
        self.configurations = 0
        self.counters = dict(frames_sent=0, reports=0, statuses=0, malformed=0,
                             sequence_gaps=0, board_rx_errors=0, board_errors=0, heartbeats=0,
                             clamped=0, angle_terms_dropped=0, resent=0, programs=0,
                             replays_asked=0)
        self.last_board_error = ''
        self.latest = None
        self._reset_clock()

    def _reset_clock(self):
        self._board_raw = None          # last STATE board_time_us (wraps at 2^32)
        self._board_s = 0.0             # board time of the last STATE [s]
        self._offset = None             # host clock - board time, smallest seen [s]

    def _sample_time(self, raw, received):
        """
        Return ``(board time, host-clock time)`` at which the board sampled a report.

        The board's own time stamp plus the smallest host-minus-board offset
        seen (the least delayed report), allowed to grow by CLOCK_DRIFT: a
        report that the host reads late (a busy machine) keeps the time it
        was sampled, so speeds from successive stamps are not distorted.
        """
        if self._board_raw is not None:
            step = ((raw - self._board_raw) & 0xFFFFFFFF) * 1e-6
            self._board_s += step
        else:
            step = 0.0
            self._board_s = raw * 1e-6
        self._board_raw = raw
        candidate = received - self._board_s
        if self._offset is None:
            self._offset = candidate
        else:
            self._offset = min(self._offset + CLOCK_DRIFT * step, candidate)
        return self._board_s, self._board_s + self._offset

    @property
    def board_time(self):
        """The board's time of its newest report [s] (0 before any)."""
        return self._board_s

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
        self.assembler.reset()
        self.events.reset()
        self.encoder = P.FrameEncoder()
        self._last_board_seq = None
        self._acks = []
        self._reports = Reports()

    def _close(self):
        port, self._serial = self._serial, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 -- closing a dead port may fail
                pass

    def _send(self, message):
        """Send one message; return the SEQ it went out with."""
        if self._serial is None:
            raise HardwareError('port not open')
        seq = self.encoder.seq
        data = self.encoder.encode(message)
        try:
            self._serial.write(data)
        except Exception as exc:  # noqa: BLE001 -- SerialException, timeout, OSError
            raise HardwareError(f'write to {self.port} failed: {exc}') from exc
        self.counters['frames_sent'] += 1
        self._last_tx = self.clock()
        return seq

    def _receive(self, timeout):
        """Read what arrives within ``timeout`` s; file every message it holds."""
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
        for frame in self.decoder.feed(data):
            if self._last_board_seq is not None:
                self.counters['sequence_gaps'] += P.sequence_gap(self._last_board_seq,
                                                                 frame.seq)
            self._last_board_seq = frame.seq
            self._last_rx = self.clock()
            versions = ((self.info.protocol_version,) if self.info.protocol_version
                        else P.SUPPORTED_VERSIONS)
            try:
                msg = P.decode_message(frame, versions)
            except P.ProtocolError:
                self.counters['malformed'] += 1
                continue
            self._file(frame.seq, msg)

    def _file(self, seq, msg):
        """Book-keeping of one received message."""
        now = self.clock()
        for frame, report in self.assembler.feed(seq, msg):
            self.counters['statuses'] += 1
            self._reports.statuses.extend(self.events.take(frame, report, now))
        if isinstance(msg, P.State):
            self.counters['reports'] += 1
            self.latest = self._states(msg)
            self._reports.states.append(self.latest)
        elif isinstance(msg, P.Error):
            self.counters['board_errors'] += 1
            self.last_board_error = (f'{msg.name} (type 0x{msg.offending_type:02X}, '
                                     f'seq {msg.offending_seq}, detail {msg.detail})')
            self._acks.append(msg)
        elif isinstance(msg, (P.Ack, P.HelloAck)):
            self._acks.append(msg)

    def _await(self, predicate, timeout, what, resend=None):
        """Receive until ``predicate(msg)`` holds for an ACK, ERROR or HELLO_ACK; return it."""
        deadline = self.clock() + timeout
        next_send = self.clock() + HELLO_RETRY_S
        while True:
            self._receive(0.01)
            acks, self._acks = self._acks, []
            for msg in acks:
                if isinstance(msg, P.Error) and msg.code == P.ErrorCode.UNSUPPORTED_VERSION:
                    raise HardwareError(f'{self.port}: the board speaks no protocol version in '
                                        f'{P.SUPPORTED_VERSIONS[0]}-{P.PROTOCOL_VERSION} '
                                        f'(its newest: {msg.detail})')
                if predicate(msg):
                    return msg
            now = self.clock()
            if now >= deadline:
                raise _NoAnswer(f'{self.port}: no {what} within {timeout:g} s')
            if resend is not None and now >= next_send:
                self._send(resend)
                next_send = now + HELLO_RETRY_S

    def _request(self, message):
        """
        Send a message the board acknowledges; return None (ACK OK) or the ERROR / bad ACK.

        Resent (a new SEQ) when no answer comes within ``ack_timeout_s``; after
        ``ack_retries`` tries the link has failed (HardwareError).
        """
        name = type(message).__name__
        for attempt in range(max(1, self.ack_retries)):
            if attempt:
                self.counters['resent'] += 1
            seq = self._send(message)

            def answer(m, seq=seq):
                if isinstance(m, P.Ack):
                    return m.acked_seq == seq
                return isinstance(m, P.Error) and m.offending_seq == seq
            try:
                reply = self._await(answer, self.ack_timeout_s, f'ACK of {name}')
            except _NoAnswer:
                continue
            if isinstance(reply, P.Ack) and reply.status == P.ErrorCode.OK:
                return None
            return reply
        raise HardwareError(f'{self.port}: no ACK of {name} after {self.ack_retries} tries')

    def _acked(self, message):
        """Send a message that must be acknowledged with OK (HardwareError otherwise)."""
        reply = self._request(message)
        if reply is not None:
            code = reply.code if isinstance(reply, P.Error) else reply.status
            raise HardwareError(f'{self.port}: {type(message).__name__} refused: '
                                f'{P.ERROR_NAMES.get(code, code)}')

    # -- hooks -----------------------------------------------------------------------------
    def _configure(self):
        self._open()
        watchdog_ms = (P.WATCHDOG_OFF if self.watchdog_s <= 0.0
                       else min(int(round(self.watchdog_s * 1e3)), P.WATCHDOG_OFF - 1))
        try:
            hello = P.Hello(P.SUPPORTED_VERSIONS[0], P.PROTOCOL_VERSION,
                            int(round(self.report_period_s * 1e6)), watchdog_ms)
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
        self.sent_terms = (_ZERO, _ZERO)
        self._last_rx = self.clock()
        self._reports = Reports()
        self.configurations += 1
        caps = ack.capabilities
        return BoardInfo(board_id=ack.board_id, protocol_version=ack.version,
                         n_motors=ack.n_motors, speed_sensing=bool(caps & P.CAP_SPEED),
                         position_sensing=bool(caps & P.CAP_POSITION),
                         current_sensing=bool(caps & P.CAP_CURRENT),
                         angle_terms=(ack.version >= P.ANGLE_TERMS_VERSION
                                      and bool(caps & P.CAP_ANGLE_TERMS)),
                         board_loop=(ack.version >= P.BOARD_LOOP_VERSION
                                     and bool(caps & P.CAP_BOARD_LOOP)),
                         report_period_s=ack.report_period_us * 1e-6,
                         watchdog_s=(0.0 if ack.watchdog_ms == P.WATCHDOG_OFF
                                     else ack.watchdog_ms * 1e-3),
                         v_max=ack.v_max)

    def _zero_message(self):
        """Return the message that stops the motors in this session."""
        if self.info.protocol_version >= P.BOARD_LOOP_VERSION:
            return P.Stop()
        return P.SetVoltages(_ZERO)

    def _activate(self):
        self._acked(P.Enable(True))
        self.sent_terms = (_ZERO, _ZERO)

    def _deactivate(self):
        if self.info.protocol_version >= P.BOARD_LOOP_VERSION:
            self._acked(P.Stop())
        else:
            self._send(P.SetVoltages(_ZERO))
        self.sent_terms = (_ZERO, _ZERO)
        self._acked(P.Enable(False))

    def _cleanup(self):
        self._close()

    def _safe_state(self):
        if self._serial is not None:
            for message in (self._zero_message(), P.Enable(False)):
                try:
                    self._send(message)
                except HardwareError:
                    break
        self.sent_terms = (_ZERO, _ZERO)
        self._close()

    def _read(self, timeout):
        self._receive(timeout)
        self._acks.clear()              # answers matter only while a request waits for one
        now = self.clock()
        first = self.events.replay_from(now) if self.info.board_loop else None
        if first is not None:
            self._send(P.Replay(first))
            self.counters['replays_asked'] += 1
        self._reports.statuses.extend(self.events.expire(now))
        reports, self._reports = self._reports, Reports()
        if not reports.states and not reports.statuses and \
                self.clock() - self._last_rx > self.link_timeout_s:
            raise HardwareError(f'no frame from the board on {self.port} for '
                                f'{self.link_timeout_s:g} s')
        if self.latest is not None and self.latest.watchdog_tripped:
            self.sent_terms = (_ZERO, _ZERO)   # the board holds 0 V
        return reports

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
        board_time, stamp = self._sample_time(msg.board_time_us, self.clock())
        return MotorStates(stamp=stamp, board_time=board_time,
                           voltages=tuple(float(v) for v in msg.voltages),
                           positions=positions, velocities=velocities, currents=currents,
                           enabled=bool(flags & P.FLAG_ENABLED),
                           watchdog_tripped=bool(flags & P.FLAG_WATCHDOG),
                           fault=bool(flags & P.FLAG_FAULT),
                           extra={'board_time_us': msg.board_time_us,
                                  'last_host_seq': msg.last_host_seq})

    def _write(self, command):
        if command is None:
            if self.clock() - self._last_tx >= self.heartbeat_period_s:
                self._send(P.Heartbeat(int(self.clock() * 1e3) & 0xFFFFFFFF))
                self.counters['heartbeats'] += 1
            return ''
        if isinstance(command, VoltageCommand):
            return self._write_voltages(command)
        if isinstance(command, ProgramCommand) and not command.program.blocks \
                and not command.append:
            command = StopCommand(f'stopped by program {command.program.program_id}')
        if isinstance(command, StopCommand):
            if self.info.protocol_version >= P.BOARD_LOOP_VERSION:
                reply = self._request(P.Stop())
                if reply is not None:
                    return f'the board refused STOP: {self._reply_text(reply)}'
            else:
                self._send(P.SetVoltages(_ZERO))
            self.sent_terms = (_ZERO, _ZERO)
            return ''
        if isinstance(command, SpeedCommand) and not any(command.omega) \
                and not self.info.board_loop:
            self._send(P.SetVoltages(_ZERO))      # speeds 0 is a stop, which any board takes
            self.sent_terms = (_ZERO, _ZERO)
            return ''
        if not self.info.board_loop:
            what = 'OMEGA commands' if isinstance(command, SpeedCommand) else 'step programs'
            return (f'{what} need a board that runs the fast loop (protocol version '
                    f'{P.BOARD_LOOP_VERSION}, capability BOARD_LOOP); board '
                    f'{self.info.board_id!r} is a voltage pass-through (protocol version '
                    f'{self.info.protocol_version}'
                    f'{"" if self.info.position_sensing else ", no angle sensing"}): only '
                    'VOLTAGE commands go through, and no control loop runs on the host')
        if isinstance(command, SpeedCommand):
            self._send(P.SetSpeeds(tuple(float(w) for w in command.omega)))
            return ''
        if isinstance(command, ProgramCommand):
            return self._write_program(command.program, command.append)
        raise TypeError(f'unknown command {command!r}')

    def _write_voltages(self, command):
        volts = tuple(float(v) for v in command.volts)
        terms = (tuple(float(x) for x in command.sin_term),
                 tuple(float(x) for x in command.cos_term))
        if not self.info.angle_terms:
            if any(x != 0.0 for t in terms for x in t):
                self.counters['angle_terms_dropped'] += 1
            terms = (_ZERO, _ZERO)
        asked = (volts,) + terms
        if not self.info.board_loop and math.isfinite(self.info.v_max):
            out = P.clamp_voltages(*asked, self.info.v_max)   # as the board clamps
            self.counters['clamped'] += sum(
                a != b for row_a, row_b in zip(asked, out) for a, b in zip(row_a, row_b))
        else:
            out = asked      # a board loop refuses (STATUS REJECTED) what is above its limits
        self._send(P.SetVoltages(*out))
        self.sent_terms = out[1:]
        return ''

    @staticmethod
    def _reply_text(reply):
        if isinstance(reply, P.Error):
            return f'{reply.name} (detail {reply.detail})'
        return P.ERROR_NAMES.get(reply.status, f'code {reply.status}')

    def _write_program(self, program, append):
        """Upload ``program`` (BEGIN, BLOCKS, COMMIT); return '' or why the board refused it."""
        pid = int(program.program_id)
        blocks = program.blocks
        records = [P.pack_block(b.omega, b.revolutions, b.stop_phase, b.block_id)
                   for b in blocks]
        steps = [P.ProgramBegin(pid, len(records), bool(append))]
        for first in range(0, len(records), P.BLOCKS_PER_FRAME):
            steps.append(P.ProgramBlocks(pid, first,
                                         tuple(records[first:first + P.BLOCKS_PER_FRAME])))
        steps.append(P.ProgramCommit(pid, len(records), P.block_checksum(records)))
        for message in steps:
            reply = self._request(message)
            if reply is not None:
                return (f'the board refused program {pid} at {type(message).__name__}: '
                        f'{self._reply_text(reply)}')
        self.counters['programs'] += 1
        return ''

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
                    discarded_bytes=d.discarded_bytes, truncated_messages=self.assembler.truncated,
                    events_recovered=self.events.recovered, events_lost=self.events.lost,
                    **self.counters)
