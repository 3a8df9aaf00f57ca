"""jaxtele.tuning.stats against SciPy (where SciPy has the test) and hand-computed examples."""

from __future__ import annotations

import numpy as np
import pytest
from jaxtele.tuning import stats as st
from scipy import stats as sps

from jaxtele.errors import RangeError, ShapeError

# 4 subjects x 3 conditions; sums of squares worked by hand:
#   grand mean 3.75; column means 2, 3, 6.25; row means 3, 3, 5, 4
#   SS_cond = 4 * (1.75² + 0.75² + 2.5²)           = 39.5
#   SS_subj = 3 * (0.75² + 0.75² + 1.25² + 0.25²)  = 8.25
#   SS_tot  = Σx² - N·ḡ² = 219 - 12 * 14.0625      = 50.25
#   SS_err  = 50.25 - 39.5 - 8.25                  = 2.5
#   F(2, 6) = (39.5 / 2) / (2.5 / 6)               = 47.4
#   p = (1 + 2F/6)^(-3) (closed form of the F(2, d2) tail) = 16.8^-3
HAND = np.array([[1, 3, 5], [2, 2, 5], [3, 4, 8], [2, 3, 7]], dtype=float)


def test_rm_anova_hand_example():
    r = st.rm_anova(HAND)
    assert r.ss_conditions == pytest.approx(39.5)
    assert r.ss_subjects == pytest.approx(8.25)
    assert r.ss_total == pytest.approx(50.25)
    assert r.ss_error == pytest.approx(2.5)
    assert (r.df1, r.df2) == (2, 6)
    assert r.F == pytest.approx(47.4)
    assert r.p == pytest.approx(16.8 ** -3, rel=1e-9)
    assert r.eta2_partial == pytest.approx(39.5 / 42.0)


def test_rm_anova_matches_ols_model_comparison():
    """F equals the nested-model F of OLS (subject + condition dummies vs subject only)."""
    rng = np.random.default_rng(3)
    n, k = 9, 5
    Y = rng.normal(size=(n, k)) + rng.normal(size=(n, 1)) + np.linspace(0, 1, k)[None, :]
    y = Y.reshape(-1)
    subj = np.repeat(np.arange(n), k)
    cond = np.tile(np.arange(k), n)
    Xs = np.eye(n)[subj]
    Xc = np.eye(k)[cond][:, 1:]
    X_full = np.concatenate([Xs, Xc], axis=1)

    def rss(X):
        beta, *_ = np.linalg.lstsq(X, y, rcond=None)
        e = y - X @ beta
        return float(e @ e)

    r_full, r_red = rss(X_full), rss(Xs)
    df_full = y.size - X_full.shape[1]
    F = ((r_red - r_full) / (k - 1)) / (r_full / df_full)
    r = st.rm_anova(Y)
    assert df_full == r.df2
    assert r.F == pytest.approx(F, rel=1e-10)
    assert r.p == pytest.approx(sps.f.sf(F, k - 1, df_full), rel=1e-8)


def test_mauchly_against_double_centred_covariance():
    """W from the eigenvalues of the double-centred covariance; GG epsilon by Box's formula."""
    rng = np.random.default_rng(5)
    n, k = 12, 4
    A = rng.normal(size=(k, k))
    Y = rng.normal(size=(n, k)) @ A
    S = np.cov(Y, rowvar=False)
    Cn = np.eye(k) - np.ones((k, k)) / k
    D = Cn @ S @ Cn
    lam = np.sort(np.linalg.eigvalsh(D))[1:]  # drop the zero eigenvalue (ones direction)
    p = k - 1
    W = np.prod(lam) / np.mean(lam) ** p
    # Box (1954) epsilon from the raw covariance
    sbar = S.mean()
    sdiag = np.trace(S) / k
    srow = S.mean(axis=1)
    eps = (k ** 2 * (sdiag - sbar) ** 2) / (
        (k - 1) * (np.sum(S ** 2) - 2 * k * np.sum(srow ** 2) + k ** 2 * sbar ** 2))
    sph = st.mauchly(Y)
    assert sph.W == pytest.approx(W, rel=1e-9)
    assert sph.eps_gg == pytest.approx(eps, rel=1e-9)
    assert 1.0 / p <= sph.eps_gg <= 1.0
    chi2 = -(n - 1 - (2 * p * p + p + 2) / (6 * p)) * np.log(W)
    assert sph.chi2 == pytest.approx(chi2, rel=1e-9)
    assert sph.p == pytest.approx(sps.chi2.sf(chi2, p * (p + 1) // 2 - 1), rel=1e-8)
    # k = 2: sphericity holds trivially
    assert st.mauchly(Y[:, :2]).W == 1.0


def test_mauchly_detects_violation():
    rng = np.random.default_rng(0)
    n = 40
    base = rng.normal(size=(n, 1))
    Y = np.concatenate([base, base + 0.01 * rng.normal(size=(n, 1)), 3.0 * rng.normal(size=(n, 1))], 1)
    assert st.mauchly(Y).p < 1e-3
    r = st.rm_anova(Y + np.array([[0.0, 0.0, 1.0]]))  # an effect: the correction makes p larger
    assert r.F > 2.0 and r.p_gg > r.p


def test_paired_ttest_vs_scipy(rng):
    a = rng.normal(size=15)
    b = a + rng.normal(0.4, 1.0, size=15)
    r = st.paired_ttest(a, b)
    ref = sps.ttest_rel(a, b)
    assert r.t == pytest.approx(ref.statistic, rel=1e-10)
    assert r.p == pytest.approx(ref.pvalue, rel=1e-8)
    assert r.df == 14
    with pytest.raises(ShapeError):
        st.paired_ttest(a, b[:3])


def test_holm_hand_example_and_seed_thresholds():
    h = st.holm([0.01, 0.04, 0.03, 0.005])
    assert h.p_adjusted == pytest.approx((0.03, 0.06, 0.06, 0.02))
    assert h.reject == (True, False, False, True)
    # seed 1, §VI-A: the four smallest of 10 comparisons are tested at .005, .0056, .00625, .0071
    p = [1e-6, 2e-6, 3e-6, 4e-6] + [0.5] * 6
    thr = st.holm(p).thresholds
    assert thr[:4] == pytest.approx((0.005, 0.05 / 9, 0.00625, 0.05 / 7))
    with pytest.raises(RangeError):
        st.holm([1.2])


def test_pairwise_ttests_count_and_order(rng):
    # shift of 3 sd with n=15: t ~ 8, p << Holm's .005 for every draw worth worrying about
    Y = rng.normal(size=(15, 5)) + np.array([0, 3, 3, 3, 3.0])[None, :]
    res = st.pairwise_ttests(Y, ["FREE", "A", "B", "C", "D"])
    assert len(res) == 10
    free = [r for r in res if r.a == "FREE"]
    assert all(r.t < 0 and r.significant for r in free)
    assert res[0].p == pytest.approx(sps.ttest_rel(Y[:, 0], Y[:, 1]).pvalue, rel=1e-8)


def test_kruskal_vs_scipy_with_ties(rng):
    g = [rng.integers(1, 10, size=n).astype(float) for n in (17, 20, 19, 18, 21)]
    r = st.kruskal_wallis(*g)
    ref = sps.kruskal(*g)
    assert r.H == pytest.approx(ref.statistic, rel=1e-10)
    assert r.p == pytest.approx(ref.pvalue, rel=1e-8)
    assert r.df == 4


def test_spearman_vs_scipy(rng):
    x = rng.normal(size=50)
    y = x + rng.normal(size=50)
    y[:5] = y[5]  # ties
    r = st.spearman(x, y)
    ref = sps.spearmanr(x, y)
    assert r.rho == pytest.approx(ref.statistic, rel=1e-10)
    assert r.p == pytest.approx(ref.pvalue, rel=1e-7)


def test_friedman_vs_scipy(rng):
    Y = rng.integers(1, 8, size=(15, 5)).astype(float)
    r = st.friedman(Y)
    ref = sps.friedmanchisquare(*Y.T)
    assert r.chi2 == pytest.approx(ref.statistic, rel=1e-10)
    assert r.p == pytest.approx(ref.pvalue, rel=1e-8)


def test_mean_sd_and_bootstrap(rng):
    x = rng.normal(2.0, 1.5, size=200)
    m = st.mean_sd(x)
    assert m.mean == pytest.approx(np.mean(x))
    assert m.sd == pytest.approx(np.std(x, ddof=1))
    ci = st.bootstrap_ci(x, n_boot=4000, seed=1)
    ref = sps.bootstrap((x,), np.mean, method="percentile", n_resamples=4000,
                        random_state=np.random.default_rng(2)).confidence_interval
    se = np.std(x, ddof=1) / np.sqrt(x.size)
    assert ci.low == pytest.approx(ref.low, abs=0.15 * se)
    assert ci.high == pytest.approx(ref.high, abs=0.15 * se)
    assert ci == st.bootstrap_ci(x, n_boot=4000, seed=1)  # reproducible from the seed
    assert ci.low < ci.estimate < ci.high


def test_errors():
    with pytest.raises(ShapeError):
        st.rm_anova(np.ones(5))
    with pytest.raises(RangeError):
        st.rm_anova(np.array([[1.0, np.nan], [1.0, 2.0]]))
    with pytest.raises(RangeError):
        st.kruskal_wallis([1.0, 2.0])
