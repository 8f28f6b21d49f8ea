"""
The ``vibrobot`` command line: one console script with subcommands.

Every subcommand accepts ``--config FILE`` and ``--set KEY=VALUE``
(repeatable) to override the platform parameters, and ``--set
board.NAME=VALUE`` for the motor board's settings (``board:`` in the file).
Errors in the arguments or parameters print one line naming the argument and
exit with status 2; they never print a traceback.  Each subcommand's
``--help`` ends with its exit statuses (:data:`EXIT_CODES`); ``vibrobot
--version`` prints the package version.
"""

import argparse
import importlib
import sys

__all__ = ['EXIT_CODES', 'main', 'SUBCOMMANDS', 'version']

# name -> (module relative to this package that provides add_parser() and run(), the
# one-line help of ``vibrobot --help``).  Only the module of the subcommand being run is
# imported: the physics core, numba and rclpy take a second or more of CPU to import, and
# ``vibrobot --help`` or ``vibrobot plot`` need none of the others.  The help lines here
# are the ones each module gives its own parser (a test keeps them equal).
SUBCOMMANDS = {
    'analyze': ('analyze', 'critical speeds and per-cycle steps of pure translation and '
                           'rotation'),
    'simulate': ('simulate', 'run the 3-DOF platform simulation from rest'),
    'inverse': ('inverse', 'motor speed for a requested step per cycle (Newton-Raphson, '
                           'Sec. 8)'),
    'board-emulator': ('board_emulator', 'emulate the motor board on a pseudo-terminal (for '
                                         'the hardware bridge)'),
    'record': ('record', 'record live ROS 2 topics into a rosbag2 (MCAP) bag'),
    'plot': ('plot', 'plot a recording: pose (Figs. 18-19), leg forces (Fig. 13), motor '
                     'speeds'),
    'reproduce': ('reproduce', "regenerate the paper's figures and compare its numbers with "
                               'ours'),
    'study': ('study', 'parameter sweeps and Monte Carlo studies, local or on a Dask cluster'),
    'demo': ('demo', 'run simulator, driver and planner on the Sec. 8 path; record and plot '
                     'it'),
    'bringup': ('bringup', 'start driver, planner, velocity and the simulator or the hardware '
                           'bridge'),
    'view': ('view', 'serve the running robot to the Foxglove app (WebSocket, localhost)'),
}


_BAD_INPUT = 'a bad argument, parameter or input file (one line on stderr)'
#: Exit statuses of each subcommand, listed at the end of its ``--help``.
EXIT_CODES = {
    'analyze': ((0, 'the report was printed'), (2, _BAD_INPUT)),
    'simulate': ((0, 'the run was simulated and reported'),
                 (2, _BAD_INPUT + ', also a speed beyond the motor model or a run too large')),
    'inverse': ((0, 'the step is feasible; the speed was printed'),
                (2, 'the step is outside the achievable range (printed), or ' + _BAD_INPUT)),
    'board-emulator': ((0, 'stopped by SIGINT / SIGTERM'), (2, _BAD_INPUT)),
    'record': ((0, 'the bag was finished (also after SIGINT / SIGTERM)'),
               (2, _BAD_INPUT + ', or the output exists')),
    'plot': ((0, 'at least one figure was written'),
             (1, 'the recording holds none of /odom, /leg_forces, /joint_states'),
             (2, 'not a recording (a bag directory or an .mcap file), or ' + _BAD_INPUT)),
    'reproduce': ((0, 'every selected figure and table was written'),
                  (2, _BAD_INPUT + '; nothing is left behind'), (130, 'interrupted')),
    'study': ((0, 'every run of the study has a row (failed runs included: each gives '
                  'its reason)'),
              (1, 'the study is not complete (--max-runs); --resume continues it'),
              (2, _BAD_INPUT + ', a malformed study file, a non-empty output folder without '
                  '--resume, or a scheduler that cannot be reached'),
              (130, 'interrupted; the finished rows are kept for --resume')),
    'demo': ((0, 'the goal succeeded: every segment and the final pose within the '
                 "planner's tolerances"),
             (1, 'it did not (the reason is printed): a segment or the final pose out of '
                 'tolerance, a board fault, a node that failed, the timeout'),
             (2, _BAD_INPUT + ', a non-empty output folder or a path too long; nothing '
                 'is started'),
             (130, 'interrupted (Ctrl-C / SIGTERM); the recording and the summary are '
                   'still written')),
    'bringup': ((0, 'stopped by Ctrl-C / SIGTERM'), (1, 'a node exited on its own (named)'),
                (2, _BAD_INPUT)),
    'view': ((0, 'stopped by Ctrl-C / SIGTERM'),
             (2, _BAD_INPUT + ', or the port cannot be served (e.g. in use)')),
}


def version():
    """Return the installed version of vibrobot_ros (package.xml's when not installed)."""
    import importlib.metadata
    try:
        return importlib.metadata.version('vibrobot_ros')
    except importlib.metadata.PackageNotFoundError:
        pass
    import os
    import re
    path = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, 'package.xml')
    try:
        with open(path, encoding='utf-8') as f:
            found = re.search(r'<version>([^<]+)</version>', f.read())
    except OSError:
        found = None
    return found.group(1) if found else 'unknown'


class _HelpFormatter(argparse.HelpFormatter):
    """Wrap paragraphs as argparse does, but keep the lines of indented blocks (exit codes)."""

    def _fill_text(self, text, width, indent):
        out = []
        for para in text.split('\n\n'):
            lines = para.splitlines()
            if any(line.startswith('  ') for line in lines):
                out.append('\n'.join(indent + line for line in lines))
            else:
                out.append(super()._fill_text(para, width, indent))
        return '\n\n'.join(out)


def _exit_epilog(name, epilog):
    codes = EXIT_CODES.get(name)
    if not codes:
        return epilog
    import textwrap
    width = max(len(str(code)) for code, _ in codes)
    text = 'exit status:\n' + '\n'.join(
        textwrap.fill(what, 78, initial_indent=f'  {code:>{width}}  ',
                      subsequent_indent=' ' * (width + 4)) for code, what in codes)
    return f'{epilog}\n\n{text}' if epilog else text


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


def _chosen_command(argv):
    """Return the subcommand named on the command line (the first word that is one), or None."""
    for word in sys.argv[1:] if argv is None else argv:
        if word in SUBCOMMANDS:
            return word
        if not word.startswith('-'):
            return None       # not a subcommand: argparse says so
    return None


def build_parser(argv=None, commands=None):
    """
    Build the argument parser.

    The subcommands in ``commands`` (default: the one named in ``argv``) get their full
    parser, which imports their module; the others only their name and help line.
    """
    parser = argparse.ArgumentParser(
        prog='vibrobot',
        description='Simulate and analyse the vibration-microactuator platform of '
                    'Vartholomeos & Papadopoulos (2006).',
        epilog='Every COMMAND --help lists its exit statuses: 0 success, 2 a bad argument '
               '(one line on stderr), and what else it returns.',
        formatter_class=_HelpFormatter)
    parser.add_argument('--version', action='version', version=f'vibrobot {version()}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    common = _common_parser()
    if commands is None:
        commands = {_chosen_command(argv)}
    for name, (module_name, help_line) in SUBCOMMANDS.items():
        if name not in commands:
            sub.add_parser(name, help=help_line)
            continue
        try:
            module = importlib.import_module(f'.{module_name}', __name__)
        except ImportError as exc:  # a subcommand whose optional deps are missing
            sub.add_parser(name, help=f'(unavailable: {exc})')
            continue
        module.add_parser(sub, common)
    for name, sub_parser in sub.choices.items():
        sub_parser.formatter_class = _HelpFormatter
        sub_parser.epilog = _exit_epilog(name, sub_parser.epilog)
    return parser


def main(argv=None):
    """
    Entry point of the ``vibrobot`` console script.

    The imports happen in here (the board's and the physics core's take a
    second or more), so that a Ctrl-C while they run ends with status 130 and
    one line, not a traceback.
    """
    try:
        parser = build_parser(argv)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print('vibrobot: interrupted while starting; nothing was done', file=sys.stderr)
        return 130
    if not hasattr(args, 'run'):
        parser.error(f'{args.command}: not available in this installation')
    try:
        from ..board.config import load_board_config
        from ..params import load_params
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
