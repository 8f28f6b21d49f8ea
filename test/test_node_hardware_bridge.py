"""
In-process tests of the hardware bridge node (vibrobot_ros.nodes.hardware_bridge).

The node runs in its own rclpy context on this module's ROS_DOMAIN_ID with its
real serial backend, on a board emulator served by a thread on a pty (the
board firmware on its own clock); messages go straight to the callbacks as
serialized bytes, as the executor would deliver them, and ``board/status``
and ``joint_states`` are read by a second node of the same context.  Checked:
a StepProgram runs to PROGRAM_DONE on ``board/status`` (board-time stamps,
the block ids and counts), joint_states follow the STATE reports; bytes that
do not decode, bad fields and speeds above the limits are refused as a
REJECTED report naming the field and the node runs on; a board of protocol
version 2 takes VOLTAGE commands, refuses OMEGA and programs with the reason
and gets 0 V when a voltage command is not renewed; a lost pty is FAULT_LINK
(state FAULT) on ``board/status`` and a new one on the same link is found
again; the board's settings are the ``board.<name>`` parameters.
"""

import math
import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from sensor_msgs.msg import JointState  # noqa: I100 -- ROS messages after rclpy
from system_client import SENSOR_LISTEN_QOS
from vibrobot_interfaces.msg import BoardStatus, MotorCommand

from vibrobot_ros.board import Block, Program
from vibrobot_ros.board.status import (
    EV_ACCEPTED, EV_BLOCK_DONE, EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED, FAULT_WATCHDOG,
    ST_FAULT, ST_IDLE, ST_VOLTAGE,
)
from vibrobot_ros.hardware.bridge import FAULT_LINK
from vibrobot_ros.hardware.emulator import BoardCore, BoardEmulator
from vibrobot_ros.nodes.board_messages import program_to_msg
from vibrobot_ros.nodes.hardware_bridge import HardwareBridgeNode, STATUS_QOS
from vibrobot_ros.params import load_params

PARAMS = load_params()
RPM = 2.0 * math.pi / 60.0
W = 9800.0 * RPM
WR = 9300.0 * RPM      # a rotation below omega_hop
TIMEOUT = 20.0      # s, wall


class ServedBoard:
    """A BoardEmulator served by a thread on a pty behind ``link``."""

    def __init__(self, link, **options):
        self.core = BoardCore(PARAMS, **options)
        self.emulator = BoardEmulator(self.core, link=link)
        self.emulator.open()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.emulator.serve, args=(self.stop,),
                                       daemon=True)
        self.thread.start()

    def close(self):
        self.stop.set()
        self.thread.join(timeout=5)
        self.emulator.close()


class Rig:
    """The bridge node on an emulated board, and a listener node in the same context."""

    def __init__(self, domain_id, link, **overrides):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        values = {'port': link, 'reconnect_period_s': 0.1, 'link_timeout_s': 1.0}
        values.update(overrides)
        self.node = HardwareBridgeNode(
            context=self.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        self.listener = rclpy.create_node('listener', context=self.context)
        self.statuses, self.joints = [], []
        self.listener.create_subscription(BoardStatus, 'board/status', self.statuses.append,
                                          STATUS_QOS)
        self.listener.create_subscription(JointState, 'joint_states', self.joints.append,
                                          SENSOR_LISTEN_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.listener)

    def spin_until(self, predicate, timeout=TIMEOUT, every=None, action=None):
        """Spin the listener until ``predicate()``; call ``action()`` ``every`` s meanwhile."""
        end = time.monotonic() + timeout
        last = -math.inf
        while not predicate():
            assert time.monotonic() < end, f'timed out; last statuses: {self.events()[-4:]}'
            if action is not None and time.monotonic() - last >= every:
                action()
                last = time.monotonic()
            self.executor.spin_once(timeout_sec=0.01)

    def events(self, since=0):
        return [(s.event, s.state, s.fault, s.message) for s in self.statuses[since:]
                if s.event != 0]

    def connected(self):
        return self.node.core.backend.state.value == 'active' and len(self.joints) > 5

    def command(self, mode, values, sin_term=(0.0, 0.0, 0.0)):
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        msg.sin_term = [float(v) for v in sin_term]
        self.node.motor_command_callback(serialize_message(msg))

    def program(self, program, append=False):
        self.node.program_callback(serialize_message(program_to_msg(program, append)))

    def close(self):
        self.executor.shutdown()
        self.listener.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def rigs(ros_domain_id, tmp_path):
    made = []

    def make(board_options=None, **overrides):
        link = str(tmp_path / f'board{len(made)}')
        board = ServedBoard(link, **(board_options or {}))
        rig = Rig(ros_domain_id, link, **overrides)
        rig.board = board
        made.append(rig)
        rig.spin_until(rig.connected)
        return rig
    yield make
    for rig in made:
        rig.close()
        rig.board.close()


def test_a_program_runs_to_program_done_on_board_status(rigs):
    rig = rigs()
    assert rig.node.get_parameter('board.rate_hz').value == 1000.0   # the board's settings
    n = len(rig.statuses)
    program = Program((Block((-W, 0.0, W), 12, 0.5, 31), Block((WR, WR, WR), 8, 0.0, 32)), 6)
    rig.program(program)
    rig.spin_until(lambda: any(e[0] == EV_PROGRAM_DONE for e in rig.events(n)))
    got = [s for s in rig.statuses[n:] if s.event != 0]
    assert got[0].event == EV_ACCEPTED and got[0].program_id == 6
    done = [s for s in got if s.event == EV_BLOCK_DONE]
    assert [s.block_id for s in done] == [31, 32] and [s.blocks_done for s in done] == [1, 2]
    assert 12 <= done[0].revolutions < 13 and 8 <= done[1].revolutions < 9
    assert got[-1].state == ST_IDLE and got[-1].blocks_total == 2
    stamps = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in rig.statuses[n:]]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] > 0.5   # board time
    joint = rig.joints[-1]
    assert joint.name == ['motor_d', 'motor_e', 'motor_f'] and len(joint.position) == 3
    rig.spin_until(lambda: list(rig.joints[-1].velocity) == [0.0, 0.0, 0.0], timeout=5.0)


def test_bad_messages_are_refused_on_board_status_and_the_node_runs_on(rigs):
    rig = rigs()
    n = len(rig.statuses)
    rig.node.motor_command_callback(b'\x00\x01\x00\x00\x07')          # does not decode
    rig.command(7, (0.0, 0.0, 0.0))                                   # no such mode
    rig.command(MotorCommand.OMEGA, (W, 0.0, -W), sin_term=(0.1, 0.0, 0.0))
    rig.command(MotorCommand.OMEGA, (-3 * W, 0.0, 3 * W))              # above omega_tip
    rig.command(MotorCommand.VOLTAGE, (5.0, 0.0, 0.0))                # above 1.5 V
    rig.node.program_callback(b'\x00\x01\x00\x00\x05\x00')
    rig.program(Program((Block((-3 * W, 0.0, 3 * W), 5, 0.0, 9),), 3))
    rig.spin_until(lambda: len(rig.events(n)) >= 7)
    refused = rig.events(n)
    assert all(e[0] == EV_REJECTED for e in refused), refused
    texts = [e[3] for e in refused]
    assert 'do not decode' in texts[0]
    assert "field 'mode' = 7" in texts[1]
    assert "field 'sin_term' must be 0 in OMEGA mode" in texts[2]
    assert 'translation' in texts[3] and 'limit' in texts[3]
    assert 'V' in texts[4] and '1.5' in texts[4]
    assert 'StepProgram' in texts[5] and 'do not decode' in texts[5]
    assert 'blocks[0] (id 9)' in texts[6]
    assert all(t.startswith('hardware bridge refused') for t in texts[2:5])
    # the node runs on: a good command goes through
    rig.command(MotorCommand.OMEGA, (-W, 0.0, W))
    rig.spin_until(lambda: rig.board.core.board.state in ('sync', 'run'), every=0.1,
                   action=lambda: rig.command(MotorCommand.OMEGA, (-W, 0.0, W)))
    assert rig.node.core.refused == 7


def test_a_version_2_board_is_a_voltage_pass_through(rigs):
    rig = rigs({'max_version': 2})
    n = len(rig.statuses)
    assert rig.node.core.backend.info.kind == 'voltage pass-through'
    rig.command(MotorCommand.OMEGA, (-W, 0.0, W))
    rig.program(Program((Block((-W, 0.0, W), 5, 0.0, 1),), 2))
    rig.spin_until(lambda: sum(e[0] == EV_REJECTED for e in rig.events(n)) >= 2)
    refused = [e[3] for e in rig.events(n) if e[0] == EV_REJECTED]
    assert 'OMEGA commands need a board that runs the fast loop' in refused[0]
    assert 'step programs need a board that runs the fast loop' in refused[1]
    assert 'no control loop runs on the host' in refused[0]
    motors = rig.board.core.motors
    # a voltage goes through, and its status says VOLTAGE
    rig.command(MotorCommand.VOLTAGE, (1.2, 0.0, -1.2))
    rig.spin_until(lambda: any(s.state == ST_VOLTAGE for s in rig.statuses[n:]))
    assert motors.volts[0] == pytest.approx(1.2)
    # not renewed within board.command_timeout (0.5 s): 0 V, a WATCHDOG fault
    rig.spin_until(lambda: any(e[0] == EV_FAULT for e in rig.events(n)), timeout=5.0)
    fault = [s for s in rig.statuses[n:] if s.event == EV_FAULT][0]
    assert fault.state == ST_FAULT and fault.fault == FAULT_WATCHDOG
    rig.spin_until(lambda: not motors.volts.any(), timeout=5.0)     # the board got 0 V
    assert rig.node.core.command_timeouts == 1


def test_a_lost_link_is_fault_link_and_a_new_board_is_found_again(rigs):
    rig = rigs()
    link = rig.board.emulator.link
    n = len(rig.statuses)
    rig.board.close()
    rig.spin_until(lambda: any(s.fault == FAULT_LINK for s in rig.statuses[n:]))
    lost = [s for s in rig.statuses[n:] if s.fault == FAULT_LINK][0]
    assert lost.state == ST_FAULT and lost.event == EV_FAULT and 'lost' in lost.message
    # while down: repeated, and commands are refused
    rig.command(MotorCommand.OMEGA, (-W, 0.0, W))
    rig.spin_until(lambda: any('no link' in s.message for s in rig.statuses[n:]))
    m = len(rig.statuses)
    rig.board = ServedBoard(link)
    rig.spin_until(lambda: any(s.fault != FAULT_LINK for s in rig.statuses[m:]))
    assert rig.node.core.backend.configurations == 2
    rig.program(Program((Block((-W, 0.0, W), 6, 0.0, 1),), 8))
    rig.spin_until(lambda: any(e[0] == EV_PROGRAM_DONE for e in rig.events(m)))
