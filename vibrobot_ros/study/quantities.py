"""
What a study computes for each run: named quantities and the columns they fill.

Analytic quantities call ``vibrobot_ros.analysis`` with the run's platform,
the same functions ``vibrobot analyze`` / ``vibrobot inverse`` print (the
column names of the critical speeds are ``analyze --json``'s keys):

=================  ==========================================================
omega_sl           omega_sl_trans_rpm, omega_sl_rot_rpm (Eq. 15, corrected 16)
omega_c            omega_c_trans_rpm, omega_c_rot_rpm (replaces Eq. 28)
omega_tip          omega_tip_trans_rpm (rigid-body lift-off, replaces Eq. 29-31)
omega_hop          omega_hop_rot_rpm (Eq. 33)
ranges             trans_range_rpm = omega_tip - omega_c_trans, rot_range_rpm =
                   omega_hop - omega_c_rot: the width of the locomotion ranges
                   (Sec. 5.3, Sec. 6); negative: no locomotion
eq32               eq32_holds (Eq. 32 as printed: slip before tip, 1 or 0) and
                   slides_before_tipping (omega_sl_trans < omega_tip_trans)
step_range         trans_omega_max_rpm, trans_step_max_m, rot_omega_max_rpm,
                   rot_step_max_rad: ``analysis.locomotion_range`` at ``margin``
                   (default 0.03, the board's speed_margin); steps are (0, max]
max_speed          max_speed_mm_s, max_rate_mrad_s: the largest mean speed,
                   step_max x omega_max / 2 pi, at ``margin`` (Sec. 10's 1.5 mm/s)
resolution         trans_resolution_m, rot_resolution_rad: the smallest step that
                   a speed error of ``margin`` (default 0.03) cannot erase, the
                   step at (1 + margin) omega_c (a commanded speed nearer omega_c
                   may fall into the closed orbit, where the step is 0)
x_total            x_total_<R>rpm_m for each ``rpm`` (Eq. 38; 0 below omega_c)
psi_total          psi_total_<R>rpm_rad for each ``rpm`` (Eq. 39)
=================  ==========================================================

Simulated quantities run the physics core (exact Coulomb stick-slip):

``sim_step`` (``pattern`` translation_x / translation_120 / translation_240 /
rotation, ``rpm`` list, ``cycles`` 16, ``skip`` 4, ``phase_deg`` [D, E, F]):
the mean motion per cycle at constant ideal speeds from rest, after ``skip``
cycles: sim_<pattern>_<R>rpm_step_m (along the pattern's direction; for
rotation the rotation, _rad), _lateral_m, _dpsi_rad.  A run that tips or
hops fails with the reason.

``path_error`` (``path`` file, ``execution`` ideal / board, ``plan_on``
nominal / actual, ``margin``): the path planned by ``planning.plan_path``
on the nominal platform (the study's base, what a planner knows) or on the
run's own, then run open loop on the run's platform -- ``ideal``: each block
at its constant ideal speeds for its cycles (Sec. 8); ``board``: the plan as
one step program (``planning.program_for_path`` with the block model of the
planning platform) run by the motor board on the core
(``board.BoardSimulation``, DC motors).  Columns: path_end_error_m (distance
of the final position from the path's target), path_end_error_rad,
path_end_dx_m, path_end_dy_m, path_cycles.

``path_error_closed_loop`` (``path``, ``sensor`` preset, default
interferometer): the path's waypoints (segment targets) driven by the
closed-loop controller of issue 12 from a pose-sensor model seeded per run,
on the motor board and the core, the controller's block model of the nominal
platform: cl_end_error_m / _rad (last waypoint), cl_max_error_m / _rad (worst
waypoint), cl_cycles.  Parsing it raises :class:`QuantityUnavailable` when
that controller is not installed.
"""

from dataclasses import dataclass
import math

import numpy as np

__all__ = ['QUANTITIES', 'Quantity', 'QuantityUnavailable', 'RunFailure', 'parse_quantities']

PATTERNS = {
    'translation_x': ((-1.0, 0.0, 1.0), 0.0),
    'translation_120': ((1.0, -1.0, 0.0), 2.0 * math.pi / 3.0),
    'translation_240': ((0.0, 1.0, -1.0), -2.0 * math.pi / 3.0),
    'rotation': ((1.0, 1.0, 1.0), None),
}
RPM = 2.0 * math.pi / 60.0


class QuantityUnavailable(ValueError):
    """A quantity whose code is not part of this installation."""


class RunFailure(RuntimeError):
    """A run that cannot give a quantity (tipping, a board fault); the message says why."""


@dataclass
class Quantity:
    """One requested quantity: its name, options and result columns."""

    name: str
    options: dict
    columns: list
    kind: str          # 'analytic' or 'simulated'


def _opt_number(name, options, key, default, low=None, high=None):
    value = options.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        raise ValueError(f'{name}.{key}: expected a finite number, got {value!r}')
    value = float(value)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f'{name}.{key} = {value!r} must be in [{low}, {high}]')
    return value


def _opt_int(name, options, key, default, low):
    value = options.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f'{name}.{key}: expected an integer >= {low}, got {value!r}')
    return value


def _opt_rpm_list(name, options):
    raw = options.get('rpm')
    if raw is None:
        raise ValueError(f'{name}: give rpm: a speed or a list of speeds [rpm]')
    raw = raw if isinstance(raw, list) else [raw]
    if not raw:
        raise ValueError(f'{name}.rpm: the list is empty')
    out = []
    for v in raw:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0:
            raise ValueError(f'{name}.rpm: {v!r} must be a finite speed > 0 rpm')
        out.append(float(v))
    return out


def _rpm_label(rpm):
    return f'{rpm:g}'.replace('.', 'p')


def _check_keys(name, options, allowed):
    extra = sorted(set(options) - set(allowed))
    if extra:
        raise ValueError(f'{name}: unknown option(s) {", ".join(map(repr, extra))}; '
                         f'allowed: {", ".join(allowed) or "none"}')


# -- analytic ---------------------------------------------------------------------------

def _omega_sl(ctx, opts):
    from ..analysis import omega_sl, rad_s_to_rpm
    p = ctx.params.platform
    return {'omega_sl_trans_rpm': rad_s_to_rpm(omega_sl(p, 'translation')),
            'omega_sl_rot_rpm': rad_s_to_rpm(omega_sl(p, 'rotation'))}


def _omega_c(ctx, opts):
    from ..analysis import omega_c, rad_s_to_rpm
    p = ctx.params.platform
    return {'omega_c_trans_rpm': rad_s_to_rpm(omega_c(p, 'translation')),
            'omega_c_rot_rpm': rad_s_to_rpm(omega_c(p, 'rotation'))}


def _omega_tip(ctx, opts):
    from ..analysis import omega_tip, rad_s_to_rpm
    return {'omega_tip_trans_rpm': rad_s_to_rpm(omega_tip(ctx.params.platform))}


def _omega_hop(ctx, opts):
    from ..analysis import omega_hop, rad_s_to_rpm
    return {'omega_hop_rot_rpm': rad_s_to_rpm(omega_hop(ctx.params.platform))}


def _ranges(ctx, opts):
    from ..analysis import omega_c, omega_hop, omega_tip, rad_s_to_rpm
    p = ctx.params.platform
    return {'trans_range_rpm': rad_s_to_rpm(omega_tip(p) - omega_c(p, 'translation')),
            'rot_range_rpm': rad_s_to_rpm(omega_hop(p) - omega_c(p, 'rotation'))}


def eq32_as_printed(platform):
    """Eq. 32 as printed: (sqrt(3)/(2 mu))^2 + 1 >= (3 sqrt(3) h_o / (2H))^2 + (1 + 3a)^2."""
    p = platform
    left = (math.sqrt(3.0) / (2.0 * p.mu)) ** 2 + 1.0
    right = (3.0 * math.sqrt(3.0) * p.h_o / (2.0 * p.H)) ** 2 + (1.0 + 3.0 * p.a) ** 2
    return left >= right


def _eq32(ctx, opts):
    from ..analysis import omega_sl, omega_tip
    p = ctx.params.platform
    return {'eq32_holds': 1.0 if eq32_as_printed(p) else 0.0,
            'slides_before_tipping': 1.0 if omega_sl(p, 'translation') < omega_tip(p) else 0.0}


def _step_range(ctx, opts):
    from ..analysis import locomotion_range, rad_s_to_rpm
    p = ctx.params.platform
    t = locomotion_range(p, 'translation', opts['margin'])
    r = locomotion_range(p, 'rotation', opts['margin'])
    return {'trans_omega_max_rpm': rad_s_to_rpm(t.omega_max), 'trans_step_max_m': t.step_max,
            'rot_omega_max_rpm': rad_s_to_rpm(r.omega_max), 'rot_step_max_rad': r.step_max}


def _max_speed(ctx, opts):
    from ..analysis import locomotion_range
    p = ctx.params.platform
    t = locomotion_range(p, 'translation', opts['margin'])
    r = locomotion_range(p, 'rotation', opts['margin'])
    return {'max_speed_mm_s': t.step_max * t.omega_max / (2.0 * math.pi) * 1e3,
            'max_rate_mrad_s': r.step_max * r.omega_max / (2.0 * math.pi) * 1e3}


def _resolution(ctx, opts):
    from ..analysis import covered_limit, omega_c, solve_cycle, upper_limit
    p = ctx.params.platform
    out = {}
    for kind, col in (('translation', 'trans_resolution_m'), ('rotation', 'rot_resolution_rad')):
        w = omega_c(p, kind) * (1.0 + opts['margin'])
        if w >= min(upper_limit(p, kind), covered_limit(p, kind)):
            out[col] = math.nan   # no step survives that speed error below the upper limit
        else:
            out[col] = solve_cycle(p, w, kind).total
    return out


def _analytic_step(kind):
    def compute(ctx, opts):
        from ..analysis import rpm_to_rad_s, solve_cycle
        p = ctx.params.platform
        out = {}
        for rpm, col in zip(opts['rpm'], opts['_cols']):
            try:
                sol = solve_cycle(p, rpm_to_rad_s(rpm), kind)
            except ValueError:   # tipping / hopping or not covered: no step (as analyze)
                out[col] = math.nan
                continue
            out[col] = sol.total if sol.mode == 'locomotion' else 0.0
        return out
    return compute


# -- simulated --------------------------------------------------------------------------

def _tip_text(sim):
    """'tipped at t = ... s (leg B ...)' from the simulator's tip / hop event."""
    events = [e for e in sim.pop_events() if e[1] in ('tip', 'hop')]
    what = 'hopped' if sim.tip_kind == 'hop' else 'tipped'
    if not events:
        return what
    return f'{what} at t = {events[0][0]:.6g} s'


def _sim_step(ctx, opts):
    from ..physics.simulation import PlatformSimulator, warm_up
    warm_up()
    signs, direction = opts['_signs'], opts['_direction']
    out = {}
    for rpm, prefix in zip(opts['rpm'], opts['_prefixes']):
        w = rpm * RPM
        omega = np.array(signs) * w
        sim = PlatformSimulator(ctx.params, steps_per_cycle=opts['steps_per_cycle'])
        sim.reset(phases=np.radians(opts['phase_deg']))
        sim.set_motor_speeds(omega)
        ref = int(np.argmax(np.abs(signs)))
        sim.set_reference_motor(ref)
        sim.advance(opts['cycles'] * 2.0 * math.pi / w)
        if sim.tipped:
            raise RunFailure(f'sim_step at {rpm:g} rpm ({opts["pattern"]}): the platform '
                             f'{_tip_text(sim)}')
        cyc = sim.cycles
        skip = opts['skip']
        if len(cyc) < skip + 2:
            raise RunFailure(f'sim_step at {rpm:g} rpm: only {len(cyc)} cycles recorded')
        first, last = cyc[skip], cyc[-1]
        n = len(cyc) - 1 - skip
        dx, dy, dpsi = (last[1:] - first[1:]) / n
        if direction is None:
            out[prefix + '_dpsi_rad'] = dpsi
            out[prefix + '_drift_m'] = math.hypot(dx, dy)
        else:
            c, s = math.cos(direction), math.sin(direction)
            out[prefix + '_step_m'] = c * dx + s * dy
            out[prefix + '_lateral_m'] = -s * dx + c * dy
            out[prefix + '_dpsi_rad'] = dpsi
    return out


_PLANS = {}      # (plan params, path, margin) -> Plan, per worker process
_PROGRAMS = {}   # ... + board config -> PathProgram


def _load_segments(path):
    from ..planning import load_path
    segments, options = load_path(path)
    return segments, options


def _path_error(ctx, opts):
    from ..planning import plan_path
    from ..planning.programs import segment_targets
    segments, options = _load_segments(opts['path'])
    plan_params = ctx.nominal if opts['plan_on'] == 'nominal' else ctx.params
    plan_board = ctx.nominal_board if opts['plan_on'] == 'nominal' else ctx.board_config
    margin = opts['margin']
    key = (plan_params, opts['path'], margin)
    if key not in _PLANS:   # the nominal plan is the same for every run: once per worker
        _PLANS.clear() if len(_PLANS) > 16 else None
        _PLANS[key] = plan_path(plan_params, segments, max_step=options.get('max_step', 0.0),
                                margin=margin)
    plan = _PLANS[key]
    target = np.array(segment_targets(segments, (0.0, 0.0, 0.0))[-1])
    if opts['execution'] == 'ideal':
        final, cycles = _run_ideal(ctx.params, plan)
    else:
        pkey = key + (plan_board,)
        if pkey not in _PROGRAMS:
            from ..planning.block_model import BlockModel
            from ..planning.programs import program_for_path
            _PROGRAMS.clear() if len(_PROGRAMS) > 16 else None
            _PROGRAMS[pkey] = program_for_path(plan, BlockModel(plan_params, plan_board))
        final, cycles = _run_board(ctx.params, ctx.board_config, _PROGRAMS[pkey])
    err = final - target
    return {'path_end_error_m': math.hypot(err[0], err[1]),
            'path_end_error_rad': abs(math.remainder(err[2], 2.0 * math.pi)),
            'path_end_dx_m': err[0], 'path_end_dy_m': err[1], 'path_cycles': float(cycles)}


def _run_ideal(params, plan):
    """Each plan block at its constant ideal speeds for its cycles (Sec. 8), chained."""
    from ..physics.simulation import PlatformSimulator, warm_up
    warm_up()
    sim = PlatformSimulator(params)
    cycles = 0
    for block in plan.blocks:
        omegas = np.asarray(block.motor_omegas, dtype=float)
        wmax = float(np.max(np.abs(omegas)))
        sim.set_motor_speeds(omegas)
        sim.advance(block.cycles * 2.0 * math.pi / wmax)
        sim.set_motor_speeds((0.0, 0.0, 0.0))
        cycles += block.cycles
        if sim.tipped:
            raise RunFailure(f'path_error: the platform {_tip_text(sim)} in a block of '
                             f'segment {block.segment_index}')
    return sim.pose, cycles


def _run_board(params, board_config, program):
    """Run a path program (block model of the planning platform) on the board and the core."""
    from ..board.simulated import BoardSimulation
    bs = BoardSimulation(params, board_config)
    try:
        reports = bs.run_program(program.program)
    except (RuntimeError, ValueError) as exc:
        raise RunFailure(f'path_error (board): {exc}') from None
    last = reports[-1] if reports else None
    if last is not None and last.fault:
        raise RunFailure(f'path_error (board): the board faulted: {last.message}')
    if bs.sim.tipped:
        raise RunFailure('path_error (board): the platform tipped')
    # let the platform come to rest (the motors coast after the last cut)
    t_end = bs.t + 0.2
    while bs.t < t_end and not (bs.sim.state == 'stuck' and not np.any(bs.sim.twist)):
        bs.step()
    return bs.sim.pose, program.revolutions


def closed_loop_controller():
    """
    Return the closed-loop pieces of issue 12, or raise :class:`QuantityUnavailable`.

    Uses ``vibrobot_ros.planning.closed_loop`` (``ClosedLoopController(model)``,
    ``run_closed_loop(bs, sensor, controller, waypoints)`` returning one result
    per waypoint with ``error_m``, ``error_rad``, ``cycles``, ``success``,
    ``reason``) and ``vibrobot_ros.sensing`` (``PoseSensor(config)``,
    ``sensor_config(preset, seed=N)``).  Returns (closed_loop module, sensing
    module).
    """
    try:
        from ..planning import closed_loop
        from .. import sensing
    except ImportError:
        raise QuantityUnavailable(
            'path_error_closed_loop: not available: this installation has no closed-loop '
            'controller (vibrobot_ros.planning.closed_loop and vibrobot_ros.sensing, issue '
            '12); use path_error (open loop), or a version with the controller') from None
    missing = [name for mod, name in ((closed_loop, 'ClosedLoopController'),
                                      (closed_loop, 'run_closed_loop'),
                                      (sensing, 'PoseSensor'), (sensing, 'sensor_config'))
               if not hasattr(mod, name)]
    if missing:
        raise QuantityUnavailable(
            'path_error_closed_loop: not available: the closed-loop controller lacks '
            + ', '.join(missing))
    return closed_loop, sensing


_MODELS = {}     # (nominal params, board config) -> BlockModel, per worker process


def _path_error_closed_loop(ctx, opts):
    from ..board.simulated import BoardSimulation
    from ..planning.block_model import BlockModel
    from ..planning.programs import segment_targets
    closed_loop, sensing = closed_loop_controller()
    segments, _options = _load_segments(opts['path'])
    key = (ctx.nominal, ctx.nominal_board)
    if key not in _MODELS:   # the planner's model of the nominal platform, its cache kept
        _MODELS.clear()
        _MODELS[key] = BlockModel(ctx.nominal, ctx.nominal_board)
    controller = closed_loop.ClosedLoopController(_MODELS[key])
    sensor = sensing.PoseSensor(sensing.sensor_config(opts['sensor'], seed=ctx.seed))
    bs = BoardSimulation(ctx.params, ctx.board_config)
    waypoints = segment_targets(segments, (0.0, 0.0, 0.0))
    results = closed_loop.run_closed_loop(bs, sensor, controller, waypoints)
    failed = [r for r in results if not r.success]
    if failed or len(results) < len(waypoints):
        why = failed[0].reason if failed else 'the run ended early'
        raise RunFailure(f'path_error_closed_loop: waypoint {len(results) - 1}: {why}')
    return {'cl_end_error_m': results[-1].error_m, 'cl_end_error_rad': results[-1].error_rad,
            'cl_max_error_m': max(r.error_m for r in results),
            'cl_max_error_rad': max(r.error_rad for r in results),
            'cl_cycles': float(sum(r.cycles for r in results))}


# -- registry ---------------------------------------------------------------------------

def _fixed(columns):
    return lambda name, opts, base_dir: columns


def _margin_opts(name, opts, base_dir):
    from ..analysis.inverse import DEFAULT_SPEED_MARGIN
    _check_keys(name, opts, ('margin',))
    opts['margin'] = _opt_number(name, opts, 'margin', DEFAULT_SPEED_MARGIN, 0.0, 0.99)


def _rpm_opts(prefix, suffix):
    def parse(name, opts, base_dir):
        _check_keys(name, opts, ('rpm',))
        opts['rpm'] = _opt_rpm_list(name, opts)
        opts['_cols'] = [f'{prefix}_{_rpm_label(r)}rpm_{suffix}' for r in opts['rpm']]
    return parse


def _sim_step_opts(name, opts, base_dir):
    _check_keys(name, opts, ('pattern', 'rpm', 'cycles', 'skip', 'phase_deg',
                             'steps_per_cycle'))
    pattern = opts.get('pattern', 'translation_x')
    if pattern not in PATTERNS:
        raise ValueError(f'{name}.pattern: {pattern!r}; known: {", ".join(PATTERNS)}')
    opts['pattern'] = pattern
    opts['rpm'] = _opt_rpm_list(name, opts)
    opts['cycles'] = _opt_int(name, opts, 'cycles', 16, 3)
    opts['skip'] = _opt_int(name, opts, 'skip', 4, 0)
    if opts['skip'] > opts['cycles'] - 2:
        raise ValueError(f'{name}: skip = {opts["skip"]} must leave at least 2 of the '
                         f'{opts["cycles"]} cycles')
    opts['steps_per_cycle'] = _opt_int(name, opts, 'steps_per_cycle', 24, 8)
    phase = opts.get('phase_deg', [0.0, 0.0, 0.0])
    if not isinstance(phase, list) or len(phase) != 3:
        raise ValueError(f'{name}.phase_deg: expected 3 angles [deg] (D, E, F), got {phase!r}')
    opts['phase_deg'] = [_opt_number(name, {'phase_deg': v}, 'phase_deg', 0.0) for v in phase]
    opts['_signs'], opts['_direction'] = PATTERNS[pattern]
    opts['_prefixes'] = [f'sim_{pattern}_{_rpm_label(r)}rpm' for r in opts['rpm']]


def _sim_step_columns(opts):
    cols = []
    for prefix in opts['_prefixes']:
        if opts['_direction'] is None:
            cols += [prefix + '_dpsi_rad', prefix + '_drift_m']
        else:
            cols += [prefix + '_step_m', prefix + '_lateral_m', prefix + '_dpsi_rad']
    return cols


def _path_file(name, opts, base_dir):
    import os
    from .spec import _resolve_file
    path = opts.get('path')
    if not isinstance(path, str):
        raise ValueError(f'{name}.path: give a path file (e.g. config/short_path.yaml)')
    path = _resolve_file(path, base_dir)
    try:
        _load_segments(path)
    except ValueError as exc:
        raise ValueError(f'{name}.path: {exc}') from None
    opts['path'] = os.path.abspath(path)


def _path_opts(name, opts, base_dir):
    from ..analysis.inverse import DEFAULT_SPEED_MARGIN
    _check_keys(name, opts, ('path', 'execution', 'plan_on', 'margin'))
    _path_file(name, opts, base_dir)
    opts['execution'] = opts.get('execution', 'ideal')
    if opts['execution'] not in ('ideal', 'board'):
        raise ValueError(f'{name}.execution: {opts["execution"]!r}; use ideal or board')
    opts['plan_on'] = opts.get('plan_on', 'nominal')
    if opts['plan_on'] not in ('nominal', 'actual'):
        raise ValueError(f'{name}.plan_on: {opts["plan_on"]!r}; use nominal or actual')
    opts['margin'] = _opt_number(name, opts, 'margin', DEFAULT_SPEED_MARGIN, 0.0, 0.99)


def _cl_opts(name, opts, base_dir):
    _check_keys(name, opts, ('path', 'sensor'))
    _path_file(name, opts, base_dir)
    opts['sensor'] = opts.get('sensor', 'interferometer')
    if not isinstance(opts['sensor'], str):
        raise ValueError(f'{name}.sensor: expected a preset name such as interferometer')
    closed_loop_controller()   # QuantityUnavailable before any run starts


#: name -> (kind, parse(name, options, base_dir), columns(options), compute(ctx, options))
QUANTITIES = {
    'omega_sl': ('analytic', None, lambda o: ['omega_sl_trans_rpm', 'omega_sl_rot_rpm'],
                 _omega_sl),
    'omega_c': ('analytic', None, lambda o: ['omega_c_trans_rpm', 'omega_c_rot_rpm'], _omega_c),
    'omega_tip': ('analytic', None, lambda o: ['omega_tip_trans_rpm'], _omega_tip),
    'omega_hop': ('analytic', None, lambda o: ['omega_hop_rot_rpm'], _omega_hop),
    'ranges': ('analytic', None, lambda o: ['trans_range_rpm', 'rot_range_rpm'], _ranges),
    'eq32': ('analytic', None, lambda o: ['eq32_holds', 'slides_before_tipping'], _eq32),
    'step_range': ('analytic', _margin_opts,
                   lambda o: ['trans_omega_max_rpm', 'trans_step_max_m', 'rot_omega_max_rpm',
                              'rot_step_max_rad'], _step_range),
    'max_speed': ('analytic', _margin_opts, lambda o: ['max_speed_mm_s', 'max_rate_mrad_s'],
                  _max_speed),
    'resolution': ('analytic', _margin_opts,
                   lambda o: ['trans_resolution_m', 'rot_resolution_rad'], _resolution),
    'x_total': ('analytic', _rpm_opts('x_total', 'm'), lambda o: o['_cols'],
                _analytic_step('translation')),
    'psi_total': ('analytic', _rpm_opts('psi_total', 'rad'), lambda o: o['_cols'],
                  _analytic_step('rotation')),
    'sim_step': ('simulated', _sim_step_opts, _sim_step_columns, _sim_step),
    'path_error': ('simulated', _path_opts,
                   lambda o: ['path_end_error_m', 'path_end_error_rad', 'path_end_dx_m',
                              'path_end_dy_m', 'path_cycles'], _path_error),
    'path_error_closed_loop': ('simulated', _cl_opts,
                               lambda o: ['cl_end_error_m', 'cl_end_error_rad',
                                          'cl_max_error_m', 'cl_max_error_rad', 'cl_cycles'],
                               _path_error_closed_loop),
}


def parse_quantities(raw, base_dir='.'):
    """Validate the study's ``quantities`` list; return a list of :class:`Quantity`."""
    if not isinstance(raw, list) or not raw:
        raise ValueError('give a non-empty list of quantities, e.g. [omega_tip, '
                         f'{{name: step_range, margin: 0.03}}]; known: {", ".join(QUANTITIES)}')
    out, seen = [], set()
    for i, item in enumerate(raw):
        if isinstance(item, str):
            name, opts = item, {}
        elif isinstance(item, dict) and 'name' in item:
            opts = dict(item)
            name = opts.pop('name')
        else:
            raise ValueError(f'[{i}]: expected a name or {{name: ..., options}}, got {item!r}')
        if name not in QUANTITIES:
            raise ValueError(f'[{i}]: unknown quantity {name!r}; known: {", ".join(QUANTITIES)}')
        kind, parse, columns, _compute = QUANTITIES[name]
        if parse is None:
            _check_keys(name, opts, ())
        else:
            parse(name, opts, base_dir)
        cols = list(columns(opts))
        clash = seen.intersection(cols)
        if clash:
            raise ValueError(f'[{i}] {name}: column(s) {", ".join(sorted(clash))} already '
                             'computed by another entry')
        seen.update(cols)
        out.append(Quantity(name, opts, cols, kind))
    return out


def compute(quantity, ctx):
    """Compute ``quantity`` for the run context ``ctx``; dict column -> float."""
    _kind, _parse, _columns, fn = QUANTITIES[quantity.name]
    values = fn(ctx, quantity.options)
    return {c: float(values[c]) for c in quantity.columns}
