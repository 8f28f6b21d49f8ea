"""
``vibrobot bringup --view``: a Foxglove client watches a goal; the goal's result is unchanged.

Started as a user would (``vibrobot bringup --view``, real time, a free port
of 127.0.0.1), a WebSocket client speaking the Foxglove protocol subscribes to
``/view/pose``, ``/view/scene`` and the relayed ``/odom`` while a ``follow_path`` goal
runs; every update it receives carries, stamp for stamp, the pose a ROS subscriber of
``/odom`` got, and some of them arrive while the platform moves.  The same goal on a
bringup without the view, at real_time_factor 0, ends at the same final pose to the
last bit (the simulation is deterministic whatever its pace, and the relay never makes it
wait).  A recording (``vibrobot record``, run
while the suite starts) holds every topic the Foxglove layout reads, the latched
robot_description included.
"""

import os
import signal
import socket
import subprocess
import sys
import threading
import time

from foxglove_client import FoxgloveClient
import pytest
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message

from nav_msgs.msg import Odometry  # noqa: I100 -- ROS messages after rclpy
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import PathSegment

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.recording.reader import read_metadata, topic_counts
from vibrobot_ros.viewer.layout import RECORDED_TOPICS

VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')
#: 300 um along +x in 0.7 um steps: 429 motor revolutions, about 2.5 s of platform time.
DISTANCE_M, STEP_M = 300e-6, 0.7e-6
GOAL_TIMEOUT_S = 180.0


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class GoalClient:
    """Sends one follow_path goal and keeps every /odom pose by its stamp."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('view_test_client', context=self.context)
        self.odom = {}
        self.node.create_subscription(Odometry, '/odom', self._odom, DEFAULT_QOS)
        self.action = ActionClient(self.node, FollowPath, '/follow_path')
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _odom(self, msg):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        self.odom[_stamp_ns(msg.header.stamp)] = (p.x, p.y, q.z, q.w)

    def spin_until(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def run_goal(self):
        """Wait for the suite, run the goal; return the result."""
        assert self.spin_until(lambda: self.action.server_is_ready() and self.odom, 90.0), \
            'bringup: no follow_path server or no /odom'
        goal = FollowPath.Goal(segments=[PathSegment(kind=PathSegment.TRANSLATE,
                                                     distance=DISTANCE_M, step_size=STEP_M)])
        future = self.action.send_goal_async(goal)
        assert self.spin_until(future.done, 30.0) and future.result().accepted
        result = future.result().get_result_async()
        assert self.spin_until(result.done, GOAL_TIMEOUT_S), 'the goal did not end'
        return result.result().result

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _start(ros_env, log_dir, rtf, *extra):
    return subprocess.Popen([VIBROBOT, 'bringup', '--real-time-factor', rtf, '--log-dir',
                             str(log_dir), *extra], env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    return out


class Watcher(threading.Thread):
    """Collects the view's messages in the background."""

    TOPICS = ('/view/pose', '/view/scene', '/odom')

    def __init__(self, port):
        super().__init__(daemon=True)
        self.client = FoxgloveClient(port, timeout=90.0)
        self.client.wait_channels(self.TOPICS, timeout=90.0)
        self.client.subscribe(self.TOPICS)
        self.got = {topic: [] for topic in self.TOPICS}
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            item = self.client.receive(timeout=0.1)
            if item is not None:
                self.got[item[0]].append(item[2])


@pytest.fixture(scope='module')
def with_view(ros_env, tmp_path_factory):
    """
    Run the goal on a bringup with --view, watched; return (result, client, watcher, bag).

    A recorder of the layout's topics runs while the suite starts (the simulator
    publishes its latched robot_description once, at its start) and stops before the goal.
    """
    port = _free_port()
    tmp = tmp_path_factory.mktemp('view')
    # real time, as a user watches: at 0 a fast host races through the 2.5 s of motion
    # between two 30 Hz display ticks (a fresh-clone CI saw no update while it moved)
    proc = _start(ros_env, tmp / 'logs', '1', '--view', '--view-port', str(port))
    recorder = _Recorder(ros_env, tmp / 'bag')
    client = GoalClient()
    watcher = None
    try:
        assert client.spin_until(lambda: client.odom, 90.0), 'no /odom'
        recorder.stop_when_subscribed(client)
        watcher = Watcher(port)
        assert watcher.client.server_info['name'] == 'vibrobot_ros'
        watcher.start()
        result = client.run_goal()
        client.spin_until(lambda: False, 1.0)      # the last odom at rest
    finally:
        if watcher is not None:
            watcher.stop.set()
            watcher.join(timeout=5.0)
            watcher.client.close()
        client.close()
        recorder.stop()
        out = _stop(proc)
    assert 'view 0' in out, out
    return result, client, watcher, recorder


class _Recorder:
    """``vibrobot record --topics`` (the layout's), its output lines collected."""

    def __init__(self, ros_env, bag):
        self.bag = str(bag)
        self.proc = subprocess.Popen([VIBROBOT, 'record', '-o', self.bag, '--topics',
                                      *RECORDED_TOPICS], env=ros_env(),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.lines = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout),
                                        daemon=True)
        self._reader.start()

    def stop_when_subscribed(self, client):
        """Spin ``client`` until every topic is subscribed, 1 s more, then stop."""
        wanted = [f'  + {topic} ' for topic in RECORDED_TOPICS]
        assert client.spin_until(lambda: all(any(line.startswith(w) for line in self.lines)
                                             for w in wanted), 90.0), self.lines
        client.spin_until(lambda: False, 1.0)
        self.stop()
        assert self.proc.returncode == 0, self.lines

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=60)
        self._reader.join(timeout=10)


def test_view_pose_and_scene_match_odom_while_the_goal_runs(with_view):
    result, client, watcher, _ = with_view
    assert result.success, result.message
    poses = watcher.got['/view/pose']
    matched = [p for p in poses
               if (p.timestamp.seconds * 1_000_000_000 + p.timestamp.nanos) in client.odom]
    # this client's own odom subscription misses messages when the cores are busy, so
    # not every relayed stamp is in client.odom: enough to compare, each one exactly
    assert len(matched) >= 10, (len(matched), len(poses))
    for p in matched:
        stamp = p.timestamp.seconds * 1_000_000_000 + p.timestamp.nanos
        assert p.frame_id == 'odom'
        assert (p.pose.position.x, p.pose.position.y, p.pose.orientation.z,
                p.pose.orientation.w) == client.odom[stamp]
    moving = {p.pose.position.x for p in matched
              if 1e-6 < p.pose.position.x < result.x - 1e-6}
    assert len(moving) >= 2, f'{len(moving)} updates while the platform moved'
    scenes = watcher.got['/view/scene']
    platforms = [e for s in scenes for e in s.entities if e.id == 'platform']
    assert platforms and len(platforms[-1].spheres) == 3   # the masses, from the URDF
    seen = 0
    for e in platforms:
        stamp = e.timestamp.seconds * 1_000_000_000 + e.timestamp.nanos
        if stamp in client.odom:
            seen += 1
            pose = e.lines[0].pose           # the base triangle, at the platform's pose
            assert (pose.position.x, pose.position.y, pose.orientation.z,
                    pose.orientation.w) == client.odom[stamp]
    assert seen >= 10, (seen, len(platforms))
    trail = [e for e in scenes[-1].entities if e.id == 'trail'][0].lines[0].points
    assert len(trail) >= 10 and abs(trail[-1].x - result.x) < 1e-6
    relayed = [deserialize_message(data, Odometry) for data in watcher.got['/odom']]
    assert relayed and all(
        client.odom.get(_stamp_ns(m.header.stamp), (m.pose.pose.position.x,))[0]
        == m.pose.pose.position.x for m in relayed)


def test_the_goal_ends_at_the_same_pose_without_the_view(with_view, ros_env, tmp_path):
    viewed = with_view[0]
    proc = _start(ros_env, tmp_path / 'logs', '0')
    client = GoalClient()
    try:
        result = client.run_goal()
    finally:
        client.close()
        _stop(proc)
    assert result.success, result.message
    assert (result.x, result.y, result.psi) == (viewed.x, viewed.y, viewed.psi)


def test_the_recording_holds_what_the_layout_reads(with_view):
    recorder = with_view[3]
    counts = topic_counts(recorder.bag)
    missing = [t for t in RECORDED_TOPICS if not counts.get(t)]
    assert not missing, (missing, recorder.lines)
    assert counts['/robot_description'] == 1
    info = [t for t in read_metadata(recorder.bag)['topics_with_message_count']
            if t['topic_metadata']['name'] == '/robot_description'][0]
    assert 'transient_local' in str(info['topic_metadata']['offered_qos_profiles'])
