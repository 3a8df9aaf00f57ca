"""FK + Jacobian throughput and latency: jaxtele (JAX, jit+vmap) vs pytorch-kinematics, one process.

Usage: python benchmarks/kinematics.py [--batches 1,1000,100000] [--repeat 5] [--json PATH]

Both sides compute, for the KUKA LWR4+ flange, the site pose (4x4 / pos+rot) and the (6, 7)
geometric Jacobian. pytorch-kinematics uses the shipped URDF of the same robot. Timings are the
best of ``--repeat`` runs after a warm-up (compile time reported separately).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxtele as jt


def _best(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def bench_jax(batch, repeat, device=None):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    qs = jt.random_configurations(ch, jax.random.PRNGKey(0), batch)
    if device is not None:
        qs = jax.device_put(qs, device)
    f = jax.jit(jax.vmap(jt.fk_jacobian, in_axes=(None, 0)))
    t0 = time.perf_counter()
    jax.block_until_ready(f(ch, qs))
    compile_s = time.perf_counter() - t0
    t = _best(lambda: jax.block_until_ready(f(ch, qs)), repeat)
    return {"seconds": t, "compile_s": compile_s, "per_s": batch / t}


def bench_jax_single_latency(repeat=2000):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    f = jax.jit(jt.fk_jacobian)
    q = jnp.zeros(7, jnp.float32)
    jax.block_until_ready(f(ch, q))
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(ch, q))
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts)
    return {"p50_us": float(np.median(ts) * 1e6), "min_us": float(ts.min() * 1e6)}


def bench_pk(batch, repeat, device="cpu"):
    try:
        import pytorch_kinematics as pk
        import torch
    except ImportError:
        return None
    c = pk.build_serial_chain_from_urdf(jt.urdf_path("lwr4").read_text(), "ee").to(device=device)
    th = torch.rand(batch, 7, device=device) * 2 - 1

    def run():
        with torch.no_grad():
            c.forward_kinematics(th, end_only=True).get_matrix()
            c.jacobian(th)
        if device != "cpu":
            torch.cuda.synchronize()

    run()
    t = _best(run, repeat)
    return {"seconds": t, "per_s": batch / t}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batches", default="1,1000,100000")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", default="benchmarks/results/kinematics.json")
    ap.add_argument("--gpu", action="store_true", help="also run pytorch-kinematics on CUDA")
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    backend = jax.default_backend()
    rows = []
    print(f"# FK+Jacobian, KUKA LWR4+, float32, JAX backend={backend}, {platform.processor() or platform.machine()}")
    print(f"{'batch':>8} | {'jaxtele ms':>11} {'evals/s':>10} {'compile s':>9} | "
          f"{'pk eager ms':>11} {'evals/s':>10} | {'ratio':>7}")
    for b in batches:
        rj = bench_jax(b, args.repeat)
        rp = bench_pk(b, max(1, args.repeat if b <= 1000 else 3),
                      device="cuda" if (args.gpu and backend == "gpu") else "cpu")
        ratio = rp["seconds"] / rj["seconds"] if rp else float("nan")
        rows.append({"batch": b, "jaxtele": rj, "pytorch_kinematics": rp, "speedup": ratio})
        print(f"{b:>8} | {rj['seconds'] * 1e3:>11.3f} {rj['per_s']:>10.3g} {rj['compile_s']:>9.2f} | "
              f"{(rp['seconds'] * 1e3 if rp else float('nan')):>11.3f} "
              f"{(rp['per_s'] if rp else float('nan')):>10.3g} | {ratio:>6.1f}x")
    lat = bench_jax_single_latency()
    print(f"single jitted fk_jacobian call (batch 1, dispatch included): p50 {lat['p50_us']:.1f} us, "
          f"min {lat['min_us']:.1f} us")
    out = {"benchmark": "kinematics", "backend": backend, "date": time.strftime("%Y-%m-%d"),
           "machine": platform.platform(), "rows": rows, "single_call": lat}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2))
    print(json.dumps({"speedup_at_max_batch": rows[-1]["speedup"], "single_call_us": lat["p50_us"]}))
    return out


if __name__ == "__main__":
    main()
