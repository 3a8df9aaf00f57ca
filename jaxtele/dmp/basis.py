"""Canonical system and Gaussian basis functions shared by the classic and handover DMPs.

Canonical system (seed 2, eqs. (2), (4c))::

    tau * ds/dt = -alpha * s,   s(0) = 1   =>   s(t) = exp(-alpha * t / tau)

It is linear, so it is integrated *exactly* (``s(t + h) = s(t) * exp(-alpha h / tau)``), never by
the position integrator.

Basis functions (seed 2, eqs. (3), (5))::

    psi_i(s) = exp(-h_i (s - c_i)^2),      f_w(s) = sum_i psi_i(s) w_i / (sum_i psi_i(s) + EPS)

Placement rule (documented choice): the centres are spaced **evenly in nominal time** over
``[0, duration]`` (``duration = 1`` nominal second, i.e. the motion of ``tau = 1``) and mapped to
phase, ``c_i = exp(-alpha * t_i)``, so that every basis covers the same stretch of the motion
although ``s`` decays exponentially. Widths follow an **overlap rule**: neighbouring bases cross at
height ``overlap`` (default 0.5), ``psi_i((c_i + c_{i+1}) / 2) = overlap``, i.e.
``h_i = -4 ln(overlap) / (c_{i+1} - c_i)^2``; the last basis reuses the previous gap.
The normalisation is guarded by ``EPS = 1e-10``: far outside the centres (``s -> 0`` long after the
nominal end) ``f_w`` decays smoothly to 0 instead of producing 0/0.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxtele.errors import RangeError

EPS = 1e-10


def basis_centers_widths(n_bases: int, alpha: float, duration: float = 1.0,
                         overlap: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c`` (phase) and widths ``h`` of ``n_bases`` Gaussians (see module docstring).

    Returns NumPy float64 arrays of shape (n_bases,), centres decreasing from 1.

    >>> c, h = basis_centers_widths(3, alpha=4.0)
    >>> [round(float(v), 4) for v in c]
    [1.0, 0.1353, 0.0183]
    """
    n_bases = int(n_bases)
    if n_bases < 1:
        raise RangeError(f"n_bases: must be >= 1, got {n_bases}")
    if not (0.0 < overlap < 1.0):
        raise RangeError(f"overlap: must be in (0, 1), got {overlap}")
    if not (alpha > 0 and duration > 0):
        raise RangeError(f"alpha and duration must be > 0, got {alpha}, {duration}")
    t_c = np.linspace(0.0, duration, n_bases)
    c = np.exp(-alpha * t_c)
    if n_bases == 1:
        return c, np.ones(1)
    gaps = np.abs(np.diff(c))
    gaps = np.concatenate([gaps, gaps[-1:]])
    h = -4.0 * np.log(overlap) / gaps**2
    return c, h


def phase(alpha, tau, t):
    """Canonical system solution ``s(t) = exp(-alpha t / tau)`` (eq. (2)); ``t`` in seconds."""
    return jnp.exp(-alpha * t / tau)


def activations(centers, widths, s):
    """Gaussian activations ``psi_i(s)``, shape (n_bases,) (eq. (3))."""
    d = s - centers
    return jnp.exp(-widths * d * d)


def forcing(weights, centers, widths, s):
    """Normalised forcing term ``f_w(s)`` of eq. (5), shape (n_dims,) for weights (n_dims, n_bases).

    ``f_w = W psi / (sum psi + EPS)``; eq. (3)'s ``f(s) = f_w(s) * s``.
    """
    psi = activations(centers, widths, s)
    return (weights @ psi) / (jnp.sum(psi) + EPS)


def normalized_activations(centers, widths, s):
    """``psi / (sum psi + EPS)``, shape (n_bases,): the regressors of ``f_w`` (linear in w)."""
    psi = activations(centers, widths, s)
    return psi / (jnp.sum(psi) + EPS)
