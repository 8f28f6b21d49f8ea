"""
Path files: a YAML list of segments for :func:`~.planner.plan_path`.

Format (SI units: m, rad; angles counterclockwise; each segment in the body
frame ``base_link`` of the pose at its start)::

    name: short path             # optional text
    description: ...             # optional text
    max_step: 0.0                # optional: largest step per cycle [m or rad]; 0 = none
    segments:
      - kind: translate
        distance: 100.0e-6       # [m], >= 0
        direction: 0.0           # [rad], body frame
        step_size: 1.0e-6        # [m per cycle]; 0 or absent = the planner chooses
      - kind: rotate
        angle: 2.0e-3            # [rad], positive counterclockwise
        step_size: 0.0           # [rad per cycle]

Unknown keys, missing ``kind``/``distance``/``angle``, keys of the other
kind and bad values are errors naming the file, the segment and the key.
PyYAML reads ``5e-6`` (no decimal point) as a string; such numeric strings
are accepted as numbers.
"""

import math

from .planner import Segment
from ..params import read_yaml

__all__ = ['PATH_OPTIONS', 'SEGMENT_KEYS', 'load_path', 'parse_path']

PATH_OPTIONS = {'name': '', 'description': '', 'max_step': 0.0}
SEGMENT_KEYS = {
    'translate': {'required': ('distance',), 'optional': ('direction', 'step_size')},
    'rotate': {'required': ('angle',), 'optional': ('step_size',)},
}


def _value(raw, where):
    if isinstance(raw, bool):
        raise ValueError(f'{where}: {raw!r} is not a number')
    if isinstance(raw, str):
        try:
            raw = float(raw)
        except ValueError:
            raise ValueError(f'{where}: {raw!r} is not a number') from None
    if not isinstance(raw, (int, float)):
        raise ValueError(f'{where}: {raw!r} is not a number')
    value = float(raw)
    if not math.isfinite(value):
        raise ValueError(f'{where}: {raw!r} must be finite')
    return value


def _segment(item, where):
    if not isinstance(item, dict):
        raise ValueError(f'{where}: expected a mapping with kind: translate | rotate, got '
                         f'{item!r}')
    kind = item.get('kind')
    if kind not in SEGMENT_KEYS:
        raise ValueError(f'{where}: kind = {kind!r}; valid kinds: translate, rotate')
    keys = SEGMENT_KEYS[kind]
    allowed = {'kind', *keys['required'], *keys['optional']}
    unknown = sorted(set(item) - allowed, key=str)
    if unknown:
        raise ValueError(f'{where}: unknown key(s) {", ".join(map(repr, unknown))} for a '
                         f'{kind} segment; allowed: {", ".join(sorted(allowed))}')
    missing = [k for k in keys['required'] if k not in item]
    if missing:
        raise ValueError(f'{where}: missing {", ".join(missing)} for a {kind} segment')
    values = {k: _value(v, f'{where}: {k}') for k, v in item.items() if k != 'kind'}
    try:
        return Segment(kind, **values)
    except ValueError as exc:
        raise ValueError(f'{where}: {exc}') from None


def parse_path(data, source='path'):
    """Return (segments, options) from a parsed YAML document (see the module doc)."""
    if not isinstance(data, dict):
        raise ValueError(f'{source}: expected a mapping with a segments list, got '
                         f'{type(data).__name__}')
    unknown = sorted(set(data) - set(PATH_OPTIONS) - {'segments'}, key=str)
    if unknown:
        raise ValueError(f'{source}: unknown key(s) {", ".join(map(repr, unknown))}; allowed: '
                         f'segments, {", ".join(PATH_OPTIONS)}')
    items = data.get('segments')
    if not isinstance(items, list) or not items:
        raise ValueError(f'{source}: segments must be a non-empty list of segments')
    segments = tuple(_segment(item, f'{source}: segment {i}') for i, item in enumerate(items))
    options = dict(PATH_OPTIONS)
    for key in ('name', 'description'):
        if key in data:
            if not isinstance(data[key], str):
                raise ValueError(f'{source}: {key} must be text, got {data[key]!r}')
            options[key] = data[key]
    if 'max_step' in data:
        value = _value(data['max_step'], f'{source}: max_step')
        if value < 0.0:
            raise ValueError(f'{source}: max_step = {value!r} must be >= 0 (0 = no limit)')
        options['max_step'] = value
    return segments, options


def load_path(path):
    """
    Read a YAML path file; return (segments: tuple of Segment, options: dict).

    ``options`` has the keys of :data:`PATH_OPTIONS` (name, description,
    max_step).  Any problem (missing file, malformed YAML, unknown keys, bad
    values) raises ValueError naming the file and the place.
    """
    data = read_yaml(path, 'path file')
    return parse_path(data, str(path))
