"""
Step per cycle with voltage-driven DC motors (analysis.motor_ripple), against the cycle analysis.

Constant-speed x_total (Eq. 39) is what the paper's inverse assumes.  With
DC motors at constant voltage (Eq. 11) the eccentric mass's gravity torque
ripples the speed within each revolution and the net step comes out short;
the angle-locked term (R/k_T) m g r sin(theta) cancels that torque.  These
tests run the physics core (no ROS).
"""

import math

import numpy as np
import pytest

from vibrobot_ros.analysis import omega_c, omega_tip, x_total
from vibrobot_ros.analysis.motor_ripple import angle_stop_tail, best_stop_phase, dc_step_ratio, \
    DcStepModel, stop_tail
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import gravity_compensation_voltage, voltage_for_speed

RPM = 2.0 * math.pi / 60.0
W = 10218.0 * RPM
TRANSLATION = (-1.0, 0.0, 1.0)     # D = -w, F = +w: along +x (Sec. 7.2)


@pytest.fixture(scope='module')
def params():
    return load_params()


def test_uncompensated_ripple_makes_the_step_short(params):
    ratio, w_mean = dc_step_ratio(params, TRANSLATION, W, 'translation')
    assert w_mean == pytest.approx(W, rel=1e-3)       # Eq. 11's steady speed
    assert 0.90 < ratio < 0.95


def test_full_compensation_gives_the_constant_speed_step(params):
    # a 1.6 V limit leaves room for the whole term: x_total to ~1e-4
    assert voltage_for_speed(params.motor, W) + gravity_compensation_voltage(params) < 1.6
    ratio, _ = dc_step_ratio(params, TRANSLATION, W, 'translation', gravity_compensation=1.0,
                             voltage_limit=1.6)
    assert ratio == pytest.approx(1.0, abs=2e-3)


def test_partial_compensation_at_the_voltage_limit(params):
    # 1.413 V of the 1.5 V limit leave 68 % of the term; the shortfall shrinks about
    # in proportion
    fraction = (1.5 - voltage_for_speed(params.motor, W)) / gravity_compensation_voltage(params)
    assert fraction == pytest.approx(0.683, abs=0.002)
    off, _ = dc_step_ratio(params, TRANSLATION, W, 'translation')
    part, _ = dc_step_ratio(params, TRANSLATION, W, 'translation', gravity_compensation=1.0)
    assert 1.0 - part == pytest.approx((1.0 - off) * (1.0 - fraction), rel=0.25)
    assert 0.96 < part < 0.99


def test_dc_step_model_follows_the_driver_settings(params):
    full = DcStepModel(params, samples=3, voltage_limit=1.6)
    off = DcStepModel(params, samples=3, gravity_compensation=0.0)
    w = 0.5 * (omega_c(params.platform, 'translation') + omega_tip(params.platform))
    ideal = x_total(params.platform, w)
    assert full.step(TRANSLATION, 'translation', w) == pytest.approx(ideal, rel=3e-3)
    assert off.step(TRANSLATION, 'translation', w) < 0.96 * ideal
    assert np.isfinite(off.ratio(TRANSLATION, 'translation', w))


def test_stop_tail_with_the_angle_terms(params):
    # the 20 V/s ramp-down after a stop moves the platform about 2.5 more steps, with or
    # without the terms (which ramp down with the voltages)
    step = x_total(params.platform, W)
    plain = stop_tail(params, TRANSLATION, 'translation', W, 20.0, 0.0)
    comp = stop_tail(params, TRANSLATION, 'translation', W, 20.0, 0.0,
                     gravity_compensation=1.0)
    assert 1.5 * step < plain < 4.0 * step and 1.5 * step < comp < 4.0 * step
    assert comp == pytest.approx(plain, rel=0.2)


@pytest.mark.parametrize('signs, kind, rpm', [(TRANSLATION, 'translation', 9800.0),
                                              ((1.0, 1.0, 1.0), 'rotation', 9000.0)])
def test_an_angle_stop_moves_the_platform_least_at_its_best_phase(params, signs, kind, rpm):
    # A cut to 0 V at once brakes the motors hard (back-EMF); where the eccentric masses
    # are then, the legs slip or not.  Near the best phase the tail is a fraction of a
    # step, at the worst one many steps (measured with Table 1: 0-0.4 vs ~40 steps).
    w = rpm * 2.0 * math.pi / 60.0
    model = DcStepModel(params, gravity_compensation=1.0)
    step = model.step(signs, kind, w)
    phase, tail = best_stop_phase(params, signs, kind, w, gravity_compensation=1.0)
    assert tail == pytest.approx(angle_stop_tail(params, signs, kind, w, phase,
                                                 gravity_compensation=1.0))
    assert 0.0 <= tail < 0.5 * step
    worst = max(angle_stop_tail(params, signs, kind, w, phase + math.pi * k / 4.0,
                                gravity_compensation=1.0) for k in range(1, 8))
    assert worst > 5.0 * step
    # a little off the phase (the partner motors' phase error) is still a small tail
    for off in (-0.2, 0.2):
        assert angle_stop_tail(params, signs, kind, w, phase + off,
                               gravity_compensation=1.0) < 1.5 * step
