"""
``vibrobot board-emulator``: a motor board behind a pseudo-terminal, for the hardware bridge.

Opens a pty pair, prints the device path the bridge should open as the first
line of stdout (the ``--link`` path if given, else ``/dev/pts/N``), then
serves the protocol of ``docs/hardware_protocol.md`` until SIGINT or SIGTERM
(exit status 0): the board firmware (:mod:`vibrobot_ros.board`, with the
``board:`` settings of ``--config`` and ``--set board.NAME=VALUE``) runs on its own
clock, paced by the wall clock, against the motor model of Eq. 11 for
motors D, E, F (the platform parameters of ``--config`` / ``--set``).  It
speaks protocol versions 1-3, or with ``--max-version 1`` / ``2`` only those,
as an older board (a voltage pass-through) does.  Events (host connected,
programs, watchdog, rejected frames) are logged to stderr.  See
:mod:`vibrobot_ros.hardware.emulator`.

Example::

    vibrobot board-emulator --link /tmp/vibrobot-board &
    vibrobot-hardware-bridge --ros-args -p port:=/tmp/vibrobot-board
"""

import os
import signal
import sys
import threading

from ..board.config import load_board_config
from ..hardware import protocol as P
from ..hardware.emulator import BoardCore, BoardEmulator, DEFAULT_REPORT_PERIOD_S

__all__ = ['add_parser', 'run']

MOTOR_LETTERS = 'DEF'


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


def _motor(text):
    if text is None:
        return None
    letter = text.strip().upper()
    if len(letter) != 1 or letter not in MOTOR_LETTERS:
        raise ValueError(f'{text!r} is not one of D, E, F')
    return MOTOR_LETTERS.index(letter)


def add_parser(subparsers, common):
    """Add the ``board-emulator`` subcommand."""
    parser = subparsers.add_parser(
        'board-emulator', parents=[common],
        help='emulate the motor board on a pseudo-terminal (for the hardware bridge)',
        description='Open a pseudo-terminal pair, print the device path for the hardware '
                    "bridge's 'port' parameter as the first line of stdout, and emulate the "
                    'motor board behind it (protocol versions 1-3: the board firmware on its '
                    'own clock, Eq. 11 motors) until SIGINT/SIGTERM.')
    parser.add_argument('--link', metavar='PATH', default=None,
                        help='also create a symlink PATH to the pty (replaced atomically, '
                             'removed on exit) and print PATH: a stable port for the bridge '
                             'across emulator restarts')
    parser.add_argument('--no-speed-sensing', action='store_true',
                        help='a board without speed/position/current sensing: reports carry '
                             'the applied voltages only, and without angles it cannot run the '
                             'board loop (a voltage pass-through)')
    parser.add_argument('--watchdog-ms', metavar='MS', default=None,
                        help='watchdog [ms] when a HELLO asks for the default: the command '
                             'timeout of the board loop, the link watchdog of a pass-through '
                             "session (default: the board's command_timeout; 200 ms for a "
                             'pass-through)')
    parser.add_argument('--report-period-ms', metavar='MS',
                        default=f'{DEFAULT_REPORT_PERIOD_S * 1e3:g}',
                        help='default STATE report period [ms] (default %(default)s)')
    parser.add_argument('--v-max', metavar='V', default=None,
                        help='largest |voltage| the board applies [V] (default: the board '
                             'voltage_limit)')
    parser.add_argument('--max-version', metavar='N', default=str(P.PROTOCOL_VERSION),
                        help='newest protocol version the board speaks: 1 or 2 emulate an '
                             'older board, a voltage pass-through (default %(default)s)')
    fault = parser.add_argument_group('fault injection')
    fault.add_argument('--hold-motor', metavar='D|E|F', default=None,
                       help="that motor's driver stage is dead: it gets 0 V whatever the "
                            'board drives (a phase-lock or stall fault follows)')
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
    config = getattr(args, 'board_config', None) or load_board_config(args.config)
    watchdog = (None if args.watchdog_ms is None else
                _option('watchdog-ms', _positive_float, args.watchdog_ms) * 1e-3)
    core = BoardCore(
        params, config, speed_sensing=not args.no_speed_sensing, watchdog_s=watchdog,
        report_period_s=_option('report-period-ms', _positive_float,
                                args.report_period_ms) * 1e-3,
        v_max=(None if args.v_max is None else _option('v-max', _positive_float, args.v_max)),
        corrupt_every=_option('corrupt-every', _count, args.corrupt_every),
        garbage_every=_option('garbage-every', _count, args.garbage_every),
        drop_every=_option('drop-every', _count, args.drop_every),
        seed=_option('seed', _count, args.seed),
        max_version=_option('max-version', _version, args.max_version),
        hold_motor=_option('hold-motor', _motor, args.hold_motor),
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
              f'{"off" if args.no_speed_sensing else "on"}, board loop at '
              f'{config.rate_hz:g} Hz, protocol versions '
              f'{"/".join(str(v) for v in core.versions)}'
              + (f', dead driver stage: {core.held_motors}' if core.held_motors else ''),
              file=sys.stderr, flush=True)
        emulator.serve(stop)
    finally:
        emulator.close()
        print(f'board-emulator: stopped at board time {core.t:.3f} s ({core.slipped_s:.3f} s '
              f'behind the wall clock), {core.sent} frames sent, {core.rx_errors} rejected, '
              f'{emulator.tx_dropped} dropped unread', file=sys.stderr, flush=True)
    return 0
