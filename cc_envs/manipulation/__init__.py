"""pybullet TriFinger scenes with one or more blocks; tasks as specifications (see ``tasks``)."""

from cc_envs.manipulation.block_env import ALL_TASKS, TriFingerBlockEnv
from cc_envs.manipulation.tasks import BLOCK_FACTORS, TASKS, BlockTask, SceneState, scene_factors
from cc_envs.manipulation.transfer_tasks import SPLITS, TRANSFER_TASKS

__all__ = [
    "ALL_TASKS",
    "BLOCK_FACTORS",
    "SPLITS",
    "TASKS",
    "TRANSFER_TASKS",
    "BlockTask",
    "SceneState",
    "TriFingerBlockEnv",
    "scene_factors",
]
