"""
Sampled runs of the 3-DOF simulator for the figures of Sec. 7-8.

``trace`` drives :class:`~vibrobot_ros.physics.simulation.PlatformSimulator`
with ideal motor speeds (the input of the paper's examples) and records,
at every sample, the pose, twist, mass angles, leg normal and friction
forces and the motion state.  The acceleration is Newton's law on the
reported forces, a = (sum of motor forces + sum of leg friction) / (M + 3m)
and psi'' = (motor moment + friction moment) / (I_zz + 3m(2aH)^2), so it
is exact at the samples (no differencing across the stick-slip kinks).
"""

from dataclasses import dataclass
import math

import numpy as np

from ..physics.model import leg_positions
from ..physics.simulation import PlatformSimulator, warm_up

__all__ = ['Trace', 'period', 'trace']


def period(omega):
    """One revolution at motor speed ``omega`` [rad/s] -> [s]."""
    return 2.0 * math.pi / abs(omega)


@dataclass
class Trace:
    """Samples of one run (SI units, odom frame unless noted)."""

    t: np.ndarray            # (n,)
    pose: np.ndarray         # (n, 3) x, y, psi
    twist: np.ndarray        # (n, 3) vx, vy, wz
    accel: np.ndarray        # (n, 3) ax, ay, psi''
    theta: np.ndarray        # (n, 3) mass angles of D, E, F
    omega: np.ndarray        # (n, 3) motor speeds
    normal: np.ndarray       # (n, 3) leg normal forces A, B, C
    friction: np.ndarray     # (n, 3, 2) leg friction on the base, base_link frame
    state: list              # (n,) motion state names
    events: list             # (t, kind, index)
    cycles: np.ndarray       # (k, 4) t, x, y, psi at every revolution of the reference motor


def _motor_wrench(platform, theta, omega, alpha, tangents):
    """Planar wrench (Fx, Fy, Mz) in base_link of the eccentric masses (Eq. 6/40)."""
    s = platform.m * platform.r * (omega ** 2 * np.sin(theta) - alpha * np.cos(theta))
    f = (s[:, None] * tangents).sum(axis=0)
    return f[0], f[1], platform.motor_radius * s.sum()


def trace(params, omega, duration, samples_per_cycle=256, phases=(0.0, 0.0, 0.0),
          reference_motor=None, steps_per_cycle=24):
    """
    Run from rest at constant ideal motor speeds ``omega`` (D, E, F) [rad/s].

    Samples ``samples_per_cycle`` times per revolution of the fastest motor
    for ``duration`` seconds; ``phases`` are the initial mass angles [rad].
    """
    omega = np.asarray(omega, dtype=float)
    wmax = float(np.max(np.abs(omega)))
    if wmax <= 0.0:
        raise ValueError('at least one motor must spin')
    ref = int(np.argmax(np.abs(omega))) if reference_motor is None else reference_motor
    p = params.platform
    warm_up()
    sim = PlatformSimulator(params, steps_per_cycle=steps_per_cycle)
    sim.reset(phases=phases)
    sim.set_motor_speeds(omega)
    sim.set_reference_motor(ref)
    dt = period(wmax) / samples_per_cycle
    times = np.arange(int(math.floor(duration / dt + 1e-9)) + 1) * dt
    n = len(times)
    out = {k: np.zeros((n, 3)) for k in ('pose', 'twist', 'accel', 'theta', 'omega', 'normal')}
    friction = np.zeros((n, 3, 2))
    states = []
    phi = np.radians([60.0, 180.0, -60.0])
    tangents = np.column_stack([-np.sin(phi), np.cos(phi)])
    legs = leg_positions(p)
    zero = np.zeros(3)
    for k, t in enumerate(times):
        sim.advance_to(t)
        rep = sim.leg_forces()
        pose, th, om = sim.pose, sim.motor_angles, sim.motor_speeds
        fx, fy, mz = _motor_wrench(p, th, om, zero, tangents)
        fr = rep.friction
        fx += fr[:, 0].sum()
        fy += fr[:, 1].sum()
        mz += float(np.sum(legs[:, 0] * fr[:, 1] - legs[:, 1] * fr[:, 0]))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        if rep.state == 'stuck':
            acc = (0.0, 0.0, 0.0)
        else:
            acc = ((c * fx - s * fy) / p.horizontal_inertia,
                   (s * fx + c * fy) / p.horizontal_inertia, mz / p.rotational_inertia)
        out['pose'][k] = pose
        out['twist'][k] = sim.twist
        out['accel'][k] = acc
        out['theta'][k] = th
        out['omega'][k] = om
        out['normal'][k] = rep.normal
        friction[k] = fr
        states.append(rep.state)
    return Trace(t=times, friction=friction, state=states, events=sim.pop_events(),
                 cycles=sim.cycles, **out)
