"""
System test: driver -> hardware bridge -> board emulator, as separate processes over DDS + pty.

The processes are the console scripts a user runs (``vibrobot-driver``,
``vibrobot-hardware-bridge``, ``vibrobot board-emulator --link``, and the
simulator for the graph comparison) on this module's ROS_DOMAIN_ID with
localhost discovery.  The emulator creates a stable symlink to its pty; the
bridge's ``port`` names the symlink, so a restarted emulator (a new
``/dev/pts/N``) is found again.  Checks (issue 6):

- an OMEGA command through the driver is tracked on /joint_states to +-1 %
  (speeds sensed by the board, as /diagnostics says);
- the external pose sensor's PoseStamped is republished as /odom and /tf;
- the emulator killed: the bridge reports the error state with 0 V
  commanded; a new emulator on the same link, injecting corrupted frames,
  wrong checksums and garbage: the bridge reconnects, rejects and counts
  them, and tracks the command again;
- without speed sensing the bridge publishes the Eq. 11 estimate and says so;
- a VOLTAGE MotorCommand with the gravity-compensating ``sin_term`` published
  straight on /motors/voltage_command reaches the board (protocol version 2):
  the speed ripple within a revolution vanishes on /joint_states, sensed and
  estimated, the torque is Eq. 10's at the applied V(theta), and /diagnostics
  says the terms are applied; a board emulating version 1 gets the plain
  voltages, and the bridge says once in its log and on /diagnostics that the
  terms are not supported;
- an angle stop on such commands (repeated every few ms, as the driver repeats
  them), sensed angles and estimated ones: the bridge refuses bad stop fields
  by name, drives every motor at 0 V after the stop angle, all at once and
  within a revolution of it (the reports the bridge takes; how few of them is
  a timing figure), and the motors brake, coast down and stay at rest while
  the same stop repeats (/diagnostics says reached); a command without the
  stop spins them up again;
- the simulator and the bridge publish and subscribe the same topics with the
  same types on the motor/pose side (simulator-only: /leg_forces, /clock;
  bridge-only: the pose sensor's topic it subscribes);
- SIGINT: the bridge sends 0 V, disables the board and exits 0; SIGKILL: the
  board's own watchdog stops the motors;
- launch/bringup.launch.py is valid Python and names only installed executables.
"""

import ast
import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: I100 -- ROS after rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from system_client import stamp_s, stop_process, SystemClient
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import MotorCommand

from vibrobot_ros.hardware import protocol as P
from vibrobot_ros.nodes import hardware_bridge, simulator
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
LAUNCH = os.path.join(ROOT, 'launch', 'bringup.launch.py')
RPM = 2.0 * math.pi / 60.0
PARAMS = load_params(CONFIG)
TIMEOUT = 40.0           # s: process start-up on a loaded 2-core machine, discovery
W = 10218.0 * RPM        # the paper's translation speed (Sec. 7.2)
DIAG_NAME = 'hardware_bridge: motor board'
# under load a Python process may stall for a while: generous link timings for the test
BRIDGE_ARGS = ['-p', 'link_timeout_s:=1.0', '-p', 'board_watchdog_s:=0.5',
               '-p', 'reconnect_period_s:=0.2']


class Client(SystemClient):
    """
    Sends /motor_command and a pose; records /joint_states, /diagnostics, /odom, /tf.

    With ``direct`` set, ``command`` = (values, sin_term, cos_term) goes straight to the
    bridge on /motors/voltage_command (mode VOLTAGE), in place of the driver, with the
    angle stop ``stop`` = (sense, motor, angle) unless that is None.
    """

    def __init__(self):
        super().__init__('hardware_system_test_client')
        self.pub = self.node.create_publisher(MotorCommand, '/motor_command', DEFAULT_QOS)
        self.voltage_pub = self.node.create_publisher(
            MotorCommand, hardware_bridge.TOPIC_COMMAND, DEFAULT_QOS)
        self.direct = False
        self.stop = None
        self.pose_pub = self.node.create_publisher(PoseStamped, '/pose_sensor/pose',
                                                   DEFAULT_QOS)
        self.joints, self.diag, self.tf = [], [], []
        self.node.create_subscription(JointState, '/joint_states', self._joints, DEFAULT_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, DEFAULT_QOS)
        self.node.create_subscription(TFMessage, '/tf', self.tf.append, DEFAULT_QOS)
        self.odom_msgs = []
        self.node.create_subscription(Odometry, '/odom', self.odom_msgs.append, DEFAULT_QOS)

    def _joints(self, msg):
        self.joints.append((time.monotonic(), stamp_s(msg.header.stamp), *msg.position,
                            *msg.velocity, *msg.effort))

    def _diag(self, msg):
        for status in msg.status:
            if status.name == DIAG_NAME:
                self.diag.append((status.level, status.message,
                                  {kv.key: kv.value for kv in status.values}))

    def send_command(self):
        if self.direct:
            values, sin_term, cos_term = self.command
            msg = MotorCommand(mode=MotorCommand.VOLTAGE)
            msg.value = [float(v) for v in values]
            msg.sin_term = [float(v) for v in sin_term]
            msg.cos_term = [float(v) for v in cos_term]
            if self.stop is not None:
                sense, motor, angle = self.stop
                msg.stop_sense, msg.stop_motor, msg.stop_angle = int(sense), int(motor), \
                    float(angle)
            self.voltage_pub.publish(msg)
            return
        mode, values = self.command
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        self.pub.publish(msg)

    def wait(self, seconds):
        """Spin (re-sending the command) for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, seconds + 1.0)

    def mean_speeds(self, t0, t1):
        """Speeds from the unwrapped angles between the stamps t0 and t1 (None if too few)."""
        rows = np.array([r[1:] for r in self.joints if t0 <= r[1] <= t1])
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
                                       '--link', self.link, *options],
                          stdout=subprocess.PIPE)
        first = proc.stdout.readline().strip()
        assert first == self.link, f'first line {first!r}; log:\n{self.log("emulator")}'
        return proc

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
    client = Client()
    rig.client = client
    try:
        ok = client.spin_until(lambda: client.pub.get_subscription_count() > 0
                               and len(client.joints) > 50 and client.diag, TIMEOUT)
        assert ok, (f'no discovery; bridge log:\n{rig.log("bridge")}\nemulator log:\n'
                    f'{rig.log("emulator")}')
        yield rig
    finally:
        client.close()
        rig.stop_all()


# (process, log text) that show a watchdog or a link timeout fired
STALL_SIGNS = (('bridge', 'no valid command'), ('bridge', 'link failed'),
               ('driver', 'no valid command'), ('emulator', 'watchdog:'))
# joint states come every 2 ms; a longer pause is the driver's feedback_timeout_s: it then
# runs on feed-forward alone (OMEGA only; the stamps are the board's, so the measured
# speeds are not distorted by a pause)
MAX_STALL_GAP_S = 0.1


def _stalls(rig, since_counts, rows, feedback):
    """Return the signs that some process of the chain stalled during a window."""
    signs = [f'{name}: {sign!r}' for name, sign in STALL_SIGNS
             if rig.log(name).count(sign) > since_counts[name, sign]]
    if feedback and len(rows) > 1 and np.max(np.diff(rows[:, 0])) > MAX_STALL_GAP_S:
        signs.append(f'a {np.max(np.diff(rows[:, 0])):.3f} s gap in /joint_states')
    return signs


def _track(rig, target=(-W, 0.0, W), window=1.0, mode=MotorCommand.OMEGA, attempts=5):
    """
    Command ``target`` through the driver; return the mean speeds over ``window`` once settled.

    Settled: the mean over the last 0.3 s (joint-state stamps) is within 1 % of the
    target (OMEGA), or the driven motors turn at a steady speed (VOLTAGE).  The speeds
    returned come from the ``window`` after that, fresh data.  An
    attempt (settling and window) during which a process of the chain visibly stalled
    (this 2-core machine is shared: a watchdog or a link timeout fired, or /joint_states
    paused longer than the driver's feedback timeout) is made again, up to ``attempts``
    times; a window without such a sign counts, whatever it shows.
    """
    client = rig.client
    client.joints.clear()          # samples from now on only
    client.command = (mode, target)
    goal = np.array([w if mode == MotorCommand.OMEGA else 0.0 for w in target])

    def settled():
        if not client.joints or client.joints[-1][1] - client.joints[0][1] < 0.5:
            return False
        t1 = client.joints[-1][1]
        speeds = client.mean_speeds(t1 - 0.3, t1)
        return speeds is not None and np.all(np.abs(speeds - goal) <= 0.01 * np.abs(goal) + 1.0)

    def steady():
        # voltage mode: the driven motors turn, and their mean speed over the last 0.3 s
        # stays within 0.5 % of the 0.3 s before (the motors' time constant is ~40 ms)
        if not client.joints or client.joints[-1][1] - client.joints[0][1] < 0.8:
            return False
        t1 = client.joints[-1][1]
        before = client.mean_speeds(t1 - 0.6, t1 - 0.3)
        last = client.mean_speeds(t1 - 0.3, t1)
        if before is None or last is None:
            return False
        driven = np.array(target) != 0.0
        return bool(np.all(np.abs(last[driven]) > 1.0) and
                    np.all(np.abs(last - before) <= 0.005 * np.abs(last) + 1.0))
    stalls = []
    for _ in range(attempts):
        counts = {(name, sign): rig.log(name).count(sign) for name, sign in STALL_SIGNS}
        if mode == MotorCommand.OMEGA:
            if not client.spin_until(settled, TIMEOUT / 2):
                signs = _stalls(rig, counts, np.zeros((0, 4)), feedback=False)
                assert signs, f'never settled: {client.joints[-1:]}'
                stalls.append((None, signs))
                continue
        elif not client.spin_until(steady, TIMEOUT / 2):
            signs = _stalls(rig, counts, np.zeros((0, 4)), feedback=False)
            assert signs, f'never steady: {client.joints[-1:]}'
            stalls.append((None, signs))
            continue
        t0 = client.joints[-1][1]
        assert client.spin_until(lambda: client.joints[-1][1] >= t0 + window, TIMEOUT)
        rows = np.array([r[1:] for r in client.joints if t0 <= r[1] <= t0 + window])
        speeds = client.mean_speeds(t0, t0 + window)
        signs = _stalls(rig, counts, rows, feedback=mode == MotorCommand.OMEGA)
        if not signs:
            return speeds
        stalls.append((speeds, signs))
    pytest.fail(f'every window had a stalled process: {stalls}')


def test_omega_command_is_tracked_through_bridge_and_board(rig):
    client = rig.client
    speeds = _track(rig)
    assert speeds[0] == pytest.approx(-W, rel=0.01)
    assert speeds[1] == 0.0
    assert speeds[2] == pytest.approx(W, rel=0.01)
    level, _, values = client.diag[-1]
    assert level == DiagnosticStatus.OK and values['state'] == 'active', client.diag[-1]
    assert values['speed_source'] == 'sensed'
    assert values['rejected_frames'] == '0' and int(values['reports']) > 100
    # the voltages the board applies are what Eq. 11 needs for that speed (+- the PI's work)
    applied = [float(v) for v in values['applied voltages [V]'].split(',')]
    assert abs(steady_state_speed(PARAMS.motor, applied[2]) - W) < 0.03 * W


def test_pose_sensor_is_republished_as_odom_and_tf(rig):
    client = rig.client
    n_odom, n_tf = len(client.odom_msgs), len(client.tf)
    psi = 0.3
    for k in range(5):
        msg = PoseStamped()
        msg.header.frame_id = 'interferometer'
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100, k * 100_000_000   # 10 Hz
        msg.pose.position.x, msg.pose.position.y = 0.01 + 1e-4 * k * math.cos(psi), \
            0.02 + 1e-4 * k * math.sin(psi)
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(psi / 2), math.cos(psi / 2)
        client.pose_pub.publish(msg)
        client.wait(0.05)
    assert client.spin_until(lambda: len(client.odom_msgs) >= n_odom + 5, 10.0)
    odom = client.odom_msgs[-1]
    assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
    assert odom.pose.pose.position.x == pytest.approx(0.01 + 4e-4 * math.cos(psi))
    assert odom.pose.pose.orientation.z == pytest.approx(math.sin(psi / 2))
    # moving 1e-4 m per 0.1 s along its heading: 1 mm/s forward in base_link
    assert odom.twist.twist.linear.x == pytest.approx(1e-3, rel=1e-6)
    assert odom.twist.twist.linear.y == pytest.approx(0.0, abs=1e-9)
    assert len(client.tf) >= n_tf + 5
    (tf,) = client.tf[-1].transforms
    assert (tf.header.frame_id, tf.child_frame_id) == ('odom', 'base_link')
    assert tf.transform.translation.y == pytest.approx(odom.pose.pose.position.y)


def test_emulator_killed_error_state_then_reconnect_with_corrupted_frames(rig):
    client = rig.client
    client.command = (MotorCommand.OMEGA, (-W, 0.0, W))
    client.wait(0.5)
    emulator = rig.procs['emulator']
    emulator.kill()                               # the board vanishes: a cable pulled
    emulator.wait(timeout=10)
    ok, last = client.wait_diag(lambda level, msg, v: v['state'] == 'error')
    assert ok, (last, rig.log('bridge')[-3000:])
    level, message, values = last
    assert level == DiagnosticStatus.ERROR and 'motors 0 V' in message
    assert values['commanded voltages [V]'] == '0.0000, 0.0000, 0.0000'
    assert values['speed_source'] == 'none'
    client.wait(1.0)                              # still down: retrying, still in error
    assert client.diag[-1][2]['state'] == 'error'
    assert rig.procs['bridge'].poll() is None

    # a new board on a new pty behind the same link, corrupting frames on the way
    rig.start_emulator('--corrupt-every', '25', '--garbage-every', '40', '--drop-every', '60')
    ok, last = client.wait_diag(lambda level, msg, v: v['state'] == 'active')
    assert ok, (last, rig.procs['bridge'].poll(), rig.log('bridge')[-3000:],
                rig.log('emulator')[-2000:])
    assert int(last[2]['connections']) == 2
    before = client.diag[-1][2]
    speeds = _track(rig)
    assert speeds[0] == pytest.approx(-W, rel=0.01)
    assert speeds[2] == pytest.approx(W, rel=0.01)
    after = client.diag[-1][2]
    # One frame in 25 corrupted: the count grows with the frames exchanged while tracking
    # (fewer on a loaded machine), so only a clear increase is required.
    assert int(after['crc_errors']) > int(before['crc_errors']) + 5, after
    assert int(after['rejected_frames']) >= int(after['crc_errors'])
    assert int(after['discarded_bytes']) > 0
    assert int(after['sequence_gaps']) > 0
    assert after['state'] == 'active'
    assert 'connected to board' in rig.log('bridge')
    assert 'motor board link failed' in rig.log('bridge')


def test_simulator_and_bridge_expose_the_same_motor_and_pose_graph(rig):
    client = rig.client
    sim = rig.start('simulator', [os.path.join(BIN, 'vibrobot-simulator'), '--ros-args',
                                  '--params-file', CONFIG, '-p', 'publish_clock:=true',
                                  '-p', 'real_time_factor:=1.0'])
    node = client.node

    def graph(name, kind):
        try:
            getter = (node.get_publisher_names_and_types_by_node if kind == 'pub'
                      else node.get_subscriber_names_and_types_by_node)
            return {topic: tuple(types) for topic, types in getter(name, '/')}
        except Exception:  # noqa: BLE001 -- the node is not discovered yet
            return {}
    try:
        assert client.spin_until(lambda: {'/leg_forces', '/clock', '/odom', '/tf'}
                                 <= set(graph('simulator', 'pub'))
                                 and '/motors/voltage_command' in graph('simulator', 'sub'),
                                 TIMEOUT), rig.log('simulator')
        sim_pub, sim_sub = graph('simulator', 'pub'), graph('simulator', 'sub')
        hw_pub, hw_sub = graph('hardware_bridge', 'pub'), graph('hardware_bridge', 'sub')
    finally:
        rc = stop_process(sim)
    assert rc == 0, rig.log('simulator')[-3000:]
    simulator_only = {'/leg_forces', '/clock'}        # physics the hardware cannot measure
    bridge_only = {'/pose_sensor/pose'}               # the external pose sensor (input)
    assert simulator_only <= set(sim_pub)
    assert {k: v for k, v in sim_pub.items() if k not in simulator_only} == hw_pub
    assert {k: v for k, v in hw_sub.items() if k not in bridge_only} == sim_sub
    for topic in ('/odom', '/tf', '/joint_states', '/diagnostics'):
        assert topic in hw_pub, topic
    assert hw_sub['/motors/voltage_command'] == ('vibrobot_interfaces/msg/MotorCommand',)
    assert hw_sub['/pose_sensor/pose'] == ('geometry_msgs/msg/PoseStamped',)
    assert hw_pub['/odom'] == ('nav_msgs/msg/Odometry',)
    assert hw_pub['/tf'] == ('tf2_msgs/msg/TFMessage',)


def test_sigint_sends_zero_volts_and_disables_the_board(rig):
    _track(rig, window=0.2)
    bridge = rig.procs['bridge']
    bridge.send_signal(signal.SIGINT)
    rc = bridge.wait(timeout=15)
    log = rig.log('bridge')
    assert rc == 0, log[-3000:]
    assert 'Traceback' not in log and 'motors 0 V, board deactivated, port closed' in log
    # the emulator logged the last frames it received: 0 V via ENABLE 0
    assert rig.procs['emulator'].poll() is None
    emulator_log = rig.log('emulator')
    assert emulator_log.rstrip().endswith('motors disabled (0 V)'), emulator_log[-2000:]


def test_board_watchdog_stops_the_motors_when_the_bridge_dies(rig):
    client = rig.client
    bridge = rig.start_bridge()
    ok, last = client.wait_diag(lambda level, msg, v: v['state'] == 'active')
    assert ok, rig.log('bridge')[-3000:]
    speeds = _track(rig, window=0.3)
    assert abs(speeds[2]) > 0.9 * W
    bridge.kill()                                 # no 0 V on the way out: a crash
    bridge.wait(timeout=10)
    # open the port as the board's next host would, without a HELLO: the board keeps
    # streaming STATE reports, which show the watchdog at work
    import serial
    port = serial.Serial(rig.link, timeout=0)
    decoder = P.FrameDecoder()
    reports = []
    try:
        port.reset_input_buffer()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            for frame in decoder.feed(port.read(4096)):
                msg = P.decode_message(frame)
                if isinstance(msg, P.State):
                    reports.append(msg)
            if reports and reports[-1].speeds == (0.0, 0.0, 0.0):
                break
            time.sleep(0.01)
    finally:
        port.close()
    assert reports, rig.log('emulator')[-2000:]
    last = reports[-1]
    assert last.flags & P.FLAG_WATCHDOG
    assert last.voltages == (0.0, 0.0, 0.0)
    assert last.speeds == (0.0, 0.0, 0.0)          # coasted down and stopped
    assert re.search(r'watchdog: no frame from the host for 500 ms: motors 0 V',
                     rig.log('emulator')), rig.log('emulator')[-2000:]


def test_without_speed_sensing_the_bridge_publishes_the_eq11_estimate(rig):
    client = rig.client
    stop_process(rig.procs['emulator'])
    stop_process(rig.procs['bridge'])
    rig.start_emulator('--no-speed-sensing')
    rig.start_bridge()
    ok, last = client.wait_diag(lambda level, msg, v: v['state'] == 'active')
    assert ok, rig.log('bridge')[-3000:]
    V = 1.2
    speeds = _track(rig, (V, 0.0, -V), window=0.4, mode=MotorCommand.VOLTAGE)
    level, message, values = client.diag[-1]
    assert values['speed_source'] == 'estimated', values
    assert 'senses no speeds' in values['speed_source_reason']
    expected = steady_state_speed(PARAMS.motor, V)
    assert speeds[0] == pytest.approx(expected, rel=0.01)
    assert speeds[2] == pytest.approx(-expected, rel=0.01)


# -- angle-locked voltage terms (protocol version 2) -------------------------------------------

S_GRAVITY = gravity_compensation_voltage(PARAMS)      # 0.127 V
V_RIPPLE = 1.0      # V: ~350 rad/s, 9 reports per revolution, the largest ripple (~9 %)
# D and E (the other sense) compensated, F the plain voltage for comparison
ANGLE_COMMAND = ((V_RIPPLE, -V_RIPPLE, V_RIPPLE), (S_GRAVITY, S_GRAVITY, 0.0), (0.0, 0.0, 0.0))
PARAMS_REPORT_S = 0.002     # the bridge's default report_period_s


def _direct_window(rig, command, settle=1.0, window=0.6, attempts=4):
    """
    Send ``command`` straight to the bridge; return /joint_states rows of a steady window.

    Rows: stamp, positions (3), velocities (3), efforts (3).  The window is the last
    ``window`` s of reports sampled ``settle`` s (25 time constants) or more after the
    command started (older reports, e.g. a stopped bridge's still in the queue, are not
    used); a window during which a process visibly stalled (a watchdog or link timeout
    fired) is measured again.
    """
    client = rig.client
    client.direct, client.command = True, command
    stalls = []
    for _ in range(attempts):
        counts = {(name, sign): rig.log(name).count(sign) for name, sign in STALL_SIGNS}
        start = client.node.get_clock().now().nanoseconds * 1e-9 + settle
        client.joints.clear()
        assert client.spin_until(lambda: client.joints and client.joints[-1][1]
                                 >= start + window, TIMEOUT), rig.log('bridge')[-3000:]
        t1 = client.joints[-1][1]
        rows = np.array([r[1:] for r in client.joints if start <= r[1] and t1 - window <= r[1]])
        signs = _stalls(rig, counts, rows, feedback=False)
        if not signs:
            assert len(rows) > 0.5 * window / PARAMS_REPORT_S, len(rows)
            return rows
        stalls.append(signs)
    pytest.fail(f'every window had a stalled process: {stalls}')


def _check_eq10_effort(rows, sin_term):
    """Check that the published torque is Eq. 10's k_T (V + S sin(theta) - k_T omega) / R."""
    m = PARAMS.motor
    theta, omega, effort = rows[:, 1:4], rows[:, 4:7], rows[:, 7:10]
    volts = np.array(ANGLE_COMMAND[0])
    expected = m.k_T * (volts + np.array(sin_term) * np.sin(theta) - m.k_T * omega) / m.R
    np.testing.assert_allclose(effort, expected, rtol=0, atol=2e-3 * np.max(np.abs(expected)))


def _start_direct(rig, *emulator_options, bridge_params=(), **expect):
    """
    Stop the driver (the test commands the bridge itself); start a board and a bridge.

    Waits for the new bridge's status: active, with the /diagnostics values ``expect``.
    """
    client = rig.client
    for name in ('driver', 'bridge', 'emulator'):
        if name in rig.procs:
            stop_process(rig.procs[name])
    client.direct, client.command, client.stop = False, None, None
    client.wait(0.3)               # what the stopped bridge still had on the way
    rig.start_emulator(*emulator_options)
    rig.start_bridge(*bridge_params)
    ok, last = client.wait_diag(lambda level, msg, v: v['state'] == 'active' and all(
        v.get(key) == value for key, value in expect.items()))
    assert ok, (client.diag[-1:], rig.log('bridge')[-3000:])
    return last


def test_angle_terms_reach_the_board_and_cancel_the_speed_ripple(rig):
    client = rig.client
    _start_direct(rig, protocol_version='2', speed_source='sensed')
    rows = _direct_window(rig, ANGLE_COMMAND)
    ok, (level, message, values) = client.wait_diag(
        lambda level, msg, v: v['angle terms'] == 'applied'
        and v['commanded sin_term [V]'] == f'{S_GRAVITY:.4f}, {S_GRAVITY:.4f}, 0.0000')
    assert ok, (client.diag[-1], rig.log('bridge')[-3000:])
    assert values['protocol_version'] == '2' and values['speed_source'] == 'sensed'
    assert values['angle_terms_dropped'] == '0' and values['rejected commands'] == '0'
    omega = rows[:, 4:7]
    ripple, mean = np.ptp(omega, axis=0), omega.mean(axis=0)
    expected = steady_state_speed(PARAMS.motor, V_RIPPLE)
    assert mean[2] == pytest.approx(expected, rel=0.01)
    assert ripple[2] > 0.05 * mean[2]          # F: gravity's m g r sin(theta) shows
    assert ripple[0] < 0.1 * ripple[2], (ripple, mean)      # D, E: it is cancelled
    assert ripple[1] < 0.1 * ripple[2], (ripple, mean)
    assert mean[0] == pytest.approx(mean[2], rel=0.01)
    assert mean[1] == pytest.approx(-mean[2], rel=0.01)
    _check_eq10_effort(rows, ANGLE_COMMAND[1])     # the board's current, k_T i
    assert 'angle-locked voltage terms applied' in rig.log('bridge')

    # the bridge's own Eq. 11 model gets the terms it sent: the estimate is smooth too,
    # and its torque is Eq. 10 at the applied V(theta)
    _start_direct(rig, bridge_params=('-p', 'speed_source:=model'), speed_source='estimated')
    rows = _direct_window(rig, ANGLE_COMMAND)
    assert client.diag[-1][2]['speed_source'] == 'estimated', client.diag[-1]
    omega = rows[:, 4:7]
    ripple, mean = np.ptp(omega, axis=0), omega.mean(axis=0)
    assert ripple[2] > 0.05 * mean[2]
    assert ripple[0] < 0.1 * ripple[2] and ripple[1] < 0.1 * ripple[2], (ripple, mean)
    assert mean[0] == pytest.approx(expected, rel=0.01)
    _check_eq10_effort(rows, ANGLE_COMMAND[1])

    # a bad term is rejected naming its field; the node keeps its last command
    bad = MotorCommand(mode=MotorCommand.VOLTAGE)
    bad.value = list(ANGLE_COMMAND[0])
    bad.sin_term = [S_GRAVITY, math.nan, 0.0]
    client.direct, client.command = True, ANGLE_COMMAND
    client.voltage_pub.publish(bad)
    ok, (level, message, values) = client.wait_diag(
        lambda level, msg, v: int(v['rejected commands']) >= 1)
    assert ok, rig.log('bridge')[-3000:]
    assert "'sin_term[1]'" in values['last rejection'], values
    assert values['state'] == 'active' and values['angle terms'] == 'applied'
    assert "rejected MotorCommand on /motors/voltage_command: field 'sin_term[1]'" \
        in rig.log('bridge')
    assert rig.procs['bridge'].poll() is None


def test_a_version_1_board_gets_the_plain_voltages(rig):
    client = rig.client
    _start_direct(rig, '--max-version', '1', protocol_version='1')
    rows = _direct_window(rig, ANGLE_COMMAND)
    ok, (level, message, values) = client.wait_diag(
        lambda level, msg, v: v['state'] == 'active' and int(v['angle_terms_dropped']) > 0)
    assert ok, (client.diag[-1], rig.log('bridge')[-3000:])
    assert level == DiagnosticStatus.OK, (level, message)
    assert values['protocol_version'] == '1'
    assert values['angle terms'] == 'not supported by the board (protocol v1)'
    assert values['applied voltages [V]'] == '1.0000, -1.0000, 1.0000'
    omega = rows[:, 4:7]
    ripple, mean = np.ptp(omega, axis=0), omega.mean(axis=0)
    expected = steady_state_speed(PARAMS.motor, V_RIPPLE)
    # the plain voltages drive all three: the same speeds, the same gravity ripple
    assert mean == pytest.approx([expected, -expected, expected], rel=0.01)
    assert ripple[0] == pytest.approx(ripple[2], rel=0.25), ripple
    assert ripple[1] == pytest.approx(ripple[2], rel=0.25), ripple
    _check_eq10_effort(rows, (0.0, 0.0, 0.0))
    log = rig.log('bridge')
    # one warning line for this connection (the log holds the module's earlier bridges)
    connection = log[log.rindex('connected to board'):]
    assert connection.count('angle-locked voltage terms (sin_term, cos_term)') == 1, connection
    assert 'dropped: not supported by the board (protocol v1)' in connection
    emulator_log = rig.log('emulator')
    assert 'host connected: protocol version 1' in emulator_log
    assert 'rejected' not in emulator_log[emulator_log.rindex('host connected'):]


# -- angle stop (the bridge applies it: the protocol carries no stop) --------------------------

V_STOP = 1.0        # V: ~350 rad/s, 0.7 rad (0.11 revolution) per 2 ms report
# all three gravity-compensated (steady speeds), E in the other sense
STOP_COMMAND = ((V_STOP, -V_STOP, V_STOP), (S_GRAVITY,) * 3, (0.0, 0.0, 0.0))
STOP_MOTOR, STOP_SENSE = 1, MotorCommand.STOP_CW      # E, which turns clockwise
# ~0.36 s at the speed: the first command with the stop arrives long before the motor
# gets there, even on a loaded machine
STOP_AHEAD = 2.0 * math.pi * 20.0
COMMAND_REPEAT_S = 0.003        # the driver repeats its output every 2 ms
STILL_RAD_S = 0.5               # a motor at rest (stuck in its Coulomb friction: 0 exactly)
STOP_ATTEMPTS = 6       # a run with a stalled process is measured again


def _rows(client, start, stop=None):
    """/joint_states rows ``start:stop``: stamp, positions (3), speeds (3), efforts (3)."""
    return np.array([r[1:] for r in client.joints[start:stop]])


def _wait_rows(client, start, accept, duration, timeout=TIMEOUT):
    """
    Spin until ``accept(row)`` held for every row of the last ``duration`` s of stamps.

    Only rows from index ``start`` on count (each checked once).  Returns the index of
    the first row of that run, or None after ``timeout``.
    """
    run = {'next': start, 'first': None}

    def done():
        rows = client.joints
        while run['next'] < len(rows):
            if not accept(rows[run['next']][1:]):
                run['first'] = None
            elif run['first'] is None:
                run['first'] = run['next']
            run['next'] += 1
        first = run['first']
        return first is not None and rows[-1][1] - rows[first][1] >= duration
    return run['first'] if client.spin_until(done, timeout) else None


def _running_at(expected):
    """Return ``accept(row)``: every motor within 3 % of its ``expected`` speed."""
    return lambda row: bool(np.all(np.abs(np.asarray(row[4:7]) - expected)
                                   <= 0.03 * np.abs(expected)))


def _still(row):
    return bool(np.all(np.abs(np.asarray(row[4:7])) <= STILL_RAD_S))


def _stop_run(rig, expected):
    """
    From the motors running on STOP_COMMAND, set a stop STOP_AHEAD on; wait for them at rest.

    Unless a process of the chain visibly stalled (a watchdog or a timeout may then have
    cut the drive), checks what holds however late a process is: the motors run until
    the board gets 0 V, which every motor gets at the same report (the first report with
    braking current), never before motor E passed the stop angle; from there they slow
    down monotonically to rest.  Returns ``(on_time, stop, rest, details)``: on_time when
    the last report at full drive is the first past the stop angle (0 V within one report
    period of motion; the reports around it received; then the motors come to rest
    within a revolution of the stop angle), the stop angle, the index of the first row at
    rest, and what was measured.
    """
    client = rig.client
    client.stop = None
    running = _running_at(expected)
    assert _wait_rows(client, len(client.joints), running, 0.3) is not None, \
        (client.joints[-1:], rig.log('bridge')[-3000:])
    counts = {(name, sign): rig.log(name).count(sign) for name, sign in STALL_SIGNS}
    start = len(client.joints)
    # ahead of where E is now (the newest report taken may be a little old)
    _, stamp, *positions = client.joints[-1][:5]
    now = client.node.get_clock().now().nanoseconds * 1e-9
    stop = (positions[STOP_MOTOR] + expected[STOP_MOTOR] * max(now - stamp, 0.0)
            + STOP_SENSE * STOP_AHEAD)
    client.stop = (STOP_SENSE, STOP_MOTOR, stop)
    rest = _wait_rows(client, start, _still, 0.3)
    assert rest is not None, (client.joints[-1:], rig.log('bridge')[-3000:])
    rows = _rows(client, start, rest + 1)
    stalls = _stalls(rig, counts, rows, feedback=False)
    if stalls:
        return False, stop, rest, {'stalls': stalls}
    senses = np.sign(STOP_COMMAND[0])
    braking = senses * rows[:, 7:10] < 0.0       # 0 V applied: the back-EMF current
    assert np.all(braking.any(axis=0)), rows[-5:]
    first = braking.argmax(axis=0)
    assert first[0] == first[1] == first[2] > 0, first      # every motor at once
    f = int(first[0])
    past = STOP_SENSE * (rows[:, 1 + STOP_MOTOR] - stop)   # >= 0: the stop angle reached
    assert past[f] > 0.0, (past[f - 3:f + 2], stop)          # never before the angle
    assert np.all(np.abs(rows[:f, 4:7]) > 0.5 * np.abs(expected)), rows[:f][-3:]   # driven
    speeds = np.abs(rows[f - 1:, 4:7])      # (an estimate shows the 0 V one report later)
    assert np.all(np.diff(speeds[1:], axis=0) <= 1e-6), speeds   # braking down to rest
    period = float(np.median(np.diff(rows[:, 0])))
    gaps = np.diff(rows[max(f - 2, 0):f + 1, 0])
    received = f >= 2 and bool(np.all(gaps < 1.5 * period))
    if received:                    # the reports around the 0 V: none before the angle
        assert past[f - 1] >= 0.0, (past[f - 3:f + 2], stop)
    # Within a revolution of motion past the angle: the bridge applies the stop at the
    # reports it takes (one per 2 ms, 0.7 rad here), and on a loaded machine its loop
    # is now and then a few reports late; how late is a benchmark figure, not a test.
    on_time = bool(past[f - 1] < 2.0 * math.pi)
    if received and past[f - 2] < 0.0 and np.all(np.diff(rows[f - 2:, 0]) < 1.5 * period):
        # coasted to rest just past the angle (~1.5 rad; an estimate drives on at the
        # reported voltage up to the next report the bridge takes, hence every report)
        assert 0.0 < past[-1] < 2.0 * math.pi, past[-1]
    details = {'past the stop at the last full drive [rad]': float(past[f - 1]),
               'motion per report [rad]': float(abs(speeds[0, STOP_MOTOR]) * period),
               'reports received': received, 'at rest past the stop [rad]': float(past[-1])}
    return on_time, stop, rest, details


@pytest.mark.parametrize('speed_source', ['sensed', 'model'])
def test_angle_stop_holds_the_motors_at_0v_until_released(rig, speed_source):
    # The bridge applies MotorCommand's angle stop at each STATE report, to the angles it
    # publishes (sensed by the board, or the Eq. 11 estimate): 0 V on every motor at a
    # report past the angle, for as long as the commands carry that stop.
    client = rig.client
    if speed_source == 'sensed':
        _start_direct(rig, protocol_version='2', speed_source='sensed')
    else:
        _start_direct(rig, bridge_params=('-p', 'speed_source:=model'),
                      speed_source='estimated')
    expected = np.sign(STOP_COMMAND[0]) * steady_state_speed(PARAMS.motor, V_STOP)
    running = _running_at(expected)

    def repeat():
        if client.command is not None:
            client.send_command()
    timer = client.node.create_timer(COMMAND_REPEAT_S, repeat)
    try:
        client.direct, client.command, client.stop = True, STOP_COMMAND, None
        assert _wait_rows(client, len(client.joints), running, 0.3) is not None, \
            (client.joints[-1:], rig.log('bridge')[-3000:])

        # a stop far ahead is armed, and the motors run on; bad stops are refused by
        # field name, and the stop in force stays
        far = client.joints[-1][2 + STOP_MOTOR] + STOP_SENSE * 1e6
        client.stop = (STOP_SENSE, STOP_MOTOR, far)
        target = f'motor E at {far:.4f} rad (clockwise)'
        ok, (level, message, values) = client.wait_diag(
            lambda level, msg, v: v['angle stop'] == 'armed'
            and v['angle stop target'] == target)
        assert ok, (client.diag[-1:], rig.log('bridge')[-3000:])
        rejected = int(values['rejected commands'])
        bad, refusals = [], []
        for field, value in (('stop_sense', 2), ('stop_motor', 3), ('stop_angle', math.nan)):
            msg = MotorCommand(mode=MotorCommand.VOLTAGE, value=list(STOP_COMMAND[0]),
                               stop_sense=STOP_SENSE, stop_motor=STOP_MOTOR)
            setattr(msg, field, value)
            bad.append(msg)
            refusals.append(f'rejected MotorCommand on {hardware_bridge.TOPIC_COMMAND}: '
                            f"field '{field}'")
        log_start = len(rig.log('bridge'))
        checked = [0.0]

        def refused():      # each field named in the bridge's log (looked at every 0.2 s)
            if time.monotonic() - checked[0] < 0.2:
                return False
            checked[0] = time.monotonic()
            log = rig.log('bridge')[log_start:]
            return all(text in log for text in refusals)
        # sent again every 50 ms until refused: among the many good commands a loaded
        # bridge's subscription queue (keep last 10) may drop some
        bad_timer = client.node.create_timer(
            0.05, lambda: [client.voltage_pub.publish(msg) for msg in bad])
        try:
            assert client.spin_until(refused, TIMEOUT), rig.log('bridge')[-3000:]
        finally:
            client.node.destroy_timer(bad_timer)
        # the stop in force stays armed (a command timeout of a starved bridge clears it
        # until the next command, which arms it again)
        ok, (level, message, values) = client.wait_diag(
            lambda level, msg, v: int(v['rejected commands']) >= rejected + 3
            and v['angle stop'] == 'armed' and v['angle stop target'] == target)
        assert ok, (client.diag[-1:], rig.log('bridge')[-3000:])
        assert "field 'stop_" in values['last rejection'], values
        assert _wait_rows(client, len(client.joints), running, 0.2) is not None, \
            (client.joints[-1:], rig.log('bridge')[-3000:])

        # a stop 20 revolutions ahead of motor E: 0 V once E's angle passes it
        runs = []
        for _ in range(STOP_ATTEMPTS):
            on_time, stop, rest, details = _stop_run(rig, expected)
            runs.append(details)
            if on_time:
                break
        else:
            pytest.fail('0 V never came within a revolution of motion past the stop '
                        f'angle: {runs}')

        # at rest for as long as the same stop repeats
        t_rest = client.joints[rest][1]
        assert client.spin_until(lambda: client.joints[-1][1] > t_rest + 1.0, TIMEOUT)
        held = _rows(client, rest)
        assert all(_still(row) for row in held), held[np.argmax(np.abs(held[:, 4:7]).max(1))]
        assert np.all(np.ptp(held[:, 1:4], axis=0) < 1e-3), np.ptp(held[:, 1:4], axis=0)
        ok, (level, message, values) = client.wait_diag(
            lambda level, msg, v: v['angle stop'] == 'reached')
        assert ok, (client.diag[-1:], rig.log('bridge')[-3000:])
        assert level == DiagnosticStatus.OK and 'angle stop reached: motors 0 V' in message
        assert values['angle stop target'] == f'motor E at {stop:.4f} rad (clockwise)'
        assert int(values['angle stops reached']) >= 1
        assert values['applied voltages [V]'] == '0.0000, 0.0000, 0.0000', values
        assert values['commanded voltages [V]'] == '1.0000, -1.0000, 1.0000', values

        # the command without the stop drives them again
        client.stop = None
        assert _wait_rows(client, len(client.joints), running, 0.3) is not None, \
            (client.joints[-1:], rig.log('bridge')[-3000:])
        ok, (level, message, values) = client.wait_diag(
            lambda level, msg, v: v['angle stop'] == 'none')
        assert ok, (client.diag[-1:], rig.log('bridge')[-3000:])
        assert values['angle stop target'] == 'none'
    finally:
        client.node.destroy_timer(timer)
        client.command, client.stop = None, None
    assert rig.procs['bridge'].poll() is None
    log = rig.log('bridge')
    assert 'Traceback' not in log[log.rindex('motor board on'):]


def test_odometry_from_the_pose_sensor_is_passed_on(rig):
    client = rig.client
    bridge = rig.start('bridge_odom', [
        os.path.join(BIN, 'vibrobot-hardware-bridge'), '--ros-args', '-r', '__node:=bridge_odom',
        '-p', f'port:={rig.log_dir / "no-board"}', '-p', 'pose_type:=Odometry',
        '-p', 'pose_topic:=/mocap/odom', '-p', 'publish_tf:=false'])
    pub = client.node.create_publisher(Odometry, '/mocap/odom', DEFAULT_QOS)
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
    # no board on its port: it keeps running, in the error state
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
                      ('heartbeat_period_s:=0.5', 'heartbeat_period_s')):
        result = subprocess.run([exe, '--ros-args', '-p', bad], env=ros_env(),
                                capture_output=True, text=True, timeout=60)
        out = result.stdout + result.stderr
        assert result.returncode == 2, out
        assert word in out and 'Traceback' not in out, out


def test_bridge_rejects_like_the_simulator():
    assert hardware_bridge.MAX_VOLTAGE_FACTOR == simulator.MAX_VOLTAGE_FACTOR
    # the same checks of the angle-locked terms and of the angle stop (bad stop fields:
    # test_angle_stop_holds_the_motors_at_0v_until_released)
    assert hardware_bridge.validate_angle_terms is simulator.validate_angle_terms
    assert hardware_bridge.validate_angle_stop is simulator.validate_angle_stop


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
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    executables = {kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                   for kw in n.keywords
                   if kw.arg == 'executable' and isinstance(kw.value, ast.Constant)}
    assert executables == {'driver', 'planner', 'simulator', 'hardware_bridge'}
    missing = executables - _console_scripts()
    assert not missing, f'launch file names executables not in setup.py: {missing}'
    arguments = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert {'backend', 'port', 'params_file'} <= arguments
    setup = open(os.path.join(ROOT, 'setup.py')).read()
    assert "'/launch', sorted(glob('launch/*.launch.py'))" in setup
