"""The causal code z of an env's factors, appended to its observation (the paper's policy input).

:class:`CausalCode` never reads the ground truth into the observation: the code of the env's
current factors is what :func:`~cc_agents.inference.infer` returns when the tree's experiments are
run in a *twin* of the env -- an env of the tree's own ID and kwargs (its frame skip too) given the
same factors. Each distinct factor set is coded once and cached.
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cc_agents.context import causal_base
from cc_agents.discovery import ExperimentTree
from cc_agents.inference import infer

NOT_SPLIT = -1.0
"""The code's value at a level below a node that was not split."""


def _scene(env: gym.Env) -> tuple[type, Any, int]:
    """What makes two envs the same scene: the env class, the robot and the number of blocks."""
    base = env.unwrapped
    return type(base), getattr(base, "robot_name", None), getattr(base, "num_blocks", 1)


class CausalCode(gym.ObservationWrapper):
    """Append the causal code of the env's factors to every observation.

    The observation becomes ``obs ⊕ z``: one float per tree level, 0 or 1 (the branch taken at that
    level), :data:`NOT_SPLIT` below a node that was not split. ``z`` is the code ``infer`` gives a
    twin of the env -- ``gym.make(tree.env_id, **tree.env_kwargs)`` with the env's factors -- so the
    policy sees what the experiments tell, never the factors themselves. The code is recomputed
    whenever the env's factors change (at a reset with ``options={"factors": ...}`` or by a
    schedule) and cached per factor set (:attr:`codes`).

    Parameters
    ----------
    env
        A causal env (``factors`` and ``factor_space`` on ``env.unwrapped``), e.g.
        ``gym.make("CausalTransferMass-v0")``.
    tree
        An :class:`~cc_agents.discovery.ExperimentTree` discovered on an env of the same scene
        (the same env class, robot and number of blocks), e.g. on ``CausalMass-v0`` for
        ``CausalTransferMass-v0``, whose factors include every factor of ``env``.

    Raises
    ------
    ValueError
        If the tree comes from another scene, if ``env`` has a factor the tree's env does not
        vary, or (when coding) if a factor value lies outside the tree env's validity bounds.
    """

    def __init__(self, env: gym.Env, tree: ExperimentTree) -> None:
        super().__init__(env)
        base = causal_base(env, "CausalCode")
        if not isinstance(tree, ExperimentTree):
            raise ValueError(f"tree must be an ExperimentTree, got {type(tree).__name__}")
        self.tree = tree
        self._twin = gym.make(tree.env_id, **tree.env_kwargs)
        if _scene(self._twin) != _scene(env):
            raise ValueError(
                f"the tree was discovered on {tree.env_id}, another scene than this env's "
                f"({_scene(self._twin)[0].__name__} vs {_scene(env)[0].__name__}, robot, blocks)"
            )
        twin_factors = set(self._twin.unwrapped.factor_space.names)
        missing = sorted(set(base.factor_space.names) - twin_factors)
        if missing:
            raise ValueError(
                f"the tree cannot code factor(s) {missing}: {tree.env_id} varies only {sorted(twin_factors)}"
            )
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"CausalCode needs a flat Box observation space, got {space}")
        levels = tree.levels
        self.observation_space = spaces.Box(
            np.concatenate([space.low, np.full(levels, NOT_SPLIT)]).astype(space.dtype),
            np.concatenate([space.high, np.ones(levels)]).astype(space.dtype),
            dtype=space.dtype,
        )
        self.codes: dict[str, np.ndarray] = {}
        """Factor set (JSON, sorted keys) -> its code (levels,) int64, for every set coded so far."""
        self._key: str | None = None
        self._code = np.full(levels, NOT_SPLIT)

    def code_of(self, factors: dict[str, Any]) -> np.ndarray:
        """The code (levels,) int64 of ``factors`` (cached): ``infer`` on the twin with them."""
        key = json.dumps(factors, sort_keys=True)
        code = self.codes.get(key)
        if code is None:
            twin = self._twin.unwrapped
            twin.set_factors(**self._coding_factors(factors))
            code = infer(self._twin, self.tree)
            self.codes[key] = code
        return code

    def _coding_factors(self, factors: dict[str, Any]) -> dict[str, Any]:
        """The twin's factors for the env's: the env's factors, and for the twin's other factors the
        env's fixed block properties (a block env's size, shape) where it has them."""
        base = self.env.unwrapped
        properties = dict(getattr(base, "block_properties", {}))
        properties.update(factors)
        names = self._twin.unwrapped.factor_space.names
        return {name: properties[name] for name in names if name in properties}

    def _current_code(self) -> np.ndarray:
        factors = self.env.unwrapped.factors
        key = json.dumps(factors, sort_keys=True)
        if key != self._key:
            self._code = self.code_of(factors).astype(np.float64)
            self._key = key
        return self._code

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([observation, self._current_code()]).astype(self.observation_space.dtype)

    def close(self) -> None:
        self._twin.close()
        super().close()
