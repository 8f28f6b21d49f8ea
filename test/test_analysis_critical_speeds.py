"""Critical speeds of Sec. 5 against the paper's numbers and first-principles identities."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vibrobot_ros import analysis as an
from vibrobot_ros.params import load_params

RPM = 2.0 * math.pi / 60.0

# parameter variations for the identities (keys of config/platform.yaml)
VARIATIONS = [
    {}, {'mu': 0.3}, {'mu': 0.7}, {'M': 0.08}, {'M': 0.2}, {'r': 0.0012}, {'r': 0.0025},
    {'mu': 0.4, 'M': 0.15, 'r': 0.002},
]


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def platform(params):
    return params.platform


def test_rpm_helpers():
    assert an.RPM == pytest.approx(RPM)
    assert an.rpm_to_rad_s(60.0) == pytest.approx(2.0 * math.pi)
    assert an.rad_s_to_rpm(an.rpm_to_rad_s(9685.6)) == pytest.approx(9685.6)


def test_omega_sl_table2(platform):
    # Sec. 7.2: "according to Eq. (15), the lower bound is omega_sl = 8519.4 rpm"
    assert an.rad_s_to_rpm(an.omega_sl(platform, 'translation')) == pytest.approx(
        8519.4, rel=5e-4)


def test_omega_c_table2(platform):
    # Sec. 7.2: "the upper bound of the closed orbit mode is omega_c = 9685.6 rpm"
    assert an.rad_s_to_rpm(an.omega_c(platform, 'translation')) == pytest.approx(
        9685.6, rel=5e-4)


def test_eq28_as_printed_does_not_give_9685_6(platform):
    p = platform
    mu, Q, mr = p.mu, p.weight, p.m * p.r
    c = math.atan(math.sqrt(3.0) / (2.0 * mu))  # acot(2 mu / sqrt(3))
    bracket = 3.0 - 4.0 * math.sqrt(3.0) * mu * c + (3.0 + 4.0 * mu ** 2) * c ** 2
    printed = math.sqrt(mu * Q / (2.0 * mr)) * bracket ** 0.25  # Eq. 28, 2 m r
    corrected = math.sqrt(mu * Q / (3.0 * mr)) * bracket ** 0.25  # 3 m r
    assert abs(printed / RPM - 9685.6) > 1000.0
    assert corrected == pytest.approx(an.omega_c(p, 'translation'), rel=1e-12)


@pytest.mark.parametrize('change', VARIATIONS)
def test_omega_sl_formulas(params, change):
    p = params.replace(**change).platform
    mu, Q, mr = p.mu, p.weight, p.m * p.r
    # Eq. 15
    k = 2.0 * mu / math.sqrt(3.0)
    eq15 = math.sqrt(k * Q / (2.0 * mr * math.sqrt(1.0 + k * k)))
    assert an.omega_sl(p, 'translation') == pytest.approx(eq15, rel=1e-12)
    # Eq. 16, corrected: mu Q / (3 m r sqrt(9 a^2 + mu^2))
    rot = math.sqrt(mu * Q / (3.0 * mr * math.sqrt(9.0 * p.a ** 2 + mu ** 2)))
    assert an.omega_sl(p, 'rotation') == pytest.approx(rot, rel=1e-12)


@pytest.mark.parametrize('kind', an.KINDS)
@pytest.mark.parametrize('change', VARIATIONS)
def test_omega_sl_is_the_minimum_of_eq13(params, change, kind):
    """Sliding needs max over theta of D - C > 0; at omega_sl the maximum is zero."""
    p = params.replace(**change).platform
    prob = an.reduced_problem(p, kind)
    theta = np.linspace(0.0, 2.0 * math.pi, 200001)
    w = prob.omega_sl
    margin = prob.forward_force(theta, w) / prob.static_friction
    assert margin.max() == pytest.approx(0.0, abs=1e-9)
    assert (prob.forward_force(theta, 1.001 * w) > 0).any()
    assert not (prob.forward_force(theta, 0.999 * w) > 0).any()
    # and the angle of the first slip is beta + pi/2 (Eq. 14 with the right branch)
    assert theta[np.argmax(margin)] == pytest.approx(prob.theta_sl, abs=1e-4)


def test_eq14_principal_branch_is_wrong(platform):
    mu = platform.mu
    printed = math.atan(-math.sqrt(3.0) / (2.0 * mu))  # principal value, 4th quadrant

    def denominator(t):  # of Eq. 13
        return math.sqrt(3.0) * math.sin(t) - 2.0 * mu * math.cos(t)

    assert denominator(printed) < 0.0  # Eq. 13 has no real omega there
    right = math.atan2(math.sqrt(3.0), -2.0 * mu)
    assert right == pytest.approx(printed + math.pi)
    assert right == pytest.approx(an.reduced_problem(platform, 'translation').theta_sl)
    assert denominator(right) == pytest.approx(math.sqrt(3.0 + 4.0 * mu * mu))


@pytest.mark.parametrize('kind', an.KINDS)
@pytest.mark.parametrize('change', VARIATIONS)
def test_omega_c_is_where_theta2_meets_theta3(params, change, kind):
    p = params.replace(**change).platform
    wc = an.omega_c(p, kind)
    wsl = an.omega_sl(p, kind)
    assert wsl < wc
    at = an.solve_cycle(p, wc, kind) if wc < an.upper_limit(p, kind) else None
    if at is not None:
        assert at.theta2 == pytest.approx(at.theta3, abs=1e-9)

    # independent: brentq on omega of theta2 - theta3 from the forward velocity alone
    prob = an.reduced_problem(p, kind)

    def gap(w):
        lam = prob.slip_ratio(w)
        beta, s = prob.beta, math.asin(lam)
        t1 = beta + s

        def u(t):
            return -lam * (t - t1) - math.cos(t - beta) + math.cos(s)

        t2 = brentq(u, beta + math.pi - s, t1 + 2.0 * math.pi, xtol=1e-15)
        return t2 - (math.pi + s - beta)

    w_root = brentq(gap, wsl * (1.0 + 1e-9), 3.0 * wsl, xtol=1e-12)
    assert w_root == pytest.approx(wc, rel=1e-9)


def test_rotation_speeds_table2(platform):
    sl, c, hop = (an.rad_s_to_rpm(an.omega_sl(platform, 'rotation')),
                  an.rad_s_to_rpm(an.omega_c(platform, 'rotation')),
                  an.rad_s_to_rpm(an.omega_hop(platform)))
    assert sl == pytest.approx(8272.16, rel=1e-5)
    assert c == pytest.approx(8876.45, rel=1e-5)
    assert hop == pytest.approx(9837.3, rel=1e-5)
    assert sl < c < 9740.0 < hop  # the paper's rotation example is in locomotion


def test_omega_hop_eq33(platform):
    p = platform
    eq33 = math.sqrt(p.g * (3.0 + p.M / p.m) / (3.0 * p.r))
    assert an.omega_hop(p) == pytest.approx(eq33, rel=1e-12)
    # the rigid-body normal forces: all three legs lift together at theta = pi
    lift = an.lift_off(p, an.ROTATION)
    assert lift.omega == pytest.approx(eq33, rel=1e-9)
    assert lift.theta == pytest.approx(math.pi, abs=1e-6)
    assert lift.legs == ('A', 'B', 'C')
    N = an.leg_normal_forces(p, math.pi, eq33, an.ROTATION)
    assert np.allclose(N, 0.0, atol=1e-12)
    theta = np.linspace(0.0, 2.0 * math.pi, 721)
    N = np.array([an.leg_normal_forces(p, t, 0.99 * eq33, an.ROTATION) for t in theta])
    assert np.allclose(N, N[:, :1])  # equal on the three legs
    assert N.min() > 0.0


def test_normal_forces_are_linear_in_omega_squared(platform):
    theta = 2.3
    N0, N1, N2 = (an.leg_normal_forces(platform, theta, w) for w in (0.0, 700.0, 1400.0))
    assert np.allclose(N2 - N0, 4.0 * (N1 - N0), rtol=1e-12, atol=1e-15)
    assert N0.sum() == pytest.approx(platform.weight, rel=1e-12)


def test_omega_tip_numeric_vs_closed_form(platform):
    tip = an.omega_tip(platform)
    closed = an.omega_tip_closed_form(platform)
    assert tip == pytest.approx(closed, rel=1e-3)
    assert an.rad_s_to_rpm(closed) == pytest.approx(10752.0, rel=1e-3)
    lift = an.lift_off(platform)
    assert lift.omega == tip
    assert lift.legs == ('A', 'C')  # rotation about leg B at the rear
    N = an.leg_normal_forces(platform, lift.theta, tip)
    assert N[0] == pytest.approx(0.0, abs=1e-9) and N[2] == pytest.approx(0.0, abs=1e-9)
    assert N[1] > 0.1 * platform.weight  # B carries all the (reduced) load
    # tipping forward about edge AC (N_B = 0) needs a higher speed
    assert an.omega_tip_forward_closed_form(platform) > 1.4 * tip


def test_omega_tip_is_the_first_lift_off(platform):
    tip = an.omega_tip(platform)
    theta = np.linspace(0.0, 2.0 * math.pi, 3601)
    below = np.array([an.leg_normal_forces(platform, t, 0.999 * tip) for t in theta])
    above = np.array([an.leg_normal_forces(platform, t, 1.001 * tip) for t in theta])
    assert below.min() > 0.0
    assert above.min() < 0.0


@pytest.mark.parametrize('change', [{'a': 0.0}, {'a': 0.1}, {'a': 0.3}, {'h_o': 0.01},
                                    {'h_o': 0.0}])
def test_omega_tip_closed_forms_bound_the_numeric(params, change):
    p = params.replace(**change).platform
    first = min(an.omega_tip_closed_form(p), an.omega_tip_forward_closed_form(p))
    assert an.omega_tip(p) == pytest.approx(first, rel=1e-3)


@pytest.mark.parametrize('signs', [an.TRANSLATION_120, an.TRANSLATION_240])
def test_omega_tip_symmetry_120_deg(platform, signs):
    x = an.lift_off(platform, an.TRANSLATION_X)
    other = an.lift_off(platform, signs)
    assert other.omega == pytest.approx(x.omega, rel=1e-9)
    assert len(other.legs) == 2


def test_critical_speeds_dict(platform):
    speeds = an.critical_speeds(platform)
    assert set(speeds) == {'omega_sl_trans', 'omega_c_trans', 'omega_tip_trans',
                           'omega_sl_rot', 'omega_c_rot', 'omega_hop_rot'}
    rpm = {k: an.rad_s_to_rpm(v) for k, v in speeds.items()}
    assert rpm['omega_sl_trans'] < rpm['omega_c_trans'] < 10218.0 < rpm['omega_tip_trans']
    assert rpm['omega_sl_rot'] < rpm['omega_c_rot'] < 9740.0 < rpm['omega_hop_rot']
    assert speeds['omega_tip_trans'] == an.omega_tip(platform)


@pytest.mark.parametrize('rpm, kind, mode', [
    (0.0, 'translation', 'static'), (8000.0, 'translation', 'static'),
    (9400.0, 'translation', 'closed_orbit'), (-9400.0, 'translation', 'closed_orbit'),
    (10218.0, 'translation', 'locomotion'), (11000.0, 'translation', 'tipping'),
    (8000.0, 'rotation', 'static'), (8600.0, 'rotation', 'closed_orbit'),
    (9740.0, 'rotation', 'locomotion'), (10000.0, 'rotation', 'hopping'),
])
def test_classify(platform, rpm, kind, mode):
    assert an.classify(platform, an.rpm_to_rad_s(rpm), kind) == mode


def test_classify_boundaries(platform):
    for kind in an.KINDS:
        assert an.classify(platform, an.omega_sl(platform, kind), kind) == 'static'
        assert an.classify(platform, an.omega_c(platform, kind), kind) == 'closed_orbit'
    assert an.classify(platform, an.omega_tip(platform), 'translation') == 'tipping'
    assert an.classify(platform, an.omega_hop(platform), 'rotation') == 'hopping'


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, '1000', None, True])
def test_classify_rejects_bad_speed(platform, bad):
    with pytest.raises(ValueError, match='omega'):
        an.classify(platform, bad, 'translation')


def test_bad_kind(platform):
    with pytest.raises(ValueError, match="'translation'"):
        an.reduced_problem(platform, 'spin')
    with pytest.raises(ValueError, match='kind'):
        an.classify(platform, 1000.0, 'hover')


def test_accepts_params_or_platform(params):
    assert an.omega_c(params, 'rotation') == an.omega_c(params.platform, 'rotation')
    with pytest.raises(TypeError):
        an.omega_hop({'m': 1.0})
