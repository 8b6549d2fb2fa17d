"""The TriFinger scene as a MuJoCo model, built with ``mujoco.MjSpec`` from the official URDFs.

The robot is the ``robot-properties-fingers`` URDF (Edu or Pro) read by MuJoCo's URDF importer,
the stage the same primitives as the pybullet scene (:mod:`cc_envs.manipulation.arena`). The
departures from the URDF and from the pybullet scene, each because MuJoCo needs it or to match
pybullet's contacts, are listed in ``docs/environments.md``:

- ``finger_lower_link_*`` (Edu) has ``izz = 0``, which MuJoCo rejects ("inertia must have positive
  eigenvalues"); it gets :data:`LOWER_LINK_IZZ`.
- Meshes collide as their convex hulls (MuJoCo's mesh collision), each of at most
  :data:`MAX_HULL_VERTICES` vertices; the table is a plane (the table's top, inside the wall).
- Robot-robot contacts: the pairs the pybullet scene filters (links within two joints of each other
  on one finger, a finger's base against the other fingers) are excluded; the fingers still
  collide with each other and a folded finger with its own base.
- The upper and middle links are not tested against the stage (table and wall): at every joint
  position within the limits they stay more than :data:`STAGE_CLEARANCE` away from it (a sampled
  check in ``tests/test_mujoco_scene.py``), so the contacts are the same and a step costs less
  (``benchmarks/bench_simulators.py``).
- Control runs inside ``mj_step``: a position actuator per joint with the robot's ``kp`` and ``kd``,
  its force clamped to ±0.36 N m, and CausalWorld's safety damping as joint damping, so that
  ``mujoco.rollout`` runs the controller. CausalWorld clips the PD torque, subtracts the damping
  and clips again; here the damping acts after the clamp and is not clipped again.
- Friction: pybullet multiplies the two bodies' coefficients; MuJoCo takes the larger one unless
  a geom has a higher priority or the pair is explicit. The contacts that move blocks --
  block-table, block-wall, block-fingertip, block-block -- and fingertip-table get pybullet's
  product through priorities and explicit pairs; robot-robot and robot-wall contacts take the
  larger of the two links' coefficients.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from functools import lru_cache

import mujoco
import numpy as np

from cc_envs.factors import FactorValue
from cc_envs.manipulation.arena import (
    BLOCK_SHAPES,
    TABLE_FRICTION,
    TABLE_HALF_EXTENT,
    WALL_HEIGHT,
    WALL_INNER_RADIUS,
    WALL_SEGMENTS,
    WALL_THICKNESS,
)
from cc_envs.manipulation.robot import (
    MAX_TORQUE,
    PHYSICS_DT,
    ROBOT_MODELS,
    SAFETY_KD,
    URDF_FINGER_FRICTION,
    touching_link_pairs,
    urdf_path,
)

FINGER_ANGLES = (0, 120, 240)
JOINT_NAMES = tuple(
    f"finger_{joint}_joint_{angle}"
    for angle in FINGER_ANGLES
    for joint in ("base_to_upper", "upper_to_middle", "middle_to_lower")
)
"""The 9 joints in the suite's order (finger 0, 120, 240; upper, middle, lower)."""
LOWER_LINK_IZZ = 1.5e-6
"""kg m^2: the Edu lower link's ``izz`` (0 in the URDF): a 1 cm-radius rod of the link's 31 g."""
MAX_HULL_VERTICES = 64
"""Vertices of each link's collision hull (the full hulls have 294-487): the fingertip end of the
lower link moves in by at most 0.7 mm, the upper and middle links by at most 1.0 mm, and a step
costs about a quarter less."""
CONTACT_TIME_CONSTANT = 2 * PHYSICS_DT
"""Seconds: the contacts' time constant (``solref``), the smallest MuJoCo keeps stable, twice the step."""
IMPRATIO = 10.0
"""MuJoCo's friction-to-normal impedance ratio: 10 makes static friction hold (MuJoCo's advice for
grasping)."""
SPINNING_FRICTION = 0.001
"""Torsional friction of the blocks (m), the pybullet scene's ``spinningFriction``."""

_TABLE_RGBA = (0.31, 0.27, 0.25, 1.0)
_WALL_RGBA = (0.95, 0.95, 0.95, 1.0)
_BLOCK_RGBA = (0.85, 0.15, 0.15, 1.0)
_GOAL_RGBA = (0.15, 0.75, 0.25, 0.4)
STAGE_CLEARANCE = 0.01
"""m: the least distance between the stage and a link of :data:`ARM_LINKS` over the joint ranges that
the scene relies on (the sampled minimum is larger; see ``tests/test_mujoco_scene.py``)."""
ARM_LINKS = ("upper", "middle")
"""The finger links that cannot reach the stage: they collide with blocks and robot links only."""

# Priorities decide whose friction a contact uses: blocks over the stage over the robot.
_BLOCK_PRIORITY, _STAGE_PRIORITY = 2, 1
# Collision bits (MuJoCo collides two geoms when one's contype meets the other's conaffinity): the
# stage, blocks, bases and lower links carry bit 1; the arm links only bit 2, which the stage lacks.
_STAGE_BIT, _ARM_BIT = 1, 2


@lru_cache(maxsize=4)
def robot_urdf(robot: str) -> str:
    """The robot's URDF with absolute mesh paths, the inertia fix and MuJoCo's compiler options
    (keep fixed links as bodies: the tip frames and the finger bases that contacts exclude)."""
    path = urdf_path(robot)
    package = path.parents[2]  # .../robot_properties_fingers
    text = path.read_text().replace("package://robot_properties_fingers/", f"{package}/")
    text = text.replace('izz="0.00000"/>', f'izz="{LOWER_LINK_IZZ}"/>')
    options = '<mujoco><compiler fusestatic="false" discardvisual="false"/></mujoco>'
    return re.sub(r"(<robot[^>]*>)", lambda match: match.group(1) + options, text, count=1)


def block_geometry(shape: str, size: float) -> tuple[mujoco.mjtGeom, list[float]]:
    """MuJoCo geom type and size of a block: a cube of edge ``size`` or a sphere of diameter ``size``."""
    if shape == "cube":
        return mujoco.mjtGeom.mjGEOM_BOX, [0.5 * size] * 3
    if shape == "sphere":
        return mujoco.mjtGeom.mjGEOM_SPHERE, [0.5 * size, 0.0, 0.0]
    raise ValueError(f"unknown block shape {shape!r}; choose one of {BLOCK_SHAPES}")


def unit_inertia(shape: str, size: float) -> np.ndarray:
    """Principal inertia (3,) of a solid block of mass 1 kg (the pybullet scene's shapes)."""
    if shape == "cube":
        return np.full(3, size * size / 6.0)
    return np.full(3, 0.4 * (0.5 * size) ** 2)


def build_spec(
    robot: str,
    fingertip_friction: float,
    properties: Sequence[Mapping[str, FactorValue]],
    start_xy: Sequence[tuple[float, float]],
    goals: bool,
) -> mujoco.MjSpec:
    """The scene: stage, robot, one block per property dict (shape, size) at ``start_xy``, and a
    visual-only goal marker per block if ``goals``. Masses and frictions are set on the compiled
    model (:func:`set_block_dynamics`)."""
    spec = mujoco.MjSpec.from_string(robot_urdf(robot))
    spec.modelname = f"trifinger_{robot}"
    spec.option.timestep = PHYSICS_DT
    # Semi-implicit Euler, as pybullet: the PD force is explicit, the joint damping implicit.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.gravity = [0.0, 0.0, -9.81]
    # Contacts as stiff as the 4 ms step allows, friction cones that do not creep: with MuJoCo's
    # defaults (pyramidal cones, impratio 1, a 20 ms contact time constant) a pinch at the
    # pybullet scene's friction lets a 0.1 kg cube slip out (experiments/robot_limits.py).
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    for body in spec.worldbody.bodies:  # the URDF root: its origin at the robot's base height
        body.pos = [0.0, 0.0, ROBOT_MODELS[robot].base_height]
    for geom in spec.geoms:
        geom.friction = [URDF_FINGER_FRICTION, SPINNING_FRICTION, 0.0]
    for mesh in spec.meshes:
        mesh.maxhullvert = MAX_HULL_VERTICES
    for angle in FINGER_ANGLES:
        spec.body(f"finger_tip_link_{angle}").add_site(name=f"tip_{angle}", size=[0.002, 0.0, 0.0])
        # mujoco.rollout records sensors, not frames: the batched rollout reads the tips from these.
        spec.add_sensor(
            name=f"tip_{angle}",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"tip_{angle}",
        )
    spec.visual.global_.fovy = 60.0  # the pybullet scene's camera
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.worldbody.add_light(name="top", pos=[0.0, 0.0, 1.5], dir=[0.0, 0.0, -1.0], diffuse=[0.5, 0.5, 0.5])
    _add_stage(spec.worldbody)
    for i, (p, xy) in enumerate(zip(properties, start_xy)):
        _add_block(spec.worldbody, i, str(p["shape"]), float(p["size"]), xy)
        if goals:
            _add_goal_marker(spec.worldbody, i, str(p["shape"]), float(p["size"]))
    _exclude_touching_links(spec)
    _keep_arm_links_off_the_stage(spec)
    _add_actuators(spec, robot)
    _add_friction_pairs(spec, len(properties))
    for geom in spec.geoms:
        geom.solref = [CONTACT_TIME_CONSTANT, 1.0]
    for pair in spec.pairs:
        pair.solref = [CONTACT_TIME_CONSTANT, 1.0]
    return spec


def _add_stage(world: mujoco.MjsBody) -> None:
    # Robot links meeting the stage slide at the product of the two coefficients (pybullet's rule).
    friction = [TABLE_FRICTION * URDF_FINGER_FRICTION, SPINNING_FRICTION, 0.0]
    half = [TABLE_HALF_EXTENT, TABLE_HALF_EXTENT, 0.005]
    # A plane: inside the wall it is the table's top, and plane contacts cost a fraction of a box's.
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=half,
        pos=[0.0, 0.0, 0.0],
        rgba=_TABLE_RGBA,
        friction=friction,
        priority=_STAGE_PRIORITY,
    )
    radius = WALL_INNER_RADIUS + 0.5 * WALL_THICKNESS
    length = 2.0 * radius * math.tan(math.pi / WALL_SEGMENTS) + WALL_THICKNESS
    for k in range(WALL_SEGMENTS):
        angle = 2.0 * math.pi * k / WALL_SEGMENTS
        world.add_geom(
            name=f"wall_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.5 * WALL_THICKNESS, 0.5 * length, 0.5 * WALL_HEIGHT],
            pos=[radius * math.cos(angle), radius * math.sin(angle), 0.5 * WALL_HEIGHT],
            quat=[math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)],
            rgba=_WALL_RGBA,
            friction=friction,
            priority=_STAGE_PRIORITY,
        )


def _add_block(world: mujoco.MjsBody, index: int, shape: str, size: float, xy: tuple[float, float]) -> None:
    kind, geom_size = block_geometry(shape, size)
    body = world.add_body(name=f"block_{index}", pos=[float(xy[0]), float(xy[1]), 0.5 * size])
    body.add_freejoint(name=f"block_{index}")
    body.add_geom(
        name=f"block_{index}", type=kind, size=geom_size, mass=1.0, rgba=_BLOCK_RGBA, priority=_BLOCK_PRIORITY
    )


def _add_goal_marker(world: mujoco.MjsBody, index: int, shape: str, size: float) -> None:
    kind, geom_size = block_geometry(shape, size)
    body = world.add_body(name=f"goal_{index}", pos=[0.0, 0.0, 0.5 * size], mocap=True)
    body.add_geom(
        name=f"goal_{index}", type=kind, size=geom_size, rgba=_GOAL_RGBA, contype=0, conaffinity=0, mass=0.0
    )


def _exclude_touching_links(spec: mujoco.MjSpec) -> None:
    """The robot-robot pairs that the pybullet scene filters (:func:`touching_link_pairs`)."""
    for body1, body2 in touching_link_pairs():
        spec.add_exclude(bodyname1=body1, bodyname2=body2)


def _keep_arm_links_off_the_stage(spec: mujoco.MjSpec) -> None:
    """The :data:`ARM_LINKS` in their own collision bit: blocks, lower links and each other still
    meet them; the stage does not."""
    arm = tuple(f"finger_{link}_link_" for link in ARM_LINKS)
    for geom in spec.geoms:
        if not geom.contype:
            continue
        if geom.parent.name.startswith(arm):
            geom.contype, geom.conaffinity = _ARM_BIT, _ARM_BIT
        elif geom.parent.name.startswith(("finger_lower_link_", "block_")):
            geom.conaffinity = _STAGE_BIT | _ARM_BIT


def _add_actuators(spec: mujoco.MjSpec, robot: str) -> None:
    """One position actuator per joint (CausalWorld's PD gains, ±0.36 N m) and the safety damping."""
    model = ROBOT_MODELS[robot]
    kp, kd = np.tile(model.kp, 3), np.tile(model.kd, 3)
    for i, name in enumerate(JOINT_NAMES):
        spec.joint(name).damping = [float(SAFETY_KD[i]), 0.0, 0.0]
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        actuator.gainprm[0] = float(kp[i])
        actuator.biasprm[:3] = [0.0, -float(kp[i]), -float(kd[i])]
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-MAX_TORQUE, MAX_TORQUE]


def _add_friction_pairs(spec: mujoco.MjSpec, num_blocks: int) -> None:
    """Explicit pairs for the contacts whose pybullet coefficient (a product) no priority gives:
    each block with each fingertip, fingertips with the table, blocks with each other."""
    lower = []
    for geom in spec.geoms:
        if geom.parent.name.startswith("finger_lower_link_") and geom.contype:
            geom.name = geom.name or f"{geom.parent.name}_collision"
            lower.append(geom.name)
    pairs = [(f"block_{i}", tip) for i in range(num_blocks) for tip in lower]
    pairs += [("table", tip) for tip in lower]
    pairs += [(f"block_{i}", f"block_{j}") for i in range(num_blocks) for j in range(i + 1, num_blocks)]
    for a, b in pairs:
        spec.add_pair(name=f"{a}:{b}", geomname1=a, geomname2=b, condim=3)


def set_friction(
    model: mujoco.MjModel,
    fingertip_friction: float,
    block_frictions: Sequence[float],
) -> None:
    """Every block's and fingertip's friction in pybullet's product convention."""
    for i, friction in enumerate(block_frictions):
        model.geom(f"block_{i}").friction[0] = TABLE_FRICTION * friction
    for p in range(model.npair):
        a, b = model.pair(p).name.split(":")
        if a == "table":
            coefficient = TABLE_FRICTION * fingertip_friction
        elif b.startswith("block_"):
            coefficient = block_frictions[int(a[6:])] * block_frictions[int(b[6:])]
        else:
            coefficient = block_frictions[int(a[6:])] * fingertip_friction
        model.pair_friction[p, :2] = coefficient
        model.pair_friction[p, 2] = SPINNING_FRICTION


def set_block_dynamics(
    model: mujoco.MjModel,
    scratch: mujoco.MjData,
    properties: Sequence[Mapping[str, FactorValue]],
    fingertip_friction: float,
) -> None:
    """Every block's mass (kg; the inertia follows, a solid block) and the frictions.

    The constants that MuJoCo derives from the masses when it compiles (``body_invweight0``,
    ``dof_invweight0``, ``body_subtreemass``, ...) are recomputed with ``mj_setConst`` on ``scratch``
    (a data of ``model`` whose state does not matter). Left at the compiled block's 1 kg, the contact
    impedance follows that weight and not the block's: a pushed sphere then moved about the same
    whatever its mass (0.1 and 0.5 kg both 3.8 cm, against 20.7 and 7.2 cm with the constants of
    their own masses, on the same plan).
    """
    for i, p in enumerate(properties):
        body = model.body(f"block_{i}")
        mass = float(p["mass"])
        body.mass[0] = mass
        body.inertia[:] = mass * unit_inertia(str(p["shape"]), float(p["size"]))
    mujoco.mj_setConst(model, scratch)
    set_friction(model, fingertip_friction, [float(p["friction"]) for p in properties])
