"""
System test: ``vibrobot record`` keeps every message of the simulator with both cores busy.

The simulator runs at its default rates (odom, joint_states, /tf, leg_forces
and /clock at 50 Hz, board/status at 10 Hz and on events, /diagnostics at 1 Hz
with the messages it published per topic) and ``vibrobot record --duration 20``
records every topic while two busy-loop processes hold both cores, as on a
user's loaded machine (started once the simulator publishes, so that they load
the recording, not the start-up of the simulator).  One 20 s recording, judged
against what the simulator says it published (its /diagnostics, recorded in
the bag itself): at least 99.9 % of each topic kept between its first and last
report in the bag, the recorder's count of lost messages equal to what is
missing from each publisher's sequence numbers, and the bag's duration within
1 % of ``--duration`` (counted from the first message).
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from system_client import stamp_s, stop_process, SystemClient  # noqa: I100 -- test helpers first

from vibrobot_ros.recording import reader

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
CONFIG = os.path.join(ROOT, 'config', 'platform.yaml')
DURATION_S = 20.0   # s: issue 16's figure (1000 messages of each 50 Hz topic)
TIMEOUT = 150.0      # s: start-up of the processes with both cores busy
SIM_DIAG = 'simulator: simulation'
# the simulator's topics as /diagnostics names them, and how to read a stamp [s]
TOPICS = {
    '/odom': ('odom', lambda m: stamp_s(m.header.stamp)),
    '/joint_states': ('joint_states', lambda m: stamp_s(m.header.stamp)),
    '/tf': ('/tf', lambda m: stamp_s(m.transforms[0].header.stamp)),
    '/leg_forces': ('leg_forces', lambda m: stamp_s(m.header.stamp)),
    '/board/status': ('board/status', lambda m: stamp_s(m.header.stamp)),
    '/clock': ('/clock', lambda m: stamp_s(m.clock)),
}


@pytest.fixture
def busy_cores(exclusive_cpu):
    """
    Start two busy-loop processes, one per core, when called; kill them at the end.

    They are ended by their own ids; no other ROS test runs meanwhile (exclusive_cpu).
    """
    loops = []

    def start():
        loops.extend(subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                     for _ in range(2))
        return loops
    yield start
    for proc in loops:
        proc.kill()
        proc.wait()


def test_a_recording_on_busy_cores_keeps_what_the_simulator_published(
        ros_env, busy_cores, tmp_path):
    with open(tmp_path / 'simulator.log', 'w') as log:
        sim = subprocess.Popen([os.path.join(BIN, 'vibrobot-simulator'), '--ros-args',
                                '--params-file', CONFIG], env=ros_env(), stdout=log,
                               stderr=subprocess.STDOUT)
    client = SystemClient('recorder_load_test_client')
    bag = tmp_path / 'bag'
    try:
        assert client.spin_until(lambda: len(client.odom) > 10, TIMEOUT), \
            (tmp_path / 'simulator.log').read_text()
        client.close()    # the client listens no more: the cores are the loops' and ours
        client = None
        loops = busy_cores()
        result = subprocess.run(
            [os.path.join(BIN, 'vibrobot'), 'record', '-o', str(bag),
             '--duration', str(DURATION_S)],
            env=ros_env(), capture_output=True, text=True, timeout=TIMEOUT + 2 * DURATION_S)
    finally:
        if client is not None:
            client.close()
        stop_process(sim)
    assert all(loop.poll() is None for loop in loops)   # busy all along
    out = result.stdout + result.stderr
    assert result.returncode == 0, out
    assert 'Traceback' not in out, out

    info = reader.read_metadata(bag)
    duration = info['duration']['nanoseconds'] * 1e-9
    assert abs(duration - DURATION_S) <= 0.01 * DURATION_S, duration
    custom = info['custom_data']
    lost = yaml.safe_load(custom['lost_messages_per_topic'])
    assert int(custom['lost_messages']) == sum(lost.values())
    assert f'{custom["lost_messages"]} messages lost' in out

    messages = {topic: [] for topic in TOPICS}
    reports = []
    for topic, msg in ((t, m) for t in list(TOPICS) + ['/diagnostics']
                       for _, m in reader.read_messages(bag, t)):
        if topic == '/diagnostics':
            for status in msg.status:
                if status.name == SIM_DIAG:
                    reports.append({kv.key: kv.value for kv in status.values})
        else:
            messages[topic].append(TOPICS[topic][1](msg))
    assert len(reports) >= DURATION_S - 3, len(reports)
    last = reports[-1]

    sequences = {}
    with open(reader.mcap_files(bag)[0], 'rb') as f:
        from mcap.reader import make_reader
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic in TOPICS:
                sequences.setdefault(channel.topic, []).append(message.sequence)
    figures = {}
    for topic, (name, _) in TOPICS.items():
        stamps = np.array(messages[topic])
        # from the first report after the recorder's subscription to this topic matched
        # (the subscriptions are made one by one, as discovery finds the topics)
        first = next(r for r in reports if float(r['sim_time_s']) >= stamps.min())
        t0, t1 = float(first['sim_time_s']), float(last['sim_time_s'])
        assert t1 - t0 > 0.5 * DURATION_S, (topic, t0, t1)   # the simulation ran on
        published = int(last[f'published {name}']) - int(first[f'published {name}'])
        kept = int(np.count_nonzero((stamps > t0) & (stamps <= t1)))
        seq = np.array(sequences[topic])
        missing = int(seq.max() - seq.min() + 1 - len(seq))   # one publisher: the simulator
        figures[topic] = (kept, published, missing, lost.get(topic, 0))
    for topic, (kept, published, missing, counted) in figures.items():
        assert published > 0, topic
        assert kept >= 0.999 * published, figures
        assert kept <= published, figures
        assert counted == missing, figures        # the recorder says what it lost
        assert published - kept <= missing, figures
    print('kept / published / missing / counted lost per topic:', figures)
