"""
The ``recorder`` node: every topic on the graph (or the ones named) into a rosbag2/MCAP bag.

What ``ros2 bag record`` does, for this ROS-2-from-PyPI setup that has no
rosbag2 (``vibrobot record`` runs it; :class:`RecorderNode` can also run in
another process's executor, e.g. the demo's):

- discovery: every ``discovery_period_s`` (wall time) the node lists the
  graph's topics and subscribes to each new one that has a publisher, has
  one type and whose Python message module imports (the others are
  reported once and left out; a topic without a publisher yet is retried).
  Hidden topics (a name part starting with ``_``, e.g. action internals) are
  left out unless named, as ``ros2 bag record --all`` does;
- subscriptions with ``raw=True``: the callback gets the CDR bytes as they
  came off the wire and only queues them; a thread of its own writes them
  unchanged (no deserialization) into the bag (:mod:`.queued_writer`), so a
  write that takes long never holds up the taking of messages;
- lost messages counted from the publishers' sequence numbers (per topic and
  publisher, :class:`~.queued_writer.LossCounter`) into metadata.yaml's
  ``custom_data`` (``lost_messages``, ``lost_messages_per_topic``) and the
  summary ``vibrobot record`` prints;
- QoS as rosbag2 adapts it to the offers (``Rosbag2QoS::adapt_request_to_offers``):
  reliable if every publisher is reliable, else best effort; transient local
  if every publisher is, else volatile; keep last ``depth`` (default 1000:
  20 s of the simulator's fastest topic at its default 50 Hz, 1 s at 1 kHz,
  so a recorder that the scheduler leaves waiting drops nothing); the publishers'
  offered profiles (``get_publishers_info_by_topic``) go into the metadata;
- times: log time = the middleware's receive time, publish time = the
  publisher's source timestamp, both from the message info (ns since the
  epoch), as rosbag2 >= Jazzy records them; header stamps stay inside the
  data (on this platform they are simulation time);
- the type hash is the one the publishers announce on the graph (equal to
  the installed ``.json``, :func:`~.bag_writer.type_description_hash`).

:func:`record` runs the node in the suite's shared main loop until SIGINT /
SIGTERM or ``duration_s`` after the first message, and always closes the
bag.
"""

import importlib
import threading
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .bag_writer import BagWriter, qos_profile_dict
from .queued_writer import QueuedWriter

__all__ = ['RecorderNode', 'is_hidden', 'qos_to_dict', 'record']

DEFAULT_DEPTH = 1000
DRAIN_NS = 300_000_000   # spinning on after the end of a --duration recording [ns]


def is_hidden(topic):
    """Return True for a hidden topic name (a part starting with ``_``)."""
    return any(part.startswith('_') for part in topic.split('/') if part)


def _policy_name(policy):
    """Return rmw's name of a QoS policy value (``reliable``, ``keep_last``, ...)."""
    name = getattr(policy, 'name', str(policy)).lower()
    return {'reliable': 'reliable', 'best_effort': 'best_effort',
            'system_default': 'system_default', 'best_available': 'best_available',
            'keep_last': 'keep_last', 'keep_all': 'keep_all', 'volatile': 'volatile',
            'transient_local': 'transient_local', 'automatic': 'automatic',
            'manual_by_topic': 'manual_by_topic'}.get(name, 'unknown')


def qos_to_dict(qos):
    """Convert an rclpy QoSProfile into rosbag2's metadata form (:func:`qos_profile_dict`)."""
    return qos_profile_dict(
        history=_policy_name(qos.history), depth=qos.depth,
        reliability=_policy_name(qos.reliability), durability=_policy_name(qos.durability),
        deadline_ns=qos.deadline.nanoseconds, lifespan_ns=qos.lifespan.nanoseconds,
        liveliness=_policy_name(qos.liveliness),
        liveliness_lease_duration_ns=qos.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def _import_type(type_name):
    package, namespace, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{namespace}'), name)


class RecorderNode(Node):
    """
    Subscribe (raw) to the graph's topics and write every message to a :class:`BagWriter`.

    ``bag``: an open BagWriter (the caller closes it, after destroying the
    node, which writes what is still queued); ``topics``: names to record
    (default: all visible topics); ``on_topic(topic, type_name)``: called
    after each new subscription; ``duration_ns``: keep the messages received
    within that long after the first (:class:`~.queued_writer.QueuedWriter`).
    """

    def __init__(self, bag, topics=None, discovery_period_s=0.5, depth=DEFAULT_DEPTH,
                 on_topic=None, node_name='recorder', duration_ns=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self.bag = bag
        bag.set_lost({})
        self.writer = QueuedWriter(bag, duration_ns)
        self._wanted = None if not topics else {self._absolute(t) for t in topics}
        self._depth = int(depth)
        self._on_topic = on_topic
        self._subs = {}
        self._reported = set()
        self._lock = threading.Lock()
        self.discover()
        self._discovery_timer = self.create_timer(discovery_period_s, self.discover)
        self._flush_timer = self.create_timer(0.1, self.bag.maybe_flush)

    def _absolute(self, topic):
        topic = topic.strip()
        return topic if topic.startswith('/') else '/' + topic

    @property
    def recorded_topics(self):
        """Return ``{topic: type}`` subscribed so far."""
        with self._lock:
            return {t: ty for t, (ty, _) in self._subs.items()}

    def _report(self, key, text):
        if key not in self._reported:
            self._reported.add(key)
            self.get_logger().warning(text)

    def discover(self):
        """Subscribe to the new topics of the graph (runs on a timer)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs:
                continue
            if self._wanted is not None:
                if topic not in self._wanted:
                    continue
            elif is_hidden(topic):
                continue
            if len(types) != 1:
                self._report((topic, 'types'), f'not recording {topic}: several types '
                             f'{", ".join(types)} on one topic')
                continue
            self._subscribe(topic, types[0])

    def _subscribe(self, topic, type_name):
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return  # no publisher yet (a subscriber-only topic): QoS unknown, retry later
        try:
            msg_type = _import_type(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self._report((topic, type_name), f'not recording {topic}: type {type_name} is '
                         f'not importable here ({exc})')
            return
        offers = [info.qos_profile for info in infos]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self._depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                        else DurabilityPolicy.VOLATILE))
        hashes = {str(info.topic_type_hash) for info in infos}
        hashes.discard('')
        type_hash = hashes.pop() if len(hashes) == 1 else None
        if type_hash is not None and not type_hash.startswith('RIHS01_'):
            type_hash = None  # (unset on the graph): take the installed one
        try:
            self.bag.add_topic(topic, type_name, [qos_to_dict(q) for q in offers],
                               type_hash=type_hash)
        except (LookupError, ValueError) as exc:
            self._report((topic, 'definition'), f'not recording {topic}: {exc}')
            return
        put = self.writer.put

        def callback(data, info, topic=topic):
            put(topic, data, info)

        sub = self.create_subscription(msg_type, topic, callback, qos, raw=True)
        with self._lock:
            self._subs[topic] = (type_name, sub)
        self.get_logger().info(
            f'recording {topic} ({type_name}, {"reliable" if reliable else "best effort"}, '
            f'{"transient local" if latched else "volatile"})')
        if self._on_topic is not None:
            self._on_topic(topic, type_name)

    def destroy_node(self):
        """Destroy the subscriptions, then write what is still queued."""
        result = super().destroy_node()
        self.writer.close()
        return result


def record(bag_dir, topics=None, on_topic=None, flush_period_s=0.5, duration_s=None,
           args=None):
    """
    Record into a new bag at ``bag_dir`` until SIGINT / SIGTERM (or ``duration_s``).

    The node runs in the main loop every node of the suite shares
    (:func:`vibrobot_ros.nodes.common.run_until_signal`: one or two signals
    end it the same way).  With ``duration_s`` the recording also ends that
    long after its first message (counted from the first message, not from
    the start: discovery and subscription take a while, and a bag of
    ``duration_s`` is what a user asks for); the bag holds what was received
    in that span.  ``args``: rclpy's command-line arguments.  Returns
    ``(bag_path, {topic: message count}, {topic: messages lost}, writer,
    status)`` after the bag is closed (``writer``: the
    :class:`~.queued_writer.QueuedWriter` with its figures; ``status``: the
    loop's exit status); the bag is closed also when an exception escapes.
    """
    from ..nodes.common import run_until_signal
    duration_ns = None if duration_s is None else int(round(duration_s * 1e9))
    bag = BagWriter(bag_dir, flush_period_s=flush_period_s,
                    custom_data={'recorded_by': 'vibrobot record'})
    made = []

    def make_node():
        made.append(RecorderNode(bag, topics=topics, on_topic=on_topic,
                                 duration_ns=duration_ns))
        return made[-1]

    def done(node):
        # the writer cuts at the end exactly; the spinning goes on a little longer, to
        # take what the middleware received before the end and still holds
        first = node.writer.first_ns
        return (duration_ns is not None and first is not None
                and time.time_ns() > first + duration_ns + DRAIN_NS)

    try:
        status = run_until_signal(make_node, 'recorder', args=args, done=done)
    finally:
        bag.close()       # after the node: destroying it writes what is queued
    writer = made[-1].writer if made else None
    return bag.directory, bag.message_counts(), bag.lost_counts(), writer, status
