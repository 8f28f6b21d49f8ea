"""Tests of the cycle-timed open-loop step executor (control/step_executor.py)."""

from dataclasses import dataclass
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from vibrobot_ros.analysis.critical_speeds import omega_sl, RPM
from vibrobot_ros.analysis.cycle import solve_cycle
from vibrobot_ros.control.step_executor import StepExecutor
from vibrobot_ros.params import load_params

PLATFORM = load_params().platform
W = 10218.0 * RPM                      # Sec. 7.2's translation example speed
STEP = solve_cycle(PLATFORM, W).total  # x_total at 10,218 rpm (Eq. 38), ~0.585 um
STOP = 0.02 * omega_sl(PLATFORM)   # as the planner node (nodes/planner.py)


@dataclass(frozen=True)
class _Primitive:
    kind: str
    signs: tuple = (-1.0, 0.0, 1.0)


@dataclass(frozen=True)
class _Block:
    motor_omegas: tuple
    cycles: int
    step: float
    segment_index: int = 0
    primitive: _Primitive = _Primitive('translation')


def _step_of(primitive, omega):
    return abs(solve_cycle(PLATFORM, omega, primitive.kind).total)


class _Motors:
    """Three motors following commanded speeds with a first-order lag (time constant tau)."""

    def __init__(self, tau=0.0, dt=1e-3, wrap=False):
        self.t, self.theta, self.omega = 0.0, np.zeros(3), np.zeros(3)
        self.tau, self.dt, self.wrap = tau, dt, wrap

    def step(self, command):
        command = np.asarray(command, dtype=float)
        if self.tau > 0.0:
            self.omega = command + (self.omega - command) * math.exp(-self.dt / self.tau)
        else:
            self.omega = command.copy()
        self.theta = self.theta + self.omega * self.dt
        self.t += self.dt
        theta = np.remainder(self.theta + math.pi, 2 * math.pi) - math.pi if self.wrap \
            else self.theta
        return self.t, theta, self.omega


def _run(executor, motors, limit_s=5.0, every=1):
    """Run to the end; return the revolutions (3,) and the cycles counted at the stop."""
    k, at_stop = 0, None
    while executor.active and motors.t < limit_s:
        command = executor.command()
        if at_stop is None and not np.any(command):
            at_stop = executor.status().cycles_done
        sample = motors.step(command)
        k += 1
        if k % every == 0:
            executor.update(*sample)
    return motors.theta / (2 * math.pi), at_stop


def test_constant_speed_block_runs_its_cycles():
    ex = StepExecutor(_step_of, STOP)
    ex.start([_Block((-W, 0.0, W), 50, STEP)])
    motors = _Motors()
    revs, at_stop = _run(ex, motors)
    assert ex.done
    assert at_stop in (49, 50)
    assert abs(revs[2]) == pytest.approx(50, abs=1.0)
    assert revs[0] == pytest.approx(-revs[2])


@pytest.mark.parametrize('wrap,every', [(True, 1), (True, 3), (False, 3), (False, 20)])
def test_wrapped_angles_and_dropped_samples_count_the_same(wrap, every):
    # 3 samples skipped at 1 ms: 3.2 rad per gap, more than pi, so only the speed-based
    # unwrapping counts right; 20 ms gaps (3.4 revolutions) need unwrapped angles, and
    # the block can only end at a sample: up to one gap late.
    ex = StepExecutor(_step_of, STOP)
    ex.start([_Block((-W, 0.0, W), 40, STEP)])
    revs, _ = _run(ex, _Motors(wrap=wrap), every=every)
    assert ex.done
    late = every * 1e-3 * W / (2 * math.pi)
    assert 40 - 1.0 <= abs(revs[2]) <= 40 + 1.0 + late


def test_spin_up_is_made_up_by_extra_revolutions():
    # With a 20 ms lag the first revolutions run below omega_c and make no step
    # (Sec. 5.2), so the block needs more than its 50 cycles.
    ex = StepExecutor(_step_of, STOP)
    ex.start([_Block((-W, 0.0, W), 50, STEP)])
    motors = _Motors(tau=0.02)
    _, at_stop = _run(ex, motors)
    assert ex.done
    # Independent count: revolution k ends at t_k, the root of theta(t) = 2 pi k with
    # theta(t) = w (t - tau (1 - exp(-t / tau))); it adds the step at its mean speed.
    tau = 0.02

    def theta(t):
        return W * (t - tau * (1.0 - math.exp(-t / tau)))

    length, t_prev, expected = 0.0, 0.0, 0
    while length < 49.5 * STEP:
        expected += 1
        t_k = brentq(lambda t: theta(t) - 2 * math.pi * expected, t_prev, 10.0)
        length += _step_of(_Primitive('translation'), 2 * math.pi / (t_k - t_prev))
        t_prev = t_k
    assert expected > 55   # the start transient costs several cycles (no step below omega_c)
    assert at_stop == pytest.approx(expected, abs=1)


def test_pattern_change_waits_for_the_motors_to_stop():
    blocks = [_Block((-W, 0.0, W), 10, STEP, 0),
              _Block((W, W, W), 5, solve_cycle(PLATFORM, 9740 * RPM, 'rotation').total, 1,
                     _Primitive('rotation'))]
    ex = StepExecutor(_step_of, STOP)
    ex.start(blocks)
    motors = _Motors(tau=0.01)
    phases = []
    while ex.active and motors.t < 5.0:
        command = ex.command()
        status = ex.status()
        phases.append(status.phase)
        if status.phase == 'settle':
            assert np.all(command == 0.0)
        ex.update(*motors.step(command))
    assert ex.done
    assert 'settle' in phases
    assert ex.status().cycles_done >= 15


def test_same_pattern_blocks_follow_without_a_stop():
    w2 = 10100 * RPM
    blocks = [_Block((-W, 0.0, W), 10, STEP, 0),
              _Block((-w2, 0.0, w2), 10, solve_cycle(PLATFORM, w2).total, 1)]
    ex = StepExecutor(_step_of, STOP)
    ex.start(blocks)
    phases = []
    motors = _Motors()
    while ex.active and motors.t < 5.0:
        phases.append(ex.status().phase)
        ex.update(*motors.step(ex.command()))
    assert 'settle' not in phases
    assert ex.done


def test_cancel_commands_zero_at_once_and_finishes_when_stopped():
    ex = StepExecutor(_step_of, STOP)
    ex.start([_Block((-W, 0.0, W), 1000, STEP)])
    motors = _Motors(tau=0.01)
    for _ in range(50):
        ex.update(*motors.step(ex.command()))
    ex.cancel()
    assert np.all(ex.command() == 0.0)
    assert ex.active and not ex.done
    _run(ex, motors)
    assert ex.done and ex.status().cancelled


def test_bad_samples_are_ignored():
    ex = StepExecutor(_step_of, STOP)
    ex.start([_Block((-W, 0.0, W), 5, STEP)])
    assert not ex.update(0.0, [math.nan, 0, 0], [0, 0, 0])
    assert not ex.update(0.0, [0, 0], [0, 0, 0])
    assert not ex.update(math.inf, [0, 0, 0], [0, 0, 0])
    assert ex.update(0.0, [0, 0, 0], [0, 0, 0])
    assert not ex.update(0.0, [0, 0, 0], [0, 0, 0])   # not newer


def test_invalid_blocks_are_refused():
    ex = StepExecutor(_step_of, STOP)
    with pytest.raises(ValueError, match='3 finite'):
        ex.start([_Block((math.nan, 0.0, W), 5, STEP)])
    with pytest.raises(ValueError, match='running motor'):
        ex.start([_Block((0.0, 0.0, 0.0), 5, STEP)])
    with pytest.raises(ValueError, match='stop_speed'):
        StepExecutor(_step_of, 0.0)


def test_a_block_that_ends_in_a_stop_ends_early_by_the_expected_tail():
    tails = []
    ex = StepExecutor(_step_of, STOP, tail_of=lambda b, w: 3 * b.step,
                      on_tail=lambda b, length, w: tails.append(length))
    ex.start([_Block((-W, 0.0, W), 50, STEP)])
    _, at_stop = _run(ex, _Motors())        # tau = 0: the motors stop at once
    assert at_stop in (46, 47)              # 50 - 0.5 - 3 steps
    assert tails == [pytest.approx(0.0, abs=STEP)]
    # Motors that coast keep turning after the zero command: that motion is measured.
    # (tau = 0.2 s: about 2 revolutions pass before the speed falls below omega_c.)
    tails.clear()
    ex.start([_Block((-W, 0.0, W), 50, STEP)])
    motors = _Motors(tau=0.2)
    _, at_stop = _run(ex, motors)
    after = ex.status().cycles_done - at_stop
    assert after >= 1 and len(tails) == 1
    assert 0.0 < tails[0] <= after * STEP


def test_no_early_end_between_blocks_of_the_same_pattern():
    asked = []
    w2 = 10100 * RPM
    blocks = [_Block((-W, 0.0, W), 10, STEP, 0),
              _Block((-w2, 0.0, w2), 10, solve_cycle(PLATFORM, w2).total, 1)]
    ex = StepExecutor(_step_of, STOP, tail_of=lambda b, w: asked.append(b) or 2 * b.step)
    ex.start(blocks)
    _run(ex, _Motors())
    assert asked and all(b is blocks[1] for b in asked)   # only the last one stops


class _FastMotors(_Motors):
    """Motors that run 2 % faster than commanded (a speed loop not yet settled)."""

    def step(self, command):
        return super().step(1.02 * np.asarray(command, dtype=float))


def test_the_tail_is_asked_at_the_measured_speed():
    # A short block can stop before the driver's speed loop settled: the expected tail
    # and the learned one are in the steps of the speed the motors actually run at.
    asked, tails = [], []
    ex = StepExecutor(_step_of, STOP,
                      tail_of=lambda b, w: asked.append(w) or 2 * _step_of(b.primitive, w),
                      on_tail=lambda b, length, w: tails.append(w))
    ex.start([_Block((-W, 0.0, W), 30, STEP)])
    _run(ex, _FastMotors())
    assert asked[0] == pytest.approx(W)            # before a revolution: the planned speed
    assert asked[-1] == pytest.approx(1.02 * W, rel=1e-3)
    assert tails == [pytest.approx(1.02 * W, rel=1e-3)]
    # the block counts the larger steps of the faster speed: fewer revolutions
    big = _step_of(_Primitive('translation'), 1.02 * W)
    assert big > 1.1 * STEP
    assert ex.status().cycles_done <= math.ceil(30 * STEP / big) + 1


# -- angle stops ---------------------------------------------------------------------------
class _BoardMotors(_Motors):
    """Motors behind a board that applies MotorCommand's angle stop; commands arrive late."""

    def __init__(self, latency_s=0.0, **kwargs):
        super().__init__(**kwargs)
        self.queue = []          # (due time, command, stop)
        self.latency_s = latency_s
        self.spec, self.latched, self.cut_at = None, False, None
        self.cap = None

    def send(self, command, stop):
        self.queue.append((self.t + self.latency_s, np.asarray(command, dtype=float), stop))

    def step(self, _command=None):
        command = None
        while self.queue and self.queue[0][0] <= self.t + 1e-12:
            _, command, stop = self.queue.pop(0)
            if stop != self.spec:
                self.spec, self.latched = stop, False
            self.applied = command
        command = getattr(self, 'applied', np.zeros(3))
        if self.spec is not None and not self.latched:
            sense, motor, angle = self.spec
            if sense * (self.theta[motor] - angle) >= 0.0:
                self.latched, self.cut_at = True, self.theta.copy()
        command = np.zeros(3) if self.latched else command
        if self.cap is not None:            # a speed cap (the driver's synchronous start)
            command = np.clip(command, -self.cap(self.t), self.cap(self.t))
        return super().step(command)


def _run_board(executor, motors, limit_s=5.0):
    specs = []
    while executor.active and motors.t < limit_s:
        motors.send(executor.command(), executor.stop_spec())
        specs.append((motors.t, executor.stop_spec(), motors.theta.copy()))
        executor.update(*motors.step())
    return specs


@pytest.mark.parametrize('phase', [0.0, -0.4, 2.0])
def test_an_angle_stop_ends_the_block_at_its_phase_and_length(phase):
    ex = StepExecutor(_step_of, STOP, angle_stops=True, stop_phase=phase)
    ex.start([_Block((-W, 0.0, W), 50, STEP)])
    motors = _BoardMotors()
    _run_board(ex, motors)
    assert ex.done and motors.latched
    sense, motor, angle = motors.spec
    assert (sense, motor) == (-1, 0)      # motor D, clockwise: the block's reference
    # cut at the phase (D's angle in its sense, mod 2 pi) ...
    assert math.remainder(sense * motors.cut_at[0] - phase, 2 * math.pi) == pytest.approx(
        0.0, abs=W * 1e-3)
    # ... nearest to where the 50 steps are done: within half a revolution
    assert abs(sense * motors.cut_at[0]) / (2 * math.pi) == pytest.approx(50.0, abs=0.5 + 0.2)


def test_late_commands_do_not_move_an_angle_stop():
    # 120 ms of command latency (20 revolutions at 10,218 rpm): the zero command ends a
    # block that many revolutions late, the angle stop not at all.
    def run(angle_stops):
        ex = StepExecutor(_step_of, STOP, angle_stops=angle_stops)
        ex.start([_Block((-W, 0.0, W), 60, STEP)])
        motors = _BoardMotors(latency_s=0.12)
        _run_board(ex, motors)
        assert ex.done
        return abs(motors.theta[2]) / (2 * math.pi)
    prompt, late = run(True), run(False)
    assert prompt == pytest.approx(60.0, abs=0.7)
    assert late > prompt + 15.0


def test_a_stop_angle_close_ahead_does_not_move_and_is_held_until_the_motors_stop():
    # A lagging motor (spin-up): the estimate moves while the stop is far ahead, never
    # within stop_guard_s of running (a change must reach the motors first).
    guard = 0.05
    asked = []
    ex = StepExecutor(_step_of, STOP, angle_stops=True, stop_guard_s=guard,
                      tail_of=lambda b, w, angle_stop=False: asked.append(angle_stop) or 0.0)
    ex.start([_Block((-W, 0.0, W), 80, STEP)])
    motors = _BoardMotors(tau=0.03)
    specs = _run_board(ex, motors)
    assert ex.done and motors.latched and True in asked   # (before the angles are known
    # to be unwrapped, after a revolution, the zero-command rule asks without angle_stop)
    angles = [(t, spec[2], theta[0]) for t, spec, theta in specs if spec is not None]
    assert len({a for _, a, _ in angles}) > 1     # it moved during the spin-up ...
    final = angles[-1][1]
    near = [(t, a) for t, a, th in angles if abs(final - th) < guard * W]
    assert near and all(a == final for _, a in near)   # ... not once close
    # held after the cut until the motors stopped, then no stop
    after = [spec for t, spec, theta in specs if t > near[-1][0]]
    assert all(spec is None or spec[2] == final for spec in after)
    assert ex.stop_spec() is None


def test_wrapped_angles_have_no_angle_stop():
    ex = StepExecutor(_step_of, STOP, angle_stops=True)
    ex.start([_Block((-W, 0.0, W), 30, STEP)])
    motors = _BoardMotors(wrap=True)
    specs = _run_board(ex, motors)
    assert ex.done and all(spec is None for _, spec, _ in specs)
    assert 29.0 <= abs(motors.theta[2]) / (2 * math.pi) <= 31.5


def test_a_pattern_change_arms_the_next_block_afresh():
    blocks = [_Block((-W, 0.0, W), 20, STEP, 0),
              _Block((W, W, W), 10, solve_cycle(PLATFORM, 9740 * RPM, 'rotation').total, 1,
                     _Primitive('rotation', (1.0, 1.0, 1.0)))]
    ex = StepExecutor(_step_of, STOP, angle_stops=True)
    ex.start(blocks)
    motors = _BoardMotors(tau=0.005)
    specs = _run_board(ex, motors)
    assert ex.done
    refs = [spec[:2] for _, spec, _ in specs if spec is not None]
    assert refs[0] == (-1, 0) and refs[-1] == (1, 0)   # D clockwise, then D counterclockwise


def test_revolutions_in_a_long_gap_get_the_speeds_the_samples_imply():
    # A starved node sees the motors every 0.3 s through the spin-up: each revolution
    # in such a gap gets its time from a first-order approach between the sampled speeds
    # that turns the sampled angle, not from the gap's mean speed (in the steep step
    # function that counts far too little: nothing at all here, the motors being below
    # omega_c on average over each gap).
    def counted(every):
        ex = StepExecutor(_step_of, STOP)
        ex.start([_Block((-W, 0.0, W), 400, STEP)])
        motors = _Motors(tau=0.15)
        for k in range(1, 601):          # 0.6 s at 1 ms; both see the samples 1 and 600
            sample = motors.step(ex.command())
            if k % every == 0 or k == 1:
                ex.update(*sample)
        return ex.status().cycles_done, ex._length_done
    revs_fine, length_fine = counted(1)
    revs_gap, length_gap = counted(300)
    assert revs_gap == pytest.approx(revs_fine, abs=1)
    assert length_fine > 5 * STEP
    assert length_gap == pytest.approx(length_fine, rel=0.02)


def test_a_spin_up_profile_moves_the_stop_by_its_excess():
    # The profile says the count of a block from rest runs 3 steps ahead of the
    # platform (the spin-up's creep): the stop comes 3 revolutions later.
    from vibrobot_ros.control.spin_up import SpinUpProfile
    profile = SpinUpProfile(counted=np.full(10, STEP), moved=np.r_[np.full(7, STEP),
                                                                   np.zeros(3)],
                            speeds=np.full(10, W))
    cuts = []
    for profile_of in (None, lambda block: profile):
        ex = StepExecutor(_step_of, STOP, angle_stops=True, profile_of=profile_of)
        ex.start([_Block((-W, 0.0, W), 60, STEP)])
        motors = _BoardMotors()
        _run_board(ex, motors)
        assert ex.done and motors.latched
        cuts.append(abs(motors.cut_at[0]) / (2 * math.pi))
    assert profile.excess == pytest.approx(3 * STEP)
    assert cuts[1] - cuts[0] == pytest.approx(3.0, abs=0.2)   # 1 ms plant steps: 0.17 rev


def test_no_angle_stop_before_the_count_has_begun():
    # While the driver synchronises the motors below omega_sl (as long as their phases
    # take), a stop ahead would be a deadline only the planner's updates push on: none
    # is given until the first counted step; then the block still ends at its length.
    ex = StepExecutor(_step_of, STOP, angle_stops=True)
    ex.start([_Block((-W, 0.0, W), 30, STEP)])
    motors = _BoardMotors()
    motors.cap = lambda t: 0.5 * W if t < 0.4 else math.inf   # no step below omega_c
    specs = _run_board(ex, motors)
    assert ex.done and motors.latched
    assert all(spec is None for t, spec, _ in specs if t < 0.4)
    assert any(spec is not None for t, spec, _ in specs if t >= 0.4)
