"""One downstream run: a planner on a task, its curve, its final plan on seen and unseen masses, its files.

:func:`run_downstream` writes into its output folder:

- ``curve.csv``: one row per CEM iteration, ``iteration``, ``timesteps``, ``reward_best``,
  ``reward_mean`` and ``reward_best_so_far`` (see :class:`~cc_agents.downstream.PlanningResult`);
- ``curve.png``: the curve against timesteps;
- ``result.json``: the settings, the curve, the timesteps (and, for Curious, the discovery's on
  their own line), the final plan and its reward per mass on the training and the unseen masses,
  how far each block got along its goal, Curious's zero-shot reward (its discovered plan before
  any fine-tuning) on both, and the same for the robot left at rest (the task's floor);
- ``tree.json``: Curious's discovered tree (given, or discovered on the Mass scene with the seed);
- ``final_light.gif`` and ``final_heavy.gif``: the final plan on the lightest and heaviest block.

Files are written atomically; a finished folder is not overwritten (another ``out`` is needed).
"""

from __future__ import annotations

import csv
import io
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.discovery import ExperimentTree, discover
from cc_agents.downstream.planners import discovery_timesteps, evaluate_plan, plan_task
from cc_agents.downstream.settings import DISCOVERY_ENV, TASK_ENVS, DownstreamSettings, check_planner
from cc_agents.io import write_atomic, write_json_atomic
from cc_agents.progress import ProgressFactory
from cc_envs import make_population
from cc_envs.manipulation.downstream_tasks import FINGERTIP_FRICTION, SPLITS
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR, scene_class

CURVE_COLUMNS = ("iteration", "timesteps", "reward_best", "reward_mean", "reward_best_so_far")
"""The columns of ``curve.csv``."""


def task_env(task: str) -> str:
    """The env ID of a task name (``"lifting"``, ``"travel"``), or a ``ValueError`` naming them."""
    if task not in TASK_ENVS:
        raise ValueError(f"unknown downstream task {task!r}; choose one of {sorted(TASK_ENVS)}")
    return TASK_ENVS[task]


def curious_tree(
    seed: int,
    workers: int | None = None,
    progress: bool | ProgressFactory = True,
    executor: Executor | None = None,
    simulator: str = DEFAULT_SIMULATOR,
) -> ExperimentTree:
    """Curious's pre-training: a one-level tree on the Mass grid (``CausalMass-v0`` with the tasks'
    fingertip friction and ``simulator``, so that the discovered plan meets the same physics),
    default settings."""
    population = make_population(
        DISCOVERY_ENV,
        workers=workers,
        executor=executor,
        fingertip_friction=FINGERTIP_FRICTION,
        simulator=simulator,
    )
    try:
        return discover(population, levels=1, seed=seed, progress=progress)
    finally:
        population.close()


def _check_tree(tree: ExperimentTree, env_id: str, simulator: str) -> np.ndarray:
    """The tree's root plan, if it was discovered on the task's scene with its physics."""
    if (
        tree.env_id != DISCOVERY_ENV
        or tree.env_kwargs.get("fingertip_friction") != FINGERTIP_FRICTION
        or tree.simulator != simulator
    ):
        raise ValueError(
            f"Curious fine-tunes a plan discovered on {DISCOVERY_ENV} with fingertip_friction="
            f"{FINGERTIP_FRICTION} on {simulator!r} (the physics of {env_id}); this tree comes from "
            f"{tree.env_id} with {dict(tree.env_kwargs)} on {tree.simulator!r}"
        )
    if tree.root.plan is None:
        raise ValueError("the tree's root was not split: it has no plan to start from")
    return np.asarray(tree.root.plan)


def run_downstream(
    task: str,
    planner: str,
    out: str | Path,
    seed: int = 0,
    tree: str | Path | ExperimentTree | None = None,
    goal_seed: int | None = None,
    settings: DownstreamSettings | None = None,
    workers: int | None = None,
    video: bool = True,
    progress: bool | ProgressFactory = True,
    executor: Executor | None = None,
    simulator: str = DEFAULT_SIMULATOR,
    **cem_settings: Any,
) -> dict[str, Any]:
    """Run ``planner`` on ``task`` with ``seed`` and write the folder ``out`` (see the module doc).

    ``simulator`` is the TriFinger scenes' (``"pybullet"`` or ``"mujoco"``), for the task and for
    Curious's discovery alike.

    ``goal_seed`` fixes the task's goal (default: ``seed``), the same for every planner of a seed.
    ``executor`` runs the rollouts (a :class:`~cc_envs.executors.RayExecutor`, a Dask client's
    executor, ...); the curves are the same for any executor and number of workers.
    ``tree`` gives Curious its discovered plan; without one Curious discovers it first
    (:func:`curious_tree`, seeded with ``seed``), and ``result.json`` counts that apart. Returns
    ``result.json``'s content.

    Raises
    ------
    ValueError
        For an unknown task, planner or CEM setting, a tree for another planner or another scene,
        or an ``out`` folder that holds a finished run.
    """
    return DownstreamRun(
        task,
        planner,
        out,
        seed,
        tree,
        goal_seed,
        settings,
        workers,
        video,
        progress,
        executor,
        simulator=simulator,
        **cem_settings,
    ).run()


class DownstreamRun:
    """One run of :func:`run_downstream`, its state on ``self``: :meth:`run` gets Curious's start
    plan (:meth:`start_plan`), plans on the training masses and evaluates the final plan, the
    discovered one and the rest on both splits (:meth:`plan_and_evaluate`), then writes the curve,
    the videos and ``result.json``."""

    def __init__(
        self,
        task: str,
        planner: str,
        out: str | Path,
        seed: int = 0,
        tree: str | Path | ExperimentTree | None = None,
        goal_seed: int | None = None,
        settings: DownstreamSettings | None = None,
        workers: int | None = None,
        video: bool = True,
        progress: bool | ProgressFactory = True,
        executor: Executor | None = None,
        simulator: str = DEFAULT_SIMULATOR,
        **cem_settings: Any,
    ) -> None:
        self.env_id = task_env(task)
        scene_class(simulator)  # a clear error for an unknown simulator, before any work
        self.simulator = simulator
        check_planner(planner)
        self.out = Path(out)
        if (self.out / "result.json").exists():
            raise ValueError(f"{self.out} already holds a finished run; choose another out folder")
        if tree is not None and planner != "curious":
            raise ValueError(f"--tree is for the curious planner, not {planner!r}")
        self.task, self.planner, self.seed, self.tree = task, planner, seed, tree
        self.goal_seed = seed if goal_seed is None else int(goal_seed)
        self.settings = settings or DownstreamSettings()
        self.workers, self.video, self.progress, self.executor = workers, video, progress, executor
        self.cem_settings = cem_settings
        self.discovery: dict[str, Any] | None = None

    def run(self) -> dict[str, Any]:
        """Every step of the run; returns ``result.json``'s content."""
        began = time.perf_counter()
        start_plan = self.start_plan() if self.planner == "curious" else None
        result, evaluations = self.plan_and_evaluate(start_plan)
        record = {
            "task": self.task,
            "env_id": self.env_id,
            "planner": self.planner,
            "simulator": self.simulator,
            "seed": int(self.seed),
            "goal_seed": self.goal_seed,
            "settings": result.settings,
            "curve": result.curve,
            "timesteps": result.timesteps,
            "discovery": self.discovery,
            "best_plan": result.best_plan.tolist(),
            "action_repeat": result.action_repeat,
            "progress_train": result.progress,
            "start_reward": result.start_reward,
            "additive_scale": result.additive_scale,
            **evaluations,
            "wall_s": time.perf_counter() - began,
        }
        _write_curve(self.out, result.curve, f"{self.planner} on {self.env_id}, seed {self.seed}")
        if self.video:
            self.record_videos(result.best_plan, result.action_repeat)
        write_json_atomic(self.out / "result.json", record)
        return record

    def start_plan(self) -> np.ndarray:
        """Curious's discovered plan: from the given tree, an interrupted run's, or a discovery
        seeded with the run's seed (timed apart); the tree is saved in the run."""
        tree = self.tree
        discovery: dict[str, Any] | None = None
        if tree is None and (self.out / "tree.json").is_file():  # an interrupted run's discovery
            tree = ExperimentTree.load(self.out / "tree.json")
            discovery = {"discovered": True}
        if tree is None:
            began = time.perf_counter()
            tree = curious_tree(
                self.seed,
                workers=self.workers,
                progress=self.progress,
                executor=self.executor,
                simulator=self.simulator,
            )
            discovery = {"discovered": True, "wall_s": time.perf_counter() - began}
        elif not isinstance(tree, ExperimentTree):
            tree = ExperimentTree.load(tree)
        plan = _check_tree(tree, self.env_id, self.simulator)
        self.discovery = {**(discovery or {"discovered": False}), "timesteps": discovery_timesteps(tree)}
        tree.save(self.out / "tree.json")
        self.tree = tree
        return plan

    def plan_and_evaluate(self, start_plan: np.ndarray | None) -> tuple[Any, dict[str, Any]]:
        """The planner's result on the training masses, and the ``final`` plan's, the robot at
        ``rest``'s and (Curious) the discovered plan's (``zero_shot``) rewards on both splits."""
        populations = {
            name: make_population(
                self.env_id,
                factors=[dict(f) for f in SPLITS[name]],
                workers=self.workers,
                executor=self.executor,
                goal_seed=self.goal_seed,
                simulator=self.simulator,
            )
            for name in ("train", "unseen_mass")
        }
        try:
            result = plan_task(
                populations["train"],
                self.planner,
                seed=self.seed,
                start_plan=start_plan,
                settings=self.settings,
                progress=self.progress,
                **self.cem_settings,
            )
            repeat = result.action_repeat

            def on_both(plan: np.ndarray) -> dict[str, Any]:
                return {name: evaluate_plan(pop, plan, repeat) for name, pop in populations.items()}

            still = np.broadcast_to(populations["train"].rest_action, result.best_plan.shape)
            final, rest = on_both(result.best_plan), on_both(still)
            zero_shot = None if start_plan is None else on_both(start_plan)
            evaluations = {"final": final, "zero_shot": zero_shot, "rest": rest}
        finally:
            for pop in populations.values():
                pop.close()
        return result, evaluations

    def record_videos(self, plan: np.ndarray, action_repeat: int) -> None:
        """``final_light.gif`` and ``final_heavy.gif``: the plan on the lightest and heaviest block."""
        from cc_agents.plots import record_behaviour

        masses = [f["mass"] for f in SPLITS["train"]]
        for label, mass in (("light", min(masses)), ("heavy", max(masses))):
            record_behaviour(
                self.env_id,
                {"goal_seed": self.goal_seed, "simulator": self.simulator},
                {"mass": mass},
                plan,
                action_repeat,
                self.out / f"final_{label}.gif",
            )


def _write_curve(out: Path, curve: list[dict[str, float]], title: str) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CURVE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(curve)
    write_atomic(out / "curve.csv", buffer.getvalue())
    from cc_agents.plots import plot_learning_curves

    steps = np.array([row["timesteps"] for row in curve])
    plot_learning_curves(
        {
            "best plan of the iteration": (steps, np.array([row["reward_best"] for row in curve])),
            "mean over the iteration's plans": (steps, np.array([row["reward_mean"] for row in curve])),
            "best so far": (steps, np.array([row["reward_best_so_far"] for row in curve])),
        },
        out / "curve.png",
        title=title,
        ylabel="reward per trajectory",
        window=1,
    )
