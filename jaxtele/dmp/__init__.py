"""Dynamic movement primitives for robot-human handover (seed 2, eqs. (1)-(7)).

* :mod:`~jaxtele.dmp.handover` — the erf-gated handover DMP of eq. (7): :class:`DMPParams`,
  :class:`DMPState`, :func:`handover_dmp`, :func:`gate` (eq. (6)), :func:`init_state`,
  :func:`step` (one real-time tick), :func:`rollout` / :func:`dmp_rollout` (moving goal, lax.scan,
  RK4), :func:`goal_velocity` (documented filters).
* :mod:`~jaxtele.dmp.classic` — the classic DMP of eqs. (1)-(3).
* :mod:`~jaxtele.dmp.fitting` — :func:`fit_weights_lstsq` (closed form) and :func:`fit_gradient`
  (optax through the rollout).
* :mod:`~jaxtele.dmp.orientation` — the seed's orientation strategy :func:`handover_orientation`.
* :mod:`~jaxtele.dmp.realtime` — :func:`step_packed`: the tick on flat arrays (cheaper dispatch).
* :mod:`~jaxtele.dmp.demos` — :func:`min_jerk` synthetic reaches.
* :mod:`~jaxtele.dmp.basis` — canonical system and Gaussian bases.

>>> import jax.numpy as jnp, jaxtele as jt
>>> p = jt.handover_dmp(3, 20)
>>> xs = jt.dmp_rollout(p, jnp.zeros(3), jnp.tile(jnp.array([0.5, 0.0, 0.2]), (201, 1)), 0.01)
>>> xs.shape
(201, 3)
"""

from jaxtele.dmp.basis import activations, basis_centers_widths, forcing, phase
from jaxtele.dmp.classic import ClassicDMPParams, classic_dmp, classic_rollout
from jaxtele.dmp.demos import min_jerk
from jaxtele.dmp.fitting import fit_gradient, fit_weights_lstsq
from jaxtele.dmp.handover import (
    DMPParams,
    DMPState,
    dmp_rollout,
    gate,
    goal_velocity,
    handover_dmp,
    init_state,
    rollout,
    step,
    validate_params,
    velocity,
)
from jaxtele.dmp.orientation import handover_orientation, orientation_blend
from jaxtele.dmp.realtime import pack_params, pack_state, step_packed, unpack_params, unpack_state

__all__ = [
    "ClassicDMPParams", "DMPParams", "DMPState", "activations", "basis_centers_widths",
    "classic_dmp", "classic_rollout", "dmp_rollout", "fit_gradient", "fit_weights_lstsq",
    "forcing", "gate", "goal_velocity", "handover_dmp", "handover_orientation", "init_state",
    "min_jerk", "orientation_blend", "pack_params", "pack_state", "phase", "rollout", "step",
    "step_packed", "unpack_params", "unpack_state", "validate_params", "velocity",
]
