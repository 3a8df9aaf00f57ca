"""Kinematic chains read from MJCF, and hand-written JAX forward kinematics.

A :class:`Chain` is the serial path from the world to one MJCF site. Its topology (joint count and
types, names) is static; every number (fixed transforms, axes, limits) is a traced leaf, so
``vmap`` can batch over chains with different offsets and ``grad`` can differentiate w.r.t. them.

Conventions (the same as MuJoCo's ``mj_kinematics``):

* a hinge/slide joint moves by ``q - qpos0`` (qpos0 is 0 for the shipped models);
* joints of the model that are not part of the chain stay at ``qpos0``;
* everything is in the world frame; ``fk`` returns the site position and rotation matrix
  (columns are the site axes in world coordinates).

The chain is stored as ``n + 1`` fixed transforms interleaved with ``n`` joint motions::

    T_world_site = F_0 · M_0(q_0) · F_1 · M_1(q_1) · ... · M_{n-1}(q_{n-1}) · F_n

where ``F_i`` (``pre_pos[i]``, ``pre_rot[i]``) takes the previous joint frame to joint ``i``'s
anchor and ``M_i`` is a rotation about (hinge) or translation along (slide) the unit axis
``axis[i]`` expressed in that frame.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxtele._validate import check_finite, check_shape
from jaxtele.errors import ModelError, ShapeError, UnknownNameError

HINGE = "hinge"
SLIDE = "slide"


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["pre_pos", "pre_rot", "axis", "qpos0", "lower", "upper", "vel_limit", "effort_limit"],
    meta_fields=["joint_names", "joint_types", "site_name", "name"],
)
@dataclasses.dataclass(frozen=True)
class Chain:
    """A serial kinematic chain from the world to an MJCF site.

    Attributes:
      pre_pos: (n+1, 3) fixed translation before each joint; the last row leads to the site.
      pre_rot: (n+1, 3, 3) fixed rotation before each joint; the last leads to the site.
      axis: (n, 3) unit joint axes in the joint frame.
      qpos0: (n,) reference positions (MuJoCo ``qpos0``); motion is ``q - qpos0``.
      lower, upper: (n,) joint limits (rad or m); +-inf when the joint is unlimited.
      vel_limit: (n,) joint velocity limits (rad/s or m/s); inf when unknown.
      effort_limit: (n,) joint torque/force limits (N·m or N); inf when unknown.
      joint_names: static tuple of MJCF joint names in q order.
      joint_types: static tuple of ``"hinge"``/``"slide"``.
      site_name: static MJCF site name that ``fk`` reports.
      name: static label (robot name or MJCF path).
    """

    pre_pos: jax.Array
    pre_rot: jax.Array
    axis: jax.Array
    qpos0: jax.Array
    lower: jax.Array
    upper: jax.Array
    vel_limit: jax.Array
    effort_limit: jax.Array
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    site_name: str
    name: str

    @property
    def n(self) -> int:
        """Number of joints (length of q)."""
        return len(self.joint_names)

    def astype(self, dtype) -> "Chain":
        """A copy with every numeric leaf cast to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    def replace(self, **kw) -> "Chain":
        return dataclasses.replace(self, **kw)

    def __repr__(self) -> str:  # short and readable in notebooks
        return (f"Chain({self.name!r}, site={self.site_name!r}, joints={self.joint_names}, "
                f"types={self.joint_types})")

    def describe(self) -> str:
        """A human-readable table of the chain (joint, type, limits, velocity/effort limits)."""
        lines = [f"chain {self.name} -> site {self.site_name!r}, {self.n} joints"]
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        vl, el = np.asarray(self.vel_limit), np.asarray(self.effort_limit)
        for i, (jn, jt) in enumerate(zip(self.joint_names, self.joint_types, strict=True)):
            lines.append(f"  {i}: {jn:<16s} {jt:<6s} [{lo[i]:+.3f}, {hi[i]:+.3f}]"
                         f"  vmax={vl[i]:.3f}  effort={el[i]:.1f}")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- building
def _quat2mat(q) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _load_mjmodel(path):
    import mujoco

    p = Path(path)
    if not p.is_file():
        raise ModelError(f"MJCF file not found: {p}")
    try:
        return mujoco.MjModel.from_xml_path(str(p))
    except Exception as e:  # mujoco raises ValueError with the parser message
        msg = str(e).strip().splitlines()
        raise ModelError(f"cannot parse MJCF {p}: {msg[0] if msg else type(e).__name__}") from None


def _custom_numeric(m, name: str):
    import mujoco

    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if i < 0:
        return None
    adr, size = m.numeric_adr[i], m.numeric_size[i]
    return np.array(m.numeric_data[adr: adr + size], dtype=np.float64)


def chain_from_mjmodel(m, site: str, joints: Sequence[str] | None = None, name: str = "",
                       vel_limit=None, effort_limit=None) -> Chain:
    """Build a :class:`Chain` from a compiled ``mujoco.MjModel``.

    Args:
      m: the MuJoCo model.
      site: name of the site whose pose ``fk`` reports.
      joints: joint names that form q, in order; default: every hinge/slide joint on the path
        from the world to the site, root first. Joints on the path that are not listed stay at
        qpos0 (folded into the fixed transforms, like MuJoCo does at qpos0).
      vel_limit, effort_limit: optional (n,) limits; otherwise read from the model (custom numeric
        ``vel_limit``/``torque_limit`` or the joint's ``actfrcrange``), else inf.
    """
    import mujoco

    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        names = [m.site(i).name for i in range(m.nsite)]
        raise UnknownNameError(f"unknown site {site!r} in {name or 'model'}; sites: {names}")
    path = []
    b = int(m.site_bodyid[sid])
    while b != 0:
        path.append(b)
        b = int(m.body_parentid[b])
    path.reverse()
    path_joints = [j for bb in path for j in range(m.njnt) if m.jnt_bodyid[j] == bb]
    movable = [j for j in path_joints
               if int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]
    if joints is None:
        chosen = movable
    else:
        chosen = []
        for jn in joints:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
            if jid < 0:
                raise UnknownNameError(f"unknown joint {jn!r} in {name or 'model'}")
            if jid not in movable:
                raise ModelError(f"joint {jn!r} is not a hinge/slide joint on the path to site {site!r}")
            chosen.append(jid)
        order = sorted(chosen, key=path_joints.index)
        if order != chosen:
            raise ModelError(f"joints must be listed root first along the chain; got {list(joints)}")
    if not chosen:
        raise ModelError(f"no hinge/slide joint on the path to site {site!r}")
    chosen_set = set(chosen)

    pre_pos, pre_rot, axes, types, q0, lo, hi, names = [], [], [], [], [], [], [], []
    acc_p, acc_R = np.zeros(3), np.eye(3)
    for bb in path:
        acc_p = acc_p + acc_R @ m.body_pos[bb]
        acc_R = acc_R @ _quat2mat(m.body_quat[bb])
        for j in range(m.njnt):
            if m.jnt_bodyid[j] != bb or j not in chosen_set:
                continue  # joints off the chain sit at qpos0: identity motion
            jp = np.array(m.jnt_pos[j], dtype=np.float64)
            pre_pos.append(acc_p + acc_R @ jp)
            pre_rot.append(acc_R.copy())
            ax = np.array(m.jnt_axis[j], dtype=np.float64)
            axes.append(ax / np.linalg.norm(ax))
            is_hinge = int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)
            types.append(HINGE if is_hinge else SLIDE)
            q0.append(float(m.qpos0[m.jnt_qposadr[j]]))
            if m.jnt_limited[j]:
                lo.append(float(m.jnt_range[j, 0]))
                hi.append(float(m.jnt_range[j, 1]))
            else:
                lo.append(-np.inf)
                hi.append(np.inf)
            names.append(m.joint(j).name)
            # next segment starts at the joint anchor: undo the anchor offset
            acc_p, acc_R = -jp.copy(), np.eye(3)
    acc_p = acc_p + acc_R @ m.site_pos[sid]
    acc_R = acc_R @ _quat2mat(m.site_quat[sid])
    pre_pos.append(acc_p)
    pre_rot.append(acc_R)
    n = len(names)

    def _limits(given, custom_names, from_actuator: bool):
        if given is not None:
            a = np.asarray(given, dtype=np.float64)
            if a.shape != (n,):
                raise ShapeError(f"limit array must have shape ({n},), got {a.shape}")
            return a
        for cn in custom_names:
            c = _custom_numeric(m, cn)
            if c is not None and c.shape == (n,):
                return c
        out = np.full(n, np.inf)
        if from_actuator:
            for k, j in enumerate(chosen):
                if m.jnt_actfrclimited[j]:
                    out[k] = float(np.max(np.abs(m.jnt_actfrcrange[j])))
        return out

    suffix = site.split("_")[-1] if "_" in site else ""
    vl = _limits(vel_limit, ["vel_limit", f"vel_limit_{suffix}"], False)
    el = _limits(effort_limit, ["torque_limit", f"torque_limit_{suffix}"], True)
    return Chain(
        pre_pos=np.stack(pre_pos), pre_rot=np.stack(pre_rot), axis=np.stack(axes),
        qpos0=np.array(q0), lower=np.array(lo), upper=np.array(hi), vel_limit=vl,
        effort_limit=el, joint_names=tuple(names), joint_types=tuple(types), site_name=site,
        name=name or "model",
    )


@functools.lru_cache(maxsize=32)
def _load_named(name: str) -> Chain:
    from jaxtele.robots import CHAINS, model_path

    model, site, joints = CHAINS[name]
    return chain_from_mjmodel(_load_mjmodel(model_path(model)), site, joints, name=name)


def load_chain(spec, joints: Sequence[str] | None = None) -> Chain:
    """Load a chain by robot name or from ``(mjcf_path, site_name)``.

    Names: ``"lwr4"`` (7 joints, site ``ee`` at the flange), ``"darwin_right_arm"`` and
    ``"darwin_left_arm"`` (θ1 pitch, θ3 roll, θ5 elbow; site at the pad centre).

    >>> import jaxtele as jt
    >>> jt.load_chain("lwr4").joint_names[:2]
    ('lwr_joint_1', 'lwr_joint_2')
    """
    from jaxtele.robots import CHAINS

    if isinstance(spec, str):
        if spec not in CHAINS:
            raise UnknownNameError(f"unknown robot {spec!r}; known: {sorted(CHAINS)} "
                                   "or a (mjcf_path, site) pair")
        if joints is None:
            return _load_named(spec)
        model, site, _ = CHAINS[spec]
        from jaxtele.robots import model_path
        return chain_from_mjmodel(_load_mjmodel(model_path(model)), site, joints, name=spec)
    if isinstance(spec, (tuple, list)) and len(spec) == 2:
        path, site = spec
        return chain_from_mjmodel(_load_mjmodel(path), str(site), joints, name=str(path))
    raise UnknownNameError(f"load_chain expects a robot name or (mjcf_path, site); got {spec!r}")


# ----------------------------------------------------------------------------- kernels
def _rotation(axis, angle):
    """Rodrigues: rotation matrix about a unit ``axis`` (3,) by ``angle`` ()."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1.0 - c
    return jnp.stack([
        jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s]),
        jnp.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s]),
        jnp.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t]),
    ])


def _mm(a, b):
    """3x3 products at full float32 precision: on GPUs the default matmul precision is TF32
    (10-bit mantissa), which measured 1.2e-3 errors in the Jacobian on an H100."""
    return jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST)


def _check_q(chain: Chain, q, name: str = "q"):
    if not isinstance(chain, Chain):
        raise TypeError(f"expected a jaxtele Chain, got {type(chain).__name__}")
    check_shape(name, q, (chain.n,))
    check_finite(name, q)


def _joint_frames(chain: Chain, q):
    """World anchor (n,3), world axis (n,3) of each joint, and the site pose."""
    dtype = jnp.result_type(q, chain.pre_pos)
    q = jnp.asarray(q, dtype)
    p = jnp.zeros(3, dtype)
    R = jnp.eye(3, dtype=dtype)
    anchors, axes = [], []
    for i, jt in enumerate(chain.joint_types):
        p = p + _mm(R, chain.pre_pos[i])
        R = _mm(R, chain.pre_rot[i])
        a = chain.axis[i]
        dq = q[i] - chain.qpos0[i]
        anchors.append(p)
        axes.append(_mm(R, a))
        if jt == HINGE:
            R = _mm(R, _rotation(a, dq))
        else:
            p = p + _mm(R, a) * dq
    p = p + _mm(R, chain.pre_pos[-1])
    R = _mm(R, chain.pre_rot[-1])
    return jnp.stack(anchors), jnp.stack(axes), p, R


def fk(chain: Chain, q) -> tuple[jax.Array, jax.Array]:
    """Forward kinematics of the chain's site.

    Args:
      chain: a :class:`Chain`.
      q: (n,) joint positions.

    Returns:
      ``(pos, rot)``: site position (3,) and rotation matrix (3, 3), world frame.

    >>> import jaxtele as jt, numpy as np
    >>> pos, rot = jt.fk(jt.load_chain("lwr4"), np.zeros(7))
    >>> [round(float(v), 3) for v in pos]
    [0.0, 0.0, 1.178]
    """
    _check_q(chain, q)
    _, _, p, R = _joint_frames(chain, q)
    return p, R


def link_frames(chain: Chain, q) -> tuple[jax.Array, jax.Array]:
    """World frames of every joint (after its motion) and of the site.

    Returns ``(pos (n+1, 3), rot (n+1, 3, 3))``; row ``i < n`` is the frame of joint ``i``'s body
    placed at its anchor, row ``n`` is the site.
    """
    _check_q(chain, q)
    dtype = jnp.result_type(q, chain.pre_pos)
    q = jnp.asarray(q, dtype)
    p = jnp.zeros(3, dtype)
    R = jnp.eye(3, dtype=dtype)
    ps, Rs = [], []
    for i, jt in enumerate(chain.joint_types):
        p = p + _mm(R, chain.pre_pos[i])
        R = _mm(R, chain.pre_rot[i])
        a = chain.axis[i]
        dq = q[i] - chain.qpos0[i]
        if jt == HINGE:
            R = _mm(R, _rotation(a, dq))
        else:
            p = p + _mm(R, a) * dq
        ps.append(p)
        Rs.append(R)
    p = p + _mm(R, chain.pre_pos[-1])
    R = _mm(R, chain.pre_rot[-1])
    ps.append(p)
    Rs.append(R)
    return jnp.stack(ps), jnp.stack(Rs)


def fk_jacobian(chain: Chain, q) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Site pose and geometric Jacobian in one pass: ``(pos (3,), rot (3,3), J (6, n))``."""
    _check_q(chain, q)
    anchors, axes, p, R = _joint_frames(chain, q)
    cols_lin, cols_ang = [], []
    for i, jt in enumerate(chain.joint_types):
        if jt == HINGE:
            cols_lin.append(jnp.cross(axes[i], p - anchors[i]))
            cols_ang.append(axes[i])
        else:
            cols_lin.append(axes[i])
            cols_ang.append(jnp.zeros_like(axes[i]))
    J = jnp.concatenate([jnp.stack(cols_lin, axis=1), jnp.stack(cols_ang, axis=1)], axis=0)
    return p, R, J


def jacobian(chain: Chain, q) -> jax.Array:
    """Geometric Jacobian of the site, world frame: (6, n), rows 0-2 linear, 3-5 angular.

    Same convention as MuJoCo's ``mj_jacSite`` (``jacp`` stacked over ``jacr``):
    ``[v; ω] = J(q) q̇`` with ``v`` the site's linear velocity and ``ω`` its angular velocity.
    """
    return fk_jacobian(chain, q)[2]


def ee_velocity(chain: Chain, q, qdot) -> tuple[jax.Array, jax.Array]:
    """Site linear and angular velocity ``(v (3,), ω (3,)) = J(q) q̇`` in the world frame."""
    check_shape("qdot", qdot, (chain.n,))
    J = jacobian(chain, q)
    tw = _mm(J, jnp.asarray(qdot, J.dtype))
    return tw[:3], tw[3:]


def clamp_to_limits(chain: Chain, q) -> jax.Array:
    """Clip q into ``[lower, upper]`` (no-op on unlimited joints)."""
    return jnp.clip(q, chain.lower, chain.upper)


def random_configurations(chain: Chain, key, n: int, margin: float = 0.0) -> jax.Array:
    """(n, dof) uniform samples inside the joint limits (``margin`` rad/m kept from each limit).

    Unlimited joints are sampled in [-pi, pi].
    """
    lo = jnp.where(jnp.isfinite(chain.lower), chain.lower + margin, -jnp.pi)
    hi = jnp.where(jnp.isfinite(chain.upper), chain.upper - margin, jnp.pi)
    u = jax.random.uniform(key, (n, chain.n), dtype=jnp.result_type(float))
    return lo[None, :] + (hi - lo)[None, :] * u
