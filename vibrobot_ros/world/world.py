"""
Several platforms on one clock: :class:`World` steps one :class:`SimulatorCore` per platform.

Every platform has its own physics and its own board; they share the board's clock, tick by
tick, so the world is as deterministic as one platform.  After every board tick the world
checks, on the bases' triangles (:mod:`.geometry`):

* **contact**: two bases that touch (signed separation <= 0) are a *collision*: both boards
  trip with fault ``collision`` (0 V, queue cleared, a FAULT report naming the other platform,
  the time and the point; the platforms coast to rest), and a :class:`WorldEvent` gives the
  time of contact (the zero crossing of the separation between the two ticks), the point (in
  the overlap) and the pair.  The bases are not given contact forces: like a bumper, the
  contact stops the motors, and while the two stay in contact any motion that deepens it
  stops them again, so neither passes through the other (the overlap stays below the motion
  of one board tick, well under a micrometre).
* **workspace edge**: a platform with a leg outside the workspace rectangle has *fallen* off
  the table: its board trips with fault ``fell``, its core integrates no more
  (:meth:`SimulatorCore.halt`) and a WorldEvent says which leg, where and when.

:meth:`World.reset` puts a platform back (a lost one too) where it touches no other and
stands on the table.
"""

from dataclasses import dataclass
import math

import numpy as np

from .geometry import base_polygon, circumradius, contact_point, outside, separation
from ..board.status import FAULT_COLLISION, FAULT_FELL
from ..simulator_core import SimulatorCore

__all__ = ['World', 'WorldEvent']

_NEAR = 1e-3    # pairs whose circumcircles are closer than this get the exact test [m]
_DEEPER = 1e-12  # a contact that deepens by more than this stops the boards again [m]


@dataclass(frozen=True)
class WorldEvent:
    """A collision between two platforms, or one falling off the workspace."""

    t: float             # simulation time [s]
    kind: str            # 'collision' or 'fell'
    platforms: tuple     # the names involved
    point: tuple         # (x, y) in the world frame [m]
    message: str


class _Polygons(dict):
    """The bases' vertices, computed on first use in a check."""

    def __init__(self, world):
        super().__init__()
        self._world = world

    def __missing__(self, name):
        poly = self[name] = self._world.polygon(name)
        return poly


class World:
    """
    The platforms of a :class:`~vibrobot_ros.world.config.WorldConfig` on one clock.

    ``board_config``, ``speed_source``, ``steps_per_cycle`` and the rates are those of
    :class:`SimulatorCore`, the same for every platform (one clock).
    """

    def __init__(self, config, board_config, speed_source='dc', steps_per_cycle=24,
                 publish_rate_hz=50.0, tf_rate_hz=50.0, leg_forces_rate_hz=50.0):
        self.config = config
        self.workspace = config.workspace
        self.cores = {
            spec.name: SimulatorCore(spec.params, board_config, speed_source, steps_per_cycle,
                                     spec.pose, publish_rate_hz, tf_rate_hz,
                                     leg_forces_rate_hz)
            for spec in config.platforms}
        self._names = list(self.cores)
        self._gap = {}        # (a, b) -> separation at the last check [m]
        self._reaches = {}    # id(core) -> (params, circumradius)
        self._ticks = 0
        self._dt = board_config.dt
        self._t_prev = self.t

    @property
    def t(self):
        """
        Simulation time [s]: the clock every platform shares.

        It goes on when a platform is lost (its own core's time stops with it).
        """
        return self._ticks * self._dt

    @property
    def ticks_per_publish(self):
        """Board ticks per publish tick (the same for every platform)."""
        return next(iter(self.cores.values())).ticks_per_publish

    def set_rates(self, publish_rate_hz, tf_rate_hz, leg_forces_rate_hz):
        """Set every platform's publish rates (see :class:`SimulatorCore`)."""
        for core in self.cores.values():
            core.set_rates(publish_rate_hz, tf_rate_hz, leg_forces_rate_hz)

    @property
    def period(self):
        """Simulation time of one publish tick [s]."""
        return self.ticks_per_publish * self._dt

    def reset(self, name, pose):
        """
        Put platform ``name`` at rest at ``pose``, its board powered up; the clock goes on.

        ValueError (the reason in words) for a pose that is not 3 finite numbers, has a
        leg off the workspace or overlaps another platform; nothing changes then.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f'pose must be 3 finite numbers [x, y, psi], got {pose.tolist()}')
        core = self.cores[name]
        poly = base_polygon(core.bs.params.platform, pose)
        if self.workspace is not None:
            legs = outside(poly, self.workspace)
            if legs:
                raise ValueError(f'{name} at {pose.tolist()}: leg {"ABC"[legs[0]]} is off the '
                                 f'workspace x {list(self.workspace[0])}, y '
                                 f'{list(self.workspace[1])} m')
        for other in self._names:
            if other != name and separation(poly, self.polygon(other)) <= 0.0:
                raise ValueError(f'{name} at {pose.tolist()} would overlap {other}')
        core.reset(pose, t=self.t)
        for pair in [p for p in self._gap if name in p]:
            del self._gap[pair]

    def step(self):
        """Advance one publish tick; return ``({name: Snapshot}, [WorldEvent, ...])``."""
        events = []
        for _ in range(self.ticks_per_publish):
            for core in self.cores.values():
                core.advance(1)
            self._ticks += 1
            events.extend(self.check())
        return {name: core.collect() for name, core in self.cores.items()}, events

    # -- the checks ----------------------------------------------------------------------
    def polygon(self, name):
        """Vertices (3, 2) of platform ``name``'s base now [m]."""
        core = self.cores[name]
        return base_polygon(core.bs.params.platform, core.bs.sim.pose)

    def check(self):
        """Check contacts and the workspace edge now; return the new WorldEvents."""
        t = self.t
        events = []
        polys = _Polygons(self)
        centres = {name: (float(pose[0]), float(pose[1]), self._reach(core))
                   for name, core in self.cores.items() for pose in (core.bs.sim.pose,)}
        for i, a in enumerate(self._names):
            for b in self._names[i + 1:]:
                (xa, ya, ra), (xb, yb, rb) = centres[a], centres[b]
                if math.hypot(xb - xa, yb - ya) > ra + rb + _NEAR:
                    self._gap[(a, b)] = math.inf      # far from contact
                    continue
                event = self._check_pair(a, b, polys, t)
                if event is not None:
                    events.append(event)
        if self.workspace is not None:
            (x_lo, x_hi), (y_lo, y_hi) = self.workspace
            for name in self._names:
                core = self.cores[name]
                if core.failed:
                    continue
                x, y, reach = centres[name]
                if x_lo + reach < x < x_hi - reach and y_lo + reach < y < y_hi - reach:
                    continue          # every leg inside, whatever the heading
                legs = outside(polys[name], self.workspace)
                if legs:
                    leg = 'ABC'[legs[0]]
                    x, y = (float(v) for v in polys[name][legs[0]])
                    message = (f'{name} fell off the workspace: leg {leg} at '
                               f'({x * 1e3:.4f}, {y * 1e3:.4f}) mm is outside x '
                               f'{list(self.workspace[0])}, y {list(self.workspace[1])} m '
                               f'(t = {t:.6f} s)')
                    core.halt(message, FAULT_FELL)
                    events.append(WorldEvent(t, 'fell', (name,), (x, y), message))
        self._t_prev = t
        return events

    def _reach(self, core):
        """Circumradius of a platform's base, cached per parameter set."""
        params = core.bs.params
        cached = self._reaches.get(id(core))
        if cached is None or cached[0] is not params:
            cached = self._reaches[id(core)] = (params, circumradius(params.platform))
        return cached[1]

    def _check_pair(self, a, b, polys, t):
        ca, cb = self.cores[a], self.cores[b]
        gap = separation(polys[a], polys[b])
        before = self._gap.get((a, b), math.inf)
        self._gap[(a, b)] = gap
        if gap > 0.0:
            return None
        if before > 0.0:
            # first contact: the zero crossing of the separation since the last tick
            frac = before / (before - gap) if math.isfinite(before) else 1.0
            t_contact = self._t_prev + frac * (t - self._t_prev)
            x, y = (float(v) for v in contact_point(polys[a], polys[b]))
            message = (f'collision of {a} and {b} at ({x * 1e3:.4f}, {y * 1e3:.4f}) mm, '
                       f't = {t_contact:.6f} s: both stopped')
            ca.bs.board.trip(FAULT_COLLISION, message)
            cb.bs.board.trip(FAULT_COLLISION, message)
            return WorldEvent(float(t_contact), 'collision', (a, b), (x, y), message)
        if gap < before - _DEEPER:
            # still in contact and pressed deeper: stop again (no event: same contact)
            ca.bs.board.stop(f'in contact with {b}')
            cb.bs.board.stop(f'in contact with {a}')
        return None
