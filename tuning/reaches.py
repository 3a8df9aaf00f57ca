"""Synthetic human reaches recorded against moving goals (the demonstrations of ``fit dmp|gate``).

No human reaching data set installs offline, so demonstrations are generated from the behaviour
seed 2 §II-B builds on: a reach starts *feedforward* towards where the partner's hand was when
the reach started, and switches to *feedback* on the hand's actual (moving) position around the
middle of the reach. With ``mj(u) = 10u³ - 15u⁴ + 6u⁵`` (minimum jerk, Flash & Hogan)::

    x(t) = x0 + mj(t/T) (g(0) - x0) + b(t) (g(t) - g(0))
    b(t) = mj((t - (t_c - w)) / (2w))   clipped to [0, 1]    (the feedback blend, centred at t_c)

``t_c = transition · T`` (default ½: mid-reach) and ``w = width · T``. At ``t >= T`` the reach
sits on the goal. The partner's hand ``g(t)`` moves by a min-jerk displacement ``Δg`` between
``t = g_start · T`` and ``g_end · T``. Everything is float32 NumPy (these are data, not kernels).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxtele.errors import RangeError


def min_jerk(u):
    """Minimum-jerk profile ``10u³ - 15u⁴ + 6u⁵`` on ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)


class Reaches(NamedTuple):
    """A batch of demonstrations sampled at ``dt``. Arrays float32."""

    x0: np.ndarray          # shape=(B, d), start of each reach
    goal: np.ndarray        # shape=(B, T, d), partner-hand (goal) trajectory
    demo: np.ndarray        # shape=(B, T, d), the human reach
    duration: np.ndarray    # shape=(B,), reach duration T_r (s)
    transition: np.ndarray  # shape=(B,), feedforward -> feedback time t_c (s)
    dt: float


def synthetic_reaches(n: int, *, seed: int = 0, dt: float = 0.01, horizon_s: float = 1.5,
                      duration_s: tuple = (0.9, 1.1), transition: float = 0.5,
                      width: float = 0.15, reach_m: tuple = (0.35, 0.6),
                      goal_shift_m: float = 0.12, g_start: float = 0.1, g_end: float = 0.7,
                      spread: float = 0.15, d: int = 3) -> Reaches:
    """``n`` synthetic reaches towards a moving goal (see the module docstring).

    Reach distances are uniform in ``reach_m`` along a direction scattered (``spread``, ≈ 9° at
    0.15) around the nominal forward-and-up direction (1, 0, 0.3) — the DMP's forcing term is an
    offset from the start, so one DMP models one family of reaches, as in seed 2 — the goal shift is uniform in a ball of radius ``goal_shift_m``; the transition time is
    ``transition · T`` with a ±5 % per-reach jitter.
    """
    if n < 1:
        raise RangeError(f"n: must be >= 1, got {n}")
    if not 0.05 <= transition <= 0.95:
        raise RangeError(f"transition: must be in [0.05, 0.95] of the reach, got {transition}")
    if dt <= 0 or horizon_s <= 0:
        raise RangeError("dt and horizon_s must be > 0")
    rng = np.random.default_rng(seed)
    T = int(round(horizon_s / dt)) + 1
    t = np.arange(T) * dt
    x0 = rng.normal(0.0, 0.02, size=(n, d))
    nominal = np.zeros(d)
    nominal[0] = 1.0
    if d >= 3:
        nominal[2] = 0.3
    dirs = nominal[None, :] + spread * rng.normal(size=(n, d))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = rng.uniform(*reach_m, size=(n, 1))
    g0 = x0 + dist * dirs
    shift = rng.normal(size=(n, d))
    shift *= (goal_shift_m * rng.uniform(0.3, 1.0, size=(n, 1))
              / np.linalg.norm(shift, axis=1, keepdims=True))
    Tr = rng.uniform(*duration_s, size=n)
    tc = transition * Tr * rng.uniform(0.95, 1.05, size=n)
    w = width * Tr
    ts, te = g_start * Tr, g_end * Tr
    ug = (t[None, :] - ts[:, None]) / (te - ts)[:, None]
    goal = g0[:, None, :] + min_jerk(ug)[..., None] * shift[:, None, :]
    m = min_jerk(t[None, :] / Tr[:, None])[..., None]
    b = min_jerk((t[None, :] - (tc - w)[:, None]) / (2.0 * w)[:, None])[..., None]
    demo = x0[:, None, :] + m * (g0 - x0)[:, None, :] + b * (goal - g0[:, None, :])
    f32 = lambda a: np.asarray(a, dtype=np.float32)
    return Reaches(f32(x0), f32(goal), f32(demo), f32(Tr), f32(tc), float(dt))


__all__ = ["Reaches", "min_jerk", "synthetic_reaches"]
