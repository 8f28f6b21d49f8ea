"""
What one board block does to the platform, measured on the core with the board's firmware.

A block (:class:`~vibrobot_ros.board.program.Block`) does not move the
platform by ``revolutions`` times the constant-speed step x_total (Eq. 38):
its motors first synchronise below omega_sl (no motion), then speed up --
the revolutions of the spin-up make smaller steps, and accelerating masses
make the platform creep back (Sec. 7.2, Fig. 17) -- and after the cut at the
stop phase the platform slides a little more while the motors brake
(depending on where the eccentric masses are).  With DC motors the step at
a steady speed also differs a little from x_total where the voltage limit
leaves the gravity compensation only part of its room.

All of that is deterministic: the board runs the block on its own clock,
whatever the host does.  :class:`BlockModel` therefore runs the board's own
code (:class:`~vibrobot_ros.board.simulated.BoardSimulation`) on the physics
core from rest, once per primitive, speed and length it is asked about, and
returns the block's motion in the body frame at its start.  Beyond
``LINEAR_FROM`` revolutions the spin-up is over and the motion grows by the
same step per revolution, so two runs (``LINEAR_FROM`` and twice that) give
every longer block as offset + revolutions x step.  A block started after
another ends the same way: the synchronous start brings the motors to the
same steady state at the release, wherever they had come to rest (to ~0.1
step, test/test_planning_block_model.py).

The stop phase of a block is chosen where the motion after the cut changes
least with the phase (:meth:`BlockModel.stop_phase`), so that a small phase
error of a real board changes the block's end least.
"""

from dataclasses import dataclass
import math

import numpy as np

from ..board.program import Block, Program
from ..board.simulated import BoardSimulation

__all__ = ['BlockModel', 'BlockMotion', 'LINEAR_FROM']

#: From this many revolutions on, a block's motion grows linearly with its length.
LINEAR_FROM = 64
#: Stop phases tried by :meth:`BlockModel.stop_phase` (evenly over a revolution).
PHASES = 8
#: After the board reports a block done (motors at rest), the platform is given at most
#: this long to come to rest too [s].
SETTLE_S = 0.2
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class BlockMotion:
    """The measured effect of one block from rest."""

    revolutions: int
    stop_phase: float
    delta: tuple        # (dx, dy, dpsi) in the body frame at the block's start [m, m, rad]
    duration: float     # from the block's start until the motors are at rest [s]


class BlockModel:
    """
    Motion of board blocks, measured with the board's firmware on the physics core.

    ``params``, ``board_config``, ``speed_source``, ``steps_per_cycle``: as
    the simulator's (:class:`~vibrobot_ros.board.simulated.BoardSimulation`),
    so the model predicts what the simulator does.  Results are cached by
    the exact block.
    """

    def __init__(self, params, board_config=None, speed_source='dc', steps_per_cycle=24):
        self.params = params
        self._bs = BoardSimulation(params, board_config, speed_source, steps_per_cycle,
                                   cycle_capacity=16)
        self._measured = {}
        self._phases = {}

    @property
    def board_config(self):
        """The board settings the model runs with."""
        return self._bs.config

    def measure(self, omega, revolutions, stop_phase):
        """
        Run one block from rest; return its :class:`BlockMotion` (cached).

        The platform starts at rest at the origin with the motors at rest at
        angle 0.  Raises ValueError for a block the board refuses and
        RuntimeError if the board faults.
        """
        key = (tuple(float(w) for w in omega), int(revolutions), float(stop_phase))
        if key not in self._measured:
            bs = self._bs
            bs.reset()
            block = Block(key[0], key[1], key[2], 1)
            reports = bs.run_program(Program((block,), 1))
            last = reports[-1]
            if last.fault:
                raise RuntimeError(f'the board model faulted on {block.describe()}: '
                                   f'{last.message}')
            duration = last.t
            t_end = bs.t + SETTLE_S
            while bs.t < t_end and not (bs.sim.state == 'stuck'
                                        and not np.any(bs.sim.twist)):
                bs.step()
            self._measured[key] = BlockMotion(key[1], key[2], tuple(bs.sim.pose.tolist()),
                                              duration)
        return self._measured[key]

    def stop_phase(self, omega, unit):
        """
        Return the stop phase [rad] of the blocks of ``omega`` (cached).

        ``unit``: the block's direction of motion (ux, uy, upsi).  Of
        :data:`PHASES` phases over a revolution, the one where the motion of a
        ``LINEAR_FROM``-revolution block along ``unit`` changes least between
        its neighbours.
        """
        key = tuple(float(w) for w in omega)
        if key not in self._phases:
            phases = [_TWO_PI * k / PHASES for k in range(PHASES)]
            along = [float(np.dot(self.measure(key, LINEAR_FROM, ph).delta, unit))
                     for ph in phases]
            # the motion includes the fraction ph / 2 pi of a revolution: compare the rest
            step = (float(np.dot(self.measure(key, 2 * LINEAR_FROM, phases[0]).delta, unit))
                    - along[0]) / LINEAR_FROM
            rest = [a - step * ph / _TWO_PI for a, ph in zip(along, phases)]
            slope = [abs(rest[(k + 1) % PHASES] - rest[k - 1]) for k in range(PHASES)]
            self._phases[key] = phases[int(np.argmin(slope))]
        return self._phases[key]

    def linear(self, omega, stop_phase):
        """
        Return ``(offset, per_revolution)``: motion = offset + revolutions * per_revolution.

        Both (3,) arrays [m, m, rad] in the body frame at the block's start,
        valid from :data:`LINEAR_FROM` revolutions on.
        """
        m1 = np.array(self.measure(omega, LINEAR_FROM, stop_phase).delta)
        m2 = np.array(self.measure(omega, 2 * LINEAR_FROM, stop_phase).delta)
        per = (m2 - m1) / LINEAR_FROM
        return m1 - LINEAR_FROM * per, per

    def motion(self, omega, revolutions, stop_phase):
        """Motion (dx, dy, dpsi) of a block of ``revolutions`` >= 1 from rest (body frame)."""
        if revolutions < LINEAR_FROM:
            return np.array(self.measure(omega, revolutions, stop_phase).delta)
        offset, per = self.linear(omega, stop_phase)
        return offset + revolutions * per

    def revolutions_for(self, omega, unit, length, stop_phase):
        """
        Return ``(revolutions, motion)``: the block that moves nearest ``length`` along ``unit``.

        ``unit`` (ux, uy, upsi) is the direction of the block's primitive,
        ``length`` [m or rad] the motion wanted along it.  ``revolutions`` is
        at least 1; ``motion`` its (dx, dy, dpsi).  Short blocks are searched
        by measuring them; long ones follow the linear law.
        """
        unit = np.asarray(unit, dtype=float)
        offset, per = self.linear(omega, stop_phase)
        rate = float(np.dot(per, unit))
        if rate <= 0.0:
            raise ValueError(f'block {omega} rad/s does not move along {unit.tolist()}')
        guess = int(round((length - float(np.dot(offset, unit))) / rate))
        if guess >= LINEAR_FROM:
            n = guess
            return n, offset + n * per
        # short: the spin-up is not linear; correct the guess by measured blocks (secant
        # steps at the steady rate), then take the best of it and its neighbours
        n = max(1, guess)
        tried = {}
        for _ in range(8):
            if n in tried:
                break
            m = self.motion(omega, n, stop_phase)
            tried[n] = m
            n = min(max(1, n + int(round((length - float(np.dot(m, unit))) / rate))),
                    LINEAR_FROM)
        centre = min(tried, key=lambda k: abs(float(np.dot(tried[k], unit)) - length))
        for k in (centre - 1, centre + 1):
            if k >= 1 and k not in tried:
                tried[k] = self.motion(omega, k, stop_phase)
        n = min(tried, key=lambda k: abs(float(np.dot(tried[k], unit)) - length))
        return n, tried[n]
