"""
Planner node: path segments and step requests to step programs for the motor board.

``ros2 run vibrobot_ros planner`` (console script ``vibrobot-planner``)::

    vibrobot-planner --ros-args --params-file config/platform.yaml

A thin adapter over the ROS-free planning core: :func:`~vibrobot_ros.planning.
plan_path` (segments to primitives and motor speeds with the paper's
Newton-Raphson inverse omega = f^-1(step), Sec. 8),
:func:`~vibrobot_ros.planning.programs.program_for_path` (whole revolutions
per block, with each block's synchronous start and stop counted by the
board's own firmware run on the physics core,
:class:`~vibrobot_ros.planning.block_model.BlockModel`) and
:class:`~vibrobot_ros.planning.progress.ProgramTracker`.  The whole path goes
to the board as one program; the board runs it on its own clock, so a late
message on a busy host shifts when the path runs, never what it does.

Interfaces (relative names):

- action server ``follow_path`` (vibrobot_interfaces/action/FollowPath): goal
  = segments (each in the body frame of the pose where it starts) and an
  optional ``max_step``; feedback = segment, revolutions done / planned and
  the pose from ``odom``; result = success, the final pose at rest, its
  error to the target, the pose at rest after each segment, and the notes
  (re-planned steps, or why it failed).  ``success`` is true only when the
  program ran to its end and the final pose is within ``goal_tolerance_m``
  and ``goal_tolerance_rad`` of the target.  One goal at a time: a new goal
  or a ``cmd_step`` preempts the running one (aborted, saying so); a cancel
  stops the board (the motors coast) and the goal ends cancelled once the
  board is idle.  A board fault (phase lock, watchdog, overspeed, stall)
  ends the goal with ``success: false`` and the board's reason.
- subscribes ``cmd_step`` (vibrobot_interfaces/StepCommand): ``cycles``
  steps of ``step`` (body frame) along the matching primitive, as one block;
  other directions are refused with the reason; ``cycles`` 0 stops.
- calls the driver's ``load_program`` (vibrobot_interfaces/srv/LoadProgram);
  subscribes ``board/status`` (the board's progress) and ``odom``.  A request
  that gets no answer within ``LOAD_ANSWER_S`` while the board does not report
  the program is sent again (the driver answers a repeat without sending it
  twice), ``LOAD_TRIES`` times in all; a driver that never answers, or a
  board that does not report a program the driver took, ends the goal with
  ``success: false`` and the reason, never a goal that waits forever.

Parameters: the platform keys and ``board.<name>`` settings (the block model
runs the same board as the simulator), ``motor_model`` (dc or ideal, as the
simulator's), ``speed_margin`` (the planner's highest speed below omega_tip /
omega_hop: the board's margin plus headroom for the speed loop),
``goal_tolerance_m``, ``goal_tolerance_rad``, ``direction_tolerance``
(cmd_step), ``path_tolerance`` (how far a decomposed direction may stray
from its line, as a fraction of the segment's length).
"""

import math
import random
import time

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, PathSegment, StepCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram

from .board_messages import program_to_msg, status_from_msg
from .common import (
    check_board_update, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, InputGuard,
    run_until_signal, seconds_of, yaw_of,
)
from ..planning import plan_path, plan_step_command, pose_error, Segment
from ..planning.block_model import BlockModel
from ..planning.limits import check_path_length, check_plan_size, MAX_PATH_LENGTH_M
from ..planning.programs import program_for_path, program_for_steps, segment_targets
from ..planning.progress import ProgramTracker, TrackedPose

__all__ = ['PLANNER_SPEED_MARGIN', 'PlannerNode', 'main']

#: Default speed margin: the board's 3 % plus 1 % of headroom, so the speed loop is not
#: held at its voltage cap at the planner's fastest speed.
PLANNER_SPEED_MARGIN = 0.04
#: No board/status for this long [s, wall clock] while a program runs: the board is gone.
STATUS_TIMEOUT_S = 5.0
#: After PROGRAM_DONE, wait at most this long [s, wall clock] for a pose at rest.
REST_TIMEOUT_S = 3.0
#: Wall time a goal waits for the driver's load_program service to be discovered [s].
LOAD_PROGRAM_WAIT_S = 15.0
#: A load_program request unanswered for this long [s, wall clock], with the board not
#: reporting the program either, is sent again (a request lost while discovery of the
#: client was still under way on a loaded host: the service showed ready, the request
#: never reached the driver), at most LOAD_TRIES times in all; then the goal fails.
LOAD_ANSWER_S = 5.0
LOAD_TRIES = 3
#: The driver took the program but the board has not reported it for this long [s, wall].
BOARD_ACCEPT_S = 10.0
_KINDS = {PathSegment.TRANSLATE: 'translate', PathSegment.ROTATE: 'rotate'}
_SETTINGS = ('speed_margin', 'goal_tolerance_m', 'goal_tolerance_rad', 'direction_tolerance',
             'path_tolerance', 'max_path_length_m')


class _Job:
    """One program on its way: its tracker, goal (or None for cmd_step), and outcome."""

    def __init__(self, tracker, goal_handle, targets):
        self.tracker = tracker
        self.goal_handle = goal_handle
        self.targets = targets
        self.future = Future()
        self.ended = ''            # 'preempted' / 'cancelled' / a failure
        self.last_status_wall = time.monotonic()
        self.done_wall = None
        self.request = None        # the LoadProgram request and when it was last sent
        self.sent_wall = None
        self.tries = 0
        self.answer_wall = None    # when the driver answered (accepted)


class PlannerNode(Node):
    """ROS 2 adapter of the planning core (see the module docstring)."""

    def __init__(self, node_name='planner', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self._declare_parameters()
        self._settings = {name: self.get_parameter(name).value for name in _SETTINGS}
        self._model = self._make_model()
        self._program_id = random.randrange(1, 2 ** 31)
        self._job = None
        self._pose = None           # newest TrackedPose from odom

        self._load = self.create_client(LoadProgram, 'load_program')
        self._status_sub = self._odom_sub = None   # subscribed only while there is work
        self._idle_since = time.monotonic()
        self._preparing = 0           # goals and cmd_steps being planned (no job yet)
        # raw, decoded by the guard: input that does not decode is refused and counted
        # (/diagnostics 'planner: inputs'), never raised inside the executor
        self._inputs = InputGuard(self)
        self._step_sub = self._inputs.subscribe(StepCommand, 'cmd_step',
                                                self.cmd_step_callback, DEFAULT_QOS)
        self._action = ActionServer(
            self, FollowPath, 'follow_path', execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT,
            handle_accepted_callback=self._accepted, cancel_callback=self._cancel)
        # the guards are wall-clock guards: on the steady clock, not the node's, which under
        # use_sim_time stands still when /clock does (a simulator gone, a starved process)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(0.5, self._watch, clock=self._wall)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.get_logger().info('planner ready: follow_path, cmd_step')

    # -- parameters --------------------------------------------------------------------
    def _declare_parameters(self):
        self.declare_parameter('speed_margin', PLANNER_SPEED_MARGIN, double_descriptor(
            'the fastest step runs this fraction below omega_tip / omega_hop [-] (at least '
            "the board's margin)", 0.0, 0.5))
        self.declare_parameter('goal_tolerance_m', 2e-6, double_descriptor(
            'a goal succeeds when its final position is this close to the target [m]',
            0.0, 1.0))
        self.declare_parameter('goal_tolerance_rad', 2e-4, double_descriptor(
            'a goal succeeds when its final heading is this close to the target [rad]',
            0.0, math.pi))
        self.declare_parameter('direction_tolerance', 0.01, double_descriptor(
            'cmd_step: how close a step direction must be to a primitive [rad]', 0.0, 0.5))
        self.declare_parameter('path_tolerance', 0.05, double_descriptor(
            'a direction between two primitives alternates them; the path may stray from '
            "the straight line by this fraction of the segment's length (fewer, longer "
            'blocks when larger) [-]', 0.0, 1.0))
        self.declare_parameter('max_path_length_m', MAX_PATH_LENGTH_M, double_descriptor(
            'a goal whose translations add up to more than this is refused with the time it '
            'would take [m]', 0.0, 1e3))
        self.declare_parameter('motor_model', 'dc', ParameterDescriptor(
            description="the simulator's motor model the block model runs: dc or ideal "
                        '(read at start-up)', type=ParameterType.PARAMETER_STRING,
            read_only=True, additional_constraints='one of: dc, ideal'))
        model = self.get_parameter('motor_model').value
        if model not in ('dc', 'ideal'):
            raise ValueError(f"parameter 'motor_model' = {model!r} is not one of dc, ideal")

    def _make_model(self):
        return BlockModel(self._params, self._board_config,
                          self.get_parameter('motor_model').value)

    def _on_set_parameters(self, parameters):
        ok, reason, _ = check_platform_update(self._params, parameters)
        if ok:
            ok, reason, _ = check_board_update(self, parameters)
        for p in parameters:
            if ok and p.name == 'speed_margin' and p.value < self._board_config.speed_margin:
                ok, reason = False, (f"speed_margin {p.value:g} is below the board's "
                                     f'{self._board_config.speed_margin:g}')
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set_parameters(self, parameters):
        ok, _, params = check_platform_update(self._params, parameters)
        if ok and params is not None:
            self._params = params
        ok, _, config = check_board_update(self, parameters)
        if ok and config is not None:
            self._board_config = config
        self._settings = {name: self.get_parameter(name).value for name in _SETTINGS}
        if any(p.name in self._params.as_dict() or p.name.startswith('board.')
               for p in parameters):
            self._model = self._make_model()

    # -- inputs ------------------------------------------------------------------------
    def _listen(self):
        """
        Subscribe ``board/status`` and ``odom`` (idle, the planner listens to nothing).

        The simulator publishes odom at 50 Hz and the board its status at 10 Hz;
        an rclpy node that wakes for each of them costs ~1 ms a wakeup, so a
        planner with nothing to do stays deaf.
        """
        if self._status_sub is None:
            self._pose = None
            self._status_sub = self._inputs.subscribe(BoardStatus, 'board/status',
                                                      self.board_status_callback, 100)
            self._odom_sub = self._inputs.subscribe(Odometry, 'odom', self.odom_callback,
                                                    DEFAULT_QOS)

    def _unlisten(self):
        if self._status_sub is not None:
            self.destroy_subscription(self._status_sub)
            self.destroy_subscription(self._odom_sub)
            self._status_sub = self._odom_sub = None

    async def _sleep(self, seconds):
        done = Future()
        timer = self.create_timer(seconds, lambda: done.done() or done.set_result(True),
                                  clock=self._wall)
        await done
        self.destroy_timer(timer)

    async def _start_pose(self, timeout=5.0):
        """Listen, and wait until the board's status is matched and odom has a pose."""
        self._listen()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._status_sub.get_publisher_count() > 0 and self._pose is not None:
                return self._pose.pose
            await self._sleep(0.02)
        if self._status_sub.get_publisher_count() == 0:
            raise RuntimeError(f'no board/status publisher (simulator or hardware bridge) '
                               f'after {timeout:g} s')
        self.get_logger().warning('no pose on odom: open loop from (0, 0, 0); the result '
                                  'cannot measure the error')
        return (0.0, 0.0, 0.0)

    def odom_callback(self, msg):
        """Keep the newest pose; it also ends jobs waiting for the platform at rest."""
        psi = yaw_of(msg.pose.pose.orientation)
        p = msg.pose.pose.position
        tw = msg.twist.twist
        self._pose = TrackedPose(seconds_of(msg.header.stamp), (p.x, p.y, psi),
                                 (math.hypot(tw.linear.x, tw.linear.y), abs(tw.angular.z)))
        job = self._job
        if job is not None:
            job.tracker.pose(self._pose)
            self._check(job)

    def board_status_callback(self, msg):
        """Follow the board's progress; feedback for the goal."""
        job = self._job
        if job is None:
            return
        report = status_from_msg(msg)
        job.last_status_wall = time.monotonic()
        tracker = job.tracker
        tracker.status(report)
        if job.goal_handle is not None and tracker.accepted and report.event == 0:
            self._feedback(job)
        self._check(job)

    def cmd_step_callback(self, msg):
        """Run ``cycles`` steps of a primitive as one block (cycles 0: stop)."""
        if msg.cycles == 0:
            self._preempt('stopped by cmd_step')
            self._send(StepProgram(program_id=self._next_id()))
            return
        self.executor.create_task(self._step_job(msg))

    async def _step_job(self, msg):
        self._preparing += 1
        try:
            start = await self._start_pose()
            block = plan_step_command(self._params, msg.step.linear.x, msg.step.linear.y,
                                      msg.step.angular.z, int(msg.cycles),
                                      self._settings['speed_margin'],
                                      self._settings['direction_tolerance'])
            if msg.step.linear.z or msg.step.angular.x or msg.step.angular.y:
                raise ValueError('step.linear.z, angular.x, angular.y must be 0')
            path = program_for_steps(block, self._model, start, self._next_id())
        except (ValueError, RuntimeError) as exc:
            self.get_logger().warning(f'refused cmd_step: {exc}')
            return
        finally:
            self._preparing -= 1
        self._preempt('preempted by cmd_step')
        self._start(path, None, [path.segments[0].target])

    # -- goals -------------------------------------------------------------------------
    def _accepted(self, goal_handle):
        self._preempt('preempted by a new goal')
        goal_handle.execute()

    def _cancel(self, goal_handle):
        job = self._job
        if job is not None and job.goal_handle is goal_handle:
            job.ended = 'cancelled'
            self._send(StepProgram(program_id=self._next_id()))   # an empty program: stop
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle):
        goal = goal_handle.request
        start = (0.0, 0.0, 0.0)
        self._preparing += 1
        try:
            segments = [Segment(_KINDS.get(s.kind, f'unknown kind {s.kind}'), s.distance,
                                s.direction, s.angle, s.step_size) for s in goal.segments]
            margin = self._settings['speed_margin']
            check_path_length(self._params, segments, margin,
                              self._settings['max_path_length_m'], 'max_path_length_m',
                              'goal')
            start = await self._start_pose()
            plan = plan_path(self._params, segments, max_step=goal.max_step, margin=margin,
                             lateral_fraction=self._settings['path_tolerance'])
            check_plan_size(self._params, segments, plan, margin, 'goal')
            path = program_for_path(plan, self._model, start, self._next_id())
        except (ValueError, RuntimeError) as exc:
            goal_handle.abort()
            return self._result(None, start, [], f'cannot plan the path: {exc}')
        finally:
            self._preparing -= 1
        if not path.program.blocks:
            goal_handle.succeed()
            return self._result(None, start, [], 'nothing to do: ' + '; '.join(path.notes))
        job = self._start(path, goal_handle, segment_targets(plan.segments, start))
        if job is None:
            goal_handle.abort()
            return self._result(None, start, [], 'the driver did not take the program')
        await job.future
        return self._finish(job)

    def _start(self, path, goal_handle, targets):
        tracker = ProgramTracker(path)
        job = _Job(tracker, goal_handle, targets)
        self._job = job
        self.get_logger().info(
            f'program {path.program.program_id}: {len(path.program.blocks)} blocks, '
            f'{path.revolutions} revolutions' + ''.join(f'; {n}' for n in path.notes))
        if not self._driver_ready():
            self._job = None
            return None
        job.request = LoadProgram.Request(program=program_to_msg(path.program))
        self._try_load(job)
        return job

    def _try_load(self, job):
        job.tries += 1
        job.sent_wall = time.monotonic()
        future = self._load.call_async(job.request)
        future.add_done_callback(lambda f, job=job: self._loaded(job, f))

    def _loaded(self, job, future):
        response = future.result()
        if response is None:
            return
        if not response.accepted:
            job.ended = f'the driver refused the program: {response.message}'
            self._end(job)
        elif job.answer_wall is None:
            job.answer_wall = time.monotonic()

    def _send(self, program_msg):
        """Give the driver a program (a stop); return the service future (None: no driver)."""
        if not self._driver_ready():
            return None
        return self._load.call_async(LoadProgram.Request(program=program_msg))

    def _driver_ready(self):
        """Wait for the driver's load_program service; False (logged) if it does not come."""
        # 15 s: a goal sent as the suite comes up can arrive before discovery has found
        # the driver's service; on a machine with both cores busy that took over 5 s
        if self._load.wait_for_service(timeout_sec=LOAD_PROGRAM_WAIT_S):
            return True
        self.get_logger().error("no driver: service 'load_program' not available")
        return False

    def _next_id(self):
        self._program_id = self._program_id % (2 ** 32 - 1) + 1
        return self._program_id

    def _preempt(self, why):
        job = self._job
        if job is not None and not job.future.done():
            job.ended = why
            self._end(job)

    def _end(self, job):
        if self._job is job:
            self._job = None
            self._idle_since = time.monotonic()
        if not job.future.done():
            job.future.set_result(True)

    def _check(self, job):
        tracker = job.tracker
        if tracker.complete or (tracker.finished and job.ended == 'cancelled'):
            self._end(job)
        elif tracker.finished and job.done_wall is None:
            job.done_wall = time.monotonic()

    def _watch(self):
        """Wall-clock guards: a board that went silent, a pose at rest that never comes."""
        job = self._job
        now = time.monotonic()
        if job is None:
            if (self._status_sub is not None and not self._preparing
                    and now - self._idle_since > 2.0):
                self._unlisten()
            return
        if not job.tracker.accepted and not job.ended and self._load_lost(job, now):
            self._end(job)
        elif not job.tracker.finished and now - job.last_status_wall > STATUS_TIMEOUT_S:
            job.ended = f'no board/status for {STATUS_TIMEOUT_S:g} s: board or simulator gone'
            self._end(job)
        elif job.done_wall is not None and now - job.done_wall > REST_TIMEOUT_S:
            self._end(job)   # finished, but no pose at rest: the result says so

    def _load_lost(self, job, now):
        """Send a program the board has not reported again, or say the goal failed (True)."""
        program_id = job.request.program.program_id
        if job.answer_wall is not None:
            if now - job.answer_wall > BOARD_ACCEPT_S:
                job.ended = (f'the driver took program {program_id} but the board did not '
                             f'report it within {BOARD_ACCEPT_S:g} s')
                return True
            return False
        if now - job.sent_wall <= LOAD_ANSWER_S:
            return False
        if job.tries >= LOAD_TRIES:
            job.ended = (f'the driver did not answer load_program for program {program_id} '
                         f'({job.tries} tries, {LOAD_ANSWER_S:g} s each)')
            return True
        self.get_logger().warning(
            f'no answer to load_program for program {program_id} in {LOAD_ANSWER_S:g} s '
            f'and the board does not report it: sending it again (try {job.tries + 1} of '
            f'{LOAD_TRIES})')
        self._try_load(job)
        return False

    def _feedback(self, job):
        tracker = job.tracker
        fb = FollowPath.Feedback()
        fb.segment_index = tracker.segment_index
        fb.cycles_done = tracker.revolutions_done
        fb.cycles_total = tracker.revolutions_total   # grows when corrections add blocks
        if self._pose is not None:
            fb.x, fb.y, fb.psi = self._pose.pose
        job.goal_handle.publish_feedback(fb)

    def _finish(self, job):
        tracker, handle = job.tracker, job.goal_handle
        ends = [tracker.segment_end.get(s.index) for s in tracker.path.segments]
        final = tracker.final or (tracker.latest if tracker.failed or job.ended else None)
        message = job.ended or tracker.failed
        if not message:
            message = 'done' if final is not None else 'done, but no pose at rest on odom'
        notes = '; '.join(tracker.path.notes)
        result = self._result(final, job.targets[-1] if job.targets else None, ends,
                              message + (f' ({notes})' if notes else ''))
        if job.ended == 'cancelled' and handle.is_cancel_requested:
            handle.canceled()
        elif job.ended or tracker.failed:
            handle.abort()
        else:
            result.success = (final is not None and result.error_m <= self._settings[
                'goal_tolerance_m'] and result.error_rad <= self._settings['goal_tolerance_rad'])
            if not result.success and final is not None:
                result.message = (f'ended {result.error_m * 1e6:.3f} µm / '
                                  f'{result.error_rad * 1e3:.4f} mrad from the target: beyond '
                                  f'goal_tolerance_m {self._settings["goal_tolerance_m"]:g} m '
                                  f'/ goal_tolerance_rad '
                                  f'{self._settings["goal_tolerance_rad"]:g} rad; ' +
                                  result.message)
            handle.succeed()
        self.get_logger().info(f'goal ended: {result.message}')
        return result

    @staticmethod
    def _result(final, target, ends, message):
        result = FollowPath.Result()
        result.message = message
        nan = float('nan')
        result.error_m = result.error_rad = nan
        if final is not None:
            result.x, result.y, result.psi = final.pose
            if target is not None:
                result.error_m = pose_error('translate', final.pose, target)
                result.error_rad = pose_error('rotate', final.pose, target)
        result.segment_x = [e.pose[0] if e else nan for e in ends]
        result.segment_y = [e.pose[1] if e else nan for e in ends]
        result.segment_psi = [e.pose[2] if e else nan for e in ends]
        return result

    def stop_board(self):
        """Stop what the planner runs (on shutdown): an empty program to the driver."""
        if self._job is not None and self._load.service_is_ready():
            self._load.call_async(LoadProgram.Request(
                program=StepProgram(program_id=self._next_id())))


def _stop(node):
    node.stop_board()


def main(args=None):
    """Run the planner until SIGINT/SIGTERM (then stop its program); return the exit status."""
    return run_until_signal(PlannerNode, 'planner', on_stop=_stop, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
