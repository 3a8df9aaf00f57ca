"""``jaxtele demo``: the main job on the shipped tuned config.

Both seed-size Monte Carlo studies on ``tuning/configs/tuned.json``: avateering (seed 1 design,
``--users`` × ``--tries`` × 5 techniques = 375 trials) and handover (seed 2 design, ``--partners`` ×
3 postures × (5 base + 5 speeds × 3 + verbal × 5) = 525 trials; ``--quick-handover``: 7 per
posture). On a CPU they run on the C-MuJoCo path, about 1.5–2 min on 2 cores. Prints both result
tables and writes the figures and JSON into ``--out`` (default ``jaxtele_demo/``). Other sizes
and options: ``jaxtele evaluate --study avateering|handover``.
"""

from __future__ import annotations

import time
from pathlib import Path


def run_demo(out="jaxtele_demo", users: int = 15, tries: int = 5, partners: int = 7,
             seed: int = 0, config=None, progress: bool = True, handover: bool = True,
             quick_handover: bool = False) -> dict:
    """Run both quick studies; returns ``{"avateering": result, "handover": result, "files": [...]}``."""
    from jaxtele.tuning import _cache, configs, plots, report
    from jaxtele.tuning.studies import avateering_study, handover_study

    _cache.enable()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = configs.load(config)
    print(f"jaxtele demo: tuned config {config or configs.TUNED_PATH} ({cfg.get('name')})")
    t0 = time.perf_counter()
    av = avateering_study(users, tries, seed, agent_params=configs.agent_params(cfg),
                          progress=progress)
    print(report.avateering_table(av))
    files = plots.plot_avateering(av, out / "avateering.png")
    files.append(report.write_json(av, out / "avateering.json"))
    print()
    ho = None
    if handover:
        reps = dict(n_base=1, speed_reps=1, verbal_reps=1) if quick_handover else {}
        ho = handover_study(partners, seed, dmp_params=configs.dmp_params(cfg), progress=progress,
                            **reps)
        print(report.handover_table(ho))
        files += plots.plot_handover(ho, out / "handover.png")
        files.append(report.write_json(ho, out / "handover.json"))
    else:
        print("handover Monte Carlo skipped (--no-handover)")
    print()
    for f in files:
        print(f"wrote {f}")
    print(f"demo done in {time.perf_counter() - t0:.0f} s")
    return {"avateering": av, "handover": ho, "files": files}


def _cmd(args) -> int:
    if min(args.users, args.tries, args.partners) < 1:
        from jaxtele.errors import RangeError

        raise RangeError("--users, --tries and --partners must be >= 1")
    run_demo(args.out, args.users, args.tries, args.partners, args.seed, args.config,
             progress=not args.quiet, handover=not args.no_handover,
             quick_handover=args.quick_handover)
    return 0


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job: quick avateering + handover Monte Carlo")
    p.add_argument("--out", default="jaxtele_demo", help="folder for the plots and JSON")
    p.add_argument("--users", type=int, default=15, help="avateering users (x 5 techniques; seed: 15)")
    p.add_argument("--tries", type=int, default=5, help="tries per technique and user (seed: 5)")
    p.add_argument("--partners", type=int, default=7,
                   help="handover partners (x 3 postures x 25 trials; seed: 7)")
    p.add_argument("--quick-handover", action="store_true",
                   help="handover: 7 trials per posture (1 base, 5 speeds, 1 verbal) instead of 25")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="tuned config ('default' = embedded defaults)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-handover", action="store_true", help="skip the handover study")
    p.set_defaults(func=_cmd)
