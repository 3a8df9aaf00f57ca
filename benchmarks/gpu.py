"""GPU benchmark suite (issue 9): kernels at the batch sizes that fill the card, vs peers and ceilings.

Usage (on the device machine, after ``source benchmarks/device_setup.sh``)::

    python3 benchmarks/gpu.py --json $OUT/gpu.json [--only fk,ik,dmp] [--quick]

For each kernel it reports time, throughput, XLA's own count of FLOPs and bytes accessed for the
compiled program (``compiled.cost_analysis()``; XLA counts a loop body once, so loop kernels are
scaled by their trip count — an upper bound on bytes, since loop-carried state stays on chip), and achieved/ceiling = max(FLOP/s / peak FLOP/s,
bytes/s / peak bandwidth). Ceilings: the measured device-to-device copy bandwidth of this card
(timed here) and the vendor's FP32 non-tensor peak (H100 SXM 67 TFLOP/s, H200 the same silicon).
pytorch-kinematics runs on the same GPU as the FK/Jacobian peer.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxtele as jt

PEAK_FP32 = {"H100": 67e12, "H200": 67e12}


def _sync(x):
    return jax.block_until_ready(x)


def _time(f, *args, repeat=5):
    _sync(f(*args))
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        _sync(f(*args))
        ts.append(time.perf_counter() - t0)
    return min(ts)


def _cost(f, *args):
    try:
        c = jax.jit(f).lower(*args).compile().cost_analysis()
        if isinstance(c, list):
            c = c[0]
        return float(c.get("flops", np.nan)), float(c.get("bytes accessed", np.nan))
    except Exception:
        return float("nan"), float("nan")


def measured_bandwidth():
    x = jnp.ones((1 << 28,), jnp.float32)  # 1 GiB
    f = jax.jit(lambda a: a * 1.0000001)
    t = _time(f, x)
    return 2 * x.nbytes / t  # read + write


def row(name, batch, seconds, flops, nbytes, bw, peak, extra=None):
    r = {"kernel": name, "batch": batch, "seconds": seconds, "per_s": batch / seconds,
         "flops": flops, "bytes": nbytes, "flop_per_s": flops / seconds,
         "bytes_per_s": nbytes / seconds,
         "ratio_to_ceiling": max(flops / seconds / peak, nbytes / seconds / bw)}
    if extra:
        r.update(extra)
    return r


def bench_fk(batches, bw, peak):
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    f = jax.vmap(jt.fk_jacobian, in_axes=(None, 0))
    out = []
    for b in batches:
        qs = jt.random_configurations(ch, jax.random.PRNGKey(0), b)
        t0 = time.perf_counter()
        jf = jax.jit(f)
        _sync(jf(ch, qs))
        comp = time.perf_counter() - t0
        t = _time(jf, ch, qs)
        fl, by = _cost(f, ch, qs)
        peer = None
        try:
            import pytorch_kinematics as pk
            import torch

            c = pk.build_serial_chain_from_urdf(jt.urdf_path("lwr4").read_text(), "ee").to(device="cuda")
            th = torch.rand(b, 7, device="cuda") * 2 - 1

            def run(c=c, th=th):
                with torch.no_grad():
                    c.forward_kinematics(th, end_only=True).get_matrix()
                    c.jacobian(th)
                torch.cuda.synchronize()

            run()
            tp = min(_wall(run) for _ in range(3))
            peer = {"pk_seconds": tp, "pk_per_s": b / tp, "speedup_vs_pk": tp / t}
            del th, c
            torch.cuda.empty_cache()
        except Exception as e:  # OOM at the largest batch, or torch missing
            peer = {"pk_error": type(e).__name__}
        out.append(row("fk_jacobian_lwr4", b, t, fl, by, bw, peak, {"compile_s": comp, **peer}))
        print(out[-1])
    return out


def _wall(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench_ik(batches, bw, peak):
    from jaxtele.ik import dls_solve

    ch = jt.load_chain("lwr4").astype(jnp.float32)
    out = []
    for b in batches:
        k1, k2 = jax.random.split(jax.random.PRNGKey(1))
        qt = jt.random_configurations(ch, k1, b)
        q0 = jt.random_configurations(ch, k2, b)
        tgt = jax.vmap(lambda q: jt.fk(ch, q)[0])(qt)
        for early in (True, False):
            f = jax.vmap(lambda q, p, early=early: dls_solve(ch, q, p, max_iters=100, tol=1e-3,
                                                           early_exit=early))
            jf = jax.jit(f)
            res = _sync(jf(q0, tgt))
            t = _time(jf, q0, tgt, repeat=3)
            fl, by = _cost(f, q0, tgt)
            # XLA counts a while/scan body once: scale by the iterations actually run
            iters = float(jnp.max(res.iters)) if early else 100.0
            fl, by = fl * iters, by * iters
            out.append(row("dls_ik_position_lwr4" + ("" if early else "_fixed100"), b, t, fl, by, bw,
                           peak, {"success": float(jnp.mean(res.converged)),
                                  "mean_iters": float(jnp.mean(res.iters))}))
            print(out[-1])
    return out


def bench_dmp(batches, bw, peak):
    d, T = 10, 1001
    p = jt.handover_dmp(d, 50)
    p = p._replace(weights=jax.random.normal(jax.random.PRNGKey(2), p.weights.shape) * 10.0)
    out = []
    for b in batches:
        x0 = jnp.zeros((b, d))
        goals = jnp.broadcast_to(jnp.linspace(0.0, 1.0, T)[:, None], (T, d))
        gb = jnp.broadcast_to(goals, (b, T, d)) * jax.random.uniform(jax.random.PRNGKey(3), (b, 1, d))
        f = jax.vmap(lambda x, g: jt.dmp_rollout(p, x, g, 0.001))
        jf = jax.jit(f)
        t = _time(jf, x0, gb, repeat=3)
        fl, by = _cost(f, x0, gb)
        fl, by = fl * (T - 1), by * (T - 1)  # the scan body is counted once by XLA
        out.append(row("dmp_rollout_10d_1001", b, t, fl, by, bw, peak))
        print(out[-1])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default="benchmarks/results/gpu.json")
    ap.add_argument("--only", default="fk,ik,dmp")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    dev = jax.devices()[0]
    kind = dev.device_kind
    peak = next((v for k, v in PEAK_FP32.items() if k in kind), 67e12)
    bw = measured_bandwidth()
    print(f"device {kind}, measured copy bandwidth {bw / 1e12:.2f} TB/s, FP32 peak {peak / 1e12:.0f} TFLOP/s")
    res = {"device": kind, "bandwidth_Bps": bw, "peak_fp32": peak, "date": time.strftime("%Y-%m-%d"),
           "jax": jax.__version__, "rows": []}
    only = set(args.only.split(","))
    q = args.quick
    if "fk" in only:
        res["rows"] += bench_fk([10**5, 10**6] if q else [10**5, 10**6, 10**7], bw, peak)
    if "ik" in only:
        res["rows"] += bench_ik([10**4] if q else [10**4, 10**5, 10**6], bw, peak)
    if "dmp" in only:
        res["rows"] += bench_dmp([10**3] if q else [10**3, 10**4, 10**5], bw, peak)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main()
