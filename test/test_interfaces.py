"""The custom interfaces, the tf2_msgs fallback and the installed ament layout."""

from importlib import metadata
import json
import os
import sys

import pytest
from tf2_msgs.msg import TFMessage
from vibrobot_interfaces.action import FollowPath
from vibrobot_interfaces.msg import BoardStatus, LegForces, MotorBlock, MotorCommand, \
    PathSegment, StepCommand, StepProgram
from vibrobot_interfaces.srv import LoadProgram, Reset

from vibrobot_ros.board import status as board_status

# tf2_msgs/msg/TFMessage in ROS 2 Jazzy and Kilted (rmw_zenoh key expressions of real
# installs); our fallback build must produce the same hash to talk to them.
TF_MESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
# ros2/geometry2 tf2_msgs/msg/TFMessage.msg, comments and blank lines removed.
TF_MESSAGE_DEFINITION = ['geometry_msgs/TransformStamped[] transforms']


def _prefix(package):
    """Install prefix of a package: the ament index, else this interpreter's prefix."""
    try:
        from ament_index_python.packages import get_package_prefix
        return get_package_prefix(package)
    except Exception:  # no AMENT_PREFIX_PATH, e.g. python started by hand
        return sys.prefix


def _share(package, *parts):
    return os.path.join(_prefix(package), 'share', package, *parts)


@pytest.mark.parametrize('cls, fields', [
    (MotorCommand, {'header': 'std_msgs/Header', 'mode': 'uint8', 'value': 'sequence<double>',
                    'sin_term': 'sequence<double>', 'cos_term': 'sequence<double>'}),
    (MotorBlock, {'block_id': 'uint32', 'omega': 'sequence<double>', 'revolutions': 'uint32',
                  'stop_phase': 'double'}),
    (StepProgram, {'header': 'std_msgs/Header', 'program_id': 'uint32', 'append': 'boolean',
                   'blocks': 'sequence<vibrobot_interfaces/MotorBlock>'}),
    (BoardStatus, {'header': 'std_msgs/Header', 'state': 'uint8', 'fault': 'uint8',
                   'event': 'uint8', 'program_id': 'uint32', 'block_index': 'int32',
                   'block_id': 'uint32', 'blocks_done': 'uint32', 'blocks_total': 'uint32',
                   'revolutions': 'double', 'speed': 'double[3]', 'setpoint': 'double[3]',
                   'voltage': 'double[3]', 'phase_error': 'double[3]', 'message': 'string'}),
    (LoadProgram.Request, {'program': 'vibrobot_interfaces/StepProgram'}),
    (LoadProgram.Response, {'accepted': 'boolean', 'message': 'string'}),
    (LegForces, {'header': 'std_msgs/Header', 'normal': 'double[3]',
                 'friction': 'geometry_msgs/Vector3[3]', 'sliding': 'boolean[3]',
                 'state': 'uint8', 'mode': 'string'}),
    (StepCommand, {'header': 'std_msgs/Header', 'step': 'geometry_msgs/Twist',
                   'cycles': 'uint32'}),
    (PathSegment, {'kind': 'uint8', 'distance': 'double', 'direction': 'double',
                   'angle': 'double', 'step_size': 'double'}),
    (Reset.Request, {'x': 'double', 'y': 'double', 'psi': 'double'}),
    (Reset.Response, {'success': 'boolean', 'message': 'string'}),
    (FollowPath.Goal, {'segments': 'sequence<vibrobot_interfaces/PathSegment>',
                       'max_step': 'double'}),
    (FollowPath.Result, {'success': 'boolean', 'x': 'double', 'y': 'double',
                         'psi': 'double', 'error_m': 'double', 'error_rad': 'double',
                         'segment_x': 'sequence<double>', 'segment_y': 'sequence<double>',
                         'segment_psi': 'sequence<double>', 'message': 'string'}),
    (FollowPath.Feedback, {'segment_index': 'uint32', 'cycles_done': 'uint32',
                           'cycles_total': 'uint32', 'x': 'double', 'y': 'double',
                           'psi': 'double'}),
    (TFMessage, {'transforms': 'sequence<geometry_msgs/TransformStamped>'}),
])
def test_fields(cls, fields):
    assert cls.get_fields_and_field_types() == fields


def test_constants():
    assert (MotorCommand.VOLTAGE, MotorCommand.OMEGA) == (0, 1)
    # BoardStatus's codes are the board's own (vibrobot_ros.board.status)
    for names, prefix in ((board_status.STATES, 'STATE_'), (board_status.FAULTS, 'FAULT_')):
        assert [getattr(BoardStatus, prefix + n.upper()) for n in names] == list(
            range(len(names)))
    assert [getattr(BoardStatus, 'EVENT_' + n.upper()) for n in board_status.EVENTS] == list(
        range(len(board_status.EVENTS)))
    states = ['STUCK', 'SLIDING', 'PIVOT_A', 'PIVOT_B', 'PIVOT_C', 'TIPPED']
    assert [getattr(LegForces, 'STATE_' + s) for s in states] == list(range(6))
    assert (PathSegment.TRANSLATE, PathSegment.ROTATE) == (0, 1)


def test_command_arrays_are_unbounded_and_the_status_arrays_fixed():
    # the length of a command array travels with the message (a receiver checks it)
    for msg, field in ((MotorCommand(), 'value'), (MotorCommand(), 'sin_term'),
                       (MotorCommand(), 'cos_term'), (MotorBlock(), 'omega')):
        assert len(getattr(msg, field)) == 0, field
    assert len(MotorCommand(value=[1.0, 2.0]).value) == 2
    assert BoardStatus().speed.shape == (3,)
    forces = LegForces()
    assert forces.normal.shape == (3,) and len(forces.friction) == 3
    assert list(forces.sliding) == [False, False, False]
    # Kilted skips field checks unless asked: the nodes must validate inputs themselves.
    with pytest.raises(AssertionError):
        LegForces(normal=[1.0, 2.0], check_fields=True)


def test_tf_message_matches_upstream():
    share = _share('tf2_msgs', 'msg')
    with open(os.path.join(share, 'TFMessage.msg')) as f:
        lines = [ln.split('#')[0].strip() for ln in f]
    assert [ln for ln in lines if ln] == TF_MESSAGE_DEFINITION
    with open(os.path.join(share, 'TFMessage.json')) as f:
        hashes = {h['type_name']: h['hash_string'] for h in json.load(f)['type_hashes']}
    assert hashes['tf2_msgs/msg/TFMessage'] == TF_MESSAGE_HASH


def test_type_hashes_on_the_wire(ros_domain_id):
    """Publishers announce the hashes of the generated .json files (TFMessage: upstream's)."""
    import rclpy
    from rclpy.context import Context

    types = {'tf_hash': TFMessage, 'motor_hash': MotorCommand, 'legs_hash': LegForces,
             'step_hash': StepCommand, 'segment_hash': PathSegment,
             'program_hash': StepProgram, 'status_hash': BoardStatus}
    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('interface_hash_check', context=context)
        try:
            for topic, cls in types.items():
                node.create_publisher(cls, topic, 1)
            for topic, cls in types.items():
                (info,) = node.get_publishers_info_by_topic(topic)
                package = cls.__module__.split('.')[0]
                with open(_share(package, 'msg', cls.__name__ + '.json')) as f:
                    expected = json.load(f)['type_hashes'][0]['hash_string']
                assert str(info.topic_type_hash) == expected, topic
                if cls is TFMessage:
                    assert expected == TF_MESSAGE_HASH
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _console_scripts():
    dist = metadata.distribution('vibrobot_ros')
    return sorted(ep.name for ep in dist.entry_points if ep.group == 'console_scripts')


def test_ament_layout():
    expected = {
        'vibrobot_ros': ['share/ament_index/resource_index/packages/vibrobot_ros',
                         'share/vibrobot_ros/package.xml',
                         'share/vibrobot_ros/config/platform.yaml'],
        'vibrobot_interfaces': ['share/ament_index/resource_index/packages/'
                                'vibrobot_interfaces'],
        'tf2_msgs': ['share/ament_index/resource_index/packages/tf2_msgs'],
    }
    for package, paths in expected.items():
        prefix = _prefix(package)  # one prefix for all in the venv; one each with colcon
        for path in paths:
            assert os.path.isfile(os.path.join(prefix, path)), f'{path} missing in {prefix}'


def test_ros2_run_executables():
    """`ros2 run vibrobot_ros NAME` looks in <prefix>/lib/vibrobot_ros/."""
    scripts = _console_scripts()
    assert 'vibrobot' in scripts
    libdir = os.path.join(_prefix('vibrobot_ros'), 'lib', 'vibrobot_ros')
    for name in scripts:
        path = os.path.join(libdir, name)
        assert os.path.isfile(path) and os.access(path, os.X_OK), f'{path} not executable'
