"""
``vibrobot plot RECORDING [-o DIR]``: the paper-style figures of a recording.

RECORDING is a rosbag2 directory (``vibrobot record``, ``vibrobot demo`` or
``ros2 bag record -s mcap``) or one .mcap file.  Writes, from the topics
present (:mod:`vibrobot_ros.plotting.recording`): ``odometry.png`` (x, y,
psi with zooms on single steps, after Figs. 18-19) and ``path_xy.png`` from
/odom, ``leg_forces.png`` (Fig. 13) from /leg_forces and
``motor_speeds.png`` from /joint_states, into DIR (default
``RECORDING/plots``), and prints each path.  A missing topic skips its
figures with a message.  The Coulomb level in the leg-force plot uses mu of
``--config`` / ``--set`` (default config/platform.yaml).
"""

import os

__all__ = ['add_parser', 'run']


def add_parser(subparsers, common):
    """Register ``vibrobot plot``."""
    p = subparsers.add_parser(
        'plot', parents=[common],
        help='plot a recording: pose (Figs. 18-19), leg forces (Fig. 13), motor speeds',
        description='Write PNG figures of a rosbag2/MCAP recording: x(t), y(t), psi(t) with '
                    'zooms on single steps and the x-y path from /odom, the leg forces from '
                    '/leg_forces, the motor speeds from /joint_states.')
    p.add_argument('recording', metavar='RECORDING',
                   help='rosbag2 directory (metadata.yaml + .mcap) or an .mcap file')
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='folder for the PNGs (default: RECORDING/plots)')
    p.set_defaults(run=run)


def run(args, params):
    """Plot the recording; print the files written."""
    from ..plotting.recording import plot_recording
    if not os.path.exists(args.recording):
        raise ValueError(f'RECORDING {args.recording}: no such file or directory')
    paths = plot_recording(args.recording, args.output, mu=params.platform.mu)
    for path in paths:
        print(path)
    if not paths:
        print(f'vibrobot plot: {args.recording} has none of /odom, /leg_forces, '
              '/joint_states: nothing plotted')
    return 0
