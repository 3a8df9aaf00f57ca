"""One-Euro filter (Casiez, Roussel & Vogel, CHI 2012) as a pure ``init`` / ``step`` pair.

A first-order low-pass whose cut-off rises with the signal's speed: little lag when the user
moves fast, strong smoothing of jitter when they hold still — the usual low-latency choice for
skeleton tracking. Per component, with ``α(f_c, dt) = 1 / (1 + 1 / (2π f_c dt))``::

    ẋ_k   = (x_k - x̂_{k-1}) / dt
    ẋ̂_k   = ẋ̂_{k-1} + α(d_cutoff_hz) (ẋ_k - ẋ̂_{k-1})
    f_c   = min_cutoff_hz + beta |ẋ̂_k|
    x̂_k   = x̂_{k-1} + α(f_c) (x_k - x̂_{k-1})

With ``beta = 0`` it is the exponential smoother ``x̂_k = x̂_{k-1} + α (x_k - x̂_{k-1})``. The first
sample initialises ``x̂ = x``. Invalid samples (``valid = False`` or non-finite) leave the state
unchanged and return the last estimate. Defaults for joint angles sampled at 30 Hz:
``min_cutoff_hz = 1.0``, ``beta = 0.3`` (s/rad), ``d_cutoff_hz = 1.0``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class OneEuroParams(NamedTuple):
    """One-Euro parameters (traced scalars)."""

    min_cutoff_hz: jax.Array  # shape=(), cut-off at rest, Hz
    beta: jax.Array           # shape=(), cut-off increase per unit of speed, (Hz)/(unit/s)
    d_cutoff_hz: jax.Array    # shape=(), cut-off of the derivative filter, Hz


class OneEuroState(NamedTuple):
    """Filter memory (shape ``s`` of the filtered signal)."""

    x: jax.Array        # shape=s, last estimate
    dx: jax.Array       # shape=s, last filtered derivative (unit/s)
    started: jax.Array  # shape=(), bool, a valid sample was seen


def one_euro_params(min_cutoff_hz=1.0, beta=0.3, d_cutoff_hz=1.0, dtype=None) -> OneEuroParams:
    """Parameters as arrays (defaults for retargeted joint angles at 30 Hz)."""
    dtype = dtype or jnp.result_type(float)
    return OneEuroParams(jnp.asarray(min_cutoff_hz, dtype), jnp.asarray(beta, dtype),
                         jnp.asarray(d_cutoff_hz, dtype))


def one_euro_init(x0) -> OneEuroState:
    """State for signals shaped like ``x0`` (values unused until the first valid sample)."""
    x0 = jnp.asarray(x0)
    x0 = x0.astype(jnp.result_type(x0, float))
    return OneEuroState(jnp.zeros_like(x0), jnp.zeros_like(x0), jnp.zeros((), bool))


def _alpha(cutoff_hz, dt):
    return 1.0 / (1.0 + 1.0 / (2.0 * jnp.pi * cutoff_hz * dt))


def one_euro_step(params: OneEuroParams, state: OneEuroState, x, dt, valid=True):
    """Filter one sample. Returns ``(state, x_hat)``; see the module docstring for the maths."""
    x = jnp.asarray(x, state.x.dtype)
    ok = jnp.asarray(valid, bool) & jnp.all(jnp.isfinite(x)) & (dt > 0)
    xs = jnp.where(ok, x, state.x)
    dts = jnp.where(dt > 0, dt, 1.0)
    dx = jnp.where(state.started, (xs - state.x) / dts, 0.0)
    dx_hat = state.dx + _alpha(params.d_cutoff_hz, dts) * (dx - state.dx)
    fc = params.min_cutoff_hz + params.beta * jnp.abs(dx_hat)
    x_hat = jnp.where(state.started, state.x + _alpha(fc, dts) * (xs - state.x), xs)
    new = OneEuroState(x_hat, dx_hat, jnp.ones((), bool))
    out = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, state)
    return out, out.x
