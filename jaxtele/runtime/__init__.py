"""Real-time loop over exported bundles: sources, watchdog, state machine, interpolation, sinks.

Importing this package does not import the kernel source (:mod:`jaxtele.runtime.kernels`): the
loop runs only the compiled artifacts of a bundle.
"""

from jaxtele.runtime.interp import JerkLimiter, ServoInterpolator
from jaxtele.runtime.loop import (
    STATES,
    TRANSITIONS,
    AvateeringController,
    HandoverController,
    replay_log,
    run,
)
from jaxtele.runtime.sources import EVENTS, Frame, parse_frame, pose_skeleton, read_replay
from jaxtele.runtime.watchdog import FrameGuard, TickStats

run_bundle = run  # the name re-exported at the top level (``jt.run_bundle``)

__all__ = ["EVENTS", "STATES", "TRANSITIONS", "AvateeringController", "Frame", "FrameGuard",
           "HandoverController", "JerkLimiter", "ServoInterpolator", "TickStats", "parse_frame",
           "pose_skeleton", "read_replay", "replay_log", "run", "run_bundle"]
