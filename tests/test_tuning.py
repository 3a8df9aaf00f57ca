"""jaxtele.tuning: designs, study analysis (planted effects), fitting harness, fits, CLI."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from jaxtele.tuning import designs, fit, studies
from scipy import stats as sps

from jaxtele.errors import RangeError

# ------------------------------------------------------------------------------------ designs


def test_avateering_design_seed_size_and_unique_orders():
    d = designs.avateering_design(15, 5, seed=3)
    assert d.n == 375
    k = len(designs.TECHNIQUE_NAMES)
    for u in range(15):
        sel = d.user == u
        assert sel.sum() == 25
        # each technique exactly `tries` times per user
        assert np.all(np.bincount(d.technique[sel], minlength=k) == 5)
        # rounds are permutations, all distinct
        order = np.argsort(d.position[sel])
        seq = d.technique[sel][order].reshape(5, k)
        assert all(sorted(r) == list(range(k)) for r in seq.tolist())
        assert len({tuple(r) for r in seq.tolist()}) == 5
    # reproducible from the seed, different for another seed
    d2 = designs.avateering_design(15, 5, seed=3)
    assert np.array_equal(d.technique, d2.technique)
    assert not np.array_equal(d.technique, designs.avateering_design(15, 5, seed=4).technique)
    # more tries than orders: balanced use of every order
    d3 = designs.avateering_design(3, 5, seed=0, techniques=("FREE", "NO_DOF"))
    first = d3.technique[(d3.position % 2 == 0)].reshape(3, 5)
    assert all(abs(int((r == 0).sum()) - int((r == 1).sum())) == 1 for r in first)
    with pytest.raises(RangeError):
        designs.avateering_design(0, 5)


def test_handover_design_matches_seed_tables():
    d = designs.handover_design(7, seed=1)
    assert d.n == 525  # Table I: 525 per direction
    assert (d.kind == 0).sum() == 105
    for s in range(5):  # Table II: 63 trials per speed condition
        assert ((d.kind == 1) & (d.speed == s)).sum() == 63
    assert (d.kind == 2).sum() == 105  # verbal: 105
    assert np.all(d.verbal == (d.kind == 2))
    assert np.all(d.speed[d.kind != 1] == designs.BASE_SPEED)
    for p in range(3):
        assert (d.posture == p).sum() == 175
    # base trials come first in every (partner, posture) session
    for pa, po in itertools.product(range(7), range(3)):
        sel = (d.partner == pa) & (d.posture == po)
        kinds = d.kind[sel][np.argsort(d.position[sel])]
        assert np.all(kinds[:5] == 0) and np.all(kinds[5:] != 0)
    assert designs.SPEED_FACTORS[0] == 1.0 and designs.SPEED_FACTORS[-1] == 0.25
    assert designs.SPEED_FACTORS[designs.BASE_SPEED] == 0.5


# ------------------------------------------------------------------- planted-effect runners

PLANTED_GRASP = {"FREE": 0.3, "NO_DOF": 0.85, "NO_DOF_JIT": 0.8, "ONE_DOF": 0.82, "TWO_DOF": 0.78}


def fake_plank_runner(seed, design, agent_params, n_users, user_seed, batch_size, progress,
                      backend="auto"):
    rng = np.random.default_rng(seed)
    skill = rng.normal(0.0, 0.08, size=n_users)
    p = np.array([PLANTED_GRASP[n] for n in design.techniques])[design.technique] + skill[design.user]
    grasp = rng.random(design.n) < np.clip(p, 0, 1)
    release = grasp & (rng.random(design.n) < 0.8)
    code = np.where(release, 1, np.where(grasp, 3, 2)).astype(np.int32)
    dev = np.where(design.technique == 0, 0.0, 0.01 * design.technique)
    return studies.AvateeringOutcome(grasp, release, code, ("TIMEOUT", "SUCCESS", "KNOCKED_OFF", "DROPPED"),
                                     {"path_dev_m": dev})


def fake_handover_runner(seed, design, dmp_params, n_partners, partner_seed, batch_size, progress,
                         backend="auto"):
    rng = np.random.default_rng(seed)
    p_fail = np.where(design.speed == 0, 0.2, 0.03)
    p_fail = np.where(design.kind == 2, 0.08, p_fail)
    fail = rng.random(design.n) < p_fail
    code = np.where(fail, np.where(design.speed == 0, 2, np.where(design.kind == 2, 3, 4)), 1)
    sf = np.asarray(designs.SPEED_FACTORS)[design.speed]
    meas = {m: rng.normal(size=design.n) for m in studies.MEASURES}
    meas["robot_peak_velocity_mps"] = 0.8 * sf + 0.05 * rng.normal(size=design.n)
    meas["end_time_diff_s"] = 1.0 / sf + 0.1 * rng.normal(size=design.n)
    return studies.HandoverOutcome(~fail, code.astype(np.int32),
                                   ("TIMEOUT", "SUCCESS", "TORQUE_STOP", "EARLY_TRIGGER", "MISSED"),
                                   meas)


def test_avateering_analysis_recovers_planted_effect():
    res = studies.avateering_study(15, 5, seed=2, runner=fake_plank_runner)
    assert res["study"] == "avateering" and res["n"] == 375
    t = res["techniques"]
    assert set(t) == set(designs.TECHNIQUE_NAMES)
    for name, p in PLANTED_GRASP.items():
        n = t[name]["n"]
        assert n == 75
        assert abs(t[name]["grasp_rate"] - p) < 4 * np.sqrt(p * (1 - p) / n) + 0.03
        assert 0.0 <= t[name]["release_rate"] <= 1.0
    a = res["tests"]["grasp"]["anova"]
    assert (a["df1"], a["df2"]) == (4, 56) and a["p"] < 1e-4
    # F from the interaction residuals of the per-user table (two-way layout, no replication)
    tab = np.asarray(res["per_user"]["grasp_rate"])
    gm = tab.mean()
    ssc = 15 * ((tab.mean(0) - gm) ** 2).sum()
    sse = ((tab - tab.mean(0) - tab.mean(1, keepdims=True) + gm) ** 2).sum()
    assert a["F"] == pytest.approx((ssc / 4) / (sse / 56), rel=1e-9)
    assert all(res["agent_beats_free_holm"].values())
    assert len(res["tests"]["grasp"]["pairwise"]) == 10
    pt = res["tests"]["grasp"]["pairwise"][0]
    assert pt["p"] == pytest.approx(sps.ttest_rel(tab[:, 0], tab[:, 1]).pvalue, rel=1e-8)
    assert t["TWO_DOF"]["metrics"]["path_dev_m"]["mean"] == pytest.approx(0.04)
    json.dumps(studies.to_json_ready(res), allow_nan=False)


def test_handover_analysis_tables_and_tests():
    res = studies.handover_study(7, seed=5, runner=fake_handover_runner)
    assert res["study"] == "handover" and res["n"] == 525
    assert set(res["by_speed"]) == set(designs.SPEED_NAMES)
    assert sum(v["n"] for v in res["by_posture"].values()) == 525
    assert res["by_speed"]["Sp. 1"]["n"] == 63 and res["by_condition"]["Verbal"]["n"] == 105
    assert res["by_speed"]["Sp. 1"]["rate"] < res["by_speed"]["Sp. 3"]["rate"]
    assert set(res["by_speed"]["Sp. 1"]["failures"]) == {"TORQUE_STOP"}
    assert set(res["by_condition"]["Verbal"]["failures"]) <= {"EARLY_TRIGGER"}
    kw = res["measures"]["robot_peak_velocity_mps"]["kruskal_speed"]
    assert kw["df"] == 4 and kw["p"] < 1e-10
    assert res["measures"]["distance_diff_m"]["kruskal_speed"]["p"] > 1e-3
    rho = res["spearman"]["end_time_diff_s|robot_peak_velocity_mps"]["rho"]
    assert rho < -0.8
    json.dumps(studies.to_json_ready(res), allow_nan=False)


def test_plots_write_pngs(tmp_path):
    from jaxtele.tuning import plots

    av = studies.avateering_study(4, 2, seed=0, runner=fake_plank_runner)
    ho = studies.handover_study(2, seed=0, runner=fake_handover_runner)
    files = plots.plot_avateering(av, tmp_path / "av.png") + plots.plot_handover(ho, tmp_path / "ho.png")
    files.append(plots.plot_losses([3.0, 2.0, 1.0], tmp_path / "loss.png"))
    assert len(files) == 5
    for f in files:
        with open(f, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------ fit harness


def test_optimize_quadratic_checkpoints_and_no_retrace(tmp_path):
    import jax.numpy as jnp
    import optax

    target = jnp.array([1.0, -2.0, 0.5])

    def loss(p, key):
        del key
        return jnp.sum((p["x"] - target) ** 2) + (p["y"] - 3.0) ** 2

    p0 = {"x": jnp.zeros(3), "y": jnp.zeros(())}
    opt = optax.adam(0.1)
    step = fit.make_step(loss, opt)
    n0 = fit.trace_count()
    r = fit.optimize(loss, p0, steps=300, optimizer=opt, step_fn=step, progress=False,
                     checkpoint_dir=tmp_path, checkpoint_every=100)
    np.testing.assert_allclose(r.params["x"], target, atol=1e-3)
    assert float(r.params["y"]) == pytest.approx(3.0, abs=1e-3)
    assert r.losses[0] == pytest.approx(1 + 4 + 0.25 + 9)
    assert r.losses[-1] < 1e-5
    # a second fit with new values reuses the compiled step
    r2 = fit.optimize(loss, {"x": jnp.ones(3), "y": jnp.ones(())}, steps=5, optimizer=opt,
                      step_fn=step, progress=False)
    assert fit.trace_count() - n0 == 1 and r2.losses.size == 5
    assert (tmp_path / "params_00100.npz").exists() and (tmp_path / "losses.json").exists()
    back = fit.load_params(tmp_path / "params_final.npz", p0)
    np.testing.assert_allclose(back["x"], r.params["x"])
    back_js = fit.load_params(tmp_path / "params_final.json", p0)
    np.testing.assert_allclose(back_js["x"], r.params["x"], rtol=1e-6)
    # reproducible from a seed with a stochastic loss
    import jax

    def noisy(p, key):
        return jnp.sum((p["x"] - jax.random.normal(key, (3,))) ** 2)

    a = fit.optimize(noisy, p0 | {}, steps=20, seed=7, progress=False).params["x"]
    b = fit.optimize(noisy, p0 | {}, steps=20, seed=7, progress=False).params["x"]
    np.testing.assert_array_equal(a, b)


def test_synthetic_reaches_properties():
    from jaxtele.tuning.reaches import synthetic_reaches

    r = synthetic_reaches(6, seed=0)
    assert r.demo.shape == r.goal.shape == (6, 151, 3)
    np.testing.assert_allclose(r.demo[:, 0], r.x0, atol=1e-6)
    # the reach ends on the (moved) goal, and moves smoothly (min-jerk: zero end velocities)
    np.testing.assert_allclose(r.demo[:, -1], r.goal[:, -1], atol=1e-5)
    v = np.diff(r.demo, axis=1) / r.dt
    assert np.abs(v[:, 0]).max() < 0.01 and np.abs(v[:, -1]).max() < 0.01
    np.testing.assert_allclose(r.transition / r.duration, 0.5, atol=0.03)


def test_fit_dmp_reduces_error_on_heldout_reaches():
    from jaxtele.tuning import fits

    r = fits.fit_dmp(8, steps=40, lr=0.03, seed=0, progress=False)
    assert r.rmse_m < 0.5 * r.rmse0_m
    assert r.rmse_holdout_m < 0.5 * r.rmse0_m
    assert r.fit.losses[-1] < r.fit.losses[0]
    assert 0.02 <= float(r.params.sigma) <= 0.5 and float(r.params.Kv) >= 0.0


def test_gate_fit_places_transition_where_humans_do():
    """Planted transitions at 35 % and 65 % of the reach: the fitted DMP's goal influence crosses
    one half within 30 ms of the humans' transition time (and the gate order follows)."""
    from jaxtele.tuning import fits

    out = {}
    for tr in (0.35, 0.65):
        g = fits.fit_gate(6, steps=60, lr=0.04, seed=1, transition=tr, progress=False)
        assert abs(g.dmp_transition_s - g.human_transition_s) < 0.03
        assert abs(g.dmp_transition0_s - g.human_transition_s) > 0.1  # the start was wrong
        out[tr] = g.mu_s
    assert out[0.35] < out[0.65]


def test_goal_influence_matches_closed_form_without_gate(x64):
    """With the gate fully open (μ << 0) eq. (7) is a critically damped 2nd-order system: the
    response to a unit goal step is 1 - (1 + ωt) e^{-ωt}, ω = √K (τ = 1)."""
    from jaxtele.tuning import fits

    p = fits.initial_dmp(K=64.0, mu=-5.0, sigma=0.1)
    T, dt = 101, 0.01
    I = np.asarray(fits.goal_influence(p, T, dt))
    t = np.arange(T) * dt
    np.testing.assert_allclose(I, 1 - (1 + 8 * t) * np.exp(-8 * t), atol=1e-6)


# ------------------------------------------------------------------------------------ CLI


def test_cli_evaluate_with_planted_runner(tmp_path, monkeypatch, capsys):
    from jaxtele.tuning import runners

    from jaxtele import cli

    monkeypatch.setattr(runners, "plank_runner", fake_plank_runner)
    monkeypatch.setattr(runners, "handover_runner", fake_handover_runner)
    out = tmp_path / "av.json"
    rc = cli.main(["evaluate", "--study", "avateering", "--users", "6", "--tries", "2", "--seed", "1",
                   "--json", str(out), "--plot", str(tmp_path / "av.png"), "--quiet",
                   "--config", "default"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["study"] == "avateering" and d["n"] == 60
    for name in designs.TECHNIQUE_NAMES:
        assert set(d["techniques"][name]) >= {"grasp_rate", "release_rate", "n"}
    assert (tmp_path / "av.png").exists()
    out = tmp_path / "ho.json"
    rc = cli.main(["evaluate", "--study", "handover", "--users", "2", "--json", str(out), "--quiet",
                   "--config", "default"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert set(d) >= {"study", "success_rate", "by_speed", "by_posture", "n"}
    assert d["n"] == 150
    rc = cli.main(["evaluate", "--study", "nope", "--quiet"])
    assert rc == 2
    assert "unknown study" in capsys.readouterr().err


def test_cli_fit_gate_writes_checkpoints_and_config(tmp_path):
    from jaxtele import cli
    from jaxtele.export.config import load_config

    cfg_out = tmp_path / "tuned.json"
    rc = cli.main(["fit", "gate", "--steps", "30", "--demos", "4", "--out", str(tmp_path / "g"),
                   "--config", "default", "--config-out", str(cfg_out), "--quiet", "--lr", "0.05"])
    assert rc == 0
    res = json.loads((tmp_path / "g" / "result.json").read_text())
    assert res["loss_final"] < res["loss_initial"]
    assert (tmp_path / "g" / "loss.png").exists() and (tmp_path / "g" / "params_best.npz").exists()
    cfg = load_config(cfg_out)
    assert cfg["handover"]["dmp"]["mu"] == pytest.approx(res["mu"], rel=1e-5)
    assert res["mu_s"] == pytest.approx(res["mu"] * cfg["handover"]["dmp"]["tau"], rel=1e-5)


# ----------------------------------------------------------------------------- agent surrogate


def test_soft_contact_against_hand_built_geometry():
    """Right pad on the plank's -y face (plank_faces of the seed-1 plank): 1 cm inside -> ~1, on
    the plane -> 1/2, 1 cm outside / beyond the face end / above the plank -> ~0."""
    import jax.numpy as jnp
    from jaxtele.tuning import agent_fit as af

    from jaxtele.arbitration import plank_faces

    f = plank_faces(jnp.asarray(af.PLANK_CENTER), jnp.zeros(()), jnp.asarray(af.PLANK_SIZE))
    y_face = af.PLANK_CENTER[1] - af.PLANK_SIZE[1] / 2
    p = lambda x, y, z: jnp.array([x, y, z])
    i_right = int(np.argmin(np.asarray(f.normal)[:, 1]))
    c = lambda q: float(af._soft_contact(q, f, i_right))
    assert c(p(0.16, y_face + 0.01, -0.11)) > 0.99
    assert c(p(0.16, y_face, -0.11)) == pytest.approx(0.5, abs=1e-3)
    assert c(p(0.16, y_face - 0.01, -0.11)) < 0.01
    assert c(p(0.16 + 0.08 + 0.022 + 0.01, y_face + 0.01, -0.11)) < 0.01   # beyond the end + pad
    assert c(p(0.16, y_face + 0.01, -0.11 + 0.012 + 0.025 + 0.01)) < 0.01  # above top + pad
    assert c(p(0.16, y_face + 0.01, -0.11 + 0.012 + 0.025 - 0.01)) > 0.98  # pad overlaps the side


def test_grip_hold_against_hand_built_geometry():
    """Grip-hold model: a pad at the plank's centre holds (~1), at U_HOLD along the plank 1/2,
    at its end (8 cm) ~0; the offset across the face (depth) and height do not count."""
    import jax.numpy as jnp
    from jaxtele.tuning import agent_fit as af

    from jaxtele.arbitration import plank_faces

    f = plank_faces(jnp.asarray(af.PLANK_CENTER), jnp.zeros(()), jnp.asarray(af.PLANK_SIZE))
    i_right = int(np.argmin(np.asarray(f.normal)[:, 1]))
    y_face = af.PLANK_CENTER[1] - af.PLANK_SIZE[1] / 2
    h = lambda dx, dy=0.0, dz=0.0: float(af._grip_hold(
        jnp.array([af.PLANK_CENTER[0] + dx, y_face + dy, af.PLANK_CENTER[2] + dz]), f, i_right))
    assert h(0.0) > 0.999
    assert h(af.U_HOLD) == pytest.approx(0.5, abs=1e-3)
    assert h(-af.U_HOLD) == pytest.approx(0.5, abs=1e-3)
    assert h(0.08) < 1e-3
    assert h(0.0, dy=0.01, dz=0.02) == pytest.approx(h(0.0), abs=1e-6)


def test_smoothmax_bounds():
    import jax.numpy as jnp
    from jaxtele.tuning import agent_fit as af

    assert float(af._smoothmax(jnp.full((50,), 0.3))) == pytest.approx(0.3, abs=1e-5)
    x = jnp.zeros(100).at[40].set(1.0)
    v = float(af._smoothmax(x))
    assert 0.8 < v <= 1.0  # one saturated tick out of 100 dominates
    assert float(af._smoothmax(jnp.zeros(10))) == pytest.approx(0.0, abs=1e-6)


def test_evaluate_holdout_pairs_default_and_fitted():
    from jaxtele.tuning import agent_fit as af

    from jaxtele.arbitration import default_agent_params

    def runner(seed, design, agent_params, n_users, user_seed, batch_size, progress):
        rng = np.random.default_rng(user_seed)
        free = np.asarray(design.techniques)[design.technique] == "FREE"
        p = np.where(free, 0.3, float(agent_params.radius_m) * 10.0)
        grasp = rng.random(design.n) < p
        out = studies.AvateeringOutcome(grasp, grasp, grasp.astype(np.int32), ("TIMEOUT", "SUCCESS"),
                                        {})
        return out

    d = default_agent_params(radius_m=0.05)
    f = default_agent_params(radius_m=0.09)
    ev = af.evaluate_holdout("NO_DOF", f, d, n_users=15, tries=4, seed=3, runner=runner)
    assert ev["default"]["grasp_rate"] == pytest.approx(0.5, abs=0.12)
    assert ev["fitted"]["grasp_rate"] == pytest.approx(0.9, abs=0.08)
    assert ev["grasp_gain"] > 0.2 and ev["paired_t"]["p"] < 0.01
    assert ev["held_out_user_seed"] == 1_000_003


def test_demo_main_job_runs_both_studies_small(tmp_path, capsys):
    """`jaxtele demo` at a tiny size: both studies run on the shipped tuned config, both tables
    print, every plot and JSON is written and the JSON has the documented keys."""
    from jaxtele.demo import run_demo

    r = run_demo(tmp_path / "demo", users=2, tries=1, partners=1, seed=0, progress=False,
                 quick_handover=True)
    out = capsys.readouterr().out
    assert "Avateering study" in out and "FREE" in out and "TWO_DOF" in out
    assert r["handover"] is not None and "handover" in out.lower()
    assert r["avateering"]["n"] == 2 * 1 * 5
    assert r["handover"]["n"] == 1 * 3 * 7
    for f in r["files"]:
        assert (tmp_path / "demo" / f).exists() or __import__("pathlib").Path(f).exists()
    av = json.loads((tmp_path / "demo" / "avateering.json").read_text())
    assert set(av["techniques"]) == set(designs.TECHNIQUE_NAMES)
    assert 0.0 <= av["techniques"]["FREE"]["grasp_rate"] <= 1.0
    ho = json.loads((tmp_path / "demo" / "handover.json").read_text())
    assert ho["study"] == "handover"
