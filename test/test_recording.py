"""
Unit tests of the rosbag2/MCAP bag writer and reader (vibrobot_ros.recording).

Checked against the formats themselves: metadata.yaml as rosbag2 (version
9) writes it, the concatenated message definitions rosbag2 stores (built
independently here from the installed .msg files), type hashes equal to the
installed rosidl .json files and to what the ROS 2 type support announces
on the graph, read-back with the ``mcap`` library's readers (summary,
channels, schemas, the rosbag2 metadata record, the CDR bytes unchanged),
a writer killed with SIGKILL after a flush leaving every flushed message
readable, and ``plot_recording`` on a recording that lacks a topic.
"""

import json
import math
import os
import re
import signal
import subprocess
import sys

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader, NonSeekingReader
import pytest
import yaml

from diagnostic_msgs.msg import DiagnosticArray  # noqa: I100 -- ROS messages after mcap
from nav_msgs.msg import Odometry
import rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.msg import LegForces

from vibrobot_ros.plotting.recording import plot_recording
from vibrobot_ros.recording import bag_writer, reader
from vibrobot_ros.recording.bag_writer import BagWriter, INFINITE_NS, qos_profile_dict
from vibrobot_ros.recording.recorder import qos_to_dict

VENV_SHARE = os.path.join(sys.prefix, 'share')
TYPES = {
    '/odom': 'nav_msgs/msg/Odometry', '/joint_states': 'sensor_msgs/msg/JointState',
    '/leg_forces': 'vibrobot_interfaces/msg/LegForces', '/tf': 'tf2_msgs/msg/TFMessage',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
CLASSES = {'/odom': Odometry, '/joint_states': JointState, '/leg_forces': LegForces,
           '/tf': TFMessage, '/diagnostics': DiagnosticArray}
T0 = 1_700_000_000_000_000_000  # ns since the epoch


def installed_hash(type_name):
    pkg, ns, name = type_name.split('/')
    with open(os.path.join(VENV_SHARE, pkg, ns, name + '.json')) as f:
        hashes = json.load(f)['type_hashes']
    (entry,) = [h for h in hashes if h['type_name'] == type_name]
    return entry['hash_string']


def odom(t, x, y, psi):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(psi / 2), math.cos(psi / 2)
    msg.twist.twist.linear.x = 1e-4
    return msg


def joints(t, speeds):
    msg = JointState(name=['motor_d', 'motor_e', 'motor_f'])
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    msg.position, msg.velocity, msg.effort = [0.0] * 3, list(speeds), [0.0] * 3
    return msg


QOS = [qos_profile_dict(reliability='reliable', durability='volatile')]


@pytest.fixture
def small_bag(tmp_path):
    """Write /odom (20 messages) and /joint_states (10); return (dir, {topic: [(t, bytes)]})."""
    sent = {'/odom': [], '/joint_states': []}
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.add_topic('/odom', TYPES['/odom'], QOS)
        bag.add_topic('/joint_states', TYPES['/joint_states'], QOS * 2)
        for i in range(20):
            t = 0.001 * i
            data = serialize_message(odom(t, 1e-6 * i, -2e-7 * i, 1e-4 * i))
            bag.write('/odom', data, T0 + 1_000_000 * i, T0 + 1_000_000 * i - 500, i + 1)
            sent['/odom'].append((T0 + 1_000_000 * i, data))
            if i % 2 == 0:
                data = serialize_message(joints(t, [-1070.0, 0.0, 1070.0]))
                bag.write('/joint_states', data, T0 + 1_000_000 * i + 10)
                sent['/joint_states'].append((T0 + 1_000_000 * i + 10, data))
    return path, sent


def test_metadata_yaml_fields(small_bag):
    path, sent = small_bag
    assert sorted(os.listdir(path)) == ['bag_0.mcap', 'metadata.yaml']
    with open(path / 'metadata.yaml') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 30
    assert info['starting_time'] == {'nanoseconds_since_epoch': T0}
    assert info['duration'] == {'nanoseconds': 19_000_000}  # last - first log time
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert info['files'] == [{'path': 'bag_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': T0},
                              'duration': {'nanoseconds': 19_000_000}, 'message_count': 30}]
    assert info['ros_distro'] == 'kilted'
    assert 'custom_data' in info
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {k: v['message_count'] for k, v in topics.items()} == {'/odom': 20,
                                                                  '/joint_states': 10}
    meta = topics['/odom']['topic_metadata']
    assert meta['type'] == 'nav_msgs/msg/Odometry'
    assert meta['serialization_format'] == 'cdr'
    assert meta['type_description_hash'] == installed_hash('nav_msgs/msg/Odometry')
    (qos,) = meta['offered_qos_profiles']
    assert qos == {
        'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'volatile',
        'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
        'avoid_ros_namespace_conventions': False}
    assert len(topics['/joint_states']['topic_metadata']['offered_qos_profiles']) == 2


def msg_text(type_name):
    pkg, name = type_name.split('/')[0], type_name.split('/')[-1]
    with open(os.path.join(VENV_SHARE, pkg, 'msg', name + '.msg')) as f:
        return f.read()


def nested_types(type_name):
    """Return the non-primitive field types of a .msg, as pkg/Type (independent parser)."""
    pkg = type_name.split('/')[0]
    out = set()
    for line in msg_text(type_name).splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line.split()[1 if len(line.split()) > 1 else 0]:
            continue
        field_type = re.sub(r'\[.*\]$', '', line.split()[0])
        if field_type.split('<=')[0] in ('bool', 'byte', 'char', 'float32', 'float64', 'int8',
                                         'uint8', 'int16', 'uint16', 'int32', 'uint32',
                                         'int64', 'uint64', 'string', 'wstring'):
            continue
        out.add(field_type if '/' in field_type else f'{pkg}/{field_type}')
    return out


@pytest.mark.parametrize('type_name', sorted(set(TYPES.values())))
def test_schema_text_is_the_concatenated_definition(type_name):
    encoding, text = bag_writer.message_definition(type_name)
    assert encoding == 'ros2msg'
    sections = text.split('\n' + '=' * 80 + '\n')
    assert sections[0] == msg_text(type_name)
    names = []
    for section in sections[1:]:
        header, _, body = section.partition('\n')
        assert header.startswith('MSG: ')
        names.append(header[len('MSG: '):])
        assert body == msg_text(names[-1])
    assert len(names) == len(set(names)), 'a nested type appears twice'
    # closure: every nested type of every section has a section, and nothing else does
    wanted, todo = set(), [type_name]
    while todo:
        for dep in nested_types(todo.pop()):
            if dep not in wanted:
                wanted.add(dep)
                todo.append(dep)
    assert set(names) == wanted


def test_odometry_definition_order_is_rosbag2s():
    # depth first, the dependencies of each type in sorted order (rosbag2's std::set)
    _, text = bag_writer.message_definition('nav_msgs/msg/Odometry')
    assert re.findall(r'^MSG: (.+)$', text, re.M) == [
        'geometry_msgs/PoseWithCovariance', 'geometry_msgs/Pose', 'geometry_msgs/Point',
        'geometry_msgs/Quaternion', 'geometry_msgs/TwistWithCovariance', 'geometry_msgs/Twist',
        'geometry_msgs/Vector3', 'std_msgs/Header', 'builtin_interfaces/Time']


def test_type_hashes_equal_installed_json_and_the_graph(ros_domain_id):
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('hash_probe', context=context)
    try:
        for topic, cls in CLASSES.items():
            node.create_publisher(cls, '/hash_probe' + topic, QoSProfile(depth=1))
        for topic, type_name in TYPES.items():
            ours = bag_writer.type_description_hash(type_name)
            assert ours == installed_hash(type_name)
            (info,) = node.get_publishers_info_by_topic('/hash_probe' + topic)
            assert str(info.topic_type_hash) == ours, type_name
            # the offered profile of a local publisher converts to rosbag2's form
            qos = qos_to_dict(info.qos_profile)
            assert qos['reliability'] == 'reliable' and qos['durability'] == 'volatile'
            assert qos['deadline'] == {'sec': INFINITE_NS // 10**9, 'nsec': INFINITE_NS % 10**9}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_read_back_with_mcap_reader(small_bag):
    path, sent = small_bag
    with open(path / 'bag_0.mcap', 'rb') as f:
        mcap = make_reader(f)
        assert mcap.get_header().profile == 'ros2'
        summary = mcap.get_summary()
        assert summary.statistics.message_count == 30
        assert summary.chunk_indexes, 'no chunk index: not seekable'
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {'/odom', '/joint_states'}
        for topic, channel in channels.items():
            assert channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'] == installed_hash(TYPES[topic])
            qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert qos[0]['reliability'] == 'reliable'
            schema = summary.schemas[channel.schema_id]
            assert schema.name == TYPES[topic] and schema.encoding == 'ros2msg'
            assert schema.data.decode() == bag_writer.message_definition(TYPES[topic])[1]
        got = {'/odom': [], '/joint_states': []}
        for _, channel, message in mcap.iter_messages():
            got[channel.topic].append((message.log_time, message.data))
            if channel.topic == '/odom':
                assert message.publish_time == message.log_time - 500
                assert message.sequence == len(got['/odom'])
            else:
                assert message.publish_time == message.log_time
        assert got == sent  # the bytes exactly as written, in log time order
        (record,) = [m for m in mcap.iter_metadata() if m.name == 'rosbag2']
        inner = yaml.safe_load(record.metadata['serialized_metadata'])
        assert inner['message_count'] == 30 and inner['version'] == 9
        assert record.metadata['ROS_DISTRO'] == 'kilted'


def test_reader_arrays(small_bag):
    path, _ = small_bag
    assert reader.topic_counts(path) == {'/odom': 20, '/joint_states': 10}
    o = reader.odom_arrays(path)
    assert o['t'] == pytest.approx([0.001 * i for i in range(20)], abs=1e-9)
    assert o['x'] == pytest.approx([1e-6 * i for i in range(20)])
    assert o['y'] == pytest.approx([-2e-7 * i for i in range(20)])
    assert o['psi'] == pytest.approx([1e-4 * i for i in range(20)], abs=1e-12)
    j = reader.joint_state_arrays(path)
    assert j['names'] == ['motor_d', 'motor_e', 'motor_f']
    assert j['velocity'].shape == (10, 3) and j['velocity'][3, 2] == 1070.0
    assert reader.leg_force_arrays(path) is None


def test_existing_directory_and_unknown_topic_are_refused(tmp_path):
    with pytest.raises(ValueError, match='exists already'):
        BagWriter(tmp_path)
    with BagWriter(tmp_path / 'b') as bag:
        with pytest.raises(KeyError, match='not registered'):
            bag.write('/nope', b'\0\1\0\0', T0)
        with pytest.raises(LookupError):
            bag.add_topic('/x', 'no_such_pkg/msg/Nothing')
    with pytest.raises(ValueError, match='closed'):
        bag.write('/odom', b'', T0)


KILLED_WRITER = r"""
import os, signal, sys
from rclpy.serialization import serialize_message
from nav_msgs.msg import Odometry
from vibrobot_ros.recording.bag_writer import BagWriter
bag = BagWriter(sys.argv[1], flush_period_s=3600.0)
bag.add_topic('/odom', 'nav_msgs/msg/Odometry')
for i in range(int(sys.argv[2])):
    msg = Odometry()
    msg.pose.pose.position.x = float(i)
    bag.write('/odom', serialize_message(msg), 1_000_000 * (i + 1))
bag.flush()
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_after_flush_loses_nothing_flushed(tmp_path):
    path = tmp_path / 'killed'
    result = subprocess.run([sys.executable, '-c', KILLED_WRITER, str(path), '250'],
                            capture_output=True, timeout=60)
    assert result.returncode == -signal.SIGKILL, result.stderr.decode()
    with open(path / 'metadata.yaml') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert info['message_count'] == 250
    assert info['topics_with_message_count'][0]['message_count'] == 250
    # no summary / footer: read front to back, every flushed message is there
    o = reader.odom_arrays(path)
    assert list(o['x']) == [float(i) for i in range(250)]
    with open(path / 'killed_0.mcap', 'rb') as f:
        messages = NonSeekingReader(f).iter_messages(log_time_order=False)
        count = 0
        with pytest.raises(EndOfFile):  # the file ends where the writer was killed
            for _ in messages:
                count += 1
    assert count == 250


def test_plot_recording_skips_missing_topics(small_bag, tmp_path):
    path, _ = small_bag
    said = []
    paths = plot_recording(path, tmp_path / 'plots', log=said.append)
    assert [os.path.basename(p) for p in paths] == ['odometry.png', 'path_xy.png',
                                                    'motor_speeds.png']
    for p in paths:
        with open(p, 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    assert any('/leg_forces' in line and 'skipping' in line for line in said)


def _info(t_ns, seq, gid=b'A'):
    return {'received_timestamp': t_ns, 'source_timestamp': t_ns - 1000,
            'publication_sequence_number': seq, 'publisher_gid': {'data': gid}}


def test_queued_writer_counts_sequence_gaps_per_publisher_and_writes_them(tmp_path):
    from vibrobot_ros.recording.queued_writer import QueuedWriter
    bag = BagWriter(tmp_path / 'bag')
    bag.add_topic('/odom', TYPES['/odom'])
    bag.add_topic('/diagnostics', TYPES['/diagnostics'])
    bag.set_lost({})
    writer = QueuedWriter(bag)
    data = serialize_message(odom(0.0, 0.0, 0.0, 0.0))
    diag = serialize_message(DiagnosticArray())
    # /odom from one publisher: 10..19, then 23..25 (3 lost), a repeat of 25 (not a loss)
    for k, seq in enumerate([*range(10, 20), 23, 24, 25, 25]):
        writer.put('/odom', data, _info(T0 + k * 20_000_000, seq))
    # /diagnostics from two publishers, interleaved; B loses 2 (5 -> 8), A none
    for k, (gid, seq) in enumerate([(b'A', 1), (b'B', 4), (b'A', 2), (b'B', 5), (b'A', 3),
                                    (b'B', 8)]):
        writer.put('/diagnostics', diag, _info(T0 + k * 1000, seq, gid))
    writer.put('/diagnostics', diag, _info(T0 + 10_000, 0, b'C'))   # no sequence numbers
    writer.close()
    assert writer.losses.lost == {'/odom': 3, '/diagnostics': 2}
    assert writer.losses.uncounted == {'/diagnostics'}
    bag.close()
    custom = reader.read_metadata(tmp_path / 'bag')['custom_data']
    assert custom['lost_messages'] == '5'
    assert yaml.safe_load(custom['lost_messages_per_topic']) == {'/odom': 3, '/diagnostics': 2}
    assert yaml.safe_load(custom['lost_messages_not_counted']) == ['/diagnostics']
    with open(reader.mcap_files(tmp_path / 'bag')[0], 'rb') as f:
        seqs = [m.sequence for _, c, m in make_reader(f).iter_messages() if c.topic == '/odom']
    assert sorted(seqs) == [*range(10, 20), 23, 24, 25, 25]   # every message kept


def test_queued_writer_keeps_the_duration_from_the_first_message(tmp_path):
    from vibrobot_ros.recording.queued_writer import QueuedWriter
    bag = BagWriter(tmp_path / 'bag')
    bag.add_topic('/odom', TYPES['/odom'])
    writer = QueuedWriter(bag, duration_ns=1_000_000_000)
    data = serialize_message(odom(0.0, 0.0, 0.0, 0.0))
    for k in range(80):                                  # 1.58 s at 50 Hz
        writer.put('/odom', data, _info(T0 + k * 20_000_000, k + 1))
    writer.close()
    bag.close()
    info = reader.read_metadata(tmp_path / 'bag')
    assert info['message_count'] == 51 and writer.past_end == 29   # 0 .. 1.00 s
    assert info['duration']['nanoseconds'] == 1_000_000_000
    assert info['starting_time']['nanoseconds_since_epoch'] == T0
    assert 'lost_messages' not in (info['custom_data'] or {})     # not a recorder's bag
