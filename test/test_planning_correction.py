"""Pose-feedback correction segments (planning.correction), ROS-free."""

import math

import pytest

from vibrobot_ros.params import load_params
from vibrobot_ros.planning import correction_segment, plan_path, pose_error

STEP_T, STEP_R = 0.7e-6, 1e-4


def test_translation_short_of_the_target_continues_in_the_body_frame():
    # heading 0.3 rad; the target lies 5 um further along the world direction 0.3 rad:
    # straight ahead in the body frame
    pose = (1e-6, 2e-6, 0.3)
    target = (pose[0] + 5e-6 * math.cos(0.3), pose[1] + 5e-6 * math.sin(0.3), 0.3)
    seg = correction_segment('translate', pose, target, STEP_T, 1e-6)
    assert seg.kind == 'translate'
    assert seg.distance == pytest.approx(5e-6, rel=1e-12)
    assert seg.direction == pytest.approx(0.0, abs=1e-9)
    assert seg.step_size == STEP_T and seg.angle == 0.0


def test_overshoot_goes_back():
    seg = correction_segment('translate', (10e-6, 0.0, 0.0), (6e-6, 0.0, 0.0), STEP_T, 0.0)
    assert seg.distance == pytest.approx(4e-6)
    assert abs(seg.direction) == pytest.approx(math.pi)
    # rotations: either way, the heading difference wrapped
    seg = correction_segment('rotate', (0.0, 0.0, 2.5e-3), (0.0, 0.0, 2e-3), STEP_R, 0.0)
    assert seg.kind == 'rotate' and seg.angle == pytest.approx(-0.5e-3)
    seg = correction_segment('rotate', (0.0, 0.0, math.pi - 1e-3), (0.0, 0.0, -math.pi + 1e-3),
                             STEP_R, 0.0)
    assert seg.angle == pytest.approx(2e-3)


def test_no_correction_within_the_threshold_or_one_step():
    assert correction_segment('translate', (0.0, 0.0, 0.0), (2e-6, 0.0, 0.0), STEP_T,
                              2.5e-6) is None
    assert correction_segment('translate', (0.0, 0.0, 0.0), (0.6e-6, 0.0, 0.0), STEP_T,
                              0.0) is None
    assert correction_segment('rotate', (0.0, 0.0, 0.0), (0.0, 0.0, 0.9e-4), STEP_R,
                              0.0) is None
    # position errors do not trigger a heading correction and vice versa
    assert correction_segment('rotate', (0.0, 0.0, 0.0), (1.0, 1.0, 0.0), STEP_R, 0.0) is None
    assert correction_segment('translate', (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), STEP_T,
                              0.0) is None


def test_pose_error_and_bad_input():
    assert pose_error('translate', (0.0, 0.0, 0.0), (3e-6, 4e-6, 1.0)) == pytest.approx(5e-6)
    assert pose_error('rotate', (0.0, 0.0, 3.0), (0.0, 0.0, -3.0)) == pytest.approx(
        2 * math.pi - 6.0)
    with pytest.raises(ValueError, match='kind'):
        pose_error('hop', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='finite'):
        correction_segment('translate', (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), STEP_T, 0.0)
    with pytest.raises(ValueError, match='step'):
        correction_segment('translate', (0.0, 0.0, 0.0), (1e-5, 0.0, 0.0), 0.0, 0.0)


def test_a_correction_plans_with_the_reverse_primitive():
    params = load_params()
    seg = correction_segment('translate', (104e-6, 0.0, 0.0), (100e-6, 0.0, 0.0), 0.4e-6, 0.0)
    plan = plan_path(params, [seg])
    (block,) = plan.blocks
    assert block.primitive.name == 'translate_180'
    assert block.cycles == 10
    assert block.delta[0] == pytest.approx(-4e-6, rel=1e-6)
