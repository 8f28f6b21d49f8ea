"""
The counted steps of a block's first revolutions from rest, through the driver's loop.

An angle stop (:mod:`vibrobot_ros.control.angle_stop`) must be known some
revolutions before the motors get there (a changed stop must reach them
first), and a short block ends within its spin-up: ~0.2 s through the
driver (its ramp limit, then its speed loop settling), 20-30 revolutions
that make almost no step, after which the speed may settle from above, where
the steps are larger (the step is steep in the speed).  No simple law fits
both; :func:`spin_up_profile` runs the driver's own controller
(:class:`~vibrobot_ros.control.motor_controller.MotorController`) against the
physics core (:class:`~vibrobot_ros.physics.simulation.PlatformSimulator`)
from rest and returns, for each revolution of the reference motor, the step
the executor counts for it (the model step at the revolution's mean speed),
so the executor can predict the revolutions a block still needs, and the
motion the platform really makes in each: the model's constant-speed step is
exact at a steady speed (to ~1e-4 through the driver) but not while the
motors accelerate, when the tangential force of the eccentric masses makes
the platform creep *back* (Table 1 translation at 10,275 rpm: about -1 um,
1.4 steps, over the spin-up).  The executor adds that difference to the
length a block from rest must count.
"""

from dataclasses import dataclass
import math

import numpy as np

from .motor_controller import ControllerConfig, MotorController
from ..physics.simulation import PlatformSimulator

__all__ = ['spin_up_profile', 'SpinUpProfile']

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class SpinUpProfile:
    """Revolutions of a block from rest: counted steps and the motion they really make."""

    counted: np.ndarray    # the executor's count of each revolution [m or rad]
    moved: np.ndarray      # the platform's motion in it, along the block's motion [m or rad]
    speeds: np.ndarray     # its mean speed [rad/s, > 0]

    def position(self, speed):
        """
        Index of the revolution a spin-up at ``speed`` [rad/s] has reached (len: done).

        The first revolution at least that fast: until the motors first reach
        their speed a spin-up is placed by its speed, not by its revolutions,
        because the synchronous start before it lasts as long as the motors'
        phases take to come in step.  (After that the speed settles, over
        and under it: the caller counts revolutions from :meth:`position` of
        the planned speed on.)
        """
        faster = np.flatnonzero(self.speeds >= speed * (1.0 - 1e-3))
        return int(faster[0]) if faster.size else len(self.speeds)

    @property
    def excess(self):
        """How much more the count says than the platform moved over the profile."""
        return float(np.sum(self.counted) - np.sum(self.moved))


def spin_up_profile(params, motor_omegas, step_of, kind, config=None, control_period=2e-3,
                    sample_period=1e-3, settle_revolutions=10, duration=1.0):
    """
    Return the :class:`SpinUpProfile` of a block from rest.

    ``kind``: 'translation' or 'rotation' (the motion measured: along the
    direction of the steady motion, or the rotation in its sense).

    ``motor_omegas``: the block's speeds (3,) [rad/s]; the reference motor is
    the first that runs.  ``step_of(omega)``: the counted step at mean speed
    ``omega``.  ``config``: the driver's
    :class:`~vibrobot_ros.control.motor_controller.ControllerConfig`
    (default: its defaults).  The controller runs every ``control_period``
    with the measured angles and speeds (no latency); the profile ends once
    ``settle_revolutions`` revolutions in a row are within 0.1 % of the planned
    speed, or after ``duration`` [s].
    """
    omegas = np.asarray(motor_omegas, dtype=float)
    ref = int(np.flatnonzero(omegas)[0])
    sense = math.copysign(1.0, omegas[ref])
    w_plan = float(np.max(np.abs(omegas)))
    sim = PlatformSimulator(params)
    sim.set_voltages((0.0, 0.0, 0.0))
    ctl = MotorController(params, config or ControllerConfig())
    ctl.command_omega(omegas, t=0.0)
    sim.set_reference_motor(ref)
    steps, speeds, settled = [], [], 0
    t, rev_t, angle0 = 0.0, 0.0, sense * sim.motor_angles[ref]
    substeps = max(1, int(round(control_period / sample_period)))
    while t < duration and settled < settle_revolutions:
        ctl.command_omega(omegas, t=t)     # as the planner repeats it (no watchdog stop)
        volts = ctl.update(t, sim.motor_angles, sim.motor_speeds)
        sim.set_voltages(volts, *ctl.angle_terms)
        for _ in range(substeps):
            before = sense * sim.motor_angles[ref] - angle0
            sim.advance_to(t + sample_period)
            t += sample_period
            after = sense * sim.motor_angles[ref] - angle0
            target = _TWO_PI * (len(steps) + 1)
            if after >= target > before:
                t_end = t - sample_period * (after - target) / (after - before)
                w_rev = _TWO_PI / (t_end - rev_t)
                rev_t = t_end
                steps.append(float(step_of(w_rev)))
                speeds.append(w_rev)
                settled = settled + 1 if abs(w_rev - w_plan) <= 1e-3 * w_plan else 0
    poses = np.vstack([np.zeros((1, 3)), sim.cycles[:len(steps), 1:4]])
    delta = np.diff(poses, axis=0)
    if kind == 'translation':
        last = delta[-min(len(delta), settle_revolutions):, :2].sum(axis=0)
        unit = last / max(float(np.hypot(*last)), 1e-300)
        moved = delta[:, :2] @ unit
    else:
        moved = delta[:, 2] * math.copysign(1.0, float(delta[-min(len(delta), 5):, 2].sum()))
    return SpinUpProfile(counted=np.array(steps), moved=moved, speeds=np.array(speeds))
