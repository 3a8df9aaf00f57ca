"""Statistics for the Monte Carlo studies (NumPy; run on study outputs, not inside jit).

The tests the seeds report, implemented from their textbook definitions (tail probabilities from
``scipy.special``):

* :func:`rm_anova` — one-way repeated-measures ANOVA (seed 1, §VI-A: ``F_{4,14} = 15.852``) with
  Mauchly's sphericity test and the Greenhouse–Geisser / Huynh–Feldt corrections.
* :func:`paired_ttest` and :func:`pairwise_ttests` with :func:`holm` — seed 1's 10 paired t-tests
  controlled with Holm's sequential Bonferroni adjustment.
* :func:`kruskal_wallis` — seed 2, Tables III–IV (speed and trigger effects), tie-corrected.
* :func:`spearman` — seed 2, Fig. 8 (rank correlations between measures).
* :func:`friedman` — seed 1's non-parametric check of the questionnaires.
* :func:`mean_sd`, :func:`bootstrap_ci` — the bars of Figs. 6–7.

Every function returns a small NamedTuple of Python floats/ints (JSON-friendly via ``._asdict()``).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple, Sequence

import numpy as np
from scipy import special

from jaxtele.errors import RangeError, ShapeError


def _as2d(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2:
        raise ShapeError(f"{name}: expected a (subjects, conditions) table, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise RangeError(f"{name}: contains NaN or infinity")
    return a


def _as1d(name: str, x, min_len: int = 2) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1) if np.ndim(x) <= 1 else None
    if a is None:
        raise ShapeError(f"{name}: expected a 1-D sample, got shape {np.shape(x)}")
    if a.size < min_len:
        raise RangeError(f"{name}: needs at least {min_len} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise RangeError(f"{name}: contains NaN or infinity")
    return a


def _f_sf(f: float, d1: float, d2: float) -> float:
    if not np.isfinite(f):
        return 0.0 if f > 0 else float("nan")
    return float(special.fdtrc(d1, d2, max(f, 0.0)))


def _t_sf2(t: float, df: float) -> float:
    """Two-sided p of Student's t."""
    if not np.isfinite(t):
        return 0.0 if not np.isnan(t) else float("nan")
    return float(2.0 * special.stdtr(df, -abs(t)))


def _rank(x: np.ndarray) -> np.ndarray:
    """Mid-ranks (1-based, ties get the average rank)."""
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    ranks = np.empty(x.size, dtype=np.float64)
    i = 0
    n = x.size
    while i < n:
        j = i
        while j + 1 < n and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


# ----------------------------------------------------------------------------------- summaries


class MeanSD(NamedTuple):
    mean: float
    sd: float  # sample standard deviation (ddof = 1); 0 for a single value
    n: int


def mean_sd(x) -> MeanSD:
    """Mean and sample standard deviation (ddof = 1) of a 1-D sample (bars of seed 1 Figs. 6–7)."""
    a = _as1d("x", x, min_len=1)
    sd = float(np.std(a, ddof=1)) if a.size > 1 else 0.0
    return MeanSD(float(np.mean(a)), sd, int(a.size))


class CI(NamedTuple):
    estimate: float
    low: float
    high: float
    level: float


def bootstrap_ci(x, stat=np.mean, *, n_boot: int = 4000, level: float = 0.95, seed: int = 0) -> CI:
    """Percentile bootstrap confidence interval of ``stat`` over a 1-D sample.

    ``n_boot`` resamples with replacement (NumPy ``default_rng(seed)``, so it is reproducible);
    the interval is the ``(1 - level)/2`` and ``(1 + level)/2`` quantiles of the resampled stats.
    """
    a = _as1d("x", x, min_len=1)
    if not 0.0 < level < 1.0:
        raise RangeError(f"level: must be in (0, 1), got {level}")
    if n_boot < 10:
        raise RangeError(f"n_boot: must be >= 10, got {n_boot}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(n_boot, a.size))
    samples = a[idx]
    try:
        boot = np.asarray(stat(samples, axis=1), dtype=np.float64)
    except TypeError:
        boot = np.array([stat(s) for s in samples], dtype=np.float64)
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return CI(float(stat(a)), float(lo), float(hi), float(level))


# ------------------------------------------------------------------------------------ RM-ANOVA


class Sphericity(NamedTuple):
    W: float            # Mauchly's W in [0, 1]; 1 = sphericity holds exactly
    chi2: float         # Mauchly's chi-square statistic
    df: int             # k(k-1)/2 - 1
    p: float            # p of the chi-square test (small p = sphericity violated)
    eps_gg: float       # Greenhouse–Geisser epsilon in [1/(k-1), 1]
    eps_hf: float       # Huynh–Feldt epsilon (capped at 1)


class RMAnova(NamedTuple):
    F: float
    df1: int            # k - 1
    df2: int            # (k - 1)(n - 1)
    p: float            # uncorrected p
    p_gg: float         # Greenhouse–Geisser corrected p
    p_hf: float         # Huynh–Feldt corrected p
    ss_conditions: float
    ss_subjects: float
    ss_error: float
    ss_total: float
    eta2_partial: float
    sphericity: Sphericity


def _helmert(k: int) -> np.ndarray:
    """(k, k-1) orthonormal contrasts (columns orthogonal to the ones vector)."""
    C = np.zeros((k, k - 1))
    for j in range(1, k):
        C[:j, j - 1] = 1.0
        C[j, j - 1] = -float(j)
        C[:, j - 1] /= np.linalg.norm(C[:, j - 1])
    return C


def mauchly(data) -> Sphericity:
    """Mauchly's test of sphericity for a (subjects n, conditions k) table.

    With orthonormal contrasts ``C`` (k, k-1) and the sample covariance ``S`` of the conditions,
    ``Σ = Cᵀ S C`` and ``W = det Σ / (tr Σ / p)^p`` (p = k - 1). The statistic is
    ``χ² = -(n - 1 - (2p² + p + 2)/(6p)) ln W`` on ``p(p+1)/2 - 1`` degrees of freedom.
    Greenhouse–Geisser ``ε = (tr Σ)² / (p tr Σ²)``; Huynh–Feldt
    ``ε̃ = (n p ε - 2) / (p (n - 1 - p ε))`` capped at 1. With k = 2, W = 1 and ε = 1.
    """
    Y = _as2d("data", data)
    n, k = Y.shape
    p = k - 1
    if p < 1 or n < 2:
        raise RangeError(f"data: need >= 2 subjects and >= 2 conditions, got {Y.shape}")
    C = _helmert(k)
    S = np.cov(Y, rowvar=False, ddof=1).reshape(k, k)
    Sig = C.T @ S @ C
    tr = float(np.trace(Sig))
    if p == 1 or tr <= 0.0:
        return Sphericity(1.0, 0.0, 0, 1.0, 1.0, 1.0)
    eig = np.clip(np.linalg.eigvalsh(Sig), 0.0, None)
    W = float(np.prod(eig / (tr / p)))
    df = p * (p + 1) // 2 - 1
    f = 1.0 - (2.0 * p * p + p + 2.0) / (6.0 * p * (n - 1))
    chi2 = float(-(n - 1) * f * np.log(W)) if W > 0 else float("inf")
    pval = float(special.chdtrc(df, chi2)) if np.isfinite(chi2) else 0.0
    eps_gg = float(tr * tr / (p * float(np.sum(Sig * Sig))))
    denom = p * (n - 1 - p * eps_gg)
    eps_hf = float(min(1.0, (n * p * eps_gg - 2.0) / denom)) if denom > 0 else 1.0
    return Sphericity(W, chi2, df, pval, eps_gg, eps_hf)


def rm_anova(data) -> RMAnova:
    """One-way repeated-measures ANOVA of a (subjects n, conditions k) table.

    .. math::
        SS_{cond} = n Σ_j (ȳ_{·j} - ȳ)^2,\\quad SS_{subj} = k Σ_i (ȳ_{i·} - ȳ)^2,\\quad
        SS_{err} = SS_{tot} - SS_{cond} - SS_{subj},\\quad
        F = \\frac{SS_{cond}/(k-1)}{SS_{err}/((k-1)(n-1))}

    Seed 1 reports ``F_{4,14}`` for 15 users × 5 techniques (the per-user grasp rate over five
    tries is the cell value). Sphericity is checked with :func:`mauchly`; corrected p-values use the
    epsilon-scaled degrees of freedom.
    """
    Y = _as2d("data", data)
    n, k = Y.shape
    if n < 2 or k < 2:
        raise RangeError(f"data: need >= 2 subjects and >= 2 conditions, got {Y.shape}")
    gm = Y.mean()
    ss_tot = float(np.sum((Y - gm) ** 2))
    ss_c = float(n * np.sum((Y.mean(axis=0) - gm) ** 2))
    ss_s = float(k * np.sum((Y.mean(axis=1) - gm) ** 2))
    ss_e = max(ss_tot - ss_c - ss_s, 0.0)
    df1, df2 = k - 1, (k - 1) * (n - 1)
    if ss_e <= 1e-12 * max(ss_tot, 1e-300):
        F = float("inf") if ss_c > 0 else float("nan")
    else:
        F = (ss_c / df1) / (ss_e / df2)
    sph = mauchly(Y)
    p = _f_sf(F, df1, df2)
    p_gg = _f_sf(F, df1 * sph.eps_gg, df2 * sph.eps_gg)
    p_hf = _f_sf(F, df1 * sph.eps_hf, df2 * sph.eps_hf)
    eta = ss_c / (ss_c + ss_e) if (ss_c + ss_e) > 0 else float("nan")
    return RMAnova(float(F), df1, df2, p, p_gg, p_hf, ss_c, ss_s, ss_e, ss_tot, float(eta), sph)


# ----------------------------------------------------------------------------- t-tests, Holm


class TTest(NamedTuple):
    t: float
    df: int
    p: float
    mean_diff: float


def paired_ttest(a, b) -> TTest:
    """Paired two-sided t-test of ``a - b``: ``t = d̄ / (s_d / √n)`` on ``n - 1`` df."""
    x = _as1d("a", a)
    y = _as1d("b", b)
    if x.shape != y.shape:
        raise ShapeError(f"paired_ttest: a and b must have the same length, got {x.size} and {y.size}")
    d = x - y
    n = d.size
    m = float(d.mean())
    s = float(np.std(d, ddof=1))
    if s == 0.0:
        t = float("nan") if m == 0.0 else float(np.sign(m) * np.inf)
    else:
        t = m / (s / np.sqrt(n))
    return TTest(float(t), n - 1, _t_sf2(t, n - 1), m)


class Holm(NamedTuple):
    p_adjusted: tuple
    reject: tuple
    thresholds: tuple   # alpha / (m - rank) for each test, in input order (seed 1's "p < .005")


def holm(pvalues: Sequence[float], alpha: float = 0.05) -> Holm:
    """Holm's sequential Bonferroni adjustment (Holm 1979).

    Sort the m p-values ascending; the i-th smallest (0-based) is compared with ``α/(m - i)``;
    reject until the first failure. Adjusted ``p̃_(i) = max_{j ≤ i} min(1, (m - j) p_(j))``.
    """
    p = _as1d("pvalues", pvalues, min_len=1)
    if np.any((p < 0) | (p > 1)):
        raise RangeError("pvalues: must lie in [0, 1]")
    if not 0.0 < alpha < 1.0:
        raise RangeError(f"alpha: must be in (0, 1), got {alpha}")
    m = p.size
    order = np.argsort(p, kind="mergesort")
    adj_sorted = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p[order]))
    adj = np.empty(m)
    adj[order] = adj_sorted
    thr = np.empty(m)
    thr[order] = alpha / (m - np.arange(m))
    reject = np.zeros(m, dtype=bool)
    for i, j in enumerate(order):
        if p[j] <= alpha / (m - i):
            reject[j] = True
        else:
            break
    return Holm(tuple(float(v) for v in adj), tuple(bool(v) for v in reject),
                tuple(float(v) for v in thr))


class PairwiseTest(NamedTuple):
    a: str
    b: str
    t: float
    df: int
    p: float
    p_holm: float
    threshold: float
    significant: bool


def pairwise_ttests(data, names: Sequence[str], alpha: float = 0.05) -> list[PairwiseTest]:
    """All k(k-1)/2 paired t-tests between the columns of a (subjects, k) table, Holm-adjusted.

    ``t`` is for ``a - b`` (seed 1 reports FREE vs agent with negative t).
    """
    Y = _as2d("data", data)
    if Y.shape[1] != len(names):
        raise ShapeError(f"names: expected {Y.shape[1]} names, got {len(names)}")
    pairs = list(itertools.combinations(range(Y.shape[1]), 2))
    if not pairs:
        return []
    tests = [paired_ttest(Y[:, i], Y[:, j]) for i, j in pairs]
    ps = [1.0 if np.isnan(t.p) else t.p for t in tests]
    h = holm(ps, alpha)
    return [PairwiseTest(names[i], names[j], t.t, t.df, t.p, h.p_adjusted[q], h.thresholds[q],
                         h.reject[q]) for q, ((i, j), t) in enumerate(zip(pairs, tests, strict=True))]


# ---------------------------------------------------------------------------- non-parametric


class Kruskal(NamedTuple):
    H: float
    df: int
    p: float
    n: int


def kruskal_wallis(*groups) -> Kruskal:
    """Kruskal–Wallis H test with tie correction (seed 2, Tables III–IV).

    ``H = 12/(N(N+1)) Σ R_j²/n_j - 3(N+1)``, divided by ``1 - Σ(t³ - t)/(N³ - N)``; χ² on
    ``g - 1`` df. Groups with no values are dropped.
    """
    gs = [np.asarray(g, dtype=np.float64).reshape(-1) for g in groups]
    gs = [g for g in gs if g.size > 0]
    if len(gs) < 2:
        raise RangeError("kruskal_wallis: need at least two non-empty groups")
    allv = np.concatenate(gs)
    if not np.all(np.isfinite(allv)):
        raise RangeError("kruskal_wallis: contains NaN or infinity")
    N = allv.size
    r = _rank(allv)
    H = 0.0
    start = 0
    for g in gs:
        H += r[start:start + g.size].sum() ** 2 / g.size
        start += g.size
    H = 12.0 / (N * (N + 1)) * H - 3.0 * (N + 1)
    _, counts = np.unique(allv, return_counts=True)
    tie = 1.0 - float(np.sum(counts ** 3 - counts)) / (N ** 3 - N)
    df = len(gs) - 1
    if tie <= 0.0:
        return Kruskal(float("nan"), df, float("nan"), int(N))
    H /= tie
    return Kruskal(float(H), df, float(special.chdtrc(df, H)), int(N))


class Spearman(NamedTuple):
    rho: float
    p: float
    n: int


def spearman(x, y) -> Spearman:
    """Spearman rank correlation: Pearson r of the mid-ranks; p from ``t = ρ√((n-2)/(1-ρ²))``."""
    a = _as1d("x", x, min_len=3)
    b = _as1d("y", y, min_len=3)
    if a.shape != b.shape:
        raise ShapeError(f"spearman: x and y must have the same length, got {a.size} and {b.size}")
    ra, rb = _rank(a), _rank(b)
    ra -= ra.mean()
    rb -= rb.mean()
    den = np.sqrt(np.sum(ra * ra) * np.sum(rb * rb))
    if den == 0.0:
        return Spearman(float("nan"), float("nan"), int(a.size))
    rho = float(np.clip(np.sum(ra * rb) / den, -1.0, 1.0))
    n = a.size
    if abs(rho) >= 1.0:
        return Spearman(rho, 0.0, int(n))
    t = rho * np.sqrt((n - 2) / (1.0 - rho * rho))
    return Spearman(rho, _t_sf2(t, n - 2), int(n))


class Friedman(NamedTuple):
    chi2: float
    df: int
    p: float


def friedman(data) -> Friedman:
    """Friedman test on a (subjects n, conditions k) table (ranks within subject, tie-corrected)."""
    Y = _as2d("data", data)
    n, k = Y.shape
    if n < 2 or k < 2:
        raise RangeError(f"data: need >= 2 subjects and >= 2 conditions, got {Y.shape}")
    R = np.stack([_rank(row) for row in Y])
    Rj = R.sum(axis=0)
    chi2 = 12.0 / (n * k * (k + 1)) * float(np.sum(Rj ** 2)) - 3.0 * n * (k + 1)
    ties = 0.0
    for row in Y:
        _, c = np.unique(row, return_counts=True)
        ties += float(np.sum(c ** 3 - c))
    corr = 1.0 - ties / (n * (k ** 3 - k))
    if corr <= 0.0:
        return Friedman(float("nan"), k - 1, float("nan"))
    chi2 /= corr
    return Friedman(float(chi2), k - 1, float(special.chdtrc(k - 1, chi2)))


__all__ = [
    "CI", "Friedman", "Holm", "Kruskal", "MeanSD", "PairwiseTest", "RMAnova", "Spearman",
    "Sphericity", "TTest", "bootstrap_ci", "friedman", "holm", "kruskal_wallis", "mauchly",
    "mean_sd", "paired_ttest", "pairwise_ttests", "rm_anova", "spearman",
]
