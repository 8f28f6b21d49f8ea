"""
What every subcommand shares (issue 17).

``--version``, exit statuses in ``--help``, a help text without
reStructuredText markup, one spelling of micrometres, the record command's
default folder name as the README gives it, and a Ctrl-C during the imports
that ends with one line instead of a traceback.
"""

import datetime
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from vibrobot_ros.cli import EXIT_CODES, SUBCOMMANDS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VIBROBOT = os.path.join(os.path.dirname(sys.executable), 'vibrobot')


def _vibrobot(*args, **kwargs):
    return subprocess.run([VIBROBOT, *args], capture_output=True, text=True, timeout=300,
                          cwd=kwargs.pop('cwd', ROOT), **kwargs)


def _version():
    with open(os.path.join(ROOT, 'package.xml'), encoding='utf-8') as f:
        return re.search(r'<version>([^<]+)</version>', f.read()).group(1)


def test_version():
    res = _vibrobot('--version')
    assert res.returncode == 0
    assert res.stdout.strip() == f'vibrobot {_version()}'


@pytest.mark.parametrize('command', sorted(SUBCOMMANDS))
def test_help_lists_the_exit_statuses(command):
    res = _vibrobot(command, '--help')
    assert res.returncode == 0
    text = res.stdout
    assert 'exit status:' in text
    tail = text[text.index('exit status:'):]
    for code, _ in EXIT_CODES[command]:
        assert re.search(rf'^\s+{code}\s+\S', tail, re.M), (code, tail)
    assert '``' not in text and ':mod:' not in text and ':data:' not in text


def test_demo_help_is_whole_sentences():
    text = _vibrobot('demo', '--help').stdout
    description = text.split('options:')[0]
    assert not description.rstrip().endswith(':')
    for name in ('recording/', 'plots/', 'summary.json', 'params.yaml', 'logs/'):
        assert name in description
    assert 'Ctrl-C' in description


def test_record_default_folder_is_the_readmes():
    from vibrobot_ros.cli.record import default_output
    name = os.path.basename(default_output(datetime.datetime(2026, 12, 19, 22, 31, 5)))
    assert name == 'vibrobot_20261219-223105'
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        readme = f.read()
    assert 'vibrobot_<date>-<time>/' in readme


@pytest.mark.parametrize('args', [
    ('analyze', '--omega', '10218'),
    ('simulate', '--motor', 'D=-10218', '--motor', 'F=10218', '--duration', '0.05'),
    ('inverse', '--step', '5e-7'),
    ('inverse', '--step', '5e-6'),
])
def test_one_spelling_of_micrometres(args):
    res = _vibrobot(*args)
    assert res.returncode in (0, 2)
    text = res.stdout + res.stderr
    assert 'µm' in text
    assert not re.search(r'\d um\b|\[um\]', text), text


def test_ctrl_c_while_importing_is_one_line(tmp_path):
    # the console script imports the board and the physics core (~1 s) before any work
    proc = subprocess.Popen([VIBROBOT, 'reproduce', '-o', str(tmp_path / 'r')],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.6)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'r').exists()
