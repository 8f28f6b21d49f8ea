"""
Velocity commands (``cmd_vel``, a body-frame twist) to motor-board motions (ROS-free).

The platform moves in discrete steps, one per motor revolution, along six
translation primitives and two rotations (:mod:`.primitives`).  A velocity is
therefore a motor speed (along one primitive) or a time-share (any other
direction, and translation combined with rotation).

Along a primitive.  At a constant motor speed omega the platform moves
x_total(omega) per revolution (Eq. 38; psi_total(omega) for the rotation,
Eq. 39), so its mean velocity is

    v(omega) = x_total(omega) * omega / (2 pi)       [m/s or rad/s]

which grows strictly monotonically over the locomotion range [omega_c,
omega_max] (both factors do; x_total from 0 at omega_c, ``analysis.inverse``).
:func:`inverse_velocity` solves v(omega) = v by the fixed-point iteration
omega <- f^-1(2 pi v / omega), each step the paper's Newton-Raphson inverse of
Eq. 41 (``analysis.inverse_step``).  Its contraction factor is
|d omega_new / d omega| = (x_total / omega) / x_total'(omega) ~ (omega -
omega_c) / (2 omega) < 0.04 on the range (x_total grows as (omega -
omega_c)^2), so it converges in a few iterations; a bracketed solve (brentq on
v(omega)) backs it up.  The fastest velocity is v(omega_max): 137.5 um/s and
18.2 mrad/s for Table 2 at the planner's 4 % speed margin (0.34 mm/s and
44 mrad/s at omega_tip / omega_hop themselves).

Time-sharing.  A translation between two primitive directions is split into
the two adjacent primitives (60 deg apart; amounts a, b >= 0 with a u1 + b u2
= the motion), and a rotation adds the rotation primitive.  Over a window of
``window`` seconds the board runs one finite block of each, one after the
other (:func:`plan_window`), so the mean velocity over the window matches the
command.  Every block costs the board a synchronous start and a coast to rest
(~0.34 s for Table 2, :data:`TABLE2_CALIBRATION`: no motion during the sync,
little during the spin-up), so the window must hold them: with 2-3 blocks a
window of 2 s leaves about half of it for motion.  Within a window the path
strays from the straight line by at most :func:`lateral_error_bound`: |v|
window sin(a1) sin(a2) / sin(60 deg), where a1, a2 are the angles from the
command's direction to the two primitives (largest, 0.289 |v| window, midway
between primitives); at the end of each window it is back on the line (to
the blocks' rounding to whole revolutions, 1 revolution ~0.8 um).

Everything is SI: m, rad, m/s, rad/s, body frame ``base_link`` (REP-103: x
forward, y left, angles counterclockwise).
"""

from dataclasses import dataclass
import math

from .primitives import angle_difference, nearest_translation, ROTATIONS, TRANSLATIONS
from ..analysis._optimize import brentq
from ..analysis.cycle import solve_cycle
from ..analysis.inverse import DEFAULT_SPEED_MARGIN, inverse_step, locomotion_range
from ..board.program import Block

__all__ = [
    'BlockCalibration', 'Share', 'TABLE2_CALIBRATION', 'VelocitySolution', 'WindowPlan',
    'check_twist', 'decompose', 'inverse_velocity', 'lateral_error_bound', 'plan_window',
    'velocity_at', 'velocity_range',
]

_TWO_PI = 2.0 * math.pi
_SIN60 = math.sin(math.pi / 3.0)
#: Relative tolerance of :func:`inverse_velocity` on omega.
OMEGA_RTOL = 1e-12
MAX_ITERATIONS = 40


def velocity_at(platform, omega, kind='translation'):
    """Mean velocity [m/s or rad/s] at motor speed ``omega`` [rad/s]: step (Eq. 38/39) x rev/s."""
    return solve_cycle(platform, omega, kind).total * abs(float(omega)) / _TWO_PI


def velocity_range(platform, kind='translation', margin=DEFAULT_SPEED_MARGIN):
    """Return (v_max, omega_max): the fastest mean velocity of ``kind`` and its motor speed."""
    rng = locomotion_range(platform, kind, margin)
    if not rng.feasible:
        return 0.0, rng.omega_max
    return rng.step_max * rng.omega_max / _TWO_PI, rng.omega_max


@dataclass(frozen=True)
class VelocitySolution:
    """The motor speed ``omega`` [rad/s] whose mean velocity is ``velocity``; its step."""

    kind: str
    velocity: float
    omega: float
    step: float         # x_total or psi_total at omega [m or rad per revolution]
    iterations: int     # fixed-point iterations (0: the bracketed back-up solved it)
    residual: float     # velocity_at(omega) / velocity - 1


def inverse_velocity(platform, velocity, kind='translation', margin=DEFAULT_SPEED_MARGIN):
    """
    Return the :class:`VelocitySolution` of mean velocity ``velocity`` (> 0) along ``kind``.

    ValueError for a velocity that is not finite and positive, or above
    :func:`velocity_range`'s v_max (the message gives it).
    """
    v = float(velocity)
    unit = 'm/s' if kind == 'translation' else 'rad/s'
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f'velocity = {velocity!r} {unit} must be finite and > 0')
    v_max, omega_max = velocity_range(platform, kind, margin)
    if v > v_max * (1.0 + 1e-12):
        raise ValueError(f'{kind} velocity {v:.6g} {unit} is above the fastest, {v_max:.6g} '
                         f'{unit} ({margin * 100:g} % below '
                         f'{"omega_tip" if kind == "translation" else "omega_hop"})')
    if v >= v_max:
        step = solve_cycle(platform, omega_max, kind).total
        return VelocitySolution(kind, v, omega_max, step, 0, step * omega_max / _TWO_PI / v - 1)
    omega = omega_max
    iterations = 0
    for iterations in range(1, MAX_ITERATIONS + 1):
        new = inverse_step(platform, _TWO_PI * v / omega, kind, margin).omega
        done = abs(new - omega) <= OMEGA_RTOL * omega
        omega = new
        if done:
            break
    else:  # not reached for Table 2; kept for other designs
        rng = locomotion_range(platform, kind, margin)
        omega = brentq(lambda w: velocity_at(platform, w, kind) - v, rng.omega_min,
                       rng.omega_max, xtol=1e-12, rtol=4 * 2.2e-16)
        iterations = 0
    step = solve_cycle(platform, omega, kind).total
    return VelocitySolution(kind, v, omega, step, iterations,
                            step * omega / _TWO_PI / v - 1.0)


def _finite(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} = {value!r} must be finite')
    return value


def check_twist(linear, angular):
    """
    Return (vx, vy, wz) of a twist ``linear`` (x, y, z), ``angular`` (x, y, z); ValueError.

    Refused with the reason: a non-finite field, or a nonzero linear.z,
    angular.x or angular.y (the platform moves in the plane).
    """
    names = ('linear.x', 'linear.y', 'linear.z', 'angular.x', 'angular.y', 'angular.z')
    values = [_finite(n, v) for n, v in zip(names, tuple(linear) + tuple(angular))]
    extra = [f'{n} = {v:g}' for n, v in zip(names, values) if n in (
        'linear.z', 'angular.x', 'angular.y') and v != 0.0]
    if extra:
        raise ValueError(', '.join(extra) + ': the platform moves in the plane; only '
                         'linear.x, linear.y [m/s] and angular.z [rad/s] may be nonzero')
    return values[0], values[1], values[5]


@dataclass(frozen=True)
class Share:
    """Motion ``amount`` >= 0 [m or rad] (or its rate) along ``primitive``'s unit()."""

    primitive: object
    amount: float


def decompose(dx, dy, dpsi, direction_tol=1e-9):
    """
    Split a body-frame motion (or velocity) into :class:`Share` s of the primitives.

    A translation within ``direction_tol`` [rad] of a primitive is that
    primitive (its length, the small lateral part dropped); any other is the
    two adjacent primitives, amounts a, b with a u1 + b u2 = (dx, dy).  A
    rotation adds a share of the rotation of its sense.  Zero parts give no
    share.
    """
    shares = []
    length = math.hypot(dx, dy)
    if length > 0.0:
        direction = math.atan2(dy, dx)
        nearest, error = nearest_translation(direction)
        if error <= direction_tol:
            shares.append(Share(nearest, length))
        else:
            k = TRANSLATIONS.index(nearest)
            off = angle_difference(direction, nearest.direction)
            p1, p2 = ((nearest, TRANSLATIONS[(k + 1) % 6]) if off > 0
                      else (TRANSLATIONS[(k - 1) % 6], nearest))
            a1 = angle_difference(direction, p1.direction)     # in (0, 60 deg)
            shares.append(Share(p1, length * math.sin(math.pi / 3.0 - a1) / _SIN60))
            shares.append(Share(p2, length * math.sin(a1) / _SIN60))
    if dpsi != 0.0:
        shares.append(Share(ROTATIONS[0] if dpsi > 0.0 else ROTATIONS[1], abs(dpsi)))
    return shares


def lateral_error_bound(vx, vy, window):
    """
    Largest distance [m] from the straight line while a window time-shares (vx, vy).

    The first primitive's block moves a (the share along u1) and takes the
    platform a sin(a1) off the line; the second brings it back.  With a = |v|
    window sin(a2) / sin(60 deg): |v| window sin(a1) sin(a2) / sin(60 deg);
    0 along a primitive.
    """
    speed = math.hypot(vx, vy)
    if speed == 0.0:
        return 0.0
    direction = math.atan2(vy, vx)
    nearest, error = nearest_translation(direction)
    a1 = error
    a2 = math.pi / 3.0 - error
    return speed * window * math.sin(a1) * math.sin(a2) / _SIN60


@dataclass(frozen=True)
class BlockCalibration:
    """
    What a finite block of one kind does, at the speed time-shared blocks run at.

    A block of n revolutions moves ``step_factor * step * (n - lost_revolutions)``
    along its primitive (step = x_total / psi_total at the speed) for n >=
    ``min_revolutions``, and takes ``overhead_s + n * 2 pi / omega``: the
    synchronous start (no motion: below omega_sl) and the coast to rest.
    """

    lost_revolutions: float
    overhead_s: float
    step_factor: float = 1.0
    min_revolutions: int = 20


#: Measured with the board's firmware on the physics core
#: (:class:`~vibrobot_ros.planning.block_model.BlockModel`, DC motors, config/platform.yaml:
#: Table 1 motor, Table 2 platform) at omega_max of the 4 % margin, stop phase 0, blocks of
#: 20-80 revolutions: the motion is linear in n from ~20 revolutions on, the sync and the
#: coast take 0.334-0.337 s, the translation's step is 2.2 % short of x_total (the voltage
#: limit leaves the gravity term part of its room), the rotation's is psi_total to 1e-4.
#: test/test_planning_velocity.py measures them again.
TABLE2_CALIBRATION = {
    'translation': BlockCalibration(lost_revolutions=16.7, overhead_s=0.337, step_factor=0.978),
    'rotation': BlockCalibration(lost_revolutions=14.2, overhead_s=0.334, step_factor=1.0),
}


@dataclass(frozen=True)
class WindowPlan:
    """The blocks of one window, the motion they are expected to make, their duration."""

    blocks: tuple          # board Blocks (finite), in order
    expected: tuple        # (dx, dy, dpsi) the model expects, body frame at the start
    duration: float        # expected duration of the blocks [s]
    scale: float           # fraction of the wanted motion planned (< 1: it did not fit)
    skipped: tuple = ()    # shares too small for a block (carried to the next window)


def _kind(primitive):
    return primitive.kind


def plan_window(platform, motion, window, margin=DEFAULT_SPEED_MARGIN, calibration=None,
                direction_tol=1e-9, fill=0.9, first_block_id=1):
    """
    Return the :class:`WindowPlan` that moves ``motion`` (dx, dy, dpsi, body frame) in a window.

    Each share of :func:`decompose` becomes one finite block at the fastest
    speed of its kind (omega_max at ``margin``), of n = amount / (step_factor
    step) + lost_revolutions revolutions (:class:`BlockCalibration`).  If the
    blocks take longer than ``fill * window``, every amount is scaled down
    by the same factor so they fit (``scale`` < 1: the command is above what
    time-sharing can do in that window).  A share whose block would be
    shorter than ``min_revolutions`` is skipped (``skipped``).
    """
    calibration = calibration or TABLE2_CALIBRATION
    shares = decompose(*motion, direction_tol=direction_tol)
    info, skipped = [], []
    for share in shares:
        kind = _kind(share.primitive)
        cal = calibration[kind]
        _v, omega = velocity_range(platform, kind, margin)
        per_rev = cal.step_factor * solve_cycle(platform, omega, kind).total
        if share.amount / per_rev + cal.lost_revolutions < cal.min_revolutions - 0.5:
            skipped.append(share)      # too small for a block: left to the next window
            continue
        info.append((share, cal, omega, per_rev))
    budget = fill * window
    fixed = sum(cal.overhead_s + cal.lost_revolutions * _TWO_PI / omega
                for _s, cal, omega, _p in info)
    variable = sum(share.amount / per_rev * _TWO_PI / omega
                   for share, _c, omega, per_rev in info)
    scale = 1.0
    if info and fixed + variable > budget:
        scale = max(0.0, (budget - fixed) / variable) if variable > 0.0 else 0.0
    blocks = []
    expected = [0.0, 0.0, 0.0]
    duration = 0.0
    for share, cal, omega, per_rev in info:
        n = int(round(scale * share.amount / per_rev + cal.lost_revolutions))
        if n < cal.min_revolutions:
            skipped.append(share)
            continue
        blocks.append(Block(share.primitive.motor_omegas(omega), n, 0.0,
                            first_block_id + len(blocks)))
        moved = per_rev * (n - cal.lost_revolutions)
        for k, u in enumerate(share.primitive.unit()):
            expected[k] += moved * u
        duration += cal.overhead_s + n * _TWO_PI / omega
    return WindowPlan(tuple(blocks), tuple(expected), duration, scale, tuple(skipped))
