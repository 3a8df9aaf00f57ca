"""jaxtele: differentiable, batched JAX kernels for two teleoperation / HRI systems.

1. An assistive agent for avateering a DARWIN-OP humanoid from a Kinect skeleton (seed 1).
2. A DMP controller for robot-human object handover on a KUKA LWR4+ (seed 2).

Public names are re-exported here; see README.md for a tour.
"""

from jaxtele.errors import (
    BundleError,
    ConfigError,
    JaxteleError,
    ModelError,
    NonFiniteError,
    RangeError,
    ShapeError,
    SourceError,
    UnknownNameError,
)
from jaxtele.kinematics import (
    Chain,
    clamp_to_limits,
    darwin_arm_fk,
    ee_velocity,
    fk,
    fk_jacobian,
    jacobian,
    link_frames,
    load_chain,
    random_configurations,
    so3,
)
from jaxtele.robots import model_path, urdf_path

__version__ = "0.1.0"

__all__ = [
    "BundleError", "Chain", "ConfigError", "JaxteleError", "ModelError", "NonFiniteError",
    "RangeError", "ShapeError", "SourceError", "UnknownNameError", "__version__",
    "clamp_to_limits", "darwin_arm_fk", "ee_velocity", "fk", "fk_jacobian", "jacobian",
    "link_frames", "load_chain", "model_path", "random_configurations", "so3", "urdf_path",
]

# --- re-exports added by later modules (keep one block per subpackage) ---

from jaxtele.dmp import dmp_rollout, handover_dmp, min_jerk  # noqa: E402

__all__ += ["dmp_rollout", "handover_dmp", "min_jerk"]

from jaxtele.ik import IKResult, dls_ik, prioritized_ik  # noqa: E402

__all__ += ["IKResult", "dls_ik", "prioritized_ik"]

from jaxtele.arbitration import (  # noqa: E402
    TECHNIQUES,
    AgentParams,
    AgentState,
    Faces,
    Obs,
    agent_step,
    default_agent_params,
    init_agent_state,
    make_agent_step,
    plank_faces,
    technique_id,
)
from jaxtele.retarget import (  # noqa: E402  (the function retarget stays in jaxtele.retarget:
    NITE_JOINTS,  # a top-level name would shadow the subpackage)
    mirror_right_to_left,
    pose_skeleton,
)

__all__ += ["TECHNIQUES", "AgentParams", "AgentState", "Faces", "Obs", "agent_step",
            "default_agent_params", "init_agent_state", "make_agent_step", "plank_faces",
            "technique_id", "NITE_JOINTS", "mirror_right_to_left", "pose_skeleton"]

from jaxtele.export import (  # noqa: E402
    Bundle,
    default_config,
    export_bundle,
    load_bundle,
    load_config,
    validate_config,
)
from jaxtele.runtime import replay_log, run_bundle  # noqa: E402

__all__ += ["Bundle", "default_config", "export_bundle", "load_bundle", "load_config",
            "validate_config", "replay_log", "run_bundle"]

from jaxtele.tuning import (  # noqa: E402
    avateering_study,
    fit_dmp,
    fit_gate,
    handover_study,
)

__all__ += ["avateering_study", "fit_dmp", "fit_gate", "handover_study"]
