"""The two Darwin arms as one batched chain, the eye-in-hand camera offset, and the agent's IK.

The right and left arm chains (``load_chain("darwin_right_arm"/"darwin_left_arm")``) have the same
topology; their leaves are stacked along a leading axis of size 2 (index 0 = right, 1 = left) so
one ``vmap`` evaluates both arms.

IK (seed 1 §IV-A): a fixed number of damped-least-squares iterations, unrolled (no
``while_loop``: a constant cost per tick, reverse-differentiable for fitting). A traced float joint
mask ``m`` (1 = solved by IK, 0 = held at the seed) lets one kernel serve the full-DOF agents and
the partial-DOF ones::

    e = p* - p(q),   J_m = J_lin diag(m),   Δq = J_m^T (J_m J_m^T + λ² I)^{-1} e,
    q <- clip(q + clip(Δq, ±max_step), lower, upper)

The position error after every iteration is returned so the caller can test convergence
"within a set amount of iterations" (the IK budget) with a traced budget.

The 2-DOF agent's CCD step (seed 1 §IV-D, [25]) is the closed-form optimal angle of the pitch
hinge: with joint-0 anchor ``a``, axis ``w``, end effector ``p`` and target ``t``, project
``r = p - a`` and ``s = t - a`` onto the plane ⟂ ``w``; the rotation that best aligns them is
``Δθ = atan2(w·(r⊥ × s⊥), r⊥·s⊥)``.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele.arbitration._gates import matmul, matvec, safe_atan2, safe_norm, vdot
from jaxtele.kinematics import Chain, load_chain
from jaxtele.kinematics.chain import _rotation

MAX_STEP_RAD = 0.5  # per-iteration joint step clamp of the DLS (rad)
UNROLL = True  # unrolled DLS iterations: a CPU while-loop costs ~3x the tick; compiles slower


@functools.lru_cache(maxsize=1)
def arm_pair() -> Chain:
    """The right (0) and left (1) Darwin arms as one Chain with leaves stacked on axis 0 (NumPy)."""
    cr, cl = load_chain("darwin_right_arm"), load_chain("darwin_left_arm")
    assert set(cr.joint_types) == {"hinge"} and cr.joint_types == cl.joint_types
    fields = ["pre_pos", "pre_rot", "axis", "qpos0", "lower", "upper", "vel_limit", "effort_limit"]
    return dataclasses.replace(cr, name="darwin_arm_pair",
                               **{f: np.stack([np.asarray(getattr(cr, f)),
                                               np.asarray(getattr(cl, f))]) for f in fields})


@functools.lru_cache(maxsize=1)
def camera_offsets() -> tuple[np.ndarray, np.ndarray]:
    """Camera site position (2, 3) and view axis (2, 3) in each arm's ee-site frame (from the MJCF).

    The camera ``eye_r``/``eye_l`` looks along the -z axis of its frame (MuJoCo convention).
    """
    import mujoco

    from jaxtele.robots import model_path

    m = mujoco.MjModel.from_xml_path(str(model_path("darwin")))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # camera frames are computed by mj_camlight
    offs, dirs = [], []
    for side in ("r", "l"):
        R_ee = d.site(f"ee_{side}").xmat.reshape(3, 3)
        p_ee = d.site(f"ee_{side}").xpos
        cam = d.camera(f"eye_{side}")
        offs.append(R_ee.T @ (cam.xpos - p_ee))
        dirs.append(R_ee.T @ (-cam.xmat.reshape(3, 3)[:, 2]))
    return np.stack(offs), np.stack(dirs)


def fk_jacobian(chain: Chain, q):
    """Site pose and geometric Jacobian of one all-hinge arm: ``(p (3,), R (3, 3), J (6, n))``.

    The same maths as :func:`jaxtele.kinematics.fk_jacobian` (MuJoCo conventions, world frame),
    written with fusible elementwise products for a low per-tick latency on CPU; cross-checked
    against MuJoCo C in the tests.
    """
    dtype = jnp.result_type(q, chain.pre_pos)
    q = jnp.asarray(q, dtype)
    p = jnp.zeros(3, dtype)
    R = jnp.eye(3, dtype=dtype)
    anchors, axes = [], []
    for i in range(len(chain.joint_types)):
        p = p + matvec(R, chain.pre_pos[i])
        R = matmul(R, chain.pre_rot[i])
        a = chain.axis[i]
        anchors.append(p)
        axes.append(matvec(R, a))
        R = matmul(R, _rotation(a, q[i] - chain.qpos0[i]))
    p = p + matvec(R, chain.pre_pos[-1])
    R = matmul(R, chain.pre_rot[-1])
    lin = jnp.stack([jnp.cross(w, p - a) for w, a in zip(axes, anchors, strict=True)], axis=1)
    J = jnp.concatenate([lin, jnp.stack(axes, axis=1)], axis=0)
    return p, R, J


def fk(chain: Chain, q):
    """``(p (3,), R (3, 3))`` of one arm (see :func:`fk_jacobian`)."""
    p, R, _ = fk_jacobian(chain, q)
    return p, R


def limits(dtype=None):
    """(lower (2, 3), upper (2, 3)) joint limits of the two arms."""
    c = arm_pair()
    return jnp.asarray(c.lower, dtype), jnp.asarray(c.upper, dtype)


def _pair(dtype):
    """The arm pair with leaves cast to ``dtype`` (explicit: NumPy float64 leaves captured under a
    toggled ``jax_enable_x64`` could otherwise leak float64 constants into float32 programs)."""
    c = arm_pair()
    return dataclasses.replace(c, **{f: jnp.asarray(getattr(c, f), dtype) for f in (
        "pre_pos", "pre_rot", "axis", "qpos0", "lower", "upper", "vel_limit", "effort_limit")})


def arms_fk_jacobian(q):
    """``(p (2, 3), R (2, 3, 3), J (2, 6, 3))`` of both ee sites at ``q`` (2, 3)."""
    return jax.vmap(fk_jacobian)(_pair(q.dtype), q)


def arms_fk(q):
    """``p (2, 3)`` of both ee sites."""
    return jax.vmap(lambda c, qq: fk(c, qq)[0])(_pair(q.dtype), q)


def camera_rays(p_ee, R_ee):
    """Camera origins (2, 3) and unit view directions (2, 3) from the ee poses."""
    off, dirs = camera_offsets()
    off = jnp.asarray(off, p_ee.dtype)
    dirs = jnp.asarray(dirs, p_ee.dtype)
    return p_ee + matvec(R_ee, off), matvec(R_ee, dirs)


def _solve3(A, b):
    """Solve the 3x3 system A x = b by the adjugate (A symmetric positive definite here)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    adj = jnp.stack([jnp.stack([c00, c10, c20]), jnp.stack([c01, c11, c21]),
                     jnp.stack([c02, c12, c22])])
    return matvec(adj, b) / det


def dls_fixed(chain: Chain, q0, target, mask, damping_m, iters: int, normal=None, w_plane=0.0):
    """Fixed-iteration masked position DLS for one arm.

    With ``w_plane = 1`` only the error component in the plane ⟂ ``normal`` is solved
    (``W = I - w n nᵀ`` applied to the error and the Jacobian): the partial-DOF agents leave the
    lateral coordinate, set by the user's roll, to the user.

    Args:
      chain: one arm's Chain (3 joints); q0: (3,) seed; target: (3,) world point;
      mask: (3,) float, 1 = solved, 0 = held; damping_m: () λ (m); iters: static count;
      normal: (3,) unit plane normal (None: full 3-D error); w_plane: () weight in [0, 1].

    Returns:
      ``(q (3,), errs (iters + 1,))``: the solution and the position error (m) after 0..iters
      iterations.
    """
    eye = jnp.eye(3, dtype=q0.dtype)
    if normal is None:
        W = eye
    else:
        W = eye - w_plane * (normal[:, None] * normal[None, :])

    def body(q, _):
        p, _, J = fk_jacobian(chain, q)
        e = matvec(W, target - p)
        Jm = matmul(W, J[:3]) * mask[None, :]
        A = matmul(Jm, Jm.T) + (damping_m * damping_m) * eye
        dq = matvec(Jm.T, _solve3(A, e))
        q = jnp.clip(q + jnp.clip(dq, -MAX_STEP_RAD, MAX_STEP_RAD), chain.lower, chain.upper)
        return q, safe_norm(e)

    q, errs = jax.lax.scan(body, q0, None, length=iters, unroll=UNROLL)
    err_end = safe_norm(matvec(W, target - fk(chain, q)[0]))
    return q, jnp.concatenate([errs, err_end[None]])


def ccd_pitch(chain: Chain, q, target):
    """One CCD step on joint 0 (shoulder pitch): closed-form best θ1 for the other joints fixed.

    Returns the updated ``q`` (3,) (θ1 clamped to its limits).
    """
    p = fk(chain, q)[0]
    a = chain.pre_pos[0]
    w = matvec(jnp.asarray(chain.pre_rot[0]), jnp.asarray(chain.axis[0]))
    r = p - a
    s = target - a
    r_p = r - vdot(r, w) * w
    s_p = s - vdot(s, w) * w
    dth = safe_atan2(vdot(w, jnp.cross(r_p, s_p)), vdot(r_p, s_p))
    th = jnp.clip(q[0] + dth, chain.lower[0], chain.upper[0])
    return jnp.concatenate([th[None], q[1:]])


def arms_dls(q0, target, mask, damping_m, iters: int, normal, w_plane):
    """:func:`dls_fixed` on both arms: q0, target, mask, normal (2, 3), w_plane (2,) ->
    (q (2, 3), errs (2, iters+1))."""
    return jax.vmap(dls_fixed, in_axes=(0, 0, 0, 0, None, None, 0, 0))(
        _pair(q0.dtype), q0, target, mask, damping_m, iters, normal, w_plane)


def arms_ccd(q, target):
    """:func:`ccd_pitch` on both arms."""
    return jax.vmap(ccd_pitch)(_pair(q.dtype), q, target)


def interp_errs(errs, budget):
    """Error after a (fractional, traced) number of iterations: linear interpolation of ``errs``."""
    n = errs.shape[-1] - 1
    b = jnp.clip(budget, 0.0, float(n))
    k = jnp.clip(jnp.floor(b), 0, n - 1)
    frac = b - k
    ki = k.astype(jnp.int32)
    lo = jnp.take_along_axis(errs, jnp.broadcast_to(ki, errs.shape[:-1])[..., None], axis=-1)[..., 0]
    hi = jnp.take_along_axis(errs, jnp.broadcast_to(ki + 1, errs.shape[:-1])[..., None],
                             axis=-1)[..., 0]
    return lo + frac * (hi - lo)
