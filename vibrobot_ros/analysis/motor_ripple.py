"""
Step per cycle with voltage-driven DC motors: the effect of the in-revolution speed ripple.

The cycle solution (:mod:`.cycle`, Eq. 17-39) and the paper's inverse (Sec. 8)
assume constant motor speeds.  A DC motor at constant voltage (Eq. 11) is
not constant within a revolution: the gravity torque of the eccentric mass,
m g r sin(theta) against J = m r^2, ripples the speed by about
(g / r) / omega^2 ~ 0.5 % at 10,000 rpm, and the platform's reaction adds
a little.  The actuation force goes as omega^2, so it ripples twice as
much, in phase with theta, and the net step -- a small difference of large
forward and reverse excursions -- comes out 2-8 % below the constant-speed
x_total at the same mean speed (Table 2 platform, Table 1 motor).  A loop
that only sees revolution-averaged speeds (the driver, at 500 Hz against a
~170 Hz ripple) cannot flatten it.  The angle-locked voltage term
sin_term = (R/k_T) m g r
(:func:`~vibrobot_ros.physics.motor.gravity_compensation_voltage`), which the
driver sends by default and the motor board applies, cancels the gravity
torque: the ratio is then 1 to ~1e-4 where the voltage limit leaves room for
the whole term (at 10,218 rpm, 1.413 V of 1.5 V leave 68 % of it: 0.976).
``gravity_compensation`` below is the driver's gain on that term (0 =
without it).

:class:`DcStepModel` measures that ratio with the physics core (the
simulator's own model), once per primitive at a few speeds across the
locomotion range, and gives step(omega) = ratio(omega) x_total(omega), the
step an open-loop executor should count per revolution at mean speed omega.
"""

import math

import numpy as np

from .critical_speeds import as_platform, omega_c, omega_hop, omega_tip
from .cycle import solve_cycle
from ..physics.motor import gravity_compensation_voltage, voltage_for_speed
from ..physics.simulation import PlatformSimulator

__all__ = ['angle_stop_tail', 'best_stop_phase', 'DRIVER_VOLTAGE_LIMIT', 'DcStepModel',
           'dc_step_ratio', 'stop_tail']

_TWO_PI = 2.0 * math.pi
#: The driver's default voltage limit [V]: the 1.5 V single-cell battery (Sec. 10).
DRIVER_VOLTAGE_LIMIT = 1.5


def _drive(sim, params, signs, omega, gravity_compensation, voltage_limit):
    """
    Set the steady voltages of ``signs * omega`` (Eq. 11) with the driver's angle terms.

    As the driver: the sin term gets what the voltage leaves of the limit.
    """
    volts = np.array([voltage_for_speed(params.motor, s * omega) for s in signs])
    gain = gravity_compensation * gravity_compensation_voltage(params)
    room = np.maximum(voltage_limit - np.abs(volts), 0.0)
    sim.set_voltages(volts, np.where(signs != 0.0, np.minimum(gain, room), 0.0))
    return volts


def dc_step_ratio(params, signs, omega, kind, settle_revolutions=60, revolutions=240,
                  gravity_compensation=0.0, voltage_limit=DRIVER_VOLTAGE_LIMIT):
    """
    Ratio of the mean step with DC motors at constant voltage to the constant-speed step.

    The motors with nonzero ``signs`` (D, E, F) get the voltage whose steady
    speed (Eq. 11) is ``signs * omega``; after ``settle_revolutions`` the
    step per revolution of the reference motor is compared with
    :func:`~.cycle.solve_cycle` at the measured mean speed.  Returns
    (ratio, mean speed [rad/s]).  The motors settle with their time constant
    (about 7 revolutions, Eq. 11), but the step then wanders by +-10 % from one
    20-revolution window to the next (the ripple and the stick-slip cycle beat),
    so the mean needs a long window: 240 revolutions average it to ~0.3 %.
    ``gravity_compensation``: gain on the angle-locked term of the driving
    motors (see the module docstring; 1 = the driver's default), limited to
    what the voltage leaves of ``voltage_limit`` [V] (the driver's).
    """
    signs = np.asarray(signs, dtype=float)
    sim = PlatformSimulator(params)
    _drive(sim, params, signs, omega, gravity_compensation, voltage_limit)
    ref = int(np.flatnonzero(signs)[0])
    sim.set_reference_motor(ref)
    period = _TWO_PI / omega
    sim.advance(settle_revolutions * period)
    pose0, theta0, t0 = sim.pose, sim.motor_angles[ref], sim.t
    sim.advance(revolutions * period)
    pose1, theta1, t1 = sim.pose, sim.motor_angles[ref], sim.t
    revs = abs(theta1 - theta0) / _TWO_PI
    w_mean = abs(theta1 - theta0) / (t1 - t0)
    ideal = abs(solve_cycle(params.platform, w_mean, kind).total)
    if kind == 'translation':
        moved = math.hypot(pose1[0] - pose0[0], pose1[1] - pose0[1])
    else:
        moved = abs(pose1[2] - pose0[2])
    return (moved / revs) / ideal, w_mean


class DcStepModel:
    """
    Step per cycle of a primitive driven by DC motors: ratio(omega) x_total(omega).

    The ratio is measured by :func:`dc_step_ratio` at ``samples`` speeds from
    just above omega_c to ``(1 - margin)`` omega_tip / omega_hop, on first use
    of each primitive (``signs``), and interpolated linearly in between (held
    constant outside).  ``gravity_compensation``, ``voltage_limit``: the
    driver's settings (its defaults; gravity_compensation 0 for a driver or
    board without the angle-locked term).
    """

    def __init__(self, params, margin=0.03, samples=6, gravity_compensation=1.0,
                 voltage_limit=DRIVER_VOLTAGE_LIMIT):
        self._params = params
        self._margin = float(margin)
        self._gravity_compensation = float(gravity_compensation)
        self._voltage_limit = float(voltage_limit)
        self._samples = int(samples)
        self._tables = {}

    def _table(self, signs, kind):
        key = tuple(float(s) for s in signs)
        if key not in self._tables:
            platform = as_platform(self._params)
            top = omega_tip(platform) if kind == 'translation' else omega_hop(platform)
            low = omega_c(platform, kind)
            high = (1.0 - self._margin) * top
            # Close to omega_c the step vanishes and the ratio is ill-conditioned.
            speeds = np.linspace(low + 0.25 * (high - low), high, self._samples)
            rows = sorted(dc_step_ratio(self._params, signs, w, kind,
                                        gravity_compensation=self._gravity_compensation,
                                        voltage_limit=self._voltage_limit)[::-1]
                          for w in speeds)
            self._tables[key] = (np.array([r[0] for r in rows]),
                                 np.array([r[1] for r in rows]))
        return self._tables[key]

    def ratio(self, signs, kind, omega):
        """Measured ratio at |omega| [rad/s] for the primitive ``signs``."""
        w, r = self._table(signs, kind)
        return float(np.interp(abs(omega), w, r))

    def step(self, signs, kind, omega):
        """Step per cycle [m or rad, >= 0] at mean speed |omega| with DC motors."""
        ideal = abs(solve_cycle(self._params.platform, omega, kind).total)
        return 0.0 if ideal == 0.0 else ideal * self.ratio(signs, kind, omega)


def _motion(kind, pose0, pose1):
    """Distance (translation) or |rotation| (rotation) from pose0 to pose1 [m or rad]."""
    if kind == 'translation':
        return math.hypot(pose1[0] - pose0[0], pose1[1] - pose0[1])
    return abs(pose1[2] - pose0[2])


def stop_tail(params, signs, kind, omega, ramp_rate, latency, settle_revolutions=60,
              gravity_compensation=0.0, voltage_limit=DRIVER_VOLTAGE_LIMIT):
    """
    Motion [m or rad] after a stop command, with DC motors at steady speed ``omega``.

    The motors run at the steady voltages of ``signs * omega`` (Eq. 11); the
    stop takes effect after ``latency`` [s] and ramps every voltage to 0 at
    ``ramp_rate`` [V/s] (the driver's ramp limit), until every motor stopped.
    Returns the distance (translation) or |rotation| covered from the stop
    command on: what an open-loop executor must end early by.  The driver's
    angle terms (``gravity_compensation``) ramp down with the voltages.
    """
    signs = np.asarray(signs, dtype=float)
    sim = PlatformSimulator(params)
    volts = _drive(sim, params, signs, omega, gravity_compensation, voltage_limit)
    terms = sim.angle_terms[0]
    sim.set_reference_motor(int(np.flatnonzero(signs)[0]))
    sim.advance(settle_revolutions * _TWO_PI / omega)
    pose0 = sim.pose
    if latency > 0.0:
        sim.advance(latency)
    dt = 5e-4
    for _ in range(4000):   # at most 2 s
        volts = np.sign(volts) * np.maximum(np.abs(volts) - ramp_rate * dt, 0.0)
        terms = np.maximum(terms - ramp_rate * dt, 0.0)
        sim.set_voltages(volts, terms)
        sim.advance(dt)
        if not np.any(volts) and np.all(np.abs(sim.motor_speeds) < 1.0):
            break
    return _motion(kind, pose0, sim.pose)


def angle_stop_tail(params, signs, kind, omega, stop_phase=0.0, settle_revolutions=60,
                    gravity_compensation=0.0, voltage_limit=DRIVER_VOLTAGE_LIMIT):
    """
    Motion [m or rad] after an angle stop at ``stop_phase``, DC motors at steady ``omega``.

    As :func:`stop_tail`, but the motors are cut to 0 V at once (MotorCommand's
    angle stop, :mod:`vibrobot_ros.control.angle_stop`) when the reference
    motor (the first that runs) reaches ``stop_phase`` [rad] mod 2 pi in its
    sense of rotation.  The motion after such a cut depends on the phase: with
    Table 1 it is 0-0.4 steps near phase 0 (eccentric masses at their lowest
    point, the legs pressed hardest) and up to ~40 steps elsewhere, where the
    braking torque makes the legs slip.
    """
    signs = np.asarray(signs, dtype=float)
    sim = PlatformSimulator(params)
    _drive(sim, params, signs, omega, gravity_compensation, voltage_limit)
    ref = int(np.flatnonzero(signs)[0])
    sense = int(np.sign(signs[ref]))
    sim.set_reference_motor(ref)
    sim.advance(settle_revolutions * _TWO_PI / omega)
    ahead = sense * sim.motor_angles[ref] + _TWO_PI    # at least a revolution ahead
    target = ahead + (stop_phase - ahead) % _TWO_PI
    sim.set_angle_stop(sense, ref, sense * target)
    sim.advance(4.0 * _TWO_PI / omega)
    _, pose0 = sim.angle_stop_latch
    for _ in range(40):   # at most 2 s
        sim.advance(0.05)
        if np.all(sim.motor_speeds == 0.0):
            break
    return _motion(kind, pose0, sim.pose)


def best_stop_phase(params, signs, kind, omega, phases=16, gravity_compensation=0.0,
                    voltage_limit=DRIVER_VOLTAGE_LIMIT):
    """
    Return ``(phase, tail)``: the stop phase [rad] whose cut moves the platform least.

    :func:`angle_stop_tail` at ``phases`` phases over a revolution; the phase
    chosen has the smallest largest tail of itself and its two neighbours (a
    cut a little off the phase, the partner motors' phase error, moves the
    platform little too); ``tail`` [m or rad] is its own.
    """
    grid = [-math.pi + _TWO_PI * k / phases for k in range(phases)]
    tails = [angle_stop_tail(params, signs, kind, omega, ph,
                             gravity_compensation=gravity_compensation,
                             voltage_limit=voltage_limit) for ph in grid]
    worst = [max(tails[k - 1], tails[k], tails[(k + 1) % phases]) for k in range(phases)]
    k = int(np.argmin(worst))
    return grid[k], tails[k]
