#!/usr/bin/env python3
"""
Benchmark of the open-loop stop accuracy against the command latency (no ROS).

Runs the planner's step executor (``control/step_executor.py``, with the
planner's models: the DC step model, the cut model of ``analysis/motor_ripple``
and the spin-up profile of ``control/spin_up.py``), the driver's
``MotorController`` at 500 Hz and the physics core at 1 kHz samples, with
the executor's commands reaching the driver ``--latency`` seconds late (its
angle stops too; the board, here the core, applies a stop at the angle
itself).  Prints, per segment of the short test path and per latency, what a
block achieved against its target, with angle stops and with zero commands
(the tail estimate knowing the latency exactly, which a real, varying
latency does not allow).

Usage: ``.venv/bin/python benchmarks/bench_stops.py [--latency 0 0.05 0.12]``.
"""

import argparse
import math


from vibrobot_ros.analysis.critical_speeds import omega_sl
from vibrobot_ros.analysis.motor_ripple import best_stop_phase, DcStepModel, stop_tail
from vibrobot_ros.control.angle_stop import AngleStop
from vibrobot_ros.control.motor_controller import ControllerConfig, MotorController
from vibrobot_ros.control.spin_up import spin_up_profile
from vibrobot_ros.control.step_executor import StepExecutor
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.simulation import PlatformSimulator
from vibrobot_ros.planning import plan_path, Segment

SEGMENTS = (('translate 100 um', Segment(kind='translate', distance=100e-6, direction=0.0)),
            ('rotate 2 mrad, 0.1 mrad steps', Segment(kind='rotate', angle=2e-3,
                                                      step_size=1e-4)),
            ('translate 35 um, 0.7 um steps', Segment(kind='translate', distance=35e-6,
                                                      direction=0.0, step_size=0.7e-6)))


class Models:
    """The planner node's models of one platform (memoised per block)."""

    def __init__(self, params):
        self.params = params
        self.dc = DcStepModel(params, 0.04, gravity_compensation=1.0, voltage_limit=1.5)
        self._cut, self._profile = {}, {}

    def step_of(self, primitive, omega):
        return self.dc.step(primitive.signs, primitive.kind, omega)

    def cut(self, block):
        key = (block.primitive.name, round(block.omega, -1))
        if key not in self._cut:
            phase, tail = best_stop_phase(self.params, block.primitive.signs,
                                          block.primitive.kind, block.omega,
                                          gravity_compensation=1.0)
            self._cut[key] = (phase, tail / self.step_of(block.primitive, block.omega))
        return self._cut[key]

    def tail_of(self, latency):
        def tail(block, omega, angle_stop=False):
            if angle_stop:
                return self.cut(block)[1] * self.step_of(block.primitive, omega)
            return stop_tail(self.params, block.primitive.signs, block.primitive.kind,
                             block.omega, 20.0, latency, gravity_compensation=1.0)
        return tail

    def profile(self, block):
        key = (block.primitive.name, round(block.omega, -1))
        if key not in self._profile:
            self._profile[key] = spin_up_profile(
                self.params, block.motor_omegas, lambda w: self.step_of(block.primitive, w),
                block.primitive.kind, ControllerConfig(gravity_compensation=1.0))
        return self._profile[key]


def run(models, segment, latency, angle_stops):
    """Return the motion [m or rad] of one segment from rest."""
    p = models.params
    plan = plan_path(p, [segment], margin=0.04)
    stop_speed = 0.02 * min(omega_sl(p.platform, 'translation'),
                            omega_sl(p.platform, 'rotation'))
    ex = StepExecutor(models.step_of, stop_speed, tail_of=models.tail_of(latency),
                      angle_stops=angle_stops, stop_phase=lambda b: models.cut(b)[0],
                      profile_of=models.profile)
    sim = PlatformSimulator(p)
    sim.set_voltages((0.0, 0.0, 0.0))
    ctl = MotorController(p, ControllerConfig(gravity_compensation=1.0))
    board = AngleStop()
    ex.start(list(plan.blocks))
    queue, t, k = [], 0.0, 0
    while ex.active and t < 10.0:
        queue.append((t + latency, ex.command(), ex.stop_spec()))
        if k % 2 == 0:                       # the driver at 500 Hz
            while queue and queue[0][0] <= t + 1e-12:
                _, command, stop = queue.pop(0)
                if board.set(stop):
                    ctl.stop()
                else:
                    ctl.command_omega(command, t=t)
            volts = ctl.update(t, sim.motor_angles, sim.motor_speeds)
            sim.set_angle_stop(*(board.spec or (0,)))
            sim.set_voltages(volts, *ctl.angle_terms)
        sim.advance_to(t + 1e-3)
        t += 1e-3
        k += 1
        if board.update(sim.motor_angles):
            ctl.stop()
        ex.update(t, sim.motor_angles, sim.motor_speeds)
    sim.advance(0.3)
    pose = sim.pose
    return math.hypot(pose[0], pose[1]) if segment.kind == 'translate' else abs(pose[2])


def main():
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--latency', type=float, nargs='+', default=[0.0, 0.05, 0.12],
                        help='command latencies [s]')
    args = parser.parse_args()
    models = Models(load_params())
    print(f'{"segment":32s} {"latency":>8s} {"angle stops":>12s} {"zero commands":>14s}')
    for name, segment in SEGMENTS:
        target = segment.distance if segment.kind == 'translate' else abs(segment.angle)
        for latency in args.latency:
            ratios = [run(models, segment, latency, on) / target for on in (True, False)]
            print(f'{name:32s} {latency * 1e3:6.0f} ms {ratios[0]:12.4f} {ratios[1]:14.4f}')
    print('(achieved / target; zero commands: the tail estimate knows the latency exactly)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
