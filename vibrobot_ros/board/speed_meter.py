"""
Revolution-averaged motor speeds from the board's angle samples (ROS-free).

The eccentric mass's gravity torque (Eq. 11's m g r sin(theta)) ripples a
voltage-driven motor's speed within every revolution (about +-0.5 % at
10,000 rpm without the angle-locked compensation).  A speed loop that
regulated the instantaneous speed would fight that ripple; the step per
cycle (Eq. 38-39) depends on the mean speed over a revolution.  The board
therefore regulates the time of the last whole revolution:

    omega_avg = 2 pi / (t_now - t(theta_now - 2 pi))

from its angle samples, one per control tick, with the crossing time
interpolated linearly between the two samples around it.  Until a motor
has turned a whole revolution within the window, the sampled speed stands
in for the average.
"""

from collections import deque
import math

__all__ = ['RevolutionSpeedMeter']

_TWO_PI = 2.0 * math.pi


class RevolutionSpeedMeter:
    """
    Per-motor revolution averages of three motors sampled once per tick of a fixed rate.

    ``window``: how much history to keep [s] (a motor slower than 2 pi /
    window gets its sampled speed); ``rate_hz``: the sample rate.  Times are
    whole ticks, so the arithmetic of a revolution's time does not depend on
    when it happens (the board's results are the same whenever a program
    starts).
    """

    def __init__(self, window=0.1, rate_hz=1000.0):
        self._n = max(4, int(math.ceil(window * rate_hz)) + 2)
        self._dt = 1.0 / rate_hz
        self.reset()

    def reset(self):
        """Forget every sample."""
        self._count = 0
        self._theta = [deque(maxlen=self._n) for _ in range(3)]
        self._back = [1, 1, 1]   # samples back from the newest to the last crossing found
        self.average = [0.0, 0.0, 0.0]

    def add(self, theta, omega):
        """Add the sample of the next tick: angles ``theta`` [rad] and speeds ``omega`` [rad/s]."""
        self._count += 1
        avg = self.average
        n = min(self._count, self._n)
        for i in range(3):
            hist = self._theta[i]
            th = theta[i]
            hist.append(th)
            avg[i] = omega[i]
            # k: the newest sample a whole revolution behind; it moves by a sample or two
            # per tick, so the search starts where the last one ended
            k = max(n - 1 - (self._back[i] + 1), 0)
            if abs(th - hist[k]) >= _TWO_PI:
                while k + 1 < n - 1 and abs(th - hist[k + 1]) >= _TWO_PI:
                    k += 1
            else:
                while k >= 0 and abs(th - hist[k]) < _TWO_PI:
                    k -= 1
                if k < 0:
                    self._back[i] = n - 1
                    continue
            self._back[i] = n - 1 - k
            d0, d1 = th - hist[k], th - hist[k + 1]   # |d0| >= 2 pi > |d1|
            sense = 1.0 if d0 > 0.0 else -1.0
            u = (abs(d0) - _TWO_PI) / (abs(d0) - abs(d1)) if abs(d0) != abs(d1) else 0.0
            span = ((n - 1 - k) - u) * self._dt   # ticks back to the crossing
            if span > 0.0:
                avg[i] = sense * _TWO_PI / span
