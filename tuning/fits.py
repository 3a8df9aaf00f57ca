"""The three fits: DMP (weights, μ, σ, K_v), the μ/σ gate alone, and the agent thresholds.

All three minimise a differentiable loss with :func:`jaxtele.tuning.fit.optimize` (optax Adam,
tqdm bar, loss curve, checkpoints) and are reproducible from their ``seed``.

``fit_dmp`` — seed 2, eq. (7). Trainable: the forcing weights ``w`` (d, N), the gate centre ``μ``
and width ``σ`` (eq. (6), nominal seconds) and the goal-velocity gain ``K_v``; fixed: ``K, D, α,
τ`` and the bases. Loss: mean squared position error between the DMP rolled out against each
demonstration's moving goal and the demonstrated reach (:mod:`jaxtele.tuning.reaches`),
``L = mean_b mean_t ‖x_dmp(t; x0_b, g_b) - x_b(t)‖²``. After each step ``σ ∈ [0.02, 0.5]``,
``μ ∈ [0.05, 1.2]``, ``K_v ∈ [0, 20]``.

``fit_gate`` — ``μ, σ`` only: the gate is placed so that the DMP's goal-driven share of the motion
rises where the demonstrations switch from feedforward to feedback (seed 2 §II-B: the middle of
the reach, [5]); see :func:`fit_gate`.

``fit_agent`` — see :mod:`jaxtele.tuning.agent_fit` (the documented differentiable surrogate).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtele.tuning.fit import FitResult, optimize
from jaxtele.tuning.reaches import Reaches, synthetic_reaches

from jaxtele.errors import RangeError


def _dmp():
    from jaxtele.dmp import handover as h

    return h


class DMPFit(NamedTuple):
    params: object        # DMPParams (best)
    fit: FitResult
    rmse_m: float         # RMSE of the fitted DMP on the training demos
    rmse0_m: float        # RMSE at the initial parameters
    rmse_holdout_m: float
    transition_s: float   # mean transition time of the demos
    mu_s: float           # fitted gate centre (nominal s) * tau


def _rollout_batch(p, r: Reaches):
    import jax
    import jax.numpy as jnp

    h = _dmp()
    g = jnp.asarray(r.goal)
    gv = jax.vmap(lambda gt: h.goal_velocity(gt, r.dt))(g)
    return jax.vmap(lambda x0, gt, gvt: h._rollout_impl(p, x0, gt, gvt, jnp.asarray(r.dt, g.dtype),
                                                        False, "hermite"))(jnp.asarray(r.x0), g, gv)


def rmse(p, r: Reaches) -> float:
    """RMSE (m) of a DMP against a batch of demonstrations."""
    import jax.numpy as jnp

    xs = _rollout_batch(p, r)
    return float(jnp.sqrt(jnp.mean(jnp.sum((xs - jnp.asarray(r.demo)) ** 2, axis=-1))))


def _project(tr):
    import jax.numpy as jnp

    out = dict(tr)
    if "sigma" in out:
        out["sigma"] = jnp.clip(out["sigma"], 0.02, 0.5)
    if "mu" in out:
        out["mu"] = jnp.clip(out["mu"], 0.05, 1.2)
    if "Kv" in out:
        out["Kv"] = jnp.clip(out["Kv"], 0.0, 20.0)
    return out


def initial_dmp(n_bases: int = 20, K: float = 100.0, mu: float = 0.7, sigma: float = 0.2,
                Kv: float = 0.0, tau: float = 1.0, shape_gain: float | None = None):
    """Starting point of the fits: zero weights, ``shape_gain = K`` (classic shape attractor)."""
    h = _dmp()
    return h.handover_dmp(3, n_bases, K=K, mu=mu, sigma=sigma, Kv=Kv, tau=tau,
                          shape_gain=K if shape_gain is None else shape_gain)


def _fit(trainable: tuple, base, reaches: Reaches, holdout: Reaches | None, steps, lr, seed,
         progress, checkpoint_dir, desc, weight_lr_scale=1.0):
    import jax
    import jax.numpy as jnp
    import optax

    demo = jnp.asarray(reaches.demo)
    init = {k: getattr(base, k) for k in trainable}

    def build(tr):
        return base._replace(**tr)

    def loss_fn(tr, key):
        del key
        xs = _rollout_batch(build(tr), reaches)
        return jnp.mean(jnp.sum((xs - demo) ** 2, axis=-1))

    labels = {k: ("w" if k == "weights" else "s") for k in trainable}
    opt = optax.multi_transform({"w": optax.adam(lr * weight_lr_scale), "s": optax.adam(lr)}, labels)
    r0 = float(jnp.sqrt(loss_fn(init, None)))
    res = optimize(loss_fn, init, steps=steps, optimizer=opt, seed=seed, project=_project,
                   progress=progress, desc=desc, checkpoint_dir=checkpoint_dir,
                   checkpoint_every=max(steps // 4, 1) if checkpoint_dir else 0)
    best = build(jax.tree_util.tree_map(jnp.asarray, res.best_params))
    ho = rmse(best, holdout) if holdout is not None else float("nan")
    return best, res, r0, ho


def fit_dmp(n_demos: int = 24, *, steps: int = 300, lr: float = 0.02, seed: int = 0,
            n_bases: int = 20, progress: bool = True, checkpoint_dir=None,
            reaches: Reaches | None = None, base=None) -> DMPFit:
    """Fit DMP weights, μ, σ, K_v to synthetic human reaches against moving goals."""
    if n_demos < 1 or steps < 1:
        raise RangeError("n_demos and steps must be >= 1")
    r = reaches if reaches is not None else synthetic_reaches(n_demos, seed=seed)
    ho = synthetic_reaches(max(8, n_demos // 2), seed=seed + 10_000)
    base = initial_dmp(n_bases) if base is None else base
    best, res, r0, rho = _fit(("weights", "mu", "sigma", "Kv"), base, r, ho, steps, lr, seed,
                              progress, checkpoint_dir, "fit dmp", weight_lr_scale=1.0)
    return DMPFit(best, res, float(np.sqrt(res.best_loss)), r0, rho, float(np.mean(r.transition)),
                  float(best.mu * best.tau))


def goal_influence(p, T: int, dt: float):
    """Response ``I(t)`` of the DMP position to a unit step of the goal applied from ``t = 0``.

    Eq. (7) is linear in ``(x, g)`` for a fixed gate, so a goal displaced by ``δ`` moves the
    trajectory by exactly ``I(t) δ`` whatever the weights: ``I`` is the DMP's feedback
    (goal-driven) share of the motion over time — 0 while the shape attractor dominates, 1 once
    the goal attractor has converged. Computed by one 1-D rollout (zero weights, ``x0 = 0``,
    ``g ≡ 1``). Returns shape (T,).
    """
    import jax.numpy as jnp

    h = _dmp()
    dt_ = jnp.asarray(dt, p.weights.dtype)
    p1 = p._replace(weights=jnp.zeros((1, p.weights.shape[-1]), p.weights.dtype))
    g = jnp.ones((T, 1), p.weights.dtype)
    return h._rollout_impl(p1, jnp.zeros((1,), p.weights.dtype), g, jnp.zeros_like(g), dt_,
                           False, "hermite")[:, 0]


def human_feedback_share(r: Reaches):
    """The demos' feedback blend ``b(t)`` (:mod:`jaxtele.tuning.reaches`), shape (B, T)."""
    from jaxtele.tuning.reaches import min_jerk

    T = r.demo.shape[1]
    t = np.arange(T) * r.dt
    w = 0.15 * r.duration  # the generator's width (default ``width = 0.15``)
    return min_jerk((t[None, :] - (r.transition - w)[:, None]) / (2.0 * w)[:, None]).astype(np.float32)


def crossing_time(y, dt: float, level: float = 0.5) -> float:
    """First time (s, linear interpolation) at which a rising curve ``y`` reaches ``level``."""
    y = np.asarray(y, dtype=np.float64)
    i = int(np.argmax(y >= level))
    if y[i] < level:
        return float("nan")
    if i == 0:
        return 0.0
    return float(dt * (i - 1 + (level - y[i - 1]) / (y[i] - y[i - 1])))


class GateFit(NamedTuple):
    params: object          # DMPParams with the fitted mu, sigma
    fit: FitResult
    mu_s: float             # fitted gate centre, s (mu * tau)
    sigma_s: float
    dmp_transition_s: float  # when the DMP's goal influence I(t) reaches 0.5 (fitted gate)
    dmp_transition0_s: float  # the same at the initial gate
    human_transition_s: float  # mean t_c of the demonstrations (where b(t) = 0.5)
    rms_share_error: float   # RMS of I(t) - b(t) at the fit


def fit_gate(n_demos: int = 24, *, steps: int = 200, lr: float = 0.02, seed: int = 0,
             base=None, transition: float = 0.5, progress: bool = True, checkpoint_dir=None,
             reaches: Reaches | None = None) -> GateFit:
    """Fit the gate (μ, σ of eq. (6)) so the feedforward→feedback transition sits where the
    (synthetic) humans put it — the middle of the reach (seed 2 §II-B).

    Loss: ``mean_b mean_t (I(t) - b_b(t))²`` between the DMP's goal influence
    (:func:`goal_influence`: the share of the motion the goal drives) and the humans' feedback
    blend ``b(t)``. The weights do not enter (eq. (7) is linear in the goal), so the gate fit is
    independent of the shape fit; ``K, D, α, τ`` come from ``base`` (default :func:`initial_dmp`).
    """
    import jax
    import jax.numpy as jnp
    import optax

    r = reaches if reaches is not None else synthetic_reaches(n_demos, seed=seed,
                                                              transition=transition)
    base = initial_dmp() if base is None else base
    b = jnp.asarray(human_feedback_share(r))
    T = b.shape[1]
    init = {"mu": base.mu, "sigma": base.sigma}

    def build(tr):
        return base._replace(**tr)

    def loss_fn(tr, key):
        del key
        I = goal_influence(build(tr), T, r.dt)
        return jnp.mean((I[None, :] - b) ** 2)

    I0 = np.asarray(goal_influence(base, T, r.dt))
    res = optimize(loss_fn, init, steps=steps, optimizer=optax.adam(lr), seed=seed,
                   project=_project, progress=progress, desc="fit gate",
                   checkpoint_dir=checkpoint_dir,
                   checkpoint_every=max(steps // 4, 1) if checkpoint_dir else 0)
    best = build(jax.tree_util.tree_map(jnp.asarray, res.best_params))
    I1 = np.asarray(goal_influence(best, T, r.dt))
    return GateFit(best, res, float(best.mu * best.tau), float(best.sigma * best.tau),
                   crossing_time(I1, r.dt), crossing_time(I0, r.dt), float(np.mean(r.transition)),
                   float(np.sqrt(res.best_loss)))


def dmp_to_config(p) -> dict:
    """The ``handover.dmp`` section of a tuned config (``jaxtele.export`` schema) from DMPParams."""
    return {"n_bases": int(p.weights.shape[-1]), "K": float(p.K), "D": float(p.D),
            "alpha": float(p.alpha), "tau": float(p.tau), "mu": float(p.mu),
            "sigma": float(p.sigma), "Kv": float(p.Kv), "shape_gain": float(p.shape_gain),
            "weights": np.asarray(p.weights, dtype=np.float64).T.round(6).tolist()}


__all__ = ["DMPFit", "GateFit", "crossing_time", "dmp_to_config", "fit_dmp", "fit_gate",
           "goal_influence", "human_feedback_share", "initial_dmp", "rmse"]
