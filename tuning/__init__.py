"""jaxtele.tuning: optax fits, Monte Carlo studies of the seeds' designs, statistics, plots.

* :mod:`~jaxtele.tuning.stats` — RM-ANOVA (Mauchly, GG/HF), paired t + Holm, Kruskal–Wallis,
  Spearman, Friedman, mean ± sd, bootstrap CIs.
* :mod:`~jaxtele.tuning.designs` — the seeds' trial tables (randomised unique orders, base trials).
* :mod:`~jaxtele.tuning.studies` — :func:`avateering_study`, :func:`handover_study` (JSON-ready).
* :mod:`~jaxtele.tuning.fit` — the optax harness (:func:`optimize`, checkpoints, loss curves).
* :mod:`~jaxtele.tuning.fits` — :func:`fit_dmp`, :func:`fit_gate`; :mod:`~jaxtele.tuning.agent_fit`
  — :func:`fit_agent` on the differentiable surrogate, :func:`evaluate_holdout` in MJX.
* :mod:`~jaxtele.tuning.plots`, :mod:`~jaxtele.tuning.report`, :mod:`~jaxtele.tuning.configs`.
"""

from jaxtele.tuning import designs, stats
from jaxtele.tuning.designs import avateering_design, handover_design
from jaxtele.tuning.fit import FitResult, load_params, optimize, save_params
from jaxtele.tuning.fits import fit_dmp, fit_gate
from jaxtele.tuning.studies import avateering_study, handover_study

__all__ = [
    "FitResult", "avateering_design", "avateering_study", "designs", "fit_dmp", "fit_gate",
    "handover_design", "handover_study", "load_params", "optimize", "save_params", "stats",
]
