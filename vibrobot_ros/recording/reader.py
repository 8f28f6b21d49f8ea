"""
Read a rosbag2/MCAP recording back: metadata, raw messages, numpy arrays per topic.

``RECORDING`` is a rosbag2 directory (metadata.yaml + .mcap files) or one
.mcap file.  Messages come from the ``mcap`` reader: through the summary's
indexes for a finished file, or front to back for a file whose writer was
killed before it wrote its summary (:func:`iter_raw` then stops at the
first incomplete record: everything before it is intact).

Decoding uses ``rclpy.serialization.deserialize_message`` with the installed
message classes: the same C type support that serialized the bytes, exact
for every type on this platform's graph and fast (a few us per message),
where a pure-Python CDR decoder (``mcap_ros2``) would be a second
implementation, a new dependency and slower.  Only this module's decoding
functions import rclpy.

The ``*_arrays`` helpers turn the platform's topics into numpy arrays with
the time base ``t`` = the header stamp [s] (simulation time on this
platform): :func:`odom_arrays` (/odom), :func:`leg_force_arrays`
(/leg_forces), :func:`joint_state_arrays` (/joint_states).
"""

import glob
import importlib
import math
import os

from mcap.reader import NonSeekingReader, SeekingReader
import numpy as np
import yaml

__all__ = [
    'MCAP_MAGIC', 'RecordingError', 'decode', 'iter_raw', 'joint_state_arrays',
    'leg_force_arrays', 'mcap_files', 'message_class', 'odom_arrays', 'read_messages',
    'read_metadata', 'topic_counts', 'topic_types',
]


#: The first bytes of every MCAP file (its magic).
MCAP_MAGIC = b'\x89MCAP0\r\n'


class RecordingError(ValueError):
    """A recording that cannot be read; the message names the file and the reason."""


def _check_mcap(path):
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise RecordingError(f'{path}: cannot read: {exc.strerror or exc}') from None
    if head != MCAP_MAGIC:
        raise RecordingError(f'{path}: not a recording (no MCAP file: a rosbag2 directory '
                             'or an .mcap file is expected)')
    return path


def mcap_files(recording):
    """
    Return the .mcap files of a recording (a bag directory or one .mcap file).

    RecordingError (a ValueError) if ``recording`` is neither, or a file in it
    does not start with the MCAP magic.
    """
    recording = os.fspath(recording)
    if os.path.isfile(recording):
        return [_check_mcap(recording)]
    if not os.path.isdir(recording):
        raise RecordingError(f'{recording}: no such recording (a bag directory or .mcap file)')
    meta = read_metadata(recording)
    if meta is not None:
        paths = [os.path.join(recording, p) for p in meta.get('relative_file_paths') or []]
        paths = [p for p in paths if os.path.isfile(p)]
        if paths:
            return [_check_mcap(p) for p in paths]
    paths = sorted(glob.glob(os.path.join(recording, '*.mcap')))
    if not paths:
        raise RecordingError(f'{recording}: not a recording (no .mcap file in this directory)')
    return [_check_mcap(p) for p in paths]


def read_metadata(recording):
    """Return ``rosbag2_bagfile_information`` of a bag directory's metadata.yaml, or None."""
    path = os.path.join(os.fspath(recording), 'metadata.yaml')
    if not os.path.isfile(path):
        return None
    with open(path, encoding='utf-8') as f:
        data = yaml.safe_load(f) or {}
    return data.get('rosbag2_bagfile_information')


def iter_raw(recording, topics=None):
    """
    Yield ``(topic, type_name, log_time_ns, publish_time_ns, data)`` for each message.

    In file order (log time order within a finished file's chunks).
    ``topics``: an iterable of topic names to keep (default all).
    """
    wanted = None if topics is None else set(topics)
    for path in mcap_files(recording):
        with open(path, 'rb') as stream:
            try:
                reader = SeekingReader(stream)
                summary = reader.get_summary()
            except Exception:  # noqa: BLE001 -- no footer/summary: an unfinished file
                summary = None
            if summary is not None and summary.chunk_indexes:
                items = reader.iter_messages(topics=wanted and sorted(wanted))
                yield from _rows(items, wanted)
            else:
                stream.seek(0)
                yield from _rows_linear(NonSeekingReader(stream, validate_crcs=True), wanted)


def _rows(items, wanted):
    for schema, channel, message in items:
        if wanted is None or channel.topic in wanted:
            yield (channel.topic, schema.name if schema else '', message.log_time,
                   message.publish_time, message.data)


def _rows_linear(reader, wanted):
    """Read front to back; stop quietly at a truncated tail (the writer was killed)."""
    items = reader.iter_messages(log_time_order=False)  # (sorting would read to the end)
    while True:
        try:
            schema, channel, message = next(items)
        except StopIteration:
            return
        except Exception:  # noqa: BLE001 -- EndOfFile: incomplete last record, no footer
            return
        if wanted is None or channel.topic in wanted:
            yield (channel.topic, schema.name if schema else '', message.log_time,
                   message.publish_time, message.data)


def topic_types(recording):
    """Return ``{topic: type}`` of the recording's channels that hold messages."""
    return {topic: type_name for topic, type_name, *_ in iter_raw(recording)}


def topic_counts(recording):
    """Return ``{topic: number of messages}`` counted in the .mcap files."""
    counts = {}
    for topic, *_ in iter_raw(recording):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def message_class(type_name):
    """Return the Python class of ``pkg/msg/Type`` (ImportError if not installed)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3:
        raise ValueError(f'type name {type_name!r} is not pkg/msg/Type')
    module = importlib.import_module(f'{parts[0]}.{parts[1]}')
    try:
        return getattr(module, parts[2])
    except AttributeError:
        raise ImportError(f'{parts[0]}.{parts[1]} has no type {parts[2]}') from None


def decode(type_name, data):
    """Deserialize CDR ``data`` of ``type_name`` into its message object."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(bytes(data), message_class(type_name))


def read_messages(recording, topic):
    """Return ``[(log_time_ns, message)]`` of one topic, decoded."""
    rows = []
    cls = None
    from rclpy.serialization import deserialize_message
    for _, type_name, log_time, _, data in iter_raw(recording, [topic]):
        if cls is None:
            cls = message_class(type_name)
        rows.append((log_time, deserialize_message(data, cls)))
    return rows


def _stamp(header):
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _sorted(arrays):
    order = np.argsort(arrays['t'], kind='stable')
    return {key: value[order] if isinstance(value, np.ndarray) and len(value) == len(order)
            else value for key, value in arrays.items()}


def odom_arrays(recording, topic='/odom'):
    """
    Return nav_msgs/Odometry as arrays, or None if the topic has no messages.

    Keys: ``t`` [s, header stamp], ``x``, ``y`` [m], ``psi`` [rad, yaw of the
    orientation quaternion, unwrapped], ``vx``, ``vy`` [m/s], ``wz`` [rad/s]
    (the twist, in ``child_frame_id``), ``log_time`` [ns].
    """
    rows = read_messages(recording, topic)
    if not rows:
        return None
    out = {k: np.empty(len(rows)) for k in ('t', 'x', 'y', 'psi', 'vx', 'vy', 'wz')}
    out['log_time'] = np.empty(len(rows), dtype=np.int64)
    for i, (log_time, msg) in enumerate(rows):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        tw = msg.twist.twist
        out['t'][i], out['x'][i], out['y'][i] = _stamp(msg.header), p.x, p.y
        out['psi'][i] = math.atan2(2.0 * (q.w * q.z + q.x * q.y),
                                   1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        out['vx'][i], out['vy'][i], out['wz'][i] = tw.linear.x, tw.linear.y, tw.angular.z
        out['log_time'][i] = log_time
    out = _sorted(out)
    out['psi'] = np.unwrap(out['psi'])
    return out


def leg_force_arrays(recording, topic='/leg_forces'):
    """
    Return vibrobot_interfaces/LegForces as arrays, or None if the topic is empty.

    Keys: ``t`` [s], ``normal`` (n, 3) [N] per leg A, B, C, ``friction``
    (n, 3, 2) [N] (x, y in base_link), ``sliding`` (n, 3) bool, ``state``
    (n,) uint8, ``mode`` (n,) str, ``log_time`` [ns].
    """
    rows = read_messages(recording, topic)
    if not rows:
        return None
    n = len(rows)
    out = {'t': np.empty(n), 'normal': np.empty((n, 3)), 'friction': np.empty((n, 3, 2)),
           'sliding': np.zeros((n, 3), dtype=bool), 'state': np.empty(n, dtype=np.uint8),
           'mode': np.empty(n, dtype=object), 'log_time': np.empty(n, dtype=np.int64)}
    for i, (log_time, msg) in enumerate(rows):
        out['t'][i] = _stamp(msg.header)
        out['normal'][i] = list(msg.normal)
        out['friction'][i] = [(v.x, v.y) for v in msg.friction]
        out['sliding'][i] = [bool(v) for v in msg.sliding]
        out['state'][i] = msg.state
        out['mode'][i] = msg.mode
        out['log_time'][i] = log_time
    return _sorted(out)


def joint_state_arrays(recording, topic='/joint_states'):
    """
    Return sensor_msgs/JointState as arrays, or None if the topic is empty.

    Keys: ``t`` [s], ``names`` (the joint names of the first message),
    ``position`` [rad], ``velocity`` [rad/s], ``effort`` [N m], each (n, joints)
    in the order of ``names`` (NaN where a message lacks a joint or a field),
    ``log_time`` [ns].
    """
    rows = read_messages(recording, topic)
    if not rows:
        return None
    names = list(rows[0][1].name)
    n, m = len(rows), len(names)
    out = {'t': np.empty(n), 'names': names, 'log_time': np.empty(n, dtype=np.int64)}
    for field in ('position', 'velocity', 'effort'):
        out[field] = np.full((n, m), np.nan)
    for i, (log_time, msg) in enumerate(rows):
        out['t'][i] = _stamp(msg.header)
        out['log_time'][i] = log_time
        index = {name: j for j, name in enumerate(msg.name)}
        for field in ('position', 'velocity', 'effort'):
            values = list(getattr(msg, field))
            for k, name in enumerate(names):
                j = index.get(name)
                if j is not None and j < len(values):
                    out[field][i, k] = values[j]
    return _sorted(out)
