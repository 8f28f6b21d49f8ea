"""
The paper's figures from a recording: pose (Figs. 18-19), leg forces (Fig. 13), motor speeds.

:func:`plot_recording` reads a rosbag2/MCAP recording (:mod:`vibrobot_ros.recording.reader`)
and writes PNGs (matplotlib ``Figure`` objects with the Agg canvas: no
display, no pyplot state, safe in any thread).  Times are header stamps
(simulation time on this platform).

A recording is cut into *blocks* where the motors run (:func:`motion_blocks`,
from /joint_states): the board runs one block of a program at a time and
brings the motors to rest between blocks.  A block's *steady part* is where
its reference motor (the first of D, E, F that runs, as on the board) turns
at the block's speed, past the synchronous start and the spin-up.

- ``odometry.png`` from ``/odom``, after Figs. 18-19 (Sec. 8): x(t), y(t)
  [µm] and psi(t) [mrad] over the whole run (left) and, right, a zoom of
  :data:`ZOOM_REVOLUTIONS` revolutions of the steady part of the block with
  the finest step (Fig. 18(c): x in the translation with the smallest step
  per revolution, part (iii) of Sec. 8; Fig. 19(b): psi in the finest
  rotation), with time from the start of the zoom.  At the demo's 500 Hz a
  revolution (~6 ms) holds about three samples; the samples where the
  platform is at rest (the flat regions of Sec. 5, twist exactly zero) are
  marked, and the staircase through them is the platform's step.
- ``path_xy.png`` from ``/odom``: the achieved path in the x-y plane, and the
  planned one (straight lines through the waypoints, when given).
- ``leg_forces.png`` from ``/leg_forces``, after Fig. 13: the friction force
  on legs A, B and C (x, y in base_link, magnitude, and the Coulomb level
  mu N) and the normal forces over one revolution of the reference motor.
  The steady motion repeats every revolution (the board's phase lock holds
  the motors' phases together), so the samples of a block's steady part are
  *folded* by the reference motor's angle from /joint_states: a 100 Hz topic
  gives under one sample per revolution but hundreds over one revolution's
  phase (:func:`fold_by_phase`).  One panel column per kind of motion
  (translation, rotation): its longest block.  Without /joint_states (or too
  few steady samples) the forces are drawn over time instead.
- ``motor_speeds.png`` from ``/joint_states``: motors D, E, F [rpm].

A topic missing from the recording skips its figures with a message; a
path that is not a recording is a :class:`~vibrobot_ros.recording.reader.
RecordingError`.  Nothing is created before the recording has been read.
"""

import math
import os

import numpy as np

from ..recording import reader

__all__ = ['FOLD_MIN_SAMPLES', 'ZOOM_REVOLUTIONS', 'fold_by_phase', 'motion_blocks',
           'plot_recording', 'plot_world_paths', 'zoom_window']

#: Motor revolutions (= platform steps) in each zoom panel.
ZOOM_REVOLUTIONS = 8
#: Fewest folded samples a block needs for a leg-force panel.
FOLD_MIN_SAMPLES = 40
STOPPED_SPEED = 1.0          # rad/s: below this a motor is at rest (the board's default)
STEADY_TOLERANCE = 0.02      # relative speed band of a block's steady part
RPM = 60.0 / (2.0 * math.pi)
LEGS = ('A', 'B', 'C')
MOTORS = ('D', 'E', 'F')
DPI = 110


def _figure(cols, height):
    from matplotlib.figure import Figure
    return Figure(figsize=(11.0 if cols > 1 else 9.0, height), layout='constrained')


def _save(fig, path, description):
    """Save a PNG whose ``Description`` text chunk says what it shows (for tools and tests)."""
    fig.savefig(path, dpi=DPI, metadata={'Description': description})
    return path


def _plain(ax):
    """Tick labels without an offset or scientific notation (``+1.869e4``)."""
    ax.ticklabel_format(axis='both', style='plain', useOffset=False)


def _pattern(speeds):
    running = [w for w in speeds if abs(w) > STOPPED_SPEED]
    if len(running) == 2 and running[0] * running[1] < 0.0:
        return 'translation'
    if len(running) == 3 and (all(w > 0 for w in running) or all(w < 0 for w in running)):
        return 'rotation'
    return 'other'


def _unwrap(t, angle, speed):
    """
    Unwrap motor angles sampled coarsely: each increment is the one nearest speed x dt.

    At 10,000 rpm a 500 Hz topic advances 2.1 rad per sample, and a dropped
    sample 4.2 rad: more than pi, where ``numpy.unwrap`` would count a
    revolution backwards.
    """
    out = np.empty(len(angle))
    if not len(angle):
        return out
    out[0] = angle[0]
    predicted = 0.5 * (speed[1:] + speed[:-1]) * np.diff(t)
    delta = np.diff(angle) - predicted
    delta = predicted + (delta + math.pi) % (2.0 * math.pi) - math.pi
    out[1:] = angle[0] + np.cumsum(delta)
    return out


def motion_blocks(joints):
    """
    Return the blocks of a /joint_states recording: one dict per interval of motion.

    Keys: ``index`` (1-based), ``t0``, ``t1`` (first and last moving sample
    [s]), ``ref`` (0-2, the reference motor: the first of D, E, F that
    turns), ``kind`` ('translation', 'rotation' or 'other', from the senses
    of the steady speeds), ``omega`` (the steady speed of the reference
    motor [rad/s], signed), ``steady`` ((t0, t1) of the longest stretch
    within :data:`STEADY_TOLERANCE` of it) and ``revolutions`` (of the
    reference motor in the steady part, from its angle).
    """
    t, w, pos = joints['t'], joints['velocity'], joints['position']
    if len(t) < 3:
        return []
    moving = np.nan_to_num(np.abs(w)).max(axis=1) > STOPPED_SPEED
    edges = np.flatnonzero(np.diff(np.r_[0, moving.astype(int), 0]))
    blocks = []
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a < 3:
            continue
        ws = np.nan_to_num(w[a:b])
        ref = int(np.argmax(np.abs(ws).max(axis=0) > STOPPED_SPEED))
        speed = np.abs(ws[:, ref])
        top = speed >= 0.9 * speed.max()
        omega = float(np.median(ws[top, ref]))
        inside = np.abs(speed - abs(omega)) <= STEADY_TOLERANCE * abs(omega)
        runs = np.flatnonzero(np.diff(np.r_[0, inside.astype(int), 0]))
        lo, hi = max(zip(runs[::2], runs[1::2]), key=lambda r: r[1] - r[0])
        angle = _unwrap(t[a:b], np.nan_to_num(pos[a:b, ref]), ws[:, ref])
        blocks.append({
            'index': len(blocks) + 1, 't0': float(t[a]), 't1': float(t[b - 1]), 'ref': ref,
            'kind': _pattern(np.median(ws[top], axis=0)), 'omega': omega,
            'steady': (float(t[a + lo]), float(t[a + hi - 1])),
            'revolutions': abs(float(angle[hi - 1] - angle[lo])) / (2.0 * math.pi),
            '_angle': (t[a:b], angle),
        })
    return blocks


def _phase_at(block, times):
    """
    Angle of the block's reference motor at ``times`` [rad, unwrapped].

    A time with a /joint_states sample of its own (the simulator publishes
    /leg_forces on a subset of its publish ticks) takes that sample's angle;
    others are interpolated.
    """
    bt, angle = block['_angle']
    out = np.interp(times, bt, angle)
    k = np.clip(np.searchsorted(bt, times), 0, len(bt) - 1)
    same = np.abs(bt[k] - times) <= 1e-9
    out[same] = angle[k[same]]
    return out


def fold_by_phase(block, times):
    """
    Return ``(mask, phase)``: the ``times`` inside the block's steady part and their phase.

    ``phase`` [rad, 0..2 pi) is the reference motor's angle there, counted in
    the motor's own sense of rotation (so a revolution always runs from 0 to
    2 pi), interpolated from /joint_states.
    """
    times = np.asarray(times, dtype=float)
    t0, t1 = block['steady']
    mask = (times >= t0) & (times <= t1)
    sense = 1.0 if block['omega'] >= 0 else -1.0
    phase = np.mod(sense * _phase_at(block, times[mask]), 2.0 * math.pi)
    return mask, phase


def _step_per_revolution(block, odom, key):
    """Net change of odom ``key`` per revolution over the block's steady part, or nan."""
    t0, t1 = block['steady']
    sel = (odom['t'] >= t0) & (odom['t'] <= t1)
    if np.count_nonzero(sel) < 2 or block['revolutions'] <= 0:
        return math.nan
    if key == 'xy':
        dx = odom['x'][sel][-1] - odom['x'][sel][0]
        dy = odom['y'][sel][-1] - odom['y'][sel][0]
        return math.hypot(dx, dy) / block['revolutions']
    return (odom[key][sel][-1] - odom[key][sel][0]) / block['revolutions']


def zoom_window(blocks, odom, kind):
    """
    Return ``(block, t0, t1)`` of the zoom for ``kind``, or None.

    The block of ``kind`` ('translation' or 'rotation') with the finest step
    per revolution (Fig. 18(c) zooms on part (iii) of the path, the finest
    step), and :data:`ZOOM_REVOLUTIONS` of its reference motor's revolutions
    from the middle of its steady part (all of it when shorter).
    """
    key = 'xy' if kind == 'translation' else 'psi'
    candidates = []
    for b in blocks:
        if b['kind'] != kind or b['revolutions'] < 1.0:
            continue
        step = abs(_step_per_revolution(b, odom, key))
        if math.isfinite(step) and step > 0.0:
            candidates.append((step, b))
    if not candidates:
        return None
    _, block = min(candidates, key=lambda c: c[0])
    s0, s1 = block['steady']
    period = 2.0 * math.pi / abs(block['omega'])
    span = min(ZOOM_REVOLUTIONS * period, s1 - s0)
    t0 = max(s0, 0.5 * (s0 + s1) - 0.5 * span)
    return block, t0, min(s1, t0 + span)


def _at_rest(odom, leg_radius=0.03):
    """Return the samples where the platform is at rest: its twist exactly zero."""
    speed = np.hypot(odom['vx'], odom['vy']) + np.abs(odom['wz']) * leg_radius
    return speed <= 1e-12


def _plot_zoom(ax, odom, values, unit, zoom, name, ref):
    """Draw one zoom panel; return a line that describes it."""
    block, t0, t1 = zoom
    sel = (odom['t'] >= t0) & (odom['t'] <= t1)
    ts = (odom['t'][sel] - t0) * 1e3
    vs = values[sel]
    ax.plot(ts, vs, '.-', color='C0', lw=0.8, ms=4, label=f'{name}, every sample')
    rest = _at_rest(odom)[sel]
    if rest.any():
        ax.plot(ts[rest], vs[rest], 's', color='C3', ms=5, label='at rest (stuck)')
        ax.step(ts[rest], vs[rest], where='post', color='C3', lw=1.0, alpha=0.6)
    scale = 1e6 if unit == 'µm' else 1e3
    key = {'x': 'xy', 'y': 'xy', 'psi': 'psi'}[name]
    step = _step_per_revolution(block, odom, key) * scale
    ax.set_title(f'zoom ({ref}): block {block["index"]}, {block["kind"]} at '
                 f'{abs(block["omega"]) * RPM:.0f} rpm\n{abs(step):.4g} {unit} per revolution '
                 "(the steady part's mean)", fontsize=9)
    ax.set_ylabel(f'{name} [{unit}]')
    ax.set_xlabel(f'time from {t0:.4f} s [ms]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=7)
    _plain(ax)
    return (f'zoom {name}: block {block["index"]} ({block["kind"]}), {np.count_nonzero(sel)} '
            f'samples, {np.count_nonzero(rest)} at rest, from t = {t0:.6f} s to {t1:.6f} s, '
            f'{abs(step):.6g} {unit} per revolution')


def _plot_odometry(odom, blocks, waypoints, out_dir):
    t = odom['t']
    series = [('x', odom['x'] * 1e6, 'µm', 'translation', 'Fig. 18'),
              ('y', odom['y'] * 1e6, 'µm', 'translation', None),
              ('psi', odom['psi'] * 1e3, 'mrad', 'rotation', 'Fig. 19')]
    zooms = {kind: zoom_window(blocks, odom, kind) for kind in ('translation', 'rotation')}
    fig = _figure(2, 10.0)
    axes = fig.subplots(3, 2, gridspec_kw={'width_ratios': [1.7, 1.0]})
    described = []
    for row, (name, values, unit, kind, ref) in enumerate(series):
        left, right = axes[row]
        left.plot(t, values, color='C0', lw=1.0, label=name)
        left.set_ylabel(f'{name} [{unit}]')
        left.grid(True, alpha=0.3)
        left.set_title(f'{name}(t)' + (f' (after {ref}(a))' if ref else ''), fontsize=10)
        _plain(left)
        zoom = zooms[kind]
        if zoom is None:
            why = ('no block of that kind in the recording' if not blocks
                   else f'no {kind} block with a steady part')
            right.text(0.5, 0.5, f'no zoom of {name}:\n{why}', ha='center', va='center',
                       transform=right.transAxes, fontsize=9)
            right.set_axis_off()
            described.append(f'zoom {name}: none ({why})')
            continue
        _, z0, z1 = zoom
        left.axvspan(z0, z1, color='C1', alpha=0.4, label='zoom')
        left.axvline(0.5 * (z0 + z1), color='C1', lw=0.8, ls=':')
        left.legend(loc='best', fontsize=8)
        letter = {'x': 'c', 'psi': 'b'}.get(name)
        described.append(_plot_zoom(right, odom, values, unit, zoom, name,
                                    f'{ref}({letter})' if ref else 'as the x zoom'))
    axes[-1][0].set_xlabel('time t [s]')
    fig.suptitle(f'Platform pose from /odom ({len(t)} samples, {t[-1] - t[0]:.3f} s of '
                 f'simulation time, {len(blocks)} motor blocks)')
    paths = [_save(fig, os.path.join(out_dir, 'odometry.png'), '; '.join(described))]

    fig = _figure(1, 6.5)
    ax = fig.subplots()
    ax.plot(odom['x'] * 1e6, odom['y'] * 1e6, color='C0', lw=1.5, label='achieved (/odom)')
    start = (odom['x'][0], odom['y'][0])
    if waypoints:
        xs = [start[0]] + [p[0] for p in waypoints]
        ys = [start[1]] + [p[1] for p in waypoints]
        ax.plot(np.array(xs) * 1e6, np.array(ys) * 1e6, '--', color='0.4', lw=1.0,
                label='planned (straight segments)')
        ax.plot(np.array(xs[1:]) * 1e6, np.array(ys[1:]) * 1e6, 'D', color='C1', ms=6,
                mfc='none', label='waypoints (segment targets)')
        for i, (x, y) in enumerate(zip(xs[1:], ys[1:]), start=1):
            ax.annotate(f'{i}', (x * 1e6, y * 1e6), textcoords='offset points',
                        xytext=(6, 6 + 10 * (i % 2)), fontsize=8, color='C1')
    ax.plot(start[0] * 1e6, start[1] * 1e6, 'o', color='C2', label='start')
    ax.plot(odom['x'][-1] * 1e6, odom['y'][-1] * 1e6, 's', color='C3', label='end')
    ax.set_xlabel('x [µm]')
    ax.set_ylabel('y [µm]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    _plain(ax)
    note = '' if waypoints else ' (no planned path given)'
    ax.set_title(f'Path of the platform in the x-y plane (as Fig. 14(d)){note}', fontsize=10)
    paths.append(_save(fig, os.path.join(out_dir, 'path_xy.png'),
                       f'achieved: {len(odom["t"])} samples; planned: '
                       + (f'{len(waypoints)} waypoints' if waypoints else 'none')))
    return paths


def _fold_columns(legs, blocks):
    """Blocks for the folded leg-force panels: the longest of each kind with enough samples."""
    chosen = {}
    for b in blocks:
        mask, _ = fold_by_phase(b, legs['t'])
        n = int(np.count_nonzero(mask))
        if n >= FOLD_MIN_SAMPLES and b['kind'] in ('translation', 'rotation') and \
                n > chosen.get(b['kind'], (0, None))[0]:
            chosen[b['kind']] = (n, b)
    return [chosen[k][1] for k in ('translation', 'rotation') if k in chosen]


def _plot_leg_forces(legs, mu, blocks, out_dir):
    columns = _fold_columns(legs, blocks)
    if not columns:
        return _plot_leg_forces_over_time(legs, mu, blocks, out_dir)
    fig = _figure(len(columns), 10.5)
    axes = fig.subplots(4, len(columns), sharex=True, squeeze=False)
    total, described = 0, []
    for col, block in enumerate(columns):
        mask, phase = fold_by_phase(block, legs['t'])
        total += len(phase)
        described.append(f'folded: block {block["index"]} ({block["kind"]}), {len(phase)} '
                         f'samples from {block["revolutions"]:.0f} revolutions')
        order = np.argsort(phase)
        deg = np.degrees(phase[order])
        friction = legs['friction'][mask][order] * 1e3
        normal = legs['normal'][mask][order]
        sliding = legs['sliding'][mask][order]
        for k, leg in enumerate(LEGS):
            ax = axes[k][col]
            fx, fy = friction[:, k, 0], friction[:, k, 1]
            ax.plot(deg, fx, '.', ms=3, color='tab:blue', label=f'f_{leg.lower()}x')
            ax.plot(deg, fy, '.', ms=3, color='tab:red', label=f'f_{leg.lower()}y')
            ax.plot(deg, np.hypot(fx, fy), '.', ms=3, color='k', label=f'|f_{leg.lower()}|')
            if mu is not None:
                ax.plot(deg, mu * normal[:, k] * 1e3, '-', color='0.5', lw=1.0,
                        label=f'μ N_{leg} (Coulomb level)')
            slide = sliding[:, k]
            if slide.any():
                ax.plot(deg[slide], np.full(np.count_nonzero(slide), ax.get_ylim()[0]), '|',
                        color='C2', ms=6, label='sliding')
            ax.set_ylabel(f'leg {leg} friction [mN]')
            ax.grid(True, alpha=0.3)
            ax.legend(loc='upper right', fontsize=7, ncol=3, framealpha=0.8)
            if k == 0:
                ax.set_title(
                    f'block {block["index"]}: {block["kind"]} at '
                    f'{abs(block["omega"]) * RPM:.0f} rpm, {len(phase)} samples from '
                    f'{block["revolutions"]:.0f} revolutions', fontsize=9)
        ax = axes[3][col]
        for k, leg in enumerate(LEGS):
            ax.plot(deg, normal[:, k], '.', ms=3, label=f'N_{leg}')
        ax.set_ylabel('normal force [N]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=7, ncol=3, framealpha=0.8)
        ax.set_xlabel(f'angle of motor {MOTORS[block["ref"]]} in its sense of rotation [deg]')
        ax.set_xlim(0.0, 360.0)
        ax.set_xticks(np.arange(0, 361, 60))
    fig.suptitle('Leg forces over one revolution (after Fig. 13), /leg_forces in base_link\n'
                 'the steady part of each block folded by the angle of its reference motor '
                 f'(/joint_states): {total} of {len(legs["t"])} samples', fontsize=10)
    return [_save(fig, os.path.join(out_dir, 'leg_forces.png'), '; '.join(described))]


def _plot_leg_forces_over_time(legs, mu, blocks, out_dir):
    t = legs['t']
    rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else float('nan')
    fig = _figure(1, 10.0)
    axes = fig.subplots(4, 1, sharex=True)
    for k, leg in enumerate(LEGS):
        ax = axes[k]
        f = legs['friction'][:, k, :] * 1e3
        ax.plot(t, np.hypot(f[:, 0], f[:, 1]), '.', ms=2, color='k', label=f'|f_{leg.lower()}|')
        if mu is not None:
            ax.plot(t, mu * legs['normal'][:, k] * 1e3, '.', ms=2, color='0.5',
                    label=f'μ N_{leg}')
        ax.set_ylabel(f'leg {leg} friction [mN]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=7)
    for k, leg in enumerate(LEGS):
        axes[3].plot(t, legs['normal'][:, k], '.', ms=2, label=f'N_{leg}')
    axes[3].set_ylabel('normal force [N]')
    axes[3].set_xlabel('time t [s]')
    axes[3].legend(loc='upper right', fontsize=7)
    why = ('no /joint_states to fold by' if blocks is None
           else f'no steady block with {FOLD_MIN_SAMPLES} samples to fold by the motor angle')
    fig.suptitle(f'Leg forces from /leg_forces over time ({len(t)} samples at {rate:.0f} Hz; '
                 f'{why})', fontsize=10)
    return [_save(fig, os.path.join(out_dir, 'leg_forces.png'), f'over time: {why}')]


def _plot_motor_speeds(joints, blocks, out_dir):
    t = joints['t']
    fig = _figure(1, 5.0)
    ax = fig.subplots()
    for k, name in enumerate(joints['names']):
        ax.plot(t, joints['velocity'][:, k] * RPM, lw=1.0, label=name)
    for b in blocks:
        ax.axvspan(*b['steady'], color='0.85', zorder=0,
                   label='steady part of a block' if b['index'] == 1 else None)
    ax.set_xlabel('time t [s]')
    ax.set_ylabel('motor speed [rpm]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    _plain(ax)
    ax.set_title(f'Motor speeds from /joint_states ({len(t)} samples, {len(blocks)} blocks)')
    return [_save(fig, os.path.join(out_dir, 'motor_speeds.png'),
                  f'{len(t)} samples, {len(blocks)} blocks')]


def _default_mu():
    try:
        from ..params import load_params
        return load_params().platform.mu
    except Exception:  # noqa: BLE001 -- the Coulomb line is optional
        return None


def plot_recording(recording_dir, out_dir=None, mu=None, log=print, waypoints=None):
    """
    Write the PNGs of a recording into ``out_dir``; return the paths written.

    ``recording_dir``: a rosbag2 directory (or one .mcap file), else
    :class:`~vibrobot_ros.recording.reader.RecordingError`; ``out_dir``
    (created only when there is something to plot) defaults to
    ``<recording>/plots``; ``mu``: the friction coefficient of the Coulomb
    level (default: the shipped config/platform.yaml); ``waypoints``: world
    poses (x, y, psi) the path was planned through (segment targets), drawn
    in path_xy.png.  A topic the recording lacks skips its figures, saying so
    through ``log`` (a print-like callable, or None).
    """
    recording_dir = os.fspath(recording_dir)
    if out_dir is None:
        base = (recording_dir if os.path.isdir(recording_dir)
                else os.path.dirname(os.path.abspath(recording_dir)))
        out_dir = os.path.join(base, 'plots')
    reader.mcap_files(recording_dir)  # a clear error for a path that is no recording
    say = log or (lambda *a, **k: None)
    joints = reader.joint_state_arrays(recording_dir)
    odom = reader.odom_arrays(recording_dir)
    legs = reader.leg_force_arrays(recording_dir)
    if odom is None and legs is None and joints is None:
        return []
    os.makedirs(out_dir, exist_ok=True)
    blocks = motion_blocks(joints) if joints is not None else []
    paths = []
    if odom is None:
        say('vibrobot plot: no /odom in the recording: skipping odometry.png, path_xy.png')
    else:
        paths += _plot_odometry(odom, blocks, waypoints, out_dir)
    if legs is None:
        say('vibrobot plot: no /leg_forces in the recording: skipping leg_forces.png')
    else:
        mu = _default_mu() if mu is None else mu
        if joints is None:
            paths += _plot_leg_forces_over_time(legs, mu, None, out_dir)
        else:
            paths += _plot_leg_forces(legs, mu, blocks, out_dir)
    if joints is None:
        say('vibrobot plot: no /joint_states in the recording: skipping motor_speeds.png')
    else:
        paths += _plot_motor_speeds(joints, blocks, out_dir)
    return paths


def plot_world_paths(recording_dir, out_path, names, waypoints=None, world=None):
    """
    Write the x-y plot of several platforms of one recording (``vibrobot demo --world``).

    ``names``: the platforms' namespaces (their ``/<name>/odom`` in the recording);
    ``waypoints``: ``{name: [(x, y, psi), ...]}`` segment targets in the world frame;
    ``world``: the :class:`~vibrobot_ros.world.WorldConfig` (the table and the bases).
    Left, the table: the workspace rectangle and each base at its start (outline) and its
    end (filled); right, one panel per platform: its path from /odom relative to its
    start [µm], with the planned straight segments through the waypoints.  A platform
    without odom in the recording is said so in its panel.  Returns the path written.
    """
    from ..world import base_polygon
    odoms = {name: reader.odom_arrays(recording_dir, f'/{name}/odom') for name in names}
    specs = {p.name: p for p in world.platforms} if world is not None else {}
    fig = _figure(2, 3.2 * max(2, len(names)))
    grid = fig.add_gridspec(len(names), 2, width_ratios=[1.2, 1.0])
    table = fig.add_subplot(grid[:, 0])
    described = []
    if world is not None and world.workspace is not None:
        (x0, x1), (y0, y1) = world.workspace
        table.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color='0.3', lw=1.0,
                   label='workspace')
    for i, name in enumerate(names):
        colour = f'C{i}'
        odom = odoms[name]
        ax = fig.add_subplot(grid[i, 1])
        if odom is None:
            ax.text(0.5, 0.5, f'{name}: no /{name}/odom in the recording', ha='center',
                    va='center', transform=ax.transAxes, fontsize=9)
            ax.set_axis_off()
            described.append(f'{name}: no odom')
            continue
        x, y = odom['x'], odom['y']
        start = (x[0], y[0], odom['psi'][0])
        end = (x[-1], y[-1], odom['psi'][-1])
        ax.plot((x - start[0]) * 1e6, (y - start[1]) * 1e6, color=colour, lw=1.5,
                label=f'{name} achieved')
        targets = (waypoints or {}).get(name) or []
        if targets:
            xs = [start[0]] + [p[0] for p in targets]
            ys = [start[1]] + [p[1] for p in targets]
            ax.plot((np.array(xs) - start[0]) * 1e6, (np.array(ys) - start[1]) * 1e6, '--',
                    color='0.4', lw=1.0, label='planned')
            ax.plot((np.array(xs[1:]) - start[0]) * 1e6, (np.array(ys[1:]) - start[1]) * 1e6,
                    'D', color='0.4', ms=5, mfc='none')
        ax.set_xlabel('x - x0 [µm]')
        ax.set_ylabel('y - y0 [µm]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
        _plain(ax)
        ax.set_title(f'/{name}: path from its start ({x[0]:.3f}, {y[0]:.3f}) m', fontsize=10)
        spec = specs.get(name)
        if spec is not None:
            for pose, fill in ((start, False), (end, True)):
                poly = base_polygon(spec.params.platform, pose)
                table.fill(poly[:, 0], poly[:, 1], facecolor=colour if fill else 'none',
                           edgecolor=colour, alpha=0.35 if fill else 1.0,
                           label=f'{name} ({"end" if fill else "start"})')
        table.plot(x, y, color=colour, lw=2.0)
        described.append(f'{name}: {len(x)} samples, moved '
                         f'{math.hypot(end[0] - start[0], end[1] - start[1]) * 1e6:.1f} µm')
    table.set_xlabel('x [m]')
    table.set_ylabel('y [m]')
    table.set_aspect('equal', adjustable='datalim')
    table.grid(True, alpha=0.3)
    table.legend(loc='best', fontsize=7)
    table.set_title('The table: bases at the start (outline) and the end (filled)', fontsize=10)
    fig.suptitle(f'{len(names)} platforms in one world (paths from /<name>/odom)')
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    return _save(fig, out_path, '; '.join(described))
