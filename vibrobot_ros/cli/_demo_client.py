"""The demo's ROS side: a FollowPath action client that also watches /odom and /clock."""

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

from ..nodes.common import DEFAULT_QOS
from ..nodes.planner import yaw_of

__all__ = ['DemoClient']

_KINDS = {'translate': PathSegment.TRANSLATE, 'rotate': PathSegment.ROTATE}


def _pose_dict(pose):
    return {'x_m': pose[0], 'y_m': pose[1], 'psi_rad': pose[2]}


class DemoClient:
    """Send one path goal, follow its feedback and the pose, and report per segment."""

    def __init__(self, segments, max_step):
        self._segments = list(segments)
        self._max_step = float(max_step)
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = Node('vibrobot_demo', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._client = ActionClient(self._node, FollowPath, '/follow_path')
        # ~1 kHz: kept serialized, decoded when read (decoding each loads the machine)
        self._odom_sub = self._node.create_subscription(Odometry, '/odom', self._on_odom,
                                                        DEFAULT_QOS, raw=True)
        self._odom_raw = None
        self._latest = (None, None)  # newest decoded (x, y, psi), its sim time [s]
        self._first = None           # (sim time, wall time) at goal start
        self._feedback = None
        self._boundaries = {}        # segment index -> pose when it started
        self._goal_handle = None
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
                            msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        return self._latest

    @property
    def _pose(self):
        """Newest pose (x, y, psi) from /odom, or None."""
        return self._decoded()[0]

    @property
    def _stamp(self):
        """Sim time [s] of that pose, or None."""
        return self._decoded()[1]

    def spin(self, timeout):
        """Process callbacks for up to ``timeout`` seconds."""
        self._executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds):
        """Process callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.05)

    def close(self):
        """Destroy the node and shut this client's context down."""
        try:
            self._executor.shutdown()
            self._node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self._context)

    # -- start-up ------------------------------------------------------------------------------
    def wait_ready(self, group, timeout, interrupted):
        """Wait for the action server, /odom, and the recorder's subscription to /odom."""
        end = time.monotonic() + timeout
        while True:
            self.spin(0.1)
            recorder = any(info.node_name == 'recorder' for info in
                           self._node.get_subscriptions_info_by_topic('/odom'))
            if self._client.server_is_ready() and self._pose is not None and recorder:
                return
            dead = group.exited()
            if dead:
                raise RuntimeError(f'{dead[0][0]} exited with status {dead[0][1]} during '
                                   f'start-up (see {group.log_path(dead[0][0])})')
            if interrupted:
                raise KeyboardInterrupt
            if time.monotonic() > end:
                raise RuntimeError(f'the nodes were not ready after {timeout:g} s (action '
                                   f'server: {self._client.server_is_ready()}, /odom: '
                                   f'{self._pose is not None}, recorder: {recorder})')

    # -- the goal ---------------------------------------------------------------------------------
    def send_goal(self):
        """Send the path; returns once the goal was accepted."""
        goal = FollowPath.Goal(max_step=self._max_step)
        for s in self._segments:
            goal.segments.append(PathSegment(kind=_KINDS[s.kind], distance=s.distance,
                                             direction=s.direction, angle=s.angle,
                                             step_size=s.step_size))
        self._first = (self._stamp, time.monotonic())
        self._boundaries[0] = self._pose
        future = self._client.send_goal_async(goal, feedback_callback=self._on_feedback)
        while not future.done():
            self.spin(0.1)
        self._goal_handle = future.result()
        if not self._goal_handle.accepted:
            raise RuntimeError('the planner rejected the path goal')
        self._result_future = self._goal_handle.get_result_async()

    def _on_feedback(self, msg):
        fb = msg.feedback
        self._feedback = fb
        if fb.segment_index not in self._boundaries and self._pose is not None:
            for i in range(1, fb.segment_index + 1):
                self._boundaries.setdefault(i, self._pose)

    @property
    def finished(self):
        """True once the goal has a result."""
        if self._result is None and self._goal_handle is not None and \
                self._result_future.done():
            response = self._result_future.result()
            self._result, self._status = response.result, response.status
        return self._result is not None

    def cancel(self):
        """Ask the planner to cancel the goal."""
        if self._goal_handle is not None:
            self._goal_handle.cancel_goal_async()

    def progress_line(self, n_segments):
        """One line: segment, cycles, sim time, real-time factor."""
        fb = self._feedback
        if fb is None or self._stamp is None or self._first[0] is None:
            return 'waiting for the first feedback ...'
        sim = self._stamp - self._first[0]
        wall = time.monotonic() - self._first[1]
        return (f'segment {fb.segment_index + 1}/{n_segments}  cycles {fb.cycles_done}/'
                f'{fb.cycles_total}  sim {sim:.3f} s  real-time factor {sim / wall:.2f}  '
                f'x {fb.x * 1e6:.2f} um  y {fb.y * 1e6:.2f} um  psi {fb.psi * 1e3:.3f} mrad')

    def final_pose(self):
        """Return the newest pose after the nodes stopped, as summary.json's final_pose."""
        self.spin_for(0.3)
        pose = self._pose
        self.close()
        return _pose_dict(pose)

    def report(self, plan, wall_duration):
        """Return the summary data: per segment target vs achieved, totals."""
        result = self._result
        end_pose = self._pose
        segments = []
        for i, (seg, sp) in enumerate(zip(self._segments, plan.segments)):
            start = self._boundaries.get(i)
            stop = self._boundaries.get(i + 1, end_pose)
            if seg.kind == 'translate':
                target = seg.distance
                if start is None or stop is None:
                    achieved = 0.0
                else:
                    dx, dy = stop[0] - start[0], stop[1] - start[1]
                    heading = start[2] + seg.direction
                    achieved = dx * math.cos(heading) + dy * math.sin(heading)
            else:
                target = seg.angle
                achieved = 0.0 if start is None or stop is None else stop[2] - start[2]
            segments.append({'kind': seg.kind, 'target': target, 'achieved': achieved,
                             'steps': int(sp.steps), 'step_size': float(sp.step_size),
                             'notes': list(sp.notes)})
        sim = (self._stamp - self._first[0]) if self._stamp is not None else 0.0
        return {
            'segments': segments,
            'success': bool(result.success),
            'message': result.message,
            'error_m': result.error_m,
            'error_rad': result.error_rad,
            'cycles': int(self._feedback.cycles_done) if self._feedback else 0,
            'sim_duration_s': sim,
            'wall_duration_s': wall_duration,
            'real_time_factor': sim / wall_duration if wall_duration > 0 else math.nan,
            'notes': list(plan.notes),
        }
