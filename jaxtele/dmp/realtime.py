"""Packed real-time tick: the same kernel as :func:`jaxtele.dmp.step` on flat arrays.

A jitted call costs JAX's Python dispatch per argument leaf: ``step(p, state, goal, goal_vel, dt)``
has 19 leaves (11 parameters, 5 state arrays, goal, goal velocity, dt). Packing parameters and
state into one vector each leaves 5, which measured 2-5x faster per call on the sandbox CPU
(benchmarks/dmp.py). The arithmetic is :func:`jaxtele.dmp.step` itself.

Layouts (d dims, N bases; all of one float dtype):

* parameters, shape (d N + 2 N + 8,): ``weights`` row-major (d, N), ``centers`` (N,),
  ``widths`` (N,), then ``K, D, alpha, tau, mu, sigma, Kv, shape_gain``;
* state, shape (3 d + 2,): ``x`` (d,), ``v`` (d,), ``s``, ``t``, ``x0`` (d,).

``d`` and ``N`` are recovered from the shapes (static), so new values never retrace.

>>> import jax.numpy as jnp
>>> from jaxtele import dmp
>>> p = dmp.handover_dmp(3, 10)
>>> fp, fs = pack_params(p), pack_state(dmp.init_state(p, jnp.zeros(3)))
>>> fs = step_packed(fp, fs, jnp.ones(3), jnp.zeros(3), 0.01)
>>> fs.shape
(11,)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtele.dmp.handover import DMPParams, DMPState, step, validate_params
from jaxtele.errors import ShapeError

_SCALARS = ("K", "D", "alpha", "tau", "mu", "sigma", "Kv", "shape_gain")


def pack_params(p: DMPParams) -> jax.Array:
    """Flat parameter vector (d N + 2 N + 8,) in the layout of the module docstring."""
    validate_params(p)
    return jnp.concatenate([p.weights.reshape(-1), p.centers, p.widths,
                            jnp.stack([getattr(p, k) for k in _SCALARS])])


def unpack_params(flat, n_dims: int) -> DMPParams:
    """Inverse of :func:`pack_params` (``n_dims`` static; N from the length)."""
    L = flat.shape[-1]
    n = (L - 8) // (n_dims + 2)
    if n < 1 or n * (n_dims + 2) + 8 != L:
        raise ShapeError(f"packed params: length {L} does not fit n_dims={n_dims}")
    w = flat[: n_dims * n].reshape(n_dims, n)
    c = flat[n_dims * n: n_dims * n + n]
    h = flat[n_dims * n + n: n_dims * n + 2 * n]
    sc = flat[n_dims * n + 2 * n:]
    return DMPParams(w, c, h, *(sc[i] for i in range(8)))


def pack_state(st: DMPState) -> jax.Array:
    """Flat state vector (3 d + 2,): x, v, s, t, x0."""
    return jnp.concatenate([st.x, st.v, st.s[None], st.t[None], st.x0])


def unpack_state(flat) -> DMPState:
    """Inverse of :func:`pack_state` (d from the length)."""
    L = flat.shape[-1]
    if (L - 2) % 3 or L < 5:
        raise ShapeError(f"packed state: length {L} is not 3 d + 2")
    d = (L - 2) // 3
    return DMPState(x=flat[:d], v=flat[d:2 * d], s=flat[2 * d], t=flat[2 * d + 1],
                    x0=flat[2 * d + 2:])


@jax.jit
def step_packed(params, state, goal, goal_vel, dt):
    """:func:`jaxtele.dmp.step` on packed arrays: (P,), (3d+2,), (d,), (d,), () -> (3d+2,)."""
    st = unpack_state(state)
    p = unpack_params(params, st.x.shape[0])
    return pack_state(step(p, st, goal, goal_vel, dt))
