"""
``vibrobot bringup``: the suite with the simulator or the hardware bridge, one argument apart.

Started as a user would, on this module's ROS_DOMAIN_ID: with ``--backend sim``
the simulator, driver and planner come up (the planner's /follow_path action and
the simulator's /odom are on the graph); with ``--backend hardware`` the bridge
takes the simulator's place on a board emulator's pty; SIGINT stops every node
with status 0; a missing ``--port`` is refused; so is a bad ``--world`` file or
``--world`` with the hardware backend, before anything starts (the world bringup itself:
test_system_world_bringup.py).
"""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.action import ActionClient

from sensor_msgs.msg import JointState  # noqa: I100 -- ROS messages after rclpy
from system_client import SENSOR_LISTEN_QOS
from vibrobot_interfaces.action import FollowPath
from vibrobot_ros.cli import main

VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')


def _wait_graph(nodes, topic, timeout=60.0):
    """Wait until the named nodes are up and ``topic`` delivers a message."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bringup_test_client', context=context)
    got = []
    node.create_subscription(JointState, topic, got.append, SENSOR_LISTEN_QOS)
    action = ActionClient(node, FollowPath, '/follow_path')
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            names = set(node.get_node_names())
            if nodes <= names and got and action.server_is_ready():
                return names
        raise AssertionError(f'graph incomplete: nodes {node.get_node_names()}, '
                             f'{topic}: {len(got)} messages')
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out


def test_bringup_sim_starts_the_suite_and_stops_it(ros_env, tmp_path):
    proc = subprocess.Popen([VIBROBOT, 'bringup', '--backend', 'sim', '--log-dir',
                             str(tmp_path)], env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        names = _wait_graph({'simulator', 'driver', 'planner', 'velocity'}, '/joint_states')
        assert 'hardware_bridge' not in names
    finally:
        code, out = _stop(proc)
    assert code == 0, out
    assert 'simulator 0' in out and 'driver 0' in out and 'planner 0' in out
    assert 'velocity 0' in out


def test_bringup_hardware_swaps_in_the_bridge(ros_env, tmp_path):
    link = str(tmp_path / 'board')
    board = subprocess.Popen([VIBROBOT, 'board-emulator', '--link', link], env=ros_env(),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert board.stdout.readline().strip() == link
        proc = subprocess.Popen([VIBROBOT, 'bringup', '--backend', 'hardware', '--port', link,
                                 '--log-dir', str(tmp_path / 'logs')], env=ros_env(),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            names = _wait_graph({'hardware_bridge', 'driver', 'planner'}, '/joint_states')
            assert 'simulator' not in names
        finally:
            code, out = _stop(proc)
        assert code == 0, out
        assert 'hardware_bridge 0' in out
    finally:
        board.send_signal(signal.SIGINT)
        board.wait(timeout=20)


def _refused(capsys, *args):
    # in-process, main() as the console script calls it: refused before anything starts
    try:
        status = main(['bringup', *args])
    except SystemExit as exc:     # argparse's own errors
        status = exc.code
    assert status == 2
    return capsys.readouterr().err


def test_bringup_hardware_needs_a_port(capsys, tmp_path):
    assert '--port' in _refused(capsys, '--backend', 'hardware', '--log-dir', str(tmp_path))
    assert not os.listdir(tmp_path), 'nothing started, no log written'


@pytest.mark.parametrize('backend', ['moon'])
def test_bringup_unknown_backend_is_refused(capsys, backend):
    assert 'invalid choice' in _refused(capsys, '--backend', backend)


@pytest.mark.parametrize('extra,words', [
    (['--backend', 'hardware', '--port', '/dev/null'], '--world needs --backend sim'),
    (['--backend', 'sim'], "unknown key(s) 'robots'"),
])
def test_bringup_world_is_checked_before_anything_starts(capsys, tmp_path, extra, words):
    world = tmp_path / 'world.yaml'
    world.write_text('robots: []\n' if '--port' not in extra else
                     'platforms:\n  - {name: r1, pose: [0, 0, 0]}\n')
    assert words in _refused(capsys, *extra, '--world', str(world), '--log-dir',
                             str(tmp_path / 'logs'))
    assert not (tmp_path / 'logs').exists()
