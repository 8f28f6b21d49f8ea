"""
One cycle of the stick-slip motion at constant motor speed (Sec. 5.2-5.3, Eq. 17-39).

The reduced problem (``critical_speeds.ReducedProblem``) is solved in closed
form.  With lambda = mu k Q / (P rho), s = asin(lambda) and u = dx/dtheta
(x' = w u), the characteristic angles are (cf. Eq. 18-19)

    theta_1 = beta + s             forward sliding starts (F_f = 0, rising)
    gamma   = beta + pi - s        F_f falls through zero: deceleration
    theta_3 = pi + s - beta        F_r falls through zero: reverse sliding could start

The forward phase starts from rest at theta_1:

    u(theta) = (m r rho / I) [-lambda (theta - theta_1) - cos(theta - beta) + cos(s)]

and ends at theta_2, the root of u in (gamma, theta_1 + 2 pi) (u(theta_1 +
2 pi) = -2 pi lambda m r rho / I < 0, so it always exists).

* theta_2 < theta_3 (w <= omega_c), closed orbit (Sec. 5.2): stuck until theta_3, reverse
  phase from rest at theta_3 to theta_4, stuck until theta_1 + 2 pi.
  F_r(theta_3 + xi) = -F_f(theta_1 + xi), so the reverse excursion mirrors
  the forward one and the net step is zero (computed, not imposed).
* theta_2 >= theta_3, locomotion (Sec. 5.3): reverse sliding starts from rest
  at theta_2 (the paper's theta_2 = theta_3), with

    u_r(theta) = (m r rho / I) [lambda (theta - theta_r) - cos(theta + beta) + cos(theta_r + beta)]

  (theta_r the reverse start) until theta_4 < theta_1 + 2 pi.  Otherwise
  (not reached for Table 2 below tipping) the regime is not covered.

The displacements are the integrals of u once more (closed forms in
``_forward_integral`` / ``_reverse_integral``): metres per cycle for
translation, radians per cycle for rotation.

Findings about the printed equations:

* Eq. 20-21 are right apart from the inertia: M + 3m here (the paper's M).
* Eq. 22 has a misprint: its first term must be mu g (3m + M) psi (the angle
  past theta_3), not ... phi; with that, Eq. 23 holds exactly.
* Eq. 25-26: the prefactor must be (2 M w^2)^-1, not (M w)^-1 (dimensions:
  x = integral of v dtheta / w).  With it, x_f = -x_r as the paper says.
* Eq. 35-36 double-count: Eq. 35 integrates the acceleration with a factor
  1/(M w) (it should be 1/w for an acceleration or 1/(M w) for a force), and
  Eq. 36 divides by M w^2 again; x = (1/(M w^2)) double integral of F.
* Eq. 38 is correct for the locomotion regime (theta_2 = theta_3 is the start
  of the reverse phase) once M is read as the inertia M + 3m:
  :func:`eq38_x_total` reproduces :func:`x_total` to rounding.
* Eq. 39 is also correct with I = I_zz + 3m(2aH)^2 and the coordinates
  d_1 = sqrt(3) a H, d_2 = a H of motor D (sqrt(3) d_1 + 3 d_2 = 6 a H, three
  times the motor radius): :func:`eq39_psi_total`.
"""

from dataclasses import dataclass
import functools
import math

from ._optimize import brentq
from .critical_speeds import as_platform, check_speed, rad_s_to_rpm, reduced_problem, \
    upper_limit

__all__ = [
    'CycleSolution', 'covered_limit', 'eq38_x_total', 'eq39_psi_total', 'psi_total',
    'solve_cycle', 'x_total',
]

_TWO_PI = 2.0 * math.pi
_XTOL = 1e-14  # absolute tolerance of the angles [rad]


@dataclass(frozen=True)
class CycleSolution:
    """
    Characteristic angles [rad] and displacements of one cycle at speed ``omega``.

    ``forward``, ``reverse`` and ``total`` are in m (translation) or rad
    (rotation) per cycle.  ``theta3`` is where reverse sliding could start
    (F_r = 0); in locomotion the reverse phase starts at ``theta2``
    (:attr:`reverse_start`).  The angles are NaN in the static mode.
    """

    omega: float
    theta1: float
    gamma: float
    theta2: float
    theta3: float
    theta4: float
    forward: float
    reverse: float
    total: float
    mode: str
    kind: str = 'translation'

    @property
    def reverse_start(self):
        """Angle at which the reverse phase starts: max(theta2, theta3)."""
        return max(self.theta2, self.theta3)


def _forward_integral(lam, cs, theta1, theta2, beta):
    """Normalised integral of u over the forward phase [theta1, theta2]."""
    d = theta2 - theta1
    return -0.5 * lam * d * d - (math.sin(theta2 - beta) - math.sin(theta1 - beta)) + cs * d


def _reverse_integral(lam, theta_r, theta4, beta):
    """Normalised integral of u_r over the reverse phase [theta_r, theta4]."""
    d = theta4 - theta_r
    return (0.5 * lam * d * d - (math.sin(theta4 + beta) - math.sin(theta_r + beta))
            + math.cos(theta_r + beta) * d)


class _Angles:
    """Characteristic angles of one cycle in the normalised problem (internal)."""

    __slots__ = ('lam', 'cs', 'beta', 'theta1', 'gamma', 'theta2', 'theta3', 'delta',
                 'theta_r', 'mode', 'problem')

    def __init__(self, problem, w):
        lam = problem.slip_ratio(w)
        beta = problem.beta
        s = math.asin(lam)
        self.problem, self.lam, self.beta = problem, lam, beta
        self.cs = math.sqrt((1.0 - lam) * (1.0 + lam))  # cos(s) = cos(theta1 - beta)
        self.theta1 = beta + s
        self.gamma = beta + math.pi - s
        self.theta3 = math.pi + s - beta
        self.delta = _TWO_PI - s - beta  # F_r rises through zero: reverse deceleration
        self.theta2 = brentq(self.u_forward, self.gamma, self.theta1 + _TWO_PI, xtol=_XTOL)
        # theta2 < theta3 exactly when w < omega_c; the mode is decided on w so that
        # it agrees with classify() at omega_c, where theta2 = theta3 up to rounding
        if w <= problem.omega_c:
            self.mode, self.theta_r = 'closed_orbit', self.theta3
        else:
            self.mode, self.theta_r = 'locomotion', max(self.theta2, self.theta3)

    def u_forward(self, theta):
        """Normalised forward velocity dx/dtheta from rest at theta1."""
        return -self.lam * (theta - self.theta1) - math.cos(theta - self.beta) + self.cs

    def u_reverse(self, theta):
        """Normalised reverse velocity dx/dtheta from rest at theta_r."""
        return (self.lam * (theta - self.theta_r) - math.cos(theta + self.beta)
                + math.cos(self.theta_r + self.beta))

    def margin(self):
        """Positive iff the cycle has a reverse phase that ends before theta1 + 2 pi."""
        end = self.theta1 + _TWO_PI
        if self.theta2 >= self.delta:
            return self.delta - self.theta2
        return self.u_reverse(end)


def _margin(problem, w):
    return _Angles(problem, w).margin()


@functools.lru_cache(maxsize=256)
def _covered_limit(problem, upper, samples=64):
    low = problem.omega_c
    if not low < upper:
        return upper
    grid = [low + (upper - low) * i / samples for i in range(1, samples + 1)]
    prev = low
    for w in grid:
        if w >= upper:
            break
        if _margin(problem, w) <= 0.0:
            return brentq(lambda x: _margin(problem, x), prev, w, xtol=1e-9)
        prev = w
    return upper


def covered_limit(platform, kind='translation'):
    """
    Speed [rad/s] up to which the cycle is solved: the upper limit, or lower if not covered.

    For small mu the reverse phase lasts beyond theta1 + 2 pi (the platform
    no longer sticks once per cycle) below omega_tip / omega_hop; that regime
    is not covered and :func:`solve_cycle` raises there.
    """
    return _covered_limit(reduced_problem(platform, kind), upper_limit(platform, kind))


def solve_cycle(platform, omega, kind='translation'):
    """
    Solve one cycle at motor speed ``omega`` [rad/s; the sign is ignored].

    Below omega_sl the mode is 'static' (no sliding, total 0).  At or above
    omega_tip (translation) / omega_hop (rotation) ValueError: the platform
    tips or hops and the planar model no longer holds.  ValueError also where
    the stick-slip cycle is not covered (:func:`covered_limit`).
    """
    w = check_speed(omega)
    problem = reduced_problem(platform, kind)
    limit = upper_limit(platform, kind)
    if w >= limit:
        what = 'omega_tip' if kind == 'translation' else 'omega_hop'
        raise ValueError(
            f'omega = {w:.6g} rad/s ({rad_s_to_rpm(w):.1f} rpm) is at or above {what} = '
            f'{limit:.6g} rad/s ({rad_s_to_rpm(limit):.1f} rpm); the {kind} cycle is '
            f'solved for |omega| in [0, {limit:.6g}) rad/s')
    nan = math.nan
    if w == 0.0 or problem.slip_ratio(w) >= 1.0:
        return CycleSolution(w, nan, nan, nan, nan, nan, 0.0, 0.0, 0.0, 'static', kind)
    g = _Angles(problem, w)
    end = g.theta1 + _TWO_PI
    if g.margin() <= 0.0:
        top = _covered_limit(problem, limit)
        reason = ('the forward phase ends after the reverse force turned positive again'
                  if g.theta2 >= g.delta else 'the reverse phase would last beyond theta1 + 2 pi')
        raise ValueError(
            f'omega = {w:.6g} rad/s ({rad_s_to_rpm(w):.1f} rpm), {kind}: {reason}; this '
            f'regime is not covered; the cycle is solved for |omega| in [0, {top:.6g}) rad/s '
            f'({rad_s_to_rpm(top):.1f} rpm)')
    theta4 = brentq(g.u_reverse, g.delta, end, xtol=_XTOL)
    scale = problem.length_scale
    forward = scale * _forward_integral(g.lam, g.cs, g.theta1, g.theta2, g.beta)
    reverse = scale * _reverse_integral(g.lam, g.theta_r, theta4, g.beta)
    return CycleSolution(w, g.theta1, g.gamma, g.theta2, g.theta3, theta4, forward, reverse,
                         forward + reverse, g.mode, kind)


def x_total(platform, omega):
    """Net step of the D/F translation per cycle [m] (Eq. 38); 0 below omega_c."""
    return solve_cycle(platform, omega, 'translation').total


def psi_total(platform, omega):
    """Net rotation per cycle with all motors at +omega [rad] (Eq. 39); 0 below omega_c."""
    return solve_cycle(platform, omega, 'rotation').total


def eq38_x_total(platform, omega, theta1, theta2, theta4):
    """
    Eq. 38 as printed, with the paper's M read as the inertia M + 3m [m].

    theta2 is the end of the forward phase and the start of the reverse phase
    (locomotion: the paper's theta2 = theta3); theta4 ends the reverse phase.
    """
    p = as_platform(platform)
    w = check_speed(omega)
    t1, t2, t4 = theta1, theta2, theta4
    mu, sqrt3 = p.mu, math.sqrt(3.0)
    cos, sin = math.cos, math.sin
    return 1.0 / (2.0 * p.horizontal_inertia * w ** 2) * (
        -mu * p.g * (3.0 * p.m + p.M) * (t1 - t4) * (t1 - 2.0 * t2 + t4)
        + 2.0 * p.m * p.r * w ** 2 * (
            -2.0 * mu * (cos(t1) - 2.0 * cos(t2) + cos(t4) + (t1 - t2) * sin(t1)
                         - (t2 - t4) * sin(t2))
            + sqrt3 * ((-t1 + t2) * cos(t1) - (t2 - t4) * cos(t2) + sin(t1) - sin(t4))))


def eq39_psi_total(platform, omega, theta1, theta2, theta4):
    """
    Eq. 39 as printed, with I = I_zz + 3m(2aH)^2, d_1 = sqrt(3) a H, d_2 = a H [rad].

    (d_1, d_2) are taken as the y and x coordinates of motor D at radius 2aH.
    """
    p = as_platform(platform)
    w = check_speed(omega)
    t1, t2, t4 = theta1, theta2, theta4
    H, mr, cos, sin = p.H, p.m * p.r, math.cos, math.sin
    d1, d2 = math.sqrt(3.0) * p.a * H, p.a * H
    return 1.0 / (3.0 * p.rotational_inertia * w ** 2) * (
        p.mu * H * (
            -p.g * (3.0 * p.m + p.M) * (t1 - t4) * (t1 - 2.0 * t2 + t4)
            - 6.0 * mr * w ** 2 * (cos(t1) - 2.0 * cos(t2) + cos(t4) + (t1 - t2) * sin(t1)
                                   - (t2 - t4) * sin(t2)))
        - 3.0 * mr * w ** 2 * ((t1 - t2) * cos(t1) + (t2 - t4) * cos(t2) - sin(t1) + sin(t4))
        * (math.sqrt(3.0) * d1 + 3.0 * d2))
