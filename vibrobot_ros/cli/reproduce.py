"""
``vibrobot reproduce``: regenerate the paper's simulation figures and a comparison table.

Figs. 2, 7, 12-19 of Vartholomeos & Papadopoulos (2006) from the physics
core (no ROS; see :mod:`vibrobot_ros.reproduce`), as PNG files, plus
``comparison.md`` and ``comparison.json``: every number the paper states
about its platform next to ours, with an explanation of each disagreement.
The output folder defaults to a new ``reproduce-YYYYmmdd-HHMMSS`` folder in
the current directory; every file written is printed, and the run time.

The inputs (``--only``, ``--path`` and its length) are checked before the
folder is created, and a folder this command created is removed again when
the run fails or is interrupted: a failed run leaves nothing behind.  Figs.
18-19 plan the path at the board's speed margin (3 %, ``board.speed_margin``:
the runs are at ideal constant speeds); the planner node plans at 4 %.
"""

import os
import shutil
import time

from ..planning.limits import check_path_length, check_plan_size, MAX_PATH_LENGTH_M
from ..reproduce import FIGURE_IDS, parse_only, reproduce

__all__ = ['add_parser', 'check_path', 'run']


def add_parser(subparsers, common):
    """Register ``vibrobot reproduce``."""
    p = subparsers.add_parser(
        'reproduce', parents=[common],
        help="regenerate the paper's figures and compare its numbers with ours",
        description="Regenerate the paper's simulation figures (Figs. "
                    f"{', '.join(FIGURE_IDS)}) from the physics core and write "
                    'comparison.md / comparison.json: every number the paper states next '
                    'to ours, with an explanation of each disagreement. A failed run leaves '
                    'no output folder behind.')
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='output folder (default: a new reproduce-<timestamp> folder)')
    p.add_argument('--only', metavar='FIG[,FIG]', default=None,
                   help='only these figures, e.g. --only 12,14 (add "table" for the '
                        'comparison table)')
    p.add_argument('--path', metavar='FILE', default=None,
                   help='path file of Figs. 18-19 (default config/paper_path.yaml)')
    p.add_argument('--max-path-length', type=float, default=MAX_PATH_LENGTH_M, metavar='M',
                   help='refuse a --path whose translations add up to more (default '
                        f'{MAX_PATH_LENGTH_M:g} m)')
    p.set_defaults(run=run)
    return p


def check_path(params, path_file, max_length=MAX_PATH_LENGTH_M):
    """Load and plan the path of Figs. 18-19 as they will; ValueError if it is refused."""
    from ..analysis.inverse import DEFAULT_SPEED_MARGIN
    from ..planning import load_path, plan_path
    from ..reproduce.data import find_path_file, PATH_FILE
    path_file = find_path_file(path_file or PATH_FILE)
    segments, options = load_path(path_file)
    check_path_length(params, segments, DEFAULT_SPEED_MARGIN, max_length, source=path_file)
    plan = plan_path(params, segments, max_step=options.get('max_step', 0.0),
                     margin=DEFAULT_SPEED_MARGIN)
    check_plan_size(params, segments, plan, DEFAULT_SPEED_MARGIN, source=path_file)
    return plan


def run(args, params):
    """Run ``vibrobot reproduce``."""
    only = None if args.only is None else parse_only(args.only)
    outdir = args.output or time.strftime('reproduce-%Y%m%d-%H%M%S')
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise ValueError(f'-o {outdir}: exists and is not a directory')
    if only is None or '18' in only or '19' in only:
        check_path(params, args.path, args.max_path_length)
    created = not os.path.exists(outdir)
    t0 = time.perf_counter()
    try:
        files, _rows = reproduce(params, outdir, only=only, path_file=args.path)
    except BaseException as exc:
        if created and os.path.isdir(outdir):
            shutil.rmtree(outdir, ignore_errors=True)   # nothing half-written is left
        if isinstance(exc, OSError):
            raise ValueError(f'-o {outdir}: {exc.strerror or exc}') from None
        raise
    print(f'{len(files)} files in {outdir}, {time.perf_counter() - t0:.1f} s')
    return 0
