"""Stable-Baselines3 callbacks for training on causal envs (needs the ``rl`` extra).

Each is a ``BaseCallback``; SB3 calls ``_on_training_start`` once, ``_on_step`` after every vector
step (``self.num_timesteps`` counts steps x sub-envs; returning False stops training),
``_on_rollout_end`` before every policy update and ``_on_training_end`` once. They log through
SB3's logger (``self.logger.record``: stdout, CSV, TensorBoard as configured) and, given a
``log_path``, write their records as JSON (atomically) at every evaluation or at the training end.

- :class:`ZeroShotEvalCallback`: the policy on held-out factor sets every ``eval_every_timesteps`` steps (like
  SB3's ``EvalCallback``, grouped by factor set).
- :class:`FactorStatsCallback`: the training episodes' returns grouped by ``info["factors"]``.
- :class:`CuriosityLogCallback`: the population's score and split under ``CuriosityReward``.
- :class:`GoalDistanceCurriculum`: goals drawn ever farther from the block's start over training.
"""

from __future__ import annotations

import math
import os
import pickle
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from cc_agents.context import factor_key
from cc_agents.io import write_json_atomic
from cc_envs.checks import check_int, check_number

__all__ = [
    "CuriosityLogCallback",
    "FactorStatsCallback",
    "GoalDistanceCurriculum",
    "check_goal_curriculum",
    "PeriodicCheckpoint",
    "ReturnProgressBar",
    "ZeroShotEvalCallback",
    "evaluation_task",
    "run_episode",
]

EpisodeRecord = tuple[float, bool | None, float | None, dict[str, Any]]
"""One episode: its return, final ``is_success`` and ``goal_distance`` (None where not reported)
and the final values of the asked ``info`` keys."""


def _plain(value: Any) -> Any:
    """A JSON-ready value: numpy scalars and arrays as Python numbers and lists."""
    return value.tolist() if isinstance(value, (np.generic, np.ndarray)) else value


def run_episode(
    env: gym.Env,
    policy: Any,
    factors: Mapping[str, Any],
    seed: int,
    deterministic: bool = True,
    info_keys: Sequence[str] = (),
) -> EpisodeRecord:
    """One episode of ``policy`` (anything with SB3's ``predict``) in ``env`` reset with ``seed`` and
    ``options={"factors": factors}``: ``(return, is_success, goal_distance, {key: final info[key]})``."""
    obs, info = env.reset(seed=seed, options={"factors": dict(factors)})
    total, done = 0.0, False
    while not done:
        action, _ = policy.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        done = terminated or truncated
    success, distance = info.get("is_success"), info.get("goal_distance")
    return (
        total,
        None if success is None else bool(success),
        None if distance is None else float(distance),
        {key: _plain(info.get(key)) for key in info_keys},
    )


def evaluation_task(
    env: bytes,
    policy: bytes,
    factors: Mapping[str, Any],
    seeds: Sequence[int],
    deterministic: bool = True,
    info_keys: Sequence[str] = (),
) -> list[EpisodeRecord]:
    """One executor task of a zero-shot evaluation: :func:`run_episode` for every seed, with the
    pickled ``env`` and ``policy`` (SB3's policy module) rebuilt in the worker. Pure: the same
    arguments give the same records on any worker."""
    worker_env, worker_policy = pickle.loads(env), pickle.loads(policy)
    worker_policy.set_training_mode(False)
    try:
        return [run_episode(worker_env, worker_policy, factors, s, deterministic, info_keys) for s in seeds]
    finally:
        worker_env.close()


class ZeroShotEvalCallback(BaseCallback):
    """Evaluate the policy zero-shot on held-out factor sets every ``eval_every_timesteps`` steps.

    For every factor set of every test set, ``n_episodes`` episodes are run in ``eval_env`` (reset
    with ``options={"factors": ...}`` and seeds ``seed, seed + 1, ...``, so every evaluation sees
    the same start states and goals). Logged per test set: ``zero_shot/<set>/mean_return``,
    ``zero_shot/<set>/success_rate`` (where the env reports ``info["is_success"]``) and
    ``zero_shot/<set>/goal_distance`` (the mean final ``info["goal_distance"]``, where reported: a
    measure of the outcome that does not depend on the reward). :attr:`evaluations` holds one
    record per evaluation: ``timesteps`` and, per set and factor set, the episodes' returns,
    successes and final goal distances (None where not reported), the final values of ``info_keys``
    (``outcomes``: one dict per episode, where asked for), and ``final`` (the evaluation
    of the trained policy at the training end); written to ``<log_path>/zero_shot.json``. Records put in
    :attr:`evaluations` before training (a resumed run's) are kept, and the next evaluation comes
    ``eval_every_timesteps`` steps after the last of them.

    Parameters
    ----------
    eval_env
        A single (not vectorised) env with the policy's observation space, e.g.
        ``CausalCode(gym.make("CausalTransferMass-v0"), tree)``; its factors change per episode.
    test_sets
        Set name -> factor dicts, e.g. ``{"unseen_mass": [{"mass": 0.7}, {"mass": 0.75}]}``.
    eval_every_timesteps
        Evaluate when at least this many env steps (``num_timesteps``, summed over the sub-envs)
        passed since the last evaluation. (SB3's ``EvalCallback.eval_freq`` counts calls, i.e.
        steps of the vectorised env, a factor of ``n_envs`` fewer; this callback's ``eval_freq``
        keyword, which counted timesteps, is deprecated.)
    n_episodes
        Episodes per factor set.
    seed
        Seed of the first evaluation episode of every factor set.
    deterministic
        Use the policy's deterministic actions.
    log_path
        Folder for ``zero_shot.json`` (None: in memory only).
    final
        Also evaluate at the end of training.
    info_keys
        Keys of the last step's ``info`` to keep per episode, e.g. ``("first_lifted",)`` on
        ``CausalStackingTower-v0`` (None where the env does not report one).
    executor
        Run the episodes as tasks of this :class:`concurrent.futures.Executor` (a process pool, a
        :class:`~cc_envs.executors.RayExecutor`, a Dask executor): one :func:`evaluation_task` per
        factor set, carrying the pickled ``eval_env`` and policy. The records equal the in-process
        evaluation's (None: every episode in this process).
    """

    def __init__(
        self,
        eval_env: gym.Env,
        test_sets: Mapping[str, Sequence[Mapping[str, Any]]],
        eval_every_timesteps: int = 10_000,
        n_episodes: int = 5,
        seed: int = 0,
        deterministic: bool = True,
        log_path: str | os.PathLike | None = None,
        final: bool = True,
        info_keys: Sequence[str] = (),
        executor: Executor | None = None,
        verbose: int = 0,
        eval_freq: int | None = None,
    ) -> None:
        super().__init__(verbose)
        if eval_freq is not None:
            warnings.warn(
                "ZeroShotEvalCallback(eval_freq=...) is deprecated: it counts timesteps, not calls as "
                "SB3's EvalCallback.eval_freq does; pass eval_every_timesteps",
                DeprecationWarning,
                stacklevel=2,
            )
            eval_every_timesteps = eval_freq
        if executor is not None and not isinstance(executor, Executor):
            raise ValueError(f"executor must be a concurrent.futures.Executor, got {executor!r}")
        if not test_sets or any(not sets for sets in test_sets.values()):
            raise ValueError("test_sets must map each set name to at least one factor dict")
        eval_every_timesteps = check_int("eval_every_timesteps", eval_every_timesteps, 1)
        n_episodes = check_int("n_episodes", n_episodes, 1)
        self.eval_env = eval_env
        self.test_sets = {name: [dict(f) for f in sets] for name, sets in test_sets.items()}
        self.eval_every_timesteps, self.n_episodes, self.seed = eval_every_timesteps, n_episodes, seed
        self.deterministic, self.final = deterministic, final
        self.log_path = None if log_path is None else Path(log_path)
        self.info_keys = tuple(info_keys)
        self.executor = executor
        self.evaluations: list[dict[str, Any]] = []
        self._last = 0

    def _on_training_start(self) -> None:
        # A resumed run keeps its earlier evaluations: count from the last one.
        self._last = max((int(e["timesteps"]) for e in self.evaluations), default=self.num_timesteps)

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.eval_every_timesteps:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        # An evaluation from _on_step at the last step ran before the last policy update.
        if self.final:
            self.evaluate(final=True)

    def episode(self, factors: Mapping[str, Any], seed: int) -> tuple[float, bool | None, float | None]:
        """One episode of the current policy on ``factors``: its return, final ``is_success`` and
        final ``goal_distance`` (None where the env does not report them)."""
        total, success, distance, _ = self._episode_record(factors, seed)
        return total, success, distance

    def _episode_record(self, factors: Mapping[str, Any], seed: int) -> EpisodeRecord:
        """:meth:`episode`'s values and the last info's ``info_keys``."""
        return run_episode(self.eval_env, self.model, factors, seed, self.deterministic, self.info_keys)

    def _records(self) -> list[list[list[EpisodeRecord]]]:
        """Per test set, per factor set, the episodes (seeds ``seed, seed + 1, ...``)."""
        seeds = [self.seed + e for e in range(self.n_episodes)]
        sets = list(self.test_sets.values())
        if self.executor is None:
            return [[[self._episode_record(f, s) for s in seeds] for f in group] for group in sets]
        env, policy = pickle.dumps(self.eval_env), pickle.dumps(self.model.policy)
        args = (seeds, self.deterministic, self.info_keys)
        submit = self.executor.submit
        futures = [[submit(evaluation_task, env, policy, f, *args) for f in group] for group in sets]
        out: list[list[list[EpisodeRecord]]] = []
        for group, row in zip(sets, futures):
            out.append([])
            for factors, future in zip(group, row):
                try:
                    out[-1].append(future.result())
                except Exception as error:
                    for pending in (f for r in futures for f in r):
                        pending.cancel()
                    raise RuntimeError(
                        f"zero-shot evaluation failed in a worker on factors {factors} (seeds {seeds}): "
                        f"{error!r}"
                    ) from error
        return out

    def record(self, timesteps: int, final: bool = False) -> dict[str, Any]:
        """One evaluation of the policy of :attr:`model` (set by training, or by ``init_callback``
        with a loaded model), neither logged nor kept: ``timesteps``, ``final`` and, per test set,
        one row per factor set (``factors``, ``returns``, ``successes``, ``goal_distances`` and,
        with ``info_keys``, ``outcomes``). :meth:`evaluate` and
        :func:`~cc_agents.transfer.evaluate_run` both build their records here."""
        record: dict[str, Any] = {"timesteps": int(timesteps), "final": final, "sets": {}}
        for (name, sets), per_set in zip(self.test_sets.items(), self._records()):
            rows = []
            for factors, episodes in zip(sets, per_set):
                row = {
                    "factors": factors,
                    "returns": [r for r, _, _, _ in episodes],
                    "successes": [s for _, s, _, _ in episodes],
                    "goal_distances": [d for _, _, d, _ in episodes],
                }
                if self.info_keys:
                    row["outcomes"] = [o for _, _, _, o in episodes]
                rows.append(row)
            record["sets"][name] = rows
        return record

    def evaluate(self, final: bool = False) -> dict[str, Any]:
        """Evaluate now (:meth:`record`); logs, appends to :attr:`evaluations` and writes the JSON."""
        self._last = self.num_timesteps
        record = self.record(self.num_timesteps, final)
        for name, rows in record["sets"].items():
            returns = [r for row in rows for r in row["returns"]]
            successes = [s for row in rows for s in row["successes"] if s is not None]
            distances = [d for row in rows for d in row["goal_distances"] if d is not None]
            self.logger.record(f"zero_shot/{name}/mean_return", float(np.mean(returns)))
            if successes:
                self.logger.record(f"zero_shot/{name}/success_rate", float(np.mean(successes)))
            if distances:
                self.logger.record(f"zero_shot/{name}/goal_distance", float(np.mean(distances)))
        self.evaluations.append(record)
        if self.log_path is not None:
            write_json_atomic(self.log_path / "zero_shot.json", {"evaluations": self.evaluations})
        return record


class FactorStatsCallback(BaseCallback):
    """Training episodes' returns, lengths and successes grouped by their ``info["factors"]``.

    Episodes are followed per sub-env from ``rewards`` and ``dones`` (or taken from SB3's
    ``Monitor`` record, ``info["episode"]``, where there is one); an episode is filed under
    the factors in its last info (the ended episode's, with SB3's own vec envs and
    :class:`~cc_agents.sb3_bridge.SB3VecEnv`). At every rollout end each factor set's mean return
    over the rollout's finished episodes is logged as ``factors/<key>/mean_return``
    (:func:`factor_key`). :attr:`episodes` maps each key to its episodes
    (``return``, ``length``, ``success``, ``timesteps``); written to
    ``<log_path>/factor_stats.json`` at the training end.
    """

    def __init__(self, log_path: str | os.PathLike | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.log_path = None if log_path is None else Path(log_path)
        self.episodes: dict[str, list[dict[str, Any]]] = {}
        self._returns: np.ndarray = np.zeros(0)
        self._lengths: np.ndarray = np.zeros(0, dtype=np.int64)
        self._rollout: dict[str, list[float]] = {}

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self._returns, self._lengths = np.zeros(n), np.zeros(n, dtype=np.int64)

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64)
        dones = np.asarray(self.locals["dones"], dtype=bool)
        self._returns += rewards
        self._lengths += 1
        for i in np.flatnonzero(dones):
            info = self.locals["infos"][i]
            factors = info.get("factors")
            if factors is not None:
                key = factor_key(factors)
                success = info.get("is_success")
                # A Monitor's record is the env's own reward, also under a reward-normalising VecEnv.
                episode = info.get("episode", {"r": self._returns[i], "l": self._lengths[i]})
                self.episodes.setdefault(key, []).append(
                    {
                        "return": float(episode["r"]),
                        "length": int(episode["l"]),
                        "success": None if success is None else bool(success),
                        "timesteps": int(self.num_timesteps),
                    }
                )
                self._rollout.setdefault(key, []).append(float(episode["r"]))
            self._returns[i], self._lengths[i] = 0.0, 0
        return True

    def _on_rollout_end(self) -> None:
        for key, returns in self._rollout.items():
            self.logger.record(f"factors/{key}/mean_return", float(np.mean(returns)))
        self._rollout = {}

    def _on_training_end(self) -> None:
        if self.log_path is not None:
            write_json_atomic(self.log_path / "factor_stats.json", {"episodes": self.episodes})


class CuriosityLogCallback(BaseCallback):
    """The curiosity under :class:`~cc_envs.curiosity.CuriosityReward`, one record per episode.

    At each synchronised episode end the infos carry every sub-env's ``curiosity_score`` and
    ``curiosity_label``; this logs ``curiosity/score`` and ``curiosity/fraction_in_cluster_1`` and
    keeps :attr:`history` (``timesteps``, ``score``, ``labels``), written to
    ``<log_path>/curiosity.json`` at the training end. A degenerate split (score ``-inf``; the
    wrapper pays its ``degenerate_reward``) is recorded as ``score`` None and not logged.
    """

    def __init__(self, log_path: str | os.PathLike | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.log_path = None if log_path is None else Path(log_path)
        self.history: list[dict[str, Any]] = []

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        if "curiosity_score" in infos[0]:
            labels = [int(info["curiosity_label"]) for info in infos]
            score = float(infos[0]["curiosity_score"])
            finite = math.isfinite(score)
            self.history.append(
                {"timesteps": int(self.num_timesteps), "score": score if finite else None, "labels": labels}
            )
            if finite:
                self.logger.record("curiosity/score", score)
            self.logger.record("curiosity/fraction_in_cluster_1", float(np.mean(labels)))
        return True

    def _on_training_end(self) -> None:
        if self.log_path is not None:
            write_json_atomic(self.log_path / "curiosity.json", {"history": self.history})


class ReturnProgressBar(BaseCallback):
    """A tqdm bar over the training steps, with the mean return of the last ``window`` episodes.

    Episode returns come from SB3's ``Monitor``/``VecMonitor`` (``info["episode"]["r"]``). The bar
    counts from the model's ``num_timesteps`` at the training start (a resumed run's) to ``total``.
    """

    def __init__(self, total: int, window: int = 20, description: str = "training", verbose: int = 0) -> None:
        super().__init__(verbose)
        self.total, self.window, self.description = int(total), int(window), description
        self._bar: Any = None
        self._returns: list[float] = []

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(
            total=self.total, initial=int(self.num_timesteps), desc=self.description, unit="step"
        )

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:
                self._returns = (self._returns + [float(episode["r"])])[-self.window :]
        self._bar.update(self.training_env.num_envs)
        if self._returns:
            self._bar.set_postfix_str(f"return {np.mean(self._returns):.1f}", refresh=False)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class PeriodicCheckpoint(BaseCallback):
    """Call ``save(model)`` after the first policy update that follows every ``every`` steps.

    It saves at a rollout's start, so the saved model has trained on every step it counts. The
    training loop of :mod:`cc_agents.transfer` saves the model and its callbacks' records here, so
    that a run cut off (killed, or a session's end) resumes from its last checkpoint.
    """

    def __init__(self, every: int, save: Any, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.every, self.save = check_int("every", every, 1), save
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = int(self.num_timesteps)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self._last >= self.every:
            self._last = int(self.num_timesteps)
            self.save(self.model)


def check_goal_curriculum(start: float, end: float, steps: int) -> tuple[float, float, int]:
    """``(start, end, steps)`` of a goal-distance curriculum as floats and an int, or a ``ValueError``
    unless ``0 < start <= end`` (m) and ``steps >= 1``."""
    first, last = check_number("start", start, 0.0), check_number("end", end, 0.0)
    if not 0.0 < first <= last:
        raise ValueError(f"goal_curriculum needs 0 < start <= end, got ({start}, {end}, {steps})")
    return first, last, check_int("steps", steps, 1)


class GoalDistanceCurriculum(BaseCallback):
    """A curriculum of goal distances on the TriFinger goal tasks (``CausalTransferMass-v0``, ...).

    At the training start and at every rollout's start it sets the training envs' ``goal_distance``
    (``env_method("set_goal_distance", d)``; goals are redrawn until within ``d`` m of the block's
    start) to ``start`` m at step 0, growing linearly to ``end`` m at ``steps`` env steps and kept
    there. It depends on ``num_timesteps`` alone, so a resumed run goes on where it was. The value
    set is :attr:`distance` and is logged as ``curriculum/goal_distance``; evaluation envs keep
    their own goals (the task itself).

    Parameters
    ----------
    start, end
        The first and the last largest goal distance (m), ``0 < start <= end``.
    steps
        Env steps (``num_timesteps``, summed over sub-envs) over which it grows.
    """

    def __init__(self, start: float, end: float, steps: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.start, self.end, self.steps = check_goal_curriculum(start, end, steps)
        self.distance: float | None = None

    def distance_at(self, timesteps: int) -> float:
        """The largest goal distance (m) after ``timesteps`` env steps."""
        fraction = min(max(timesteps, 0) / self.steps, 1.0)
        return self.start + fraction * (self.end - self.start)

    def _apply(self) -> None:
        distance = self.distance_at(self.num_timesteps)
        if distance != self.distance:
            self.training_env.env_method("set_goal_distance", distance)
            self.distance = distance
        self.logger.record("curriculum/goal_distance", distance)

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        return True
