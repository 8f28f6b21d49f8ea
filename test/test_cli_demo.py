"""
``vibrobot demo``, the main job, run as a user runs it (issues 5 and 11).

The demo starts the recorder, simulator, driver and planner as processes on
this module's ROS_DOMAIN_ID and runs a path; here the short path of
config/short_path.yaml (100 um, then 2 mrad), so the test takes seconds of
platform time.  The recording is read back with the ``mcap`` reader: every
published topic is there, the message counts fit the rates, and the first and
last /odom match the summary.  A second run is interrupted with SIGINT and
must still leave a finalized, readable recording.

Issue 17: bad input is refused before anything is created or started (a
folder that holds files, a domain id Fast DDS cannot use, a negative timeout,
a 1 km path); Ctrl-C during the start-up still leaves a readable bag, a
summary with ``cancelled: true`` and no tracebacks in the node logs; a node
that dies is named, the others are stopped, the status is 1; success needs
every segment within the tolerances.
"""

import json
import math
import os
import re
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

from vibrobot_ros.cli import main
from vibrobot_ros.cli.demo import DEMO_PUBLISH_RATE_HZ, GOAL_TOLERANCE_M
from vibrobot_ros.recording import reader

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


def _processes_of(out):
    """Pids of the live processes whose command line names the folder ``out``."""
    pids = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                cmdline = f.read().replace(b'\0', b' ').decode(errors='replace')
            with open(f'/proc/{entry}/stat') as f:
                zombie = f.read().rsplit(')', 1)[1].split()[0] == 'Z'
        except OSError:
            continue
        if str(out) in cmdline and not zombie:
            pids.append((int(entry), cmdline))
    return pids


def _start_demo(ros_env, out, *args):
    return subprocess.Popen([VIBROBOT, 'demo', '-o', str(out), *args], env=ros_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _read_until(proc, predicate, timeout=300):
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if predicate(line):
            return lines
    proc.kill()
    pytest.fail('no such line: ' + ''.join(lines)[-3000:])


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
    # progress says what the planner does and why the program has more revolutions
    assert 'waiting for the first feedback' not in proc.stdout
    assert 'program: ' in proc.stdout and 'synchronous start' in proc.stdout
    assert 'speed margin 4 %' in proc.stdout
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['cancelled'] is False and summary['planner_success'] is True
    assert summary['revolutions_total'] >= summary['steps_planned']
    for seg in summary['segments']:
        assert seg['within_tolerance'] is True and seg['end_error_m'] <= GOAL_TOLERANCE_M
        assert set(seg['target_pose']) == {'x_m', 'y_m', 'psi_rad'}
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
    for name in ('odometry.png', 'leg_forces.png', 'motor_speeds.png', 'path_xy.png'):
        assert (out / 'plots' / name).stat().st_size > 10_000


def test_demo_output_spells_micrometres_one_way(demo_run):
    proc, out, _ = demo_run
    text = proc.stdout + proc.stderr + (out / 'summary.json').read_text(encoding='utf-8')
    assert 'µm' in text
    assert not re.search(r'\d um\b', text), re.findall(r'.{40}\d um\b.{20}', text)


def test_demo_plots_zoom_on_the_finest_step_and_fold_the_leg_forces(demo_run):
    from PIL import Image
    _, out, _ = demo_run
    odometry = Image.open(out / 'plots' / 'odometry.png').text['Description']
    # short path: block 1 the translation (0.7 um steps), block 2 the rotation
    zoom = re.search(r'zoom x: block (\d+) \(translation\), (\d+) samples, (\d+) at rest',
                     odometry)
    assert zoom and zoom.group(1) == '1' and int(zoom.group(2)) >= 15, odometry
    assert int(zoom.group(3)) >= 4          # the staircase of single steps
    assert re.search(r'zoom psi: block 2 \(rotation\), (\d+) samples', odometry), odometry
    legs = Image.open(out / 'plots' / 'leg_forces.png').text['Description']
    folded = re.search(r'folded: block 1 \(translation\), (\d+) samples', legs)
    assert folded and int(folded.group(1)) >= 40, legs
    path_xy = Image.open(out / 'plots' / 'path_xy.png').text['Description']
    assert 'planned: 2 waypoints' in path_xy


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
    # Ctrl-C twice: the first cancels the path, the second (while it stops) skips the plots
    out = tmp_path / 'interrupted'
    proc = _start_demo(ros_env, out, '--path', PAPER_PATH)
    try:
        lines = _read_until(proc, lambda line: line.startswith('segment 1/3')
                            and 'revolutions 0/' not in line)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, ''.join(lines) + rest
    assert 'interrupted' in rest and 'Traceback' not in rest
    topics, summary = _read(out / 'recording')
    assert summary is not None and '/odom' in topics and len(topics['/odom']) > 100
    report = json.loads((out / 'summary.json').read_text())
    assert report['cancelled'] is True and report['success'] is False
    assert report['revolutions_done'] > 0 and report['final_pose'] is not None
    assert not _processes_of(out)


def test_demo_interrupted_during_start_up(ros_env, tmp_path):
    # Ctrl-C while the nodes still import: a readable (empty) bag, a summary that says
    # cancelled, no KeyboardInterrupt tracebacks in the node logs, no process left
    out = tmp_path / 'early'
    proc = _start_demo(ros_env, out, '--path', SHORT_PATH)
    try:
        lines = _read_until(proc, lambda line: line.startswith('starting the recorder'))
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, ''.join(lines) + rest
    assert 'Traceback' not in rest
    assert reader.read_metadata(out / 'recording') is not None
    reader.topic_counts(out / 'recording')          # opens: a valid MCAP file
    report = json.loads((out / 'summary.json').read_text())
    assert report['cancelled'] is True and report['success'] is False
    assert len(report['segments']) == 2
    for log in (out / 'logs').iterdir():
        assert 'Traceback' not in log.read_text(errors='replace'), log.name
    assert not _processes_of(out)


def test_demo_names_a_node_that_dies_and_stops_the_others(ros_env, tmp_path):
    out = tmp_path / 'crash'
    proc = _start_demo(ros_env, out, '--path', PAPER_PATH)
    try:
        _read_until(proc, lambda line: line.startswith('segment 1/3'))
        (simulator,) = [pid for pid, cmd in _processes_of(out) if 'nodes.simulator' in cmd]
        os.kill(simulator, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, rest
    assert 'simulator was killed by SIGKILL' in rest and 'Traceback' not in rest
    report = json.loads((out / 'summary.json').read_text())
    assert report['success'] is False and 'simulator' in report['message']
    assert not _processes_of(out)


@pytest.mark.parametrize('case', ['non-empty', 'domain', 'timeout', 'long-path', 'world'])
def test_demo_refuses_bad_input_before_starting_anything(tmp_path, case, capsys):
    out = tmp_path / 'out'
    args = ['--path', SHORT_PATH]
    if case == 'non-empty':
        out.mkdir()
        (out / 'summary.json').write_text('mine')
        (out / 'logs').mkdir()
    elif case == 'domain':
        args += ['--domain-id', '240']
    elif case == 'timeout':
        args += ['--timeout', '-1']
    elif case == 'world':          # two bases on top of each other
        world = tmp_path / 'world.yaml'
        world.write_text('platforms:\n  - {name: r1, pose: [0, 0, 0]}\n'
                         '  - {name: r2, pose: [0.01, 0, 0]}\n')
        args += ['--world', str(world)]
    else:
        path = tmp_path / 'km.yaml'
        path.write_text('segments:\n  - kind: translate\n    distance: 1000.0\n')
        args = ['--path', str(path)]
    # in-process, main() as the console script calls it: refused before anything starts
    status = main(['demo', '-o', str(out), *args])
    captured = capsys.readouterr()
    assert status == 2, captured.out[-2000:] + captured.err[-2000:]
    (line,) = captured.err.strip().splitlines()
    needle = {'non-empty': 'not empty', 'domain': '0-232', 'timeout': '--timeout',
              'long-path': '--max-path-length', 'world': "'r1' and 'r2' overlap"}[case]
    assert needle in line
    if case == 'world':
        assert not out.exists()
    if case == 'non-empty':        # untouched
        assert sorted(os.listdir(out)) == ['logs', 'summary.json']
        assert (out / 'summary.json').read_text() == 'mine' and not os.listdir(out / 'logs')
    else:
        assert not out.exists()
    if case == 'long-path':        # with the time it would take at the largest step
        assert 'largest step' in line and 'revolutions' in line and 'days' in line
    assert not _processes_of(out)


def test_demo_success_needs_every_segment_within_tolerance():
    from vibrobot_ros.cli.demo import _format_table, _summary, GOAL_TOLERANCE_RAD
    from vibrobot_ros.nodes.planner import PLANNER_SPEED_MARGIN
    from vibrobot_ros.params import load_params
    from vibrobot_ros.planning import load_path, plan_path
    from vibrobot_ros.planning.programs import segment_targets
    from vibrobot_ros.board.config import load_board_config
    params = load_params()
    segments, _ = load_path(PAPER_PATH)
    plan = plan_path(params, segments, margin=PLANNER_SPEED_MARGIN)
    targets = segment_targets(plan.segments, (0.0, 0.0, 0.0))
    ends = list(targets)
    ends[1] = (targets[1][0] + 5e-6, targets[1][1], targets[1][2])   # 5 um off, then back
    outcome = {'start': (0.0, 0.0, 0.0), 'ends': ends, 'final': targets[-1], 'success': True,
               'message': 'done', 'revolutions_done': 1519, 'revolutions_total': 1519,
               'sim_duration_s': 12.0, 'wall_duration_s': 12.5}
    report = _summary(segments, plan, outcome, None, False, 20.0, load_board_config())
    assert report['success'] is False and report['planner_success'] is True
    assert report['message'].startswith('segment 2 (rotate) ended 5.000 µm')
    assert [s['within_tolerance'] for s in report['segments']] == [True, False, True]
    assert 'OUT' in _format_table(report)
    outcome['ends'] = list(targets)
    assert _summary(segments, plan, outcome, None, False, 20.0, load_board_config())['success']
    outcome['final'] = (targets[-1][0], targets[-1][1], targets[-1][2] + 2 * GOAL_TOLERANCE_RAD)
    report = _summary(segments, plan, outcome, None, False, 20.0, load_board_config())
    assert report['success'] is False and 'final pose' in report['message']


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
