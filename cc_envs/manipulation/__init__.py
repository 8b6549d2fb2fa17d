"""pybullet TriFinger scenes with one or more blocks; tasks as specifications (see ``tasks``)."""

from cc_envs.manipulation.block_env import TriFingerBlockEnv
from cc_envs.manipulation.tasks import BLOCK_FACTORS, TASKS, BlockTask, SceneState, scene_factors

__all__ = ["BLOCK_FACTORS", "TASKS", "BlockTask", "SceneState", "TriFingerBlockEnv", "scene_factors"]
