"""
System test: the ``vibrobot-simulator`` and ``vibrobot-driver`` console scripts as processes.

A user (or ``ros2 topic pub``) publishes MotorCommand on ``motor_command``;
the driver checks it and forwards it to the simulated board, whose speed
loop and phase lock run inside the simulation.  The processes run as a user
runs them (console scripts, config/platform.yaml as the parameter file,
real-time pacing, /clock on), on this module's ROS_DOMAIN_ID.  Checks: an
OMEGA command translates the platform at the step per revolution of Eq. 38
(less what the voltage limit leaves of the gravity compensation); a VOLTAGE
command reaches the steady speed of Eq. 11; a step program through
``load_program`` runs on board time; refused commands never reach the board
and the nodes keep running; the board's watchdog stops the motors when the
driver is killed; /clock, /diagnostics, clean exits, invalid parameters,
and the installed layout ``ros2 run`` needs.
"""

import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticArray  # noqa: I100 -- ROS messages after rclpy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from system_client import SENSOR_LISTEN_QOS, stamp_s, stop_process, SystemClient
from vibrobot_interfaces.msg import BoardStatus, MotorBlock, MotorCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram

from vibrobot_ros.analysis.critical_speeds import omega_tip
from vibrobot_ros.analysis.cycle import solve_cycle
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import steady_state_speed

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.dirname(os.path.dirname(sys.executable))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
RPM = 2.0 * math.pi / 60.0
PARAMS = load_params(CONFIG)
DISCOVERY_TIMEOUT = 40.0


class Client(SystemClient):
    """Publishes MotorCommand like `ros2 topic pub`; records joints, status, clock, diagnostics."""

    def __init__(self):
        super().__init__('sim_driver_test_client')
        self.pub = self.node.create_publisher(MotorCommand, 'motor_command', DEFAULT_QOS)
        self.load = self.node.create_client(LoadProgram, 'load_program')
        self.joints, self.status, self.clock, self.diagnostics = [], [], [], []
        self.node.create_subscription(JointState, 'joint_states', self.joints.append,
                                      SENSOR_LISTEN_QOS)
        self.node.create_subscription(BoardStatus, 'board/status', self.status.append, 100)
        self.node.create_subscription(Clock, '/clock', lambda m: self.clock.append(
            stamp_s(m.clock)), DEFAULT_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      self.diagnostics.append, DEFAULT_QOS)

    def send_command(self):
        mode, values = self.command
        self.pub.publish(MotorCommand(mode=mode, value=list(values)))

    def stop(self):
        """Stop commanding and send zeros; wait until the board is idle and the motors rest."""
        self.command = None
        self.pub.publish(MotorCommand(mode=MotorCommand.OMEGA, value=[0.0, 0.0, 0.0]))
        assert self.spin_until(lambda: self.status and self.status[-1].state in (
            BoardStatus.STATE_IDLE, BoardStatus.STATE_FAULT) and self.joints and not any(
            self.joints[-1].velocity), 20.0)

    def diag(self, suffix):
        """Return the newest /diagnostics status whose name ends with ``suffix`` (or None)."""
        for msg in reversed(self.diagnostics):
            for status in msg.status:
                if status.name.endswith(suffix):
                    return status
        return None


@pytest.fixture(scope='module')
def graph(ros_env, tmp_path_factory):
    """Start the simulator and the driver console scripts; yield (procs, client, logs)."""
    logs = tmp_path_factory.mktemp('sim_driver')
    procs = {}
    for name, extra in (('simulator', ['-p', 'publish_clock:=true']), ('driver', [])):
        exe = os.path.join(BIN, f'vibrobot-{name}')
        assert os.access(exe, os.X_OK), f'{exe} missing: run scripts/setup.sh'
        with open(logs / f'{name}.log', 'w') as log:
            procs[name] = subprocess.Popen([exe, '--ros-args', '--params-file', CONFIG, *extra],
                                           env=ros_env(), stdout=log, stderr=subprocess.STDOUT)
    client = Client()
    try:
        ok = client.spin_until(lambda: (client.pub.get_subscription_count() > 0
                                        and client.load.service_is_ready() and client.odom
                                        and client.status), DISCOVERY_TIMEOUT)
        assert ok, 'nodes not discovered: ' + ''.join(
            (logs / f'{n}.log').read_text() for n in procs)
        yield procs, client, logs
    finally:
        client.close()
        for proc in procs.values():
            stop_process(proc, timeout=10.0)


def test_omega_command_translates_at_the_step_of_eq38(graph):
    _, client, _ = graph
    client.stop()
    w = 10218.0 * RPM   # the paper's Sec. 7.2 translation, D = -w, F = +w
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    t0 = client.run_for(1.5)           # synchronous start and spin-up
    assert client.status[-1].state == BoardStatus.STATE_RUN
    speed = client.status[-1].speed
    assert speed[0] == pytest.approx(-w, rel=2e-3) and speed[2] == pytest.approx(w, rel=2e-3)
    start = len(client.joints)
    t1 = client.run_for(1.5)
    odom = {row[0]: row[1:] for row in client.window(t1, t1 + 1.5)}
    joints = [(stamp_s(j.header.stamp), j.position[2]) for j in client.joints[start:]
              if stamp_s(j.header.stamp) in odom]
    client.stop()
    # odom at 50 Hz samples the platform anywhere within a cycle, where it swings by
    # microns; compare two samples at the same phase of motor F, far apart
    pairs = [(abs(math.remainder(b[1] - a[1], 2.0 * math.pi)), a, b)
             for i, a in enumerate(joints) for b in joints[i + 1:] if b[0] - a[0] >= 1.0]
    _, (ta, tha), (tb, thb) = min(pairs)
    revolutions = (thb - tha) / (2.0 * math.pi)
    dx, dy = odom[tb][0] - odom[ta][0], odom[tb][1] - odom[ta][1]
    per_rev = dx / revolutions
    x_total = solve_cycle(PARAMS.platform, w, 'translation').total
    # the 1.5 V cell leaves the gravity compensation 68 % of its room at this speed: the
    # step is 2.4 % short of x_total (test_board_firmware: with the whole room, x_total)
    assert 0.95 * x_total <= per_rev <= 1.0 * x_total
    assert abs(dy) < 0.02 * dx
    assert t0 < t1


def test_voltage_command_reaches_the_eq11_steady_speed(graph):
    _, client, _ = graph
    client.stop()
    client.command = (MotorCommand.VOLTAGE, (1.2, 0.0, -1.2))
    client.run_for(0.6)      # 15 mechanical time constants (40 ms, Eq. 11)
    speed = client.status[-1].speed
    client.stop()
    expected = steady_state_speed(PARAMS.motor, 1.2)
    assert speed[0] == pytest.approx(expected, rel=0.01)
    assert speed[2] == pytest.approx(-expected, rel=0.01)
    assert speed[1] == 0.0


def test_a_program_runs_on_board_time(graph):
    _, client, _ = graph
    client.stop()
    w = 9800.0 * RPM
    program = StepProgram(program_id=77, blocks=[
        MotorBlock(block_id=1, omega=[-w, 0.0, w], revolutions=60, stop_phase=1.0),
        MotorBlock(block_id=2, omega=[0.0, w, -w], revolutions=30, stop_phase=0.0)])
    future = client.load.call_async(LoadProgram.Request(program=program))
    assert client.spin_until(future.done, 10.0) and future.result().accepted
    assert client.spin_until(lambda: any(m.program_id == 77 and
                                         m.event == BoardStatus.EVENT_PROGRAM_DONE
                                         for m in client.status), 60.0)
    mine = [m for m in client.status if m.program_id == 77 and m.event != 0]
    events = [m.event for m in mine]
    assert events[0] == BoardStatus.EVENT_ACCEPTED
    done = [m for m in mine if m.event == BoardStatus.EVENT_BLOCK_DONE]
    assert [m.block_id for m in done] == [1, 2]
    assert 60.0 <= done[0].revolutions <= 61.0 + 1.0 / (2 * math.pi)
    assert 30.0 <= done[1].revolutions <= 31.0
    stamps = [stamp_s(m.header.stamp) for m in mine]
    assert stamps == sorted(stamps)


@pytest.mark.parametrize('mode, values, words', [
    (MotorCommand.OMEGA, (-1.02 * omega_tip(PARAMS.platform), 0.0,
                          1.02 * omega_tip(PARAMS.platform)), 'translation speed limit'),
    (MotorCommand.OMEGA, (float('nan'), 0.0, 1000.0), 'must be finite'),
    (MotorCommand.VOLTAGE, (3.0, 0.0, -3.0), 'voltage limit'),
])
def test_refused_commands_never_reach_the_board(graph, mode, values, words):
    procs, client, _ = graph
    client.stop()
    n = len(client.status)
    for _ in range(3):
        client.pub.publish(MotorCommand(mode=mode, value=list(values)))
        client.run_for(0.2)
    assert not any(m.event == BoardStatus.EVENT_ACCEPTED for m in client.status[n:])
    assert all(m.state == BoardStatus.STATE_IDLE for m in client.status[n:])
    # the driver says why at once on /diagnostics (its log lines are throttled)
    assert client.spin_until(lambda: client.diag('motor board') is not None
                             and words in client.diag('motor board').message, 10.0)
    assert all(p.poll() is None for p in procs.values())


def test_clock_and_diagnostics_follow_simulation_time(graph):
    _, client, _ = graph
    assert client.spin_until(lambda: len(client.clock) > 20 and client.diag('simulation')
                             and client.diag('motor board'), 20.0)
    assert np.all(np.diff(client.clock) > 0.0)
    table = {kv.key: kv.value for kv in client.diag('simulation').values}
    assert 0.5 <= float(table['real_time_factor']) <= 1.5
    assert client.diag('motor board').message.startswith('board')


def test_killing_the_driver_lets_the_board_watchdog_stop_the_motors(graph):
    procs, client, _ = graph
    client.stop()
    w = 9500.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(1.0)
    assert client.status[-1].state == BoardStatus.STATE_RUN
    procs['driver'].send_signal(signal.SIGKILL)
    procs['driver'].wait()
    client.command = None
    assert client.spin_until(lambda: any(m.fault == BoardStatus.FAULT_WATCHDOG
                                         for m in client.status[-20:]), 10.0)
    assert client.spin_until(lambda: not any(client.joints[-1].velocity), 10.0)
    fault = [m for m in client.status if m.fault == BoardStatus.FAULT_WATCHDOG][0]
    assert 'watchdog' in fault.message


def test_sigint_exits_cleanly(graph):
    procs, _, logs = graph
    proc = procs['simulator']
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10.0) == 0
    log = (logs / 'simulator.log').read_text()
    assert 'Traceback' not in log and 'terminate called' not in log, log


@pytest.mark.parametrize('node, args, words', [
    ('simulator', ['-p', 'a:=0.5'], 'out of range'),
    ('simulator', ['-p', 'board.voltage_limit:=-1.0'], 'voltage_limit'),
    ('driver', ['-p', 'board.speed_margin:=2.0'], 'speed_margin'),
])
def test_invalid_parameters_at_start_exit_with_the_reason(ros_env, node, args, words):
    exe = os.path.join(BIN, f'vibrobot-{node}')
    result = subprocess.run([exe, '--ros-args', *args], env=ros_env(), capture_output=True,
                            text=True, timeout=60)
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert words in out and 'Traceback' not in out, out


def test_installed_layout_for_ros2_run(monkeypatch):
    share = os.path.join(VENV, 'share')
    assert os.path.isfile(os.path.join(share, 'ament_index', 'resource_index', 'packages',
                                       'vibrobot_ros'))
    assert os.path.isfile(os.path.join(share, 'vibrobot_ros', 'package.xml'))
    for name in ('simulator', 'driver', 'planner', 'vibrobot-simulator'):
        exe = os.path.join(VENV, 'lib', 'vibrobot_ros', name)
        assert os.path.isfile(exe) and os.access(exe, os.X_OK), exe
    from ament_index_python.packages import get_package_prefix
    paths = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(paths or [VENV]))
    prefix = get_package_prefix('vibrobot_ros')  # what `ros2 run` resolves
    assert os.access(os.path.join(prefix, 'lib', 'vibrobot_ros', 'simulator'), os.X_OK)
