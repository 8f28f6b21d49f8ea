"""The motor board's firmware on the physics core (no ROS): speed loop, phase lock, stops."""

import math

import numpy as np
import pytest

from vibrobot_ros.analysis.critical_speeds import omega_hop, omega_sl, omega_tip, RPM
from vibrobot_ros.analysis.cycle import solve_cycle
from vibrobot_ros.board import Block, BoardConfig, BoardSimulation, MotorBoard, Program
from vibrobot_ros.board.firmware import SYNC_FRACTION
from vibrobot_ros.params import load_params

TWO_PI = 2.0 * math.pi


@pytest.fixture(scope='module')
def params():
    return load_params()


def _events(reports):
    return [(r.event_name, r.state_name, r.message) for r in reports if r.event_name != 'periodic']


def _step_per_revolution(bs, motor, duration):
    """Mean motion (dx, dy, dpsi) per revolution of ``motor`` over ``duration`` [s]."""
    bs.sim.set_reference_motor(motor)   # the core logs the pose at each revolution
    bs.run_until(bs.t + duration)
    bs.board.heartbeat()
    cycles = bs.sim.cycles
    return (cycles[-1, 1:] - cycles[0, 1:]) / (len(cycles) - 1)


def _run_to_rest(bs, limit_s=0.5):
    t_end = bs.t + limit_s
    while bs.t < t_end and not (bs.sim.state == 'stuck' and not np.any(bs.sim.twist)):
        bs.step()


def test_speed_command_holds_the_revolution_mean_and_gives_the_paper_step(params):
    # Sec. 7.2's translation: D = -w, F = +w.  With a 2 V supply the gravity compensation
    # has its whole room above the 1.40 V of 10,000 rpm (Eq. 11), so the speed is flat and
    # the step per revolution is the constant-speed x_total of Eq. 38.  (With the 1.5 V
    # cell of Sec. 10 the term gets 0.100 of its 0.127 V there: a 0.2 % ripple.)
    w = 10000.0 * RPM
    bs = BoardSimulation(params, BoardConfig(voltage_limit=2.0))
    assert bs.board.command_speeds((-w, 0.0, w)) == ''
    for _ in range(15):          # keep the watchdog fed, as a host would
        bs.run_until(bs.t + 0.1)
        bs.board.heartbeat()
    assert bs.board.state == 'run'
    speeds = bs.board.speeds
    assert speeds[0] == pytest.approx(-w, rel=2e-4)
    assert speeds[2] == pytest.approx(w, rel=2e-4)
    assert speeds[1] == 0.0
    # within a revolution the speed is flat: the angle-locked term cancels m g r sin(theta)
    samples = []
    for _ in range(12):
        bs.step()
        samples.append(bs.sim.motor_speeds[2])
    assert np.ptp(samples) / w < 2e-4
    step = _step_per_revolution(bs, 2, 0.45)
    x_total = solve_cycle(params.platform, w, 'translation').total
    assert step[0] == pytest.approx(x_total, rel=2e-3)
    assert abs(step[1]) < 1e-4 * x_total and abs(step[2]) < 1e-9


def test_synchronous_start_holds_still_then_runs_in_step(params):
    # The group first runs at 0.8 omega_sl (Eq. 15-16): no leg can slide, the platform does
    # not move while the phases come together from wherever the motors were at rest.
    w = 9400.0 * RPM
    bs = BoardSimulation(params)
    bs.reset(phases=(1.0, -2.5, 0.4))
    assert bs.board.load_program(Program((Block((w, w, w), 100, 0.0, 5),), 3)) == ''
    sync = SYNC_FRACTION * min(omega_sl(params.platform, 'translation'),
                               omega_sl(params.platform, 'rotation'))
    seen_sync = False
    while bs.board.state in ('idle', 'sync'):
        bs.step()
        if bs.board.state == 'sync':
            seen_sync = True
            assert np.max(np.abs(bs.sim.motor_speeds)) < omega_sl(params.platform, 'rotation')
            assert np.array_equal(bs.sim.pose, [0.0, 0.0, 0.0])
    assert seen_sync and bs.board.state == 'run'
    assert max(abs(v) for v in bs.board.speeds) == pytest.approx(sync, rel=0.01)
    theta = bs.sim.motor_angles
    errors = np.remainder(theta - theta[0] + math.pi, TWO_PI) - math.pi
    assert np.max(np.abs(errors)) <= bs.config.sync_tolerance
    # released at the reference motor's zero phase crossing: counting starts there
    assert theta[0] % TWO_PI < 1.2 * sync * bs.dt + 1e-9
    bs.run_until(bs.t + 0.6)
    theta = bs.sim.motor_angles
    errors = np.remainder(theta - theta[0] + math.pi, TWO_PI) - math.pi
    assert np.max(np.abs(errors)) <= bs.config.sync_tolerance


def test_a_block_ends_exactly_at_its_stop_phase_after_its_revolutions(params):
    w = 9800.0 * RPM
    bs = BoardSimulation(params)
    bs.reset(phases=(0.3, 0.0, 2.0))
    reports = bs.run_program(Program((Block((-w, 0.0, w), 40, 1.25, 9),), 4))
    events = _events(reports)
    assert [e[0] for e in events] == ['accepted', 'block_started', 'state', 'block_done',
                                      'program_done']
    # the reference motor is D, turning clockwise: s theta_D at the cut is the origin (a
    # multiple of 2 pi) + 40 revolutions + the stop phase, to the core's 1e-6 rad
    done = [r for r in reports if r.event_name == 'block_done'][0]
    assert done.blocks_done == 1 and done.block_id == 9 and done.program_id == 4
    assert 40.0 <= done.revolutions < 41.0 + 1.25 / TWO_PI
    spec = bs.sim.angle_stop
    assert spec is None   # released once the motors were at rest
    cut = [r for r in reports if r.state_name == 'coast'][0]
    assert cut.revolutions == pytest.approx(40.0 + 1.25 / TWO_PI, abs=0.2)
    assert np.all(bs.sim.motor_speeds == 0.0)


def test_the_cut_angle_is_exact(params):
    w = 9800.0 * RPM
    bs = BoardSimulation(params)
    bs.board.load_program(Program((Block((w, 0.0, -w), 10, 2.0, 1),), 1))
    origin = None
    while bs.sim.angle_stop_latch is None:
        bs.step()
        if origin is None and bs.board.state == 'run':
            origin = TWO_PI * math.floor(bs.sim.motor_angles[0] / TWO_PI)
    angle = bs.sim.angle_stop[2]
    assert angle == pytest.approx(origin + 10 * TWO_PI + 2.0, abs=1e-12)
    theta_at_cut = bs.sim.motor_angles[0]   # the core held 0 V from the crossing on
    assert theta_at_cut >= angle - 1e-6


def test_blocks_run_back_to_back_without_the_host(params):
    w = 9800.0 * RPM
    wr = 9300.0 * RPM
    bs = BoardSimulation(params)
    program = Program((Block((-w, 0.0, w), 30, 0.0, 1), Block((wr, wr, wr), 20, 0.5, 2),
                       Block((0.0, -w, w), 10, 0.0, 3)), 11)
    reports = bs.run_program(program)
    done = [r for r in reports if r.event_name == 'block_done']
    assert [r.block_id for r in done] == [1, 2, 3]
    assert [r.blocks_done for r in done] == [1, 2, 3]
    assert reports[-1].event_name == 'program_done' and reports[-1].blocks_total == 3
    assert bs.board.state == 'idle'
    # the rotation block turned the platform counterclockwise; the translations moved it
    _run_to_rest(bs)
    assert bs.sim.pose[2] > 0.0
    assert math.hypot(*bs.sim.pose[:2]) > 1e-7


def test_same_program_same_trajectory_bit_for_bit_whenever_it_starts(params):
    w, wr = 9900.0 * RPM, 9400.0 * RPM
    program = Program((Block((-w, 0.0, w), 25, 0.7, 1), Block((-wr, -wr, -wr), 12, 0.0, 2)),
                      1)
    poses = []
    for idle_ticks in (0, 1, 777, 3001):
        bs = BoardSimulation(params)
        bs.run_ticks(idle_ticks)          # the program arrives later: nothing else differs
        reports = bs.run_program(program)
        _run_to_rest(bs)
        poses.append((bs.sim.pose.tolist(), bs.t - idle_ticks * bs.dt,
                      [r.revolutions for r in reports if r.event_name == 'block_done']))
    for other in poses[1:]:
        assert other[0] == poses[0][0]
        assert other[2] == poses[0][2]
        assert other[1] == pytest.approx(poses[0][1], abs=1e-9)


def test_a_held_motor_is_a_phase_lock_fault_and_the_block_is_aborted(params):
    w = 9300.0 * RPM
    bs = BoardSimulation(params)
    bs.fail_motor(1)   # E's driver stage is dead
    reports = bs.run_program(Program((Block((w, w, w), 50, 0.0, 1),
                                      Block((-w, 0.0, w), 50, 0.0, 2)), 6))
    fault = [r for r in reports if r.event_name == 'fault'][-1]
    assert fault.fault_name == 'phase_lock'
    assert fault.state_name == 'fault'
    assert 'not in step' in fault.message and 'E' in fault.message
    assert fault.blocks_done == 0
    assert fault.t == pytest.approx(bs.config.sync_timeout, abs=2 * bs.dt)
    out = bs.board.output
    assert out.volts.tolist() == [0.0, 0.0, 0.0] and out.sin_term.tolist() == [0.0, 0.0, 0.0]
    bs.run_until(bs.t + 0.5)
    assert bs.board.state == 'fault'       # the queue is gone: the D/F block never runs
    assert np.all(bs.sim.motor_speeds == 0.0)
    assert abs(bs.sim.pose[2]) < 1e-9      # never ran out of step: no rotation, no drift


def test_a_single_held_motor_is_a_stall(params):
    bs = BoardSimulation(params)
    bs.fail_motor(0)
    bs.board.command_speeds((500.0, 0.0, 0.0))
    for _ in range(30):
        bs.run_until(bs.t + 0.1)
        bs.board.heartbeat()
    assert bs.board.state == 'fault' and bs.board.fault == 'stall'
    assert 'motor D' in bs.board.message


def test_watchdog_ends_open_ended_motion_but_not_a_finite_program(params):
    cfg = BoardConfig(command_timeout=0.3)
    bs = BoardSimulation(params, cfg)
    w = 9000.0 * RPM
    bs.board.command_speeds((-w, 0.0, w))
    bs.run_until(0.29)
    assert bs.board.state in ('sync', 'run')
    bs.run_until(0.31)
    assert bs.board.state == 'fault' and bs.board.fault == 'watchdog'
    # a finite program needs no host: it runs to its end long after the timeout
    reports = bs.run_program(Program((Block((-w, 0.0, w), 150, 0.0, 1),), 2))
    assert reports[-1].event_name == 'program_done'
    assert reports[-1].t - reports[0].t > 1.0


def test_speed_command_of_the_same_pattern_changes_speed_without_a_new_start(params):
    bs = BoardSimulation(params)
    w1, w2 = 9500.0 * RPM, 10000.0 * RPM
    bs.board.command_speeds((0.0, -w1, w1))
    for _ in range(8):
        bs.run_until(bs.t + 0.1)
        bs.board.heartbeat()
    assert bs.board.state == 'run'
    revs = bs.board.revolutions
    assert bs.board.command_speeds((0.0, -w2, w2)) == ''
    bs.run_until(bs.t + 0.3)
    assert bs.board.state == 'run' and bs.board.revolutions > revs   # same count goes on
    assert bs.board.speeds[2] == pytest.approx(w2, rel=2e-3)
    # another pattern starts afresh (coast, then a synchronous start)
    bs.board.command_speeds((w1, w1, w1))
    bs.step()
    assert bs.board.state == 'coast'


@pytest.mark.parametrize('omega, words', [
    ((float('nan'), 0.0, 1000.0), 'must be finite'),
    ((1000.0, 0.0), 'must have 3 values'),
    (('a', 0.0, 1.0), 'must be a number'),
])
def test_bad_speed_commands_are_refused_and_change_nothing(params, omega, words):
    board = MotorBoard(params)
    assert board.command_speeds((-900.0, 0.0, 900.0)) == ''
    board.tick([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    reason = board.command_speeds(omega)
    assert words in reason
    assert board.block.omega == (-900.0, 0.0, 900.0)
    assert board.pop_reports()[-1].event_name == 'rejected'


def test_speeds_beyond_tipping_and_hopping_are_refused(params):
    board = MotorBoard(params)   # 3 % margin
    tip, hop = omega_tip(params.platform), omega_hop(params.platform)
    reason = board.command_speeds((-0.98 * tip, 0.0, 0.98 * tip))
    assert 'translation speed limit' in reason and 'omega_tip' in reason
    assert board.command_speeds((-0.96 * tip, 0.0, 0.96 * tip)) == ''
    reason = board.load_program(Program((Block((0.99 * hop,) * 3, 10, 0.0, 1),), 1))
    assert 'rotation speed limit' in reason and 'omega_hop' in reason
    assert board.block is None or board.block.omega[1] == 0.0


def test_voltage_commands_pass_through_within_the_limits(params):
    bs = BoardSimulation(params)
    board = bs.board
    assert board.command_voltages((1.1, 0.0, -1.1), (0.05, 0.0, 0.05)) == ''
    bs.run_ticks(3)
    assert board.state == 'voltage'
    assert board.output.volts.tolist() == [1.1, 0.0, -1.1]
    assert board.output.sin_term.tolist() == [0.05, 0.0, 0.05]
    reason = board.command_voltages((1.45, 0.0, -1.45), (0.1, 0.0, 0.0))
    assert 'peak voltage' in reason and '1.5 V' in reason
    reason = board.command_voltages((1.5, 0.0, -1.5))
    assert 'steady-state voltage' in reason and 'translation speed limit' in reason
    assert board.output.volts.tolist() == [1.1, 0.0, -1.1]   # the refused command changed nothing


def test_overspeed_is_a_fault(params):
    board = MotorBoard(params)
    w = 9500.0 * RPM
    board.command_speeds((-w, 0.0, w))
    theta = [0.0, 0.0, 0.0]
    limit = board.limits.speed_limit('translation')
    fast = 1.02 * limit
    for k in range(600):   # a motor driven faster than the board asks (a fake plant)
        board.heartbeat()
        speed = SYNC_FRACTION * omega_sl(params.platform, 'rotation') if k < 300 else fast
        theta = [theta[0] - speed * board.config.dt, 0.0, theta[2] + speed * board.config.dt]
        board.tick(theta, [-speed, 0.0, speed])
        if board.state == 'fault':
            break
    assert board.fault == 'overspeed'
    assert 'speed limit' in board.message


def test_ideal_speed_sources_step_the_constant_speed_x_total(params):
    # ideal sources: the paper's Sec. 7.2 input; a step per revolution of Eq. 38 exactly
    w = 10218.0 * RPM
    bs = BoardSimulation(params, speed_source='ideal')
    bs.board.command_speeds((-w, 0.0, w))
    for _ in range(6):
        bs.run_until(bs.t + 0.1)
        bs.board.heartbeat()
    assert bs.board.state == 'run'
    step = _step_per_revolution(bs, 2, 0.3)
    assert step[0] == pytest.approx(solve_cycle(params.platform, w, 'translation').total,
                                    rel=1e-4)
    assert 'need DC motors' in bs.board.command_voltages((1.0, 0.0, -1.0))


def test_stop_cuts_and_the_board_reports_it(params):
    bs = BoardSimulation(params)
    w = 9800.0 * RPM
    bs.board.load_program(Program((Block((-w, 0.0, w), 500, 0.0, 1),), 8))
    bs.run_until(0.6)
    assert bs.board.state == 'run'
    bs.board.pop_reports()
    bs.board.stop('cancel')
    bs.run_until(bs.t + 0.6)
    events = _events(bs.board.pop_reports())
    assert events[0][:2] == ('stopped', 'coast')
    assert events[-1][1] == 'idle'
    assert bs.board.status().blocks_done == 0
    assert np.all(bs.sim.motor_speeds == 0.0)


def test_board_config_validates(params):
    with pytest.raises(ValueError, match='rate_hz'):
        BoardConfig(rate_hz=10.0)
    with pytest.raises(ValueError, match='unknown board setting'):
        BoardConfig().replace(gain=1.0)
    with pytest.raises(ValueError, match='status_rate_hz'):
        BoardConfig(rate_hz=200.0, status_rate_hz=500.0)


@pytest.mark.parametrize('kwargs, words', [
    (dict(omega=(0.0, 0.0, 0.0)), 'every motor speed is 0'),
    (dict(omega=(1.0, 2.0)), 'must have 3 values'),
    (dict(omega=(1.0, 0.0, -1.0), revolutions=-1), 'out of range'),
    (dict(omega=(1.0, 0.0, -1.0), revolutions=2.5), 'whole number'),
    (dict(omega=(1.0, 0.0, -1.0), stop_phase=7.0), 'out of range'),
    (dict(omega=(1.0, 0.0, -1.0), stop_phase=float('inf')), 'finite'),
])
def test_blocks_validate(kwargs, words):
    with pytest.raises(ValueError, match=words):
        Block(**kwargs)


def test_programs_validate():
    with pytest.raises(ValueError, match='until stopped'):
        Program((Block((1.0, 0.0, -1.0), 0), Block((1.0, 0.0, -1.0), 5)))
    with pytest.raises(ValueError, match='must be a Block'):
        Program(((1.0, 0.0, -1.0),))
    block = Block((-3.0, 0.0, 3.0), 5)
    assert block.reference_motor == 0 and block.sense == -1 and block.group == (0, 2)
    assert block.pattern == 'translation'
    assert Block((1.0, 0.0, 0.0), 5).group == ()
    assert Block((2.0, 2.0, 2.0), 5).pattern == 'rotation'
