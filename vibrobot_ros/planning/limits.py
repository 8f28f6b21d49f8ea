"""
Bounds on the paths that are run (the planner node, ``demo``, ``reproduce --path``), up front.

A path is refused before anything is planned in earnest, started or
allocated when

- its translations add up to more than the maximum path length
  (:data:`MAX_PATH_LENGTH_M`, ten times the paper's 1.01 mm path), or
- its plan needs more than :data:`MAX_PATH_REVOLUTIONS` motor revolutions
  (a rotation of many turns, or steps far below the largest one).

The messages give the revolutions and the platform time the path would take
at the largest step (``analysis.locomotion_range`` at the speed margin the
command plans with).
"""

import math

__all__ = ['MAX_PATH_LENGTH_M', 'MAX_PATH_REVOLUTIONS', 'check_path_length', 'check_plan_size',
           'plan_seconds']

#: Default ``--max-path-length`` [m]: ten times the paper's Sec. 8 path.
MAX_PATH_LENGTH_M = 0.01
#: Most motor revolutions of one path: about 3 minutes of platform time at 10,000 rpm
#: (``reproduce`` keeps 32 samples of 14 floats per revolution: ~110 MB).
MAX_PATH_REVOLUTIONS = 30_000


def _duration(seconds):
    if seconds < 120.0:
        return f'{seconds:.3g} s'
    if seconds < 3 * 3600.0:
        return f'{seconds:.4g} s ({seconds / 60.0:.3g} min)'
    if seconds < 3 * 86400.0:
        return f'{seconds:.4g} s ({seconds / 3600.0:.3g} h)'
    return f'{seconds:.4g} s ({seconds / 86400.0:.3g} days)'


def _at_largest_step(params, kind, amount, margin):
    """Text: revolutions and platform time of ``amount`` [m or rad] at the largest step."""
    from ..analysis.inverse import format_step, locomotion_range
    rng = locomotion_range(params, kind, margin)
    if not rng.feasible:
        return f'no {kind} step is feasible at a {margin * 100:g} % speed margin'
    revolutions = amount / rng.step_max
    seconds = revolutions * 2.0 * math.pi / rng.omega_max
    return (f'at the largest step ({format_step(rng.step_max, kind)} per revolution at '
            f'{rng.omega_max * 60.0 / (2.0 * math.pi):.0f} rpm, {margin * 100:g} % below '
            f'{"omega_tip" if kind == "translation" else "omega_hop"}) it would take '
            f'{revolutions:.4g} revolutions, {_duration(seconds)} of platform time')


def check_path_length(params, segments, margin, max_length=MAX_PATH_LENGTH_M,
                      option='--max-path-length', source='path'):
    """
    Refuse a path whose translations add up to more than ``max_length`` [m] (ValueError).

    ``segments``: :class:`~vibrobot_ros.planning.Segment` objects; ``margin``:
    the speed margin the command plans with (for the time in the message).
    """
    if not (math.isfinite(max_length) and max_length > 0.0):
        raise ValueError(f'{option} {max_length!r}: must be a length > 0 m')
    length = sum(abs(s.distance) for s in segments if s.kind == 'translate')
    if length > max_length:
        raise ValueError(
            f'{source}: {length:.6g} m of translation is longer than {option} '
            f'{max_length:g} m; {_at_largest_step(params, "translation", length, margin)}')
    return length


def plan_seconds(plan):
    """Platform time [s] of a plan's blocks at their speeds (starts and stops not counted)."""
    total = 0.0
    for block in plan.blocks:
        omega = max(abs(float(w)) for w in block.motor_omegas)
        if omega > 0.0:
            total += block.cycles * 2.0 * math.pi / omega
    return total


def check_plan_size(params, segments, plan, margin, source='path'):
    """
    Refuse a plan of more than :data:`MAX_PATH_REVOLUTIONS` revolutions (ValueError).

    Returns the plan's platform time [s] (:func:`plan_seconds`).
    """
    revolutions = int(plan.total_cycles)
    if revolutions > MAX_PATH_REVOLUTIONS:
        angle = sum(abs(s.angle) for s in segments if s.kind == 'rotate')
        length = sum(abs(s.distance) for s in segments if s.kind == 'translate')
        parts = []
        if length > 0.0:
            parts.append(f'{length:.6g} m: '
                         f'{_at_largest_step(params, "translation", length, margin)}')
        if angle > 0.0:
            parts.append(f'{angle:.6g} rad: '
                         f'{_at_largest_step(params, "rotation", angle, margin)}')
        raise ValueError(
            f'{source}: the plan needs {revolutions} motor revolutions '
            f'({_duration(plan_seconds(plan))} of platform time at its steps), more than '
            f'{MAX_PATH_REVOLUTIONS}; ' + '; '.join(parts))
    return plan_seconds(plan)
