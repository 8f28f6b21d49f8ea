"""
``vibrobot view [--port N] [--namespace NS ...]``: watch a running graph in the Foxglove app.

Runs the ``view`` node (vibrobot_ros.nodes.view) in this process until Ctrl-C
(or SIGTERM): it subscribes to the robot's topics on the ROS domain and serves them on
a Foxglove WebSocket server at ws://127.0.0.1:PORT, at display rates; open that in the
Foxglove app and import config/foxglove/vibrobot_layout.json.  ``vibrobot bringup
--view`` and ``vibrobot demo --view`` start the same node beside the others.
"""

import math
import os

from .processes import check_domain_id, node_environment

__all__ = ['add_parser', 'add_view_arguments', 'run', 'start_view', 'view_ros_args']


def _port(text):
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f'port {text!r} is not an integer') from None
    if not 0 <= value <= 65535:
        raise ValueError(f'port {value} is not in 0-65535')
    return value


def _rate(value):
    if not (math.isfinite(value) and 1.0 <= value <= 120.0):
        raise ValueError(f'--rate {value!r}: must be in 1-120 Hz')
    return value


def view_ros_args(port, rate_hz=None, namespaces=()):
    """ROS arguments of the view node (``--ros-args`` not included)."""
    args = ['-p', f'port:={_port(port)}']
    if rate_hz is not None:
        args += ['-p', f'rate_hz:={float(_rate(rate_hz))}']
    if namespaces:
        for ns in namespaces:
            if not ns or any(ch.isspace() or ch in "',[]" for ch in ns):
                raise ValueError(f'--namespace {ns!r}: give a ROS namespace such as /r1')
        args += ['-p', 'robots:=[' + ','.join(f"'{ns}'" for ns in namespaces) + ']']
    return args


def add_view_arguments(parser):
    """Add ``--view`` and ``--view-port`` (bringup, demo)."""
    from ..nodes.view import DEFAULT_PORT
    parser.add_argument('--view', action='store_true',
                        help='also start the view node: a Foxglove WebSocket server on '
                             f'ws://127.0.0.1:PORT (default {DEFAULT_PORT}; README, "Watch it '
                             'live")')
    parser.add_argument('--view-port', type=int, default=DEFAULT_PORT, metavar='PORT',
                        help=f'port of --view (default {DEFAULT_PORT})')


def start_view(group, args):
    """Start the view node in ``group`` if ``args.view``; print where to connect."""
    if not args.view:
        return None
    proc = group.start_node('view', view_ros_args(args.view_port))
    print(f'view: Foxglove WebSocket server on ws://127.0.0.1:{args.view_port} (open it in '
          'the Foxglove app, layout config/foxglove/vibrobot_layout.json)', flush=True)
    return proc


def add_parser(subparsers, common):
    """Register ``vibrobot view``."""
    from ..nodes.view import DEFAULT_PORT
    p = subparsers.add_parser(
        'view', parents=[common],
        help='serve the running robot to the Foxglove app (WebSocket, localhost)',
        description=__doc__.split('\n\n')[1].replace('\n', ' ').replace('``', ''))
    p.add_argument('--port', type=int, default=DEFAULT_PORT,
                   help=f'TCP port on 127.0.0.1 (default {DEFAULT_PORT}; 0: a free one)')
    p.add_argument('--rate', type=float, default=None, metavar='HZ',
                   help='display rate of the scene and the relayed topics (default 30 Hz)')
    p.add_argument('--namespace', action='append', default=[], metavar='NS',
                   help="a robot's ROS namespace, e.g. /r1 (repeatable; default: the "
                        'root namespace)')
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help="ROS_DOMAIN_ID, 0-232 (default: the environment's)")
    p.set_defaults(run=run)
    return p


def run(args, params):
    """Run the view node until a signal; return its exit status."""
    del params   # the scene is drawn from the robot_description the simulator publishes
    ros_args = view_ros_args(args.port, args.rate, args.namespace)
    domain_id = check_domain_id(args.domain_id)
    os.environ.update(node_environment(domain_id))
    from ..nodes.view import main
    return main(['vibrobot-view', '--ros-args', *ros_args])
