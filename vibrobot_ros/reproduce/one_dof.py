"""
The 1-DOF platform of the motion principle (Sec. 2, Fig. 1-2), solved exactly.

A platform of mass M slides along y on two supports A and B; a motor O on
it spins an eccentric mass m at radius r with constant speed w
(counterclockwise, theta = w t, theta = 0 with the mass at its lowest
point).  The paper's Eq. 1-5:

    f_oy = m r w^2 sin(theta)                                  (Eq. 1)
    f_oz = -m g - m r w^2 cos(theta)                           (Eq. 1, corrected)
    (M + m) y'' = f_oy - f_fr                                  (Eq. 2)
    f_C = mu (f_az + f_bz) = mu (M g - f_oz)                   (Eq. 4)
        = mu ((M + m) g + m r w^2 cos(theta))
    f_fr = f_C sgn(y')          sliding                        (Eq. 3)
         = f_oy                 stuck, |f_oy| <= f_C
         = f_C sgn(f_oy)        starting to slide, |f_oy| > f_C

Two readings: Eq. 1 prints ``f_oz = -mg = mr w^2 cos(theta)``, where the
second "=" must be a minus (the vertical force of Eq. 6 is
-m g - m r w^2 cos(theta)); and Eq. 2 writes M y'', but the mass rides on
the platform, so the inertia is M + m (as ``Platform.horizontal_inertia``
uses M + 3m for the 3-DOF platform).

Within a motion phase (stuck, sliding forward, sliding backward) the forces
are trigonometric in theta, so velocity and position are closed-form
(``_Phase``).  The phase changes are found exactly: a stuck platform starts
to slide where +-f_oy - f_C crosses zero upwards, in closed form
theta = beta + asin(lambda) (forward) and pi - beta + asin(lambda)
(backward), with beta = atan(mu), lambda = mu (M + m) g / (m r w^2
sqrt(1 + mu^2)) -- the 1-DOF form of Eq. 18; a sliding platform stops at
the root of its closed-form velocity (bracketed on a grid, then Brent's
method to 1e-15 rad), and at a stop it sticks if |f_oy| <= f_C, else it
slides back at once (the locomotion case theta_2 = theta_3 of Sec. 5.3).
No smoothing, no time stepping.

The paper gives no parameters for Fig. 2.  The defaults use Table 2's
eccentric mass, radius and mu on a platform of M = 0.04 kg (one third of
Table 2's base, the share of one motor) at 9000 rpm, which lies between
this platform's closed-orbit limit and its hopping speed, so the figure
shows the sticking, the reversal and the net forward step the paper
describes.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from scipy.optimize import brentq

__all__ = ['OneDof', 'OneDofRun', 'OneDofPhase']

_TWO_PI = 2.0 * math.pi
_GRID = _TWO_PI / 512.0   # bracketing grid of the stop search [rad]
_XTOL = 1e-15             # absolute tolerance of event angles [rad]


@dataclass(frozen=True)
class OneDofPhase:
    """One motion phase from angle ``theta0``: direction 0 (stuck), +1 or -1 (sliding)."""

    theta0: float
    direction: int
    v0: float
    y0: float


@dataclass
class OneDofRun:
    """Exact solution: phases, events (t, kind, direction) and the sampled signals."""

    model: 'OneDof'
    phases: list
    events: list
    t: np.ndarray = field(default=None)
    theta: np.ndarray = field(default=None)
    normal: np.ndarray = field(default=None)       # f_az + f_bz = (M + m) g + m r w^2 cos
    coulomb: np.ndarray = field(default=None)      # f_C (Eq. 4)
    actuation: np.ndarray = field(default=None)    # f_oy (Eq. 1)
    friction: np.ndarray = field(default=None)     # f_fr (Eq. 3)
    acceleration: np.ndarray = field(default=None)
    velocity: np.ndarray = field(default=None)
    position: np.ndarray = field(default=None)
    direction: np.ndarray = field(default=None)    # motion phase per sample

    def cycle_positions(self):
        """Position at theta = 2 pi k for every whole cycle run [m]."""
        n = int(math.floor(self.theta[-1] / _TWO_PI + 1e-9))
        return np.array([self.model.state_at(self, k * _TWO_PI)[1] for k in range(n + 1)])


@dataclass(frozen=True)
class OneDof:
    """
    The 1-DOF platform of Fig. 1 with one eccentric-mass motor.

    M: platform mass [kg]; m, r: eccentric mass [kg] and radius [m];
    mu: Coulomb coefficient; g [m/s^2]; omega: motor speed [rad/s], > 0
    (counterclockwise).
    """

    M: float = 0.04
    m: float = 0.00021
    r: float = 0.00177
    mu: float = 0.5
    g: float = 9.81
    omega: float = 9000.0 * _TWO_PI / 60.0

    def __post_init__(self):
        for name in ('M', 'm', 'r', 'mu', 'g', 'omega'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'1-DOF model: {name} must be a positive number, got {value!r}')
        if self.load >= self.weight:
            raise ValueError(
                f'1-DOF model: m r w^2 = {self.load:.4g} N >= (M + m) g = {self.weight:.4g} N; '
                f'the platform hops (normal force reaches zero) and Eq. 2 no longer holds')

    # -- constants -------------------------------------------------------------
    @property
    def inertia(self):
        """Mass resisting horizontal acceleration: M + m (the mass rides on the platform)."""
        return self.M + self.m

    @property
    def weight(self):
        """Weight on the supports: (M + m) g."""
        return (self.M + self.m) * self.g

    @property
    def load(self):
        """Centripetal load P = m r w^2 [N]."""
        return self.m * self.r * self.omega ** 2

    @property
    def beta(self):
        """Phase of the Coulomb modulation: atan(mu)."""
        return math.atan(self.mu)

    @property
    def slip_ratio(self):
        """Return lambda = mu (M + m) g / (P sqrt(1 + mu^2)); the platform slides iff < 1."""
        return self.mu * self.weight / (self.load * math.hypot(1.0, self.mu))

    @property
    def omega_sl(self):
        """Lowest sliding speed, the 1-DOF form of Eq. 15 [rad/s]."""
        return math.sqrt(self.mu * self.weight / (self.m * self.r * math.hypot(1.0, self.mu)))

    @property
    def omega_hop(self):
        """Speed at which the normal force reaches zero at theta = pi [rad/s]."""
        return math.sqrt(self.weight / (self.m * self.r))

    @property
    def period(self):
        """One revolution [s]."""
        return _TWO_PI / self.omega

    # -- forces ------------------------------------------------------------------
    def actuation(self, theta):
        """Horizontal actuation force f_oy (Eq. 1) [N]."""
        return self.load * np.sin(theta)

    def normal(self, theta):
        """Sum of the support reactions f_az + f_bz = (M + m) g + m r w^2 cos(theta) [N]."""
        return self.weight + self.load * np.cos(theta)

    def coulomb(self, theta):
        """Coulomb level f_C = mu (f_az + f_bz) (Eq. 4) [N]."""
        return self.mu * self.normal(theta)

    def slip_angles(self):
        """
        Angles in [0, 2 pi) where a stuck platform starts to slide forward / backward [rad].

        f_oy - f_C = P rho sin(theta - beta) - mu (M + m) g rises through 0 at
        beta + asin(lambda); -f_oy - f_C at pi - beta + asin(lambda).  None
        when lambda >= 1 (static mode).
        """
        lam = self.slip_ratio
        if lam >= 1.0:
            return None
        s = math.asin(lam)
        return ((self.beta + s) % _TWO_PI, (math.pi - self.beta + s) % _TWO_PI)

    # -- closed-form motion within a phase ---------------------------------------
    def _v(self, ph, theta):
        """Velocity at ``theta`` in phase ``ph`` [m/s]."""
        if ph.direction == 0:
            return 0.0
        P, t0, sg = self.load, ph.theta0, ph.direction
        d = theta - t0
        impulse = P * (math.cos(t0) - np.cos(theta)) - sg * self.mu * (
            self.weight * d + P * (np.sin(theta) - math.sin(t0)))
        return ph.v0 + impulse / (self.inertia * self.omega)

    def _y(self, ph, theta):
        """Position at ``theta`` in phase ``ph`` [m]."""
        if ph.direction == 0:
            return ph.y0 + 0.0 * theta
        P, t0, sg, w = self.load, ph.theta0, ph.direction, self.omega
        d = theta - t0
        drive = P * (d * math.cos(t0) - (np.sin(theta) - math.sin(t0)))
        fric = self.mu * (0.5 * self.weight * d * d
                          + P * (math.cos(t0) - np.cos(theta) - d * math.sin(t0)))
        return ph.y0 + ph.v0 * d / w + (drive - sg * fric) / (self.inertia * w * w)

    def _next_slip(self, theta0):
        """First angle > theta0 where the stuck platform slides, and the direction."""
        angles = self.slip_angles()
        if angles is None:
            return math.inf, 0
        best = (math.inf, 0)
        base = math.floor(theta0 / _TWO_PI) * _TWO_PI
        for k in (0, 1):
            for a, sg in zip(angles, (1, -1)):
                cand = base + k * _TWO_PI + a
                if cand > theta0 + 1e-15 and cand < best[0]:
                    best = (cand, sg)
        return best

    def _stop(self, ph):
        """Angle > theta0 at which the sliding phase ``ph`` comes to rest."""
        sg = ph.direction

        def root(lo, hi):
            return brentq(lambda x: self._v(ph, x), lo, hi, xtol=_XTOL, rtol=1e-15)
        first = ph.theta0 + _GRID
        if sg * self._v(ph, first) <= 0.0:
            # a phase shorter than the grid (just above omega_sl): find a moving point
            h = 0.5 * _GRID
            while h > 1e-12:
                if sg * self._v(ph, ph.theta0 + h) > 0.0:
                    return root(ph.theta0 + h, first)
                h *= 0.5
            return ph.theta0 + 1e-12
        a = first
        for k in range(2, int(4 * _TWO_PI / _GRID) + 1):
            b = ph.theta0 + k * _GRID
            if sg * self._v(ph, b) <= 0.0:
                return root(a, b)
            a = b
        raise ValueError('1-DOF model: the platform slides for more than two cycles without '
                         'stopping; the stick-slip cycle is not covered (mu too small?)')

    # -- solution -----------------------------------------------------------------
    def solve(self, cycles=3.0, samples_per_cycle=512):
        """Run from rest at theta = 0 for ``cycles`` revolutions; return a :class:`OneDofRun`."""
        if not (math.isfinite(cycles) and 0 < cycles <= 1000):
            raise ValueError(f'cycles must be in (0, 1000], got {cycles!r}')
        end = cycles * _TWO_PI
        phases = [OneDofPhase(0.0, 0, 0.0, 0.0)]
        events = []
        while True:
            ph = phases[-1]
            if ph.direction == 0:
                nxt, sg = self._next_slip(ph.theta0)
                if nxt >= end:
                    break
                phases.append(OneDofPhase(nxt, sg, 0.0, ph.y0))
                events.append((nxt / self.omega, 'slip', sg))
                continue
            stop = self._stop(ph)
            if stop >= end:
                break
            y = float(self._y(ph, stop))
            f = float(self.actuation(stop))
            if abs(f) <= float(self.coulomb(stop)):
                phases.append(OneDofPhase(stop, 0, 0.0, y))
                events.append((stop / self.omega, 'stick', 0))
            else:
                sg = 1 if f > 0.0 else -1
                phases.append(OneDofPhase(stop, sg, 0.0, y))
                events.append((stop / self.omega, 'reverse', sg))
        run = OneDofRun(self, phases, events)
        n = int(round(cycles * samples_per_cycle)) + 1
        theta = np.linspace(0.0, end, n)
        # the events themselves are samples too, so the kinks and flat parts are exact
        theta = np.union1d(theta, [ph.theta0 for ph in phases])
        self._fill(run, theta)
        return run

    def state_at(self, run, theta):
        """(velocity, position, direction) of ``run`` at angle ``theta``."""
        starts = [ph.theta0 for ph in run.phases]
        k = max(0, int(np.searchsorted(starts, theta, side='right')) - 1)
        ph = run.phases[k]
        return float(self._v(ph, theta)), float(self._y(ph, theta)), ph.direction

    def _fill(self, run, theta):
        starts = np.array([ph.theta0 for ph in run.phases])
        idx = np.maximum(np.searchsorted(starts, theta, side='right') - 1, 0)
        v = np.zeros_like(theta)
        y = np.zeros_like(theta)
        d = np.zeros(theta.shape, dtype=int)
        for k, ph in enumerate(run.phases):
            sel = idx == k
            if not np.any(sel):
                continue
            v[sel] = self._v(ph, theta[sel])
            y[sel] = self._y(ph, theta[sel])
            d[sel] = ph.direction
        f_oy = self.actuation(theta)
        f_c = self.coulomb(theta)
        f_fr = np.where(d == 0, f_oy, d * f_c)
        run.t = theta / self.omega
        run.theta = theta
        run.normal = self.normal(theta)
        run.coulomb = f_c
        run.actuation = f_oy
        run.friction = f_fr
        run.acceleration = (f_oy - f_fr) / self.inertia
        run.velocity = v
        run.position = y
        run.direction = d
