"""Whole-body gestures of the avateering user (seed 1 §IV, Fig. 4): release, walk, turn.

**Release gesture (both arms).** After the grasp lock the user releases by flinging *both* arms
out sideways: both retargeted shoulder rolls θ3 (abduction) at or above ``release_roll_rad``
(default 0.9 rad ≈ 52°). A grasp or a transport keeps θ3 near the plank's half width (|θ3| ≲ 0.3 rad
with drift), and one arm alone never releases, so ordinary transport motion does not trigger it.
The agent additionally requires the pose to be held for ``release_hold_s`` (default 0.3 s; the
timer lives in the agent state).

**Walking and turning.** Leaning the torso forward (backward) beyond ``walk_lean_rad`` walks
forward (backward) at ``walk_gain_m_s_rad`` per radian beyond the dead zone, limited to
``walk_max_m_s``; turning the torso (yaw about the vertical, positive = to the user's left) beyond
``turn_yaw_rad`` turns the robot the same way at ``turn_gain_1_s`` per radian, limited to
``turn_max_rad_s``. Soft form: the dead zone ``max(|x| - θ, 0)`` becomes ``T softplus((|x| - θ)/T)``
applied to each side.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxtele.arbitration._gates import gate, relu_soft


def release_pose(q_user, params, soft: bool = False):
    """() both arms' roll θ3 >= ``release_roll_rad`` (AND of two gates, temperature ``temp_angle_rad``)."""
    g = gate(q_user[:, 1] - params.release_roll_rad, params.temp_angle_rad, soft)
    return g[0] * g[1]


def base_command(lean_rad, yaw_rad, params, soft: bool = False):
    """(2,) = (forward speed m/s, yaw rate rad/s) from torso lean and yaw (dead zone, gain, limit)."""
    T = params.temp_angle_rad
    dz = lambda x, th: relu_soft(x - th, T, soft) - relu_soft(-x - th, T, soft)
    fwd = jnp.clip(params.walk_gain_m_s_rad * dz(lean_rad, params.walk_lean_rad),
                   -params.walk_max_m_s, params.walk_max_m_s)
    yaw = jnp.clip(params.turn_gain_1_s * dz(yaw_rad, params.turn_yaw_rad),
                   -params.turn_max_rad_s, params.turn_max_rad_s)
    return jnp.stack([fwd, yaw])


def gestures(q_user, lean_rad, yaw_rad, params, soft: bool = False):
    """Release pose and base command of one frame.

    Args:
      q_user: (2, 3) retargeted user arm angles (both real arms, not mirrored), rad.
      lean_rad, yaw_rad: () from :func:`jaxtele.retarget.body_pose` (calibrated), rad.
      params: any object with the gesture fields of ``jaxtele.arbitration.AgentParams``
        (``release_roll_rad``, ``walk_*``, ``turn_*``, ``temp_angle_rad``).
      soft: static; sigmoid / softplus forms.

    Returns:
      ``(release (), base_cmd (2,))``.
    """
    q_user = jnp.asarray(q_user)
    return release_pose(q_user, params, soft), base_command(jnp.asarray(lean_rad),
                                                             jnp.asarray(yaw_rad), params, soft)
