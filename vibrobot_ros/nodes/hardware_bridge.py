r"""
Hardware bridge node: the physical platform's motor board in place of the simulator.

``ros2 run vibrobot_ros hardware_bridge`` (console script
``vibrobot-hardware-bridge``)::

    vibrobot-hardware-bridge --ros-args --params-file config/platform.yaml \\
        -p port:=/dev/ttyACM0

The board side is the simulator's (same names, types and QoS; relative names
but ``/tf`` and ``/diagnostics``), so the driver and the planner do not know
which one runs:

- subscribes ``board/motor_command`` (vibrobot_interfaces/MotorCommand,
  VOLTAGE or OMEGA) and ``board/program`` (vibrobot_interfaces/StepProgram),
  raw: decoded and checked with the shared helpers (fields, exactly 3
  entries per array, angle terms only in VOLTAGE mode) and held to the board's limits
  (``board.voltage_limit``, ``board.speed_margin``); a refusal is logged
  (throttled) and reported on ``board/status`` (event REJECTED), the node
  runs on.  What passes goes to the board over the serial protocol of
  ``docs/hardware_protocol.md`` (version 3: speeds, voltages, stop, programs
  uploaded block by block and acknowledged).  A board of version 1-2 (or one
  without angle sensing) is a voltage pass-through: OMEGA and programs are
  refused with the reason, no control loop runs here.
- publishes ``board/status`` (vibrobot_interfaces/BoardStatus, reliable,
  keep last 100): the board's STATUS reports (stamped with board time); a
  pass-through board's status made from its STATE reports; FAULT_LINK (state
  FAULT) when the link fails, repeated while the bridge reconnects.
- publishes ``joint_states`` (``motor_d/e/f``: angle [rad, unwrapped], speed
  [rad/s], torque [N m]; stamped with the time the board sampled them, on the
  node's clock; sensor data: best effort, keep last 5) for every STATE report:
  sensed, or the Eq. 11 estimate for a board that senses nothing
  (``speed_source``).
- republishes an external pose sensor (``pose_topic``, default
  ``pose_sensor/pose``, geometry_msgs/PoseStamped -- the twist is then the
  finite difference of successive poses, in base_link -- or, with
  ``pose_type:=Odometry``, nav_msgs/Odometry) as ``odom`` (``odom`` ->
  ``base_link``) and ``/tf``.
- publishes ``/diagnostics`` (``<node>: motor board``) at 1 Hz and at each
  change of the link: link state, board id, protocol version, capabilities,
  board kind (board loop / voltage pass-through), counters, refusals.

The decisions are :class:`~vibrobot_ros.hardware.bridge.BridgeCore`'s; an
I/O thread runs its cycle (reconnecting every ``reconnect_period_s``, the
port opened by its path again).  On SIGINT / SIGTERM the node stops the
board, disables it (ENABLE 0) and closes the port before it exits (status 0;
2 for invalid parameters at start-up).
"""

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import BoardStatus, MotorCommand, StepProgram

from .board_messages import decode_program, program_from_msg, status_to_msg
from .common import (
    check_board_update, check_motor_command, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, InputGuard, MOTOR_NAMES,
    run_until_signal, seconds_of, SENSOR_QOS, STATUS_QOS, yaw_of,
)
from .viz_messages import DESCRIPTION_QOS
from ..description import robot_description
from ..hardware.bridge import body_twist, BridgeCore, SPEED_SOURCES
from ..hardware.serial_backend import SerialBackend

__all__ = ['HardwareBridgeNode', 'POSE_TYPES', 'main']

POSE_TYPES = {'PoseStamped': PoseStamped, 'Odometry': Odometry}
IDLE_WAIT_S = 0.02
DIAGNOSTICS_PERIOD_S = 1.0
_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
           'error': DiagnosticStatus.ERROR}


class HardwareBridgeNode(Node):
    """ROS 2 adapter of :class:`~vibrobot_ros.hardware.bridge.BridgeCore`."""

    def __init__(self, node_name='hardware_bridge', backend=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self._declare_node_parameters()
        s = self._settings = self._read_settings()
        self._backend = backend or SerialBackend(
            s['port'], baud=s['baud'], heartbeat_period_s=s['heartbeat_period_s'],
            link_timeout_s=s['link_timeout_s'], report_period_s=s['report_period_s'],
            watchdog_s=self._board_config.command_timeout,
            reconnect_period_s=s['reconnect_period_s'], ack_timeout_s=s['ack_timeout_s'])
        self._core = BridgeCore(self._backend, self._params, self._board_config,
                                s['speed_source'])
        self._stop = threading.Event()
        self._prev_pose = None

        self._status_pub = self.create_publisher(BoardStatus, 'board/status', STATUS_QOS)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', SENSOR_QOS)
        self._odom_pub = self.create_publisher(Odometry, 'odom', DEFAULT_QOS)
        self._tf_pub = self.create_publisher(TFMessage, '/tf', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        # the robot's URDF, as the simulator publishes it (vibrobot_ros.description)
        self._description_pub = self.create_publisher(String, 'robot_description',
                                                      DESCRIPTION_QOS)
        self._description_pub.publish(String(data=robot_description(self._params)))
        # raw: bytes that do not decode are refused here instead of stopping the node
        self._command_sub = self.create_subscription(
            MotorCommand, 'board/motor_command', self.motor_command_callback, DEFAULT_QOS,
            raw=True)
        self._program_sub = self.create_subscription(
            StepProgram, 'board/program', self.program_callback, DEFAULT_QOS, raw=True)
        # raw, decoded by the guard: a pose that does not decode or is refused is counted
        # on /diagnostics ('hardware_bridge: inputs')
        self._inputs = InputGuard(self)
        self._pose_sub = self._inputs.subscribe(
            POSE_TYPES[s['pose_type']], s['pose_topic'], self.pose_callback, DEFAULT_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        self._joints = JointState(name=list(MOTOR_NAMES))
        self.get_logger().info(
            f"motor board on {s['port']}; speed_source {s['speed_source']!r}; pose from "
            f"{s['pose_topic']} ({s['pose_type']})")
        self._thread = threading.Thread(target=self._run, name='hardware-bridge-io',
                                        daemon=True)
        self._thread.start()

    # -- parameters --------------------------------------------------------------------
    def _declare_node_parameters(self):
        def text(description, default, choices=None):
            return default, ParameterDescriptor(
                description=description, type=ParameterType.PARAMETER_STRING, read_only=True,
                additional_constraints=('one of: ' + ', '.join(choices)) if choices else '')
        self.declare_parameter('port', *text(
            "serial device of the motor board, e.g. /dev/ttyACM0 or the board emulator's "
            '--link path (read at start-up; reopened by path on reconnection)',
            '/dev/ttyACM0'))
        self.declare_parameter('baud', 460800, ParameterDescriptor(
            description='baud rate [bit/s] (8N1; a pty or USB CDC port ignores it) (read at '
                        'start-up)', type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=1200, to_value=12000000, step=0)]))
        for name, default, low, high, what in (
                ('heartbeat_period_s', 0.05, 0.001, 1.0, 'a HEARTBEAT keeps the link alive '
                 'when nothing else was sent for this long [s]'),
                ('report_period_s', 0.005, 0.0005, 0.06, 'STATE report period requested in '
                 'HELLO [s] (the joint_states rate)'),
                ('link_timeout_s', 0.25, 0.01, 10.0, 'no valid frame from the board for this '
                 'long is a link error [s]'),
                ('reconnect_period_s', 1.0, 0.05, 60.0, 'in the error state, try to '
                 'reconnect this often [s]'),
                ('ack_timeout_s', 0.5, 0.01, 10.0, 'a frame the board acknowledges (STOP, '
                 'program frames) is resent after this long without its ACK [s]')):
            self.declare_parameter(name, default, double_descriptor(
                f'{what} (read at start-up)', low, high, read_only=True))
        self.declare_parameter('speed_source', *text(
            "joint speeds and angles: sensed (the board's, where it senses them; else the "
            'Eq. 11 estimate) or model (always the estimate) (read at start-up)', 'sensed',
            SPEED_SOURCES))
        self.declare_parameter('pose_topic', *text(
            'topic of the external pose sensor, republished as odom and /tf (read at '
            'start-up)', 'pose_sensor/pose'))
        self.declare_parameter('pose_type', *text(
            'message type on pose_topic (read at start-up)', 'PoseStamped', POSE_TYPES))
        self.declare_parameter('publish_tf', True, ParameterDescriptor(
            description='publish odom -> base_link on /tf with each pose (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))

    def _read_settings(self):
        names = ('port', 'baud', 'heartbeat_period_s', 'report_period_s', 'link_timeout_s',
                 'reconnect_period_s', 'ack_timeout_s', 'speed_source', 'pose_topic',
                 'pose_type', 'publish_tf')
        s = {name: self.get_parameter(name).value for name in names}
        if not s['port']:
            raise ValueError("parameter 'port' must name a serial device")
        for name, choices in (('speed_source', SPEED_SOURCES), ('pose_type', POSE_TYPES)):
            if s[name] not in choices:
                raise ValueError(f'parameter {name!r} = {s[name]!r} is not one of '
                                 f'{", ".join(choices)}')
        timeout = self._board_config.command_timeout
        if timeout > 0 and not s['heartbeat_period_s'] < 0.5 * timeout:
            raise ValueError(
                f"parameter 'heartbeat_period_s' = {s['heartbeat_period_s']:g} s must be below "
                f'half of board.command_timeout = {timeout:g} s (a pass-through board takes '
                'it as its link watchdog)')
        return s

    def _on_set_parameters(self, parameters):
        """Validate only: platform and board values as the core checks them."""
        ok, reason, _ = check_platform_update(self._params, parameters)
        if ok:
            ok, reason, _ = check_board_update(self, parameters)
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set_parameters(self, parameters):
        """Apply: the limits at once; a new board.command_timeout at the next connection."""
        _, _, params = check_platform_update(self._params, parameters)
        _, _, config = check_board_update(self, parameters)
        if params is not None and params is not self._params:
            self._description_pub.publish(String(data=robot_description(params)))
        self._params = params or self._params
        self._board_config = config or self._board_config
        self._core.set_limits(self._params, self._board_config)
        if hasattr(self._backend, 'watchdog_s'):
            self._backend.watchdog_s = self._board_config.command_timeout

    # -- callbacks (executor thread) ---------------------------------------------------
    def _refuse(self, what, reason):
        text = self._core.refuse(what, reason)
        self.get_logger().warning(f'refused {text}', throttle_duration_sec=1.0)

    def motor_command_callback(self, data):
        """Check a MotorCommand (raw bytes) and queue it for the board."""
        msg, values, sin_term, cos_term, reason = check_motor_command(data)
        if reason:
            return self._refuse('MotorCommand on board/motor_command', reason)
        mode = 'voltage' if msg.mode == MotorCommand.VOLTAGE else 'omega'
        reason = self._core.submit_command(mode, values, sin_term, cos_term)
        if reason:
            self.get_logger().warning(f'refused {reason}', throttle_duration_sec=1.0)

    def program_callback(self, data):
        """Check a StepProgram (raw bytes) and queue it for the board."""
        msg, reason = decode_program(data)
        if msg is not None:
            program, append, reason = program_from_msg(msg)
        if reason:
            return self._refuse('StepProgram on board/program', reason)
        reason = self._core.submit_program(program, append)
        if reason:
            self.get_logger().warning(f'refused {reason}', throttle_duration_sec=1.0)

    def pose_callback(self, msg):
        """Republish an external pose (PoseStamped or Odometry) as odom and /tf."""
        odometry = isinstance(msg, Odometry)
        pose = msg.pose.pose if odometry else msg.pose
        p, q = pose.position, pose.orientation
        norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
        if not all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w)) or \
                not 0.5 < norm < 1.5:
            self._refuse_pose()
            return
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            stamp = self.get_clock().now().to_msg()
        t, yaw = seconds_of(stamp), yaw_of(q)
        odom = Odometry(child_frame_id='base_link')
        odom.header.stamp, odom.header.frame_id = stamp, 'odom'
        odom.pose.pose = pose
        pose_now = (t, p.x, p.y, yaw)
        if odometry:
            odom.pose.covariance, odom.twist = msg.pose.covariance, msg.twist
        else:
            twist = body_twist(self._prev_pose, pose_now)
            if twist is not None:
                out = odom.twist.twist
                out.linear.x, out.linear.y, out.angular.z = twist
        self._prev_pose = pose_now
        self._odom_pub.publish(odom)
        if self._settings['publish_tf']:
            tf = TransformStamped(header=odom.header, child_frame_id='base_link')
            tf.transform.translation.x, tf.transform.translation.y = p.x, p.y
            tf.transform.translation.z = p.z
            tf.transform.rotation = q
            self._tf_pub.publish(TFMessage(transforms=[tf]))

    def _refuse_pose(self):
        self._inputs.refuse(self._settings['pose_topic'], 'position and orientation must be '
                            'finite, the quaternion of unit norm')

    # -- the I/O thread ----------------------------------------------------------------
    def _run(self):
        log = self.get_logger()
        while not self._stop.is_set():
            try:
                out = self._core.cycle()
            except Exception as exc:  # noqa: BLE001 -- keep the node up, report it
                if self._stop.is_set() or not self.context.ok():
                    break
                self._backend.on_error(f'internal error: {exc!r}')
                log.error(f'bridge loop failed: {exc!r}')
                self._stop.wait(IDLE_WAIT_S)
                continue
            for level, text in out.logs:
                # one call site per severity: rclpy's logger holds a site to one severity
                if level == 'error':
                    log.error(text)
                elif level == 'warn':
                    log.warning(text)
                else:
                    log.info(text)
            self._publish(out)
            if not out.connected:
                self._stop.wait(IDLE_WAIT_S)
        self._backend.shutdown()

    def _publish(self, out):
        try:
            for status in out.statuses:
                self._status_pub.publish(status_to_msg(status))
            joints = self._joints
            for stamp, theta, omega, effort, _ in out.joints:
                # the board's sampling time (host monotonic clock) on the node's clock
                now_ns = self.get_clock().now().nanoseconds
                joints.header.stamp = Time(nanoseconds=now_ns - int(round(
                    (time.monotonic() - stamp) * 1e9))).to_msg()
                joints.position, joints.velocity = theta.tolist(), omega.tolist()
                joints.effort = effort.tolist()
                self._joint_pub.publish(joints)
            if out.state_changed:
                self.publish_diagnostics()
        except Exception:  # noqa: BLE001 -- the context went down under us
            if not self._stop.is_set():
                raise

    # -- diagnostics -------------------------------------------------------------------
    def publish_diagnostics(self):
        """Publish the link's status (1 Hz and at each change of the link)."""
        level, text, values = self._core.diagnostics()
        status = DiagnosticStatus(
            level=_LEVELS[level], name=f'{self.get_name()}: motor board', message=text,
            hardware_id=self._backend.info.board_id or self._backend.port,
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: BLE001 -- context shut down under us
            pass

    # -- life cycle --------------------------------------------------------------------
    @property
    def core(self):
        """The :class:`BridgeCore` (for tests in the same process)."""
        return self._core

    def shutdown_board(self, timeout=5.0):
        """Stop the I/O thread, which stops the board, disables it and closes the port."""
        self._stop.set()
        thread = self._thread
        if thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=timeout)

    def destroy_node(self):
        """Shut the board down, then destroy the node."""
        self.shutdown_board()
        return super().destroy_node()


def _stop_bridge(node):
    node.shutdown_board()
    node.get_logger().info('board stopped and disabled, port closed')


def main(args=None):
    """Run the hardware bridge until SIGINT/SIGTERM; return the exit status (2: bad params)."""
    return run_until_signal(HardwareBridgeNode, 'hardware_bridge', on_stop=_stop_bridge,
                            args=args)


if __name__ == '__main__':
    raise SystemExit(main())
