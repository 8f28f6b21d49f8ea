"""RunModeMonitor: synthetic revolution data, and the core's simulation in each mode."""

import math

import pytest

from vibrobot_ros.analysis import omega_c, omega_sl, omega_tip
from vibrobot_ros.analysis.run_mode import MODES, RunModeMonitor
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.simulation import PlatformSimulator, warm_up

RPM = 2.0 * math.pi / 60.0
SLIP_EVENTS = {'slip', 'stick', 'reverse', 'pivot', 'pivot_slip', 'leg_slip'}


def orbit(monitor, revolutions, step, amplitude=1e-6, samples=6, slipped=True):
    """Feed revolutions of an oscillation of ``amplitude`` drifting ``step`` per revolution."""
    x0 = 0.0
    for k in range(revolutions):
        for j in range(1, samples):
            phase = 2.0 * math.pi * j / samples
            monitor.sample((x0 + step * j / samples + amplitude * math.sin(phase), 0.0, 0.0),
                           slipping=slipped)
        x0 += step
        mode = monitor.revolution((x0, 0.0, 0.0), slipped=slipped)
    return mode


def test_modes_constant():
    assert MODES == ('static', 'closed_orbit', 'locomotion', 'tipping')


def test_starts_static_and_no_slip_is_static():
    mon = RunModeMonitor()
    assert mon.mode == 'static'
    assert orbit(mon, 5, 0.0, amplitude=0.0, slipped=False) == 'static'


def test_closed_orbit_below_ratio_of_excursion():
    mon = RunModeMonitor()
    assert orbit(mon, 6, 1e-12, amplitude=1e-6) == 'closed_orbit'
    dist, rot, ext, ext_rot = mon.net_per_revolution()
    assert dist == pytest.approx(1e-12, rel=1e-3)
    assert ext == pytest.approx(2e-6, rel=0.2)


def test_locomotion_above_ratio_of_excursion():
    mon = RunModeMonitor()
    assert orbit(mon, 6, 5e-7, amplitude=1e-6) == 'locomotion'
    # 1e-4 of the excursion is the threshold: 3e-4 of it moves, 3e-5 does not
    assert orbit(RunModeMonitor(), 6, 3e-4 * 2e-6, amplitude=1e-6) == 'locomotion'
    assert orbit(RunModeMonitor(), 6, 3e-5 * 2e-6, amplitude=1e-6) == 'closed_orbit'


def test_rotation_counts_as_motion():
    mon = RunModeMonitor()
    for k in range(1, 6):
        mon.sample((1e-6, 0.0, (k - 0.5) * 1e-3), slipping=True)
        mode = mon.revolution((0.0, 0.0, k * 1e-3), slipped=True)
    assert mode == 'locomotion'


def test_tipping_is_sticky_until_reset():
    mon = RunModeMonitor()
    orbit(mon, 3, 5e-7)
    assert mon.revolution((0.0, 0.0, 0.0), slipped=True, tipped=True) == 'tipping'
    assert orbit(mon, 3, 0.0, slipped=False) == 'tipping'
    assert mon.stopped() == 'tipping'
    assert mon.tipped
    mon.reset()
    assert mon.mode == 'static' and not mon.tipped
    assert mon.sample((0.0, 0.0, 0.0), tipped=True) == 'tipping'


def test_restart_keeps_mode_and_forgets_history():
    mon = RunModeMonitor()
    orbit(mon, 4, 5e-7)
    mon.restart()
    assert mon.mode == 'locomotion'
    assert math.isnan(mon.net_per_revolution()[0])
    # a pose jump across the restart is not counted as motion
    mon.revolution((1.0, 0.0, 0.0), slipped=True)
    assert orbit(mon, 1, 0.0) == 'locomotion'  # compares with 1.0: moved
    mon.restart()
    assert orbit(mon, 4, 0.0) == 'closed_orbit'


def test_stopped_motors_static_once_no_slip():
    mon = RunModeMonitor()
    orbit(mon, 4, 5e-7)
    assert mon.stopped(slipping=True) == 'locomotion'
    assert mon.stopped(slipping=False) == 'static'


@pytest.mark.parametrize('bad', [(0.0, 0.0), (math.nan, 0.0, 0.0), 'abc', None])
def test_bad_pose_raises(bad):
    with pytest.raises(ValueError, match='pose'):
        RunModeMonitor().revolution(bad)


@pytest.mark.parametrize('kwargs', [{'window': 0}, {'ratio': -1.0}, {'abs_tol_m': math.nan}])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ValueError):
        RunModeMonitor(**kwargs)


def run_core(rpm, duration=0.2, dt=1e-3):
    """Drive the core at D = -rpm, F = +rpm and feed the monitor as the simulator node does."""
    warm_up()
    sim = PlatformSimulator(load_params(), steps_per_cycle=24)
    w = rpm * RPM
    sim.set_motor_speeds((-w, 0.0, w))
    sim.set_reference_motor(0)
    mon = RunModeMonitor()
    n = 0
    for k in range(1, int(round(duration / dt)) + 1):
        sim.advance_to(k * dt)
        slips = [t for t, kind, _ in sim.pop_events() if kind in SLIP_EVENTS]
        cycles = sim.cycles
        for row in cycles[n:]:
            mon.revolution(row[1:], slipped=any(t <= row[0] for t in slips), tipped=sim.tipped)
            slips = [t for t in slips if t > row[0]]
        n = len(cycles)
        mon.sample(sim.pose, slipping=sim.state != 'stuck' or bool(slips), tipped=sim.tipped)
    return mon


def test_core_modes_match_the_critical_speeds():
    p = load_params().platform
    w_sl, w_c, w_tip = (omega_sl(p, 'translation') / RPM, omega_c(p, 'translation') / RPM,
                        omega_tip(p) / RPM)
    assert w_sl < 9400 < w_c < 10218 < w_tip < 11500
    assert run_core(0.5 * w_sl).mode == 'static'
    assert run_core(9400).mode == 'closed_orbit'
    assert run_core(10218).mode == 'locomotion'
    assert run_core(11500, duration=0.05).mode == 'tipping'
