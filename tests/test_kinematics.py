"""Kinematics against outside references: MuJoCo C, pytorch-kinematics, finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxtele as jt
from jaxtele.kinematics import seed_to_world, so3, world_to_seed

ARMS = [("lwr4", "lwr4"), ("darwin_right_arm", "darwin"), ("darwin_left_arm", "darwin")]
_TOL64 = 1e-9
_TOL32 = 1e-5
_TOL_PK = 2e-7  # pytorch-kinematics keeps float32 link offsets
N_CONFIGS = 1000


def _mujoco_reference(name, model, qs):
    """Site pose and (6, n) Jacobian from MuJoCo's mj_kinematics / mj_jacSite, float64."""
    ch = jt.load_chain(name)
    m = mujoco.MjModel.from_xml_path(str(jt.model_path(model)))
    d = mujoco.MjData(m)
    sid = m.site(ch.site_name).id
    adr = [m.joint(j).qposadr[0] for j in ch.joint_names]
    dof = [m.joint(j).dofadr[0] for j in ch.joint_names]
    P, R, J = [], [], []
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for q in qs:
        d.qpos[:] = m.qpos0
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        P.append(d.site_xpos[sid].copy())
        R.append(d.site_xmat[sid].reshape(3, 3).copy())
        J.append(np.vstack([jp[:, dof], jr[:, dof]]))
    return np.array(P), np.array(R), np.array(J)


@pytest.mark.parametrize("name,model", ARMS)
def test_fk_jacobian_match_mujoco_float64(x64, name, model):
    ch = jt.load_chain(name)
    qs = np.random.default_rng(1).uniform(ch.lower, ch.upper, size=(N_CONFIGS, ch.n))
    P, R, J = _mujoco_reference(name, model, qs)
    p, r, j = jax.jit(jax.vmap(jt.fk_jacobian, in_axes=(None, 0)))(ch, jnp.asarray(qs))
    assert p.dtype == jnp.float64
    assert np.abs(np.asarray(p) - P).max() < _TOL64
    assert np.abs(np.asarray(r) - R).max() < _TOL64
    assert np.abs(np.asarray(j) - J).max() < _TOL64
    # the public single-call API agrees with the fused one
    np.testing.assert_allclose(np.asarray(jt.jacobian(ch, qs[0])), J[0], atol=_TOL64)
    pos, rot = jt.fk(ch, qs[0])
    np.testing.assert_allclose(np.asarray(pos), P[0], atol=_TOL64)
    np.testing.assert_allclose(np.asarray(rot), R[0], atol=_TOL64)


@pytest.mark.parametrize("name,model", ARMS)
def test_fk_jacobian_match_mujoco_float32(name, model):
    ch = jt.load_chain(name).astype(jnp.float32)
    qs = np.random.default_rng(2).uniform(ch.lower, ch.upper, size=(N_CONFIGS, ch.n))
    P, R, J = _mujoco_reference(name, model, qs)
    p, r, j = jax.jit(jax.vmap(jt.fk_jacobian, in_axes=(None, 0)))(ch, jnp.asarray(qs, jnp.float32))
    assert p.dtype == jnp.float32
    assert np.abs(np.asarray(p) - P).max() < _TOL32
    assert np.abs(np.asarray(r) - R).max() < _TOL32
    assert np.abs(np.asarray(j) - J).max() < _TOL32


@pytest.mark.parametrize("name,urdf_site", [("lwr4", "ee"), ("darwin_right_arm", "ee_r"),
                                            ("darwin_left_arm", "ee_l")])
def test_fk_jacobian_match_pytorch_kinematics(x64, name, urdf_site):
    torch = pytest.importorskip("torch")
    pk = pytest.importorskip("pytorch_kinematics")
    ch = jt.load_chain(name)
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # pk parses the URDF offsets in the default dtype
    try:
        pkc = pk.build_serial_chain_from_urdf(jt.urdf_path(name).read_text(), urdf_site)
    finally:
        torch.set_default_dtype(default)
    pkc = pkc.to(dtype=torch.float64)
    assert tuple(pkc.get_joint_parameter_names()) == ch.joint_names
    qs = np.random.default_rng(3).uniform(ch.lower, ch.upper, size=(200, ch.n))
    th = torch.tensor(qs, dtype=torch.float64)
    T = pkc.forward_kinematics(th, end_only=True).get_matrix().numpy()
    Jpk = pkc.jacobian(th).numpy()  # (B, 6, n): linear over angular, world (base) frame
    p, r, j = jax.vmap(jt.fk_jacobian, in_axes=(None, 0))(ch, jnp.asarray(qs))
    # pytorch-kinematics 0.10 precomputes its fixed link offsets in float32 whatever the chain's
    # dtype, so the agreement is float32-limited (the float64 oracle is MuJoCo, above)
    assert np.abs(np.asarray(p) - T[:, :3, 3]).max() < _TOL_PK
    assert np.abs(np.asarray(r) - T[:, :3, :3]).max() < _TOL_PK
    assert np.abs(np.asarray(j) - Jpk).max() < _TOL_PK


def test_pytorch_kinematics_parses_our_mjcf_with_int_key_workaround(x64):
    """pytorch-kinematics 0.10 + mujoco >= 3.12: convert JOINT_TYPE_MAP keys to int (tests only)."""
    torch = pytest.importorskip("torch")
    pk = pytest.importorskip("pytorch_kinematics")
    import pytorch_kinematics.mjcf as pk_mjcf

    saved = pk_mjcf.JOINT_TYPE_MAP
    pk_mjcf.JOINT_TYPE_MAP = {int(k): v for k, v in saved.items()}
    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        c = pk.build_serial_chain_from_mjcf(jt.model_path("lwr4").read_text(), "flange")
    finally:
        pk_mjcf.JOINT_TYPE_MAP = saved
        torch.set_default_dtype(default)
    c = c.to(dtype=torch.float64)
    ch = jt.load_chain("lwr4")
    qs = np.random.default_rng(4).uniform(ch.lower, ch.upper, size=(100, 7))
    T = c.forward_kinematics(torch.tensor(qs), end_only=True).get_matrix().numpy()
    p = jax.vmap(lambda q: jt.fk(ch, q)[0])(jnp.asarray(qs))
    assert np.abs(np.asarray(p) - T[:, :3, 3]).max() < _TOL_PK


@pytest.mark.parametrize("name", ["lwr4", "darwin_right_arm"])
def test_jacobian_linear_is_jacfwd_and_angular_matches_so3_log_fd(x64, name):
    ch = jt.load_chain(name)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = jnp.asarray(rng.uniform(ch.lower, ch.upper))
        J = jt.jacobian(ch, q)
        Jfwd = jax.jacfwd(lambda qq: jt.fk(ch, qq)[0])(q)
        np.testing.assert_allclose(np.asarray(J[:3]), np.asarray(Jfwd), atol=1e-12)
        # angular: central differences of the rotation through the SO(3) log (world frame)
        R0 = np.asarray(jt.fk(ch, q)[1])
        h = 1e-6
        cols = []
        for i in range(ch.n):
            e = jnp.zeros(ch.n).at[i].set(h)
            Rp = np.asarray(jt.fk(ch, q + e)[1])
            Rm = np.asarray(jt.fk(ch, q - e)[1])
            cols.append((np.asarray(so3.log(jnp.asarray(Rp @ R0.T)))
                         - np.asarray(so3.log(jnp.asarray(Rm @ R0.T)))) / (2 * h))
        np.testing.assert_allclose(np.asarray(J[3:]), np.stack(cols, 1), atol=1e-7)


@pytest.mark.parametrize("side", ["right", "left"])
def test_darwin_eq1_equals_generic_chain(x64, side):
    ch = jt.load_chain(f"darwin_{side}_arm")
    qs = np.random.default_rng(6).uniform(ch.lower, ch.upper, size=(500, 3))
    for q in qs[:50]:
        X = jt.darwin_arm_fk(q)
        p = jt.fk(ch, q)[0]
        np.testing.assert_allclose(np.asarray(seed_to_world(X, side)), np.asarray(p), atol=1e-12)
        np.testing.assert_allclose(np.asarray(world_to_seed(p, side)), np.asarray(X), atol=1e-12)
    # the printed row 1 differs from the geometry exactly by L3 (s1 - s3): the documented erratum
    L3 = jt.kinematics.darwin_lengths()["L3"]
    for q in qs[:20]:
        d = np.asarray(jt.darwin_arm_fk(q, literal=True) - jt.darwin_arm_fk(q))
        np.testing.assert_allclose(d, [L3 * (np.sin(q[0]) - np.sin(q[1])), 0, 0], atol=1e-12)


def test_darwin_arms_are_mirror_images(x64):
    r, l = jt.load_chain("darwin_right_arm"), jt.load_chain("darwin_left_arm")
    M = np.diag([1.0, -1.0, 1.0])
    for q in np.random.default_rng(7).uniform(r.lower, r.upper, size=(50, 3)):
        pr, Rr = jt.fk(r, q)
        pl, Rl = jt.fk(l, q)
        np.testing.assert_allclose(np.asarray(pl), M @ np.asarray(pr), atol=1e-12)
        # the site frames are mirrored too: R_l = M R_r M
        np.testing.assert_allclose(np.asarray(Rl), M @ np.asarray(Rr) @ M, atol=1e-12)


def test_vmap_over_chains_with_different_offsets(x64):
    ch = jt.load_chain("lwr4")
    scales = jnp.array([0.5, 1.0, 2.0])
    chains = jax.vmap(lambda s: ch.replace(pre_pos=ch.pre_pos * s))(scales)
    q = jnp.zeros(7)
    p = jax.vmap(lambda c: jt.fk(c, q)[0])(chains)
    # at q = 0 the LWR4 is straight up: z scales with the link lengths (1.178 m nominal)
    np.testing.assert_allclose(np.asarray(p[:, 2]), 1.178 * np.asarray(scales), atol=1e-12)
    # mixed in_axes: one chain, many q
    qs = jnp.asarray(np.random.default_rng(8).uniform(ch.lower, ch.upper, size=(16, 7)))
    P = jax.vmap(jt.fk, in_axes=(None, 0))(ch, qs)[0]
    assert P.shape == (16, 3)


@pytest.mark.parametrize("name", ["lwr4", "darwin_right_arm"])
def test_grad_finite_at_zero_and_singular(name):
    ch = jt.load_chain(name)
    f = lambda q: jnp.sum(jt.fk(ch, q)[0] ** 2) + jnp.sum(jt.jacobian(ch, q) ** 2)
    g = jax.grad(f)
    singular = jnp.zeros(ch.n)  # LWR4 straight up (rank-deficient J); Darwin arm straight down
    elbow_straight = jnp.zeros(ch.n).at[1].set(0.7)
    for q in (singular, elbow_straight):
        assert np.all(np.isfinite(np.asarray(g(q))))
    # gradient w.r.t. the traced model numbers is finite too (fit link offsets)
    gc = jax.grad(lambda c: jnp.sum(jt.fk(c, singular)[0]))(ch)
    assert np.all(np.isfinite(np.asarray(gc.pre_pos)))


def test_no_retrace_with_new_values():
    ch = jt.load_chain("lwr4")
    traces = []

    @jax.jit
    def f(c, q):
        traces.append(1)
        return jt.fk_jacobian(c, q)

    f(ch, jnp.zeros(7))
    f(ch, jnp.ones(7) * 0.3)
    f(ch.replace(pre_pos=ch.pre_pos * 1.1), jnp.ones(7) * -0.2)
    assert len(traces) == 1


def test_bad_input_raises_typed_errors(tmp_path):
    ch = jt.load_chain("lwr4")
    with pytest.raises(jt.ShapeError, match="q"):
        jt.fk(ch, np.zeros(6))
    with pytest.raises(jt.ShapeError):
        jt.jacobian(ch, np.zeros((2, 7)))
    with pytest.raises(jt.NonFiniteError, match="NaN"):
        jt.fk(ch, np.full(7, np.nan))
    with pytest.raises(jt.UnknownNameError, match="robot"):
        jt.load_chain("pr2")
    with pytest.raises(jt.UnknownNameError, match="site"):
        jt.load_chain((jt.model_path("lwr4"), "no_such_site"))
    with pytest.raises(jt.UnknownNameError):
        jt.model_path("atlas")
    with pytest.raises(jt.ModelError, match="not found"):
        jt.load_chain((tmp_path / "missing.xml", "ee"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='a'><joint type='hinge'/></body>")
    with pytest.raises(jt.ModelError, match="cannot parse"):
        jt.load_chain((bad, "ee"))
    # every typed error shares the base class
    assert issubclass(jt.ShapeError, jt.JaxteleError) and issubclass(jt.ModelError, jt.JaxteleError)


def test_custom_mjcf_chain_with_slide_and_fixed_joints(x64, tmp_path):
    """A chain from a user MJCF: slide + hinge, an off-chain joint held at qpos0, non-zero ref."""
    xml = """<mujoco><worldbody>
      <body name="base" pos="0.1 0.2 0.3" quat="0.9238795 0 0 0.3826834">
        <joint name="rail" type="slide" axis="1 0 0"/>
        <geom size="0.02"/>
        <body name="l1" pos="0 0 0.2" euler="0.3 0 0">
          <joint name="j1" axis="0 1 0" pos="0 0 0.05" ref="0.2"/>
          <joint name="spin" axis="0 0 1"/>
          <geom size="0.02"/>
          <body name="l2" pos="0.3 0 0">
            <joint name="j2" axis="1 1 0"/>
            <geom size="0.02"/><site name="tip" pos="0.1 0.05 0" euler="0 0.4 0"/>
          </body>
        </body>
      </body></worldbody></mujoco>"""
    path = tmp_path / "custom.xml"
    path.write_text(xml)
    ch = jt.load_chain((path, "tip"), joints=("rail", "j1", "j2"))
    assert ch.joint_types == ("slide", "hinge", "hinge")
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    sid = m.site("tip").id
    for q in np.random.default_rng(9).uniform(-1, 1, size=(20, 3)):
        d.qpos[:] = m.qpos0
        for k, jn in enumerate(ch.joint_names):
            d.qpos[m.joint(jn).qposadr[0]] = q[k]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        dof = [m.joint(j).dofadr[0] for j in ch.joint_names]
        p, r, J = jt.fk_jacobian(ch, q)
        np.testing.assert_allclose(np.asarray(p), d.site_xpos[sid], atol=1e-12)
        np.testing.assert_allclose(np.asarray(r), d.site_xmat[sid].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(np.asarray(J), np.vstack([jp[:, dof], jr[:, dof]]), atol=1e-12)


def test_ee_velocity_matches_finite_difference_of_fk(x64):
    ch = jt.load_chain("lwr4")
    rng = np.random.default_rng(10)
    q = jnp.asarray(rng.uniform(ch.lower, ch.upper))
    qd = jnp.asarray(rng.normal(size=7))
    v, w = jt.ee_velocity(ch, q, qd)
    h = 1e-6
    p1, R1 = jt.fk(ch, q + h * qd)
    p0, R0 = jt.fk(ch, q - h * qd)
    np.testing.assert_allclose(np.asarray(v), np.asarray((p1 - p0) / (2 * h)), atol=1e-7)
    np.testing.assert_allclose(np.asarray(w), np.asarray(so3.log(R1 @ R0.T) / (2 * h)), atol=1e-7)


def test_link_frames_end_at_site_and_match_mujoco_bodies(x64):
    ch = jt.load_chain("lwr4")
    m = mujoco.MjModel.from_xml_path(str(jt.model_path("lwr4")))
    d = mujoco.MjData(m)
    q = np.random.default_rng(11).uniform(ch.lower, ch.upper)
    d.qpos[:7] = q
    mujoco.mj_kinematics(m, d)
    P, R = jt.link_frames(ch, q)
    for i in range(7):  # joint anchors at body origins for the LWR4: frames = link bodies
        b = m.body(f"link{i + 1}").id
        np.testing.assert_allclose(np.asarray(P[i]), d.xpos[b], atol=1e-12)
        np.testing.assert_allclose(np.asarray(R[i]), d.xmat[b].reshape(3, 3), atol=1e-12)
    np.testing.assert_allclose(np.asarray(P[-1]), np.asarray(jt.fk(ch, q)[0]), atol=1e-12)


def test_so3_log_exp_roundtrip_and_nan_free_gradients(x64):
    rng = np.random.default_rng(12)
    for _ in range(50):
        w = rng.normal(size=3)
        w = w / np.linalg.norm(w) * rng.uniform(0, np.pi - 1e-3)
        np.testing.assert_allclose(np.asarray(so3.log(so3.exp(jnp.asarray(w)))), w, atol=1e-9)
    # near pi the axis is recovered up to sign
    w = np.array([0.0, 0.0, np.pi - 1e-9])
    assert abs(abs(float(so3.log(so3.exp(jnp.asarray(w)))[2])) - np.pi) < 1e-6
    for R in (jnp.eye(3), so3.exp(jnp.array([np.pi, 0.0, 0.0]))):
        g = jax.grad(lambda R_: jnp.sum(so3.log(R_)))(R)
        assert np.all(np.isfinite(np.asarray(g)))
    g = jax.grad(lambda w_: jnp.sum(so3.exp(w_)))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))
