"""
System test: bad input to every node, command arrays of the wrong length, and shutdown.

Every node of the suite runs as the process a user starts: the simulator,
the driver and the planner; the hardware bridge (namespace ``/hw``) on a board
emulator's pty; and ``vibrobot record``.  The test client is another process
on this module's ROS_DOMAIN_ID, with Kilted's default (unchecked) messages.

- Command arrays: a MotorCommand whose ``value`` holds 2 or 4 entries, sent to
  the driver, the simulator's board and the bridge, is refused by each with a
  reason naming the length, and no motor moves.
- Fuzz: truncated, oversized and random bytes on each raw subscription of each
  node: every node stays up, the refusals are counted on /diagnostics (at
  least every payload that does not decode), and each node still does its job.
- Shutdown: two SIGINTs 50 ms apart to each node process, as a terminal under
  ``ros2 launch`` sends them: exit 0, "finished cleanly", no traceback, and a
  last output of 0 V from the driver (on ``board/motor_command``) and from the
  bridge (the emulator's motors disabled at 0 V); SIGTERM to a driver alike.
"""

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from diagnostic_msgs.msg import DiagnosticArray  # noqa: I100 -- ROS messages after rclpy
from geometry_msgs.msg import PoseStamped, Twist
from rcl_interfaces.srv import GetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from system_client import SENSOR_LISTEN_QOS, stamp_s, stop_process, SystemClient
from vibrobot_interfaces.msg import BoardStatus, MotorBlock, MotorCommand, StepCommand, \
    StepProgram

from vibrobot_ros.nodes.common import decode_message, DEFAULT_QOS, STATUS_QOS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
TIMEOUT = 60.0                # s: start-up of six processes on a loaded 2-core machine
W = 9800.0 * 2.0 * 3.141592653589793 / 60.0   # a translation below omega_tip [rad/s]
BRIDGE_ARGS = ['-p', 'link_timeout_s:=1.0', '-p', 'reconnect_period_s:=0.2',
               '-p', 'ack_timeout_s:=1.0']
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def omega_command(values):
    """Return a MotorCommand OMEGA with ``values`` as given (any length: Kilted checks none)."""
    return MotorCommand(mode=MotorCommand.OMEGA, value=[float(v) for v in values])


def fuzz_payloads(msg, seed):
    """Return the bad byte strings for a valid message: truncated, oversized, random."""
    whole = serialize_message(msg)
    rng = random.Random(seed)
    return ([whole[:len(whole) // 8 * 4], whole[:-4], whole + bytes(64),
             whole + bytes(rng.randrange(256) for _ in range(40))]
            + [bytes(rng.randrange(256) for _ in range(n)) for n in (1, 7, 33, 200, 4000)])


def as_received(payload):
    """Return the bytes a subscriber gets: DDS pads a serialized payload to a multiple of 4."""
    return payload + bytes(-len(payload) % 4)


class Client(SystemClient):
    """Publishes to every node's inputs; records statuses, joints, diagnostics, commands."""

    def __init__(self):
        super().__init__('bad_input_test_client')
        node = self.node
        self.pubs = {}
        self.driver_gids = set()
        self.statuses = {'': [], '/hw': []}
        self.joints = {'': [], '/hw': []}
        self.diag = []          # (name, message, {key: value})
        self.forwarded = []     # (wall time, MotorCommand) from the driver on board/motor_command
        for ns in ('', '/hw'):
            self._raw(BoardStatus, f'{ns}/board/status', self.statuses[ns].append, STATUS_QOS)
            node.create_subscription(JointState, f'{ns}/joint_states',
                                     lambda m, ns=ns: self.joints[ns].append(
                                         (stamp_s(m.header.stamp), *m.velocity)),
                                     SENSOR_LISTEN_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, RECORD_QOS)
        self._raw(MotorCommand, '/board/motor_command', self._forwarded, RECORD_QOS)

    def _raw(self, msg_type, topic, callback, qos):
        """Subscribe where this client's own fuzz goes: skip what does not decode."""
        def decoded(data, info):
            msg, _ = decode_message(data, msg_type)
            if msg is not None:
                callback(msg, info) if callback == self._forwarded else callback(msg)
        self.node.create_subscription(msg_type, topic, decoded, qos, raw=True)

    def _forwarded(self, msg, info):
        """Keep what the driver sends (this client publishes on the topic too)."""
        gid = bytes(info['publisher_gid']['data'])
        if gid not in self.driver_gids:   # (a message may outlive its publisher on the graph)
            self.driver_gids.update(
                bytes(i.endpoint_gid) for i in
                self.node.get_publishers_info_by_topic('/board/motor_command')
                if i.node_name == 'driver')
        if gid in self.driver_gids:
            self.forwarded.append((time.monotonic(), msg))

    def pub(self, msg_type, topic):
        if topic not in self.pubs:
            self.pubs[topic] = self.node.create_publisher(msg_type, topic, DEFAULT_QOS)
        return self.pubs[topic]

    def _diag(self, msg):
        for status in msg.status:
            self.diag.append((status.name, status.message,
                              {kv.key: kv.value for kv in status.values}))

    def newest_diag(self, name):
        found = [d for d in self.diag if d[0] == name]
        return found[-1] if found else None

    def rejected(self, ns, since):
        return [s.message for s in self.statuses[ns][since:]
                if s.event == BoardStatus.EVENT_REJECTED]

    def send_command(self):
        topic, values = self.command
        self.pub(MotorCommand, topic).publish(omega_command(values))


class Suite:
    """The node processes of this module and their logs."""

    def __init__(self, env, log_dir):
        self.env, self.log_dir = env, log_dir
        self.link = str(log_dir / 'board')
        self.procs, self.logs = {}, {}

    def start(self, name, argv, stdout=None):
        log = self.logs[name] = open(self.log_dir / f'{name}.log', 'w')
        self.procs[name] = subprocess.Popen(
            argv, env=self.env, stdout=stdout or log,
            stderr=log if stdout else subprocess.STDOUT, text=True)
        return self.procs[name]

    def log(self, name):
        return (self.log_dir / f'{name}.log').read_text()

    def alive(self):
        return {name: proc.poll() is None for name, proc in self.procs.items()}

    def stop_all(self):
        for proc in self.procs.values():
            stop_process(proc, timeout=10.0)
        for log in self.logs.values():
            log.close()


@pytest.fixture(scope='module')
def suite(ros_env, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('bad_input')
    suite = Suite(ros_env(), tmp)
    emulator = suite.start('emulator', [os.path.join(BIN, 'vibrobot'), 'board-emulator',
                                        '--config', CONFIG, '--link', suite.link],
                           stdout=subprocess.PIPE)
    assert emulator.stdout.readline().strip() == suite.link, suite.log('emulator')
    params = ['--ros-args', '--params-file', CONFIG]
    suite.start('bridge', [os.path.join(BIN, 'vibrobot-hardware-bridge'), *params,
                           '-r', '__ns:=/hw', '-p', f'port:={suite.link}', *BRIDGE_ARGS])
    suite.start('simulator', [os.path.join(BIN, 'vibrobot-simulator'), *params])
    suite.start('driver', [os.path.join(BIN, 'vibrobot-driver'), *params])
    suite.start('planner', [os.path.join(BIN, 'vibrobot-planner'), *params])
    suite.start('recorder', [os.path.join(BIN, 'vibrobot'), 'record', '-o',
                             str(tmp / 'bag')])
    client = suite.client = Client()
    try:
        def up():
            names = {d[0] for d in client.diag}
            return (len(client.joints['']) > 5 and len(client.joints['/hw']) > 5
                    and 'driver: motor board' in names
                    and 'hardware_bridge: motor board' in names
                    and client.pub(StepCommand, '/cmd_step').get_subscription_count() >= 2
                    and '+ /cmd_step [' in suite.log('recorder'))
        assert client.spin_until(up, TIMEOUT), {n: suite.log(n)[-1500:] for n in suite.procs}
        yield suite
    finally:
        client.close()
        suite.stop_all()


def test_command_arrays_of_2_and_4_entries_are_refused_naming_the_length(suite):
    client = suite.client
    since = {ns: len(client.statuses[ns]) for ns in client.statuses}
    n_forwarded = len(client.forwarded)
    for values in ([-W, W], [-W, 0.0, W, 0.0]):
        client.pub(MotorCommand, '/motor_command').publish(omega_command(values))
        client.pub(MotorCommand, '/board/motor_command').publish(omega_command(values))
        client.pub(MotorCommand, '/hw/board/motor_command').publish(omega_command(values))
        block = MotorBlock(block_id=1, omega=[float(v) for v in values], revolutions=5)
        client.pub(StepProgram, '/board/program').publish(
            StepProgram(program_id=7, blocks=[block]))

    def refused_all():
        sim, hw = client.rejected('', since['']), client.rejected('/hw', since['/hw'])
        driver = client.newest_diag('driver: motor board')
        return (sum('got 2' in m for m in sim) >= 2 and sum('got 4' in m for m in sim) >= 2
                and any('got 2' in m for m in hw) and any('got 4' in m for m in hw)
                and driver is not None and int(driver[2]['refused']) >= 2)
    assert client.spin_until(refused_all, TIMEOUT), (
        client.rejected('', since['']), client.rejected('/hw', since['/hw']),
        client.newest_diag('driver: motor board'))
    for ns in ('', '/hw'):
        for message in client.rejected(ns, since[ns]):
            assert "field 'value' must have 3 entries" in message or \
                'omega must have 3 values' in message, message
    warnings = suite.log('driver')
    assert "refused motor_command: field 'value' must have 3 entries (D, E, F), got 2" \
        in warnings, warnings[-2000:]
    # nothing moved: the driver forwarded nothing, no board accepted anything, no motor turns
    client.spin_until(lambda: False, 1.0)
    assert len(client.forwarded) == n_forwarded
    for ns in ('', '/hw'):
        assert not any(s.event == BoardStatus.EVENT_ACCEPTED
                       for s in client.statuses[ns][since[ns]:]), ns
        assert all(s.state == BoardStatus.STATE_IDLE for s in client.statuses[ns][-3:]), ns
        assert not any(any(row[1:]) for row in client.joints[ns][-10:]), ns


def _valid_messages():
    return {
        MotorCommand: omega_command([0.0, 0.0, 0.0]),
        StepProgram: StepProgram(program_id=3, blocks=[MotorBlock(
            block_id=1, omega=[-W, 0.0, W], revolutions=2)]),
        BoardStatus: BoardStatus(message='fuzz'),
        StepCommand: StepCommand(step=Twist(), cycles=0),
        PoseStamped: PoseStamped(),
    }


# (node, topic, type, how its refusals are counted: (diagnostic status name, key))
FUZZ_TARGETS = [
    ('simulator', '/board/motor_command', MotorCommand,
     ('simulator: simulation', 'rejected_commands')),
    ('simulator', '/board/program', StepProgram, ('simulator: simulation', 'rejected_commands')),
    ('driver', '/motor_command', MotorCommand, ('driver: motor board', 'refused')),
    ('driver', '/board/status', BoardStatus, ('driver: motor board', 'refused')),
    ('planner', '/cmd_step', StepCommand, ('planner: inputs', 'refused cmd_step')),
    ('bridge', '/hw/board/motor_command', MotorCommand,
     ('hardware_bridge: motor board', 'refused commands')),
    ('bridge', '/hw/board/program', StepProgram,
     ('hardware_bridge: motor board', 'refused commands')),
    ('bridge', '/hw/pose_sensor/pose', PoseStamped,
     ('hardware_bridge: inputs', 'refused pose_sensor/pose')),
]


def _count(client, name, key):
    found = client.newest_diag(name)
    return int(found[2].get(key, 0)) if found else 0


def test_truncated_oversized_and_random_bytes_leave_every_node_up_and_are_counted(suite):
    client = suite.client
    valid = _valid_messages()
    expected = {}
    before = {target: _count(client, *target) for *_, target in FUZZ_TARGETS}
    for k, (node, topic, msg_type, target) in enumerate(FUZZ_TARGETS):
        payloads = fuzz_payloads(valid[msg_type], seed=k)
        undecodable = sum(decode_message(as_received(p), msg_type)[0] is None
                          for p in payloads)
        assert undecodable >= len(payloads) - 2, (topic, undecodable)   # the fuzz is bad
        expected[target] = expected.get(target, 0) + undecodable
        publisher = client.pub(msg_type, topic)
        for payload in payloads:
            publisher.publish(payload)              # raw bytes, as they are
            client.spin_until(lambda: False, 0.02)

    def counted():
        return all(_count(client, *target) - before[target] >= n
                   for target, n in expected.items())
    assert client.spin_until(counted, TIMEOUT), {
        target: (_count(client, *target) - before[target], n)
        for target, n in expected.items()}
    assert all(suite.alive().values()), suite.alive()
    # and each still works: the driver forwards a valid command, the boards run it
    since = {ns: len(client.statuses[ns]) for ns in client.statuses}
    client.command = ('/motor_command', (-W, 0.0, W))
    assert client.spin_until(lambda: any(
        s.state == BoardStatus.STATE_RUN for s in client.statuses[''][since['']:]), TIMEOUT)
    client.command = ('/hw/board/motor_command', (-W, 0.0, W))
    assert client.spin_until(lambda: any(
        s.state == BoardStatus.STATE_RUN for s in client.statuses['/hw'][since['/hw']:]),
        TIMEOUT)
    client.command = None
    # every node's executor still answers (its parameter service)
    for name in ('simulator', 'driver', 'planner', 'hw/hardware_bridge', 'recorder'):
        service = client.node.create_client(GetParameters, f'/{name}/get_parameters')
        assert service.wait_for_service(timeout_sec=TIMEOUT), name
        future = service.call_async(GetParameters.Request(names=['use_sim_time']))
        assert client.spin_until(future.done, TIMEOUT), name
        assert len(future.result().values) == 1, name
    for name in ('simulator', 'driver', 'planner', 'bridge', 'recorder'):
        assert 'Traceback' not in suite.log(name), suite.log(name)[-3000:]


def test_sigterm_ends_a_node_cleanly_at_0_V(suite):
    # a second driver of its own, in /term: SIGTERM while it forwards a motion
    client = suite.client
    forwarded = []
    client._raw(MotorCommand, '/term/board/motor_command', lambda m: forwarded.append(m),
                RECORD_QOS)
    driver = suite.start('driver_term', [os.path.join(BIN, 'vibrobot-driver'), '--ros-args',
                                         '--params-file', CONFIG, '-r', '__ns:=/term'])
    client.command = ('/term/motor_command', (-W, 0.0, W))
    assert client.spin_until(lambda: len(forwarded) > 3, TIMEOUT), suite.log('driver_term')
    client.command = None
    driver.send_signal(signal.SIGTERM)
    assert driver.wait(timeout=30) == 0, suite.log('driver_term')[-2000:]
    client.spin_until(lambda: False, 0.5)
    log = suite.log('driver_term')
    assert 'SIGTERM: finished cleanly' in log and 'Traceback' not in log, log[-2000:]
    assert any(forwarded[0].value) and list(forwarded[-1].value) == [0.0] * 3
    assert forwarded[-1].mode == MotorCommand.VOLTAGE


def test_two_sigints_50_ms_apart_end_every_node_cleanly_at_0_V(suite):
    client = suite.client
    # the driver and the bridge drive motors when the signals come
    client.command = ('/motor_command', (-W, 0.0, W))
    assert client.spin_until(lambda: client.statuses[''] and
                             client.statuses[''][-1].state == BoardStatus.STATE_RUN, TIMEOUT)
    client.command = ('/hw/board/motor_command', (-W, 0.0, W))
    assert client.spin_until(lambda: client.joints['/hw'] and
                             abs(client.joints['/hw'][-1][1]) > 100.0, TIMEOUT)
    client.command = ('/motor_command', (-W, 0.0, W))   # the driver's turn again, last
    n = len(client.forwarded)
    assert client.spin_until(lambda: len(client.forwarded) > n + 2, TIMEOUT)
    assert client.driver_gids and any(client.forwarded[-1][1].value)
    client.command = None
    names = ('driver', 'bridge', 'simulator', 'planner', 'recorder')
    procs = {name: suite.procs[name] for name in names}
    assert all(proc.poll() is None for proc in procs.values())
    signalled = time.monotonic()
    for proc in procs.values():
        proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    for proc in procs.values():
        proc.send_signal(signal.SIGINT)
    client.spin_until(lambda: all(p.poll() is not None for p in procs.values()), 30.0)
    codes = {name: proc.wait(timeout=30) for name, proc in procs.items()}
    logs = {name: suite.log(name) for name in names}
    assert codes == dict.fromkeys(names, 0), {n: logs[n][-2000:] for n in names if codes[n]}
    for name in names:
        assert 'Traceback' not in logs[name] and 'KeyboardInterrupt' not in logs[name], \
            logs[name][-3000:]
    for name in names:
        assert 'SIGINT: finished cleanly' in logs[name], logs[name][-2000:]
    assert 'bag:' in logs['recorder']
    # the driver's last output: 0 V to every motor
    last = [m for t, m in client.forwarded if t >= signalled]
    assert last, 'the driver sent nothing on its way out'
    assert last[-1].mode == MotorCommand.VOLTAGE and list(last[-1].value) == [0.0] * 3
    assert not any(last[-1].sin_term) and not any(last[-1].cos_term)
    # the bridge's: the emulator's motors disabled at 0 V
    client.spin_until(lambda: False, 0.5)
    assert suite.log('emulator').rstrip().endswith('motors disabled (0 V)'), \
        suite.log('emulator')[-2000:]
