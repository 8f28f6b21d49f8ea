"""
What the Foxglove view draws of a robot: its pose, a scene of primitives and the trail.

No ROS here: numbers in, ``foxglove`` messages out (the SDK's ``foxglove.PoseInFrame`` and
``foxglove.SceneUpdate``, protobuf on the wire).

* :func:`parse_robot` reads what the scene needs from the URDF on ``robot_description``
  (:mod:`vibrobot_ros.description`): the legs' feet (visuals ``leg_A``, ...) and, per
  ``continuous`` joint, its origin, axis and the eccentric mass's offset and radius in
  the child link.  The scene is drawn from the same model the simulator publishes, so
  it matches whatever parameters the simulator runs with.
* :func:`mass_positions`: the URDF's kinematics, the offset rotated by the joint angle
  about the joint axis (Rodrigues), in base_link.
* :class:`Trail`: the path of base_link in odom, a point whenever the platform has moved
  ``min_step_m`` since the last one, at most ``max_points`` (the oldest go first).
* :func:`scene_update`: entity ``platform`` (in odom, at the pose: the base triangle on
  the ground, a heading arrow, a sphere at each eccentric mass) and entity ``trail``.
"""

from collections import deque
from dataclasses import dataclass
import math
import xml.etree.ElementTree as ElementTree

import foxglove.messages as fm
import numpy as np

__all__ = ['Robot', 'Trail', 'mass_positions', 'parse_robot', 'pose_in_frame', 'scene_update',
           'timestamp']

_TRIANGLE = fm.Color(r=0.2, g=0.4, b=0.9, a=1.0)
_MASS = fm.Color(r=1.0, g=0.85, b=0.1, a=1.0)
_HEADING = fm.Color(r=0.9, g=0.2, b=0.2, a=1.0)
_TRAIL = fm.Color(r=0.1, g=0.7, b=0.3, a=1.0)


@dataclass(frozen=True)
class Robot:
    """Geometry of the platform for the scene, from its URDF (base_link coordinates, m)."""

    legs: np.ndarray            # (n, 2) leg positions (x, y)
    joints: tuple               # joint names, in the URDF's order
    origins: np.ndarray         # (k, 3) joint origins
    axes: np.ndarray            # (k, 3) unit joint axes
    offsets: np.ndarray         # (k, 3) eccentric mass positions in the child link at 0 rad
    mass_radius: float          # drawn radius of the masses [m]
    size: float                 # largest leg distance from the centre [m]


def _xyz(element, attr='xyz'):
    text = element.get(attr, '0 0 0') if element is not None else '0 0 0'
    values = [float(v) for v in text.split()]
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f'URDF: {attr}={text!r} is not three finite numbers')
    return np.array(values)


def parse_robot(urdf):
    """
    Return the :class:`Robot` of a URDF string; ValueError if it is not one we can draw.

    Needs visuals named ``leg_*`` on the root link and ``continuous`` joints whose
    child link has a visual named ``eccentric_mass`` with a sphere.
    """
    try:
        root = ElementTree.fromstring(urdf)
    except ElementTree.ParseError as exc:
        raise ValueError(f'robot_description is not XML: {exc}') from None
    if root.tag != 'robot':
        raise ValueError(f'robot_description: root element <{root.tag}>, not <robot>')
    links = {link.get('name'): link for link in root.findall('link')}
    legs = [_xyz(visual.find('origin'))[:2] for link in links.values()
            for visual in link.findall('visual') if (visual.get('name') or '').startswith('leg_')]
    names, origins, axes, offsets, radius = [], [], [], [], 0.0
    for joint in root.findall('joint'):
        if joint.get('type') != 'continuous':
            continue
        child = links.get(joint.find('child').get('link') if joint.find('child') is not None
                          else None)
        mass = None if child is None else next(
            (v for v in child.findall('visual') if v.get('name') == 'eccentric_mass'), None)
        sphere = None if mass is None else mass.find('geometry/sphere')
        if sphere is None:
            continue
        axis = _xyz(joint.find('axis'))
        norm = float(np.linalg.norm(axis))
        if not norm > 0.0:
            raise ValueError(f'URDF: joint {joint.get("name")!r} has a zero axis')
        names.append(joint.get('name'))
        origins.append(_xyz(joint.find('origin')))
        axes.append(axis / norm)
        offsets.append(_xyz(mass.find('origin')))
        radius = float(sphere.get('radius', '0'))
    if len(legs) < 3 or not names:
        raise ValueError(f'robot_description: {len(legs)} leg visuals and {len(names)} '
                         'motor joints with an eccentric mass; need 3 legs and a motor')
    legs = np.array(legs)
    return Robot(legs, tuple(names), np.array(origins), np.array(axes), np.array(offsets),
                 radius, float(np.max(np.hypot(legs[:, 0], legs[:, 1]))))


def mass_positions(robot, angles):
    """Return the (k, 3) positions [m] of the eccentric masses in base_link at joint angles."""
    theta = np.asarray(angles, dtype=float)[:, None]
    k, v = robot.axes, robot.offsets
    # Rodrigues: v cos + (k x v) sin + k (k . v)(1 - cos)
    rotated = (v * np.cos(theta) + np.cross(k, v) * np.sin(theta)
               + k * np.sum(k * v, axis=1, keepdims=True) * (1.0 - np.cos(theta)))
    return robot.origins + rotated


class Trail:
    """The path of the platform: (x, y) points at least ``min_step_m`` apart, newest last."""

    def __init__(self, min_step_m, max_points):
        if not (math.isfinite(min_step_m) and min_step_m >= 0.0):
            raise ValueError(f'trail min_step_m must be >= 0, got {min_step_m!r}')
        if int(max_points) < 2:
            raise ValueError(f'trail max_points must be >= 2, got {max_points!r}')
        self.min_step_m = float(min_step_m)
        self._points = deque(maxlen=int(max_points))
        self.changed = False

    def add(self, x, y):
        """Append (x, y) if it lies ``min_step_m`` or more from the last point."""
        if self._points:
            lx, ly = self._points[-1]
            if math.hypot(x - lx, y - ly) < self.min_step_m or (x, y) == (lx, ly):
                return False
        self._points.append((float(x), float(y)))
        self.changed = True
        return True

    def clear(self):
        """Forget the path (a reset of the simulator jumps the pose)."""
        self._points.clear()
        self.changed = True

    @property
    def points(self):
        """The points, oldest first."""
        return list(self._points)

    def __len__(self):
        return len(self._points)


def timestamp(stamp_ns):
    """Return a ``foxglove.Timestamp`` of integer nanoseconds."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return fm.Timestamp(sec=sec, nsec=nsec)


def _pose(x, y, psi, z=0.0):
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z),
                   orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * psi),
                                             w=math.cos(0.5 * psi)))


def pose_in_frame(stamp_ns, frame_id, x, y, psi):
    """Return the pose of base_link in ``frame_id`` (odom) as a ``foxglove.PoseInFrame``."""
    return fm.PoseInFrame(timestamp=timestamp(stamp_ns), frame_id=frame_id,
                          pose=_pose(x, y, psi))


def scene_update(stamp_ns, frame_id, x, y, psi, robot=None, angles=None, trail=None):
    """
    Return a ``foxglove.SceneUpdate``: entity ``platform`` at the pose, and ``trail``.

    Both entities are in ``frame_id`` (odom): the platform's primitives carry the pose
    (the triangle and the heading arrow at it; the masses at their base_link positions
    moved by it), so the scene needs no transform.  Without ``robot`` (no
    robot_description yet) the platform is only its heading arrow; without ``angles``
    (no joint_states yet) the masses are left out.
    """
    stamp = timestamp(stamp_ns)
    size = robot.size if robot is not None else 1e-3
    width = 0.03 * size
    lines, spheres = [], []
    if robot is not None:
        lines.append(fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop, pose=_pose(x, y, psi), thickness=width,
            points=[fm.Point3(x=float(px), y=float(py), z=0.0) for px, py in robot.legs],
            color=_TRIANGLE))
        if angles is not None and len(angles) == len(robot.joints):
            d = 2.0 * robot.mass_radius
            c, s = math.cos(psi), math.sin(psi)
            spheres = [fm.SpherePrimitive(pose=_pose(x + c * px - s * py, y + s * px + c * py,
                                                     psi, z=pz),
                                          size=fm.Vector3(x=d, y=d, z=d), color=_MASS)
                       for px, py, pz in mass_positions(robot, angles).tolist()]
    arrow = fm.ArrowPrimitive(pose=_pose(x, y, psi, z=width), shaft_length=0.7 * size,
                              shaft_diameter=width, head_length=0.3 * size,
                              head_diameter=3.0 * width, color=_HEADING)
    entities = [fm.SceneEntity(timestamp=stamp, frame_id=frame_id, id='platform',
                               arrows=[arrow], lines=lines, spheres=spheres)]
    if trail is not None and len(trail) >= 2:
        entities.append(fm.SceneEntity(
            timestamp=stamp, frame_id=frame_id, id='trail', lines=[fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0),
                thickness=2.0, scale_invariant=True, color=_TRAIL,
                points=[fm.Point3(x=px, y=py, z=0.0) for px, py in trail.points])]))
    return fm.SceneUpdate(entities=entities)
