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
from ..planning import pose_error
from ..planning.programs import segment_targets

__all__ = ['DemoClient']

_KINDS = {'translate': PathSegment.TRANSLATE, 'rotate': PathSegment.ROTATE}


def _pose_dict(pose):
    return {'x_m': pose[0], 'y_m': pose[1], 'psi_rad': pose[2]}


class DemoClient:
    """Send one path goal, follow its feedback, and report per segment from the result."""

    def __init__(self, segments, max_step):
        self._segments = list(segments)
        self._max_step = float(max_step)
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = Node('vibrobot_demo', context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._client = ActionClient(self._node, FollowPath, 'follow_path')
        # kept serialized, decoded when read
        self._odom_sub = self._node.create_subscription(Odometry, 'odom', self._on_odom,
                                                        DEFAULT_QOS, raw=True)
        self._odom_raw = None
        self._latest = (None, None)  # newest decoded (x, y, psi), its sim time [s]
        self._first = None           # (sim time, wall time, pose) at goal start
        self._feedback = None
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
                            seconds_of(msg.header.stamp))
        return self._latest

    @property
    def _pose(self):
        """Newest pose (x, y, psi) from odom, or None."""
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
        """Wait for the action server, odom, and the recorder's subscription to odom."""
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
                                   f'server: {self._client.server_is_ready()}, odom: '
                                   f'{self._pose is not None}, recorder: {recorder})')

    # -- the goal ---------------------------------------------------------------------------------
    def send_goal(self):
        """Send the path; returns once the goal was accepted."""
        goal = FollowPath.Goal(max_step=self._max_step)
        for s in self._segments:
            goal.segments.append(PathSegment(kind=_KINDS[s.kind], distance=s.distance,
                                             direction=s.direction, angle=s.angle,
                                             step_size=s.step_size))
        self._first = (self._stamp, time.monotonic(), self._pose)
        future = self._client.send_goal_async(goal, feedback_callback=self._on_feedback)
        while not future.done():
            self.spin(0.1)
        self._goal_handle = future.result()
        if not self._goal_handle.accepted:
            raise RuntimeError('the planner rejected the path goal')
        self._result_future = self._goal_handle.get_result_async()

    def _on_feedback(self, msg):
        self._feedback = msg.feedback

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
        """One line: segment, revolutions, sim time, real-time factor."""
        fb = self._feedback
        if fb is None or self._stamp is None or self._first[0] is None:
            return 'waiting for the first feedback ...'
        sim = self._stamp - self._first[0]
        wall = time.monotonic() - self._first[1]
        return (f'segment {fb.segment_index + 1}/{n_segments}  revolutions {fb.cycles_done}/'
                f'{fb.cycles_total}  sim {sim:.3f} s  real-time factor {sim / wall:.2f}  '
                f'x {fb.x * 1e6:.2f} um  y {fb.y * 1e6:.2f} um  psi {fb.psi * 1e3:.3f} mrad')

    def report(self, plan, wall_duration):
        """Return the summary data: per segment target vs achieved, the final pose, totals."""
        result = self._result
        start = self._first[2] if self._first else (0.0, 0.0, 0.0)
        ends = list(zip(result.segment_x, result.segment_y, result.segment_psi))
        segments = []
        seg_start = start
        for i, (seg, sp) in enumerate(zip(self._segments, plan.segments)):
            end = ends[i] if i < len(ends) and not math.isnan(ends[i][0]) else None
            if seg.kind == 'translate':
                target = seg.distance
                achieved = math.nan
                if end is not None:
                    heading = seg_start[2] + seg.direction
                    achieved = ((end[0] - seg_start[0]) * math.cos(heading)
                                + (end[1] - seg_start[1]) * math.sin(heading))
            else:
                target = seg.angle
                achieved = end[2] - seg_start[2] if end is not None else math.nan
            segments.append({'kind': seg.kind, 'target': target, 'achieved': achieved,
                             'end_pose': _pose_dict(end) if end is not None else None,
                             'steps': int(sp.steps), 'step_size': float(sp.step_size),
                             'notes': list(sp.notes)})
            if end is not None:
                seg_start = end
        target = segment_targets(plan.segments, start)[-1] if plan.segments else start
        final = (result.x, result.y, result.psi)
        sim = (self._stamp - self._first[0]) if self._stamp is not None else 0.0
        return {
            'segments': segments,
            'success': bool(result.success),
            'message': result.message,
            'start_pose': _pose_dict(start),
            'final_pose': _pose_dict(final),
            'target_pose': _pose_dict(target),
            'final_error_m': pose_error('translate', final, target),
            'final_error_rad': pose_error('rotate', final, target),
            'error_m': result.error_m,
            'error_rad': result.error_rad,
            'cycles': int(self._feedback.cycles_done) if self._feedback else 0,
            'sim_duration_s': sim,
            'wall_duration_s': wall_duration,
            'real_time_factor': sim / wall_duration if wall_duration > 0 else math.nan,
            'notes': list(plan.notes),
        }
