"""The demo's ROS side: a FollowPath action client that also watches odom for progress."""

import math
import time

from nav_msgs.msg import Odometry
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import PathSegment

from ..nodes.common import DEFAULT_QOS, seconds_of, yaw_of

__all__ = ['DemoClient', 'StartupError']

_KINDS = {'translate': PathSegment.TRANSLATE, 'rotate': PathSegment.ROTATE}


class StartupError(RuntimeError):
    """The nodes did not come up: one of them exited, or they were not ready in time."""


class DemoClient:
    """Send one path goal, follow its feedback, and hand over the result and the poses."""

    def __init__(self, segments, max_step, namespace=''):
        self._segments = list(segments)
        self._max_step = float(max_step)
        self._context = rclpy.Context()
        rclpy.init(context=self._context)   # a context of its own: no signal handlers
        # in a namespace (a world's platform: /r1) its follow_path and odom are /r1/...
        self._node = Node('vibrobot_demo', namespace=namespace or None,
                          context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._client = ActionClient(self._node, FollowPath, 'follow_path')
        # kept serialized, decoded when read
        self._odom_sub = self._node.create_subscription(Odometry, 'odom', self._on_odom,
                                                        DEFAULT_QOS, raw=True)
        self._odom_raw = None
        self._odom_topic = self._node.resolve_topic_name('odom')
        self._latest = (None, None)  # newest decoded (x, y, psi), its sim time [s]
        self._first = None           # (sim time, wall time, pose) at goal start
        self._feedback = None
        self._goal_handle = None
        self._result_future = None
        self._result = None
        self._status = None

    # -- plumbing ----------------------------------------------------------------------------
    def _on_odom(self, data):
        self._odom_raw = data

    def _decoded(self):
        data, self._odom_raw = self._odom_raw, None
        if data is not None:
            msg = deserialize_message(data, Odometry)
            p = msg.pose.pose
            self._latest = ((p.position.x, p.position.y, yaw_of(p.orientation)),
                            seconds_of(msg.header.stamp))
        return self._latest

    @property
    def pose(self):
        """Return the newest (x, y, psi) from odom, or None."""
        return self._decoded()[0]

    @property
    def stamp(self):
        """Return the sim time [s] of that pose, or None."""
        return self._decoded()[1]

    def spin(self, timeout):
        """Process callbacks for up to ``timeout`` seconds."""
        self._executor.spin_once(timeout_sec=timeout)

    def close(self):
        """Destroy the node and shut this client's context down."""
        try:
            self._executor.shutdown()
            self._node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self._context)

    # -- start-up ------------------------------------------------------------------------------
    def wait_ready(self, group, timeout, interrupted):
        """
        Wait for the action server, odom, and the recorder's subscription to odom.

        StartupError naming the node if one exits meanwhile (or after
        ``timeout`` seconds); KeyboardInterrupt once ``interrupted`` is non-empty.
        """
        end = time.monotonic() + timeout
        while True:
            self.spin(0.1)
            recorder = any(info.node_name == 'recorder' for info in
                           self._node.get_subscriptions_info_by_topic(self._odom_topic))
            if self._client.server_is_ready() and self.pose is not None and recorder:
                return
            dead = group.exited()
            if dead:
                raise StartupError(group.describe_exit(*dead[0]) + ' during start-up')
            if interrupted:
                raise KeyboardInterrupt
            if time.monotonic() > end:
                raise StartupError(f'the nodes were not ready after {timeout:g} s (action '
                                   f'server: {self._client.server_is_ready()}, odom: '
                                   f'{self.pose is not None}, recorder: {recorder})')

    # -- the goal ---------------------------------------------------------------------------------
    def send_goal(self):
        """Send the path; returns once the goal was accepted."""
        goal = FollowPath.Goal(max_step=self._max_step)
        for s in self._segments:
            goal.segments.append(PathSegment(kind=_KINDS[s.kind], distance=s.distance,
                                             direction=s.direction, angle=s.angle,
                                             step_size=s.step_size))
        self._first = (self.stamp, time.monotonic(), self.pose)
        future = self._client.send_goal_async(goal, feedback_callback=self._on_feedback)
        while not future.done():
            self.spin(0.1)
        self._goal_handle = future.result()
        if not self._goal_handle.accepted:
            raise StartupError('the planner rejected the path goal')
        self._result_future = self._goal_handle.get_result_async()

    def _on_feedback(self, msg):
        self._feedback = msg.feedback

    @property
    def feedback(self):
        """Return the newest FollowPath feedback, or None."""
        return self._feedback

    @property
    def finished(self):
        """True once the goal has a result."""
        if self._result is None and self._result_future is not None and \
                self._result_future.done():
            response = self._result_future.result()
            self._result, self._status = response.result, response.status
        return self._result is not None

    def cancel(self):
        """Ask the planner to cancel the goal."""
        if self._goal_handle is not None:
            self._goal_handle.cancel_goal_async()

    def sim_elapsed(self):
        """Return the simulation time since the goal was sent [s], or None."""
        if self._first is None or self._first[0] is None or self.stamp is None:
            return None
        return self.stamp - self._first[0]

    def progress_line(self, n_segments):
        """One line: segment, revolutions, sim time, real-time factor (or what is going on)."""
        fb = self._feedback
        sim = self.sim_elapsed()
        if self._first is None:
            return 'waiting for the nodes ...'
        wall = time.monotonic() - self._first[1]
        if fb is None or sim is None:
            return (f'planning: measuring the blocks on the board model ({wall:.1f} s; the '
                    'program goes to the board as one)')
        return (f'segment {fb.segment_index + 1}/{n_segments}  revolutions {fb.cycles_done}/'
                f'{fb.cycles_total}  sim {sim:.3f} s  real-time factor {sim / wall:.2f}  '
                f'x {fb.x * 1e6:.2f} µm  y {fb.y * 1e6:.2f} µm  psi {fb.psi * 1e3:.3f} mrad')

    def outcome(self):
        """
        Return what is known of the goal as a dict (for the summary).

        ``start``: the pose at goal start; ``ends``: the pose at rest after each
        segment (None where unknown); ``final``: the result's final pose, or
        the newest odom pose without a result; ``success`` / ``message``: the
        planner's (None / '' without a result); ``revolutions_done``,
        ``revolutions_total`` (of the program, from the feedback);
        ``sim_duration_s``, ``wall_duration_s`` (since the goal was sent; 0 before).
        """
        result = self._result
        start = self._first[2] if self._first and self._first[2] is not None else None
        ends = []
        if result is not None:
            ends = [None if math.isnan(x) else (x, y, psi) for x, y, psi in
                    zip(result.segment_x, result.segment_y, result.segment_psi)]
        ends += [None] * (len(self._segments) - len(ends))
        if result is not None and not math.isnan(result.error_m):  # NaN: no pose at rest
            final = (result.x, result.y, result.psi)
        else:
            final = self.pose
        fb = self._feedback
        return {
            'start': start, 'ends': ends[:len(self._segments)], 'final': final,
            'success': bool(result.success) if result is not None else None,
            'message': result.message if result is not None else '',
            'revolutions_done': int(fb.cycles_done) if fb is not None else 0,
            'revolutions_total': int(fb.cycles_total) if fb is not None else None,
            'sim_duration_s': self.sim_elapsed() or 0.0,
            'wall_duration_s': time.monotonic() - self._first[1] if self._first else 0.0,
        }
