"""
System test: three platforms in one ``vibrobot bringup --world config/three_robots.yaml``.

One simulator process simulates /r1, /r2 and /r3 (different start poses; r2 on mu = 0.45)
on one clock at real_time_factor 0; each platform has its own driver and planner process
in its namespace.  The graph shows every robot topic, service and action under the
robot's namespace (nothing left at the root but /clock, /tf, /tf_static, /diagnostics) and
the TF frames prefixed.  Three different ``follow_path`` goals sent at the same time each
end where the single-platform planner tests end: every segment within max(1 step, 1 %) of
its target from the pose where it began, planned with that platform's own parameters.
"""

import math
import os
import signal
import subprocess
import sys

import pytest
from rclpy.action import ActionClient, get_action_names_and_types
from rclpy.qos import DurabilityPolicy, QoSProfile

from action_msgs.msg import GoalStatus  # noqa: I100 -- ROS messages after rclpy
from nav_msgs.msg import Odometry
from system_client import RosClient, segment_errors
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import PathSegment

from vibrobot_ros.nodes.common import DEFAULT_QOS, yaw_of
from vibrobot_ros.nodes.planner import PLANNER_SPEED_MARGIN
from vibrobot_ros.planning import plan_path, Segment
from vibrobot_ros.world import load_world

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORLD_FILE = os.path.join(ROOT, 'config', 'three_robots.yaml')
WORLD = load_world(WORLD_FILE)
NAMES = WORLD.names()
VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')
TIMEOUT = 120.0     # wall seconds: seven node processes start on a busy 2-core machine
_KIND = {'translate': PathSegment.TRANSLATE, 'rotate': PathSegment.ROTATE}
#: A different goal for each platform: a D/F translation, a rotation, a direction between
#: the primitives (short: the single-platform planner tests run the long ones).
GOALS = {
    'r1': [Segment('translate', 20e-6, 0.0, step_size=0.6e-6)],
    'r2': [Segment('rotate', angle=-1.5e-3, step_size=1e-4)],
    'r3': [Segment('translate', 15e-6, math.pi / 2, step_size=0.5e-6)],
}
ROBOT_TOPICS = ('odom', 'joint_states', 'leg_forces', 'leg_forces/markers', 'board/status',
                'board/program', 'board/motor_command', 'robot_description')


class WorldClient(RosClient):
    """FollowPath clients, odom and /tf for every platform, on one test node."""

    def __init__(self):
        super().__init__('world_test_client')
        self.actions = {n: ActionClient(self.node, FollowPath, f'/{n}/follow_path')
                        for n in NAMES}
        self.poses = {n: [] for n in NAMES}
        for n in NAMES:
            self.node.create_subscription(Odometry, f'/{n}/odom',
                                          lambda m, n=n: self.poses[n].append(m), DEFAULT_QOS)
        self.frames = set()
        self.node.create_subscription(TFMessage, '/tf', self._tf, DEFAULT_QOS)
        self.node.create_subscription(
            TFMessage, '/tf_static', self._tf,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def _tf(self, msg):
        self.frames.update((t.header.frame_id, t.child_frame_id) for t in msg.transforms)

    def pose(self, name):
        p = self.poses[name][-1].pose.pose
        return p.position.x, p.position.y, yaw_of(p.orientation)


@pytest.fixture(scope='module')
def world(ros_env, tmp_path_factory):
    """``vibrobot bringup --world`` at real_time_factor 0; yield a client once all are up."""
    logs = tmp_path_factory.mktemp('world_bringup')
    proc = subprocess.Popen([VIBROBOT, 'bringup', '--world', WORLD_FILE,
                             '--real-time-factor', '0', '--log-dir', str(logs)],
                            env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    client = WorldClient()
    try:
        assert client.spin_until(lambda: all(a.server_is_ready()
                                             for a in client.actions.values())
                                 and all(client.poses.values()), TIMEOUT), \
            f'not up: {[n for n, a in client.actions.items() if not a.server_is_ready()]}'
        yield client
    finally:
        client.close()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    for name in NAMES:
        assert f'{name}_planner 0' in out and f'{name}_driver 0' in out, out
    assert 'simulator 0' in out


def _graph(node):
    """Topics, actions, nodes and services on the graph now."""
    return (dict(node.get_topic_names_and_types()), dict(get_action_names_and_types(node)),
            set(node.get_node_names_and_namespaces()),
            {s for s, _ in node.get_service_names_and_types()})


def _complete(graph, frames):
    topics, actions, nodes, services = graph
    return (all(f'/{n}/{t}' in topics for n in NAMES for t in ROBOT_TOPICS)
            and all(f'/{n}/follow_path' in actions for n in NAMES)
            and all((node, f'/{n}') in nodes for n in NAMES for node in ('driver', 'planner'))
            and all(f'/{n}/simulator/reset' in services for n in NAMES)
            and all((f'{n}/odom', f'{n}/base_link') in frames for n in NAMES)
            # the latched /tf_static too: on busy cores it can come after the graph
            and all(('world', f'{n}/odom') in frames for n in NAMES))


def test_every_robot_topic_is_under_its_namespace_and_its_frames_prefixed(world):
    # discovery on a busy machine takes its time: wait for the whole graph, then judge it
    world.spin_until(lambda: _complete(_graph(world.node), world.frames), TIMEOUT)
    topics, actions, nodes, services = _graph(world.node)
    for name in NAMES:
        for topic in ROBOT_TOPICS:
            assert f'/{name}/{topic}' in topics, sorted(topics)
        assert f'/{name}/follow_path' in actions, sorted(actions)
        assert ('driver', f'/{name}') in nodes and ('planner', f'/{name}') in nodes, nodes
        assert f'/{name}/simulator/reset' in services, sorted(services)
    # nothing of a robot at the root: only what ROS keeps global
    root = {t for t in topics if t.count('/') == 1}
    assert root <= {'/clock', '/tf', '/tf_static', '/diagnostics', '/parameter_events',
                    '/rosout'}, root
    assert '/follow_path' not in actions
    for name in NAMES:
        assert (f'{name}/odom', f'{name}/base_link') in world.frames, world.frames
        assert ('world', f'{name}/odom') in world.frames, world.frames
        odom = world.poses[name][-1]
        assert (odom.header.frame_id, odom.child_frame_id) == (f'{name}/odom',
                                                               f'{name}/base_link')
    assert not any(f in ('odom', 'base_link') for pair in world.frames for f in pair)


def test_three_goals_at_once_each_end_at_its_target(world):
    starts = {n: world.pose(n) for n in NAMES}
    for spec in WORLD.platforms:     # at rest at its start pose from the world file
        assert starts[spec.name] == pytest.approx(spec.pose, abs=1e-12)
    handles = {}
    futures = {}
    for name, segments in GOALS.items():
        goal = FollowPath.Goal(segments=[
            PathSegment(kind=_KIND[s.kind], distance=s.distance, direction=s.direction,
                        angle=s.angle, step_size=s.step_size) for s in segments])
        futures[name] = world.actions[name].send_goal_async(goal)
    assert world.spin_until(lambda: all(f.done() for f in futures.values()), 30.0)
    for name, future in futures.items():
        assert future.result().accepted, name
        handles[name] = future.result().get_result_async()
    # all three in flight together (at real_time_factor 0 their motions need not overlap in
    # simulation time: each planner measures its blocks first, as fast as its CPU allows)
    assert not any(h.done() for h in handles.values())
    assert world.spin_until(lambda: all(h.done() for h in handles.values()), 180.0), \
        f'goals not done: {[n for n, h in handles.items() if not h.done()]}'
    ends = {}
    for spec in WORLD.platforms:
        name = spec.name
        response = handles[name].result()
        result = response.result
        assert response.status == GoalStatus.STATUS_SUCCEEDED and result.success, \
            f'{name}: {result.message}'
        plan = plan_path(spec.params, GOALS[name], margin=PLANNER_SPEED_MARGIN)
        for error, limit in segment_errors(plan, result, starts[name]):
            assert error <= limit, f'{name}: {error} > {limit}'
        ends[name] = (result.x, result.y, result.psi)
    # each moved by its own goal, not another's: r2 only turned, r3 went up (+y in its frame)
    assert math.hypot(ends['r1'][0] - starts['r1'][0], ends['r1'][1] - starts['r1'][1]) \
        == pytest.approx(20e-6, abs=0.6e-6)
    assert ends['r2'][2] - starts['r2'][2] == pytest.approx(-1.5e-3, abs=1e-4)
    assert math.hypot(ends['r2'][0] - starts['r2'][0], ends['r2'][1] - starts['r2'][1]) < 2e-6
    psi3 = starts['r3'][2]
    along = ((ends['r3'][0] - starts['r3'][0]) * -math.sin(psi3)
             + (ends['r3'][1] - starts['r3'][1]) * math.cos(psi3))
    assert along == pytest.approx(15e-6, rel=0.02)
