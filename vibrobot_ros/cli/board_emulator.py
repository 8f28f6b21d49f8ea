"""
``vibrobot board-emulator``: a motor board behind a pseudo-terminal, for the hardware bridge.

Opens a pty pair, prints the device path the bridge should open as the first
line of stdout (the ``--link`` path if given, else ``/dev/pts/N``), then
serves the protocol of ``docs/hardware_protocol.md`` with the motor model of
Eq. 11 for motors D, E, F (the platform parameters of ``--config`` /
``--set``) until SIGINT or SIGTERM (exit status 0).  It speaks protocol
versions 1 and 2 (angle-locked voltage terms, with speed sensing), or with
``--max-version 1`` only version 1, as an older board does.  Events (host connected,
watchdog, rejected frames) are logged to stderr.  See
:mod:`vibrobot_ros.hardware.emulator`.

Example::

    vibrobot board-emulator --link /tmp/vibrobot-board &
    vibrobot-hardware-bridge --ros-args -p port:=/tmp/vibrobot-board
"""

import os
import signal
import sys
import threading

from ..hardware import protocol as P
from ..hardware.emulator import (
    BoardCore, BoardEmulator, DEFAULT_REPORT_PERIOD_S, DEFAULT_WATCHDOG_S,
)

__all__ = ['add_parser', 'run']


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f'{text!r} is not a number') from None
    if not value > 0 or value != value or value == float('inf'):
        raise ValueError(f'{text!r} must be a finite number > 0')
    return value


def _count(text):
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f'{text!r} is not an integer') from None
    if value < 0:
        raise ValueError(f'{text!r} must be >= 0')
    return value


def _version(text):
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f'{text!r} is not an integer') from None
    if value not in P.SUPPORTED_VERSIONS:
        raise ValueError(f'{text!r} is not a protocol version of '
                         f'{", ".join(str(v) for v in P.SUPPORTED_VERSIONS)}')
    return value


def add_parser(subparsers, common):
    """Add the ``board-emulator`` subcommand."""
    parser = subparsers.add_parser(
        'board-emulator', parents=[common],
        help='emulate the motor board on a pseudo-terminal (for the hardware bridge)',
        description='Open a pseudo-terminal pair, print the device path for the hardware '
                    "bridge's 'port' parameter as the first line of stdout, and emulate the "
                    'motor board behind it (protocol versions 1-2, Eq. 11 motor model, board '
                    'watchdog) until SIGINT/SIGTERM.')
    parser.add_argument('--link', metavar='PATH', default=None,
                        help='also create a symlink PATH to the pty (replaced atomically, '
                             'removed on exit) and print PATH: a stable port for the bridge '
                             'across emulator restarts')
    parser.add_argument('--no-speed-sensing', action='store_true',
                        help='a board without speed/position/current sensing: reports carry '
                             'the applied voltages only')
    parser.add_argument('--watchdog-ms', metavar='MS', default=f'{DEFAULT_WATCHDOG_S * 1e3:g}',
                        help='default board watchdog [ms] (a HELLO may request another; '
                             'default %(default)s)')
    parser.add_argument('--report-period-ms', metavar='MS',
                        default=f'{DEFAULT_REPORT_PERIOD_S * 1e3:g}',
                        help='default STATE report period [ms] (default %(default)s)')
    parser.add_argument('--v-max', metavar='V', default='3.0',
                        help='largest |voltage| the board applies [V] (default %(default)s)')
    parser.add_argument('--max-version', metavar='N', default=str(P.PROTOCOL_VERSION),
                        help='newest protocol version the board speaks: 1 emulates an older '
                             'board (no angle-locked voltage terms) (default %(default)s)')
    fault = parser.add_argument_group('fault injection')
    fault.add_argument('--corrupt-every', metavar='N', default='0',
                       help='flip a CRC bit of every N-th frame sent (0: never)')
    fault.add_argument('--garbage-every', metavar='N', default='0',
                       help='send random bytes after every N-th frame (0: never)')
    fault.add_argument('--drop-every', metavar='N', default='0',
                       help='drop every N-th frame after numbering it (0: never)')
    fault.add_argument('--seed', metavar='N', default='0', help='seed of the garbage bytes')
    parser.set_defaults(run=run)
    return parser


def _option(name, parse, text):
    try:
        return parse(text)
    except ValueError as exc:
        raise ValueError(f'--{name}: {exc}') from None


def run(args, params):
    """Serve the emulated board until SIGINT/SIGTERM; return the exit status."""
    core = BoardCore(
        params, speed_sensing=not args.no_speed_sensing,
        watchdog_s=_option('watchdog-ms', _positive_float, args.watchdog_ms) * 1e-3,
        report_period_s=_option('report-period-ms', _positive_float,
                                args.report_period_ms) * 1e-3,
        v_max=_option('v-max', _positive_float, args.v_max),
        corrupt_every=_option('corrupt-every', _count, args.corrupt_every),
        garbage_every=_option('garbage-every', _count, args.garbage_every),
        drop_every=_option('drop-every', _count, args.drop_every),
        seed=_option('seed', _count, args.seed),
        max_version=_option('max-version', _version, args.max_version),
        log=lambda text: print(f'board-emulator: {text}', file=sys.stderr, flush=True))
    if args.link and os.path.isdir(args.link):
        raise ValueError(f'--link: {args.link} is a directory')
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    emulator = BoardEmulator(core, link=args.link)
    try:
        path = emulator.open()
    except OSError as exc:
        raise ValueError(f'cannot create the pty{" link" if args.link else ""}: {exc}') from exc
    try:
        print(path, flush=True)
        print(f'board-emulator: serving {emulator.device}'
              f'{f" (link {args.link})" if args.link else ""}, speed sensing '
              f'{"off" if args.no_speed_sensing else "on"}, protocol versions '
              f'{"/".join(str(v) for v in core.versions)}',
              file=sys.stderr, flush=True)
        emulator.serve(stop)
    finally:
        emulator.close()
        print(f'board-emulator: stopped ({core.sent} frames sent, {core.rx_errors} rejected, '
              f'{emulator.tx_dropped} dropped unread)', file=sys.stderr, flush=True)
    return 0
