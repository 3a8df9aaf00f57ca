r"""Handover trials in C MuJoCo, the whole batch in lockstep with one batched JAX controller call.

This is the fast CPU backend of :func:`jaxtele.sim.handover.rollout_handover` (``backend="c"``).
The controller is the *same* pure function as in the MJX scan,
:func:`jaxtele.sim.handover.controller_tick` (seed 2 eqs. (7)-(14), limiter, coordinator,
safety-stop latch, workspace abort), here ``jit(vmap(...))`` over the batch in float32 and called
once per 10 ms tick. The tick index is a traced argument, so the program is compiled once per
(batch size, trial length) and never again per tick (``_tick_batch._cache_size()`` stays 1).

Per tick ``k`` (seed 2's 100 Hz FRI loop):

1. ``controller(state, q_meas, ratio_prev, k, trials)`` → new state and, per trial, the packed
   ``(ctrl (9,), weld, exchanged, ws_fail, stopped)`` row (one device→host copy per tick).
2. Every trial's ``MjData`` (float64): ``ctrl`` ← set-points, ``eq_active[0]`` ← weld (the human
   grip), ``mocap_pos`` ← the hand; then :data:`~jaxtele.sim.handover.SUBSTEPS` = 5 ``mj_step``
   (500 Hz), reading ``actuator_force[:7]`` after each substep → the tick's torque ratio
   ``max_s max_j |tau_j| / limit_j`` that the next controller call latches against
   :data:`~jaxtele.sim.handover.SAFETY_FRACTION` (as the MJX scan does).
3. The log row: grasp site and object centre after the last substep (``site_xpos`` of
   ``mj_step`` is the pre-integration kinematics of that substep, as in ``mjx.step``).

Stepping threads. MuJoCo releases the GIL inside ``mj_step`` (two threads of 20 000-step
``mj_step`` calls: 0.18 s vs 0.25 s serial), but one handover substep is only ~6 µs of C against a
few µs of Python per call, so on the shared 2-core CPU a 2-thread pool was *slower* at batch 64
(94 vs 101 trial-s/s, ``benchmarks/results/sim_handover_c.json``). The default is therefore the
plain loop (``threads=1``); ``threads=n`` / ``JAXTELE_SIM_THREADS`` splits the batch into n chunks.

Speed (2-core CPU, float64 physics): 23 trial-s/s at batch 1, ~100 trial-s/s at batch 64; the
seed-size study (525 trials × 7 s in one batch) in 74 s including the controller compile.
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtele.sim import handover as H
from jaxtele.sim.scenes import HANDOVER_LAYOUT, HandoverLayout

_PACK = 13   # ctrl (9) + weld + exchanged + ws_fail + stopped


def default_threads() -> int:
    """Stepping threads: ``JAXTELE_SIM_THREADS``, else 1 (the plain loop; see the module docstring)."""
    env = os.environ.get("JAXTELE_SIM_THREADS")
    if env:
        return max(1, int(env))
    return 1


@functools.partial(jax.jit, static_argnames=("layout",))
def _init_batch(p, trials: H.HandoverTrial, layout: HandoverLayout = HANDOVER_LAYOUT):
    K = H.tick_consts(layout)
    return jax.vmap(lambda tr: H.init_controller(K, H.trial_dmp(p, tr), tr))(trials)


@functools.partial(jax.jit, static_argnames=("layout",))
def _tick_batch(p, c, q, ratio_prev, k, trials: H.HandoverTrial,
                layout: HandoverLayout = HANDOVER_LAYOUT):
    """:func:`jaxtele.sim.handover.controller_tick` over the batch; returns (state, (B, 13) f32)."""
    f32 = jnp.float32
    K = H.tick_consts(layout)
    t = k.astype(f32) * H.DT_TICK

    def one(c_, q_, r_, tr):
        return H.controller_tick(K, H.trial_dmp(p, tr), c_, t, tr.hand[k], tr.goal_noise[k],
                                 q_, r_, tr)

    c2, o = jax.vmap(one)(c, q, ratio_prev, trials)
    flags = jnp.stack([o.weld, o.exchanged, o.ws_fail, o.stopped], axis=1).astype(f32)
    return c2, jnp.concatenate([o.ctrl.astype(f32), flags], axis=1)


def _init_data(sc: H.HandoverScene, hand0, direction) -> mujoco.MjData:
    """MjData of one trial at t = 0 (the MJX path's initial state, float64)."""
    m = sc.m
    d = mujoco.MjData(m)
    r2h = int(direction) == H.R2H
    d.qpos[:] = m.qpos0
    d.qpos[sc.arm_qadr] = sc.q_start
    d.qpos[sc.finger_qadr] = H.GRIP0 if r2h else 0.0
    a = sc.obj_qadr
    d.qpos[a:a + 3] = sc.x_start if r2h else hand0
    d.qpos[a + 3:a + 7] = sc.quat_start
    d.ctrl[:7] = sc.q_start
    d.ctrl[7:9] = H.FINGER_CLOSED if r2h else 0.0
    d.eq_active[0] = not r2h
    d.mocap_pos[sc.hand_mocap] = hand0
    d.mocap_quat[sc.hand_mocap] = sc.quat_start
    mujoco.mj_forward(m, d)
    return d


def rollout_c(p, trials: H.HandoverTrial, layout: HandoverLayout = HANDOVER_LAYOUT,
              threads: int | None = None) -> H.HandoverLog:
    """Batched handover trials in C MuJoCo (arguments already validated and float32).

    Args:
      p: 3-D float32 :class:`jaxtele.dmp.DMPParams` (``tau`` replaced per trial).
      trials: :class:`jaxtele.sim.handover.HandoverTrial`, leading batch axis B, ``hand`` (B, T, 3).
      threads: stepping threads (``None``: :func:`default_threads`; 1 = plain loop).

    Returns the per-tick :class:`jaxtele.sim.handover.HandoverLog`, leaves (B, T, ...).
    """
    sc = H.handover_scene(layout)
    m = sc.m
    tn = jax.tree.map(np.asarray, trials)
    trials = jax.tree.map(jnp.asarray, trials)
    B, T = tn.hand.shape[:2]
    hand = tn.hand.astype(np.float64)
    datas = [_init_data(sc, hand[b, 0], tn.direction[b]) for b in range(B)]
    arm, gs, hm, a = sc.arm_qadr, sc.grasp_site, sc.hand_mocap, sc.obj_qadr
    af = [d.actuator_force[:7] for d in datas]       # views into the MjData buffers
    inv_tl = 1.0 / sc.torque_limit
    X = np.empty((B, T, 3))
    O = np.empty((B, T, 3))
    R = np.empty((B, T), np.float32)
    FL = np.empty((B, T, 3), bool)                  # stopped, exchanged, ws_fail
    F = np.zeros((B, H.SUBSTEPS, 7))
    Q = np.stack([d.qpos[arm] for d in datas]).astype(np.float32)
    ratio = np.zeros(B, np.float32)
    n = max(1, min(threads or default_threads(), B))
    bounds = [(i * B // n, (i + 1) * B // n) for i in range(n)]

    def run(lo, hi, k, ctrl, weld):
        for b in range(lo, hi):
            d = datas[b]
            d.ctrl[:] = ctrl[b]
            d.eq_active[0] = weld[b]
            d.mocap_pos[hm] = hand[b, k]
            fb, ab = F[b], af[b]
            for s in range(H.SUBSTEPS):
                mujoco.mj_step(m, d)
                fb[s] = ab
            Q[b] = d.qpos[arm]
            X[b, k] = d.site_xpos[gs]
            O[b, k] = d.qpos[a:a + 3]

    pool = ThreadPoolExecutor(n) if n > 1 else None
    try:
        p = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), p)
        c = _init_batch(p, trials, layout=layout)
        for k in range(T):
            c, packed = _tick_batch(p, c, Q.copy(), ratio, np.int32(k), trials, layout=layout)
            packed = np.asarray(packed)
            ctrl = packed[:, :9].astype(np.float64)
            weld = packed[:, 9] > 0.5
            if pool is None:
                run(0, B, k, ctrl, weld)
            else:
                for f in [pool.submit(run, lo, hi, k, ctrl, weld) for lo, hi in bounds]:
                    f.result()
            ratio = (np.abs(F) * inv_tl).max(axis=(1, 2)).astype(np.float32)
            R[:, k] = ratio
            FL[:, k, 0] = (packed[:, 12] > 0.5) | (ratio >= np.float32(H.SAFETY_FRACTION))
            FL[:, k, 1] = packed[:, 10] > 0.5
            FL[:, k, 2] = packed[:, 11] > 0.5
    finally:
        if pool is not None:
            pool.shutdown()
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    return H.HandoverLog(x_rob=f32(X), obj=f32(O), hand=jnp.asarray(tn.hand), torque_ratio=f32(R),
                         stopped=jnp.asarray(FL[..., 0]), exchanged=jnp.asarray(FL[..., 1]),
                         ws_fail=jnp.asarray(FL[..., 2]))


__all__ = ["default_threads", "rollout_c"]
