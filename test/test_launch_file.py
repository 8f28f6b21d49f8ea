"""
launch/bringup.launch.py's choice of nodes, without a ROS 2 install's ``launch``.

The venv has no ``launch`` / ``launch_ros`` (PyPI wheels), so the file is loaded with
stand-ins that record what it asks for; then ``_nodes`` is called as ``ros2 launch``
would with the arguments given.  Checked: ``namespace:=r1`` puts every node under /r1
and gives the simulator the frame prefix ``r1/``; ``world:=config/three_robots.yaml``
starts one simulator with the world and a driver and a planner per platform in its
namespace with its parameter overrides (r2's mu) and use_sim_time; ``world`` with the
hardware backend and a bad world file are refused with the reason.
"""

import importlib.util
import os
import sys
import types

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH = os.path.join(ROOT, 'launch', 'bringup.launch.py')
WORLD = os.path.join(ROOT, 'config', 'three_robots.yaml')


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def launch_file(monkeypatch):
    """Load the launch file's module over stand-in launch packages."""
    stubs = {
        'launch': {'LaunchDescription': _Recorded},
        'launch.actions': {'DeclareLaunchArgument': _Recorded, 'OpaqueFunction': _Recorded},
        'launch_ros': {},
        'launch_ros.actions': {'Node': _Recorded},
        'ament_index_python': {},
        'ament_index_python.packages': {
            'get_package_share_directory': lambda name: os.path.join(ROOT, 'share-of-' + name)},
    }
    for name, attrs in stubs.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('bringup_launch', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nodes(module, **arguments):
    defaults = {a.args[0]: a.kwargs.get('default_value', '') for a in
                module.generate_launch_description().args[0]
                if isinstance(a, _Recorded) and a.args}
    context = types.SimpleNamespace(launch_configurations={**defaults, **arguments})
    return [n.kwargs for n in module._nodes(context)]


def _merged(parameters):
    out = {}
    for p in parameters:
        if isinstance(p, dict):
            out.update(p)
    return out


def test_namespace_puts_every_node_under_it(launch_file):
    nodes = _nodes(launch_file, namespace='r1', params_file='p.yaml')
    assert {n['executable'] for n in nodes} == {'driver', 'planner', 'velocity', 'simulator'}
    assert all(n['namespace'] == 'r1' for n in nodes)
    (sim,) = [n for n in nodes if n['executable'] == 'simulator']
    assert _merged(sim['parameters'])['frame_prefix'] == 'r1/'
    plain = _nodes(launch_file, params_file='p.yaml')
    assert all(n['namespace'] == '' for n in plain)
    assert 'frame_prefix' not in _merged(
        [n for n in plain if n['executable'] == 'simulator'][0]['parameters'])


def test_world_starts_one_simulator_and_a_driver_and_planner_per_platform(launch_file):
    nodes = _nodes(launch_file, world=WORLD, params_file='p.yaml')
    (sim,) = [n for n in nodes if n['executable'] == 'simulator']
    assert sim['parameters'][0] == 'p.yaml'
    assert _merged(sim['parameters'])['world'] == WORLD
    for name, mu in (('r1', None), ('r2', 0.45), ('r3', None)):
        mine = sorted(n['executable'] for n in nodes if n.get('namespace') == name)
        assert mine == ['driver', 'planner']
        for n in nodes:
            if n.get('namespace') == name:
                values = _merged(n['parameters'])
                assert n['parameters'][0] == 'p.yaml' and values['use_sim_time'] is True
                assert values.get('mu') == mu
    assert len(nodes) == 7


def test_world_needs_the_simulator_and_a_good_file(launch_file, tmp_path):
    with pytest.raises(RuntimeError, match='needs backend:=sim'):
        _nodes(launch_file, world=WORLD, backend='hardware')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('platforms: [{name: r1}]\n')
    with pytest.raises(ValueError, match='pose .x, y, psi. is missing'):
        _nodes(launch_file, world=str(bad), params_file='p.yaml')
