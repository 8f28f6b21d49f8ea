"""
Critical motor speeds of pure translation and pure rotation (Sec. 5, Eq. 12-33).

Both motions reduce to one degree of freedom (``ReducedProblem``).  With the
load P = m r w^2 of one eccentric mass and the weight Q = (M + 3m) g:

    drive           D(theta) = A P sin(theta)
    friction limit  C(theta) = mu k (Q + n P cos(theta))
    sliding         I w^2 x''(theta) = D - sgn(x') C;  stuck while |D| <= C

    translation (D = -w, F = +w, E off):  A = sqrt(3), k = 1,    n = 2, I = M + 3m
    rotation    (D = E = F = +w):         A = 6 a H,   k = 2H/3, n = 3, I = I_zz + 3m(2aH)^2

(the rotation moment is three tangential forces at the motor radius 2aH; the
three legs, equally loaded, slide tangentially at the leg radius 2H/3).  The
translational inertia is M + 3m, not the paper's M (Eq. 20): the eccentric
masses ride on the base (``Platform.horizontal_inertia``).

With rho = sqrt(A^2 + (mu k n)^2) and beta = atan2(mu k n, A) the forward
and reverse forces are

    F_f = D - C = -mu k Q + P rho sin(theta - beta)
    F_r = D + C = +mu k Q + P rho sin(theta + beta)

Findings about the printed equations (derived here from first principles):

* Eq. 13 is right.  Eq. 14 takes the wrong branch of the arctangent: the
  principal value of atan(-sqrt(3)/(2 mu)) lies in the 4th quadrant (-60 deg
  for mu = 0.5), where Eq. 13's denominator is negative.  The minimising
  angle is theta = beta + pi/2 = atan2(sqrt(3), -2 mu) (120 deg).
* Eq. 15 is right: omega_sl^2 = mu k Q / (m r rho); 8519.4 rpm for Table 2.
* Eq. 16 is garbled.  The rotation threshold is
  omega_sl_rot^2 = mu Q / (3 m r sqrt(9 a^2 + mu^2))
  = 2 g (3 + M/m) / (3 r sqrt(4 + 36 a^2 / mu^2)), so the printed
  ``(4 + a^2 mu^-1)`` should read ``(4 + 36 a^2 mu^-2)`` (motors at 2aH);
  as printed it gives 9803 rpm instead of 8272 rpm (a = 1/6).
* Eq. 28 does not give the 9685.6 rpm the paper quotes: as printed (2 m r)
  it gives 11,862 rpm.  Solving u(theta_3) = 0 with theta_3 - theta_1 =
  pi - 2 beta (Eq. 27, correct) in closed form gives
  tan(asin(lambda_c)) = 2 cos^2(beta) / (pi - 2 beta - sin(2 beta)), i.e. for
  translation omega_c^2 = mu Q sqrt(3 - 4 sqrt(3) mu c + (3 + 4 mu^2) c^2)
  / (3 m r), c = acot(2 mu / sqrt(3)): Eq. 28 with 3 m r in place of 2 m r.
  That is 9685.6 rpm.  omega_c does not depend on the inertia.
* Eq. 29-31 (tipping) are replaced by the rigid-body moment balance of
  ``physics.contact.normal_forces`` (``lift_off``).  Eq. 31 gives 9775 rpm
  for a = 1/6, below the paper's own locomotion example at 10,218 rpm; the
  balance about leg B gives 10,752 rpm (``omega_tip_closed_form``).
* Eq. 33 (hopping under rotation) is right.
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from ._optimize import minimize_scalar
from ..params import Motor, Params, Platform
from ..physics.actuation import motor_loads
from ..physics.contact import normal_forces
from ..physics.model import build_parameter_vector, LEG_NAMES

__all__ = [
    'KINDS', 'LiftOff', 'MODES', 'RPM', 'ROTATION', 'ReducedProblem', 'TRANSLATION_120',
    'TRANSLATION_240', 'TRANSLATION_X', 'as_platform', 'check_speed', 'classify',
    'critical_speeds', 'leg_normal_forces', 'lift_off', 'omega_c', 'omega_hop', 'omega_sl',
    'omega_tip', 'omega_tip_closed_form', 'omega_tip_forward_closed_form', 'rad_s_to_rpm',
    'reduced_problem', 'rpm_to_rad_s', 'upper_limit',
]

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm

KINDS = ('translation', 'rotation')
MODES = ('static', 'closed_orbit', 'locomotion', 'tipping', 'hopping')

# Senses of rotation of motors D, E, F (Sec. 3.2, Sec. 7.2): omega_i = sign_i w
# and theta_i = sign_i w t.
TRANSLATION_X = (-1.0, 0.0, 1.0)     # D = -w, F = +w: along +x
TRANSLATION_120 = (1.0, -1.0, 0.0)   # D = +w, E = -w: at 120 deg (Sec. 7.2)
TRANSLATION_240 = (0.0, 1.0, -1.0)   # E = +w, F = -w: at 240 deg
ROTATION = (1.0, 1.0, 1.0)           # all at +w: counterclockwise rotation


def rpm_to_rad_s(rpm):
    """Convert a motor speed from rpm to rad/s."""
    return rpm * RPM


def rad_s_to_rpm(omega):
    """Convert a motor speed from rad/s to rpm."""
    return omega / RPM


def as_platform(obj):
    """Return the :class:`~vibrobot_ros.params.Platform` of ``obj`` (Platform or Params)."""
    if isinstance(obj, Params):
        return obj.platform
    if isinstance(obj, Platform):
        return obj
    raise TypeError(f'expected Platform or Params, got {type(obj).__name__}')


def check_speed(omega, name='omega'):
    """Return ``abs(omega)`` as float; ValueError unless it is a finite number [rad/s]."""
    if isinstance(omega, bool) or not isinstance(omega, (int, float, np.floating, np.integer)):
        raise ValueError(f'{name} must be a number in rad/s, got {omega!r}')
    omega = float(omega)
    if not math.isfinite(omega):
        raise ValueError(f'{name} = {omega!r} rad/s must be finite')
    return abs(omega)


def _check_kind(kind):
    if kind not in KINDS:
        raise ValueError(f'kind = {kind!r}; valid kinds: {", ".join(map(repr, KINDS))}')


@dataclass(frozen=True)
class ReducedProblem:
    """
    One-degree-of-freedom stick-slip problem of a pure translation or rotation.

    ``D(theta) = A P sin(theta)`` drives, ``C(theta) = mu k (Q + n P cos(theta))``
    is the friction limit, ``P = mr w^2``, ``Q = weight``; ``inertia`` resists
    the motion (kg for translation, kg m^2 for rotation).
    """

    kind: str
    A: float
    k: float
    n: float
    inertia: float
    mr: float
    weight: float
    mu: float

    @property
    def rho(self):
        """Amplitude of P sin(theta -+ beta) in F_f and F_r: sqrt(A^2 + (mu k n)^2)."""
        return math.hypot(self.A, self.mu * self.k * self.n)

    @property
    def beta(self):
        """Phase of the friction-limit modulation: atan2(mu k n, A)."""
        return math.atan2(self.mu * self.k * self.n, self.A)

    @property
    def static_friction(self):
        """Friction limit due to the weight alone: mu k Q."""
        return self.mu * self.k * self.weight

    @property
    def length_scale(self):
        """Displacement per unit of the normalised integrals: m r rho / I [m or rad]."""
        return self.mr * self.rho / self.inertia

    def load(self, omega):
        """Centripetal load P = m r w^2 of one eccentric mass [N]."""
        return self.mr * omega * omega

    def drive(self, theta, omega):
        """Drive D(theta) = A P sin(theta) (force [N] or moment [N m])."""
        return self.A * self.load(omega) * np.sin(theta)

    def friction_limit(self, theta, omega):
        """Coulomb limit C(theta) = mu k (Q + n P cos(theta))."""
        return self.mu * self.k * (self.weight + self.n * self.load(omega) * np.cos(theta))

    def forward_force(self, theta, omega):
        """Net force while sliding forward: F_f = D - C (Eq. 17)."""
        return self.drive(theta, omega) - self.friction_limit(theta, omega)

    def reverse_force(self, theta, omega):
        """Net force while sliding backward: F_r = D + C (Eq. 17)."""
        return self.drive(theta, omega) + self.friction_limit(theta, omega)

    def slip_ratio(self, omega):
        """Return lambda = mu k Q / (P rho); sliding is possible iff lambda < 1."""
        return self.static_friction / (self.load(omega) * self.rho)

    @property
    def omega_sl(self):
        """Speed above which sliding starts: omega_sl^2 = mu k Q / (m r rho) (Eq. 15) [rad/s]."""
        return math.sqrt(self.static_friction / (self.mr * self.rho))

    @property
    def theta_sl(self):
        """Angle of the first slip at omega_sl: beta + pi/2 (Eq. 14, corrected branch)."""
        return self.beta + 0.5 * math.pi

    @property
    def slip_ratio_c(self):
        """
        The slip ratio lambda at which theta_2 = theta_3 (upper end of the closed orbit).

        u(theta_3) = 0 with theta_3 - theta_1 = pi - 2 beta (Eq. 27) reads
        lambda (pi - 2 beta) = 2 cos(beta) cos(asin(lambda) - beta), so
        tan(asin(lambda)) = 2 cos^2(beta) / (pi - 2 beta - sin(2 beta)).
        """
        two_c2 = 2.0 * math.cos(self.beta) ** 2
        return two_c2 / math.hypot(math.pi - 2.0 * self.beta - math.sin(2.0 * self.beta), two_c2)

    @property
    def omega_c(self):
        """Upper end of the closed-orbit mode, theta_2 = theta_3 (replaces Eq. 28) [rad/s]."""
        return math.sqrt(self.static_friction / (self.mr * self.rho * self.slip_ratio_c))


@functools.lru_cache(maxsize=256)
def _reduced_problem(platform, kind):
    p = platform
    if kind == 'translation':
        return ReducedProblem(kind, math.sqrt(3.0), 1.0, 2.0, p.horizontal_inertia,
                              p.m * p.r, p.weight, p.mu)
    return ReducedProblem(kind, 3.0 * p.motor_radius, p.leg_radius, 3.0,
                          p.rotational_inertia, p.m * p.r, p.weight, p.mu)


def reduced_problem(platform, kind='translation'):
    """Reduced 1-DOF problem of ``kind`` ('translation' along +x or 'rotation')."""
    _check_kind(kind)
    return _reduced_problem(as_platform(platform), kind)


def omega_sl(platform, kind='translation'):
    """Lowest speed of sliding [rad/s]: Eq. 15 (translation), corrected Eq. 16 (rotation)."""
    return reduced_problem(platform, kind).omega_sl


def omega_c(platform, kind='translation'):
    """Upper end of the closed-orbit mode, where theta_2 = theta_3 [rad/s]."""
    return reduced_problem(platform, kind).omega_c


def omega_hop(platform):
    """
    Hopping speed of pure rotation [rad/s]: omega_hop^2 = (M + 3m) g / (3 m r) (Eq. 33).

    All three legs carry (M + 3m) g / 3 + m r w^2 cos(theta) (the axis moments
    and the moments of the tangential forces cancel), zero at theta = pi.
    """
    p = as_platform(platform)
    return math.sqrt(p.weight / (3.0 * p.m * p.r))


def omega_tip_closed_form(platform):
    """
    Tipping speed of the D/F translation about leg B (legs A and C lift) [rad/s].

    Moment balance about the y-axis through B (x = -2H/3) with N_A = N_C = 0:
    (2H/3) Q + m r w^2 [(2H/3)(2 + 3a) cos(theta) + sqrt(3) h_o sin(theta)] = 0,
    smallest w over theta:
    omega^2 = (2H/3) Q / (m r sqrt(3 h_o^2 + (2H/3)^2 (2 + 3a)^2)).
    It neglects Eq. 6's axis moments m g r sin(theta) (relative effect ~1e-4);
    replaces Eq. 29-31.
    """
    p = as_platform(platform)
    arm = p.leg_radius
    return math.sqrt(arm * p.weight / (p.m * p.r * math.hypot(
        math.sqrt(3.0) * p.h_o, arm * (2.0 + 3.0 * p.a))))


def omega_tip_forward_closed_form(platform):
    """
    Speed at which the D/F translation would tip forward about edge AC (N_B = 0) [rad/s].

    omega^2 = (H/3) Q / (m r sqrt(3 h_o^2 + 4 H^2 (a - 1/3)^2)).  Above
    :func:`omega_tip_closed_form` for Table 2 (16,178 vs 10,752 rpm, a = 1/6),
    but not for every design: for a = 0 the two are close and leg B lifts
    first, which :func:`lift_off` finds.
    """
    p = as_platform(platform)
    return math.sqrt(p.H / 3.0 * p.weight / (p.m * p.r * math.hypot(
        math.sqrt(3.0) * p.h_o, 2.0 * p.H * (p.a - 1.0 / 3.0))))


@functools.lru_cache(maxsize=64)
def _parameter_vector(platform):
    # The normal forces do not depend on the motor constants; placeholders.
    motor = Motor(R=1.0, k_T=1.0, c=0.0, b=0.0, J=1.0, V_nominal=1.0)
    return build_parameter_vector(Params(platform=platform, motor=motor))


def _normal_forces_at(P, signs, theta, omega):
    signs = np.asarray(signs, dtype=np.float64)
    s, fz, n, N = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    motor_loads(P, signs * theta, signs * omega, np.zeros(3), s, fz, n)
    normal_forces(P, s, fz, n, N)
    return N


def leg_normal_forces(platform, theta, omega, signs=TRANSLATION_X):
    """
    Return the normal forces (3) of legs A, B, C [N] at angle ``theta``, speed ``omega``.

    Motor i runs at omega_i = signs_i omega with theta_i = signs_i theta and
    no acceleration (Eq. 6), through ``physics.actuation.motor_loads`` and
    ``physics.contact.normal_forces``.
    """
    return _normal_forces_at(_parameter_vector(as_platform(platform)), signs, float(theta),
                             float(omega))


@dataclass(frozen=True)
class LiftOff:
    """First loss of contact: speed [rad/s], mass angle [rad] and the leg(s) that lift."""

    omega: float
    theta: float
    legs: tuple


@functools.lru_cache(maxsize=64)
def _lift_off(platform, signs, samples):
    P = _parameter_vector(platform)
    thetas = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    w_ref = 1000.0  # N is exactly a(theta) + w^2 b(theta) with alpha = 0 (Eq. 6)
    a = np.array([_normal_forces_at(P, signs, t, 0.0) for t in thetas])
    b = (np.array([_normal_forces_at(P, signs, t, w_ref) for t in thetas]) - a) / w_ref ** 2
    with np.errstate(divide='ignore', invalid='ignore'):
        w2 = np.where(b < 0.0, -a / b, np.inf)
    i, j = np.unravel_index(np.argmin(w2), w2.shape)
    if not math.isfinite(w2[i, j]):
        return LiftOff(math.inf, math.nan, ())

    def crit(theta):
        a_t = _normal_forces_at(P, signs, theta, 0.0)[j]
        b_t = (_normal_forces_at(P, signs, theta, w_ref)[j] - a_t) / w_ref ** 2
        return -a_t / b_t if b_t < 0.0 else math.inf

    step = 2.0 * math.pi / samples
    best = minimize_scalar(crit, bounds=(thetas[i] - step, thetas[i] + step),
                           method='bounded', options={'xatol': 1e-10})
    theta, value = (best.x, best.fun) if best.fun < w2[i, j] else (thetas[i], w2[i, j])
    omega = math.sqrt(value)
    N = _normal_forces_at(P, signs, theta, omega)
    scale = platform.weight
    legs = tuple(LEG_NAMES[k] for k in range(3) if N[k] <= 1e-6 * scale)
    return LiftOff(omega, float(theta % (2.0 * math.pi)), legs)


def lift_off(platform, signs=TRANSLATION_X, samples=1440):
    """
    Smallest motor speed at which a leg's normal force reaches zero, and where.

    The normal forces of the rigid-body balance (incl. h_o and the axis
    moments of Eq. 6) are N_j(theta) = a_j(theta) + w^2 b_j(theta); for each
    leg the critical speed at theta is sqrt(-a_j / b_j) where b_j < 0.  The
    minimum over ``samples`` angles is refined with a bounded scalar
    minimisation.  Returns :class:`LiftOff` (``omega`` is inf if no leg ever
    lifts).  ``signs`` gives the senses of motors D, E, F.
    """
    signs = tuple(float(s) for s in signs)
    if len(signs) != 3:
        raise ValueError(f'signs must give 3 motor senses (D, E, F), got {signs!r}')
    if samples < 16:
        raise ValueError(f'samples = {samples!r} must be >= 16')
    return _lift_off(as_platform(platform), signs, int(samples))


def omega_tip(platform):
    """
    Tipping speed of pure translation [rad/s] (replaces Eq. 29-31).

    The smallest w at which a leg lifts during the D/F translation
    (:func:`lift_off`); by symmetry the same for the 120 and 240 deg
    translations.  For Table 2 legs A and C lift (rotation about leg B).
    """
    return lift_off(platform, TRANSLATION_X).omega


def upper_limit(platform, kind='translation'):
    """Upper end of the locomotion range: omega_tip (translation) or omega_hop (rotation)."""
    _check_kind(kind)
    return omega_tip(platform) if kind == 'translation' else omega_hop(platform)


def critical_speeds(platform):
    """All critical speeds [rad/s] of pure translation and pure rotation."""
    return {
        'omega_sl_trans': omega_sl(platform, 'translation'),
        'omega_c_trans': omega_c(platform, 'translation'),
        'omega_tip_trans': omega_tip(platform),
        'omega_sl_rot': omega_sl(platform, 'rotation'),
        'omega_c_rot': omega_c(platform, 'rotation'),
        'omega_hop_rot': omega_hop(platform),
    }


def classify(platform, omega, kind='translation'):
    """
    Mode of operation at motor speed ``omega`` [rad/s, sign ignored] (Sec. 5).

    'static' for |omega| <= omega_sl, 'closed_orbit' for <= omega_c,
    'locomotion' below omega_tip / omega_hop, else 'tipping' (translation) or
    'hopping' (rotation).  Tipping/hopping is tested first: a design that
    violates Eq. 32 tips before it slides.
    """
    w = check_speed(omega)
    problem = reduced_problem(platform, kind)
    if w >= upper_limit(platform, kind):
        return 'tipping' if kind == 'translation' else 'hopping'
    if w <= problem.omega_sl:
        return 'static'
    if w <= problem.omega_c:
        return 'closed_orbit'
    return 'locomotion'
