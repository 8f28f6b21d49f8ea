"""``vibrobot analyze``: JSON keys and values, text output and argument errors."""

import json
import math
import os
import subprocess
import sys

import pytest

from vibrobot_ros.cli import main
from vibrobot_ros.cli.analyze import JSON_KEYS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# ``python -m vibrobot_ros.cli`` does not run: the package has no __main__.py,
# so the exit status is checked through main() in a child interpreter.
RUN_MAIN = 'import sys; from vibrobot_ros.cli import main; sys.exit(main(sys.argv[1:]))'


def _json(capsys, *args):
    assert main(['analyze', '--json', *args]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def test_json_keys_and_values(capsys):
    report = _json(capsys)
    assert set(report) == set(JSON_KEYS) == {
        'omega_sl_trans_rpm', 'omega_c_trans_rpm', 'omega_tip_trans_rpm', 'omega_sl_rot_rpm',
        'omega_c_rot_rpm', 'omega_hop_rot_rpm', 'horizontal_inertia_kg', 'step_table',
        'rotation_table'}
    assert report['omega_sl_trans_rpm'] == pytest.approx(8519.4, rel=5e-4)
    assert report['omega_c_trans_rpm'] == pytest.approx(9685.6, rel=5e-4)
    assert report['omega_tip_trans_rpm'] == pytest.approx(10752.0, rel=1e-3)
    assert report['omega_sl_rot_rpm'] == pytest.approx(8272.2, rel=1e-4)
    assert report['omega_c_rot_rpm'] == pytest.approx(8876.5, rel=1e-4)
    assert report['omega_hop_rot_rpm'] == pytest.approx(9837.3, rel=1e-4)
    assert report['horizontal_inertia_kg'] == pytest.approx(0.12 + 3 * 0.00021)


def test_default_grid(capsys):
    report = _json(capsys)
    steps, rotation = report['step_table'], report['rotation_table']
    speeds = [row['omega_rpm'] for row in steps]
    assert speeds == [row['omega_rpm'] for row in rotation]  # the same speeds
    assert speeds == sorted(speeds)
    assert {9400.0, 9740.0, 10218.0} <= set(speeds)
    assert len(speeds) >= 16
    for row in steps:
        assert set(row) == {'omega_rpm', 'x_total_m', 'mode'}
    for row in rotation:
        assert set(row) == {'omega_rpm', 'psi_total_rad', 'mode'}
    # at least 8 speeds inside each locomotion range
    assert sum(row['mode'] == 'locomotion' for row in steps) >= 8
    assert sum(row['mode'] == 'locomotion' for row in rotation) >= 8
    by_speed = {row['omega_rpm']: row for row in steps}
    assert by_speed[9400.0] == {'omega_rpm': 9400.0, 'x_total_m': 0.0, 'mode': 'closed_orbit'}
    assert by_speed[10218.0]['mode'] == 'locomotion'
    assert by_speed[10218.0]['x_total_m'] == pytest.approx(5.849e-7, rel=1e-3)
    rot = {row['omega_rpm']: row for row in rotation}
    assert rot[9740.0]['mode'] == 'locomotion' and rot[9740.0]['psi_total_rad'] > 0.0
    assert rot[10218.0] == {'omega_rpm': 10218.0, 'psi_total_rad': None, 'mode': 'hopping'}
    locomotion = [row['x_total_m'] for row in steps if row['mode'] == 'locomotion']
    assert locomotion == sorted(locomotion) and min(locomotion) > 0.0


def test_omega_replaces_the_grid(capsys):
    report = _json(capsys, '--omega', '8000', '--omega', '9400', '--omega', '10218',
                   '--omega', '12000')
    assert [(r['omega_rpm'], r['mode']) for r in report['step_table']] == [
        (8000.0, 'static'), (9400.0, 'closed_orbit'), (10218.0, 'locomotion'),
        (12000.0, 'tipping')]
    assert report['step_table'][0]['x_total_m'] == 0.0
    assert report['step_table'][3]['x_total_m'] is None
    assert [r['mode'] for r in report['rotation_table']] == [
        'static', 'locomotion', 'hopping', 'hopping']


def test_set_overrides_the_parameters(capsys):
    report = _json(capsys, '--set', 'mu=0.3', '--omega', '9000')
    mu = 0.3
    # Eq. 15 with mu = 0.3
    k = 2 * mu / math.sqrt(3)
    w = math.sqrt(k * 9.81 * 0.12063 / (2 * 0.00021 * 0.00177 * math.sqrt(1 + k * k)))
    assert report['omega_sl_trans_rpm'] == pytest.approx(w * 60 / (2 * math.pi), rel=1e-9)
    assert report['step_table'][0]['mode'] == 'locomotion'


def test_not_covered_rows(capsys):
    report = _json(capsys, '--set', 'mu=0.1', '--omega', '9000')
    assert report['step_table'][0] == {'omega_rpm': 9000.0, 'x_total_m': None,
                                       'mode': 'not_covered'}


def test_text_output(capsys):
    assert main(['analyze', '--omega', '9400', '--omega', '10218']) == 0
    out = capsys.readouterr().out
    assert '8519.4' in out and '9685.6' in out and '10751.5' in out and '9837.3' in out
    assert 'x_total [µm]' in out and 'psi_total [mrad]' in out and '[rpm]' in out
    lines = out.splitlines()
    header = next(i for i, line in enumerate(lines) if 'x_total [µm]' in line)
    rows = lines[header + 1:header + 3]
    assert rows[0].split()[:3] == ['9400.0', 'closed_orbit', '0.0000']
    assert rows[1].split()[:3] == ['10218.0', 'locomotion', '0.5849']
    # aligned: the step column ends at the same place in every row
    end = lines[header].index('x_total [µm]') + len('x_total [µm]')
    assert all(row[end - 1] != ' ' and row[end] == ' ' for row in rows)


@pytest.mark.parametrize('bad', ['nan', 'inf', '-5', 'abc', '-inf', '1e400'])
def test_bad_omega(capsys, bad):
    assert main(['analyze', f'--omega={bad}']) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    err = captured.err.strip()
    assert '--omega' in err and len(err.splitlines()) == 1


def test_bad_omega_exit_status_in_a_child_process():
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.run([sys.executable, '-c', RUN_MAIN, 'analyze', '--omega', 'nan'],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stdout == ''
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and '--omega' in lines[0] and 'Traceback' not in proc.stderr
