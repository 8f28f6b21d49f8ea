<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <!-- Fallback for environments without tf2_msgs (no PyPI wheel exists): only
       msg/TFMessage.msg, with the upstream definition (ros2/geometry2) so the
       RIHS01 type hash matches a real ROS 2 install.  COLCON_IGNORE keeps colcon
       from building it over the real package; scripts/setup.sh builds it into the
       venv only if <venv>/share/tf2_msgs does not exist. -->
  <name>tf2_msgs</name>
  <version>0.0.0</version>
  <description>Fallback subset of tf2_msgs (TFMessage only) for the vibrobot_ros venv.</description>
  <maintainer email="maintainers@vibrobot-ros.invalid">vibrobot_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
