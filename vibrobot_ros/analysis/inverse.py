"""
Open-loop inverse: the motor speed that gives a requested step per cycle (Sec. 8, Eq. 41).

The paper inverts omega -> x_total (Eq. 38) and omega -> psi_total (Eq. 39)
numerically, by Newton-Raphson on the four equations (Eq. 41)

    f1(theta1, omega)                  = 0   sliding starts (Eq. 13, F_f = 0)
    f2(theta1, theta2, omega)          = 0   v_forward(theta2) = 0
    f3(theta2, theta4, omega)          = 0   v_reverse(theta4) = 0
    f4(theta1, theta2, theta4, omega)  = 0   step (Eq. 38 / 39) = target

with initial guesses from the physics of the mode and a sparse look-up
table.  Here the four equations are those of the reduced problem of
``critical_speeds`` (translation and rotation alike; see ``cycle.py`` for the
corrections of the printed equations), in the normalised form of ``cycle.py``
with lambda = mu k Q / (m r rho omega^2) and beta = atan2(mu k n, A):

    f1 = sin(theta1 - beta) - lambda
    f2 = -lambda (theta2 - theta1) - cos(theta2 - beta) + cos(theta1 - beta)
    f3 = lambda (theta4 - theta2) - cos(theta4 + beta) + cos(theta2 + beta)
    f4 = F(theta1, theta2) + R(theta2, theta4) - target / L

F and R are the normalised forward and reverse excursions (``cycle.py``'s
``_forward_integral`` / ``_reverse_integral`` with cos(s) = cos(theta1 -
beta)), L = m r rho / I the length scale; L (F + R) is Eq. 38 (translation,
with M read as M + 3m) or Eq. 39 (rotation) -- the tests check it against
``cycle.eq38_x_total`` / ``eq39_psi_total``.  The Jacobian is analytic.
Unknowns are (theta1, theta2, theta4, q = omega / omega_c).

Initial guesses: a look-up table of 24 speeds evenly spaced over the
locomotion range [omega_c, omega_max], solved once per platform, kind and
margin by ``cycle.solve_cycle`` (``functools.lru_cache``), gives omega,
theta2 and theta4 by linear interpolation in sqrt(step) (step grows as
(omega - omega_c)^2 from omega_c, so omega is close to linear in
sqrt(step)); theta1 then follows from f1 in closed form (the rising branch,
theta1 - beta in (0, pi/2): the physics of the mode), and the guesses of
theta2 and theta4 are kept in their regions, theta2 in [theta3, delta) and
theta4 in (delta, theta1 + 2 pi).  Newton steps are halved while an iterate
leaves the physical region (lambda >= 1 or the angles out of order).  It
converges in 1-3 iterations; a bracketing solve (brentq on
``cycle.solve_cycle``) backs it up should it ever fail.

Locomotion range: omega in [omega_c, omega_max], omega_max = (1 - margin)
omega_tip (translation) or (1 - margin) omega_hop (rotation), the driver's
``speed_margin`` (default 3 %), and no higher than ``cycle.covered_limit``.
The step grows strictly monotonically with omega on it (checked on a dense
grid by the tests for Table 2), from 0 at omega_c to step_max at omega_max,
so every step in (0, step_max] has exactly one speed.  For Table 2 with the
3 % margin: translation (0, 1.0456 um] at 9685.6-10,429 rpm, rotation
(0, 0.15068 mrad] at 8876.5-9542.2 rpm.  Requests above step_max raise
:class:`InfeasibleStep` naming the range; nothing is clamped or extrapolated.

Accuracy: the forward check (``cycle.solve_cycle(omega).total`` against the
target) agrees to 1e-12 relative for steps above ~1e-3 step_max.  Below
that the forward function itself limits it: Eq. 38 / 39 is the difference of
a forward and a reverse excursion of ~1.5 um (7e-5 rad), each carrying
rounding of ~1e-21 m (~1e-19 rad), and the step depends on omega as
(omega - omega_c)^2, so a double-precision omega cannot resolve much
smaller steps.  ``InverseSolution.residual`` reports the achieved relative
residual.
"""

from dataclasses import dataclass
import functools
import math
import numbers

from ._optimize import brentq
from .critical_speeds import as_platform, KINDS, rad_s_to_rpm, reduced_problem, upper_limit
from .cycle import covered_limit, solve_cycle

__all__ = [
    'DEFAULT_SPEED_MARGIN', 'InfeasibleStep', 'InverseSolution', 'StepRange', 'format_step',
    'inverse_step', 'locomotion_range', 'step_at',
]

DEFAULT_SPEED_MARGIN = 0.03  # the driver's ``speed_margin`` default
TABLE_POINTS = 24            # speeds of the sparse look-up table (Sec. 8)
MAX_ITERATIONS = 30
_TWO_PI = 2.0 * math.pi
# Newton stops after an update below _STEP_TOL (quadratic convergence: the next one
# would be at the rounding level)
_STEP_TOL = 1e-10


def _check_kind(kind):
    if kind not in KINDS:
        raise ValueError(f'kind = {kind!r}; valid kinds: {", ".join(map(repr, KINDS))}')


def _check_margin(margin):
    if isinstance(margin, bool) or not isinstance(margin, (int, float)):
        raise ValueError(f'margin must be a number in [0, 1), got {margin!r}')
    margin = float(margin)
    if not (math.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f'margin = {margin!r} must be in [0, 1) (fraction below '
                         'omega_tip / omega_hop)')
    return margin


def format_step(value, kind):
    """Format a step [m or rad] in the request's units: 'X µm (Y m)' or 'X mrad (Y rad)'."""
    if kind == 'translation':
        return f'{value * 1e6:.6g} µm ({value:.6g} m)'
    return f'{value * 1e3:.6g} mrad ({value:.6g} rad)'


@dataclass(frozen=True)
class StepRange:
    """
    Locomotion range of one kind of motion.

    omega in rad/s, steps in m (translation) or rad (rotation) per cycle.
    ``omega_min`` is omega_c, where the step is ``step_min`` = 0; the
    reachable steps are (0, step_max], each at exactly one speed (the step
    grows strictly monotonically with omega).  ``upper`` is omega_tip or
    omega_hop and ``margin`` the fraction omega_max stays below it.
    """

    kind: str
    omega_min: float
    omega_max: float
    step_min: float
    step_max: float
    upper: float = math.nan
    margin: float = DEFAULT_SPEED_MARGIN

    @property
    def feasible(self):
        """True if the range holds any step (omega_max > omega_c)."""
        return self.step_max > 0.0

    @property
    def unit(self):
        """SI unit of the steps: 'm' or 'rad'."""
        return 'm' if self.kind == 'translation' else 'rad'

    def contains(self, step):
        """Return True if ``step`` [m or rad] lies in (0, step_max]."""
        return 0.0 < step <= self.step_max

    def describe(self):
        """Text of the range in the request's units and SI, with the speeds in rpm."""
        upper = 'omega_tip' if self.kind == 'translation' else 'omega_hop'
        if not self.feasible:
            return (f'no {self.kind} is possible: omega_max = {rad_s_to_rpm(self.omega_max):.1f}'
                    f' rpm ({100 * self.margin:.3g} % below {upper}) is not above omega_c = '
                    f'{rad_s_to_rpm(self.omega_min):.1f} rpm')
        return (f'the achievable {self.kind} step is (0, {format_step(self.step_max, self.kind)}]'
                f' per cycle, at omega in ({rad_s_to_rpm(self.omega_min):.1f}, '
                f'{rad_s_to_rpm(self.omega_max):.1f}] rpm (omega_c to '
                f'{100 * self.margin:.3g} % below {upper})')


class InfeasibleStep(ValueError):
    """A requested step outside the locomotion range; ``range`` is the :class:`StepRange`."""

    def __init__(self, kind, step, step_range):
        self.kind = kind
        self.step = step
        self.range = step_range
        super().__init__(f'{kind} step {format_step(step, kind)} per cycle is not achievable: '
                         f'{step_range.describe()}')


@dataclass(frozen=True)
class InverseSolution:
    """
    Speed and characteristic angles [rad] of the cycle with the requested step.

    ``step`` is the target [m or rad per cycle], ``omega`` the motor speed
    [rad/s], ``iterations`` the Newton-Raphson iterations, ``theta1`` the
    start of forward sliding, ``theta2`` its end (= start of the reverse
    phase), ``theta4`` the end of the reverse phase, ``residual`` the
    relative error of the forward check,
    ``cycle.solve_cycle(omega).total / step - 1``.
    """

    kind: str
    step: float
    omega: float
    iterations: int
    theta1: float
    theta2: float
    theta4: float
    residual: float

    @property
    def omega_rpm(self):
        """Motor speed [rpm]."""
        return rad_s_to_rpm(self.omega)


class _Table:
    """Sparse look-up table of one platform, kind and margin (internal)."""

    def __init__(self, platform, kind, margin):
        problem = reduced_problem(platform, kind)
        self.problem = problem
        self.kind = kind
        self.beta = problem.beta
        self.lam_coef = problem.static_friction / (problem.mr * problem.rho)  # lambda omega^2
        self.scale = problem.length_scale
        low = problem.omega_c
        upper = upper_limit(platform, kind)
        high = min((1.0 - margin) * upper, covered_limit(platform, kind))
        if high >= upper:  # margin 0: the last representable speed below the limit
            high = math.nextafter(upper, 0.0)
        self.omega_c = low
        if high <= low:
            self.range = StepRange(kind, low, high, 0.0, 0.0, upper, margin)
            self.nodes = ()
            return
        nodes = []
        for i in range(TABLE_POINTS + 1):
            w = low if i == 0 else (high if i == TABLE_POINTS else
                                    low + (high - low) * i / TABLE_POINTS)
            c = solve_cycle(platform, w, kind)
            total = 0.0 if i == 0 else c.total  # the closed orbit at omega_c: no net step
            nodes.append((math.sqrt(max(total, 0.0)), w, c.reverse_start, c.theta4))
        self.nodes = tuple(nodes)
        self.range = StepRange(kind, low, high, 0.0, total, upper, margin)

    def guess(self, step):
        """Interpolated (omega, theta2, theta4) for ``step`` in (0, step_max]."""
        key = math.sqrt(step)
        nodes = self.nodes
        lo, hi = 0, len(nodes) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if nodes[mid][0] <= key:
                lo = mid
            else:
                hi = mid
        a, b = nodes[lo], nodes[hi]
        f = (key - a[0]) / (b[0] - a[0])
        return tuple(a[k] + f * (b[k] - a[k]) for k in (1, 2, 3))


@functools.lru_cache(maxsize=64)
def _table(platform, kind, margin):
    return _Table(platform, kind, margin)


def _get_table(platform, kind, margin):
    _check_kind(kind)
    return _table(as_platform(platform), kind, _check_margin(margin))


def locomotion_range(platform, kind='translation', margin=DEFAULT_SPEED_MARGIN):
    """
    Return the :class:`StepRange` of ``kind`` ('translation' or 'rotation').

    omega_min = omega_c, omega_max = (1 - margin) omega_tip / omega_hop
    (capped by ``cycle.covered_limit``), step_max = the step at omega_max.
    ``platform`` is a Params or Platform.
    """
    return _get_table(platform, kind, margin).range


def _residuals(beta, lam_coef, target_n, t1, t2, t4, q, omega_c):
    """Return (f, J) of Eq. 41 at (theta1, theta2, theta4, q = omega/omega_c)."""
    w = q * omega_c
    lam = lam_coef / (w * w)
    dlam = -2.0 * lam / q  # d lambda / d q
    s1, c1 = math.sin(t1 - beta), math.cos(t1 - beta)
    s2m, c2m = math.sin(t2 - beta), math.cos(t2 - beta)
    s2p, c2p = math.sin(t2 + beta), math.cos(t2 + beta)
    s4p, c4p = math.sin(t4 + beta), math.cos(t4 + beta)
    d, e = t2 - t1, t4 - t2
    f1 = s1 - lam
    f2 = -lam * d - c2m + c1
    f3 = lam * e - c4p + c2p
    forward = -0.5 * lam * d * d - s2m + s1 + c1 * d
    reverse = 0.5 * lam * e * e - s4p + s2p + c2p * e
    f4 = forward + reverse - target_n
    jac = (
        (c1, 0.0, 0.0, -dlam),
        (lam - s1, -lam + s2m, 0.0, -d * dlam),
        (0.0, -lam - s2p, lam + s4p, e * dlam),
        (d * (lam - s1), f2 - e * (lam + s2p), f3, 0.5 * (e * e - d * d) * dlam),
    )
    return (f1, f2, f3, f4), jac, lam


def _solve4(a, b):
    """Solve the 4x4 system a x = b by Gaussian elimination with partial pivoting."""
    m = [list(row) + [rhs] for row, rhs in zip(a, b)]
    n = 4
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(m[i][k]))
        if m[p][k] == 0.0:
            raise ZeroDivisionError('singular Jacobian')
        if p != k:
            m[k], m[p] = m[p], m[k]
        pivot = m[k]
        for i in range(k + 1, n):
            row = m[i]
            factor = row[k] / pivot[k]
            if factor != 0.0:
                for j in range(k, n + 1):
                    row[j] -= factor * pivot[j]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        row = m[i]
        acc = row[n] - sum(row[j] * x[j] for j in range(i + 1, n))
        x[i] = acc / row[i]
    return x


def _physical(beta, lam, t1, t2, t4):
    """Return True while an iterate stays in the region of the locomotion cycle."""
    return (0.0 < lam < 1.0 and beta < t1 < beta + 0.5 * math.pi and t1 < t2 < t4
            and t4 < t1 + _TWO_PI)


def _newton(table, step):
    """Return (theta1, theta2, theta4, omega, iterations), or None if Newton fails."""
    beta, lam_coef, omega_c = table.beta, table.lam_coef, table.omega_c
    w0, t2, t4 = table.guess(step)
    lam = lam_coef / (w0 * w0)
    s = math.asin(lam)
    t1 = beta + s                      # f1 in closed form: rising branch of F_f
    theta3 = math.pi + s - beta        # reverse sliding possible from here (theta2 >= theta3)
    delta = _TWO_PI - s - beta         # F_r rises through zero (theta2 < delta < theta4)
    t2 = min(max(t2, theta3), delta - 1e-9)
    t4 = min(max(t4, delta + 1e-9), t1 + _TWO_PI - 1e-9)
    z = [t1, t2, t4, w0 / omega_c]
    target_n = step / table.scale
    for it in range(1, MAX_ITERATIONS + 1):
        f, jac, _lam = _residuals(beta, lam_coef, target_n, *z, omega_c)
        try:
            dz = _solve4(jac, [-v for v in f])
        except ZeroDivisionError:
            return None
        size = max(abs(v) for v in dz)
        factor = 1.0
        for _ in range(40):
            cand = [zi + factor * di for zi, di in zip(z, dz)]
            q = cand[3]
            if q > 0.0 and _physical(beta, lam_coef / (q * omega_c) ** 2, *cand[:3]):
                break
            factor *= 0.5
        else:
            return None
        z = cand
        if factor == 1.0 and size < _STEP_TOL:
            return z[0], z[1], z[2], z[3] * omega_c, it
    return None


def _bracketed(platform, table, step):
    """Back-up: brentq on solve_cycle over the locomotion range."""
    kind = table.kind

    def g(w):
        return solve_cycle(platform, w, kind).total - step

    w = brentq(g, table.range.omega_min, table.range.omega_max, xtol=1e-15, rtol=8.9e-16)
    c = solve_cycle(platform, w, kind)
    return c.theta1, c.reverse_start, c.theta4, w


def _check_step(step, kind):
    unit = 'm' if kind == 'translation' else 'rad'
    if isinstance(step, bool) or not isinstance(step, numbers.Real):
        raise ValueError(f'step must be a number in {unit} per cycle, got {step!r}')
    step = float(step)
    if not math.isfinite(step):
        raise ValueError(f'step = {step!r} {unit} per cycle must be finite')
    if step <= 0.0:
        raise ValueError(f'step = {step!r} {unit} per cycle must be > 0 (the step size; the '
                         'direction or sense is chosen by the motor senses)')
    return step


def step_at(platform, omega, kind='translation'):
    """Net step per cycle [m or rad] at ``omega`` [rad/s]: ``cycle.solve_cycle(...).total``."""
    return solve_cycle(platform, omega, kind).total


def inverse_step(platform, step, kind='translation', margin=DEFAULT_SPEED_MARGIN):
    """
    Return the :class:`InverseSolution` with a step of ``step`` per cycle.

    ``step`` [m (translation) or rad (rotation) per cycle] must be > 0 and
    finite (else ValueError) and within the locomotion range of
    :func:`locomotion_range` (else :class:`InfeasibleStep`, which states the
    range).  ``platform`` is a Params or Platform.
    """
    _check_kind(kind)
    step = _check_step(step, kind)
    platform = as_platform(platform)
    table = _get_table(platform, kind, margin)
    rng = table.range
    if not rng.contains(step):
        raise InfeasibleStep(kind, step, rng)
    result = _newton(table, step)
    if result is None:  # not reached for Table 2; kept for other designs
        t1, t2, t4, w = _bracketed(platform, table, step)
        iterations = 0
    else:
        t1, t2, t4, w, iterations = result
    if w > rng.omega_max:  # rounding at step = step_max
        w = rng.omega_max
    total = solve_cycle(platform, w, kind).total
    return InverseSolution(kind, step, w, iterations, t1, t2, t4, total / step - 1.0)
