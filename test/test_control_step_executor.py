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
