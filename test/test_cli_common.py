"""
What every subcommand shares (issue 17).

``--version``, exit statuses in ``--help``, a help text without
reStructuredText markup, one spelling of micrometres, the record command's
default folder name as the README gives it, and a Ctrl-C during the imports
that ends with one line instead of a traceback.
"""

import argparse
import datetime
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from vibrobot_ros.cli import build_parser, EXIT_CODES, main, SUBCOMMANDS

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


def _help(capsys, *args):
    # in this process: main() as the console script calls it (a subprocess per subcommand
    # would only measure Python's start-up again; test_version runs the script itself)
    with pytest.raises(SystemExit) as exc:
        main([*args, '--help'])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_top_level_help_lists_every_subcommand():
    res = _vibrobot('--help')
    assert res.returncode == 0
    for name, (_, help_line) in SUBCOMMANDS.items():
        assert re.search(rf'^\s+{re.escape(name)}\b', res.stdout, re.M), name
    assert 'Traceback' not in res.stderr


def test_the_help_lines_are_the_modules_own():
    # vibrobot --help shows SUBCOMMANDS' lines without importing the modules; each module
    # gives its own parser a help line, and the two must not drift apart
    full = build_parser(commands=set(SUBCOMMANDS))
    sub = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    own = {action.dest: action.help for action in sub._choices_actions}
    assert own == {name: help_line for name, (_, help_line) in SUBCOMMANDS.items()}


@pytest.mark.parametrize('command', sorted(SUBCOMMANDS))
def test_help_lists_the_exit_statuses(command, capsys):
    text = _help(capsys, command)
    assert 'exit status:' in text
    tail = text[text.index('exit status:'):]
    for code, _ in EXIT_CODES[command]:
        assert re.search(rf'^\s+{code}\s+\S', tail, re.M), (code, tail)
    assert '``' not in text and ':mod:' not in text and ':data:' not in text
    assert '--config' in text and '--set' in text


def test_demo_help_is_whole_sentences(capsys):
    text = _help(capsys, 'demo')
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
def test_one_spelling_of_micrometres(args, capsys):
    assert main(list(args)) in (0, 2)
    out = capsys.readouterr()
    text = out.out + out.err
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
