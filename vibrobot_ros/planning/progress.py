"""
Following a program on the board: progress, faults, and the poses at the segment ends (ROS-free).

The planner node sends a whole :class:`~.programs.PathProgram` at once and
then only listens: :class:`ProgramTracker` takes the board's status reports
(:class:`~vibrobot_ros.board.status.BoardStatus`) and the platform's poses
(``odom``), and says how far the program is, whether it failed and why, and
where the platform came to rest after each segment and at the end.  A pose
counts as "at rest" once it is stamped at or after the board's report that a
segment's last block is done (its motors are at rest) and the platform's
speed is zero -- stamps are simulation time in the simulator, so the poses
are the same however late the messages arrive.  (A pose sensor with no
twist counts as at rest.)
"""

from collections import deque
from dataclasses import dataclass
import math

from ..board.status import (
    EV_ACCEPTED, EV_BLOCK_DONE, EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED, EV_STATE, EV_STOPPED,
    FAULTS, ST_FAULT, ST_IDLE,
)

__all__ = ['ProgramTracker', 'REST_SPEED', 'TrackedPose']

#: A platform no faster than this counts as at rest [m/s and rad/s].  The simulator's
#: platform at rest is stuck, its twist exactly 0; a slow creep (1 nm/s moves 20 pm
#: between two odom messages) is not rest.
REST_SPEED = 0.0
#: Poses kept to match with a segment end reported late: 8 s at the demo's 500 Hz odom.
HISTORY = 4096


@dataclass(frozen=True)
class TrackedPose:
    """A pose at a time: world (x, y, psi) [m, m, rad], stamp [s], speed (|v|, |w|)."""

    t: float
    pose: tuple
    speed: tuple = (0.0, 0.0)

    @property
    def at_rest(self):
        """True when the platform does not move."""
        return self.speed[0] <= REST_SPEED and self.speed[1] <= REST_SPEED


class ProgramTracker:
    """
    Progress of one program on the board (see the module docstring).

    ``path_program``: the :class:`~.programs.PathProgram` sent; feed
    :meth:`status` with every board report and :meth:`pose` with every pose.
    """

    def __init__(self, path_program):
        self.path = path_program
        self.program_id = path_program.program.program_id
        self.accepted = False
        self.finished = False       # done, failed or stopped
        self.failed = ''            # the reason, if the board failed or refused it
        self.stopped = False
        self.blocks_done = 0
        self.block_index = -1
        self.revolutions = 0.0      # of the current block
        self.latest = None          # newest TrackedPose
        self._rest = deque(maxlen=HISTORY)   # recent poses at rest, in arrival order
        self.done_t = None          # board time of PROGRAM_DONE
        self.final = None           # TrackedPose at rest after the program
        self._segment_end_t = {}    # segment index -> board time its last block was done
        self.segment_end = {}       # segment index -> TrackedPose at rest after it
        self._last_of = {s.last_block: s.index for s in path_program.segments
                         if s.last_block >= 0}
        self._revs = [b.revolutions for b in path_program.program.blocks]

    # -- inputs ----------------------------------------------------------------------------
    def status(self, report):
        """Take a board report (:class:`~vibrobot_ros.board.status.BoardStatus`)."""
        if report.program_id != self.program_id:
            if self.accepted and report.event == EV_ACCEPTED:
                # another program replaced ours on the board
                self._finish(f'replaced on the board by program {report.program_id}')
            return
        self.accepted = True    # its ACCEPTED report, or any later one of it
        if self.finished:
            return
        self.block_index = report.block_index
        self.blocks_done = report.blocks_done
        self.revolutions = report.revolutions
        if report.event == EV_REJECTED:
            self._finish(f'the board refused program {self.program_id}: {report.message}')
        elif report.event == EV_FAULT or report.state == ST_FAULT:
            self._finish(f'board fault {FAULTS[report.fault]}: {report.message}')
        elif report.event == EV_BLOCK_DONE:
            done = report.blocks_done - 1
            if done in self._last_of:
                self._segment_end_t[self._last_of[done]] = report.t
        elif report.event == EV_PROGRAM_DONE:
            self.done_t = report.t
            self.finished = True
        elif report.event == EV_STOPPED:
            self.stopped = True
        elif report.event == EV_STATE and report.state == ST_IDLE and self.stopped:
            self.done_t = report.t
            self.finished = True
        self._match_poses(self._rest)

    def pose(self, tracked):
        """Take a :class:`TrackedPose` (from odom)."""
        self.latest = tracked
        if tracked.at_rest:
            self._rest.append(tracked)
            self._match_poses((tracked,))

    def _finish(self, reason):
        self.failed = reason
        self.finished = True

    def _match_poses(self, candidates):
        """
        Give each waiting segment end the first pose at rest stamped at or after it.

        ``candidates``: the new pose, or every recent one when a board report has just
        set a segment's end: odom and board/status arrive in either order, so the
        match is by stamp, not by which message came first.
        """
        if not self._segment_end_t and (self.done_t is None or self.final is not None):
            return
        for index, t in list(self._segment_end_t.items()):
            pose = _first_at_or_after(candidates, t)
            if pose is not None:
                self.segment_end[index] = pose
                del self._segment_end_t[index]
        if self.done_t is not None and self.final is None:
            self.final = _first_at_or_after(candidates, self.done_t)

    # -- answers ---------------------------------------------------------------------------
    @property
    def complete(self):
        """True once finished and the pose at rest after it is known (or it failed)."""
        return self.finished and (self.final is not None or bool(self.failed))

    def add_blocks(self, blocks):
        """Count blocks added to the program on the board (corrections): the total grows."""
        self._revs.extend(int(b.revolutions) for b in blocks)

    @property
    def revolutions_total(self):
        """Revolutions of the program's blocks, added ones included (>= revolutions_done)."""
        return int(sum(self._revs))

    @property
    def revolutions_done(self):
        """Revolutions of the program done so far (whole blocks plus the current one)."""
        done = sum(self._revs[:self.blocks_done])
        if self.blocks_done < len(self._revs) and self.block_index == self.blocks_done:
            # the count runs on past the last whole revolution to the stop phase
            done += min(max(0, math.floor(self.revolutions)), self._revs[self.blocks_done])
        return int(done)

    @property
    def segment_index(self):
        """Index of the segment running (the last one once done)."""
        index = self.path.segment_of_block(max(self.block_index, 0))
        return max(index, 0)


def _first_at_or_after(poses, t):
    """Return the earliest-stamped pose of ``poses`` stamped at or after ``t``, or None."""
    best = None
    for pose in poses:
        if pose.t >= t and (best is None or pose.t < best.t):
            best = pose
    return best
