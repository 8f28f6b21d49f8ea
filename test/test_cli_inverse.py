"""
``vibrobot inverse``: JSON, human output, infeasible exit 2, --help, errors.

In-process through main(), as the console script calls it; one test runs the script
itself as a subprocess (a subprocess per case would mostly measure Python's start-up).
"""

import collections
import json
import os
import subprocess

import pytest

from vibrobot_ros.analysis import (
    inverse_step, locomotion_range, psi_total, rad_s_to_rpm, rpm_to_rad_s, x_total,
)
from vibrobot_ros.cli import main
from vibrobot_ros.params import load_params

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VIBROBOT = os.path.join(ROOT, '.venv', 'bin', 'vibrobot')


Result = collections.namedtuple('Result', 'returncode stdout stderr')


@pytest.fixture
def run(capsys):
    def go(*args):
        try:
            status = main(['inverse', *args])
        except SystemExit as exc:     # argparse's --help and its own errors
            status = exc.code
        captured = capsys.readouterr()
        return Result(status, captured.out, captured.err)
    return go


@pytest.fixture(scope='module')
def params():
    return load_params()


def test_step_json(params, run):
    res = run('--step', '5e-7', '--json')
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out['feasible'] is True and out['kind'] == 'translation'
    assert 'range_rad' not in out
    rng = locomotion_range(params)
    assert out['range_m'] == [0.0, rng.step_max]
    assert out['omega_range_rpm'] == pytest.approx(
        [rad_s_to_rpm(rng.omega_min), rad_s_to_rpm(rng.omega_max)], rel=1e-15)
    sol = inverse_step(params, 5e-7)
    assert out['omega_rpm'] == pytest.approx(sol.omega_rpm, rel=1e-15)
    assert isinstance(out['iterations'], int) and out['iterations'] == sol.iterations
    # the forward model at the printed speed gives the requested step
    assert x_total(params.platform, rpm_to_rad_s(out['omega_rpm'])) == pytest.approx(
        5e-7, rel=1e-12)


def test_rotation_json_both_senses(params, run):
    ccw = json.loads(run('--rotation', '1e-4', '--json').stdout)
    cw_res = run('--rotation=-1e-4', '--json')
    assert cw_res.returncode == 0, cw_res.stderr
    cw = json.loads(cw_res.stdout)
    assert ccw['feasible'] and cw['feasible'] and 'range_m' not in ccw
    assert ccw['range_rad'] == [0.0, locomotion_range(params, 'rotation').step_max]
    assert ccw['motor_sense'] == 1 and cw['motor_sense'] == -1
    assert ccw['omega_rpm'] == cw['omega_rpm']
    assert psi_total(params.platform, rpm_to_rad_s(ccw['omega_rpm'])) == pytest.approx(
        1e-4, rel=1e-12)


def test_infeasible_exits_2_with_the_range(params, run):
    rng = locomotion_range(params)
    res = run('--step', '5e-6', '--json')  # the paper's Sec. 8 step
    assert res.returncode == 2
    out = json.loads(res.stdout)
    assert out['feasible'] is False and out['omega_rpm'] is None
    assert out['range_m'] == [0.0, rng.step_max]
    assert '1.04564' in out['message']
    text = run('--step', '5e-6')
    assert text.returncode == 2
    assert 'feasible: false' in text.stdout and '1.04564 µm' in text.stdout
    rot = run('--rotation', '2e-4', '--json')
    assert rot.returncode == 2 and json.loads(rot.stdout)['feasible'] is False
    assert json.loads(rot.stdout)['range_rad'][1] == locomotion_range(
        params, 'rotation').step_max


def test_human_output(params, run):
    res = run('--step', '0.5e-6')
    assert res.returncode == 0, res.stderr
    sol = inverse_step(params, 0.5e-6)
    assert f'{sol.omega_rpm:.4f} rpm' in res.stdout
    assert 'iterations' in res.stdout and 'achievable' in res.stdout


def test_config_and_set(params, run):
    res = run('--step', '5e-7', '--json', '--set', 'mu=0.4')
    out = json.loads(res.stdout)
    other = params.replace(mu=0.4)
    assert out['range_m'][1] == locomotion_range(other).step_max
    assert out['omega_rpm'] == pytest.approx(inverse_step(other, 5e-7).omega_rpm, rel=1e-15)
    margin = json.loads(run('--step', '5e-7', '--json', '--margin', '0.1').stdout)
    assert margin['range_m'][1] == locomotion_range(params, margin=0.1).step_max


def test_help(run):
    res = run('--help')
    assert res.returncode == 0
    for word in ('--step', '--rotation', '--json', '--config', '--set', '--margin'):
        assert word in res.stdout


@pytest.mark.parametrize('args,match', [
    (('--step', 'abc'), '--step'),
    (('--step', '-1e-7'), '--step'),
    (('--step', 'nan'), '--step'),
    (('--rotation', '0'), '--rotation'),
    (('--step', '1e-7', '--margin', '1.5'), '--margin'),
    (('--step', '1e-7', '--set', 'mu=-1'), 'mu'),
    ((), '--step'),
    (('--step', '1e-7', '--rotation', '1e-4'), 'not allowed'),
])
def test_bad_arguments(capsys, args, match):
    """One-line error naming the argument, status 2 (in-process: main() as the script runs it)."""
    try:
        status = main(['inverse', *args])
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    captured = capsys.readouterr()
    assert status == 2
    assert match in captured.err and 'Traceback' not in captured.err
    assert captured.out == ''


def test_bad_argument_subprocess():
    res = subprocess.run([VIBROBOT, 'inverse', '--step', '-1e-7'], capture_output=True,
                         text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 2 and '--step' in res.stderr and res.stdout == ''


def test_output_says_which_speed_margin(params, run):
    # issue 17: 3 % here (the board's), 4 % in the planner node: each output says which
    text = run('--step', '5e-7').stdout
    assert "speed margin 3 % below omega_tip (the board's speed_margin; the planner node " \
           'plans at 4 %' in text
    out = json.loads(run('--rotation', '1e-4', '--json').stdout)
    assert out['margin'] == 0.03
    assert json.loads(run('--step', '5e-7', '--margin', '0.04', '--json').stdout)[
        'margin'] == 0.04
    text = run('--step', '5e-7', '--margin', '0.04').stdout
    assert 'speed margin 4 % below omega_tip\n' in text
