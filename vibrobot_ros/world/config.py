"""
The world file: several platforms in one workspace (``vibrobot bringup --world FILE``).

::

    platforms:
      - {name: r1, pose: [0.0, 0.0, 0.0]}          # namespace /r1; x [m], y [m], psi [rad]
      - {name: r2, pose: [0.08, 0.0, 0.0], parameters: {mu: 0.45}}
    workspace: {x: [-0.1, 0.2], y: [-0.1, 0.2]}    # [m]; optional (no edge)

``name`` is the platform's ROS namespace (one token: letters, digits, ``_``, not starting
with a digit) and its frame prefix (``r1/odom``, ``r1/base_link``); ``pose`` its start pose
in the world (``odom``) frame; ``parameters`` overrides keys of ``config/platform.yaml``
for that platform only (validated as ``--set`` is).  ``workspace`` is the table: a platform
with a leg outside it has fallen off.  Every problem is a ValueError naming the entry.
"""

from dataclasses import dataclass, field
import math
import re

from .geometry import base_polygon, outside, separation
from ..params import load_params, PARAMETER_SCHEMA, Params, read_yaml

__all__ = ['PlatformSpec', 'WorldConfig', 'load_world', 'world_from_mapping']

_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
_TOP_KEYS = {'platforms', 'workspace'}
_PLATFORM_KEYS = {'name', 'pose', 'parameters'}


@dataclass(frozen=True)
class PlatformSpec:
    """One platform of a world: namespace, start pose, parameters."""

    name: str
    pose: tuple                 # (x, y, psi) [m, m, rad] in the world frame
    params: object              # vibrobot_ros.params.Params
    overrides: dict = field(default_factory=dict)   # the keys the world file set

    @property
    def frame_prefix(self):
        """Frame prefix of this platform's frames: ``name/``."""
        return self.name + '/'


@dataclass(frozen=True)
class WorldConfig:
    """Platforms and the workspace rectangle (None: no edge)."""

    platforms: tuple
    workspace: tuple = None     # ((x_lo, x_hi), (y_lo, y_hi)) [m]

    def names(self):
        """Namespaces of the platforms, in file order."""
        return [p.name for p in self.platforms]


def _numbers(value, n, where):
    if (not isinstance(value, (list, tuple)) or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)
            or not all(math.isfinite(v) for v in value)):
        raise ValueError(f'{where}: expected {n} finite numbers, got {value!r}')
    return tuple(float(v) for v in value)


def _platform(entry, index, base_config, source):
    where = f'{source}: platforms[{index}]'
    if not isinstance(entry, dict):
        raise ValueError(f'{where}: expected a mapping with name and pose, got {entry!r}')
    unknown = sorted(set(entry) - _PLATFORM_KEYS)
    if unknown:
        raise ValueError(f'{where}: unknown key(s) {", ".join(map(repr, unknown))}; '
                         f'known: {", ".join(sorted(_PLATFORM_KEYS))}')
    name = entry.get('name')
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f'{where}: name {name!r} must be one ROS name token (letters, '
                         'digits, _; not starting with a digit), e.g. r1')
    where = f'{source}: platform {name!r}'
    if 'pose' not in entry:
        raise ValueError(f'{where}: pose [x, y, psi] is missing')
    pose = _numbers(entry['pose'], 3, f'{where}: pose [x m, y m, psi rad]')
    overrides = entry.get('parameters') or {}
    if not isinstance(overrides, dict):
        raise ValueError(f'{where}: parameters must be a mapping of platform.yaml keys')
    bad = sorted(k for k in overrides if k not in PARAMETER_SCHEMA)
    if bad:
        raise ValueError(f'{where}: unknown parameter(s) {", ".join(map(repr, bad))}; '
                         f'known keys: {", ".join(PARAMETER_SCHEMA)}')
    try:
        if isinstance(base_config, Params):    # e.g. the simulator node's parameters
            params = base_config.replace(**overrides)
        else:
            params = load_params(base_config, overrides=list(overrides.items()))
    except ValueError as exc:
        raise ValueError(f'{where}: {exc}') from None
    return PlatformSpec(name=name, pose=pose, params=params, overrides=dict(overrides))


def _workspace(value, source):
    if value is None:
        return None
    where = f'{source}: workspace'
    if not isinstance(value, dict) or set(value) != {'x', 'y'}:
        raise ValueError(f'{where}: expected {{x: [lo, hi], y: [lo, hi]}} in metres, '
                         f'got {value!r}')
    box = []
    for axis in ('x', 'y'):
        lo, hi = _numbers(value[axis], 2, f'{where}.{axis} [lo, hi]')
        if not lo < hi:
            raise ValueError(f'{where}.{axis}: lo {lo} must be below hi {hi}')
        box.append((lo, hi))
    return tuple(box)


def world_from_mapping(data, source='world', base_config=None):
    """
    Validate a parsed world file; return a :class:`WorldConfig`.

    ``base_config``: the parameters the platforms' overrides apply to: a parameter file
    (default: the shipped ``config/platform.yaml``) or a :class:`~vibrobot_ros.params.Params`.
    """
    if not isinstance(data, dict):
        raise ValueError(f'{source}: expected a mapping with platforms (and workspace)')
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ValueError(f'{source}: unknown key(s) {", ".join(map(repr, unknown))}; '
                         f'known: {", ".join(sorted(_TOP_KEYS))}')
    entries = data.get('platforms')
    if not isinstance(entries, list) or not entries:
        raise ValueError(f'{source}: platforms must be a non-empty list')
    platforms = tuple(_platform(e, i, base_config, source) for i, e in enumerate(entries))
    names = [p.name for p in platforms]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f'{source}: platform name(s) used twice: {", ".join(twice)}')
    workspace = _workspace(data.get('workspace'), source)
    polys = {p.name: base_polygon(p.params.platform, p.pose) for p in platforms}
    for p in platforms:
        if workspace is not None and outside(polys[p.name], workspace):
            raise ValueError(f'{source}: platform {p.name!r} at {list(p.pose)} starts with '
                             f'a leg outside the workspace {list(map(list, workspace))}')
    for i, p in enumerate(platforms):
        for q in platforms[i + 1:]:
            if separation(polys[p.name], polys[q.name]) <= 0.0:
                raise ValueError(f'{source}: platforms {p.name!r} and {q.name!r} overlap '
                                 'at their start poses')
    return WorldConfig(platforms=platforms, workspace=workspace)


def load_world(path, base_config=None):
    """Read and validate a world file (YAML); ValueError names any problem."""
    data = read_yaml(path, 'the world file')
    return world_from_mapping(data, source=str(path), base_config=base_config)
