"""Train Stable-Baselines3 on a Gymnasium ``VectorEnv`` (a :class:`~cc_envs.population.Population`,
with or without :class:`~cc_envs.curiosity.CuriosityReward`): SB3 takes only its own ``VecEnv``.

The two APIs differ in how an episode ends. SB3 wants the *next* episode's first observation at
the step that ends one, with the last observation in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` for a time limit. Gymnasium's vector envs autoreset either on the
same step (``AutoresetMode.SAME_STEP``: the last observation in ``info["final_obs"]``) or on the
next one (``NEXT_STEP``, Gymnasium's default and the population's: the step after the end resets
the ended sub-envs and ignores their actions). :class:`SB3VecEnv` maps both: with next-step
autoreset it runs that reset step at once, which needs all sub-envs to end together (synchronised
episodes, as every block ID's fixed-length episodes and ``CuriosityReward`` have).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env import VecEnv


def unbatch_info(info: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info (arrays with ``_key`` masks, nested dicts alike) as one dict per sub-env."""
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = np.asarray(info.get("_" + key, np.ones(num_envs, dtype=bool)), dtype=bool)
        if isinstance(value, dict):
            nested = unbatch_info(value, num_envs)
            for i in np.flatnonzero(mask):
                out[i][key] = nested[i]
        else:
            for i in np.flatnonzero(mask):
                out[i][key] = value[i]
    return out


def _base_vector(env: VectorEnv) -> Any:
    """The innermost vector env that holds the sub-envs (a population's ``vector_env``)."""
    inner = env
    while hasattr(inner, "env") and isinstance(inner.env, VectorEnv):
        inner = inner.env
    return getattr(inner, "vector_env", inner)


class SB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium ``VectorEnv``.

    Lifecycle (SB3's): ``reset()`` returns the observations (N, ...) and keeps the reset infos in
    ``reset_infos``; ``step_async(actions)`` then ``step_wait()`` returns observations, rewards,
    dones and one info dict per sub-env. At a sub-env's episode end its info holds the episode's
    final info (so ``is_success`` and ``factors`` are the ended episode's),
    ``terminal_observation`` and ``TimeLimit.truncated``; the observation returned is the next
    episode's first. ``seed(s)`` seeds the next reset with ``s, s + 1, ...``.

    Parameters
    ----------
    env
        A Gymnasium ``VectorEnv`` with a flat ``Box`` or ``Discrete`` single space: a population,
        ``CuriosityReward(population)``, ``gym.make_vec(...)``.

    Raises
    ------
    ValueError
        For an env that is not a Gymnasium ``VectorEnv``, and (at a step) ``RuntimeError`` when, with
        next-step autoreset, some sub-envs end an episode and others do not.
    """

    def __init__(self, env: VectorEnv) -> None:
        if not isinstance(env, VectorEnv):
            raise ValueError(f"SB3VecEnv needs a Gymnasium VectorEnv, got {type(env).__name__}")
        self.vector = env
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"SB3VecEnv needs next-step or same-step autoreset, got {mode}")
        self.autoreset_mode = mode
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0] or None  # a Gymnasium vector env takes one options dict
        # Gymnasium's base VectorEnv.reset annotates seed as an int only; the vector envs (Sync,
        # Async, a population) take one seed per sub-env.
        obs, info = self.vector.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = unbatch_info(info, self.num_envs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, info = self.vector.step(self._actions)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        dones = terminated | truncated
        infos = unbatch_info(info, self.num_envs)
        if dones.any():
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs = info["final_obs"]
                finals = unbatch_info(info.get("final_info", {}), self.num_envs)
                for i in np.flatnonzero(dones):
                    infos[i] = {**finals[i], "terminal_observation": final_obs[i]}
            else:
                if not dones.all():
                    raise RuntimeError(
                        "SB3VecEnv over a next-step-autoreset vector env needs all sub-envs to end "
                        f"together; sub-envs {np.flatnonzero(dones).tolist()} ended alone (make the "
                        "vector env with autoreset_mode=AutoresetMode.SAME_STEP)"
                    )
                for k in range(self.num_envs):
                    infos[k]["terminal_observation"] = obs[k]
                # The reset step: next-step autoreset resets every sub-env and ignores the actions.
                obs, _, _, _, reset_info = self.vector.step(self._actions)
                self.reset_infos = unbatch_info(reset_info, self.num_envs)
            for i in np.flatnonzero(dones):
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        return list(self._seeds)

    def close(self) -> None:
        self.vector.close()

    # -- attribute access on the sub-envs (SB3's VecEnv API) --------------------------------------
    def _sub_envs(self, indices: Any) -> list[gym.Env]:
        envs = list(getattr(_base_vector(self.vector), "envs", []))
        if not envs:
            raise AttributeError(f"{type(self.vector).__name__} does not expose its sub-envs")
        return [envs[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(env.unwrapped, attr_name) for env in self._sub_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for env in self._sub_envs(indices):
            setattr(env.unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return [
            getattr(env.unwrapped, method_name)(*method_args, **method_kwargs)
            for env in self._sub_envs(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        out = []
        for env in self._sub_envs(indices):
            wrapped, inner = False, env
            while isinstance(inner, gym.Wrapper):
                wrapped = wrapped or isinstance(inner, wrapper_class)
                inner = inner.env
            out.append(wrapped)
        return out

    def get_images(self) -> Sequence[np.ndarray | None]:
        # SB3 renders its envs in "rgb_array" mode: one (H, W, 3) frame (or None) per sub-env.
        return [cast("np.ndarray | None", env.render()) for env in self._sub_envs(None)]
