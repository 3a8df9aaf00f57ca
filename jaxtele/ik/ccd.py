"""Cyclic coordinate descent (Wang & Chen 1991) and the plane-constrained step of seed 1's 2-DOF
technique (§IV-D).

**Closed-form CCD step.** For hinge ``i`` with world anchor ``a`` and unit world axis ``u``, let
``r = p - a`` (end effector) and ``t = p_tgt - a`` (target). Turning the joint by φ moves the end
effector to ``a + r(φ)`` with (Rodrigues)

.. math:: r(\\varphi) = r_\\parallel + \\cos\\varphi\\, r_\\perp + \\sin\\varphi\\, (u \\times r)

so ``|r(φ) - t|² = const - 2 (C cos φ + S sin φ)`` with ``C = t · r_⊥`` and
``S = t · (u × r) = u · (r × t)``. The unique minimiser is ``φ* = atan2(S, C)`` (any φ when
``S = C = 0``: target or end effector on the axis; we keep φ = 0 then). The objective is a single
cosine of the angular distance to φ*, so under joint limits the optimum is φ* (shifted by 2πk into
the limits) when possible and otherwise the limit that is angularly closer to φ*. A slide joint
moves by the projection ``u · (p_tgt - p)``, clipped into its limits.

**Plane-constrained step (2-DOF technique).** With the user holding θ3 and θ5 the end effector's
depth along the object plane's normal is the user's; the agent turns one joint to close the error
*in the plane* ("x-y"), i.e. it minimises ``|P (p(φ) - p_tgt)|²`` with ``P = I - n nᵀ``. When the
joint axis is parallel to the normal — the seed's case: the Darwin pitch axis is normal to the plank
sides — this is exactly the closed-form CCD step above (rotation about ``n`` does not change the
depth). For a general normal the objective is a degree-2 trigonometric polynomial; we take the best
of a 64-point grid over the admissible interval and polish it with safeguarded Newton steps.
"""

from __future__ import annotations

import operator
from typing import Sequence

import jax
import jax.numpy as jnp

from jaxtele._validate import check_finite, check_shape, is_tracer
from jaxtele.errors import RangeError
from jaxtele.ik._fk import frames as _joint_frames
from jaxtele.ik.dls import IKResult
from jaxtele.kinematics.chain import HINGE, Chain

_TWO_PI = 2.0 * jnp.pi


def _check_joint(chain: Chain, joint_index) -> int:
    try:
        if isinstance(joint_index, bool):
            raise TypeError
        joint_index = operator.index(joint_index)
    except TypeError:
        raise RangeError(f"joint_index must be a static int, got {type(joint_index).__name__}") from None
    if not 0 <= joint_index < chain.n:
        raise RangeError(f"joint_index {joint_index} out of range for a {chain.n}-joint chain")
    return joint_index


def _wrap(a):
    """Angle wrapped into (-π, π]."""
    return a - _TWO_PI * jnp.floor((a + jnp.pi) / _TWO_PI)


def _best_in_limits(q_i, dphi, lo, hi):
    """Hinge angle in [lo, hi] closest (on the circle) to ``q_i + dphi``; dphi in (-π, π]."""
    th = q_i + dphi
    lo_f = jnp.where(jnp.isfinite(lo), lo, q_i)
    hi_f = jnp.where(jnp.isfinite(hi), hi, q_i)
    cands = jnp.stack([th, th - _TWO_PI, th + _TWO_PI, lo_f, hi_f])
    slack = 1e-6 * (1.0 + jnp.abs(th))
    valid = (cands >= lo - slack) & (cands <= hi + slack)
    score = jnp.where(valid, jnp.cos(cands - th), -jnp.inf)
    best = cands[jnp.argmax(score)]
    return jnp.clip(best, lo, hi)


def _ccd_step(chain: Chain, q, i: int, target_pos):
    anchors, axes, p, _ = _joint_frames(chain, q)
    u = axes[i]
    lo, hi = chain.lower[i], chain.upper[i]
    if chain.joint_types[i] != HINGE:
        qi = jnp.clip(q[i] + jnp.dot(u, target_pos - p), lo, hi)
        return q.at[i].set(qi)
    a = anchors[i]
    r = p - a
    t = target_pos - a
    r_perp = r - jnp.dot(u, r) * u
    C = jnp.dot(t, r_perp)
    S = jnp.dot(u, jnp.cross(r, t))
    deg = C * C + S * S <= jnp.finfo(q.dtype).tiny * 1e8
    # double-where: atan2 and its gradient stay finite when the target or the ee is on the axis
    dphi = jnp.where(deg, 0.0, jnp.arctan2(jnp.where(deg, 0.0, S), jnp.where(deg, 1.0, C)))
    return q.at[i].set(_best_in_limits(q[i], dphi, lo, hi))


def ccd_step(chain: Chain, q, joint_index: int, target_pos):
    """One closed-form CCD update of joint ``joint_index`` (static int) toward ``target_pos``.

    Returns the new q (n,): only entry ``joint_index`` changes, to the angle (hinge) or offset
    (slide) inside the joint limits that brings the site closest to ``target_pos`` (3,), world
    frame. See the module docstring for the formula (Wang & Chen 1991).

    >>> import jaxtele as jt, numpy as np
    >>> chain = jt.load_chain("lwr4")
    >>> p, _ = jt.fk(chain, np.array([0.7, 0.5, 0, 0.5, 0, 0, 0]))
    >>> q = ccd_step(chain, np.array([0.0, 0.5, 0, 0.5, 0, 0, 0]), 0, p)
    >>> round(float(q[0]), 6)
    0.7
    """
    i = _check_joint(chain, joint_index)
    check_shape("q", q, (chain.n,))
    check_shape("target_pos", target_pos, (3,))
    check_finite("q", q)
    check_finite("target_pos", target_pos)
    dtype = jnp.result_type(q, chain.pre_pos, float)
    return _ccd_step(chain, jnp.asarray(q, dtype), i, jnp.asarray(target_pos, dtype))


def _trig2(phi, coef):
    """f, f', f'' of f(φ) = c0 + c1 cos φ + s1 sin φ + c2 cos 2φ + s2 sin 2φ."""
    c0, c1, s1, c2, s2 = coef
    c, s = jnp.cos(phi), jnp.sin(phi)
    cc, ss = jnp.cos(2 * phi), jnp.sin(2 * phi)
    f = c0 + c1 * c + s1 * s + c2 * cc + s2 * ss
    df = -c1 * s + s1 * c - 2 * c2 * ss + 2 * s2 * cc
    d2f = -c1 * c - s1 * s - 4 * c2 * cc - 4 * s2 * ss
    return f, df, d2f


def ccd_step_in_plane(chain: Chain, q, joint_index: int, target_pos, plane_normal,
                      plane_point=None, n_grid: int = 64, newton_iters: int = 4):
    """CCD step of one joint that minimises the in-plane error (seed 1 §IV-D, 2-DOF technique).

    Minimises ``|P (p(q) - p_tgt)|²``, ``P = I - n̂ n̂ᵀ``, over the joint's value within its
    limits (``n̂ = plane_normal / |plane_normal|``). The target is first projected onto the object
    plane through ``plane_point`` (default: the target itself); the projection does not change the
    in-plane error, so ``plane_point`` only documents where the contact plane lies. See the module
    docstring for the method. Returns the new q (n,).

    For the Darwin arm with θ3, θ5 held and the plank side as the plane (normal along the pitch
    axis, world y), this equals ``ccd_step(chain, q, 0, target)``.
    """
    i = _check_joint(chain, joint_index)
    check_shape("q", q, (chain.n,))
    check_shape("target_pos", target_pos, (3,))
    check_shape("plane_normal", plane_normal, (3,))
    for name, v in (("q", q), ("target_pos", target_pos), ("plane_normal", plane_normal)):
        check_finite(name, v)
    if plane_point is not None:
        check_shape("plane_point", plane_point, (3,))
        check_finite("plane_point", plane_point)
    dtype = jnp.result_type(q, chain.pre_pos, float)
    q = jnp.asarray(q, dtype)
    t = jnp.asarray(target_pos, dtype)
    nv = jnp.asarray(plane_normal, dtype)
    nn = jnp.dot(nv, nv)
    ok_n = nn > 1e-20
    nh = nv / jnp.sqrt(jnp.where(ok_n, nn, 1.0))
    nh = jnp.where(ok_n, nh, jnp.zeros(3, dtype))  # zero normal: plain distance (P = I)
    if plane_point is not None:
        t = t - jnp.dot(nh, t - jnp.asarray(plane_point, dtype)) * nh
    return _in_plane_step(chain, q, i, t, nh, n_grid, newton_iters)


def _in_plane_step(chain, q, i, t, nh, n_grid, newton_iters):
    anchors, axes, p, _ = _joint_frames(chain, q)
    u = axes[i]
    lo, hi = chain.lower[i], chain.upper[i]
    proj = lambda v: v - jnp.dot(nh, v) * nh
    if chain.joint_types[i] != HINGE:
        # slide: minimise |P(e + s u)|² over s  ->  s = -(Pu · Pe) / |Pu|²
        Pu, Pe = proj(u), proj(p - t)
        den = jnp.dot(Pu, Pu)
        ok = den > 1e-20
        s = jnp.where(ok, -jnp.dot(Pu, Pe) / jnp.where(ok, den, 1.0), 0.0)
        return q.at[i].set(jnp.clip(q[i] + s, lo, hi))
    a = anchors[i]
    r = p - a
    r_par = jnp.dot(u, r) * u
    d0 = proj(a + r_par - t)
    d1 = proj(r - r_par)
    d2 = proj(jnp.cross(u, r))
    coef = (jnp.dot(d0, d0) + 0.5 * (jnp.dot(d1, d1) + jnp.dot(d2, d2)), 2 * jnp.dot(d0, d1),
            2 * jnp.dot(d0, d2), 0.5 * (jnp.dot(d1, d1) - jnp.dot(d2, d2)), jnp.dot(d1, d2))
    # admissible increments: [lo - q, hi - q], or one full turn when the range exceeds it
    span_ok = jnp.isfinite(lo) & jnp.isfinite(hi) & (hi - lo < _TWO_PI)
    a_lo = jnp.where(span_ok, lo - q[i], -jnp.pi)
    a_hi = jnp.where(span_ok, hi - q[i], jnp.pi)
    grid = a_lo + (a_hi - a_lo) * jnp.linspace(0.0, 1.0, n_grid, dtype=q.dtype)
    fg, _, _ = _trig2(grid, coef)
    phi = grid[jnp.argmin(fg)]
    for _ in range(newton_iters):
        f, df, d2f = _trig2(phi, coef)
        step = jnp.where(d2f > 0, -df / jnp.where(d2f > 0, d2f, 1.0), 0.0)
        # a full turn is a circle: no clipping there (the optimum may straddle ±π)
        cand = jnp.where(span_ok, jnp.clip(phi + step, a_lo, a_hi), phi + step)
        fc, _, _ = _trig2(cand, coef)
        phi = jnp.where(fc < f, cand, phi)
    return q.at[i].set(_best_in_limits(q[i], _wrap(phi), lo, hi))


def ccd_solve(chain: Chain, q0, target_pos, joints: Sequence[int] | None = None, sweeps: int = 50,
              tol=1e-3, early_exit: bool = True) -> IKResult:
    """Full CCD solver: sweeps from the tip joint to the base joint, each a closed-form step.

    Args:
      chain: the chain. q0: (n,) start. target_pos: (3,) world target.
      joints: static joint indices to move (default all); the others stay at ``clip(q0)``.
      sweeps: static maximum number of sweeps. tol: position tolerance, m.
      early_exit: static; ``while_loop`` that stops at ``tol`` (True) or a fixed ``scan``.

    Returns:
      :class:`~jaxtele.ik.IKResult` with ``iters`` = sweeps run and ``rot_err`` = 0.
    """
    check_shape("q0", q0, (chain.n,))
    check_shape("target_pos", target_pos, (3,))
    check_finite("q0", q0)
    check_finite("target_pos", target_pos)
    js = tuple(range(chain.n)) if joints is None else tuple(_check_joint(chain, int(j)) for j in joints)
    if not js:
        raise RangeError("joints: at least one joint must be moved")
    if int(sweeps) < 1:
        raise RangeError(f"sweeps must be >= 1, got {sweeps}")
    if is_tracer(q0) or is_tracer(target_pos):
        return _ccd_solve(chain, q0, target_pos, js, int(sweeps), tol, bool(early_exit))
    k = (js, int(sweeps), bool(early_exit))
    f = _CCD_JIT.get(k)
    if f is None:
        f = jax.jit(lambda c, q, t, tl: _ccd_solve(c, q, t, k[0], k[1], tl, k[2]))
        _CCD_JIT[k] = f
    return f(chain, q0, target_pos, tol)


_CCD_JIT: dict = {}


def _ccd_solve(chain, q0, target_pos, js, sweeps, tol, early_exit):
    dtype = jnp.result_type(q0, chain.pre_pos, float)
    q0 = jnp.clip(jnp.asarray(q0, dtype), chain.lower, chain.upper)
    t = jnp.asarray(target_pos, dtype)
    order = tuple(sorted(js, reverse=True))

    def err_of(q):
        _, _, p, _ = _joint_frames(chain, q)
        d = t - p
        return jnp.sqrt(jnp.dot(d, d))

    def sweep(carry):
        q, k, _ = carry
        for i in order:
            q = _ccd_step(chain, q, i, t)
        e = err_of(q)
        return q, k + 1, e

    init = (q0, jnp.zeros((), jnp.int32), err_of(q0))
    if early_exit:
        q, k, e = jax.lax.while_loop(lambda c: (c[2] > tol) & (c[1] < sweeps), sweep, init)
    else:
        (q, k, e), _ = jax.lax.scan(lambda c, _: (sweep(c), None), init, None, length=sweeps)
    return IKResult(q=q, err=e, converged=e <= tol, iters=k, rot_err=jnp.zeros((), dtype))
