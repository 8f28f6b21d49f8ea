"""
View node: the robot's topics on a Foxglove WebSocket server, for users without RViz.

``vibrobot view`` (or ``vibrobot bringup --view``, ``vibrobot demo --view``) runs it in its
own process; ``ros2 run vibrobot_ros view`` on a ROS 2 install::

    vibrobot-view --ros-args -p port:=8765

Open ``ws://localhost:8765`` in the Foxglove app and import
``config/foxglove/vibrobot_layout.json`` (README, "Watch it live").

Per robot (``robots``: namespaces, default this node's own), relayed at ``rate_hz``
(wall time) and decimated from the simulator's streams, the newest message each time
(:mod:`vibrobot_ros.viewer.relay`; the subscriptions are best effort, depth 1, so the
simulator never waits for this node):

- as ROS 2 messages (schema ``ros2msg``, the CDR bytes unchanged, the topic names of a
  recording, so the same layout replays ``vibrobot record``'s bags): ``odom``,
  ``joint_states``, ``leg_forces``, ``leg_forces/markers``, ``board/status`` and
  ``robot_description`` (latched: sent again to every new subscriber), and ``/tf``;
- made here (:mod:`vibrobot_ros.viewer.scene`, Foxglove schemas): ``view/scene``
  (foxglove.SceneUpdate: the platform's triangle, heading and eccentric masses at their
  joint angles, drawn from robot_description, and the trail of its path), ``view/pose``
  (foxglove.PoseInFrame, stamped as the odom message it comes from) and
  ``view/progress`` (JSON: the planner's ``follow_path`` feedback).

The server binds ``address`` (127.0.0.1: this machine only) on ``port`` (0: a free one,
logged).
"""

import math
import time

import foxglove
from foxglove.channels import PoseInFrameChannel, SceneUpdateChannel
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, LegForces
from visualization_msgs.msg import MarkerArray

from .common import double_descriptor, run_until_signal
from .viz_messages import DESCRIPTION_QOS
from ..viewer.relay import json_channel, Passthrough, SubscriptionListener
from ..viewer.scene import parse_robot, pose_in_frame, scene_update, Trail

__all__ = ['DEFAULT_PORT', 'RELAYED', 'ViewNode', 'main']

DEFAULT_PORT = 8765
#: Relative topic -> message type, relayed as ROS 2 messages for every robot.
RELAYED = {
    'odom': Odometry,
    'joint_states': JointState,
    'leg_forces': LegForces,
    'leg_forces/markers': MarkerArray,
    'board/status': BoardStatus,
    'robot_description': String,
}
#: The newest sample only: a viewer that falls behind skips samples, the publisher never waits.
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
PROGRESS_FIELDS = {
    'segment_index': 'segment being executed (0-based)',
    'cycles_done': 'motor revolutions done in the whole path',
    'cycles_total': 'motor revolutions of the whole program',
    'fraction': 'cycles_done / cycles_total',
}


def _type_name(msg_type):
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


class _Robot:
    """One robot's relays, scene state and derived channels."""

    def __init__(self, node, namespace, context, listener):
        prefix = namespace.rstrip('/') + '/' if namespace else ''
        self.relays = {}
        for name, msg_type in RELAYED.items():
            latched = name == 'robot_description'
            relay = Passthrough(node.resolve_topic_name(prefix + name), _type_name(msg_type),
                                latched, context)
            node._keep.append(node.create_subscription(
                msg_type, prefix + name, relay.offer,
                DESCRIPTION_QOS if latched else LATEST_QOS, raw=True))
            listener.add(relay)
            self.relays[name] = relay
        node._keep.append(node.create_subscription(
            FollowPath.Impl.FeedbackMessage, prefix + 'follow_path/_action/feedback',
            self.feedback_callback, LATEST_QOS))
        base = node.resolve_topic_name(prefix + 'view').rsplit('/', 1)[0]
        self.scene = SceneUpdateChannel(f'{base}/view/scene', context=context)
        self.pose = PoseInFrameChannel(f'{base}/view/pose', context=context)
        self.progress = json_channel(f'{base}/view/progress', 'vibrobot.FollowPathProgress',
                                     PROGRESS_FIELDS, context)
        self.trail = Trail(node.get_parameter('trail_min_step_m').value,
                           node.get_parameter('trail_max_points').value)
        self.robot = None
        self._description = None
        self._odom = None
        self._stamp_ns = -1
        self._feedback = None
        self.feedbacks = 0
        self._listener = listener
        self._logger = node.get_logger()

    def feedback_callback(self, msg):
        """Keep the planner's newest feedback."""
        self._feedback = msg.feedback
        self.feedbacks += 1

    def _update_robot(self):
        data = self.relays['robot_description'].latest
        if data is None or data is self._description:
            return
        self._description = data
        try:
            self.robot = parse_robot(deserialize_message(data, String).data)
        except ValueError as exc:
            self.robot = None
            self._logger.warning(f'robot_description not drawn: {exc}')

    def tick(self):
        """Forward the newest messages; draw the scene and the pose from the newest odom."""
        self._update_robot()
        odom = self.relays['odom'].latest
        for relay in self.relays.values():
            relay.forward()
        if odom is not None and odom is not self._odom:
            self._odom = odom
            self._draw(deserialize_message(odom, Odometry))
        if self._feedback is not None:
            fb, self._feedback = self._feedback, None
            total = int(fb.cycles_total)
            self.progress.log({'segment_index': int(fb.segment_index),
                               'cycles_done': int(fb.cycles_done), 'cycles_total': total,
                               'fraction': fb.cycles_done / total if total else 0.0})

    def _draw(self, msg):
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y, q.z, q.w)):
            return
        if stamp_ns < self._stamp_ns:   # time went back: another simulator run
            self.trail.clear()
        self._stamp_ns = stamp_ns
        psi = 2.0 * math.atan2(q.z, q.w)
        self.trail.add(p.x, p.y)
        angles = None
        joints = self.relays['joint_states'].latest
        if joints is not None and self.robot is not None and \
                self._listener.subscribers(self.scene.topic()):
            js = deserialize_message(joints, JointState)
            by_name = dict(zip(js.name, js.position))
            if all(name in by_name for name in self.robot.joints):
                angles = [by_name[name] for name in self.robot.joints]
        frame = msg.header.frame_id
        if self._listener.subscribers(self.pose.topic()):
            self.pose.log(pose_in_frame(stamp_ns, frame, p.x, p.y, psi))
        if self._listener.subscribers(self.scene.topic()):
            self.scene.log(scene_update(stamp_ns, frame, p.x, p.y, psi, self.robot, angles,
                                        self.trail))


class ViewNode(Node):
    """ROS 2 adapter of :mod:`vibrobot_ros.viewer`: subscriptions in, a Foxglove server out."""

    def __init__(self, node_name='view', **kwargs):
        super().__init__(node_name, **kwargs)
        self._declare_parameters()
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        self._keep = []
        self._foxglove = foxglove.Context()
        listener = SubscriptionListener()
        robots = list(get('robots')) or ['']
        self._robots = [_Robot(self, ns, self._foxglove, listener) for ns in robots]
        self._tf = Passthrough('/tf', _type_name(TFMessage), context=self._foxglove)
        self._keep.append(self.create_subscription(TFMessage, '/tf', self._tf.offer,
                                                   LATEST_QOS, raw=True))
        address, port = get('address'), get('port')
        try:
            self._server = foxglove.start_server(
                name='vibrobot_ros', host=address, port=port, server_listener=listener,
                context=self._foxglove)
        except Exception as exc:  # noqa: BLE001 -- the SDK raises RuntimeError subclasses
            raise ValueError(f"cannot serve on {address}:{port} (parameters 'address', "
                             f"'port'): {exc}") from None
        self.period = 1.0 / get('rate_hz')
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        topics = ', '.join(robot.relays['odom'].topic.rsplit('/', 1)[0] or '/'
                           for robot in self._robots)
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{address}:{self._server.port} (robots: '
            f'{topics}), {get("rate_hz"):g} Hz')

    def _declare_parameters(self):
        self.declare_parameter('port', DEFAULT_PORT, ParameterDescriptor(
            description='TCP port of the Foxglove WebSocket server; 0 = a free one (logged) '
                        '(read at start-up)', type=ParameterType.PARAMETER_INTEGER,
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)]))
        self.declare_parameter('address', '127.0.0.1', ParameterDescriptor(
            description='address the server binds to; 127.0.0.1 = this machine only '
                        '(read at start-up)', type=ParameterType.PARAMETER_STRING,
            read_only=True))
        self.declare_parameter('rate_hz', 30.0, double_descriptor(
            'display rate [Hz, wall time]: the scene, the pose and the newest message of '
            'each relayed topic, this often at most', 1.0, 120.0))
        self.declare_parameter('robots', [''], ParameterDescriptor(
            description="namespaces of the robots to show, e.g. ['/r1', '/r2']; '' = this "
                        "node's own (read at start-up)",
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        self.declare_parameter('trail_min_step_m', 0.2e-6, double_descriptor(
            'spacing of the trail points: a point when the platform has moved this far [m]',
            0.0, 1.0, read_only=True))
        self.declare_parameter('trail_max_points', 20000, ParameterDescriptor(
            description='length of the trail [points]; the oldest are dropped (read at '
                        'start-up)', type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=2, to_value=1_000_000, step=1)]))

    def _on_set_parameters(self, parameters):
        for p in parameters:
            if p.name == 'rate_hz' and not math.isfinite(p.value):
                return SetParametersResult(successful=False, reason='rate_hz must be finite')
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters):
        for p in parameters:
            if p.name == 'rate_hz':
                self.period = 1.0 / p.value

    @property
    def port(self):
        """The port the server listens on."""
        return self._server.port

    @property
    def taken(self):
        """Messages taken from the middleware so far (all subscriptions)."""
        relays = [r for robot in self._robots for r in robot.relays.values()] + [self._tf]
        return sum(r.received for r in relays) + sum(r.feedbacks for r in self._robots)

    def timer_callback(self):
        """Display tick: forward and draw what arrived since the last one."""
        self._tf.forward()
        for robot in self._robots:
            robot.tick()

    def destroy_node(self):
        """Stop the server (its clients are disconnected), then destroy the node."""
        server = getattr(self, '_server', None)
        if server is not None:
            relays = [r for robot in self._robots for r in robot.relays.values()] + [self._tf]
            sent = sum(r.forwarded for r in relays)
            self.get_logger().info(f'relayed {sent} messages (each the newest at a display '
                                   'tick; the middleware kept one sample per topic)')
            server.stop()
            self._server = None
        return super().destroy_node()


def spin_at_display_rate(node, executor, stopped):
    """
    Take the messages once per display tick, then draw: the node sleeps in between.

    Every subscription holds one sample (best effort, depth 1), so what arrives
    between two ticks replaces what was there in the middleware, and this process
    wakes ``rate_hz`` times a second instead of once per message (2,000 a second
    from a simulator publishing at 500 Hz).  A tick that comes late is not caught up.
    """
    due = time.monotonic()
    while not stopped():
        now = time.monotonic()
        if now < due:
            time.sleep(min(due - now, 0.1))
            continue
        due = max(due + node.period, now)
        # One wait for the middleware, then its ready callbacks (the executor keeps the
        # wait's results between spin_once calls); stop at the first call that takes no
        # message, as each further call waits again.
        while True:
            taken = node.taken
            executor.spin_once(timeout_sec=0.0)
            if node.taken == taken:
                break
        node.timer_callback()


def main(args=None):
    """Run the view node until SIGINT/SIGTERM; return the exit status."""
    return run_until_signal(ViewNode, 'view', args=args, spin=spin_at_display_rate)


if __name__ == '__main__':
    raise SystemExit(main())
