"""Plank trials in C MuJoCo, many at once, in lockstep with a batched JAX controller.

This is the fast CPU path of :func:`jaxtele.sim.trials.run_plank_trials` (``backend="c"``). The
physics is MuJoCo's C engine in float64 (one ``MjData`` per trial, the same model and the same
:data:`jaxtele.sim.plank.SUBSTEPS` zero-order-hold ticks as the MJX path); the controller (the
assistive agent or the FREE command path) is the *same* JAX function as in the MJX scan, called
once per control tick on the whole batch (one ``jit(vmap(...))`` program, compiled once per batch
size and technique).

Per tick: controller(batch) → ``ctrl`` of every trial → ``mj_step`` × SUBSTEPS per trial (chunks of
the batch on a thread pool: MuJoCo releases the GIL while stepping) → ``mj_forward`` so that the
logged contacts and sites are those of the post-step state, as MJX reports them → the per-trial
:class:`jaxtele.sim.plank.TickLog` fields as ``(B, ...)`` NumPy arrays.

Why both paths. MJX is the batched, differentiable, accelerator path (GPU studies, gradients
through contact-free rollouts); on a CPU the C engine is ~40× faster per trial than MJX at the
batch sizes a 2-core machine can hold, and it has no multi-minute compile. Both run the same scene
file; ``tests/test_sim.py`` checks that they agree on scripted trials.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
from jaxtele.sim import plank as P


def default_threads() -> int:
    """Worker threads for stepping (``JAXTELE_SIM_THREADS`` or the CPU count, at most 8)."""
    env = os.environ.get("JAXTELE_SIM_THREADS")
    if env:
        return max(1, int(env))
    return max(1, min(8, os.cpu_count() or 1))


class CPlankBatch:
    """``B`` plank scenes in C MuJoCo advanced together one control tick at a time.

    Args:
      q0: (B, 2, 3) initial arm angles (rad); the base starts at the origin, the plank on the crate.
      layout: the scene layout (default :data:`jaxtele.sim.scenes.PLANK_LAYOUT`).
      threads: stepping threads (``None``: :func:`default_threads`).
    """

    def __init__(self, q0, layout=P.PLANK_LAYOUT, threads: int | None = None):
        self.scene = sc = P.plank_scene(layout)
        q0 = np.asarray(q0, dtype=np.float64)
        self.B = B = q0.shape[0]
        self.m = sc.m
        self.datas = []
        for b in range(B):
            d = mujoco.MjData(sc.m)
            d.qpos[:] = P.initial_qpos(sc, q0[b])
            d.ctrl[:] = P.cmd_to_ctrl(sc, np.concatenate([q0[b].reshape(-1), np.zeros(3)]))
            mujoco.mj_forward(sc.m, d)
            self.datas.append(d)
        n = min(threads or default_threads(), B)
        self._chunks = [range(i, B, n) for i in range(n)]
        self._pool = ThreadPoolExecutor(n) if n > 1 else None
        self._inv = np.argsort(sc.cmd_to_ctrl)
        self.log = {k: np.zeros((B,) + s) for k, s in
                    (("plank_pos", (3,)), ("plank_quat", (4,)), ("q_arms", (2, 3)),
                     ("base", (3,)), ("ee", (2, 3)))}
        self.log["contact"] = np.zeros((B, 2), bool)
        for b in range(B):
            self._record(b)

    def _record(self, b):
        sc, d, L = self.scene, self.datas[b], self.log
        a = sc.plank_qadr
        L["plank_pos"][b] = d.qpos[a:a + 3]
        L["plank_quat"][b] = d.qpos[a + 3:a + 7]
        L["q_arms"][b] = d.qpos[sc.arm_qadr.reshape(-1)].reshape(2, 3)
        L["base"][b] = d.qpos[sc.base_qadr]
        L["ee"][b] = d.site_xpos[sc.ee_sites]
        n = d.ncon
        if n:
            g = d.contact.geom[:n]
            touching = d.contact.dist[:n] < 0.0
            for k, pg in enumerate(sc.pad_geoms):
                L["contact"][b, k] = bool(np.any(touching & ((g[:, 0] == pg) | (g[:, 1] == pg))))
        else:
            L["contact"][b] = False

    def _run_chunk(self, idx, ctrl):
        m = self.m
        for b in idx:
            d = self.datas[b]
            d.ctrl[:] = ctrl[b]
            mujoco.mj_step(m, d, nstep=P.SUBSTEPS)
            mujoco.mj_forward(m, d)
            self._record(b)

    def tick(self, cmds) -> dict:
        """Apply (B, 9) commands for one tick; returns the log dict of (B, ...) arrays (views)."""
        ctrl = np.asarray(cmds, dtype=np.float64)[:, self._inv]
        if self._pool is None:
            self._run_chunk(range(self.B), ctrl)
        else:
            list(self._pool.map(lambda idx: self._run_chunk(idx, ctrl), self._chunks))
        return self.log

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


_FIELDS = ("plank_pos", "plank_quat", "contact", "q_arms", "base", "ee")


def _stack(rows) -> P.TickLog:
    """List over ticks of log dicts -> TickLog with leading (B, T)."""
    return P.TickLog(**{k: np.stack([r[k] for r in rows], axis=1) for k in _FIELDS})


def rollout_commands_batch_c(q0, cmds, layout=P.PLANK_LAYOUT, threads: int | None = None):
    """Open-loop command sequences in C MuJoCo: q0 (B, 2, 3), cmds (B, T, 9) -> (TickLog (B, T), outcomes)."""
    cmds = np.asarray(cmds, dtype=np.float64)
    with CPlankBatch(q0, layout, threads) as sim:
        rows = [{k: v.copy() for k, v in sim.tick(cmds[:, t]).items()} for t in range(cmds.shape[1])]
    logs = _stack(rows)
    out = P.classify_batch(logs.plank_pos.astype(np.float32), logs.contact, layout)
    return logs, P.PlankOutcome(*[np.asarray(x) for x in out])


def closed_loop_c(controller, carry, inputs, q0, layout=P.PLANK_LAYOUT, threads: int | None = None):
    """Closed-loop trials: ``controller(carry, log, inp_t) -> (carry, cmds (B, 9))`` every tick.

    ``log`` is a :class:`jaxtele.sim.plank.TickLog` of (B, ...) arrays (the state at the end of the
    previous tick; at t = 0 the initial state); ``inputs`` a pytree of (B, T, ...) per-tick inputs,
    sliced at tick ``t`` on the host. Returns TickLog (B, T).
    """
    import jax

    leaves = jax.tree.leaves(inputs)
    T = leaves[0].shape[1]
    inputs = jax.tree.map(np.asarray, inputs)
    rows = []
    with CPlankBatch(q0, layout, threads) as sim:
        log = sim.log
        for t in range(T):
            inp = jax.tree.map(lambda x, t=t: x[:, t], inputs)
            carry, cmds = controller(carry, P.TickLog(**{k: log[k] for k in _FIELDS}), inp)
            log = sim.tick(np.asarray(cmds))
            rows.append({k: v.copy() for k, v in log.items()})
    return _stack(rows)
