"""The paper's transfer tasks on the TriFinger scene: place and orient one block at a goal pose.

``CausalTransferMass-v0`` and ``CausalTransferSizeMass-v0`` (the paper, §4.4 and the appendix
"Implementation Details for Transfer"): at every reset the block starts at a random pose and a goal
pose (a position on the table and a yaw) is drawn, both from the env's seeded ``np_random``; the
goal is shown by a visual-only marker and is the 11-D goal part of the 56-D observation.

Rewards (the env's ``reward`` argument)
---------------------------------------
``"dense"`` (default, the paper's): ``-1000 x`` the block-goal distance (m) after every step.
``"shaped"`` (CausalWorld's pushing reward): ``750 x`` the decrease of the fingertip-block
distance plus ``250 x`` the decrease of the block-goal distance over the step (CausalWorld's
weights; its orientation weight is 0 and its volume-overlap term is left out).
``"pushing"`` (CausalWorld's full pushing reward): ``"shaped"`` plus :data:`OVERLAP_WEIGHT` x the
block's fractional overlap with its goal after the step (:func:`goal_overlap`: the intersection of
their axis-aligned bounding boxes over the goal's box, 1 for a block at its goal pose). CausalWorld
also multiplies every term by the step's duration; that scales the whole reward and is left out
here, as for ``"shaped"``.

Success and episode end
-----------------------
``info["is_success"]``: the block centre within :data:`POSITION_TOLERANCE` of the goal and, for a
cube, its yaw within :data:`YAW_TOLERANCE` of the goal's modulo a quarter turn (a cube turned by
90 degrees about the vertical looks the same; a sphere has no orientation to match). Episodes are
truncated at :data:`EPISODE_STEPS` steps of :data:`FRAME_SKIP` physics steps each (the paper: "the
control signal was repeated 10 times"); they never terminate early.

Factors and splits
------------------
:data:`SPLITS` holds the training and test factor sets. The paper's values are kept where the
fingers can move the block (``docs/robot_limits.md``, fingertip friction 0.5, the default): a
0.065 m cube is pushed 10 cm up to 0.777 kg, so TransferMass tests on 0.7 and 0.75 kg. A 0.01 m cube
cannot be pushed above 0.1 kg, so TransferSizeMass trains on 0.03 m (pushed up to 0.526 kg) in
place of the paper's 0.01 m, with 0.05 m; a 0.05 m cube is pushed 10 cm at 0.7 kg and 8.7 cm at
0.75 kg (it moves, so 0.75 kg stays). The unseen size is 0.065 m (with the training masses, and with
0.7 and 0.75 kg).
"""

from __future__ import annotations

import numpy as np

from cc_envs.factors import FactorValue
from cc_envs.manipulation.tasks import BLOCK_FACTORS, BlockTask, SceneState, goal_distance, register_task

FRAME_SKIP = 10
"""Physics steps per env step (40 ms): the paper's repeated control signal."""
EPISODE_STEPS = 150
"""Env steps per episode (6 s)."""
START_RADIUS = 0.08
"""The block starts uniformly in a disc of this radius (m) about the arena centre, any yaw."""
GOAL_RADIUS = 0.10
"""Goals lie uniformly in a disc of this radius (m) about the arena centre, any yaw."""
POSITION_TOLERANCE = 0.02
"""Success: the block centre within this distance (m) of the goal."""
YAW_TOLERANCE = np.deg2rad(20.0)
"""Success (cubes): the yaw within this angle (rad) of the goal's, modulo a quarter turn."""
DENSE_SCALE = 1000.0
"""The paper's dense reward: minus this times the block-goal distance (m)."""
SHAPED_WEIGHTS = (750.0, 250.0)
"""CausalWorld's pushing weights on the fingertip-block and block-goal distance decreases."""
OVERLAP_WEIGHT = 1.0
"""CausalWorld's ``fractional_reward_weight``: the weight of the goal overlap in ``"pushing"``."""

TRAINING_MASSES = tuple(float(m) for m in np.round(np.linspace(0.1, 0.5, 10), 4))
"""TransferMass's 10 training masses (kg), evenly spaced over the paper's 0.1-0.5 kg."""
UNSEEN_MASSES = (0.7, 0.75)
"""The paper's test masses (kg), outside the training range."""
SIZE_MASS_MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)
"""TransferSizeMass's training masses (kg)."""
TRAINING_SIZES = (0.03, 0.05)
"""TransferSizeMass's training sizes (m): the paper's {0.01, 0.05} with 0.03 for 0.01 (see above)."""
UNSEEN_SIZE = 0.065
"""TransferSizeMass's unseen size (m)."""


def _disc(rng: np.random.Generator, radius: float, n: int) -> np.ndarray:
    """(n, 2) points uniform in a disc about the origin."""
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    theta = rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)])


def random_start(rng: np.random.Generator, sizes: np.ndarray) -> np.ndarray:
    """Start ``(x, y, yaw)`` of each block: uniform in the start disc, yaw uniform."""
    return np.column_stack([_disc(rng, START_RADIUS, len(sizes)), rng.uniform(-np.pi, np.pi, len(sizes))])


def random_goal(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    """A goal pose per block: uniform in the goal disc, resting on the table, yaw uniform."""
    n = len(start.block_sizes)
    xy = _disc(rng, GOAL_RADIUS, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    z = start.block_sizes / 2.0
    quaternion = np.column_stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2.0), np.cos(yaw / 2.0)])
    return np.column_stack([xy, z, quaternion])


def yaw_of(quaternions: np.ndarray) -> np.ndarray:
    """(B,) heading (rad) of each body's x axis projected onto the table, from (B, 4) x, y, z, w."""
    x, y, z, w = np.asarray(quaternions, float).T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def fingertip_distance(state: SceneState) -> float:
    """The fingertips' distance (m) from the block (norm over all tips, CausalWorld's), summed over blocks."""
    tips = state.fingertip_positions
    return float(sum(np.linalg.norm(tips - p) for p in state.block_positions))


def dense_reward(previous: SceneState, current: SceneState) -> float:
    """The paper's reward: ``-DENSE_SCALE x`` the block-goal distance after the step."""
    return -DENSE_SCALE * goal_distance(current)


def shaped_reward(previous: SceneState, current: SceneState) -> float:
    """CausalWorld's pushing reward: weighted decreases of the fingertip-block and block-goal distances."""
    w_tip, w_goal = SHAPED_WEIGHTS
    return w_tip * (fingertip_distance(previous) - fingertip_distance(current)) + w_goal * (
        goal_distance(previous) - goal_distance(current)
    )


def _box_half_extents(orientations: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """(B, 3) half extents of the axis-aligned bounding boxes of cubes of edge ``sizes`` (B,) at
    ``orientations`` (B, 4) quaternions x, y, z, w (the transfer tasks' blocks are cubes)."""
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_quat(np.asarray(orientations, float)).as_matrix()  # (B, 3, 3)
    return 0.5 * np.asarray(sizes, float)[:, None] * np.abs(rotation).sum(axis=2)


def goal_overlap(state: SceneState) -> float:
    """CausalWorld's fractional success: the volume of the intersection of each block's bounding box
    with its goal's, summed over blocks, over the goals' total box volume (in [0, 1]; 1 at the goal
    pose, 0 once apart)."""
    goal_positions, goal_orientations = state.goals()
    block_half = _box_half_extents(state.block_orientations, state.block_sizes)
    goal_half = _box_half_extents(goal_orientations, state.block_sizes)
    low = np.maximum(state.block_positions - block_half, goal_positions - goal_half)
    high = np.minimum(state.block_positions + block_half, goal_positions + goal_half)
    intersection = np.prod(np.clip(high - low, 0.0, None), axis=1)
    return float(intersection.sum() / np.prod(2.0 * goal_half, axis=1).sum())


def pushing_reward(previous: SceneState, current: SceneState) -> float:
    """CausalWorld's full pushing reward: :func:`shaped_reward` plus ``OVERLAP_WEIGHT x`` the goal
    overlap after the step."""
    return shaped_reward(previous, current) + OVERLAP_WEIGHT * goal_overlap(current)


def cube_at_goal(state: SceneState) -> bool:
    """Within :data:`POSITION_TOLERANCE` of the goal, yaw within :data:`YAW_TOLERANCE` modulo 90 degrees."""
    goal_positions, goal_orientations = state.goals()
    if np.any(np.linalg.norm(state.block_positions - goal_positions, axis=1) > POSITION_TOLERANCE):
        return False
    error = yaw_of(state.block_orientations) - yaw_of(goal_orientations)
    quarter = np.pi / 2.0
    error = np.abs((error + quarter / 2.0) % quarter - quarter / 2.0)
    return bool(np.all(error <= YAW_TOLERANCE))


REWARDS = {"dense": dense_reward, "shaped": shaped_reward, "pushing": pushing_reward}
"""The transfer tasks' rewards by name (the env's ``reward`` argument)."""


def _factors(**columns: tuple[FactorValue, ...]) -> tuple[dict[str, FactorValue], ...]:
    """The full-factorial factor sets of ``columns`` (validated; the first varies slowest)."""
    return tuple(BLOCK_FACTORS.subspace(tuple(columns)).grid(columns))


SPLITS: dict[str, dict[str, tuple[dict[str, FactorValue], ...]]] = {
    "transfer_mass": {
        "train": _factors(mass=TRAINING_MASSES),
        "unseen_mass": _factors(mass=UNSEEN_MASSES),
    },
    "transfer_size_mass": {
        "train": _factors(mass=SIZE_MASS_MASSES, size=TRAINING_SIZES),
        "unseen_mass": _factors(mass=UNSEEN_MASSES, size=(0.05,)),
        "unseen_size": _factors(mass=SIZE_MASS_MASSES, size=(UNSEEN_SIZE,)),
        "unseen_size_and_mass": _factors(mass=UNSEEN_MASSES, size=(UNSEEN_SIZE,)),
    },
}
"""Task name -> split name -> factor sets (in the env's factor order, the first varying slowest).
``"train"`` is what the agents train on and the env's ``experiment_grid()`` (the population
discovery runs on); every other split is a zero-shot test set."""


def _task(name: str, varied: tuple[str, ...], training_range: dict[str, tuple[float, float]]) -> BlockTask:
    train = SPLITS[name]["train"]
    return BlockTask(
        name=name,
        varied=varied,
        grid={v: tuple(sorted({f[v] for f in train})) for v in varied},
        training_range=training_range,
        start_sampler=random_start,
        goal_sampler=random_goal,
        reward=dense_reward,
        reward_options=REWARDS,
        success=cube_at_goal,
        summary="place and orient at a goal pose",
    )


TRANSFER_TASKS: dict[str, BlockTask] = {
    "transfer_mass": _task("transfer_mass", ("mass",), {"mass": (0.1, 0.5)}),
    "transfer_size_mass": _task(
        "transfer_size_mass", ("mass", "size"), {"mass": (0.1, 0.5), "size": TRAINING_SIZES}
    ),
}
"""The transfer tasks by name (registered)."""
for _task_ in TRANSFER_TASKS.values():
    register_task(_task_)
