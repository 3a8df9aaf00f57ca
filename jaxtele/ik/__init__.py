"""Inverse kinematics (seed 1 §IV-A..D, seed 2 §III-D).

* :func:`dls_ik` / :func:`dls_solve`: damped least squares with error-based LM damping, per-step
  joint clamp, joint limits, position-only or full pose, ``free_mask`` for partial-DOF IK,
  random restarts; early-exit (``while_loop``) and fixed-iteration (``scan``, differentiable) forms.
* :func:`ccd_step`, :func:`ccd_solve`, :func:`ccd_step_in_plane`: closed-form cyclic coordinate
  descent (Wang & Chen 1991) and seed 1's plane-constrained 2-DOF step.
* :func:`darwin_partial_ik`, :func:`darwin_pitch_ik`: closed forms for the Darwin arm with θ3
  (1-DOF) or θ3, θ5 (2-DOF) held by the user, in the frame of seed 1 eq. (1).
* :func:`prioritized_ik`, :func:`drift_corrected_setpoints`, :func:`task_stack`: seed 2 eqs.
  (8)–(14) and a null-space task stack of any depth.
* :func:`damped_pinv`, :func:`adaptive_pinv`, :func:`spd_solve`: the linear algebra underneath.
"""

from jaxtele.ik.ccd import ccd_solve, ccd_step, ccd_step_in_plane
from jaxtele.ik.darwin import darwin_partial_ik, darwin_pitch_ik
from jaxtele.ik.dls import (
    IKResult,
    dls_ik,
    dls_solve,
    dls_solve_batch,
    dls_step,
    select_or_fallback,
)
from jaxtele.ik.linalg import adaptive_pinv, damped_pinv, sigma_damping, sigma_min, spd_solve
from jaxtele.ik.prioritized import (
    drift_corrected_setpoints,
    handover_joint_velocity,
    prioritized_ik,
    task_stack,
)

__all__ = [
    "IKResult", "adaptive_pinv", "ccd_solve", "ccd_step", "ccd_step_in_plane", "damped_pinv",
    "darwin_partial_ik", "darwin_pitch_ik", "dls_ik", "dls_solve", "dls_solve_batch", "dls_step",
    "drift_corrected_setpoints", "handover_joint_velocity", "prioritized_ik",
    "select_or_fallback", "sigma_damping", "sigma_min", "spd_solve", "task_stack",
]
