"""
Step programs: the queue of blocks a motor board executes (ROS-free).

A :class:`Block` is what the board runs on its own clock, with no host in
the loop: the three motor speeds (signed rad/s, D, E, F), a length in
revolutions of its *reference motor* (the first of D, E, F that runs), and
the phase at which it ends.  The board

1. synchronises the block's group (the motors with the same |omega|) at a
   speed below omega_sl, where no leg can slide, until their phases agree
   (s_i theta_i equal: the phasing the paper's patterns assume, Fig. 16),
2. releases the group at the next zero crossing of the reference motor's
   phase s theta (s its sense), speeds them up and counts the reference
   motor's revolutions from there,
3. after ``revolutions`` whole revolutions, cuts every motor to 0 V at the
   next crossing of ``stop_phase`` (s theta mod 2 pi) -- exactly, by the
   angle-compare of its PWM stage -- and lets them coast to rest,
4. then starts the next block.

``revolutions = 0`` runs the block until it is stopped or replaced.
A :class:`Program` is a list of blocks with an id; every field is checked
on construction (ValueError naming the field).
"""

from dataclasses import dataclass, field
import math
import numbers

from .limits import check_vector3, classify_pattern, MOTORS

__all__ = ['Block', 'MAX_BLOCKS', 'MAX_REVOLUTIONS', 'Program']

#: Largest number of blocks in one program (the board's queue).
MAX_BLOCKS = 1024
#: Largest length of one block [revolutions] (about 3 h at 10,000 rpm).
MAX_REVOLUTIONS = 2 ** 31 - 1
_TWO_PI = 2.0 * math.pi


def _whole(name, value, low, high):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f'{name} must be a whole number in [{low}, {high}], got {value!r}')
    value = int(value)
    if not low <= value <= high:
        raise ValueError(f'{name} = {value} is out of range [{low}, {high}]')
    return value


@dataclass(frozen=True)
class Block:
    """
    One block: motor speeds, a length in revolutions and a stop phase.

    ``omega``: signed speeds of D, E, F [rad/s] (at least one nonzero);
    ``revolutions``: whole revolutions of the reference motor after the
    release (0 = until stopped); ``stop_phase``: where the block ends, the
    reference motor's phase s theta mod 2 pi [rad, in [0, 2 pi)];
    ``block_id``: the host's id of the block (reported back in the status).
    """

    omega: tuple
    revolutions: int = 0
    stop_phase: float = 0.0
    block_id: int = 0
    # derived on construction (the board reads them every tick)
    reference_motor: int = field(init=False, repr=False, compare=False)
    sense: int = field(init=False, repr=False, compare=False)
    pattern: str = field(init=False, repr=False, compare=False)
    group: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        omega, reason = check_vector3('omega', self.omega)
        if omega is None:
            raise ValueError(reason)
        if not any(omega):
            raise ValueError('omega: every motor speed is 0; a block needs a running motor '
                             '(stop the board instead)')
        object.__setattr__(self, 'omega', tuple(omega))
        object.__setattr__(self, 'revolutions',
                           _whole('revolutions', self.revolutions, 0, MAX_REVOLUTIONS))
        phase = self.stop_phase
        if isinstance(phase, bool) or not isinstance(phase, numbers.Real) or not math.isfinite(
                phase):
            raise ValueError(f'stop_phase must be a finite angle [rad], got {phase!r}')
        if not 0.0 <= float(phase) < _TWO_PI:
            raise ValueError(f'stop_phase = {phase!r} rad is out of range [0, 2 pi)')
        object.__setattr__(self, 'stop_phase', float(phase))
        object.__setattr__(self, 'block_id', _whole('block_id', self.block_id, 0, 2 ** 32 - 1))
        # reference_motor: index (0-2 for D-F) of the first running motor, whose
        # revolutions count; sense: its sense of rotation (+1 counterclockwise);
        # pattern: 'translation', 'rotation' or 'other'; group: the motors the phase
        # lock holds together (the same |omega|, at least two), or ().
        ref = next(i for i, w in enumerate(omega) if w != 0.0)
        level = abs(omega[ref])
        members = tuple(i for i, w in enumerate(omega)
                        if w != 0.0 and abs(abs(w) - level) <= 1e-9 * level)
        object.__setattr__(self, 'reference_motor', ref)
        object.__setattr__(self, 'sense', 1 if omega[ref] > 0.0 else -1)
        object.__setattr__(self, 'pattern', classify_pattern(omega))
        object.__setattr__(self, 'group', members if len(members) >= 2 else ())

    @property
    def open_ended(self):
        """True for a block that runs until stopped (``revolutions`` 0)."""
        return self.revolutions == 0

    def senses(self):
        """Signs of D, E, F (+1, -1 or 0)."""
        return tuple(0 if w == 0.0 else (1 if w > 0.0 else -1) for w in self.omega)

    def describe(self):
        """One line for logs: speeds in rpm, length and stop phase."""
        rpm = ', '.join(f'{m} {w * 60.0 / _TWO_PI:+.0f}' for m, w in zip(MOTORS, self.omega))
        length = 'until stopped' if self.open_ended else f'{self.revolutions} rev'
        return f'block {self.block_id}: {rpm} rpm, {length}, stop phase {self.stop_phase:.3f} rad'


@dataclass(frozen=True)
class Program:
    """A step program: ``blocks`` run in order with no host in the loop; ``program_id``."""

    blocks: tuple
    program_id: int = 0

    def __post_init__(self):
        try:
            blocks = tuple(self.blocks)
        except TypeError:
            raise ValueError(f'blocks must be a list of Block, got {self.blocks!r}') from None
        if len(blocks) > MAX_BLOCKS:
            raise ValueError(f'a program holds at most {MAX_BLOCKS} blocks, got {len(blocks)}')
        for k, block in enumerate(blocks):
            if not isinstance(block, Block):
                raise ValueError(f'blocks[{k}] must be a Block, got {block!r}')
            if block.open_ended and k != len(blocks) - 1:
                raise ValueError(f'blocks[{k}] runs until stopped (revolutions 0) but is not '
                                 'the last block: the blocks after it would never run')
        object.__setattr__(self, 'blocks', blocks)
        object.__setattr__(self, 'program_id',
                           _whole('program_id', self.program_id, 0, 2 ** 32 - 1))

    @property
    def revolutions(self):
        """Total length of the finite blocks [revolutions]."""
        return sum(b.revolutions for b in self.blocks)
