"""
In-process tests of the simulator node (vibrobot_ros.nodes.simulator).

Each test gets its own rclpy context on this module's ROS_DOMAIN_ID, the node
(real_time_factor 0: as fast as possible) and a helper node in the same
context, spun by one SingleThreadedExecutor.  Discovery is waited on by
subscription counts and wait_for_service, never by fixed sleeps.
"""

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from nav_msgs.msg import Odometry  # noqa: I100 -- ROS message packages after rclpy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import LegForces, MotorCommand
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.analysis import omega_tip, x_total
from vibrobot_ros.nodes.common import DEFAULT_QOS, RANGE_HIGH_FINITE
from vibrobot_ros.nodes.simulator import SimulatorNode
from vibrobot_ros.params import load_params, PARAMETER_SCHEMA
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed

RPM = 2.0 * math.pi / 60.0
W = 10218.0 * RPM           # the paper's locomotion example (Sec. 7.2)
PARAMS = load_params()
TIMEOUT = 10.0              # s, wall: discovery and waits


class Harness:
    """The simulator node, a helper node and an executor in a private context."""

    def __init__(self, **overrides):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        settings = {'real_time_factor': 0.0, 'command_timeout_s': 0.0}
        settings.update(overrides)
        self.node = SimulatorNode(
            context=self.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in settings.items()])
        self.helper = rclpy.create_node('sim_test_helper', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.helper)
        self.received = {}
        self.command_pub = self.helper.create_publisher(
            MotorCommand, '/motors/voltage_command', DEFAULT_QOS)

    def close(self):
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

    def subscribe(self, topic, msg_type, keep=20000):
        store = self.received.setdefault(topic, [])

        def callback(msg):
            store.append(msg)
            if len(store) > keep:
                del store[:len(store) - keep]
        self.helper.create_subscription(msg_type, topic, callback, DEFAULT_QOS)
        publisher_count = self.helper.count_publishers
        assert self.spin_until(lambda: publisher_count(topic) > 0 and store), \
            f'no {topic} messages'
        return store

    def wait_for_command_subscriber(self):
        assert self.spin_until(lambda: self.command_pub.get_subscription_count() > 0)

    def command(self, values, mode=MotorCommand.OMEGA):
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        self.command_pub.publish(msg)

    def wait_sim_time(self, store, t, timeout=TIMEOUT):
        assert self.spin_until(lambda: store and stamp(store[-1]) >= t, timeout), \
            f'simulation time did not reach {t} s'

    def call(self, srv_type, name, request):
        client = self.helper.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT), f'{name} not available'
        future = client.call_async(request)
        assert self.spin_until(future.done), f'{name} did not answer'
        return future.result()


def stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.fixture
def make(ros_domain_id):
    made = []

    def factory(**overrides):
        harness = Harness(**overrides)
        made.append(harness)
        return harness
    yield factory
    for harness in made:
        harness.close()


def test_parameters_declared_with_descriptors(make):
    h = make()
    node = h.node
    for key, spec in PARAMETER_SCHEMA.items():
        desc = node.describe_parameter(key)
        assert not desc.read_only
        assert spec.unit in desc.description
        (rng,) = desc.floating_point_range
        assert rng.from_value == spec.low
        assert rng.to_value == (spec.high if math.isfinite(spec.high) else RANGE_HIGH_FINITE)
        assert node.get_parameter(key).value == pytest.approx(PARAMS.as_dict()[key])
    expected = {'publish_rate_hz': 1000.0, 'real_time_factor': 0.0, 'command_timeout_s': 0.0,
                'tf_rate_hz': None, 'leg_forces_rate_hz': None}
    for name, value in expected.items():
        desc = node.describe_parameter(name)
        assert desc.floating_point_range, name
        assert desc.description
        if value is not None:
            assert node.get_parameter(name).value == value
    assert node.get_parameter('motor_input').value == 'voltage'
    assert node.get_parameter('publish_clock').value is False
    assert node.get_parameter('steps_per_cycle').value == 24
    assert list(node.get_parameter('initial_pose').value) == [0.0, 0.0, 0.0]
    for name in ('initial_pose', 'publish_clock', 'steps_per_cycle'):
        assert node.describe_parameter(name).read_only
    assert 'omega' in node.describe_parameter('motor_input').additional_constraints


@pytest.mark.parametrize('name, value', [
    ('mu', -1.0), ('a', 0.5), ('mu', math.nan), ('g', math.inf), ('M', 0.0),
    ('motor_input', 'bogus'), ('publish_rate_hz', 0.0), ('real_time_factor', math.nan),
    ('mu', 'high'),
])
def test_invalid_set_refused_with_reason(make, name, value):
    h = make()
    odom = h.subscribe('/odom', Odometry)
    before = h.node.get_parameter(name).value
    (result,) = h.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert result.reason
    assert h.node.get_parameter(name).value == before
    assert h.node._sim.params == PARAMS
    # still running
    t = stamp(odom[-1])
    h.wait_sim_time(odom, t + 0.01)


def test_open_bound_refused_by_the_core_check(make):
    h = make()
    (result,) = h.node.set_parameters([Parameter('M', value=0.0)])
    assert not result.successful and "'M'" in result.reason


def test_omega_locomotion_joint_states_leg_forces_and_live_parameters(make):
    h = make(motor_input='omega')
    odom = h.subscribe('/odom', Odometry)
    joints = h.subscribe('/joint_states', JointState)
    legs = h.subscribe('/leg_forces', LegForces)
    tf = h.subscribe('/tf', TFMessage)
    h.wait_for_command_subscriber()
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: joints and joints[-1].velocity[2] == W)
    t0 = stamp(joints[-1])
    h.wait_sim_time(odom, t0 + 1.1)

    # /odom: along +x at x_total per revolution (least-squares slope after 0.1 s)
    samples = np.array([(stamp(m), m.pose.pose.position.x, m.pose.pose.position.y)
                        for m in odom if t0 + 0.1 <= stamp(m) <= t0 + 1.1])
    assert len(samples) > 50
    slope = np.polyfit(samples[:, 0], samples[:, 1], 1)[0]
    expected = x_total(PARAMS.platform, W) * W / (2.0 * math.pi)
    assert slope == pytest.approx(expected, rel=0.05)
    assert np.max(np.abs(samples[:, 2])) < 1e-3 * np.ptp(samples[:, 1])
    last = odom[-1]
    assert last.header.frame_id == 'odom' and last.child_frame_id == 'base_link'
    assert last.twist.twist.linear.x != 0.0
    assert tf[-1].transforms[0].child_frame_id == 'base_link'

    # /joint_states: names, speeds, angles advance at omega
    js = [m for m in joints if stamp(m) >= t0 + 0.1]
    assert js[-1].name == ['motor_d', 'motor_e', 'motor_f']
    np.testing.assert_allclose(js[-1].velocity, [-W, 0.0, W], rtol=1e-12)
    dt = stamp(js[-1]) - stamp(js[0])
    dtheta = np.subtract(js[-1].position, js[0].position)
    np.testing.assert_allclose(dtheta, [-W * dt, 0.0, W * dt], rtol=1e-6, atol=1e-9)
    assert all(len(m.effort) == 3 and all(math.isfinite(e) for e in m.effort) for m in js)

    # /leg_forces: normal forces carry the weight and the vertical motor loads
    p = PARAMS.platform
    angles = {stamp(m): m for m in joints}
    checked = 0
    for msg in legs:
        j = angles.get(stamp(msg))
        if j is None or stamp(msg) < t0 + 0.1:
            continue
        vertical = sum(p.m * p.r * w ** 2 * math.cos(th) for w, th in zip(j.velocity, j.position))
        assert sum(msg.normal) == pytest.approx(p.weight + vertical, rel=1e-9)
        checked += 1
    assert checked > 5
    assert legs[-1].mode == 'locomotion'
    assert legs[-1].state in (LegForces.STATE_SLIDING, LegForces.STATE_STUCK,
                              LegForces.STATE_PIVOT_A, LegForces.STATE_PIVOT_B,
                              LegForces.STATE_PIVOT_C)
    assert len(legs[-1].friction) == 3 and legs[-1].header.frame_id == 'base_link'

    # a valid set of a physical parameter applies without resetting the state
    x_before = odom[-1].pose.pose.position.x
    (result,) = h.node.set_parameters([Parameter('mu', value=0.45)])
    assert result.successful, result.reason
    assert h.node._sim.params.platform.mu == 0.45
    t1 = stamp(odom[-1])
    h.wait_sim_time(odom, t1 + 0.05)
    assert odom[-1].pose.pose.position.x > x_before > 0.0


def test_voltage_input_spins_motors_up_to_nominal_speed(make):
    h = make()  # motor_input voltage (the driver's form)
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    h.command((-1.4, 0.0, 1.4), mode=MotorCommand.VOLTAGE)
    assert h.spin_until(lambda: joints[-1].velocity[2] > 1.0)
    h.wait_sim_time(joints, stamp(joints[-1]) + 0.4)  # 10 mechanical time constants
    speed = np.mean([m.velocity[2] for m in joints[-20:]])
    assert speed == pytest.approx(10000.0 * RPM, rel=0.05)  # Table 1: 10,000 rpm at 1.4 V
    assert joints[-1].velocity[0] < 0 and joints[-1].velocity[1] == 0.0


def test_voltage_angle_terms_apply_as_the_board_applies_them(make):
    # The driver's gravity compensation, sin_term = (R/k_T) m g r: Eq. 11's gravity
    # torque cancels and the speed within a revolution is flat.  Bad terms are refused.
    h = make()
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    vg = gravity_compensation_voltage(PARAMS)
    msg = MotorCommand(mode=MotorCommand.VOLTAGE, value=[0.0, 0.0, 1.3],
                       sin_term=[0.0, 0.0, vg])
    h.command_pub.publish(msg)
    assert h.spin_until(lambda: joints and joints[-1].velocity[2] > 1.0)
    h.wait_sim_time(joints, stamp(joints[-1]) + 0.5)
    sin_term, cos_term = h.node._sim.angle_terms
    np.testing.assert_allclose(sin_term, [0.0, 0.0, vg])
    speeds = np.array([m.velocity[2] for m in joints[-60:]])     # 1 kHz: ~9 revolutions
    w = steady_state_speed(PARAMS.motor, 1.3)
    assert np.ptp(speeds) / 2.0 / w < 2e-4
    # effort: k_T i at the applied voltage 1.3 + vg sin(theta) (Eq. 10)
    last = joints[-1]
    volts = 1.3 + vg * math.sin(last.position[2])
    assert last.effort[2] == pytest.approx(
        PARAMS.motor.k_T * (volts - PARAMS.motor.k_T * last.velocity[2]) / PARAMS.motor.R,
        rel=1e-9)
    rejected = h.node._rejected
    for field, bad in (('sin_term', [math.nan, 0.0, 0.0]), ('cos_term', [0.0, 30.0, 0.0])):
        msg = MotorCommand(mode=MotorCommand.VOLTAGE, value=[0.0, 0.0, 1.3])
        setattr(msg, field, bad)
        h.node.voltage_command_callback(msg)
    assert h.node._rejected == rejected + 2
    np.testing.assert_allclose(h.node._sim.angle_terms[0], [0.0, 0.0, vg])


def test_angle_stop_holds_the_motors_at_the_angle_until_another_stop(make):
    # MotorCommand's angle stop, as a board applies it: the motors run on the driver's
    # repeated command until motor F reaches the angle, then 0 V for as long as the
    # commands carry that stop; an invalid stop is refused by field name.
    h = make()
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    run = MotorCommand(mode=MotorCommand.VOLTAGE, value=[-1.3, 0.0, 1.3])
    h.command_pub.publish(run)
    assert h.spin_until(lambda: joints[-1].velocity[2] > 500.0)
    stop = joints[-1].position[2] + 2.0 * math.pi * 20.0
    run.stop_sense, run.stop_motor, run.stop_angle = MotorCommand.STOP_CCW, 2, stop
    latched = []
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline and len(latched) < 100:
        h.command_pub.publish(run)            # as the driver repeats it
        h.executor.spin_once(timeout_sec=0.002)
        if h.node._sim.angle_stop_latched:
            latched.append(joints[-1])
    assert len(latched) == 100
    assert h.spin_until(lambda: joints[-1].velocity[2] == 0.0)
    assert joints[-1].position[2] > stop       # spun down past the angle, then stuck
    assert joints[-1].position[2] - stop < 2.0 * math.pi * 3.0
    np.testing.assert_array_equal(h.node._sim.inputs, [0.0, 0.0, 0.0])
    rejected = h.node._rejected
    for field, value in (('stop_sense', 3), ('stop_motor', 4), ('stop_angle', math.inf)):
        bad = MotorCommand(mode=MotorCommand.VOLTAGE, value=[0.0, 0.0, 1.3], stop_sense=1)
        setattr(bad, field, value)
        h.node.voltage_command_callback(bad)
    assert h.node._rejected == rejected + 3
    assert h.node._sim.angle_stop[2] == stop
    run.stop_sense = MotorCommand.STOP_NONE   # released: the motors run again
    h.command_pub.publish(run)
    assert h.spin_until(lambda: joints[-1].velocity[2] > 500.0)


def test_reset_returns_to_pose_with_motors_stopped(make):
    h = make(motor_input='omega')
    odom = h.subscribe('/odom', Odometry)
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: odom[-1].pose.pose.position.x > 1e-5)
    t_before = stamp(odom[-1])
    response = h.call(Reset, '/simulator/reset', Reset.Request(x=0.01, y=-0.02, psi=0.5))
    assert response.success, response.message
    n = len(odom)
    h.wait_sim_time(odom, stamp(odom[-1]) + 0.05)
    after = [m for m in odom[n:] if stamp(m) > t_before]
    assert after, 'no odom after the reset'
    for msg in after[-5:]:
        pos, ori = msg.pose.pose.position, msg.pose.pose.orientation
        assert (pos.x, pos.y) == pytest.approx((0.01, -0.02), abs=1e-15)
        assert 2.0 * math.atan2(ori.z, ori.w) == pytest.approx(0.5, abs=1e-12)
        assert msg.twist.twist.linear.x == 0.0
    assert joints[-1].velocity.tolist() == [0.0, 0.0, 0.0]
    stamps = [stamp(m) for m in odom]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'time went backwards at reset'
    bad = h.call(Reset, '/simulator/reset', Reset.Request(x=math.nan))
    assert not bad.success and 'finite' in bad.message


def test_pause_stops_sim_time(make):
    h = make()
    odom = h.subscribe('/odom', Odometry)
    response = h.call(SetBool, '/simulator/pause', SetBool.Request(data=True))
    assert response.success
    t_paused = h.node.sim_time
    n = len(odom)
    h.spin_until(lambda: False, timeout=0.3)
    assert h.node.sim_time == t_paused
    assert all(stamp(m) <= t_paused for m in odom[n:])
    assert h.call(SetBool, '/simulator/pause', SetBool.Request(data=False)).success
    h.wait_sim_time(odom, t_paused + 0.05)


def test_tipping_above_omega_tip(make):
    h = make(motor_input='omega')
    odom = h.subscribe('/odom', Odometry)
    legs = h.subscribe('/leg_forces', LegForces)
    h.wait_for_command_subscriber()
    w = 1.07 * omega_tip(PARAMS.platform)
    h.command((-w, 0.0, w))
    assert h.spin_until(lambda: legs[-1].state == LegForces.STATE_TIPPED)
    assert h.spin_until(lambda: legs[-1].mode == 'tipping')
    t_tip = stamp(legs[-1])
    h.wait_sim_time(odom, t_tip + 0.05)
    after = [m for m in odom if stamp(m) >= t_tip]
    poses = {(m.pose.pose.position.x, m.pose.pose.position.y) for m in after}
    assert len(after) > 5 and len(poses) == 1, 'odom not frozen after tipping'
    assert h.node._sim.motor_speeds[2] == w  # motors keep spinning
    assert h.call(Reset, '/simulator/reset', Reset.Request()).success
    assert h.spin_until(lambda: legs[-1].state != LegForces.STATE_TIPPED
                        and legs[-1].mode == 'static')


def test_bad_commands_rejected_node_keeps_publishing(make):
    h = make(motor_input='omega')
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    bad = [MotorCommand(mode=7), MotorCommand(mode=MotorCommand.VOLTAGE)]
    bad.append(MotorCommand(mode=MotorCommand.OMEGA))
    bad[-1].value[1] = math.nan
    bad.append(MotorCommand(mode=MotorCommand.OMEGA))
    bad[-1].value[0] = 1e9  # beyond the speed limit
    bad.append(MotorCommand(mode=MotorCommand.OMEGA))
    bad[-1].value[2] = 4.65e-310  # subnormal: what a short array usually turns into
    for msg in bad:
        h.command_pub.publish(msg)
    assert h.spin_until(lambda: h.node._rejected >= len(bad))
    # A wrong-length value (Kilted does not check fields) sent over DDS: a float64[3]
    # has no length on the wire, so what arrives depends on the sender's memory; and
    # truncated raw CDR bytes, which never reach the callback.  Delivered directly,
    # the wrong length is rejected.
    short = MotorCommand(mode=MotorCommand.OMEGA)
    short.value = [1.0, 2.0]
    h.command_pub.publish(short)
    h.command_pub.publish(serialize_message(MotorCommand(mode=MotorCommand.OMEGA))[:-12])
    rejected = h.node._rejected
    h.node.voltage_command_callback(short)
    assert h.node._rejected == rejected + 1
    long = MotorCommand(mode=MotorCommand.OMEGA)
    long.value = [1.0, 2.0, 3.0, 4.0]
    h.node.voltage_command_callback(long)
    assert h.node._rejected == rejected + 2
    # still publishing, and a good command still works
    h.wait_sim_time(joints, stamp(joints[-1]) + 0.05)
    assert all(math.isfinite(v) for v in joints[-1].velocity)
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: joints[-1].velocity.tolist() == [-W, 0.0, W])


def test_bytes_that_do_not_decode_are_rejected_and_the_node_runs_on(make):
    # Truncated CDR (a careless or broken publisher) used to raise inside the executor
    # when a field did not convert, which stopped the simulator; it is now taken raw and
    # rejected with the reason.
    h = make(motor_input='omega')
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    rejected = h.node._rejected
    whole = serialize_message(MotorCommand(mode=MotorCommand.OMEGA, stop_sense=1))
    for cut in (4, 9, 12, 30):
        h.command_pub.publish(whole[:-cut])
    assert h.spin_until(lambda: h.node._rejected >= rejected + 4)
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: joints[-1].velocity.tolist() == [-W, 0.0, W])


def test_watchdog_stops_motors(make):
    h = make(motor_input='omega', command_timeout_s=0.2)
    joints = h.subscribe('/joint_states', JointState)
    h.wait_for_command_subscriber()
    h.command((-W, 0.0, W))
    assert h.spin_until(lambda: joints[-1].velocity[2] == W)
    t_on = min(stamp(m) for m in joints if m.velocity[2] == W)
    assert h.spin_until(lambda: joints[-1].velocity[2] == 0.0)
    t_off = min(stamp(m) for m in joints if m.velocity[2] == 0.0 and stamp(m) > t_on)
    assert t_off - t_on == pytest.approx(0.2, abs=0.02)


def test_closed_orbit_and_static_modes(make):
    h = make(motor_input='omega')
    legs = h.subscribe('/leg_forces', LegForces)
    h.wait_for_command_subscriber()
    assert legs[-1].mode == 'static'
    w = 9400.0 * RPM
    h.command((-w, 0.0, w))
    assert h.spin_until(lambda: legs[-1].mode == 'closed_orbit')
    h.command((0.0, 0.0, 0.0))
    assert h.spin_until(lambda: legs[-1].mode == 'static')
