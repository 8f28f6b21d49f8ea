"""
System test: cmd_vel drives the platform (simulator, driver, velocity node as processes).

A test-side node publishes geometry_msgs/Twist on ``cmd_vel`` at 10 Hz of
simulation time -- each message when /clock passes the next 0.1 s, so the
rate holds on a busy machine -- then a zero twist, and judges the pose at rest
on ``odom`` (simulation time and poses only).  The simulator is paced at
real_time_factor 1, not 0: cmd_vel is a stream whose timing matters (the test
publishes it, the velocity node picks setpoints on odom time), and a
simulation running flat out would outrun two starved processes on a loaded
host; paced, a host that falls behind slows the simulation instead.  The
watchdogs (velocity node, driver, board) are at 2 s for the same reason; the
stop test checks the velocity node's at that setting.  The cases
of the velocity issue: linear.x 50 um/s for 4 s -> 200 um +- 5 % along +x;
linear.y 30 um/s for 4 s (time-shared between the 60 and 120 deg primitives)
-> 120 um +- 5 % with |x| <= 5 um at the end; angular.z 1 mrad/s for 4 s ->
4 mrad +- 5 %; linear.x 30 um/s with angular.z 0.5 mrad/s for 6 s within 10 %
of the integrated command; no more messages -> the motors stop within
cmd_vel_timeout_s + one control period; refused twists leave the node running;
a follow_path goal in progress takes precedence over cmd_vel.  The speed-mode
cases (linear.x, angular.z) judge the motion against the command over the span the
board held it (its ACCEPTED to its STOPPED report, simulation time): the time a
message waits for a starved node on a loaded host is the host's, and is bounded
separately.
"""

import math
import os
import subprocess
import sys

import pytest

from rclpy.action import ActionClient

from action_msgs.msg import GoalStatus  # noqa: I100 -- ROS messages after rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from rosgraph_msgs.msg import Clock
from system_client import stamp_s, stop_process, SystemClient
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, PathSegment
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.planning.planner import compose

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
DISCOVERY_TIMEOUT = 60.0
RATE_PERIOD = 0.1      # s of simulation time between cmd_vel messages (10 Hz)
TIMEOUT_S = 2.0        # the velocity node's cmd_vel_timeout_s in this rig
CONTROL_PERIOD_S = 0.1
LATENCY_S = 0.1        # s of simulation time a message may take to reach a busy node


class Client(SystemClient):
    """cmd_vel publisher on /clock, odom and board/status recorder."""

    def __init__(self):
        super().__init__('velocity_test_client')
        self.cmd_pub = self.node.create_publisher(Twist, 'cmd_vel', DEFAULT_QOS)
        self.reset_client = self.node.create_client(Reset, 'simulator/reset')
        self.status = []
        self.node.create_subscription(BoardStatus, 'board/status', self.status.append, 100)
        self.clock = -1.0
        self.node.create_subscription(Clock, '/clock', self._clock, DEFAULT_QOS)
        self.psi = []
        self.twist = []
        self.twist_cmd = None    # published on /clock while set
        self.until = None        # ... until this simulation time
        self.next_pub = None
        self.published = []      # (sim time, twist) of every cmd_vel sent
        self.diagnostics = []
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: self.diagnostics.extend(st for st in m.status
                                              if st.name == 'velocity: cmd_vel'), 10)

    def _odom(self, msg):
        super()._odom(msg)
        q = msg.pose.pose.orientation
        self.psi.append(2.0 * math.atan2(q.z, q.w))
        tw = msg.twist.twist
        self.twist.append((tw.linear.x, tw.linear.y, tw.angular.z))

    def _clock(self, msg):
        self.clock = stamp_s(msg.clock)
        if self.twist_cmd is None:
            return
        if self.next_pub is None:
            self.next_pub = self.clock
            self.until = self.clock + self.until
        if self.clock >= self.until - 1e-9:
            self.twist_cmd = None
            return
        if self.clock >= self.next_pub - 1e-9:
            self.publish(self.twist_cmd)
            self.next_pub += RATE_PERIOD

    def publish(self, values):
        lx, ly, az = values
        msg = Twist()
        msg.linear.x, msg.linear.y, msg.angular.z = lx, ly, az
        self.cmd_pub.publish(msg)
        self.published.append((self.clock, values))

    def pose(self):
        _, x, y = self.odom[-1]
        return x, y, self.psi[-1]

    def reset(self):
        assert self.reset_client.wait_for_service(timeout_sec=10.0)
        future = self.reset_client.call_async(Reset.Request())
        assert self.spin_until(future.done, 10.0) and future.result().success
        assert self.spin_until(lambda: self.odom and self.pose() == (0.0, 0.0, 0.0), 20.0)
        n = len(self.odom)
        assert self.spin_until(lambda: len(self.odom) > n + 5, 20.0)
        assert self.pose() == (0.0, 0.0, 0.0)
        self.published.clear()

    def drive(self, values, seconds, stop=True):
        """Publish ``values`` (linear.x, linear.y, angular.z) at 10 Hz for ``seconds`` of sim."""
        self.next_pub = None
        self.until = seconds
        self.twist_cmd = values
        assert self.spin_until(lambda: self.twist_cmd is None, 30.0 * seconds + 30.0), \
            'simulation time stalled'
        if stop:
            self.publish((0.0, 0.0, 0.0))

    def at_rest(self, timeout=60.0):
        """Wait for the platform at rest (mean twist 0 for 10 odom messages); return the pose."""
        def resting():
            return len(self.twist) > 10 and all(t == (0.0, 0.0, 0.0) for t in self.twist[-10:])
        n = len(self.twist)
        assert self.spin_until(lambda: len(self.twist) > n + 10 and resting(), timeout)
        return self.pose()

    def held(self, n_status):
        """
        Return (t_on, t_off): when the board took the first speed command and its stop.

        Board time (the simulator's clock) of the first ACCEPTED speed command (program
        0) in board/status from index ``n_status`` on, and of the STOPPED after it.
        """
        assert self.spin_until(lambda: any(m.event == BoardStatus.EVENT_STOPPED
                                           for m in self.status[n_status:]), 30.0)
        rows = self.status[n_status:]
        k = next(k for k, m in enumerate(rows)
                 if m.event == BoardStatus.EVENT_ACCEPTED and m.program_id == 0)
        stop = next(m for m in rows[k:] if m.event == BoardStatus.EVENT_STOPPED)
        return stamp_s(rows[k].header.stamp), stamp_s(stop.header.stamp)

    def integrated(self):
        """Return the world pose the published commands integrate to (each held until the next)."""
        pose = (0.0, 0.0, 0.0)
        rows = self.published
        for (t0, (vx, vy, wz)), (t1, _) in zip(rows, rows[1:]):
            dt = t1 - t0
            pose = compose(pose, (vx * dt, vy * dt, wz * dt))
        return pose, rows[-1][0] - rows[0][0]


@pytest.fixture(scope='module')
def rig(ros_env):
    """Start simulator (paced, /clock), driver and velocity node; yield a client."""
    env = ros_env()
    procs = {}
    timeout = repr(TIMEOUT_S)   # a double: '2' would be an integer parameter
    for name, extra in (('simulator', ['-p', 'real_time_factor:=1.0', '-p', 'publish_clock:=true',
                                       '-p', f'board.command_timeout:={timeout}']),
                        ('driver', ['-p', f'command_timeout_s:={timeout}']),
                        ('velocity', ['-p', f'cmd_vel_timeout_s:={timeout}']),
                        ('planner', [])):
        procs[name] = subprocess.Popen(
            [sys.executable, '-m', f'vibrobot_ros.nodes.{name}', '--ros-args',
             '--params-file', CONFIG, *extra], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT)
    client = Client()
    try:
        assert client.spin_until(lambda: client.odom and client.cmd_pub.get_subscription_count()
                                 > 0, DISCOVERY_TIMEOUT), 'the nodes did not come up'
        yield client
    finally:
        client.close()
        codes = {name: stop_process(proc) for name, proc in reversed(list(procs.items()))}
    logs = {name: proc.stdout.read().decode(errors='replace') for name, proc in procs.items()}
    assert codes == {'planner': 0, 'velocity': 0, 'driver': 0, 'simulator': 0}, logs


def _held_command(rig, n_status, rate):
    """
    Return what the velocity node held: ``rate`` times the span the board ran it.

    The node runs the command from the odom time the first cmd_vel reaches it to the
    odom time the zero twist does.  On a loaded 2-core host either message can wait a
    few tenths of a second of simulation time (rtf 1) for the node to be scheduled, and
    the difference is the host's, not the node's: the motion is judged against the
    span the board held the speed command (its ACCEPTED to its STOPPED report, board
    time), and the span against the published one (the node took both messages).
    """
    t_on, t_off = rig.held(n_status)
    t_first, t_last = rig.published[0][0], rig.published[-1][0]
    assert 0.0 <= t_on - t_first <= 1.0 and 0.0 <= t_off - t_last <= 1.0, \
        (t_first, t_on, t_last, t_off)
    return rate * (t_off - t_on), t_off - t_on


def test_linear_x_50_um_s_for_4_s_moves_200_um(rig):
    rig.reset()
    n = len(rig.odom)
    n_status = len(rig.status)
    rig.drive((50e-6, 0.0, 0.0), 4.0)
    x, y, psi = rig.at_rest()
    (tx, _, _), duration = rig.integrated()
    assert duration == pytest.approx(4.0, abs=0.3)
    assert tx == pytest.approx(200e-6, rel=0.05)
    held, span = _held_command(rig, n_status, 50e-6)
    assert x == pytest.approx(held, rel=0.05), (x, held, span, tx, duration)
    assert abs(y) <= 1e-6 and abs(psi) <= 1e-4
    # the twist on odom is the mean velocity: over the last second of driving it follows
    # the command (the instantaneous velocity swings by mm/s within each revolution)
    t_end = rig.published[-1][0]
    late = [tw[0] for row, tw in zip(rig.odom[n:], rig.twist[n:])
            if t_end - 1.0 <= row[0] <= t_end]
    assert late and all(25e-6 <= v <= 100e-6 for v in late), (min(late), max(late))
    assert sum(late) / len(late) == pytest.approx(50e-6, rel=0.2)


def test_linear_y_30_um_s_for_4_s_moves_120_um_time_shared(rig):
    rig.reset()
    n_odom = len(rig.odom)
    rig.drive((0.0, 30e-6, 0.0), 4.0)
    x, y, psi = rig.at_rest()
    (_, ty, _), duration = rig.integrated()
    assert y == pytest.approx(ty, rel=0.05), (x, y, ty, duration)
    assert abs(x) <= 5e-6, (x, y)
    # within a window the path strays by at most the stated bound, 0.289 |v| window
    bound = 30e-6 * 2.0 * math.sin(math.pi / 6) ** 2 / math.sin(math.pi / 3)
    widest = max(abs(row[1]) for row in rig.odom[n_odom:])
    assert widest <= 1.1 * bound, (widest, bound)


def test_angular_z_1_mrad_s_for_4_s_turns_4_mrad(rig):
    rig.reset()
    n_status = len(rig.status)
    rig.drive((0.0, 0.0, 1e-3), 4.0)
    x, y, psi = rig.at_rest()
    (_, _, tpsi), duration = rig.integrated()
    assert tpsi == pytest.approx(4e-3, rel=0.05)
    held, span = _held_command(rig, n_status, 1e-3)
    assert psi == pytest.approx(held, rel=0.05), (psi, held, span, tpsi, duration)
    assert math.hypot(x, y) <= 1e-6


def test_combined_translation_and_rotation_within_ten_percent(rig):
    rig.reset()
    rig.drive((30e-6, 0.0, 0.5e-3), 6.0)
    x, y, psi = rig.at_rest()
    (tx, ty, tpsi), _ = rig.integrated()
    assert math.hypot(x - tx, y - ty) <= 0.1 * math.hypot(tx, ty), ((x, y), (tx, ty))
    assert psi == pytest.approx(tpsi, rel=0.1)


def test_refused_twists_then_no_cmd_vel_stops_within_the_timeout(rig):
    rig.reset()
    for bad in ((math.nan, 0.0, 0.0), (math.inf, 0.0, 0.0)):
        rig.publish(bad)
    msg = Twist()
    msg.linear.z = 1e-6
    rig.cmd_pub.publish(msg)
    rig.run_for(0.5)
    assert rig.pose() == (0.0, 0.0, 0.0)     # nothing moved, the node runs on
    rig.published.clear()
    n_status = len(rig.status)
    rig.drive((0.0, 0.0, -1e-3), 1.0, stop=False)
    t_last = rig.published[-1][0]
    assert rig.spin_until(lambda: any(m.event == BoardStatus.EVENT_STOPPED
                                      for m in rig.status[n_status:]), 60.0)
    stop = next(m for m in rig.status[n_status:] if m.event == BoardStatus.EVENT_STOPPED)
    delay = stamp_s(stop.header.stamp) - t_last
    # the node's own part, from the last message it got to the stop, is at most one odom
    # period (test_planning_velocity.py pins it); here the message's way to the node
    # counts too, up to LATENCY_S of simulation time on a loaded 2-core host
    assert TIMEOUT_S <= delay <= TIMEOUT_S + CONTROL_PERIOD_S + LATENCY_S, delay
    _, _, psi = rig.at_rest()
    assert psi < -0.5e-3


def test_a_follow_path_goal_in_progress_takes_precedence(rig):
    rig.reset()
    action = ActionClient(rig.node, FollowPath, 'follow_path')
    assert action.wait_for_server(timeout_sec=DISCOVERY_TIMEOUT)
    goal = FollowPath.Goal()
    goal.segments = [PathSegment(kind=PathSegment.TRANSLATE, distance=300e-6,
                                 direction=math.pi / 2)]   # ~2.5 s of board time
    future = action.send_goal_async(goal)
    assert rig.spin_until(future.done, 60.0) and future.result().accepted
    result = future.result().get_result_async()
    assert rig.spin_until(lambda: any(m.state == BoardStatus.STATE_RUN and m.program_id != 0
                                      for m in rig.status[-3:]), 120.0)
    n_status = len(rig.status)
    rig.drive((50e-6, 0.0, 0.0), 1.0)        # ignored: the goal has the board
    assert not result.done(), 'the goal ended before cmd_vel was tried on it'
    assert rig.spin_until(result.done, 240.0)
    assert result.result().status == GoalStatus.STATUS_SUCCEEDED, result.result().result.message
    assert result.result().result.success, result.result().result.message
    # the board never ran a speed command (program 0) while the goal was on it
    assert not any(m.program_id == 0 and m.state == BoardStatus.STATE_RUN
                   for m in rig.status[n_status:])
    x, y, psi = rig.at_rest()
    assert math.hypot(x, y - 300e-6) < 2e-6 and abs(psi) < 2e-4
    action.destroy()


def test_a_command_above_the_limit_is_clamped_and_diagnosed(rig):
    rig.reset()
    n_diag = len(rig.diagnostics)
    rig.drive((1e-3, 0.0, 0.0), 2.0)         # 1 mm/s: above the fastest, 137.5 um/s

    def clamped():
        return any(d.level == DiagnosticStatus.WARN and 'clamped to the fastest along '
                   'translate_0, 0.000137' in d.message for d in rig.diagnostics[n_diag:])
    assert rig.spin_until(clamped, 30.0) or clamped()
    x, _, _ = rig.at_rest()
    (tx, _, _), duration = rig.integrated()
    # at most the fastest speed for the time it ran (the command's, plus the stop's way to
    # the node and the coast on a loaded host), nowhere near the 2 mm of 1 mm/s
    assert 0.5 * 137.5e-6 * duration < x <= 137.5e-6 * (duration + 0.5), (x, duration)
