"""Docstring style as ament_pep257 checks it (its default 'ament' convention)."""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGETS = ['vibrobot_ros', 'test', 'benchmarks', 'setup.py']

# ament_pep257 (ament_lint, ament_pep257/main.py): every pydocstyle check except these,
# so D213 (summary on the second line of a multi-line docstring) is on; test files are
# checked too (--match '.*\.py', not pydocstyle's default that skips test_*.py).
AMENT_IGNORE = ['D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107',
                'D203', 'D212', 'D404']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    targets = [t for t in TARGETS if os.path.exists(os.path.join(ROOT, t))]
    result = subprocess.run(
        [sys.executable, '-m', 'pydocstyle', '--ignore=' + ','.join(AMENT_IGNORE),
         r'--match=.*\.py', r'--match-dir=[^\._].*', *targets],
        cwd=ROOT, capture_output=True, text=True)
    report = (result.stdout + result.stderr).strip()
    assert result.returncode == 0, f'pydocstyle found problems:\n{report}'
