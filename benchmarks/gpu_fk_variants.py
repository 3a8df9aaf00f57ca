"""Profile-driven FK fix (issue 9): where does FK+Jacobian lose on the GPU?

XLA's cost analysis of the vmapped kernel reports ~2.5 kB of memory traffic per evaluation while
the inputs+outputs are 244 B: the small (B, 3, 3) matrix products lower to batched dot_general
kernels that XLA does not fuse with the surrounding elementwise ops, so every intermediate frame
goes through HBM. This script compares, at the same batch:
  * "dot":      the shipped kernel (jnp @ on 3x3, vmapped),
  * "colcombo": products written as column combinations (slices + multiply-add, fusible),
and reports time, evals/s and XLA bytes per eval. Usage: python3 benchmarks/gpu_fk_variants.py
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp

import jaxtele as jt
from jaxtele.kinematics import chain as C


def mv(R, v):
    return R[:, 0] * v[0] + R[:, 1] * v[1] + R[:, 2] * v[2]


def mm(A, B):
    return jnp.stack([mv(A, B[:, j]) for j in range(3)], axis=1)


def fk_jacobian_colcombo(chain, q):
    p = jnp.zeros(3, q.dtype)
    R = jnp.eye(3, dtype=q.dtype)
    anchors, axes = [], []
    for i in range(chain.n):
        p = p + mv(R, chain.pre_pos[i])
        R = mm(R, chain.pre_rot[i])
        a = chain.axis[i]
        anchors.append(p)
        axes.append(mv(R, a))
        R = mm(R, C._rotation(a, q[i] - chain.qpos0[i]))
    p = p + mv(R, chain.pre_pos[-1])
    R = mm(R, chain.pre_rot[-1])
    cols = [jnp.cross(axes[i], p - anchors[i]) for i in range(chain.n)]
    J = jnp.concatenate([jnp.stack(cols, 1), jnp.stack(axes, 1)], 0)
    return p, R, J


def main():
    ch = jt.load_chain("lwr4").astype(jnp.float32)
    out = []
    for b in (10**6, 4 * 10**6):
        qs = jt.random_configurations(ch, jax.random.PRNGKey(0), b)
        ref = None
        for name, fn in (("dot", jt.fk_jacobian), ("colcombo", fk_jacobian_colcombo)):
            f = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
            t0 = time.perf_counter()
            r = jax.block_until_ready(f(ch, qs))
            comp = time.perf_counter() - t0
            ts = []
            for _ in range(5):
                t0 = time.perf_counter()
                jax.block_until_ready(f(ch, qs))
                ts.append(time.perf_counter() - t0)
            c = f.lower(ch, qs).compile().cost_analysis()
            c = c[0] if isinstance(c, list) else c
            err = 0.0 if ref is None else float(jnp.abs(r[2] - ref[2]).max())
            ref = r if ref is None else ref
            out.append({"variant": name, "batch": b, "seconds": min(ts), "per_s": b / min(ts),
                        "bytes_per_eval": c["bytes accessed"] / b, "compile_s": comp,
                        "max_abs_diff_vs_dot": err})
            print(out[-1], flush=True)
    if len(sys.argv) > 1:
        open(sys.argv[1], "w").write(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
