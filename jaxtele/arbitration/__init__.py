"""The assistive avateering agent of seed 1 (§III, §IV): acquisition, locality, JIT field, the five
techniques, grasp lock and release, in hard (run-time) and soft (fitting) forms."""

from jaxtele.arbitration.agent import (
    IK_ITERS,
    TECHNIQUES,
    AgentParams,
    AgentState,
    Obs,
    TechniqueFlags,
    agent_step,
    agent_step_traced,
    default_agent_params,
    init_agent_state,
    make_agent_step,
    make_obs,
    make_packed_step,
    rollout,
    scale_temperatures,
    technique_flags,
    technique_id,
)
from jaxtele.arbitration.geometry import (
    Faces,
    RayHit,
    jit_field,
    jit_gate,
    jit_terms,
    locality,
    locality_terms,
    plank_faces,
    ray_faces,
)

__all__ = [
    "IK_ITERS", "TECHNIQUES", "AgentParams", "AgentState", "Faces", "Obs", "RayHit", "TechniqueFlags", "agent_step",
    "agent_step_traced",
    "default_agent_params", "init_agent_state", "jit_field", "jit_gate", "jit_terms", "locality",
    "locality_terms", "make_agent_step", "make_obs", "make_packed_step", "plank_faces",
    "ray_faces", "rollout",
    "scale_temperatures", "technique_flags", "technique_id",
]
