"""
Open-loop path planning: segments to blocks of identical motor cycles (Sec. 8).

A path is a list of :class:`Segment` (msg ``PathSegment``): translate a
distance along a direction of the body frame, or rotate in place by an angle.
Each segment is given in the body frame ``base_link`` of the pose at its
start.  :func:`plan_path` turns every segment into :class:`StepBlock` s:
``cycles`` motor cycles of one :mod:`primitive <.primitives>` at the speed
``omega`` that gives the step ``step`` per cycle (``analysis.inverse_step``,
the paper's Newton-Raphson inverse).

Step size.  The segment's limit is the smallest of its ``step_size`` (the
requested resolution; 0 = none), the path's ``max_step`` (0 = none) and the
largest feasible step (at omega_max, ``analysis.locomotion_range``).  A
requested step above the largest feasible one (the paper's 5 um and 0.2 mrad
of Sec. 8: the step at 3 % below omega_tip is 1.046 um, below omega_hop
0.151 mrad for Table 2) is re-planned with the largest feasible step and a
note in :attr:`SegmentPlan.notes` names the request, the range and the
choice.  The cycle count is n = ceil(length / limit) and the step length /
n, so the n identical steps add up to the segment exactly (to rounding and
the inverse's 1e-12): never more than the limit, never an overshoot.

Directions.  The platform translates only along its six primitive
directions (every 60 deg).  Any other direction is decomposed into the two
adjacent primitives (60 deg apart, non-negative amounts a and b with a u1 +
b u2 = the segment, each in identical steps as above), executed
alternately: the larger (major) one runs as long as the platform stays
within one step (the segment's limit; ``lateral_tol`` to choose another
bound) of the straight line on its side, then the minor one as long as it
stays within it on the other side, and so on (:func:`_alternate`).  The end
point is exact; the error budget is the largest distance of a block end from
the straight line (between block ends the path is straight, so that is the
largest deviation) plus the end-point error (|planned - target| plus the
inverse's residuals).  (The alternative, rotate - translate - rotate back,
keeps the path on the line but costs two rotations, ~270 cycles for 20
mrad; alternating costs a few block switches.)  A direction within
``1e-9`` rad of a primitive is that primitive (the difference is part of the
error budget).

Everything is SI: m, rad, rad/s; poses (x, y, psi) are world (``odom``)
poses, psi counterclockwise.
"""

from dataclasses import dataclass
import math

import numpy as np

from .primitives import (
    angle_difference, nearest_translation, rotation_primitive, translation_primitive,
    TRANSLATIONS,
)
from ..analysis.critical_speeds import as_platform
from ..analysis.inverse import (
    DEFAULT_SPEED_MARGIN, format_step, InfeasibleStep, inverse_step, locomotion_range,
)

__all__ = [
    'DEFAULT_DIRECTION_TOL', 'Plan', 'SEGMENT_KINDS', 'Segment', 'SegmentPlan', 'StepBlock',
    'plan_path', 'plan_step_command',
]

SEGMENT_KINDS = ('translate', 'rotate')
DEFAULT_DIRECTION_TOL = 0.01   # rad: /cmd_step direction tolerance to a primitive (0.57 deg)
SNAP_TOL = 1e-9                # rad: a segment direction this close to a primitive is it
_KIND_OF = {'translate': 'translation', 'rotate': 'rotation'}


def _number(value, name):
    """Return ``value`` as a finite float; ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} = {value!r} must be finite')
    return value


@dataclass(frozen=True)
class Segment:
    """
    One path segment (mirrors ``vibrobot_interfaces/msg/PathSegment``).

    ``kind`` 'translate': move ``distance`` [m, >= 0] along ``direction``
    [rad, body frame at the segment's start]; 'rotate': turn by ``angle``
    [rad, positive counterclockwise] in place.  ``step_size`` [m or rad per
    cycle, >= 0]: the requested resolution, 0 = the planner chooses the
    largest feasible step.  Fields that do not belong to the kind must be 0.
    Invalid values raise ValueError on construction.
    """

    kind: str
    distance: float = 0.0
    direction: float = 0.0
    angle: float = 0.0
    step_size: float = 0.0

    def __post_init__(self):
        if self.kind not in SEGMENT_KINDS:
            raise ValueError(f'segment kind = {self.kind!r}; valid kinds: '
                             f'{", ".join(map(repr, SEGMENT_KINDS))}')
        for name in ('distance', 'direction', 'angle', 'step_size'):
            object.__setattr__(self, name, _number(getattr(self, name), name))
        if self.distance < 0.0:
            raise ValueError(f'distance = {self.distance!r} m must be >= 0 (give the direction '
                             'for the way to go)')
        if self.step_size < 0.0:
            raise ValueError(f'step_size = {self.step_size!r} must be >= 0 (0 = the planner '
                             'chooses)')
        if self.kind == 'translate' and self.angle != 0.0:
            raise ValueError(f'angle = {self.angle!r} rad given for a translate segment; use a '
                             'rotate segment (a translation does not rotate)')
        if self.kind == 'rotate' and (self.distance != 0.0 or self.direction != 0.0):
            raise ValueError('distance / direction given for a rotate segment; use a translate '
                             'segment (a rotation turns in place)')

    @property
    def motion_kind(self):
        """Return 'translation' or 'rotation' (the kind of ``analysis.inverse_step``)."""
        return _KIND_OF[self.kind]

    @property
    def target(self):
        """Return (dx, dy, dpsi) of the segment in the body frame at its start."""
        if self.kind == 'translate':
            return (self.distance * math.cos(self.direction),
                    self.distance * math.sin(self.direction), 0.0)
        return (0.0, 0.0, self.angle)


@dataclass(frozen=True)
class StepBlock:
    """
    ``cycles`` identical motor cycles of one primitive.

    ``omega`` [rad/s, > 0] is the motor speed, ``motor_omegas`` the signed
    speeds of D, E, F (= primitive.signs * omega; the MotorCommand OMEGA
    values), ``step`` the motion per cycle [m or rad, > 0] and ``delta``
    (dx, dy, dpsi) the motion of the whole block in the body frame at its
    start.  ``segment_index`` is the segment's index (-1 for a /cmd_step
    block).
    """

    segment_index: int
    primitive: object
    omega: float
    motor_omegas: tuple
    cycles: int
    step: float
    delta: tuple
    residual: float = 0.0  # relative forward-check error of the inverse (InverseSolution)

    @property
    def omega_rpm(self):
        """Motor speed [rpm]."""
        return self.omega * 60.0 / (2.0 * math.pi)


@dataclass(frozen=True)
class SegmentPlan:
    """
    The blocks of one segment and how well they match it.

    ``target`` and ``planned`` are (dx, dy, dpsi) in the body frame at the
    segment's start; ``step_size`` the largest step of its blocks [m or rad],
    ``steps`` its number of cycles.  ``error_budget`` [m or rad] bounds the
    deviation of the planned motion from the segment: ``path_deviation``
    (largest distance of a block end from the straight line; 0 for a
    primitive direction) plus ``end_error`` (|planned - target|: rounding and
    any dropped component).  ``notes`` say what was re-planned.
    """

    index: int
    segment: Segment
    blocks: tuple
    target: tuple
    planned: tuple
    step_size: float
    steps: int
    error_budget: float
    notes: tuple = ()
    path_deviation: float = 0.0
    end_error: float = 0.0


def compose(pose, delta):
    """Return the world pose after a body-frame motion ``delta`` from world ``pose``."""
    x, y, psi = pose
    dx, dy, dpsi = delta
    c, s = math.cos(psi), math.sin(psi)
    return (x + c * dx - s * dy, y + s * dx + c * dy, psi + dpsi)


@dataclass(frozen=True)
class Plan:
    """A planned path: one :class:`SegmentPlan` per segment, and the notes of all."""

    segments: tuple
    notes: tuple = ()

    @property
    def blocks(self):
        """Return every block, in execution order."""
        return tuple(b for s in self.segments for b in s.blocks)

    @property
    def total_cycles(self):
        """Return the number of motor cycles of the whole path."""
        return sum(b.cycles for b in self.blocks)

    def expected_poses(self, start=(0.0, 0.0, 0.0)):
        """
        Return the world poses (x, y, psi) after each block, from world pose ``start``.

        Block deltas are body-frame motions at the block's start; composing
        them follows the segments' convention (each in the body frame of the
        pose at its start).
        """
        pose = tuple(float(v) for v in start)
        poses = []
        for block in self.blocks:
            pose = compose(pose, block.delta)
            poses.append(pose)
        return poses

    def final_pose(self, start=(0.0, 0.0, 0.0)):
        """Return the expected world pose at the end of the path."""
        poses = self.expected_poses(start)
        return poses[-1] if poses else tuple(float(v) for v in start)


def _check_max_step(max_step):
    max_step = _number(max_step, 'max_step')
    if max_step < 0.0:
        raise ValueError(f'max_step = {max_step!r} must be >= 0 (0 = no limit)')
    return max_step


def _cycles_for(length, limit, largest):
    """Return n, length / n: the fewest identical steps <= min(limit, largest) for ``length``."""
    n = max(1, math.ceil(length / limit - 1e-9))
    while length / n > largest:
        n += 1
    return n, length / n


def _block(params, index, primitive, step, cycles, margin):
    solution = inverse_step(params, step, primitive.kind, margin)
    ux, uy, upsi = primitive.unit()
    total = step * cycles
    return StepBlock(index, primitive, solution.omega, primitive.motor_omegas(solution.omega),
                     int(cycles), step, (ux * total, uy * total, upsi * total),
                     solution.residual)


def _chunks(n, rounds):
    """Split n cycles into ``rounds`` nearly equal positive chunks."""
    return [(j + 1) * n // rounds - j * n // rounds for j in range(rounds)]


def _segment_limit(segment, max_step, rng, index):
    """Return (step limit, notes) of one segment."""
    notes = []
    limit = rng.step_max
    if segment.step_size > 0.0:
        if segment.step_size > rng.step_max:
            notes.append(
                f'segment {index}: requested step {format_step(segment.step_size, rng.kind)} is '
                f'not achievable ({rng.describe()}); re-planned with the largest feasible step,')
        limit = min(limit, segment.step_size)
    if max_step > 0.0:
        limit = min(limit, max_step)
    return limit, notes


def _plan_segment(params, index, segment, max_step, margin, lateral_tol, lateral_fraction):
    kind = segment.motion_kind
    rng = locomotion_range(params, kind, margin)
    target = segment.target
    length = segment.distance if kind == 'translation' else abs(segment.angle)
    if length == 0.0:
        return SegmentPlan(index, segment, (), target, (0.0, 0.0, 0.0), 0.0, 0, 0.0,
                           (f'segment {index}: zero {kind}, nothing to do',))
    if not rng.feasible:
        raise InfeasibleStep(kind, segment.step_size or length, rng)
    limit, notes = _segment_limit(segment, max_step, rng, index)
    if kind == 'rotation':
        primitive = rotation_primitive(segment.angle)
        n, step = _cycles_for(length, limit, rng.step_max)
        blocks = (_block(params, index, primitive, step, n, margin),)
    else:
        blocks = _translation_blocks(params, index, segment, limit, rng, margin,
                                     max(lateral_tol or limit,
                                         lateral_fraction * segment.distance))
    planned = tuple(sum(b.delta[k] for b in blocks) for k in range(3))
    end_error = math.dist(planned, target) + sum(
        abs(b.residual) * b.step * b.cycles for b in blocks)
    deviation = _path_deviation(segment, blocks)
    step_size = max(b.step for b in blocks)
    if notes:
        notes = [f'{notes[0]} {format_step(step_size, kind)} '
                 f'({sum(b.cycles for b in blocks)} cycles)'] + notes[1:]
    return SegmentPlan(index, segment, blocks, target, planned, step_size,
                       sum(b.cycles for b in blocks), deviation + end_error, tuple(notes),
                       deviation, end_error)


def _path_deviation(segment, blocks):
    """Largest distance of a block end from the segment's straight line [m or rad]."""
    if segment.kind == 'rotate':
        return 0.0
    ux, uy = math.cos(segment.direction), math.sin(segment.direction)
    x = y = worst = 0.0
    for b in blocks:
        x += b.delta[0]
        y += b.delta[1]
        along = min(max(x * ux + y * uy, 0.0), segment.distance)
        worst = max(worst, math.hypot(x - along * ux, y - along * uy))
    return worst


def _translation_blocks(params, index, segment, limit, rng, margin, lateral_tol):
    direction, length = segment.direction, segment.distance
    primitive = translation_primitive(direction, SNAP_TOL)
    if primitive is not None:
        n, step = _cycles_for(length, limit, rng.step_max)
        return (_block(params, index, primitive, step, n, margin),)
    # the two adjacent primitives: u1 at phi1 <= direction < phi2 = phi1 + 60 deg
    nearest, _err = nearest_translation(direction)
    k = TRANSLATIONS.index(nearest)
    off = angle_difference(direction, nearest.direction)
    p1, p2 = (nearest, TRANSLATIONS[(k + 1) % 6]) if off > 0 else (
        TRANSLATIONS[(k - 1) % 6], nearest)
    a1 = angle_difference(direction, p1.direction)   # in (0, 60 deg)
    sin60 = math.sin(math.pi / 3.0)
    amounts = [(p1, length * math.sin(math.pi / 3.0 - a1) / sin60),
               (p2, length * math.sin(a1) / sin60)]
    amounts.sort(key=lambda item: -item[1])          # major first
    (major, a), (minor, b) = amounts
    na, sa = _cycles_for(a, limit, rng.step_max)
    nb, sb = _cycles_for(b, limit, rng.step_max)
    blocks = []
    for which, cycles in _alternate(
            na, sa * math.sin(abs(angle_difference(direction, major.direction))),
            nb, sb * math.sin(abs(angle_difference(direction, minor.direction))), lateral_tol):
        blocks.append(_block(params, index, major if which == 0 else minor,
                             sa if which == 0 else sb, cycles, margin))
    return tuple(blocks)


def _alternate(na, p, nb, q, tol):
    """
    Yield runs (0 = major | 1 = minor, cycles) that keep the offset within [-tol, tol].

    Each major cycle moves the platform p to one side of the straight line,
    each minor cycle q back (na p = nb q).  The major runs while the offset
    stays <= tol, then the minor while it stays >= -tol, and so on (each run
    at least one cycle).  Once one primitive is used up the other brings the
    offset back to 0 monotonically.  With 2 tol >= p + q (always for tol =
    one step, as p, q <= step sin(60 deg)) every run fits: |offset| <= tol.
    """
    offset = 0.0
    which = 0
    while na or nb:
        if which == 0 and na:
            k = na if not nb else min(na, max(1, math.floor((tol - offset) / p + 1e-9)))
            yield 0, k
            na -= k
            offset += k * p
        elif nb:
            m = nb if not na else min(nb, max(1, math.floor((offset + tol) / q + 1e-9)))
            yield 1, m
            nb -= m
            offset -= m * q
        which = 1 - which


def plan_path(params, segments, max_step=0.0, margin=DEFAULT_SPEED_MARGIN, lateral_tol=0.0,
              lateral_fraction=0.0):
    """
    Plan a path: return a :class:`Plan` with the blocks of every segment.

    ``segments``: iterable of :class:`Segment`; ``max_step`` [m for
    translations, rad for rotations; 0 = no limit] caps every segment's step;
    ``margin``: omega_max below omega_tip / omega_hop (the driver's
    ``speed_margin``); ``lateral_tol`` [m]: how far a decomposed translation
    may stray from its straight line at block ends (0 = one step, the
    segment's step limit; larger means fewer, longer blocks);
    ``lateral_fraction`` [-]: at least this fraction of a segment's length
    (every block start costs a synchronous start and a spin-up, so a
    decomposed direction wants few, long blocks).  ValueError (naming the
    segment) for bad input.
    """
    max_step = _check_max_step(max_step)
    lateral_tol = _number(lateral_tol, 'lateral_tol')
    if lateral_tol < 0.0:
        raise ValueError(f'lateral_tol = {lateral_tol!r} m must be >= 0 (0 = one step)')
    lateral_fraction = _number(lateral_fraction, 'lateral_fraction')
    if not 0.0 <= lateral_fraction <= 1.0:
        raise ValueError(f'lateral_fraction = {lateral_fraction!r} must be in [0, 1]')
    as_platform(params)  # TypeError early for a wrong object
    try:
        segments = tuple(segments)
    except TypeError:
        raise ValueError(f'segments must be a list of Segment, got {segments!r}') from None
    plans, notes = [], []
    for index, segment in enumerate(segments):
        if not isinstance(segment, Segment):
            raise ValueError(f'segment {index}: expected a Segment, got {segment!r}')
        try:
            plan = _plan_segment(params, index, segment, max_step, margin, lateral_tol,
                                 lateral_fraction)
        except InfeasibleStep:
            raise
        except ValueError as exc:
            raise ValueError(f'segment {index}: {exc}') from None
        plans.append(plan)
        notes.extend(n for n in plan.notes if 'nothing to do' not in n)
    return Plan(tuple(plans), tuple(notes))


def plan_step_command(params, dx, dy, dpsi, cycles, margin=DEFAULT_SPEED_MARGIN,
                      direction_tol=DEFAULT_DIRECTION_TOL):
    """
    Return the :class:`StepBlock` of a /cmd_step request (``segment_index`` -1).

    (dx, dy) [m] or dpsi [rad] is the step per cycle in the body frame (a
    Twist-like StepCommand), ``cycles`` >= 1 the number of cycles.  The
    translation must lie within ``direction_tol`` [rad] of a primitive
    direction; it is executed along that primitive with step |(dx, dy)|.
    ValueError with the reason for: non-finite values, cycles < 1, a zero
    step, translation and rotation mixed, a non-primitive direction; an
    infeasible size raises :class:`~vibrobot_ros.analysis.inverse.InfeasibleStep`
    (a ValueError) stating the range.
    """
    dx, dy, dpsi = (_number(v, n) for v, n in ((dx, 'dx'), (dy, 'dy'), (dpsi, 'dpsi')))
    tol = _number(direction_tol, 'direction_tol')
    if tol < 0.0:
        raise ValueError(f'direction_tol = {tol!r} rad must be >= 0')
    if isinstance(cycles, bool) or not isinstance(cycles, int):
        if isinstance(cycles, float) and cycles.is_integer():
            cycles = int(cycles)
        else:
            raise ValueError(f'cycles must be a whole number >= 1, got {cycles!r}')
    if cycles < 1:
        raise ValueError(f'cycles = {cycles} must be >= 1 (0 means stop)')
    translation = math.hypot(dx, dy)
    if translation > 0.0 and dpsi != 0.0:
        raise ValueError(f'step mixes translation ({translation:.6g} m) and rotation '
                         f'({dpsi:.6g} rad) per cycle; the platform does one at a time')
    if translation == 0.0 and dpsi == 0.0:
        raise ValueError('zero step: give linear.x/linear.y [m] or angular.z [rad] per cycle')
    if dpsi != 0.0:
        primitive, step = rotation_primitive(dpsi), abs(dpsi)
    else:
        direction = math.atan2(dy, dx)
        primitive = translation_primitive(direction, tol)
        if primitive is None:
            near, err = nearest_translation(direction)
            raise ValueError(
                f'direction {math.degrees(direction):.4g} deg is not a primitive direction '
                f'(0, 60, ..., 300 deg in base_link); the nearest, {near.name}, is '
                f'{math.degrees(err):.4g} deg away (tolerance {math.degrees(tol):.4g} deg); '
                'send a path goal to decompose it')
        step = translation
    return _block(params, -1, primitive, step, cycles, margin)
