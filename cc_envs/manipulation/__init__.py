"""TriFinger scenes with one or more blocks, on pybullet or MuJoCo (``scene``, the simulator seam);
tasks as specifications (see ``tasks``).

Each task module registers its tasks (:func:`register_task`) when imported; this package imports the
built-in ones, so ``TriFingerBlockEnv(task="mass")`` finds them by name. The env itself imports no
concrete task.
"""

from typing import Any

# The built-in task modules: importing them registers their tasks.
from cc_envs.manipulation import downstream_tasks, stacking_task, transfer_tasks  # noqa: F401
from cc_envs.manipulation.block_env import TriFingerBlockEnv
from cc_envs.manipulation.tasks import (
    BLOCK_FACTORS,
    TASKS,
    BlockTask,
    SceneState,
    describe_task,
    get_task,
    register_task,
    registered_tasks,
    scene_factors,
)
from cc_envs.manipulation.transfer_tasks import SPLITS, TRANSFER_TASKS

__all__ = [
    "BLOCK_FACTORS",
    "SPLITS",
    "TASKS",
    "TRANSFER_TASKS",
    "BlockTask",
    "SceneState",
    "TriFingerBlockEnv",
    "describe_task",
    "get_task",
    "register_task",
    "registered_tasks",
    "scene_factors",
]


def __getattr__(name: str) -> Any:
    if name == "ALL_TASKS":  # the table before the registry
        import warnings

        warnings.warn(
            "cc_envs.manipulation.ALL_TASKS is deprecated: use registered_tasks()",
            DeprecationWarning,
            stacklevel=2,
        )
        return registered_tasks()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
