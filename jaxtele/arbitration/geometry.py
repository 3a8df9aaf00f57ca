"""Object geometry for the agent: bounded planar faces, ray acquisition, locality and the JIT field.

Frames and units: everything is in the Darwin torso/world frame of ``jaxtele/robots/darwin.xml``
(x forward, y to the robot's left, z up, origin at the torso), metres, m/s.

A face is a bounded rectangle ``{c + s_u u + s_v v : |s_u| <= half_u, |s_v| <= half_v}`` with
outward unit normal ``n`` and in-plane unit axes ``u``, ``v`` (``u x v = n``). A set of ``F`` faces
is a :class:`Faces` pytree of stacked arrays (``F`` is static).

Seed 1 §III-A:

* **Axiom 1 / target acquisition** (:func:`ray_faces`): a ray from the eye-in-hand camera along its
  view axis against every face; the face the ray hits, or passes within ``ray_margin_m`` of (the
  seed's "or the closest point"), gives the potential goal point; the closest one wins.
* **Locality** (:func:`locality`, Fig. 1): the end effector p is within ``radius_m`` of the goal and
  "in front of planes Y and Z", the two planes perpendicular to the goal face through its edges at
  ``+half_u`` (plane Y) and ``-half_u`` (plane Z), normals pointing into the slab between them::

      s_Y = half_u + plane_margin_y_m - (p - c)·u >= 0
      s_Z = (p - c)·u + half_u + plane_margin_z_m >= 0

  plus the end effector in front of the face itself, ``(p - c)·n + front_margin_m >= 0``. For the
  plank's side faces ``u`` is horizontal, so planes Y/Z are the vertical planes of the plank's
  far and near faces: on the right side face (u = +x) a hand still between the robot and the
  plank is "behind plane Z" and does not activate the agent (Fig. 1).
* **JIT field** (:func:`jit_field`, Fig. 2, Axiom 2): a velocity vector field pointing into the
  face, ``f(p) = -n (field_base_m_s + field_growth_1_s · d)``, ``d = max((p - c)·n, 0)`` the distance
  in front of the plane. Its length is the approach speed the user must show at that distance:
  the activation score is the dot product normalised by the field length squared,
  ``r = v·f / |f|^2`` (dimensionless), and the gate is ``r >= dot_threshold``. (A raw ``v·f`` would
  make slow approaches near the surface *harder* to accept; the seed states they activate "since
  the velocity-field vector gets shorter with decreasing distance", which is this normalisation.)
  The approach angle between ``v`` and ``-n`` must be ``<= alpha_rad`` and ``|v| >=
  speed_threshold_m_s``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_finite, check_positive, check_shape
from jaxtele.arbitration._gates import gate, log_gate, safe_atan2, safe_norm, vdot


class Faces(NamedTuple):
    """``F`` bounded planar faces (torso/world frame, metres).

    Attributes:
      center: (F, 3) face centres.
      normal: (F, 3) outward unit normals.
      u: (F, 3) first in-plane unit axis (horizontal for the plank's side faces).
      v: (F, 3) second in-plane unit axis, ``u x v = normal``.
      half: (F, 2) half extents along ``u`` and ``v``.
    """

    center: jax.Array  # shape=(F, 3), float
    normal: jax.Array  # shape=(F, 3), float
    u: jax.Array       # shape=(F, 3), float
    v: jax.Array       # shape=(F, 3), float
    half: jax.Array    # shape=(F, 2), float


def plank_faces(center, yaw, size, which: str = "sides") -> Faces:
    """Faces of a box rotated by ``yaw`` about the world z axis (the plank on the crate).

    Args:
      center: (3,) box centre, torso/world frame, m.
      yaw: () rotation about +z, rad (0 = box axes aligned with the world axes).
      size: (3,) **full** edge lengths (x, y, z) in the box frame, m.
      which: static; ``"sides"`` (default, F = 2): the two faces the plank is grasped by, normals
        -y then +y of the box frame (index 0 faces the robot's right arm, 1 its left arm);
        ``"vertical"`` (F = 4): -y, +y, -x, +x; ``"all"`` (F = 6): plus +z, -z. The study grasps
        the plank by its sides only (no scooping from underneath).

    Returns:
      :class:`Faces`. For vertical faces ``v`` = world +z and ``u = v x n`` (horizontal): on the
      -y face ``u`` = box +x (away from the robot when yaw = 0).

    >>> f = plank_faces([0.16, 0.0, -0.11], 0.0, [0.16, 0.116, 0.024])
    >>> [round(float(a), 3) for a in f.center[0]], [float(a) for a in f.normal[0]]
    ([0.16, -0.058, -0.11], [0.0, -1.0, 0.0])
    """
    from jaxtele.errors import UnknownNameError

    if which not in ("sides", "vertical", "all"):
        raise UnknownNameError(f"which must be 'sides', 'vertical' or 'all', got {which!r}")
    check_shape("center", center, (3,))
    check_shape("size", size, (3,))
    check_shape("yaw", yaw, ())
    check_finite("center", center)
    check_finite("yaw", yaw)
    check_positive("size", size)
    center = jnp.asarray(center)
    dtype = jnp.result_type(center, float)
    center = center.astype(dtype)
    yaw = jnp.asarray(yaw, dtype)
    half = 0.5 * jnp.asarray(size, dtype)
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
    ex = jnp.stack([c, s, zero])
    ey = jnp.stack([-s, c, zero])
    ez = jnp.stack([zero, zero, one])
    # (normal, v axis, half along the normal, half along u, half along v)
    rows = [(-ey, ez, half[1], half[0], half[2]), (ey, ez, half[1], half[0], half[2])]
    if which in ("vertical", "all"):
        rows += [(-ex, ez, half[0], half[1], half[2]), (ex, ez, half[0], half[1], half[2])]
    if which == "all":
        rows += [(ez, ey, half[2], half[0], half[1]), (-ez, ey, half[2], half[0], half[1])]
    cs, ns, us, vs, hs = [], [], [], [], []
    for n, v, hn, hu, hv in rows:
        u = jnp.cross(v, n)
        cs.append(center + hn * n)
        ns.append(n)
        us.append(u)
        vs.append(v)
        hs.append(jnp.stack([hu, hv]))
    return Faces(jnp.stack(cs), jnp.stack(ns), jnp.stack(us), jnp.stack(vs), jnp.stack(hs))


def _one_hot_min(x, axis):
    """Weights 1/m on the m entries equal to the minimum along ``axis`` (argmin without a
    variadic reduce; exact ties are identical duplicated samples here, averaging is harmless)."""
    eq = (x == jnp.min(x, axis=axis, keepdims=True)).astype(x.dtype)
    return eq / jnp.maximum(jnp.sum(eq, axis=axis, keepdims=True), 1.0)


RAY_SAMPLES = 8  # static: samples along the ray segment, plus the exact plane crossing


class RayHit(NamedTuple):
    """Result of :func:`ray_faces` for one ray.

    Attributes:
      hit: () 1 when a face was acquired (soft: probability-like in [0, 1]).
      point: (3,) goal point on the selected face (clamped into it, inset).
      t: () ray parameter (m) of the ray point closest to the selected face.
      dist: () distance (m) between the ray and the selected face (0 for a true hit).
      weights: (F,) selection weights (hard: one-hot on the best face, zeros if none).
      center, normal, u, half_u: the selected face's centre (3,), normal (3,), u axis (3,) and
        half extent along u (), blended by ``weights`` (soft).
    """

    hit: jax.Array
    point: jax.Array
    t: jax.Array
    dist: jax.Array
    weights: jax.Array
    center: jax.Array
    normal: jax.Array
    u: jax.Array
    half_u: jax.Array


def ray_faces(origin, direction, faces: Faces, params, soft: bool = False) -> RayHit:
    """Target acquisition (Axiom 1): the eye-in-hand camera ray against bounded faces.

    The seed: "tracing a ray from the center of the eye-in-hand camera, the point it hits is
    usually the target (or the closest point)". For every face the ray segment
    ``o + t d, t in [0, ray_length_m]`` is sampled at ``RAY_SAMPLES`` points plus its exact
    crossing of the face plane; each sample's distance to the rectangle is
    ``sqrt(a^2 + max(|s_u| - half_u, 0)^2 + max(|s_v| - half_v, 0)^2)`` (``a`` = normal offset).
    A face is acquired when that distance is ``<= ray_margin_m``, it faces the camera,
    ``d·n <= ray_max_cos`` (a side face seen at grazing incidence, as in a squeeze, counts), and
    the camera is in front of its plane, ``(o - c)·n >= -front_margin_m``. The
    face with the smallest score ``dist + 0.001 t`` wins (the closest hit); the goal point is the
    face point nearest the winning sample, inset ``goal_inset_m`` from the edges. A true hit has
    ``dist = 0`` and the goal is the intersection point itself.

    Args:
      origin: (3,) camera position; direction: (3,) view direction (need not be unit).
      faces: :class:`Faces` with F faces.
      params: an object with ``ray_length_m``, ``ray_margin_m``, ``ray_max_cos``, ``goal_inset_m``,
        ``front_margin_m``, ``temp_dist_m``, ``temp_cos`` (e.g. ``AgentParams``).
      soft: static; sigmoid gates and softmin selection instead of steps and argmin.
    """
    P = params
    d = direction / jnp.maximum(safe_norm(direction), 1e-12)
    dtype = d.dtype
    dn = vdot(faces.normal, d[None, :])                                # (F,)
    on = jnp.sum((origin[None, :] - faces.center) * faces.normal, axis=1)  # (F,)
    ok_dn = jnp.abs(dn) > 1e-9
    t_cross = jnp.where(ok_dn, -on / jnp.where(ok_dn, dn, 1.0), 0.0)
    t_cross = jnp.clip(t_cross, 0.0, P.ray_length_m)
    grid = jnp.linspace(0.0, 1.0, RAY_SAMPLES, dtype=dtype) * P.ray_length_m   # (K,)
    ts = jnp.concatenate([jnp.broadcast_to(grid[None, :], (dn.shape[0], RAY_SAMPLES)),
                          t_cross[:, None]], axis=1)                        # (F, K+1)
    pts = origin[None, None, :] + ts[:, :, None] * d[None, None, :]        # (F, K+1, 3)
    rel = pts - faces.center[:, None, :]
    a = jnp.sum(rel * faces.normal[:, None, :], axis=2)
    su = jnp.sum(rel * faces.u[:, None, :], axis=2)
    sv = jnp.sum(rel * faces.v[:, None, :], axis=2)
    hu, hv = faces.half[:, 0:1], faces.half[:, 1:2]
    ex_u = jnp.maximum(jnp.abs(su) - hu, 0.0)
    ex_v = jnp.maximum(jnp.abs(sv) - hv, 0.0)
    dist = safe_norm(jnp.stack([a, ex_u, ex_v], axis=-1))                 # (F, K+1)
    score = dist + 0.001 * ts
    T = P.temp_dist_m
    if soft:
        ws = jax.nn.softmax(-score / T, axis=1)
    else:
        ws = _one_hot_min(score, axis=1)
    lim_u = jnp.maximum(faces.half[:, 0:1] - P.goal_inset_m, 0.0)
    lim_v = jnp.maximum(faces.half[:, 1:2] - P.goal_inset_m, 0.0)
    gp = (faces.center[:, None, :] + jnp.clip(su, -lim_u, lim_u)[:, :, None] * faces.u[:, None, :]
          + jnp.clip(sv, -lim_v, lim_v)[:, :, None] * faces.v[:, None, :])   # (F, K+1, 3)
    f_pt = jnp.sum(ws[:, :, None] * gp, axis=1)
    f_t = jnp.sum(ws * ts, axis=1)
    f_dist = jnp.sum(ws * dist, axis=1)
    f_score = jnp.sum(ws * score, axis=1)
    lg = (log_gate(P.ray_max_cos - dn, P.temp_cos, soft)
          + log_gate(on + P.front_margin_m, T, soft)
          + log_gate(P.ray_margin_m - f_dist, T, soft))
    g = jnp.exp(lg)
    if soft:
        w = jax.nn.softmax(lg - f_score / T)
        hit = 1.0 - jnp.prod(1.0 - g)
    else:
        acc = g > 0.5
        sm = jnp.where(acc, f_score, jnp.inf)
        w = _one_hot_min(sm, axis=0) * acc.astype(dtype)
        hit = jnp.any(acc).astype(dtype)
    wsum = lambda x: jnp.sum(w.reshape(w.shape + (1,) * (x.ndim - 1)) * x, axis=0)
    return RayHit(hit=hit, point=wsum(f_pt), t=wsum(f_t), dist=wsum(f_dist), weights=w,
                  center=wsum(faces.center), normal=wsum(faces.normal), u=wsum(faces.u),
                  half_u=wsum(faces.half[:, 0]))


def locality_terms(p, goal, center, normal, u, half_u, params):
    """Signed margins (all >= 0 means inside): radius, plane Y, plane Z, front (metres)."""
    rel = p - center
    su = vdot(rel, u)
    return jnp.stack([
        params.radius_m - safe_norm(p - goal),
        half_u + params.plane_margin_y_m - su,
        su + half_u + params.plane_margin_z_m,
        vdot(rel, normal) + params.front_margin_m,
    ])


def locality(p, goal, center, normal, u, half_u, params, soft: bool = False):
    """Locality gate (Fig. 1): within ``radius_m`` of the goal AND in front of planes Y, Z and the face.

    Args:
      p: (3,) end-effector position; goal: (3,) goal point; center, normal, u: (3,) and
        half_u: () of the goal face; params: an object with ``radius_m``, ``plane_margin_y_m``,
        ``plane_margin_z_m``, ``front_margin_m``, ``temp_dist_m`` (e.g. ``AgentParams``).

    Returns:
      () gate in {0, 1} (soft: product of four sigmoids).
    """
    terms = locality_terms(p, goal, center, normal, u, half_u, params)
    return jnp.prod(gate(terms, params.temp_dist_m, soft))


def jit_field(p, center, normal, params):
    """The JIT velocity field (Fig. 2) at ``p``: ``-n (field_base_m_s + field_growth_1_s d)`` (m/s)."""
    d = jnp.maximum(vdot(p - center, normal), 0.0)
    return -normal * (params.field_base_m_s + params.field_growth_1_s * d)


def jit_terms(p, v, center, normal, params):
    """(dot ratio r = v·f/|f|^2, approach angle to -n (rad), speed |v| (m/s)) of Fig. 2."""
    d = jnp.maximum(vdot(p - center, normal), 0.0)
    length = params.field_base_m_s + params.field_growth_1_s * d
    v_in = -vdot(v, normal)
    ratio = v_in / length
    angle = safe_atan2(safe_norm(jnp.cross(v, -normal)), v_in)
    return ratio, angle, safe_norm(v)


def jit_gate(p, v, center, normal, params, soft: bool = False):
    """Just-in-time activation gate (Axiom 2, Fig. 2): dot ratio, approach angle and speed.

    ``r >= dot_threshold`` AND ``angle(v, -n) <= alpha_rad`` AND ``|v| >= speed_threshold_m_s``;
    soft: product of sigmoids with ``temp_dot``, ``temp_angle_rad``, ``temp_speed_m_s``.
    """
    ratio, angle, speed = jit_terms(p, v, center, normal, params)
    return (gate(ratio - params.dot_threshold, params.temp_dot, soft)
            * gate(params.alpha_rad - angle, params.temp_angle_rad, soft)
            * gate(speed - params.speed_threshold_m_s, params.temp_speed_m_s, soft))


def faces_to_numpy(faces: Faces) -> dict:
    """Plain-NumPy dict of a :class:`Faces` (for JSON logs)."""
    return {k: np.asarray(v).tolist() for k, v in faces._asdict().items()}
