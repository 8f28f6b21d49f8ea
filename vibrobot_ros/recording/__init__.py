"""
Recording of ROS 2 topics into rosbag2 directories (MCAP storage) and reading them back.

- :mod:`.bag_writer` (no ROS needed): writes ``<dir>/metadata.yaml`` and
  ``<dir>/<name>_0.mcap`` in the layout rosbag2 (Kilted, metadata version 9)
  writes, with message definitions and type hashes, so ``ros2 bag info``,
  Foxglove and the ``mcap`` / ``rosbags`` readers open it.
- :mod:`.recorder` (rclpy): the ``recorder`` node behind ``vibrobot record``,
  serialized (raw CDR) subscriptions to every topic on the graph.
- :mod:`.reader`: a recording back into numpy arrays per topic (plots, tests).

Only the ROS-free parts are imported here; ``from vibrobot_ros.recording
import recorder`` loads rclpy.
"""

from .bag_writer import (
    BagWriter, message_definition, METADATA_VERSION, qos_profile_dict, type_description_hash,
)

__all__ = ['BagWriter', 'METADATA_VERSION', 'message_definition', 'qos_profile_dict',
           'type_description_hash']
