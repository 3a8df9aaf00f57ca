"""IK solvers against outside references: MuJoCo C forward kinematics, NumPy SVD pseudo-inverses,
SciPy rotation vectors, finite differences, the implicit-function derivative J⁻¹, brute-force
angle grids and closed-form convergence rates."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import jaxtele as jt
from jaxtele import ik
from jaxtele.kinematics import world_to_seed

TOL_POS = 1e-3       # m, the success criterion
TOL_ROT = 1e-2       # rad
# position-only: 7 attempts of 14 iterations = 98 iterations in all (within the 100 budget)
POS_ITERS, POS_RESTARTS = 14, 6
# full pose: 10 attempts of 30 iterations ("with restarts")
POSE_ITERS, POSE_RESTARTS = 30, 9
_MJ_TOL = 2e-5       # float32 solve, float64 MuJoCo check of the reported error


# ----------------------------------------------------------------------------- helpers
class _MjFK:
    """Site pose from MuJoCo C (mj_kinematics), float64: the independent oracle."""

    def __init__(self, name, model):
        self.ch = jt.load_chain(name)
        self.m = mujoco.MjModel.from_xml_path(str(jt.model_path(model)))
        self.d = mujoco.MjData(self.m)
        self.sid = self.m.site(self.ch.site_name).id
        self.adr = [self.m.joint(j).qposadr[0] for j in self.ch.joint_names]

    def __call__(self, q):
        self.d.qpos[:] = self.m.qpos0
        self.d.qpos[self.adr] = np.asarray(q, np.float64)
        mujoco.mj_kinematics(self.m, self.d)
        return (self.d.site_xpos[self.sid].copy(),
                self.d.site_xmat[self.sid].reshape(3, 3).copy())

    def jac(self, q):
        """(6, n) site Jacobian from mj_jacSite."""
        self(q)
        mujoco.mj_comPos(self.m, self.d)
        jp, jr = np.zeros((3, self.m.nv)), np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.d, jp, jr, self.sid)
        dof = [self.m.joint(j).dofadr[0] for j in self.ch.joint_names]
        return np.vstack([jp[:, dof], jr[:, dof]])

    def batch(self, qs):
        P, R = zip(*(self(q) for q in np.asarray(qs)), strict=True)
        return np.array(P), np.array(R)


@pytest.fixture(scope="module")
def mj_lwr():
    return _MjFK("lwr4", "lwr4")


@pytest.fixture(scope="module")
def mj_darwin():
    return _MjFK("darwin_right_arm", "darwin")


def _lwr_problems(n, seed):
    """Random reachable LWR4 targets (FK of random in-limit q) and other random starts."""
    ch = jt.load_chain("lwr4")
    rng = np.random.default_rng(seed)
    qt = rng.uniform(ch.lower, ch.upper, size=(n, 7))
    q0 = rng.uniform(ch.lower, ch.upper, size=(n, 7))
    return ch, qt, q0


def _geodesic(Ra, Rb):
    return np.linalg.norm(Rotation.from_matrix(np.einsum("bji,bjk->bik", Ra, Rb)).as_rotvec(),
                          axis=-1)


_SOLVERS: dict = {}
_TRACES: dict = {}


def _solver(full: bool, **kw):
    """One jitted, vmapped dls_solve per static configuration (chain broadcast: in_axes None)."""
    key = (full, tuple(sorted(kw.items())))
    if key not in _SOLVERS:
        _TRACES[key] = 0

        def one(ch, q, p, r=None):
            _TRACES[key] += 1
            return ik.dls_solve(ch, q, p, r, **kw)

        axes = (None, 0, 0, 0) if full else (None, 0, 0)
        _SOLVERS[key] = jax.jit(jax.vmap(one, in_axes=axes))
    return _SOLVERS[key], key


def _solve_batch(ch, q0, P, R=None, **kw):
    f, _ = _solver(R is not None, **kw)
    args = [ch, jnp.asarray(q0, jnp.float32), jnp.asarray(P, jnp.float32)]
    if R is not None:
        args.append(jnp.asarray(R, jnp.float32))
    return f(*args)


def _check_success(mj, ch, res, P, R=None):
    """Verify reported convergence with MuJoCo C; return the success rate."""
    q = np.asarray(res.q, np.float64)
    assert np.all(np.isfinite(q))
    assert np.all(q >= np.asarray(ch.lower) - 1e-6) and np.all(q <= np.asarray(ch.upper) + 1e-6)
    Pm, Rm = mj.batch(q)
    err = np.linalg.norm(Pm - P, axis=1)
    np.testing.assert_allclose(np.asarray(res.err), err, atol=_MJ_TOL)
    ok = err <= TOL_POS + _MJ_TOL
    if R is not None:
        rerr = _geodesic(Rm, R)
        np.testing.assert_allclose(np.asarray(res.rot_err), rerr, atol=2e-4)
        ok &= rerr <= TOL_ROT + 2e-4
    conv = np.asarray(res.converged)
    assert np.all(ok[conv]), "a solve reported converged but MuJoCo disagrees"
    return conv.mean()


# ----------------------------------------------------------------------------- public surface
def test_public_names():
    for name in ik.__all__:
        assert hasattr(ik, name)
    for name in ("dls_ik", "prioritized_ik", "IKResult"):
        assert getattr(jt, name) is getattr(ik, name)
    assert ik.IKResult._fields[:4] == ("q", "err", "converged", "iters")


# ----------------------------------------------------------------------------- DLS on the LWR4
N_UNREACHABLE = 64


def _unreachable_targets(n, seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.array([0, 0, 0.31]) + 1.5 * d        # reach from the shoulder is 0.868 m


def _pos_only_run(mj, n, seed):
    """n reachable targets followed by N_UNREACHABLE unreachable ones, one batched solve."""
    ch, qt, q0 = _lwr_problems(n + N_UNREACHABLE, seed)
    P, _ = mj.batch(qt[:n])
    P = np.concatenate([P, _unreachable_targets(N_UNREACHABLE, seed)])
    res = _solve_batch(ch, q0, P, max_iters=POS_ITERS, restarts=POS_RESTARTS)
    assert int(np.max(res.iters)) <= 100
    return ch, P, res


@pytest.fixture(scope="module")
def pos_run(mj_lwr):
    return _pos_only_run(mj_lwr, 1000, 11)


def _head(res, k):
    return jax.tree_util.tree_map(lambda x: x[:k], res)


def _tail(res, k):
    return jax.tree_util.tree_map(lambda x: x[-k:], res)


def test_dls_position_only_lwr4_1000(mj_lwr, pos_run):
    ch, P, res = pos_run
    rate = _check_success(mj_lwr, ch, _head(res, 1000), P[:1000])
    assert rate >= 0.995, rate
    assert np.median(np.asarray(res.iters)[:1000]) <= 15


@pytest.mark.slow
def test_dls_position_only_lwr4_10000(mj_lwr):
    ch, P, res = _pos_only_run(mj_lwr, 10_000, 12)
    rate = _check_success(mj_lwr, ch, _head(res, 10_000), P[:10_000])
    assert rate >= 0.995, rate


def _full_pose_rate(mj, n, seed):
    ch, qt, q0 = _lwr_problems(n, seed)
    P, R = mj.batch(qt)
    res = _solve_batch(ch, q0, P, R, max_iters=POSE_ITERS, restarts=POSE_RESTARTS)
    return _check_success(mj, ch, res, P, R)


def test_dls_full_pose_lwr4_1000(mj_lwr):
    assert _full_pose_rate(mj_lwr, 1000, 21) >= 0.99


@pytest.mark.slow
def test_dls_full_pose_lwr4_10000(mj_lwr):
    assert _full_pose_rate(mj_lwr, 10_000, 22) >= 0.99


def test_dls_public_api_single_solve(mj_lwr):
    ch = jt.load_chain("lwr4")
    q_t = np.array([0.3, -0.8, 0.5, 1.2, -0.4, 0.7, 0.2])
    p, R = mj_lwr(q_t)
    res = jt.dls_ik(ch, np.zeros(7) + 0.1, p, R)
    assert bool(res.converged)
    Pm, Rm = mj_lwr(np.asarray(res.q))
    assert np.linalg.norm(Pm - p) < TOL_POS
    assert _geodesic(Rm[None], R[None])[0] < TOL_ROT


def test_dls_unreachable_targets(mj_lwr, pos_run):
    ch, P, res = pos_run
    res = _tail(res, N_UNREACHABLE)
    P = P[-N_UNREACHABLE:]
    assert not np.any(np.asarray(res.converged))
    q = np.asarray(res.q, np.float64)
    assert np.all(np.isfinite(q))
    assert np.all(q >= np.asarray(ch.lower) - 1e-6) and np.all(q <= np.asarray(ch.upper) + 1e-6)
    Pm, _ = mj_lwr.batch(q)
    err = np.linalg.norm(Pm - P, axis=1)
    np.testing.assert_allclose(np.asarray(res.err), err, atol=_MJ_TOL)
    # the best iterate points the arm at the target: mostly the reach-limited minimum 1.5 - 0.868
    # (targets below the base are further: the joint limits keep the arm from pointing down)
    assert np.mean(err < 1.5 - 0.868 + 0.01) > 0.75 and np.all(err < 1.5)
    # and the seed-1 contract: fall back to the user's input
    q_user = np.full(7, 0.25)
    out = ik.select_or_fallback(jax.tree_util.tree_map(lambda x: x[0], res), q_user)
    np.testing.assert_array_equal(np.asarray(out), q_user.astype(np.float32))


def test_dls_no_retrace(mj_lwr, pos_run):
    """A second call of the jitted batch solver with new values does not retrace."""
    _, key = _solver(False, max_iters=POS_ITERS, restarts=POS_RESTARTS)
    assert _TRACES[key] == 1
    ch, qt, q0 = _lwr_problems(1000 + N_UNREACHABLE, 99)
    P = np.asarray(jax.vmap(lambda q: jt.fk(ch, q)[0])(qt))
    res = _solve_batch(ch, q0, P, max_iters=POS_ITERS, restarts=POS_RESTARTS)
    assert _TRACES[key] == 1 and res.q.shape == (1000 + N_UNREACHABLE, 7)


def test_dls_scan_gradient_matches_finite_differences(x64):
    """Reverse-mode gradient through the fixed-iteration DLS (full pose) = central differences.

    The target pose is FK of a parameter vector θ (so it stays reachable under perturbation and
    the solution map is smooth); the gradient flows through both target_pos and target_rot.
    """
    ch = jt.load_chain("darwin_right_arm")
    q0 = np.array([0.2, 0.3, 0.6])
    w = np.array([0.7, 1.1, 1.4])

    @jax.jit
    def loss(theta):
        p, R = jt.fk(ch, theta)
        res = ik.dls_solve(ch, q0, p, R, max_iters=12, early_exit=False)
        return jnp.sum(w * jnp.sin(res.q) ** 2)

    th = jnp.asarray([0.5, 0.4, 0.9])
    g = np.asarray(jax.jit(jax.grad(loss))(th))
    assert np.all(np.isfinite(g))
    h = 1e-6
    fd = np.array([(loss(th + h * e) - loss(th - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)
    # at convergence q* = θ, so the gradient is the loss gradient itself (d q*/d θ = I)
    np.testing.assert_allclose(g, w * np.sin(2 * np.asarray(th)), rtol=1e-6)


def test_dls_early_exit_stops_early_and_public_api_does_not_retrace(mj_lwr):
    ch = jt.load_chain("lwr4")
    p, R = mj_lwr(np.full(7, 0.4))
    res = jt.dls_ik(ch, np.full(7, 0.3), p, R, max_iters=100)
    assert bool(res.converged) and int(res.iters) < 15
    f = ik.dls._jitted(100, True, 0)
    n_compiled = f._cache_size()
    p2, R2 = mj_lwr(np.full(7, -0.2))
    res2 = jt.dls_ik(ch, np.full(7, -0.1), p2, R2, max_iters=100)
    assert f._cache_size() == n_compiled                       # new values: no retrace
    assert bool(res2.converged)
    res_scan = jt.dls_ik(ch, np.full(7, 0.3), p, R, max_iters=30, early_exit=False)
    assert int(res_scan.iters) == 30 and bool(res_scan.converged)
    assert float(res_scan.err) <= float(res.err) + 1e-6  # the scan keeps refining
    Pm, _ = mj_lwr(np.asarray(res_scan.q))
    assert np.linalg.norm(Pm - p) < 1e-4


# ----------------------------------------------------------------------------- masks, partial DOF
def test_masked_dls_holds_joints(mj_lwr):
    ch = jt.load_chain("lwr4")
    mask = np.array([True, True, False, True, True, False, True])
    q0 = np.array([0.1, 0.2, 0.7, 0.9, -0.2, -0.6, 0.3])
    q_t = q0.copy()
    q_t[mask] += np.array([0.3, -0.2, 0.4, 0.2, -0.3])
    p, R = mj_lwr(q_t)
    res = jt.dls_ik(ch, q0, p, R, free_mask=mask)    # reachable with the held joints fixed
    assert bool(res.converged)
    q = np.asarray(res.q)
    np.testing.assert_array_equal(q[~mask], q0[~mask].astype(q.dtype))
    Pm, Rm = mj_lwr(q)
    assert np.linalg.norm(Pm - p) < TOL_POS and _geodesic(Rm[None], R[None])[0] < TOL_ROT


def test_darwin_closed_form_matches_mujoco(x64, mj_darwin):
    rng = np.random.default_rng(8)
    ch = mj_darwin.ch
    qt = rng.uniform(ch.lower, ch.upper, size=(200, 3))
    P, _ = mj_darwin.batch(qt)
    X = np.asarray(jax.vmap(lambda p: world_to_seed(p, "right"))(jnp.asarray(P)))
    solve = jax.jit(jax.vmap(lambda t3, x: [ik.darwin_partial_ik(t3, x, elbow_sign=e)
                                            for e in (0, 1, -1)]))
    (q3, ok), (qa, _), (qb, _) = solve(jnp.asarray(qt[:, 1]), jnp.asarray(X))
    assert np.all(np.asarray(ok))
    P_sol, _ = mj_darwin.batch(np.asarray(q3))
    assert np.abs(P_sol - P).max() < 1e-9
    # the requested branch is the one returned; the auto branch is one of the two
    assert np.all(np.asarray(qa)[:, 2] >= np.asarray(qb)[:, 2])
    d = np.minimum(np.abs(np.asarray(q3) - np.asarray(qa)).max(1),
                   np.abs(np.asarray(q3) - np.asarray(qb)).max(1))
    assert d.max() < 1e-12


def test_darwin_closed_form_agrees_with_masked_dls(mj_darwin):
    """1-DOF technique: user holds θ3, closed form and masked DLS give the same (θ1, θ5)."""
    ch = mj_darwin.ch
    rng = np.random.default_rng(9)
    qt = rng.uniform(ch.lower + 0.1, ch.upper - 0.1, size=(300, 3))
    P, _ = mj_darwin.batch(qt)
    X = np.asarray(jax.vmap(lambda p: world_to_seed(p, "right"))(jnp.asarray(P)))
    q_cf, ok = jax.vmap(ik.darwin_partial_ik)(jnp.asarray(qt[:, 1]), jnp.asarray(X))
    assert np.all(np.asarray(ok))
    # DLS starts from the user's θ3 and nearby pitch/elbow; θ3 is held
    q0 = qt + np.array([1, 0, 1]) * rng.uniform(-0.3, 0.3, size=qt.shape)
    mask = np.array([True, False, True])
    res = jax.jit(jax.vmap(lambda q, p: ik.dls_solve(ch, q, p, free_mask=mask, tol=1e-4)))(
        jnp.asarray(q0, jnp.float32), jnp.asarray(P, jnp.float32))
    conv = np.asarray(res.converged)
    assert conv.mean() > 0.95
    q_dls = np.asarray(res.q, np.float64)
    np.testing.assert_array_equal(q_dls[:, 1], qt[:, 1].astype(np.float32))
    # where DLS converged (0.1 mm) the two solutions agree
    d = np.abs(np.asarray(q_cf) - q_dls)[conv]
    assert np.percentile(d, 99) < 5e-3 and d.max() < 2e-2, d.max()
    # a target not reachable with the user's θ3 (z too large): ok is False, q finite
    X_bad = np.array([0.05, 0.05, 0.15])
    q3, ok = ik.darwin_partial_ik(0.2, X_bad)
    assert not bool(ok) and np.all(np.isfinite(np.asarray(q3)))


def test_two_dof_pitch_step_is_the_in_plane_ccd_step(x64, mj_darwin):
    """2-DOF: closed-form θ1 = CCD step on joint 0 = in-plane CCD step with the plank normal (y)."""
    ch = mj_darwin.ch
    rng = np.random.default_rng(10)
    qu = rng.uniform(ch.lower, ch.upper, size=(30, 3))
    T, _ = mj_darwin.batch(rng.uniform(ch.lower, ch.upper, size=(30, 3)))
    X = np.asarray(jax.vmap(lambda p: world_to_seed(p, "right"))(jnp.asarray(T)))
    y = np.array([0.0, 1.0, 0.0])
    three = jax.jit(jax.vmap(lambda q, t, x: (
        ik.darwin_pitch_ik(q[1], q[2], x), ik.ccd_step(ch, q, 0, t),
        ik.ccd_step_in_plane(ch, q, 0, t, y))))
    t1, q_ccd, q_pl = (np.asarray(a) for a in three(qu, T, X))
    ang = lambda a, b: np.abs((a - b + np.pi) % (2 * np.pi) - np.pi)
    assert ang(t1, q_ccd[:, 0]).max() < 1e-8
    assert ang(q_pl[:, 0], q_ccd[:, 0]).max() < 1e-7
    # and it is the best pitch: a brute-force grid over θ1 (MuJoCo FK) does no better in x-y
    grid = np.linspace(-np.pi, np.pi, 721)
    for k in range(0, 30, 3):
        Q = np.repeat(qu[k][None], grid.size, axis=0)
        Q[:, 0] = grid
        Pg, _ = mj_darwin.batch(Q)
        best = np.hypot(Pg[:, 0] - T[k, 0], Pg[:, 2] - T[k, 2]).min()
        Pk, _ = mj_darwin(q_ccd[k])
        assert np.hypot(Pk[0] - T[k, 0], Pk[2] - T[k, 2]) <= best + 1e-9


# ----------------------------------------------------------------------------- CCD
_LWR64 = {}


def _lwr64():
    if "f" not in _LWR64:
        ch = jt.load_chain("lwr4")
        fkb = jax.jit(jax.vmap(lambda q: jt.fk(ch, q)[0]))
        steps = jax.jit(lambda q, t: jnp.stack([ik.ccd_step(ch, q, i, t) for i in range(7)]))
        planes = jax.jit(lambda q, t, n: jnp.stack(
            [ik.ccd_step_in_plane(ch, q, i, t, n) for i in range(7)]))
        _LWR64.update(ch=ch, f=fkb, steps=steps, planes=planes)
    return _LWR64


_floats = st.floats(-1.0, 1.0, allow_nan=False)
_vec = st.lists(_floats, min_size=3, max_size=3)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(u=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7), i=st.integers(0, 6), t=_vec)
def test_ccd_step_is_optimal_on_a_grid(x64, u, i, t):
    L = _lwr64()
    ch = L["ch"]
    lo, hi = np.asarray(ch.lower), np.asarray(ch.upper)
    q = lo + (hi - lo) * np.asarray(u)
    target = np.array([0.0, 0.0, 0.6]) + 0.8 * np.asarray(t)
    q_new = np.asarray(L["steps"](q, target))[i]
    assert lo[i] - 1e-12 <= q_new[i] <= hi[i] + 1e-12
    np.testing.assert_array_equal(np.delete(q_new, i), np.delete(q, i))
    grid = np.linspace(lo[i], hi[i], 4001)
    Q = np.repeat(q[None], grid.size, axis=0)
    Q[:, i] = grid
    d_grid = np.linalg.norm(np.asarray(L["f"](Q)) - target, axis=1)
    d_new = np.linalg.norm(np.asarray(L["f"](q_new[None]))[0] - target)
    assert d_new <= d_grid.min() + 1e-12


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(u=st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7), i=st.integers(0, 6), t=_vec,
       n=_vec.filter(lambda v: np.linalg.norm(v) > 0.1))
def test_ccd_step_in_plane_is_optimal_on_a_grid(x64, u, i, t, n):
    L = _lwr64()
    ch = L["ch"]
    lo, hi = np.asarray(ch.lower), np.asarray(ch.upper)
    q = lo + (hi - lo) * np.asarray(u)
    target = np.array([0.0, 0.0, 0.6]) + 0.8 * np.asarray(t)
    nh = np.asarray(n) / np.linalg.norm(n)
    P = np.eye(3) - np.outer(nh, nh)
    q_new = np.asarray(L["planes"](q, target, np.asarray(n, np.float64)))[i]
    grid = np.linspace(lo[i], hi[i], 4001)
    Q = np.repeat(q[None], grid.size, axis=0)
    Q[:, i] = grid
    d_grid = np.linalg.norm((np.asarray(L["f"](Q)) - target) @ P, axis=1)
    d_new = np.linalg.norm(P @ (np.asarray(L["f"](q_new[None]))[0] - target))
    assert d_new <= d_grid.min() + 1e-9


def test_ccd_step_degenerate_and_gradient_finite(x64):
    ch = jt.load_chain("lwr4")
    q = np.zeros(7)
    p, _ = jt.fk(ch, q)
    # target on joint 1's axis (the z axis): any angle is optimal, q is kept, grads finite
    t = np.array([0.0, 0.0, 0.9])
    step = jax.jit(lambda tt: ik.ccd_step(ch, jnp.asarray(q), 0, tt))
    np.testing.assert_array_equal(np.asarray(step(t)), q)
    grad = jax.jit(jax.grad(lambda tt: jnp.sum(step(tt) ** 2)))
    assert np.all(np.isfinite(np.asarray(grad(jnp.asarray(t)))))
    assert np.all(np.isfinite(np.asarray(grad(p))))


def test_ccd_solve_reaches_targets(mj_lwr):
    ch, qt, q0 = _lwr_problems(100, 31)
    P, _ = mj_lwr.batch(qt)
    f = jax.jit(jax.vmap(lambda q, p: ik.ccd_solve(ch, q, p, sweeps=200)))
    res = f(jnp.asarray(q0, jnp.float32), jnp.asarray(P, jnp.float32))
    conv = np.asarray(res.converged)
    assert conv.mean() > 0.8  # CCD is slower than DLS but gets most targets
    err = np.linalg.norm(mj_lwr.batch(np.asarray(res.q, np.float64))[0] - P, axis=1)
    assert np.all(err[conv] < TOL_POS + _MJ_TOL)


# ----------------------------------------------------------------------------- prioritised IK
def _np_prioritized(Jl, Jr, v, w):
    """Eqs. (11)-(14) literally, with NumPy's SVD pseudo-inverse (float64)."""
    Jlp = np.linalg.pinv(Jl)
    qd_lin = Jlp @ v
    Pl = np.eye(Jl.shape[1]) - Jlp @ Jl
    qd_rot = np.linalg.pinv(Jr @ Pl) @ (w - Jr @ qd_lin)
    return qd_lin + qd_rot, qd_lin, qd_rot


def test_prioritized_ik_matches_numpy_and_respects_priority(x64, mj_lwr):
    ch = jt.load_chain("lwr4")
    rng = np.random.default_rng(12)
    f = jax.jit(jax.vmap(lambda J, v, w: jt.prioritized_ik(J[:3], J[3:], v, w)))
    qs = rng.uniform(ch.lower, ch.upper, size=(200, 7))
    J = np.array([mj_lwr.jac(q) for q in qs])
    v = rng.normal(size=(200, 3)) * 0.2
    w = rng.normal(size=(200, 3)) * 0.5
    qd = np.asarray(f(J, v, w))
    s_min = np.linalg.svd(J[:, :3], compute_uv=False)[:, -1]
    Pl = np.eye(7)[None] - np.linalg.pinv(J[:, :3]) @ J[:, :3]
    s_min2 = np.linalg.svd(J[:, 3:] @ Pl, compute_uv=False)[:, -1]
    far = (s_min > 0.05) & (s_min2 > 0.05)     # both levels away from singularities
    assert far.mean() > 0.8
    for k in np.where(far)[0]:
        ref, ref_lin, ref_rot = _np_prioritized(J[k, :3], J[k, 3:], v[k], w[k])
        np.testing.assert_allclose(qd[k], ref, atol=1e-8)
        np.testing.assert_allclose(J[k, :3] @ qd[k], v[k], atol=1e-8)       # linear task exact
        assert np.abs(J[k, :3] @ ref_rot).max() < 1e-10                     # reference property
        q_rot = qd[k] - np.linalg.pinv(J[k, :3]) @ v[k]
        assert np.abs(J[k, :3] @ q_rot).max() < 1e-8                         # J_lin q̇_rot ≈ 0
        if np.linalg.svd(J[k], compute_uv=False)[-1] > 0.05:
            np.testing.assert_allclose(J[k, 3:] @ qd[k], w[k], atol=1e-8)   # both feasible


def test_prioritized_ik_bounded_near_singularity(x64, mj_lwr):
    ch = jt.load_chain("lwr4")
    lam = ik.linalg.LAMBDA_MAX
    v = np.array([0.0, 0.0, 0.2])     # along the stretched arm: infeasible at q = 0
    w = np.array([0.3, -0.2, 0.1])
    eps = np.array([0.0, 1e-8, 1e-5, 1e-3, 1e-2])
    qs = np.zeros((5, 7))
    qs[:, 1] = qs[:, 3] = eps
    J = np.array([mj_lwr.jac(q) for q in qs])
    f = jax.jit(jax.vmap(lambda J: jt.prioritized_ik(J[:3], J[3:], v, w)))
    qd = np.asarray(f(jnp.asarray(J)))
    assert np.all(np.isfinite(qd))
    norms = np.linalg.norm(qd, axis=1)
    # each damped level contributes at most |task rhs| / (2 λ_max); the rhs of level 2 is
    # ω_des - J_rot q̇_lin with |J_rot| ≤ ~1.2 (unit axes, 7 columns)
    bound_lin = np.linalg.norm(v) / (2 * lam)
    assert np.all(norms <= bound_lin + (np.linalg.norm(w) + 3 * bound_lin) / (2 * lam))
    assert norms.max() < 50.0
    # the plain pseudo-inverse of the nearly singular J_lin blows up where ours does not
    assert np.linalg.norm(np.linalg.pinv(J[2, :3]) @ v) > 100 * norms[2]
    # gradients stay finite next to the exact singularity
    g = jax.jit(jax.grad(lambda q: jnp.sum(ik.handover_joint_velocity(
        ch, q, jnp.zeros(3), v, jnp.eye(3), w, 0.0, 0.0))))(jnp.zeros(7) + 1e-3)
    assert np.all(np.isfinite(np.asarray(g)))


def _np_damped_pinv(A, eps=ik.linalg.SIGMA_EPS, lam_max=ik.linalg.LAMBDA_MAX):
    """SVD form of the σ_min-damped pseudo-inverse: V diag(σ / (σ² + λ²)) Uᵀ."""
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    smin = S[-1] if A.shape[0] <= A.shape[1] else S[-1]
    r = min(smin / eps, 1.0)
    lam2 = lam_max ** 2 * (1 - r * r)
    return Vt.T @ np.diag(S / (S ** 2 + lam2)) @ U.T


def test_task_stack_depth_three_matches_numpy_recursion(x64):
    rng = np.random.default_rng(13)
    n = 7
    t1 = (rng.normal(size=(3, n)), rng.normal(size=3))
    t2 = (rng.normal(size=(2, n)), rng.normal(size=2))
    t3_ok = (rng.normal(size=(2, n)), rng.normal(size=2))   # uses the last 2 DOF exactly
    t3_bad = (rng.normal(size=(3, n)), rng.normal(size=3))  # needs 3 of 2 remaining DOF

    def np_stack(tasks, pinv):
        ref, P = np.zeros(n), np.eye(n)
        for J, x in tasks:
            JPp = pinv(J @ P)
            ref = ref + JPp @ (x - J @ ref)
            P = P - JPp @ J @ P
        return ref

    # feasible stack: Siciliano-Slotine recursion with exact SVD pseudo-inverses, every task met
    stack = jax.jit(ik.task_stack)
    qd = np.asarray(stack([t1, t2, t3_ok]))
    np.testing.assert_allclose(qd, np_stack([t1, t2, t3_ok], np.linalg.pinv), atol=1e-8)
    for J, x in (t1, t2, t3_ok):
        np.testing.assert_allclose(J @ qd, x, atol=1e-8)
    # infeasible last task: it is damped (rank-deficient level), the first two are untouched
    qd = np.asarray(stack([t1, t2, t3_bad]))
    np.testing.assert_allclose(qd, np_stack([t1, t2, t3_bad], _np_damped_pinv), atol=1e-8)
    for J, x in (t1, t2):
        np.testing.assert_allclose(J @ qd, x, atol=1e-9)
    # two tasks reproduce eqs. (11)-(14)
    J = rng.normal(size=(6, n))
    np.testing.assert_allclose(
        np.asarray(ik.task_stack([(J[:3], t1[1]), (J[3:], t3_bad[1])])),
        _np_prioritized(J[:3], J[3:], t1[1], t3_bad[1])[0], atol=1e-9)


def test_drift_corrected_setpoints_kdl_semantics(x64):
    rng = np.random.default_rng(14)
    R_tgt = Rotation.random(random_state=1).as_matrix()
    R_rob = Rotation.random(random_state=2).as_matrix()
    x_dmp, v_dmp, x_rob, w_tgt = rng.normal(size=(4, 3))
    v, w = jax.jit(ik.drift_corrected_setpoints)(x_dmp, v_dmp, x_rob, R_tgt, w_tgt, R_rob, 2.0, 3.0)
    np.testing.assert_allclose(np.asarray(v), v_dmp + 2.0 * (x_dmp - x_rob), atol=1e-12)
    rotvec = Rotation.from_matrix(R_tgt @ R_rob.T).as_rotvec()   # KDL diff: world frame
    np.testing.assert_allclose(np.asarray(w), w_tgt + 3.0 * rotvec, atol=1e-9)
    # rotating R_rob at diff(R_tgt, R_rob) for one second lands on R_tgt
    R1 = Rotation.from_rotvec(rotvec).as_matrix() @ R_rob
    np.testing.assert_allclose(R1, R_tgt, atol=1e-9)


def test_closed_loop_drift_correction_converges_exponentially(x64, mj_lwr):
    """Eqs. (8)-(14) in closed loop with a still target: errors decay as exp(-K t)."""
    ch = jt.load_chain("lwr4")
    q_t = np.array([0.3, 0.7, -0.2, -1.1, 0.4, 0.6, 0.1])
    x_t, R_t = mj_lwr(q_t)
    q = q_t + np.array([0.05, -0.04, 0.03, 0.05, -0.05, 0.04, 0.02])
    K_pos, K_rot, dt, T = 2.0, 2.0, 1e-3, 1.0
    step = jax.jit(lambda q: q + dt * ik.handover_joint_velocity(
        ch, q, x_t, np.zeros(3), R_t, np.zeros(3), K_pos, K_rot))
    x0, R0 = mj_lwr(q)
    e0, r0 = np.linalg.norm(x0 - x_t), _geodesic(R0[None], R_t[None])[0]
    for _ in range(int(T / dt)):
        q = step(q)
    x1, R1 = mj_lwr(np.asarray(q))
    e1, r1 = np.linalg.norm(x1 - x_t), _geodesic(R1[None], R_t[None])[0]
    np.testing.assert_allclose(e1 / e0, np.exp(-K_pos * T), rtol=0.02)
    np.testing.assert_allclose(r1 / r0, np.exp(-K_rot * T), rtol=0.05)


# ----------------------------------------------------------------------------- bad input
def test_bad_input_typed_errors():
    ch = jt.load_chain("lwr4")
    q0, p = np.zeros(7), np.array([0.3, 0.2, 0.8])
    with pytest.raises(jt.NonFiniteError):
        jt.dls_ik(ch, q0, np.array([np.nan, 0.0, 0.5]))
    with pytest.raises(jt.NonFiniteError):
        jt.dls_ik(ch, q0, p, np.full((3, 3), np.inf))
    with pytest.raises(jt.ShapeError):
        jt.dls_ik(ch, np.zeros(6), p)
    with pytest.raises(jt.ShapeError):
        jt.dls_ik(ch, q0, np.zeros(2))
    with pytest.raises(jt.ShapeError):
        jt.dls_ik(ch, q0, p, free_mask=np.ones(3, bool))
    with pytest.raises(jt.RangeError):
        jt.dls_ik(ch, q0, p, free_mask=np.zeros(7, bool))
    with pytest.raises(jt.RangeError):
        jt.dls_ik(ch, q0, p, tol=-1.0)
    with pytest.raises(jt.RangeError):
        ik.ccd_step(ch, q0, 7, p)
    with pytest.raises(jt.ShapeError):
        jt.prioritized_ik(np.zeros((3, 7)), np.zeros((3, 6)), np.zeros(3), np.zeros(3))
    with pytest.raises(jt.ShapeError):
        ik.drift_corrected_setpoints(np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3),
                                     np.zeros(3), np.eye(3), np.ones(2), 1.0)
    with pytest.raises(jt.RangeError):
        ik.darwin_partial_ik(0.1, np.zeros(3), elbow_sign=2)


def test_bad_input_traced_gives_safe_result():
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    q0 = np.array([0.1, 0.2, 3.5, 0.4, 0.0, 0.0, 0.0], np.float32)   # q0[2] beyond its limit
    Q0 = np.stack([q0, q0, q0, q0])
    Q0[3, 0] = np.nan                                                  # NaN start under jit
    P = jnp.asarray([[np.nan, 0.0, 0.5], [0.3, 0.2, 0.8], [0.3, 0.2, 0.8], [0.3, 0.2, 0.8]],
                    jnp.float32)
    masks = jnp.asarray([np.ones(7, bool), np.zeros(7, bool), np.ones(7, bool), np.ones(7, bool)])
    f = jax.jit(jax.vmap(lambda q, p, m: jt.dls_ik(ch, q, p, free_mask=m)))
    res = f(jnp.asarray(Q0), P, masks)
    q = np.asarray(res.q)
    assert np.all(np.isfinite(q))
    clipped = np.clip(q0, np.asarray(ch.lower), np.asarray(ch.upper))
    np.testing.assert_allclose(q[0], clipped)
    np.testing.assert_allclose(q[1], clipped)
    assert list(np.asarray(res.converged)) == [False, False, True, False]
    assert np.isinf(np.asarray(res.err)[[0, 1, 3]]).all()


def test_dls_solve_batch_compaction(mj_darwin):
    """The compacted batch form: reachable targets converge (MuJoCo check), unreachable ones go
    through the restart phase and come back unconverged, finite and inside the limits."""
    ch = mj_darwin.ch
    rng = np.random.default_rng(41)
    qt = rng.uniform(ch.lower, ch.upper, size=(60, 3))
    P, _ = mj_darwin.batch(qt)
    P[-4:] = np.array([0.0, -0.06, 0.0]) + 0.5 * np.eye(3)[[0, 1, 2, 0]]   # beyond the 0.2 m reach
    q0 = rng.uniform(ch.lower, ch.upper, size=(60, 3))
    res = ik.dls_solve_batch(ch.astype(jnp.float32), jnp.asarray(q0, jnp.float32),
                             jnp.asarray(P, jnp.float32), max_iters=20, restarts=3)
    conv = np.asarray(res.converged)
    assert not conv[-4:].any() and conv[:-4].mean() > 0.95
    q = np.asarray(res.q, np.float64)
    assert np.all(np.isfinite(q))
    assert np.all(q >= np.asarray(ch.lower) - 1e-6) and np.all(q <= np.asarray(ch.upper) + 1e-6)
    err = np.linalg.norm(mj_darwin.batch(q)[0] - P, axis=1)
    np.testing.assert_allclose(np.asarray(res.err), err, atol=_MJ_TOL)
    assert np.all(err[conv] <= TOL_POS + _MJ_TOL)
    assert np.all(np.asarray(res.iters)[-4:] == 20 * 4)       # phase 1 + 3 restarts, all used
