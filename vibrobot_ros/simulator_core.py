"""
The simulator node's loop without ROS: the platform, its board, what to publish when.

:class:`SimulatorCore` advances a :class:`~vibrobot_ros.board.simulated.
BoardSimulation` by *publish ticks* (a whole number of board ticks each) and
returns a :class:`Snapshot` of each: the pose, twist, motor angles, speeds
and torques, the leg forces when they are due, the operating mode
(:class:`~vibrobot_ros.analysis.run_mode.RunModeMonitor`) and the board's
status reports made during the tick.  :class:`RealTimePacer` says when a
tick is due on the wall clock.  The node (:mod:`vibrobot_ros.nodes.
simulator`) turns both into messages and sleeps.

Time is simulation time: the board's ticks times its period, plus the time
before the last reset (so the published clock never goes back).
"""

from dataclasses import dataclass

import numpy as np

from .analysis.run_mode import RunModeMonitor
from .board.simulated import BoardSimulation
from .physics.simulation import SimulationError

__all__ = ['RealTimePacer', 'SimulatorCore', 'Snapshot']

REARM_REVOLUTIONS = 1024  # re-arm the core's revolution log after this many marks
REF_HYSTERESIS = 1.05     # another motor becomes the mode monitor's reference when 5 % faster
STOPPED_RAD_S = 1e-3      # below this every motor counts as stopped (mode monitor)
# Events of the core that mean some leg slipped.
_SLIP_EVENTS = frozenset(('slip', 'stick', 'reverse', 'pivot', 'pivot_slip', 'leg_slip'))


@dataclass
class Snapshot:
    """What one publish tick publishes."""

    t: float                # simulation time [s]
    pose: np.ndarray        # (x, y, psi) in odom
    twist: np.ndarray       # (vx, vy, wz) in base_link
    angles: np.ndarray      # motor angles D, E, F [rad] (unwrapped)
    speeds: np.ndarray      # [rad/s]
    torques: np.ndarray     # [N m]
    legs: object            # LegReport, or None when not due
    tf: bool                # publish /tf this tick
    mode: str               # static, closed_orbit, locomotion, tipping
    reports: list           # BoardStatus reports of the tick
    events: list            # (t, kind, index) events of the core (tip, hop, ...)


class SimulatorCore:
    """
    The simulated platform and board, stepped in publish ticks.

    ``params``, ``board_config``, ``speed_source``, ``steps_per_cycle``: as
    :class:`BoardSimulation`; ``publish_rate_hz``: rate of the snapshots
    (rounded so that a publish tick is a whole number of board ticks);
    ``tf_rate_hz``, ``leg_forces_rate_hz``: how often a snapshot carries the
    transform and the leg forces (0 = never).
    """

    def __init__(self, params, board_config, speed_source='dc', steps_per_cycle=24,
                 pose=(0.0, 0.0, 0.0), publish_rate_hz=50.0, tf_rate_hz=50.0,
                 leg_forces_rate_hz=50.0):
        self.bs = BoardSimulation(params, board_config, speed_source, steps_per_cycle,
                                  cycle_capacity=4 * REARM_REVOLUTIONS)
        self._monitor = RunModeMonitor()
        self._t_offset = 0.0
        self.failed = ''
        self.set_rates(publish_rate_hz, tf_rate_hz, leg_forces_rate_hz)
        self.reset(pose)

    # -- configuration -------------------------------------------------------------------
    def set_rates(self, publish_rate_hz, tf_rate_hz, leg_forces_rate_hz):
        """Set the publish rates [Hz of simulation time]; see the class docstring."""
        rate = self.bs.config.rate_hz
        self.ticks_per_publish = max(1, int(round(rate / publish_rate_hz)))
        self.publish_rate_hz = rate / self.ticks_per_publish
        self._tf_every = self._every(tf_rate_hz)
        self._legs_every = self._every(leg_forces_rate_hz)

    def _every(self, rate_hz):
        if rate_hz <= 0.0:
            return 0
        return max(1, int(round(self.publish_rate_hz / rate_hz)))

    @property
    def period(self):
        """Simulation time of one publish tick [s]."""
        return self.ticks_per_publish * self.bs.dt

    @property
    def t(self):
        """Simulation time [s] (monotonic across resets)."""
        return self._t_offset + self.bs.t

    @property
    def quiescent(self):
        """
        True while nothing moves: the board idle, every motor and the platform at rest.

        Or the platform lost (:attr:`failed`).  What the simulation does is the same
        either way; the node paces such ticks instead of racing through them.
        """
        if self.failed:
            return True
        sim = self.bs.sim
        return (not self.bs.board.busy and sim.state == 'stuck'
                and float(np.max(np.abs(sim.motor_speeds))) < STOPPED_RAD_S)

    @property
    def board(self):
        """The simulated :class:`~vibrobot_ros.board.firmware.MotorBoard` (host side)."""
        return self.bs.board

    def reset(self, pose, t=None):
        """
        Platform at rest at ``pose``, board powered up; time goes on.

        ``t``: the simulation time now (a world's clock, which went on while this
        platform was lost); default: the time reached.
        """
        self._t_offset = self._t_offset + self.bs.t if t is None else float(t)
        self.bs.reset(pose=pose)
        self._ref = 0
        self.bs.sim.set_reference_motor(0)
        self._n_cycles = 0
        self._monitor.reset()
        self._publish_count = 0
        self.failed = ''

    def set_params(self, params):
        """Use new (validated) platform parameters; the state is kept."""
        self.bs.set_params(params)

    # -- the loop ------------------------------------------------------------------------
    def step(self):
        """Advance one publish tick and return its :class:`Snapshot`."""
        self.advance(self.ticks_per_publish)
        return self.collect()

    def advance(self, ticks):
        """Run ``ticks`` board ticks (none once the platform is lost: :attr:`failed`)."""
        bs = self.bs
        if not self.failed:
            try:
                for _ in range(ticks):
                    bs.step()
            except SimulationError as exc:
                self.failed = str(exc)

    def halt(self, reason, fault=None):
        """
        Stop the board and integrate no more: the platform is lost (e.g. off the table).

        ``fault``: a board fault code to report (:meth:`MotorBoard.trip`); None: a stop.
        """
        if fault is None:
            self.bs.board.stop(reason)
        else:
            self.bs.board.trip(fault, reason)
        self.failed = reason

    def collect(self):
        """Return the :class:`Snapshot` of the publish tick that :meth:`advance` ran."""
        bs = self.bs
        events = bs.sim.pop_events()
        self._update_mode(events)
        reports = bs.board.pop_reports()
        k = self._publish_count
        self._publish_count += 1
        sim = bs.sim
        legs = sim.leg_forces() if self._legs_every and k % self._legs_every == 0 else None
        return Snapshot(
            t=self.t, pose=sim.pose, twist=sim.body_twist, angles=sim.motor_angles,
            speeds=sim.motor_speeds, torques=sim.motor_torques(), legs=legs,
            tf=bool(self._tf_every) and k % self._tf_every == 0, mode=self._monitor.mode,
            reports=reports, events=[(self._t_offset + e[0],) + tuple(e[1:]) for e in events])

    def snapshot(self):
        """Return a :class:`Snapshot` of now, without advancing (paused or failed)."""
        sim = self.bs.sim
        return Snapshot(t=self.t, pose=sim.pose, twist=sim.body_twist, angles=sim.motor_angles,
                        speeds=sim.motor_speeds, torques=sim.motor_torques(),
                        legs=sim.leg_forces(), tf=True, mode=self._monitor.mode,
                        reports=self.bs.board.pop_reports(), events=[])

    def _update_mode(self, events):
        """Feed the operating-mode monitor with this tick's revolutions, events, state."""
        sim, mon = self.bs.sim, self._monitor
        speeds = np.abs(sim.motor_speeds)
        tipped = sim.tipped
        fastest = int(np.argmax(speeds))
        if speeds[fastest] > REF_HYSTERESIS * speeds[self._ref] + STOPPED_RAD_S:
            self._ref = fastest
            self._rearm()
        elif self._n_cycles >= REARM_REVOLUTIONS:
            self._rearm()
        cycles = sim.cycles
        slip_times = [t for t, kind, _ in events if kind in _SLIP_EVENTS]
        for row in cycles[self._n_cycles:]:
            slipped = any(t <= row[0] for t in slip_times)
            slip_times = [t for t in slip_times if t > row[0]]
            mon.revolution(row[1:4], slipped=slipped, tipped=tipped)
        self._n_cycles = len(cycles)
        slipping = sim.state != 'stuck' or bool(slip_times)
        if float(np.max(speeds)) < STOPPED_RAD_S:
            mon.stopped(slipping=sim.state != 'stuck', tipped=tipped)
        else:
            mon.sample(sim.pose, slipping=slipping, tipped=tipped)

    def _rearm(self):
        self.bs.sim.set_reference_motor(self._ref)
        self._n_cycles = 0
        self._monitor.restart()


class RealTimePacer:
    """
    When the next publish tick is due on the wall clock, and how far behind the loop is.

    ``real_time_factor`` > 0: a tick of ``period`` simulation seconds is due
    ``period / real_time_factor`` wall seconds after the last; 0: every tick
    is due at once.  No tick is ever skipped: a loop that cannot keep up runs
    its ticks back to back and falls behind; once more than ``max_lag``
    behind it gives up catching up (the lag is kept in :attr:`behind_s`, the
    wall time it has fallen behind in all).
    """

    def __init__(self, real_time_factor, period, max_lag=0.1):
        self.real_time_factor = float(real_time_factor)
        self.period = float(period)
        self.max_lag = float(max_lag)
        self.behind_s = 0.0
        self._base = None
        self._ticks = 0

    def restart(self, now, real_time_factor=None, period=None):
        """Anchor the schedule at wall time ``now`` (a new rate, a pause, a reset)."""
        if real_time_factor is not None:
            self.real_time_factor = float(real_time_factor)
        if period is not None:
            self.period = float(period)
        self._base = now
        self._ticks = 0

    def wait(self, now):
        """Return how long to sleep before the next tick [s] (0: due now)."""
        if self.real_time_factor <= 0.0:
            return 0.0
        if self._base is None:
            self.restart(now)
        due = self._base + (self._ticks + 1) * self.period / self.real_time_factor
        late = now - due
        if late > self.max_lag:   # cannot keep up: fall behind instead of racing to catch up
            self.behind_s += late
            self._base += late
            return 0.0
        return max(-late, 0.0)

    def ticked(self):
        """Count one tick done."""
        self._ticks += 1
