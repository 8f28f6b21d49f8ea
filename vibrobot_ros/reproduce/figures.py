"""
One function per reproduced figure of the paper, drawn with matplotlib (Agg).

Each ``figNN(repro, outdir)`` takes a :class:`.data.Reproduction` (the
computed data) and writes ``figNN_<name>.png`` into ``outdir``; it returns
the list of files written.  :data:`FIGURES` maps the figure ids accepted by
``vibrobot reproduce --only`` to these functions.
"""

import math
import os

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  -- after selecting the headless backend
import numpy as np  # noqa: E402

from ..analysis import rad_s_to_rpm  # noqa: E402

__all__ = ['FIGURES', 'fig02', 'fig07', 'fig12', 'fig13', 'fig14', 'fig15', 'fig16', 'fig17',
           'fig18', 'fig19']

DPI = 110
ANGLE_COLOURS = {'θ1': 'tab:green', 'γ': 'tab:olive', 'θ2': 'tab:red', 'θ3': 'tab:purple',
                 'δ': 'tab:brown', 'θ4': 'tab:blue'}


def _save(fig, outdir, name):
    path = os.path.join(outdir, name)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _shade_stuck(ax, t, stuck, label=True):
    """Shade the sample intervals where ``stuck`` is true."""
    stuck = np.asarray(stuck, dtype=bool)
    if not stuck.any():
        return
    edges = np.flatnonzero(np.diff(np.r_[0, stuck.astype(int), 0]))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color='0.9', zorder=0,
                   label='stuck' if (label and k == 0) else None)


def fig02(repro, outdir):
    """Fig. 2: forces, acceleration, velocity and displacement of the 1-DOF platform."""
    run = repro.fig02
    mdl = run.model
    t = run.t * 1e3
    stuck = run.direction == 0
    fig, ax = plt.subplots(5, 1, figsize=(8.5, 11), sharex=True)
    ax[0].plot(t, run.normal, color='k', label='f_az + f_bz = Mg − f_oz (support reactions)')
    ax[0].set_ylabel('vertical force [N]')
    ax[1].plot(t, run.actuation * 1e3, color='tab:blue', label='actuation f_oy (Eq. 1)')
    ax[1].plot(t, run.friction * 1e3, color='tab:red', ls='--', label='friction f_fr (Eq. 3)')
    signed = np.where(stuck, np.nan, run.direction * run.coulomb)
    ax[1].plot(t, signed * 1e3, color='k', lw=2.5, label='f_C sgn(ẏ) (Eq. 4)')
    ax[1].plot(t, run.coulomb * 1e3, color='0.5', lw=0.8, ls=':', label='± f_C')
    ax[1].plot(t, -run.coulomb * 1e3, color='0.5', lw=0.8, ls=':')
    ax[1].set_ylabel('horizontal force [mN]')
    ax[2].plot(t, run.acceleration, color='tab:purple', label='ÿ')
    ax[2].set_ylabel('acceleration [m/s²]')
    ax[3].plot(t, run.velocity * 1e3, color='tab:green', label='ẏ')
    ax[3].set_ylabel('velocity [mm/s]')
    ax[4].plot(t, run.position * 1e6, color='tab:orange', label='y')
    ax[4].set_ylabel('displacement [µm]')
    ax[4].set_xlabel('time [ms]')
    for k, a in enumerate(ax):
        _shade_stuck(a, t, stuck, label=(k == 1))
        a.grid(alpha=0.3)
        a.legend(loc='upper left', fontsize=8)
        a.set_title(f'({"abcde"[k]})', loc='left', fontsize=9)
    fig.suptitle(f'Fig. 2 — 1-DOF platform (Sec. 2), exact stick-slip\nM = {mdl.M * 1e3:g} g, '
                 f'm = {mdl.m * 1e3:g} g, r = {mdl.r * 1e3:g} mm, μ = {mdl.mu:g}, '
                 f'ω = {rad_s_to_rpm(mdl.omega):.0f} rpm (counterclockwise)', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig02_one_dof.png')]


def fig07(repro, outdir):
    """Fig. 7: horizontal actuation force and Coulomb level over one cycle."""
    d = repro.fig07
    deg = np.degrees(d['theta'])
    fig, ax = plt.subplots(figsize=(9, 7))
    ax.plot(deg, d['fx'] * 1e3, color='tab:blue',
            label=f'actuation f_x = √3 m r ω² sin θ, {rad_s_to_rpm(d["omega"]):.0f} rpm')
    ax.plot(deg, d['fc'] * 1e3, color='k', lw=2,
            label='Coulomb level f_c = μ[(M + 3m) g + 2 m r ω² cos θ]')
    ax.plot(deg, -d['fc'] * 1e3, color='k', lw=2, ls='--', label='−f_c')
    ax.plot(deg, d['fx_sl'] * 1e3, color='tab:cyan', ls=':',
            label=f'f_x at ω_sl = {rad_s_to_rpm(d["omega_sl"]):.1f} rpm (Eq. 15)')
    ax.plot(deg, d['fc_sl'] * 1e3, color='0.5', ls=':', label='f_c at ω_sl')
    ax.plot([math.degrees(d['theta_sl'])],
            [np.interp(d['theta_sl'], d['theta'], d['fc_sl']) * 1e3], 'o', color='tab:cyan',
            label=f'f_x touches f_c at θ = {math.degrees(d["theta_sl"]):.1f}° (Eq. 14, corrected)')
    lo, hi = ax.get_ylim()
    for name, ang in d['angles'].items():
        a = math.degrees(ang) % 360.0
        ax.axvline(a, color=ANGLE_COLOURS[name], lw=0.9, ls='-.')
        ax.text(a, hi, f' {name}', color=ANGLE_COLOURS[name], va='top', fontsize=9)
    ax.set_xlim(0, 360)
    ax.set_xticks(range(0, 361, 45))
    ax.set_xlabel('eccentric-mass angle θ [deg]')
    ax.set_ylabel('force [mN]')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='upper center', bbox_to_anchor=(0.5, -0.12), ncol=2)
    ax.set_title('Fig. 7 — Static friction limit and actuation force, pure translation '
                 '(D = −ω, F = +ω)', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig07_actuation_vs_coulomb.png')]


def _angle_lines(ax, cycle, omega, t_end, label_axis=None, scale=1e3):
    """Mark the characteristic angles of every cycle at t = (theta + 2 pi k) / omega."""
    angles = {'θ1': cycle.theta1, 'γ': cycle.gamma, 'θ2': cycle.theta2, 'θ3': cycle.theta3,
              'δ': 2.0 * math.pi - cycle.theta1, 'θ4': cycle.theta4}
    per = 2.0 * math.pi / omega
    for name, ang in angles.items():
        k = 0
        while True:
            t = (ang % (2.0 * math.pi)) / omega + k * per
            if t > t_end:
                break
            ax.axvline(t * scale, color=ANGLE_COLOURS[name], lw=0.7, ls='-.', alpha=0.8)
            if label_axis is ax and k == 0:
                height = 1.0 + 0.07 * (list(angles).index(name) % 2)
                ax.text(t * scale, height, name, color=ANGLE_COLOURS[name], fontsize=8,
                        transform=ax.get_xaxis_transform(), ha='center', va='bottom')
            k += 1


def fig12(repro, outdir):
    """Fig. 12: closed orbit at 9400 rpm with the characteristic angles marked."""
    d = repro.fig12
    tr, cyc, w = d['trace'], d['cycle'], d['omega']
    t = tr.t * 1e3
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    stuck = np.array([s == 'stuck' for s in tr.state])
    ax[0].plot(t, tr.accel[:, 0], color='tab:purple', label='a_x')
    ax[0].set_ylabel('acceleration [m/s²]')
    ax[1].plot(t, tr.twist[:, 0] * 1e3, color='tab:green', label='v_x')
    ax[1].set_ylabel('velocity [mm/s]')
    ax[2].plot(t, tr.pose[:, 0] * 1e6, color='tab:orange', label='x (simulation)')
    ax[2].axhline(cyc.forward * 1e6, color='k', ls=':', lw=0.8,
                  label=f'x_f = {cyc.forward * 1e6:.4f} µm (Eq. 25, corrected)')
    ax[2].set_ylabel('displacement [µm]')
    ax[2].set_xlabel('time [ms]')
    for k, a in enumerate(ax):
        _shade_stuck(a, t, stuck, label=(k == 0))
        _angle_lines(a, cyc, w, tr.t[-1], label_axis=ax[0])
        a.grid(alpha=0.3)
        a.legend(loc='lower left', fontsize=8)
        a.set_title(f'({"abc"[k]})', loc='left', fontsize=9)
    deg = ', '.join(f'{n} = {math.degrees(v):.1f}°' for n, v in (
        ('θ1', cyc.theta1), ('θ2', cyc.theta2), ('θ3', cyc.theta3), ('θ4', cyc.theta4)))
    fig.suptitle(f'Fig. 12 — Closed orbit, D = −9400 rpm, F = +9400 rpm\n{deg}; net step '
                 f'per cycle {np.diff(tr.cycles[:, 1]).mean() * 1e6:.2e} µm', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig12_closed_orbit.png')]


def fig13(repro, outdir):
    """Fig. 13: friction forces on legs A, B and C during the first cycle."""
    d = repro.fig13
    tr = d['trace']
    t = tr.t * 1e3
    mu = repro.platform.mu
    stuck = np.array([s == 'stuck' for s in tr.state])
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True, sharey=True)
    for j, leg in enumerate('ABC'):
        f = tr.friction[:, j, :]
        ax[j].plot(t, f[:, 0] * 1e3, color='tab:blue', label=f'f_{leg.lower()}x')
        ax[j].plot(t, f[:, 1] * 1e3, color='tab:red', label=f'f_{leg.lower()}y')
        ax[j].plot(t, np.hypot(f[:, 0], f[:, 1]) * 1e3, color='k', lw=1.5,
                   label=f'|f_{leg.lower()}|')
        ax[j].plot(t, mu * tr.normal[:, j] * 1e3, color='0.5', ls='--', label=f'μ N_{leg}')
        _shade_stuck(ax[j], t, stuck, label=(j == 0))
        ax[j].set_ylabel(f'leg {leg} friction [mN]')
        ax[j].grid(alpha=0.3)
        ax[j].legend(loc='upper left', fontsize=8, ncol=5)
    ax[2].set_xlabel('time [ms]')
    fig.suptitle('Fig. 13 — Friction forces on legs A, B and C, first cycle at 9400 rpm '
                 '(D = −ω, F = +ω; body frame)\nstuck: maximum-dissipation distribution '
                 "(not the paper's mass-spring model)", fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig13_leg_friction.png')]


def fig14(repro, outdir):
    """Fig. 14: pure translation at 120 deg, 10,218 rpm."""
    d = repro.fig14
    tr = d['trace']
    t = tr.t * 1e3
    fig = plt.figure(figsize=(11, 8.5))
    gs = fig.add_gridspec(3, 2, width_ratios=(1.6, 1))
    axs = [fig.add_subplot(gs[i, 0]) for i in range(3)]
    for a in axs[1:]:
        a.sharex(axs[0])
    for i, (q, unit, scale) in enumerate((('a', 'acceleration [m/s²]', 1.0),
                                          ('v', 'velocity [mm/s]', 1e3),
                                          ('', 'position [µm]', 1e6))):
        src = (tr.accel, tr.twist, tr.pose)[i]
        axs[i].plot(t, src[:, 0] * scale, color='tab:blue', label=f'{q}_x' if q else 'x')
        axs[i].plot(t, src[:, 1] * scale, color='tab:red', label=f'{q}_y' if q else 'y')
        axs[i].set_ylabel(unit)
        axs[i].grid(alpha=0.3)
        axs[i].legend(loc='upper left', fontsize=8)
        axs[i].set_title(f'({"abc"[i]})', loc='left', fontsize=9)
    axs[2].set_xlabel('time [ms]')
    ap = fig.add_subplot(gs[:, 1])
    ap.plot(tr.pose[:, 0] * 1e6, tr.pose[:, 1] * 1e6, color='tab:orange', label='CM path')
    r = float(np.max(np.hypot(tr.pose[:, 0], tr.pose[:, 1]))) * 1e6
    ap.plot([0, -0.5 * r], [0, 0.5 * math.sqrt(3) * r], color='k', ls=':', label='120° line')
    ap.set_aspect('equal', adjustable='datalim')
    ap.set_xlabel('x [µm]')
    ap.set_ylabel('y [µm]')
    ap.grid(alpha=0.3)
    ap.legend(fontsize=8)
    ap.set_title('(d)', loc='left', fontsize=9)
    fig.suptitle(f'Fig. 14 — Pure translation at 120°: D = +10,218 rpm, E = −10,218 rpm; '
                 f'{d["step"] * 1e6:.4f} µm per cycle at {d["direction_deg"]:.2f}° '
                 f'(Eq. 38: {d["x_total"] * 1e6:.4f} µm)', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig14_translation_120deg.png')]


def fig15(repro, outdir):
    """Fig. 15: pure rotation at 9740 rpm."""
    d = repro.fig15
    res = d['result']
    t = res.t * 1e3
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ax[0].plot(t, res.pose[:, 2] * 1e3, color='tab:green', label='ψ (simulation)')
    ax[0].plot(t, d['psi_total'] * t * 1e-3 * d['omega'] / (2 * math.pi) * 1e3, color='k',
               ls=':', label=f'ψ_total = {d["psi_total"] * 1e3:.4f} mrad per cycle (Eq. 39)')
    ax[0].set_ylabel('angle ψ [mrad]')
    ax[1].plot(t, res.twist[:, 2], color='tab:purple', label='dψ/dt')
    ax[1].set_ylabel('angular velocity [rad/s]')
    ax[1].set_xlabel('time [ms]')
    for k, a in enumerate(ax):
        a.grid(alpha=0.3)
        a.legend(loc='upper left', fontsize=8)
        a.set_title(f'({"ab"[k]})', loc='left', fontsize=9)
    fig.suptitle(f'Fig. 15 — Pure rotation about z: D = E = F = 9740 rpm; '
                 f'{d["step"] * 1e3:.4f} mrad per cycle', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig15_rotation.png')]


def fig16(repro, outdir):
    """Fig. 16: D/F translation with a 5 deg phase difference."""
    d = repro.fig16
    res, ref = d['result'], d['in_phase']
    t = res.t * 1e3
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(t, res.pose[:, 0] * 1e6, color='tab:blue', label='x, 5° phase difference')
    ax[0].plot(ref.t * 1e3, ref.pose[:, 0] * 1e6, color='k', ls=':', label='x, in phase')
    ax[0].set_ylabel('x [µm]')
    ax[1].plot(t, res.pose[:, 1] * 1e6, color='tab:red', label='y (parasitic)')
    ax[1].set_ylabel('y [µm]')
    ax[2].plot(t, res.pose[:, 2] * 1e3, color='tab:green', label='ψ (parasitic)')
    ax[2].set_ylabel('ψ [mrad]')
    ax[2].set_xlabel('time [ms]')
    for k, a in enumerate(ax):
        a.grid(alpha=0.3)
        a.legend(loc='upper left', fontsize=8)
        a.set_title(f'({"abc"[k]})', loc='left', fontsize=9)
    s, s0 = d['step'], d['step_in_phase']
    fig.suptitle(f'Fig. 16 — D = −10,218 rpm, F = +10,218 rpm, D 5° ahead\nper cycle '
                 f'x {s[0] * 1e6:.3f} µm ({s[0] / s0[0] * 100:.0f} % of in phase), '
                 f'y {s[1] * 1e6:.3f} µm, ψ {s[2] * 1e3:.4f} mrad', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig16_phase_difference.png')]


def fig17(repro, outdir):
    """Fig. 17: transient 0 -> 10,000 rpm -> 0 with voltage-driven DC motors."""
    d = repro.fig17
    t, x = d['t'], d['x'] * 1e6
    fig = plt.figure(figsize=(11, 9))
    gs = fig.add_gridspec(3, 2, height_ratios=(1, 1, 0.8))
    a = fig.add_subplot(gs[0, :])
    a.plot(t, x, color='tab:blue', label='x')
    a.set_ylabel('displacement [µm]')
    a.set_xlabel('time [s]')
    a.set_title('(a)', loc='left', fontsize=9)
    for name, (t0, t1), pos in (('(b) acceleration', (0.42, 0.56), gs[1, 0]),
                                ('(c) deceleration', (1.10, 1.24), gs[1, 1])):
        b = fig.add_subplot(pos)
        sel = (t >= t0) & (t <= t1)
        b.plot(t[sel], x[sel], color='tab:blue', label='x')
        for (tt, label, col) in ((d['first_slip'], 'first slip', 'tab:green'),
                                 (d['first_reverse'], 'first θ2 = θ3', 'tab:red'),
                                 (d['last_reverse'], 'last θ2 = θ3', 'tab:red'),
                                 (d['last_slip'], 'last slip', 'tab:green')):
            if t0 <= tt <= t1:
                b.axvline(tt, color=col, ls='-.', lw=0.9, label=f'{label} {tt:.3f} s')
        b.set_xlabel('time [s]')
        b.set_ylabel('displacement [µm]')
        b.set_title(name, loc='left', fontsize=9)
        b.grid(alpha=0.3)
        b.legend(fontsize=7, loc='upper left')
        a.axvspan(t0, t1, color='0.92', zorder=0)
    a.grid(alpha=0.3)
    a.legend(fontsize=8, loc='upper left')
    s = fig.add_subplot(gs[2, :], sharex=a)
    s.plot(t, rad_s_to_rpm(d['speed']), color='tab:orange', label='motor F speed (Eq. 11)')
    s.plot(t, rad_s_to_rpm(d['target']), color='k', ls=':', label='target ramp')
    s2 = s.twinx()
    s2.plot(t, d['voltage'], color='tab:gray', lw=0.8, label='voltage (feed-forward)')
    s2.set_ylabel('voltage [V]')
    s.set_ylabel('speed [rpm]')
    s.set_xlabel('time [s]')
    s.grid(alpha=0.3)
    lines = s.get_legend_handles_labels()
    lines2 = s2.get_legend_handles_labels()
    s.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc='upper right')
    s.set_title('(d)', loc='left', fontsize=9)
    fig.suptitle('Fig. 17 — Transient response, D/F translation driven by voltage: '
                 '0 → 10,000 rpm in 0.52 s, 0.6 s steady, → 0 in 0.52 s', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig17_transient.png')]


def _path_or_none(repro):
    d = repro.path
    if d is None:
        raise RuntimeError('vibrobot_ros.planning is not installed: Figs. 18-19 need '
                           'planning.load_path and planning.plan_path')
    return d


def _zoom(ax, t, y, marks, col, scale, unit, label):
    """Plot three cycles from the middle of ``marks`` with the cycle marks."""
    k = len(marks) // 2
    if len(marks) < 4:
        k = 1
    lo, hi = max(k - 2, 0), min(k + 1, len(marks) - 1)
    z = (t >= marks[lo, 0]) & (t <= marks[hi, 0])
    ax.plot(t[z], y[z] * scale, color=col, marker='.', ms=2, label=label)
    for m in marks[lo:hi + 1]:
        ax.axvline(m[0], color='0.6', ls=':', lw=0.8)


def _blocks_of(d, index):
    return [b for b in d['blocks'] if b['segment'] == index]


def fig18(repro, outdir):
    """Fig. 18: x(t) along the Sec. 8 path, part (iii) and a zoom on single steps."""
    d = _path_or_none(repro)
    t, pose = d['t'], d['pose']
    fig, ax = plt.subplots(3, 1, figsize=(9, 10))
    ax[0].plot(t, pose[:, 0] * 1e6, color='tab:blue', label='x')
    for b in d['blocks']:
        ax[0].axvline(b['t0'], color='0.7', ls=':', lw=0.8)
    ax[0].set_title('(a) whole path: (i) translation, (ii) rotation, (iii) translation',
                    loc='left', fontsize=9)
    part3 = _blocks_of(d, 2)
    if part3:
        t0, t1 = part3[0]['t0'], part3[-1]['t1']
        sel = (t >= t0) & (t <= t1)
        ax[1].plot(t[sel], pose[sel, 0] * 1e6, color='tab:blue', label='x, part (iii)')
        ax[1].set_title('(b) part (iii)', loc='left', fontsize=9)
        marks = part3[0]['cycle_marks']
        _zoom(ax[2], t, pose[:, 0], marks, 'tab:blue', 1e6, 'µm', 'x, three cycles of (iii)')
        steps = np.hypot(np.diff(marks[:, 1]), np.diff(marks[:, 2]))
        ax[2].set_title(f'(c) zoom: {np.mean(steps) * 1e6:.4f} µm per step (paper: 0.5 µm)',
                        loc='left', fontsize=9)
    for a in ax:
        a.set_xlabel('time [s]')
        a.set_ylabel('x [µm]')
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc='upper left')
    sp = [s.step_size for s in d['plan'].segments]
    fig.suptitle('Fig. 18 — Open-loop path of Sec. 8, displacement along x; planned steps '
                 + ', '.join(f'{v * (1e3 if i == 1 else 1e6):.4g} {"mrad" if i == 1 else "µm"}'
                             for i, v in enumerate(sp))
                 + f"\n(at the board's speed margin, {d['margin'] * 100:g} % below ω_tip / ω_hop; "
                 'ideal constant speeds)', fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig18_path_x.png')]


def fig19(repro, outdir):
    """Fig. 19: psi(t) along the Sec. 8 path and a zoom on single rotation steps."""
    d = _path_or_none(repro)
    t, pose = d['t'], d['pose']
    fig, ax = plt.subplots(2, 1, figsize=(9, 7.5))
    ax[0].plot(t, pose[:, 2] * 1e3, color='tab:green', label='ψ')
    ax[0].set_title('(a) whole path', loc='left', fontsize=9)
    part2 = _blocks_of(d, 1)
    if part2:
        marks = part2[0]['cycle_marks']
        _zoom(ax[1], t, pose[:, 2], marks, 'tab:green', 1e3, 'mrad',
              'ψ, three cycles of part (ii)')
        steps = np.diff(marks[:, 3])
        ax[1].set_title(f'(b) zoom: {np.mean(steps) * 1e3:.4f} mrad per step (paper: 0.2 mrad)',
                        loc='left', fontsize=9)
    for a in ax:
        a.set_xlabel('time [s]')
        a.set_ylabel('ψ [mrad]')
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc='upper left')
    fig.suptitle("Fig. 19 — Open-loop path of Sec. 8, platform angle ψ (at the board's speed "
                 f"margin, {d['margin'] * 100:g} % below ω_hop)", fontsize=10)
    fig.tight_layout()
    return [_save(fig, outdir, 'fig19_path_psi.png')]


FIGURES = {
    '2': fig02, '7': fig07, '12': fig12, '13': fig13, '14': fig14, '15': fig15,
    '16': fig16, '17': fig17, '18': fig18, '19': fig19,
}
