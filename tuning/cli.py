"""``jaxtele evaluate`` and ``jaxtele fit``.

::

    jaxtele evaluate --study avateering [--users 15 --tries 5 --seed 0] --json OUT [--plot PNG]
    jaxtele evaluate --study handover   [--users 7 --seed 0 --backend auto|c|mjx] --json OUT [--plot PNG]
    (--backend applies to both studies: C MuJoCo on a CPU-only JAX, MJX with an accelerator)
    jaxtele fit dmp   [--demos 24 --steps 300 --seed 0] --out DIR [--config-out tuned.json]
    jaxtele fit gate  [--demos 24 --steps 200 --seed 0] --out DIR [--config-out tuned.json]
    jaxtele fit agent --technique NO_DOF [--users 16 --steps 150 --seed 0] --out DIR

For the handover study ``--users`` is the number of partners. ``--config`` picks the tuned config
(default: the shipped ``tuning/configs/tuned.json``; ``--config default`` = the embedded
defaults). ``fit`` writes ``DIR/params_*.npz|json`` checkpoints, ``DIR/losses.json``,
``DIR/loss.png`` and ``DIR/result.json``; ``--config-out`` also writes a tuned config with the
fitted values merged in.
"""

from __future__ import annotations

import json
from pathlib import Path

from jaxtele.errors import ConfigError, UnknownNameError

STUDIES = ("avateering", "handover")
FITS = ("dmp", "gate", "agent")


def _pos_int(name):
    def f(s):
        try:
            v = int(s)
        except ValueError:
            raise ConfigError(f"{name}: expected an integer, got {s!r}") from None
        if v < 1:
            raise ConfigError(f"{name}: must be >= 1, got {v}")
        return v
    return f


def _cmd_evaluate(args) -> int:
    from jaxtele.tuning import _cache, configs, report
    from jaxtele.tuning.studies import avateering_study, handover_study

    _cache.enable()
    if args.study not in STUDIES:
        raise UnknownNameError(f"--study: unknown study {args.study!r}; expected one of {STUDIES}")
    cfg = configs.load(args.config)
    if args.study == "avateering":
        res = avateering_study(args.users or 15, args.tries or 5, args.seed,
                               agent_params=configs.agent_params(cfg),
                               batch_size=args.batch_size, progress=not args.quiet,
                               backend=args.backend)
        table = report.avateering_table(res)
    else:
        res = handover_study(args.users or 7, args.seed, dmp_params=configs.dmp_params(cfg),
                             batch_size=args.batch_size, progress=not args.quiet,
                             backend=args.backend)
        table = report.handover_table(res)
    res["config"] = {"path": str(args.config or configs.TUNED_PATH), "name": cfg.get("name")}
    plots = []
    if args.plot:
        from jaxtele.tuning import plots as pl

        plots = (pl.plot_avateering if args.study == "avateering" else pl.plot_handover)(res, args.plot)
        res["plots"] = plots
    if args.json:
        report.write_json(res, args.json)
    print(table)
    for p in plots:
        print(f"wrote {p}")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def _cmd_fit(args) -> int:
    from jaxtele.tuning import configs, fits, plots
    from jaxtele.tuning.report import write_json

    if args.what not in FITS:
        raise UnknownNameError(f"fit: unknown target {args.what!r}; expected one of {FITS}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    cfg = configs.load(args.config)
    if args.what == "dmp":
        r = fits.fit_dmp(args.demos, steps=args.steps or 300, seed=args.seed, progress=progress,
                         checkpoint_dir=out, lr=args.lr or 0.02)
        summary = {"fit": "dmp", "rmse_initial_m": r.rmse0_m, "rmse_m": r.rmse_m,
                   "rmse_holdout_m": r.rmse_holdout_m, "mu_s": r.mu_s,
                   "sigma": float(r.params.sigma), "Kv": float(r.params.Kv),
                   "demo_transition_s": r.transition_s}
        cfg = configs.merge_dmp(cfg, r.params)
        losses = r.fit.losses
    elif args.what == "gate":
        r = fits.fit_gate(args.demos, steps=args.steps or 200, seed=args.seed, progress=progress,
                          checkpoint_dir=out, lr=args.lr or 0.02,
                          base=configs.dmp_params(cfg))
        summary = {"fit": "gate", "mu": float(r.params.mu), "sigma": float(r.params.sigma),
                   "tau_s": float(r.params.tau), "mu_s": r.mu_s, "sigma_s": r.sigma_s,
                   "dmp_transition_s": r.dmp_transition_s,
                   "dmp_transition_initial_s": r.dmp_transition0_s,
                   "human_transition_s": r.human_transition_s,
                   "rms_share_error": r.rms_share_error}
        cfg = configs.merge_gate(cfg, r.params)
        losses = r.fit.losses
    else:
        from jaxtele.tuning import agent_fit

        r = agent_fit.fit_agent(args.technique, n_users=args.users or 16,
                                steps=args.steps or 150, seed=args.seed, lr=args.lr or 0.03,
                                progress=progress, checkpoint_dir=out,
                                init=configs.agent_params(cfg))
        summary = {"fit": "agent", **r.summary}
        if not args.no_eval:
            summary["holdout"] = agent_fit.evaluate_holdout(
                args.technique, r.params, configs.agent_params(cfg), n_users=args.eval_users,
                tries=args.eval_tries, seed=args.seed + 1, progress=progress)
        cfg = configs.merge_agent(cfg, r.params, technique=args.technique)
        losses = r.fit.losses
    summary["steps"] = int(len(losses))
    summary["loss_initial"] = float(losses[0])
    summary["loss_final"] = float(losses[-1])
    summary["seed"] = args.seed
    summary["loss_png"] = plots.plot_losses(losses, out / "loss.png", title=f"fit {args.what}")
    write_json(summary, out / "result.json")
    if args.config_out:
        configs.save(cfg, args.config_out)
        summary["config_out"] = str(args.config_out)
    print(json.dumps({k: v for k, v in summary.items() if not isinstance(v, dict)}, indent=1))
    if "holdout" in summary:
        print("held-out users:", json.dumps(summary["holdout"], indent=1))
    return 0


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="run a Monte Carlo study (seed 1 avateering / seed 2 handover)")
    p.add_argument("--study", required=True, help="avateering | handover")
    p.add_argument("--users", type=_pos_int("--users"), default=None,
                   help="users (avateering, default 15) or partners (handover, default 7)")
    p.add_argument("--tries", type=_pos_int("--tries"), default=None,
                   help="tries per technique and user (avateering, default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, metavar="OUT", help="write the result JSON here")
    p.add_argument("--plot", default=None, metavar="PNG", help="write the figures (PNG) here")
    p.add_argument("--config", default=None, help="tuned config JSON ('default' = embedded defaults)")
    p.add_argument("--batch-size", type=_pos_int("--batch-size"), default=None)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--backend", default="auto", choices=("auto", "c", "mjx"),
                   help="handover physics: C MuJoCo, MJX, or auto (C on a CPU-only JAX)")
    p.set_defaults(func=_cmd_evaluate)

    f = sub.add_parser("fit", help="fit DMP / gate / agent parameters with optax")
    f.add_argument("what", help="dmp | gate | agent")
    f.add_argument("--out", default="fit_out", help="folder for checkpoints, losses, loss.png")
    f.add_argument("--steps", type=_pos_int("--steps"), default=None)
    f.add_argument("--lr", type=float, default=None)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--demos", type=_pos_int("--demos"), default=24,
                   help="synthetic demonstrations (dmp, gate)")
    f.add_argument("--technique", default="NO_DOF", help="agent technique to fit (agent)")
    f.add_argument("--users", type=_pos_int("--users"), default=None,
                   help="synthetic training users (agent)")
    f.add_argument("--eval-users", type=_pos_int("--eval-users"), default=15,
                   help="held-out users of the hard MJX evaluation (agent)")
    f.add_argument("--eval-tries", type=_pos_int("--eval-tries"), default=5)
    f.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation (agent)")
    f.add_argument("--config", default=None, help="starting tuned config")
    f.add_argument("--config-out", default=None, help="write the updated tuned config here")
    f.add_argument("--quiet", action="store_true")
    f.set_defaults(func=_cmd_fit)
