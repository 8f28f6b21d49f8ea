#!/usr/bin/env python3
"""
Benchmark of the 3-DOF platform simulation: speed and accuracy.

Prints, for pure D/F translation at 10,218 rpm (the paper's Sec. 7.2 speed):

* simulated seconds per wall-clock second on one core (numba kernels are
  single-threaded), for ideal motor speeds and for the DC motor model driven
  by the voltage whose steady speed is 10,218 rpm: the best of ``--repeat``
  runs, and the same per second of process CPU time (on a shared machine the
  wall-clock figure also counts the time other processes hold the core);
* the mean net step per cycle against the analytic x_total(omega) of
  vibrobot_ros.analysis (ideal speeds: same omega; motor model: against
  x_total at the run's mean motor speed -- the m g r sin(theta) torque ripples
  the speed by ~1 %, so the two need not agree to 0.1 %).

Usage: ``.venv/bin/python benchmarks/bench_simulation.py [--duration S] [--spc N ...]
[--repeat N]``.
Targets for the physics-core issue: >= 100x real time with <= 0.1 % step
error at 10,218 rpm.
"""

import argparse
import math
import time

import numpy as np

from vibrobot_ros.analysis import x_total
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, voltage_for_speed
from vibrobot_ros.physics.simulation import PlatformSimulator, warm_up

RPM = 2.0 * math.pi / 60.0


def run_case(params, spc, duration, voltage, compensation=0.0):
    """
    Return (real-time factor, CPU-time factor, mean step, mean motor speed, event counts).

    ``compensation``: the angle-locked sin(theta) voltage of the driven motors [V].
    """
    w = 10218.0 * RPM
    sim = PlatformSimulator(params, steps_per_cycle=spc)
    if voltage:
        V = voltage_for_speed(params.motor, w)
        sim.set_voltages((-V, 0.0, V), (compensation, 0.0, compensation))
    else:
        sim.set_motor_speeds((-w, 0.0, w))
    sim.set_reference_motor(2)
    settle = 0.3 if voltage else 0.02      # motor time constant ~40 ms
    sim.advance_to(settle)
    n0 = len(sim.cycles)
    theta0 = sim.motor_angles[2]
    t0 = time.perf_counter()
    c0 = time.process_time()
    sim.advance_to(settle + duration)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    cyc = sim.cycles[n0:]
    steps = np.diff(cyc[:, 1])
    mean_speed = (sim.motor_angles[2] - theta0) / duration
    return duration / wall, duration / cpu, float(steps.mean()), mean_speed, sim.event_counts


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, default=2.0, help='simulated seconds per case')
    parser.add_argument('--spc', type=int, nargs='+', default=[16, 24, 32, 64],
                        help='integration steps per motor revolution')
    parser.add_argument('--repeat', type=int, default=3,
                        help='runs per case; the fastest is reported (the results are identical)')
    args = parser.parse_args()
    params = load_params()
    warm_up()
    print('3-DOF platform, D/F translation at 10,218 rpm, Table 2 parameters; '
          f'{args.duration:g} s simulated per case, one core')
    print(f'{"input":<12}{"steps/rev":>10}{"x real time":>13}{"(cpu)":>8}{"step [um]":>12}'
          f'{"x_total [um]":>14}{"step error":>12}   events per cycle')
    # motor model: plain voltages (the speed ripples within a revolution), and with the
    # driver's gravity compensation, in full (needs 1.54 V) and as the 1.5 V limit leaves it
    vg = gravity_compensation_voltage(params)
    room = 1.5 - voltage_for_speed(params.motor, 10218.0 * RPM)
    cases = [('ideal speed', False, 0.0), ('motor model', True, 0.0),
             ('+ comp.', True, vg), ('+ comp. 1.5V', True, min(vg, room))]
    for label, voltage, comp in cases:
        for spc in args.spc:
            runs = [run_case(params, spc, args.duration, voltage, comp)
                    for _ in range(max(1, args.repeat))]
            rtf = max(r[0] for r in runs)
            cpu = max(r[1] for r in runs)
            _r, _c, step, speed, events = runs[0]
            ref = x_total(params.platform, speed)
            cycles = speed * args.duration / (2 * math.pi)
            per = ', '.join(f'{k} {v / cycles:.2f}' for k, v in sorted(events.items())
                            if not k.startswith('motor'))
            print(f'{label:<12}{spc:>10}{rtf:>13.1f}{cpu:>8.1f}{step * 1e6:>12.6f}'
                  f'{ref * 1e6:>14.6f}{(step - ref) / ref:>12.2e}   {per}')


if __name__ == '__main__':
    main()
