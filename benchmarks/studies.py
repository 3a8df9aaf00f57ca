"""Monte Carlo study throughput: jaxtele's batched studies (C-MuJoCo lockstep or MJX) vs serial C MuJoCo.

Measures, in one process:

* the avateering study (seed 1 design, ``--users`` × ``--tries`` × 5 techniques; default the
  seed's 375 trials) end to end: wall time (first call, incl. compile) and trials/s (second call);
* the handover study (seed 2 design, ``--partners`` × 75 trials; default a reduced 1-partner
  design of 21 trials unless ``--full-handover``);
* the peer: the same plank trial (open-loop scripted commands) stepped serially in C MuJoCo
  (``jaxtele.sim.plank.rollout_commands_c``) — trials/s of a plain MuJoCo loop on this CPU.

Writes ``benchmarks/results/studies.json`` and prints a table. On the device (GPU) run with e.g.
``--users 2000 --tries 10`` (100 000 trials) and ``--batch-size`` to bound memory.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--users", type=int, default=15)
    ap.add_argument("--tries", type=int, default=5)
    ap.add_argument("--partners", type=int, default=1)
    ap.add_argument("--full-handover", action="store_true")
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=1, help="timed repetitions (best is kept)")
    ap.add_argument("--peer-trials", type=int, default=3)
    ap.add_argument("--backend", default="auto", choices=("auto", "c", "mjx"),
                    help="physics of the studies (auto: C MuJoCo on a CPU-only JAX, else MJX)")
    ap.add_argument("--skip-handover", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "studies.json"))
    a = ap.parse_args(argv)

    import jax
    from jaxtele.tuning import _cache, configs

    _cache.enable()
    from jaxtele.tuning.studies import avateering_study, handover_study

    cfg = configs.load()
    rows = []
    res = {"machine": platform.platform(), "device": str(jax.devices()[0]),
           "jax": jax.__version__, "date": time.strftime("%Y-%m-%d")}

    def timed(fn):
        t0 = time.perf_counter()
        r = fn()
        first = time.perf_counter() - t0
        best = None
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            r = fn()
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        return r, first, best

    ap_ = configs.agent_params(cfg)
    r, first, best = timed(lambda: avateering_study(a.users, a.tries, 0, agent_params=ap_,
                                                    batch_size=a.batch_size, backend=a.backend))
    n = r["n"]
    be = r["timing"].get("backend", a.backend)
    res["avateering"] = {"trials": n, "first_call_s": first, "steady_s": best,
                         "trials_per_s": n / best, "backend": be,
                         "grasp_rate": {k: v["grasp_rate"] for k, v in r["techniques"].items()},
                         "release_rate": {k: v["release_rate"] for k, v in r["techniques"].items()},
                         "success_rate": {k: v["release_rate_all"]
                                          for k, v in r["techniques"].items()},
                         "agent_beats_free_holm": r.get("agent_beats_free_holm")}
    rows.append((f"avateering study ({be}, batched)", n, first, best, n / best))

    if not a.skip_handover:
        kw = {} if a.full_handover else dict(n_base=1, speed_reps=1, verbal_reps=1)
        dp = configs.dmp_params(cfg)
        r, first, best = timed(lambda: handover_study(a.partners, 0, dmp_params=dp,
                                                      batch_size=a.batch_size, backend=a.backend,
                                                      **kw))
        n = r["n"]
        be = r["timing"].get("backend", a.backend)
        res["handover"] = {"trials": n, "first_call_s": first, "steady_s": best,
                           "trials_per_s": n / best, "success_rate": r["success_rate"],
                           "backend": be}
        rows.append((f"handover study ({be}, batched)", n, first, best, n / best))

    from jaxtele.sim import plank

    q0, cmds = plank.scripted_commands("perfect", duration=12.0)
    t0 = time.perf_counter()
    for _ in range(a.peer_trials):
        plank.rollout_commands_c(q0, cmds)
    dt = time.perf_counter() - t0
    res["peer_c_mujoco_plank"] = {"trials": a.peer_trials, "seconds": dt,
                                  "trials_per_s": a.peer_trials / dt,
                                  "note": "open-loop scripted 12 s plank trial, serial C MuJoCo "
                                          "(no agent, no sensor model)"}
    rows.append(("peer: C MuJoCo plank trial (serial)", a.peer_trials, dt, dt, a.peer_trials / dt))

    print(f"{'what':<40}{'trials':>8}{'first s':>10}{'steady s':>10}{'trials/s':>10}")
    for w, n, f, b, tps in rows:
        print(f"{w:<40}{n:>8}{f:>10.1f}{b:>10.1f}{tps:>10.2f}")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
