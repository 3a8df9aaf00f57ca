"""Closed-form partial-DOF IK of a DARWIN-OP arm in the frame of seed 1 eq. (1).

Seed 1 §IV-C: "unique geometric solutions are possible if one of the elements in [q] is known".
With the corrected eq. (1) (see :mod:`jaxtele.kinematics.darwin`) write
``K = L2 + LH c5``, ``x0 = L1 + c3 K``, ``y0 = L3 + LH s5``. Then

.. math:: x = c_1 x_0 - s_1 y_0,\\quad y = s_1 x_0 + c_1 y_0,\\quad z = s_3 K

i.e. θ1 is a plane rotation about the seed z axis (the pitch axis) of the point ``(x0, y0, z)``.

**1-DOF technique (user holds θ3; solve θ1, θ5).** The distance from the shoulder origin does not
depend on θ1: ``|X|² = x0² + y0² + z²``, which expands (c5² + s5² = 1) to the linear trigonometric
equation

.. math:: A c_5 + B s_5 = C,\\quad A = L_H (L_1 c_3 + L_2),\\ B = L_H L_3,\\
          C = \\tfrac12 (|X|^2 - L_1^2 - L_2^2 - L_3^2 - L_H^2 - 2 L_1 L_2 c_3)

so ``θ5 = atan2(B, A) ± acos(C / √(A² + B²))`` (the two elbow branches) and then
``θ1 = atan2(y, x) - atan2(y0, x0)``. Three equations in two unknowns: the remaining one, ``z = s3
K``, holds only when the target is reachable with this θ3; ``ok`` reports whether the
reconstructed point matches the target (and the angles are inside the limits).

**2-DOF technique (user holds θ3, θ5; solve θ1).** ``θ1 = atan2(y, x) - atan2(y0, x0)`` alone:
the optimal (CCD) pitch for the x-y error, the target's z being fixed by the user's θ3, θ5.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_finite, check_shape
from jaxtele.errors import RangeError
from jaxtele.kinematics.darwin import darwin_arm_fk, darwin_lengths

# Darwin arm joint limits (θ1 pitch, θ3 roll, θ5 elbow), rad, the same for both arms in the
# shipped model jaxtele/robots/darwin.xml.
DARWIN_LOWER = (-np.pi, -0.8, -0.3)
DARWIN_UPPER = (np.pi, 1.6, 2.2)


def _wrap(a):
    return a - 2.0 * jnp.pi * jnp.floor((a + jnp.pi) / (2.0 * jnp.pi))


def _safe_atan2(y, x):
    deg = (x * x + y * y) <= 1e-30
    return jnp.where(deg, 0.0, jnp.arctan2(jnp.where(deg, 0.0, y), jnp.where(deg, 1.0, x)))


def _pitch(c3, s5, c5, X, L):
    K = L["L2"] + L["LH"] * c5
    x0 = L["L1"] + c3 * K
    y0 = L["L3"] + L["LH"] * s5
    return _wrap(_safe_atan2(X[1], X[0]) - _safe_atan2(y0, x0))


def _lengths(lengths):
    L = darwin_lengths() if lengths is None else lengths
    return {k: float(L[k]) for k in ("L1", "L2", "L3", "LH")}


def darwin_partial_ik(theta3, target_seed, elbow_sign: int = 0, lengths: dict | None = None,
                      tol=1e-4, lower=DARWIN_LOWER, upper=DARWIN_UPPER):
    """Closed-form (θ1, θ5) for a Darwin arm given θ3 (seed 1's 1-DOF technique).

    Args:
      theta3: () shoulder roll held by the user, rad.
      target_seed: (3,) target point in the seed frame of eq. (1) (``world_to_seed``).
      elbow_sign: static; +1 takes the branch ``θ5 = atan2(B, A) + acos(·)`` (elbow flexed
        forward), -1 the other, 0 (default) picks the branch whose reconstruction is closest to
        the target among those inside the limits.
      lengths: optional L1, L2, L3, LH (default: the shipped model).
      tol: residual |eq.(1)(q) - target| (m) under which ``ok`` is True.
      lower, upper: (3,) joint limits used for ``ok`` (default: the shipped model's).

    Returns:
      ``(q3 (3,), ok ())``: ``q3 = (θ1, θ3, θ5)`` with θ1 wrapped into (-π, π]; ``ok`` is False
      when no exact solution exists for this θ3 (then q3 is the least-bad branch; finite).

    >>> import jaxtele as jt
    >>> from jaxtele.ik import darwin_partial_ik
    >>> X = jt.darwin_arm_fk([0.4, 0.3, 0.9])
    >>> q3, ok = darwin_partial_ik(0.3, X)
    >>> [round(float(v), 5) for v in q3], bool(ok)
    ([0.4, 0.3, 0.9], True)
    """
    if elbow_sign not in (-1, 0, 1):
        raise RangeError(f"elbow_sign must be -1, 0 or +1, got {elbow_sign!r}")
    check_shape("theta3", theta3, ())
    check_shape("target_seed", target_seed, (3,))
    check_finite("theta3", theta3)
    check_finite("target_seed", target_seed)
    L = _lengths(lengths)
    dtype = jnp.result_type(theta3, target_seed, float)
    th3 = jnp.asarray(theta3, dtype)
    X = jnp.asarray(target_seed, dtype)
    L1, L2, L3, LH = L["L1"], L["L2"], L["L3"], L["LH"]
    c3 = jnp.cos(th3)
    A = LH * (L1 * c3 + L2)
    B = LH * L3
    C = 0.5 * (jnp.dot(X, X) - L1 ** 2 - L2 ** 2 - L3 ** 2 - LH ** 2 - 2.0 * L1 * L2 * c3)
    rho = jnp.sqrt(A * A + B * B)
    kappa = C / rho
    reach = jnp.abs(kappa) <= 1.0 + 1e-9
    delta = jnp.arccos(jnp.clip(kappa, -1.0, 1.0))
    psi = jnp.arctan2(B, A)
    lo = jnp.asarray(lower, dtype)
    hi = jnp.asarray(upper, dtype)

    def branch(sign):
        t5 = _wrap(psi + sign * delta)
        t1 = _pitch(c3, jnp.sin(t5), jnp.cos(t5), X, L)
        q3 = jnp.stack([t1, th3, t5])
        res = jnp.linalg.norm(darwin_arm_fk(q3, L) - X)
        inlim = jnp.all((q3 >= lo - 1e-9) & (q3 <= hi + 1e-9))
        return q3, res, inlim

    qa, ra, la = branch(1.0)
    qb, rb, lb = branch(-1.0)
    if elbow_sign == 1:
        q3, res, inlim = qa, ra, la
    elif elbow_sign == -1:
        q3, res, inlim = qb, rb, lb
    else:
        # in-limit branches first, then the smaller residual
        sa = ra + jnp.where(la, 0.0, 1e3)
        sb = rb + jnp.where(lb, 0.0, 1e3)
        take_a = sa <= sb
        q3 = jnp.where(take_a, qa, qb)
        res = jnp.where(take_a, ra, rb)
        inlim = jnp.where(take_a, la, lb)
    ok = reach & inlim & (res <= tol)
    return q3, ok


def darwin_pitch_ik(theta3, theta5, target_seed, lengths: dict | None = None):
    """Closed-form θ1 for the 2-DOF technique: the pitch that best aligns x-y with the target.

    ``θ1 = atan2(y, x) - atan2(y0, x0)`` with ``x0 = L1 + c3 (L2 + LH c5)``, ``y0 = L3 + LH s5``
    (module docstring); this is the exact minimiser of the x-y error for the user's θ3, θ5, i.e.
    one CCD step on θ1 to completion. Returns θ1 () in (-π, π] (not clipped: the pitch is ±π).
    """
    check_shape("theta3", theta3, ())
    check_shape("theta5", theta5, ())
    check_shape("target_seed", target_seed, (3,))
    L = _lengths(lengths)
    dtype = jnp.result_type(theta3, theta5, target_seed, float)
    t5 = jnp.asarray(theta5, dtype)
    return _pitch(jnp.cos(jnp.asarray(theta3, dtype)), jnp.sin(t5), jnp.cos(t5),
                  jnp.asarray(target_seed, dtype), L)
