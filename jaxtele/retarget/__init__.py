"""Kinect/NiTE skeleton -> DARWIN-OP arm angles (both arms, calibrated, clamped), One-Euro
filtering, and the release / walking / turning gestures (seed 1 §IV)."""

from jaxtele.retarget.filters import (
    OneEuroParams,
    OneEuroState,
    one_euro_init,
    one_euro_params,
    one_euro_step,
)
from jaxtele.retarget.gestures import base_command, gestures, release_pose
from jaxtele.retarget.skeleton import (
    NITE_JOINTS,
    REQUIRED_JOINTS,
    BodyDims,
    Calibration,
    arm_directions,
    body_pose,
    calibrate,
    default_calibration,
    mirror_right_to_left,
    pose_skeleton,
    retarget,
)

__all__ = [
    "NITE_JOINTS", "REQUIRED_JOINTS", "BodyDims", "Calibration", "OneEuroParams", "OneEuroState",
    "arm_directions", "base_command", "body_pose", "calibrate", "default_calibration", "gestures",
    "mirror_right_to_left", "one_euro_init", "one_euro_params", "one_euro_step", "pose_skeleton",
    "release_pose", "retarget",
]
