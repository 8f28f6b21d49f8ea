"""
In-process tests of the simulator node (vibrobot_ros.nodes.simulator).

Each test gets its own rclpy context on this module's ROS_DOMAIN_ID, the node
(``real_time_factor`` 0: as fast as the CPU allows, unless a test says
otherwise) and a helper node in the same context that publishes
``board/motor_command`` and ``board/program`` as the driver does and records
``board/status``, ``odom`` and ``joint_states``; one SingleThreadedExecutor
spins both with ``spin_once``.  Discovery is waited on by publisher and
subscription counts and ``wait_for_service``, never by fixed sleeps.  Motion
is judged by simulation time (the message stamps) and poses, never by the
wall clock: the simulation runs in its own thread at whatever speed the
machine gives it.
"""

import math
import re
import time

import numpy as np
import pytest
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from diagnostic_msgs.msg import DiagnosticArray  # noqa: I100 -- ROS messages after rclpy
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage
from urdf_parser_py.urdf import URDF
from vibrobot_interfaces.msg import BoardStatus, LegForces, MotorBlock, MotorCommand
from vibrobot_interfaces.msg import StepProgram
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.analysis import omega_hop, omega_tip, x_total
from vibrobot_ros.board import Block, BoardConfig, BoardSimulation, Program
from vibrobot_ros.nodes.common import DEFAULT_QOS, RANGE_HIGH_FINITE
from vibrobot_ros.nodes.simulator import SimulatorNode
from vibrobot_ros.nodes.viz_messages import DESCRIPTION_QOS
from vibrobot_ros.params import load_params, PARAMETER_SCHEMA
from vibrobot_ros.physics.model import leg_positions
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed
from visualization_msgs.msg import MarkerArray

RPM = 2.0 * math.pi / 60.0
TWO_PI = 2.0 * math.pi
PARAMS = load_params()
W = 10218.0 * RPM            # the paper's locomotion example (Sec. 7.2), a D/F translation
W_ROT = 9300.0 * RPM         # a rotation below the omega_hop margin
VG = gravity_compensation_voltage(PARAMS)   # (R / k_T) m g r: cancels Eq. 11's gravity term
TIMEOUT = 30.0               # s, wall: discovery and waits on a busy 2-core machine
# The helper keeps every message even when it spins late (a loaded machine).
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# joint_states, leg_forces and the markers are sensor data (best effort): a reliable
# subscriber would not hear them.
SENSOR_RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)

EVENT_NAMES = {
    BoardStatus.EVENT_PERIODIC: 'PERIODIC', BoardStatus.EVENT_ACCEPTED: 'ACCEPTED',
    BoardStatus.EVENT_REJECTED: 'REJECTED', BoardStatus.EVENT_BLOCK_STARTED: 'BLOCK_STARTED',
    BoardStatus.EVENT_BLOCK_DONE: 'BLOCK_DONE', BoardStatus.EVENT_PROGRAM_DONE: 'PROGRAM_DONE',
    BoardStatus.EVENT_FAULT: 'FAULT', BoardStatus.EVENT_STATE: 'STATE',
    BoardStatus.EVENT_STOPPED: 'STOPPED',
}


def stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def block_msg(omega, revolutions, stop_phase=0.0, block_id=0):
    msg = MotorBlock(block_id=block_id, revolutions=revolutions, stop_phase=stop_phase)
    msg.omega = [float(w) for w in omega]   # Kilted: no field checks, whatever the test gives
    return msg


def program_msg(program_id, *blocks, append=False):
    return StepProgram(program_id=program_id, append=append, blocks=list(blocks))


class Harness:
    """The simulator node, a helper node and an executor in a private context."""

    def __init__(self, domain_id, **overrides):
        self.closed = False
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        settings = {'real_time_factor': 0.0}
        settings.update(overrides)
        self.node = SimulatorNode(
            context=self.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in settings.items()])
        self.helper = rclpy.create_node('sim_test_helper', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.helper)
        self.statuses, self.odom, self.joints = [], [], []
        self.status_sub = self.helper.create_subscription(
            BoardStatus, 'board/status', self.statuses.append, RECORD_QOS)
        self.odom_sub = self.helper.create_subscription(
            Odometry, 'odom', self.odom.append, RECORD_QOS)
        self.joint_sub = self.helper.create_subscription(
            JointState, 'joint_states', self.joints.append, SENSOR_RECORD_QOS)
        self.command_pub = self.helper.create_publisher(
            MotorCommand, 'board/motor_command', DEFAULT_QOS)
        self.program_pub = self.helper.create_publisher(
            StepProgram, 'board/program', DEFAULT_QOS)
        if not self.spin_until(lambda: (
                self.command_pub.get_subscription_count() > 0
                and self.program_pub.get_subscription_count() > 0
                and self.odom and self.joints and self.statuses)):
            self.close()
            raise AssertionError('no discovery of the simulator node')

    def close(self):
        if self.closed:
            return
        self.closed = True
        self.executor.shutdown()
        self.node.destroy_node()
        self.helper.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def sim_time(self):
        return stamp(self.odom[-1])

    def wait_sim_time(self, t, timeout=TIMEOUT):
        assert self.spin_until(lambda: self.sim_time() >= t, timeout), \
            f'simulation time did not reach {t} s (at {self.sim_time()} s)'

    def newest(self, store, t, timeout=TIMEOUT):
        """
        Return the newest message of ``store`` once one is stamped ``t`` or later.

        Each topic is received on its own: the newest joint_states may be older than the
        newest odom on a loaded machine, so a test waits on the topic it reads.
        """
        assert self.spin_until(lambda: store and stamp(store[-1]) >= t, timeout), \
            f'no message stamped {t} s or later'
        return store[-1]

    def events(self, since=0):
        """Return the board's event reports (not the periodic ones) from index ``since`` on."""
        return [s for s in self.statuses[since:] if s.event != BoardStatus.EVENT_PERIODIC]

    def wait_event(self, event, since=0, timeout=TIMEOUT):
        """Return the first report of ``event`` from index ``since`` on."""
        def found():
            return any(s.event == event for s in self.statuses[since:])
        assert self.spin_until(found, timeout), (
            f'no {EVENT_NAMES[event]} on board/status; events: '
            f'{[(EVENT_NAMES[s.event], s.message) for s in self.events(since)][-6:]}')
        return next(s for s in self.statuses[since:] if s.event == event)

    def command(self, values, mode=MotorCommand.OMEGA, sin_term=None):
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        if sin_term is not None:
            msg.sin_term = [float(v) for v in sin_term]
        self.command_pub.publish(msg)

    def call(self, srv_type, name, request):
        client = self.helper.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT), f'{name} not available'
        future = client.call_async(request)
        assert self.spin_until(future.done), f'{name} did not answer'
        return future.result()

    def at_rest(self):
        """Return True once the motors and the platform stand still (newest odom, joints)."""
        twist = self.odom[-1].twist.twist
        return (not any(self.joints[-1].velocity)
                and (twist.linear.x, twist.linear.y, twist.angular.z) == (0.0, 0.0, 0.0))


@pytest.fixture
def make(ros_domain_id):
    made = []

    def factory(**overrides):
        harness = Harness(ros_domain_id, **overrides)
        made.append(harness)
        return harness
    yield factory
    for harness in made:
        harness.close()


def offline_pose(program, config=None):
    """Pose at rest after ``program`` on the ROS-free board simulation (the node's core)."""
    bs = BoardSimulation(PARAMS, config or BoardConfig())
    bs.run_program(program)
    t_end = bs.t + 1.0
    while bs.t < t_end and not (bs.sim.state == 'stuck' and not np.any(bs.sim.twist)
                                and not np.any(bs.sim.motor_speeds)):
        bs.step()
    return bs.sim.pose.copy()


# -- parameters -----------------------------------------------------------------------

def test_parameters_are_declared_with_descriptors(make):
    h = make()
    node = h.node
    for key, spec in PARAMETER_SCHEMA.items():
        desc = node.describe_parameter(key)
        assert not desc.read_only and spec.unit in desc.description, key
        (rng,) = desc.floating_point_range
        assert rng.from_value == spec.low
        assert rng.to_value == (spec.high if math.isfinite(spec.high) else RANGE_HIGH_FINITE)
        assert node.get_parameter(key).value == pytest.approx(PARAMS.as_dict()[key])
    for name, value in BoardConfig().as_dict().items():   # config/platform.yaml: defaults
        assert node.get_parameter(f'board.{name}').value == value, name
        assert node.describe_parameter(f'board.{name}').floating_point_range, name
    assert node.get_parameter('publish_rate_hz').value == 50.0
    assert node.get_parameter('real_time_factor').value == 0.0
    assert node.get_parameter('motor_model').value == 'dc'
    assert node.get_parameter('failed_motors').value == ''
    assert node.get_parameter('publish_clock').value is True    # /clock on by default
    assert node.get_parameter('steps_per_cycle').value == 24
    assert list(node.get_parameter('initial_pose').value) == [0.0, 0.0, 0.0]
    for name in ('motor_model', 'initial_pose', 'publish_clock', 'steps_per_cycle'):
        assert node.describe_parameter(name).read_only, name
    for name in ('publish_rate_hz', 'tf_rate_hz', 'leg_forces_rate_hz', 'real_time_factor'):
        assert node.describe_parameter(name).floating_point_range, name


@pytest.mark.parametrize('name, value, words', [
    ('failed_motors', 'X', "'failed_motors'"),
    ('failed_motors', 'DX', "'DEF'"),
    ('mu', math.nan, 'mu out of range'),
    ('mu', -1.0, 'mu out of range'),
    ('a', 0.5, 'a out of range'),
    ('M', 0.0, "'M'"),                        # open bound: the core's check, not the range
    ('board.rate_hz', 500.0, 'read at start-up'),
    ('board.command_timeout', 0.0, 'read at start-up'),
    ('board.voltage_limit', 0.0, 'voltage_limit'),
    ('publish_rate_hz', 0.0, 'publish_rate_hz out of range'),
    ('real_time_factor', math.nan, 'real_time_factor out of range'),
    ('motor_model', 'ideal', 'read-only'),
    ('mu', 'high', 'type'),               # rclpy's own check: the declared type
])
def test_invalid_parameter_set_is_refused_with_a_reason(make, name, value, words):
    h = make()
    before = h.node.get_parameter(name).value
    (result,) = h.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert words in result.reason, result.reason
    assert h.node.get_parameter(name).value == before
    with h.node._lock:
        assert h.node.core.bs.params == PARAMS
        assert h.node.core.bs.failed_motors == []
    h.wait_sim_time(h.sim_time() + 0.1)      # still running


def test_valid_parameter_set_applies_without_a_reset(make):
    h = make()
    (result,) = h.node.set_parameters([Parameter('mu', value=0.45)])
    assert result.successful, result.reason
    (result,) = h.node.set_parameters([Parameter('failed_motors', value='e')])
    assert result.successful, result.reason
    with h.node._lock:
        assert h.node.core.bs.params.platform.mu == 0.45
        assert h.node.core.bs.failed_motors == ['E']
    t = h.sim_time()
    h.wait_sim_time(t + 0.1)
    assert stamp(h.odom[-1]) > t                     # time went on, no restart


@pytest.mark.parametrize('overrides, words', [
    ({'failed_motors': 'X'}, 'failed_motors'),
    ({'initial_pose': [0.0, 1.0]}, 'initial_pose'),
    ({'initial_pose': [math.nan, 0.0, 0.0]}, 'initial_pose'),
    ({'motor_model': 'bogus'}, 'motor_model'),
    ({'mu': math.nan}, 'mu out of range'),
    ({'board.status_rate_hz': 2000.0}, 'status_rate_hz'),
])
def test_invalid_parameters_at_start_up_are_refused(ros_domain_id, overrides, words):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        with pytest.raises((ValueError, ParameterException), match=words):
            SimulatorNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in overrides.items()])
    finally:
        rclpy.try_shutdown(context=context)


# -- programs ---------------------------------------------------------------------------

def test_a_program_runs_to_program_done_and_moves_the_platform_along_x(make):
    h = make()
    n = len(h.statuses)
    msg = program_msg(3, block_msg((-W, 0.0, W), 80, 0.0, 7))
    h.program_pub.publish(msg)
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    events = h.events(n)
    names = [EVENT_NAMES[s.event] for s in events]
    assert [e for e in names if e != 'STATE'] == [
        'ACCEPTED', 'BLOCK_STARTED', 'BLOCK_DONE', 'PROGRAM_DONE'], names
    assert 'STATE' in names[names.index('BLOCK_STARTED'):names.index('BLOCK_DONE')]
    released = next(s for s in events if s.event == BoardStatus.EVENT_STATE)
    assert 'released' in released.message
    accepted, block_done = events[0], events[names.index('BLOCK_DONE')]
    assert accepted.program_id == 3 and accepted.blocks_total == 1
    assert block_done.block_id == 7 and block_done.blocks_done == 1
    assert done.program_id == 3 and done.blocks_done == 1 and done.blocks_total == 1
    assert done.state == BoardStatus.STATE_IDLE and done.fault == BoardStatus.FAULT_NONE
    assert 80.0 <= block_done.revolutions < 81.0
    # board time is simulation time: 80 revolutions need 80 periods of |omega| <= W at least
    assert stamp(block_done) - stamp(released) >= 80.0 * TWO_PI / W
    stamps = [stamp(s) for s in h.statuses]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), 'board time went backwards'

    # joint_states: D, E, F in rad and rad/s; D and F at -W and +W while the block runs
    t_cut = max(stamp(s) for s in h.statuses[n:] if s.state == BoardStatus.STATE_RUN)
    running = [m for m in h.joints if stamp(released) + 0.1 <= stamp(m) <= t_cut]
    assert len(running) >= 3      # about 13 at 50 Hz; a loaded helper may miss some
    last = running[-1]
    assert list(last.name) == ['motor_d', 'motor_e', 'motor_f']
    np.testing.assert_allclose(last.velocity, [-W, 0.0, W], rtol=0.01, atol=1e-9)
    dt = stamp(running[-1]) - stamp(running[0])
    dtheta = np.subtract(running[-1].position, running[0].position)
    np.testing.assert_allclose(dtheta / dt, [-W, 0.0, W], rtol=0.01, atol=1e-9)

    # odom: moved along +x; at rest, the pose of the ROS-free board simulation
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(done) and h.at_rest())
    pose = h.odom[-1].pose.pose
    expected = offline_pose(Program((Block((-W, 0.0, W), 80, 0.0, 7),), 3))
    assert pose.position.x > 1e-5
    assert pose.position.x == pytest.approx(expected[0], rel=1e-6)
    assert abs(pose.position.y) < 1e-3 * pose.position.x
    assert abs(yaw(pose.orientation)) < 1e-6
    assert h.joints[-1].velocity.tolist() == [0.0, 0.0, 0.0]


def test_at_rtf_0_a_platform_at_rest_is_paced_at_the_idle_factor(make):
    # real_time_factor 0 races while anything moves; at rest (nothing commanded) the ticks
    # go at idle_real_time_factor 1: an upper bound, which a loaded host cannot break
    h = make()
    h.wait_sim_time(0.1)
    sim0, wall0 = h.sim_time(), time.monotonic()
    h.spin_until(lambda: False, timeout=1.0)
    sim1, wall1 = h.sim_time(), time.monotonic()
    assert sim1 - sim0 <= 1.5 * (wall1 - wall0) + 0.1, (sim1 - sim0, wall1 - wall0)
    # a program races, and the platform ends where the ROS-free simulation puts it
    n = len(h.statuses)
    h.program_pub.publish(program_msg(4, block_msg((-W, 0.0, W), 80, 0.0, 1)))
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(done) and h.at_rest())
    expected = offline_pose(Program((Block((-W, 0.0, W), 80, 0.0, 1),), 4))
    assert h.odom[-1].pose.pose.position.x == pytest.approx(expected[0], rel=1e-6)


def test_odom_tf_leg_forces_frames_and_rep103_units(make):
    # A rotation with every motor counterclockwise (+z) turns the platform counterclockwise:
    # yaw grows and twist.angular.z > 0 (REP-103); /tf carries odom -> base_link as odom.
    h = make()
    tf, legs = [], []
    h.helper.create_subscription(TFMessage, '/tf', tf.append, RECORD_QOS)
    h.helper.create_subscription(LegForces, 'leg_forces', legs.append, SENSOR_RECORD_QOS)
    assert h.spin_until(lambda: tf and legs)
    weight = PARAMS.platform.weight
    assert sum(legs[-1].normal) == pytest.approx(weight, rel=1e-9)   # at rest: (M + 3m) g
    assert legs[-1].mode == 'static' and legs[-1].header.frame_id == 'base_link'
    n = len(h.statuses)
    h.program_pub.publish(program_msg(4, block_msg((W_ROT, W_ROT, W_ROT), 30, 0.0, 1)))
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(done) and h.at_rest())
    odom = h.odom[-1]
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    q = odom.pose.pose.orientation
    assert q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 == pytest.approx(1.0, abs=1e-12)
    assert yaw(q) > 1e-3, 'a counterclockwise rotation must turn the platform +z'
    assert max(m.twist.twist.angular.z for m in h.odom) > 0.0
    expected = offline_pose(Program((Block((W_ROT,) * 3, 30, 0.0, 1),), 4))
    assert yaw(q) == pytest.approx(expected[2], rel=1e-6)
    by_stamp = {stamp(m): m for m in h.odom}
    matched = 0
    for message in tf:
        (transform,) = message.transforms
        assert transform.header.frame_id == 'odom' and transform.child_frame_id == 'base_link'
        o = by_stamp.get(stamp(transform))
        if o is not None:
            assert transform.transform.translation.x == o.pose.pose.position.x
            assert transform.transform.translation.y == o.pose.pose.position.y
            assert transform.transform.rotation.z == o.pose.pose.orientation.z
            assert transform.transform.rotation.w == o.pose.pose.orientation.w
            matched += 1
    assert matched >= 3


def test_robot_description_is_latched_and_frames_carry_the_prefix(make):
    # A viewer that subscribes late still gets the URDF (transient local); its joints are
    # the ones joint_states names, its links and every published frame carry frame_prefix.
    h = make(frame_prefix='r1/')
    urdf = []
    h.helper.create_subscription(String, 'robot_description', urdf.append, DESCRIPTION_QOS)
    assert h.spin_until(lambda: urdf), 'no robot_description for a late subscriber'
    robot = URDF.from_xml_string(urdf[-1].data)
    assert robot.get_root() == 'r1/base_link'
    assert [j.name for j in robot.joints] == list(h.joints[-1].name)
    odom = h.odom[-1]
    assert (odom.header.frame_id, odom.child_frame_id) == ('r1/odom', 'r1/base_link')
    h.node.set_parameters([Parameter('mu', value=0.45)])
    # republished on a parameter change (same text: mu does not change the geometry)
    assert h.spin_until(lambda: len(urdf) >= 2)
    assert urdf[-1].data == urdf[0].data


def test_leg_force_markers_show_the_leg_forces(make):
    # Arrows from each leg's foot: normal force vertical, friction horizontal, scale m/N;
    # friction red while the leg slides, green while it sticks (as leg_forces says).
    scale = 0.05
    h = make(leg_forces_rate_hz=50.0, markers_rate_hz=10.0, marker_scale_m_per_n=scale)
    markers, legs = [], []
    h.helper.create_subscription(MarkerArray, 'leg_forces/markers', markers.append,
                                 SENSOR_RECORD_QOS)
    h.helper.create_subscription(LegForces, 'leg_forces', legs.append, SENSOR_RECORD_QOS)
    n = len(h.statuses)
    # 400 revolutions, about 2.4 s of simulation time, so some 20 samples of markers fall in
    # the motion; the phase of the cycle at each sample depends on when the program arrives
    # (the simulator runs free), and with only a few samples all of them can fall in a stick.
    h.program_pub.publish(program_msg(7, block_msg((-W, 0.0, W), 400, 0.0, 1)))
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert h.spin_until(lambda: markers and legs
                        and stamp(markers[-1].markers[0]) >= stamp(done))
    by_stamp = {stamp(m): m for m in legs}
    feet = leg_positions(PARAMS.platform)
    checked = slid = 0
    for array in markers:
        assert len(array.markers) == 6
        leg = by_stamp.get(stamp(array.markers[0]))
        if leg is None:
            continue
        for marker in array.markers:
            i = marker.id
            start, end = marker.points
            assert marker.header.frame_id == 'base_link' and marker.type == marker.ARROW
            assert (start.x, start.y) == pytest.approx(tuple(feet[i]), abs=1e-12)
            if marker.ns == 'normal':
                assert end.z - start.z == pytest.approx(scale * leg.normal[i], rel=1e-9)
            else:
                assert end.x - start.x == pytest.approx(scale * leg.friction[i].x, abs=1e-15)
                assert end.y - start.y == pytest.approx(scale * leg.friction[i].y, abs=1e-15)
                red = marker.color.r > marker.color.g
                assert red == leg.sliding[i]
                slid += red
        checked += 1
    assert checked >= 3, 'markers and leg_forces share their samples'
    assert slid > 0, 'the translation slides the legs at some of the samples'
    times = [stamp(a.markers[0]) for a in markers]
    assert min(np.diff(times)) >= 0.1 - 1e-9     # markers_rate_hz, simulation time


def test_failed_motor_makes_a_rotation_block_end_with_a_phase_lock_fault(make):
    h = make(failed_motors='E')
    n = len(h.statuses)
    h.program_pub.publish(program_msg(6, block_msg((W_ROT, W_ROT, W_ROT), 20, 0.0, 1),
                                      block_msg((-W, 0.0, W), 20, 0.0, 2)))
    fault = h.wait_event(BoardStatus.EVENT_FAULT, n)
    started = h.wait_event(BoardStatus.EVENT_BLOCK_STARTED, n)
    assert fault.fault == BoardStatus.FAULT_PHASE_LOCK and fault.state == BoardStatus.STATE_FAULT
    assert 'group DEF not in step' in fault.message, fault.message
    assert re.search(r'E error [-+][0-9.]+ rad, -?0\.0 rad/s', fault.message), fault.message
    assert fault.blocks_done == 0 and fault.program_id == 6
    sync_timeout = h.node.get_parameter('board.sync_timeout').value
    assert stamp(fault) - stamp(started) == pytest.approx(sync_timeout, abs=0.01)
    assert not any(s.event == BoardStatus.EVENT_PROGRAM_DONE for s in h.statuses[n:])
    # the motors stop and the D/F block never runs: the queue went with the fault
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(fault) + 0.5 and h.at_rest())
    assert h.statuses[-1].state == BoardStatus.STATE_FAULT
    assert [s.block_id for s in h.events(n) if s.event == BoardStatus.EVENT_BLOCK_STARTED] \
        == [1]
    assert abs(yaw(h.odom[-1].pose.pose.orientation)) < 1e-9
    # /diagnostics (1 Hz wall) names the fault
    diagnostics = []
    h.helper.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                 RECORD_QOS)

    def fault_reported():
        return any({kv.key: kv.value for kv in status.values}.get('board_fault')
                   == 'phase_lock' for d in diagnostics for status in d.status)
    assert h.spin_until(fault_reported)
    # repaired at run time: the same rotation runs to its end
    (result,) = h.node.set_parameters([Parameter('failed_motors', value='')])
    assert result.successful, result.reason
    n = len(h.statuses)
    h.program_pub.publish(program_msg(7, block_msg((W_ROT, W_ROT, W_ROT), 20, 0.0, 1)))
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert done.program_id == 7 and done.fault == BoardStatus.FAULT_NONE
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(done) and h.at_rest())
    assert yaw(h.odom[-1].pose.pose.orientation) > 1e-4   # turned counterclockwise


# -- motor commands ---------------------------------------------------------------------

def test_omega_command_moves_the_platform_at_the_paper_step(make):
    # board.command_timeout 0: at real_time_factor 0 the board runs many times faster than
    # the wall clock, so a command repeated at a wall rate would not feed its watchdog.
    h = make(**{'board.command_timeout': 0.0})
    n = len(h.statuses)
    h.command((-W, 0.0, W))
    accepted = h.wait_event(BoardStatus.EVENT_ACCEPTED, n)
    assert accepted.program_id == 0 and 'speed command' in accepted.message
    assert h.spin_until(lambda: h.statuses[-1].state == BoardStatus.STATE_RUN)
    t0 = stamp(h.statuses[-1]) + 0.2          # past the spin-up
    h.wait_sim_time(t0 + 1.0)
    samples = np.array([(stamp(m), m.pose.pose.position.x, m.pose.pose.position.y)
                        for m in h.odom if t0 <= stamp(m) <= t0 + 1.0])
    assert len(samples) > 10
    slope = np.polyfit(samples[:, 0], samples[:, 1], 1)[0]
    expected = x_total(PARAMS.platform, W) * W / TWO_PI   # Eq. 38 times revolutions per s
    assert slope == pytest.approx(expected, rel=0.05)
    assert np.max(np.abs(samples[:, 2])) < 1e-3 * np.ptp(samples[:, 1])
    assert h.odom[-1].twist.twist.linear.x != 0.0
    assert not any(s.event == BoardStatus.EVENT_FAULT for s in h.statuses[n:])
    # all zeros stops the board: STOPPED, the motors coast to rest
    n = len(h.statuses)
    h.command((0.0, 0.0, 0.0))
    stopped = h.wait_event(BoardStatus.EVENT_STOPPED, n)
    assert stopped.state == BoardStatus.STATE_COAST
    assert h.spin_until(h.at_rest)


def test_the_board_watchdog_ends_an_unrenewed_command_after_its_timeout_of_board_time(make):
    h = make()                                 # board.command_timeout 0.5 s (board time)
    n = len(h.statuses)
    h.command((-W, 0.0, W))
    accepted = h.wait_event(BoardStatus.EVENT_ACCEPTED, n)
    fault = h.wait_event(BoardStatus.EVENT_FAULT, n)
    assert fault.fault == BoardStatus.FAULT_WATCHDOG and 'watchdog' in fault.message
    assert stamp(fault) - stamp(accepted) == pytest.approx(0.5, abs=0.005)
    assert h.spin_until(h.at_rest)


def test_a_command_renewed_in_board_time_runs_on_at_real_time(make):
    # real_time_factor 1: the command is repeated every 0.1 s of simulation time (read from
    # the odom stamps), well within the board's 0.5 s watchdog; then silence ends it.
    h = make(real_time_factor=1.0)
    n = len(h.statuses)
    h.command((-W, 0.0, W))
    accepted = h.wait_event(BoardStatus.EVENT_ACCEPTED, n)
    x0 = h.odom[-1].pose.pose.position.x
    last_sent = stamp(accepted)
    t_end = stamp(accepted) + 1.5
    deadline = time.monotonic() + TIMEOUT
    while h.sim_time() < t_end:
        assert time.monotonic() < deadline, 'simulation time does not advance'
        if h.sim_time() >= last_sent + 0.1:
            last_sent = h.sim_time()
            h.command((-W, 0.0, W))
        h.executor.spin_once(timeout_sec=0.005)
    assert not any(s.event == BoardStatus.EVENT_FAULT for s in h.statuses[n:]), \
        [s.message for s in h.events(n)]
    assert h.statuses[-1].state == BoardStatus.STATE_RUN
    assert h.odom[-1].pose.pose.position.x > x0 + 1e-5
    fault = h.wait_event(BoardStatus.EVENT_FAULT, n)
    assert fault.fault == BoardStatus.FAULT_WATCHDOG
    assert 0.5 <= stamp(fault) - last_sent < 1.5


def test_voltage_command_drives_the_motors_with_its_angle_terms(make):
    h = make(**{'board.command_timeout': 0.0})
    n = len(h.statuses)
    h.command((-1.3, 0.0, 1.3), mode=MotorCommand.VOLTAGE, sin_term=(VG, 0.0, VG))
    accepted = h.wait_event(BoardStatus.EVENT_ACCEPTED, n)
    assert accepted.state == BoardStatus.STATE_VOLTAGE and 'voltage' in accepted.message
    t = stamp(accepted) + 0.5                 # > 10 mechanical time constants (40 ms)
    status = h.newest(h.statuses, t)
    assert status.state == BoardStatus.STATE_VOLTAGE
    assert list(status.voltage) == [-1.3, 0.0, 1.3]          # passed through as sent
    w = steady_state_speed(PARAMS.motor, 1.3)                 # Eq. 11, gravity cancelled
    np.testing.assert_allclose(h.newest(h.joints, t).velocity, [-w, 0.0, w], rtol=2e-3)


def test_ideal_speed_sources_take_speeds_and_refuse_voltages(make):
    h = make(motor_model='ideal', **{'board.command_timeout': 0.0})
    n = len(h.statuses)
    h.command((1.0, 0.0, -1.0), mode=MotorCommand.VOLTAGE)
    rejected = h.wait_event(BoardStatus.EVENT_REJECTED, n)
    assert 'need DC motors' in rejected.message
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: h.statuses[-1].state == BoardStatus.STATE_RUN)
    joints = h.newest(h.joints, stamp(h.statuses[-1]) + 0.1)
    assert joints.velocity.tolist() == [-W, 0.0, W]          # ideal: the setpoints exactly


def test_refused_input_is_reported_and_the_node_runs_on(make):
    h = make()
    tip, hop = omega_tip(PARAMS.platform), omega_hop(PARAMS.platform)
    whole_command = serialize_message(MotorCommand(mode=MotorCommand.OMEGA,
                                                   value=[-W, 0.0, W]))
    whole_program = serialize_message(program_msg(2, block_msg((-W, 0.0, W), 5)))

    def nan_command():
        return MotorCommand(mode=MotorCommand.OMEGA, value=[0.0, math.nan, 0.0])

    cases = [
        ('truncated MotorCommand bytes', h.command_pub, whole_command[:-12],
         ('do not decode',)),
        ('MotorCommand value with 2 entries', h.command_pub,
         MotorCommand(mode=MotorCommand.OMEGA, value=[-W_ROT, W_ROT]),
         ("'value'", 'got 2')),
        ('MotorCommand value with 4 entries', h.command_pub,
         MotorCommand(mode=MotorCommand.OMEGA, value=[-W_ROT, W_ROT, W_ROT, 0.0]),
         ("'value'", 'got 4')),
        ('NaN speed', h.command_pub, nan_command(), ("'value[1]'", 'finite')),
        ('mode 7', h.command_pub, MotorCommand(mode=7), ("'mode'",)),
        ('angle term in OMEGA mode', h.command_pub,
         MotorCommand(mode=MotorCommand.OMEGA, value=[-W, 0.0, W], sin_term=[0.1, 0.0, 0.0]),
         ("'sin_term'", 'OMEGA')),
        ('translation beyond tipping', h.command_pub,
         MotorCommand(mode=MotorCommand.OMEGA, value=[-1.05 * tip, 0.0, 1.05 * tip]),
         ('translation speed limit', 'omega_tip')),
        ('voltage above the limit', h.command_pub,
         MotorCommand(mode=MotorCommand.VOLTAGE, value=[1.6, 0.0, -1.6]),
         ('voltage limit',)),
        ('truncated StepProgram bytes', h.program_pub, whole_program[:-12],
         ('do not decode',)),
        ('NaN in a block', h.program_pub, program_msg(2, block_msg((-W, math.nan, W), 5)),
         ('blocks[0]', 'finite')),
        ('omega with 2 entries', h.program_pub,
         program_msg(2, block_msg((-W_ROT, W_ROT), 5)),
         ('blocks[0]', 'omega', 'got 2')),
        ('stop_phase out of range', h.program_pub,
         program_msg(2, block_msg((-W, 0.0, W), 5, 7.0)), ('stop_phase', 'out of range')),
        ('rotation beyond hopping', h.program_pub,
         program_msg(2, block_msg((1.02 * hop,) * 3, 5)), ('rotation speed limit', 'omega_hop')),
        ('open-ended block before another', h.program_pub,
         program_msg(2, block_msg((-W, 0.0, W), 0), block_msg((-W, 0.0, W), 5)),
         ('blocks[0]', 'not the last block')),
    ]
    for what, publisher, message, words in cases:
        n = len(h.statuses)
        publisher.publish(message)
        report = h.wait_event(BoardStatus.EVENT_REJECTED, n)
        for word in words:
            assert word in report.message, f'{what}: {report.message!r}'
        assert not any(s.event == BoardStatus.EVENT_ACCEPTED for s in h.statuses[n:]), what
    assert all(s.state == BoardStatus.STATE_IDLE for s in h.statuses), \
        'a refusal changed the board'
    assert h.joints[-1].velocity.tolist() == [0.0, 0.0, 0.0]
    assert h.node.rejected_commands == len(cases)
    diagnostics = []                             # 1 Hz of wall time: the count of refusals
    h.helper.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                 RECORD_QOS)
    assert h.spin_until(lambda: any(
        {kv.key: kv.value for kv in status.values}.get('rejected_commands') == str(len(cases))
        for d in diagnostics for status in d.status))
    # still running: a good program runs to its end
    n = len(h.statuses)
    h.program_pub.publish(program_msg(9, block_msg((-W, 0.0, W), 10, 0.0, 1)))
    h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert not any(s.event == BoardStatus.EVENT_REJECTED for s in h.statuses[n:])


# -- services ---------------------------------------------------------------------------

def test_reset_puts_the_pose_back_with_the_motors_at_rest_and_time_goes_on(make):
    h = make(**{'board.command_timeout': 0.0})
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: h.odom[-1].pose.pose.position.x > 1e-5
                        and h.statuses[-1].state == BoardStatus.STATE_RUN)
    t_before, n_status = h.sim_time(), len(h.statuses)
    response = h.call(Reset, 'simulator/reset', Reset.Request(x=0.01, y=-0.02, psi=0.5))
    assert response.success, response.message
    # the simulation ran on while the call was under way: the reset's time, from the node
    t_reset = h.node.sim_time
    assert t_reset >= t_before
    # the last snapshot before the reset may go out after it, stamped t_reset (to the ns)
    t_after = t_reset + 0.005
    h.newest(h.odom, t_reset + 0.2)
    h.newest(h.joints, t_reset + 0.2)
    h.newest(h.statuses, t_reset + 0.2)
    after = [m for m in h.odom if stamp(m) > t_after]
    for msg in after:                          # the board powered up afresh: all at rest
        pos, ori = msg.pose.pose.position, msg.pose.pose.orientation
        assert (pos.x, pos.y) == pytest.approx((0.01, -0.02), abs=1e-15)
        assert yaw(ori) == pytest.approx(0.5, abs=1e-12)
        twist = msg.twist.twist
        assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.0, 0.0, 0.0)
    assert all(m.velocity.tolist() == [0.0, 0.0, 0.0]
               for m in h.joints if stamp(m) > t_after)
    assert all(s.state == BoardStatus.STATE_IDLE and s.program_id == 0
               for s in h.statuses if stamp(s) > t_after)
    for store in (h.odom, h.joints):
        stamps = [stamp(m) for m in store]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), 'time went backwards at reset'
    stamps = [stamp(m) for m in h.statuses]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), 'board time went backwards'
    assert max(stamps[n_status:]) > t_before       # board time on the published clock
    # the next translation goes along the platform's x axis, at psi = 0.5 in odom
    n = len(h.statuses)
    h.program_pub.publish(program_msg(5, block_msg((-W, 0.0, W), 40, 0.0, 1)))
    done = h.wait_event(BoardStatus.EVENT_PROGRAM_DONE, n)
    assert h.spin_until(lambda: stamp(h.odom[-1]) > stamp(done) and h.at_rest())
    pos = h.odom[-1].pose.pose.position
    dx, dy = pos.x - 0.01, pos.y + 0.02
    assert math.hypot(dx, dy) > 1e-5
    assert math.atan2(dy, dx) == pytest.approx(0.5, abs=1e-3)
    body = [m.twist.twist.linear for m in h.odom if stamp(m) > stamp(done) - 0.3]
    assert max(abs(v.x) for v in body) > 1e3 * max(abs(v.y) for v in body)   # base_link
    bad = h.call(Reset, 'simulator/reset', Reset.Request(x=math.nan))
    assert not bad.success and 'finite' in bad.message


def test_pause_stops_simulation_time_and_resume_goes_on(make):
    h = make()
    response = h.call(SetBool, 'simulator/pause', SetBool.Request(data=True))
    assert response.success and response.message == 'paused'
    t_paused = h.node.sim_time
    n = len(h.odom)
    h.spin_until(lambda: False, timeout=0.5)
    assert h.node.sim_time == t_paused
    assert all(stamp(m) <= t_paused + 1e-9 for m in h.odom[n:])   # stamps: whole ns
    again = h.call(SetBool, 'simulator/pause', SetBool.Request(data=True))
    assert again.success and again.message == 'already paused'
    assert h.call(SetBool, 'simulator/pause', SetBool.Request(data=False)).success
    h.wait_sim_time(t_paused + 0.1)


def test_clock_is_published_by_default_and_off_with_publish_clock_false(make):
    h = make(publish_clock=False)
    assert h.helper.count_publishers('/clock') == 0
    h.close()
    h = make()
    clock = []
    h.helper.create_subscription(Clock, '/clock', clock.append, RECORD_QOS)
    assert h.spin_until(lambda: len(clock) > 20)
    times = [m.clock.sec + 1e-9 * m.clock.nanosec for m in clock]
    assert all(b > a for a, b in zip(times, times[1:]))
    odom_times = {stamp(m) for m in h.odom}
    assert odom_times & set(times), '/clock is not the time of odom'
    period = 1.0 / h.node.get_parameter('publish_rate_hz').value
    ticks = np.diff(times) / period               # whole publish ticks (a loaded helper
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)   # may miss one)
    assert np.median(ticks) == pytest.approx(1.0)
