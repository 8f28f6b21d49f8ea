"""
Driver node: checks motor commands and step programs and forwards them to the motor board.

``ros2 run vibrobot_ros driver`` (console script ``vibrobot-driver``)::

    vibrobot-driver --ros-args --params-file config/platform.yaml

No control loop runs here: the speed loop, the phase lock, the revolution
count and the stops run on the board (:mod:`vibrobot_ros.board`), which the
simulator simulates and the hardware bridge talks to.  The driver is the
gate in front of it, the same for both:

- subscribes ``motor_command`` (vibrobot_interfaces/MotorCommand, VOLTAGE or
  OMEGA), checks it -- it decodes the bytes itself, so a message that does
  not decode is refused rather than dropped; mode, exactly 3 finite values
  (the arrays are unbounded, so a wrong length is refused by name), angle
  terms (3 or none) only in VOLTAGE mode, the voltage limit
  (peak, terms included) and the speed limits (``board.speed_margin`` below
  omega_tip for a translation, omega_hop for a rotation, Eq. 29-33, also
  through a voltage's steady speed, Eq. 11) -- and forwards it unchanged on
  ``board/motor_command``.  VOLTAGE commands stay a plain pass-through for a
  host that runs its own control.
- service ``load_program`` (vibrobot_interfaces/LoadProgram): a step program
  (blocks the board runs with no host in the loop), checked the same way per
  block; accepted ones go out on ``board/program``.  An empty program stops
  the board.  A request that repeats the program id just forwarded (not an
  ``append``) is answered as accepted and not sent again: it is a client's
  retry after an answer that did not come, and the board would restart it.
- subscribes ``board/status`` (vibrobot_interfaces/BoardStatus) and publishes
  ``/diagnostics`` (``<node name>: motor board``) at 1 Hz and at once on a
  fault or a refusal.
- watchdog: with no ``motor_command`` for ``command_timeout_s`` (ROS time)
  after a nonzero one, the driver sends the board a stop (the board's own
  watchdog would stop it too, after ``board.command_timeout`` of board time).

A refused command changes nothing and is logged (throttled) with its reason.
On SIGINT / SIGTERM the driver sends the board a stop before it exits.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from vibrobot_interfaces.msg import BoardStatus, MotorCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram

from .board_messages import program_from_msg, status_from_msg
from .common import (
    check_board_update, check_motor_command, check_platform_update, declare_board_parameters,
    declare_platform_parameters, DEFAULT_QOS, double_descriptor, InputGuard, run_until_signal,
)
from ..board.limits import SpeedLimits
from ..board.status import EV_FAULT, EV_REJECTED, FAULTS, STATES

__all__ = ['DriverNode', 'main']

DIAGNOSTICS_PERIOD_S = 1.0


class DriverNode(Node):
    """Checks and forwards commands and programs to the motor board (see the module doc)."""

    def __init__(self, node_name='driver', **kwargs):
        super().__init__(node_name, **kwargs)
        self._params = declare_platform_parameters(self)
        self._board_config = declare_board_parameters(self)
        self.declare_parameter('command_timeout_s', 0.5, double_descriptor(
            'watchdog [s, ROS time]: no motor_command for this long after a nonzero one '
            'stops the board; 0 = off (the board keeps its own watchdog)', 0.0, 1e9))
        self._timeout = self.get_parameter('command_timeout_s').value
        self._limits = self._make_limits()
        self._last_command = None     # ROS time of the last forwarded nonzero motor_command
        self._status = None           # newest BoardStatus
        self._refused = 0
        self._last_program_id = None   # of the last program forwarded (not appended)
        self._last_refusal = ''

        self._command_pub = self.create_publisher(MotorCommand, 'board/motor_command',
                                                  DEFAULT_QOS)
        self._program_pub = self.create_publisher(StepProgram, 'board/program', DEFAULT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', DEFAULT_QOS)
        self._command_sub = self.create_subscription(
            MotorCommand, 'motor_command', self.motor_command_callback, DEFAULT_QOS, raw=True)
        # raw, decoded by the guard: a status that does not decode is refused and counted
        self._inputs = InputGuard(self, on_refusal=self._refuse)
        self._status_sub = self._inputs.subscribe(
            BoardStatus, 'board/status', self.board_status_callback, 100)
        self._load_srv = self.create_service(LoadProgram, 'load_program',
                                             self.load_program_callback)
        self._watchdog = self.create_timer(0.05, self._watchdog_callback)
        self._watchdog.cancel()       # runs only while a nonzero motor_command is live
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._periodic_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.get_logger().info(
            f'forwarding motor_command and load_program to the board (voltage limit '
            f'{self._board_config.voltage_limit:g} V, speed margin '
            f'{100 * self._board_config.speed_margin:g} %)')

    def _make_limits(self):
        return SpeedLimits(self._params, self._board_config.speed_margin,
                           self._board_config.voltage_limit)

    # -- parameters --------------------------------------------------------------------
    def _on_set_parameters(self, parameters):
        ok, reason, _ = check_platform_update(self._params, parameters)
        if ok:
            ok, reason, _ = check_board_update(self, parameters)
        return SetParametersResult(successful=ok, reason=reason)

    def _post_set_parameters(self, parameters):
        ok, _, params = check_platform_update(self._params, parameters)
        if ok and params is not None:
            self._params = params
        ok, _, config = check_board_update(self, parameters)
        if ok and config is not None:
            self._board_config = config
        self._limits = self._make_limits()
        self._timeout = self.get_parameter('command_timeout_s').value

    # -- commands ----------------------------------------------------------------------
    def check_command(self, data):
        """Return ``(msg, '')`` if raw MotorCommand bytes may go to the board, else (None, why)."""
        msg, values, sin_term, cos_term, reason = check_motor_command(data)
        if reason:
            return None, reason
        if msg.mode == MotorCommand.VOLTAGE:
            reason = self._limits.voltages_reason(values, sin_term, cos_term)
        else:
            reason = self._limits.speeds_reason(values)
        return (None, reason) if reason else (msg, '')

    def motor_command_callback(self, data):
        """Check a MotorCommand (raw bytes) and forward it to the board."""
        msg, reason = self.check_command(data)
        if reason:
            self._refuse('motor_command', reason)
            return
        self._command_pub.publish(msg)
        moving = any(v != 0.0 for v in msg.value) or any(msg.sin_term) or any(msg.cos_term)
        self._last_command = self.get_clock().now() if moving else None
        if moving and self._timeout > 0.0 and self._watchdog.is_canceled():
            self._watchdog.reset()

    def load_program_callback(self, request, response):
        """Check a StepProgram and forward it to the board; say whether it went."""
        program, append, reason = program_from_msg(request.program)
        if not reason:
            for k, block in enumerate(program.blocks):
                reason = self._limits.speeds_reason(block.omega)
                if reason:
                    reason = f'blocks[{k}] (id {block.block_id}): {reason}'
                    break
        if reason:
            self._refuse('load_program', reason)
            response.accepted, response.message = False, reason
            return response
        if not append and program.program_id == self._last_program_id:
            response.accepted = True
            response.message = (f'program {program.program_id}: already sent to the board '
                                '(a repeated request)')
            return response
        self._program_pub.publish(request.program)
        self._last_program_id = None if append else program.program_id
        response.accepted = True
        response.message = (f'program {program.program_id}: {len(program.blocks)} blocks, '
                            f'{program.revolutions} revolutions, sent to the board'
                            if program.blocks else 'stop sent to the board')
        return response

    def _refuse(self, what, reason):
        self._refused += 1
        self._last_refusal = f'{what}: {reason}'
        self.get_logger().warning(f'refused {what}: {reason}', throttle_duration_sec=1.0)
        self._publish_diagnostics()

    def stop_board(self):
        """Send the board a stop (0 V) now."""
        zeros = [0.0, 0.0, 0.0]
        self._command_pub.publish(MotorCommand(mode=MotorCommand.VOLTAGE, value=zeros,
                                               sin_term=zeros, cos_term=zeros))

    def _watchdog_callback(self):
        if self._last_command is None or self._timeout <= 0.0:
            self._watchdog.cancel()
            return
        if self.get_clock().now() - self._last_command > Duration(seconds=self._timeout):
            self._last_command = None
            self._watchdog.cancel()
            self.stop_board()
            self.get_logger().warning(f'no motor_command for {self._timeout:g} s: board '
                                      'stopped')

    # -- status --------------------------------------------------------------------------
    def board_status_callback(self, msg):
        """Keep the board's newest status; report faults and refusals at once."""
        status = status_from_msg(msg)
        self._status = status
        # codes out of range (a newer or broken board; Kilted checks no fields) are kept
        # and shown as '?', never raised out of the callback, which would stop the driver
        if status.event in (EV_FAULT, EV_REJECTED):
            self.get_logger().warning(f'board {status.event_name}: {status.message}')
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        status = self._status
        if status is None:
            level, text = DiagnosticStatus.WARN, 'no board/status received yet'
            values = []
        else:
            state = STATES[status.state] if 0 <= status.state < len(STATES) else '?'
            fault = FAULTS[status.fault] if 0 <= status.fault < len(FAULTS) else '?'
            level = DiagnosticStatus.ERROR if state == 'fault' else DiagnosticStatus.OK
            text = f'board {state}' + (f', fault {fault}: {status.message}'
                                       if state == 'fault' else '')
            values = [KeyValue(key='state', value=state), KeyValue(key='fault', value=fault),
                      KeyValue(key='program_id', value=str(status.program_id)),
                      KeyValue(key='blocks_done', value=f'{status.blocks_done}/'
                                                        f'{status.blocks_total}'),
                      KeyValue(key='revolutions', value=f'{status.revolutions:.3f}'),
                      KeyValue(key='speed_rad_s', value=', '.join(
                          f'{v:.2f}' for v in status.speed)),
                      KeyValue(key='board_time_s', value=f'{status.t:.6f}')]
        if self._last_refusal:   # shown whatever the board's state (none yet, a fault)
            level = max(level, DiagnosticStatus.WARN)
            text += f'; last refused {self._last_refusal}'
        values.append(KeyValue(key='refused', value=str(self._refused)))
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name=f'{self.get_name()}: motor board', message=text,
            hardware_id='vibrobot_motor_board', values=values)])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def _periodic_diagnostics(self):
        self._publish_diagnostics()
        self._last_refusal = ''   # a refusal shows until the next periodic report


def _stop(node):
    node.stop_board()


def main(args=None):
    """Run the driver until SIGINT/SIGTERM (then stop the board); return the exit status."""
    return run_until_signal(DriverNode, 'driver', on_stop=_stop, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
