"""
The platform simulator against the paper's examples (Sec. 7.2), the analysis and a reference.

The analysis (``vibrobot_ros.analysis``) gives the per-cycle steps of pure translation and
rotation and the critical speeds.  For the motions it does not cover (phase differences,
ramps, pivots), an independent integration is the reference: the same rigid body with the
Coulomb law regularised, f_j = -mu N_j v_j / sqrt(|v_j|^2 + eps^2), integrated by scipy's
LSODA; as eps -> 0 it converges to the exact law (a stuck platform creeps at ~eps).
"""

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibrobot_ros import analysis as an
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.model import leg_positions, motor_positions, PHI
from vibrobot_ros.physics.motor import voltage_for_speed
from vibrobot_ros.physics.simulation import PlatformSimulator, simulate

RPM = 2.0 * math.pi / 60.0
STATES = ('stuck', 'sliding', 'pivot_A', 'pivot_B', 'pivot_C')


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def platform(params):
    return params.platform


def _period(omega):
    return 2.0 * math.pi / float(np.max(np.abs(omega)))


def _run(params, omega, n_cycles, phase=(0.0, 0.0, 0.0), ref=2, per_cycle=64, alpha=None):
    """Run from rest; return the simulator and poses sampled per_cycle times per revolution."""
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    sim.set_motor_speeds(omega, (0.0, 0.0, 0.0) if alpha is None else alpha)
    sim.set_reference_motor(ref)
    dt = _period(omega) / per_cycle
    poses = np.empty((n_cycles * per_cycle, 3))
    for k in range(len(poses)):
        sim.advance(dt)
        poses[k] = sim.pose
    return sim, poses


def _steps(sim, skip=1):
    """Per-cycle (dx, dy, dpsi) between revolution marks, dropping the first ``skip``."""
    cyc = sim.cycles
    return np.diff(cyc[:, 1:], axis=0)[skip:]


# --- independent reference: regularised Coulomb friction --------------------------------

class Reference:
    """Rigid platform on three Coulomb legs with regularised friction (see module doc)."""

    def __init__(self, params):
        p = params.platform
        self.p = p
        self.legs = leg_positions(p)
        self.mots = motor_positions(p)
        self.tan = np.column_stack([-np.sin(PHI), np.cos(PHI)])
        self.axis = np.column_stack([np.cos(PHI), np.sin(PHI)])
        G = np.vstack([np.ones(3), self.legs[:, 1], self.legs[:, 0]])
        self.Ginv = np.linalg.inv(G)

    def loads(self, th, om, al):
        """Planar load (F (2), Mz) and normal forces N (3) of the motors (Eq. 6/40)."""
        p = self.p
        s = p.m * p.r * (om ** 2 * np.sin(th) - al * np.cos(th))
        fz = -p.m * p.g - p.m * p.r * (al * np.sin(th) + om ** 2 * np.cos(th))
        f = s[:, None] * self.tan
        nv = (-p.m * p.g * p.r * np.sin(th))[:, None] * self.axis
        # vertical balance and moments about the ground point below the CM
        rhs = np.array([
            p.M * p.g - fz.sum(),
            -np.sum(self.mots[:, 1] * fz - p.h_o * f[:, 1] + nv[:, 0]),
            np.sum(p.h_o * f[:, 0] - self.mots[:, 0] * fz + nv[:, 1]),
        ])
        return f.sum(axis=0), p.motor_radius * s.sum(), self.Ginv @ rhs

    def run(self, motors, t0, t1, eps=1e-9, max_step=None):
        """Integrate from rest at t0; motors(t) -> (theta, omega, alpha). Dense solution."""
        p = self.p
        Mh, Iz, mu = p.horizontal_inertia, p.rotational_inertia, p.mu
        legs = self.legs
        arm = np.column_stack([-legs[:, 1], legs[:, 0]])

        def rhs(t, y):
            F, Mz, N = self.loads(*motors(t))
            c, s = math.cos(y[2]), math.sin(y[2])
            ub = np.array([c * y[3] + s * y[4], -s * y[3] + c * y[4]])
            lv = ub[None, :] + y[5] * arm
            f = -(mu * N)[:, None] * lv / np.sqrt((lv ** 2).sum(axis=1) + eps * eps)[:, None]
            Fb = F + f.sum(axis=0)
            Mt = Mz + np.sum(legs[:, 0] * f[:, 1] - legs[:, 1] * f[:, 0])
            return [y[3], y[4], y[5], (c * Fb[0] - s * Fb[1]) / Mh,
                    (s * Fb[0] + c * Fb[1]) / Mh, Mt / Iz]
        sol = solve_ivp(rhs, (t0, t1), np.zeros(6), method='LSODA', rtol=1e-9, atol=1e-14,
                        dense_output=True, max_step=max_step or np.inf)
        assert sol.success, sol.message
        return sol.sol


def _constant_speeds(omega, phase):
    omega = np.asarray(omega, dtype=float)
    phase = np.asarray(phase, dtype=float)
    zero = np.zeros(3)
    return lambda t: (phase + omega * t, omega, zero)


# --- closed orbit, locomotion, rotation (Sec. 5, 7.2) ------------------------------------

def test_closed_orbit_9400rpm(params, platform):
    w = 9400.0 * RPM
    assert an.classify(platform, w) == 'closed_orbit'
    sim, poses = _run(params, (-w, 0.0, w), 52)
    steps = _steps(sim)
    assert len(steps) >= 50
    net = np.abs(steps[:, 0])
    assert net.max() < 1e-9, f'net displacement per cycle up to {net.max():.3g} m'
    # it slides back and forth: forward excursion as the analysis (Eq. 25-26)
    fwd = an.solve_cycle(platform, w).forward
    assert poses[:, 0].max() > 0.5e-6
    assert poses[:, 0].max() == pytest.approx(fwd, rel=1e-3)
    assert abs(poses[:, 0].min()) < 1e-3 * fwd
    assert np.abs(poses[:, 1]).max() < 1e-12
    assert np.abs(poses[:, 2]).max() < 1e-12
    # flat peaks: the platform stops between forward and reverse sliding (no 'reverse')
    counts = sim.event_counts
    assert 'reverse' not in counts
    assert counts['slip'] == counts['stick'] >= 2 * 50


def test_locomotion_10218rpm_matches_x_total(params, platform):
    w = 10218.0 * RPM
    n = 51
    res = simulate(params, n * _period(w), omega=(-w, 0.0, w), reference_motor=2)
    assert not res.tipped and res.final_state in STATES
    steps = np.diff(res.cycles[:, 1:], axis=0)[1:]
    assert len(steps) >= 49
    expected = an.x_total(platform, w)
    mean = steps[:, 0].mean()
    err = mean / expected - 1.0
    assert abs(err) < 1e-3, (f'mean step {mean * 1e6:.6f} um vs x_total {expected * 1e6:.6f} '
                             f'um: rel. error {err:.2e}')
    # every cycle is the same step
    assert np.ptp(steps[:, 0]) < 1e-3 * expected
    step, direction, rot = res.mean_step(0.8)
    assert step == pytest.approx(expected, rel=1e-3), f'mean_step rel. error {step / expected - 1}'
    assert abs(direction) < 1e-9
    assert abs(rot) < 1e-15
    assert np.abs(res.pose[:, 1]).max() < 1e-12 and np.abs(res.pose[:, 2]).max() < 1e-12
    # theta_2 = theta_3: forward sliding turns directly into reverse sliding
    assert res.event_counts.get('reverse', 0) >= n - 1


def test_translation_120deg(params, platform):
    w = 10218.0 * RPM
    sim, poses = _run(params, (w, -w, 0.0), 41, ref=0)
    steps = _steps(sim)
    total = steps[:, :2].sum(axis=0)
    direction = math.degrees(math.atan2(total[1], total[0]))
    assert direction == pytest.approx(120.0, abs=0.5)
    step = np.hypot(steps[:, 0], steps[:, 1]).mean()
    expected = an.x_total(platform, w)
    assert step == pytest.approx(expected, rel=5e-3), f'rel. error {step / expected - 1:.2e}'
    assert np.abs(steps[:, 2]).max() < 1e-15


def test_rotation_9740rpm_matches_psi_total(params, platform):
    w = 9740.0 * RPM
    assert an.classify(platform, w, 'rotation') == 'locomotion'
    sim, poses = _run(params, (w, w, w), 41, ref=0)
    steps = _steps(sim)
    expected = an.psi_total(platform, w)
    assert expected > 0.0          # counterclockwise
    mean = steps[:, 2].mean()
    assert mean == pytest.approx(expected, rel=5e-3), f'rel. error {mean / expected - 1:.2e}'
    psi_max = np.abs(poses[:, 2]).max()
    assert psi_max > 30 * expected
    # the CM stays put
    assert np.abs(poses[:, :2]).max() < 1e-6 * platform.leg_radius * psi_max


def test_rotation_clockwise_is_mirror(params, platform):
    w = 9740.0 * RPM
    sim, _poses = _run(params, (-w, -w, -w), 11, ref=0)
    steps = _steps(sim)
    assert steps[:, 2].mean() == pytest.approx(-an.psi_total(platform, w), rel=5e-3)


def test_phase_difference_5deg(params, platform):
    """Sec. 7.2, Fig. 16: 5 deg between D and F gives parasitic y and psi motion."""
    w = 10218.0 * RPM
    phase = (math.radians(5.0), 0.0, 0.0)
    n = 12
    sim, _poses = _run(params, (-w, 0.0, w), n, phase=phase)
    steps = _steps(sim, skip=3)
    x, y, psi = steps.mean(axis=0)
    in_phase = an.x_total(platform, w)
    # the exact law, independently: the regularised reference
    sol = Reference(params).run(_constant_speeds((-w, 0.0, w), phase), 0.0, 9 * _period(w),
                                max_step=_period(w) / 50)
    ref = np.diff(sol(np.array([7, 8]) * _period(w))[:3], axis=1)[:, 0]
    msg = (f'per cycle: simulator (x, y, psi) = ({x:.5e}, {y:.5e}, {psi:.5e}); reference '
           f'({ref[0]:.5e}, {ref[1]:.5e}, {ref[2]:.5e}); in-phase x_total {in_phase:.5e} m')
    assert x == pytest.approx(ref[0], rel=1e-2), msg
    assert y == pytest.approx(ref[1], rel=1e-2), msg
    assert psi == pytest.approx(ref[2], rel=1e-2), msg
    # "the motion along the x-axis is almost preserved" (here: 12 % less)
    assert 0.85 * in_phase < x < in_phase, msg
    # parasitic motions are non-zero and smaller than the desired one
    assert abs(y) > 1e-3 * x and abs(psi) > 0.0, msg
    assert abs(y) < 0.5 * x, msg
    assert abs(psi) * platform.leg_radius < 0.5 * x, msg


# --- transients (Sec. 7.2, Fig. 17) --------------------------------------------------------

def _revolutions(sim, ts, xs, events):
    """Per revolution of the reference motor: (t0, t1, net dx, excursion, event kinds)."""
    cyc = sim.cycles
    marks = np.r_[0.0, cyc[:, 0]]
    xm = np.r_[0.0, cyc[:, 1]]
    out = []
    for k in range(1, len(marks)):
        sel = (ts >= marks[k - 1]) & (ts <= marks[k])
        seg = xs[sel]
        exc = float(seg.max() - seg.min()) if len(seg) else 0.0
        kinds = [kind for (t, kind, _i) in events if marks[k - 1] <= t < marks[k]]
        out.append((marks[k - 1], marks[k], xm[k] - xm[k - 1], exc, kinds))
    return out


def _mode_of(kinds):
    """Mode of a revolution from its events: flat peaks (closed orbit) or direct reversal."""
    if 'reverse' in kinds:
        return 'locomotion'
    if 'slip' in kinds:
        return 'closed_orbit'
    return 'static'


def _is_monotone(modes, order):
    rank = [order.index(m) for m in modes]
    return all(a <= b for a, b in zip(rank, rank[1:]))


@pytest.fixture(scope='module')
def ramp(params):
    """D/F: 0 -> 10,000 rpm in 0.52 s, 0.6 s steady, back to 0 in 0.52 s (Sec. 7.2)."""
    a = 10000.0 * RPM / 0.52
    sim = PlatformSimulator(params)
    sim.set_reference_motor(2)
    sim.set_motor_speeds((0.0, 0.0, 0.0), alpha=(-a, 0.0, a))
    ts, xs, ys = [], [], []

    def until(t_end):
        while sim.t < t_end - 1e-12:
            sim.advance_to(min(t_end, sim.t + 2e-5))
            ts.append(sim.t)
            pose = sim.pose
            xs.append(pose[0])
            ys.append(pose[1:])
    until(0.52)
    w_top = sim.motor_speeds
    sim.set_motor_speeds(w_top, (0.0, 0.0, 0.0))
    until(1.12)
    sim.set_motor_speeds(w_top, (a, 0.0, -a))
    until(1.64)
    speeds_end = sim.motor_speeds
    sim.set_motor_speeds((0.0, 0.0, 0.0))
    until(1.70)
    ts, xs = np.array(ts), np.array(xs)
    events = sim.pop_events()
    return dict(sim=sim, a=a, ts=ts, xs=xs, ys=np.array(ys), events=events, w_top=w_top,
                speeds_end=speeds_end, revs=_revolutions(sim, ts, xs, events))


def _speed_at(a, t):
    """|omega_F| of the ramp scenario at time t."""
    if t <= 0.52:
        return a * t
    if t <= 1.12:
        return a * 0.52
    return max(a * (1.64 - t), 0.0)


def test_ramp_static_until_omega_sl(ramp, platform):
    a, ts, xs, events = ramp['a'], ramp['ts'], ramp['xs'], ramp['events']
    w_sl = an.omega_sl(platform)
    assert ramp['w_top'] == pytest.approx((-10000 * RPM, 0.0, 10000 * RPM), rel=1e-12)
    assert np.all(np.abs(ramp['speeds_end']) < 1e-6)
    slips = [t for (t, kind, _i) in events if kind == 'slip']
    t_first = slips[0]
    # the platform never moved before the first slip, which comes once omega >= omega_sl
    before = ts < t_first
    assert np.all(xs[before] == 0.0) and np.all(ramp['ys'][before] == 0.0)
    assert w_sl <= a * t_first * (1.0 + 1e-6)
    assert a * t_first < 1.01 * w_sl, f'first slip at {a * t_first / RPM:.1f} rpm'
    # paper: static from 0 s to ~0.45 s
    assert t_first == pytest.approx(0.45, abs=0.01)
    # deceleration: the last slip happens above omega_sl, the platform then stays put
    t_last = slips[-1]
    assert _speed_at(a, t_last) >= w_sl * (1.0 - 1e-6)
    sticks = [t for (t, kind, _i) in events if kind == 'stick']
    after = ts > sticks[-1]
    assert np.all(xs[after] == xs[after][0])
    assert ramp['sim'].state == 'stuck'


def test_ramp_mode_sequence(ramp, platform):
    a, revs = ramp['a'], ramp['revs']
    w_sl, w_c = an.omega_sl(platform), an.omega_c(platform)
    up = [r for r in revs if r[1] <= 0.52]
    down = [r for r in revs if r[0] >= 1.12]
    modes_up = [_mode_of(r[4]) for r in up]
    modes_down = [_mode_of(r[4]) for r in down]
    order = ['static', 'closed_orbit', 'locomotion']
    assert _is_monotone(modes_up, order), modes_up
    assert _is_monotone(modes_down[::-1], order), modes_down
    for modes in (modes_up, modes_down):
        assert modes.count('closed_orbit') >= 5, modes
    # the boundaries sit at omega_sl and omega_c
    for r, mode in zip(up + down, modes_up + modes_down):
        w_mean = 2.0 * math.pi / (r[1] - r[0])
        if mode == 'static':
            assert w_mean < 1.01 * w_sl
        elif mode == 'closed_orbit':
            assert 0.99 * w_sl < w_mean < 1.02 * w_c, (w_mean / RPM, mode)
        else:
            assert w_mean > 0.99 * w_c, (w_mean / RPM, mode)
    rev_t = [t for (t, kind, _i) in ramp['events'] if kind == 'reverse']
    assert _speed_at(a, rev_t[0]) == pytest.approx(w_c, rel=0.02)
    assert _speed_at(a, rev_t[-1]) == pytest.approx(w_c, rel=0.02)
    # steady operation at 10,000 rpm: the Eq. 38 step
    steady = [r[2] for r in revs if 0.55 <= r[0] and r[1] <= 1.11]
    assert len(steady) > 90
    expected = an.x_total(platform, 10000.0 * RPM)
    assert np.mean(steady) == pytest.approx(expected, rel=1e-3)
    # above omega_c (once the transient has passed) the net motion is forward
    for r in revs:
        if 2.0 * math.pi / (r[1] - r[0]) > 1.03 * w_c:
            assert r[2] > 0.0


def test_ramp_closed_orbit_transients_compensate(ramp, platform):
    """
    In the closed-orbit band the per-cycle net is small and signed by the ramp.

    Accelerating, each reverse excursion happens half a turn later, at a higher speed,
    than the forward one: the net is backward; decelerating it is forward, and the two
    compensate (Sec. 7.2: "the reverse displacement that takes place during acceleration
    transients is compensated by the forward displacement ... during deceleration").
    """
    revs = ramp['revs']
    band_up = [r for r in revs if r[1] <= 0.52 and _mode_of(r[4]) == 'closed_orbit']
    band_down = [r for r in revs if r[0] >= 1.12 and _mode_of(r[4]) == 'closed_orbit']
    for r in band_up:
        assert r[2] < 0.0 and abs(r[2]) <= r[3], r[:4]
    for r in band_down:
        assert r[2] > 0.0 and abs(r[2]) <= r[3], r[:4]
    # several cycles into the band the net is a small fraction of the excursion
    assert abs(band_up[-1][2]) < 0.1 * band_up[-1][3]
    assert abs(band_down[0][2]) < 0.1 * band_down[0][3]
    up = sum(r[2] for r in band_up)
    down = sum(r[2] for r in band_down)
    assert up < 0.0 < down
    assert abs(up + down) < 0.25 * abs(up), (up, down)


def test_ramp_transient_matches_reference(ramp, params):
    """Per-cycle nets through omega_sl .. omega_c of the ramp vs the regularised reference."""
    a = ramp['a']
    al = np.array([-a, 0.0, a])
    t0, t1 = 0.43, 0.52          # at rest at t0 (static mode): the reference starts there
    assert np.all(ramp['xs'][ramp['ts'] <= t0] == 0.0)
    sol = Reference(params).run(lambda t: (0.5 * al * t * t, al * t, al), t0, t1,
                                max_step=1e-4)
    revs = [r for r in ramp['revs'] if r[0] >= t0 and r[1] <= t1]
    marks = np.array([revs[0][0]] + [r[1] for r in revs])
    ref_net = np.diff(sol(marks)[0])
    sim_net = np.array([r[2] for r in revs])
    sliding = np.array([r[3] for r in revs]) > 1e-8     # skip the creep-affected first slip
    scale = np.abs(ref_net).max()
    assert scale > 5e-8
    diff = np.abs(sim_net - ref_net)[sliding]
    assert diff.max() < 1e-2 * scale, np.c_[sim_net, ref_net]


def _eq11_motor(params, V):
    """Eq. 11 for one motor started from rest at theta = 0: dense (theta, omega), rhs."""
    mo_, p = params.motor, params.platform
    sense = math.copysign(1.0, V)

    def rhs(t, y):
        return [y[1], (-(mo_.k_T ** 2 / mo_.R) * y[1] - p.m * p.g * p.r * math.sin(y[0])
                       - sense * mo_.c - mo_.b * y[1] + mo_.k_T / mo_.R * V) / mo_.J]
    sol = solve_ivp(rhs, (0.0, 0.5), [0.0, 0.0], method='DOP853', rtol=1e-12, atol=1e-13,
                    dense_output=True)
    return sol.sol, rhs


def test_voltage_step_modes(params, platform):
    """A step to V_nominal from rest: static, then closed orbit, then locomotion."""
    V = params.motor.V_nominal
    sim = PlatformSimulator(params)
    sim.set_reference_motor(2)
    sim.set_voltages((-V, 0.0, V))         # D negative, F positive: +x
    sim.advance(0.35)
    events = sim.pop_events()
    marks = np.r_[0.0, sim.cycles[:, 0]]
    modes, speeds = [], []
    for k in range(1, len(marks)):
        kinds = [kind for (t, kind, _i) in events if marks[k - 1] <= t < marks[k]]
        modes.append(_mode_of(kinds))
        speeds.append(2.0 * math.pi / (marks[k] - marks[k - 1]))
    order = ['static', 'closed_orbit', 'locomotion']
    assert _is_monotone(modes, order), modes
    assert modes[0] == 'static' and modes[-1] == 'locomotion'
    assert modes.count('closed_orbit') >= 5, modes
    w_sl, w_c = an.omega_sl(platform), an.omega_c(platform)
    for w, mode in zip(speeds, modes):
        if mode == 'static':
            assert w < 1.01 * w_sl
        elif mode == 'closed_orbit':
            assert 0.99 * w_sl < w < 1.02 * w_c, (w / RPM, mode)
        else:
            assert w > 0.99 * w_c, (w / RPM, mode)
    # locomotion along +x at the end; the steps against the reference driven by the
    # same Eq. 11 motors (the m g r sin(theta) speed ripple and Eq. 40's alpha terms
    # make it differ from x_total at the mean speed)
    steps = np.diff(sim.cycles[:, 1])
    assert np.all(steps[-10:] > 0.0)
    mD, rD = _eq11_motor(params, -V)
    mF, rF = _eq11_motor(params, V)

    def motors(t):
        yD, yF = mD(t), mF(t)
        return (np.array([yD[0], 0.0, yF[0]]), np.array([yD[1], 0.0, yF[1]]),
                np.array([rD(t, yD)[1], 0.0, rF(t, yF)[1]]))
    # start the reference at rest: at the last stick before 0.3 s
    t0 = [t for (t, kind, _i) in events if kind == 'stick' and t < 0.3][-1]
    marks = sim.cycles[sim.cycles[:, 0] > t0]
    sol = Reference(params).run(motors, t0, 0.35, max_step=1e-4)
    ref = np.diff(sol(marks[:, 0])[0])
    got = np.diff(marks[:, 1])
    assert len(got) >= 5
    assert np.allclose(got, ref, rtol=2e-3, atol=0.0), np.c_[got, ref]


# --- tipping and hopping (Sec. 5.3) --------------------------------------------------------

def test_tipping_above_omega_tip(params, platform):
    w = 1.02 * an.omega_tip(platform)
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((-w, 0.0, w))
    sim.advance(2.0 * _period(w))
    assert sim.tipped
    assert sim.tip_kind == 'tip'
    assert sim.state == 'tipped'
    events = sim.pop_events()
    tips = [(t, i) for (t, kind, i) in events if kind == 'tip']
    assert len(tips) == 1
    assert 'hop' not in sim.event_counts
    # legs A and C lift (the platform rotates about leg B)
    assert tips[0][1] in (0, 2)
    # at the tip instant a normal force reaches zero (the analysis' leg loads)
    N = an.leg_normal_forces(platform, w * tips[0][0], w)
    assert min(N[0], N[2]) == pytest.approx(0.0, abs=1e-6 * platform.weight)
    # frozen: the pose stays, the motors keep spinning
    pose = sim.pose
    angles = sim.motor_angles
    for _ in range(10):
        sim.advance(0.5 * _period(w))
        assert np.array_equal(sim.pose, pose)
        assert np.all(sim.twist == 0.0)
        assert sim.state == 'tipped'
    assert sim.motor_angles[2] - angles[2] == pytest.approx(5.0 * 2.0 * math.pi, rel=1e-9)
    assert sim.motor_speeds[2] == w
    assert sim.event_counts['tip'] == 1


def test_no_tipping_below_omega_tip(params, platform):
    w = 0.98 * an.omega_tip(platform)
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((-w, 0.0, w))
    sim.advance(30.0 * _period(w))
    assert not sim.tipped and sim.tip_kind == ''
    assert 'tip' not in sim.event_counts and 'hop' not in sim.event_counts
    assert sim.pose[0] > 0.0


def test_hopping_above_omega_hop(params, platform):
    w = 1.02 * an.omega_hop(platform)
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((w, w, w))
    sim.advance(2.0 * _period(w))
    assert sim.tipped
    assert sim.tip_kind == 'hop'
    assert sim.state == 'tipped'
    assert sim.event_counts.get('hop', 0) == 1 and 'tip' not in sim.event_counts


def test_no_hopping_below_omega_hop(params, platform):
    w = 0.98 * an.omega_hop(platform)
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((w, w, w))
    sim.advance(30.0 * _period(w))
    assert not sim.tipped
    assert sim.pose[2] > 0.0


# --- the five motion states (Sec. 7.1, Fig. 10) ----------------------------------------------

# D/F at 9500 rpm with D's mass 150 deg ahead: the resultant pivots the base about leg B;
# the same input turned by 120 deg (E/D, F/E) pivots it about C and A.
PIVOT_W = 9500.0 * RPM
PIVOT_SCENARIOS = {
    'pivot_B': ((-PIVOT_W, 0.0, PIVOT_W), (math.radians(150.0), 0.0, 0.0)),
    'pivot_C': ((PIVOT_W, -PIVOT_W, 0.0), (0.0, math.radians(150.0), 0.0)),
    'pivot_A': ((0.0, PIVOT_W, -PIVOT_W), (0.0, 0.0, math.radians(150.0))),
}


def _sample_states(params, omega, phase, duration, dt=2e-5):
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    sim.set_motor_speeds(omega)
    seen = {}
    while sim.t < duration - 1e-12:
        sim.advance(dt)
        seen[sim.state] = seen.get(sim.state, 0) + 1
    return sim, seen


def test_five_motion_states_reachable(params):
    seen = {}
    w = 10218.0 * RPM
    _sim, s = _sample_states(params, (-w, 0.0, w), (0.0, 0.0, 0.0), 0.02)
    for k, v in s.items():
        seen[k] = seen.get(k, 0) + v
    for name, (omega, phase) in PIVOT_SCENARIOS.items():
        sim, s = _sample_states(params, omega, phase, 0.03)
        assert s.get(name, 0) > 10, (name, s)
        # it left rest directly into the pivot: a 'slip' event with the pivot leg's index
        leg = 'ABC'.index(name[-1])
        assert any(kind == 'slip' and i == leg for (_t, kind, i) in sim.pop_events())
        for k, v in s.items():
            seen[k] = seen.get(k, 0) + v
    missing = [state for state in STATES if seen.get(state, 0) == 0]
    assert not missing, f'states never observed: {missing}; seen {seen}'


def test_pivot_about_B_matches_reference(params):
    omega, phase = PIVOT_SCENARIOS['pivot_B']
    T = 0.03
    sol = Reference(params).run(_constant_speeds(omega, phase), 0.0, T,
                                max_step=_period(omega) / 50)
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    sim.set_motor_speeds(omega)
    worst = 0.0
    scale = 0.0
    k = 0
    while sim.t < T - 1e-12:
        sim.advance(2e-5)
        k += 1
        if k % 50 == 0:
            ref = sol(sim.t)[:3]
            scale = max(scale, abs(ref[2]))
            worst = max(worst, abs(sim.pose[2] - ref[2]))
            # rotation about leg B (x = -2H/3): the CM moves on a circle about it
            assert abs(sim.pose[0]) < 1e-4 * abs(sim.pose[1]) + 1e-15
    assert scale > 1e-4
    assert worst < 5e-3 * scale, (worst, scale)


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_V = load_params().motor.V_nominal
_W = 10218.0 * RPM

# Inputs that must run to their end (no error, no tipping, finite poses): label -> run.
# Run in one child interpreter, so that an integration that grinds to a halt (an event
# loop that no longer advances time) fails these tests instead of stalling the suite.
ISOLATED_RUNS = {}
for _deg, _rpm in [(180.0, 10500.0), (90.0, 9500.0), (120.0, 9500.0), (30.0, 9500.0),
                   (150.0, 10000.0)]:
    ISOLATED_RUNS[f'D/F at {_rpm:.0f} rpm, D {_deg:.0f} deg ahead'] = dict(
        duration=0.02, omega=(-_rpm * RPM, 0.0, _rpm * RPM),
        phase=(math.radians(_deg), 0.0, 0.0), dt=2e-5)
for _factor in (1.005, 1.02, 0.9):          # Sec. 7.2: non-synchronised actuators
    ISOLATED_RUNS[f'voltages (-V, 0, {_factor} V)'] = dict(
        duration=0.3, voltage=(-_V, 0.0, _factor * _V), dt=1e-3)
for _phase in (0.05, 0.3):
    ISOLATED_RUNS[f'voltages (-V, 0, V), D phase {_phase} rad'] = dict(
        duration=0.2, voltage=(-_V, 0.0, _V), phase=(_phase, 0.0, 0.0), dt=1e-3)
for _factor in (1.02, 0.95, 0.9):
    ISOLATED_RUNS[f'speeds D = -10218 rpm, F = {_factor} x 10218 rpm'] = dict(
        duration=0.1, omega=(-_W, 0.0, _factor * _W), dt=1e-3)

# The child's CPU-time limit (RLIMIT_CPU): all the runs together take some 20-40 s of CPU
# here, so a limit several times that only stops an integration that stalls.  CPU time,
# not wall time, so a busy machine does not make the runs fail.
ISOLATED_CPU_LIMIT_S = 300

ISOLATED = textwrap.dedent("""
    import json, sys, time
    from vibrobot_ros.params import load_params
    from vibrobot_ros.physics.simulation import PlatformSimulator, SimulationError
    for label, args in json.loads(sys.argv[1]).items():
        start = time.process_time()
        sim = PlatformSimulator(load_params())
        sim.reset(phases=args.get('phase', (0.0, 0.0, 0.0)))
        if args.get('omega') is not None:
            sim.set_motor_speeds(args['omega'])
        else:
            sim.set_voltages(args['voltage'])
        out = {'label': label}
        try:
            while sim.t < args['duration'] - 1e-12:
                sim.advance(args['dt'])
        except SimulationError as exc:
            out['error'] = str(exc)
            out['events'] = sim.pop_events()[-4:]
        out.update(t=sim.t, pose=sim.pose.tolist(), tipped=sim.tipped, state=sim.state,
                   cpu_s=time.process_time() - start)
        print(json.dumps(out), flush=True)
""")


@pytest.fixture(scope='module')
def isolated_runs():
    """Run every ISOLATED_RUNS case in one child; label -> its result (missing: not reached)."""
    import resource

    def limit_cpu():
        resource.setrlimit(resource.RLIMIT_CPU, (ISOLATED_CPU_LIMIT_S, ISOLATED_CPU_LIMIT_S))

    proc = subprocess.run([sys.executable, '-c', ISOLATED, json.dumps(ISOLATED_RUNS)],
                          cwd=ROOT, text=True, capture_output=True, preexec_fn=limit_cpu,
                          timeout=3600)
    results = {}
    for line in proc.stdout.splitlines():
        out = json.loads(line)
        results[out['label']] = out
    return results, proc


@pytest.mark.parametrize('label', list(ISOLATED_RUNS))
def test_valid_inputs_run_to_their_end(isolated_runs, label):
    """Any phase difference or speed mismatch below tipping is a valid input: it must run."""
    results, proc = isolated_runs
    if label not in results:
        why = (f'the child was stopped after {ISOLATED_CPU_LIMIT_S} s of CPU (an integration '
               'that stalls)' if proc.returncode < 0 else f'exit status {proc.returncode}')
        pytest.fail(f'{label}: not finished: {why}; {proc.stderr[-2000:]}')
    out = results[label]
    if 'error' in out:
        pytest.fail(f'{label}: {out["error"]}; last events {out["events"]}')
    assert out['t'] >= ISOLATED_RUNS[label]['duration'] - 1e-9
    assert all(math.isfinite(v) for v in out['pose'])
    assert not out['tipped'], out
    omega = ISOLATED_RUNS[label].get('omega')
    if omega is not None:
        assert max(abs(w) for w in omega) < an.omega_tip(load_params().platform)


# --- determinism ------------------------------------------------------------------------------

def test_deterministic_ideal_speeds(params):
    w = 10218.0 * RPM
    kw = dict(omega=(-w, 0.0, 1.01 * w), phase=(0.3, 0.0, 0.0))
    r1 = simulate(params, 0.03, **kw)
    r2 = simulate(params, 0.03, **kw)
    assert np.array_equal(r1.pose, r2.pose)
    assert np.array_equal(r1.twist, r2.twist)
    assert np.array_equal(r1.cycles, r2.cycles)
    assert r1.events == r2.events
    assert np.abs(r1.pose).max() > 0.0


def test_deterministic_voltages(params):
    V = params.motor.V_nominal
    r1 = simulate(params, 0.15, voltage=(-V, 0.0, V))
    r2 = simulate(params, 0.15, voltage=(-V, 0.0, V))
    assert np.array_equal(r1.pose, r2.pose)
    assert np.array_equal(r1.motor_speed, r2.motor_speed)
    assert r1.events == r2.events
    assert np.abs(r1.pose).max() > 0.0


# --- leg forces -------------------------------------------------------------------------------

def _applied(platform, sim):
    """Planar load (F (2), Mz) of the motors on the base and the normal-force total."""
    p = platform
    th, om, al = sim.motor_angles, sim.motor_speeds, sim.inputs
    s = p.m * p.r * (om ** 2 * np.sin(th) - al * np.cos(th))
    F = np.array([np.sum(-np.sin(PHI) * s), np.sum(np.cos(PHI) * s)])
    Nsum = p.weight + p.m * p.r * np.sum(om ** 2 * np.cos(th) + al * np.sin(th))
    return F, p.motor_radius * s.sum(), Nsum


def _leg_velocities(platform, sim):
    legs = leg_positions(platform)
    vx, vy, wz = sim.body_twist
    return np.column_stack([vx - wz * legs[:, 1], vy + wz * legs[:, 0]])


def test_leg_forces_stuck_and_sliding(params, platform):
    w = 10218.0 * RPM
    legs = leg_positions(platform)
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((-w, 0.0, w))
    seen = set()
    for _ in range(400):
        sim.advance(3.1e-5)
        rep = sim.leg_forces()
        F, Mz, Nsum = _applied(platform, sim)
        fr, N = rep.friction, rep.normal
        assert rep.state == sim.state
        assert np.sum(N) == pytest.approx(Nsum, rel=1e-12)
        assert np.all(N > 0.0)
        seen.add(rep.state)
        if rep.state == 'stuck':
            scale = np.linalg.norm(F) + platform.weight
            assert np.allclose(fr.sum(axis=0), -F, rtol=0.0, atol=1e-12 * scale)
            moment = np.sum(legs[:, 0] * fr[:, 1] - legs[:, 1] * fr[:, 0])
            assert moment == pytest.approx(-Mz, abs=1e-12 * scale * platform.leg_radius)
            assert 0.0 <= rep.utilisation < 1.0
            assert not rep.sliding.any()
            assert np.all(np.hypot(fr[:, 0], fr[:, 1]) <= platform.mu * N * (1.0 + 1e-9))
        elif rep.state == 'sliding':
            assert rep.sliding.all()
            assert math.isnan(rep.utilisation)
            mag = np.hypot(fr[:, 0], fr[:, 1])
            assert np.allclose(mag, platform.mu * N, rtol=1e-12, atol=0.0)
            v = _leg_velocities(platform, sim)
            cosang = np.sum(fr * v, axis=1) / (mag * np.hypot(v[:, 0], v[:, 1]))
            assert np.allclose(cosang, -1.0, atol=1e-9)
    assert seen == {'stuck', 'sliding'}


def test_leg_forces_in_pivot(params, platform):
    omega, phase = PIVOT_SCENARIOS['pivot_B']
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    sim.set_motor_speeds(omega)
    n_pivot = 0
    while sim.t < 0.03 - 1e-12:
        sim.advance(2e-5)
        if sim.state != 'pivot_B':
            continue
        n_pivot += 1
        rep = sim.leg_forces()
        fr, N = rep.friction, rep.normal
        mag = np.hypot(fr[:, 0], fr[:, 1])
        assert rep.sliding.tolist() == [True, False, True]
        assert np.allclose(mag[[0, 2]], platform.mu * N[[0, 2]], rtol=1e-12, atol=0.0)
        assert mag[1] <= platform.mu * N[1] * (1.0 + 1e-9)
        v = _leg_velocities(platform, sim)
        assert np.hypot(*v[1]) <= 1e-9 * np.hypot(*v[0])     # leg B at rest
    assert n_pivot > 10


# --- bad input -------------------------------------------------------------------------------

@pytest.mark.parametrize('omega', [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0),
                                   (0.0, 0.0, -math.inf), (1.0, 2.0), (1.0, 2.0, 3.0, 4.0),
                                   'abc'])
def test_bad_motor_speeds(params, omega):
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError, match='omega'):
        sim.set_motor_speeds(omega)


def test_bad_alpha(params):
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError, match='alpha'):
        sim.set_motor_speeds((0.0, 0.0, 0.0), alpha=(0.0, math.nan, 0.0))


@pytest.mark.parametrize('volts', [(1.0, 1.0), (1.0,) * 4, (math.nan, 0.0, 0.0)])
def test_bad_voltages(params, volts):
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError, match='voltages'):
        sim.set_voltages(volts)


@pytest.mark.parametrize('duration', [-1.0, math.nan, math.inf])
def test_bad_advance(params, duration):
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError, match='duration'):
        sim.advance(duration)
    with pytest.raises(ValueError):
        sim.advance_to(math.nan)


@pytest.mark.parametrize('pose', [(math.nan, 0.0, 0.0), (0.0, 0.0, math.inf), (0.0, 0.0)])
def test_bad_reset(params, pose):
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError, match='pose'):
        sim.reset(pose=pose)


def test_bad_simulate_arguments(params):
    with pytest.raises(ValueError):
        simulate(params, 0.01)                                        # neither input
    with pytest.raises(ValueError):
        simulate(params, 0.01, omega=(1.0, 0.0, 0.0), voltage=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='duration'):
        simulate(params, -0.01, omega=(1.0, 0.0, 0.0))
    sim = PlatformSimulator(params)
    with pytest.raises(ValueError):
        sim.set_reference_motor(3)


def test_inputs_do_not_move_a_platform_at_rest_below_omega_sl(params, platform):
    """Voltage for a speed below omega_sl: the platform never moves (static mode)."""
    V = voltage_for_speed(params.motor, 0.9 * an.omega_sl(platform))
    sim = PlatformSimulator(params)
    sim.set_voltages((-V, 0.0, V))
    sim.advance(0.3)
    assert np.all(sim.pose == 0.0)
    assert sim.state == 'stuck'
    assert 'slip' not in sim.event_counts
