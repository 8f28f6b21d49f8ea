"""
The Foxglove view's core (no ROS graph): scene geometry, trail, relay, layout file.

The scene is drawn from the URDF the simulator publishes; its eccentric masses must sit
where the URDF's kinematics (``description.mass_position``) put them.  The relay is
checked over a real Foxglove WebSocket server on a free port of 127.0.0.1: the CDR bytes
arrive unchanged under a ``ros2msg`` schema, only the newest of a burst is sent, and a
latched topic reaches a client that subscribes late.
"""

import base64
import math
import os
import re
import time

import numpy as np
from numpy.testing import assert_allclose
import pytest

import foxglove  # noqa: I100 -- third party after numpy
from foxglove_client import FoxgloveClient, protobuf_class

from vibrobot_ros.description import mass_position, robot_description
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.model import leg_positions
from vibrobot_ros.viewer import layout
from vibrobot_ros.viewer.relay import Passthrough, SubscriptionListener
from vibrobot_ros.viewer.scene import mass_positions, parse_robot, scene_update, Trail

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMS = load_params()


def test_robot_from_urdf_matches_the_model():
    robot = parse_robot(robot_description(PARAMS, 'r1/'))
    assert robot.joints == ('motor_d', 'motor_e', 'motor_f')
    assert_allclose(robot.legs, leg_positions(PARAMS.platform), atol=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(5):
        angles = rng.uniform(-10.0, 10.0, 3)
        expected = [mass_position(PARAMS, i, a) for i, a in enumerate(angles)]
        assert_allclose(mass_positions(robot, angles), expected, atol=1e-12)


@pytest.mark.parametrize('text', ['not xml', '<robot name="x"/>', '<link/>'])
def test_robot_description_that_cannot_be_drawn_is_refused(text):
    with pytest.raises(ValueError, match='robot_description'):
        parse_robot(text)


def test_trail_spacing_and_length():
    trail = Trail(0.9e-6, 4)
    assert trail.add(0.0, 0.0)
    assert not trail.add(0.5e-6, 0.0)          # closer than the spacing
    for k in range(1, 6):
        assert trail.add(k * 1e-6, 0.0)
    assert len(trail) == 4
    assert trail.points[0] == (2 * 1e-6, 0.0) and trail.points[-1] == (5 * 1e-6, 0.0)
    with pytest.raises(ValueError):
        Trail(-1.0, 10)


def _decode(message):
    schema = type(message).get_schema()
    cls = protobuf_class(schema.name, base64.b64encode(schema.data))
    return cls.FromString(message.encode())


def test_scene_update_places_the_platform_at_the_pose():
    robot = parse_robot(robot_description(PARAMS))
    trail = Trail(0.0, 10)
    trail.add(0.0, 0.0)
    trail.add(1e-4, 2e-5)
    x, y, psi, angles = 1e-4, 2e-5, 0.3, [0.1, 2.0, -1.0]
    update = _decode(scene_update(1_500_000_007, 'odom', x, y, psi, robot, angles, trail))
    platform, path = update.entities
    assert (platform.id, platform.frame_id, path.id) == ('platform', 'odom', 'trail')
    assert (platform.timestamp.seconds, platform.timestamp.nanos) == (1, 500_000_007)
    triangle, arrow = platform.lines[0], platform.arrows[0]
    for pose in (triangle.pose, arrow.pose):
        assert_allclose([pose.position.x, pose.position.y, pose.orientation.z,
                         pose.orientation.w], [x, y, math.sin(psi / 2), math.cos(psi / 2)])
    assert_allclose([[p.x, p.y] for p in triangle.points], leg_positions(PARAMS.platform),
                    atol=1e-12)
    # the masses where the URDF's kinematics put them, moved by the pose into odom
    c, s = math.cos(psi), math.sin(psi)
    expected = [(x + c * m[0] - s * m[1], y + s * m[0] + c * m[1], m[2])
                for m in (mass_position(PARAMS, i, a) for i, a in enumerate(angles))]
    drawn = [[s.pose.position.x, s.pose.position.y, s.pose.position.z]
             for s in platform.spheres]
    assert_allclose(drawn, expected, atol=1e-12)
    assert [(p.x, p.y) for p in path.lines[0].points] == trail.points
    # before robot_description and joint_states: the heading arrow only, no trail yet
    bare = _decode(scene_update(0, 'odom', 0.0, 0.0, 0.0))
    assert len(bare.entities) == 1 and len(bare.entities[0].arrows) == 1
    assert not bare.entities[0].spheres


def test_relay_sends_the_newest_bytes_and_latched_ones_to_late_clients():
    context = foxglove.Context()
    listener = SubscriptionListener()
    odom = Passthrough('/odom', 'nav_msgs/msg/Odometry', context=context)
    desc = Passthrough('/robot_description', 'std_msgs/msg/String', latched=True,
                       context=context)
    listener.add(odom)
    listener.add(desc)
    server = foxglove.start_server(host='127.0.0.1', port=0, context=context,
                                   server_listener=listener)
    try:
        first = FoxgloveClient(server.port)
        assert first.subprotocol == 'foxglove.sdk.v1'
        channels = first.wait_channels(['/odom', '/robot_description'])
        assert channels['/odom']['encoding'] == 'cdr'
        assert channels['/odom']['schemaEncoding'] == 'ros2msg'
        assert channels['/odom']['schemaName'] == 'nav_msgs/msg/Odometry'
        assert 'MSG: geometry_msgs/PoseWithCovariance' in channels['/odom']['schema']
        first.subscribe(['/odom', '/robot_description'])
        _wait(lambda: listener.subscribers('/odom') and listener.subscribers('/robot_description'))
        desc.offer(b'urdf')
        for k in range(5):                      # a burst between two display ticks
            odom.offer(bytes([k]) * 8)
        got = _drain(first, lambda: (odom.forward(), desc.forward()))
        assert got == {'/odom': [bytes([4]) * 8], '/robot_description': [b'urdf']}
        assert odom.dropped == 4 and not odom.forward()   # nothing new: nothing sent
        late = FoxgloveClient(server.port)
        late.wait_channels(['/robot_description'])
        late.subscribe(['/robot_description'])
        _wait(lambda: listener.subscribers('/robot_description') == 2)
        got = _drain(late, desc.forward)
        assert got == {'/robot_description': [b'urdf']}
        first.close()
        late.close()
        _wait(lambda: listener.subscribers('/robot_description') == 0)
    finally:
        server.stop()


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, 'timeout'
        time.sleep(0.01)


def _drain(client, forward, seconds=2.0):
    """Call ``forward`` until something arrives, then collect for a short while."""
    got = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        forward()
        item = client.receive(timeout=0.1)
        if item is not None:
            got.setdefault(item[0], []).append(item[2])
            deadline = min(deadline, time.monotonic() + 0.3)
    return got


def test_layout_file_is_the_generated_layout():
    path = os.path.join(ROOT, 'config', 'foxglove', 'vibrobot_layout.json')
    with open(path, encoding='utf-8') as f:
        assert f.read() == layout.layout_json(), (
            'regenerate: python -m vibrobot_ros.viewer.layout > config/foxglove/'
            'vibrobot_layout.json')


def test_layout_names_the_recorded_and_the_view_topics():
    pattern = r'(?<=")(/[a-z_]+(?:/[a-z_]+)*)'
    named = set(re.findall(pattern, layout.layout_json()))
    named.discard(layout.POSE_SCRIPT_OUTPUT)
    # /tf is read by the 3-D panel without being named
    assert named == set(layout.RECORDED_TOPICS + layout.LIVE_TOPICS) - {'/tf'}
