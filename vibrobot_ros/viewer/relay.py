"""
Forward ROS messages to Foxglove at display rates: the newest one, never a queue (no ROS here).

A :class:`Passthrough` is one ROS topic on the Foxglove WebSocket server, with the
ROS 2 schema (``ros2msg``, the definition rosbag2 stores, from
:func:`vibrobot_ros.recording.message_definition`) and the CDR bytes as they came off
the wire, so the Foxglove app decodes them as it decodes a recording, and one layout
serves both.  :meth:`Passthrough.offer` (the subscription's callback) only keeps the
newest bytes; :meth:`Passthrough.forward` (the display timer) sends them if they are new:
everything in between is dropped, so a 500 Hz stream reaches the viewer at the timer's
rate and the relay never waits for anybody (the server itself drops the oldest message
for a client that does not keep up).  A latched topic (``robot_description``) is sent
again whenever a client subscribes to it (:class:`SubscriptionListener`).
"""

import threading

import foxglove
from foxglove.websocket import ServerListener

from ..recording import message_definition

__all__ = ['Passthrough', 'SubscriptionListener', 'json_channel']


class Passthrough:
    """One ROS topic relayed as CDR bytes: the newest message, at most once per forward."""

    def __init__(self, topic, type_name, latched=False, context=None):
        encoding, text = message_definition(type_name)
        schema = foxglove.Schema(name=type_name, encoding=encoding, data=text.encode('utf-8'))
        self.channel = foxglove.Channel(topic, schema=schema, message_encoding='cdr',
                                        context=context)
        self.topic = topic
        self.type_name = type_name
        self.latched = bool(latched)
        self.received = 0
        self.forwarded = 0
        self._data = None
        self._fresh = False
        self._again = threading.Event()

    def offer(self, data):
        """Keep ``data`` (serialized bytes) as the newest message; the one before is dropped."""
        self._data = bytes(data)
        self._fresh = True
        self.received += 1

    def resend(self):
        """Ask for the newest message again at the next forward (a latched topic's late reader)."""
        if self.latched:
            self._again.set()

    @property
    def latest(self):
        """The newest bytes received, or None."""
        return self._data

    def forward(self):
        """Send the newest message if it was not sent yet (or a resend was asked); True if sent."""
        again = self._again.is_set()
        if not (self._fresh or again) or self._data is None:
            return False
        self._again.clear()
        self._fresh = False
        self.channel.log(self._data)
        self.forwarded += 1
        return True

    @property
    def dropped(self):
        """Messages received and never sent (replaced by a newer one before the next forward)."""
        return max(0, self.received - self.forwarded)


class SubscriptionListener(ServerListener):
    """
    Server callbacks: who watches which topic; a latched topic is resent to a new subscriber.

    The server calls these from its own threads; the counts are read by the display
    timer, which skips the work of a topic nobody watches.
    """

    def __init__(self):
        self._by_topic = {}
        self._lock = threading.Lock()
        self._count = {}

    def add(self, passthrough):
        """Resend ``passthrough``'s newest message to each new subscriber if it is latched."""
        self._by_topic[passthrough.topic] = passthrough

    def subscribers(self, topic):
        """Return the number of client subscriptions to ``topic``."""
        with self._lock:
            return self._count.get(topic, 0)

    def on_subscribe(self, client, channel):
        """Count the subscription; resend a latched topic (at the next forward)."""
        with self._lock:
            self._count[channel.topic] = self._count.get(channel.topic, 0) + 1
        item = self._by_topic.get(channel.topic)
        if item is not None:
            item.resend()

    def on_unsubscribe(self, client, channel):
        """Count the subscription out (also called for a client that disconnects)."""
        with self._lock:
            self._count[channel.topic] = max(0, self._count.get(channel.topic, 0) - 1)


def json_channel(topic, title, properties, context=None):
    """Return a JSON channel with a JSON schema of the given numeric ``properties``."""
    schema = {'title': title, 'type': 'object',
              'properties': {name: {'type': 'number', 'description': text}
                             for name, text in properties.items()}}
    return foxglove.Channel(topic, schema=schema, message_encoding='json', context=context)
