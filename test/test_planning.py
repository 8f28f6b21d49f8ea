"""
Planning: primitives checked against the physics core, path plans, step commands, path files.

The primitive directions are measured with ``physics.simulation.PlatformSimulator``
(ideal constant motor speeds, net motion between revolution marks after the
start transient), not taken from the planner's own table.
"""

import math
import os

import numpy as np
import pytest

from vibrobot_ros.analysis import (
    InfeasibleStep, inverse_step, lift_off, locomotion_range, omega_tip, psi_total, x_total,
)
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.simulation import PlatformSimulator
from vibrobot_ros.planning import (
    load_path, Plan, plan_path, plan_step_command, PRIMITIVES, ROTATIONS, Segment,
    TRANSLATIONS,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_PATH = os.path.join(ROOT, 'config', 'paper_path.yaml')
SHORT_PATH = os.path.join(ROOT, 'config', 'short_path.yaml')


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def platform(params):
    return params.platform


def _simulated_step(params, signs, omega, cycles=30, skip=5):
    """Mean (dx, dy, dpsi) per revolution at constant speeds signs * omega, after `skip`."""
    sim = PlatformSimulator(params)
    sim.reset()
    sim.set_motor_speeds(np.asarray(signs, dtype=float) * omega)
    sim.set_reference_motor(next(i for i, s in enumerate(signs) if s != 0))
    sim.advance((cycles + 1) * 2.0 * math.pi / omega)
    steps = np.diff(sim.cycles[:, 1:], axis=0)[skip:]
    assert len(steps) >= cycles - skip - 1 and not sim.tipped
    return steps.mean(axis=0), steps


def test_primitive_table():
    assert len(TRANSLATIONS) == 6 and len(ROTATIONS) == 2 and len(PRIMITIVES) == 8
    assert len({p.signs for p in PRIMITIVES}) == 8 and len({p.name for p in PRIMITIVES}) == 8
    degrees = sorted(round(math.degrees(p.direction)) % 360 for p in TRANSLATIONS)
    assert degrees == [0, 60, 120, 180, 240, 300]
    for p in TRANSLATIONS:
        assert p.kind == 'translation' and sorted(p.signs) == [-1, 0, 1]
    assert {p.sense for p in ROTATIONS} == {1, -1}
    assert all(p.kind == 'rotation' and len(set(p.signs)) == 1 for p in ROTATIONS)


@pytest.mark.parametrize('primitive', TRANSLATIONS, ids=lambda p: p.name)
def test_translation_direction_from_the_physics(params, platform, primitive):
    omega = inverse_step(params, 0.5e-6).omega
    mean, steps = _simulated_step(params, primitive.signs, omega)
    direction = math.atan2(mean[1], mean[0])
    err = (direction - primitive.direction + math.pi) % (2.0 * math.pi) - math.pi
    assert abs(err) < 1e-6, f'{primitive.name}: measured {math.degrees(direction):.6f} deg'
    # the step is the analytic x_total of the D/F translation (24 RK4 steps per cycle)
    assert math.hypot(mean[0], mean[1]) == pytest.approx(x_total(platform, omega), rel=1e-3)
    assert np.abs(steps[:, 2]).max() < 1e-15  # no rotation
    # the planner's delta agrees with it
    block = plan_step_command(params, 0.5e-6 * math.cos(primitive.direction),
                              0.5e-6 * math.sin(primitive.direction), 0.0, 10)
    assert block.primitive == primitive
    assert block.motor_omegas == pytest.approx(tuple(s * omega for s in primitive.signs))


@pytest.mark.parametrize('primitive', ROTATIONS, ids=lambda p: p.name)
def test_rotation_sense_from_the_physics(params, platform, primitive):
    omega = inverse_step(params, 1e-4, 'rotation').omega
    mean, steps = _simulated_step(params, primitive.signs, omega)
    assert np.sign(mean[2]) == primitive.sense
    assert abs(mean[2]) == pytest.approx(psi_total(platform, omega), rel=1e-3)
    assert np.abs(steps[:, :2]).max() < 1e-15  # the CM stays put


def test_all_translations_tip_at_omega_tip(platform):
    """The range of the D/F translation applies to all six (same omega_tip)."""
    for primitive in TRANSLATIONS:
        assert lift_off(platform, primitive.signs).omega == pytest.approx(
            omega_tip(platform), rel=1e-9)


def _check_plan_totals(plan, segments):
    assert isinstance(plan, Plan) and len(plan.segments) == len(segments)
    for sp, seg in zip(plan.segments, segments):
        assert sp.segment == seg
        assert sp.steps == sum(b.cycles for b in sp.blocks)
        for b in sp.blocks:
            assert b.cycles >= 1 and b.step > 0.0 and b.omega > 0.0
            assert b.segment_index == sp.index
            assert b.motor_omegas == tuple(s * b.omega for s in b.primitive.signs)
            assert b.step <= sp.step_size
        # the planned total matches the segment within one step
        if sp.blocks:
            assert math.dist(sp.planned, sp.target) <= min(b.step for b in sp.blocks)
            assert sp.error_budget >= math.dist(sp.planned, sp.target)
    assert plan.total_cycles == sum(sp.steps for sp in plan.segments)


def test_short_path(params):
    segments, options = load_path(SHORT_PATH)
    assert options['max_step'] == 0.0
    plan = plan_path(params, segments)
    _check_plan_totals(plan, segments)
    trans, rot = plan.segments
    assert plan.notes == ()
    (block,) = trans.blocks
    assert block.primitive.name == 'translate_0' and block.cycles == math.ceil(100 / 0.7)
    assert block.step == pytest.approx(100e-6 / block.cycles, rel=1e-15)
    assert x_total(params.platform, block.omega) == pytest.approx(block.step, rel=1e-12)
    (block,) = rot.blocks
    assert block.primitive.name == 'rotate_ccw'
    assert block.cycles == 20 and block.step == pytest.approx(1e-4, rel=1e-12)
    assert block.step * block.cycles == pytest.approx(2e-3, rel=1e-14)
    assert psi_total(params.platform, block.omega) == pytest.approx(block.step, rel=1e-12)
    x, y, psi = plan.final_pose((0.1, 0.2, 0.3))
    assert (x, y, psi) == pytest.approx((0.1 + 1e-4 * math.cos(0.3), 0.2 + 1e-4 * math.sin(0.3),
                                         0.302), abs=1e-15)


def test_paper_path_replans_infeasible_steps(params):
    segments, options = load_path(PAPER_PATH)
    assert [s.kind for s in segments] == ['translate', 'rotate', 'translate']
    assert segments[0].distance == 1000e-6 and segments[0].step_size == 5e-6
    assert segments[1].angle == -20e-3 and segments[1].step_size == 0.2e-3
    assert segments[2].distance == 10e-6 and segments[2].step_size == 0.5e-6
    plan = plan_path(params, segments, options['max_step'])
    _check_plan_totals(plan, segments)
    t_rng, r_rng = locomotion_range(params), locomotion_range(params, 'rotation')
    first, second, third = plan.segments
    # (i) 5 um > step at omega_max: the largest feasible step, n = ceil(1000 um / step_max)
    assert first.steps == math.ceil(1000e-6 / t_rng.step_max) == 957
    assert first.step_size <= t_rng.step_max
    assert (first.steps - 1) * t_rng.step_max < 1000e-6  # no fewer cycles would do
    note = first.notes[0]
    assert '5 µm' in note and 'not achievable' in note and '1.04564 µm' in note
    assert 're-planned' in note and '957 cycles' in note
    # (ii) 0.2 mrad > step at omega_max (rotation): re-planned, clockwise
    assert second.blocks[0].primitive.name == 'rotate_cw'
    assert second.steps == math.ceil(20e-3 / r_rng.step_max) == 133
    assert '0.2 mrad' in second.notes[0] and '0.150681 mrad' in second.notes[0]
    # (iii) 0.5 um is feasible: 20 steps of 0.5 um, no note
    assert third.steps == 20 and third.notes == ()
    assert third.blocks[0].step == pytest.approx(0.5e-6, rel=1e-15)
    assert len(plan.notes) == 2
    # the world path: the last segment runs at 20 mrad clockwise of the x-axis
    poses = plan.expected_poses()
    assert len(poses) == len(plan.blocks)
    assert poses[-1] == pytest.approx((1000e-6 + 10e-6 * math.cos(0.02),
                                       -10e-6 * math.sin(0.02), -0.02), abs=1e-15)


@pytest.mark.parametrize('length,step', [(1e-6, 0.0), (7.3e-6, 1e-6), (12.5e-6, 0.25e-6),
                                         (3e-6, 0.9e-6), (1e-9, 0.0), (2.0e-3, 0.7e-6)])
def test_cycles_match_within_one_step(params, length, step):
    rng = locomotion_range(params)
    plan = plan_path(params, [Segment('translate', length, 2.0 * math.pi / 3.0,
                                      step_size=step)])
    (sp,) = plan.segments
    _check_plan_totals(plan, [sp.segment])
    limit = step or rng.step_max
    assert sp.step_size <= limit * (1 + 1e-12)
    assert (sp.steps - 1) * limit < length  # as large as the limit allows
    assert sp.blocks[0].primitive.name == 'translate_120'
    # the inverse's residual: 1e-12, or the forward function's rounding (~1e-21 m) per step
    assert sp.error_budget <= 1e-12 * length + 1e-20 * sp.steps


def test_max_step_caps_translation_and_rotation(params):
    plan = plan_path(params, [Segment('translate', 10e-6), Segment('rotate', angle=1e-3)],
                     max_step=0.2e-6)
    assert plan.segments[0].steps == 50 and plan.segments[1].steps == 5000
    assert plan.notes == ()


@pytest.mark.parametrize('direction', [0.02, math.radians(30.0), math.radians(-100.0), 3.0])
def test_decomposition_error_budget(params, direction):
    seg = Segment('translate', 50e-6, direction, step_size=0.5e-6)
    plan = plan_path(params, [seg])
    (sp,) = plan.segments
    _check_plan_totals(plan, [seg])
    names = {b.primitive.name for b in sp.blocks}
    assert len(names) == 2  # the two adjacent primitives
    dirs = sorted(b.primitive.direction for b in sp.blocks[:2])
    gap = (dirs[1] - dirs[0]) % (2.0 * math.pi)
    assert min(gap, 2.0 * math.pi - gap) == pytest.approx(math.pi / 3.0)
    assert sp.end_error < 1e-13 * seg.distance
    assert sp.path_deviation <= 0.5e-6  # within one step of the straight line
    assert sp.error_budget == sp.path_deviation + sp.end_error
    # every block end lies within the budget of the straight line
    ux, uy = math.cos(direction), math.sin(direction)
    for x, y, psi in plan.expected_poses():
        assert abs(-uy * x + ux * y) <= sp.error_budget * (1 + 1e-9)
        assert psi == 0.0
    # a looser lateral tolerance means fewer blocks and a larger deviation
    loose = plan_path(params, [seg], lateral_tol=5e-6).segments[0]
    assert len(loose.blocks) <= len(sp.blocks)
    assert loose.path_deviation <= 5e-6
    assert loose.planned == pytest.approx(sp.planned, abs=1e-18)


def test_zero_segments(params):
    plan = plan_path(params, [Segment('translate', 0.0), Segment('rotate', angle=0.0)])
    assert plan.blocks == () and plan.total_cycles == 0 and plan.notes == ()
    assert plan.final_pose((1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize('kwargs,match', [
    ({'kind': 'hop'}, 'kind'),
    ({'kind': 'translate', 'distance': -1e-6}, 'distance'),
    ({'kind': 'translate', 'distance': math.nan}, 'distance'),
    ({'kind': 'translate', 'distance': 1e-6, 'direction': math.inf}, 'direction'),
    ({'kind': 'translate', 'distance': 1e-6, 'angle': 0.1}, 'angle'),
    ({'kind': 'rotate', 'angle': 0.1, 'distance': 1e-6}, 'rotate'),
    ({'kind': 'rotate', 'angle': 0.1, 'step_size': -1e-4}, 'step_size'),
    ({'kind': 'rotate', 'angle': '0.1'}, 'angle'),
])
def test_segment_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Segment(**kwargs)


def test_plan_path_errors(params):
    seg = Segment('translate', 1e-6)
    for bad in (-1e-6, math.nan, 'x'):
        with pytest.raises(ValueError, match='max_step'):
            plan_path(params, [seg], max_step=bad)
    with pytest.raises(ValueError, match='segment 1'):
        plan_path(params, [seg, {'kind': 'translate'}])
    with pytest.raises(ValueError, match='segments'):
        plan_path(params, 5)
    with pytest.raises(ValueError, match='lateral_tol'):
        plan_path(params, [seg], lateral_tol=-1.0)
    with pytest.raises(InfeasibleStep, match='no translation'):
        plan_path(params, [seg], margin=0.5)


def test_step_command(params, platform):
    d = 2.0 * math.pi / 3.0
    block = plan_step_command(params, 0.4e-6 * math.cos(d), 0.4e-6 * math.sin(d), 0.0, 50)
    assert block.primitive.name == 'translate_120' and block.cycles == 50
    assert block.segment_index == -1
    assert block.motor_omegas == (block.omega, -block.omega, 0.0)
    assert block.step == pytest.approx(0.4e-6, rel=1e-15)
    assert x_total(platform, block.omega) == pytest.approx(0.4e-6, rel=1e-12)
    assert block.delta == pytest.approx((50 * 0.4e-6 * math.cos(d), 50 * 0.4e-6 * math.sin(d),
                                         0.0), abs=1e-18)
    cw = plan_step_command(params, 0.0, 0.0, -1e-4, 3)
    assert cw.primitive.name == 'rotate_cw' and cw.motor_omegas == (-cw.omega,) * 3
    assert cw.delta == pytest.approx((0.0, 0.0, -3e-4))
    # within the direction tolerance: executed along the primitive
    near = plan_step_command(params, 1e-7, 1e-10, 0.0, 1)
    assert near.primitive.name == 'translate_0'


@pytest.mark.parametrize('args,match', [
    ((1e-7, 1e-7, 0.0, 5), 'not a primitive direction'),
    ((1e-7, 0.0, 1e-5, 5), 'mixes translation'),
    ((0.0, 0.0, 0.0, 5), 'zero step'),
    ((1e-7, 0.0, 0.0, 0), 'cycles'),
    ((1e-7, 0.0, 0.0, 2.5), 'cycles'),
    ((math.nan, 0.0, 0.0, 5), 'dx'),
    ((5e-6, 0.0, 0.0, 5), '1.04564 µm'),
    ((0.0, 0.0, 2e-4, 5), '0.150681 mrad'),
])
def test_step_command_errors(params, args, match):
    with pytest.raises(ValueError, match=match):
        plan_step_command(params, *args)


def test_shipped_paths_load():
    for path in (PAPER_PATH, SHORT_PATH):
        segments, options = load_path(path)
        assert segments and set(options) == {'name', 'description', 'max_step'}
    with open(PAPER_PATH, encoding='utf-8') as stream:
        text = stream.read()
    # every value of the paper's path names Sec. 8
    for line in text.splitlines():
        if line.strip().startswith(('distance:', 'angle:', 'step_size:')):
            assert 'Sec. 8' in line, line


@pytest.mark.parametrize('text,match', [
    ('segments: [', 'malformed YAML'),
    ('- kind: translate', 'mapping'),
    ('segments: []', 'non-empty'),
    ('speed: 3\nsegments:\n  - {kind: rotate, angle: 0.1}', "unknown key.*'speed'"),
    ('segments:\n  - {kind: rotate, angle: 0.1, distance: 1}', "unknown key.*'distance'"),
    ('segments:\n  - {distance: 1.0e-6}', 'kind'),
    ('segments:\n  - {kind: slide, distance: 1.0e-6}', 'kind'),
    ('segments:\n  - {kind: translate}', 'missing distance'),
    ('segments:\n  - {kind: translate, distance: abc}', "segment 0: distance: 'abc'"),
    ('segments:\n  - {kind: translate, distance: -1.0e-6}', 'must be >= 0'),
    ('segments:\n  - {kind: translate, distance: .nan}', 'finite'),
    ('max_step: -1\nsegments:\n  - {kind: rotate, angle: 0.1}', 'max_step'),
    ('name: 5\nsegments:\n  - {kind: rotate, angle: 0.1}', 'name must be text'),
    ('segments:\n  - 5', 'segment 0'),
])
def test_load_path_errors(tmp_path, text, match):
    path = tmp_path / 'bad.yaml'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(ValueError, match=match) as info:
        load_path(path)
    assert str(path) in str(info.value)


def test_load_path_numbers(tmp_path):
    path = tmp_path / 'ok.yaml'
    path.write_text('max_step: 1e-6\nsegments:\n  - {kind: translate, distance: 5e-6, '
                    'direction: 1}\n  - {kind: rotate, angle: -1}\n', encoding='utf-8')
    segments, options = load_path(path)
    assert options['max_step'] == 1e-6  # PyYAML reads 1e-6 as a string
    assert segments == (Segment('translate', 5e-6, 1.0), Segment('rotate', angle=-1.0))
    with pytest.raises(ValueError, match='cannot read'):
        load_path(tmp_path / 'missing.yaml')
