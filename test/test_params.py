"""Parameters: defaults of Tables 1-2, derived motor constants, validation and overrides."""

import dataclasses
import math

import pytest
from vibrobot_ros import params as prm
from vibrobot_ros.params import (derive_motor_constants, load_params, PARAMETER_SCHEMA,
                                 params_from_mapping, parse_override, read_yaml_mapping)
import yaml


@pytest.fixture(scope='module')
def defaults():
    return load_params()


@pytest.fixture(scope='module')
def flat(defaults):
    return defaults.as_dict()


def _write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return str(path)


def _ros_yaml(values):
    return yaml.safe_dump({'/**': {'ros__parameters': dict(values)}})


# --- defaults -----------------------------------------------------------------------

@pytest.mark.parametrize('key, value', [
    ('r', 0.00177), ('m', 0.00021), ('M', 0.12), ('l', 0.05), ('h_o', 0.004), ('mu', 0.5),
])
def test_table2_defaults(defaults, key, value):
    assert getattr(defaults.platform, key) == value


def test_table1_defaults(defaults):
    assert defaults.motor.R == 10.0
    assert defaults.motor.V_nominal == 1.4


def test_every_schema_key_loaded(flat):
    assert set(flat) == set(PARAMETER_SCHEMA)
    assert all(isinstance(v, float) and math.isfinite(v) for v in flat.values())


def test_derived_geometry(defaults):
    p = defaults.platform
    assert p.H == pytest.approx(0.05 * math.sqrt(3) / 2, rel=1e-15)
    assert p.leg_radius == pytest.approx(0.05 / math.sqrt(3), rel=1e-15)
    assert 0.0 <= p.a <= 1.0 / 3.0
    assert p.weight == pytest.approx((0.12 + 3 * 0.00021) * p.g, rel=1e-15)


def test_derive_motor_constants_reproduce_yaml(defaults):
    derived = derive_motor_constants()
    for key in ('k_T', 'c', 'b'):
        assert derived[key] == pytest.approx(getattr(defaults.motor, key), rel=1e-12), key


def test_derive_motor_constants_closes_eq10_eq11():
    d = derive_motor_constants()
    w = 10000 * 2 * math.pi / 60
    # Eq. 10 at the nominal point: k_T w = V - i R
    assert d['k_T'] * w == pytest.approx(1.4 - 0.110 * 10.0, rel=1e-12)
    # starting voltage: k_T (0.8 V / R) = c
    assert d['k_T'] * 0.8 / 10.0 == pytest.approx(d['c'], rel=1e-12)
    # steady state of the averaged Eq. 11 at 1.4 V, 10,000 rpm
    resid = -(d['k_T'] ** 2 / 10.0) * w - d['c'] - d['b'] * w + d['k_T'] / 10.0 * 1.4
    assert abs(resid) < 1e-12 * d['c']
    assert d['b'] > 0.0


def test_derive_motor_constants_rejects_nonphysical():
    with pytest.raises(ValueError):
        derive_motor_constants(V_nominal=1.0, i_nominal=0.110, R=10.0)  # k_T < 0


# --- validation -----------------------------------------------------------------------

def test_missing_key_named(flat):
    values = dict(flat)
    del values['mu']
    with pytest.raises(ValueError, match=r"'mu'"):
        params_from_mapping(values)


def test_missing_key_in_file_named(tmp_path, flat):
    values = dict(flat)
    del values['h_o']
    with pytest.raises(ValueError, match=r"'h_o'"):
        load_params(_write(tmp_path, _ros_yaml(values)))


@pytest.mark.parametrize('key, bad', [
    ('m', 0.0), ('m', -1e-4), ('M', 0.0), ('M', -0.12), ('mu', 0.0), ('mu', -0.5),
    ('a', -0.01), ('a', 0.34), ('a', 1.0), ('r', 0.0), ('l', -0.05), ('R', 0.0),
    ('J', 0.0), ('g', -9.81), ('h_o', -0.001),
])
def test_out_of_range_names_key_and_range(defaults, key, bad):
    with pytest.raises(ValueError) as info:
        defaults.replace(**{key: bad})
    msg = str(info.value)
    assert repr(key) in msg
    assert 'range' in msg
    assert PARAMETER_SCHEMA[key].range_text() in msg


def test_a_range_text_is_zero_to_one_third(defaults):
    with pytest.raises(ValueError) as info:
        defaults.replace(a=0.5)
    msg = str(info.value)
    assert "'a'" in msg and '[0, 0.333333]' in msg


@pytest.mark.parametrize('key, ok', [('a', 0.0), ('a', 1.0 / 3.0), ('h_o', 0.0), ('c', 0.0),
                                     ('b', 0.0)])
def test_inclusive_bounds_accepted(defaults, key, ok):
    assert defaults.replace(**{key: ok}).as_dict()[key] == ok


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_rejected(defaults, bad):
    with pytest.raises(ValueError, match=r"'M'.*finite"):
        defaults.replace(M=bad)


@pytest.mark.parametrize('bad', ['0.5', 'abc', None, [0.5], True])
def test_non_number_rejected(defaults, bad):
    with pytest.raises(ValueError, match=r"'mu'.*number"):
        defaults.replace(mu=bad)


def test_string_value_in_yaml_rejected(tmp_path, flat):
    values = dict(flat)
    values['r'] = 'big'
    with pytest.raises(ValueError, match=r"'r'"):
        load_params(_write(tmp_path, _ros_yaml(values)))


def test_nan_in_yaml_rejected(tmp_path, flat):
    text = _ros_yaml(flat).replace('mu: 0.5', 'mu: .nan')
    assert '.nan' in text
    with pytest.raises(ValueError, match=r"'mu'"):
        load_params(_write(tmp_path, text))


def test_unknown_key_named(defaults, flat):
    values = dict(flat, mu_static=0.6)
    with pytest.raises(ValueError, match=r"'mu_static'"):
        params_from_mapping(values)
    with pytest.raises(ValueError, match=r"'mu_static'"):
        defaults.replace(mu_static=0.6)


def test_malformed_yaml(tmp_path):
    path = _write(tmp_path, '/**:\n  ros__parameters:\n    r: [0.1\n    m: : :\n')
    with pytest.raises(ValueError, match='malformed YAML'):
        read_yaml_mapping(path)
    with pytest.raises(ValueError, match='malformed YAML'):
        load_params(path)


@pytest.mark.parametrize('text', ['- 1\n- 2\n', '42\n', '"just a string"\n'])
def test_non_mapping_yaml(tmp_path, text):
    with pytest.raises(ValueError, match='mapping'):
        load_params(_write(tmp_path, text))


def test_ros_parameters_not_a_mapping(tmp_path):
    with pytest.raises(ValueError, match='ros__parameters'):
        load_params(_write(tmp_path, '/**:\n  ros__parameters: [1, 2]\n'))


def test_missing_file():
    with pytest.raises(ValueError, match='cannot read'):
        load_params('/nonexistent/dir/platform.yaml')


def test_empty_file_reports_missing_keys(tmp_path):
    with pytest.raises(ValueError, match='missing'):
        load_params(_write(tmp_path, ''))


# --- file formats -------------------------------------------------------------------------

def test_ros_wrapper_and_flat_mapping_load(tmp_path, defaults, flat):
    ros = load_params(_write(tmp_path, _ros_yaml(flat), 'ros.yaml'))
    plain = load_params(_write(tmp_path, yaml.safe_dump(dict(flat)), 'flat.yaml'))
    named = load_params(_write(tmp_path, yaml.safe_dump(
        {'vibrobot_simulator': {'ros__parameters': dict(flat)}}), 'named.yaml'))
    bare = load_params(_write(tmp_path, yaml.safe_dump({'ros__parameters': dict(flat)}),
                              'bare.yaml'))
    assert ros == plain == named == bare == defaults


def test_default_config_path_is_shipped_file():
    path = prm.default_config_path()
    assert path.endswith('platform.yaml')
    assert load_params(path) == load_params()


# --- overrides ------------------------------------------------------------------------

def test_overrides_applied(defaults):
    p = load_params(overrides=['mu=0.4', ' M = 0.15', ('h_o', 0.003)])
    assert p.platform.mu == 0.4
    assert p.platform.M == 0.15
    assert p.platform.h_o == 0.003
    assert p.platform.r == defaults.platform.r
    assert p.motor == defaults.motor


def test_override_later_wins():
    assert load_params(overrides=['mu=0.4', 'mu=0.3']).platform.mu == 0.3


def test_parse_override():
    assert parse_override('a=0.25') == ('a', 0.25)
    assert parse_override('k_T=1e-4') == ('k_T', 1e-4)


@pytest.mark.parametrize('text, pattern', [
    ('mu0.4', 'KEY=VALUE'),
    ('nu=0.4', "'nu'"),
    ('mu=abc', 'mu.*not a number'),
    ('mu=-0.4', "'mu'.*range"),
    ('a=0.5', "'a'.*range"),
    ('M=nan', "'M'.*finite"),
    ('mu=', 'mu.*not a number'),
])
def test_bad_overrides(text, pattern):
    with pytest.raises(ValueError, match=pattern):
        parse_override(text)
    with pytest.raises(ValueError, match=pattern):
        load_params(overrides=[text])


def test_bad_tuple_override():
    with pytest.raises(ValueError, match="'zeta'"):
        load_params(overrides=[('zeta', 1.0)])
    with pytest.raises(ValueError, match="'mu'"):
        load_params(overrides=[('mu', 0.0)])


# --- immutability -------------------------------------------------------------------------

def test_frozen(defaults):
    with pytest.raises(dataclasses.FrozenInstanceError):
        defaults.platform.mu = 0.3
    with pytest.raises(dataclasses.FrozenInstanceError):
        defaults.motor.R = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        defaults.platform = None


def test_replace_returns_validated_copy(defaults):
    q = defaults.replace(mu=0.3, M=0.1)
    assert q.platform.mu == 0.3 and q.platform.M == 0.1
    assert defaults.platform.mu == 0.5 and defaults.platform.M == 0.12
    assert q.platform.r == defaults.platform.r
