"""pybullet TriFinger + block scenes (CausalMass, CausalSizeMass, CausalShapeSizeMass)."""

from cc_envs.manipulation.block_env import TriFingerBlockEnv
from cc_envs.manipulation.tasks import BLOCK_FACTORS, TASKS, BlockTask

__all__ = ["BLOCK_FACTORS", "TASKS", "BlockTask", "TriFingerBlockEnv"]
