"""Tests of the assistive avateering agent (jaxtele.arbitration, seed 1 §III–IV, Figs. 1–4).

References independent of the kernels under test:

* MuJoCo C: end-effector positions (``mj_kinematics``) of the shipped Darwin model, ray casts
  (``mj_ray``) against a box geom;
* SciPy ``least_squares`` on MuJoCo FK for the scenario poses (not our DLS);
* hand-built geometry of the seed's figures: the plank of the study scene (16 x 11.6 x 2.4 cm on
  the crate in front of Darwin), face planes written out as numbers, contact = pad on the face;
* brute-force 1-D search over θ1 with MuJoCo FK for the 2-DOF (CCD) optimum.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.optimize import least_squares

import jaxtele as jt
import jaxtele.arbitration as ar
from jaxtele.errors import ShapeError, UnknownNameError
from jaxtele.retarget import gestures

DT = 1.0 / 30.0
PLANK_CENTER = np.array([0.16, 0.0, -0.11])
PLANK_SIZE = np.array([0.16, 0.116, 0.024])
# right side face: plane y = -0.058, outward normal -y, x in [0.08, 0.24], z in [-0.122, -0.098]
FACE_Y = 0.058
X_MIN, X_MAX = 0.08, 0.24


_ray = jax.jit(ar.ray_faces, static_argnames="soft")


def faces(dtype=None):
    c = jnp.asarray(PLANK_CENTER, dtype)
    return ar.plank_faces(c, jnp.zeros((), c.dtype), jnp.asarray(PLANK_SIZE, c.dtype))


@functools.lru_cache(maxsize=1)
def _mj():
    m = mujoco.MjModel.from_xml_path(str(jt.model_path("darwin")))
    return m, mujoco.MjData(m)


_JOINTS = (("j_shoulder_r", "j_high_arm_r", "j_low_arm_r"), ("j_shoulder_l", "j_high_arm_l",
                                                             "j_low_arm_l"))


def mj_ee(q):
    """MuJoCo ee_r / ee_l positions (2, 3) for arm angles q (2, 3)."""
    m, d = _mj()
    q = np.asarray(q, float)
    for a in range(2):
        for j in range(3):
            d.qpos[m.joint(_JOINTS[a][j]).qposadr[0]] = q[a, j]
    mujoco.mj_kinematics(m, d)
    return np.stack([d.site("ee_r").xpos.copy(), d.site("ee_l").xpos.copy()])


def mj_ik(target_r, seed=(0.6, 0.0, 0.6)):
    """Right-arm angles reaching target_r (SciPy on MuJoCo FK); left arm = mirror image."""
    def res(q3):
        return mj_ee(np.stack([q3, q3]))[0] - target_r
    sol = least_squares(res, np.asarray(seed, float), bounds=([-3.1, -0.8, -0.3], [3.1, 1.6, 2.2]),
                        xtol=1e-12, ftol=1e-12)
    assert np.linalg.norm(res(sol.x)) < 1e-6
    return sol.x


def mj_ee_velocity(q, qdot):
    """MuJoCo J(q) q̇ of the right pad (mj_jacSite), (3,)."""
    m, d = _mj()
    mj_ee(q)
    mujoco.mj_comPos(m, d)
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site("ee_r").id)
    cols = [m.joint(j).dofadr[0] for j in _JOINTS[0]]
    return jacp[:, cols] @ np.asarray(qdot, float)[0]


def contact_oracle(q):
    """Pad touches the side face: ee within 1 mm of / through the plane and inside the face."""
    p = mj_ee(q)
    c = np.zeros(2)
    for a, sgn in ((0, -1.0), (1, 1.0)):
        inside = sgn * p[a, 1] <= FACE_Y + 1e-3
        on_face = (X_MIN <= p[a, 0] <= X_MAX) and abs(p[a, 2] - PLANK_CENTER[2]) <= 0.012 + 0.025
        c[a] = float(inside and on_face)
    return c


@functools.lru_cache(maxsize=None)
def _traced_step(soft=False, mirror=False):
    # one compiled program for all five techniques (traced technique index): keeps the suite fast
    return jax.jit(lambda P, k, s, o: ar.agent_step_traced(P, k, s, o, soft=soft, mirror=mirror))


def stepper(technique, soft=False, mirror=False):
    f = _traced_step(soft, mirror)
    k = jnp.asarray(ar.technique_id(technique), jnp.int32)
    return lambda P, s, o: f(P, k, s, o)


def closed_loop(technique, q_user_seq, params=None, mirror=False, contact=True, lean=None,
                valid=None, q0=None):
    """Run the agent with a perfect one-tick-latency position servo (q_robot = last q_cmd)."""
    P = ar.default_agent_params() if params is None else params
    step = stepper(technique, mirror=mirror)
    q_robot = np.asarray(q_user_seq[0] if q0 is None else q0, np.float32)
    s = ar.init_agent_state(jnp.asarray(q_robot))
    fs = faces()
    qs, infos = [], []
    for k, qu in enumerate(q_user_seq):
        c = contact_oracle(q_robot) if contact else np.zeros(2)
        obs = ar.make_obs(jnp.asarray(qu, jnp.float32), jnp.asarray(q_robot), fs, contact=c,
                          valid=True if valid is None else valid[k], dt=DT,
                          lean_rad=0.0 if lean is None else lean[k])
        s, qc, info = step(P, s, obs)
        q_robot = np.asarray(qc)
        qs.append(q_robot)
        infos.append(jax.tree.map(np.asarray, info))
    return np.stack(qs), infos, s


def both(q3):
    return np.stack([q3, q3])


# grasp pose: right pad centre on the right side face at the plank's mid-depth/height
Q_GRASP = None


def q_grasp():
    global Q_GRASP
    if Q_GRASP is None:
        Q_GRASP = mj_ik(np.array([0.16, -FACE_Y, -0.11]))
    return Q_GRASP


# --------------------------------------------------------------------------- names, geometry


def test_public_names_and_technique_ids():
    assert ar.TECHNIQUES == ("FREE", "NO_DOF", "NO_DOF_JIT", "ONE_DOF", "TWO_DOF")
    assert [ar.technique_id(n) for n in ar.TECHNIQUES] == [0, 1, 2, 3, 4]
    assert ar.technique_id("two_dof") == 4
    with pytest.raises(UnknownNameError, match="THREE_DOF"):
        ar.technique_id("THREE_DOF")
    with pytest.raises(UnknownNameError):
        ar.default_agent_params(radius=0.1)
    for name in ("agent_step", "AgentParams", "AgentState", "Obs", "plank_faces", "TECHNIQUES",
                 "technique_id", "default_agent_params", "init_agent_state"):
        assert hasattr(jt, name), name
    with pytest.raises(ShapeError):
        ar.init_agent_state(np.zeros((3, 2)))


def test_plank_faces_match_hand_geometry():
    f = faces()
    np.testing.assert_allclose(f.center, [[0.16, -0.058, -0.11], [0.16, 0.058, -0.11]], atol=1e-7)
    np.testing.assert_allclose(f.normal, [[0, -1, 0], [0, 1, 0]], atol=1e-7)
    np.testing.assert_allclose(f.half, [[0.08, 0.012], [0.08, 0.012]], atol=1e-7)
    np.testing.assert_allclose(np.cross(f.u, f.v), f.normal, atol=1e-7)
    # yawed box: face centres rotate with the box
    f2 = ar.plank_faces(jnp.array([0.1, 0.0, 0.0]), jnp.array(np.pi / 2), jnp.array([0.2, 0.1, 0.05]),
                        which="all")
    assert f2.center.shape == (6, 3)
    np.testing.assert_allclose(f2.center[0], [0.1 + 0.05, 0.0, 0.0], atol=1e-6)  # -y_box = +x_world
    np.testing.assert_allclose(f2.normal[0], [1.0, 0.0, 0.0], atol=1e-6)


def test_ray_hits_match_mujoco_mj_ray(x64):
    """True hits: our ray/face intersection equals mj_ray against a box geom of the same size."""
    size = np.array([0.16, 0.116, 0.024])
    center = np.array([0.16, 0.02, -0.11])
    yaw = 0.3
    xml = f"""<mujoco><compiler angle="radian"/><worldbody><body pos="{center[0]} {center[1]} {center[2]}"
        euler="0 0 {yaw}"><geom type="box" size="{size[0]/2} {size[1]/2} {size[2]/2}"/></body>
        </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    f = ar.plank_faces(jnp.asarray(center), jnp.asarray(yaw), jnp.asarray(size), which="all")
    P = ar.default_agent_params(goal_inset_m=0.0, ray_margin_m=1e-9, ray_max_cos=-1e-3,
                                front_margin_m=0.0, ray_length_m=1.0)
    rng = np.random.default_rng(0)
    n_hit = 0
    for _ in range(60):
        o = center + rng.uniform(-0.3, 0.3, 3)
        aim = center + rng.uniform(-0.5, 0.5, 3) * size
        dvec = aim - o
        geomid = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(m, d, o, dvec / np.linalg.norm(dvec), None, 1, -1, geomid)
        h = _ray(jnp.asarray(o), jnp.asarray(dvec), f, P)
        if dist < 0:
            continue
        n_hit += 1
        assert float(h.hit) == 1.0
        np.testing.assert_allclose(float(h.t), dist, atol=1e-9)
        np.testing.assert_allclose(np.asarray(h.point), o + dist * dvec / np.linalg.norm(dvec),
                                   atol=1e-9)
    assert n_hit > 30


def test_arm_kinematics_and_camera_match_mujoco(x64):
    """The agent's fused two-arm FK / Jacobian / camera ray equal MuJoCo C (mj_kinematics,
    mj_jacSite, camera frames)."""
    from jaxtele.arbitration import _arms

    m, d = _mj()
    rng = np.random.default_rng(5)
    f = jax.jit(_arms.arms_fk_jacobian)
    for _ in range(10):
        q = rng.uniform([-2.0, -0.8, -0.3], [2.0, 1.6, 2.2], (2, 3))
        p, R, J = f(jnp.asarray(q))
        np.testing.assert_allclose(p, mj_ee(q), atol=1e-12)
        mujoco.mj_forward(m, d)
        for a, side in enumerate(("r", "l")):
            sid = m.site(f"ee_{side}").id
            jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            cols = [m.joint(j).dofadr[0] for j in _JOINTS[a]]
            np.testing.assert_allclose(J[a], np.concatenate([jp[:, cols], jr[:, cols]]),
                                       atol=1e-12)
            np.testing.assert_allclose(R[a], d.site_xmat[sid].reshape(3, 3), atol=1e-12)
        o, dirs = _arms.camera_rays(p, R)
        for a, side in enumerate(("r", "l")):
            cam = d.camera(f"eye_{side}")
            np.testing.assert_allclose(o[a], cam.xpos, atol=1e-12)
            np.testing.assert_allclose(dirs[a], -cam.xmat.reshape(3, 3)[:, 2], atol=1e-12)


def test_grazing_ray_acquires_the_closest_face_point(x64):
    """A forearm ray parallel to the side face, 1 cm outside it: the seed's 'or the closest point'."""
    P = ar.default_agent_params()
    o = np.array([0.05, -0.068, -0.11])
    h = _ray(jnp.asarray(o), jnp.array([1.0, 0.0, 0.0]), faces(jnp.float64), P)
    assert float(h.hit) == 1.0
    np.testing.assert_allclose(float(h.dist), 0.01, atol=1e-9)
    assert abs(float(h.point[1]) + FACE_Y) < 1e-12           # on the face plane
    assert X_MIN + 0.01 - 1e-9 <= float(h.point[0]) <= X_MIN + 0.02  # nearest part, inset 1 cm
    far = _ray(jnp.array([0.05, -0.12, -0.11]), jnp.array([1.0, 0.0, 0.0]),
                       faces(jnp.float64), P)
    assert float(far.hit) == 0.0                              # 6.2 cm away: beyond the margin


# --------------------------------------------------------------------------- Fig. 1 / Fig. 2


def _single_tick(technique, q_prev, q_now, params=None, goal_state=None):
    """One tick from a state whose previous robot angles are q_prev (sets the ee velocity)."""
    P = ar.default_agent_params() if params is None else params
    s = ar.init_agent_state(jnp.asarray(q_prev, jnp.float32))
    if goal_state is not None:
        s = goal_state._replace(q_robot_prev=jnp.asarray(q_prev, jnp.float32),
                                q_cmd=jnp.asarray(q_prev, jnp.float32))
    obs = ar.make_obs(jnp.asarray(q_now, jnp.float32), jnp.asarray(q_now, jnp.float32), faces())
    return stepper(technique)(P, s, obs)


def test_fig1_behind_plane_z_no_activation_then_inside_activates():
    """Fig. 1: goal acquired while the hand is still in front of the plank's near face (behind
    plane Z) -> no activation; the next tick the hand is beside the face -> activation, and from
    the following tick the agent drives the arm to the acquired goal."""
    qa = mj_ik(np.array([0.065, -0.066, -0.11]), seed=q_grasp())   # x < X_MIN - 1 cm margin
    qb = mj_ik(np.array([0.095, -0.066, -0.11]), seed=q_grasp())   # beside the face
    for q, x in ((qa, 0.065), (qb, 0.095)):
        assert abs(mj_ee(both(q))[0, 0] - x) < 1e-6
    seq = [both(qa)] * 3 + [both(qb)] * 12
    qs, infos, _ = closed_loop("NO_DOF", seq, contact=False)
    assert infos[0]["has_goal"][0] == 1.0                 # ray acquired a goal on the face
    assert abs(infos[0]["goal"][0][1] + FACE_Y) < 1e-6
    assert [i["locality"][0] for i in infos[:3]] == [0.0, 0.0, 0.0]
    assert [i["active"][0] for i in infos[:3]] == [0.0, 0.0, 0.0]
    # tick 3: the user moved, the robot (one tick of servo latency) is still behind plane Z
    np.testing.assert_allclose(qs[:5, 0], np.stack([qa, qa, qa, qb, qb]), atol=1e-6)
    assert infos[3]["locality"][0] == 0.0
    # tick 4: the end effector is beside the face: locality met, the agent activates ...
    assert infos[4]["locality"][0] == 1.0 and infos[4]["active"][0] == 1.0
    # ... and takes control at the next time-step, moving the arm to the last-acquired goal
    assert np.abs(qs[5, 0] - qb).max() > 1e-3
    goal = infos[4]["goal"][0]
    d_user = np.linalg.norm(mj_ee(both(qb))[0] - goal)
    d_end = np.linalg.norm(mj_ee(qs[-1])[0] - (goal - ar.default_agent_params().squeeze_m
                                               * np.array([0.0, -1.0, 0.0])))
    assert d_end < 2e-3 < d_user
    # discreetness metrics, recomputed independently
    q_robot = np.concatenate([np.stack([both(qa)]), qs[:-1]])
    for k in (2, 5, 9):
        dev = np.linalg.norm(mj_ee(q_robot[k]) - mj_ee(seq[k]), axis=1)
        np.testing.assert_allclose(infos[k]["path_dev_m"], dev, atol=2e-5)
    qdot = np.diff(np.concatenate([q_robot[:1], qs]), axis=0) / DT
    jump5 = np.linalg.norm(qdot[5, 0] - qdot[4, 0])           # authority 0 -> 1 at tick 5
    np.testing.assert_allclose(infos[5]["qdot_jump_rad_s"][0], jump5, rtol=1e-3)
    assert infos[6]["qdot_jump_rad_s"][0] == 0.0               # no authority change
    auth = np.array([i["authority"][0] for i in infos])
    np.testing.assert_allclose(infos[-1]["agent_time_s"][0], auth.sum() * DT, rtol=1e-5)


def test_no_dof_ik_budget_falls_back_to_user_input(q_near):
    """No IK convergence within the iteration budget: the agent does not take over."""
    P = ar.default_agent_params()
    q = both(q_near)
    assert float(_single_tick("NO_DOF", q, q, P)[2]["active"][0]) == 1.0
    for P_bad in (P._replace(ik_budget_iters=jnp.float32(0.0)),      # no iteration allowed
                  P._replace(ik_damping_m=jnp.float32(1.0))):          # too damped to converge
        s, qc, info = _single_tick("NO_DOF", q, q, P_bad)
        assert float(info["active"][0]) == 0.0 and float(info["locality"][0]) == 1.0
        obs = ar.make_obs(jnp.asarray(q, jnp.float32), qc, faces())
        _, qc2, _ = stepper("NO_DOF")(P_bad, s, obs)
        np.testing.assert_allclose(qc2, q, atol=1e-6)          # user input is used
    # the error after k iterations (reported for the budget) is the MuJoCo distance at k = 0
    s, _, info = _single_tick("NO_DOF", q, q, P._replace(ik_budget_iters=jnp.float32(0.0)))
    target = np.asarray(info["goal"][0]) + float(P.squeeze_m) * np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(info["ik_err_m"][0], np.linalg.norm(mj_ee(q)[0] - target),
                               atol=2e-5)


def _jit_pair(v_dir, speed, q_at):
    """(q_prev, q_now) with the ee at FK(q_at) moving at v = speed * v_dir (one tick apart)."""
    p_now = mj_ee(both(q_at))[0]
    p_prev = p_now - np.asarray(v_dir) / np.linalg.norm(v_dir) * speed * DT
    return both(mj_ik(p_prev, seed=q_at)), both(q_at)


@pytest.fixture(scope="module")
def q_near():
    # hand 2.5 cm outside the right side face, mid plank, inside the locality
    return mj_ik(np.array([0.15, -FACE_Y - 0.025, -0.11]), seed=q_grasp())


def test_fig2_jit_activation_needs_angle_and_speed(q_near):
    P = ar.default_agent_params()
    normal_in = np.array([0.0, 1.0, 0.0])                    # toward the face (-n)
    cases = {
        "fast_normal": (normal_in, 0.30, 1.0),
        "oblique": (np.array([np.sin(1.0), np.cos(1.0), 0.0]), 0.30, 0.0),  # 57° from the normal
        "slow": (normal_in, 0.01, 0.0),                        # below the speed / field threshold
        "away": (-normal_in, 0.30, 0.0),
    }
    for name, (vdir, speed, expect) in cases.items():
        q_prev, q_now = _jit_pair(vdir, speed, q_near)
        # independent velocity J(q) q̇ (MuJoCo mj_jacSite) and its angle to the normal
        q_now, q_prev = q_now.astype(np.float32), q_prev.astype(np.float32)
        v = mj_ee_velocity(q_now, (q_now.astype(float) - q_prev) / DT)
        ang = np.arccos(np.clip(v @ normal_in / np.linalg.norm(v), -1, 1))
        s, qc, info = _single_tick("NO_DOF_JIT", q_prev, q_now, P)
        assert info["locality"][0] == 1.0, name
        np.testing.assert_allclose(float(info["approach_angle_rad"][0]), ang, atol=2e-3)
        np.testing.assert_allclose(float(info["speed_m_s"][0]), np.linalg.norm(v), rtol=2e-3)
        assert float(info["active"][0]) == expect, name
        # plain NO_DOF activates on locality alone
        assert float(_single_tick("NO_DOF", q_prev, q_now, P)[2]["active"][0]) == 1.0
        if expect:
            # the agent takes control at the next time-step
            obs = ar.make_obs(jnp.asarray(q_now, jnp.float32), qc, faces())
            _, qc2, info2 = stepper("NO_DOF_JIT")(P, s, obs)
            assert np.abs(np.asarray(qc2)[0] - q_now[0]).max() > 1e-3
            assert float(info2["authority"][0]) == 1.0
            np.testing.assert_allclose(qc, q_now, atol=1e-6)   # activation tick: still the user


def test_fig2_field_grows_with_distance(x64):
    """Slow approaches activate near the surface, not far from it (the field shrinks near it)."""
    P = ar.default_agent_params()
    n = jnp.array([0.0, -1.0, 0.0])
    c = jnp.array([0.16, -FACE_Y, -0.11])
    v = jnp.array([0.0, 0.08, 0.0])                           # 8 cm/s straight in
    near = ar.jit_gate(c + jnp.array([0.0, -0.01, 0.0]), v, c, n, P)
    far = ar.jit_gate(c + jnp.array([0.0, -0.05, 0.0]), v, c, n, P)
    # closed form: required speed = base + growth * d = 0.05 + 1.5 d
    assert float(near) == 1.0 and 0.05 + 1.5 * 0.01 < 0.08
    assert float(far) == 0.0 and 0.05 + 1.5 * 0.05 > 0.08
    np.testing.assert_allclose(ar.jit_field(c + jnp.array([0.0, -0.05, 0.0]), c, n, P),
                               [0.0, 0.125, 0.0], atol=1e-12)


# --------------------------------------------------------------------------- 1-DOF, 2-DOF


def test_one_dof_user_keeps_roll_and_roll_away_deactivates(q_near):
    qn = q_near
    ramp = [qn + np.array([0.0, 0.0, 0.0])] * 8
    roll_away = [qn + np.array([0.0, 0.06 * k, 0.0]) for k in range(1, 16)]
    after = [roll_away[-1]] * 70
    seq = [both(q) for q in ramp + roll_away + after]
    qs, infos, _ = closed_loop("ONE_DOF", seq, contact=False)
    act = np.array([i["active"][0] for i in infos])
    assert act[0] == 1.0
    on = np.nonzero(act)[0]
    # while active the command's roll is the user's roll, pitch and elbow are the agent's
    for k in on[1:]:
        assert abs(qs[k, 0, 1] - seq[k][0, 1]) < 1e-6
    assert np.abs(qs[on[-1], 0, [0, 2]] - seq[on[-1]][0, [0, 2]]).max() > 1e-3
    # rolling outward leaves the locality: the agent deactivates before any contact
    k_off = on[-1] + 1
    assert k_off < len(ramp) + len(roll_away)
    assert infos[k_off]["locality"][0] == 0.0 and act[k_off:].max() == 0.0
    # ... and the arm recalibrates to user space (rate-limited blend, 1 / recal_rate = 2 s)
    auth = np.array([i["authority"][0] for i in infos])
    assert 0.0 < auth[k_off + 5] < 1.0
    np.testing.assert_allclose(qs[-1, 0], seq[-1][0], atol=1e-5)


def test_two_dof_converges_in_plane_while_user_holds_roll_and_elbow():
    """2-DOF: the goal is acquired and frozen at activation; the user then holds θ3, θ5 that reach
    it (the object plane constrains the lateral coordinate) with the pitch off; the agent's
    frame-by-frame CCD brings θ1, hence the pad, onto the goal within N frames."""
    P = ar.default_agent_params()
    q_a = mj_ik(np.array([0.12, -FACE_Y - 0.012, -0.10]), seed=q_grasp())
    _, info0, _ = closed_loop("TWO_DOF", [both(q_a)], P, contact=False)
    assert info0[0]["active"][0] == 1.0
    goal = info0[0]["goal"][0]
    target = goal + P.squeeze_m * np.array([0.0, 1.0, 0.0])    # pushed into the face
    q_star = mj_ik(target, seed=q_a)                           # SciPy on MuJoCo FK
    q_user = np.array([q_a[0], q_star[1], q_star[2]])          # user: roll/elbow right, pitch off
    assert abs(q_user[0] - q_star[0]) > 0.05
    seq = [both(q_a)] + [both(q_user)] * 30
    qs, infos, _ = closed_loop("TWO_DOF", seq, P, contact=False)
    assert min(i["active"][0] for i in infos) == 1.0
    np.testing.assert_allclose(infos[-1]["goal"][0], goal, atol=1e-7)   # frozen goal
    # θ3, θ5 are the user's on every tick after the first; only θ1 is the agent's
    np.testing.assert_allclose(qs[1:, 0, 1:], np.broadcast_to(q_user[1:], (30, 2)), atol=1e-6)
    # within N = 10 frames θ1 reaches the MuJoCo/SciPy solution and the pad the goal
    k_conv = next(k for k in range(31) if abs(qs[k, 0, 0] - q_star[0]) < 2e-3)
    assert k_conv <= 10
    np.testing.assert_allclose(qs[-1, 0, 0], q_star[0], atol=1e-3)
    assert np.linalg.norm(mj_ee(qs[-1])[0] - target) < 1e-3


# --------------------------------------------------------------------------- Axiom 4: lock, release


def _grasp_then_transport(technique="NO_DOF"):
    P = ar.default_agent_params()
    qg = q_grasp()
    q_out = mj_ik(np.array([0.15, -FACE_Y - 0.02, -0.11]), seed=qg)
    approach = [q_out] * 25
    rng = np.random.default_rng(3)
    lift = [q_out + np.array([0.008 * k, 0.0, 0.0]) for k in range(1, 31)]
    # inadvertent drift: the user's arms open and wander during the transport
    drift = [lift[-1] + np.array([0.0, 0.1 * np.sin(0.2 * k) + 0.08, 0.05 * np.sin(0.3 * k)])
             + rng.normal(0, 0.01, 3) for k in range(40)]
    seq_r = approach + lift + drift
    seq = [both(q) for q in seq_r]
    lean = [0.0] * (len(approach) + len(lift)) + [0.3] * len(drift)   # walking while carrying
    return P, seq, lean


def test_grasp_lock_holds_through_transport_with_drift_and_releases_on_gesture():
    P, seq, lean = _grasp_then_transport()
    # 1. a one-arm spread is not the release gesture
    n0 = len(seq)
    one_arm = [np.array([seq[-1][0] + [0, 1.0, 0], seq[-1][1]]) for _ in range(15)]
    # 2. both arms flung wide for 0.5 s: release
    spread = [both(seq[-1][0] + [0.0, 1.1, -0.3])] * 75
    full = seq + one_arm + spread
    lean_full = lean + [0.0] * (len(one_arm) + len(spread))
    qs, infos, _ = closed_loop("NO_DOF", full, P, lean=lean_full)
    locked = np.array([i["locked"] for i in infos])
    k_lock = int(np.argmax(locked > 0))
    assert locked[k_lock] == 1.0 and k_lock < 25
    # locked from the grasp through lift, drift and the one-arm spread
    assert locked[k_lock:n0 + len(one_arm)].min() == 1.0
    released = np.array([i["released"] for i in infos])
    assert released[:n0 + len(one_arm)].max() == 0.0
    # the pads stay on their grasp points on the plank despite the user's drift: the pad-to-pad
    # vector (the squeeze) is held while the pair moves with the user's common-mode motion
    k0 = 25                                                    # lift starts
    ee = np.stack([mj_ee(q) for q in qs[k0:n0 + len(one_arm)]])
    sep = ee[:, 1] - ee[:, 0]
    width = 2.0 * (FACE_Y - float(P.squeeze_m))
    dev = np.linalg.norm(sep - np.array([0.0, width, 0.0]), axis=1)
    # joint-space interpolation transients when the target jumps (one-arm spread): < 4.5 mm
    assert dev.max() < 4.5e-3 and np.median(dev) < 5e-4
    ee_user = np.stack([mj_ee(q) for q in full[k0:n0]])
    sep_user = ee_user[:, 1, 1] - ee_user[:, 0, 1]
    assert np.abs(sep_user - width).max() > 0.03               # the user's hands opened > 3 cm
    # the lift (common mode) is carried: both pads rose with the user's hands
    rise = mj_ee(qs[n0 - 1])[:, 2] - mj_ee(qs[k0])[:, 2]
    assert rise.min() > 0.02
    # walking gesture while carrying
    assert infos[n0 - 1]["base_cmd"][0] > 0.0
    # release after the hold time (0.3 s = 9 ticks) of the two-arm gesture
    k_rel = int(np.argmax(released > 0))
    assert n0 + len(one_arm) + 8 <= k_rel <= n0 + len(one_arm) + 10
    assert locked[k_rel:].max() == 0.0
    # recalibration back to user space: linear authority decay at recal_rate_1_s (Fig. 4)
    auth = np.array([i["authority"][0] for i in infos])
    k = k_rel + 1
    np.testing.assert_allclose(auth[k + 10] - auth[k + 20], 10 * DT * 0.5, atol=1e-5)
    np.testing.assert_allclose(qs[-1], full[-1], atol=1e-5)


# --------------------------------------------------------------------------- bad input


def test_tracking_lost_holds_last_command_and_counts():
    qn = mj_ik(np.array([0.15, -FACE_Y - 0.025, -0.11]), seed=q_grasp())
    nan = np.full((2, 3), np.nan)
    seq = [both(qn)] * 3 + [nan] * 4 + [both(qn)] * 3
    valid = [True] * 3 + [True, False, False, True] + [False] + [True] * 2
    qs, infos, s = closed_loop("NO_DOF", seq, valid=valid, contact=False)
    assert np.all(np.isfinite(qs))
    held = [bool(i["held"]) for i in infos]
    assert held == [False] * 3 + [True] * 5 + [False] * 2
    assert int(s.held_frames) == 5
    for k in range(3, 8):
        np.testing.assert_array_equal(qs[k], qs[2])
    # NaN robot measurement or faces: never a NaN command
    P = ar.default_agent_params()
    st = ar.init_agent_state(jnp.zeros((2, 3)))
    f = faces()
    bad = ar.Obs(jnp.zeros((2, 3)), jnp.full((2, 3), jnp.nan), jnp.array(True),
                 f._replace(center=f.center.at[0, 0].set(jnp.inf)), jnp.zeros(2), jnp.array(0.0),
                 jnp.array(jnp.nan), jnp.array(0.0))
    s2, q, info = stepper("NO_DOF_JIT")(P, st, bad)
    assert np.all(np.isfinite(np.asarray(q))) and bool(info["held"])
    assert all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree.leaves(s2))


# --------------------------------------------------------------------------- soft vs hard, grads


def random_sequences(key, n_seq, T):
    """Random observation sequences around the plank (user reaches, contacts, dropouts, lean)."""
    qg = jnp.asarray(q_grasp(), jnp.float32)
    k1, k2, k3, k4, k5, k6 = jax.random.split(key, 6)
    start = qg[None, None, :] + jax.random.uniform(k1, (n_seq, 1, 3), minval=-0.3, maxval=0.3)
    drift = jnp.cumsum(jax.random.normal(k2, (n_seq, T, 1, 3)) * 0.03, axis=1)
    q_user = start[:, None] + drift + jnp.zeros((1, 1, 2, 3))
    q_user = q_user.at[:, :, 1].add(jax.random.normal(k3, (n_seq, T, 3)) * 0.02)
    spread = (jnp.arange(T) > T - 12)[None, :, None] & (jax.random.uniform(k6, (n_seq, 1, 1)) < 0.5)
    q_user = q_user.at[:, :, :, 1].add(jnp.where(spread, 1.2, 0.0))
    q_robot = jnp.concatenate([q_user[:, :1], q_user[:, :-1]], axis=1)  # one tick behind
    contact = (jax.random.uniform(k4, (n_seq, T, 2)) < 0.3).astype(jnp.float32)
    valid = jax.random.uniform(k5, (n_seq, T)) > 0.05
    lean = jax.random.uniform(k5, (n_seq, T), minval=-0.4, maxval=0.4)
    f = faces()
    fb = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_seq, T) + x.shape), f)
    dt = jnp.full((n_seq, T), DT)
    return ar.Obs(q_user, q_robot, valid, fb, contact, dt, lean, -2.5 * lean)


@functools.lru_cache(maxsize=None)
def batched_rollout(soft):
    """jit(vmap(rollout)) over params, technique index and observation sequences."""
    def run(P, k, obs_seq):
        s0 = ar.init_agent_state(obs_seq.q_robot[0])
        _, qs, info = ar.rollout(P, k, s0, obs_seq, soft=soft)
        return qs, info["base_cmd"], info["authority"]
    return jax.jit(jax.vmap(run, in_axes=(0, 0, 0)))


def test_soft_kernel_tends_to_hard_kernel():
    """As T -> 0 the soft q_cmd equals the hard one on 1000 random observation sequences
    (200 per technique), batched with vmap over params, technique and observations."""
    n = 1000
    obs = random_sequences(jax.random.PRNGKey(7), n, 24)
    P0 = ar.default_agent_params()
    P = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,)), P0)
    P = P._replace(radius_m=jnp.linspace(0.03, 0.08, n))       # vmap over params as well
    k = jnp.arange(n, dtype=jnp.int32) % 5
    q_hard, b_hard, a_hard = batched_rollout(False)(P, k, obs)
    q_soft, b_soft, _ = batched_rollout(True)(ar.scale_temperatures(P, 1e-6), k, obs)
    q_warm, _, _ = batched_rollout(True)(P, k, obs)
    assert np.all(np.isfinite(np.asarray(q_soft)))
    err = np.abs(np.asarray(q_soft) - np.asarray(q_hard)).max(axis=(1, 2, 3))
    # a value within ~1e-6 of a threshold may flip a gate: allow at most 0.5 % of sequences
    assert np.mean(err > 1e-4) <= 0.005, np.sort(err)[-10:]
    np.testing.assert_allclose(np.asarray(b_soft), np.asarray(b_hard), atol=1e-5)
    # at the default temperatures the soft kernel is a different (smooth) function
    assert np.abs(np.asarray(q_warm) - np.asarray(q_hard)).max() > 1e-3
    # the sequences exercise the agents (each assisted technique takes control in many of them)
    auth = np.asarray(a_hard).max(axis=(1, 2))
    k = np.asarray(k)
    assert auth[k == 0].max() == 0.0                           # FREE never assists
    for t in range(1, 5):
        assert np.mean(auth[k == t] > 0) > 0.2, ar.TECHNIQUES[t]
    # FREE: the command is the (clamped) user input or the held last command
    lo, hi = np.array([-np.pi, -0.8, -0.3]), np.array([np.pi, 1.6, 2.2])
    qf, qu, val = np.asarray(q_hard)[k == 0], np.asarray(obs.q_user)[k == 0], np.asarray(
        obs.valid)[k == 0]
    np.testing.assert_allclose(qf[val][:, :], np.clip(qu[val], lo, hi), atol=1e-6)


def test_soft_gate_gradients_match_finite_differences(x64):
    """Small-size gradient check (default run): the soft locality / JIT / acquisition / gesture
    gates, reverse mode vs central finite differences in float64, w.r.t. their AgentParams."""
    P = ar.default_agent_params(jnp.float64)
    f64 = faces(jnp.float64)
    p = jnp.array([0.15, -FACE_Y - 0.02, -0.105])
    v = jnp.array([0.02, 0.09, -0.01])
    o = p - jnp.array([0.054, 0.0, 0.0]) * 0.5
    d = jnp.array([1.0, 0.12, -0.05])
    q_user = jnp.array([[0.6, 0.85, 0.7], [0.6, 0.95, 0.7]])

    def value(P):
        h = ar.ray_faces(o, d, f64, P, soft=True)
        loc = ar.locality(p, h.point, h.center, h.normal, h.u, h.half_u, P, soft=True)
        jit = ar.jit_gate(p, v, h.center, h.normal, P, soft=True)
        rel, base = gestures(q_user, 0.3, -0.5, P, soft=True)
        return h.hit + loc + 2.0 * jit + rel + jnp.sum(base) + jnp.sum(h.point)

    g = jax.jit(jax.grad(value))(P)
    used = ["radius_m", "plane_margin_y_m", "plane_margin_z_m", "front_margin_m", "ray_margin_m",
            "ray_max_cos", "field_base_m_s", "field_growth_1_s", "dot_threshold", "alpha_rad",
            "speed_threshold_m_s", "release_roll_rad", "walk_lean_rad", "walk_gain_m_s_rad",
            "turn_yaw_rad", "turn_gain_1_s", "temp_dist_m", "temp_dot", "temp_angle_rad",
            "temp_speed_m_s"]
    vj = jax.jit(value)
    for name in used:
        x = float(getattr(P, name))
        h = 1e-6 * max(abs(x), 1e-3)
        fd = (float(vj(P._replace(**{name: jnp.float64(x + h)})))
              - float(vj(P._replace(**{name: jnp.float64(x - h)})))) / (2 * h)
        gv = float(getattr(g, name))
        assert np.isfinite(gv) and gv != 0.0, name
        np.testing.assert_allclose(gv, fd, rtol=2e-4, atol=1e-7, err_msg=name)


@pytest.mark.slow
def test_soft_loss_gradients_finite_and_nonzero_for_every_param():
    obs = random_sequences(jax.random.PRNGKey(11), 16, 24)
    P = ar.default_agent_params()

    def run(P, obs_seq):
        s0 = ar.init_agent_state(obs_seq.q_robot[0])
        _, qs, info = ar.rollout(P, jnp.int32(2), s0, obs_seq, soft=True)   # NO_DOF_JIT
        return qs, info["base_cmd"]

    def loss(P):
        qs, base = jax.vmap(run, in_axes=(None, 0))(P, obs)
        target = obs.q_user + 0.05
        return jnp.mean((qs - target) ** 2) + jnp.mean(base ** 2)

    g = jax.jit(jax.grad(loss))(P)
    for name, val in g._asdict().items():
        v = float(val)
        assert np.isfinite(v), name
        assert v != 0.0, name


# --------------------------------------------------------------------------- jit / vmap


@pytest.mark.slow
def test_mirror_mode_left_arm_follows_right_arm():
    qn = q_grasp()
    seq = [np.stack([qn + [0.0, 0.2, 0.0], np.zeros(3)])] * 5
    qs, _, _ = closed_loop("FREE", seq, mirror=True, contact=False)
    np.testing.assert_allclose(qs[-1, 1], qs[-1, 0], atol=1e-7)
    np.testing.assert_allclose(qs[-1, 0], qn + [0.0, 0.2, 0.0], atol=1e-6)


def test_static_technique_matches_traced_and_never_retraces():
    P = ar.default_agent_params()
    qn = jnp.asarray(q_grasp(), jnp.float32)
    q = jnp.stack([qn, qn + 0.05])
    s = ar.init_agent_state(q)
    o = ar.make_obs(q + 0.01, q, faces())
    step = ar.make_agent_step("ONE_DOF")
    s1, q1, i1 = step(P, s, o)
    s2, q2, i2 = step(P._replace(radius_m=jnp.float32(0.03)), s1,
                      o._replace(q_user=o.q_user + 0.01, dt=jnp.float32(0.02)))
    s3, q3, i3 = step(P, s2, o._replace(contact=jnp.ones(2)))
    assert step._cache_size() == 1                            # new values: no retrace
    # the static-technique program and the traced-technique program agree
    t1 = stepper("ONE_DOF")(P, s, o)
    np.testing.assert_allclose(q1, t1[1], atol=1e-6)
    for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(t1[0]), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert float(i1["active"][0]) == 1.0
