"""A compile-light FK + Jacobian for the IK loops (same maths as :mod:`jaxtele.kinematics.chain`).

The per-joint motions are built in one vectorised Rodrigues over all joints and the chain product
is a short sequence of 3 x 3 products, which keeps the XLA graph of an IK iteration small (fast to
compile inside ``while_loop``/``scan``, fast under ``vmap``). Tested against MuJoCo through the
solvers and against :func:`jaxtele.fk_jacobian` directly.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxtele.kinematics.chain import HINGE, Chain


def frames(chain: Chain, q):
    """World anchors (n, 3) and unit axes (n, 3) of every joint, site position (3,), rotation."""
    n = chain.n
    dtype = q.dtype
    hinge = np.array([t == HINGE for t in chain.joint_types])
    dq = q - jnp.asarray(chain.qpos0, dtype)
    ang = jnp.where(hinge, dq, 0.0)
    lin = jnp.where(hinge, 0.0, dq)
    a = jnp.asarray(chain.axis, dtype)                                   # (n, 3)
    c, s = jnp.cos(ang), jnp.sin(ang)
    z = jnp.zeros((n,), dtype)
    K = jnp.stack([jnp.stack([z, -a[:, 2], a[:, 1]], -1),
                   jnp.stack([a[:, 2], z, -a[:, 0]], -1),
                   jnp.stack([-a[:, 1], a[:, 0], z], -1)], -2)            # (n, 3, 3)
    eye = jnp.eye(3, dtype=dtype)[None]
    Rot = eye + s[:, None, None] * K + (1.0 - c)[:, None, None] * (K @ K)
    pre_rot = jnp.asarray(chain.pre_rot, dtype)
    pre_pos = jnp.asarray(chain.pre_pos, dtype)
    M = pre_rot[:n] @ Rot                                                 # (n, 3, 3)
    p = jnp.zeros((3,), dtype)
    R = jnp.eye(3, dtype=dtype)
    anchors, Rs = [], []
    for i in range(n):
        p = p + R @ pre_pos[i]
        if not hinge[i]:
            p = p + (R @ pre_rot[i] @ a[i]) * lin[i]
        anchors.append(p)
        R = R @ M[i]
        Rs.append(R)
    p = p + R @ pre_pos[n]
    R = R @ pre_rot[n]
    axes = jnp.einsum("nij,nj->ni", jnp.stack(Rs), a)                    # (n, 3) world axes
    return jnp.stack(anchors), axes, p, R


def fk_jac(chain: Chain, q):
    """``(p (3,), R (3, 3), J_lin (3, n), J_ang (3, n))`` of the chain's site, world frame."""
    anchors, axes, p, R = frames(chain, q)
    hinge = np.array([t == HINGE for t in chain.joint_types])
    hcol = jnp.asarray(hinge)[:, None]
    Jl = jnp.where(hcol, jnp.cross(axes, p[None, :] - anchors), axes).T
    Ja = jnp.where(hcol, axes, 0.0).T
    return p, R, Jl, Ja
