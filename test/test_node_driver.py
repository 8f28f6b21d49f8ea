"""
In-process tests of the driver node (vibrobot_ros.nodes.driver).

Each test gets its own rclpy context on this module's ROS_DOMAIN_ID, the driver
and a helper node in the same context (publishing /motor_command and
/joint_states, subscribing /motors/voltage_command and /diagnostics), spun by
one SingleThreadedExecutor with spin_once.  Discovery is waited on by
publisher/subscription counts, never by fixed sleeps.
"""

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: I100
from sensor_msgs.msg import JointState
from vibrobot_interfaces.msg import MotorCommand

from vibrobot_ros.analysis import omega_tip
from vibrobot_ros.nodes.common import DEFAULT_QOS, MOTOR_NAMES
from vibrobot_ros.nodes.driver import DriverNode
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, voltage_for_speed
from vibrobot_ros.physics.simulation import PlatformSimulator

RPM = 2.0 * math.pi / 60.0
PARAMS = load_params()
TIMEOUT = 10.0  # s, wall: discovery and waits
# The helper keeps every output message even when it spins late (a loaded machine).
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


class Harness:
    """The driver, a helper node and an executor in a private context."""

    def __init__(self, domain_id, **overrides):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = DriverNode(
            context=self.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.helper = rclpy.create_node('driver_test_helper', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.helper)
        self.outputs = []
        self.diagnostics = []
        self.command_pub = self.helper.create_publisher(MotorCommand, '/motor_command',
                                                        DEFAULT_QOS)
        self.joint_pub = self.helper.create_publisher(JointState, '/joint_states',
                                                      qos_profile_sensor_data)
        self.output_sub = self.helper.create_subscription(
            MotorCommand, '/motors/voltage_command', self.outputs.append, RECORD_QOS)
        self.diag_sub = self.helper.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, DEFAULT_QOS)
        assert self.spin_until(lambda: (
            self.command_pub.get_subscription_count() > 0
            and self.joint_pub.get_subscription_count() > 0
            and self.output_sub.get_publisher_count() > 0
            and self.diag_sub.get_publisher_count() > 0 and self.outputs)), 'no discovery'

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.helper.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout=TIMEOUT, every=None):
        """Spin until predicate() holds; call every() (e.g. a publisher) each 20 ms."""
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while time.monotonic() < deadline:
            if every is not None and time.monotonic() >= next_call:
                every()
                next_call = time.monotonic() + 0.02
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def spin_for(self, duration, every=None):
        self.spin_until(lambda: False, timeout=duration, every=every)

    def command(self, values, mode=MotorCommand.VOLTAGE, sin_term=None, cos_term=None):
        msg = MotorCommand(mode=mode)
        msg.value = values  # no field checks in Kilted: whatever the caller gives
        if sin_term is not None:
            msg.sin_term = sin_term
        if cos_term is not None:
            msg.cos_term = cos_term
        self.command_pub.publish(msg)

    def output(self):
        return np.array(self.outputs[-1].value)

    def wait_output(self, expected, every=None, atol=1e-9, timeout=TIMEOUT):
        expected = np.asarray(expected, dtype=float)
        return self.spin_until(lambda: np.allclose(self.output(), expected, atol=atol, rtol=0),
                               timeout=timeout, every=every)

    def last_status(self):
        assert self.diagnostics, 'no /diagnostics'
        (status,) = self.diagnostics[-1].status
        return status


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


def test_idle_output_is_zero_volts(make):
    h = make()
    msg = h.outputs[-1]
    assert msg.mode == MotorCommand.VOLTAGE
    np.testing.assert_array_equal(msg.value, 0.0)
    assert h.spin_until(lambda: h.diagnostics)
    status = h.last_status()
    assert status.level == DiagnosticStatus.OK and status.name == 'driver: motors'
    assert status.message == 'idle'


def test_voltage_command_passes_through_with_the_ramp(make):
    h = make()
    target = [-1.2, 0.0, 1.2]
    start = len(h.outputs)
    assert h.wait_output(target, every=lambda: h.command(target))
    # ramped at 20 V/s (stamps are the driver's clock)
    msgs = h.outputs[start:]
    ns = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in msgs])
    t = (ns - ns[0]) * 1e-9  # not float seconds since 1970: those resolve only 0.2 us
    v = np.array([m.value for m in msgs])
    rate = np.abs(np.diff(v, axis=0)).max(axis=1) / np.maximum(np.diff(t), 1e-9)
    assert np.max(rate) <= 20.0 * (1 + 1e-6), rate  # stamped with the control time
    # 60 ms of ramp: about 30 steps at 500 Hz (fewer if the loop skipped ticks)
    assert np.count_nonzero(np.abs(np.diff(v[:, 2])) > 0) >= 10, v[:, 2]
    assert h.node.controller.mode == 'voltage'
    assert not h.node.controller.last_report.any_clamped


def test_voltage_over_the_limit_is_clamped_and_reported(make):
    h = make(voltage_limit=1.2, ramp_rate_v_per_s=1000.0)
    command = [2.0, 0.0, -2.0]
    assert h.wait_output([1.2, 0.0, -1.2], every=lambda: h.command(command))
    assert h.spin_until(lambda: h.diagnostics and h.last_status().level == DiagnosticStatus.WARN)
    status = h.last_status()
    assert 'command clamped' in status.message and 'voltage limit 1.2 V' in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values['commands clamped'] != '0' and values['mode'] == 'voltage'


def test_omega_above_omega_tip_is_clamped(make):
    h = make()
    ask = 12000.0 * RPM
    h.command([-ask, 0.0, ask], mode=MotorCommand.OMEGA)
    assert h.spin_until(lambda: h.node.controller.mode == 'omega')
    limit = 0.97 * omega_tip(PARAMS.platform)
    np.testing.assert_allclose(h.node.controller.target, [-limit, 0.0, limit])
    report = h.node.controller.last_report
    assert report.pattern == 'translation' and 'omega_tip' in report.message


def test_bad_commands_are_rejected_and_the_last_output_kept(make):
    h = make(ramp_rate_v_per_s=1000.0, command_timeout_s=5.0)
    good = [1.0, 0.0, -1.0]
    assert h.wait_output(good, every=lambda: h.command(good))
    node = h.node
    rejected = node.rejected_count

    def bad(send, field):
        before = node.rejected_count
        send()
        assert h.spin_until(lambda: node.rejected_count > before), f'{field} not rejected'
        assert f"field '{field}" in node.last_rejection, node.last_rejection

    bad(lambda: h.command([math.nan, 0.0, 0.0]), 'value[0]')
    bad(lambda: h.command([0.0, 0.0, math.inf], mode=MotorCommand.OMEGA), 'value[2]')
    bad(lambda: h.command([1.0, 1.0, 1.0], mode=7), 'mode')
    # serialized messages with too few or too many bytes for float64[3]
    wire = serialize_message(MotorCommand(mode=MotorCommand.VOLTAGE, value=[0.1, 0.2, 0.3]))
    bad(lambda: h.command_pub.publish(wire[:-8]), 'value')
    bad(lambda: h.command_pub.publish(wire + bytes(16)), 'value')
    # what Kilted puts on the wire for a 2-entry value (it reads past the array)
    bad(lambda: node.motor_command_callback(serialize_message(
        MotorCommand(value=[0.5, 5e-324, 0.0]))), 'value[1]')
    # a message object whose array has the wrong length (no field checks in Kilted)
    bad(lambda: node.handle_motor_command(MotorCommand(value=[0.5, 0.5])), 'value')
    # angle-locked terms: finite, and only in VOLTAGE mode
    bad(lambda: h.command(good, sin_term=[0.0, math.nan, 0.0]), 'sin_term[1]')
    bad(lambda: h.command(good, cos_term=[0.0, 0.0, -math.inf]), 'cos_term[2]')
    bad(lambda: h.command([-900.0, 0.0, 900.0], mode=MotorCommand.OMEGA,
                          sin_term=[0.1, 0.0, 0.1]), 'sin_term')
    bad(lambda: node.motor_command_callback(serialize_message(
        MotorCommand(value=[0.5, 0.0, 0.0], sin_term=[0.1, 1e-310, 0.0]))), 'sin_term[1]')
    assert node.rejected_count == rejected + 11
    # still publishing the last safe output
    n = len(h.outputs)
    assert h.spin_until(lambda: len(h.outputs) > n + 20)
    np.testing.assert_allclose(h.output(), good)
    assert node.controller.mode == 'voltage'
    assert h.spin_until(lambda: h.diagnostics and 'rejected' in h.last_status().message)
    assert h.last_status().level == DiagnosticStatus.WARN
    # a valid message that follows is used
    assert h.wait_output([0.5, 0.0, 0.0], every=lambda: h.command([0.5, 0.0, 0.0]))


def test_watchdog_sets_zero_volts_after_the_timeout(make):
    h = make(command_timeout_s=0.3, ramp_rate_v_per_s=1000.0)
    h.command([1.0, -1.0, 0.0])
    assert h.wait_output([1.0, -1.0, 0.0])
    t_command = node_time = h.node.get_clock().now().nanoseconds * 1e-9
    assert h.wait_output([0.0, 0.0, 0.0], timeout=3.0)
    first_zero = stamp(h.outputs[-1])
    # the command arrived before t_command; the timeout counts from its arrival
    assert first_zero - node_time <= 0.3 + 0.1
    assert first_zero - t_command >= 0.3 - 0.1
    assert h.node.controller.watchdog_tripped
    assert h.spin_until(lambda: h.diagnostics and 'watchdog' in h.last_status().message)
    # a new command resumes
    assert h.wait_output([0.5, 0.0, 0.0], every=lambda: h.command([0.5, 0.0, 0.0]))


def joint_state(t, theta, omega, stamp_s=None):
    msg = JointState(name=list(MOTOR_NAMES), position=[float(v) for v in theta],
                     velocity=[float(v) for v in omega])
    s = t if stamp_s is None else stamp_s
    msg.header.stamp.sec = int(s)
    msg.header.stamp.nanosec = int(round((s - int(s)) * 1e9))
    return msg


def test_omega_closed_loop_through_topics(make):
    # The test plays the plant: PlatformSimulator driven by /motors/voltage_command
    # (advanced by the wall time between commands), publishing /joint_states.
    h = make(command_timeout_s=5.0)
    sim = PlatformSimulator(PARAMS)
    sim.set_voltages((0.0, 0.0, 0.0))
    w = 10218.0 * RPM
    t0 = time.monotonic()
    log = []

    def plant(msg):
        sim.set_voltages(np.array(msg.value), np.array(msg.sin_term),
                         np.array(msg.cos_term))
        sim.advance_to(min(time.monotonic() - t0, sim.t + 0.02))
        log.append((sim.t, sim.motor_angles))
        h.joint_pub.publish(joint_state(sim.t, sim.motor_angles, sim.motor_speeds,
                                        stamp_s=1000.0 + sim.t))
    h.helper.create_subscription(MotorCommand, '/motors/voltage_command', plant, DEFAULT_QOS)
    h.command([-w, 0.0, w], mode=MotorCommand.OMEGA)
    assert h.spin_until(lambda: sim.t > 1.0, timeout=20.0)
    avg = h.node.controller.average_speed
    np.testing.assert_allclose(np.abs(avg[[0, 2]]), w, rtol=0.01)
    assert avg[1] == 0.0
    assert h.node.controller.feedback_active
    # the plant's own average speed over its last 0.2 s
    t = np.array([x[0] for x in log])
    th = np.array([x[1] for x in log])
    sel = t > t[-1] - 0.2
    speed = (th[sel][-1] - th[sel][0]) / (t[sel][-1] - t[sel][0])
    np.testing.assert_allclose(np.abs(speed[[0, 2]]), w, rtol=0.01)
    np.testing.assert_allclose(np.abs(h.output()[[0, 2]]), voltage_for_speed(PARAMS.motor, w),
                               rtol=0.02)
    # the output carries the gravity compensation: (R/k_T) m g r, or what the 1.5 V
    # limit leaves of it (Eq. 11); motor E, commanded 0, gets none
    last = h.outputs[-1]
    room = 1.5 - np.abs(np.array(last.value))
    np.testing.assert_allclose(np.array(last.sin_term)[[0, 2]], np.minimum(
        gravity_compensation_voltage(PARAMS), room[[0, 2]]), rtol=1e-9)
    assert last.sin_term[1] == 0.0 and not np.any(last.cos_term)


def test_voltage_command_angle_terms_reach_the_output(make):
    h = make(ramp_rate_v_per_s=1000.0, command_timeout_s=5.0)

    def send():
        h.command([1.0, 0.0, -1.0], sin_term=[0.1, 0.0, 0.2], cos_term=[0.0, 0.05, 0.0])
    assert h.spin_until(lambda: h.outputs and np.allclose(h.outputs[-1].sin_term,
                                                          [0.1, 0.0, 0.2]), every=send)
    np.testing.assert_allclose(h.outputs[-1].cos_term, [0.0, 0.05, 0.0])
    np.testing.assert_allclose(h.output(), [1.0, 0.0, -1.0])


def test_fake_joint_states_feed_the_speed_loop(make):
    h = make(command_timeout_s=5.0, ramp_rate_v_per_s=1000.0)
    w = 800.0
    v_ff = voltage_for_speed(PARAMS.motor, w)
    state = {'t': 0.0, 'theta': 0.0, 'wall': time.monotonic()}

    def publish(speed):
        def send():  # motor D at a constant speed, its angle continuous
            now = time.monotonic()
            state['t'] += now - state['wall']
            state['theta'] += speed * (now - state['wall'])
            state['wall'] = now
            h.joint_pub.publish(joint_state(state['t'], [state['theta'], 0.0, 0.0],
                                            [speed, 0.0, 0.0]))
            h.command([w, 0.0, 0.0], mode=MotorCommand.OMEGA)
        return send
    # measured on target: output is the feed-forward voltage
    assert h.spin_until(lambda: h.node.controller.feedback_active, every=publish(w))
    h.spin_for(0.3, every=publish(w))
    assert h.output()[0] == pytest.approx(v_ff, abs=2e-3)
    # measured 2 % slow: P and I push the voltage up
    h.spin_for(0.3, every=publish(0.98 * w))
    assert h.output()[0] > v_ff + 0.02
    np.testing.assert_allclose(h.node.controller.average_speed[0], 0.98 * w, rtol=1e-6)


def test_angle_stop_goes_out_and_the_driver_holds_0v_once_it_sees_the_angle(make):
    # The planner's OMEGA command carries an angle stop: every output carries it (the board
    # applies it); once /joint_states shows the angle reached the driver holds 0 V as well,
    # for as long as the commands carry that stop, and a new stop starts from 0 V, not
    # from the running voltage.
    h = make(command_timeout_s=5.0, ramp_rate_v_per_s=1000.0)
    w = 800.0
    state = {'t': 0.0, 'theta': 0.0, 'wall': time.monotonic(), 'stop': 30.0}

    def send():   # motor F at a constant speed; the command stops it at 'stop' rad
        now = time.monotonic()
        state['t'] += now - state['wall']
        state['theta'] += w * (now - state['wall'])
        state['wall'] = now
        h.joint_pub.publish(joint_state(state['t'], [0.0, 0.0, state['theta']],
                                        [0.0, 0.0, w]))
        msg = MotorCommand(mode=MotorCommand.OMEGA, value=[0.0, 0.0, w],
                           stop_sense=MotorCommand.STOP_CCW, stop_motor=2,
                           stop_angle=state['stop'])
        h.command_pub.publish(msg)
    assert h.spin_until(lambda: h.output()[2] > 0.1, every=send)
    out = h.outputs[-1]
    assert (out.stop_sense, out.stop_motor, out.stop_angle) == (1, 2, 30.0)
    # the motor passes 30 rad after ~37 ms; the board would cut it there, and so does
    # the driver once it sees it
    assert h.spin_until(lambda: state['theta'] > 30.0 and h.output()[2] == 0.0, every=send)
    h.spin_for(0.2, every=send)
    assert h.output()[2] == 0.0 and h.outputs[-1].stop_angle == 30.0
    assert h.node.controller.mode == 'idle'
    h.node._publish_diagnostics()
    assert h.spin_until(lambda: h.diagnostics and any(
        kv.key == 'angle stop' and 'reached' in kv.value
        for kv in h.diagnostics[-1].status[0].values))
    # a new stop further on: the output starts again from 0 V at the ramp rate
    state['stop'] = state['theta'] + 1000.0
    n = len(h.outputs)
    assert h.spin_until(lambda: h.output()[2] > 0.1, every=send)
    ramp = [m.value[2] for m in h.outputs[n:]]
    assert ramp[0] < 0.05          # 1000 V/s over one 2 ms period from 0 V
    # bad stops are refused by field name; the last good command stays in force
    rejected = h.node.rejected_count
    for field, value in (('stop_sense', 2), ('stop_motor', 3), ('stop_angle', math.nan)):
        bad = MotorCommand(mode=MotorCommand.OMEGA, value=[0.0, 0.0, w], stop_sense=1)
        setattr(bad, field, value)
        h.node.handle_motor_command(bad)
        assert f"'{field}'" in h.node.last_rejection
    assert h.node.rejected_count == rejected + 3
    assert h.outputs[-1].stop_angle == state['stop']


def test_bad_joint_states_are_ignored(make):
    h = make(command_timeout_s=5.0)
    h.command([800.0, 0.0, 0.0], mode=MotorCommand.OMEGA)
    assert h.spin_until(lambda: h.node.controller.mode == 'omega')
    bad = [
        JointState(name=['motor_d', 'motor_e'], position=[0.0, 0.0], velocity=[0.0, 0.0]),
        JointState(name=list(MOTOR_NAMES), position=[0.0, math.nan, 0.0]),
        JointState(name=list(MOTOR_NAMES), position=[0.0, 0.0], velocity=[1.0, 1.0, 1.0]),
        JointState(name=list(MOTOR_NAMES)),
    ]
    for msg in bad:
        h.joint_pub.publish(msg)
    h.spin_for(0.2, every=lambda: h.command([800.0, 0.0, 0.0], mode=MotorCommand.OMEGA))
    assert h.node.joint_sample is None
    assert not h.node.controller.feedback_active
    assert h.spin_until(lambda: h.diagnostics and 'feed-forward only' in h.last_status().message)
    # a good one in a different order of names is used
    msg = JointState(name=['motor_f', 'motor_d', 'motor_e'], position=[3.0, 1.0, 2.0],
                     velocity=[0.0, 800.0, 0.0])
    h.joint_pub.publish(msg)
    assert h.spin_until(lambda: h.node.joint_sample is not None)
    np.testing.assert_allclose(h.node.joint_sample[2], [1.0, 2.0, 3.0])


@pytest.mark.parametrize('name, value, why', [
    ('voltage_limit', 5.0, 'range'),
    ('speed_margin', -0.1, 'range'),
    ('ramp_rate_v_per_s', 0.0, 'range'),
    ('command_timeout_s', 0.002, 'two control periods'),
    ('control_rate_hz', 100.0, 'read-only'),
    ('voltage_limit', 'high', 'type'),
    ('mu', 0.0, "'mu'"),
    ('a', 0.5, 'range'),
])
def test_invalid_parameter_sets_are_refused(make, name, value, why):
    h = make()
    before = h.node.get_parameter(name).value
    (result,) = h.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert why.lower() in result.reason.lower() or why == 'type', result.reason
    assert h.node.get_parameter(name).value == before
    assert h.node.controller.config.voltage_limit == 1.5


def test_valid_parameter_sets_apply_at_run_time(make):
    h = make()
    results = h.node.set_parameters([Parameter('voltage_limit', value=1.0),
                                     Parameter('speed_margin', value=0.1),
                                     Parameter('command_timeout_s', value=2.0)])
    assert all(r.successful for r in results)
    config = h.node.controller.config
    assert (config.voltage_limit, config.speed_margin, config.command_timeout) == (1.0, 0.1, 2.0)
    (result,) = h.node.set_parameters([Parameter('M', value=0.2)])  # heavier platform
    assert result.successful
    assert h.node.controller.params.platform.M == 0.2
    assert h.node.controller.omega_tip > omega_tip(PARAMS.platform)
    assert h.wait_output([1.0, 0.0, -1.0], every=lambda: h.command([3.0, 0.0, -3.0]))


@pytest.mark.parametrize('override, error', [
    (('voltage_limit', 9.0), ParameterException),
    (('command_timeout_s', 0.003), ValueError),
    (('a', 0.4), ParameterException),
])
def test_invalid_start_parameters_raise(ros_domain_id, override, error):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        with pytest.raises(error):
            DriverNode(context=context,
                       parameter_overrides=[Parameter(override[0], value=override[1])])
    finally:
        rclpy.try_shutdown(context=context)
