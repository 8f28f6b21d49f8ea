"""
``vibrobot analyze``: critical speeds and per-cycle steps (Sec. 5 of the paper).

Prints omega_sl, omega_c and omega_tip / omega_hop of pure translation
(motors D = -w, F = +w) and pure rotation (D = E = F = +w), and for a set of
motor speeds the net step per cycle of both motions.  ``--json`` prints the
same as one JSON object (keys in :data:`JSON_KEYS`; the table rows give
``omega_rpm``, ``x_total_m`` or ``psi_total_rad`` and ``mode``).
"""

import json
import math

from ..analysis import (
    classify, covered_limit, critical_speeds, omega_c, rad_s_to_rpm, rpm_to_rad_s, solve_cycle,
)

__all__ = ['JSON_KEYS', 'PAPER_SPEEDS_RPM', 'add_parser', 'analyze', 'default_speeds',
           'format_report', 'parse_omega', 'run']

# Motor speeds of the paper's examples (Sec. 7.2): closed orbit at 9400 rpm,
# translation at 10,218 rpm, rotation at 9740 rpm.
PAPER_SPEEDS_RPM = (9400.0, 9740.0, 10218.0)
GRID_POINTS = 8  # speeds per kind across its locomotion range

JSON_KEYS = (
    'omega_sl_trans_rpm', 'omega_c_trans_rpm', 'omega_tip_trans_rpm', 'omega_sl_rot_rpm',
    'omega_c_rot_rpm', 'omega_hop_rot_rpm', 'horizontal_inertia_kg', 'step_table',
    'rotation_table',
)


def add_parser(subparsers, common):
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser(
        'analyze', parents=[common],
        help='critical speeds and per-cycle steps of pure translation and rotation',
        description='Analytic modes of operation (Sec. 5): critical speeds omega_sl, '
                    'omega_c, omega_tip / omega_hop and the net step per cycle of pure '
                    'translation (D = -w, F = +w) and pure rotation (D = E = F = +w).',
        epilog='Modes: static and closed_orbit (no net step: 0), locomotion, tipping / '
               'hopping (no step: null in JSON, "-" in the tables) and not_covered (the '
               'platform no longer sticks once per cycle, e.g. for small mu).')
    parser.add_argument('--omega', metavar='RPM', action='append', default=None,
                        help='motor speed in rpm (repeatable); replaces the default grid '
                             'across the locomotion ranges plus the 9400, 9740 and 10218 rpm '
                             'of the paper (Sec. 7.2)')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object instead of tables')
    parser.set_defaults(run=run)
    return parser


def parse_omega(text):
    """Parse one ``--omega`` value [rpm]; ValueError naming --omega unless finite and >= 0."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f'--omega: {text!r} is not a number (motor speed in rpm)') from None
    if not math.isfinite(value):
        raise ValueError(f'--omega: {text!r} must be a finite speed in rpm')
    if value < 0.0:
        raise ValueError(f'--omega: {text!r} must be >= 0 rpm (a speed; the direction is set '
                         'by the senses of the motors)')
    return value


def default_speeds(platform):
    """Speeds [rpm]: GRID_POINTS per kind inside its locomotion range, plus the paper's."""
    speeds = set()
    for kind in ('translation', 'rotation'):
        low = omega_c(platform, kind)
        high = covered_limit(platform, kind)
        if low < high:
            for i in range(1, GRID_POINTS + 1):
                speeds.add(float(round(rad_s_to_rpm(low + (high - low) * i / (GRID_POINTS + 1)))))
    speeds_rad = critical_speeds(platform)
    lowest = min(speeds_rad['omega_sl_trans'], speeds_rad['omega_sl_rot'])
    highest = max(speeds_rad['omega_tip_trans'], speeds_rad['omega_hop_rot'])
    for rpm in PAPER_SPEEDS_RPM:
        if lowest < rpm_to_rad_s(rpm) < highest:
            speeds.add(rpm)
    return sorted(speeds)


def _row(platform, rpm, kind):
    """Net step [m or rad per cycle] and mode at ``rpm``; None where not defined."""
    omega = rpm_to_rad_s(rpm)
    try:
        solution = solve_cycle(platform, omega, kind)
    except ValueError:
        mode = classify(platform, omega, kind)
        return None, (mode if mode in ('tipping', 'hopping') else 'not_covered')
    # static and closed orbit: no net step (the closed orbit's computed total is
    # rounding, ~1e-22 m)
    total = solution.total if solution.mode == 'locomotion' else 0.0
    return total, solution.mode


def analyze(platform, speeds_rpm):
    """Return the report as a JSON-ready dict (keys :data:`JSON_KEYS`)."""
    speeds = critical_speeds(platform)
    report = {f'{key}_rpm': rad_s_to_rpm(value) for key, value in speeds.items()}
    report['horizontal_inertia_kg'] = platform.horizontal_inertia
    step_table, rotation_table = [], []
    for rpm in speeds_rpm:
        x, mode = _row(platform, rpm, 'translation')
        step_table.append({'omega_rpm': rpm, 'x_total_m': x, 'mode': mode})
        psi, mode = _row(platform, rpm, 'rotation')
        rotation_table.append({'omega_rpm': rpm, 'psi_total_rad': psi, 'mode': mode})
    report['step_table'] = step_table
    report['rotation_table'] = rotation_table
    return {key: report[key] for key in JSON_KEYS}


def _table(headers, rows, align):
    """Format rows of strings in columns; ``align`` is '<' or '>' per column."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(headers)]
    lines = ['  '.join(f'{h:{a}{w}}' for h, a, w in zip(headers, align, widths)).rstrip()]
    for row in rows:
        lines.append('  '.join(f'{c:{a}{w}}' for c, a, w in zip(row, align, widths)).rstrip())
    return ['  ' + line for line in lines]


def _number(value, scale, digits):
    return '-' if value is None else f'{value * scale:.{digits}f}'


def format_report(platform, report):
    """Human-readable text of :func:`analyze`'s report."""
    r = report
    lines = ['Critical speeds (Sec. 5)']
    lines += _table(
        ['', 'translation [rpm]', 'rotation [rpm]'],
        [['omega_sl   sliding starts', f'{r["omega_sl_trans_rpm"]:.1f}',
          f'{r["omega_sl_rot_rpm"]:.1f}'],
         ['omega_c    closed orbit ends', f'{r["omega_c_trans_rpm"]:.1f}',
          f'{r["omega_c_rot_rpm"]:.1f}'],
         ['omega_tip  tipping (translation)', f'{r["omega_tip_trans_rpm"]:.1f}', ''],
         ['omega_hop  hopping (rotation)', '', f'{r["omega_hop_rot_rpm"]:.1f}']],
        '<>>')
    lines.append(f'  inertia: M + 3m = {r["horizontal_inertia_kg"]:.6g} kg (translation), '
                 f'I_zz + 3m(2aH)^2 = {platform.rotational_inertia:.6g} kg m^2 (rotation)')
    for kind, key, title, unit, scale in (
            ('translation', 'x_total_m', 'Translation along +x (D = -w, F = +w), per cycle',
             'x_total [µm]', 1e6),
            ('rotation', 'psi_total_rad', 'Rotation (D = E = F = +w), per cycle',
             'psi_total [mrad]', 1e3)):
        table = r['step_table'] if kind == 'translation' else r['rotation_table']
        rate = 'mean speed [mm/s]' if kind == 'translation' else 'mean rate [mrad/s]'
        rows = []
        for row in table:
            value = row[key]
            per_second = None if value is None else value * row['omega_rpm'] / 60.0
            rows.append([f'{row["omega_rpm"]:.1f}', row['mode'], _number(value, scale, 4),
                         _number(per_second, 1e3, 4)])
        lines.append('')
        lines.append(title)
        lines += _table(['omega [rpm]', 'mode', unit, rate], rows, '><>>')
    return '\n'.join(lines)


def run(args, params):
    """Run ``vibrobot analyze``."""
    platform = params.platform
    if args.omega:
        speeds = [parse_omega(text) for text in args.omega]
    else:
        speeds = default_speeds(platform)
    report = analyze(platform, speeds)
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_report(platform, report))
    return 0
