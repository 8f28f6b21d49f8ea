"""
Design studies (no ROS): parameter sweeps and Monte Carlo over the platform's parameters.

``spec``: study files (what varies, what is computed, constraints,
statements); ``quantities``: the analytic (``vibrobot_ros.analysis``) and
simulated (physics core, planning core, motor board) quantities;
``runner``: one Dask task per run, rows streamed to ``results.csv``,
``--resume``; ``report``: statements judged on the table, plots and
``report.md``.  ``vibrobot study`` (``cli/study.py``) is the command.
"""

from .quantities import QUANTITIES, QuantityUnavailable, RunFailure
from .report import evaluate_statements, load_results, write_report
from .runner import execute_run, run_study
from .spec import build_params, load_study, parse_study, StudyError, StudySpec

__all__ = [
    'QUANTITIES', 'QuantityUnavailable', 'RunFailure', 'StudyError', 'StudySpec',
    'build_params', 'evaluate_statements', 'execute_run', 'load_results', 'load_study',
    'parse_study', 'run_study', 'write_report',
]
