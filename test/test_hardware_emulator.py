"""
Tests of the board emulator (vibrobot_ros.hardware.emulator) and the serial backend.

The board's logic (:class:`BoardCore`) runs on a simulated clock: its motors
reach the steady speed of Eq. 11 and agree with the physics core's own
integration (PlatformSimulator, same voltages), stay at rest below the
starting voltage, and the board watchdog stops them when frames stop.  The
handshake, refusals (no HELLO, not enabled, non-finite voltages, unsupported
version), clamping, the board's count of corrupted frames, the mode without
speed sensing and the fault injection are checked frame by frame.  Protocol
version 2's angle-locked terms: S = (R/k_T) m g r cancels the gravity ripple
of the emulated motor's speed within a revolution, the board's clamping rule,
non-finite terms refused, and a board emulating version 1 negotiates version
1 and takes 12-byte SET_VOLTAGES only.  Over a
real pty (:class:`BoardEmulator` in a thread) the :class:`SerialBackend`
goes through its life cycle, loses the board when the pty goes away, and
reconnects through the same symlink to a new one, and sends the angle-locked
terms to a version-2 board but drops them for a version-1 one.  Finally the
``vibrobot board-emulator`` command prints its device path first and exits
cleanly on SIGTERM, and ``--max-version 1`` makes an older board.
"""

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from vibrobot_ros.hardware import protocol as P
from vibrobot_ros.hardware.backend import BackendState, CallbackReturn, ReturnType
from vibrobot_ros.hardware.emulator import BoardCore, BoardEmulator
from vibrobot_ros.hardware.serial_backend import SerialBackend
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed
from vibrobot_ros.physics.simulation import PlatformSimulator

PARAMS = load_params()
BIN = os.path.dirname(sys.executable)
S_GRAVITY = gravity_compensation_voltage(PARAMS)     # 0.127 V


class Host:
    """Test-side host speaking the protocol to a BoardCore on a simulated clock."""

    def __init__(self, core):
        self.core = core
        self.enc = P.FrameEncoder()
        self.dec = P.FrameDecoder()
        self.t = 0.0
        self.received = []      # (t, message)
        self.unwrap = [P.PositionUnwrapper() for _ in range(3)]

    def _take(self, data):
        for frame in self.dec.feed(data):
            self.received.append((self.t, P.decode_message(frame)))

    def send(self, message, raw=None):
        self._take(self.core.receive(raw if raw is not None else self.enc.encode(message),
                                     self.t))

    def run(self, duration, dt=0.001, heartbeat=None):
        """Advance the clock by ``duration`` in steps of ``dt``, polling the board."""
        end = self.t + duration
        last_hb = self.t
        while self.t < end - 1e-12:
            self.t = min(self.t + dt, end)
            if heartbeat is not None and self.t - last_hb >= heartbeat:
                self.send(P.Heartbeat(0))
                last_hb = self.t
            self._take(self.core.poll(self.t))

    def of(self, cls, since=-math.inf):
        return [(t, m) for t, m in self.received if isinstance(m, cls) and t >= since]

    def connect(self, **hello):
        self.send(P.Hello(**hello))
        (ack,) = [m for _, m in self.of(P.HelloAck)][-1:]
        self.enc.version = ack.version          # every later frame: the negotiated version
        self.send(P.Enable(True))
        return ack

    def mean_speeds(self, t0, t1):
        """Revolution-averaged speeds from the STATE positions between t0 and t1."""
        rows = []
        for t, m in self.of(P.State):
            angles = [u.update(raw) for u, raw in zip(self.unwrap, m.positions)]
            if t0 <= t <= t1:
                rows.append((t, *angles))
        rows = np.array(rows)
        return (rows[-1, 1:] - rows[0, 1:]) / (rows[-1, 0] - rows[0, 0])


@pytest.fixture
def host():
    return Host(BoardCore(PARAMS))


def test_motor_model_reaches_the_eq11_steady_speed_and_matches_the_core(host):
    volts = (1.0, -1.4, 1.2)
    host.connect()
    host.send(P.SetVoltages(volts))
    host.run(1.0, heartbeat=0.05)            # ~25 mechanical time constants (0.04 s)
    t0 = host.t
    host.run(1.0, heartbeat=0.05)
    speeds = host.mean_speeds(t0, host.t)
    for v, w in zip(volts, speeds):
        # the gravity torque's ripple makes the time average differ from Eq. 11's
        # cycle-averaged formula at second order: ~1e-3 at 1 V, less above
        assert w == pytest.approx(steady_state_speed(PARAMS.motor, v), rel=2e-3)
    # the very same Eq. 11, integrated by the physics core with its event location
    core = PlatformSimulator(PARAMS)
    core.set_voltages(volts)
    core.advance_to(1.0)
    a0 = core.motor_angles.copy()
    core.advance_to(2.0)
    np.testing.assert_allclose(speeds, (core.motor_angles - a0) / 1.0, rtol=2e-5)
    # the reported speed and current follow Eq. 10 at the same instant
    _, state = host.of(P.State)[-1]
    m = PARAMS.motor
    for v, w, i in zip(state.voltages, state.speeds, state.currents):
        assert i == pytest.approx((v - m.k_T * w) / m.R, rel=1e-5, abs=1e-7)


def test_below_the_starting_voltage_the_motor_stays_at_rest(host):
    host.connect()
    host.send(P.SetVoltages((0.5, 0.0, -0.7)))     # the Table 1 start is ~0.8 V
    host.run(0.5, heartbeat=0.05)
    _, state = host.of(P.State)[-1]
    assert state.speeds == (0.0, 0.0, 0.0)
    assert state.positions == (0, 0, 0)


def test_board_watchdog_stops_the_motors_when_frames_stop(host):
    ack = host.connect(watchdog_ms=100)
    assert ack.watchdog_ms == 100
    host.send(P.SetVoltages((1.4, 0.0, -1.4)))
    host.run(0.5, heartbeat=0.02)
    running = host.of(P.State)[-1][1]
    assert running.speeds[0] > 1000.0 and not running.flags & P.FLAG_WATCHDOG
    host.send(P.Heartbeat(0))                    # the last frame
    t_last = host.t
    host.run(0.095)                              # no frame: still driven
    assert host.of(P.State)[-1][1].voltages == (pytest.approx(1.4), 0.0, pytest.approx(-1.4))
    host.run(0.01)
    tripped = host.of(P.State)[-1][1]
    assert tripped.voltages == (0.0, 0.0, 0.0)
    assert tripped.flags & P.FLAG_WATCHDOG and tripped.flags & P.FLAG_ENABLED
    errors = host.of(P.Error, since=t_last)
    assert [e.code for _, e in errors] == [P.ErrorCode.WATCHDOG]
    assert 0.1 <= errors[0][0] - t_last <= 0.101
    host.run(1.0)                                # the motors coast down and stop
    stopped = host.of(P.State)[-1][1]
    assert stopped.speeds == (0.0, 0.0, 0.0)
    # heartbeats alone do not restart the motors; a new SET_VOLTAGES does
    host.run(0.2, heartbeat=0.02)
    assert host.of(P.State)[-1][1].voltages == (0.0, 0.0, 0.0)
    host.send(P.SetVoltages((1.0, 0.0, 0.0)))
    host.run(0.01, heartbeat=0.02)
    resumed = host.of(P.State)[-1][1]
    assert resumed.voltages[0] == pytest.approx(1.0)
    assert not resumed.flags & P.FLAG_WATCHDOG


def test_handshake_refusals_and_clamping(host):
    host.send(P.SetVoltages((1.0, 1.0, 1.0)))            # before HELLO
    host.run(0.01)
    assert [m.code for _, m in host.of(P.Error)] == [P.ErrorCode.NOT_CONFIGURED]
    assert host.of(P.State) == []                         # no reports before HELLO
    host.send(P.Hello(3, 4))                              # no common version
    error = host.of(P.Error)[-1][1]
    assert error.code == P.ErrorCode.UNSUPPORTED_VERSION and error.detail == 2
    host.send(P.Hello(1, 3, report_period_us=5000))
    ack = host.of(P.HelloAck)[-1][1]
    assert (ack.version, ack.n_motors, ack.report_period_us) == (2, 3, 5000)
    assert ack.capabilities == (P.CAP_SPEED | P.CAP_POSITION | P.CAP_CURRENT
                                | P.CAP_ANGLE_TERMS)
    host.enc.version = 2
    host.send(P.SetVoltages((1.0, 0.0, 0.0)))             # not enabled yet
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.NOT_ENABLED
    seq = host.enc.seq
    host.send(P.Enable(True))
    assert host.of(P.Ack)[-1][1] == P.Ack(P.MsgType.ENABLE, seq, P.ErrorCode.OK)
    host.send(P.SetVoltages((math.nan, 0.0, 0.0)))
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.OUT_OF_RANGE
    host.send(P.SetVoltages((9.0, -9.0, 1.0)))            # beyond v_max = 3 V: clamped
    host.run(0.01)
    state = host.of(P.State)[-1][1]
    assert state.voltages == (pytest.approx(3.0), pytest.approx(-3.0), pytest.approx(1.0))
    times = [t for t, _ in host.of(P.State)]
    assert np.diff(times) == pytest.approx(0.005, abs=1e-3)   # the requested period
    host.send(P.Enable(False))
    host.run(0.01)
    state = host.of(P.State)[-1][1]
    assert state.voltages == (0.0, 0.0, 0.0) and not state.flags & P.FLAG_ENABLED


def test_board_counts_the_corrupted_frames_it_receives(host):
    host.connect()
    good = host.enc.encode(P.Heartbeat(1))
    bad_crc = bytearray(host.enc.encode(P.Heartbeat(2)))
    bad_crc[-2] ^= 0xFF
    bad_payload = P.encode_frame(P.MsgType.SET_VOLTAGES, b'\x00' * 5, 77)
    host.send(None, raw=b'\x01\x02' + bytes(bad_crc) + bad_payload + b'\xa5' + good)
    host.run(0.01)
    state = host.of(P.State)[-1][1]
    assert state.board_rx_errors == 2
    assert state.last_host_seq == P.FrameDecoder().feed(good)[0].seq
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.BAD_PAYLOAD


def test_without_speed_sensing_reports_carry_voltages_only():
    host = Host(BoardCore(PARAMS, speed_sensing=False))
    ack = host.connect()
    assert ack.capabilities == 0
    host.send(P.SetVoltages((1.4, 0.0, 0.0)))
    host.run(0.1, heartbeat=0.05)
    state = host.of(P.State)[-1][1]
    assert not state.flags & (P.FLAG_SPEED_VALID | P.FLAG_POSITION_VALID | P.FLAG_CURRENT_VALID)
    assert all(math.isnan(w) for w in state.speeds)
    assert state.voltages[0] == pytest.approx(1.4)
    assert host.core.motors.omega[0] > 500.0         # the motor itself does run


def test_fault_injection_corrupts_drops_and_pads_frames():
    host = Host(BoardCore(PARAMS, corrupt_every=10, garbage_every=7, drop_every=13, seed=3))
    host.connect()
    host.run(1.0, heartbeat=0.05)
    sent = host.core.encoder.frames
    dropped = sent // 13
    corrupted = sum(1 for n in range(1, sent + 1) if n % 10 == 0 and n % 13 != 0)
    assert host.dec.crc_errors >= corrupted           # + false sync words in the garbage
    assert host.dec.discarded_bytes > 0
    states = host.of(P.State)
    assert len(states) > 400
    assert len(host.received) + corrupted + dropped == sent


def test_unwrap_and_counts_handle_negative_rotation(host):
    host.connect()
    host.send(P.SetVoltages((-1.4, 0.0, 0.0)))
    host.run(0.5, heartbeat=0.05)
    w = host.mean_speeds(0.3, 0.5)[0]
    assert w == pytest.approx(-steady_state_speed(PARAMS.motor, 1.4), rel=0.01)


# -- protocol version 2: angle-locked voltage terms -----------------------------------------

def _speed_ripple(host, t0, t1):
    """Peak-to-peak of the STATE speeds of D, E, F between t0 and t1."""
    speeds = np.array([m.speeds for t, m in host.of(P.State) if t0 <= t <= t1])
    assert len(speeds) > 100
    return np.ptp(speeds, axis=0), speeds.mean(axis=0)


def test_gravity_compensation_term_removes_the_speed_ripple():
    host = Host(BoardCore(PARAMS))
    ack = host.connect(report_period_us=500)      # 2 kHz reports: ~36 per revolution
    assert ack.version == 2 and ack.capabilities & P.CAP_ANGLE_TERMS
    V = 1.0                                        # ~350 rad/s: the largest ripple (~9 %)
    # D and E (turning the other way) compensated, F the plain voltage
    host.send(P.SetVoltages((V, -V, V), (S_GRAVITY, S_GRAVITY, 0.0), (0.0, 0.0, 0.0)))
    assert host.core.motors.sin_term == pytest.approx([S_GRAVITY, S_GRAVITY, 0.0], rel=1e-6)
    host.run(0.6, heartbeat=0.05)                  # 15 time constants
    t0 = host.t
    host.run(0.2, heartbeat=0.05)                  # ~11 revolutions
    ripple, mean = _speed_ripple(host, t0, host.t)
    assert ripple[2] > 0.05 * mean[2]              # uncompensated: m g r sin(theta) shows
    assert ripple[0] < 0.1 * ripple[2] and ripple[1] < 0.1 * ripple[2]
    assert ripple[0] < 1e-3 * mean[0]              # in fact it is gone
    # the mean speeds agree (the ripple's second-order effect on the mean aside)
    assert mean[0] == pytest.approx(mean[2], rel=5e-3)
    assert mean[1] == pytest.approx(-mean[2], rel=5e-3)
    # STATE's voltage is the mean part V; the current follows the applied V(theta)
    _, state = host.of(P.State)[-1]
    assert state.voltages == (pytest.approx(V), pytest.approx(-V), pytest.approx(V))
    m = PARAMS.motor
    for i in range(2):
        theta = state.positions[i] * 2 * math.pi / P.POSITION_COUNTS_PER_TURN
        applied = state.voltages[i] + S_GRAVITY * math.sin(theta)
        assert state.currents[i] == pytest.approx((applied - m.k_T * state.speeds[i]) / m.R,
                                                  abs=2e-5)
    # the same voltages without the term: D ripples as F does
    host.send(P.SetVoltages((V, -V, V)))
    host.run(0.3, heartbeat=0.05)
    t0 = host.t
    host.run(0.2, heartbeat=0.05)
    plain, _ = _speed_ripple(host, t0, host.t)
    assert plain[0] > 10 * ripple[0] and plain[0] == pytest.approx(plain[2], rel=0.1)


def test_board_clamps_the_angle_terms_and_refuses_non_finite_ones(host):
    ack = host.connect()
    assert ack.version == 2 and ack.v_max == 3.0
    motors = host.core.motors
    host.send(P.SetVoltages((2.5, 3.5, -1.0), (0.3, 0.3, 1.5), (0.4, 0.0, -2.0)))
    assert host.of(P.Error) == []
    # D: |V| + 0.5 > 3 -> amplitude 0.5 scaled to 0.5 V; E: V clamped to 3 V, no room left;
    # F: amplitude 2.5 scaled to 2 V, S and C by the same factor 0.8
    np.testing.assert_allclose(motors.volts, [2.5, 3.0, -1.0], rtol=1e-6)
    np.testing.assert_allclose(motors.sin_term, [0.3, 0.0, 1.2], rtol=1e-6)
    np.testing.assert_allclose(motors.cos_term, [0.4, 0.0, -1.6], rtol=1e-6)
    host.send(P.SetVoltages((2.9, 0.0, 0.0), (0.3, 0.0, 0.0), (0.4, 0.0, 0.0)))
    np.testing.assert_allclose(motors.sin_term[0], 0.06, rtol=1e-5)   # 0.1 / 0.5
    np.testing.assert_allclose(motors.cos_term[0], 0.08, rtol=1e-5)
    peak = 0.0
    for _ in range(100):                                    # over several revolutions
        host.send(P.Heartbeat(0))
        host.run(0.002)
        peak = max(peak, abs(motors.applied()[0]))
    assert 2.9 < peak <= 3.0 + 1e-6                         # V + hypot(S, C) = v_max
    assert host.of(P.State)[-1][1].voltages[0] == pytest.approx(2.9)   # STATE: the mean V
    before = (motors.volts.copy(), motors.sin_term.copy(), motors.cos_term.copy())
    errors = len(host.of(P.Error))
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0)):
        host.send(P.SetVoltages((1.0, 1.0, 1.0), bad, (0.0, 0.0, 0.0)))
        host.send(P.SetVoltages((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), bad))
    codes = [e.code for _, e in host.of(P.Error)[errors:]]
    assert codes == [P.ErrorCode.OUT_OF_RANGE] * 4
    for now, was in zip((motors.volts, motors.sin_term, motors.cos_term), before):
        np.testing.assert_array_equal(now, was)             # the frames were ignored
    # the watchdog, ENABLE 0 and a new HELLO clear the terms with the voltages
    host.run(0.3)
    assert host.of(P.State)[-1][1].flags & P.FLAG_WATCHDOG
    assert not motors.sin_term.any() and not motors.cos_term.any() and not motors.volts.any()


def test_an_older_board_speaks_version_1_only():
    host = Host(BoardCore(PARAMS, max_version=1))
    host.send(P.Hello(2, 2))                          # a host that needs version 2
    error = host.of(P.Error)[-1][1]
    assert error.code == P.ErrorCode.UNSUPPORTED_VERSION and error.detail == 1
    ack = host.connect()                              # offers 1-2: the board picks 1
    assert ack.version == 1
    assert ack.capabilities == P.CAP_SPEED | P.CAP_POSITION | P.CAP_CURRENT   # no bit 3
    motors = host.core.motors
    # a version-2 frame is refused (another version), and so is a 36-byte payload in
    # version 1: nothing of them is applied
    host.send(None, raw=P.FrameEncoder(2).encode(
        P.SetVoltages((1.0, 1.0, 1.0), (S_GRAVITY,) * 3, (0.0,) * 3)))
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.UNSUPPORTED_VERSION
    payload = P.SetVoltages((1.0, 1.0, 1.0), (S_GRAVITY,) * 3, (0.0,) * 3).pack(2)
    host.send(None, raw=P.encode_frame(P.MsgType.SET_VOLTAGES, payload, 40, version=1))
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.BAD_PAYLOAD
    assert not motors.volts.any() and not motors.sin_term.any()
    assert host.core.malformed == 2
    host.send(P.SetVoltages((1.2, 0.0, -1.2)))        # the 12-byte payload: applied
    np.testing.assert_allclose(motors.volts, [1.2, 0.0, -1.2], rtol=1e-6)
    assert not motors.sin_term.any() and not motors.cos_term.any()
    assert len(host.of(P.Error)) == 3                 # no error for it
    host.run(0.1, heartbeat=0.05)
    state = host.of(P.State)[-1][1]
    assert state.voltages == (pytest.approx(1.2), 0.0, pytest.approx(-1.2))
    with pytest.raises(ValueError, match='max_version'):
        BoardCore(PARAMS, max_version=0)


def test_a_board_without_angle_sensing_refuses_angle_terms():
    host = Host(BoardCore(PARAMS, speed_sensing=False))
    ack = host.connect()
    assert ack.version == 2 and not ack.capabilities & P.CAP_ANGLE_TERMS
    host.send(P.SetVoltages((1.0, 0.0, 0.0), (S_GRAVITY, 0.0, 0.0)))
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.OUT_OF_RANGE
    assert not host.core.motors.volts.any()
    host.send(P.SetVoltages((1.0, 0.0, 0.0)))         # version 2, terms 0: fine
    assert host.core.motors.volts[0] == pytest.approx(1.0)
    assert len(host.of(P.Error)) == 1


# -- over a real pty ---------------------------------------------------------------------

class ServedBoard:
    """A BoardEmulator served by a thread."""

    def __init__(self, link, **core_options):
        self.emulator = BoardEmulator(BoardCore(PARAMS, **core_options), link=link)
        self.path = self.emulator.open()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.emulator.serve, args=(self.stop,),
                                       daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        self.emulator.close()


def _drive(backend, volts, seconds, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
    """Run read/write cycles for ``seconds``; return the reports."""
    reports = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rc, states = backend.read(0.002)
        assert rc is ReturnType.OK, backend.last_error
        if states is not None:
            reports.append(states)
        assert backend.write(volts, sin_term, cos_term) is ReturnType.OK, backend.last_error
    return reports


def test_serial_backend_life_cycle_loss_and_reconnection(tmp_path):
    link = str(tmp_path / 'board')
    board = ServedBoard(link)
    backend = SerialBackend(link, link_timeout_s=1.0, watchdog_s=0.5, reconnect_period_s=0.1)
    try:
        assert backend.state is BackendState.UNCONFIGURED
        assert backend.on_activate() is CallbackReturn.FAILURE   # not configured yet
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.info.speed_sensing and backend.info.protocol_version == 2
        assert backend.info.angle_terms
        assert backend.info.watchdog_s == pytest.approx(0.5)
        assert backend.on_activate() is CallbackReturn.SUCCESS, backend.last_error
        reports = _drive(backend, (1.4, 0.0, -1.4), 0.6)    # 15 time constants
        last = reports[-1]
        target = steady_state_speed(PARAMS.motor, 1.4)
        assert last.velocities[0] == pytest.approx(target, rel=0.01)
        assert last.velocities[2] == pytest.approx(-target, rel=0.01)
        assert last.enabled and len(reports) > 100
        assert backend.frame_counters['rejected_frames'] == 0
        assert backend.on_deactivate() is CallbackReturn.SUCCESS, backend.last_error
        reports = _drive(backend, (1.4, 0.0, -1.4), 0.1)    # inactive: no voltages
        assert reports[-1].voltages == (0.0, 0.0, 0.0) and not reports[-1].enabled
        assert backend.on_activate() is CallbackReturn.SUCCESS

        board.close()                                      # the pty disappears
        deadline = time.monotonic() + 5.0
        while backend.state is not BackendState.ERROR and time.monotonic() < deadline:
            backend.read(0.01)
            backend.write((1.0, 0.0, 0.0))
        assert backend.state is BackendState.ERROR
        assert 'failed' in backend.last_error or 'hung up' in backend.last_error \
            or 'no frame' in backend.last_error, backend.last_error
        assert not backend.reconnect()                     # nothing there yet
        assert 'does not exist' in backend.last_error, backend.last_error

        board = ServedBoard(link)                          # a new pty, the same link
        deadline = time.monotonic() + 5.0
        while not backend.reconnect() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert backend.state is BackendState.ACTIVE, backend.last_error
        assert backend.configurations == 2
        reports = _drive(backend, (1.4, 0.0, 0.0), 0.3)
        assert reports[-1].velocities[0] > 0.9 * target
    finally:
        backend.shutdown()
        board.close()
    assert not os.path.lexists(link)


def test_serial_backend_sees_a_board_without_speed_sensing(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), speed_sensing=False)
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert not backend.info.speed_sensing
        assert backend.on_activate() is CallbackReturn.SUCCESS
        reports = _drive(backend, (1.4, 0.0, 0.0), 0.1)
        assert reports[-1].velocities is None and reports[-1].positions is None
        assert reports[-1].voltages[0] == pytest.approx(1.4)
    finally:
        backend.shutdown()
        board.close()


def test_serial_backend_sends_the_angle_terms_to_a_version_2_board(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'))
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    motors = board.emulator.core.motors
    terms = ((S_GRAVITY, S_GRAVITY, 0.0), (0.0, 0.0, 0.05))
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.info.protocol_version == 2 and backend.info.angle_terms
        assert backend.on_activate() is CallbackReturn.SUCCESS
        sent = backend.counters['frames_sent']
        _drive(backend, (1.0, -1.0, 1.0), 0.1, *terms)
        assert backend.sent_terms == terms
        np.testing.assert_allclose(motors.sin_term, terms[0], rtol=1e-6)   # float32
        np.testing.assert_allclose(motors.cos_term, terms[1], rtol=1e-6)
        assert backend.counters['angle_terms_dropped'] == 0
        # sent once, then heartbeats; a change of the terms alone is sent again
        frames = backend.counters['frames_sent'] - sent
        assert frames <= 1 + backend.counters['heartbeats']
        _drive(backend, (1.0, -1.0, 1.0), 0.05, (0.0, S_GRAVITY, 0.0), terms[1])
        np.testing.assert_allclose(motors.sin_term, [0.0, S_GRAVITY, 0.0], rtol=1e-6)
        # the host clamps as the board does, so what it records is what the board applies
        _drive(backend, (2.9, 0.0, 0.0), 0.05, (0.3, 0.0, 0.0), (0.4, 0.0, 0.0))
        assert backend.sent_terms[0][0] == pytest.approx(0.06)
        np.testing.assert_allclose(motors.sin_term[0], 0.06, rtol=1e-5)
        assert backend.counters['clamped'] > 0
        # deactivation: V and terms 0
        assert backend.on_deactivate() is CallbackReturn.SUCCESS
        assert backend.sent_terms == ((0.0,) * 3, (0.0,) * 3)
        time.sleep(0.05)
        assert not motors.volts.any() and not motors.sin_term.any()
    finally:
        backend.shutdown()
        board.close()


def test_serial_backend_drops_the_angle_terms_for_a_version_1_board(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), max_version=1)
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    motors = board.emulator.core.motors
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.info.protocol_version == 1 and not backend.info.angle_terms
        assert backend.on_activate() is CallbackReturn.SUCCESS
        reports = _drive(backend, (1.2, 0.0, -1.2), 0.2, (S_GRAVITY,) * 3)
        assert backend.counters['angle_terms_dropped'] > 0
        assert backend.sent_terms == ((0.0,) * 3, (0.0,) * 3)
        np.testing.assert_allclose(motors.volts, [1.2, 0.0, -1.2], rtol=1e-6)
        assert not motors.sin_term.any()
        assert board.emulator.core.malformed == 0 and backend.counters['board_errors'] == 0
        assert reports[-1].voltages[0] == pytest.approx(1.2)
    finally:
        backend.shutdown()
        board.close()


def test_serial_backend_reports_a_port_without_a_board(tmp_path):
    master, slave = os.openpty()     # a pty with nobody answering
    try:
        backend = SerialBackend(os.ttyname(slave), handshake_timeout_s=0.3)
        assert backend.on_configure() is CallbackReturn.ERROR
        assert backend.state is BackendState.ERROR
        assert 'no HELLO_ACK' in backend.last_error
        backend = SerialBackend(str(tmp_path / 'missing'))
        assert backend.on_configure() is CallbackReturn.ERROR
        assert 'does not exist' in backend.last_error
    finally:
        os.close(master)
        os.close(slave)


def _emulator_session(link, args, check):
    """
    Run ``vibrobot board-emulator --link link *args``, configure a backend, stop it.

    ``check(backend)`` asserts on the configured backend; returns (exit status, stderr).
    """
    proc = subprocess.Popen([os.path.join(BIN, 'vibrobot'), 'board-emulator', '--link', link,
                             *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == link
        backend = SerialBackend(link, link_timeout_s=2.0)
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        check(backend)
        backend.shutdown()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


def test_board_emulator_command_prints_its_path_and_exits_on_sigterm(tmp_path):
    link = str(tmp_path / 'board')

    def check(backend):
        assert os.path.islink(link) and os.readlink(link).startswith('/dev/pts/')
        assert backend.info.watchdog_s == pytest.approx(0.2)   # requested by the HELLO
    code, err = _emulator_session(link, ['--watchdog-ms', '300'], check)
    assert code == 0, err
    assert 'Traceback' not in err and 'host connected' in err, err
    assert not os.path.lexists(link)


def test_board_emulator_command_refuses_bad_options():
    result = subprocess.run([os.path.join(BIN, 'vibrobot'), 'board-emulator',
                             '--watchdog-ms', '-5'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert '--watchdog-ms' in result.stderr and 'Traceback' not in result.stderr


def test_board_emulator_command_emulates_an_older_board(tmp_path):
    link = str(tmp_path / 'board')

    def check(backend):
        assert backend.info.protocol_version == 1 and not backend.info.angle_terms
    code, err = _emulator_session(link, ['--max-version', '1'], check)
    assert code == 0, err
    assert 'protocol versions 1\n' in err and 'host connected: protocol version 1,' in err, err
    result = subprocess.run([os.path.join(BIN, 'vibrobot'), 'board-emulator',
                             '--max-version', '3'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert '--max-version' in result.stderr and 'Traceback' not in result.stderr
