"""
Paths to board programs (planning.block_model, planning.programs, planning.progress), no ROS.

The programs run on the board's own firmware against the physics core
(BoardSimulation), from motor angles the model never saw: these are the
simulator's results, without the ROS transport.
"""

import math

import numpy as np
import pytest

from vibrobot_ros.analysis.cycle import solve_cycle
from vibrobot_ros.analysis.inverse import inverse_step
from vibrobot_ros.board import BoardSimulation
from vibrobot_ros.board.status import EV_FAULT, EV_PROGRAM_DONE
from vibrobot_ros.params import load_params
from vibrobot_ros.planning import load_path, plan_path, plan_step_command, pose_error, Segment
from vibrobot_ros.planning.block_model import BlockModel, LINEAR_FROM
from vibrobot_ros.planning.programs import program_for_path, program_for_steps
from vibrobot_ros.planning.progress import ProgramTracker, TrackedPose

MARGIN = 0.04   # the planner node's speed margin


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def model(params):
    return BlockModel(params)


def run(params, path, phases=(2.0, -1.0, 0.5), pose=(0.0, 0.0, 0.0)):
    """Run a PathProgram on the simulated board; return the tracker fed as the node feeds it."""
    bs = BoardSimulation(params)
    bs.reset(pose=pose, phases=phases)
    tracker = ProgramTracker(path)
    bs.board.load_program(path.program)
    while not tracker.complete:
        bs.step()
        for report in bs.board.pop_reports():
            tracker.status(report)
        sim = bs.sim
        vx, vy, wz = sim.twist
        tracker.pose(TrackedPose(bs.t, tuple(sim.pose), (math.hypot(vx, vy), abs(wz))))
        assert bs.t < 60.0, 'the program did not finish'
    return tracker, bs


def test_block_motion_is_linear_in_its_length_after_the_spin_up(params, model):
    w = inverse_step(params, 0.6e-6, 'translation', MARGIN).omega
    omega = (-w, 0.0, w)
    phase = model.stop_phase(omega, (1.0, 0.0, 0.0))
    offset, per = model.linear(omega, phase)
    # the steady step per revolution is the constant-speed x_total (Eq. 38) to within what
    # the voltage limit leaves of the gravity compensation (a few %)
    x_total = solve_cycle(params.platform, w, 'translation').total
    assert per[0] == pytest.approx(x_total, rel=0.04)
    assert abs(per[1]) < 1e-6 * x_total and abs(per[2]) < 1e-12
    # the synchronous start and the spin-up cost steps: the offset is negative
    assert -30 * x_total < offset[0] < 0.0
    n = 3 * LINEAR_FROM + 7
    measured = model.measure(omega, n, phase).delta
    assert measured[0] == pytest.approx(offset[0] + n * per[0], abs=0.02 * x_total)


def test_the_model_predicts_a_block_started_from_any_motor_angles(params, model):
    w = inverse_step(params, 0.1e-3, 'rotation', MARGIN).omega
    omega = (w, w, w)
    phase = model.stop_phase(omega, (0.0, 0.0, 1.0))
    predicted = model.motion(omega, 40, phase)
    step = solve_cycle(params.platform, w, 'rotation').total
    rng = np.random.default_rng(7)
    for _ in range(3):
        bs = BoardSimulation(params)
        bs.reset(phases=tuple(rng.uniform(-30.0, 30.0, 3)))
        from vibrobot_ros.board import Block, Program
        reports = bs.run_program(Program((Block(omega, 40, phase, 1),), 1))
        assert EV_PROGRAM_DONE in [r.event for r in reports]
        for _ in range(200):
            bs.step()
        assert bs.sim.pose[2] == pytest.approx(predicted[2], abs=0.25 * step)


@pytest.mark.parametrize('path_file', ['short_path.yaml', 'paper_path.yaml'])
def test_every_segment_ends_within_a_step_or_one_percent(params, model, path_file):
    segments, options = load_path(f'config/{path_file}')
    plan = plan_path(params, segments, max_step=options['max_step'], margin=MARGIN)
    path = program_for_path(plan, model)
    tracker, bs = run(params, path)
    assert not tracker.failed
    length = 0.0
    for seg, seg_plan in zip(path.segments, plan.segments):
        end = tracker.segment_end[seg.index].pose
        # the segment, from where the platform really was when it began
        start = path.start if seg.index == 0 else tracker.segment_end[seg.index - 1].pose
        from vibrobot_ros.planning.planner import compose
        target = compose(start, seg_plan.target)
        error = pose_error(seg.kind, end, target)
        size = seg_plan.segment.distance or abs(seg_plan.segment.angle)
        assert error <= max(seg.step_size, 0.01 * size), (seg.index, error, seg.step_size)
        length += seg_plan.segment.distance
    final = tracker.final.pose
    target = path.segments[-1].target
    assert pose_error('translate', final, target) <= 0.01 * length
    assert final == tracker.segment_end[len(segments) - 1].pose


@pytest.mark.parametrize('direction', [math.pi / 2, math.pi / 4])
def test_directions_between_primitives_end_within_two_percent(params, model, direction):
    segments = [Segment('translate', 200e-6, direction)]
    plan = plan_path(params, segments, margin=MARGIN, lateral_fraction=0.05)
    path = program_for_path(plan, model)
    assert 2 <= len(path.program.blocks) <= 12          # long blocks, not dozens of short
    assert all(b.revolutions >= 20 for b in path.program.blocks)
    tracker, _ = run(params, path)
    final = tracker.final.pose
    target = (200e-6 * math.cos(direction), 200e-6 * math.sin(direction))
    assert math.hypot(final[0] - target[0], final[1] - target[1]) <= 0.02 * 200e-6
    assert abs(final[2]) < 1e-4


def test_a_step_command_is_its_cycles_of_steps(params, model):
    step = 0.5e-6
    block = plan_step_command(params, step * math.cos(math.pi / 3), step * math.sin(math.pi / 3),
                              0.0, 40, MARGIN, 0.01)
    assert block.primitive.name == 'translate_60'
    path = program_for_steps(block, model)
    tracker, _ = run(params, path)
    final = tracker.final.pose
    moved = math.hypot(final[0], final[1])
    assert moved == pytest.approx(40 * block.step, abs=block.step)
    assert math.atan2(final[1], final[0]) == pytest.approx(math.pi / 3, abs=0.01)


def test_the_total_grows_with_added_blocks_and_the_count_never_passes_it(params, model):
    segments = [Segment('translate', distance=20e-6, direction=0.0)]
    path = program_for_path(plan_path(params, segments, margin=MARGIN), model)
    tracker = ProgramTracker(path)
    assert tracker.revolutions_total == path.revolutions
    bs = BoardSimulation(params)
    bs.board.load_program(path.program)
    seen = []
    while not tracker.finished:
        bs.step()
        for report in bs.board.pop_reports():
            tracker.status(report)
            seen.append((tracker.revolutions_done, tracker.revolutions_total))
        assert bs.t < 30.0, 'the program did not finish'
    assert seen[-1] == (path.revolutions, path.revolutions)
    assert all(done <= total for done, total in seen)
    extra = path.program.blocks[-1:]            # a correction: the last block once more
    tracker.add_blocks(extra)
    assert tracker.revolutions_total == path.revolutions + extra[0].revolutions
    assert tracker.revolutions_done <= tracker.revolutions_total


def test_a_fault_ends_the_tracking_with_the_reason(params, model):
    segments = [Segment('rotate', angle=1e-3)]
    path = program_for_path(plan_path(params, segments, margin=MARGIN), model)
    bs = BoardSimulation(params)
    bs.fail_motor(2)
    tracker = ProgramTracker(path)
    bs.board.load_program(path.program)
    for _ in range(int(3.0 / bs.dt)):
        bs.step()
        for report in bs.board.pop_reports():
            tracker.status(report)
            if report.event == EV_FAULT:
                break
        if tracker.finished:
            break
    assert tracker.finished and tracker.complete
    assert 'phase_lock' in tracker.failed and 'not in step' in tracker.failed


def test_segment_end_poses_do_not_depend_on_the_order_messages_arrive_in(params, model):
    # odom and board/status are two topics: on a busy host the board's BLOCK_DONE can
    # arrive long after the poses stamped after it.  The tracker matches by stamp, so the
    # segment ends and the final pose are the same as when every report comes at once.
    segments = [Segment('translate', 20e-6, 0.0, step_size=0.6e-6),
                Segment('rotate', angle=-1e-3, step_size=0.1e-3)]
    path = program_for_path(plan_path(params, segments, margin=MARGIN), model)
    prompt, _ = run(params, path)
    bs = BoardSimulation(params)
    bs.reset(phases=(2.0, -1.0, 0.5))
    late = ProgramTracker(path)
    bs.board.load_program(path.program)
    queue = []                                 # (tick to deliver at, report)
    tick = 0
    while not late.complete:
        bs.step()
        tick += 1
        queue.extend((tick + 300, r) for r in bs.board.pop_reports())   # 0.3 s late
        while queue and queue[0][0] <= tick:
            late.status(queue.pop(0)[1])
        vx, vy, wz = bs.sim.twist
        late.pose(TrackedPose(bs.t, tuple(bs.sim.pose), (math.hypot(vx, vy), abs(wz))))
        assert bs.t < 60.0, 'the program did not finish'
    assert set(late.segment_end) == set(prompt.segment_end) == {0, 1}
    for index, pose in prompt.segment_end.items():
        assert late.segment_end[index] == pose
    assert late.final == prompt.final


def test_the_tracker_ignores_other_programs(params, model):
    path = program_for_path(plan_path(params, [Segment('rotate', angle=1e-3)], margin=MARGIN),
                            model, program_id=42)
    bs = BoardSimulation(params)
    tracker = ProgramTracker(path)
    from vibrobot_ros.board import Block, Program
    bs.board.load_program(Program((Block((900.0, 900.0, 900.0), 5, 0.0, 1),), 41))
    bs.run_ticks(100)
    for report in bs.board.pop_reports():
        tracker.status(report)
    assert not tracker.accepted and not tracker.finished
    bs.board.load_program(path.program)
    bs.run_ticks(1)
    for report in bs.board.pop_reports():
        tracker.status(report)
    assert tracker.accepted
    bs.board.load_program(Program((Block((900.0, 900.0, 900.0), 5, 0.0, 1),), 43))
    bs.run_ticks(1)
    for report in bs.board.pop_reports():
        tracker.status(report)
    assert tracker.finished and 'replaced' in tracker.failed
