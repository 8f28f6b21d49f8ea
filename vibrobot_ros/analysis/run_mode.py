"""
Operating-mode monitor of a running simulation (no ROS).

The paper (Sec. 5) distinguishes four modes of operation by motor speed: the
platform is *static* below omega_sl, follows a *closed orbit* (slides back
and forth with no net motion) between omega_sl and omega_c, moves by
*locomotion* above omega_c and *tips* (or hops) above omega_tip.
:class:`RunModeMonitor` tells them apart from what a simulation shows, not
from the analytic thresholds: it is fed the pose each time a reference motor
(the fastest-spinning one) completes a revolution, whether any leg slipped
during that revolution, and whether the platform tipped.  Poses in between
(:meth:`RunModeMonitor.sample`) give the size of the in-cycle excursion.

Rules, checked in this order at every revolution:

1. ``'tipping'`` once the platform tipped or hopped (until :meth:`reset`);
2. ``'static'`` if no leg slipped during the revolution;
3. ``'closed_orbit'`` if the net displacement per revolution, averaged over
   the last ``window`` revolutions, is below ``ratio`` (1e-4) times the
   excursion over those revolutions (peak-to-peak extent of the pose), for
   the position and for the heading; otherwise ``'locomotion'``.
"""

from collections import deque
import math

__all__ = ['MODES', 'RunModeMonitor']

#: Modes reported by :class:`RunModeMonitor` (LegForces.mode).
MODES = ('static', 'closed_orbit', 'locomotion', 'tipping')


class _Box:
    """Running bounding box of poses (x, y, psi)."""

    __slots__ = ('lo', 'hi')

    def __init__(self, pose=None):
        self.lo = None
        self.hi = None
        if pose is not None:
            self.add(pose)

    def add(self, pose):
        if self.lo is None:
            self.lo = list(pose)
            self.hi = list(pose)
            return
        for i in range(3):
            if pose[i] < self.lo[i]:
                self.lo[i] = pose[i]
            elif pose[i] > self.hi[i]:
                self.hi[i] = pose[i]


class RunModeMonitor:
    """
    Classify the operating mode from the pose at each revolution of a reference motor.

    Parameters
    ----------
    window: number of revolutions over which the net displacement is averaged.
    ratio: closed orbit while net displacement per revolution < ratio * excursion.
    abs_tol_m, abs_tol_rad: absolute floors of that test [m], [rad] (round-off).

    """

    def __init__(self, window=3, ratio=1e-4, abs_tol_m=1e-12, abs_tol_rad=1e-12):
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f'window must be an integer >= 1, got {window!r}')
        for name, value in (('ratio', ratio), ('abs_tol_m', abs_tol_m),
                            ('abs_tol_rad', abs_tol_rad)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        self.window = window
        self.ratio = float(ratio)
        self.abs_tol_m = float(abs_tol_m)
        self.abs_tol_rad = float(abs_tol_rad)
        self.reset()

    # -- state -----------------------------------------------------------------
    def reset(self):
        """Forget everything (new run, platform reset): mode 'static', not tipped."""
        self._mode = 'static'
        self._tipped = False
        self.revolutions = 0
        self.restart()

    def restart(self):
        """
        Forget the revolution history but keep the mode.

        Call it when the revolution marks change phase (another reference
        motor, re-armed marks) or the motor command changes: the next
        displacements must not span the change.
        """
        self._poses = deque(maxlen=self.window + 1)   # pose at each revolution mark
        self._boxes = deque(maxlen=self.window)        # extent of each revolution
        self._box = _Box()                             # the revolution in progress
        self._slipped = False

    @property
    def mode(self):
        """Current mode: one of :data:`MODES`."""
        return self._mode

    @property
    def tipped(self):
        """True once the platform tipped or hopped (until :meth:`reset`)."""
        return self._tipped

    def net_per_revolution(self):
        """
        Return ``(distance_m, rotation_rad, excursion_m, excursion_rad)`` over the window.

        The net displacement per revolution averaged over the revolutions kept
        (up to ``window``) and the peak-to-peak excursion over them; NaN
        before two revolution marks.
        """
        if len(self._poses) < 2:
            return math.nan, math.nan, math.nan, math.nan
        first, last = self._poses[0], self._poses[-1]
        n = len(self._poses) - 1
        dist = math.hypot(last[0] - first[0], last[1] - first[1]) / n
        rot = abs(last[2] - first[2]) / n
        box = _Box()
        for b in self._boxes:
            if b.lo is not None:
                box.add(b.lo)
                box.add(b.hi)
        ext = math.hypot(box.hi[0] - box.lo[0], box.hi[1] - box.lo[1])
        ext_rot = box.hi[2] - box.lo[2]
        return dist, rot, ext, ext_rot

    # -- inputs ----------------------------------------------------------------
    def sample(self, pose, slipping=False, tipped=False):
        """Feed a pose between revolution marks (for the excursion); return the mode."""
        pose = _pose3(pose)
        self._box.add(pose)
        self._slipped = self._slipped or bool(slipping)
        if tipped:
            self._tip()
        return self._mode

    def revolution(self, pose, slipped=False, tipped=False):
        """
        Feed the pose at a revolution mark of the reference motor; return the mode.

        ``slipped``: some leg slipped during the revolution that just ended
        (also true if a :meth:`sample` since the last mark said so).
        ``tipped``: the platform has tipped or hopped.
        """
        pose = _pose3(pose)
        self.revolutions += 1
        self._box.add(pose)
        slipped = bool(slipped) or self._slipped
        if self._poses:  # the revolution that ends here
            self._boxes.append(self._box)
        self._poses.append(pose)
        self._box = _Box(pose)
        self._slipped = False
        if tipped:
            self._tip()
        if self._tipped:
            return self._mode
        if not slipped:
            self._mode = 'static'
            return self._mode
        if len(self._poses) < 2:
            return self._mode  # nothing to compare with yet: keep the last verdict
        dist, rot, ext, ext_rot = self.net_per_revolution()
        closed = (dist <= self.ratio * ext + self.abs_tol_m
                  and rot <= self.ratio * ext_rot + self.abs_tol_rad)
        self._mode = 'closed_orbit' if closed else 'locomotion'
        return self._mode

    def stopped(self, slipping=False, tipped=False):
        """
        Report that the motors are at rest (no revolution marks come); return the mode.

        The platform is static once no leg slips; the revolution history is
        forgotten.
        """
        if tipped:
            self._tip()
        if not self._tipped and not slipping:
            self._mode = 'static'
            self.restart()
        return self._mode

    def _tip(self):
        self._tipped = True
        self._mode = 'tipping'


def _pose3(pose):
    """Return ``pose`` as a tuple of 3 finite floats (x, y, psi), else raise ValueError."""
    try:
        x, y, psi = (float(v) for v in pose)
    except (TypeError, ValueError):
        raise ValueError(f'pose must be 3 numbers (x, y, psi), got {pose!r}') from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(psi)):
        raise ValueError(f'pose must be finite, got {(x, y, psi)!r}')
    return (x, y, psi)
