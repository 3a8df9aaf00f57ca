"""Shipped robot models (mesh-free MJCF + URDF for cross-checks).

``model_path("darwin")`` / ``model_path("lwr4")`` return the MJCF path. The generator
``_build_models.py`` documents every dimension and its source.
"""

from __future__ import annotations

from pathlib import Path

from jaxtele.errors import UnknownNameError

ROBOT_DIR = Path(__file__).resolve().parent

_MODELS = {"darwin": "darwin.xml", "lwr4": "lwr4.xml"}
_URDFS = {
    "lwr4": "lwr4.urdf",
    "darwin_right_arm": "darwin_right_arm.urdf",
    "darwin_left_arm": "darwin_left_arm.urdf",
}

# name -> (model, site, joints); load_chain(name) builds the chain from these.
CHAINS = {
    "lwr4": ("lwr4", "ee", tuple(f"lwr_joint_{i}" for i in range(1, 8))),
    "darwin_right_arm": ("darwin", "ee_r", ("j_shoulder_r", "j_high_arm_r", "j_low_arm_r")),
    "darwin_left_arm": ("darwin", "ee_l", ("j_shoulder_l", "j_high_arm_l", "j_low_arm_l")),
}


def model_path(name: str) -> Path:
    """Path of a shipped MJCF: ``"darwin"`` (upper body, both arms) or ``"lwr4"``."""
    if name not in _MODELS:
        raise UnknownNameError(f"unknown robot model {name!r}; known: {sorted(_MODELS)}")
    return ROBOT_DIR / _MODELS[name]


def urdf_path(name: str) -> Path:
    """Path of a shipped URDF arm chain (``"lwr4"``, ``"darwin_right_arm"``, ``"darwin_left_arm"``)."""
    if name not in _URDFS:
        raise UnknownNameError(f"unknown URDF {name!r}; known: {sorted(_URDFS)}")
    return ROBOT_DIR / _URDFS[name]
