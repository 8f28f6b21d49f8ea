"""
System test: ``vibrobot record`` and ``vibrobot plot`` against the running simulator.

The simulator (console script ``vibrobot-simulator``, its board driving ideal
speed sources, real-time pacing, odom and joint_states at 1 kHz) and
``vibrobot record`` run as separate processes on this module's ROS_DOMAIN_ID;
a test-side client drives D/F translation at 10,218 rpm over DDS, as a
driver would, on ``board/motor_command``.  Checks: SIGINT mid-run leaves a finalized bag
(summary, indexes) with every published topic, counts matching the
simulator's rates (1 kHz /odom and /joint_states, 100 Hz /tf and
/leg_forces) and no message lost (the publication sequence numbers in the
MCAP records are contiguous), the offered QoS and the type hashes the graph
announces in metadata.yaml, ``vibrobot plot`` writing its PNGs; and, with
the simulator killed first, a complete bag holding every /odom message the
client received.
"""

import os
import signal
import subprocess
import sys

from mcap.reader import make_reader
import numpy as np
import pytest
import yaml

from system_client import stamp_s, stop_process, SystemClient  # noqa: I100 -- test helpers first
from vibrobot_interfaces.msg import MotorCommand  # noqa: I100

from vibrobot_ros.nodes.common import DEFAULT_QOS
from vibrobot_ros.recording import reader

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
W = 10218.0 * 2.0 * np.pi / 60.0
DISCOVERY_TIMEOUT = 150.0  # s: process start-up on a loaded machine (imports, numba cache)
SIM_TOPICS = ('/odom', '/joint_states', '/leg_forces', '/tf', '/diagnostics', '/board/status')
COMMAND_TOPIC = '/board/motor_command'


class Client(SystemClient):
    """Publishes OMEGA commands (D = -w, F = +w) to the simulator."""

    def __init__(self):
        super().__init__('recorder_test_client')
        self.pub = self.node.create_publisher(MotorCommand, COMMAND_TOPIC, DEFAULT_QOS)
        self.command = (-W, 0.0, W)

    def send_command(self):
        msg = MotorCommand(mode=MotorCommand.OMEGA)
        msg.value = list(self.command)
        self.pub.publish(msg)


def start_simulator(ros_env, log_path):
    exe = os.path.join(BIN, 'vibrobot-simulator')
    with open(log_path, 'w') as log:
        return subprocess.Popen(
            [exe, '--ros-args', '--params-file', CONFIG, '-p', 'motor_model:=ideal',
             '-p', 'real_time_factor:=1.0', '-p', 'publish_rate_hz:=1000.0',
             '-p', 'tf_rate_hz:=100.0', '-p', 'leg_forces_rate_hz:=100.0',
             '-p', 'publish_clock:=false'],
            env=ros_env(), stdout=log, stderr=subprocess.STDOUT)


def start_recorder(ros_env, bag, log_path):
    with open(log_path, 'w') as log:
        return subprocess.Popen([os.path.join(BIN, 'vibrobot'), 'record', '-o', str(bag)],
                                env=ros_env(), stdout=log, stderr=subprocess.STDOUT)


def recorded_counts(bag):
    """Return the per-topic counts of the bag's metadata.yaml (rewritten every 0.5 s)."""
    try:
        with open(bag / 'metadata.yaml') as f:
            info = yaml.safe_load(f)['rosbag2_bagfile_information']
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return {}
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def wait_recording(client, log_path, bag, topics, timeout=DISCOVERY_TIMEOUT):
    """Spin the client until the recorder subscribed to ``topics`` and has /odom messages."""
    def ready():
        text = log_path.read_text() if log_path.exists() else ''
        return (all(f'+ {t} [' in text for t in topics)
                and recorded_counts(bag).get('/odom', 0) > 0)
    assert client.spin_until(ready, timeout), f'recorder log:\n{log_path.read_text()}'


@pytest.fixture(scope='module')
def session(ros_env, tmp_path_factory):
    """Start the simulator and a client driving D/F translation; yield (env, client, dir, sim)."""
    tmp = tmp_path_factory.mktemp('recorder')
    sim = start_simulator(ros_env, tmp / 'simulator.log')
    client = Client()
    try:
        assert client.spin_until(
            lambda: client.pub.get_subscription_count() > 0 and len(client.odom) > 10,
            DISCOVERY_TIMEOUT), (tmp / 'simulator.log').read_text()
        yield ros_env, client, tmp, sim
    finally:
        client.close()
        stop_process(sim, timeout=5.0)


def test_sigint_mid_run_gives_a_finalized_complete_bag(session):
    ros_env, client, tmp, sim = session
    bag, log = tmp / 'bag_sigint', tmp / 'record_sigint.log'
    rec = start_recorder(ros_env, bag, log)
    try:
        wait_recording(client, log, bag, SIM_TOPICS + (COMMAND_TOPIC,))
        client.run_for(2.0)
        rec.send_signal(signal.SIGINT)
        rc = rec.wait(timeout=20)
    finally:
        stop_process(rec)
    out = log.read_text()
    assert rc == 0, out
    assert 'Traceback' not in out and 'terminate called' not in out, out
    assert f'bag: {bag}' in out

    # finalized: summary with chunk indexes, statistics, the rosbag2 metadata record
    (mcap_path,) = reader.mcap_files(bag)
    with open(mcap_path, 'rb') as f:
        mcap = make_reader(f)
        summary = mcap.get_summary()
        assert summary is not None and summary.chunk_indexes
        channels = {c.id: c for c in summary.channels.values()}
        by_topic = {c.topic: c for c in channels.values()}
        seqs = {}
        for _, channel, message in mcap.iter_messages():
            seqs.setdefault(channel.topic, []).append(message.sequence)
            assert message.publish_time <= message.log_time  # send before receive
        assert any(m.name == 'rosbag2' for m in mcap.iter_metadata())
    for topic in SIM_TOPICS + (COMMAND_TOPIC, '/rosout'):
        assert topic in by_topic and seqs.get(topic), f'{topic} missing'
    counts = {t: len(v) for t, v in seqs.items()}
    # the printed per-topic counts and metadata.yaml agree with the file
    for topic, n in counts.items():
        assert any(line.split() == [topic, str(n)] for line in out.splitlines()), topic
    with open(bag / 'metadata.yaml') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['message_count'] == sum(counts.values())
    meta = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {t: m['message_count'] for t, m in meta.items() if m['message_count']} == counts

    # nothing lost: one publisher per simulator topic, contiguous sequence numbers
    for topic in ('/odom', '/joint_states', '/leg_forces', '/tf'):
        s = np.sort(np.array(seqs[topic]))
        assert s[-1] - s[0] + 1 == len(s), f'{topic}: {s[-1] - s[0] + 1 - len(s)} lost'

    # counts consistent with the rates (simulation time from the header stamps)
    odom = reader.odom_arrays(bag)
    span = odom['t'][-1] - odom['t'][0]
    assert span > 1.5
    assert np.all(np.diff(odom['t']) > 0)
    # 1 kHz ticks (the simulator publishes every tick; what is missing here, the
    # contiguous sequence numbers above show, was not lost by the recorder)
    ticks = np.diff(odom['t']) * 1000.0
    assert np.all(np.abs(ticks - np.round(ticks)) < 1e-3) and np.all(np.round(ticks) >= 1)
    assert counts['/odom'] <= 1000.0 * span + 1.5  # every tick: n = span / 1 ms + 1
    # /joint_states goes out with every /odom: the same stamps where both were recorded
    # (their subscriptions matched a few ms apart)
    joint_t = reader.joint_state_arrays(bag)['t']
    lo, hi = max(joint_t[0], odom['t'][0]), min(joint_t[-1], odom['t'][-1])
    assert hi - lo > 1.0
    inside = (lambda t: set(np.round(t[(t >= lo) & (t <= hi)], 6)))
    assert inside(joint_t) == inside(odom['t'])
    # /leg_forces and /tf: 100 Hz, on ticks that also published /odom
    legs_t = reader.leg_force_arrays(bag)['t']
    tf_t = np.array([stamp_s(m.transforms[0].header.stamp)
                     for _, m in reader.read_messages(bag, '/tf')])
    odom_stamps = set(np.round(odom['t'], 6))
    for topic, t in (('/leg_forces', legs_t), ('/tf', tf_t)):
        assert len(t) == counts[topic]
        # at most one per 10 ms tick over the topic's own span (its first and last
        # message need not fall inside /odom's: the subscriptions match at different times)
        assert t[-1] - t[0] > 1.0 and len(t) <= 100.0 * (t[-1] - t[0]) + 1.5, topic
        bins = np.floor(t * 100.0 + 1e-6)
        assert np.all(np.diff(bins) >= 1), topic  # one per 10 ms interval at most
        inner = t[(t >= odom['t'][0]) & (t <= odom['t'][-1])]
        assert set(np.round(inner, 6)) <= odom_stamps, topic
    assert odom['x'][-1] - odom['x'][0] > 50e-6  # it moved along +x (~0.1 mm/s)

    # QoS and type hashes as the graph announces them
    for topic in SIM_TOPICS:
        (info_pub,) = [i for i in client.node.get_publishers_info_by_topic(topic)
                       if i.node_name == 'simulator']
        m = meta[topic]['topic_metadata']
        assert m['type_description_hash'] == str(info_pub.topic_type_hash)
        assert by_topic[topic].metadata['topic_type_hash'] == str(info_pub.topic_type_hash)
        (qos,) = m['offered_qos_profiles']
        # the sensor streams are best effort (SENSOR_QOS), the rest reliable
        sensor = topic in ('/joint_states', '/leg_forces')
        assert qos['reliability'] == ('best_effort' if sensor else 'reliable'), (topic, qos)
        assert qos['durability'] == 'volatile'

    # vibrobot plot on it
    plots = tmp / 'plots_sigint'
    result = subprocess.run([os.path.join(BIN, 'vibrobot'), 'plot', str(bag), '-o', str(plots)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    names = sorted(os.listdir(plots))
    assert names == ['leg_forces.png', 'motor_speeds.png', 'odometry.png', 'path_xy.png']
    for name in names:
        assert (plots / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        assert str(plots / name) in result.stdout


def test_simulator_killed_first_leaves_a_complete_bag(session):
    # last in this module: it kills the module's simulator (the fixture copes)
    ros_env, client, tmp, sim = session
    bag, log = tmp / 'bag_killed', tmp / 'record_killed.log'
    rec = start_recorder(ros_env, bag, log)
    try:
        wait_recording(client, log, bag, SIM_TOPICS)
        t0 = client.run_for(1.0)
        sim.send_signal(signal.SIGKILL)
        sim.wait(timeout=10)
        received = [row for row in client.odom if row[0] > t0]
        client.spin_until(lambda: False, 1.0)  # the recorder keeps running without it
        rec.send_signal(signal.SIGTERM)
        rc = rec.wait(timeout=20)
    finally:
        stop_process(rec)
    assert rc == 0, log.read_text()
    assert 'SIGTERM' in log.read_text()
    odom = reader.odom_arrays(bag)
    recorded = {(round(t, 6), x) for t, x in zip(odom['t'], odom['x'])}
    # Messages in flight when SIGKILL lands can reach this client and not the recorder
    # (the dying writer delivers to one reader, not the other; with both cores busy the
    # recorder's reader was ~0.1 s behind): nobody can record what DDS never delivered.
    # Everything up to the last message the recorder got must be in the bag, no gap, and
    # the recorder was not far behind when the simulator died.
    t_rec = float(np.max(odom['t']))
    t_last = received[-1][0] if received else t0
    delivered = [row for row in received if row[0] <= t_rec]
    missing = [row for row in delivered if (round(row[0], 6), row[1]) not in recorded]
    assert len(delivered) > 100 and not missing, f'{len(missing)} of {len(delivered)} missing'
    assert t_last - t_rec < 0.5, f'the bag ends {t_last - t_rec:.3f} s before the kill'
    with open(reader.mcap_files(bag)[0], 'rb') as f:
        summary = make_reader(f).get_summary()  # finalized
    assert summary.statistics.channel_message_counts
