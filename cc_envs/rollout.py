"""The rollout engine: open-loop plans applied to many sub-envs, on a backend chosen explicitly.

Backends (:attr:`RolloutEngine.backend`):

``"executor"``
    Tasks submitted to a caller's :class:`concurrent.futures.Executor` (a thread or process pool,
    Ray, Dask); its lifetime is the caller's. ``workers`` sets how many tasks a rollout is split
    into. An env with a batched rollout runs it in every task, on the task's share.
``"batched"``
    No executor, and the env class declares a batched rollout for the env's arguments
    (:meth:`cc_envs.core.CausalEnv.batched_rollout_for`, given the ID's registered kwargs with the
    engine's over them; MuJoCo's ``mujoco.rollout`` for the walkers): one call in this process
    with ``workers`` C threads (threads over one call beat processes: nothing is pickled).
``"local"``
    Step by step in this process (``workers=1``).
``"processes"``
    A pool of ``workers`` spawned processes that the engine starts on first use and shuts down in
    :meth:`RolloutEngine.close` (``workers > 1``, the default: one per core).

Every task is pure, ``(env ID, kwargs, factor dicts, plans[, features]) -> observations`` (or only
the named features, computed in the worker), and starts each sub-env from its saved start state,
so results are bit-identical for every backend and any number of workers or tasks.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import threading
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import load_env_creator

from cc_envs.checks import check_int
from cc_envs.core import BatchedRollout, CausalEnv
from cc_envs.factors import FactorValue
from cc_envs.features import select_features

BACKENDS = ("executor", "batched", "local", "processes")


EXPERIMENT_SEED = 0
"""Every plan starts from a reset with this seed: a task that draws its start poses and goals from
the env's RNG (the transfer tasks) then starts every env of a population, and every plan, from the
same draw -- experiments compare envs that differ only in their factors."""


def run_plans(env: gym.Env, plans: np.ndarray, action_repeat: int) -> np.ndarray:
    """Apply every plan (P, H, act_dim) open-loop to ``env`` from its start state (a reset with
    :data:`EXPERIMENT_SEED`).

    Returns
    -------
    np.ndarray
        (P, H x action_repeat, obs_dim): the observation after every step.
    """
    num_plans, horizon, _ = plans.shape
    steps = horizon * action_repeat
    obs_shape = env.observation_space.shape
    if obs_shape is None:
        raise ValueError(f"run_plans needs an observation space with a shape, got {env.observation_space}")
    out = np.empty((num_plans, steps) + obs_shape)
    # The env's own RNG is left as it was: experiments in a user's env (``infer``) do not reseed it.
    base = env.unwrapped
    saved = base._np_random, base._np_random_seed
    try:
        for p in range(num_plans):
            env.reset(seed=EXPERIMENT_SEED)
            t = 0
            for action in plans[p]:
                for _ in range(action_repeat):
                    out[p, t] = env.step(action)[0]
                    t += 1
    finally:
        base._np_random, base._np_random_seed = saved
    return out


class EnvCache:
    """Unwrapped sub-envs by (env ID, kwargs, factors), built on first use and reused (every
    rollout restores the start state, so reuse changes no result)."""

    def __init__(self) -> None:
        self._envs: dict[str, gym.Env] = {}

    def get(self, env_id: str, env_kwargs: Mapping[str, Any], factors: Mapping[str, FactorValue]) -> gym.Env:
        key = json.dumps([env_id, dict(env_kwargs), dict(factors)], sort_keys=True, default=repr)
        env = self._envs.get(key)
        if env is None:
            import cc_envs  # noqa: F401  (registers the IDs in a fresh worker process)

            env = gym.make(env_id, factors=dict(factors), **env_kwargs).unwrapped
            self._envs[key] = env
        return env

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    def __del__(self) -> None:
        # A worker thread's cache goes when its thread ends (a caller's thread pool shut down):
        # its simulators go with it instead of staying connected until the process exits.
        self.close()


_POOL_LOCK = threading.Lock()
"""Guards the engines' own process pools: rollouts may be run from several threads at once."""

_WORKER = threading.local()
"""Each worker thread's own :class:`EnvCache`: two threads of one executor never share an env."""


def _worker_cache() -> EnvCache:
    cache = getattr(_WORKER, "cache", None)
    if cache is None:
        cache = _WORKER.cache = EnvCache()
    return cache


def batched_rollout_of(env_class: type, env_id: str, env_kwargs: Mapping[str, Any]) -> BatchedRollout | None:
    """The batched rollout ``env_class`` (``env_id``'s unwrapped class) declares for envs made with
    ``env_kwargs`` (:meth:`cc_envs.core.CausalEnv.batched_rollout_for`, given the ID's registered
    kwargs with ``env_kwargs`` over them), or None."""
    hook = getattr(env_class, "batched_rollout_for", None)
    if hook is None:
        return None
    batched: BatchedRollout | None = hook(**{**gym.spec(env_id).kwargs, **env_kwargs})
    return batched


def rollout_envs(
    envs: Sequence[gym.Env],
    plans: np.ndarray,
    action_repeat: int,
    threads: int,
    batched: BatchedRollout | None,
) -> np.ndarray:
    """(P, N, T, obs_dim) for ``envs``: the ``batched`` rollout (see :func:`batched_rollout_of`)
    where given and it applies to these envs, else step by step."""
    if batched is not None:
        observations = batched(envs, plans, action_repeat, threads)
        if observations is not None:
            return observations
    return np.stack([run_plans(env, plans, action_repeat) for env in envs], axis=1)


def envs_features(
    envs: Sequence[gym.Env], observations: np.ndarray, features: Sequence[str] | None
) -> np.ndarray:
    """``observations`` of ``envs`` (unwrapped, one class) as the named features, or whole (None)."""
    if features is None:
        return observations
    base = envs[0]
    if not isinstance(base, CausalEnv):
        raise ValueError(f"named features need causal envs (a cc_envs.core.CausalEnv), got {type(base)}")
    return select_features(observations, features, base.observation_slices, base.derived_features)


def rollout_task(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    factors: Sequence[Mapping[str, FactorValue]],
    plans: np.ndarray,
    action_repeat: int,
    features: Sequence[str] | None = None,
) -> np.ndarray:
    """One executor task: roll ``plans`` out in one sub-env per factor dict; (P, n, T, obs_dim), or
    (P, n, T, F) of the named ``features`` (computed in the worker: only they travel back)."""
    cache = _worker_cache()
    envs = [cache.get(env_id, env_kwargs, f) for f in factors]
    batched = batched_rollout_of(type(envs[0]), env_id, env_kwargs)
    return envs_features(envs, rollout_envs(envs, plans, action_repeat, 1, batched), features)


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: exit when the process that made the pool is gone.

    A pool's workers block on its task queue; if their parent is killed (SIGTERM, SIGKILL) rather
    than closed, nothing tells them, and they would linger holding memory and simulators.
    """
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _env_class(env_id: str, env_kwargs: Mapping[str, Any]) -> type:
    """The class of ``env_id``'s unwrapped env (from the registry; made once if the entry point is
    a function)."""
    entry_point = gym.spec(env_id).entry_point
    creator = load_env_creator(entry_point) if isinstance(entry_point, str) else entry_point
    if isinstance(creator, type):
        return creator
    probe = gym.make(env_id, **env_kwargs)
    try:
        return type(probe.unwrapped)
    finally:
        probe.close()


class RolloutEngine:
    """Runs rollouts of one env ID on one backend (see the module docstring).

    Parameters
    ----------
    env_id, env_kwargs
        What every sub-env is made from (``gym.make(env_id, factors=..., **env_kwargs)``).
    workers
        Processes (``"processes"``), C threads of a batched rollout, or tasks per rollout
        (``"executor"``). Default: one per core. 1 without an executor is ``"local"``.
    executor
        A caller's executor: the ``"executor"`` backend. ``workers`` defaults to what it can run at
        once where it says (:func:`cc_envs.executors.executor_capacity`).
    retries
        ``"processes"``: times the unfinished tasks of a rollout are run again in a new pool after a
        worker process died (a caller's executor retries by its own rules: Ray's task retries,
        Dask's allowed failures). Then the rollout raises, naming the task.
    """

    def __init__(
        self,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        workers: int | None = None,
        executor: Executor | None = None,
        retries: int = 2,
    ) -> None:
        if workers is None:
            from cc_envs.executors import executor_capacity

            workers = executor_capacity(executor) or os.cpu_count() or 1
        check_int("workers", workers, 1)
        if executor is not None and not isinstance(executor, Executor):
            raise ValueError(f"executor must be a concurrent.futures.Executor, got {executor!r}")
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.workers = int(workers)
        self.executor = executor
        self.retries = check_int("retries", retries, 0)
        # The executor's tasks ask the env class themselves, where they run.
        self._batched: BatchedRollout | None = (
            None if executor is not None
            else batched_rollout_of(_env_class(env_id, self.env_kwargs), env_id, self.env_kwargs)
        )
        if executor is not None:
            backend = "executor"
        elif self._batched is not None:
            backend = "batched"
        else:
            backend = "local" if workers == 1 else "processes"
        self.backend: str = backend
        """One of :data:`BACKENDS` (see the module docstring)."""
        self._local = EnvCache()
        self._pool: ProcessPoolExecutor | None = None

    def run(
        self,
        factors: Sequence[Mapping[str, FactorValue]],
        plans: np.ndarray,
        action_repeat: int,
        features: Sequence[str] | None = None,
    ) -> np.ndarray:
        """Observations (P, n, H x action_repeat, obs_dim) of every plan in one sub-env per factor dict,
        or only the named ``features`` (P, n, H x action_repeat, F) (see :mod:`cc_envs.features`),
        which tasks then compute where they run.

        Raises
        ------
        RuntimeError
            If a task failed or a worker process died (never hangs); the message names the error.
        """
        features = None if features is None else tuple(features)
        if self.backend in ("batched", "local"):
            envs = [self._local.get(self.env_id, self.env_kwargs, f) for f in factors]
            observations = rollout_envs(envs, plans, action_repeat, self.workers, self._batched)
            return envs_features(envs, observations, features)
        return self._run_tasks(list(factors), plans, action_repeat, features)

    def _executor(self) -> Executor:
        if self.executor is not None:
            return self.executor
        with _POOL_LOCK:  # several threads may run rollouts at once (the nodes of a tree level)
            return self._own_pool()

    def _own_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            # spawn: a forked child would inherit this process's pybullet clients and threads.
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool

    def _run_tasks(
        self,
        factors: list[Mapping[str, FactorValue]],
        plans: np.ndarray,
        action_repeat: int,
        features: tuple[str, ...] | None,
    ) -> np.ndarray:
        # Split the (plan, sub-env) grid evenly: by plans when there are enough (every task then
        # simulates all sub-envs, which also balances sub-envs of different cost), else by sub-envs.
        by_plans = len(plans) >= self.workers
        count = min(self.workers, len(plans) if by_plans else len(factors))
        tasks = []
        for chunk in np.array_split(np.arange(len(plans) if by_plans else len(factors)), count):
            task_factors = factors if by_plans else [factors[i] for i in chunk]
            tasks.append((task_factors, plans[chunk] if by_plans else plans))
        parts: list[np.ndarray | None] = [None] * len(tasks)
        for attempt in range(self.retries + 1):
            pending = [k for k, part in enumerate(parts) if part is None]
            executor = self._executor()
            futures = {}
            try:
                # Inside the try: once a pool has noticed a dead worker, submit itself raises.
                for k in pending:
                    task_factors, task_plans = tasks[k]
                    args = (self.env_id, self.env_kwargs, task_factors, task_plans, action_repeat, features)
                    futures[k] = executor.submit(rollout_task, *args)
                for k, future in futures.items():
                    parts[k] = future.result()
            except Exception as error:  # BrokenProcessPool and errors raised inside the tasks
                for future in futures.values():
                    future.cancel()
                failed = next(k for k in pending if parts[k] is None)
                broken = "BrokenProcessPool" in type(error).__name__
                if broken:
                    with _POOL_LOCK:  # a new pool is started for the retry or the next call
                        if self._pool is executor:
                            self._pool = None
                if broken and attempt < self.retries:
                    continue  # a worker process died: run the unfinished tasks again
                task_factors, task_plans = tasks[failed]
                raise RuntimeError(
                    f"population rollout failed in a worker: task {failed + 1} of {len(tasks)} "
                    f"({self.env_id}, {len(task_plans)} plan(s) x {len(task_factors)} sub-env(s), factors "
                    f"{list(task_factors)[:3]}{' ...' if len(task_factors) > 3 else ''}) after "
                    f"{attempt + 1} attempt(s): {error!r}"
                ) from error
            break
        finished = [part for part in parts if part is not None]
        if len(finished) != len(parts):  # not reached: every attempt finishes all its tasks or raises
            raise RuntimeError(f"population rollout left {len(parts) - len(finished)} task(s) unfinished")
        return np.concatenate(finished, axis=0 if by_plans else 1)

    def close(self) -> None:
        """Close the engine's own sub-envs and process pool (a caller's executor stays open)."""
        self._local.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
