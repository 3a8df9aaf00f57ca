"""``jaxtele demo``: the main job on the shipped tuned config.

A quick avateering Monte Carlo (seed 1 design, reduced: ``--users`` × ``--tries`` × 5 techniques)
and a quick handover Monte Carlo (seed 2 design, reduced: ``--partners`` × 3 postures × (1 base +
5 speeds + 1 verbal)) on ``tuning/configs/tuned.json``; prints both result
tables and writes the figures and JSON results into ``--out`` (default ``jaxtele_demo/``).
The full seed-size studies are ``jaxtele evaluate --study avateering|handover``.
"""

from __future__ import annotations

import time
from pathlib import Path


def run_demo(out="jaxtele_demo", users: int = 10, tries: int = 3, partners: int = 2,
             seed: int = 0, config=None, progress: bool = True, handover: bool = True) -> dict:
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
        ho = handover_study(partners, seed, dmp_params=configs.dmp_params(cfg), n_base=1,
                            speed_reps=1, verbal_reps=1, progress=progress)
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
    run_demo(args.out, args.users, args.tries, args.partners, args.seed, args.config,
             progress=not args.quiet, handover=not args.no_handover)
    return 0


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job: quick avateering + handover Monte Carlo")
    p.add_argument("--out", default="jaxtele_demo", help="folder for the plots and JSON")
    p.add_argument("--users", type=int, default=10, help="avateering users (x 5 techniques)")
    p.add_argument("--tries", type=int, default=3, help="tries per technique and user")
    p.add_argument("--partners", type=int, default=2, help="handover partners (x 3 postures x 7)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="tuned config ('default' = embedded defaults)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-handover", action="store_true", help="skip the handover study")
    p.set_defaults(func=_cmd)
