"""
System test: simulator, driver and planner as three processes, the way a user runs them.

The simulator takes voltages (its default), the driver tracks the planner's
OMEGA commands, and the planner runs paths open loop (Sec. 8), timing the
steps by the motors' revolutions from /joint_states.  A test-side node sends
/follow_path goals and /cmd_step requests and reads /odom, all over DDS on
localhost on this module's ROS_DOMAIN_ID.  Checks (issue 4): 100 um along +x
in 1 um steps ends within 5 % of the target; a 2 mrad rotation within 5 %;
cancel stops the motors within one control period and the platform with
them; a /cmd_step of 50 cycles moves by 50 steps +-5 %; a step in no
primitive direction, an unplannable goal, and a preempted goal are refused
or aborted with the reason while every node keeps running; the opt-in pose
corrections make up for a step model that is 5-8 % off.
"""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.action import ActionClient
from rclpy.parameter import Parameter

from action_msgs.msg import GoalStatus  # noqa: I100 -- ROS messages after rclpy
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from system_client import stamp_s, stop_process, SystemClient
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import MotorCommand, PathSegment, StepCommand
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.analysis.cycle import x_total
from vibrobot_ros.analysis.inverse import inverse_step, locomotion_range
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.nodes.planner import PLANNER_SPEED_MARGIN
from vibrobot_ros.params import load_params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
PARAMS = load_params(CONFIG)
DISCOVERY_TIMEOUT = 40.0
CONTROL_PERIOD = 1.0 / 50.0   # the planner's default control_rate_hz


class Client(SystemClient):
    """FollowPath client, /cmd_step publisher, /motor_command and /joint_states monitor."""

    def __init__(self):
        super().__init__('planner_test_client')
        self.action = ActionClient(self.node, FollowPath, '/follow_path')
        self.step_pub = self.node.create_publisher(StepCommand, '/cmd_step', DEFAULT_QOS)
        self.reset_client = self.node.create_client(Reset, '/simulator/reset')
        self.commands = []   # (receive wall time, values) of /motor_command
        self.speeds = []     # (sim time, |omega| max)
        self.psi = []        # (sim time, psi)
        self.node.create_subscription(
            MotorCommand, '/motor_command',
            lambda m: self.commands.append((time.monotonic(), tuple(m.value))), DEFAULT_QOS)
        self.node.create_subscription(JointState, '/joint_states', self._joints, DEFAULT_QOS)

    def _joints(self, msg):
        self.speeds.append((stamp_s(msg.header.stamp), float(np.max(np.abs(msg.velocity)))))

    def _odom(self, msg):
        super()._odom(msg)
        q = msg.pose.pose.orientation
        self.psi.append(2.0 * math.atan2(q.z, q.w))

    def pose(self):
        """Newest (x, y, psi)."""
        t, x, y = self.odom[-1]
        return x, y, self.psi[-1]

    def reset(self):
        """Reset the simulator to rest at the origin (motors stopped, phases 0)."""
        assert self.reset_client.wait_for_service(timeout_sec=10.0)
        future = self.reset_client.call_async(Reset.Request())
        assert self.spin_until(future.done, 10.0) and future.result().success
        n = len(self.odom)
        assert self.spin_until(lambda: len(self.odom) > n + 20, 10.0)

    def motors_at_rest(self, seconds=0.2):
        """Spin until the motors have been below 1 rad/s for ``seconds`` of sim time."""
        def rest():
            if not self.speeds:
                return False
            t_end = self.speeds[-1][0]
            recent = [w for t, w in self.speeds if t >= t_end - seconds]
            return (self.speeds[-1][0] - self.speeds[0][0] > seconds
                    and max(recent) < 1.0 and len(recent) > 10)
        assert self.spin_until(rest, 30.0), 'the motors did not stop'

    def send_goal(self, segments, max_step=0.0, feedback=None):
        """Send a FollowPath goal; return its goal handle (accepted)."""
        goal = FollowPath.Goal(max_step=max_step)
        goal.segments = segments
        future = self.action.send_goal_async(goal, feedback_callback=feedback)
        assert self.spin_until(future.done, 10.0)
        handle = future.result()
        assert handle.accepted
        return handle

    def set_parameters(self, node, **values):
        """Set parameters of another node through its set_parameters service; assert success."""
        client = self.node.create_client(SetParameters, f'/{node}/set_parameters')
        try:
            assert client.wait_for_service(timeout_sec=10.0)
            request = SetParameters.Request(
                parameters=[Parameter(name, value=v).to_parameter_msg()
                            for name, v in values.items()])
            future = client.call_async(request)
            assert self.spin_until(future.done, 10.0)
            results = future.result().results
            assert all(r.successful for r in results), [r.reason for r in results]
        finally:
            self.node.destroy_client(client)

    def result(self, handle, timeout=90.0):
        """Wait for the result of a goal; return (status, result)."""
        future = handle.get_result_async()
        assert self.spin_until(future.done, timeout), 'no result'
        return future.result().status, future.result().result


def _start(name, args, env, log_dir):
    exe = os.path.join(BIN, name)
    assert os.access(exe, os.X_OK), f'{exe} missing: run scripts/setup.sh'
    log = open(log_dir / f'{name}.log', 'w')
    return subprocess.Popen([exe, '--ros-args', *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT), log


@pytest.fixture(scope='module')
def graph(ros_env, tmp_path_factory):
    """Start simulator, driver and planner; yield (processes, client, log dir)."""
    logs = tmp_path_factory.mktemp('planner')
    procs = {}
    files = []
    for name in ('vibrobot-simulator', 'vibrobot-driver', 'vibrobot-planner'):
        proc, log = _start(name, ['--params-file', CONFIG], ros_env(), logs)
        procs[name] = proc
        files.append(log)
    client = Client()
    try:
        ok = client.spin_until(lambda: client.action.server_is_ready() and
                               len(client.odom) > 10 and
                               client.step_pub.get_subscription_count() > 0,
                               DISCOVERY_TIMEOUT)
        assert ok, f'no discovery: logs in {logs}'
        yield procs, client, logs
    finally:
        client.close()
        codes = {name: stop_process(proc) for name, proc in reversed(list(procs.items()))}
        for log in files:
            log.close()
        for name, code in codes.items():
            assert code == 0, (logs / f'{name}.log').read_text()[-3000:]


def _alive(procs):
    return all(p.poll() is None for p in procs.values())


def test_follow_path_100um_in_1um_steps_ends_within_5_percent(graph):
    procs, client, logs = graph
    client.reset()
    start = client.pose()
    feedback = []
    handle = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=100e-6,
                                           direction=0.0, step_size=1e-6)],
                              feedback=lambda m: feedback.append(m.feedback))
    status, result = client.result(handle)
    client.motors_at_rest()
    end = client.pose()
    dx, dy = end[0] - start[0], end[1] - start[1]
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert dx == pytest.approx(100e-6, rel=0.05), result.message
    assert abs(dy) < 2e-6 and abs(end[2] - start[2]) < 1e-5
    assert result.error_m == pytest.approx(abs(math.hypot(dx - 100e-6, dy)), abs=0.2e-6)
    # 1 um per cycle is beyond the planner's range (4 % below omega_tip by default):
    # re-planned, and said so, with the largest feasible step.
    top = locomotion_range(PARAMS.platform, 'translation', PLANNER_SPEED_MARGIN).step_max
    assert top < 1e-6 and 're-planned with the largest feasible step' in result.message
    planned = math.ceil(100e-6 / top)
    assert feedback and feedback[-1].cycles_total >= planned
    if 'pose correction' not in result.message:
        assert feedback[-1].cycles_total == planned
    assert feedback[-1].cycles_done >= feedback[-1].cycles_total   # transients add some
    assert _alive(procs)


def test_follow_path_2mrad_rotation_ends_within_5_percent(graph):
    procs, client, logs = graph
    client.reset()
    start = client.pose()
    # Clockwise as in Sec. 8 (ii), in 0.05 mrad steps (the paper's 0.2 mrad is beyond the
    # hopping limit): 40 cycles, so that an open-loop stop a step late is 2.5 %.
    handle = client.send_goal([PathSegment(kind=PathSegment.ROTATE, angle=-2e-3,
                                           step_size=5e-5)])
    status, result = client.result(handle)
    client.motors_at_rest()
    end = client.pose()
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert end[2] - start[2] == pytest.approx(-2e-3, rel=0.05), result.message
    assert math.hypot(end[0] - start[0], end[1] - start[1]) < 3e-6
    assert _alive(procs)


def test_translation_after_a_rotation_without_reset(graph):
    # The masses stop at arbitrary angles; the driver's synchronous start puts them
    # in step again before the platform moves (otherwise it drifts, Fig. 16).
    procs, client, logs = graph
    client.reset()
    handle = client.send_goal([PathSegment(kind=PathSegment.ROTATE, angle=2e-3),
                               PathSegment(kind=PathSegment.TRANSLATE, distance=50e-6,
                                           direction=0.0, step_size=0.7e-6)])
    status, result = client.result(handle)
    client.motors_at_rest()
    x, y, psi = client.pose()
    assert result.message.startswith('done'), result.message
    # What this checks is the synchronous start: out of step, the D/F pair drifts
    # sideways and turns (tens of um and mrad, Fig. 16).  In step, the platform goes
    # 50 um along the body x axis, which the rotation turned by 2 mrad; the accuracy of
    # the two short open-loop segments is that of the tests above, so 15 % here.
    assert psi == pytest.approx(2e-3, rel=0.15)
    heading = math.atan2(y, x)
    assert math.hypot(x, y) == pytest.approx(50e-6, rel=0.15)
    assert heading == pytest.approx(psi, abs=0.1)   # no sideways drift (unlocked: ~1 rad)


def test_cancel_stops_the_motors_within_one_control_period(graph):
    procs, client, logs = graph
    client.reset()
    feedback = []
    handle = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=1000e-6,
                                           step_size=1e-6)],
                              feedback=lambda m: feedback.append(m.feedback))
    assert client.spin_until(lambda: feedback and feedback[-1].cycles_done >= 40, 30.0)
    x_moving = client.pose()[0]
    assert x_moving > 5e-6      # moving (the first ~25 revolutions are the spin-up)
    cancel = handle.cancel_goal_async()
    t_cancel = time.monotonic()
    assert client.spin_until(cancel.done, 5.0)
    status, result = client.result(handle)
    assert status == GoalStatus.STATUS_CANCELED, result.message
    zeros = [t for t, v in client.commands if t >= t_cancel and not any(v)]
    assert zeros, 'no zero command after the cancel'
    # One control period, plus the DDS round trip of the request on a loaded machine.
    assert zeros[0] - t_cancel < CONTROL_PERIOD + 0.1
    client.motors_at_rest()
    x_stop = client.pose()[0]
    client.run_for(0.3)
    assert client.pose()[0] == pytest.approx(x_stop, abs=1e-9)   # at rest: no creep
    assert x_stop < 500e-6                                        # stopped well short
    assert _alive(procs)


def test_cmd_step_of_50_cycles_moves_50_steps(graph):
    procs, client, logs = graph
    client.reset()
    step = 0.7e-6   # within the planner's range (4 % below omega_tip: 0.799 um)
    w = inverse_step(PARAMS.platform, step).omega
    assert x_total(PARAMS.platform, w) == pytest.approx(step, rel=1e-9)
    start = client.pose()
    msg = StepCommand(cycles=50)
    msg.step.linear.x = step
    client.step_pub.publish(msg)
    assert client.spin_until(lambda: client.speeds and client.speeds[-1][1] > 500.0, 10.0)
    client.motors_at_rest()
    end = client.pose()
    assert end[0] - start[0] == pytest.approx(50 * step, rel=0.05)
    assert abs(end[1] - start[1]) < 1e-6


def test_cmd_step_in_no_primitive_direction_is_refused(graph):
    procs, client, logs = graph
    client.reset()
    n_commands = len(client.commands)
    start = client.pose()
    msg = StepCommand(cycles=20)
    msg.step.linear.x = msg.step.linear.y = 0.5e-6   # 45 deg: between primitives
    client.step_pub.publish(msg)
    client.run_for(0.5)
    assert len(client.commands) == n_commands          # nothing sent to the driver
    assert client.pose()[0] == pytest.approx(start[0], abs=1e-9)
    log = (logs / 'vibrobot-planner.log').read_text()
    assert '/cmd_step refused' in log and 'direction' in log
    assert _alive(procs)


def test_unplannable_goal_is_aborted_with_the_reason(graph):
    procs, client, logs = graph
    handle = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=math.nan)])
    status, result = client.result(handle)
    assert status == GoalStatus.STATUS_ABORTED
    assert 'cannot plan' in result.message and 'distance' in result.message
    handle = client.send_goal([PathSegment(kind=7)])
    status, result = client.result(handle)
    assert status == GoalStatus.STATUS_ABORTED and 'kind' in result.message
    assert _alive(procs)


def test_a_new_goal_preempts_the_running_one(graph):
    procs, client, logs = graph
    client.reset()
    feedback = []
    first = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=1000e-6)],
                             feedback=lambda m: feedback.append(m.feedback))
    assert client.spin_until(lambda: len(feedback) > 3, 20.0)
    x0 = client.pose()[0]
    second = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=10e-6)])
    status, result = client.result(first)
    assert status == GoalStatus.STATUS_ABORTED and 'preempted' in result.message
    status, result = client.result(second)
    # The second goal runs to its end: about 10 steps of 1 um from where it took over
    # (SUCCEEDED within the tolerance, else ABORTED with the error in the message).
    assert result.message.startswith('done'), result.message
    client.motors_at_rest()
    assert 5e-6 < client.pose()[0] - x0 < 20e-6
    assert _alive(procs)


def test_pose_corrections_make_up_for_a_wrong_step_model(graph):
    # The planner counts constant-speed steps (motor_model ideal) while the driver runs
    # without its gravity compensation: each revolution's real step is 5-8 % short of
    # the count (analysis.motor_ripple), so the open-loop pass ends short of 150 um by
    # more than the threshold (half of a 2 % tolerance, 8 steps of 0.3 um: 2.4 um).  The
    # pose corrections (opt-in, pose_corrections) from /odom make it up.
    procs, client, logs = graph
    client.set_parameters('driver', gravity_compensation=0.0)
    client.set_parameters('planner', motor_model='ideal', pose_corrections=3,
                          goal_tolerance=0.02)
    try:
        client.reset()
        start = client.pose()
        handle = client.send_goal([PathSegment(kind=PathSegment.TRANSLATE, distance=150e-6,
                                               direction=0.0, step_size=0.3e-6)])
        status, result = client.result(handle)
        client.motors_at_rest()
        end = client.pose()
        assert 'pose correction pass' in result.message, result.message
        assert end[0] - start[0] == pytest.approx(150e-6, rel=0.05), result.message
        assert abs(end[1] - start[1]) < 3e-6
        log = (logs / 'vibrobot-planner.log').read_text()
        assert 'off after its open-loop pass' in log
    finally:
        client.set_parameters('planner', motor_model='dc', pose_corrections=0,
                              goal_tolerance=0.05)
        client.set_parameters('driver', gravity_compensation=1.0)
    assert _alive(procs)


def test_planner_stops_cleanly_on_sigint(graph, ros_env, tmp_path):
    # A second planner (another node name) started and interrupted: exit status 0.
    proc, log = _start('vibrobot-planner', ['-r', '__node:=planner_two'], ros_env(),
                       tmp_path)
    try:
        deadline = time.monotonic() + 60.0
        while 'planner ready' not in (tmp_path / 'vibrobot-planner.log').read_text():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
