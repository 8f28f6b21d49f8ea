"""
ROS 2 nodes of vibrobot_ros: thin adapters over the ROS-free core.

- :mod:`vibrobot_ros.nodes.common`: shared helpers (platform parameters,
  MotorCommand validation, QoS, time conversion).
- :mod:`vibrobot_ros.nodes.simulator`: the simulator node (``ros2 run
  vibrobot_ros simulator``).

Importing this package does not import rclpy; the node modules do.
"""
