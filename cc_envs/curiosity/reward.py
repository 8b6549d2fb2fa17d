"""The causal-curiosity reward as a vector-env wrapper, for any training loop.

:class:`CuriosityReward` wraps a vector env whose sub-envs run synchronised episodes (a
:class:`~cc_envs.population.Population`, or a Gymnasium ``SyncVectorEnv`` of causal envs). It
records the curiosity features after every step; when every sub-env's episode ends on the same
step it splits the trajectories in two and pays the score to every sub-env. Every other step pays 0.
A degenerate split (a cluster too small, or the clusters nowhere told apart, e.g. no block moved)
pays ``degenerate_reward`` instead of the score's ``-inf``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from cc_envs.curiosity.curiosity import CausalCuriosity, CuriosityResult, curiosity_features
from cc_envs.features import select_features, validate_features


def _sub_env_attribute(env: VectorEnv, name: str, default: Any = None) -> Any:
    if hasattr(env, name):
        return getattr(env, name)
    get_attr = getattr(env, "get_attr", None)  # SyncVectorEnv, AsyncVectorEnv (not every VectorEnv)
    if get_attr is None:
        return default
    try:
        return get_attr(name)[0]
    except AttributeError:
        return default


class CuriosityReward(VectorWrapper):
    """Pay the causal-curiosity score of the whole population at the end of each episode.

    Parameters
    ----------
    env
        A vector env of causal envs with synchronised episodes (same length, no early
        termination) and next-step autoreset (Gymnasium's default).
    curiosity
        Metric, clustering, score and features.
    degenerate_reward
        What a degenerate split pays (finite): by default -1, the silhouette's minimum (the
        default score); the paper's score has no lower bound, so pick a value on its scale.

    The info dict of the final step carries, per sub-env (Gymnasium's vector-info convention,
    with ``_``-prefixed masks): ``curiosity_score`` (N,), ``curiosity_label`` (N,) the sub-env's
    bit, and ``curiosity_distances`` (N, N), row i the distances from sub-env i to all others;
    ``curiosity_score`` is the score itself (``-inf`` for a degenerate split), the reward is finite.
    ``last_result`` keeps the full :class:`~cc_envs.curiosity.curiosity.CuriosityResult`.
    """

    def __init__(
        self, env: VectorEnv, curiosity: CausalCuriosity | None = None, degenerate_reward: float = -1.0
    ) -> None:
        super().__init__(env)
        if isinstance(degenerate_reward, bool) or not (
            isinstance(degenerate_reward, (int, float)) and math.isfinite(degenerate_reward)
        ):
            raise ValueError(f"degenerate_reward must be a finite number, got {degenerate_reward!r}")
        self.degenerate_reward = float(degenerate_reward)
        self.curiosity = curiosity or CausalCuriosity()
        slices = _sub_env_attribute(env, "observation_slices")
        if slices is None:
            raise ValueError("CuriosityReward needs sub-envs with observation_slices (causal envs)")
        self._slices = dict(slices)
        self._derived = dict(_sub_env_attribute(env, "derived_features", {}) or {})
        default = _sub_env_attribute(env, "default_curiosity_features", tuple(self._slices))
        self.features = validate_features(
            curiosity_features(self.curiosity, default), self._slices, self._derived
        )
        self._buffer: list[np.ndarray] = []
        self._autoreset = False
        self.last_result: CuriosityResult | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env and clear the recorded trajectories."""
        self._buffer, self._autoreset = [], False
        # Gymnasium types VectorEnv.reset's seed as int | None; its vector envs take a list too.
        return self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]

    def step(self, actions: np.ndarray):
        """Step every sub-env; the reward is 0 except on the step that ends the episode."""
        obs, _, terminated, truncated, info = self.env.step(actions)
        n = self.num_envs
        rewards = np.zeros(n)
        if self._autoreset:  # this step reset the sub-envs (next-step autoreset): a new episode
            self._buffer, self._autoreset = [], False
            return obs, rewards, terminated, truncated, info
        self._buffer.append(np.array(obs, dtype=np.float64))
        done = np.logical_or(terminated, truncated)
        if done.any():
            if not done.all():
                raise RuntimeError(
                    "CuriosityReward needs synchronised episodes, but sub-envs "
                    f"{np.flatnonzero(done).tolist()} ended alone at step {len(self._buffer)}"
                )
            # Features are taken from the whole (N, T, obs_dim) episode: derived ones may use time.
            episode = np.stack(self._buffer, axis=1)
            result = self.curiosity.evaluate(
                select_features(episode, self.features, self._slices, self._derived)
            )
            self.last_result = result
            rewards[:] = result.score if math.isfinite(result.score) else self.degenerate_reward
            info = dict(info)
            mask = np.ones(n, dtype=bool)
            info["curiosity_score"], info["_curiosity_score"] = np.full(n, result.score), mask
            info["curiosity_label"], info["_curiosity_label"] = result.labels, mask
            info["curiosity_distances"], info["_curiosity_distances"] = result.distances, mask
            self._autoreset = True
        return obs, rewards, terminated, truncated, info
