"""Batched trial runners: ``run_plank_trials`` (seed 1) and ``run_handover_trials`` (seed 2).

Both are pure and seeded (``key``), validate every argument before anything is traced, and run
``jit(vmap(trial))`` with ``lax.scan`` over time and MJX physics inside.

Plank pipeline per control tick (32 ms): synthetic user (:mod:`jaxtele.sim.users`) → NiTE skeleton
(:func:`jaxtele.retarget.pose_skeleton`) → Kinect model (:mod:`jaxtele.sim.sensor`) →
:func:`jaxtele.retarget.retarget` / ``body_pose`` → agent (:func:`jaxtele.arbitration.agent_step`,
``mirror=True``: the robot's left arm mirrors the right, as in the study) → arm set-points and the
walk/turn base command → MJX.

``FREE`` (free avateering, the control condition) has no agent: the retargeted right-arm angles go
straight to both arms' servos (mirrored; held through invalid frames) and the gestures drive the
base. It is open loop, so it runs on the same compiled kernel as scripted command sequences
(:func:`jaxtele.sim.plank.rollout_commands`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtele.sim import plank as P
from jaxtele.sim.handover import resolve_backend  # one backend rule for both scenes
from jaxtele.sim.users import UserParams, observe_user, validate_users

from jaxtele.errors import RangeError, ShapeError


class PlankTrials(NamedTuple):
    """Per-trial results of :func:`run_plank_trials`, leading shape (n_users, tries)."""

    outcome: jax.Array       # int32, index into jaxtele.sim.OUTCOMES
    grasped: jax.Array       # bool, grasped & lifted
    transported: jax.Array   # bool
    t_grasp: jax.Array       # s (inf: never)
    t_end: jax.Array         # s (inf: timeout)
    logs: P.TickLog | None   # per tick, leading (n_users, tries, T) (return_logs=True)
    q_user: jax.Array | None = None  # (n_users, tries, T, 2, 3) the angles the trial was
    #                                   commanded with, after the sensor (return_logs=True)


def _check_common(key, tries, duration):
    if np.shape(key) not in ((2,), ()) and not hasattr(key, "dtype"):
        raise ShapeError("key must be a jax.random key")
    tries = int(tries)
    if tries < 1:
        raise RangeError(f"tries must be >= 1, got {tries}")
    duration = float(duration)
    if not (0.5 <= duration <= 120.0):
        raise RangeError(f"duration must be in [0.5, 120] s, got {duration}")
    return tries, duration


def _validate_agent_params(params):
    from jaxtele.arbitration import AgentParams

    if not isinstance(params, AgentParams):
        raise ShapeError(f"agent_params must be AgentParams, got {type(params).__name__}")
    for f in AgentParams._fields:
        v = np.asarray(getattr(params, f))
        if v.shape != ():
            raise ShapeError(f"agent_params.{f}: expected a scalar, got shape {v.shape}")
        if not np.isfinite(v):
            raise RangeError(f"agent_params.{f} is not finite")


def _free_commands(qm, valid, lean, yaw, gesture_params, dt):
    """FREE: measured right arm -> both arms (mirror), hold through invalid frames; base from gestures."""
    from jaxtele.retarget import base_command

    def body(carry, inp):
        q_last, base = carry
        q, v, le, ya = inp
        q_r = jnp.where(v, q[0], q_last)
        bc = jnp.where(v, base_command(le, ya, gesture_params), jnp.zeros((2,), q.dtype))
        yaw_new = base[2] + bc[1] * dt
        xy = base[:2] + bc[0] * dt * jnp.stack([jnp.cos(yaw_new), jnp.sin(yaw_new)])
        base = jnp.concatenate([xy, yaw_new[None]])
        return (q_r, base), jnp.concatenate([q_r, q_r, base])

    init = (jnp.asarray(P.POSE_REST, jnp.float32), jnp.zeros((3,), jnp.float32))
    _, cmds = jax.lax.scan(body, init, (qm, valid, lean, yaw))
    return cmds


@functools.partial(jax.jit, static_argnames=("T", "latency_frames"))
def _observe_batch(users, keys, sensor, T: int, latency_frames: int):
    dt = P.plank_scene().dt_tick
    return jax.vmap(lambda u, k: observe_user(u, k, T, dt, sensor, latency_frames))(users, keys)


@functools.partial(jax.jit, static_argnames=("T",))
def _intent_batch(users, keys, T: int):
    from jaxtele.sim.users import user_intent

    dt = P.plank_scene().dt_tick

    def one(u, k):
        q, lean, yaw = user_intent(u, jax.random.split(k)[0], T, dt)
        return q, jnp.ones((T,), bool), lean, yaw, q

    return jax.vmap(one)(users, keys)


@functools.partial(jax.jit, static_argnames=())
def _free_batch(qm, valid, lean, yaw, gparams):
    dt = P.plank_scene().dt_tick
    return jax.vmap(lambda a, b, c, d: _free_commands(a, b, c, d, gparams, dt))(qm, valid, lean, yaw)


def _plank_yaw(quat):
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    return jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _agent_tick(technique: str, params, scene, st, base, log, inp):
    """One control tick of the agent (shared by the MJX scan and the C-MuJoCo lockstep path).

    ``log`` carries the plank pose, pad contacts and measured arm angles at the end of the previous
    tick; ``inp = (q_u (2, 3), valid, lean, yaw)``. Returns ``(state, base, cmd (9,))``.
    """
    from jaxtele.arbitration import agent_step, make_obs, plank_faces

    dt = scene.dt_tick
    size = jnp.asarray(scene.layout.plank_half, jnp.float32) * 2.0
    q_u, v, le, ya = inp
    c, s = jnp.cos(base[2]), jnp.sin(base[2])
    R = jnp.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], jnp.float32)
    plank_pos = jnp.asarray(log.plank_pos, jnp.float32)
    p_t = R @ (plank_pos - jnp.concatenate([base[:2], jnp.zeros((1,), jnp.float32)]))
    faces = plank_faces(p_t, _plank_yaw(jnp.asarray(log.plank_quat, jnp.float32)) - base[2], size)
    obs = make_obs(q_u, jnp.asarray(log.q_arms, jnp.float32), faces,
                   contact=jnp.asarray(log.contact).astype(jnp.float32), valid=v, dt=dt,
                   lean_rad=le, yaw_rad=ya)
    st, q_cmd, info = agent_step(params, technique, st, obs, mirror=True)
    bc = info["base_cmd"]
    yaw_new = base[2] + bc[1] * dt
    xy = base[:2] + bc[0] * dt * jnp.stack([jnp.cos(yaw_new), jnp.sin(yaw_new)])
    base = jnp.concatenate([xy, yaw_new[None]]).astype(jnp.float32)
    cmd = jnp.concatenate([jnp.reshape(q_cmd, (-1,)), base]).astype(jnp.float32)
    return st, base, cmd


@functools.partial(jax.jit, static_argnames=("technique",))
def _closed_loop_batch(technique: str, params, qm, valid, lean, yaw):
    from jaxtele.arbitration import init_agent_state

    scene = P.plank_scene()
    mx = P.plank_mjx_model()
    q0 = jnp.stack([jnp.asarray(P.POSE_REST, jnp.float32)] * 2)

    def one(qm_, valid_, lean_, yaw_):
        d = P.mjx_reset(scene, mx, q0)
        st = init_agent_state(q0)
        log0 = P._log(scene, d)

        def tick(carry, inp):
            d, st, base, log = carry
            st, base, cmd = _agent_tick(technique, params, scene, st, base, log, inp)
            d, log = P.mjx_tick(scene, mx, d, cmd)
            return (d, st, base, log), log

        _, logs = jax.lax.scan(tick, (d, st, jnp.zeros((3,), jnp.float32), log0),
                               (qm_, valid_, lean_, yaw_))
        return logs

    with jax.numpy_rank_promotion("allow"):   # MJX internals rely on implicit rank promotion
        return jax.vmap(one)(qm, valid, lean, yaw)


@functools.partial(jax.jit, static_argnames=("technique",))
def _agent_tick_batch(technique: str, params, st, base, log, inp):
    """:func:`_agent_tick` over the batch (the C-MuJoCo path calls this once per tick)."""
    scene = P.plank_scene()
    return jax.vmap(lambda s_, b_, l_, i_: _agent_tick(technique, params, scene, s_, b_, l_, i_))(
        st, base, log, inp)


def _closed_loop_c(technique: str, params, qm, valid, lean, yaw, threads=None):
    """The agent in lockstep with C-MuJoCo physics (see :mod:`jaxtele.sim.plank_c`)."""
    from jaxtele.sim.plank_c import closed_loop_c

    from jaxtele.arbitration import init_agent_state

    B = qm.shape[0]
    q0 = np.broadcast_to(np.stack([np.asarray(P.POSE_REST, np.float32)] * 2), (B, 2, 3))
    st = jax.vmap(init_agent_state)(jnp.asarray(q0))
    carry = (st, jnp.zeros((B, 3), jnp.float32))

    def controller(carry, log, inp):   # _agent_tick casts the float64 C state to float32
        st, base = carry
        st, base, cmd = _agent_tick_batch(technique, params, st, base, log, inp)
        return (st, base), cmd

    return closed_loop_c(controller, carry, (qm, valid, lean, yaw), q0, threads=threads)


def run_plank_trials(key, technique, agent_params, users: UserParams, tries: int = 5, *,
                     duration: float = 12.0, sensor=None, latency_frames: int = 2,
                     return_logs: bool = False, backend: str = "auto",
                     threads: int | None = None) -> PlankTrials:
    """Simulate ``tries`` plank trials per user with one technique (seed 1 §V-C).

    Args:
      key: ``jax.random.PRNGKey``; every trial gets its own stream (user noise, sensor noise).
      technique: a name in ``jaxtele.arbitration.TECHNIQUES`` (``"FREE"`` = no agent) or its index.
      agent_params: :class:`jaxtele.arbitration.AgentParams` (also provides the gesture
        thresholds used by ``FREE``); ``None`` = ``default_agent_params()``.
      users: :class:`jaxtele.sim.users.UserParams` with a leading axis (n_users,).
      tries: trials per user (the study: 5).
      duration: trial length (s); the scene resets every trial.
      sensor: :class:`jaxtele.sim.sensor.SensorParams` (None: Kinect defaults); ``False``: a
        perfect sensor (the user's own angles, lean and yaw, no skeleton/Kinect/retargeting).
      latency_frames: whole-frame sensor latency (static).
      backend: ``"mjx"`` (batched MJX; sharded over every visible device), ``"c"`` (C MuJoCo in
        float64, the trials stepped in lockstep with one batched controller call per tick —
        :mod:`jaxtele.sim.plank_c`) or ``"auto"`` (``"c"`` when JAX's default backend is the CPU,
        else ``"mjx"``). The user, sensor and retargeting pipeline and the agent are the same JAX
        code on both.
      threads: stepping threads of the C backend (``None``: CPU count, at most 8).

    Returns :class:`PlankTrials` with leading shape (n_users, tries); ``outcome`` codes index
    :data:`jaxtele.sim.OUTCOMES`.

    Raises (before any compile): ``UnknownNameError`` for a bad technique, ``RangeError`` /
    ``ShapeError`` for out-of-range users, tries, duration or parameters.
    """
    from jaxtele.arbitration import TECHNIQUES, default_agent_params, technique_id

    tid = technique_id(technique)
    name = TECHNIQUES[tid]
    backend = resolve_backend(backend)
    if threads is not None and (int(threads) != threads or threads < 1):
        raise RangeError(f"threads must be an integer >= 1, got {threads}")
    n_users = validate_users(users)
    tries, duration = _check_common(key, tries, duration)
    params = default_agent_params(jnp.float32) if agent_params is None else agent_params
    _validate_agent_params(params)
    params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), params)
    if int(latency_frames) < 0:
        raise RangeError(f"latency_frames must be >= 0, got {latency_frames}")
    scene = P.plank_scene()
    T = int(round(duration / scene.dt_tick))
    B = n_users * tries
    rep = jax.tree.map(lambda x: jnp.repeat(jnp.asarray(x, jnp.float32), tries, axis=0), users)
    keys = jax.random.split(key, B)
    # SPMD over every visible device (no-op on one): the batched kernels below follow the input
    # sharding; keys are split before sharding, so results equal the one-device run.
    from jaxtele.parallel import shard_batch

    rep, keys = shard_batch((rep, keys))
    from jaxtele.sim.sensor import sensor_params

    if sensor is False:
        qm, valid, lean, yaw, _ = _intent_batch(rep, keys, T)
    else:
        sp = sensor_params() if sensor is None else sensor
        qm, valid, lean, yaw, _ = _observe_batch(rep, keys, sp, T, int(latency_frames))
    if name == "FREE":
        cmds = _free_batch(qm, valid, lean, yaw, params)
        q0 = jnp.broadcast_to(jnp.stack([jnp.asarray(P.POSE_REST, jnp.float32)] * 2), (B, 2, 3))
        if backend == "c":
            from jaxtele.sim.plank_c import rollout_commands_batch_c

            logs, out = rollout_commands_batch_c(np.asarray(q0), np.asarray(cmds), threads=threads)
        else:
            logs, out = P.rollout_commands(q0, cmds)
    else:
        if backend == "c":
            logs = _closed_loop_c(name, params, qm, valid, lean, yaw, threads)
        else:
            logs = _closed_loop_batch(name, params, qm, valid, lean, yaw)
        out = P.classify_batch(jnp.asarray(logs.plank_pos, jnp.float32), logs.contact)
    sh = lambda x: jnp.reshape(x, (n_users, tries) + x.shape[1:])
    return PlankTrials(
        outcome=sh(out.outcome), grasped=sh(out.grasped), transported=sh(out.transported),
        t_grasp=sh(out.t_grasp), t_end=sh(out.t_end),
        logs=jax.tree.map(sh, logs) if return_logs else None,
        q_user=sh(qm) if return_logs else None)


def plank_rates(res: PlankTrials) -> dict:
    """Seed 1's two rates: grasp rate (grasped & lifted) and release rate (successes / grasps)."""
    g = np.asarray(res.grasped)
    s = np.asarray(res.outcome) == P.SUCCESS
    n = g.size
    return {"grasp_rate": float(g.mean()), "release_rate": float(s.sum() / max(g.sum(), 1)),
            "success_rate": float(s.mean()), "n": int(n)}


class HandoverTrials(NamedTuple):
    """Per-trial results of :func:`run_handover_trials` (flat leading axis N) with their factors."""

    result: object            # jaxtele.sim.handover.HandoverResult, leaves (N,)
    partner: np.ndarray       # (N,) partner index
    posture: np.ndarray       # (N,) index into POSTURES
    speed: np.ndarray         # (N,) 1..5 (the seed's Sp. number)
    direction: np.ndarray     # (N,) 0 = R2H, 1 = H2R
    verbal: np.ndarray        # (N,) bool
    logs: object | None       # HandoverLog with leading (N, T) when return_logs


def run_handover_trials(key, dmp_params, partners, speeds=(1, 2, 3, 4, 5), *,
                        directions=("R2H", "H2R"), triggers=("visual",), repeats: int = 1,
                        duration: float = 7.0, return_logs: bool = False, backend: str = "auto",
                        threads: int | None = None) -> HandoverTrials:
    """Simulate handovers: every partner × speed × direction × trigger × repeat.

    Args:
      key: PRNG key (site scatter, timing, tracking noise per trial).
      dmp_params: 3-D :class:`jaxtele.dmp.DMPParams` (None: the DMP module defaults); its ``tau``
        is replaced per trial by partner reach time / speed factor.
      partners: :class:`jaxtele.sim.partners.PartnerParams` (leading axis).
      speeds: the seed's speed numbers 1..5 (factor ``2^(-(k-1)/2)``: 1 = human speed, 3 ≈ 1/2, 5 = 1/4).
      directions: subset of ("R2H", "H2R"); triggers: subset of ("visual", "verbal").
      backend: ``"mjx"``, ``"c"`` (C MuJoCo in lockstep with the batched JAX controller,
        :mod:`jaxtele.sim.handover_c`) or ``"auto"`` (``"c"`` on a CPU-only JAX, else ``"mjx"``);
        see :func:`jaxtele.sim.handover.rollout_handover`. threads: C-backend stepping threads.

    Returns :class:`HandoverTrials`; ``result.outcome`` indexes
    :data:`jaxtele.sim.handover.HANDOVER_OUTCOMES`.
    """
    from jaxtele.sim import handover as H
    from jaxtele.sim.partners import (
        DIRECTIONS,
        SPEED_FACTORS,
        TRIGGERS,
        partner_trial,
        validate_partners,
    )

    from jaxtele.errors import UnknownNameError

    backend = H.resolve_backend(backend)
    n_p = validate_partners(partners)
    speeds = tuple(int(s) for s in speeds)
    if not speeds or any(s < 1 or s > 5 for s in speeds):
        raise RangeError(f"speeds must be numbers 1..5 (Sp. 1-5), got {speeds}")
    for d_ in directions:
        if d_ not in DIRECTIONS:
            raise UnknownNameError(f"unknown direction {d_!r}; known: {DIRECTIONS}")
    for t_ in triggers:
        if t_ not in TRIGGERS:
            raise UnknownNameError(f"unknown trigger {t_!r}; known: {TRIGGERS}")
    repeats, duration = _check_common(key, repeats, duration)
    if dmp_params is not None:
        from jaxtele.dmp import handover as hdmp
        hdmp.validate_params(dmp_params)
    grid = [(i, s, DIRECTIONS.index(d_), t_ == "verbal", r) for i in range(n_p) for s in speeds
            for d_ in directions for t_ in triggers for r in range(repeats)]
    g = np.array([(a, b, c, int(d_), e) for a, b, c, d_, e in grid])
    T = int(round(duration / H.DT_TICK))
    keys = jax.random.split(key, len(grid))
    fac = jnp.asarray([SPEED_FACTORS[s - 1] for s in g[:, 1]], jnp.float32)
    pp = jax.tree.map(lambda x: jnp.asarray(x)[g[:, 0]], partners)
    trials = jax.jit(jax.vmap(lambda p, k, f, dr, vb: partner_trial(p, k, f, dr, vb, T, H.DT_TICK)))(
        pp, keys, fac, jnp.asarray(g[:, 2], jnp.int32), jnp.asarray(g[:, 3], bool))
    logs, res = H.rollout_handover(trials, dmp_params, backend=backend, threads=threads)
    return HandoverTrials(result=res, partner=g[:, 0], posture=np.asarray(partners.posture)[g[:, 0]],
                          speed=g[:, 1], direction=g[:, 2], verbal=g[:, 3].astype(bool),
                          logs=logs if return_logs else None)


def handover_rates(res: HandoverTrials) -> dict:
    """Success rate overall, by speed and by posture (the shape ``jaxtele evaluate`` writes)."""
    from jaxtele.sim.partners import POSTURES

    s = np.asarray(res.result.success)
    by_speed = {f"Sp{k}": float(s[res.speed == k].mean()) for k in np.unique(res.speed)}
    by_posture = {POSTURES[k]: float(s[res.posture == k].mean()) for k in np.unique(res.posture)}
    out = {"success_rate": float(s.mean()), "by_speed": by_speed, "by_posture": by_posture,
           "n": int(s.size)}
    if np.any(res.verbal):
        out["verbal_success_rate"] = float(s[res.verbal].mean())
    return out
