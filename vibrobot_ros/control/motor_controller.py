"""
Motor controller of the platform: voltage or speed commands to armature voltages.

:class:`MotorController` drives the three vibration motors D, E, F (no ROS):

* **VOLTAGE** commands pass through, limited.
* **OMEGA** commands (rad/s, signed by sense of rotation) are tracked with the
  feed-forward of Eq. 11, ``physics.motor.voltage_for_speed``, plus PI
  feedback on the *revolution-averaged* measured speed.  The eccentric mass's
  gravity torque m g r sin(theta) makes the speed ripple by about +-0.5 % at
  10,000 rpm within every revolution; :class:`RevolutionAverager` removes it
  by measuring the time the motor took for its last whole revolution,
  omega_avg = 2 pi / (t_now - t(theta_now - 2 pi)), from the sampled angles
  (cubic Hermite interpolation between samples, using the sampled speeds), so
  the integral action drives the average, not the ripple, to the target.
* **Gravity compensation** (OMEGA): the output carries the angle-locked
  voltage term ``sin_term = gravity_compensation (R/k_T) m g r`` per running
  motor (:attr:`MotorController.angle_terms`, MotorCommand.sin_term), which
  the motor board applies as V + sin_term sin(theta) from its angle sensor.
  It cancels Eq. 11's gravity torque, so the speed is constant within a
  revolution, as the paper's cycle analysis (Sec. 5, x_total of Eq. 39)
  assumes.  The term gets what the voltage leaves of ``voltage_limit``, so
  near the limit the compensation is partial: at 10,218 rpm the 1.413 V of
  Eq. 11 leave 0.087 V of the 1.5 V limit, 68 % of the 0.127 V.  Without it
  (``gravity_compensation = 0``) the ripple above makes
  the net step 5-8 % smaller than x_total at the same mean speed
  (:mod:`vibrobot_ros.analysis.motor_ripple`), far faster (~170 Hz) than a
  500 Hz loop of revolution averages can correct.  VOLTAGE commands may carry
  their own angle terms; they pass through, limited.
* **Phase lock** (OMEGA): motors commanded to the same |omega| are held in
  step, s_i theta_i equal for senses s_i (:meth:`MotorController.phase_errors`):
  the phasing the paper's patterns assume.  A motor ahead of the group's most
  lagging one is slowed by its lead / ``phase_time_constant`` (at most
  ``phase_authority`` of its speed), so no motor exceeds its command.

Gains (pole placement): the linearised motor is K / (tau_m s + 1) with
K = (k_T/R) / (k_T^2/R + b) and tau_m = ``physics.motor.time_constant``
(40 ms for Table 1).  PI gains ``kp = (2 tau_m / tau_cl - 1) / K`` and
``ki = tau_m / (K tau_cl^2)`` put both closed-loop poles at -1/tau_cl
(``ControllerConfig.tracking_time_constant``, default 50 ms: kp = 3.5e-4
V s/rad, ki = 9.2e-3 V/rad for Table 1), so a model error (a disturbance
after the feed-forward) decays with tau_cl, not with the slower tau_m that a
pole-cancelling PI would leave.  50 ms, not faster: the feedback arrives
late (DDS, a loaded machine, the revolution average's half-revolution lag),
and with 20 ms the loop oscillated once the samples were ~20 ms old.
Anti-windup: the integrator holds while the
output is limited (voltage limit or ramp) in the direction the error pushes,
and it is bounded by the voltage limit.

Limits, applied in this order:

1. Commands: non-finite values or a wrong length raise ValueError (refused;
   the previous command stays in force).  Speeds are clamped to
   ``(1 - speed_margin)`` times the critical speed of the command's pattern
   (:func:`classify_pattern`): omega_tip for a translation (two motors in
   opposite senses, the third off), omega_hop for a rotation (all three in
   the same sense), the smaller of the two for any other pattern; and to the
   steady speed the voltage limit can reach.  Voltages are clamped to
   ``voltage_limit`` and to the steady-state voltage of that speed limit
   (Eq. 11), so a voltage command cannot drive the platform into tipping or
   hopping either.  Every clamp is returned in a :class:`CommandReport`.
2. Output: ``|V| <= voltage_limit`` and ``|dV/dt| <= ramp_rate`` for V and
   the angle terms (both ways); the angle terms get what V leaves of the
   limit, ``|V| + hypot(sin_term, cos_term) <= voltage_limit`` (the peak);
   in OMEGA mode also ``|V| <=`` the steady-state voltage of the pattern's
   speed limit (Eq. 11), so a transient overshoot of the speed loop cannot
   pass omega_tip / omega_hop either.
3. Watchdog: no command for more than ``command_timeout`` seconds sets all
   outputs to 0 V at once (not ramped) until the next command.

A motor commanded to 0 rad/s gets 0 V (it coasts to rest against its own
friction; no active braking).  Time ``t`` is any monotonic clock in seconds.
"""

from dataclasses import dataclass, fields, replace
import logging
import math

import numpy as np

from ..analysis.critical_speeds import omega_hop, omega_sl, omega_tip, RPM
from ..physics.motor import (
    gravity_compensation_voltage, steady_state_speed, time_constant, voltage_for_speed,
)

__all__ = [
    'CommandReport', 'ControllerConfig', 'MotorController', 'PATTERNS', 'RevolutionAverager',
    'classify_pattern',
]

_log = logging.getLogger(__name__)

MOTORS = ('D', 'E', 'F')
#: Motion patterns of a command (see :func:`classify_pattern`).
PATTERNS = ('stopped', 'translation', 'rotation', 'other')
TWO_PI = 2.0 * math.pi
#: Synchronous start: the sync speed as a fraction of the smaller omega_sl.
SYNC_FRACTION = 0.8
#: Largest slow-down of the leading motors while a group synchronises (fraction of speed).
SYNC_AUTHORITY = 0.3


def _vector3(name, values):
    """Return ``values`` as a float array of shape (3,) or raise ValueError naming the fault."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be 3 numbers (motors D, E, F), got {values!r}') from None
    if arr.ndim != 1 or arr.shape[0] != 3:
        raise ValueError(f'{name} must have 3 values (motors D, E, F), got '
                         f'{arr.size if arr.ndim <= 1 else arr.shape}')
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f'{name}[{i}] (motor {MOTORS[i]}) must be finite, got {arr[i]!r}')
    return arr.copy()


def _finite_time(name, t):
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number of seconds, got {t!r}') from None
    if not math.isfinite(t):
        raise ValueError(f'{name} must be finite, got {t!r}')
    return t


def classify_pattern(speeds):
    """
    Return the motion pattern of motor speeds D, E, F (signed; 0 = motor off).

    'translation': exactly two motors run, in opposite senses (Sec. 7.2);
    'rotation': all three run in the same sense; 'stopped': none runs;
    'other': anything else.
    """
    speeds = _vector3('speeds', speeds)
    running = speeds[speeds != 0.0]
    if running.size == 0:
        return 'stopped'
    if running.size == 2 and running[0] * running[1] < 0.0:
        return 'translation'
    if running.size == 3 and (np.all(running > 0.0) or np.all(running < 0.0)):
        return 'rotation'
    return 'other'


@dataclass(frozen=True)
class ControllerConfig:
    """
    Settings of :class:`MotorController` (SI units).

    voltage_limit: largest |V| per motor [V] (default 1.5 V: the single-cell
        battery of Sec. 10; Table 1's operating voltage is ~1.4 V).
    speed_margin: speed limit as a fraction below omega_tip / omega_hop [-].
    ramp_rate: largest |dV/dt| of the output [V/s].
    command_timeout: watchdog; outputs drop to 0 V this long after the last
        command [s].
    tracking_time_constant: closed-loop time constant of the speed loop [s].
    phase_time_constant: time constant of the phase lock [s]; 0 turns it off.
    phase_authority: largest speed change of the phase lock, as a fraction of
        the commanded speed [-].
    sync_tolerance: synchronous start: a group whose phases are further apart
        than this [rad] runs at most at the sync speed (below omega_sl, where
        the platform cannot move) until they are within it; 0 = off.
    sync_timeout: a group still not in step after this long [s] runs to its
        speed anyway (``MotorController.sync_timeouts`` counts it).
    gravity_compensation: gain on the angle-locked sin(theta) term that
        cancels Eq. 11's gravity torque in OMEGA mode, 1 = the model's
        (R/k_T) m g r, 0 = off [-].
    """

    voltage_limit: float = 1.5
    speed_margin: float = 0.03
    ramp_rate: float = 20.0
    command_timeout: float = 0.5
    tracking_time_constant: float = 0.05
    phase_time_constant: float = 0.15
    phase_authority: float = 0.05
    sync_tolerance: float = 0.02
    sync_timeout: float = 2.0
    gravity_compensation: float = 1.0

    # name -> (low, high, low inclusive, unit)
    RANGES = {
        'voltage_limit': (0.0, math.inf, True, 'V'),
        'speed_margin': (0.0, 1.0, True, '-'),
        'ramp_rate': (0.0, math.inf, False, 'V/s'),
        'command_timeout': (0.0, math.inf, False, 's'),
        'tracking_time_constant': (0.0, math.inf, False, 's'),
        'phase_time_constant': (0.0, math.inf, True, 's'),
        'phase_authority': (0.0, 0.5, True, '-'),
        'sync_tolerance': (0.0, math.pi, True, 'rad'),
        'sync_timeout': (0.0, math.inf, False, 's'),
        'gravity_compensation': (0.0, 2.0, True, '-'),
    }

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise ValueError naming the setting and its range if a value is invalid."""
        for f in fields(self):
            value = getattr(self, f.name)
            low, high, low_inclusive, unit = self.RANGES[f.name]
            left = '[' if low_inclusive else '('
            text = f'{left}{low:g}, {"inf" if math.isinf(high) else f"{high:g}"})'
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f'{f.name} must be a number, got {value!r}')
            ok = (value >= low if low_inclusive else value > low) and value < high
            if not (math.isfinite(value) and ok):
                raise ValueError(f'{f.name} = {value!r} is out of range; allowed {text} {unit}')

    def replace(self, **changes):
        """Return a validated copy with some settings changed."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = sorted(set(changes) - set(values))
        if unknown:
            raise ValueError(f'unknown controller setting(s) {unknown}; known: {list(values)}')
        values.update(changes)
        return ControllerConfig(**values)


@dataclass(frozen=True)
class CommandReport:
    """Outcome of a command: what was asked, what is applied, and every clamp."""

    mode: str                 # 'voltage' or 'omega'
    requested: np.ndarray     # (3,) V or rad/s as received
    applied: np.ndarray       # (3,) after the limits
    pattern: str              # see classify_pattern
    speed_limit: float        # rad/s, for this pattern
    clamped: tuple            # (3,) bool per motor
    reasons: tuple            # one text per clamped motor

    @property
    def any_clamped(self):
        """True if any motor's command was clamped."""
        return any(self.clamped)

    @property
    def message(self):
        """All clamp reasons in one line ('' if none)."""
        return '; '.join(self.reasons)


class RevolutionAverager:
    """
    Revolution-averaged speeds of motors D, E, F from sampled angles and speeds.

    :meth:`add` takes a sample (time, angles, speeds; either of angles or
    speeds may be None).  Angles may be wrapped (e.g. to [-pi, pi)); they are
    unwrapped with the sampled speeds as predictor.  Without angles, angles
    are integrated from the speeds (trapezoidal rule).  :attr:`average` is,
    per motor, 2 pi / (time of the last whole revolution), signed; where the
    samples do not yet span a revolution, the latest sampled speed (or the
    angle difference of the last two samples).  NaN before any sample.
    Without speeds, wrapped angles are unwrapped with the last average as
    predictor, which needs more than two samples per revolution when the
    history starts (true from rest); with speeds any rate works.
    """

    def __init__(self, window=0.25):
        self.window = _finite_time('window', window)
        if self.window <= 0.0:
            raise ValueError(f'window must be > 0 s, got {window!r}')
        self.reset()

    def reset(self):
        """Forget all samples."""
        self._t = []
        self._th = []
        self._om = []
        self._raw_prev = None
        self._has_theta = None
        self._has_omega = None
        self._avg = np.full(3, math.nan)

    @property
    def count(self):
        """Number of samples held."""
        return len(self._t)

    @property
    def average(self):
        """Revolution-averaged speeds [rad/s] (3,); NaN where unknown."""
        return self._avg.copy()

    @property
    def latest_time(self):
        """Time of the newest sample, or None."""
        return self._t[-1] if self._t else None

    @property
    def latest_angles(self):
        """
        Newest measured angles [rad] (unwrapped, equal to the samples mod 2 pi), or None.

        None before any sample and when the samples carry no angles.
        """
        if not self._t or not self._has_theta:
            return None
        return np.asarray(self._th[-1], dtype=float).copy()

    def add(self, t, theta=None, omega=None):
        """
        Add a sample at time ``t``; return False if it is not newer than the last one.

        A sample older than the last one (a clock reset) or after a gap longer
        than the window restarts the history.
        """
        t = _finite_time('measurement time', t)
        if theta is None and omega is None:
            raise ValueError('a measurement needs angles or speeds (motors D, E, F)')
        theta = None if theta is None else _vector3('measured_theta', theta)
        omega = None if omega is None else _vector3('measured_omega', omega)
        if self._t:
            last = self._t[-1]
            if t == last:
                return False
            if (t < last or t - last > self.window or (theta is not None) != self._has_theta
                    or (omega is not None) != self._has_omega):
                self.reset()
        if not self._t:
            self._has_theta, self._has_omega = theta is not None, omega is not None
            unwrapped = theta if theta is not None else np.zeros(3)
        else:
            dt = t - self._t[-1]
            if omega is not None:
                predicted = 0.5 * (self._om[-1] + omega) * dt
            else:
                predicted = np.where(np.isfinite(self._avg), self._avg, 0.0) * dt
            if theta is not None:
                raw = theta - self._raw_prev
                raw += TWO_PI * np.round((predicted - raw) / TWO_PI)
                unwrapped = self._th[-1] + raw
            else:
                unwrapped = self._th[-1] + predicted
        self._raw_prev = theta
        self._t.append(t)
        self._th.append(unwrapped)
        self._om.append(omega if omega is not None else np.full(3, math.nan))
        while len(self._t) > 2 and t - self._t[1] > self.window:
            del self._t[0], self._th[0], self._om[0]
        self._avg = self._compute()
        return True

    def _compute(self):
        T = np.asarray(self._t)
        TH = np.asarray(self._th)
        OM = np.asarray(self._om)
        n = len(T)
        avg = OM[-1].copy()  # NaN where speeds are not sampled
        if n < 2:
            return avg
        for i in range(3):
            d = TH[-1, i] - TH[:-1, i]
            found = np.flatnonzero(np.abs(d) >= TWO_PI)
            if found.size == 0:
                if not math.isfinite(avg[i]):
                    avg[i] = (TH[-1, i] - TH[-2, i]) / (T[-1] - T[-2])
                continue
            k = int(found[-1])
            sense = math.copysign(1.0, d[k])
            target = TH[-1, i] - sense * TWO_PI
            t_cross = self._crossing(T[k], T[k + 1], TH[k, i], TH[k + 1, i],
                                     OM[k, i], OM[k + 1, i], target)
            avg[i] = sense * TWO_PI / (T[-1] - t_cross)
        return avg

    @staticmethod
    def _crossing(t0, t1, th0, th1, om0, om1, target):
        """Time in [t0, t1] where the interpolated angle equals ``target``."""
        h = t1 - t0
        u = (target - th0) / (th1 - th0) if th1 != th0 else 1.0
        u = min(max(u, 0.0), 1.0)
        if not (math.isfinite(om0) and math.isfinite(om1)):
            return t0 + u * h  # no speeds: linear interpolation
        m0, m1 = om0 * h, om1 * h
        a = 2.0 * th0 + m0 - 2.0 * th1 + m1  # cubic Hermite a u^3 + b u^2 + m0 u + th0
        b = -3.0 * th0 - 2.0 * m0 + 3.0 * th1 - m1

        def f(u):
            return ((a * u + b) * u + m0) * u + th0 - target

        for _ in range(8):  # Newton from the linear guess (theta is nearly linear here)
            slope = (3.0 * a * u + 2.0 * b) * u + m0
            if slope == 0.0:
                break
            step = f(u) / slope
            u -= step
            if not 0.0 <= u <= 1.0:
                break
            if abs(step) < 1e-13:
                return t0 + u * h
        lo, hi = 0.0, 1.0  # not monotonic (a reversal) or no convergence: bisection
        f_lo = f(lo)
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            f_mid = f(mid)
            if (f_mid > 0.0) == (f_lo > 0.0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        return t0 + 0.5 * (lo + hi) * h


def _shrink(amplitude, room):
    """Per-motor factors <= 1 that bring ``amplitude`` within ``room`` (both (3,), >= 0)."""
    return np.where(amplitude > room, room / np.maximum(amplitude, 1e-300), 1.0)


class MotorController:
    """
    Voltage / speed controller of motors D, E, F (see the module docstring).

    Parameters
    ----------
    params: vibrobot_ros.params.Params (motor model and platform, for the
        feed-forward and the critical speeds).
    config: ControllerConfig (default settings if None).

    Use: :meth:`command_voltage` or :meth:`command_omega` when a command
    arrives, :meth:`update` every control period; it returns the voltages.

    """

    def __init__(self, params, config=None):
        self._config = ControllerConfig() if config is None else config
        self._config.validate()
        self._set_params(params)
        self._averager = RevolutionAverager()
        self.reset()

    # -- configuration -----------------------------------------------------
    def _set_params(self, params):
        self._params = params
        self._omega_tip = float(omega_tip(params.platform))
        self._omega_hop = float(omega_hop(params.platform))
        # Sync speed of the synchronous start: 80 % of the smaller omega_sl (Eq. 15), where
        # no leg can slide, so phases can be set without moving the platform.
        self._omega_sync = SYNC_FRACTION * min(float(omega_sl(params.platform, 'translation')),
                                               float(omega_sl(params.platform, 'rotation')))
        motor = params.motor
        self._tau_m = time_constant(motor)
        self._v_gravity = gravity_compensation_voltage(params)
        self._gain = (motor.k_T / motor.R) / (motor.k_T ** 2 / motor.R + motor.b)  # rad/s/V

    def configure(self, config=None, params=None):
        """
        Use new settings and/or parameters from now on, keeping the state.

        The active command is limited again with the new limits; returns its
        :class:`CommandReport` (None when idle).
        """
        if config is not None:
            config.validate()
            self._config = config
        if params is not None:
            self._set_params(params)
        self._integral[:] = np.clip(self._integral, -self._config.voltage_limit,
                                    self._config.voltage_limit)
        if self._mode == 'idle':
            return None
        report = self._limit(self._mode, self._report.requested)
        self._target = report.applied
        self._report = report
        return report

    @property
    def config(self):
        """The :class:`ControllerConfig` in use."""
        return self._config

    @property
    def params(self):
        """The :class:`vibrobot_ros.params.Params` in use."""
        return self._params

    @property
    def kp(self):
        """Proportional gain [V per rad/s]: (2 tau_m / tau_cl - 1) / K, at least 0."""
        ratio = 2.0 * self._tau_m / self._config.tracking_time_constant - 1.0
        return max(ratio, 0.0) / self._gain

    @property
    def ki(self):
        """Integral gain [V per rad]: tau_m / (K tau_cl^2)."""
        return self._tau_m / (self._gain * self._config.tracking_time_constant ** 2)

    @property
    def omega_tip(self):
        """Tipping speed of pure translation [rad/s] (analysis.omega_tip)."""
        return self._omega_tip

    @property
    def omega_hop(self):
        """Hopping speed of pure rotation [rad/s] (analysis.omega_hop)."""
        return self._omega_hop

    def speed_limit(self, pattern):
        """Largest |omega| [rad/s] allowed for a pattern (see :func:`classify_pattern`)."""
        if pattern not in PATTERNS:
            raise ValueError(f'pattern must be one of {PATTERNS}, got {pattern!r}')
        critical = {'translation': self._omega_tip, 'rotation': self._omega_hop}.get(
            pattern, min(self._omega_tip, self._omega_hop))
        return (1.0 - self._config.speed_margin) * critical

    def _critical_name(self, pattern):
        if pattern == 'translation':
            return 'omega_tip'
        if pattern == 'rotation':
            return 'omega_hop'
        return 'min(omega_tip, omega_hop)'

    # -- state ---------------------------------------------------------------
    def reset(self):
        """Drop the command and all state; outputs 0 V."""
        self._mode = 'idle'
        self._target = np.zeros(3)
        self._output = np.zeros(3)
        self._terms = np.zeros((2, 3))        # output sin_term, cos_term [V]
        self._user_terms = np.zeros((2, 3))   # of the active VOLTAGE command
        self._integral = np.zeros(3)
        self._t_prev = None
        self._t_command = None
        self._stamp_pending = False
        self._report = None
        self._tripped = False
        self._had_command = False
        self._feedback = False
        self._synced = None   # signature of the group that is in step, or None
        self._corrections = np.zeros(3)   # speed changes of the phase lock [rad/s]
        self._sync_start = None   # (signature, time) the group began to synchronise
        self._sync_timeouts = 0
        self._averager.reset()

    @property
    def mode(self):
        """'idle' (0 V), 'voltage' or 'omega'."""
        return self._mode

    @property
    def target(self):
        """Active command after the limits (V or rad/s by mode; zeros when idle)."""
        return self._target.copy()

    @property
    def output(self):
        """Voltages of the last :meth:`update` [V]."""
        return self._output.copy()

    @property
    def angle_terms(self):
        """Angle-locked terms (sin_term, cos_term) of the last :meth:`update` [V], (3,) each."""
        return self._terms[0].copy(), self._terms[1].copy()

    @property
    def gravity_voltage(self):
        """The model's gravity-compensation amplitude (R/k_T) m g r [V] (Eq. 11)."""
        return self._v_gravity

    @property
    def integral(self):
        """Integral term of the speed loop [V]."""
        return self._integral.copy()

    @property
    def average_speed(self):
        """Revolution-averaged measured speeds [rad/s] (NaN where unknown)."""
        return self._averager.average

    @property
    def feedback_active(self):
        """True if the last :meth:`update` used a measurement."""
        return self._feedback

    @property
    def last_report(self):
        """:class:`CommandReport` of the active command (None when idle)."""
        return self._report

    @property
    def watchdog_tripped(self):
        """True while the watchdog holds the outputs at 0 V after a command timed out."""
        return self._tripped

    def time_since_command(self, t):
        """Seconds since the last command at time ``t`` (inf if none)."""
        if self._t_command is None:
            return 0.0 if self._stamp_pending else math.inf
        return float(t) - self._t_command

    # -- commands ------------------------------------------------------------
    def command_voltage(self, volts, t=None, sin_term=None, cos_term=None):
        """
        Apply armature voltages of D, E, F [V] (limited); return the :class:`CommandReport`.

        ``t``: time of the command for the watchdog (default: the time of the
        next :meth:`update`).  ``sin_term``, ``cos_term``: angle-locked terms
        [V] (see MotorCommand.msg; default 0), scaled down where
        |V| + hypot(sin_term, cos_term) would exceed ``voltage_limit``.
        Raises ValueError (command refused, the previous one stays in force)
        for a wrong length or non-finite values.
        """
        volts = _vector3('voltages', volts)
        terms = np.zeros((2, 3))
        if sin_term is not None:
            terms[0] = _vector3('sin_term', sin_term)
        if cos_term is not None:
            terms[1] = _vector3('cos_term', cos_term)
        report = self._command('voltage', volts, t)
        cfg = self._config
        amplitude = np.hypot(terms[0], terms[1])
        room = np.maximum(cfg.voltage_limit - np.abs(report.applied), 0.0)
        over = amplitude > room * (1.0 + 1e-12)
        if np.any(over):
            terms = terms * _shrink(amplitude, room)
            clamped = list(report.clamped)
            reasons = list(report.reasons)
            for i in np.flatnonzero(over):
                clamped[i] = True
                reasons.append(f'motor {MOTORS[i]}: angle terms of amplitude '
                               f'{amplitude[i]:.4g} V scaled to {room[i]:.4g} V (the peak '
                               f'|V| + amplitude stays within the voltage limit '
                               f'{cfg.voltage_limit:g} V)')
            report = replace(report, clamped=tuple(clamped), reasons=tuple(reasons))
            self._report = report
        self._user_terms = terms
        return report

    def command_omega(self, omega, t=None):
        """
        Track motor speeds of D, E, F [rad/s, signed]; return the :class:`CommandReport`.

        See :meth:`command_voltage` for ``t`` and errors.
        """
        return self._command('omega', _vector3('omega', omega), t)

    def stop(self):
        """Drop the command: all outputs 0 V at once."""
        self._synced = None   # stopped motors land at any angle: synchronise again
        self._sync_start = None
        self._mode = 'idle'
        self._target = np.zeros(3)
        self._output = np.zeros(3)
        self._terms = np.zeros((2, 3))
        self._user_terms = np.zeros((2, 3))
        self._integral = np.zeros(3)
        self._report = None

    def _command(self, mode, values, t):
        if t is not None:
            t = _finite_time('command time', t)
        report = self._limit(mode, values)
        if mode != self._mode:
            self._integral[:] = 0.0
        else:  # a motor that changes sense (or stops) starts its integrator afresh
            flip = np.sign(report.applied) != np.sign(self._target)
            self._integral[flip] = 0.0
        if not np.any(report.applied):
            self._synced = None   # a stop: the motors land at any angle; synchronise again
            self._sync_start = None
        self._mode = mode
        self._target = report.applied
        self._report = report
        self._tripped = False
        self._had_command = True
        if t is None:
            self._stamp_pending = True
            self._t_command = None
        else:
            self._stamp_pending = False
            self._t_command = t
        if report.any_clamped:
            _log.debug('command clamped: %s', report.message)
        return report

    def _limit(self, mode, values):
        cfg = self._config
        motor = self._params.motor
        if mode == 'voltage':
            pattern = classify_pattern([steady_state_speed(motor, v) for v in values])
        else:
            pattern = classify_pattern(values)
        w_lim = self.speed_limit(pattern)
        critical = self._critical_name(pattern)
        margin = f'{100.0 * cfg.speed_margin:g} % below {critical}'
        reasons = []
        clamped = [False] * 3
        applied = values.copy()
        if mode == 'voltage':
            v_speed = voltage_for_speed(motor, w_lim)
            cap = min(cfg.voltage_limit, v_speed)
            for i, v in enumerate(values):
                if abs(v) > cap:
                    applied[i] = math.copysign(cap, v)
                    clamped[i] = True
                    if cap == cfg.voltage_limit:
                        why = f'voltage limit {cfg.voltage_limit:g} V'
                    else:
                        why = (f'{v_speed:.4g} V, the steady-state voltage of the {pattern} '
                               f'speed limit {w_lim / RPM:.0f} rpm ({margin})')
                    reasons.append(f'motor {MOTORS[i]}: {v:g} V clamped to '
                                   f'{applied[i]:.4g} V ({why})')
        else:
            w_reach = steady_state_speed(motor, cfg.voltage_limit)
            cap = min(w_lim, w_reach)
            for i, w in enumerate(values):
                if abs(w) > cap:
                    applied[i] = math.copysign(cap, w)
                    clamped[i] = True
                    if cap == w_lim:
                        why = f'{pattern} speed limit {w_lim / RPM:.0f} rpm ({margin})'
                    else:
                        why = (f'{w_reach / RPM:.0f} rpm, the steady speed at the voltage '
                               f'limit {cfg.voltage_limit:g} V')
                    reasons.append(f'motor {MOTORS[i]}: {w:.6g} rad/s ({w / RPM:.0f} rpm) '
                                   f'clamped to {applied[i]:.6g} rad/s '
                                   f'({applied[i] / RPM:.0f} rpm; {why})')
        return CommandReport(mode=mode, requested=values.copy(), applied=applied,
                             pattern=pattern, speed_limit=w_lim, clamped=tuple(clamped),
                             reasons=tuple(reasons))

    # -- control step ----------------------------------------------------------
    def update(self, t, measured_theta=None, measured_omega=None, measured_t=None):
        """
        Advance the controller to time ``t`` [s]; return the voltages of D, E, F [V].

        measured_theta / measured_omega: the motors' angles [rad] (wrapped or
        not) and speeds [rad/s], either may be None; both None means no
        feedback this period (feed-forward only, integrator held).
        measured_t: time of that measurement in its own clock (default ``t``);
        a measurement whose time is not newer than the previous one is not
        added again (it still counts as feedback).  Raises ValueError for a
        non-finite or decreasing ``t`` or bad measurements.
        """
        t = _finite_time('t', t)
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError(f'time went backwards: t = {t!r} s after {self._t_prev!r} s')
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        self._feedback = measured_theta is not None or measured_omega is not None
        if self._feedback:
            self._averager.add(t if measured_t is None else measured_t,
                               measured_theta, measured_omega)
        if self._stamp_pending:
            self._t_command = t
            self._stamp_pending = False
        cfg = self._config
        if self._mode != 'idle' and t - self._t_command > cfg.command_timeout:
            _log.debug('watchdog: no command for %.3f s, motors off', t - self._t_command)
            self.stop()
            self._tripped = True
        if self._mode == 'idle':
            self._output = np.zeros(3)
            self._terms = np.zeros((2, 3))
            return self._output.copy()
        if self._mode == 'voltage':
            desired = self._target.copy()
            error = np.zeros(3)
            terms = self._user_terms.copy()
        else:
            desired, error = self._speed_loop()
            terms = np.zeros((2, 3))
            terms[0] = np.where(self._target != 0.0,
                                cfg.gravity_compensation * self._v_gravity, 0.0)
        cap = cfg.voltage_limit
        step = cfg.ramp_rate * dt
        if self._mode == 'omega':
            # Never more than the steady-state voltage of the pattern's speed limit: a
            # first-order motor driven below it approaches the limit from below, so no
            # PI overshoot (stale feedback, the revolution average's lag) can carry it
            # past omega_tip / omega_hop.
            # A motor the phase lock slows gets the cap of its slower speed, so the lock
            # still acts when the speed loop asks for more than the cap.
            slow = np.abs(self._corrections)
            cap = np.array([min(cap, voltage_for_speed(self._params.motor,
                                                       max(self._report.speed_limit - d, 0.0)))
                            for d in slow])
        limited = np.clip(desired, -cap, cap)
        out = self._output + np.clip(limited - self._output, -step, step)
        # The angle terms get what the voltage leaves of the limit: the peak
        # |V| + hypot(sin_term, cos_term) stays within voltage_limit (as the board
        # clamps it).  Near the limit the gravity compensation is partial.
        room = np.maximum(cfg.voltage_limit - np.abs(out), 0.0)
        terms = terms * _shrink(np.hypot(terms[0], terms[1]), room)
        ramped = self._terms + np.clip(terms - self._terms, -step, step)
        self._terms = ramped * _shrink(np.hypot(ramped[0], ramped[1]), room)
        if self._mode == 'omega' and dt > 0.0:
            push = error * (desired - out)  # > 0: the error drives further into the limit
            hold = (np.abs(desired - out) > 1e-12) & (push > 0.0)
            grow = np.where(hold | (self._target == 0.0), 0.0, self.ki * error * dt)
            self._integral = np.clip(self._integral + grow, -cfg.voltage_limit,
                                     cfg.voltage_limit)
        self._output = out
        return out.copy()

    def phase_errors(self):
        """
        Phase errors [rad] of the motors the phase lock holds together (0 elsewhere).

        Motors commanded to the same nonzero |omega| form the synchronous group
        of a pattern (a translation pair, the three of a rotation).  The
        paper's patterns have their eccentric masses in step: with senses s_i,
        the phases s_i theta_i are equal (theta_D = -theta_F for the D/F
        translation, theta_D = theta_E = theta_F for a rotation), so that the
        lateral forces cancel (Eq. 6, Fig. 16: a 5 deg offset already moves the
        platform sideways and turns it).  Motors that stop land at any angle
        (their Coulomb torque c exceeds the gravity torque m g r), so after a
        stop the phases are arbitrary.  Error of motor i: the circular mean of
        the group's s_j theta_j minus s_i theta_i, wrapped to (-pi, pi].
        """
        errors = np.zeros(3)
        theta = self._averager.latest_angles
        w = self._target
        if theta is None or self._mode != 'omega':
            return errors
        speeds = np.abs(w)
        for level in np.unique(speeds[speeds > 0.0]):
            group = np.flatnonzero(np.abs(speeds - level) <= 1e-9 * level)
            if group.size < 2:
                continue
            phase = np.sign(w[group]) * theta[group]
            mean = math.atan2(float(np.sum(np.sin(phase))), float(np.sum(np.cos(phase))))
            errors[group] = np.remainder(mean - phase + math.pi, TWO_PI) - math.pi
        return errors

    @property
    def omega_sync(self):
        """Speed cap of a group while it synchronises [rad/s] (0.8 min omega_sl)."""
        return self._omega_sync

    @property
    def synchronising(self):
        """True while a phase-locked group is held at the sync speed."""
        return self._mode == 'omega' and self._signature() is not None and \
            self._synced != self._signature()

    def _signature(self):
        """Senses and speed groups of the command; None without a group to lock."""
        if self._config.sync_tolerance == 0.0 or self._config.phase_time_constant == 0.0 \
                or self._averager.latest_angles is None:
            return None
        w = self._target
        speeds = np.abs(w)
        groups = []
        for level in np.unique(speeds[speeds > 0.0]):
            group = np.flatnonzero(np.abs(speeds - level) <= 1e-9 * level)
            if group.size >= 2:
                groups.append(tuple((int(i), int(np.sign(w[i]))) for i in group))
        return tuple(groups) or None

    @property
    def sync_timeouts(self):
        """How many groups gave up synchronising after ``sync_timeout``."""
        return self._sync_timeouts

    def _update_sync(self, errors):
        signature = self._signature()
        if signature is None or self._synced == signature:
            return
        if self._synced is not None:
            self._synced = None   # another pattern: synchronise again
        t = self._t_prev if self._t_prev is not None else 0.0
        if self._sync_start is None or self._sync_start[0] != signature:
            self._sync_start = (signature, t)
        if t - self._sync_start[1] > self._config.sync_timeout:
            _log.warning('phase lock: group %s not in step after %.2f s (errors %s rad); '
                         'running to speed anyway', signature, t - self._sync_start[1],
                         np.round(errors, 3))
            self._sync_timeouts += 1
            self._synced = signature
            self._sync_start = None
            return
        avg = self._averager.average
        running = self._target != 0.0
        at_speed = np.all(~running | (np.isfinite(avg) & (np.abs(avg) >= 0.97 * np.minimum(
            np.abs(self._target), self._omega_sync))))
        # In step and staying so: phases within the tolerance and the group's speeds
        # within 0.5 % of each other (not a phase swinging through zero).
        speeds = np.abs(avg[running])
        steady = bool(np.all(np.isfinite(speeds))) and \
            float(np.ptp(speeds)) <= 0.005 * float(np.max(speeds))
        if at_speed and steady and np.max(np.abs(errors)) <= self._config.sync_tolerance:
            self._synced = signature
            self._sync_start = None

    def _phase_corrections(self):
        """
        Speed corrections [rad/s] of the phase lock: the leaders slow down.

        Each motor ahead of the most lagging one of its group runs
        (e_max - e_i) / phase_time_constant slower (at most phase_authority of
        its speed), so the corrected speeds never exceed the command and
        its limits (omega_tip / omega_hop margins).  Synchronous start: a
        group that is not yet in step (a new pattern, or after a stop: stopped
        motors land at any angle) runs at most at :attr:`omega_sync`, below
        omega_sl, with up to SYNC_AUTHORITY of slow-down, until every phase
        error is within ``sync_tolerance``; then it goes to its speed and stays
        locked.
        """
        cfg = self._config
        corrections = np.zeros(3)
        if cfg.phase_time_constant == 0.0:
            return corrections
        errors = self.phase_errors()
        self._update_sync(errors)
        syncing = self.synchronising
        w_set = np.abs(self._target)
        if syncing:
            w_set = np.minimum(w_set, self._omega_sync)
        locked = errors != 0.0
        if np.any(locked):
            # error > 0: the motor lags the mean; the most lagging motor keeps its speed.
            lag = np.where(locked, errors, -np.inf).max()
            ahead = np.where(locked, lag - errors, 0.0)  # >= 0 rad
            authority = SYNC_AUTHORITY if syncing else cfg.phase_authority
            w_set = w_set - np.minimum(ahead / cfg.phase_time_constant, authority * w_set)
        return np.sign(self._target) * w_set - self._target

    def _speed_loop(self):
        motor = self._params.motor
        avg = self._averager.average
        desired = np.zeros(3)
        error = np.zeros(3)
        corrections = self._phase_corrections() if self._feedback else np.zeros(3)
        self._corrections = corrections
        for i in range(3):
            w = self._target[i]
            if w == 0.0:
                self._integral[i] = 0.0
                continue
            w_set = w + corrections[i]
            ff = voltage_for_speed(motor, w_set)
            if self._feedback and math.isfinite(avg[i]):
                error[i] = w_set - avg[i]
            desired[i] = ff + self.kp * error[i] + self._integral[i]
        return desired, error
