"""Runners: the bridge from a study design to the simulations of :mod:`jaxtele.sim`.

Both runners use the trial runners' ``backend="auto"``: C MuJoCo on a CPU-only JAX, MJX with an
accelerator (README, "Two physics paths").

A runner takes ``(seed, design, params, n_subjects, population_seed, batch_size, progress)`` and
returns the per-trial outcome of :mod:`jaxtele.tuning.studies`.

* :func:`plank_runner` — :func:`jaxtele.sim.trials.run_plank_trials` once per technique on the
  same users (``sample_users(PRNGKey(user_seed), n, population)``); trial ``(user, attempt)`` of
  technique ``j`` is row ``(user, j, attempt)`` of the design. The synthetic users neither learn
  nor tire, so the randomised order is recorded but has no effect on the outcome; each
  technique gets its own noise stream (``fold_in(key, j)``). ``grasp`` = grasped and lifted,
  ``release`` = outcome ``SUCCESS`` (carried off and let go over the platform side).
  Discreetness metrics per trial, from the logged robot angles against the user's (sensor-side)
  commanded angles ``q_u``: ``dev_cm`` = mean pad-position distance ``|FK(q_robot) - FK(q_u)|``
  of the right arm over the trial, ``dev_max_cm`` its maximum, ``override_frac`` = fraction of
  ticks with a deviation above 2 cm. Free avateering (servo lag only) is the baseline.
* :func:`handover_runner` — one :class:`jaxtele.sim.handover.HandoverTrial` per design row from
  :func:`jaxtele.sim.partners.partner_trial` (R→H, the row's speed factor and trigger; partner
  ``pa`` in posture ``po`` is ``sample_partners(key, n)[po * n + pa]``), simulated in batches by
  :func:`jaxtele.sim.handover.rollout_handover`.
"""

from __future__ import annotations

import numpy as np

from jaxtele.errors import JaxteleError

AVATEERING_POPULATION = "mixed"   # half expert, half novice users (jaxtele.sim.users)
PLANK_DURATION_S = 12.0
HANDOVER_DURATION_S = 7.0


def _need(modname: str):
    import importlib

    try:
        return importlib.import_module(modname)
    except ImportError as e:  # pragma: no cover - depends on the build
        raise JaxteleError(f"{modname} is not importable: {e}") from None


def _chunks(n: int, size: int | None):
    size = n if not size else max(1, int(size))
    return [(i, min(n, i + size)) for i in range(0, n, size)]


def _dev_metrics(logs, qm, n_users, tries):
    """(n_users, tries) discreetness metrics from the right-arm pad paths."""
    import jax
    import jax.numpy as jnp

    from jaxtele.arbitration import _arms

    q_rob = jnp.reshape(logs.q_arms, (-1,) + logs.q_arms.shape[-3:])         # (B, T, 2, 3)
    q_u = jnp.reshape(qm, q_rob.shape)
    fk = jax.vmap(jax.vmap(_arms.arms_fk))
    d = jnp.linalg.norm(fk(q_rob)[..., 0, :] - fk(q_u)[..., 0, :], axis=-1)   # (B, T)
    sh = lambda x: np.asarray(x).reshape(n_users, tries)
    return {"dev_cm": sh(100 * d.mean(-1)), "dev_max_cm": sh(100 * d.max(-1)),
            "override_frac": sh((d > 0.02).mean(-1))}


def plank_runner(seed, design, agent_params, n_users, user_seed, batch_size=None, progress=False,
                 backend="auto"):
    """Avateering trials of ``design`` in the plank scene (seed 1). See the module docstring."""
    import jax

    trials_mod = _need("jaxtele.sim.trials")
    users_mod = _need("jaxtele.sim.users")
    plank = _need("jaxtele.sim.plank")
    from jaxtele.tuning.studies import AvateeringOutcome

    backend = trials_mod.resolve_backend(backend)
    plank.plank_scene()
    if backend == "mjx":   # build the (cached) MJX model eagerly: inside jit it would cache a tracer
        plank.plank_mjx_model()
    tries = int(design.attempt.max()) + 1
    users = users_mod.sample_users(jax.random.PRNGKey(user_seed), n_users, AVATEERING_POPULATION)
    key = jax.random.PRNGKey(seed)
    N = design.n
    grasp = np.zeros(N, bool)
    release = np.zeros(N, bool)
    code = np.zeros(N, np.int32)
    metrics = {k: np.full(N, np.nan) for k in ("dev_cm", "dev_max_cm", "override_frac")}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=N, desc="avateering trials", leave=False)
    for j, name in enumerate(design.techniques):
        kj = jax.random.fold_in(key, j)
        for a, b in _chunks(n_users, batch_size):
            ub = jax.tree_util.tree_map(lambda x, a=a, b=b: x[a:b], users)
            kb = jax.random.fold_in(kj, a)
            res = trials_mod.run_plank_trials(kb, name, agent_params, ub, tries,
                                              duration=PLANK_DURATION_S, return_logs=True,
                                              backend=backend)
            met = _dev_metrics(res.logs, res.q_user, b - a, tries)
            out = np.asarray(res.outcome)
            gr = np.asarray(res.grasped)
            sel = (design.technique == j) & (design.user >= a) & (design.user < b)
            rows = np.nonzero(sel)[0]
            uu, aa = design.user[rows] - a, design.attempt[rows]
            grasp[rows] = gr[uu, aa]
            code[rows] = out[uu, aa]
            release[rows] = gr[uu, aa] & (out[uu, aa] == plank.SUCCESS)
            for k, v in met.items():
                metrics[k][rows] = v[uu, aa]
            if bar is not None:
                bar.update(rows.size)
    if bar is not None:
        bar.close()
    return AvateeringOutcome(grasp, release, code, tuple(plank.OUTCOMES), metrics)


def handover_runner(seed, design, dmp_params, n_partners, partner_seed, batch_size=None,
                    progress=False, backend="auto"):
    """Handover trials of ``design`` (R→H) in the handover scene (seed 2).

    ``backend``: ``"c"`` (C MuJoCo in lockstep with the batched JAX controller), ``"mjx"`` or
    ``"auto"`` (``"c"`` on a CPU-only JAX) — :func:`jaxtele.sim.handover.rollout_handover`.
    """
    import jax
    import jax.numpy as jnp

    H = _need("jaxtele.sim.handover")
    partners_mod = _need("jaxtele.sim.partners")
    from jaxtele.tuning.designs import SPEED_FACTORS
    from jaxtele.tuning.studies import MEASURES, HandoverOutcome

    backend = H.resolve_backend(backend)
    H.handover_scene()
    if backend == "mjx":
        H.handover_mjx_model()  # eager, see plank_runner
    pp = partners_mod.sample_partners(jax.random.PRNGKey(partner_seed), n_partners)
    idx = design.posture.astype(np.int64) * n_partners + design.partner
    N = design.n
    T = int(round(HANDOVER_DURATION_S / H.DT_TICK))
    keys = jax.random.split(jax.random.PRNGKey(seed), N)
    fac = jnp.asarray(np.asarray(SPEED_FACTORS, np.float32)[design.speed])
    sel = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[idx], pp)
    partner_trial = partners_mod.partner_trial
    make = jax.jit(jax.vmap(lambda p, k, f, vb: partner_trial(p, k, f, 0, vb, T, H.DT_TICK)))
    trials = make(sel, keys, fac, jnp.asarray(design.verbal))
    fields = {"end_time_diff_s": "end_time_diff", "peak_velocity_time_diff_s": "peak_vel_time_diff",
              "distance_diff_m": "distance_diff", "end_position_error_m": "end_position_error",
              "robot_peak_velocity_mps": "robot_peak_velocity"}
    success = np.zeros(N, bool)
    code = np.zeros(N, np.int32)
    meas = {m: np.full(N, np.nan) for m in MEASURES}
    meas["max_torque_ratio"] = np.full(N, np.nan)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=N, desc="handover trials", leave=False)
    for a, b in _chunks(N, batch_size):
        tb = jax.tree_util.tree_map(lambda x, a=a, b=b: x[a:b], trials)
        _, res = H.rollout_handover(tb, dmp_params, backend=backend)
        success[a:b] = np.asarray(res.success)
        code[a:b] = np.asarray(res.outcome)
        for m, f in fields.items():
            meas[m][a:b] = np.asarray(getattr(res, f))
        meas["max_torque_ratio"][a:b] = np.asarray(res.max_torque_ratio)
        if bar is not None:
            bar.update(b - a)
    if bar is not None:
        bar.close()
    return HandoverOutcome(success, code, tuple(H.HANDOVER_OUTCOMES), meas)


__all__ = ["AVATEERING_POPULATION", "handover_runner", "plank_runner"]
