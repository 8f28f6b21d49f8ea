"""
Planner node: paths and step requests to motor speed commands, timed by motor cycles.

``ros2 run vibrobot_ros planner`` (console script ``vibrobot-planner``)::

    vibrobot-planner --ros-args --params-file config/platform.yaml -p speed_margin:=0.03

A thin adapter over :func:`vibrobot_ros.planning.plan_path` (segments to step
blocks, with the paper's Newton-Raphson inverse omega = f^-1(step), Sec. 8)
and :class:`vibrobot_ros.control.step_executor.StepExecutor` (runs the blocks
against the measured motor angles).

Interfaces (reliable, keep last 10, volatile, unless said otherwise):

- action server ``/follow_path`` (vibrobot_interfaces/action/FollowPath):
  goal = segments (body frame of the pose where each segment starts) and an
  optional ``max_step``; feedback = segment index, cycles done / total and
  the current pose from ``/odom``; result = success, final pose, error to
  the target (the pose the segments ask for, from the pose at goal start)
  and the re-planning notes.  One goal at a time: a new goal (or a
  ``/cmd_step``) preempts the running one, which is aborted with a message
  saying so.  Cancel commands zero speed at the next control tick (one
  control period) and the goal ends cancelled once the motors stopped.  A
  goal that cannot be planned (NaN, negative distance, unknown kind) is
  accepted and aborted with the reason in ``message``, so the client sees it.
- subscribes ``/cmd_step`` (vibrobot_interfaces/StepCommand): ``cycles``
  motor cycles of the per-cycle step ``step`` (body frame); the primitive
  whose direction matches is used, otherwise the request is refused with a
  warning giving the reason.  ``cycles`` = 0 stops.
- subscribes ``/joint_states`` (sensor-data QoS) for the motor angles and
  speeds that time the steps, and ``/odom`` for feedback, results and the
  pose corrections: stepping is open loop, as in Sec. 8, but with
  ``pose_corrections`` > 0 (opt-in; default 0) a /follow_path goal runs one segment
  at a time, and after each the planner measures the pose and, while the
  segment's error exceeds half the goal tolerance and CORRECTION_MIN_STEPS
  steps (from the pose where the segment started), steps the
  remainder (back or forth, in CORRECTION_CYCLES cycles of 0.7 to 1 times
  the segment's step size; at most ``pose_corrections`` passes;
  :func:`vibrobot_ros.planning.correction_segment`).  Without a
  fresh /odom (a platform with no pose sensor) it stays open loop and says
  so in the result.  /cmd_step requests are never corrected.
- publishes ``/motor_command`` (vibrobot_interfaces/MotorCommand, mode
  OMEGA) for the driver at ``control_rate_hz`` while a job runs, zero speeds
  until the motors stopped after it, then nothing (so the driver's watchdog
  takes over).  With ``angle_stops`` (default) a block that ends in a stop
  carries its angle stop (``stop_*``; StepExecutor.stop_spec: at the block's
  best stop phase, ``analysis.motor_ripple.best_stop_phase``, predicted with
  the block's spin-up profile, ``control.spin_up``), published at once when
  it moves, so that the motors end the block themselves and a late zero
  command adds no steps.

Parameters: every platform key of config/platform.yaml (the planner solves
the same model as the simulator), ``speed_margin`` (omega_max below
omega_tip / omega_hop, as the driver's), ``control_rate_hz``,
``goal_tolerance`` (relative error for ``success``), ``direction_tolerance``
(how close a /cmd_step direction must be to a primitive).
"""

import collections
from dataclasses import dataclass, replace
import math
import time

from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType, \
    SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import LegForces, MotorCommand, PathSegment, StepCommand

from .common import check_platform_update, declare_platform_parameters, DEFAULT_QOS, \
    double_descriptor, MOTOR_NAMES, run_until_signal
from ..analysis.critical_speeds import omega_sl, RPM
from ..analysis.cycle import solve_cycle
from ..analysis.motor_ripple import best_stop_phase, DcStepModel, stop_tail
from ..control.motor_controller import ControllerConfig
from ..control.spin_up import spin_up_profile
from ..control.step_executor import StepExecutor
from ..planning import correction_segment, plan_path, plan_step_command, pose_error, Segment

__all__ = ['PlannerNode', 'main']

TOPIC_COMMAND = '/motor_command'
TOPIC_JOINTS = '/joint_states'
TOPIC_ODOM = '/odom'
TOPIC_STEP = '/cmd_step'
TOPIC_LEGS = '/leg_forces'
ACTION_NAME = '/follow_path'

#: Motors below this fraction of the smallest omega_sl count as stopped.  Below omega_sl
#: the platform cannot move (Sec. 5.1), but a pattern change must wait for a near stop:
#: a motor that has to reverse lags the others by its whole spin-down, and the motors
#: then run as an unbalanced pattern that translates, rotates and can tip the platform.
STOP_FRACTION = 0.02

#: Default speed margin: the driver's 3 % plus 1 % of headroom.  At the driver's own
#: limit its voltage cap (the steady state of the limit, Eq. 11) leaves the speed loop no
#: room, and the motors creep up to speed over many revolutions of uncertain steps.
PLANNER_SPEED_MARGIN = 0.04

JOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2,
                       reliability=ReliabilityPolicy.BEST_EFFORT)

#: A job whose motors turned this many times the planned cycles (plus a margin for
#: transients) without reaching the target is stopped: something is wrong.
RUNAWAY_FACTOR, RUNAWAY_MARGIN = 3, 100

#: An angle stop is moved only while the old and the new angle are both more than this
#: much running time ahead [s]: the change must reach the motors before they get there
#: (typically 3-15 ms here).  Shorter is better for the prediction of the last steps (the
#: driver's settling on a loaded machine): the 2 mrad rotation of test_system_planner
#: ended 0.05-0.07 mrad off with 0.05 s, 0.01-0.14 mrad with 0.1 s.
STOP_GUARD_S = 0.05

#: Largest command latency the stop estimate learns [s].
MAX_LATENCY_S = 0.2
#: The latency estimate is the median of this many latest stops: on a loaded machine a
#: zero command now and then arrives 50-150 ms late (typically 5-20 ms), and one such
#: stop must not make the next blocks end early by that much.
LATENCY_STOPS = 5

_SETTING_NAMES = ('speed_margin', 'control_rate_hz', 'goal_tolerance', 'direction_tolerance',
                  'motor_model', 'command_latency_s', 'driver_ramp_rate_v_per_s',
                  'driver_gravity_compensation', 'driver_voltage_limit', 'pose_corrections')
MOTOR_MODELS = ('dc', 'ideal')

#: After the motors stopped, /odom is read this much later [s, wall clock] for results
#: and corrections (its queue may be a few ticks behind).
ODOM_SETTLE_S = 0.06
#: /odom older than this [s, wall clock] is not used for a pose correction.
ODOM_FRESH_S = 0.5
#: A segment is corrected while its error exceeds this fraction of goal_tolerance x its size.
CORRECTION_FRACTION = 0.5
#: A correction pass takes at least this many cycles (smaller steps for a small error): a
#: block ends within about a step of its target in the core, within a few steps over DDS
#: on a loaded machine (stop latency), so the error left scales with the step size.
CORRECTION_CYCLES = 16
#: Errors within this many of the segment's steps are left: an open-loop stop lands
#: within a few steps (more when a loaded machine delays the zero command), so a
#: correction of a few steps is as likely to overshoot as to help.
CORRECTION_MIN_STEPS = 8
#: ... but steps of at least this fraction of the segment's: smaller steps need speeds
#: close to omega_c, where the short block ends before the driver's speed loop settled
#: and the step, steep in the speed, is far from the planned one; and where a motor the
#: phase lock slows a little runs below omega_c, counts nothing and the pass never ends
#: (seen with half steps on a loaded machine, then stopped as a runaway).
MIN_CORRECTION_STEP = 0.7


@dataclass
class _Job:
    """One running request: a FollowPath goal or a /cmd_step."""

    name: str
    plan: object
    target: tuple            # (x, y, psi) the request asks for, world frame
    start: tuple             # pose at the start
    goal_handle: object = None
    future: Future = None
    notes: tuple = ()
    scale: tuple = (0.0, 0.0)  # total translation [m] and rotation [rad] requested
    failed: bool = False       # stopped because the platform tipped
    segment_target: tuple = None  # world pose the running segment asks for (corrections)
    segment: int = -1          # segment running, when they run one at a time
    corrections: int = 0       # correction passes of that segment so far
    last_error: float = math.inf  # its error before the last correction pass [m or rad]
    corrected: int = 0         # correction passes of the whole job
    cycles_before: int = 0     # cycles of the executor runs that finished
    total_cycles: int = 0      # cycles planned, corrections included


def yaw_of(q):
    """Heading [rad] of a quaternion about +z (planar platform)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def compose_targets(start, segments):
    """
    Return the world pose (x, y, psi) the segments lead to from ``start``.

    Each segment is given in the body frame of the pose where it starts.
    """
    x, y, psi = start
    for seg in segments:
        if seg.kind == 'translate':
            x += seg.distance * math.cos(psi + seg.direction)
            y += seg.distance * math.sin(psi + seg.direction)
        else:
            psi += seg.angle
    return x, y, psi


def segment_from_msg(msg):
    """Convert a PathSegment message into a planning :class:`Segment` (ValueError if bad)."""
    kinds = {PathSegment.TRANSLATE: 'translate', PathSegment.ROTATE: 'rotate'}
    if msg.kind not in kinds:
        raise ValueError(f'segment kind {msg.kind} is neither TRANSLATE (0) nor ROTATE (1)')
    values = {'distance': msg.distance, 'direction': msg.direction, 'angle': msg.angle,
              'step_size': msg.step_size}
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f'segment field {name!r} = {value!r} is not finite')
    return Segment(kind=kinds[msg.kind], **values)


class PlannerNode(Node):
    """ROS 2 adapter of the path planner and the cycle-timed step executor."""

    def __init__(self, node_name='planner', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._declare_node_parameters()
        self._settings = self._read_settings()
        stop_speed = STOP_FRACTION * min(omega_sl(self._params.platform, 'translation'),
                                         omega_sl(self._params.platform, 'rotation'))
        self._dc_model = self._new_dc_model(self._params, self._settings)
        self._spin_down_steps = {}    # (primitive, speed) -> motion of the spin-down [steps]
        self._tail_memo = (None, 0.0)   # the last _tail_of: ((key, omega, latency), tail)
        self._latency = self._settings['command_latency_s']   # learned from the stops [s]
        self._latencies = collections.deque([self._latency], maxlen=LATENCY_STOPS)
        self._cut_models = {}     # (primitive, speed) -> (stop phase, tail of the cut [steps])
        self._spin_ups = {}       # (primitive, speed) -> counted steps per revolution from rest
        self._executor = StepExecutor(
            self._step_of, stop_speed, tail_of=self._tail_of, on_tail=self._learn_tail,
            angle_stops=self.get_parameter('angle_stops').value,
            stop_phase=self._stop_phase_of, stop_guard_s=STOP_GUARD_S,
            profile_of=self._spin_up_of)
        self._job = None
        self._odom_raw = None         # newest /odom, serialized (decoded when needed)
        self._odom_pose = None        # (x, y, psi) of the newest valid one decoded
        self._odom_t = -math.inf      # monotonic time the newest arrived
        self._publishing = False      # a job (or its final stop) is commanding speeds
        self._done_since = None       # monotonic time the executor was first seen done
        self._refused = 0
        self._tipped = False          # /leg_forces says STATE_TIPPED (simulator only)
        self._command = MotorCommand(mode=MotorCommand.OMEGA)

        self._command_pub = self.create_publisher(MotorCommand, TOPIC_COMMAND, DEFAULT_QOS)
        # Best effort (matches any publisher) and a short queue: the newest sample counts.
        # A backlog would make every stop late by its age (at ~1 kHz, a deep queue on a
        # loaded machine was 80 ms = 12 revolutions late); with unwrapped angles (the
        # simulator's) the samples dropped instead cost nothing.
        self._joint_sub = self.create_subscription(
            JointState, TOPIC_JOINTS, self.joint_states_callback, JOINT_QOS)
        # /odom arrives at ~1 kHz; decoding each (~60 us here) would load a machine
        # the simulator already keeps busy, so it is kept serialized until needed.
        self._odom_sub = self.create_subscription(
            Odometry, TOPIC_ODOM, self.odom_callback, DEFAULT_QOS, raw=True)
        self._step_sub = self.create_subscription(
            StepCommand, TOPIC_STEP, self.step_command_callback, DEFAULT_QOS)
        self._legs_sub = self.create_subscription(
            LegForces, TOPIC_LEGS, self.leg_forces_callback, DEFAULT_QOS)
        self._action = ActionServer(
            self, FollowPath, ACTION_NAME, execute_callback=self._execute_goal,
            goal_callback=self._goal_callback, handle_accepted_callback=self._goal_accepted,
            cancel_callback=self._cancel_callback)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._timer = self.create_timer(1.0 / self._settings['control_rate_hz'],
                                        self.control_callback)
        self.get_logger().info(
            f'planner ready: {ACTION_NAME} and {TOPIC_STEP} -> {TOPIC_COMMAND} (OMEGA) at '
            f'{self._settings["control_rate_hz"]:g} Hz; speed margin '
            f'{self._settings["speed_margin"]:g}; motor model '
            f'{self._settings["motor_model"]!r}; motors count as stopped below '
            f'{stop_speed / RPM:.0f} rpm')

    # -- parameters ----------------------------------------------------------------------
    def _declare_node_parameters(self):
        self.declare_parameter('speed_margin', PLANNER_SPEED_MARGIN, double_descriptor(
            'largest motor speed as a fraction below omega_tip (translation) or omega_hop '
            "(rotation) [-]; the feasible steps follow from it.  Same meaning as the driver's "
            'speed_margin (0.03); 1 % more by default, so the driver keeps headroom to reach '
            'the speed quickly', 0.0, 0.5))
        self.declare_parameter('control_rate_hz', 50.0, double_descriptor(
            'rate of /motor_command while a job runs [Hz] (read at start-up); keep it well '
            "above 2 / the driver's command_timeout_s", 2.0, 1000.0, read_only=True))
        self.declare_parameter('goal_tolerance', 0.05, double_descriptor(
            'a path succeeds if its final position error is within this fraction of the '
            'requested translation (and its heading error of the requested rotation), or '
            'within one step [-]', 0.0, 1.0))
        self.declare_parameter('direction_tolerance', 0.01, double_descriptor(
            'largest angle between a /cmd_step direction and a primitive direction [rad]',
            0.0, 0.5))
        self.declare_parameter('command_latency_s', 0.01, double_descriptor(
            "expected delay from a zero command to the motors [s] (DDS, the driver's "
            'control period): the first estimate, which the planner then learns from each '
            'stop; with driver_ramp_rate_v_per_s it predicts the motion after a stop',
            0.0, MAX_LATENCY_S))
        self.declare_parameter('driver_ramp_rate_v_per_s', 20.0, double_descriptor(
            "the driver's ramp_rate_v_per_s [V/s] (spin-down of the first stop estimate)",
            0.01, 10000.0))
        self.declare_parameter('driver_gravity_compensation', 1.0, double_descriptor(
            "the driver's gravity_compensation [-] (its angle-locked voltage term; 0 = off)",
            0.0, 2.0))
        self.declare_parameter('driver_voltage_limit', 1.5, double_descriptor(
            "the driver's voltage_limit [V] (what it leaves for the angle-locked term)",
            0.0, 3.0))
        self.declare_parameter('angle_stops', True, ParameterDescriptor(
            description='end each block that ends in a stop at a motor angle, sent with the '
                        'commands (MotorCommand angle stop) for the motors to apply, at the '
                        'phase where the cut moves the platform least, so that a late zero '
                        'command adds no steps; needs unwrapped /joint_states angles (else '
                        'zero commands, as with false) (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))
        self.declare_parameter('pose_corrections', 0, ParameterDescriptor(
            description='correction passes per /follow_path segment from the measured pose '
                        '(/odom): after a segment the planner steps the remaining error '
                        '(back or forth) while it exceeds half the goal tolerance and '
                        f'{CORRECTION_MIN_STEPS} steps; 0 = open loop as in Sec. 8 (also '
                        'when no fresh /odom arrives)',
            type=ParameterType.PARAMETER_INTEGER,
            integer_range=[IntegerRange(from_value=0, to_value=10, step=1)]))
        self.declare_parameter('motor_model', 'dc', ParameterDescriptor(
            description='forward model that counts the steps of each revolution: dc (DC '
                        'motors driven by voltage, Eq. 11, measured with the physics core: '
                        "with the driver's gravity compensation the step is x_total to "
                        '~1e-4; without it the in-revolution speed ripple lowers it 2-8 %) '
                        'or ideal '
                        '(constant speeds, as the simulator with motor_input:=omega and the '
                        "paper's Sec. 8)", additional_constraints='dc or ideal'))

    def _read_settings(self, overrides=None):
        values = {name: self.get_parameter(name).value for name in _SETTING_NAMES}
        values.update(overrides or {})
        if values['motor_model'] not in MOTOR_MODELS:
            raise ValueError(f"parameter 'motor_model' = {values['motor_model']!r} is not one "
                             f'of {", ".join(MOTOR_MODELS)}')
        return values

    def _on_set_parameters(self, parameters):
        for p in parameters:
            if isinstance(p.value, float) and not math.isfinite(p.value):
                return SetParametersResult(
                    successful=False, reason=f'parameter {p.name!r} must be finite')
        ok, reason, params = check_platform_update(self._params, parameters)
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: p.value for p in parameters if p.name in _SETTING_NAMES}
        try:
            settings = self._read_settings(changes)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self._job is not None and (params is not self._params or changes):
            return SetParametersResult(
                successful=False, reason='parameters cannot change while a path runs')
        if params is not self._params or {'speed_margin', 'driver_gravity_compensation',
                                          'driver_voltage_limit'} & set(changes):
            self._dc_model = self._new_dc_model(params, settings)
        if params is not self._params or changes:
            self._spin_down_steps = {}
            self._cut_models = {}
            self._spin_ups = {}
            self._tail_memo = (None, 0.0)
        if 'command_latency_s' in changes:
            self._latency = settings['command_latency_s']
            self._latencies = collections.deque([self._latency], maxlen=LATENCY_STOPS)
        self._params = params
        self._settings = settings
        return SetParametersResult(successful=True)

    # -- model -----------------------------------------------------------------------------
    @staticmethod
    def _new_dc_model(params, settings):
        return DcStepModel(params, settings['speed_margin'],
                           gravity_compensation=settings['driver_gravity_compensation'],
                           voltage_limit=settings['driver_voltage_limit'])

    def _step_of(self, primitive, omega):
        """Step per revolution at mean speed omega: the executor's forward model."""
        if self._settings['motor_model'] == 'dc':
            return self._dc_model.step(primitive.signs, primitive.kind, omega)
        return abs(solve_cycle(self._params.platform, omega, primitive.kind).total)

    def _cut_model(self, block):
        """Return (stop phase [rad], tail [steps]) of an angle stop of ``block``."""
        key = (block.primitive.name, round(block.omega, 3))   # exact: the step is steep
        if key not in self._cut_models:
            if self._settings['motor_model'] == 'dc':
                phase, tail = best_stop_phase(
                    self._params, block.primitive.signs, block.primitive.kind, block.omega,
                    gravity_compensation=self._settings['driver_gravity_compensation'],
                    voltage_limit=self._settings['driver_voltage_limit'])
                steps = tail / max(self._step_of(block.primitive, block.omega), 1e-300)
            else:   # ideal speed sources stop at once, wherever
                phase, steps = 0.0, 0.0
            self._cut_models[key] = (phase, steps)
            self.get_logger().debug(
                f'angle stops of {block.primitive.name} at {block.omega / RPM:.0f} rpm: '
                f'phase {phase:.3f} rad, {steps:.2f} steps after the cut')
        return self._cut_models[key]

    def _spin_up_of(self, block):
        """Return the :class:`SpinUpProfile` of ``block`` from rest, through the driver's loop."""
        if self._settings['motor_model'] != 'dc':
            return None     # ideal speed sources: no spin-up
        key = (block.primitive.name, round(block.omega, 3))   # exact: the step is steep
        if key not in self._spin_ups:
            s = self._settings
            config = ControllerConfig(ramp_rate=s['driver_ramp_rate_v_per_s'],
                                      gravity_compensation=s['driver_gravity_compensation'],
                                      voltage_limit=s['driver_voltage_limit'])
            self._spin_ups[key] = spin_up_profile(
                self._params, block.motor_omegas,
                lambda w: self._step_at(block, w), block.primitive.kind, config)
        return self._spin_ups[key]

    def _stop_phase_of(self, block):
        """Phase of the reference motor where the angle stop of ``block`` cuts [rad]."""
        return self._cut_model(block)[0]

    def _tail_of(self, block, omega=None, angle_stop=False):
        """
        Motion expected after the zero command that ends ``block`` [m or rad].

        With ``angle_stop``: after the angle stop instead, which cuts the
        motors to 0 V at once at the block's stop phase
        (:func:`~vibrobot_ros.analysis.motor_ripple.best_stop_phase`; no
        latency: the motors apply it themselves).

        ``omega``: the motors' speed when the command goes out (default: the
        block's).  Two parts, in steps of the model at that speed: the
        spin-down after the driver acts (the physics core, with the driver's
        ramp; :func:`~vibrobot_ros.analysis.motor_ripple.stop_tail`, at the
        block's speed), and the command latency (DDS, the driver's period),
        during which the motors keep their speed: latency * omega / (2 pi) more
        steps.  The latency is the median of the last LATENCY_STOPS stops, shared by all
        primitives.  A short block may stop before the speed loop settled, off
        its planned speed, where the step (steep in the speed) differs.
        """
        if angle_stop:
            w = block.omega if omega is None else abs(float(omega))
            return self._cut_model(block)[1] * self._step_at(block, w)
        key = (block.primitive.name, round(block.omega, -1))
        if key not in self._spin_down_steps:
            if self._settings['motor_model'] == 'dc':
                tail = stop_tail(self._params, block.primitive.signs, block.primitive.kind,
                                 block.omega, self._settings['driver_ramp_rate_v_per_s'], 0.0,
                                 gravity_compensation=self._settings[
                                     'driver_gravity_compensation'],
                                 voltage_limit=self._settings['driver_voltage_limit'])
                self._spin_down_steps[key] = tail / max(
                    self._step_of(block.primitive, block.omega), 1e-300)
            else:   # ideal speed sources stop at once
                self._spin_down_steps[key] = 0.0
        w = block.omega if omega is None else abs(float(omega))
        memo = (key, w, self._latency)
        if self._tail_memo[0] != memo:   # asked at every sample; w changes once a revolution
            revs = self._latency * w / (2.0 * math.pi)
            self._tail_memo = (memo, (self._spin_down_steps[key] + revs)
                               * self._step_at(block, w))
        return self._tail_memo[1]

    def _step_at(self, block, omega):
        """Model step at speed ``omega`` (the block's step outside the model's range)."""
        try:
            step = self._step_of(block.primitive, omega)
        except ValueError:
            return block.step
        return step if math.isfinite(step) else block.step

    def _learn_tail(self, block, length, omega=None):
        """Update the latency estimate from the motion measured after a stop at speed omega."""
        w = block.omega if omega is None else abs(float(omega))
        step = self._step_at(block, w)
        if step <= 0.0 or not math.isfinite(length) or w <= 0.0:
            return
        self._tail_of(block)
        spin = self._spin_down_steps[(block.primitive.name, round(block.omega, -1))]
        measured = length / step - spin
        latency = min(max(measured * 2.0 * math.pi / w, 0.0), MAX_LATENCY_S)
        self._latencies.append(latency)
        self._latency = float(np.median(self._latencies))
        self.get_logger().debug(f'stop after {block.primitive.name} at {w / RPM:.0f} rpm: '
                                f'{length / step:.2f} steps; command latency now '
                                f'{self._latency * 1e3:.1f} ms')

    # -- inputs ------------------------------------------------------------------------------
    def odom_callback(self, data):
        """Keep the newest /odom (serialized) for feedback, results and corrections."""
        self._odom_raw = data
        self._odom_t = time.monotonic()

    @property
    def _odom(self):
        """Newest valid pose (x, y, psi) from /odom, or None."""
        data, self._odom_raw = self._odom_raw, None
        if data is not None:
            try:
                p = deserialize_message(data, Odometry).pose.pose
            except RuntimeError:   # rclpy's RMWError: bytes that do not decode
                return self._odom_pose
            values = (p.position.x, p.position.y, yaw_of(p.orientation))
            if all(math.isfinite(v) for v in values):
                self._odom_pose = values
        return self._odom_pose

    def leg_forces_callback(self, msg):
        """Track tipping: a tipped platform cannot follow a path (until reset)."""
        tipped = msg.state == LegForces.STATE_TIPPED
        if tipped and not self._tipped and self._job is not None:
            self.get_logger().error(f'{TOPIC_LEGS}: the platform tipped; stopping '
                                    f'{self._job.name}')
            self._stop_job('the platform tipped (a leg left the ground); reset it')
            self._job.failed = True
        self._tipped = tipped

    def joint_states_callback(self, msg):
        """Feed the motor angles and speeds to the executor (time = header stamp)."""
        try:
            index = [list(msg.name).index(name) for name in MOTOR_NAMES]
            theta = np.array([msg.position[i] for i in index], dtype=float)
            omega = np.array([msg.velocity[i] for i in index], dtype=float)
        except (ValueError, IndexError):
            self.get_logger().warning(f'{TOPIC_JOINTS} without positions and velocities of '
                                      f'{", ".join(MOTOR_NAMES)}: sample ignored',
                                      throttle_duration_sec=1.0)
            return
        stamp = msg.header.stamp
        t = stamp.sec + 1e-9 * stamp.nanosec
        if t == 0.0:
            t = self.get_clock().now().nanoseconds * 1e-9
        before = self._executor.command()
        stop = self._executor.stop_spec()
        self._executor.update(t, theta, omega)
        if self._publishing and (np.any(self._executor.command() != before)
                                 or self._executor.stop_spec() != stop):
            self._publish_command()   # a block ended or its stop moved: do not wait

    def step_command_callback(self, msg):
        """Run ``cycles`` cycles of one per-cycle step, or stop for ``cycles`` = 0."""
        s = msg.step
        unused = (s.linear.z, s.angular.x, s.angular.y)
        if int(msg.cycles) == 0:
            self.get_logger().info(f'{TOPIC_STEP} with cycles = 0: stopping')
            self._stop_job('stopped by a /cmd_step with cycles = 0')
            return
        try:
            if any(v != 0.0 for v in unused):
                raise ValueError('step.linear.z, step.angular.x and step.angular.y must be 0')
            block = plan_step_command(
                self._params, s.linear.x, s.linear.y, s.angular.z, int(msg.cycles),
                margin=self._settings['speed_margin'],
                direction_tol=self._settings['direction_tolerance'])
        except ValueError as exc:
            self._refused += 1
            self.get_logger().warning(f'{TOPIC_STEP} refused: {exc}')
            return
        start = self._odom or (0.0, 0.0, 0.0)
        dx, dy, dpsi = (float(v) * int(msg.cycles) for v in (s.linear.x, s.linear.y,
                                                             s.angular.z))
        c, sn = math.cos(start[2]), math.sin(start[2])
        target = (start[0] + c * dx - sn * dy, start[1] + sn * dx + c * dy, start[2] + dpsi)
        self._begin(_Job(name=f'/cmd_step x{int(msg.cycles)} ({block.primitive.name})',
                         plan=None, target=target, start=start,
                         scale=(math.hypot(dx, dy), abs(dpsi))), [block])

    # -- action server ------------------------------------------------------------------------
    def _goal_callback(self, goal_request):
        return GoalResponse.ACCEPT

    def _cancel_callback(self, goal_handle):
        return CancelResponse.ACCEPT

    def _goal_accepted(self, goal_handle):
        goal_handle.execute()

    async def _execute_goal(self, goal_handle):
        goal = goal_handle.request
        future = Future()
        try:
            segments = [segment_from_msg(m) for m in goal.segments]
            if not math.isfinite(goal.max_step) or goal.max_step < 0.0:
                raise ValueError(f'max_step = {goal.max_step!r} must be finite and >= 0')
            plan = plan_path(self._params, segments, max_step=goal.max_step,
                             margin=self._settings['speed_margin'])
        except ValueError as exc:
            self.get_logger().warning(f'{ACTION_NAME}: goal refused: {exc}')
            goal_handle.abort()
            return FollowPath.Result(success=False, message=f'cannot plan this path: {exc}')
        start = self._odom or (0.0, 0.0, 0.0)
        total_t = sum(s.distance for s in segments if s.kind == 'translate')
        total_r = sum(abs(s.angle) for s in segments if s.kind == 'rotate')
        notes = tuple(plan.notes)   # every segment's re-planning notes
        job = _Job(name=f'{ACTION_NAME} goal ({len(segments)} segments, '
                        f'{plan.total_cycles} cycles)',
                   plan=plan, target=compose_targets(start, segments), start=start,
                   goal_handle=goal_handle, future=future, notes=notes,
                   scale=(total_t, total_r), total_cycles=plan.total_cycles)
        for note in notes:
            self.get_logger().info(f'{ACTION_NAME}: {note}')
        if self._settings['pose_corrections'] > 0 and plan.segments:
            job.segment = 0     # one segment at a time, each corrected from /odom
            self._prepare(plan.blocks)
            self._prepare_reverse(segments)
            job.segment_target = compose_targets(start, segments[:1])
            self._begin(job, list(plan.segments[0].blocks))
        else:
            self._begin(job, list(plan.blocks))
        return await future

    # -- jobs ------------------------------------------------------------------------------------
    def _begin(self, job, blocks):
        if self._tipped:
            job.notes += ('the platform is tipped (/leg_forces); reset it first',)
            job.failed = True
            blocks = []
        if self._job is not None:
            # Zero speed at once, then build the new job's tables (up to a second of CPU
            # on a loaded machine): the motors must not run on under the old job's far
            # stop meanwhile (seen: 110 revolutions more than a preempting 13-cycle goal).
            if self._publishing and self._executor.active:
                self._executor.cancel()
                self._publish_command()
            self._prepare(blocks)
            self._finish(self._job, 'preempted', f'preempted by {job.name}')
        self._job = job
        self._start_blocks(blocks)
        self.get_logger().info(f'running {job.name}: {len(blocks)} blocks')

    def _prepare(self, blocks):
        """Build the models' tables for ``blocks`` now (seconds of CPU), not mid-path."""
        for block in blocks:
            if self._settings['motor_model'] == 'dc':
                self._dc_model.ratio(block.primitive.signs, block.primitive.kind, block.omega)
            self._tail_of(block)
            if self.get_parameter('angle_stops').value:
                self._cut_model(block)
                self._spin_up_of(block)

    def _prepare_reverse(self, segments):
        """Build the tables of the reverse primitives too: corrections may go back."""
        back = [Segment(kind=seg.kind, distance=seg.distance,
                        direction=math.remainder(seg.direction + math.pi, 2.0 * math.pi),
                        step_size=seg.step_size) if seg.kind == 'translate' else
                Segment(kind=seg.kind, angle=-seg.angle, step_size=seg.step_size)
                for seg in segments]
        try:
            self._prepare(plan_path(self._params, back,
                                    margin=self._settings['speed_margin']).blocks)
        except ValueError:
            pass    # the forward plan exists; a correction plans (and reports) its own

    def _start_blocks(self, blocks):
        self._done_since = None
        self._prepare(blocks)
        self._executor.start(blocks)
        self._publishing = True

    def _fresh_odom(self):
        """Return the newest /odom pose if it is fresh, else None."""
        if self._odom is None or time.monotonic() - self._odom_t > ODOM_FRESH_S:
            return None
        return self._odom

    def _next_stage(self, job):
        """
        Continue a job that runs segment by segment; return False when it is complete.

        After a segment: a correction pass if /odom shows an error beyond
        CORRECTION_FRACTION of the goal tolerance and beyond CORRECTION_MIN_STEPS
        steps (at most ``pose_corrections`` passes), else the next segment, whose
        target is taken from the pose where it starts.
        """
        if job.plan is None or job.segment < 0:
            return False
        k = job.segment
        seg_plan = job.plan.segments[k]
        seg = seg_plan.segment
        pose = self._fresh_odom()
        if job.corrections < self._settings['pose_corrections'] and seg_plan.step_size > 0.0:
            if pose is None:
                note = 'no fresh /odom: pose corrections skipped (open loop)'
                if note not in job.notes:
                    job.notes += (note,)
                    self.get_logger().warning(f'{job.name}: {note}')
            else:
                size = seg.distance if seg.kind == 'translate' else abs(seg.angle)
                threshold = CORRECTION_FRACTION * self._settings['goal_tolerance'] * size
                target = job.segment_target
                error = pose_error(seg.kind, pose, target)
                step = seg_plan.step_size * min(1.0, max(
                    error / (CORRECTION_CYCLES * seg_plan.step_size), MIN_CORRECTION_STEP))
                fix = correction_segment(seg.kind, pose, target, step,
                                         max(threshold, CORRECTION_MIN_STEPS * seg_plan.step_size))
                if fix is not None and error > job.last_error:
                    # a stop that came late (a loaded machine): the next pass is
                    # as likely to land as the first
                    self.get_logger().warning(
                        f'{job.name}: segment {k}: the correction overshot (error '
                        f'{job.last_error:.3g} -> {error:.3g})')
                if fix is not None and self._correct(job, k, fix, pose, target):
                    job.last_error = error
                    return True
        job.segment += 1
        job.corrections = 0
        job.last_error = math.inf
        if job.segment >= len(job.plan.segments):
            return False
        # the next segment starts where this one ended (PathSegment: the body frame of the
        # pose where it starts); without a pose, where it should have ended
        start = pose if pose is not None else job.segment_target
        job.segment_target = compose_targets(start, [job.plan.segments[job.segment].segment])
        self._continue(job, list(job.plan.segments[job.segment].blocks))
        return True

    def _continue(self, job, blocks):
        """Run the next blocks of a job that runs segment by segment."""
        job.cycles_before += self._executor.status().cycles_done
        self._start_blocks(blocks)

    def _correct(self, job, k, fix, pose, target):
        """Start the correction pass ``fix`` of segment ``k``; False if it cannot be planned."""
        kind = job.plan.segments[k].segment.kind
        unit, scale = ('um', 1e6) if kind == 'translate' else ('mrad', 1e3)
        error = pose_error(kind, pose, target) * scale
        try:
            plan = plan_path(self._params, [fix], margin=self._settings['speed_margin'])
        except ValueError as exc:
            self.get_logger().warning(f'{job.name}: segment {k}: no correction of '
                                      f'{error:.3f} {unit}: {exc}')
            return False
        blocks = [replace(b, segment_index=k) for b in plan.blocks]
        if not blocks:
            return False
        job.corrections += 1
        job.corrected += 1
        job.total_cycles += plan.total_cycles
        after = 'its open-loop pass' if job.corrections == 1 else 'a correction'
        self.get_logger().info(
            f'{job.name}: segment {k}: {error:.3f} {unit} off after {after}; correction '
            f'{job.corrections}: {plan.total_cycles} cycles of '
            f'{plan.segments[0].step_size * scale:.4g} {unit}')
        self._continue(job, blocks)
        return True

    def _stop_job(self, reason):
        if self._job is not None:
            self._executor.cancel()
            self._job.notes = self._job.notes + (reason,)

    def control_callback(self):
        """Publish the executor's command; feedback; finish a job once the motors stopped."""
        job = self._job
        if job is not None and job.goal_handle is not None:
            if job.goal_handle.is_cancel_requested:
                self._executor.cancel()
            elif not job.goal_handle.is_active:
                self._executor.cancel()
        if self._publishing:
            self._publish_command()
        if job is None:
            if self._executor.done or not self._executor.active:
                self._publishing = False
            return
        status = self._executor.status()
        if (status.phase == 'run' and status.cycles_done >
                RUNAWAY_FACTOR * status.cycles_total + RUNAWAY_MARGIN):
            self.get_logger().error(f'{job.name}: {status.cycles_done} cycles for '
                                    f'{status.cycles_total} planned; stopping')
            self._stop_job(f'stopped after {status.cycles_done} cycles for '
                           f'{status.cycles_total} planned (no progress)')
            job.failed = True
        if job.goal_handle is not None and job.goal_handle.is_active:
            x, y, psi = self._odom or (math.nan, math.nan, math.nan)
            done, total = self._job_cycles(job, status)
            job.goal_handle.publish_feedback(FollowPath.Feedback(
                segment_index=max(status.segment_index, 0), cycles_done=done,
                cycles_total=total, x=x, y=y, psi=psi))
        if self._executor.done:
            # The motors stopped (/joint_states); /odom, reliable and queued, may still be
            # some ticks behind on a loaded machine (seen: the result 1.8 um short of the
            # final pose): a few more control periods of it before the pose is used.
            if self._done_since is None:
                self._done_since = time.monotonic()
            if time.monotonic() - self._done_since < ODOM_SETTLE_S:
                return
            self._done_since = None
            if not (job.failed or status.cancelled) and self._next_stage(job):
                return
            outcome = ('failed' if job.failed else 'cancelled' if status.cancelled else 'done')
            self._finish(job, outcome, '')
            self._publishing = False

    @staticmethod
    def _job_cycles(job, status):
        """Return (cycles done, cycles planned) of the whole job."""
        if job.plan is None or job.segment < 0:
            return status.cycles_done, status.cycles_total
        return job.cycles_before + status.cycles_done, job.total_cycles

    def _publish_command(self):
        self._command.header.stamp = self.get_clock().now().to_msg()
        self._command.value = self._executor.command()
        stop = self._executor.stop_spec()
        if stop is None:
            self._command.stop_sense, self._command.stop_motor = MotorCommand.STOP_NONE, 0
            self._command.stop_angle = 0.0
        else:
            self._command.stop_sense, self._command.stop_motor, self._command.stop_angle = stop
        self._command_pub.publish(self._command)

    def _finish(self, job, outcome, message):
        """End ``job`` (done, cancelled or preempted) and answer its goal, if any."""
        if self._job is job:
            self._job = None
        final = self._odom or (math.nan, math.nan, math.nan)
        error_m = math.hypot(final[0] - job.target[0], final[1] - job.target[1])
        error_rad = abs(math.remainder(final[2] - job.target[2], 2.0 * math.pi))
        tol = self._settings['goal_tolerance']
        status = self._executor.status()
        blocks = job.plan.blocks if job.plan is not None else self._executor.blocks
        step_t = max([b.step for b in blocks if b.primitive.kind == 'translation'] or [0.0])
        step_r = max([b.step for b in blocks if b.primitive.kind == 'rotation'] or [0.0])
        success = (outcome == 'done' and error_m <= max(tol * job.scale[0], step_t) + 1e-12
                   and error_rad <= max(tol * job.scale[1], step_r) + 1e-12)
        if job.corrected:
            job.notes += (f'{job.corrected} pose correction pass(es) from {TOPIC_ODOM}',)
        summary = (f'{outcome}: {self._job_cycles(job, status)[0]} cycles; error '
                   f'{error_m * 1e6:.3f} um, {error_rad * 1e3:.4f} mrad')
        notes = '; '.join(n for n in (message,) + tuple(job.notes) if n)
        text = summary + (f'; {notes}' if notes else '')
        self.get_logger().info(f'{job.name}: {text}')
        if job.goal_handle is None:
            return
        result = FollowPath.Result(success=success, x=final[0], y=final[1], psi=final[2],
                                   error_m=error_m, error_rad=error_rad, message=text)
        handle = job.goal_handle
        if handle.is_active:
            if outcome == 'cancelled' and handle.is_cancel_requested:
                handle.canceled()
            elif outcome == 'done' and success:
                handle.succeed()
            else:
                handle.abort()
        if job.future is not None and not job.future.done():
            job.future.set_result(result)

    @property
    def job(self):
        """The running request (a FollowPath goal or a /cmd_step), or None."""
        return self._job

    def finish_job(self, reason):
        """End the running request now (its goal is aborted with ``reason``)."""
        if self._job is not None:
            self._finish(self._job, 'preempted', reason)

    def stop_motors(self):
        """Command zero speed once (on shutdown)."""
        self._command.header.stamp = self.get_clock().now().to_msg()
        self._command.value = np.zeros(3)
        self._command.stop_sense = MotorCommand.STOP_NONE
        self._command_pub.publish(self._command)


def _stop_planner(node):
    node.stop_motors()
    if node.job is not None:
        node.finish_job('planner shut down')


def main(args=None):
    """
    Run the planner node until SIGINT/SIGTERM; return the exit status.

    On the signal the node commands zero speed once (the driver's watchdog would stop
    the motors anyway) and aborts a running goal (:func:`~.common.run_until_signal`);
    exit status 0, or 2 for invalid parameters at start-up.
    """
    return run_until_signal(PlannerNode, 'planner', on_stop=_stop_planner, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
