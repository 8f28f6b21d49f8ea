r"""
Hardware bridge node: the physical platform's motor board in place of the simulator.

``ros2 run vibrobot_ros hardware_bridge`` (console script
``vibrobot-hardware-bridge``)::

    vibrobot-hardware-bridge --ros-args --params-file config/platform.yaml \\
        -p port:=/dev/ttyACM0 -p baud:=460800

The motor side is the simulator's (same topics, types and QoS, so the driver
and the planner do not know which one runs):

- subscribes ``/motors/voltage_command`` (vibrobot_interfaces/MotorCommand,
  mode VOLTAGE), checked as the simulator checks it (mode, 3 finite numbers
  in ``value``, ``sin_term`` and ``cos_term``, no subnormal values, |V| <= 10
  V_nominal, also at the peak |V| + hypot(S, C)); a rejected command is
  logged (throttled, naming the field) and the previous one stays in force.
  The angle-locked terms go to the board in protocol version 2's
  SET_VOLTAGES (the board applies V + S sin(theta) + C cos(theta) from its
  angle sensor); a board that cannot apply them (protocol version 1, or no
  capability bit 3) gets the plain voltages, with one warning per connection
  and /diagnostics ``angle terms`` saying so.  The board clamps to its own
  ``v_max`` (the host clamps alike and counts it in /diagnostics).  No valid
  command for ``command_timeout_s``: 0 V, terms 0.
- applies the command's angle stop (``stop_sense``, ``stop_motor``,
  ``stop_angle``; :mod:`vibrobot_ros.control.angle_stop`) itself, since the
  serial protocol carries no stop: a bad stop is rejected as the simulator
  rejects it (naming the field; the previous command stays).  At each STATE
  report the bridge compares the unwrapped angles it publishes on
  /joint_states (sensed or estimated) with the stop, and also when a command
  arrives (a stop already passed holds at once); once motor ``stop_motor``
  has turned in the sense ``stop_sense`` to ``stop_angle`` or past it, the
  board gets 0 V and no angle-locked terms on every motor, whatever the
  commands say, for as long as they carry that same stop.  So the motors
  stop within one report period of the board (``report_period_s``, plus the
  host's reaction time) of the stop angle, not at the board's own PWM rate
  as a board with the stop in its firmware would.  A command with another
  stop, or none, releases it; so do the command timeout and a lost link.
  /diagnostics ``angle stop``: none / armed / reached.
- publishes ``/joint_states`` (``motor_d/e/f``: angle [rad, unwrapped], speed
  [rad/s], torque [N m]; stamped with the time the board sampled them, on the
  node's clock) for the newest STATE report of the board: sensed where
  the board senses (its HELLO_ACK capabilities) and ``speed_source`` is
  ``sensed``; otherwise estimated by the motor model of Eq. 11
  (:class:`~vibrobot_ros.hardware.motor_bank.MotorBank`) under the voltages
  the board reports as applied and the angle-locked terms the bridge sent.
  Torque: k_T i from the sensed current, or Eq. 10 from the applied voltage
  at the motor angle (angle-locked terms included) and the speed.
  /diagnostics says which (``speed_source``: ``sensed`` / ``estimated``).
- republishes ``/odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``) and
  ``/tf`` from an external pose sensor on ``pose_topic`` (default
  ``/pose_sensor/pose``), of type geometry_msgs/PoseStamped (the twist is
  then the finite difference of successive poses, in base_link) or, with
  ``pose_type:=Odometry``, nav_msgs/Odometry (pose and twist passed on).
- publishes ``/diagnostics`` (status ``<node>: motor board``) at 1 Hz and at
  each change of the backend state: state (unconfigured / inactive / active /
  error), speed source, board id and protocol version, whether the
  angle-locked terms are applied (``angle terms``), the angle stop
  (``angle stop``, ``angle stop target``, ``angle stops reached``), frame counters
  (received, sent, CRC and length errors, discarded bytes, malformed frames,
  sequence gaps, the board's own rejected frames), errors.

The board is driven through :class:`~vibrobot_ros.hardware.serial_backend.
SerialBackend` (life cycle of ros2_control's SystemInterface).  A thread owns
it: it reads reports (waiting at most 2 ms), checks the angle stop at the
newest report's angles, writes the newest command (0 V once the stop is
reached; a HEARTBEAT every ``heartbeat_period_s`` when nothing changes) and
publishes /joint_states.  When the port fails or the board falls silent for
``link_timeout_s``, the backend goes to its error state (0 V + disable sent
where the port still works, port closed), the node reports ERROR on
/diagnostics and retries every ``reconnect_period_s``, opening ``port`` by its
path again (a symlink to a new pty is followed); after a reconnection the
motors stay at 0 V until a new command arrives.  On SIGINT / SIGTERM the
node sends 0 V, deactivates (ENABLE 0) and closes the port before it exits
(status 0; 2 for invalid parameters at start-up).
"""

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import MotorCommand

from .common import (
    command_limit_reason, declare_platform_parameters, decode_motor_command, DEFAULT_QOS,
    double_descriptor,
    MOTOR_NAMES, run_until_signal, validate_angle_stop, validate_angle_terms,
    validate_motor_command,
)
from ..control.angle_stop import AngleStop, describe_stop
from ..hardware.backend import BackendState
from ..hardware.motor_bank import MotorBank
from ..hardware.serial_backend import SerialBackend

__all__ = ['HardwareBridgeNode', 'POSE_TYPES', 'SPEED_SOURCES', 'main']

SPEED_SOURCES = ('sensed', 'model')
POSE_TYPES = {'PoseStamped': PoseStamped, 'Odometry': Odometry}
READ_WAIT_S = 0.002
IDLE_WAIT_S = 0.02
DIAGNOSTICS_PERIOD_S = 1.0
WARN_THROTTLE_S = 1.0
CONNECT_LOG_PERIOD_S = 10.0     # a connection error that persists is logged this often
TOPIC_COMMAND = '/motors/voltage_command'
#: Commands beyond MAX_VOLTAGE_FACTOR * V_nominal are rejected: the simulator's limit
#: (``simulator.MAX_VOLTAGE_FACTOR``; not imported, which would load SciPy at start-up).
MAX_VOLTAGE_FACTOR = 10.0


def _quat_yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


class HardwareBridgeNode(Node):
    """ROS 2 adapter of the motor board (:class:`SerialBackend`)."""

    def __init__(self, node_name='hardware_bridge', backend=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._declare_node_parameters()
        s = self._settings = self._read_settings()
        self._backend = backend or SerialBackend(
            s['port'], baud=s['baud'], heartbeat_period_s=s['heartbeat_period_s'],
            link_timeout_s=s['link_timeout_s'], report_period_s=s['report_period_s'],
            watchdog_s=s['board_watchdog_s'], reconnect_period_s=s['reconnect_period_s'])
        self._model = MotorBank(self._params)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._command = np.zeros(3)
        self._terms = (np.zeros(3), np.zeros(3))    # commanded sin_term, cos_term [V]
        self._command_t = None          # monotonic time of the newest valid command
        self._command_timeouts = 0
        self._angle_stop = AngleStop()  # the angle stop of the command (lock held)
        self._theta = None              # the newest angles published on /joint_states
        self._stops_reached = 0
        self._terms_warned = False      # the 'terms dropped' warning of this connection
        self._rejected = 0
        self._last_rejection = ''
        self._rejected_poses = 0
        self._warned = {}
        self._report_t = None           # monotonic time of the previous report (model)
        self._report_volts = np.zeros(3)
        self._speed_source = 'estimated'
        self._speed_reason = 'not connected'
        self._watchdog_tripped = False
        self._last_state = None
        self._logged_error = ('', -math.inf)   # last connection error logged, and when
        self._prev_pose = None

        self._joint_pub = self.create_publisher(JointState, '/joint_states', DEFAULT_QOS)
        self._odom_pub = self.create_publisher(Odometry, '/odom', DEFAULT_QOS)
        self._tf_pub = self.create_publisher(TFMessage, '/tf', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        # raw: bytes that do not decode are rejected here instead of stopping the node
        self._command_sub = self.create_subscription(
            MotorCommand, TOPIC_COMMAND, self._voltage_command_bytes, DEFAULT_QOS, raw=True)
        pose_cls = POSE_TYPES[s['pose_type']]
        self._pose_sub = self.create_subscription(
            pose_cls, s['pose_topic'], self.pose_callback, DEFAULT_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        self._joints = JointState()
        self._joints.name = list(MOTOR_NAMES)
        self.get_logger().info(
            f"motor board on {s['port']} at {s['baud']} baud; speed_source "
            f"{s['speed_source']!r}; pose from {s['pose_topic']} ({s['pose_type']})")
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
            'pty / --link path (read at start-up; reopened by path on reconnection)',
            '/dev/ttyACM0'))
        self.declare_parameter('baud', 460800, ParameterDescriptor(
            description='baud rate [bit/s] (8N1; a pty or USB CDC port ignores it; 460800 '
                        'carries the 500 Hz STATE reports with margin) (read at start-up)',
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=1200, to_value=12000000, step=0)]))
        self.declare_parameter('heartbeat_period_s', 0.05, double_descriptor(
            'a HEARTBEAT goes out when no other frame was sent for this long [s]; must be '
            'below half of board_watchdog_s (read at start-up)', 0.001, 1.0, read_only=True))
        self.declare_parameter('board_watchdog_s', 0.2, double_descriptor(
            'board watchdog requested in HELLO [s]: the board applies 0 V when no frame '
            'arrives for this long (the board may clamp it) (read at start-up)', 0.02, 5.0,
            read_only=True))
        self.declare_parameter('report_period_s', 0.002, double_descriptor(
            'STATE report period requested in HELLO [s] (/joint_states rate) (read at '
            'start-up)', 0.0005, 0.06, read_only=True))
        self.declare_parameter('link_timeout_s', 0.25, double_descriptor(
            'no valid frame from the board for this long is a link error [s] (read at '
            'start-up)', 0.01, 10.0, read_only=True))
        self.declare_parameter('reconnect_period_s', 1.0, double_descriptor(
            'in the error state, try to reconnect this often [s] (read at start-up)',
            0.05, 60.0, read_only=True))
        self.declare_parameter('command_timeout_s', 0.5, double_descriptor(
            'watchdog [s]: with no valid command for this long all motors get 0 V; 0 = off',
            0.0, 1e9))
        self.declare_parameter('speed_source', *text(
            "joint speeds and angles: sensed (the board's, where it senses them; else the "
            'Eq. 11 estimate) or model (always the Eq. 11 estimate from the applied '
            'voltages) (read at start-up)', 'sensed', SPEED_SOURCES))
        self.declare_parameter('pose_topic', *text(
            'topic of the external pose sensor, republished as /odom and /tf (read at '
            'start-up)', '/pose_sensor/pose'))
        self.declare_parameter('pose_type', *text(
            'message type on pose_topic (read at start-up)', 'PoseStamped', POSE_TYPES))
        self.declare_parameter('publish_tf', True, ParameterDescriptor(
            description='publish odom -> base_link on /tf with each pose (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))

    def _read_settings(self):
        names = ('port', 'baud', 'heartbeat_period_s', 'board_watchdog_s', 'report_period_s',
                 'link_timeout_s', 'reconnect_period_s', 'command_timeout_s', 'speed_source',
                 'pose_topic', 'pose_type', 'publish_tf')
        s = {name: self.get_parameter(name).value for name in names}
        if not s['port']:
            raise ValueError("parameter 'port' must name a serial device")
        if s['speed_source'] not in SPEED_SOURCES:
            raise ValueError(f"parameter 'speed_source' = {s['speed_source']!r} is not one of "
                             f'{", ".join(SPEED_SOURCES)}')
        if s['pose_type'] not in POSE_TYPES:
            raise ValueError(f"parameter 'pose_type' = {s['pose_type']!r} is not one of "
                             f'{", ".join(POSE_TYPES)}')
        if not s['heartbeat_period_s'] < 0.5 * s['board_watchdog_s']:
            raise ValueError(
                f"parameter 'heartbeat_period_s' = {s['heartbeat_period_s']:g} s must be below "
                f"half of board_watchdog_s = {s['board_watchdog_s']:g} s")
        for name in ('heartbeat_period_s', 'board_watchdog_s', 'report_period_s',
                     'link_timeout_s', 'reconnect_period_s', 'command_timeout_s'):
            if not math.isfinite(s[name]):
                raise ValueError(f'parameter {name!r} must be finite')
        return s

    def _on_set_parameters(self, parameters):
        """Refuse non-finite values; apply a new command_timeout_s."""
        for p in parameters:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(successful=False,
                                           reason=f'parameter {p.name!r} must be finite')
        for p in parameters:
            if p.name == 'command_timeout_s':
                self._settings = dict(self._settings, command_timeout_s=float(p.value))
        return SetParametersResult(successful=True)

    # -- warnings ------------------------------------------------------------------------
    def _warn(self, kind, text):
        now = time.monotonic()
        last, suppressed = self._warned.get(kind, (-math.inf, 0))
        if now - last < WARN_THROTTLE_S:
            self._warned[kind] = (last, suppressed + 1)
            return
        more = f' ({suppressed} more like this suppressed)' if suppressed else ''
        self.get_logger().warning(text + more)
        self._warned[kind] = (now, 0)

    # -- callbacks (executor thread) -------------------------------------------------------
    def _voltage_command_bytes(self, data):
        msg, reason = decode_motor_command(data)
        if msg is None:
            with self._lock:
                self._rejected += 1
                self._last_rejection = reason
            self._warn('decode', f'rejected MotorCommand on {TOPIC_COMMAND}: {reason}')
            return
        self.voltage_command_callback(msg)

    def voltage_command_callback(self, msg):
        """Validate a MotorCommand (as the simulator does) and make it the board's command."""
        ok, reason, values = validate_motor_command(msg, expected_mode=MotorCommand.VOLTAGE)
        if ok:
            ok, reason, sin_term, cos_term = validate_angle_terms(msg)
        if ok:
            ok, reason, stop = validate_angle_stop(msg)
        if ok:
            reason = command_limit_reason(values, sin_term, cos_term, MAX_VOLTAGE_FACTOR
                                          * self._params.motor.V_nominal, 'V')
            ok = not reason
        if not ok:
            with self._lock:
                self._rejected += 1
                self._last_rejection = reason
            field = reason.split("'")[1] if reason.count("'") >= 2 else reason
            self._warn('field:' + field, f'rejected MotorCommand on {TOPIC_COMMAND}: {reason}')
            return
        with self._lock:
            self._command = values
            self._terms = (sin_term, cos_term)
            self._command_t = time.monotonic()
            # the same stop keeps its state; another one is armed afresh and checked at
            # once against the newest angles (a stop already passed holds now)
            self._angle_stop.set(stop)
            self._check_stop()

    def pose_callback(self, msg):
        """Republish an external pose (PoseStamped or Odometry) as /odom and /tf."""
        if isinstance(msg, Odometry):
            pose, twist_in = msg.pose.pose, msg.twist
        else:
            pose, twist_in = msg.pose, None
        p, q = pose.position, pose.orientation
        values = [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
        norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
        if not all(math.isfinite(v) for v in values) or not 0.5 < norm < 1.5:
            self._rejected_poses += 1
            self._warn('pose', f'rejected pose on {self._settings["pose_topic"]}: position '
                               'and orientation must be finite, the quaternion of unit norm')
            return
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            stamp = self.get_clock().now().to_msg()
        t = stamp.sec + 1e-9 * stamp.nanosec
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = 'odom'
        odom.child_frame_id = 'base_link'
        odom.pose.pose = pose
        yaw = _quat_yaw(q)
        if twist_in is not None:
            odom.pose.covariance = msg.pose.covariance
            odom.twist = twist_in
        elif self._prev_pose is not None and t > self._prev_pose[0]:
            t0, x0, y0, yaw0 = self._prev_pose
            dt = t - t0
            vx, vy = (p.x - x0) / dt, (p.y - y0) / dt
            c, s = math.cos(yaw), math.sin(yaw)
            odom.twist.twist.linear.x = c * vx + s * vy       # into base_link
            odom.twist.twist.linear.y = -s * vx + c * vy
            odom.twist.twist.angular.z = math.remainder(yaw - yaw0, 2.0 * math.pi) / dt
        self._prev_pose = (t, p.x, p.y, yaw)
        self._odom_pub.publish(odom)
        if self._settings['publish_tf']:
            tf = TransformStamped()
            tf.header = odom.header
            tf.child_frame_id = 'base_link'
            tf.transform.translation.x, tf.transform.translation.y = p.x, p.y
            tf.transform.translation.z = p.z
            tf.transform.rotation = q
            self._tf_pub.publish(TFMessage(transforms=[tf]))

    # -- the I/O loop (its own thread) --------------------------------------------------------
    def _clear_command(self):
        """Forget the command: 0 V, no angle-locked terms, no angle stop (lock held)."""
        self._command = np.zeros(3)
        self._terms = (np.zeros(3), np.zeros(3))
        self._command_t = None
        self._angle_stop.clear()

    def _check_stop(self):
        """Latch the angle stop if the newest angles reached it (call with the lock held)."""
        stop = self._angle_stop
        if stop.armed and self._theta is not None and stop.update(self._theta):
            self._stops_reached += 1
            sense, motor, angle = stop.spec
            self.get_logger().debug(
                f'angle stop reached: motor {"DEF"[motor]} at {self._theta[motor]:.4f} rad, '
                f'stop {angle:.4f} rad: all motors 0 V')

    def _stop_at(self, theta):
        """Take the angles of a report (as published) and check the angle stop against them."""
        with self._lock:
            self._theta = theta
            self._check_stop()

    def _current_command(self):
        """
        Return ``(volts, sin_term, cos_term)`` to apply now.

        All 0 before the first command, after command_timeout_s without one and
        while the command's angle stop holds (reached).
        """
        timeout = self._settings['command_timeout_s']
        with self._lock:
            if self._command_t is None:
                return np.zeros(3), np.zeros(3), np.zeros(3)
            if timeout > 0 and time.monotonic() - self._command_t >= timeout:
                self._clear_command()
                self._command_timeouts += 1
                self.get_logger().warning(
                    f'no valid command on {TOPIC_COMMAND} for {timeout:g} s: all motors 0 V')
                return np.zeros(3), np.zeros(3), np.zeros(3)
            if self._angle_stop.latched:
                return np.zeros(3), np.zeros(3), np.zeros(3)
            return self._command, self._terms[0], self._terms[1]

    def _angle_terms_status(self):
        """Return (supported, text) for the board's handling of the angle-locked terms."""
        info = self._backend.info
        if info.angle_terms:
            return True, 'applied'
        if info.protocol_version < 2:
            why = f'protocol v{info.protocol_version}'
        elif not info.position_sensing:
            why = 'no angle sensing'
        else:
            why = 'no capability bit 3'
        return False, f'not supported by the board ({why})'

    def _write(self, b):
        """Send the current command; warn once per connection if its terms are dropped."""
        volts, sin_term, cos_term = self._current_command()
        if not self._terms_warned and (np.any(sin_term != 0.0) or np.any(cos_term != 0.0)):
            supported, text = self._angle_terms_status()
            if not supported:
                self._terms_warned = True
                self.get_logger().warning(
                    f'angle-locked voltage terms (sin_term, cos_term) on {TOPIC_COMMAND} '
                    f'dropped: {text}, board {b.info.board_id!r}; it gets the plain voltages')
        b.write(volts, sin_term, cos_term)

    def _on_connected(self):
        b = self._backend
        info = b.info
        with self._lock:
            self._clear_command()           # a command from before the outage is stale
            self._theta = None              # the new board's angles start afresh
        self._terms_warned = False
        self._model.reset()
        self._report_t = None
        if self._settings['speed_source'] == 'model':
            self._speed_source, self._speed_reason = 'estimated', 'speed_source is model'
        elif info.speed_sensing:
            self._speed_source, self._speed_reason = 'sensed', 'the board senses speeds'
        else:
            self._speed_source = 'estimated'
            self._speed_reason = 'the board senses no speeds: Eq. 11 estimate'
            self.get_logger().warning(f'board {info.board_id} senses no speeds: /joint_states '
                                      'carries the Eq. 11 estimate')
        self.get_logger().info(
            f'connected to board {info.board_id!r} on {b.port}: protocol version '
            f'{info.protocol_version}, reports every {info.report_period_s * 1e3:g} ms, board '
            f'watchdog {info.watchdog_s * 1e3:g} ms, v_max {info.v_max:g} V, speeds '
            f'{self._speed_source}, angle-locked voltage terms '
            f'{self._angle_terms_status()[1]}')

    def _run(self):
        b = self._backend
        while not self._stop.is_set():
            try:
                self._cycle(b)
            except Exception as exc:  # noqa: BLE001 -- keep the node up, report it
                if self._stop.is_set() or not self.context.ok():
                    break
                b.on_error(f'internal error: {exc!r}')
                self.get_logger().error(f'bridge loop failed: {exc!r}')
                self._stop.wait(IDLE_WAIT_S)
        try:
            if b.state is BackendState.ACTIVE:
                b.write((0.0, 0.0, 0.0))
            b.shutdown()
        except Exception:  # noqa: BLE001 -- best effort on the way out
            pass

    def _cycle(self, b):
        if b.state is not BackendState.ACTIVE:
            if b.reconnect():
                self._on_connected()
                self._logged_error = ('', -math.inf)
            elif b.state is BackendState.ERROR:
                text, when = self._logged_error
                if b.last_error != text or time.monotonic() - when >= CONNECT_LOG_PERIOD_S:
                    self.get_logger().warning(
                        f'cannot connect to the motor board: {b.last_error}; retrying every '
                        f'{b.reconnect_period_s:g} s')
                    self._logged_error = (b.last_error, time.monotonic())
            self._state_changed(b)
            if b.state is not BackendState.ACTIVE:
                self._stop.wait(IDLE_WAIT_S)
                return
        ok, states = b.read(READ_WAIT_S)
        if states is not None:
            # the angles /joint_states will carry; an angle stop they reach holds 0 V from
            # the write that follows
            estimate = self._estimate(states)
            self._stop_at(estimate[0])
        if b.state is BackendState.ACTIVE:
            self._write(b)
        if b.state is not BackendState.ACTIVE:
            self._lost(b)
            return
        if states is not None:
            self._publish_joints(states, *estimate)

    def _lost(self, b):
        with self._lock:
            self._clear_command()
            self._theta = None
        self._logged_error = (b.last_error, time.monotonic())
        self.get_logger().error(
            f'motor board link failed: {b.last_error}; motors commanded 0 V, reconnecting '
            f'every {b.reconnect_period_s:g} s')
        self._state_changed(b)

    def _state_changed(self, b):
        if b.state is not self._last_state:
            self._last_state = b.state
            self.publish_diagnostics()

    def _estimate(self, st):
        """
        Return ``(theta, omega, sensed)``: the angles and speeds of a report, as published.

        Sensed (the board's) where the board senses them and speed_source says so,
        otherwise the Eq. 11 model's, which integrates the previous report's
        voltages up to this report.
        """
        if self._report_t is not None:
            self._model.advance(max(st.stamp - self._report_t, 0.0))
        self._report_t = st.stamp
        sensed = self._speed_source == 'sensed' and st.velocities is not None
        if sensed:
            omega = np.array(st.velocities, dtype=float)
            theta = (np.array(st.positions, dtype=float) if st.positions is not None
                     else self._model.theta.copy())
        else:
            omega, theta = self._model.omega.copy(), self._model.theta.copy()
        return theta, omega, sensed

    def _publish_joints(self, st, theta, omega, sensed):
        m = self._params.motor
        volts = np.array(st.voltages)
        # the angle-locked terms the board was given (STATE carries the mean part V only)
        if st.enabled and not st.watchdog_tripped:
            sin_term, cos_term = (np.array(t, dtype=float) for t in getattr(
                self._backend, 'sent_terms', ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
        else:
            sin_term, cos_term = np.zeros(3), np.zeros(3)
        # the model holds this report's voltages until the next report
        self._model.set_voltages(volts, sin_term, cos_term)
        self._watchdog_tripped = st.watchdog_tripped
        if sensed and st.currents is not None:
            effort = m.k_T * np.array(st.currents)
        else:       # Eq. 10 at the voltage applied at the motor angle
            applied = volts + sin_term * np.sin(theta) + cos_term * np.cos(theta)
            effort = m.k_T * (applied - m.k_T * omega) / m.R
        joints = self._joints
        # the board's sampling time (host monotonic clock) on the node's clock
        now_ns = self.get_clock().now().nanoseconds
        joints.header.stamp = Time(
            nanoseconds=now_ns - int(round((time.monotonic() - st.stamp) * 1e9))).to_msg()
        joints.position = theta.tolist()
        joints.velocity = omega.tolist()
        joints.effort = effort.tolist()
        self._joint_pub.publish(joints)

    # -- diagnostics --------------------------------------------------------------------------
    def diagnostics(self):
        """Return the current status as a DiagnosticArray."""
        b = self._backend
        state = b.state
        with self._lock:
            if self._command_t is not None:
                command, (sin_term, cos_term) = self._command, self._terms
            else:
                command, sin_term, cos_term = np.zeros(3), np.zeros(3), np.zeros(3)
            rejected, last_rejection = self._rejected, self._last_rejection
            timeouts = self._command_timeouts
            stop_spec, stop_latched = self._angle_stop.spec, self._angle_stop.latched
            stops_reached = self._stops_reached
        active = state is BackendState.ACTIVE
        if state is BackendState.ERROR:
            level, text = DiagnosticStatus.ERROR, f'error: {b.last_error}; motors 0 V'
        elif not active:
            level, text = DiagnosticStatus.WARN, f'{state.value}: connecting to {b.port}'
        elif self._watchdog_tripped:
            level, text = DiagnosticStatus.WARN, 'board watchdog holds the motors at 0 V'
        else:
            level, text = DiagnosticStatus.OK, f'active; speeds {self._speed_source}'
            if stop_latched:
                text += '; angle stop reached: motors 0 V'
        applied = b.latest.voltages if (active and b.latest is not None) else (0.0,) * 3
        values = {
            'state': state.value,
            'port': b.port,
            'board': b.info.board_id,
            'protocol_version': str(b.info.protocol_version),
            'speed_source': self._speed_source if active else 'none',
            'speed_source_reason': self._speed_reason,
            'commanded voltages [V]': ', '.join(f'{v:.4f}' for v in
                                                (command if active else np.zeros(3))),
            'applied voltages [V]': ', '.join(f'{v:.4f}' for v in applied),
            'commanded sin_term [V]': ', '.join(f'{v:.4f}' for v in
                                                (sin_term if active else np.zeros(3))),
            'commanded cos_term [V]': ', '.join(f'{v:.4f}' for v in
                                                (cos_term if active else np.zeros(3))),
            'angle terms': self._angle_terms_status()[1] if active else 'none (not connected)',
            'angle stop': ('none' if stop_spec is None
                           else 'reached' if stop_latched else 'armed'),
            'angle stop target': describe_stop(stop_spec),
            'angle stops reached': str(stops_reached),
            'board watchdog tripped': 'yes' if self._watchdog_tripped and active else 'no',
            'connections': str(b.configurations),
            'link errors': str(b.errors),
            'last error': b.last_error,
            'last board error': b.last_board_error,
            'rejected commands': str(rejected),
            'last rejection': last_rejection,
            'command timeouts': str(timeouts),
            'rejected poses': str(self._rejected_poses),
        }
        values.update({k: str(v) for k, v in b.frame_counters.items()})
        status = DiagnosticStatus(
            level=level, name=f'{self.get_name()}: motor board', message=text,
            hardware_id=b.info.board_id or b.port,
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg

    def publish_diagnostics(self):
        """Publish the status report (1 Hz and at each backend state change)."""
        try:
            self._diag_pub.publish(self.diagnostics())
        except Exception:  # noqa: BLE001 -- context shut down under us
            pass

    # -- life cycle -------------------------------------------------------------------------
    @property
    def backend(self):
        """The :class:`SerialBackend` (owned by the I/O thread)."""
        return self._backend

    def shutdown_board(self, timeout=5.0):
        """Stop the I/O thread, which sends 0 V, deactivates and closes the port."""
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
    node.get_logger().info('motors 0 V, board deactivated, port closed')


def main(args=None):
    """
    Run the hardware bridge until SIGINT/SIGTERM; return the exit status.

    As in the driver (:func:`~.common.run_until_signal`): the signal ends the spin
    loop, the I/O thread sends 0 V and deactivates the board (ENABLE 0), the port
    is closed and rclpy shuts down.  Exit status 0, or 2 for invalid parameters at
    start-up.
    """
    return run_until_signal(HardwareBridgeNode, 'hardware_bridge', on_stop=_stop_bridge,
                            args=args)


if __name__ == '__main__':
    raise SystemExit(main())
