"""
Motion primitives of the platform: six translations and two rotations (Sec. 3, Sec. 7.2).

With two motors spinning at the same speed in opposite senses (the third
off) the platform translates without rotating; with all three at the same
speed and sense it rotates in place about its centre of mass.  Each
translation pair (D/F, D/E, E/F; ``analysis.TRANSLATION_X``,
``TRANSLATION_120``, ``TRANSLATION_240``) moves along one direction, and
swapping the two senses moves it the opposite way: the horizontal forces of
the eccentric masses change sign while their vertical forces do not, so the
cycle is mirrored exactly.  The directions (body frame ``base_link``,
REP-103: x forward, angles counterclockwise) were checked with the physics
core (``physics.simulation.PlatformSimulator`` at constant speeds; see
test/test_planning.py), not assumed:

    D/F  (-1,  0, +1)  0 deg      (+1,  0, -1)  180 deg
    E/F  ( 0, -1, +1)  60 deg     ( 0, +1, -1)  240 deg (-120)
    D/E  (+1, -1,  0)  120 deg    (-1, +1,  0)  300 deg (-60)
    all  (+1, +1, +1)  counterclockwise   (-1, -1, -1)  clockwise

Every translation primitive has the step of the D/F translation,
``analysis.x_total`` (the three pairs are the same problem rotated by 120
deg, and tipping happens at the same omega_tip for all six); both rotations
have ``analysis.psi_total``.
"""

from dataclasses import dataclass
import math

__all__ = [
    'PRIMITIVES', 'Primitive', 'ROTATIONS', 'TRANSLATIONS', 'angle_difference',
    'nearest_translation', 'rotation_primitive', 'translation_primitive',
]


@dataclass(frozen=True)
class Primitive:
    """
    One motor pattern: motor senses ``signs`` of D, E, F (+1, -1 or 0).

    ``kind`` is 'translation' or 'rotation'.  ``direction`` is the direction
    of the net motion in the body frame [rad, in (-pi, pi]] (translation);
    ``sense`` is +1 for counterclockwise and -1 for clockwise rotation (0
    for translations).  The motor speeds of a step at speed w are
    ``signs * w`` (signed rad/s, positive counterclockwise seen from above).
    """

    name: str
    kind: str
    signs: tuple
    direction: float = 0.0
    sense: int = 0

    def motor_omegas(self, omega):
        """Return the signed motor speeds (D, E, F) [rad/s] for speed ``omega`` [rad/s]."""
        return tuple(float(s) * omega for s in self.signs)

    def unit(self):
        """Return (ux, uy, upsi): the body-frame motion of one unit step."""
        if self.kind == 'translation':
            return (math.cos(self.direction), math.sin(self.direction), 0.0)
        return (0.0, 0.0, float(self.sense))


def _translation(degrees, signs):
    rad = math.radians(degrees if degrees <= 180 else degrees - 360)
    return Primitive(f'translate_{degrees}', 'translation', signs, rad, 0)


TRANSLATIONS = (
    _translation(0, (-1, 0, 1)),     # D = -w, F = +w (TRANSLATION_X, Sec. 7.2)
    _translation(60, (0, -1, 1)),    # E = -w, F = +w
    _translation(120, (1, -1, 0)),   # D = +w, E = -w (TRANSLATION_120, Sec. 7.2)
    _translation(180, (1, 0, -1)),   # D = +w, F = -w
    _translation(240, (0, 1, -1)),   # E = +w, F = -w (TRANSLATION_240)
    _translation(300, (-1, 1, 0)),   # D = -w, E = +w
)
ROTATIONS = (
    Primitive('rotate_ccw', 'rotation', (1, 1, 1), 0.0, 1),      # ROTATION, Sec. 7.2
    Primitive('rotate_cw', 'rotation', (-1, -1, -1), 0.0, -1),
)
PRIMITIVES = TRANSLATIONS + ROTATIONS


def angle_difference(a, b):
    """Return a - b wrapped to [-pi, pi) [rad]."""
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


def nearest_translation(direction):
    """Return (primitive, |angle to it|) of the translation closest to ``direction`` [rad]."""
    best = min(TRANSLATIONS, key=lambda p: abs(angle_difference(direction, p.direction)))
    return best, abs(angle_difference(direction, best.direction))


def translation_primitive(direction, tol):
    """Return the translation primitive within ``tol`` [rad] of ``direction``, else None."""
    best, error = nearest_translation(direction)
    return best if error <= tol else None


def rotation_primitive(sense):
    """Return the rotation primitive of ``sense`` (> 0 counterclockwise, < 0 clockwise)."""
    if not sense:
        raise ValueError('a rotation needs a sense: positive (counterclockwise) or negative')
    return ROTATIONS[0] if sense > 0 else ROTATIONS[1]
