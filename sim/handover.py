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
   Joint-range clamping (our addition; the KRC enforces software joint limits): a joint within
   :data:`JOINT_MARGIN` of its range that the solution drives outwards is removed from both
   tasks and (11)-(14) re-solved; set-points stay :data:`JOINT_GUARD` inside the range. Without
   it, holding the start orientation drove joint 6 (hydraulic lift) or joint 4 (lying under the
   car) into its range stop, the position servo saturated and *every* speed showed "safety
   stops" that were joint-limit artefacts (C backend, 105 R→H trials: 25 stops, Sp. 1-5 alike).
5. A jerk/acceleration/velocity limiter (JAX twin of the ruckig interpolation) integrates the
   joint velocities to position set-points for the position actuators.
6. **Safety stop**: if any joint's actuator torque reaches :data:`SAFETY_FRACTION` of its torque
   limit (176/176/100/100/100/30/30 N m), the robot freezes (set-points = measured q) and the
   trial fails — the seed's main failure at the highest speed (Sp. 1, which the seed defines as
   "same speed as human"; Sp. 5 = 1/4). In this model it does **not** emerge: with the scene's
   servo gains (kp 2000/2000/1000/1000/500/200/100 N m/rad) and the limiter, the peak torque
   ratio grows with speed (R→H medians 0.35 at Sp. 1 … 0.24 at Sp. 5, maxima < 0.5) but stays
   far below 0.95. Calibrations tried and *not* adopted: limiter 40 rad/s^2 / 1000 rad/s^3 or
   100 / 5000 (maxima 0.70-0.78, noise-driven at every speed, no stop); servo kp × 3 / × 4 (no
   stop) and × 8 (stops at Sp. 1-5 = 20/19/12/4/1 of 21) — the stops come from the 100 Hz
   set-point steps, whose size follows the joint speed, and the robot's joint speed depends on
   the speed factor only weakly (it tracks the hand), so no gain gives the seed's "Sp. 1 only".
7. Coordinator (seed 2 §III-E): R→H — when the grasp site is within :data:`EXCHANGE_TOL` of the
   hand after the human's reach ended, the human grips (weld on) and the robot opens its fingers
   :data:`RELEASE_DELAY` later. H→R — within :data:`EXCHANGE_TOL_H2R` (2 cm; calibrated: at 5 cm
   the fingers closed up to 4 cm off the 4 cm-thick bar and dropped it in 71 % of H→R trials,
   at 2 cm 23 %), the robot closes its fingers and the human lets go (weld off)
   :data:`RELEASE_DELAY` later.
8. Operating space: if the goal attractor dominates (gate ``w_g > 0.5``) while the hand is still
   outside the robot's operating space (:data:`WORKSPACE_RADIUS` from the shoulder), the
   coordinator aborts (``WORKSPACE``) — the seed's verbal-trigger failure ("instructing the robot to
   start moving before they had moved their own hand into the operating space").

Backends (:func:`rollout_handover`): the tick's controller logic is one pure function,
:func:`controller_tick`, run inside the MJX ``lax.scan`` (``backend="mjx"``) and, batched per
tick, in lockstep with C MuJoCo (``backend="c"``, :mod:`jaxtele.sim.handover_c`); ``"auto"``
picks C on a CPU-only JAX.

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
EXCHANGE_TOL = 0.05              # m, grasp site to hand centre for the exchange (R→H)
EXCHANGE_TOL_H2R = 0.02          # m, the same for H→R: the fingers must close around the bar
RELEASE_DELAY = 0.15             # s between the grip change of the two partners
WORKSPACE_RADIUS = 0.85          # m from the shoulder (joint 2) = the robot's operating space
SHOULDER = (0.0, 0.0, 0.31)
K_POS = 5.0                      # 1/s, eq. (8)
K_ROT = 1.0                      # 1/s, eq. (9): KDL diff converges in one second
ACC_LIMIT = 12.0                 # rad/s^2 per joint (limiter)
JERK_LIMIT = 300.0               # rad/s^3 per joint (limiter)
JOINT_MARGIN = 0.10              # rad: joints this close to a range limit are locked out of the IK
JOINT_GUARD = 0.05               # rad: set-points are clipped this far inside the joint range
FINGER_CLOSED = 0.03             # finger slide set-point: squeeze (contact at ~0.014)
Q_START = (0.0, 0.3, 0.0, 1.95, 0.0, -1.2, 0.0)   # grasp site ≈ (0.32, 0, 0.50), z axis forward-down
GRIP0 = 0.014                    # m, finger slide at first contact with the object (R→H start)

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
    q_range: np.ndarray       # (7, 2) joint range limits, rad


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
        q_range=np.array([m.jnt_range[m.joint(f"lwr_joint_{i}").id] for i in range(1, 8)]),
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


class TickOut(NamedTuple):
    """What one controller tick hands to the physics and to the log (see :func:`controller_tick`)."""

    ctrl: jax.Array         # shape=(9,) actuator set-points: 7 LWR joints (rad), 2 finger slides (m)
    weld: jax.Array         # shape=() bool: the human grip (weld equality) is on
    hand: jax.Array         # shape=(3,) human hand (mocap) position this tick, m
    exchanged: jax.Array    # shape=() bool: the exchange has started (t >= t_x)
    ws_fail: jax.Array      # shape=() bool: workspace abort latched
    stopped: jax.Array      # shape=() bool: safety stop latched *before* this tick's substeps


class TickConsts(NamedTuple):
    """Scene constants the controller needs (float32; built once by :func:`tick_consts`)."""

    chain: object           # jaxtele kinematics chain of the grasp site (float32)
    q0: jax.Array           # (7,) Q_START, rad
    x0: jax.Array           # (3,) grasp site at Q_START, m
    R_tgt: jax.Array        # (3, 3) delivery orientation = start orientation of the grasp frame
    torque_limit: jax.Array  # (7,) N m
    vel_limit: jax.Array    # (7,) rad/s
    shoulder: jax.Array     # (3,) SHOULDER, m
    q_lo: jax.Array         # (7,) joint range lower limits, rad
    q_hi: jax.Array         # (7,) joint range upper limits, rad


def tick_consts(layout: HandoverLayout = HANDOVER_LAYOUT) -> TickConsts:
    """Float32 scene constants of :func:`controller_tick` (arrays; cheap, call inside a trace)."""
    scene = handover_scene(layout)
    f32 = jnp.float32
    return TickConsts(chain=grasp_chain(layout).astype(f32), q0=jnp.asarray(scene.q_start, f32),
                      x0=jnp.asarray(scene.x_start, f32), R_tgt=jnp.asarray(scene.R_start, f32),
                      torque_limit=jnp.asarray(scene.torque_limit, f32),
                      vel_limit=jnp.asarray(scene.vel_limit, f32),
                      shoulder=jnp.asarray(SHOULDER, f32),
                      q_lo=jnp.asarray(scene.q_range[:, 0], f32),
                      q_hi=jnp.asarray(scene.q_range[:, 1], f32))


def trial_dmp(p, trial: HandoverTrial):
    """The DMP of one trial: ``tau`` = ``trial.tau`` (s), ``Kv`` scaled with it (same damping ratio)."""
    return p._replace(tau=trial.tau.astype(jnp.float32), Kv=p.Kv * trial.tau / p.tau)


def init_controller(K: TickConsts, dmp_p, trial: HandoverTrial) -> _Ctl:
    """Controller state at t = 0: DMP at rest on the grasp site, set-points = ``Q_START``."""
    from jaxtele.dmp import handover as hdmp

    f32 = jnp.float32
    return _Ctl(dmp=hdmp._init_state(dmp_p, K.x0), q_cmd=K.q0, qd=jnp.zeros(7, f32),
                qdd=jnp.zeros(7, f32), stopped=jnp.zeros((), bool), ws_fail=jnp.zeros((), bool),
                t_x=jnp.asarray(jnp.inf, f32), prev_goal=trial.hand[0] + trial.goal_noise[0])


def controller_tick(K: TickConsts, dmp_p, c: _Ctl, t, hand, goal_noise, q, ratio_prev,
                    trial: HandoverTrial) -> tuple[_Ctl, TickOut]:
    """One 10 ms tick of the seed's handover controller — pure, shared by the MJX and C backends.

    Args:
      K: :func:`tick_consts`; dmp_p: the trial's DMP (:func:`trial_dmp`); c: controller state.
      t: tick time (s); hand, goal_noise: (3,) human hand and tracking noise this tick (m).
      q: (7,) measured joint angles (rad) after the previous tick's substeps.
      ratio_prev: max over the previous tick's substeps of ``max_j |tau_j| / limit_j`` (0 at t=0).
      trial: the trial's scalars (``t_trigger``, ``direction``, ``t_human_end``).

    Order: safety-stop latch (``ratio_prev >= SAFETY_FRACTION`` freezes the set-points at ``q``),
    goal and its velocity, DMP step (eq. (7)) while active, gate → workspace check, FK + Jacobian
    (eq. (10)), eqs. (8)-(9) set-points, prioritised IK (11)-(14), jerk/acc/vel limiter, exchange
    coordinator. Returns the new state and :class:`TickOut` (ctrl, weld, log fields).
    """
    from jaxtele.dmp import handover as hdmp
    from jaxtele.kinematics import fk_jacobian, so3

    f32 = jnp.float32
    r2h = trial.direction == R2H
    # safety stop of the previous tick's substeps (latched; set-points frozen at the measured q)
    trip = ratio_prev >= SAFETY_FRACTION
    newly = trip & ~c.stopped
    stopped = c.stopped | trip
    c = c._replace(q_cmd=jnp.where(newly, q, c.q_cmd), qd=jnp.where(stopped, 0.0, c.qd),
                   qdd=jnp.where(stopped, 0.0, c.qdd), stopped=stopped)
    goal = hand + goal_noise
    gvel = (goal - c.prev_goal) / DT_TICK
    started = t >= trial.t_trigger
    active = started & ~c.stopped & ~c.ws_fail & ~jnp.isfinite(c.t_x)
    dmp_new = hdmp.step(dmp_p, c.dmp, goal, gvel, DT_TICK)
    dmp = jax.tree.map(lambda n, o: jnp.where(active, n, o), dmp_new, c.dmp)
    wg = hdmp.gate(dmp_p, dmp.t)
    out_ws = jnp.linalg.norm(hand - K.shoulder) > WORKSPACE_RADIUS
    ws_fail = c.ws_fail | (active & (wg > 0.5) & out_ws)
    x_rob, R_rob, J = fk_jacobian(K.chain, q)
    v_des = hdmp.velocity(dmp_p, dmp) + K_POS * (dmp.x - x_rob)            # (8)
    w_des = K_ROT * so3.diff(K.R_tgt, R_rob)                                # (9)
    qdot = _prioritized(J[:3], J[3:], v_des, w_des)                         # (11)-(14)
    # joint-range clamping (our addition, as the KRC's software limits): a joint within
    # JOINT_MARGIN of a limit that the solution drives outwards is removed from both tasks and
    # (11)-(14) re-solved with the remaining joints
    lo, hi = K.q_lo + JOINT_MARGIN, K.q_hi - JOINT_MARGIN
    blocked = ((c.q_cmd >= hi) & (qdot > 0)) | ((c.q_cmd <= lo) & (qdot < 0))
    keep = (~blocked).astype(J.dtype)
    Jk = J * keep[None, :]
    qdot_c = _prioritized(Jk[:3], Jk[3:], v_des, w_des) * keep
    qdot = jnp.where(jnp.any(blocked), qdot_c, qdot)
    qdot = jnp.where(active, qdot, jnp.zeros_like(qdot))
    # jerk / acceleration / velocity limiter (100 Hz)
    qdd_des = jnp.clip((qdot - c.qd) / DT_TICK, -ACC_LIMIT, ACC_LIMIT)
    qdd = c.qdd + jnp.clip(qdd_des - c.qdd, -JERK_LIMIT * DT_TICK, JERK_LIMIT * DT_TICK)
    qd = jnp.clip(c.qd + qdd * DT_TICK, -K.vel_limit, K.vel_limit)
    q_cmd = c.q_cmd + qd * DT_TICK
    glo, ghi = K.q_lo + JOINT_GUARD, K.q_hi - JOINT_GUARD
    at_guard = ((q_cmd > ghi) & (qd > 0)) | ((q_cmd < glo) & (qd < 0))
    q_cmd = jnp.clip(q_cmd, glo, ghi)
    qd = jnp.where(at_guard, 0.0, qd)
    qdd = jnp.where(at_guard, 0.0, qdd)
    halt = c.stopped | c.ws_fail
    q_cmd = jnp.where(halt, c.q_cmd, q_cmd)
    qd = jnp.where(halt, 0.0, qd)
    qdd = jnp.where(halt, 0.0, qdd)
    # coordinator: exchange
    tol = jnp.where(r2h, EXCHANGE_TOL, EXCHANGE_TOL_H2R)
    near = (jnp.linalg.norm(x_rob - hand) < tol) & (t >= trial.t_human_end) & started
    t_x = jnp.where(~jnp.isfinite(c.t_x) & near & ~halt, t, c.t_x)
    after = t >= t_x + RELEASE_DELAY
    exch = t >= t_x
    fingers = jnp.where(r2h, jnp.where(after, 0.0, FINGER_CLOSED),
                        jnp.where(exch, FINGER_CLOSED, 0.0))
    weld = jnp.where(r2h, exch, ~after)
    c2 = _Ctl(dmp=dmp, q_cmd=q_cmd, qd=qd, qdd=qdd, stopped=c.stopped, ws_fail=ws_fail, t_x=t_x,
              prev_goal=goal)
    out = TickOut(ctrl=jnp.concatenate([q_cmd, fingers * jnp.ones((2,), f32)]), weld=weld,
                  hand=hand, exchanged=exch, ws_fail=ws_fail, stopped=c.stopped)
    return c2, out


def _run_one(scene, mx, K: TickConsts, dmp_p, trial: HandoverTrial):
    """One trial in MJX: ``lax.scan`` over ticks of :func:`controller_tick` + SUBSTEPS mjx.step."""
    f32 = jnp.float32
    T = trial.hand.shape[0]
    r2h = trial.direction == R2H
    d = mjx.make_data(mx)
    q0, x0 = K.q0, K.x0
    quat0 = jnp.asarray(scene.quat_start, f32)
    qpos = jnp.asarray(scene.m.qpos0, f32).at[scene.arm_qadr].set(q0)
    qpos = qpos.at[scene.finger_qadr].set(jnp.where(r2h, GRIP0, 0.0))
    obj0 = jnp.where(r2h, x0, trial.hand[0])
    a = scene.obj_qadr
    qpos = qpos.at[a:a + 3].set(obj0).at[a + 3:a + 7].set(quat0)
    ctrl = jnp.concatenate([q0, jnp.where(r2h, FINGER_CLOSED, 0.0) * jnp.ones((2,), f32)])
    d = d.replace(qpos=qpos, ctrl=ctrl, eq_active=jnp.reshape(~r2h, (1,)),
                  mocap_pos=d.mocap_pos.at[scene.hand_mocap].set(trial.hand[0]),
                  mocap_quat=d.mocap_quat.at[scene.hand_mocap].set(quat0))
    d = mjx.forward(mx, d)
    ctl = init_controller(K, dmp_p, trial)
    tl = K.torque_limit

    def tick(carry, k):
        d, c, ratio_prev = carry
        t = k.astype(f32) * DT_TICK
        c2, o = controller_tick(K, dmp_p, c, t, trial.hand[k], trial.goal_noise[k],
                                d.qpos[scene.arm_qadr], ratio_prev, trial)
        dd = d.replace(ctrl=o.ctrl, eq_active=jnp.reshape(o.weld, (1,)),
                       mocap_pos=d.mocap_pos.at[scene.hand_mocap].set(o.hand))

        def sub(_, carry2):
            dd_, tr = carry2
            dd_ = mjx.step(mx, dd_)
            r = jnp.max(jnp.abs(dd_.actuator_force[:7]) / tl)
            return dd_, jnp.maximum(tr, r)

        dd, ratio = jax.lax.fori_loop(0, SUBSTEPS, sub, (dd, jnp.zeros((), f32)))
        log = HandoverLog(x_rob=dd.site_xpos[scene.grasp_site], obj=dd.qpos[a:a + 3], hand=o.hand,
                          torque_ratio=ratio, stopped=o.stopped | (ratio >= SAFETY_FRACTION),
                          exchanged=o.exchanged, ws_fail=o.ws_fail)
        return (dd, c2, ratio), log

    (_, c, _), logs = jax.lax.scan(tick, (d, ctl, jnp.zeros((), f32)), jnp.arange(T))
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


BACKENDS = ("auto", "mjx", "c")


def resolve_backend(backend: str = "auto") -> str:
    """``"auto"`` → ``"c"`` when JAX's default backend is the CPU, else ``"mjx"``; checks the name.

    Why: on a CPU the C engine runs the handover ~10^3× faster than MJX (no multi-minute compile,
    see ``benchmarks/results/sim_handover_c.json``); on an accelerator MJX batches the physics.
    """
    from jaxtele.errors import UnknownNameError

    if not isinstance(backend, str) or backend not in BACKENDS:
        raise UnknownNameError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if backend == "auto":
        return "c" if jax.default_backend() == "cpu" else "mjx"
    return backend


def validate_trials(trials: HandoverTrial) -> tuple[int, int]:
    """Check a batched :class:`HandoverTrial` on the host; returns ``(B, T)``.

    Raises ``ShapeError`` (wrong type or shapes), ``NonFiniteError`` (NaN/inf), ``RangeError``
    (``tau <= 0``, ``direction`` not 0/1, fewer than 2 ticks).
    """
    from jaxtele.errors import NonFiniteError, RangeError, ShapeError

    if not isinstance(trials, HandoverTrial):
        raise ShapeError(f"trials must be a HandoverTrial, got {type(trials).__name__}")
    hand = np.shape(trials.hand)
    if len(hand) != 3 or hand[-1] != 3:
        raise ShapeError(f"trials.hand must be (B, T, 3), got {hand}")
    B, T = hand[:2]
    if T < 2:
        raise RangeError(f"trials must have at least 2 ticks, got T={T}")
    if np.shape(trials.goal_noise) != hand:
        raise ShapeError(f"trials.goal_noise must be {hand}, got {np.shape(trials.goal_noise)}")
    for f in ("t_trigger", "tau", "direction", "t_human_end"):
        if np.shape(getattr(trials, f)) != (B,):
            raise ShapeError(f"trials.{f} must be ({B},), got {np.shape(getattr(trials, f))}")
    for f in HandoverTrial._fields:
        if not np.all(np.isfinite(np.asarray(getattr(trials, f)))):
            raise NonFiniteError(f"trials.{f} contains NaN or infinity")
    if np.any(np.asarray(trials.tau) <= 0):
        raise RangeError("trials.tau must be > 0 s")
    if not np.all(np.isin(np.asarray(trials.direction), (R2H, H2R))):
        raise RangeError("trials.direction must be 0 (R→H) or 1 (H→R)")
    return int(B), int(T)


def rollout_handover(trials: HandoverTrial, dmp_params=None,
                     layout: HandoverLayout = HANDOVER_LAYOUT, *, backend: str = "auto",
                     threads: int | None = None) -> tuple[HandoverLog, HandoverResult]:
    """Batched handover trials (leading batch axis on every ``trials`` leaf).

    ``dmp_params``: a 3-D :class:`jaxtele.dmp.DMPParams` (default: :func:`default_handover_dmp`);
    its ``tau`` is replaced per trial by ``trials.tau``.

    ``backend``: ``"mjx"`` (one ``jit(vmap(lax.scan))`` program with MJX physics, float32, the
    batch sharded over every visible device),
    ``"c"`` (C MuJoCo, float64, all trials in lockstep with one batched float32 controller call
    per tick — :mod:`jaxtele.sim.handover_c`) or ``"auto"`` (default: ``"c"`` when
    ``jax.default_backend() == "cpu"``, else ``"mjx"``). Both run :func:`controller_tick` and
    return the same :class:`HandoverLog` / :class:`HandoverResult`. ``threads``: stepping threads
    of the C backend (``None``: CPU count, at most 8).

    Raises (before anything is compiled): ``UnknownNameError`` (backend), ``ShapeError`` /
    ``RangeError`` / ``NonFiniteError`` (trials, DMP parameters).
    """
    from jaxtele.dmp import handover as hdmp
    from jaxtele.errors import RangeError, ShapeError

    backend = resolve_backend(backend)
    if threads is not None and (int(threads) != threads or threads < 1):
        raise RangeError(f"threads must be an integer >= 1, got {threads}")
    p = default_handover_dmp() if dmp_params is None else dmp_params
    hdmp.validate_params(p)
    if p.n_dims != 3:
        raise ShapeError(f"dmp_params must be 3-D (grasp-site position), got d={p.n_dims}")
    validate_trials(trials)
    p = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), p)
    trials = HandoverTrial(
        hand=jnp.asarray(trials.hand, jnp.float32),
        goal_noise=jnp.asarray(trials.goal_noise, jnp.float32),
        t_trigger=jnp.asarray(trials.t_trigger, jnp.float32),
        tau=jnp.asarray(trials.tau, jnp.float32),
        direction=jnp.asarray(trials.direction, jnp.int32),
        t_human_end=jnp.asarray(trials.t_human_end, jnp.float32))
    if backend == "c":
        from jaxtele.sim.handover_c import rollout_c

        logs = rollout_c(p, trials, layout, threads)
    else:
        # SPMD over every visible device (no-op on one; a batch that is not a multiple of the
        # device count stays replicated): the jitted vmap follows the input sharding
        from jaxtele.parallel import shard_batch

        logs = _run_batch_tau(p, shard_batch(trials), layout)
    res = _measures_batch(logs, trials)
    return logs, res


@functools.partial(jax.jit, static_argnames=("layout",))
def _run_batch_tau(p, trials: HandoverTrial, layout: HandoverLayout = HANDOVER_LAYOUT):
    scene = handover_scene(layout)
    mx = handover_mjx_model(layout)
    K = tick_consts(layout)

    def one(tr):
        return _run_one(scene, mx, K, trial_dmp(p, tr), tr)

    with jax.numpy_rank_promotion("allow"):   # MJX internals rely on implicit rank promotion
        return jax.vmap(one)(trials)


def scripted_trial(direction, tau, t_trigger, T: int = 400, t0: float = 0.3,
                   reach_s: float = 0.9, start=(1.05, 0.15, 0.05),
                   end=(0.62, -0.10, 0.25)) -> HandoverTrial:
    """A hand-built trial: the hand makes one minimum-jerk reach from ``start`` (outside the
    operating space) to ``end`` (inside), starting at ``t0`` and lasting ``reach_s``; no tracking
    noise. ``tau`` is the DMP time constant (s), ``t_trigger`` the robot's start time (s).
    NumPy leaves (stack several with ``jax.tree.map(np.stack, ...)``)."""
    t = np.arange(int(T)) * DT_TICK
    u = np.clip((t - t0) / reach_s, 0, 1)
    b = 10 * u**3 - 15 * u**4 + 6 * u**5
    hand = np.asarray(start)[None] + (np.asarray(end) - np.asarray(start))[None] * b[:, None]
    return HandoverTrial(hand=hand.astype(np.float32), goal_noise=np.zeros((int(T), 3), np.float32),
                         t_trigger=np.float32(t_trigger), tau=np.float32(tau),
                         direction=np.int32(direction), t_human_end=np.float32(t0 + reach_s))


def default_handover_dmp():
    """3-D handover DMP with the DMP module's defaults (nominal 1 s reach, gate at mid-reach)."""
    from jaxtele.dmp import handover as hdmp

    return hdmp.handover_dmp(3, 10, dtype=jnp.float32)
