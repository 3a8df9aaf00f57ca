"""Throughput of the MJX trial kernels (plank and handover scenes) vs single-process C MuJoCo.

Measures simulated trial-seconds per wall-second at several batch sizes, with the JIT (compile)
time reported separately (first call minus the best steady-state call), and the C-MuJoCo path of
the same plank trial in this process as the CPU peer.

    python benchmarks/sim.py --batches 1,64,1024 --seconds 2 --repeats 2 [--json OUT] [--scenes plank,handover]

Prints a table and JSON; writes ``benchmarks/results/sim.json`` (``--json`` overrides).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def _bench(fn, repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    best = min(runs)
    return max(first - best, 0.0), best


def bench_plank(batches, seconds, repeats, paths=("mjx", "c_batch", "c_agent")):
    from jaxtele.sim import plank as P

    q0, cmds = P.scripted_commands("perfect", max(seconds, 0.5))
    T = int(round(seconds / P.plank_scene().dt_tick))
    cmds = cmds[:T]
    rows = []
    for B in batches if "mjx" in paths else ():
        qb = np.broadcast_to(q0, (B, 2, 3)).copy()
        cb = np.broadcast_to(cmds, (B,) + cmds.shape).copy()
        qb_j, cb_j = jnp.asarray(qb, jnp.float32), jnp.asarray(cb, jnp.float32)
        jit_s, run_s = _bench(lambda qb_j=qb_j, cb_j=cb_j: P._rollout_cmds_mjx(qb_j, cb_j), repeats)
        steps = B * T * P.SUBSTEPS
        rows.append(dict(scene="plank", path="mjx", batch=B, sim_seconds=seconds, jit_s=jit_s,
                         run_s=run_s, trial_s_per_wall_s=B * seconds / run_s,
                         steps_per_s=steps / run_s))
        print(_fmt(rows[-1]), flush=True)
    # C MuJoCo lockstep batch (jaxtele.sim.plank_c): the same open-loop commands, float64
    from jaxtele.sim.plank_c import default_threads, rollout_commands_batch_c

    for B in batches if "c_batch" in paths else ():
        qb = np.broadcast_to(q0, (B, 2, 3)).copy()
        cb = np.broadcast_to(cmds, (B,) + cmds.shape).copy()
        th = default_threads()
        jit_s, run_s = _bench(lambda qb=qb, cb=cb, th=th: rollout_commands_batch_c(qb, cb, threads=th)[1],
                              repeats)
        rows.append(dict(scene="plank", path="c_batch", batch=B, sim_seconds=seconds, jit_s=jit_s,
                         run_s=run_s, trial_s_per_wall_s=B * seconds / run_s,
                         steps_per_s=B * T * P.SUBSTEPS / run_s, threads=th))
        print(_fmt(rows[-1]), flush=True)
    # the agent in the loop on the C backend (NO_DOF, perfect sensor; one controller call per tick)
    from jaxtele.sim import trials as TR
    from jaxtele.sim import users as U

    for B in batches if "c_agent" in paths else ():
        us = U.sample_users(jax.random.PRNGKey(0), B, "mixed")
        fn = lambda us=us: TR.run_plank_trials(jax.random.PRNGKey(1), "NO_DOF", None, us, 1,
                                               duration=max(seconds, 0.5), sensor=False,
                                               backend="c").outcome
        jit_s, run_s = _bench(fn, repeats)
        rows.append(dict(scene="plank", path="c_agent", batch=B, sim_seconds=seconds, jit_s=jit_s,
                         run_s=run_s, trial_s_per_wall_s=B * seconds / run_s,
                         steps_per_s=B * T * P.SUBSTEPS / run_s))
        print(_fmt(rows[-1]), flush=True)
    # C MuJoCo peer: the same trial, one process, float64, per-step Python loop (warm-up first)
    P.rollout_commands_c(q0, cmds)   # same shape as the timed call (classification jit)
    run_c = np.inf
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        P.rollout_commands_c(q0, cmds)
        run_c = min(run_c, time.perf_counter() - t0)
    rows.append(dict(scene="plank", path="c_mujoco", batch=1, sim_seconds=seconds, jit_s=0.0,
                     run_s=run_c, trial_s_per_wall_s=seconds / run_c,
                     steps_per_s=T * P.SUBSTEPS / run_c))
    print(_fmt(rows[-1]), flush=True)
    return rows


def bench_handover(batches, seconds, repeats, paths=("mjx", "c")):
    """Handover trial-s per wall-s: MJX (``_run_batch_tau``) and the C-MuJoCo lockstep backend.

    The C rows time :func:`jaxtele.sim.handover.rollout_handover` with ``backend="c"`` (controller
    compile in ``jit_s``; ``threads`` = stepping threads) — MuJoCo's C engine in float64, one
    batched float32 controller call per 10 ms tick.
    """
    from jaxtele.sim import handover as H
    from jaxtele.sim import handover_c as HC
    from jaxtele.sim import partners as PT

    T = int(round(seconds / H.DT_TICK))
    partner = jax.tree.map(lambda x: x[:1], PT.sample_partners(jax.random.PRNGKey(0), 1))
    one = jax.tree.map(lambda x: x[0], partner)
    tr = PT.partner_trial(one, jax.random.PRNGKey(1), 0.5, 0, False, T, H.DT_TICK)
    p = H.default_handover_dmp()
    rows = []
    for B in batches:
        trials = jax.tree.map(lambda x, B=B: jnp.broadcast_to(x, (B,) + jnp.shape(x)), tr)
        if "mjx" in paths:
            jit_s, run_s = _bench(lambda trials=trials: H._run_batch_tau(p, trials), repeats)
            rows.append(dict(scene="handover", path="mjx", batch=B, sim_seconds=seconds,
                             jit_s=jit_s, run_s=run_s, trial_s_per_wall_s=B * seconds / run_s,
                             steps_per_s=B * T * H.SUBSTEPS / run_s))
            print(_fmt(rows[-1]), flush=True)
        if "c" in paths:
            threads = HC.default_threads()
            jit_s, run_s = _bench(lambda trials=trials, th=threads: H.rollout_handover(
                trials, p, backend="c", threads=th)[1], repeats)
            rows.append(dict(scene="handover", path="c_mujoco", batch=B, sim_seconds=seconds,
                             jit_s=jit_s, run_s=run_s, trial_s_per_wall_s=B * seconds / run_s,
                             steps_per_s=B * T * H.SUBSTEPS / run_s, threads=threads,
                             trials_per_s=B / run_s))
            print(_fmt(rows[-1]), flush=True)
    return rows


def _fmt(r):
    return (f"{r['scene']:9s} {r['path']:9s} batch {r['batch']:5d}  jit {r['jit_s']:7.1f} s  "
            f"run {r['run_s']:8.3f} s  {r['trial_s_per_wall_s']:9.2f} trial-s/s  "
            f"{r['steps_per_s']:11.0f} steps/s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,64,1024")
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per trial")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scenes", default="plank,handover")
    ap.add_argument("--handover-paths", default="mjx,c", help="handover paths: mjx and/or c")
    ap.add_argument("--plank-paths", default="mjx,c_batch,c_agent",
                    help="plank paths: mjx, c_batch (open loop), c_agent (NO_DOF in the loop)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    batches = [int(b) for b in a.batches.split(",") if b]
    rows = []
    scenes = a.scenes.split(",")
    if "plank" in scenes:
        rows += bench_plank(batches, a.seconds, a.repeats, tuple(a.plank_paths.split(",")))
    if "handover" in scenes:
        rows += bench_handover(batches, a.seconds, a.repeats, tuple(a.handover_paths.split(",")))
    dev = jax.devices()[0]
    out = {"name": "sim", "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
           "cpu_count": os.cpu_count(), "machine": platform.processor() or platform.machine(),
           "jax": jax.__version__, "rows": rows}
    c = [r for r in rows if r["path"] == "c_mujoco"]
    m = [r for r in rows if r["scene"] == "plank" and r["path"] == "mjx"]
    if c and m:
        best = max(m, key=lambda r: r["trial_s_per_wall_s"])
        out["plank_mjx_best_over_c"] = best["trial_s_per_wall_s"] / c[0]["trial_s_per_wall_s"]
    path = Path(a.json) if a.json else Path(__file__).resolve().parent / "results" / "sim.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
