"""Tests of jaxtele.sim: scenes, MJX vs C MuJoCo, outcomes, Kinect model, users, partners, runners.

References used: C MuJoCo (float64) for the MJX physics and the composed scenes, the kinematics
module's chain built from the *shipped* darwin.xml (not the scene), closed forms (minimum-jerk peak
speed, Holt filter steady states, whole-frame latency), binomial bounds, hand-built trajectories.

Default run: one MJX compile (plank batch of 4, shared by the scripted, agreement and no-retrace
tests); the runners' default backend on a CPU is C MuJoCo, so the full Kinect → retarget → agent
plank pipeline and the handover grid run by default; the MJX handover batch is ``slow``.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from jaxtele.sim import handover as H
from jaxtele.sim import partners as PT
from jaxtele.sim import plank as P
from jaxtele.sim import sensor as S
from jaxtele.sim import trials as TR
from jaxtele.sim import users as U
from jaxtele.sim.scenes import DARWIN_ARM_JOINTS

import jaxtele as jt
from jaxtele.errors import RangeError, ShapeError, UnknownNameError

DUR = 6.0                     # s, every default MJX plank rollout (one compiled kernel)
LIFT_TOLERANCE = 0.004        # m, MJX (float32) vs C (float64) plank position through the lift
SCRIPTS = ("perfect", "miss", "early_open", "knock")

_classify = jax.jit(P.classify, static_argnums=(2,))
_holt_step = jax.jit(S.holt_step)
_observe = jax.jit(S.kinect_observe, static_argnums=(3,))
_intent = jax.jit(U.user_intent, static_argnums=(2, 3))


# ----------------------------------------------------------------------------- scenes


def test_plank_scene_keeps_darwin_model(rng):
    scene = P.plank_scene()
    m = scene.m
    md = mujoco.MjModel.from_xml_path(str(jt.model_path("darwin")))
    for arm in DARWIN_ARM_JOINTS:
        for j in arm:
            np.testing.assert_allclose(m.joint(j).range, md.joint(j).range)
            np.testing.assert_allclose(m.body(m.joint(j).bodyid[0]).mass,
                                       md.body(md.joint(j).bodyid[0]).mass)
    # pad-centre site of the composed scene = the kinematics chain of the shipped model (base at 0)
    chain = jt.load_chain("darwin_right_arm")
    d = mujoco.MjData(m)
    for _ in range(5):
        q = rng.uniform(chain.lower, chain.upper)
        d.qpos[:] = m.qpos0
        d.qpos[scene.arm_qadr[0]] = q
        mujoco.mj_kinematics(m, d)
        with jax.enable_x64(True):
            pos, _ = jt.fk(chain, jnp.asarray(q))
        np.testing.assert_allclose(d.site_xpos[scene.ee_sites[0]], np.asarray(pos), atol=1e-9)
    assert m.body("plank").mass[0] == pytest.approx(0.05)
    assert m.npair == 3


def test_handover_scene_limits_and_grasp_chain(rng):
    sc = H.handover_scene()
    np.testing.assert_allclose(sc.torque_limit, [176, 176, 100, 100, 100, 30, 30])
    np.testing.assert_allclose(np.degrees(sc.vel_limit), [110, 110, 128, 128, 204, 184, 184],
                               atol=1e-6)
    chain = H.grasp_chain()
    d = mujoco.MjData(sc.m)
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, 7)
        d.qpos[sc.arm_qadr] = q
        mujoco.mj_kinematics(sc.m, d)
        with jax.enable_x64(True):
            pos, rot = jt.fk(chain, jnp.asarray(q))
        np.testing.assert_allclose(d.site_xpos[sc.grasp_site], np.asarray(pos), atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[sc.grasp_site].reshape(3, 3), np.asarray(rot),
                                   atol=1e-9)


# ----------------------------------------------------------------------------- outcome rules


def _traj(T, z):
    p = np.tile(np.array(P.PLANK_LAYOUT.plank_pos), (T, 1)).astype(np.float32)
    p[:, 2] = z
    return p


def test_classify_hand_built_trajectories():
    L = P.PLANK_LAYOUT
    z0 = L.plank_pos[2]
    dt = 0.1
    T = 50
    both = np.ones((T, 2), bool)
    none = np.zeros((T, 2), bool)
    # a) lifted at tick 10, carried to y = 0.5 (outside the platform), falls at tick 30
    p = _traj(T, z0)
    p[10:30, 2] = z0 + 0.03
    p[15:, 1] = 0.5
    p[30:, 2] = z0 - 0.2
    c = none.copy()
    c[5:30] = True
    out = _classify(p, c, dt)
    assert int(out.outcome) == P.SUCCESS and bool(out.grasped) and bool(out.transported)
    assert float(out.t_grasp) == pytest.approx(1.1) and float(out.t_end) == pytest.approx(3.1)
    # b) pushed off the crate without a grasp
    p = _traj(T, z0)
    p[20:, 0] = 0.3
    p[22:, 2] = z0 - 0.1
    out = _classify(p, none, dt)
    assert int(out.outcome) == P.KNOCKED_OFF and not bool(out.grasped)
    # c) grasped, lifted, then lost over the platform
    p = _traj(T, z0)
    p[10:20, 2] = z0 + 0.02
    p[20:, 2] = z0 - 0.3
    out = _classify(p, both, dt)
    assert int(out.outcome) == P.DROPPED and float(out.t_end) == pytest.approx(2.1)
    # d) put back on the crate and let go
    p = _traj(T, z0)
    p[10:20, 2] = z0 + 0.02
    c = none.copy()
    c[5:20] = True
    out = _classify(p, c, dt)
    assert int(out.outcome) == P.DROPPED
    # e) nothing happens; also: a lift with one pad only is not a grasp
    c = none.copy()
    c[:, 0] = True
    p = _traj(T, z0 + 0.03)
    out = _classify(p, c, dt)
    assert int(out.outcome) == P.TIMEOUT and not bool(out.grasped)
    assert np.isinf(float(out.t_end))


# ----------------------------------------------------------------------------- Kinect model


def test_holt_filter_constant_and_ramp_closed_forms():
    p = S.sensor_params()
    T = 40
    # constant input: exact after the first frame
    x = jnp.full((T, 1, 3), 100.0)
    st = S.holt_init(x[0])
    ys = []
    for k in range(T):
        st, y = _holt_step(p, st, x[k], True)
        ys.append(y)
    np.testing.assert_allclose(np.asarray(ys[-1]), 100.0, atol=1e-4)
    # ramp of 60 mm/frame (beyond the 50 mm jitter radius): Holt steady state has no lag,
    # trend = v, output = x + prediction * v (then within the 40 mm max-deviation radius)
    v = 60.0
    x = jnp.arange(T, dtype=jnp.float32)[:, None, None] * jnp.asarray([v, 0.0, 0.0])[None, None]
    st = S.holt_init(x[0])
    for k in range(T):
        st, y = _holt_step(p, st, x[k], True)
    np.testing.assert_allclose(np.asarray(st.trend)[0, 0], v, rtol=1e-3)
    np.testing.assert_allclose(np.asarray(y)[0, 0], float(x[-1, 0, 0]) + 0.5 * v, rtol=1e-4)


def test_kinect_latency_is_whole_frames_and_dropouts_binomial():
    T = 2000
    t = jnp.arange(T, dtype=jnp.float32)
    sk = jnp.stack([jnp.stack([jnp.sin(0.01 * t), jnp.cos(0.01 * t), t * 0.0], -1) * 300.0] * 15, 1)
    p = S.sensor_params(jitter_mm=0.0, hand_jitter_mm=0.0, p_dropout=0.0, p_outlier=0.0,
                        smoothing=0.0, correction=0.0, prediction=0.0, jitter_radius_mm=1e-6)
    y, conf = _observe(jax.random.PRNGKey(0), p, sk, 3)
    np.testing.assert_allclose(np.asarray(y[3:]), np.asarray(sk[:-3]), atol=1e-3)
    assert np.all(np.asarray(conf) == 1.0)
    p2 = S.sensor_params(p_dropout=0.2)
    _, conf2 = _observe(jax.random.PRNGKey(1), p2, sk, 0)
    frac = float(np.mean(np.asarray(conf2[:, 0]) == 0.0))
    assert abs(frac - 0.2) < 4 * np.sqrt(0.2 * 0.8 / T)
    # default smoothing reduces the jitter of a still joint
    still = jnp.zeros((T, 15, 3)) + 500.0
    p3 = S.sensor_params(p_dropout=0.0, p_outlier=0.0)
    y3, _ = _observe(jax.random.PRNGKey(2), p3, still, 0)
    assert float(jnp.std(y3[50:, 0, 0])) < 0.7 * 8.0


def test_sensor_params_range_errors():
    with pytest.raises(RangeError):
        S.sensor_params(p_dropout=1.5)
    with pytest.raises(RangeError):
        S.sensor_params(jitter_mm=-1.0)


# ----------------------------------------------------------------------------- users


def _user(**kw):
    base = dict(bias=np.zeros((2, 3)), noise_k=0.0, confidence=1.0, tremor_rad=0.0,
                tremor_hz=10.0, reaction_s=0.2, drift_rad_s=0.0, turn_dir=1.0, aim_sd=0.0)
    base.update(kw)
    return U.UserParams(**{k: jnp.asarray(v, jnp.float32) for k, v in base.items()})


def _batch(*users):
    return jax.tree.map(lambda *x: jnp.stack(x), *users)


def test_user_reach_is_minimum_jerk():
    dt = 0.004
    u = _user()
    q, lean, yaw = _intent(u, jax.random.PRNGKey(0), 3000, dt)
    t = (np.arange(3000) + 1) * dt
    reach = 1.6 - 0.8 * 1.0
    end = int(round((0.2 + reach) / dt)) - 1
    np.testing.assert_allclose(np.asarray(q[end, 0]), P.POSE_PREGRASP, atol=1e-4)
    # closed form: peak speed 1.875 |dq| / T at the midpoint of the reach
    th1 = np.asarray(q[:, 0, 0])
    v = np.diff(th1) / dt
    sel = t[1:] < 0.2 + reach
    k = np.argmax(np.abs(v[sel]))
    dq = P.POSE_PREGRASP[0] - P.POSE_REST[0]
    assert abs(v[sel][k]) == pytest.approx(1.875 * abs(dq) / reach, rel=2e-3)
    assert t[1:][sel][k] == pytest.approx(0.2 + reach / 2, abs=2 * dt)
    assert float(jnp.max(yaw)) == pytest.approx(U.TURN_YAW, rel=1e-3)
    assert float(jnp.max(lean)) == pytest.approx(U.WALK_LEAN, rel=1e-3)


def test_user_drift_opens_the_grasp_at_the_stated_rate():
    dt = 0.032
    u0 = _user()
    u1 = _user(drift_rad_s=0.08)
    k = jax.random.PRNGKey(3)
    q0, _, _ = _intent(u0, k, 400, dt)
    q1, _, _ = _intent(u1, k, 400, dt)
    t = (np.arange(400) + 1) * dt
    c = 1.0
    reach, pause = 1.6 - 0.8 * c, 0.6 - 0.4 * c
    t_lift_end = 0.2 + reach + pause + 0.6 * reach + pause + 0.6 * reach
    i = int(np.searchsorted(t, t_lift_end + 4.0))
    extra = float(q1[i, 0, 1] - q0[i, 0, 1])
    assert extra == pytest.approx(0.08 * (t[i] - t_lift_end), abs=0.08 * 0.5 * 3 * 2.0)
    assert extra > 0.15


def test_per_trial_aim_error_has_the_documented_spread():
    """aim_sd: one offset per trial on every target; over trials its sd is aim_sd (closed form)."""
    dt = 0.032
    u = _user(aim_sd=0.1, confidence=1.0)
    keys = jax.random.split(jax.random.PRNGKey(3), 600)
    q = jax.vmap(lambda k: U.user_intent(u, k, 80, dt)[0])(keys)     # (600, T, 2, 3)
    # noise_k = 0, tremor 0: the pre-grasp pose (hold before the squeeze) = target + aim
    i = int(round((0.2 + 0.8 + 0.1) / dt))
    off = np.asarray(q[:, i, 0, :]) - np.asarray(P.POSE_PREGRASP)
    assert np.std(off, axis=0) == pytest.approx([0.1, 0.1, 0.1], rel=0.12)
    assert np.abs(np.mean(off, axis=0)).max() < 0.02
    # the same offset in the squeeze target of the same trial
    j = int(round((0.2 + 0.8 + 0.2 + 0.48 + 0.05) / dt))
    off2 = np.asarray(q[:, j, 0, :]) - np.asarray(P.POSE_SQUEEZE)
    assert np.corrcoef(off[:, 0], off2[:, 0])[0, 1] > 0.95


def test_populations_differ_in_the_documented_direction():
    ex = U.sample_users(jax.random.PRNGKey(0), 400, "expert")
    nv = U.sample_users(jax.random.PRNGKey(1), 400, "novice")
    assert float(jnp.std(nv.bias)) > 1.4 * float(jnp.std(ex.bias))
    assert float(jnp.min(nv.aim_sd)) > 2 * float(jnp.max(ex.aim_sd))
    assert float(jnp.mean(nv.drift_rad_s)) > 3 * float(jnp.mean(ex.drift_rad_s))
    assert float(jnp.mean(nv.noise_k)) > float(jnp.mean(ex.noise_k))
    assert U.validate_users(ex) == 400


def test_bad_inputs_raise_before_any_compile():
    users = _batch(_user(), _user())
    t0 = time.perf_counter()
    with pytest.raises(UnknownNameError):
        TR.run_plank_trials(jax.random.PRNGKey(0), "BOGUS", None, users, 1)
    with pytest.raises(RangeError):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users._replace(
            noise_k=jnp.asarray([0.1, -0.5])), 1)
    with pytest.raises(RangeError):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users._replace(
            confidence=jnp.asarray([0.1, 1.5])), 1)
    with pytest.raises(RangeError):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users, 0)
    with pytest.raises(ShapeError):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users._replace(
            bias=jnp.zeros((2, 3))), 1)
    with pytest.raises(UnknownNameError):
        U.sample_users(jax.random.PRNGKey(0), 3, "superhuman")
    partners = PT.sample_partners(jax.random.PRNGKey(0), 1)
    with pytest.raises(RangeError):
        TR.run_handover_trials(jax.random.PRNGKey(0), None, partners, speeds=(6,))
    with pytest.raises(UnknownNameError):
        TR.run_handover_trials(jax.random.PRNGKey(0), None, partners, directions=("sideways",))
    with pytest.raises(RangeError):
        TR.run_handover_trials(jax.random.PRNGKey(0), None, partners._replace(
            reach_s=partners.reach_s * 0.0))
    with pytest.raises(UnknownNameError):
        P.scripted_commands("teleport")
    assert time.perf_counter() - t0 < 5.0   # no MJX compile happened


# ----------------------------------------------------------------------------- MJX plank


@pytest.fixture(scope="module")
def scripted():
    qs, cs = zip(*[P.scripted_commands(k, DUR) for k in SCRIPTS], strict=True)
    q0, cmds = np.stack(qs), np.stack(cs)
    logs, out = P.rollout_commands(q0, cmds)
    return q0, cmds, jax.tree.map(np.asarray, logs), jax.tree.map(np.asarray, out)


def test_scripted_trials_give_the_right_outcome_codes(scripted):
    _, _, _, out = scripted
    codes = dict(zip(SCRIPTS, out.outcome.tolist(), strict=True))
    assert codes == {"perfect": P.SUCCESS, "miss": P.TIMEOUT, "early_open": P.DROPPED,
                     "knock": P.KNOCKED_OFF}
    assert out.grasped.tolist() == [True, False, True, False]
    assert bool(out.transported[0])      # the perfect grasp carried it off the crate


def test_mjx_and_c_mujoco_agree_over_grasp_and_lift(scripted):
    q0, cmds, logs, out = scripted
    dt = P.plank_scene().dt_tick
    k_lift = int(2.4 / dt)                # squeeze 0.8-1.4 s, lift 1.4-2.0 s, held to 2.4 s
    for i, kind in enumerate(SCRIPTS):
        lc, oc = P.rollout_commands_c(q0[i], cmds[i])
        assert int(oc.outcome) == int(out.outcome[i]), kind
        assert bool(oc.grasped) == bool(out.grasped[i]), kind
        if kind == "knock":   # an impact and a fall: chaotic, only the outcome must agree
            continue
        err = np.abs(logs.plank_pos[i, :k_lift] - lc.plank_pos[:k_lift]).max()
        assert err < LIFT_TOLERANCE, (kind, err)
        np.testing.assert_allclose(logs.q_arms[i, :k_lift], lc.q_arms[:k_lift], atol=5e-3)
    # and the lift itself is there in both: ~3 cm above rest at 2.4 s
    z_rest = P.PLANK_LAYOUT.plank_pos[2]
    assert logs.plank_pos[0, k_lift, 2] - z_rest > 0.02


def test_second_call_with_new_values_does_not_retrace(scripted):
    q0, cmds, _, _ = scripted
    n = P._rollout_cmds_mjx._cache_size()
    cmds2 = cmds.copy()
    cmds2[1, :, 1] += 0.01
    _, out2 = P.rollout_commands(q0, cmds2)
    jax.block_until_ready(out2.outcome)
    assert P._rollout_cmds_mjx._cache_size() == n


def test_noisier_users_grasp_less_under_free(scripted):
    """FREE (no agent): clean users grasp like the script; biased/noisy users miss."""
    clean = _user(confidence=1.0)
    noisy = _user(confidence=0.0, noise_k=0.3, tremor_rad=0.02,
                  bias=np.array([[0.35, 0.3, -0.3], [0.35, 0.3, -0.3]]))
    users = _batch(clean, noisy)
    res = TR.run_plank_trials(jax.random.PRNGKey(5), "FREE", None, users, tries=2,
                              duration=DUR, sensor=False)
    g = np.asarray(res.grasped)
    assert g.shape == (2, 2)
    assert g[0].sum() == 2 and g[1].sum() < g[0].sum()


def test_c_batch_equals_one_trial_c_runs(scripted):
    """The lockstep C-MuJoCo batch (threads) gives exactly the single-trial C rollouts."""
    from jaxtele.sim.plank_c import rollout_commands_batch_c

    q0, cmds, _, _ = scripted
    lb, ob = rollout_commands_batch_c(q0, cmds, threads=2)
    for i in range(len(SCRIPTS)):
        lc, oc = P.rollout_commands_c(q0[i], cmds[i])
        np.testing.assert_array_equal(lb.plank_pos[i], lc.plank_pos)
        np.testing.assert_array_equal(lb.contact[i], lc.contact)
        assert int(ob.outcome[i]) == int(oc.outcome)


def test_agent_in_the_loop_c_backend_rescues_a_too_open_user():
    """Closed loop on C MuJoCo: a clean user succeeds with and without the agent; a user whose
    pads stay 0.15 rad too open knocks the plank off under FREE, and NO_DOF's arbitration
    closes the pads on the plank (grasp + release) — seed 1's Axiom 1 on a hand-built case."""
    clean = _user(confidence=1.0)
    wide = _user(confidence=1.0, bias=np.array([[0.0, 0.15, 0.0], [0.0, 0.15, 0.0]]))
    users = _batch(clean, wide)
    free = TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users, 1, sensor=False,
                               duration=11.0, backend="c")
    agent = TR.run_plank_trials(jax.random.PRNGKey(0), "NO_DOF", None, users, 1, sensor=False,
                                duration=11.0, backend="c", return_logs=True)
    assert np.asarray(free.outcome).ravel().tolist() == [P.SUCCESS, P.KNOCKED_OFF]
    assert np.asarray(agent.outcome).ravel().tolist() == [P.SUCCESS, P.SUCCESS]
    assert bool(np.all(agent.grasped))
    # the agent moved the wide user's pads: commanded roll 0.15 rad open, measured roll closed
    q_r = np.asarray(agent.logs.q_arms)[1, 0, :, 0, 1]
    t_grasp = float(np.asarray(agent.t_grasp)[1, 0])
    k = int(t_grasp / P.plank_scene().dt_tick)
    assert q_r[k] < P.POSE_SQUEEZE[1] + 0.15 - 0.05   # user: +0.05 rad (open), robot: closed
    # one compiled controller tick for the whole closed-loop run (no per-tick retrace)
    n = TR._agent_tick_batch._cache_size()
    TR.run_plank_trials(jax.random.PRNGKey(1), "NO_DOF", None, users, 1, sensor=False,
                        duration=1.0, backend="c")
    assert TR._agent_tick_batch._cache_size() == n


def test_backend_names_are_checked():
    users = _batch(_user())
    with pytest.raises(UnknownNameError, match="backend"):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users, 1, backend="gpu")
    with pytest.raises(RangeError, match="threads"):
        TR.run_plank_trials(jax.random.PRNGKey(0), "FREE", None, users, 1, backend="c", threads=0)
    assert TR.resolve_backend("auto") == ("c" if jax.default_backend() == "cpu" else "mjx")


# ----------------------------------------------------------------------------- handover physics (C)


def test_handover_scene_physics_in_c_mujoco():
    """C MuJoCo: the fingers hold the bar by friction; a fast (step) set-point saturates a joint."""
    sc = H.handover_scene()
    m, d = sc.m, mujoco.MjData(sc.m)
    d.qpos[sc.arm_qadr] = sc.q_start
    d.qpos[sc.finger_qadr] = 0.014
    a = sc.obj_qadr
    d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = sc.x_start, sc.quat_start
    d.ctrl[:7], d.ctrl[7:] = sc.q_start, H.FINGER_CLOSED
    mujoco.mj_forward(m, d)
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.qpos[a:a + 3] - d.site_xpos[sc.grasp_site]) < 0.01   # held 1 s
    assert np.max(np.abs(d.actuator_force[:7]) / sc.torque_limit) < H.SAFETY_FRACTION
    d.ctrl[1] += 0.5                     # a 0.5 rad step on joint 2 = an arbitrarily fast motion
    ratio = 0.0
    for _ in range(50):
        mujoco.mj_step(m, d)
        ratio = max(ratio, float(np.max(np.abs(d.actuator_force[:7]) / sc.torque_limit)))
    assert ratio >= H.SAFETY_FRACTION


# ----------------------------------------------------------------------------- MJX handover


_handover_trial = H.scripted_trial


@pytest.fixture(scope="module")
def handover_runs():
    trials = [
        _handover_trial(H.R2H, 1.8, 0.55),     # Sp. 3 (1/2 human speed), visual trigger
        _handover_trial(H.H2R, 1.8, 0.55),
        # far faster than any Sp.: the gate hands over to the goal while the hand is still
        # outside the operating space -> workspace abort (the jerk/acceleration limiter keeps
        # the torques below the safety stop; the stop latch is tested in test_handover_c.py)
        _handover_trial(H.R2H, 0.12, 0.55),
        _handover_trial(H.R2H, 0.9, 0.0, t0=1.6),   # verbal GO 1.6 s before the hand moves
    ]
    batch = jax.tree.map(lambda *x: np.stack(x), *trials)
    logs, res = H.rollout_handover(batch, backend="mjx")
    return batch, jax.tree.map(np.asarray, logs), jax.tree.map(np.asarray, res)


@pytest.mark.slow   # a second MJX compile (8-12 min on the shared CPU); C-MuJoCo twin runs by default
def test_handover_outcomes(handover_runs):
    _, _, res = handover_runs
    assert res.outcome.tolist() == [H.H_SUCCESS, H.H_SUCCESS, H.H_WORKSPACE, H.H_WORKSPACE]
    assert res.max_torque_ratio[0] < H.SAFETY_FRACTION


@pytest.mark.slow
def test_handover_measures_match_the_logs(handover_runs):
    batch, logs, res = handover_runs
    dt = H.DT_TICK
    for i in (0, 1):
        x = logs.x_rob[i]
        v = np.linalg.norm(np.diff(x, axis=0), axis=-1) / dt
        assert res.robot_peak_velocity[i] == pytest.approx(v.max(), rel=1e-5)
        hv = np.linalg.norm(np.diff(logs.hand[i], axis=0), axis=-1) / dt
        # the human's min-jerk peak is at its midpoint (closed form): 0.3 + 0.45 s
        t_hpeak = (np.argmax(hv) + 1) * dt
        assert t_hpeak == pytest.approx(0.75, abs=dt)
        assert res.peak_vel_time_diff[i] == pytest.approx((np.argmax(v) + 1) * dt - t_hpeak,
                                                          abs=1e-5)
        # the robot delivered to the hand: end-position error below the exchange tolerance
        assert res.end_position_error[i] < 2 * H.EXCHANGE_TOL
        # Sp. 3 is slower than the human: the robot ends later
        assert res.end_time_diff[i] > 0.0


def test_public_names_import():
    import jaxtele.sim as sim

    for name in sim.__all__:
        assert getattr(sim, name) is not None
    assert sim.OUTCOMES[sim.plank.SUCCESS] == "SUCCESS"
    assert sim.SPEED_FACTORS[0] == 1.0 and sim.SPEED_FACTORS[2] == pytest.approx(0.5)
    assert sim.SPEED_FACTORS[4] == pytest.approx(0.25)


# ------------------------------------------- full pipelines (C-MuJoCo backend: about 1 min in all)


def test_full_pipeline_kinect_agent_vs_free():
    """Novices through the Kinect model: the agent (NO_DOF) grasps at least as often as FREE."""
    users = U.sample_users(jax.random.PRNGKey(11), 4, "novice")
    free = TR.run_plank_trials(jax.random.PRNGKey(12), "FREE", None, users, tries=2)
    agent = TR.run_plank_trials(jax.random.PRNGKey(12), "NO_DOF", None, users, tries=2)
    rf, ra = TR.plank_rates(free), TR.plank_rates(agent)
    assert rf["n"] == ra["n"] == 8
    assert ra["grasp_rate"] >= rf["grasp_rate"]


def test_expert_vs_novice_free_with_kinect():
    ex = U.sample_users(jax.random.PRNGKey(21), 8, "expert")
    nv = U.sample_users(jax.random.PRNGKey(22), 8, "novice")
    re_ = TR.plank_rates(TR.run_plank_trials(jax.random.PRNGKey(23), "FREE", None, ex, tries=2))
    rn = TR.plank_rates(TR.run_plank_trials(jax.random.PRNGKey(23), "FREE", None, nv, tries=2))
    assert re_["success_rate"] >= rn["success_rate"]


def test_handover_grid_speeds_and_verbal():
    partners = PT.sample_partners(jax.random.PRNGKey(31), 2)
    res = TR.run_handover_trials(jax.random.PRNGKey(32), None, partners, speeds=(1, 3, 5),
                                 triggers=("visual", "verbal"))
    r = TR.handover_rates(res)
    assert r["n"] == 6 * 3 * 2 * 2
    assert set(r["by_posture"]) == set(PT.POSTURES)
    assert r["by_speed"]["Sp1"] <= r["by_speed"]["Sp3"] + 1e-9
