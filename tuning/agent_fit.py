r"""Fit the agent's activation parameters on a differentiable surrogate of the plank trial.

Why a surrogate. MJX contacts are not reverse-mode differentiable (the constraint solver's
``while_loop``), so gradients cannot flow through the plank physics. The fit therefore runs the
*same* agent kernel (:func:`jaxtele.arbitration.agent_step`, ``soft=True``) in closed loop with

* a **kinematic arm**: the position servos as a first-order lag,
  ``q_robot ← q_robot + β (q_cmd - q_robot)``, ``β = 1 - exp(-dt / SERVO_TAU_S)``;
  pads at :func:`jaxtele.arbitration._arms.arms_fk` (the same FK the agent uses);
* a **soft contact model**: pad *i* touches its plank side face (right pad: -y face, left: +y)
  with probability ``σ(pen/T_c) σ((h_u + a_u - |Δu|)/T_c) σ((h_v + a_v - |Δv|)/T_c)`` where
  ``pen`` is the pad's penetration behind the face plane, ``Δu, Δv`` its in-plane offsets, ``h``
  the face and ``a`` the pad half extents (pad 4.4 × 5 cm), ``T_c = 2 mm``; the contact
  probability is fed back to the agent as ``obs.contact``;
* a **soft grasp-success model**, the soft twin of :func:`jaxtele.sim.plank.classify`'s "grasped":
  both pads in contact while their mean height is ``LIFT_DZ`` above the plank's rest centre,
  ``G = smoothmax_k c_r(k) c_l(k) σ((z̄_k - z_rest - LIFT_DZ)/T_z)`` (``smoothmax`` = log-mean-exp
  with sharpness 30);
* a **grip-hold (slip) model**: a side squeeze holds the plank through the turn and the walk
  only if the pads grip it near its centre of mass: with ``Δu_i`` the pad's offset from its face
  centre along the plank's long axis at the grasp tick, the grip holds with probability
  ``H_k = σ((U_HOLD - |Δu_r|)/T_HOLD) σ((U_HOLD - |Δu_l|)/T_HOLD)``, ``U_HOLD = 4 cm``,
  ``T_HOLD = 5 mm``. Calibrated on the C-MuJoCo plank trials (NO_DOF, 15 held-out users × 5
  tries, default parameters): 17 of the 31 drops during transport had the pads more than 4 cm
  from the plank's centre along it (the plank pivots out of an end grip), against 3 of the 29
  successes. The other drops (the grasp locked on first contact with the pads 3-5 cm below the
  plank's centre, gripping it with their upper edges) are not modelled;
* a **soft release-success model**: the lock is released during the user's release gesture and
  not before, after a grasp that holds:
  ``R = smoothmax_k(g_k H_k) · smoothmax_{k∈gesture} rel_k · (1 - smoothmax_{k∉gesture} rel_k)``;
* a **discreetness penalty**: the mean commanded-path deviation from the user's path
  (``info["path_dev_m"]``) in cm.

Loss: ``L = -mean_users (R + w_G G) + λ · mean path_dev_cm`` (``w_G = 0.5``, ``λ = 0.02``): the
primary term is the whole task (grasp, carry, let go on the gesture), the grasp alone is a
secondary shaping term (with the grasp as the primary term the fit traded transport success for
grasps it could not keep: issue-7 notes), over a
population of synthetic users (:func:`synthetic_users`: the *same* user and Kinect models as the
MJX evaluation, :mod:`jaxtele.sim.users`, with another seed). The soft gates' temperatures are
scaled by ``TEMP_SCALE = 0.1`` during the fit: at the agent's default temperatures the soft
kernel's products of many partly-open gates never activate on these users, while at 0.1× the
soft rollout tracks the hard one. The fitted parameters are the activation thresholds (radius,
half-plane margins, field base and growth, dot threshold, α, speed threshold, release
roll/hold), parameterised as ``θ = θ₀ exp(z)`` (all positive), ``|z| ≤ 1.5``; parameters a
technique does not use get zero gradient and stay put (the JIT field for the non-JIT techniques).

Known limits (measured, see the issue-7 report): the surrogate's plank does not move, so its lock
is rigid apart from the grip-hold model above; with few users the loss landscape is rough (single
trials flip) and the fit overfits the training users (use >= 32).

Evaluation is always hard: :func:`evaluate_holdout` runs the MJX plank trials
(:mod:`jaxtele.tuning.runners`) on users of a *different* seed with the defaults and the fitted
parameters.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtele.tuning.fit import FitResult, optimize

from jaxtele.errors import RangeError, UnknownNameError

FIT_FIELDS = ("radius_m", "plane_margin_y_m", "plane_margin_z_m", "front_margin_m",
              "goal_inset_m", "field_base_m_s", "field_growth_1_s", "dot_threshold", "alpha_rad",
              "speed_threshold_m_s", "release_roll_rad", "release_hold_s")
DT = 0.032                 # control tick of the plank sim (8 × 4 ms)
SERVO_TAU_S = 0.05         # position-servo lag of the kinematic arm
PLANK_CENTER = (0.16, 0.0, -0.11)
PLANK_SIZE = (0.16, 0.116, 0.024)
PAD_HALF = (0.022, 0.025)  # pad half extents along the face (x) and vertical (z), darwin.xml
LIFT_DZ = 0.01
T_CONTACT = 0.002
T_Z = 0.003
W_GRASP = 0.5
LAMBDA_DEV = 0.02
TEMP_SCALE = 0.1           # the soft gates' temperatures × this during the fit (see module doc)
U_HOLD = 0.04              # m, grip-hold model: pads within this of the plank centre along it
T_HOLD = 0.005             # m, its softness

class Users(NamedTuple):
    q_user: np.ndarray     # shape=(B, T, 2, 3) user arm angles per tick (after the sensor), rad
    valid: np.ndarray      # shape=(B, T) tracking valid
    lean: np.ndarray       # shape=(B, T) torso lean, rad
    yaw: np.ndarray        # shape=(B, T) torso yaw, rad
    gesture: np.ndarray    # shape=(B, T) 1 while the user intends the release gesture


def synthetic_users(n: int, *, seed: int = 0, tries: int = 1, population: str = "mixed",
                    horizon_s: float | None = None) -> Users:
    """``n × tries`` surrogate trials of synthetic users.

    The users are those of the MJX evaluation (:func:`jaxtele.sim.users.sample_users` seen
    through :func:`jaxtele.sim.users.observe_user`: minimum-jerk reaches with per-user bias,
    signal-dependent noise, tremor, transport drift, Kinect noise/latency/dropouts and Holt
    smoothing), so the fit and the hard evaluation share one population model; only the seeds
    differ. The gesture mask marks the ticks where the user's *intended* pose is the release
    gesture (both θ3 ≥ 0.9 rad).
    """
    import jax
    import jax.numpy as jnp
    from jaxtele.sim import users as su

    key = jax.random.PRNGKey(seed)
    ku, ko = jax.random.split(key)
    up = su.sample_users(ku, n, population)
    up = jax.tree_util.tree_map(lambda x: jnp.repeat(x, tries, axis=0), up)
    B = n * tries
    dur = float(np.max(np.asarray(su.trial_duration(up)))) if horizon_s is None else horizon_s
    T = int(np.ceil(dur / DT)) + 1
    keys = jax.random.split(ko, B)
    qm, valid, lean, yaw, qt = jax.jit(jax.vmap(lambda u, k: su.observe_user(u, k, T, DT)))(up, keys)
    gest = (np.asarray(qt)[..., 1] >= 0.9).all(axis=-1)
    f32 = lambda x: np.asarray(x, dtype=np.float32)
    return Users(f32(qm), np.asarray(valid, bool), f32(lean), f32(yaw), gest.astype(np.float32))


def _soft_contact(p, faces, i_face):
    import jax
    import jax.numpy as jnp

    c, n, u, v, h = (faces.center[i_face], faces.normal[i_face], faces.u[i_face], faces.v[i_face],
                     faces.half[i_face])
    d = p - c
    pen = -jnp.dot(d, n)
    du, dv = jnp.dot(d, u), jnp.dot(d, v)
    s = jax.nn.sigmoid
    return (s(pen / T_CONTACT) * s((h[0] + PAD_HALF[0] - jnp.abs(du)) / T_CONTACT)
            * s((h[1] + PAD_HALF[1] - jnp.abs(dv)) / T_CONTACT))


def _grip_hold(p, faces, i_face):
    """Grip-hold probability of one pad at ``p`` on face ``i_face`` (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    du = jnp.dot(p - faces.center[i_face], faces.u[i_face])
    return jax.nn.sigmoid((U_HOLD - jnp.abs(du)) / T_HOLD)


def _smoothmax(x, k: float = 30.0):
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    return jnp.clip(logsumexp(k * x) / k - jnp.log(x.shape[0]) / k, 0.0, 1.0)


def surrogate_trial(params, technique: str, user, soft: bool = True):
    """One surrogate trial of one user (:class:`Users` row, leaves with a leading T) ->
    ``(G, R, path_dev_cm)`` (scalars)."""
    import jax
    import jax.numpy as jnp

    from jaxtele.arbitration import _arms, agent_step, init_agent_state, make_obs, plank_faces

    q_user = user.q_user
    dtype = q_user.dtype
    faces = plank_faces(jnp.asarray(PLANK_CENTER, dtype), jnp.zeros((), dtype),
                        jnp.asarray(PLANK_SIZE, dtype))
    beta = 1.0 - np.exp(-DT / SERVO_TAU_S)
    i_right = jnp.argmin(faces.normal[:, 1])   # the -y side face (robot's right)
    i_left = jnp.argmax(faces.normal[:, 1])
    q0 = q_user[0]
    st0 = init_agent_state(q0)
    c0 = jnp.zeros((2,), dtype)

    def body(carry, x):
        qu, val, le, ya = x
        st, qr, contact = carry
        obs = make_obs(qu, qr, faces, contact=contact, valid=val, dt=DT, lean_rad=le, yaw_rad=ya)
        st, qc, info = agent_step(params, technique, st, obs, soft=soft, mirror=True)
        qr = qr + beta * (qc - qr)
        p = _arms.arms_fk(qr)
        cr = _soft_contact(p[0], faces, i_right)
        cl = _soft_contact(p[1], faces, i_left)
        contact = jnp.stack([cr, cl])
        zbar = 0.5 * (p[0, 2] + p[1, 2])
        grasp = cr * cl * jax.nn.sigmoid((zbar - PLANK_CENTER[2] - LIFT_DZ) / T_Z)
        hold = _grip_hold(p[0], faces, i_right) * _grip_hold(p[1], faces, i_left)
        return (st, qr, contact), (grasp, grasp * hold, info["released"],
                                   jnp.mean(info["path_dev_m"]))

    _, (g, gh, rel, dev) = jax.lax.scan(body, (st0, q0, c0),
                                        (q_user, user.valid, user.lean, user.yaw))
    in_g = user.gesture.astype(dtype)
    G = _smoothmax(g)
    R = _smoothmax(gh) * _smoothmax(rel * in_g) * (1.0 - _smoothmax(rel * (1.0 - in_g)))
    return G, R, 100.0 * jnp.mean(dev)


class AgentFit(NamedTuple):
    params: object        # AgentParams (best)
    fit: FitResult
    summary: dict


def _to_params(base, z):
    import jax.numpy as jnp

    return base._replace(**{k: getattr(base, k) * jnp.exp(z[k]) for k in FIT_FIELDS})


def surrogate_objective(base, technique, q_users):
    """``z -> (loss, (G, R, dev))`` over a batch of :class:`Users` ``q_users`` (leading B)."""
    import jax
    import jax.numpy as jnp

    from jaxtele.arbitration import scale_temperatures

    def obj(z):
        p = scale_temperatures(_to_params(base, z), TEMP_SCALE)
        G, R, dev = jax.vmap(lambda u: surrogate_trial(p, technique, u))(q_users)
        loss = -jnp.mean(R + W_GRASP * G) + LAMBDA_DEV * jnp.mean(dev)
        return loss, (G, R, dev)

    return obj


# Restarts of the gradient fit (overrides of the initial parameters). The goal inset only acts
# through a clamp of the goal point to the face (jaxtele.arbitration.geometry): wherever no goal is
# clamped the loss is flat in it, so one start cannot move it; the fit runs one gradient descent
# per start and keeps the lowest training loss (measured: the surrogate's task success rises
# from 1 to 2 cm of inset for ONE_DOF, then falls, while its grasp term falls).
DEFAULT_STARTS = ({}, {"goal_inset_m": 0.02}, {"goal_inset_m": 0.03})


def fit_agent(technique: str = "NO_DOF", *, n_users: int = 16, tries: int = 1, steps: int = 150,
              lr: float = 0.03, seed: int = 0, progress: bool = True, checkpoint_dir=None,
              init=None, starts=DEFAULT_STARTS) -> AgentFit:
    """Fit the activation parameters of ``technique`` on the surrogate (see the module docstring).

    ``starts``: initial-value overrides ``{field: value}`` (fields of :data:`FIT_FIELDS`), one
    gradient descent of ``steps`` steps per start; the start with the lowest final training loss
    wins (``summary["starts"]`` lists them all).

    Returns the best parameters and a summary with the surrogate's soft grasp / release success
    and path deviation before and after, on the training users and on held-out surrogate users.
    """
    import jax
    import jax.numpy as jnp
    import optax

    from jaxtele.arbitration import TECHNIQUES, default_agent_params

    technique = str(technique).upper()
    if technique not in TECHNIQUES or technique == "FREE":
        raise UnknownNameError(f"--technique: expected one of {TECHNIQUES[1:]}, got {technique!r}")
    base = default_agent_params() if init is None else init
    users = jax.tree_util.tree_map(jnp.asarray, synthetic_users(n_users, seed=seed, tries=tries))
    held = jax.tree_util.tree_map(jnp.asarray, synthetic_users(max(4, n_users // 2), seed=seed + 7919))
    obj = surrogate_objective(base, technique, users)
    obj_ho = jax.jit(surrogate_objective(base, technique, held))
    z0 = {k: jnp.zeros((), base.radius_m.dtype) for k in FIT_FIELDS}
    starts = tuple(starts) or ({},)
    for st_ in starts:
        bad = set(st_) - set(FIT_FIELDS)
        if bad:
            raise UnknownNameError(f"starts: not fitted field(s) {sorted(bad)}; fitted: {FIT_FIELDS}")
        for k, v in st_.items():
            if not (np.isfinite(v) and v > 0):
                raise RangeError(f"starts: {k} must be a positive number, got {v}")

    def project(z):
        return {k: jnp.clip(v, -1.5, 1.5) for k, v in z.items()}

    def loss_fn(z, key):
        return obj(z)[0]

    runs = []
    for i, st_ in enumerate(starts):
        zi = dict(z0)
        for k, v in st_.items():
            zi[k] = jnp.clip(jnp.log(jnp.asarray(v, base.radius_m.dtype) / getattr(base, k)), -1.5, 1.5)
        ck = None
        if checkpoint_dir is not None:
            from pathlib import Path

            ck = Path(checkpoint_dir) if len(starts) == 1 else Path(checkpoint_dir) / f"start_{i}"
        r = optimize(loss_fn, zi, steps=steps, optimizer=optax.adam(lr), seed=seed,
                     project=project, progress=progress,
                     desc=f"fit agent {technique} [{i + 1}/{len(starts)}]", checkpoint_dir=ck,
                     checkpoint_every=max(steps // 4, 1) if ck is not None else 0)
        runs.append((float(r.best_loss), i, r))
    best_loss, best_i, res = min(runs, key=lambda t: t[0])
    zb = jax.tree_util.tree_map(jnp.asarray, res.best_params)
    fitted = _to_params(base, zb)

    def stats(z, f):
        loss, (G, R, dev) = f(z)
        return {"loss": float(loss), "soft_grasp": float(jnp.mean(G)),
                "soft_release": float(jnp.mean(R)), "path_dev_cm": float(jnp.mean(dev))}

    obj_tr = jax.jit(obj)
    summary = {
        "technique": technique, "n_users": n_users, "steps": steps,
        "train_initial": stats(z0, obj_tr), "train_fitted": stats(zb, obj_tr),
        "holdout_surrogate_initial": stats(z0, obj_ho), "holdout_surrogate_fitted": stats(zb, obj_ho),
        "starts": [{"init": {k: float(v) for k, v in starts[i].items()}, "best_loss": lo,
                    "loss_initial": float(r.losses[0])} for lo, i, r in runs],
        "best_start": best_i,
        "params_initial": {k: float(getattr(base, k)) for k in FIT_FIELDS},
        "params_fitted": {k: float(getattr(fitted, k)) for k in FIT_FIELDS},
    }
    return AgentFit(fitted, res, summary)


def evaluate_holdout(technique: str, fitted, default, *, n_users: int = 15, tries: int = 5,
                     seed: int = 1, progress: bool = False, runner=None,
                     with_free: bool = False) -> dict:
    """Hard MJX evaluation on held-out users (``user_seed`` = 10⁶ + seed): defaults vs fitted.

    Runs the avateering study restricted to ``technique`` (plus ``FREE`` with ``with_free``) on
    the same users and noise streams for both parameter sets; returns the grasp/release rates of
    both, and paired t-tests (fitted vs default, over users) of the per-user grasp rates
    (``paired_t``) and task-success rates (grasped, carried and let go: ``paired_t_success``).
    """
    from jaxtele.tuning import stats as st
    from jaxtele.tuning.studies import avateering_study

    techs = (("FREE",) if with_free else ()) + (str(technique).upper(),)
    j = len(techs) - 1
    out = {}
    tabs = {}
    for name, p in (("default", default), ("fitted", fitted)):
        r = avateering_study(n_users, tries, seed, agent_params=p, runner=runner, techniques=techs,
                             user_seed=1_000_000 + seed, progress=progress)
        t = r["techniques"][techs[j]]
        out[name] = {"grasp_rate": t["grasp_rate"], "release_rate": t["release_rate"],
                     "release_rate_all": t["release_rate_all"], "n": t["n"],
                     "free_grasp_rate": (r["techniques"]["FREE"]["grasp_rate"] if with_free
                                         else None),
                     "metrics": {k: v["mean"] for k, v in t["metrics"].items()},
                     "trials_per_s": r["timing"]["trials_per_s"]}
        tabs[name] = np.asarray(r["per_user"]["grasp_rate"], dtype=np.float64)[:, j]
        tabs[name + "_success"] = np.asarray(r["per_user"]["success_rate"], dtype=np.float64)[:, j]
    out["grasp_gain"] = out["fitted"]["grasp_rate"] - out["default"]["grasp_rate"]
    out["success_gain"] = out["fitted"]["release_rate_all"] - out["default"]["release_rate_all"]
    for key, sfx in (("paired_t", ""), ("paired_t_success", "_success")):
        a, b = tabs["fitted" + sfx], tabs["default" + sfx]
        ok = np.isfinite(a) & np.isfinite(b)
        if ok.sum() >= 3 and np.any(a[ok] != b[ok]):
            tt = st.paired_ttest(a[ok], b[ok])
            out[key] = {"t": tt.t, "df": tt.df, "p": tt.p}
    out["held_out_user_seed"] = 1_000_000 + seed
    return out


__all__ = ["AgentFit", "FIT_FIELDS", "Users", "evaluate_holdout", "fit_agent", "surrogate_trial",
           "synthetic_users"]
