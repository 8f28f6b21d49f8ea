"""
Several platforms on one clock (vibrobot_ros.world), without ROS.

The bases' geometry against closed-form gaps, the world file's validation, and the world
itself: platforms driven into each other stop at first contact with the contact time and
point between them and never pass through; a platform driven over the workspace edge is
reported as fallen and stops; one platform in a world moves bit for bit as it does alone.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from vibrobot_ros.board import Block, BoardConfig, Program
from vibrobot_ros.params import load_params
from vibrobot_ros.simulator_core import SimulatorCore
from vibrobot_ros.world import (base_polygon, contact_point, load_world, separation, World,
                                world_from_mapping)
from vibrobot_ros.world.geometry import outside

PARAMS = load_params()
RHO = PARAMS.platform.leg_radius          # centroid to leg, 2H/3 = l / sqrt(3)
RPM = 2.0 * math.pi / 60.0
W = 10218.0 * RPM                         # the paper's D/F translation (Sec. 7.2): +x


def translate_x(revolutions, program_id=1):
    return Program((Block((-W, 0.0, W), revolutions, 0.0, 1),), program_id)


def rotate_frame(poly, angle, shift):
    c, s = math.cos(angle), math.sin(angle)
    return poly @ np.array([[c, s], [-s, c]]) + shift


def inside(poly, point, tol=1e-12):
    """Return True if ``point`` lies in the convex polygon (either orientation)."""
    def cross(u, v):
        return u[0] * v[1] - u[1] * v[0]
    sides = [cross(poly[(i + 1) % len(poly)] - poly[i], point - poly[i])
             for i in range(len(poly))]
    return all(v >= -tol for v in sides) or all(v <= tol for v in sides)


# -- geometry ---------------------------------------------------------------------------

def test_side_by_side_bases_have_the_closed_form_gap():
    # Base at the origin (psi = 0): its right edge is the vertical x = RHO / 2 through legs
    # A and C; a second base at (d, 0) has leg B at (d - RHO, 0), on that edge's height:
    # the gap is d - 1.5 RHO, and its negative the penetration depth once they overlap.
    p = base_polygon(PARAMS.platform, (0.0, 0.0, 0.0))
    for d in (1.5 * RHO + 1e-3, 1.5 * RHO + 1e-6, 1.5 * RHO - 1e-6, 1.5 * RHO - 1e-4):
        q = base_polygon(PARAMS.platform, (d, 0.0, 0.0))
        assert separation(p, q) == pytest.approx(d - 1.5 * RHO, abs=1e-15)
        assert separation(q, p) == pytest.approx(d - 1.5 * RHO, abs=1e-15)
    q = base_polygon(PARAMS.platform, (1.5 * RHO - 1e-4, 0.0, 0.0))
    x, y = contact_point(p, q)
    assert 1.5 * RHO - 1e-4 - RHO <= x <= RHO / 2 and y == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(angle=st.floats(-math.pi, math.pi), sx=st.floats(-0.1, 0.1), sy=st.floats(-0.1, 0.1),
       d=st.floats(-2e-4, 2e-3), psi=st.floats(-math.pi, math.pi))
def test_separation_does_not_depend_on_the_frame(angle, sx, sy, d, psi):
    p = base_polygon(PARAMS.platform, (0.0, 0.0, 0.0))
    q = base_polygon(PARAMS.platform, (1.5 * RHO + d, 0.0, psi))
    gap = separation(p, q)
    moved = separation(rotate_frame(p, angle, (sx, sy)), rotate_frame(q, angle, (sx, sy)))
    assert moved == pytest.approx(gap, abs=1e-12)
    if gap < -1e-9:
        c = contact_point(p, q)
        assert inside(p, c) and inside(q, c)


def test_workspace_edge_finds_the_leg_outside():
    poly = base_polygon(PARAMS.platform, (0.0, 0.0, 0.0))
    assert outside(poly, ((-0.1, 0.1), (-0.1, 0.1))) == []
    # leg A at (RHO/2, RHO sqrt(3)/2) and C at (RHO/2, -RHO sqrt(3)/2): x edge below RHO/2
    assert outside(poly, ((-0.1, 0.4 * RHO), (-0.1, 0.1))) == [0, 2]


# -- the world file ---------------------------------------------------------------------

GOOD = {'platforms': [{'name': 'r1', 'pose': [0.0, 0.0, 0.0]},
                      {'name': 'r2', 'pose': [0.08, 0.0, 0.0], 'parameters': {'mu': 0.45}}],
        'workspace': {'x': [-0.1, 0.2], 'y': [-0.1, 0.2]}}


def test_the_example_world_file_loads(tmp_path):
    config = world_from_mapping(GOOD)
    assert config.names() == ['r1', 'r2']
    assert config.platforms[1].params.platform.mu == 0.45
    assert config.platforms[0].params.platform.mu == PARAMS.platform.mu
    assert config.platforms[1].frame_prefix == 'r2/'
    assert config.workspace == ((-0.1, 0.2), (-0.1, 0.2))
    path = tmp_path / 'world.yaml'
    path.write_text('platforms:\n  - {name: r1, pose: [0, 0, 0]}\n')
    assert load_world(path).workspace is None


@pytest.mark.parametrize('change,words', [
    (lambda w: w.update(robots=[]), "unknown key(s) 'robots'"),
    (lambda w: w.update(platforms=[]), 'non-empty list'),
    (lambda w: w['platforms'][1].update(name='r1'), 'used twice: r1'),
    (lambda w: w['platforms'][0].update(name='1r'), 'one ROS name token'),
    (lambda w: w['platforms'][0].update(name='r/1'), 'one ROS name token'),
    (lambda w: w['platforms'][0].update(pose=[0.0, 0.0]), 'expected 3 finite numbers'),
    (lambda w: w['platforms'][0].update(pose=[0.0, float('nan'), 0.0]), '3 finite numbers'),
    (lambda w: w['platforms'][0].pop('pose'), 'pose [x, y, psi] is missing'),
    (lambda w: w['platforms'][0].update(speed=1), "unknown key(s) 'speed'"),
    (lambda w: w['platforms'][1].update(parameters={'muu': 0.4}), "unknown parameter(s) 'muu'"),
    (lambda w: w['platforms'][1].update(parameters={'mu': -1.0}), "'mu' = -1.0 is out of range"),
    (lambda w: w['platforms'][1].update(pose=[0.01, 0.0, 0.0]), "'r1' and 'r2' overlap"),
    (lambda w: w.update(workspace={'x': [0.2, -0.1], 'y': [-0.1, 0.2]}), 'must be below'),
    (lambda w: w.update(workspace={'x': [-0.1, 0.2]}), 'expected {x: [lo, hi]'),
    (lambda w: w.update(workspace={'x': [-0.1, 0.05], 'y': [-0.1, 0.2]}),
     "'r2' at [0.08, 0.0, 0.0] starts with a leg outside"),
])
def test_bad_world_files_are_refused_with_the_reason(change, words):
    world = {'platforms': [dict(p) for p in GOOD['platforms']],
             'workspace': dict(GOOD['workspace'])}
    change(world)
    with pytest.raises(ValueError) as info:
        world_from_mapping(world, source='w.yaml')
    assert words in str(info.value) and str(info.value).startswith('w.yaml')


def test_malformed_yaml_is_refused(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('platforms: [ {name: r1, pose: [0, 0, 0]\n')
    with pytest.raises(ValueError, match='malformed YAML'):
        load_world(path)
    with pytest.raises(ValueError, match='cannot read'):
        load_world(tmp_path / 'missing.yaml')


# -- the world --------------------------------------------------------------------------

def make_world(entries, workspace=None, rate=50.0):
    data = {'platforms': entries}
    if workspace is not None:
        data['workspace'] = workspace
    return World(world_from_mapping(data), BoardConfig(), publish_rate_hz=rate)


def run(world, seconds):
    events = []
    t_end = world.t + seconds
    while world.t < t_end - 1e-12:
        _, new = world.step()
        events.extend(new)
    return events


def test_one_platform_in_a_world_moves_bit_for_bit_as_alone():
    world = make_world([{'name': 'r1', 'pose': [0.01, -0.02, 0.3]}])
    alone = SimulatorCore(PARAMS, BoardConfig(), pose=(0.01, -0.02, 0.3))
    world.cores['r1'].board.load_program(translate_x(120))
    alone.board.load_program(translate_x(120))
    for _ in range(60):
        (snap,), _ = (list(world.step()[0].values()), None)
        ref = alone.step()
        assert np.array_equal(snap.pose, ref.pose) and snap.t == ref.t
    assert snap.pose[0] > 0.01 + 10e-6    # it moved (about 0.8 um per revolution)


def test_platforms_driven_into_each_other_stop_at_contact_and_do_not_pass_through():
    # r1 faces +x, r2 (psi = pi) faces -x; both run their +x translation: they meet.
    # r1's edge A-C is the vertical x = RHO/2; r2, turned by pi, has its edge at x = d - RHO/2:
    # two parallel edges face each other, d - RHO apart.
    gap0 = 20e-6
    world = make_world([{'name': 'r1', 'pose': [0.0, 0.0, 0.0]},
                        {'name': 'r2', 'pose': [RHO + gap0, 0.0, math.pi]}])
    gap_start = separation(world.polygon('r1'), world.polygon('r2'))
    assert gap_start == pytest.approx(gap0, abs=1e-15)
    for core in world.cores.values():
        core.board.load_program(translate_x(400))
    events, t_before = [], world.t
    min_gap = math.inf
    while world.t < 3.0 and not events:
        t_before = world.t
        snaps, events = world.step()
        min_gap = min(min_gap, separation(world.polygon('r1'), world.polygon('r2')))
    assert events, f'no collision reported (gap {gap_start * 1e6:.2f} um at the start)'
    (event,) = events
    assert event.kind == 'collision' and event.platforms == ('r1', 'r2')
    assert t_before <= event.t <= world.t
    x1, x2 = world.cores['r1'].bs.sim.pose[0], world.cores['r2'].bs.sim.pose[0]
    assert x1 < event.point[0] < x2 and abs(event.point[1]) < 1e-3
    assert 'collision of r1 and r2' in event.message
    # both boards tripped (fault collision, 0 V): they coast to rest; nothing passes through
    for snap in snaps.values():
        (fault,) = [r for r in snap.reports if r.event_name == 'fault']
        assert fault.fault_name == 'collision' and fault.message == event.message
    run(world, 0.5)
    for core in world.cores.values():
        assert core.board.state == 'fault'
        assert not np.any(core.bs.sim.motor_speeds)
    final = separation(world.polygon('r1'), world.polygon('r2'))
    per_tick = 2 * 1e-3 * 0.4e-3      # both at < 0.4 mm/s for one 1 ms board tick [m]
    assert min(final, min_gap) > -per_tick - 1e-7, 'the bases pass into each other'
    # pressing on: another program into the contact is stopped again, no deeper
    world.cores['r1'].board.load_program(translate_x(200, program_id=2))
    run(world, 0.5)
    assert separation(world.polygon('r1'), world.polygon('r2')) > -per_tick - 1e-7


def test_a_platform_over_the_workspace_edge_falls_and_stops():
    edge = RHO / 2 + 15e-6      # legs A and C (x = RHO/2) cross it after ~15 um along +x
    world = make_world([{'name': 'r1', 'pose': [0.0, 0.0, 0.0]}],
                       workspace={'x': [-0.1, edge], 'y': [-0.1, 0.1]})
    world.cores['r1'].board.load_program(translate_x(400))
    events = []
    while world.t < 3.0 and not events:
        _, events = world.step()
    assert events and events[0].kind == 'fell' and events[0].platforms == ('r1',)
    assert events[0].point[0] > edge and 'leg A' in events[0].message
    core = world.cores['r1']
    assert core.failed.startswith('r1 fell off the workspace')
    pose = core.bs.sim.pose.copy()
    run(world, 0.2)
    assert np.array_equal(core.bs.sim.pose, pose), 'a fallen platform is not integrated'
    assert core.board.state == 'fault' and core.board.fault == 'fell'
    # put back on the table, it runs again, on the world's clock
    with pytest.raises(ValueError, match='off the workspace'):
        world.reset('r1', pose)
    world.reset('r1', (-50e-6, 0.0, 0.0))
    assert not core.failed and core.t == world.t
    core.board.load_program(translate_x(40, program_id=2))   # about 30 um: on the table
    run(world, 1.0)
    assert core.bs.sim.pose[0] > -40e-6 and core.board.state != 'fault'
