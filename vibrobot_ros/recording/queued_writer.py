"""
The recorder's writer, off the subscription path, and its count of lost messages (no ROS).

A subscription callback only hands ``(topic, data, info)`` to
:meth:`QueuedWriter.put` (an append to a queue); a thread of its own writes
the messages into the :class:`~.bag_writer.BagWriter`, so a slow write (a
chunk going to disk, metadata.yaml rewritten) never holds up the executor
that takes the messages from the middleware.

Lost messages are counted from the publishers' sequence numbers: DDS numbers
every sample a writer sends, 1, 2, 3, ... (rclpy hands them over as
``publication_sequence_number`` with the writer's ``publisher_gid``). Per
topic and publisher, a jump from n to m > n + 1 means m - n - 1 samples were
published and not received (a reader queue that overflowed, a best-effort
loss); the first sample of each publisher starts its count (what it sent
before the subscription matched was never meant for this bag). Publishers
whose middleware gives no sequence numbers (0 or missing) are not counted,
and said so (:attr:`QueuedWriter.uncounted`).

With ``duration_ns`` the bag holds the messages received within that long
after the first one (its log time); later ones are not written (and not
lost: they fall after the end of the recording).
"""

import queue
import threading

__all__ = ['LossCounter', 'QueuedWriter']


class LossCounter:
    """Gaps in the publication sequence numbers, per topic and publisher."""

    def __init__(self):
        self._last = {}         # (topic, publisher key) -> last sequence number
        self.lost = {}          # topic -> messages lost
        self.uncounted = set()  # topics with a publisher that gives no sequence numbers

    def see(self, topic, publisher, sequence):
        """Take one received message; return how many of its publisher's were lost before it."""
        if not sequence:
            self.uncounted.add(topic)
            return 0
        key = (topic, publisher)
        last = self._last.get(key)
        self._last[key] = max(sequence, last or 0)
        if last is None or sequence <= last:
            return 0   # the first of this publisher, or a repeat / reordering (not a loss)
        gap = sequence - last - 1
        if gap:
            self.lost[topic] = self.lost.get(topic, 0) + gap
        return gap

    @property
    def total(self):
        """Return the number of messages lost on all topics."""
        return sum(self.lost.values())


def _publisher_key(info):
    gid = info.get('publisher_gid')
    if isinstance(gid, dict):
        gid = gid.get('data', gid.get('gid'))
    try:
        return bytes(gid) if gid is not None else None
    except (TypeError, ValueError):
        return repr(gid)


class QueuedWriter:
    """
    Write ``(topic, data, info)`` items to a BagWriter from a thread; count what was lost.

    ``info``: rclpy's message info (``received_timestamp``,
    ``source_timestamp``, ``publication_sequence_number``, ``publisher_gid``).
    Call :meth:`close` to write what is queued and stop the thread (the
    bag stays open: its owner closes it).
    """

    def __init__(self, bag, duration_ns=None):
        self.bag = bag
        self.duration_ns = None if duration_ns is None else int(duration_ns)
        self.losses = LossCounter()
        self.first_ns = None     # log time of the first message written
        self.past_end = 0        # messages received after first_ns + duration_ns
        self.errors = 0          # messages the bag refused (logged by the owner)
        self.last_error = ''
        self.max_backlog = 0     # most items that waited in the queue at once
        self.first_message = threading.Event()
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name='recorder-writer', daemon=True)
        self._thread.start()

    def put(self, topic, data, info):
        """Queue one received message (any thread; cheap)."""
        self._queue.put((topic, data, info))

    def _run(self):
        while True:
            item = self._queue.get()
            if item is None:
                return
            backlog = self._queue.qsize() + 1
            if backlog > self.max_backlog:
                self.max_backlog = backlog
            self._write(*item)

    def _write(self, topic, data, info):
        log_ns = int(info['received_timestamp'])
        if self.first_ns is None:
            self.first_ns = log_ns
            self.first_message.set()
        elif self.duration_ns is not None and log_ns - self.first_ns > self.duration_ns:
            self.past_end += 1
            return
        sequence = info.get('publication_sequence_number') or 0
        uncounted = len(self.losses.uncounted)
        if self.losses.see(topic, _publisher_key(info), sequence) or \
                len(self.losses.uncounted) != uncounted:   # a copy for metadata.yaml
            self.bag.set_lost(dict(self.losses.lost), sorted(self.losses.uncounted))
        try:
            self.bag.write(topic, data, log_ns, info.get('source_timestamp') or log_ns, sequence)
        except (KeyError, ValueError) as exc:   # a topic not registered, a closed bag
            self.errors += 1
            self.last_error = str(exc)

    def close(self, timeout=30.0):
        """Write everything queued, then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout=timeout)
