"""
``vibrobot bringup --backend sim|hardware``: the node suite without ``ros2 launch``.

The pip-user twin of ``launch/bringup.launch.py``: starts the driver, the
planner, the velocity node (``cmd_vel``) and either the simulator (``sim``) or the hardware bridge
(``hardware``, on ``--port``) as separate processes, each with the same
parameter file, and keeps them running until Ctrl-C (or SIGTERM), when it
stops them (each commands 0 V / zero speed on the way out).  Swapping the
simulator for the robot is this one argument; the driver and the planner are
the same.  With the simulator, which publishes ``/clock``, the driver and
the planner run with ``use_sim_time``.  If a node exits on its own, the
others are stopped, the node and the last line of its log are named, and
the exit status is 1.

``--world FILE`` (a world file, e.g. ``config/three_robots.yaml``): one
simulator simulates every platform listed there on one clock, and each
platform gets its own driver and planner in its namespace (``/r1/driver``,
``/r1/planner``: ``/r1/follow_path``, ``/r1/odom``, ...), with that platform's
parameters (the world file's overrides on top of ``--config``/``--set``) and
``use_sim_time``.
"""

import math
import os
import signal
import sys
import time

from .processes import check_domain_id, node_environment, ProcessGroup
from .view import add_view_arguments, start_view

__all__ = ['add_parser', 'run', 'start_platform', 'start_world']

BACKENDS = {'sim': 'simulator', 'hardware': 'hardware_bridge'}


def add_parser(subparsers, common):
    """Register ``vibrobot bringup``."""
    p = subparsers.add_parser(
        'bringup', parents=[common],
        help='start driver, planner, velocity and the simulator or the hardware bridge',
        description=__doc__.split('\n\n')[1].replace('\n', ' ').replace('``', ''))
    p.add_argument('--backend', choices=sorted(BACKENDS), default='sim',
                   help='sim: the simulator node; hardware: the hardware bridge (default sim)')
    p.add_argument('--port', default=None,
                   help="the motor board's serial device (hardware backend), e.g. /dev/ttyACM0")
    p.add_argument('--log-dir', default=None,
                   help='folder for one log file per node (default: a new bringup_<time>/)')
    p.add_argument('--domain-id', type=int, default=None,
                   help="ROS_DOMAIN_ID for all processes (default: the environment's)")
    p.add_argument('--real-time-factor', type=float, default=1.0, metavar='F',
                   help='simulator pacing: 1 = wall clock (default), 0 = as fast as possible')
    p.add_argument('--world', metavar='FILE', default=None,
                   help='world file (e.g. config/three_robots.yaml): one simulator for every '
                        'platform in it, a driver and a planner per platform in its namespace '
                        '(--backend sim only)')
    add_view_arguments(p)
    p.set_defaults(run=run)
    return p


def run(args, params):
    """Start the nodes and supervise them until a signal; return the exit status."""
    if args.backend == 'hardware' and not args.port:
        raise ValueError('--backend hardware needs --port DEVICE (the motor board)')
    check_domain_id(args.domain_id)
    if not (math.isfinite(args.real_time_factor) and args.real_time_factor >= 0.0):
        raise ValueError(f'--real-time-factor {args.real_time_factor!r}: must be >= 0')
    world = None
    if args.world:
        if args.backend != 'sim':
            raise ValueError('--world needs --backend sim (one simulator for every platform)')
        from ..world import load_world
        world = load_world(args.world, base_config=params)   # checked before anything runs
    log_dir = os.path.abspath(args.log_dir or time.strftime('bringup_%Y%m%d-%H%M%S'))
    os.makedirs(log_dir, exist_ok=True)
    params_file = os.path.join(log_dir, 'params.yaml')
    from .demo import write_params
    write_params(params_file, params, args.board_config)
    stop = []
    old = {s: signal.signal(s, lambda signum, frame: stop.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM)}
    group = ProcessGroup(log_dir, node_environment(args.domain_id))
    status = 0
    try:
        if world is not None:
            what = start_world(group, world, os.path.abspath(args.world), params_file,
                               args.board_config, args.real_time_factor)
        else:
            what = start_platform(group, args.backend, params_file, args.port,
                                  args.real_time_factor)
        start_view(group, args)
        print(f'vibrobot bringup: {what} running (logs in {log_dir}); Ctrl-C stops them',
              flush=True)
        while not stop:
            dead = group.exited()
            if dead:
                name, code = dead[0]
                print(f'vibrobot bringup: {group.describe_exit(name, code)}; stopping the '
                      'others', file=sys.stderr, flush=True)
                status = 1
                break
            time.sleep(0.2)
    finally:
        codes = group.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
    print('vibrobot bringup: stopped (' + ', '.join(f'{n} {c}' for n, c in codes) + ')',
          flush=True)
    return status


def start_platform(group, backend, params_file, port=None, real_time_factor=1.0):
    """Start the backend, driver, planner and velocity of one platform; say what runs."""
    node = BACKENDS[backend]
    extra = (['-p', f'port:={port}'] if backend == 'hardware' else
             ['-p', f'real_time_factor:={float(real_time_factor)}'])
    # with the simulator every other node runs on its /clock, so that stamps
    # (/diagnostics above all) and timers agree; the robot has no /clock
    sim_time = ['-p', 'use_sim_time:=true'] if backend == 'sim' else []
    for name, more in ((node, extra), ('driver', sim_time), ('planner', sim_time),
                       ('velocity', sim_time)):
        group.start_node(name, ['--params-file', params_file, *more])
    return f'{node}, driver, planner, velocity'


def start_world(group, world, world_file, params_file, board_config, real_time_factor=1.0,
                simulator_args=(), planner_args=()):
    """
    Start one simulator for the world and a driver and a planner per platform.

    ``world``: the loaded :class:`~vibrobot_ros.world.WorldConfig`; every platform's
    nodes get a parameter file of their own (``params_<name>.yaml`` next to
    ``params_file``: the world's overrides applied) and run in its namespace on the
    simulator's /clock.  Returns what runs, in words.
    """
    from .demo import write_params
    group.start_node('simulator', ['--params-file', params_file,
                                   '-p', f'real_time_factor:={float(real_time_factor)}',
                                   '-p', f'world:={world_file}', *simulator_args])
    folder = os.path.dirname(params_file)
    for spec in world.platforms:
        own = os.path.join(folder, f'params_{spec.name}.yaml')
        write_params(own, spec.params, board_config)
        for node, more in (('driver', ()), ('planner', planner_args)):
            group.start_node(node, ['--params-file', own, '-r', f'__ns:=/{spec.name}',
                                    '-p', 'use_sim_time:=true', *more],
                             label=f'{spec.name}_{node}')
    return (f'simulator ({len(world.platforms)} platforms), a driver and a planner for each '
            f'of {", ".join(world.names())}')
