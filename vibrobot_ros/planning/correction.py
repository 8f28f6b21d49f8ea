"""
Pose-feedback correction of an open-loop segment: what is left to do, as a new segment.

Open-loop stepping (Sec. 8) counts motor revolutions and trusts the step
model; a real platform ends off by what the model misses (friction that is
not uniform, an inertia that is not symmetric, motors that differ).  The
paper names closed-loop operation as the remedy (Sec. 8, Sec. 10).  Given
the measured pose after a segment and the pose the segment asks for,
:func:`correction_segment` returns the segment that closes the gap (a
translation back or forth in the body frame of the measured pose, or a
rotation either way), or None when the gap is within the threshold or within
one step, which no stepping can resolve.  Planning and execution of the
correction are the ordinary ones (:func:`~.planner.plan_path`); a few passes
converge because each pass leaves only its own open-loop error of a smaller
motion.
"""

import math

from .planner import Segment

__all__ = ['correction_segment', 'pose_error']


def pose_error(kind, pose, target):
    """
    Return the error [m or rad, >= 0] of world ``pose`` (x, y, psi) to ``target`` for ``kind``.

    'translate': the distance between the positions; 'rotate': the heading
    difference, wrapped to [0, pi].
    """
    if kind == 'translate':
        return math.hypot(target[0] - pose[0], target[1] - pose[1])
    if kind == 'rotate':
        return abs(math.remainder(target[2] - pose[2], 2.0 * math.pi))
    raise ValueError(f"kind must be 'translate' or 'rotate', got {kind!r}")


def correction_segment(kind, pose, target, step, threshold):
    """
    Return the :class:`~.planner.Segment` from ``pose`` to ``target``, or None if close enough.

    ``kind``: the segment's kind ('translate' corrects the position, 'rotate'
    the heading); ``pose``, ``target``: world (x, y, psi) [m, m, rad];
    ``step``: the step size the correction uses [m or rad per cycle, > 0];
    ``threshold``: errors up to ``max(threshold, step)`` are left alone.
    The segment is in the body frame of ``pose`` (PathSegment convention).
    """
    values = tuple(pose) + tuple(target) + (step, threshold)
    if len(values) != 8 or not all(math.isfinite(v) for v in values):
        raise ValueError(f'pose, target, step and threshold must be finite, got {values!r}')
    if step <= 0.0:
        raise ValueError(f'step must be > 0, got {step!r}')
    if pose_error(kind, pose, target) <= max(threshold, step):
        return None
    if kind == 'translate':
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        direction = math.remainder(math.atan2(dy, dx) - pose[2], 2.0 * math.pi)
        return Segment(kind='translate', distance=math.hypot(dx, dy), direction=direction,
                       step_size=step)
    return Segment(kind='rotate', angle=math.remainder(target[2] - pose[2], 2.0 * math.pi),
                   step_size=step)
