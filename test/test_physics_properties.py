"""
Physical invariants of the simulator over random platforms and inputs (hypothesis).

* a platform whose load never reaches the friction limit never moves, not even by rounding;
* friction never does positive work;
* the kinetic energy equals the work of the eccentric masses plus the work of friction.
"""

import itertools
import math

from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

from vibrobot_ros import analysis as an
from vibrobot_ros.params import load_params
from vibrobot_ros.physics.actuation import motor_loads, planar_wrench
from vibrobot_ros.physics.contact import normal_forces
from vibrobot_ros.physics.friction import GAUGE_WORK, stick_gauge
from vibrobot_ros.physics.model import build_parameter_vector
from vibrobot_ros.physics.motor import voltage_for_speed
from vibrobot_ros.physics.simulation import PlatformSimulator

DEFAULTS = load_params()
SETTINGS = settings(max_examples=20, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

platforms = st.builds(
    lambda mu, M, h_o, a: DEFAULTS.replace(mu=mu, M=M, h_o=h_o, a=a),
    mu=st.floats(0.2, 0.8), M=st.floats(0.06, 0.2), h_o=st.floats(0.002, 0.006),
    a=st.floats(0.05, 0.3))
signs = st.sampled_from([-1.0, 1.0])
angles = st.floats(0.0, 2.0 * math.pi)


def _static_bound(params):
    p = params.platform
    return min(an.omega_sl(p, 'translation'), an.omega_sl(p, 'rotation'))


@st.composite
def static_inputs(draw):
    """
    Speeds below 0.95 min(omega_sl_trans, omega_sl_rot), any senses.

    One or two motors with any senses, phases and (unequal) speeds, or all three with
    the same sense in phase (pure rotation).  Three motors with mixed senses are left
    out: their resultant can exceed the friction limit below that bound (see
    test_three_motors_with_mixed_senses_can_slide_below_the_bound).
    """
    params = draw(platforms)
    bound = 0.95 * _static_bound(params)
    kind = draw(st.sampled_from(['single', 'pair', 'rotation']))
    omega = np.zeros(3)
    phase = np.zeros(3)
    if kind == 'rotation':
        omega[:] = draw(signs) * draw(st.floats(0.2, 1.0)) * bound
    else:
        motors = draw(st.sampled_from([(0,), (1,), (2,)] if kind == 'single'
                                      else [(0, 1), (1, 2), (0, 2)]))
        for i in motors:
            omega[i] = draw(signs) * draw(st.floats(0.2, 1.0)) * bound
            phase[i] = draw(angles)
    return params, omega, phase


@st.composite
def sliding_inputs(draw, lower='omega_sl', margin=1.01):
    """Pure translation (an opposite-sense pair in phase) or pure rotation, sliding speeds."""
    params = draw(platforms)
    p = params.platform
    if draw(st.booleans()):
        kind = 'translation'
        top = 0.97 * an.omega_tip(p)
    else:
        kind = 'rotation'
        top = 0.97 * an.omega_hop(p)
    low = margin * getattr(an, lower)(p, kind)
    if not low < top:
        low = top = 0.0
    w = draw(st.floats(0.0, 1.0)) * (top - low) + low
    omega = np.zeros(3)
    if kind == 'rotation':
        omega[:] = draw(signs) * w
    else:
        i, j = draw(st.sampled_from([(0, 2), (1, 0), (2, 1)]))   # -w, +w: along 0/120/240 deg
        s = draw(signs)
        omega[i], omega[j] = -s * w, s * w
    return params, omega, kind


def _sim(params, omega, phase=(0.0, 0.0, 0.0)):
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    sim.set_motor_speeds(omega)
    return sim


@SETTINGS
@given(static_inputs())
def test_stuck_platform_never_drifts(case):
    params, omega, phase = case
    sim = _sim(params, omega, phase)
    period = 2.0 * math.pi / np.max(np.abs(omega))
    for _ in range(20 * 8):
        sim.advance(period / 8)
        assert sim.state == 'stuck'
        assert np.all(sim.pose == 0.0), (sim.t, sim.pose)
        assert np.all(sim.twist == 0.0)
    assert sim.work_applied == 0.0 and sim.work_friction == 0.0
    assert 'slip' not in sim.event_counts
    assert sim.leg_forces().utilisation < 1.0


@SETTINGS
@given(sliding_inputs())
def test_friction_never_does_positive_work(case):
    params, omega, _kind = case
    if not np.any(omega):
        return
    sim = _sim(params, omega)
    prev = 0.0
    for _ in range(1000):
        sim.advance(2e-5)
        wf = sim.work_friction
        assert wf <= 0.0
        assert wf <= prev + 1e-18, (sim.t, wf, prev)
        prev = wf
    assert not sim.tipped
    assert sim.event_counts.get('slip', 0) > 0


@SETTINGS
@given(sliding_inputs(lower='omega_c'))
def test_energy_bookkeeping_closes(case):
    params, omega, _kind = case
    if not np.any(omega):
        return
    sim = _sim(params, omega)
    worst = 0.0
    for _ in range(1000):
        sim.advance(2e-5)
        ke, wa, wf = sim.kinetic_energy, sim.work_applied, sim.work_friction
        err = abs(ke - (wa + wf))
        assert err <= 1e-8 * abs(wa) + 1e-16, (sim.t, ke, wa, wf, err)
        worst = max(worst, err)
    assert sim.work_applied > 0.0 > sim.work_friction
    assert not sim.tipped


# --- the bound of the static property, checked against the quasi-static gauge -----------------

def _max_gauge(params, omega, phase, samples=720):
    """Largest stick gauge of the motor load over one revolution (phi >= 1: slides)."""
    P = build_parameter_vector(params)
    mu = params.platform.mu
    s, fz, n, N, W = (np.zeros(3) for _ in range(5))
    best = 0.0
    w = float(np.max(np.abs(omega)))
    for t in np.linspace(0.0, 2.0 * math.pi / w, samples, endpoint=False):
        th = np.asarray(phase) + np.asarray(omega) * t
        motor_loads(P, th, np.asarray(omega, dtype=float), np.zeros(3), s, fz, n)
        planar_wrench(P, s, W)
        normal_forces(P, s, fz, n, N)
        phi, _k = stick_gauge(P, W.copy(), mu * np.maximum(N, 0.0), np.zeros(3), np.zeros(3),
                              np.zeros(6), np.zeros(GAUGE_WORK))
        best = max(best, phi)
    return best


@pytest.mark.parametrize('senses', [(-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, 1)])
def test_three_motors_with_mixed_senses_can_slide_below_the_bound(senses):
    """
    Three motors in phase with mixed senses: a resultant of 2 m r w^2 (vs sqrt(3) for a pair).

    Below 0.95 min(omega_sl) the load exceeds the friction limit, and the platform slides:
    the static bound of the analysis holds for pure translation / rotation only.
    """
    params = DEFAULTS
    w = 0.95 * _static_bound(params)
    omega = w * np.array(senses, dtype=float)
    assert _max_gauge(params, omega, np.zeros(3)) > 1.1
    sim = _sim(params, omega)
    sim.advance(0.02)
    assert sim.event_counts.get('slip', 0) > 0
    assert np.any(sim.pose != 0.0)


def test_pairs_and_rotation_stay_below_the_limit_at_the_bound():
    """Worst case over all phases of any two motors (and in-phase rotation) at the bound."""
    params = DEFAULTS
    w = 0.95 * _static_bound(params)
    grid = np.linspace(0.0, 2.0 * math.pi, 25)[:-1]
    worst = 0.0
    for a, b in itertools.product(grid, grid):
        worst = max(worst, _max_gauge(params, np.array([w, 0.0, -w]), np.array([a, 0.0, b]),
                                      samples=48))
    assert worst < 0.95
    assert _max_gauge(params, np.full(3, w), np.zeros(3)) < 0.95


# --- general inputs: unequal speeds, any senses and phases, ideal or voltage input --------

@st.composite
def general_inputs(draw):
    """Any motor pattern below tipping and hopping: the asymmetric motions with pivots."""
    params = draw(platforms)
    p = params.platform
    top = 0.97 * min(an.omega_tip(p), an.omega_hop(p))
    phase = np.array([draw(angles) for _ in range(3)])
    if draw(st.booleans()):
        omega = np.array([draw(signs) * draw(st.floats(0.5, 1.0)) * top for _ in range(3)])
        omega[draw(st.integers(0, 2))] *= draw(st.sampled_from([0.0, 1.0]))   # 2 or 3 motors
        return params, ('omega', omega), phase
    top_v = min(1.4, abs(voltage_for_speed(params.motor, top)))
    volts = np.array([draw(signs) * draw(st.floats(0.6, 1.0)) * top_v for _ in range(3)])
    return params, ('voltage', volts), phase


def _run_general(params, kind, values, phase):
    """Run 30 ms in chunks, checking dissipative friction and energy closure; return the sim."""
    sim = PlatformSimulator(params)
    sim.reset(phases=phase)
    if kind == 'omega':
        sim.set_motor_speeds(values)
    else:
        sim.set_voltages(values)
    prev = 0.0
    worst = 0.0
    for _ in range(60):
        sim.advance(5e-4)              # SimulationError (cascade, stall) fails the test
        wf = sim.work_friction
        assert wf <= prev + 1e-18 and wf <= 0.0, (sim.t, wf, prev)
        prev = wf
        if sim.tipped:
            break
        scale = max(abs(sim.work_applied), abs(wf))
        if scale > 1e-12:
            worst = max(worst, abs(sim.kinetic_energy - (sim.work_applied + wf)) / scale)
    # pivot-rich motion closes less tightly than pure translation/rotation at the
    # default 24 steps per revolution (the error shrinks with the step)
    assert worst < 5e-3, worst
    return sim


@SETTINGS
@given(general_inputs())
def test_general_inputs_run_with_dissipative_friction(case):
    params, (kind, values), phase = case
    _run_general(params, kind, values, phase)


# Inputs Hypothesis found.  All start from rest at a load just above the friction limit
# (phi = 1.0005 sliding, 0.92, and 1.045 pivoting about C), which falls below it again
# within a fraction of a step: the platform creeps at < 1e-6 m/s and stops again.
#  * (5, 1.75, 3): the root finder took the seed velocity (1e-15 m/s, slow but speeding
#    up) for the stop, which _resolve then rejected, again and again: event cascade;
#  * (5, 1.5, 3): energy closure 6.8e-3 (a stop accepted past the root);
#  * (2, 1.75, 3): the pivot's reversal located only from one side, the step accepted
#    past it on the stale friction branch: friction did +2.1e-9 J.
REGRESSION_PLATFORM = dict(mu=0.53125, M=0.125, h_o=0.00390625, a=0.125)


@pytest.mark.parametrize('omega, phase', [
    ((-892.28596716, -1019.75539104, -637.3471194), (5.0, 1.75, 3.0)),
    ((-892.28596716, -1019.75539104, -637.3471194), (5.0, 1.5, 3.0)),
    ((-892.28596716, -1019.75539104, -764.81654328), (2.0, 1.75, 3.0)),
])
def test_creeping_starts_found_by_hypothesis(omega, phase):
    params = DEFAULTS.replace(**REGRESSION_PLATFORM)
    sim = _run_general(params, 'omega', np.array(omega), np.array(phase))
    assert not sim.tipped
    counts = sim.event_counts
    assert counts.get('slip', 0) > 0 and counts.get('stick', 0) > 0, counts
    assert sim.work_friction < 0.0 < sim.work_applied


def test_contradictory_pivot_start_resolved_by_gauss_principle():
    """
    A start from rest where the gauge's pivot about B cannot hold (hypothesis found it).

    Loads 4 % over B's friction limit in the pivot, while the slide from B's slip
    direction stops at once: the events used to repeat every 2.4e-15 s without end.
    The cascade is resolved once by the Gauss-principle start (all legs slide); the
    motion then closes its energy balance like any other.
    """
    params = DEFAULTS.replace(mu=0.3762200494044396, M=0.08916071759240242,
                              h_o=0.005072646384334285, a=0.22442237844597396)
    sim = _run_general(params, 'omega', np.array([431.05735088, -431.05735088, 795.85351023]),
                       np.array([4.08022995, 1.45676304, 3.97031366]))
    counts = sim.event_counts
    assert counts.get('cascade', 0) == 1, counts
    assert counts.get('stick', 0) > 0 and sim.t == pytest.approx(0.03)
    assert sim.work_friction < 0.0 < sim.work_applied


def test_step_into_a_stop_closes_the_energy_balance():
    """
    A step that ends near a leg stop is integrated as the stiff step it becomes.

    Hypothesis found this pivot-rich input: one explicit 0.36 ms step into a stop (its
    legs fast at the start, nearly at rest at the end) left the energy balance open by
    5.2e-3 of the work, and the stop resolved as a leg slip instead of a pivot.
    """
    params = DEFAULTS.replace(mu=0.296875, M=0.0625, h_o=0.00390625, a=0.0625)
    sim = _run_general(params, 'omega', np.array([361.44084512, -722.88169025, -451.8010564]),
                       np.array([0.0, 0.3125, 0.25]))
    closure = abs(sim.kinetic_energy - (sim.work_applied + sim.work_friction))
    assert closure < 5e-4 * sim.work_applied, closure / sim.work_applied
    assert sim.event_counts.get('pivot', 0) >= 1, sim.event_counts


def test_creeping_pivot_stops_at_its_reversal():
    """The pivot about C that starts at t = 0 reverses ~1.07e-4 s later: it sticks there."""
    params = DEFAULTS.replace(**REGRESSION_PLATFORM)
    sim = _sim(params, np.array([-892.28596716, -1019.75539104, -764.81654328]),
               (2.0, 1.75, 3.0))
    sim.advance(2.5e-4)
    events = sim.pop_events()
    assert events[0] == (0.0, 'slip', 2)
    t_stick, kind, _ = events[1]
    assert kind == 'stick' and 1.0e-4 < t_stick < 1.1e-4, events
    assert sim.state == 'stuck'
    assert sim.work_friction < 0.0
    assert abs(sim.kinetic_energy) == 0.0
    # one RK4 step of the pivot up to the stop: energy closes to ~2e-5 there
    assert abs(sim.work_applied + sim.work_friction) <= 1e-4 * abs(sim.work_friction)
