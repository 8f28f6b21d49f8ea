"""
Exact Coulomb friction of the legs (physics/friction.py) against independent references.

The stick gauge phi(W) = min{s : W = sum_j J_j^T f_j, |f_j| <= s c_j} is a second-order
cone program; the reference solves it with scipy's SLSQP (in the null space of the
equilibrium constraints, from several starts).  Weak duality gives a second, exact
certificate: any feasible f bounds phi from above, and W . u / h(u) with the friction
power h(u) = sum_j c_j |J_j u| bounds it from below for any twist u.
"""

import math

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.optimize import minimize

from vibrobot_ros.params import load_params
from vibrobot_ros.physics import integrator as K
from vibrobot_ros.physics.friction import (GAUGE_WORK, KIND_NONE, KIND_SMOOTH, slip_direction,
                                           stick_gauge)
from vibrobot_ros.physics.model import build_parameter_vector, I_IROT, I_MH, leg_positions

N_SAMPLES = 200


@pytest.fixture(scope='module')
def params():
    return load_params()


@pytest.fixture(scope='module')
def P(params):
    return build_parameter_vector(params)


@pytest.fixture(scope='module')
def legs(params):
    return leg_positions(params.platform)


@pytest.fixture(scope='module')
def L(params):
    return params.platform.leg_radius


def _gauge(P, W, c, warm=None):
    u_out = np.zeros(3)
    f_out = np.zeros(6)
    gw = np.zeros(GAUGE_WORK)
    warm = np.zeros(3) if warm is None else np.asarray(warm, dtype=float)
    phi, kind = stick_gauge(P, np.asarray(W, dtype=float), np.asarray(c, dtype=float),
                            warm, u_out, f_out, gw)
    return float(phi), int(kind), u_out, f_out


def _equilibrium_matrix(legs):
    """Return A (3, 6) with A f = sum_j J_j^T f_j = (sum fx, sum fy, sum x_j fy - y_j fx) [m]."""
    A = np.zeros((3, 6))
    for j, (x, y) in enumerate(legs):
        A[0, 2 * j] = 1.0
        A[1, 2 * j + 1] = 1.0
        A[2, 2 * j] = -y
        A[2, 2 * j + 1] = x
    return A


def _reference_gauge(legs, L, W, c, rng, starts=4):
    """
    SOCP min s s.t. A f = W, |f_j| <= s c_j by SLSQP, independent of friction.py.

    Unknowns q_j = f_j / c_j (each cone becomes |q_j| <= s, whatever the spread of
    the c_j), parametrised in the null space of the equilibrium constraints, so
    every iterate is in equilibrium; the best of several starts is returned.
    """
    A = _equilibrium_matrix(legs / L)            # moments in units of L: conditioning
    Ws = np.array([W[0], W[1], W[2] / L])
    wn = np.linalg.norm(Ws)
    if wn == 0.0:
        return 0.0
    B = A * np.repeat(np.asarray(c, dtype=float), 2)    # A diag(c): f = c q
    q0 = np.linalg.lstsq(B, Ws / wn, rcond=None)[0]
    Z = null_space(B)                            # (6, 3)
    assert Z.shape == (6, 3)

    def unit_forces(x):
        return q0 + Z @ x[:3]

    def cons(x):
        q = unit_forces(x)
        return x[3] ** 2 - (q[0::2] ** 2 + q[1::2] ** 2)

    def cons_jac(x):
        q = unit_forces(x)
        J = np.zeros((3, 4))
        for j in range(3):
            gq = np.zeros(6)
            gq[2 * j] = -2.0 * q[2 * j]
            gq[2 * j + 1] = -2.0 * q[2 * j + 1]
            J[j, :3] = gq @ Z
            J[j, 3] = 2.0 * x[3]
        return J

    e_s = np.array([0.0, 0.0, 0.0, 1.0])
    best = math.inf
    for k in range(starts):
        z0 = np.zeros(3) if k == 0 else rng.normal(size=3) * np.linalg.norm(q0)
        q = q0 + Z @ z0
        s0 = 1.05 * float(np.max(np.hypot(q[0::2], q[1::2])))
        res = minimize(lambda x: x[3], np.r_[z0, s0], jac=lambda x: e_s, method='SLSQP',
                       constraints=[{'type': 'ineq', 'fun': cons, 'jac': cons_jac}],
                       options={'ftol': 1e-16, 'maxiter': 1000})
        q = unit_forces(res.x)
        # the value of the (exactly feasible) point: an upper bound of phi
        best = min(best, float(np.max(np.hypot(q[0::2], q[1::2]))))
    return best * wn


def _friction_power(legs, c, u):
    """h(u) = sum_j c_j |v_j| for the twist u = (vx, vy, wz) [m/s, rad/s]."""
    v = np.column_stack([u[0] - u[2] * legs[:, 1], u[1] + u[2] * legs[:, 0]])
    return float(np.sum(np.asarray(c) * np.hypot(v[:, 0], v[:, 1])))


def _unscale_twist(u_scaled, L):
    return np.array([u_scaled[0], u_scaled[1], u_scaled[2] / L])


def _random_cases(L, n=N_SAMPLES, seed=20060901):
    rng = np.random.default_rng(seed)
    cases = []
    for k in range(n):
        W = rng.normal(size=3) * np.array([0.3, 0.3, 0.3 * L])
        if k % 3 == 0:
            W[rng.integers(3)] = 0.0               # pure force pairs, force + moment
        c = rng.uniform(0.05, 0.4, size=3)
        if k % 2 == 0:
            c = c * 10.0 ** rng.uniform(-3.0, 0.0, size=3)   # very unequal limits
        if k % 7 == 0:
            c[rng.integers(3)] *= 1e-4
        cases.append((W, c))
    return cases


@pytest.fixture(scope='module')
def sample(P, legs, L):
    rng = np.random.default_rng(7)
    out = []
    for W, c in _random_cases(L):
        phi, kind, u, f = _gauge(P, W, c)
        out.append((W, c, phi, kind, u, f, _reference_gauge(legs, L, W, c, rng)))
    return out


def test_gauge_matches_slsqp_reference(sample):
    errs = [abs(phi - ref) / ref for (_W, _c, phi, _k, _u, _f, ref) in sample]
    worst = int(np.argmax(errs))
    W, c, phi, kind, _u, _f, ref = sample[worst]
    assert errs[worst] < 1e-8, (
        f'worst rel. error {errs[worst]:.3g}: W={W.tolist()}, c={c.tolist()}, '
        f'phi={phi!r} (kind {kind}), reference {ref!r}')


def test_forces_satisfy_equilibrium_and_limits(sample, legs, L):
    A = _equilibrium_matrix(legs)
    bad = []
    for n, (W, c, phi, kind, _u, f, _ref) in enumerate(sample):
        scale = max(np.linalg.norm(W[:2]), abs(W[2]) / L)   # |W| in N
        resid = A @ f - W
        rel = max(float(np.max(np.abs(resid[:2]))), abs(resid[2]) / L) / scale
        over = float(np.max(np.hypot(f[0::2], f[1::2]) / (phi * c))) - 1.0
        if rel > 1e-12 or over > 1e-9:
            bad.append((n, kind, rel, over, W.tolist(), c.tolist()))
    assert not bad, (
        f'{len(bad)} of {len(sample)} samples violate equilibrium (rel. 1e-12) or the '
        f'limits (1e-9); (index, kind, rel. residual, excess, W, c): {bad}')


def test_duality_certificate(sample, legs, L):
    """W . u_out / h(u_out) equals phi: the impending twist is the maximiser."""
    for W, c, phi, kind, u, _f, _ref in sample:
        ut = _unscale_twist(u, L)
        lower = float(W @ ut) / _friction_power(legs, c, ut)
        assert lower == pytest.approx(phi, rel=1e-9), (W, c, kind)


def test_pivot_cases_occur_and_rotate_about_their_leg(sample, legs, L):
    seen = set()
    for W, c, phi, kind, u, _f, _ref in sample:
        if kind not in (0, 1, 2):
            continue
        seen.add(kind)
        ut = _unscale_twist(u, L)
        v = np.column_stack([ut[0] - ut[2] * legs[:, 1], ut[1] + ut[2] * legs[:, 0]])
        speed = np.hypot(v[:, 0], v[:, 1])
        assert ut[2] != 0.0
        # leg `kind` is the fixed point of the rotation, the other two legs move
        assert speed[kind] <= 1e-12 * abs(ut[2]) * L, (W, c, kind, speed)
        others = [k for k in range(3) if k != kind]
        assert np.all(speed[others] >= 0.5 * abs(ut[2]) * L)
        # and moving the legs perpendicular to their radius from the pivot leg
        for k in others:
            assert abs(v[k] @ (legs[k] - legs[kind])) <= 1e-12 * speed[k] * L
    assert seen == {0, 1, 2}, f'pivot kinds seen in the sample: {sorted(seen)}'
    kinds = {kind for (_W, _c, _p, kind, _u, _f, _r) in sample}
    assert KIND_SMOOTH in kinds


def test_smooth_cases_move_all_legs(sample, legs, L):
    for W, c, phi, kind, u, f, _ref in sample:
        if kind != KIND_SMOOTH:
            continue
        mag = np.hypot(f[0::2], f[1::2])
        # all three legs at the (scaled) limit: equal utilisation phi
        assert np.allclose(mag, phi * c, rtol=1e-9, atol=0.0), (W, c, mag, phi * c)


@pytest.mark.parametrize('k', [1e-6, 0.37, 2.0, 1e5])
def test_homogeneity(P, L, k):
    for W, c in _random_cases(L, n=40, seed=3):
        phi, _kind, _u, _f = _gauge(P, W, c)
        phik, _kind, _u, _f = _gauge(P, k * W, c)
        assert phik == pytest.approx(k * phi, rel=1e-10)
        # the limit set is symmetric: phi(-W) = phi(W)
        phim, _kind, _u, _f = _gauge(P, -W, c)
        assert phim == pytest.approx(phi, rel=1e-10)
        # scaling all limits by k scales phi by 1/k
        phic, _kind, _u, _f = _gauge(P, W, k * c)
        assert phic == pytest.approx(phi / k, rel=1e-10)


def test_warm_start_does_not_change_result(P, L):
    for W, c in _random_cases(L, n=40, seed=11):
        phi, kind, u, _f = _gauge(P, W, c)
        phi2, kind2, _u, _f = _gauge(P, W, c, warm=u * 1.3 + 0.01)
        assert phi2 == pytest.approx(phi, rel=1e-10)


def test_zero_load(P):
    phi, kind, u, f = _gauge(P, np.zeros(3), np.array([0.2, 0.3, 0.1]))
    assert phi == 0.0
    assert kind == KIND_NONE
    assert np.all(f == 0.0) and np.all(u == 0.0)


@pytest.mark.parametrize('cB', [0.2, 0.05, 0.6, 2.0])
@pytest.mark.parametrize('Fx', [0.3, -0.12, 1e-3])
def test_pure_x_force_symmetric_limits(P, L, Fx, cB):
    c = np.array([0.2, cB, 0.2])      # symmetric about the x axis (legs A, C mirrored)
    phi, kind, u, f = _gauge(P, np.array([Fx, 0.0, 0.0]), c)
    assert phi == pytest.approx(abs(Fx) / c.sum(), rel=1e-12)
    assert kind == KIND_SMOOTH
    # impending motion is a pure translation along sign(Fx) x
    assert abs(u[1]) <= 1e-9 * abs(u[0]) and abs(u[2]) <= 1e-9 * abs(u[0])
    assert math.copysign(1.0, u[0]) == math.copysign(1.0, Fx)


@pytest.mark.parametrize('Mz', [0.01, -0.003, 1e-6])
def test_pure_moment_equal_limits(P, L, Mz):
    c = np.full(3, 0.17)
    phi, kind, u, f = _gauge(P, np.array([0.0, 0.0, Mz]), c)
    assert phi == pytest.approx(abs(Mz) / (c.sum() * L), rel=1e-12)
    assert kind == KIND_SMOOTH
    # rotation about the centre
    assert abs(u[0]) <= 1e-9 * abs(u[2]) and abs(u[1]) <= 1e-9 * abs(u[2])
    assert math.copysign(1.0, u[2]) == math.copysign(1.0, Mz)


def test_gauge_at_default_weight_distribution(params, P, legs, L):
    """Table 2 at rest: c_j = mu (M + 3m) g / 3; a force along x sticks below mu Q."""
    p = params.platform
    c = np.full(3, p.mu * p.weight / 3.0)
    phi, _kind, _u, _f = _gauge(P, np.array([0.99 * p.mu * p.weight, 0.0, 0.0]), c)
    assert phi == pytest.approx(0.99, rel=1e-12)


# --- slip direction ----------------------------------------------------------------------

def _random_spd(rng):
    Q = np.linalg.qr(rng.normal(size=(2, 2)))[0]
    ev = 10.0 ** rng.uniform(-2.0, 2.0, size=2)
    return Q @ np.diag(ev) @ Q.T


def test_slip_direction_solves_coulomb_condition():
    rng = np.random.default_rng(5)
    slipping = 0
    for _ in range(300):
        G = _random_spd(rng)
        b = rng.normal(size=2) * 10.0 ** rng.uniform(-2.0, 2.0)
        cj = 10.0 ** rng.uniform(-3.0, 1.0)
        d0, d1, lam = slip_direction(G[0, 0], G[0, 1], G[1, 1], b[0], b[1], cj)
        d = np.array([d0, d1])
        bn = np.linalg.norm(b)
        if np.linalg.norm(np.linalg.solve(cj * G, b)) > 1.0:
            slipping += 1
            assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
            assert lam > 0.0
            resid = (lam * np.eye(2) + cj * G) @ d - b
            assert np.linalg.norm(resid) <= 1e-10 * bn, (G, b, cj, d, lam, resid)
            # the leg accelerates along d: b - cj G d = lam d with lam > 0
            acc = b - cj * G @ d
            assert acc @ d > 0.0
        else:
            # the leg holds: lam = 0 (bracket collapses to 0)
            assert lam <= 1e-12 * bn, (G, b, cj, lam)
    assert slipping > 50


# --- the start from rest by Gauss's principle (integrator._dynamic_start) ------------------

def _gauss_F(P, legs, W, c, a):
    """F(a) = a.M a / 2 - W.a + sum_j c_j |v_j'| for body accelerations a = (ax, ay, aw)."""
    Mh, Iz = P[I_MH], P[I_IROT]
    return (0.5 * (Mh * (a[0] ** 2 + a[1] ** 2) + Iz * a[2] ** 2) - float(np.dot(W, a)) +
            _friction_power(legs, c, a))


def _pivot_acceleration(P, legs, W, c, j):
    """Return the body acceleration of a start pivoting about leg j (1-D minimum of F)."""
    Mh, Iz = P[I_MH], P[I_IROT]
    xj, yj = legs[j]
    e = np.array([yj, -xj, 1.0])                 # CM acceleration per unit aw about leg j
    mp = float(np.dot(W, e))
    cm = sum(c[k] * math.hypot(*(legs[k] - legs[j])) for k in range(3) if k != j)
    return (mp - math.copysign(cm, mp)) / (Iz + Mh * (xj * xj + yj * yj)) * e


def test_dynamic_start_is_the_coulomb_start(P, legs, L, sample):
    """
    The start from rest minimises F and satisfies Coulomb's law at every leg.

    Rest exactly when the load lies in the friction limit set (phi < 1); a pivot whose
    leg supplies at most its friction limit; otherwise all legs slide, with each leg's
    friction opposite its acceleration and Newton-Euler closing.  A derivative-free
    search from several starts never finds a lower F.
    """
    Mh, Iz = P[I_MH], P[I_IROT]
    rng = np.random.default_rng(11)
    kinds = set()
    # 80 cases and three starts of the search each (the solution, the free-body
    # acceleration, one random): every kind of start occurs, and the whole check stays
    # a few seconds of CPU (each Powell search at these tolerances costs thousands of F)
    for W, c, phi, _kind, _u, _f, _ref in sample[:80]:
        fr, u, gw = np.zeros(6), np.zeros(3), np.zeros(GAUGE_WORK)
        kind = int(K._dynamic_start(P, np.asarray(c, float), np.asarray(W, float), fr, u, gw))
        kinds.add(kind if kind < 0 else 0)
        scale = float(np.linalg.norm(W[:2])) + abs(W[2]) / L
        if kind == -2:
            assert phi < 1.0 + 1e-9, (W, c, phi)
            a = np.zeros(3)
        else:
            assert phi > 1.0 - 1e-9, (W, c, phi)
        if kind >= 0:
            a = _pivot_acceleration(P, legs, W, c, kind)
            assert math.hypot(fr[2 * kind], fr[2 * kind + 1]) <= c[kind] * (1 + 1e-12)
            direction = _unscale_twist(u, L)
            assert abs(np.dot(direction, a)) == pytest.approx(
                np.linalg.norm(direction) * np.linalg.norm(a), rel=1e-12)
        elif kind == -1:
            a = _unscale_twist(u, L)
            v = np.column_stack([a[0] - a[2] * legs[:, 1], a[1] + a[2] * legs[:, 0]])
            sp = np.hypot(v[:, 0], v[:, 1])
            assert np.all(sp > 0.0)
            f = -(np.asarray(c)[:, None] * v / sp[:, None])          # Coulomb, each leg
            moment = np.sum(legs[:, 0] * f[:, 1] - legs[:, 1] * f[:, 0])
            res = np.array([Mh * a[0] - W[0] - f[:, 0].sum(),
                            Mh * a[1] - W[1] - f[:, 1].sum(),
                            Iz * a[2] - W[2] - moment])
            assert np.linalg.norm(res[:2]) + abs(res[2]) / L <= 1e-8 * scale, res
        F0 = _gauss_F(P, legs, W, c, a)
        a_ref = np.array([W[0] / Mh, W[1] / Mh, W[2] / Iz])
        for x0 in (a, a_ref, rng.normal(size=3) * np.abs(a_ref)):
            r = minimize(lambda x: _gauss_F(P, legs, W, c, x), x0, method='Powell',
                         options={'xtol': 1e-12, 'ftol': 1e-15, 'maxfev': 20000})
            assert r.fun >= F0 - 1e-9 * max(abs(F0), 1e-12), (W, c, kind, r.fun, F0)
    assert kinds == {-2, -1, 0}, kinds
