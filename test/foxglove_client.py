"""
Test-side Foxglove WebSocket client: the protocol as the Foxglove app speaks it.

``websockets`` (sync API) with the subprotocol the SDK's server negotiates
(``foxglove.sdk.v1``; ``foxglove.websocket.v1`` offered as well, as older apps do).
Channels arrive in ``advertise`` messages; :meth:`FoxgloveClient.subscribe` asks for
topics; binary ``MessageData`` frames (opcode 1, subscription id u32, log time u64,
payload) are decoded: protobuf channels with classes built from the schema the server
advertised (a FileDescriptorSet), ``json`` channels with json, ``cdr`` ones are left
as bytes (``rclpy.serialization`` decodes them).
"""

import base64
import json
import struct
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
_MESSAGE_DATA = 1


def protobuf_class(schema_name, schema_b64):
    """Return the protobuf message class of an advertised channel's schema."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(files.file)
    while pending:   # dependencies first, whatever the set's order
        progress = False
        for f in list(pending):
            try:
                pool.Add(f)
            except TypeError:
                continue
            pending.remove(f)
            progress = True
        if not progress:
            raise ValueError(f'cannot resolve the schema of {schema_name}')
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class FoxgloveClient:
    """A connection to a Foxglove WebSocket server on localhost."""

    def __init__(self, port, timeout=30.0):
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._connection = connect(f'ws://127.0.0.1:{port}',
                                           subprotocols=SUBPROTOCOLS, open_timeout=5.0,
                                           max_size=None)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.ws = self._connection.__enter__()
        self.subprotocol = self.ws.subprotocol
        self.server_info = None
        self.channels = {}          # topic -> advertised channel (dict)
        self._subs = {}             # subscription id -> (topic, decoder)
        self._classes = {}

    def _handle_text(self, text):
        msg = json.loads(text)
        if msg['op'] == 'serverInfo':
            self.server_info = msg
        elif msg['op'] == 'advertise':
            for channel in msg['channels']:
                self.channels[channel['topic']] = channel
        elif msg['op'] == 'unadvertise':
            gone = set(msg['channelIds'])
            self.channels = {t: c for t, c in self.channels.items() if c['id'] not in gone}

    def wait_channels(self, topics, timeout=30.0):
        """Read until every topic in ``topics`` is advertised; AssertionError on timeout."""
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f'not advertised: {sorted(set(topics) - set(self.channels))}'
                                     f' (have {sorted(self.channels)})')
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                self._handle_text(frame)
        return {t: self.channels[t] for t in topics}

    def _decoder(self, channel):
        if channel['encoding'] == 'protobuf':
            cls = protobuf_class(channel['schemaName'], channel['schema'])
            return cls.FromString
        if channel['encoding'] == 'json':
            return lambda data: json.loads(data.decode('utf-8'))
        return bytes

    def subscribe(self, topics):
        """Subscribe to ``topics`` (advertised already)."""
        subs = []
        for topic in topics:
            channel = self.channels[topic]
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = (topic, self._decoder(channel))
            subs.append({'id': sub_id, 'channelId': channel['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def receive(self, timeout=1.0):
        """Return the next ``(topic, log_time_ns, decoded message)``, or None on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return None
            if isinstance(frame, str):
                self._handle_text(frame)
                continue
            if frame[0] != _MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
            if sub_id in self._subs:
                topic, decode = self._subs[sub_id]
                return topic, log_time, decode(bytes(frame[13:]))

    def close(self):
        """Close the connection."""
        self._connection.__exit__(None, None, None)
