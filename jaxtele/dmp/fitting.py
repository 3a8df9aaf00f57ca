"""Fitting handover DMPs (eq. (7)) to demonstrations.

* :func:`fit_weights_lstsq` — closed form. For fixed gains (K, D, K_v, mu, sigma, tau) eq. (7) is
  linear in the state and in the weights, and so is its RK4 discretisation: the rolled-out
  trajectory of dimension j is exactly affine in that dimension's weights,
  ``x_j = A w_j + b_j`` with ``A`` (T, N) the response to each basis (the same for every
  dimension: they share phase and gate) and ``b_j`` the response with w = 0 (start, moving goal).
  ``method="trajectory"`` (default) solves the ridge-regularised least squares
  ``min sum_demos |A w_j + b_j - x_demo_j|^2 + lam |w_j|^2`` over one or several demonstrations,
  in float64. No derivative of the demonstration is needed and the fit is to the very integrator
  the robot runs. ``method="forcing"`` is the classic regression of the forcing term from the
  demonstration's finite-difference velocity/acceleration, weighted by ``(1 - w_g)`` (the forcing
  term is unobservable once the gate has closed).
* :func:`fit_gradient` — optax (Adam) through the rollout, on weights and any of
  mu, sigma, K, K_v, tau, to demonstrations recorded against moving goals. Positive parameters are
  optimised in log space. Progress via tqdm; the per-step losses are returned.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxtele._validate import check_finite, check_positive
from jaxtele.dmp.basis import normalized_activations
from jaxtele.dmp.handover import (
    DMPParams,
    _rollout_impl,
    _rollout_jit,
    gate,
    goal_velocity,
    validate_params,
)
from jaxtele.errors import RangeError, ShapeError


def _as_demo_list(demos, goal_trajs, goal_vels, d):
    """Normalise (T,d) / (B,T,d) / lists into lists of float64 arrays; default goal = last sample."""
    def to_list(a, name):
        if a is None:
            return None
        if isinstance(a, (list, tuple)):
            out = [np.asarray(x, np.float64) for x in a]
        else:
            a = np.asarray(a, np.float64)
            out = [a] if a.ndim == 2 else list(a)
        for x in out:
            if x.ndim != 2 or x.shape[1] != d:
                raise ShapeError(f"{name}: expected (T, {d}) per demonstration, got {x.shape}")
            check_finite(name, x)
        return out

    dl = to_list(demos, "demos")
    if not dl:
        raise ShapeError("demos: need at least one demonstration")
    gl = to_list(goal_trajs, "goal_trajs")
    if gl is None:
        gl = [np.broadcast_to(x[-1:], x.shape).copy() for x in dl]
    gvl = to_list(goal_vels, "goal_vels")
    if len(gl) != len(dl) or (gvl is not None and len(gvl) != len(dl)):
        raise ShapeError("demos, goal_trajs and goal_vels must hold the same number of demonstrations")
    for i, (x, g) in enumerate(zip(dl, gl, strict=True)):
        if x.shape != g.shape:
            raise ShapeError(f"demo {i}: demo {x.shape} and goal_traj {g.shape} differ in shape")
        if x.shape[0] < 2:
            raise ShapeError(f"demo {i}: needs at least 2 samples")
    return dl, gl, gvl


@jax.jit
def _basis_response(p: DMPParams, zeros_T1, dt):
    """A (T, N): 1-D rollout from 0 towards the goal 0 with weights = each unit vector."""
    n = p.weights.shape[-1]

    def one(w_row):
        pj = p._replace(weights=w_row[None, :])
        return _rollout_impl(pj, zeros_T1[0], zeros_T1, zeros_T1, dt, False, "hermite")[:, 0]

    return jax.vmap(one)(jnp.eye(n, dtype=p.weights.dtype)).T


def fit_weights_lstsq(p: DMPParams, demos, dt: float, goal_trajs=None, goal_vels=None, *,
                      ridge: float = 1e-6, method: str = "trajectory") -> DMPParams:
    """Closed-form weights of eq. (7) from one or several demonstrations (see module docstring).

    Args:
      p: parameters giving the gains and bases (its weights are ignored).
      demos: (T, d), (B, T, d) or a list of (T_i, d): demonstrated positions at k dt; each
        demonstration starts at rest at its first sample.
      dt: sample period (s).
      goal_trajs: goals the demonstrations were recorded against (same shapes), default the
        static goal = last sample of each demonstration.
      goal_vels: their velocities, default :func:`goal_velocity` ("central").
      ridge: Tikhonov weight relative to the mean diagonal of ``A^T A``.
      method: ``"trajectory"`` (exact affine response of the rollout) or ``"forcing"``.

    Returns ``p`` with the fitted weights (d, N).
    """
    validate_params(p)
    check_positive("dt", dt)
    check_positive("ridge", ridge, strict=False)
    d, n = p.n_dims, p.n_bases
    dl, gl, gvl = _as_demo_list(demos, goal_trajs, goal_vels, d)
    if gvl is None:
        gvl = [np.asarray(goal_velocity(jnp.asarray(g), dt), np.float64) for g in gl]
    dtype = p.weights.dtype
    if method == "trajectory":
        AtA = np.zeros((n, n))
        Atr = np.zeros((n, d))
        p0 = p._replace(weights=jnp.zeros_like(p.weights))
        dtj = jnp.asarray(dt, dtype)
        for x, g, gd in zip(dl, gl, gvl, strict=True):
            T = x.shape[0]
            A = np.asarray(_basis_response(p, jnp.zeros((T, 1), dtype), dtj), np.float64)
            b = np.asarray(_rollout_jit(p0, jnp.asarray(x[0], dtype), jnp.asarray(g, dtype),
                                        jnp.asarray(gd, dtype), dtj, False, "hermite"),
                           np.float64)  # (T, d)
            AtA += A.T @ A
            Atr += A.T @ (x - b)
    elif method == "forcing":
        AtA = np.zeros((n, n))
        Atr = np.zeros((n, d))
        tau, K, D, Kv, sg = (float(getattr(p, k)) for k in ("tau", "K", "D", "Kv", "shape_gain"))
        for x, g, gd in zip(dl, gl, gvl, strict=True):
            T = x.shape[0]
            t = np.arange(T) * dt
            xd = np.gradient(x, dt, axis=0, edge_order=2)
            xdd = np.gradient(xd, dt, axis=0, edge_order=2)
            wg = np.asarray(jax.vmap(lambda tt: gate(p, tt))(jnp.asarray(t, dtype)), np.float64)
            s = np.exp(-float(p.alpha) * t / tau)
            Phi = np.asarray(jax.vmap(lambda ss: normalized_activations(p.centers, p.widths, ss))(
                jnp.asarray(s, dtype)), np.float64)  # (T, N)
            # tau^2 xdd = (1-wg) sg (f + x0 - x) + wg (K (g-x) + Kv gd) - D tau xd
            rhs = (tau**2 * xdd + D * tau * xd - wg[:, None] * (K * (g - x) + Kv * gd)
                   - (1 - wg[:, None]) * sg * (x[0] - x))
            A = (1 - wg[:, None]) * sg * Phi
            AtA += A.T @ A
            Atr += A.T @ rhs
    else:
        raise RangeError(f"method: must be 'trajectory' or 'forcing', got {method!r}")
    lam = ridge * max(np.trace(AtA) / n, 1e-300)
    W = np.linalg.solve(AtA + lam * np.eye(n), Atr).T  # (d, N)
    return p._replace(weights=jnp.asarray(W, dtype))


# --------------------------------------------------------------------------- gradient fitting

_POSITIVE = ("sigma", "K", "tau", "Kv")
_FITTABLE = ("weights", "mu", "sigma", "K", "Kv", "tau")


def _to_free(p: DMPParams, names):
    return {k: (jnp.log(jnp.maximum(getattr(p, k), 1e-12)) if k in _POSITIVE else getattr(p, k))
            for k in names}


def _from_free(p: DMPParams, free, tie_damping: bool) -> DMPParams:
    upd = {k: (jnp.exp(v) if k in _POSITIVE else v) for k, v in free.items()}
    q = p._replace(**upd)
    if tie_damping and "K" in free:
        q = q._replace(D=2.0 * jnp.sqrt(q.K))
    return q


def _stack(arrs, name):
    shapes = {a.shape for a in arrs}
    if len(shapes) != 1:
        raise ShapeError(f"{name}: fit_gradient needs demonstrations of equal length, got {shapes}")
    return np.stack(arrs)


def fit_gradient(p: DMPParams, demos, dt: float, goal_trajs=None, goal_vels=None, *,
                 fit: Sequence[str] = ("weights", "mu", "sigma"), steps: int = 300,
                 lr: float | dict = 1e-2, tie_damping: bool = False, progress: bool = True,
                 interp: str = "hermite"):
    """Gradient fit of eq. (7) parameters through the RK4 rollout (optax Adam).

    Loss: mean squared position error over demonstrations, samples and dimensions (m^2)
    ``L = mean |rollout(p, x_demo[0], g_demo, dt) - x_demo|^2``.

    Args:
      p: initial parameters.
      demos: (T, d) or (B, T, d) demonstrated positions (equal lengths).
      dt: sample period (s).
      goal_trajs: (B, T, d) goals the demonstrations were recorded against (moving), default the
        last sample of each demonstration.
      goal_vels: their velocities, default :func:`goal_velocity` ("central").
      fit: names among ``weights, mu, sigma, K, Kv, tau``. sigma, K, K_v and tau are optimised
        as logs (they stay positive).
      steps: Adam steps.
      lr: learning rate, or a dict ``{name: lr}`` (names not given use ``lr.get("default", 1e-2)``).
      tie_damping: keep ``D = 2 sqrt(K)`` while K is fitted.
      progress: show a tqdm bar.

    Returns ``(params, losses)`` with ``losses`` a NumPy array (steps + 1,): the loss before each
    step and after the last.
    """
    validate_params(p)
    check_positive("dt", dt)
    fit = tuple(fit)
    bad = [k for k in fit if k not in _FITTABLE]
    if bad or not fit:
        raise RangeError(f"fit: names must be among {_FITTABLE}, got {fit}")
    d = p.n_dims
    dl, gl, gvl = _as_demo_list(demos, goal_trajs, goal_vels, d)
    dtype = p.weights.dtype
    X = jnp.asarray(_stack(dl, "demos"), dtype)
    G = jnp.asarray(_stack(gl, "goal_trajs"), dtype)
    if gvl is None:
        GV = jax.vmap(lambda g: goal_velocity(g, dt))(G)
    else:
        GV = jnp.asarray(_stack(gvl, "goal_vels"), dtype)
    dtj = jnp.asarray(dt, dtype)

    if isinstance(lr, dict):
        default = lr.get("default", 1e-2)
        opt = optax.multi_transform({k: optax.adam(lr.get(k, default)) for k in fit},
                                    {k: k for k in fit})
    else:
        opt = optax.adam(lr)

    def loss_fn(free):
        q = _from_free(p, free, tie_damping)
        xs = jax.vmap(lambda x, g, gv: _rollout_impl(q, x[0], g, gv, dtj, False, interp))(X, G, GV)
        return jnp.mean((xs - X) ** 2)

    @jax.jit
    def update(free, opt_state):
        loss, grads = jax.value_and_grad(loss_fn)(free)
        upd, opt_state = opt.update(grads, opt_state, free)
        return optax.apply_updates(free, upd), opt_state, loss

    free = _to_free(p, fit)
    opt_state = opt.init(free)
    losses = []
    it = range(int(steps))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(it, desc="fit dmp", leave=False)
        it = bar
    for _ in it:
        free, opt_state, loss = update(free, opt_state)
        losses.append(float(loss))
        if bar is not None:
            bar.set_postfix(loss=f"{losses[-1]:.3e}")
    losses.append(float(jax.jit(loss_fn)(free)))
    return _from_free(p, free, tie_damping), np.asarray(losses)
