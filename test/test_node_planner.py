"""
In-process tests of the planner node's hand-over to the driver (vibrobot_ros.nodes.planner).

The planner and a helper node share one rclpy context on this module's
ROS_DOMAIN_ID, spun by one SingleThreadedExecutor.  The helper stands in for
the driver and the board: it serves ``load_program`` (answering only the
requests the test lets through: an unanswered request is a request lost on
its way, as on a loaded host while discovery was still under way),
publishes ``board/status`` as the board would (the program it was given,
accepted and at once done) and ``odom`` at rest, and sends a ``follow_path``
goal.  The cases: a lost request is sent again and the goal runs; a driver
that never answers, or a board that never reports the program, ends the goal
aborted with the reason, never a goal that waits forever -- also under
``use_sim_time`` with no /clock (a simulator gone): the guards run on the wall
clock, not on a node clock that stands still.
"""

import pytest
from rclpy.action import ActionClient
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.parameter import Parameter
from rclpy.task import Future

from action_msgs.msg import GoalStatus  # noqa: I100 -- ROS messages after rclpy
from nav_msgs.msg import Odometry
from node_harness import NodeHarness
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, PathSegment
from vibrobot_interfaces.srv import LoadProgram

from vibrobot_ros.board.status import (
    BoardStatus as Report, EV_ACCEPTED, EV_PERIODIC, EV_PROGRAM_DONE, ST_IDLE,
)
from vibrobot_ros.nodes import planner as planner_module
from vibrobot_ros.nodes.board_messages import status_to_msg
from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.nodes.planner import PlannerNode

TIMEOUT = 30.0               # s, wall: discovery and waits on a busy 2-core machine


def report(t, event, program_id):
    zeros = (0.0, 0.0, 0.0)
    return status_to_msg(Report(t=t, state=ST_IDLE, fault=0, event=event,
                                program_id=program_id, block_index=0, block_id=0,
                                blocks_done=0, blocks_total=0, revolutions=0.0, speed=zeros,
                                setpoint=zeros, voltage=zeros, phase_error=(0.0, 0.0)))


class Harness(NodeHarness):
    """The planner, a stand-in for driver and board, and an executor in a private context."""

    timeout = TIMEOUT

    def __init__(self, domain_id, answer, board_reports=True, use_sim_time=False):
        super().__init__(domain_id, lambda context: PlannerNode(
            context=context, parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)]),
            'planner_test_helper')
        self.answer = answer                 # request number (1-based) -> answer it?
        self.board_reports = board_reports
        self.requests = []                   # program ids, in the order they came
        self.t = 0.0
        self.program_id = 0
        self.status_pub = self.helper.create_publisher(BoardStatus, 'board/status', 100)
        self.odom_pub = self.helper.create_publisher(Odometry, 'odom', DEFAULT_QOS)
        # reentrant: an unanswered request (a pending task) must not hold the helper's
        # other callbacks, nor the next request
        self.service = self.helper.create_service(LoadProgram, 'load_program', self._load,
                                                  callback_group=ReentrantCallbackGroup())
        self.helper.create_timer(0.02, self._tick)
        self.action = ActionClient(self.helper, FollowPath, 'follow_path')
        if not self.action.wait_for_server(timeout_sec=TIMEOUT):
            self.close()
            raise AssertionError('no discovery of the planner node')

    async def _load(self, request, response):
        self.requests.append(request.program.program_id)
        if not self.answer(len(self.requests)):
            await Future()          # never answered: the request was lost
        if self.board_reports:
            self.program_id = request.program.program_id
            self.status_pub.publish(report(self.t, EV_ACCEPTED, self.program_id))
            self.status_pub.publish(report(self.t, EV_PROGRAM_DONE, self.program_id))
        response.accepted, response.message = True, 'sent to the board'
        return response

    def _tick(self):
        """Publish the board's periodic report and a pose at rest at the origin (50 Hz)."""
        self.t += 0.02
        self.status_pub.publish(report(self.t, EV_PERIODIC, self.program_id))
        msg = Odometry()
        msg.header.stamp.sec = int(self.t)
        msg.header.stamp.nanosec = int(round((self.t % 1.0) * 1e9)) % 1000000000
        msg.pose.pose.orientation.w = 1.0
        self.odom_pub.publish(msg)

    def close(self):
        self.action.destroy()
        super().close()

    def follow(self, distance=10e-6):
        """Send a translation goal along +x; return the (status, result) when it ends."""
        goal = FollowPath.Goal(segments=[PathSegment(kind=PathSegment.TRANSLATE,
                                                     distance=distance, direction=0.0)])
        future = self.action.send_goal_async(goal)
        assert self.spin_until(future.done) and future.result().accepted
        result = future.result().get_result_async()
        assert self.spin_until(result.done, 60.0), 'the goal did not end'
        return result.result().status, result.result().result


@pytest.fixture
def make(ros_domain_id, monkeypatch):
    monkeypatch.setattr(planner_module, 'LOAD_ANSWER_S', 0.6)
    monkeypatch.setattr(planner_module, 'BOARD_ACCEPT_S', 1.0)
    made = []

    def factory(*args, **kwargs):
        made.append(Harness(ros_domain_id, *args, **kwargs))
        return made[-1]
    yield factory
    for h in made:
        h.close()


def test_a_lost_load_program_request_is_sent_again_and_the_goal_runs(make):
    h = make(answer=lambda n: n >= 2)
    status, result = h.follow()
    # (a third try, if the answer to the second was slow on a loaded host, is the same)
    assert len(h.requests) >= 2 and len(set(h.requests)) == 1, h.requests
    # the program ran to its end on the (stand-in) board: the result measures the pose
    # at rest (which did not move) against the target, it does not say the load failed
    assert status == GoalStatus.STATUS_SUCCEEDED, result.message
    assert not result.success and 'from the target' in result.message, result.message
    assert result.x == 0.0 and result.error_m == pytest.approx(10e-6, rel=1e-6)


def test_a_driver_that_never_answers_aborts_the_goal_with_the_reason(make):
    h = make(answer=lambda n: False)
    status, result = h.follow()
    assert status == GoalStatus.STATUS_ABORTED and not result.success
    assert 'did not answer load_program' in result.message, result.message
    assert f'({planner_module.LOAD_TRIES} tries' in result.message, result.message
    assert len(h.requests) == planner_module.LOAD_TRIES
    assert len(set(h.requests)) == 1


def test_a_board_that_never_reports_the_program_aborts_the_goal(make):
    h = make(answer=lambda n: True, board_reports=False)
    status, result = h.follow()
    assert status == GoalStatus.STATUS_ABORTED and not result.success
    assert 'the board did not report it within 1 s' in result.message, result.message
    assert len(set(h.requests)) == 1


def test_the_guards_run_on_the_wall_clock_when_sim_time_stands_still(make):
    # use_sim_time and no /clock at all: the node's clock stays at 0
    h = make(answer=lambda n: False, use_sim_time=True)
    status, result = h.follow()
    assert status == GoalStatus.STATUS_ABORTED
    assert 'did not answer load_program' in result.message, result.message
    assert h.node.get_clock().now().nanoseconds == 0
