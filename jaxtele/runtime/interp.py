"""Command interpolation between the kernels' rate and the robot's rate.

* :class:`JerkLimiter` — seed 2 §III-B: the FRI needs commands reachable within one 100 Hz cycle,
  so an on-line trajectory generator (Kröger's OTG; here ``ruckig``) turns each set-point into a
  motion that respects the joint velocity, acceleration and jerk limits and the position limits.
* :class:`ServoInterpolator` — seed 1: skeleton frames arrive at the sensor rate (30 Hz); the
  servos are commanded at the servo rate by linear interpolation over one sensor period, rate
  limited to the servo velocity limit and clamped to the joint limits.

Both are plain NumPy/C++ (no JAX) and deterministic, so a logged run replays exactly.
"""

from __future__ import annotations

import numpy as np


class JerkLimiter:
    """Jerk-limited joint motion with ruckig (per-DOF, ``Synchronization.No``).

    Args:
      q0: (n,) initial position (at rest).
      dt: control period (s).
      v_max, a_max, j_max: (n,) limits (rad/s, rad/s², rad/s³).
      lower, upper: (n,) position limits (rad).

    Two interfaces, as in seed 2's FRI interpolator:

    * ``step_velocity(v_target)`` — the IK's joint-velocity set-point (eq. (14)) is reached
      jerk-limited and integrated into the position (the drift correction of eqs. (8)-(9)
      closes the loop on the integrated position). Toward a position limit the set-point is
      capped by the braking envelope ``sqrt(2 a_max d)``.
    * ``step(q_target)`` — rest-to-rest joint-space motion (return to rest, storage poses).

    Each returns the next ``(q, qdot, qddot)``. If ruckig rejects an input, the step falls back
    to a velocity-limited move and ``errors`` is incremented.
    """

    def __init__(self, q0, dt, v_max, a_max, j_max, lower, upper):
        from ruckig import (
            ControlInterface,
            InputParameter,
            OutputParameter,
            Ruckig,
            Synchronization,
        )

        n = len(q0)
        self.n, self.dt = n, float(dt)
        self.v_max = np.asarray(v_max, float)
        self.a_max = np.asarray(a_max, float)
        self.j_max = np.asarray(j_max, float)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self._CI = ControlInterface
        self._otg = Ruckig(n, self.dt)
        self._inp = InputParameter(n)
        self._out = OutputParameter(n)
        self._inp.synchronization = Synchronization.No
        self._inp.max_velocity = self.v_max.tolist()
        self._inp.max_acceleration = self.a_max.tolist()
        self._inp.max_jerk = self.j_max.tolist()
        self.errors = 0
        self.reset(q0)

    def reset(self, q, qd=None, qdd=None):
        z = [0.0] * self.n
        self.q = np.asarray(q, float).copy()
        self.qd = np.zeros(self.n) if qd is None else np.asarray(qd, float).copy()
        self.qdd = np.zeros(self.n) if qdd is None else np.asarray(qdd, float).copy()
        self._inp.current_position = self.q.tolist()
        self._inp.current_velocity = self.qd.tolist()
        self._inp.current_acceleration = self.qdd.tolist()
        self._inp.target_position = self.q.tolist()
        self._inp.target_velocity = z
        self._inp.target_acceleration = z

    def _update(self, fallback_q):
        from ruckig import RuckigError

        inp = self._inp
        # ruckig 0.19 can fail on 1e-15 residues of a finished motion: snap them to zero
        cv, ca = np.asarray(inp.current_velocity), np.asarray(inp.current_acceleration)
        if np.any((cv != 0) & (np.abs(cv) < 1e-9)) or np.any((ca != 0) & (np.abs(ca) < 1e-9)):
            inp.current_velocity = np.where(np.abs(cv) < 1e-9, 0.0, cv).tolist()
            inp.current_acceleration = np.where(np.abs(ca) < 1e-9, 0.0, ca).tolist()
        try:
            self._otg.update(inp, self._out)
            q = np.asarray(self._out.new_position, float)
            qd = np.asarray(self._out.new_velocity, float)
            qdd = np.asarray(self._out.new_acceleration, float)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                raise RuckigError("non-finite output")
            self._out.pass_to_input(inp)
        except RuckigError:
            self.errors += 1
            # acceleration- and velocity-limited step toward the fallback position
            want = (fallback_q - self.q) / self.dt
            qd = np.clip(np.clip(want, self.qd - self.a_max * self.dt, self.qd + self.a_max * self.dt),
                         -self.v_max, self.v_max)
            q = self.q + qd * self.dt
            qdd = np.clip((qd - self.qd) / self.dt, -self.a_max, self.a_max)
            inp.current_position = q.tolist()
            inp.current_velocity = qd.tolist()
            inp.current_acceleration = qdd.tolist()
        clipped = np.clip(q, self.lower, self.upper)
        if np.any(clipped != q):  # hard stop at a limit (should not happen: braking envelope)
            hit = clipped != q
            qd = np.where(hit, 0.0, qd)
            qdd = np.where(hit, 0.0, qdd)
            inp.current_position = clipped.tolist()
            inp.current_velocity = qd.tolist()
            inp.current_acceleration = qdd.tolist()
        self.q, self.qd, self.qdd = clipped, qd, qdd
        return clipped, qd, qdd

    def step(self, q_target):
        """Advance one period of a rest-to-rest motion toward ``q_target`` (position interface)."""
        qt = np.clip(np.asarray(q_target, float), self.lower, self.upper)
        inp = self._inp
        inp.control_interface = self._CI.Position
        inp.target_position = qt.tolist()
        inp.target_velocity = [0.0] * self.n
        return self._update(qt)

    def step_velocity(self, v_target):
        """Advance one period toward the joint-velocity set-point ``v_target`` (velocity interface)."""
        vt = np.clip(np.asarray(v_target, float), -self.v_max, self.v_max)
        # braking envelope: never ask for more speed toward a limit than can be stopped in time
        # (half the acceleration limit, minus the distance covered while the jerk-limited
        # acceleration turns around: |v| 2 a / j, minus one step of margin)
        lag = np.abs(self.qd) * 2.0 * self.a_max / self.j_max + self.v_max * self.dt
        d_up = np.maximum(self.upper - self.q - lag, 0.0)
        d_lo = np.maximum(self.q - self.lower - lag, 0.0)
        vt = np.minimum(vt, np.sqrt(self.a_max * d_up))
        vt = np.maximum(vt, -np.sqrt(self.a_max * d_lo))
        inp = self._inp
        inp.control_interface = self._CI.Velocity
        inp.target_velocity = vt.tolist()
        return self._update(self.q + vt * self.dt)


class ServoInterpolator:
    """Sensor-rate targets -> servo-rate commands (linear over one sensor period, rate-limited).

    Args:
      q0: initial command (any shape, e.g. (2,3)).
      sensor_period: expected time between targets (s).
      v_max: velocity limit per joint (same shape as q0, rad/s).
      lower, upper: joint limits.
    """

    def __init__(self, q0, sensor_period, v_max, lower, upper):
        self.q = np.asarray(q0, float).copy()
        self.T = float(sensor_period)
        self.v_max = np.asarray(v_max, float)
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self._from = self.q.copy()
        self._to = self.q.copy()
        self._t0 = 0.0

    def set_target(self, t, q_target):
        """A new target at time ``t``: interpolate from the current command over one period."""
        self._from = self.q.copy()
        self._to = np.clip(np.asarray(q_target, float), self.lower, self.upper)
        self._t0 = float(t)

    def sample(self, t, dt, v_scale=1.0):
        """Command at servo time ``t`` (servo period ``dt``): returns ``(q, qdot)``."""
        u = min(max((t - self._t0) / self.T, 0.0), 1.0)
        want = self._from + u * (self._to - self._from)
        lim = v_scale * self.v_max * dt
        q = np.clip(self.q + np.clip(want - self.q, -lim, lim), self.lower, self.upper)
        qd = (q - self.q) / dt
        self.q = q
        return q, qd
