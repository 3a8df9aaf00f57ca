"""Kinect / NiTE skeleton frames <-> DARWIN-OP arm angles (seed 1 §IV, §V-B: OpenNI 2.2, NiTE 2.2).

**Sensor frame** (what :func:`pose_skeleton` writes and :func:`retarget` reads): right-handed,
millimetres, origin at the depth camera, ``+z`` from the sensor toward the user (depth), ``+y`` up,
``+x`` toward the user's right when the user faces the sensor (the sensor's left; Kinect SDK
convention — NiTE's "real world" coordinates with mirroring on; with mirroring off negate x).
Joint labels are the user's anatomical sides.

**Body frame** B, built from the skeleton: ``y_B`` = unit(left shoulder - right shoulder),
``z_B`` = (neck - torso) orthogonalised against ``y_B``, ``x_B = y_B × z_B`` (out of the chest).
It corresponds to the Darwin torso/world frame (x forward, y left, z up).

**Arm angles.** The Darwin arm is pitch θ1 about -y, then roll θ3 about -x (right arm) / +x (left
arm), then elbow θ5 about -y (``jaxtele/robots/darwin.xml``), the arm hanging down at q = 0. The
upper-arm direction in B is therefore ``u = R_{-y}(θ1) R_{∓x}(θ3) (0, 0, -1) = (s1 c3, ∓s3, -c1 c3)``
and the forearm direction is ``f = R_{-y}(θ1) R_{∓x}(θ3) (s5, 0, -c5)``. Inverting::

    θ3 = asin(∓u_y),   θ1 = atan2(u_x, -u_z),   f_loc = (R_{-y}(θ1) R_{∓x}(θ3))^T f,
    θ5 = atan2(f_loc,x, -f_loc,z)

(θ5 is the least-squares projection of the human forearm onto the plane Darwin's elbow can reach:
Darwin has no humeral rotation). Calibration offsets are added and the angles clamped to the
Darwin joint limits. Only directions are used, so the mapping is independent of the user's
size, position, lean and torso yaw.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_shape
from jaxtele.arbitration._gates import safe_atan2, safe_norm

NITE_JOINTS = ("head", "neck", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
               "left_hand", "right_hand", "torso", "left_hip", "right_hip", "left_knee",
               "right_knee", "left_foot", "right_foot")
"""The 15 NiTE 2 joints, in NiTE's ``nite::JointType`` enum order (0 = head ... 14 = right foot)."""

_IDX = {n: i for i, n in enumerate(NITE_JOINTS)}
REQUIRED_JOINTS = ("neck", "torso", "left_shoulder", "right_shoulder", "left_elbow",
                   "right_elbow", "left_hand", "right_hand")

# body frame B (x fwd, y left, z up) -> sensor frame: columns are B's axes in sensor coordinates
_M_SENSOR_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


class BodyDims(NamedTuple):
    """Synthetic user: segment lengths (mm), placement in the sensor frame and torso pose (rad)."""

    shoulder_half_width_mm: float = 180.0
    upper_arm_mm: float = 290.0
    forearm_mm: float = 270.0           # elbow to the NiTE "hand" joint (palm)
    neck_to_torso_mm: float = 250.0     # NiTE torso joint = mid spine
    neck_to_head_mm: float = 220.0
    torso_to_hip_mm: float = 200.0
    hip_half_width_mm: float = 100.0
    thigh_mm: float = 430.0
    shin_mm: float = 430.0
    position_mm: tuple = (0.0, -150.0, 2200.0)  # torso joint in the sensor frame
    lean_rad: float = 0.0               # forward lean of the upper body about the hips
    yaw_rad: float = 0.0                # whole-body turn about the vertical (to the user's left > 0)


class Calibration(NamedTuple):
    """Per-user calibration added to the raw retargeted values."""

    offset: jax.Array   # shape=(2, 3), added to (θ1, θ3, θ5) per arm, rad
    lean_rad: jax.Array  # shape=(), user's neutral lean (subtracted), rad
    yaw_rad: jax.Array   # shape=(), user's neutral torso yaw (subtracted), rad


def default_calibration(dtype=None) -> Calibration:
    """Zero offsets."""
    dtype = dtype or jnp.result_type(float)
    return Calibration(jnp.zeros((2, 3), dtype), jnp.zeros((), dtype), jnp.zeros((), dtype))


@functools.lru_cache(maxsize=1)
def _limits() -> tuple[np.ndarray, np.ndarray]:
    from jaxtele.kinematics import load_chain

    cs = [load_chain("darwin_right_arm"), load_chain("darwin_left_arm")]
    return (np.stack([np.asarray(c.lower) for c in cs]), np.stack([np.asarray(c.upper) for c in cs]))


def _rot(axis, angle):
    """Rotation matrix about a fixed unit axis (3,) given as a NumPy constant."""
    x, y, z = (float(a) for a in axis)
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1.0 - c
    return jnp.stack([
        jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s]),
        jnp.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s]),
        jnp.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t]),
    ])


_PITCH = (0.0, -1.0, 0.0)
_ROLL = ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0))  # right, left


def arm_directions(q3, side: int):
    """Unit upper-arm and forearm directions (3,), (3,) in the body frame for Darwin angles q3."""
    R13 = _rot(_PITCH, q3[0]) @ _rot(_ROLL[side], q3[1])
    down = jnp.array([0.0, 0.0, -1.0], dtype=R13.dtype)
    return R13 @ down, R13 @ (_rot(_PITCH, q3[2]) @ down)


def pose_skeleton(q_right, q_left, body: BodyDims | None = None):
    """A synthetic NiTE skeleton (15, 3) in mm, sensor frame, whose arms are posed by Darwin angles.

    Args:
      q_right, q_left: (3,) Darwin arm angles (θ1, θ3, θ5), rad (index order of the MJCF joints).
      body: :class:`BodyDims` (segment lengths, placement, lean and torso yaw for the walking /
        turning gestures); default: a 1.75 m adult 2.2 m in front of the sensor.

    Returns:
      (15, 3) joint positions in :data:`NITE_JOINTS` order.

    The upper body (head, neck, shoulders, arms, torso joint) leans by ``lean_rad`` about the hip
    centre; the whole body then turns by ``yaw_rad`` about the vertical through the hip centre.
    """
    b = BodyDims() if body is None else body
    qr = jnp.asarray(q_right)
    ql = jnp.asarray(q_left)
    check_shape("q_right", qr, (3,))
    check_shape("q_left", ql, (3,))
    dtype = jnp.result_type(qr, ql, float)
    qr, ql = qr.astype(dtype), ql.astype(dtype)
    v = lambda *a: jnp.asarray(a, dtype)
    neck = v(0.0, 0.0, b.neck_to_torso_mm)
    sh = b.shoulder_half_width_mm
    ls, rs = neck + v(0.0, sh, 0.0), neck + v(0.0, -sh, 0.0)
    ur, fr = arm_directions(qr, 0)
    ul, fl = arm_directions(ql, 1)
    re, le = rs + b.upper_arm_mm * ur, ls + b.upper_arm_mm * ul
    rh, lh = re + b.forearm_mm * fr, le + b.forearm_mm * fl
    head = neck + v(0.0, 0.0, b.neck_to_head_mm)
    torso = v(0.0, 0.0, 0.0)
    hip_c = v(0.0, 0.0, -b.torso_to_hip_mm)
    hw = b.hip_half_width_mm
    lhip, rhip = hip_c + v(0.0, hw, 0.0), hip_c + v(0.0, -hw, 0.0)
    lknee, rknee = lhip - v(0.0, 0.0, b.thigh_mm), rhip - v(0.0, 0.0, b.thigh_mm)
    lfoot, rfoot = lknee - v(0.0, 0.0, b.shin_mm), rknee - v(0.0, 0.0, b.shin_mm)
    upper = jnp.stack([head, neck, ls, rs, le, re, lh, rh, torso])
    lower = jnp.stack([lhip, rhip, lknee, rknee, lfoot, rfoot])
    R_lean = _rot((0.0, 1.0, 0.0), jnp.asarray(b.lean_rad, dtype))
    upper = hip_c[None, :] + (upper - hip_c[None, :]) @ R_lean.T
    pts = jnp.concatenate([upper, lower], axis=0)
    R_yaw = _rot((0.0, 0.0, 1.0), jnp.asarray(b.yaw_rad, dtype))
    pts = hip_c[None, :] + (pts - hip_c[None, :]) @ R_yaw.T
    M = jnp.asarray(_M_SENSOR_BODY, dtype)
    return pts @ M.T + jnp.asarray(b.position_mm, dtype)[None, :]


def _unit(x):
    n = safe_norm(x)
    return x / jnp.maximum(n, 1e-9)[..., None], n


def _body_axes(sk):
    """Body axes (3, 3) (columns x_B, y_B, z_B) in the 'B-world' frame and a degeneracy flag."""
    p = sk @ jnp.asarray(_M_SENSOR_BODY, sk.dtype)  # sensor -> B-world (body at zero yaw / lean)
    y, ny = _unit(p[_IDX["left_shoulder"]] - p[_IDX["right_shoulder"]])
    zr = p[_IDX["neck"]] - p[_IDX["torso"]]
    z, nz = _unit(zr - (zr @ y) * y)
    x = jnp.cross(y, z)
    return jnp.stack([x, y, z], axis=1), p, (ny > 1.0) & (nz > 1.0)


def _valid(skeleton, confidence, min_confidence):
    idx = np.array([_IDX[n] for n in REQUIRED_JOINTS])
    sk_req = skeleton[idx]
    return jnp.all(jnp.isfinite(sk_req)) & jnp.all(confidence[idx] >= min_confidence)


def retarget(skeleton, confidence=None, calib: Calibration | None = None, min_confidence=0.5):
    """Skeleton frame -> Darwin arm angles for both arms (see the module docstring).

    Args:
      skeleton: (15, 3) joint positions, mm, sensor frame, :data:`NITE_JOINTS` order.
      confidence: (15,) NiTE position confidences in [0, 1] (None: all 1).
      calib: per-user :class:`Calibration` (None: zero offsets).
      min_confidence: a required joint (neck, torso, shoulders, elbows, hands) below this, or any
        non-finite one, makes the frame invalid.

    Returns:
      ``(q (2, 3), valid ())``: angles (right, left) clamped to the Darwin limits; zeros when
      invalid (never NaN).

    >>> import jaxtele.retarget as rt
    >>> q, ok = rt.retarget(rt.pose_skeleton([0.3, 0.2, 0.5], [0.1, 0.0, 0.2]))
    >>> [round(float(a), 4) for a in q[0]], bool(ok)
    ([0.3, 0.2, 0.5], True)
    """
    sk = jnp.asarray(skeleton)
    check_shape("skeleton", sk, (len(NITE_JOINTS), 3))
    dtype = jnp.result_type(sk, float)
    sk = sk.astype(dtype)
    conf = (jnp.ones((len(NITE_JOINTS),), dtype) if confidence is None
            else jnp.asarray(confidence, dtype))
    check_shape("confidence", conf, (len(NITE_JOINTS),))
    valid = _valid(sk, conf, min_confidence)
    sk = jnp.where(jnp.isfinite(sk), sk, 0.0)
    # keep the maths away from degenerate input when invalid (NaN-free gradients)
    sk = jnp.where(valid, sk, pose_skeleton(jnp.zeros(3, dtype), jnp.zeros(3, dtype)))
    R_B, p, ok = _body_axes(sk)
    valid = valid & ok
    qs = []
    for side, (s, e, h) in enumerate((("right_shoulder", "right_elbow", "right_hand"),
                                      ("left_shoulder", "left_elbow", "left_hand"))):
        u, nu = _unit(R_B.T @ (p[_IDX[e]] - p[_IDX[s]]))
        f, nf = _unit(R_B.T @ (p[_IDX[h]] - p[_IDX[e]]))
        valid = valid & (nu > 1.0) & (nf > 1.0)
        sgn = -1.0 if side == 0 else 1.0
        th3 = jnp.arcsin(jnp.clip(sgn * u[1], -1.0 + 1e-7, 1.0 - 1e-7))
        th1 = safe_atan2(u[0], -u[2])
        R13 = _rot(_PITCH, th1) @ _rot(_ROLL[side], th3)
        fl = R13.T @ f
        th5 = safe_atan2(fl[0], -fl[2])
        qs.append(jnp.stack([th1, th3, th5]))
    q = jnp.stack(qs)
    if calib is not None:
        q = q + jnp.asarray(calib.offset, dtype)
    lo, hi = _limits()
    q = jnp.clip(q, jnp.asarray(lo, dtype), jnp.asarray(hi, dtype))
    return jnp.where(valid, q, 0.0), valid


def body_pose(skeleton, confidence=None, calib: Calibration | None = None, min_confidence=0.5):
    """Upper-body lean and torso yaw of a skeleton frame (walking / turning gestures).

    ``lean`` is the tilt of the body's up axis toward its facing direction (forward > 0), ``yaw``
    the heading of the body's forward axis about the vertical relative to facing the sensor (to
    the user's left > 0); calibration neutrals are subtracted.

    Returns ``(lean_rad (), yaw_rad (), valid ())`` (zeros when invalid).
    """
    sk = jnp.asarray(skeleton)
    check_shape("skeleton", sk, (len(NITE_JOINTS), 3))
    dtype = jnp.result_type(sk, float)
    sk = sk.astype(dtype)
    conf = (jnp.ones((len(NITE_JOINTS),), dtype) if confidence is None
            else jnp.asarray(confidence, dtype))
    idx = np.array([_IDX[n] for n in ("neck", "torso", "left_shoulder", "right_shoulder")])
    valid = jnp.all(jnp.isfinite(sk[idx])) & jnp.all(conf[idx] >= min_confidence)
    sk = jnp.where(valid, jnp.where(jnp.isfinite(sk), sk, 0.0),
                   pose_skeleton(jnp.zeros(3, dtype), jnp.zeros(3, dtype)))
    R_B, _, ok = _body_axes(sk)
    valid = valid & ok
    x, z = R_B[:, 0], R_B[:, 2]
    fwd, _ = _unit(jnp.stack([x[0], x[1], jnp.zeros((), dtype)]))
    lean = safe_atan2(z @ fwd, z[2])
    yaw = safe_atan2(fwd[1], fwd[0])
    if calib is not None:
        lean, yaw = lean - calib.lean_rad, yaw - calib.yaw_rad
    return jnp.where(valid, lean, 0.0), jnp.where(valid, yaw, 0.0), valid


def calibrate(skeleton, confidence=None, q_ref=None) -> Calibration:
    """Per-user calibration from one reference frame in which the user holds the pose ``q_ref``.

    ``q_ref`` (2, 3) defaults to zeros (arms hanging, elbows straight, upright and facing the
    sensor). The returned offsets make :func:`retarget` return ``q_ref`` for that frame and
    :func:`body_pose` return zero lean and yaw.
    """
    q_raw, ok = retarget(skeleton, confidence)
    lean, yaw, ok2 = body_pose(skeleton, confidence)
    if not bool(ok & ok2):
        from jaxtele.errors import RangeError

        raise RangeError("calibrate: the reference skeleton frame is not valid (missing joints)")
    q_ref = jnp.zeros((2, 3), q_raw.dtype) if q_ref is None else jnp.asarray(q_ref, q_raw.dtype)
    check_shape("q_ref", q_ref, (2, 3))
    return Calibration(q_ref - q_raw, lean, yaw)


def mirror_right_to_left(q):
    """The study's mode: the left arm copies the right arm's joint angles (2, 3) -> (2, 3).

    The Darwin model's left roll axis is mirrored (+x vs -x), so equal angles give a mirror-image
    pose about the sagittal plane.
    """
    q = jnp.asarray(q)
    check_shape("q", q, (2, 3))
    return jnp.stack([q[0], q[0]])

