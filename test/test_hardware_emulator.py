"""
Tests of the board emulator (vibrobot_ros.hardware.emulator) and the serial backend.

The board (:class:`BoardCore`) runs on a simulated clock, frame by frame, as a
firmware would run on its own: the firmware of ``vibrobot_ros/board/``
against Eq. 11 motors.  Protocol version 3 (the board loop): a program
uploaded as BEGIN / BLOCKS / COMMIT runs its blocks back to back with no
host in the loop, reports every event as the simulator's board does (the
same events and revolution counts as :class:`BoardSimulation` with the
platform physics) and ends with PROGRAM_DONE at the right count; the PWM
stage's angle stop cuts every motor at the stop angle within the
integration; a dead driver stage (``hold_motor``) makes the synchronous
start fail: FAULT_PHASE_LOCK, the block aborted, the long reason whole on the
host; a speed command is held to 0.5 %; the firmware's command timeout ends
an open-ended motion (heartbeats do not feed it) but not a finite program;
incomplete, inconsistent and refused uploads are answered with their error
codes and reasons, and a commit resent after a lost ACK runs once; a board
too far behind its clock drops the backlog.  Versions 1-2 and a board
without angle sensing are voltage pass-throughs (Eq. 11 steady speed, the
gravity term, clamping, the link watchdog; no SET_SPEEDS).  Bad frames are
counted and answered.  Over a real pty (:class:`BoardEmulator` in a thread)
the :class:`SerialBackend` goes through its life cycle, uploads a program,
resends frames whose ACK was lost, refuses speeds and programs for a
pass-through board with the reason, loses the board when the pty goes away
and reconnects through the same symlink.  The bridge's decisions without ROS
(:class:`BridgeCore` on that backend): limits before anything is sent, a
program's reports relayed, FAULT_LINK and refusals while the link is down, a
pass-through board's voltage ended when not renewed; the pose sensor's twist
in base_link.  Finally the ``vibrobot
board-emulator`` command prints its device path first, exits cleanly on
SIGTERM, takes ``--hold-motor`` and ``--max-version 2``, and refuses bad
options.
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

from vibrobot_ros.board import Block, BoardSimulation, Program
from vibrobot_ros.board.status import (
    EV_ACCEPTED, EV_BLOCK_DONE, EV_BLOCK_STARTED, EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED,
    EV_STATE, FAULT_PHASE_LOCK, FAULT_WATCHDOG, ST_FAULT, ST_IDLE, ST_VOLTAGE,
)
from vibrobot_ros.hardware import protocol as P
from vibrobot_ros.hardware.backend import (
    BackendState, CallbackReturn, ProgramCommand, ReturnType, SpeedCommand, StopCommand,
    VoltageCommand,
)
from vibrobot_ros.hardware.bridge import body_twist, BridgeCore, FAULT_LINK
from vibrobot_ros.hardware.emulator import BoardCore, BoardEmulator
from vibrobot_ros.hardware.serial_backend import SerialBackend, StatusAssembler
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed
from vibrobot_ros.physics.simulation import PlatformSimulator

PARAMS = load_params()
BIN = os.path.dirname(sys.executable)
S_GRAVITY = gravity_compensation_voltage(PARAMS)     # 0.127 V
RPM = 2.0 * math.pi / 60.0
TWO_PI = 2.0 * math.pi
W = 9800.0 * RPM
WR = 9300.0 * RPM
DT = 0.001          # the board's control period (1 kHz)


def program_three():
    """Return a translation, a rotation, a translation: 60 revolutions in three blocks."""
    return Program((Block((-W, 0.0, W), 30, 0.0, 1), Block((WR, WR, WR), 20, 0.5, 2),
                    Block((0.0, -W, W), 10, 0.0, 3)), 11)


class Host:
    """Test-side host speaking the protocol to a BoardCore on a simulated clock."""

    def __init__(self, core):
        self.core = core
        self.enc = P.FrameEncoder()
        self.dec = P.FrameDecoder()
        self.asm = StatusAssembler()
        self.t = 0.0
        self.received = []      # (t, message)
        self.statuses = []      # (t, BoardStatus), messages put together
        self.sent = []          # (board time, message)
        self.unwrap = [P.PositionUnwrapper() for _ in range(3)]

    def _take(self, data):
        for frame in self.dec.feed(data):
            msg = P.decode_message(frame)
            self.received.append((self.t, msg))
            self.statuses += [(self.t, s) for _, s in self.asm.feed(frame.seq, msg)]

    def send(self, message, raw=None):
        """Send a message (or raw bytes) now; return the SEQ it went out with."""
        seq = self.enc.seq
        data = raw if raw is not None else self.enc.encode(message)
        self._take(self.core.receive(data, self.t))
        self.sent.append((self.core.t, message))
        return seq

    def run(self, duration, dt=DT, heartbeat=None, command=None, every=0.05):
        """Advance the clock by ``duration`` in steps of ``dt``; send ``heartbeat`` s apart."""
        end = self.t + duration
        last = self.t
        while self.t < end - 1e-12:
            self.t = min(self.t + dt, end)
            if heartbeat is not None and self.t - last >= heartbeat:
                self.send(P.Heartbeat(0))
                last = self.t
            elif command is not None and self.t - last >= every:
                self.send(command)
                last = self.t
            self._take(self.core.poll(self.t))

    def run_until(self, predicate, limit, **options):
        """Run in 10 ms steps until ``predicate()``; fail after ``limit`` s of board time."""
        end = self.t + limit
        while not predicate():
            assert self.t < end, f'not reached within {limit} s: {self.events()[-5:]}'
            self.run(0.01, **options)

    def of(self, cls, since=-math.inf):
        return [(t, m) for t, m in self.received if isinstance(m, cls) and t >= since]

    def answer(self, seq):
        """Return the ACK or ERROR answering the frame sent with ``seq``."""
        for _, m in reversed(self.received):
            if isinstance(m, P.Ack) and m.acked_seq == seq:
                return m
            if isinstance(m, P.Error) and m.offending_seq == seq:
                return m
        raise AssertionError(f'no answer to SEQ {seq}')

    def events(self, since=-math.inf):
        """Return the reports of events, not the periodic ones, received from a time on."""
        return [s for t, s in self.statuses if s.event != 0 and t >= since]

    def connect(self, **hello):
        self.send(P.Hello(**hello))
        (ack,) = [m for _, m in self.of(P.HelloAck)][-1:]
        self.enc.version = ack.version          # every later frame: the negotiated version
        self.send(P.Enable(True))
        return ack

    def upload(self, program, append=False, skip=()):
        """BEGIN, BLOCKS (leaving out the frames of index ``skip``), COMMIT; return the answers."""
        return self.upload_records(program.program_id, records_of(program), append, skip)

    def upload_records(self, program_id, records, append=False, skip=()):
        """Upload block records as :meth:`upload` does."""
        answers = [self.answer(self.send(P.ProgramBegin(program_id, len(records), append)))]
        for k, first in enumerate(range(0, len(records), P.BLOCKS_PER_FRAME)):
            if k in skip:
                continue
            chunk = tuple(records[first:first + P.BLOCKS_PER_FRAME])
            answers.append(self.answer(self.send(P.ProgramBlocks(program_id, first, chunk))))
        answers.append(self.answer(self.send(P.ProgramCommit(
            program_id, len(records), P.block_checksum(records)))))
        return answers

    def mean_speeds(self, t0, t1):
        """Speeds from the STATE positions between t0 and t1."""
        rows = []
        for t, m in self.of(P.State):
            angles = [u.update(raw) for u, raw in zip(self.unwrap, m.positions)]
            if t0 <= t <= t1:
                rows.append((t, *angles))
        rows = np.array(rows)
        return (rows[-1, 1:] - rows[0, 1:]) / (rows[-1, 0] - rows[0, 0])


def records_of(program):
    return [P.pack_block(b.omega, b.revolutions, b.stop_phase, b.block_id)
            for b in program.blocks]


def ok(answer):
    return isinstance(answer, P.Ack) and answer.status == P.ErrorCode.OK


@pytest.fixture
def host():
    return Host(BoardCore(PARAMS))


# -- version 3: the board loop --------------------------------------------------------------

def test_handshake_of_a_board_loop(host):
    host.send(P.SetSpeeds((W, 0.0, -W)))                  # before HELLO
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.NOT_CONFIGURED
    host.send(P.Hello(4, 5))                              # no common version
    error = host.of(P.Error)[-1][1]
    assert error.code == P.ErrorCode.UNSUPPORTED_VERSION and error.detail == 3
    host.run(0.05)
    assert host.of(P.State) == [] and host.statuses == []   # no reports before HELLO
    ack = host.connect(report_period_us=2000)
    assert (ack.version, ack.n_motors, ack.report_period_us) == (3, 3, 2000)
    assert ack.capabilities == (P.CAP_SPEED | P.CAP_POSITION | P.CAP_CURRENT
                                | P.CAP_ANGLE_TERMS | P.CAP_BOARD_LOOP)
    assert ack.watchdog_ms == 500 and ack.v_max == 1.5      # the board's config
    assert ack.board_id == 'VBEMU-3'
    host.run(0.1)
    times = [t for t, _ in host.of(P.State)]
    assert np.diff(times) == pytest.approx(0.002, abs=1e-9)    # board time: exact
    periodic = [t for t, s in host.statuses if s.event == 0]
    assert np.diff(periodic) == pytest.approx(0.02, abs=1e-9)  # status_rate_hz 50
    assert host.statuses[-1][1].state == ST_IDLE
    # watchdog_ms: 0xFFFF turns the command timeout off, other values are clamped
    assert host.connect(watchdog_ms=P.WATCHDOG_OFF).watchdog_ms == P.WATCHDOG_OFF
    assert host.core.board.config.command_timeout == 0.0
    assert host.connect(watchdog_ms=5).watchdog_ms == 20


def test_a_program_runs_its_blocks_back_to_back_as_the_simulated_board(host):
    host.connect()
    answers = host.upload(program_three())
    assert all(ok(a) for a in answers) and len(answers) == 3
    host.run_until(lambda: any(s.event == EV_PROGRAM_DONE for s in host.events()), 10.0,
                   heartbeat=0.05)
    events = host.events()
    assert [s.event for s in events] == [EV_ACCEPTED] + [
        EV_BLOCK_STARTED, EV_STATE, EV_BLOCK_DONE] * 3 + [EV_PROGRAM_DONE]
    done = [s for s in events if s.event == EV_BLOCK_DONE]
    assert [s.block_id for s in done] == [1, 2, 3]
    assert [s.blocks_done for s in done] == [1, 2, 3]
    assert all(s.program_id == 11 and s.blocks_total == 3 for s in done)
    for s, revolutions in zip(done, (30, 20, 10)):
        # cut at revolutions + stop phase, then coasting to rest
        assert revolutions <= s.revolutions < revolutions + 1.0
    last = events[-1]
    assert last.state == ST_IDLE and last.blocks_done == 3 and last.program_id == 11
    assert host.of(P.State)[-1][1].speeds == (0.0, 0.0, 0.0)     # at rest
    # the same firmware as the simulator's board (there with the platform physics):
    # the same events, the same counts to a few thousandths of a revolution
    sim = [r for r in BoardSimulation(PARAMS).run_program(program_three())
           if r.event_name != 'periodic']
    assert [r.event for r in sim] == [s.event for s in events]
    np.testing.assert_allclose([s.revolutions for s in done],
                               [r.revolutions for r in sim if r.event == EV_BLOCK_DONE],
                               atol=5e-3)
    np.testing.assert_allclose([s.t for s in events], [r.t for r in sim], atol=0.0105)


def test_the_angle_stop_cuts_every_motor_at_the_stop_angle(host):
    host.connect()
    assert all(ok(a) for a in host.upload(Program((Block((W, 0.0, -W), 25, 2.0, 4),), 2)))
    motors, board = host.core.motors, host.core.board
    spec = None
    while motors.stop_cut is None:
        host.run(DT)
        spec = board.output.stop or spec
        assert host.t < 5.0
    sense, ref, angle = spec
    assert (sense, ref) == (1, 0)
    origin = angle - 25 * TWO_PI - 2.0
    assert origin == pytest.approx(TWO_PI * round(origin / TWO_PI), abs=1e-9)  # a zero phase
    t_cut, theta = motors.stop_cut
    assert theta[0] - angle == pytest.approx(0.0, abs=1e-6)      # at the angle, not a tick later
    assert not motors.volts.any() and not motors.sin_term.any()  # every motor, at once
    assert t_cut < host.t and host.t - t_cut <= DT
    host.run(0.5)
    done = [s for s in host.events() if s.event == EV_BLOCK_DONE][0]
    assert done.revolutions == pytest.approx(25 + 2.0 / TWO_PI, abs=0.15)   # coasted on


def test_a_dead_driver_stage_makes_the_phase_lock_fail_and_aborts_the_block():
    host = Host(BoardCore(PARAMS, hold_motor=2))           # motor F gets 0 V
    host.connect()
    assert all(ok(a) for a in host.upload(Program((Block((-W, 0.0, W), 40, 0.0, 7),
                                                   Block((-W, 0.0, W), 40, 0.0, 8)), 5)))
    host.run_until(lambda: any(s.event == EV_FAULT for s in host.events()), 5.0,
                   heartbeat=0.05)
    fault = [s for s in host.events() if s.event == EV_FAULT][0]
    assert fault.state == ST_FAULT and fault.fault == FAULT_PHASE_LOCK
    assert fault.block_id == 7 and fault.blocks_done == 0
    # the sync timeout (2 s of board time) after the block started
    started = [s.t for s in host.events() if s.event == EV_BLOCK_STARTED][0]
    assert 2.0 - 1e-9 <= fault.t - started <= 2.0 + 2 * DT      # board time
    # the whole reason reached the host (longer than a STATUS frame holds)
    assert fault.message.startswith('phase lock: group DF not in step after 2.00 s')
    assert fault.message.endswith('block aborted, motors stopped')
    assert len(fault.message.encode()) > P.STATUS_TEXT_IN_STATUS
    host.run(0.3, heartbeat=0.05)
    assert not any(s.event in (EV_BLOCK_DONE, EV_PROGRAM_DONE) for s in host.events())
    state = host.of(P.State)[-1][1]
    assert state.voltages == (0.0, 0.0, 0.0)
    assert host.statuses[-1][1].state == ST_FAULT and host.statuses[-1][1].blocks_done == 0
    assert host.core.motors.omega[2] == 0.0                # the dead motor never turned


def test_speed_command_is_held_and_the_command_timeout_ends_it(host):
    host.connect()
    w = 10000.0 * RPM
    command = P.SetSpeeds((-w, 0.0, w))
    host.send(command)
    host.run(1.5, command=command, every=0.1)               # re-sent at 10 Hz
    t0 = host.t
    host.run(0.5, command=command, every=0.1)
    speeds = host.mean_speeds(t0, host.t)
    assert speeds[0] == pytest.approx(-w, rel=5e-3) and speeds[2] == pytest.approx(w, rel=5e-3)
    assert speeds[1] == 0.0
    # heartbeats keep the link, not the motion: the firmware's timeout (0.5 s) ends it
    host.run(1.0, heartbeat=0.02)
    last = [t for t, m in host.sent if isinstance(m, P.SetSpeeds)][-1]   # board time
    (fault,) = [s for s in host.events() if s.event == EV_FAULT]
    assert fault.fault == FAULT_WATCHDOG and fault.message.startswith('watchdog')
    assert 0.5 - 1e-9 <= fault.t - last <= 0.5 + 2 * DT
    assert host.of(P.State)[-1][1].flags & P.FLAG_WATCHDOG
    # a finite program is bounded by itself: it runs to its end with no frame at all
    assert all(ok(a) for a in host.upload(Program((Block((-w, 0.0, w), 50, 0.0, 1),), 9)))
    t_sent = host.t
    host.run(3.0)
    assert [s.event for s in host.events(since=t_sent)][-1] == EV_PROGRAM_DONE
    assert not host.of(P.State)[-1][1].flags & P.FLAG_WATCHDOG


def test_uploads_that_are_incomplete_inconsistent_or_refused(host):
    host.connect()
    program = Program(tuple(Block((-W, 0.0, W), 5, 0.0, k) for k in range(12)), 21)
    answers = host.upload(program, skip=(1,))              # blocks 5-9 never sent
    assert all(ok(a) for a in answers[:-1])
    error = answers[-1]
    assert error.code == P.ErrorCode.PROGRAM_INCOMPLETE and error.detail == 5
    rejected = host.events()[-1]
    assert rejected.event == EV_REJECTED
    assert rejected.message == 'program 21: 5 of 12 blocks missing (first: 5); not run'
    assert host.core.board.state == 'idle'                  # nothing runs
    # the upload stayed open: the missing frame, then the commit again
    records = records_of(program)
    assert ok(host.answer(host.send(P.ProgramBlocks(21, 5, tuple(records[5:10])))))
    commit = P.ProgramCommit(21, 12, P.block_checksum(records))
    assert ok(host.answer(host.send(commit)))
    accepted = [s for s in host.events() if s.event == EV_ACCEPTED]
    assert len(accepted) == 1 and accepted[0].blocks_total == 12
    # the commit again, as after a lost ACK: acknowledged, not run twice
    assert ok(host.answer(host.send(commit)))
    assert len([s for s in host.events() if s.event == EV_ACCEPTED]) == 1
    assert host.core.programs_loaded == 1
    # frames that do not belong to an open upload
    error = host.answer(host.send(P.ProgramBlocks(22, 0, (records[0],))))
    assert error.code == P.ErrorCode.PROGRAM_SEQUENCE and error.detail == 0xFFFFFFFF
    host.answer(host.send(P.ProgramBegin(23, 2)))
    error = host.answer(host.send(P.ProgramBlocks(23, 1, tuple(records[:2]))))
    assert error.code == P.ErrorCode.PROGRAM_SEQUENCE and error.detail == 2
    host.answer(host.send(P.ProgramBlocks(23, 0, tuple(records[:2]))))
    error = host.answer(host.send(P.ProgramCommit(23, 2, 0x1234)))
    assert error.code == P.ErrorCode.PROGRAM_CHECKSUM
    assert error.detail == P.block_checksum(records[:2])
    error = host.answer(host.send(P.ProgramBegin(24, 2000)))
    assert error.code == P.ErrorCode.OUT_OF_RANGE and error.detail == 1024
    # blocks the firmware refuses: an open-ended block before the last, a speed too high
    for omegas, revolutions, words in (
            (((-W, 0.0, W), (-W, 0.0, W)), (0, 3), 'runs until stopped'),
            (((-W, 0.0, W), (-2 * W, 0.0, 2 * W)), (3, 3), 'block 1 (id 2)')):
        records = [P.pack_block(w, n, 0.0, k + 1)
                   for k, (w, n) in enumerate(zip(omegas, revolutions))]
        error = host.upload_records(30, records)[-1]
        assert error.code == P.ErrorCode.PROGRAM_REFUSED and error.detail == 0xFFFFFFFF
        assert words in host.events()[-1].message and host.events()[-1].event == EV_REJECTED
    bad = bytearray(P.pack_block((-W, 0.0, W), 3, 0.0, 1))
    bad[16:20] = np.float32(7.0).tobytes()                # stop phase 7 rad: out of range
    host.answer(host.send(P.ProgramBegin(31, 1)))
    host.answer(host.send(P.ProgramBlocks(31, 0, (bytes(bad),))))
    error = host.answer(host.send(P.ProgramCommit(31, 1, P.block_checksum([bytes(bad)]))))
    assert error.code == P.ErrorCode.PROGRAM_REFUSED and error.detail == 0
    assert 'stop_phase' in host.events()[-1].message
    assert host.core.programs_loaded == 1
    # the motors disabled: no program runs
    host.send(P.Enable(False))
    assert host.upload(program)[-1].code == P.ErrorCode.NOT_ENABLED


def test_bad_frames_are_counted_and_answered(host):
    host.connect()
    good = host.enc.encode(P.Heartbeat(1))
    bad_crc = bytearray(host.enc.encode(P.Heartbeat(2)))
    bad_crc[-2] ^= 0xFF
    bad_payload = P.encode_frame(P.MsgType.SET_SPEEDS, b'\x00' * 5, 77, version=3)
    host.send(None, raw=b'\x01\x02' + bytes(bad_crc) + bad_payload + b'\xa5' + good)
    host.run(0.01)
    state = host.of(P.State)[-1][1]
    assert state.board_rx_errors == 2
    assert state.last_host_seq == P.FrameDecoder().feed(good)[0].seq
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.BAD_PAYLOAD
    old = P.FrameEncoder(2).encode(P.SetVoltages((1.0, 0.0, 0.0)))    # another version
    host.send(None, raw=old)
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.UNSUPPORTED_VERSION
    host.send(None, raw=host.enc.encode(P.State(0, 0, 0, 0, (0.0,) * 3, (0,) * 3, (0.0,) * 3,
                                                (0.0,) * 3)))          # board-to-host type
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.UNKNOWN_TYPE
    host.send(P.SetSpeeds((math.nan, 0.0, 0.0)))
    assert host.of(P.Error)[-1][1].code == P.ErrorCode.OUT_OF_RANGE
    host.send(P.SetSpeeds((-3 * W, 0.0, 3 * W)))        # above omega_tip: the firmware says no
    assert host.events()[-1].event == EV_REJECTED
    assert 'translation' in host.events()[-1].message
    assert host.core.board.state == 'idle'


def test_a_board_far_behind_its_clock_drops_the_backlog(host):
    host.connect()
    host.t = 1.0                                         # a second without being served
    host._take(host.core.poll(host.t))
    assert host.core.t == pytest.approx(0.05, abs=2 * DT)   # max_lag_s of ticks, not 1000
    assert host.core.slipped_s == pytest.approx(0.95, abs=2 * DT)
    host.run(0.1)
    assert host.core.t == pytest.approx(0.15, abs=2 * DT)


# -- voltage pass-through: versions 1-2, or no angle sensing ----------------------------------

@pytest.fixture
def old_host():
    host = Host(BoardCore(PARAMS, max_version=2, v_max=3.0))
    ack = host.connect()
    assert ack.version == 2 and not ack.capabilities & P.CAP_BOARD_LOOP
    return host


def test_motor_model_reaches_the_eq11_steady_speed_and_matches_the_core(old_host):
    host = old_host
    volts = (1.0, -1.4, 1.2)
    host.send(P.SetVoltages(volts))
    host.run(1.0, heartbeat=0.05)            # ~25 mechanical time constants (0.04 s)
    t0 = host.t
    host.run(1.0, heartbeat=0.05)
    speeds = host.mean_speeds(t0, host.t)
    for v, w in zip(volts, speeds):
        assert w == pytest.approx(steady_state_speed(PARAMS.motor, v), rel=2e-3)
    # the very same Eq. 11, integrated by the physics core with its event location
    core = PlatformSimulator(PARAMS)
    core.set_voltages(volts)
    core.advance_to(1.0)
    a0 = core.motor_angles.copy()
    core.advance_to(2.0)
    np.testing.assert_allclose(speeds, (core.motor_angles - a0) / 1.0, rtol=2e-5)
    _, state = host.of(P.State)[-1]
    m = PARAMS.motor
    for v, w, i in zip(state.voltages, state.speeds, state.currents):
        assert i == pytest.approx((v - m.k_T * w) / m.R, rel=1e-5, abs=1e-7)
    assert host.statuses == []                           # a pass-through has no STATUS


def test_a_pass_through_board_takes_no_speeds_or_programs(old_host):
    host = old_host
    host.send(None, raw=host.enc.encode(P.SetVoltages((1.0, 0.0, 0.0))))
    with pytest.raises(ValueError):                      # no SET_SPEEDS in version 2 ...
        P.FrameEncoder(2).encode(P.SetSpeeds((W, 0.0, -W)))
    for message in (P.SetSpeeds((W, 0.0, -W)), P.ProgramBegin(1, 1), P.Stop()):
        raw = P.encode_frame(message.TYPE, message.pack(), 40, version=2)
        host.send(None, raw=raw)                         # ... and a board of 2 knows none
        assert host.of(P.Error)[-1][1].code == P.ErrorCode.UNKNOWN_TYPE
    nosense = Host(BoardCore(PARAMS, speed_sensing=False))
    ack = nosense.connect()
    assert ack.version == 3 and ack.capabilities == 0      # no angles: no board loop
    nosense.send(P.SetSpeeds((W, 0.0, -W)))
    assert nosense.of(P.Error)[-1][1].code == P.ErrorCode.NOT_SUPPORTED
    nosense.send(P.ProgramBegin(1, 1))
    assert nosense.of(P.Error)[-1][1].code == P.ErrorCode.NOT_SUPPORTED
    nosense.send(P.SetVoltages((1.4, 0.0, 0.0)))
    nosense.run(0.1, heartbeat=0.05)
    state = nosense.of(P.State)[-1][1]
    assert not state.flags & (P.FLAG_SPEED_VALID | P.FLAG_POSITION_VALID)
    assert all(math.isnan(w) for w in state.speeds)
    assert state.voltages[0] == pytest.approx(1.4)
    assert nosense.core.motors.omega[0] > 500.0            # the motor itself does run
    assert ok(nosense.answer(nosense.send(P.Stop())))      # STOP: 0 V on any v3 board
    nosense.run(0.01, heartbeat=0.05)
    assert nosense.of(P.State)[-1][1].voltages == (0.0, 0.0, 0.0)


def test_link_watchdog_of_a_pass_through_stops_the_motors_when_frames_stop():
    host = Host(BoardCore(PARAMS, max_version=2))
    ack = host.connect(watchdog_ms=100)
    assert ack.watchdog_ms == 100
    host.send(P.SetVoltages((1.4, 0.0, -1.4)))
    host.run(0.5, heartbeat=0.02)
    running = host.of(P.State)[-1][1]
    assert running.speeds[0] > 1000.0 and not running.flags & P.FLAG_WATCHDOG
    host.send(P.Heartbeat(0))                    # the last frame
    t_last = host.t
    host.run(0.095)
    assert host.of(P.State)[-1][1].voltages == (pytest.approx(1.4), 0.0, pytest.approx(-1.4))
    host.run(0.01)
    tripped = host.of(P.State)[-1][1]
    assert tripped.voltages == (0.0, 0.0, 0.0) and tripped.flags & P.FLAG_WATCHDOG
    errors = host.of(P.Error, since=t_last)
    assert [e.code for _, e in errors] == [P.ErrorCode.WATCHDOG]
    assert 0.1 <= errors[0][0] - t_last <= 0.1 + 2 * DT
    host.run(0.2, heartbeat=0.02)                # heartbeats alone do not restart them
    assert host.of(P.State)[-1][1].voltages == (0.0, 0.0, 0.0)
    host.send(P.SetVoltages((1.0, 0.0, 0.0)))
    host.run(0.01, heartbeat=0.02)
    assert host.of(P.State)[-1][1].voltages[0] == pytest.approx(1.0)


def test_gravity_compensation_term_removes_the_speed_ripple(old_host):
    host = old_host
    host.connect(report_period_us=500)           # 2 kHz reports: ~36 per revolution
    V = 1.0
    host.send(P.SetVoltages((V, -V, V), (S_GRAVITY, S_GRAVITY, 0.0), (0.0, 0.0, 0.0)))
    host.run(0.6, heartbeat=0.05)
    t0 = host.t
    host.run(0.2, heartbeat=0.05)
    speeds = np.array([m.speeds for t, m in host.of(P.State) if t >= t0])
    ripple, mean = np.ptp(speeds, axis=0), speeds.mean(axis=0)
    assert ripple[2] > 0.05 * mean[2]            # uncompensated: m g r sin(theta) shows
    assert ripple[0] < 1e-3 * mean[0] and ripple[1] < 1e-3 * abs(mean[1])
    assert mean[0] == pytest.approx(mean[2], rel=5e-3)


def test_pass_through_clamps_the_angle_terms_and_refuses_non_finite_ones(old_host):
    host = old_host
    motors = host.core.motors
    host.send(P.SetVoltages((2.5, 3.5, -1.0), (0.3, 0.3, 1.5), (0.4, 0.0, -2.0)))
    host.run(0.002)
    assert host.of(P.Error) == []
    np.testing.assert_allclose(motors.volts, [2.5, 3.0, -1.0], rtol=1e-6)
    np.testing.assert_allclose(motors.sin_term, [0.3, 0.0, 1.2], rtol=1e-6)
    np.testing.assert_allclose(motors.cos_term, [0.4, 0.0, -1.6], rtol=1e-6)
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0)):
        host.send(P.SetVoltages((1.0, 1.0, 1.0), bad, (0.0, 0.0, 0.0)))
    assert [e.code for _, e in host.of(P.Error)] == [P.ErrorCode.OUT_OF_RANGE] * 2
    host.run(0.002)
    np.testing.assert_allclose(motors.volts, [2.5, 3.0, -1.0], rtol=1e-6)   # ignored


def test_fault_injection_corrupts_drops_and_pads_frames():
    host = Host(BoardCore(PARAMS, corrupt_every=10, garbage_every=7, drop_every=13, seed=3))
    host.connect()
    host.run(1.0, heartbeat=0.05)
    sent = host.core.encoder.frames
    dropped = sent // 13
    corrupted = sum(1 for n in range(1, sent + 1) if n % 10 == 0 and n % 13 != 0)
    assert host.dec.crc_errors >= corrupted           # + false sync words in the garbage
    assert host.dec.discarded_bytes > 0
    assert len(host.of(P.State)) > 150
    assert len(host.received) + corrupted + dropped == sent


# -- over a real pty ---------------------------------------------------------------------

class ServedBoard:
    """A BoardEmulator served by a thread."""

    def __init__(self, link, core_class=BoardCore, **core_options):
        self.emulator = BoardEmulator(core_class(PARAMS, **core_options), link=link)
        self.path = self.emulator.open()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.emulator.serve, args=(self.stop,),
                                       daemon=True)
        self.thread.start()

    @property
    def core(self):
        return self.emulator.core

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        self.emulator.close()


def _collect(backend, until, timeout=30.0, command=None):
    """Read (and keep the link alive) until ``until(statuses)``; return statuses and states."""
    statuses, states = [], []
    end = time.monotonic() + timeout
    while not until(statuses):
        assert time.monotonic() < end, (backend.last_error, statuses[-3:])
        rc, reports = backend.read(0.005)
        assert rc is ReturnType.OK, backend.last_error
        statuses += reports.statuses
        states += reports.states
        assert backend.write(command)[0] is ReturnType.OK, backend.last_error
    return statuses, states


def eventually(predicate, timeout=10.0):
    """Poll ``predicate()`` until it holds (True) or ``timeout`` s of wall time pass (False)."""
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


def _event(kind):
    return lambda statuses: any(s.event == kind for s in statuses)


def test_serial_backend_runs_a_program_and_reconnects(tmp_path):
    link = str(tmp_path / 'board')
    board = ServedBoard(link)
    backend = SerialBackend(link, link_timeout_s=1.0, reconnect_period_s=0.1)
    try:
        assert backend.on_activate() is CallbackReturn.FAILURE   # not configured yet
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        info = backend.info
        assert info.protocol_version == 3 and info.board_loop and info.kind == 'board loop'
        assert info.watchdog_s == pytest.approx(0.5) and info.v_max == 1.5
        assert backend.on_activate() is CallbackReturn.SUCCESS, backend.last_error
        program = Program(tuple(Block((-W, 0.0, W), 10, 0.5, 100 + k) for k in range(7)), 3)
        assert backend.write(ProgramCommand(program)) == (ReturnType.OK, '')
        statuses, states = _collect(backend, _event(EV_PROGRAM_DONE))
        done = [s for s in statuses if s.event == EV_BLOCK_DONE]
        assert [s.block_id for s in done] == [100 + k for k in range(7)]  # 2 BLOCKS frames
        assert all(10.0 <= s.revolutions < 11.0 for s in done)
        assert statuses[-1].blocks_done == 7 and statuses[-1].state == ST_IDLE
        assert states and states[-1].velocities == (0.0, 0.0, 0.0)
        # board time: the stamps of the reports are the board's, monotonic
        assert np.all(np.diff([s.t for s in statuses]) >= 0.0)
        assert backend.frame_counters['rejected_frames'] == 0
        assert backend.frame_counters['programs'] == 1
        # speeds, then a stop
        assert backend.write(SpeedCommand((-W, 0.0, W)))[1] == ''
        _collect(backend, _event(EV_STATE), command=None)     # released
        assert backend.write(StopCommand()) == (ReturnType.OK, '')
        statuses, _ = _collect(backend, lambda s: any(x.state == ST_IDLE and x.event == EV_STATE
                                                      for x in s))
        board.close()                                         # the pty disappears
        deadline = time.monotonic() + 5.0
        while backend.state is not BackendState.ERROR and time.monotonic() < deadline:
            backend.read(0.01)
            backend.write(None)
        assert backend.state is BackendState.ERROR
        assert not backend.reconnect()                        # nothing there yet
        assert 'does not exist' in backend.last_error, backend.last_error
        board = ServedBoard(link)                             # a new pty, the same link
        deadline = time.monotonic() + 5.0
        while not backend.reconnect() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert backend.state is BackendState.ACTIVE, backend.last_error
        assert backend.configurations == 2
        assert backend.write(ProgramCommand(Program((Block((-W, 0.0, W), 5, 0.0, 1),), 4))) \
            == (ReturnType.OK, '')
        _collect(backend, _event(EV_PROGRAM_DONE))
    finally:
        backend.shutdown()
        board.close()
    assert not os.path.lexists(link)


class LossyBoard(BoardCore):
    """A board whose every second ACK is lost on the way to the host."""

    def _ack(self, frame):
        self.acks = getattr(self, 'acks', 0) + 1
        if self.acks % 2 == 0:
            self.encoder.encode(P.Ack(frame.type, frame.seq))    # numbered, never sent
            return
        super()._ack(frame)


def test_serial_backend_resends_frames_whose_ack_was_lost(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), core_class=LossyBoard)
    backend = SerialBackend(board.path, link_timeout_s=1.0, ack_timeout_s=0.1, ack_retries=4)
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.on_activate() is CallbackReturn.SUCCESS, backend.last_error
        for k in range(3):      # BEGIN, 3 BLOCKS, COMMIT: resent when their ACK is lost
            program = Program(tuple(Block((-W, 0.0, W), 3, 0.0, j) for j in range(12)),
                              50 + k)
            assert backend.write(ProgramCommand(program)) == (ReturnType.OK, '')
        assert backend.counters['resent'] >= 5
        assert board.core.programs_loaded == 3            # each run once (ACKed: loaded)
        assert board.core.board.status().program_id == 52
    finally:
        backend.shutdown()
        board.close()


class EventLosingBoard(BoardCore):
    """A board whose every third event report is lost the first time it is sent."""

    def _send_status(self, status):
        if status.event and not getattr(self, 'replaying', False):
            self.sent_events = getattr(self, 'sent_events', 0) + 1
            if self.sent_events % 3 == 0:
                self.encoder.encode(status)             # numbered, never sent
                return
        super()._send_status(status)

    def _on_replay(self, msg, frame):
        self.replaying = True
        try:
            super()._on_replay(msg, frame)
        finally:
            self.replaying = False


def test_event_reports_lost_on_the_way_are_replayed_in_order(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), core_class=EventLosingBoard)
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.on_activate() is CallbackReturn.SUCCESS, backend.last_error
        program = Program(tuple(Block((-W, 0.0, W), 6, 0.0, 60 + k) for k in range(3)), 6)
        assert backend.write(ProgramCommand(program)) == (ReturnType.OK, '')
        statuses, _ = _collect(backend, _event(EV_PROGRAM_DONE))
        events = [s.event for s in statuses if s.event]
        assert events == [EV_ACCEPTED] + [EV_BLOCK_STARTED, EV_STATE, EV_BLOCK_DONE] * 3 + [
            EV_PROGRAM_DONE]                            # every one, in the board's order
        assert [s.block_id for s in statuses if s.event == EV_BLOCK_DONE] == [60, 61, 62]
        counters = backend.frame_counters
        assert counters['replays_asked'] >= 3 and counters['events_recovered'] >= 3
        assert counters['events_lost'] == 0 and board.core.replayed >= 3
    finally:
        backend.shutdown()
        board.close()


def test_serial_backend_with_a_pass_through_board(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), max_version=2, v_max=3.0)
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    motors = board.core.motors
    try:
        assert backend.on_configure() is CallbackReturn.SUCCESS, backend.last_error
        assert backend.info.protocol_version == 2 and not backend.info.board_loop
        assert backend.info.kind == 'voltage pass-through' and backend.info.angle_terms
        assert backend.on_activate() is CallbackReturn.SUCCESS
        rc, reason = backend.write(SpeedCommand((-W, 0.0, W)))
        assert rc is ReturnType.OK
        assert reason.startswith('OMEGA commands need a board that runs the fast loop')
        assert 'voltage pass-through (protocol version 2)' in reason
        rc, reason = backend.write(ProgramCommand(Program((Block((-W, 0.0, W), 3),), 1)))
        assert reason.startswith('step programs need a board that runs the fast loop')
        assert backend.write(VoltageCommand((1.0, -1.0, 1.0), (S_GRAVITY,) * 3)) == \
            (ReturnType.OK, '')
        _collect(backend, lambda s: bool(motors.volts.any()))
        np.testing.assert_allclose(motors.sin_term, [S_GRAVITY] * 3, rtol=1e-6)
        assert backend.write(SpeedCommand((0.0, 0.0, 0.0))) == (ReturnType.OK, '')  # a stop
        assert eventually(lambda: not motors.volts.any() and not motors.sin_term.any())
        assert board.core.malformed == 0 and backend.counters['board_errors'] == 0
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


# -- the bridge's decisions, without ROS -------------------------------------------------------

def _cycles(core, until, timeout=20.0):
    """Run BridgeCore cycles until ``until(outputs)``; return every CycleOutput."""
    outputs = []
    end = time.monotonic() + timeout
    while not until(outputs):
        assert time.monotonic() < end, [s.message for o in outputs for s in o.statuses][-3:]
        out = core.cycle()
        outputs.append(out)
        if not out.connected:
            time.sleep(0.01)
    return outputs


def _statuses(outputs):
    return [s for o in outputs for s in o.statuses]


def test_bridge_core_runs_a_board_loop_and_reports_a_lost_link(tmp_path):
    link = str(tmp_path / 'board')
    board = ServedBoard(link)
    backend = SerialBackend(link, link_timeout_s=1.0, reconnect_period_s=0.05)
    core = BridgeCore(backend, PARAMS, board.core.config)
    try:
        outputs = _cycles(core, lambda o: any(x.connected for x in o))
        assert any('connected to board' in text for o in outputs for _, text in o.logs)
        # held to the limits before anything is sent: a refusal is a REJECTED report
        reason = core.submit_command('omega', (-3 * W, 0.0, 3 * W))
        assert reason.startswith('MotorCommand: motor D') and 'translation' in reason
        assert core.submit_program(Program((Block((W, W, W), 5),), 2)).startswith(
            'StepProgram 2: blocks[0] (id 0)')         # a rotation above omega_hop
        assert core.submit_program(Program((Block((-W, 0.0, W), 5, 0.0, 8),), 3)) == ''
        outputs = _cycles(core, lambda o: any(s.event == EV_PROGRAM_DONE
                                              for s in _statuses(o)))
        statuses = _statuses(outputs)
        assert [s.event for s in statuses if s.event == EV_REJECTED] == [EV_REJECTED] * 2
        assert [s.block_id for s in statuses if s.event == EV_BLOCK_DONE] == [8]
        joints = [j for o in outputs for j in o.joints]
        assert joints and all(j[4] for j in joints)     # sensed
        board.close()
        outputs = _cycles(core, lambda o: any(s.fault == FAULT_LINK for s in _statuses(o)))
        lost = [s for s in _statuses(outputs) if s.fault == FAULT_LINK][0]
        assert lost.state == ST_FAULT and lost.event == EV_FAULT
        assert core.submit_command('omega', (-W, 0.0, W)) == ''   # queued, then refused
        outputs = _cycles(core, lambda o: any('no link' in s.message for s in _statuses(o)))
        level, text, values = core.diagnostics()
        assert level == 'error' and values['link state'] == 'error'
        board = ServedBoard(link)
        outputs = _cycles(core, lambda o: any(x.connected for x in o))
        assert core.diagnostics()[2]['connections'] == '2'
    finally:
        backend.shutdown()
        board.close()


def test_bridge_core_ends_a_pass_through_voltage_that_is_not_renewed(tmp_path):
    board = ServedBoard(str(tmp_path / 'board'), max_version=2)
    backend = SerialBackend(board.path, link_timeout_s=1.0)
    config = board.core.config.replace(command_timeout=0.2)
    core = BridgeCore(backend, PARAMS, config)
    try:
        _cycles(core, lambda o: any(x.connected for x in o))
        assert core.submit_command('voltage', (1.2, 0.0, -1.2)) == ''
        outputs = _cycles(core, lambda o: any(s.event == EV_FAULT for s in _statuses(o)))
        assert ST_VOLTAGE in [s.state for s in _statuses(outputs)]   # while it drove
        fault = [s for s in _statuses(outputs) if s.event == EV_FAULT][0]
        assert fault.fault == FAULT_WATCHDOG and core.command_timeouts == 1
        assert eventually(lambda: not board.core.motors.volts.any())
        assert core.diagnostics()[2]['board kind'] == 'voltage pass-through'
    finally:
        backend.shutdown()
        board.close()


def test_body_twist_of_successive_poses():
    assert body_twist(None, (1.0, 0.0, 0.0, 0.0)) is None
    assert body_twist((1.0, 0.0, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)) is None   # no time
    # 1 mm in 0.1 s along the heading 0.3 rad: 10 mm/s forward, none sideways
    vx, vy, wz = body_twist((0.0, 0.0, 0.0, 0.3),
                            (0.1, 1e-3 * math.cos(0.3), 1e-3 * math.sin(0.3), 0.3))
    assert (vx, vy, wz) == (pytest.approx(0.01), pytest.approx(0.0, abs=1e-15), 0.0)
    # the heading change wraps: from +3.1 to -3.1 rad is +0.083 rad, not -6.2
    _, _, wz = body_twist((0.0, 0.0, 0.0, 3.1), (1.0, 0.0, 0.0, -3.1))
    assert wz == pytest.approx(2 * math.pi - 6.2)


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
        assert backend.on_activate() is CallbackReturn.SUCCESS, backend.last_error
        check(backend)
        backend.shutdown()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err


def test_board_emulator_command_serves_a_board_loop_and_exits_on_sigterm(tmp_path):
    link = str(tmp_path / 'board')

    def check(backend):
        assert os.path.islink(link) and os.readlink(link).startswith('/dev/pts/')
        assert backend.info.board_loop and backend.info.watchdog_s == pytest.approx(0.5)
        assert backend.write(ProgramCommand(Program((Block((-W, 0.0, W), 8),), 2)))[1] == ''
        statuses, _ = _collect(backend, _event(EV_FAULT))
        fault = [s for s in statuses if s.event == EV_FAULT][0]
        assert fault.fault == FAULT_PHASE_LOCK and 'group DF' in fault.message
    code, err = _emulator_session(link, ['--hold-motor', 'f', '--set',
                                         'board.sync_timeout=0.5'], check)
    assert code == 0, err
    assert 'Traceback' not in err and 'host connected: protocol version 3, board loop' in err
    assert 'dead driver stage: F' in err, err
    assert not os.path.lexists(link)


def test_board_emulator_command_emulates_an_older_board(tmp_path):
    link = str(tmp_path / 'board')

    def check(backend):
        assert backend.info.protocol_version == 2 and not backend.info.board_loop
    code, err = _emulator_session(link, ['--max-version', '2'], check)
    assert code == 0, err
    assert 'protocol versions 1/2\n' in err
    assert 'host connected: protocol version 2, voltage pass-through' in err, err


@pytest.mark.parametrize('args, option', [
    (['--hold-motor', 'X'], '--hold-motor'), (['--max-version', '4'], '--max-version'),
    (['--watchdog-ms', '-5'], '--watchdog-ms'), (['--set', 'board.rate_hz'], '--set'),
    (['--set', 'board.no_such=1'], 'unknown board setting'),
])
def test_board_emulator_command_refuses_bad_options(args, option):
    result = subprocess.run([os.path.join(BIN, 'vibrobot'), 'board-emulator', *args],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert option in result.stderr and 'Traceback' not in result.stderr
