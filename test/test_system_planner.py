"""
System test: simulator, driver and planner as three processes, the way a user runs them.

The planner turns each goal into one step program; the driver checks it and
forwards it; the simulator's board runs it on simulation time.  A test-side
node sends ``follow_path`` goals and ``cmd_step`` requests over DDS on
localhost (this module's ROS_DOMAIN_ID) and reads ``odom`` and
``board/status``.  Motion is judged by poses and simulation time only.
Checks (motor-board issue): each segment of the short and the paper path
ends within max(1 step, 1 %) of its target at real_time_factor 0 and 1, the
paper path's final pose within 1 % of its length; 200 um along +y and at 45
deg within 2 % with success; the same goal gives the same poses bit for bit
with both cores busy; a held motor fails the goal with the board's reason;
cancel, preemption, cmd_step and refused requests.
"""

import math
import os
import subprocess
import sys
import time

import pytest
from rclpy.action import ActionClient
from rclpy.parameter import Parameter

from action_msgs.msg import GoalStatus  # noqa: I100 -- ROS messages after rclpy
from geometry_msgs.msg import Twist, Vector3
from rcl_interfaces.srv import SetParameters
from system_client import segment_errors, stamp_s, stop_process, SystemClient
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, PathSegment, StepCommand
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.nodes.planner import PLANNER_SPEED_MARGIN
from vibrobot_ros.params import load_params
from vibrobot_ros.planning import load_path, plan_path, Segment

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
PARAMS = load_params(CONFIG)
DISCOVERY_TIMEOUT = 60.0
GOAL_TIMEOUT = 240.0   # wall seconds a goal may take on a loaded machine
_KIND = {'translate': PathSegment.TRANSLATE, 'rotate': PathSegment.ROTATE}


class Client(SystemClient):
    """FollowPath client, cmd_step publisher, board/status monitor."""

    def __init__(self):
        super().__init__('planner_test_client')
        self.action = ActionClient(self.node, FollowPath, 'follow_path')
        self.step_pub = self.node.create_publisher(StepCommand, 'cmd_step', DEFAULT_QOS)
        self.reset_client = self.node.create_client(Reset, 'simulator/reset')
        self.status = []
        self.node.create_subscription(BoardStatus, 'board/status', self.status.append, 100)
        self.psi = []
        self.speed = []

    def _odom(self, msg):
        super()._odom(msg)
        q = msg.pose.pose.orientation
        self.psi.append(2.0 * math.atan2(q.z, q.w))
        tw = msg.twist.twist
        self.speed.append(math.hypot(tw.linear.x, tw.linear.y) + abs(tw.angular.z))

    def pose(self):
        """Newest (x, y, psi) from odom."""
        _, x, y = self.odom[-1]
        return x, y, self.psi[-1]

    def reset(self):
        """Reset the simulator: platform at rest at the origin, board powered up."""
        assert self.reset_client.wait_for_service(timeout_sec=10.0)
        future = self.reset_client.call_async(Reset.Request())
        assert self.spin_until(future.done, 10.0) and future.result().success
        # odom published before the reset may still be queued: wait for the origin, then
        # see it stay there
        assert self.spin_until(lambda: self.odom and self.pose() == (0.0, 0.0, 0.0), 20.0)
        n = len(self.odom)
        assert self.spin_until(lambda: len(self.odom) > n + 5, 20.0)
        assert self.pose() == (0.0, 0.0, 0.0)

    def goal(self, segments, max_step=0.0, cancel_after=None):
        """Run a FollowPath goal to its end; return (status, result, feedbacks)."""
        goal = FollowPath.Goal(max_step=max_step)
        goal.segments = [PathSegment(kind=_KIND[s.kind], distance=s.distance,
                                     direction=s.direction, angle=s.angle,
                                     step_size=s.step_size) for s in segments]
        feedback = []
        future = self.action.send_goal_async(goal,
                                             feedback_callback=lambda m: feedback.append(
                                                 m.feedback))
        assert self.spin_until(future.done, 30.0)
        handle = future.result()
        assert handle.accepted
        result = handle.get_result_async()
        if cancel_after is not None:
            assert self.spin_until(lambda: feedback and feedback[-1].cycles_done >=
                                   cancel_after, GOAL_TIMEOUT)
            handle.cancel_goal_async()
        assert self.spin_until(result.done, GOAL_TIMEOUT), 'the goal did not end'
        return result.result().status, result.result().result, feedback

    def set_parameters(self, node, **values):
        """Set parameters of another node; assert they were taken."""
        client = self.node.create_client(SetParameters, f'{node}/set_parameters')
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


@pytest.fixture(scope='module')
def rig(ros_env):
    """Start the three node processes (simulator at real_time_factor 0); yield a client."""
    env = ros_env()
    procs = {}
    for name, extra in (('simulator', ['-p', 'real_time_factor:=0.0']), ('driver', []),
                        ('planner', [])):
        procs[name] = subprocess.Popen(
            [sys.executable, '-m', f'vibrobot_ros.nodes.{name}', '--ros-args',
             '--params-file', CONFIG, *extra], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT)
    client = Client()
    try:
        assert client.action.wait_for_server(timeout_sec=DISCOVERY_TIMEOUT), \
            'the planner did not come up'
        assert client.spin_until(lambda: client.odom, DISCOVERY_TIMEOUT)
        yield client, procs
    finally:
        client.close()
        codes = {name: stop_process(proc) for name, proc in reversed(list(procs.items()))}
    logs = {name: proc.stdout.read().decode(errors='replace') for name, proc in procs.items()}
    assert codes == {'planner': 0, 'driver': 0, 'simulator': 0}, logs


def test_short_path_segments_end_within_a_step_or_one_percent(rig):
    client, _ = rig
    client.reset()
    segments, _ = load_path(os.path.join(ROOT, 'config', 'short_path.yaml'))
    status, result, feedback = client.goal(segments)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    plan = plan_path(PARAMS, segments, margin=PLANNER_SPEED_MARGIN)
    for error, limit in segment_errors(plan, result):
        assert error <= limit
    assert feedback and feedback[-1].cycles_total >= plan.total_cycles
    assert (result.x, result.y, result.psi) == (result.segment_x[-1], result.segment_y[-1],
                                                result.segment_psi[-1])
    # the result is the pose at rest on odom
    assert client.spin_until(lambda: client.speed[-1] == 0.0, 10.0)
    assert client.pose() == (result.x, result.y, result.psi)


def test_paper_path_ends_within_one_percent_of_its_length(rig):
    client, _ = rig
    client.reset()
    segments, options = load_path(os.path.join(ROOT, 'config', 'paper_path.yaml'))
    status, result, _ = client.goal(segments, options['max_step'])
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    assert 're-planned' in result.message   # the paper's 5 um and 0.2 mrad are infeasible
    plan = plan_path(PARAMS, segments, options['max_step'], margin=PLANNER_SPEED_MARGIN)
    for error, limit in segment_errors(plan, result):
        assert error <= limit
    length = sum(s.distance for s in segments)
    assert result.error_m <= 0.01 * length


@pytest.mark.parametrize('direction', [math.pi / 2, math.pi / 4])
def test_directions_between_primitives_end_within_two_percent(rig, direction):
    client, _ = rig
    client.reset()
    status, result, _ = client.goal([Segment('translate', 200e-6, direction)])
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    target = (200e-6 * math.cos(direction), 200e-6 * math.sin(direction))
    assert math.hypot(result.x - target[0], result.y - target[1]) <= 0.02 * 200e-6
    assert result.error_m <= 0.02 * 200e-6


def _busy_loops(n=2):
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def test_the_same_goal_gives_the_same_poses_with_both_cores_busy(rig):
    client, _ = rig
    segments = [Segment('translate', 40e-6, 0.0, step_size=0.6e-6),
                Segment('rotate', angle=-1e-3, step_size=0.1e-3)]
    runs = []
    for busy in (False, True):
        client.reset()
        loops = _busy_loops() if busy else []
        try:
            status, result, _ = client.goal(segments)
        finally:
            for p in loops:
                p.kill()
                p.wait()
        assert status == GoalStatus.STATUS_SUCCEEDED, result.message
        runs.append((result.x, result.y, result.psi, tuple(result.segment_x),
                     tuple(result.segment_y), tuple(result.segment_psi)))
    assert runs[1] == runs[0]   # bit for bit: the board runs the program on its own clock


def test_real_time_pacing_gives_the_same_result(rig):
    client, _ = rig
    segments = [Segment('translate', 30e-6, 0.0, step_size=0.6e-6)]
    poses = []
    for rtf in (1.0, 0.0):
        client.set_parameters('simulator', real_time_factor=rtf)
        client.reset()
        t0 = client.sim_time()
        wall = time.monotonic()
        status, result, _ = client.goal(segments)
        assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
        if rtf == 1.0:   # paced: simulation time went about as fast as the wall clock
            assert client.sim_time() - t0 <= 1.5 * (time.monotonic() - wall) + 1.0
        poses.append((result.x, result.y, result.psi))
    assert poses[0] == poses[1]
    assert abs(poses[0][0] - 30e-6) <= 0.6e-6


def test_a_held_motor_fails_the_goal_with_the_boards_reason(rig):
    client, _ = rig
    client.reset()
    client.set_parameters('simulator', failed_motors='E')
    try:
        status, result, _ = client.goal([Segment('rotate', angle=1e-3)])
    finally:
        client.set_parameters('simulator', failed_motors='')
    assert status == GoalStatus.STATUS_ABORTED and not result.success
    assert 'phase_lock' in result.message and 'not in step' in result.message
    faults = [m for m in client.status if m.event == BoardStatus.EVENT_FAULT]
    assert faults and faults[-1].fault == BoardStatus.FAULT_PHASE_LOCK
    assert abs(client.pose()[2]) < 1e-9     # it never ran out of step


def test_cancel_stops_the_board(rig):
    client, _ = rig
    client.reset()
    status, result, feedback = client.goal([Segment('translate', 500e-6, 0.0)],
                                           cancel_after=100)
    assert status == GoalStatus.STATUS_CANCELED
    assert client.spin_until(lambda: client.status[-1].state == BoardStatus.STATE_IDLE, 30.0)
    assert any(m.event == BoardStatus.EVENT_STOPPED for m in client.status)
    assert client.spin_until(lambda: client.speed[-1] == 0.0, 10.0)
    assert 0.0 < client.pose()[0] < 400e-6   # stopped on the way


def test_a_new_goal_preempts_the_running_one(rig):
    client, _ = rig
    client.reset()
    first = client.action.send_goal_async(FollowPath.Goal(segments=[PathSegment(
        kind=PathSegment.TRANSLATE, distance=500e-6)]))
    assert client.spin_until(first.done, 30.0)
    first_result = first.result().get_result_async()
    assert client.spin_until(lambda: any(m.state == BoardStatus.STATE_RUN
                                         for m in client.status[-5:]), 60.0)
    status, result, _ = client.goal([Segment('rotate', angle=5e-4)])
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert client.spin_until(first_result.done, 30.0)
    assert first_result.result().status == GoalStatus.STATUS_ABORTED
    assert 'preempted' in first_result.result().result.message


def test_cmd_step_runs_its_steps(rig):
    client, _ = rig
    client.reset()
    step = 0.6e-6
    n_status = len(client.status)
    client.step_pub.publish(StepCommand(step=Twist(linear=Vector3(x=step)), cycles=40))
    assert client.spin_until(lambda: any(m.event == BoardStatus.EVENT_PROGRAM_DONE
                                         for m in client.status[n_status:]), GOAL_TIMEOUT)
    assert client.spin_until(lambda: client.speed[-1] == 0.0, 10.0)
    x, y, psi = client.pose()
    assert x == pytest.approx(40 * step, abs=step)
    assert abs(y) < step and abs(psi) < 1e-5


def test_refused_requests_leave_the_nodes_running(rig):
    client, procs = rig
    client.reset()
    n_status = len(client.status)
    # 90 deg is no primitive direction: refused, nothing moves
    client.step_pub.publish(StepCommand(step=Twist(linear=Vector3(y=0.5e-6)), cycles=20))
    client.run_for(0.5)
    assert not any(m.state == BoardStatus.STATE_RUN for m in client.status[n_status:])
    status, result, _ = client.goal([Segment('translate', 10e-6, 0.0, step_size=5e-3)])
    assert status == GoalStatus.STATUS_SUCCEEDED   # infeasible step: re-planned, says so
    assert 're-planned' in result.message
    goal = FollowPath.Goal(segments=[PathSegment(kind=PathSegment.TRANSLATE,
                                                 distance=float('nan'))])
    future = client.action.send_goal_async(goal)
    assert client.spin_until(future.done, 30.0)
    response = future.result().get_result_async()
    assert client.spin_until(response.done, 30.0)
    assert response.result().status == GoalStatus.STATUS_ABORTED
    assert 'cannot plan' in response.result().result.message
    assert all(p.poll() is None for p in procs.values())
    stamps = [stamp_s(m.header.stamp) for m in client.status]
    assert stamps == sorted(stamps)
