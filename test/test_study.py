"""
``vibrobot study``: study files, quantities against ``vibrobot analyze``, Dask execution.

The 20-run study below is computed once with one local worker (the baseline
table); the same table must come out of two workers stopped by a Ctrl-C and
continued by two ``--resume`` runs (the first stopped by ``--max-runs``),
and out of a Dask scheduler and worker started as separate processes on
127.0.0.1.
"""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from vibrobot_ros.cli import main
from vibrobot_ros.study import execute_run, load_study, parse_study, StudyError, write_report
from vibrobot_ros.study.runner import read_table

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN_MAIN = 'import sys; from vibrobot_ros.cli import main; sys.exit(main(sys.argv[1:]))'

# 4 x 5 = 20 runs; at a = 0.3 with a high h_o the platform tips at 10,218 rpm (failed
# rows with the reason).
STUDY = """
name: small_grid
parameters:
  a: [0.1, 0.1666666666666667, 0.25, 0.3]
  h_o: [0.0, 0.003, 0.006, 0.009, 0.012]
quantities:
  - omega_tip
  - {name: step_range, margin: 0.03}
  - {name: x_total, rpm: 10218}
  - {name: sim_step, pattern: translation_x, rpm: 10218, cycles: 12, skip: 2}
plots: [omega_tip_trans_rpm, trans_step_max_m]
constraints:
  - {column: omega_tip_trans_rpm, min: 10534, label: no tipping at 10218 rpm}
statements:
  - text: omega_tip falls as h_o grows
    source: Sec. 6
    check: {kind: monotonic, column: omega_tip_trans_rpm, parameter: h_o, direction: decreasing}
  - text: omega_tip grows with h_o (false, to see a statement fail)
    source: test
    check: {kind: monotonic, column: omega_tip_trans_rpm, parameter: h_o, direction: increasing}
  - text: the simulated step is Eq. 38's
    source: Sec. 7
    check: {kind: close, column: sim_translation_x_10218rpm_step_m, other: x_total_10218rpm_m,
            rtol: 0.001}
"""


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    return env


def _study_cmd(*args):
    return [sys.executable, '-c', RUN_MAIN, 'study', *args]


def _data_lines(path):
    if not os.path.exists(path):
        return 0
    with open(path, encoding='utf-8') as f:
        return max(0, sum(1 for line in f if line.endswith('\n')) - 1)


def _read(path):
    with open(path, encoding='utf-8') as f:
        return f.read()


@pytest.fixture(scope='module')
def study_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('study') / 'small.yaml'
    path.write_text(STUDY)
    return str(path)


@pytest.fixture(scope='module')
def baseline(study_file, tmp_path_factory):
    """Run the 20-run study with one local worker (table and report)."""
    out = str(tmp_path_factory.mktemp('one') / 'out')
    proc = subprocess.run(_study_cmd(study_file, '-o', out, '--workers', '1'), cwd=ROOT,
                          env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert 'runs/s' in proc.stderr and 'left' in proc.stderr      # the progress bar
    return out, proc


def test_baseline_rows_and_failures(baseline, study_file):
    out, proc = baseline
    spec = load_study(study_file)
    rows = read_table(os.path.join(out, 'results.csv'), spec)
    assert sorted(rows) == [spec.run_id(i) for i in range(20)]
    with open(os.path.join(out, 'results.csv'), encoding='utf-8') as f:
        ids = [line.split(',', 1)[0] for line in f.readlines()[1:]]
    assert ids == sorted(ids)                                    # sorted by run id
    header = _read(os.path.join(out, 'results.csv')).splitlines()[0].split(',')
    col = {name: i for i, name in enumerate(header)}
    tipped = [r for r in rows.values() if 'tipped' in r[col['reason']]]
    assert tipped, 'a = 0.3 with h_o = 0.012 tips at 10218 rpm'
    for r in tipped:
        # the analytic columns are still there, and they agree: it tips below 10218 rpm
        assert float(r[col['omega_tip_trans_rpm']]) < 10218.0
        assert r[col['feasible']] == '0'
    ok = [r for r in rows.values() if r[col['status']] == 'ok']
    for r in ok:
        assert float(r[col['omega_tip_trans_rpm']]) > 10218.0
        sim, ana = (float(r[col[c]]) for c in ('sim_translation_x_10218rpm_step_m',
                                               'x_total_10218rpm_m'))
        assert sim == pytest.approx(ana, rel=1e-3)   # the core reproduces Eq. 38
    assert 'report:' in proc.stdout
    assert '[holds] omega_tip falls as h_o grows' in proc.stdout
    assert '[DOES NOT HOLD] omega_tip grows with h_o' in proc.stdout


def test_two_workers_interrupted_and_resumed_give_the_same_table(
        baseline, study_file, tmp_path):
    out = str(tmp_path / 'two')
    table = os.path.join(out, 'results.csv')
    proc = subprocess.Popen(_study_cmd(study_file, '-o', out, '--workers', '2', '--no-report'),
                            cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while _data_lines(table) < 1 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)                  # Ctrl-C mid-study
    _stdout, stderr = proc.communicate(timeout=120)
    kept = _data_lines(table)
    if proc.returncode == 0:
        pytest.fail('the study finished before it could be interrupted')
    assert proc.returncode == 130, stderr
    assert '--resume' in stderr
    assert 1 <= kept < 20
    # a cut-off line (as after a SIGKILL while writing) is dropped on resume
    with open(table, 'a', encoding='utf-8') as f:
        f.write('r0019,ok,1,0.3,0.0')
    step = subprocess.run(_study_cmd(study_file, '-o', out, '--workers', '1', '--resume',
                                     '--max-runs', '3', '--no-report'),
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert step.returncode == 1, step.stderr       # not complete: --max-runs
    assert _data_lines(table) == kept + 3
    rest = subprocess.run(_study_cmd(study_file, '-o', out, '--workers', '1', '--resume',
                                     '--no-report'),
                          cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert rest.returncode == 0, rest.stderr
    assert _read(table) == _read(os.path.join(baseline[0], 'results.csv'))


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_external_scheduler_and_worker_give_the_same_table(baseline, study_file, tmp_path):
    port = _free_port()
    address = f'tcp://127.0.0.1:{port}'
    bindir = os.path.dirname(sys.executable)
    dask = os.path.join(bindir, 'dask')
    procs = []
    try:
        procs.append(subprocess.Popen(
            [dask, 'scheduler', '--host', '127.0.0.1', '--port', str(port), '--no-dashboard'],
            cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen(
            [dask, 'worker', address, '--nworkers', '1', '--nthreads', '1', '--host',
             '127.0.0.1', '--no-dashboard', '--no-nanny'],
            cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from dask.distributed import Client
        client = Client(address, timeout='60s')
        try:
            client.wait_for_workers(1, timeout=120)
            listening = [w for w in client.scheduler_info()['workers']]
            assert all(w.startswith('tcp://127.0.0.1:') for w in listening), listening
        finally:
            client.close()
        out = str(tmp_path / 'cluster')
        proc = subprocess.run(_study_cmd(study_file, '-o', out, '--scheduler', address,
                                         '--no-report'),
                              cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert address in proc.stderr
        assert _read(os.path.join(out, 'results.csv')) == \
            _read(os.path.join(baseline[0], 'results.csv'))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_report_and_statements(baseline, study_file):
    out, _proc = baseline
    with open(os.path.join(out, 'statements.json'), encoding='utf-8') as f:
        statements = json.load(f)
    verdicts = [s['holds'] for s in statements]
    assert verdicts == [True, False, True]
    report = _read(os.path.join(out, 'report.md'))
    assert 'small_grid' in report and '| 3 | the simulated step' in report
    assert 'the platform tipped' in report          # failed runs listed
    for line in report.splitlines():
        if line.startswith('!['):
            name = line.split('](', 1)[1].rstrip(')')
            assert os.path.getsize(os.path.join(out, name)) > 1000
    assert sorted(os.listdir(os.path.join(out, 'plots'))) == [
        'feasible.png', 'map_omega_tip_trans_rpm.png', 'map_trans_step_max_m.png']


@pytest.mark.parametrize('a, h_o, mu', [(0.25, 0.008, 0.5), (0.1, 0.002, 0.35)])
def test_analytic_quantities_match_vibrobot_analyze_and_inverse(capsys, a, h_o, mu):
    spec = parse_study({'name': 'match', 'parameters': {'a': [a], 'h_o': [h_o], 'mu': [mu]},
                        'quantities': ['omega_sl', 'omega_c', 'omega_tip', 'omega_hop',
                                       {'name': 'step_range', 'margin': 0.03},
                                       {'name': 'x_total', 'rpm': 10218},
                                       {'name': 'psi_total', 'rpm': 9740}]})
    row = execute_run(spec, 0)
    assert row['status'] == 'ok', row['reason']
    values = row['values']
    sets = ['--set', f'a={a!r}', '--set', f'h_o={h_o!r}', '--set', f'mu={mu!r}']
    assert main(['analyze', '--json', '--omega', '10218', '--omega', '9740', *sets]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ('omega_sl_trans_rpm', 'omega_sl_rot_rpm', 'omega_c_trans_rpm',
                'omega_c_rot_rpm', 'omega_tip_trans_rpm', 'omega_hop_rot_rpm'):
        assert values[key] == report[key], key                  # exactly the same numbers
    x = {r['omega_rpm']: r['x_total_m'] for r in report['step_table']}
    psi = {r['omega_rpm']: r['psi_total_rad'] for r in report['rotation_table']}
    for ours, theirs in ((values['x_total_10218rpm_m'], x[10218.0]),
                         (values['psi_total_9740rpm_rad'], psi[9740.0])):
        assert (math.isnan(ours) and theirs is None) or ours == theirs
    assert main(['inverse', '--json', '--step', '1e-9', '--margin', '0.03', *sets]) in (0, 2)
    inv = json.loads(capsys.readouterr().out)
    assert values['trans_step_max_m'] == inv['range_m'][1]
    assert values['trans_omega_max_rpm'] == inv['omega_range_rpm'][1]


MC = {
    'name': 'mc', 'samples': 50, 'seed': 3,
    'parameters': {'mu': {'distribution': 'uniform', 'relative': 0.15},
                   'm': {'distribution': 'normal', 'mean': 0.00021, 'std': 0.00001},
                   'h_o': {'distribution': 'choice', 'values': [0.002, 0.004]}},
    'quantities': ['omega_tip'],
}


def test_monte_carlo_samples_are_seeded_per_run():
    a, b = parse_study(dict(MC)), parse_study(dict(MC))
    assert a.mode == 'monte_carlo' and a.run_count == 50
    forward = [a.run_values(i) for i in range(50)]
    backward = [b.run_values(i) for i in reversed(range(50))][::-1]
    assert forward == backward                       # a run's values depend on its id only
    mus = [v['mu'] for v in forward]
    assert min(mus) >= 0.5 * 0.85 and max(mus) <= 0.5 * 1.15
    assert max(mus) - min(mus) > 0.1                  # actually spread
    assert {v['h_o'] for v in forward} == {0.002, 0.004}
    other = parse_study(dict(MC, seed=4))
    assert other.run_values(0) != a.run_values(0)


def test_monte_carlo_samples_out_of_range_are_failed_rows():
    spec = parse_study({'name': 'mc', 'samples': 40, 'seed': 1, 'parameters': {
        'h_o': {'distribution': 'normal', 'mean': 0.001, 'std': 0.002}},
        'quantities': ['omega_tip']})
    rows = [execute_run(spec, i) for i in range(40)]
    bad = [r for r in rows if r['params']['h_o'] < 0.0]
    assert bad and len(bad) < 40
    for r in bad:
        assert r['status'] == 'failed' and r['feasible'] is None
        assert r['reason'].startswith('bad parameter combination:') and "'h_o'" in r['reason']
        assert math.isnan(r['values']['omega_tip_trans_rpm'])
    for r in rows:
        if r['params']['h_o'] >= 0.0:
            assert r['status'] == 'ok' and r['values']['omega_tip_trans_rpm'] > 10000.0


def test_closed_loop_quantity_hook():
    import importlib.util
    data = {'name': 'cl', 'quantities': [{'name': 'path_error_closed_loop',
                                          'path': 'config/short_path.yaml'}]}
    if importlib.util.find_spec('vibrobot_ros.planning.closed_loop') is None or \
            importlib.util.find_spec('vibrobot_ros.sensing') is None:
        with pytest.raises(StudyError, match='not available.*closed-loop controller'):
            parse_study(data, base_dir=ROOT)
    else:   # with the controller of issue 12 the quantity parses
        assert parse_study(data, base_dir=ROOT).columns()[0] == 'cl_end_error_m'


BAD = [
    ('name: x\nparameters: {a: [0.1\n', 'malformed YAML'),
    ('- just\n- a list\n', 'must be a mapping'),
    ('name: x\nquantities: [omega_tip]\nsweep: 3\n', "unknown key.*'sweep'"),
    ('name: x\nparameters: {mu_Z: [0.1]}\nquantities: [omega_tip]\n',
     "parameters.mu_Z: .*unknown parameter.*'mu_Z'"),
    ('name: x\nparameters: {a: [0.5]}\nquantities: [omega_tip]\n', "'a' = 0.5 is out of range"),
    ('name: x\nparameters: {mu: {distribution: gamma, low: 1}}\nsamples: 3\n'
     'quantities: [omega_tip]\n', "distribution: 'gamma'"),
    ('name: x\nparameters: {mu: {distribution: uniform, low: 0.6, high: 0.4}}\nsamples: 3\n'
     'quantities: [omega_tip]\n', 'low <= high'),
    ('name: x\nparameters: {mu: {distribution: normal, mean: 0.5}}\nsamples: 3\n'
     'quantities: [omega_tip]\n', 'needs mean and std'),
    ('name: x\nparameters: {mu: {distribution: uniform, low: 0.4, high: 0.6}}\n'
     'quantities: [omega_tip]\n', 'needs samples'),
    ('name: x\nparameters: {mu: {distribution: uniform, low: 0.4, high: 0.6}, a: [0.1]}\n'
     'samples: 3\nquantities: [omega_tip]\n', 'mix grids and distributions'),
    ('name: x\nparameters: {a: {start: 0, stop: 0.3}}\nquantities: [omega_tip]\n',
     'missing num'),
    ('name: x\nquantities: [omega_tipp]\n', "unknown quantity 'omega_tipp'"),
    ('name: x\nquantities: [{name: step_range, margins: 0.1}]\n', "unknown option.*'margins'"),
    ('name: x\nquantities: [{name: sim_step, rpm: -5}]\n', 'must be a finite speed > 0'),
    ('name: x\nquantities: [omega_tip]\nconstraints: [{column: omega_c_rpm, min: 1}]\n',
     "'omega_c_rpm' is not a column"),
    ('name: x\nquantities: [omega_tip]\nstatements: [{text: t, check: {kind: monotonic, '
     'column: omega_tip_trans_rpm, parameter: a, direction: up}}]\nparameters: {a: [0.1]}\n',
     'direction'),
    ('name: x y\nquantities: [omega_tip]\n', 'name:'),
    ('name: x\nquantities: [omega_tip]\nplots: [omega_c_trans_rpm]\n',
     "plots: 'omega_c_trans_rpm' is not a column"),
    ('name: x\nset: {mu: -1}\nquantities: [omega_tip]\n', "'mu' = -1.0 is out of range"),
]


@pytest.mark.parametrize('text, message', BAD)
def test_malformed_study_files_are_rejected(tmp_path, text, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(StudyError, match=message):
        load_study(str(path))


def test_cli_bad_study_file_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text(BAD[3][0])
    out = tmp_path / 'never'
    assert main(['study', str(path), '-o', str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'mu_Z' in err[0] and 'Traceback' not in err[0]
    assert not out.exists()                           # nothing is created for a bad file
    assert main(['study', str(path), '--resume']) == 2   # --resume needs -o
    assert '--resume needs -o' in capsys.readouterr().err


def test_resume_refuses_another_study(baseline, tmp_path, capsys):
    other = tmp_path / 'other.yaml'
    other.write_text(STUDY.replace('cycles: 12', 'cycles: 13'))
    assert main(['study', str(other), '-o', baseline[0], '--resume']) == 2
    assert 'changed since' in capsys.readouterr().err
    assert main(['study', str(other), '-o', baseline[0]]) == 2   # not empty, no --resume
    assert 'not empty' in capsys.readouterr().err


def test_write_report_on_a_partial_table(study_file, tmp_path):
    spec = load_study(study_file)
    from vibrobot_ros.study.runner import _csv_line, format_row, table_header
    out = tmp_path / 'partial'
    out.mkdir()
    with open(out / 'results.csv', 'w', encoding='utf-8') as f:
        f.write(_csv_line(table_header(spec)))
        for i in (2, 3, 7):
            f.write(_csv_line(format_row(spec, execute_run(spec, i))))
    path, statements = write_report(spec, str(out))
    text = _read(path)
    assert 'rows in `results.csv`: 3 of 20' in text and 'incomplete' in text
    assert len(statements) == 3
