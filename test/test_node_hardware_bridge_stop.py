"""
In-process tests of the hardware bridge's angle stop (vibrobot_ros.nodes.hardware_bridge).

The serial protocol carries no stop, so the bridge applies MotorCommand's angle stop
itself, at each STATE report, to the angles it publishes on /joint_states.  Here the
node runs in its own rclpy context on this module's ROS_DOMAIN_ID with a fake board
(a :class:`SystemBackend` that the test feeds report by report and that records what
the bridge writes) in place of the serial port; commands go straight to
``voltage_command_callback``, as the executor would deliver them, so the tests need
neither DDS discovery nor fixed sleeps: they wait on the bridge's I/O thread having
taken each report and written after it.
"""

import math
import queue
import threading
import time

import pytest
import rclpy
from rclpy.parameter import Parameter

from vibrobot_interfaces.msg import MotorCommand  # noqa: I100 -- ROS messages after rclpy

from vibrobot_ros.hardware.backend import BackendState, BoardInfo, HardwareError, MotorStates
from vibrobot_ros.hardware.backend import SystemBackend
from vibrobot_ros.nodes.hardware_bridge import HardwareBridgeNode
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import steady_state_speed

PARAMS = load_params()
TIMEOUT = 10.0      # s, wall
ZERO = (0.0, 0.0, 0.0)
RUN = (1.0, -1.0, 1.2)
SIN = (0.1, 0.1, 0.1)


class FakeBoard(SystemBackend):
    """A board fed report by report (``report``); it records the newest write."""

    def __init__(self, sensing=True):
        super().__init__()
        self.sensing = sensing
        self.port = 'fake-board'
        self.reconnect_period_s = 0.05
        self.configurations = 0
        self.last_board_error = ''
        self.latest = None
        self.sent_terms = (ZERO, ZERO)
        self.frame_counters = {}
        self.available = True
        self.reports = queue.Queue()
        self.written = None             # (volts, sin_term, cos_term) of the newest write
        self.writes = 0
        self._cond = threading.Condition()

    def reconnect(self):
        if self.available and self.state in (BackendState.UNCONFIGURED, BackendState.ERROR):
            self.on_configure()
            self.on_activate()
        return self.state is BackendState.ACTIVE

    def _configure(self):
        self.configurations += 1
        s = self.sensing
        return BoardInfo(board_id='FAKE-1', protocol_version=2, speed_sensing=s,
                         position_sensing=s, current_sensing=s, angle_terms=s,
                         report_period_s=0.002, watchdog_s=0.2, v_max=3.0)

    def _activate(self):
        pass

    def _deactivate(self):
        pass

    def _cleanup(self):
        pass

    def _safe_state(self):
        pass

    def _read(self, timeout):
        try:
            item = self.reports.get(timeout=timeout)
        except queue.Empty:
            return None
        if isinstance(item, Exception):
            raise item
        self.latest = item
        return item

    def _write(self, volts, sin_term, cos_term):
        with self._cond:
            self.written = tuple(tuple(float(x) for x in v) for v in (volts, sin_term, cos_term))
            self.sent_terms = self.written[1:]
            self.writes += 1
            self._cond.notify_all()

    def wait_writes(self, count, timeout=TIMEOUT):
        """Wait until ``count`` writes were made in all; return the newest one."""
        with self._cond:
            assert self._cond.wait_for(lambda: self.writes >= count, timeout), self.writes
            return self.written

    def report(self, positions=None, velocities=None, volts=ZERO, stamp=None):
        """Feed one STATE report; return the bridge's write after it took the report."""
        with self._cond:
            n = self.writes
        self.reports.put(MotorStates(
            stamp=time.monotonic() if stamp is None else stamp, voltages=tuple(volts),
            positions=None if positions is None else tuple(float(p) for p in positions),
            velocities=None if velocities is None else tuple(float(v) for v in velocities),
            currents=ZERO if self.sensing else None, enabled=True))
        # the cycle that takes the report writes after it; at most one write of a cycle
        # whose read had ended before the report came goes first
        return self.wait_writes(n + 2)


class Bridge:
    """The bridge node on a fake board, in a private context."""

    def __init__(self, domain_id, sensing=True, **overrides):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.board = FakeBoard(sensing=sensing)
        overrides.setdefault('command_timeout_s', 60.0)
        self.node = HardwareBridgeNode(
            context=self.context, backend=self.board,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.board.wait_writes(1)             # connected, writing

    def command(self, volts=RUN, sin_term=SIN, stop=None):
        msg = MotorCommand(mode=MotorCommand.VOLTAGE, value=list(volts),
                           sin_term=list(sin_term))
        if stop is not None:
            msg.stop_sense, msg.stop_motor, msg.stop_angle = stop
        self.node.voltage_command_callback(msg)
        return msg

    def values(self):
        (status,) = self.node.diagnostics().status
        return {kv.key: kv.value for kv in status.values}

    def close(self):
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def make(ros_domain_id):
    made = []

    def factory(**kwargs):
        bridge = Bridge(ros_domain_id, **kwargs)
        made.append(bridge)
        return bridge
    yield factory
    for bridge in made:
        bridge.close()


def driving(written):
    return written == (RUN, SIN, ZERO)


def stopped(written):
    return written == (ZERO, ZERO, ZERO)


def test_the_stop_holds_0v_from_the_report_past_the_angle_while_it_repeats(make):
    b = make()
    board = b.board
    stop = (MotorCommand.STOP_CCW, 2, 10.0)        # motor F, counterclockwise, at 10 rad
    b.command(stop=stop)
    assert b.values()['angle stop'] == 'armed'     # no angles yet: armed, driving
    assert b.values()['angle stop target'] == 'motor F at 10.0000 rad (counterclockwise)'
    assert driving(board.report([0.0, 0.0, 9.0], [100.0, -100.0, 100.0]))
    assert driving(board.report([0.0, 0.0, 9.99], [100.0, -100.0, 100.0]))
    # the first report at the angle or past it: every motor 0 V, angle terms included
    assert stopped(board.report([0.0, 0.0, 10.0], [100.0, -100.0, 100.0]))
    values = b.values()
    assert (values['angle stop'], values['angle stops reached']) == ('reached', '1')
    assert values['commanded voltages [V]'] == '1.0000, -1.0000, 1.2000'
    (status,) = b.node.diagnostics().status
    assert 'angle stop reached: motors 0 V' in status.message
    # the same stop repeats: held, also when the motor swings back behind the angle
    for angle in (10.5, 9.5, 8.0):
        b.command(stop=stop)
        assert stopped(board.report([0.0, 0.0, angle], [0.0, 0.0, -5.0]))
    assert b.values()['angle stops reached'] == '1'
    # another stop releases it (F at 8 rad, not there yet): the command drives again
    b.command(stop=(MotorCommand.STOP_CCW, 2, 20.0))
    assert b.values()['angle stop'] == 'armed'
    assert driving(board.report([0.0, 0.0, 8.0], [0.0, 0.0, 0.0]))
    # a stop already passed holds at once, on the newest angles, before the next report
    b.command(stop=(MotorCommand.STOP_CW, 1, 1.0))   # E clockwise to 1 rad: E is at 0
    assert b.node._angle_stop.latched and b.values()['angle stop'] == 'reached'
    assert stopped(board.wait_writes(board.writes + 1))
    assert stopped(board.report([0.0, 0.0, 8.0], [0.0, 0.0, 0.0]))
    # no stop: released
    b.command()
    assert b.values()['angle stop'] == 'none' and b.values()['angle stop target'] == 'none'
    assert driving(board.report([0.0, 0.0, 8.0], [0.0, 0.0, 0.0]))
    assert b.values()['angle stops reached'] == '2'


def test_a_bad_stop_is_refused_by_field_and_the_previous_command_stays(make):
    b = make()
    stop = (MotorCommand.STOP_CW, 0, -50.0)
    b.command(stop=stop)
    assert driving(b.board.report([0.0, 0.0, 0.0], [-100.0, 100.0, 100.0]))
    for field, value in (('stop_sense', 2), ('stop_motor', 3), ('stop_angle', math.nan),
                         ('stop_angle', -math.inf)):
        msg = MotorCommand(mode=MotorCommand.VOLTAGE, value=[0.0, 0.0, 0.0],
                           stop_sense=MotorCommand.STOP_CCW)
        setattr(msg, field, value)
        b.node.voltage_command_callback(msg)
        assert f"field '{field}'" in b.values()['last rejection']
    values = b.values()
    assert values['rejected commands'] == '4'
    assert values['angle stop'] == 'armed'
    assert values['angle stop target'] == 'motor D at -50.0000 rad (clockwise)'
    assert driving(b.board.report([-10.0, 0.0, 0.0], [-100.0, 100.0, 100.0]))
    assert stopped(b.board.report([-50.5, 0.0, 0.0], [-100.0, 100.0, 100.0]))


def test_the_command_timeout_and_a_lost_link_clear_the_stop(make):
    b = make()
    board = b.board
    stop = (MotorCommand.STOP_CCW, 0, 3.0)
    b.command(stop=stop)
    assert stopped(board.report([3.5, 0.0, 0.0], [100.0, 0.0, 0.0]))
    assert b.values()['angle stop'] == 'reached'
    # no command for command_timeout_s: 0 V, and the stop is forgotten
    b.node.set_parameters([Parameter('command_timeout_s', value=0.2)])
    deadline = time.monotonic() + TIMEOUT
    while b.values()['command timeouts'] == '0' and time.monotonic() < deadline:
        board.report([3.5, 0.0, 0.0], ZERO)
    b.node.set_parameters([Parameter('command_timeout_s', value=60.0)])
    assert b.values()['command timeouts'] == '1'
    assert b.values()['angle stop'] == 'none'
    assert stopped(board.report([3.5, 0.0, 0.0], ZERO))
    # the same stop again: armed afresh, and at once reached on the newest angles
    b.command(stop=stop)
    assert b.values()['angle stop'] == 'reached'
    b.command(stop=(MotorCommand.STOP_CCW, 0, 30.0))
    assert driving(board.report([3.5, 0.0, 0.0], ZERO))
    # the link fails: the command and its stop are gone; after the reconnection a
    # command with the same stop is armed (the new board's angles are not known yet)
    board.available = False
    board.reports.put(HardwareError('link lost (test)'))
    deadline = time.monotonic() + TIMEOUT
    while board.state is BackendState.ACTIVE and time.monotonic() < deadline:
        time.sleep(0.01)
    assert board.state is BackendState.ERROR
    assert b.values()['angle stop'] == 'none'
    connections = board.configurations
    board.available = True
    deadline = time.monotonic() + TIMEOUT
    while board.configurations == connections and time.monotonic() < deadline:
        time.sleep(0.01)
    board.wait_writes(board.writes + 1)
    b.command(stop=(MotorCommand.STOP_CCW, 0, 30.0))
    assert b.values()['angle stop'] == 'armed'
    assert driving(board.report([0.1, 0.0, 0.0], ZERO))
    assert stopped(board.report([30.1, 0.0, 0.0], ZERO))


def test_without_sensing_the_stop_applies_to_the_estimated_angles(make):
    # a board that senses nothing: /joint_states carries the Eq. 11 estimate from the
    # applied voltages, and the stop is checked against that estimate
    b = make(sensing=False)
    board = b.board
    volts = (0.0, -1.2, 0.0)
    w = steady_state_speed(PARAMS.motor, 1.2)      # ~700 rad/s
    stop = (MotorCommand.STOP_CW, 1, -50.0)        # E, clockwise, 50 rad on
    b.command(volts=volts, sin_term=ZERO, stop=stop)
    t, period = time.monotonic(), 0.002
    board.report(volts=ZERO, stamp=t)
    for k in range(1, 1000):
        written = board.report(volts=volts, stamp=t + k * period)
        theta = b.node._theta[1]
        if written == (ZERO, ZERO, ZERO):
            break
        assert written == (volts, ZERO, ZERO) and theta > -50.0, (k, theta)
        previous = theta
    else:
        pytest.fail(f'never stopped; E estimated at {theta} rad')
    # 0 V from the first estimate past the angle, within one report of motion
    assert previous > -50.0 >= theta > -50.0 - 1.5 * w * period, (previous, theta)
    assert b.values()['angle stop'] == 'reached'
