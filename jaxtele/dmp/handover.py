r"""Handover DMP of seed 2, eqs. (4)-(7): erf-gated shape/goal attractors with a moving goal.

Transformation system, implemented literally (seed 2, eq. (7)), one copy per dimension::

    tau dv/dt = (1 - w_g) * k_s * (f_w(s) + x0 - x) + w_g * [K (g - x) + K_v dg/dt] - D v   (7)
    tau dx/dt = v                                                                            (4b)
    tau ds/dt = -alpha s                                                                     (4c)
    f_w(s)    = sum_i psi_i(s) w_i / sum_i psi_i(s)          (no s factor)                   (5)
    w_g(t)    = 1/2 [1 + erf((t/tau - mu) / (sigma sqrt 2))]                                 (6)

* ``k_s`` is ``shape_gain``. The paper's eq. (7) has **no gain on the shape attractor** (unlike the
  ``K`` of the classic eq. (1a)); the default ``shape_gain = 1.0`` is that literal reading. Pass
  ``shape_gain = K`` to get the classic structure ``K (f_w + x0 - x)``.
* ``D`` defaults to ``2 sqrt(K)`` (critical damping of the goal attractor).
* **How tau enters the gate (documented decision).** The gate is evaluated at the *nominal* time
  ``t / tau``, and ``mu``, ``sigma`` are in seconds of the nominal ``tau = 1`` motion. Together with
  eq. (4b)/(4c) this makes tau scale the whole motion exactly for a static goal:
  ``x_tau(t) = x_1(t / tau)``. The feedback term ``K_v dg/dt`` uses the goal velocity in real
  seconds, exactly as written in (7); for a goal moving as ``g(t / tau)`` the scaling is exact only
  for ``K_v = 0`` (the literal term is ``tau`` times smaller than a scaled one would be).
  Zero steady-state lag behind a goal moving at constant velocity needs ``K_v = D tau``
  (steady state of (7): ``K (g - x) = (D tau - K_v) dg/dt``).
* ``v`` in the state is the *scaled* velocity ``tau dx/dt`` of (4b); :func:`velocity` returns
  ``dx/dt`` in m/s.

Integration: classic RK4 on (x, v) over each tick; the canonical system is integrated exactly.
Inside a tick the goal is a cubic Hermite curve through (g_k, dg_k) and (g_{k+1}, dg_{k+1})
(:func:`rollout` with a known goal trajectory: 4th-order accurate in dt), or the first-order hold
``g + dg * theta`` (:func:`step`, the real-time tick, which only knows the current goal; first
order in dt because dg is held over the tick). Measured against SciPy ``solve_ivp`` (DOP853,
rtol 1e-12) on a moving goal with non-zero weights (tests/test_dmp.py): Hermite rollout
2.0e-7 m at 100 Hz, 3.6e-6 m at 50 Hz (order 4.2); first-order hold 4.1e-4 m at 100 Hz (order 1.1).
In :func:`rollout` phase, forcing term and gate do not depend on the state, so they are evaluated
for all half-step times in one vectorised pass before the ``lax.scan``.

Goal jumps (documented bound). With the gate closed and the DMP at rest, a goal jump ``delta``
gives the closed-form response ``x/delta = 1 + exp(-z) ((kappa - 1) z - 1)``, ``z = sqrt(K) t/tau``,
``kappa = K_v / (tau sqrt K)`` (the jump's goal-velocity impulse integrates to ``delta`` whatever
the velocity filter, because the Hermite goal is consistent with its samples). Hence **no
overshoot for K_v <= tau sqrt(K)** -- the default ``K_v = tau sqrt(K)`` is the largest such gain --
and an overshoot of ``(kappa - 1) exp(-kappa / (kappa - 1)) delta`` above it (13.5 % at the
zero-lag gain ``K_v = D tau``). Jumps mid-motion with the defaults stay below 1 % of the jump in
the tests.

Defaults: ``K = 100`` (``D = 20``), ``alpha = 4``, ``tau = 1``, ``mu = 0.5``, ``sigma = 0.1``,
``K_v = tau sqrt(K) = 10``. Fitted to a minimum-jerk demonstration (0.5 m in 1 s, 20 bases) they
reproduce it to 0.6 mm RMS with the transition at mid-reach (see
:func:`jaxtele.dmp.fit_weights_lstsq` and :mod:`jaxtele.dmp.demos`). Because the shape attractor
of (7) has unit gain against ``D = 20``, the weights are large (hundreds of metres: ``f_w`` must
supply ``D tau dx/dt``); ``shape_gain = K`` gives far smaller ones (max 8 vs 550 for that reach).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.special import erf

from jaxtele._validate import check_finite, check_positive, check_shape, is_tracer
from jaxtele.dmp.basis import basis_centers_widths, normalized_activations
from jaxtele.errors import RangeError, ShapeError

TRACE_COUNTS = {"step": 0, "rollout": 0}  # incremented at trace time only (no-retrace tests)

SIGMA_MIN = 1e-6  # floor on sigma inside the kernels (sigma -> 0 gives a step gate, no NaN)

# Defaults (see module docstring): nominal 1 s motion, transition at mid-reach.
DEFAULT_K = 100.0
DEFAULT_ALPHA = 4.0
DEFAULT_TAU = 1.0
DEFAULT_MU = 0.5
DEFAULT_SIGMA = 0.1
DEFAULT_KV = None  # -> tau * sqrt(K): the largest K_v with no overshoot on goal jumps


class DMPParams(NamedTuple):
    """Parameters of the handover DMP (eq. (7)). All leaves are traced arrays.

    The number of dimensions ``d`` and of bases ``N`` are static through the shapes.
    """

    weights: jax.Array     # shape=(d, N), forcing weights w_i (m: f_w is a position offset)
    centers: jax.Array     # shape=(N,), basis centres c_i in phase units (1 at t = 0)
    widths: jax.Array      # shape=(N,), basis widths h_i (1 / phase^2)
    K: jax.Array           # shape=(), goal-attractor stiffness
    D: jax.Array           # shape=(), damping
    alpha: jax.Array       # shape=(), canonical-system decay
    tau: jax.Array         # shape=(), time constant (s); tau = motion duration of the nominal 1 s motion
    mu: jax.Array          # shape=(), gate centre, nominal seconds (eq. (6))
    sigma: jax.Array       # shape=(), gate width, nominal seconds (eq. (6))
    Kv: jax.Array          # shape=(), goal-velocity feedback gain (K_v dg/dt is added to K (g - x))
    shape_gain: jax.Array  # shape=(), gain on the shape attractor (1.0 = eq. (7) literally)

    @property
    def n_dims(self) -> int:
        return self.weights.shape[-2]

    @property
    def n_bases(self) -> int:
        return self.weights.shape[-1]


class DMPState(NamedTuple):
    """State of one DMP (per example; batch with vmap)."""

    x: jax.Array   # shape=(d,), position (m)
    v: jax.Array   # shape=(d,), scaled velocity tau * dx/dt of eq. (4b) (m per nominal s)
    s: jax.Array   # shape=(), canonical phase s (1 at the start)
    t: jax.Array   # shape=(), time since the start of the motion (s)
    x0: jax.Array  # shape=(d,), start position: anchor of the shape attractor


def handover_dmp(n_dims: int, n_bases: int, K: float = DEFAULT_K, D: float | None = None,
                 alpha: float = DEFAULT_ALPHA, tau: float = DEFAULT_TAU, mu: float = DEFAULT_MU,
                 sigma: float = DEFAULT_SIGMA, Kv: float | None = DEFAULT_KV, shape_gain: float = 1.0,
                 weights=None, *, overlap: float = 0.5, duration: float = 1.0,
                 dtype=None) -> DMPParams:
    """Build handover-DMP parameters (seed 2, eq. (7)); ``D=None`` -> ``2 sqrt(K)``; weights 0.

    Bases: ``n_bases`` Gaussians evenly spaced over ``duration`` nominal seconds, widths from the
    overlap rule (:mod:`jaxtele.dmp.basis`).

    Raises :class:`RangeError` for K <= 0, D < 0, alpha <= 0, tau <= 0, sigma <= 0, Kv < 0,
    shape_gain < 0; :class:`ShapeError` when ``weights`` is not (n_dims, n_bases).

    >>> p = handover_dmp(3, 20)
    >>> p.weights.shape, float(p.D)
    ((3, 20), 20.0)
    """
    n_dims, n_bases = int(n_dims), int(n_bases)
    if n_dims < 1 or n_bases < 1:
        raise RangeError(f"n_dims and n_bases must be >= 1, got {n_dims}, {n_bases}")
    for name, val in (("K", K), ("alpha", alpha), ("tau", tau), ("sigma", sigma)):
        check_positive(name, val)
    check_finite("mu", mu)
    if D is None:
        D = 2.0 * np.sqrt(K)
    if Kv is None:
        Kv = float(tau) * np.sqrt(K)
    for name, val in (("D", D), ("Kv", Kv), ("shape_gain", shape_gain)):
        check_positive(name, val, strict=False)
    dtype = dtype or jnp.zeros(()).dtype
    c, h = basis_centers_widths(n_bases, float(alpha), duration, overlap)
    if weights is None:
        w = jnp.zeros((n_dims, n_bases), dtype)
    else:
        check_shape("weights", weights, (n_dims, n_bases))
        check_finite("weights", weights)
        w = jnp.asarray(weights, dtype)
    sc = lambda v: jnp.asarray(v, dtype)
    return DMPParams(weights=w, centers=jnp.asarray(c, dtype), widths=jnp.asarray(h, dtype),
                     K=sc(K), D=sc(D), alpha=sc(alpha), tau=sc(tau), mu=sc(mu), sigma=sc(sigma),
                     Kv=sc(Kv), shape_gain=sc(shape_gain))


def validate_params(p: DMPParams) -> None:
    """Boundary checks of a :class:`DMPParams` (skipped for traced leaves)."""
    if not isinstance(p, DMPParams):
        raise ShapeError(f"params: expected DMPParams, got {type(p).__name__}")
    if not any(is_tracer(a) for a in p):
        p = DMPParams(*jax.device_get(tuple(p)))   # one batched host transfer for the checks
    if np.ndim(p.weights) != 2:
        raise ShapeError(f"params.weights: expected shape (d, N), got {np.shape(p.weights)}")
    n = np.shape(p.weights)[1]
    check_shape("params.centers", p.centers, (n,))
    check_shape("params.widths", p.widths, (n,))
    for name in ("K", "D", "alpha", "tau", "mu", "sigma", "Kv", "shape_gain"):
        check_shape(f"params.{name}", getattr(p, name), ())
    for name in ("K", "alpha", "tau", "sigma"):
        check_positive(f"params.{name}", getattr(p, name))
    for name in ("D", "Kv", "shape_gain"):
        check_positive(f"params.{name}", getattr(p, name), strict=False)
    for name in ("weights", "centers", "widths", "mu"):
        check_finite(f"params.{name}", getattr(p, name))


# ----------------------------------------------------------------------------------- kernels


def gate(p: DMPParams, t):
    """Erf gate of eq. (6) at time ``t`` (s since start): ``1/2 [1 + erf((t/tau - mu)/(sigma sqrt 2))]``.

    ``mu``/``sigma`` are nominal seconds (``t / tau``). ``sigma`` is floored at ``SIGMA_MIN`` so
    ``sigma -> 0`` gives a step without NaN in value or gradient.
    """
    sig = jnp.maximum(p.sigma, SIGMA_MIN)
    return 0.5 * (1.0 + erf((t / p.tau - p.mu) / (sig * np.sqrt(2.0))))


def init_state(p: DMPParams, x0) -> DMPState:
    """Rest state at the start of a motion: ``x = x0``, ``v = 0``, ``s = 1``, ``t = 0``.

    Validates shapes/values at the boundary (use it once per motion; :func:`step` does not).
    """
    validate_params(p)
    check_shape("x0", x0, (p.n_dims,))
    check_finite("x0", x0)
    return _init_state(p, jnp.asarray(x0, p.weights.dtype))


def _init_state(p, x0):
    z = jnp.zeros((), x0.dtype)
    return DMPState(x=x0, v=jnp.zeros_like(x0), s=jnp.ones((), x0.dtype), t=z, x0=x0)


def velocity(p: DMPParams, state: DMPState):
    """Real-time velocity ``dx/dt = v / tau`` (m/s), shape (d,)."""
    return state.v / p.tau


def _accel(p, x, v, x0, f, wg, g, gd):
    """tau * dv/dt of eq. (7)."""
    shape = p.shape_gain * (f + x0 - x)
    goal = p.K * (g - x) + p.Kv * gd
    return (1.0 - wg) * shape + wg * goal - p.D * v


def _rk4(p: DMPParams, st: DMPState, f0, fm, f1, w0, wm, w1, g0, gd0, g1, gd1, s1, h) -> DMPState:
    """RK4 step of (x, v) given the forcing term and gate at t, t + h/2, t + h; the goal is the
    cubic Hermite curve between (g0, gd0) and (g1, gd1). ``s1`` is the exact phase at t + h."""
    half = 0.5 * h
    inv_tau = 1.0 / p.tau
    gm = 0.5 * (g0 + g1) + (h / 8.0) * (gd0 - gd1)
    gdm = 1.5 * (g1 - g0) / h - 0.25 * (gd0 + gd1)
    x, v, x0 = st.x, st.v, st.x0

    k1x = v * inv_tau
    k1v = _accel(p, x, v, x0, f0, w0, g0, gd0) * inv_tau
    x2, v2 = x + half * k1x, v + half * k1v
    k2x = v2 * inv_tau
    k2v = _accel(p, x2, v2, x0, fm, wm, gm, gdm) * inv_tau
    x3, v3 = x + half * k2x, v + half * k2v
    k3x = v3 * inv_tau
    k3v = _accel(p, x3, v3, x0, fm, wm, gm, gdm) * inv_tau
    x4, v4 = x + h * k3x, v + h * k3v
    k4x = v4 * inv_tau
    k4v = _accel(p, x4, v4, x0, f1, w1, g1, gd1) * inv_tau
    sixth = h / 6.0
    x_new = x + sixth * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    v_new = v + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return DMPState(x=x_new, v=v_new, s=s1, t=st.t + h, x0=x0)


def _interval(p: DMPParams, st: DMPState, g0, gd0, g1, gd1, h) -> DMPState:
    """One RK4 step of length h from ``st`` (phase and gate evaluated from the state)."""
    half = 0.5 * h
    inv_tau = 1.0 / p.tau
    # phase, forcing term and gate at t, t + h/2, t + h in one vectorised evaluation
    offs = jnp.stack([jnp.zeros_like(half), half, h])
    ss = st.s * jnp.exp(-p.alpha * offs * inv_tau)                  # (3,)
    Phi = jax.vmap(lambda s_: normalized_activations(p.centers, p.widths, s_))(ss)
    F = Phi @ p.weights.T                                           # (3, d)
    Wg = gate(p, st.t + offs)                                       # (3,)
    f0, fm, f1 = F[0], F[1], F[2]
    w0, wm, w1 = Wg[0], Wg[1], Wg[2]
    s1 = ss[2]
    return _rk4(p, st, f0, fm, f1, w0, wm, w1, g0, gd0, g1, gd1, s1, h)


@jax.jit
def step(p: DMPParams, state: DMPState, goal, goal_vel, dt) -> DMPState:
    """One real-time tick of eq. (7): advance ``state`` by ``dt`` seconds (RK4).

    Args:
      p: :class:`DMPParams`.
      state: :class:`DMPState` at time ``t``.
      goal: (d,) current goal g (e.g. the tracked human hand), m.
      goal_vel: (d,) its velocity dg/dt (m/s); within the tick the goal is held as
        ``g + dg * theta`` (first-order hold).
      dt: tick length (s), traced (a new value does not retrace).

    Returns the state at ``t + dt``. No validation here (it runs in the real-time loop): validate
    once with :func:`init_state`. The call is dominated by JAX's per-argument dispatch (19 leaves);
    :func:`jaxtele.dmp.step_packed` runs the same kernel on flat arrays with 5.
    """
    TRACE_COUNTS["step"] += 1
    return _interval(p, state, goal, goal_vel, goal + goal_vel * dt, goal_vel, dt)


# ------------------------------------------------------------------------------- goal velocity


def goal_velocity(goal_traj, dt, method: str = "central", tc: float = 0.03,
                  max_speed: float | None = None):
    """Goal velocity from a sampled goal trajectory (T, d) -> (T, d), m/s (jit-compiled).

    See :func:`_goal_velocity` for the filters.
    """
    if method not in ("central", "causal"):
        raise RangeError(f"goal_velocity: method must be 'central' or 'causal', got {method!r}")
    return _goal_velocity_jit(jnp.asarray(goal_traj), dt, method, tc, max_speed)


def _goal_velocity(goal_traj, dt, method: str = "central", tc: float = 0.03,
                   max_speed: float | None = None):
    """Goal velocity from a sampled goal trajectory (T, d) -> (T, d), m/s.

    Filters (documented choice):

    * ``"central"`` (default for offline rollouts): second-order finite differences, central in
      the interior, one-sided second order at both ends (as ``numpy.gradient(edge_order=2)``);
      exact for quadratic goals, non-causal by one sample.
    * ``"causal"`` (what a real-time loop can compute): backward difference followed by a
      first-order low-pass with time constant ``tc`` seconds,
      ``y_k = y_{k-1} + dt/(tc + dt) (d_k - y_{k-1})``, ``y_0 = 0``.

    ``max_speed`` (m/s), when given, clips the norm of each velocity (NaN-safe at 0): a perception
    jump then kicks the DMP by at most ``K_v * max_speed``.
    """
    g = jnp.asarray(goal_traj)
    T = g.shape[0]
    if T < 2:
        gd = jnp.zeros_like(g)
    elif method == "central":
        if T == 2:
            d = (g[1] - g[0]) / dt
            gd = jnp.stack([d, d])
        else:
            mid = (g[2:] - g[:-2]) / (2.0 * dt)
            first = (-3.0 * g[0] + 4.0 * g[1] - g[2]) / (2.0 * dt)
            last = (3.0 * g[-1] - 4.0 * g[-2] + g[-3]) / (2.0 * dt)
            gd = jnp.concatenate([first[None], mid, last[None]], axis=0)
    elif method == "causal":
        raw = jnp.concatenate([jnp.zeros_like(g[:1]), (g[1:] - g[:-1]) / dt], axis=0)
        a = dt / (tc + dt)

        def body(y, d):
            y = y + a * (d - y)
            return y, y

        _, gd = lax.scan(body, jnp.zeros_like(g[0]), raw)
    else:
        raise RangeError(f"goal_velocity: method must be 'central' or 'causal', got {method!r}")
    if max_speed is not None:
        n2 = jnp.sum(gd * gd, axis=-1, keepdims=True)
        pos = n2 > 0
        n = jnp.sqrt(jnp.where(pos, n2, 1.0))
        scale = jnp.where(pos & (n > max_speed), max_speed / n, 1.0)
        gd = gd * scale
    return gd


_goal_velocity_jit = jax.jit(_goal_velocity, static_argnames=("method", "tc", "max_speed"))


# ------------------------------------------------------------------------------------ rollout


def _rollout_impl(p, x0, goal_traj, goal_vel, dt, return_state: bool, interp: str):
    """Rollout from rest at x0 (t = 0, s = 1). Phase, forcing term and gate do not depend on the
    state, so they are evaluated for all half-step times at once (vectorised) before the scan;
    the sequential loop only runs the RK4 update of (x, v)."""
    TRACE_COUNTS["rollout"] += 1
    st0 = _init_state(p, x0)
    T = goal_traj.shape[0]
    if T == 1:
        sts = jax.tree_util.tree_map(lambda a: a[None], st0)
        return (sts.x, sts) if return_state else sts.x
    n = T - 1
    th = jnp.arange(2 * n + 1, dtype=x0.dtype) * (0.5 * dt)          # half-step times
    s_all = jnp.exp(-p.alpha * th / p.tau)                          # exact phase (4c)
    Phi = jax.vmap(lambda s: normalized_activations(p.centers, p.widths, s))(s_all)
    F = Phi @ p.weights.T                                           # (2n+1, d): f_w, eq. (5)
    Wg = gate(p, th)                                                # (2n+1,): eq. (6)
    F0, Fm, F1 = F[0:-1:2], F[1::2], F[2::2]
    W0, Wm, W1 = Wg[0:-1:2], Wg[1::2], Wg[2::2]
    S1 = s_all[2::2]
    g0, gd0 = goal_traj[:-1], goal_vel[:-1]
    if interp == "hermite":
        g1, gd1 = goal_traj[1:], goal_vel[1:]
    else:  # first-order hold: what step() does
        g1, gd1 = g0 + gd0 * dt, gd0

    def body(st, inp):
        st = _rk4(p, st, *inp, dt)
        return st, (st if return_state else st.x)

    _, out = lax.scan(body, st0, (F0, Fm, F1, W0, Wm, W1, g0, gd0, g1, gd1, S1), unroll=_UNROLL)
    if return_state:
        sts = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], axis=0), st0, out)
        return sts.x, sts
    return jnp.concatenate([x0[None], out], axis=0)


_UNROLL = 1

_rollout_jit = jax.jit(_rollout_impl, static_argnames=("return_state", "interp"))


def _as(x, dtype):
    """``jnp.asarray(x, dtype)`` without the dispatch when ``x`` already is such an array."""
    if isinstance(x, jax.Array) and x.dtype == dtype:
        return x
    return jnp.asarray(x, dtype)


def rollout(p: DMPParams, x0, goal_traj, dt, goal_vel=None, return_state: bool = False,
            interp: str = "hermite"):
    """Integrate eq. (7) along a sampled (moving) goal trajectory.

    Args:
      p: :class:`DMPParams` (d dims).
      x0: (d,) start position (rest).
      goal_traj: (T, d) goal g(t_k) at t_k = k dt, k = 0..T-1.
      dt: sample period (s).
      goal_vel: (T, d) goal velocity (m/s), or None -> :func:`goal_velocity` (``"central"``).
      return_state: also return the :class:`DMPState` at every sample (leaves with a leading T).
      interp: ``"hermite"`` (goal between samples = cubic Hermite through the samples and their
        velocities; 4th-order accurate) or ``"hold"`` (first-order hold ``g_k + dg_k theta``:
        identical to calling :func:`step` T-1 times, as the real-time loop does).

    Returns ``xs`` (T, d) with ``xs[0] = x0`` and ``xs[k]`` the position at t_k
    (and the states when ``return_state``). Batch with ``jax.vmap`` over goals, starts or params.
    Value checks (NaN, ranges) run on concrete inputs only: called inside ``jax.jit``/``vmap`` it
    costs the bare kernel.

    >>> import jax.numpy as jnp
    >>> p = handover_dmp(1, 5)
    >>> xs = rollout(p, jnp.zeros(1), jnp.full((301, 1), 0.5), 0.01)
    >>> round(float(xs[-1, 0]), 3)
    0.5
    """
    validate_params(p)
    d = p.n_dims
    x0_c, goal_c, gv_c = x0, goal_traj, goal_vel
    concrete = [a for a in (x0, goal_traj, goal_vel) if isinstance(a, jax.Array) and not is_tracer(a)]
    if concrete:  # fetch device arrays for the value checks in one batched transfer
        fetched = iter(jax.device_get(concrete))
        x0_c, goal_c, gv_c = (next(fetched) if (isinstance(a, jax.Array) and not is_tracer(a))
                              else a for a in (x0, goal_traj, goal_vel))
    check_shape("x0", x0, (d,))
    check_shape("goal_traj", goal_traj, (None, d))
    if np.shape(goal_traj)[0] < 1:
        raise ShapeError("goal_traj: needs at least one sample")
    check_finite("x0", x0_c)
    check_finite("goal_traj", goal_c)
    check_positive("dt", dt)
    if interp not in ("hermite", "hold"):
        raise RangeError(f"interp: must be 'hermite' or 'hold', got {interp!r}")
    dtype = p.weights.dtype
    x0 = _as(x0, dtype)
    goal_traj = _as(goal_traj, dtype)
    if goal_vel is None:
        goal_vel = goal_velocity(goal_traj, dt)
    else:
        check_shape("goal_vel", goal_vel, tuple(np.shape(goal_traj)))
        check_finite("goal_vel", gv_c)
        goal_vel = _as(goal_vel, dtype)
    if not is_tracer(dt):
        dt = jnp.asarray(dt, dtype)
    return _rollout_jit(p, x0, goal_traj, goal_vel, dt, return_state, interp)


def dmp_rollout(p: DMPParams, x0, goal_traj, dt):
    """``jt.dmp_rollout``: :func:`rollout` with default options; returns xs (T, d)."""
    return rollout(p, x0, goal_traj, dt)
