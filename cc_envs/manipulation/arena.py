"""The TriFinger stage built from primitives: a table, a circular wall, blocks and goal markers.

Primitive shapes instead of CausalWorld's table mesh and concave wall mesh roughly double the
physics rate (``benchmarks/bench_block_env.py``). The table top is the plane z = 0, so every height
in observations is measured from the table.
"""

from __future__ import annotations

import math

import pybullet as pb

WALL_INNER_RADIUS = 0.24
"""Inner radius of the arena wall in m (CausalWorld's frame_wall is about 0.242 m)."""
WALL_HEIGHT = 0.25
WALL_THICKNESS = 0.01
WALL_SEGMENTS = 24
TABLE_HALF_EXTENT = 0.38
TABLE_FRICTION = 0.5
"""Table and wall friction coefficient: the middle of CausalWorld's floor_friction space A
([0.3, 0.6]). pybullet multiplies the coefficients of the two bodies in contact, so a block of
friction 1 slides on the table with an effective coefficient of 0.5."""

BLOCK_SHAPES = ("cube", "sphere")
"""Block shapes; the index is the ``block_type`` observation."""

_TABLE_RGBA = (0.31, 0.27, 0.25, 1.0)
_WALL_RGBA = (0.95, 0.95, 0.95, 1.0)
_BLOCK_RGBA = (0.85, 0.15, 0.15, 1.0)
_GOAL_RGBA = (0.15, 0.75, 0.25, 0.4)


def build_stage(client: int) -> tuple[int, list[int]]:
    """Create the table and the wall in ``client``; returns the body ids ``(table, wall_segments)``."""
    half = (TABLE_HALF_EXTENT, TABLE_HALF_EXTENT, 0.005)
    table = pb.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=half, physicsClientId=client
        ),
        baseVisualShapeIndex=pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=_TABLE_RGBA, physicsClientId=client
        ),
        basePosition=(0.0, 0.0, -half[2]),
        physicsClientId=client,
    )
    # Boxes on a circle, each a chord slightly longer than its arc so that neighbours overlap.
    # One static body per box: a single compound body has one AABB covering the whole arena, so
    # every link would enter its narrow phase (measured: +60 % physics time).
    radius = WALL_INNER_RADIUS + 0.5 * WALL_THICKNESS
    length = 2.0 * radius * math.tan(math.pi / WALL_SEGMENTS) + WALL_THICKNESS
    half_box = (0.5 * WALL_THICKNESS, 0.5 * length, 0.5 * WALL_HEIGHT)
    collision = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half_box, physicsClientId=client)
    visual = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=half_box, rgbaColor=_WALL_RGBA, physicsClientId=client
    )
    wall = []
    for k in range(WALL_SEGMENTS):
        angle = 2.0 * math.pi * k / WALL_SEGMENTS
        wall.append(
            pb.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=collision,
                baseVisualShapeIndex=visual,
                basePosition=(radius * math.cos(angle), radius * math.sin(angle), 0.5 * WALL_HEIGHT),
                baseOrientation=pb.getQuaternionFromEuler((0.0, 0.0, angle)),
                physicsClientId=client,
            )
        )
    for body in (table, *wall):
        pb.changeDynamics(body, -1, lateralFriction=TABLE_FRICTION, restitution=0.0, physicsClientId=client)
    return table, wall


def _geometry(shape: str, size: float) -> dict:
    if shape == "cube":
        return {"shapeType": pb.GEOM_BOX, "halfExtents": [0.5 * size] * 3}
    if shape == "sphere":
        return {"shapeType": pb.GEOM_SPHERE, "radius": 0.5 * size}
    raise ValueError(f"unknown block shape {shape!r}; choose one of {BLOCK_SHAPES}")


def create_block(client: int, shape: str, size: float, xy: tuple[float, float] = (0.0, 0.0)) -> int:
    """Create a block resting on the table at ``xy`` (default: the centre of the arena).

    Parameters
    ----------
    shape
        ``"cube"`` or ``"sphere"`` (a rigid sphere).
    size
        Cube edge or sphere diameter in m. The block's centre is placed at z = size / 2, so it
        touches the table without penetration and does not pop up.
    xy
        Position on the table in m.

    Returns
    -------
    int
        The pybullet body id. Mass and friction are set by :func:`set_block_dynamics`.
    """
    geometry = _geometry(shape, size)
    return pb.createMultiBody(
        baseMass=1.0,
        baseCollisionShapeIndex=pb.createCollisionShape(**geometry, physicsClientId=client),
        baseVisualShapeIndex=pb.createVisualShape(**geometry, rgbaColor=_BLOCK_RGBA, physicsClientId=client),
        basePosition=(float(xy[0]), float(xy[1]), 0.5 * size),
        physicsClientId=client,
    )


def create_goal_marker(client: int, shape: str, size: float) -> int:
    """Create a translucent, visual-only copy of a block (no collision shape, no mass): a goal."""
    return pb.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=pb.createVisualShape(
            **_geometry(shape, size), rgbaColor=_GOAL_RGBA, physicsClientId=client
        ),
        basePosition=(0.0, 0.0, 0.5 * size),
        physicsClientId=client,
    )


def set_block_dynamics(client: int, block: int, mass: float, friction: float) -> None:
    """Set the block's mass (kg; pybullet rescales the inertia) and lateral friction coefficient."""
    pb.changeDynamics(
        block,
        -1,
        mass=mass,
        lateralFriction=friction,
        spinningFriction=0.001,
        rollingFriction=0.0,
        restitution=0.0,
        physicsClientId=client,
    )
