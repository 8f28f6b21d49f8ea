"""
Messages for viewers: the robot description's QoS and the leg-force markers.

``leg_force_markers`` draws, for each leg A, B, C of a :class:`LegReport`, an arrow of the
friction force on the base (horizontal, from the leg's foot; green while the leg sticks,
red while it slides) and one of the normal force (vertical, blue), ``scale`` metres per
newton, in the base frame.  RViz and Foxglove show them beside the URDF.
"""

from geometry_msgs.msg import Point
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

__all__ = ['DESCRIPTION_QOS', 'leg_force_markers']

#: robot_description: reliable, transient local, keep last 1, as robot_state_publisher
#: publishes it, so a viewer that starts later still receives it.
DESCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)

_STUCK = ColorRGBA(r=0.1, g=0.7, b=0.1, a=1.0)
_SLIDING = ColorRGBA(r=0.9, g=0.1, b=0.1, a=1.0)
_NORMAL = ColorRGBA(r=0.1, g=0.3, b=0.9, a=1.0)


def _arrow(ns, index, frame_id, stamp, start, end, colour, width):
    marker = Marker()
    marker.header.frame_id = frame_id
    marker.header.stamp = stamp
    marker.ns = ns
    marker.id = index
    marker.type = Marker.ARROW
    marker.action = Marker.ADD
    marker.points = [Point(x=start[0], y=start[1], z=start[2]),
                     Point(x=end[0], y=end[1], z=end[2])]
    marker.scale.x = width             # shaft diameter
    marker.scale.y = 2.0 * width       # head diameter
    marker.scale.z = 3.0 * width       # head length
    marker.color = colour
    marker.pose.orientation.w = 1.0
    return marker


def leg_force_markers(report, legs_xy, frame_id, stamp, scale, width):
    """
    Return a MarkerArray of the leg forces in ``report`` (a physics LegReport).

    ``legs_xy``: (3, 2) leg positions in the base frame [m]; ``scale`` [m/N];
    ``width``: arrow shaft diameter [m].
    """
    markers = MarkerArray()
    for i in range(3):
        x, y = (float(v) for v in legs_xy[i])
        fx, fy = (float(v) for v in report.friction[i])
        fn = float(report.normal[i])
        colour = _SLIDING if bool(report.sliding[i]) else _STUCK
        markers.markers.append(_arrow('friction', i, frame_id, stamp, (x, y, 0.0),
                                      (x + scale * fx, y + scale * fy, 0.0), colour, width))
        markers.markers.append(_arrow('normal', i, frame_id, stamp, (x, y, 0.0),
                                      (x, y, scale * fn), _NORMAL, width))
    return markers
