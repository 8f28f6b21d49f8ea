"""
The platform and its motor board in one loop on simulation time (ROS-free).

:class:`BoardSimulation` runs :class:`~.firmware.MotorBoard` against the
physics core (:class:`~vibrobot_ros.physics.simulation.PlatformSimulator`)
tick by tick: at each board tick the board samples the motors' angles and
speeds, its output (voltages with the angle-locked terms, or ideal speeds,
and the PWM stage's angle stop) holds for one control period, and the core
integrates that period -- cutting it exactly at an angle stop.  Every tick
is integrated in its own time frame (``PlatformSimulator.advance_interval``),
so from the same state and inputs the trajectory is the same bit for bit,
whenever the inputs arrive and however loaded the host is.

This is what the simulator node runs, and what the planner's block model
(:mod:`vibrobot_ros.planning.block_model`) runs to predict a block.
"""

import math

import numpy as np

from .config import BoardConfig
from .firmware import MotorBoard
from .limits import MOTORS
from ..physics.simulation import PlatformSimulator

__all__ = ['BoardSimulation']


class BoardSimulation:
    """
    Platform physics and motor board, stepped together at the board's rate.

    ``params``: :class:`vibrobot_ros.params.Params`; ``board_config``:
    :class:`~.config.BoardConfig`; ``speed_source``: 'dc' or 'ideal' (see
    :class:`~.firmware.MotorBoard`); ``steps_per_cycle``: the core's RK steps
    per revolution.  The host side of the board is :attr:`board`
    (``load_program``, ``command_speeds``, ...): calls between ticks apply at
    the next tick.
    """

    def __init__(self, params, board_config=None, speed_source='dc', steps_per_cycle=24,
                 cycle_capacity=1 << 16):
        self.params = params
        self.config = BoardConfig() if board_config is None else board_config
        self.speed_source = speed_source
        self.sim = PlatformSimulator(params, steps_per_cycle=steps_per_cycle,
                                     cycle_capacity=cycle_capacity)
        self.board = MotorBoard(params, self.config, speed_source)
        self._dt = self.config.dt
        self._dead = [False, False, False]
        self.reset()

    def reset(self, pose=(0.0, 0.0, 0.0), phases=(0.0, 0.0, 0.0)):
        """Platform at rest at ``pose``, motors stopped at ``phases``, board powered up."""
        self.sim.reset(pose=pose, phases=phases)
        if self.speed_source == 'dc':
            self.sim.set_voltages((0.0, 0.0, 0.0))
        self.board.reset()
        self._stop = None

    def set_params(self, params):
        """Use new (validated) parameters in the physics and the board; the state is kept."""
        self.params = params
        self.sim.set_params(params)
        self.board._set_params(params)

    @property
    def t(self):
        """Simulation time [s] (board ticks times the control period)."""
        return self.board.t

    @property
    def dt(self):
        """Control period of the board [s]."""
        return self._dt

    # -- fault injection -----------------------------------------------------------------
    def fail_motor(self, index, failed=True):
        """
        Inject a fault: motor ``index`` (0-2, D-F) gets 0 V whatever the board commands.

        A dead driver stage or a broken wire: the motor is held by its own
        friction (Eq. 11's Coulomb torque), the board sees it not turning.
        """
        if index not in (0, 1, 2):
            raise ValueError(f'motor index must be 0, 1 or 2 (D, E, F), got {index!r}')
        self._dead[index] = bool(failed)

    @property
    def failed_motors(self):
        """Names of the motors with an injected fault."""
        return [m for m, dead in zip(MOTORS, self._dead) if dead]

    # -- the loop ------------------------------------------------------------------------
    def step(self):
        """One board tick: sample, decide, apply, integrate one control period."""
        sim = self.sim
        y = sim._y
        t0 = self.board.t
        out = self.board.tick(y[6:9], y[9:12])   # the angle sensors: exact at the tick
        stop = out.stop
        if stop != self._stop:
            sim.set_angle_stop(*(stop if stop is not None else (0,)))
            self._stop = stop
        dead = self._dead
        if self.speed_source == 'ideal':
            speeds = out.speeds
            if any(dead):
                speeds = np.where(dead, 0.0, speeds)
            if not np.array_equal(speeds, y[9:12]):
                sim.set_motor_speeds(speeds)
        elif any(dead):
            sim.drive(np.where(dead, 0.0, out.volts), np.where(dead, 0.0, out.sin_term),
                      np.where(dead, 0.0, out.cos_term))
        else:
            sim.drive(out.volts, out.sin_term, out.cos_term)
        sim.advance_interval(t0, self._dt)

    def run_ticks(self, n):
        """Run ``n`` board ticks."""
        for _ in range(int(n)):
            self.step()

    def run_until(self, t_end):
        """Run board ticks until simulation time reaches ``t_end`` [s] (whole ticks)."""
        n = int(math.ceil((t_end - self.t) / self._dt - 1e-9))
        self.run_ticks(max(n, 0))

    def run_program(self, program, timeout=None, on_tick=None):
        """
        Load ``program`` and run until the board has finished it; return the reports.

        Finished: every block done and the motors at rest (PROGRAM_DONE), or a
        fault.  ``timeout`` [s of simulation time] bounds the run (default: 10 s
        plus 0.1 s per revolution; RuntimeError if it is reached).
        ``on_tick()`` is called after every tick.  Raises ValueError if the
        board refuses the program.
        """
        from .status import EV_FAULT, EV_PROGRAM_DONE, EV_REJECTED
        self.board.pop_reports()
        reason = self.board.load_program(program)
        if reason:
            raise ValueError(reason)
        if timeout is None:
            timeout = 10.0 + 0.1 * program.revolutions + 2.0 * len(program.blocks)
        t_end = self.t + timeout
        reports = []
        while self.t < t_end:
            self.step()
            if on_tick is not None:
                on_tick()
            new = self.board.pop_reports()
            reports.extend(new)
            for r in new:
                if r.event in (EV_PROGRAM_DONE, EV_FAULT, EV_REJECTED):
                    return reports
            if not program.blocks and not self.board.busy:
                return reports
        raise RuntimeError(f'program {program.program_id} did not finish within {timeout:g} s '
                           f'of simulation time (board state {self.board.state})')
