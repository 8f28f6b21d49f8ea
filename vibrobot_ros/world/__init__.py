"""
Several platforms in one workspace, without ROS.

:mod:`.config` reads the world file, :mod:`.geometry` places the bases and measures their
separation, :class:`.world.World` steps every platform's physics and board on one clock and
reports collisions and platforms that fall off the table.
"""

from .config import load_world, PlatformSpec, world_from_mapping, WorldConfig
from .geometry import base_polygon, contact_point, separation
from .world import World, WorldEvent

__all__ = ['PlatformSpec', 'World', 'WorldConfig', 'WorldEvent', 'base_polygon',
           'contact_point', 'load_world', 'separation', 'world_from_mapping']
