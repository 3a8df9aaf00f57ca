"""``jaxtele demo``: the main job on embedded defaults.

For now: load both robots, print their chains, and run a batched FK/Jacobian check against MuJoCo
with timing. (The avateering + handover Monte Carlo replaces this once the studies exist.)
"""

from __future__ import annotations

import time


def run_kinematics_demo(batch: int = 10_000) -> dict:
    import jax
    import mujoco
    import numpy as np

    import jaxtele as jt

    out = {}
    for name, model in (("lwr4", "lwr4"), ("darwin_right_arm", "darwin"), ("darwin_left_arm", "darwin")):
        ch = jt.load_chain(name)
        print(ch.describe())
        qs = jt.random_configurations(ch, jax.random.PRNGKey(0), batch)
        f = jax.jit(jax.vmap(jt.fk_jacobian, in_axes=(None, 0)))
        t0 = time.perf_counter()
        jax.block_until_ready(f(ch, qs))
        t_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        p, R, J = jax.block_until_ready(f(ch, qs))
        t_run = time.perf_counter() - t0
        m = mujoco.MjModel.from_xml_path(str(jt.model_path(model)))
        d = mujoco.MjData(m)
        sid = m.site(ch.site_name).id
        err = 0.0
        for k in range(0, batch, max(1, batch // 100)):
            for i, jn in enumerate(ch.joint_names):
                d.qpos[m.joint(jn).qposadr[0]] = float(qs[k, i])
            mujoco.mj_kinematics(m, d)
            err = max(err, float(np.abs(np.asarray(p[k]) - d.site_xpos[sid]).max()))
        print(f"  batched fk+jacobian: {batch} configs in {t_run * 1e3:.2f} ms "
              f"({batch / t_run:.3g}/s, compile {t_compile:.2f} s); max |p - MuJoCo| = {err:.2e} m\n")
        out[name] = {"batch": batch, "seconds": t_run, "compile_s": t_compile, "max_err_m": err}
    return out


def _cmd(args) -> int:
    run_kinematics_demo()
    return 0


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job on embedded defaults")
    p.set_defaults(func=_cmd)
