"""
The velocity node's logic: ``cmd_vel`` and odom in, board motions out (ROS-free).

:class:`VelocityController` is driven by two inputs, both stamped on the
clock of ``odom`` (simulation time in the simulator):

- :meth:`~VelocityController.command` for each twist (body frame),
- :meth:`~VelocityController.update` for each pose on odom,

and returns :class:`Action` s for the node to send: ``speeds`` (an
open-ended board block via MotorCommand OMEGA: the board's speed loop and
phase lock hold it until the next command), ``program`` (finite blocks the
board runs by itself) or ``stop``.

Modes.

- ``speed``: the command lies along one primitive (within
  ``direction_tol``) or is a pure rotation.  The motor speed is
  :func:`~.velocity.inverse_velocity` of the commanded speed plus, with
  ``close_loop``, the gap between the integrated command and the pose on odom
  along the primitive divided by ``gap_time_constant`` (the synchronous
  start, the spin-up and the DC motors' slightly short steps are made up
  this way), at most v_max.  It is re-chosen every ``control_period`` of
  odom time.
- ``shared``: any other command.  Windows of ``window`` seconds of odom time
  start at the command: at each window's start the board gets one program
  (:func:`~.velocity.plan_window`) that moves the platform by the command
  times the window plus the gap to the integrated command, so that the mean
  velocity over every window matches the command.

Limits.  A speed along a primitive above v_max, or a combination the
window's blocks cannot fit, is scaled down to what the platform can do;
:attr:`VelocityController.limit` says so (the node warns, throttled, and
puts it on ``/diagnostics``).

Stops.  A zero twist stops the motors at once; so does a command older than
``timeout`` (checked on every odom pose: within ``timeout`` plus one odom
period), and :meth:`~VelocityController.stop`.

The target pose (the integrated command) starts at the pose where a motion
starts and restarts whenever the motion pattern changes (another primitive,
speed <-> shared), so an old gap is not carried into a new direction.
"""

from dataclasses import dataclass
import math

from .planner import compose
from .velocity import (
    check_twist, decompose, inverse_velocity, lateral_error_bound, plan_window,
    TABLE2_CALIBRATION, velocity_range,
)
from ..analysis.inverse import DEFAULT_SPEED_MARGIN

__all__ = ['Action', 'VelocityController']

#: In speed mode with the loop closed, the speed never goes below this fraction of the
#: command (the platform ahead of its target slows down but keeps going).
MIN_SPEED_FRACTION = 0.05


@dataclass(frozen=True)
class Action:
    """What to send: ``kind`` 'speeds' (payload: D, E, F rad/s), 'program' (WindowPlan), 'stop'."""

    kind: str
    payload: object = None
    note: str = ''


def _body(pose, target):
    """Return target - pose in the body frame of ``pose`` (dx, dy, dpsi wrapped)."""
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (c * dx + s * dy, -s * dx + c * dy, math.remainder(target[2] - pose[2], 2 * math.pi))


class VelocityController:
    """cmd_vel to board motions (see the module docstring); every time is odom time [s]."""

    def __init__(self, platform, margin=DEFAULT_SPEED_MARGIN, window=2.0, timeout=0.5,
                 control_period=0.1, gap_time_constant=1.0, direction_tol=0.01,
                 close_loop=True, calibration=None):
        self.platform = platform
        self.margin = float(margin)
        self.window = float(window)
        self.timeout = float(timeout)
        self.control_period = float(control_period)
        self.gap_time_constant = float(gap_time_constant)
        self.direction_tol = float(direction_tol)
        self.close_loop = bool(close_loop)
        self.calibration = calibration or TABLE2_CALIBRATION
        self.v_max = {kind: velocity_range(platform, kind, self.margin)[0]
                      for kind in ('translation', 'rotation')}
        self.mode = 'idle'
        self.limit = ''            # why the running command was scaled down ('' = it was not)
        self.command_value = (0.0, 0.0, 0.0)   # the command in force (after any scaling)
        self.pose = None           # newest (x, y, psi) on odom
        self.t = None              # its stamp
        self._pattern = None
        self._target = None
        self._t_command = None
        self._next = None          # speed: next control tick; shared: next window start
        self._setpoint = None

    # -- inputs ------------------------------------------------------------------------
    def command(self, linear, angular):
        """
        Take a twist (linear x, y, z [m/s]; angular x, y, z [rad/s]); return the actions.

        ValueError with the reason for a refused twist (non-finite, a field
        out of the plane) or before the first pose on odom; the motion in
        force is kept.
        """
        vx, vy, wz = check_twist(linear, angular)
        if self.t is None:
            raise ValueError('no pose on odom yet: the velocity node runs on the clock and '
                             'the pose of odom (simulator, or hardware bridge with a pose '
                             'sensor)')
        t = self.t
        if vx == 0.0 and vy == 0.0 and wz == 0.0:
            return self.stop('zero cmd_vel') if self.mode != 'idle' else []
        shares = decompose(vx, vy, wz, self.direction_tol)
        mode = 'speed' if len(shares) == 1 else 'shared'
        pattern = (mode,) + tuple(s.primitive.name for s in shares)
        command, limit = self._limited(mode, shares, (vx, vy, wz))
        self._t_command = t
        self.command_value = command
        self.limit = limit
        actions = []
        if pattern != self._pattern:
            actions.extend(self._begin(mode, pattern, t))
        elif mode == 'speed':
            actions.extend(self._speed_action())
        return actions

    def update(self, t, pose):
        """Take a pose (x, y, psi) stamped ``t`` on odom; return the actions due."""
        last = self.t
        self.t = float(t)
        self.pose = tuple(float(v) for v in pose)
        if self.mode == 'idle':
            return []
        if last is not None and self.t > last:
            vx, vy, wz = self.command_value
            dt = self.t - last
            self._target = compose(self._target, (vx * dt, vy * dt, wz * dt))
        if self.timeout > 0.0 and self.t - self._t_command > self.timeout:
            return self.stop(f'no cmd_vel for {self.timeout:g} s')
        if self.t + 1e-9 < self._next:
            return []
        if self.mode == 'speed':
            self._next += self.control_period * max(
                1, math.floor((self.t - self._next) / self.control_period + 1e-9) + 1)
            return self._speed_action()
        self._next += self.window
        return self._window_action()

    def stop(self, reason='stop'):
        """End the motion: return the stop action (nothing when idle)."""
        was = self.mode
        self._reset()
        return [Action('stop', None, reason)] if was != 'idle' else []

    def yield_motion(self):
        """Give the board up without a stop (a follow_path goal took it over)."""
        self._reset()

    def _reset(self):
        self.mode = 'idle'
        self._pattern = None
        self._target = None
        self._setpoint = None
        self.limit = ''
        self.command_value = (0.0, 0.0, 0.0)

    # -- modes ----------------------------------------------------------------------------
    def _limited(self, mode, shares, command):
        """Return (command scaled to what the platform can do, reason or '')."""
        vx, vy, wz = command
        if mode == 'speed':
            share = shares[0]
            kind = share.primitive.kind
            v_max = self.v_max[kind]
            unit = 'm/s' if kind == 'translation' else 'rad/s'
            # along the primitive: its own length (a translation within direction_tol)
            ux, uy, upsi = share.primitive.unit()
            along = share.amount
            if along <= v_max:
                return (along * ux, along * uy, along * upsi), ''
            return (v_max * ux, v_max * uy, v_max * upsi), (
                f'{kind} {along:.6g} {unit} clamped to the fastest along '
                f'{share.primitive.name}, {v_max:.6g} {unit} '
                f'({self.margin * 100:g} % below '
                f'{"omega_tip" if kind == "translation" else "omega_hop"})')
        plan = plan_window(self.platform, (vx * self.window, vy * self.window,
                                           wz * self.window), self.window, self.margin,
                           self.calibration, self.direction_tol)
        if plan.scale >= 1.0:
            return command, ''
        k = plan.scale
        return (vx * k, vy * k, wz * k), (
            f'cmd_vel ({vx:.6g} m/s, {vy:.6g} m/s, {wz:.6g} rad/s) scaled by {k:.3f}: '
            f'time-shared over {self.window:g} s windows, the blocks of '
            f'{" + ".join(s.primitive.name for s in shares)} (each with its '
            f'~{self.calibration["translation"].overhead_s:.2f} s synchronous start and '
            'stop) fit no more')

    def _begin(self, mode, pattern, t):
        actions = []
        if self.mode == 'speed' and mode == 'shared':
            # the board would take the program over the speed command, but the driver's
            # watchdog, armed by the speed commands, would then stop it: stop first (a
            # speed command replacing a program needs no stop)
            actions.append(Action('stop', None, 'speed -> shared'))
        self.mode = mode
        self._pattern = pattern
        self._target = self.pose
        self._setpoint = None
        if mode == 'speed':
            self._next = t + self.control_period
            actions.extend(self._speed_action())
        else:
            self._next = t + self.window
            actions.extend(self._window_action())
        return actions

    def _gap(self):
        return _body(self.pose, self._target)

    def _speed_action(self):
        vx, vy, wz = self.command_value
        share = decompose(vx, vy, wz, self.direction_tol)[0]
        primitive = share.primitive
        kind = primitive.kind
        speed = share.amount
        if self.close_loop:
            gap = self._gap()
            along = sum(g * u for g, u in zip(gap, primitive.unit()))
            speed = speed + along / self.gap_time_constant
        speed = min(max(speed, MIN_SPEED_FRACTION * share.amount), self.v_max[kind])
        omega = inverse_velocity(self.platform, speed, kind, self.margin).omega
        self._setpoint = primitive.motor_omegas(omega)
        return [Action('speeds', self._setpoint,
                       f'{primitive.name} at {speed:.6g} '
                       f'{"m/s" if kind == "translation" else "rad/s"}')]

    def _window_action(self):
        vx, vy, wz = self.command_value
        gap = self._gap() if self.close_loop else (0.0, 0.0, 0.0)
        w = self.window
        motion = (vx * w + gap[0], vy * w + gap[1], wz * w + gap[2])
        plan = plan_window(self.platform, motion, w, self.margin, self.calibration,
                           self.direction_tol)
        return [Action('program', plan, f'window of {w:g} s: {len(plan.blocks)} blocks')]

    @property
    def setpoint(self):
        """The motor speeds of speed mode (D, E, F) [rad/s], or None."""
        return self._setpoint

    def lateral_bound(self):
        """Largest distance [m] from the commanded straight line within a window (shared)."""
        vx, vy, _ = self.command_value
        return lateral_error_bound(vx, vy, self.window) if self.mode == 'shared' else 0.0
