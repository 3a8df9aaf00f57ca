"""Sharded = unsharded on 8 forced CPU devices (run in a subprocess: the flag must precede JAX init)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

_SCRIPT = textwrap.dedent("""
    import json, jax, jax.numpy as jnp, numpy as np
    import jaxtele as jt
    from jaxtele.parallel import sharded_map, device_summary
    assert len(jax.devices()) == 8, jax.devices()
    ch = jt.load_chain("lwr4")
    # 1) batched FK + Jacobian over 1003 configurations (not a multiple of 8: padding path)
    qs = jt.random_configurations(ch, jax.random.PRNGKey(0), 1003)
    ref = jax.jit(jax.vmap(jt.fk_jacobian, in_axes=(None, 0)))(ch, qs)
    out = sharded_map(jt.fk_jacobian, ch, qs, in_axes=(None, 0))
    same_fk = all(bool(jnp.array_equal(a, b)) for a, b in zip(ref, out))
    # 2) a seeded Monte Carlo: per-trial keys split before sharding, noisy reach success
    def trial(key, radius):
        q = jax.random.uniform(key, (7,), minval=-1.0, maxval=1.0)
        p = jt.fk(ch, q)[0]
        noise = 0.01 * jax.random.normal(jax.random.fold_in(key, 1), (3,))
        return jnp.linalg.norm(p + noise) < radius
    keys = jax.random.split(jax.random.PRNGKey(42), 4099)
    r = jnp.float32(0.9)
    ref_mc = jax.jit(jax.vmap(trial, in_axes=(0, None)))(keys, r)
    out_mc = sharded_map(trial, keys, r, in_axes=(0, None))
    # 3) shard_batch: inputs placed sharded, an existing jit(vmap) kernel follows the sharding
    from jaxtele.parallel import shard_batch
    f = jax.jit(jax.vmap(trial, in_axes=(0, None)))
    ks = shard_batch(keys[:4096])
    out_sb = f(ks, r)
    sharded = len(out_sb.sharding.device_set) == 8
    same_sb = bool(jnp.array_equal(out_sb, ref_mc[:4096]))
    print(json.dumps({"same_sb": same_sb, "sb_sharded": sharded, "same_fk": same_fk, "same_mc": bool(jnp.array_equal(ref_mc, out_mc)),
                      "rate": float(out_mc.mean()), "shape": list(out[2].shape),
                      "devices": device_summary()["n_devices"]}))
""")


def test_sharded_equals_unsharded_on_8_cpu_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8").strip()
    env["JAX_PLATFORMS"] = "cpu"
    res = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["devices"] == 8
    assert out["shape"] == [1003, 6, 7]
    assert out["same_fk"] and out["same_mc"] and out["same_sb"] and out["sb_sharded"]
    assert 0.0 < out["rate"] < 1.0  # the check is not vacuous


def test_single_device_sharded_map_matches_vmap():
    import jax
    import jax.numpy as jnp

    import jaxtele as jt
    from jaxtele.parallel import sharded_map

    ch = jt.load_chain("darwin_right_arm")
    qs = jt.random_configurations(ch, jax.random.PRNGKey(3), 37)
    a = sharded_map(lambda q: jt.fk(ch, q)[0], qs)
    b = jax.vmap(lambda q: jt.fk(ch, q)[0])(qs)
    assert a.shape == (37, 3)
    assert bool(jnp.allclose(a, b, atol=1e-6))


def _run_on_cpu_devices(script: str, n: int) -> dict:
    """Run ``script`` in a fresh process on ``n`` forced CPU devices; its last stdout line (JSON)."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={n}"
    env["JAX_PLATFORMS"] = "cpu"
    res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=1800)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


_PLANK_SCRIPT = textwrap.dedent("""
    import json, jax, numpy as np
    from jaxtele.sim import users as U, trials as T
    us = U.sample_users(jax.random.PRNGKey(0), 8)
    res = T.run_plank_trials(jax.random.PRNGKey(1), "FREE", None, us, 1, duration=0.5,
                             return_logs=True, backend="mjx")
    print(json.dumps({"n_dev": len(jax.devices()),
                      "outcome": np.asarray(res.outcome).tolist(),
                      "plank": np.asarray(res.logs.plank_pos)[:, 0, -1].tolist()}))
""")


@pytest.mark.slow
def test_plank_trials_sharded_equal_unsharded():
    """The MJX plank runner on 8 forced CPU devices gives the one-device results (same seed)."""
    outs = [_run_on_cpu_devices(_PLANK_SCRIPT, n) for n in (1, 8)]
    assert [o["n_dev"] for o in outs] == [1, 8]
    assert outs[0]["outcome"] == outs[1]["outcome"]
    np.testing.assert_allclose(outs[0]["plank"], outs[1]["plank"], atol=1e-6)


_HANDOVER_SCRIPT = textwrap.dedent("""
    import json, jax, numpy as np
    from jaxtele.sim import handover as H, partners as PT
    ps = PT.sample_partners(jax.random.PRNGKey(0), 8)
    one = lambda i: jax.tree.map(lambda x: x[i], ps)
    trs = [PT.partner_trial(one(i), jax.random.PRNGKey(i), 1.0, 0, False, 60, H.DT_TICK)
           for i in range(8)]
    batch = jax.tree.map(lambda *x: np.stack(x), *trs)
    logs, res = H.rollout_handover(batch, backend="mjx")
    print(json.dumps({"n_dev": len(jax.devices()),
                      "outcome": np.asarray(res.outcome).tolist(),
                      "x": np.asarray(logs.x_rob)[:, -1].tolist()}))
""")


@pytest.mark.slow
def test_handover_mjx_sharded_equal_unsharded():
    """The MJX handover batch on 8 forced CPU devices gives the one-device results."""
    outs = [_run_on_cpu_devices(_HANDOVER_SCRIPT, n) for n in (1, 8)]
    assert [o["n_dev"] for o in outs] == [1, 8]
    assert outs[0]["outcome"] == outs[1]["outcome"]
    np.testing.assert_allclose(outs[0]["x"], outs[1]["x"], atol=1e-5)
