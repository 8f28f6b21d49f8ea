"""
Velocity node: ``cmd_vel`` (geometry_msgs/Twist) drives the platform, as teleop and nav2 expect.

``ros2 run vibrobot_ros velocity`` (console script ``vibrobot-velocity``)::

    vibrobot-velocity --ros-args --params-file config/platform.yaml

A thin adapter over :class:`~vibrobot_ros.planning.velocity_control.VelocityController`
(and :mod:`vibrobot_ros.planning.velocity`): body-frame twists (linear.x,
linear.y [m/s], angular.z [rad/s]; REP-103) become motions of the motor board,
which runs them on its own clock:

- along a primitive (within ``direction_tolerance``) or a pure rotation: the
  motor speed whose mean velocity v(omega) = x_total(omega) omega / (2 pi)
  (Eq. 38 / 39) is the command, as an open-ended block (``motor_command``,
  OMEGA) that the board holds until the next command; with ``close_loop``
  the speed also makes up the gap between the integrated command and the
  pose on ``odom`` (the synchronous start, the spin-up) over
  ``gap_time_constant_s``;
- any other direction, or translation with rotation: time-shared between the
  two adjacent primitives and the rotation, one step program (``load_program``)
  per window of ``window_s``: the mean velocity over each window is the
  command.  Each block costs the board a synchronous start and a coast to
  rest (~0.34 s), hence windows of seconds; within one the path strays from
  the straight line by at most |v| window_s sin(a1) sin(a2) / sin(60 deg)
  (0.289 |v| window_s midway between primitives, ``/diagnostics`` gives it),
  and is back on it at the window's end;
- a command above what the platform can do (v_max along a primitive: 137 um/s
  and 18 mrad/s for Table 2 at the 4 % ``speed_margin``; 0.34 mm/s at omega_tip
  itself) is scaled down, with a throttled warning and a ``/diagnostics`` entry
  naming the limit;
- a zero twist stops the motors at once, and so does no ``cmd_vel`` for
  ``cmd_vel_timeout_s`` (checked on every pose on odom: within the timeout
  plus one odom period, 20 ms);
- refused, with a throttled warning giving the reason and the motion in force
  kept: non-finite fields, nonzero linear.z / angular.x / angular.y.

Clock.  Every time here is the stamp of ``odom`` (simulation time in the
simulator, the pose sensor's with the hardware bridge), so the setpoints are
chosen on simulation time whatever the host's load; no motion starts before
the first pose.  The only wall-clock timers re-send the speed setpoint in
force (every 0.2 s, for the driver's wall-clock watchdog, while odom is
fresh) and publish ``/diagnostics`` (1 Hz).

Precedence with ``follow_path``: a goal in progress takes precedence.  While
the planner's action status (``follow_path/_action/status``, what every action
client reads) shows a goal accepted, executing or canceling, or
``board/status`` shows a program this node did not send (a ``cmd_step``'s),
``cmd_vel`` is ignored with a throttled warning.  A goal that is accepted while
``cmd_vel`` drives replaces the motion on the board (its program aborts the
block): this node lets go at once, without a stop, until the goal has ended
and the board is idle again.  The goal's status comes before its program
reaches the board (the planner plans first), and this node takes goal and
board news before any cmd_vel that arrived with them: only a cmd_vel that
reaches this node before the goal's status does can still replace the goal's
program (the goal then fails, saying so).  A planner that is gone (no
publisher of the status) holds nothing.

Interfaces (relative names): subscribes ``cmd_vel`` (geometry_msgs/Twist),
``odom`` (nav_msgs/Odometry), ``board/status``, ``follow_path/_action/status``;
publishes ``motor_command`` (to the driver) and ``/diagnostics``; calls the
driver's ``load_program``.
"""

import random
import time

from action_msgs.msg import GoalStatus, GoalStatusArray
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.qos import (
    HistoryPolicy, qos_profile_action_status_default, QoSProfile, ReliabilityPolicy,
)
from vibrobot_interfaces.msg import BoardStatus, MotorCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram

from .board_messages import program_to_msg, status_from_msg
from .common import (
    check_board_update, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, run_until_signal,
    seconds_of, yaw_of,
)
from ..board.program import Program
from ..board.status import EV_STOPPED, ST_COAST, ST_IDLE, ST_RUN, ST_SYNC
from ..planning.velocity_control import VelocityController

__all__ = ['VelocityNode', 'main']

#: Default speed margin: the planner's (the board's 3 % plus 1 % of headroom).
VELOCITY_SPEED_MARGIN = 0.04
KEEP_ALIVE_S = 0.2            # wall: re-send the speed setpoint in force this often ...
ODOM_FRESH_S = 1.0            # ... while odom came within this long
HANDSHAKE_S = 0.5             # wall: longest wait for the board to leave a speed command
_GOAL_STATUS = 'follow_path/_action/status'
_ACTIVE_GOAL = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING,
                GoalStatus.STATUS_CANCELING)
_SETTINGS = ('speed_margin', 'window_s', 'cmd_vel_timeout_s', 'control_period_s',
             'gap_time_constant_s', 'direction_tolerance', 'close_loop')


class VelocityNode(Node):
    """ROS 2 adapter of the velocity controller (see the module docstring)."""

    def __init__(self, node_name='velocity', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self._declare_parameters()
        self._controller = self._make_controller()
        self._program_id = random.randrange(1, 2 ** 31)
        self._mine = set()           # ids of the programs this node sent
        self._foreign = False        # the board runs a program this node did not send
        self._goal_active = False    # the planner has a follow_path goal in progress
        self._board_state = None
        self._program_live = False   # one of this node's programs may be on the board
        self._speed_live = False     # a speed command of this node may be on the board
        self._speed_stopping = False  # its stop is sent, the board has not reported it yet
        self._pending = None         # (program msg, wall time) waiting for the speed stop
        self._odom_wall = None
        self._last_refusal = ''

        self._command_pub = self.create_publisher(MotorCommand, 'motor_command', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._load = self.create_client(LoadProgram, 'load_program')
        # who holds the board, before cmd_vel: the executor takes ready subscriptions in the
        # order they were made, so a goal's news is handled before a cmd_vel that came with it
        self.create_subscription(GoalStatusArray, _GOAL_STATUS,
                                 self.goal_status_callback, qos_profile_action_status_default)
        self.create_subscription(BoardStatus, 'board/status', self.board_status_callback, 100)
        self.create_subscription(Twist, 'cmd_vel', self.cmd_vel_callback, DEFAULT_QOS)
        # keep last 1: a node that fell behind takes the newest pose, not a backlog
        self.create_subscription(Odometry, 'odom', self.odom_callback, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(KEEP_ALIVE_S, self._keep_alive)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        c = self._controller
        self.get_logger().info(
            f'velocity ready: cmd_vel up to {c.v_max["translation"] * 1e6:.1f} um/s along a '
            f'primitive and {c.v_max["rotation"] * 1e3:.2f} mrad/s, time-shared over '
            f'{c.window:g} s windows otherwise')

    # -- parameters --------------------------------------------------------------------
    def _declare_parameters(self):
        self.declare_parameter('speed_margin', VELOCITY_SPEED_MARGIN, double_descriptor(
            'the fastest motor speed runs this fraction below omega_tip / omega_hop [-] '
            "(at least the board's margin)", 0.0, 0.5))
        self.declare_parameter('window_s', 2.0, double_descriptor(
            'time-shared commands: one program per window; the mean velocity over each '
            'window is the command (each block costs ~0.34 s of synchronous start and '
            'stop) [s, odom time]', 0.5, 60.0))
        self.declare_parameter('cmd_vel_timeout_s', 0.5, double_descriptor(
            'no cmd_vel for this long stops the motors [s, odom time]', 0.05, 60.0))
        self.declare_parameter('control_period_s', 0.1, double_descriptor(
            'speed mode: the motor speed is re-chosen this often [s, odom time]', 0.02, 1.0))
        self.declare_parameter('gap_time_constant_s', 1.0, double_descriptor(
            'close_loop: the gap between the integrated command and odom is made up over '
            'this time [s]', 0.1, 100.0))
        self.declare_parameter('direction_tolerance', 0.01, double_descriptor(
            'a translation this close to a primitive direction runs along it [rad]',
            0.0, 0.5))
        self.declare_parameter('close_loop', True, ParameterDescriptor(
            description='make up the gap between the integrated command and the pose on '
                        'odom (false: open loop, the model alone)',
            type=ParameterType.PARAMETER_BOOL))

    def _settings(self):
        return {name: self.get_parameter(name).value for name in _SETTINGS}

    def _make_controller(self):
        s = self._settings()
        if s['speed_margin'] < self._board_config.speed_margin:
            raise ValueError(f"parameter 'speed_margin' = {s['speed_margin']:g} is below the "
                             f"board's {self._board_config.speed_margin:g}")
        return VelocityController(
            self._params, s['speed_margin'], s['window_s'], s['cmd_vel_timeout_s'],
            s['control_period_s'], s['gap_time_constant_s'], s['direction_tolerance'],
            s['close_loop'])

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
        old = self._controller
        self._apply(old.stop('parameters changed'))
        self._controller = self._make_controller()
        self._controller.t, self._controller.pose = old.t, old.pose

    # -- inputs ------------------------------------------------------------------------
    def cmd_vel_callback(self, msg):
        """Turn a twist into a motion of the board (or refuse it with the reason)."""
        if self._goal_active and not self.count_publishers(_GOAL_STATUS):
            self._goal_active = False          # the planner is gone with its goal
        if self._foreign or self._goal_active:
            self._refuse('a follow_path goal (or cmd_step) runs on the board and takes '
                         'precedence; cmd_vel ignored until it ends')
            return
        lin, ang = msg.linear, msg.angular
        try:
            actions = self._controller.command((lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z))
        except ValueError as exc:
            self._refuse(str(exc))
            return
        if self._controller.limit:
            self.get_logger().warning(self._controller.limit, throttle_duration_sec=2.0)
        self._apply(actions)

    def odom_callback(self, msg):
        """Take the clock and the pose of odom; run what is due."""
        self._odom_wall = time.monotonic()
        p = msg.pose.pose.position
        actions = self._controller.update(seconds_of(msg.header.stamp),
                                          (p.x, p.y, yaw_of(msg.pose.pose.orientation)))
        self._apply(actions)

    def board_status_callback(self, msg):
        """Notice programs of others (precedence) and the end of a speed command."""
        report = status_from_msg(msg)
        self._board_state = report.state
        busy = report.state in (ST_SYNC, ST_RUN, ST_COAST)
        foreign = report.program_id != 0 and report.program_id not in self._mine and busy
        if foreign and not self._foreign:
            self._stand_down(f'program {report.program_id} (a follow_path goal or cmd_step) '
                             'took the board over')
        self._foreign = foreign
        if (self._speed_stopping and report.program_id == 0
                and (report.event == EV_STOPPED or report.state in (ST_IDLE, ST_COAST))):
            self._speed_stopping = False
            if self._pending is not None:
                self._send_program(self._pending[0])

    def goal_status_callback(self, msg):
        """Stand down while the planner has a follow_path goal in progress."""
        active = any(g.status in _ACTIVE_GOAL for g in msg.status_list)
        if active and not self._goal_active:
            self._stand_down('a follow_path goal was accepted')
        self._goal_active = active

    def _stand_down(self, why):
        """Let go of the board without a stop: a goal's program replaces the motion."""
        if self._controller.mode != 'idle':
            self.get_logger().warning(f'{why}: cmd_vel stands down until it ends')
        self._controller.yield_motion()
        self._speed_live = self._program_live = self._speed_stopping = False
        self._pending = None

    # -- outputs -------------------------------------------------------------------------
    def _apply(self, actions):
        for action in actions:
            if action.kind == 'stop':
                self._stop_board(action.note)
            elif action.kind == 'speeds':
                self._pending = None
                self._publish_speeds(action.payload)
            elif action.kind == 'program':
                plan = action.payload
                if not plan.blocks:
                    continue       # nothing worth a block this window
                msg = program_to_msg(Program(plan.blocks, self._next_id()))
                if self._speed_live or self._speed_stopping:
                    # a speed command still holds the board: its stop goes on another
                    # topic, so the program waits for the board to report the stop
                    self._pending = (msg, time.monotonic())
                else:
                    self._send_program(msg)

    def _publish_speeds(self, omegas):
        self._command_pub.publish(MotorCommand(mode=MotorCommand.OMEGA,
                                               value=[float(w) for w in omegas]))
        self._speed_live = True
        self._speed_stopping = False
        self._program_live = False

    def _send_program(self, msg):
        self._pending = None
        if not self._load.service_is_ready():
            self._refuse("no driver: service 'load_program' not available")
            return
        self._mine.add(msg.program_id)
        self._program_live = True
        future = self._load.call_async(LoadProgram.Request(program=msg))
        future.add_done_callback(self._loaded)

    def _loaded(self, future):
        response = future.result()
        if response is not None and not response.accepted:
            self._refuse(f'the driver refused the program: {response.message}')

    def _stop_board(self, reason):
        self._pending = None
        if self._speed_live or not self._program_live:
            self._command_pub.publish(MotorCommand(mode=MotorCommand.OMEGA,
                                                   value=[0.0, 0.0, 0.0]))
        if self._program_live and self._load.service_is_ready():
            msg = StepProgram(program_id=self._next_id())     # an empty program: stop
            self._mine.add(msg.program_id)
            self._load.call_async(LoadProgram.Request(program=msg))
        self._speed_stopping = self._speed_stopping or self._speed_live
        self._speed_live = self._program_live = False
        self.get_logger().info(f'motors stopped: {reason}')

    def _next_id(self):
        self._program_id = self._program_id % (2 ** 32 - 1) + 1
        if len(self._mine) > 1000:
            self._mine.clear()
        return self._program_id

    def _keep_alive(self):
        """Wall clock: re-send the speed in force (driver watchdog); a late handshake."""
        fresh = self._odom_wall is not None and time.monotonic() - self._odom_wall < ODOM_FRESH_S
        setpoint = self._controller.setpoint
        if fresh and self._speed_live and setpoint is not None and \
                self._controller.mode == 'speed':
            self._publish_speeds(setpoint)
        if self._pending is not None and time.monotonic() - self._pending[1] > HANDSHAKE_S:
            self._speed_stopping = False
            self._send_program(self._pending[0])

    def _refuse(self, reason):
        self._last_refusal = reason
        self.get_logger().warning(f'refused cmd_vel: {reason}', throttle_duration_sec=1.0)

    def _publish_diagnostics(self):
        c = self._controller
        vx, vy, wz = c.command_value
        level = DiagnosticStatus.OK
        text = f'{c.mode}'
        if c.limit:
            level, text = DiagnosticStatus.WARN, f'{c.mode}; limit: {c.limit}'
        elif self._last_refusal:
            level, text = DiagnosticStatus.WARN, f'{c.mode}; last refused: {self._last_refusal}'
        values = [
            KeyValue(key='mode', value=c.mode),
            KeyValue(key='command', value=f'{vx:.6g} m/s, {vy:.6g} m/s, {wz:.6g} rad/s'),
            KeyValue(key='max_translation_m_s', value=f'{c.v_max["translation"]:.6g}'),
            KeyValue(key='max_rotation_rad_s', value=f'{c.v_max["rotation"]:.6g}'),
            KeyValue(key='window_s', value=f'{c.window:g}'),
            KeyValue(key='lateral_error_bound_m', value=f'{c.lateral_bound():.3g}'),
            KeyValue(key='limit', value=c.limit or 'none'),
            KeyValue(key='follow_path_active',
                     value=str(self._foreign or self._goal_active).lower()),
        ]
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name=f'{self.get_name()}: cmd_vel', message=text,
            hardware_id='vibrobot_motor_board', values=values)])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)
        self._last_refusal = ''

    def stop_board(self):
        """On shutdown: stop what this node runs."""
        if self._controller.mode != 'idle':
            self._apply(self._controller.stop('shutdown'))


def _stop(node):
    node.stop_board()


def main(args=None):
    """Run the velocity node until SIGINT/SIGTERM (then stop its motion); exit status."""
    return run_until_signal(VelocityNode, 'velocity', on_stop=_stop, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
