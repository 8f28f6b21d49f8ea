"""
URDF of the platform, built from its parameters, for viewers (RViz, Foxglove).

The model is the one the physics core integrates (``physics.model``, Fig. 4 of the paper):

* ``base_link`` at the centroid of the equilateral base (side ``l``, Table 2), at ground
  level, x forward, z up (REP-103).  Its visuals are the three edges of the triangle and the
  three legs A, B, C at the vertices, 2H/3 from the centre (Eq. 6: rays at 60, 180, -60 deg).
* Motors D, E, F at 2aH from the centre on the same rays, their axes at height ``h_o``
  along the rays (cos phi_i, sin phi_i, 0).  Each is a ``continuous`` joint named as in
  ``joint_states`` (``motor_d``, ``motor_e``, ``motor_f``); its child link carries the
  eccentric mass ``m`` at distance ``r``.  At joint angle theta = 0 the mass hangs
  straight down: the physics measures theta from the downward vertical
  (``physics.actuation``, Eq. 40), and a rotation by theta about the ray direction moves
  the mass to r (sin theta t_i - cos theta z), with the tangent t_i = (-sin phi_i,
  cos phi_i, 0), as the kernel's loads assume.

Only the visual shapes (plate thickness, leg and mass radii) are free choices here; every
position and mass comes from the parameters.  ``frame_prefix`` is prepended to link names
(``r1/`` gives ``r1/base_link``), as robot_state_publisher's own ``frame_prefix`` would.
"""

import math
from xml.sax.saxutils import quoteattr

import numpy as np

from ..physics.model import LEG_NAMES, leg_positions, MOTOR_NAMES, motor_positions, PHI

__all__ = ['JOINT_NAMES', 'mass_position', 'robot_description']

#: Names of the URDF's movable joints: the motors D, E, F, as the simulator and the hardware
#: bridge name them in ``joint_states``.
JOINT_NAMES = tuple('motor_' + name.lower() for name in MOTOR_NAMES)

# Visual-only sizes, as fractions of the platform's own dimensions.
_PLATE_THICKNESS = 0.04     # of l
_EDGE_WIDTH = 0.06          # of l
_LEG_RADIUS = 0.02          # of l
_MASS_RADIUS = 0.6          # of r (the eccentric mass drawn as a sphere)


def _f(value):
    return f'{float(value):.12g}'


def _xyz(*values):
    return ' '.join(_f(v) for v in values)


def _material(name, rgba):
    return f'  <material name={quoteattr(name)}><color rgba="{_xyz(*rgba)}"/></material>'


def robot_description(params, frame_prefix='', robot_name='vibrobot'):
    """
    Return the URDF (an XML string) of the platform described by ``params``.

    ``params`` is :class:`vibrobot_ros.params.Params`.  Raises ValueError for a
    ``frame_prefix`` that would make invalid frame names.
    """
    if any(ch.isspace() for ch in frame_prefix) or frame_prefix.startswith('/'):
        raise ValueError(f'frame_prefix {frame_prefix!r}: no spaces and no leading "/" '
                         '(tf2 frame ids are relative, e.g. "r1/")')
    p = params.platform
    legs = leg_positions(p)
    motors = motor_positions(p)
    base = frame_prefix + 'base_link'
    l, h_o, r = p.l, p.h_o, p.r
    # The plate rests on the legs, drawn just below the lowest point of the eccentric
    # masses (h_o - r; h_o is the height of the motor axes, Table 2), or up to h_o when the
    # masses reach lower than that.
    plate_top = h_o - 1.2 * r if h_o > 1.5 * r else max(h_o, 1e-3 * l)
    plate_t = min(_PLATE_THICKNESS * l, 0.5 * plate_top)
    plate_z = plate_top - 0.5 * plate_t
    lines = ['<?xml version="1.0"?>',
             f'<robot name={quoteattr(robot_name)}>',
             _material('plate', (0.75, 0.75, 0.8, 1.0)),
             _material('leg', (0.2, 0.2, 0.2, 1.0)),
             _material('motor', (0.8, 0.45, 0.1, 1.0)),
             _material('mass', (0.85, 0.1, 0.1, 1.0)),
             f'  <link name={quoteattr(base)}>',
             '    <inertial>',
             f'      <origin xyz="0 0 {_f(plate_z)}"/>',
             f'      <mass value="{_f(p.M)}"/>',
             # I_zz of the base (config/platform.yaml); ixx, iyy of a thin plate: I_zz / 2.
             f'      <inertia ixx="{_f(p.I_zz / 2)}" ixy="0" ixz="0" '
             f'iyy="{_f(p.I_zz / 2)}" iyz="0" izz="{_f(p.I_zz)}"/>',
             '    </inertial>']
    # The triangle's edges: from vertex i to vertex i+1.
    for i in range(3):
        (x0, y0), (x1, y1) = legs[i], legs[(i + 1) % 3]
        length = math.hypot(x1 - x0, y1 - y0)
        yaw = math.atan2(y1 - y0, x1 - x0)
        lines += ['    <visual>',
                  f'      <origin xyz="{_xyz(0.5 * (x0 + x1), 0.5 * (y0 + y1), plate_z)}" '
                  f'rpy="0 0 {_f(yaw)}"/>',
                  f'      <geometry><box size="{_xyz(length, _EDGE_WIDTH * l, plate_t)}"/>'
                  '</geometry>',
                  '      <material name="plate"/>',
                  '    </visual>']
    leg_len = plate_top - plate_t
    for name, (x, y) in zip(LEG_NAMES, legs):
        lines += [f'    <visual name={quoteattr("leg_" + name)}>',
                  f'      <origin xyz="{_xyz(x, y, 0.5 * leg_len)}"/>',
                  f'      <geometry><cylinder radius="{_f(_LEG_RADIUS * l)}" '
                  f'length="{_f(leg_len)}"/></geometry>',
                  '      <material name="leg"/>',
                  '    </visual>']
    lines += ['    <collision>',
              f'      <origin xyz="0 0 {_f(plate_z)}"/>',
              f'      <geometry><cylinder radius="{_f(p.leg_radius)}" '
              f'length="{_f(plate_t)}"/></geometry>',
              '    </collision>',
              '  </link>']
    for name, phi, (x, y) in zip(JOINT_NAMES, PHI, motors):
        link = f'{frame_prefix}{name}_link'
        axis = (math.cos(phi), math.sin(phi), 0.0)
        lines += [f'  <joint name={quoteattr(name)} type="continuous">',
                  f'    <parent link={quoteattr(base)}/>',
                  f'    <child link={quoteattr(link)}/>',
                  f'    <origin xyz="{_xyz(x, y, h_o)}"/>',
                  f'    <axis xyz="{_xyz(*axis)}"/>',
                  '  </joint>',
                  f'  <link name={quoteattr(link)}>',
                  '    <inertial>',
                  f'      <origin xyz="0 0 {_f(-r)}"/>',
                  f'      <mass value="{_f(p.m)}"/>',
                  '      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
                  '    </inertial>',
                  '    <visual name="shaft">',
                  f'      <origin xyz="0 0 {_f(-0.5 * r)}"/>',
                  f'      <geometry><box size="{_xyz(0.2 * r, 0.2 * r, r)}"/></geometry>',
                  '      <material name="motor"/>',
                  '    </visual>',
                  '    <visual name="eccentric_mass">',
                  f'      <origin xyz="0 0 {_f(-r)}"/>',
                  f'      <geometry><sphere radius="{_f(_MASS_RADIUS * r)}"/></geometry>',
                  '      <material name="mass"/>',
                  '    </visual>',
                  '  </link>']
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


def mass_position(params, motor, theta):
    """
    Position [m] in base_link of motor ``motor``'s (0, 1, 2) eccentric mass at angle theta.

    The URDF's kinematics, written out: for tests and viewers that do not parse URDF.
    """
    p = params.platform
    phi = PHI[motor]
    centre = np.array([*motor_positions(p)[motor], p.h_o])
    t = np.array([-math.sin(phi), math.cos(phi), 0.0])
    return centre + p.r * (math.sin(theta) * t - math.cos(theta) * np.array([0.0, 0.0, 1.0]))
