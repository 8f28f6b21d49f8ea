"""
The URDF of vibrobot_ros.description, checked against ROS's parser and the physics.

It parses as ROS parses it (urdf_parser_py), names the joints as ``joint_states``
does, and its kinematics are the physics core's: the
eccentric mass the URDF swings about each motor axis loads the base exactly as
``physics.actuation.motor_loads`` says (Eq. 6 and 40).
"""

import math

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from vibrobot_ros.description import JOINT_NAMES, mass_position, robot_description
from vibrobot_ros.nodes.common import MOTOR_NAMES
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.actuation import motor_loads
from vibrobot_ros.physics.model import build_parameter_vector, leg_positions, motor_positions

PARAMS = load_params()


def rotate(axis, angle, v):
    """Rodrigues: rotate v by angle about the unit vector axis (the URDF joint's motion)."""
    axis = np.asarray(axis, float)
    v = np.asarray(v, float)
    return (v * math.cos(angle) + np.cross(axis, v) * math.sin(angle)
            + axis * axis.dot(v) * (1.0 - math.cos(angle)))


def urdf_mass_position(robot, joint_name, theta):
    """Where the URDF puts the eccentric mass of ``joint_name`` at joint angle theta."""
    joint = robot.joint_map[joint_name]
    child = robot.link_map[joint.child]
    return np.array(joint.origin.xyz) + rotate(joint.axis, theta, child.inertial.origin.xyz)


def test_urdf_parses_with_one_root_and_the_joint_names_of_joint_states():
    robot = URDF.from_xml_string(robot_description(PARAMS))
    assert robot.get_root() == 'base_link'
    assert tuple(JOINT_NAMES) == tuple(MOTOR_NAMES)     # what /joint_states names
    assert [j.name for j in robot.joints] == list(MOTOR_NAMES)
    assert all(j.type == 'continuous' and j.parent == 'base_link' for j in robot.joints)
    assert robot.link_map['base_link'].inertial.mass == pytest.approx(PARAMS.platform.M)
    assert robot.link_map['base_link'].inertial.inertia.izz == pytest.approx(
        PARAMS.platform.I_zz)


def test_legs_motors_and_masses_are_where_the_physics_puts_them():
    p = PARAMS.platform
    robot = URDF.from_xml_string(robot_description(PARAMS))
    legs = {v.name: v.origin.xyz for v in robot.link_map['base_link'].visuals if v.name}
    for name, (x, y) in zip('ABC', leg_positions(p)):
        assert legs[f'leg_{name}'][:2] == pytest.approx([x, y], abs=1e-9)
    for joint_name, (x, y) in zip(MOTOR_NAMES, motor_positions(p)):
        joint = robot.joint_map[joint_name]
        assert joint.origin.xyz == pytest.approx([x, y, p.h_o], abs=1e-9)   # 2aH, h_o
        child = robot.link_map[joint.child]
        assert child.inertial.mass == pytest.approx(p.m)
        assert np.linalg.norm(child.inertial.origin.xyz) == pytest.approx(p.r)
        # the mass hangs straight down at theta = 0 (theta from the downward vertical)
        assert urdf_mass_position(robot, joint_name, 0.0)[2] == pytest.approx(p.h_o - p.r)


@pytest.mark.parametrize('theta,omega,alpha', [
    (0.3, 1070.0, 0.0), (2.0, -1070.0, 500.0), (-1.2, 800.0, -3000.0), (4.0, 0.0, 0.0)])
def test_the_urdf_mass_loads_the_base_as_the_physics_says(theta, omega, alpha):
    # Reaction of the mass on the base: -m a - m g z, with a the acceleration of the URDF's
    # mass position p(theta) = c + R(theta) v: a = omega^2 d2p/dtheta2 + alpha dp/dtheta,
    # dp/dtheta = axis x (R v), d2p/dtheta2 = axis x (axis x R v) (rotation about a fixed
    # axis).  The kernel's s (along the tangent) and fz (Eq. 40) must equal it, and the
    # gravity moment of the mass about the axis its n (Eq. 6).
    p = PARAMS.platform
    P = build_parameter_vector(PARAMS)
    robot = URDF.from_xml_string(robot_description(PARAMS))
    s, fz, n = np.zeros(3), np.zeros(3), np.zeros(3)
    motor_loads(P, np.full(3, theta), np.full(3, omega), np.full(3, alpha), s, fz, n)
    for i, name in enumerate(MOTOR_NAMES):
        joint = robot.joint_map[name]
        axis, centre = np.array(joint.axis), np.array(joint.origin.xyz)
        arm = urdf_mass_position(robot, name, theta) - centre
        dp = np.cross(axis, arm)
        d2p = np.cross(axis, dp)
        force = -p.m * (omega ** 2 * d2p + alpha * dp) - np.array([0.0, 0.0, p.m * p.g])
        tangent = np.cross([0.0, 0.0, 1.0], axis)       # (-sin phi, cos phi, 0)
        scale = p.m * p.r * max(omega ** 2, abs(alpha), 1.0)
        assert force.dot(tangent) == pytest.approx(s[i], abs=1e-9 * scale)
        assert force[2] == pytest.approx(fz[i], abs=1e-9 * scale)
        assert force.dot(axis) == pytest.approx(0.0, abs=1e-9 * scale)
        moment = np.cross(arm, [0.0, 0.0, -p.m * p.g]).dot(axis)
        assert moment == pytest.approx(n[i], rel=1e-9, abs=1e-15)
        assert centre + arm == pytest.approx(mass_position(PARAMS, i, theta), abs=1e-12)


def test_frame_prefix_goes_on_every_link_and_bad_prefixes_are_refused():
    robot = URDF.from_xml_string(robot_description(PARAMS, 'r2/'))
    assert robot.get_root() == 'r2/base_link'
    assert all(link.name.startswith('r2/') for link in robot.links)
    assert [j.name for j in robot.joints] == list(MOTOR_NAMES)   # joints are not frames
    for bad in ('/r1/', 'r 1/'):
        with pytest.raises(ValueError, match='frame_prefix'):
            robot_description(PARAMS, bad)


def test_the_urdf_follows_the_parameters():
    params = load_params(overrides=['l=0.08', 'a=0.3', 'h_o=0.006'])
    robot = URDF.from_xml_string(robot_description(params))
    x, y = motor_positions(params.platform)[1]
    assert robot.joint_map['motor_e'].origin.xyz == pytest.approx([x, y, 0.006], abs=1e-9)
    assert x == pytest.approx(-2.0 * 0.3 * 0.08 * math.sqrt(3.0) / 2.0)   # 2aH on phi = 180
