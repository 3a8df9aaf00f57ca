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
    """Jerk-limited tracking of joint set-points with ruckig (position interface, per-DOF).

    Args:
      q0: (n,) initial position (at rest).
      dt: control period (s).
      v_max, a_max, j_max: (n,) limits (rad/s, rad/s², rad/s³).
      lower, upper: (n,) position limits (rad).

    ``step(q_target, v_target)`` returns the next ``(q, qdot, qddot)``. Each DOF is planned
    independently (``Synchronization.No``: robust and ~10 µs for 7 DOF). If ruckig rejects an
    input, the step falls back to a velocity-limited move and ``errors`` is incremented.
    """

    def __init__(self, q0, dt, v_max, a_max, j_max, lower, upper):
        from ruckig import InputParameter, OutputParameter, Ruckig, Synchronization

        n = len(q0)
        self.n, self.dt = n, float(dt)
        self.v_max = np.asarray(v_max, float)
        self.a_max = np.asarray(a_max, float)
        self.j_max = np.asarray(j_max, float)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self._otg = Ruckig(n, self.dt)
        self._inp = InputParameter(n)
        self._out = OutputParameter(n)
        self._inp.synchronization = Synchronization.No
        self._inp.max_velocity = self.v_max.tolist()
        self._inp.max_acceleration = self.a_max.tolist()
        self._inp.max_jerk = self.j_max.tolist()
        self._inp.min_position = self.lower.tolist()
        self._inp.max_position = self.upper.tolist()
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
        self._inp.target_velocity = z
        self._inp.target_acceleration = z

    def step(self, q_target, v_target=None):
        """Advance one period toward ``q_target`` (arriving with velocity ``v_target``)."""
        from ruckig import RuckigError

        qt = np.clip(np.asarray(q_target, float), self.lower, self.upper)
        vt = np.zeros(self.n) if v_target is None else \
            np.clip(np.asarray(v_target, float), -0.95 * self.v_max, 0.95 * self.v_max)
        # no arrival velocity pointing out of the limits close to them
        near = ((qt - self.lower) < 0.05) & (vt < 0) | ((self.upper - qt) < 0.05) & (vt > 0)
        vt = np.where(near, 0.0, vt)
        inp = self._inp
        inp.target_position = qt.tolist()
        inp.target_velocity = vt.tolist()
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
            # fallback: decelerate-free velocity-limited step (keeps limits, not jerk)
            step = np.clip(qt - self.q, -self.v_max * self.dt, self.v_max * self.dt)
            q = self.q + step
            qd = step / self.dt
            qdd = (qd - self.qd) / self.dt
            inp.current_position = q.tolist()
            inp.current_velocity = qd.tolist()
            inp.current_acceleration = np.clip(qdd, -self.a_max, self.a_max).tolist()
        q = np.clip(q, self.lower, self.upper)
        self.q, self.qd, self.qdd = q, qd, qdd
        return q, qd, qdd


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
