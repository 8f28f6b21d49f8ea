"""
``vibrobot study FILE.yaml``: a parameter sweep or Monte Carlo study (no ROS).

The study file (:mod:`vibrobot_ros.study.spec`) names what varies, what is
computed and which runs are feasible.  The runs execute as Dask tasks: on a
``LocalCluster`` of ``--workers`` processes (one thread each, on 127.0.0.1,
no dashboard) or on an existing cluster (``--scheduler tcp://HOST:8786``).
Rows stream into ``DIR/results.csv`` as runs finish; ``--resume`` continues
an interrupted study in the same folder.  At the end ``DIR/report.md`` with
the plots (``DIR/plots/``) and the statements of the study file judged on the
table (``DIR/statements.json``).

``--config`` replaces the study file's base parameter file and ``--set``
adds to its ``set:`` (the command line wins).  Ctrl-C or SIGTERM stops the
study with status 130; the finished rows stay in the table.
"""

import os
import signal
import sys
import time

from ..study import load_study, run_study, write_report

__all__ = ['add_parser', 'run']


def add_parser(subparsers, common):
    """Register ``vibrobot study``."""
    p = subparsers.add_parser(
        'study', parents=[common],
        help='parameter sweeps and Monte Carlo studies, local or on a Dask cluster',
        description='Run a design study: the quantities of a study file (critical speeds, '
                    'step range, speed, resolution, simulated steps, path errors) over a '
                    'grid or Monte Carlo samples of platform parameters, as Dask tasks; '
                    'rows stream into DIR/results.csv; DIR/report.md has the plots and '
                    "judges the study's statements on the table.",
        epilog='Examples: config/studies/sec6_a_h_o.yaml (Sec. 6: a and h_o), '
               'config/studies/mu_sweep.yaml, config/studies/closed_loop_monte_carlo.yaml. '
               'A cluster: `dask scheduler --host HOST` on one machine, `dask worker '
               'tcp://HOST:8786 --nthreads 1` on each, then --scheduler tcp://HOST:8786.')
    p.add_argument('study', metavar='FILE.yaml', help='the study file')
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='output folder (default: a new study-<name>-<timestamp> folder); '
                        'must be new or empty unless --resume')
    p.add_argument('--workers', type=int, default=None, metavar='N',
                   help='local worker processes (default: the number of CPUs); not with '
                        '--scheduler')
    p.add_argument('--scheduler', metavar='ADDRESS', default=None,
                   help='run on an existing Dask cluster, e.g. tcp://host:8786')
    p.add_argument('--resume', action='store_true',
                   help='continue the study in -o DIR: finished runs are kept, the rest run')
    p.add_argument('--max-runs', type=int, default=None, metavar='N',
                   help='compute at most N runs now (the rest with --resume later)')
    p.add_argument('--no-report', action='store_true', help='only the table, no plots/report')
    p.set_defaults(run=run)
    return p


def _check_args(args):
    if args.workers is not None and args.scheduler:
        raise ValueError('--workers and --scheduler exclude each other (the cluster has its '
                         'own workers)')
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ValueError(f'--workers {args.workers}: must be in 1-256')
    if args.max_runs is not None and args.max_runs < 1:
        raise ValueError(f'--max-runs {args.max_runs}: must be >= 1')
    if args.scheduler is not None and '://' not in args.scheduler:
        raise ValueError(f'--scheduler {args.scheduler!r}: give an address such as '
                         'tcp://host:8786')
    if args.resume and not args.output:
        raise ValueError('--resume needs -o DIR, the folder of the study to continue')


def _terminate(signum, frame):
    raise KeyboardInterrupt


def run(args, params):
    """Run ``vibrobot study``."""
    _check_args(args)
    try:
        with open(args.study, encoding='utf-8') as f:
            text = f.read()
    except OSError as exc:
        raise ValueError(f'{args.study}: cannot read the study file: {exc.strerror}') from None
    spec = load_study(args.study, config=args.config, overrides=args.overrides)
    outdir = args.output or time.strftime(f'study-{spec.name}-%Y%m%d-%H%M%S')
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise ValueError(f'-o {outdir}: exists and is not a directory')
    if args.resume:
        if not os.path.isfile(os.path.join(outdir, 'study.json')):
            raise ValueError(f'--resume: {outdir} holds no study (no study.json)')
    elif os.path.isdir(outdir) and os.listdir(outdir):
        raise ValueError(f'-o {outdir}: the folder is not empty; use --resume to continue '
                         'the study in it, or a new folder')
    workers = args.workers or (os.cpu_count() or 1)
    where = args.scheduler or f'{workers} local worker process{"es" if workers > 1 else ""}'
    print(f'study {spec.name}: {spec.run_count} runs ({spec.mode.replace("_", " ")}), '
          f'{len(spec.columns())} columns, on {where} -> {outdir}', file=sys.stderr)
    previous = signal.signal(signal.SIGTERM, _terminate)   # SIGTERM ends it as Ctrl-C does
    try:
        summary = run_study(spec, outdir, workers=workers, scheduler=args.scheduler,
                            resume=args.resume, max_runs=args.max_runs, study_text=text)
    except KeyboardInterrupt:
        print(f'vibrobot study: interrupted; finished rows are in '
              f'{os.path.join(outdir, "results.csv")} (continue with --resume -o {outdir})',
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f'{summary["done"]} of {summary["total"]} runs in {summary["table"]} '
          f'({summary["new"]} now in {summary["wall_s"]:.1f} s with the start of the workers, '
          f'{summary["steady_rate"]:.2f} runs/s after it; {summary["failed"]} failed)')
    if not args.no_report:
        report, statements = write_report(spec, outdir, summary)
        for s in statements:
            verdict = {True: 'holds', False: 'DOES NOT HOLD', None: 'undecided'}[s['holds']]
            print(f'  [{verdict}] {s["text"]} ({s["source"]}): {s["detail"]}')
        print(f'report: {report}')
    if not summary['complete']:
        print(f'vibrobot study: {summary["total"] - summary["done"]} runs left; continue '
              f'with --resume -o {outdir}', file=sys.stderr)
        return 1
    return 0
