"""
Planned paths to step programs for the motor board (ROS-free).

:func:`~.planner.plan_path` gives each segment its primitives, its step size
and its motor speed (the paper's Newton-Raphson inverse omega = f^-1(step),
Sec. 8).  The board counts revolutions, not steps, and a block of n
revolutions does not move the platform by n steps: its synchronous start and
spin-up, and the braking after the cut, move it too (:mod:`.block_model`).
:func:`program_for_path` therefore gives each block the number of
revolutions whose *measured* motion -- start and stop included -- brings the
platform closest to where the plan wants it after that block: each block
makes up what the blocks before it left over (so the rounding to whole
revolutions does not add up along a decomposed direction), in the body frame
of the pose the model expects at its start.  The whole path becomes one
:class:`~vibrobot_ros.board.program.Program` that the board runs without the
host; :class:`PathProgram` keeps, per segment, which blocks are its and
where the model expects the platform after it.

Everything is SI (m, rad); poses (x, y, psi) are world (``odom``) poses.
"""

from dataclasses import dataclass
import math

import numpy as np

from .planner import compose
from ..board.program import Block, Program

__all__ = ['PathProgram', 'SegmentProgram', 'program_for_path', 'program_for_steps',
           'segment_targets']


@dataclass(frozen=True)
class SegmentProgram:
    """One segment's share of a program: its blocks and the poses they aim at."""

    index: int
    kind: str            # 'translate' or 'rotate'
    first_block: int     # index of its first block in the program (-1: no blocks)
    last_block: int      # index of its last block (-1: none)
    start: tuple         # world pose the model expects at its start
    target: tuple        # world pose the segment asks for, from that start
    expected: tuple      # world pose the model expects at its end
    step_size: float     # largest step of its blocks [m or rad per cycle]
    revolutions: int     # revolutions of its blocks
    notes: tuple = ()


@dataclass(frozen=True)
class PathProgram:
    """A path as a board program, with what each segment expects."""

    program: Program
    segments: tuple       # SegmentProgram per segment of the path
    start: tuple          # world pose at the start
    notes: tuple = ()

    @property
    def expected_final(self):
        """The world pose the model expects at the end."""
        return self.segments[-1].expected if self.segments else self.start

    @property
    def revolutions(self):
        """Total revolutions of the program's blocks."""
        return self.program.revolutions

    def segment_of_block(self, index):
        """Index of the segment block ``index`` belongs to (-1 if none)."""
        for seg in self.segments:
            if seg.first_block <= index <= seg.last_block:
                return seg.index
        return -1


def segment_targets(segments, start):
    """Return the world poses the segments ask for, each from the target of the one before."""
    pose = tuple(float(v) for v in start)
    out = []
    for seg in segments:
        pose = compose(pose, seg.target)
        out.append(pose)
    return out


def _to_body(pose, vector_world):
    """Return the world vector (dx, dy, dpsi) in the body frame of ``pose``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy, dpsi = vector_world
    return np.array([c * dx + s * dy, -s * dx + c * dy, dpsi])


def program_for_path(plan, model, start=(0.0, 0.0, 0.0), program_id=1):
    """
    Turn a :class:`~.planner.Plan` into a :class:`PathProgram` with ``model``'s counts.

    ``model``: a :class:`~.block_model.BlockModel` (the board's firmware on the
    core, as the simulator runs it); ``start``: the world pose where the path
    begins.  Each plan block (a primitive at the inverse's speed, for
    ``cycles`` steps) becomes a board block whose revolutions make the
    measured motion closest to the plan's cumulative target along the
    block's direction; a block that cannot help (its shortest run overshoots
    the remainder by more than the remainder) is left out, with a note.
    """
    start = tuple(float(v) for v in start)
    expected = start
    blocks, segments, notes = [], [], list(plan.notes)
    for seg_plan in plan.segments:
        seg_start = expected
        target = compose(seg_start, seg_plan.target)
        planned = seg_start           # the plan's pose after each of its blocks
        first = len(blocks)
        revolutions = 0
        for step_block in seg_plan.blocks:
            planned = compose(planned, step_block.delta)
            unit = np.array(step_block.primitive.unit(), dtype=float)
            omega = step_block.motor_omegas
            phase = model.stop_phase(omega, unit)
            # what is left to the plan's pose after this block, along the block's motion
            gap = np.array(planned) - np.array(expected)
            gap[2] = math.remainder(gap[2], 2.0 * math.pi)
            length = float(np.dot(_to_body(expected, gap), unit))
            n, motion = model.revolutions_for(omega, unit, length, phase)
            if abs(float(np.dot(motion, unit)) - length) >= abs(length):
                notes.append(f'segment {seg_plan.index}: a {step_block.primitive.name} block '
                             f'of {length:.3g} left out (its shortest run moves '
                             f'{float(np.dot(motion, unit)):.3g})')
                continue
            blocks.append(Block(omega, n, phase, len(blocks) + 1))
            revolutions += n
            expected = compose(expected, tuple(float(v) for v in motion))
        last = len(blocks) - 1 if len(blocks) > first else -1
        segments.append(SegmentProgram(
            index=seg_plan.index, kind=seg_plan.segment.kind,
            first_block=first if last >= 0 else -1, last_block=last, start=seg_start,
            target=target, expected=expected, step_size=seg_plan.step_size,
            revolutions=revolutions, notes=tuple(seg_plan.notes)))
    return PathProgram(Program(tuple(blocks), program_id), tuple(segments), start, tuple(notes))


def program_for_steps(step_block, model, start=(0.0, 0.0, 0.0), program_id=1):
    """
    Turn one :class:`~.planner.StepBlock` (a ``cmd_step`` request) into a :class:`PathProgram`.

    The block's revolutions are those whose measured motion is nearest
    ``cycles`` steps of its size along its primitive (start and stop included).
    """
    start = tuple(float(v) for v in start)
    unit = np.array(step_block.primitive.unit(), dtype=float)
    omega = step_block.motor_omegas
    phase = model.stop_phase(omega, unit)
    n, motion = model.revolutions_for(omega, unit, step_block.step * step_block.cycles, phase)
    expected = compose(start, tuple(float(v) for v in motion))
    kind = 'translate' if step_block.primitive.kind == 'translation' else 'rotate'
    segment = SegmentProgram(0, kind, 0, 0, start, compose(start, step_block.delta), expected,
                             step_block.step, n)
    return PathProgram(Program((Block(omega, n, phase, 1),), program_id), (segment,), start)
