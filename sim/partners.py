"""Synthetic handover partners (seed 2 §IV-A): three postures, five robot speeds, two triggers.

A partner reaches with a minimum-jerk hand trajectory (Flash & Hogan 1985) from a rest point
outside the robot's operating space to a handover site inside it. Per posture (seed 2 §IV-A and
Fig. 3; positions in the robot base frame, the partner 1.0–1.25 m in front of the robot along +x,
robot base at table height — our assumption):

=================  =========================  =====================  =========  ==========
posture            rest point (m)             site mean (m), sd      reach (s)  visibility
=================  =========================  =====================  =========  ==========
ENGINE_BAY         (1.05, 0.15, 0.05)         (0.62, -0.10, 0.25), 5 cm  0.9      good
HYDRAULIC_LIFT     (1.00, 0.10, 0.85)         (0.58, -0.10, 0.70), 5 cm  1.0      good
LYING_UNDER_CAR    (1.10, 0.20, -0.25)        (0.65, -0.05, 0.02), 6 cm  1.3      poor
=================  =========================  =====================  =========  ==========

Engine bay: bent forward, reaching to the side; hydraulic lift: reaching above the head; lying
under the car: restricted range, slower reaches and reduced visibility (larger tracking noise and
a later visual trigger). The reach durations are assumptions around the ~1 s of a human reach.

Robot speeds (the seed's Sp. 1–5, "between approximately 1 and 1/4 times as fast as an average
human reaching movement"; the base case ≈ 1/2): speed factors ``2^(-k/2)``, k = 0..4 =
1, 0.71, 0.5, 0.35, 0.25; the robot DMP's ``tau`` = partner reach time / factor.

Triggers: ``visual`` — the robot starts a reaction time after the partner starts moving
(0.2–0.4 s, +0.15 s in the poor-visibility posture); ``verbal`` — the partner says "GO" at a
time relative to the start of their reach; with probability ``p_early`` (default 0.1) they say it
0.4–1.2 s *before* moving the hand into the robot's operating space (the seed's verbal failure mode),
otherwise 0–0.3 s after starting.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele.errors import RangeError, UnknownNameError

POSTURES = ("ENGINE_BAY", "HYDRAULIC_LIFT", "LYING_UNDER_CAR")
SPEED_FACTORS = tuple(float(2.0 ** (-k / 2)) for k in range(5))   # Sp. 1..5
TRIGGERS = ("visual", "verbal")
DIRECTIONS = ("R2H", "H2R")

_POSTURE = {
    #                 rest                  site mean             site sd  reach  vis_delay  noise
    "ENGINE_BAY": ((1.05, 0.15, 0.05), (0.62, -0.10, 0.25), 0.05, 0.9, 0.0, 0.008),
    "HYDRAULIC_LIFT": ((1.00, 0.10, 0.85), (0.58, -0.10, 0.70), 0.05, 1.0, 0.0, 0.008),
    "LYING_UNDER_CAR": ((1.10, 0.20, -0.25), (0.65, -0.05, 0.02), 0.06, 1.3, 0.15, 0.015),
}


class PartnerParams(NamedTuple):
    """One partner (batch with a leading axis)."""

    posture: jax.Array        # shape=() int32 index into POSTURES
    rest: jax.Array           # shape=(3,) hand rest point, m
    site: jax.Array           # shape=(3,) preferred handover site, m
    site_sd: jax.Array        # shape=() trial-to-trial site scatter, m
    reach_s: jax.Array        # shape=() reach duration, s
    reaction_s: jax.Array     # shape=() visual-trigger delay, s
    track_noise: jax.Array    # shape=() hand tracking noise sd, m
    p_early: jax.Array        # shape=() probability of an early verbal GO


def sample_partners(key, n: int, postures=POSTURES, p_early: float = 0.1) -> PartnerParams:
    """``n`` partners per posture (postures: names from :data:`POSTURES`); leading axis n*len(postures)."""
    for p in postures:
        if p not in _POSTURE:
            raise UnknownNameError(f"unknown posture {p!r}; known: {', '.join(POSTURES)}")
    n = int(n)
    if n < 1:
        raise RangeError(f"n must be >= 1, got {n}")
    if not 0.0 <= float(p_early) <= 1.0:
        raise RangeError(f"p_early must be in [0, 1], got {p_early}")
    out = []
    for i, name in enumerate(postures):
        rest, site, sd, reach, vis, noise = _POSTURE[name]
        k = jax.random.fold_in(key, i)
        k1, k2, k3 = jax.random.split(k, 3)
        out.append(PartnerParams(
            posture=jnp.full((n,), POSTURES.index(name), jnp.int32),
            rest=jnp.broadcast_to(jnp.asarray(rest, jnp.float32), (n, 3)),
            site=jnp.asarray(site, jnp.float32)[None] + 0.03 * jax.random.normal(k1, (n, 3)),
            site_sd=jnp.full((n,), sd, jnp.float32),
            reach_s=reach * jnp.exp(0.12 * jax.random.normal(k2, (n,))),
            reaction_s=0.2 + vis + 0.2 * jax.random.uniform(k3, (n,)),
            track_noise=jnp.full((n,), noise, jnp.float32),
            p_early=jnp.full((n,), p_early, jnp.float32)))
    return jax.tree.map(lambda *x: jnp.concatenate(x, axis=0), *out)


def validate_partners(p: PartnerParams) -> int:
    if not isinstance(p, PartnerParams):
        raise RangeError(f"partners must be PartnerParams, got {type(p).__name__}")
    n = np.shape(p.reach_s)[0]
    checks = {"reach_s": (0.2, 5.0), "reaction_s": (0.0, 2.0), "site_sd": (0.0, 0.3),
              "track_noise": (0.0, 0.1), "p_early": (0.0, 1.0)}
    for f, (lo, hi) in checks.items():
        v = np.asarray(getattr(p, f))
        if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < lo) or np.any(v > hi):
            raise RangeError(f"partners.{f} must be ({n},) finite in [{lo}, {hi}]")
    for f in ("rest", "site"):
        v = np.asarray(getattr(p, f))
        if v.shape != (n, 3) or not np.all(np.isfinite(v)) or np.any(np.abs(v) > 3.0):
            raise RangeError(f"partners.{f} must be ({n}, 3) finite within 3 m")
    return int(n)


def partner_trial(partner: PartnerParams, key, speed_factor, direction, verbal, T: int, dt: float):
    """One trial's inputs (:class:`jaxtele.sim.handover.HandoverTrial`) for a partner (traced args)."""
    from jaxtele.sim.handover import HandoverTrial

    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    t0 = 0.5 + 0.3 * jax.random.uniform(k1, ())
    site = partner.site + partner.site_sd * jax.random.normal(k2, (3,))
    Th = partner.reach_s
    t = jnp.arange(T, dtype=jnp.float32) * dt
    u = jnp.clip((t - t0) / Th, 0.0, 1.0)
    b = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
    hand = partner.rest[None, :] + (site - partner.rest)[None, :] * b[:, None]
    noise = partner.track_noise * jax.random.normal(k3, (T, 3))
    early = jax.random.bernoulli(k4, partner.p_early)
    u5 = jax.random.uniform(k5, ())
    go = jnp.where(early, t0 - (0.4 + 0.8 * u5), t0 + 0.3 * u5)
    t_trig = jnp.where(verbal, go, t0 + partner.reaction_s)
    t_trig = jnp.maximum(t_trig, 0.0)
    return HandoverTrial(hand=hand.astype(jnp.float32), goal_noise=noise.astype(jnp.float32),
                         t_trigger=t_trig.astype(jnp.float32),
                         tau=(Th / speed_factor).astype(jnp.float32),
                         direction=jnp.asarray(direction, jnp.int32),
                         t_human_end=(t0 + Th).astype(jnp.float32))
