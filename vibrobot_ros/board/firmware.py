"""
The motor board: the platform's one fast loop, on its own clock (ROS-free).

:class:`MotorBoard` is what the board's firmware does once per control tick
(``BoardConfig.rate_hz``, 1 kHz by default) from its angle sensors: the
revolution count, the speed loop, the phase lock, the angle stop, the
watchdog and a queue of blocks (:mod:`.program`).  Everything that must
happen at a motor angle or within a revolution happens here, so a result
never depends on when a host's message arrives: the host sends programs and
setpoints and reads status.  The simulator runs this class inside its
integration on simulation time (:mod:`.simulated`); the board emulator runs
it over a serial line; firmware on a real board does the same.

Per tick, :meth:`MotorBoard.tick` takes the sampled angles and speeds and
returns a :class:`BoardOutput` to hold until the next tick: armature
voltages with the angle-locked terms (motor i gets V_i + S_i sin(theta_i) +
C_i cos(theta_i), applied by the PWM stage from the angle sensor), or, for
ideal speed sources, the speeds; and the angle stop the PWM stage applies
by itself between ticks (an angle compare: every motor to 0 V the instant
the stop motor reaches the angle).

Speed loop (a voltage-driven DC motor, Eq. 10-11).  Feed-forward
``voltage_for_speed`` (the steady state of Eq. 11) plus PI feedback on the
revolution-averaged speed (:func:`~._kernels.meter_add`).  The linearised motor is
K / (tau_m s + 1) with K = (k_T/R) / (k_T^2/R + b) and tau_m = J / (k_T^2/R
+ b) (40 ms for Table 1); kp = (2 tau_m / tau_cl - 1) / K and ki = tau_m /
(K tau_cl^2) put both closed-loop poles at -1/tau_cl (``tracking_time_
constant``).  The gravity term sin_term = gravity_compensation (R/k_T) m g r
cancels Eq. 11's m g r sin(theta), so the speed is flat within a
revolution, as the cycle analysis (Eq. 17-39) assumes; it gets what the
voltage leaves of ``voltage_limit``.  Limits: |V| at most the steady-state
voltage of the pattern's speed limit (so no overshoot passes omega_tip /
omega_hop), ``ramp_rate``; the integrator holds while the output is limited.

Phase lock.  The motors of a block with the same |omega| form a group; the
paper's patterns have their masses in step, s_i theta_i equal (Fig. 16: a 5
deg offset already moves the platform sideways and turns it).  Motors
stopped by friction land at any angle, so every block starts with a
synchronous start: the group runs at 0.8 omega_sl (Eq. 15; no leg can slide
there) and the motors ahead of the most lagging one run slower, by their
lead / ``phase_time_constant``, until every phase error is within
``sync_tolerance``; at the next zero crossing of the reference motor's
phase the group is released to its speed, and its revolutions count from
that crossing.  While it runs the lock goes on with at most
``phase_authority`` of slow-down.  A group not in step within
``sync_timeout``, or one whose error grows past ``phase_fault`` while it
runs, is a PHASE_LOCK fault: the block is aborted and the motors stop; it
never runs out of step.

Faults (PHASE_LOCK, STALL: a driven motor that does not turn, OVERSPEED: a
revolution average above the pattern's speed limit, WATCHDOG: no host
message for ``command_timeout`` during an open-ended motion) cut every motor
to 0 V, clear the queue and hold the board in FAULT until the next command.
"""

import math

import numpy as np

from . import _kernels as K
from .config import BoardConfig
from .limits import check_vector3, MOTORS, SpeedLimits
from .program import Block, Program
from .status import (
    BoardStatus, EV_ACCEPTED, EV_BLOCK_DONE, EV_BLOCK_STARTED, EV_FAULT, EV_PERIODIC,
    EV_PROGRAM_DONE, EV_REJECTED, EV_STATE, EV_STOPPED, FAULT_NONE, FAULT_OVERSPEED,
    FAULT_PHASE_LOCK, FAULT_STALL, FAULT_WATCHDOG, FAULTS, ST_COAST, ST_FAULT, ST_IDLE, ST_RUN,
    ST_SYNC, ST_VOLTAGE, STATES,
)
from ..analysis.critical_speeds import omega_sl
from ..physics.motor import gravity_compensation_voltage, time_constant

__all__ = ['BoardOutput', 'MotorBoard', 'SPEED_SOURCES', 'SYNC_FRACTION']

_TWO_PI = 2.0 * math.pi
#: Synchronous start: the group's speed as a fraction of the smaller omega_sl (Eq. 15-16).
SYNC_FRACTION = 0.8
#: Largest slow-down of the leading motors while a group synchronises (fraction of speed).
SYNC_AUTHORITY = 0.3
#: In step: every revolution average of the group within this fraction of the sync speed,
#: and every phase error within ``sync_tolerance`` ...
SYNC_SPEED_TOLERANCE = 0.005
#: ... for this long before the release, so that every block starts its spin-up from the
#: same steady state, whatever the angles the motors had come to rest at [s].
SYNC_SETTLE_S = 0.05
#: The overspeed guard trips at this factor above the pattern's speed limit.
OVERSPEED_FACTOR = 1.005
#: Motor kinds the board drives.
SPEED_SOURCES = ('dc', 'ideal')


def _wrap(angle):
    """Wrap an angle to (-pi, pi]."""
    return angle - _TWO_PI * math.floor((angle + math.pi) / _TWO_PI)


class BoardOutput:
    """
    What the board drives until its next tick.

    ``volts``, ``sin_term``, ``cos_term``: arrays (3,) per motor D, E, F [V]
    (motor i gets volts[i] + sin_term[i] sin(theta_i) + cos_term[i]
    cos(theta_i)); ``speeds``: the setpoints [rad/s] (what ideal speed
    sources run at); ``stop``: the angle stop ``(sense, motor, angle)`` of the
    PWM stage, or None (see :mod:`vibrobot_ros.physics.angle_stop`).  The
    board updates the arrays in place at its next tick: copy what you keep.
    """

    __slots__ = ('volts', 'sin_term', 'cos_term', 'speeds', 'stop')

    def __init__(self):
        self.volts = np.zeros(3)
        self.sin_term = np.zeros(3)
        self.cos_term = np.zeros(3)
        self.speeds = np.zeros(3)
        self.stop = None

    def zero(self):
        """Every motor at 0 V (0 rad/s), no stop."""
        self.volts[:] = 0.0
        self.sin_term[:] = 0.0
        self.cos_term[:] = 0.0
        self.speeds[:] = 0.0
        self.stop = None


class MotorBoard:
    """
    Firmware of the motor board (see the module docstring).

    ``params``: :class:`vibrobot_ros.params.Params` (motor model for the
    feed-forward, platform for the speed limits); ``config``:
    :class:`~.config.BoardConfig`; ``speed_source``: 'dc' (voltage-driven DC
    motors, Eq. 10-11) or 'ideal' (ideal speed sources: the setpoints are the
    speeds, as in the paper's Sec. 7.2 examples).

    Host side: :meth:`load_program`, :meth:`command_speeds`,
    :meth:`command_voltages`, :meth:`stop`, :meth:`heartbeat`; each returns
    '' when accepted or the reason it was refused (a refused command changes
    nothing).  Loop side: :meth:`tick` once per control period;
    :meth:`pop_reports` returns the status reports made since the last call.
    """

    def __init__(self, params, config=None, speed_source='dc'):
        if speed_source not in SPEED_SOURCES:
            raise ValueError(f'speed_source must be one of {SPEED_SOURCES}, got '
                             f'{speed_source!r}')
        self.config = BoardConfig() if config is None else config
        self.config.validate()
        self.speed_source = speed_source
        self._set_params(params)
        self._dt = self.config.dt
        self.reset()

    def _set_params(self, params):
        cfg = self.config
        self.params = params
        self.limits = SpeedLimits(params, cfg.speed_margin, cfg.voltage_limit)
        self.omega_sync = SYNC_FRACTION * min(float(omega_sl(params.platform, 'translation')),
                                              float(omega_sl(params.platform, 'rotation')))
        motor = params.motor
        tau_m = time_constant(motor)
        gain = (motor.k_T / motor.R) / (motor.k_T ** 2 / motor.R + motor.b)  # rad/s per V
        tau = cfg.tracking_time_constant
        self.kp = max(2.0 * tau_m / tau - 1.0, 0.0) / gain
        self.ki = tau_m / (gain * tau * tau)
        self._v_gravity = cfg.gravity_compensation * gravity_compensation_voltage(params)
        self._motor = motor
        self._motor_args = (motor.c, motor.k_T, motor.R, motor.b)   # for the speed loop

    def reset(self):
        """Power-on state: idle, empty queue, no fault, board time 0."""
        self._k = 0
        # revolution-averaged speeds (_kernels.meter_add): 0.1 s of angle history
        self._hist = np.zeros((max(4, int(math.ceil(0.1 * self.config.rate_hz)) + 2), 3))
        self._meter_ints = np.zeros(5, dtype=np.int64)
        self._avg = np.zeros(3)
        self._state = ST_IDLE
        self._fault = FAULT_NONE
        self._message = ''
        self._queue = []
        self._program_id = 0
        self._blocks_total = 0
        self._blocks_done = 0
        self._block_index = -1
        self._block = None
        self._block_k0 = 0              # tick of the block's start
        self._origin = None            # sense-positive reference angle where counting began
        self._stop_angle = None        # sense-positive angle of the angle stop
        self._revolutions = 0.0
        self._block_end_pending = False
        self._host_k = 0               # tick of the last host message
        self._voltage_cmd = None       # (volts, sin, cos) of the VOLTAGE mode
        self._out = BoardOutput()
        self._integral = np.zeros(3)
        self._setpoint = np.zeros(3)
        self._errors = np.zeros(3)
        self._slow = np.zeros(3)
        self._omega = np.zeros(3)       # the block's speeds
        self._group = np.zeros(3, dtype=np.int64)
        self._prev_theta = np.zeros(3)
        self._have_prev = False
        self._reports = []
        self._next_periodic = 0
        self._period_ticks = max(1, int(round(self.config.rate_hz / self.config.status_rate_hz)))

    # -- properties ------------------------------------------------------------------
    @property
    def t(self):
        """Board time [s]: ticks done times the control period."""
        return self._k * self._dt

    @property
    def ticks(self):
        """Control ticks done since reset."""
        return self._k

    @property
    def state(self):
        """State name ('idle', 'voltage', 'sync', 'run', 'coast', 'fault')."""
        return STATES[self._state]

    @property
    def fault(self):
        """Fault name ('none' unless the board is in FAULT or reported one last)."""
        return FAULTS[self._fault]

    @property
    def message(self):
        """The reason of the last fault or rejection, or a note."""
        return self._message

    @property
    def block(self):
        """The block running (or synchronising, coasting), or None."""
        return self._block

    @property
    def revolutions(self):
        """Revolutions of the current block's reference motor since its release [-]."""
        return self._revolutions

    @property
    def speeds(self):
        """Revolution-averaged motor speeds [rad/s] (3,)."""
        return self._avg.tolist()

    @property
    def output(self):
        """The :class:`BoardOutput` of the last tick."""
        return self._out

    @property
    def phase_errors(self):
        """Phase errors of the locked group [rad] (3,); 0 outside the group."""
        return self._errors.tolist()

    @property
    def busy(self):
        """True while a block, a voltage command or the queue keeps the motors going."""
        return self._state in (ST_VOLTAGE, ST_SYNC, ST_RUN, ST_COAST) or bool(self._queue)

    def status(self, event=EV_PERIODIC):
        """Return a :class:`~.status.BoardStatus` of now."""
        block = self._block
        return BoardStatus(
            t=self.t, state=self._state, fault=self._fault, event=event,
            program_id=self._program_id, block_index=self._block_index,
            block_id=block.block_id if block is not None else 0,
            blocks_done=self._blocks_done, blocks_total=self._blocks_total,
            revolutions=self._revolutions, speed=tuple(self._avg.tolist()),
            setpoint=tuple(self._setpoint.tolist()), voltage=tuple(self._out.volts.tolist()),
            phase_error=tuple(self._errors.tolist()), message=self._message)

    def pop_reports(self):
        """Return the status reports made since the last call (oldest first)."""
        out, self._reports = self._reports, []
        return out

    def _report(self, event, message=None):
        if message is not None:
            self._message = message
        self._reports.append(self.status(event))

    # -- host side ---------------------------------------------------------------------
    def heartbeat(self):
        """
        Feed the watchdog as an accepted command does; return ''.

        For a host that holds a command it means to keep: over the serial link
        only commands feed it, not the link's HEARTBEAT frames, so a host whose
        driver died cannot keep an open-ended motion running.
        """
        self._host_k = self._k
        return ''

    def set_command_timeout(self, seconds):
        """Set the watchdog of open-ended motions [s] (0 = off), e.g. from a host's HELLO."""
        self.config = self.config.replace(command_timeout=float(seconds))

    def load_program(self, program, append=False):
        """
        Run ``program`` (:class:`~.program.Program`); return '' or the reason it is refused.

        ``append`` False: whatever runs is stopped (cut to 0 V, coasting) and
        the program's blocks follow once the motors are at rest; True: its
        blocks are queued after the current ones (same program id counts on).
        Refused: not a Program, or a block above its pattern's speed limit.
        """
        if not isinstance(program, Program):
            return self._reject(f'expected a Program, got {type(program).__name__}')
        for k, block in enumerate(program.blocks):
            reason = self.limits.speeds_reason(block.omega)
            if reason:
                return self._reject(f'program {program.program_id} block {k} '
                                    f'(id {block.block_id}): {reason}')
        self._host_k = self._k
        self._clear_fault()
        if append and program.program_id == self._program_id and self.busy:
            self._queue.extend(program.blocks)
            self._blocks_total += len(program.blocks)
        else:
            self._abort('replaced by program %d' % program.program_id)
            self._queue = list(program.blocks)
            self._program_id = program.program_id
            self._blocks_total = len(program.blocks)
            self._blocks_done = 0
            self._block_index = -1
        self._report(EV_ACCEPTED, f'program {program.program_id}: {len(program.blocks)} '
                                  f'blocks, {program.revolutions} revolutions')
        return ''

    def command_speeds(self, omega):
        """
        Run the motors at signed speeds ``omega`` [rad/s] until further notice.

        All zero stops the board (:meth:`stop`).  Otherwise an open-ended block
        (program id 0) that, when it continues a running open-ended block of
        the same senses and group, only changes the speeds; else it starts
        afresh (a synchronous start).  Returns '' or the reason it is refused.
        """
        values, reason = check_vector3('omega', omega)
        if values is None:
            return self._reject(reason)
        if not any(values):
            return self.stop('speed command 0')
        reason = self.limits.speeds_reason(values)
        if reason:
            return self._reject(reason)
        self._host_k = self._k
        block = Block(tuple(values), 0, 0.0, 0)
        current = self._block
        if (self._state in (ST_SYNC, ST_RUN) and not self._queue and current is not None
                and current.open_ended and self._program_id == 0
                and current.senses() == block.senses() and current.group == block.group):
            self._set_block(block)   # same pattern: new speeds, same count and lock
            self._clear_fault()
            return ''
        self._clear_fault()
        self._abort('replaced by a speed command')
        self._queue = [block]
        self._program_id = 0
        self._blocks_total = 1
        self._blocks_done = 0
        self._block_index = -1
        self._report(EV_ACCEPTED, 'speed command ' + ', '.join(
            f'{m} {w:.6g}' for m, w in zip(MOTORS, values)) + ' rad/s')
        return ''

    def command_voltages(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Drive the motors at voltages [V] with angle-locked terms, until further notice.

        A plain pass-through for a host that runs its own control: no ramp, no
        speed loop; refused above the voltage limit (peak, terms included) or
        the steady-state voltage of the pattern's speed limit.  All zero stops
        the board.  Returns '' or the reason.
        """
        checked = []
        for name, values in (('voltage', volts), ('sin_term', sin_term),
                             ('cos_term', cos_term)):
            arr, reason = check_vector3(name, values)
            if arr is None:
                return self._reject(reason)
            checked.append(arr)
        volts, sin_term, cos_term = checked
        if not any(volts) and not any(sin_term) and not any(cos_term):
            return self.stop('voltage command 0')
        if self.speed_source == 'ideal':
            return self._reject('voltage commands need DC motors; this board drives ideal '
                                'speed sources')
        reason = self.limits.voltages_reason(volts, sin_term, cos_term)
        if reason:
            return self._reject(reason)
        self._host_k = self._k
        self._clear_fault()
        if self._state != ST_VOLTAGE:
            self._abort('replaced by a voltage command')
            self._queue = []
            self._program_id = 0
            self._blocks_total = self._blocks_done = 0
            self._block_index = -1
            self._state = ST_VOLTAGE
            self._report(EV_ACCEPTED, 'voltage command')
        self._voltage_cmd = (volts, sin_term, cos_term)
        return ''

    def stop(self, reason='stop'):
        """Cut every motor to 0 V and clear the queue (they coast to rest); return ''."""
        self._host_k = self._k
        self._queue = []
        was = self._state
        self._abort(reason)
        if self._state == ST_FAULT:
            return ''
        if was != ST_IDLE:
            self._report(EV_STOPPED, reason)
        return ''

    def trip(self, fault, message):
        """
        Trip fault ``fault`` (a code of :mod:`.status`): a sensor outside the motor loop.

        For the simulated world's contact and table-edge checks (``FAULT_COLLISION``,
        ``FAULT_FELL``), as a bumper or a cliff sensor would: every motor 0 V (they
        coast), the queue cleared, state FAULT, a FAULT report with ``message``; the next
        command clears it.  A block that had reached its stop is counted done first.
        Returns ''.
        """
        self._host_k = self._k
        self._abort(message)
        self._fail(int(fault), message)
        return ''

    def reject(self, reason):
        """
        Report a host message refused before it reached the board; return the reason.

        E.g. bytes that do not decode, checked by the node that received them.
        """
        self._report(EV_REJECTED, reason)
        return reason

    _reject = reject

    def _clear_fault(self):
        if self._state == ST_FAULT:
            self._state = ST_IDLE
        self._fault = FAULT_NONE
        self._message = ''

    def _abort(self, why):
        """End the current block or voltage command now: cut to 0 V, coast."""
        self._voltage_cmd = None
        if self._state == ST_COAST and self._block_end_pending:
            # the block reached its stop and coasts: it is done, whatever comes next
            self._blocks_done += 1
            self._block_end_pending = False
            self._report(EV_BLOCK_DONE, f'block {self._block_index} done: '
                                        f'{self._revolutions:.3f} revolutions')
        if self._state in (ST_SYNC, ST_RUN):
            self._state = ST_COAST
            self._message = why
        elif self._state == ST_VOLTAGE:
            self._state = ST_COAST
            self._block = None
        self._stop_angle = None
        self._zero_output()

    def _fail(self, fault, message):
        self._queue = []
        self._voltage_cmd = None
        self._stop_angle = None
        self._state = ST_FAULT
        self._fault = fault
        self._zero_output()
        self._report(EV_FAULT, message)

    def _zero_output(self):
        self._out.zero()
        self._setpoint[:] = 0.0
        self._integral[:] = 0.0
        self._errors[:] = 0.0

    # -- the loop ------------------------------------------------------------------------
    def tick(self, theta, omega):
        """
        One control period: sample ``theta`` [rad] and ``omega`` [rad/s] (3,); return the output.

        The :class:`BoardOutput` holds until the next tick; board time then
        advances by one period.
        """
        t = self._k * self._dt
        theta = np.asarray(theta, dtype=float)
        K.meter_add(self._hist, self._meter_ints, self._avg, theta,
                    np.asarray(omega, dtype=float), self._dt)
        state = self._state
        if state == ST_IDLE and self._queue:
            self._start_next(theta)
            state = self._state
        if state in (ST_SYNC, ST_RUN):
            self._run_block(t, theta)
        elif state == ST_VOLTAGE:
            self._watchdog(t)
            if self._state == ST_VOLTAGE:
                volts, sin_term, cos_term = self._voltage_cmd
                out = self._out
                out.volts[:], out.sin_term[:], out.cos_term[:] = volts, sin_term, cos_term
        elif state in (ST_COAST, ST_FAULT):
            if state == ST_COAST and self._stopped():
                self._coasted()
        self._prev_theta[:] = theta
        self._have_prev = True
        self._k += 1
        if self._k >= self._next_periodic:
            self._next_periodic = self._k + self._period_ticks
            self._reports.append(self.status(EV_PERIODIC))
        return self._out

    def _stopped(self):
        return float(np.max(np.abs(self._avg))) < self.config.stopped_speed

    def _coasted(self):
        """End the block whose motors came to rest after the cut; report it."""
        self._stop_angle = None
        self._out.stop = None
        block = self._block
        self._state = ST_IDLE
        if block is not None and self._block_end_pending:
            self._blocks_done += 1
            self._block_end_pending = False
            self._report(EV_BLOCK_DONE, f'block {self._block_index} done: '
                                        f'{self._revolutions:.3f} revolutions')
            if not self._queue:
                self._report(EV_PROGRAM_DONE, f'program {self._program_id} done: '
                                              f'{self._blocks_done} blocks')
        elif not self._queue:
            self._report(EV_STATE, self._message)
        self._block = None

    def _start_next(self, theta):
        block = self._queue.pop(0)
        self._set_block(block)
        self._block_index += 1
        self._block_k0 = self._k
        self._block_end_pending = False
        self._revolutions = 0.0
        self._stop_angle = None
        self._integral[:] = 0.0
        self._in_step_since = None
        if block.group:
            self._state = ST_SYNC
            self._origin = None
        else:
            self._state = ST_RUN
            self._release(theta)
        self._report(EV_BLOCK_STARTED, block.describe())

    def _set_block(self, block):
        self._block = block
        self._block_limit = self.limits.speed_limit(block.pattern)
        self._omega[:] = block.omega
        self._group[:] = 0
        for i in block.group:
            self._group[i] = 1

    def _release(self, theta):
        """Start counting at the reference motor's last zero phase crossing; set the stop."""
        block = self._block
        ref, s = block.reference_motor, block.sense
        a = s * theta[ref]
        self._origin = _TWO_PI * math.floor(a / _TWO_PI)
        if block.open_ended:
            self._stop_angle = None
        else:
            self._stop_angle = self._origin + _TWO_PI * block.revolutions + block.stop_phase
            if self._stop_angle <= a:   # a zero-length remainder: the next crossing
                self._stop_angle += _TWO_PI

    def _watchdog(self, t):
        timeout = self.config.command_timeout
        if timeout <= 0.0:
            return
        open_ended = self._state == ST_VOLTAGE or (self._block is not None
                                                   and self._block.open_ended)
        if open_ended and (self._k - max(self._host_k, self._block_k0)) * self._dt >= timeout:
            self._fail(FAULT_WATCHDOG, f'watchdog: no host message for {timeout:g} s during '
                                       'an open-ended motion; motors stopped')

    def _run_block(self, t, theta):
        cfg = self.config
        block = self._block
        self._watchdog(t)
        if self._state == ST_FAULT:
            return
        omega = self._omega
        ref, s = block.reference_motor, block.sense
        group = block.group
        syncing = self._state == ST_SYNC
        avg = self._avg
        slow = self._slow
        # phase lock: phase errors of the group, the leaders slow down
        level = self.omega_sync if syncing else abs(omega[ref])
        if group:
            authority = SYNC_AUTHORITY if syncing else cfg.phase_authority
            worst = K.phase_lock(theta, omega, self._group, level, authority,
                                 cfg.phase_time_constant, self._errors, slow)
        else:
            worst = 0.0
            slow[:] = 0.0
        elapsed = (self._k - self._block_k0) * self._dt   # whole ticks: the same whenever
        if syncing:
            if worst <= cfg.sync_tolerance and self._sync_reached(group, avg):
                if self._in_step_since is None:
                    self._in_step_since = self._k
            else:
                self._in_step_since = None
            if (self._in_step_since is not None
                    and (self._k - self._in_step_since) * self._dt >= SYNC_SETTLE_S):
                # in step and steady: release at the reference motor's next zero crossing
                prev = self._prev_theta
                if self._have_prev and math.floor(s * theta[ref] / _TWO_PI) > math.floor(
                        s * prev[ref] / _TWO_PI):
                    self._state = ST_RUN
                    syncing = False
                    self._release(theta)
                    self._report(EV_STATE, f'block {self._block_index}: in step, released')
                    level = abs(omega[ref])
                    np.minimum(slow, cfg.phase_authority * level, out=slow)
            elif elapsed >= cfg.sync_timeout:
                self._fail(FAULT_PHASE_LOCK, self._phase_message(
                    f'phase lock: group {"".join(MOTORS[i] for i in group)} not in step '
                    f'after {elapsed:.2f} s', group, avg))
                return
        else:
            if group and worst > cfg.phase_fault:
                self._fail(FAULT_PHASE_LOCK, self._phase_message(
                    f'phase lock lost: group {"".join(MOTORS[i] for i in group)} out of step '
                    f'by {worst:.3f} rad (limit {cfg.phase_fault:g} rad)', group, avg))
                return
            limit = self._block_limit
            fastest = int(np.argmax(np.abs(avg)))
            if abs(avg[fastest]) > OVERSPEED_FACTOR * limit:
                self._fail(FAULT_OVERSPEED, (
                    f'overspeed: motor {MOTORS[fastest]} at {avg[fastest]:.6g} rad/s, above '
                    f'the {block.pattern} speed limit {limit:.6g} rad/s'))
                return
            a = s * theta[ref]
            self._revolutions = (a - self._origin) / _TWO_PI
            if self._stop_angle is not None and a >= self._stop_angle:
                self._state = ST_COAST       # the PWM stage cut at the angle
                self._block_end_pending = True
                self._zero_output()
                self._out.stop = (s, ref, s * self._stop_angle)
                return
        if elapsed >= cfg.sync_timeout:
            for i in range(3):
                if omega[i] != 0.0 and abs(avg[i]) < cfg.stopped_speed:
                    self._fail(FAULT_STALL, f'stall: motor {MOTORS[i]} driven for '
                                            f'{elapsed:.2f} s but not turning')
                    return
        setpoint = self._setpoint
        for i in range(3):
            w = omega[i]
            if w == 0.0:
                setpoint[i] = 0.0
            else:
                mag = min(abs(w), level) if syncing else abs(w)
                setpoint[i] = math.copysign(mag - slow[i], w)
        self._drive()
        self._out.stop = None if self._stop_angle is None else (s, ref, s * self._stop_angle)

    def _sync_reached(self, group, avg):
        level = self.omega_sync
        return all(abs(abs(avg[i]) - level) <= SYNC_SPEED_TOLERANCE * level for i in group)

    def _phase_message(self, head, group, avg):
        parts = [f'{MOTORS[i]} error {self._errors[i]:+.3f} rad, {avg[i]:.1f} rad/s'
                 for i in group]
        return f'{head} ({"; ".join(parts)}); block aborted, motors stopped'

    def _drive(self):
        """
        Run the speed loop: setpoints to voltages (DC) or speeds (ideal sources).

        A motor the phase lock slows gets the voltage cap of its slower speed
        limit, so the lock still acts when the loop asks for more than the cap
        (:func:`~._kernels.speed_loop`).
        """
        out = self._out
        out.speeds[:] = self._setpoint
        if self.speed_source == 'ideal':
            return
        cfg = self.config
        K.speed_loop(self._setpoint, self._avg, self._slow, out.volts, out.sin_term,
                     self._integral, self.kp, self.ki, self._dt, cfg.ramp_rate * self._dt,
                     cfg.voltage_limit, self._v_gravity, self._block_limit, *self._motor_args)
