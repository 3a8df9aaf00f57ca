"""Write the walk-through notebooks (``python notebooks/_build.py``); the sources live here.

Every notebook reads ``JAXTELE_NB_SIZE`` (``small``: seconds-scale, what the test suite runs;
``full``: the study/fit sizes of the seeds) and writes its outputs under ``JAXTELE_NB_OUT``
(default ``notebooks/out``).
"""

from __future__ import annotations

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).resolve().parent

SETUP = '''import os, json
from pathlib import Path
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
SIZE = os.environ.get("JAXTELE_NB_SIZE", "small")   # "small" (tests) or "full"
OUT = Path(os.environ.get("JAXTELE_NB_OUT", "out")); OUT.mkdir(parents=True, exist_ok=True)
FULL = SIZE == "full"
print("size:", SIZE, "| outputs in", OUT)'''


def nb(cells):
    n = nbf.v4.new_notebook()
    n.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    n.cells = [nbf.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbf.v4.new_code_cell(c)
               for c in cells]
    return n


NB01 = [
    """md:# 01 — Fit the handover DMP and its gate (seed 2, eqs. (4)–(7))

Demonstrations are synthetic human reaches against a *moving* goal (the partner's hand): a
feedforward minimum-jerk reach towards where the hand was, blended into feedback on the hand's
actual position around the middle of the reach (seed 2 §II-B). We fit

1. the DMP weights, `μ`, `σ` and `K_v` to the reaches (`jaxtele fit dmp`), then
2. the gate `μ, σ` alone so that the DMP's goal-driven share of the motion rises where the humans
   switch to feedback (`jaxtele fit gate`).

Set `JAXTELE_NB_SIZE=full` for the full-size fits.""",
    SETUP,
    """from jaxtele.tuning import fits, plots
from jaxtele.tuning.reaches import synthetic_reaches
r = synthetic_reaches(6, seed=0)
fig, ax = plt.subplots(1, 2, figsize=(9, 3))
t = np.arange(r.demo.shape[1]) * r.dt
for b in range(3):
    ax[0].plot(t, r.demo[b, :, 0], f"C{b}-"); ax[0].plot(t, r.goal[b, :, 0], f"C{b}--")
    ax[1].plot(r.demo[b, :, 0], r.demo[b, :, 2], f"C{b}-"); ax[1].plot(r.goal[b, :, 0], r.goal[b, :, 2], f"C{b}--")
ax[0].set_xlabel("t [s]"); ax[0].set_ylabel("x [m]"); ax[1].set_xlabel("x [m]"); ax[1].set_ylabel("z [m]")
fig.suptitle("synthetic reaches (solid) and the partner's moving hand (dashed)")""",
    """md:## Fit the DMP (weights, μ, σ, K_v) with optax — progress bar, loss curve, checkpoints""",
    """steps = 300 if FULL else 25
n_demos = 24 if FULL else 6
dmp_fit = fits.fit_dmp(n_demos, steps=steps, lr=0.03, seed=0, checkpoint_dir=OUT / "fit_dmp")
print(f"RMSE: initial {dmp_fit.rmse0_m*1e3:.1f} mm -> fitted {dmp_fit.rmse_m*1e3:.1f} mm "
      f"(held-out reaches {dmp_fit.rmse_holdout_m*1e3:.1f} mm)")
print(f"mu = {float(dmp_fit.params.mu):.3f}, sigma = {float(dmp_fit.params.sigma):.3f}, Kv = {float(dmp_fit.params.Kv):.3f}")
plots.plot_losses(dmp_fit.fit.losses, OUT / "fit_dmp_loss.png", "fit dmp")
sorted(p.name for p in (OUT / "fit_dmp").iterdir())""",
    """ho = synthetic_reaches(4, seed=123)
xs = np.asarray(fits._rollout_batch(dmp_fit.params, ho))
fig, ax = plt.subplots(figsize=(5, 3))
for b in range(4):
    ax.plot(ho.demo[b, :, 0], ho.demo[b, :, 2], f"C{b}-", lw=2, alpha=0.4)
    ax.plot(xs[b, :, 0], xs[b, :, 2], f"C{b}--")
ax.set_title("held-out reaches (thick) vs fitted DMP (dashed)"); ax.set_xlabel("x [m]"); ax.set_ylabel("z [m]")""",
    """md:## Fit the gate so the transition sits at mid-reach""",
    """gate_fit = fits.fit_gate(12 if FULL else 4, steps=200 if FULL else 40, lr=0.04, seed=0)
print(f"fitted mu = {gate_fit.mu_s:.3f} s, sigma = {gate_fit.sigma_s:.3f} s")
print(f"DMP transition (goal influence = 1/2): {gate_fit.dmp_transition0_s:.3f} s at the start -> "
      f"{gate_fit.dmp_transition_s:.3f} s fitted; humans switch at {gate_fit.human_transition_s:.3f} s")
T = 151
I = np.asarray(fits.goal_influence(gate_fit.params, T, 0.01))
b = fits.human_feedback_share(synthetic_reaches(4, seed=0)).mean(0)
fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(np.arange(T) * 0.01, I, label="DMP goal influence I(t)")
ax.plot(np.arange(T) * 0.01, b, "--", label="human feedback share b(t)")
ax.axvline(gate_fit.human_transition_s, color="0.5", lw=0.8); ax.legend(); ax.set_xlabel("t [s]")""",
    """md:## Write a tuned config with the fitted DMP and gate (the `jaxtele.export` schema)""",
    """from jaxtele.tuning import configs
cfg = configs.load("default")
cfg = configs.merge_dmp(cfg, dmp_fit.params)
cfg = configs.merge_gate(cfg, gate_fit.params)   # both fits use tau = 1 s
path = configs.save(cfg, OUT / "tuned_dmp.json")
print("wrote", path, "| mu =", configs.load(path)["handover"]["dmp"]["mu"])""",
]

NB02 = [
    """md:# 02 — Fit the agent's activation parameters (seed 1) on the differentiable surrogate

MJX contacts are not reverse-mode differentiable (the constraint solver's while-loop), so the
agent thresholds are fitted on the documented surrogate of :mod:`jaxtele.tuning.agent_fit`
(kinematic arm + soft agent + soft grasp-success model, built from the same kernels), and the
result is checked by the *hard* simulation (C MuJoCo on a CPU, MJX on an accelerator) on
held-out synthetic users. The shipped tuned config is this fit at full size (ONE_DOF, 32 users,
60 steps per start, 3 starts over the goal inset).""",
    SETUP,
    """from jaxtele.tuning import agent_fit, plots
from jaxtele.arbitration import default_agent_params
technique = "ONE_DOF"
fit = agent_fit.fit_agent(technique, n_users=32 if FULL else 4, steps=60 if FULL else 10, seed=0,
                          checkpoint_dir=OUT / "fit_agent",
                          **({} if FULL else dict(starts=({}, {"goal_inset_m": 0.03}))))
print(json.dumps(fit.summary, indent=1))
plots.plot_losses(fit.fit.losses, OUT / "fit_agent_loss.png", "fit agent (surrogate)")""",
    """md:## Held-out users, hard evaluation: fitted vs hand-set defaults""",
    """ev = agent_fit.evaluate_holdout(technique, fit.params, default_agent_params(),
                                n_users=40 if FULL else 2, tries=5 if FULL else 1, seed=1)
print(json.dumps(ev, indent=1))""",
]

NB03 = [
    """md:# 03 — Monte Carlo studies: avateering (seed 1) and handover (seed 2)

The seeds' designs — 15 users × 5 tries × 5 techniques in randomised unique orders; 7 partners ×
3 postures × (5 base + 5 speeds × 3 + verbal × 5) — simulated (C MuJoCo on a CPU, MJX on an
accelerator: `backend="auto"`) and analysed as in the
papers (RM-ANOVA + Holm-corrected paired t-tests; success tables, Kruskal–Wallis, Spearman).""",
    SETUP,
    """from jaxtele.tuning import avateering_study, handover_study, plots, report, configs
cfg = configs.load()   # the shipped tuned config
av = avateering_study(15 if FULL else 6, 5 if FULL else 2, seed=0, agent_params=configs.agent_params(cfg))
print(report.avateering_table(av))
plots.plot_avateering(av, OUT / "avateering.png")""",
    """ho = handover_study(7 if FULL else 1, seed=0, dmp_params=configs.dmp_params(cfg),
                    **({} if FULL else dict(n_base=1, speed_reps=1, verbal_reps=1)))
print(report.handover_table(ho))
plots.plot_handover(ho, OUT / "handover.png")""",
    """report.write_json(av, OUT / "avateering.json"); report.write_json(ho, OUT / "handover.json")
sorted(p.name for p in OUT.glob("*.png"))""",
]

NB04 = [
    """md:# 04 — Export the tuned kernels and run them in the real-time loop

`jaxtele export` writes a bundle (config JSON + `jax.export` artifacts); `jaxtele run` loads it,
checks schema, hash and versions, and runs the loop against a synthetic source.""",
    SETUP,
    """import subprocess, sys
from jaxtele.tuning import configs
bundle = OUT / "bundle"
cmd = [sys.executable, "-m", "jaxtele.cli", "export", "--config", str(configs.TUNED_PATH),
       "--out", str(bundle), "--overwrite"]
print(" ".join(cmd)); r = subprocess.run(cmd, capture_output=True, text=True); print(r.stdout[-2000:], r.stderr[-2000:])
assert r.returncode == 0
sorted(p.name for p in bundle.iterdir())""",
    """stats = OUT / "run.json"
cmd = [sys.executable, "-m", "jaxtele.cli", "run", "--bundle", str(bundle), "--source", "synthetic",
       "--duration", "20" if FULL else "2", "--virtual-clock", "--viewer", "off", "--json", str(stats)]
print(" ".join(cmd)); r = subprocess.run(cmd, capture_output=True, text=True); print(r.stdout[-2000:], r.stderr[-2000:])
assert r.returncode == 0
s = json.loads(stats.read_text())
{k: s[k] for k in ("ticks", "p50_ms", "p99_ms", "max_ms", "misses", "held")}""",
]


def main() -> None:
    for name, cells in (("01_fit_dmp", NB01), ("02_fit_agent", NB02), ("03_monte_carlo", NB03),
                        ("04_export_and_run", NB04)):
        nbf.write(nb(cells), HERE / f"{name}.ipynb")
        print("wrote", HERE / f"{name}.ipynb")


if __name__ == "__main__":
    main()
