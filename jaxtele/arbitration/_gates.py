"""Hard and soft comparisons and NaN-safe scalar helpers shared by the agent kernels.

Every threshold comparison in the agent goes through :func:`gate`: the hard form is the step
``1[x >= 0]`` (run time, evaluation); the soft form is ``sigmoid(x / T)`` (fitting). As ``T -> 0`` the
soft gate converges to the hard one everywhere except at the tie ``x = 0`` (DESIGN.md: hard and soft
gates). Combinations of gates use products (AND) and ``a + (1 - a) b`` (OR), which coincide with
the Boolean operations on {0, 1}.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gate(x, temperature, soft: bool):
    """``1[x >= 0]`` (hard) or ``sigmoid(x / T)`` (soft); ``x`` = value - threshold (same units as T)."""
    if soft:
        return jax.nn.sigmoid(x / temperature)
    return (x >= 0).astype(jnp.result_type(x, float))


def log_gate(x, temperature, soft: bool):
    """``log(gate(x))``: ``log_sigmoid`` (soft) or 0 / -inf-like (hard, -1e30 stands for -inf)."""
    if soft:
        return jax.nn.log_sigmoid(x / temperature)
    return jnp.where(x >= 0, 0.0, -1e30).astype(jnp.result_type(x, float))


def soft_or(a, b):
    """``a + (1 - a) b``: Boolean OR on {0, 1}, a smooth probability-style OR in between."""
    return a + (1.0 - a) * b


def relu_soft(x, temperature, soft: bool):
    """``max(x, 0)`` (hard) or ``T softplus(x / T)`` (soft); used for dead zones."""
    if soft:
        return temperature * jax.nn.softplus(x / temperature)
    return jnp.maximum(x, 0.0)


def safe_norm(x, axis: int = -1, eps: float = 1e-12):
    """Euclidean norm with a finite gradient at 0 (the double-``where`` of jaxlie / MJX)."""
    sq = jnp.sum(x * x, axis=axis)
    ok = sq > eps * eps
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_atan2(y, x, eps: float = 1e-12):
    """``atan2(y, x)`` that returns 0 with zero gradient at ``(0, 0)``."""
    ok = (x * x + y * y) > eps * eps
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 0.0), jnp.where(ok, x, 1.0)), 0.0)


def rate_limit(x_from, x_to, max_step):
    """Move ``x_from`` toward ``x_to`` by at most ``max_step`` per component (linear interpolation)."""
    return x_from + jnp.clip(x_to - x_from, -max_step, max_step)


# Small-matrix algebra as broadcast-multiply-and-sum: XLA CPU fuses these into one loop kernel,
# whereas every tiny ``dot_general`` (3x3 @ 3) becomes a separate kernel call (~1 µs each), which
# dominated the agent tick. Shapes must already have equal rank (rank promotion is an error).


def vdot(a, b):
    """``sum(a * b, -1)`` for equal-rank arrays (batched dot product)."""
    return jnp.sum(a * b, axis=-1)


def matvec(A, x):
    """``A @ x`` for A (..., m, n), x (..., n)."""
    return jnp.sum(A * x[..., None, :], axis=-1)


def matmul(A, B):
    """``A @ B`` for A (..., m, k), B (..., k, n)."""
    return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)
