"""
``vibrobot record [--topics T ...] [-o DIR]``: record live topics into a rosbag2/MCAP bag.

The rclpy ``recorder`` node of :mod:`vibrobot_ros.recording.recorder` (raw
CDR bytes, the publishers' QoS and type hashes, message definitions) writes
``DIR/metadata.yaml`` and ``DIR/<name>_0.mcap``.  It runs until SIGINT
(Ctrl-C) or SIGTERM, or for ``--duration`` seconds of wall time counted from
the first message it receives (discovery and subscribing come before and do
not count: the bag spans the duration asked for), in the main loop all the
nodes share (one or two signals end it alike), then finishes the file and
prints its path, the message count per topic and the messages it lost (gaps
in the publishers' sequence numbers, also in metadata.yaml's ``custom_data``:
``lost_messages``, ``lost_messages_per_topic``).  rclpy's own
signal handlers are off: a signal only asks the loop to stop, so
the bag is always closed properly; whatever arrived before the signal is in
it (and the file is flushed every ``--flush-period`` seconds, so even a
SIGKILL loses at most that much).

The ROS domain comes from the environment (``ROS_DOMAIN_ID``), as for every
node here; run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
"""

import datetime
import math
import os
import sys

__all__ = ['add_parser', 'default_output', 'run']


def default_output(now=None):
    """Return a new folder name ``vibrobot_<date>-<time>``: ``vibrobot_YYYYMMDD-HHMMSS``."""
    now = now or datetime.datetime.now()
    return os.path.abspath(now.strftime('vibrobot_%Y%m%d-%H%M%S'))


def add_parser(subparsers, common):
    """Register ``vibrobot record``."""
    p = subparsers.add_parser(
        'record', parents=[common],
        help='record live ROS 2 topics into a rosbag2 (MCAP) bag',
        description='Record the topics of the ROS 2 graph (all, or those given) into a '
                    'rosbag2 directory with MCAP storage, until SIGINT/SIGTERM.')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', default=None,
                   help='topics to record (default: every visible topic, also those that '
                        'appear later)')
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='bag directory to create (default: a new vibrobot_YYYYMMDD-HHMMSS '
                        'folder here); must not exist')
    p.add_argument('--duration', type=float, metavar='S', default=None,
                   help='stop S seconds of wall time after the first message received '
                        '(default: until SIGINT/SIGTERM)')
    p.add_argument('--flush-period', type=float, metavar='S', default=0.5,
                   help='write out the open chunk and metadata.yaml every S seconds '
                        '(default 0.5)')
    p.set_defaults(run=run)


def run(args, params):
    """Record until a signal (or --duration); print the bag path and the counts."""
    del params  # the recorder needs no platform parameters
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f'--duration must be a positive number of seconds, got '
                         f'{args.duration!r}')
    if not (math.isfinite(args.flush_period) and args.flush_period > 0):
        raise ValueError(f'--flush-period must be > 0 seconds, got {args.flush_period!r}')
    output = os.path.abspath(args.output) if args.output else default_output()
    if os.path.exists(output):
        raise ValueError(f'-o {output}: exists already; choose a new directory')
    topics = args.topics
    if topics is not None and not all(t.strip() for t in topics):
        raise ValueError('--topics: empty topic name')

    from ..recording.recorder import record

    print(f'vibrobot record: recording to {output} (Ctrl-C to stop)', flush=True)
    path, counts, lost, writer, status = record(
        output, topics=topics, flush_period_s=args.flush_period, duration_s=args.duration,
        args=[], on_topic=lambda topic, type_name: print(f'  + {topic} [{type_name}]',
                                                         flush=True))
    if writer is None:
        return status
    total = sum(counts.values())
    print(f'bag: {path}')
    print(f'{total} messages on {len(counts)} topics:')
    width = max((len(t) for t in counts), default=0)
    for topic in sorted(counts):
        print(f'  {topic:<{width}}  {counts[topic]}')
    uncounted = sorted(writer.losses.uncounted)
    print(f"{sum(lost.values())} messages lost (gaps in the publishers' sequence numbers)"
          + (':' if lost else '') + (f'; not counted on {", ".join(uncounted)}'
                                     if uncounted else ''))
    for topic in sorted(lost):
        print(f'  {topic:<{width}}  {lost[topic]} lost')
    if writer.errors:
        print(f'{writer.errors} messages not written: {writer.last_error}')
    sys.stdout.flush()
    return 0
