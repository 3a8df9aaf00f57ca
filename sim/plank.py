"""Plank task physics (seed 1 §IV, §V-C): MJX batched stepping, the C-MuJoCo twin, outcomes.

Timing. Physics runs at the Darwin model's 250 Hz (``timestep = 0.004 s``). Commands change at the
control tick of :data:`SUBSTEPS` = 8 physics steps (32 ms ≈ 31 Hz, the Kinect's 30 Hz frame rate
rounded to whole physics steps); within a tick the position set-points are held (zero-order hold).

Command vector (per tick): ``cmd = (q_right (3), q_left (3), base (3))`` — arm joint set-points in
the Darwin joint order (shoulder pitch θ1, upper-arm roll θ3, elbow θ5) and the base set-point
``(x, y, yaw)`` that integrates the walk/turn gestures (legs are not simulated).

Outcome codes (:data:`OUTCOMES`), decided from the logged plank trajectory by :func:`classify`:

* ``TIMEOUT`` (0): nothing decisive happened before the trial's end,
* ``SUCCESS`` (1): the plank was grasped and lifted, then fell off the platform side (released off
  the side of the standing platform, seed 1 §V-C),
* ``KNOCKED_OFF`` (2): the plank left the crate without ever being grasped and lifted,
* ``DROPPED`` (3): grasped and lifted, then lost over the platform (fell, or put back on the crate
  and let go) — "dropped too early".

Flags: ``grasped`` (both pads touching and the plank ≥ :data:`LIFT_DZ` above its rest height at the
same tick), ``transported`` (grasped, then carried ≥ :data:`TRANSPORT_DIST` from the crate centre).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtele.sim.scenes import (
    BASE_JOINTS,
    DARWIN_ARM_JOINTS,
    PLANK_LAYOUT,
    PlankLayout,
    plank_model,
)
from mujoco import mjx

SUBSTEPS = 8                 # physics steps per control tick (0.032 s)
LIFT_DZ = 0.01               # m above rest height with both pads touching = grasped & lifted
FALL_DZ = 0.05               # m below rest height = the plank fell off the crate
TRANSPORT_DIST = 0.15        # m from the crate centre (horizontal) = transported
SETTLE_DZ = 0.004            # put back: within this of rest height, no contact, after a grasp

OUTCOMES = ("TIMEOUT", "SUCCESS", "KNOCKED_OFF", "DROPPED")
TIMEOUT, SUCCESS, KNOCKED_OFF, DROPPED = range(4)


class PlankScene(NamedTuple):
    """Static description of the compiled plank scene (indices into MuJoCo arrays)."""

    m: mujoco.MjModel
    layout: PlankLayout
    arm_qadr: np.ndarray      # (2, 3) qpos addresses of the arm joints
    arm_dadr: np.ndarray      # (2, 3) dof addresses
    base_qadr: np.ndarray     # (3,)
    cmd_to_ctrl: np.ndarray   # (9,) ctrl index of each cmd entry
    plank_qadr: int           # qpos address of the plank free joint (pos 3, quat 4)
    plank_body: int
    pad_geoms: np.ndarray     # (2,) geom ids of r_pad, l_pad
    ee_sites: np.ndarray      # (2,) site ids ee_r, ee_l
    dt_tick: float


@functools.lru_cache(maxsize=4)
def plank_scene(layout: PlankLayout = PLANK_LAYOUT) -> PlankScene:
    """Compile the plank scene and collect the indices the runners use (cached)."""
    m = plank_model(layout)
    jq = lambda n: m.joint(n).qposadr[0]
    jd = lambda n: m.joint(n).dofadr[0]
    arm_qadr = np.array([[jq(n) for n in arm] for arm in DARWIN_ARM_JOINTS])
    arm_dadr = np.array([[jd(n) for n in arm] for arm in DARWIN_ARM_JOINTS])
    act = {m.actuator(i).name: i for i in range(m.nu)}
    names = [f"a_{n[2:]}" for arm in DARWIN_ARM_JOINTS for n in arm] + [f"a_{j}" for j in BASE_JOINTS]
    return PlankScene(
        m=m, layout=layout, arm_qadr=arm_qadr, arm_dadr=arm_dadr,
        base_qadr=np.array([jq(j) for j in BASE_JOINTS]),
        cmd_to_ctrl=np.array([act[n] for n in names]),
        plank_qadr=int(jq("plank_free")), plank_body=int(m.body("plank").id),
        pad_geoms=np.array([m.geom("r_pad").id, m.geom("l_pad").id]),
        ee_sites=np.array([m.site("ee_r").id, m.site("ee_l").id]),
        dt_tick=float(m.opt.timestep * SUBSTEPS),
    )


@functools.lru_cache(maxsize=4)
def plank_mjx_model(layout: PlankLayout = PLANK_LAYOUT):
    """The plank scene on the JAX device (``mjx.Model``), cached."""
    # cached: build concrete device arrays even when first called inside a jit trace
    # (otherwise the cache would keep leaked tracers)
    with jax.ensure_compile_time_eval():
        return mjx.put_model(plank_scene(layout).m)


def initial_qpos(scene: PlankScene, q_arms) -> np.ndarray:
    """qpos0 with the arms at ``q_arms`` (2, 3); base at the origin, plank at rest on the crate."""
    qpos = np.array(scene.m.qpos0, dtype=np.float64)
    qpos[scene.arm_qadr.reshape(-1)] = np.asarray(q_arms, dtype=np.float64).reshape(-1)
    return qpos


def cmd_to_ctrl(scene: PlankScene, cmd):
    """(9,) command -> (nu,) ctrl vector (works on NumPy and JAX arrays)."""
    inv = np.argsort(scene.cmd_to_ctrl)
    return cmd[..., inv]


class TickLog(NamedTuple):
    """What the runners record at every control tick (end of the tick)."""

    plank_pos: jax.Array    # shape=(3,) world, m
    plank_quat: jax.Array   # shape=(4,) (w, x, y, z)
    contact: jax.Array      # shape=(2,) bool: right / left pad touching the plank
    q_arms: jax.Array       # shape=(2, 3) measured arm joint angles, rad
    base: jax.Array         # shape=(3,) base x, y, yaw
    ee: jax.Array           # shape=(2, 3) pad centres (sites ee_r, ee_l), world


def _pad_contacts(scene: PlankScene, d) -> jax.Array:
    c = d._impl.contact
    touching = c.dist < 0.0
    hits = []
    for g in scene.pad_geoms:
        is_pad = (c.geom1 == g) | (c.geom2 == g)
        hits.append(jnp.any(is_pad & touching))
    return jnp.stack(hits)


def _log(scene: PlankScene, d) -> TickLog:
    a = scene.plank_qadr
    return TickLog(
        plank_pos=d.qpos[a:a + 3], plank_quat=d.qpos[a + 3:a + 7],
        contact=_pad_contacts(scene, d),
        q_arms=d.qpos[scene.arm_qadr.reshape(-1)].reshape(2, 3),
        base=d.qpos[scene.base_qadr],
        ee=d.site_xpos[scene.ee_sites],
    )


def mjx_tick(scene: PlankScene, mx, d, cmd):
    """Hold ``cmd`` (9,) for :data:`SUBSTEPS` MJX physics steps; returns (data, TickLog)."""
    d = d.replace(ctrl=cmd_to_ctrl(scene, cmd).astype(d.ctrl.dtype))
    d = jax.lax.fori_loop(0, SUBSTEPS, lambda _, dd: mjx.step(mx, dd), d)
    return d, _log(scene, d)


def mjx_reset(scene: PlankScene, mx, q_arms):
    """Fresh MJX data with the arms at ``q_arms`` (2, 3) (traced), ctrl holding that pose."""
    d = mjx.make_data(mx)
    qpos = jnp.asarray(scene.m.qpos0, dtype=d.qpos.dtype)
    qpos = qpos.at[scene.arm_qadr.reshape(-1)].set(jnp.reshape(q_arms, (-1,)).astype(qpos.dtype))
    d = d.replace(qpos=qpos)
    cmd = jnp.concatenate([jnp.reshape(q_arms, (-1,)), jnp.zeros((3,))]).astype(d.ctrl.dtype)
    d = d.replace(ctrl=cmd_to_ctrl(scene, cmd))
    return mjx.forward(mx, d)


# ----------------------------------------------------------------------------- classification

class PlankOutcome(NamedTuple):
    """Per-trial result (any leading batch shape)."""

    outcome: jax.Array       # shape=(), int32: index into OUTCOMES
    grasped: jax.Array       # shape=(), bool: grasped and lifted at some tick
    transported: jax.Array   # shape=(), bool: carried >= TRANSPORT_DIST from the crate
    t_grasp: jax.Array       # shape=(), float32: time of the first grasp (s), inf if none
    t_end: jax.Array         # shape=(), float32: time the outcome was decided (s), inf if timeout


def classify(plank_pos, contact, dt_tick: float, layout: PlankLayout = PLANK_LAYOUT) -> PlankOutcome:
    """Outcome of one trial from its per-tick log (seed 1 §V-C; codes in :data:`OUTCOMES`).

    Args:
      plank_pos: (T, 3) plank centre at the end of each tick (world, m).
      contact: (T, 2) bool, right/left pad touching the plank.
      dt_tick: seconds per tick.

    The first decisive event wins: a fall below ``rest - FALL_DZ`` (classified by whether a grasp
    happened before and whether the plank is outside the platform footprint), or a put-back
    (after a grasp: both pads off and the plank within ``SETTLE_DZ`` of its rest height on the crate).
    """
    plank_pos = jnp.asarray(plank_pos)
    contact = jnp.asarray(contact, dtype=bool)
    T = plank_pos.shape[0]
    L = layout
    z_rest = L.plank_pos[2]
    t = (jnp.arange(T, dtype=jnp.float32) + 1.0) * dt_tick
    both = contact[:, 0] & contact[:, 1]
    lifted = both & (plank_pos[:, 2] > z_rest + LIFT_DZ)
    grasp_seen = jnp.cumsum(lifted.astype(jnp.int32)) > 0               # latched, incl. this tick
    prev_grasp = jnp.concatenate([jnp.zeros((1,), bool), grasp_seen[:-1]])
    dxy = plank_pos[:, :2] - jnp.asarray(L.plank_pos[:2], dtype=plank_pos.dtype)[None, :]
    far = jnp.sqrt(jnp.sum(dxy * dxy, axis=-1)) > TRANSPORT_DIST
    transported_t = grasp_seen & far
    fell = plank_pos[:, 2] < z_rest - FALL_DZ
    pc = jnp.asarray(L.platform_center, dtype=plank_pos.dtype)
    ph = jnp.asarray(L.platform_half, dtype=plank_pos.dtype)
    outside = jnp.any(jnp.abs(plank_pos[:, :2] - pc[None, :]) > ph[None, :], axis=-1)
    put_back = (prev_grasp & ~contact[:, 0] & ~contact[:, 1] & ~far
                & (jnp.abs(plank_pos[:, 2] - z_rest) < SETTLE_DZ))
    event = fell | put_back
    code_t = jnp.where(fell & ~prev_grasp, KNOCKED_OFF,
                       jnp.where(fell & outside, SUCCESS, DROPPED)).astype(jnp.int32)
    any_event = jnp.any(event)
    k = jnp.argmax(event)
    outcome = jnp.where(any_event, code_t[k], TIMEOUT).astype(jnp.int32)
    valid = jnp.where(any_event, jnp.arange(T) <= k, jnp.ones((T,), bool))
    grasped = jnp.any(lifted & valid)
    kg = jnp.argmax(lifted)
    return PlankOutcome(
        outcome=outcome, grasped=grasped, transported=jnp.any(transported_t & valid),
        t_grasp=jnp.where(grasped, t[kg], jnp.inf).astype(jnp.float32),
        t_end=jnp.where(any_event, t[k], jnp.inf).astype(jnp.float32),
    )


# ----------------------------------------------------------------------------- open-loop runners

@functools.partial(jax.jit, static_argnames=("layout",))
def _rollout_cmds_mjx(q0, cmds, layout: PlankLayout = PLANK_LAYOUT):
    scene = plank_scene(layout)
    mx = plank_mjx_model(layout)

    def one(q0_, cmds_):
        d = mjx_reset(scene, mx, q0_)
        _, logs = jax.lax.scan(lambda dd, c: mjx_tick(scene, mx, dd, c), d, cmds_)
        return logs

    with jax.numpy_rank_promotion("allow"):   # MJX internals rely on implicit rank promotion
        return jax.vmap(one)(q0, cmds)


def rollout_commands(q0, cmds, layout: PlankLayout = PLANK_LAYOUT) -> tuple[TickLog, PlankOutcome]:
    """Batched MJX rollout of open-loop command sequences (scripted trials, the agreement check).

    Args:
      q0: (B, 2, 3) initial arm angles.
      cmds: (B, T, 9) per-tick commands (see the module docstring).

    Returns (logs with leading (B, T), outcomes with leading (B,)).
    """
    q0 = jnp.asarray(q0, jnp.float32)
    cmds = jnp.asarray(cmds, jnp.float32)
    if q0.ndim != 3 or q0.shape[1:] != (2, 3) or cmds.ndim != 3 or cmds.shape[-1] != 9 \
            or cmds.shape[0] != q0.shape[0]:
        from jaxtele.errors import ShapeError
        raise ShapeError(f"q0 must be (B, 2, 3) and cmds (B, T, 9); got {q0.shape}, {cmds.shape}")
    logs = _rollout_cmds_mjx(q0, cmds, layout)
    return logs, classify_batch(logs.plank_pos, logs.contact, layout)


@functools.partial(jax.jit, static_argnames=("layout",))
def classify_batch(plank_pos, contact, layout: PlankLayout = PLANK_LAYOUT) -> PlankOutcome:
    """:func:`classify` over a leading batch axis (jitted): (B, T, 3), (B, T, 2) -> (B,) leaves."""
    dt = plank_scene(layout).dt_tick
    return jax.vmap(lambda p, c: classify(p, c, dt, layout))(plank_pos, contact)


def rollout_commands_c(q0, cmds, layout: PlankLayout = PLANK_LAYOUT, *, renderer=None,
                       frames: list | None = None, camera="overview",
                       render_every: int = 1) -> tuple[TickLog, PlankOutcome]:
    """The same rollout in C MuJoCo (float64), one trial: q0 (2, 3), cmds (T, 9).

    If ``renderer`` (a ``mujoco.Renderer``) and a ``frames`` list are given, one RGB frame per tick
    is appended every ``render_every`` ticks (for :func:`jaxtele.sim.render.save_gif`);
    ``camera`` is a camera name or a ``mujoco.MjvCamera``.
    """
    scene = plank_scene(layout)
    m = scene.m
    d = mujoco.MjData(m)
    d.qpos[:] = initial_qpos(scene, q0)
    cmds = np.asarray(cmds, dtype=np.float64)
    d.ctrl[:] = cmd_to_ctrl(scene, np.concatenate([np.reshape(q0, -1), np.zeros(3)]))
    mujoco.mj_forward(m, d)
    logs = []
    for tick, c in enumerate(cmds):
        d.ctrl[:] = cmd_to_ctrl(scene, c)
        for _ in range(SUBSTEPS):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)   # contacts/sites at the post-step state, as MJX reports them
        touch = np.zeros(2, bool)
        for i in range(d.ncon):
            con = d.contact[i]
            for k, g in enumerate(scene.pad_geoms):
                if (con.geom1 == g or con.geom2 == g) and con.dist < 0:
                    touch[k] = True
        a = scene.plank_qadr
        logs.append(TickLog(
            plank_pos=d.qpos[a:a + 3].copy(), plank_quat=d.qpos[a + 3:a + 7].copy(), contact=touch,
            q_arms=d.qpos[scene.arm_qadr.reshape(-1)].reshape(2, 3).copy(),
            base=d.qpos[scene.base_qadr].copy(), ee=d.site_xpos[scene.ee_sites].copy()))
        if renderer is not None and frames is not None and tick % max(int(render_every), 1) == 0:
            renderer.update_scene(d, camera=camera)
            frames.append(renderer.render().copy())
    stacked = TickLog(*[np.stack(x) for x in zip(*logs, strict=True)])
    out = _classify_jit(stacked.plank_pos.astype(np.float32), stacked.contact, scene.dt_tick, layout)
    return stacked, PlankOutcome(*[np.asarray(x) for x in out])


_classify_jit = jax.jit(classify, static_argnums=(2, 3))


# ----------------------------------------------------------------------------- scripted trials

# Reference poses (θ1, θ3, θ5) of the right arm; the left arm mirrors them (same angles).
POSE_REST = (0.0, 0.3, 0.3)          # arms slightly forward and abducted
POSE_PREGRASP = (0.64, 0.2, 0.65)    # pads beside the plank, 2-3 cm outside its sides
POSE_SQUEEZE = (0.64, -0.10, 0.65)   # set-point inside the plank: the servo squeezes
POSE_LIFT = (0.85, -0.10, 0.65)      # raised ~3 cm
POSE_OPEN = (0.85, 0.30, 0.65)       # arms opened: release


def scripted_commands(kind: str = "perfect", duration: float = 6.0,
                      layout: PlankLayout = PLANK_LAYOUT) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop commands for the scripted checks: ``(q0 (2, 3), cmds (T, 9))``.

    ``kind``: ``"perfect"`` (reach, squeeze, lift, turn 90° left in 1.4 s, walk 0.25 m to the
    platform edge, open), ``"miss"`` (the same with the reach 6 cm too high: the pads close above the plank),
    ``"early_open"`` (opens the arms right after the turn, over the platform), ``"knock"`` (sweeps the
    right pad through the plank's end at crate height), ``"idle"`` (holds the rest pose).
    """
    from jaxtele.errors import UnknownNameError

    scene = plank_scene(layout)
    dt = scene.dt_tick
    T = int(round(duration / dt))
    base_turn = (0.0, 0.0, np.pi / 2)
    base_walk = (0.0, 0.25, np.pi / 2)
    z = (0.0, 0.0, 0.0)
    R, O = POSE_REST, POSE_OPEN
    if kind in ("perfect", "miss"):
        pre, sq, lift = POSE_PREGRASP, POSE_SQUEEZE, POSE_LIFT
        if kind == "miss":   # the same motion 6 cm higher: the pads close above the plank
            pre, sq, lift = (0.62, 0.17, 1.14), (0.62, -0.10, 1.16), (0.80, -0.10, 1.16)
        keys = [(0.0, R, R, z), (0.8, pre, pre, z), (1.4, sq, sq, z), (2.0, lift, lift, z),
                (3.4, lift, lift, base_turn), (4.6, lift, lift, base_walk),
                (5.0, O, O, base_walk), (max(duration, 5.0), O, O, base_walk)]
    elif kind == "early_open":   # opens during the turn, over the platform
        P, S, Lf = POSE_PREGRASP, POSE_SQUEEZE, POSE_LIFT
        keys = [(0.0, R, R, z), (0.8, P, P, z), (1.4, S, S, z), (2.0, Lf, Lf, z),
                (3.0, Lf, Lf, (0.0, 0.0, 0.6)), (3.4, O, O, (0.0, 0.0, 0.6)),
                (max(duration, 3.4), O, O, (0.0, 0.0, 0.6))]
    elif kind == "knock":    # right pad sweeps across at plank height, left arm hangs clear
        out, sweep = (0.64, 0.3, 0.65), (0.64, -0.8, 0.65)
        keys = [(0.0, R, R, z), (1.0, out, R, z), (2.0, sweep, R, z), (duration, sweep, R, z)]
    elif kind == "idle":
        keys = [(0.0, R, R, z), (duration, R, R, z)]
    else:
        raise UnknownNameError(f"unknown scripted trial {kind!r}; known: perfect, miss, "
                               "early_open, knock, idle")
    ts = np.array([k[0] for k in keys])
    V = np.array([np.concatenate(k[1:]) for k in keys], dtype=np.float64)   # (K, 9)
    tt = (np.arange(T) + 1) * dt
    cmds = np.stack([np.interp(tt, ts, V[:, j]) for j in range(9)], -1)
    q0 = np.stack([np.asarray(POSE_REST)] * 2)
    return q0, cmds
