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


# Small-matrix algebra. Two lowerings, chosen at trace time: ``einsum``/``dot_general`` (default)
# or broadcast-multiply-and-sum (inside :class:`fused_small_matmul`). Interleaved A/B on the
# 2-core sandbox: a full packed NO_DOF_JIT tick took 99 µs with the default and 176 µs fused, and
# the default is also ~5x faster under vmap (batch 1024), so the fused form is only an option.

_FUSED = [False]


class fused_small_matmul:  # noqa: N801  (used as a context manager)
    """Trace the agent's small matrix products as elementwise products (single-tick latency)."""

    def __enter__(self):
        self._old = _FUSED[0]
        _FUSED[0] = True
        return self

    def __exit__(self, *exc):
        _FUSED[0] = self._old
        return False


def vdot(a, b):
    """Batched dot product over the last axis of equal-rank arrays."""
    if _FUSED[0]:
        return jnp.sum(a * b, axis=-1)
    return jnp.einsum("...i,...i->...", a, b)


def matvec(A, x):
    """``A @ x`` for A (..., m, n), x (..., n)."""
    if _FUSED[0]:
        return jnp.sum(A * x[..., None, :], axis=-1)
    return jnp.einsum("...ij,...j->...i", A, x)


def matmul(A, B):
    """``A @ B`` for A (..., m, k), B (..., k, n)."""
    if _FUSED[0]:
        return jnp.sum(A[..., :, :, None] * B[..., None, :, :], axis=-2)
    return jnp.einsum("...ik,...kj->...ij", A, B)
