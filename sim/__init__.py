"""jaxtele.sim: MJX scenes and batched trials (plank task, handover task, synthetic users, sensors).

Importable as ``jaxtele.sim`` (pyproject maps the top-level ``sim/`` folder to that package).
"""

from jaxtele.sim.plank import (
    OUTCOMES,
    PlankOutcome,
    classify,
    plank_scene,
    rollout_commands,
    rollout_commands_c,
    scripted_commands,
)
from jaxtele.sim.scenes import (
    HANDOVER_LAYOUT,
    PLANK_LAYOUT,
    HandoverLayout,
    PlankLayout,
    handover_model,
    plank_model,
)

__all__ = [
    "HANDOVER_LAYOUT", "OUTCOMES", "PLANK_LAYOUT", "HandoverLayout", "PlankLayout", "PlankOutcome",
    "classify", "handover_model", "plank_model", "plank_scene", "rollout_commands",
    "rollout_commands_c", "scripted_commands",
]
