"""The composed real-time ticks that ``jaxtele export`` serialises and ``jaxtele run`` calls.

Two kernels, each an ``init`` / ``tick`` pair of pure functions over flat dicts of arrays (flat
string keys keep the exported calling convention independent of Python classes)::

    avateering_init(params, q_robot (2,3))                 -> state
    avateering_tick(params, state, frame)                  -> (state, command, info)
        frame   = {"skeleton": (15,3) mm, "confidence": (15,)}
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

from jaxtele.kinematics import fk, fk_jacobian, link_frames, load_chain, so3

# ----------------------------------------------------------------------------- sibling modules
from jaxtele.runtime._nite import NITE_JOINTS

try:  # pragma: no cover - depends on which modules have landed
    from jaxtele.retarget import retarget as _retarget_impl
except ImportError:
    _retarget_impl = None


def implementation_report() -> dict[str, str]:
    """Which implementation each stage of the ticks uses: ``"<module>"`` or ``"fallback"``."""
    return {"retarget": "jaxtele.retarget" if _retarget_impl is not None else "fallback",
            "agent": "fallback (FREE blend)",
            "dmp": "fallback (seed 2 eq. 7, semi-implicit Euler)",
            "ik": "fallback (DLS pseudo-inverse, eqs. 11-14)",
            "orientation": "fallback (forearm-follow then slerp)"}


# ----------------------------------------------------------------------------- params
class AvateeringParams(NamedTuple):
    """Baked parameters of the avateering tick."""

    q_lower: jax.Array  # shape=(2, 3), rad
    q_upper: jax.Array  # shape=(2, 3), rad
    dq_max: jax.Array  # shape=(2, 3), rad per sensor frame (velocity limit / sensor rate)
    min_confidence: jax.Array  # shape=(), confidence below which a joint is not trusted
    blend: jax.Array  # shape=(), fallback agent authority toward the rest pose (0 = FREE)
    q_rest: jax.Array  # shape=(2, 3), rad


class HandoverParams(NamedTuple):
    """Baked parameters of the handover tick (seed 2 eqs. (4)-(14))."""

    dt: jax.Array  # shape=(), s, control period
    K: jax.Array  # shape=(), goal attractor stiffness
    D: jax.Array  # shape=(), damping
    alpha: jax.Array  # shape=(), canonical-system decay
    tau: jax.Array  # shape=(), s, time scale
    mu: jax.Array  # shape=(), s, gate centre, eq. (6)
    sigma: jax.Array  # shape=(), s, gate width, eq. (6)
    Kv: jax.Array  # shape=(), goal-velocity feedback gain, eq. (7)
    shape_gain: jax.Array  # shape=()
    weights: jax.Array  # shape=(n_bases, 3), m
    centers: jax.Array  # shape=(n_bases,), basis centres in phase s
    widths: jax.Array  # shape=(n_bases,), basis widths h_i
    K_pos: jax.Array  # shape=(), 1/s, eq. (8)
    K_rot: jax.Array  # shape=(), 1/s, eq. (9)
    goal_offset: jax.Array  # shape=(3,), m
    R_delivery: jax.Array  # shape=(3, 3)
    orient_start: jax.Array  # shape=()
    vel_limit: jax.Array  # shape=(7,), rad/s
    lower: jax.Array  # shape=(7,), rad
    upper: jax.Array  # shape=(7,), rad
    damping: jax.Array  # shape=(), DLS damping of the pseudo-inverses


def _f32(x):
    return jnp.asarray(np.asarray(x, np.float32))


def avateering_params(cfg: dict) -> AvateeringParams:
    """Params of the avateering tick from a validated config (``validate_config`` output)."""
    av = cfg["avateering"]
    r, l = load_chain("darwin_right_arm"), load_chain("darwin_left_arm")
    lo = np.stack([np.asarray(r.lower), np.asarray(l.lower)])
    hi = np.stack([np.asarray(r.upper), np.asarray(l.upper)])
    vl = np.stack([np.asarray(r.vel_limit), np.asarray(l.vel_limit)])
    ap = av["agent_params"]
    return AvateeringParams(
        q_lower=_f32(lo), q_upper=_f32(hi), dq_max=_f32(vl / av["sensor_rate_hz"]),
        min_confidence=_f32(float(ap.get("min_confidence", 0.5))),
        blend=_f32(float(ap.get("blend", 0.0))), q_rest=_f32(av["q_rest_rad"]))


def handover_params(cfg: dict) -> HandoverParams:
    """Params of the handover tick from a validated config."""
    ho = cfg["handover"]
    dm = ho["dmp"]
    n = int(dm["n_bases"])
    # basis centres equally spaced in time, mapped to phase s = exp(-alpha t / tau) (t in [0, tau])
    c = np.exp(-dm["alpha"] * np.linspace(0.0, 1.0, n))
    dc = np.abs(np.diff(c, append=c[-1] * 0.5))
    h = 1.0 / np.maximum(dc, 1e-6) ** 2
    ch = load_chain("lwr4")
    qw = np.asarray(ho["delivery_quat_wxyz"], float)
    R_del = np.asarray(so3.from_quat(jnp.asarray(qw / np.linalg.norm(qw))))
    return HandoverParams(
        dt=_f32(1.0 / ho["control_rate_hz"]), K=_f32(dm["K"]), D=_f32(dm["D"]),
        alpha=_f32(dm["alpha"]), tau=_f32(dm["tau"]), mu=_f32(dm["mu"]), sigma=_f32(dm["sigma"]),
        Kv=_f32(dm["Kv"]), shape_gain=_f32(dm["shape_gain"]), weights=_f32(dm["weights"]),
        centers=_f32(c), widths=_f32(h), K_pos=_f32(ho["K_pos"]), K_rot=_f32(ho["K_rot"]),
        goal_offset=_f32(ho["goal_offset_m"]), R_delivery=_f32(R_del),
        orient_start=_f32(ho["orient_start"]),
        vel_limit=_f32(np.minimum(ho["limits"]["vel_rad_s"], np.asarray(ch.vel_limit))),
        lower=_f32(ch.lower), upper=_f32(ch.upper), damping=_f32(1e-3))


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


def avateering_init(params: AvateeringParams, q_robot) -> dict[str, jax.Array]:
    """Initial avateering state at the robot's current arm angles ``q_robot`` (2,3)."""
    q = jnp.clip(jnp.asarray(q_robot, jnp.float32), params.q_lower, params.q_upper)
    return {"q": q, "count": jnp.zeros((), jnp.int32)}


def avateering_tick(params: AvateeringParams, state: dict, frame: dict):
    """One sensor frame of assisted avateering (seed 1): retarget -> agent -> limits.

    Args:
      params: :class:`AvateeringParams`.
      state: ``{"q": (2,3) last command, "count": () int32}``.
      frame: ``{"skeleton": (15,3) mm, "confidence": (15,)}``.

    Returns ``(state, {"q": (2,3)}, {"valid": (), "authority": (2,)})``. An invalid frame (low
    confidence, NaN) holds the last command. The command moves at most ``dq_max`` per frame
    (the servo velocity limit) and stays inside the joint limits.
    """
    sk = jnp.asarray(frame["skeleton"], jnp.float32)
    conf = jnp.asarray(frame["confidence"], jnp.float32)
    if _retarget_impl is not None:  # pragma: no cover - when jaxtele.retarget is built
        q_user, valid = _retarget_impl(jnp.where(jnp.isfinite(sk), sk, 0.0),
                                       jnp.where(jnp.isfinite(conf), conf, 0.0))
        valid = valid & jnp.all(jnp.isfinite(sk)) & jnp.all(jnp.isfinite(q_user))
        q_user = jnp.where(valid, q_user, 0.0)
    else:
        q_user, valid = _fallback_retarget(jnp.where(jnp.isfinite(sk), sk, 0.0),
                                           jnp.where(jnp.isfinite(conf), conf, 0.0),
                                           params.min_confidence)
        valid = valid & jnp.all(jnp.isfinite(sk))
    a = jnp.clip(params.blend, 0.0, 1.0)
    q_target = (1.0 - a) * q_user + a * params.q_rest  # policy blending (1-a) q_user + a q_agent
    q_prev = state["q"]
    q_new = q_prev + jnp.clip(q_target - q_prev, -params.dq_max, params.dq_max)
    q_new = jnp.clip(q_new, params.q_lower, params.q_upper)
    q_new = jnp.where(valid, q_new, q_prev)
    new_state = {"q": q_new, "count": state["count"] + 1}
    info = {"valid": valid.astype(jnp.float32),
            "authority": jnp.where(valid, a, 0.0) * jnp.ones((2,), jnp.float32)}
    return new_state, {"q": q_new}, info


# ----------------------------------------------------------------------------- handover
_LWR = load_chain("lwr4").astype(jnp.float32)
_FOREARM = 4  # frame of joint 5 (index 4): the end-effector "moves solidarily" with it early on


def _dls_pinv(J, lam):
    """Damped pseudo-inverse ``Jᵀ (J Jᵀ + λ² I)⁻¹`` (NaN-free at singular J)."""
    m = J.shape[0]
    return J.T @ jnp.linalg.solve(J @ J.T + (lam * lam) * jnp.eye(m, dtype=J.dtype), jnp.eye(m, dtype=J.dtype))


def _prioritized(J_lin, J_rot, v_des, w_des, lam):
    """Seed 2 eqs. (11)-(14): position first, orientation in the position null space."""
    Jl_p = _dls_pinv(J_lin, lam)
    qd_lin = Jl_p @ v_des  # (11)
    P = jnp.eye(J_lin.shape[1], dtype=J_lin.dtype) - Jl_p @ J_lin  # (13)
    qd_rot = _dls_pinv(J_rot @ P, lam) @ (w_des - J_rot @ qd_lin)  # (12)
    return qd_lin + qd_rot  # (14)


def handover_init(params: HandoverParams, q_robot) -> dict[str, jax.Array]:
    """Initial handover state at joint positions ``q_robot`` (7,): DMP at rest at the ee."""
    q = jnp.clip(jnp.asarray(q_robot, jnp.float32), params.lower, params.upper)
    x0, R0 = fk(_LWR, q)
    _, Rs = link_frames(_LWR, q)
    z3 = jnp.zeros(3, jnp.float32)
    return {"q": q, "x": x0, "v": z3, "s": jnp.ones((), jnp.float32), "t": jnp.zeros((), jnp.float32),
            "x0": x0, "goal": x0, "goal_vel": z3, "t_meas": jnp.full((), -1.0, jnp.float32),
            "R_rel": Rs[_FOREARM].T @ R0}


def handover_tick(params: HandoverParams, state: dict, frame: dict):
    """One 100 Hz control cycle of the robot-to-human handover (seed 2 §II-B, §III-D).

    Goal update: ``g = target + goal_offset``; on a fresh measurement ``ġ`` is the finite
    difference since the last one, low-passed (0.5). DMP eq. (7) with gate eq. (6)::

        w_g = ½ [1 + erf((t - μ) / (σ √2))]
        τ v̇ = (1 - w_g) K (f_w(s) + x0 - x) + w_g [K (g - x) + K_v ġ] - D v,   τ ẋ = v,   τ ṡ = -α s

    Orientation target: the ee frame rigidly attached to the forearm (joint-5 frame) until
    ``w_g`` passes ``orient_start``, then a smoothstep slerp to ``R_delivery``. Set-points
    eqs. (8)-(9): ``v_des = ẋ_dmp + K_pos (x_dmp - x_rob)``, ``ω_des = K_rot diff(R_tgt, R_rob)``,
    resolved by eqs. (11)-(14); ``q̇`` is scaled into the velocity limits and integrated; ``q``
    is clamped to the joint limits.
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

    # DMP eq. (7)
    s, x, v = state["s"], state["x"], state["v"]
    w_g = 0.5 * (1.0 + jax.scipy.special.erf((t - p.mu) / (p.sigma * math.sqrt(2.0))))
    psi = jnp.exp(-p.widths * (s - p.centers) ** 2)
    f_w = p.shape_gain * (psi @ p.weights) / jnp.maximum(jnp.sum(psi), 1e-9)
    acc = ((1.0 - w_g) * p.K * (f_w + state["x0"] - x) + w_g * (p.K * (goal - x) + p.Kv * goal_vel)
           - p.D * v) / p.tau
    v_new = v + dt * acc
    x_new = x + dt * v_new / p.tau
    s_new = s - dt * p.alpha * s / p.tau
    xdot = v_new / p.tau

    # orientation strategy
    q = state["q"]
    x_rob, R_rob, J = fk_jacobian(_LWR, q)
    _, Rs = link_frames(_LWR, q)
    R_follow = Rs[_FOREARM] @ state["R_rel"]
    u = jnp.clip((w_g - p.orient_start) / jnp.maximum(1.0 - p.orient_start, 1e-6), 0.0, 1.0)
    u = u * u * (3.0 - 2.0 * u)
    R_tgt = so3.slerp(R_follow, p.R_delivery, u)

    # eqs. (8)-(14)
    v_des = xdot + p.K_pos * (x_new - x_rob)
    w_des = p.K_rot * so3.diff(R_tgt, R_rob)
    qdot = _prioritized(J[:3], J[3:], v_des, w_des, p.damping)
    qdot = jnp.where(jnp.all(jnp.isfinite(qdot)), qdot, 0.0)
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(qdot) / p.vel_limit))
    qdot = qdot / scale
    q_new = jnp.clip(q + dt * qdot, p.lower, p.upper)
    qdot = (q_new - q) / dt
    new_state = {"q": q_new, "x": x_new, "v": v_new, "s": s_new, "t": t + dt, "x0": state["x0"],
                 "goal": goal, "goal_vel": goal_vel, "t_meas": t_meas, "R_rel": state["R_rel"]}
    info = {"x_dmp": x_new, "w_g": w_g, "err_pos": jnp.linalg.norm(x_new - x_rob),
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
    """The four real-time kernels of a validated config, params baked in."""
    ap, hp = avateering_params(cfg), handover_params(cfg)
    q_av = np.asarray(cfg["avateering"]["q_rest_rad"], np.float32)
    q_ho = np.asarray(cfg["handover"]["q_rest_rad"], np.float32)
    s_av = _np(jax.jit(avateering_init)(ap, q_av))
    s_ho = _np(jax.jit(handover_init)(hp, q_ho))
    f_av = {"skeleton": np.zeros((15, 3), np.float32), "confidence": np.ones((15,), np.float32)}
    f_ho = {"target": np.zeros((3,), np.float32), "fresh": np.zeros((), np.float32)}
    return {
        "avateering_init": KernelDef(lambda q: avateering_init(ap, q), (q_av,), ("q_robot",)),
        "avateering_tick": KernelDef(lambda s, f: avateering_tick(ap, s, f), (s_av, f_av),
                                     ("state", "frame")),
        "handover_init": KernelDef(lambda q: handover_init(hp, q), (q_ho,), ("q_robot",)),
        "handover_tick": KernelDef(lambda s, f: handover_tick(hp, s, f), (s_ho, f_ho),
                                   ("state", "frame")),
    }
