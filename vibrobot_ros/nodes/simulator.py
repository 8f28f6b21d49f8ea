"""
Simulator node: the platform physics (``PlatformSimulator``) behind ROS 2 topics.

``ros2 run vibrobot_ros simulator`` (console script ``vibrobot-simulator``)::

    vibrobot-simulator --ros-args --params-file config/platform.yaml -p motor_input:=omega

Topics (all reliable, keep last 10, volatile; stamps are simulation time):

- subscribes ``/motors/voltage_command`` (vibrobot_interfaces/MotorCommand),
  mode VOLTAGE (the driver's output) or OMEGA (ideal speeds) as the
  ``motor_input`` parameter says; other commands (wrong mode, NaN/inf, not
  3 values, |V| > 10 V_nominal or |omega| > 1e4 rad/s, subnormal values,
  nonzero angle terms in OMEGA mode) are rejected with a throttled warning
  naming the field.  A VOLTAGE command's angle-locked terms ``sin_term`` /
  ``cos_term`` are applied as a motor board applies them: motor i gets
  value[i] + sin_term[i] sin(theta_i) + cos_term[i] cos(theta_i), continuously
  within the integration (the driver's gravity compensation).  Its angle
  stop (``stop_sense``, ``stop_motor``, ``stop_angle``) is applied as a board
  applies it: the core finds the instant the stop motor reaches the angle
  within its integration (however long the tick) and holds every motor at
  0 V (0 rad/s) from then on, for as long as the commands carry that stop
  (:mod:`vibrobot_ros.control.angle_stop`).  A command applies at the next
  tick.  (A ``float64[3]`` has no length on the wire: from a publisher
  without field checks, a short array arrives with whatever memory followed
  it, usually a subnormal number, hence that check.)
- publishes ``/odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, twist in
  base_link), ``/joint_states`` (``motor_d/e/f``: angle [rad], speed [rad/s],
  torque [N m]) and, with ``publish_clock``, ``/clock`` every tick
  (``publish_rate_hz``, default 1 kHz); ``/tf`` (odom -> base_link) at
  ``tf_rate_hz`` and ``/leg_forces`` (vibrobot_interfaces/LegForces, with the
  operating mode of :class:`~vibrobot_ros.analysis.run_mode.RunModeMonitor`)
  at ``leg_forces_rate_hz`` (both 100 Hz by default: with a subscriber each
  1 kHz topic costs 30-40 us per tick, /odom about 120 us, the core about
  130 us); ``/diagnostics`` (key ``real_time_factor``) at 1 Hz wall time.
- services ``~/reset`` (vibrobot_interfaces/Reset: rest at a pose, motors
  stopped) and ``~/pause`` (std_srvs/SetBool: true pauses, false resumes).

Design.  A dedicated thread runs the loop; the executor thread (``spin``)
only handles commands, services and parameters, which hand their work to the
loop under a lock.  Each tick advances the core to the next multiple of
1/``publish_rate_hz`` of simulation time and publishes.  With
``real_time_factor`` > 0 the tick at simulation time t is due at wall time
t / real_time_factor after the anchor; the loop sleeps until it is due.
Catch-up policy when behind: the loop integrates straight to the newest due
tick and publishes that state only (the ticks in between are integrated but
not published, so no stale backlog goes out faster than wall time); when
more than 0.1 s of wall time behind, the backlog is dropped (the anchor
moves; simulation time then lags wall time, and the achieved real-time
factor reported at 1 Hz drops below the target).  ``real_time_factor`` 0
runs as fast as possible, one published tick after another.

Watchdog: with no valid command for ``command_timeout_s`` of simulation time
the motors are set to 0 V / 0 rad/s (logged once).  On tipping or hopping
the core stops integrating the platform (the motors keep spinning) until
``~/reset``; LegForces then reports STATE_TIPPED and mode 'tipping'.
"""

from dataclasses import dataclass
import math
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped, Vector3
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import LegForces, MotorCommand
from vibrobot_interfaces.srv import Reset

from .common import (
    check_platform_update, command_limit_reason, declare_platform_parameters,
    decode_motor_command, DEFAULT_QOS,
    double_descriptor, MOTOR_NAMES, stamp_from_seconds, validate_angle_stop,
    validate_angle_terms,
    validate_motor_command,
)
from ..analysis.run_mode import RunModeMonitor
from ..physics import simulation
from ..physics.simulation import PlatformSimulator, SimulationError

__all__ = ['MOTOR_INPUTS', 'SimulatorNode', 'main']

#: Values of the ``motor_input`` parameter and the MotorCommand mode each expects.
MOTOR_INPUTS = {'voltage': MotorCommand.VOLTAGE, 'omega': MotorCommand.OMEGA}

#: LegForces.state for each motion state of the core.
STATE_CODES = {
    'stuck': LegForces.STATE_STUCK, 'sliding': LegForces.STATE_SLIDING,
    'pivot_A': LegForces.STATE_PIVOT_A, 'pivot_B': LegForces.STATE_PIVOT_B,
    'pivot_C': LegForces.STATE_PIVOT_C, 'tipped': LegForces.STATE_TIPPED,
}

#: Commands beyond these are rejected (they would need absurd integration effort):
#: |V| <= MAX_VOLTAGE_FACTOR * V_nominal, |omega| <= MAX_OMEGA_RAD_S.
MAX_VOLTAGE_FACTOR = 10.0
MAX_OMEGA_RAD_S = 1.0e4

MAX_LAG_S = 0.1          # wall-time backlog beyond which the loop drops it
REPORT_PERIOD_S = 1.0    # real-time factor log line and /diagnostics, wall time
REARM_REVOLUTIONS = 1024  # re-arm the core's revolution log after this many marks
REF_HYSTERESIS = 1.05    # another motor becomes the reference when 5 % faster
STOPPED_RAD_S = 1e-3     # below this every motor counts as stopped (mode monitor)
# Events of the core that mean some leg slipped.
_SLIP_EVENTS = frozenset(('slip', 'stick', 'reverse', 'pivot', 'pivot_slip', 'leg_slip'))


@dataclass(frozen=True)
class _Settings:
    """Node parameters other than the platform's (a snapshot the loop reads)."""

    publish_rate_hz: float
    tf_rate_hz: float
    leg_forces_rate_hz: float
    real_time_factor: float
    motor_input: str
    command_timeout_s: float


_SETTING_NAMES = ('publish_rate_hz', 'tf_rate_hz', 'leg_forces_rate_hz', 'real_time_factor',
                  'motor_input', 'command_timeout_s')


class SimulatorNode(Node):
    """ROS 2 adapter of :class:`~vibrobot_ros.physics.simulation.PlatformSimulator`."""

    def __init__(self, node_name='simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._declare_node_parameters()
        self._settings = self._read_settings()
        pose = self._read_initial_pose()
        steps = self.get_parameter('steps_per_cycle').value
        self._publish_clock = bool(self.get_parameter('publish_clock').value)

        simulation.warm_up()  # numba kernels loaded before the first (timed) tick
        self._sim = PlatformSimulator(self._params, steps_per_cycle=steps,
                                      cycle_capacity=4 * REARM_REVOLUTIONS)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._monitor = RunModeMonitor()
        self._t_offset = 0.0          # published time = offset + core time (monotonic)
        self._reset_state(pose)
        self._paused = False
        self._pending = None          # (mode, values, (sin, cos)) of the newest valid command
        self._rejected = 0
        self._ticks = 0
        self._rebase = True           # the loop re-anchors its tick grid and wall clock

        self._odom_pub = self.create_publisher(Odometry, '/odom', DEFAULT_QOS)
        self._joint_pub = self.create_publisher(JointState, '/joint_states', DEFAULT_QOS)
        self._legs_pub = self.create_publisher(LegForces, '/leg_forces', DEFAULT_QOS)
        self._tf_pub = self.create_publisher(TFMessage, '/tf', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._clock_pub = (self.create_publisher(Clock, '/clock', DEFAULT_QOS)
                           if self._publish_clock else None)
        # raw: bytes that do not decode are rejected here instead of stopping the node
        self._command_sub = self.create_subscription(
            MotorCommand, '/motors/voltage_command', self._voltage_command_bytes,
            DEFAULT_QOS, raw=True)
        self._reset_srv = self.create_service(Reset, '~/reset', self.reset_callback)
        self._pause_srv = self.create_service(SetBool, '~/pause', self.pause_callback)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._init_messages()

        self.get_logger().info(
            f'simulating at {self._settings.publish_rate_hz:g} Hz, real-time factor '
            f'{self._settings.real_time_factor:g}, motor_input '
            f'{self._settings.motor_input!r}, start pose {pose.tolist()}')
        self._thread = threading.Thread(target=self._run, name='simulator-loop', daemon=True)
        self._thread.start()

    # -- parameters --------------------------------------------------------------
    def _declare_node_parameters(self):
        self.declare_parameter('publish_rate_hz', 1000.0, double_descriptor(
            'simulation tick rate [Hz, simulation time]: the core advances 1/rate per tick '
            'and /odom, /joint_states (and /clock) are published every tick', 1.0, 10000.0))
        self.declare_parameter('tf_rate_hz', 100.0, double_descriptor(
            'rate of /tf (odom -> base_link) [Hz, simulation time], at most publish_rate_hz; '
            'below it by default to save CPU (each topic at 1 kHz costs 30-40 us per tick '
            'with a subscriber); 0 = off', 0.0, 10000.0))
        self.declare_parameter('leg_forces_rate_hz', 100.0, double_descriptor(
            'rate of /leg_forces [Hz, simulation time], at most publish_rate_hz; below it by '
            'default to save CPU (see tf_rate_hz); 0 = off', 0.0, 10000.0))
        self.declare_parameter('real_time_factor', 1.0, double_descriptor(
            'simulation seconds per wall-clock second [-]: 1 = wall-clock pacing, '
            '0 = as fast as possible', 0.0, 1000.0))
        self.declare_parameter('motor_input', 'voltage', ParameterDescriptor(
            description='what /motors/voltage_command carries: voltage (MotorCommand '
                        'VOLTAGE, DC motor model) or omega (OMEGA, ideal speed sources); '
                        'a change stops the motors',
            type=ParameterType.PARAMETER_STRING,
            additional_constraints='one of: ' + ', '.join(MOTOR_INPUTS)))
        self.declare_parameter('command_timeout_s', 0.5, double_descriptor(
            'watchdog [s, simulation time]: with no valid command for this long all '
            'motors go to 0 V / 0 rad/s; 0 = off', 0.0, 1e9))
        self.declare_parameter('initial_pose', [0.0, 0.0, 0.0], ParameterDescriptor(
            description='start pose [x m, y m, psi rad] in odom (read at start-up)',
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=True,
            additional_constraints='3 finite numbers'))
        self.declare_parameter('publish_clock', False, ParameterDescriptor(
            description='publish simulation time on /clock every tick (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))
        self.declare_parameter('steps_per_cycle', 24, ParameterDescriptor(
            description='integrator steps per revolution of the fastest motor [-] '
                        '(read at start-up)',
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=8, to_value=1000, step=1)]))

    def _read_settings(self, overrides=None):
        values = {name: self.get_parameter(name).value for name in _SETTING_NAMES}
        values.update(overrides or {})
        if values['motor_input'] not in MOTOR_INPUTS:
            raise ValueError(f"parameter 'motor_input' = {values['motor_input']!r} is not "
                             f'one of {", ".join(MOTOR_INPUTS)}')
        return _Settings(**values)

    def _read_initial_pose(self):
        pose = list(self.get_parameter('initial_pose').value)
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f"parameter 'initial_pose' must be 3 finite numbers "
                             f'[x, y, psi], got {pose!r}')
        return np.array(pose, dtype=float)

    def _on_set_parameters(self, parameters):
        """Refuse invalid values with a reason (descriptor ranges are checked before)."""
        ok, reason, _ = check_platform_update(self._params, parameters)
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        for p in parameters:
            if p.name == 'motor_input' and p.value not in MOTOR_INPUTS:
                return SetParametersResult(
                    successful=False,
                    reason=f"parameter 'motor_input' = {p.value!r} is not one of "
                           f'{", ".join(MOTOR_INPUTS)}')
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(
                    successful=False, reason=f'parameter {p.name!r} must be finite')
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, parameters):
        """Apply accepted values: physical ones via set_params, keeping the state."""
        names = {p.name for p in parameters}
        ok, reason, params = check_platform_update(self._params, parameters)
        with self._lock:
            if ok and params is not self._params:
                self._sim.set_params(params)
                self._params = params
                self.get_logger().info('platform parameters updated: ' + ', '.join(
                    f'{p.name}={p.value!r}' for p in parameters if p.name in params.as_dict()))
            if names & set(_SETTING_NAMES):
                old = self._settings
                self._settings = self._read_settings(
                    {p.name: p.value for p in parameters if p.name in _SETTING_NAMES})
                if self._settings.motor_input != old.motor_input:
                    self._pending = None
                    self._stop_motors()
                    self.get_logger().info(
                        f'motor_input is now {self._settings.motor_input!r}: motors stopped')
                self._rebase = True

    # -- callbacks (executor thread) -------------------------------------------
    def _voltage_command_bytes(self, data):
        msg, reason = decode_motor_command(data)
        if msg is None:
            with self._lock:
                self._rejected += 1
            self.get_logger().warning(
                f'rejected MotorCommand on /motors/voltage_command: {reason}',
                throttle_duration_sec=1.0)
            return
        self.voltage_command_callback(msg)

    def voltage_command_callback(self, msg):
        """Validate a MotorCommand and hand it to the loop (applies at the next tick)."""
        expected = MOTOR_INPUTS[self._settings.motor_input]
        ok, reason, values = validate_motor_command(msg, expected_mode=expected)
        terms = stop = None
        if ok:
            ok, reason, sin_term, cos_term = validate_angle_terms(msg)
            terms = (sin_term, cos_term)
        if ok:
            ok, reason, stop = validate_angle_stop(msg)
        if ok:
            voltage = expected == MotorCommand.VOLTAGE
            reason = command_limit_reason(
                values, *terms,
                MAX_VOLTAGE_FACTOR * self._params.motor.V_nominal if voltage else MAX_OMEGA_RAD_S,
                'V' if voltage else 'rad/s')
            ok = not reason
        if not ok:
            with self._lock:
                self._rejected += 1
            self.get_logger().warning(
                f'rejected MotorCommand on /motors/voltage_command '
                f'(motor_input {self._settings.motor_input!r}): {reason}',
                throttle_duration_sec=1.0)
            return
        with self._lock:
            self._pending = (expected, values, terms, stop)

    def reset_callback(self, request, response):
        """Put the platform at rest at (x, y, psi) with the motors stopped."""
        pose = np.array([request.x, request.y, request.psi], dtype=float)
        if not np.all(np.isfinite(pose)):
            response.success = False
            response.message = f'pose must be finite, got {pose.tolist()}'
            return response
        with self._lock:
            self._t_offset += self._sim.t
            self._reset_state(pose)
            self._pending = None
            self._rebase = True
            t = self._t_offset
        self.get_logger().info(f'reset to pose {pose.tolist()} at t = {t:.6f} s')
        response.success = True
        response.message = f'reset to x={pose[0]:g} m, y={pose[1]:g} m, psi={pose[2]:g} rad'
        return response

    def pause_callback(self, request, response):
        """Pause (data=true: simulation time stops) or resume (false) the simulation."""
        with self._lock:
            changed = self._paused != bool(request.data)
            self._paused = bool(request.data)
            self._rebase = True
        word = 'paused' if request.data else 'running'
        if changed:
            self.get_logger().info(f'simulation {word}')
        response.success = True
        response.message = word if changed else f'already {word}'
        return response

    # -- state (call with the lock held) ------------------------------------------
    def _reset_state(self, pose):
        self._sim.reset(pose=pose)
        self._stop_motors()
        self._ref = 0
        self._sim.set_reference_motor(0)
        self._n_cycles = 0
        self._monitor.reset()
        self._tip_logged = False
        self._failed = ''
        self._last_command_t = None   # core time of the last applied command
        self._watchdog_fired = False
        self._next_tf = 0.0
        self._next_legs = 0.0
        self._publish_once = True

    def _stop_motors(self):
        if self._settings.motor_input == 'voltage':
            self._sim.set_voltages((0.0, 0.0, 0.0))
        else:
            self._sim.set_motor_speeds((0.0, 0.0, 0.0))

    def _apply_inputs(self):
        """Apply the newest command, or stop the motors when the watchdog expires."""
        sim, s = self._sim, self._settings
        if self._pending is not None:
            mode, values, terms, stop = self._pending
            self._pending = None
            sim.set_angle_stop(*(stop or (0,)))   # before the values, which it may hold at 0
            if mode == MotorCommand.VOLTAGE:
                sim.set_voltages(values, *terms)
            else:
                sim.set_motor_speeds(values)
            self._last_command_t = sim.t
            if self._watchdog_fired:
                self.get_logger().info('commands resumed')
                self._watchdog_fired = False
        elif (self._last_command_t is not None and s.command_timeout_s > 0
              and sim.t - self._last_command_t >= s.command_timeout_s):
            sim.set_angle_stop(0)
            self._stop_motors()
            self._last_command_t = None
            self._watchdog_fired = True
            self.get_logger().warning(
                f'no valid command for {s.command_timeout_s:g} s (simulation time): '
                'all motors stopped')

    def _update_mode(self, events):
        """Feed the operating-mode monitor with this tick's revolutions, events, state."""
        sim, mon = self._sim, self._monitor
        speeds = np.abs(sim.motor_speeds)
        tipped = sim.tipped
        fastest = int(np.argmax(speeds))
        if speeds[fastest] > REF_HYSTERESIS * speeds[self._ref] + STOPPED_RAD_S:
            self._ref = fastest
            self._rearm()
        elif self._n_cycles >= REARM_REVOLUTIONS:
            self._rearm()
        cycles = sim.cycles
        slip_times = [t for t, kind, _ in events if kind in _SLIP_EVENTS]
        for row in cycles[self._n_cycles:]:
            slipped = any(t <= row[0] for t in slip_times)
            slip_times = [t for t in slip_times if t > row[0]]
            mon.revolution(row[1:4], slipped=slipped, tipped=tipped)
        self._n_cycles = len(cycles)
        slipping = sim.state != 'stuck' or bool(slip_times)
        if float(np.max(speeds)) < STOPPED_RAD_S:
            mon.stopped(slipping=sim.state != 'stuck', tipped=tipped)
        else:
            mon.sample(sim.pose, slipping=slipping, tipped=tipped)

    def _rearm(self):
        self._sim.set_reference_motor(self._ref)
        self._n_cycles = 0
        self._monitor.restart()

    def _step(self, t_target, want_tf, want_legs):
        """Advance to core time ``t_target`` and return a snapshot to publish (lock held)."""
        sim = self._sim
        self._apply_inputs()
        if not self._failed:
            try:
                sim.advance_to(t_target)
            except SimulationError as exc:
                self._failed = str(exc)
                self.get_logger().error(f'simulation failed: {exc}; call ~/reset to continue')
        events = sim.pop_events()
        self._update_mode(events)
        if sim.tipped and not self._tip_logged:
            self._tip_logged = True
            legs = [f'{kind} leg {"ABC"[i]} at t = {self._t_offset + t:.6f} s'
                    for t, kind, i in events if kind in ('tip', 'hop') and 0 <= i < 3]
            self.get_logger().warning(
                f'platform {"hopped" if sim.tip_kind == "hop" else "tipped"} '
                f'({", ".join(legs) or sim.tip_kind}); the platform is no longer '
                'integrated until ~/reset (motors keep spinning)')
        t = self._t_offset + sim.t
        snap = {
            't': t, 'pose': sim.pose, 'twist': sim.body_twist, 'angles': sim.motor_angles,
            'speeds': sim.motor_speeds, 'torques': sim.motor_torques(), 'tf': want_tf,
            'legs': sim.leg_forces() if want_legs else None, 'mode': self._monitor.mode,
        }
        return snap

    # -- the loop (its own thread) ----------------------------------------------------
    def _run(self):
        wall_base = t_base = 0.0
        k_done = 0
        report_wall = time.perf_counter()
        report_sim = None
        report_ticks = 0
        rtf_achieved = math.nan
        while not self._stop.is_set():
            now = time.perf_counter()
            with self._lock:
                s = self._settings
                paused, rebase = self._paused, self._rebase
                self._rebase = False
                sim_now = self._sim.t
                publish_once = self._publish_once
                self._publish_once = False
                t_total = self._t_offset + sim_now
            dt = 1.0 / s.publish_rate_hz
            if rebase:
                wall_base, t_base, k_done = now, sim_now, 0
                report_wall, report_sim, report_ticks = now, t_total, 0
            if now - report_wall >= REPORT_PERIOD_S:
                if report_sim is not None and not paused:
                    rtf_achieved = (t_total - report_sim) / (now - report_wall)
                self._report(rtf_achieved, paused, report_ticks / (now - report_wall), s)
                report_wall, report_sim, report_ticks = now, t_total, 0
            if paused or self._failed:
                if publish_once:
                    self._tick(None, s)
                self._stop.wait(0.01)
                continue
            if s.real_time_factor > 0:
                k_due = int(math.floor((now - wall_base) * s.real_time_factor / dt + 1e-9))
                if k_due <= k_done:
                    wake = wall_base + (k_done + 1) * dt / s.real_time_factor
                    self._stop.wait(max(wake - time.perf_counter(), 0.0))
                    continue
                late = now - (wall_base + (k_done + 1) * dt / s.real_time_factor)
                if late > MAX_LAG_S:  # drop the backlog: move the anchor
                    wall_base = now - (k_done + 1) * dt / s.real_time_factor
                    k_due = k_done + 1
            else:
                k_due = k_done + 1
            if not self._tick(t_base + k_due * dt, s):
                break
            k_done = k_due
            report_ticks += 1
            if s.real_time_factor == 0:
                time.sleep(0)  # let the executor thread take the GIL

    def _tick(self, t_target, s):
        """Advance (unless ``t_target`` is None) and publish; return False to stop."""
        with self._lock:
            if t_target is not None and (self._paused or self._rebase):
                return True  # paused, reset or re-configured since the loop looked
            sim_t = self._t_offset + (self._sim.t if t_target is None else t_target)
            want_tf = s.tf_rate_hz > 0 and sim_t >= self._next_tf - 1e-12
            want_legs = s.leg_forces_rate_hz > 0 and sim_t >= self._next_legs - 1e-12
            if want_tf:
                self._next_tf = (math.floor(sim_t * s.tf_rate_hz + 1e-6) + 1) / s.tf_rate_hz
            if want_legs:
                self._next_legs = ((math.floor(sim_t * s.leg_forces_rate_hz + 1e-6) + 1)
                                   / s.leg_forces_rate_hz)
            try:
                snap = self._step(self._sim.t if t_target is None else t_target,
                                  want_tf, want_legs)
            except Exception as exc:  # noqa: BLE001 -- keep the node up, report it
                self._failed = f'internal error: {exc!r}'
                self.get_logger().error(
                    f'simulation step failed: {traceback.format_exc()}; call ~/reset')
                return True
            self._ticks += 1
        try:
            self._publish(snap)
        except Exception as exc:  # noqa: BLE001 -- context shut down under us
            if self._stop.is_set() or not self.context.ok():
                return False
            self.get_logger().error(f'publishing failed: {exc!r}')
        return True

    # -- messages ----------------------------------------------------------------------
    def _init_messages(self):
        self._odom = Odometry()
        self._odom.header.frame_id = 'odom'
        self._odom.child_frame_id = 'base_link'
        self._joints = JointState()
        self._joints.name = list(MOTOR_NAMES)
        self._tf = TransformStamped()
        self._tf.header.frame_id = 'odom'
        self._tf.child_frame_id = 'base_link'
        self._tf_msg = TFMessage(transforms=[self._tf])
        self._legs = LegForces()
        self._legs.header.frame_id = 'base_link'
        self._legs.friction = [Vector3(), Vector3(), Vector3()]
        self._clock_msg = Clock()

    def _publish(self, snap):
        stamp = stamp_from_seconds(snap['t'])
        x, y, psi = (float(v) for v in snap['pose'])
        qz, qw = math.sin(0.5 * psi), math.cos(0.5 * psi)
        odom = self._odom
        odom.header.stamp = stamp
        pos, ori = odom.pose.pose.position, odom.pose.pose.orientation
        pos.x, pos.y, ori.z, ori.w = x, y, qz, qw
        vx, vy, wz = (float(v) for v in snap['twist'])
        odom.twist.twist.linear.x, odom.twist.twist.linear.y = vx, vy
        odom.twist.twist.angular.z = wz
        self._odom_pub.publish(odom)
        joints = self._joints
        joints.header.stamp = stamp
        joints.position = snap['angles'].tolist()
        joints.velocity = snap['speeds'].tolist()
        joints.effort = snap['torques'].tolist()
        self._joint_pub.publish(joints)
        if self._clock_pub is not None:
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        if snap['tf']:
            tf = self._tf
            tf.header.stamp = stamp
            tr, rot = tf.transform.translation, tf.transform.rotation
            tr.x, tr.y, rot.z, rot.w = x, y, qz, qw
            self._tf_pub.publish(self._tf_msg)
        report = snap['legs']
        if report is not None:
            legs = self._legs
            legs.header.stamp = stamp
            legs.normal = report.normal.tolist()
            for vec, (fx, fy) in zip(legs.friction, report.friction.tolist()):
                vec.x, vec.y = fx, fy
            legs.sliding = [bool(v) for v in report.sliding]
            legs.state = STATE_CODES[report.state]
            legs.mode = snap['mode']
            self._legs_pub.publish(legs)

    def _report(self, rtf, paused, tick_rate, s):
        """Log the achieved real-time factor and publish /diagnostics (1 Hz wall)."""
        with self._lock:
            t = self._t_offset + self._sim.t
            state, mode, failed = self._sim.state, self._monitor.mode, self._failed
            rejected = self._rejected
        target = s.real_time_factor
        if failed:
            level, text = DiagnosticStatus.ERROR, f'simulation failed: {failed}'
        elif paused:
            level, text = DiagnosticStatus.OK, 'paused'
        elif target > 0 and not rtf >= 0.9 * target:
            level, text = DiagnosticStatus.WARN, 'slower than the target real-time factor'
        else:
            level, text = DiagnosticStatus.OK, 'running'
        rtf_text = 'nan' if math.isnan(rtf) else f'{rtf:.4f}'
        if not paused:
            self.get_logger().info(
                f'sim time {t:.3f} s, real-time factor {rtf_text} (target '
                f'{"max" if target == 0 else f"{target:g}"}), published '
                f'{tick_rate:.0f} ticks/s, state {state}, mode {mode}')
        status = DiagnosticStatus(
            level=level, name=f'{self.get_name()}: simulation', message=text,
            hardware_id='vibrobot_simulator',
            values=[KeyValue(key='real_time_factor', value=rtf_text if not paused else '0'),
                    KeyValue(key='target_real_time_factor', value=f'{target:g}'),
                    KeyValue(key='sim_time_s', value=f'{t:.6f}'),
                    KeyValue(key='published_ticks_per_s', value=f'{tick_rate:.1f}'),
                    KeyValue(key='state', value=state),
                    KeyValue(key='mode', value=mode),
                    KeyValue(key='paused', value=str(paused).lower()),
                    KeyValue(key='rejected_commands', value=str(rejected))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp_from_seconds(t)
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: BLE001 -- context shut down under us
            pass

    # -- life cycle -------------------------------------------------------------------
    def destroy_node(self):
        """Stop and join the simulation thread, then destroy the node."""
        self._stop.set()
        thread = getattr(self, '_thread', None)
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        return super().destroy_node()

    @property
    def sim_time(self):
        """Published simulation time [s] (monotonic across resets)."""
        with self._lock:
            return self._t_offset + self._sim.t

    @property
    def settings(self):
        """Return the current non-platform settings: a frozen snapshot."""
        return self._settings


def main(args=None):
    """Run the simulator node until SIGINT/SIGTERM; return the exit status."""
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        node = SimulatorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:  # invalid parameters at start-up
        print(f'simulator: invalid parameters: {exc}', file=sys.stderr, flush=True)
        status = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    raise SystemExit(main())
