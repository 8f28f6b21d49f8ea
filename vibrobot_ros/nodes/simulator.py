"""
Simulator node: the platform physics and its motor board, in one loop on simulation time.

``ros2 run vibrobot_ros simulator`` (console script ``vibrobot-simulator``)::

    vibrobot-simulator --ros-args --params-file config/platform.yaml -p real_time_factor:=0

The board (:mod:`vibrobot_ros.board`: speed loop, phase lock, revolution
count, angle stops, watchdog, block queue) runs inside the integration, tick
by tick (``board.rate_hz``), so a program gives the same trajectory however
loaded the host is (:class:`~vibrobot_ros.simulator_core.SimulatorCore`).

Topics (relative names; reliable, keep last 10, volatile unless said):

- subscribes ``board/motor_command`` (vibrobot_interfaces/MotorCommand: VOLTAGE
  or OMEGA) and ``board/program`` (vibrobot_interfaces/StepProgram): what the
  driver forwards, as a real board takes it.  Bytes that do not decode and
  fields that fail the checks are refused with a throttled warning naming
  the field, and reported on ``board/status``; the node runs on.
- publishes ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, twist in
  base_link: the mean over ``odom_twist_window_s``, :mod:`vibrobot_ros.odometry`)
  and ``joint_states`` (``motor_d/e/f``: angle [rad], speed [rad/s], torque
  [N m]) at ``publish_rate_hz``; ``/tf`` at ``tf_rate_hz``;
  ``leg_forces`` (vibrobot_interfaces/LegForces, with the operating mode) at
  ``leg_forces_rate_hz``; ``board/status`` (vibrobot_interfaces/BoardStatus,
  keep last 100) on every board event and periodically; ``/clock`` every
  publish tick with ``publish_clock`` (on by default); ``/diagnostics`` at
  1 Hz wall time (real-time factor, board state, refused commands, messages
  published per topic: ``published odom``, ...);
  ``robot_description`` (std_msgs/String, the URDF of :mod:`vibrobot_ros.description`;
  transient local, republished when the platform parameters change) and
  ``leg_forces/markers`` (visualization_msgs/MarkerArray, force arrows) at
  ``markers_rate_hz``, for RViz and Foxglove.  Frame ids carry ``frame_prefix``.
  The log has a line when the simulation starts, pauses, falls behind or fails;
  the periodic figures are at DEBUG.
- services ``~/reset`` (vibrobot_interfaces/Reset) and ``~/pause``
  (std_srvs/SetBool).

Pacing: ``real_time_factor`` > 0 paces the publish ticks against the wall
clock; every tick is integrated and published, and a host that cannot keep
up makes the simulation fall behind the wall clock (``/diagnostics`` says by
how much), never skip.  0 runs as fast as the CPU allows (tests and CI).
"""

from collections import deque
import math
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped, Vector3
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import BoardStatus, LegForces, MotorCommand, StepProgram
from vibrobot_interfaces.srv import Reset
from visualization_msgs.msg import MarkerArray

from .board_messages import decode_program, program_from_msg, status_to_msg
from .common import (
    check_board_update, check_motor_command, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, MOTOR_NAMES,
    run_until_signal, stamp_from_seconds, STATUS_QOS,
)
from .viz_messages import DESCRIPTION_QOS, leg_force_markers
from ..analysis.critical_speeds import omega_sl
from ..board.limits import MOTORS
from ..board.status import BoardStatus as BoardReport
from ..description import robot_description
from ..odometry import MeanTwist
from ..physics import simulation
from ..physics.model import leg_positions
from ..simulator_core import RealTimePacer, SimulatorCore

__all__ = ['MOTOR_MODELS', 'SimulatorNode', 'main']

#: Values of ``motor_model``: what the simulated board drives.
MOTOR_MODELS = ('dc', 'ideal')
#: LegForces.state for each motion state of the core.
STATE_CODES = {
    'stuck': LegForces.STATE_STUCK, 'sliding': LegForces.STATE_SLIDING,
    'pivot_A': LegForces.STATE_PIVOT_A, 'pivot_B': LegForces.STATE_PIVOT_B,
    'pivot_C': LegForces.STATE_PIVOT_C, 'tipped': LegForces.STATE_TIPPED,
}
REPORT_PERIOD_S = 1.0     # /diagnostics and the debug log line, wall time
#: Topics whose published-message counts /diagnostics reports (``published <topic>``).
PUBLISHED_TOPICS = ('odom', 'joint_states', '/tf', 'leg_forces', 'board/status', '/clock',
                    '/diagnostics')
_RATE_NAMES = ('publish_rate_hz', 'tf_rate_hz', 'leg_forces_rate_hz')


class SimulatorNode(Node):
    """ROS 2 adapter of :class:`~vibrobot_ros.simulator_core.SimulatorCore`."""

    def __init__(self, node_name='simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self._declare_node_parameters()
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        pose = self._initial_pose()
        model = get('motor_model')
        if model not in MOTOR_MODELS:
            raise ValueError(f"parameter 'motor_model' = {model!r} is not one of "
                             f'{", ".join(MOTOR_MODELS)}')
        simulation.warm_up()   # numba kernels loaded before the loop starts
        self._core = SimulatorCore(self._params, self._board_config, model,
                                   get('steps_per_cycle'), pose,
                                   *(get(name) for name in _RATE_NAMES))
        self._apply_failed_motors(get('failed_motors'))
        window = get('odom_twist_window_s')
        self._mean_twist = MeanTwist(window, min(
            float(omega_sl(self._params.platform, k)) for k in ('translation', 'rotation'))
        ) if window > 0.0 else None
        self._twist_reset = False
        self._rtf = get('real_time_factor')
        self._prefix = self._frame_prefix()
        self._markers_period = self._period(get('markers_rate_hz'))
        self._markers_due = 0.0
        self._lock = threading.Lock()
        self._inbox = deque()          # host messages for the board, applied between ticks
        self._paused = False
        self._restart = True
        self._rejected = 0
        self._published = dict.fromkeys(PUBLISHED_TOPICS, 0)   # messages sent, per topic
        self._logged_state = None
        self._stop = threading.Event()

        self._odom_pub = self.create_publisher(Odometry, 'odom', DEFAULT_QOS)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', DEFAULT_QOS)
        self._legs_pub = self.create_publisher(LegForces, 'leg_forces', DEFAULT_QOS)
        self._status_pub = self.create_publisher(BoardStatus, 'board/status', STATUS_QOS)
        self._tf_pub = self.create_publisher(TFMessage, '/tf', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._clock_pub = (self.create_publisher(Clock, '/clock', DEFAULT_QOS)
                           if get('publish_clock') else None)
        self._description_pub = self.create_publisher(String, 'robot_description',
                                                      DESCRIPTION_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, 'leg_forces/markers',
                                                  DEFAULT_QOS)
        # raw: bytes that do not decode are refused here instead of stopping the node
        self._command_sub = self.create_subscription(
            MotorCommand, 'board/motor_command', self.motor_command_callback, DEFAULT_QOS,
            raw=True)
        self._program_sub = self.create_subscription(
            StepProgram, 'board/program', self.program_callback, DEFAULT_QOS, raw=True)
        self._reset_srv = self.create_service(Reset, '~/reset', self.reset_callback)
        self._pause_srv = self.create_service(SetBool, '~/pause', self.pause_callback)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._init_messages()
        self._publish_description()
        self.get_logger().info(
            f'simulating platform and board ({model} motors, board at '
            f'{self._board_config.rate_hz:g} Hz), publishing at '
            f'{self._core.publish_rate_hz:g} Hz, real-time factor {self._rtf:g}, '
            f'start pose {pose.tolist()}')
        self._thread = threading.Thread(target=self._run, name='simulator-loop', daemon=True)
        self._thread.start()

    # -- parameters --------------------------------------------------------------------
    def _declare_node_parameters(self):
        self.declare_parameter('publish_rate_hz', 50.0, double_descriptor(
            'rate of odom and joint_states (and /clock) [Hz, simulation time]; rounded so '
            'that a publish tick is a whole number of board ticks', 1.0, 10000.0))
        self.declare_parameter('tf_rate_hz', 50.0, double_descriptor(
            'rate of /tf (odom -> base_link) [Hz, simulation time], at most '
            'publish_rate_hz; 0 = off', 0.0, 10000.0))
        self.declare_parameter('leg_forces_rate_hz', 50.0, double_descriptor(
            'rate of leg_forces [Hz, simulation time], at most publish_rate_hz; 0 = off',
            0.0, 10000.0))
        self.declare_parameter('real_time_factor', 1.0, double_descriptor(
            'simulation seconds per wall-clock second [-]: 1 = wall-clock pacing, '
            '0 = as fast as possible', 0.0, 1000.0))
        self.declare_parameter('odom_twist_window_s', 0.5, double_descriptor(
            'the twist on odom is the mean velocity over this window of simulation time '
            '(0 while the platform is at rest); 0 = the instantaneous velocity [s] (read '
            'at start-up)', 0.0, 100.0, read_only=True))
        self.declare_parameter('motor_model', 'dc', ParameterDescriptor(
            description='what the simulated board drives: dc (voltage-driven DC motors, '
                        'Eq. 10-11) or ideal (ideal speed sources, as in Sec. 7.2) '
                        '(read at start-up)',
            type=ParameterType.PARAMETER_STRING, read_only=True,
            additional_constraints='one of: ' + ', '.join(MOTOR_MODELS)))
        self.declare_parameter('failed_motors', '', ParameterDescriptor(
            description="fault injection: the motors (letters of 'DEF') whose driver "
                        'stage is dead (0 V whatever the board commands); empty = none',
            type=ParameterType.PARAMETER_STRING,
            additional_constraints="letters of 'DEF', e.g. 'E'"))
        self.declare_parameter('initial_pose', [0.0, 0.0, 0.0], ParameterDescriptor(
            description='start pose [x m, y m, psi rad] in odom (read at start-up)',
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=True,
            additional_constraints='3 finite numbers'))
        self.declare_parameter('publish_clock', True, ParameterDescriptor(
            description='publish simulation time on /clock every publish tick, for the '
                        'nodes that run with use_sim_time (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))
        self.declare_parameter('steps_per_cycle', 24, ParameterDescriptor(
            description='integrator steps per revolution of the fastest motor [-] '
                        '(read at start-up)',
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=8, to_value=1000, step=1)]))
        self.declare_parameter('frame_prefix', '', ParameterDescriptor(
            description="prefix of the published frame ids and URDF links ('r1/' gives "
                        'r1/odom, r1/base_link) (read at start-up)',
            type=ParameterType.PARAMETER_STRING, read_only=True,
            additional_constraints="empty, or a relative name ending in '/', e.g. 'r1/'"))
        self.declare_parameter('markers_rate_hz', 10.0, double_descriptor(
            'rate of leg_forces/markers (visualization_msgs/MarkerArray: friction and '
            'normal force arrows) [Hz, simulation time], taken from the leg_forces samples '
            '(so at most leg_forces_rate_hz); 0 = off', 0.0, 100.0))
        self.declare_parameter('marker_scale_m_per_n', 0.05, double_descriptor(
            'length of the force arrows per newton [m/N]', 1e-6, 10.0))

    def _frame_prefix(self):
        prefix = self.get_parameter('frame_prefix').value
        if prefix and (not prefix.endswith('/') or prefix.startswith('/')
                       or any(ch.isspace() for ch in prefix)):
            raise ValueError(f"parameter 'frame_prefix' = {prefix!r}: give '' or a relative "
                             "name ending in '/', e.g. 'r1/'")
        return prefix

    @staticmethod
    def _period(rate_hz):
        return 1.0 / rate_hz if rate_hz > 0.0 else 0.0

    def _initial_pose(self):
        pose = list(self.get_parameter('initial_pose').value)
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f"parameter 'initial_pose' must be 3 finite numbers "
                             f'[x, y, psi], got {pose!r}')
        return np.array(pose, dtype=float)

    @staticmethod
    def _failed_motor_reason(text):
        if not isinstance(text, str) or any(c not in MOTORS for c in text.upper()):
            return f"parameter 'failed_motors' = {text!r}: give letters of 'DEF' or ''"
        return ''

    def _apply_failed_motors(self, text):
        reason = self._failed_motor_reason(text)
        if reason:
            raise ValueError(reason)
        for i, name in enumerate(MOTORS):
            self._core.bs.fail_motor(i, name in text.upper())

    def _on_set_parameters(self, parameters):
        """Refuse invalid values with a reason (descriptor ranges are checked before)."""
        ok, reason, _ = check_platform_update(self._params, parameters)
        if ok:
            ok, reason, _ = check_board_update(self, parameters)
        for p in parameters:
            if not ok:
                break
            if p.name == 'failed_motors':
                reason = self._failed_motor_reason(p.value)
                ok = not reason
            elif p.name.startswith('board.'):
                reason = f'{p.name} is read at start-up (the board is powered up with it)'
                ok = False
            elif isinstance(p.value, float) and not math.isfinite(p.value):
                reason, ok = f'parameter {p.name!r} must be finite', False
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set_parameters(self, parameters):
        """Apply accepted values; the state is kept."""
        ok, _, params = check_platform_update(self._params, parameters)
        names = {p.name: p.value for p in parameters}
        with self._lock:
            if ok and params is not self._params:
                self._core.set_params(params)
                self._params = params
                self._publish_description()
                self.get_logger().info('platform parameters updated')
            if names.keys() & set(_RATE_NAMES):
                rates = [names.get(n, self.get_parameter(n).value) for n in _RATE_NAMES]
                self._core.set_rates(*rates)
                self._restart = True
            if 'markers_rate_hz' in names:
                self._markers_period = self._period(names['markers_rate_hz'])
                self._markers_due = 0.0
            if 'real_time_factor' in names:
                self._rtf = names['real_time_factor']
                self._restart = True
            if 'failed_motors' in names:
                self._apply_failed_motors(names['failed_motors'])
                self.get_logger().warning(
                    f'failed motors now: {self._core.bs.failed_motors or "none"}')

    # -- host messages (executor thread) ----------------------------------------------
    def _refuse(self, what, reason):
        with self._lock:
            self._rejected += 1
            self._core.board.reject(f'{what}: {reason}')
        self.get_logger().warning(f'refused {what}: {reason}', throttle_duration_sec=1.0)

    def motor_command_callback(self, data):
        """Check a MotorCommand (raw bytes) and queue it for the board's next tick."""
        msg, values, sin_term, cos_term, reason = check_motor_command(data)
        if reason:
            self._refuse('MotorCommand on board/motor_command', reason)
            return
        if msg.mode == MotorCommand.VOLTAGE:
            item = ('voltage', values.tolist(), sin_term.tolist(), cos_term.tolist())
        else:
            item = ('omega', values.tolist())
        with self._lock:
            self._inbox.append(item)

    def program_callback(self, data):
        """Check a StepProgram (raw bytes) and queue it for the board's next tick."""
        msg, reason = decode_program(data)
        if msg is not None:
            program, append, reason = program_from_msg(msg)
        if reason:
            self._refuse('StepProgram on board/program', reason)
            return
        with self._lock:
            self._inbox.append(('program', program, append))

    def reset_callback(self, request, response):
        """Put the platform at rest at (x, y, psi) with the board powered up afresh."""
        pose = np.array([request.x, request.y, request.psi], dtype=float)
        if not np.all(np.isfinite(pose)):
            response.success = False
            response.message = f'pose must be finite, got {pose.tolist()}'
            return response
        with self._lock:
            self._core.reset(pose)
            self._inbox.clear()
            self._twist_reset = True
            self._restart = True
            t = self._core.t
        self.get_logger().info(f'reset to pose {pose.tolist()} at t = {t:.6f} s')
        response.success = True
        response.message = f'reset to x={pose[0]:g} m, y={pose[1]:g} m, psi={pose[2]:g} rad'
        return response

    def pause_callback(self, request, response):
        """Pause (data=true: simulation time stops) or resume (false) the simulation."""
        with self._lock:
            changed = self._paused != bool(request.data)
            self._paused = bool(request.data)
            self._restart = True
        word = 'paused' if request.data else 'running'
        if changed:
            self.get_logger().info(f'simulation {word}')
        response.success = True
        response.message = word if changed else f'already {word}'
        return response

    def _apply_inbox(self):
        """Hand the queued host messages to the board (lock held, between ticks)."""
        board = self._core.board
        while self._inbox:
            item = self._inbox.popleft()
            if item[0] == 'voltage':
                reason = board.command_voltages(*item[1:])
            elif item[0] == 'omega':
                reason = board.command_speeds(item[1])
            elif item[1].blocks or item[2]:
                reason = board.load_program(item[1], append=item[2])
            else:
                reason = board.stop(f'stopped by program {item[1].program_id}')
            if reason:
                self._rejected += 1
                self.get_logger().warning(f'board refused a command: {reason}',
                                          throttle_duration_sec=1.0)

    # -- the loop (its own thread) ---------------------------------------------------------
    def _run(self):
        pacer = RealTimePacer(self._rtf, self._core.period)
        report_wall = time.perf_counter()
        report_sim = self._core.t
        rtf_achieved = math.nan
        while not self._stop.is_set():
            now = time.perf_counter()
            with self._lock:
                if self._restart:
                    self._restart = False
                    pacer.restart(now, self._rtf, self._core.period)
                paused = self._paused
            if now - report_wall >= REPORT_PERIOD_S:
                t = self._core.t
                if not paused:
                    rtf_achieved = (t - report_sim) / (now - report_wall)
                self._report(rtf_achieved, paused, pacer.behind_s)
                report_wall, report_sim = now, t
            if paused or self._core.failed:
                self._stop.wait(0.02)
                continue
            wait = pacer.wait(now)
            if wait > 0.0:
                self._stop.wait(wait)
                continue
            try:
                with self._lock:
                    if self._paused:   # paused since the check above: not one tick more
                        continue
                    self._apply_inbox()
                    snap = self._core.step()
            except Exception as exc:  # noqa: BLE001 -- keep the node up, say why
                self._core.failed = f'internal error: {exc!r}'
                self.get_logger().error(f'simulation step failed: {traceback.format_exc()}')
                continue
            pacer.ticked()
            if self._core.failed:
                self.get_logger().error(f'simulation failed: {self._core.failed}; call '
                                        '~/reset to continue')
            try:
                self._publish(snap)
            except Exception as exc:  # noqa: BLE001 -- the context shut down under us
                if self._stop.is_set() or not self.context.ok():
                    return
                self.get_logger().error(f'publishing failed: {exc!r}')
            if self._rtf == 0.0:
                time.sleep(0)   # let the executor thread take the GIL

    # -- messages ----------------------------------------------------------------------
    def _init_messages(self):
        self._odom = Odometry()
        odom_frame, base_frame = self._prefix + 'odom', self._prefix + 'base_link'
        self._odom.header.frame_id = odom_frame
        self._odom.child_frame_id = base_frame
        self._joints = JointState()
        self._joints.name = list(MOTOR_NAMES)
        self._tf = TransformStamped()
        self._tf.header.frame_id = odom_frame
        self._tf.child_frame_id = base_frame
        self._tf_msg = TFMessage(transforms=[self._tf])
        self._legs = LegForces()
        self._legs.header.frame_id = base_frame
        self._legs.friction = [Vector3(), Vector3(), Vector3()]
        self._clock_msg = Clock()
        self._status_msg = BoardStatus()
        self._tip_logged = False

    def _publish(self, snap):
        count = self._published
        for report in snap.reports:
            self._status_pub.publish(status_to_msg(self._offset(report), self._status_msg))
            count['board/status'] += 1
            if report.event_name in ('fault', 'rejected'):
                self.get_logger().warning(f'board {report.event_name}: {report.message}')
        for t, kind, index in snap.events:
            if kind in ('tip', 'hop') and not self._tip_logged:
                self._tip_logged = True
                self.get_logger().warning(
                    f'platform {"hopped" if kind == "hop" else "tipped"} (leg '
                    f'{"ABC"[index] if 0 <= index < 3 else "?"} at t = {t:.6f} s); the '
                    'platform is no longer integrated until ~/reset')
        stamp = stamp_from_seconds(snap.t)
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
        if self._clock_pub is not None:
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
            count['/clock'] += 1
        if snap.tf:
            tf = self._tf
            tf.header.stamp = stamp
            tr, rot = tf.transform.translation, tf.transform.rotation
            tr.x, tr.y, rot.z, rot.w = x, y, qz, qw
            self._tf_pub.publish(self._tf_msg)
            count['/tf'] += 1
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
            if self._markers_period and snap.t >= self._markers_due:
                self._markers_due = snap.t + self._markers_period
                scale = self.get_parameter('marker_scale_m_per_n').value
                self._markers_pub.publish(leg_force_markers(
                    report, self._legs_xy, self._prefix + 'base_link', stamp, scale,
                    0.02 * self._params.platform.l))

    def _publish_description(self):
        """Publish the URDF of the current parameters on robot_description (latched)."""
        self._legs_xy = leg_positions(self._params.platform)
        self._description_pub.publish(String(data=robot_description(self._params,
                                                                    self._prefix)))

    def _offset(self, report):
        """Return a board report on the published clock (board time restarts at a reset)."""
        shift = self._core.t - self._core.bs.t
        if not shift:
            return report
        return BoardReport(**{**report.__dict__, 't': report.t + shift})

    def _report(self, rtf, paused, behind_s):
        """Log the achieved real-time factor and publish /diagnostics (1 Hz wall)."""
        with self._lock:
            core = self._core
            t, failed = core.t, core.failed
            state, board = core.bs.sim.state, core.board
            board_state, fault, rejected = board.state, board.fault, self._rejected
        target = self._rtf
        if failed:
            level, text = DiagnosticStatus.ERROR, f'simulation failed: {failed}'
        elif paused:
            level, text = DiagnosticStatus.OK, 'paused'
        elif target > 0 and not rtf >= 0.9 * target:
            level, text = DiagnosticStatus.WARN, (
                f'behind the wall clock: real-time factor {rtf:.3f} of {target:g}; '
                f'{behind_s:.3f} s behind in all (no tick skipped)')
        else:
            level, text = DiagnosticStatus.OK, 'running'
        rtf_text = 'nan' if math.isnan(rtf) else f'{rtf:.4f}'
        if not paused:   # the figures are on /diagnostics; a terminal sees changes only
            self.get_logger().debug(
                f'sim time {t:.3f} s, real-time factor {rtf_text} (target '
                f'{"max" if target == 0 else f"{target:g}"}), board {board_state}, '
                f'platform {state}')
        if (level, paused) != self._logged_state:   # running, paused, behind, failed
            self._logged_state = (level, paused)
            self.get_logger().info(f'{text} (sim time {t:.3f} s)')
        status = DiagnosticStatus(
            level=level, name=f'{self.get_name()}: simulation', message=text,
            hardware_id='vibrobot_simulator',
            values=[KeyValue(key='real_time_factor', value=rtf_text if not paused else '0'),
                    KeyValue(key='target_real_time_factor', value=f'{target:g}'),
                    KeyValue(key='behind_wall_clock_s', value=f'{behind_s:.6f}'),
                    KeyValue(key='sim_time_s', value=f'{t:.6f}'),
                    KeyValue(key='state', value=state),
                    KeyValue(key='board_state', value=board_state),
                    KeyValue(key='board_fault', value=fault),
                    KeyValue(key='paused', value=str(paused).lower()),
                    KeyValue(key='rejected_commands', value=str(rejected))]
            + [KeyValue(key=f'published {topic}', value=str(n))
               for topic, n in self._published.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp_from_seconds(t)
        try:
            self._diag_pub.publish(msg)
            self._published['/diagnostics'] += 1
        except Exception:  # noqa: BLE001 -- context shut down under us
            pass

    # -- life cycle -------------------------------------------------------------------
    def destroy_node(self):
        """Stop and join the simulation thread, then destroy the node."""
        self._stop.set()
        thread = getattr(self, '_thread', None)
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        return super().destroy_node()

    @property
    def sim_time(self):
        """Published simulation time [s] (monotonic across resets)."""
        with self._lock:
            return self._core.t

    @property
    def core(self):
        """The :class:`SimulatorCore` (for tests in the same process; take the lock)."""
        return self._core


def main(args=None):
    """Run the simulator node until SIGINT/SIGTERM; return the exit status."""
    return run_until_signal(SimulatorNode, 'simulator', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
