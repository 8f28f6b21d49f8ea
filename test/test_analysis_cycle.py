"""The closed-form stick-slip cycle against quadrature, an ODE integration and Eq. 38-39."""

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from vibrobot_ros import analysis as an
from vibrobot_ros.params import load_params

TWO_PI = 2.0 * math.pi

# (kind, rpm): the paper's examples (Sec. 7.2) and a few more
CASES = [('translation', 9400.0), ('translation', 9800.0), ('translation', 10218.0),
         ('translation', 10700.0), ('rotation', 8600.0), ('rotation', 9740.0),
         ('rotation', 9830.0)]


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def platform(params):
    return params.platform


def _forces(prob, w):
    return (lambda t: prob.forward_force(t, w)), (lambda t: prob.reverse_force(t, w))


@pytest.mark.parametrize('kind, rpm', CASES)
def test_characteristic_angles(platform, kind, rpm):
    prob = an.reduced_problem(platform, kind)
    w = an.rpm_to_rad_s(rpm)
    sol = an.solve_cycle(platform, w, kind)
    ff, fr = _forces(prob, w)
    scale = prob.static_friction
    assert ff(sol.theta1) == pytest.approx(0.0, abs=1e-12 * scale)
    assert ff(sol.gamma) == pytest.approx(0.0, abs=1e-12 * scale)
    assert fr(sol.theta3) == pytest.approx(0.0, abs=1e-12 * scale)
    assert ff(sol.theta1 + 1e-6) > 0.0 and ff(sol.gamma + 1e-6) < 0.0
    assert fr(sol.theta3 + 1e-6) < 0.0
    assert sol.theta1 < sol.gamma < sol.theta2 < sol.theta4 < sol.theta1 + TWO_PI
    assert sol.reverse_start < sol.theta4
    # F_r(theta3 + xi) = -F_f(theta1 + xi): the mirror symmetry behind Eq. 23
    xi = np.linspace(0.0, TWO_PI, 50)
    assert np.allclose(fr(sol.theta3 + xi), -ff(sol.theta1 + xi), atol=1e-12 * scale)


@pytest.mark.parametrize('kind, rpm', CASES)
def test_closed_forms_vs_quadrature(platform, kind, rpm):
    """x_forward and x_reverse against a double numeric quadrature of F / (I w^2)."""
    prob = an.reduced_problem(platform, kind)
    w = an.rpm_to_rad_s(rpm)
    sol = an.solve_cycle(platform, w, kind)
    ff, fr = _forces(prob, w)
    iw2 = prob.inertia * w * w
    t1, tr, t2, t4 = sol.theta1, sol.reverse_start, sol.theta2, sol.theta4

    tol = 1e-13 * prob.static_friction

    def u_f(t):
        return quad(ff, t1, t, epsabs=tol, epsrel=1e-12)[0] / iw2

    def u_r(t):
        return quad(fr, tr, t, epsabs=tol, epsrel=1e-12)[0] / iw2

    assert abs(u_f(t2)) < 1e-9 * u_f(0.5 * (t1 + t2))  # forward velocity back at 0
    assert abs(u_r(t4)) < 1e-9 * abs(u_r(0.5 * (tr + t4)))
    x_f = quad(u_f, t1, t2, epsabs=0.0, epsrel=1e-12)[0]
    x_r = quad(u_r, tr, t4, epsabs=0.0, epsrel=1e-12)[0]
    assert sol.forward == pytest.approx(x_f, rel=1e-9)
    assert sol.reverse == pytest.approx(x_r, rel=1e-9)
    assert sol.forward > 0.0 > sol.reverse


def _stick_slip_ode(prob, w, scale=1e6):
    """
    Integrate the 1-DOF stick-slip ODE over one cycle, from the raw D and C only.

    Returns (total, list of (phase, start, end, displacement)) in m (or rad).
    Sliding: I w^2 x'' = D - sgn(x') C; stuck while |D| <= C.  x is
    integrated in units of 1/scale.
    """
    iw2 = prob.inertia * w * w

    def drive(t):
        return float(prob.drive(t, w))

    def limit(t):
        return float(prob.friction_limit(t, w))

    def next_crossing(g, start, stop):
        """First angle in (start, stop) where g rises through zero (found by sampling)."""
        grid = np.linspace(start, stop, 20001)
        values = np.array([g(t) for t in grid])
        idx = np.nonzero((values[:-1] <= 0.0) & (values[1:] > 0.0))[0]
        if len(idx) == 0:
            return None
        i = idx[0]
        return brentq(g, grid[i], grid[i + 1], xtol=1e-15)

    # forward sliding first starts where D - C rises through zero
    theta = next_crossing(lambda t: drive(t) - limit(t), 0.0, TWO_PI)
    end = theta + TWO_PI
    phases, x = [], 0.0
    sense = 1.0
    while theta < end:
        def rhs(t, y, sense=sense):
            return [y[1], scale * (drive(t) - sense * limit(t)) / iw2]

        def stop(t, y):
            return y[1]
        stop.terminal = True
        stop.direction = -sense
        out = solve_ivp(rhs, (theta, end), [0.0, 0.0], method='DOP853', events=stop,
                        rtol=1e-13, atol=1e-14, dense_output=False)
        t_stop = out.t_events[0][0] if len(out.t_events[0]) else out.t[-1]
        dx = (out.y_events[0][0][0] if len(out.t_events[0]) else out.y[0, -1]) / scale
        phases.append(('forward' if sense > 0 else 'reverse', theta, t_stop, dx))
        x += dx
        theta = t_stop
        if theta >= end - 1e-12:
            break
        # at rest: does it slide on at once the other way, or stick?
        if sense > 0 and drive(theta) + limit(theta) < 0.0:
            sense = -1.0
            continue
        if sense < 0 and drive(theta) - limit(theta) > 0.0:
            sense = 1.0
            continue
        if sense > 0:  # stuck until D + C falls through zero
            nxt = next_crossing(lambda t: -(drive(t) + limit(t)), theta + 1e-9, end)
            if nxt is None:
                break
            phases.append(('stuck', theta, nxt, 0.0))
            theta, sense = nxt, -1.0
        else:  # stuck until the next cycle starts at theta1 + 2 pi
            phases.append(('stuck', theta, end, 0.0))
            break
    return x, phases


def test_ode_integration_locomotion_10218(platform):
    prob = an.reduced_problem(platform, 'translation')
    w = an.rpm_to_rad_s(10218.0)
    sol = an.solve_cycle(platform, w)
    total, phases = _stick_slip_ode(prob, w)
    kinds = [p[0] for p in phases]
    assert kinds[:2] == ['forward', 'reverse']  # no rest between: theta2 = theta3 (Fig. 9)
    assert phases[0][1] == pytest.approx(sol.theta1, abs=1e-10)
    assert phases[0][2] == pytest.approx(sol.theta2, abs=1e-8)
    assert phases[1][2] == pytest.approx(sol.theta4, abs=1e-8)
    assert phases[0][3] == pytest.approx(sol.forward, rel=1e-7)
    assert phases[1][3] == pytest.approx(sol.reverse, rel=1e-7)
    assert total == pytest.approx(sol.total, rel=1e-6)
    assert total == pytest.approx(an.x_total(platform, w), rel=1e-6)


def test_ode_integration_rotation_9740(platform):
    prob = an.reduced_problem(platform, 'rotation')
    w = an.rpm_to_rad_s(9740.0)
    total, _ = _stick_slip_ode(prob, w)
    assert total == pytest.approx(an.psi_total(platform, w), rel=1e-6)


def test_ode_integration_closed_orbit_9400(platform):
    prob = an.reduced_problem(platform, 'translation')
    w = an.rpm_to_rad_s(9400.0)
    sol = an.solve_cycle(platform, w)
    total, phases = _stick_slip_ode(prob, w)
    assert [p[0] for p in phases] == ['forward', 'stuck', 'reverse', 'stuck']
    assert phases[1][2] == pytest.approx(sol.theta3, abs=1e-9)  # rest from theta2 to theta3
    assert phases[2][2] == pytest.approx(sol.theta4, abs=1e-8)
    assert abs(total) < 1e-7 * sol.forward


def test_closed_orbit_9400(platform):
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(9400.0))
    assert sol.mode == 'closed_orbit'
    assert sol.theta2 < sol.theta3
    assert abs(sol.total) <= 1e-15
    assert sol.forward > 0.5e-6
    assert sol.reverse == pytest.approx(-sol.forward, rel=1e-9)
    assert sol.theta4 - sol.theta3 == pytest.approx(sol.theta2 - sol.theta1, abs=1e-10)


def test_locomotion_10218(platform):
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(10218.0))
    assert sol.mode == 'locomotion'
    assert sol.theta2 > sol.theta3 and sol.reverse_start == sol.theta2
    assert sol.total > 0.0
    assert sol.total == pytest.approx(5.849e-7, rel=1e-3)
    assert sol.omega == an.rpm_to_rad_s(10218.0)
    # the sign of omega is ignored (the motor senses set the direction)
    assert an.x_total(platform, -sol.omega) == sol.total


def test_rotation_9740(platform):
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(9740.0), 'rotation')
    assert sol.mode == 'locomotion' and sol.kind == 'rotation'
    assert sol.total > 0.0
    assert an.psi_total(platform, an.rpm_to_rad_s(9740.0)) == sol.total


@pytest.mark.parametrize('kind', an.KINDS)
def test_monotonic_in_the_locomotion_range(platform, kind):
    low, high = an.omega_c(platform, kind), an.upper_limit(platform, kind)
    speeds = np.linspace(low, high, 60, endpoint=False)[1:]
    totals = np.array([an.solve_cycle(platform, w, kind).total for w in speeds])
    assert (totals > 0.0).all()
    assert (np.diff(totals) > 0.0).all()
    assert an.covered_limit(platform, kind) == an.upper_limit(platform, kind)


@pytest.mark.parametrize('kind', an.KINDS)
def test_zero_below_omega_c(platform, kind):
    speeds = np.linspace(0.0, an.omega_c(platform, kind), 30)
    for w in speeds:
        sol = an.solve_cycle(platform, w, kind)
        assert abs(sol.total) <= 1e-15
        assert sol.mode == ('static' if w <= an.omega_sl(platform, kind) else 'closed_orbit')
    sol = an.solve_cycle(platform, 0.5 * an.omega_sl(platform, kind), kind)
    assert sol.total == 0.0 and sol.forward == 0.0 and math.isnan(sol.theta1)


def test_above_tipping_and_hopping_raise(platform):
    with pytest.raises(ValueError, match='omega_tip'):
        an.solve_cycle(platform, an.omega_tip(platform))
    with pytest.raises(ValueError, match='rpm'):
        an.x_total(platform, an.rpm_to_rad_s(12000.0))
    with pytest.raises(ValueError, match='omega_hop'):
        an.psi_total(platform, an.rpm_to_rad_s(10000.0))
    for bad in (math.nan, math.inf, 'fast'):
        with pytest.raises(ValueError, match='omega'):
            an.solve_cycle(platform, bad)


def test_not_covered_regime_small_mu(params):
    p = params.replace(mu=0.1).platform
    top = an.covered_limit(p, 'translation')
    assert an.omega_c(p, 'translation') < top < an.omega_tip(p)
    assert an.solve_cycle(p, 0.999 * top).total > 0.0
    with pytest.raises(ValueError, match='not covered'):
        an.solve_cycle(p, 1.001 * top)


@pytest.mark.parametrize('rpm', [9700.0, 9900.0, 10218.0, 10500.0, 10750.0])
def test_eq38_agrees_in_locomotion(platform, rpm):
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(rpm))
    eq38 = an.eq38_x_total(platform, sol.omega, sol.theta1, sol.theta2, sol.theta4)
    assert eq38 == pytest.approx(sol.total, rel=1e-8, abs=1e-18)


@pytest.mark.parametrize('rpm', [8900.0, 9400.0, 9740.0, 9830.0])
def test_eq39_agrees_in_locomotion(platform, rpm):
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(rpm), 'rotation')
    eq39 = an.eq39_psi_total(platform, sol.omega, sol.theta1, sol.theta2, sol.theta4)
    assert eq39 == pytest.approx(sol.total, rel=1e-8, abs=1e-18)


@pytest.mark.parametrize('change', [{'mu': 0.3}, {'M': 0.2}, {'r': 0.0025}])
def test_eq38_agrees_for_other_parameters(params, change):
    p = params.replace(**change).platform
    w = 0.5 * (an.omega_c(p) + an.covered_limit(p))
    sol = an.solve_cycle(p, w)
    assert sol.mode == 'locomotion'
    eq38 = an.eq38_x_total(p, w, sol.theta1, sol.theta2, sol.theta4)
    assert eq38 == pytest.approx(sol.total, rel=1e-8)


def test_eq38_does_not_apply_to_the_closed_orbit(platform):
    # Eq. 38 assumes the reverse phase starts at theta2 (theta2 = theta3)
    sol = an.solve_cycle(platform, an.rpm_to_rad_s(9400.0))
    eq38 = an.eq38_x_total(platform, sol.omega, sol.theta1, sol.theta2, sol.theta4)
    assert abs(eq38) > 0.05 * sol.forward
