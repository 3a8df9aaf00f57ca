r"""Kinect-like skeleton sensor: 30 Hz frames, jitter, latency, dropouts, outliers, Holt smoothing.

The synthetic user's skeleton (NiTE joint set, mm, sensor frame — :func:`jaxtele.retarget.pose_skeleton`)
is corrupted frame by frame and then smoothed as the Kinect SDK does:

* **Frame rate** 30 Hz (Kinect v1 skeleton stream). The simulator's control tick is 32 ms; one
  frame per tick (the 6 % rate difference is ignored and stated here).
* **Jitter**: i.i.d. Gaussian per joint and axis, ``jitter_mm`` (default 8 mm; assumption in the
  range reported for Kinect v1 skeletal joints at ~2 m, larger for the hands: ``hand_jitter_mm``
  12 mm).
* **Latency**: ``latency_frames`` whole frames (default 2 = 64 ms; assumption, Kinect v1
  skeleton pipelines are quoted at 60–100 ms before smoothing).
* **Dropouts**: a frame is lost with probability ``p_dropout`` (default 0.02): all confidences 0,
  positions held at the last frame (the tracker's output when it loses the user).
* **Outliers**: each joint jumps by ``outlier_mm`` (default 150 mm, random direction) with
  probability ``p_outlier`` (default 0.005) per frame — self-occlusion mis-labels.
* **Holt double-exponential smoothing** with the Kinect SDK 1.x ``TransformSmoothParameters``
  defaults: smoothing 0.5, correction 0.5, prediction 0.5, jitter radius 0.05 m, max deviation
  radius 0.04 m (the SDK's documented defaults). Per joint (the SDK's joint-filter algorithm as
  described in Microsoft's skeletal-joint smoothing white paper, our implementation):

  .. math::

     d &= \lVert x_k - \hat x_{k-1} \rVert, \quad
     \tilde x_k = x_k \text{ if } d > r_j \text{ else } \tfrac{d}{r_j} x_k + (1 - \tfrac{d}{r_j}) \hat x_{k-1} \\
     \hat x_k &= (1 - a)\, \tilde x_k + a (\hat x_{k-1} + b_{k-1}), \qquad
     b_k = c (\hat x_k - \hat x_{k-1}) + (1 - c)\, b_{k-1} \\
     y_k &= \hat x_k + p\, b_k, \text{ pulled back to within } r_d \text{ of } x_k

  (``a`` smoothing, ``c`` correction, ``p`` prediction, ``r_j`` jitter radius, ``r_d`` max
  deviation). The first valid frame initialises ``x̂ = x, b = 0``; the second sets ``x̂`` to the mean
  of the two and ``b`` from their difference. An invalid frame holds the filter.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxtele._validate import check_positive, is_tracer
from jaxtele.errors import RangeError

N_JOINTS = 15
HAND_JOINTS = (6, 7)       # NiTE left_hand, right_hand in NITE_JOINTS order
ELBOW_JOINTS = (4, 5)


class SensorParams(NamedTuple):
    """Kinect-like sensor (see the module docstring for every default's source)."""

    jitter_mm: jax.Array          # shape=() per-axis std, body joints
    hand_jitter_mm: jax.Array     # shape=() per-axis std, hands and elbows
    p_dropout: jax.Array          # shape=() per frame
    p_outlier: jax.Array          # shape=() per joint per frame
    outlier_mm: jax.Array         # shape=() jump size
    smoothing: jax.Array          # shape=() Holt a (SDK default 0.5)
    correction: jax.Array         # shape=() Holt c (0.5)
    prediction: jax.Array         # shape=() Holt p (0.5)
    jitter_radius_mm: jax.Array   # shape=() r_j (50 mm)
    max_deviation_mm: jax.Array   # shape=() r_d (40 mm)


def sensor_params(jitter_mm=8.0, hand_jitter_mm=12.0, p_dropout=0.02, p_outlier=0.005,
                  outlier_mm=150.0, smoothing=0.5, correction=0.5, prediction=0.5,
                  jitter_radius_mm=50.0, max_deviation_mm=40.0) -> SensorParams:
    """Build :class:`SensorParams` with range checks (probabilities and Holt gains in [0, 1])."""
    vals = dict(jitter_mm=jitter_mm, hand_jitter_mm=hand_jitter_mm, p_dropout=p_dropout,
                p_outlier=p_outlier, outlier_mm=outlier_mm, smoothing=smoothing,
                correction=correction, prediction=prediction, jitter_radius_mm=jitter_radius_mm,
                max_deviation_mm=max_deviation_mm)
    for k, v in vals.items():
        if is_tracer(v):
            continue
        check_positive(k, v, strict=k in ("jitter_radius_mm", "max_deviation_mm"))
        if k in ("p_dropout", "p_outlier", "smoothing", "correction", "prediction") and float(v) > 1.0:
            raise RangeError(f"sensor {k} must be in [0, 1], got {v}")
    return SensorParams(**{k: jnp.asarray(v, jnp.float32) for k, v in vals.items()})


class HoltState(NamedTuple):
    """Kinect-SDK joint filter state."""

    filtered: jax.Array   # shape=(J, 3)
    trend: jax.Array      # shape=(J, 3)
    raw_prev: jax.Array   # shape=(J, 3)
    count: jax.Array      # shape=(), int32 valid frames seen (saturates at 2)


def holt_init(x0) -> HoltState:
    x0 = jnp.asarray(x0)
    z = jnp.zeros_like(x0)
    return HoltState(filtered=z, trend=z, raw_prev=z, count=jnp.zeros((), jnp.int32))


def _norm(x):
    n2 = jnp.sum(x * x, axis=-1, keepdims=True)
    safe = jnp.where(n2 > 0, n2, 1.0)
    return jnp.where(n2 > 0, jnp.sqrt(safe), 0.0)


def holt_step(p: SensorParams, st: HoltState, x, valid) -> tuple[HoltState, jax.Array]:
    """One frame of the Kinect SDK double-exponential joint filter (module docstring)."""
    a, c, pr = p.smoothing, p.correction, p.prediction
    rj, rd = p.jitter_radius_mm, p.max_deviation_mm
    d = _norm(x - st.filtered)
    w = jnp.clip(d / rj, 0.0, 1.0)
    x_j = jnp.where(d <= rj, w * x + (1.0 - w) * st.filtered, x)
    f_gen = (1.0 - a) * x_j + a * (st.filtered + st.trend)
    b_gen = c * (f_gen - st.filtered) + (1.0 - c) * st.trend
    f_2 = 0.5 * (x + st.raw_prev)
    b_2 = c * (f_2 - st.raw_prev) + (1.0 - c) * st.trend
    first = st.count == 0
    second = st.count == 1
    filt = jnp.where(first, x, jnp.where(second, f_2, f_gen))
    trend = jnp.where(first, jnp.zeros_like(x), jnp.where(second, b_2, b_gen))
    y = filt + pr * trend
    dev = _norm(y - x)
    k = jnp.where(dev > rd, rd / jnp.where(dev > 0, dev, 1.0), 1.0)
    y = k * y + (1.0 - k) * x
    new = HoltState(filtered=filt, trend=trend, raw_prev=x,
                    count=jnp.minimum(st.count + 1, 2).astype(jnp.int32))
    st2 = jax.tree.map(lambda n, o: jnp.where(valid, n, o), new, st)
    y_out = jnp.where(valid, y, st.filtered + pr * st.trend)
    return st2, y_out


def kinect_observe(key, p: SensorParams, skeletons, latency_frames: int = 2):
    """Corrupt and smooth a skeleton stream: (T, 15, 3) mm -> (filtered (T, 15, 3), confidence (T, 15)).

    ``latency_frames`` is static (a whole-frame delay; the first frames repeat frame 0).
    """
    sk = jnp.asarray(skeletons, jnp.float32)
    T = sk.shape[0]
    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    sd = jnp.full((N_JOINTS,), 1.0, jnp.float32) * p.jitter_mm
    sd = sd.at[jnp.array(HAND_JOINTS + ELBOW_JOINTS)].set(p.hand_jitter_mm)
    noisy = sk + jax.random.normal(k1, sk.shape) * sd[None, :, None]
    jump = jax.random.normal(k2, sk.shape)
    jump = jump / jnp.maximum(_norm(jump), 1e-6) * p.outlier_mm
    is_out = jax.random.uniform(k3, (T, N_JOINTS)) < p.p_outlier
    noisy = noisy + jnp.where(is_out[..., None], jump, 0.0)
    dropped = jax.random.uniform(k4, (T,)) < p.p_dropout
    del k5
    if latency_frames > 0:
        L = int(latency_frames)
        noisy = jnp.concatenate([jnp.repeat(noisy[:1], L, axis=0), noisy[:-L]], axis=0)
        dropped = jnp.concatenate([jnp.zeros((L,), bool), dropped[:-L]])
    valid = ~dropped

    def body(st, inp):
        x, v = inp
        st, y = holt_step(p, st, x, v)
        return st, y

    _, filt = jax.lax.scan(body, holt_init(noisy[0]), (noisy, valid))
    conf = jnp.where(valid[:, None], 1.0, 0.0) * jnp.ones((T, N_JOINTS), jnp.float32)
    return filt, conf
