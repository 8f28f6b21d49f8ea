"""
Running a study: one task per run on Dask, rows streamed to ``results.csv``.

:func:`execute_run` is the task: it builds the run's parameters
(``spec.build_params``), computes every quantity and judges the
constraints, and returns a row.  It never raises: a bad parameter
combination, a platform that tips, a SimulationError or a board fault is a
row with ``status`` failed and the ``reason`` in words, next to whatever
the other quantities gave.

:func:`run_study` submits the runs that have no row yet to a Dask client
(``dask.distributed``: a ``LocalCluster`` of ``workers`` processes with one
thread each, bound to 127.0.0.1 with no dashboard, or the scheduler at
``scheduler``), appends each row to ``results.csv`` the moment it arrives
(flushed, so an interrupted study keeps every finished row), and at the end
rewrites the table sorted by run id.  Rows depend only on the run id (grid
position, or samples drawn from ``(seed, index)``) and the physics is
deterministic, so the table is the same for any number of workers and
after any interruption.  ``resume`` keeps the rows of a previous, unfinished
run of the same study (same :meth:`~.spec.StudySpec.digest`) and runs the
rest.
"""

import csv
import io
import json
import math
import os
import sys
import time

from .spec import build_params, StudyError

__all__ = ['RunContext', 'Progress', 'execute_run', 'read_table', 'row_values', 'run_study',
           'table_header']

TABLE = 'results.csv'
META = 'study.json'
STATUS_OK, STATUS_FAILED = 'ok', 'failed'


class RunContext:
    """What a quantity sees of its run: parameters, nominal parameters, seed."""

    def __init__(self, spec, index, params, board_config, nominal, nominal_board):
        self.spec = spec
        self.index = index
        self.run_id = spec.run_id(index)
        self.params = params
        self.board_config = board_config
        self.nominal = nominal
        self.nominal_board = nominal_board
        self.seed = spec.run_seed(index)


_NOMINAL = {}


def _nominal(spec):
    key = spec.digest()
    if key not in _NOMINAL:
        _NOMINAL.clear()
        _NOMINAL[key] = build_params(spec.base_values, {})
    return _NOMINAL[key]


def _constraints_hold(spec, values):
    """Return (feasible or None if a needed column is missing, list of failed labels)."""
    failed, unknown = [], False
    for c in spec.constraints:
        v = values.get(c['column'], math.nan)
        refs = [values.get(c[k], math.nan) for k in ('less_than', 'greater_than') if k in c]
        if not math.isfinite(v) or not all(math.isfinite(r) for r in refs):
            unknown = True
            continue
        ok = True
        if 'min' in c and not v >= c['min']:
            ok = False
        if 'max' in c and not v <= c['max']:
            ok = False
        if 'less_than' in c and not v < values[c['less_than']]:
            ok = False
        if 'greater_than' in c and not v > values[c['greater_than']]:
            ok = False
        if not ok:
            failed.append(c['label'])
    if failed:
        return False, failed
    return (None if unknown else True), failed


def execute_run(spec, index):
    """
    Compute run ``index`` of ``spec``; return its row (dict), never raise.

    Keys: run_id, index, status ('ok' / 'failed'), reason, feasible (True,
    False or None when a constraint's column is missing), the varied
    parameter values and every quantity column (NaN where not computed).
    """
    from ..physics.simulation import SimulationError
    from .quantities import compute, QuantityUnavailable, RunFailure
    values = spec.run_values(index)
    row = {'run_id': spec.run_id(index), 'index': index, 'params': values}
    results = {c: math.nan for c in spec.columns()}
    reasons = []
    try:
        params, board_config = build_params(spec.base_values, values)
    except ValueError as exc:
        reasons.append(f'bad parameter combination: {exc}')
    else:
        nominal, nominal_board = _nominal(spec)
        ctx = RunContext(spec, index, params, board_config, nominal, nominal_board)
        for q in spec.quantities:
            try:
                results.update(compute(q, ctx))
            except (RunFailure, QuantityUnavailable) as exc:
                reasons.append(str(exc))
            except SimulationError as exc:
                reasons.append(f'{q.name}: SimulationError: {exc}')
            except ValueError as exc:
                reasons.append(f'{q.name}: {exc}')
            except Exception as exc:  # noqa: BLE001 -- a row with the reason, not a crash
                reasons.append(f'{q.name}: {type(exc).__name__}: {exc}')
    feasible, failed = _constraints_hold(spec, results)
    if reasons and reasons[0].startswith('bad parameter combination'):
        feasible = None    # no platform, nothing to judge
    row.update(status=STATUS_FAILED if reasons else STATUS_OK, reason='; '.join(reasons),
               feasible=feasible, violated='; '.join(failed), values=results)
    return row


# -- the table ---------------------------------------------------------------------------

def table_header(spec):
    """Column names of results.csv."""
    return (['run_id', 'status', 'feasible'] + spec.keys + spec.columns()
            + ['violated', 'reason'])


def _fmt(value):
    if value is None:
        return ''
    if isinstance(value, bool):
        return '1' if value else '0'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ''
    return str(value)


def format_row(spec, row):
    """Return the row as strings in :func:`table_header` order (floats exactly, repr)."""
    cells = [row['run_id'], row['status'], _fmt(row['feasible'])]
    cells += [_fmt(float(row['params'][k])) for k in spec.keys]
    cells += [_fmt(row['values'][c]) for c in spec.columns()]
    cells += [row['violated'], row['reason']]
    return cells


def _csv_line(cells):
    buf = io.StringIO()
    csv.writer(buf, lineterminator='\n').writerow(cells)
    return buf.getvalue()


def read_table(path, spec):
    """
    Rows already in ``path`` (dict run_id -> list of cells); a cut-off last line is dropped.

    Raises StudyError if the header is not this study's.
    """
    if not os.path.exists(path):
        return {}
    with open(path, encoding='utf-8', newline='') as f:
        text = f.read()
    if not text:
        return {}
    if not text.endswith('\n'):
        text = text[:text.rfind('\n') + 1]     # the line being written when it stopped
    rows = list(csv.reader(io.StringIO(text)))
    header = table_header(spec)
    if not rows or rows[0] != header:
        raise StudyError(f'{path}: its columns are not those of this study; use a new '
                         'output folder')
    ids = {spec.run_id(i) for i in range(spec.run_count)}
    out = {}
    for cells in rows[1:]:
        if len(cells) == len(header) and cells[0] in ids:
            out[cells[0]] = cells
    return out


def row_values(spec, cells):
    """Parse a table row (list of strings) into a dict column -> float/str/None."""
    out = {}
    for name, cell in zip(table_header(spec), cells):
        if name in ('run_id', 'status', 'violated', 'reason'):
            out[name] = cell
        elif name == 'feasible':
            out[name] = None if cell == '' else cell == '1'
        else:
            out[name] = math.nan if cell == '' else float(cell)
    return out


def _write_sorted(path, spec, rows):
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8', newline='') as f:
        f.write(_csv_line(table_header(spec)))
        for run_id in sorted(rows):
            f.write(_csv_line(rows[run_id]))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# -- progress ----------------------------------------------------------------------------

class Progress:
    """A plain-text progress bar on stderr: done/total, rate, time left, failures."""

    def __init__(self, total, done=0, stream=None, min_interval=1.0):
        self.total, self.start_done, self.done, self.failed = total, done, done, 0
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self.t_first = None
        self.last = -math.inf
        self.min_interval = min_interval
        self.tty = hasattr(self.stream, 'isatty') and self.stream.isatty()

    @property
    def rate(self):
        """Runs per second since the first run of this session arrived (workers started)."""
        if self.t_first is None or self.done - self.start_done < 2:
            return 0.0
        dt = time.monotonic() - self.t_first
        return (self.done - self.start_done - 1) / dt if dt > 0 else 0.0

    def text(self):
        """Return the current line."""
        frac = self.done / self.total if self.total else 1.0
        width = 24
        bar = '#' * int(round(frac * width))
        rate = self.rate
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        left_txt = '?' if not math.isfinite(left) else (
            f'{left:.0f} s' if left < 120 else f'{left / 60:.1f} min')
        return (f'[{bar:<{width}}] {self.done}/{self.total} runs, {rate:.2f} runs/s, '
                f'{left_txt} left, {self.failed} failed')

    def update(self, done=None, failed=0, force=False):
        """Count one finished run (or set ``done``) and redraw at most once a second."""
        self.done = self.done + 1 if done is None else done
        self.failed += failed
        if self.t_first is None:
            self.t_first = time.monotonic()
        now = time.monotonic()
        if force or now - self.last >= self.min_interval or self.done == self.total:
            self.last = now
            end = '' if self.tty and self.done < self.total else '\n'
            print(('\r' if self.tty else '') + self.text(), end=end, file=self.stream,
                  flush=True)


# -- execution ---------------------------------------------------------------------------

def _client(workers, scheduler):
    """Return a dask.distributed Client on ``scheduler``, or on a LocalCluster of ``workers``."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise StudyError('dask.distributed is not installed (pip install "dask[distributed]"; '
                         'scripts/setup.sh installs it)') from None
    if scheduler:
        try:
            return Client(scheduler, timeout='10s'), None
        except (OSError, TimeoutError) as exc:
            raise StudyError(f'--scheduler {scheduler}: cannot connect: {exc}') from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address=None, scheduler_port=0,
                           silence_logs=50)
    return Client(cluster), cluster


def run_study(spec, outdir, workers=1, scheduler=None, resume=False, max_runs=None,
              progress_stream=None, study_text=None):
    """
    Run the study into ``outdir``; return a summary dict.

    Summary keys: total, done (rows in the table), new (runs computed now),
    failed, complete (every run has a row), table (path), wall_s, rate
    (runs per second of this session, the cluster's start included),
    steady_rate (runs per second after the first run arrived).
    """
    os.makedirs(outdir, exist_ok=True)
    table = os.path.join(outdir, TABLE)
    meta_path = os.path.join(outdir, META)
    meta = {'name': spec.name, 'digest': spec.digest(), 'runs': spec.run_count,
            'mode': spec.mode, 'parameters': spec.keys, 'columns': spec.columns(),
            'source': os.path.abspath(spec.path)}
    if resume and os.path.exists(meta_path):
        with open(meta_path, encoding='utf-8') as f:
            old = json.load(f)
        if old.get('digest') != meta['digest']:
            raise StudyError(f'{outdir}: holds another study ({old.get("name")!r}, digest '
                             f'{old.get("digest")}) or this study file changed since; '
                             'resume needs the same study, or use a new output folder')
    rows = read_table(table, spec) if resume else {}
    with open(meta_path, 'w', encoding='utf-8') as f:
        json.dump(meta, f, indent=2)
        f.write('\n')
    if study_text is not None:
        with open(os.path.join(outdir, 'study.yaml'), 'w', encoding='utf-8') as f:
            f.write(study_text)
    # the table as it stands (sorted), then rows appended as they arrive
    _write_sorted(table, spec, rows)
    pending = [i for i in range(spec.run_count) if spec.run_id(i) not in rows]
    if max_runs is not None:
        pending_now = pending[:max_runs]
    else:
        pending_now = pending
    progress = Progress(spec.run_count, len(rows), stream=progress_stream)
    t0 = time.monotonic()
    new = failed = 0
    if pending_now:
        client, cluster = _client(workers, scheduler)
        try:
            new, failed = _submit_all(client, spec, pending_now, table, rows, progress)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    _write_sorted(table, spec, rows)
    wall = time.monotonic() - t0
    total_failed = sum(1 for cells in rows.values() if cells[1] == STATUS_FAILED)
    return {'total': spec.run_count, 'done': len(rows), 'new': new, 'failed': total_failed,
            'failed_now': failed, 'complete': len(rows) == spec.run_count, 'table': table,
            'wall_s': wall, 'rate': new / wall if wall > 0 and new else 0.0,
            'steady_rate': progress.rate}


def _submit_all(client, spec, indices, table, rows, progress):
    """Submit ``indices`` in a bounded window; append each row as it completes."""
    from dask.distributed import as_completed
    threads = sum(client.nthreads().values()) or 1
    window = max(8, 4 * threads)
    spec_future = client.scatter(spec, broadcast=True)
    todo = list(indices)
    todo.reverse()
    new = failed = 0

    def submit(i):
        return client.submit(execute_run, spec_future, i, key=f'{spec.name}-{spec.digest()}-'
                             f'{spec.run_id(i)}', pure=False, retries=0)

    first = [submit(todo.pop()) for _ in range(min(window, len(todo)))]
    futures = {f.key: f for f in first}
    pool = as_completed(first)
    with open(table, 'a', encoding='utf-8', newline='') as out:
        try:
            for fut in pool:
                index = int(fut.key.rsplit('-r', 1)[1])
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 -- a worker died: a row says so
                    row = _failed_row(spec, index, f'task failed: {type(exc).__name__}: {exc}')
                cells = format_row(spec, row)
                out.write(_csv_line(cells))
                out.flush()
                rows[row['run_id']] = cells
                new += 1
                bad = row['status'] == STATUS_FAILED
                failed += bad
                progress.update(failed=int(bad))
                futures.pop(fut.key, None)
                if todo:
                    nxt = submit(todo.pop())
                    futures[nxt.key] = nxt
                    pool.add(nxt)
        except BaseException:
            for f in futures.values():
                f.cancel()
            raise
    return new, failed


def _failed_row(spec, index, reason):
    return {'run_id': spec.run_id(index), 'index': index, 'params': spec.run_values(index),
            'status': STATUS_FAILED, 'reason': reason, 'feasible': None, 'violated': '',
            'values': {c: math.nan for c in spec.columns()}}
