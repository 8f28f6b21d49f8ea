"""
The paper's figures from a recording: pose (Figs. 18-19), leg forces (Fig. 13), motor speeds.

:func:`plot_recording` reads a rosbag2/MCAP recording (:mod:`vibrobot_ros.recording.reader`)
and writes PNGs (matplotlib ``Figure`` objects with the Agg canvas: no
display, no pyplot state, safe in any thread):

- ``odometry.png`` from ``/odom``, after Figs. 18-19 (Sec. 8): x(t), y(t)
  [um] and psi(t) [mrad] over the whole run (left) and, right, a zoom of
  :data:`ZOOM_STEPS` motor revolutions around the middle of each
  coordinate's travel, where single steps show (Fig. 18(c): 0.5 um steps;
  Fig. 19(b): 0.2 mrad); the zoomed span is shaded on the left;
- ``path_xy.png`` from ``/odom``: the path in the x-y plane (as Fig. 14(d));
- ``leg_forces.png`` from ``/leg_forces``, after Fig. 13: the friction force
  on legs A, B and C (x and y in base_link and its magnitude, with the
  Coulomb level mu N of the parameters' mu), and the normal forces [N], over
  the run and (right) over the first :data:`ZOOM_STEPS` revolutions from the
  first friction force, as Fig. 13 shows them -- where the topic's rate gives
  at least 8 samples per revolution (the simulator's default 100 Hz does
  not at ~170 rev/s: the panel then says to raise ``leg_forces_rate_hz``);
- ``motor_speeds.png`` from ``/joint_states``: motors D, E, F [rpm].

The time axis is the header stamp (simulation time).  The revolution
period for the zoom comes from the fastest recorded motor speed, or 10,000
rpm (the nominal speed, Table 1) without /joint_states.  A topic missing
from the recording skips its figures with a message, never an error.
"""

import math
import os

import numpy as np

from ..recording import reader

__all__ = ['ZOOM_STEPS', 'plot_recording', 'zoom_window']

#: Motor revolutions (= platform steps) in each zoom panel.
ZOOM_STEPS = 6
NOMINAL_RPM = 10000.0       # Table 1: the period of the zoom without /joint_states
RPM = 60.0 / (2.0 * math.pi)
LEGS = ('A', 'B', 'C')
DPI = 110


def _figure(rows, cols, height):
    from matplotlib.figure import Figure
    return Figure(figsize=(11.0 if cols > 1 else 9.0, height), layout='constrained')


def _save(fig, path):
    fig.savefig(path, dpi=DPI)
    return path


def zoom_window(t, c, period):
    """
    Return ``(t0, t1)``: ``ZOOM_STEPS`` periods around the middle of ``c``'s travel.

    The middle is the first time ``|c - c[0]|`` reaches half its maximum (the
    coordinate's steps are there when it moves at all); the window is widened
    to hold at least 8 samples.  Returns None when ``c`` never moves (span
    below 1e-12 of its unit).
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(c, dtype=float)
    if len(t) < 2:
        return None
    travel = np.abs(c - c[0])
    if not np.max(travel) > 1e-12:
        return None
    i = int(np.argmax(travel >= 0.5 * np.max(travel)))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else period
    half = max(0.5 * ZOOM_STEPS * period, 4.0 * dt)
    t0 = max(t[0], t[i] - half)
    t1 = min(t[-1], t0 + 2.0 * half)
    return t0, t1


def _period(joints):
    if joints is not None:
        speeds = np.abs(joints['velocity'])
        if speeds.size and np.isfinite(speeds).any():
            fastest = np.nanmax(speeds, axis=1)
            moving = fastest[fastest > 1.0]
            if moving.size:
                return 2.0 * math.pi / float(np.median(moving))
    return 60.0 / NOMINAL_RPM


def _plot_odometry(odom, period, out_dir):
    t = odom['t']
    series = [('x', odom['x'] * 1e6, 'x [um]', 'Fig. 18'),
              ('y', odom['y'] * 1e6, 'y [um]', None),
              ('psi', odom['psi'] * 1e3, 'psi [mrad]', 'Fig. 19')]
    fig = _figure(3, 2, 9.0)
    axes = fig.subplots(3, 2, gridspec_kw={'width_ratios': [2.2, 1.0]})
    for row, (name, values, label, ref) in enumerate(series):
        left, right = axes[row]
        left.plot(t, values, color='C0', lw=1.0, label=name)
        left.set_ylabel(label)
        left.grid(True, alpha=0.3)
        title = f'{name}(t)' + (f' (after {ref}a)' if ref else '')
        left.set_title(title)
        window = zoom_window(t, values, period)
        if window is None:
            right.text(0.5, 0.5, f'{name} does not change', ha='center', va='center',
                       transform=right.transAxes)
            right.set_axis_off()
            continue
        t0, t1 = window
        left.axvspan(t0, t1, color='C1', alpha=0.25, label='zoom')
        sel = (t >= t0) & (t <= t1)
        right.plot(t[sel] * 1e3, values[sel], '.-', color='C1', lw=1.0, ms=3,
                   label=f'{name} (samples)')
        right.set_ylabel(label)
        right.grid(True, alpha=0.3)
        unit = label.split('[')[1].rstrip(']')
        title = 'zoom: single steps'
        if np.count_nonzero(sel) >= 3:  # mean step: the trend over the window x period
            step = np.polyfit(t[sel] - t0, values[sel], 1)[0] * period
            title += f', {step:+.3g} {unit}/rev'
        right.set_title(title + (f' ({ref}{"c" if name == "x" else "b"})' if ref else ''),
                        fontsize=10)
        right.legend(loc='best', fontsize=8)
        left.legend(loc='best', fontsize=8)
    axes[-1][0].set_xlabel('time t [s]')
    axes[-1][1].set_xlabel('time t [ms]')
    fig.suptitle(f'Platform pose from /odom ({len(t)} samples, '
                 f'{t[-1] - t[0]:.3f} s; zoom: {ZOOM_STEPS} revolutions of '
                 f'{period * 1e3:.2f} ms)')
    paths = [_save(fig, os.path.join(out_dir, 'odometry.png'))]

    fig = _figure(1, 1, 6.5)
    ax = fig.subplots()
    ax.plot(odom['x'] * 1e6, odom['y'] * 1e6, color='C0', lw=1.0, label='path')
    ax.plot(odom['x'][0] * 1e6, odom['y'][0] * 1e6, 'o', color='C2', label='start')
    ax.plot(odom['x'][-1] * 1e6, odom['y'][-1] * 1e6, 's', color='C3', label='end')
    ax.set_xlabel('x [um]')
    ax.set_ylabel('y [um]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best')
    ax.set_title('Path of the platform in the x-y plane (/odom; as Fig. 14(d))')
    paths.append(_save(fig, os.path.join(out_dir, 'path_xy.png')))
    return paths


def _plot_leg_forces(legs, mu, period, out_dir):
    t = legs['t']
    rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else float('nan')
    per_rev = rate * period
    # Fig. 13 shows the first cycles: zoom on ZOOM_STEPS revolutions from the first
    # friction force, if the topic resolves a revolution at all.
    magnitude = np.hypot(legs['friction'][..., 0], legs['friction'][..., 1]).max(axis=1)
    onset = int(np.argmax(magnitude > 0.05 * magnitude.max())) if magnitude.max() > 0 else 0
    zoom = None
    if per_rev >= 8.0:
        t0 = t[max(onset - 1, 0)]
        zoom = (t >= t0) & (t <= t0 + ZOOM_STEPS * period)
    fig = _figure(4, 2, 10.5)
    axes = fig.subplots(4, 2, sharex='col', gridspec_kw={'width_ratios': [2.2, 1.0]})
    for col, sel in ((0, np.ones(len(t), dtype=bool)), (1, zoom)):
        if sel is None:
            ax = axes[0][1]
            ax.text(0.5, 0.5, f'/leg_forces at {rate:.0f} Hz: {per_rev:.1f} samples per\n'
                    f'revolution, too few for single cycles\n(Fig. 13); raise the '
                    "simulator's\nleg_forces_rate_hz", ha='center', va='center',
                    transform=ax.transAxes, fontsize=9)
            for row in range(4):
                axes[row][1].set_axis_off()
            continue
        style = dict(marker='.', ms=2, lw=0.0) if col == 0 else dict(marker='.', ms=3, lw=1.0)
        ts = t[sel] if col == 0 else (t[sel] - t[sel][0]) * 1e3
        for k, leg in enumerate(LEGS):
            ax = axes[k][col]
            fx, fy = legs['friction'][sel, k, 0], legs['friction'][sel, k, 1]
            ax.plot(ts, fx, label=f'F_{leg},x', **style)
            ax.plot(ts, fy, label=f'F_{leg},y', **style)
            ax.plot(ts, np.hypot(fx, fy), color='k', label=f'|F_{leg}|', **style)
            if mu is not None:
                coulomb = (dict(ls='none', marker='_', ms=4) if col == 0
                           else dict(ls='--', lw=1.0))
                ax.plot(ts, mu * legs['normal'][sel, k], color='C3',
                        label=f'mu N_{leg} (mu = {mu:g})', **coulomb)
            ax.set_ylabel(f'friction on {leg} [N]')
            where = ' (base_link)' if col == 0 else ', first cycles'
            ax.set_title(f'Friction force on leg {leg}{where}', fontsize=10)
            ax.grid(True, alpha=0.3)
            if col == 0:
                ax.legend(loc='upper right', fontsize=7, ncol=4, framealpha=0.8)
        ax = axes[3][col]
        for k, leg in enumerate(LEGS):
            ax.plot(ts, legs['normal'][sel, k], label=f'N_{leg}', **style)
        ax.set_ylabel('normal force [N]')
        ax.set_title('Normal forces on legs A, B, C', fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=7, ncol=3, framealpha=0.8)
    axes[3][0].set_xlabel('time t [s]')
    axes[3][1].set_xlabel('time from the first friction force [ms]')
    fig.suptitle(f'Leg forces from /leg_forces (after Fig. 13; {len(t)} samples at '
                 f'{rate:.0f} Hz, {per_rev:.1f} per revolution)')
    return [_save(fig, os.path.join(out_dir, 'leg_forces.png'))]


def _plot_motor_speeds(joints, out_dir):
    t = joints['t']
    fig = _figure(1, 1, 5.0)
    ax = fig.subplots()
    for k, name in enumerate(joints['names']):
        ax.plot(t, joints['velocity'][:, k] * RPM, lw=1.0, label=name)
    ax.set_xlabel('time t [s]')
    ax.set_ylabel('motor speed [rpm]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best')
    ax.set_title(f'Motor speeds from /joint_states ({len(t)} samples)')
    return [_save(fig, os.path.join(out_dir, 'motor_speeds.png'))]


def _default_mu():
    try:
        from ..params import load_params
        return load_params().platform.mu
    except Exception:  # noqa: BLE001 -- the Coulomb line is optional
        return None


def plot_recording(recording_dir, out_dir=None, mu=None, log=print):
    """
    Write the PNGs of a recording into ``out_dir``; return the paths written.

    ``recording_dir``: a rosbag2 directory (or one .mcap file); ``out_dir``
    (created if missing) defaults to ``<recording>/plots``; ``mu``: the
    friction coefficient of the Coulomb level in the leg-force plot (default:
    the shipped config/platform.yaml).  A topic the recording lacks skips its
    figures, saying so through ``log`` (a print-like callable, or None).
    """
    recording_dir = os.fspath(recording_dir)
    if out_dir is None:
        base = (recording_dir if os.path.isdir(recording_dir)
                else os.path.dirname(os.path.abspath(recording_dir)))
        out_dir = os.path.join(base, 'plots')
    reader.mcap_files(recording_dir)  # a clear error for a path that is no recording
    os.makedirs(out_dir, exist_ok=True)
    say = log or (lambda *a, **k: None)
    paths = []

    joints = reader.joint_state_arrays(recording_dir)
    odom = reader.odom_arrays(recording_dir)
    if odom is None:
        say('vibrobot plot: no /odom in the recording: skipping odometry.png, path_xy.png')
    else:
        paths += _plot_odometry(odom, _period(joints), out_dir)
    legs = reader.leg_force_arrays(recording_dir)
    if legs is None:
        say('vibrobot plot: no /leg_forces in the recording: skipping leg_forces.png')
    else:
        mu = _default_mu() if mu is None else mu
        paths += _plot_leg_forces(legs, mu, _period(joints), out_dir)
    if joints is None:
        say('vibrobot plot: no /joint_states in the recording: skipping motor_speeds.png')
    else:
        paths += _plot_motor_speeds(joints, out_dir)
    return paths
