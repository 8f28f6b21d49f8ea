"""
Study files: what to vary, what to compute, which runs are feasible (ROS-free).

A study file is YAML::

    name: sec6_a_h_o                      # required: [A-Za-z0-9_.-]+
    description: free text
    config: config/platform.yaml          # optional: the base parameter file (default:
                                          # the shipped one); relative to the study file,
                                          # then to the working directory
    set: {mu: 0.5}                        # optional: fixed overrides of the base
    parameters:                           # what varies (any key params.py validates,
      a: {start: 0.0, stop: 0.3333, num: 7}  #  board.NAME for the board's settings)
      h_o: [0.002, 0.004, 0.008]          # a list, {values: [...]}, {start, stop, num[,
                                          # scale: log]}, or a distribution (below)
    samples: 200                          # Monte Carlo: the number of runs ...
    seed: 1                               # ... and the seed (run i draws from (seed, i))
    quantities: [omega_tip, {name: step_range, margin: 0.03}]
    constraints:                          # a run is feasible when all hold
      - {column: omega_tip_trans_rpm, min: 10218, label: no tipping at 10,218 rpm}
      - {column: omega_sl_trans_rpm, less_than: omega_tip_trans_rpm}
    statements:                           # claims judged on the table (report.py)
      - {text: ..., source: Sec. 6, check: {kind: monotonic, column: ..., parameter: ...,
         direction: decreasing}}
    worst: {column: path_end_error_m, count: 5}   # Monte Carlo: the worst runs listed
    plots: [omega_tip_trans_rpm]          # optional: the columns to plot (default: every
                                          # column that varies)

Grids (lists and ranges) form the Cartesian product, in the order written;
distributions need ``samples`` and may not be mixed with grids.  A
distribution is ``{distribution: uniform, low, high}``, ``{distribution:
normal, mean, std}``, ``{distribution: choice, values: [...]}``, or with
``relative: F`` instead of the bounds / ``std`` around the base value
(uniform within +-F of it, normal with std F times it).

Every problem raises :class:`StudyError` (a ValueError) naming the file and
the entry: malformed YAML, unknown keys, a parameter params.py does not know,
a bad distribution, an unknown quantity or option, a constraint on a column
no quantity makes.
"""

from dataclasses import dataclass, field
import hashlib
import json
import math
import os
import re

import numpy as np

__all__ = ['Distribution', 'Parameter', 'StudyError', 'StudySpec', 'load_study',
           'parse_study']

TOP_KEYS = ('name', 'description', 'config', 'set', 'parameters', 'samples', 'seed',
            'quantities', 'constraints', 'statements', 'worst', 'plots')
DISTRIBUTIONS = {
    'uniform': ('low', 'high', 'relative'),
    'normal': ('mean', 'std', 'relative'),
    'choice': ('values',),
}
GRID_KEYS = ('values', 'start', 'stop', 'num', 'scale')
CONSTRAINT_KEYS = ('column', 'min', 'max', 'less_than', 'greater_than', 'label')
MAX_RUNS = 1_000_000
_NAME = re.compile(r'^[A-Za-z0-9_.-]+$')


class StudyError(ValueError):
    """A malformed study file; the message names the file and the entry."""


def _number(where, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StudyError(f'{where}: expected a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise StudyError(f'{where}: {value!r} must be finite')
    return value


def _unknown(where, data, allowed):
    extra = sorted(set(data) - set(allowed))
    if extra:
        raise StudyError(f'{where}: unknown key(s) {", ".join(map(repr, extra))}; '
                         f'allowed: {", ".join(allowed)}')


@dataclass(frozen=True)
class Distribution:
    """A Monte Carlo distribution of one parameter, resolved against the base value."""

    kind: str
    a: float = math.nan        # uniform: low; normal: mean
    b: float = math.nan        # uniform: high; normal: std
    values: tuple = ()         # choice

    def sample(self, rng):
        """Draw one value with ``rng`` (numpy Generator)."""
        if self.kind == 'uniform':
            return float(rng.uniform(self.a, self.b))
        if self.kind == 'normal':
            return float(rng.normal(self.a, self.b))
        return self.values[int(rng.integers(len(self.values)))]

    def describe(self):
        """Short text, e.g. 'uniform [0.425, 0.575]'."""
        if self.kind == 'uniform':
            return f'uniform [{self.a:.6g}, {self.b:.6g}]'
        if self.kind == 'normal':
            return f'normal (mean {self.a:.6g}, std {self.b:.6g})'
        return 'choice of ' + ', '.join(f'{v:.6g}' for v in self.values)


@dataclass(frozen=True)
class Parameter:
    """One varied key: grid ``values`` or a ``distribution``."""

    key: str
    values: tuple = ()
    distribution: Distribution = None

    @property
    def is_grid(self):
        """True for a grid (list or range of values)."""
        return self.distribution is None


@dataclass
class StudySpec:
    """A validated study (see the module docstring)."""

    name: str
    path: str
    description: str
    config: str
    fixed: dict
    parameters: list
    samples: int
    seed: int
    quantities: list          # quantities.Quantity
    constraints: list         # dicts with column, min, max, less_than, greater_than, label
    statements: list          # dicts with text, source, check
    worst: dict
    base_values: dict = field(default_factory=dict)   # the base parameter mapping
    plots: list = None        # columns to plot (None: every column that varies)

    @property
    def mode(self):
        """'grid' or 'monte_carlo'."""
        return 'grid' if all(p.is_grid for p in self.parameters) else 'monte_carlo'

    @property
    def keys(self):
        """Names of the varied parameters, in the order written."""
        return [p.key for p in self.parameters]

    @property
    def run_count(self):
        """Number of runs of the study."""
        if self.mode == 'monte_carlo':
            return self.samples
        return int(np.prod([len(p.values) for p in self.parameters])) if self.parameters else 1

    @property
    def width(self):
        """Digits of the run ids."""
        return max(4, len(str(self.run_count - 1)))

    def run_id(self, index):
        """Run id of run ``index``: 'r' and the zero-padded index (sorts as the index)."""
        return f'r{index:0{self.width}d}'

    def run_values(self, index):
        """Return the varied values of run ``index`` (dict key -> value); deterministic."""
        if self.mode == 'grid':
            sizes = [len(p.values) for p in self.parameters]
            out, rest = {}, index
            for p, n in reversed(list(zip(self.parameters, sizes))):
                out[p.key] = p.values[rest % n]
                rest //= n
            return {p.key: out[p.key] for p in self.parameters}
        rng = np.random.default_rng([self.seed, index])
        return {p.key: p.distribution.sample(rng) for p in self.parameters}

    def run_seed(self, index):
        """Return a per-run seed for quantities with noise (sensor models), from (seed, index)."""
        return int(np.random.default_rng([self.seed, index, 7]).integers(2 ** 31))

    def columns(self):
        """Return the result columns of every quantity, in order."""
        return [c for q in self.quantities for c in q.columns]

    def digest(self):
        """Return a hash of everything that determines the table (resume checks it)."""
        blob = json.dumps({
            'base': self.base_values, 'fixed': self.fixed,
            'parameters': [(p.key, list(p.values), None if p.distribution is None else
                            [p.distribution.kind, p.distribution.a, p.distribution.b,
                             list(p.distribution.values)]) for p in self.parameters],
            'samples': self.samples, 'seed': self.seed,
            'quantities': [(q.name, q.options) for q in self.quantities],
            'constraints': self.constraints,
        }, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _resolve_file(path, base_dir):
    if os.path.isabs(path):
        return path
    for candidate in (os.path.join(base_dir, path), path):
        if os.path.exists(candidate):
            return os.path.normpath(candidate)
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, os.pardir)
    candidate = os.path.join(here, path)
    if os.path.exists(candidate):
        return os.path.normpath(candidate)
    return path


def _grid(where, raw):
    if isinstance(raw, list):
        data = {'values': raw}
    else:
        data = raw
    _unknown(where, data, GRID_KEYS)
    if 'values' in data:
        if set(data) - {'values'}:
            raise StudyError(f'{where}: give either values or start/stop/num, not both')
        values = data['values']
        if not isinstance(values, list) or not values:
            raise StudyError(f'{where}: values must be a non-empty list of numbers')
        return tuple(_number(f'{where}[{i}]', v) for i, v in enumerate(values))
    missing = [k for k in ('start', 'stop', 'num') if k not in data]
    if missing:
        raise StudyError(f'{where}: a range needs start, stop and num (missing '
                         f'{", ".join(missing)}), or give values: [...]')
    start, stop = _number(f'{where}.start', data['start']), _number(f'{where}.stop', data['stop'])
    num = data['num']
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise StudyError(f'{where}.num: expected an integer >= 1, got {num!r}')
    scale = data.get('scale', 'linear')
    if scale not in ('linear', 'log'):
        raise StudyError(f'{where}.scale: {scale!r}; use linear or log')
    if scale == 'log':
        if start <= 0 or stop <= 0:
            raise StudyError(f'{where}: a log range needs start and stop > 0')
        return tuple(float(v) for v in np.geomspace(start, stop, num))
    return tuple(float(v) for v in np.linspace(start, stop, num))


def _distribution(where, data, base):
    kind = data.get('distribution')
    if kind not in DISTRIBUTIONS:
        raise StudyError(f'{where}.distribution: {kind!r}; known: {", ".join(DISTRIBUTIONS)}')
    _unknown(where, data, ('distribution',) + DISTRIBUTIONS[kind])
    if kind == 'choice':
        values = data.get('values')
        if not isinstance(values, list) or not values:
            raise StudyError(f'{where}: choice needs values: [a non-empty list of numbers]')
        return Distribution('choice', values=tuple(_number(f'{where}.values[{i}]', v)
                                                   for i, v in enumerate(values)))
    first, second = DISTRIBUTIONS[kind][:2]
    if 'relative' in data:
        if first in data or second in data:
            raise StudyError(f'{where}: give relative or {first}/{second}, not both')
        rel = _number(f'{where}.relative', data['relative'])
        if rel < 0:
            raise StudyError(f'{where}.relative: {rel!r} must be >= 0')
        if base is None:
            raise StudyError(f'{where}: relative needs a numeric base value of the key')
        if kind == 'uniform':
            low, high = sorted((base * (1.0 - rel), base * (1.0 + rel)))
            return Distribution('uniform', low, high)
        return Distribution('normal', base, abs(base) * rel)
    missing = [k for k in (first, second) if k not in data]
    if missing:
        raise StudyError(f'{where}: {kind} needs {first} and {second} (or relative); missing '
                         f'{", ".join(missing)}')
    a, b = _number(f'{where}.{first}', data[first]), _number(f'{where}.{second}', data[second])
    if kind == 'uniform' and not a <= b:
        raise StudyError(f'{where}: uniform needs low <= high, got {a!r} > {b!r}')
    if kind == 'normal' and b < 0:
        raise StudyError(f'{where}.std: {b!r} must be >= 0')
    return Distribution(kind, a, b)


def _get_nested(values, key):
    node = values
    for part in key.split('.'):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def set_nested(values, key, value):
    """Set ``key`` (dotted for nested mappings, e.g. ``board.rate_hz``) in ``values``."""
    parts = key.split('.')
    node = values
    for part in parts[:-1]:
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        else:
            child = dict(child)
            node[part] = child
        node = child
    node[parts[-1]] = value


def build_params(base_values, changes):
    """
    Return the validated (Params, BoardConfig) of the base mapping with ``changes``.

    ``changes``: key -> value; ``board.NAME`` keys go to the board's settings,
    every other key (dotted for nested maps) to the platform mapping that
    ``params.params_from_mapping`` validates, so any key it knows can vary.
    Raises ValueError with params.py's message for an unknown key or a bad value.
    """
    from ..board.config import BoardConfig
    from ..params import BOARD_SECTION, params_from_mapping
    values = json.loads(json.dumps(base_values))   # deep copy of plain data
    for key, value in changes.items():
        set_nested(values, key, value)
    board = values.pop(BOARD_SECTION, None) or {}
    if not isinstance(board, dict):
        raise ValueError(f'{BOARD_SECTION!r} must be a mapping of board settings')
    params = params_from_mapping(values)
    try:
        board_config = BoardConfig().replace(**board)
    except TypeError as exc:
        raise ValueError(f'board settings: {exc}') from None
    return params, board_config


def _constraint(where, data, columns):
    if not isinstance(data, dict):
        raise StudyError(f'{where}: expected a mapping such as {{column: X, min: V}}')
    _unknown(where, data, CONSTRAINT_KEYS)
    column = data.get('column')
    if column not in columns:
        raise StudyError(f'{where}.column: {column!r} is not a column of the quantities; '
                         f'columns: {", ".join(columns)}')
    tests = [k for k in ('min', 'max', 'less_than', 'greater_than') if k in data]
    if not tests:
        raise StudyError(f'{where}: give at least one of min, max, less_than, greater_than')
    out = {'column': column}
    for k in ('min', 'max'):
        if k in data:
            out[k] = _number(f'{where}.{k}', data[k])
    for k in ('less_than', 'greater_than'):
        if k in data:
            if data[k] not in columns:
                raise StudyError(f'{where}.{k}: {data[k]!r} is not a column; columns: '
                                 f'{", ".join(columns)}')
            out[k] = data[k]
    label = data.get('label')
    if label is None:
        parts = [f'{column} >= {out["min"]:g}' if 'min' in out else '',
                 f'{column} <= {out["max"]:g}' if 'max' in out else '',
                 f'{column} < {out["less_than"]}' if 'less_than' in out else '',
                 f'{column} > {out["greater_than"]}' if 'greater_than' in out else '']
        label = ' and '.join(p for p in parts if p)
    out['label'] = str(label)
    return out


def parse_study(data, path='<study>', base_dir='.', config=None, overrides=()):
    """
    Validate a study mapping (the parsed YAML) and return a :class:`StudySpec`.

    ``config`` replaces the file's ``config``; ``overrides`` (KEY=VALUE texts or
    (key, value) pairs, the command line's ``--set``) apply after its ``set``.
    """
    from ..params import BOARD_SECTION, default_config_path, read_yaml_mapping
    from .quantities import parse_quantities
    from .report import parse_statement
    if not isinstance(data, dict):
        raise StudyError(f'{path}: a study file must be a mapping (name:, parameters:, '
                         f'quantities:, ...), got {type(data).__name__}')
    _unknown(path, data, TOP_KEYS)
    name = data.get('name')
    if not isinstance(name, str) or not _NAME.match(name):
        raise StudyError(f'{path}: name: expected a name of letters, digits, _ . -, got '
                         f'{name!r}')
    description = data.get('description', '')
    if not isinstance(description, str):
        raise StudyError(f'{path}: description must be text')
    config = config if config is not None else data.get('config')
    if config is None:
        config = default_config_path()
    elif not isinstance(config, str):
        raise StudyError(f'{path}: config must be a file name')
    else:
        config = _resolve_file(config, base_dir)
    try:
        base_values = dict(read_yaml_mapping(config))
    except ValueError as exc:
        raise StudyError(f'{path}: config: {exc}') from None
    fixed = data.get('set') or {}
    if not isinstance(fixed, dict):
        raise StudyError(f'{path}: set must be a mapping KEY: VALUE')
    fixed = dict(fixed)
    for item in overrides:
        if isinstance(item, str):
            key, sep, raw = item.partition('=')
            if not sep:
                raise StudyError(f'--set expects KEY=VALUE, got {item!r}')
            try:
                item = (key.strip(), float(raw))
            except ValueError:
                raise StudyError(f'--set {key.strip()}: {raw!r} is not a number') from None
        fixed[item[0]] = item[1]
    for key, value in fixed.items():
        set_nested(base_values, str(key), value)
    try:
        build_params(base_values, {})
    except ValueError as exc:
        raise StudyError(f'{path}: set: {exc}') from None

    raw_params = data.get('parameters') or {}
    if not isinstance(raw_params, dict):
        raise StudyError(f'{path}: parameters must be a mapping KEY: values or distribution')
    parameters = []
    for key, raw in raw_params.items():
        key = str(key)
        where = f'{path}: parameters.{key}'
        base = _get_nested(base_values, key)
        base = float(base) if isinstance(base, (int, float)) and not isinstance(base, bool) \
            else None
        if isinstance(raw, dict) and 'distribution' in raw:
            param = Parameter(key, distribution=_distribution(where, raw, base))
            probe = param.distribution.values[0] if param.distribution.kind == 'choice' \
                else (param.distribution.a + param.distribution.b) / 2.0 \
                if param.distribution.kind == 'uniform' else param.distribution.a
        elif isinstance(raw, (list, dict)):
            param = Parameter(key, values=_grid(where, raw))
            for value in param.values[1:]:   # each grid value alone against the base
                try:
                    build_params(base_values, {key: value})
                except ValueError as exc:
                    raise StudyError(f'{where}: {exc}') from None
            probe = param.values[0]
        else:
            raise StudyError(f'{where}: expected a list of values, a range {{start, stop, '
                             f'num}} or a distribution {{distribution: ...}}, got {raw!r}')
        try:
            build_params(base_values, {key: probe})
        except ValueError as exc:
            raise StudyError(f'{where}: {exc}') from None
        if key == BOARD_SECTION:
            raise StudyError(f'{where}: vary board.NAME, not the whole board section')
        parameters.append(param)
    kinds = {p.is_grid for p in parameters}
    if len(kinds) > 1:
        raise StudyError(f'{path}: parameters mix grids and distributions; a study is either '
                         'a grid (lists / ranges) or a Monte Carlo (distributions + samples)')
    monte_carlo = parameters and not parameters[0].is_grid
    samples = data.get('samples')
    seed = data.get('seed', 0)
    if monte_carlo:
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise StudyError(f'{path}: samples: a Monte Carlo study needs samples: N >= 1, '
                             f'got {samples!r}')
    elif samples is not None:
        raise StudyError(f'{path}: samples is only for distributions (a grid has one run per '
                         'combination)')
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f'{path}: seed must be an integer >= 0, got {seed!r}')

    try:
        quantities = parse_quantities(data.get('quantities'), base_dir)
    except ValueError as exc:
        raise StudyError(f'{path}: quantities: {exc}') from None
    columns = [c for q in quantities for c in q.columns]
    raw_cons = data.get('constraints') or []
    if not isinstance(raw_cons, list):
        raise StudyError(f'{path}: constraints must be a list')
    constraints = [_constraint(f'{path}: constraints[{i}]', c, columns)
                   for i, c in enumerate(raw_cons)]
    raw_st = data.get('statements') or []
    if not isinstance(raw_st, list):
        raise StudyError(f'{path}: statements must be a list')
    statements = [parse_statement(f'{path}: statements[{i}]', s, columns,
                                  [p.key for p in parameters], monte_carlo)
                  for i, s in enumerate(raw_st)]
    worst = data.get('worst') or {}
    if not isinstance(worst, dict):
        raise StudyError(f'{path}: worst must be a mapping {{column: X, count: N}}')
    _unknown(f'{path}: worst', worst, ('column', 'count', 'largest'))
    if worst:
        if worst.get('column') not in columns:
            raise StudyError(f'{path}: worst.column: {worst.get("column")!r} is not a column; '
                             f'columns: {", ".join(columns)}')
        count = worst.get('count', 5)
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise StudyError(f'{path}: worst.count must be an integer >= 1')
        worst = {'column': worst['column'], 'count': count,
                 'largest': bool(worst.get('largest', True))}
    plots = data.get('plots')
    if plots is not None:
        if not isinstance(plots, list):
            raise StudyError(f'{path}: plots must be a list of columns')
        for c in plots:
            if c not in columns:
                raise StudyError(f'{path}: plots: {c!r} is not a column; columns: '
                                 f'{", ".join(columns)}')
    spec = StudySpec(name=name, path=path, description=description, config=config,
                     fixed=fixed, parameters=parameters, samples=samples or 0, seed=seed,
                     quantities=quantities, constraints=constraints, statements=statements,
                     worst=worst, base_values=base_values, plots=plots)
    if spec.run_count > MAX_RUNS:
        raise StudyError(f'{path}: {spec.run_count} runs; at most {MAX_RUNS}')
    return spec


def load_study(path, config=None, overrides=()):
    """Read and validate the study file ``path`` (see :func:`parse_study`); StudyError."""
    from ..params import read_yaml
    data = read_yaml(path, 'the study file', StudyError)
    if data is None:
        raise StudyError(f'{path}: the study file is empty')
    return parse_study(data, path, os.path.dirname(os.path.abspath(path)), config, overrides)


def grid_shape(spec):
    """Sizes of the grid axes, in the order written (grid studies)."""
    return tuple(len(p.values) for p in spec.parameters)


def grid_index(spec, index):
    """Return the grid position (tuple of axis indices) of run ``index``."""
    return tuple(int(i) for i in np.unravel_index(index, grid_shape(spec)))
