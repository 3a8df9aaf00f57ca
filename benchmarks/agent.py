"""Latency of one assistive-agent tick (seed 1), both arms, jitted, on this CPU.

Measured side by side in one process:

* ``jaxtele`` ``agent_step`` per technique, jitted with the technique static, called the way the
  real-time loop calls it (``make_packed_step``: params / state / observation packed into one
  vector each, so three buffers cross the jit boundary instead of ~60);
* the same tick with pytree arguments (``make_agent_step``) — the per-leaf dispatch cost;
* a batch of 1024 agents (``vmap``) — throughput for Monte Carlo studies;
* peer: the kinematic core of one No-DOF tick written the conventional way — MuJoCo C
  (``mj_kinematics`` + ``mj_jacSite``) for FK/Jacobians of both arms plus a NumPy DLS with the
  same iteration count, called from Python (no gates, no bookkeeping: a lower bound of a
  Python/MuJoCo implementation).

Timings: best of several repeats of many calls (other engineers load the 2-core CPU); compile
time is reported apart. Writes ``benchmarks/results/agent.json`` and ``agent.md``.

    python benchmarks/agent.py            # NO_DOF_JIT, ONE_DOF, TWO_DOF (+ pytree, batch, peer)
    python benchmarks/agent.py --all      # all five techniques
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
import jaxtele.arbitration as ar
from jaxtele.arbitration import _arms
from jaxtele.arbitration.agent import IK_ITERS, make_packed_step

OUT = Path(__file__).parent / "results"


def scene():
    faces = ar.plank_faces(jnp.array([0.16, 0.0, -0.11]), jnp.array(0.0),
                           jnp.array([0.16, 0.116, 0.024]))
    q = jnp.array([[0.51, 0.15, 0.80], [0.51, 0.15, 0.80]], jnp.float32)   # near the faces
    P = ar.default_agent_params()
    s = ar.init_agent_state(q)
    o = ar.make_obs(q + 0.01, q, faces)
    return P, s, o


def best_us(fn, n_calls, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = None
        for _ in range(n_calls):
            out = fn()
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / n_calls)
    return best * 1e6


def bench_packed(tech, P, s, o, n_calls, repeats):
    t0 = time.perf_counter()
    step, pack, _ = make_packed_step(tech, P, s, o)       # compiles ahead of time
    pv, sv, ov = pack(P), pack(s), pack(o)
    jax.block_until_ready(step(pv, sv, ov))
    compile_s = time.perf_counter() - t0
    state = {"s": sv}

    def call():
        state["s"], q, info = step(pv, state["s"], ov)
        return q

    return compile_s, best_us(call, n_calls, repeats)


def bench_pytree(tech, P, s, o, n_calls, repeats):
    step = ar.make_agent_step(tech)
    t0 = time.perf_counter()
    jax.block_until_ready(step(P, s, o))
    compile_s = time.perf_counter() - t0
    return compile_s, best_us(lambda: step(P, s, o)[1], n_calls, repeats)


def bench_batch(tech, P, s, o, batch, repeats):
    f = jax.jit(jax.vmap(lambda st, ob: ar.agent_step(P, tech, st, ob)[1]))
    sb = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), s)
    ob = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), o)
    t0 = time.perf_counter()
    jax.block_until_ready(f(sb, ob))
    compile_s = time.perf_counter() - t0
    us = best_us(lambda: f(sb, ob), 20, repeats)
    return compile_s, us, batch / (us * 1e-6)


def peer_mujoco_numpy(q, target, n_calls, repeats):
    """MuJoCo C FK/Jacobian + NumPy DLS (IK_ITERS iterations) for both arms, per tick."""
    m = mujoco.MjModel.from_xml_path(str(jt.model_path("darwin")))
    d = mujoco.MjData(m)
    joints = (("j_shoulder_r", "j_high_arm_r", "j_low_arm_r"),
              ("j_shoulder_l", "j_high_arm_l", "j_low_arm_l"))
    adr = [[m.joint(j).qposadr[0] for j in arm] for arm in joints]
    dof = [[m.joint(j).dofadr[0] for j in arm] for arm in joints]
    sites = [m.site("ee_r").id, m.site("ee_l").id]
    jacp = np.zeros((3, m.nv))
    lam2 = 0.02 ** 2

    def tick():
        qq = np.array(q, float)
        for _ in range(IK_ITERS):
            for a in range(2):
                d.qpos[adr[a]] = qq[a]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            for a in range(2):
                mujoco.mj_jacSite(m, d, jacp, None, sites[a])
                J = jacp[:, dof[a]]
                e = target[a] - d.site_xpos[sites[a]]
                qq[a] = qq[a] + J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(3), e)
        return qq

    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_calls):
            tick()
        best = min(best, (time.perf_counter() - t0) / n_calls)
    return best * 1e6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--all", action="store_true", help="all five techniques")
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    techs = list(ar.TECHNIQUES) if args.all else ["NO_DOF_JIT", "ONE_DOF", "TWO_DOF"]
    P, s, o = scene()
    rows = []
    null = jax.jit(lambda x: x + 1.0)
    x0 = jnp.zeros((2, 3))
    jax.block_until_ready(null(x0))
    us0 = best_us(lambda: null(x0), args.calls, args.repeats)
    rows.append({"kernel": "reference: null jitted call (x + 1), machine load", "compile_s": 0.0,
                 "us_per_tick": us0})
    print(f"{rows[-1]['kernel']:<44} {'':17}{us0:8.1f} us/call", flush=True)
    for t in techs:
        c, us = bench_packed(t, P, s, o, args.calls, args.repeats)
        rows.append({"kernel": f"jaxtele agent_step {t} (packed)", "compile_s": c, "us_per_tick": us})
        print(f"{rows[-1]['kernel']:<44} compile {c:6.1f} s   {us:8.1f} us/tick", flush=True)
    c, us = bench_pytree("NO_DOF_JIT", P, s, o, args.calls // 3, args.repeats)
    rows.append({"kernel": "jaxtele agent_step NO_DOF_JIT (pytree args)", "compile_s": c,
                 "us_per_tick": us})
    print(f"{rows[-1]['kernel']:<44} compile {c:6.1f} s   {us:8.1f} us/tick", flush=True)
    c, us, rate = bench_batch("NO_DOF_JIT", P, s, o, 1024, 3)
    rows.append({"kernel": "jaxtele agent_step NO_DOF_JIT vmap x1024", "compile_s": c,
                 "us_per_batch": us, "agent_ticks_per_s": rate})
    print(f"{rows[-1]['kernel']:<44} compile {c:6.1f} s   {us:8.1f} us/batch "
          f"({rate:,.0f} agent-ticks/s)", flush=True)
    q = np.asarray(s.q_cmd)
    target = np.asarray(_arms.arms_fk(jnp.asarray(q + 0.05, jnp.float32)))
    us_peer = peer_mujoco_numpy(q, target, 200, args.repeats)
    rows.append({"kernel": f"peer: MuJoCo C FK/Jac + NumPy DLS ({IK_ITERS} it, 2 arms)",
                 "compile_s": 0.0, "us_per_tick": us_peer})
    print(f"{rows[-1]['kernel']:<44} {'':17}{us_peer:8.1f} us/tick", flush=True)
    worst = max(r["us_per_tick"] for r in rows if "packed" in r["kernel"])
    res = {"name": "agent", "machine": f"2-core sandbox CPU ({platform.machine()}), shared",
           "date": "2026-12-12", "jax": jax.__version__, "mujoco": mujoco.__version__,
           "ik_iters": IK_ITERS, "rows": rows, "worst_packed_us": worst,
           "target_us": 100.0, "meets_target": bool(worst < 100.0),
           "ratio_peer_over_worst_packed": us_peer / worst, "null_call_us": us0}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "agent.json").write_text(json.dumps(res, indent=2))
    lines = ["## Assistive agent tick (seed 1), both arms", "",
             "Machine: 2-core CPU of this sandbox (shared with other jobs), 2026-12-12; best of "
             f"{args.repeats} repeats; jax {jax.__version__}, mujoco {mujoco.__version__}.", "",
             "| kernel | compile (s) | µs per tick |", "|---|---|---|"]
    for r in rows:
        us = r.get("us_per_tick", r.get("us_per_batch"))
        extra = f" per batch ({r['agent_ticks_per_s']:,.0f} agent-ticks/s)" if (
            "agent_ticks_per_s" in r) else ""
        lines.append(f"| {r['kernel']} | {r['compile_s']:.1f} | {us:.1f}{extra} |")
    lines += ["", f"Worst packed tick {worst:.1f} µs (target < 100 µs: "
              f"{'met' if worst < 100 else 'NOT met'} in this run); the MuJoCo C + NumPy "
              f"kinematic core alone is {us_peer / worst:.1f}x the full jitted tick. A null "
              f"jitted call took {us0:.1f} µs in the same run (a few µs on an idle core): the "
              "sandbox was heavily loaded, so absolute times are upper bounds; quote ratios.", ""]
    (OUT / "agent.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return res


if __name__ == "__main__":
    main()
