"""
Test-side ROS node shared by the system tests: records /odom, re-sends a command.

The system tests start the real node processes and talk to them over DDS; this
client owns its own rclpy context and a single-threaded executor, re-sends
``command`` every ``COMMAND_PERIOD`` while it spins (the nodes' watchdogs are
0.5 s), and measures progress in simulation time from the /odom stamps.
"""

import signal
import subprocess
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from nav_msgs.msg import Odometry  # noqa: I100 -- ROS messages after rclpy

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.planning import pose_error
from vibrobot_ros.planning.planner import compose

COMMAND_PERIOD = 0.05    # s, wall
#: Subscribe the sensor streams (joint_states, leg_forces, markers: best effort) with this:
#: a reliable subscription does not match them.  Keep last 10, as DEFAULT_QOS: a client
#: that spins late gets the newest samples, not a backlog of stale ones.
SENSOR_LISTEN_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_s(t):
    """Return a builtin_interfaces/Time as float seconds."""
    return t.sec + 1e-9 * t.nanosec


class RosClient:
    """A test-side node in a context of its own, spun by one executor."""

    def __init__(self, name):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout):
        """Spin until ``predicate()`` or ``timeout`` s of wall time; return predicate()."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def close(self):
        """Shut the client's node and context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class SystemClient:
    """Base client: /odom recording, periodic command, waiting in simulation time."""

    def __init__(self, name):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.odom = []
        self.node.create_subscription(Odometry, '/odom', self._odom, DEFAULT_QOS)
        self.command = None
        self._sent = 0.0

    def _odom(self, msg):
        p = msg.pose.pose.position
        self.odom.append((stamp_s(msg.header.stamp), p.x, p.y))

    def send_command(self):
        """Publish ``self.command`` (subclasses know the topic and the message)."""
        raise NotImplementedError

    def spin_until(self, predicate, timeout):
        """Spin (re-sending the command) until ``predicate()`` or ``timeout`` s of wall time."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            now = time.monotonic()
            if self.command is not None and now - self._sent >= COMMAND_PERIOD:
                self.send_command()
                self._sent = now
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def sim_time(self):
        """Return the stamp of the newest /odom, -1 before the first."""
        return self.odom[-1][0] if self.odom else -1.0

    def run_for(self, seconds):
        """Spin until /odom shows ``seconds`` more of simulation time; return the start."""
        start = self.sim_time()
        assert self.spin_until(lambda: self.sim_time() >= start + seconds,
                               timeout=3.0 * seconds + 10.0), 'simulation time stalled'
        return start

    def window(self, t0, t1):
        """Return the /odom rows (t, x, y) with t0 <= t <= t1."""
        return np.array([row for row in self.odom if t0 <= row[0] <= t1])

    def close(self):
        """Shut the client's node and context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stop_process(proc, timeout=10.0):
    """SIGINT a node process (SIGKILL after ``timeout``); return its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def segment_errors(plan, result, start=(0.0, 0.0, 0.0)):
    """(error, limit) per segment: from the pose at rest where it began, max(1 step, 1 %)."""
    out = []
    pose = start
    for k, sp in enumerate(plan.segments):
        end = (result.segment_x[k], result.segment_y[k], result.segment_psi[k])
        error = pose_error(sp.segment.kind, end, compose(pose, sp.target))
        size = sp.segment.distance or abs(sp.segment.angle)
        out.append((error, max(sp.step_size, 0.01 * size)))
        pose = end
    return out
