"""IK throughput and latency: jaxtele DLS vs pytorch-kinematics ``PseudoInverseIK`` (one process).

Problems: random reachable KUKA LWR4+ targets (FK of uniform in-limit q), each solver starting
from its own random configurations. Success is judged the same way for both, by MuJoCo C forward
kinematics (float64) of the returned q: position error ≤ 1 mm (and rotation ≤ 0.01 rad for full
pose) with q inside the joint limits.

* jaxtele: ``jit(vmap(dls_solve))``, float32, early exit, sequential random restarts
  (position: 7 attempts × 14 iterations = 98 max; full pose: 10 × 30).
* pytorch-kinematics 0.10 ``PseudoInverseIK`` (float32, CPU, its own LM damping and joint-limit
  enforcement), ``num_retries`` parallel random starts per problem, early stop once any converged.

Batch 1 is measured as a single solve latency (median over different targets) for our non-vmapped
jitted kernel, and per call for the peer. Compile time is reported separately from run time.

    .venv/bin/python benchmarks/ik.py            # ~2-3 min on the 2-core sandbox CPU
    .venv/bin/python benchmarks/ik.py --quick    # smaller batches, fewer repeats
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import jaxtele as jt
from jaxtele import ik

RESULTS = Path(__file__).resolve().parent / "results"
TOL_POS, TOL_ROT = 1e-3, 1e-2
OURS = {"position": dict(max_iters=14, restarts=6), "full_pose": dict(max_iters=30, restarts=9)}
PEER = dict(num_retries=10, max_iterations=50)


class MjCheck:
    def __init__(self):
        ch = jt.load_chain("lwr4")
        self.m = mujoco.MjModel.from_xml_path(str(jt.model_path("lwr4")))
        self.d = mujoco.MjData(self.m)
        self.sid = self.m.site(ch.site_name).id
        self.adr = [self.m.joint(j).qposadr[0] for j in ch.joint_names]
        self.lo, self.hi = np.asarray(ch.lower), np.asarray(ch.upper)

    def fk(self, qs):
        P, R = [], []
        for q in np.asarray(qs, np.float64):
            self.d.qpos[:] = self.m.qpos0
            self.d.qpos[self.adr] = q
            mujoco.mj_kinematics(self.m, self.d)
            P.append(self.d.site_xpos[self.sid].copy())
            R.append(self.d.site_xmat[self.sid].reshape(3, 3).copy())
        return np.array(P), np.array(R)

    def success(self, qs, P, R=None):
        qs = np.asarray(qs, np.float64)
        Pm, Rm = self.fk(qs)
        ok = np.linalg.norm(Pm - P, axis=1) <= TOL_POS
        ok &= np.all((qs >= self.lo - 1e-6) & (qs <= self.hi + 1e-6), axis=1)
        if R is not None:
            c = (np.einsum("bij,bij->b", Rm, R) - 1.0) / 2.0
            ok &= np.arccos(np.clip(c, -1, 1)) <= TOL_ROT
        return ok


def best_time(fn, reps):
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return min(ts)


# ----------------------------------------------------------------------------- jaxtele
def ours_batched(task, q0, P, R, reps):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    kw = OURS[task]
    if task == "position":
        f = jax.jit(jax.vmap(lambda q, p: ik.dls_solve(ch, q, p, **kw)))
        args = (jnp.asarray(q0, jnp.float32), jnp.asarray(P, jnp.float32))
    else:
        f = jax.jit(jax.vmap(lambda q, p, r: ik.dls_solve(ch, q, p, r, **kw)))
        args = (jnp.asarray(q0, jnp.float32), jnp.asarray(P, jnp.float32),
                jnp.asarray(R, jnp.float32))
    t = time.perf_counter()
    res = jax.block_until_ready(f(*args))          # first call: trace + compile + run
    first_s = time.perf_counter() - t
    run_s = best_time(lambda: jax.block_until_ready(f(*args)), reps)
    return res, run_s, max(first_s - run_s, 0.0)


def ours_compacted(task, q0, P, R, reps):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    kw = OURS[task]
    q0 = jnp.asarray(q0, jnp.float32)
    P = jnp.asarray(P, jnp.float32)
    R = jnp.asarray(R, jnp.float32) if task == "full_pose" else None
    run = lambda: jax.block_until_ready(ik.dls_solve_batch(ch, q0, P, R, **kw))
    t = time.perf_counter()
    res = run()
    first_s = time.perf_counter() - t
    run_s = best_time(run, reps)
    return res, run_s, max(first_s - run_s, 0.0)


def ours_latency(task, q0, P, R, n):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    kw = OURS[task]
    if task == "position":
        f = jax.jit(lambda q, p: ik.dls_solve(ch, q, p, **kw))
        args = lambda i: (jnp.asarray(q0[i], jnp.float32), jnp.asarray(P[i], jnp.float32))
    else:
        f = jax.jit(lambda q, p, r: ik.dls_solve(ch, q, p, r, **kw))
        args = lambda i: (jnp.asarray(q0[i], jnp.float32), jnp.asarray(P[i], jnp.float32),
                          jnp.asarray(R[i], jnp.float32))
    t = time.perf_counter()
    jax.block_until_ready(f(*args(0)))
    compile_s = time.perf_counter() - t
    for i in range(min(n, 20)):                       # warm the dispatch path
        jax.block_until_ready(f(*args(i)))
    ts, qs = [], []
    for i in range(n):
        a = jax.block_until_ready(args(i))
        t = time.perf_counter()
        r = f(*a)                                     # jit's C++ fast path (not Compiled.__call__)
        jax.block_until_ready(r)
        ts.append(time.perf_counter() - t)
        qs.append(np.asarray(r.q))
    return np.array(ts), np.array(qs), compile_s


# ----------------------------------------------------------------------------- peer
def peer_solver(task):
    import pytorch_kinematics as pk
    import torch

    chain = pk.build_serial_chain_from_urdf(open(jt.urdf_path("lwr4")).read(), "ee")
    lim = torch.tensor(chain.get_joint_limits()).T
    extra = dict(orientation_weight=0.0, rot_tolerance=1e9) if task == "position" else {}
    solver = pk.PseudoInverseIK(chain, joint_limits=lim, pos_tolerance=TOL_POS,
                                rot_tolerance=extra.pop("rot_tolerance", TOL_ROT),
                                early_stopping_any_converged=True, **PEER, **extra)
    return chain, solver


def peer_solve(chain, solver, P, R):
    import pytorch_kinematics as pk
    import torch

    M = np.tile(np.eye(4), (len(P), 1, 1))
    M[:, :3, :3] = R
    M[:, :3, 3] = P
    tf = pk.Transform3d(matrix=torch.tensor(M, dtype=torch.float32))
    sol = solver.solve(tf)
    conv = sol.converged.numpy()                      # (B, retries)
    pos_err = sol.err_pos.numpy()
    pick = np.where(conv.any(1), conv.argmax(1), pos_err.argmin(1))
    return sol.solutions.numpy()[np.arange(len(P)), pick], sol.iterations


def peer_batched(task, P, R, reps):
    chain, solver = peer_solver(task)
    peer_solve(chain, solver, P[:2], R[:2])           # warm-up
    out = {}

    def run():
        out["q"], out["iters"] = peer_solve(chain, solver, P, R)

    run_s = best_time(run, reps)
    return out["q"], run_s, out["iters"]


def peer_latency(task, P, R, n):
    chain, solver = peer_solver(task)
    peer_solve(chain, solver, P[:1], R[:1])
    ts, qs = [], []
    for i in range(n):
        t = time.perf_counter()
        q, _ = peer_solve(chain, solver, P[i:i + 1], R[i:i + 1])
        ts.append(time.perf_counter() - t)
        qs.append(q[0])
    return np.array(ts), np.array(qs)


# ----------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="batches 1 and 1000 only, fewer repeats")
    ap.add_argument("--peer-max-batch", type=int, default=1000,
                    help="largest batch given to pytorch-kinematics (it is slow on CPU)")
    ap.add_argument("--out", default=str(RESULTS / "ik.json"))
    args = ap.parse_args(argv)
    import pytorch_kinematics
    import torch

    batches = [1000] if args.quick else [1000, 10_000]
    n_lat = 50 if args.quick else 200
    ch = jt.load_chain("lwr4")
    rng = np.random.default_rng(2026_12_12)
    n_max = max(batches + [n_lat])
    qt = rng.uniform(ch.lower, ch.upper, size=(n_max, 7))
    q0 = rng.uniform(ch.lower, ch.upper, size=(n_max, 7))
    mj = MjCheck()
    P, R = mj.fk(qt)
    rows = []

    def add(solver, task, batch, time_s, success, **extra):
        row = dict(solver=solver, task=task, batch=batch, time_s=time_s,
                   solves_per_s=batch / time_s, success=float(success), **extra)
        rows.append(row)
        print(f"{solver:<20s} {task:<9s} batch {batch:>6d}: {row['solves_per_s']:>10.0f} solves/s"
              f"  {time_s * 1e3:>9.2f} ms  success {100 * success:6.2f} %"
              + (f"  compile {extra['compile_s']:.1f} s" if "compile_s" in extra else ""),
              flush=True)

    for task in ("position", "full_pose"):
        Rt = R if task == "full_pose" else None
        # batch 1: single-solve latency over different targets
        ts, qs, comp = ours_latency(task, q0, P, R, n_lat)
        ok = mj.success(qs, P[:n_lat], Rt[:n_lat] if Rt is not None else None)
        add("jaxtele", task, 1, float(np.median(ts)), ok.mean(), compile_s=comp,
            latency_us_p50=float(np.median(ts) * 1e6),
            latency_us_p90=float(np.percentile(ts, 90) * 1e6),
            latency_us_max=float(ts.max() * 1e6))
        n_pl = min(n_lat, 50)
        ts, qs = peer_latency(task, P, R, n_pl)
        ok = mj.success(qs, P[:n_pl], Rt[:n_pl] if Rt is not None else None)
        add("pytorch-kinematics", task, 1, float(np.median(ts)), ok.mean(),
            latency_us_p50=float(np.median(ts) * 1e6))
        for b in batches:
            reps = 3 if b >= 10_000 else 5
            res, run_s, comp = ours_compacted(task, q0[:b], P[:b], R[:b], reps)
            ok = mj.success(res.q, P[:b], Rt[:b] if Rt is not None else None)
            add("jaxtele", task, b, run_s, ok.mean(), compile_s=comp,
                form="dls_solve_batch (host compaction of restarts)",
                reported_converged=float(np.mean(np.asarray(res.converged))),
                iters_median=float(np.median(np.asarray(res.iters))),
                iters_max=int(np.max(np.asarray(res.iters))))
            if b <= 1000:
                res, run_s, comp = ours_batched(task, q0[:b], P[:b], R[:b], reps)
                ok = mj.success(res.q, P[:b], Rt[:b] if Rt is not None else None)
                add("jaxtele-vmap", task, b, run_s, ok.mean(), compile_s=comp,
                    form="jit(vmap(dls_solve)), one while_loop",
                    iters_max=int(np.max(np.asarray(res.iters))))
            if b <= args.peer_max_batch:
                qp, run_s, iters = peer_batched(task, P[:b], R[:b], 1 if b >= 10_000 else 2)
                ok = mj.success(qp, P[:b], Rt[:b] if Rt is not None else None)
                add("pytorch-kinematics", task, b, run_s, ok.mean(), iterations=int(iters))

    ratios = {}
    for task in ("position", "full_pose"):
        for b in [1] + batches:
            o = [r for r in rows if r["solver"] == "jaxtele" and r["task"] == task and r["batch"] == b]
            p = [r for r in rows if r["solver"] == "pytorch-kinematics" and r["task"] == task
                 and r["batch"] == b]
            if o and p:
                ratios[f"{task}@{b}"] = o[0]["solves_per_s"] / p[0]["solves_per_s"]
    for k, v in ratios.items():
        print(f"throughput ratio jaxtele / pytorch-kinematics, {k}: {v:.1f}x")
    out = dict(
        name="ik", date="2026-12-12", machine=f"2-core CPU sandbox ({platform.processor() or platform.machine()}), shared",
        versions=dict(jax=jax.__version__, torch=torch.__version__,
                      pytorch_kinematics=getattr(pytorch_kinematics, "__version__", "0.10"),
                      mujoco=mujoco.__version__),
        torch_threads=torch.get_num_threads(), settings=dict(jaxtele=OURS, peer=PEER),
        criteria=dict(tol_pos_m=TOL_POS, tol_rot_rad=TOL_ROT, judged_by="MuJoCo C mj_kinematics"),
        rows=rows, ratios=ratios)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
