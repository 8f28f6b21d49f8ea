"""
The ``vibrobot`` command line: one console script with subcommands.

Every subcommand accepts ``--config FILE`` and ``--set KEY=VALUE``
(repeatable) to override the platform parameters, and ``--set
board.NAME=VALUE`` for the motor board's settings (``board:`` in the file).
Errors in the arguments or parameters print one line naming the argument and
exit with status 2; they never print a traceback.
"""

import argparse
import importlib
import sys

from ..board.config import load_board_config
from ..params import load_params

__all__ = ['main', 'SUBCOMMANDS']

# name -> module (relative to this package) that provides add_parser() and run()
SUBCOMMANDS = {
    'analyze': 'analyze',
    'simulate': 'simulate',
    'inverse': 'inverse',
    'board-emulator': 'board_emulator',
    'record': 'record',
    'plot': 'plot',
    'reproduce': 'reproduce',
    'demo': 'demo',
    'bringup': 'bringup',
}


class CliError(ValueError):
    """A bad command-line argument; the message names it."""


def _common_parser():
    common = argparse.ArgumentParser(add_help=False)
    group = common.add_argument_group('platform parameters')
    group.add_argument('--config', metavar='FILE', default=None,
                       help='parameter YAML (default: the shipped config/platform.yaml)')
    group.add_argument('--set', dest='overrides', metavar='KEY=VALUE', action='append',
                       default=[], help='override one parameter, e.g. --set mu=0.4 or '
                       '--set board.rate_hz=2000 (repeatable)')
    return common


def build_parser():
    """Build the argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog='vibrobot',
        description='Simulate and analyse the vibration-microactuator platform of '
                    'Vartholomeos & Papadopoulos (2006).')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    common = _common_parser()
    for name, module_name in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(f'.{module_name}', __name__)
        except ImportError as exc:  # a subcommand whose optional deps are missing
            sub.add_parser(name, help=f'(unavailable: {exc})')
            continue
        module.add_parser(sub, common)
    return parser


def main(argv=None):
    """Entry point of the ``vibrobot`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, 'run'):
        parser.error(f'{args.command}: not available in this installation')
    try:
        board = [o for o in args.overrides if o.strip().startswith('board.')]
        params = load_params(args.config, [o for o in args.overrides if o not in board])
        args.board_config = load_board_config(args.config, _board_overrides(board))
        status = args.run(args, params)
    except (ValueError, FileNotFoundError) as exc:
        print(f'vibrobot {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'vibrobot {args.command}: interrupted', file=sys.stderr)
        return 130
    return 0 if status is None else status


def _board_overrides(items):
    """Parse ``board.NAME=VALUE`` overrides into (name, float) pairs (ValueError if bad)."""
    out = []
    for text in items:
        key, sep, raw = text.partition('=')
        if not sep:
            raise ValueError(f'--set expects KEY=VALUE, got {text!r}')
        try:
            out.append((key.strip()[len('board.'):], float(raw)))
        except ValueError:
            raise ValueError(f'--set {key.strip()}: {raw!r} is not a number') from None
    return out


if __name__ == '__main__':
    sys.exit(main())
