"""
The twist ``odom`` reports: the platform's mean velocity over a window (ROS-free).

Within every motor revolution the platform slides forward, back and sticks
(Sec. 5.3), so its instantaneous velocity swings between about +-2 mm/s and 0
hundreds of times a second, whatever the mean.  A velocity controller closing
its loop on ``odom`` needs the mean: :class:`MeanTwist` gives the displacement
over the last ``window`` seconds of the published poses divided by their time
(in ``base_link`` of the newest pose, REP-105), and exactly 0 while the
platform is at rest: its instantaneous twist 0 and every motor slower than
omega_sl (Eq. 15), where no leg can slide.  Until a window has passed since
the first pose (or a reset) it averages over the poses it has.
"""

from collections import deque
import math

import numpy as np

__all__ = ['MeanTwist']


class MeanTwist:
    """Mean body-frame twist of the poses of the last ``window`` seconds."""

    def __init__(self, window, omega_sl):
        if not (math.isfinite(window) and window > 0.0):
            raise ValueError(f'window = {window!r} s must be finite and > 0')
        self.window = float(window)
        self.omega_sl = float(omega_sl)
        self._poses = deque()

    def clear(self):
        """Forget the poses (after a reset: the platform jumped)."""
        self._poses.clear()

    def update(self, t, pose, twist, motor_speeds):
        """Add the pose (x, y, psi) at ``t`` [s]; return the mean (vx, vy, wz) in base_link."""
        poses = self._poses
        if poses and t <= poses[-1][0]:
            poses.clear()                 # time went back: a reset
        poses.append((float(t), float(pose[0]), float(pose[1]), float(pose[2])))
        while len(poses) > 2 and poses[1][0] <= t - self.window:
            poses.popleft()
        if not np.any(twist) and float(np.max(np.abs(motor_speeds))) < self.omega_sl:
            return 0.0, 0.0, 0.0
        t0, x0, y0, psi0 = poses[0]
        span = t - t0
        if span <= 0.0:
            return tuple(float(v) for v in twist)
        dx, dy = (pose[0] - x0) / span, (pose[1] - y0) / span
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return c * dx + s * dy, -s * dx + c * dy, (pose[2] - psi0) / span
