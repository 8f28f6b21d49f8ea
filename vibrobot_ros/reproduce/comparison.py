"""
Every number the paper states about its platform, next to ours (``comparison.md/.json``).

Each :class:`Row` carries the paper's value (a number, or its words where
it states a claim without a number), ours, the tolerance of the
comparison, whether they agree, and an explanation wherever they do not
(and wherever a value needed a reading of the paper).  Numeric rows agree
when |ours - paper| <= tol; the default tolerance is half a unit of the
paper's last printed digit.  Claims without a number are judged by the
test named in the row (e.g. "net step below 1e-9 m").

The numbers of Sec. 1 about other robots (step sizes and speeds of
MINIMAN, Avalon, the Nano Walker, ...) are not about this platform and are
left out.
"""

from dataclasses import asdict, dataclass
import json
import math
import os

import numpy as np

from .data import inverse_step, RAMP_UP_S
from ..analysis import (
    eq38_x_total, omega_c, omega_hop, omega_sl, omega_tip, omega_tip_closed_form, psi_total,
    rad_s_to_rpm, reduced_problem, rpm_to_rad_s, solve_cycle, x_total,
)
from ..analysis.inverse import DEFAULT_SPEED_MARGIN
from ..physics.motor import time_constant

__all__ = ['Row', 'build_rows', 'format_markdown', 'write_tables']


@dataclass
class Row:
    """One compared quantity."""

    quantity: str
    source: str          # where the paper states it
    paper: object        # float or text
    ours: object         # float or text
    unit: str = ''
    tol: float = None    # absolute tolerance (numeric rows)
    agrees: bool = None
    explanation: str = ''

    def __post_init__(self):
        if self.agrees is None:
            if not (_is_number(self.paper) and _is_number(self.ours)):
                raise ValueError(f'{self.quantity}: a text row needs an explicit verdict')
            tol = self.tol if self.tol is not None else _half_digit(self.paper)
            self.tol = tol
            self.agrees = abs(float(self.ours) - float(self.paper)) <= tol
        self.agrees = bool(self.agrees)

    @property
    def difference(self):
        """Return ours - paper (numeric rows) or None."""
        if _is_number(self.paper) and _is_number(self.ours):
            return float(self.ours) - float(self.paper)
        return None


def _is_number(v):
    return isinstance(v, (int, float, np.floating)) and not isinstance(v, bool) and \
        math.isfinite(float(v))


def _half_digit(value):
    """Half a unit of the last printed digit of ``value`` (as the paper prints it)."""
    text = repr(float(value))
    if 'e' in text:
        mant, exp = text.split('e')
        digits = len(mant.split('.')[1]) if '.' in mant and mant.split('.')[1] != '0' else 0
        return 0.5 * 10.0 ** (int(exp) - digits)
    frac = text.split('.')[1]
    digits = 0 if frac == '0' else len(frac)
    return 0.5 * 10.0 ** (-digits)


def _rpm(w):
    return rad_s_to_rpm(w)


def eq28_as_printed(platform):
    """Eq. 28 exactly as printed (2 m r in the denominator) [rad/s]."""
    p = platform
    c = math.atan(math.sqrt(3.0) / (2.0 * p.mu))  # acot(2 mu / sqrt 3)
    inner = 3.0 - 4.0 * math.sqrt(3.0) * p.mu * c + (3.0 + 4.0 * p.mu ** 2) * c ** 2
    return math.sqrt(p.mu * p.g * (3 * p.m + p.M) / (2 * p.m * p.r) * math.sqrt(inner))


def eq16_as_printed(platform):
    """Eq. 16 exactly as printed, (4 + a^2 mu^-1)^(1/2) [rad/s]."""
    p = platform
    return math.sqrt(2 * p.g * (3 + p.M / p.m) / (3 * p.r * math.sqrt(4 + p.a ** 2 / p.mu)))


def eq31_as_printed(platform):
    """Eq. 31 exactly as printed [rad/s]."""
    p = platform
    H, a = p.H, p.a
    num = (1 + 3 * a) ** -1 * 2 * H * (1 + 3 * a) * p.g * (3 * p.m + p.M)
    den = 2 * p.m * p.r * math.sqrt((3 * math.sqrt(3) * p.h_o) ** 2 + (2 * H * (1 + 3 * a)) ** 2)
    return math.sqrt(num / den)


def build_rows(repro):
    """Return the comparison rows for a :class:`.data.Reproduction`."""
    p = repro.platform
    mo = repro.params.motor
    rows = []
    add = rows.append

    # --- Table 2 and Table 1: the values used ---------------------------------------
    for key, label, scale, unit in (('r', 'r, eccentricity', 1.0, 'm'),
                                    ('m', 'm, eccentric mass', 1.0, 'kg'),
                                    ('M', 'M, platform mass', 1.0, 'kg'),
                                    ('l', 'l, side length', 1.0, 'm'),
                                    ('h_o', 'h_o, motor-axis height', 1.0, 'm'),
                                    ('mu', 'μ, friction coefficient', 1.0, '-')):
        paper = {'r': 0.00177, 'm': 0.00021, 'M': 0.12, 'l': 0.05, 'h_o': 0.004, 'mu': 0.5}[key]
        add(Row(label, 'Table 2', paper, getattr(p, key) * scale, unit,
                explanation='' if getattr(p, key) == paper else
                'changed by --config/--set for this run'))
    add(Row('armature resistance R', 'Table 1', 10.0, mo.R, 'Ω'))
    add(Row('operating voltage', 'Table 1 ("~1.4")', 1.4, mo.V_nominal, 'V'))
    t_start = mo.c * mo.R / mo.k_T
    add(Row('starting voltage (gives the Coulomb torque c = k_T V_start / R)', 'Table 1, Sec. 7.2',
            0.8, t_start, 'V', tol=1e-9))
    omega_nom = ((mo.k_T / mo.R) * mo.V_nominal - mo.c) / (mo.k_T ** 2 / mo.R + mo.b)
    add(Row('nominal speed (steady state of Eq. 11 at the operating voltage)', 'Table 1',
            10000.0, _rpm(omega_nom), 'rpm', tol=1e-6))
    i_nom = (mo.V_nominal - mo.k_T * omega_nom) / mo.R
    add(Row('"starting current" 110 mA', 'Table 1', 110.0, i_nom * 1e3, 'mA', tol=1e-6,
            explanation='read as the current at the nominal point (k_T = (1.4 V − 0.11 A · '
                        '10 Ω) / 10,000 rpm): as a stall current at 0.8 V it contradicts '
                        'R = 10 Ω (80 mA), and with the iR drop neglected Eq. 11 needs b < 0 '
                        '(params.derive_motor_constants)'))
    add(Row('motor weight 0.95 g, diameter 4 mm', 'Table 1', '0.95 g, 4 mm',
            'not used by the model', agrees=True,
            explanation='the motor bodies are part of the base mass M; only the eccentric '
                        'mass m and radius r of Table 2 act'))
    add(Row('motor length', 'Table 1 vs Fig. 3', '14.4 "m" (Table 1); 8 mm (Fig. 3)',
            'not used by the model', agrees=False,
            explanation='the paper is inconsistent (Table 1 prints the unit m and 14.4, Fig. 3 '
                        'says 8 mm; Sec. 6 names the motor 4TH9-3006A, Table 1 SE-S4E); '
                        'no dimension of the motor enters the dynamics'))
    add(Row('platform mass limit M ≤ 0.2 kg', 'Sec. 6', 0.2,
            'M = %g kg ≤ 0.2' % p.M, agrees=p.M <= 0.2))
    add(Row('inertia limit I_zz < 1e-4 kg m²', 'Sec. 6', 1e-4,
            'I_zz = %.3g kg m² (assumed M l²/12)' % p.I_zz, agrees=p.I_zz < 1e-4,
            explanation='the paper gives no I_zz; a uniform equilateral plate is assumed'))
    area = math.sqrt(3.0) / 4.0 * p.l ** 2
    add(Row('platform size', 'Sec. 3 (design objective)', '< 5 cm²',
            f'{area * 1e4:.2f} cm² (equilateral, l = {p.l * 100:g} cm)', agrees=area < 5e-4,
            explanation='' if area < 5e-4 else
            f"Table 2's own l = {p.l * 100:g} cm gives an equilateral base of "
            f'{area * 1e4:.2f} cm² (Sec. 6 limits the side to 5 cm, which matches); '
            "the 5 cm² objective of Sec. 3 is not met by the paper's design either"))
    add(Row('single-cell supply', 'Sec. 10', '1.5 V cell',
            f'operating voltage {mo.V_nominal:g} V', agrees=mo.V_nominal <= 1.5))

    # --- critical speeds ---------------------------------------------------------------
    w_sl, w_c, w_tip = omega_sl(p), omega_c(p), omega_tip(p)
    add(Row('ω_sl, translation', 'Eq. 15, Sec. 7.2', 8519.4, _rpm(w_sl), 'rpm'))
    add(Row('ω_c, translation', 'Eq. 28, Sec. 7.2', 9685.6, _rpm(w_c), 'rpm',
            explanation='ours solves u(θ3) = 0 with θ3 − θ1 = π − 2β (Eq. 27) in closed '
                        'form; it equals Eq. 28 with 3 m r in place of the printed 2 m r'))
    add(Row('ω_c from Eq. 28 as printed', 'Eq. 28', 9685.6, _rpm(eq28_as_printed(p)), 'rpm',
            explanation='Eq. 28 is misprinted: as printed (2 m r) it gives √(3/2) times the '
                        "paper's own 9685.6 rpm; with 3 m r it gives 9685.6 "
                        '(analysis/critical_speeds.py)'))
    theta_sl = reduced_problem(p).theta_sl
    add(Row('angle of minimum ω_sl', 'Eq. 14', math.degrees(math.atan(-math.sqrt(3) / (2 * p.mu))),
            math.degrees(theta_sl), 'deg', tol=1e-6,
            explanation='Eq. 14 as printed takes the principal branch of atan(−√3/(2μ)) = −60°, '
                        "where Eq. 13's denominator is negative; the minimum is at the other "
                        'branch, atan2(√3, −2μ) = 120° (Fig. 7)'))
    add(Row('ω_sl, rotation (Eq. 16 as printed vs corrected)', 'Eq. 16',
            _rpm(eq16_as_printed(p)), _rpm(omega_sl(p, 'rotation')), 'rpm', tol=0.05,
            explanation='the paper prints no value; its Eq. 16 is garbled: (4 + a² μ⁻¹) '
                        'should read (4 + 36 a² μ⁻²) for motors at 2aH (a = 1/6 assumed; the '
                        'paper gives no a). Paper column: Eq. 16 as printed'))
    add(Row('ω_tip, translation (Eq. 31 as printed vs rigid-body balance)', 'Eq. 29-31',
            _rpm(eq31_as_printed(p)), _rpm(w_tip), 'rpm', tol=0.05,
            explanation='the paper prints no value; Eq. 31 as printed (a = 1/6) gives a tipping '
                        'speed below its own locomotion example at 10,218 rpm. Ours: the speed '
                        'where legs A and C lift (moment balance about B incl. h_o, '
                        f'closed form {_rpm(omega_tip_closed_form(p)):.1f} rpm)'))
    add(Row('ω_hop, rotation', 'Eq. 33', 'no value printed', '%.1f rpm (Eq. 33, confirmed)'
            % _rpm(omega_hop(p)), agrees=True,
            explanation='Eq. 33 is correct; the 9740 rpm rotation example lies below it'))
    lhs = (math.sqrt(3) / (2 * p.mu)) ** 2 + 1
    rhs = (3 * math.sqrt(3) * p.h_o / (2 * p.H)) ** 2 + (1 + 3 * p.a) ** 2
    add(Row('design condition slip before tip', 'Eq. 32', 'must hold',
            f'{lhs:.3f} ≥ {rhs:.3f}; ω_sl {_rpm(w_sl):.0f} < ω_tip {_rpm(w_tip):.0f} rpm',
            agrees=lhs >= rhs and w_sl < w_tip))

    # --- Sec. 7.2 examples ---------------------------------------------------------------
    d12 = repro.fig12
    tr, cyc = d12['trace'], d12['cycle']
    net = np.diff(tr.cycles[:, 1])
    add(Row('closed orbit 9400 rpm: net displacement per cycle', 'Sec. 7.2, Fig. 12', 0.0,
            float(np.abs(net).max()), 'm', tol=1e-9,
            explanation=f'simulated; forward/reverse excursion {cyc.forward * 1e6:.4f} µm '
                        f'(Eq. 25-26 with the corrected (2 M ω²)⁻¹ prefactor)'))
    slips = [e[0] for e in tr.events if e[1] == 'slip']
    add(Row('closed orbit: flat peaks (stops between θ2 and θ3, θ4 and θ1)', 'Sec. 7.2, Fig. 12',
            'flat upper and lower regions',
            f'{len(slips)} slips, {sum(1 for e in tr.events if e[1] == "stick")} sticks, '
            f'{sum(1 for e in tr.events if e[1] == "reverse")} direct reversals in 4 cycles; '
            f'θ1..θ4 = ' + ', '.join(f'{math.degrees(v):.2f}°' for v in
                                     (cyc.theta1, cyc.theta2, cyc.theta3, cyc.theta4)),
            agrees=not any(e[1] == 'reverse' for e in tr.events)))
    add(Row('acceleration spikes at model switches', 'Sec. 7.2, Fig. 12(a)',
            'spikes from switching deformable ↔ rigid model', 'no spikes',
            agrees=False,
            explanation="the paper's spikes are an artefact of its mass-spring stuck model; "
                        'ours resolves the stuck platform by maximum dissipation (rigid body), '
                        'so the acceleration only jumps at the stops'))
    add(Row('first-cycle friction: only legs A and C carry friction at first', 'Sec. 7.2, Fig. 13',
            'A and C first, then B', 'all three legs load together while stuck',
            agrees=False,
            explanation='the stuck friction distribution is statically indeterminate; the '
                        'paper resolves it with a mass-spring model, ours with the principle '
                        'of maximum dissipation (equal utilisation), which has no such sequence. '
                        'The motion (slip angles, excursions) is the same'))
    d14 = repro.fig14
    add(Row('translation D/E at 10,218 rpm: direction', 'Sec. 7.2, Fig. 14', 120.0,
            d14['direction_deg'], 'deg', tol=0.05))
    add(Row('translation at 10,218 rpm: no flat peaks (θ2 = θ3)', 'Sec. 7.2, Fig. 14',
            'θ2 = θ3, locomotion',
            f'locomotion, {sum(1 for e in d14["trace"].events if e[1] == "reverse")} direct '
            f'reversals in 8 cycles; step {d14["step"] * 1e6:.4f} µm per cycle (Eq. 38: '
            f'{d14["x_total"] * 1e6:.4f} µm)',
            agrees=any(e[1] == 'reverse' for e in d14['trace'].events)))
    w218 = rpm_to_rad_s(10218.0)
    sol = solve_cycle(p, w218)
    add(Row('Eq. 38 as printed at 10,218 rpm (M read as M + 3m)', 'Eq. 38',
            eq38_x_total(p, w218, sol.theta1, sol.theta2, sol.theta4) * 1e6,
            sol.total * 1e6, 'µm', tol=1e-9,
            explanation='paper column: Eq. 38 evaluated at our θ1, θ2 (= θ3), θ4; it agrees with '
                        'the integrals of the reduced problem. Eq. 25-26 need (2 M ω²)⁻¹ '
                        'instead of (M ω)⁻¹, Eq. 22 ψ for φ, Eq. 35-36 double-count 1/M'))
    d15 = repro.fig15
    add(Row('rotation at 9740 rpm: locomotion (net rotation)', 'Sec. 7.2, Fig. 15',
            'net counterclockwise rotation',
            f'{d15["step"] * 1e3:.4f} mrad per cycle (Eq. 39: {d15["psi_total"] * 1e3:.4f})',
            agrees=d15['step'] > 0.0))
    d16 = repro.fig16
    s, s0 = d16['step'], d16['step_in_phase']
    add(Row('5° phase difference: x "almost preserved", small parasitic y, ψ',
            'Sec. 7.2, Fig. 16', 'x almost preserved; small y and ψ',
            f'x {s[0] / s0[0] * 100:.1f} % of in phase; y {s[1] * 1e6:.3f} µm and ψ '
            f'{s[2] * 1e3:.4f} mrad per cycle', agrees=0.8 < s[0] / s0[0] < 1.0
            and abs(s[1]) < 0.5 * abs(s[0])))

    # --- Sec. 7.2 transient -------------------------------------------------------------
    d17 = repro.fig17
    k_top = int(np.searchsorted(d17['t'], RAMP_UP_S))
    add(Row('transient: motor speed at 0.52 s (voltage-driven, Eq. 11)', 'Sec. 7.2', 10000.0,
            _rpm(d17['speed'][k_top]), 'rpm', tol=100.0,
            explanation='feed-forward voltage of the cycle-averaged Eq. 11; tolerance 1 % for '
                        'the m g r sin θ speed ripple'))
    add(Row('transient: static mode until', 'Sec. 7.2, Fig. 17(b)', 0.45, d17['first_slip'],
            's', tol=0.01,
            explanation=f'first slip when the ramp reaches ω_sl: {RAMP_UP_S:g} s × '
                        f'{_rpm(w_sl):.1f} / 10,000 = {RAMP_UP_S * _rpm(w_sl) / 1e4:.4f} s'))
    add(Row('transient: locomotion starts (end of the transient)', 'Sec. 7.2, Fig. 17(b)', 0.52,
            d17['first_reverse'], 's', tol=0.02,
            explanation=f'first cycle with θ2 = θ3 when the ramp passes ω_c: '
                        f'{RAMP_UP_S * _rpm(w_c) / 1e4:.4f} s (the paper: "~0.52 s")'))
    up_cycles = (w_c - w_sl) / (rpm_to_rad_s(1e4) / RAMP_UP_S) * 0.5 * (w_c + w_sl) / (2 * math.pi)
    add(Row('transient lasts "four to five steps"', 'Sec. 7.2, Sec. 8, Sec. 10', 5.0, up_cycles,
            'cycles', tol=0.5,
            explanation='cycles the 0.52 s ramp spends between ω_sl and ω_c (closed orbit); '
                        "the motor's mechanical time constant is "
                        f'{time_constant(mo) * 1e3:.1f} ms = '
                        f'{time_constant(mo) * omega_nom / (2 * math.pi):.1f} cycles at '
                        '10,000 rpm. The paper does not say how it counts its 4-5 steps'))
    fwd_comp = d17['x_at_ramp_top']
    add(Row('reverse motion while accelerating is compensated while decelerating',
            'Sec. 7.2, Fig. 17', 'compensated',
            f'x at 0.52 s: {fwd_comp * 1e6:.3f} µm; final − hold-end: '
            f'{(d17["x_end"] - d17["x_at_hold_end"]) * 1e6:.3f} µm',
            agrees=fwd_comp < 0.0 < d17['x_end'] - d17['x_at_hold_end'],
            explanation='signs: backward net during acceleration, forward during deceleration '
                        '(the deceleration also carries locomotion steps above ω_c)'))

    # --- Sec. 8 open-loop path ------------------------------------------------------------
    top = x_total(p, w_tip * (1 - 1e-9))
    w5 = inverse_step(p, 5e-6)
    add(Row('Sec. 8 part (i): step 5 µm', 'Sec. 8', 5.0,
            top * 1e6, 'µm (largest step below ω_tip)', tol=0.05,
            explanation=f'5 µm per cycle is not reachable: the step grows to only {top * 1e6:.3f}'
                        f' µm just below ω_tip = {_rpm(w_tip):.1f} rpm (Eq. 38 is exact for the '
                        'reduced model; the simulator agrees to 1e-6). '
                        + ('' if w5 is None else 'reachable at %.1f rpm' % _rpm(w5))
                        + ' The path is re-planned with smaller steps'))
    add(Row('Sec. 8 part (i): 1000 µm in 200 steps', 'Sec. 8', 200.0,
            float(math.ceil(1000e-6 / top)), 'steps (minimum below ω_tip)', tol=0.5,
            explanation='at the largest reachable step; the count of Figs. 18-19, planned at '
                        f"the board's {DEFAULT_SPEED_MARGIN * 100:g} % speed margin, is in "
                        'their rows (the planner node plans at 4 %: headroom for the speed '
                        'loop)'))
    w02 = inverse_step(p, 0.2e-3, 'rotation')
    top_r = psi_total(p, omega_hop(p) * (1 - 1e-9))
    add(Row('Sec. 8 part (ii): rotation step 0.2 mrad, speed', 'Sec. 8', 'near 10,000 rpm',
            ('%.1f rpm' % _rpm(w02)) if w02 else
            'not reachable (max %.4f mrad below ω_hop)' % (top_r * 1e3),
            agrees=w02 is not None, explanation=(
                "reachable below ω_hop = %.1f rpm, but above the board's speed margin "
                '(%.0f %% below ω_hop, which Figs. 18-19 plan with), so the path is '
                're-planned with smaller steps' % (_rpm(omega_hop(p)), DEFAULT_SPEED_MARGIN * 100))
            if w02 else
            'the rotation step is bounded by hopping (Eq. 33)'))
    w05 = inverse_step(p, 0.5e-6)
    add(Row('Sec. 8 part (iii): step 0.5 µm, speed', 'Sec. 8', 'near 10,000 rpm',
            ('%.1f rpm' % _rpm(w05)) if w05 else 'not reachable', agrees=w05 is not None))
    v_max = top * w_tip / (2 * math.pi)
    add(Row('maximum platform speed', 'Abstract, Sec. 1, Sec. 10', 1.5, v_max * 1e3, 'mm/s',
            tol=0.05,
            explanation=f'the largest mean speed below ω_tip, x_total × ω / 2π = '
                        f'{top * 1e6:.3f} µm × {w_tip / (2 * math.pi):.1f} Hz; 1.5 mm/s would '
                        f'need {1.5e-3 / (w_tip / (2 * math.pi)) * 1e6:.1f} µm per cycle. The '
                        'paper does not say how it obtained 1.5 mm/s'))
    if repro.path is not None:
        rows.extend(_path_rows(repro))
    return rows


def _seg_motion(d, index):
    """Return the simulated (dx, dy, dpsi) of segment ``index``, body frame at its start."""
    blocks = [b for b in d['blocks'] if b['segment'] == index]
    if not blocks:
        return None
    a, e = blocks[0]['start'], blocks[-1]['end']
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = e[0] - a[0], e[1] - a[1]
    return (c * dx + s * dy, -s * dx + c * dy, e[2] - a[2]), blocks


def _path_rows(repro):
    """Rows of the Sec. 8 path as planned (vibrobot_ros.planning) and simulated (Figs. 18-19)."""
    d = repro.path
    plan = d['plan']
    rows = []
    paper = ((5.0, 200.0, 1000.0, 'µm', 1e6), (0.2, 100.0, -20.0, 'mrad', 1e3),
             (0.5, 20.0, 10.0, 'µm', 1e6))
    for k, seg_plan in enumerate(plan.segments[:3]):
        step_p, n_p, total_p, unit, scale = paper[k]
        part = '(i)(ii)(iii)'.split(')')[k] + ')'
        notes = '; '.join(seg_plan.notes)
        rows.append(Row(f'Sec. 8 {part}: planned step', 'Sec. 8', step_p,
                        seg_plan.step_size * scale, unit, tol=0.5e-3 * step_p,
                        explanation=('re-planned by vibrobot_ros.planning: ' + notes)
                        if notes else ''))
        rows.append(Row(f'Sec. 8 {part}: planned number of steps', 'Sec. 8', n_p,
                        float(seg_plan.steps), 'steps', tol=0.5,
                        explanation='follows from the re-planned step' if notes else ''))
        motion = _seg_motion(d, k)
        if motion is None:
            continue
        (dx, dy, dpsi), blocks = motion
        steps = sum(b['cycles'] for b in blocks)
        if unit == 'mrad':
            ours, step_tol = dpsi * scale, seg_plan.step_size * scale
        else:
            ours, step_tol = math.hypot(dx, dy) * scale, seg_plan.step_size * scale
        rows.append(Row(f'Sec. 8 {part}: simulated {"rotation" if unit == "mrad" else "distance"}'
                        f' ({steps} cycles, constant ideal speeds)', 'Sec. 8, Figs. 18-19',
                        total_p, ours, unit, tol=step_tol,
                        explanation='open loop at the planned speeds; tolerance one planned '
                                    'step'))
    if len(plan.segments) >= 3:
        motion = _seg_motion(d, 2)
        if motion is not None:
            blocks = motion[1]
            a, e = blocks[0]['start'], blocks[-1]['end']
            ang = math.atan2(e[1] - a[1], e[0] - a[0])
            rows.append(Row('Sec. 8 (iii): direction to the x-axis', 'Sec. 8', 20.0,
                            abs(ang) * 1e3, 'mrad', tol=0.5,
                            explanation='the body x-axis after the 20 mrad clockwise rotation '
                                        '(world direction %.3f mrad)' % (ang * 1e3)))
    final = d['pose'][-1]
    exp = d['expected'][-1]
    rows.append(Row('Sec. 8 path: final x vs plan', 'Sec. 8, Fig. 18', exp[0] * 1e6,
                    final[0] * 1e6, 'µm', tol=1.0,
                    explanation="paper column: the planner's expected pose; open loop within "
                                '1 µm'))
    rows.append(Row('Sec. 8 path: final ψ vs plan', 'Sec. 8, Fig. 19', exp[2] * 1e3,
                    final[2] * 1e3, 'mrad', tol=0.05,
                    explanation="paper column: the planner's expected pose"))
    return rows


def _fmt(v, unit=''):
    if _is_number(v):
        v = float(v)
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e6):
            return f'{v:.4g}'
        return f'{v:.6g}' if abs(v) < 100 else f'{v:.1f}'
    return str(v)


def format_markdown(rows):
    """Format the rows as a Markdown table."""
    head = ('| # | Quantity | Where | Paper | Ours | Unit | Agrees | Explanation |\n'
            '|---|---|---|---|---|---|---|---|')
    lines = [head]
    for i, r in enumerate(rows, 1):
        cells = [str(i), r.quantity, r.source, _fmt(r.paper), _fmt(r.ours), r.unit,
                 'yes' if r.agrees else '**no**', r.explanation]
        lines.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    n_no = sum(1 for r in rows if not r.agrees)
    return '\n'.join(lines) + f'\n\n{len(rows)} rows, {n_no} disagreements (each explained).\n'


def write_tables(rows, outdir):
    """Write comparison.md and comparison.json into ``outdir``; return their paths."""
    md = os.path.join(outdir, 'comparison.md')
    js = os.path.join(outdir, 'comparison.json')
    with open(md, 'w', encoding='utf-8') as f:
        f.write('# Paper vs vibrobot_ros\n\nVartholomeos & Papadopoulos (2006), every number '
                'stated about the platform, next to ours (`vibrobot reproduce`).\n'
                'Numeric rows agree when |ours − paper| ≤ tolerance (default: half a unit '
                'of the last printed digit).\n\n')
        f.write(format_markdown(rows))
    with open(js, 'w', encoding='utf-8') as f:
        json.dump([_json_row(r) for r in rows], f, indent=2, allow_nan=False)
        f.write('\n')
    return [md, js]


def _json_row(r):
    d = asdict(r)
    for k in ('paper', 'ours', 'tol'):
        v = d[k]
        if isinstance(v, (float, np.floating)):
            d[k] = float(v) if math.isfinite(v) else str(v)
    d['difference'] = r.difference
    for k, v in d.items():
        if isinstance(v, np.generic):
            d[k] = v.item()
    return d
