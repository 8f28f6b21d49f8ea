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
``--config`` / ``--set`` (default config/platform.yaml).  The planned path
in ``path_xy.png`` comes from ``--path FILE`` (planned from the recording's
first pose) or, for a demo's recording, from the ``summary.json`` beside it.

A path that is not a recording is an error (exit status 2); a recording with
none of the topics plots nothing (exit status 1).  No folder is created
unless a figure is written.
"""

import json
import os

__all__ = ['add_parser', 'run', 'waypoints_from_summary']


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
    p.add_argument('--path', metavar='FILE', default=None,
                   help="path file to draw as planned in path_xy.png (default: a demo's "
                        'summary.json beside RECORDING, if there is one)')
    p.set_defaults(run=run)


def waypoints_from_summary(recording):
    """Return the segment targets of the demo summary.json beside ``recording``, or None."""
    path = os.path.join(os.path.dirname(os.path.abspath(recording)), 'summary.json')
    try:
        with open(path, encoding='utf-8') as f:
            segments = json.load(f).get('segments') or []
        out = [(s['target_pose']['x_m'], s['target_pose']['y_m'], s['target_pose']['psi_rad'])
               for s in segments]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return out or None


def _waypoints_from_path(params, path_file, recording):
    from ..planning import load_path
    from ..planning.programs import segment_targets
    from ..recording import reader
    segments, _ = load_path(path_file)
    odom = reader.odom_arrays(recording)
    start = (0.0, 0.0, 0.0) if odom is None else (
        float(odom['x'][0]), float(odom['y'][0]), float(odom['psi'][0]))
    return segment_targets(segments, start)


def run(args, params):
    """Plot the recording; print the files written (status 1 if there was nothing to plot)."""
    import sys

    from ..plotting.recording import plot_recording
    if not os.path.exists(args.recording):
        raise ValueError(f'RECORDING {args.recording}: no such file or directory')
    from ..recording import reader
    reader.mcap_files(args.recording)   # RecordingError (exit 2) if it is not a recording
    if args.path:
        waypoints = _waypoints_from_path(params, args.path, args.recording)
    else:
        waypoints = waypoints_from_summary(args.recording)
    paths = plot_recording(args.recording, args.output, mu=params.platform.mu,
                           waypoints=waypoints)
    for path in paths:
        print(path)
    if not paths:
        print(f'vibrobot plot: {args.recording} has none of /odom, /leg_forces, '
              '/joint_states: nothing plotted', file=sys.stderr)
        return 1
    return 0
