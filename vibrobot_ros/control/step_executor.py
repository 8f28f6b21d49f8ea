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
* **Angle stops** (``angle_stops=True``, with unwrapped angles: those of
  the simulator and of the hardware bridge).  A block that ends in a stop
  ends at a motor angle instead, which the motors themselves apply
  (MotorCommand's angle stop, :mod:`vibrobot_ros.control.angle_stop`;
  :meth:`StepExecutor.stop_spec`), so that a zero command that comes late adds
  nothing.  The stop angle is where the length counted so far plus the steps
  still to come (at the speed the loop settles to from the measured one) plus the
  tail of a cut there reach the block's length, rounded to the nearest
  angle of the *stop phase*: the reference motor at ``stop_phase``
  (mod 2 pi, in its sense of rotation).  The phase matters: with Table 1,
  a cut near -0.4 rad moves the platform by 0-0.4 steps, elsewhere by up to
  ~40 (the braking makes the legs slip;
  :func:`~vibrobot_ros.analysis.motor_ripple.angle_stop_tail`).  The angle is
  re-estimated at every revolution, but changed only while both the old
  and the new one are more than ``stop_guard_s`` of running ahead: a change
  must reach the motors before they get there.  The block ends (and the
  executor commands zero) when the measured angle passes the stop angle.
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

#: The stop angle estimate follows the speed's approach over at most this many
#: revolutions (then the planned speed's step).
MAX_PREDICTED_REVOLUTIONS = 400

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
    the owner can learn the tail (not for blocks that ended at an angle stop).
    ``angle_stops``: end blocks at angle stops (see the module docstring);
    ``tail_of`` is then asked ``tail_of(block, omega, angle_stop=True)`` for
    the motion after a cut at ``stop_phase`` [rad] (a number, or a function
    of the block: the phase where the cut moves the platform least).  ``stop_guard_s`` [s]:
    how far ahead a stop angle must stay to be changed.  ``speed_settle_s``
    [s]: time constant with which the speed loop's error decays (the stop
    angle's estimate of the steps to come; 0: at the planned speed), unless
    ``profile_of(block)`` gives a :class:`~vibrobot_ros.control.spin_up.
    SpinUpProfile` of a block that starts from rest (None: unknown): that
    block's next revolutions are taken to follow it from the revolution as
    fast as its last one (:meth:`~vibrobot_ros.control.spin_up.SpinUpProfile.
    position`), and its stop angle is moved by the ``excess`` of its count
    over the motion (the spin-up's creep).
    """

    def __init__(self, step_of, stop_speed, tail_of=None, on_tail=None, angle_stops=False,
                 stop_phase=0.0, stop_guard_s=0.1, speed_settle_s=0.085, profile_of=None):
        if not (math.isfinite(stop_speed) and stop_speed > 0.0):
            raise ValueError(f'stop_speed = {stop_speed!r} must be a positive finite speed')
        if not callable(stop_phase) and not math.isfinite(stop_phase):
            raise ValueError(f'stop_phase = {stop_phase!r} must be finite (or a function)')
        if not (math.isfinite(stop_guard_s) and stop_guard_s >= 0.0):
            raise ValueError(f'stop_guard_s = {stop_guard_s!r} must be finite and >= 0')
        self._step_of = step_of
        self._stop_speed = float(stop_speed)
        self._tail_of = tail_of
        self._on_tail = on_tail
        self._angle_stops = bool(angle_stops)
        self._stop_phase = stop_phase if callable(stop_phase) else float(stop_phase)
        self._stop_guard_s = float(stop_guard_s)
        if not (math.isfinite(speed_settle_s) and speed_settle_s >= 0.0):
            raise ValueError(f'speed_settle_s = {speed_settle_s!r} must be finite and >= 0')
        self._settle_s = float(speed_settle_s)
        self._profile_of = profile_of
        self._held_stop = None     # the stop of a block that ended at one, while it stops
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
        self._held_stop = None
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
            self._from_rest = self._motors_stopped()

    def cancel(self):
        """Stop: command zero speed from now on and finish once the motors stopped."""
        if self._phase in (RUN, SETTLE):
            if self._phase == RUN:
                self._stop_mark = self._length_done
                self._stop_speed_w = self._speed(self._blocks[self._index])
                self._stop_angle = None     # stop now: the zero command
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
        if self._origin is None:
            self._origin = float(theta0[ref])
        if advance <= 0.0:
            self._origin += sense * advance   # turned back: the counted angle stays
            return
        if self._rev_start_time is None:
            self._rev_start_time = t0    # the block's first revolution starts here
        angle_before = self._angle
        self._angle += advance
        # Every completed revolution: the step at its mean speed.
        gap = _GapProfile(t1 - t0, advance, sense * omega0[ref], sense * omega1[ref])
        while self._angle - self._rev_start_angle >= _TWO_PI:
            end_angle = self._rev_start_angle + _TWO_PI
            t_end = t0 + gap.time_at(end_angle - angle_before)
            duration = t_end - self._rev_start_time
            w_rev = _TWO_PI / duration if duration > 0.0 else abs(omega1[ref])
            self._w_rev = w_rev
            self._length_done += self._step(block, w_rev)
            self._rev_lengths.append(self._length_done)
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
            if self._stops_after() and self._update_stop_angle(block):
                if self._stop_passed():
                    self._held_stop = self.stop_spec()
                    self._next_block()
                return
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
                    self._from_rest = True
                else:
                    self._phase = DONE

    # -- angle stops -------------------------------------------------------------------
    def _update_stop_angle(self, block):
        """Estimate the block's stop angle; return False if it cannot have one."""
        if not (self._angle_stops and self._unwrapped and self._origin is not None):
            return False
        if self._stop_angle is None and self._length_done <= 0.0:
            # Not before the count has begun: while the driver synchronises the motors
            # (below omega_sl, as long as their phases take) or they spin up, a stop
            # ahead is a deadline that only the planner's updates push on, and a
            # starved planner (0.3-1.3 s seen in the demo) let the motors reach it
            # before they had moved the platform at all.
            return False
        revs = len(self._rev_lengths)
        if self._stop_angle is not None and revs == self._stop_revs:
            return True     # estimated at every revolution (the estimate moves with them)
        self._stop_revs = revs
        ref = _reference_motor(block)
        sense = math.copysign(1.0, block.motor_omegas[ref])
        w_plan = float(np.max(np.abs(np.asarray(block.motor_omegas, dtype=float))))
        if self._plan_steps is None:   # the model over the speeds of a spin-up
            grid = w_plan * np.concatenate((np.linspace(0.0, 0.9, 10, endpoint=False),
                                            np.linspace(0.9, 1.06, 33)))
            self._plan_steps = (grid, np.array([self._step(block, w) for w in grid]))
        if self._step(block, w_plan) <= 0.0:
            return self._stop_angle is not None
        tail = (self._tail_of(block, w_plan, angle_stop=True) if self._tail_of else 0.0)
        if self._profile is None:
            profile = (self._profile_of(block) if (self._from_rest and self._profile_of)
                       else None)
            self._profile = () if profile is None else profile
            self._excess = 0.0 if profile is None else profile.excess
        # a block from rest counts what its spin-up really moves less than the count says
        remaining = block.cycles * block.step + self._excess - self._length_done - tail
        # from the last completed revolution on, one step per revolution at the speed
        # the speed loop settles to
        boundary = sense * self._origin + self._rev_start_angle
        ideal = boundary + _TWO_PI * self._revolutions_for(remaining, w_plan)
        phase = (float(self._stop_phase(block)) if callable(self._stop_phase)
                 else self._stop_phase)
        aligned = phase + _TWO_PI * round((ideal - phase) / _TWO_PI)
        now = sense * float(self._last[1][ref])
        if aligned <= now:      # never a stop behind the motor: the next one ahead
            aligned = phase + _TWO_PI * math.ceil((now - phase) / _TWO_PI)
        angle = sense * aligned
        old = self._stop_angle
        if old is None or angle == old:
            self._stop_angle = angle
            return True
        guard = self._stop_guard_s * abs(float(self._last[2][ref]))
        if min(aligned, sense * old) - now >= guard:
            self._stop_angle = angle
        return True

    def _revolutions_for(self, length, w_plan):
        """
        Revolutions [-] (not whole) the motors need for ``length`` more, from now.

        The speed is taken to approach the planned one exponentially from the
        last revolution's (the newest sample's before one completed), with
        time constant ``speed_settle_s``: the spin-up (90 % of the speed after
        ~0.2 s through the driver: 20-30 revolutions that make almost no
        step) and the speed loop's settling.  The steps of those revolutions
        come from a table of the model over the speed.  The step is steep in
        the speed (rotation at 9,200 rpm: 0.5 % faster, 20 % larger), so both
        matter even for a speed within 1 % of the planned one.
        """
        if length <= 0.0:
            return 0.0
        grid, steps = self._plan_steps
        if self._profile:
            return self._profile_revolutions(length, float(np.interp(w_plan, grid, steps)))
        s_plan = steps[-1] if grid[-1] == w_plan else float(np.interp(w_plan, grid, steps))
        w = self._w_rev
        if w is None:
            ref = _reference_motor(self._blocks[self._index])
            w = abs(float(self._last[2][ref]))
        dev = w - w_plan
        done, n = 0.0, 0
        while n < MAX_PREDICTED_REVOLUTIONS:
            if abs(dev) <= 1e-4 * w_plan or self._settle_s <= 0.0:
                return n + (length - done) / s_plan
            step = float(np.interp(w_plan + dev, grid, steps))
            if done + step >= length:
                return n + (length - done) / step
            done += step
            n += 1
            dev *= math.exp(-(_TWO_PI / max(w_plan + dev, 0.05 * w_plan)) / self._settle_s)
        return float(n)

    def _profile_revolutions(self, length, s_plan):
        """Revolutions for ``length`` more if the next ones follow the spin-up profile."""
        profile = self._profile
        w = self._w_rev
        if w is None:
            ref = _reference_motor(self._blocks[self._index])
            w = abs(float(self._last[2][ref]))
        w_plan = float(np.max(np.abs(np.asarray(self._blocks[self._index].motor_omegas))))
        revs = len(self._rev_lengths)
        if self._w_rev is None:
            start = 0
        elif self._at_speed_rev is not None or w >= w_plan * (1.0 - 1e-3):
            # at speed: the profile from where it first got there, by revolutions
            if self._at_speed_rev is None:
                self._at_speed_rev = revs
            start = profile.position(w_plan) + 1 + revs - self._at_speed_rev
        else:
            start = profile.position(w) + 1
        done = 0.0
        future = profile.counted[start:]
        for n, step in enumerate(future):
            if step > 0.0 and done + step >= length:
                return n + (length - done) / step
            done += float(step)
        return len(future) + (length - done) / s_plan

    def _stop_passed(self):
        block = self._blocks[self._index]
        ref = _reference_motor(block)
        sense = math.copysign(1.0, block.motor_omegas[ref])
        return sense * (float(self._last[1][ref]) - self._stop_angle) >= 0.0

    def stop_spec(self):
        """
        Return the angle stop to command now: ``(sense, motor, angle)``, or None.

        While a block that ends in a stop runs (with ``angle_stops`` and
        unwrapped angles), its stop angle; after it ended at that angle, the
        same stop until the motors stopped (so that it stays latched);
        otherwise None.
        """
        if self._phase == RUN and self._stop_angle is not None:
            block = self._blocks[self._index]
            ref = _reference_motor(block)
            return (int(math.copysign(1.0, block.motor_omegas[ref])), ref, self._stop_angle)
        if self._phase in (STOPPING, SETTLE):
            return self._held_stop
        return None

    def _stops_after(self):
        """Tell whether the current block ends in a stop (last block or a pattern change)."""
        nxt = self._index + 1
        return nxt >= len(self._blocks) or _senses(self._blocks[nxt]) != _senses(
            self._blocks[self._index])

    def _report_tail(self):
        self._held_stop = None
        if (self._counting is not None and self._on_tail is not None
                and self._stop_angle is None):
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
        self._origin = None        # absolute angle of the reference motor at counted angle 0
        self._rev_lengths = []     # length counted after each revolution of the block
        self._stop_angle = None    # the block's angle stop (absolute angle of its reference)
        self._stop_revs = -1       # revolutions counted when it was last estimated
        self._plan_steps = None    # (speeds, model steps): the table of the stop estimate
        self._from_rest = False    # the block started with the motors at rest
        self._profile = None       # its counted steps per revolution from rest (profile_of)
        self._excess = 0.0         # what its spin-up counts more than the platform moves
        self._at_speed_rev = None  # revolutions counted when it first reached its speed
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


class _GapProfile:
    """
    Angle over the time between two samples: a first-order approach between their speeds.

    A revolution that ends between two samples gets its time from it.  Over
    the usual 1 ms the angle is interpolated linearly, but a starved node
    sees the motors far apart (0.5 s across a spin-up, seen on a loaded
    machine), and with the gap's mean speed each revolution would count the
    step of that mean, which in the steep step function is far too little.
    The motors approach a speed as a first-order system (the motor's time
    constant, the speed loop's), so over a long gap the speed is taken as
    w(t) = w_inf + (w0 - w_inf) exp(-t / tau), through both sampled speeds
    and turning the sampled angle (tau and w_inf from those; exact for such
    an approach).  Where none fits (the angle is not between that of a
    linear speed change and a jump to w1), linear.
    """

    LONG_S = 5e-3    # shorter gaps: linear

    def __init__(self, dt, angle, w0, w1):
        self.dt, self.angle, self.w0, self.w1 = dt, angle, w0, w1
        self.tau = self.w_inf = None
        if dt < self.LONG_S or abs(w1 - w0) < 1e-6 * max(abs(w0), abs(w1)):
            return
        ramp, jump = 0.5 * (w0 + w1) * dt, w1 * dt   # the limits tau -> inf and tau -> 0
        if not min(ramp, jump) < angle < max(ramp, jump):
            return
        lo, hi = 1e-6 * dt, 1e6 * dt          # the turned angle is monotonic in tau
        for _ in range(80):
            mid = math.sqrt(lo * hi)
            if (self._turned(mid, dt) - angle) * (ramp - jump) > 0.0:
                hi = mid
            else:
                lo = mid
        self.tau = math.sqrt(lo * hi)
        self.w_inf = self._w_inf(self.tau)

    def _w_inf(self, tau):
        u = math.exp(-self.dt / tau)
        return (self.w1 - self.w0 * u) / (1.0 - u)

    def _turned(self, tau, t, w_inf=None):
        w_inf = self._w_inf(tau) if w_inf is None else w_inf
        return w_inf * t + (self.w0 - w_inf) * tau * (1.0 - math.exp(-t / tau))

    def time_at(self, angle):
        """Time after the first sample [s] when the motor had turned ``angle`` [rad]."""
        if self.tau is None:
            return self.dt * angle / self.angle
        lo, hi = 0.0, self.dt
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if self._turned(self.tau, mid, self.w_inf) < angle:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


def _reference_motor(block):
    """Index of the motor whose revolutions count: the first one that runs."""
    return int(np.flatnonzero(np.asarray(block.motor_omegas, dtype=float) != 0.0)[0])


def _senses(block):
    return tuple(int(np.sign(w)) for w in block.motor_omegas)
