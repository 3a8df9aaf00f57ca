"""Prioritised task Jacobians with drift correction (seed 2 §III-D, eqs. (8)–(14)).

Drift-corrected set-points (the tasks are resolved to joint *velocities*, so each set-point adds a
proportional pull back onto the reference)::

    v_des = v_dmp + K_pos (x_dmp - x_rob)                               (8)
    ω_des = ω_tgt + K_rot diff(R_tgt, R_rob)                            (9)

``diff`` has KDL's semantics: the world angular velocity that rotates ``R_rob`` onto ``R_tgt`` in
one second, i.e. the SO(3) log ``log(R_tgt R_robᵀ)`` (:func:`jaxtele.kinematics.so3.diff`).

Two-level prioritised resolution, linear task first (10)–(14)::

    [v; ω] = [J_lin; J_rot] q̇                                          (10)
    q̇_lin = J_lin⁺ v_des                                               (11)
    q̇_rot = (J_rot P_lin)⁺ (ω_des - J_rot q̇_lin)                       (12)
    P_lin = I - J_lin⁺ J_lin                                            (13)
    q̇_rob = q̇_lin + q̇_rot                                              (14)

**Pseudo-inverse near singularities.** Every ``⁺`` is the damped pseudo-inverse
``Aᵀ(AAᵀ + λ²I)⁻¹`` with λ from the σ_min rule of :func:`jaxtele.ik.sigma_damping` (zero — the
exact Moore-Penrose inverse — while σ_min ≥ ``eps`` = 0.04, rising to ``lambda_max`` = 0.04 at an
exact singularity), so the output stays bounded (≤ |task| / (2 λ_max) per task) through singular
configurations; pass ``damping=λ`` for a fixed damping instead.

:func:`task_stack` is the same recursion for any number of tasks (Siciliano & Slotine 1991,
Baerlocher & Boulic 2004)::

    q̇_0 = 0, P_0 = I
    q̇_k = q̇_{k-1} + (J_k P_{k-1})⁺ (ẋ_k - J_k q̇_{k-1})
    P_k = P_{k-1} - (J_k P_{k-1})⁺ (J_k P_{k-1})

which for the two tasks (J_lin, v_des), (J_rot, ω_des) is exactly (11)–(14).
"""

from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp

from jaxtele._validate import check_finite, check_shape
from jaxtele.errors import RangeError, ShapeError
from jaxtele.ik.linalg import LAMBDA_MAX, SIGMA_EPS, adaptive_pinv, damped_pinv
from jaxtele.kinematics import so3


def _pinv(A, damping, eps, lambda_max):
    if damping is None:
        return adaptive_pinv(A, eps, lambda_max)[0]
    return damped_pinv(A, damping)


def _task_stack(tasks, n, dtype, damping, eps, lambda_max):
    qd = jnp.zeros((n,), dtype)
    P = jnp.eye(n, dtype=dtype)
    for J, xd in tasks:
        JP = J @ P
        JPp = _pinv(JP, damping, eps, lambda_max)
        qd = qd + JPp @ (xd - J @ qd)
        P = P - JPp @ JP
    return qd


def task_stack(tasks: Sequence[tuple], damping=None, eps=SIGMA_EPS, lambda_max=LAMBDA_MAX):
    """Joint velocity (n,) resolving a strict priority stack of velocity tasks.

    Args:
      tasks: sequence of ``(J_k (m_k, n), xdot_k (m_k,))``, highest priority first. Any depth;
        the structure (count and row sizes) is static.
      damping: None = σ_min-adaptive damping per level (default); a scalar λ = fixed damping.
      eps, lambda_max: constants of the adaptive rule (:func:`jaxtele.ik.sigma_damping`).

    A lower task never changes the velocity of a higher one that the higher level can achieve:
    ``J_j q̇`` is unaffected by levels ``k > j`` (exactly, away from singularities).
    """
    if not tasks:
        raise RangeError("task_stack needs at least one task")
    n = None
    for k, (J, xd) in enumerate(tasks):
        if len(jnp.shape(J)) != 2:
            raise ShapeError(f"task {k}: J must be 2-D (m, n), got shape {jnp.shape(J)}")
        m, nk = jnp.shape(J)
        n = nk if n is None else n
        if nk != n:
            raise ShapeError(f"task {k}: J has {nk} columns, expected {n}")
        check_shape(f"task {k} xdot", xd, (m,))
        check_finite(f"task {k} J", J)
        check_finite(f"task {k} xdot", xd)
    dtype = jnp.result_type(*[J for J, _ in tasks], *[x for _, x in tasks], float)
    tasks = [(jnp.asarray(J, dtype), jnp.asarray(x, dtype)) for J, x in tasks]
    return _task_stack(tasks, n, dtype, damping, eps, lambda_max)


def prioritized_ik(J_lin, J_rot, v_des, w_des, damping=None, eps=SIGMA_EPS,
                   lambda_max=LAMBDA_MAX):
    """Seed 2 eqs. (11)–(14): q̇ (n,) tracking ``v_des`` first, ``w_des`` in its null space.

    Args:
      J_lin: (3, n) linear rows of the geometric Jacobian (eq. (10)).
      J_rot: (3, n) angular rows.
      v_des: (3,) desired linear velocity (eq. (8)), m/s.
      w_des: (3,) desired angular velocity (eq. (9)), rad/s.
      damping: None = σ_min-adaptive (exact pseudo-inverse away from singularities), or λ.

    >>> import jaxtele as jt, numpy as np
    >>> chain = jt.load_chain("lwr4")
    >>> J = np.asarray(jt.jacobian(chain, np.full(7, 0.3)))
    >>> qd = jt.prioritized_ik(J[:3], J[3:], np.array([0.1, 0.0, 0.0]), np.zeros(3))
    >>> np.allclose(J[:3] @ np.asarray(qd), [0.1, 0.0, 0.0], atol=1e-5)
    True
    """
    if len(jnp.shape(J_lin)) != 2 or jnp.shape(J_lin)[0] != 3:
        raise ShapeError(f"J_lin: expected shape (3, n), got {jnp.shape(J_lin)}")
    n = jnp.shape(J_lin)[1]
    check_shape("J_rot", J_rot, (3, n))
    check_shape("v_des", v_des, (3,))
    check_shape("w_des", w_des, (3,))
    return task_stack([(J_lin, v_des), (J_rot, w_des)], damping, eps, lambda_max)


def drift_corrected_setpoints(x_dmp, v_dmp, x_rob, R_tgt, w_tgt, R_rob, K_pos, K_rot):
    """Seed 2 eqs. (8)–(9): ``(v_des (3,), ω_des (3,))``.

    ``v_des = v_dmp + K_pos (x_dmp - x_rob)``; ``ω_des = ω_tgt + K_rot diff(R_tgt, R_rob)`` with
    ``diff`` the KDL rotation difference (world angular velocity rotating R_rob onto R_tgt in 1 s).
    ``K_pos``, ``K_rot`` are scalar gains (1/s) or (3,) per-axis gains.
    """
    for name, v in (("x_dmp", x_dmp), ("v_dmp", v_dmp), ("x_rob", x_rob), ("w_tgt", w_tgt)):
        check_shape(name, v, (3,))
    check_shape("R_tgt", R_tgt, (3, 3))
    check_shape("R_rob", R_rob, (3, 3))
    for name, K in (("K_pos", K_pos), ("K_rot", K_rot)):
        if jnp.ndim(K) not in (0, 1) or (jnp.ndim(K) == 1 and jnp.shape(K) != (3,)):
            raise ShapeError(f"{name}: expected a scalar or shape (3,), got {jnp.shape(K)}")
    dtype = jnp.result_type(x_dmp, v_dmp, x_rob, R_tgt, w_tgt, R_rob, float)
    a = lambda v: jnp.asarray(v, dtype)
    v_des = a(v_dmp) + a(K_pos) * (a(x_dmp) - a(x_rob))
    w_des = a(w_tgt) + a(K_rot) * so3.diff(a(R_tgt), a(R_rob))
    return v_des, w_des


def handover_joint_velocity(chain, q, x_dmp, v_dmp, R_tgt, w_tgt, K_pos, K_rot, damping=None):
    """One control tick of seed 2 §III-D: FK, drift correction (8)–(9), prioritised IK (10)–(14).

    Returns q̇ (n,) for the chain at q. Pure; jit/vmap/grad-able.
    """
    from jaxtele.ik._fk import fk_jac

    dtype = jnp.result_type(q, chain.pre_pos, float)
    p, R, J_lin, J_rot = fk_jac(chain, jnp.asarray(q, dtype))
    v_des, w_des = drift_corrected_setpoints(x_dmp, v_dmp, p, R_tgt, w_tgt, R, K_pos, K_rot)
    return prioritized_ik(J_lin, J_rot, v_des, w_des, damping=damping)


__all__ = ["drift_corrected_setpoints", "handover_joint_velocity", "prioritized_ik", "task_stack"]
