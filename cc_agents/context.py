"""Wrappers that set and show an env's factors during training (CARL's contexts).

- :class:`FactorSchedule`: every reset draws the env's next factor set from a list, round robin or
  at random from a seeded generator (CARL's selectors), so a single env trains over many factors.
- :class:`VisibleFactors`: appends the *true* factors, each mapped onto [-1, 1] from its validity
  bounds (categorical ones by index), to the observation: the Oracle's input, CARL's "visible
  context", the upper reference for what a code z can capture.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cc_envs.core import CausalEnv

SCHEDULES = ("round_robin", "random")


def factor_key(factors: Mapping[str, Any]) -> str:
    """A factor set as a log key: ``"mass=0.1,size=0.05"`` (names sorted)."""
    return ",".join(f"{name}={factors[name]}" for name in sorted(factors))


def causal_base(env: gym.Env, who: str) -> CausalEnv:
    """``env.unwrapped``, checked to be a causal env (else a ``ValueError`` naming ``who``)."""
    base = env.unwrapped
    if not isinstance(base, CausalEnv):
        raise ValueError(f"{who} needs a causal env (a cc_envs.core.CausalEnv), got {type(base).__name__}")
    return base


class FactorSchedule(gym.Wrapper):
    """Set the env's factors at every reset from ``factor_sets``.

    ``"round_robin"`` takes the sets in order (starting at ``start``, so that the sub-envs of a
    vector env can be offset: sub-env i with ``start=i``); ``"random"`` draws one uniformly from a
    generator seeded with ``seed`` (a reset's own ``seed`` does not change the schedule). Factors
    passed in a reset's ``options`` win over the schedule for that reset. ``info["factors"]``
    reports the episode's factors as usual.

    Raises
    ------
    ValueError
        For an empty list, an unknown schedule, or a factor set the env rejects (checked up front).
    """

    def __init__(
        self,
        env: gym.Env,
        factor_sets: Sequence[Mapping[str, Any]],
        schedule: str = "round_robin",
        seed: int | None = None,
        start: int = 0,
    ) -> None:
        super().__init__(env)
        base = causal_base(env, "FactorSchedule")
        if schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule {schedule!r}; choose one of {SCHEDULES}")
        if not factor_sets:
            raise ValueError("factor_sets must hold at least one factor dict")
        self.factor_sets = [dict(base.factor_space.validate(dict(f), partial=True)) for f in factor_sets]
        self.schedule = schedule
        self._rng = np.random.default_rng(seed)
        self._next = int(start) % len(self.factor_sets)

    def next_factors(self) -> dict[str, Any]:
        """The factor set of the next episode (advances the schedule)."""
        if self.schedule == "random":
            return dict(self.factor_sets[int(self._rng.integers(len(self.factor_sets)))])
        factors = self.factor_sets[self._next]
        self._next = (self._next + 1) % len(self.factor_sets)
        return dict(factors)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        options = dict(options or {})
        scheduled = self.next_factors()
        options["factors"] = {**scheduled, **options.get("factors", {})}
        return self.env.reset(seed=seed, options=options)


class VisibleFactors(gym.ObservationWrapper):
    """Append the env's true factors, normalised to [-1, 1], to every observation (the Oracle).

    A continuous factor ``v`` in validity bounds ``[low, high]`` becomes ``2 (v - low) / (high -
    low) - 1``; a categorical one its choice index mapped the same way over ``[0, choices - 1]``.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base = causal_base(env, "VisibleFactors")
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"VisibleFactors needs a flat Box observation space, got {space}")
        self._factors = list(base.factor_space)
        n = len(self._factors)
        self.observation_space = spaces.Box(
            np.concatenate([space.low, -np.ones(n)]).astype(space.dtype),
            np.concatenate([space.high, np.ones(n)]).astype(space.dtype),
            dtype=space.dtype,
        )

    def normalised_factors(self) -> np.ndarray:
        """The env's current factors (n,) in [-1, 1], in factor-space order."""
        values = causal_base(self.env, "VisibleFactors").factors
        out = []
        for f in self._factors:
            if f.choices is not None:  # categorical
                index, top = f.choices.index(values[f.name]), max(len(f.choices) - 1, 1)
                out.append(2.0 * index / top - 1.0)
            else:
                assert f.low is not None and f.high is not None  # a continuous Factor has both bounds
                out.append(2.0 * (float(values[f.name]) - f.low) / (f.high - f.low) - 1.0)
        return np.asarray(out)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.concatenate([observation, self.normalised_factors()]).astype(self.observation_space.dtype)
