"""
``vibrobot inverse``: the motor speed for a requested step per cycle (Sec. 8).

``--step METERS`` asks for a pure translation step (any primitive pair; the
D/F pair moves along +x), ``--rotation RAD`` for a rotation step (its sign
picks the sense: all motors at +omega rotate counterclockwise, at -omega
clockwise).  The speed comes from the Newton-Raphson inverse of Eq. 41
(``analysis.inverse_step``) inside the locomotion range [omega_c,
(1 - margin) omega_tip / omega_hop].  ``--json`` prints one object with
:data:`JSON_KEYS` (``range_m`` for --step, ``range_rad`` for --rotation).  A
step outside the range prints ``feasible: false`` with the range and exits
with status 2 (with and without --json); nothing is clamped.
"""

import json
import math

from ..analysis.critical_speeds import rad_s_to_rpm
from ..analysis.inverse import (
    DEFAULT_SPEED_MARGIN, format_step, InfeasibleStep, inverse_step, locomotion_range,
)

__all__ = ['JSON_KEYS', 'add_parser', 'parse_value', 'report', 'run']

JSON_KEYS = ('kind', 'step', 'feasible', 'omega_rpm', 'omega_rad_s', 'motor_sense',
             'iterations', 'residual', 'omega_range_rpm', 'margin', 'message')
#: The planner node's speed margin, named in the output (it plans with more headroom).
PLANNER_MARGIN_NOTE = ("the planner node plans at 4 %: the board's 3 % plus headroom for "
                       'its speed loop')


def add_parser(subparsers, common):
    """Add the ``inverse`` subcommand."""
    parser = subparsers.add_parser(
        'inverse', parents=[common],
        help='motor speed for a requested step per cycle (Newton-Raphson, Sec. 8)',
        description='Open-loop inverse (Sec. 8, Eq. 41): the motor speed omega at which one '
                    'cycle of pure translation moves the platform by --step metres, or one '
                    'cycle of pure rotation turns it by --rotation radians.')
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument('--step', metavar='METERS', default=None,
                      help='translation step per cycle [m], > 0 (e.g. 0.5e-6)')
    what.add_argument('--rotation', metavar='RAD', default=None,
                      help='rotation step per cycle [rad], non-zero; positive = '
                           'counterclockwise (e.g. 1e-4; write --rotation=-1e-4 for clockwise)')
    parser.add_argument('--margin', metavar='FRACTION', default=str(DEFAULT_SPEED_MARGIN),
                        help='omega_max below omega_tip / omega_hop, as a fraction '
                             f"(default {DEFAULT_SPEED_MARGIN}, the board's speed_margin; "
                             f"{PLANNER_MARGIN_NOTE.replace('%', '%%')})")
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.set_defaults(run=run)
    return parser


def parse_value(text, option, unit):
    """Parse a finite number given to ``option``; ValueError naming it otherwise."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f'{option}: {text!r} is not a number ({unit})') from None
    if not math.isfinite(value):
        raise ValueError(f'{option}: {text!r} must be a finite number ({unit})')
    return value


def report(platform, kind, step, margin):
    """Return (JSON-ready dict, feasible) for a signed ``step`` [m or rad per cycle]."""
    rng = locomotion_range(platform, kind, margin)
    range_key = 'range_m' if kind == 'translation' else 'range_rad'
    out = {'kind': kind, 'step': step, range_key: [rng.step_min, rng.step_max],
           'omega_range_rpm': [rad_s_to_rpm(rng.omega_min), rad_s_to_rpm(rng.omega_max)],
           'margin': margin}
    try:
        sol = inverse_step(platform, abs(step), kind, margin)
    except InfeasibleStep as exc:
        out.update(feasible=False, omega_rpm=None, omega_rad_s=None, motor_sense=None,
                   iterations=None, residual=None, message=str(exc))
        return out, False
    sense = 1 if step > 0 else -1
    out.update(feasible=True, omega_rpm=sol.omega_rpm, omega_rad_s=sol.omega,
               motor_sense=sense, iterations=sol.iterations, residual=sol.residual,
               message='')
    return out, True


def _text(out):
    kind, step = out['kind'], out['step']
    rng = out.get('range_m') or out.get('range_rad')
    lines = [f'{kind} step {format_step(step, kind)} per cycle']
    lines.append(f'  achievable: |step| in (0, {format_step(rng[1], kind)}] per cycle at omega in '
                 f'({out["omega_range_rpm"][0]:.1f}, {out["omega_range_rpm"][1]:.1f}] rpm')
    limit = 'omega_tip' if kind == 'translation' else 'omega_hop'
    default = (f" (the board's speed_margin; {PLANNER_MARGIN_NOTE})"
               if out['margin'] == DEFAULT_SPEED_MARGIN else '')
    lines.append(f'  speed margin {out["margin"] * 100:g} % below {limit}{default}')
    if not out['feasible']:
        lines.append('  feasible: false -- outside the achievable range')
        return '\n'.join(lines)
    lines.append(f'  omega = {out["omega_rpm"]:.4f} rpm ({out["omega_rad_s"]:.9g} rad/s)')
    if kind == 'translation':
        lines.append('  motors: any primitive pair at -omega / +omega (D = -w, F = +w: +x)')
    else:
        lines.append(f'  motors: D = E = F = {"+" if out["motor_sense"] > 0 else "-"}omega '
                     f'({"counterclockwise" if out["motor_sense"] > 0 else "clockwise"})')
    lines.append(f'  Newton-Raphson iterations: {out["iterations"]}, forward check '
                 f'residual {out["residual"]:.2e} (relative)')
    return '\n'.join(lines)


def run(args, params):
    """Run ``vibrobot inverse``."""
    margin = parse_value(args.margin, '--margin', 'fraction')
    if not 0.0 <= margin < 1.0:
        raise ValueError(f'--margin: {args.margin!r} must be in [0, 1)')
    if args.step is not None:
        kind, step = 'translation', parse_value(args.step, '--step', 'm per cycle')
        if step <= 0.0:
            raise ValueError(f'--step: {args.step!r} must be > 0 m per cycle (the direction is '
                             'set by the motor pair and senses)')
    else:
        kind, step = 'rotation', parse_value(args.rotation, '--rotation', 'rad per cycle')
        if step == 0.0:
            raise ValueError('--rotation: must be non-zero (rad per cycle; the sign is the '
                             'sense, positive counterclockwise)')
    out, feasible = report(params.platform, kind, step, margin)
    if args.json:
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print(_text(out))
    return 0 if feasible else 2
