#!/usr/bin/env python3
"""
Benchmark of the open-loop inverse omega = f^-1(step) (Sec. 8, Eq. 41).

Prints, for pure translation and pure rotation with the Table 2 platform,
the wall-clock time per ``analysis.inverse_step`` call (Newton-Raphson on
the four equations plus the forward check by ``cycle.solve_cycle``), the
Newton iterations (min / mean / max) and the worst relative residual of the
forward check, over steps spread across the feasible range (0, step_max].
The look-up table is built once per platform before timing (its build time
is printed separately).

Usage: ``.venv/bin/python benchmarks/bench_inverse.py [--solves N]``.
Target for the planner issue: <= 1 ms per solve.
"""

import argparse
import time

import numpy as np

from vibrobot_ros.analysis import inverse as inv
from vibrobot_ros.analysis import inverse_step, locomotion_range
from vibrobot_ros.params import load_params


def main():
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--solves', type=int, default=2000, help='solves per kind')
    args = parser.parse_args()
    platform = load_params().platform
    for kind in ('translation', 'rotation'):
        inv._table.cache_clear()
        t0 = time.perf_counter()
        rng = locomotion_range(platform, kind)
        build = time.perf_counter() - t0
        fractions = np.concatenate([np.linspace(0.0, 1.0, args.solves // 2 + 1)[1:],
                                    np.logspace(-4, 0, args.solves - args.solves // 2)])
        steps = fractions * rng.step_max
        t0, c0 = time.perf_counter(), time.process_time()
        sols = [inverse_step(platform, s, kind) for s in steps]
        per_solve = (time.perf_counter() - t0) / len(steps)
        cpu = (time.process_time() - c0) / len(steps)
        its = np.array([s.iterations for s in sols])
        top = [abs(s.residual) for s, f in zip(sols, fractions) if f >= 1e-2]
        unit, scale = ('um', 1e6) if kind == 'translation' else ('mrad', 1e3)
        print(f'{kind}: range (0, {rng.step_max * scale:.6g}] {unit}; table build '
              f'{build * 1e3:.1f} ms (incl. omega_tip on first use)')
        print(f'  {len(steps)} solves: {per_solve * 1e6:.1f} us wall, {cpu * 1e6:.1f} us CPU per '
              'solve (target <= 1000 us)')
        print(f'  Newton iterations: min {its.min()}, mean {its.mean():.2f}, max {its.max()}')
        print(f'  worst |forward/target - 1| for steps >= 1e-2 step_max: {max(top):.2e} '
              f'(target 1e-12); over all: {max(abs(s.residual) for s in sols):.2e}')


if __name__ == '__main__':
    main()
