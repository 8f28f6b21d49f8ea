"""
System test: ``vibrobot-simulator`` and ``vibrobot-driver`` as two processes, as a user runs them.

The simulator takes voltages only (its default ``motor_input``), exactly the
form the driver would send to the real motors: the voltages and their
angle-locked terms, which the motor board (here the simulator) applies as
V + sin_term sin(theta).  A test-side node sends /motor_command and reads
/odom and /joint_states, all over DDS on localhost on this module's
ROS_DOMAIN_ID.  Checks (issue 3): an OMEGA command of D = -10,218 rpm,
F = +10,218 rpm through the driver moves /odom along +x at the step rate the
analytic x_total predicts (Eq. 39, +-5 % over 1 s of simulated time after
settling), and at the rate the physics core predicts for the voltages and
terms the driver sends.  The driver's gravity compensation makes that hold:
without it the eccentric mass's gravity torque ripples the speed by ~0.5 %
within each revolution (Eq. 11) and the net step, a small difference of large
forward and reverse excursions, comes out 5-8 % short; at 10,218 rpm the 1.5 V
limit leaves room for 68 % of the term, which leaves ~2.4 %.  9,400 rpm
(closed orbit) gives no net motion; a VOLTAGE command reaches the steady speed
of Eq. 11; NaN and out-of-range commands are rejected while both nodes keep
running; the driver's watchdog stops the motors; killing the driver stops
them too (the simulator's own watchdog).
"""

import math
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from sensor_msgs.msg import JointState  # noqa: I100 -- ROS messages after rclpy
from system_client import stamp_s, stop_process, SystemClient
from vibrobot_interfaces.msg import MotorCommand

from vibrobot_ros.analysis import x_total
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, steady_state_speed
from vibrobot_ros.physics.simulation import PlatformSimulator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
RPM = 2.0 * math.pi / 60.0
PARAMS = load_params(CONFIG)
DISCOVERY_TIMEOUT = 25.0
PARAMS_LIMIT = 1.5   # the driver's default voltage_limit [V] (Sec. 10: a 1.5 V cell)


class Client(SystemClient):
    """Publishes /motor_command; also records /joint_states and the driver's voltages."""

    def __init__(self):
        super().__init__('sim_driver_test_client')
        self.pub = self.node.create_publisher(MotorCommand, '/motor_command', DEFAULT_QOS)
        self.joints, self.volts = [], []
        self.node.create_subscription(JointState, '/joint_states', self._joints, DEFAULT_QOS)
        self.node.create_subscription(
            MotorCommand, '/motors/voltage_command',
            lambda m: self.volts.append((*m.value, *m.sin_term, *m.cos_term)), DEFAULT_QOS)
        # command: (mode, values), re-sent every COMMAND_PERIOD

    def _joints(self, msg):
        self.joints.append((stamp_s(msg.header.stamp), *msg.position, *msg.velocity))

    def send(self, mode, values):
        msg = MotorCommand(mode=mode)
        msg.value = [float(v) for v in values]
        self.pub.publish(msg)

    def send_command(self):
        self.send(*self.command)

    def mean_speeds(self, t0, t1):
        """Revolution-averaged motor speeds from the unwrapped angles between t0 and t1."""
        rows = np.array([r for r in self.joints if t0 <= r[0] <= t1])
        assert len(rows) > 10, 'no joint states in the window'
        return (rows[-1, 1:4] - rows[0, 1:4]) / (rows[-1, 0] - rows[0, 0])


def _start(name, args, env, log_dir):
    exe = os.path.join(BIN, name)
    assert os.access(exe, os.X_OK), f'{exe} missing: run scripts/setup.sh'
    log = open(log_dir / f'{name}.log', 'w')
    return subprocess.Popen([exe, '--ros-args', *args], env=env, stdout=log,
                            stderr=subprocess.STDOUT), log


@pytest.fixture(scope='module')
def graph(ros_env, tmp_path_factory):
    """Start the simulator and the driver as processes; yield (simulator, driver, client)."""
    logs = tmp_path_factory.mktemp('sim_driver')
    sim, sim_log = _start('vibrobot-simulator', ['-p', 'real_time_factor:=1.0',
                                                 '--params-file', CONFIG], ros_env(), logs)
    drv, drv_log = _start('vibrobot-driver', ['--params-file', CONFIG], ros_env(), logs)
    client = Client()
    try:
        ok = client.spin_until(
            lambda: client.pub.get_subscription_count() > 0 and len(client.odom) > 10
            and len(client.joints) > 10, DISCOVERY_TIMEOUT)
        assert ok, f'no discovery: logs in {logs}'
        yield sim, drv, client
    finally:
        client.close()
        rc_drv = stop_process(drv)
        rc_sim = stop_process(sim)
        sim_log.close()
        drv_log.close()
        assert rc_sim == 0, (logs / 'vibrobot-simulator.log').read_text()[-3000:]
        assert rc_drv in (0, -signal.SIGKILL), (logs / 'vibrobot-driver.log').read_text()[-3000:]


def _reset_motion(client):
    """Stop the motors (0 V) and let them come to rest."""
    client.command = (MotorCommand.VOLTAGE, (0.0, 0.0, 0.0))
    client.run_for(0.4)


def test_omega_command_moves_at_the_analytic_step_rate(graph):
    _sim, _drv, client = graph
    w = 10218.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(0.6)                      # the driver settles in ~0.15 s
    n_volts = len(client.volts)
    t0 = client.run_for(1.0)
    rows = np.array([r for r in client.odom if r[0] >= t0])
    dt = rows[-1, 0] - rows[0, 0]
    rate = (rows[-1, 1] - rows[0, 1]) / dt
    # the criterion: the step rate of the analytic x_total (Eq. 39)
    ideal = x_total(PARAMS.platform, w) * w / (2 * math.pi)
    assert rate == pytest.approx(ideal, rel=0.05), (rate, ideal)
    # the core, run here with the mean voltages and angle terms the driver sent
    sent = np.mean(np.array(client.volts[n_volts:]), axis=0)
    volts, sin_term, cos_term = sent[0:3], sent[3:6], sent[6:9]
    room = PARAMS_LIMIT - np.abs(volts[[0, 2]])
    np.testing.assert_allclose(sin_term[[0, 2]], np.minimum(
        gravity_compensation_voltage(PARAMS), room), rtol=1e-3)
    assert sin_term[1] == 0.0 and not np.any(cos_term)
    core = PlatformSimulator(PARAMS)
    core.set_voltages(volts, sin_term, cos_term)
    core.advance_to(0.6)
    x0 = core.pose[0]
    core.advance_to(1.6)
    expected = core.pose[0] - x0
    assert rate == pytest.approx(expected, rel=0.05), (rate, expected, sent)
    assert abs(rows[-1, 2] - rows[0, 2]) < 0.02 * abs(rows[-1, 1] - rows[0, 1])
    speeds = client.mean_speeds(t0, rows[-1, 0])
    assert speeds[0] == pytest.approx(-w, rel=0.01)
    assert speeds[2] == pytest.approx(w, rel=0.01)
    _reset_motion(client)


def test_closed_orbit_gives_no_net_motion(graph):
    _sim, _drv, client = graph
    w = 9400.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(0.6)
    t0 = client.run_for(1.0)
    rows = np.array([r for r in client.odom if r[0] >= t0])
    x = rows[:, 1]
    assert np.ptp(x) > 0.3e-6                 # it slides back and forth by ~0.9 um ...
    # ... with no net motion: a locomotion step would move ~170 * 0.58 um = 100 um in
    # that second
    assert abs(x[-1] - x[0]) < 5e-6
    _reset_motion(client)


def test_voltage_command_reaches_the_eq11_steady_speed(graph):
    _sim, _drv, client = graph
    V = 1.0
    client.command = (MotorCommand.VOLTAGE, (V, 0.0, -V))
    client.run_for(0.5)                       # ramp (20 V/s) plus ~5 time constants
    t0 = client.run_for(0.5)
    speeds = client.mean_speeds(t0, client.sim_time())
    expected = steady_state_speed(PARAMS.motor, V)
    assert speeds[0] == pytest.approx(expected, rel=0.01)
    assert speeds[2] == pytest.approx(-expected, rel=0.01)
    assert speeds[1] == 0.0
    _reset_motion(client)


def test_bad_commands_are_rejected_and_the_nodes_keep_running(graph):
    sim, drv, client = graph
    w = 10218.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(0.5)
    before = client.mean_speeds(client.sim_time() - 0.1, client.sim_time())
    # a burst of bad commands in between the good ones
    for bad in ((math.nan, 0.0, w), (math.inf, 0.0, 0.0), (-1e9, 0.0, 1e9)):
        client.send(MotorCommand.OMEGA, bad)
    bad_mode = MotorCommand(mode=7)
    bad_mode.value = [0.0, 0.0, 0.0]
    client.pub.publish(bad_mode)
    client.run_for(0.3)
    assert sim.poll() is None and drv.poll() is None
    after = client.mean_speeds(client.sim_time() - 0.1, client.sim_time())
    # NaN/inf/bad mode rejected; the absurd 1e9 rad/s is clamped below tipping and
    # replaced at once by the next good command: the speeds stay on target
    np.testing.assert_allclose(after, before, rtol=0.02, atol=1.0)
    _reset_motion(client)


def test_driver_watchdog_stops_the_motors(graph):
    _sim, _drv, client = graph
    w = 10218.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(0.5)
    client.command = None                     # stop sending: the 0.5 s watchdog trips
    client.run_for(1.0)
    speeds = client.mean_speeds(client.sim_time() - 0.1, client.sim_time())
    np.testing.assert_array_equal(speeds, 0.0)


def test_killing_the_driver_stops_the_motors(graph):
    sim, drv, client = graph
    w = 10218.0 * RPM
    client.command = (MotorCommand.OMEGA, (-w, 0.0, w))
    client.run_for(0.5)
    assert abs(client.mean_speeds(client.sim_time() - 0.1, client.sim_time())[0]) > 0.9 * w
    drv.kill()                                # no 0 V on the way out: a crash
    drv.wait(timeout=10)
    client.run_for(1.0)                       # the simulator's watchdog: 0.5 s
    speeds = client.mean_speeds(client.sim_time() - 0.1, client.sim_time())
    np.testing.assert_array_equal(speeds, 0.0)
    assert sim.poll() is None
