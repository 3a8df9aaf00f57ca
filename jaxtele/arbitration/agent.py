"""The assistive avateering agent of seed 1 (§III, §IV): one tick, five techniques, hard and soft.

``agent_step(params, technique, state, obs, soft=False, mirror=False)`` maps one control tick's
observation to the arm command for both Darwin arms (index 0 = right, 1 = left). Angles in rad,
positions in the torso/world frame in metres (see :mod:`jaxtele.arbitration.geometry`).

**Per arm, per tick** (the comparisons are :func:`~jaxtele.arbitration._gates.gate`s: steps when
``soft=False``, sigmoids with the ``temp_*`` temperatures when ``soft=True``):

1. *Tracking check.* If ``obs.valid`` is 0 or any input is non-finite, the last command is held,
   ``held_frames`` is incremented and no other state changes (the measured robot angles are still
   recorded). No NaN ever reaches ``q_cmd``.
2. *Kinematics* at the measured ``q_robot``: ee position/rotation, geometric Jacobian, ee linear
   velocity ``v = J_lin q̇`` with ``q̇ = (q_robot - q_robot_prev) / dt``, the eye-in-hand camera ray.
3. *Target acquisition (Axiom 1)*: the camera ray against ``obs.faces``; the closest hit is the
   potential goal. While the arm is free (not active) every hit replaces the goal; the last one is
   kept; an active arm's goal is frozen.
4. *Gates*: locality (radius + planes Y, Z, face; Fig. 1) and, for ``NO_DOF_JIT``, the JIT field
   (Fig. 2). Activation needs ``armed · locality · ik_ok`` (· JIT); it is decided on tick k and the
   agent takes control of the command from tick k + 1 ("at the next time-step").
5. *Agent command* per technique (the agent's joints move toward their solution by at most
   ``interp_rate_rad_s · dt`` per tick: an interpolated, rate-limited path):

   * ``FREE``: control; ``q_cmd = q_user`` (acquisition and gates still reported in ``info``).
   * ``NO_DOF`` / ``NO_DOF_JIT``: all three joints by DLS to the grasp point; the user has no input
     until contact. If the DLS error after ``ik_budget_iters`` iterations exceeds ``ik_tol_m`` the
     agent does not activate (user input is used).
   * ``ONE_DOF``: the user keeps θ3 (roll), which sets the distance to the face; the agent sets
     θ1, θ5 by masked DLS on the in-plane error (the goal's coordinates on the face); leaving the
     locality (e.g. rolling away) before contact deactivates it.
   * ``TWO_DOF``: the user keeps θ3, θ5; the agent adjusts θ1 frame by frame with the closed-form
     CCD step (the object plane constrains the lateral coordinate, which θ1 does not change);
     leaving the locality before contact deactivates it.
6. *After contact (Axiom 4)*: contact while active marks the arm *touched*; the agent then drives
   all joints to hold the pad on its grasp point (``goal - squeeze_m · n``). When both arms are
   touched the grasp is *locked*: the grasp targets follow the common-mode displacement of the
   user's commanded hand positions since the lock — per component the motion both hands agree on,
   ``minmod(d_r, d_l) = ½(sign d_r + sign d_l) min(|d_r|, |d_l|)`` — minus its component along the
   squeeze axis (pad to pad). The user lifts and carries the plank; drift of one hand, or drift
   that would open or slide the grasp, is rejected.
7. *Release*: the release gesture (:func:`jaxtele.retarget.gestures`: both user arms abducted
   beyond ``release_roll_rad`` for ``release_hold_s``) unlocks; the arms then recalibrate to user
   space with the rate-limited blend ``q_cmd = (1 - r) q_user + r q_hold``, ``r`` falling by
   ``recal_rate_1_s · dt`` per tick from 1 (Fig. 4). The same blend follows a 1-/2-DOF deactivation.
   After a release the arm is disarmed until the recalibration has finished and its end effector
   is out of the locality (the agent does not grab the plank again as the arms open).
8. *Authority*: ``a = active + (1 - active) r``; ``q_cmd = q_user + active (q_agent - q_user) +
   (1 - active) r (q_hold - q_user)`` (policy blending, DESIGN.md). In soft mode every flag is a
   number in [0, 1] and the same formulas apply (products = AND, ``a + (1 - a) b`` = OR), so the
   soft kernel reduces exactly to the hard one when the gates saturate.
9. *Base command* from the walking/turning gestures (lean, torso yaw) and *discreetness metrics*
   (``path_dev_m``, ``qdot_jump_rad_s``, ``agent_time_s``) are returned in ``info``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_shape
from jaxtele.arbitration import _arms
from jaxtele.arbitration._gates import (
    gate,
    matvec,
    rate_limit,
    safe_norm,
    soft_or,
    vdot,
)
from jaxtele.arbitration.geometry import Faces, jit_gate, jit_terms, locality, ray_faces
from jaxtele.errors import UnknownNameError

TECHNIQUES = ("FREE", "NO_DOF", "NO_DOF_JIT", "ONE_DOF", "TWO_DOF")
IK_ITERS = 6  # static DLS iteration count per tick (the traced budget ik_budget_iters <= this)



def technique_id(name) -> int:
    """Index of a technique name in :data:`TECHNIQUES` (an int in range is returned unchanged).

    >>> technique_id("ONE_DOF")
    3
    """
    if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
        if 0 <= int(name) < len(TECHNIQUES):
            return int(name)
        raise UnknownNameError(f"technique index {name} out of range 0..{len(TECHNIQUES) - 1}")
    if isinstance(name, str) and name.upper() in TECHNIQUES:
        return TECHNIQUES.index(name.upper())
    raise UnknownNameError(f"unknown technique {name!r}; expected one of {', '.join(TECHNIQUES)}")


def _technique_name(technique) -> str:
    return TECHNIQUES[technique_id(technique)]


class TechniqueFlags(NamedTuple):
    """What distinguishes the techniques, as numbers (static NumPy or traced via an index).

    agent_mask (3,): joints (θ1, θ3, θ5) the agent commands before contact; jit (): the JIT gate
    is required; leave_deact (): leaving the locality before contact deactivates; ccd (): the
    pitch is set by the CCD step instead of DLS; assist (): the agent may activate at all;
    in_plane (): before contact the IK solves only the in-plane error (the user's roll sets the
    distance to the face: 1-/2-DOF).
    """

    agent_mask: jax.Array  # shape=(3,)
    jit: jax.Array         # shape=()
    leave_deact: jax.Array  # shape=()
    ccd: jax.Array         # shape=()
    assist: jax.Array      # shape=()
    in_plane: jax.Array    # shape=()


_FLAG_TABLE = {  # technique: (agent_mask, jit, leave_deact, ccd, assist, in_plane)
    "FREE": ((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0),
    "NO_DOF": ((1.0, 1.0, 1.0), 0.0, 0.0, 0.0, 1.0, 0.0),
    "NO_DOF_JIT": ((1.0, 1.0, 1.0), 1.0, 0.0, 0.0, 1.0, 0.0),
    "ONE_DOF": ((1.0, 0.0, 1.0), 0.0, 1.0, 0.0, 1.0, 1.0),
    "TWO_DOF": ((1.0, 0.0, 0.0), 0.0, 1.0, 1.0, 1.0, 1.0),
}


def technique_flags(technique) -> TechniqueFlags:
    """Flags of a technique given by name / int (NumPy constants) or a traced int index."""
    if isinstance(technique, (str, int, np.integer)):
        row = _FLAG_TABLE[_technique_name(technique)]
        return TechniqueFlags(np.asarray(row[0]), *(np.asarray(v) for v in row[1:]))
    idx = jnp.asarray(technique, jnp.int32)
    cols = list(zip(*(_FLAG_TABLE[n] for n in TECHNIQUES), strict=True))
    return TechniqueFlags(*(jnp.asarray(np.asarray(c, np.float64))[idx] for c in cols))


class AgentParams(NamedTuple):
    """Every threshold, rate and temperature of the agent (each a traced scalar leaf).

    Units are in the names (SI otherwise). ``default_agent_params()`` documents the defaults.
    """

    # Acquisition (Axiom 1) and locality (Fig. 1)
    radius_m: jax.Array              # shape=(), locality radius around the goal, m
    plane_margin_y_m: jax.Array      # shape=(), tolerance behind plane Y, m
    plane_margin_z_m: jax.Array      # shape=(), tolerance behind plane Z, m
    front_margin_m: jax.Array        # shape=(), tolerance behind the goal face itself, m
    ray_length_m: jax.Array          # shape=(), length of the acquisition ray segment, m
    ray_margin_m: jax.Array          # shape=(), a ray may pass this far from the face, m
    ray_max_cos: jax.Array           # shape=(), face must satisfy d·n <= this (faces the camera)
    goal_inset_m: jax.Array          # shape=(), goal clamped this far inside the face edges, m
    squeeze_m: jax.Array             # shape=(), grasp target this far into the face (squeeze), m
    # Just-in-time field (Fig. 2, Axiom 2)
    field_base_m_s: jax.Array        # shape=(), field length at the surface, m/s
    field_growth_1_s: jax.Array      # shape=(), field length growth per metre of distance, 1/s
    dot_threshold: jax.Array         # shape=(), v·f / |f|^2 must reach this (dimensionless)
    alpha_rad: jax.Array             # shape=(), max approach angle to the face normal, rad
    speed_threshold_m_s: jax.Array   # shape=(), min end-effector speed, m/s
    # Release gesture (Axiom 4, Fig. 4) and walking / turning gestures
    release_roll_rad: jax.Array      # shape=(), both user arms abducted beyond this roll, rad
    release_hold_s: jax.Array        # shape=(), ... for this long, s
    walk_lean_rad: jax.Array         # shape=(), lean dead zone, rad
    walk_gain_m_s_rad: jax.Array     # shape=(), forward speed per rad of lean beyond it, m/s/rad
    walk_max_m_s: jax.Array          # shape=(), forward speed limit, m/s
    turn_yaw_rad: jax.Array          # shape=(), torso-yaw dead zone, rad
    turn_gain_1_s: jax.Array         # shape=(), yaw rate per rad of torso yaw beyond it, 1/s
    turn_max_rad_s: jax.Array        # shape=(), yaw-rate limit, rad/s
    # Motion
    interp_rate_rad_s: jax.Array     # shape=(), agent joint interpolation rate limit, rad/s
    recal_rate_1_s: jax.Array        # shape=(), recalibration blend rate after release, 1/s
    # IK (seed 1 §IV-A: "if no valid solution is obtained after a set amount of iterations")
    ik_budget_iters: jax.Array       # shape=(), iteration budget (float, <= IK_ITERS)
    ik_tol_m: jax.Array              # shape=(), position error accepted as converged, m
    ik_damping_m: jax.Array          # shape=(), DLS damping λ, m
    # Temperatures of the soft gates (soft=True only)
    temp_dist_m: jax.Array           # shape=(), distances / margins, m
    temp_cos: jax.Array              # shape=(), ray front-facing test (cosine)
    temp_dot: jax.Array              # shape=(), JIT dot ratio (dimensionless)
    temp_angle_rad: jax.Array        # shape=(), angles (approach angle, release roll), rad
    temp_speed_m_s: jax.Array        # shape=(), speeds, m/s
    temp_time_s: jax.Array           # shape=(), gesture hold timer, s
    temp_contact: jax.Array          # shape=(), contact signal around 0.5 (dimensionless)


_DEFAULTS = dict(
    radius_m=0.06,             # a Darwin hand span (pad 5 cm): "close to the target"
    plane_margin_y_m=0.01, plane_margin_z_m=0.01, front_margin_m=0.01,
    ray_length_m=0.25,         # beyond Darwin's reach (0.21 m)
    ray_margin_m=0.03,         # forgiving: the forearm ray grazes a side face in a squeeze
    ray_max_cos=0.15,          # grazing views of a side face (forearm ~parallel) still count
    goal_inset_m=0.01, squeeze_m=0.004,
    field_base_m_s=0.05,       # 5 cm/s at the surface ...
    field_growth_1_s=1.5,      # ... 20 cm/s at 10 cm from it
    dot_threshold=1.0,         # approach speed at least the field length
    alpha_rad=0.6,             # ≈ 34° cone around the normal
    speed_threshold_m_s=0.03,
    release_roll_rad=0.9,      # ≈ 52°: both arms flung wide, far beyond grasp / transport poses
    release_hold_s=0.28,       # 0.3 s would tie with 9 ticks at 30 Hz (hard vs soft gate)
    walk_lean_rad=0.15, walk_gain_m_s_rad=0.4, walk_max_m_s=0.08,
    turn_yaw_rad=0.25, turn_gain_1_s=1.2, turn_max_rad_s=0.6,
    interp_rate_rad_s=2.0,     # 0.2 rad in 0.1 s: blends with a user's reach
    recal_rate_1_s=0.5,        # 2 s back to user space (Fig. 4 "slowly")
    ik_budget_iters=5.0, ik_tol_m=0.005, ik_damping_m=0.02,
    temp_dist_m=0.004, temp_cos=0.02, temp_dot=0.1, temp_angle_rad=0.05, temp_speed_m_s=0.005,
    temp_time_s=0.03, temp_contact=0.1,
)


def default_agent_params(dtype=None, **overrides) -> AgentParams:
    """Hand-set defaults (see the comments in ``_DEFAULTS``); keyword overrides by field name.

    >>> p = default_agent_params(radius_m=0.05)
    >>> float(p.radius_m), float(p.alpha_rad)
    (0.05, 0.6)
    """
    bad = set(overrides) - set(AgentParams._fields)
    if bad:
        raise UnknownNameError(f"unknown AgentParams field(s): {', '.join(sorted(bad))}")
    vals = {**_DEFAULTS, **overrides}
    dtype = dtype or jnp.result_type(float)
    return AgentParams(**{k: jnp.asarray(vals[k], dtype) for k in AgentParams._fields})


def scale_temperatures(params: AgentParams, factor) -> AgentParams:
    """Multiply every ``temp_*`` leaf by ``factor`` (``factor -> 0``: soft -> hard)."""
    return params._replace(**{k: getattr(params, k) * factor for k in AgentParams._fields
                              if k.startswith("temp_")})


class Obs(NamedTuple):
    """One control tick's observation (the simulator or the runtime fills it every tick).

    Attributes:
      q_user: (2, 3) retargeted user arm angles (θ1, θ3, θ5), rad, right/left, *both* user arms
        (with ``mirror=True`` the agent copies the right arm onto the left itself).
      q_robot: (2, 3) measured robot arm angles, rad.
      valid: () tracking OK (bool or 0/1).
      faces: :class:`Faces` of the object (plank), torso/world frame, m.
      contact: (2,) pad touching the object (0/1, or a contact probability).
      dt: () tick period, s.
      lean_rad: () user torso lean (forward > 0), rad, from :func:`jaxtele.retarget.body_pose`.
      yaw_rad: () user torso yaw (turned to the user's left > 0), rad.
    """

    q_user: jax.Array   # shape=(2, 3), float
    q_robot: jax.Array  # shape=(2, 3), float
    valid: jax.Array    # shape=(), bool
    faces: Faces
    contact: jax.Array  # shape=(2,), float
    dt: jax.Array       # shape=(), float
    lean_rad: jax.Array  # shape=(), float
    yaw_rad: jax.Array   # shape=(), float


def make_obs(q_user, q_robot, faces: Faces, contact=None, valid=True, dt=1.0 / 30.0, lean_rad=0.0,
             yaw_rad=0.0) -> Obs:
    """Build an :class:`Obs` with defaults (no contact, tracking valid, 30 Hz, upright user)."""
    q_user = jnp.asarray(q_user)
    dtype = jnp.result_type(q_user, float)
    contact = jnp.zeros((2,), dtype) if contact is None else jnp.asarray(contact, dtype)
    return Obs(q_user.astype(dtype), jnp.asarray(q_robot, dtype), jnp.asarray(valid, bool), faces,
               contact, jnp.asarray(dt, dtype), jnp.asarray(lean_rad, dtype),
               jnp.asarray(yaw_rad, dtype))


class AgentState(NamedTuple):
    """Agent memory between ticks (arm axis first: 0 = right, 1 = left). Flags are floats in [0, 1]."""

    q_cmd: jax.Array          # shape=(2, 3), last command, rad
    qdot_cmd: jax.Array       # shape=(2, 3), last command velocity, rad/s
    q_robot_prev: jax.Array   # shape=(2, 3), last measured robot angles, rad
    q_agent: jax.Array        # shape=(2, 3), the agent's interpolated command, rad
    q_sol: jax.Array          # shape=(2, 3), last IK / CCD solution (warm start), rad
    q_hold: jax.Array         # shape=(2, 3), command frozen at release / deactivation, rad
    goal: jax.Array           # shape=(2, 3), last acquired goal point, m
    goal_center: jax.Array    # shape=(2, 3), goal face centre, m
    goal_normal: jax.Array    # shape=(2, 3), goal face outward normal
    goal_u: jax.Array         # shape=(2, 3), goal face in-plane axis u
    goal_half_u: jax.Array    # shape=(2,), goal face half extent along u, m
    has_goal: jax.Array       # shape=(2,), a goal was acquired
    active: jax.Array         # shape=(2,), agent in control of the arm
    touched: jax.Array        # shape=(2,), contact made while active
    locked: jax.Array         # shape=(), grasp lock (both arms touched)
    armed: jax.Array          # shape=(2,), may activate (cleared by a release until locality is left)
    recal: jax.Array          # shape=(2,), recalibration blend weight r
    authority: jax.Array      # shape=(2,), last authority a
    p_lock: jax.Array         # shape=(2, 3), grasp targets at touch, m
    p_user_lock: jax.Array    # shape=(2, 3), user-commanded hand positions at lock, m
    gesture_timer_s: jax.Array  # shape=(), time the release gesture has been held, s
    agent_time_s: jax.Array   # shape=(2,), integrated authority (time under agent control), s
    held_frames: jax.Array    # shape=(), int32, ticks with tracking lost (command held)
    tick: jax.Array           # shape=(), int32


def init_agent_state(q_robot) -> AgentState:
    """Initial state with the command at the measured robot angles ``q_robot`` (2, 3)."""
    check_shape("q_robot", q_robot, (2, 3))
    q = jnp.asarray(q_robot)
    q = q.astype(jnp.result_type(q, float))
    z2, z23 = jnp.zeros((2,), q.dtype), jnp.zeros((2, 3), q.dtype)
    p = _arms.arms_fk(q)
    return AgentState(
        q_cmd=q, qdot_cmd=z23, q_robot_prev=q, q_agent=q, q_sol=q, q_hold=q, goal=p,
        goal_center=p, goal_normal=z23, goal_u=z23, goal_half_u=z2, has_goal=z2, active=z2,
        touched=z2, locked=jnp.zeros((), q.dtype), armed=jnp.ones((2,), q.dtype), recal=z2,
        authority=z2, p_lock=p, p_user_lock=p, gesture_timer_s=jnp.zeros((), q.dtype),
        agent_time_s=z2, held_frames=jnp.zeros((), jnp.int32), tick=jnp.zeros((), jnp.int32))


def _check_obs(obs: Obs):
    check_shape("obs.q_user", obs.q_user, (2, 3))
    check_shape("obs.q_robot", obs.q_robot, (2, 3))
    check_shape("obs.valid", obs.valid, ())
    check_shape("obs.contact", obs.contact, (2,))
    check_shape("obs.dt", obs.dt, ())
    check_shape("obs.faces.center", obs.faces.center, (None, 3))
    F = np.shape(obs.faces.center)[0]
    for k in ("normal", "u", "v"):
        check_shape(f"obs.faces.{k}", getattr(obs.faces, k), (F, 3))
    check_shape("obs.faces.half", obs.faces.half, (F, 2))


def agent_step(params: AgentParams, technique, state: AgentState, obs: Obs, soft: bool = False,
               mirror: bool = False, ik_iters: int = IK_ITERS):
    """One agent tick (seed 1 §III–IV) for both arms; see the module docstring for the maths.

    Args:
      params: :class:`AgentParams` (traced leaves).
      technique: static; a name in :data:`TECHNIQUES` or its index.
      state: :class:`AgentState`; obs: :class:`Obs`.
      soft: static; sigmoid gates (fitting) instead of steps (run time).
      mirror: static; the left arm mirrors the right arm's joint angles (the study's mode).
      ik_iters: static; DLS iterations computed per tick (the budget is ``params.ik_budget_iters``).

    Returns:
      ``(state, q_cmd (2, 3), info)``; ``info`` holds ``authority (2,)``, ``active (2,)``,
      ``touched (2,)``, ``locked ()``, ``released ()``, ``goal (2, 3)``, ``has_goal (2,)``,
      ``locality (2,)``, ``jit (2,)``, ``jit_ratio (2,)``, ``approach_angle_rad (2,)``,
      ``speed_m_s (2,)``, ``ik_ok (2,)``, ``ik_err_m (2,)``, ``release_gesture ()``,
      ``held_frames ()``, ``held ()``, ``base_cmd (2,)`` (forward m/s, yaw rad/s), ``p_ee (2, 3)``,
      ``path_dev_m (2,)``, ``qdot_jump_rad_s (2,)``, ``agent_time_s (2,)``.

    Jit with ``static_argnames=("technique", "soft", "mirror", "ik_iters")`` (or use
    :func:`make_agent_step`); vmap over params/state/obs.
    """
    name = _technique_name(technique)
    return _agent_core(params, technique_flags(name), state, obs, soft, mirror, ik_iters,
                       skip_ik=(name == "FREE"))


def agent_step_traced(params: AgentParams, technique_index, state: AgentState, obs: Obs,
                      soft: bool = False, mirror: bool = False, ik_iters: int = IK_ITERS):
    """:func:`agent_step` with the technique as a *traced* int32 index into :data:`TECHNIQUES`.

    One compiled program serves all five techniques (the technique switches are arithmetic
    flags, :class:`TechniqueFlags`); it computes every branch, so prefer :func:`agent_step` with a
    static technique at run time. Used to batch Monte Carlo studies over techniques with ``vmap``.
    """
    return _agent_core(params, technique_flags(technique_index), state, obs, soft, mirror,
                       ik_iters, skip_ik=False)


def _agent_core(params, flags, state, obs, soft, mirror, ik_iters, skip_ik):
    from jaxtele.retarget.gestures import gestures

    _check_obs(obs)
    P = params
    S = state
    dtype = S.q_cmd.dtype
    lower, upper = _arms.limits(dtype)

    # 1. tracking / finiteness check and sanitising (before any maths: NaN-safe gradients)
    fin_u = jnp.all(jnp.isfinite(obs.q_user))
    fin_r = jnp.all(jnp.isfinite(obs.q_robot))
    fin_f = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in obs.faces]))
    dt_ok = jnp.isfinite(obs.dt) & (obs.dt > 0)
    valid = (jnp.asarray(obs.valid, bool) & fin_u & fin_r & fin_f & dt_ok
             & jnp.isfinite(obs.lean_rad) & jnp.isfinite(obs.yaw_rad)
             & jnp.all(jnp.isfinite(obs.contact)))
    qu_raw = jnp.where(valid, obs.q_user, S.q_cmd).astype(dtype)
    qr = jnp.where(fin_r, obs.q_robot, S.q_robot_prev).astype(dtype)
    dt = jnp.where(dt_ok, obs.dt, 1.0 / 30.0).astype(dtype)
    faces = jax.tree.map(lambda x: jnp.where(fin_f, x, 0.0).astype(dtype), obs.faces)
    faces = faces._replace(half=jnp.where(fin_f, faces.half, -1.0))
    contact = jnp.where(valid, jnp.clip(obs.contact, 0.0, 1.0), 0.0).astype(dtype)
    lean = jnp.where(valid, obs.lean_rad, 0.0).astype(dtype)
    yaw = jnp.where(valid, obs.yaw_rad, 0.0).astype(dtype)

    qu = jnp.stack([qu_raw[0], qu_raw[0]]) if mirror else qu_raw
    qu = jnp.clip(qu, lower, upper)

    # 2. kinematics at the measured robot angles
    p_ee, R_ee, J = _arms.arms_fk_jacobian(qr)
    qdot_r = (qr - S.q_robot_prev) / dt
    v_ee = matvec(J[:, :3, :], qdot_r)
    cam_o, cam_d = _arms.camera_rays(p_ee, R_ee)

    # 3. target acquisition (Axiom 1); frozen while the arm is active
    hits = jax.vmap(ray_faces, in_axes=(0, 0, None, None, None))(cam_o, cam_d, faces, P, soft)
    upd = (1.0 - S.active) * hits.hit                       # (2,)
    mix = lambda old, new: old + upd.reshape(upd.shape + (1,) * (old.ndim - 1)) * (new - old)
    goal = mix(S.goal, hits.point)
    g_c, g_n, g_u = mix(S.goal_center, hits.center), mix(S.goal_normal, hits.normal), mix(
        S.goal_u, hits.u)
    g_hu = mix(S.goal_half_u, hits.half_u)
    has_goal = soft_or(S.has_goal, hits.hit)

    # 4. gates
    loc = has_goal * jax.vmap(locality, in_axes=(0, 0, 0, 0, 0, 0, None, None))(
        p_ee, goal, g_c, g_n, g_u, g_hu, P, soft)
    jit_ratio, jit_angle, speed = jax.vmap(jit_terms, in_axes=(0, 0, 0, 0, None))(
        p_ee, v_ee, g_c, g_n, P)
    jitg = jax.vmap(jit_gate, in_axes=(0, 0, 0, 0, None, None))(p_ee, v_ee, g_c, g_n, P, soft)

    # user-commanded hand positions (lock transport, discreetness)
    p_user = _arms.arms_fk(qu)
    gest, base_cmd = gestures(qu_raw, lean, yaw, P, soft=soft)

    ones2 = jnp.ones((2,), dtype)
    F = flags
    act, tch, lck = S.active, S.touched, S.locked
    tmask = jnp.asarray(F.agent_mask, dtype)[None, :]              # (1, 3)
    tch3 = tch[:, None]
    act3 = act[:, None]
    # targets: grasp point (goal pushed into the face) or the locked transport targets
    p_grasp = goal - P.squeeze_m * g_n
    d_user = p_user - S.p_user_lock                                 # (2, 3)
    disp = 0.5 * (jnp.sign(d_user[0]) + jnp.sign(d_user[1])) * jnp.minimum(
        jnp.abs(d_user[0]), jnp.abs(d_user[1]))                    # (3,) minmod common mode
    axis = S.p_lock[1] - S.p_lock[0]                                # squeeze axis (pad to pad)
    axis = axis / jnp.maximum(safe_norm(axis), 1e-6)
    disp = disp - vdot(disp, axis) * axis                           # drift along it rejected
    p_tgt = tch3 * (S.p_lock + lck * disp[None, :]) + (1.0 - tch3) * p_grasp
    # 5. IK toward the target: DLS (masked by technique; all joints once touched), CCD (2-DOF)
    if skip_ik:
        q_sol, ik_ok, ik_err = qu, ones2, jnp.zeros((2,), dtype)
    else:
        mask = tch3 + (1.0 - tch3) * tmask
        seed = act3 * S.q_sol + (1.0 - act3) * qr
        seed = mask * seed + (1.0 - mask) * qu
        w_plane = jnp.asarray(F.in_plane, dtype) * (1.0 - tch)
        q_dls, errs = _arms.arms_dls(seed, p_tgt, mask, P.ik_damping_m, ik_iters, g_n, w_plane)
        ik_err = _arms.interp_errs(errs, P.ik_budget_iters)
        ccd = jnp.asarray(F.ccd, dtype)
        ik_ok = ccd + (1.0 - ccd) * gate(P.ik_tol_m - ik_err, P.temp_dist_m, soft)  # CCD: no budget
        th1 = act[:, None] * S.q_sol[:, :1] + (1.0 - act[:, None]) * qr[:, :1]
        q_ccd = _arms.arms_ccd(jnp.concatenate([th1, qu[:, 1:]], axis=1), p_tgt)
        q_sol = ccd * (tch3 * q_dls + (1.0 - tch3) * q_ccd) + (1.0 - ccd) * q_dls

    # activation / deactivation (decided now, effective from the next tick)
    use_jit = jnp.asarray(F.jit, dtype)
    g_on = jnp.asarray(F.assist, dtype) * S.armed * loc * ik_ok * (use_jit * jitg + 1.0 - use_jit)
    on_ev = (1.0 - act) * g_on
    off_ev = jnp.asarray(F.leave_deact, dtype) * act * (1.0 - tch) * (1.0 - loc)
    c_gate = gate(contact - 0.5, P.temp_contact, soft)
    touch_ev = act * (1.0 - tch) * c_gate
    touched1 = tch + touch_ev
    lock_ev = (1.0 - lck) * touched1[0] * touched1[1]
    locked1 = lck + lock_ev
    timer_n = gest * (S.gesture_timer_s + dt)
    released = lck * gate(timer_n - P.release_hold_s, P.temp_time_s, soft)
    keep = 1.0 - released
    active_n = jnp.clip(act + on_ev - off_ev, 0.0, 1.0) * keep
    touched_n = touched1 * keep
    locked_n = locked1 * keep
    off_all = jnp.clip(off_ev + act * released, 0.0, 1.0)          # (2,)

    # agent command: rate-limited interpolation toward the solution, technique's joints only
    base = act3 * S.q_agent + (1.0 - act3) * S.q_cmd
    q_ag = rate_limit(base, q_sol, P.interp_rate_rad_s * dt)
    am = tch3 + (1.0 - tch3) * tmask
    q_agent_n = am * q_ag + (1.0 - am) * qu
    # command with the previous tick's authority (the agent acts from the next time-step)
    r3 = S.recal[:, None]
    q_c = qu + act3 * (q_agent_n - qu) + (1.0 - act3) * r3 * (S.q_hold - qu)
    q_c = jnp.clip(q_c, lower, upper)
    authority = act + (1.0 - act) * S.recal
    # recalibration after release / deactivation
    recal1 = jnp.maximum(S.recal - P.recal_rate_1_s * dt, 0.0)
    recal_n = recal1 + (1.0 - recal1) * off_all
    # re-armed once the end effector is out of the locality and the recalibration has finished
    rearm = (1.0 - loc) * gate(1e-3 - recal_n, P.temp_contact, soft)
    armed_n = (S.armed + (1.0 - S.armed) * rearm) * keep
    q_hold_n = S.q_hold + off_all[:, None] * (q_c - S.q_hold)
    p_lock_n = S.p_lock + touch_ev[:, None] * (p_grasp - S.p_lock)
    p_user_lock_n = S.p_user_lock + lock_ev * (p_user - S.p_user_lock)

    # discreetness metrics
    qdot_c = (q_c - S.q_cmd) / dt
    rise = jnp.clip(authority - S.authority, 0.0, 1.0)
    qdot_jump = safe_norm(qdot_c - S.qdot_cmd) * rise
    path_dev = safe_norm(p_ee - p_user)

    new = AgentState(
        q_cmd=q_c, qdot_cmd=qdot_c, q_robot_prev=qr, q_agent=q_agent_n, q_sol=q_sol,
        q_hold=q_hold_n, goal=goal, goal_center=g_c, goal_normal=g_n, goal_u=g_u, goal_half_u=g_hu,
        has_goal=has_goal, active=active_n, touched=touched_n, locked=locked_n, armed=armed_n,
        recal=recal_n, authority=authority, p_lock=p_lock_n, p_user_lock=p_user_lock_n,
        gesture_timer_s=timer_n, agent_time_s=S.agent_time_s + authority * dt,
        held_frames=S.held_frames, tick=S.tick + 1)
    # hold everything (but the robot measurement) when tracking is lost
    held_state = S._replace(q_robot_prev=qr, qdot_cmd=jnp.zeros_like(S.qdot_cmd),
                            held_frames=S.held_frames + 1, tick=S.tick + 1)
    out = jax.tree.map(lambda a, b: jnp.where(valid, a, b), new, held_state)
    q_out = out.q_cmd
    zero = lambda x: jnp.where(valid, x, jnp.zeros_like(x))
    info = {
        "authority": jnp.where(valid, authority, S.authority), "active": out.active,
        "touched": out.touched, "locked": out.locked, "released": zero(released),
        "goal": out.goal, "has_goal": out.has_goal, "locality": zero(loc), "jit": zero(jitg),
        "jit_ratio": zero(jit_ratio), "approach_angle_rad": zero(jit_angle),
        "speed_m_s": zero(speed), "ik_ok": zero(ik_ok), "ik_err_m": zero(ik_err),
        "release_gesture": zero(gest), "held_frames": out.held_frames,
        "held": jnp.logical_not(valid), "base_cmd": zero(base_cmd), "p_ee": p_ee,
        "path_dev_m": zero(path_dev), "qdot_jump_rad_s": zero(qdot_jump),
        "agent_time_s": out.agent_time_s,
    }
    return out, q_out, info


def make_agent_step(technique, soft: bool = False, mirror: bool = False, ik_iters: int = IK_ITERS):
    """A jitted ``step(params, state, obs) -> (state, q_cmd, info)`` for one technique.

    The technique and flags are baked in (static); new parameter, state and observation *values*
    never retrace.
    """
    name = _technique_name(technique)

    @jax.jit
    def step(params, state, obs):
        return agent_step(params, name, state, obs, soft=soft, mirror=mirror, ik_iters=ik_iters)

    return step


def rollout(params: AgentParams, technique, state: AgentState, obs_seq: Obs, soft: bool = False,
            mirror: bool = False, ik_iters: int = IK_ITERS):
    """Run :func:`agent_step` over a sequence (``lax.scan``): obs leaves have a leading time axis.

    ``technique`` is a static name / int, or a traced int32 index (:func:`agent_step_traced`).
    Returns ``(final_state, q_cmd (T, 2, 3), info with a leading T axis)``.
    """
    static = isinstance(technique, (str, int, np.integer))
    tech = _technique_name(technique) if static else technique

    def body(s, o):
        f = agent_step if static else agent_step_traced
        s2, q, info = f(params, tech, s, o, soft=soft, mirror=mirror, ik_iters=ik_iters)
        return s2, (q, info)

    s, (qs, infos) = jax.lax.scan(body, state, obs_seq)
    return s, qs, infos


def make_packed_step(technique, params: AgentParams, state: AgentState, obs: Obs,
                     soft: bool = False, mirror: bool = False, ik_iters: int = IK_ITERS):
    """A jitted real-time tick on flat vectors: fewest buffers crossing the jit boundary.

    On a CPU the per-leaf cost of moving ~60 small arrays in and out of a jitted call dominates
    the agent's arithmetic, so the runtime packs params, state and observation into one vector
    each (``jax.flatten_util.ravel_pytree`` on the given templates; shapes and dtypes are fixed).
    The step is compiled ahead of time here.

    Returns ``(step, pack, unpack)``: ``step(p_vec, s_vec, o_vec) -> (s_vec, q_cmd (2, 3), i_vec)``;
    ``pack(tree) -> vec`` for params / state / obs; ``unpack`` = dict of ``"params"``,
    ``"state"``, ``"obs"``, ``"info"`` -> vector-to-tree functions.
    """
    from jax.flatten_util import ravel_pytree

    name = _technique_name(technique)
    _, un_p = ravel_pytree(params)
    _, un_s = ravel_pytree(state)
    _, un_o = ravel_pytree(obs)
    info0 = jax.eval_shape(lambda p, s, o: agent_step(p, name, s, o, soft, mirror, ik_iters)[2],
                           params, state, obs)
    _, un_i = ravel_pytree(jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), info0))

    def step(p_vec, s_vec, o_vec):
        s2, q, info = agent_step(un_p(p_vec), name, un_s(s_vec), un_o(o_vec), soft=soft,
                                 mirror=mirror, ik_iters=ik_iters)
        return ravel_pytree(s2)[0], q, ravel_pytree(info)[0]

    pack = lambda tree: ravel_pytree(tree)[0]
    # compiled ahead of time (the first real-time tick pays no compile)
    compiled = jax.jit(step).lower(pack(params), pack(state), pack(obs)).compile()
    return compiled, pack, {"params": un_p, "state": un_s, "obs": un_o, "info": un_i}
