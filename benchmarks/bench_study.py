#!/usr/bin/env python3
"""
Benchmark of ``vibrobot study``: runs per second with 1 and 2 Dask workers.

Runs the Sec. 6 example (``config/studies/sec6_a_h_o.yaml``: 91 runs of the
analytic quantities and two short simulations each) on a ``LocalCluster`` of
1 and of 2 worker processes (one thread each), into fresh temporary folders,
and prints for each the wall time with the workers' start, the steady rate
(runs per second after the first run arrived) and the scaling of 2 workers
over 1.  It also checks that both tables are the same, byte for byte.

Usage: ``.venv/bin/python benchmarks/bench_study.py [--study FILE] [--workers 1,2]``.
The figures depend on the host and on what else runs on it (2 cores here).
"""

import argparse
import os
import tempfile

from vibrobot_ros.study import load_study, run_study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main():
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--study', default=os.path.join(ROOT, 'config', 'studies',
                                                        'sec6_a_h_o.yaml'))
    parser.add_argument('--workers', default='1,2', help='comma-separated worker counts')
    args = parser.parse_args()
    spec = load_study(args.study)
    counts = [int(w) for w in args.workers.split(',')]
    print(f'study {spec.name}: {spec.run_count} runs, {len(spec.columns())} columns; '
          f'{os.cpu_count()} CPUs')
    print(f'{"workers":>7}  {"wall [s]":>8}  {"runs/s (all)":>12}  {"runs/s (steady)":>15}')
    rates, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            out = os.path.join(tmp, f'w{n}')
            with open(os.devnull, 'w') as quiet:
                summary = run_study(spec, out, workers=n, progress_stream=quiet)
            rates[n] = summary['steady_rate']
            with open(summary['table'], encoding='utf-8') as f:
                tables[n] = f.read()
            print(f'{n:>7}  {summary["wall_s"]:>8.1f}  {summary["rate"]:>12.2f}  '
                  f'{summary["steady_rate"]:>15.2f}')
    base = counts[0]
    for n in counts[1:]:
        print(f'scaling {n} vs {base} workers: {rates[n] / rates[base]:.2f}x '
              f'(steady rate); tables {"identical" if tables[n] == tables[base] else "DIFFER"}')


if __name__ == '__main__':
    main()
