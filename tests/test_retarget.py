"""Tests of skeleton retargeting, One-Euro filtering and gestures (jaxtele.retarget).

Independent references: the Darwin MJCF link directions from MuJoCo C (``mj_kinematics``) posed
by known angles (a skeleton is built from them, not from :func:`pose_skeleton`), SciPy's
``lfilter`` for the One-Euro filter's fixed-cut-off limit, closed-form dead-zone / hold maths.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.signal import lfilter

import jaxtele as jt
import jaxtele.retarget as rt
from jaxtele.arbitration import default_agent_params
from jaxtele.errors import RangeError, ShapeError

LO = np.array([-np.pi, -0.8, -0.3])
HI = np.array([np.pi, 1.6, 2.2])

_retarget = jax.jit(rt.retarget)
_pose = jax.jit(rt.pose_skeleton)
_body_pose = jax.jit(rt.body_pose)


def random_q(rng, n):
    # stay away from the limits and from the θ3 = ±90° singularity of the pitch
    return rng.uniform(LO + [2.0, 0.1, 0.1], np.minimum(HI - 0.1, [1.1, 1.3, 2.0]), (n, 2, 3))


def test_nite_joint_set():
    assert len(rt.NITE_JOINTS) == 15
    assert rt.NITE_JOINTS[0] == "head" and rt.NITE_JOINTS[8] == "torso"
    assert rt.NITE_JOINTS[7] == "right_hand" and rt.NITE_JOINTS[14] == "right_foot"
    assert jt.NITE_JOINTS is rt.NITE_JOINTS


def test_synthetic_skeleton_round_trip(rng):
    """pose_skeleton(q) -> retarget -> q for random poses, body sizes, placements, lean, yaw."""
    for q in random_q(rng, 25):
        body = rt.BodyDims(upper_arm_mm=rng.uniform(250, 330), forearm_mm=rng.uniform(230, 300),
                           shoulder_half_width_mm=rng.uniform(150, 210),
                           position_mm=tuple(rng.uniform([-400, -300, 1500], [400, 300, 3500])),
                           lean_rad=rng.uniform(-0.4, 0.4), yaw_rad=rng.uniform(-0.6, 0.6))
        sk = _pose(jnp.asarray(q[0]), jnp.asarray(q[1]), body)
        q_back, ok = _retarget(sk)
        assert bool(ok)
        np.testing.assert_allclose(q_back, q, atol=2e-4)
        lean, yaw, ok2 = _body_pose(sk)
        assert bool(ok2)
        np.testing.assert_allclose([lean, yaw], [body.lean_rad, body.yaw_rad], atol=2e-4)


def _mujoco_arm_dirs(q):
    """Upper-arm and forearm unit directions of the Darwin model (world = body frame) at q."""
    m = mujoco.MjModel.from_xml_path(str(jt.model_path("darwin")))
    d = mujoco.MjData(m)
    names = (("j_shoulder_r", "j_high_arm_r", "j_low_arm_r"), ("j_shoulder_l", "j_high_arm_l",
                                                               "j_low_arm_l"))
    for a in range(2):
        for j in range(3):
            d.qpos[m.joint(names[a][j]).qposadr[0]] = q[a, j]
    mujoco.mj_kinematics(m, d)
    out = []
    for side in ("r", "l"):
        shoulder = d.body(f"{side}_high_arm").xpos
        elbow = d.body(f"{side}_low_arm").xpos
        hand = d.site(f"ee_{side}").xpos
        u = (elbow - shoulder) / np.linalg.norm(elbow - shoulder)
        f = (hand - elbow) / np.linalg.norm(hand - elbow)
        out.append((u, f))
    return out


def test_retarget_recovers_angles_of_a_skeleton_built_from_mujoco(rng):
    """A human skeleton whose limbs point along the MuJoCo Darwin links retargets to those angles."""
    M = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])   # body -> sensor
    for q in random_q(rng, 10):
        dirs = _mujoco_arm_dirs(q)
        sk = np.zeros((15, 3))
        J = {n: i for i, n in enumerate(rt.NITE_JOINTS)}
        neck = np.array([0.0, 0.0, 250.0])
        pts = {"neck": neck, "torso": np.zeros(3), "head": neck + [0, 0, 200],
               "left_shoulder": neck + [0, 170, 0], "right_shoulder": neck + [0, -170, 0],
               "left_hip": [0, 90, -200], "right_hip": [0, -90, -200], "left_knee": [0, 90, -600],
               "right_knee": [0, -90, -600], "left_foot": [0, 90, -1000],
               "right_foot": [0, -90, -1000]}
        for side, (u, f) in zip(("right", "left"), dirs, strict=True):
            e = pts[f"{side}_shoulder"] + 280.0 * u
            pts[f"{side}_elbow"] = e
            pts[f"{side}_hand"] = e + 260.0 * f
        for n, p in pts.items():
            sk[J[n]] = M @ np.asarray(p, float) + [100.0, -50.0, 2500.0]
        q_back, ok = _retarget(jnp.asarray(sk, jnp.float32))
        assert bool(ok)
        np.testing.assert_allclose(q_back, q, atol=1e-3)
        # the synthetic user of pose_skeleton has the same limb directions as the robot
        sk2 = np.asarray(_pose(jnp.asarray(q[0]), jnp.asarray(q[1])))
        for a, side in enumerate(("right", "left")):
            u2 = sk2[J[f"{side}_elbow"]] - sk2[J[f"{side}_shoulder"]]
            np.testing.assert_allclose(M.T @ u2 / np.linalg.norm(u2), dirs[a][0], atol=1e-5)


def test_limits_calibration_and_mirror():
    # beyond the elbow range: clamped
    q = np.array([[0.2, 0.1, -0.8], [0.0, -1.0, 0.5]])   # elbow and roll beyond their ranges
    sk = rt.pose_skeleton(q[0], q[1])
    q_back, ok = _retarget(sk)
    np.testing.assert_allclose(q_back, np.clip(q, LO, HI), atol=2e-4)
    # per-user calibration: a user whose "arms down" pose reads 0.1 rad off
    q_rest = np.array([[0.1, 0.05, 0.2], [0.1, 0.05, 0.2]])
    sk_rest = rt.pose_skeleton(q_rest[0], q_rest[1], rt.BodyDims(lean_rad=0.05, yaw_rad=0.1))
    cal = rt.calibrate(sk_rest)
    q0, _ = rt.retarget(sk_rest, calib=cal)
    np.testing.assert_allclose(q0, np.zeros((2, 3)), atol=2e-4)
    sk_move = rt.pose_skeleton(q_rest[0] + [0.3, 0.2, 0.4], q_rest[1], rt.BodyDims(lean_rad=0.05,
                                                                                  yaw_rad=0.1))
    q1, _ = rt.retarget(sk_move, calib=cal)
    np.testing.assert_allclose(q1[0], [0.3, 0.2, 0.4], atol=2e-4)
    lean, yaw, _ = rt.body_pose(sk_rest, calib=cal)
    np.testing.assert_allclose([lean, yaw], [0.0, 0.0], atol=2e-4)
    # mirror mode: the left arm copies the right arm's angles -> mirror-image pose (y flipped)
    qm = rt.mirror_right_to_left(jnp.asarray([[0.4, 0.3, 0.9], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(qm[1], [0.4, 0.3, 0.9])
    dirs = _mujoco_arm_dirs(np.asarray(qm))
    np.testing.assert_allclose(dirs[1][1], dirs[0][1] * [1, -1, 1], atol=1e-9)
    with pytest.raises(ShapeError):
        rt.retarget(np.zeros((14, 3)))


def test_missing_joints_or_low_confidence_are_invalid_never_nan():
    q = np.array([[0.3, 0.2, 0.5], [0.1, 0.0, 0.2]])
    sk = np.asarray(rt.pose_skeleton(q[0], q[1]))
    conf = np.ones(15)
    J = rt.NITE_JOINTS.index
    cases = []
    bad = sk.copy()
    bad[J("right_elbow")] = np.nan
    cases.append((bad, conf))
    c2 = conf.copy()
    c2[J("left_hand")] = 0.0
    cases.append((sk, c2))
    collapsed = sk.copy()
    collapsed[J("left_shoulder")] = collapsed[J("right_shoulder")]
    cases.append((collapsed, conf))
    for s, c in cases:
        qb, ok = _retarget(jnp.asarray(s, jnp.float32), jnp.asarray(c, jnp.float32))
        assert not bool(ok)
        assert np.all(np.isfinite(np.asarray(qb)))
    # legs are not required (the user may stand behind furniture)
    c3 = conf.copy()
    c3[J("left_knee")] = 0.0
    assert bool(_retarget(jnp.asarray(sk, jnp.float32), jnp.asarray(c3, jnp.float32))[1])
    with pytest.raises(RangeError):
        rt.calibrate(cases[0][0])
    # gradients of the retargeting are finite even for an invalid frame
    g = jax.grad(lambda s: jnp.sum(rt.retarget(s, jnp.asarray(c2, jnp.float32))[0]))(
        jnp.asarray(sk, jnp.float32))
    assert np.all(np.isfinite(np.asarray(g)))


def test_one_euro_fixed_cutoff_equals_first_order_iir(x64):
    """beta = 0: the One-Euro filter is the IIR y_k = y_{k-1} + a (x_k - y_{k-1}) (SciPy lfilter)."""
    rng = np.random.default_rng(1)
    dt = 1.0 / 30.0
    x = np.cumsum(rng.normal(0, 0.05, (200, 3)), axis=0)
    p = rt.one_euro_params(min_cutoff_hz=1.5, beta=0.0)
    step = jax.jit(rt.one_euro_step)
    s = rt.one_euro_init(jnp.zeros(3))
    ys = []
    for xk in x:
        s, y = step(p, s, jnp.asarray(xk), dt)
        ys.append(np.asarray(y))
    a = 1.0 / (1.0 + 1.0 / (2 * np.pi * 1.5 * dt))
    ref = np.stack([lfilter([a], [1.0, -(1.0 - a)], x[1:, i] - x[0, i]) + x[0, i]
                    for i in range(3)], axis=1)
    np.testing.assert_allclose(np.stack(ys)[1:], ref, atol=1e-12)
    # an invalid (NaN / flagged) sample holds the estimate
    s2, y2 = step(p, s, jnp.full(3, jnp.nan), dt)
    np.testing.assert_array_equal(np.asarray(y2), ys[-1])
    s3, y3 = step(p, s, jnp.asarray(x[-1] + 1.0), dt, False)
    np.testing.assert_array_equal(np.asarray(y3), ys[-1])


def test_one_euro_speed_adaptive_cutoff_cuts_lag(x64):
    """On a fast ramp the adaptive filter (beta > 0) lags far less than beta = 0; at rest with
    jitter both smooth alike (the cut-off falls back to min_cutoff)."""
    dt = 1.0 / 30.0
    t = np.arange(90) * dt
    ramp = 2.0 * t                                             # 2 rad/s
    step = jax.jit(rt.one_euro_step)

    def run(beta, sig):
        p = rt.one_euro_params(min_cutoff_hz=1.0, beta=beta)
        s = rt.one_euro_init(jnp.zeros(()))
        out = []
        for v in sig:
            s, y = step(p, s, jnp.asarray(v), dt)
            out.append(float(y))
        return np.array(out)

    lag0 = ramp[-1] - run(0.0, ramp)[-1]
    lag1 = ramp[-1] - run(2.0, ramp)[-1]
    # closed form of the steady-state lag of a first-order filter: v / (2π f_c)
    np.testing.assert_allclose(lag0, 2.0 * (1.0 / (2 * np.pi * 1.0) + 0.0), rtol=0.2)
    assert lag1 < 0.25 * lag0
    jitter = np.random.default_rng(2).normal(0, 0.01, 300)
    assert run(2.0, jitter)[50:].std() < 0.5 * jitter.std()


def test_gestures_release_and_base_command():
    P = default_agent_params()
    g = jax.jit(rt.gestures, static_argnames="soft")
    grasp = jnp.array([[0.6, 0.0, 0.7], [0.6, 0.0, 0.7]])
    spread = grasp.at[:, 1].set(1.0)
    one = grasp.at[0, 1].set(1.2)
    assert float(g(grasp, 0.0, 0.0, P)[0]) == 0.0
    assert float(g(one, 0.0, 0.0, P)[0]) == 0.0                # one arm is not the gesture
    assert float(g(spread, 0.0, 0.0, P)[0]) == 1.0
    # dead zone, gain, limit (closed form)
    for lean, yaw in ((0.1, 0.1), (0.25, -0.4), (-0.3, 0.9), (0.8, 0.0)):
        _, b = g(grasp, lean, yaw, P)
        fwd = np.clip(0.4 * np.sign(lean) * max(abs(lean) - 0.15, 0.0), -0.08, 0.08)
        yr = np.clip(1.2 * np.sign(yaw) * max(abs(yaw) - 0.25, 0.0), -0.6, 0.6)
        np.testing.assert_allclose(np.asarray(b), [fwd, yr], atol=1e-6)
    # the lean and yaw come from the skeleton: a user leaning 0.3 rad forward and turned left
    sk = rt.pose_skeleton(jnp.zeros(3), jnp.zeros(3), rt.BodyDims(lean_rad=0.3, yaw_rad=0.4))
    lean, yaw, ok = rt.body_pose(sk)
    _, b = g(grasp, lean, yaw, P)
    assert float(b[0]) > 0.0 and float(b[1]) > 0.0
    # soft form -> hard as T -> 0, and smooth at the defaults
    from jaxtele.arbitration import scale_temperatures
    Pc = scale_temperatures(P, 1e-6)
    for lean in np.linspace(-0.6, 0.6, 13):
        np.testing.assert_allclose(g(grasp, lean, -lean, Pc, soft=True)[1],
                                   g(grasp, lean, -lean, P)[1], atol=1e-6)
