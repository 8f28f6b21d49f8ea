"""
``vibrobot plot`` and the figures of a recording (issue 17).

Exit statuses: a file or folder that is not a recording is refused (2) and
no folder is created; a recording with none of the platform's topics plots
nothing (1).  The figures are checked on a synthetic recording made with the
physics of a stepping platform: three revolutions per 500 Hz sample period
as the demo records it, the platform at rest once per revolution, leg forces
at 100 Hz that repeat every revolution.  The zoom of odometry.png lies in
the block with the finest step and holds a staircase of rest samples;
leg_forces.png folds the 100 Hz samples into one revolution; path_xy.png
draws the planned waypoints.
"""

import math
import os
import subprocess
import sys

import numpy as np
from PIL import Image
import pytest

from nav_msgs.msg import Odometry  # noqa: I100 -- ROS messages after the libraries
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from vibrobot_interfaces.msg import LegForces

from vibrobot_ros.cli import main
from vibrobot_ros.plotting.recording import fold_by_phase, motion_blocks, plot_recording
from vibrobot_ros.plotting.recording import zoom_window
from vibrobot_ros.recording import reader
from vibrobot_ros.recording.bag_writer import BagWriter, qos_profile_dict

QOS = [qos_profile_dict(reliability='reliable', durability='volatile')]
T0_NS = 1_700_000_000_000_000_000
OMEGA = 1050.0                       # rad/s, ~10,000 rpm
# (start [s], revolutions, step per revolution [m], kind): a coarse and a fine translation
BLOCKS = ((0.1, 120, 1.0e-6, 'translation'), (1.0, 60, 0.5e-6, 'translation'),
          (1.6, 60, 1.0e-4, 'rotation'))


def _stamp(msg, t):
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))


def _synthetic_bag(path, rate=500.0, leg_rate=100.0):
    """Write a recording of three blocks; return the bag directory."""
    period = 2 * math.pi / OMEGA
    t = np.arange(0.0, 2.3, 1.0 / rate)
    speeds = np.zeros((len(t), 3))
    angle = np.zeros((len(t), 3))
    x = np.zeros(len(t))
    psi = np.zeros(len(t))
    v = np.zeros(len(t))
    base_x, base_psi = 0.0, 0.0
    for start, revs, step, kind in BLOCKS:
        ramp = 0.05
        end = start + ramp + revs * period
        inside = (t >= start) & (t < end)
        w = np.clip((t - start) / ramp, 0, 1) * OMEGA
        pattern = np.array([-1.0, 0.0, 1.0]) if kind == 'translation' else np.ones(3)
        speeds[inside] = w[inside, None] * pattern
        run = np.clip((t - start - ramp) / period, 0.0, revs)
        theta = 2 * math.pi * run
        # once per revolution at rest (the first third of it), then forward and back
        frac = run % 1.0
        wave = np.where(frac < 1 / 3, 0.0, np.sin(3 * math.pi * (frac - 1 / 3)) * 1.5e-6)
        moving = inside & (t >= start + ramp) & (frac >= 1 / 3)
        if kind == 'translation':
            x = np.where(inside, base_x + step * np.floor(run) + wave * (run < revs), x)
            base_x += step * revs
            x[t >= end] = base_x
        else:
            psi = np.where(inside, base_psi + step * np.floor(run) + wave * 50 * (run < revs),
                           psi)
            base_psi += step * revs
            psi[t >= end] = base_psi
        v[moving] = 1e-3
        angle[inside, 0] = -theta[inside] if kind == 'translation' else theta[inside]
        angle[inside, 2] = theta[inside]
    with BagWriter(path) as bag:
        for topic, type_name in (('/odom', 'nav_msgs/msg/Odometry'),
                                 ('/joint_states', 'sensor_msgs/msg/JointState'),
                                 ('/leg_forces', 'vibrobot_interfaces/msg/LegForces')):
            bag.add_topic(topic, type_name, QOS)
        every = int(round(rate / leg_rate))
        for i, ti in enumerate(t):
            ns = T0_NS + int(ti * 1e9)
            odom = Odometry()
            _stamp(odom, ti)
            odom.pose.pose.position.x = float(x[i])
            odom.pose.pose.orientation.z = math.sin(psi[i] / 2)
            odom.pose.pose.orientation.w = math.cos(psi[i] / 2)
            odom.twist.twist.linear.x = float(v[i])
            bag.write('/odom', serialize_message(odom), ns)
            joints = JointState(name=['motor_d', 'motor_e', 'motor_f'])
            _stamp(joints, ti)
            joints.position = [float(a) for a in angle[i]]
            joints.velocity = [float(w) for w in speeds[i]]
            joints.effort = [0.0] * 3
            bag.write('/joint_states', serialize_message(joints), ns + 1)
            if i % every == 0:
                legs = LegForces()
                _stamp(legs, ti)
                phase = angle[i, 2] % (2 * math.pi)
                legs.normal = [0.4 + 0.3 * math.cos(phase)] * 3
                for k in range(3):
                    legs.friction[k].x = 0.1 * math.sin(phase)
                bag.write('/leg_forces', serialize_message(legs), ns + 2)
    return path


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return _synthetic_bag(tmp_path_factory.mktemp('plot') / 'bag')


def _vibrobot(*args, cwd=None):
    return subprocess.run([sys.executable, '-m', 'vibrobot_ros.cli', 'plot', *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def test_blocks_zoom_and_fold(bag):
    joints = reader.joint_state_arrays(bag)
    odom = reader.odom_arrays(bag)
    legs = reader.leg_force_arrays(bag)
    blocks = motion_blocks(joints)
    assert [b['kind'] for b in blocks] == ['translation', 'translation', 'rotation']
    for b, (start, revs, _, _) in zip(blocks, BLOCKS):
        assert b['t0'] == pytest.approx(start, abs=0.005)
        assert b['steady'][0] >= start + 0.05 - 0.005            # past the spin-up
        assert b['revolutions'] == pytest.approx(revs, abs=1.5)   # from the angle
    block, t0, t1 = zoom_window(blocks, odom, 'translation')
    assert block['index'] == 2                 # the finest translation step, not the first
    assert block['steady'][0] <= t0 < t1 <= block['steady'][1]
    assert (t1 - t0) * OMEGA / (2 * math.pi) == pytest.approx(8, abs=0.1)
    assert zoom_window(blocks, odom, 'rotation')[0]['index'] == 3
    mask, phase = fold_by_phase(blocks[0], legs['t'])
    assert np.count_nonzero(mask) >= 60 and np.all((phase >= 0) & (phase < 2 * math.pi))
    # folded by the motor angle, the forces are one curve over a revolution
    np.testing.assert_allclose(legs['normal'][mask, 0], 0.4 + 0.3 * np.cos(phase), atol=1e-6)


def test_plot_writes_the_figures_with_planned_path(bag, tmp_path):
    said = []
    paths = plot_recording(bag, tmp_path / 'plots', log=said.append,
                           waypoints=[(180e-6, 0.0, 0.0), (210e-6, 0.0, 0.0),
                                      (210e-6, 0.0, 6e-3)])
    names = [os.path.basename(p) for p in paths]
    assert names == ['odometry.png', 'path_xy.png', 'leg_forces.png', 'motor_speeds.png']
    text = {n: Image.open(p).text['Description'] for n, p in zip(names, paths)}
    assert 'zoom x: block 2 (translation)' in text['odometry.png']
    assert 'zoom psi: block 3 (rotation)' in text['odometry.png']
    assert 'planned: 3 waypoints' in text['path_xy.png']
    assert text['leg_forces.png'].startswith('folded: block 1 (translation)')
    assert not said


def test_plot_cli_exit_statuses(bag, tmp_path, capsys, monkeypatch):
    # as a user runs it, once: the console script's process, status 0, the four paths
    res = _vibrobot(str(bag), '-o', str(tmp_path / 'ok'))
    assert res.returncode == 0, res.stderr
    assert len(res.stdout.split()) == 4
    # the refusals in process (the same main() the console script calls)
    monkeypatch.chdir(tmp_path)
    # not a recording: a text file, a JSON summary, a folder without .mcap: 2, no folder
    (tmp_path / 'summary.json').write_text('{"segments": []}')
    (tmp_path / 'empty').mkdir()
    for target in (tmp_path / 'summary.json', tmp_path / 'empty'):
        assert main(['plot', str(target)]) == 2
        err = capsys.readouterr().err
        assert 'not a recording' in err and 'Traceback' not in err
    assert sorted(os.listdir(tmp_path)) == ['empty', 'ok', 'summary.json']
    assert not os.listdir(tmp_path / 'empty')
    # a recording without the platform's topics: nothing plotted, 1, no folder
    with BagWriter(tmp_path / 'other') as other:
        other.add_topic('/chatter', 'std_msgs/msg/String', QOS)
    assert main(['plot', str(tmp_path / 'other')]) == 1
    assert 'nothing plotted' in capsys.readouterr().err
    assert not (tmp_path / 'other' / 'plots').exists()
