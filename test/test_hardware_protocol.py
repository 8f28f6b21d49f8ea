"""
Tests of the motor-board protocol (vibrobot_ros.hardware.protocol, docs/hardware_protocol.md).

CRC-16/CCITT-FALSE against a bitwise reference and the catalogue check value,
the frame layout byte by byte, every message's round trip, the streaming
decoder on arbitrary chunking, its resync after garbage and corrupted frames
(each rejected frame counted, no good frame lost), sequence gaps, version
negotiation, and the angle encoding's wrap-around.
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
        P.Hello(1, 1, 2000, 200),
        P.HelloAck(1, 3, P.CAP_SPEED | P.CAP_POSITION, 2000, 200, 3.0, 'BOARD-7'),
        P.SetVoltages((1.25, -0.5, 0.0)),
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
    payload = P.SetVoltages((1.0, -2.0, 0.5)).pack()
    assert payload == struct.pack('<fff', 1.0, -2.0, 0.5)
    assert payload[:4] == b'\x00\x00\x80\x3f'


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
        P.decode_message(P.Frame(2, P.MsgType.SET_VOLTAGES, 0, b'\x00' * 12))
    assert info.value.code == P.ErrorCode.UNSUPPORTED_VERSION
    with pytest.raises(P.ProtocolError) as info:
        P.decode_message(P.Frame(1, P.MsgType.ENABLE, 0, b'\x02'))
    assert info.value.code == P.ErrorCode.OUT_OF_RANGE
    # HELLO is understood whatever the version byte: the handshake must always work
    hello = P.Hello(1, 5, 0, 0)
    assert P.decode_message(P.Frame(9, P.MsgType.HELLO, 0, hello.pack())) == hello


def test_version_negotiation_picks_the_newest_common_version():
    assert P.negotiate_version(1, 1) == 1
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
