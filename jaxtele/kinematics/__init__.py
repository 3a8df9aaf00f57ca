"""Kinematic chains from MJCF, hand-written JAX FK/Jacobians, SO(3) helpers, Darwin eq. (1)."""

from jaxtele.kinematics import so3
from jaxtele.kinematics.chain import (
    Chain,
    chain_from_mjmodel,
    clamp_to_limits,
    ee_velocity,
    fk,
    fk_jacobian,
    jacobian,
    link_frames,
    load_chain,
    random_configurations,
)
from jaxtele.kinematics.darwin import darwin_arm_fk, darwin_lengths, seed_to_world, world_to_seed

__all__ = [
    "Chain", "chain_from_mjmodel", "clamp_to_limits", "darwin_arm_fk", "darwin_lengths",
    "ee_velocity", "fk", "fk_jacobian", "jacobian", "link_frames", "load_chain",
    "random_configurations", "seed_to_world", "so3", "world_to_seed",
]
