"""Populations: N sub-envs of one env ID that differ only in their causal factors.

A :class:`Population` is a Gymnasium :class:`~gymnasium.vector.VectorEnv` (batched ``reset`` /
``step``; every sub-env keeps its own factors through autoreset because the factors live in the
sub-env) and has the fast path of experiments, :meth:`Population.rollout`: open-loop plans applied
to every sub-env from the common start state, spread over worker processes.

The worker seam is a :class:`concurrent.futures.Executor`: rollouts are submitted as pure tasks
``(env spec, factor dicts, plans) -> observations``, so any executor that runs picklable callables
(a process pool by default; a Ray or Dask executor) can carry them. Every task starts each sub-env
from its saved start state, so results are bit-identical for any number of workers.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space

from cc_envs.core import CEMSettings
from cc_envs.factors import FactorValue
from cc_envs.features import DerivedFeature, select_features


@dataclass(frozen=True)
class Trajectories:
    """Observations of open-loop rollouts: every plan in every sub-env.

    Attributes
    ----------
    observations
        (P, N, T, obs_dim): the observation after every env step, T = H x ``action_repeat``.
    plans
        (P, H, act_dim): the plans, one action per block of ``action_repeat`` steps.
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
    plans: np.ndarray
    action_repeat: int
    factors: list[dict[str, FactorValue]]
    observation_slices: Mapping[str, slice]
    derived_features: Mapping[str, DerivedFeature] = field(default_factory=dict)

    def features(self, spec: str | Sequence[str]) -> np.ndarray:
        """The named features of every trajectory, (P, N, T, F); see :mod:`cc_envs.features`."""
        return select_features(self.observations, spec, self.observation_slices, self.derived_features)


def _env_key(env_id: str, env_kwargs: Mapping[str, Any], factors: Mapping[str, FactorValue]) -> str:
    return json.dumps([env_id, dict(env_kwargs), dict(factors)], sort_keys=True, default=repr)


_WORKER_ENVS: dict[str, gym.Env] = {}
"""Sub-envs built by this process for rollout tasks, reused across tasks (state is restored)."""


def _worker_env(env_id: str, env_kwargs: Mapping[str, Any], factors: Mapping[str, FactorValue]) -> gym.Env:
    key = _env_key(env_id, env_kwargs, factors)
    env = _WORKER_ENVS.get(key)
    if env is None:
        import cc_envs  # noqa: F401  (registers the IDs in a fresh worker process)

        env = gym.make(env_id, factors=dict(factors), **env_kwargs).unwrapped
        _WORKER_ENVS[key] = env
    return env


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: exit when the process that made the pool is gone.

    A pool's workers block on its task queue; if their parent is killed (SIGTERM, SIGKILL) rather
    than closed, nothing tells them, and they would linger holding memory and simulators.
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def run_plans(env: gym.Env, plans: np.ndarray, action_repeat: int) -> np.ndarray:
    """Apply every plan (P, H, act_dim) open-loop to ``env`` from its start state.

    Returns
    -------
    np.ndarray
        (P, H x action_repeat, obs_dim): the observation after every step.
    """
    num_plans, horizon, _ = plans.shape
    steps = horizon * action_repeat
    out = np.empty((num_plans, steps) + env.observation_space.shape)
    for p in range(num_plans):
        env.reset()
        t = 0
        for action in plans[p]:
            for _ in range(action_repeat):
                out[p, t] = env.step(action)[0]
                t += 1
    return out


def rollout_task(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    factors: Sequence[Mapping[str, FactorValue]],
    plans: np.ndarray,
    action_repeat: int,
) -> np.ndarray:
    """One executor task: roll ``plans`` out in one sub-env per factor dict; (P, n, T, obs_dim)."""
    results = [run_plans(_worker_env(env_id, env_kwargs, f), plans, action_repeat) for f in factors]
    return np.stack(results, axis=1)


class Population(VectorEnv):
    """N sub-envs of ``env_id``, one per factor dict; use :func:`make_population` to build one.

    Parameters
    ----------
    env_id
        A registered env ID whose env takes a ``factors`` kwarg.
    factors
        One factor dict per sub-env (validated; missing factors take their defaults).
    workers
        Processes for :meth:`rollout` (default: one per core, at most N). 1 runs in this process.
    executor
        An executor to submit rollout tasks to instead of the built-in process pool (e.g. a Ray
        or Dask executor); its lifetime is the caller's. ``workers`` then sets the task count.
    env_kwargs
        Passed to every ``gym.make`` call.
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
            for attribute in ("factor_space", "observation_slices"):
                if not hasattr(base, attribute):
                    raise ValueError(f"{env_id} is not a causal env: its unwrapped env has no {attribute!r}")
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
            self.derived_features: dict[str, DerivedFeature] = dict(getattr(base, "derived_features", {}))
            self.default_curiosity_features: tuple[str, ...] = tuple(
                getattr(base, "default_curiosity_features", tuple(self.observation_slices))
            )
            self.experiment_defaults: CEMSettings = getattr(base, "experiment_defaults", CEMSettings())
            self.frame_skip = getattr(base, "frame_skip", None)
            self.dt: float | None = getattr(base, "dt", None)
            """Duration of one env step in seconds (if the env says)."""
            self._batched_rollout = getattr(type(base), "batched_rollout", None)
            self.single_observation_space = probe.observation_space
            self.single_action_space = probe.action_space
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
            self.action_space = batch_space(self.single_action_space, self.num_envs)
            self.metadata = {**probe.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}
            self.spec = probe.spec
            self.render_mode = None
            self.rest_action: np.ndarray = self._rest_action(probe)
            """(act_dim,) the action that leaves the robot still after a reset: the env's
            ``hold_action()`` where it has one, else the middle of the action space (zero torque)."""
        finally:
            probe.close()

        if workers is None:
            workers = os.cpu_count() or 1
        if not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers must be an int >= 1, got {workers!r}")
        self.workers = int(min(workers, self.num_envs))
        self._external_executor = executor
        self._pool: ProcessPoolExecutor | None = None
        self._local_rollout_envs: list[gym.Env] | None = None
        self._vector: SyncVectorEnv | None = None
        self.closed = False

    # -- vector-env API (in this process) -----------------------------------------------------------
    @property
    def vector_env(self) -> SyncVectorEnv:
        """The in-process sub-envs behind ``reset``/``step`` (built on first use)."""
        if self._vector is None:
            fns = [partial(gym.make, self.env_id, factors=f, **self.env_kwargs) for f in self.factors]
            self._vector = SyncVectorEnv(fns, autoreset_mode=AutoresetMode.NEXT_STEP)
        return self._vector

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env; see :meth:`gymnasium.vector.VectorEnv.reset`."""
        return self.vector_env.reset(seed=seed, options=options)

    def step(self, actions: np.ndarray):
        """Step every sub-env with its row of ``actions`` (N, act_dim); autoresets on the next step."""
        return self.vector_env.step(actions)

    def close_extras(self, **kwargs: Any) -> None:
        if self._vector is not None:
            self._vector.close()
        for env in self._local_rollout_envs or []:
            env.close()
        self._local_rollout_envs = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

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
        plans = self._check_plans(plans)
        if (
            isinstance(action_repeat, bool)
            or not isinstance(action_repeat, (int, np.integer))
            or action_repeat < 1
        ):
            raise ValueError(f"action_repeat must be an int >= 1, got {action_repeat!r}")
        action_repeat = int(action_repeat)
        if indices is None:
            indices = list(range(self.num_envs))
        indices = [int(i) for i in indices]
        if not indices or min(indices) < 0 or max(indices) >= self.num_envs:
            raise ValueError(f"indices must be a non-empty list of sub-envs in [0, {self.num_envs})")
        factors = [self.factors[i] for i in indices]
        observations = None
        if self._batched_rollout is not None and self._external_executor is None:
            # The env's own batched engine (MuJoCo: one mujoco.rollout call, C threads).
            envs = [self._local_envs()[i] for i in indices]
            observations = self._batched_rollout(envs, plans, action_repeat, self.workers)
        if observations is not None:
            pass
        elif self.workers == 1 and self._external_executor is None:
            observations = self._rollout_here(indices, plans, action_repeat)
        else:
            observations = self._rollout_workers(factors, plans, action_repeat)
        return Trajectories(
            observations=observations,
            plans=plans,
            action_repeat=action_repeat,
            factors=[dict(f) for f in factors],
            observation_slices=self.observation_slices,
            derived_features=self.derived_features,
        )

    def _check_plans(self, plans: np.ndarray) -> np.ndarray:
        act_dim = self.single_action_space.shape[0]
        plans = np.asarray(plans, dtype=np.float64)
        if plans.ndim == 2:
            plans = plans[None]
        if plans.ndim != 3 or plans.shape[1] < 1 or plans.shape[0] < 1 or plans.shape[2] != act_dim:
            raise ValueError(
                f"plans must have shape (H, {act_dim}) or (P, H, {act_dim}) with H >= 1, got {plans.shape}"
            )
        if not np.isfinite(plans).all():
            raise ValueError("plans must be finite (no NaN or inf)")
        low, high = self.single_action_space.low, self.single_action_space.high
        if (plans < low).any() or (plans > high).any():
            raise ValueError(f"plan actions must lie in the action space [{low.min()}, {high.max()}]")
        return plans

    def _local_envs(self) -> list[gym.Env]:
        if self._local_rollout_envs is None:
            self._local_rollout_envs = [
                gym.make(self.env_id, factors=f, **self.env_kwargs).unwrapped for f in self.factors
            ]
        return self._local_rollout_envs

    def _rollout_here(self, indices: list[int], plans: np.ndarray, action_repeat: int) -> np.ndarray:
        envs = self._local_envs()
        return np.stack([run_plans(envs[i], plans, action_repeat) for i in indices], axis=1)

    def _executor(self) -> Executor:
        if self._external_executor is not None:
            return self._external_executor
        if self._pool is None:
            # spawn: a forked child would inherit this process's pybullet clients and threads.
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=context,
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool

    @staticmethod
    def _rest_action(probe: gym.Env) -> np.ndarray:
        space = probe.action_space
        hold = getattr(probe.unwrapped, "hold_action", None)
        if callable(hold):
            probe.reset()
            return np.asarray(hold(), dtype=space.dtype)
        return ((space.low + space.high) / 2).astype(space.dtype)

    def _rollout_workers(self, factors: list[dict], plans: np.ndarray, action_repeat: int) -> np.ndarray:
        # Split the (plan, sub-env) grid evenly: by plans when there are enough (every worker then
        # simulates all sub-envs, which also balances sub-envs of different cost), else by sub-envs.
        by_plans = len(plans) >= self.workers
        count = min(self.workers, len(plans) if by_plans else len(factors))
        executor = self._executor()
        futures = []
        try:
            # Inside the try: once the pool has noticed a dead worker, submit itself raises.
            for chunk in np.array_split(np.arange(len(plans) if by_plans else len(factors)), count):
                task_factors = factors if by_plans else [factors[i] for i in chunk]
                task_plans = plans[chunk] if by_plans else plans
                futures.append(
                    executor.submit(
                        rollout_task, self.env_id, self.env_kwargs, task_factors, task_plans, action_repeat
                    )
                )
            parts = [future.result() for future in futures]
        except Exception as error:  # BrokenProcessPool and errors raised inside the tasks
            for future in futures:
                future.cancel()
            if self._pool is not None and "BrokenProcessPool" in type(error).__name__:
                self._pool = None  # a new pool is started on the next call
            raise RuntimeError(f"population rollout failed in a worker: {error!r}") from error
        return np.concatenate(parts, axis=0 if by_plans else 1)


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
        probe = gym.make(env_id, **env_kwargs)
        base = probe.unwrapped
        if num_envs is None:
            if not hasattr(base, "experiment_grid"):
                probe.close()
                raise ValueError(f"{env_id} has no experiment_grid(); pass factors or num_envs")
            factors = base.experiment_grid()
        else:
            if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 2:
                probe.close()
                raise ValueError(f"num_envs must be an int >= 2, got {num_envs!r}")
            space = getattr(base, "training_space", base.factor_space)
            factors = space.sample(int(num_envs), np.random.default_rng(seed))
        probe.close()
    elif num_envs is not None and num_envs != len(factors):
        raise ValueError(f"num_envs={num_envs} does not match the {len(factors)} factor dicts given")
    return Population(env_id, factors, workers=workers, executor=executor, env_kwargs=env_kwargs)
