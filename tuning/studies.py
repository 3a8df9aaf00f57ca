"""Monte Carlo studies: the seeds' designs run in batch, analysed as the seeds analyse them.

Two entry points, each taking its size as arguments (so the same code runs the seed-size study on
a laptop CPU and a 100 000-trial study on a GPU) and returning a JSON-ready ``dict``:

* :func:`avateering_study` — seed 1: users × tries × 5 techniques in randomised unique orders
  (:func:`jaxtele.tuning.designs.avateering_design`); grasp and release rates per technique as
  mean ± sd over users (Figs. 6–7), a repeated-measures ANOVA over techniques (with and without
  the FREE control), the 10 paired t-tests with Holm's sequential Bonferroni, and the discreetness
  metrics per technique.
* :func:`handover_study` — seed 2: partners × 3 postures × (5 base + 5 speeds × 3 + verbal × 5);
  success tables like Tables I–II, failure causes per condition, the five movement measures
  (Figs. 6–7: mean and 25th/75th percentiles), Kruskal–Wallis for the speed and the trigger effect
  on each measure, and Spearman correlations between the measures (Fig. 8 style).

The trials themselves are simulated by a *runner* (by default the scenes of ``jaxtele.sim``, in
MJX or C MuJoCo, see :mod:`jaxtele.tuning.runners`); any callable with the runner signature can
be passed instead, which is how the tests check the analysis against planted effects.

Release rate. Seed 1 notes that the let-go success "is dependent upon the prior task of
successfully lifting the plank": ``release_rate`` is the fraction of *grasped* trials that ended
with a correct release at the drop site (the plank held through transport and let go on the
gesture); ``release_rate_all`` divides by all trials.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numpy as np
from jaxtele.tuning import stats
from jaxtele.tuning.designs import (
    BASE_SPEED,
    POSTURES,
    SPEED_FACTORS,
    SPEED_NAMES,
    TECHNIQUE_NAMES,
    AvateeringDesign,
    HandoverDesign,
    avateering_design,
    handover_design,
)

from jaxtele.errors import RangeError

MEASURES = ("end_time_diff_s", "peak_velocity_time_diff_s", "distance_diff_m", "end_position_error_m",
            "robot_peak_velocity_mps")
MEASURE_LABELS = {
    "end_time_diff_s": "End time difference [s]",
    "peak_velocity_time_diff_s": "Peak velocity time difference [s]",
    "distance_diff_m": "Movement distance difference [m]",
    "end_position_error_m": "End position error [m]",
    "robot_peak_velocity_mps": "Robot peak velocity [m/s]",
}


class AvateeringOutcome(NamedTuple):
    """Per-trial result of an avateering runner. Arrays shape=(N,)."""

    grasp: np.ndarray            # bool: plank lifted off the crate by a two-pad squeeze
    release: np.ndarray          # bool: plank carried to the side and let go on the gesture
    code: np.ndarray             # int32 outcome code (runner-specific; names in ``code_names``)
    code_names: tuple            # name of each code value
    metrics: dict                # name -> float array (N,): discreetness and other per-trial metrics


class HandoverOutcome(NamedTuple):
    """Per-trial result of a handover runner. Arrays shape=(N,)."""

    success: np.ndarray          # bool
    code: np.ndarray             # int32 outcome code
    code_names: tuple
    measures: dict               # MEASURES name -> float array (N,) (NaN where undefined)


AvateeringRunner = Callable[..., AvateeringOutcome]
HandoverRunner = Callable[..., HandoverOutcome]


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _nan_to_none(x.tolist())
    return x


def to_json_ready(result: dict) -> dict:
    """Replace NaN/inf by ``None`` and NumPy scalars by Python ones (strict JSON)."""
    return _nan_to_none(result)


def _ms(x) -> dict:
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"mean": float("nan"), "sd": float("nan"), "n": 0}
    m = stats.mean_sd(a)
    return {"mean": m.mean, "sd": m.sd, "n": m.n}


def _pct(x) -> dict:
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"mean": float("nan"), "p25": float("nan"), "p75": float("nan"), "n": 0}
    q25, q75 = np.percentile(a, [25, 75])
    return {"mean": float(a.mean()), "p25": float(q25), "p75": float(q75), "n": int(a.size)}


def _anova_dict(table: np.ndarray) -> dict:
    t = table[np.all(np.isfinite(table), axis=1)]
    if t.shape[0] < 3 or t.shape[1] < 2:
        return {"F": float("nan"), "df1": t.shape[1] - 1, "df2": 0, "p": float("nan"),
                "n_subjects": int(t.shape[0])}
    r = stats.rm_anova(t)
    return {"F": r.F, "df1": r.df1, "df2": r.df2, "p": r.p, "p_gg": r.p_gg, "p_hf": r.p_hf,
            "eta2_partial": r.eta2_partial, "n_subjects": int(t.shape[0]),
            "mauchly": {"W": r.sphericity.W, "chi2": r.sphericity.chi2, "df": r.sphericity.df,
                        "p": r.sphericity.p, "eps_gg": r.sphericity.eps_gg,
                        "eps_hf": r.sphericity.eps_hf,
                        "sphericity_holds": bool(r.sphericity.p > 0.05)}}


def _pairwise_dict(table: np.ndarray, names) -> list:
    t = table[np.all(np.isfinite(table), axis=1)]
    if t.shape[0] < 3:
        return []
    return [r._asdict() for r in stats.pairwise_ttests(t, list(names))]


def per_user_rates(user: np.ndarray, technique: np.ndarray, success: np.ndarray, n_users: int,
                   k: int, mask: np.ndarray | None = None) -> np.ndarray:
    """(n_users, k) table of success rates; NaN where a cell has no (masked) trials."""
    m = np.ones_like(success, dtype=bool) if mask is None else mask
    num = np.zeros((n_users, k))
    den = np.zeros((n_users, k))
    np.add.at(num, (user[m], technique[m]), success[m].astype(np.float64))
    np.add.at(den, (user[m], technique[m]), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1.0), np.nan)


def analyse_avateering(design: AvateeringDesign, out: AvateeringOutcome, n_users: int) -> dict:
    """Analysis of an avateering run (everything in the result except timing and config)."""
    names = design.techniques
    k = len(names)
    grasp = np.asarray(out.grasp, dtype=bool)
    release = np.asarray(out.release, dtype=bool) & grasp
    g_tab = per_user_rates(design.user, design.technique, grasp, n_users, k)
    r_tab = per_user_rates(design.user, design.technique, release, n_users, k, mask=grasp)
    ra_tab = per_user_rates(design.user, design.technique, release, n_users, k)
    techniques = {}
    for j, name in enumerate(names):
        sel = design.technique == j
        n = int(sel.sum())
        ng = int(grasp[sel].sum())
        nr = int(release[sel].sum())
        codes = np.asarray(out.code)[sel]
        techniques[name] = {
            "grasp_rate": ng / max(n, 1),
            "release_rate": (nr / ng) if ng else float("nan"),
            "release_rate_all": nr / max(n, 1),
            "n": n, "n_grasp": ng, "n_release": nr,
            "grasp_rate_users": _ms(g_tab[:, j]),
            "release_rate_users": _ms(r_tab[:, j]),
            "grasp_ci95": (stats.bootstrap_ci(g_tab[:, j], n_boot=2000, seed=j)._asdict()
                           if np.isfinite(g_tab[:, j]).sum() > 1 else None),
            "outcomes": {cn: int((codes == c).sum()) for c, cn in enumerate(out.code_names)},
            "metrics": {mn: _ms(np.asarray(mv)[sel]) for mn, mv in out.metrics.items()},
        }
    free = names.index("FREE") if "FREE" in names else None
    agent_cols = [j for j in range(k) if j != free]
    res = {
        "grasp": {
            "anova": _anova_dict(g_tab),
            "anova_agents_only": _anova_dict(g_tab[:, agent_cols]) if free is not None else None,
            "pairwise": _pairwise_dict(g_tab, names),
        },
        "release": {
            "anova": _anova_dict(r_tab),
            "pairwise": _pairwise_dict(r_tab, names),
        },
        "release_all": {"anova": _anova_dict(ra_tab)},
    }
    if free is not None:
        fg = techniques["FREE"]["grasp_rate"]
        res["grasp_ratio_vs_free"] = {n: (techniques[n]["grasp_rate"] / fg if fg > 0 else float("inf"))
                                      for n in names if n != "FREE"}
        sig = {}
        for pt in res["grasp"]["pairwise"]:
            if "FREE" in (pt["a"], pt["b"]):
                other = pt["b"] if pt["a"] == "FREE" else pt["a"]
                higher = (pt["t"] < 0) if pt["a"] == "FREE" else (pt["t"] > 0)
                sig[other] = bool(pt["significant"] and higher)
        res["agent_beats_free_holm"] = sig
    top = {k: res.pop(k) for k in ("grasp_ratio_vs_free", "agent_beats_free_holm") if k in res}
    return {"techniques": techniques, "tests": res, **top,
            "per_user": {"grasp_rate": g_tab.tolist(), "release_rate": r_tab.tolist(),
                         "success_rate": ra_tab.tolist()}}


def avateering_study(n_users: int = 15, tries: int = 5, seed: int = 0, *, agent_params=None,
                     runner: AvateeringRunner | None = None, techniques: tuple = TECHNIQUE_NAMES,
                     user_seed: int | None = None, batch_size: int | None = None,
                     progress: bool = False, backend: str | None = None) -> dict:
    """Run the seed-1 avateering study and analyse it.

    Args:
      n_users, tries: study size (seed: 15 × 5; × 5 techniques = 375 trials).
      seed: seeds the design (orders), the synthetic users and the simulation noise.
      agent_params: :class:`jaxtele.arbitration.AgentParams` (``None``: the runner's defaults).
      runner: ``runner(key_seed, design, agent_params, n_users, user_seed, batch_size, progress)``
        -> :class:`AvateeringOutcome`; ``None`` = :func:`jaxtele.tuning.runners.plank_runner`.
      user_seed: seed of the user population (default ``seed``): a held-out evaluation uses a
        different one than the fit.
      backend: physics backend of the default runner (``"auto"`` | ``"c"`` | ``"mjx"``; ``None`` =
        ``"auto"``); checked before anything runs; recorded in ``timing.backend``.

    Returns the JSON-ready dict documented in the README (``study``, ``techniques``, ``tests``,
    ``design``, ``timing``...).
    """
    if backend is not None or runner is None:
        from jaxtele.sim.trials import resolve_backend

        backend = resolve_backend("auto" if backend is None else backend)
    if runner is None:
        import functools

        from jaxtele.tuning.runners import plank_runner

        runner = functools.partial(plank_runner, backend=backend)
    design = avateering_design(n_users, tries, seed=seed, techniques=techniques)
    t0 = time.perf_counter()
    out = runner(seed, design, agent_params, n_users, seed if user_seed is None else user_seed,
                 batch_size, progress)
    wall = time.perf_counter() - t0
    res = {"study": "avateering", "n": design.n}
    res.update(analyse_avateering(design, out, n_users))
    res["design"] = {"users": n_users, "tries": tries, "techniques": list(techniques),
                     "seed": seed, "user_seed": seed if user_seed is None else user_seed,
                     "order": "per user: `tries` distinct random permutations of the techniques"}
    res["timing"] = {"seconds": wall, "trials_per_s": design.n / wall if wall > 0 else float("nan")}
    if backend is not None:
        res["timing"]["backend"] = backend
    return res


# ------------------------------------------------------------------------------------- handover


def _rate(s: np.ndarray) -> dict:
    n = int(s.size)
    k = int(np.sum(s))
    return {"success": k, "n": n, "rate": (k / n) if n else float("nan")}


def analyse_handover(design: HandoverDesign, out: HandoverOutcome) -> dict:
    s = np.asarray(out.success, dtype=bool)
    code = np.asarray(out.code)
    names = out.code_names
    speed_trials = design.kind == 1
    verbal = design.kind == 2
    base = design.kind == 0

    def causes(mask):
        c = code[mask & ~s]
        return {names[v]: int((c == v).sum()) for v in range(len(names)) if (c == v).any()}

    by_speed = {}
    for i, nm in enumerate(SPEED_NAMES):
        m = speed_trials & (design.speed == i)
        by_speed[nm] = {**_rate(s[m]), "speed_factor": SPEED_FACTORS[i], "failures": causes(m)}
    by_condition = dict(by_speed)
    by_condition["Verbal"] = {**_rate(s[verbal]), "failures": causes(verbal)}
    by_posture = {}
    for i, nm in enumerate(POSTURES):
        m = design.posture == i
        by_posture[nm] = {**_rate(s[m]), "failures": causes(m)}
    measures = {}
    for mn in MEASURES:
        v = np.asarray(out.measures.get(mn, np.full(s.shape, np.nan)), dtype=np.float64)
        per = {"all": _pct(v), "base": _pct(v[base])}
        for i, nm in enumerate(SPEED_NAMES):
            per[nm] = _pct(v[speed_trials & (design.speed == i)])
        per["Verbal"] = _pct(v[verbal])
        for i, nm in enumerate(POSTURES):
            per[nm] = _pct(v[design.posture == i])
        # Kruskal–Wallis: speed effect (speed trials, df = 4); trigger effect (verbal vs visual
        # medium-speed trials, df = 1), as seed 2 Tables III–IV
        groups = [v[speed_trials & (design.speed == i)] for i in range(len(SPEED_FACTORS))]
        groups = [g[np.isfinite(g)] for g in groups]
        kw_speed = _kw(groups)
        vis = (speed_trials & (design.speed == BASE_SPEED))
        kw_trig = _kw([v[vis][np.isfinite(v[vis])], v[verbal][np.isfinite(v[verbal])]])
        measures[mn] = {"summary": per, "kruskal_speed": kw_speed, "kruskal_trigger": kw_trig}
    # Spearman correlations between measures (speed trials)
    sp = {}
    for a_i, a in enumerate(MEASURES):
        for b in MEASURES[a_i + 1:]:
            va = np.asarray(out.measures.get(a, np.full(s.shape, np.nan)))[speed_trials]
            vb = np.asarray(out.measures.get(b, np.full(s.shape, np.nan)))[speed_trials]
            ok = np.isfinite(va) & np.isfinite(vb)
            if ok.sum() >= 3 and np.ptp(va[ok]) > 0 and np.ptp(vb[ok]) > 0:
                r = stats.spearman(va[ok], vb[ok])
                sp[f"{a}|{b}"] = {"rho": r.rho, "p": r.p, "n": r.n}
            else:
                sp[f"{a}|{b}"] = {"rho": float("nan"), "p": float("nan"), "n": int(ok.sum())}
    extra = {}
    if "max_torque_ratio" in out.measures:
        v = np.asarray(out.measures["max_torque_ratio"], dtype=np.float64)
        extra["max_torque_ratio"] = {nm: _pct(v[speed_trials & (design.speed == i)])
                                     for i, nm in enumerate(SPEED_NAMES)}
        extra["max_torque_ratio"]["Verbal"] = _pct(v[verbal])
    # Table I: per posture; Table II: per condition; both with the failure causes
    return {
        **extra,
        "success_rate": float(s.mean()) if s.size else float("nan"),
        "n_success": int(s.sum()),
        "base": {**_rate(s[base]), "failures": causes(base)},
        "by_speed": by_speed,
        "by_posture": by_posture,
        "by_condition": by_condition,
        "failures": causes(np.ones_like(s)),
        "measures": measures,
        "spearman": sp,
        "outcome_codes": list(names),
    }


def _kw(groups) -> dict:
    groups = [g for g in groups if g.size > 0]
    if len(groups) < 2 or np.ptp(np.concatenate(groups)) == 0:
        return {"H": float("nan"), "df": len(groups) - 1, "p": float("nan"),
                "n": int(sum(g.size for g in groups))}
    return stats.kruskal_wallis(*groups)._asdict()


def handover_study(n_partners: int = 7, seed: int = 0, *, dmp_params=None,
                   runner: HandoverRunner | None = None, n_base: int = 5, speed_reps: int = 3,
                   verbal_reps: int = 5, partner_seed: int | None = None,
                   batch_size: int | None = None, progress: bool = False,
                   backend: str | None = None) -> dict:
    """Run the seed-2 handover study (R→H direction) and analyse it.

    Args:
      n_partners: synthetic partners (seed: 7; 75 trials each, 525 in all).
      seed: seeds the design, the partners and the simulation noise.
      dmp_params: the handover DMP (``None``: the runner's default / tuned config).
      runner: ``runner(key_seed, design, dmp_params, n_partners, partner_seed, batch_size,
        progress)`` -> :class:`HandoverOutcome`; ``None`` = :func:`jaxtele.tuning.runners.handover_runner`.
      backend: physics backend of the default runner (``"auto"`` | ``"c"`` | ``"mjx"``; ``None`` =
        ``"auto"``: C MuJoCo on a CPU-only JAX); checked before anything runs. Only for the
        default runner (a custom ``runner`` gets none).
    """
    if backend is not None or runner is None:
        from jaxtele.sim.handover import resolve_backend

        backend = resolve_backend("auto" if backend is None else backend)
    if runner is None:
        import functools

        from jaxtele.tuning.runners import handover_runner

        runner = functools.partial(handover_runner, backend=backend)
    design = handover_design(n_partners, seed=seed, n_base=n_base, speed_reps=speed_reps,
                             verbal_reps=verbal_reps)
    t0 = time.perf_counter()
    out = runner(seed, design, dmp_params, n_partners, seed if partner_seed is None else partner_seed,
                 batch_size, progress)
    wall = time.perf_counter() - t0
    res = {"study": "handover", "n": design.n, "direction": "robot_to_human"}
    res.update(analyse_handover(design, out))
    res["design"] = {"partners": n_partners, "postures": list(POSTURES), "n_base": n_base,
                     "speed_reps": speed_reps, "verbal_reps": verbal_reps,
                     "speed_factors": list(SPEED_FACTORS), "seed": seed}
    res["timing"] = {"seconds": wall, "trials_per_s": design.n / wall if wall > 0 else float("nan")}
    if backend is not None:
        res["timing"]["backend"] = backend
    return res


def check_size(name: str, v: int, lo: int = 1) -> int:
    if int(v) != v or v < lo:
        raise RangeError(f"{name}: must be an integer >= {lo}, got {v}")
    return int(v)


__all__ = [
    "AvateeringOutcome", "HandoverOutcome", "MEASURES", "MEASURE_LABELS", "analyse_avateering",
    "analyse_handover", "avateering_study", "handover_study", "per_user_rates", "to_json_ready",
]
