"""jaxtele.sim: scenes and batched trials in MJX or C MuJoCo (plank, handover, synthetic users, sensors).

Importable as ``jaxtele.sim`` (pyproject maps the top-level ``sim/`` folder to that package).

* :mod:`~jaxtele.sim.scenes` — MjSpec compositions of the shipped robot models.
* :mod:`~jaxtele.sim.plank` — plank physics (MJX and C), outcome codes :data:`OUTCOMES`.
* :mod:`~jaxtele.sim.handover` — LWR4 handover controller, safety stop, :data:`HANDOVER_OUTCOMES`.
* :mod:`~jaxtele.sim.users`, :mod:`~jaxtele.sim.sensor` — synthetic avateering users, Kinect model.
* :mod:`~jaxtele.sim.partners` — synthetic handover partners (postures, speeds, triggers).
* :mod:`~jaxtele.sim.trials` — :func:`run_plank_trials`, :func:`run_handover_trials`
  (``backend="auto" | "mjx" | "c"``).
* :mod:`~jaxtele.sim.plank_c`, :mod:`~jaxtele.sim.handover_c` — the C-MuJoCo lockstep backends
  (float64 physics, one batched JAX controller call per tick).
* :mod:`~jaxtele.sim.render` — single C-MuJoCo trials rendered to GIF.
"""

from jaxtele.sim.handover import (
    HANDOVER_OUTCOMES,
    HandoverResult,
    HandoverTrial,
    default_handover_dmp,
    handover_measures,
    rollout_handover,
    scripted_trial,
)
from jaxtele.sim.partners import (
    POSTURES,
    SPEED_FACTORS,
    PartnerParams,
    partner_trial,
    sample_partners,
)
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
from jaxtele.sim.sensor import SensorParams, holt_step, kinect_observe, sensor_params
from jaxtele.sim.trials import (
    HandoverTrials,
    PlankTrials,
    handover_rates,
    plank_rates,
    run_handover_trials,
    run_plank_trials,
)
from jaxtele.sim.users import (
    POPULATIONS,
    UserParams,
    observe_user,
    sample_users,
    user_intent,
    validate_users,
)

__all__ = [
    "HANDOVER_LAYOUT", "HANDOVER_OUTCOMES", "HandoverLayout", "HandoverResult", "HandoverTrial",
    "HandoverTrials", "OUTCOMES", "PLANK_LAYOUT", "POPULATIONS", "POSTURES", "PartnerParams",
    "PlankLayout", "PlankOutcome", "PlankTrials", "SPEED_FACTORS", "SensorParams", "UserParams",
    "classify", "default_handover_dmp", "handover_measures", "handover_model", "handover_rates",
    "holt_step", "kinect_observe", "observe_user", "partner_trial", "plank_model", "plank_rates",
    "plank_scene", "rollout_commands", "rollout_commands_c", "rollout_handover",
    "run_handover_trials", "run_plank_trials", "sample_partners", "sample_users",
    "scripted_commands", "scripted_trial", "sensor_params", "user_intent", "validate_users",
]
