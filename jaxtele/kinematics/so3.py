"""SO(3) helpers, NaN-safe at the singular points (identity and angle pi) for value and gradient.

Rotation matrices are (3, 3) with columns = body axes in world coordinates.
"""

from __future__ import annotations

import jax.numpy as jnp

_EPS = 1e-7


def hat(w):
    """Skew matrix of a 3-vector: ``hat(w) @ v == cross(w, v)``."""
    z = jnp.zeros_like(w[0])
    return jnp.stack([
        jnp.stack([z, -w[2], w[1]]),
        jnp.stack([w[2], z, -w[0]]),
        jnp.stack([-w[1], w[0], z]),
    ])


def exp(w):
    """Rotation matrix exp(hat(w)) (Rodrigues), safe at w = 0 (value and gradient)."""
    th2 = jnp.dot(w, w)
    small = th2 < _EPS
    th2_safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2_safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / th2_safe)
    K = hat(w)
    return jnp.eye(3, dtype=w.dtype) + a * K + b * (K @ K)


def log(R):
    """Rotation vector w with ``exp(w) == R``, |w| in [0, pi].

    The angle is ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)`` (finite derivative everywhere);
    near the identity a series is used, near pi the axis comes from the symmetric part (its sign
    from the skew part). Value and gradient are finite at both singular points.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cos_th = (tr - 1.0) / 2.0
    vee = jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    n2 = jnp.dot(vee, vee)
    pos = n2 > 1e-30
    n = jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)  # |vee| = 2 sin(th)
    th = jnp.arctan2(n / 2.0, cos_th)
    near_id = cos_th > 1.0 - 1e-6
    near_pi = cos_th < -1.0 + 1e-4
    # generic: w = vee * th / (2 sin th)
    n_safe = jnp.where(near_id | near_pi | ~pos, 1.0, n)
    w_gen = vee * (th / n_safe)
    # near the identity: th / (2 sin th) = 1/2 (1 + th^2 / 6 + ...)
    w_id = 0.5 * vee * (1.0 + jnp.where(near_id, th, 0.0) ** 2 / 6.0)
    # near pi: (R + R^T)/2 - cos I = (1 - cos) a a^T; largest diagonal column gives the axis
    B = (R + R.T) / 2.0 - jnp.where(near_pi, cos_th, -1.0) * jnp.eye(3, dtype=R.dtype)
    k = jnp.argmax(jnp.diag(B))
    col = B[:, k]
    col_n2 = jnp.dot(col, col)
    axis = col / jnp.sqrt(jnp.where(col_n2 > 0, col_n2, 1.0))
    sgn = jnp.where(jnp.dot(axis, vee) < 0, -1.0, 1.0)
    w_pi = sgn * axis * th
    return jnp.where(near_id, w_id, jnp.where(near_pi, w_pi, w_gen))


def diff(R_tgt, R_cur):
    """KDL ``diff`` semantics: the world angular velocity that rotates ``R_cur`` onto ``R_tgt`` in 1 s.

    ``exp(diff(R_tgt, R_cur)) @ R_cur == R_tgt`` (world-frame rotation vector).
    """
    return log(R_tgt @ R_cur.T)


def angle_between(R_a, R_b):
    """Geodesic angle (rad) between two rotations."""
    tr = jnp.trace(R_a.T @ R_b)
    return jnp.arccos(jnp.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def from_quat(q):
    """Rotation matrix from a unit quaternion (w, x, y, z)."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def slerp(R_a, R_b, t):
    """Geodesic interpolation: ``R_a`` at t=0, ``R_b`` at t=1."""
    return exp(t * log(R_b @ R_a.T)) @ R_a
