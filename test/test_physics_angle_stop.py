"""
The angle stop (MotorCommand ``stop_*``): the latch, and the simulator core that finds it.

The core must cut the drive at the stop angle however long the step it is asked to take
(the simulator node integrates up to 0.1 s at once when it catches up), so the crossing is
checked against the motor angle at the latch, and the motion after it against a run that
is cut by hand at the same instant.
"""

import math

import numpy as np
import pytest

from vibrobot_ros.params import load_params
from vibrobot_ros.physics.angle_stop import AngleStop, check_stop_spec
from vibrobot_ros.physics.motor import gravity_compensation_voltage
from vibrobot_ros.physics.simulation import PlatformSimulator, STOP_TOLERANCE_RAD

TWO_PI = 2.0 * math.pi


@pytest.fixture(scope='module')
def params():
    return load_params()


# -- the latch -------------------------------------------------------------------------------
def test_check_stop_spec_accepts_the_three_senses_and_names_bad_fields():
    assert check_stop_spec(0, 7, math.nan) == (None, '')   # no stop: the rest is ignored
    assert check_stop_spec(1, 2, 3.5) == ((1, 2, 3.5), '')
    assert check_stop_spec(-1, 0, -12) == ((-1, 0, -12.0), '')
    for args, field in (((2, 0, 0.0), 'stop_sense'), ((True, 0, 0.0), 'stop_sense'),
                        ((1, 3, 0.0), 'stop_motor'), ((-1, -1, 0.0), 'stop_motor'),
                        ((1, 0, math.inf), 'stop_angle'), ((1, 0, math.nan), 'stop_angle')):
        spec, reason = check_stop_spec(*args)
        assert spec is None and f"'{field}'" in reason, (args, reason)


def test_latch_holds_for_the_same_stop_and_releases_for_another():
    stop = AngleStop()
    assert not stop.armed and not stop.update([100.0, 100.0, 100.0])   # no stop set
    stop.set((1, 2, 10.0))
    assert stop.armed and stop.remaining([0.0, 0.0, 9.5]) == pytest.approx(0.5)
    assert not stop.update([0.0, 0.0, 9.999])
    assert stop.update([0.0, 0.0, 10.0])          # reached
    assert stop.update([0.0, 0.0, 9.0])           # swung back: still latched
    assert stop.set((1, 2, 10.0))                 # the same stop from the next command
    assert not stop.set((1, 2, 20.0))             # another one re-arms
    assert not stop.update([0.0, 0.0, 10.5])
    assert not stop.set(None) and stop.spec is None
    clockwise = AngleStop()
    clockwise.set((-1, 0, -3.0))
    assert not clockwise.update([-2.9, 0.0, 0.0]) and clockwise.update([-3.1, 0.0, 0.0])


# -- the core ---------------------------------------------------------------------------------
def _running(params, volts=(-1.3, 0.0, 1.3)):
    """Return a simulator with the translation pair D, F at speed (voltage, compensated)."""
    sim = PlatformSimulator(params)
    vg = gravity_compensation_voltage(params)
    terms = [vg if v else 0.0 for v in volts]
    sim.set_voltages(volts, terms)
    sim.advance(0.4)
    return sim, terms


def _latch_angles(sim, monkeypatch):
    """Record the motor angles whenever the core holds the motors stopped."""
    seen = []
    hold = sim._hold_stopped

    def spy():
        seen.append((sim.t, sim.motor_angles))
        hold()
    monkeypatch.setattr(sim, '_hold_stopped', spy)
    return seen


@pytest.mark.parametrize('sense, motor', [(1, 2), (-1, 0)])
def test_core_cuts_the_drive_at_the_stop_angle_within_one_long_step(params, monkeypatch,
                                                                    sense, motor):
    sim, _ = _running(params)
    assert sense * sim.motor_speeds[motor] > 800.0
    stop = float(sim.motor_angles[motor]) + sense * TWO_PI * 12.3
    seen = _latch_angles(sim, monkeypatch)
    sim.set_angle_stop(sense, motor, stop)
    assert not sim.angle_stop_latched
    sim.advance(0.1)          # ~17 revolutions in one call, as a lagging node asks
    assert sim.angle_stop_latched and len(seen) == 1
    t_latch, angles = seen[0]
    assert abs(angles[motor] - stop) <= 10 * STOP_TOLERANCE_RAD
    assert np.all(sim.inputs == 0.0)
    assert all(np.all(term == 0.0) for term in sim.angle_terms)
    assert 0.0 < t_latch - 0.4 < 0.1


def test_motion_after_the_stop_matches_a_stop_by_hand_at_that_instant(params, monkeypatch):
    sim, _ = _running(params)
    stop = float(sim.motor_angles[2]) + TWO_PI * 8.0
    seen = _latch_angles(sim, monkeypatch)
    sim.set_angle_stop(1, 2, stop)
    sim.advance(0.3)
    t_latch = seen[0][0]
    ref, _ = _running(params)
    ref.advance_to(t_latch)
    ref.set_voltages((0.0, 0.0, 0.0))
    ref.advance_to(sim.t)
    np.testing.assert_allclose(sim.pose, ref.pose, atol=1e-9)
    np.testing.assert_allclose(sim.motor_angles, ref.motor_angles, atol=1e-4)
    assert np.all(sim.motor_speeds == 0.0)      # spun down and stuck at 0 V


def test_the_latch_holds_against_new_commands_until_another_stop(params):
    sim, terms = _running(params)
    stop = float(sim.motor_angles[2]) + TWO_PI * 2.0
    sim.set_angle_stop(1, 2, stop)
    sim.advance(0.05)
    assert sim.angle_stop_latched
    for _ in range(5):          # the driver keeps sending its voltages with the same stop
        sim.set_angle_stop(1, 2, stop)
        sim.set_voltages((-1.3, 0.0, 1.3), terms)
        assert np.all(sim.inputs == 0.0)
        sim.advance(0.002)
    sim.set_angle_stop(0)       # released: the next command drives again
    sim.set_voltages((-1.3, 0.0, 1.3), terms)
    assert sim.inputs[2] == 1.3 and not sim.angle_stop_latched
    sim.advance(0.2)
    assert sim.motor_speeds[2] > 500.0


def test_a_stop_already_passed_latches_at_once(params):
    sim, _ = _running(params)
    sim.set_angle_stop(1, 2, float(sim.motor_angles[2]) - 1.0)
    assert sim.angle_stop_latched and np.all(sim.inputs == 0.0)


def test_ideal_speed_sources_stop_at_the_angle(params, monkeypatch):
    sim = PlatformSimulator(params)
    sim.set_motor_speeds((-1000.0, 0.0, 1000.0))
    sim.advance(0.05)
    stop = float(sim.motor_angles[2]) + 5.5 * TWO_PI
    seen = _latch_angles(sim, monkeypatch)
    sim.set_angle_stop(1, 2, stop)
    sim.advance(0.1)
    assert abs(seen[0][1][2] - stop) <= 10 * STOP_TOLERANCE_RAD
    assert np.all(sim.motor_speeds == 0.0)
    assert sim.motor_angles[2] == pytest.approx(stop, abs=1e-5)   # ideal: no spin-down


def test_reset_and_invalid_stops(params):
    sim, _ = _running(params)
    sim.set_angle_stop(1, 2, float(sim.motor_angles[2]) - 1.0)
    sim.reset()
    assert sim.angle_stop is None and not sim.angle_stop_latched
    with pytest.raises(ValueError, match='stop_motor'):
        sim.set_angle_stop(1, 5, 0.0)
    with pytest.raises(ValueError, match='stop_angle'):
        sim.set_angle_stop(-1, 0, math.nan)
