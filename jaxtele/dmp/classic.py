r"""Classic DMP of seed 2, eqs. (1)-(3) (Ijspeert's formulation as written in the seed).

::

    tau dv/dt = (1 - s) K (g - x) + s K (f(s)/s + x0 - x) - D v        (1a)
    tau dx/dt = v                                                        (1b)
    tau ds/dt = -alpha s                                                 (2)
    f(s)      = s * sum_i psi_i(s) w_i / sum_i psi_i(s)                  (3)

``f(s)/s`` is evaluated as the normalised basis sum ``f_w(s)`` itself (no 0/0 at s -> 0). The
phase both weighs the attractors and drives the bases, so the goal attractor takes over early
(the limitation that motivates the handover DMP, eqs. (4)-(7)). Same bases, integrator (RK4 with
an exactly integrated phase) and conventions as :mod:`jaxtele.dmp.handover`; the goal is static.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxtele._validate import check_finite, check_positive, check_shape
from jaxtele.dmp.basis import basis_centers_widths, forcing
from jaxtele.errors import RangeError


class ClassicDMPParams(NamedTuple):
    """Parameters of the classic DMP (eq. (1)); all leaves traced."""

    weights: jax.Array  # shape=(d, N), forcing weights
    centers: jax.Array  # shape=(N,), basis centres (phase)
    widths: jax.Array   # shape=(N,), basis widths
    K: jax.Array        # shape=(), stiffness
    D: jax.Array        # shape=(), damping
    alpha: jax.Array    # shape=(), canonical decay
    tau: jax.Array      # shape=(), time constant (s)


def classic_dmp(n_dims: int, n_bases: int, K: float = 100.0, D: float | None = None,
                alpha: float = 4.0, tau: float = 1.0, weights=None, *, overlap: float = 0.5,
                duration: float = 1.0, dtype=None) -> ClassicDMPParams:
    """Classic DMP parameters (eqs. (1)-(3)); ``D=None`` -> ``2 sqrt(K)``; weights 0."""
    n_dims, n_bases = int(n_dims), int(n_bases)
    if n_dims < 1 or n_bases < 1:
        raise RangeError(f"n_dims and n_bases must be >= 1, got {n_dims}, {n_bases}")
    for name, val in (("K", K), ("alpha", alpha), ("tau", tau)):
        check_positive(name, val)
    if D is None:
        D = 2.0 * np.sqrt(K)
    check_positive("D", D, strict=False)
    dtype = dtype or jnp.zeros(()).dtype
    c, h = basis_centers_widths(n_bases, float(alpha), duration, overlap)
    if weights is None:
        w = jnp.zeros((n_dims, n_bases), dtype)
    else:
        check_shape("weights", weights, (n_dims, n_bases))
        check_finite("weights", weights)
        w = jnp.asarray(weights, dtype)
    sc = lambda v: jnp.asarray(v, dtype)
    return ClassicDMPParams(w, jnp.asarray(c, dtype), jnp.asarray(h, dtype), sc(K), sc(D),
                            sc(alpha), sc(tau))


def _classic_accel(p, x, v, x0, g, s):
    f = forcing(p.weights, p.centers, p.widths, s)
    return (1.0 - s) * p.K * (g - x) + s * p.K * (f + x0 - x) - p.D * v


def _classic_step(p, carry, h):
    x, v, s, x0, g = carry
    inv_tau = 1.0 / p.tau
    sm = s * jnp.exp(-p.alpha * 0.5 * h * inv_tau)
    s1 = s * jnp.exp(-p.alpha * h * inv_tau)
    a = lambda xx, vv, ss: _classic_accel(p, xx, vv, x0, g, ss) * inv_tau
    k1x, k1v = v * inv_tau, a(x, v, s)
    x2, v2 = x + 0.5 * h * k1x, v + 0.5 * h * k1v
    k2x, k2v = v2 * inv_tau, a(x2, v2, sm)
    x3, v3 = x + 0.5 * h * k2x, v + 0.5 * h * k2v
    k3x, k3v = v3 * inv_tau, a(x3, v3, sm)
    x4, v4 = x + h * k3x, v + h * k3v
    k4x, k4v = v4 * inv_tau, a(x4, v4, s1)
    x = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
    v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return (x, v, s1, x0, g)


def _classic_rollout_impl(p, x0, goal, dt, n_steps: int):
    carry = (x0, jnp.zeros_like(x0), jnp.ones((), x0.dtype), x0, goal)

    def body(c, _):
        c = _classic_step(p, c, dt)
        return c, c[0]

    _, xs = lax.scan(body, carry, None, length=n_steps - 1)
    return jnp.concatenate([x0[None], xs], axis=0)


_classic_jit = jax.jit(_classic_rollout_impl, static_argnames=("n_steps",))


def classic_rollout(p: ClassicDMPParams, x0, goal, dt, n_steps: int):
    """Integrate eq. (1) from rest at ``x0`` (d,) towards the static ``goal`` (d,).

    Returns xs (n_steps, d) at t_k = k dt, ``xs[0] = x0``.
    """
    d = p.weights.shape[0]
    check_shape("x0", x0, (d,))
    check_shape("goal", goal, (d,))
    check_finite("x0", x0)
    check_finite("goal", goal)
    check_positive("dt", dt)
    check_positive("params.tau", p.tau)
    if int(n_steps) < 1:
        raise RangeError(f"n_steps: must be >= 1, got {n_steps}")
    dtype = p.weights.dtype
    if int(n_steps) == 1:
        return jnp.asarray(x0, dtype)[None]
    return _classic_jit(p, jnp.asarray(x0, dtype), jnp.asarray(goal, dtype),
                        jnp.asarray(dt, dtype), int(n_steps))
