"""
The Foxglove view without ROS: scene and pose messages, relays, the layout.

- :mod:`.scene`: the platform drawn from its URDF, its pose and the trail of its path
  as ``foxglove`` messages;
- :mod:`.relay`: ROS messages (CDR bytes) forwarded at display rates, the newest only;
- :mod:`.layout`: the Foxglove layout of ``config/foxglove/vibrobot_layout.json``.

The node that joins them to ROS is :mod:`vibrobot_ros.nodes.view`.
"""
