"""The TriFinger scene's observation layout (CausalWorld's structured observation) and its features.

The layout follows CausalWorld: time left (1), joint positions (9), joint velocities (9), fingertip
positions (9); per block: type (1), size (3), position (3), quaternion (4), linear velocity (3),
angular velocity (3); per goal: type (1), size (3), position (3), quaternion (4). One block and no
goal give 45 values; one block and one goal 56, CausalWorld's pushing observation. Part names
follow :mod:`cc_envs.manipulation.tasks` (``block_position`` for a lone block, ``block1_position``
for the second of two; ``goal_position`` / ``goal1_position``).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial

import numpy as np

from cc_envs.features import DerivedFeature
from cc_envs.manipulation.arena import BLOCK_SHAPES
from cc_envs.manipulation.tasks import BLOCK_FACTORS, part_prefix

ROBOT_PARTS = (("time_left", 1), ("joint_positions", 9), ("joint_velocities", 9), ("fingertip_positions", 9))
BLOCK_PARTS = (
    ("type", 1),
    ("size", 3),
    ("position", 3),
    ("orientation", 4),
    ("linear_velocity", 3),
    ("angular_velocity", 3),
)
GOAL_PARTS = (("type", 1), ("size", 3), ("position", 3), ("orientation", 4))
BOUNDED_KINDS = ("time_left", "type", "size", "orientation")
"""Parts with hard bounds; the others (positions, velocities) are unbounded in SI units."""


def observation_parts(num_blocks: int, goals: bool) -> list[tuple[str, str, int]]:
    """``(name, kind, size)`` of every part in order; ``kind`` is the name without its prefix."""
    parts = [(name, name, size) for name, size in ROBOT_PARTS]
    for i in range(num_blocks):
        prefix = part_prefix("block", i, num_blocks)
        parts += [(prefix + kind, kind, size) for kind, size in BLOCK_PARTS]
    if goals:
        for i in range(num_blocks):
            prefix = part_prefix("goal", i, num_blocks)
            parts += [(prefix + kind, kind, size) for kind, size in GOAL_PARTS]
    return parts


def observation_slices(parts: list[tuple[str, str, int]]) -> dict[str, slice]:
    """Name -> slice of every part."""
    slices, start = {}, 0
    for name, _, size in parts:
        slices[name] = slice(start, start + size)
        start += size
    return slices


def normalization_ranges(
    parts: list[tuple[str, str, int]],
    joint_bounds: tuple[np.ndarray, np.ndarray],
    episode_time: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-value ranges that ``normalize_observations`` maps onto [-1, 1] (then clips).

    CausalWorld's bounds, except the block velocities (CausalWorld: 0.5 m/s and pi rad/s),
    widened so that a rolling sphere or a dropped block is not clipped.
    """
    size = BLOCK_FACTORS["size"]
    ranges = {
        "time_left": ([0.0], [episode_time]),
        "joint_positions": joint_bounds,
        "joint_velocities": ([-50.0] * 9, [50.0] * 9),
        "fingertip_positions": ([-0.5, -0.5, 0.0] * 3, [0.5, 0.5, 0.5] * 3),
        "type": ([0.0], [len(BLOCK_SHAPES) - 1.0]),
        "size": ([size.low] * 3, [size.high] * 3),
        "position": ([-0.5, -0.5, 0.0], [0.5, 0.5, 0.5]),
        "orientation": ([-1.0] * 4, [1.0] * 4),
        "linear_velocity": ([-2.0] * 3, [2.0] * 3),
        "angular_velocity": ([-50.0] * 3, [50.0] * 3),
    }
    low = np.concatenate([np.asarray(ranges[kind][0], float) for _, kind, _ in parts])
    high = np.concatenate([np.asarray(ranges[kind][1], float) for _, kind, _ in parts])
    return low, high


def block_pose(observations: np.ndarray, slices: Mapping[str, slice], prefix: str = "block_") -> np.ndarray:
    """Block position and sign-canonical quaternion, (..., 7).

    ``q`` and ``-q`` are the same rotation; flipping every quaternion to ``w >= 0`` keeps a
    trajectory comparison from seeing a jump where the rotation is continuous.
    """
    position = observations[..., slices[prefix + "position"]]
    quaternion = observations[..., slices[prefix + "orientation"]]
    sign = np.where(quaternion[..., 3:4] < 0.0, -1.0, 1.0)
    return np.concatenate([position, sign * quaternion], axis=-1)


def block_displacement(
    observations: np.ndarray, slices: Mapping[str, slice], prefix: str = "block_"
) -> np.ndarray:
    """Block position relative to its first recorded step, (..., T, 3); time is axis -2.

    The raw position carries the block's size in its height (z = size / 2 at rest), which any
    plan, even one that never touches the block, reveals; the displacement only shows what the
    experiment did to the block.
    """
    position = observations[..., slices[prefix + "position"]]
    return position - position[..., :1, :]


def block_turn(observations: np.ndarray, slices: Mapping[str, slice], prefix: str = "block_") -> np.ndarray:
    """How far the block's surface has turned since its first recorded step, (..., T, 1), in metres.

    The rotation accumulated step by step (rad) times the block's half-size: a sphere that rolls
    turns by the distance it rolls, a cube that slides by its yaw times its half-edge, a block at
    rest by nothing. Positions alone cannot tell a rolling sphere from a sliding cube that ends as
    far away; this tells them apart in the positions' units, with no scale to choose. Time is axis
    -2.
    """
    quaternion = observations[..., slices[prefix + "orientation"]]
    quaternion = quaternion / np.maximum(np.linalg.norm(quaternion, axis=-1, keepdims=True), 1e-12)
    cosine = np.abs(np.sum(quaternion[..., 1:, :] * quaternion[..., :-1, :], axis=-1, keepdims=True))
    steps = 2.0 * np.arccos(np.clip(cosine, 0.0, 1.0))
    angle = np.concatenate([np.zeros_like(steps[..., :1, :]), np.cumsum(steps, axis=-2)], axis=-2)
    half_size = 0.5 * observations[..., slices[prefix + "size"]].max(axis=-1, keepdims=True)
    return angle * half_size


def derived_features(num_blocks: int) -> dict[str, DerivedFeature]:
    """``block_pose``, ``block_displacement`` and ``block_turn`` of every block (``block1_pose``, ...
    for several)."""
    out: dict[str, DerivedFeature] = {}
    for i in range(num_blocks):
        prefix = part_prefix("block", i, num_blocks)
        out[prefix + "pose"] = partial(block_pose, prefix=prefix)
        out[prefix + "displacement"] = partial(block_displacement, prefix=prefix)
        out[prefix + "turn"] = partial(block_turn, prefix=prefix)
    return out
