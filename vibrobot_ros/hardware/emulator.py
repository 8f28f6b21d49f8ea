"""
Motor-board emulator: the protocol of ``docs/hardware_protocol.md`` behind a pseudo-terminal.

:class:`BoardCore` is the board's logic, bytes in / bytes out at given times,
so tests can drive it without a clock: the handshake (HELLO -> HELLO_ACK with
version negotiation, protocol versions 1 and 2, or 1 only with
``max_version=1``, an older board), ENABLE, SET_VOLTAGES (clamped to
``v_max``, the angle-locked terms of version 2 scaled down so that |V| +
hypot(S, C) <= ``v_max``; non-finite values refused with ERROR OUT_OF_RANGE),
HEARTBEAT -> ACK, a STATE report
every report period, ERROR frames for what it refuses, and the board
watchdog: with no valid frame from the host for the watchdog time the motors
get 0 V (STATE flag WATCHDOG, one ERROR WATCHDOG frame) until the next
SET_VOLTAGES.  The motors are three DC motors of Eq. 11
(:class:`~vibrobot_ros.hardware.motor_bank.MotorBank`, the core's motor
model) under the applied voltages V + S sin(theta) + C cos(theta) (the board
computes the angle-locked part from its angle sensor; the model does so
exactly, as a PWM far faster than the revolution would).  Without speed
sensing (``speed_sensing=False``) the board senses nothing: STATE carries the
applied voltages only, HELLO_ACK advertises no capability, and it refuses
non-zero angle-locked terms (ERROR OUT_OF_RANGE: it has no angle to lock
them to); so does a version-2 session of a board whose HELLO_ACK lacks
capability bit 3.  STATE's ``voltage`` is the applied V (the mean part).

Fault injection (for tests of the host's decoder): ``corrupt_every`` N
flips a CRC bit of every N-th frame sent, ``garbage_every`` N sends 5-40
random bytes (sync bytes included) after every N-th frame, ``drop_every`` N
skips every N-th frame after numbering it (a sequence gap).

:class:`BoardEmulator` serves a core on the master side of a pty pair
(``os.openpty``) in real time; the host opens the slave side, or a stable
symlink to it (``link``), since a new emulator gets a new ``/dev/pts/N``.
The emulator keeps the slave open itself, so the master never sees a hang-up
when a host closes or dies, and writes without blocking: frames nobody reads
are dropped once the pty's buffer is full (counted in ``tx_dropped``).
"""

import errno
import math
import os
import random
import select
import threading
import time
import tty

import numpy as np

from . import protocol as P
from .motor_bank import MotorBank

__all__ = ['BoardCore', 'BoardEmulator', 'DEFAULT_REPORT_PERIOD_S', 'DEFAULT_WATCHDOG_S']

DEFAULT_REPORT_PERIOD_S = 0.002
DEFAULT_WATCHDOG_S = 0.2
REPORT_PERIOD_RANGE_US = (500, 60000)
WATCHDOG_RANGE_MS = (20, 5000)
BOARD_ID = 'VBEMU-1'


class BoardCore:
    """The motor board's logic at explicit times: ``receive(data, now)``, ``poll(now)``."""

    def __init__(self, params, speed_sensing=True, watchdog_s=DEFAULT_WATCHDOG_S,
                 report_period_s=DEFAULT_REPORT_PERIOD_S, v_max=3.0, corrupt_every=0,
                 garbage_every=0, drop_every=0, seed=0, log=None,
                 max_version=P.PROTOCOL_VERSION):
        for name, value in (('watchdog_s', watchdog_s), ('report_period_s', report_period_s),
                            ('v_max', v_max)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        for name, value in (('corrupt_every', corrupt_every), ('garbage_every', garbage_every),
                            ('drop_every', drop_every)):
            if not isinstance(value, int) or value < 0:
                raise ValueError(f'{name} must be an integer >= 0, got {value!r}')
        self.versions = tuple(v for v in P.SUPPORTED_VERSIONS
                              if isinstance(max_version, int) and v <= max_version)
        if not self.versions:
            raise ValueError(f'max_version must be an integer >= {P.SUPPORTED_VERSIONS[0]}, '
                             f'got {max_version!r}')
        self.motors = MotorBank(params)
        self.speed_sensing = bool(speed_sensing)
        self.capabilities = (P.CAP_SPEED | P.CAP_POSITION | P.CAP_CURRENT
                             if self.speed_sensing else 0)
        self.default_watchdog_s = float(watchdog_s)
        self.default_report_period_s = float(report_period_s)
        self.v_max = float(v_max)
        self.corrupt_every, self.garbage_every, self.drop_every = (
            corrupt_every, garbage_every, drop_every)
        self._rng = random.Random(seed)
        self._log_sink = log
        self.decoder = P.FrameDecoder()
        self.encoder = P.FrameEncoder()
        self.malformed = 0          # valid frames holding no valid message
        self.sent = 0
        self.t0 = None
        self.t = None               # board time of the motor model [s, clock units]
        self._disconnect()

    def _disconnect(self):
        """Back to the power-on state: no host, disabled, 0 V."""
        self.configured = False
        self.enabled = False
        self.watchdog_tripped = False
        self.version = self.versions[-1]
        self.watchdog_s = self.default_watchdog_s
        self.report_period_s = self.default_report_period_s
        self.last_rx = None
        self.last_host_seq = 0
        self.next_report = None
        self.motors.set_voltages((0.0, 0.0, 0.0))

    def _log(self, text):
        if self._log_sink is not None:
            t = 0.0 if self.t is None else self.t - self.t0
            self._log_sink(f'[board time {t:.3f} s] {text}')

    # -- counters ---------------------------------------------------------------------
    @property
    def rx_errors(self):
        """Frames rejected by the board: bad CRC or length, or no valid message."""
        return self.decoder.rejected + self.malformed

    # -- time -------------------------------------------------------------------------
    def _advance(self, now):
        if self.t is None:
            self.t0 = self.t = now
        if now > self.t:
            self.motors.advance(now - self.t)
            self.t = now

    # -- output -------------------------------------------------------------------------
    def _frame(self, message):
        """Encode a message, applying the fault injection; return the bytes to send."""
        data = self.encoder.encode(message)
        n = self.encoder.frames
        if self.drop_every and n % self.drop_every == 0:
            return b''
        if self.corrupt_every and n % self.corrupt_every == 0:
            data = data[:-1] + bytes([data[-1] ^ 0x01])
        if self.garbage_every and n % self.garbage_every == 0:
            junk = bytes(self._rng.randrange(256) for _ in range(self._rng.randrange(5, 41)))
            data += junk[:2] + P.SYNC + junk[2:]   # a sync word in it: the decoder must resync
        self.sent += 1
        return data

    def _error(self, code, frame=None, detail=0):
        return self._frame(P.Error(code, frame.type if frame else 0, frame.seq if frame else 0,
                                   detail))

    # -- input --------------------------------------------------------------------------
    def receive(self, data, now):
        """Process bytes from the host at time ``now``; return the bytes to send back."""
        self._advance(now)
        out = b''
        for frame in self.decoder.feed(data):
            out += self._handle(frame, now)
        return out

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
        return caps

    def _handle(self, frame, now):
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
            return self._hello(msg, frame, now)
        if not self.configured:
            return self._error(P.ErrorCode.NOT_CONFIGURED, frame)
        self.last_rx = now              # every valid frame feeds the watchdog
        self.last_host_seq = frame.seq
        if isinstance(msg, P.Heartbeat):
            return self._frame(P.Ack(frame.type, frame.seq, P.ErrorCode.OK))
        if isinstance(msg, P.Enable):
            self.enabled = msg.enable
            self.motors.set_voltages((0.0, 0.0, 0.0))
            self.watchdog_tripped = False
            self._log('motors enabled' if msg.enable else 'motors disabled (0 V)')
            return self._frame(P.Ack(frame.type, frame.seq, P.ErrorCode.OK))
        if isinstance(msg, P.SetVoltages):
            if not self.enabled:
                return self._error(P.ErrorCode.NOT_ENABLED, frame)
            values = np.array([msg.volts, msg.sin_term, msg.cos_term], dtype=float)
            if not np.all(np.isfinite(values)):
                self.malformed += 1
                return self._error(P.ErrorCode.OUT_OF_RANGE, frame)
            if msg.has_terms and not self.angle_terms:
                self.malformed += 1
                self._log('rejected SET_VOLTAGES: angle-locked terms without angle sensing')
                return self._error(P.ErrorCode.OUT_OF_RANGE, frame)
            self.motors.set_voltages(*P.clamp_voltages(*values, self.v_max))
            if self.watchdog_tripped:
                self._log('commands resumed after the watchdog')
            self.watchdog_tripped = False
            return b''
        return b''

    def _hello(self, msg, frame, now):
        version = P.negotiate_version(msg.min_version, msg.max_version, self.versions)
        if version is None:
            self._log(f'HELLO for versions {msg.min_version}-{msg.max_version}: unsupported')
            return self._error(P.ErrorCode.UNSUPPORTED_VERSION, frame, self.versions[-1])
        self._disconnect()
        self.configured = True
        self.version = version
        self.encoder.version = version
        if msg.report_period_us:
            lo, hi = REPORT_PERIOD_RANGE_US
            self.report_period_s = min(max(msg.report_period_us, lo), hi) * 1e-6
        if msg.watchdog_ms:
            lo, hi = WATCHDOG_RANGE_MS
            self.watchdog_s = min(max(msg.watchdog_ms, lo), hi) * 1e-3
        self.last_rx = now
        self.last_host_seq = frame.seq
        self.next_report = now + self.report_period_s
        self._log(f'host connected: protocol version {version}, report period '
                  f'{self.report_period_s * 1e3:g} ms, watchdog {self.watchdog_s * 1e3:g} ms, '
                  f'angle-locked terms {"on" if self.angle_terms else "off"}')
        return self._frame(P.HelloAck(version, 3, self.session_capabilities,
                                      int(round(self.report_period_s * 1e6)),
                                      int(round(self.watchdog_s * 1e3)), self.v_max, BOARD_ID))

    # -- periodic -------------------------------------------------------------------------
    def poll(self, now):
        """Run the watchdog and the report timer at ``now``; return the bytes to send."""
        self._advance(now)
        if not self.configured:
            return b''
        out = b''
        if (self.enabled and not self.watchdog_tripped
                and now - self.last_rx > self.watchdog_s):
            self.motors.set_voltages((0.0, 0.0, 0.0))
            self.watchdog_tripped = True
            self._log(f'watchdog: no frame from the host for {self.watchdog_s * 1e3:g} ms: '
                      'motors 0 V')
            out += self._error(P.ErrorCode.WATCHDOG)
        if now >= self.next_report:
            out += self._frame(self.state(now))
            self.next_report += self.report_period_s
            if self.next_report <= now:     # far behind: no backlog of reports
                self.next_report = now + self.report_period_s
        return out

    def next_deadline(self):
        """Return the next time :meth:`poll` has work (None before the handshake)."""
        if not self.configured:
            return None
        deadline = self.next_report
        if self.enabled and not self.watchdog_tripped:
            deadline = min(deadline, self.last_rx + self.watchdog_s)
        return deadline

    def state(self, now):
        """Return the STATE message for time ``now``."""
        m = self.motors
        flags = ((P.FLAG_ENABLED if self.enabled else 0)
                 | (P.FLAG_WATCHDOG if self.watchdog_tripped else 0))
        if self.speed_sensing:
            flags |= P.FLAG_SPEED_VALID | P.FLAG_POSITION_VALID | P.FLAG_CURRENT_VALID
            positions = tuple(P.angle_to_counts(th) for th in m.theta)
            speeds, currents = tuple(m.omega.tolist()), tuple(m.currents().tolist())
        else:
            positions, speeds, currents = (0, 0, 0), (math.nan,) * 3, (math.nan,) * 3
        board_us = int(round((now - self.t0) * 1e6))
        return P.State(board_us, flags, self.last_host_seq, self.rx_errors,
                       tuple(m.volts.tolist()), positions, speeds, currents)


class BoardEmulator:
    """A :class:`BoardCore` served on a pseudo-terminal in real time."""

    def __init__(self, core, link=None, clock=time.monotonic):
        self.core = core
        self.link = link
        self.clock = clock
        self.master = self.slave = None
        self.device = None
        self.tx_dropped = 0
        self._lock = threading.Lock()

    def open(self):
        """Create the pty pair (and the symlink); return the path the host should open."""
        master, slave = os.openpty()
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
        if not data:
            return
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EAGAIN):
                raise
            n = 0
        if n < len(data):
            self.tx_dropped += 1        # nobody reads: the rest of the frame is lost

    def step(self, max_wait=0.001):
        """Wait up to ``max_wait`` s for input or the next deadline, then serve once."""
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
            out = core.receive(data, now) if data else b''
            out += core.poll(now)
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
