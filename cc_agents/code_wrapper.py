"""The causal code z of an env's factors, appended to its observation (the paper's policy input).

:class:`CausalCode` never reads the ground truth into the observation: the code of the env's
current factors is what :func:`~cc_agents.inference.infer` returns when the tree's experiments are
run in a *twin* of the env -- an env of the tree's own ID and kwargs (its frame skip too) given the
same factors. Each distinct factor set is coded once and cached.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cc_agents.context import causal_base

if TYPE_CHECKING:  # the discovery stack (numba, SciPy) loads when a wrapper is built, not before
    from cc_agents.discovery import ExperimentTree

NOT_SPLIT = -1.0
"""The binary code's value at a level below a node that was not split."""
CODES = ("binary", "graded", "both")
"""What :class:`CausalCode` appends: the bits, the graded values, or the bits then the graded values."""


def _scene(env: gym.Env) -> tuple[type, Any, int]:
    """What makes two envs the same scene: the env class, the robot and the number of blocks."""
    base = env.unwrapped
    return type(base), getattr(base, "robot_name", None), getattr(base, "num_blocks", 1)


class CausalCode(gym.ObservationWrapper):
    """Append the causal code of the env's factors to every observation.

    The observation becomes ``obs ⊕ z``. With ``code="binary"`` (the paper's) z is one float per
    tree level, 0 or 1 (the branch taken at that level), :data:`NOT_SPLIT` below a node that was not
    split. With ``code="graded"`` it is each level's graded value (``infer(..., graded=True)``:
    signed by the bit, -1 and +1 at the node's cluster centres, unbounded beyond them) and
    :data:`~cc_agents.discovery.GRADED_NOT_SPLIT` (0.0, never a real graded value) below an
    unsplit node; ``code="both"`` appends the bits, then the graded values. ``z`` is what ``infer``
    gives a twin of the env -- ``gym.make(tree.env_id, **tree.env_kwargs)`` with the env's factors --
    so the policy sees what the experiments tell, never the factors themselves. The code is
    recomputed whenever the env's factors change (at a reset with ``options={"factors": ...}`` or by
    a schedule) and cached per factor set (:attr:`codes`).

    Parameters
    ----------
    env
        A causal env (``factors`` and ``factor_space`` on ``env.unwrapped``), e.g.
        ``gym.make("CausalTransferMass-v0")``.
    tree
        An :class:`~cc_agents.discovery.ExperimentTree` discovered on an env of the same scene
        (the same env class, robot and number of blocks), e.g. on ``CausalMass-v0`` for
        ``CausalTransferMass-v0``, whose factors include every factor of ``env``.
    code
        One of :data:`CODES`.
    substitutes
        A control, not for use: factor set (JSON, sorted keys, as :attr:`codes`' keys) -> the
        factor set whose code it gets instead (e.g. codes shuffled across the training sets).

    Raises
    ------
    ValueError
        If the tree comes from another scene, if ``env`` has a factor the tree's env does not
        vary, for an unknown ``code``, or (when coding) if a factor value lies outside the tree
        env's validity bounds.
    """

    def __init__(
        self,
        env: gym.Env,
        tree: ExperimentTree,
        code: str = "binary",
        substitutes: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        super().__init__(env)
        base = causal_base(env, "CausalCode")
        from cc_agents.discovery import ExperimentTree

        if not isinstance(tree, ExperimentTree):
            raise ValueError(f"tree must be an ExperimentTree, got {type(tree).__name__}")
        if code not in CODES:
            raise ValueError(f"unknown code {code!r}; choose one of {CODES}")
        self.tree = tree
        self.code = code
        self.substitutes = {k: dict(v) for k, v in (substitutes or {}).items()}
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"CausalCode needs a flat Box observation space, got {space}")
        self._twin = gym.make(tree.env_id, **tree.env_kwargs)
        try:
            if _scene(self._twin) != _scene(env):
                raise ValueError(
                    f"the tree was discovered on {tree.env_id}, another scene than this env's "
                    f"({_scene(self._twin)[0].__name__} vs {_scene(env)[0].__name__}, robot, blocks)"
                )
            from cc_agents.inference import check_simulator

            check_simulator(env, tree, "CausalCode")
            twin_factors = set(causal_base(self._twin, "CausalCode's twin").factor_space.names)
            missing = sorted(set(base.factor_space.names) - twin_factors)
            if missing:
                raise ValueError(
                    f"the tree cannot code factor(s) {missing}: {tree.env_id} varies only "
                    f"{sorted(twin_factors)}"
                )
        except BaseException:
            self._twin.close()  # a refused tree leaves no simulator behind
            raise
        levels = tree.levels
        low, high = [space.low], [space.high]
        if code in ("binary", "both"):
            low.append(np.full(levels, NOT_SPLIT))
            high.append(np.ones(levels))
        if code in ("graded", "both"):
            low.append(np.full(levels, -np.inf))
            high.append(np.full(levels, np.inf))
        self.observation_space = spaces.Box(
            np.concatenate(low).astype(space.dtype),
            np.concatenate(high).astype(space.dtype),
            dtype=space.dtype,
        )
        self.codes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        """Factor set (JSON, sorted keys) -> its bits (levels,) int64 and graded values (levels,)
        float64, for every set coded so far."""
        self._key: str | None = None
        self._z = np.zeros(self.observation_space.shape[0] - space.shape[0])

    def code_of(self, factors: dict[str, Any]) -> np.ndarray:
        """The bits (levels,) int64 of ``factors`` (cached): ``infer`` on the twin with them."""
        return self._coded(factors)[0]

    def graded_of(self, factors: dict[str, Any]) -> np.ndarray:
        """The graded values (levels,) float64 of ``factors`` (cached): ``infer(..., graded=True)``."""
        return self._coded(factors)[1]

    def z_of(self, factors: dict[str, Any]) -> np.ndarray:
        """What the wrapper appends for ``factors`` under its ``code`` (float64)."""
        bits, graded = self._coded(factors)
        parts = {"binary": [bits], "graded": [graded], "both": [bits, graded]}[self.code]
        return np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])

    def _coded(self, factors: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        key = json.dumps(factors, sort_keys=True)
        key = json.dumps(self.substitutes[key], sort_keys=True) if key in self.substitutes else key
        coded = self.codes.get(key)
        if coded is None:
            twin = causal_base(self._twin, "CausalCode's twin")
            twin.set_factors(**self._coding_factors(json.loads(key)))
            from cc_agents.inference import infer_both

            coded = infer_both(self._twin, self.tree)
            self.codes[key] = coded
        return coded

    def _coding_factors(self, factors: dict[str, Any]) -> dict[str, Any]:
        """The twin's factors for the env's: the env's factors, and for the twin's other factors the
        env's fixed block properties (a block env's size, shape) where it has them."""
        base = self.env.unwrapped
        properties = dict(getattr(base, "block_properties", {}))
        properties.update(factors)
        names = causal_base(self._twin, "CausalCode's twin").factor_space.names
        return {name: properties[name] for name in names if name in properties}

    def _current_z(self) -> np.ndarray:
        factors = causal_base(self.env, "CausalCode").factors
        key = json.dumps(factors, sort_keys=True)
        if key != self._key:
            self._z = self.z_of(factors)
            self._key = key
        return self._z

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([observation, self._current_z()]).astype(self.observation_space.dtype)

    def close(self) -> None:
        self._twin.close()
        super().close()
