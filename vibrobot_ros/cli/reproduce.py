"""
``vibrobot reproduce``: regenerate the paper's simulation figures and a comparison table.

Figs. 2, 7, 12-19 of Vartholomeos & Papadopoulos (2006) from the physics
core (no ROS; see :mod:`vibrobot_ros.reproduce`), as PNG files, plus
``comparison.md`` and ``comparison.json``: every number the paper states
about its platform next to ours, with an explanation of each disagreement.
The output folder defaults to a new ``reproduce-YYYYmmdd-HHMMSS`` folder in
the current directory; every file written is printed, and the run time.
"""

import os
import time

from ..reproduce import FIGURE_IDS, parse_only, reproduce

__all__ = ['add_parser', 'run']


def add_parser(subparsers, common):
    """Register ``vibrobot reproduce``."""
    p = subparsers.add_parser(
        'reproduce', parents=[common],
        help="regenerate the paper's figures and compare its numbers with ours",
        description="Regenerate the paper's simulation figures (Figs. "
                    f"{', '.join(FIGURE_IDS)}) from the physics core and write "
                    'comparison.md / comparison.json: every number the paper states next '
                    'to ours, with an explanation of each disagreement.')
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='output folder (default: a new reproduce-<timestamp> folder)')
    p.add_argument('--only', metavar='FIG[,FIG]', default=None,
                   help='only these figures, e.g. --only 12,14 (add "table" for the '
                        'comparison table)')
    p.add_argument('--path', metavar='FILE', default=None,
                   help='path file of Figs. 18-19 (default config/paper_path.yaml)')
    p.set_defaults(run=run)
    return p


def run(args, params):
    """Run ``vibrobot reproduce``."""
    only = None if args.only is None else parse_only(args.only)
    outdir = args.output or time.strftime('reproduce-%Y%m%d-%H%M%S')
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise ValueError(f'-o {outdir}: exists and is not a directory')
    t0 = time.perf_counter()
    try:
        files, _rows = reproduce(params, outdir, only=only, path_file=args.path)
    except OSError as exc:
        raise ValueError(f'-o {outdir}: {exc.strerror or exc}') from None
    print(f'{len(files)} files in {outdir}, {time.perf_counter() - t0:.1f} s')
    return 0
