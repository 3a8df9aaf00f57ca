r"""Synthetic avateering users for the plank trial (seed 1 §IV–V), seen through the Kinect model.

A user is a :class:`UserParams` pytree (one example; batch with a leading axis). The user plans the
trial of seed 1 §V-C in the Darwin joint space (θ1 pitch, θ3 roll, θ5 elbow; the right arm is the
one that counts, the robot's left arm mirrors it; the left arm makes the release gesture too):

1. after a reaction delay, a **minimum-jerk reach** (Flash & Hogan 1985) to the pre-grasp pose
   beside the plank, then a squeeze and a lift (each a minimum-jerk segment),
2. **turn** by twisting the torso (yaw gesture) and **walk** by leaning forward (lean gesture) —
   the gesture thresholds/gains of :mod:`jaxtele.retarget.gestures` — to the platform edge,
3. the **release gesture**: both arms flung out (θ3 ≥ 0.9 rad).

Error sources (all per user; the distributions are in :data:`POPULATIONS`):

* ``bias`` (2, 3) rad — the user's individual joint-mapping bias (seed 1: "viewpoint,
  individually-unique and unilateral human-side control imprecision"): the systematic part of
  the whole chain from intention to robot angle — misjudged depth and height of the pads seen from
  the fixed viewpoint, the user's proprioceptive error, NiTE's systematic shoulder/elbow angle
  errors and the retargeting's body-proportion mismatch (the Kinect model adds only the *random*
  sensor errors). Assumption, **calibrated** (see below): N(0, 0.10) rad expert, N(0, 0.16) rad
  novice, clipped to ±0.55 rad.
* ``aim_sd`` — the per-trial part of the same error: in every trial the user misjudges where the
  plank's sides are by an offset drawn once for the trial, N(0, aim_sd²) rad on each joint of the
  pre-grasp/squeeze/lift targets (seed 1: "viewpoint" imprecision; a new attempt is a new
  judgement). Assumption, **calibrated**: 0.08 rad expert, 0.24 rad novice.

  Calibration of ``bias`` and ``aim_sd``: with the first guesses (bias 0.04/0.10 rad, no per-trial
  part) free avateering grasped ~95 % of the time, against seed 1's "agents twice as often as the
  control" (Fig. 6). The four numbers were raised so that free avateering of the mixed population
  grasps about half as often as the agents; the split between a per-user and a per-trial part
  follows the seed's consistent per-user gain (t(14) between -5.2 and -9.9: every user gains,
  which a purely per-user error — users who always or never grasp — cannot give). The agents'
  rates, the release rates and the statistics are outputs of the simulation, not targets.
* ``noise_k`` — **signal-dependent noise** (Harris & Wolpert 1998): the end point of each segment
  is perturbed by N(0, (k |Δq| sqrt(T_ref / T))²), i.e. proportional to the movement amplitude and
  larger for faster movements (speed–accuracy trade-off), T_ref = 1 s. Assumption: k = 0.05 expert,
  0.12 novice.
* ``confidence`` in [0, 1] — fast/confident (short reaches, short pauses) vs slow/careful; the
  seed observed confident users doing better with the JIT/2-DOF agents, careful ones with
  No-DOF/1-DOF. Reach time ``1.6 - 0.8 c`` s, pauses ``0.6 - 0.4 c`` s (assumption).
* ``tremor_rad`` at ``tremor_hz`` (physiological tremor, 8–12 Hz; amplitude assumption 0.3–0.6°).
* ``reaction_s`` — delay before the first movement (simple reaction time ≈ 0.2–0.35 s).
* ``drift_rad_s`` — **inadvertent drift of the hands during transport** (seed 1 §III: users
  "accidentally moving the end-effectors away from the grasp points as they attempt to move the
  plank away"), the seed's main failure of free avateering: θ3 opens at this rate (plus a random
  walk of ``drift_rad_s`` / 2 per sqrt(s)) from the lift until the release. Assumption: 0.01 ± 0.01
  rad/s expert, 0.06 ± 0.03 rad/s novice.
* ``turn_dir`` ±1 — turns left or right (seed: "the user can choose to turn and walk ... either to
  its left or right").

Users are open loop (they do not react to the plank slipping); that is stated as a limitation.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtele.sim.plank import POSE_LIFT, POSE_PREGRASP, POSE_REST, POSE_SQUEEZE

from jaxtele.errors import RangeError, ShapeError, UnknownNameError

T_REF = 1.0
RELEASE_ROLL = 1.15          # the user's release gesture target θ3 (beyond the 0.9 rad threshold)
TURN_YAW = 0.8               # torso yaw held to turn (rad; > 0.25 dead zone -> 0.6 rad/s)
WALK_LEAN = 0.4              # forward lean held to walk (rad; -> 0.08 m/s)
TURN_RATE = 0.6              # what the user expects the robot's yaw rate to be (rad/s)
WALK_SPEED = 0.08            # m/s
WALK_DIST = 0.25             # m the user intends to walk to the platform edge
BIAS_CLIP = 0.55             # rad, |bias| at most (inside the accepted ±0.6 rad)


class UserParams(NamedTuple):
    """One synthetic user (see the module docstring for sources). Leaves are float32 arrays."""

    bias: jax.Array          # shape=(2, 3) rad, joint-mapping bias (right, left)
    noise_k: jax.Array       # shape=() signal-dependent noise coefficient
    confidence: jax.Array    # shape=() in [0, 1]: 1 = fast/confident, 0 = slow/careful
    tremor_rad: jax.Array    # shape=() tremor amplitude (rad)
    tremor_hz: jax.Array     # shape=() tremor frequency (8-12 Hz)
    reaction_s: jax.Array    # shape=() reaction delay (s)
    drift_rad_s: jax.Array   # shape=() transport drift rate of θ3 (rad/s, opening)
    turn_dir: jax.Array      # shape=() +1 left, -1 right
    aim_sd: jax.Array        # shape=() per-trial target misjudgement sd (rad)


# population -> (bias sd, noise_k (lo, hi), confidence (lo, hi), tremor (lo, hi) rad,
#                reaction (lo, hi) s, drift mean, drift sd)
POPULATIONS = {
    "expert": dict(bias_sd=0.10, aim_sd=0.08, noise_k=(0.03, 0.07), confidence=(0.5, 1.0),
                   tremor=(0.004, 0.007), reaction=(0.2, 0.3), drift=(0.01, 0.01)),
    "novice": dict(bias_sd=0.16, aim_sd=0.24, noise_k=(0.08, 0.16), confidence=(0.0, 0.8),
                   tremor=(0.006, 0.011), reaction=(0.25, 0.4), drift=(0.06, 0.03)),
}


def sample_users(key, n: int, population: str = "novice") -> UserParams:
    """Draw ``n`` users of a population (``"expert"``, ``"novice"`` or ``"mixed"`` = half each)."""
    if population not in (*POPULATIONS, "mixed"):
        raise UnknownNameError(f"unknown population {population!r}; known: expert, novice, mixed")
    n = int(n)
    if n < 1:
        raise RangeError(f"n must be >= 1, got {n}")
    if population == "mixed":
        ka, kb = jax.random.split(key)
        ne = n // 2
        parts = [sample_users(ka, max(ne, 1), "expert"), sample_users(kb, n - ne, "novice")]
        if ne == 0:
            parts = parts[1:]
        return jax.tree.map(lambda *x: jnp.concatenate(x, axis=0), *parts)
    P = POPULATIONS[population]
    ks = jax.random.split(key, 8)
    u = lambda k, lohi: jax.random.uniform(k, (n,), minval=lohi[0], maxval=lohi[1])
    return UserParams(
        bias=jnp.clip(P["bias_sd"] * jax.random.normal(ks[0], (n, 2, 3)), -BIAS_CLIP, BIAS_CLIP),
        noise_k=u(ks[1], P["noise_k"]), confidence=u(ks[2], P["confidence"]),
        tremor_rad=u(ks[3], P["tremor"]), tremor_hz=u(ks[4], (8.0, 12.0)),
        reaction_s=u(ks[5], P["reaction"]),
        drift_rad_s=jnp.maximum(P["drift"][0] + P["drift"][1] * jax.random.normal(ks[6], (n,)), 0.0),
        turn_dir=jnp.where(jax.random.bernoulli(ks[7], 0.5, (n,)), 1.0, -1.0),
        aim_sd=jnp.full((n,), P["aim_sd"], jnp.float32),
    )


_RANGES = {  # field -> (lo, hi) accepted at the boundary
    "bias": (-0.6, 0.6), "noise_k": (0.0, 1.0), "confidence": (0.0, 1.0),
    "tremor_rad": (0.0, 0.1), "tremor_hz": (1.0, 30.0), "reaction_s": (0.0, 2.0),
    "drift_rad_s": (0.0, 1.0), "turn_dir": (-1.0, 1.0), "aim_sd": (0.0, 0.6),
}


def validate_users(users: UserParams) -> int:
    """Check shapes and ranges of a batch of users; returns the batch size. Raises before any compile."""
    if not isinstance(users, UserParams):
        raise ShapeError(f"users must be UserParams, got {type(users).__name__}")
    b = np.shape(users.noise_k)
    if len(b) != 1:
        raise ShapeError(f"users must have one leading batch axis, got noise_k shape {b}")
    n = b[0]
    for f in UserParams._fields:
        v = np.asarray(getattr(users, f))
        want = (n, 2, 3) if f == "bias" else (n,)
        if v.shape != want:
            raise ShapeError(f"users.{f}: expected shape {want}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise RangeError(f"users.{f} has non-finite values")
        lo, hi = _RANGES[f]
        if np.any(v < lo) or np.any(v > hi):
            raise RangeError(f"users.{f} out of range [{lo}, {hi}]: min {v.min():.4g}, max {v.max():.4g}")
    if np.any(np.abs(np.abs(np.asarray(users.turn_dir)) - 1.0) > 1e-6):
        raise RangeError("users.turn_dir must be +1 or -1")
    return int(n)


def _mj(u):
    u = jnp.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def user_intent(user: UserParams, key, T: int, dt: float):
    """The user's own motion over ``T`` ticks of ``dt``: ``(q (T, 2, 3), lean (T,), yaw (T,))``.

    One user (no batch axis). ``q`` are the angles the user's arms take (what a perfect sensor sees).
    """
    f32 = jnp.float32
    c = user.confidence
    reach = 1.6 - 0.8 * c
    pause = 0.6 - 0.4 * c
    seg = 0.6 * reach
    k = jax.random.split(key, 6)
    rest = jnp.asarray(POSE_REST, f32)
    targets = jnp.stack([jnp.asarray(POSE_PREGRASP, f32), jnp.asarray(POSE_SQUEEZE, f32),
                         jnp.asarray(POSE_LIFT, f32)])                      # (3, 3)
    durs = jnp.stack([reach, seg, seg])
    # signal-dependent end-point noise per segment and arm: sd = k |dq| sqrt(T_ref / T)
    prev = jnp.concatenate([rest[None], targets[:-1]], axis=0)
    amp = jnp.abs(targets - prev)                                          # (3, 3)
    sd = user.noise_k * amp * jnp.sqrt(T_REF / durs)[:, None]
    eps = jax.random.normal(k[0], (2, 3, 3)) * sd[None]
    aim = user.aim_sd * jax.random.normal(k[3], (2, 1, 3))                  # per trial, all segments
    pts = targets[None] + user.bias[:, None, :] + aim + eps                 # (2, 3 segs, 3)
    start = jnp.broadcast_to(rest, (2, 3)) + user.bias
    t_starts = user.reaction_s + jnp.cumsum(jnp.stack([0.0, reach + pause, seg + pause]))
    t_lift_end = t_starts[2] + seg
    t_turn0 = t_lift_end + pause
    turn_dur = (jnp.pi / 2) / TURN_RATE
    t_walk0 = t_turn0 + turn_dur + pause
    walk_dur = WALK_DIST / WALK_SPEED
    t_rel0 = t_walk0 + walk_dur + pause

    t = (jnp.arange(T, dtype=f32) + 1.0) * dt
    q = jnp.broadcast_to(start, (T, 2, 3))
    a_prev = start
    for i in range(3):
        u = _mj((t - t_starts[i]) / durs[i])[:, None, None]
        q = q + u * (pts[:, i][None] - a_prev[None])
        a_prev = pts[:, i]
    # transport drift (opening θ3) with a random-walk part, from the lift end to the release
    tau_d = jnp.clip(t - t_lift_end, 0.0, None)
    rw = jnp.cumsum(jax.random.normal(k[1], (T, 2)) * jnp.sqrt(dt), axis=0) * (user.drift_rad_s * 0.5)
    rw = rw * (t > t_lift_end)[:, None]
    drift = user.drift_rad_s * tau_d[:, None] + rw
    drift = jnp.where((t < t_rel0)[:, None], drift, drift_at(drift, t, t_rel0))
    q = q.at[:, :, 1].add(drift)
    # release gesture: both arms flung out
    u_rel = _mj((t - t_rel0) / 0.5)[:, None]
    q = q.at[:, :, 1].set(q[:, :, 1] + u_rel * (RELEASE_ROLL - q[:, :, 1]))
    # tremor (8-12 Hz), random phase per joint
    ph = jax.random.uniform(k[2], (2, 3), maxval=2 * jnp.pi)
    q = q + user.tremor_rad * jnp.sin(2 * jnp.pi * user.tremor_hz * t[:, None, None] + ph[None])
    # gestures: torso yaw for the turn, lean for the walk (min-jerk onsets of 0.4 s)
    on = lambda t0, t1: _mj((t - t0) / 0.4) - _mj((t - t1) / 0.4)
    yaw = user.turn_dir * TURN_YAW * on(t_turn0, t_turn0 + turn_dur)
    lean = WALK_LEAN * on(t_walk0, t_walk0 + walk_dur)
    return q.astype(f32), lean.astype(f32), yaw.astype(f32)


def drift_at(drift, t, t_rel0):
    """Hold the drift at its value when the release starts (helper of :func:`user_intent`)."""
    k = jnp.clip(jnp.sum(t < t_rel0) - 1, 0, drift.shape[0] - 1)
    return jnp.broadcast_to(drift[k], drift.shape)


def trial_duration(user: UserParams) -> jax.Array:
    """Planned end of the user's release gesture (s) — the trial length a user needs."""
    c = user.confidence
    reach, pause = 1.6 - 0.8 * c, 0.6 - 0.4 * c
    seg = 0.6 * reach
    return (user.reaction_s + reach + 2 * seg + 4 * pause + (jnp.pi / 2) / TURN_RATE
            + WALK_DIST / WALK_SPEED + 0.5)


def observe_user(user: UserParams, key, T: int, dt: float, sensor=None, latency_frames: int = 2):
    """The user seen through the Kinect model and retargeted to Darwin angles.

    Returns ``(q_meas (T, 2, 3), valid (T,), lean (T,), yaw (T,), q_true (T, 2, 3))``.
    """
    from jaxtele.sim.sensor import kinect_observe, sensor_params

    from jaxtele.retarget import body_pose, pose_skeleton, retarget
    from jaxtele.retarget.skeleton import BodyDims

    sp = sensor_params() if sensor is None else sensor
    k_int, k_sen = jax.random.split(key)
    q, lean, yaw = user_intent(user, k_int, T, dt)

    def skel(qr, ql, le, ya):
        return pose_skeleton(qr, ql, BodyDims()._replace(lean_rad=le, yaw_rad=ya))

    sk = jax.vmap(skel)(q[:, 0], q[:, 1], lean, yaw)
    filt, conf = kinect_observe(k_sen, sp, sk, latency_frames)
    qm, valid = jax.vmap(retarget)(filt, conf)
    le_m, ya_m, _ = jax.vmap(body_pose)(filt, conf)
    return qm, valid, le_m, ya_m, q
