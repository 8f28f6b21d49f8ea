"""
The study's results: statements judged on the table, plots, ``report.md``.

A study file's ``statements`` are claims (e.g. the paper's Sec. 6 design
rules) with a check that is computed from the table, never written down:

* ``monotonic``: ``column`` grows (``direction: increasing``: never falls by
  more than ``rtol`` of its largest value and rises from the first value to
  the last), falls (``decreasing``) or stays (``constant``, within ``rtol``)
  with ``parameter`` along every grid line of the other parameters;
* ``proportional``: ``column`` ~ ``parameter``^``exponent`` (log-log slope
  within ``tol`` of it) along every line;
* ``interior_optimum``: the largest ``column`` (or the smallest of a list of
  columns, ``combine: min``) along ``parameter`` lies strictly inside its
  range on every line (an "average value" is best);
* ``close``: ``column`` and ``other`` agree within ``rtol`` (relative, plus
  ``atol``, default ``rtol`` x 1e-3 of the largest value) on every run where
  both exist;
* ``agree``: the 0/1 columns ``column`` and ``other`` are equal on every run;
* ``fraction``: at least ``at_least`` (a count, or a fraction if < 1) of the
  runs have ``column`` within [``min``, ``max``].

Plots (matplotlib, Agg): a 1-D grid gives each column against the
parameter; a 2-D grid a map of each column with the feasible region shaded
and ``feasible.png`` with each constraint's boundary; a Monte Carlo a
histogram of each column.  Larger grids are plotted over their first two
parameters at the first value of the others (the table has all of them).
"""

import json
import math
import os

import numpy as np

from .spec import StudyError

__all__ = ['evaluate_statements', 'load_results', 'parse_statement', 'write_report']

CHECKS = {
    'monotonic': ('column', 'parameter', 'direction', 'rtol'),
    'proportional': ('column', 'parameter', 'exponent', 'tol'),
    'interior_optimum': ('column', 'parameter', 'combine'),
    'close': ('column', 'other', 'rtol', 'atol'),
    'agree': ('column', 'other'),
    'fraction': ('column', 'min', 'max', 'at_least'),
}
GRID_ONLY = ('monotonic', 'proportional', 'interior_optimum')


def parse_statement(where, data, columns, parameters, monte_carlo):
    """Validate one statement; return a dict text, source, check."""
    if not isinstance(data, dict):
        raise StudyError(f'{where}: expected {{text: ..., source: ..., check: {{kind: ...}}}}')
    extra = sorted(set(data) - {'text', 'source', 'check'})
    if extra:
        raise StudyError(f'{where}: unknown key(s) {", ".join(map(repr, extra))}; allowed: '
                         'text, source, check')
    if not isinstance(data.get('text'), str):
        raise StudyError(f'{where}.text: the statement in words is required')
    check = data.get('check')
    if not isinstance(check, dict) or check.get('kind') not in CHECKS:
        raise StudyError(f'{where}.check: expected a mapping with kind: one of '
                         f'{", ".join(CHECKS)}')
    kind = check['kind']
    extra = sorted(set(check) - {'kind'} - set(CHECKS[kind]))
    if extra:
        raise StudyError(f'{where}.check: unknown key(s) {", ".join(map(repr, extra))} for '
                         f'{kind}; allowed: {", ".join(CHECKS[kind])}')
    cols = check.get('column')
    cols = cols if isinstance(cols, list) else [cols]
    for c in cols + ([check['other']] if 'other' in check else []):
        if c not in columns:
            raise StudyError(f'{where}.check: {c!r} is not a column; columns: '
                             f'{", ".join(columns)}')
    if kind in GRID_ONLY:
        if monte_carlo:
            raise StudyError(f'{where}.check: {kind} needs a grid study')
        if check.get('parameter') not in parameters:
            raise StudyError(f'{where}.check.parameter: {check.get("parameter")!r} is not a '
                             f'varied parameter ({", ".join(parameters)})')
    if kind == 'monotonic' and check.get('direction') not in ('increasing', 'decreasing',
                                                              'constant'):
        raise StudyError(f'{where}.check.direction: use increasing, decreasing or constant')
    if kind == 'proportional' and not isinstance(check.get('exponent'), (int, float)):
        raise StudyError(f'{where}.check.exponent: a number is required')
    if kind == 'fraction' and not ('min' in check or 'max' in check):
        raise StudyError(f'{where}.check: fraction needs min and/or max')
    if kind == 'close' and 'other' not in check:
        raise StudyError(f'{where}.check: close needs other')
    if kind == 'agree' and 'other' not in check:
        raise StudyError(f'{where}.check: agree needs other')
    out = dict(check)
    out['column'] = cols if len(cols) > 1 else cols[0]
    return {'text': data['text'], 'source': str(data.get('source', '')), 'check': out}


# -- the table as arrays -----------------------------------------------------------------

class Results:
    """The sorted table as numpy arrays (NaN where a run gave no value)."""

    def __init__(self, spec, rows):
        from .runner import row_values
        self.spec = spec
        parsed = [row_values(spec, cells) for _, cells in sorted(rows.items())]
        self.rows = parsed
        self.n = len(parsed)
        self.status = [r['status'] for r in parsed]
        self.reason = [r['reason'] for r in parsed]
        self.run_id = [r['run_id'] for r in parsed]
        self.feasible = np.array([r['feasible'] is True for r in parsed], dtype=bool)
        self.data = {k: np.array([r[k] for r in parsed], dtype=float)
                     for k in spec.keys + spec.columns()}
        self.complete = self.n == spec.run_count

    def column(self, name):
        """Array of a parameter or quantity column."""
        return self.data[name]

    def grid(self, name):
        """Return the column as an array of the grid's shape (NaN where a run is missing)."""
        from .spec import grid_shape
        shape = grid_shape(self.spec)
        out = np.full(shape, np.nan)
        index = {rid: i for i, rid in enumerate(self.run_id)}
        for i in range(self.spec.run_count):
            k = index.get(self.spec.run_id(i))
            if k is not None:
                out[np.unravel_index(i, shape)] = self.data[name][k]
        return out

    def grid_feasible(self):
        """Feasible mask on the grid (False where missing or infeasible)."""
        from .spec import grid_shape
        shape = grid_shape(self.spec)
        out = np.zeros(shape, dtype=bool)
        index = {rid: i for i, rid in enumerate(self.run_id)}
        for i in range(self.spec.run_count):
            k = index.get(self.spec.run_id(i))
            if k is not None:
                out[np.unravel_index(i, shape)] = self.feasible[k]
        return out


def load_results(spec, outdir):
    """Read ``outdir``/results.csv into :class:`Results`."""
    from .runner import read_table, TABLE
    return Results(spec, read_table(os.path.join(outdir, TABLE), spec))


# -- statements --------------------------------------------------------------------------

def _lines(results, column, parameter, where=False):
    """
    Yield (values of parameter, values of column) along every grid line of ``parameter``.

    With ``where``, also the line's place: text 'k = v, ...' of the other parameters.
    """
    spec = results.spec
    axis = spec.keys.index(parameter)
    xs = np.array(spec.parameters[axis].values)
    grid = column if isinstance(column, np.ndarray) else results.grid(column)
    moved = np.moveaxis(grid, axis, -1)
    others = [p for i, p in enumerate(spec.parameters) if i != axis]
    for idx in np.ndindex(*moved.shape[:-1]):
        line = moved[idx]
        if where:
            place = ', '.join(f'{p.key} = {p.values[i]:.4g}' for p, i in zip(others, idx))
            yield xs, line, place
        else:
            yield xs, line


def _column_grid(results, column, combine=None):
    if isinstance(column, list):
        stack = np.stack([results.grid(c) for c in column])
        return np.min(stack, axis=0) if (combine or 'min') == 'min' else np.max(stack, axis=0)
    return results.grid(column)


def _unit(column):
    """(scale, unit) to show a column: m -> µm, rad -> mrad, else as stored."""
    if column.endswith('_m'):
        return 1e6, 'µm'
    if column.endswith('_rad'):
        return 1e3, 'mrad'
    for suffix, unit in (('_rpm', 'rpm'), ('_mm_s', 'mm/s'), ('_mrad_s', 'mrad/s')):
        if column.endswith(suffix):
            return 1.0, unit
    return 1.0, ''


def _show(column, value):
    scale, unit = _unit(column)
    return f'{value * scale:.5g} {unit}'.strip()


def _check_monotonic(results, c):
    column, parameter, direction = c['column'], c['parameter'], c['direction']
    rtol = float(c.get('rtol', 1e-9))
    good = total = 0
    examples, failures = [], []
    for xs, ys, place in _lines(results, column, parameter, where=True):
        ok_pts = np.isfinite(ys)
        if ok_pts.sum() < 2:
            continue
        total += 1
        x, y = xs[ok_pts], ys[ok_pts]
        d = np.diff(y)
        tol = rtol * np.max(np.abs(y))
        if direction == 'increasing':     # never falls (beyond rtol), and rises overall
            bad = np.flatnonzero(d < -tol)
            holds = bad.size == 0 and y[-1] - y[0] > tol
        elif direction == 'decreasing':
            bad = np.flatnonzero(d > tol)
            holds = bad.size == 0 and y[0] - y[-1] > tol
        else:
            bad = np.flatnonzero(np.abs(d) > tol)
            holds = bad.size == 0
        good += bool(holds)
        if not examples:
            examples.append(f'{_show(column, y[0])} at {parameter} = {x[0]:.4g} to '
                            f'{_show(column, y[-1])} at {x[-1]:.4g}')
        if not holds and len(failures) < 3:
            if bad.size:
                k = int(bad[0])
                failures.append(f'{place or "the line"}: {_show(column, y[k])} at '
                                f'{parameter} = {x[k]:.4g}, {_show(column, y[k + 1])} at '
                                f'{x[k + 1]:.4g}')
            else:
                failures.append(f'{place or "the line"}: {_show(column, y[0])} to '
                                f'{_show(column, y[-1])}')
    if total == 0:
        return None, f'no grid line with two values of {column}'
    text = (f'{column} {direction} with {parameter} on {good} of {total} grid lines (e.g. '
            f'{examples[0]})')
    if failures:
        text += '; not on ' + '; '.join(failures) + (' ...' if total - good > 3 else '')
    return good == total, text


def _check_proportional(results, c):
    column, parameter, exponent = c['column'], c['parameter'], float(c['exponent'])
    tol = float(c.get('tol', 0.05))
    slopes = []
    for xs, ys in _lines(results, column, parameter):
        ok_pts = np.isfinite(ys) & (ys > 0) & (xs > 0)
        if ok_pts.sum() < 2:
            continue
        slope = np.polyfit(np.log(xs[ok_pts]), np.log(ys[ok_pts]), 1)[0]
        slopes.append(float(slope))
    if not slopes:
        return None, f'no grid line with two positive values of {column}'
    worst = max(slopes, key=lambda s: abs(s - exponent))
    holds = abs(worst - exponent) <= tol
    return holds, (f'log-log slope of {column} against {parameter}: {min(slopes):.4g} to '
                   f'{max(slopes):.4g} on {len(slopes)} lines (stated {exponent:g}, '
                   f'tolerance {tol:g})')


def _check_interior(results, c):
    column, parameter = c['column'], c['parameter']
    grid = _column_grid(results, column, c.get('combine'))
    name = column if isinstance(column, str) else f'{c.get("combine", "min")}({", ".join(column)})'
    good = total = 0
    where = []
    for xs, ys in _lines(results, grid, parameter):
        if not np.all(np.isfinite(ys)):
            continue
        total += 1
        k = int(np.argmax(ys))
        good += 0 < k < len(ys) - 1
        where.append(xs[k])
    if total == 0:
        return None, f'no complete grid line of {name}'
    return good == total, (f'the largest {name} lies inside the {parameter} range on {good} '
                           f'of {total} lines (at {parameter} = '
                           f'{", ".join(f"{w:.4g}" for w in sorted(set(where))[:6])})')


def _check_close(results, c):
    a, b = results.column(c['column']), results.column(c['other'])
    rtol = float(c.get('rtol', 1e-3))
    both = np.isfinite(a) & np.isfinite(b)
    if not both.any():
        return None, f'no run with both {c["column"]} and {c["other"]}'
    a, b = a[both], b[both]
    # |a - b| <= rtol |b| + atol, atol = rtol x 1e-3 of the column's largest value (so
    # values that are 0 in one and rounding in the other, e.g. a closed orbit, agree)
    atol = float(c.get('atol', rtol * 1e-3 * np.max(np.abs(b))))
    diff = np.abs(a - b)
    holds = bool(np.all(diff <= rtol * np.abs(b) + atol))
    big = np.abs(b) > atol
    rel = float(np.max(diff[big] / np.abs(b[big]))) if big.any() else 0.0
    return holds, (f'{c["column"]} vs {c["other"]}: largest relative difference {rel:.3g} '
                   f'over {int(big.sum())} runs with a step, largest absolute '
                   f'{_show(c["column"], float(diff.max()))} over {int(both.sum())} (tolerance '
                   f'{rtol:g} relative)')


def _check_agree(results, c):
    a, b = results.column(c['column']), results.column(c['other'])
    both = np.isfinite(a) & np.isfinite(b)
    if not both.any():
        return None, f'no run with both {c["column"]} and {c["other"]}'
    mask = both & (a != b)
    differ = int(mask.sum())
    text = f'{c["column"]} and {c["other"]} differ on {differ} of {int(both.sum())} runs'
    if differ:
        k = int(np.flatnonzero(mask)[0])
        place = ', '.join(f'{key} = {results.column(key)[k]:.4g}' for key in results.spec.keys)
        text += (f' (e.g. {results.run_id[k]}{": " + place if place else ""}: '
                 f'{c["column"]} = {a[k]:g}, {c["other"]} = {b[k]:g})')
    return differ == 0, text


def _check_fraction(results, c):
    col = results.column(c['column'])
    ok = np.isfinite(col)
    if 'min' in c:
        ok &= col >= float(c['min'])
    if 'max' in c:
        ok &= col <= float(c['max'])
    n, count = results.n, int(ok.sum())
    need = float(c.get('at_least', 1.0))
    need_n = math.ceil(need * n - 1e-9) if need <= 1.0 else int(need)
    bounds = ' and '.join(([f'>= {_show(c["column"], float(c["min"]))}'] if 'min' in c else [])
                          + ([f'<= {_show(c["column"], float(c["max"]))}'] if 'max' in c else []))
    return count >= need_n, (f'{count} of {n} runs have {c["column"]} {bounds} (needed '
                             f'{need_n})')


_CHECKERS = {'monotonic': _check_monotonic, 'proportional': _check_proportional,
             'interior_optimum': _check_interior, 'close': _check_close,
             'agree': _check_agree, 'fraction': _check_fraction}


def evaluate_statements(results):
    """Judge every statement; list of dicts text, source, holds (True/False/None), detail."""
    out = []
    for st in results.spec.statements:
        holds, detail = _CHECKERS[st['check']['kind']](results, st['check'])
        out.append({'text': st['text'], 'source': st['source'], 'check': st['check']['kind'],
                    'holds': holds, 'detail': detail})
    return out


# -- plots -------------------------------------------------------------------------------

def _plottable(results):
    """Columns with at least two different values (constant ones are in the summary)."""
    cols = []
    chosen = results.spec.plots
    for c in results.spec.columns() if chosen is None else chosen:
        v = results.column(c)
        v = v[np.isfinite(v)]
        if v.size and v.max() != v.min():
            cols.append(c)
    return cols


def _label(column):
    scale, unit = _unit(column)
    return f'{column} [{unit}]' if unit else column


def _param_label(key):
    from ..params import PARAMETER_SCHEMA
    spec = PARAMETER_SCHEMA.get(key)
    return f'{key} [{spec.unit}]' if spec is not None and spec.unit != '-' else key


def _describe(fig, text):
    fig.text(0.01, 0.005, text, fontsize=7, color='0.35', va='bottom')


def plot_results(results, plot_dir):
    """Write the PNGs; return a list of (file name, caption)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    os.makedirs(plot_dir, exist_ok=True)
    spec = results.spec
    written = []
    if results.n == 0:
        return written
    if spec.mode == 'monte_carlo':
        for col in _plottable(results):
            v = results.column(col)
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            scale, _ = _unit(col)
            fig, ax = plt.subplots(figsize=(6, 3.6))
            ax.hist(v * scale, bins=min(40, max(5, int(math.sqrt(v.size)) * 2)), color='C0',
                    edgecolor='white')
            ax.set_xlabel(_label(col))
            ax.set_ylabel('runs')
            ax.set_title(f'{spec.name}: {col} over {v.size} runs')
            worst = spec.worst
            if worst and worst['column'] == col:
                k = np.argsort(v)[::-1 if worst['largest'] else 1][:worst['count']]
                for x in v[k] * scale:
                    ax.axvline(x, color='C3', lw=0.8)
            fig.tight_layout()
            name = f'hist_{col}.png'
            fig.savefig(os.path.join(plot_dir, name), dpi=110)
            plt.close(fig)
            written.append((name, f'histogram of {col} ({v.size} runs)'))
        return written
    if not spec.parameters:
        return written
    keys = spec.keys
    if len(keys) == 1:
        x = np.array(spec.parameters[0].values)
        feas = results.grid_feasible()
        for col in _plottable(results):
            y = results.grid(col)
            scale, _ = _unit(col)
            fig, ax = plt.subplots(figsize=(6, 3.6))
            ax.plot(x, y * scale, 'o-', color='C0', ms=3, label=col)
            if spec.constraints:
                bad = ~feas & np.isfinite(y)
                ax.plot(x[bad], y[bad] * scale, 'x', color='C3', label='infeasible')
                ax.legend(fontsize=8)
            ax.set_xlabel(_param_label(keys[0]))
            ax.set_ylabel(_label(col))
            ax.grid(alpha=0.3)
            ax.set_title(f'{spec.name}: {col} vs {keys[0]}')
            fig.tight_layout()
            name = f'sweep_{col}.png'
            fig.savefig(os.path.join(plot_dir, name), dpi=110)
            plt.close(fig)
            written.append((name, f'{col} against {keys[0]}'))
        return written
    # 2-D maps over the first two parameters (the others at their first value)
    xs, ys = np.array(spec.parameters[0].values), np.array(spec.parameters[1].values)
    sl = (slice(None), slice(None)) + (0,) * (len(keys) - 2)
    feas = results.grid_feasible()[sl]
    extra = '' if len(keys) == 2 else ' (' + ', '.join(
        f'{k} = {spec.parameters[i].values[0]:.4g}' for i, k in enumerate(keys[2:], 2)) + ')'
    X, Y = np.meshgrid(xs, ys, indexing='ij')
    for col in _plottable(results):
        z = results.grid(col)[sl]
        if not np.any(np.isfinite(z)):
            continue
        scale, _ = _unit(col)
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        lo, hi, clipped = _color_limits(z * scale)
        mesh = ax.pcolormesh(X, Y, z * scale, shading='nearest', cmap='viridis', vmin=lo,
                             vmax=hi)
        fig.colorbar(mesh, ax=ax, label=_label(col), extend='both' if clipped else 'neither')
        if len(xs) > 1 and len(ys) > 1 and np.isfinite(z).sum() > 3 and \
                np.nanmax(z) > np.nanmin(z):
            cs = ax.contour(X, Y, np.clip(z * scale, lo, hi), colors='white', linewidths=0.6,
                            levels=np.linspace(lo, hi, 8)[1:-1])
            ax.clabel(cs, fontsize=6, fmt='%.4g')
        if spec.constraints:
            _shade_feasible(ax, X, Y, feas)
        ax.set_xlabel(_param_label(keys[0]))
        ax.set_ylabel(_param_label(keys[1]))
        ax.set_title(f'{spec.name}: {col}{extra}', fontsize=10)
        if spec.constraints:
            _describe(fig, 'hatched: infeasible (a constraint fails); red line: edge of the '
                           'feasible region')
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        name = f'map_{col}.png'
        fig.savefig(os.path.join(plot_dir, name), dpi=110)
        plt.close(fig)
        written.append((name, f'{col} over {keys[0]} and {keys[1]}{extra}'))
    if spec.constraints:
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        ax.pcolormesh(X, Y, feas.astype(float), shading='nearest', cmap='RdYlGn', vmin=0,
                      vmax=1, alpha=0.6)
        for k, c in enumerate(spec.constraints):
            margin = _constraint_margin(results, c)[sl]
            if len(xs) > 1 and len(ys) > 1 and np.nanmin(margin) < 0 < np.nanmax(margin):
                ax.contour(X, Y, margin, levels=[0.0], colors=f'C{k % 10}', linewidths=1.5)
                ax.plot([], [], color=f'C{k % 10}', label=c['label'])
            else:
                ax.plot([], [], color=f'C{k % 10}', ls=':',
                        label=c['label'] + (' (holds everywhere)' if np.nanmin(margin) >= 0
                                            else ' (fails everywhere)'))
        ax.legend(fontsize=7, loc='best')
        ax.set_xlabel(_param_label(keys[0]))
        ax.set_ylabel(_param_label(keys[1]))
        ax.set_title(f'{spec.name}: feasible region (green){extra}', fontsize=10)
        fig.tight_layout()
        fig.savefig(os.path.join(plot_dir, 'feasible.png'), dpi=110)
        plt.close(fig)
        written.append(('feasible.png', 'the feasible region (green) and where each constraint '
                                        'changes'))
    return written


def _color_limits(z):
    """Colour range of a map: the values', or the 5-95 % percentiles if outliers dwarf them."""
    v = z[np.isfinite(z)]
    lo, hi = float(v.min()), float(v.max())
    p5, p95 = (float(x) for x in np.percentile(v, [5, 95]))
    if p95 > p5 and hi - lo > 20.0 * (p95 - p5):
        return p5, p95, True
    return lo, hi, False


def _edges(v):
    """Cell edges around grid values ``v`` (midpoints; half a spacing beyond the ends)."""
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _shade_feasible(ax, X, Y, feas):
    """Hatch the infeasible cells; outline the feasible region in red."""
    from matplotlib.patches import Rectangle
    xe, ye = _edges(X[:, 0]), _edges(Y[0, :])
    for i in range(feas.shape[0]):
        for j in range(feas.shape[1]):
            if not feas[i, j]:
                ax.add_patch(Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j],
                                       fill=False, hatch='///', edgecolor='0.9', lw=0.0))
    if feas.any() and not feas.all() and X.shape[0] > 1 and X.shape[1] > 1:
        ax.contour(X, Y, feas.astype(float), levels=[0.5], colors='red', linewidths=1.5)


def _constraint_margin(results, c):
    """Signed distance to a constraint on the grid (>= 0 where it holds)."""
    v = results.grid(c['column'])
    parts = []
    if 'min' in c:
        parts.append(v - c['min'])
    if 'max' in c:
        parts.append(c['max'] - v)
    if 'less_than' in c:
        parts.append(results.grid(c['less_than']) - v)
    if 'greater_than' in c:
        parts.append(v - results.grid(c['greater_than']))
    return np.min(np.stack(parts), axis=0)


# -- report ------------------------------------------------------------------------------

def _summary_rows(results):
    rows = []
    for col in results.spec.columns():
        v = results.column(col)
        ok = v[np.isfinite(v)]
        if ok.size == 0:
            rows.append((col, 0, '-', '-', '-'))
            continue
        rows.append((col, int(ok.size), _show(col, ok.min()), _show(col, ok.mean()),
                     _show(col, ok.max())))
    return rows


def write_report(spec, outdir, summary=None):
    """Write plots/, statements.json and report.md into ``outdir``; return the report's path."""
    results = load_results(spec, outdir)
    plots = plot_results(results, os.path.join(outdir, 'plots'))
    statements = evaluate_statements(results)
    with open(os.path.join(outdir, 'statements.json'), 'w', encoding='utf-8') as f:
        json.dump(statements, f, indent=2)
        f.write('\n')
    n_ok = sum(1 for s in results.status if s == 'ok')
    n_failed = results.n - n_ok
    n_feasible = int(results.feasible.sum())
    lines = [f'# Study {spec.name}', '']
    if spec.description:
        lines += [spec.description.strip(), '']
    lines += [f'- study file: `{spec.path}`; base parameters: `{spec.config}`'
              + (f', with {", ".join(f"{k} = {v}" for k, v in spec.fixed.items())}'
                 if spec.fixed else ''),
              f'- {spec.mode.replace("_", " ")}: {spec.run_count} runs'
              + (f' ({spec.samples} samples, seed {spec.seed})'
                 if spec.mode == 'monte_carlo' else ''),
              f'- rows in `results.csv`: {results.n} of {spec.run_count}'
              + ('' if results.complete else ' (**incomplete**: `vibrobot study --resume` '
                 'continues it)'),
              f'- {n_ok} ok, {n_failed} failed'
              + (f'; {n_feasible} feasible ({" and ".join(c["label"] for c in spec.constraints)})'
                 if spec.constraints else '')]
    if summary is not None and summary.get('new'):
        lines.append(f'- this session: {summary["new"]} runs in {summary["wall_s"]:.1f} s '
                     f'({summary["rate"]:.2f} runs/s)')
    lines += ['', '## Parameters', '', '| parameter | values |', '|---|---|']
    for p in spec.parameters:
        if p.is_grid:
            vals = p.values
            text = (', '.join(f'{v:.6g}' for v in vals) if len(vals) <= 8 else
                    f'{len(vals)} values from {vals[0]:.6g} to {vals[-1]:.6g}')
        else:
            text = p.distribution.describe()
        lines.append(f'| {p.key} | {text} |')
    if statements:
        lines += ['', '## Statements', '',
                  'Each judged on the table (computed, see `statements.json`).', '',
                  '| # | statement | where | holds | from the table |', '|---|---|---|---|---|']
        for i, s in enumerate(statements, 1):
            verdict = {True: 'yes', False: '**no**', None: 'undecided'}[s['holds']]
            lines.append(f'| {i} | {s["text"]} | {s["source"]} | {verdict} | {s["detail"]} |')
        n_no = sum(1 for s in statements if s['holds'] is False)
        n_und = sum(1 for s in statements if s['holds'] is None)
        lines += ['', f'{len(statements)} statements: {len(statements) - n_no - n_und} hold, '
                      f'{n_no} do not' + (f', {n_und} undecided' if n_und else '') + '.']
    lines += ['', '## Summary of the table', '', '| column | runs | min | mean | max |',
              '|---|---|---|---|---|']
    for col, n, lo, mean, hi in _summary_rows(results):
        lines.append(f'| {col} | {n} | {lo} | {mean} | {hi} |')
    if spec.worst and results.n:
        col = spec.worst['column']
        v = results.column(col)
        order = [i for i in np.argsort(np.where(np.isfinite(v), v, -np.inf if
                                                spec.worst['largest'] else np.inf))]
        if spec.worst['largest']:
            order = order[::-1]
        order = order[:spec.worst['count']]
        lines += ['', f'## Worst runs by {col}', '',
                  '| run | ' + ' | '.join(spec.keys) + f' | {col} | status |',
                  '|---|' + '---|' * len(spec.keys) + '---|---|']
        for i in order:
            params = ' | '.join(f'{results.column(k)[i]:.6g}' for k in spec.keys)
            lines.append(f'| {results.run_id[i]} | {params} | '
                         f'{_show(col, v[i]) if math.isfinite(v[i]) else "-"} | '
                         f'{results.status[i]} |')
    failed = [(rid, why) for rid, st, why in zip(results.run_id, results.status,
                                                 results.reason) if st == 'failed']
    if failed:
        lines += ['', '## Failed runs', '']
        for rid, why in failed[:20]:
            lines.append(f'- {rid}: {why}')
        if len(failed) > 20:
            lines.append(f'- ... and {len(failed) - 20} more (see results.csv)')
    if plots:
        lines += ['', '## Plots', '']
        for name, caption in plots:
            lines += [f'![{caption}](plots/{name})', '', f'*{caption}*', '']
    path = os.path.join(outdir, 'report.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines).rstrip() + '\n')
    return path, statements
