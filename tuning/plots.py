"""Figures of the studies and fits (matplotlib, Agg backend; every figure written as a PNG).

* :func:`plot_avateering` — seed 1 Figs. 6–7 style: grasp and release success per technique,
  bars = mean over users, error bars = ± 1 sd over users.
* :func:`plot_handover` — seed 2 Tables I–II as bars (success per condition and posture) and
  Figs. 6–7 style movement measures (mean, error bars = 25th/75th percentiles) per condition.
* :func:`plot_spearman` — seed 2 Fig. 8 style heat map of rank correlations between measures.
* :func:`plot_losses` — a fit's loss curve.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    if os.environ.get("MPLBACKEND") is None:
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> str:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return str(path)


def _stem(path, suffix: str) -> Path:
    p = Path(path)
    return p.with_name(p.stem + suffix + (p.suffix or ".png"))


def plot_avateering(result: dict, path) -> list[str]:
    """Two-panel bar plot (grasp | release) of an :func:`avateering_study` result -> [path]."""
    plt = _plt()
    techs = list(result["techniques"].keys())
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, key, title in ((axes[0], "grasp_rate_users", "Pickup ('Grasping') success rate"),
                           (axes[1], "release_rate_users", "Let-go ('Release') success rate")):
        m = [result["techniques"][t][key]["mean"] for t in techs]
        sd = [result["techniques"][t][key]["sd"] for t in techs]
        m = [np.nan if v is None else v for v in m]
        sd = [0.0 if v is None or not np.isfinite(v) else v for v in sd]
        colors = ["0.6"] + ["C0"] * (len(techs) - 1) if techs and techs[0] == "FREE" else None
        ax.bar(range(len(techs)), m, yerr=sd, capsize=4, color=colors)
        ax.set_xticks(range(len(techs)), [t.replace("_", "-") for t in techs], rotation=20)
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("success rate (mean ± sd over users)")
        ax.set_title(title)
    d = result.get("design", {})
    fig.suptitle(f"Avateering study: {d.get('users', '?')} users × {d.get('tries', '?')} tries "
                 f"× {len(techs)} techniques (n = {result.get('n')})", fontsize=10)
    return [_save(fig, path)]


def plot_handover(result: dict, path) -> list[str]:
    """Success bars per condition/posture (-> ``path``) and the measures (-> ``*_measures.png``)."""
    plt = _plt()
    out = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    conds = list(result["by_condition"].keys())
    r = [result["by_condition"][c]["rate"] for c in conds]
    axes[0].bar(range(len(conds)), [np.nan if v is None else v for v in r], color="C1")
    axes[0].set_xticks(range(len(conds)), conds)
    axes[0].set_ylim(0, 1.05)
    axes[0].set_title("Successful handovers per condition (Table II)")
    pos = list(result["by_posture"].keys())
    r = [result["by_posture"][p]["rate"] for p in pos]
    axes[1].bar(range(len(pos)), [np.nan if v is None else v for v in r], color="C2")
    axes[1].set_xticks(range(len(pos)), [p.replace("_", " ") for p in pos])
    axes[1].set_ylim(0, 1.05)
    axes[1].set_title("Successful handovers per posture (Table I)")
    for ax in axes:
        ax.set_ylabel("success rate")
    out.append(_save(fig, path))

    from jaxtele.tuning.studies import MEASURE_LABELS

    ms = list(result["measures"].keys())
    fig, axes = plt.subplots(1, len(ms), figsize=(3.2 * len(ms), 3.4))
    axes = np.atleast_1d(axes)
    for ax, mn in zip(axes, ms, strict=True):
        summ = result["measures"][mn]["summary"]
        m = np.array([np.nan if summ[c]["mean"] is None else summ[c]["mean"] for c in conds])
        lo = np.array([np.nan if summ[c]["p25"] is None else summ[c]["p25"] for c in conds])
        hi = np.array([np.nan if summ[c]["p75"] is None else summ[c]["p75"] for c in conds])
        err = np.nan_to_num(np.stack([np.clip(m - lo, 0, None), np.clip(hi - m, 0, None)]))
        ax.bar(range(len(conds)), m, yerr=err, capsize=3, color="C0")
        ax.set_xticks(range(len(conds)), conds, rotation=45, fontsize=8)
        ax.set_title(MEASURE_LABELS.get(mn, mn), fontsize=9)
    fig.suptitle("Movement measures per condition (mean, bars = 25th–75th percentile)", fontsize=10)
    out.append(_save(fig, _stem(path, "_measures")))
    out.append(plot_spearman(result, _stem(path, "_spearman")))
    return out


def plot_spearman(result: dict, path) -> str:
    from jaxtele.tuning.studies import MEASURES

    plt = _plt()
    k = len(MEASURES)
    R = np.eye(k)
    for i, a in enumerate(MEASURES):
        for j, b in enumerate(MEASURES):
            if i < j:
                v = result["spearman"].get(f"{a}|{b}", {}).get("rho")
                R[i, j] = R[j, i] = np.nan if v is None else v
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    im = ax.imshow(R, cmap="coolwarm", vmin=-1, vmax=1)
    short = ["end t", "peak-v t", "dist", "end err", "peak v"]
    ax.set_xticks(range(k), short, rotation=30)
    ax.set_yticks(range(k), short)
    for i in range(k):
        for j in range(k):
            if np.isfinite(R[i, j]):
                ax.text(j, i, f"{R[i, j]:.2f}", ha="center", va="center", fontsize=8)
    fig.colorbar(im, ax=ax, label="Spearman ρ")
    ax.set_title("Rank correlations between movement measures (speed trials)", fontsize=9)
    return _save(fig, path)


def plot_losses(losses, path, title: str = "loss") -> str:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ls = np.asarray(losses, dtype=np.float64)
    ax.plot(np.arange(ls.size), ls)
    if np.all(ls[np.isfinite(ls)] > 0):
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    return _save(fig, path)


__all__ = ["plot_avateering", "plot_handover", "plot_losses", "plot_spearman"]
