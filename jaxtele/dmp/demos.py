"""Synthetic human reaches: the minimum-jerk profile (Flash & Hogan, 1985).

``x(t) = x0 + (x1 - x0) * (10 u^3 - 15 u^4 + 6 u^5)``, ``u = clip(t / T, 0, 1)``: the unique
trajectory from rest to rest minimising the integrated squared jerk over ``T`` seconds. Peak speed
``1.875 |x1 - x0| / T`` at ``t = T/2``. Used to make demonstrations for fitting the handover DMP
and synthetic handover partners.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxtele._validate import check_positive
from jaxtele.errors import RangeError


def min_jerk(x0, x1, T, t, derivative: int = 0):
    """Minimum-jerk reach from ``x0`` to ``x1`` (shape (d,)) in ``T`` s, evaluated at time(s) ``t``.

    Args:
      x0, x1: (d,) start and end (rest at both).
      T: duration (s), > 0.
      t: scalar or (n,) times (s); before 0 the result is ``x0``, after ``T`` it is ``x1``.
      derivative: 0 position, 1 velocity (m/s), 2 acceleration (m/s^2).

    Returns (d,) for scalar ``t``, (n, d) otherwise.

    >>> import jax.numpy as jnp
    >>> [round(float(v), 6) for v in min_jerk(jnp.zeros(1), jnp.ones(1), 1.0, 0.5)]
    [0.5]
    """
    check_positive("T", T)
    if derivative not in (0, 1, 2):
        raise RangeError(f"derivative: must be 0, 1 or 2, got {derivative}")
    return _min_jerk(x0, x1, T, t, derivative)


@functools.partial(jax.jit, static_argnames=("derivative",))
def _min_jerk(x0, x1, T, t, derivative):
    x0 = jnp.asarray(x0)
    x1 = jnp.asarray(x1, x0.dtype)
    t = jnp.asarray(t, x0.dtype)
    u = jnp.clip(t / T, 0.0, 1.0)
    if derivative == 0:
        b = 10 * u**3 - 15 * u**4 + 6 * u**5
    elif derivative == 1:
        b = (30 * u**2 - 60 * u**3 + 30 * u**4) / T
    else:
        b = (60 * u - 180 * u**2 + 120 * u**3) / T**2
    if t.ndim == 0:
        return x0 * (derivative == 0) + (x1 - x0) * b
    return x0[None, :] * (derivative == 0) + (x1 - x0)[None, :] * b[:, None]
