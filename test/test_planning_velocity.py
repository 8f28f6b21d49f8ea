"""
Velocity core: v(omega) and its inverse, time-sharing, the cmd_vel controller (no ROS).

Checked against the paper's equations: v(omega) = x_total(omega) omega / (2 pi)
with x_total from Eq. 38 (``analysis.cycle.eq38_x_total`` at the solved angles)
and psi_total from Eq. 39; the inverse returns the speed whose forward v is the
request; the split into primitives adds up to the command; the lateral bound is
the largest distance of the two-block path from its line; the block calibration
is measured again with the board's firmware on the physics core; and the
controller, with that board and core in the loop (no ROS), turns 50 um/s for 4 s
into 200 um, 30 um/s along y into 120 um, and stops on a timeout.
"""

import math
import os

import numpy as np
import pytest

from vibrobot_ros.analysis.cycle import eq38_x_total, eq39_psi_total, solve_cycle, x_total
from vibrobot_ros.analysis.inverse import locomotion_range
from vibrobot_ros.board.program import Program
from vibrobot_ros.board.simulated import BoardSimulation
from vibrobot_ros.odometry import MeanTwist
from vibrobot_ros.params import load_params
from vibrobot_ros.planning.block_model import BlockModel
from vibrobot_ros.planning.primitives import TRANSLATIONS
from vibrobot_ros.planning.velocity import (
    check_twist, decompose, inverse_velocity, lateral_error_bound, plan_window,
    TABLE2_CALIBRATION, velocity_at, velocity_range,
)
from vibrobot_ros.planning.velocity_control import VelocityController

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMS = load_params(os.path.join(ROOT, 'config', 'platform.yaml'))
MARGIN = 0.04


def test_velocity_is_eq38_step_times_revolutions_per_second():
    for rpm in (9800.0, 10000.0, 10300.0):
        w = rpm * 2 * math.pi / 60
        c = solve_cycle(PARAMS, w, 'translation')
        eq38 = eq38_x_total(PARAMS, w, c.theta1, c.reverse_start, c.theta4)
        assert velocity_at(PARAMS, w) == pytest.approx(eq38 * rpm / 60, rel=1e-9)
    w = 9300 * 2 * math.pi / 60
    c = solve_cycle(PARAMS, w, 'rotation')
    eq39 = eq39_psi_total(PARAMS, w, c.theta1, c.reverse_start, c.theta4)
    assert velocity_at(PARAMS, w, 'rotation') == pytest.approx(eq39 * 9300 / 60, rel=1e-9)


def test_velocity_grows_monotonically_over_the_locomotion_range():
    for kind in ('translation', 'rotation'):
        rng = locomotion_range(PARAMS, kind, MARGIN)
        omegas = np.linspace(rng.omega_min * (1 + 1e-6), rng.omega_max, 200)
        v = [velocity_at(PARAMS, w, kind) for w in omegas]
        assert all(b > a for a, b in zip(v, v[1:]))


def test_fastest_velocities_of_table_2():
    v_t, w_t = velocity_range(PARAMS, 'translation', MARGIN)
    assert v_t == pytest.approx(x_total(PARAMS, w_t) * w_t / (2 * math.pi), rel=1e-12)
    assert v_t == pytest.approx(137.5e-6, rel=1e-3)
    assert velocity_range(PARAMS, 'rotation', MARGIN)[0] == pytest.approx(18.22e-3, rel=1e-3)
    # the issue's ~0.34 mm/s: at omega_tip itself (margin 0)
    assert velocity_range(PARAMS, 'translation', 0.0)[0] == pytest.approx(0.34e-3, rel=0.01)


@pytest.mark.parametrize('kind, velocities', [
    ('translation', (1e-6, 30e-6, 50e-6, 100e-6, 137e-6)),
    ('rotation', (1e-5, 0.5e-3, 1e-3, 18e-3)),
])
def test_inverse_velocity_returns_the_speed_of_the_requested_velocity(kind, velocities):
    rng = locomotion_range(PARAMS, kind, MARGIN)
    for v in velocities:
        sol = inverse_velocity(PARAMS, v, kind, MARGIN)
        assert rng.omega_min < sol.omega <= rng.omega_max
        assert velocity_at(PARAMS, sol.omega, kind) == pytest.approx(v, rel=1e-9)
        assert abs(sol.residual) < 1e-9 and 1 <= sol.iterations <= 12


def test_inverse_velocity_refuses_what_the_platform_cannot_do():
    v_max, _ = velocity_range(PARAMS, 'translation', MARGIN)
    with pytest.raises(ValueError, match='above the fastest'):
        inverse_velocity(PARAMS, 1.01 * v_max, 'translation', MARGIN)
    for bad in (0.0, -1e-6, math.nan, math.inf):
        with pytest.raises(ValueError, match='finite and > 0'):
            inverse_velocity(PARAMS, bad)


def test_check_twist():
    assert check_twist((1e-6, 2e-6, 0.0), (0.0, 0.0, 3e-3)) == (1e-6, 2e-6, 3e-3)
    with pytest.raises(ValueError, match='linear.z = 1e-06.*only'):
        check_twist((0.0, 0.0, 1e-6), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match='angular.x'):
        check_twist((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match='finite'):
            check_twist((bad, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize('degrees', [0.0, 17.0, 30.0, 90.0, 135.0, -100.0, 299.0])
def test_decomposition_adds_up_to_the_command(degrees):
    a = math.radians(degrees)
    vx, vy, wz = 40e-6 * math.cos(a), 40e-6 * math.sin(a), -0.7e-3
    shares = decompose(vx, vy, wz)
    total = np.zeros(3)
    for s in shares:
        assert s.amount > 0.0
        total += s.amount * np.array(s.primitive.unit())
    assert total == pytest.approx([vx, vy, wz], abs=1e-18)
    primitives = [s.primitive for s in shares if s.primitive.kind == 'translation']
    assert len(primitives) == (1 if degrees % 60 == 0 else 2)
    if len(primitives) == 2:   # adjacent primitives, 60 deg apart
        i, j = (TRANSLATIONS.index(p) for p in primitives)
        assert (j - i) % 6 in (1, 5)


def test_lateral_bound_is_the_widest_point_of_the_two_block_path():
    window = 2.0
    for degrees in (10.0, 30.0, 90.0, 200.0):
        a = math.radians(degrees)
        vx, vy = 30e-6 * math.cos(a), 30e-6 * math.sin(a)
        shares = decompose(vx * window, vy * window, 0.0)
        corner = shares[0].amount * np.array(shares[0].primitive.unit()[:2])  # first block end
        line = np.array([math.cos(a), math.sin(a)])
        distance = abs(corner[0] * line[1] - corner[1] * line[0])
        assert lateral_error_bound(vx, vy, window) == pytest.approx(distance, rel=1e-9)
    assert lateral_error_bound(0.0, 30e-6, 2.0) == pytest.approx(
        30e-6 * 2.0 * 0.25 / math.sin(math.pi / 3), rel=1e-12)
    assert lateral_error_bound(30e-6, 0.0, 2.0) == 0.0


def test_window_plan_fits_the_window_or_scales_down():
    plan = plan_window(PARAMS, (0.0, 60e-6, 0.0), 2.0, MARGIN)
    assert len(plan.blocks) == 2 and plan.scale == 1.0
    assert plan.expected == pytest.approx((0.0, 60e-6, 0.0), abs=0.5e-6)  # whole revolutions
    assert plan.duration <= 0.9 * 2.0
    fast = plan_window(PARAMS, (0.0, 400e-6, 0.0), 2.0, MARGIN)
    assert 0.0 < fast.scale < 1.0 and fast.duration <= 0.9 * 2.0 + 0.01
    tiny = plan_window(PARAMS, (0.0, 0.0, 1e-6), 2.0, MARGIN)   # below one block
    assert not tiny.blocks and len(tiny.skipped) == 1


def test_block_calibration_matches_the_boards_blocks():
    """Measure again what TABLE2_CALIBRATION says (board firmware on the physics core)."""
    model = BlockModel(PARAMS)
    for kind, primitive, axis in (('translation', TRANSLATIONS[0], 0),
                                  ('rotation', None, 2)):
        cal = TABLE2_CALIBRATION[kind]
        _, omega = velocity_range(PARAMS, kind, MARGIN)
        signs = primitive.signs if primitive else (1, 1, 1)
        per_rev = cal.step_factor * solve_cycle(PARAMS, omega, kind).total
        for n in (cal.min_revolutions, 60):
            m = model.measure(tuple(s * omega for s in signs), n, 0.0)
            assert m.delta[axis] == pytest.approx(per_rev * (n - cal.lost_revolutions),
                                                  rel=0.05)
            assert m.duration == pytest.approx(cal.overhead_s + n * 2 * math.pi / omega,
                                               abs=0.02)


def _run(command, seconds, timeout=0.5, stop=True, publish_until=None):
    """Run the controller with the board and the platform in the loop (no ROS); final pose."""
    bs = BoardSimulation(PARAMS)
    vc = VelocityController(PARAMS, MARGIN, timeout=timeout)
    ids = iter(range(1, 10 ** 6))
    stops = []

    def apply(actions):
        for a in actions:
            if a.kind == 'speeds':
                assert bs.board.command_speeds(a.payload) == ''
            elif a.kind == 'program':
                assert bs.board.load_program(Program(a.payload.blocks, next(ids))) == ''
            else:
                stops.append((bs.t, a.note))
                bs.board.stop(a.note)

    publish_until = seconds if publish_until is None else publish_until
    vc.update(0.0, bs.sim.pose)
    next_cmd = 0.0
    while bs.t < seconds + 1.0:
        if bs.t + 1e-9 >= next_cmd and bs.t < publish_until - 1e-9:
            apply(vc.command(command[:3], command[3:]))
            next_cmd += 0.1
        elif stop and bs.t >= seconds - 1e-9 and vc.mode != 'idle':
            apply(vc.command((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        bs.run_ticks(20)                 # odom at 50 Hz
        apply(vc.update(bs.t, bs.sim.pose))
    return bs.sim.pose.copy(), stops


def test_controller_drives_50_um_s_along_x_to_200_um():
    pose, _ = _run((50e-6, 0.0, 0.0, 0.0, 0.0, 0.0), 4.0)
    assert pose[0] == pytest.approx(200e-6, rel=0.02)
    assert abs(pose[1]) < 1e-9 and abs(pose[2]) < 1e-9


def test_controller_time_shares_30_um_s_along_y():
    pose, _ = _run((0.0, 30e-6, 0.0, 0.0, 0.0, 0.0), 4.0)
    assert pose[1] == pytest.approx(120e-6, rel=0.02)
    assert abs(pose[0]) <= 1e-6


def test_controller_stops_after_the_timeout():
    _, stops = _run((50e-6, 0.0, 0.0, 0.0, 0.0, 0.0), 2.0, stop=False, publish_until=1.0)
    t, note = stops[0]
    assert note == 'no cmd_vel for 0.5 s'
    # the last command at 0.9 s; the stop on the first odom pose after 1.4 s
    assert 1.4 < t <= 1.4 + 0.02 + 1e-9


def test_controller_clamps_and_refuses():
    vc = VelocityController(PARAMS, MARGIN)
    with pytest.raises(ValueError, match='no pose on odom'):
        vc.command((1e-6, 0.0, 0.0), (0.0, 0.0, 0.0))
    vc.update(0.0, (0.0, 0.0, 0.0))
    actions = vc.command((1e-3, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert 'clamped to the fastest along translate_0, 0.000137' in vc.limit
    assert vc.command_value[0] == pytest.approx(vc.v_max['translation'])
    assert [a.kind for a in actions] == ['speeds']
    with pytest.raises(ValueError, match='finite'):
        vc.command((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert vc.mode == 'speed'          # the motion in force is kept
    assert [a.kind for a in vc.command((0.0,) * 3, (0.0,) * 3)] == ['stop']
    vc.command((0.0, 300e-6, 0.0), (0.0, 0.0, 0.0))
    assert vc.mode == 'shared' and 'scaled by' in vc.limit


def test_mean_twist_averages_over_the_window_and_is_zero_at_rest():
    mt = MeanTwist(0.5, omega_sl=800.0)
    moving = (1e-3, 0.0, 0.0)
    for k in range(51):                        # 1 mm/s along a heading of 90 deg for 1 s
        t = 0.02 * k
        out = mt.update(t, (0.0, 50e-6 * t, math.pi / 2), moving if k % 2 else (0, 0, 0),
                        (1000.0, 0.0, 1000.0))
    assert out == pytest.approx((50e-6, 0.0, 0.0), abs=1e-12)  # body x: world y
    assert mt.update(1.02, (0.0, 51e-6, math.pi / 2), (0.0, 0.0, 0.0),
                     (10.0, 0.0, 10.0)) == (0.0, 0.0, 0.0)


def test_controller_modes_and_their_transitions():
    vc = VelocityController(PARAMS, MARGIN)
    vc.update(0.0, (0.0, 0.0, 0.0))
    assert [a.kind for a in vc.command((20e-6, 0.0, 0.0), (0.0, 0.0, 0.0))] == ['speeds']
    assert vc.mode == 'speed'
    # the same primitive, a new speed: a new setpoint, no stop
    first = vc.setpoint
    assert [a.kind for a in vc.command((40e-6, 0.0, 0.0), (0.0, 0.0, 0.0))] == ['speeds']
    assert abs(vc.setpoint[2]) > abs(first[2])
    # speed -> shared: the speed command is stopped before the window's program
    actions = vc.command((0.0, 20e-6, 0.0), (0.0, 0.0, 0.0))
    assert [a.kind for a in actions] == ['stop', 'program'] and vc.mode == 'shared'
    signs = [tuple(int(math.copysign(1, w)) if w else 0 for w in b.omega)
             for b in actions[1].payload.blocks]
    assert signs == [TRANSLATIONS[1].signs, TRANSLATIONS[2].signs]   # 60 and 120 deg
    # nothing until the window ends (2 s), then the next program
    for t in (0.4, 0.8, 1.2, 1.6):
        vc.command((0.0, 20e-6, 0.0), (0.0, 0.0, 0.0))
        assert vc.update(t, (0.0, 10e-6, 0.0)) == []
    vc.command((0.0, 20e-6, 0.0), (0.0, 0.0, 0.0))
    assert [a.kind for a in vc.update(2.0, (0.0, 40e-6, 0.0))] == ['program']
    # shared -> speed: a speed command replaces the program, no stop
    assert [a.kind for a in vc.command((0.0, 0.0, 0.0), (0.0, 0.0, 1e-3))] == ['speeds']
    assert vc.setpoint[0] == vc.setpoint[1] == vc.setpoint[2] > 0.0   # counterclockwise
    vc.yield_motion()                  # a goal took the board: idle, no stop
    assert vc.mode == 'idle' and vc.update(3.0, (0.0, 40e-6, 0.0)) == []
