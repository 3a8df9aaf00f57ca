"""Tests of jaxtele.dmp (seed 2, eqs. (1)-(7)).

References are independent of the kernels: SciPy ``solve_ivp`` (DOP853, float64) of eqs. (1) and
(7) written here in NumPy, closed-form step responses of the critically damped goal attractor,
synthetic data with known parameters, finite differences, minimum-jerk closed forms.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import erf

import jaxtele as jt
from jaxtele import dmp
from jaxtele.errors import NonFiniteError, RangeError, ShapeError

SCIPY_TOL_100HZ = 1e-5      # m, RK4 + Hermite goal vs solve_ivp at dt = 10 ms (the bound)
FIT_RMS_TOL = 2e-3          # m, lstsq fit of a 0.5 m minimum-jerk reach
JUMP_OVERSHOOT_TOL = 0.01   # fraction of the jump, for K_v <= tau sqrt(K) (default)


# ------------------------------------------------------------------------------- references


def _np_forcing(W, c, h, s):
    psi = np.exp(-h * (s - c) ** 2)
    return W @ psi / (psi.sum() + 1e-10)


def _scipy_handover(p, x0, g_fn, gd_fn, t_end):
    """Eq. (7) in NumPy, integrated by DOP853 (float64, rtol 1e-12); dense x(t)."""
    W, c, h = (np.asarray(a, np.float64) for a in (p.weights, p.centers, p.widths))
    K, D, al, tau, mu, sig, Kv, sg = (float(getattr(p, k)) for k in
                                      ("K", "D", "alpha", "tau", "mu", "sigma", "Kv", "shape_gain"))
    d = W.shape[0]

    def rhs(t, y):
        x, v = y[:d], y[d:]
        s = np.exp(-al * t / tau)
        wg = 0.5 * (1 + erf((t / tau - mu) / (sig * np.sqrt(2))))
        a = (1 - wg) * sg * (_np_forcing(W, c, h, s) + x0 - x) + wg * (K * (g_fn(t) - x) + Kv * gd_fn(t)) - D * v
        return np.concatenate([v / tau, a / tau])

    sol = solve_ivp(rhs, (0, t_end), np.concatenate([x0, np.zeros(d)]), dense_output=True,
                    method="DOP853", rtol=1e-12, atol=1e-14)
    assert sol.success
    return lambda t: sol.sol(t)[:d].T


def _moving_goal():
    g = lambda t: np.array([0.5 + 0.1 * np.sin(2 * t), 0.2 * np.cos(3 * t), 0.3 + 0.05 * t ** 2])
    gd = lambda t: np.array([0.2 * np.cos(2 * t), -0.6 * np.sin(3 * t), 0.1 * t])
    return g, gd


def _demo(T_s=1.5, dt=0.01, x0=(0.0, 0.0, 0.0), x1=(0.5, 0.0, 0.0), dur=1.0):
    t = np.arange(int(round(T_s / dt)) + 1) * dt
    x = np.asarray(dmp.min_jerk(jnp.asarray(x0), jnp.asarray(x1), dur, jnp.asarray(t)), np.float64)
    return t, x


# ------------------------------------------------------------------------------- API surface


def test_public_names():
    for name in dmp.__all__:
        assert hasattr(dmp, name), name
    for name in ("handover_dmp", "dmp_rollout", "min_jerk"):
        assert name in jt.__all__ and getattr(jt, name) is getattr(dmp, name)
    p = jt.handover_dmp(3, 7)
    assert isinstance(p, dmp.DMPParams) and p.weights.shape == (3, 7)
    assert float(p.D) == pytest.approx(2 * np.sqrt(float(p.K)))
    assert float(p.Kv) == pytest.approx(float(p.tau) * np.sqrt(float(p.K)))
    st = dmp.init_state(p, jnp.ones(3))
    assert st.x.shape == st.v.shape == st.x0.shape == (3,) and st.s.shape == st.t.shape == ()


def test_basis_overlap_rule_and_time_spacing():
    c, h = dmp.basis_centers_widths(8, alpha=4.0, overlap=0.5)
    # centres evenly spaced in time: -log(c)/alpha = linspace(0, 1)
    np.testing.assert_allclose(-np.log(c) / 4.0, np.linspace(0, 1, 8), atol=1e-12)
    # neighbours cross at the overlap height
    mid = 0.5 * (c[:-1] + c[1:])
    np.testing.assert_allclose(np.exp(-h[:-1] * (mid - c[:-1]) ** 2), 0.5, rtol=1e-12)
    # normalisation: a constant weight gives a constant forcing term, at any phase
    for s in (1.0, 0.3, 1e-3, 0.0):
        f = dmp.forcing(jnp.full((2, 8), 0.7), jnp.asarray(c), jnp.asarray(h), s)
        assert np.all(np.isfinite(np.asarray(f)))
    f = dmp.forcing(jnp.full((1, 8), 0.7), jnp.asarray(c), jnp.asarray(h), 0.5)
    assert float(f[0]) == pytest.approx(0.7, rel=1e-6)


# ----------------------------------------------------------------------------- vs SciPy


def test_rollout_matches_scipy_moving_goal_and_order(x64, rng):
    d, N = 3, 15
    p = dmp.handover_dmp(d, N, K=100.0, Kv=5.0, tau=1.3, mu=0.45, sigma=0.12, shape_gain=2.0,
                         weights=rng.normal(0.0, 20.0, (d, N)))
    x0 = np.array([0.1, -0.2, 0.3])
    g, gd = _moving_goal()
    errs = {}
    ref_fn = _scipy_handover(p, x0, g, gd, 2.0)
    for dt in (0.02, 0.01):
        t = np.arange(int(round(2.0 / dt)) + 1) * dt
        ref = ref_fn(t)
        G, GD = np.stack([g(s) for s in t]), np.stack([gd(s) for s in t])
        xs = np.asarray(dmp.rollout(p, x0, G, dt, goal_vel=GD))
        errs[dt] = np.abs(xs - ref).max()
        hold = np.asarray(dmp.rollout(p, x0, G, dt, goal_vel=GD, interp="hold"))
        errs[("hold", dt)] = np.abs(hold - ref).max()
        # goal velocity estimated by the documented central filter instead of given
        est = np.asarray(dmp.rollout(p, x0, G, dt))
        errs[("est", dt)] = np.abs(est - ref).max()
    assert errs[0.01] < SCIPY_TOL_100HZ
    order = np.log2(errs[0.02] / errs[0.01])
    assert 3.5 < order < 4.8, errs          # RK4 + cubic Hermite goal: 4th order
    # the real-time tick (first-order hold of the goal) is first order in dt
    order_hold = np.log2(errs[("hold", 0.02)] / errs[("hold", 0.01)])
    assert 0.8 < order_hold < 1.3, errs
    assert errs[("est", 0.01)] < 1e-4      # central-difference goal velocity


def test_classic_matches_scipy(x64, rng):
    d, N = 2, 10
    p = dmp.classic_dmp(d, N, K=150.0, tau=0.8, weights=rng.normal(0, 0.3, (d, N)))
    x0, g = np.array([0.0, 0.2]), np.array([0.4, -0.1])
    W, c, h = (np.asarray(a) for a in (p.weights, p.centers, p.widths))
    K, D = 150.0, 2 * np.sqrt(150.0)

    def rhs(t, y):
        x, v = y[:d], y[d:]
        s = np.exp(-4.0 * t / 0.8)
        f = _np_forcing(W, c, h, s) * s          # eq. (3) with the s factor
        a = (1 - s) * K * (g - x) + s * K * (f / s + x0 - x) - D * v  # eq. (1a)
        return np.concatenate([v / 0.8, a / 0.8])

    dt, n = 0.005, 301
    t = np.arange(n) * dt
    ref = solve_ivp(rhs, (0, t[-1]), np.concatenate([x0, np.zeros(d)]), t_eval=t,
                    method="DOP853", rtol=1e-12, atol=1e-14).y[:d].T
    xs = np.asarray(dmp.classic_rollout(p, x0, g, dt, n))
    assert np.abs(xs - ref).max() < 1e-6
    assert np.abs(xs[-1] - g).max() < 1e-3


# -------------------------------------------------------------------------- behaviour


def test_converges_to_static_goal(rng):
    p = dmp.handover_dmp(3, 12, weights=rng.normal(0, 10, (3, 12)))
    g = np.array([0.4, -0.3, 0.2])
    xs, sts = dmp.rollout(p, np.zeros(3), np.tile(g, (401, 1)), 0.01, return_state=True)
    assert np.abs(np.asarray(xs[-1]) - g).max() < 1e-4
    assert np.abs(np.asarray(dmp.velocity(p, jax.tree_util.tree_map(lambda a: a[-1], sts)))).max() < 1e-3
    np.testing.assert_allclose(np.asarray(sts.t), np.arange(401) * 0.01, atol=1e-5)
    np.testing.assert_allclose(np.asarray(sts.s), np.exp(-4.0 * np.arange(401) * 0.01), rtol=1e-4)


@pytest.mark.parametrize("kappa", [0.5, 1.0, 2.0])
def test_goal_jump_matches_closed_form(x64, kappa):
    """Gate closed, at rest on the goal, goal jumps by delta: the response is the closed form
    y/delta = 1 + exp(-z) ((kappa - 1) z - 1), z = sqrt(K) (t - t_j) / tau, kappa = K_v/(tau sqrt K);
    no overshoot for kappa <= 1, overshoot (kappa - 1) exp(-kappa/(kappa - 1)) otherwise."""
    K, tau = 100.0, 1.2
    p = dmp.handover_dmp(1, 5, K=K, tau=tau, Kv=kappa * tau * np.sqrt(K), mu=0.3, sigma=0.05)
    dt, delta, tj = 1e-3, 0.1, 1.2
    t = np.arange(int(2.5 / dt) + 1) * dt
    G = np.where(t >= tj, delta, 0.0)[:, None]
    y = np.asarray(dmp.rollout(p, np.zeros(1), G, dt))[:, 0]
    z = np.sqrt(K) * np.clip(t - (tj - dt / 2), 0, None) / tau
    ref = delta * np.where(t >= tj, 1 + np.exp(-z) * ((kappa - 1) * z - 1), 0.0)
    assert np.abs(y - ref).max() < 0.03 * delta
    over = y.max() - delta
    if kappa <= 1:
        assert over < 1e-3 * delta
    else:
        assert over == pytest.approx(delta * (kappa - 1) * np.exp(-kappa / (kappa - 1)), rel=0.05)


@functools.lru_cache(maxsize=None)
def _fitted(n_bases=20):
    t, x = _demo()
    p = dmp.fit_weights_lstsq(dmp.handover_dmp(3, n_bases), x, 0.01)
    return p, t, x


def test_fit_reproduces_demo_and_generalises():
    p, t, x = _fitted()
    xs = np.asarray(dmp.rollout(p, x[0], np.tile(x[-1], (len(t), 1)), 0.01))
    rms = np.sqrt(np.mean(np.sum((xs - x) ** 2, axis=-1)))
    assert rms < FIT_RMS_TOL
    # transition at mid-reach: at t = mu the DMP is about half way, as the demonstration
    k = int(round(float(p.mu) / 0.01))
    assert abs(xs[k, 0] - 0.25) < 0.01
    # classic forcing-term regression as a cross-check of the trajectory least squares
    q = dmp.fit_weights_lstsq(dmp.handover_dmp(3, 20), x, 0.01, method="forcing")
    xq = np.asarray(dmp.rollout(q, x[0], np.tile(x[-1], (len(t), 1)), 0.01))
    assert np.sqrt(np.mean(np.sum((xq - x) ** 2, axis=-1))) < FIT_RMS_TOL
    # new goal, 14 cm away from the demonstrated one
    g2 = x[-1] + np.array([-0.05, 0.1, 0.08])
    x2 = np.asarray(dmp.rollout(p, x[0], np.tile(g2, (len(t), 1)), 0.01))
    assert np.linalg.norm(x2[-1] - g2) < 1e-3
    assert np.all(x2[:, 1] <= g2[1] + 1e-3) and np.all(x2[:, 2] <= g2[2] + 1e-3)
    speed = np.linalg.norm(np.diff(x2, axis=0), axis=-1) / 0.01
    assert speed.max() < 1.5 * 1.875 * 0.5        # smooth: peak below 1.5x the demo's


def test_lstsq_recovers_known_weights(x64, rng):
    """Synthetic data from known weights against a moving goal: the closed form recovers them."""
    p_true = dmp.handover_dmp(2, 8, mu=0.6, weights=rng.normal(0, 5, (2, 8)))
    g, gd = _moving_goal()
    dt = 0.01
    t = np.arange(121) * dt
    demos, goals, gvs = [], [], []
    for off in (0.0, 0.1):
        G = np.stack([g(s)[:2] + off for s in t])
        GD = np.stack([gd(s)[:2] for s in t])
        demos.append(np.asarray(dmp.rollout(p_true, np.array([0.0, off]), G, dt, goal_vel=GD)))
        goals.append(G)
        gvs.append(GD)
    q = dmp.fit_weights_lstsq(p_true._replace(weights=jnp.zeros((2, 8))), demos, dt,
                              goal_trajs=goals, goal_vels=gvs, ridge=0.0)
    np.testing.assert_allclose(np.asarray(q.weights), np.asarray(p_true.weights), rtol=1e-5,
                               atol=1e-6)


def test_mu_shifts_the_transition():
    """Goal offset in a dimension the demo never moves in: the goal's influence starts at the
    gate, i.e. near mu, and moving mu by dm moves the response by dm."""
    dt, delta = 0.005, 0.1
    t = np.arange(int(2.0 / dt) + 1) * dt
    resp = {}
    for mu in (0.3, 0.5, 0.7):
        p = dmp.handover_dmp(1, 10, mu=mu, sigma=0.08)
        y = np.asarray(dmp.rollout(p, np.zeros(1), np.full((len(t), 1), delta), dt))[:, 0]
        t5 = t[np.argmax(y > 0.05 * delta)]     # 5 % of the way
        assert mu - 0.08 < t5 < mu + 0.2, (mu, t5)
        resp[mu] = y
    k = int(round(0.2 / dt))
    np.testing.assert_allclose(resp[0.5][k:], resp[0.3][:-k], atol=1e-4 * delta)
    np.testing.assert_allclose(resp[0.7][k:], resp[0.5][:-k], atol=1e-4 * delta)
    # the classic DMP (phase-weighted) lets the goal in far earlier: the seed's motivation
    pc = dmp.classic_dmp(1, 10)
    yc = np.asarray(dmp.classic_rollout(pc, np.zeros(1), np.full(1, delta), dt, len(t)))[:, 0]
    assert t[np.argmax(yc > 0.05 * delta)] < 0.15


def test_tau_scales_time_exactly(x64, rng):
    W = rng.normal(0, 10, (2, 10))
    g = np.array([0.5, -0.2])
    dt, n = 0.004, 501
    x1 = np.asarray(dmp.rollout(dmp.handover_dmp(2, 10, tau=1.0, weights=W), np.zeros(2),
                                np.tile(g, (n, 1)), dt))
    x2 = np.asarray(dmp.rollout(dmp.handover_dmp(2, 10, tau=2.0, Kv=10.0, weights=W), np.zeros(2),
                                np.tile(g, (2 * n - 1, 1)), dt))
    # x_tau(t) = x_1(t / tau): every other sample of the tau = 2 motion (RK4 error ~1e-8)
    np.testing.assert_allclose(x2[::2], x1, atol=1e-7)
    # and with the step scaled too the discrete motions coincide to rounding
    x3 = np.asarray(dmp.rollout(dmp.handover_dmp(2, 10, tau=2.0, Kv=10.0, weights=W), np.zeros(2),
                                np.tile(g, (n, 1)), 2 * dt))
    np.testing.assert_allclose(x3, x1, atol=1e-12)


def test_jump_mid_motion_bounded_overshoot():
    p, t, x = _fitted()
    for tj in (0.4, 0.6, 0.8):
        G = np.tile(x[-1], (len(t), 1))
        G[t >= tj, 1] += 0.1
        xs = np.asarray(dmp.rollout(p, x[0], G, 0.01))
        assert xs[:, 1].max() - 0.1 < JUMP_OVERSHOOT_TOL * 0.1
        assert np.abs(xs[-1] - G[-1]).max() < 2e-3


# --------------------------------------------------------------------- real-time step


def test_step_loop_equals_hold_rollout_and_no_retrace(rng):
    p = dmp.handover_dmp(3, 10, weights=rng.normal(0, 5, (3, 10)))
    g, gd = _moving_goal()
    dt = 0.01
    t = np.arange(60) * dt
    G = np.stack([g(s) for s in t]).astype(np.float32)
    GD = np.stack([gd(s) for s in t]).astype(np.float32)
    st = dmp.init_state(p, jnp.zeros(3))
    from jaxtele.dmp.handover import TRACE_COUNTS

    dmp.step(p, st, G[0], GD[0], dt)
    n0 = TRACE_COUNTS["step"]
    xs = [np.asarray(st.x)]
    for k in range(len(t) - 1):
        st = dmp.step(p, st, jnp.asarray(G[k]), jnp.asarray(GD[k]), dt)
        xs.append(np.asarray(st.x))
    p2 = p._replace(mu=jnp.asarray(0.4, jnp.float32), K=jnp.asarray(80.0, jnp.float32))
    dmp.step(p2, st, G[0], GD[0], 0.02)
    assert TRACE_COUNTS["step"] == n0           # new values, no retrace
    ref = np.asarray(dmp.rollout(p, np.zeros(3), G, dt, goal_vel=GD, interp="hold"))
    np.testing.assert_allclose(np.stack(xs), ref, atol=1e-5)
    # rollout: a second call with new values does not retrace either
    dmp.rollout(p, np.zeros(3), G, dt)
    n1 = TRACE_COUNTS["rollout"]
    dmp.rollout(p2, np.ones(3), G + 0.1, 0.02)
    assert TRACE_COUNTS["rollout"] == n1


def test_step_packed_is_step(rng):
    from jaxtele.dmp.handover import TRACE_COUNTS

    p = dmp.handover_dmp(3, 10, weights=rng.normal(0, 5, (3, 10)))
    st = dmp.init_state(p, jnp.array([0.1, 0.2, 0.3]))
    fp, fs = dmp.pack_params(p), dmp.pack_state(st)
    q = dmp.unpack_params(fp, 3)
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(q, p, strict=True))
    g, gv = jnp.array([0.5, 0.0, 0.2]), jnp.array([0.1, 0.0, 0.0])
    for _ in range(30):
        st = dmp.step(p, st, g, gv, 0.01)
        fs = dmp.step_packed(fp, fs, g, gv, 0.01)
    np.testing.assert_allclose(np.asarray(dmp.unpack_state(fs).x), np.asarray(st.x), atol=1e-6)
    n = TRACE_COUNTS["step"]
    dmp.step_packed(dmp.pack_params(p._replace(mu=jnp.asarray(0.3, jnp.float32))), fs, g, gv, 0.02)
    assert TRACE_COUNTS["step"] == n
    with pytest.raises(ShapeError):
        dmp.unpack_state(jnp.zeros(7))


def test_batching_over_goals_and_params(rng):
    p = dmp.handover_dmp(2, 8, weights=rng.normal(0, 5, (2, 8)))
    goals = rng.uniform(-0.5, 0.5, (4, 2)).astype(np.float32)
    T = 80
    GT = np.repeat(goals[:, None, :], T, axis=1)
    xs = jax.vmap(dmp.rollout, in_axes=(None, None, 0, None))(p, jnp.zeros(2), GT, 0.01)
    assert xs.shape == (4, T, 2)
    for i in range(4):
        np.testing.assert_allclose(np.asarray(xs[i]), np.asarray(dmp.rollout(p, np.zeros(2), GT[i], 0.01)),
                                   atol=1e-6)
    mus = jnp.array([0.3, 0.5, 0.7])
    pb = p._replace(mu=mus)
    axes = dmp.DMPParams(*([None] * 7), 0, None, None, None)
    xb = jax.vmap(dmp.rollout, in_axes=(axes, None, None, None))(pb, jnp.zeros(2), GT[0], 0.01)
    for i in range(3):
        np.testing.assert_allclose(np.asarray(xb[i]),
                                   np.asarray(dmp.rollout(p._replace(mu=mus[i]), np.zeros(2), GT[0], 0.01)),
                                   atol=1e-6)


# --------------------------------------------------------------------------- gradients


def _small_problem(dtype=jnp.float64):
    rng = np.random.default_rng(3)
    p = dmp.handover_dmp(2, 6, weights=rng.normal(0, 5, (2, 6)), sigma=0.15, mu=0.4, dtype=dtype)
    t = np.arange(41) * 0.025
    g, _ = _moving_goal()
    G = jnp.asarray(np.stack([g(s)[:2] for s in t]), dtype)
    return p, G


def test_check_grads_rollout(x64):
    from jax.test_util import check_grads

    p, G = _small_problem()
    x0 = jnp.array([0.05, -0.1])

    def f(w, mu, sigma, kv, K, tau):
        q = p._replace(weights=w, mu=mu, sigma=sigma, Kv=kv, K=K, tau=tau)
        return dmp.rollout(q, x0, G, 0.025)

    # weights, mu, sigma, K_v (the list) and also K, tau
    check_grads(f, (p.weights, p.mu, p.sigma, p.Kv, p.K, p.tau), order=1, modes=("fwd", "rev"),
                atol=1e-5, rtol=1e-5)


def test_no_nan_small_sigma_and_start_at_goal():
    p, G = _small_problem(jnp.float32)
    names = ("weights", "mu", "sigma", "K", "Kv", "tau", "D")

    def loss(vals, x0, G):
        q = p._replace(**dict(zip(names, vals, strict=True)))
        return jnp.sum(dmp.rollout(q, x0, G, 0.025) ** 2)

    vals = tuple(getattr(p, n) for n in names)
    vg = jax.jit(jax.value_and_grad(loss))
    for sigma in (1e-9, 0.0):
        v = list(vals)
        v[2] = jnp.asarray(sigma, jnp.float32)
        val, gr = vg(tuple(v), jnp.zeros(2), G)   # sigma = 0 is only reachable traced
        assert np.isfinite(float(val)) and all(np.all(np.isfinite(np.asarray(a))) for a in gr)
    # start = goal (static): value and gradient finite, stays put with zero weights
    x0 = jnp.array([0.3, 0.3])
    Gs = jnp.tile(x0, (41, 1))
    v = list(vals)
    v[0] = jnp.zeros((2, 6))
    val, gr = vg(tuple(v), x0, Gs)
    assert float(val) == pytest.approx(41 * 2 * 0.09, rel=1e-5)    # x stays at x0 = g
    assert all(np.all(np.isfinite(np.asarray(a))) for a in gr)


def test_gradient_fit_recovers_mu_sigma():
    """Synthetic demonstrations against moving goals from mu*, sigma*: fitting from a wrong start
    lowers the loss and recovers them."""
    rng = np.random.default_rng(7)
    mu_true, sig_true = 0.42, 0.08
    p_true = dmp.handover_dmp(2, 8, mu=mu_true, sigma=sig_true, weights=rng.normal(0, 10, (2, 8)))
    dt = 0.02
    t = np.arange(61) * dt
    demos, goals = [], []
    for k in range(3):
        G = np.stack([0.4 + 0.1 * k + 0.1 * np.sin(3 * t + k), 0.2 * np.cos(2 * t) - 0.1 * k], -1)
        goals.append(G)
        demos.append(np.asarray(dmp.rollout(p_true, np.zeros(2), G, dt)))
    p_init = p_true._replace(mu=jnp.asarray(0.55, jnp.float32), sigma=jnp.asarray(0.14, jnp.float32))
    q, losses = dmp.fit_gradient(p_init, np.stack(demos), dt, goal_trajs=np.stack(goals),
                                 fit=("mu", "sigma"), steps=150, lr=0.02, progress=False)
    assert losses.shape == (151,)
    assert losses[-1] < 1e-3 * losses[0]
    assert abs(float(q.mu) - mu_true) < 0.01 and abs(float(q.sigma) - sig_true) < 0.01


@pytest.mark.slow
def test_gradient_fit_all_parameters_lowers_loss():
    t, x = _demo(T_s=1.2, dt=0.02)
    p = dmp.fit_weights_lstsq(dmp.handover_dmp(3, 10, K=60.0, mu=0.6, sigma=0.15, Kv=2.0), x, 0.02,
                              ridge=1e-2)
    G = np.tile(x[-1], (len(t), 1))
    q, losses = dmp.fit_gradient(p, x, 0.02, goal_trajs=G,
                                 fit=("weights", "mu", "sigma", "K", "Kv", "tau"), steps=40,
                                 lr={"weights": 0.5, "default": 0.01}, tie_damping=True,
                                 progress=False)
    assert np.all(np.isfinite(losses)) and losses[-1] < 0.5 * losses[0]
    assert float(q.D) == pytest.approx(2 * np.sqrt(float(q.K)), rel=1e-5)


# ------------------------------------------------------------------------- orientation


def test_orientation_strategy(x64):
    so3 = jt.so3
    p = dmp.handover_dmp(3, 10)
    R_start = so3.exp(jnp.array([0.2, -0.1, 0.3]))
    R_del = so3.exp(jnp.array([0.0, 0.9, -0.6]))
    w_f = jnp.array([0.4, -0.2, 0.1])
    R_f0 = so3.exp(jnp.array([0.1, 0.1, 0.0]))
    R_f = jax.jit(lambda t: so3.exp(w_f * t) @ R_f0)
    log, angle = jax.jit(so3.log), jax.jit(so3.angle_between)

    @jax.jit
    def tgt(t):
        return dmp.handover_orientation(R_start, so3.exp(w_f * t) @ R_f0, R_del, t, p,
                                        R_forearm0=R_f0, w_forearm=w_f)

    R0, _ = tgt(0.0)
    np.testing.assert_allclose(np.asarray(R0), np.asarray(R_start), atol=1e-6)
    # early: rigid with the forearm
    R, w = tgt(0.2)
    follow = R_f(0.2) @ R_f0.T @ R_start
    np.testing.assert_allclose(np.asarray(R), np.asarray(follow), atol=1e-6)
    np.testing.assert_allclose(np.asarray(w), np.asarray(w_f), atol=1e-6)
    # final approach: delivery orientation reached
    R, w = tgt(1.1)
    np.testing.assert_allclose(np.asarray(R), np.asarray(R_del), atol=1e-6)
    assert np.abs(np.asarray(w)).max() < 1e-6
    # angular velocity = numerical derivative of R_tgt(t) (central difference via log)
    for tt in (0.35, 0.5, 0.8):
        h = 1e-5
        Rp, _ = tgt(tt + h)
        Rm, _ = tgt(tt - h)
        w_num = np.asarray(log(Rp @ Rm.T)) / (2 * h)
        _, w = tgt(tt)
        np.testing.assert_allclose(np.asarray(w), w_num, atol=1e-5)
    # monotone convergence to the delivery orientation over the approach window
    ang = [float(angle(tgt(s)[0], R_del)) for s in np.linspace(0.4, 1.0, 13)]
    assert np.all(np.diff(ang) <= 1e-9)
    # start = delivery and a still forearm: identity blend, finite velocity and gradient
    I = jnp.eye(3)
    f = jax.jit(jax.value_and_grad(lambda t: jnp.sum(dmp.handover_orientation(I, I, I, t, p)[1])))
    val, gr = f(0.5)
    assert abs(float(val)) < 1e-6 and np.isfinite(float(gr))


# ------------------------------------------------------------------------------- demos


def test_min_jerk_closed_form():
    x0, x1 = jnp.array([0.1, 0.0]), jnp.array([0.6, -0.2])
    T = 0.8
    np.testing.assert_allclose(np.asarray(dmp.min_jerk(x0, x1, T, T / 2)), [0.35, -0.1], atol=1e-6)
    v = np.asarray(dmp.min_jerk(x0, x1, T, T / 2, derivative=1))
    np.testing.assert_allclose(v, 1.875 * np.asarray(x1 - x0) / T, rtol=1e-5)
    t = jnp.linspace(0.0, T, 81)
    x = np.asarray(dmp.min_jerk(x0, x1, T, t), np.float64)
    xd = np.asarray(dmp.min_jerk(x0, x1, T, t, derivative=1))
    np.testing.assert_allclose(np.gradient(x, 0.01, axis=0)[2:-2], xd[2:-2], atol=2e-3)
    for k in (1, 2):
        end = np.asarray(dmp.min_jerk(x0, x1, T, jnp.array([0.0, T, 2 * T]), derivative=k))
        np.testing.assert_allclose(end, 0.0, atol=1e-5)


# ---------------------------------------------------------------------------- bad input


def test_bad_input_typed_errors():
    with pytest.raises(RangeError, match="sigma"):
        dmp.handover_dmp(3, 10, sigma=0.0)
    with pytest.raises(RangeError, match="sigma"):
        dmp.handover_dmp(3, 10, sigma=-0.1)
    with pytest.raises(RangeError, match="tau"):
        dmp.handover_dmp(3, 10, tau=0.0)
    with pytest.raises(RangeError):
        dmp.handover_dmp(3, 0)
    with pytest.raises(ShapeError, match="weights"):
        dmp.handover_dmp(3, 10, weights=np.zeros((2, 10)))
    p = dmp.handover_dmp(3, 10)
    G = np.zeros((20, 3))
    with pytest.raises(ShapeError, match="x0"):
        dmp.rollout(p, np.zeros(2), G, 0.01)
    with pytest.raises(ShapeError, match="goal_traj"):
        dmp.rollout(p, np.zeros(3), np.zeros((20, 2)), 0.01)
    with pytest.raises(ShapeError, match="goal_vel"):
        dmp.rollout(p, np.zeros(3), G, 0.01, goal_vel=np.zeros((19, 3)))
    Gn = G.copy()
    Gn[5, 1] = np.nan
    with pytest.raises(NonFiniteError, match="goal_traj"):
        jt.dmp_rollout(p, np.zeros(3), Gn, 0.01)
    with pytest.raises(RangeError, match="dt"):
        dmp.rollout(p, np.zeros(3), G, 0.0)
    with pytest.raises(RangeError, match="tau"):
        dmp.rollout(p._replace(tau=jnp.asarray(-1.0)), np.zeros(3), G, 0.01)
    with pytest.raises(RangeError, match="sigma"):
        dmp.init_state(p._replace(sigma=jnp.asarray(0.0)), np.zeros(3))
    with pytest.raises(ShapeError):
        dmp.fit_weights_lstsq(p, np.zeros((20, 2)), 0.01)
    with pytest.raises(RangeError, match="fit"):
        dmp.fit_gradient(p, np.zeros((20, 3)), 0.01, fit=("alpha",))
    assert issubclass(RangeError, jt.JaxteleError)


def test_goal_velocity_filters():
    dt, v = 0.01, np.array([0.3, -0.2])
    t = np.arange(50) * dt
    ramp = jnp.asarray(np.outer(t, v) + 0.1 * np.outer(t ** 2, [1.0, 0.0]), jnp.float32)
    # central differences are exact for quadratics (second-order one-sided at the ends)
    exact = np.outer(np.ones_like(t), v) + 0.2 * np.outer(t, [1.0, 0.0])
    np.testing.assert_allclose(np.asarray(dmp.goal_velocity(ramp, dt)), exact, atol=1e-4)
    # causal: backward difference + first-order low-pass, closed form on a pure ramp
    lin = jnp.asarray(np.outer(t, v), jnp.float32)
    tc = 0.03
    a = dt / (tc + dt)
    k = np.arange(50)
    ref = np.outer(np.where(k == 0, 0.0, 1 - (1 - a) ** k), v)
    got = np.asarray(dmp.goal_velocity(lin, dt, method="causal", tc=tc))
    np.testing.assert_allclose(got, ref, atol=1e-4)
    # norm clipping (a perception jump), NaN-safe at zero velocity
    jump = np.zeros((10, 2), np.float32)
    jump[5:, 0] = 0.2
    clipped = np.asarray(dmp.goal_velocity(jnp.asarray(jump), dt, max_speed=1.5))
    assert np.abs(clipped).max() == pytest.approx(1.5) and np.all(np.isfinite(clipped))
    with pytest.raises(RangeError, match="method"):
        dmp.goal_velocity(lin, dt, method="kalman")
