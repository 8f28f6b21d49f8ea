"""
Tests of the motor-board protocol (vibrobot_ros.hardware.protocol, docs/hardware_protocol.md).

CRC-16/CCITT-FALSE against a bitwise reference and the catalogue check value,
the frame layout byte by byte, every message's round trip, the streaming
decoder on arbitrary chunking, its resync after garbage and corrupted frames
(each rejected frame counted, no good frame lost), sequence gaps, version
negotiation, SET_VOLTAGES in every version (version 1's 12-byte payload
unchanged, versions 2-3's 36 bytes with the angle-locked terms, wrong lengths
per version), the board's clamping rule, the angle encoding's wrap-around,
and version 3: every test vector of the document (HELLO, STOP, SET_SPEEDS, a
two-block program's BEGIN / BLOCKS / COMMIT with its checksum, ACK, ERROR,
STATUS byte by byte), the variable-length payloads' checks, types of version
3 refused in older frames, block records (a stop phase that float32 would
round up to 2 pi), and a long STATUS message split into STATUS_TEXT frames
and put together again by the host's :class:`StatusAssembler` (lost chunks,
periodic reports, UTF-8 cut at a character boundary), and the numbered event
reports put in order by the host's :class:`EventSequencer` (a gap asked for
again with REPLAY, given up after a while, duplicates dropped, wrap-around).
"""

import math
import random
import struct

from hypothesis import given, settings, strategies as st
import pytest

from vibrobot_ros.board import Block
from vibrobot_ros.board.status import EV_BLOCK_DONE, EV_FAULT, EV_PERIODIC
from vibrobot_ros.hardware import protocol as P
from vibrobot_ros.hardware.serial_backend import EventSequencer, StatusAssembler


def crc16_reference(data):
    """Bitwise CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first, no final XOR."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def sample_messages():
    return [
        P.Hello(1, 2, 2000, 200),
        P.HelloAck(2, 3, P.CAP_SPEED | P.CAP_POSITION | P.CAP_ANGLE_TERMS, 2000, 200, 3.0,
                   'BOARD-7'),
        P.SetVoltages((1.25, -0.5, 0.0)),
        P.SetVoltages((1.0, -1.2, 0.3), (0.127, 0.127, -0.05), (0.0, 0.01, 0.2)),
        P.Heartbeat(123456),
        P.Enable(True),
        P.Ack(P.MsgType.ENABLE, 17, P.ErrorCode.OK),
        P.State(987654, P.FLAG_SPEED_VALID | P.FLAG_ENABLED, 42, 3, (1.5, 0.0, -1.0),
                (65536, -5, 2 ** 31 - 1), (1047.25, 0.0, -348.5), (0.1, 0.0, -0.05)),
        P.Error(P.ErrorCode.NOT_ENABLED, P.MsgType.SET_VOLTAGES, 9, 77),
        P.SetSpeeds((-1070.5, 0.0, 1070.5)),
        P.Stop(),
        P.ProgramBegin(12, 1024, True),
        P.ProgramBlocks(12, 1015, tuple(
            P.pack_block((w, 0.0, -w), int(w), 0.25, 99)
            for w in (900.0, 950.0, 1000.0, 1050.0, 1100.0))),
        P.ProgramCommit(12, 1024, 0xBEEF),
        P.Status(2 ** 40 + 5, 3, 0, 0, 12, 4, 99, 4, 1024, 12345.625, (1.0, 2.0, 3.0),
                 (4.0, 5.0, 6.0), (0.5, -0.5, 0.25), (0.01, 0.0, -0.01), 'in step', 7, 65535),
        P.Replay(40000),
        P.StatusText(17, 40, b'the rest of a message'),
    ]


def test_crc_matches_the_catalogue_check_value_and_a_bitwise_reference():
    assert P.crc16_ccitt(b'123456789') == 0x29B1
    rng = random.Random(1)
    for n in (0, 1, 2, 7, 64, 200):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert P.crc16_ccitt(data) == crc16_reference(data)


def test_frame_layout_byte_by_byte():
    frame = P.encode_frame(P.MsgType.SET_VOLTAGES, b'\x01\x02\x03', seq=0x2A, version=1)
    assert frame[:2] == b'\xa5\x5a'
    assert frame[2:6] == bytes([3, 1, P.MsgType.SET_VOLTAGES, 0x2A])
    assert frame[6:9] == b'\x01\x02\x03'
    assert struct.unpack('<H', frame[9:11])[0] == crc16_reference(frame[2:9])
    assert len(frame) == 3 + P.OVERHEAD


def test_set_voltages_payload_is_little_endian_float32():
    payload = P.SetVoltages((1.0, -2.0, 0.5)).pack(1)
    assert payload == struct.pack('<fff', 1.0, -2.0, 0.5)
    assert payload[:4] == b'\x00\x00\x80\x3f'
    payload = P.SetVoltages((1.0, -2.0, 0.5), (0.25, 0.0, -1.0), (0.0, 2.0, 0.0)).pack(2)
    assert payload == struct.pack('<9f', 1.0, -2.0, 0.5, 0.25, 0.0, -1.0, 0.0, 2.0, 0.0)


# docs/hardware_protocol.md, "Test vectors": SET_VOLTAGES, SEQ 7, V = (1, -1.5, 0) V,
# S = (0.125, 0.125, 0) V, C = (0, -0.25, 0) V (v2); the same voltages in v1
VECTOR_V2 = bytes.fromhex('A5 5A 24 02 02 07 00 00 80 3F 00 00 C0 BF 00 00 00 00 00 00 00 3E '
                          '00 00 00 3E 00 00 00 00 00 00 00 00 00 00 80 BE 00 00 00 00 16 D3')
VECTOR_V1 = bytes.fromhex('A5 5A 0C 01 02 07 00 00 80 3F 00 00 C0 BF 00 00 00 00 FE 14')


def _encode_at(message, version, seq):
    enc = P.FrameEncoder(version)
    enc.seq = seq
    return enc.encode(message)


def test_set_voltages_test_vectors_of_both_versions():
    v2 = P.SetVoltages((1.0, -1.5, 0.0), (0.125, 0.125, 0.0), (0.0, -0.25, 0.0))
    assert _encode_at(v2, 2, 7) == VECTOR_V2
    assert len(VECTOR_V2) == 36 + P.OVERHEAD == 44          # the bandwidth note's frame
    assert struct.unpack('<H', VECTOR_V2[-2:])[0] == crc16_reference(VECTOR_V2[2:-2]) == 0xD316
    (frame,) = P.FrameDecoder().feed(VECTOR_V2)
    assert (frame.version, frame.type, frame.seq, len(frame.payload)) == (2, 2, 7, 36)
    assert P.decode_message(frame) == v2                    # exact in float32
    # version 1: the 12-byte payload of before, the terms absent (decoded as 0)
    v1 = P.SetVoltages((1.0, -1.5, 0.0))
    assert _encode_at(v1, 1, 7) == VECTOR_V1
    (frame,) = P.FrameDecoder().feed(VECTOR_V1)
    decoded = P.decode_message(frame)
    assert decoded == v1 and not decoded.has_terms
    assert decoded.sin_term == decoded.cos_term == (0.0, 0.0, 0.0)
    assert VECTOR_V1[6:-2] == VECTOR_V2[6:18]               # v2 starts with v1's payload


def test_version_1_cannot_carry_angle_terms():
    with pytest.raises(ValueError, match='no angle-locked terms'):
        P.FrameEncoder(1).encode(P.SetVoltages((1.0, 0.0, 0.0), (0.127, 0.0, 0.0)))
    with pytest.raises(ValueError, match='no angle-locked terms'):
        P.SetVoltages((1.0, 0.0, 0.0), cos_term=(0.0, 0.0, -0.1)).pack(1)
    # terms of 0 are plain voltages, which version 1 carries
    assert P.SetVoltages((1.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3).pack(1) == \
        struct.pack('<3f', 1.0, 0.0, 0.0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, width=32), min_size=9, max_size=9),
       st.integers(0, 255))
def test_set_voltages_v2_round_trips_exactly(values, seq):
    msg = P.SetVoltages(tuple(values[0:3]), tuple(values[3:6]), tuple(values[6:9]))
    data = _encode_at(msg, 2, seq)
    assert len(data) == 44 and data[3] == 2
    (frame,) = P.FrameDecoder().feed(data)
    assert frame.seq == seq
    assert P.decode_message(frame, versions=(2,)) == msg    # float32 values: exact


def test_set_voltages_payload_length_is_checked_per_version():
    for version, good in ((1, 12), (2, 36), (3, 36)):
        msg = P.decode_message(P.Frame(version, P.MsgType.SET_VOLTAGES, 0, b'\x00' * good))
        assert msg == P.SetVoltages((0.0, 0.0, 0.0))
        for bad in {0, 11, 12, 13, 24, 35, 36, 37} - {good}:
            with pytest.raises(P.ProtocolError) as info:
                P.decode_message(P.Frame(version, P.MsgType.SET_VOLTAGES, 0, b'\x00' * bad))
            assert info.value.code == P.ErrorCode.BAD_PAYLOAD, (version, bad)
            assert f'expected {good}' in str(info.value)
    # a v1-only receiver does not take a v2 frame, whatever its length
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(2, P.MsgType.SET_VOLTAGES, 0, b'\x00' * 36), versions=(1,))
    assert info.value.code == P.ErrorCode.UNSUPPORTED_VERSION
    assert P.payload_format(P.SetVoltages, 2).size == 36
    assert P.payload_format(P.SetVoltages, 3).size == 36          # version 3: as version 2
    assert P.payload_format(P.Heartbeat, 2) is P.Heartbeat.FORMAT   # the same in every version
    with pytest.raises(P.ProtocolError):
        P.payload_format(P.SetVoltages, 4)


def test_clamping_rule_keeps_the_peak_voltage_within_v_max():
    volts, sin_term, cos_term = P.clamp_voltages(
        (5.0, 1.0, -2.5), (0.3, 3.0, 0.3), (0.4, 4.0, -0.4), v_max=3.0)
    assert volts == (3.0, 1.0, -2.5)                  # V clamped first
    assert sin_term[0] == cos_term[0] == 0.0          # |V| = v_max: no room for terms
    assert math.hypot(sin_term[1], cos_term[1]) == pytest.approx(2.0)   # 3 - |1|
    assert sin_term[1] / cos_term[1] == pytest.approx(0.75)             # same factor
    assert (sin_term[2], cos_term[2]) == (pytest.approx(0.3), pytest.approx(-0.4))  # 2.5 + 0.5
    unchanged = P.clamp_voltages((1.0, -1.0, 0.0), (0.127,) * 3, (0.0,) * 3, v_max=3.0)
    assert unchanged == ((1.0, -1.0, 0.0), (0.127,) * 3, (0.0,) * 3)
    rng = random.Random(3)
    for _ in range(200):
        asked = [[rng.uniform(-6, 6) for _ in range(3)] for _ in range(3)]
        v, s, c = P.clamp_voltages(*asked, v_max=3.0)
        for i in range(3):
            assert abs(v[i]) + math.hypot(s[i], c[i]) <= 3.0 + 1e-12
            assert abs(v[i]) == pytest.approx(min(abs(asked[0][i]), 3.0))


@pytest.mark.parametrize('message', sample_messages(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message):
    frame_bytes = P.FrameEncoder().encode(message)
    (frame,) = P.FrameDecoder().feed(frame_bytes)
    decoded = P.decode_message(frame)
    assert type(decoded) is type(message)
    for name, value in vars(message).items():
        got = getattr(decoded, name)
        if isinstance(value, tuple) and value and isinstance(value[0], float):
            assert got == pytest.approx(value, rel=1e-6)   # float32 on the wire
        elif isinstance(value, float):
            assert got == pytest.approx(value, rel=1e-6)
        else:
            assert got == value, name


def test_encoder_numbers_frames_and_wraps():
    enc = P.FrameEncoder()
    seqs = [P.FrameDecoder().feed(enc.encode(P.Heartbeat(i)))[0].seq for i in range(300)]
    assert seqs[:3] == [0, 1, 2]
    assert seqs[255] == 255 and seqs[256] == 0
    assert P.sequence_gap(254, 255) == 0
    assert P.sequence_gap(255, 0) == 0
    assert P.sequence_gap(10, 13) == 2
    assert P.sequence_gap(250, 3) == 8


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=40))
def test_decoder_is_independent_of_chunking(cuts):
    enc = P.FrameEncoder()
    messages = sample_messages() * 3
    stream = b''.join(enc.encode(m) for m in messages)
    dec = P.FrameDecoder()
    frames, pos, i = [], 0, 0
    while pos < len(stream):
        n = cuts[i % len(cuts)]
        frames += dec.feed(stream[pos:pos + n])
        pos += n
        i += 1
    assert [P.decode_message(f) for f in frames] == [
        P.decode_message(f) for f in P.FrameDecoder().feed(stream)]
    assert len(frames) == len(messages)
    assert dec.rejected == 0 and dec.discarded_bytes == 0


def test_decoder_resyncs_after_garbage_and_counts_corrupted_frames():
    enc = P.FrameEncoder()
    good = [enc.encode(P.SetVoltages((0.1 * i, 0.0, -0.1 * i))) for i in range(20)]
    rng = random.Random(7)
    stream = bytearray(b'\x00\xa5garbage\xa5\x5a')   # a false sync word with a bad length
    expected, corrupted = [], 0
    for i, frame in enumerate(good):
        frame = bytearray(frame)
        if i % 4 == 1:           # wrong checksum
            frame[-1] ^= 0x40
            corrupted += 1
        elif i % 4 == 2:         # a flipped payload bit
            frame[8] ^= 0x01
            corrupted += 1
        else:
            expected.append(i)
        stream += frame
        if i % 3 == 0:           # random bytes, with a sync word inside
            stream += bytes(rng.randrange(256) for _ in range(5)) + P.SYNC + b'\x10\x01'
    dec = P.FrameDecoder()
    frames = []
    for k in range(0, len(stream), 5):
        frames += dec.feed(bytes(stream[k:k + 5]))
    got = [P.decode_message(f).volts[0] for f in frames]
    assert got == pytest.approx([0.1 * i for i in expected], abs=1e-6)
    assert dec.frames == len(expected)
    assert dec.crc_errors >= corrupted          # plus any false sync word followed by junk
    assert dec.rejected >= corrupted
    assert dec.discarded_bytes > 0


def test_every_corrupted_byte_position_is_rejected_and_the_next_frame_survives():
    enc = P.FrameEncoder()
    frame = enc.encode(P.State(1, 0, 0, 0, (1.0, 2.0, 3.0), (1, 2, 3), (4.0, 5.0, 6.0),
                               (0.0, 0.0, 0.0)))
    after = enc.encode(P.Heartbeat(99))
    for pos in range(2, len(frame)):            # every byte after the sync word
        bad = bytearray(frame)
        bad[pos] ^= 0x10
        dec = P.FrameDecoder()
        frames = dec.feed(bytes(bad) + after)
        assert dec.rejected == 1, pos
        assert [P.decode_message(f) for f in frames] == [P.Heartbeat(99)], pos


def test_length_beyond_max_payload_is_rejected():
    bogus = P.SYNC + bytes([P.MAX_PAYLOAD + 1, 1, 2, 0]) + b'\x00' * 10
    good = P.FrameEncoder().encode(P.Enable(False))
    dec = P.FrameDecoder()
    frames = dec.feed(bogus + good)
    assert dec.length_errors == 1
    assert [P.decode_message(f) for f in frames] == [P.Enable(False)]
    with pytest.raises(ValueError, match='MAX_PAYLOAD'):
        P.encode_frame(1, b'x' * (P.MAX_PAYLOAD + 1), 0)


def test_a_partial_sync_word_at_a_chunk_end_is_kept():
    frame = P.FrameEncoder().encode(P.Heartbeat(5))
    dec = P.FrameDecoder()
    assert dec.feed(b'junk' + frame[:1]) == []
    assert [P.decode_message(f) for f in dec.feed(frame[1:])] == [P.Heartbeat(5)]
    assert dec.discarded_bytes == 4


def test_decode_message_rejects_unknown_types_bad_payloads_and_versions():
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(1, 0x55, 0, b''))
    assert info.value.code == P.ErrorCode.UNKNOWN_TYPE
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(1, P.MsgType.SET_VOLTAGES, 0, b'\x00' * 11))
    assert info.value.code == P.ErrorCode.BAD_PAYLOAD
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(4, P.MsgType.SET_VOLTAGES, 0, b'\x00' * 36))
    assert info.value.code == P.ErrorCode.UNSUPPORTED_VERSION
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(1, P.MsgType.ENABLE, 0, b'\x02'))
    assert info.value.code == P.ErrorCode.OUT_OF_RANGE
    # HELLO is understood whatever the version byte: the handshake must always work
    hello = P.Hello(1, 5, 0, 0)
    assert P.decode_message(P.Frame(9, P.MsgType.HELLO, 0, hello.pack())) == hello


def test_version_negotiation_picks_the_newest_common_version():
    assert P.SUPPORTED_VERSIONS == (1, 2, 3) and P.PROTOCOL_VERSION == 3
    host = P.Hello()                                  # what a host of this version offers
    assert (host.min_version, host.max_version) == (1, 3)
    assert P.negotiate_version(host.min_version, host.max_version) == 3   # a v3 board
    assert P.negotiate_version(host.min_version, host.max_version, board_versions=(1, 2)) == 2
    assert P.negotiate_version(host.min_version, host.max_version, board_versions=(1,)) == 1
    assert P.negotiate_version(1, 1) == 1             # a v1 host and a v2 board
    assert P.negotiate_version(1, 1, board_versions=(2, 3)) is None
    assert P.negotiate_version(1, 4, board_versions=(1, 2, 3)) == 3
    assert P.negotiate_version(2, 2, board_versions=(1, 2, 3)) == 2
    assert P.negotiate_version(4, 6, board_versions=(1, 2, 3)) is None


def test_angles_wrap_on_the_wire_and_unwrap_on_the_host():
    turn = P.POSITION_COUNTS_PER_TURN
    assert P.angle_to_counts(2 * math.pi) == turn
    assert P.angle_to_counts(-math.pi) == -turn // 2
    u = P.PositionUnwrapper()
    omega, dt = 1100.0, 0.002         # rad/s, report period: ~0.35 turn per report
    theta, worst = 0.0, 0.0
    for _ in range(200000):           # 440 s: the int32 count wraps ~0.5 times
        theta += omega * dt
        worst = max(worst, abs(u.update(P.angle_to_counts(theta)) - theta))
    assert theta / (2 * math.pi) * turn > 2 ** 31                # it did wrap
    assert worst <= math.pi / turn + 1e-9                        # half a count


# -- version 3 -----------------------------------------------------------------------------

# docs/hardware_protocol.md, "Test vectors" (version 3)
VECTORS_V3 = {
    'hello': ('A5 5A 06 03 01 00 01 03 88 13 F4 01 8F DE', P.Hello(1, 3, 5000, 500), 0),
    'stop': ('A5 5A 00 03 06 00 36 77', P.Stop(), 0),
    'replay': ('A5 5A 02 03 07 09 22 01 9B D4', P.Replay(0x0122), 9),
    'speeds': ('A5 5A 0C 03 05 03 00 00 7A C4 00 00 00 00 00 00 7A 44 0F 89',
               P.SetSpeeds((-1000.0, 0.0, 1000.0)), 3),
    'begin': ('A5 5A 08 03 10 04 07 00 00 00 02 00 00 00 A2 C5', P.ProgramBegin(7, 2), 4),
    'ack': ('A5 5A 03 03 83 C9 12 06 00 D8 EC', P.Ack(P.MsgType.PROGRAM_COMMIT, 6), 201),
    'incomplete': ('A5 5A 08 03 8F CA 0B 12 06 00 01 00 00 00 BF 20',
                   P.Error(P.ErrorCode.PROGRAM_INCOMPLETE, P.MsgType.PROGRAM_COMMIT, 6, 1),
                   202),
}
RECORD_0 = bytes.fromhex('00 00 7A C4 00 00 00 00 00 00 7A 44 28 00 00 00 00 00 A0 3F 09 00 '
                         '00 00')
RECORD_1 = bytes.fromhex('00 00 7A 44 00 00 7A 44 00 00 7A 44 14 00 00 00 00 00 00 3F 0A 00 '
                         '00 00')
VECTOR_BLOCKS = bytes.fromhex('A5 5A 38 03 11 05 07 00 00 00 00 00 02 00') + RECORD_0 + \
    RECORD_1 + bytes.fromhex('FF CE')
VECTOR_COMMIT = bytes.fromhex('A5 5A 08 03 12 06 07 00 00 00 02 00 20 8C AD 8B')
VECTOR_STATUS = bytes.fromhex(
    'A5 5A 66 03 85 C8 60 E3 16 00 00 00 00 00 00 00 04 0C 23 01 07 00 00 00 00 00 00 00 09 00'
    ' 00 00 01 00 00 00 02 00 00 00 00 00 00 00 00 20 44 40 00 00 00 3F 00 00 00 00 00 00 00 BF'
    + ' 00' * 36 + ' 62 6C 6F 63 6B 20 30 20 64 6F 6E 65 39 E9')


@pytest.mark.parametrize('name', sorted(VECTORS_V3))
def test_version_3_test_vectors(name):
    text, message, seq = VECTORS_V3[name]
    data = bytes.fromhex(text)
    assert _encode_at(message, 3, seq) == data
    assert struct.unpack('<H', data[-2:])[0] == crc16_reference(data[2:-2])
    (frame,) = P.FrameDecoder().feed(data)
    assert P.decode_message(frame, versions=(3,)) == message


def test_program_test_vectors_blocks_records_and_checksum():
    # block 0: omega (-1000, 0, 1000) rad/s, 40 rev, stop phase 1.25 rad, id 9; block 1:
    # (1000, 1000, 1000), 20 rev, 0.5 rad, id 10
    assert P.pack_block((-1000.0, 0.0, 1000.0), 40, 1.25, 9) == RECORD_0
    assert P.pack_block((1000.0, 1000.0, 1000.0), 20, 0.5, 10) == RECORD_1
    assert RECORD_0[12:16] == struct.pack('<I', 40) and RECORD_0[16:20] == struct.pack('<f', 1.25)
    assert P.unpack_block(RECORD_0) == ((-1000.0, 0.0, 1000.0), 40, 1.25, 9)
    checksum = P.block_checksum([RECORD_0, RECORD_1])
    assert checksum == crc16_reference(RECORD_0 + RECORD_1) == 0x8C20
    assert P.block_checksum([]) == 0xFFFF
    blocks = P.ProgramBlocks(7, 0, (RECORD_0, RECORD_1))
    assert _encode_at(blocks, 3, 5) == VECTOR_BLOCKS
    assert len(VECTOR_BLOCKS) == 8 + 2 * 24 + P.OVERHEAD
    assert _encode_at(P.ProgramCommit(7, 2, checksum), 3, 6) == VECTOR_COMMIT
    (frame,) = P.FrameDecoder().feed(VECTOR_BLOCKS)
    decoded = P.decode_message(frame, versions=(3,))
    assert decoded == blocks and decoded.records == (RECORD_0, RECORD_1)


def test_status_test_vector_byte_by_byte():
    status = P.Status(1500000, 0, 0, EV_BLOCK_DONE, 7, 0, 9, 1, 2, 40.25, (0.5, 0.0, -0.5),
                      (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 'block 0 done', event_seq=0x123)
    data = _encode_at(status, 3, 200)
    assert data == VECTOR_STATUS and len(data) == 110
    payload = data[6:-2]
    assert struct.unpack('<Q', payload[0:8])[0] == 1500000
    assert tuple(payload[8:12]) == (0, 0, EV_BLOCK_DONE, 12)     # state fault event len
    assert struct.unpack('<H', payload[12:14])[0] == 0x123       # event_seq
    assert struct.unpack('<IiIII', payload[14:34]) == (7, 0, 9, 1, 2)
    assert struct.unpack('<d', payload[34:42])[0] == 40.25
    assert struct.unpack('<3f', payload[42:54]) == (0.5, 0.0, -0.5)
    assert payload[90:] == b'block 0 done'
    (frame,) = P.FrameDecoder().feed(data)
    decoded = P.decode_message(frame, versions=(3,))
    assert decoded.message == 'block 0 done' and decoded.message_len == 12 and decoded.complete
    assert decoded.event_seq == 0x123
    assert P.event_seq_diff(2, 65535) == 3 and P.event_seq_diff(65535, 2) == -3


def test_version_3_types_do_not_exist_in_older_frames():
    for message in (P.SetSpeeds((1.0, 0.0, 0.0)), P.Stop(), P.ProgramBegin(1, 1),
                    P.ProgramCommit(1, 1, 0), P.StatusText(0, 38, b'x'), P.Replay(3)):
        payload = message.pack()
        for version in (1, 2):
            with pytest.raises(P.ProtocolError) as info:
                P.decode_message(P.Frame(version, message.TYPE, 0, payload))
            assert info.value.code == P.ErrorCode.UNKNOWN_TYPE, (message, version)
            assert 'from version 3 on' in str(info.value)
        assert P.decode_message(P.Frame(3, message.TYPE, 0, payload)) == message


def test_variable_length_payloads_are_checked():
    def code(msg_type, payload):
        with pytest.raises(P.ProtocolError) as info:
            P.decode_message(P.Frame(3, msg_type, 0, payload))
        return info.value.code
    good = P.ProgramBlocks(3, 0, (RECORD_0,)).pack()
    assert len(good) == 32 and P.decode_message(P.Frame(3, 0x11, 0, good)).first_index == 0
    bad_count = bytearray(good)
    bad_count[6] = 2                                     # says 2 blocks, holds 1
    for payload in (good[:8], good[:31], good + b'\x00', bytes(bad_count),
                    good[:6] + b'\x00\x00' + b''):       # count 0
        assert code(P.MsgType.PROGRAM_BLOCKS, payload) == P.ErrorCode.BAD_PAYLOAD
    six = P.ProgramBlocks.FORMAT.pack(3, 0, 6) + RECORD_0 * 6   # 152 bytes: beyond a frame
    assert len(six) > P.MAX_PAYLOAD
    with pytest.raises(ValueError, match='1-5 records'):
        P.ProgramBlocks(3, 0, (RECORD_0,) * 6).pack()
    with pytest.raises(ValueError, match='1-5 records'):
        P.ProgramBlocks(3, 0, (RECORD_0[:20],)).pack()
    status = P.Status(0, 0, 0, 0, 0, -1, 0, 0, 0, 0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3,
                      (0.0,) * 3, 'x' * 60).pack()
    assert len(status) == 128 and status[11] == 60
    for payload in (status[:89], status[:100], status[:90] + b'x' * 39,
                    status[:11] + b'\x05' + status[12:]):     # 38 bytes but message_len 5
        assert code(P.MsgType.STATUS, payload) == P.ErrorCode.BAD_PAYLOAD
    assert code(P.MsgType.STATUS_TEXT, b'\x01\x28') == P.ErrorCode.BAD_PAYLOAD  # no chunk
    assert code(P.MsgType.STOP, b'\x00') == P.ErrorCode.BAD_PAYLOAD
    flags = P.ProgramBegin.FORMAT.pack(1, 1, 0x02)
    assert code(P.MsgType.PROGRAM_BEGIN, flags) == P.ErrorCode.OUT_OF_RANGE


def test_a_stop_phase_just_below_two_pi_stays_below_it_on_the_wire():
    phase = math.nextafter(2.0 * math.pi, 0.0)         # valid: [0, 2 pi)
    assert struct.unpack('<f', struct.pack('<f', phase))[0] > 2.0 * math.pi   # f32 rounds up
    _, _, sent, _ = P.unpack_block(P.pack_block((1000.0, 0.0, -1000.0), 3, phase, 1))
    assert sent < 2.0 * math.pi and 2.0 * math.pi - sent < 1e-6
    Block((1000.0, 0.0, -1000.0), 3, sent, 1)            # the board's check takes it
    for phase in (0.0, 1.0, 3.14159):
        assert P.unpack_block(P.pack_block((1.0, 0.0, 0.0), 1, phase, 0))[2] == \
            pytest.approx(phase, abs=3e-7)


def _status(message, event=EV_FAULT, t_us=1000):
    return P.Status(t_us, 5, 1, event, 3, 0, 4, 0, 1, 0.5, (1.0, 2.0, 3.0), (0.0,) * 3,
                    (0.0,) * 3, (0.1, -0.1, 0.0), message)


def _frames(messages):
    """Encode and decode messages in order: (seq, message) as a host receives them."""
    enc = P.FrameEncoder(3)
    out = []
    for m in messages:
        (frame,) = P.FrameDecoder().feed(enc.encode(m))
        out.append((frame.seq, P.decode_message(frame, (3,))))
    return out


def test_a_long_message_goes_in_status_text_frames_and_is_put_together_again():
    text = ('phase lock: group DF not in step after 2.00 s (D error +0.731 rad, 0.0 rad/s; '
            'F error -0.731 rad, 852.1 rad/s); block aborted, motors stopped; '
            + 'more detail ' * 12)
    status = _status(text)
    whole = status.message_bytes()
    assert len(whole) == P.MAX_MESSAGE < len(text)             # cut to 255 bytes
    assert len(status.pack()) == P.MAX_PAYLOAD                 # 90 + 38
    parts = P.split_message(status, 17)
    assert [(p.status_seq, p.offset, len(p.chunk)) for p in parts] == [
        (17, 38, 126), (17, 164, 91)]
    assert whole[:38] + b''.join(p.chunk for p in parts) == whole
    # the host: the STATUS waits for its text; the report comes once it is whole
    asm = StatusAssembler()
    received = _frames([status] + P.split_message(status, 0))
    reports = [r for seq, m in received for _, r in asm.feed(seq, m)]
    assert len(reports) == 1
    report = reports[0]
    assert report.message == whole.decode() and report.event == EV_FAULT
    assert (report.t, report.state, report.fault, report.block_id) == (1000e-6, 5, 1, 4)
    assert report.speed == (1.0, 2.0, 3.0) and report.phase_error[1] == pytest.approx(-0.1)
    # a periodic report (no text frames) takes the whole message it begins with
    periodic = _frames([_status(text, EV_PERIODIC, 21000)])[0]
    ((_, again),) = asm.feed(*periodic)
    assert again.message == whole.decode() and again.t == pytest.approx(0.021)
    # a chunk lost: the next frame ends the wait, the report keeps what arrived
    asm = StatusAssembler()
    head, first, _second = _frames([status] + P.split_message(status, 0))
    beat = _frames([P.Heartbeat(1)])[0]
    assert asm.feed(*head) == [] and asm.feed(*first) == []
    ((_, cut),) = asm.feed(*beat)
    assert cut.message == whole[:164].decode() + '...' and asm.truncated == 1
    # a periodic report without a matching message: its 38 bytes and '...'
    ((_, other),) = StatusAssembler().feed(*periodic)
    assert other.message == whole[:38].decode() + '...'


def test_a_message_is_cut_at_a_character_boundary():
    status = _status('é' * 200)                   # 2 bytes each in UTF-8
    whole = status.message_bytes()
    assert len(whole) == 254 and whole.decode() == 'é' * 127
    payload = status.pack()
    assert payload[11] == 254 and len(payload) == 90 + 38
    asm = StatusAssembler()
    received = _frames([status] + P.split_message(status, 0))
    (report,) = [r for seq, m in received for _, r in asm.feed(seq, m)]
    assert report.message == 'é' * 127
    # the STATUS frame's 38 bytes end inside a character: the text frames complete it
    odd = _status('a' + 'é' * 200)
    assert odd.message_bytes() == ('a' + 'é' * 127).encode()
    received = _frames([odd] + P.split_message(odd, 0))
    assert len(received[0][1].raw_message) == 38
    (report,) = [r for seq, m in received for _, r in asm.feed(seq, m)]
    assert report.message == 'a' + 'é' * 127
    ((_, cut),) = StatusAssembler().feed(*_frames([P.Status(
        0, 0, 0, EV_PERIODIC, 0, -1, 0, 0, 0, 0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3,
        (0.0,) * 3, 'a' + 'é' * 30)])[0])
    assert cut.message == 'a' + 'é' * 18 + '...'      # the half character dropped
    short = _status('short note')                 # fits: no text frames, reported at once
    assert P.split_message(short, 3) == []
    (seq, msg), = _frames([short])
    assert [r.message for _, r in StatusAssembler().feed(seq, msg)] == ['short note']


def _numbered(event_seq, event=EV_BLOCK_DONE):
    """Return a STATUS frame (its ``event`` and ``event_seq``) and a report naming it."""
    frame = P.Status(0, 0, 0, event, 1, 0, 0, 0, 0, 0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3,
                     (0.0,) * 3, f'event {event_seq}', event_seq=event_seq)
    return frame, ('periodic' if event == EV_PERIODIC else event_seq)


def test_event_reports_go_on_in_order_and_a_gap_is_asked_for_again():
    seq = EventSequencer(give_up_s=0.5, retry_s=0.1)
    assert seq.take(*_numbered(9, EV_PERIODIC), now=0.0) == ['periodic']   # 9: the newest
    assert seq.take(*_numbered(10), now=0.0) == [10]
    assert seq.replay_from(0.0) is None and not seq.gap
    # 11 lost: 12 waits, the board is asked for 11 again (not more often than retry_s)
    assert seq.take(*_numbered(12), now=0.01) == []
    assert seq.gap and seq.replay_from(0.01) == 11 and seq.replay_from(0.05) is None
    assert seq.replay_from(0.12) == 11
    # the replay: 11, then 12 again (already held: once only)
    assert seq.take(*_numbered(11), now=0.13) == [11, 12]
    assert seq.take(*_numbered(12), now=0.13) == []
    assert not seq.gap and seq.recovered == 1 and seq.lost == 0
    # the last event lost: only a periodic report names it
    assert seq.take(*_numbered(13, EV_PERIODIC), now=0.2) == ['periodic']
    assert seq.gap and seq.replay_from(0.2) == 13
    # never replayed (the board no longer holds it): skipped after give_up_s
    assert seq.expire(0.6) == []
    assert seq.take(*_numbered(14), now=0.65) == []          # held behind the gap
    assert seq.expire(0.71) == [14] and seq.lost == 1 and not seq.gap
    assert seq.take(*_numbered(15), now=0.8) == [15]


def test_event_numbers_wrap_and_a_new_session_starts_afresh():
    seq = EventSequencer()
    assert seq.take(*_numbered(65535), now=0.0) == [65535]
    assert seq.take(*_numbered(0), now=0.0) == [0]
    assert seq.take(*_numbered(2), now=0.0) == [] and seq.replay_from(0.0) == 1
    assert seq.take(*_numbered(1), now=0.0) == [1, 2]
    assert seq.take(*_numbered(65535), now=0.0) == []        # old: a replay, dropped
    seq.reset()
    assert seq.take(*_numbered(500, EV_PERIODIC), now=1.0) == ['periodic']
    assert not seq.gap and seq.take(*_numbered(501), now=1.0) == [501]
