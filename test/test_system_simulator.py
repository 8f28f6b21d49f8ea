"""
System test: the ``vibrobot-simulator`` console script run as a user runs it.

The node runs as its own process (the venv's console script, real-time
pacing, ideal-speed input, /clock on, config/platform.yaml as a ROS 2
parameter file) on this module's ROS_DOMAIN_ID; a test-side node talks to it
over DDS on localhost.  Checks: the closed orbit at 9,400 rpm (no net
motion), locomotion at 10,218 rpm at the analytic rate x_total per revolution,
the achieved real-time factor reported on /diagnostics, a clean exit on
SIGINT, and the installed layout ``ros2 run`` needs.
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
from system_client import stamp_s, stop_process, SystemClient
from vibrobot_interfaces.msg import MotorCommand

from vibrobot_ros.analysis import x_total
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.params import load_params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.dirname(os.path.dirname(sys.executable))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
RPM = 2.0 * math.pi / 60.0
PARAMS = load_params(CONFIG)
DISCOVERY_TIMEOUT = 20.0   # s: process start-up (imports, numba cache) plus discovery


class Client(SystemClient):
    """Publishes OMEGA commands to the simulator; also records /clock and /diagnostics."""

    def __init__(self):
        super().__init__('system_test_client')
        self.pub = self.node.create_publisher(MotorCommand, '/motors/voltage_command',
                                              DEFAULT_QOS)
        self.clock, self.diagnostics = [], []
        self.node.create_subscription(Clock, '/clock', self._clock, DEFAULT_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                      self.diagnostics.append, DEFAULT_QOS)

    def _clock(self, msg):
        self.clock.append(stamp_s(msg.clock))

    def send_command(self):
        msg = MotorCommand(mode=MotorCommand.OMEGA)
        msg.value = list(self.command)
        self.pub.publish(msg)


@pytest.fixture(scope='module')
def simulator(ros_env, tmp_path_factory):
    """Start ``vibrobot-simulator`` as a process; yield (process, client, log path)."""
    exe = os.path.join(BIN, 'vibrobot-simulator')
    assert os.access(exe, os.X_OK), f'{exe} missing: run scripts/setup.sh'
    log_path = tmp_path_factory.mktemp('simulator') / 'simulator.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            [exe, '--ros-args', '-p', 'motor_input:=omega', '-p', 'real_time_factor:=1.0',
             '-p', 'publish_clock:=true', '--params-file', CONFIG],
            env=ros_env(), stdout=log, stderr=subprocess.STDOUT)
    client = Client()
    try:
        ok = client.spin_until(
            lambda: (client.pub.get_subscription_count() > 0
                     and client.node.count_publishers('/odom') > 0 and client.odom),
            timeout=DISCOVERY_TIMEOUT)
        assert ok, f'simulator not discovered; log:\n{log_path.read_text()}'
        yield proc, client, log_path
    finally:
        client.close()
        stop_process(proc, timeout=5.0)


def test_clock_follows_simulation_time(simulator):
    proc, client, _ = simulator
    client.run_for(0.2)
    assert client.clock, 'no /clock'
    assert all(b >= a for a, b in zip(client.clock, client.clock[1:]))
    assert abs(client.clock[-1] - client.sim_time()) < 0.05


def test_closed_orbit_at_9400_rpm(simulator):
    proc, client, _ = simulator
    w = 9400.0 * RPM
    client.command = (-w, 0.0, w)
    t0 = client.run_for(0.1) + 0.1  # settle
    client.run_for(1.0)
    run = client.window(t0, t0 + 1.0)
    assert len(run) > 500, 'odom samples missing'
    x = run[:, 1]
    # sliding back and forth by ~0.9 um, no net motion: the mean position stays put
    assert 0.3e-6 < np.ptp(x) < 3e-6
    first, last = x[run[:, 0] < t0 + 0.5], x[run[:, 0] >= t0 + 0.5]
    assert abs(np.mean(last)) < 1e-6
    assert abs(np.mean(last) - np.mean(first)) < 0.05e-6
    slope = np.polyfit(run[:, 0] - t0, x, 1)[0]
    assert abs(slope) < 0.05e-6  # m/s: < 5 % of one excursion per second
    assert np.max(np.abs(run[:, 2])) < 1e-9


def test_locomotion_at_10218_rpm(simulator):
    proc, client, _ = simulator
    w = 10218.0 * RPM
    client.command = (-w, 0.0, w)
    t0 = client.run_for(0.1) + 0.1
    client.run_for(1.0)
    run = client.window(t0, t0 + 1.0)
    assert len(run) > 500 and run[-1, 0] - run[0, 0] > 0.95
    span = run[-1, 0] - run[0, 0]
    rate = x_total(PARAMS.platform, w) * w / (2.0 * math.pi)  # m/s: step x revolutions/s
    assert run[-1, 1] - run[0, 1] == pytest.approx(rate * span, rel=0.05)
    assert np.polyfit(run[:, 0], run[:, 1], 1)[0] == pytest.approx(rate, rel=0.05)
    assert abs(run[-1, 2] - run[0, 2]) < 1e-3 * rate * span


def test_real_time_factor_reported(simulator):
    proc, client, _ = simulator
    assert client.spin_until(lambda: len(client.diagnostics) >= 3, timeout=5.0)
    values = []
    for msg in client.diagnostics[1:]:  # the first report includes start-up
        (status,) = msg.status
        table = {kv.key: kv.value for kv in status.values}
        values.append(float(table['real_time_factor']))
    assert min(values) >= 0.9, values
    assert max(values) <= 1.1, values


def test_sigint_exits_cleanly(simulator):
    proc, client, log_path = simulator
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=5.0)
    log = log_path.read_text()
    assert rc == 0, f'exit code {rc}; log:\n{log}'
    assert 'terminate called' not in log and 'Traceback' not in log, log
    assert 'real-time factor' in log


def test_invalid_parameter_at_start_exits_with_reason(ros_env):
    exe = os.path.join(BIN, 'vibrobot-simulator')
    result = subprocess.run([exe, '--ros-args', '-p', 'a:=0.5'], env=ros_env(),
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    out = result.stdout + result.stderr
    assert 'invalid parameters' in out and 'out of range' in out and ' a ' in out, out


def test_installed_layout_for_ros2_run(monkeypatch):
    share = os.path.join(VENV, 'share')
    assert os.path.isfile(os.path.join(share, 'ament_index', 'resource_index', 'packages',
                                       'vibrobot_ros'))
    assert os.path.isfile(os.path.join(share, 'vibrobot_ros', 'package.xml'))
    for name in ('simulator', 'vibrobot-simulator'):
        exe = os.path.join(VENV, 'lib', 'vibrobot_ros', name)
        assert os.path.isfile(exe) and os.access(exe, os.X_OK), exe
        with open(exe) as f:
            assert 'vibrobot_ros.nodes.simulator' in f.read()
    from ament_index_python.packages import get_package_prefix
    # `ros2 run` searches the ament prefixes (scripts/env.sh puts the venv there)
    paths = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(paths or [VENV]))
    prefix = get_package_prefix('vibrobot_ros')  # what `ros2 run` resolves
    assert os.access(os.path.join(prefix, 'lib', 'vibrobot_ros', 'simulator'), os.X_OK)
