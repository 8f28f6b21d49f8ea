#!/usr/bin/env python3
"""
Benchmark of several platforms on one clock: the real-time factor of the world core.

Runs :class:`vibrobot_ros.world.World` (no ROS: the physics and the boards of every
platform, tick by tick, with the contact and workspace checks) for 1, 3 and 10 platforms,
each running a D/F translation at 10,218 rpm (Sec. 7.2) in a row 8 cm apart, and prints
the real-time factor reached on one core (simulation seconds per CPU second of this
process) and the share of it spent in the world's checks.

``--node``: the same through the simulator node (``-p world:=...``, its own process, its
own ROS domain ``--domain-id``): each platform's board gets the translation program over
DDS on ``/<name>/board/program``; printed are the real-time factor the node reaches at
``real_time_factor`` 0 (from its /diagnostics, publishing every platform's topics at the
default rates), the real-time factor it holds at ``real_time_factor`` 1 (the median of
its /diagnostics; 1.00 = real time held) and the CPU the process uses then (% of one
core).  On a loaded host the figures count the CPU other processes hold.

Usage: ``.venv/bin/python benchmarks/bench_world.py [--seconds S] [--node [--domain-id N]]``
"""

import argparse
import math
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from vibrobot_ros.board import Block, BoardConfig, Program  # noqa: E402
from vibrobot_ros.physics import simulation  # noqa: E402
from vibrobot_ros.world import World, world_from_mapping  # noqa: E402

W = 10218.0 * 2.0 * math.pi / 60.0   # rad/s, the paper's locomotion example (Sec. 7.2)


def world_of(n):
    entries = [{'name': f'r{i + 1}', 'pose': [0.08 * i, 0.0, 0.0]} for i in range(n)]
    world = World(world_from_mapping({'platforms': entries,
                                      'workspace': {'x': [-0.1, 0.08 * n], 'y': [-0.1, 0.1]}}),
                  BoardConfig())
    for core in world.cores.values():
        core.board.load_program(Program((Block((-W, 0.0, W), 100000, 0.0, 1),), 1))
    return world


def measure(n, seconds):
    world = world_of(n)
    for _ in range(10):                       # spin-up outside the clock
        world.step()
    t0, cpu0 = world.t, time.process_time()
    checks = 0.0
    original = world.check

    def timed_check():
        nonlocal checks
        c0 = time.process_time()
        result = original()
        checks += time.process_time() - c0
        return result
    world.check = timed_check
    while world.t - t0 < seconds:
        world.step()
    cpu = time.process_time() - cpu0
    return (world.t - t0) / cpu, checks / cpu


def _cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def measure_node(n, seconds, domain_id):
    """Return the node's real-time factor at rtf 0, the one it holds at 1, its CPU % then."""
    import subprocess
    import tempfile
    import rclpy
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from vibrobot_interfaces.msg import StepProgram
    from vibrobot_ros.nodes.board_messages import program_to_msg
    entries = [{'name': f'r{i + 1}', 'pose': [0.08 * i, 0.0, 0.0]} for i in range(n)]
    world = {'platforms': entries, 'workspace': {'x': [-0.1, 0.08 * n], 'y': [-0.1, 0.1]}}
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
        yaml.safe_dump(world, f)
    proc = subprocess.Popen([sys.executable, '-m', 'vibrobot_ros.nodes.simulator',
                             '--ros-args', '-p', 'real_time_factor:=0.0',
                             # race at rest too: the figure is what the node can do
                             '-p', 'idle_real_time_factor:=0.0',
                             '-p', f'world:={f.name}'],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_world', context=context)
    rtfs = []

    def on_diag(msg):
        for status in msg.status:
            if status.name == 'simulator: simulation':
                values = {kv.key: kv.value for kv in status.values}
                rtfs.append(float(values['real_time_factor']))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    pubs = [node.create_publisher(StepProgram, f'/{e["name"]}/board/program', 10)
            for e in entries]
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    try:
        while not all(p.get_subscription_count() for p in pubs):
            ex.spin_once(timeout_sec=0.1)
        program = program_to_msg(Program((Block((-W, 0.0, W), 100000, 0.0, 1),), 1))
        for p in pubs:
            p.publish(program)
        end = time.monotonic() + seconds + 2.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        rtf = max(rtfs[1:] or rtfs or [math.nan])
        client = node.create_client(SetParameters, '/simulator/set_parameters')
        client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(parameters=[
            Parameter('real_time_factor', value=1.0).to_parameter_msg()]))
        while not future.done():
            ex.spin_once(timeout_sec=0.1)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        rtfs.clear()
        c0, w0 = _cpu_seconds(proc.pid), time.monotonic()
        while time.monotonic() < w0 + seconds:
            ex.spin_once(timeout_sec=0.1)
        cpu = 100.0 * (_cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)
        held = sorted(rtfs)[len(rtfs) // 2] if rtfs else math.nan
        return rtf, held, cpu
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        proc.terminate()
        proc.wait(timeout=20)
        os.unlink(f.name)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=2.0,
                        help='simulation time per case [s] (default 2)')
    parser.add_argument('--node', action='store_true',
                        help='measure through the simulator node process (see above)')
    parser.add_argument('--domain-id', type=int, default=110,
                        help='ROS_DOMAIN_ID of --node (default 110)')
    args = parser.parse_args()
    if args.node:
        print(f'{"platforms":>9}  {"rtf at 0":>8}  {"rtf held at 1":>13}  {"CPU then":>8}')
        for n in (1, 3, 10):
            rtf, held, cpu = measure_node(n, args.seconds, args.domain_id)
            print(f'{n:9d}  {rtf:8.2f}  {held:13.2f}  {cpu:7.0f}%', flush=True)
        return
    simulation.warm_up()
    print(f'{"platforms":>9}  {"real-time factor":>16}  {"checks":>7}')
    for n in (1, 3, 10):
        rtf, share = measure(n, args.seconds)
        print(f'{n:9d}  {rtf:16.2f}  {100 * share:6.1f}%')


if __name__ == '__main__':
    main()
