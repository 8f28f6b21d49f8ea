"""
Bring up the platform: driver + planner + velocity + the simulator or the hardware bridge.

For a ROS 2 install with ``launch`` / ``launch_ros`` (a colcon build of this
package installs this file into ``share/vibrobot_ros/launch``)::

    ros2 launch vibrobot_ros bringup.launch.py                       # simulator
    ros2 launch vibrobot_ros bringup.launch.py backend:=hardware port:=/dev/ttyACM0
    ros2 launch vibrobot_ros bringup.launch.py namespace:=r1             # /r1/odom, ...
    ros2 launch vibrobot_ros bringup.launch.py world:=config/three_robots.yaml

The launch arguments:

- ``backend``: ``sim`` (the ``simulator`` node, default) or ``hardware``
  (the ``hardware_bridge`` node on the motor board at ``port``); the driver
  and the planner are the same either way: both backends are the motor
  board (``board/motor_command`` and ``board/program`` in; ``board/status``,
  ``joint_states``, ``odom``, ``/tf``, ``/diagnostics`` out).
- ``port``: the motor board's serial device (hardware only; e.g. the path
  ``vibrobot board-emulator --link`` prints).
- ``params_file``: ROS 2 parameter file for every node (default: the
  installed ``config/platform.yaml``).
- ``namespace``: the robot's namespace (default none): every node and every robot
  topic under it (``/r1/odom``, ``/r1/follow_path``); ``/clock``, ``/tf`` and
  ``/diagnostics`` stay global.  The simulator's frames get the prefix ``r1/``.
- ``world``: a world file (``backend:=sim`` only): one simulator for every
  platform listed there (``-p world:=...``) and, per platform, a driver and a
  planner in its namespace with its parameter overrides (as ``vibrobot bringup
  --world``; no velocity node then).

With the simulator (which publishes ``/clock``) the driver and the planner
run with ``use_sim_time``, so every node stamps /diagnostics on one clock.
- ``pose_topic``: the external pose sensor's geometry_msgs/PoseStamped topic
  (hardware only).
- ``view`` (``false``) and ``view_port`` (8765): also run the ``view`` node, a Foxglove
  WebSocket server on 127.0.0.1 (as ``vibrobot bringup --view``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node

BACKENDS = ('sim', 'hardware')


def _nodes(context):
    """Return the node actions for the chosen backend (raises for an unknown one)."""
    backend = context.launch_configurations['backend']
    if backend not in BACKENDS:
        raise RuntimeError(f"backend:={backend!r} is not one of {', '.join(BACKENDS)}")
    params_file = context.launch_configurations['params_file'] or os.path.join(
        get_package_share_directory('vibrobot_ros'), 'config', 'platform.yaml')
    world = context.launch_configurations['world']
    if world:
        if backend != 'sim':
            raise RuntimeError('world:= needs backend:=sim (one simulator for every platform)')
        nodes = _world_nodes(params_file, os.path.abspath(world))
    else:
        nodes = _robot_nodes(context, backend, params_file,
                             context.launch_configurations['namespace'].strip('/'))
    if context.launch_configurations['view'].lower() in ('true', '1'):
        nodes.append(Node(package='vibrobot_ros', executable='view', name='view',
                          output='screen',
                          parameters=[{'port': int(context.launch_configurations['view_port'])}]))
    return nodes


def _world_nodes(params_file, world_file):
    """One simulator for the world; a driver and a planner per platform, in its namespace."""
    from vibrobot_ros.world import load_world
    world = load_world(world_file)     # a ValueError names what is wrong with the file
    nodes = [Node(package='vibrobot_ros', executable='simulator', name='simulator',
                  output='screen', parameters=[params_file, {'world': world_file}])]
    for spec in world.platforms:
        own = [params_file, {k: float(v) for k, v in spec.overrides.items()},
               {'use_sim_time': True}]
        nodes += [Node(package='vibrobot_ros', executable=name, name=name, output='screen',
                       namespace=spec.name, parameters=own) for name in ('driver', 'planner')]
    return nodes


def _robot_nodes(context, backend, params_file, namespace):
    """Driver, planner, velocity and the backend of one robot (in ``namespace``, if any)."""
    # with the simulator (it publishes /clock) the other nodes run on simulation time
    sim_time = {'use_sim_time': backend == 'sim'}
    nodes = [
        Node(package='vibrobot_ros', executable='driver', name='driver', output='screen',
             namespace=namespace, parameters=[params_file, sim_time]),
        Node(package='vibrobot_ros', executable='planner', name='planner', output='screen',
             namespace=namespace, parameters=[params_file, sim_time]),
        Node(package='vibrobot_ros', executable='velocity', name='velocity', output='screen',
             namespace=namespace, parameters=[params_file, sim_time]),
    ]
    if backend == 'sim':
        prefix = {'frame_prefix': namespace + '/'} if namespace else {}
        nodes.append(Node(package='vibrobot_ros', executable='simulator', name='simulator',
                          output='screen', namespace=namespace,
                          parameters=[params_file, prefix]))
    else:
        nodes.append(Node(
            package='vibrobot_ros', executable='hardware_bridge', name='hardware_bridge',
            output='screen', namespace=namespace,
            parameters=[params_file, {
                'port': context.launch_configurations['port'],
                'pose_topic': context.launch_configurations['pose_topic'],
            }]))
    return nodes


def generate_launch_description():
    """Declare the arguments and pick the nodes once they are known."""
    return LaunchDescription([
        DeclareLaunchArgument('backend', default_value='sim',
                              description='sim (simulator node) or hardware (hardware_bridge '
                                          'node on the motor board)',
                              choices=list(BACKENDS)),
        DeclareLaunchArgument('port', default_value='/dev/ttyACM0',
                              description='serial device of the motor board (backend:=hardware)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='ROS 2 parameter file for all nodes (default: the '
                                          'installed config/platform.yaml)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description="the robot's namespace, e.g. r1 (default none)"),
        DeclareLaunchArgument('world', default_value='',
                              description='world file: one simulator for all its platforms, a '
                                          'driver and a planner per platform (backend:=sim)'),
        DeclareLaunchArgument('pose_topic', default_value='pose_sensor/pose',
                              description='external pose sensor topic, PoseStamped '
                                          '(backend:=hardware)'),
        DeclareLaunchArgument('view', default_value='false', choices=['true', 'false'],
                              description='also start the view node (Foxglove WebSocket '
                                          'server on 127.0.0.1)'),
        DeclareLaunchArgument('view_port', default_value='8765',
                              description='port of the view node'),
        OpaqueFunction(function=_nodes),
    ])
