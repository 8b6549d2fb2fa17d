"""The StackingTower task: two cubes that look alike, one light and one heavy; stack them into a tower.

``CausalStackingTower-v0`` (the paper, §4.4, Fig. "Knowledge of causal factors aids transfer",
pane C). Two cubes of :data:`CUBE_SIZE` and one look; their masses ``block0_mass`` and
``block1_mass`` are the causal factors, one of them below what the fingers can lift and the other
above it (both can be pushed), so *which block is heavy* is itself hidden. The only tower the robot
can build stands on the heavy block.

Physics (``docs/robot_limits.md``, fingertip friction :data:`FINGERTIP_FRICTION`): the heaviest
0.065 m cube the fingers lift 5 cm and hold is :data:`LIFT_LIMIT`; the heaviest they push 10 cm is
:data:`PUSH_LIMIT`. The light masses lie well below the lift limit, the heavy ones well above it and
below the push limit.

Goals
-----
A tower may stand on either block where it starts, so that the heavy block never has to travel:
goal ``i`` (the ``goal{i}_*`` part of the observation, and a visual-only marker) is the pose of a
cube resting on block ``i``'s start pose. Which goal counts is the tower's choice: the env does not
say which block is heavy.

Rewards (the env's ``reward`` argument)
---------------------------------------
``"dense"`` (default): ``-1000 x`` :func:`tower_distance` after every step, the paper's scale: for
the better of the two towers, the base block's distance from its start plus the other block's
distance from the goal above it.

Success and episode end
-----------------------
``info["is_success"]`` (:func:`tower_stands`): for one of the two towers, the base block within
:data:`BASE_TOLERANCE` of its start and upright, the top block's centre within
:data:`TOP_TOLERANCE` of the goal above it, both still (speeds below :data:`STILL_SPEED` and
:data:`STILL_SPIN`) and no fingertip within :data:`RELEASE_CLEARANCE` of the top block: the tower
stands by itself. An episode succeeds if it ends with ``is_success``. Episodes are truncated at
:data:`EPISODE_STEPS` steps of :data:`FRAME_SKIP` physics steps; they never terminate early.

Starts
------
Every episode draws both blocks' start positions in a disc of :data:`START_RADIUS`, at least
:data:`MIN_SEPARATION` apart (room for a fingertip between them), headings within
:data:`START_YAW` of the arena axes. Experiments (``discover``, ``infer``) run from one common start
(the reset with the experiment seed), like every task env.

Factors and splits
------------------
:data:`SPLITS` holds the experiment grid (every light mass with every heavy mass, in both orders:
which block is heavy is balanced) and the unseen pairs. :func:`heavier_block` gives the relation
"which block is heavy" of a factor dict.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from cc_envs.factors import FactorValue
from cc_envs.manipulation.tasks import BlockTask, SceneState, register_task, scene_factors

CUBE_SIZE = 0.065
"""Edge of both cubes (m): the paper's block."""
FINGERTIP_FRICTION = 1.0
"""The task's fingertip friction: the fingers lift a 0.065 m cube up to :data:`LIFT_LIMIT`."""
LIFT_LIMIT = 0.245
"""Heaviest 0.065 m cube lifted 5 cm and held 1 s at fingertip friction 1 (kg; robot_limits.md)."""
PUSH_LIMIT = 0.806
"""Heaviest 0.065 m cube pushed 10 cm at fingertip friction 1 (kg; robot_limits.md)."""
LIGHT_MASSES = (0.04, 0.08, 0.12)
"""The experiment grid's light masses (kg): at most half the lift limit."""
HEAVY_MASSES = (0.45, 0.55, 0.65)
"""The experiment grid's heavy masses (kg): well above the lift limit, below the push limit."""
UNSEEN_LIGHT_MASSES = (0.06, 0.1)
"""Light masses of the unseen pairs (kg), between the grid's."""
UNSEEN_HEAVY_MASSES = (0.5, 0.6)
"""Heavy masses of the unseen pairs (kg), between the grid's."""

FRAME_SKIP = 10
"""Physics steps per env step (40 ms), as the transfer tasks."""
EPISODE_STEPS = 250
"""Env steps per episode (10 s)."""
START_XY = ((-0.055, 0.0), (0.055, 0.0))
"""The blocks' positions before the start sampler places them (m)."""
START_RADIUS = 0.08
"""Both blocks start uniformly in a disc of this radius (m) about the arena centre."""
MIN_SEPARATION = 0.1
"""Least distance between the two start centres (m): a 3.5 cm gap between 6.5 cm cubes."""
START_YAW = np.pi / 12
"""Start headings are uniform within this angle (rad) of the arena axes."""
BASE_TOLERANCE = 0.02
"""Success: the base block's centre within this distance (m) of its start."""
TOP_TOLERANCE = 0.015
"""Success: the top block's centre within this distance (m) of the goal above the base."""
UPRIGHT_TOLERANCE = np.deg2rad(10.0)
"""Success: both blocks' up axes within this angle (rad) of the vertical."""
STILL_SPEED = 0.01
"""Success: both blocks slower than this (m/s)."""
STILL_SPIN = 0.2
"""Success: both blocks spin slower than this (rad/s)."""
RELEASE_CLEARANCE = 0.01
"""Success: every fingertip centre at least this far (m) outside the top block's bounding sphere."""
DENSE_SCALE = 1000.0
"""The dense reward: minus this times the tower distance (m)."""


def mass_pairs(light: Sequence[float], heavy: Sequence[float]) -> tuple[dict[str, FactorValue], ...]:
    """Every light mass with every heavy mass, in both orders: block 0 light, then block 0 heavy."""
    space = scene_factors(2)
    pairs = [{"block0_mass": m0, "block1_mass": m1} for m0 in light for m1 in heavy]
    pairs += [{"block0_mass": m0, "block1_mass": m1} for m0 in heavy for m1 in light]
    return tuple(space.subspace(("block0_mass", "block1_mass")).validate(p) for p in pairs)


SPLITS: dict[str, tuple[dict[str, FactorValue], ...]] = {
    "train": mass_pairs(LIGHT_MASSES, HEAVY_MASSES),
    "unseen_pairs": mass_pairs(UNSEEN_LIGHT_MASSES, UNSEEN_HEAVY_MASSES),
}
"""Split name -> factor sets. ``"train"`` is the experiment grid (18 envs) and what agents train on;
``"unseen_pairs"`` (8 pairs) is the zero-shot test set."""


def heavier_block(factors: Mapping[str, FactorValue]) -> int:
    """Index (0 or 1) of the heavier block of a factor dict."""
    return int(float(factors["block1_mass"]) > float(factors["block0_mass"]))


def heavy_mass(factors: Mapping[str, FactorValue]) -> float:
    """Mass (kg) of the heavier block of a factor dict."""
    return max(float(factors["block0_mass"]), float(factors["block1_mass"]))


def light_mass(factors: Mapping[str, FactorValue]) -> float:
    """Mass (kg) of the lighter block of a factor dict."""
    return min(float(factors["block0_mass"]), float(factors["block1_mass"]))


RELATIONS = {"heavier_block": heavier_block, "heavy_mass": heavy_mass, "light_mass": light_mass}
"""The tower's factor relations: which block is heavy, and each role's mass (a split below the
root that sorts the heavy blocks by mass follows ``heavy_mass``, not a block's own mass)."""


def tower_start(rng: np.random.Generator, sizes: np.ndarray) -> np.ndarray:
    """Start ``(x, y, yaw)`` of both blocks: uniform in the start disc, :data:`MIN_SEPARATION` apart."""
    while True:
        r = START_RADIUS * np.sqrt(rng.uniform(0.0, 1.0, 2))
        theta = rng.uniform(-np.pi, np.pi, 2)
        xy = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
        if np.linalg.norm(xy[0] - xy[1]) >= MIN_SEPARATION:
            return np.column_stack([xy, rng.uniform(-START_YAW, START_YAW, 2)])


def tower_goals(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    """Goal ``i``: a cube resting on block ``i`` where it starts (its orientation, one edge higher)."""
    goals = np.column_stack([start.block_positions, start.block_orientations]).astype(float)
    goals[:, 2] += start.block_sizes
    return goals


def _tower_errors(state: SceneState, base: int) -> tuple[float, float]:
    """(base block's distance from its start, top block's distance from the goal above it)."""
    top = 1 - base
    goal_positions = state.goals()[0]
    base_start = goal_positions[base] - np.array([0.0, 0.0, state.block_sizes[base]])
    return (
        float(np.linalg.norm(state.block_positions[base] - base_start)),
        float(np.linalg.norm(state.block_positions[top] - goal_positions[base])),
    )


def tower_distance(state: SceneState) -> float:
    """Distance (m) from the nearer of the two towers: base block to its start plus top block to
    the goal above the base, the smaller over the choice of base."""
    return min(sum(_tower_errors(state, base)) for base in (0, 1))


def _up_angle(quaternion: np.ndarray) -> float:
    """Angle (rad) between a body's z axis and the vertical, from its x, y, z, w quaternion."""
    x, y, _, _ = quaternion
    return float(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)))


def tower_stands(state: SceneState) -> bool:
    """Whether one of the two towers stands by itself (see the module docstring)."""
    still = np.all(np.linalg.norm(state.block_linear_velocities, axis=1) < STILL_SPEED) and np.all(
        np.linalg.norm(state.block_angular_velocities, axis=1) < STILL_SPIN
    )
    upright = all(_up_angle(q) <= UPRIGHT_TOLERANCE for q in state.block_orientations)
    if not (still and upright):
        return False
    for base in (0, 1):
        base_error, top_error = _tower_errors(state, base)
        if base_error <= BASE_TOLERANCE and top_error <= TOP_TOLERANCE:
            top = state.block_positions[1 - base]
            reach = np.sqrt(3.0) * state.block_sizes[1 - base] / 2.0 + RELEASE_CLEARANCE
            return bool(np.all(np.linalg.norm(state.fingertip_positions - top, axis=1) >= reach))
    return False


def dense_reward(previous: SceneState, current: SceneState) -> float:
    """``-DENSE_SCALE x`` the tower distance after the step."""
    return -DENSE_SCALE * tower_distance(current)


STACKING_TASK = register_task(BlockTask(
    name="stacking_tower",
    varied=("block0_mass", "block1_mass"),
    grid_factors=SPLITS["train"],
    training_range={
        "block0_mass": (LIGHT_MASSES[0], HEAVY_MASSES[-1]),
        "block1_mass": (LIGHT_MASSES[0], HEAVY_MASSES[-1]),
    },
    num_blocks=2,
    start_xy=START_XY,
    start_sampler=tower_start,
    goal_sampler=tower_goals,
    reward=dense_reward,
    reward_options={"dense": dense_reward},
    success=tower_stands,
    distance=tower_distance,
    fingertip_friction=FINGERTIP_FRICTION,
    defaults={"block0_mass": LIGHT_MASSES[1], "block1_mass": HEAVY_MASSES[1]},
    relations=RELATIONS,
    summary="stack a tower of one light and one heavy cube",
))
"""The StackingTower task. Both blocks keep the scene's default properties other than their masses:
cubes of :data:`CUBE_SIZE` (the default size), friction 1."""
