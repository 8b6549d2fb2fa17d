"""Populations: N sub-envs of one env ID that differ only in their causal factors.

A :class:`Population` is a Gymnasium :class:`~gymnasium.vector.VectorEnv` (batched ``reset`` /
``step``; every sub-env keeps its own factors through autoreset because the factors live in the
sub-env) with the fast path of experiments, :meth:`Population.rollout`: open-loop plans applied to
every sub-env from the common start state, run by a :class:`~cc_envs.rollout.RolloutEngine`
(in this process, a process pool, or any :class:`concurrent.futures.Executor`).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Executor
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space

from cc_envs.checks import check_int
from cc_envs.core import CausalEnv, CEMSettings, FactorRelation
from cc_envs.factors import FactorValue
from cc_envs.features import DerivedFeature, select_features, validate_features
from cc_envs.rollout import RolloutEngine

__all__ = ["Population", "Trajectories", "make_population", "population_from_registry"]


@dataclass(frozen=True)
class Trajectories:
    """Observations of open-loop rollouts: every plan in every sub-env.

    Attributes
    ----------
    observations
        (P, N, T, obs_dim): the observation after every env step, T = H x ``action_repeat``.
    action_repeat
        Env steps each action is held.
    factors
        Ground-truth factor dict of each of the N sub-envs.
    observation_slices
        Name -> slice of the observation vector.
    derived_features
        Name -> function computing a derived feature (see :mod:`cc_envs.features`).
    """

    observations: np.ndarray
    action_repeat: int
    factors: list[dict[str, FactorValue]]
    observation_slices: Mapping[str, slice]
    derived_features: Mapping[str, DerivedFeature] = field(default_factory=dict)

    def features(self, spec: str | Sequence[str]) -> np.ndarray:
        """The named features of every trajectory, (P, N, T, F); see :mod:`cc_envs.features`."""
        return select_features(self.observations, spec, self.observation_slices, self.derived_features)


_COUNTING = threading.Lock()


class Population(VectorEnv):
    """N sub-envs of ``env_id``, one per factor dict; use :func:`make_population` to build one.

    Parameters
    ----------
    env_id
        A registered env ID whose env takes a ``factors`` kwarg.
    factors
        One factor dict per sub-env (validated; missing factors take their defaults).
    workers
        Processes, threads or tasks of :meth:`rollout` (default: one per core, or what the
        executor runs at once, at most N); 1 runs in this process. See
        :class:`~cc_envs.rollout.RolloutEngine`.
    executor
        A :class:`concurrent.futures.Executor` to submit rollout tasks to (a thread or process pool,
        :class:`~cc_envs.executors.RayExecutor`, :func:`~cc_envs.executors.dask_executor`); its
        lifetime is the caller's. Results equal those of the default path.
    env_kwargs
        Passed to every ``gym.make`` call.

    Attributes
    ----------
    engine
        The :class:`~cc_envs.rollout.RolloutEngine` behind :meth:`rollout` (``engine.backend``
        says where rollouts run).
    """

    def __init__(
        self,
        env_id: str,
        factors: Sequence[Mapping[str, FactorValue]],
        workers: int | None = None,
        executor: Executor | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        self.env_id = env_id
        self.env_kwargs: dict[str, Any] = dict(env_kwargs or {})
        if "factors" in self.env_kwargs:
            raise ValueError("pass per-sub-env factors as the factors list, not in env_kwargs")
        probe = gym.make(env_id, **self.env_kwargs)
        try:
            base = probe.unwrapped
            if not isinstance(base, CausalEnv):
                raise ValueError(f"{env_id} is not a causal env (its env is not a cc_envs.core.CausalEnv)")
            self.factor_space = base.factor_space
            if isinstance(factors, Mapping) or not isinstance(factors, Sequence):
                raise ValueError("factors must be a list of factor dicts, one per sub-env")
            self.factors: list[dict[str, FactorValue]] = [
                {**self.factor_space.default, **self.factor_space.validate(f, partial=True)} for f in factors
            ]
            if len(self.factors) < 2:
                raise ValueError(f"a population needs at least 2 sub-envs, got {len(self.factors)}")
            self.num_envs = len(self.factors)
            self.observation_slices: dict[str, slice] = dict(base.observation_slices)
            self.derived_features: dict[str, DerivedFeature] = dict(base.derived_features)
            self.default_curiosity_features: tuple[str, ...] = tuple(base.default_curiosity_features)
            self.experiment_defaults: CEMSettings = base.experiment_defaults
            self.factor_relations: dict[str, FactorRelation] = dict(base.factor_relations)
            self.frame_skip = getattr(base, "frame_skip", None)
            self.dt: float | None = getattr(base, "dt", None)
            """Duration of one env step in seconds (if the env says)."""
            self.single_observation_space = probe.observation_space
            self.single_action_space = probe.action_space
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
            self.action_space = batch_space(self.single_action_space, self.num_envs)
            self.metadata = {**probe.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
            self.spec = probe.spec
            self.render_mode = None
            self.rest_action: np.ndarray = np.asarray(base.rest_action(), dtype=probe.action_space.dtype)
            """(act_dim,) the action that leaves the sub-envs still after a reset (the env's
            ``rest_action()``)."""
        finally:
            probe.close()

        if workers is None:
            from cc_envs.executors import executor_capacity

            workers = executor_capacity(executor) or os.cpu_count() or 1
        self.workers = min(check_int("workers", workers, 1), self.num_envs)
        self.engine = RolloutEngine(env_id, self.env_kwargs, workers=self.workers, executor=executor)
        self._vector: SyncVectorEnv | None = None
        self.closed = False
        self.simulated_steps = 0
        """Env steps :meth:`rollout` has simulated so far, summed over sub-envs (the cost of a
        discovery; reset it to 0 to count one)."""

    # -- vector-env API (in this process) -----------------------------------------------------------
    @property
    def vector_env(self) -> SyncVectorEnv:
        """The in-process sub-envs behind ``reset``/``step`` (built on first use)."""
        if self._vector is None:
            fns = [partial(gym.make, self.env_id, factors=f, **self.env_kwargs) for f in self.factors]
            self._vector = SyncVectorEnv(fns, autoreset_mode=AutoresetMode.NEXT_STEP)
        return self._vector

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env; see :meth:`gymnasium.vector.VectorEnv.reset`."""
        return self.vector_env.reset(seed=seed, options=options)

    def step(self, actions: np.ndarray):
        """Step every sub-env with its row of ``actions`` (N, act_dim); autoresets on the next step."""
        return self.vector_env.step(actions)

    @contextmanager
    def executing_on(self, executor: Executor | None, workers: int | None = None) -> Iterator[Population]:
        """Within the block, :meth:`rollout` runs on ``executor`` (None: this population's own engine)
        in ``workers`` tasks (default: what the executor runs at once); the results are the same.
        The population's own engine is back afterwards; a caller's executor stays open."""
        if executor is None:
            yield self
            return
        own = self.engine
        self.engine = RolloutEngine(self.env_id, self.env_kwargs, workers=workers, executor=executor)
        try:
            yield self
        finally:
            self.engine.close()
            self.engine = own

    def close_extras(self, **kwargs: Any) -> None:
        if self._vector is not None:
            self._vector.close()
        self.engine.close()

    # -- experiments -----------------------------------------------------------------------------------
    def rollout(
        self,
        plans: np.ndarray,
        action_repeat: int = 1,
        indices: Sequence[int] | None = None,
    ) -> Trajectories:
        """Apply every plan open-loop to every sub-env from the common start state.

        Parameters
        ----------
        plans
            (H, act_dim) or (P, H, act_dim) actions inside the action space.
        action_repeat
            Env steps each action is held (>= 1).
        indices
            Sub-envs to use (default: all), in this order.

        Returns
        -------
        Trajectories
            Observations (P, n, H x action_repeat, obs_dim) for the n selected sub-envs.

        Raises
        ------
        ValueError
            For a plan of the wrong shape or action dimension, NaN/inf or out-of-bounds actions,
            ``action_repeat < 1``, or bad indices.
        RuntimeError
            If a worker process crashed (never hangs).
        """
        plans, action_repeat, factors = self._check_rollout(plans, action_repeat, indices)
        observations = self.engine.run(factors, plans, action_repeat)
        self._count(plans, factors, action_repeat)
        return Trajectories(
            observations=observations,
            action_repeat=action_repeat,
            factors=[dict(f) for f in factors],
            observation_slices=self.observation_slices,
            derived_features=self.derived_features,
        )

    def rollout_features(
        self,
        plans: np.ndarray,
        features: str | Sequence[str],
        action_repeat: int = 1,
        indices: Sequence[int] | None = None,
    ) -> np.ndarray:
        """:meth:`rollout`'s ``.features(features)``, computed where the rollouts run: only the
        features travel back from the workers (a small part of the observations, e.g. 3 of 45
        values per step for the block position). Bit-identical to ``rollout(...).features(...)``.

        Returns
        -------
        np.ndarray
            (P, n, H x action_repeat, F).

        Raises
        ------
        ValueError
            As :meth:`rollout`, and for an unknown feature name.
        """
        names = validate_features(features, self.observation_slices, self.derived_features)
        plans, action_repeat, factors = self._check_rollout(plans, action_repeat, indices)
        values = self.engine.run(factors, plans, action_repeat, features=names)
        self._count(plans, factors, action_repeat)
        return values

    def _check_rollout(
        self, plans: np.ndarray, action_repeat: int, indices: Sequence[int] | None
    ) -> tuple[np.ndarray, int, list[dict[str, FactorValue]]]:
        """The checked plans, action repeat and selected factor dicts of a rollout."""
        plans = self._check_plans(plans)
        action_repeat = check_int("action_repeat", action_repeat, 1)
        if indices is None:
            indices = list(range(self.num_envs))
        indices = [int(i) for i in indices]
        if not indices or min(indices) < 0 or max(indices) >= self.num_envs:
            raise ValueError(f"indices must be a non-empty list of sub-envs in [0, {self.num_envs})")
        return plans, action_repeat, [self.factors[i] for i in indices]

    def _count(self, plans: np.ndarray, factors: list[dict[str, FactorValue]], action_repeat: int) -> None:
        with _COUNTING:  # rollouts may come from several threads (the nodes of a tree level)
            self.simulated_steps += len(plans) * len(factors) * plans.shape[1] * action_repeat

    def _check_plans(self, plans: np.ndarray) -> np.ndarray:
        space = self.single_action_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"plans need a Box action space, got {space}")
        act_dim = space.shape[0]
        plans = np.asarray(plans, dtype=np.float64)
        if plans.ndim == 2:
            plans = plans[None]
        if plans.ndim != 3 or plans.shape[1] < 1 or plans.shape[0] < 1 or plans.shape[2] != act_dim:
            raise ValueError(
                f"plans must have shape (H, {act_dim}) or (P, H, {act_dim}) with H >= 1, got {plans.shape}"
            )
        if not np.isfinite(plans).all():
            raise ValueError("plans must be finite (no NaN or inf)")
        low, high = space.low, space.high
        if (plans < low).any() or (plans > high).any():
            raise ValueError(f"plan actions must lie in the action space [{low.min()}, {high.max()}]")
        return plans


def make_population(
    env_id: str,
    factors: Sequence[Mapping[str, FactorValue]] | None = None,
    num_envs: int | None = None,
    seed: int | np.random.Generator | None = None,
    workers: int | None = None,
    executor: Executor | None = None,
    **env_kwargs: Any,
) -> Population:
    """Build a :class:`Population` of ``env_id``.

    Parameters
    ----------
    env_id
        A registered causal env ID (e.g. ``"CausalMass-v0"``).
    factors
        One factor dict per sub-env. Default: the env's ``experiment_grid()`` (the paper's grid),
        or ``num_envs`` dicts sampled with ``seed`` from the env's training space (its factor
        space restricted to the paper's ranges) when ``num_envs`` is given.
    num_envs
        Number of sampled sub-envs (only without ``factors``, or equal to ``len(factors)``).
    seed
        Seed or Generator for sampling factors; experiments themselves have no randomness.
    workers, executor
        Where :meth:`Population.rollout` runs; see :class:`Population`.
    **env_kwargs
        Passed to every ``gym.make`` (e.g. ``frame_skip=1``, ``robot="pro"``).
    """
    if factors is None:
        # The grid and the training space are data of the env's class: no probe env is built.
        from cc_envs.core import factors_of

        make_only = {"max_episode_steps", "disable_env_checker"}  # gym.make's, not the env's
        declared = factors_of(env_id, **{k: v for k, v in env_kwargs.items() if k not in make_only})
        if num_envs is None:
            factors = [dict(f) for f in declared.experiment_grid]
        else:
            check_int("num_envs", num_envs, 2)
            factors = declared.training_space.sample(int(num_envs), np.random.default_rng(seed))
    elif num_envs is not None and num_envs != len(factors):
        raise ValueError(f"num_envs={num_envs} does not match the {len(factors)} factor dicts given")
    return Population(env_id, factors, workers=workers, executor=executor, env_kwargs=env_kwargs)


def population_from_registry(
    env_id: str,
    num_envs: int,
    factors: Sequence[Mapping[str, FactorValue]] | None = None,
    seed: int | np.random.Generator | None = None,
    workers: int | None = None,
    executor: Executor | None = None,
    **kwargs: Any,
) -> Population:
    """The vector entry point of every registered ID: ``gym.make_vec(env_id, num_envs=N,
    vectorization_mode="vector_entry_point", factors=[...])``.

    Gymnasium passes the ID's registered kwargs (and ``max_episode_steps``) with the caller's; the
    ones equal to the registered values are dropped, so the population's ``env_kwargs`` hold only
    what the caller changed. ``factors`` (one dict per sub-env; ``num_envs`` may be left at
    Gymnasium's default of 1 or must equal ``len(factors)``), else
    ``num_envs`` sub-envs sampled with ``seed`` from the env's training space, as in
    :func:`make_population`.
    """
    spec = gym.spec(env_id)
    registered = {**spec.kwargs, "max_episode_steps": spec.max_episode_steps}
    env_kwargs = {k: v for k, v in kwargs.items() if k not in registered or registered[k] != v}
    if factors is not None and num_envs == 1:  # Gymnasium's default: the factors say how many
        num_envs = len(factors)
    return make_population(env_id, factors, num_envs, seed, workers, executor, **env_kwargs)
