"""Damped-least-squares IK (seed 1 §IV-A..C; Wampler 1986, Nakamura & Hanafusa 1986).

One iteration, for the stacked task error ``e`` (3,) or (6,) and the masked Jacobian ``J``::

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e                                   (DLS step)
    λ²  = λ₀² + ½ |e|²                                           (error-based LM damping)
    Δq ← Δq · min(1, Δq_max / max_i |Δq_i|)                       (per-step joint clamp)
    q  ← clip(q + Δq, lower, upper)                               (joint limits)

**Damping choice.** We use the error-based Levenberg-Marquardt rule of Sugihara (2011,
"Solvability-unconcerned inverse kinematics by the Levenberg-Marquardt method"):
``λ² = E + λ₀²`` with ``E = ½ eᵀ e``. Far from the target (large E) the step is short and
gradient-like, so unreachable and singular targets never produce huge joint jumps; near the
target λ → λ₀ and the step becomes Gauss-Newton, which converges quadratically. By the push-through
identity ``Jᵀ(JJᵀ + λ²I)⁻¹ = (JᵀJ + λ²I)⁻¹Jᵀ`` this is exactly Sugihara's ``W_N = E·I + W̄_N``
with unit task weights (``LM_WEIGHT`` = 1 scales E). Constants (defaults, SI units; checked on
1 000-4 000 random LWR4 targets, where the success rate was insensitive to λ₀ in [1e-3, 1e-2],
to the LM weight in [0.03, 1] and to max_step in [0.3, 1]):
``λ₀ = damping = 1e-3`` (m; λ₀² = 1e-6 keeps ``JJᵀ + λ²I`` positive definite at exact
singularities), ``max_step = 0.5`` rad per iteration and joint, ``rot_weight = 0.2`` m/rad (the
rotation error is scaled by it before stacking, so 0.01 rad weighs like 2 mm).

``e`` is ``p_tgt - p`` (position) and, for a full pose, ``rot_weight · so3.diff(R_tgt, R)`` — the
world-frame rotation vector that takes the current orientation onto the target (KDL ``diff``).
Held joints (``free_mask`` False) have their Jacobian columns zeroed, so Δq is zero there and the
same formula solves the partial-DOF problems of seed 1 (1-DOF: user holds θ3; 2-DOF: θ3, θ5).

**Two execution forms, one body.** ``early_exit=True`` runs the body in a ``lax.while_loop`` that
stops as soon as the tolerances hold (run time; under ``vmap`` the batch runs until every member
has stopped, finished members are frozen). ``early_exit=False`` runs the same body for the whole
budget in a ``lax.scan`` (reverse-mode differentiable, for fitting); it keeps iterating past the
tolerance so the solution is tight and its derivative close to the implicit one. (For a
target the chain cannot reach exactly, e.g. a full pose for a 3-joint arm perturbed off its
reachable set, the iterates stall at a non-zero residual and the unrolled map is not smooth
there: differentiate through reachable targets, as the tests do.)

**Joint limits.** After each step q is clipped into the limits; a joint resting on a limit whose
gradient ``Jᵀe`` points outward is locked (its column zeroed) for that step, so the other joints
take up the motion instead of stalling against the clip.

**Restarts.** With ``restarts = r`` the budget is ``(r + 1) · max_iters`` iterations; whenever an
attempt has used ``max_iters`` iterations without converging the solver restarts from the next
seed configuration (uniform in the limits, held joints kept). The best iterate over all attempts
is returned, scored by ``max(err / tol, rot_err / rot_tol)`` (``< 1`` ⇔ converged).

**Contract (seed 1 §IV-A).** When no iterate meets the tolerances within the budget the result has
``converged = False`` and the caller uses the user's input instead (:func:`select_or_fallback`).
``q`` is always finite and inside the limits.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_finite, check_positive, check_shape, is_tracer
from jaxtele.errors import RangeError
from jaxtele.ik._fk import fk_jac
from jaxtele.ik.linalg import spd_solve
from jaxtele.kinematics import so3
from jaxtele.kinematics.chain import Chain

DAMPING = 1e-3
MAX_STEP = 0.5
ROT_WEIGHT = 0.2
LM_WEIGHT = 1.0


class IKResult(NamedTuple):
    """Result of an IK solve (one problem; a leading batch axis under ``vmap``).

    Attributes:
      q: (n,) joint positions, finite and inside the limits (the best iterate).
      err: () position error norm |p_tgt - fk(q)| in m (inf for an invalid problem).
      converged: () bool, err ≤ tol and (full pose) rot_err ≤ rot_tol.
      iters: () int32, iterations (FK + Jacobian evaluations) the solver ran.
      rot_err: () rotation error angle in rad (0 for position-only solves).
    """

    q: jax.Array
    err: jax.Array
    converged: jax.Array
    iters: jax.Array
    rot_err: jax.Array


class _State(NamedTuple):
    q: jax.Array           # (n,) current iterate
    it: jax.Array          # () int32, iterations in the current attempt
    attempt: jax.Array     # () int32, index of the current seed
    total: jax.Array       # () int32, iterations so far
    best_q: jax.Array      # (n,)
    best_score: jax.Array  # () max(err/tol, rot_err/rot_tol)
    best_err: jax.Array    # ()
    best_rot: jax.Array    # ()
    done: jax.Array        # () bool


def _residual(chain, q, target_pos, target_rot, mask, rot_weight):
    """Task error e (m,), masked Jacobian J (m, n), position and rotation error norms."""
    p, R, Jl, Ja = fk_jac(chain, q)
    e_p = target_pos - p
    err = jnp.sqrt(jnp.dot(e_p, e_p))
    maskf = mask.astype(q.dtype)[None, :]
    if target_rot is None:
        return e_p, Jl * maskf, err, jnp.zeros((), q.dtype)
    w = so3.diff(target_rot, R)
    rot = jnp.sqrt(jnp.maximum(jnp.dot(w, w), 1e-30))
    e = jnp.concatenate([e_p, rot_weight * w])
    J = jnp.concatenate([Jl, rot_weight * Ja], axis=0) * maskf
    return e, J, err, rot


def dls_step(chain: Chain, q, e, J, damping=DAMPING, max_step=MAX_STEP, lm_weight=None):
    """One damped-least-squares update from the task error ``e`` (m,) and Jacobian ``J`` (m, n).

    ``q + clamp(Jᵀ (J Jᵀ + (λ₀² + ½|e|²) I)⁻¹ e)`` clipped into the joint limits.
    """
    m = e.shape[0]
    # joints resting on a limit whose gradient pushes outward are locked for this step
    g = J.T @ e
    out = ((q <= chain.lower) & (g < 0)) | ((q >= chain.upper) & (g > 0))
    J = J * (~out).astype(J.dtype)[None, :]
    w = LM_WEIGHT if lm_weight is None else lm_weight
    lam2 = jnp.asarray(damping, q.dtype) ** 2 + w * 0.5 * jnp.dot(e, e)
    n = J.shape[1]
    if m <= n:   # Jᵀ (J Jᵀ + λ² I_m)⁻¹ e
        dq = J.T @ spd_solve(J @ J.T + lam2 * jnp.eye(m, dtype=q.dtype), e)
    else:        # the same step as (Jᵀ J + λ² I_n)⁻¹ Jᵀ e (smaller system)
        dq = spd_solve(J.T @ J + lam2 * jnp.eye(n, dtype=q.dtype), J.T @ e)
    big = jnp.max(jnp.abs(dq))
    scale = jnp.minimum(1.0, max_step / jnp.where(big > 0, big, 1.0))
    return jnp.clip(q + scale * dq, chain.lower, chain.upper)


def _restart_seeds(chain: Chain, q0, mask, restarts: int, key):
    lo = jnp.where(jnp.isfinite(chain.lower), chain.lower, -jnp.pi).astype(q0.dtype)
    hi = jnp.where(jnp.isfinite(chain.upper), chain.upper, jnp.pi).astype(q0.dtype)
    u = jax.random.uniform(key, (restarts, chain.n), dtype=q0.dtype)
    rnd = lo[None, :] + (hi - lo)[None, :] * u
    rnd = jnp.where(mask[None, :], rnd, q0[None, :])
    return jnp.concatenate([q0[None, :], rnd], axis=0)  # (restarts + 1, n)


def dls_solve(chain: Chain, q0, target_pos, target_rot=None, free_mask=None, *,
              max_iters: int = 100, tol=1e-3, rot_tol=1e-2, early_exit: bool = True,
              restarts: int = 0, key=None, seeds=None, damping=DAMPING, max_step=MAX_STEP,
              rot_weight=ROT_WEIGHT) -> IKResult:
    """The DLS kernel behind :func:`dls_ik`, without Python-side checks (call it under jit).

    Same arguments as :func:`dls_ik`. ``seeds`` (restarts + 1, n) overrides the restart seeds
    (row 0 is normally q0). Non-finite targets or q0, or a mask without a free joint, give the
    documented safe result ``(clip(q0), err=inf, converged=False)`` instead of NaN.
    """
    n = chain.n
    dtype = jnp.result_type(q0, chain.pre_pos, float)
    q0 = jnp.asarray(q0, dtype)
    target_pos = jnp.asarray(target_pos, dtype)
    mask = jnp.ones((n,), bool) if free_mask is None else jnp.asarray(free_mask, bool)
    full = target_rot is not None

    valid = jnp.all(jnp.isfinite(target_pos)) & jnp.all(jnp.isfinite(q0)) & jnp.any(mask)
    q0_ok = jnp.where(jnp.isfinite(q0), q0, jnp.asarray(chain.qpos0, dtype))
    q0c = jnp.clip(q0_ok, chain.lower, chain.upper)
    tp = jnp.where(jnp.isfinite(target_pos), target_pos, 0.0)
    tR = None
    if full:
        target_rot = jnp.asarray(target_rot, dtype)
        rot_ok = jnp.all(jnp.isfinite(target_rot))
        valid = valid & rot_ok
        tR = jnp.where(rot_ok, target_rot, jnp.eye(3, dtype=dtype))
    tol = jnp.asarray(tol, dtype)
    rot_tol = jnp.asarray(rot_tol, dtype)

    if seeds is None:
        if restarts > 0:
            key = jax.random.PRNGKey(0) if key is None else key
            seeds = _restart_seeds(chain, q0c, mask, restarts, key)
        else:
            seeds = q0c[None, :]
    else:
        seeds = jnp.clip(jnp.asarray(seeds, dtype), jnp.asarray(chain.lower, dtype)[None, :],
                         jnp.asarray(chain.upper, dtype)[None, :])
        seeds = jnp.where(mask[None, :], seeds, q0c[None, :])
    n_seeds = seeds.shape[0]
    budget = max_iters * n_seeds

    inf = jnp.asarray(jnp.inf, dtype)
    zero_i = jnp.zeros((), jnp.int32)
    init = _State(q=seeds[0], it=zero_i, attempt=zero_i, total=zero_i, best_q=q0c,
                  best_score=inf, best_err=inf, best_rot=inf, done=~valid)

    def body(s: _State) -> _State:
        e, J, err, rot = _residual(chain, s.q, tp, tR, mask, rot_weight)
        score = err / tol
        if full:
            score = jnp.maximum(score, rot / rot_tol)
        better = score < s.best_score
        best_q = jnp.where(better, s.q, s.best_q)
        best_score = jnp.where(better, score, s.best_score)
        best_err = jnp.where(better, err, s.best_err)
        best_rot = jnp.where(better, rot, s.best_rot)
        conv = best_score <= 1.0
        q_next = dls_step(chain, s.q, e, J, damping, max_step)
        it = s.it + 1
        restart = (it >= max_iters) & (s.attempt + 1 < n_seeds) & ~conv
        attempt = jnp.where(restart, s.attempt + 1, s.attempt)
        q_next = jnp.where(restart, seeds[jnp.minimum(s.attempt + 1, n_seeds - 1)], q_next)
        it = jnp.where(restart, 0, it)
        new = _State(q=q_next, it=it, attempt=attempt, total=s.total + 1, best_q=best_q,
                     best_score=best_score, best_err=best_err, best_rot=best_rot,
                     done=s.done | conv)
        # a finished (or invalid) problem is frozen: matters under vmap and in the scan form
        # only for invalid problems (the scan keeps refining converged ones)
        keep = s.done & ~valid if not early_exit else s.done
        return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), s, new)

    if early_exit:
        final = jax.lax.while_loop(lambda s: ~s.done & (s.total < budget), body, init)
    else:
        final, _ = jax.lax.scan(lambda s, _: (body(s), None), init, None, length=budget)

    conv = valid & (final.best_score <= 1.0)
    q = jnp.where(valid, final.best_q, q0c)
    err = jnp.where(valid, final.best_err, inf)
    rot = jnp.where(valid, final.best_rot, inf) if full else jnp.zeros((), dtype)
    return IKResult(q=q, err=err, converged=conv, iters=final.total, rot_err=rot)


def dls_ik(chain: Chain, q0, target_pos, target_rot=None, free_mask=None, max_iters: int = 100,
           tol=1e-3, rot_tol=1e-2, early_exit: bool = True, *, restarts: int = 0, key=None,
           damping=DAMPING, max_step=MAX_STEP, rot_weight=ROT_WEIGHT) -> IKResult:
    """Damped-least-squares IK to a position or a full pose (seed 1 §IV-A..C).

    See the module docstring for the update rule, the damping rule and its constants.

    Args:
      chain: a :class:`~jaxtele.kinematics.Chain`.
      q0: (n,) start configuration (clipped into the limits; held joints keep these values).
      target_pos: (3,) target site position, world frame, m.
      target_rot: optional (3, 3) target site rotation; None = position-only.
      free_mask: optional (n,) bool, True = solved by IK, False = held at q0 (seed 1's partial-DOF
        techniques). Default: all free.
      max_iters: static iteration budget per attempt.
      tol: position tolerance, m. rot_tol: rotation tolerance, rad (full pose only).
      early_exit: static; True = ``while_loop`` (stops at the tolerance), False = fixed ``scan``
        of ``max_iters · (restarts + 1)`` iterations (reverse-mode differentiable).
      restarts: static number of random restarts after a failed attempt.
      key: PRNG key for the restart seeds (default ``PRNGKey(0)``).
      damping: λ₀ (m). max_step: per-iteration joint clamp (rad). rot_weight: m per rad.

    Returns:
      :class:`IKResult` ``(q, err, converged, iters, rot_err)``.

    Raises:
      ShapeError, NonFiniteError: wrong shapes or NaN/inf in concrete inputs.
      RangeError: a concrete ``free_mask`` with no free joint, or non-positive tolerances.
      (Traced inputs are not value-checked; bad ones give ``q = clip(q0)``, ``converged=False``.)

    >>> import jaxtele as jt, numpy as np
    >>> chain = jt.load_chain("lwr4")
    >>> p, _ = jt.fk(chain, np.full(7, 0.4))
    >>> res = jt.dls_ik(chain, np.zeros(7), p)
    >>> bool(res.converged), float(res.err) < 1e-3
    (True, True)
    """
    if not isinstance(chain, Chain):
        raise TypeError(f"expected a jaxtele Chain, got {type(chain).__name__}")
    n = chain.n
    check_shape("q0", q0, (n,))
    check_shape("target_pos", target_pos, (3,))
    check_finite("q0", q0)
    check_finite("target_pos", target_pos)
    if target_rot is not None:
        check_shape("target_rot", target_rot, (3, 3))
        check_finite("target_rot", target_rot)
    if free_mask is not None:
        check_shape("free_mask", free_mask, (n,))
        if not is_tracer(free_mask) and not np.any(np.asarray(free_mask, bool)):
            raise RangeError("free_mask: at least one joint must be free (True)")
    check_positive("tol", tol)
    check_positive("rot_tol", rot_tol)
    check_positive("max_step", max_step)
    check_positive("damping", damping, strict=False)
    if int(max_iters) < 1:
        raise RangeError(f"max_iters must be >= 1, got {max_iters}")
    if int(restarts) < 0:
        raise RangeError(f"restarts must be >= 0, got {restarts}")
    if free_mask is None:  # one compiled kernel for masked and unmasked calls
        free_mask = np.ones((n,), bool)
    if key is None:
        key = jax.random.PRNGKey(0)
    return _dls_jit(chain, q0, target_pos, target_rot, free_mask, int(max_iters), tol, rot_tol,
                    bool(early_exit), int(restarts), key, damping, max_step, rot_weight)


def _dls_jit(chain, q0, target_pos, target_rot, free_mask, max_iters, tol, rot_tol, early_exit,
             restarts, key, damping, max_step, rot_weight):
    if any(is_tracer(x) for x in (q0, target_pos, target_rot, free_mask)):
        # already inside a transformation: trace the kernel inline
        return dls_solve(chain, q0, target_pos, target_rot, free_mask, max_iters=max_iters,
                         tol=tol, rot_tol=rot_tol, early_exit=early_exit, restarts=restarts,
                         key=key, damping=damping, max_step=max_step, rot_weight=rot_weight)
    return _jitted(max_iters, early_exit, restarts)(
        chain, q0, target_pos, target_rot, free_mask, tol, rot_tol, key, damping, max_step,
        rot_weight)


_JIT_CACHE: dict = {}


def _jitted(max_iters, early_exit, restarts):
    k = (max_iters, early_exit, restarts)
    f = _JIT_CACHE.get(k)
    if f is None:
        def f(chain, q0, target_pos, target_rot, free_mask, tol, rot_tol, key, damping,
              max_step, rot_weight):
            return dls_solve(chain, q0, target_pos, target_rot, free_mask, max_iters=max_iters,
                             tol=tol, rot_tol=rot_tol, early_exit=early_exit,
                             restarts=restarts, key=key, damping=damping, max_step=max_step,
                             rot_weight=rot_weight)
        f = jax.jit(f)
        _JIT_CACHE[k] = f
    return f


def select_or_fallback(result: IKResult, q_user):
    """Seed 1's contract: the IK solution when it converged, else the user's input ``q_user``."""
    return jnp.where(result.converged, result.q, jnp.asarray(q_user, result.q.dtype))


_BATCH_JIT: dict = {}


def _batch_kernel(full: bool, seeded: bool, max_iters: int, static_kw: tuple):
    k = (full, seeded, max_iters, static_kw)
    f = _BATCH_JIT.get(k)
    if f is None:
        kw = dict(static_kw)

        def one(chain, q0, p, r, seeds, tol, rot_tol):
            return dls_solve(chain, q0, p, r if full else None, max_iters=max_iters, tol=tol,
                             rot_tol=rot_tol, seeds=seeds if seeded else None, **kw)

        f = jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0 if full else None,
                                           0 if seeded else None, None, None)))
        _BATCH_JIT[k] = f
    return f


def dls_solve_batch(chain: Chain, q0, target_pos, target_rot=None, *, max_iters: int = 14,
                    restarts: int = 6, tol=1e-3, rot_tol=1e-2, key=None, min_bucket: int = 16,
                    damping=DAMPING, max_step=MAX_STEP, rot_weight=ROT_WEIGHT) -> IKResult:
    """Batched DLS with host-side compaction of the restarts (throughput form, not jittable).

    Same result semantics as ``vmap(dls_solve)`` with ``restarts``, but cheaper: under ``vmap`` a
    ``while_loop`` runs until its *slowest* member stops, so one problem that needs all its
    restarts makes the whole batch pay ``(restarts + 1) · max_iters`` iterations. Here phase 1
    solves every problem from its q0 (``max_iters`` iterations); phase 2 gathers the few that did
    not converge (padded to a power-of-two bucket ≥ ``min_bucket`` to bound recompilation) and
    solves them from ``restarts`` random seeds. Per problem the iteration budget is the same.

    Args: ``q0`` (B, n), ``target_pos`` (B, 3), ``target_rot`` (B, 3, 3) or None; the rest as
    :func:`dls_ik`. Returns a batched :class:`IKResult` (leading axis B).
    """
    q0 = jnp.asarray(q0)
    target_pos = jnp.asarray(target_pos)
    B, n = q0.shape
    if target_pos.shape != (B, 3):
        from jaxtele.errors import ShapeError
        raise ShapeError(f"target_pos: expected shape ({B}, 3), got {target_pos.shape}")
    full = target_rot is not None
    skw = (("damping", float(damping)), ("max_step", float(max_step)),
           ("rot_weight", float(rot_weight)))
    r = jnp.asarray(target_rot) if full else None
    res = _batch_kernel(full, False, max_iters, skw)(chain, q0, target_pos, r, None, tol, rot_tol)
    if restarts <= 0:
        return res
    bad = np.flatnonzero(~np.asarray(res.converged))
    if bad.size == 0:
        return res
    size = max(min_bucket, 1 << int(np.ceil(np.log2(bad.size))))
    idx = np.concatenate([bad, np.full(size - bad.size, bad[-1])])
    key = jax.random.PRNGKey(0) if key is None else key
    dtype = res.q.dtype
    lo = jnp.where(jnp.isfinite(chain.lower), chain.lower, -jnp.pi).astype(dtype)
    hi = jnp.where(jnp.isfinite(chain.upper), chain.upper, jnp.pi).astype(dtype)
    u = jax.random.uniform(key, (size, restarts, n), dtype=dtype)
    seeds = lo[None, None, :] + (hi - lo)[None, None, :] * u
    r2 = r[idx] if full else None
    res2 = _batch_kernel(full, True, max_iters, skw)(chain, q0[idx], target_pos[idx], r2, seeds,
                                                     tol, rot_tol)
    k = bad.size
    take = lambda a, b: a.at[bad].set(b[:k])
    better = np.asarray(res2.converged[:k]) | (np.asarray(res2.err[:k]) < np.asarray(res.err[bad]))
    pick = lambda a, b: take(a, jnp.where(
        jnp.asarray(better).reshape((k,) + (1,) * (b.ndim - 1)), b[:k], a[bad]))
    return IKResult(q=pick(res.q, res2.q), err=pick(res.err, res2.err),
                    converged=pick(res.converged, res2.converged),
                    iters=res.iters.at[bad].add(res2.iters[:k]),
                    rot_err=pick(res.rot_err, res2.rot_err))
