"""MotorController (ROS-free): limits, ramp, watchdog, and closed-loop speed tracking."""

import math

import numpy as np
import pytest

from vibrobot_ros.analysis import omega_hop, omega_sl, omega_tip
from vibrobot_ros.control import (
    classify_pattern, ControllerConfig, MotorController, RevolutionAverager,
)
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.motor import (
    gravity_compensation_voltage, steady_state_speed, voltage_for_speed,
)
from vibrobot_ros.physics.simulation import PlatformSimulator

RPM = 2.0 * math.pi / 60.0
DT = 0.002            # control period [s] (500 Hz)
SUB = 16              # plant samples per control period, for the true revolution times
W_TARGET = 10218.0 * RPM


@pytest.fixture(scope='module')
def params():
    return load_params()


def revolution_speeds(times, angles):
    """
    Exact revolution-averaged |speed| from densely sampled angles of one motor.

    Returns (t_end, speed): for every whole revolution (|theta| passing 2 pi k),
    its end time and 2 pi / its duration.
    """
    a = np.abs(np.asarray(angles))
    turn = 2.0 * math.pi
    marks = np.arange(math.ceil(a[0] / turn), math.floor(a[-1] / turn) + 1) * turn
    t_marks = np.interp(marks, a, np.asarray(times))
    return t_marks[1:], 2.0 * math.pi / np.diff(t_marks)


def closed_loop(params, target, duration, plant_params=None, config=None,
                resend=True, command=None, phases=(0.0, 0.0, 0.0), feedback_delay=0):
    """
    Run MotorController against PlatformSimulator (the plant, voltage input).

    Every DT: update() with the plant's angles and speeds (``feedback_delay``
    control periods old), set_voltages, advance DT (sampled SUB times for the
    evaluation).  ``phases``: the motors' angles at rest at the start.
    Returns a dict of arrays.
    """
    sim = PlatformSimulator(plant_params or params)
    sim.reset(phases=phases)
    ctrl = MotorController(params, config)
    measured = []
    sim.set_voltages((0.0, 0.0, 0.0))
    command = command or ctrl.command_omega
    report = command(target, t=0.0)
    t_dense, th_dense, out, tick_t, omega_dense = [0.0], [np.zeros(3)], [], [], [np.zeros(3)]
    terms = []
    for k in range(int(round(duration / DT))):
        t = k * DT
        if resend and k:
            command(target, t=t)
        measured.append((t, sim.motor_angles, sim.motor_speeds))
        t_m, th_m, om_m = measured[max(0, len(measured) - 1 - feedback_delay)]
        v = ctrl.update(t, th_m, om_m, measured_t=t_m)
        out.append(v)
        terms.append(ctrl.angle_terms)
        tick_t.append(t)
        sim.set_voltages(v, *ctrl.angle_terms)   # as the board applies them
        times = t + DT * np.arange(1, SUB + 1) / SUB
        states = sim.advance_sampled(times)
        t_dense.extend(times)
        th_dense.extend(states[:, 6:9])
        omega_dense.extend(states[:, 9:12])
    return {'t': np.array(t_dense), 'theta': np.array(th_dense),
            'omega': np.array(omega_dense), 'V': np.array(out), 'tick': np.array(tick_t),
            'terms': np.array(terms),
            'report': report, 'ctrl': ctrl, 'sim': sim}


def settle_time(run, motor, target_abs, tol=0.01):
    """End time of the last revolution whose average is outside +-tol of the target."""
    t_end, speed = revolution_speeds(run['t'], run['theta'][:, motor])
    bad = np.flatnonzero(np.abs(speed / target_abs - 1.0) > tol)
    return (t_end[bad[-1]] if bad.size else 0.0), t_end, speed


# -- closed loop -----------------------------------------------------------------------

@pytest.fixture(scope='module')
def translation_run(params):
    return closed_loop(params, (-W_TARGET, 0.0, W_TARGET), duration=1.2)


@pytest.mark.parametrize('motor', [0, 2])
def test_omega_target_settles_within_one_percent(translation_run, motor):
    # From rest: the 20 V/s ramp, the synchronous start, then the 50 ms speed loop.
    settle, t_end, speed = settle_time(translation_run, motor, W_TARGET)
    assert settle < 0.8, f'revolution average left +-1 % at {settle:.3f} s'
    assert t_end[-1] > 1.15  # ... and stayed inside until the end of the run
    late = speed[t_end > 0.8]
    assert late.size > 50
    np.testing.assert_allclose(late, W_TARGET, rtol=0.01)
    # the integral action removes the remaining error of the average
    np.testing.assert_allclose(late[-20:].mean(), W_TARGET, rtol=1e-3)
    # the sign of rotation follows the command
    assert np.sign(translation_run['omega'][-1, motor]) == np.sign(motor - 1)


def _late_ripple(run, motor, target, after):
    """Half the peak-to-peak instantaneous |speed| after ``after`` s, relative to the target."""
    late = np.abs(run['omega'][:, motor])[run['t'] > after]
    return (late.max() - late.min()) / 2.0 / target


@pytest.fixture(scope='module')
def uncompensated_run(params):
    return closed_loop(params, (-W_TARGET, 0.0, W_TARGET), duration=1.0,
                       config=ControllerConfig(gravity_compensation=0.0))


def test_without_compensation_the_speed_ripples_but_average_is_tracked(uncompensated_run):
    # Eq. 11's m g r sin(theta) term alone: the speed ripples within each revolution by
    # about (g / r) / omega^2; the controller's own revolution average (not the ripple)
    # sits on the target.
    run = uncompensated_run
    assert np.all(run['terms'] == 0.0)
    assert 0.002 < _late_ripple(run, 2, W_TARGET, 0.7) < 0.02
    avg = run['ctrl'].average_speed
    np.testing.assert_allclose(np.abs(avg[[0, 2]]), W_TARGET, rtol=2e-3)
    assert avg[1] == 0.0


def test_gravity_compensation_takes_what_the_voltage_leaves(translation_run, uncompensated_run,
                                                            params):
    # At 10,218 rpm Eq. 11 needs 1.413 V: the 1.5 V limit leaves 0.087 V for the
    # angle-locked term, 68 % of the 0.127 V that cancels the gravity torque; the
    # ripple falls by that fraction.
    sin_term, cos_term = translation_run['terms'][-1]
    V = translation_run['V'][-1]
    vg = gravity_compensation_voltage(params)
    room = 1.5 - np.abs(V[[0, 2]])
    assert np.all(room < vg)
    np.testing.assert_allclose(sin_term[[0, 2]], room, rtol=1e-12)
    assert sin_term[1] == 0.0 and np.all(cos_term == 0.0)
    ratio = (_late_ripple(translation_run, 2, W_TARGET, 0.8)
             / _late_ripple(uncompensated_run, 2, W_TARGET, 0.7))
    assert ratio == pytest.approx(1.0 - room[1] / vg, abs=0.06)
    avg = translation_run['ctrl'].average_speed
    np.testing.assert_allclose(np.abs(avg[[0, 2]]), W_TARGET, rtol=2e-3)


def test_full_gravity_compensation_flattens_the_in_revolution_ripple(params):
    # A 1.6 V supply leaves room for the whole (R/k_T) m g r term at 10,218 rpm: the
    # speed within a revolution is then constant but for the PI's small corrections.
    run = closed_loop(params, (-W_TARGET, 0.0, W_TARGET), duration=1.0,
                      config=ControllerConfig(voltage_limit=1.6))
    sin_term, _ = run['terms'][-1]
    vg = gravity_compensation_voltage(params)
    np.testing.assert_allclose(sin_term, [vg, 0.0, vg], rtol=1e-12)
    assert _late_ripple(run, 2, W_TARGET, 0.7) < 2e-4
    np.testing.assert_allclose(np.abs(run['ctrl'].average_speed[[0, 2]]), W_TARGET, rtol=2e-3)


def test_motor_e_stays_off_and_platform_does_not_tip(translation_run):
    assert np.all(translation_run['V'][:, 1] == 0.0)
    assert not translation_run['sim'].tipped


def test_voltage_never_exceeds_limit_and_ramp_is_respected(translation_run, params):
    V = translation_run['V']
    sin_term = translation_run['terms'][:, 0]
    cfg = translation_run['ctrl'].config
    assert np.max(np.abs(V) + np.abs(sin_term)) <= cfg.voltage_limit + 1e-12
    assert np.max(np.abs(np.diff(sin_term, axis=0))) <= cfg.ramp_rate * DT + 1e-12
    # Start-up saturates at the steady-state voltage of the translation speed limit.
    cap = voltage_for_speed(params.motor, translation_run['ctrl'].speed_limit('translation'))
    assert cap < cfg.voltage_limit
    assert np.max(np.abs(V)) == pytest.approx(cap)
    steps = np.abs(np.diff(V, axis=0))
    assert np.max(steps) <= cfg.ramp_rate * DT + 1e-12
    # steady output: the feed-forward voltage of the target (exact plant model)
    np.testing.assert_allclose(np.abs(V[-1, [0, 2]]),
                               voltage_for_speed(params.motor, W_TARGET), rtol=2e-3)


def test_integral_action_corrects_a_model_error(params):
    # Plant with 10 % less motor friction than the controller's model: the
    # feed-forward alone would run about 2 % fast; the PI brings the average back.
    plant = params.replace(b=0.9 * params.motor.b, c=0.9 * params.motor.c)
    v_ff = voltage_for_speed(params.motor, W_TARGET)
    open_loop = steady_state_speed(plant.motor, v_ff)
    assert open_loop / W_TARGET - 1.0 > 0.015
    run = closed_loop(params, (-W_TARGET, 0.0, W_TARGET), duration=0.7, plant_params=plant)
    settle, t_end, speed = settle_time(run, 2, W_TARGET)
    assert settle < 0.5
    np.testing.assert_allclose(speed[t_end > 0.5], W_TARGET, rtol=0.01)
    assert abs(run['ctrl'].integral[2]) > 0.01  # volts learnt by the integrator


def test_target_above_omega_tip_is_clamped_and_reported(params):
    w_tip = omega_tip(params.platform)
    ask = 12000.0 * RPM
    assert ask > w_tip
    run = closed_loop(params, (-ask, 0.0, ask), duration=0.5)
    report = run['report']
    limit = 0.97 * w_tip
    assert report.pattern == 'translation'
    assert report.clamped == (True, False, True)
    np.testing.assert_allclose(report.applied, [-limit, 0.0, limit])
    assert report.speed_limit == pytest.approx(limit)
    assert 'omega_tip' in report.message and 'motor D' in report.message
    assert '10429 rpm' in report.message and 'clamped' in report.message
    np.testing.assert_allclose(run['ctrl'].target, [-limit, 0.0, limit])
    settle, t_end, speed = settle_time(run, 2, limit)
    assert settle < 0.5 and np.all(speed < w_tip)
    assert not run['sim'].tipped


def test_rotation_is_limited_below_omega_hop(params):
    ctrl = MotorController(params)
    w_hop = omega_hop(params.platform)
    report = ctrl.command_omega([1100.0, 1100.0, 1100.0])
    assert report.pattern == 'rotation'
    np.testing.assert_allclose(report.applied, 0.97 * w_hop)
    assert 'omega_hop' in report.message
    # below the limit: passes unchanged, nothing reported
    report = ctrl.command_omega([-900.0, -900.0, -900.0])
    assert not report.any_clamped and report.message == ''
    np.testing.assert_allclose(report.applied, -900.0)


@pytest.mark.parametrize('speeds, pattern', [
    ((-1.0, 0.0, 1.0), 'translation'),
    ((1.0, -1.0, 0.0), 'translation'),
    ((0.0, 2.0, -1.0), 'translation'),
    ((1.0, 1.0, 1.0), 'rotation'),
    ((-1.0, -2.0, -1.0), 'rotation'),
    ((1.0, 0.0, 0.0), 'other'),
    ((1.0, 1.0, 0.0), 'other'),
    ((1.0, -1.0, 1.0), 'other'),
    ((0.0, 0.0, 0.0), 'stopped'),
])
def test_classify_pattern(speeds, pattern):
    assert classify_pattern(speeds) == pattern


def test_other_patterns_use_the_smaller_critical_speed(params):
    ctrl = MotorController(params)
    low = min(omega_tip(params.platform), omega_hop(params.platform))
    assert ctrl.speed_limit('other') == pytest.approx(0.97 * low)
    report = ctrl.command_omega([1100.0, 0.0, 0.0])
    assert report.pattern == 'other' and report.clamped == (True, False, False)
    assert report.applied[0] == pytest.approx(0.97 * low)
    assert 'min(omega_tip, omega_hop)' in report.message
    with pytest.raises(ValueError, match='pattern'):
        ctrl.speed_limit('sideways')


def test_speed_margin_setting(params):
    ctrl = MotorController(params, ControllerConfig(speed_margin=0.1))
    assert ctrl.speed_limit('translation') == pytest.approx(0.9 * omega_tip(params.platform))


def test_speed_unreachable_at_the_voltage_limit_is_clamped(params):
    ctrl = MotorController(params, ControllerConfig(voltage_limit=1.0))
    reach = steady_state_speed(params.motor, 1.0)
    report = ctrl.command_omega([-900.0, 0.0, 900.0])
    assert 900.0 > reach
    np.testing.assert_allclose(report.applied, [-reach, 0.0, reach])
    assert 'voltage limit 1 V' in report.message


# -- voltage commands ------------------------------------------------------------------

def run_voltage(ctrl, volts, n, t0=0.0):
    out = []
    ctrl.command_voltage(volts, t=t0)
    for k in range(n):
        out.append(ctrl.update(t0 + k * DT))
    return np.array(out)


def test_voltage_command_passes_through_after_the_ramp(params):
    ctrl = MotorController(params)
    out = run_voltage(ctrl, [-1.2, 0.0, 1.2], 60)
    np.testing.assert_allclose(out[-1], [-1.2, 0.0, 1.2])
    steps = np.abs(np.diff(out, axis=0))
    assert np.max(steps) == pytest.approx(ctrl.config.ramp_rate * DT)
    # 1.2 V at 20 V/s: 60 ms, 30 periods, linear
    np.testing.assert_allclose(out[:31, 2], np.arange(31) * 0.04, atol=1e-12)
    assert ctrl.last_report.mode == 'voltage' and not ctrl.last_report.any_clamped


@pytest.mark.parametrize('rate', [5.0, 100.0])
def test_ramp_rate_limits_a_reversal(params, rate):
    ctrl = MotorController(params, ControllerConfig(ramp_rate=rate, command_timeout=5.0))
    n = int(1.3 / rate / DT) + 5
    run_voltage(ctrl, [1.3, 0.0, 0.0], n)
    assert ctrl.output[0] == pytest.approx(1.3)
    out = run_voltage(ctrl, [-1.3, 0.0, 0.0], int(2.6 / rate / DT) + 5, t0=n * DT)
    steps = np.abs(np.diff(out[:, 0]))
    assert np.max(steps) <= rate * DT * (1 + 1e-9)
    first = np.flatnonzero(out[:, 0] <= -1.3 + 1e-12)[0]
    assert (first + 1) * DT == pytest.approx(2.6 / rate, abs=DT)  # out[0] is one step on


def test_voltage_over_the_limit_is_clamped_and_reported(params):
    ctrl = MotorController(params, ControllerConfig(voltage_limit=1.0))
    report = ctrl.command_voltage([-2.0, 0.0, 1.2])
    assert report.clamped == (True, False, True)
    np.testing.assert_allclose(report.applied, [-1.0, 0.0, 1.0])
    assert 'voltage limit 1 V' in report.message
    out = run_voltage(ctrl, [-2.0, 0.0, 1.2], 100)
    assert np.max(np.abs(out)) == pytest.approx(1.0)


def test_voltage_that_would_tip_the_platform_is_clamped(params):
    # 1.5 V on a D/F translation would run 11,667 rpm, above omega_tip: the voltage is
    # held at the steady-state voltage of the translation speed limit.
    ctrl = MotorController(params)
    limit = 0.97 * omega_tip(params.platform)
    report = ctrl.command_voltage([-1.5, 0.0, 1.5])
    v_cap = voltage_for_speed(params.motor, limit)
    assert v_cap < 1.5
    np.testing.assert_allclose(report.applied, [-v_cap, 0.0, v_cap])
    assert report.pattern == 'translation' and 'steady-state voltage' in report.message
    # a voltage below the start voltage does not count as a running motor
    report = ctrl.command_voltage([-1.5, 0.3, 1.5])
    assert report.pattern == 'translation' and report.clamped == (True, False, True)


# -- watchdog, bad input ---------------------------------------------------------------

def test_watchdog_drops_to_zero_after_the_timeout(params):
    ctrl = MotorController(params, ControllerConfig(command_timeout=0.5))
    out = run_voltage(ctrl, [1.0, -1.0, 0.0], 250)  # last update at 0.498 s
    np.testing.assert_allclose(out[-1], [1.0, -1.0, 0.0])
    assert ctrl.update(0.5) == pytest.approx([1.0, -1.0, 0.0])  # exactly the timeout
    assert not ctrl.watchdog_tripped
    v = ctrl.update(0.502)
    np.testing.assert_array_equal(v, 0.0)  # at once, not ramped
    assert ctrl.watchdog_tripped and ctrl.mode == 'idle'
    np.testing.assert_array_equal(ctrl.update(0.6), 0.0)
    # a new command resumes from 0 V, ramped
    ctrl.command_voltage([1.0, -1.0, 0.0], t=0.6)
    v = ctrl.update(0.602)
    np.testing.assert_allclose(v, [0.04, -0.04, 0.0])
    assert not ctrl.watchdog_tripped


def test_watchdog_in_omega_mode_and_command_time_default(params):
    ctrl = MotorController(params)
    ctrl.update(10.0)
    ctrl.command_omega([-1000.0, 0.0, 1000.0])  # no t: stamped by the next update
    assert ctrl.update(10.002)[2] > 0.0
    assert ctrl.time_since_command(10.3) == pytest.approx(0.298)
    assert ctrl.update(10.4)[2] > 0.0
    np.testing.assert_array_equal(ctrl.update(10.503), 0.0)
    assert ctrl.watchdog_tripped


@pytest.mark.parametrize('bad, match', [
    ([1.0, math.nan, 0.0], r'omega\[1\] \(motor E\) must be finite'),
    ([math.inf, 0.0, 0.0], r'omega\[0\] \(motor D\) must be finite'),
    ([1.0, 2.0], 'must have 3 values'),
    ([1.0, 2.0, 3.0, 4.0], 'must have 3 values'),
    ('abc', 'must be 3 numbers'),
    ([[1.0, 2.0, 3.0]], 'must have 3 values'),
])
def test_bad_commands_raise_and_keep_the_last_command(params, bad, match):
    ctrl = MotorController(params)
    ctrl.command_omega([-1000.0, 0.0, 1000.0], t=0.0)
    with pytest.raises(ValueError, match=match):
        ctrl.command_omega(bad, t=0.1)
    with pytest.raises(ValueError):
        ctrl.command_voltage(bad, t=0.1)
    np.testing.assert_allclose(ctrl.target, [-1000.0, 0.0, 1000.0])
    assert ctrl.mode == 'omega'
    assert ctrl.time_since_command(0.2) == pytest.approx(0.2)  # refused: no watchdog reset


def test_bad_times_and_measurements_raise(params):
    ctrl = MotorController(params)
    ctrl.update(1.0)
    with pytest.raises(ValueError, match='backwards'):
        ctrl.update(0.5)
    with pytest.raises(ValueError, match='finite'):
        ctrl.update(math.nan)
    with pytest.raises(ValueError, match=r'measured_theta\[2\]'):
        ctrl.update(1.1, [0.0, 0.0, math.nan], None)
    with pytest.raises(ValueError, match='measured_omega must have 3'):
        ctrl.update(1.2, None, [0.0, 0.0])
    with pytest.raises(ValueError, match='command time'):
        ctrl.command_voltage([0.0, 0.0, 0.0], t=math.inf)


@pytest.mark.parametrize('field, value', [
    ('voltage_limit', -0.1), ('voltage_limit', math.nan), ('speed_margin', 1.0),
    ('speed_margin', -0.01), ('ramp_rate', 0.0), ('ramp_rate', math.inf),
    ('command_timeout', 0.0), ('tracking_time_constant', -1.0), ('voltage_limit', 'x'),
    ('gravity_compensation', -0.1), ('gravity_compensation', 2.0),
])
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerConfig(**{field: value})
    with pytest.raises(ValueError, match='unknown'):
        ControllerConfig().replace(gain=1.0)


def test_voltage_command_angle_terms_pass_through_within_the_peak_limit(params):
    ctrl = MotorController(params)
    report = ctrl.command_voltage([1.2, 0.0, -1.0], t=0.0, sin_term=[0.1, 0.05, 0.6],
                                  cos_term=[0.0, 0.0, 0.8])
    # F: |V| 1.0 leaves 0.5 V of the 1.5 V limit for an amplitude of 1.0 V: halved.
    assert report.clamped == (False, False, True)
    assert 'angle terms of amplitude 1 V scaled to 0.5 V' in report.message
    for k in range(200):
        v = ctrl.update(k * DT)
    sin_term, cos_term = ctrl.angle_terms
    np.testing.assert_allclose(v, [1.2, 0.0, -1.0])
    np.testing.assert_allclose(sin_term, [0.1, 0.05, 0.3])
    np.testing.assert_allclose(cos_term, [0.0, 0.0, 0.4])
    assert np.max(np.abs(v) + np.hypot(sin_term, cos_term)) <= 1.5 + 1e-12
    # a plain voltage command drops them (ramped), a stop at once
    ctrl.command_voltage([1.2, 0.0, -1.0], t=0.4)
    ctrl.update(0.4)
    np.testing.assert_allclose(ctrl.angle_terms[0], [0.06, 0.01, 0.26])
    ctrl.stop()
    assert not np.any(ctrl.angle_terms) and not np.any(ctrl.update(0.402))


def test_angle_terms_follow_the_omega_command_and_the_watchdog(params):
    ctrl = MotorController(params, ControllerConfig(command_timeout=0.5))
    vg = gravity_compensation_voltage(params)
    ctrl.command_omega([-950.0, 0.0, 950.0], t=0.0)
    for k in range(100):
        ctrl.update(k * DT)
    # 950 rad/s needs 1.31 V: room for the whole term; motor E (0 rad/s) gets none
    assert np.max(np.abs(ctrl.output)) == pytest.approx(voltage_for_speed(params.motor, 950.0))
    assert voltage_for_speed(params.motor, 950.0) + vg < 1.5
    np.testing.assert_allclose(ctrl.angle_terms[0], [vg, 0.0, vg], rtol=1e-12)
    np.testing.assert_array_equal(ctrl.angle_terms[1], 0.0)
    with pytest.raises(ValueError, match='gravity_compensation'):
        ControllerConfig(gravity_compensation=math.nan)
    ctrl.configure(ControllerConfig(command_timeout=0.5, gravity_compensation=0.5))
    for k in range(5):     # ramped down at 20 V/s
        ctrl.update(0.2 + k * DT)
    np.testing.assert_allclose(ctrl.angle_terms[0], [0.5 * vg, 0.0, 0.5 * vg], rtol=1e-12)
    ctrl.update(0.6)   # no command for 0.6 s: the watchdog
    assert ctrl.watchdog_tripped
    assert not np.any(ctrl.angle_terms)


def test_zero_target_gives_zero_volts_and_no_feedback_gives_feed_forward(params):
    ctrl = MotorController(params, ControllerConfig(ramp_rate=1e3))
    ctrl.command_omega([0.0, -800.0, 0.0], t=0.0)
    for k in range(10):
        v = ctrl.update(k * DT)  # no measurement: feed-forward only
    assert not ctrl.feedback_active
    np.testing.assert_allclose(v, [0.0, voltage_for_speed(params.motor, -800.0), 0.0])
    np.testing.assert_array_equal(ctrl.integral, 0.0)


def test_configure_limits_the_active_command_again(params):
    ctrl = MotorController(params)
    ctrl.command_voltage([1.2, 0.0, -1.2], t=0.0)
    report = ctrl.configure(ctrl.config.replace(voltage_limit=1.0))
    assert report.clamped == (True, False, True)
    np.testing.assert_allclose(ctrl.target, [1.0, 0.0, -1.0])
    ctrl.stop()
    assert ctrl.configure(ctrl.config.replace(voltage_limit=1.5)) is None
    assert ctrl.mode == 'idle'


def test_gains(params):
    ctrl = MotorController(params)
    m = params.motor
    gain = (m.k_T / m.R) / (m.k_T ** 2 / m.R + m.b)
    tau_m = m.J / (m.k_T ** 2 / m.R + m.b)
    assert ctrl.kp == pytest.approx((2 * tau_m / 0.05 - 1) / gain)
    assert ctrl.ki == pytest.approx(tau_m / (gain * 0.05 ** 2))
    assert ctrl.kp == pytest.approx(3.46e-4, rel=0.01)


# -- revolution average ----------------------------------------------------------------

@pytest.fixture(scope='module')
def steady_motor(params):
    """Motor D at 1.413 V (about 10,218 rpm) in steady state, sampled every 0.25 ms."""
    sim = PlatformSimulator(params)
    sim.set_voltages((1.413, 0.0, 0.0))
    sim.advance(0.4)
    times = sim.t + np.arange(1, 801) * 2.5e-4
    states = sim.advance_sampled(times)
    t_rev, speed = revolution_speeds(times, states[:, 6])
    return times, states[:, 6], states[:, 9], speed.mean()


@pytest.mark.parametrize('every', [1, 8, 20])  # 0.25, 2 and 5 ms between samples
@pytest.mark.parametrize('wrapped', [False, True])
def test_revolution_average_removes_the_ripple(steady_motor, every, wrapped):
    times, theta, omega, mean = steady_motor
    assert (omega.max() - omega.min()) / 2 / mean > 0.004  # +-0.4 % ripple
    avg = RevolutionAverager()
    got = []
    for t, th, w in zip(times[::every], theta[::every], omega[::every]):
        if wrapped:
            th = (th + math.pi) % (2 * math.pi) - math.pi
        avg.add(t, [th, 0.0, 0.0], [w, 0.0, 0.0])
        got.append(avg.average[0])
    got = np.array(got[len(got) // 4:])
    np.testing.assert_allclose(got, mean, rtol=5e-4)


def test_revolution_average_from_angles_or_speeds_alone(steady_motor):
    times, theta, omega, mean = steady_motor
    only_theta, only_omega = RevolutionAverager(), RevolutionAverager()
    for t, th, w in zip(times[::4], theta[::4], omega[::4]):
        only_theta.add(t, [th, 0.0, 0.0], None)
        only_omega.add(t, None, [w, 0.0, 0.0])
    assert only_theta.average[0] == pytest.approx(mean, rel=5e-4)
    assert only_omega.average[0] == pytest.approx(mean, rel=5e-4)


def test_revolution_average_history_rules():
    avg = RevolutionAverager(window=0.25)
    assert np.all(np.isnan(avg.average))
    assert avg.add(0.0, [0.0, 0.0, 0.0], [10.0, -10.0, 0.0])
    np.testing.assert_allclose(avg.average, [10.0, -10.0, 0.0])  # < 1 revolution: latest
    assert not avg.add(0.0, [0.0, 0.0, 0.0], [10.0, -10.0, 0.0])  # duplicate time
    assert avg.add(0.01, [0.1, -0.1, 0.0], [10.0, -10.0, 0.0])
    assert avg.count == 2
    avg.add(0.005, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])  # clock reset: history restarts
    assert avg.count == 1
    avg.add(1.0, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])  # gap longer than the window
    assert avg.count == 1
    with pytest.raises(ValueError, match='angles or speeds'):
        avg.add(2.0)
    with pytest.raises(ValueError, match='window'):
        RevolutionAverager(window=0.0)


# -- speed limit under stale feedback, phase lock -----------------------------------------

def test_stale_feedback_cannot_overshoot_past_the_speed_limit(params):
    # Feedback 10 ms late (a loaded machine): the PI alone would overshoot; the voltage
    # cap at the steady state of the speed limit (Eq. 11) keeps the platform below
    # omega_tip, which it does not reach.
    ctrl = MotorController(params)
    w_lim = ctrl.speed_limit('translation')
    run = closed_loop(params, (-w_lim, 0.0, w_lim), duration=0.5, feedback_delay=5)
    _, speed = revolution_speeds(run['t'], run['theta'][:, 2])
    assert np.max(speed) <= w_lim * 1.001
    assert np.max(np.abs(run['omega'][:, 2])) < omega_tip(params.platform)
    assert not run['sim'].tipped
    assert speed[-1] == pytest.approx(w_lim, rel=0.01)


def _phase_spread(theta, signs):
    phase = np.asarray(signs)[None, :] * theta
    rel = phase - phase[:, [0]]
    return np.abs(np.remainder(rel + math.pi, 2 * math.pi) - math.pi)


@pytest.mark.parametrize('signs,delay', [((-1.0, 0.0, 1.0), 0), ((1.0, 1.0, 1.0), 0),
                                         ((-1.0, 0.0, 1.0), 10)])
def test_synchronous_start_puts_the_masses_in_step_before_the_platform_moves(params, signs,
                                                                             delay):
    # Motors that stopped land at any angle; the paper's patterns need s_i theta_i equal.
    # delay = 10: feedback 20 ms old (a loaded machine); the lock must stay stable.
    phases = (1.3, -0.4, -2.1)
    w = 0.97 * (omega_tip(params.platform) if signs[1] == 0.0 else omega_hop(params.platform))
    target = np.array(signs) * w
    run = closed_loop(params, target, duration=1.5, phases=phases, feedback_delay=delay)
    ctrl, sim = run['ctrl'], run['sim']
    running = [i for i in range(3) if signs[i] != 0.0]
    spread = _phase_spread(run['theta'][:, running], np.array(signs)[running])
    fast = np.max(np.abs(run['omega'][:, running]), axis=1)
    # The group stays below omega_sl (no leg slides, Eq. 15; it aims at the sync speed,
    # below that) until the phases are within the tolerance, then runs up and stays locked.
    w_sl = min(omega_sl(params.platform, 'translation'), omega_sl(params.platform, 'rotation'))
    first_fast = np.flatnonzero(fast > w_sl)[0]
    assert np.max(spread[first_fast]) <= 2 * ctrl.config.sync_tolerance
    assert np.max(spread[-1]) < 0.01   # rad; Fig. 16 shows what 5 deg (0.087 rad) does
    assert not ctrl.synchronising
    # Without the lock the same start runs out of step and the platform drifts sideways
    # (translation) or translates (rotation), as Fig. 16 shows for a 5 deg offset.
    off = closed_loop(params, target, duration=1.5, phases=phases, feedback_delay=delay,
                      config=ControllerConfig(phase_time_constant=0.0))
    assert np.max(_phase_spread(off['theta'][-1:, running], np.array(signs)[running])) > 0.3
    locked_xy = np.hypot(*sim.pose[:2]) if signs[1] != 0.0 else abs(sim.pose[1])
    free_xy = np.hypot(*off['sim'].pose[:2]) if signs[1] != 0.0 else abs(off['sim'].pose[1])
    assert locked_xy < 0.1 * free_xy


def test_every_start_from_a_stop_synchronises_again(params):
    # The same pattern after a stop (the motors land at any angle) synchronises again,
    # each time the same way, however long ago the first start was: the planner predicts
    # a block's spin-up from one such start (control/spin_up.py).  Before, the group
    # stayed "synced" after a stop, and the sync timeout counted from the first start.
    sim = PlatformSimulator(params)
    sim.set_voltages((0.0, 0.0, 0.0))
    ctrl = MotorController(params)
    w = 0.97 * omega_tip(params.platform)
    t, held = 0.0, []
    for start in range(3):
        sim.reset(phases=(0.3, 0.0, -0.2))     # out of step by 0.1 rad, each time
        sim.set_voltages((0.0, 0.0, 0.0))
        for k in range(50):                        # at rest, measured (as the driver is)
            ctrl.update(t, sim.motor_angles, sim.motor_speeds)
            sim.advance(2e-3)
            t += 2e-3
        sync_time = 0.0
        for k in range(400):                       # 0.8 s at 500 Hz
            if k % 10 == 0:
                ctrl.command_omega((-w, 0.0, w), t=t)
            volts = ctrl.update(t, sim.motor_angles, sim.motor_speeds)
            sync_time += 2e-3 if ctrl.synchronising else 0.0
            sim.set_voltages(volts, *ctrl.angle_terms)
            sim.advance(2e-3)
            t += 2e-3
        held.append(sync_time)
        assert abs(sim.motor_speeds[2]) == pytest.approx(w, rel=0.01)
        for k in range(150):                       # a stop: 0 rad/s until the motors rest
            if k % 10 == 0:
                ctrl.command_omega((0.0, 0.0, 0.0), t=t)
            sim.set_voltages(ctrl.update(t, sim.motor_angles, sim.motor_speeds))
            sim.advance(2e-3)
            t += 2e-3
        t += 3.0 * ctrl.config.sync_timeout        # long idle: the timeout must not count it
    assert all(0.05 < h < 0.5 for h in held), held
    assert max(held) - min(held) < 0.05
    assert ctrl.sync_timeouts == 0


def test_phase_errors_follow_the_pattern_convention(params):
    ctrl = MotorController(params)
    ctrl.command_omega((-1000.0, 0.0, 1000.0), t=0.0)
    ctrl.update(0.0, (0.5, 0.0, -0.5), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(ctrl.phase_errors(), 0.0, atol=1e-12)  # theta_D = -theta_F
    ctrl.update(0.001, (0.5, 0.0, -0.3), (0.0, 0.0, 0.0))
    err = ctrl.phase_errors()
    assert err[0] == pytest.approx(0.1) and err[2] == pytest.approx(-0.1) and err[1] == 0.0
    ctrl.command_omega((1000.0, 900.0, 1000.0), t=0.001)  # only D and F share a speed
    ctrl.update(0.002, (0.3, 2.0, 0.5), (0.0, 0.0, 0.0))
    err = ctrl.phase_errors()
    assert err[1] == 0.0 and err[0] == pytest.approx(0.1) and err[2] == pytest.approx(-0.1)
