"""
rosbag2 writer with MCAP storage, in plain Python (no ROS, no rosbag2 needed).

No rosbag2 wheel exists for this ROS 2-from-PyPI setup, so the recorder
writes the bag itself, in the layout rosbag2 Kilted (0.32) writes with its
default MCAP storage plugin, so that ``ros2 bag info`` / ``ros2 bag play``,
Foxglove and the ``mcap`` / ``rosbags`` readers open it::

    <dir>/metadata.yaml      rosbag2_bagfile_information, version 9
    <dir>/<name>_0.mcap      profile 'ros2', uncompressed chunks

MCAP content (as rosbag2_storage_mcap writes it):

- one Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``,
  data the concatenated definition of :func:`message_definition` (the type's
  ``.msg`` text, then for each nested type, depth first, in sorted order and
  each once, a line of 80 ``=``, ``MSG: pkg/Type`` and its text: rosbag2's
  LocalMessageDefinitionSource; ``ros2idl`` with ``IDL:`` sections where only
  an ``.idl`` exists);
- one Channel per topic: message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (the YAML list of the publishers' QoS, the text
  rosbag2 stores) and ``topic_type_hash`` (``RIHS01_<sha256>``);
- Message records with the CDR bytes exactly as received, ``log_time`` = the
  receive time and ``publish_time`` = the publisher's send (source) time, in
  ns since the Unix epoch (rosbag2 >= Jazzy takes both from the middleware's
  message info); ``sequence`` = the publication sequence number where known
  (rosbag2 Kilted writes 0 there: its API has the field but does not fill it);
- on close, the summary (statistics, chunk and message indexes) and a Metadata
  record ``rosbag2`` with ``serialized_metadata`` (the metadata YAML) and
  ``ROS_DISTRO``, as rosbag2 does.

metadata.yaml follows rosbag2_storage's version 9 encoder: QoS policies by
name (``reliable``, ``volatile``, ...), durations as ``{sec, nsec}``
(infinite = 9223372036 s 854775807 ns), ``custom_data``, ``ros_distro``.

Type hashes and definitions come from the installed interface packages:
``share/<pkg>/msg/<Type>.json`` (``type_hashes``, written by rosidl at build
time: the hash the type support reports on the ROS graph) and
``share/<pkg>/msg/<Type>.msg``, found through ``ament_index_python`` (the
``AMENT_PREFIX_PATH``) or else this interpreter's prefix (the venv).

Losing nothing: messages are collected in chunks of at most ``chunk_size``
bytes, and every ``flush_period_s`` of wall time (checked on each write and
by :meth:`BagWriter.maybe_flush`, which a node calls from a timer) the open
chunk is written out, the file flushed to the OS, and metadata.yaml rewritten
(atomically) with the counts so far.  A recorder that is killed outright
(SIGKILL, power loss aside) therefore leaves a bag whose metadata.yaml is
usable and whose .mcap holds every message up to the last flush, readable
front to back (it lacks only the summary: :mod:`.reader` reads it, and
``mcap recover`` rewrites it whole).  Everything short of SIGKILL (SIGINT,
SIGTERM, an exception) goes through :meth:`BagWriter.close`.
"""

import os
import re
import sys
import threading
import time

from mcap.writer import CompressionType, Writer
import yaml

__all__ = ['BagWriter', 'DEFINITION_DELIMITER', 'INFINITE_NS', 'METADATA_VERSION',
           'message_definition', 'qos_profile_dict', 'share_directory', 'type_description_hash']

#: rosbag2_bagfile_information version written by rosbag2 Jazzy and Kilted.
METADATA_VERSION = 9
#: rmw's infinite duration (RMW_DURATION_INFINITE, INT64_MAX ns).
INFINITE_NS = 2 ** 63 - 1
#: The line rosbag2 puts before each nested definition.
DEFINITION_DELIMITER = '=' * 80 + '\n'
ROS_DISTRO = 'kilted'

# rosbag2's LocalMessageDefinitionSource: field types in .msg text and includes in .idl.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
_MAX_DEPTH = 50


def share_directory(package):
    """
    Return ``<prefix>/share/<package>`` of an installed ROS package.

    Looks in the ament index (``AMENT_PREFIX_PATH``) first, then in this
    interpreter's prefix (a venv with the ROS wheels works with no environment
    set).  Raises LookupError naming the package.
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(package)
    except Exception:  # noqa: BLE001 -- not installed, no index, or no AMENT_PREFIX_PATH
        pass
    for prefix in (sys.prefix, os.path.dirname(os.path.dirname(sys.executable))):
        path = os.path.join(prefix, 'share', package)
        if os.path.isdir(path):
            return path
    raise LookupError(f'ROS package {package!r} not found (ament index, {sys.prefix}/share)')


def _split_type(type_name):
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise ValueError(f'type name {type_name!r} is not pkg/Type or pkg/msg/Type')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def _interface_file(type_name, extension):
    package, namespace, name = _split_type(type_name)
    return os.path.join(share_directory(package), namespace, name + extension)


def _read_definition(type_name, fmt):
    path = _interface_file(type_name, '.msg' if fmt == 'MSG' else '.idl')
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except FileNotFoundError:
        raise LookupError(f'no {fmt.lower()} definition of {type_name} at {path}') from None
    package = _split_type(type_name)[0]
    if fmt == 'MSG':
        deps = set()
        for field_type in _MSG_FIELD_TYPE.findall(text):
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    else:
        deps = set(_IDL_INCLUDE.findall(text))
    return text, sorted(deps)


def message_definition(type_name):
    r"""
    Return ``(encoding, text)``: the full definition of a type as rosbag2 stores it.

    ``type_name`` is ``pkg/msg/Type``.  ``encoding`` is ``'ros2msg'``: the
    type's .msg text, then for each nested type (depth first, dependencies
    of one type in sorted order, each type once) ``'\\n'``, 80 ``=``, a line
    ``MSG: pkg/Type`` and its .msg text.  Where a .msg is missing it is
    ``'ros2idl'`` with the .idl texts under ``IDL: pkg/msg/Type`` lines.
    Raises LookupError if neither is installed.
    """
    def build(fmt):
        seen = set()

        def append(name, depth):
            if depth <= 0:
                raise LookupError(f'nested definitions of {type_name} recurse too deep')
            text, deps = _read_definition(name, fmt)
            parts = [text]
            for dep in deps:
                if dep not in seen:
                    seen.add(dep)
                    parts.append(f'\n{DEFINITION_DELIMITER}{fmt}: {dep}\n')
                    parts.append(append(dep, depth - 1))
            return ''.join(parts)
        return append(type_name, _MAX_DEPTH)

    try:
        return 'ros2msg', build('MSG')
    except LookupError:
        text = build('IDL')
        return 'ros2idl', f'{DEFINITION_DELIMITER}IDL: {type_name}\n{text}'


def type_description_hash(type_name):
    """
    Return the RIHS01 type hash of ``pkg/msg/Type`` from its installed ``.json``.

    rosidl writes ``share/<pkg>/msg/<Type>.json`` with ``type_hashes`` at
    build time; the type support (and so ``ros2 topic info -v``) reports the
    same value.  Raises LookupError if the file or the entry is missing.
    """
    import json
    package, namespace, name = _split_type(type_name)
    full = f'{package}/{namespace}/{name}'
    path = _interface_file(type_name, '.json')
    try:
        with open(path, encoding='utf-8') as f:
            hashes = json.load(f).get('type_hashes', [])
    except FileNotFoundError:
        raise LookupError(f'no type description of {full} at {path}') from None
    for entry in hashes:
        if entry.get('type_name') == full:
            return entry['hash_string']
    raise LookupError(f'{path} has no type hash for {full}')


def _duration(ns):
    ns = min(int(ns), INFINITE_NS)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_profile_dict(history='unknown', depth=0, reliability='reliable', durability='volatile',
                     deadline_ns=INFINITE_NS, lifespan_ns=INFINITE_NS, liveliness='automatic',
                     liveliness_lease_duration_ns=INFINITE_NS,
                     avoid_ros_namespace_conventions=False):
    """
    Return one offered QoS profile in rosbag2's metadata form (version 9).

    Policies by rmw's names (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ``unknown``, ...); durations in ns become ``{sec, nsec}``.
    The defaults are what Fast DDS reports for a remote reliable, volatile
    publisher (history unknown, depth 0, infinite durations).
    """
    return {
        'history': str(history), 'depth': int(depth), 'reliability': str(reliability),
        'durability': str(durability), 'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns), 'liveliness': str(liveliness),
        'liveliness_lease_duration': _duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


class _YamlDumper(yaml.SafeDumper):
    """Block-style YAML with ``~`` for null, as yaml-cpp (rosbag2) writes it."""


_YamlDumper.add_representer(
    type(None), lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))


def _dump_yaml(data):
    return yaml.dump(data, Dumper=_YamlDumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def _flow_yaml(data):
    return yaml.safe_dump(data, default_flow_style=True, width=1 << 16).strip()


class _Topic:
    __slots__ = ('name', 'type', 'qos', 'type_hash', 'channel_id', 'count')

    def __init__(self, name, type_name, qos, type_hash, channel_id):
        self.name, self.type, self.qos = name, type_name, qos
        self.type_hash, self.channel_id, self.count = type_hash, channel_id, 0


class BagWriter:
    """
    Write a rosbag2 directory with one MCAP file (see the module docstring).

    ``directory`` must not exist yet (rosbag2 refuses an existing bag too);
    it is created with the MCAP file ``<name>_0.mcap`` (``name`` defaults to
    the directory's base name) and metadata.yaml.  Use as a context manager
    or call :meth:`close`.  Thread-safe (one lock).  Times are ns since the
    Unix epoch.
    """

    def __init__(self, directory, name=None, chunk_size=256 * 1024, flush_period_s=0.5,
                 custom_data=None, ros_distro=ROS_DISTRO, clock=time.monotonic):
        directory = os.path.abspath(os.fspath(directory))
        if os.path.exists(directory):
            raise ValueError(f'output {directory} exists already: choose a new directory')
        if flush_period_s <= 0 or chunk_size <= 0:
            raise ValueError('flush_period_s and chunk_size must be > 0')
        os.makedirs(directory)
        self.directory = directory
        self.name = name or os.path.basename(directory)
        self.relative_path = f'{self.name}_0.mcap'
        self.path = os.path.join(directory, self.relative_path)
        self.metadata_path = os.path.join(directory, 'metadata.yaml')
        self.custom_data = dict(custom_data or {})
        self.ros_distro = ros_distro
        self._flush_period = float(flush_period_s)
        self._clock = clock
        self._lock = threading.Lock()
        self._topics = {}       # name -> _Topic
        self._schemas = {}      # type -> schema id
        self._first = None      # log times [ns]
        self._last = None
        self._count = 0
        self._lost = None       # topic -> messages lost (the recorder's count; None: none)
        self._uncounted = []    # topics whose losses could not be counted
        self._opened_ns = time.time_ns()
        self._closed = False
        self._stream = open(self.path, 'wb')
        self._writer = Writer(self._stream, chunk_size=chunk_size,
                              compression=CompressionType.NONE)
        # Writer.flush() (mcap >= 1.3) ends the open chunk; older writers have none and
        # rely on chunk_size alone.
        self._end_chunk = getattr(self._writer, 'flush', None)
        from mcap import __version__ as mcap_version
        self._writer.start(profile='ros2',
                           library=f'vibrobot_ros bag_writer (mcap-python {mcap_version})')
        self._next_flush = self._clock() + self._flush_period
        self._write_metadata_file()

    # -- topics ---------------------------------------------------------------------
    def add_topic(self, name, type_name, offered_qos_profiles=(), type_hash=None,
                  definition=None):
        """
        Register a topic (one MCAP channel); return its channel id.

        ``type_name``: ``pkg/msg/Type``; ``offered_qos_profiles``: dicts of
        :func:`qos_profile_dict` (the publishers' offers); ``type_hash``: the
        RIHS01 string (default: from the installed .json); ``definition``:
        ``(encoding, text)`` (default: :func:`message_definition`).  A topic
        registered twice keeps its first registration (same type required).
        """
        _split_type(type_name)
        with self._lock:
            self._check_open()
            topic = self._topics.get(name)
            if topic is not None:
                if topic.type != type_name:
                    raise ValueError(f'topic {name} is {topic.type}, not {type_name}')
                return topic.channel_id
            if type_hash is None:
                type_hash = type_description_hash(type_name)
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                encoding, text = definition or message_definition(type_name)
                schema_id = self._writer.register_schema(
                    name=type_name, encoding=encoding, data=text.encode('utf-8'))
                self._schemas[type_name] = schema_id
            qos = [dict(p) for p in offered_qos_profiles]
            channel_id = self._writer.register_channel(
                topic=name, message_encoding='cdr', schema_id=schema_id,
                metadata={'offered_qos_profiles': _dump_yaml(qos) if qos else '',
                          'topic_type_hash': type_hash})
            self._topics[name] = _Topic(name, type_name, qos, type_hash, channel_id)
            return channel_id

    @property
    def topics(self):
        """Return ``{topic: type}`` of the registered topics."""
        with self._lock:
            return {t.name: t.type for t in self._topics.values()}

    def message_counts(self):
        """Return ``{topic: messages written}``."""
        with self._lock:
            return {t.name: t.count for t in self._topics.values()}

    def set_lost(self, lost, uncounted=()):
        """
        Set the messages lost per topic (``{topic: n}``) and the topics not counted.

        They go into metadata.yaml's ``custom_data`` (rosbag2's place for a
        recorder's own string entries): ``lost_messages`` (the total),
        ``lost_messages_per_topic`` (a YAML mapping ``{topic: n}``) and, if
        any, ``lost_messages_not_counted`` (a YAML list of topics).
        """
        with self._lock:
            self._lost = {str(t): int(n) for t, n in dict(lost).items()}
            self._uncounted = sorted(str(t) for t in uncounted)

    def lost_counts(self):
        """Return ``{topic: messages lost}`` as last set by :meth:`set_lost`."""
        with self._lock:
            return dict(self._lost or {})

    @property
    def message_count(self):
        """Return the number of messages written."""
        return self._count

    # -- messages -------------------------------------------------------------------
    def write(self, topic, data, log_time_ns, publish_time_ns=None, sequence=0):
        """
        Append one serialized (CDR) message of a registered topic.

        ``data``: the bytes as received; ``log_time_ns``: receive time;
        ``publish_time_ns``: send time (default: the receive time, as the MCAP
        spec asks); ``sequence``: stored modulo 2**32.
        """
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise KeyError(f'topic {topic!r} not registered (add_topic first)')
            self._writer.add_message(channel_id=entry.channel_id, log_time=log_time_ns,
                                     data=bytes(data), publish_time=publish_time_ns,
                                     sequence=int(sequence) & 0xFFFFFFFF)
            entry.count += 1
            self._count += 1
            if self._first is None or log_time_ns < self._first:
                self._first = log_time_ns
            if self._last is None or log_time_ns > self._last:
                self._last = log_time_ns
            if self._clock() >= self._next_flush:
                self._flush_locked()

    def maybe_flush(self):
        """Flush if ``flush_period_s`` has passed since the last flush (call from a timer)."""
        with self._lock:
            if not self._closed and self._clock() >= self._next_flush:
                self._flush_locked()

    def flush(self):
        """Write the open chunk and metadata.yaml out now (the file stays open)."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self):
        if self._end_chunk is not None:
            self._end_chunk()
        self._stream.flush()
        self._write_metadata_file()
        self._next_flush = self._clock() + self._flush_period

    # -- metadata -------------------------------------------------------------------
    def metadata(self):
        """Return the ``rosbag2_bagfile_information`` mapping (version 9) as of now."""
        start = self._opened_ns if self._first is None else self._first
        duration = 0 if self._first is None else self._last - self._first
        topics = [{
            'topic_metadata': {
                'name': t.name, 'type': t.type, 'serialization_format': 'cdr',
                'offered_qos_profiles': [dict(p) for p in t.qos],
                'type_description_hash': t.type_hash,
            },
            'message_count': t.count,
        } for t in self._topics.values()]
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.relative_path],
            'files': [{
                'path': self.relative_path,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': self._count,
            }],
            'custom_data': self._custom_data() or None,
            'ros_distro': self.ros_distro,
        }

    def _custom_data(self):
        data = dict(self.custom_data)
        if self._lost is not None:
            data['lost_messages'] = str(sum(self._lost.values()))
            data['lost_messages_per_topic'] = _flow_yaml(self._lost)
            if self._uncounted:
                data['lost_messages_not_counted'] = _flow_yaml(self._uncounted)
        return data

    def _write_metadata_file(self):
        text = _dump_yaml({'rosbag2_bagfile_information': self.metadata()})
        tmp = self.metadata_path + '.tmp'
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(text)
        os.replace(tmp, self.metadata_path)

    # -- life cycle -----------------------------------------------------------------
    def _check_open(self):
        if self._closed:
            raise ValueError(f'bag {self.directory} is closed')

    @property
    def closed(self):
        """Return True once :meth:`close` has finished the file."""
        return self._closed

    def close(self):
        """Finish the MCAP file (summary, indexes, rosbag2 metadata record) and metadata.yaml."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                meta = self.metadata()
                self._writer.add_metadata('rosbag2', {
                    'serialized_metadata': _dump_yaml(meta), 'ROS_DISTRO': self.ros_distro})
                self._writer.finish()
                self._stream.flush()
                os.fsync(self._stream.fileno())
            finally:
                self._stream.close()
                self._write_metadata_file()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return f'BagWriter({self.directory!r}, {self._count} messages)'
