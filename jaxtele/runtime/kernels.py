"""The composed real-time ticks that ``jaxtele export`` serialises and ``jaxtele run`` calls.

Two kernels, each an ``init`` / ``tick`` pair of pure functions over flat dicts of arrays (flat
string keys keep the exported calling convention independent of Python classes)::

    avateering_init(params, q_robot (2,3))                 -> state
    avateering_tick(params, state, frame)                  -> (state, command, info)
        frame   = {"skeleton": (15,3) mm, "confidence": (15,), "contact": (2,)}
        command = {"q": (2,3) rad}                 # right, left arm (θ1 pitch, θ3 roll, θ5 elbow)
        info    = {"valid": (), "authority": (2,)}

    handover_init(params, q_robot (7,))                    -> state
    handover_tick(params, state, frame)                    -> (state, command, info)
        frame   = {"target": (3,) m world, "fresh": () 1.0 when a new measurement arrived}
        command = {"q": (7,) rad, "qdot": (7,) rad/s}
        info    = {"x_dmp": (3,), "w_g": (), "err_pos": (), "err_rot": ()}

The avateering tick is seed 1's pipeline: retarget the skeleton (NiTE joint set) to Darwin arm
angles, run the assistive agent (technique from the config) and its IK on both arms, clamp to the
joint limits. The handover tick is seed 2's: perception goal update ``g = hand + offset`` with a
filtered goal velocity ``ġ``, one step of the sigmoid-gated DMP eq. (7), the orientation strategy
of §III-D (follow the forearm, then slerp to the delivery orientation), the drift-corrected
set-points eqs. (8)-(9) and the prioritised IK eqs. (10)-(14), integrated at the control period.

``params`` are built from a validated tuned config by :func:`avateering_params` /
:func:`handover_params` (NamedTuple pytrees, traced leaves). For export the params are closed
over (baked into the artifact as constants): a bundle *is* the tuned kernel.

Where a sibling kernel module (``jaxtele.retarget``, ``jaxtele.arbitration``, ``jaxtele.dmp``,
``jaxtele.ik``) provides a piece, it is used; otherwise a minimal in-file fallback stands in and
:func:`implementation_report` says which (it is recorded in every bundle's ``config.json``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# ----------------------------------------------------------------------------- sibling modules
from jaxtele.dmp.handover import DMPState, handover_dmp
from jaxtele.dmp.handover import step as dmp_step
from jaxtele.dmp.orientation import handover_orientation
from jaxtele.ik.prioritized import handover_joint_velocity
from jaxtele.kinematics import fk, link_frames, load_chain, so3
from jaxtele.runtime._nite import NITE_JOINTS

try:  # pragma: no cover - depends on which modules have landed
    from jaxtele.retarget import body_pose as _body_pose
    from jaxtele.retarget import retarget as _retarget_impl
except ImportError:
    _retarget_impl = None
try:  # pragma: no cover
    from jaxtele.arbitration import AgentParams as _AgentParams
    from jaxtele.arbitration import Obs as _Obs
    from jaxtele.arbitration import agent_step as _agent_step
    from jaxtele.arbitration import default_agent_params as _default_agent_params
    from jaxtele.arbitration import init_agent_state as _init_agent_state
    from jaxtele.arbitration import plank_faces as _plank_faces
except ImportError:
    _agent_step = None

_REAL_AGENT = _retarget_impl is not None and _agent_step is not None


def implementation_report() -> dict[str, str]:
    """Which implementation each stage of the ticks uses (recorded in every bundle)."""
    return {"retarget": "jaxtele.retarget.retarget" if _REAL_AGENT else "fallback",
            "agent": "jaxtele.arbitration.agent_step" if _REAL_AGENT else "fallback (FREE blend)",
            "dmp": "jaxtele.dmp.step (eq. 7, RK4)",
            "orientation": "jaxtele.dmp.handover_orientation",
            "ik": "jaxtele.ik.handover_joint_velocity (eqs. 8-14)"}


# ----------------------------------------------------------------------------- params
class AvateeringParams(NamedTuple):
    """Baked parameters of the avateering tick."""

    q_lower: jax.Array  # shape=(2, 3), rad
    q_upper: jax.Array  # shape=(2, 3), rad
    dq_max: jax.Array  # shape=(2, 3), rad per sensor frame (velocity limit / sensor rate)
    dt: jax.Array  # shape=(), s, sensor period
    q_rest: jax.Array  # shape=(2, 3), rad
    agent: Any  # jaxtele.arbitration.AgentParams (or None with the fallback)
    faces: Any  # jaxtele.arbitration.Faces of the plank (or None)
    technique: str  # static


class HandoverParams(NamedTuple):
    """Baked parameters of the handover tick (seed 2 eqs. (4)-(14))."""

    dt: jax.Array  # shape=(), s, control period
    dmp: Any  # jaxtele.dmp.DMPParams, 3-D
    K_pos: jax.Array  # shape=(), 1/s, eq. (8)
    K_rot: jax.Array  # shape=(), 1/s, eq. (9)
    goal_offset: jax.Array  # shape=(3,), m
    R_delivery: jax.Array  # shape=(3, 3)
    vel_limit: jax.Array  # shape=(7,), rad/s
    lower: jax.Array  # shape=(7,), rad
    upper: jax.Array  # shape=(7,), rad


def _f32(x):
    return jnp.asarray(np.asarray(x, np.float32))


def avateering_params(cfg: dict) -> AvateeringParams:
    """Params of the avateering tick from a validated config (``validate_config`` output)."""
    av = cfg["avateering"]
    r, l = load_chain("darwin_right_arm"), load_chain("darwin_left_arm")
    lo = np.stack([np.asarray(r.lower), np.asarray(l.lower)])
    hi = np.stack([np.asarray(r.upper), np.asarray(l.upper)])
    vl = np.stack([np.asarray(r.vel_limit), np.asarray(l.vel_limit)])
    agent = faces = None
    if _REAL_AGENT:
        base = _default_agent_params(jnp.float32)._asdict()
        vals = {k: jnp.asarray(np.asarray(av["agent_params"].get(k, v), np.float32).reshape(np.shape(v)))
                for k, v in base.items()}
        agent = _AgentParams(**vals)
        sc = av["scene"]
        faces = _plank_faces(_f32(sc["plank_center_m"]), _f32(sc["plank_yaw_rad"]),
                             _f32(sc["plank_size_m"]))
        faces = jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), faces)
    return AvateeringParams(
        q_lower=_f32(lo), q_upper=_f32(hi), dq_max=_f32(vl / av["sensor_rate_hz"]),
        dt=_f32(1.0 / av["sensor_rate_hz"]), q_rest=_f32(av["q_rest_rad"]), agent=agent,
        faces=faces, technique=av["technique"])


def handover_params(cfg: dict) -> HandoverParams:
    """Params of the handover tick from a validated config."""
    ho = cfg["handover"]
    dm = ho["dmp"]
    n = int(dm["n_bases"])
    w = np.asarray(dm["weights"], np.float32).reshape(n, 3).T
    p = handover_dmp(3, n, K=dm["K"], D=dm["D"], alpha=dm["alpha"], tau=dm["tau"], mu=dm["mu"],
                     sigma=dm["sigma"], Kv=dm["Kv"], shape_gain=dm["shape_gain"], weights=w,
                     dtype=jnp.float32)
    ch = load_chain("lwr4")
    qw = np.asarray(ho["delivery_quat_wxyz"], float)
    R_del = np.asarray(so3.from_quat(jnp.asarray(qw / np.linalg.norm(qw))))
    return HandoverParams(
        dt=_f32(1.0 / ho["control_rate_hz"]), dmp=p, K_pos=_f32(ho["K_pos"]), K_rot=_f32(ho["K_rot"]),
        goal_offset=_f32(ho["goal_offset_m"]), R_delivery=_f32(R_del),
        vel_limit=_f32(np.minimum(ho["limits"]["vel_rad_s"], np.asarray(ch.vel_limit))),
        lower=_f32(ch.lower), upper=_f32(ch.upper))


# ----------------------------------------------------------------------------- avateering
_J = {name: i for i, name in enumerate(NITE_JOINTS)}


def _unit(v, eps=1e-9):
    n2 = jnp.sum(v * v)
    safe = jnp.where(n2 > eps, n2, 1.0)
    return jnp.where(n2 > eps, v / jnp.sqrt(safe), jnp.zeros_like(v))


def _fallback_retarget(skeleton, confidence, min_conf):
    """Skeleton (15,3) mm -> Darwin angles (2,3) and validity (minimal geometric retarget).

    User frame from the torso: up = neck - torso, left = l_shoulder - r_shoulder (orthogonalised),
    forward = left × up. For each arm, with ``u`` the upper-arm direction and ``f`` the forearm:
    θ1 = atan2(u_fwd, -u_up) (pitch, positive forward), θ3 = asin(u_out) (roll, positive
    abducts), θ5 = angle(u, f) (elbow flexion). Coordinates must be right-handed.
    """
    sk = skeleton.astype(jnp.float32) * 1e-3
    up = _unit(sk[_J["neck"]] - sk[_J["torso"]])
    left = sk[_J["left_shoulder"]] - sk[_J["right_shoulder"]]
    left = _unit(left - jnp.dot(left, up) * up)
    fwd = jnp.cross(left, up)
    qs = []
    for side, out_sign in (("right", -1.0), ("left", 1.0)):
        s, e, h = sk[_J[f"{side}_shoulder"]], sk[_J[f"{side}_elbow"]], sk[_J[f"{side}_hand"]]
        u = _unit(e - s)
        f = _unit(h - e)
        uf, uo, uu = jnp.dot(u, fwd), out_sign * jnp.dot(u, left), jnp.dot(u, up)
        th1 = jnp.arctan2(uf, -uu + 1e-9)
        th3 = jnp.arcsin(jnp.clip(uo, -1.0, 1.0))
        th5 = jnp.arccos(jnp.clip(jnp.dot(u, f), -1.0, 1.0))
        qs.append(jnp.stack([th1, th3, th5]))
    q = jnp.stack(qs)
    idx = [_J[n] for n in ("neck", "torso", "right_shoulder", "right_elbow", "right_hand",
                           "left_shoulder", "left_elbow", "left_hand")]
    conf_ok = jnp.all(confidence[jnp.asarray(idx)] >= min_conf)
    valid = conf_ok & jnp.all(jnp.isfinite(skeleton)) & jnp.all(jnp.isfinite(q))
    return jnp.where(valid, q, 0.0), valid


def avateering_init(params: AvateeringParams, q_robot) -> dict:
    """Initial avateering state at the robot's current arm angles ``q_robot`` (2,3)."""
    q = jnp.clip(jnp.asarray(q_robot, jnp.float32), params.q_lower, params.q_upper)
    st = {"q": q, "count": jnp.zeros((), jnp.int32)}
    if _REAL_AGENT:
        st["agent"] = dict(_init_agent_state(q)._asdict())
    return st


def avateering_tick(params: AvateeringParams, state: dict, frame: dict):
    """One sensor frame of assisted avateering (seed 1): retarget -> agent (+ IK) -> limits.

    Args:
      params: :class:`AvateeringParams` (static technique).
      state: ``{"q": (2,3) last command, "count": () int32, "agent": AgentState fields}``.
      frame: ``{"skeleton": (15,3) mm, "confidence": (15,), "contact": (2,) pad contacts}``.

    Returns ``(state, {"q": (2,3)}, info)`` with ``info = {"valid": (), "authority": (2,),
    "active": (2,), "locked": ()}``. The user's angles come from ``jaxtele.retarget.retarget``
    (and ``body_pose`` for the walking/turning gestures); the agent of the configured technique
    (``jaxtele.arbitration.agent_step``, hard gates) arbitrates them against the plank scene of
    the config, with the robot's angles taken as the last command (position servos). An invalid
    frame holds the last command. The output moves at most ``dq_max`` per frame (servo velocity
    limit) and stays inside the joint limits.
    """
    sk = jnp.asarray(frame["skeleton"], jnp.float32)
    conf = jnp.asarray(frame["confidence"], jnp.float32)
    contact = jnp.asarray(frame["contact"], jnp.float32)
    finite = jnp.all(jnp.isfinite(sk)) & jnp.all(jnp.isfinite(conf))
    sk0 = jnp.where(jnp.isfinite(sk), sk, 0.0)
    conf0 = jnp.where(jnp.isfinite(conf), conf, 0.0)
    q_prev = state["q"]
    new_state = {"count": state["count"] + 1}
    if _REAL_AGENT:
        q_user, valid = _retarget_impl(sk0, conf0)
        lean, yaw, _ = _body_pose(sk0, conf0)
        valid = valid & finite
        obs = _Obs(q_user=q_user.astype(jnp.float32), q_robot=q_prev, valid=valid,
                   faces=params.faces, contact=jnp.clip(jnp.where(jnp.isfinite(contact), contact, 0.0), 0.0, 1.0),
                   dt=params.dt,
                   lean_rad=lean.astype(jnp.float32), yaw_rad=yaw.astype(jnp.float32))
        ast = type(_init_agent_state(q_prev))(**state["agent"])
        ast, q_cmd, info = _agent_step(params.agent, params.technique, ast, obs, soft=False)
        new_state["agent"] = dict(ast._asdict())
        authority = info["authority"].astype(jnp.float32)
        active = info["active"].astype(jnp.float32)
        locked = info["locked"].astype(jnp.float32)
    else:
        q_cmd, valid = _fallback_retarget(sk0, conf0, jnp.float32(0.5))
        valid = valid & finite
        authority = active = jnp.zeros((2,), jnp.float32)
        locked = jnp.zeros((), jnp.float32)
    q_new = q_prev + jnp.clip(q_cmd - q_prev, -params.dq_max, params.dq_max)
    q_new = jnp.clip(q_new, params.q_lower, params.q_upper)
    q_new = jnp.where(valid & jnp.all(jnp.isfinite(q_new)), q_new, q_prev)
    new_state["q"] = q_new
    info = {"valid": valid.astype(jnp.float32), "authority": authority, "active": active,
            "locked": locked}
    return new_state, {"q": q_new}, info


# ----------------------------------------------------------------------------- handover
_LWR = load_chain("lwr4").astype(jnp.float32)
_FOREARM = 4  # frame of joint 5 (index 4): the end-effector "moves solidarily" with it early on


def handover_init(params: HandoverParams, q_robot) -> dict:
    """Initial handover state at joint positions ``q_robot`` (7,): DMP at rest at the ee."""
    q = jnp.clip(jnp.asarray(q_robot, jnp.float32), params.lower, params.upper)
    x0, R0 = fk(_LWR, q)
    _, Rs = link_frames(_LWR, q)
    z3 = jnp.zeros(3, jnp.float32)
    return {"q": q, "x": x0, "v": z3, "s": jnp.ones((), jnp.float32), "t": jnp.zeros((), jnp.float32),
            "x0": x0, "goal": x0, "goal_vel": z3, "t_meas": jnp.full((), -1.0, jnp.float32),
            "R_start": R0, "R_forearm0": Rs[_FOREARM]}


def handover_tick(params: HandoverParams, state: dict, frame: dict):
    """One 100 Hz control cycle of the robot-to-human handover (seed 2 §II-B, §III-D).

    1. Perception goal update: ``g = target + goal_offset``; on a fresh measurement ``ġ`` is the
       finite difference since the previous one, low-passed (factor 0.5); otherwise g, ġ hold.
    2. DMP eq. (7) with the gate eq. (6), one RK4 step (:func:`jaxtele.dmp.step`)::

           τ v̇ = (1 - w_g)(f_w(s) + x0 - x) + w_g [K (g - x) + K_v ġ] - D v,  τ ẋ = v,  τ ṡ = -α s

    3. Orientation (§III-D, :func:`jaxtele.dmp.handover_orientation`): rigid with the forearm
       (joint-5 frame) early, Bezier/slerp to ``R_delivery`` in the final approach.
    4. Drift-corrected set-points eqs. (8)-(9) and prioritised IK eqs. (10)-(14)
       (:func:`jaxtele.ik.handover_joint_velocity`) at the commanded joint position ``q``.
    5. ``q̇`` scaled uniformly into the velocity limits, integrated over ``dt``, ``q`` clamped to
       the joint limits.

    Args:
      state: dict from :func:`handover_init` (``q`` is overwritten by the runtime with the
        position actually commanded after jerk limiting).
      frame: ``{"target": (3,) m, "fresh": ()}``.

    Returns ``(state, {"q": (7,), "qdot": (7,)}, {"x_dmp", "w_g", "err_pos", "err_rot"})``.
    """
    p = params
    dt = p.dt
    tgt = jnp.asarray(frame["target"], jnp.float32)
    fresh = (jnp.asarray(frame["fresh"], jnp.float32) > 0.5) & jnp.all(jnp.isfinite(tgt))
    g_meas = jnp.where(fresh, tgt, 0.0) + p.goal_offset
    t = state["t"]
    had = state["t_meas"] >= 0.0
    dtm = jnp.maximum(t - state["t_meas"], dt)
    gv_raw = jnp.where(had, (g_meas - state["goal"]) / dtm, 0.0)
    goal_vel = jnp.where(fresh, 0.5 * state["goal_vel"] + 0.5 * gv_raw, state["goal_vel"])
    goal = jnp.where(fresh, g_meas, state["goal"])
    t_meas = jnp.where(fresh, t, state["t_meas"])

    ds = DMPState(x=state["x"], v=state["v"], s=state["s"], t=t, x0=state["x0"])
    ds = dmp_step(p.dmp, ds, goal, goal_vel, dt)
    w_g = 0.5 * (1.0 + jax.scipy.special.erf((ds.t / p.dmp.tau - p.dmp.mu)
                                            / (jnp.maximum(p.dmp.sigma, 1e-6) * math.sqrt(2.0))))
    x_dmp, v_dmp = ds.x, ds.v / p.dmp.tau

    q = state["q"]
    _, Rs = link_frames(_LWR, q)
    R_tgt, w_tgt = handover_orientation(state["R_start"], Rs[_FOREARM], p.R_delivery, ds.t, p.dmp,
                                        R_forearm0=state["R_forearm0"])
    qdot = handover_joint_velocity(_LWR, q, x_dmp, v_dmp, R_tgt, w_tgt, p.K_pos, p.K_rot)
    qdot = jnp.where(jnp.all(jnp.isfinite(qdot)), qdot, 0.0)
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(qdot) / p.vel_limit))
    qdot = qdot / scale
    q_new = jnp.clip(q + dt * qdot, p.lower, p.upper)
    qdot = (q_new - q) / dt
    x_rob, R_rob = fk(_LWR, q)
    new_state = {"q": q_new, "x": ds.x, "v": ds.v, "s": ds.s, "t": ds.t, "x0": ds.x0,
                 "goal": goal, "goal_vel": goal_vel, "t_meas": t_meas, "R_start": state["R_start"],
                 "R_forearm0": state["R_forearm0"]}
    info = {"x_dmp": x_dmp, "w_g": w_g, "err_pos": jnp.linalg.norm(x_dmp - x_rob),
            "err_rot": so3.angle_between(R_tgt, R_rob)}
    return new_state, {"q": q_new, "qdot": qdot}, info


# ----------------------------------------------------------------------------- kernel table
class KernelDef(NamedTuple):
    """A kernel ready for export: a closure over baked params and example inputs."""

    fn: Any  # callable(*args) -> pytree of arrays
    example_args: tuple  # example inputs (NumPy float32/int32), one per positional argument
    arg_names: tuple[str, ...]


def _np(tree):
    return jax.tree.map(lambda a: np.asarray(a), tree)


def kernel_defs(cfg: dict) -> dict[str, KernelDef]:
    """The four real-time kernels of a validated config, params baked in (closures)."""
    ap, hp = avateering_params(cfg), handover_params(cfg)
    q_av = np.asarray(cfg["avateering"]["q_rest_rad"], np.float32)
    q_ho = np.asarray(cfg["handover"]["q_rest_rad"], np.float32)
    av_init = lambda q: avateering_init(ap, q)
    ho_init = lambda q: handover_init(hp, q)
    s_av = _np(jax.jit(av_init)(q_av))
    s_ho = _np(jax.jit(ho_init)(q_ho))
    f_av = {"skeleton": np.zeros((15, 3), np.float32), "confidence": np.ones((15,), np.float32),
            "contact": np.zeros((2,), np.float32)}
    f_ho = {"target": np.zeros((3,), np.float32), "fresh": np.zeros((), np.float32)}
    return {
        "avateering_init": KernelDef(av_init, (q_av,), ("q_robot",)),
        "avateering_tick": KernelDef(lambda s, f: avateering_tick(ap, s, f), (s_av, f_av),
                                     ("state", "frame")),
        "handover_init": KernelDef(ho_init, (q_ho,), ("q_robot",)),
        "handover_tick": KernelDef(lambda s, f: handover_tick(hp, s, f), (s_ho, f_ho),
                                   ("state", "frame")),
    }
