"""DMP benchmark: jaxtele handover DMP vs movement-primitives (Cython RK4) and pydmps, one process.

Problem (DESIGN.md anchors): 10-D DMP, 1 s at 1 ms (1001 samples), 50 basis functions per
dimension for every library. Measured:

* single-rollout latency (jaxtele: jitted ``rollout`` through its public entry point, which
  validates inputs, and the bare jitted kernel; compile time reported apart),
* batched rollouts/s with ``jax.vmap``: batch 1e3 and 1e4 over goals (shared parameters), and
  batch 1e3 over parameters (every rollout its own weights and gate),
* one control tick (``jaxtele.dmp.step``): the jitted Python call and the AOT-compiled executable,
* movement-primitives ``DMP.open_loop(step_function="rk4-cython")`` and pydmps ``rollout``.

Timings: best of several repeats (the sandbox CPU is shared by other jobs). Usage:
``python benchmarks/dmp.py [--quick]``; writes ``benchmarks/results/dmp.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele import dmp
from jaxtele.dmp.handover import _rollout_jit

D, N, DT, T = 10, 50, 1e-3, 1001


def best_time(fn, repeats=7, number=1):
    """Best wall time of ``number`` calls, over ``repeats`` repeats, per call (s)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_jaxtele(batches, param_batch, quick):
    rng = np.random.default_rng(0)
    p = dmp.handover_dmp(D, N, weights=rng.normal(0, 50, (D, N)))
    x0 = np.zeros(D, np.float32)
    g = rng.uniform(0.2, 0.6, D).astype(np.float32)
    G = np.tile(g, (T, 1))
    GV = np.zeros_like(G)
    out = {}

    t0 = time.perf_counter()
    jax.block_until_ready(dmp.rollout(p, x0, G, DT, goal_vel=GV))
    out["compile_s"] = time.perf_counter() - t0
    out["single_public_ms"] = 1e3 * best_time(
        lambda: jax.block_until_ready(dmp.rollout(p, x0, G, DT, goal_vel=GV)), 7, 5)
    x0j, Gj, GVj, dtj = jnp.asarray(x0), jnp.asarray(G), jnp.asarray(GV), jnp.asarray(DT, jnp.float32)
    out["single_kernel_ms"] = 1e3 * best_time(
        lambda: jax.block_until_ready(_rollout_jit(p, x0j, Gj, GVj, dtj, False, "hermite")), 7, 5)
    xs = np.asarray(dmp.rollout(p, x0, np.tile(g, (3001, 1)), DT))
    out["final_error_3s_m"] = float(np.abs(xs[-1] - g).max())

    # batched over goals (shared params): the goal trajectory of each rollout is its static goal
    @jax.jit
    def batch_goals(goals):
        def one(gg):
            gt = jnp.broadcast_to(gg, (T, D))
            return dmp.rollout(p, x0j, gt, dtj, goal_vel=jnp.zeros_like(gt))
        return jax.vmap(one)(goals)

    out["batch_goals"] = {}
    for B in batches:
        goals = jnp.asarray(rng.uniform(0.2, 0.6, (B, D)), jnp.float32)
        t0 = time.perf_counter()
        jax.block_until_ready(batch_goals(goals))
        comp = time.perf_counter() - t0
        t = best_time(lambda goals=goals: jax.block_until_ready(batch_goals(goals)),
                      2 if (quick or B >= 10000) else 3)
        out["batch_goals"][str(B)] = {"s": t, "rollouts_per_s": B / t, "first_call_s": comp}

    # batched over parameters: own weights and gate per rollout
    @jax.jit
    def batch_params(W, mu):
        def one(w, m):
            q = p._replace(weights=w, mu=m)
            return dmp.rollout(q, x0j, Gj, dtj, goal_vel=GVj)
        return jax.vmap(one)(W, mu)

    W = jnp.asarray(rng.normal(0, 50, (param_batch, D, N)), jnp.float32)
    mu = jnp.asarray(rng.uniform(0.3, 0.7, param_batch), jnp.float32)
    jax.block_until_ready(batch_params(W, mu))
    t = best_time(lambda: jax.block_until_ready(batch_params(W, mu)), 2 if quick else 3)
    out["batch_params"] = {str(param_batch): {"s": t, "rollouts_per_s": param_batch / t}}

    # one control tick
    st = dmp.init_state(p, x0)
    gj, gvj = jnp.asarray(g), jnp.zeros(D, jnp.float32)
    jax.block_until_ready(dmp.step(p, st, gj, gvj, 0.01))
    n_calls = 2000 if quick else 5000

    def ticks(fn):
        s = st
        t0 = time.perf_counter()
        for _ in range(n_calls):
            s = fn(p, s, gj, gvj, dtj)
        jax.block_until_ready(s)
        return (time.perf_counter() - t0) / n_calls

    out["tick_jit_us"] = 1e6 * min(ticks(dmp.step) for _ in range(5))
    fp, fs = dmp.pack_params(p), dmp.pack_state(st)
    jax.block_until_ready(dmp.step_packed(fp, fs, gj, gvj, dtj))

    def ticks_packed():
        s = fs
        t0 = time.perf_counter()
        for _ in range(n_calls):
            s = dmp.step_packed(fp, s, gj, gvj, dtj)
        jax.block_until_ready(s)
        return (time.perf_counter() - t0) / n_calls

    out["tick_packed_us"] = 1e6 * min(ticks_packed() for _ in range(5))
    # floor: a jitted function with the same arguments and outputs doing almost nothing
    floor = jax.jit(lambda p, s, g, gv, dt: s._replace(x=s.x + g * dt, v=s.v * p.K, t=s.t + dt,
                                                       s=s.s * p.alpha, x0=s.x0 * 1.0))
    jax.block_until_ready(floor(p, st, gj, gvj, dtj))
    out["tick_dispatch_floor_us"] = 1e6 * min(ticks(floor) for _ in range(5))
    # the tick's own compute, amortised inside the rollout's scan (no Python dispatch)
    out["tick_compute_in_scan_us"] = 1e3 * out["single_kernel_ms"] / (T - 1)
    compiled = dmp.step.lower(p, st, gj, gvj, dtj).compile()
    out["tick_aot_us"] = 1e6 * min(ticks(compiled) for _ in range(5))
    # latency of one isolated tick (result fetched to host, as a control loop does)
    lat = []
    s = st
    for _ in range(n_calls):
        t0 = time.perf_counter()
        s = compiled(p, s, gj, gvj, dtj)
        s.x.block_until_ready()
        lat.append(time.perf_counter() - t0)
    lat = np.asarray(lat) * 1e6
    out["tick_latency_us"] = {"p50": float(np.percentile(lat, 50)),
                              "p99": float(np.percentile(lat, 99)), "min": float(lat.min())}
    return out


def bench_movement_primitives():
    from movement_primitives.dmp import DMP

    rng = np.random.default_rng(1)
    m = DMP(n_dims=D, execution_time=1.0, dt=DT, n_weights_per_dim=N, int_dt=DT)
    m.set_weights(rng.normal(0, 50, D * N))
    m.configure(start_y=np.zeros(D), goal_y=rng.uniform(0.2, 0.6, D))
    T_mp, Y = m.open_loop(step_function="rk4-cython")
    t = best_time(lambda: m.open_loop(step_function="rk4-cython"), 5)
    return {"single_ms": 1e3 * t, "n_samples": int(len(T_mp)), "rollouts_per_s": 1.0 / t}


def bench_pydmps():
    import pydmps.dmp_discrete

    rng = np.random.default_rng(2)
    m = pydmps.dmp_discrete.DMPs_discrete(n_dmps=D, n_bfs=N, dt=DT, w=rng.normal(0, 50, (D, N)),
                                          y0=np.zeros(D), goal=rng.uniform(0.2, 0.6, D))
    y, _, _ = m.rollout(timesteps=T - 1)
    t = best_time(lambda: m.rollout(timesteps=T - 1), 3)
    return {"single_ms": 1e3 * t, "n_samples": int(len(y)), "rollouts_per_s": 1.0 / t}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="batch 1e3 only, fewer repeats")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "dmp.json"))
    args = ap.parse_args()
    batches = [1000] if args.quick else [1000, 10000]
    res = {
        "problem": {"n_dims": D, "n_bases": N, "dt_s": DT, "samples": T, "duration_s": 1.0},
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "jax": jax.__version__, "backend": jax.default_backend(), "note":
                    "2-core sandbox CPU shared with other jobs; best of repeats"},
    }
    # peers before and after ours (the CPU is shared: keep the best of both passes)
    mp1, pd1 = bench_movement_primitives(), bench_pydmps()
    res["jaxtele"] = bench_jaxtele(batches, 1000, args.quick)
    mp2, pd2 = bench_movement_primitives(), bench_pydmps()
    res["movement_primitives"] = min(mp1, mp2, key=lambda r: r["single_ms"])
    res["pydmps"] = min(pd1, pd2, key=lambda r: r["single_ms"])
    # contention: movement-primitives' measured time over its published anchor (21.9 ms)
    res["machine"]["slowdown_vs_anchor"] = res["movement_primitives"]["single_ms"] / 21.9
    res["machine"]["loadavg"] = os.getloadavg()
    j, mp, pd = res["jaxtele"], res["movement_primitives"], res["pydmps"]
    best_batch = max(v["rollouts_per_s"] for v in j["batch_goals"].values())
    res["ratios"] = {
        "single_vs_movement_primitives": mp["single_ms"] / j["single_public_ms"],
        "single_vs_pydmps": pd["single_ms"] / j["single_public_ms"],
        "batched_goals_vs_mp_single_rate": best_batch / mp["rollouts_per_s"],
        "batched_goals_vs_own_single_rate": best_batch * j["single_public_ms"] / 1e3,
        "batched_params_vs_mp_single_rate":
            j["batch_params"]["1000"]["rollouts_per_s"] / mp["rollouts_per_s"],
    }
    rows = [
        ("movement-primitives rk4-cython, 1 rollout", f"{mp['single_ms']:.2f} ms"),
        ("pydmps, 1 rollout", f"{pd['single_ms']:.2f} ms"),
        ("jaxtele rollout (public, validated)", f"{j['single_public_ms']:.3f} ms"),
        ("jaxtele rollout (bare jitted kernel)", f"{j['single_kernel_ms']:.3f} ms"),
        ("jaxtele compile (first call)", f"{j['compile_s']:.2f} s"),
    ]
    for B, v in j["batch_goals"].items():
        rows.append((f"jaxtele vmap over goals, batch {B}", f"{v['rollouts_per_s']:.3g} rollouts/s"))
    for B, v in j["batch_params"].items():
        rows.append((f"jaxtele vmap over params, batch {B}", f"{v['rollouts_per_s']:.3g} rollouts/s"))
    rows += [
        ("jaxtele step tick, jitted call", f"{j['tick_jit_us']:.1f} us"),
        ("jaxtele step tick, AOT executable", f"{j['tick_aot_us']:.1f} us"),
        ("jaxtele step_packed tick (5 flat args)", f"{j['tick_packed_us']:.1f} us"),
        ("jit dispatch floor (same args, no work)", f"{j['tick_dispatch_floor_us']:.1f} us"),
        ("tick compute inside a scan", f"{j['tick_compute_in_scan_us']:.2f} us"),
        ("jaxtele tick latency p50/p99 (AOT, synced)",
         f"{j['tick_latency_us']['p50']:.1f} / {j['tick_latency_us']['p99']:.1f} us"),
    ]
    for k, v in res["ratios"].items():
        rows.append((f"ratio {k}", f"{v:.1f}x"))
    rows.append(("CPU slowdown vs the mp anchor (contention)", f"{res['machine']['slowdown_vs_anchor']:.1f}x"))
    w = max(len(r[0]) for r in rows)
    for name, val in rows:
        print(f"{name:<{w}}  {val}")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(res, f, indent=2)
    md = os.path.splitext(args.out)[0] + ".md"
    with open(md, "w") as f:
        f.write(_markdown(res, rows))
    print("wrote", args.out, "and", md)


def _markdown(res, rows):
    j, mp, r, m = res["jaxtele"], res["movement_primitives"], res["ratios"], res["machine"]
    lines = [
        "## DMP rollouts (issue 4)",
        "",
        "10-D DMP, 1 s at 1 ms (1001 samples), 50 bases per dimension in every library; "
        "jaxtele = handover DMP of seed 2 eq. (7), RK4, float32. Machine: the 2-core CPU of this "
        f"sandbox, 2026-12-12, shared with other jobs (load average {m['loadavg'][0]:.1f}; "
        f"movement-primitives ran {m['slowdown_vs_anchor']:.1f}x slower than its published "
        "21.9 ms anchor), so quote the ratios, measured side by side in one process "
        "(best of repeats; peers timed before and after jaxtele, best kept).",
        "",
        "| measurement | value |",
        "|---|---|",
    ]
    lines += [f"| {a} | {b} |" for a, b in rows]
    lines += [
        "",
        f"* Single rollout: **{r['single_vs_movement_primitives']:.0f}x faster** than "
        f"movement-primitives' Cython RK4 through the validating public entry point "
        f"({mp['single_ms'] / j['single_kernel_ms']:.0f}x for the bare jitted kernel, which is "
        "what a call inside the user's own `jax.jit` costs), "
        f"{r['single_vs_pydmps']:.0f}x faster than pydmps.",
        f"* Batched (vmap over goals): {r['batched_goals_vs_mp_single_rate']:.0f}x "
        "movement-primitives' single-rollout rate (target >= 300x); vmap over parameters "
        f"(own weights and gate per rollout, batch 1000): {r['batched_params_vs_mp_single_rate']:.0f}x.",
        f"* Control tick: {j['tick_jit_us']:.0f} us per jitted `step` call on this loaded CPU; "
        f"a jitted no-op with the same arguments costs {j['tick_dispatch_floor_us']:.0f} us here, "
        f"and the tick's arithmetic inside a scan costs {j['tick_compute_in_scan_us']:.1f} us: the "
        "tick is JAX dispatch-bound (Python -> XLA call with 19 array arguments), not compute-bound; "
        f"`step_packed` (same kernel, 5 flat arguments) takes {j['tick_packed_us']:.0f} us. "
        "The < 20 us target could not be verified on this shared machine (timings here swing 2x "
        "between runs); re-measure on a quiet core.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
