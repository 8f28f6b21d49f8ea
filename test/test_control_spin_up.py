"""
The spin-up profile of a block from rest (control/spin_up.py), through the driver's loop.

It runs the driver's own MotorController against the physics core: the checks here are
that it says what that run does (the speeds, the executor's count at them, the motion the
platform really makes), and that the creep it measures is the physics' own: the
constant-speed step model is exact at a steady speed but not while the motors accelerate.
"""

import math

import numpy as np
import pytest

from vibrobot_ros.analysis.motor_ripple import DcStepModel
from vibrobot_ros.control.motor_controller import ControllerConfig
from vibrobot_ros.control.spin_up import spin_up_profile
from vibrobot_ros.params import load_params

PARAMS = load_params()
RPM = 2.0 * math.pi / 60.0


@pytest.fixture(scope='module')
def model():
    return DcStepModel(PARAMS, 0.04, gravity_compensation=1.0, voltage_limit=1.5)


@pytest.fixture(scope='module')
def translation(model):
    w = 10275.0 * RPM
    signs = (-1.0, 0.0, 1.0)
    profile = spin_up_profile(PARAMS, (-w, 0.0, w),
                              lambda x: model.step(signs, 'translation', x), 'translation',
                              ControllerConfig(gravity_compensation=1.0))
    return w, profile


def test_the_profile_spins_up_to_the_planned_speed_and_counts_its_steps(translation, model):
    w, profile = translation
    n = len(profile.counted)
    assert n == len(profile.moved) == len(profile.speeds) and 40 < n < 150
    assert profile.speeds[0] < 0.5 * w                       # from rest
    np.testing.assert_allclose(profile.speeds[-10:], w, rtol=1e-3)   # settled (its end)
    # the count is the model's step at each revolution's speed: nothing below omega_c ...
    assert np.all(profile.counted[:10] < 1e-12)
    s_plan = model.step((-1.0, 0.0, 1.0), 'translation', w)
    np.testing.assert_allclose(profile.counted[-10:], s_plan, rtol=0.05)   # 0.1 % in speed
    # ... and at the steady end the platform moves what the model counts (to 1e-3)
    np.testing.assert_allclose(profile.moved[-10:], profile.counted[-10:], rtol=2e-3)


def test_the_spin_up_creeps_back_and_the_excess_is_the_difference(translation, model):
    w, profile = translation
    s_plan = model.step((-1.0, 0.0, 1.0), 'translation', w)
    # accelerating revolutions move the platform back (the eccentric masses' tangential
    # force), where the constant-speed model says 0: about 1.5 steps here
    assert np.min(profile.moved[:30]) < -0.05 * s_plan
    assert profile.excess == pytest.approx(np.sum(profile.counted) - np.sum(profile.moved))
    assert 0.5 * s_plan < profile.excess < 4.0 * s_plan


def test_position_places_a_spin_up_by_its_speed(translation):
    w, profile = translation
    k_half, k_full = profile.position(0.5 * w), profile.position(w)
    assert 0 <= k_half < k_full < len(profile.speeds)
    assert profile.speeds[k_half] >= 0.5 * w * (1 - 1e-3)
    assert k_half == 0 or profile.speeds[k_half - 1] < 0.5 * w * (1 - 1e-3)
    assert profile.position(1.1 * w) == len(profile.speeds)     # faster than it ever gets
