"""Robot description for viewers: the URDF built from the platform's parameters."""

from .urdf import JOINT_NAMES, mass_position, robot_description

__all__ = ['JOINT_NAMES', 'mass_position', 'robot_description']
