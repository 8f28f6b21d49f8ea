"""
Reproduction of the paper's simulation figures and numbers (``vibrobot reproduce``).

Everything is computed from the physics core (``physics``, ``analysis``; no
ROS) and drawn with matplotlib's headless Agg backend:

* :mod:`.one_dof`: the exact 1-DOF stick-slip model of Sec. 2 (Fig. 2);
* :mod:`.runs`: sampled 3-DOF runs with exact accelerations and leg forces;
* :mod:`.data`: the data of every figure (:class:`~.data.Reproduction`);
* :mod:`.figures`: one plotting function per figure (:data:`~.figures.FIGURES`);
* :mod:`.comparison`: every number the paper states next to ours.

:func:`reproduce` writes the figures and ``comparison.md`` / ``comparison.json``.
"""

import os
import time

__all__ = ['FIGURE_IDS', 'parse_only', 'reproduce']

FIGURE_IDS = ('2', '7', '12', '13', '14', '15', '16', '17', '18', '19')


def parse_only(text):
    """Parse ``--only 12,14`` (or fig12, Fig. 12) into figure ids; ValueError if unknown."""
    if text is None:
        return list(FIGURE_IDS)
    out = []
    for item in text.split(','):
        key = item.strip().lower().replace('fig.', '').replace('fig', '').strip().lstrip('0')
        if key == 'table':
            out.append('table')
            continue
        if key not in FIGURE_IDS:
            raise ValueError(f'--only: unknown figure {item.strip()!r}; figures are '
                             f'{", ".join(FIGURE_IDS)} (and "table")')
        if key not in out:
            out.append(key)
    return out


def reproduce(params, outdir, only=None, log=print, path_file=None):
    """
    Write the selected figures and the comparison table into ``outdir``.

    ``only``: figure ids (default all, plus the table; 'table' selects the
    table).  Returns (files written, comparison rows or None).  A figure
    that cannot be made (Figs. 18-19 without ``vibrobot_ros.planning``) is
    reported through ``log`` and skipped.
    """
    from .comparison import build_rows, format_markdown, write_tables
    from .data import Reproduction
    from .figures import FIGURES
    os.makedirs(outdir, exist_ok=True)
    selected = list(FIGURE_IDS) + ['table'] if only is None else list(only)
    repro = Reproduction(params, path_file=path_file)
    files, rows = [], None
    for key in selected:
        if key == 'table':
            continue
        t0 = time.perf_counter()
        try:
            written = FIGURES[key](repro, outdir)
        except RuntimeError as exc:
            log(f'Fig. {key}: skipped: {exc}')
            continue
        for path in written:
            log(f'wrote {path}  ({time.perf_counter() - t0:.1f} s)')
        files.extend(written)
    if 'table' in selected:
        rows = build_rows(repro)
        written = write_tables(rows, outdir)
        log('')
        log(format_markdown(rows))
        for path in written:
            log(f'wrote {path}')
        files.extend(written)
    return files, rows
