"""Inverse kinematics: DLS (adaptive damping, limits, masks), CCD, partial-DOF closed forms,
prioritised task IK (seed 1 §IV-A..D, seed 2 §III-D)."""

from jaxtele.ik.dls import IKResult, dls_ik, dls_solve, dls_step, select_or_fallback
from jaxtele.ik.linalg import adaptive_pinv, damped_pinv, sigma_damping, sigma_min, spd_solve

__all__ = [
    "IKResult", "adaptive_pinv", "damped_pinv", "dls_ik", "dls_solve", "dls_step",
    "select_or_fallback", "sigma_damping", "sigma_min", "spd_solve",
]
