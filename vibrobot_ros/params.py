"""
Physical parameters of the platform and its motors, with validation.

The defaults live in ``config/platform.yaml`` (a ROS 2 parameter file, so the
same file loads with ``--ros-args --params-file``).  Keys are the paper's
symbols.  Values load into frozen dataclasses; every problem with a value
raises :class:`ValueError` naming the key and its allowed range.
"""

from dataclasses import dataclass, fields
import math
import os

__all__ = [
    'BOARD_SECTION', 'Motor', 'PARAMETER_SCHEMA', 'Params', 'Platform', 'default_config_path',
    'derive_motor_constants', 'load_params', 'parse_override', 'params_from_mapping',
]


@dataclass(frozen=True)
class Spec:
    """Schema entry of one parameter: unit, meaning and allowed range."""

    section: str
    unit: str
    description: str
    low: float
    high: float = math.inf
    low_inclusive: bool = False

    def check(self, key, value):
        """Return ``value`` as float, or raise ValueError naming the key and range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(
                f'parameter {key!r} must be a number, got {value!r} ({type(value).__name__})')
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'parameter {key!r} must be finite, got {value!r}; '
                             f'allowed range {self.range_text()}')
        ok_low = value >= self.low if self.low_inclusive else value > self.low
        if not ok_low or value > self.high:
            unit = '' if self.unit == '-' else ' ' + self.unit
            raise ValueError(f'parameter {key!r} = {value!r} is out of range; '
                             f'allowed range {self.range_text()}{unit}')
        return value

    def range_text(self):
        """Human-readable interval, e.g. ``(0, inf)`` or ``[0, 0.3333]``."""
        left = '[' if self.low_inclusive else '('
        high = 'inf' if math.isinf(self.high) else f'{self.high:.6g}'
        return f'{left}{self.low:.6g}, {high}]' if not math.isinf(self.high) \
            else f'{left}{self.low:.6g}, inf)'


# Every key of config/platform.yaml.  Ranges: masses, lengths and motor
# constants must be positive; a = d2/H places the motors between the centre
# (a = 0) and the legs (a = 1/3), Sec. 5.3 below Eq. 30.
PARAMETER_SCHEMA = {
    # platform
    'r': Spec('platform', 'm', 'eccentricity of the rotating mass (Table 2)', 0.0),
    'm': Spec('platform', 'kg', 'eccentric mass of one motor (Table 2)', 0.0),
    'M': Spec('platform', 'kg', 'mass of the platform base (Table 2)', 0.0),
    'l': Spec('platform', 'm', 'side length of the triangular base (Table 2)', 0.0),
    'h_o': Spec('platform', 'm', 'height of the motor axes above the ground (Table 2)',
                0.0, low_inclusive=True),
    'mu': Spec('platform', '-', 'Coulomb friction coefficient at the legs (Table 2)', 0.0),
    'g': Spec('platform', 'm/s^2', 'acceleration of gravity', 0.0),
    'a': Spec('platform', '-', 'motor placement d2/H; motors at 2aH from the centre',
              0.0, 1.0 / 3.0, low_inclusive=True),
    'I_zz': Spec('platform', 'kg m^2', 'polar moment of inertia of the base about its CM',
                 0.0),
    # motor
    'R': Spec('motor', 'ohm', 'armature resistance (Table 1)', 0.0),
    'k_T': Spec('motor', 'N m/A', 'torque constant, Eq. 10', 0.0),
    'c': Spec('motor', 'N m', 'Coulomb friction torque of the motor, Eq. 11', 0.0,
              low_inclusive=True),
    'b': Spec('motor', 'N m s/rad', 'viscous friction coefficient of the motor, Eq. 11',
              0.0, low_inclusive=True),
    'J': Spec('motor', 'kg m^2', 'inertia of the eccentric load about the motor axis', 0.0),
    'V_nominal': Spec('motor', 'V', 'nominal operating voltage (Table 1)', 0.0),
}


@dataclass(frozen=True)
class Platform:
    """Platform base, legs and eccentric masses (Table 2, Fig. 4)."""

    r: float
    m: float
    M: float
    l: float  # noqa: E741 -- the paper's symbol for the side length
    h_o: float
    mu: float
    g: float
    a: float
    I_zz: float

    @property
    def H(self):
        """Height of the equilateral base, H = l*sqrt(3)/2 (Fig. 4)."""
        return self.l * math.sqrt(3.0) / 2.0

    @property
    def leg_radius(self):
        """Distance of legs A, B, C from the centre: 2H/3 = l/sqrt(3)."""
        return 2.0 * self.H / 3.0

    @property
    def motor_radius(self):
        """Distance of motors D, E, F from the centre: 2aH (a = d2/H)."""
        return 2.0 * self.a * self.H

    @property
    def horizontal_inertia(self):
        """
        Mass that resists horizontal acceleration: M + 3m.

        The eccentric masses ride on the platform, so their reaction to its
        acceleration adds 3m to the base mass M (the paper's Eq. 20 uses M
        alone; the difference is 3m/M = 0.5 % for Table 2).
        """
        return self.M + 3.0 * self.m

    @property
    def rotational_inertia(self):
        """Polar inertia about the CM including the eccentric masses: I_zz + 3m(2aH)^2."""
        return self.I_zz + 3.0 * self.m * self.motor_radius ** 2

    @property
    def weight(self):
        """Total weight carried by the legs at rest: (M + 3m) g (Eq. 4, Eq. 12)."""
        return (self.M + 3.0 * self.m) * self.g


@dataclass(frozen=True)
class Motor:
    """DC vibration motor constants (Table 1, Eq. 10-11)."""

    R: float
    k_T: float
    c: float
    b: float
    J: float
    V_nominal: float


@dataclass(frozen=True)
class Params:
    """All parameters: ``platform`` and ``motor``."""

    platform: Platform
    motor: Motor

    def as_dict(self):
        """Flat mapping key -> value, the layout of config/platform.yaml."""
        out = {}
        for part in (self.platform, self.motor):
            for f in fields(part):
                out[f.name] = getattr(part, f.name)
        return out

    def replace(self, **changes):
        """Return a validated copy with some keys changed."""
        values = self.as_dict()
        values.update(changes)
        return params_from_mapping(values)


def derive_motor_constants(V_nominal=1.4, omega_nominal_rpm=10000.0, i_nominal=0.110,
                           V_start=0.8, R=10.0):
    """
    Derive k_T, c and b of Eq. 11 from the Table 1 ratings, as Sec. 7.2 says.

    Sec. 7.2: "The torque constant may be calculated by the nominal values of
    Table 1, according to Eqs. (10). The Coulomb level C ... by the starting
    voltage ... the viscous friction coefficient b ... by considering the steady
    state of Eq. (11)."

    1. Eq. 10 at the nominal point: e = V - iR and omega = e / k_T, so
       ``k_T = (V_nominal - i_nominal R) / omega_nominal``.
       Table 1 labels the 110 mA "starting current".  Read as the stalled
       current at the 0.8 V starting voltage it contradicts R = 10 ohm
       (0.8 V / 10 ohm = 80 mA), and with the iR drop neglected
       (k_T = V/omega) the steady state below needs b < 0.  Read as the
       current at the nominal point it closes Eq. 10-11 with b > 0, so that is
       the reading used (an assumption: the paper gives no k_T).
    2. At the starting voltage the stalled motor just overcomes its Coulomb
       torque: ``c = k_T V_start / R`` (T = i k_T, i = V/R at omega = 0).
    3. Steady state of Eq. 11 averaged over a cycle (the m g r sin(theta)
       term averages out): 0 = -(k_T^2/R) omega - c - b omega + (k_T/R) V, so
       ``b = ((k_T/R) V_nominal - c) / omega_nominal - k_T^2 / R``.

    With Table 1: k_T = 2.8648e-4 N m/A, c = 2.2918e-5 N m,
    b = 8.2070e-9 N m s/rad, and a mechanical time constant
    J / (k_T^2/R + b) = 40 ms (about 7 cycles at 10,000 rpm; Sec. 8 expects
    open-loop transients of 4-5 steps).
    """
    omega = omega_nominal_rpm * 2.0 * math.pi / 60.0
    k_T = (V_nominal - i_nominal * R) / omega
    c = k_T * V_start / R
    b = ((k_T / R) * V_nominal - c) / omega - k_T ** 2 / R
    if k_T <= 0 or b < 0:
        raise ValueError('ratings give a non-physical motor: k_T = %g, b = %g' % (k_T, b))
    return {'k_T': k_T, 'c': c, 'b': b}


#: The sub-mapping of config/platform.yaml that holds the motor board's settings
#: (ROS parameters ``board.<name>``; see vibrobot_ros.board.config.load_board_config).
BOARD_SECTION = 'board'


def default_config_path():
    """Path of the shipped config/platform.yaml (source tree or installed share/)."""
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(here, os.pardir, 'config', 'platform.yaml')]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('vibrobot_ros'),
                                       'config', 'platform.yaml'))
    except Exception:  # noqa: BLE001 -- not installed in an ament prefix
        pass
    candidates.append(os.path.join(here, 'data', 'platform.yaml'))
    for path in candidates:
        if os.path.isfile(path):
            return os.path.normpath(path)
    raise FileNotFoundError('config/platform.yaml not found; looked in: '
                            + ', '.join(os.path.normpath(p) for p in candidates))


def _unwrap_ros_parameters(data, path):
    """Accept a flat mapping or a ROS 2 parameter file ``<node>: ros__parameters: {...}``."""
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of parameters, got {type(data).__name__}')
    if 'ros__parameters' in data:
        data = data['ros__parameters']
    elif len(data) == 1:
        (only,) = data.values()
        if isinstance(only, dict) and 'ros__parameters' in only:
            data = only['ros__parameters']
    if not isinstance(data, dict):
        raise ValueError(f'{path}: ros__parameters must be a mapping')
    return data


def read_yaml(path, what, error=ValueError):
    """
    Return the parsed YAML of ``path``; ``error`` (a ValueError) names the file if it fails.

    ``what`` says which file it is in the message (e.g. 'parameter file').  The one
    reader of every YAML file the package takes: parameters, paths, worlds, studies.
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as stream:
            return yaml.safe_load(stream)
    except yaml.YAMLError as exc:
        raise error(f'{path}: malformed YAML: {exc}') from None
    except OSError as exc:
        raise error(f'{path}: cannot read {what}: {exc.strerror}') from None


def read_yaml_mapping(path):
    """Read a parameter YAML file into a flat dict; malformed YAML is a ValueError."""
    data = read_yaml(path, 'parameter file')
    if data is None:
        data = {}
    return _unwrap_ros_parameters(data, path)


def params_from_mapping(values, source='parameters'):
    """Validate a flat mapping of every key and build :class:`Params`."""
    unknown = sorted(set(values) - set(PARAMETER_SCHEMA))
    if unknown:
        raise ValueError(f'{source}: unknown parameter(s) {", ".join(map(repr, unknown))}; '
                         f'known keys: {", ".join(PARAMETER_SCHEMA)}')
    missing = [k for k in PARAMETER_SCHEMA if k not in values]
    if missing:
        raise ValueError(f'{source}: missing parameter(s) {", ".join(map(repr, missing))}')
    checked = {k: spec.check(k, values[k]) for k, spec in PARAMETER_SCHEMA.items()}
    platform = Platform(**{f.name: checked[f.name] for f in fields(Platform)})
    motor = Motor(**{f.name: checked[f.name] for f in fields(Motor)})
    return Params(platform=platform, motor=motor)


def parse_override(text):
    """Parse ``KEY=VALUE`` from ``--set``; raises ValueError naming the problem."""
    if '=' not in text:
        raise ValueError(f'--set expects KEY=VALUE, got {text!r}')
    key, _, raw = text.partition('=')
    key = key.strip()
    if key not in PARAMETER_SCHEMA:
        raise ValueError(f'--set: unknown parameter {key!r}; known keys: '
                         f'{", ".join(PARAMETER_SCHEMA)}')
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f'--set {key}: {raw!r} is not a number') from None
    return key, PARAMETER_SCHEMA[key].check(key, value)


def load_params(path=None, overrides=()):
    """
    Load parameters from ``path`` (default: the shipped platform.yaml).

    ``overrides`` is an iterable of ``KEY=VALUE`` strings or (key, value) pairs
    applied after the file.  Any problem raises ValueError.
    """
    path = path or default_config_path()
    values = dict(read_yaml_mapping(path))
    values.pop(BOARD_SECTION, None)   # the motor board's settings (board.config)
    for item in overrides:
        key, value = parse_override(item) if isinstance(item, str) else item
        if key not in PARAMETER_SCHEMA:
            raise ValueError(f'unknown parameter {key!r}')
        values[key] = value
    return params_from_mapping(values, source=str(path))
