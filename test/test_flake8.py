"""flake8 with ament's settings (setup.cfg [flake8]) over the package, tests and tools."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGETS = ['vibrobot_ros', 'test', 'benchmarks', 'setup.py']


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    version = subprocess.run([sys.executable, '-m', 'flake8', '--version'], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
    plugins = version.replace('_', '-')  # flake8 lists flake8_import_order
    for plugin in ('flake8-quotes', 'flake8-import-order'):
        assert plugin in plugins, f'flake8 plugin {plugin} is not installed:\n{version}'
    targets = [t for t in TARGETS if os.path.exists(os.path.join(ROOT, t))]
    result = subprocess.run(
        [sys.executable, '-m', 'flake8', '--config', os.path.join(ROOT, 'setup.cfg'),
         *targets], cwd=ROOT, capture_output=True, text=True)
    report = (result.stdout + result.stderr).strip()
    assert result.returncode == 0, f'flake8 found problems:\n{report}'
