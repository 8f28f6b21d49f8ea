"""
One simulated platform's topics on the simulator node: the same for one platform or a world.

:class:`PlatformTopics` owns a platform's publishers (``odom``, ``joint_states``,
``leg_forces``, ``leg_forces/markers``, ``board/status``, ``robot_description``), its board
subscriptions (``board/motor_command``, ``board/program``) and their inbox, and turns a
:class:`~vibrobot_ros.simulator_core.Snapshot` into messages.  Topic names are relative,
under ``namespace`` (``''``: the node's own; ``'r1'``: ``r1/odom``, ...), and the frame ids
carry ``frame_prefix``.  The simulator node (:mod:`.simulator`) makes one per platform and
publishes ``/clock``, ``/tf`` and ``/diagnostics`` itself, once for all.
"""

from collections import deque
import math

from diagnostic_msgs.msg import KeyValue
from geometry_msgs.msg import TransformStamped, Vector3
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from vibrobot_interfaces.msg import BoardStatus, LegForces, MotorCommand, StepProgram
from visualization_msgs.msg import MarkerArray

from .board_messages import decode_program, program_from_msg, status_to_msg
from .common import (check_motor_command, DEFAULT_QOS, MOTOR_NAMES, SENSOR_QOS,
                     stamp_from_seconds, STATUS_QOS, STREAM_QOS)
from .viz_messages import DESCRIPTION_QOS, leg_force_markers
from ..analysis.critical_speeds import omega_sl
from ..board.status import BoardStatus as BoardReport
from ..description import robot_description
from ..odometry import MeanTwist
from ..physics.model import leg_positions

__all__ = ['PLATFORM_TOPICS', 'PlatformTopics', 'STATE_CODES']

#: LegForces.state for each motion state of the core.
STATE_CODES = {
    'stuck': LegForces.STATE_STUCK, 'sliding': LegForces.STATE_SLIDING,
    'pivot_A': LegForces.STATE_PIVOT_A, 'pivot_B': LegForces.STATE_PIVOT_B,
    'pivot_C': LegForces.STATE_PIVOT_C, 'tipped': LegForces.STATE_TIPPED,
}
#: A platform's topics whose published-message counts /diagnostics reports.
PLATFORM_TOPICS = ('odom', 'joint_states', 'leg_forces', 'board/status')


class PlatformTopics:
    """
    The ROS side of one simulated platform (see the module docstring).

    ``node``: the simulator node; ``lock``: the lock that guards the core and the inbox;
    ``core``:
    the platform's :class:`~vibrobot_ros.simulator_core.SimulatorCore`; ``params``: its
    :class:`~vibrobot_ros.params.Params`; ``twist_window_s``: the odom twist's averaging
    window (0: instantaneous); ``markers_period_s``: 0 = no markers.
    """

    def __init__(self, node, lock, core, params, namespace='', frame_prefix='',
                 twist_window_s=0.5, markers_period_s=0.1):
        self.node = node
        self.lock = lock
        self.core = core
        self.params = params
        self.name = namespace
        self.ns = namespace + '/' if namespace else ''
        self.prefix = frame_prefix
        self.inbox = deque()        # host messages for the board, applied between ticks
        self.rejected = 0
        self.published = dict.fromkeys(PLATFORM_TOPICS, 0)
        self.markers_period = markers_period_s
        self.markers_due = 0.0
        self._twist_window = twist_window_s
        self._mean_twist = self._make_mean_twist()
        self._twist_reset = False
        self._tip_logged = False
        self.logged_failure = ''    # the core's failure, once logged
        ns = self.ns
        self._odom_pub = node.create_publisher(Odometry, ns + 'odom', STREAM_QOS)
        self._joint_pub = node.create_publisher(JointState, ns + 'joint_states', SENSOR_QOS)
        self._legs_pub = node.create_publisher(LegForces, ns + 'leg_forces', SENSOR_QOS)
        self._status_pub = node.create_publisher(BoardStatus, ns + 'board/status', STATUS_QOS)
        self._description_pub = node.create_publisher(String, ns + 'robot_description',
                                                      DESCRIPTION_QOS)
        self._markers_pub = node.create_publisher(MarkerArray, ns + 'leg_forces/markers',
                                                  SENSOR_QOS)
        # raw: bytes that do not decode are refused here instead of stopping the node
        self._subs = [
            node.create_subscription(MotorCommand, ns + 'board/motor_command',
                                     self.motor_command_callback, DEFAULT_QOS, raw=True),
            node.create_subscription(StepProgram, ns + 'board/program',
                                     self.program_callback, DEFAULT_QOS, raw=True)]
        self._init_messages()
        self.publish_description()

    def _make_mean_twist(self):
        if self._twist_window <= 0.0:
            return None
        return MeanTwist(self._twist_window, min(
            float(omega_sl(self.params.platform, k)) for k in ('translation', 'rotation')))

    @property
    def label(self):
        """How the log names this platform: '' alone, 'r1: ' in a world."""
        return f'{self.name}: ' if self.name else ''

    # -- host messages (executor thread) ----------------------------------------------
    def refuse(self, what, reason):
        """Count a refused host message and report it on board/status."""
        with self.lock:
            self.rejected += 1
            self.core.board.reject(f'{what}: {reason}')
        self.node.get_logger().warning(f'{self.label}refused {what}: {reason}',
                                       throttle_duration_sec=1.0)

    def motor_command_callback(self, data):
        """Check a MotorCommand (raw bytes) and queue it for the board's next tick."""
        msg, values, sin_term, cos_term, reason = check_motor_command(data)
        if reason:
            self.refuse(f'MotorCommand on {self.ns}board/motor_command', reason)
            return
        if msg.mode == MotorCommand.VOLTAGE:
            item = ('voltage', values.tolist(), sin_term.tolist(), cos_term.tolist())
        else:
            item = ('omega', values.tolist())
        with self.lock:
            self.inbox.append(item)

    def program_callback(self, data):
        """Check a StepProgram (raw bytes) and queue it for the board's next tick."""
        msg, reason = decode_program(data)
        if msg is not None:
            program, append, reason = program_from_msg(msg)
        if reason:
            self.refuse(f'StepProgram on {self.ns}board/program', reason)
            return
        with self.lock:
            self.inbox.append(('program', program, append))

    def apply_inbox(self):
        """Hand the queued host messages to the board (lock held, between ticks)."""
        board = self.core.board
        while self.inbox:
            item = self.inbox.popleft()
            if item[0] == 'voltage':
                reason = board.command_voltages(*item[1:])
            elif item[0] == 'omega':
                reason = board.command_speeds(item[1])
            elif item[1].blocks or item[2]:
                reason = board.load_program(item[1], append=item[2])
            else:
                reason = board.stop(f'stopped by program {item[1].program_id}')
            if reason:
                self.rejected += 1
                self.node.get_logger().warning(f'{self.label}board refused a command: '
                                               f'{reason}', throttle_duration_sec=1.0)

    def was_reset(self):
        """After a reset of the core (lock held): drop the queue, restart the twist mean."""
        self.inbox.clear()
        self._twist_reset = True
        self._tip_logged = False
        self.logged_failure = ''

    def set_params(self, params):
        """Use new (validated) parameters (lock held): the core and the URDF; state kept."""
        self.core.set_params(params)
        self.params = params
        self.publish_description()

    # -- messages (the simulation thread) ----------------------------------------------
    def _init_messages(self):
        self._odom = Odometry()
        odom_frame, base_frame = self.prefix + 'odom', self.prefix + 'base_link'
        self._odom.header.frame_id = odom_frame
        self._odom.child_frame_id = base_frame
        self._joints = JointState()
        self._joints.name = list(MOTOR_NAMES)
        self.transform = TransformStamped()
        self.transform.header.frame_id = odom_frame
        self.transform.child_frame_id = base_frame
        self._legs = LegForces()
        self._legs.header.frame_id = base_frame
        self._legs.friction = [Vector3(), Vector3(), Vector3()]
        self._status_msg = BoardStatus()

    def publish(self, snap, t=None, marker_scale=0.05):
        """
        Publish a snapshot; return the transform to put on ``/tf``, or None.

        ``t``: the stamp [s] (default the snapshot's; a lost platform in a world is
        stamped with the world's clock).
        """
        count = self.published
        logger = self.node.get_logger()
        for report in snap.reports:
            self._status_pub.publish(status_to_msg(self._offset(report), self._status_msg))
            count['board/status'] += 1
            if report.event_name in ('fault', 'rejected'):
                logger.warning(f'{self.label}board {report.event_name}: {report.message}')
        for te, kind, index in snap.events:
            if kind in ('tip', 'hop') and not self._tip_logged:
                self._tip_logged = True
                logger.warning(
                    f'{self.label}platform {"hopped" if kind == "hop" else "tipped"} (leg '
                    f'{"ABC"[index] if 0 <= index < 3 else "?"} at t = {te:.6f} s); the '
                    'platform is no longer integrated until ~/reset')
        t = snap.t if t is None else t
        stamp = stamp_from_seconds(t)
        x, y, psi = (float(v) for v in snap.pose)
        qz, qw = math.sin(0.5 * psi), math.cos(0.5 * psi)
        odom = self._odom
        odom.header.stamp = stamp
        pos, ori = odom.pose.pose.position, odom.pose.pose.orientation
        pos.x, pos.y, ori.z, ori.w = x, y, qz, qw
        if self._mean_twist is None:
            vx, vy, wz = (float(v) for v in snap.twist)
        else:
            if self._twist_reset:
                self._twist_reset = False
                self._mean_twist.clear()
            vx, vy, wz = self._mean_twist.update(snap.t, (x, y, psi), snap.twist, snap.speeds)
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = vx, vy
        odom.twist.twist.angular.z = wz
        self._odom_pub.publish(odom)
        count['odom'] += 1
        joints = self._joints
        joints.header.stamp = stamp
        joints.position = snap.angles.tolist()
        joints.velocity = snap.speeds.tolist()
        joints.effort = snap.torques.tolist()
        self._joint_pub.publish(joints)
        count['joint_states'] += 1
        report = snap.legs
        if report is not None:
            legs = self._legs
            legs.header.stamp = stamp
            legs.normal = report.normal.tolist()
            for vec, (fx, fy) in zip(legs.friction, report.friction.tolist()):
                vec.x, vec.y = fx, fy
            legs.sliding = [bool(v) for v in report.sliding]
            legs.state = STATE_CODES[report.state]
            legs.mode = snap.mode
            self._legs_pub.publish(legs)
            count['leg_forces'] += 1
            if self.markers_period and t >= self.markers_due:
                self.markers_due = t + self.markers_period
                self._markers_pub.publish(leg_force_markers(
                    report, self._legs_xy, self.prefix + 'base_link', stamp, marker_scale,
                    0.02 * self.params.platform.l))
        if not snap.tf:
            return None
        tf = self.transform
        tf.header.stamp = stamp
        tr, rot = tf.transform.translation, tf.transform.rotation
        tr.x, tr.y, rot.z, rot.w = x, y, qz, qw
        return tf

    def publish_description(self):
        """Publish the URDF of the current parameters on robot_description (latched)."""
        self._legs_xy = leg_positions(self.params.platform)
        self._description_pub.publish(String(data=robot_description(self.params,
                                                                    self.prefix)))

    def _offset(self, report):
        """Return a board report on the published clock (board time restarts at a reset)."""
        shift = self.core.t - self.core.bs.t
        if not shift:
            return report
        return BoardReport(**{**report.__dict__, 't': report.t + shift})

    def diagnostic_values(self):
        """Return this platform's KeyValues (lock held): state, board, refusals, counts."""
        core = self.core
        board = core.board
        return ([KeyValue(key='state', value=core.bs.sim.state),
                 KeyValue(key='board_state', value=board.state),
                 KeyValue(key='board_fault', value=board.fault),
                 KeyValue(key='rejected_commands', value=str(self.rejected))]
                + [KeyValue(key=f'published {self.ns}{topic}', value=str(n))
                   for topic, n in self.published.items()])
