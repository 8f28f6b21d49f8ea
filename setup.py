"""Build script of the vibrobot_ros package (ament_python, also plain pip)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'vibrobot_ros'

# Console scripts, as 'name = module:function'.  Each one is also linked into
# <prefix>/lib/vibrobot_ros/ (setup.cfg, scripts/setup.sh) so `ros2 run` finds it.
console_scripts = [
    'vibrobot = vibrobot_ros.cli:main',
    # --- ROS 2 node entry points ---
    # Node name = executable name (`ros2 run vibrobot_ros simulator`); the
    # 'vibrobot-*' aliases are the same nodes for a plain pip install.
    'simulator = vibrobot_ros.nodes.simulator:main',
    'driver = vibrobot_ros.nodes.driver:main',
    'planner = vibrobot_ros.nodes.planner:main',
    'vibrobot-simulator = vibrobot_ros.nodes.simulator:main',
    'vibrobot-driver = vibrobot_ros.nodes.driver:main',
    'hardware_bridge = vibrobot_ros.nodes.hardware_bridge:main',
    'vibrobot-hardware-bridge = vibrobot_ros.nodes.hardware_bridge:main',
    'vibrobot-planner = vibrobot_ros.nodes.planner:main',
    'velocity = vibrobot_ros.nodes.velocity:main',
    'vibrobot-velocity = vibrobot_ros.nodes.velocity:main',
    'view = vibrobot_ros.nodes.view:main',
    'vibrobot-view = vibrobot_ros.nodes.view:main',
]


def _build_py_class():
    """Return a build_py that copies config/platform.yaml into vibrobot_ros/data/."""
    from setuptools.command.build_py import build_py

    class BuildPy(build_py):
        """Copy the shipped parameter file into the wheel as vibrobot_ros/data/platform.yaml."""

        def run(self):
            super().run()
            if getattr(self, 'editable_mode', False):
                return  # an editable install reads config/ from the source tree
            target = os.path.join(self.build_lib, package_name, 'data')
            self.mkpath(target)
            self.copy_file(os.path.join('config', 'platform.yaml'),
                           os.path.join(target, 'platform.yaml'))

    return BuildPy


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/config/foxglove', sorted(glob('config/foxglove/*.json'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    include_package_data=False,
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'numba', 'mcap', 'pyserial',
                      'foxglove-sdk'],
    zip_safe=False,
    maintainer='vibrobot_ros maintainers',
    maintainer_email='maintainers@vibrobot-ros.invalid',
    description='Simulation, analysis and control of a vibration-driven microrobot (ROS 2).',
    license='Apache-2.0',
    python_requires='>=3.10',
    extras_require={'test': ['pytest', 'hypothesis']},  # colcon test picks pytest from this
    cmdclass={'build_py': _build_py_class()},
    entry_points={'console_scripts': console_scripts},
)
