"""
``vibrobot demo``, the main job, run as a user runs it (issues 5 and 11).

The demo starts the recorder, simulator, driver and planner as processes on
this module's ROS_DOMAIN_ID and runs a path; here the short path of
config/short_path.yaml (100 um, then 2 mrad), so the test takes seconds of
platform time.  The recording is read back with the ``mcap`` reader: every
published topic is there, the message counts fit the rates, and the first and
last /odom match the summary.  A second run is interrupted with SIGINT and
must still leave a finalized, readable recording.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
import pytest
from rclpy.serialization import deserialize_message

from nav_msgs.msg import Odometry  # noqa: I100 -- ROS messages after rclpy
from sensor_msgs.msg import JointState
from vibrobot_interfaces.msg import LegForces

from vibrobot_ros.cli.demo import DEMO_PUBLISH_RATE_HZ

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')
SHORT_PATH = os.path.join(ROOT, 'config', 'short_path.yaml')
PAPER_PATH = os.path.join(ROOT, 'config', 'paper_path.yaml')

TOPICS = ('/odom', '/tf', '/joint_states', '/leg_forces', '/diagnostics', '/board/status',
          '/board/program')


def _read(recording):
    """Return {topic: [(log_time_ns, schema, data)]} and the summary of the MCAP file."""
    (name,) = [f for f in os.listdir(recording) if f.endswith('.mcap')]
    with open(os.path.join(recording, name), 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        topics = {}
        for schema, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, []).append(
                (message.log_time, schema.name, message.data))
    return topics, summary


def _stamp(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _yaw(q):
    return 2.0 * math.atan2(q.z, q.w)


def _steps(step, size):
    return math.ceil(size / step - 1e-9)


@pytest.fixture(scope='module')
def demo_run(ros_env, tmp_path_factory):
    out = tmp_path_factory.mktemp('demo') / 'run'
    t0 = time.monotonic()
    proc = subprocess.run([VIBROBOT, 'demo', '-o', str(out), '--path', SHORT_PATH],
                          env=ros_env(), capture_output=True, text=True, timeout=600)
    return proc, out, time.monotonic() - t0


def test_demo_runs_the_path_and_prints_the_summary(demo_run):
    proc, out, _ = demo_run
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'segment 1/2' in proc.stdout and 'real-time factor' in proc.stdout  # progress
    assert 'target' in proc.stdout and 'achieved' in proc.stdout              # the table
    summary = json.loads((out / 'summary.json').read_text())
    translate, rotate = summary['segments']
    for seg in (translate, rotate):
        assert set(seg) >= {'target', 'achieved', 'steps', 'step_size'}
    # each segment within max(1 step, 1 %) of its target, the final pose within 1 % of
    # the path's length (the board runs the program; the five processes on two cores
    # change when things happen, not what)
    assert summary['success'] is True and 'success' in proc.stdout
    assert translate['target'] == pytest.approx(100e-6)
    assert abs(translate['achieved'] - 100e-6) <= max(translate['step_size'], 1e-6)
    assert rotate['target'] == pytest.approx(2e-3)
    assert abs(rotate['achieved'] - 2e-3) <= max(rotate['step_size'], 2e-5)
    assert summary['final_error_m'] <= 1e-6
    final = summary['final_pose']
    assert rotate['end_pose'] == final   # the last segment ends where the path ends
    assert rotate['achieved'] == pytest.approx(final['psi_rad'] - translate['end_pose'][
        'psi_rad'], abs=1e-15)
    assert translate['steps'] == _steps(0.7e-6, 100e-6) and rotate['steps'] == 20
    assert set(summary['final_pose']) == {'x_m', 'y_m', 'psi_rad'}
    assert 'final pose' in proc.stdout and 'error' in proc.stdout
    assert summary['real_time_factor'] > 0.2
    for name in ('odometry.png', 'leg_forces.png', 'motor_speeds.png'):
        assert (out / 'plots' / name).stat().st_size > 10_000


def test_demo_recording_has_every_topic_at_its_rate(demo_run):
    proc, out, _ = demo_run
    recording = out / 'recording'
    assert (recording / 'metadata.yaml').exists()
    topics, summary = _read(recording)
    assert summary is not None            # finalized: the file has its summary section
    for topic in TOPICS:
        assert topic in topics, f'{topic} missing from the recording'
    odom = [deserialize_message(d, Odometry) for _, _, d in topics['/odom']]
    stamps = [_stamp(m) for m in odom]
    sim_span = stamps[-1] - stamps[0]
    assert sim_span > 1.0
    # /odom and /joint_states: one per published tick (the demo's 500 Hz of simulation
    # time), never more (a recorder that could not keep up records fewer)
    rate = DEMO_PUBLISH_RATE_HZ
    assert len(odom) <= rate * sim_span + 2
    assert len(odom) >= 0.1 * rate * sim_span
    joints = [deserialize_message(d, JointState) for _, _, d in topics['/joint_states']]
    joint_span = _stamp(joints[-1]) - _stamp(joints[0])
    assert 0.1 * rate * joint_span <= len(joints) <= rate * joint_span + 2
    # the same ticks: every /odom stamp inside the /joint_states window has its JointState
    joint_stamps = {_stamp(m) for m in joints}
    inside = [t for t in stamps if _stamp(joints[0]) <= t <= _stamp(joints[-1])]
    assert sum(t in joint_stamps for t in inside) >= 0.98 * len(inside)
    legs = [deserialize_message(d, LegForces) for _, _, d in topics['/leg_forces']]
    leg_span = _stamp(legs[-1]) - _stamp(legs[0])
    assert 0.1 * 100 * leg_span <= len(legs) <= 100 * leg_span + 2     # 100 Hz
    # the whole path went to the board once, as one program
    assert len(topics['/board/program']) == 1
    # First and last /odom match the summary (start at rest at the origin).
    first, last = odom[0].pose.pose, odom[-1].pose.pose
    assert (first.position.x, first.position.y, _yaw(first.orientation)) == (0.0, 0.0, 0.0)
    final = json.loads((out / 'summary.json').read_text())['final_pose']
    assert last.position.x == pytest.approx(final['x_m'], abs=1e-12)
    assert last.position.y == pytest.approx(final['y_m'], abs=1e-12)
    assert _yaw(last.orientation) == pytest.approx(final['psi_rad'], abs=1e-12)


def test_demo_interrupted_leaves_a_finalized_recording(ros_env, tmp_path):
    out = tmp_path / 'interrupted'
    proc = subprocess.Popen([VIBROBOT, 'demo', '-o', str(out), '--path', PAPER_PATH],
                            env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        lines = []
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if line.startswith('segment 1/3') and 'revolutions 0/' not in line:
                break
        else:
            pytest.fail('no progress: ' + ''.join(lines)[-3000:])
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, ''.join(lines) + rest
    assert 'interrupted' in rest
    topics, summary = _read(out / 'recording')
    assert summary is not None and '/odom' in topics and len(topics['/odom']) > 100
    assert (out / 'summary.json').exists()


def test_demo_recording_opens_with_rosbags(demo_run):
    # rosbags: an independent, pure-Python rosbag2 reader (what users' tools build on).
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores
    proc, out, _ = demo_run
    topics, _ = _read(out / 'recording')
    store = get_typestore(Stores.ROS2_KILTED)
    with Reader(out / 'recording') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for topic in TOPICS:
            assert counts[topic] == len(topics[topic])
        (legs,) = [c for c in reader.connections if c.topic == '/leg_forces']
        assert legs.msgtype == 'vibrobot_interfaces/msg/LegForces'
        assert legs.digest.startswith('RIHS01_')
        # Our own type: rosbags learns it from the definition stored in the bag.
        head, *deps = legs.msgdef.data.split('=' * 80 + '\nMSG: ')
        types = get_types_from_msg(head, legs.msgtype)
        for block in deps:
            name, text = block.split('\n', 1)
            types.update(get_types_from_msg(text, name))
        store.register(types)
        for connection, _, raw in reader.messages(connections=[legs]):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            assert len(msg.normal) == 3 and msg.normal.sum() > 0.0
            break
        (odom,) = [c for c in reader.connections if c.topic == '/odom']
        last = None
        for connection, _, raw in reader.messages(connections=[odom]):
            last = store.deserialize_cdr(raw, connection.msgtype)
    final = json.loads((out / 'summary.json').read_text())['final_pose']
    assert last.pose.pose.position.x == pytest.approx(final['x_m'], abs=1e-12)
