"""
Open-loop execution of step blocks, timed by the motors' own revolutions (ROS-free).

The planner (:mod:`vibrobot_ros.planning`) turns a path into blocks: run the
motors at signed speeds ``motor_omegas`` for ``cycles`` motor cycles, one
step per cycle.  :class:`StepExecutor` runs such a list against measured
motor angles and speeds (``/joint_states`` in the planner node), and says at
every control tick which motor speeds to command:

* **Revolutions, not wall time.**  A cycle is one revolution of the block's
  reference motor (the first one that runs), counted from the measured
  angle.  Angles may arrive unwrapped (the simulator's; detected once an
  angle exceeds 2 pi, and then exact however many samples are lost) or
  wrapped, where each increment is unwrapped around the one the measured
  speed predicts (right while a gap between samples is short).
* **Steps of the measured speed.**  A completed revolution adds the step the
  forward model gives at that revolution's mean speed: the constant-speed
  cycle solution (Eq. 17-39, :func:`~vibrobot_ros.analysis.cycle.solve_cycle`),
  or that times the DC motors' ripple ratio (:mod:`~vibrobot_ros.analysis.
  motor_ripple`); nothing below omega_c, a little less while the motors spin
  up.  A block ends when the
  steps so added reach its length (``cycles * step``) to within half a step,
  so the motors' start transient is made up by extra revolutions rather than
  lost.  This is still open loop in the pose: no position feedback is used.
* **Stops are anticipated.**  A block that ends in a stop ends early by the
  motion expected after its zero command (``tail_of``: command latency and
  spin-down); the motion counted from that command until the motors stopped
  is reported (``on_tail``) so the caller can learn it.
* **Pattern changes stop first.**  Consecutive blocks with the same motor
  senses follow each other without a stop (only the speed changes).  Before
  a block with other senses, and at the end, the executor commands zero speed
  and waits until every motor is below ``stop_speed`` (a speed below
  omega_sl, where the platform cannot move).
* **Cancel** commands zero speed at once (the next command the caller sends).

All speeds in rad/s (signed by the sense of rotation, MotorCommand OMEGA
convention), angles in rad, times in s of any monotonic clock.
"""

from dataclasses import dataclass
import math

import numpy as np

__all__ = ['ExecutorStatus', 'StepExecutor']

_TWO_PI = 2.0 * math.pi

# Phases of the executor.
IDLE, RUN, SETTLE, STOPPING, DONE = 'idle', 'run', 'settle', 'stopping', 'done'


@dataclass(frozen=True)
class ExecutorStatus:
    """Snapshot of the execution, for feedback and logs."""

    phase: str             # idle, run, settle (between patterns), stopping, done
    block_index: int       # block running or next to run (-1 when idle)
    segment_index: int     # segment of that block (-1 when idle)
    cycles_done: int       # revolutions counted so far in the whole job [-]
    cycles_total: int      # revolutions planned for the whole job [-]
    block_progress: float  # fraction of the current block's length done [-]
    cancelled: bool


class StepExecutor:
    """
    Run a list of step blocks against measured motor angles and speeds.

    ``step_of(primitive, omega)``: step per cycle [m or rad, >= 0] of the
    block's primitive (``.kind`` 'translation' or 'rotation', ``.signs``) at
    mean speed ``|omega|`` [rad/s] -- the constant-speed cycle, or a model
    of the real motors (:class:`~vibrobot_ros.analysis.motor_ripple.DcStepModel`).
    ``stop_speed``: every |omega| below it counts as stopped [rad/s].
    ``tail_of(block, omega)``: the motion [m or rad] expected after the zero
    command that ends a block (command latency and spin-down) when the motors
    run at ``omega`` [rad/s, > 0], the mean speed of the last revolution (the
    block's own speed before one completed): a block that ends in a stop ends
    that much early.  A short block can end before the speed loop settled,
    and the step, steep in the speed, then differs from the planned one.
    ``on_tail(block, length, omega)``: called with the motion counted from
    that command until the motors stopped and the speed at the command, so
    the owner can learn the tail.
    """

    def __init__(self, step_of, stop_speed, tail_of=None, on_tail=None):
        if not (math.isfinite(stop_speed) and stop_speed > 0.0):
            raise ValueError(f'stop_speed = {stop_speed!r} must be a positive finite speed')
        self._step_of = step_of
        self._stop_speed = float(stop_speed)
        self._tail_of = tail_of
        self._on_tail = on_tail
        self._counting = None      # block whose revolutions are counted (also while it stops)
        self._stop_mark = 0.0      # length counted when its zero command went out
        self._stop_speed_w = None  # speed [rad/s] when it went out
        self._w_rev = None         # mean speed of the block's last revolution [rad/s]
        self._blocks = ()
        self._phase = IDLE
        self._index = -1
        self._cancelled = False
        self._cycles_done = 0
        self._last = None          # (t, theta (3,), omega (3,)) newest sample
        self._unwrapped = False    # the angles are unwrapped (seen beyond 2 pi)
        self._reset_block_counters()

    # -- job control -----------------------------------------------------------------
    def start(self, blocks):
        """Start a new job (replacing any running one); an empty list is done at once."""
        for block in blocks:
            omegas = np.asarray(block.motor_omegas, dtype=float)
            if omegas.shape != (3,) or not np.all(np.isfinite(omegas)):
                raise ValueError(f'block motor_omegas {block.motor_omegas!r}: need 3 finite '
                                 'speeds')
            if not np.any(omegas != 0.0):
                raise ValueError('a block needs at least one running motor')
            if int(block.cycles) < 0:
                raise ValueError(f'block cycles = {block.cycles!r} must be >= 0')
        self._blocks = tuple(blocks)
        self._counting = None
        self._cancelled = False
        self._cycles_done = 0
        self._index = 0
        self._reset_block_counters()
        if not self._blocks:
            self._phase = STOPPING
        else:
            self._phase = SETTLE if not self._motors_stopped() else RUN
        # A job that starts while the motors still run another pattern settles first;
        # a job whose first block has the running pattern starts at once.
        if self._blocks and self._phase == SETTLE and self._same_pattern_running(0):
            self._phase = RUN
        if self._phase == RUN:
            self._counting = self._blocks[0]

    def cancel(self):
        """Stop: command zero speed from now on and finish once the motors stopped."""
        if self._phase in (RUN, SETTLE):
            if self._phase == RUN:
                self._stop_mark = self._length_done
                self._stop_speed_w = self._speed(self._blocks[self._index])
            self._cancelled = True
            self._phase = STOPPING

    @property
    def active(self):
        """True while a job runs (including its final stop)."""
        return self._phase in (RUN, SETTLE, STOPPING)

    @property
    def done(self):
        """True once the job finished and the motors stopped."""
        return self._phase == DONE

    @property
    def blocks(self):
        """The blocks of the current job."""
        return self._blocks

    def status(self):
        """Return an :class:`ExecutorStatus` snapshot."""
        block = self._current_block()
        progress = 0.0
        if block is not None and self._phase == RUN:
            length = block.cycles * block.step
            progress = 1.0 if length <= 0.0 else min(1.0, self._length_done / length)
        return ExecutorStatus(
            phase=self._phase,
            block_index=self._index if self._blocks else -1,
            segment_index=(block.segment_index if block is not None else
                           (self._blocks[-1].segment_index if self._blocks else -1)),
            cycles_done=self._cycles_done,
            cycles_total=int(sum(int(b.cycles) for b in self._blocks)),
            block_progress=progress,
            cancelled=self._cancelled)

    # -- measurements ------------------------------------------------------------------
    def update(self, t, theta, omega):
        """
        Take a motor sample: time t [s], angles (3,) [rad], speeds (3,) [rad/s].

        Returns True if the sample was used (finite, newer than the last one).
        """
        theta = np.asarray(theta, dtype=float)
        omega = np.asarray(omega, dtype=float)
        if (theta.shape != (3,) or omega.shape != (3,) or not math.isfinite(t)
                or not np.all(np.isfinite(theta)) or not np.all(np.isfinite(omega))):
            return False
        if np.any(np.abs(theta) > _TWO_PI + 1e-9):
            self._unwrapped = True    # wrapped angles never leave [-2 pi, 2 pi]
        last = self._last
        self._last = (float(t), theta.copy(), omega.copy())
        if last is None:
            return True
        t0, theta0, omega0 = last
        dt = t - t0
        if dt <= 0.0:
            self._last = last
            return False
        if self._counting is not None:
            self._count(t0, theta0, omega0, float(t), theta, omega)
        self._advance_phase()
        return True

    def _count(self, t0, theta0, omega0, t1, theta1, omega1):
        block = self._counting
        ref = _reference_motor(block)
        raw = theta1[ref] - theta0[ref]
        if self._unwrapped:
            delta = raw   # exact, whatever the gap between the samples
        else:
            expected = 0.5 * (omega0[ref] + omega1[ref]) * (t1 - t0)
            delta = expected + math.remainder(raw - expected, _TWO_PI)
        sense = math.copysign(1.0, block.motor_omegas[ref])
        advance = sense * delta          # angle turned in the commanded sense
        if advance <= 0.0:
            return
        if self._rev_start_time is None:
            self._rev_start_time = t0    # the block's first revolution starts here
        angle_before = self._angle
        self._angle += advance
        # Every completed revolution: the step at its mean speed.
        while self._angle - self._rev_start_angle >= _TWO_PI:
            end_angle = self._rev_start_angle + _TWO_PI
            frac = (end_angle - angle_before) / advance
            t_end = t0 + frac * (t1 - t0)
            duration = t_end - self._rev_start_time
            w_rev = _TWO_PI / duration if duration > 0.0 else abs(omega1[ref])
            self._w_rev = w_rev
            self._length_done += self._step(block, w_rev)
            self._cycles_done += 1
            self._rev_start_angle = end_angle
            self._rev_start_time = t_end

    def _step(self, block, w_rev):
        try:
            step = float(self._step_of(block.primitive, w_rev))
        except ValueError:
            # Beyond the solved range (the driver keeps speeds below omega_tip / omega_hop,
            # so only a brief overshoot gets here): count the block's nominal step.
            step = block.step
        return step if math.isfinite(step) and step > 0.0 else 0.0

    # -- phase logic -----------------------------------------------------------------------
    def _advance_phase(self):
        if self._phase == RUN:
            block = self._blocks[self._index]
            early = (self._tail_of(block, self._speed(block))
                     if (self._tail_of and self._stops_after()) else 0.0)
            if self._length_done >= block.cycles * block.step - 0.5 * block.step - early:
                self._next_block()
        elif self._phase in (SETTLE, STOPPING):
            if self._motors_stopped():
                self._report_tail()
                if self._phase == SETTLE:
                    self._phase = RUN
                    self._reset_block_counters()
                    self._counting = self._blocks[self._index]
                else:
                    self._phase = DONE

    def _stops_after(self):
        """Tell whether the current block ends in a stop (last block or a pattern change)."""
        nxt = self._index + 1
        return nxt >= len(self._blocks) or _senses(self._blocks[nxt]) != _senses(
            self._blocks[self._index])

    def _report_tail(self):
        if self._counting is not None and self._on_tail is not None:
            w = self._stop_speed_w if self._stop_speed_w is not None else self._speed(
                self._counting)
            self._on_tail(self._counting, self._length_done - self._stop_mark, w)
        self._counting = None

    def _next_block(self):
        if self._stops_after():
            # Zero command now; keep counting this block's revolutions until the motors
            # stopped (its tail), then start the next block from rest.
            self._stop_mark = self._length_done
            self._stop_speed_w = self._speed(self._blocks[self._index])
            if self._index + 1 >= len(self._blocks):
                self._phase = STOPPING
            else:
                self._index += 1
                self._phase = SETTLE
            return
        self._index += 1
        self._reset_block_counters()
        self._counting = self._blocks[self._index]
        self._phase = RUN    # same pattern: only the speed changes
        self._carry_revolution()

    def _carry_revolution(self):
        """Start counting the next block from the current angle (no stop in between)."""
        if self._last is not None:
            self._rev_start_time = self._last[0]

    def _speed(self, block):
        """Mean speed of the last completed revolution of this block, else its planned one."""
        if self._w_rev is not None:
            return self._w_rev
        return float(np.max(np.abs(np.asarray(block.motor_omegas, dtype=float))))

    def _reset_block_counters(self):
        self._stop_mark = 0.0
        self._stop_speed_w = None
        self._w_rev = None
        self._angle = 0.0
        self._rev_start_angle = 0.0
        self._rev_start_time = None
        self._length_done = 0.0

    def _current_block(self):
        if not self._blocks or self._index < 0:
            return None
        return self._blocks[min(self._index, len(self._blocks) - 1)]

    def _motors_stopped(self):
        return self._last is None or bool(np.all(np.abs(self._last[2]) < self._stop_speed))

    def _same_pattern_running(self, index):
        if self._last is None:
            return False
        running = np.abs(self._last[2]) >= self._stop_speed
        wanted = np.asarray(self._blocks[index].motor_omegas, dtype=float)
        same_sense = np.sign(self._last[2]) == np.sign(wanted)
        return bool(np.all(~running | same_sense) and np.all((wanted != 0.0) | ~running))

    # -- output --------------------------------------------------------------------------
    def command(self):
        """Motor speeds to command now (3,) [rad/s]: the block's, or zeros."""
        if self._phase == RUN:
            return np.asarray(self._blocks[self._index].motor_omegas, dtype=float)
        return np.zeros(3)


def _reference_motor(block):
    """Index of the motor whose revolutions count: the first one that runs."""
    return int(np.flatnonzero(np.asarray(block.motor_omegas, dtype=float) != 0.0)[0])


def _senses(block):
    return tuple(int(np.sign(w)) for w in block.motor_omegas)
