"""
The platform simulator: a stateful Python front end to the event-driven kernel.

``PlatformSimulator`` holds the hybrid state (pose, twist, motion state,
motor angles and speeds) and advances it under either ideal motor speeds (the
input of the paper's Sec. 7.2 examples; optional constant accelerations for
ramps, Eq. 40) or motor voltages (the DC motor model, Eq. 10-11).  It is what
the ROS simulator node drives; ``simulate`` runs a whole experiment.

Units are SI (REP-103): m, rad, s, rad/s, V, N.  Pose is (x, y, psi) of the
CM in the ``odom`` frame; the platform starts at rest.
"""

from dataclasses import dataclass, field
import math
import time

import numpy as np

from . import integrator as K
from .angle_stop import AngleStop, check_stop_spec
from .model import build_parameter_vector, LEG_NAMES, MOTOR_NAMES
from .motor import applied_voltage, motor_torque

__all__ = [
    'LegReport', 'PlatformSimulator', 'SimulationError', 'SimulationResult', 'simulate',
]

#: Angle stop (:meth:`PlatformSimulator.set_angle_stop`): the integration is cut at the
#: predicted crossing of the stop angle, in pieces of at most STOP_CHUNK_S while the stop
#: motor does not approach it, and of at least STOP_MIN_DT_S; within STOP_TOLERANCE_RAD
#: of the angle the stop latches.
STOP_CHUNK_S = 1e-3
STOP_MIN_DT_S = 1e-7
STOP_TOLERANCE_RAD = 1e-6


class SimulationError(RuntimeError):
    """The integration cannot continue (non-finite state or an event cascade)."""


def _vector3(name, values):
    """Validate a length-3 finite vector argument."""
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be 3 numbers (motors D, E, F), got {values!r}') from None
    if arr.shape != (3,):
        raise ValueError(f'{name} must have 3 values (motors D, E, F), got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be finite, got {arr.tolist()}')
    return arr


@dataclass
class LegReport:
    """Contact state of the three legs (A, B, C) at one instant."""

    normal: np.ndarray        # (3,) normal forces [N]
    friction: np.ndarray      # (3, 2) friction on the base, base_link frame [N]
    sliding: np.ndarray       # (3,) bool
    state: str                # motion state, see integrator.MODE_NAMES
    utilisation: float        # gauge phi of the load when stuck (sticks while <= 1), else nan


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate`."""

    t: np.ndarray                 # sample times [s]
    pose: np.ndarray              # (n, 3) x, y, psi
    twist: np.ndarray             # (n, 3) vx, vy, wz (odom frame)
    motor_angle: np.ndarray       # (n, 3)
    motor_speed: np.ndarray       # (n, 3)
    cycles: np.ndarray            # (k, 4) t, x, y, psi at each revolution of the ref motor
    events: list                  # (t, kind, leg or motor index)
    event_counts: dict
    tipped: bool
    tip_kind: str
    final_state: str
    work_applied: float           # J, by the eccentric-mass forces on the base
    work_friction: float          # J, by friction (never positive)
    kinetic_energy: float         # J at the end
    wall_time_s: float
    duration_s: float
    extra: dict = field(default_factory=dict)

    @property
    def real_time_factor(self):
        """Simulated seconds per wall-clock second."""
        return self.duration_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def mean_step(self, fraction=0.5):
        """
        Mean net motion per revolution over the last ``fraction`` of the run.

        Returns (step_m, direction_rad, step_rad): the distance travelled per
        cycle between revolution marks, its direction in odom, and the
        rotation per cycle.
        """
        cyc = self.cycles
        if len(cyc) < 2:
            return 0.0, 0.0, 0.0
        t_start = self.duration_s * (1.0 - fraction)
        sel = cyc[cyc[:, 0] >= t_start]
        if len(sel) < 2:
            sel = cyc[-2:]
        n = len(sel) - 1
        dx, dy, dpsi = (sel[-1, 1:] - sel[0, 1:])
        return math.hypot(dx, dy) / n, math.atan2(dy, dx), dpsi / n


class PlatformSimulator:
    """
    Hybrid-state simulator of the platform (rigid body, exact Coulomb legs, DC motors).

    Parameters
    ----------
    params: vibrobot_ros.params.Params
    steps_per_cycle: RK4 steps per revolution of the fastest motor.
    max_step: largest step [s] (slow or stopped motors).
    event_capacity: size of the event ring buffer between reads.

    """

    def __init__(self, params, steps_per_cycle=24, max_step=1e-3, event_capacity=65536,
                 cycle_capacity=1 << 20):
        if not (steps_per_cycle >= 8 and math.isfinite(steps_per_cycle)):
            raise ValueError(f'steps_per_cycle must be >= 8, got {steps_per_cycle!r}')
        if not (0 < max_step <= 0.01):
            raise ValueError(f'max_step must be in (0, 0.01] s, got {max_step!r}')
        self.params = params
        self._P = build_parameter_vector(params)
        self._steps_per_cycle = float(steps_per_cycle)
        self._max_step = float(max_step)
        self._ev_t = np.zeros(event_capacity)
        self._ev_kind = np.zeros(event_capacity, dtype=np.int64)
        self._ev_leg = np.zeros(event_capacity, dtype=np.int64)
        self._cyc = np.zeros((cycle_capacity, 4))
        self._ws = K.new_workspace()
        self._no_t = np.zeros(0)
        self._no_out = np.zeros((0, K.NY))
        self._no_n = np.zeros(1, dtype=np.int64)
        self.reset()

    def set_params(self, params):
        """Use new (validated) parameters from now on; the state is kept."""
        P = build_parameter_vector(params)
        self.params = params
        self._P = P
        self._update_scale()

    # -- state ---------------------------------------------------------------
    def reset(self, pose=(0.0, 0.0, 0.0), phases=(0.0, 0.0, 0.0)):
        """Put the platform at rest at ``pose`` with motors stopped at ``phases`` [rad]."""
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f'pose must be 3 finite numbers (x, y, psi), got {pose!r}')
        phases = _vector3('phases', phases)
        self._y, self._ist, self._aux = K.new_state()
        self._y[K.X:K.X + 3] = pose
        self._y[K.TH:K.TH + 3] = phases
        self._aux[K.A_SPC] = self._steps_per_cycle
        self._aux[K.A_HMAX] = self._max_step
        self._inp = np.zeros(9)
        self._ev_n = np.zeros(2, dtype=np.int64)
        self._ev_counts = np.zeros(K.N_EVENT_KINDS, dtype=np.int64)
        self._ev_read = 0
        self._cyc_n = np.zeros(1, dtype=np.int64)
        self._angle_stop = AngleStop()
        self._latch_record = None
        self._t_origin = 0.0
        self._update_scale()

    @property
    def t(self):
        """Simulation time [s]."""
        return self._t_origin + float(self._aux[K.A_T])

    @property
    def pose(self):
        """(x, y, psi) of the CM in odom [m, m, rad]."""
        return self._y[K.X:K.X + 3].copy()

    @property
    def twist(self):
        """(vx, vy, wz) in odom [m/s, m/s, rad/s]."""
        return self._y[K.VX:K.VX + 3].copy()

    @property
    def body_twist(self):
        """(vx, vy, wz) in base_link [m/s, m/s, rad/s]."""
        c, s = math.cos(self._y[K.PSI]), math.sin(self._y[K.PSI])
        vx, vy, wz = self._y[K.VX:K.VX + 3]
        return np.array([c * vx + s * vy, -s * vx + c * vy, wz])

    @property
    def motor_angles(self):
        """Eccentric-mass angles theta of D, E, F [rad] (unwrapped)."""
        return self._y[K.TH:K.TH + 3].copy()

    @property
    def motor_speeds(self):
        """Motor speeds omega of D, E, F [rad/s], signed by sense of rotation."""
        return self._y[K.OM:K.OM + 3].copy()

    @property
    def state(self):
        """Motion state name: stuck, sliding, pivot_A/B/C or tipped."""
        return K.MODE_NAMES[int(self._ist[K.I_MODE])]

    @property
    def tipped(self):
        """True once a leg lost contact (tipping or hopping); reset to continue."""
        return int(self._ist[K.I_MODE]) == K.TIPPED

    @property
    def tip_kind(self):
        """'tip', 'hop' or '' (none)."""
        return ('', 'tip', 'hop')[int(self._ist[K.I_TIPKIND])]

    @property
    def input_mode(self):
        """'omega' (ideal speeds) or 'voltage'."""
        return 'voltage' if self._ist[K.I_INPUT] == K.INPUT_VOLTAGE else 'omega'

    @property
    def work_applied(self):
        """Work of the eccentric-mass forces on the base since reset [J]."""
        return float(self._y[K.EAPP])

    @property
    def work_friction(self):
        """Work of friction on the base since reset [J] (never positive)."""
        return float(self._y[K.EFRIC])

    @property
    def kinetic_energy(self):
        """Kinetic energy of the base with the riding masses [J]."""
        p = self.params.platform
        vx, vy, wz = self._y[K.VX:K.VX + 3]
        return 0.5 * p.horizontal_inertia * (vx * vx + vy * vy) + \
            0.5 * p.rotational_inertia * wz * wz

    @property
    def event_counts(self):
        """Events since reset, by kind."""
        return {name: int(n) for name, n in zip(K.EVENT_NAMES, self._ev_counts) if n}

    @property
    def cycles(self):
        """(k, 4) array of (t, x, y, psi) at each revolution of the reference motor."""
        n = min(int(self._cyc_n[0]), len(self._cyc))
        return self._cyc[:n].copy()

    # -- inputs --------------------------------------------------------------
    def set_motor_speeds(self, omega, alpha=(0.0, 0.0, 0.0)):
        """
        Drive the motors as ideal speed sources (Sec. 7.2 examples).

        omega: speeds of D, E, F [rad/s], signed by sense of rotation; applied
        at once.  alpha: constant accelerations [rad/s^2] from now on (Eq. 40).
        """
        omega = _vector3('omega', omega)
        alpha = _vector3('alpha', alpha)
        if self._angle_stop.latched:   # the angle stop holds the motors at 0
            omega = alpha = np.zeros(3)
        self._ist[K.I_INPUT] = K.INPUT_IDEAL
        self._y[K.OM:K.OM + 3] = omega
        self._inp[:3] = alpha
        self._inp[3:] = 0.0
        self._ist[K.I_STUCK:K.I_STUCK + 3] = 0
        self._update_scale()

    def set_voltages(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Drive the motors by voltage through the DC motor model (Eq. 10-11) [V].

        Motor i gets volts[i] + sin_term[i] sin(theta_i) + cos_term[i] cos(theta_i)
        (angle-locked terms, as a motor board applies them from its angle
        sensor; see :func:`~.motor.gravity_compensation_voltage`).
        """
        volts = _vector3('voltages', volts)
        sin_term = _vector3('sin_term', sin_term)
        cos_term = _vector3('cos_term', cos_term)
        if self._angle_stop.latched:   # the angle stop holds the motors at 0 V
            volts = sin_term = cos_term = np.zeros(3)
        if self._ist[K.I_INPUT] != K.INPUT_VOLTAGE:
            self._ist[K.I_INPUT] = K.INPUT_VOLTAGE
            for i in range(3):  # a motor at rest starts stuck; advance() frees it
                self._ist[K.I_STUCK + i] = 1 if self._y[K.OM + i] == 0.0 else 0
        self._inp[:3] = volts
        self._inp[3:6] = sin_term
        self._inp[6:] = cos_term
        self._update_scale()

    @property
    def inputs(self):
        """Current input: accelerations [rad/s^2] (omega mode) or voltages [V] of D, E, F."""
        return self._inp[:3].copy()

    @property
    def angle_terms(self):
        """Angle-locked voltage terms (sin_term, cos_term), each (3,) [V] (zeros in omega mode)."""
        return self._inp[3:6].copy(), self._inp[6:].copy()

    def set_angle_stop(self, sense=0, motor=0, angle=0.0):
        """
        Set the angle stop of the PWM stage (a motor board's angle compare).

        Once motor ``motor`` (0-2 for D-F) has turned in the sense ``sense``
        (+1 counterclockwise, -1 clockwise) to ``angle`` [rad, unwrapped] or
        past it, the motors are held at 0 V (ideal speed sources: at 0 rad/s)
        for as long as the same stop is set; :meth:`advance_to` finds that
        instant within the integration (to ~1e-6 rad), whatever the length
        of the step it is asked for.  ``sense`` 0: no stop.  Another stop, or
        none, releases it; call this before :meth:`set_voltages` /
        :meth:`set_motor_speeds` of the same command, which then apply (see
        :mod:`vibrobot_ros.physics.angle_stop`).  Raises ValueError for an
        invalid stop.
        """
        spec, reason = check_stop_spec(sense, motor, angle)
        if reason:
            raise ValueError(reason)
        was = self._angle_stop.latched
        self._angle_stop.set(spec)
        if not self._angle_stop.latched:
            self._latch_record = None
        if not was and self._angle_stop.update(self._y[K.TH:K.TH + 3]):
            self._hold_stopped()
            self._latch_record = (self.t, self.pose)

    @property
    def angle_stop(self):
        """The angle stop ``(sense, motor, angle)`` set, or None."""
        return self._angle_stop.spec

    @property
    def angle_stop_latched(self):
        """True while the angle stop holds the motors at 0."""
        return self._angle_stop.latched

    @property
    def angle_stop_latch(self):
        """``(t, pose)`` when the angle stop latched, or None (not latched)."""
        return self._latch_record

    def _hold_stopped(self):
        if self.input_mode == 'voltage':
            self.set_voltages((0.0, 0.0, 0.0))
        else:
            self.set_motor_speeds((0.0, 0.0, 0.0))

    def set_reference_motor(self, index):
        """Log the pose at every revolution of motor ``index`` (0-2 for D-F)."""
        if index not in (0, 1, 2):
            raise ValueError(f'reference motor must be 0, 1 or 2 (D, E, F), got {index!r}')
        self._ist[K.I_REF] = index
        self._aux[K.A_CYC_BASE] = self._y[K.TH + index]
        self._aux[K.A_CYC_NEXT] = 2.0 * math.pi
        self._cyc_n[0] = 0

    def _update_scale(self):
        p = self.params.platform
        y = self._y
        w = max(abs(y[K.OM]), abs(y[K.OM + 1]), abs(y[K.OM + 2]), 100.0)
        self._aux[K.A_VSCALE] = p.m * p.r * w / p.horizontal_inertia

    def drive(self, volts, sin_term, cos_term):
        """
        Voltage input from a trusted source (a motor board): 3 finite values each [V].

        As :meth:`set_voltages`, without the argument checks (the hot path of
        :class:`~vibrobot_ros.board.simulated.BoardSimulation`, once per board tick).
        """
        if self._ist[K.I_INPUT] != K.INPUT_VOLTAGE or self._angle_stop.latched:
            self.set_voltages(volts, sin_term, cos_term)
            return
        inp = self._inp
        inp[0:3] = volts
        inp[3:6] = sin_term
        inp[6:9] = cos_term
        self._update_scale()

    # -- integration ---------------------------------------------------------
    def advance_interval(self, origin, duration):
        """
        Integrate from time ``origin`` for ``duration`` [s] in the interval's own time frame.

        The kernel counts time from 0 within the interval, so the arithmetic of
        an interval is the same wherever it lies: from the same state and
        inputs, the same trajectory, bit for bit, whenever it starts (a board
        tick is such an interval).  ``origin`` should be the current time;
        event and revolution times are reported on the common clock.
        """
        ev0, cyc0 = int(self._ev_n[0]), int(self._cyc_n[0])
        self._t_origin = float(origin)
        self._aux[K.A_T] = 0.0
        self._advance_local(float(duration))
        cap = len(self._ev_t)
        for k in range(max(ev0, int(self._ev_n[0]) - cap), int(self._ev_n[0])):
            self._ev_t[k % cap] += self._t_origin
        top = min(int(self._cyc_n[0]), len(self._cyc))
        if top > cyc0:
            self._cyc[cyc0:top, 0] += self._t_origin

    def advance_to(self, t_end):
        """Integrate to time ``t_end`` [s]."""
        if not math.isfinite(t_end):
            raise ValueError(f't_end must be finite, got {t_end!r}')
        self._advance_local(t_end - self._t_origin)

    def _advance_local(self, t_end):
        """Integrate to local time ``t_end`` (time since the origin) [s]."""
        aux = self._aux
        while t_end > aux[K.A_T]:
            stop = self._angle_stop
            t_next = t_end
            if stop.armed:  # integrate to the predicted crossing, then look again
                remaining = stop.remaining(self._y[K.TH:K.TH + 3])
                sense, motor, _ = stop.spec
                w = sense * self._y[K.OM + motor]
                dt = min(remaining / w, STOP_CHUNK_S) if w > 0.0 else STOP_CHUNK_S
                t_next = min(t_end, aux[K.A_T] + max(dt, STOP_MIN_DT_S))
            self._advance_kernel(t_next)
            if stop.armed and (stop.remaining(self._y[K.TH:K.TH + 3]) <= STOP_TOLERANCE_RAD):
                stop.latch()
                self._hold_stopped()
                self._latch_record = (self.t, self.pose)

    def _advance_kernel(self, t_end):
        status = K.advance(self._P, self._y, self._ist, self._aux, self._inp, float(t_end),
                           self._ev_t, self._ev_kind, self._ev_leg, self._ev_n,
                           self._ev_counts, self._cyc, self._cyc_n, self._ws,
                           self._no_t, self._no_out, self._no_n)
        if status == K.STATUS_ZENO:
            raise SimulationError(f'event cascade at t = {self.t:.9g} s (state {self.state})')
        if status == K.STATUS_NONFINITE:
            raise SimulationError(f'non-finite state at t = {self.t:.9g} s')

    def advance_sampled(self, times):
        """Integrate through the increasing sample ``times``; return the (n, 14) states there."""
        times = np.ascontiguousarray(times, dtype=float)
        if times.ndim != 1 or not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
            raise ValueError('sample times must be a finite, non-decreasing 1-D array')
        if self._t_origin:   # back to one absolute clock (see advance_interval)
            self._aux[K.A_T] += self._t_origin
            self._t_origin = 0.0
        out = np.empty((len(times), K.NY))
        status, done = K.advance_sampled(self._P, self._y, self._ist, self._aux, self._inp,
                                         times, out, self._ev_t, self._ev_kind, self._ev_leg,
                                         self._ev_n, self._ev_counts, self._cyc, self._cyc_n,
                                         self._ws)
        if status == K.STATUS_ZENO:
            raise SimulationError(f'event cascade at t = {self.t:.9g} s (state {self.state})')
        if status == K.STATUS_NONFINITE:
            raise SimulationError(f'non-finite state at t = {self.t:.9g} s')
        return out

    def advance(self, duration):
        """Integrate for ``duration`` seconds."""
        if not (duration >= 0 and math.isfinite(duration)):
            raise ValueError(f'duration must be finite and >= 0, got {duration!r}')
        self.advance_to(self.t + duration)

    def pop_events(self):
        """Events since the last call: list of (t, kind name, index)."""
        total = int(self._ev_n[0])
        cap = len(self._ev_t)
        start = max(self._ev_read, total - cap)
        out = []
        for k in range(start, total):
            i = k % cap
            out.append((float(self._ev_t[i]), K.EVENT_NAMES[int(self._ev_kind[i])],
                        int(self._ev_leg[i])))
        self._ev_read = total
        return out

    # -- reports -------------------------------------------------------------
    def leg_forces(self):
        """Return the normal and friction forces of legs A, B, C (:class:`LegReport`)."""
        N = np.zeros(3)
        f = np.zeros(6)
        sliding = np.zeros(3, dtype=np.bool_)
        phi = K.contact_report(self._P, self._y, self._ist, self._inp, self._aux, N, f,
                               sliding)
        return LegReport(normal=N, friction=f.reshape(3, 2), sliding=sliding,
                         state=self.state, utilisation=phi if phi >= 0 else math.nan)

    def motor_torques(self):
        """
        Motor torques of D, E, F [N m].

        Voltage input: the electromagnetic torque k_T i (Eq. 10).  Ideal
        speeds: the torque an ideal speed source must supply by Eq. 11.
        """
        mo, p = self.params.motor, self.params.platform
        th, om = self._y[K.TH:K.TH + 3], self._y[K.OM:K.OM + 3]
        if self.input_mode == 'voltage':
            inp = self._inp
            return np.array([motor_torque(self._P, om[i],
                                          applied_voltage(th[i], inp[i], inp[3 + i], inp[6 + i]))
                             for i in range(3)])
        al = self._inp[:3]
        return (mo.J * al + p.m * p.g * p.r * np.sin(th) + mo.c * np.sign(om) + mo.b * om)


_WARM = []


def warm_up():
    """Load the compiled kernels (numba cache) once, so timings exclude it."""
    if _WARM:
        return
    from ..params import load_params
    sim = PlatformSimulator(load_params())
    sim.set_motor_speeds((-1100.0, 0.0, 1100.0))
    sim.advance_sampled(np.array([2e-3, 4e-3]))
    sim.leg_forces()
    sim.set_voltages((1.0, 0.0, -1.0))
    sim.advance(1e-3)
    _WARM.append(True)


def simulate(params, duration, omega=None, voltage=None, phase=None, alpha=None,
             sample_dt=None, steps_per_cycle=24, reference_motor=None):
    """
    Run the platform from rest for ``duration`` seconds and return a :class:`SimulationResult`.

    Give either ``omega`` (ideal speeds of D, E, F in rad/s, signed) or
    ``voltage`` (V).  ``phase`` sets the initial mass angles [rad]; ``alpha``
    constant accelerations with ideal speeds.  Samples every ``sample_dt``
    (default: 64 per revolution of the fastest motor, at least 1 ms).
    """
    if (omega is None) == (voltage is None):
        raise ValueError('give exactly one of omega (ideal motor speeds) or voltage')
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f'duration must be a positive number of seconds, got {duration!r}')
    sim = PlatformSimulator(params, steps_per_cycle=steps_per_cycle)
    sim.reset(phases=phase if phase is not None else (0.0, 0.0, 0.0))
    if omega is not None:
        omega = _vector3('omega', omega)
        sim.set_motor_speeds(omega, alpha if alpha is not None else (0.0, 0.0, 0.0))
        wmax = float(np.max(np.abs(omega)))
        ref = int(np.argmax(np.abs(omega)))
    else:
        from .motor import steady_state_speed
        voltage = _vector3('voltage', voltage)
        sim.set_voltages(voltage)
        speeds = [abs(steady_state_speed(params.motor, v)) for v in voltage]
        wmax = max(speeds)
        ref = int(np.argmax(speeds))
    sim.set_reference_motor(reference_motor if reference_motor is not None else ref)
    if sample_dt is None:
        sample_dt = min(1e-3, 2 * math.pi / (64 * wmax)) if wmax > 0 else 1e-3
    n = int(math.floor(duration / sample_dt + 1e-9)) + 1
    times = np.minimum(np.arange(n) * sample_dt, duration)
    if times[-1] < duration:
        times = np.append(times, duration)
    warm_up()
    wall0 = time.perf_counter()
    states = sim.advance_sampled(times)
    wall = time.perf_counter() - wall0
    pose = states[:, K.X:K.X + 3]
    twist = states[:, K.VX:K.VX + 3]
    ang = states[:, K.TH:K.TH + 3]
    spd = states[:, K.OM:K.OM + 3]
    return SimulationResult(
        t=times, pose=pose, twist=twist, motor_angle=ang, motor_speed=spd, cycles=sim.cycles,
        events=sim.pop_events(), event_counts=sim.event_counts, tipped=sim.tipped,
        tip_kind=sim.tip_kind, final_state=sim.state, work_applied=sim.work_applied,
        work_friction=sim.work_friction, kinetic_energy=sim.kinetic_energy,
        wall_time_s=wall, duration_s=float(duration))


# names for reports
LEGS = LEG_NAMES
MOTORS = MOTOR_NAMES
