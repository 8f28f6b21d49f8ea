"""
System test: a world's collision and fall-off events, reported by the simulator process.

One simulator process (``-p world:=...``, real_time_factor 0) with three platforms: r1
and r2 face each other 20 um apart (r2 turned by pi), r3 stands 15 um short of the
workspace's +x edge.  The test sends each board the D/F translation program (+x in the
body frame) on its ``<name>/board/program`` over DDS: r1 and r2 drive into each other,
r3 over the edge.  Judged by simulation time and the odom poses:

- collision: both boards report fault COLLISION (FAULT on ``r1/board/status`` and
  ``r2/board/status``) with the time and the point of contact; the point lies between the
  two platforms; neither base passes into the other (their separation from the odom
  poses stays above minus one board tick of motion); /diagnostics names the event.
- fall-off: r3's board reports fault FELL naming the leg; r3's pose stays where it fell
  while the clock goes on; /diagnostics marks r3 lost; its reset refuses a pose off the
  table and puts it back on one.
"""

import math
import os
import subprocess
import sys

import pytest

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: I100
from nav_msgs.msg import Odometry
from system_client import RosClient, stop_process
from vibrobot_interfaces.msg import BoardStatus
from vibrobot_interfaces.srv import Reset

from vibrobot_ros.board import Block, Program
from vibrobot_ros.nodes.board_messages import program_to_msg
from vibrobot_ros.nodes.common import DEFAULT_QOS, seconds_of, STATUS_QOS, yaw_of
from vibrobot_ros.params import load_params
from vibrobot_ros.world import base_polygon, separation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
PLATFORM = load_params(CONFIG).platform
RHO = PLATFORM.leg_radius                 # centroid to leg, 2H/3
W = 10218.0 * 2.0 * math.pi / 60.0        # the paper's D/F translation (Sec. 7.2): +x
GAP = 20e-6                               # r1 - r2 at the start [m]
EDGE = 0.2 + RHO / 2 + 15e-6              # r3's legs A, C cross it after 15 um along +x
TIMEOUT = 60.0
PER_TICK = 2 * 1e-3 * 0.4e-3              # both bases at < 0.4 mm/s for one 1 ms board tick
WORLD = f"""
platforms:
  - {{name: r1, pose: [0.0, 0.0, 0.0]}}
  - {{name: r2, pose: [{RHO + GAP!r}, 0.0, {math.pi!r}]}}
  - {{name: r3, pose: [0.2, 0.0, 0.0]}}
workspace: {{x: [-0.1, {EDGE!r}], y: [-0.1, 0.1]}}
"""


class EventClient(RosClient):
    """Board programs out; board/status, odom and /diagnostics of every platform in."""

    def __init__(self):
        super().__init__('world_events_client')
        self.status = {n: [] for n in ('r1', 'r2', 'r3')}
        self.odom = {n: [] for n in ('r1', 'r2', 'r3')}
        self.programs = {}
        for n in self.status:
            self.node.create_subscription(BoardStatus, f'/{n}/board/status',
                                          self.status[n].append, STATUS_QOS)
            self.node.create_subscription(Odometry, f'/{n}/odom',
                                          lambda m, n=n: self.odom[n].append(_pose(m)),
                                          DEFAULT_QOS)
            self.programs[n] = self.node.create_publisher(
                type(program_to_msg(Program((), 1))), f'/{n}/board/program', DEFAULT_QOS)
        self.diagnostics = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                      DEFAULT_QOS)

    def spin_until(self, predicate, timeout=TIMEOUT):
        return super().spin_until(predicate, timeout)

    def faults(self, name):
        return [m for m in self.status[name] if m.event == BoardStatus.EVENT_FAULT]

    def diagnostic(self, status_name):
        """Return the newest /diagnostics status of that name: (level, message, {key: value})."""
        for array in reversed(self.diagnostics):
            for s in array.status:
                if s.name == status_name:
                    return s.level, s.message, {kv.key: kv.value for kv in s.values}
        return None


def _pose(msg):
    p = msg.pose.pose
    return seconds_of(msg.header.stamp), p.position.x, p.position.y, yaw_of(p.orientation)


def _gap(a, b):
    return separation(base_polygon(PLATFORM, a[1:]), base_polygon(PLATFORM, b[1:]))


@pytest.fixture(scope='module')
def events(ros_env, tmp_path_factory):
    """Start the simulator on the world, drive all three, wait for both events."""
    world = tmp_path_factory.mktemp('world') / 'world.yaml'
    world.write_text(WORLD)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'vibrobot_ros.nodes.simulator', '--ros-args',
         '--params-file', CONFIG, '-p', 'real_time_factor:=0.0', '-p', f'world:={world}'],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    client = EventClient()
    try:
        assert client.spin_until(lambda: all(client.odom.values()) and all(
            p.get_subscription_count() for p in client.programs.values())), 'no simulator'
        program = program_to_msg(Program((Block((-W, 0.0, W), 400, 0.0, 1),), 7))
        for pub in client.programs.values():
            pub.publish(program)
        assert client.spin_until(lambda: all(client.faults(n) for n in client.status)), \
            {n: [m.message for m in s[-3:]] for n, s in client.status.items()}
        t_events = max(seconds_of(client.faults(n)[0].header.stamp) for n in client.status)
        # then 0.5 s more of simulation time: everything coasts to rest
        assert client.spin_until(lambda: client.odom['r1'][-1][0] > t_events + 0.5)
        # and /diagnostics (1 Hz of wall time) has reported both
        assert client.spin_until(lambda: (client.diagnostic('simulator: r3') or [0])[0]
                                 == DiagnosticStatus.ERROR)
        yield client
    finally:
        client.close()
        code = stop_process(proc)
    log = proc.stdout.read().decode(errors='replace')
    assert code == 0, log
    assert 'collision of r1 and r2' in log and 'r3 fell off the workspace' in log


def test_a_collision_stops_both_at_a_contact_point_between_them(events):
    (f1,), (f2,) = events.faults('r1'), events.faults('r2')
    assert f1.fault == f2.fault == BoardStatus.FAULT_COLLISION
    assert f1.message == f2.message and f1.message.startswith('collision of r1 and r2 at (')
    assert f1.state == BoardStatus.STATE_FAULT
    # the message names the point [mm] and the time of contact [s]
    x_mm, y_mm = (float(v) for v in f1.message.split('(')[1].split(')')[0].split(','))
    t_contact = float(f1.message.split('t = ')[1].split(' s')[0])
    t_fault = seconds_of(f1.header.stamp)
    assert t_fault - 1e-3 - 1e-9 <= t_contact <= t_fault     # within the board tick
    at = {n: min(events.odom[n], key=lambda row: abs(row[0] - t_fault)) for n in ('r1', 'r2')}
    assert at['r1'][1] < x_mm * 1e-3 < at['r2'][1] and abs(y_mm) < 1.0
    # r1 moved +x, r2 (turned by pi) -x, until they met: about GAP / 2 each
    assert at['r1'][1] > 0.3 * GAP and at['r2'][1] < RHO + 0.7 * GAP
    # neither passes into the other, then or after (both at rest, stuck)
    for a, b in zip(events.odom['r1'], events.odom['r2']):
        if a[0] == b[0]:
            assert _gap(a, b) > -PER_TICK - 1e-7, (a, b)
    assert events.odom['r1'][-1][1:] == events.odom['r1'][-5][1:]     # at rest
    level, message, values = events.diagnostic('simulator: simulation')
    assert level == DiagnosticStatus.WARN and 'last event: ' in message
    assert any(v.startswith('collision of r1 and r2') for v in values.values()), values


def test_a_platform_off_the_edge_is_reported_fallen_and_stops(events):
    (fault,) = events.faults('r3')
    assert fault.fault == BoardStatus.FAULT_FELL and fault.state == BoardStatus.STATE_FAULT
    assert fault.message.startswith('r3 fell off the workspace: leg A at (')
    t_fell = seconds_of(fault.header.stamp)
    after = [row for row in events.odom['r3'] if row[0] > t_fell]
    assert after[-1][0] > t_fell + 0.4                       # the clock went on ...
    assert all(row[1:] == after[0][1:] for row in after)    # ... r3 did not move
    assert 0.2 + 15e-6 <= after[0][1] < 0.2 + 15e-6 + 1e-6   # it crossed the edge, just
    level, message, values = events.diagnostic('simulator: r3')
    assert level == DiagnosticStatus.ERROR and message.startswith('lost: r3 fell off')
    assert values['board_fault'] == 'fell'
    # back on the table with its reset service: refused off the table, taken on it
    reset = events.node.create_client(Reset, '/r3/simulator/reset')
    assert reset.wait_for_service(timeout_sec=10.0)
    answers = []
    for pose in ((0.2 + 0.001, 0.0, 0.0), (0.19, 0.0, 0.0)):
        future = reset.call_async(Reset.Request(x=pose[0], y=pose[1], psi=pose[2]))
        assert events.spin_until(future.done, 10.0)
        answers.append(future.result())
    assert not answers[0].success and 'off the workspace' in answers[0].message
    assert answers[1].success, answers[1].message
    assert events.spin_until(lambda: events.odom['r3'][-1][1:] == (0.19, 0.0, 0.0), 10.0)
