"""
The data behind each reproduced figure, computed from the physics core (no ROS).

:class:`Reproduction` computes every data set once (cached) for a
parameter set, so the figures and the comparison table share the runs.
Speeds, senses and durations are those of the paper's Sec. 7.2 and Sec. 8:

* Fig. 2: the exact 1-DOF model of Sec. 2 (:mod:`.one_dof`).
* Fig. 7: actuation force and Coulomb level of the D/F translation over
  one cycle at 9400 rpm, and at omega_sl (Eq. 15), where they touch.
* Fig. 12-13: D = -9400 rpm, F = +9400 rpm (closed orbit), with the
  characteristic angles of ``analysis.cycle.solve_cycle``.
* Fig. 14: D = +10,218 rpm, E = -10,218 rpm (translation at 120 deg).
* Fig. 15: D = E = F = 9740 rpm (rotation).
* Fig. 16: D = -10,218 rpm, F = +10,218 rpm, D's mass 5 deg ahead (the
  paper does not give the speed of this example; 10,218 rpm is that of its
  other translation example).
* Fig. 17: D/F translation driven by voltage through the DC motor model
  (Eq. 10-11): the feed-forward voltage of Eq. 11 (cycle-averaged, i.e.
  without the m g r sin(theta) term) for a speed rising linearly from 0 to
  10,000 rpm in 0.52 s, held 0.6 s, falling to 0 in 0.52 s (Sec. 7.2),
  updated every :data:`VOLTAGE_UPDATE_S`.
* Fig. 18-19: the Sec. 8 path, planned by ``vibrobot_ros.planning`` when
  that package is installed (see :meth:`Reproduction.path`).
"""

import functools
import math
import os

import numpy as np
from scipy.optimize import brentq

from .one_dof import OneDof
from .runs import period, trace
from ..analysis import (
    omega_c, omega_hop, omega_sl, omega_tip, psi_total, reduced_problem, rpm_to_rad_s,
    solve_cycle, x_total,
)
from ..physics.motor import voltage_for_speed
from ..physics.simulation import PlatformSimulator, simulate, warm_up

__all__ = ['PATH_FILE', 'Reproduction', 'VOLTAGE_UPDATE_S', 'find_path_file', 'inverse_step']

CLOSED_ORBIT_RPM = 9400.0        # Sec. 7.2, first example
TRANSLATION_RPM = 10218.0        # Sec. 7.2, second example
ROTATION_RPM = 9740.0            # Sec. 7.2, third example
PHASE_DEG = 5.0                  # Sec. 7.2, fourth example
RAMP_TOP_RPM = 10000.0           # Sec. 7.2, transient example
RAMP_UP_S, RAMP_HOLD_END_S, RAMP_DOWN_END_S = 0.52, 1.12, 1.64
VOLTAGE_UPDATE_S = 1e-4          # feed-forward voltage update interval [s]
PATH_FILE = os.path.join('config', 'paper_path.yaml')


def inverse_step(platform, step, kind='translation'):
    """
    Motor speed [rad/s] whose per-cycle step is ``step`` (m or rad): Sec. 8's omega = f^-1.

    Solves x_total(w) = step (or psi_total) on (omega_c, upper limit) by
    Brent's method; None if the step is not reachable below omega_tip /
    omega_hop (the step grows monotonically with w).
    """
    total = x_total if kind == 'translation' else psi_total
    low = omega_c(platform, kind) * (1.0 + 1e-9)
    high = (omega_tip(platform) if kind == 'translation' else omega_hop(platform)) * (1 - 1e-9)
    if not total(platform, high) >= step:
        return None
    return brentq(lambda w: total(platform, w) - step, low, high, xtol=1e-9)


class Reproduction:
    """Cached data of every figure for one parameter set (``vibrobot_ros.params.Params``)."""

    def __init__(self, params, path_file=None):
        self.params = params
        self.platform = params.platform
        self.path_file = path_file
        warm_up()

    # -- Fig. 2 ------------------------------------------------------------------------
    @functools.cached_property
    def fig02(self):
        """The exact 1-DOF run (:class:`.one_dof.OneDofRun`), 3 cycles from rest."""
        model = OneDof(m=self.platform.m, r=self.platform.r, mu=self.platform.mu,
                       g=self.platform.g)
        return model.solve(cycles=3.0, samples_per_cycle=720)

    # -- Fig. 7 ------------------------------------------------------------------------
    @functools.cached_property
    def fig07(self):
        """Actuation force f_x and Coulomb level f_c over one cycle (dict)."""
        prob = reduced_problem(self.platform, 'translation')
        theta = np.linspace(0.0, 2.0 * math.pi, 3601)
        w = rpm_to_rad_s(CLOSED_ORBIT_RPM)
        w_sl = prob.omega_sl
        sol = solve_cycle(self.platform, w)
        # tangency at omega_sl: the largest f_x - f_c over a fine grid, refined
        fine = np.linspace(0.0, 2.0 * math.pi, 200001)
        gap = prob.drive(fine, w_sl) - prob.friction_limit(fine, w_sl)
        k = int(np.argmax(gap))
        return {
            'theta': theta, 'omega': w, 'omega_sl': w_sl,
            'fx': prob.drive(theta, w), 'fc': prob.friction_limit(theta, w),
            'fx_sl': prob.drive(theta, w_sl), 'fc_sl': prob.friction_limit(theta, w_sl),
            'angles': {'θ1': sol.theta1, 'γ': sol.gamma, 'θ2': sol.theta2,
                       'θ3': sol.theta3, 'δ': 2.0 * math.pi - sol.theta1, 'θ4': sol.theta4},
            'tangency_gap': float(gap[k]), 'tangency_theta': float(fine[k]),
            'theta_sl': prob.theta_sl, 'weight_friction': prob.static_friction,
        }

    # -- Fig. 12 / 13 ------------------------------------------------------------------
    @functools.cached_property
    def fig12(self):
        """Closed orbit at 9400 rpm: trace of 4 cycles and the cycle solution."""
        w = rpm_to_rad_s(CLOSED_ORBIT_RPM)
        tr = trace(self.params, (-w, 0.0, w), 4 * period(w), samples_per_cycle=256,
                   reference_motor=2)
        return {'omega': w, 'trace': tr, 'cycle': solve_cycle(self.platform, w)}

    @functools.cached_property
    def fig13(self):
        """Leg forces over the first cycle at 9400 rpm (dense trace)."""
        w = rpm_to_rad_s(CLOSED_ORBIT_RPM)
        tr = trace(self.params, (-w, 0.0, w), period(w), samples_per_cycle=720,
                   reference_motor=2)
        return {'omega': w, 'trace': tr, 'cycle': solve_cycle(self.platform, w)}

    # -- Fig. 14 -----------------------------------------------------------------------
    @functools.cached_property
    def fig14(self):
        """Translation at 120 deg, D = +10,218 rpm, E = -10,218 rpm: 8 cycles."""
        w = rpm_to_rad_s(TRANSLATION_RPM)
        tr = trace(self.params, (w, -w, 0.0), 8 * period(w), samples_per_cycle=256,
                   reference_motor=0)
        steps = np.diff(tr.cycles[:, 1:], axis=0)[1:]
        dx, dy = steps[:, 0].mean(), steps[:, 1].mean()
        return {'omega': w, 'trace': tr, 'x_total': x_total(self.platform, w),
                'step': math.hypot(dx, dy), 'direction_deg': math.degrees(math.atan2(dy, dx))}

    # -- Fig. 15 -----------------------------------------------------------------------
    @functools.cached_property
    def fig15(self):
        """Rotation, D = E = F = 9740 rpm: 20 cycles."""
        w = rpm_to_rad_s(ROTATION_RPM)
        res = simulate(self.params, 20 * period(w), omega=(w, w, w),
                       sample_dt=period(w) / 128, reference_motor=0)
        steps = np.diff(res.cycles[:, 3])[1:]
        return {'omega': w, 'result': res, 'psi_total': psi_total(self.platform, w),
                'step': float(steps.mean())}

    # -- Fig. 16 -----------------------------------------------------------------------
    @functools.cached_property
    def fig16(self):
        """D/F translation with D's mass 5 deg ahead, and in phase, 30 cycles each."""
        w = rpm_to_rad_s(TRANSLATION_RPM)
        dur = 30 * period(w)
        dt = period(w) / 64
        phase = (math.radians(PHASE_DEG), 0.0, 0.0)
        out = simulate(self.params, dur, omega=(-w, 0.0, w), phase=phase, sample_dt=dt,
                       reference_motor=2)
        ref = simulate(self.params, dur, omega=(-w, 0.0, w), sample_dt=dt, reference_motor=2)
        per = np.diff(out.cycles[:, 1:], axis=0)[5:].mean(axis=0)
        per_ref = np.diff(ref.cycles[:, 1:], axis=0)[5:].mean(axis=0)
        return {'omega': w, 'result': out, 'in_phase': ref, 'step': per, 'step_in_phase': per_ref}

    # -- Fig. 17 -----------------------------------------------------------------------
    def ramp_speed(self, t):
        """Target |omega| of the Sec. 7.2 transient at time t [rad/s], and its rate."""
        top = rpm_to_rad_s(RAMP_TOP_RPM)
        if t < RAMP_UP_S:
            return top * t / RAMP_UP_S, top / RAMP_UP_S
        if t < RAMP_HOLD_END_S:
            return top, 0.0
        if t < RAMP_DOWN_END_S:
            return top * (RAMP_DOWN_END_S - t) / (RAMP_DOWN_END_S - RAMP_HOLD_END_S), \
                -top / (RAMP_DOWN_END_S - RAMP_HOLD_END_S)
        return 0.0, 0.0

    def ramp_voltage(self, t):
        """Feed-forward voltage of motor F (D gets its negative) at time t [V] (Eq. 11)."""
        w, alpha = self.ramp_speed(t)
        mo = self.params.motor
        if w <= 0.0 and alpha <= 0.0:
            return 0.0
        # J alpha + c + (k_T^2/R + b) w = (k_T/R) V, cycle-averaged Eq. 11
        return voltage_for_speed(mo, max(w, 1e-9)) + mo.J * alpha * mo.R / mo.k_T

    @functools.cached_property
    def fig17(self):
        """Voltage-driven transient 0 -> 10,000 rpm -> 0 (dict of arrays and events)."""
        sim = PlatformSimulator(self.params)
        sim.set_reference_motor(2)
        end = RAMP_DOWN_END_S + 0.08
        n = int(round(end / VOLTAGE_UPDATE_S))
        t = np.zeros(n + 1)
        x = np.zeros(n + 1)
        speed = np.zeros(n + 1)
        volts = np.zeros(n + 1)
        for k in range(n):
            t0 = k * VOLTAGE_UPDATE_S
            v = self.ramp_voltage(t0 + 0.5 * VOLTAGE_UPDATE_S)
            volts[k] = v
            sim.set_voltages((-v, 0.0, v))
            sim.advance_to((k + 1) * VOLTAGE_UPDATE_S)
            t[k + 1] = sim.t
            x[k + 1] = sim.pose[0]
            speed[k + 1] = sim.motor_speeds[2]
        volts[n] = volts[n - 1]
        events = sim.pop_events()
        target = np.array([self.ramp_speed(tt)[0] for tt in t])
        slips = [e[0] for e in events if e[1] == 'slip']
        reverses = [e[0] for e in events if e[1] == 'reverse']
        cyc = sim.cycles
        steady = [(t1, x1 - x0) for (t0, x0), (t1, x1) in zip(cyc[:-1, :2], cyc[1:, :2])
                  if RAMP_UP_S + 0.1 <= t0 and t1 <= RAMP_HOLD_END_S]
        net_up = float(x[np.searchsorted(t, RAMP_UP_S)])
        x_hold_end = float(x[np.searchsorted(t, RAMP_HOLD_END_S)])
        steady_step = float(np.mean([s for _, s in steady])) if steady else math.nan
        # displacement of the transients beyond steady locomotion at the mean step
        return {
            't': t, 'x': x, 'speed': speed, 'target': target, 'voltage': volts,
            'events': events, 'cycles': cyc,
            'first_slip': slips[0] if slips else math.nan,
            'last_slip': slips[-1] if slips else math.nan,
            'first_reverse': reverses[0] if reverses else math.nan,
            'last_reverse': reverses[-1] if reverses else math.nan,
            'steady_step': steady_step, 'x_end': float(x[-1]),
            'x_at_ramp_top': net_up, 'x_at_hold_end': x_hold_end,
            'final_state': sim.state,
        }

    # -- Fig. 18-19 --------------------------------------------------------------------
    @functools.cached_property
    def path(self):
        """
        The Sec. 8 open-loop path: plan and constant-speed simulation (dict), or None.

        Uses ``vibrobot_ros.planning`` (``load_path``, ``plan_path``) when it
        is installed; each StepBlock runs at its ideal motor speeds for its
        cycles from the platform's state at the end of the previous block
        (spinning-mass inertia neglected, as in Sec. 8).
        """
        try:
            from .. import planning
        except ImportError:
            return None
        return _simulate_path(self.params, planning, self.path_file or PATH_FILE)

    # -- numbers -----------------------------------------------------------------------
    @functools.cached_property
    def critical(self):
        """Critical speeds [rad/s] of translation and rotation."""
        p = self.platform
        return {'omega_sl_trans': omega_sl(p), 'omega_c_trans': omega_c(p),
                'omega_tip_trans': omega_tip(p), 'omega_sl_rot': omega_sl(p, 'rotation'),
                'omega_c_rot': omega_c(p, 'rotation'), 'omega_hop_rot': omega_hop(p)}


def find_path_file(path_file):
    """Resolve a relative path file: the working directory, the source tree, share/."""
    if os.path.isabs(path_file) or os.path.exists(path_file):
        return path_file
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, os.pardir)
    candidates = [os.path.join(here, path_file)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('vibrobot_ros'), path_file))
    except Exception:  # noqa: BLE001 -- not installed in an ament prefix
        pass
    for candidate in candidates:
        if os.path.exists(candidate):
            return os.path.normpath(candidate)
    return path_file


def _simulate_path(params, planning, path_file):
    """
    Plan the path with ``planning`` and run every block at constant ideal speeds.

    Each block runs its motors at ``motor_omegas`` for exactly ``cycles``
    revolutions from the masses at theta = 0 (mod 2 pi), where the platform
    is at rest in every mode, so the blocks chain as in Sec. 8.
    """
    from ..analysis.inverse import DEFAULT_SPEED_MARGIN
    path_file = find_path_file(path_file)
    segments, options = planning.load_path(path_file)
    # The board's speed margin: these runs are at ideal constant speeds, with no speed
    # loop that would need the planner node's extra headroom.
    plan = planning.plan_path(params, segments, max_step=options.get('max_step', 0.0),
                              margin=DEFAULT_SPEED_MARGIN)
    sim = PlatformSimulator(params)
    ts, poses, blocks = [np.zeros(1)], [np.zeros((1, 3))], []
    for block in plan.blocks:
        omegas = np.asarray(block.motor_omegas, dtype=float)
        wmax = float(np.max(np.abs(omegas)))
        ref = int(np.argmax(np.abs(omegas)))
        start_t, start_pose = sim.t, sim.pose
        sim.set_motor_speeds(omegas)
        sim.set_reference_motor(ref)
        per = period(wmax)
        times = start_t + np.arange(1, block.cycles * 32 + 1) * (per / 32)
        states = sim.advance_sampled(times)
        marks = np.vstack([np.r_[start_t, start_pose][None, :], sim.cycles])
        sim.set_motor_speeds((0.0, 0.0, 0.0))
        ts.append(times)
        poses.append(states[:, 0:3])
        blocks.append({'block': block, 'segment': block.segment_index, 't0': start_t,
                       't1': sim.t, 'start': start_pose, 'end': sim.pose, 'omegas': omegas,
                       'cycles': block.cycles, 'cycle_marks': marks})
        if sim.tipped:
            break
    return {'plan': plan, 'segments': segments, 'options': options, 'file': path_file,
            'margin': DEFAULT_SPEED_MARGIN,
            't': np.concatenate(ts), 'pose': np.concatenate(poses), 'blocks': blocks,
            'tipped': sim.tipped, 'expected': plan.expected_poses()}
