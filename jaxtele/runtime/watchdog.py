"""Watchdog and statistics of the real-time loop.

* :class:`FrameGuard` decides, frame by frame, whether an input may reach the kernels: frames
  with NaN/inf, out-of-range values (beyond the workspace radius, confidences outside [0, 1]),
  stale timestamps (not newer than the last accepted frame) or a hand jump faster than
  ``max_hand_speed_m_s`` are *held*: the last safe command stays in force and the reason is
  counted. ``lost(now)`` is true once no frame was accepted for ``source_timeout_s``; the loop
  then moves the robot to its rest pose.
* :class:`TickStats` records every tick's latency (wake-up to sinks written) and deadline misses
  (a tick that ends after its next tick's scheduled start) and summarises them: ``ticks``,
  ``p50_ms``, ``p99_ms``, ``max_ms``, ``misses``, ``held`` plus a latency histogram.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

#: histogram bin edges (ms): 0.05 ms bins to 2 ms, then coarser to 50 ms, then overflow
HIST_EDGES_MS = tuple(np.round(np.concatenate([np.arange(0.0, 2.0, 0.05),
                                               np.arange(2.0, 10.0, 0.5),
                                               np.arange(10.0, 50.0 + 1e-9, 5.0)]), 3).tolist())


class FrameGuard:
    """Per-frame validity checks (see the module docstring)."""

    def __init__(self, kind: str, *, source_timeout_s: float, stale_s: float,
                 max_hand_speed_m_s: float, workspace_radius_m: float):
        self.kind = kind
        self.timeout = float(source_timeout_s)
        self.stale_s = float(stale_s)
        self.v_max = float(max_hand_speed_m_s)
        self.radius = float(workspace_radius_m)
        self.held = Counter()
        self.accepted = 0
        self.last_t: float | None = None  # source timestamp of the last accepted frame
        self.last_arrival: float | None = None  # loop time of the last accepted frame
        self.last_pos: np.ndarray | None = None

    def check(self, frame, now: float) -> str | None:
        """Return ``None`` to accept ``frame`` (a :class:`~jaxtele.runtime.sources.Frame`) or the
        reason it is held: ``"nan"``, ``"range"``, ``"stale"`` or ``"jump"``."""
        reason = self._reason(frame, now)
        if reason is None:
            self.accepted += 1
            self.last_t = frame.t
            self.last_arrival = now
            if self.kind == "hand":
                self.last_pos = np.asarray(frame.data["hand"], float)
        else:
            self.held[reason] += 1
        return reason

    def _reason(self, frame, now):
        d = frame.data
        arrays = [np.asarray(v, float) for v in d.values()]
        if not all(np.all(np.isfinite(a)) for a in arrays) or not math.isfinite(frame.t):
            return "nan"
        if self.last_t is not None and frame.t <= self.last_t:
            return "stale"
        if self.kind == "skeleton":
            if np.any(np.abs(d["skeleton"]) > self.radius * 1e3):
                return "range"
            c = np.asarray(d["confidence"])
            if np.any(c < 0) or np.any(c > 1):
                return "range"
        else:
            p = np.asarray(d["hand"], float)
            if np.linalg.norm(p) > self.radius:
                return "range"
            if self.last_pos is not None and self.last_t is not None:
                dt = max(frame.t - self.last_t, 1e-3)
                # a gap longer than stale_s restarts the jump check (the hand may have moved)
                if frame.t - self.last_t <= self.stale_s and \
                        np.linalg.norm(p - self.last_pos) / dt > self.v_max:
                    return "jump"
        return None

    def lost(self, now: float) -> bool:
        """No frame accepted for longer than the source timeout (or never, after the timeout)."""
        ref = self.last_arrival if self.last_arrival is not None else 0.0
        return now - ref > self.timeout


def cpu_times() -> tuple[float, float] | None:
    """``(total, steal)`` jiffies of all CPUs from ``/proc/stat`` (Linux), else None.

    The steal share of a run (time the hypervisor gave this VM's CPUs to someone else) explains
    latency that no scheduling policy inside the VM can remove.
    """
    try:
        with open("/proc/stat") as fh:
            parts = fh.readline().split()
        vals = [float(v) for v in parts[1:]]
        return sum(vals[:8]), (vals[7] if len(vals) > 7 else 0.0)
    except (OSError, ValueError, IndexError):
        return None


class TickStats:
    """Latency and deadline-miss bookkeeping of the loop."""

    def __init__(self, period_s: float):
        self.period = float(period_s)
        self.lat: list[float] = []
        self.misses = 0
        self.compiles = 0

    def record(self, latency_s: float, missed: bool):
        self.lat.append(latency_s)
        self.misses += int(missed)

    def summary(self, guard: FrameGuard | None = None, extra: dict | None = None) -> dict:
        a = np.asarray(self.lat, float) * 1e3
        if a.size == 0:
            a = np.zeros(1)
            n = 0
        else:
            n = int(a.size)
        counts, _ = np.histogram(np.clip(a, 0, HIST_EDGES_MS[-1] - 1e-9), bins=HIST_EDGES_MS)
        out = {
            "ticks": n,
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()),
            "mean_ms": float(a.mean()),
            "misses": int(self.misses),
            "held": int(sum(guard.held.values())) if guard else 0,
            "held_by_reason": dict(guard.held) if guard else {},
            "frames_accepted": int(guard.accepted) if guard else 0,
            "period_ms": self.period * 1e3,
            "histogram": {"edges_ms": list(HIST_EDGES_MS), "counts": counts.tolist(),
                          "over_ms": int(np.sum(a >= HIST_EDGES_MS[-1]))},
        }
        if extra:
            out.update(extra)
        return out
