"""The NiTE 2 joint set (15 joints), shared by the kernels and the sources without importing JAX."""

from __future__ import annotations

try:  # pragma: no cover - depends on whether jaxtele.retarget has landed
    from jaxtele.retarget import NITE_JOINTS as _RT_JOINTS
except ImportError:
    _RT_JOINTS = None

#: joint order of a skeleton frame: jaxtele.retarget's when built, else ``nite::JointType`` 0..14
NITE_JOINTS: tuple[str, ...] = tuple(_RT_JOINTS) if _RT_JOINTS is not None else (
    "head", "neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_hand", "right_hand", "torso", "left_hip", "right_hip", "left_knee", "right_knee",
    "left_foot", "right_foot")
