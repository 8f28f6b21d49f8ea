"""DC vibration motor (Eq. 10-11, Table 1) alone and inside the platform simulator."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vibrobot_ros.params import load_params
from vibrobot_ros.physics import motor as mo
from vibrobot_ros.physics.model import build_parameter_vector
from vibrobot_ros.physics.simulation import PlatformSimulator, simulate

RPM = 2.0 * math.pi / 60.0


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def motor(params):
    return params.motor


@pytest.fixture(scope='module')
def P(params):
    return build_parameter_vector(params)


def _eq11(params, V):
    """Right-hand side of Eq. 11 (Coulomb term against the rotation) for solve_ivp."""
    mo_, p = params.motor, params.platform

    def rhs(t, y):
        th, w = y
        return [w, (-(mo_.k_T ** 2 / mo_.R) * w - p.m * p.g * p.r * math.sin(th)
                    - mo_.c * math.copysign(1.0, w) - mo_.b * w + mo_.k_T / mo_.R * V) / mo_.J]
    return rhs


def _revolution_times(params, V, t_end, n_max=400):
    """Return the times at which a motor started from rest at theta = 0 completes a turn."""
    sense = 1.0 if V > 0 else -1.0
    events = []
    for k in range(1, n_max):
        def ev(t, y, k=k):
            return sense * y[0] - 2.0 * math.pi * k
        ev.direction = 1.0
        events.append(ev)
    sol = solve_ivp(_eq11(params, V), (0.0, t_end), [0.0, sense * 1e-12], method='DOP853',
                    rtol=1e-12, atol=1e-14, events=events)
    return np.sort(np.concatenate([e for e in sol.t_events if len(e)]))


def _mean_speed(times, t_from):
    """Mean |speed| over the whole revolutions that start after t_from."""
    sel = times[times >= t_from]
    assert len(sel) >= 3
    return 2.0 * math.pi * (len(sel) - 1) / (sel[-1] - sel[0])


# --- closed-form helpers --------------------------------------------------------------------

def test_nominal_speed_at_nominal_voltage(motor):
    # Table 1: ~1.4 V, 10,000 rpm
    assert mo.steady_state_speed(motor, 1.4) == pytest.approx(10000.0 * RPM, rel=1e-9)
    assert mo.steady_state_speed(motor, -1.4) == pytest.approx(-10000.0 * RPM, rel=1e-9)


@pytest.mark.parametrize('V', [0.0, 0.3, 0.7, 0.79, 0.8, -0.5, -0.8])
def test_no_speed_below_starting_voltage(motor, V):
    # Table 1: starting voltage 0.8 V
    assert mo.steady_state_speed(motor, V) == 0.0


def test_speed_just_above_starting_voltage(motor):
    assert mo.steady_state_speed(motor, 0.8001) > 0.0
    assert mo.steady_state_speed(motor, -0.8001) < 0.0


def test_speed_is_affine_in_voltage(motor):
    # above the starting voltage: omega = (k_T/R) (V - 0.8) / (k_T^2/R + b)
    slope = motor.k_T / motor.R / (motor.k_T ** 2 / motor.R + motor.b)
    for V in (0.9, 1.0, 1.2, 1.4, 2.0):
        assert mo.steady_state_speed(motor, V) == pytest.approx(slope * (V - 0.8), rel=1e-12)


@pytest.mark.parametrize('rpm', [1.0, 3000.0, 8519.4, 9685.6, 10218.0, 12000.0, -9400.0,
                                 -10000.0])
def test_voltage_for_speed_inverts(motor, rpm):
    w = rpm * RPM
    V = mo.voltage_for_speed(motor, w)
    assert abs(V) > 0.8
    assert math.copysign(1.0, V) == math.copysign(1.0, w)
    assert mo.steady_state_speed(motor, V) == pytest.approx(w, rel=1e-12)


def test_voltage_for_speed_round_trip_random(motor):
    rng = np.random.default_rng(2)
    for V in rng.uniform(0.81, 3.0, size=50) * rng.choice([-1.0, 1.0], size=50):
        assert mo.voltage_for_speed(motor, mo.steady_state_speed(motor, V)) == \
            pytest.approx(V, rel=1e-12)
    assert mo.voltage_for_speed(motor, 0.0) == 0.0
    assert mo.voltage_for_speed(motor, 10000.0 * RPM) == pytest.approx(1.4, rel=1e-12)


def test_time_constant(motor):
    tau = mo.time_constant(motor)
    assert tau == pytest.approx(0.040, rel=0.01)
    assert tau == pytest.approx(motor.J / (motor.k_T ** 2 / motor.R + motor.b), rel=1e-15)


def test_motor_torque_and_acceleration_kernels(params, P):
    m, p = params.motor, params.platform
    rng = np.random.default_rng(4)
    for _ in range(50):
        th, w, V = rng.uniform(-7, 7), rng.uniform(-1500, 1500), rng.uniform(-2, 2)
        Vs, Vc = rng.uniform(-0.3, 0.3, size=2)
        T = mo.motor_torque(P, w, V)
        assert T == pytest.approx(m.k_T * (V - m.k_T * w) / m.R, rel=1e-14, abs=1e-20)
        a = mo.motor_acceleration(P, th, w, V, 0.0, 0.0, False)
        expected = (T - p.m * p.g * p.r * math.sin(th) - m.c * math.copysign(1.0, w)
                    - m.b * w) / m.J
        assert a == pytest.approx(expected, rel=1e-9, abs=1e-6)
        # angle-locked terms: Eq. 11 at the voltage V + Vs sin(theta) + Vc cos(theta)
        v_th = V + Vs * math.sin(th) + Vc * math.cos(th)
        assert mo.applied_voltage(th, V, Vs, Vc) == pytest.approx(v_th, rel=1e-14)
        a = mo.motor_acceleration(P, th, w, V, Vs, Vc, False)
        expected = (mo.motor_torque(P, w, v_th) - p.m * p.g * p.r * math.sin(th)
                    - m.c * math.copysign(1.0, w) - m.b * w) / m.J
        assert a == pytest.approx(expected, rel=1e-9, abs=1e-6)
        assert mo.motor_acceleration(P, th, w, V, Vs, Vc, True) == 0.0


def test_motor_drive_at_rest(params, P):
    m, p = params.motor, params.platform
    assert mo.motor_drive(P, 0.0, 0.8, 0.0, 0.0) == pytest.approx(m.c, rel=1e-12)
    assert mo.motor_drive(P, math.pi / 2, 1.0, 0.0, 0.0) == pytest.approx(
        m.k_T / m.R - p.m * p.g * p.r, rel=1e-12)
    assert mo.motor_drive(P, 0.0, 0.8, 0.5, 0.2) == pytest.approx(
        m.k_T / m.R * 1.0, rel=1e-12)


def test_gravity_compensation_voltage_cancels_the_gravity_torque(params, P):
    """(k_T/R) V_s sin(theta) = m g r sin(theta): the drive no longer depends on theta."""
    m, p = params.motor, params.platform
    Vs = mo.gravity_compensation_voltage(params)
    assert Vs == pytest.approx(m.R / m.k_T * p.m * p.g * p.r, rel=1e-15)
    assert Vs == pytest.approx(0.12728, rel=1e-4)     # Table 1-2 values
    for th in np.linspace(-7.0, 7.0, 29):
        assert mo.motor_drive(P, th, 1.1, Vs, 0.0) == pytest.approx(m.k_T / m.R * 1.1,
                                                                    rel=1e-12)
        a = mo.motor_acceleration(P, th, 1000.0, 1.1, Vs, 0.0, False)
        assert a == pytest.approx(mo.motor_acceleration(P, 0.0, 1000.0, 1.1, 0.0, 0.0, False),
                                  rel=1e-9)


# --- inside the simulator -------------------------------------------------------------------

@pytest.mark.parametrize('V', [1.0, 1.4])
def test_simulator_reaches_eq11_steady_speed(params, motor, V):
    """D at +V, F at -V: cycle-averaged speeds reach Eq. 11's steady state."""
    T_END = 0.5
    for ref, sense in ((0, 1.0), (2, -1.0)):
        sim = PlatformSimulator(params)
        sim.set_voltages((V, 0.0, -V))
        sim.set_reference_motor(ref)
        sim.advance(T_END)
        assert sim.input_mode == 'voltage'
        speeds = sim.motor_speeds
        assert math.copysign(1.0, speeds[ref]) == sense
        assert speeds[1] == 0.0
        times = sim.cycles[:, 0]
        w_avg = _mean_speed(times, 0.4)        # > 10 time constants after the start
        w_ss = abs(mo.steady_state_speed(motor, V))
        assert w_avg == pytest.approx(w_ss, rel=2e-3), (
            f'motor {ref}: cycle-averaged {w_avg / RPM:.2f} rpm vs Eq. 11 {w_ss / RPM:.2f} rpm')
        # the instantaneous speed ripples around it (m g r sin(theta))
        assert abs(abs(speeds[ref]) / w_ss - 1.0) < 0.1
        # and against an independent integration of Eq. 11 (the platform does not act
        # back on the motors): revolution times agree
        ref_times = _revolution_times(params, sense * V, T_END)
        n = min(len(times), len(ref_times))
        assert abs(len(times) - len(ref_times)) <= 1 and n > 10
        assert np.max(np.abs(times[:n] - ref_times[:n])) < 1e-6, (times[:3], ref_times[:3])


def test_simulate_voltage_reaches_nominal_speed(params, motor):
    res = simulate(params, 0.5, voltage=(1.4, 0.0, -1.4))
    w_avg = _mean_speed(res.cycles[:, 0], 0.4)
    assert w_avg == pytest.approx(10000.0 * RPM, rel=2e-3)
    assert res.motor_speed[-1, 0] > 0.0 > res.motor_speed[-1, 2]
    assert np.all(res.motor_speed[:, 1] == 0.0)
    assert res.event_counts.get('motor_start', 0) == 2


def test_spin_up_follows_time_constant(params, motor):
    """Linearised Eq. 11: the speed reaches 1 - 1/e of the final value after ~tau."""
    sim = PlatformSimulator(params)
    sim.set_voltages((1.4, 0.0, 0.0))
    sim.set_reference_motor(0)
    sim.advance(0.3)
    times = sim.cycles[:, 0]
    # mean speed of each revolution, at the revolution's mid-time
    mid = 0.5 * (times[1:] + times[:-1])
    w = 2.0 * math.pi / np.diff(times)
    w_ss = mo.steady_state_speed(motor, 1.4)
    t63 = np.interp(1.0 - math.exp(-1.0), w / w_ss, mid)
    assert t63 == pytest.approx(mo.time_constant(motor), rel=0.1)


def test_motor_below_starting_voltage_never_starts(params):
    sim = PlatformSimulator(params)
    sim.reset(phases=(0.0, 0.0, 0.0))
    sim.set_voltages((0.7, 0.0, -0.7))
    for _ in range(50):
        sim.advance(0.004)
        assert np.all(sim.motor_speeds == 0.0)
        assert np.all(sim.motor_angles == 0.0)
    events = sim.pop_events()
    assert all(kind != 'motor_start' for _t, kind, _i in events)
    assert 'motor_start' not in sim.event_counts
    assert sim.state == 'stuck'
    assert np.all(sim.pose == 0.0)


def _stop_reference(params, th0, w0, V):
    """Integrate Eq. 11 from (th0, w0) on the branch sgn(omega) = sgn(w0) to omega = 0."""
    mo_, p = params.motor, params.platform
    sense = math.copysign(1.0, w0)

    def rhs(t, y):
        th, w = y
        return [w, (-(mo_.k_T ** 2 / mo_.R) * w - p.m * p.g * p.r * math.sin(th)
                    - sense * mo_.c - mo_.b * w + mo_.k_T / mo_.R * V) / mo_.J]

    def stop(t, y):
        return y[1]
    stop.terminal = True
    sol = solve_ivp(rhs, (0.0, 2.0), [th0, w0], events=stop, method='DOP853', rtol=1e-12,
                    atol=1e-13)
    assert len(sol.t_events[0]) == 1
    return float(sol.t_events[0][0]), float(sol.y_events[0][0][0])


def _sticks(params, th, V):
    mo_, p = params.motor, params.platform
    return abs(mo_.k_T / mo_.R * V - p.m * p.g * p.r * math.sin(th)) <= mo_.c


def test_subthreshold_motor_helped_by_gravity_starts_then_stops(params, motor):
    """At theta = -90 deg gravity adds m g r to 0.7 V's drive: it starts, cannot keep turning."""
    p = params.platform
    assert motor.k_T / motor.R * 0.7 < motor.c < motor.k_T / motor.R * 0.7 + p.m * p.g * p.r
    t_stop, th_stop = _stop_reference(params, -math.pi / 2, 1e-12, 0.7)
    assert _sticks(params, th_stop, 0.7)           # it stays where it stops
    sim = PlatformSimulator(params)
    sim.reset(phases=(-math.pi / 2, 0.0, 0.0))
    sim.set_voltages((0.7, 0.0, 0.0))
    sim.advance(0.5)
    events = sim.pop_events()
    starts = [t for t, kind, i in events if kind == 'motor_start' and i == 0]
    stops = [t for t, kind, i in events if kind == 'motor_stop' and i == 0]
    got = (f'reference: stop at t = {t_stop:.6f} s, theta = {th_stop:.6f} rad; simulator: '
           f'stops at {stops}, theta = {sim.motor_angles[0]:.6f} rad, '
           f'omega = {sim.motor_speeds[0]:.6g} rad/s at t = {sim.t} s')
    assert starts == [0.0], got
    assert len(stops) == 1, got
    assert stops[0] == pytest.approx(t_stop, abs=1e-4), got
    assert sim.motor_speeds[0] == 0.0, got
    assert sim.motor_angles[0] == pytest.approx(th_stop, abs=1e-3), got


@pytest.mark.parametrize('V_after', [0.0, 0.3, 0.5, 0.7, -0.5])
def test_spin_down_below_starting_voltage_stops(params, V_after):
    """1.4 V, then a voltage below 0.8 V: the motor decelerates and stops for good (Eq. 11)."""
    sim = PlatformSimulator(params)
    sim.set_voltages((1.4, 0.0, 0.0))
    sim.advance(0.2)
    th0, w0, t0 = sim.motor_angles[0], sim.motor_speeds[0], sim.t
    sim.pop_events()
    t_stop, th_stop = _stop_reference(params, th0, w0, V_after)
    assert _sticks(params, th_stop, V_after)
    sim.set_voltages((V_after, 0.0, 0.0))
    sim.advance(0.3)
    stops = [t - t0 for t, kind, i in sim.pop_events() if kind == 'motor_stop' and i == 0]
    got = (f'{V_after} V after 1.4 V: reference stops {t_stop * 1e3:.3f} ms after the switch at '
           f'theta = {th_stop:.5f} rad; simulator: stops at {[x * 1e3 for x in stops]} ms, '
           f'theta = {sim.motor_angles[0]:.5f} rad, omega = {sim.motor_speeds[0]:.6g} rad/s '
           f'{sim.t - t0:.3f} s after the switch')
    assert len(stops) == 1, got
    assert stops[0] == pytest.approx(t_stop, abs=1e-4), got
    assert sim.motor_speeds[0] == 0.0, got
    assert sim.motor_angles[0] == pytest.approx(th_stop, abs=1e-3), got


def test_voltage_reversal(params, motor):
    sim = PlatformSimulator(params)
    sim.set_voltages((1.4, 0.0, 0.0))
    sim.advance(0.3)
    sim.set_voltages((-1.4, 0.0, 0.0))
    sim.set_reference_motor(0)
    sim.advance(0.5)
    assert sim.motor_speeds[0] < 0.0
    w_avg = _mean_speed(sim.cycles[:, 0], 0.7)
    assert w_avg == pytest.approx(10000.0 * RPM, rel=2e-3)
    assert sim.event_counts.get('motor_stop', 0) == 1


def test_motor_torques_in_voltage_mode(params, motor):
    sim = PlatformSimulator(params)
    V = np.array([1.4, -1.1, 0.9])
    sim.set_voltages(V)
    for _ in range(40):
        sim.advance(0.0031)
        w = sim.motor_speeds
        expected = motor.k_T * (V - motor.k_T * w) / motor.R
        assert np.allclose(sim.motor_torques(), expected, rtol=1e-13, atol=1e-20)
    # stalled motors (omega = 0) draw V/R: torque k_T V / R
    sim2 = PlatformSimulator(params)
    sim2.set_voltages((0.5, 0.0, -0.5))
    sim2.advance(0.01)
    assert np.allclose(sim2.motor_torques(), motor.k_T * np.array([0.5, 0.0, -0.5]) / motor.R,
                       rtol=1e-14)


def test_motor_torques_ideal_mode_close_eq11(params, motor):
    """Ideal speed sources: the torque that makes Eq. 11 give the prescribed alpha."""
    p = params.platform
    sim = PlatformSimulator(params)
    alpha = np.array([2000.0, -1500.0, 0.0])
    sim.set_motor_speeds((500.0, -400.0, 300.0), alpha=alpha)
    sim.advance(0.0123)
    th, w = sim.motor_angles, sim.motor_speeds
    expected = (motor.J * alpha + p.m * p.g * p.r * np.sin(th) + motor.c * np.sign(w)
                + motor.b * w)
    assert np.allclose(sim.motor_torques(), expected, rtol=1e-12, atol=1e-20)
