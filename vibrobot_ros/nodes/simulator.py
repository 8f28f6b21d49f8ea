"""
Simulator node: the platform physics and its motor board, in one loop on simulation time.

``ros2 run vibrobot_ros simulator`` (console script ``vibrobot-simulator``)::

    vibrobot-simulator --ros-args --params-file config/platform.yaml -p real_time_factor:=0
    vibrobot-simulator --ros-args --params-file config/platform.yaml \
        -p world:=config/three_robots.yaml

The board (:mod:`vibrobot_ros.board`: speed loop, phase lock, revolution
count, angle stops, watchdog, block queue) runs inside the integration, tick
by tick (``board.rate_hz``), so a program gives the same trajectory however
loaded the host is (:class:`~vibrobot_ros.simulator_core.SimulatorCore`).

With ``world`` (a world file, :mod:`vibrobot_ros.world.config`) the node
simulates every platform listed there on one clock
(:class:`~vibrobot_ros.world.World`), each with its own board, its topics
and its reset service under its name (``r1/odom``, ``r1/board/program``,
``r1/simulator/reset``, ...) and its frames prefixed ``r1/``; the platform
parameters of the node are the base that each platform's ``parameters``
override; ``initial_pose`` and ``frame_prefix`` do not apply.  A collision
of two bases, or a leg off the workspace, trips the boards concerned with
fault ``collision`` / ``fell`` (a FAULT report on their ``board/status``
naming the time, the point and the other platform; a fallen platform is
no longer integrated until its reset) and is reported on ``/diagnostics``
and in the log.  ``/tf_static`` carries ``world`` -> ``r1/odom`` (identity:
every platform's odom is the world frame), so a viewer shows them together.

Topics (relative names; reliable, keep last 10, volatile unless said):

- subscribes ``board/motor_command`` (vibrobot_interfaces/MotorCommand: VOLTAGE
  or OMEGA) and ``board/program`` (vibrobot_interfaces/StepProgram): what the
  driver forwards, as a real board takes it.  Bytes that do not decode and
  fields that fail the checks are refused with a throttled warning naming
  the field, and reported on ``board/status``; the node runs on.
- publishes ``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, twist in
  base_link: the mean over ``odom_twist_window_s``, :mod:`vibrobot_ros.odometry`;
  reliable: the planner takes its segment ends from it)
  and ``joint_states`` (``motor_d/e/f``: angle [rad], speed [rad/s], torque
  [N m]; sensor data: best effort, keep last 5) at ``publish_rate_hz``; ``/tf``
  at ``tf_rate_hz`` (reliable, as tf2 listens);
  ``leg_forces`` (vibrobot_interfaces/LegForces, with the operating mode; best
  effort) at ``leg_forces_rate_hz``; ``board/status`` (vibrobot_interfaces/BoardStatus,
  keep last 100) on every board event and periodically; ``/clock`` every
  publish tick with ``publish_clock`` (on by default); ``/diagnostics`` at
  1 Hz wall time (real-time factor, board state, refused commands, messages
  published per topic: ``published odom``, ...; in a world one status per
  platform besides the simulation's);
  ``robot_description`` (std_msgs/String, the URDF of :mod:`vibrobot_ros.description`;
  transient local, republished when the platform parameters change) and
  ``leg_forces/markers`` (visualization_msgs/MarkerArray, force arrows; best
  effort) at ``markers_rate_hz``, for RViz and Foxglove.  Frame ids carry
  ``frame_prefix``.
  The log has a line when the simulation starts, pauses, falls behind or fails;
  the periodic figures are at DEBUG.
- services ``~/reset`` (vibrobot_interfaces/Reset; in a world ``<name>/simulator/reset``
  per platform, refused for a pose off the table or on another platform) and
  ``~/pause`` (std_srvs/SetBool; the one clock of every platform).

Pacing: ``real_time_factor`` > 0 paces the publish ticks against the wall
clock; every tick is integrated and published, and a host that cannot keep
up makes the simulation fall behind the wall clock (``/diagnostics`` says by
how much), never skip.  0 runs as fast as the CPU allows (tests and CI) while
anything moves; while nothing does (every board idle, every motor and platform
at rest) the ticks are paced at ``idle_real_time_factor`` (default 1; 0: race
always).  The ticks are the same either way, so is every result: it only
spares the CPU that racing through seconds of a platform at rest would take
from the other nodes (and their subscribers from the flood of messages).
"""

import math
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
import numpy as np
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.srv import Reset

from .common import (
    check_board_update, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, run_until_signal,
    stamp_from_seconds, STREAM_QOS,
)
from .simulator_platform import PlatformTopics, STATE_CODES
from .viz_messages import DESCRIPTION_QOS
from ..board.limits import MOTORS
from ..physics import simulation
from ..simulator_core import RealTimePacer, SimulatorCore
from ..world import load_world, World

__all__ = ['MOTOR_MODELS', 'STATE_CODES', 'SimulatorNode', 'WORLD_FRAME', 'main']

#: Values of ``motor_model``: what the simulated board drives.
MOTOR_MODELS = ('dc', 'ideal')
REPORT_PERIOD_S = 1.0     # /diagnostics and the debug log line, wall time
#: The common frame of a world's platforms (/tf_static: world -> <name>/odom, identity).
WORLD_FRAME = 'world'
#: The node's own topics whose published-message counts /diagnostics reports.
NODE_TOPICS = ('/tf', '/clock', '/diagnostics')
EVENTS_KEPT = 20          # the newest world events on /diagnostics
_RATE_NAMES = ('publish_rate_hz', 'tf_rate_hz', 'leg_forces_rate_hz')


class SimulatorNode(Node):
    """ROS 2 adapter of :class:`~vibrobot_ros.simulator_core.SimulatorCore` (or a World)."""

    def __init__(self, node_name='simulator', **kwargs):
        super().__init__(node_name, **kwargs)
        self._stop = threading.Event()     # first: destroy_node needs it if __init__ fails
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self._declare_node_parameters()
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        model = get('motor_model')
        if model not in MOTOR_MODELS:
            raise ValueError(f"parameter 'motor_model' = {model!r} is not one of "
                             f'{", ".join(MOTOR_MODELS)}')
        simulation.warm_up()   # numba kernels loaded before the loop starts
        self._lock = threading.Lock()
        self._rtf = get('real_time_factor')
        self._idle_rtf = get('idle_real_time_factor')
        markers_period = self._period(get('markers_rate_hz'))
        window = get('odom_twist_window_s')
        rates = [get(name) for name in _RATE_NAMES]
        self._world_file = get('world')
        self._overrides = {}
        if self._world_file:
            config = load_world(self._world_file, base_config=self._params)
            self._world = World(config, self._board_config, model, get('steps_per_cycle'),
                                *rates)
            self._overrides = {spec.name: dict(spec.overrides) for spec in config.platforms}
            self._platforms = {
                spec.name: PlatformTopics(self, self._lock, self._world.cores[spec.name],
                                          spec.params, spec.name, spec.frame_prefix, window,
                                          markers_period)
                for spec in config.platforms}
            where = ', '.join(f'{spec.name} at {list(spec.pose)}'
                              for spec in config.platforms)
            self._warn_unused_in_world()
        else:
            self._world = None
            pose = self._initial_pose()
            core = SimulatorCore(self._params, self._board_config, model,
                                 get('steps_per_cycle'), pose, *rates)
            self._platforms = {'': PlatformTopics(self, self._lock, core, self._params, '',
                                                  self._frame_prefix(), window,
                                                  markers_period)}
            where = f'start pose {pose.tolist()}'
        self._apply_failed_motors(get('failed_motors'))
        self._paused = False
        self._restart = True
        self._published = dict.fromkeys(NODE_TOPICS, 0)   # messages sent, per topic
        self._events = []                  # the newest WorldEvents
        self._logged_state = None

        self._tf_pub = self.create_publisher(TFMessage, '/tf', STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._clock_pub = (self.create_publisher(Clock, '/clock', STREAM_QOS)
                           if get('publish_clock') else None)
        if self._world is None:
            self._reset_srvs = [self.create_service(
                Reset, '~/reset', lambda rq, rs: self._reset_callback('', rq, rs))]
        else:
            self._reset_srvs = [
                self.create_service(Reset, f'{name}/{self.get_name()}/reset',
                                    lambda rq, rs, name=name: self._reset_callback(name, rq, rs))
                for name in self._platforms]
            self._publish_world_frames()
        self._pause_srv = self.create_service(SetBool, '~/pause', self.pause_callback)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self._clock_msg = Clock()
        self._tf_msg = TFMessage()
        self.get_logger().info(
            f'simulating {self._what()} ({model} motors, board at '
            f'{self._board_config.rate_hz:g} Hz), publishing at '
            f'{self._any_core().publish_rate_hz:g} Hz, real-time factor {self._rtf:g}, '
            f'{where}')
        self._thread = threading.Thread(target=self._run, name='simulator-loop', daemon=True)
        self._thread.start()

    def _what(self):
        if self._world is None:
            return 'platform and board'
        return (f'{len(self._platforms)} platforms of {self._world_file} on one clock, '
                'each with its board')

    def _any_core(self):
        return next(iter(self._platforms.values())).core

    def _warn_unused_in_world(self):
        for name, default in (('frame_prefix', ''), ('initial_pose', [0.0, 0.0, 0.0])):
            value = self.get_parameter(name).value
            if list(value) != list(default) if name == 'initial_pose' else value != default:
                self.get_logger().warning(f'parameter {name!r} does not apply with a world '
                                          '(the world file names the platforms and poses)')

    def _publish_world_frames(self):
        """/tf_static: world -> <name>/odom, identity (every odom is the world frame)."""
        self._static_pub = self.create_publisher(TFMessage, '/tf_static', DESCRIPTION_QOS)
        transforms = []
        for p in self._platforms.values():
            tf = TransformStamped()
            tf.header.frame_id = WORLD_FRAME
            tf.child_frame_id = p.prefix + 'odom'
            tf.transform.rotation.w = 1.0
            transforms.append(tf)
        self._static_pub.publish(TFMessage(transforms=transforms))

    # -- parameters --------------------------------------------------------------------
    def _declare_node_parameters(self):
        self.declare_parameter('publish_rate_hz', 50.0, double_descriptor(
            'rate of odom and joint_states (and /clock) [Hz, simulation time]; rounded so '
            'that a publish tick is a whole number of board ticks', 1.0, 10000.0))
        self.declare_parameter('tf_rate_hz', 50.0, double_descriptor(
            'rate of /tf (odom -> base_link) [Hz, simulation time], at most '
            'publish_rate_hz; 0 = off', 0.0, 10000.0))
        self.declare_parameter('leg_forces_rate_hz', 50.0, double_descriptor(
            'rate of leg_forces [Hz, simulation time], at most publish_rate_hz; 0 = off',
            0.0, 10000.0))
        self.declare_parameter('real_time_factor', 1.0, double_descriptor(
            'simulation seconds per wall-clock second [-]: 1 = wall-clock pacing, '
            '0 = as fast as possible', 0.0, 1000.0))
        self.declare_parameter('idle_real_time_factor', 1.0, double_descriptor(
            'with real_time_factor 0: while nothing moves (every board idle, every motor '
            'and platform at rest) the ticks are paced at this factor instead of racing '
            '(the same ticks, so the same results; the CPU is spared); 0 = race always',
            0.0, 1000.0))
        self.declare_parameter('odom_twist_window_s', 0.5, double_descriptor(
            'the twist on odom is the mean velocity over this window of simulation time '
            '(0 while the platform is at rest); 0 = the instantaneous velocity [s] (read '
            'at start-up)', 0.0, 100.0, read_only=True))
        self.declare_parameter('motor_model', 'dc', ParameterDescriptor(
            description='what the simulated board drives: dc (voltage-driven DC motors, '
                        'Eq. 10-11) or ideal (ideal speed sources, as in Sec. 7.2) '
                        '(read at start-up)',
            type=ParameterType.PARAMETER_STRING, read_only=True,
            additional_constraints='one of: ' + ', '.join(MOTOR_MODELS)))
        self.declare_parameter('failed_motors', '', ParameterDescriptor(
            description="fault injection: the motors (letters of 'DEF') whose driver "
                        'stage is dead (0 V whatever the board commands); empty = none',
            type=ParameterType.PARAMETER_STRING,
            additional_constraints="letters of 'DEF', e.g. 'E'"))
        self.declare_parameter('initial_pose', [0.0, 0.0, 0.0], ParameterDescriptor(
            description='start pose [x m, y m, psi rad] in odom (read at start-up)',
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=True,
            additional_constraints='3 finite numbers'))
        self.declare_parameter('publish_clock', True, ParameterDescriptor(
            description='publish simulation time on /clock every publish tick, for the '
                        'nodes that run with use_sim_time (read at start-up)',
            type=ParameterType.PARAMETER_BOOL, read_only=True))
        self.declare_parameter('steps_per_cycle', 24, ParameterDescriptor(
            description='integrator steps per revolution of the fastest motor [-] '
                        '(read at start-up)',
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            integer_range=[IntegerRange(from_value=8, to_value=1000, step=1)]))
        self.declare_parameter('frame_prefix', '', ParameterDescriptor(
            description="prefix of the published frame ids and URDF links ('r1/' gives "
                        'r1/odom, r1/base_link) (read at start-up)',
            type=ParameterType.PARAMETER_STRING, read_only=True,
            additional_constraints="empty, or a relative name ending in '/', e.g. 'r1/'"))
        self.declare_parameter('markers_rate_hz', 10.0, double_descriptor(
            'rate of leg_forces/markers (visualization_msgs/MarkerArray: friction and '
            'normal force arrows) [Hz, simulation time], taken from the leg_forces samples '
            '(so at most leg_forces_rate_hz); 0 = off', 0.0, 100.0))
        self.declare_parameter('marker_scale_m_per_n', 0.05, double_descriptor(
            'length of the force arrows per newton [m/N]', 1e-6, 10.0))
        self.declare_parameter('world', '', ParameterDescriptor(
            description='world file (YAML: platforms with name, pose and parameter '
                        'overrides, the workspace rectangle): simulate all of them on one '
                        "clock, each under its name; '' = one platform (read at start-up)",
            type=ParameterType.PARAMETER_STRING, read_only=True,
            additional_constraints='a path, e.g. config/three_robots.yaml'))

    def _frame_prefix(self):
        prefix = self.get_parameter('frame_prefix').value
        if prefix and (not prefix.endswith('/') or prefix.startswith('/')
                       or any(ch.isspace() for ch in prefix)):
            raise ValueError(f"parameter 'frame_prefix' = {prefix!r}: give '' or a relative "
                             "name ending in '/', e.g. 'r1/'")
        return prefix

    @staticmethod
    def _period(rate_hz):
        return 1.0 / rate_hz if rate_hz > 0.0 else 0.0

    def _initial_pose(self):
        pose = list(self.get_parameter('initial_pose').value)
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ValueError(f"parameter 'initial_pose' must be 3 finite numbers "
                             f'[x, y, psi], got {pose!r}')
        return np.array(pose, dtype=float)

    @staticmethod
    def _failed_motor_reason(text):
        if not isinstance(text, str) or any(c not in MOTORS for c in text.upper()):
            return f"parameter 'failed_motors' = {text!r}: give letters of 'DEF' or ''"
        return ''

    def _apply_failed_motors(self, text):
        reason = self._failed_motor_reason(text)
        if reason:
            raise ValueError(reason)
        for p in self._platforms.values():
            for i, name in enumerate(MOTORS):
                p.core.bs.fail_motor(i, name in text.upper())

    def _platform_params(self, params):
        """Return each platform's parameters for node parameters ``params``: {name: Params}."""
        return {name: params.replace(**self._overrides[name]) if self._overrides.get(name)
                else params for name in self._platforms}

    def _on_set_parameters(self, parameters):
        """Validate only (descriptor ranges are checked before); the post-set callback applies."""
        ok, reason, params = check_platform_update(self._params, parameters)
        if ok and params is not self._params and self._overrides:
            try:      # every platform's overrides on top of the new values
                self._platform_params(params)
            except ValueError as exc:
                ok, reason = False, f'with the world file overrides: {exc}'
        if ok:
            ok, reason, _ = check_board_update(self, parameters)
        for p in parameters:
            if not ok:
                break
            if p.name == 'failed_motors':
                reason = self._failed_motor_reason(p.value)
                ok = not reason
            elif p.name.startswith('board.'):
                reason = f'{p.name} is read at start-up (the board is powered up with it)'
                ok = False
            elif isinstance(p.value, float) and not math.isfinite(p.value):
                reason, ok = f'parameter {p.name!r} must be finite', False
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set_parameters(self, parameters):
        """Apply accepted values; the state is kept."""
        ok, _, params = check_platform_update(self._params, parameters)
        names = {p.name: p.value for p in parameters}
        with self._lock:
            if ok and params is not self._params:
                self._params = params
                for name, values in self._platform_params(params).items():
                    self._platforms[name].set_params(values)
                self.get_logger().info('platform parameters updated')
            if names.keys() & set(_RATE_NAMES):
                rates = [names.get(n, self.get_parameter(n).value) for n in _RATE_NAMES]
                for p in self._platforms.values():
                    p.core.set_rates(*rates)
                self._restart = True
            if 'markers_rate_hz' in names:
                for p in self._platforms.values():
                    p.markers_period = self._period(names['markers_rate_hz'])
                    p.markers_due = 0.0
            if 'real_time_factor' in names:
                self._rtf = names['real_time_factor']
                self._restart = True
            if 'idle_real_time_factor' in names:
                self._idle_rtf = names['idle_real_time_factor']
                self._restart = True
            if 'failed_motors' in names:
                self._apply_failed_motors(names['failed_motors'])
                self.get_logger().warning(
                    f'failed motors now: {names["failed_motors"].upper() or "none"}')

    # -- services (executor thread) -----------------------------------------------------
    def _reset_callback(self, name, request, response):
        """Put a platform at rest at (x, y, psi) with its board powered up afresh."""
        pose = np.array([request.x, request.y, request.psi], dtype=float)
        if not np.all(np.isfinite(pose)):
            response.success = False
            response.message = f'pose must be finite, got {pose.tolist()}'
            return response
        platform = self._platforms[name]
        with self._lock:
            try:
                if self._world is None:
                    platform.core.reset(pose)
                else:
                    self._world.reset(name, pose)
            except ValueError as exc:
                response.success, response.message = False, str(exc)
                return response
            platform.was_reset()
            self._restart = True
            t = platform.core.t
        self.get_logger().info(f'{platform.label}reset to pose {pose.tolist()} at '
                               f't = {t:.6f} s')
        response.success = True
        response.message = f'reset to x={pose[0]:g} m, y={pose[1]:g} m, psi={pose[2]:g} rad'
        return response

    def pause_callback(self, request, response):
        """Pause (data=true: simulation time stops) or resume (false) the simulation."""
        with self._lock:
            changed = self._paused != bool(request.data)
            self._paused = bool(request.data)
            self._restart = True
        word = 'paused' if request.data else 'running'
        if changed:
            self.get_logger().info(f'simulation {word}')
        response.success = True
        response.message = word if changed else f'already {word}'
        return response

    # -- the loop (its own thread) ---------------------------------------------------------
    @property
    def _t(self):
        """Simulation time of the clock [s] (lock held)."""
        return self._world.t if self._world is not None else self._any_core().t

    @property
    def _period_s(self):
        return self._world.period if self._world is not None else self._any_core().period

    def _failed(self):
        """Why nothing is simulated ('' while a platform is integrated) (lock held)."""
        failed = [p.core.failed for p in self._platforms.values()]
        if all(failed):
            return failed[0] if len(failed) == 1 else 'every platform is lost: ' + '; '.join(
                f'{name}: {why}' for name, why in zip(self._platforms, failed))
        return ''

    def _step(self):
        """Advance one publish tick (lock held): ``({name: Snapshot}, [WorldEvent])``."""
        for p in self._platforms.values():
            p.apply_inbox()
        if self._world is None:
            return {'': self._any_core().step()}, []
        return self._world.step()

    def _run(self):
        pacer = RealTimePacer(self._rtf, self._period_s)
        idle_pacer = RealTimePacer(self._idle_rtf, self._period_s)
        idle = False            # ticks paced by idle_pacer (rtf 0, nothing moves)
        quiet = False           # nothing moved in the last tick
        report_wall = time.perf_counter()
        report_sim = self.sim_time
        rtf_achieved = math.nan
        while not self._stop.is_set():
            now = time.perf_counter()
            with self._lock:
                if self._restart:
                    self._restart = False
                    pacer.restart(now, self._rtf, self._period_s)
                    idle = False
                paused, failed = self._paused, self._failed()
                t = self._t
                pace_idle = quiet and self._idle_pacing()
            if now - report_wall >= REPORT_PERIOD_S:
                if not paused:
                    rtf_achieved = (t - report_sim) / (now - report_wall)
                self._report(rtf_achieved, paused, pacer.behind_s)
                report_wall, report_sim = now, t
            if paused or failed:
                self._stop.wait(0.02)
                continue
            if pace_idle and not idle:
                idle_pacer.restart(now, self._idle_rtf, self._period_s)
            idle = pace_idle
            wait = idle_pacer.wait(now) if idle else pacer.wait(now)
            if wait > 0.0:
                self._stop.wait(wait)
                continue
            try:
                with self._lock:
                    if self._paused:   # paused since the check above: not one tick more
                        continue
                    snaps, events = self._step()
                    t = self._t
                    # asked only where it changes the pace (rtf 0): not a cost at real time
                    quiet = self._idle_pacing() and all(
                        p.core.quiescent for p in self._platforms.values())
            except Exception as exc:  # noqa: BLE001 -- keep the node up, say why
                for p in self._platforms.values():
                    p.core.failed = f'internal error: {exc!r}'
                self.get_logger().error(f'simulation step failed: {traceback.format_exc()}')
                continue
            pacer.ticked()
            idle_pacer.ticked()
            for p in self._platforms.values():
                if p.core.failed and p.core.failed != p.logged_failure:
                    p.logged_failure = p.core.failed
                    self.get_logger().error(f'{p.label}simulation failed: {p.core.failed}; '
                                            'call ~/reset to continue')
            self._take_events(events)
            try:
                self._publish(snaps, t)
            except Exception as exc:  # noqa: BLE001 -- the context shut down under us
                if self._stop.is_set() or not self.context.ok():
                    return
                self.get_logger().error(f'publishing failed: {exc!r}')
            if self._rtf == 0.0:
                time.sleep(0)   # let the executor thread take the GIL

    def _idle_pacing(self):
        return self._rtf == 0.0 and self._idle_rtf > 0.0

    def _take_events(self, events):
        for event in events:
            self.get_logger().error(f'world: {event.message}')
            self._events = (self._events + [event])[-EVENTS_KEPT:]

    def _publish(self, snaps, t):
        """Publish the platforms' snapshots, then /tf and /clock once (stamp ``t``)."""
        transforms = []
        scale = self.get_parameter('marker_scale_m_per_n').value
        for name, snap in snaps.items():
            p = self._platforms[name]
            tf = p.publish(snap, t if p.core.failed else None, scale)
            if tf is not None:
                transforms.append(tf)
        if transforms:
            self._tf_msg.transforms = transforms
            self._tf_pub.publish(self._tf_msg)
            self._published['/tf'] += 1
        if self._clock_pub is not None:
            self._clock_msg.clock = stamp_from_seconds(t)
            self._clock_pub.publish(self._clock_msg)
            self._published['/clock'] += 1

    def _report(self, rtf, paused, behind_s):
        """Log the achieved real-time factor and publish /diagnostics (1 Hz wall)."""
        with self._lock:
            t, failed = self._t, self._failed()
            platforms = {name: p.diagnostic_values() for name, p in self._platforms.items()}
            lost = {name: p.core.failed for name, p in self._platforms.items() if p.core.failed}
            events = list(self._events)
        target = self._rtf
        if failed:
            level, text = DiagnosticStatus.ERROR, f'simulation failed: {failed}'
        elif paused:
            level, text = DiagnosticStatus.OK, 'paused'
        elif target > 0 and not rtf >= 0.9 * target:
            level, text = DiagnosticStatus.WARN, (
                f'behind the wall clock: real-time factor {rtf:.3f} of {target:g}; '
                f'{behind_s:.3f} s behind in all (no tick skipped)')
        else:
            level, text = DiagnosticStatus.OK, 'running'
        rtf_text = 'nan' if math.isnan(rtf) else f'{rtf:.4f}'
        if not paused:   # the figures are on /diagnostics; a terminal sees changes only
            self.get_logger().debug(
                f'sim time {t:.3f} s, real-time factor {rtf_text} (target '
                f'{"max" if target == 0 else f"{target:g}"})')
        if (level, paused) != self._logged_state:   # running, paused, behind, failed
            self._logged_state = (level, paused)
            self.get_logger().info(f'{text} (sim time {t:.3f} s)')
        values = [KeyValue(key='real_time_factor', value=rtf_text if not paused else '0'),
                  KeyValue(key='target_real_time_factor', value=f'{target:g}'),
                  KeyValue(key='behind_wall_clock_s', value=f'{behind_s:.6f}'),
                  KeyValue(key='sim_time_s', value=f'{t:.6f}'),
                  KeyValue(key='paused', value=str(paused).lower())]
        values += [KeyValue(key=f'published {topic}', value=str(n))
                   for topic, n in self._published.items()]
        statuses = []
        if self._world is None:
            values += platforms['']
        else:
            values += [KeyValue(key='platforms', value=' '.join(self._platforms)),
                       KeyValue(key='world_events', value=str(len(events)))]
            values += [KeyValue(key=f'event {e.t:.6f} s', value=e.message) for e in events]
            if events and level == DiagnosticStatus.OK:
                level, text = DiagnosticStatus.WARN, f'{text}; last event: {events[-1].message}'
            for name, kvs in platforms.items():
                statuses.append(DiagnosticStatus(
                    level=DiagnosticStatus.ERROR if name in lost else DiagnosticStatus.OK,
                    name=f'{self.get_name()}: {name}',
                    message=f'lost: {lost[name]}' if name in lost else 'simulated',
                    hardware_id=f'vibrobot_simulator/{name}', values=kvs))
        status = DiagnosticStatus(level=level, name=f'{self.get_name()}: simulation',
                                  message=text, hardware_id='vibrobot_simulator',
                                  values=values)
        msg = DiagnosticArray(status=[status] + statuses)
        msg.header.stamp = stamp_from_seconds(t)
        try:
            self._diag_pub.publish(msg)
            self._published['/diagnostics'] += 1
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
            return self._t

    @property
    def core(self):
        """The :class:`SimulatorCore` (of the first platform in a world; take the lock)."""
        return self._any_core()

    @property
    def world(self):
        """The :class:`~vibrobot_ros.world.World`, or None for one platform."""
        return self._world

    @property
    def rejected_commands(self):
        """Host messages refused so far, every platform's."""
        with self._lock:
            return sum(p.rejected for p in self._platforms.values())


def main(args=None):
    """Run the simulator node until SIGINT/SIGTERM; return the exit status."""
    return run_until_signal(SimulatorNode, 'simulator', args=args)


if __name__ == '__main__':
    raise SystemExit(main())
