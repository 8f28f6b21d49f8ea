"""
Utilities shared by the vibrobot_ros nodes (rclpy adapters over the core).

- :func:`declare_platform_parameters` declares every key of
  ``config/platform.yaml`` (:data:`vibrobot_ros.params.PARAMETER_SCHEMA`) on a
  node, with a :class:`ParameterDescriptor` giving the unit and range, and
  returns the validated :class:`vibrobot_ros.params.Params`.
- :func:`params_from_node` reads them back; :func:`check_platform_update`
  validates a proposed parameter change (for an on-set callback).
- :func:`check_motor_command` decodes and checks a received ``MotorCommand``.
  Kilted's generated messages do not check field types by default, so an
  array may arrive with the wrong length or non-numbers from a careless
  publisher; the arrays are unbounded (``float64[]``) so that the length
  arrives with them and a wrong one is refused by name.
"""

import gc
import math
import os
import signal
import sys

from builtin_interfaces.msg import Time
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions

from ..params import load_params, PARAMETER_SCHEMA, params_from_mapping

__all__ = [
    'DEFAULT_QOS', 'MOTOR_NAMES', 'SENSOR_QOS', 'STATUS_QOS', 'STREAM_QOS', 'RANGE_HIGH_FINITE',
    'check_platform_update',
    'board_config_from_node', 'check_board_update', 'check_motor_command',
    'decode_message', 'decode_motor_command', 'declare_board_parameters', 'InputGuard',
    'declare_platform_parameters',
    'double_descriptor', 'params_from_node',
    'run_until_signal', 'seconds_of', 'stamp_from_seconds', 'StopRequest',
    'validate_angle_terms',
    'validate_motor_command', 'yaw_of',
]

#: Joint / motor names in the order of MotorCommand.value (D, E, F).
MOTOR_NAMES = ('motor_d', 'motor_e', 'motor_f')

#: Upper end of a descriptor range where the schema has no upper bound.
RANGE_HIGH_FINITE = 1e9

#: QoS of every publisher and subscription: reliable, keep last 10, volatile.
DEFAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: QoS of the high-rate sensor streams (joint_states, leg_forces, leg_forces/markers): best
#: effort, keep last 5, volatile, as rclcpp's SensorDataQoS.  A late sample is worth less
#: than the next one; a reliable subscriber does not hear it (subscribe best effort).
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
#: QoS of the reliable streams published at up to the simulator's 1 kHz (odom, /tf,
#: /clock): keep last 100, so that a reliable reader (a recorder) may fall 0.1 s behind
#: at 1 kHz before the writer overwrites a sample it has not delivered (keep last 10 lost
#: hundreds of /odom messages when the other cores were busy).  Subscribers need no depth
#: of their own to match.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: QoS of board/status: every event must reach the host (keep last 100).
STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)

# MotorCommand.mode values (vibrobot_interfaces/msg/MotorCommand.msg).
_MODE_NAMES = {0: 'VOLTAGE', 1: 'OMEGA'}


def double_descriptor(description, low=None, high=None, read_only=False):
    """
    Return a ParameterDescriptor for a double parameter, with a range if given.

    ``low``/``high`` may be None or infinite; an infinite ``high`` becomes
    :data:`RANGE_HIGH_FINITE` (a descriptor range must be finite).  Open ends
    (e.g. ``> 0``) cannot be expressed in a descriptor; the node's on-set
    callback enforces them.
    """
    desc = ParameterDescriptor(description=description, type=ParameterType.PARAMETER_DOUBLE,
                               read_only=read_only)
    if low is not None or high is not None:
        lo = -RANGE_HIGH_FINITE if low is None or math.isinf(low) else float(low)
        hi = RANGE_HIGH_FINITE if high is None or math.isinf(high) else float(high)
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return desc


def _platform_descriptor(key):
    spec = PARAMETER_SCHEMA[key]
    left = '[' if spec.low_inclusive else '('
    text = (f'{spec.description} [{spec.unit}]; {spec.section} parameter, allowed '
            f'{left}{spec.low:g}, {"inf)" if math.isinf(spec.high) else f"{spec.high:g}]"}')
    return double_descriptor(text, spec.low, spec.high, read_only=False)


def declare_platform_parameters(node, defaults=None):
    """
    Declare every platform/motor parameter on ``node`` and return the :class:`Params`.

    Each key of :data:`PARAMETER_SCHEMA` becomes a double parameter with a
    descriptor naming its unit and allowed range (``floating_point_range``
    ``[low, high]``, or ``[low, 1e9]`` where the schema has no upper bound),
    ``read_only=False``.  Defaults come from ``defaults`` (a Params) or the
    shipped ``config/platform.yaml``; ``--params-file`` and
    ``parameter_overrides`` replace them.  Raises ValueError (naming the key
    and its range) if the resulting values are invalid, e.g. ``a = 0.5``
    given at start-up or a value with an open bound at that bound.
    """
    if defaults is None:
        defaults = load_params()
    values = defaults.as_dict()
    for key in PARAMETER_SCHEMA:
        node.declare_parameter(key, float(values[key]), _platform_descriptor(key))
    return params_from_node(node)


def declare_board_parameters(node, defaults=None):
    """
    Declare the motor board's settings as parameters ``board.<name>``; return the BoardConfig.

    One descriptor per :class:`~vibrobot_ros.board.config.BoardConfig` field
    (unit, meaning, range); defaults from ``defaults`` or the shipped
    ``config/platform.yaml`` (its ``board:`` section).  The simulator, the
    driver, the planner and the bridge declare the same names, so one
    parameter file sets them all.  ValueError (naming the setting) for
    invalid values.
    """
    from ..board.config import BoardConfig, load_board_config
    if defaults is None:
        defaults = load_board_config()
    for name, value in defaults.as_dict().items():
        low, high, low_inclusive, unit, text = BoardConfig.RANGES[name]
        left = '[' if low_inclusive else '('
        node.declare_parameter(f'board.{name}', float(value), double_descriptor(
            f'motor board: {text} [{unit}]; allowed {left}{low:g}, {high:g}]', low, high))
    return board_config_from_node(node)


def board_config_from_node(node, changes=None):
    """Read the ``board.<name>`` parameters (with ``changes`` name -> value); a BoardConfig."""
    from ..board.config import BoardConfig
    values = {name: node.get_parameter(f'board.{name}').value
              for name in BoardConfig.RANGES}
    values.update(changes or {})
    return BoardConfig(**values)


def check_board_update(node, parameters):
    """
    Validate a change of ``board.<name>`` parameters; return ``(ok, reason, config)``.

    ``config`` is the new BoardConfig (None if no board setting changes, or
    on failure).
    """
    changes = {p.name[len('board.'):]: p.value for p in parameters
               if p.name.startswith('board.')}
    if not changes:
        return True, '', None
    try:
        return True, '', board_config_from_node(node, changes)
    except (TypeError, ValueError) as exc:
        return False, str(exc), None


def params_from_node(node):
    """
    Read the platform parameters declared by :func:`declare_platform_parameters`.

    Returns a validated :class:`Params`; raises ValueError naming the key and
    its allowed range if a value is invalid.
    """
    values = {key: node.get_parameter(key).value for key in PARAMETER_SCHEMA}
    return params_from_mapping(values, source=f'node {node.get_name()!r} parameters')


def check_platform_update(current, parameters):
    """
    Validate a proposed change of platform parameters (for an on-set callback).

    ``current``: the :class:`Params` in use; ``parameters``: the
    ``rclpy.parameter.Parameter`` list the callback receives (keys not in
    :data:`PARAMETER_SCHEMA` are ignored).  Returns ``(ok, reason, params)``:
    ``params`` is the new validated :class:`Params` (``current`` if no platform
    key changes) or None when ``ok`` is False; ``reason`` names the key and the
    allowed range.
    """
    changes = {p.name: p.value for p in parameters if p.name in PARAMETER_SCHEMA}
    if not changes:
        return True, '', current
    values = current.as_dict()
    values.update(changes)
    try:
        return True, '', params_from_mapping(values, source='parameter update')
    except ValueError as exc:
        return False, str(exc), None


def validate_motor_command(msg, expected_mode=None):
    """
    Check a ``vibrobot_interfaces/msg/MotorCommand``; return ``(ok, reason, values)``.

    Checks that ``mode`` is VOLTAGE (0) or OMEGA (1) (and equals
    ``expected_mode`` if given) and that ``value`` holds exactly 3 finite
    numbers (bool is not a number here).  On success ``values`` is a float
    numpy array of shape (3,) (motors D, E, F) and ``reason`` is ''; on
    failure ``values`` is None and ``reason`` names the field, e.g.
    ``"field 'value' must have 3 entries (D, E, F), got 2"``.
    """
    mode = getattr(msg, 'mode', None)
    if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)):
        return False, f"field 'mode' must be an integer, got {mode!r}", None
    mode = int(mode)
    if mode not in _MODE_NAMES:
        return False, (f"field 'mode' = {mode} is not VOLTAGE (0) or OMEGA (1)"), None
    if expected_mode is not None and mode != int(expected_mode):
        return False, (f"field 'mode' = {_MODE_NAMES[mode]} ({mode}) does not match the "
                       f'expected {_MODE_NAMES.get(int(expected_mode), expected_mode)} '
                       f'({int(expected_mode)})'), None
    values, reason = _float3(msg, 'value')
    if values is None:
        return False, reason, None
    return True, '', values


def _float3(msg, field, empty_is_zero=False):
    """
    Return (float array (3,), '') for a field of 3 finite numbers, else (None, reason).

    The command arrays are unbounded (``float64[]``, the length travels with
    the message), so any other length is refused with the length named;
    ``empty_is_zero``: an empty field stands for three zeros.
    """
    raw = getattr(msg, field, None)
    try:
        items = list(raw)
    except TypeError:
        return None, f"field '{field}' must be a sequence of 3 numbers, got {raw!r}"
    if not items and empty_is_zero:
        return np.zeros(3), ''
    if len(items) != 3:
        return None, (f"field '{field}' must have 3 entries (D, E, F), got {len(items)}"
                      + (' (or none: all 0)' if empty_is_zero else ''))
    for i, item in enumerate(items):
        if isinstance(item, (bool, np.bool_)) or not isinstance(
                item, (int, float, np.integer, np.floating)):
            return None, (f"field '{field}[{i}]' must be a number, got {item!r} "
                          f'({type(item).__name__})')
    values = np.array(items, dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        return None, f"field '{field}[{i}]' must be finite, got {float(values[i])!r}"
    return values, ''


def validate_angle_terms(msg):
    """
    Check the angle-locked terms of a MotorCommand; return ``(ok, reason, sin_term, cos_term)``.

    ``sin_term`` and ``cos_term`` must each hold 3 finite numbers [V], or be
    empty (all 0); in OMEGA mode they must be 0 (they are voltages).  Call
    after :func:`validate_motor_command` accepted the message.  On failure
    the arrays are None and ``reason`` names the field.
    """
    terms = []
    for field in ('sin_term', 'cos_term'):
        values, reason = _float3(msg, field, empty_is_zero=True)
        if values is None:
            return False, reason, None, None
        if int(msg.mode) == 1 and np.any(values != 0.0):
            return False, (f"field '{field}' must be 0 in OMEGA mode (it holds angle-locked "
                           f'voltages), got {values.tolist()}'), None, None
        terms.append(values)
    return True, '', terms[0], terms[1]


def decode_motor_command(data):
    """
    Decode serialized MotorCommand bytes; return ``(msg, '')`` or ``(None, reason)``.

    Nodes subscribe raw and decode here (:func:`decode_message`), so that
    bytes which do not convert (a truncated message, random bytes) are
    rejected with a reason instead of raising inside the executor, which
    would stop the node.
    """
    from vibrobot_interfaces.msg import MotorCommand
    return decode_message(data, MotorCommand)


def check_motor_command(data):
    """
    Decode and check raw MotorCommand bytes: ``(msg, values, sin_term, cos_term, '')``.

    The one check of a received command that the driver, the simulator's
    board and the hardware bridge share: it decodes
    (:func:`decode_motor_command`), then checks the mode and the lengths
    and values of the arrays (:func:`validate_motor_command`,
    :func:`validate_angle_terms`); the arrays come back as float arrays of
    shape (3,) (empty angle terms as zeros).  On failure it returns
    ``(None, None, None, None, reason)``, the reason naming the field (and
    the length it had).  Limits (voltage, speeds) are the caller's.
    """
    msg, reason = decode_motor_command(data)
    if msg is None:
        return None, None, None, None, reason
    ok, reason, values = validate_motor_command(msg)
    if not ok:
        return None, None, None, None, reason
    ok, reason, sin_term, cos_term = validate_angle_terms(msg)
    if not ok:
        return None, None, None, None, reason
    return msg, values, sin_term, cos_term, ''


def decode_message(data, msg_type):
    """
    Decode serialized bytes of ``msg_type``; return ``(msg, '')`` or ``(None, reason)``.

    Never raises: bytes that do not convert (truncated, random, of another
    type) are a reason, and so is a whole float64 (8 bytes) or more after
    the last field (a few bytes could be padding).
    """
    name = getattr(msg_type, '__name__', str(msg_type))
    try:
        msg = deserialize_message(bytes(data), msg_type)
        extra = len(data) - len(serialize_message(msg))
    except Exception:  # noqa: BLE001 -- RMWError; TypeError seen ('Unable to convert
        # function return value'): any bytes that do not decode are refused, never raised
        return None, f'{len(data)} bytes do not decode as a {name}'
    if extra >= 8:
        return None, f'{extra} bytes after the last field of a {name}'
    return msg, ''


class InputGuard:
    """
    Raw subscriptions that decode here and refuse what does not decode or makes a callback raise.

    ``subscribe(msg_type, topic, callback, qos)`` subscribes raw and calls
    ``callback(msg)`` with the decoded message; bytes that do not decode
    (:func:`decode_message`) and any exception the callback raises are a
    refusal: counted per topic (:attr:`refused`), warned about (throttled),
    and handed to ``on_refusal(topic, reason)`` if given (a node that
    already reports refusals).  Without ``on_refusal`` the guard reports on
    ``/diagnostics`` itself (``<node>: inputs``, ``refused <topic>`` per
    topic): at once on the first refusal, then at 1 Hz.  The node runs on.
    """

    def __init__(self, node, on_refusal=None):
        self.node = node
        self.refused = {}
        self.last_reason = ''
        self._on_refusal = on_refusal
        self._diag_pub = self._diag_timer = None

    def subscribe(self, msg_type, topic, callback, qos):
        """Create a raw subscription that decodes into ``callback(msg)`` (see the class doc)."""
        def raw_callback(data):
            msg, reason = decode_message(data, msg_type)
            if msg is None:
                self.refuse(topic, reason)
                return
            try:
                callback(msg)
            except Exception as exc:  # noqa: BLE001 -- bad input must not stop the node
                self.refuse(topic, f'{type(exc).__name__} in its callback: {exc}')
        return self.node.create_subscription(msg_type, topic, raw_callback, qos, raw=True)

    def refuse(self, topic, reason):
        """Count and report a refused input."""
        self.refused[topic] = self.refused.get(topic, 0) + 1
        self.last_reason = f'{topic}: {reason}'
        self.node.get_logger().warning(f'refused a message on {topic}: {reason}',
                                       throttle_duration_sec=1.0)
        if self._on_refusal is not None:
            self._on_refusal(topic, reason)
            return
        if self._diag_pub is None:
            from diagnostic_msgs.msg import DiagnosticArray
            self._diag_pub = self.node.create_publisher(DiagnosticArray, '/diagnostics',
                                                        DEFAULT_QOS)
            self._diag_timer = self.node.create_timer(1.0, self.publish_diagnostics)
            self.publish_diagnostics()

    def diagnostic_values(self):
        """Return ``[KeyValue('refused <topic>', n), ...]``."""
        from diagnostic_msgs.msg import KeyValue
        return [KeyValue(key=f'refused {topic}', value=str(n))
                for topic, n in sorted(self.refused.items())]

    def publish_diagnostics(self):
        """Publish the refusal counts (``<node>: inputs``, level WARN once any)."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if self.refused else DiagnosticStatus.OK,
            name=f'{self.node.get_name()}: inputs',
            message=f'last refused {self.last_reason}' if self.refused else 'ok',
            hardware_id=self.node.get_name(), values=self.diagnostic_values())
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: BLE001 -- context shut down under us
            pass


def yaw_of(q):
    """Yaw [rad] of a ``geometry_msgs/Quaternion`` (rotation about z, REP-103)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def seconds_of(stamp):
    """Seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + 1e-9 * stamp.nanosec


def stamp_from_seconds(seconds):
    """Return a ``builtin_interfaces/Time`` for ``seconds`` >= 0 (nanosecond resolution)."""
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class StopRequest:
    """
    Signal handler that only records the signal; the spin loop polls it.

    A handler that raises KeyboardInterrupt is not safe here: the exception is
    raised in whatever Python code runs when the signal arrives, and C code
    that calls back into Python (rclpy building a message while it
    deserializes one) turns it into an ordinary error, so the node would
    keep running.
    """

    def __init__(self):
        self.signum = None

    def __call__(self, signum, frame):
        self.signum = signum


def run_until_signal(make_node, name, on_stop=None, args=None, done=None, spin=None):
    """
    Run the node ``make_node()`` builds until SIGINT/SIGTERM; return the exit status.

    The one main loop of every node.  rclpy's own signal handler would shut
    the context down before a node could send its last command (and raise
    KeyboardInterrupt wherever Python happens to be), so rclpy installs none:
    SIGINT and SIGTERM set a flag that the spin loop checks at least every
    0.1 s, and a second signal (a terminal under ``ros2 launch`` sends two)
    only sets it again.  Then ``on_stop(node)`` runs (best effort: e.g. 0 V
    to the motors), the node is destroyed, rclpy shuts down and the node
    logs ``finished cleanly``; ``done(node)``, if given, ends the loop too
    when it returns True (checked as often).  Exit status 0, or 2 with a
    one-line message for invalid parameters at start-up (``name`` names the
    program in it).  ``spin(node, executor, stopped)``, if given, replaces
    the spin loop; it returns once ``stopped()`` is true.
    """
    stop = StopRequest()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    status = 0
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        # The imports (numba's above all) leave ~10^5 long-lived objects that every full
        # garbage collection would scan again: moved out of its reach, so that a
        # collection does not stall the node's control loop.
        gc.freeze()
        if spin is not None:
            spin(node, executor, lambda: stop.signum is not None)
        while stop.signum is None and not (done is not None and done(node)):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:  # invalid parameters at start-up
        print(f'{os.path.basename(sys.argv[0] or name)}: invalid parameters: {exc}',
              file=sys.stderr, flush=True)
        status = 2
    finally:
        logger = node.get_logger() if node is not None else get_logger(name)
        if node is not None and on_stop is not None:
            try:
                on_stop(node)
            except Exception as exc:  # noqa: BLE001 -- best effort: the context may be gone
                logger.warning(f'stopping: {exc!r}')
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if status == 0:
            why = signal.Signals(stop.signum).name if stop.signum else 'done'
            logger.info(f'{why}: finished cleanly')
        # Done: a signal that comes late (the second of two) must not kill the interpreter
        # while it finalizes, which puts back the default handlers -- but not over SIG_IGN.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return status
