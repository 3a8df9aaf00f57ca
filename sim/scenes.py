"""MJCF scenes composed from the shipped robot models (``jt.model_path``) with ``mujoco.MjSpec``.

Two scenes, each compiled once to a ``mujoco.MjModel`` (C MuJoCo) and put on device with
``mujoco.mjx.put_model`` (MJX). The robot models are attached, never copied, so any change to
``jaxtele/robots/*.xml`` reaches the simulations.

**Plank scene** (seed 1 §IV, §V-C). The DARWIN-OP upper body stands on a platform in front of a
crate with a plank resting on it. Legs are *not* simulated: walking and turning are a kinematic
planar base motion — the torso is attached to a ``base`` body with three joints (``base_x``,
``base_y`` slides, ``base_yaw`` hinge) driven by stiff position servos whose set-points integrate the
gesture commands (forward speed, yaw rate). The arms keep the Darwin joint names and their position
actuators (contacts need actuated pads: a teleported pad exerts no friction). The plank is a free
body grasped non-prehensilely by squeezing it between the two flat pads. Collisions are explicit
``<pair>``s only (pad–plank ×2, plank–crate); the platform and floor are visual: a plank that falls
below the crate top ends the trial and is classified from where it fell (see
:mod:`jaxtele.sim.plank`).

**Handover scene** (seed 2 §IV). The KUKA LWR4+ with its two-finger hand, a flashlight-sized
object (150 g) and the
human hand as a mocap body following the partner trajectory. The object is a square-section bar
(4 x 4 x 18 cm): MJX has no cylinder-box collision, and a capsule between box pads measured
~0.8 s per batched MJX step on this CPU against ~1 ms for box-box, so box it is. The human holds the object through a
weld equality (``human_grip``) toggled with ``eq_active``; the robot holds it by friction between the
finger pads (explicit pairs). Only the pads touch the object.

Dimensions (metres, kilograms) are in :data:`PLANK_LAYOUT` / :data:`HANDOVER_LAYOUT`; they are our
assumptions sized to the seed's figures (Darwin ≈ 0.45 m tall, plank graspable by the pads).
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import mujoco
import numpy as np

from jaxtele.robots import model_path


class PlankLayout(NamedTuple):
    """Geometry of the plank scene (world frame, base at the origin at reset)."""

    plank_half: tuple = (0.08, 0.058, 0.012)    # plank half sizes (x, y, z), m: 16 x 11.6 x 2.4 cm
    plank_mass: float = 0.05                    # kg (50 g: light wood)
    plank_pos: tuple = (0.16, 0.0, -0.11)       # plank centre at rest on the crate
    crate_half: tuple = (0.05, 0.035, 0.089)    # narrower than the plank: the pads clear it
    platform_top: float = -0.30                 # z of the standing platform (torso at z = 0)
    platform_center: tuple = (0.05, 0.0)        # (x, y)
    platform_half: tuple = (0.30, 0.30)         # half extents (x, y): the edges Darwin walks to
    pad_friction: float = 1.5                   # pad-plank sliding friction (pads' own value)
    pad_torsion: float = 0.02                   # torsional friction (m): resists plank pitching
    contact_solref: tuple = (0.008, 1.0)        # stiff contacts (2 x timestep): little creep
    contact_solimp: tuple = (0.95, 0.99, 0.001, 0.5, 2.0)
    crate_friction: float = 0.6                 # plank-crate sliding friction
    base_kp: float = 400.0                      # base servo stiffness (N/m, N m/rad)
    base_kv: float = 60.0


class HandoverLayout(NamedTuple):
    """Geometry of the handover scene (LWR4 base at the origin)."""

    obj_radius: float = 0.02        # flashlight: capsule radius, m
    obj_half_len: float = 0.07      # half length of the cylindrical part (total 0.18 m)
    obj_mass: float = 0.15          # kg (plastic flashlight)
    finger_friction: float = 1.5
    hand_radius: float = 0.045      # human hand proxy (visual sphere)


PLANK_LAYOUT = PlankLayout()
HANDOVER_LAYOUT = HandoverLayout()

# Arm actuator order in the plank scene's ctrl vector (after the three base actuators):
# arm 0 = right (shoulder, high_arm, low_arm), arm 1 = left.
DARWIN_ARM_JOINTS = (("j_shoulder_r", "j_high_arm_r", "j_low_arm_r"),
                     ("j_shoulder_l", "j_high_arm_l", "j_low_arm_l"))
BASE_JOINTS = ("base_x", "base_y", "base_yaw")


def _no_collide(spec: mujoco.MjSpec) -> None:
    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0


def _attach(spec: mujoco.MjSpec, child: mujoco.MjSpec, frame) -> None:
    # empty prefix: keep the robot's joint/actuator/site names (the kinematics chains use them)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        spec.attach(child, frame=frame, prefix="")


def _compile(spec: mujoco.MjSpec) -> mujoco.MjModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return spec.compile()


def _solver_options(spec: mujoco.MjSpec, iterations: int, ls_iterations: int) -> None:
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.iterations = iterations
    spec.option.ls_iterations = ls_iterations
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def plank_spec(layout: PlankLayout = PLANK_LAYOUT, iterations: int = 10,
               ls_iterations: int = 6) -> mujoco.MjSpec:
    """The plank scene as an ``MjSpec`` (edit it further, then ``.compile()``)."""
    L = layout
    darwin = mujoco.MjSpec.from_file(str(model_path("darwin")))
    _no_collide(darwin)
    spec = mujoco.MjSpec()
    spec.modelname = "plank_scene"
    spec.option.timestep = darwin.option.timestep          # 0.004 s (250 Hz)
    _solver_options(spec, iterations, ls_iterations)
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    wb = spec.worldbody
    wb.add_light(pos=[0.2, -0.4, 1.0], dir=[0, 0.3, -1], diffuse=[0.8, 0.8, 0.8])
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1],
                pos=[0, 0, L.platform_top - 0.4], rgba=[0.5, 0.55, 0.6, 1], contype=0,
                conaffinity=0)
    px, py = L.platform_center
    wb.add_geom(name="platform", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[L.platform_half[0], L.platform_half[1], 0.02],
                pos=[px, py, L.platform_top - 0.02], rgba=[0.55, 0.4, 0.25, 1], contype=0,
                conaffinity=0)
    cx, cy, _ = L.plank_pos
    crate_z = L.platform_top + L.crate_half[2]
    wb.add_geom(name="crate", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(L.crate_half),
                pos=[cx, cy, crate_z], rgba=[0.6, 0.45, 0.2, 1], contype=0, conaffinity=0)
    plank = wb.add_body(name="plank", pos=list(L.plank_pos))
    plank.add_freejoint(name="plank_free")
    plank.add_geom(name="plank_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(L.plank_half),
                   mass=L.plank_mass, rgba=[0.85, 0.7, 0.45, 1], contype=0, conaffinity=0)
    base = wb.add_body(name="base", pos=[0, 0, 0])
    base.add_joint(name="base_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0],
                   damping=5.0, armature=0.5)
    base.add_joint(name="base_y", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0],
                   damping=5.0, armature=0.5)
    base.add_joint(name="base_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                   damping=1.0, armature=0.05)
    base.add_geom(name="legs", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.05, 0.13],
                  pos=[0, 0, -0.17], rgba=[0.35, 0.35, 0.4, 1], contype=0, conaffinity=0,
                  mass=1.5)
    frame = base.add_frame()
    _attach(spec, darwin, frame)
    # base servos first in ctrl, then the six Darwin arm actuators (attached after)
    for j in BASE_JOINTS:
        a = spec.add_actuator(name=f"a_{j}", target=j,
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=L.base_kp, kv=L.base_kv)
    for pad in ("r_pad", "l_pad"):
        spec.add_pair(name=f"{pad}_plank", geomname1=pad, geomname2="plank_geom", condim=4,
                      friction=[L.pad_friction, L.pad_friction, L.pad_torsion, 0.001, 0.001],
                      solref=list(L.contact_solref), solimp=list(L.contact_solimp))
    spec.add_pair(name="plank_crate", geomname1="plank_geom", geomname2="crate", condim=3,
                  friction=[L.crate_friction, L.crate_friction, 0.01, 0.001, 0.001],
                  solref=list(L.contact_solref), solimp=list(L.contact_solimp))
    wb.add_camera(name="overview", pos=[0.75, -0.75, 0.35],
                  xyaxes=[0.7, 0.7, 0, -0.25, 0.25, 0.93])
    return spec


def _reorder_check(m: mujoco.MjModel, names) -> None:
    got = tuple(m.actuator(i).name for i in range(m.nu))
    if got[: len(names)] != tuple(names):
        raise RuntimeError(f"unexpected actuator order {got}")


@functools.lru_cache(maxsize=8)
def plank_model(layout: PlankLayout = PLANK_LAYOUT, iterations: int = 10,
                ls_iterations: int = 6) -> mujoco.MjModel:
    """Compiled plank scene (cached). ctrl = (base_x, base_y, base_yaw, right arm 3, left arm 3)."""
    return _compile(plank_spec(layout, iterations, ls_iterations))


def handover_spec(layout: HandoverLayout = HANDOVER_LAYOUT, iterations: int = 10,
                  ls_iterations: int = 6) -> mujoco.MjSpec:
    """The handover scene as an ``MjSpec``."""
    L = layout
    lwr = mujoco.MjSpec.from_file(str(model_path("lwr4")))
    _no_collide(lwr)
    spec = mujoco.MjSpec()
    spec.modelname = "handover_scene"
    spec.option.timestep = lwr.option.timestep             # 0.002 s (500 Hz)
    _solver_options(spec, iterations, ls_iterations)
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    wb = spec.worldbody
    wb.add_light(pos=[0.5, -1.0, 2.0], dir=[0, 0.4, -1], diffuse=[0.8, 0.8, 0.8])
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                pos=[0, 0, -0.8], rgba=[0.5, 0.55, 0.6, 1], contype=0, conaffinity=0)
    frame = wb.add_frame()
    _attach(spec, lwr, frame)
    obj = wb.add_body(name="object", pos=[0.6, 0.0, 0.4])
    obj.add_freejoint(name="object_free")
    obj.add_geom(name="object_geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                 size=[L.obj_half_len + L.obj_radius, L.obj_radius, L.obj_radius],
                 mass=L.obj_mass, rgba=[0.9, 0.8, 0.1, 1], contype=0, conaffinity=0)
    hand = wb.add_body(name="human_hand", pos=[0.7, 0.0, 0.4], mocap=True)
    hand.add_geom(name="human_hand_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                  size=[L.hand_radius, 0, 0], rgba=[0.9, 0.65, 0.55, 0.6], contype=0,
                  conaffinity=0)
    for f in ("finger_a_pad", "finger_b_pad"):
        spec.add_pair(name=f"{f}_object", geomname1=f, geomname2="object_geom", condim=3,
                      friction=[L.finger_friction, L.finger_friction, 0.01, 0.001, 0.001])
    eq = spec.add_equality(name="human_grip", type=mujoco.mjtEq.mjEQ_WELD, name1="object",
                           name2="human_hand", objtype=mujoco.mjtObj.mjOBJ_BODY, active=False)
    # relpose: object centre at the hand centre, object axis along world x (data[3:10])
    data = np.zeros(len(eq.data))
    data[6] = 1.0    # relative quaternion (1, 0, 0, 0): object axis along the hand frame's x
    data[10] = 1.0   # torque scale
    eq.data[:] = data
    eq.solref = [0.02, 1.0]
    wb.add_camera(name="overview", pos=[1.6, -1.6, 1.2], xyaxes=[0.7, 0.7, 0, -0.3, 0.3, 0.9])
    return spec


@functools.lru_cache(maxsize=8)
def handover_model(layout: HandoverLayout = HANDOVER_LAYOUT, iterations: int = 10,
                   ls_iterations: int = 6) -> mujoco.MjModel:
    """Compiled handover scene (cached). ctrl = (7 LWR joints, finger_a, finger_b)."""
    return _compile(handover_spec(layout, iterations, ls_iterations))
