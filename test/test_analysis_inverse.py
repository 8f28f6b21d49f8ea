"""
Open-loop inverse omega = f^-1(step) (Sec. 8, Eq. 41): accuracy, range and errors.

The forward function is ``analysis.cycle.solve_cycle`` (the closed forms of
Sec. 5 with brentq for theta2 and theta4), independent of the inverse's
Newton-Raphson iteration.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vibrobot_ros.analysis import (
    DEFAULT_SPEED_MARGIN, eq38_x_total, eq39_psi_total, InfeasibleStep, inverse_step,
    locomotion_range, omega_c, omega_hop, omega_tip, psi_total, reduced_problem, solve_cycle,
    StepRange, x_total,
)
from vibrobot_ros.analysis.critical_speeds import rpm_to_rad_s
from vibrobot_ros.params import load_params

KINDS = ('translation', 'rotation')
FORWARD = {'translation': x_total, 'rotation': psi_total}


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def platform(params):
    return params.platform


def _root(platform, kind, step, rng):
    """Speed of ``step`` by brentq on the forward function alone (independent of Newton)."""
    forward = FORWARD[kind]
    return brentq(lambda w: forward(platform, w) - step, rng.omega_min, rng.omega_max,
                  xtol=1e-15, rtol=8.9e-16)


def test_range_table2(platform):
    t = locomotion_range(platform)
    assert isinstance(t, StepRange) and t.kind == 'translation'
    assert DEFAULT_SPEED_MARGIN == 0.03
    assert t.omega_min == omega_c(platform)
    assert t.omega_max == pytest.approx(0.97 * omega_tip(platform), rel=1e-15)
    assert t.step_min == 0.0
    assert t.step_max == x_total(platform, t.omega_max)
    assert t.omega_min == pytest.approx(rpm_to_rad_s(9685.6), rel=1e-5)  # Sec. 7.2
    assert t.step_max == pytest.approx(1.0456e-6, rel=1e-4)
    r = locomotion_range(platform, 'rotation')
    assert r.omega_min == omega_c(platform, 'rotation')
    assert r.omega_max == pytest.approx(0.97 * omega_hop(platform), rel=1e-15)
    assert r.step_max == psi_total(platform, r.omega_max)
    assert r.step_max == pytest.approx(1.5068e-4, rel=1e-4)
    # the paper's Sec. 8 steps: 5 um and 0.2 mrad are above them, 0.5 um is inside
    assert not t.contains(5e-6) and t.contains(0.5e-6) and not r.contains(0.2e-3)


@pytest.mark.parametrize('kind', KINDS)
def test_step_is_monotonic_on_the_range(platform, kind):
    rng = locomotion_range(platform, kind)
    omegas = np.linspace(rng.omega_min, rng.omega_max, 3001)[1:]
    steps = np.array([FORWARD[kind](platform, w) for w in omegas])
    assert steps[0] > 0.0
    assert np.all(np.diff(steps) > 0.0)
    assert steps[-1] == rng.step_max


def _sweep(step_max):
    """Dense sweep of (0, step_max]: 400 linear and 160 log-spaced steps."""
    return np.unique(np.concatenate([np.linspace(0.0, 1.0, 401)[1:],
                                     np.logspace(-6.0, 0.0, 161)])) * step_max


@pytest.mark.parametrize('kind', KINDS)
def test_forward_of_inverse_over_the_range(platform, kind):
    rng = locomotion_range(platform, kind)
    excursion = solve_cycle(platform, rng.omega_min, kind).forward  # ~1.5 um / 7e-5 rad
    worst_omega, worst_step, iterations = 0.0, 0.0, []
    for step in _sweep(rng.step_max):
        sol = inverse_step(platform, step, kind)
        assert sol.kind == kind and sol.step == step
        assert rng.omega_min < sol.omega <= rng.omega_max
        total = FORWARD[kind](platform, sol.omega)
        assert sol.residual == total / step - 1.0
        if step >= 1e-2 * rng.step_max:
            assert abs(total - step) <= 1e-12 * step, (step, total / step - 1.0)
            worst_step = max(worst_step, abs(total / step - 1.0))
        else:
            # below 1e-2 step_max the forward function's own rounding dominates: a
            # difference of two excursions of ~`excursion`, whose end angles carry
            # brentq's 1e-14 rad; the inverse is still on the root (below)
            assert abs(total - step) <= 1e-12 * step + 1e-13 * excursion, (step, total)
        root = _root(platform, kind, step, rng)
        assert sol.omega == pytest.approx(root, rel=1e-12, abs=0.0)
        worst_omega = max(worst_omega, abs(sol.omega / root - 1.0))
        iterations.append(sol.iterations)
    assert worst_step < 1e-12 and worst_omega < 1e-12
    assert 1 <= min(iterations) and max(iterations) <= 6


@pytest.mark.parametrize('kind', KINDS)
def test_solution_satisfies_eq41(platform, kind):
    """The angles are the cycle's and Eq. 38 / 39 as printed give the step."""
    rng = locomotion_range(platform, kind)
    eq = eq38_x_total if kind == 'translation' else eq39_psi_total
    problem = reduced_problem(platform, kind)
    for fraction in (0.05, 0.3, 0.7, 1.0):
        step = fraction * rng.step_max
        sol = inverse_step(platform, step, kind)
        cyc = solve_cycle(platform, sol.omega, kind)
        assert cyc.mode == 'locomotion'
        assert sol.theta1 == pytest.approx(cyc.theta1, abs=1e-12)
        assert sol.theta2 == pytest.approx(cyc.reverse_start, abs=1e-12)
        assert sol.theta4 == pytest.approx(cyc.theta4, abs=1e-12)
        # f1: Eq. 13 -- the forward force F_f vanishes at theta1
        f1 = problem.forward_force(sol.theta1, sol.omega)
        assert abs(f1) < 1e-12 * problem.static_friction
        assert eq(platform, sol.omega, sol.theta1, sol.theta2, sol.theta4) == pytest.approx(
            step, rel=1e-11)


def test_infeasible_translation_states_the_range(platform):
    rng = locomotion_range(platform)
    with pytest.raises(InfeasibleStep) as info:
        inverse_step(platform, 5e-6)  # the paper's Sec. 8 step
    exc = info.value
    assert isinstance(exc, ValueError)
    assert exc.kind == 'translation' and exc.step == 5e-6 and exc.range == rng
    text = str(exc)
    assert '5 µm' in text and '1.04564 µm' in text and '1.04564e-06 m' in text
    assert '9685.6' in text and 'omega_tip' in text
    with pytest.raises(InfeasibleStep):
        inverse_step(platform, rng.step_max * (1.0 + 1e-12))


def test_infeasible_rotation_states_the_range(platform):
    with pytest.raises(InfeasibleStep) as info:
        inverse_step(platform, 0.2e-3, 'rotation')  # the paper's Sec. 8 step
    text = str(info.value)
    assert '0.2 mrad' in text and '0.150681 mrad' in text and 'omega_hop' in text
    assert info.value.range == locomotion_range(platform, 'rotation')


def test_end_of_range_is_feasible(platform):
    for kind in KINDS:
        rng = locomotion_range(platform, kind)
        sol = inverse_step(platform, rng.step_max, kind)
        assert sol.omega == pytest.approx(rng.omega_max, rel=1e-13)
        assert sol.omega <= rng.omega_max


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, 0.0, -1e-7, 'abc', '1e-7', None,
                                 True])
def test_bad_steps(platform, bad):
    with pytest.raises(ValueError) as info:
        inverse_step(platform, bad)
    assert not isinstance(info.value, InfeasibleStep)
    assert 'step' in str(info.value)


def test_bad_kind_margin_platform(platform):
    with pytest.raises(ValueError, match='kind'):
        inverse_step(platform, 1e-7, 'hop')
    with pytest.raises(ValueError, match='kind'):
        locomotion_range(platform, 'sideways')
    for margin in (-0.1, 1.0, math.nan, 'x'):
        with pytest.raises(ValueError, match='margin'):
            inverse_step(platform, 1e-7, margin=margin)
    with pytest.raises(TypeError):
        inverse_step(object(), 1e-7)


def test_margin(platform):
    wide = locomotion_range(platform, margin=0.01)
    narrow = locomotion_range(platform, margin=0.05)
    assert narrow.step_max < locomotion_range(platform).step_max < wide.step_max
    assert wide.omega_max == pytest.approx(0.99 * omega_tip(platform), rel=1e-15)
    sol = inverse_step(platform, 0.5 * (narrow.step_max + wide.step_max), margin=0.01)
    assert sol.omega > narrow.omega_max
    with pytest.raises(InfeasibleStep):
        inverse_step(platform, 0.5 * (narrow.step_max + wide.step_max), margin=0.05)
    # margin 0: up to (just below) the tipping speed itself
    edge = locomotion_range(platform, margin=0.0)
    assert edge.omega_max < omega_tip(platform)
    assert edge.omega_max == pytest.approx(omega_tip(platform), rel=1e-15)
    assert inverse_step(platform, edge.step_max, margin=0.0).omega <= edge.omega_max


def test_no_locomotion_range(platform):
    # 50 % below omega_tip is below omega_c: no step is possible
    rng = locomotion_range(platform, margin=0.5)
    assert not rng.feasible and rng.step_max == 0.0
    with pytest.raises(InfeasibleStep, match='no translation is possible'):
        inverse_step(platform, 1e-9, margin=0.5)


@pytest.mark.parametrize('changes', [{'mu': 0.4}, {'mu': 0.6, 'M': 0.08}, {'r': 0.0015}])
def test_other_platforms(params, changes):
    platform = params.replace(**changes).platform
    for kind in KINDS:
        rng = locomotion_range(platform, kind)
        assert rng.feasible
        for fraction in (0.02, 0.25, 0.6, 0.95):
            step = fraction * rng.step_max
            sol = inverse_step(platform, step, kind)
            assert abs(FORWARD[kind](platform, sol.omega) / step - 1.0) < 1e-12
            assert sol.omega == pytest.approx(_root(platform, kind, step, rng), rel=1e-12)


def test_params_and_platform_agree(params, platform):
    a = inverse_step(params, 4e-7)
    b = inverse_step(platform, 4e-7)
    assert a == b
    assert a.omega_rpm == pytest.approx(a.omega * 60.0 / (2.0 * math.pi))
