"""``vibrobot simulate``: the JSON contract, modes against the analysis, files, bad input."""

import csv
import json
import math
import resource
import subprocess
import sys

import pytest

from vibrobot_ros.analysis import omega_tip, x_total
from vibrobot_ros.cli import main
from vibrobot_ros.params import load_params

RPM = 2 * math.pi / 60
JSON_KEYS = {'x_m', 'y_m', 'psi_rad', 'cycles', 'step_m', 'step_rad', 'direction_deg', 'mode',
             'events', 'tipped', 'final_state', 'wall_time_s', 'real_time_factor'}


def _simulate_json(capsys, *args):
    assert main(['simulate', '--json', *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_locomotion_json_matches_analysis(capsys):
    report = _simulate_json(capsys, '--motor', 'D=-10218', '--motor', 'F=10218',
                            '--duration', '0.2')
    assert JSON_KEYS <= set(report)
    platform = load_params().platform
    expected = x_total(platform, 10218 * RPM)
    assert report['mode'] == 'locomotion'
    assert report['step_m'] == pytest.approx(expected, rel=1e-3)
    assert report['direction_deg'] == pytest.approx(0.0, abs=0.01)
    assert report['cycles'] == int(0.2 * 10218 / 60)
    assert report['x_m'] > 0.9 * report['cycles'] * expected
    assert report['events']['slip'] >= report['cycles']
    assert report['tipped'] is False
    assert report['real_time_factor'] > 0


def test_closed_orbit_and_static_modes(capsys):
    report = _simulate_json(capsys, '--motor', 'D=-9400', '--motor', 'F=9400',
                            '--duration', '0.1')
    assert report['mode'] == 'closed_orbit'
    assert abs(report['step_m']) < 1e-10   # issue bound 1e-3 um; integration error ~4e-12
    assert report['events']['slip'] > 0
    report = _simulate_json(capsys, '--motor', 'D=-8000', '--motor', 'F=8000',
                            '--duration', '0.05')
    assert report['mode'] == 'static'
    assert report['x_m'] == 0.0 and report['events'] == {}


def test_tipping_reported(capsys):
    w_tip = omega_tip(load_params().platform) / RPM
    report = _simulate_json(capsys, '--motor', f'D={-1.03 * w_tip}', '--motor',
                            f'F={1.03 * w_tip}', '--duration', '0.05')
    assert report['tipped'] is True
    assert report['mode'] == 'tipping'
    assert report['final_state'] == 'tipped'
    assert report['events'].get('tip') == 1


def test_direction_120_and_set_override(capsys):
    report = _simulate_json(capsys, '--motor', 'D=10218', '--motor', 'E=-10218',
                            '--duration', '0.15')
    assert report['direction_deg'] == pytest.approx(120.0, abs=0.5)
    # a lower friction coefficient passed with --set moves the platform further
    low_mu = _simulate_json(capsys, '--motor', 'D=10218', '--motor', 'E=-10218',
                            '--duration', '0.15', '--set', 'mu=0.45')
    assert low_mu['step_m'] > report['step_m']


def test_voltage_input_and_files(tmp_path, capsys):
    csv_path = tmp_path / 'run.csv'
    png_path = tmp_path / 'run.png'
    report = _simulate_json(capsys, '--voltage', 'D=1.4', '--voltage', 'F=-1.4',
                            '--duration', '0.25', '--csv', str(csv_path),
                            '--plot', str(png_path))
    assert report['events']['motor_start'] == 2
    assert report['x_m'] < 0          # D = +V, F = -V drives along -x
    assert report['mode'] == 'locomotion'
    with open(csv_path, newline='') as stream:
        rows = list(csv.reader(stream))
    assert rows[0][:4] == ['t_s', 'x_m', 'y_m', 'psi_rad']
    assert len(rows[0]) == 13
    assert float(rows[-1][0]) == pytest.approx(0.25)
    assert float(rows[-1][1]) == pytest.approx(report['x_m'], rel=1e-9)
    assert png_path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_phase_argument_breaks_symmetry(capsys):
    report = _simulate_json(capsys, '--motor', 'D=-10218', '--motor', 'F=10218',
                            '--phase', 'D=5', '--duration', '0.1')
    assert report['y_m'] != 0.0 and report['psi_rad'] != 0.0
    assert report['mode'] == 'locomotion'


@pytest.mark.parametrize('args, needle', [
    (['--motor', 'X=5', '--duration', '1'], "unknown motor 'X'"),
    (['--motor', 'D=nan', '--duration', '1'], 'finite'),
    (['--motor', 'D=abc', '--duration', '1'], 'not a number'),
    (['--motor', 'D=100', '--motor', 'D=200', '--duration', '1'], 'twice'),
    (['--motor', 'D=100', '--duration', '-1'], '--duration'),
    (['--motor', 'D=100', '--duration', 'inf'], '--duration'),
    (['--motor', 'D=100', '--duration', '1', '--set', 'nope=1'], "unknown parameter 'nope'"),
    (['--motor', 'D=100', '--duration', '1', '--set', 'mu=-1'], "'mu'"),
    (['--voltage', 'D=1e6', '--duration', '1'], '--voltage'),
    (['--motor', 'D=100', '--duration', '1', '--config', '/nonexistent.yaml'], 'nonexistent'),
])
def test_bad_arguments_exit_2_with_one_line(args, needle, capsys):
    # in-process, main() as the console script calls it (test_malformed_config_is_one_line
    # _error below runs a child process)
    try:
        status = main(['simulate', *args])
    except SystemExit as exc:     # argparse's own errors
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert 'Traceback' not in err


def test_malformed_config_is_one_line_error(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('r: [1, 2\n')
    proc = subprocess.run([sys.executable, '-m', 'vibrobot_ros.cli', 'analyze', '--config',
                           str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'malformed YAML' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.parametrize('args, needle', [
    (['--motor', 'D=1e9', '--duration', '1'], 'rpm'),                 # issue 17: hung, 8 GiB
    (['--motor', 'D=-200000', '--motor', 'F=200000', '--duration', '3600'], 'revolutions'),
    (['--motor', 'D=-10218', '--motor', 'F=10218', '--duration', '1', '--sample-dt', '1e-9'],
     'samples'),
])
def test_unbounded_inputs_are_refused_at_once(args, needle):
    # Answered before any integration or allocation: judged by the CPU time the process
    # used (its start and imports, ~2 s here), not by the wall clock, which a loaded
    # machine stretches.  The hang burnt minutes of CPU and 8 GiB.
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, '-m', 'vibrobot_ros.cli', 'simulate', *args],
                          capture_output=True, text=True, timeout=300)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert needle in line and ('at most' in line or '<=' in line)
    assert cpu < 8.0, f'{cpu:.1f} s of CPU: the input was not refused before the work'


def test_speed_limit_is_the_motor_at_the_voltage_limit():
    from vibrobot_ros.cli.simulate import speed_limit, voltage_limit
    from vibrobot_ros.physics.motor import steady_state_speed
    params = load_params()
    limit = speed_limit(params)
    assert limit == pytest.approx(steady_state_speed(params.motor, voltage_limit(params)))
    assert limit > 10 * omega_tip(params.platform)      # tipping stays reachable


def test_a_long_run_is_sampled_within_the_sample_bound(monkeypatch, capsys):
    # 300 s at 9400 rpm would be 3 million samples at the default 64 per revolution
    # (~340 MB in the core): the run is sampled more coarsely instead, at most MAX_SAMPLES
    from vibrobot_ros.cli import simulate as cli_simulate
    asked = {}

    def fake(params, duration, **kwargs):
        asked.update(kwargs, duration=duration)
        raise SystemExit(0)   # what the core would be asked for is all this test needs
    monkeypatch.setattr(cli_simulate, 'simulate', fake)
    with pytest.raises(SystemExit):
        main(['simulate', '--motor', 'D=-9400', '--motor', 'F=9400', '--duration', '300'])
    samples = asked['duration'] / asked['sample_dt']
    assert cli_simulate.MAX_SAMPLES / 2 < samples <= cli_simulate.MAX_SAMPLES
    # an explicit --sample-dt that would give more samples is refused with the bound
    assert main(['simulate', '--motor', 'D=-9400', '--motor', 'F=9400', '--duration', '300',
                 '--sample-dt', '1e-5']) == 2
    assert f'at most {cli_simulate.MAX_SAMPLES}' in capsys.readouterr().err
