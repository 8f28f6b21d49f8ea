"""
Driver node: motor commands to limited armature voltages (``MotorController``).

``ros2 run vibrobot_ros driver`` (console script ``vibrobot-driver``)::

    vibrobot-driver --ros-args --params-file config/platform.yaml -p voltage_limit:=1.5

Topics (reliable, keep last 10, volatile, unless said otherwise):

- subscribes ``/motor_command`` (vibrobot_interfaces/MotorCommand): VOLTAGE
  (passed through, limited) or OMEGA (speeds tracked by feed-forward + PI on
  the revolution-averaged measured speed; motors commanded to the same |omega|
  are phase-locked to the pattern's phasing, ``phase_time_constant_s``).  The
  subscription takes the serialized bytes and decodes them itself, so a message that does not
  decode (e.g. a ``value`` array that is too short) or carries extra bytes is
  rejected with a warning instead of being dropped silently; then ``mode``,
  the length and finiteness of ``value`` are checked
  (``common.validate_motor_command``), and subnormal values (what a Kilted
  publisher sends when it was given fewer than 3 values: its messages skip
  field checks and the serializer reads past the array) are rejected too.
  A rejected command changes nothing: the last valid command stays in force
  (and the watchdog keeps counting from it).
- subscribes ``/joint_states`` (sensor_msgs/JointState, sensor-data QoS, so
  best-effort and reliable publishers both match): joints ``motor_d``,
  ``motor_e``, ``motor_f``; ``position`` = angle [rad] (wrapped or not) and
  ``velocity`` [rad/s], either may be empty.  Sample times are the header
  stamps (the receive time where a stamp is zero).  Older than
  ``feedback_timeout_s`` (receive time): OMEGA runs on feed-forward only.
  Messages are kept serialized and only the newest is decoded, once per
  control period (at ~1 kHz, decoding each cost CPU the loop does not use).
- publishes ``/motors/voltage_command`` (MotorCommand, mode VOLTAGE) at
  ``control_rate_hz``, also when idle (0 V).  For OMEGA commands its
  ``sin_term`` holds ``gravity_compensation`` (R/k_T) m g r per running motor,
  the angle-locked voltage that cancels Eq. 11's gravity torque (the motor
  board, or the simulator, applies V + sin_term sin(theta)); VOLTAGE commands
  pass their own ``sin_term`` / ``cos_term`` through, limited so that
  |V| + hypot(sin_term, cos_term) <= ``voltage_limit``.  The command's angle
  stop (``stop_sense``, ``stop_motor``, ``stop_angle``; checked, refused by
  field name) goes out with every output, for the board to apply
  (:mod:`vibrobot_ros.control.angle_stop`); once the driver's own newest
  /joint_states shows the angle reached it holds 0 V too (the controller
  stopped: no wind-up, and no ramp down from the running voltage when the
  stop is released), and commands that carry the same stop keep it there.
  The watchdog clears the stop.
- publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, status
  ``<node name>: motors``) at 1 Hz and at once (at most every 0.1 s) when a
  command is clamped or rejected or the watchdog stops the motors: level WARN
  while the active command is clamped, after a rejection (until the next
  report), after a watchdog stop, or in OMEGA mode without feedback.

Limits (see :mod:`vibrobot_ros.control.motor_controller`): ``voltage_limit``
per motor, speeds below ``(1 - speed_margin)`` omega_tip (translation) /
omega_hop (rotation) / the smaller one (other patterns), ``ramp_rate_v_per_s``,
and the ``command_timeout_s`` watchdog (0 V at once).  Clamps and rejections
are logged as warnings, throttled per kind of problem (1 s).  Parameters can
be changed at run time (except ``control_rate_hz``); invalid values are
refused with a reason.  On SIGINT / SIGTERM the node publishes 0 V once
before it exits (status 0; see :func:`main`).
"""

from dataclasses import dataclass
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from vibrobot_interfaces.msg import MotorCommand

from .common import (
    check_platform_update, declare_platform_parameters, decode_motor_command, DEFAULT_QOS,
    double_descriptor, MOTOR_NAMES, run_until_signal, subnormal_reason, validate_angle_stop,
    validate_angle_terms, validate_motor_command,
)
from ..analysis.critical_speeds import RPM
from ..control.angle_stop import AngleStop, describe_stop
from ..control.motor_controller import ControllerConfig, MotorController

__all__ = ['DriverNode', 'main']

WARN_THROTTLE_S = 1.0        # per kind of problem
DIAGNOSTICS_PERIOD_S = 1.0
DIAGNOSTICS_MIN_GAP_S = 0.1  # event-driven reports at most this often
TOPIC_COMMAND = '/motor_command'
TOPIC_JOINTS = '/joint_states'
TOPIC_OUTPUT = '/motors/voltage_command'
_MODES = {MotorCommand.VOLTAGE: 'voltage', MotorCommand.OMEGA: 'omega'}


@dataclass(frozen=True)
class _Settings:
    """Node parameters other than the platform's."""

    control_rate_hz: float
    voltage_limit: float
    speed_margin: float
    ramp_rate_v_per_s: float
    command_timeout_s: float
    tracking_time_constant_s: float
    feedback_timeout_s: float
    phase_time_constant_s: float
    phase_authority: float
    gravity_compensation: float

    def controller_config(self):
        """Return the :class:`ControllerConfig` (raises ValueError naming the setting)."""
        return ControllerConfig(voltage_limit=self.voltage_limit,
                                speed_margin=self.speed_margin,
                                ramp_rate=self.ramp_rate_v_per_s,
                                command_timeout=self.command_timeout_s,
                                tracking_time_constant=self.tracking_time_constant_s,
                                phase_time_constant=self.phase_time_constant_s,
                                phase_authority=self.phase_authority,
                                gravity_compensation=self.gravity_compensation)

    def validate(self):
        """Raise ValueError naming the parameter if the settings do not fit together."""
        for name in _SETTING_NAMES:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f'parameter {name!r} must be a finite number, got {value!r}')
        try:
            self.controller_config()
        except ValueError as exc:
            raise ValueError(f'parameter {exc}') from None
        period = 1.0 / self.control_rate_hz
        if self.command_timeout_s < 2.0 * period:
            raise ValueError(
                f"parameter 'command_timeout_s' = {self.command_timeout_s:g} s must be at "
                f'least two control periods ({2.0 * period:g} s at control_rate_hz = '
                f'{self.control_rate_hz:g})')


_SETTING_NAMES = ('control_rate_hz', 'voltage_limit', 'speed_margin', 'ramp_rate_v_per_s',
                  'command_timeout_s', 'tracking_time_constant_s', 'feedback_timeout_s',
                  'phase_time_constant_s', 'phase_authority', 'gravity_compensation')


def _motor_values(msg, field, index):
    """Return (values (3,) or None, reason) of JointState ``field`` for the three motors."""
    try:
        data = list(getattr(msg, field))
    except TypeError:
        return None, f"field '{field}' is not a sequence"
    if not data:
        return None, ''
    if len(data) != len(msg.name):
        return None, (f"field '{field}' has {len(data)} entries for {len(msg.name)} "
                      "names in 'name'")
    try:
        values = np.array([float(data[i]) for i in index])
    except (TypeError, ValueError):
        return None, f"field '{field}' holds a non-number"
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        return None, (f"field '{field}[{index[i]}]' ({MOTOR_NAMES[i]}) must be finite, "
                      f'got {values[i]!r}')
    return values, ''


class DriverNode(Node):
    """ROS 2 adapter of :class:`~vibrobot_ros.control.motor_controller.MotorController`."""

    def __init__(self, node_name='driver', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._declare_node_parameters()
        self._settings = self._read_settings()
        self._settings.validate()
        self._controller = MotorController(self._params, self._settings.controller_config())
        self._t0_ns = self.get_clock().now().nanoseconds  # controller time origin
        self._stamp0_ns = None        # first JointState stamp (origin of sample times)
        self._joint = None            # (receive time, sample time, theta, omega)
        self._joint_bytes = None      # newest /joint_states, serialized, and its receive time
        self._warned = {}             # kind -> (last warning monotonic time, suppressed)
        self._rejected = 0
        self._last_rejection = ''
        self._rejected_since_report = 0
        self._clamps = 0
        self._watchdog_stops = 0
        self._watchdog_logged = False
        self._stop = AngleStop()      # the angle stop of the active command
        self._stops_latched = 0
        self._last_diag = -math.inf
        self._diag_due = False

        self._output_pub = self.create_publisher(MotorCommand, TOPIC_OUTPUT, DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._command_sub = self.create_subscription(
            MotorCommand, TOPIC_COMMAND, self.motor_command_callback, DEFAULT_QOS, raw=True)
        # ~1 kHz, of which the 500 Hz loop uses the newest: kept serialized, decoded there
        self._joint_sub = self.create_subscription(
            JointState, TOPIC_JOINTS, self._joint_bytes_callback, qos_profile_sensor_data,
            raw=True)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._output = MotorCommand(mode=MotorCommand.VOLTAGE)
        self._timer = self.create_timer(1.0 / self._settings.control_rate_hz,
                                        self.control_callback)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.diagnostics_callback)
        c = self._controller
        self.get_logger().info(
            f'driving motors at {self._settings.control_rate_hz:g} Hz: voltage limit '
            f'{c.config.voltage_limit:g} V, speed limits {c.speed_limit("translation") / RPM:.0f}'
            f' rpm (translation) / {c.speed_limit("rotation") / RPM:.0f} rpm (rotation) / '
            f'{c.speed_limit("other") / RPM:.0f} rpm (other), ramp {c.config.ramp_rate:g} V/s, '
            f'watchdog {c.config.command_timeout:g} s; PI kp {c.kp:.3g} V s/rad, '
            f'ki {c.ki:.3g} V/rad')

    @property
    def controller(self):
        """The :class:`MotorController` this node drives."""
        return self._controller

    @property
    def rejected_count(self):
        """Number of rejected /motor_command messages since start-up."""
        return self._rejected

    @property
    def last_rejection(self):
        """Reason of the last rejection ('' if none)."""
        return self._last_rejection

    @property
    def joint_sample(self):
        """Newest valid /joint_states sample: (receive time, sample time, theta, omega)."""
        self._decode_joints()
        return self._joint

    # -- parameters ----------------------------------------------------------------
    def _declare_node_parameters(self):
        self.declare_parameter('control_rate_hz', 500.0, double_descriptor(
            'rate of the control loop and of /motors/voltage_command [Hz] (read at start-up)',
            1.0, 2000.0, read_only=True))
        self.declare_parameter('voltage_limit', 1.5, double_descriptor(
            'largest |armature voltage| per motor [V]; 1.5 V is the single-cell battery of '
            'Sec. 10 (Table 1: operating voltage ~1.4 V)', 0.0, 3.0))
        self.declare_parameter('speed_margin', 0.03, double_descriptor(
            'speed limit as a fraction below omega_tip (translation), omega_hop (rotation) '
            'or the smaller of the two (other patterns) [-]', 0.0, 0.5))
        self.declare_parameter('ramp_rate_v_per_s', 20.0, double_descriptor(
            'largest rate of change of each output voltage [V/s]', 0.01, 10000.0))
        self.declare_parameter('command_timeout_s', 0.5, double_descriptor(
            'watchdog [s]: with no valid /motor_command for this long all motors get 0 V '
            '(at least two control periods)', 0.001, 60.0))
        self.declare_parameter('tracking_time_constant_s', 0.05, double_descriptor(
            'closed-loop time constant of the speed loop (OMEGA commands) [s]; sets the PI '
            'gains', 0.001, 1.0))
        self.declare_parameter('phase_time_constant_s', 0.15, double_descriptor(
            'time constant of the phase lock of OMEGA commands [s]: motors commanded to the '
            "same |omega| are held in step (s_i theta_i equal, the phasing of the paper's "
            'patterns; Fig. 16 shows what an offset does); 0 = off', 0.0, 10.0))
        self.declare_parameter('phase_authority', 0.05, double_descriptor(
            'largest slow-down of a motor by the phase lock, as a fraction of its commanded '
            'speed [-]', 0.0, 0.5))
        self.declare_parameter('gravity_compensation', 1.0, double_descriptor(
            'gain on the angle-locked term sin_term = (R/k_T) m g r that OMEGA commands send '
            "with their voltages: it cancels Eq. 11's gravity torque, so the motor speed is "
            'constant within a revolution as the cycle analysis assumes; 1 = the model, '
            '0 = off (the net step is then 5-8 % below x_total) [-]', 0.0, 2.0))
        self.declare_parameter('feedback_timeout_s', 0.1, double_descriptor(
            'a /joint_states sample older than this is not used [s]; OMEGA commands then '
            'run on feed-forward only', 0.001, 10.0))

    def _read_settings(self, overrides=None):
        values = {name: self.get_parameter(name).value for name in _SETTING_NAMES}
        values.update(overrides or {})
        return _Settings(**values)

    def _on_set_parameters(self, parameters):
        """Refuse invalid values with a reason (descriptor ranges are checked before)."""
        for p in parameters:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(
                    successful=False, reason=f'parameter {p.name!r} must be finite')
        ok, reason, _ = check_platform_update(self._params, parameters)
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: p.value for p in parameters if p.name in _SETTING_NAMES}
        if changes:
            try:
                self._read_settings(changes).validate()
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters):
        """Apply accepted values to the controller, keeping its state."""
        ok, _, params = check_platform_update(self._params, parameters)
        changes = {p.name: p.value for p in parameters if p.name in _SETTING_NAMES}
        new_params = params if ok and params is not self._params else None
        if not changes and new_params is None:
            return
        self._settings = self._read_settings(changes)
        if new_params is not None:
            self._params = new_params
        report = self._controller.configure(self._settings.controller_config(), new_params)
        self.get_logger().info('parameters updated: ' + ', '.join(
            f'{p.name}={p.value!r}' for p in parameters))
        if report is not None and report.any_clamped:
            self._report_clamp(report)

    # -- warnings -----------------------------------------------------------------------
    def _warn(self, kind, text):
        """Log a warning, at most once per WARN_THROTTLE_S for each kind of problem."""
        now = time.monotonic()
        last, suppressed = self._warned.get(kind, (-math.inf, 0))
        if now - last < WARN_THROTTLE_S:
            self._warned[kind] = (last, suppressed + 1)
            return
        more = f' ({suppressed} more like this suppressed)' if suppressed else ''
        self.get_logger().warning(text + more)
        self._warned[kind] = (now, 0)

    def _reject(self, kind, reason):
        self._rejected += 1
        self._rejected_since_report += 1
        self._last_rejection = reason
        self._warn(kind, reason + '; keeping the last valid command')
        self._diag_due = True
        self._maybe_publish_diagnostics()

    def _report_clamp(self, report):
        self._clamps += 1
        self._warn('clamp', f'{report.mode.upper()} command clamped: {report.message}')
        self._diag_due = True
        self._maybe_publish_diagnostics()

    # -- callbacks ------------------------------------------------------------------------
    def _now(self):
        """Node clock time [s] since the node started (float precision: sub-ns)."""
        return (self.get_clock().now().nanoseconds - self._t0_ns) * 1e-9

    def motor_command_callback(self, data):
        """Decode, validate and apply a serialized MotorCommand from /motor_command."""
        msg, reason = decode_motor_command(data)
        if msg is None:
            self._reject('decode', f'rejected MotorCommand on {TOPIC_COMMAND}: {reason}')
            return
        self.handle_motor_command(msg)

    def handle_motor_command(self, msg):
        """Validate a MotorCommand message and hand it to the controller."""
        ok, reason, values = validate_motor_command(msg)
        sin_term = cos_term = stop = None
        if ok:
            ok, reason, sin_term, cos_term = validate_angle_terms(msg)
        if ok:
            ok, reason, stop = validate_angle_stop(msg)
        if ok:
            reason = subnormal_reason((('value', values), ('sin_term', sin_term),
                                       ('cos_term', cos_term)))
            ok = not reason
        if not ok:  # throttled per field: the reason starts with "field '<name>'"
            field = reason.split("'")[1] if reason.count("'") >= 2 else reason
            self._reject('field:' + field, f'rejected MotorCommand on {TOPIC_COMMAND}: {reason}')
            return
        mode = _MODES[int(msg.mode)]
        now = self._now()
        if self._stop.set(stop):
            # the stop this command carries was reached: 0 V, as the board holds them
            self._controller.stop()
            self._watchdog_logged = False
            return
        try:
            if mode == 'voltage':
                report = self._controller.command_voltage(values, t=now, sin_term=sin_term,
                                                          cos_term=cos_term)
            else:
                report = self._controller.command_omega(values, t=now)
        except ValueError as exc:
            self._reject('command', f'rejected MotorCommand on {TOPIC_COMMAND}: {exc}')
            return
        self._watchdog_logged = False
        if report.any_clamped:
            self._report_clamp(report)
        if self._stop.armed and self._joint is not None and self._joint[2] is not None:
            self._check_stop(self._joint[2])

    def _check_stop(self, theta):
        """Hold 0 V once the measured angles reached the angle stop (the board's latch)."""
        if self._stop.update(theta):
            self._controller.stop()
            self._stops_latched += 1

    def _joint_bytes_callback(self, data):
        self._joint_bytes = (data, self._now())

    def _decode_joints(self):
        """Decode the newest serialized /joint_states, if a new one arrived."""
        pending, self._joint_bytes = self._joint_bytes, None
        if pending is None:
            return
        data, received = pending
        try:
            msg = deserialize_message(data, JointState)
        except RuntimeError:  # rclpy's RMWError: the bytes do not decode
            self._warn('joints', f'ignored JointState on {TOPIC_JOINTS}: '
                                 f'{len(data)} bytes do not decode')
            return
        self.joint_states_callback(msg, received)

    def joint_states_callback(self, msg, received=None):
        """
        Keep the newest valid sample of the three motors for the control loop.

        ``received``: its receive time on the node's clock [s] (default: now).
        """
        try:
            names = [str(n) for n in msg.name]
        except TypeError:
            names = []
        missing = [n for n in MOTOR_NAMES if n not in names]
        if missing:
            self._warn('joints', f"ignored JointState on {TOPIC_JOINTS}: field 'name' "
                                 f'lacks {", ".join(missing)}')
            return
        index = [names.index(n) for n in MOTOR_NAMES]
        theta, why_theta = _motor_values(msg, 'position', index)
        omega, why_omega = _motor_values(msg, 'velocity', index)
        reason = why_theta or why_omega
        if reason or (theta is None and omega is None):
            self._warn('joints', f'ignored JointState on {TOPIC_JOINTS}: '
                                 f'{reason or "no position or velocity of the motors"}')
            return
        now = self._now() if received is None else received
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp_ns > 0:  # as seconds after the first stamp seen (keeps float precision)
            if self._stamp0_ns is None:
                self._stamp0_ns = stamp_ns
            sample_t = (stamp_ns - self._stamp0_ns) * 1e-9
        else:
            sample_t = now
        self._joint = (now, sample_t, theta, omega)

    def control_callback(self):
        """Run one control period and publish the voltages."""
        now_time = self.get_clock().now()
        now = (now_time.nanoseconds - self._t0_ns) * 1e-9
        theta = omega = sample_t = None
        self._decode_joints()
        joint = self._joint
        if joint is not None and now - joint[0] <= self._settings.feedback_timeout_s:
            _, sample_t, theta, omega = joint
            if self._stop.armed and theta is not None:
                self._check_stop(theta)
        try:
            volts = self._controller.update(now, theta, omega, measured_t=sample_t)
        except ValueError as exc:  # the clock went backwards (e.g. a simulation reset)
            self._warn('clock', f'control loop reset: {exc}; motors off')
            self._controller.reset()
            volts = np.zeros(3)
        if self._controller.watchdog_tripped and not self._watchdog_logged:
            self._stop.clear()
            self._watchdog_logged = True
            self._watchdog_stops += 1
            self.get_logger().warning(
                f'no valid command on {TOPIC_COMMAND} for '
                f'{self._settings.command_timeout_s:g} s: all motors 0 V')
            self._diag_due = True
        self._output.header.stamp = now_time.to_msg()  # the time the voltages are for
        self._output.value = volts
        self._output.sin_term, self._output.cos_term = self._controller.angle_terms
        self._set_output_stop()
        self._output_pub.publish(self._output)
        if self._diag_due:
            self._maybe_publish_diagnostics()

    def _set_output_stop(self):
        """Copy the active command's angle stop into the output (the board applies it)."""
        spec = self._stop.spec
        if spec is None:
            self._output.stop_sense = MotorCommand.STOP_NONE
            self._output.stop_motor, self._output.stop_angle = 0, 0.0
        else:
            self._output.stop_sense, self._output.stop_motor, self._output.stop_angle = spec

    # -- diagnostics ------------------------------------------------------------------------
    def diagnostics_callback(self):
        """Publish the periodic status report."""
        self._publish_diagnostics()

    def _maybe_publish_diagnostics(self):
        if time.monotonic() - self._last_diag >= DIAGNOSTICS_MIN_GAP_S:
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        self._diag_pub.publish(self.diagnostics())
        self._last_diag = time.monotonic()
        self._diag_due = False
        self._rejected_since_report = 0

    def diagnostics(self):
        """Return the current status as a DiagnosticArray."""
        c = self._controller
        report = c.last_report
        level, notes = DiagnosticStatus.OK, []
        if report is not None and report.any_clamped:
            level = DiagnosticStatus.WARN
            notes.append('command clamped: ' + report.message)
        if self._rejected_since_report:
            level = DiagnosticStatus.WARN
            notes.append(f'{self._rejected_since_report} command(s) rejected: '
                         f'{self._last_rejection}')
        if c.watchdog_tripped:
            level = DiagnosticStatus.WARN
            notes.append(f'stopped by the watchdog (no command for '
                         f'{c.config.command_timeout:g} s)')
        if c.mode == 'omega' and not c.feedback_active:
            level = DiagnosticStatus.WARN
            notes.append(f'no fresh {TOPIC_JOINTS}: feed-forward only')
        if not notes:
            notes.append('idle' if c.mode == 'idle' else f'{c.mode.upper()} command active')
        avg = c.average_speed
        values = {
            'mode': c.mode,
            'pattern': report.pattern if report is not None else 'stopped',
            'target': ', '.join(f'{v:.6g}' for v in c.target),
            'target unit': 'V' if c.mode == 'voltage' else 'rad/s',
            'output [V]': ', '.join(f'{v:.4f}' for v in c.output),
            'output sin_term [V]': ', '.join(f'{v:.4f}' for v in c.angle_terms[0]),
            'output cos_term [V]': ', '.join(f'{v:.4f}' for v in c.angle_terms[1]),
            'average speed [rpm]': ', '.join('nan' if not math.isfinite(v) else f'{v / RPM:.1f}'
                                             for v in avg),
            'speed limit translation [rpm]': f'{c.speed_limit("translation") / RPM:.1f}',
            'speed limit rotation [rpm]': f'{c.speed_limit("rotation") / RPM:.1f}',
            'speed limit other [rpm]': f'{c.speed_limit("other") / RPM:.1f}',
            'voltage limit [V]': f'{c.config.voltage_limit:g}',
            'feedback': 'yes' if c.feedback_active else 'no',
            'watchdog tripped': 'yes' if c.watchdog_tripped else 'no',
            'commands clamped': str(self._clamps),
            'commands rejected': str(self._rejected),
            'last rejection': self._last_rejection,
            'watchdog stops': str(self._watchdog_stops),
            'phase errors [rad]': ', '.join(f'{v:.4f}' for v in c.phase_errors()),
            'synchronising': 'yes' if c.synchronising else 'no',
            'sync timeouts': str(c.sync_timeouts),
            'angle stop': self._stop_text(),
            'angle stops reached': str(self._stops_latched),
        }
        status = DiagnosticStatus(
            level=level, name=f'{self.get_name()}: motors', hardware_id='vibrobot',
            message='; '.join(notes),
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg

    def _stop_text(self):
        if self._stop.spec is None:
            return 'none'
        state = 'reached, motors held at 0 V' if self._stop.latched else 'armed'
        return f'{describe_stop(self._stop.spec)}: {state}'

    def stop_motors(self, wait_s=0.2):
        """Drop the command and publish 0 V once, waiting up to ``wait_s`` for the acks."""
        self._controller.stop()
        self._stop.clear()
        self._set_output_stop()
        self._output.header.stamp = self.get_clock().now().to_msg()
        self._output.value = np.zeros(3)
        self._output.sin_term = np.zeros(3)
        self._output.cos_term = np.zeros(3)
        self._output_pub.publish(self._output)
        self._output_pub.wait_for_all_acked(Duration(seconds=wait_s))


def main(args=None):
    """
    Run the driver node until SIGINT/SIGTERM; return the exit status.

    On the signal the node publishes 0 V once (waiting briefly for the acks), is
    destroyed, and rclpy shuts down (:func:`~.common.run_until_signal`).  Exit
    status 0, or 2 for invalid parameters at start-up.
    """
    return run_until_signal(DriverNode, 'driver', on_stop=lambda node: node.stop_motors(),
                            args=args)


if __name__ == '__main__':
    raise SystemExit(main())
