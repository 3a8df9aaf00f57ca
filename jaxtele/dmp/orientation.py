r"""Orientation strategy of the handover controller (seed 2, Sec. III-D), as a pure function.

The seed learns position only and "lets the end-effector move solidarily with the robot's forearm
during the initial phases of the motion, and uses Bezier curves to make it converge to the desired
orientation during the final approach phase". Here::

    R_follow(t) = R_forearm(t) R_forearm0^T R_start          (EE rigid with the forearm)
    u(t)        = clip((t/tau - t_a) / (t_b - t_a), 0, 1)     (approach window, nominal s)
    lam(t)      = 3 u^2 - 2 u^3                               (cubic Bezier, control pts 0,0,1,1)
    R_tgt(t)    = slerp(R_follow(t), R_delivery, lam(t))      (geodesic blend)

with the window tied to the gate of eq. (6): ``t_a = mu - 2 sigma`` (the goal attractor starts to
take over) and ``t_b = max(1, mu + 2 sigma)`` (nominal end of the reach). The target follows the
forearm while the gate is open (feedforward phase) and converges to the per-object delivery
orientation while the goal attractor takes over (feedback phase, final approach). (Blending with
the gate value itself was tried and rejected: with sigma = 0.1 it turns 1.2 rad at up to 7 rad/s.) The angular velocity ``w_tgt`` (world frame, rad/s) is the exact time derivative,
``hat(w_tgt) = dR_tgt/dt R_tgt^T``, obtained with ``jax.jvp`` with the forearm rotating at
``w_forearm`` (``R_forearm(t + e) = exp(e hat(w_forearm)) R_forearm``). ``R_tgt, w_tgt`` feed
eq. (9): ``w_des = w_tgt + K_rot diff(R_tgt, R_rob)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxtele.dmp.handover import DMPParams
from jaxtele.kinematics import so3


def _bezier_ease(u):
    return u * u * (3.0 - 2.0 * u)


def orientation_blend(p: DMPParams, t, start=None, end=None):
    """Blend coefficient ``lam(t)`` in [0, 1]: 0 until ``start``, 1 from ``end`` (nominal s).

    ``u = clip((t / tau - start) / (end - start), 0, 1)``, ``lam = 3 u^2 - 2 u^3``. Defaults:
    ``start = mu - 2 sigma`` (the goal attractor starts to take over, w_g = 2.3 %),
    ``end = max(1, mu + 2 sigma)`` (the nominal end of the reach). Peak rate ``1.5 / (end - start)``
    per nominal second.
    """
    dtype = p.tau.dtype
    a = p.mu - 2.0 * p.sigma if start is None else jnp.asarray(start, dtype)
    b = jnp.maximum(1.0, p.mu + 2.0 * p.sigma) if end is None else jnp.asarray(end, dtype)
    span = jnp.maximum(b - a, 1e-6)
    u = jnp.clip((jnp.asarray(t, dtype) / p.tau - a) / span, 0.0, 1.0)
    return _bezier_ease(u)


def handover_orientation(R_start, R_forearm, R_delivery, t, p: DMPParams, *, R_forearm0=None,
                         w_forearm=None, start=None, end=None):
    """Target orientation and angular velocity of the end effector at time ``t`` (s).

    Args:
      R_start: (3, 3) end-effector orientation (world) at the start of the motion.
      R_forearm: (3, 3) current forearm orientation (world).
      R_delivery: (3, 3) delivery orientation (world) at the handover site.
      t: time since the start (s), scalar.
      p: the position DMP's :class:`DMPParams` (its gate mu, sigma, tau time the blend).
      R_forearm0: (3, 3) forearm orientation at the start; default identity, i.e. ``R_forearm`` is
        the rotation the forearm has made since the start.
      w_forearm: (3,) forearm angular velocity (world, rad/s), default 0.
      start, end: blend window in nominal seconds (see :func:`orientation_blend`).

    Returns ``(R_tgt (3, 3), w_tgt (3,))``. jit-compiled; batch with vmap.
    """
    return _orientation_jit(R_start, R_forearm, R_delivery, t, p, R_forearm0, w_forearm,
                            start, end)


def _orientation(R_start, R_forearm, R_delivery, t, p, R_forearm0, w_forearm, start, end):
    dtype = p.tau.dtype
    R_start = jnp.asarray(R_start, dtype)
    R_forearm = jnp.asarray(R_forearm, dtype)
    R_delivery = jnp.asarray(R_delivery, dtype)
    R_f0 = jnp.eye(3, dtype=dtype) if R_forearm0 is None else jnp.asarray(R_forearm0, dtype)
    w_f = jnp.zeros(3, dtype) if w_forearm is None else jnp.asarray(w_forearm, dtype)
    t = jnp.asarray(t, dtype)
    R_off = R_f0.T @ R_start

    def R_of(dt_):
        R_f = so3.exp(w_f * dt_) @ R_forearm
        R_follow = R_f @ R_off
        lam = orientation_blend(p, t + dt_, start, end)
        return so3.slerp(R_follow, R_delivery, lam)

    R, Rdot = jax.jvp(R_of, (jnp.zeros((), dtype),), (jnp.ones((), dtype),))
    S = Rdot @ R.T
    w = 0.5 * jnp.stack([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])
    return R, w


_orientation_jit = jax.jit(_orientation)
