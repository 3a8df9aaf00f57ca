r"""Handover task (seed 2 §III-D, §IV): the LWR4 controller inside MJX, safety stop, measures.

Control loop (per 10 ms tick, 100 Hz as the seed's FRI interpolation; physics at 500 Hz, i.e.
:data:`SUBSTEPS` = 5 steps per tick):

1. Goal ``g`` = the tracked human hand (mocap position + tracking noise), ``dg`` by differences.
2. Handover DMP (seed 2, eq. (7), :mod:`jaxtele.dmp`) advances the Cartesian set-point
   ``x_dmp, v_dmp`` of the grasp site once the robot is triggered.
3. Drift-corrected set-points (eqs. (8)-(9)): ``v_des = v_dmp + K_pos (x_dmp - x_rob)``,
   ``ω_des = K_rot diff(R_tgt, R_rob)`` with ``R_tgt`` the delivery orientation (here the start
   orientation of the hand, held — the seed's forearm-following/Bezier orientation strategy is
   left to the DMP module).
4. Prioritised IK (eqs. (10)-(14)): position first, orientation in the null space.
5. A jerk/acceleration/velocity limiter (JAX twin of the ruckig interpolation) integrates the
   joint velocities to position set-points for the position actuators.
6. **Safety stop**: if any joint's actuator torque reaches :data:`SAFETY_FRACTION` of its torque
   limit (176/176/100/100/100/30/30 N m), the robot freezes (set-points = measured q) and the
   trial fails — the seed's main failure at the highest speed (Sp. 1).
7. Coordinator (seed 2 §III-E): R→H — when the grasp site is within :data:`EXCHANGE_TOL` of the
   hand after the human's reach ended, the human grips (weld on) and the robot opens its fingers
   :data:`RELEASE_DELAY` later. H→R — the robot closes its fingers and the human lets go
   (weld off) :data:`RELEASE_DELAY` later.
8. Operating space: if the goal attractor dominates (gate ``w_g > 0.5``) while the hand is still
   outside the robot's operating space (:data:`WORKSPACE_RADIUS` from the shoulder), the
   coordinator aborts (``WORKSPACE``) — the seed's verbal-trigger failure ("instructing the robot to
   start moving before they had moved their own hand into the operating space").

Outcome codes :data:`HANDOVER_OUTCOMES`: TIMEOUT 0, SUCCESS 1, SAFETY_STOP 2, WORKSPACE 3,
DROPPED 4 (the object left the robot's fingers before the exchange, or was not held after an H→R).

The seed's five measures (§IV-B-3), computed by :func:`handover_measures` from the logged
trajectories: end-time difference (robot end − human end), peak-velocity-time difference,
movement-distance difference (human distance − robot distance), end-position error, robot peak
velocity. Movement end = first tick after the peak with speed < 10 % of the peak.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtele.sim.scenes import HANDOVER_LAYOUT, HandoverLayout, handover_model
from mujoco import mjx

SUBSTEPS = 5                     # 500 Hz physics / 100 Hz control
DT_TICK = 0.01
SAFETY_FRACTION = 0.95           # of the joint torque limit: the LWR safety stop
EXCHANGE_TOL = 0.05              # m, grasp site to hand centre for the exchange
RELEASE_DELAY = 0.15             # s between the grip change of the two partners
WORKSPACE_RADIUS = 0.85          # m from the shoulder (joint 2) = the robot's operating space
SHOULDER = (0.0, 0.0, 0.31)
K_POS = 5.0                      # 1/s, eq. (8)
K_ROT = 1.0                      # 1/s, eq. (9): KDL diff converges in one second
ACC_LIMIT = 12.0                 # rad/s^2 per joint (limiter)
JERK_LIMIT = 300.0               # rad/s^3 per joint (limiter)
FINGER_CLOSED = 0.03             # finger slide set-point: squeeze (contact at ~0.014)
Q_START = (0.0, 0.3, 0.0, 1.95, 0.0, -1.2, 0.0)   # grasp site ≈ (0.32, 0, 0.50), z axis forward-down

HANDOVER_OUTCOMES = ("TIMEOUT", "SUCCESS", "SAFETY_STOP", "WORKSPACE", "DROPPED")
H_TIMEOUT, H_SUCCESS, H_SAFETY, H_WORKSPACE, H_DROPPED = range(5)
R2H, H2R = 0, 1


class HandoverScene(NamedTuple):
    m: mujoco.MjModel
    layout: HandoverLayout
    arm_qadr: np.ndarray     # (7,)
    finger_qadr: np.ndarray  # (2,)
    obj_qadr: int
    grasp_site: int
    torque_limit: np.ndarray  # (7,)
    vel_limit: np.ndarray     # (7,)
    hand_mocap: int
    q_start: np.ndarray       # (7,)
    x_start: np.ndarray       # (3,) grasp site at q_start
    R_start: np.ndarray       # (3, 3)
    quat_start: np.ndarray    # (4,) grasp frame orientation at q_start (w, x, y, z)


@functools.lru_cache(maxsize=4)
def handover_scene(layout: HandoverLayout = HANDOVER_LAYOUT) -> HandoverScene:
    """Compile the handover scene and gather indices and limits (cached)."""
    m = handover_model(layout)
    jq = lambda n: m.joint(n).qposadr[0]
    d = mujoco.MjData(m)
    arm = np.array([jq(f"lwr_joint_{i}") for i in range(1, 8)])
    d.qpos[arm] = Q_START
    mujoco.mj_kinematics(m, d)
    gs = m.site("grasp").id
    R = d.site_xmat[gs].reshape(3, 3).copy()
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    return HandoverScene(
        m=m, layout=layout, arm_qadr=arm,
        finger_qadr=np.array([jq("finger_a_slide"), jq("finger_b_slide")]),
        obj_qadr=int(jq("object_free")), grasp_site=int(gs),
        torque_limit=np.array(m.numeric("torque_limit").data, dtype=np.float64),
        vel_limit=np.array(m.numeric("vel_limit").data, dtype=np.float64),
        hand_mocap=int(m.body("human_hand").mocapid[0]),
        q_start=np.array(Q_START), x_start=d.site_xpos[gs].copy(), R_start=R, quat_start=quat,
    )


@functools.lru_cache(maxsize=4)
def handover_mjx_model(layout: HandoverLayout = HANDOVER_LAYOUT):
    # cached: build concrete device arrays even when first called inside a jit trace
    # (otherwise the cache would keep leaked tracers)
    with jax.ensure_compile_time_eval():
        return mjx.put_model(handover_scene(layout).m)


@functools.lru_cache(maxsize=4)
def grasp_chain(layout: HandoverLayout = HANDOVER_LAYOUT):
    """Kinematic chain of the LWR4 to the ``grasp`` site (same frames as the scene: base at origin)."""
    from jaxtele.kinematics import chain_from_mjmodel

    return chain_from_mjmodel(handover_scene(layout).m, "grasp",
                              tuple(f"lwr_joint_{i}" for i in range(1, 8)), name="lwr4_grasp")


class HandoverTrial(NamedTuple):
    """One trial's inputs (traced; batch with a leading axis)."""

    hand: jax.Array         # shape=(T, 3) human hand (mocap) position per tick, m
    goal_noise: jax.Array   # shape=(T, 3) tracking noise added to the perceived hand, m
    t_trigger: jax.Array    # shape=() robot start time (s)
    tau: jax.Array          # shape=() DMP time constant (s): human duration / speed factor
    direction: jax.Array    # shape=() int32: 0 = R→H, 1 = H→R
    t_human_end: jax.Array  # shape=() end of the human reach (s)


class HandoverLog(NamedTuple):
    x_rob: jax.Array        # shape=(3,) grasp site
    obj: jax.Array          # shape=(3,) object centre
    hand: jax.Array         # shape=(3,) human hand
    torque_ratio: jax.Array  # shape=() max_j |tau_j| / limit_j over the tick
    stopped: jax.Array      # shape=() bool, safety stop latched
    exchanged: jax.Array    # shape=() bool
    ws_fail: jax.Array      # shape=() bool


class _Ctl(NamedTuple):
    dmp: tuple
    q_cmd: jax.Array
    qd: jax.Array
    qdd: jax.Array
    stopped: jax.Array
    ws_fail: jax.Array
    t_x: jax.Array          # exchange time (inf until then)
    prev_goal: jax.Array


def _pinv(A, damping=1e-4):
    return A.T @ jnp.linalg.inv(A @ A.T + damping * jnp.eye(A.shape[0], dtype=A.dtype))


def _prioritized(J_lin, J_rot, v_des, w_des):
    """Seed 2 eqs. (11)-(14) (local glue; :func:`jaxtele.prioritized_ik` when it is available)."""
    try:
        from jaxtele.ik import prioritized_ik
    except ImportError:
        prioritized_ik = None
    if prioritized_ik is not None:
        return prioritized_ik(J_lin, J_rot, v_des, w_des)
    n = J_lin.shape[1]
    Jl_p = _pinv(J_lin)
    q_lin = Jl_p @ v_des                                   # (11)
    P = jnp.eye(n, dtype=J_lin.dtype) - Jl_p @ J_lin       # (13)
    q_rot = _pinv(J_rot @ P) @ (w_des - J_rot @ q_lin)     # (12)
    return q_lin + q_rot                                   # (14)


def _run_one(scene, mx, chain, dmp_p, trial: HandoverTrial):
    from jaxtele.dmp import handover as hdmp
    from jaxtele.kinematics import fk_jacobian, so3

    f32 = jnp.float32
    T = trial.hand.shape[0]
    r2h = trial.direction == R2H
    d = mjx.make_data(mx)
    q0 = jnp.asarray(scene.q_start, f32)
    x0 = jnp.asarray(scene.x_start, f32)
    quat0 = jnp.asarray(scene.quat_start, f32)
    R_tgt = jnp.asarray(scene.R_start, f32)
    qpos = jnp.asarray(scene.m.qpos0, f32).at[scene.arm_qadr].set(q0)
    grip0 = 0.014
    qpos = qpos.at[scene.finger_qadr].set(jnp.where(r2h, grip0, 0.0))
    obj0 = jnp.where(r2h, x0, trial.hand[0])
    a = scene.obj_qadr
    qpos = qpos.at[a:a + 3].set(obj0).at[a + 3:a + 7].set(quat0)
    ctrl = jnp.concatenate([q0, jnp.where(r2h, FINGER_CLOSED, 0.0) * jnp.ones((2,), f32)])
    d = d.replace(qpos=qpos, ctrl=ctrl, eq_active=jnp.reshape(~r2h, (1,)),
                  mocap_pos=d.mocap_pos.at[scene.hand_mocap].set(trial.hand[0]),
                  mocap_quat=d.mocap_quat.at[scene.hand_mocap].set(quat0))
    d = mjx.forward(mx, d)
    st0 = hdmp._init_state(dmp_p, x0)
    ctl = _Ctl(dmp=st0, q_cmd=q0, qd=jnp.zeros(7, f32), qdd=jnp.zeros(7, f32),
               stopped=jnp.zeros((), bool), ws_fail=jnp.zeros((), bool),
               t_x=jnp.asarray(jnp.inf, f32), prev_goal=trial.hand[0] + trial.goal_noise[0])
    tl = jnp.asarray(scene.torque_limit, f32)
    vl = jnp.asarray(scene.vel_limit, f32)
    sh = jnp.asarray(SHOULDER, f32)

    def tick(carry, k):
        d, c = carry
        t = k.astype(f32) * DT_TICK
        hand = trial.hand[k]
        goal = hand + trial.goal_noise[k]
        gvel = (goal - c.prev_goal) / DT_TICK
        started = t >= trial.t_trigger
        active = started & ~c.stopped & ~c.ws_fail & ~jnp.isfinite(c.t_x)
        dmp_new = hdmp.step(dmp_p, c.dmp, goal, gvel, DT_TICK)
        dmp = jax.tree.map(lambda n, o: jnp.where(active, n, o), dmp_new, c.dmp)
        wg = hdmp.gate(dmp_p, dmp.t)
        out_ws = jnp.linalg.norm(hand - sh) > WORKSPACE_RADIUS
        ws_fail = c.ws_fail | (active & (wg > 0.5) & out_ws)
        q = d.qpos[scene.arm_qadr]
        x_rob, R_rob, J = fk_jacobian(chain, q)
        v_des = hdmp.velocity(dmp_p, dmp) + K_POS * (dmp.x - x_rob)            # (8)
        w_des = K_ROT * so3.diff(R_tgt, R_rob)                                  # (9)
        qdot = _prioritized(J[:3], J[3:], v_des, w_des)                         # (11)-(14)
        qdot = jnp.where(active, qdot, jnp.zeros_like(qdot))
        # jerk / acceleration / velocity limiter (100 Hz)
        qdd_des = jnp.clip((qdot - c.qd) / DT_TICK, -ACC_LIMIT, ACC_LIMIT)
        qdd = c.qdd + jnp.clip(qdd_des - c.qdd, -JERK_LIMIT * DT_TICK, JERK_LIMIT * DT_TICK)
        qd = jnp.clip(c.qd + qdd * DT_TICK, -vl, vl)
        q_cmd = c.q_cmd + qd * DT_TICK
        halt = c.stopped | c.ws_fail
        q_cmd = jnp.where(halt, c.q_cmd, q_cmd)
        qd = jnp.where(halt, 0.0, qd)
        qdd = jnp.where(halt, 0.0, qdd)
        # coordinator: exchange
        near = (jnp.linalg.norm(x_rob - hand) < EXCHANGE_TOL) & (t >= trial.t_human_end) & started
        t_x = jnp.where(~jnp.isfinite(c.t_x) & near & ~halt, t, c.t_x)
        after = t >= t_x + RELEASE_DELAY
        exch = t >= t_x
        fingers = jnp.where(r2h, jnp.where(after, 0.0, FINGER_CLOSED),
                            jnp.where(exch, FINGER_CLOSED, 0.0))
        weld = jnp.where(r2h, exch, ~after)
        dd = d.replace(ctrl=jnp.concatenate([q_cmd, fingers * jnp.ones((2,), f32)]),
                       eq_active=jnp.reshape(weld, (1,)),
                       mocap_pos=d.mocap_pos.at[scene.hand_mocap].set(hand))

        def sub(_, carry2):
            dd_, tr = carry2
            dd_ = mjx.step(mx, dd_)
            r = jnp.max(jnp.abs(dd_.actuator_force[:7]) / tl)
            return dd_, jnp.maximum(tr, r)

        dd, ratio = jax.lax.fori_loop(0, SUBSTEPS, sub, (dd, jnp.zeros((), f32)))
        trip = ratio >= SAFETY_FRACTION
        newly = trip & ~c.stopped
        stopped = c.stopped | trip
        q_meas = dd.qpos[scene.arm_qadr]
        q_cmd = jnp.where(newly, q_meas, q_cmd)
        c2 = _Ctl(dmp=dmp, q_cmd=q_cmd, qd=jnp.where(stopped, 0.0, qd),
                  qdd=jnp.where(stopped, 0.0, qdd), stopped=stopped, ws_fail=ws_fail, t_x=t_x,
                  prev_goal=goal)
        a_ = scene.obj_qadr
        log = HandoverLog(x_rob=dd.site_xpos[scene.grasp_site], obj=dd.qpos[a_:a_ + 3], hand=hand,
                          torque_ratio=ratio, stopped=stopped, exchanged=exch, ws_fail=ws_fail)
        return (dd, c2), log

    (_, c), logs = jax.lax.scan(tick, (d, ctl), jnp.arange(T))
    return logs


class HandoverResult(NamedTuple):
    """Per-trial outcome and the seed's five measures (any leading batch shape)."""

    outcome: jax.Array               # int32, index into HANDOVER_OUTCOMES
    success: jax.Array               # bool
    end_time_diff: jax.Array         # s, robot end − human end
    peak_vel_time_diff: jax.Array    # s, robot peak-speed time − human peak-speed time
    distance_diff: jax.Array         # m, human distance − robot distance
    end_position_error: jax.Array    # m, |robot end point − human end point|
    robot_peak_velocity: jax.Array   # m/s
    max_torque_ratio: jax.Array      # max over the trial of |tau| / limit


def _movement(pos, dt):
    """Peak speed, its time, the end time/point (speed < 10 % of peak after the peak)."""
    v = jnp.linalg.norm(jnp.diff(pos, axis=0), axis=-1) / dt          # (T-1,)
    T1 = v.shape[0]
    kp = jnp.argmax(v)
    peak = v[kp]
    idx = jnp.arange(T1)
    slow = (idx > kp) & (v < 0.1 * peak)
    ke = jnp.where(jnp.any(slow), jnp.argmax(slow), T1 - 1)
    return peak, (kp + 1).astype(jnp.float32) * dt, (ke + 1).astype(jnp.float32) * dt, pos[ke + 1]


def handover_measures(logs: HandoverLog, trial: HandoverTrial, dt: float = DT_TICK) -> HandoverResult:
    """Outcome and the seed's five measures of one trial from its logs (seed 2 §IV-B-3)."""
    r_peak, r_tp, r_te, r_end = _movement(logs.x_rob, dt)
    _, h_tp, h_te, h_end = _movement(logs.hand, dt)
    r_dist = jnp.linalg.norm(r_end - logs.x_rob[0])
    h_dist = jnp.linalg.norm(h_end - logs.hand[0])
    stopped = logs.stopped[-1]
    ws = logs.ws_fail[-1]
    exch = logs.exchanged[-1]
    kx = jnp.argmax(logs.exchanged)
    held_at_x = jnp.linalg.norm(logs.obj[kx] - logs.x_rob[kx]) < 0.04
    held_end = jnp.linalg.norm(logs.obj[-1] - logs.x_rob[-1]) < 0.03
    in_hand_end = jnp.linalg.norm(logs.obj[-1] - logs.hand[-1]) < 0.05
    r2h = trial.direction == R2H
    ok_obj = jnp.where(r2h, held_at_x & in_hand_end, held_end)
    outcome = jnp.where(stopped, H_SAFETY, jnp.where(ws, H_WORKSPACE, jnp.where(
        exch, jnp.where(ok_obj, H_SUCCESS, H_DROPPED), H_TIMEOUT))).astype(jnp.int32)
    return HandoverResult(
        outcome=outcome, success=outcome == H_SUCCESS, end_time_diff=r_te - h_te,
        peak_vel_time_diff=r_tp - h_tp, distance_diff=h_dist - r_dist,
        end_position_error=jnp.linalg.norm(r_end - h_end), robot_peak_velocity=r_peak,
        max_torque_ratio=jnp.max(logs.torque_ratio))


@jax.jit
def _measures_batch(logs, trials):
    return jax.vmap(handover_measures)(logs, trials)


def rollout_handover(trials: HandoverTrial, dmp_params=None,
                     layout: HandoverLayout = HANDOVER_LAYOUT) -> tuple[HandoverLog, HandoverResult]:
    """Batched MJX handover trials (leading batch axis on every ``trials`` leaf).

    ``dmp_params``: a 3-D :class:`jaxtele.dmp.DMPParams` (default: :func:`default_handover_dmp`);
    its ``tau`` is replaced per trial by ``trials.tau``.
    """
    from jaxtele.dmp import handover as hdmp
    from jaxtele.errors import ShapeError

    p = default_handover_dmp() if dmp_params is None else dmp_params
    hdmp.validate_params(p)
    if p.n_dims != 3:
        raise ShapeError(f"dmp_params must be 3-D (grasp-site position), got d={p.n_dims}")
    if trials.hand.ndim != 3 or trials.hand.shape[-1] != 3:
        raise ShapeError(f"trials.hand must be (B, T, 3), got {trials.hand.shape}")
    p = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), p)
    trials = jax.tree.map(jnp.asarray, trials)

    logs = _run_batch_tau(p, trials, layout)
    res = _measures_batch(logs, trials)
    return logs, res


@functools.partial(jax.jit, static_argnames=("layout",))
def _run_batch_tau(p, trials: HandoverTrial, layout: HandoverLayout = HANDOVER_LAYOUT):
    scene = handover_scene(layout)
    mx = handover_mjx_model(layout)
    chain = grasp_chain(layout).astype(jnp.float32)

    def one(tr):
        pt = p._replace(tau=tr.tau.astype(jnp.float32), Kv=p.Kv * tr.tau / p.tau)
        return _run_one(scene, mx, chain, pt, tr)

    with jax.numpy_rank_promotion("allow"):   # MJX internals rely on implicit rank promotion
        return jax.vmap(one)(trials)


def default_handover_dmp():
    """3-D handover DMP with the DMP module's defaults (nominal 1 s reach, gate at mid-reach)."""
    from jaxtele.dmp import handover as hdmp

    return hdmp.handover_dmp(3, 10, dtype=jnp.float32)
