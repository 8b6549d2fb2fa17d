"""The rollout engine's fast path for TriFinger envs on MuJoCo: every plan in every env in one
threaded ``mujoco.rollout`` call, observations assembled from the recorded states.

The result is bit-identical to stepping each env (:func:`cc_envs.rollout.run_plans`): the same
start states (a reset with :data:`~cc_envs.rollout.EXPERIMENT_SEED`), the same controls (the env's
map of actions onto joint targets or torques), the same ``mj_step`` calls, and observations built
by the env's own writer from the same numbers (``tests/test_mujoco_scene.py`` checks it).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from cc_envs.manipulation.robot import MAX_TORQUE, NUM_JOINTS


def rollout_mujoco_envs(
    envs: Sequence[Any], plans: np.ndarray, action_repeat: int, threads: int
) -> np.ndarray | None:
    """(P, N, H x action_repeat, obs_dim) observations of every plan (P, H, 9) in every env, the
    same as :func:`~cc_envs.rollout.run_plans` on each; None where the fast path does not apply
    (envs of another simulator, mixed frame skips or action modes)."""
    from mujoco import rollout

    from cc_envs.rollout import EXPERIMENT_SEED

    if not _applies(envs):
        return None
    first = envs[0]
    num_plans, horizon, _ = plans.shape
    n, frame_skip = len(envs), first.frame_skip
    models, starts, warmstarts, templates, paths = [], [], [], [], []
    for env in envs:
        saved = env._np_random, env._np_random_seed
        try:
            env.reset(seed=EXPERIMENT_SEED)
        finally:
            env._np_random, env._np_random_seed = saved
        scene = env.scene
        scene.set_torque_mode(env.action_mode == "joint_torques")
        start, warmstart = scene.rollout_start()
        models.append(scene.model)
        starts.append(start)
        warmstarts.append(warmstart)
        templates.append(env._obs.copy())
        if env._goal_path is not None:
            paths.append(np.stack(env._goal_path))
    controls = _controls(first, plans)  # (P, H, 9)
    physics_steps = action_repeat * frame_skip
    steps = horizon * action_repeat
    # One physics step more than the plan: a sensor is computed before its step's integration, so
    # the tips after physics step k are in the sensor data of step k + 1.
    control = np.repeat(controls, physics_steps, axis=1)
    control = np.concatenate([control, control[:, -1:]], axis=1)
    batch_models = [models[i] for _ in range(num_plans) for i in range(n)]  # plan-major, env-minor
    initial = np.tile(np.stack(starts), (num_plans, 1))
    warmstart = np.tile(np.stack(warmstarts), (num_plans, 1))
    control = np.repeat(control, n, axis=0)
    datas = [mujoco.MjData(models[0]) for _ in range(max(1, int(threads)))]
    state, sensors = rollout.rollout(batch_models, datas, initial, control, initial_warmstart=warmstart)
    after = np.arange(frame_skip - 1, steps * frame_skip, frame_skip)  # physics step ending each env step
    state, tips = state[:, after], sensors[:, after + 1]
    model0 = models[0]
    nq, nv = model0.nq, model0.nv
    qpos, qvel = state[..., 1 : 1 + nq], state[..., 1 + nq : 1 + nq + nv]
    joints = np.concatenate([qpos[..., :NUM_JOINTS], qvel[..., :NUM_JOINTS]], axis=-1)
    scene = first.scene
    blocks = np.stack(
        [scene.block_states_from(qpos, qvel, i) for i in range(first.num_blocks)], axis=-2
    )  # (P*N, T, B, 13)
    template = np.tile(np.stack(templates), (num_plans, 1))  # (P*N, obs_dim)
    goal_paths = np.tile(np.stack(paths), (num_plans, 1, 1, 1)) if paths else None
    observations = first._observations_from(
        template, joints, tips, blocks, np.arange(1, steps + 1), goal_paths
    )
    return observations.reshape(num_plans, n, steps, -1)


def _applies(envs: Sequence[Any]) -> bool:
    first = envs[0]
    same = ("frame_skip", "action_mode", "num_blocks", "episode_steps", "normalize_observations")
    return all(
        getattr(env, "simulator", None) == "mujoco"
        and all(getattr(env, key) == getattr(first, key) for key in same)
        and env.task.goal_motion_time == first.task.goal_motion_time
        for env in envs
    )


def _controls(env: Any, plans: np.ndarray) -> np.ndarray:
    """The env's controls for every action: clipped to [-1, 1], mapped onto joint targets (rad) or
    torques (N m) with the same arithmetic as its ``step``."""
    clipped = np.clip(np.asarray(plans, dtype=np.float64), -1.0, 1.0)
    if env.action_mode == "joint_positions":
        return np.asarray(env._act_center) + np.asarray(env._act_half) * clipped
    return MAX_TORQUE * clipped
