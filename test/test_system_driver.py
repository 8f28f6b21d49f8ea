"""
System test: the ``vibrobot-driver`` console script started as a user would start it.

The process runs with this module's ROS_DOMAIN_ID and localhost discovery
(``ros_env``); the test talks to it over DDS from its own rclpy context and
waits on discovery (publisher / subscription counts), never on fixed sleeps.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from vibrobot_interfaces.msg import MotorCommand  # noqa: I100 -- ROS messages after rclpy

from vibrobot_ros.nodes.common import DEFAULT_QOS

DRIVER = os.path.join(os.path.dirname(sys.executable), 'vibrobot-driver')
TIMEOUT = 20.0  # s: process start-up (imports, numba cache) and discovery


def stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.fixture
def start_driver(ros_env):
    """Start vibrobot-driver with ``-p`` parameters; the processes are killed at teardown."""
    procs = []

    def start(*params):
        assert os.access(DRIVER, os.X_OK), f'{DRIVER} missing: run scripts/setup.sh'
        args = [DRIVER, '--ros-args']
        for p in params:
            args += ['-p', p]
        proc = subprocess.Popen(args, env=ros_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        return proc
    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=10)


@pytest.fixture
def peer(ros_domain_id):
    """Make a node in its own context that publishes /motor_command and records the output."""
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node('driver_system_test', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = []
    node.received = received
    node.command_pub = node.create_publisher(MotorCommand, '/motor_command', DEFAULT_QOS)
    node.output_sub = node.create_subscription(
        MotorCommand, '/motors/voltage_command',
        lambda msg: received.append((time.monotonic(), msg)), DEFAULT_QOS)

    def spin_until(predicate, timeout=TIMEOUT, every=None):
        deadline = time.monotonic() + timeout
        next_call = 0.0
        while time.monotonic() < deadline:
            if every is not None and time.monotonic() >= next_call:
                every()
                next_call = time.monotonic() + 0.05
            if predicate():
                return True
            executor.spin_once(timeout_sec=0.01)
        return predicate()
    node.spin_until = spin_until
    yield node
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_driver_process_rate_voltage_command_and_signal(start_driver, peer, signum):
    proc = start_driver('control_rate_hz:=500.0', 'command_timeout_s:=2.0')
    assert peer.spin_until(lambda: (proc.poll() is not None or (
        peer.output_sub.get_publisher_count() > 0
        and peer.command_pub.get_subscription_count() > 0 and len(peer.received) > 10))), \
        'driver not discovered'
    assert proc.poll() is None, proc.communicate()[0]

    # publishes at the control rate, idle: 0 V.  The stamps lie on the timer's 2 ms
    # grid (median period); the count in a 1 s window (best of 3) shows that few
    # ticks are lost.  The bound allows for a loaded 2-core machine, where a 500 Hz
    # Python loop competes with other processes.
    rates, periods = [], []
    for _ in range(3):
        start = len(peer.received)
        t0 = time.monotonic()
        peer.spin_until(lambda: time.monotonic() - t0 > 1.0)
        window = [msg for _, msg in peer.received[start:]]
        stamps = np.array([stamp(m) for m in window])
        rates.append((len(window) - 1) / (stamps[-1] - stamps[0]))
        periods.append(np.median(np.diff(stamps)))
        assert all(m.mode == MotorCommand.VOLTAGE for m in window)
        assert np.all(np.array([m.value for m in window]) == 0.0)
        if 475.0 < rates[-1] < 525.0:
            break
    assert 375.0 < max(rates) < 525.0, f'rates {rates} Hz'
    assert min(periods) == pytest.approx(0.002, rel=0.05), periods

    # obeys a VOLTAGE command (ramped at the default 20 V/s)
    target = [-1.0, 0.0, 1.0]

    def send():
        peer.command_pub.publish(MotorCommand(mode=MotorCommand.VOLTAGE, value=target))
    assert peer.spin_until(lambda: np.allclose(peer.received[-1][1].value, target, atol=1e-12,
                                               rtol=0.0), every=send, timeout=5.0)

    # SIGINT / SIGTERM: exits 0 within 5 s, after a last 0 V command
    t_sig = time.monotonic()
    proc.send_signal(signum)
    try:
        out, _ = proc.communicate(timeout=5.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f'driver did not exit within 5 s of {signum.name}')
    assert time.monotonic() - t_sig < 5.0
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out
    assert 'driving motors at 500 Hz' in out
    # drain what the peer has not taken yet; the driver's last message is 0 V
    quiet = {'count': -1, 'since': time.monotonic()}

    def drained():
        if len(peer.received) != quiet['count']:
            quiet['count'], quiet['since'] = len(peer.received), time.monotonic()
        return time.monotonic() - quiet['since'] > 0.3
    assert peer.spin_until(drained, timeout=5.0)
    np.testing.assert_array_equal(peer.received[-1][1].value, 0.0)


def test_driver_process_refuses_invalid_parameters(start_driver):
    proc = start_driver('voltage_limit:=9.0')
    out, _ = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 2, out
    assert 'voltage_limit' in out and 'Traceback' not in out, out
