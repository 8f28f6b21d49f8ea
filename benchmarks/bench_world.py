#!/usr/bin/env python3
"""
Benchmark of several platforms on one clock: the real-time factor of the world core.

Runs :class:`vibrobot_ros.world.World` (no ROS: the physics and the boards of every
platform, tick by tick, with the contact and workspace checks) for 1, 3 and 10 platforms,
each running a D/F translation at 10,218 rpm (Sec. 7.2) in a row 8 cm apart, and prints
the real-time factor reached on one core (simulation seconds per CPU second of this
process) and the share of it spent in the world's checks.  The simulator node adds its
publishing on top (about what ``bench_nodes.py`` measures for one platform).

Usage: ``.venv/bin/python benchmarks/bench_world.py [--seconds S]``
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seconds', type=float, default=2.0,
                        help='simulation time per case [s] (default 2)')
    args = parser.parse_args()
    simulation.warm_up()
    print(f'{"platforms":>9}  {"real-time factor":>16}  {"checks":>7}')
    for n in (1, 3, 10):
        rtf, share = measure(n, args.seconds)
        print(f'{n:9d}  {rtf:16.2f}  {100 * share:6.1f}%')


if __name__ == '__main__':
    main()
