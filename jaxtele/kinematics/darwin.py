"""Seed 1, eq. (1): closed-form position FK of a DARWIN-OP 3-DOF arm.

Eq. (1) is written in a shoulder frame ("seed frame") with origin on the shoulder-pitch axis:

* ``a`` (seed x): the arm direction at q = 0 (straight down: world -z),
* ``b`` (seed y): forward (world +x),
* ``c`` (seed z): the pitch axis, pointing away from the body (world -y for the right arm,
  +y for the left arm).

θ1 (pitch) rotates about seed z, θ3 (roll) abducts the arm toward seed z, θ5 (elbow) flexes the
forearm toward seed y. The lengths come from the shipped MJCF: L1 = pitch->roll offset along the
arm, L3 = that offset along seed y (forward; negative = behind), L2 = upper arm, LH = lower arm to
the pad centre.

Erratum: as printed, the first row of eq. (1) reads ``-L3 s3``; the geometry (and the second row,
``L3 c1``) requires ``-L3 s1`` (the L3 offset turns with the pitch only). We implement the corrected
row; ``literal=True`` gives the printed form, which equals it only when sin θ1 = sin θ3 or L3 = 0.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_finite, check_shape
from jaxtele.errors import UnknownNameError


@functools.lru_cache(maxsize=1)
def darwin_lengths() -> dict:
    """L1, L2, L3, LH (m) and the shoulder origins, read from the shipped Darwin MJCF."""
    import mujoco

    from jaxtele.robots import model_path

    m = mujoco.MjModel.from_xml_path(str(model_path("darwin")))
    bpos = lambda n: np.array(m.body(n).pos, dtype=np.float64)
    off = bpos("r_high_arm")
    return {
        "L1": float(-off[2]),  # along the hanging arm (world -z)
        "L3": float(off[0]),   # forward (world +x)
        "L2": float(-bpos("r_low_arm")[2]),
        "LH": float(-np.array(m.site("ee_r").pos)[2]),
        "shoulder_r": bpos("r_shoulder"),
        "shoulder_l": bpos("l_shoulder"),
    }


def darwin_arm_fk(q3, lengths: dict | None = None, literal: bool = False):
    """Seed 1 eq. (1): end-effector point (3,) of a Darwin arm in the seed frame.

    Args:
      q3: (3,) = (θ1 shoulder pitch, θ3 shoulder roll, θ5 elbow), radians.
      lengths: optional dict with L1, L2, L3, LH (defaults: the shipped model).
      literal: use the first row exactly as printed (see the module erratum).

    >>> import jaxtele as jt
    >>> [round(float(v), 5) for v in jt.darwin_arm_fk([0.0, 0.0, 0.0])]
    [0.21065, -0.016, 0.0]
    """
    check_shape("q3", q3, (3,))
    check_finite("q3", q3)
    L = darwin_lengths() if lengths is None else lengths
    L1, L2, L3, LH = L["L1"], L["L2"], L["L3"], L["LH"]
    q3 = jnp.asarray(q3)
    c1, s1 = jnp.cos(q3[0]), jnp.sin(q3[0])
    c3, s3 = jnp.cos(q3[1]), jnp.sin(q3[1])
    c5, s5 = jnp.cos(q3[2]), jnp.sin(q3[2])
    l3_term = L3 * (s3 if literal else s1)
    x = L1 * c1 - l3_term - LH * s1 * s5 + c1 * c3 * (L2 + LH * c5)
    y = L3 * c1 + L1 * s1 + LH * c1 * s5 + c3 * s1 * (L2 + LH * c5)
    z = L2 * s3 + LH * c5 * s3
    return jnp.stack([x, y, z])


def seed_to_world(X, side: str = "right"):
    """Map an eq. (1) point from the seed frame to the Darwin model's world (torso) frame."""
    if side not in ("right", "left"):
        raise UnknownNameError(f"side must be 'right' or 'left', got {side!r}")
    L = darwin_lengths()
    origin = L["shoulder_r"] if side == "right" else L["shoulder_l"]
    c_axis = np.array([0.0, -1.0, 0.0]) if side == "right" else np.array([0.0, 1.0, 0.0])
    M = np.stack([np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), c_axis], axis=1)
    return jnp.asarray(origin) + jnp.asarray(M) @ X


def world_to_seed(p, side: str = "right"):
    """Inverse of :func:`seed_to_world`."""
    L = darwin_lengths()
    origin = L["shoulder_r"] if side == "right" else L["shoulder_l"]
    c_axis = np.array([0.0, -1.0, 0.0]) if side == "right" else np.array([0.0, 1.0, 0.0])
    M = np.stack([np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0]), c_axis], axis=1)
    return jnp.asarray(M.T) @ (p - jnp.asarray(origin))
