"""
The motor-board serial protocol (versions 1-3): frames, CRC, messages, a streaming decoder.

``docs/hardware_protocol.md`` is the specification a firmware implements; this
module is its reference implementation, used by the host
(:mod:`.serial_backend`) and by the board emulator (:mod:`.emulator`).

Frame (all multi-byte fields little-endian)::

    0xA5 0x5A | LEN | VER | TYPE | SEQ | PAYLOAD (LEN bytes) | CRC16 (2 bytes, LE)

``CRC16`` is CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no
reflection, no final XOR; check value 0x29B1 for ``b'123456789'``) over LEN,
VER, TYPE, SEQ and the payload.  ``SEQ`` counts the frames each side sends
(modulo 256); the receiver counts gaps.  ``VER`` is the payload layout's
protocol version; the frame layout itself never changes, and the HELLO /
HELLO_ACK payloads are the same in every version, so that a host and a board
can always negotiate.

:class:`FrameDecoder` takes the byte stream in arbitrary chunks, finds frames,
and after a bad frame (CRC mismatch, length beyond :data:`MAX_PAYLOAD`)
resumes the search one byte after the rejected sync word, so a good frame
hidden in garbage is not lost.  It counts accepted frames, rejected frames by
reason and discarded bytes.  :func:`decode_message` turns a frame into a
message object and raises :class:`ProtocolError` (with the protocol's error
code) for an unknown type, a wrong payload length or an unsupported version.

Versions.  1 and 2 differ in SET_VOLTAGES only: version 1 carries the three
voltages V (12 bytes); version 2 adds the angle-locked terms S and C of each
motor (36 bytes), applied as V + S sin(theta) + C cos(theta) at the motor
angle theta (HELLO_ACK capability :data:`CAP_ANGLE_TERMS`).  A board of
version 1 or 2 is a voltage pass-through.  Version 3 adds what a board that
runs the platform's fast loop (:mod:`vibrobot_ros.board`; capability
:data:`CAP_BOARD_LOOP`) takes and tells: speed setpoints (SET_SPEEDS), STOP,
step programs in a BEGIN / BLOCKS / COMMIT sequence, each frame
acknowledged, and STATUS reports (with STATUS_TEXT for long messages, and
numbered events a host that missed one asks for again with REPLAY).  A
message whose payload depends on the version has ``FORMATS`` (version ->
struct) instead of ``FORMAT``; one that exists from some version on has
``MIN_VERSION``; one of variable length has ``MIN_SIZE`` / ``MAX_SIZE`` and a
``size_reason``.
"""

import binascii
from dataclasses import dataclass, field
import math
import struct
from typing import NamedTuple, Tuple

__all__ = [
    'Ack', 'ANGLE_TERMS_VERSION', 'angle_to_counts', 'BLOCK_RECORD', 'BLOCKS_PER_FRAME',
    'BOARD_LOOP_VERSION', 'CAP_ANGLE_TERMS', 'CAP_BOARD_LOOP', 'CAP_CURRENT', 'CAP_POSITION',
    'CAP_SPEED', 'clamp_voltages', 'ERROR_NAMES', 'Enable', 'Error', 'ErrorCode',
    'FLAG_CURRENT_VALID', 'FLAG_ENABLED', 'FLAG_FAULT', 'FLAG_POSITION_VALID',
    'FLAG_SPEED_VALID', 'FLAG_WATCHDOG', 'Frame', 'FrameDecoder', 'FrameEncoder', 'Heartbeat',
    'Hello', 'HelloAck', 'MAX_MESSAGE', 'MAX_PAYLOAD', 'MESSAGES', 'MsgType',
    'POSITION_COUNTS_PER_TURN', 'PROTOCOL_VERSION', 'PositionUnwrapper', 'ProgramBegin',
    'ProgramBlocks', 'ProgramCommit', 'ProtocolError', 'Replay', 'SetSpeeds', 'SetVoltages',
    'State', 'Status', 'StatusText', 'Stop', 'STATUS_TEXT_CHUNK', 'STATUS_TEXT_IN_STATUS',
    'SUPPORTED_VERSIONS', 'SYNC', 'WATCHDOG_OFF', 'block_checksum', 'crc16_ccitt',
    'decode_message', 'encode_frame', 'event_seq_diff', 'negotiate_version', 'pack_block',
    'payload_format', 'sequence_gap', 'split_message', 'unpack_block',
]

#: Start of every frame.
SYNC = b'\xa5\x5a'
#: Protocol version this implementation speaks (the newest it knows).
PROTOCOL_VERSION = 3
#: Versions this implementation can speak, oldest to newest.
SUPPORTED_VERSIONS = (1, 2, 3)
#: First version whose SET_VOLTAGES carries the angle-locked terms.
ANGLE_TERMS_VERSION = 2
#: First version with the board loop's messages (SET_SPEEDS, STOP, PROGRAM_*, STATUS).
BOARD_LOOP_VERSION = 3
#: Longest payload a receiver accepts [bytes]; a longer LEN is a rejected frame.
MAX_PAYLOAD = 128
#: Bytes of a frame around its payload: sync (2), LEN, VER, TYPE, SEQ, CRC (2).
OVERHEAD = 8
#: Motor angle unit on the wire: 1/65536 of a turn, as a wrapping int32.
POSITION_COUNTS_PER_TURN = 65536
#: HELLO / HELLO_ACK ``watchdog_ms`` of a watchdog that is off (version 3 boards).
WATCHDOG_OFF = 0xFFFF

_HEADER = struct.Struct('<BBBB')  # LEN VER TYPE SEQ


class MsgType:
    """Message type codes: host to board 0x01-0x7F, board to host 0x80-0xFF."""

    HELLO = 0x01
    SET_VOLTAGES = 0x02
    HEARTBEAT = 0x03
    ENABLE = 0x04
    SET_SPEEDS = 0x05
    STOP = 0x06
    REPLAY = 0x07
    PROGRAM_BEGIN = 0x10
    PROGRAM_BLOCKS = 0x11
    PROGRAM_COMMIT = 0x12
    HELLO_ACK = 0x81
    ACK = 0x83
    STATE = 0x84
    STATUS = 0x85
    STATUS_TEXT = 0x86
    ERROR = 0x8F


class ErrorCode:
    """Error codes carried by ERROR frames and ACK status (0 = OK)."""

    OK = 0
    BAD_CRC = 1
    BAD_LENGTH = 2
    UNKNOWN_TYPE = 3
    UNSUPPORTED_VERSION = 4
    NOT_CONFIGURED = 5
    NOT_ENABLED = 6
    OUT_OF_RANGE = 7
    WATCHDOG = 8
    DRIVER_FAULT = 9
    BAD_PAYLOAD = 10
    PROGRAM_INCOMPLETE = 11
    PROGRAM_REFUSED = 12
    PROGRAM_SEQUENCE = 13
    PROGRAM_CHECKSUM = 14
    NOT_SUPPORTED = 15


#: Error code -> name (for logs and diagnostics).
ERROR_NAMES = {v: k for k, v in vars(ErrorCode).items() if not k.startswith('_')}

# HELLO_ACK capability bits
CAP_SPEED = 0x01
CAP_POSITION = 0x02
CAP_CURRENT = 0x04
#: Angle-locked voltage terms applied (version 2 SET_VOLTAGES; needs position sensing).
CAP_ANGLE_TERMS = 0x08
#: The board runs the fast loop (version 3: SET_SPEEDS, STOP, PROGRAM_*, STATUS).
CAP_BOARD_LOOP = 0x10

# STATE flag bits
FLAG_SPEED_VALID = 0x01
FLAG_POSITION_VALID = 0x02
FLAG_CURRENT_VALID = 0x04
FLAG_ENABLED = 0x08
FLAG_WATCHDOG = 0x10
FLAG_FAULT = 0x20


def crc16_ccitt(data, crc=0xFFFF):
    """Return the CRC-16/CCITT-FALSE of ``data`` (0x1021, init 0xFFFF; '123456789' -> 0x29B1)."""
    return binascii.crc_hqx(bytes(data), crc)


def clamp_voltages(volts, sin_term, cos_term, v_max):
    """
    Apply the board's clamping rule; return ``(volts, sin_term, cos_term)`` as float tuples.

    Per motor: V is clamped to +-``v_max`` first; then the amplitude
    hypot(S, C) is scaled down (S and C by the same factor) so that
    |V| + hypot(S, C) <= ``v_max``.  The inputs must be finite.
    """
    out_v, out_s, out_c = [], [], []
    for v, s, c in zip(volts, sin_term, cos_term):
        v, s, c = float(v), float(s), float(c)
        v = min(max(v, -v_max), v_max)
        amplitude = math.hypot(s, c)
        room = v_max - abs(v)
        if amplitude > room:
            scale = room / amplitude
            s, c = s * scale, c * scale
        out_v.append(v)
        out_s.append(s)
        out_c.append(c)
    return tuple(out_v), tuple(out_s), tuple(out_c)


def payload_format(cls, version):
    """
    Return the payload struct of message class ``cls`` in protocol ``version``.

    For a message of variable length it is the struct of the fixed part.
    Raises :class:`ProtocolError` (UNSUPPORTED_VERSION) for a message whose
    layout depends on the version and that has none for ``version``.
    """
    formats = getattr(cls, 'FORMATS', None)
    if formats is None:
        return cls.FORMAT
    try:
        return formats[version]
    except KeyError:
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION,
                            f'{cls.__name__} has no layout in protocol version {version}'
                            ) from None


def encode_frame(msg_type, payload, seq, version=PROTOCOL_VERSION):
    """Return the bytes of one frame (see the module docstring)."""
    payload = bytes(payload)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f'payload of {len(payload)} bytes exceeds MAX_PAYLOAD = {MAX_PAYLOAD}')
    body = _HEADER.pack(len(payload), version & 0xFF, msg_type & 0xFF, seq & 0xFF) + payload
    return SYNC + body + struct.pack('<H', crc16_ccitt(body))


def sequence_gap(previous, seq):
    """Return how many frames were lost between sequence numbers ``previous`` and ``seq``."""
    return (seq - previous - 1) & 0xFF


def negotiate_version(host_min, host_max, board_versions=SUPPORTED_VERSIONS):
    """Return the newest version both sides speak, or None if there is none."""
    common = [v for v in board_versions if host_min <= v <= host_max]
    return max(common) if common else None


class ProtocolError(ValueError):
    """A frame that does not hold a valid message; ``code`` is its :class:`ErrorCode`."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


class Frame(NamedTuple):
    """One decoded frame: header fields and the raw payload."""

    version: int
    type: int
    seq: int
    payload: bytes


@dataclass
class FrameDecoder:
    """
    Streaming frame decoder: ``feed(bytes)`` returns the complete, valid frames.

    Counters: ``frames`` accepted, ``crc_errors`` and ``length_errors``
    (rejected frames), ``discarded_bytes`` (bytes skipped while searching for
    a sync word, including those of rejected frames' sync words).
    """

    max_payload: int = MAX_PAYLOAD
    frames: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    discarded_bytes: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    @property
    def rejected(self):
        """Frames rejected so far (bad CRC or length)."""
        return self.crc_errors + self.length_errors

    def reset(self):
        """Drop buffered bytes (e.g. after reopening the port); counters are kept."""
        self._buf.clear()

    def _discard(self, n):
        del self._buf[:n]
        self.discarded_bytes += n

    def feed(self, data):
        """Append ``data`` and return the list of frames completed by it."""
        buf = self._buf
        buf += data
        out = []
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0  # may be the first half of a sync
                self._discard(len(buf) - keep)
                break
            if i:
                self._discard(i)
            if len(buf) < 6:
                break
            length = buf[2]
            if length > self.max_payload:
                self.length_errors += 1
                self._discard(1)  # resume the search inside the rejected frame
                continue
            end = 6 + length
            if len(buf) < end + 2:
                break
            crc = buf[end] | (buf[end + 1] << 8)
            if crc != crc16_ccitt(buf[2:end]):
                self.crc_errors += 1
                self._discard(1)
                continue
            out.append(Frame(buf[3], buf[4], buf[5], bytes(buf[6:end])))
            del buf[:end + 2]
            self.frames += 1
        return out


class FrameEncoder:
    """Encoder that numbers the frames it sends (SEQ 0, 1, ..., 255, 0, ...)."""

    def __init__(self, version=PROTOCOL_VERSION):
        self.version = version
        self.seq = 0
        self.frames = 0

    def encode(self, message):
        """
        Return the frame bytes of ``message`` (an object of :data:`MESSAGES`).

        ValueError for a message that the encoder's version does not have.
        """
        first = getattr(message, 'MIN_VERSION', 0)
        if self.version < first:
            raise ValueError(f'{type(message).__name__} does not exist in protocol version '
                             f'{self.version} (from version {first} on)')
        payload = (message.pack(self.version) if hasattr(message, 'FORMATS')
                   else message.pack())
        data = encode_frame(message.TYPE, payload, self.seq, self.version)
        self.seq = (self.seq + 1) & 0xFF
        self.frames += 1
        return data


def _f32(value):
    """Return the float32 nearest to ``value`` (what the wire carries)."""
    return struct.unpack('<f', struct.pack('<f', float(value)))[0]


# -- messages of every version ---------------------------------------------------------------

@dataclass(frozen=True)
class Hello:
    """
    HELLO (host -> board): version range, requested report period and watchdog.

    ``watchdog_ms``: 0 asks for the board's default.  A version-1/2 board (or a
    version-3 board without the loop) takes it as its link watchdog; a board
    with the loop as its command timeout (:data:`WATCHDOG_OFF`: off).
    """

    TYPE = MsgType.HELLO
    FORMAT = struct.Struct('<BBHH')
    min_version: int = SUPPORTED_VERSIONS[0]
    max_version: int = PROTOCOL_VERSION
    report_period_us: int = 0   # 0: the board's default
    watchdog_ms: int = 0        # 0: the board's default

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.min_version, self.max_version, self.report_period_us,
                                self.watchdog_ms)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))


@dataclass(frozen=True)
class HelloAck:
    """HELLO_ACK (board -> host): chosen version, board description and settings."""

    TYPE = MsgType.HELLO_ACK
    FORMAT = struct.Struct('<BBBBHHf8s')
    version: int
    n_motors: int
    capabilities: int
    report_period_us: int
    watchdog_ms: int
    v_max: float
    board_id: str

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.version, self.n_motors, self.capabilities, 0,
                                self.report_period_us, self.watchdog_ms, self.v_max,
                                self.board_id.encode('ascii', 'replace')[:8])

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        ver, n, caps, _, period, wd, vmax, ident = cls.FORMAT.unpack(payload)
        return cls(ver, n, caps, period, wd, vmax,
                   ident.rstrip(b'\0').decode('ascii', 'replace'))


@dataclass(frozen=True)
class SetVoltages:
    """
    SET_VOLTAGES (host -> board): voltages of motors D, E, F and their angle-locked terms [V].

    Motor i is driven at ``volts[i] + sin_term[i] sin(theta_i) + cos_term[i]
    cos(theta_i)``.  Version 1 carries ``volts`` only (the terms must be 0 to
    pack it); versions 2 and 3 carry all nine values (``V_D, V_E, V_F, S_D,
    S_E, S_F, C_D, C_E, C_F``).
    """

    TYPE = MsgType.SET_VOLTAGES
    FORMATS = {1: struct.Struct('<3f'), 2: struct.Struct('<9f'), 3: struct.Struct('<9f')}
    volts: Tuple[float, float, float]
    sin_term: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    cos_term: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def has_terms(self):
        """True if any angle-locked term is not 0."""
        return any(float(x) != 0.0 for x in tuple(self.sin_term) + tuple(self.cos_term))

    def pack(self, version=PROTOCOL_VERSION):
        """Return the payload bytes in protocol ``version``."""
        fmt = payload_format(type(self), version)
        if version < ANGLE_TERMS_VERSION:
            if self.has_terms:
                raise ValueError(f'SET_VOLTAGES of protocol version {version} carries no '
                                 'angle-locked terms: send them as 0 (or negotiate version '
                                 f'{ANGLE_TERMS_VERSION})')
            return fmt.pack(*(float(v) for v in self.volts))
        return fmt.pack(*(float(v) for v in
                          tuple(self.volts) + tuple(self.sin_term) + tuple(self.cos_term)))

    @classmethod
    def unpack(cls, payload, version=PROTOCOL_VERSION):
        """Build the message from a payload of protocol ``version``."""
        values = payload_format(cls, version).unpack(payload)
        if version < ANGLE_TERMS_VERSION:
            return cls(tuple(values))
        return cls(tuple(values[0:3]), tuple(values[3:6]), tuple(values[6:9]))


@dataclass(frozen=True)
class Heartbeat:
    """HEARTBEAT (host -> board): keeps the link alive; answered with ACK."""

    TYPE = MsgType.HEARTBEAT
    FORMAT = struct.Struct('<I')
    host_time_ms: int = 0

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.host_time_ms & 0xFFFFFFFF)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))


@dataclass(frozen=True)
class Enable:
    """ENABLE (host -> board): 1 enables the H-bridges at 0 V, 0 disables them."""

    TYPE = MsgType.ENABLE
    FORMAT = struct.Struct('<B')
    enable: bool

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(1 if self.enable else 0)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        (value,) = cls.FORMAT.unpack(payload)
        if value not in (0, 1):
            raise ProtocolError(ErrorCode.OUT_OF_RANGE, f'ENABLE value {value} is not 0 or 1')
        return cls(bool(value))


@dataclass(frozen=True)
class Ack:
    """ACK (board -> host): the type and SEQ of the acknowledged frame and a status code."""

    TYPE = MsgType.ACK
    FORMAT = struct.Struct('<BBB')
    acked_type: int
    acked_seq: int
    status: int = ErrorCode.OK

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.acked_type, self.acked_seq, self.status)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))


@dataclass(frozen=True)
class State:
    """
    STATE (board -> host), every report period: applied voltages and what is sensed.

    ``positions`` are raw int32 counts of 1/65536 turn (wrapping; see
    :class:`PositionUnwrapper`); fields whose flag is clear are NaN / 0.
    """

    TYPE = MsgType.STATE
    FORMAT = struct.Struct('<IBBH' + 'fiff' * 3)
    board_time_us: int
    flags: int
    last_host_seq: int
    board_rx_errors: int
    voltages: Tuple[float, float, float]
    positions: Tuple[int, int, int]
    speeds: Tuple[float, float, float]
    currents: Tuple[float, float, float]

    def pack(self):
        """Return the payload bytes."""
        values = []
        for i in range(3):
            values += [float(self.voltages[i]), int(self.positions[i]),
                       float(self.speeds[i]), float(self.currents[i])]
        return self.FORMAT.pack(self.board_time_us & 0xFFFFFFFF, self.flags,
                                self.last_host_seq & 0xFF, min(self.board_rx_errors, 0xFFFF),
                                *values)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        t, flags, seq, errors, *v = cls.FORMAT.unpack(payload)
        return cls(t, flags, seq, errors, tuple(v[0::4]), tuple(v[1::4]), tuple(v[2::4]),
                   tuple(v[3::4]))


@dataclass(frozen=True)
class Error:
    """ERROR (board -> host): an error code, the offending frame's type and SEQ, a detail."""

    TYPE = MsgType.ERROR
    FORMAT = struct.Struct('<BBBxI')
    code: int
    offending_type: int = 0
    offending_seq: int = 0
    detail: int = 0

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.code, self.offending_type, self.offending_seq,
                                self.detail & 0xFFFFFFFF)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))

    @property
    def name(self):
        """Name of the error code."""
        return ERROR_NAMES.get(self.code, f'code {self.code}')


# -- version 3: the board loop -----------------------------------------------------------------

@dataclass(frozen=True)
class SetSpeeds:
    """SET_SPEEDS (host -> board, v3): signed speeds of D, E, F [rad/s], until further notice."""

    TYPE = MsgType.SET_SPEEDS
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<3f')
    omega: Tuple[float, float, float]

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(*(float(w) for w in self.omega))

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(tuple(cls.FORMAT.unpack(payload)))


@dataclass(frozen=True)
class Stop:
    """STOP (host -> board, v3): every motor to 0 V, the queue cleared; answered with ACK."""

    TYPE = MsgType.STOP
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<')

    def pack(self):
        """Return the payload bytes (none)."""
        return b''

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls()


@dataclass(frozen=True)
class Replay:
    """
    REPLAY (host -> board, v3): send the event reports from number ``from_event_seq`` again.

    For a host that missed some (a gap in the STATUS ``event_seq``); the board
    resends those it still holds, in order, as STATUS (and STATUS_TEXT)
    frames; no ACK.
    """

    TYPE = MsgType.REPLAY
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<H')
    from_event_seq: int

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.from_event_seq & 0xFFFF)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))


def event_seq_diff(a, b):
    """Return ``a - b`` for event numbers that wrap at 2^16, in [-32768, 32767]."""
    return ((a - b + 0x8000) & 0xFFFF) - 0x8000


#: One block on the wire: f32 omega_D, omega_E, omega_F [rad/s], u32 revolutions,
#: f32 stop_phase [rad], u32 block_id (24 bytes).
BLOCK_RECORD = struct.Struct('<3fIfI')
#: Blocks in one PROGRAM_BLOCKS frame at most: (128 - 8) // 24.
BLOCKS_PER_FRAME = 5
#: The float32 just below 2 pi: a stop phase in [0, 2 pi) must not round up to 2 pi.
_F32_BELOW_TWO_PI = struct.unpack('<f', struct.pack('<I', struct.unpack(
    '<I', struct.pack('<f', 2.0 * math.pi))[0] - 1))[0]


def pack_block(omega, revolutions, stop_phase, block_id):
    """
    Return the 24-byte record of one block (see :data:`BLOCK_RECORD`).

    The speeds and the stop phase go as float32; a stop phase in [0, 2 pi)
    that float32 would round up to 2 pi goes as the float32 just below it.
    """
    phase = _f32(stop_phase)
    if phase >= 2.0 * math.pi:
        phase = _F32_BELOW_TWO_PI
    return BLOCK_RECORD.pack(*(float(w) for w in omega), int(revolutions), phase, int(block_id))


def unpack_block(record):
    """Return ``(omega, revolutions, stop_phase, block_id)`` of a 24-byte block record."""
    wd, we, wf, revolutions, phase, block_id = BLOCK_RECORD.unpack(record)
    return (wd, we, wf), revolutions, phase, block_id


def block_checksum(records):
    """CRC-16/CCITT-FALSE over the block records in index order (PROGRAM_COMMIT)."""
    return crc16_ccitt(b''.join(records))


@dataclass(frozen=True)
class ProgramBegin:
    """
    PROGRAM_BEGIN (host -> board, v3): a program of ``n_blocks`` blocks follows; ACK / ERROR.

    ``append``: at the commit, queue the blocks after the running program's
    (same ``program_id``) instead of replacing what runs.
    """

    TYPE = MsgType.PROGRAM_BEGIN
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<IHBx')
    program_id: int
    n_blocks: int
    append: bool = False

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.program_id & 0xFFFFFFFF, self.n_blocks,
                                1 if self.append else 0)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        program_id, n, flags = cls.FORMAT.unpack(payload)
        if flags & ~0x01:
            raise ProtocolError(ErrorCode.OUT_OF_RANGE,
                                f'PROGRAM_BEGIN flags 0x{flags:02X}: only bit 0 (append) is '
                                'defined')
        return cls(program_id, n, bool(flags & 0x01))


@dataclass(frozen=True)
class ProgramBlocks:
    """
    PROGRAM_BLOCKS (host -> board, v3): blocks ``first_index`` .. of the program begun.

    ``records``: 1 to :data:`BLOCKS_PER_FRAME` records of :data:`BLOCK_RECORD`
    (bytes each; :func:`pack_block`).  Answered with ACK or ERROR.
    """

    TYPE = MsgType.PROGRAM_BLOCKS
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<IHBx')      # the fixed part: program_id, first_index, count
    MIN_SIZE = FORMAT.size + BLOCK_RECORD.size
    MAX_SIZE = FORMAT.size + BLOCKS_PER_FRAME * BLOCK_RECORD.size
    program_id: int
    first_index: int
    records: Tuple[bytes, ...]

    @classmethod
    def size_reason(cls, payload):
        """Return why a payload length is wrong for this message, or ''."""
        n = len(payload)
        if n < cls.FORMAT.size:
            return f'{n} bytes, expected {cls.MIN_SIZE}-{cls.MAX_SIZE}'
        count = payload[6]
        want = cls.FORMAT.size + count * BLOCK_RECORD.size
        if not 1 <= count <= BLOCKS_PER_FRAME or n != want:
            return (f'{n} bytes with count {count}, expected 8 + 24 * count bytes and count '
                    f'1-{BLOCKS_PER_FRAME}')
        return ''

    def pack(self):
        """Return the payload bytes."""
        records = tuple(self.records)
        if not 1 <= len(records) <= BLOCKS_PER_FRAME or any(
                len(r) != BLOCK_RECORD.size for r in records):
            raise ValueError(f'PROGRAM_BLOCKS carries 1-{BLOCKS_PER_FRAME} records of '
                             f'{BLOCK_RECORD.size} bytes')
        return self.FORMAT.pack(self.program_id & 0xFFFFFFFF, self.first_index,
                                len(records)) + b''.join(records)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        program_id, first, count = cls.FORMAT.unpack(payload[:cls.FORMAT.size])
        size = BLOCK_RECORD.size
        body = payload[cls.FORMAT.size:]
        return cls(program_id, first, tuple(body[k * size:(k + 1) * size]
                                            for k in range(count)))


@dataclass(frozen=True)
class ProgramCommit:
    """
    PROGRAM_COMMIT (host -> board, v3): run the program begun, if it is complete; ACK / ERROR.

    ``checksum``: :func:`block_checksum` of its records in index order.
    """

    TYPE = MsgType.PROGRAM_COMMIT
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<IHH')
    program_id: int
    n_blocks: int
    checksum: int

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.program_id & 0xFFFFFFFF, self.n_blocks, self.checksum)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        return cls(*cls.FORMAT.unpack(payload))


#: Longest message of a STATUS report [bytes of UTF-8].
MAX_MESSAGE = 255
#: Bytes of the message that a STATUS frame carries itself.
STATUS_TEXT_IN_STATUS = 38
#: Bytes of the message in one STATUS_TEXT frame at most.
STATUS_TEXT_CHUNK = MAX_PAYLOAD - 2


def _utf8_prefix(text, limit):
    """Return ``text`` in UTF-8, cut to at most ``limit`` bytes at a character boundary."""
    data = text.encode('utf-8')
    if len(data) <= limit:
        return data
    return data[:limit].decode('utf-8', 'ignore').encode('utf-8')


@dataclass(frozen=True)
class Status:
    """
    STATUS (board -> host, v3): one report of the board's loop (``board.BoardStatus``).

    Fixed part (90 bytes), then the first :data:`STATUS_TEXT_IN_STATUS` bytes
    of the message; ``message_len`` is the whole message's length (the rest
    follows in STATUS_TEXT frames for event reports).  ``message`` holds the
    bytes of this frame (decoded), or the whole text when packing.
    ``event_seq``: the number of an event report (the board counts them,
    wrapping at 2^16), or of the newest event in a periodic one (REPLAY).
    """

    TYPE = MsgType.STATUS
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<QBBBBHIiIIId12f')
    MIN_SIZE = FORMAT.size
    MAX_SIZE = FORMAT.size + STATUS_TEXT_IN_STATUS
    board_time_us: int
    state: int
    fault: int
    event: int
    program_id: int
    block_index: int
    block_id: int
    blocks_done: int
    blocks_total: int
    revolutions: float
    speed: Tuple[float, float, float]
    setpoint: Tuple[float, float, float]
    voltage: Tuple[float, float, float]
    phase_error: Tuple[float, float, float]
    message: str = ''
    message_len: int = None     # None when packing: the length of ``message``
    event_seq: int = 0

    @classmethod
    def size_reason(cls, payload):
        """Return why a payload length is wrong for this message, or ''."""
        n = len(payload)
        if not cls.MIN_SIZE <= n <= cls.MAX_SIZE:
            return f'{n} bytes, expected {cls.MIN_SIZE}-{cls.MAX_SIZE}'
        declared = payload[11]
        if n - cls.MIN_SIZE != min(declared, STATUS_TEXT_IN_STATUS):
            return (f'{n - cls.MIN_SIZE} message bytes for message_len {declared}: expected '
                    f'min(message_len, {STATUS_TEXT_IN_STATUS})')
        return ''

    @property
    def raw_message(self):
        """The message bytes of this frame (a received frame's may end inside a character)."""
        return self.message.encode('utf-8', 'surrogateescape')

    @property
    def complete(self):
        """True if this frame carries the whole message."""
        return len(self.raw_message) >= (self.message_len or 0)

    def message_bytes(self):
        """Return the whole message as sent: UTF-8, at most :data:`MAX_MESSAGE` bytes."""
        return _utf8_prefix(self.message, MAX_MESSAGE)

    def pack(self):
        """Return the payload bytes (the whole message's length, its first 38 bytes)."""
        text = self.message_bytes()
        head = text[:STATUS_TEXT_IN_STATUS]
        return self.FORMAT.pack(
            int(self.board_time_us), self.state, self.fault, self.event, len(text),
            self.event_seq & 0xFFFF, self.program_id & 0xFFFFFFFF, self.block_index,
            self.block_id & 0xFFFFFFFF, min(self.blocks_done, 0xFFFFFFFF),
            min(self.blocks_total, 0xFFFFFFFF), float(self.revolutions),
            *(float(v) for v in tuple(self.speed) + tuple(self.setpoint)
              + tuple(self.voltage) + tuple(self.phase_error))) + head

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        (t, state, fault, event, length, event_seq, program_id, block_index, block_id, done,
         total, revolutions, *values) = cls.FORMAT.unpack(payload[:cls.FORMAT.size])
        # surrogateescape: the bytes survive a character cut at the 38th byte (raw_message)
        text = payload[cls.FORMAT.size:].decode('utf-8', 'surrogateescape')
        return cls(t, state, fault, event, program_id, block_index, block_id, done, total,
                   revolutions, tuple(values[0:3]), tuple(values[3:6]), tuple(values[6:9]),
                   tuple(values[9:12]), text, length, event_seq)


@dataclass(frozen=True)
class StatusText:
    """
    STATUS_TEXT (board -> host, v3): bytes ``offset`` .. of the message of a STATUS.

    ``status_seq``: the SEQ of that STATUS frame; ``chunk``: 1 to
    :data:`STATUS_TEXT_CHUNK` bytes of its UTF-8 message.
    """

    TYPE = MsgType.STATUS_TEXT
    MIN_VERSION = BOARD_LOOP_VERSION
    FORMAT = struct.Struct('<BB')
    MIN_SIZE = FORMAT.size + 1
    MAX_SIZE = FORMAT.size + STATUS_TEXT_CHUNK
    status_seq: int
    offset: int
    chunk: bytes

    @classmethod
    def size_reason(cls, payload):
        """Return why a payload length is wrong for this message, or ''."""
        n = len(payload)
        if not cls.MIN_SIZE <= n <= cls.MAX_SIZE:
            return f'{n} bytes, expected {cls.MIN_SIZE}-{cls.MAX_SIZE}'
        return ''

    def pack(self):
        """Return the payload bytes."""
        return self.FORMAT.pack(self.status_seq & 0xFF, self.offset) + bytes(self.chunk)

    @classmethod
    def unpack(cls, payload):
        """Build the message from a payload."""
        seq, offset = cls.FORMAT.unpack(payload[:2])
        return cls(seq, offset, bytes(payload[2:]))


def split_message(status, status_seq):
    """
    Return the STATUS_TEXT messages that complete the message of ``status`` (a :class:`Status`).

    Empty if the STATUS frame carries the whole message; ``status_seq`` is
    the SEQ the STATUS frame went out with.
    """
    text = status.message_bytes()
    out = []
    for offset in range(STATUS_TEXT_IN_STATUS, len(text), STATUS_TEXT_CHUNK):
        out.append(StatusText(status_seq, offset, text[offset:offset + STATUS_TEXT_CHUNK]))
    return out


#: Type code -> message class.
MESSAGES = {cls.TYPE: cls for cls in (
    Hello, HelloAck, SetVoltages, Heartbeat, Enable, SetSpeeds, Stop, Replay, ProgramBegin,
    ProgramBlocks, ProgramCommit, Ack, State, Status, StatusText, Error)}


def decode_message(frame, versions=SUPPORTED_VERSIONS):
    """
    Return the message object of ``frame``; raise :class:`ProtocolError` if it holds none.

    HELLO and HELLO_ACK are accepted with any version byte (their layout is
    the same in every version); other frames must carry a version of
    ``versions`` (the negotiated one, after the handshake).  A type that its
    frame's version does not have (SET_SPEEDS in a version-2 frame) is
    UNKNOWN_TYPE.
    """
    cls = MESSAGES.get(frame.type)
    if cls is None:
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE, f'unknown message type 0x{frame.type:02X}')
    if frame.type not in (MsgType.HELLO, MsgType.HELLO_ACK) and frame.version not in versions:
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION,
                            f'{cls.__name__} frame of protocol version {frame.version}, '
                            f'expected {"/".join(str(v) for v in versions)}')
    if frame.version < getattr(cls, 'MIN_VERSION', 0):
        raise ProtocolError(ErrorCode.UNKNOWN_TYPE,
                            f'message type 0x{frame.type:02X} ({cls.__name__}) does not exist '
                            f'in protocol version {frame.version} (from version '
                            f'{cls.MIN_VERSION} on)')
    if hasattr(cls, 'size_reason'):
        reason = cls.size_reason(frame.payload)
        if reason:
            raise ProtocolError(ErrorCode.BAD_PAYLOAD, f'{cls.__name__} payload of {reason} '
                                f'(protocol version {frame.version})')
    else:
        fmt = payload_format(cls, frame.version)
        if len(frame.payload) != fmt.size:
            raise ProtocolError(ErrorCode.BAD_PAYLOAD,
                                f'{cls.__name__} payload of {len(frame.payload)} bytes, '
                                f'expected {fmt.size} (protocol version {frame.version})')
    if hasattr(cls, 'FORMATS'):
        return cls.unpack(frame.payload, frame.version)
    return cls.unpack(frame.payload)


class PositionUnwrapper:
    """Turn the wrapping int32 position counts of one motor into a continuous angle [rad]."""

    def __init__(self):
        self._last = None
        self._turns = 0.0   # accumulated counts (float: exact up to 2^53)

    def reset(self):
        """Forget the history (the next sample starts at its own raw angle)."""
        self._last = None
        self._turns = 0.0

    def update(self, raw):
        """Return the unwrapped angle [rad] after the raw count ``raw``."""
        raw = int(raw)
        if self._last is None:
            self._turns = float(raw)
        else:
            delta = ((raw - self._last + 2 ** 31) % 2 ** 32) - 2 ** 31
            self._turns += delta
        self._last = raw
        return self._turns * (2.0 * math.pi / POSITION_COUNTS_PER_TURN)


def angle_to_counts(theta):
    """Return the wrapping int32 wire count of the angle ``theta`` [rad]."""
    counts = int(math.floor(theta / (2.0 * math.pi) * POSITION_COUNTS_PER_TURN + 0.5))
    return ((counts + 2 ** 31) % 2 ** 32) - 2 ** 31
