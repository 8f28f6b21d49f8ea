#!/usr/bin/env python3
"""
Benchmark of the Foxglove view: what it costs the simulation, and what a viewer receives.

Runs the suite twice as separate processes (``vibrobot bringup --real-time-factor 0``, the
simulator publishing odom and joint_states at 500 Hz as in the demo), once with the
view node and a Foxglove protocol client subscribed to every channel, once without,
and prints for each: the simulator's achieved real-time factor (its /diagnostics) while
idle, the view node's CPU (percent of one core), the messages per second the client
receives per channel, and the final pose of the same follow_path goal (equal to the
last bit when the relay never makes the simulation wait).  The figures depend on the
host; on a loaded one they count the time other processes hold the CPU.

Usage: ``.venv/bin/python benchmarks/bench_view.py [--domain-id N] [--window S]``
"""

import argparse
import collections
import os
import signal
import socket
import subprocess
import sys
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, 'test')]
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _view_pid(bringup_pid):
    out = subprocess.run(['pgrep', '-P', str(bringup_pid), '-f', 'vibrobot_ros.nodes.view'],
                         capture_output=True, text=True).stdout.split()
    return int(out[0]) if out else None


def run(view, window, log_dir):
    """One bringup: idle real-time factor, view CPU and client rates, goal result."""
    from bench_nodes import cpu_seconds
    from diagnostic_msgs.msg import DiagnosticArray
    from foxglove_client import FoxgloveClient
    from test_system_view import GoalClient
    port = _free_port()
    cmd = [VIBROBOT, 'bringup', '--real-time-factor', '0', '--log-dir', log_dir]
    if view:
        cmd += ['--view', '--view-port', str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    client = GoalClient()
    rtf = []
    client.node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: rtf.extend(
            float(kv.value) for s in m.status if s.name.startswith('simulator')
            for kv in s.values if kv.key == 'real_time_factor'), 10)
    counts, stop, fox = collections.Counter(), threading.Event(), None
    try:
        assert client.spin_until(lambda: client.odom and client.action.server_is_ready(), 120)
        # set the rate of odom and joint_states as the demo does
        from rclpy.parameter import Parameter
        from rcl_interfaces.srv import SetParameters
        cli = client.node.create_client(SetParameters, '/simulator/set_parameters')
        cli.wait_for_service(timeout_sec=10)
        fut = cli.call_async(SetParameters.Request(parameters=[
            Parameter('publish_rate_hz', value=500.0).to_parameter_msg(),
            Parameter('leg_forces_rate_hz', value=100.0).to_parameter_msg()]))
        client.spin_until(fut.done, 10)
        if view:
            fox = FoxgloveClient(port, timeout=60)
            fox.wait_channels(['/view/scene', '/view/pose', '/odom'], timeout=60)
            time.sleep(1.0)
            fox.subscribe(sorted(fox.channels))

            def watch():
                from websockets.exceptions import ConnectionClosed
                while not stop.is_set():
                    try:
                        item = fox.receive(0.1)
                    except ConnectionClosed:
                        return
                    if item:
                        counts[item[0]] += 1
            threading.Thread(target=watch, daemon=True).start()
        client.spin_until(lambda: False, 2.0)
        rtf.clear()
        counts.clear()
        pid = _view_pid(proc.pid) if view else None
        cpu0 = cpu_seconds(pid) if pid else 0.0
        t0 = time.monotonic()
        client.spin_until(lambda: False, window)
        wall = time.monotonic() - t0
        cpu = 100.0 * (cpu_seconds(pid) - cpu0) / wall if pid else None
        rates = {t: n / wall for t, n in sorted(counts.items())}
        idle_rtf = sum(rtf) / len(rtf) if rtf else float('nan')
        result = client.run_goal()
    finally:
        stop.set()
        if fox is not None:
            fox.close()
        client.close()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    return idle_rtf, cpu, rates, (result.x, result.y, result.psi), result.success


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--domain-id', type=int, default=198)
    parser.add_argument('--window', type=float, default=5.0, help='measuring window [s]')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        runs = {view: run(view, args.window, os.path.join(tmp, str(view)))
                for view in (True, False)}
    for view, (rtf, cpu, rates, pose, ok) in runs.items():
        print(f'{"with" if view else "without"} --view: simulator real-time factor idle '
              f'{rtf:.2f}' + (f', view node {cpu:.0f} % of one core' if cpu is not None
                              else ''))
        for topic, rate in rates.items():
            print(f'    {topic:<22} {rate:6.1f} messages/s at the client')
        print(f'    goal: success {ok}, final pose x {pose[0]!r} m, y {pose[1]!r} m, '
              f'psi {pose[2]!r} rad')
    same = runs[True][3] == runs[False][3]
    print(f'final poses {"identical" if same else "DIFFERENT"} with and without the view')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
