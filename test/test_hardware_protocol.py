"""
Tests of the motor-board protocol (vibrobot_ros.hardware.protocol, docs/hardware_protocol.md).

CRC-16/CCITT-FALSE against a bitwise reference and the catalogue check value,
the frame layout byte by byte, every message's round trip, the streaming
decoder on arbitrary chunking, its resync after garbage and corrupted frames
(each rejected frame counted, no good frame lost), sequence gaps, version
negotiation, SET_VOLTAGES in both versions (version 1's 12-byte payload
unchanged, version 2's 36 bytes with the angle-locked terms, the documented
test vectors, wrong lengths per version), the board's clamping rule, and the
angle encoding's wrap-around.
"""

import math
import random
import struct

from hypothesis import given, settings, strategies as st
import pytest

from vibrobot_ros.hardware import protocol as P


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
    for version, good in ((1, 12), (2, 36)):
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
    assert P.payload_format(P.Heartbeat, 2) is P.Heartbeat.FORMAT   # the same in every version
    with pytest.raises(P.ProtocolError):
        P.payload_format(P.SetVoltages, 3)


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
        P.decode_message(P.Frame(3, P.MsgType.SET_VOLTAGES, 0, b'\x00' * 12))
    assert info.value.code == P.ErrorCode.UNSUPPORTED_VERSION
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(1, P.MsgType.ENABLE, 0, b'\x02'))
    assert info.value.code == P.ErrorCode.OUT_OF_RANGE
    # HELLO is understood whatever the version byte: the handshake must always work
    hello = P.Hello(1, 5, 0, 0)
    assert P.decode_message(P.Frame(9, P.MsgType.HELLO, 0, hello.pack())) == hello


def test_version_negotiation_picks_the_newest_common_version():
    assert P.SUPPORTED_VERSIONS == (1, 2) and P.PROTOCOL_VERSION == 2
    host = P.Hello()                                  # what a host of this version offers
    assert (host.min_version, host.max_version) == (1, 2)
    assert P.negotiate_version(host.min_version, host.max_version) == 2   # a v2 board
    assert P.negotiate_version(host.min_version, host.max_version, board_versions=(1,)) == 1
    assert P.negotiate_version(1, 1) == 1             # a v1 host and a v2 board
    assert P.negotiate_version(1, 1, board_versions=(2,)) is None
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
