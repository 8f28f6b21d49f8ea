"""
``vibrobot reproduce``: the figure files, the data behind them, and the comparison table.

The command runs as a subprocess and must write every figure and the table;
the data of the key figures are checked against the paper's equations
(Fig. 2's exact 1-DOF stick-slip events, Fig. 7's tangency at omega_sl,
Fig. 12's characteristic angles and zero net motion), and every table row
must carry the paper's value, ours and, where they differ, an explanation.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibrobot_ros import analysis as an
from vibrobot_ros.params import load_params
from vibrobot_ros.reproduce import FIGURE_IDS, parse_only
from vibrobot_ros.reproduce.comparison import build_rows, Row
from vibrobot_ros.reproduce.data import inverse_step, Reproduction
from vibrobot_ros.reproduce.one_dof import OneDof

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RPM = 2.0 * math.pi / 60.0
FIGURE_FILES = (
    'fig02_one_dof.png', 'fig07_actuation_vs_coulomb.png', 'fig12_closed_orbit.png',
    'fig13_leg_friction.png', 'fig14_translation_120deg.png', 'fig15_rotation.png',
    'fig16_phase_difference.png', 'fig17_transient.png', 'fig18_path_x.png',
    'fig19_path_psi.png',
)


def _vibrobot(*args, cwd=ROOT):
    return subprocess.run([sys.executable, '-m', 'vibrobot_ros.cli', *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def repro(params):
    return Reproduction(params)


@pytest.fixture(scope='module')
def rows(repro):
    return build_rows(repro)


# --- the command ----------------------------------------------------------------------------

def test_reproduce_writes_every_figure_and_the_table(tmp_path):
    out = tmp_path / 'out'
    res = _vibrobot('reproduce', '-o', str(out))
    assert res.returncode == 0, res.stderr
    for name in FIGURE_FILES:
        path = out / name
        assert path.is_file(), f'{name} missing; stdout:\n{res.stdout}'
        with open(path, 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n', name
        assert path.stat().st_size > 20000, name      # a real plot, not an empty canvas
        assert f'wrote {path}' in res.stdout           # every file is printed
    md = (out / 'comparison.md').read_text(encoding='utf-8')
    table = json.loads((out / 'comparison.json').read_text(encoding='utf-8'))
    assert '| Quantity |' in md and 'ω_c, translation' in md
    assert len(table) == md.count('\n| ') - 1 > 30  # one Markdown line per row (+ header rule)
    for row in table:
        assert {'quantity', 'source', 'paper', 'ours', 'unit', 'tol', 'agrees',
                'explanation', 'difference'} <= set(row)
    # the table is printed too, and the time
    assert '| ω_sl, translation |' in res.stdout
    assert 'files in' in res.stdout and res.stdout.rstrip().endswith(' s')


def test_reproduce_only_selected(tmp_path):
    out = tmp_path / 'sel'
    res = _vibrobot('reproduce', '-o', str(out), '--only', 'fig7,2')
    assert res.returncode == 0, res.stderr
    assert sorted(os.listdir(out)) == ['fig02_one_dof.png', 'fig07_actuation_vs_coulomb.png']
    bad = _vibrobot('reproduce', '-o', str(tmp_path / 'bad'), '--only', '12,99')
    assert bad.returncode == 2
    assert bad.stderr.strip().count('\n') == 0 and "'99'" in bad.stderr
    assert not (tmp_path / 'bad').exists()


def test_parse_only():
    assert parse_only(None) == list(FIGURE_IDS)
    assert parse_only('Fig. 12, fig07,18,table') == ['12', '7', '18', 'table']
    with pytest.raises(ValueError, match='unknown figure'):
        parse_only('3')


# --- Fig. 2: the exact 1-DOF model ----------------------------------------------------------

def _eq18_theta1(model):
    """Eq. 18 in 1-DOF form: F_f = -mu Q + P (sin - mu cos), alpha = pi - atan(1/mu)."""
    P = model.m * model.r * model.omega ** 2
    lam = model.mu * (model.M + model.m) * model.g / P
    rho = math.sqrt(1.0 + model.mu ** 2)
    return math.pi - math.atan(1.0 / model.mu) - math.acos(lam / rho)


def test_one_dof_events_are_exact():
    model = OneDof()
    run = model.solve(cycles=4.0)
    w, P = model.omega, model.load
    kinds = [e[1] for e in run.events]
    assert kinds[:3] == ['slip', 'reverse', 'stick']   # locomotion with a direct reversal
    for t, kind, direction in run.events:
        theta = t * w
        v, y, _d = model.state_at(run, theta)
        if kind == 'slip':
            # Eq. 3: sliding starts exactly where |f_oy| reaches the Coulomb level f_C
            gap = abs(model.actuation(theta)) - model.coulomb(theta)
            assert abs(gap) < 1e-12 * P, (kind, gap)
            assert direction == np.sign(model.actuation(theta))
        else:
            # the platform stops: the closed-form velocity of the ending phase is zero
            before = [ph for ph in run.phases if ph.theta0 < theta][-1]
            v_end = float(model._v(before, theta))
            assert abs(v_end) < 1e-13 * np.abs(run.velocity).max()   # rounding of the closed form
    # the first slip is Eq. 18 (1-DOF form), computed independently
    assert run.events[0][0] * w == pytest.approx(_eq18_theta1(model), abs=1e-13)


def test_one_dof_matches_eq20_and_an_ode_solver():
    model = OneDof()
    run = model.solve(cycles=1.0)
    w, P, Q, mu, inertia = model.omega, model.load, model.weight, model.mu, model.inertia
    th1 = run.events[0][0] * w
    th_stop = run.events[1][0] * w
    # Eq. 20 (1-DOF form): v(theta1 + phi) = {-mu Q phi + 2 P sin(phi/2) [sin - mu cos]} / (I w)
    phi = np.linspace(0.0, th_stop - th1, 50)
    half = phi / 2 + th1
    eq20 = (-mu * Q * phi + 2 * P * np.sin(phi / 2) * (np.sin(half) - mu * np.cos(half))) / (
        inertia * w)
    ours = np.array([model.state_at(run, th1 + p)[0] for p in phi])
    assert np.allclose(ours, eq20, rtol=0, atol=1e-12 * np.abs(eq20).max())

    # an independent ODE solution of the forward phase and its stop
    def rhs(theta, s):
        return [s[1] / w, (P * math.sin(theta) - mu * (Q + P * math.cos(theta))) / (inertia * w)]

    def stop(theta, s):
        return s[1] if theta > th1 + 1e-3 else 1.0
    stop.terminal, stop.direction = True, -1
    sol = solve_ivp(rhs, (th1, th1 + 2 * math.pi), [0.0, 0.0], events=stop, rtol=1e-12,
                    atol=1e-18, method='DOP853')
    assert sol.t_events[0][0] == pytest.approx(th_stop, abs=1e-8)
    y_stop = model.state_at(run, th_stop)[1]
    assert sol.y_events[0][0][0] == pytest.approx(y_stop, rel=1e-8)


def test_one_dof_friction_law_and_net_forward_step():
    model = OneDof()
    run = model.solve(cycles=5.0)
    stuck = run.direction == 0
    # Eq. 3: stuck, the friction balances f_oy within the Coulomb level; sliding, it is f_C
    assert np.all(np.abs(run.actuation[stuck]) <= run.coulomb[stuck] * (1 + 1e-12))
    assert np.allclose(run.friction[stuck], run.actuation[stuck])
    assert np.allclose(np.abs(run.friction[~stuck]), run.coulomb[~stuck])
    assert np.all(run.acceleration[stuck] == 0.0) and np.all(run.velocity[stuck] == 0.0)
    # Fig. 2(e): counterclockwise rotation, net displacement along +y, the same every cycle
    steps = np.diff(run.cycle_positions())
    assert len(steps) == 5 and np.all(steps > 0.0)
    assert np.ptp(steps) < 1e-12 * steps.mean()
    # the signals are continuous (no jump in position or velocity at the events)
    assert np.abs(np.diff(run.position)).max() < 1e-2 * np.ptp(run.position)


def test_one_dof_rejects_hopping_and_bad_values():
    model = OneDof()
    with pytest.raises(ValueError, match='hops'):
        OneDof(omega=1.01 * model.omega_hop)
    with pytest.raises(ValueError, match='mu'):
        OneDof(mu=-0.5)
    static = OneDof(omega=0.99 * model.omega_sl).solve(cycles=2.0)
    assert static.events == [] and np.all(static.position == 0.0)


# --- Fig. 7 and Fig. 12 --------------------------------------------------------------------

def test_fig07_touches_at_omega_sl(repro, params):
    d = repro.fig07
    prob = an.reduced_problem(params.platform)
    # at omega_sl (Eq. 15) the actuation force just reaches the Coulomb level, at 120 deg
    assert abs(d['tangency_gap']) < 1e-9 * d['weight_friction']
    assert math.degrees(d['tangency_theta']) == pytest.approx(120.0, abs=0.01)
    assert d['omega_sl'] / RPM == pytest.approx(8519.4, abs=0.05)
    theta = np.linspace(0.0, 2 * math.pi, 20001)
    below = prob.drive(theta, 0.999 * d['omega_sl']) - prob.friction_limit(
        theta, 0.999 * d['omega_sl'])
    assert below.max() < 0.0
    # at 9400 rpm it crosses at theta1 (slip) and gamma (deceleration)
    w = d['omega']
    for name in ('θ1', 'γ'):
        a = d['angles'][name]
        assert abs(prob.forward_force(a, w)) < 1e-12 * d['weight_friction']


def test_fig12_angles_and_zero_net_motion(repro):
    d = repro.fig12
    tr, cyc, w = d['trace'], d['cycle'], d['omega']
    assert cyc.mode == 'closed_orbit'
    # the simulator's events fall on the analytic theta1..theta4 (mass angle of motor F)
    expected = {'slip': [cyc.theta1, cyc.theta3], 'stick': [cyc.theta2, cyc.theta4]}
    seen = {'slip': [], 'stick': []}
    for t, kind, _i in tr.events:
        assert kind in seen, kind                      # no direct reversal: flat peaks
        seen[kind].append((t * w) % (2 * math.pi))
    for kind, angles in seen.items():
        assert len(angles) == 8
        for k, a in enumerate(angles):
            assert a == pytest.approx(expected[kind][k % 2], abs=1e-6), (kind, k)
    # positions at the marked angles: theta1 -> theta2 forward, theta3 -> theta4 back
    t_of = {n: [(a + 2 * math.pi * k) / w for k in range(4)]
            for n, a in (('θ1', cyc.theta1), ('θ2', cyc.theta2), ('θ3', cyc.theta3),
                         ('θ4', cyc.theta4))}
    x = {n: np.interp(ts, tr.t, tr.pose[:, 0]) for n, ts in t_of.items()}
    assert np.allclose(x['θ2'] - x['θ1'], cyc.forward, rtol=2e-3)
    assert np.allclose(x['θ4'] - x['θ3'], cyc.reverse, rtol=2e-3)
    assert cyc.forward + cyc.reverse == pytest.approx(0.0, abs=1e-12 * cyc.forward)
    net = np.diff(np.r_[0.0, tr.cycles[:, 1]])
    assert np.abs(net).max() < 1e-9 * cyc.forward      # zero net motion, every cycle
    # the flat parts: at rest between theta2 and theta3, and between theta4 and theta1
    v = tr.twist[:, 0]
    phase = (tr.t * w) % (2 * math.pi)
    flat = ((phase > cyc.theta2 + 1e-3) & (phase < cyc.theta3 - 1e-3)) | \
        (phase > cyc.theta4 + 1e-3) | (phase < cyc.theta1 - 1e-3)
    assert np.all(v[flat] == 0.0)


def test_fig14_and_fig15_steps(repro, params):
    d = repro.fig14
    assert d['direction_deg'] == pytest.approx(120.0, abs=0.01)
    assert d['step'] == pytest.approx(an.x_total(params.platform, 10218 * RPM), rel=5e-3)
    r = repro.fig15
    assert r['step'] == pytest.approx(an.psi_total(params.platform, 9740 * RPM), rel=5e-3)


def test_fig17_voltage_ramp(repro, params):
    d = repro.fig17
    top = np.interp(0.52, d['t'], d['speed'])
    assert top / RPM == pytest.approx(10000.0, rel=0.01)
    # static until the ramp reaches omega_sl: 0.52 s * 8519.4 / 10,000 = 0.443 s (~0.45 s)
    assert d['first_slip'] == pytest.approx(0.52 * an.omega_sl(params.platform) / (10000 * RPM),
                                            abs=0.005)
    assert d['final_state'] == 'stuck' and abs(d['speed'][-1]) < 1.0
    assert d['x_end'] > 0.0


# --- the comparison table ------------------------------------------------------------------

def test_rows_carry_paper_ours_and_explanations(rows):
    assert len(rows) > 30
    for r in rows:
        assert r.quantity and r.source
        assert r.paper not in (None, '') and r.ours not in (None, '')
        if r.difference is not None:
            # numeric rows: the verdict is the stated tolerance
            assert r.tol is not None and r.tol >= 0.0
            assert r.agrees == (abs(r.difference) <= r.tol), r
        if not r.agrees:
            assert len(r.explanation) > 20, f'unexplained disagreement: {r.quantity}'


def test_rows_key_numbers(rows, params):
    by = {r.quantity: r for r in rows}
    assert by['ω_sl, translation'].agrees and by['ω_sl, translation'].paper == 8519.4
    assert by['ω_c, translation'].agrees and by['ω_c, translation'].paper == 9685.6
    printed = by['ω_c from Eq. 28 as printed']
    assert not printed.agrees
    assert printed.ours == pytest.approx(9685.6 * math.sqrt(1.5), rel=1e-4)
    five = by['Sec. 8 part (i): step 5 µm']
    assert not five.agrees and 'ω_tip' in five.explanation
    # the largest step below omega_tip is below 5 um, and no speed below omega_tip reaches it
    assert five.ours < 5.0
    assert inverse_step(params.platform, 5e-6) is None
    assert inverse_step(params.platform, 0.5e-6) / RPM == pytest.approx(10173, abs=5)
    closed = by['closed orbit 9400 rpm: net displacement per cycle']
    assert closed.agrees and closed.ours < 1e-12


def test_row_default_tolerance_is_half_a_digit():
    assert Row('a', 's', 8519.4, 8519.44).agrees
    assert not Row('a', 's', 8519.4, 8519.46).agrees
    assert Row('a', 's', 0.00177, 0.001774).agrees
    with pytest.raises(ValueError):
        Row('a', 's', 'text', 1.0)


# --- issue 17: checked inputs, nothing left behind, one documented margin -------------------

@pytest.mark.parametrize('case', ['missing', 'long', 'tiny-steps'])
def test_failed_run_leaves_no_folder(tmp_path, case):
    path = tmp_path / f'{case}.yaml'
    if case == 'long':
        path.write_text('segments:\n  - kind: translate\n    distance: 1000.0\n')
    elif case == 'tiny-steps':     # 5 mm in 10 nm steps: 500,000 revolutions
        path.write_text('segments:\n  - kind: translate\n    distance: 5.0e-3\n'
                        '    step_size: 1.0e-8\n')
    out = tmp_path / 'out'
    res = _vibrobot('reproduce', '-o', str(out), '--path', str(path))
    assert res.returncode == 2, res.stdout[-2000:] + res.stderr[-2000:]
    (line,) = res.stderr.strip().splitlines()
    assert {'missing': 'cannot read path file', 'long': '--max-path-length',
            'tiny-steps': 'revolutions'}[case] in line
    if case != 'missing':          # says how long it would take at the largest step
        assert 'largest step' in line and 'platform time' in line
    assert not out.exists() and res.stdout == ''   # refused before any figure was made


def test_failure_keeps_a_folder_it_did_not_create(tmp_path):
    out = tmp_path / 'mine'
    out.mkdir()
    (out / 'notes.txt').write_text('keep')
    res = _vibrobot('reproduce', '-o', str(out), '--path', str(tmp_path / 'nope.yaml'))
    assert res.returncode == 2
    assert sorted(os.listdir(out)) == ['notes.txt']


def test_outputs_say_which_speed_margin(rows, repro):
    from vibrobot_ros.analysis.inverse import DEFAULT_SPEED_MARGIN
    from vibrobot_ros.cli.inverse import PLANNER_MARGIN_NOTE
    from vibrobot_ros.nodes.planner import PLANNER_SPEED_MARGIN
    assert repro.path['margin'] == DEFAULT_SPEED_MARGIN
    by = {r.quantity: r for r in rows}
    row = by['Sec. 8 part (ii): rotation step 0.2 mrad, speed']
    assert "board's speed margin (3 % below ω_hop" in row.explanation
    assert f'{PLANNER_SPEED_MARGIN * 100:g} %' in PLANNER_MARGIN_NOTE
    assert f'{DEFAULT_SPEED_MARGIN * 100:g} %' in PLANNER_MARGIN_NOTE
