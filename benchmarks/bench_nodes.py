#!/usr/bin/env python3
"""
Benchmark of the node suite: CPU of simulator + driver + planner, and the real-time factor.

Starts the three nodes as separate processes (as ``vibrobot bringup`` does) on
their own ROS domain, and prints:

* the CPU each process uses (user + system time from /proc, as a percentage
  of one core) at ``real_time_factor`` 1, idle (nothing commanded) and while
  a ``follow_path`` goal moves the platform;
* the ``real_time_factor`` the simulator reaches at 0 (as fast as possible)
  with its default publish rates, idle and moving (from its /diagnostics).

Targets (the motor-board issue): <= 15 % of one core idle and <= 60 % moving
for the three together; >= 10 at real_time_factor 0.  The figures depend on
the host; on a loaded one they count the time other processes hold the CPU.

Usage: ``.venv/bin/python benchmarks/bench_nodes.py [--domain-id N] [--window S]``
"""

import argparse
import math
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def cpu_seconds(pid):
    """User + system CPU time of a process [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def cpu_percent(procs, seconds, spin):
    """Percent of one core each process used over ``seconds`` (spinning ``spin`` meanwhile)."""
    before = {name: cpu_seconds(p.pid) for name, p in procs.items()}
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        spin(0.05)
    wall = time.monotonic() - t0
    return {name: 100.0 * (cpu_seconds(p.pid) - before[name]) / wall
            for name, p in procs.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--domain-id', type=int, default=199)
    parser.add_argument('--window', type=float, default=5.0, help='measuring window [s]')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)

    import rclpy
    from rclpy.action import ActionClient
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from diagnostic_msgs.msg import DiagnosticArray
    from vibrobot_interfaces.action import FollowPath
    from vibrobot_interfaces.msg import BoardStatus, PathSegment
    from vibrobot_ros.cli.processes import node_environment, ProcessGroup

    logs = tempfile.mkdtemp(prefix='bench_nodes_')
    group = ProcessGroup(logs, node_environment(args.domain_id))
    config = os.path.join(ROOT, 'config', 'platform.yaml')
    procs = {name: group.start_node(name, ['--params-file', config])
             for name in ('simulator', 'driver', 'planner')}
    rclpy.init()
    node = Node('bench_nodes')
    rtf = []

    def on_diag(msg):
        for status in msg.status:
            if status.name.endswith('simulation'):
                values = {kv.key: kv.value for kv in status.values}
                rtf.append(float(values.get('real_time_factor', 'nan')))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    stamps = []   # (wall, board time) of board/status while a goal runs

    def on_status(msg):
        stamps.append((time.monotonic(), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))

    node.create_subscription(BoardStatus, 'board/status', on_status, 100)
    client = ActionClient(node, FollowPath, 'follow_path')

    def spin(t):
        rclpy.spin_once(node, timeout_sec=t)

    def goal(distance):
        g = FollowPath.Goal(segments=[PathSegment(kind=PathSegment.TRANSLATE,
                                                  distance=distance)])
        future = client.send_goal_async(g)
        while not future.done():
            spin(0.05)
        return future.result().get_result_async()

    def set_rtf(value):
        from rcl_interfaces.srv import SetParameters
        cli = node.create_client(SetParameters, '/simulator/set_parameters')
        cli.wait_for_service(timeout_sec=10.0)
        req = SetParameters.Request(
            parameters=[Parameter('real_time_factor', value=value).to_parameter_msg()])
        fut = cli.call_async(req)
        while not fut.done():
            spin(0.05)

    try:
        if not client.wait_for_server(timeout_sec=60.0):
            raise RuntimeError(f'the planner did not come up (logs in {logs})')
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            spin(0.1)
        idle = cpu_percent(procs, args.window, spin)
        result = goal(1000e-6)      # ~10 s of platform time at real time
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            spin(0.05)
        moving = cpu_percent(procs, args.window, spin)
        while not result.done():
            spin(0.1)
        print('CPU, % of one core, real_time_factor 1:')
        for label, figures in (('idle', idle), ('moving', moving)):
            total = sum(figures.values())
            parts = ', '.join(f'{n} {v:.1f}' for n, v in figures.items())
            print(f'  {label:7s} {total:6.1f} %  ({parts})')
        set_rtf(0.0)
        rtf.clear()
        t_end = time.monotonic() + 3.5
        while time.monotonic() < t_end:
            spin(0.05)
        idle_rtf = [v for v in rtf[1:] if math.isfinite(v)]
        stamps.clear()
        result = goal(3000e-6)
        while not result.done():
            spin(0.05)
        # the program's own span: from its first report to its last
        (w0, s0), (w1, s1) = stamps[0], stamps[-1]
        moving_rtf = [(s1 - s0) / (w1 - w0)]
        print('real_time_factor reached at 0 (as fast as possible), default publish rates:')
        print(f'  idle    {min(idle_rtf, default=math.nan):.1f} - '
              f'{max(idle_rtf, default=math.nan):.1f}  (at rest the ticks are paced at '
              'idle_real_time_factor, default 1)')
        print(f'  moving  {moving_rtf[0]:.1f}  (a 3 mm translation, {s1 - s0:.1f} s of '
              f'board time in {w1 - w0:.1f} s)')
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        group.stop()


if __name__ == '__main__':
    main()
