"""
In-process tests of the driver node (vibrobot_ros.nodes.driver).

Each test gets its own rclpy context on this module's ROS_DOMAIN_ID, the driver
and a helper node in the same context, spun by one SingleThreadedExecutor with
``spin_once``.  The helper stands on both sides of the driver: it publishes
``motor_command`` (as a host) and ``board/status`` (as a board), calls
``load_program``, and records the serialized bytes the driver sends the board
on ``board/motor_command`` and ``board/program`` (raw subscriptions, decoded by
the test: "forwarded unchanged" is checked field by field, exactly; the CDR
padding bytes are undefined) and ``/diagnostics``.  Discovery is
waited on by publisher and subscription counts and ``wait_for_service``, never
by fixed sleeps; a refusal is checked by sending a valid message after it and
seeing that one arrive first.
"""

import math
import time

import pytest
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from builtin_interfaces.msg import Time  # noqa: I100 -- ROS messages after rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from node_harness import NodeHarness
from vibrobot_interfaces.msg import BoardStatus, MotorBlock, MotorCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram

from vibrobot_ros.analysis import omega_hop, omega_tip
from vibrobot_ros.board import BoardConfig
from vibrobot_ros.nodes.common import DEFAULT_QOS, RANGE_HIGH_FINITE
from vibrobot_ros.nodes.driver import DriverNode
from vibrobot_ros.params import load_params, PARAMETER_SCHEMA, params_from_mapping
from vibrobot_ros.physics.motor import gravity_compensation_voltage

RPM = 2.0 * math.pi / 60.0
TWO_PI = 2.0 * math.pi
PARAMS = load_params()
TIP = omega_tip(PARAMS.platform)
HOP = omega_hop(PARAMS.platform)
TIP_LIMIT = 0.97 * TIP       # board.speed_margin 0.03 below omega_tip (translation)
HOP_LIMIT = 0.97 * HOP       # ... below omega_hop (rotation)
W = 10218.0 * RPM            # the paper's D/F translation (Sec. 7.2)
W_ROT = 9300.0 * RPM
VG = gravity_compensation_voltage(PARAMS)
TIMEOUT = 20.0               # s, wall: discovery and waits on a busy 2-core machine
# The helper keeps every message even when it spins late (a loaded machine).
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def command(mode, value, sin_term=None, cos_term=None, stamp_s=None):
    msg = MotorCommand(mode=mode)
    msg.value = [float(v) for v in value]   # Kilted: no field checks, whatever is given
    if sin_term is not None:
        msg.sin_term = [float(v) for v in sin_term]
    if cos_term is not None:
        msg.cos_term = [float(v) for v in cos_term]
    if stamp_s is not None:
        msg.header.stamp = Time(sec=int(stamp_s), nanosec=int(1e9 * (stamp_s % 1.0)))
        msg.header.frame_id = 'host'
    return msg


def omega(*values):
    return command(MotorCommand.OMEGA, values)


def volts(value, sin_term=None, cos_term=None):
    return command(MotorCommand.VOLTAGE, value, sin_term, cos_term)


def block(omega_, revolutions, stop_phase=0.0, block_id=0):
    msg = MotorBlock(block_id=block_id, revolutions=revolutions, stop_phase=stop_phase)
    msg.omega = [float(w) for w in omega_]
    return msg


def program(program_id, *blocks, append=False):
    return StepProgram(program_id=program_id, append=append, blocks=list(blocks))


def command_fields(msg):
    """Return every field of a MotorCommand, to compare sent and forwarded ones exactly."""
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, msg.mode,
            list(msg.value), list(msg.sin_term), list(msg.cos_term))


def program_fields(msg):
    """Return every field of a StepProgram, to compare sent and forwarded ones exactly."""
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id,
            msg.program_id, msg.append,
            [(b.block_id, list(b.omega), b.revolutions, b.stop_phase) for b in msg.blocks])


class Harness(NodeHarness):
    """The driver, a helper node and an executor in a private context."""

    def __init__(self, domain_id, **overrides):
        super().__init__(domain_id, lambda context: DriverNode(
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]),
            'driver_test_helper')
        self.forwarded, self.programs, self.diagnostics = [], [], []
        self.command_pub = self.helper.create_publisher(MotorCommand, 'motor_command',
                                                        DEFAULT_QOS)
        self.status_pub = self.helper.create_publisher(BoardStatus, 'board/status',
                                                       DEFAULT_QOS)
        self.forwarded_sub = self.helper.create_subscription(
            MotorCommand, 'board/motor_command', self.forwarded.append, RECORD_QOS, raw=True)
        self.program_sub = self.helper.create_subscription(
            StepProgram, 'board/program', self.programs.append, RECORD_QOS, raw=True)
        self.diag_sub = self.helper.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, RECORD_QOS)
        self.load_client = self.helper.create_client(LoadProgram, 'load_program')
        if not (self.load_client.wait_for_service(timeout_sec=TIMEOUT) and self.spin_until(
                lambda: (self.command_pub.get_subscription_count() > 0
                         and self.status_pub.get_subscription_count() > 0
                         and self.forwarded_sub.get_publisher_count() > 0
                         and self.program_sub.get_publisher_count() > 0
                         and self.diag_sub.get_publisher_count() > 0))):
            self.close()
            raise AssertionError('no discovery of the driver node')

    def send(self, message):
        """Publish a MotorCommand (or serialized bytes) on motor_command."""
        self.command_pub.publish(message)

    def wait_forwarded(self, count):
        assert self.spin_until(lambda: len(self.forwarded) >= count), \
            f'{len(self.forwarded)} of {count} commands reached board/motor_command'

    def forwarded_command(self, k=-1):
        return deserialize_message(self.forwarded[k], MotorCommand)

    def forwarded_fields(self):
        return [command_fields(deserialize_message(b, MotorCommand)) for b in self.forwarded]

    def program_fields(self):
        return [program_fields(deserialize_message(b, StepProgram)) for b in self.programs]

    def load(self, program_msg):
        future = self.load_client.call_async(LoadProgram.Request(program=program_msg))
        assert self.spin_until(future.done), 'load_program did not answer'
        return future.result()

    def wait_diagnostics(self, predicate, since=0):
        def found():
            return any(predicate(s) for d in self.diagnostics[since:] for s in d.status)
        assert self.spin_until(found), \
            f'no such /diagnostics; last: {self.diagnostics[-1:] if self.diagnostics else None}'
        return next(s for d in self.diagnostics[since:] for s in d.status if predicate(s))


@pytest.fixture
def make(ros_domain_id):
    made = []

    def factory(**overrides):
        harness = Harness(ros_domain_id, **overrides)
        made.append(harness)
        return harness
    yield factory
    for harness in made:
        harness.close()


# -- parameters -----------------------------------------------------------------------

def test_parameters_are_declared_with_descriptors(make):
    h = make()
    node = h.node
    for key, spec in PARAMETER_SCHEMA.items():
        desc = node.describe_parameter(key)
        assert not desc.read_only and spec.unit in desc.description, key
        (rng,) = desc.floating_point_range
        assert rng.from_value == spec.low
        assert rng.to_value == (spec.high if math.isfinite(spec.high) else RANGE_HIGH_FINITE)
    for name, value in BoardConfig().as_dict().items():
        assert node.get_parameter(f'board.{name}').value == value, name
    assert node.get_parameter('command_timeout_s').value == 0.5
    assert node.describe_parameter('command_timeout_s').floating_point_range


@pytest.mark.parametrize('name, value, words', [
    ('mu', -1.0, 'mu out of range'),
    ('a', 0.5, 'a out of range'),
    ('M', 0.0, "'M'"),                             # open bound: the core's check
    ('mu', math.nan, 'mu out of range'),
    ('board.voltage_limit', 0.0, 'voltage_limit'),   # (0, 100]: open at 0
    ('board.status_rate_hz', 5000.0, 'status_rate_hz'),   # above rate_hz
    ('board.speed_margin', 1.5, 'speed_margin out of range'),
    ('command_timeout_s', -1.0, 'command_timeout_s out of range'),
    ('command_timeout_s', math.nan, 'command_timeout_s out of range'),
])
def test_invalid_parameter_set_is_refused_with_a_reason(make, name, value, words):
    h = make()
    before = h.node.get_parameter(name).value
    (result,) = h.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert words in result.reason, result.reason
    assert h.node.get_parameter(name).value == before
    assert h.node._limits.speed_margin == 0.03 and h.node._limits.voltage_limit == 1.5
    assert h.node._limits.omega_tip == TIP
    # the limits in use are unchanged: the boundary command still passes
    h.send(omega(-0.995 * TIP_LIMIT, 0.0, 0.995 * TIP_LIMIT))
    h.wait_forwarded(1)


def test_parameter_changes_move_the_limits(make):
    h = make(command_timeout_s=0.0)
    fast = omega(-0.9 * TIP, 0.0, 0.9 * TIP)
    high = volts([-1.3, 0.0, 1.3])
    h.send(fast)
    h.send(high)
    h.wait_forwarded(2)
    (result,) = h.node.set_parameters([Parameter('board.voltage_limit', value=1.25)])
    assert result.successful, result.reason
    h.send(high)
    assert h.spin_until(lambda: h.node._refused == 1)
    assert 'voltage limit 1.25 V' in h.node._last_refusal, h.node._last_refusal
    (result,) = h.node.set_parameters([Parameter('board.speed_margin', value=0.2)])
    assert result.successful, result.reason
    h.send(fast)
    assert h.spin_until(lambda: h.node._refused == 2)
    assert '20 % below omega_tip' in h.node._last_refusal, h.node._last_refusal
    sentinel = volts([-1.0, 0.0, 1.0])
    h.send(sentinel)
    h.wait_forwarded(3)
    h.spin_for(0.05)
    assert h.forwarded_fields()[2:] == [command_fields(sentinel)]
    # a platform parameter moves omega_tip (Eq. 29-31): a heavier base tips later
    (result,) = h.node.set_parameters([Parameter('M', value=0.2)])
    assert result.successful, result.reason
    heavier = params_from_mapping({**PARAMS.as_dict(), 'M': 0.2})
    assert h.node._limits.omega_tip == pytest.approx(omega_tip(heavier.platform), rel=1e-12)
    assert h.node._limits.omega_tip > TIP


@pytest.mark.parametrize('overrides, words', [
    ({'board.voltage_limit': 0.0}, 'voltage_limit'),
    ({'a': 0.5}, 'a out of range'),
    ({'board.status_rate_hz': 2000.0}, 'status_rate_hz'),
])
def test_invalid_parameters_at_start_up_are_refused(ros_domain_id, overrides, words):
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        with pytest.raises((ValueError, ParameterException), match=words):
            DriverNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in overrides.items()])
    finally:
        rclpy.try_shutdown(context=context)


# -- motor commands ---------------------------------------------------------------------

VALID_COMMANDS = [
    command(MotorCommand.OMEGA, [-W, 0.0, W], stamp_s=12.345),
    omega(-0.995 * TIP_LIMIT, 0.0, 0.995 * TIP_LIMIT),      # just inside the margin
    omega(0.0, 0.995 * TIP_LIMIT, -0.995 * TIP_LIMIT),
    omega(-0.995 * HOP_LIMIT, -0.995 * HOP_LIMIT, -0.995 * HOP_LIMIT),
    omega(0.995 * min(TIP_LIMIT, HOP_LIMIT), 0.0, 0.0),
    volts([1.2, 0.0, -1.2], sin_term=[VG, 0.0, VG]),        # gravity compensation terms
    volts([0.0, 1.0, -1.0], cos_term=[0.0, 0.2, -0.2]),
    volts([0.0, 0.0, 0.0]),                                 # a stop
    omega(0.0, 0.0, 0.0),
]


def test_valid_commands_are_forwarded_unchanged(make):
    h = make()
    for k, msg in enumerate(VALID_COMMANDS):
        h.send(msg)
        h.wait_forwarded(k + 1)
        assert h.forwarded_fields()[k] == command_fields(msg), f'command {k} changed'
    h.spin_for(0.1)
    assert len(h.forwarded) == len(VALID_COMMANDS)
    assert h.node._refused == 0
    first = h.forwarded_command(0)
    assert first.header.frame_id == 'host' and first.header.stamp.sec == 12


def truncated():
    return serialize_message(omega(-W, 0.0, W))[:-12]


def extra_bytes():
    return serialize_message(omega(-W, 0.0, W)) + bytes(8)


def with_nan(field, i, mode=MotorCommand.VOLTAGE):
    msg = command(mode, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    getattr(msg, field)[i] = math.nan
    return msg


BAD_COMMANDS = {
    'nan value': (with_nan('value', 0), ("'value[0]'", 'finite')),
    'inf speed': (omega(0.0, 0.0, math.inf), ("'value[2]'", 'finite')),
    'nan sin_term': (with_nan('sin_term', 1), ("'sin_term[1]'", 'finite')),
    'value with 2 entries': (command(MotorCommand.OMEGA, [-W_ROT, W_ROT]),
                             ("'value'", 'got 2')),
    'value with 4 entries': (command(MotorCommand.OMEGA, [-W_ROT, W_ROT, 0.0, 0.0]),
                             ("'value'", 'got 4')),
    'value empty': (command(MotorCommand.OMEGA, []), ("'value'", 'got 0')),
    'sin_term with 2 entries': (
        volts([1.0, 0.0, -1.0], sin_term=[0.1, 0.1]),
        ("'sin_term'", 'got 2')),
    'truncated bytes': (truncated(), ('do not decode',)),
    'a float64 too many': (extra_bytes(), ('bytes after the last field',)),
    'mode 7': (command(7, [0.0, 0.0, 0.0]), ("'mode'",)),
    'sin_term in OMEGA mode': (command(MotorCommand.OMEGA, [-W, 0.0, W], sin_term=[VG, 0, VG]),
                               ("'sin_term'", 'OMEGA mode')),
    'cos_term in OMEGA mode': (command(MotorCommand.OMEGA, [-W, 0.0, W], cos_term=[0, 0, 0.1]),
                               ("'cos_term'", 'OMEGA mode')),
    'voltage above the limit': (volts([1.6, 0.0, -1.6]), ('peak voltage', '1.5 V')),
    'peak with angle terms': (volts([1.3, 0.0, 0.0], sin_term=[0.2, 0.0, 0.0],
                                    cos_term=[0.2, 0.0, 0.0]), ('peak voltage', '1.5 V')),
    'voltage beyond the tipping speed': (volts([-1.48, 0.0, 1.48]),
                                         ('steady-state voltage', 'translation speed limit')),
    'translation beyond the margin': (omega(-1.005 * TIP_LIMIT, 0.0, 1.005 * TIP_LIMIT),
                                      ('translation speed limit', 'omega_tip')),
    'rotation beyond the margin': (omega(1.005 * HOP_LIMIT, 1.005 * HOP_LIMIT,
                                         1.005 * HOP_LIMIT),
                                   ('rotation speed limit', 'omega_hop')),
    'one motor beyond the margin': (omega(0.0, 0.0, -1.005 * min(TIP_LIMIT, HOP_LIMIT)),
                                    ('other speed limit',)),
}


@pytest.mark.parametrize('case', sorted(BAD_COMMANDS))
def test_bad_command_is_refused_with_a_warning_and_not_forwarded(make, capfd, case):
    message, words = BAD_COMMANDS[case]
    h = make(command_timeout_s=0.0)
    h.send(message)
    sentinel = omega(-W_ROT, 0.0, W_ROT)
    h.send(sentinel)
    h.wait_forwarded(1)
    h.spin_for(0.05)
    assert h.forwarded_fields() == [command_fields(sentinel)], \
        'a refused command was forwarded'
    assert h.node._refused == 1
    status = h.wait_diagnostics(lambda s: 'last refused motor_command' in s.message)
    assert status.level == DiagnosticStatus.WARN
    for word in words:
        assert word in status.message, status.message
    refused = {kv.key: kv.value for kv in status.values}['refused']
    assert refused == '1'
    warning = [line for line in capfd.readouterr().err.splitlines()
               if '[WARN]' in line and 'refused motor_command' in line]
    assert warning and all(word in warning[0] for word in words), warning


# -- programs ---------------------------------------------------------------------------

def test_a_valid_program_is_accepted_and_forwarded_unchanged(make):
    h = make()
    msg = program(5, block((-W, 0.0, W), 40, 1.25, 11),
                  block((W_ROT, W_ROT, W_ROT), 20, 0.0, 12),
                  block((0.0, -0.995 * TIP_LIMIT, 0.995 * TIP_LIMIT), 0, 6.28, 13))
    msg.header.stamp = Time(sec=7, nanosec=5)
    response = h.load(msg)
    assert response.accepted, response.message
    assert '3 blocks' in response.message and '60 revolutions' in response.message
    assert h.spin_until(lambda: h.programs)
    assert h.program_fields() == [program_fields(msg)]
    appended = program(5, block((-W, 0.0, W), 3), append=True)
    assert h.load(appended).accepted
    assert h.spin_until(lambda: len(h.programs) == 2)
    assert h.program_fields()[1] == program_fields(appended)
    assert h.node._refused == 0


def test_a_repeated_request_is_answered_but_not_sent_again(make):
    # a client's retry after a lost answer: the board would restart the program
    h = make()
    first = program(21, block((-W, 0.0, W), 40, 1.25, 1))
    assert h.load(first).accepted
    again = h.load(first)
    assert again.accepted and 'already sent' in again.message, again.message
    other = program(22, block((W_ROT, W_ROT, W_ROT), 20, 0.0, 2))
    assert h.load(other).accepted
    assert h.load(first).accepted            # not the last one: a program of its own again
    assert h.spin_until(lambda: len(h.programs) == 3)
    h.spin_for(0.2)
    assert [f[3] for f in h.program_fields()] == [21, 22, 21]


def test_an_empty_program_is_forwarded_as_a_stop(make):
    h = make()
    msg = program(8)
    response = h.load(msg)
    assert response.accepted and 'stop' in response.message, response.message
    assert h.spin_until(lambda: h.programs)
    assert h.program_fields() == [program_fields(msg)]
    assert deserialize_message(h.programs[0], StepProgram).blocks == []


def _too_many_blocks():
    return program(3, *[block((-W, 0.0, W), 1)] * 1025)


BAD_PROGRAMS = {
    'translation beyond the margin': (
        program(2, block((-W, 0.0, W), 5), block((1.005 * TIP_LIMIT, 0.0, -TIP_LIMIT), 5)),
        ('blocks[1]', 'translation speed limit', 'omega_tip')),
    'rotation beyond the margin': (program(2, block((-1.005 * HOP_LIMIT,) * 3, 5, 0.0, 4)),
                                   ('blocks[0]', 'rotation speed limit', 'omega_hop')),
    'stop_phase above 2 pi': (program(2, block((-W, 0.0, W), 5, 7.0)),
                              ('stop_phase', 'out of range')),
    'stop_phase 2 pi': (program(2, block((-W, 0.0, W), 5, TWO_PI)),
                        ('stop_phase', 'out of range')),
    'stop_phase negative': (program(2, block((-W, 0.0, W), 5, -0.1)),
                            ('stop_phase', 'out of range')),
    'stop_phase nan': (program(2, block((-W, 0.0, W), 5, math.nan)), ('stop_phase', 'finite')),
    'nan speed': (program(2, block((-W, math.nan, W), 5)), ('blocks[0]', 'omega[1]', 'finite')),
    'no motor running': (program(2, block((0.0, 0.0, 0.0), 5)), ('every motor speed is 0',)),
    'omega with 2 entries': (program(2, block((-W, W), 5)),
                             ('blocks[0]', 'omega', 'got 2')),
    'omega with 4 entries': (program(2, block((-W, 0.0, W, 0.0), 5)),
                             ('blocks[0]', 'omega', 'got 4')),
    'open-ended block before another': (
        program(2, block((-W, 0.0, W), 0), block((-W, 0.0, W), 5)),
        ('blocks[0]', 'not the last block')),
    'too many blocks': (_too_many_blocks(), ('1025 blocks', '1024')),
}


@pytest.mark.parametrize('case', sorted(BAD_PROGRAMS))
def test_bad_program_is_refused_with_the_reason_and_not_forwarded(make, capfd, case):
    msg, words = BAD_PROGRAMS[case]
    h = make()
    response = h.load(msg)
    assert not response.accepted
    for word in words:
        assert word in response.message, response.message
    sentinel = program(9, block((-W, 0.0, W), 5))
    assert h.load(sentinel).accepted
    assert h.spin_until(lambda: h.programs)
    h.spin_for(0.05)
    assert h.program_fields() == [program_fields(sentinel)], \
        'a refused program was forwarded'
    status = h.wait_diagnostics(lambda s: 'last refused load_program' in s.message)
    assert status.level == DiagnosticStatus.WARN and words[0] in status.message
    warning = [line for line in capfd.readouterr().err.splitlines()
               if '[WARN]' in line and 'refused load_program' in line]
    assert warning and words[0] in warning[0], warning


# -- watchdog -----------------------------------------------------------------------------

def test_watchdog_stops_the_board_after_silence(make):
    h = make(command_timeout_s=0.3)
    sent = time.monotonic()
    h.send(omega(-W, 0.0, W))
    h.wait_forwarded(1)
    h.wait_forwarded(2)
    elapsed = time.monotonic() - sent
    stop = h.forwarded_command(1)
    assert stop.mode == MotorCommand.VOLTAGE
    assert stop.value.tolist() == [0.0, 0.0, 0.0]
    assert stop.sin_term.tolist() == [0.0, 0.0, 0.0] and stop.cos_term.tolist() == [0.0] * 3
    assert elapsed >= 0.3, f'stopped after {elapsed:.3f} s, before command_timeout_s'
    h.spin_for(0.5)
    assert len(h.forwarded) == 2, 'more than one stop'
    assert h.node._watchdog.is_canceled()


def test_watchdog_is_fed_by_commands_and_disarmed_by_a_stop(make):
    h = make(command_timeout_s=1.0)
    running = omega(-W, 0.0, W)
    end = time.monotonic() + 1.5                    # longer than the timeout
    sent = 0
    while time.monotonic() < end:
        h.send(running)
        sent += 1
        h.spin_for(0.05)
    h.wait_forwarded(sent)
    h.spin_for(0.05)
    assert h.forwarded_fields() == [command_fields(running)] * sent, 'stopped while fed'
    # a zero command is a stop: nothing to watch after it
    h.send(omega(0.0, 0.0, 0.0))
    h.wait_forwarded(sent + 1)
    h.spin_for(1.3)
    assert len(h.forwarded) == sent + 1
    assert h.node._watchdog.is_canceled()


def test_watchdog_off_with_timeout_zero(make):
    h = make(command_timeout_s=0.0)
    h.send(omega(-W, 0.0, W))
    h.wait_forwarded(1)
    h.spin_for(0.6)
    assert len(h.forwarded) == 1


# -- board status -------------------------------------------------------------------------

def board_status(state, fault=BoardStatus.FAULT_NONE, event=BoardStatus.EVENT_PERIODIC,
                 message=''):
    msg = BoardStatus(state=state, fault=fault, event=event, message=message, program_id=4,
                      block_index=0, block_id=1, blocks_done=0, blocks_total=2)
    msg.header.stamp = Time(sec=3, nanosec=250000000)
    return msg


def test_diagnostics_reflect_the_board_status(make):
    h = make()
    first = h.wait_diagnostics(lambda s: s.name == 'driver: motor board')
    assert first.level == DiagnosticStatus.WARN and 'no board/status' in first.message
    n = len(h.diagnostics)
    h.status_pub.publish(board_status(BoardStatus.STATE_RUN))
    h.status_pub.publish(board_status(
        BoardStatus.STATE_FAULT, BoardStatus.FAULT_PHASE_LOCK, BoardStatus.EVENT_FAULT,
        'phase lock: group DEF not in step after 2.00 s'))
    fault = h.wait_diagnostics(lambda s: s.level == DiagnosticStatus.ERROR, n)
    assert 'fault phase_lock' in fault.message and 'not in step' in fault.message
    values = {kv.key: kv.value for kv in fault.values}
    assert values['state'] == 'fault' and values['fault'] == 'phase_lock'
    assert values['program_id'] == '4' and values['blocks_done'] == '0/2'
    assert values['board_time_s'] == '3.250000'
    # the fault shows until the board reports otherwise
    n = len(h.diagnostics)
    h.status_pub.publish(board_status(BoardStatus.STATE_IDLE))
    ok = h.wait_diagnostics(lambda s: s.level == DiagnosticStatus.OK, n)
    assert ok.message == 'board idle'


def test_diagnostics_report_refusals_at_once(make):
    h = make()
    h.status_pub.publish(board_status(BoardStatus.STATE_IDLE))
    assert h.spin_until(lambda: h.node._status is not None)
    n = len(h.diagnostics)
    h.send(omega(-math.inf, 0.0, 0.0))
    status = h.wait_diagnostics(lambda s: 'last refused' in s.message, n)
    assert status.level == DiagnosticStatus.WARN
    assert status.message.startswith('board idle; last refused motor_command')
    assert "'value[0]'" in status.message
    # a refusal while the board is in FAULT keeps the ERROR and still names the refusal
    h.status_pub.publish(board_status(
        BoardStatus.STATE_FAULT, BoardStatus.FAULT_STALL, BoardStatus.EVENT_FAULT,
        'stall: motor D driven for 2.00 s but not turning'))
    h.wait_diagnostics(lambda s: s.level == DiagnosticStatus.ERROR, n)
    n = len(h.diagnostics)
    h.send(volts([2.0, 0.0, 0.0]))
    status = h.wait_diagnostics(lambda s: 'last refused' in s.message, n)
    assert status.level == DiagnosticStatus.ERROR
    assert 'fault stall' in status.message and 'peak voltage' in status.message


def test_a_malformed_board_status_does_not_stop_the_driver(make):
    # Kilted does not check fields: codes out of range reach the callback as they are.
    h = make()
    h.status_pub.publish(BoardStatus(state=BoardStatus.STATE_FAULT, fault=99, event=200,
                                     message='from a newer board'))
    assert h.spin_until(lambda: h.node._status is not None)
    status = h.wait_diagnostics(lambda s: s.level == DiagnosticStatus.ERROR)
    assert 'fault ?' in status.message
    h.status_pub.publish(BoardStatus(state=77, event=BoardStatus.EVENT_PERIODIC))
    assert h.spin_until(lambda: h.node._status.state == 77)
    n = len(h.diagnostics)
    h.send(omega(-W, 0.0, W))                     # still forwarding
    h.wait_forwarded(1)
    status = h.wait_diagnostics(lambda s: s.name == 'driver: motor board', n)
    assert {kv.key: kv.value for kv in status.values}['state'] == '?'
