"""
System test: driver -> hardware bridge -> board emulator, as separate processes over DDS + pty.

The processes are the console scripts a user runs (``vibrobot-driver``,
``vibrobot-hardware-bridge``, ``vibrobot board-emulator --link``, and the
simulator for the graph comparison) on this module's ROS_DOMAIN_ID with
localhost discovery.  The emulator runs the board firmware on its own clock
and creates a stable symlink to its pty; the bridge's ``port`` names the
symlink, so a restarted emulator (a new ``/dev/pts/N``) is found again.
Motion is judged by board time, revolution counts and angles, never by how
long the wall clock took.  Checks:

- a step program through the driver's ``load_program`` runs its blocks back
  to back to PROGRAM_DONE on ``board/status``, with the revolution counts and
  the final phase of the reference motor that the simulated board (the same
  firmware on the physics core) predicts: each block's angle stop lands
  within a small fraction of a revolution of the simulator's, and the
  joint_states angles end at the predicted phase;
- an OMEGA command through the driver is held on joint_states to +-1 %;
- the bridge exposes the simulator's topic graph (relative names; the
  simulator here in a namespace): simulator-only ``leg_forces`` / ``/clock``,
  bridge-only the pose sensor's topic;
- the external pose sensor's PoseStamped is republished as ``odom`` and
  ``/tf``, an Odometry sensor passed on;
- the emulator killed: FAULT_LINK with state FAULT on ``board/status``; a new
  emulator behind the same link, injecting corrupt frames and garbage: the
  board's own reports again, counted rejections, and a program runs;
- a dead driver stage (``--hold-motor F``): the program's block is aborted
  with FAULT_PHASE_LOCK on ``board/status``;
- a board without angle sensing is a pass-through: OMEGA refused with the
  reason on ``board/status``, a VOLTAGE command estimated by Eq. 11;
- the bridge killed during an OMEGA motion: the board's own watchdog stops
  the motors; SIGINT: the bridge stops and disables the board and exits 0;
- invalid parameters exit 2; the console scripts and the launch file.
"""

import ast
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray  # noqa: I100 -- ROS messages after rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from system_client import SENSOR_LISTEN_QOS, stamp_s, stop_process, SystemClient
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import BoardStatus, MotorCommand
from vibrobot_interfaces.srv import LoadProgram

from vibrobot_ros.board import Block, BoardSimulation, Program
from vibrobot_ros.board.config import load_board_config
from vibrobot_ros.board.status import (
    EV_ACCEPTED, EV_BLOCK_DONE, EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED, FAULT_PHASE_LOCK,
    FAULT_WATCHDOG, ST_FAULT, ST_RUN,
)
from vibrobot_ros.hardware.bridge import FAULT_LINK
from vibrobot_ros.nodes.board_messages import program_to_msg
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.nodes.hardware_bridge import STATUS_QOS
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import steady_state_speed

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
LAUNCH = os.path.join(ROOT, 'launch', 'bringup.launch.py')
RPM = 2.0 * math.pi / 60.0
TWO_PI = 2.0 * math.pi
PARAMS = load_params(CONFIG)
BOARD = load_board_config(CONFIG)
TIMEOUT = 40.0           # s: process start-up on a loaded 2-core machine, discovery
W = 9800.0 * RPM         # a translation below omega_tip
WR = 9300.0 * RPM        # a rotation below omega_hop
DIAG_NAME = 'hardware_bridge: motor board'
# under load a Python process may stall for a while: generous link timings for the test
BRIDGE_ARGS = ['-p', 'link_timeout_s:=1.0', '-p', 'reconnect_period_s:=0.2',
               '-p', 'ack_timeout_s:=1.0']


def program_three(program_id):
    """Return a translation, a rotation, a translation: 50 revolutions in three blocks."""
    return Program((Block((-W, 0.0, W), 20, 0.0, 1), Block((WR, WR, WR), 15, 1.0, 2),
                    Block((0.0, -W, W), 15, 2.5, 3)), program_id)


class Client(SystemClient):
    """Sends motor_command, programs and poses; records board/status, joint_states, odom..."""

    def __init__(self):
        super().__init__('hardware_system_test_client')
        node = self.node
        self.pub = node.create_publisher(MotorCommand, 'motor_command', DEFAULT_QOS)
        self.pose_pub = node.create_publisher(PoseStamped, 'pose_sensor/pose', DEFAULT_QOS)
        self.load = node.create_client(LoadProgram, 'load_program')
        self.statuses, self.joints, self.diag, self.tf, self.odom_msgs = [], [], [], [], []
        node.create_subscription(BoardStatus, 'board/status', self.statuses.append,
                                 STATUS_QOS)
        node.create_subscription(JointState, 'joint_states', self._joints, SENSOR_LISTEN_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, DEFAULT_QOS)
        node.create_subscription(TFMessage, '/tf', self.tf.append, DEFAULT_QOS)
        node.create_subscription(Odometry, 'odom', self.odom_msgs.append, DEFAULT_QOS)

    def _joints(self, msg):
        self.joints.append((stamp_s(msg.header.stamp), *msg.position, *msg.velocity))

    def _diag(self, msg):
        for status in msg.status:
            if status.name == DIAG_NAME:
                self.diag.append((status.level, status.message,
                                  {kv.key: kv.value for kv in status.values}))

    def send_command(self):
        mode, values = self.command
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        self.pub.publish(msg)

    def events(self, since=0):
        return [s for s in self.statuses[since:] if s.event != 0]

    def wait(self, seconds):
        """Spin (re-sending the command) for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, seconds + 1.0)

    def load_program(self, program):
        """Call the driver's load_program; return the response."""
        assert self.load.wait_for_service(timeout_sec=TIMEOUT)
        future = self.load.call_async(LoadProgram.Request(program=program_to_msg(program)))
        assert self.spin_until(future.done, TIMEOUT)
        return future.result()

    def run_program(self, program, end=(EV_PROGRAM_DONE,)):
        """Load ``program``; return its event reports up to one of ``end`` (or a fault)."""
        n = len(self.statuses)
        response = self.load_program(program)
        assert response.accepted, response.message

        def ended():
            return any(s.event in end + (EV_FAULT,) and s.program_id == program.program_id
                       for s in self.events(n))
        assert self.spin_until(ended, TIMEOUT), [(s.event, s.message) for s in self.events(n)]
        events = [s for s in self.events(n) if s.program_id == program.program_id]
        assert events[0].event == EV_ACCEPTED, events[0]
        return events

    def mean_speeds(self, t0, t1):
        """Speeds from the unwrapped angles between the stamps t0 and t1 (None if too few)."""
        rows = np.array([r for r in self.joints if t0 <= r[0] <= t1])
        if len(rows) < 2 or rows[-1, 0] - rows[0, 0] < 0.5 * (t1 - t0):
            return None
        return (rows[-1, 1:4] - rows[0, 1:4]) / (rows[-1, 0] - rows[0, 0])

    def wait_diag(self, predicate, timeout=TIMEOUT):
        """Spin until a bridge status satisfies ``predicate(level, message, values)``."""
        start = len(self.diag)
        ok = self.spin_until(lambda: any(predicate(*d) for d in self.diag[start:]), timeout)
        return ok, (self.diag[-1] if self.diag else None)


class Rig:
    """The processes of this module and their logs."""

    def __init__(self, ros_env, log_dir):
        self.env = ros_env()
        self.log_dir = log_dir
        self.link = str(log_dir / 'board')
        self.procs = {}         # name -> newest process of that name
        self.started = []       # every process, for the teardown
        self.logs = {}
        self.client = None

    def start(self, name, argv, stdout=None):
        log = open(self.log_dir / f'{name}.log', 'a')
        self.logs[name] = log
        proc = subprocess.Popen(argv, env=self.env, stdout=stdout or log,
                                stderr=log if stdout else subprocess.STDOUT, text=True)
        self.procs[name] = proc
        self.started.append(proc)
        return proc

    def log(self, name):
        return (self.log_dir / f'{name}.log').read_text()

    def start_emulator(self, *options):
        proc = self.start('emulator', [os.path.join(BIN, 'vibrobot'), 'board-emulator',
                                       '--config', CONFIG, '--link', self.link, *options],
                          stdout=subprocess.PIPE)
        first = proc.stdout.readline().strip()
        assert first == self.link, f'first line {first!r}; log:\n{self.log("emulator")}'
        return proc

    def restart_emulator(self, *options):
        """Start a new emulator behind the link; return once the bridge has a session with it."""
        stop_process(self.procs['emulator'])
        connections = self.connections()
        self.start_emulator(*options)
        client = self.client
        ok, last = client.wait_diag(lambda level, msg, v: v['link state'] == 'active'
                                    and int(v['connections']) > connections)
        assert ok, (last, self.log('bridge')[-3000:])

    def connections(self):
        return int(self.client.diag[-1][2]['connections']) if self.client.diag else 0

    def start_bridge(self, *params):
        return self.start('bridge', [os.path.join(BIN, 'vibrobot-hardware-bridge'),
                                     '--ros-args', '--params-file', CONFIG,
                                     '-p', f'port:={self.link}', *BRIDGE_ARGS, *params])

    def stop_all(self):
        for proc in self.started:
            stop_process(proc, timeout=10.0)
        for log in self.logs.values():
            log.close()


@pytest.fixture(scope='module')
def rig(ros_env, tmp_path_factory):
    """Emulator + bridge + driver processes and the test client."""
    rig = Rig(ros_env, tmp_path_factory.mktemp('hardware'))
    rig.start_emulator()
    rig.start_bridge()
    rig.start('driver', [os.path.join(BIN, 'vibrobot-driver'), '--ros-args',
                         '--params-file', CONFIG])
    client = rig.client = Client()
    try:
        ok = client.spin_until(lambda: client.pub.get_subscription_count() > 0
                               and len(client.joints) > 20 and len(client.statuses) > 5
                               and client.diag, TIMEOUT)
        assert ok, (f'no discovery; bridge log:\n{rig.log("bridge")}\nemulator log:\n'
                    f'{rig.log("emulator")}')
        assert client.load.wait_for_service(timeout_sec=TIMEOUT)
        yield rig
    finally:
        client.close()
        rig.stop_all()


@pytest.fixture(scope='module')
def predicted():
    """Return the simulated board's event reports and final motor angles of program_three."""
    bs = BoardSimulation(PARAMS, BOARD)
    reports = bs.run_program(program_three(1))
    return [r for r in reports if r.event_name != 'periodic'], bs.sim.motor_angles


def _ids(events, kind):
    return [s for s in events if s.event == kind]


def test_a_program_through_load_program_runs_to_program_done(rig, predicted):
    client = rig.client
    expected, final_angles = predicted
    events = client.run_program(program_three(41))
    done = _ids(events, EV_BLOCK_DONE)
    assert events[-1].event == EV_PROGRAM_DONE, [(s.event, s.message) for s in events]
    assert [s.block_id for s in done] == [1, 2, 3] and [s.blocks_done for s in done] == [1, 2, 3]
    assert events[-1].blocks_done == events[-1].blocks_total == 3
    assert [s.event for s in events] == [r.event for r in expected]
    # every block's angle stop landed where the simulated board's did: the count at rest
    # (cut at N + stop phase, then the same coast) to a small fraction of a revolution
    np.testing.assert_allclose([s.revolutions for s in done],
                               [r.revolutions for r in _ids(expected, EV_BLOCK_DONE)],
                               atol=0.01)
    # stamps are board time: the board ran ~the simulated board's time (starting phases
    # differ: the synchronous starts take a little more or less)
    span = events[-1].header.stamp.sec + 1e-9 * events[-1].header.stamp.nanosec - (
        events[0].header.stamp.sec + 1e-9 * events[0].header.stamp.nanosec)
    assert span == pytest.approx(expected[-1].t - expected[0].t, abs=0.3)
    # the reference motor of the last block (E, clockwise) ends at the predicted phase
    assert client.spin_until(lambda: client.joints[-1][4:7] == (0.0, 0.0, 0.0), TIMEOUT)
    final = np.array(client.joints[-1][1:4])                        # at rest
    phase = np.remainder(-final[1], TWO_PI)
    want = np.remainder(-final_angles[1], TWO_PI)
    assert abs(math.remainder(phase - want, TWO_PI)) < 0.1, (phase, want)


def test_omega_command_is_held_through_driver_bridge_and_board(rig):
    client = rig.client
    w = 10000.0 * RPM
    target = np.array([-w, 0.0, w])
    for _ in range(3):              # a watchdog fault (a stalled process) is a retry
        n = len(client.statuses)
        client.joints.clear()
        client.command = (MotorCommand.OMEGA, target)

        def measured():
            # 1.5 s of reports, then the mean over the last 0.5 s of them (board time)
            if not client.joints or client.joints[-1][0] - client.joints[0][0] < 1.5:
                return None
            t1 = client.joints[-1][0]
            return client.mean_speeds(t1 - 0.5, t1)
        assert client.spin_until(lambda: measured() is not None, TIMEOUT)
        speeds = measured()
        faults = [s for s in client.events(n) if s.event == EV_FAULT]
        if not faults:
            break
        assert faults[0].fault == FAULT_WATCHDOG, faults[0]
    client.command = (MotorCommand.VOLTAGE, (0.0, 0.0, 0.0))
    client.wait(0.3)
    client.command = None
    assert not faults, faults
    np.testing.assert_allclose(speeds, target, rtol=0.01, atol=1.0)
    level, _, values = client.diag[-1]
    assert values['speed_source'] == 'sensed' and values['board kind'] == 'board loop'
    assert values['protocol_version'] == '3'


def test_simulator_and_bridge_expose_the_same_motor_and_pose_graph(rig):
    client = rig.client
    sim = rig.start('simulator', [os.path.join(BIN, 'vibrobot-simulator'), '--ros-args',
                                  '-r', '__ns:=/sim', '--params-file', CONFIG,
                                  '-p', 'publish_clock:=true', '-p', 'real_time_factor:=1.0'])
    node = client.node

    def graph(name, namespace, kind):
        try:
            getter = (node.get_publisher_names_and_types_by_node if kind == 'pub'
                      else node.get_subscriber_names_and_types_by_node)
            return {topic.replace('/sim/', '/', 1) if namespace == '/sim' else topic:
                    tuple(types) for topic, types in getter(name, namespace)}
        except Exception:  # noqa: BLE001 -- the node is not discovered yet
            return {}
    try:
        # every publisher of either node discovered, not just the first few
        assert client.spin_until(
            lambda: {'/leg_forces', '/leg_forces/markers', '/clock', '/odom', '/tf',
                     '/board/status', '/robot_description', '/joint_states'}
            <= set(graph('simulator', '/sim', 'pub'))
            and '/board/program' in graph('simulator', '/sim', 'sub')
            and {'/robot_description', '/odom', '/board/status'}
            <= set(graph('hardware_bridge', '/', 'pub')), TIMEOUT), \
            rig.log('simulator')
        sim_pub, sim_sub = graph('simulator', '/sim', 'pub'), graph('simulator', '/sim', 'sub')
        hw_pub, hw_sub = graph('hardware_bridge', '/', 'pub'), graph('hardware_bridge', '/',
                                                                     'sub')
    finally:
        rc = stop_process(sim)
    assert rc == 0, rig.log('simulator')[-3000:]
    # physics the hardware cannot measure, and its markers
    simulator_only = {'/leg_forces', '/leg_forces/markers', '/clock'}
    bridge_only = {'/pose_sensor/pose'}               # the external pose sensor (input)
    assert simulator_only <= set(sim_pub)
    assert {k: v for k, v in sim_pub.items() if k not in simulator_only} == hw_pub
    assert {k: v for k, v in hw_sub.items() if k not in bridge_only} == sim_sub
    assert hw_sub['/board/motor_command'] == ('vibrobot_interfaces/msg/MotorCommand',)
    assert hw_sub['/board/program'] == ('vibrobot_interfaces/msg/StepProgram',)
    assert hw_sub['/pose_sensor/pose'] == ('geometry_msgs/msg/PoseStamped',)
    assert hw_pub['/board/status'] == ('vibrobot_interfaces/msg/BoardStatus',)
    assert hw_pub['/odom'] == ('nav_msgs/msg/Odometry',)
    assert hw_pub['/joint_states'] == ('sensor_msgs/msg/JointState',)
    assert hw_pub['/tf'] == ('tf2_msgs/msg/TFMessage',)
    assert hw_pub['/robot_description'] == ('std_msgs/msg/String',)


def test_pose_sensor_is_republished_as_odom_and_tf(rig):
    client = rig.client
    n_odom, n_tf = len(client.odom_msgs), len(client.tf)
    psi = 0.3
    for k in range(5):
        msg = PoseStamped()
        msg.header.frame_id = 'interferometer'
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100, k * 100_000_000   # 10 Hz
        msg.pose.position.x = 0.01 + 1e-4 * k * math.cos(psi)
        msg.pose.position.y = 0.02 + 1e-4 * k * math.sin(psi)
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(psi / 2), math.cos(psi / 2)
        client.pose_pub.publish(msg)
        client.spin_until(lambda: len(client.odom_msgs) > n_odom + k, 10.0)
    # (other /tf publishers may still be in the queue: the simulator of the graph test)
    ours = lambda: [m for m in client.tf[n_tf:]  # noqa: E731
                    if m.transforms[0].header.stamp.sec == 100]
    assert client.spin_until(lambda: len(client.odom_msgs) >= n_odom + 5
                             and len(ours()) >= 5, TIMEOUT)
    odom = client.odom_msgs[-1]
    assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
    assert odom.header.stamp.sec == 100
    assert odom.pose.pose.position.x == pytest.approx(0.01 + 4e-4 * math.cos(psi))
    # moving 1e-4 m per 0.1 s along its heading: 1 mm/s forward in base_link
    assert odom.twist.twist.linear.x == pytest.approx(1e-3, rel=1e-6)
    assert odom.twist.twist.linear.y == pytest.approx(0.0, abs=1e-9)
    tf = ours()[-1]
    assert tf.transforms[0].child_frame_id == 'base_link'
    assert tf.transforms[0].transform.translation.x == pytest.approx(odom.pose.pose.position.x)


def test_emulator_killed_is_fault_link_then_the_bridge_recovers(rig):
    client = rig.client
    n = len(client.statuses)
    emulator = rig.procs['emulator']
    emulator.kill()                               # the board vanishes: a cable pulled
    emulator.wait(timeout=10)
    assert client.spin_until(lambda: any(s.fault == FAULT_LINK for s in client.statuses[n:]),
                             TIMEOUT), rig.log('bridge')[-3000:]
    lost = [s for s in client.statuses[n:] if s.fault == FAULT_LINK]
    assert lost[0].state == ST_FAULT and lost[0].event == EV_FAULT
    assert 'lost' in lost[0].message and 'reconnecting' in lost[0].message
    ok, last = client.wait_diag(lambda level, msg, v: v['link state'] == 'error')
    assert ok, last
    # while down: repeated, and a program is refused on board/status
    m = len(client.statuses)
    assert client.load_program(program_three(42)).accepted     # the driver forwards it
    assert client.spin_until(lambda: any(s.event == EV_REJECTED and 'no link' in s.message
                                         for s in client.statuses[m:]), TIMEOUT)
    assert client.spin_until(lambda: len([s for s in client.statuses[m:]
                                          if s.fault == FAULT_LINK]) >= 2, TIMEOUT)
    assert rig.procs['bridge'].poll() is None
    # a new board on a new pty behind the same link, corrupting frames on the way
    m = len(client.statuses)
    rig.start_emulator('--corrupt-every', '25', '--garbage-every', '40', '--drop-every', '60')
    assert client.spin_until(lambda: any(s.fault != FAULT_LINK for s in client.statuses[m:]),
                             TIMEOUT), (rig.log('bridge')[-3000:], rig.log('emulator')[-2000:])
    before = client.diag[-1][2]
    events = client.run_program(Program((Block((-W, 0.0, W), 30, 0.0, 7),), 43))
    assert events[-1].event == EV_PROGRAM_DONE and events[-1].blocks_done == 1
    ok, last = client.wait_diag(lambda level, msg, v: int(v['crc_errors'])
                                > int(before['crc_errors']))
    assert ok, last
    after = last[2]
    assert int(after['connections']) >= 2 and after['link state'] == 'active'
    assert int(after['discarded_bytes']) > 0 and int(after['sequence_gaps']) > 0
    assert 'connected to board' in rig.log('bridge')
    assert 'link to the motor board' in rig.log('bridge')


def test_a_dead_driver_stage_aborts_the_block_with_a_phase_lock_fault(rig):
    client = rig.client
    rig.restart_emulator('--hold-motor', 'F', '--set', 'board.sync_timeout=0.5')
    try:
        events = client.run_program(Program((Block((-W, 0.0, W), 30, 0.0, 5),
                                             Block((-W, 0.0, W), 30, 0.0, 6)), 44))
        fault = events[-1]
        assert fault.event == EV_FAULT and fault.fault == FAULT_PHASE_LOCK, fault
        assert fault.state == ST_FAULT and fault.block_id == 5 and fault.blocks_done == 0
        assert fault.message.startswith('phase lock: group DF not in step after 0.50 s')
        assert fault.message.endswith('block aborted, motors stopped')   # the whole text
        assert 'fault: phase lock' in rig.log('emulator')
    finally:
        rig.restart_emulator()


def test_a_board_without_angle_sensing_is_a_voltage_pass_through(rig):
    client = rig.client
    rig.restart_emulator('--no-speed-sensing')
    try:
        ok, last = client.wait_diag(lambda level, msg, v: v['board kind']
                                    == 'voltage pass-through')
        assert ok, last
        assert last[2]['speed_source'] == 'estimated'
        n = len(client.statuses)
        client.command = (MotorCommand.OMEGA, (-W, 0.0, W))
        assert client.spin_until(lambda: any(s.event == EV_REJECTED
                                             for s in client.statuses[n:]), TIMEOUT)
        refused = [s for s in client.statuses[n:] if s.event == EV_REJECTED][0]
        assert 'OMEGA commands need a board that runs the fast loop' in refused.message
        assert 'no angle sensing' in refused.message
        # a voltage goes through; joint_states carry the Eq. 11 estimate of its speed
        expected = steady_state_speed(PARAMS.motor, 1.2)
        for _ in range(3):          # cut for a stalled process (a WATCHDOG report): retry
            m = len(client.statuses)
            client.command = (MotorCommand.VOLTAGE, (1.2, 0.0, -1.2))
            client.joints.clear()

            def measured():
                if not client.joints or client.joints[-1][0] - client.joints[0][0] < 1.0:
                    return None
                t1 = client.joints[-1][0]
                return client.mean_speeds(t1 - 0.3, t1)
            assert client.spin_until(lambda: measured() is not None, TIMEOUT)
            speeds = measured()
            faults = [s for s in client.events(m) if s.event == EV_FAULT]
            if not faults:
                break
            assert faults[0].fault == FAULT_WATCHDOG, faults[0]
        assert not faults, [(s.event, s.state, s.message) for s in client.events(m)]
        np.testing.assert_allclose(speeds, [expected, 0.0, -expected], rtol=0.01, atol=1.0)
    finally:
        client.command = None
        rig.restart_emulator()


def test_the_boards_watchdog_stops_the_motors_when_the_bridge_dies(rig):
    client = rig.client
    client.command = (MotorCommand.OMEGA, (-W, 0.0, W))
    assert client.spin_until(lambda: any(s.state == ST_RUN for s in client.statuses[-5:]),
                             TIMEOUT)
    rig.procs['bridge'].kill()                          # no stop on the way out: a crash
    rig.procs['bridge'].wait(timeout=10)
    client.command = None
    assert client.spin_until(lambda: 'fault: watchdog: no host message for 0.5 s'
                             in rig.log('emulator'), TIMEOUT), rig.log('emulator')[-2000:]
    rig.start_bridge()
    ok, last = client.wait_diag(lambda level, msg, v: v['link state'] == 'active')
    assert ok, rig.log('bridge')[-3000:]


def test_sigint_stops_and_disables_the_board(rig):
    client = rig.client
    assert client.spin_until(lambda: rig.procs['bridge'].poll() is None and client.diag
                             and client.diag[-1][2]['link state'] == 'active', TIMEOUT)
    bridge = rig.procs['bridge']
    bridge.send_signal(2)                               # SIGINT
    rc = bridge.wait(timeout=15)
    log = rig.log('bridge')
    assert rc == 0, log[-3000:]
    assert 'Traceback' not in log and 'board stopped and disabled, port closed' in log
    assert rig.procs['emulator'].poll() is None
    assert rig.log('emulator').rstrip().endswith('motors disabled (0 V)'), \
        rig.log('emulator')[-2000:]


def test_odometry_from_the_pose_sensor_is_passed_on(rig):
    client = rig.client
    bridge = rig.start('bridge_odom', [
        os.path.join(BIN, 'vibrobot-hardware-bridge'), '--ros-args', '-r', '__node:=bridge_odom',
        '-p', f'port:={rig.log_dir / "no-board"}', '-p', 'pose_type:=Odometry',
        '-p', 'pose_topic:=mocap/odom', '-p', 'publish_tf:=false'])
    pub = client.node.create_publisher(Odometry, 'mocap/odom', DEFAULT_QOS)
    assert client.spin_until(lambda: pub.get_subscription_count() > 0, TIMEOUT), \
        rig.log('bridge_odom')
    sent = Odometry()
    sent.header.frame_id, sent.child_frame_id = 'mocap', 'robot'
    sent.header.stamp.sec = 7
    sent.pose.pose.position.x, sent.pose.pose.orientation.w = 0.123, 1.0
    sent.twist.twist.linear.x, sent.twist.twist.angular.z = 4e-3, -0.5
    n = len(client.odom_msgs)

    def arrived():
        pub.publish(sent)
        return any(m.pose.pose.position.x == 0.123 for m in client.odom_msgs[n:])
    assert client.spin_until(arrived, TIMEOUT)
    odom = [m for m in client.odom_msgs[n:] if m.pose.pose.position.x == 0.123][0]
    assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
    assert odom.header.stamp.sec == 7
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (4e-3, -0.5)
    # no board on its port: it keeps running, FAULT_LINK on its status
    assert bridge.poll() is None
    assert stop_process(bridge) == 0
    assert 'cannot connect to the motor board' in rig.log('bridge_odom')


def test_console_scripts_are_installed_for_ros2_run():
    venv = os.path.dirname(BIN)
    for name in ('hardware_bridge', 'vibrobot-hardware-bridge'):
        exe = os.path.join(venv, 'lib', 'vibrobot_ros', name)
        assert os.access(exe, os.X_OK), f'{exe} missing: run scripts/setup.sh'
        with open(exe) as f:
            assert 'vibrobot_ros.nodes.hardware_bridge' in f.read()


def test_bridge_refuses_invalid_parameters(ros_env):
    exe = os.path.join(BIN, 'vibrobot-hardware-bridge')
    for bad, word in (('speed_source:=guess', 'speed_source'),
                      ('heartbeat_period_s:=0.5', 'heartbeat_period_s'),
                      ('board.sync_timeout:=-1.0', 'sync_timeout')):
        result = subprocess.run([exe, '--ros-args', '-p', bad], env=ros_env(),
                                capture_output=True, text=True, timeout=60)
        out = result.stdout + result.stderr
        assert result.returncode == 2, out
        assert word in out and 'Traceback' not in out, out


def _console_scripts():
    tree = ast.parse(open(os.path.join(ROOT, 'setup.py')).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'console_scripts' for t in node.targets):
            return {ast.literal_eval(e).split('=')[0].strip() for e in node.value.elts}
    raise AssertionError('no console_scripts in setup.py')


def test_launch_file_compiles_and_names_installed_executables():
    source = open(LAUNCH).read()
    tree = ast.parse(source)
    compile(source, LAUNCH, 'exec')
    executables = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                   for kw in n.keywords
                   if kw.arg == 'executable' and isinstance(kw.value, ast.Constant)}
    assert 'hardware_bridge' in executables
    missing = executables - _console_scripts()
    assert not missing, f'launch file names executables not in setup.py: {missing}'
