"""
In-process tests of the velocity node's precedence (vibrobot_ros.nodes.velocity).

The velocity node and a helper node share one rclpy context on this module's
ROS_DOMAIN_ID, spun by one SingleThreadedExecutor.  The helper stands in for the
rest of the suite: it publishes ``odom`` (the clock and pose the node runs on),
``cmd_vel``, and the planner's action status ``follow_path/_action/status``
(transient local, as rclpy's action server publishes it), and records the
speed commands the node sends the driver on ``motor_command``.  The cases: a
goal accepted while cmd_vel drives makes the node let go without a stop; a
cmd_vel that arrives together with a goal's status is refused (the node takes
the goal's news first: the race that once let a cmd_vel replace a goal's
program); a goal that ended, or a planner that is gone, gives cmd_vel back.
A refusal is checked by a valid command sent after it: its speeds are the first
to arrive.
"""

import pytest
from rclpy.qos import qos_profile_action_status_default, QoSProfile, ReliabilityPolicy

from action_msgs.msg import GoalInfo, GoalStatus, GoalStatusArray  # noqa: I100
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from node_harness import NodeHarness
from vibrobot_interfaces.msg import MotorCommand

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.nodes.velocity import VelocityNode

RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
STATUS = 'follow_path/_action/status'


class Harness(NodeHarness):
    """The velocity node, a helper node and an executor in a private context."""

    def __init__(self, domain_id):
        super().__init__(domain_id, lambda context: VelocityNode(context=context),
                         'velocity_test_helper')
        self.commands = []
        self.cmd_pub = self.helper.create_publisher(Twist, 'cmd_vel', DEFAULT_QOS)
        self.odom_pub = self.helper.create_publisher(Odometry, 'odom', DEFAULT_QOS)
        self.status_pub = None
        self.make_status_publisher()
        self.command_sub = self.helper.create_subscription(
            MotorCommand, 'motor_command', self.commands.append, RECORD_QOS)
        if not self.spin_until(lambda: (self.cmd_pub.get_subscription_count() > 0
                                        and self.odom_pub.get_subscription_count() > 0
                                        and self.status_pub.get_subscription_count() > 0
                                        and self.command_sub.get_publisher_count() > 0)):
            self.close()
            raise AssertionError('no discovery of the velocity node')
        self.t = 1.0
        self.odom()

    def make_status_publisher(self):
        self.status_pub = self.helper.create_publisher(GoalStatusArray, STATUS,
                                                       qos_profile_action_status_default)

    def odom(self):
        """Publish a pose at rest at the origin stamped self.t; wait until the node has it."""
        msg = Odometry()
        msg.header.stamp.sec = int(self.t)
        msg.header.stamp.nanosec = int(round((self.t % 1.0) * 1e9))
        msg.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(msg)
        assert self.spin_until(lambda: self.node._controller.t == pytest.approx(self.t))

    def cmd_vel(self, vx):
        msg = Twist()
        msg.linear.x = vx
        self.cmd_pub.publish(msg)

    def goal(self, status):
        self.status_pub.publish(GoalStatusArray(status_list=[
            GoalStatus(goal_info=GoalInfo(), status=status)]))

    def next_speeds(self, n):
        """Wait for command number n (0-based) on motor_command; return its values."""
        assert self.spin_until(lambda: len(self.commands) > n), \
            f'{len(self.commands)} commands on motor_command, waited for number {n + 1}'
        msg = self.commands[n]
        assert msg.mode == MotorCommand.OMEGA
        return list(msg.value)


@pytest.fixture
def harness(ros_domain_id):
    h = Harness(ros_domain_id)
    yield h
    h.close()


def test_cmd_vel_drives_and_an_accepted_goal_takes_over_without_a_stop(harness):
    harness.cmd_vel(50e-6)
    fast = harness.next_speeds(0)
    assert any(w != 0.0 for w in fast)
    harness.goal(GoalStatus.STATUS_EXECUTING)
    assert harness.spin_until(lambda: harness.node._controller.mode == 'idle')
    n = len(harness.commands)
    harness.cmd_vel(50e-6)        # refused: the goal has the board
    harness.spin_until(lambda: False, timeout=0.5)    # > the 0.2 s keep-alive period
    # no stop (zeros) when the goal took over, no keep-alive, nothing for the refused cmd_vel
    assert len(harness.commands) == n, [list(m.value) for m in harness.commands[n:]]
    harness.goal(GoalStatus.STATUS_SUCCEEDED)
    assert harness.spin_until(lambda: not harness.node._goal_active)
    harness.cmd_vel(30e-6)
    slow = harness.next_speeds(n)
    assert any(w != 0.0 for w in slow) and slow != fast, (fast, slow)


def test_a_cmd_vel_that_comes_with_a_goal_status_is_refused(harness):
    harness.goal(GoalStatus.STATUS_ACCEPTED)
    harness.cmd_vel(50e-6)        # both wait in the node's queues for the same spin
    harness.spin_until(lambda: False, timeout=0.5)
    assert harness.commands == []
    harness.goal(GoalStatus.STATUS_ABORTED)
    harness.cmd_vel(30e-6)
    assert any(w != 0.0 for w in harness.next_speeds(0))


def test_a_planner_that_is_gone_holds_nothing(harness):
    harness.goal(GoalStatus.STATUS_EXECUTING)
    assert harness.spin_until(lambda: harness.node._goal_active)
    harness.cmd_vel(50e-6)
    harness.spin_until(lambda: False, timeout=0.3)
    assert harness.commands == []
    harness.helper.destroy_publisher(harness.status_pub)     # the planner died mid-goal
    assert harness.spin_until(lambda: harness.node.count_publishers(STATUS) == 0)
    harness.cmd_vel(50e-6)
    assert any(w != 0.0 for w in harness.next_speeds(0))
