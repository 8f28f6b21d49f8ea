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
"""

import math
import os
import signal
import sys
import time

from .processes import check_domain_id, node_environment, ProcessGroup
from .view import add_view_arguments, start_view

__all__ = ['add_parser', 'run']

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
        backend = BACKENDS[args.backend]
        extra = (['-p', f'port:={args.port}'] if args.backend == 'hardware' else
                 ['-p', f'real_time_factor:={float(args.real_time_factor)}'])
        # with the simulator every other node runs on its /clock, so that stamps
        # (/diagnostics above all) and timers agree; the robot has no /clock
        sim_time = ['-p', 'use_sim_time:=true'] if args.backend == 'sim' else []
        for name, more in ((backend, extra), ('driver', sim_time), ('planner', sim_time),
                           ('velocity', sim_time)):
            group.start_node(name, ['--params-file', params_file, *more])
        start_view(group, args)
        print(f'vibrobot bringup: {backend}, driver, planner, velocity running (logs in '
              f'{log_dir}); '
              'Ctrl-C stops them', flush=True)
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
