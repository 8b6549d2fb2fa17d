"""The downstream planners: Curious, Vanilla CEM and Additive, one CEM with one budget (the paper, §4.3).

All three are the CEM of :mod:`cc_agents.cem` over open-loop plans of the task population's
experiment shape (6 actions held 33 steps), with the same plans per iteration and iterations:

``"curious"``
    Starts from the plan that :func:`~cc_agents.discover` found on the Mass population -- its first
    search box is that plan ± :attr:`DownstreamSettings.curious_width` (and the plan itself is the
    first plan it scores) -- and fine-tunes it on the task's reward.
``"vanilla"``
    The same planner from the paper's start, uniform over the action bounds, on the task's reward.
``"additive"``
    From the uniform start, on the paper's Eq. "Additive": the task reward summed over the
    population's envs plus the curiosity score of the same rollouts, the latter weighted by
    :attr:`DownstreamSettings.additive_weight` times the size of the summed reward of the robot at
    rest (so that weight 1 makes a perfect split worth as much as the rest's whole task error).
    A degenerate split scores the silhouette's floor, -1.

The task reward of a plan in one env is the paper's ``R = -sum_t dist(goal_t, block_t)``
(:func:`trajectory_rewards`); curves report it per trajectory, averaged over the envs. Every
planner counts the env steps it simulates (:attr:`PlanningResult.timesteps`); what a Curious
plan's discovery cost is :func:`discovery_timesteps` of its tree.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cc_agents.cem import CEM
from cc_agents.discovery import ExperimentTree
from cc_agents.downstream.settings import DownstreamSettings, check_planner
from cc_agents.progress import ProgressFactory, progress_bar
from cc_envs.core import CEMSettings
from cc_envs.curiosity import CausalCuriosity
from cc_envs.population import Population, Trajectories

FLOOR_SCORE = -1.0
"""Additive: the curiosity of a degenerate split (the silhouette's floor)."""


def trajectory_rewards(trajectories: Trajectories) -> np.ndarray:
    """(P, N) the paper's reward per trajectory, ``-sum_t |goal_t - block_t|`` (m)."""
    gap = trajectories.features("block_position") - trajectories.features("goal_position")
    return -np.linalg.norm(gap, axis=-1).sum(axis=-1)


def goal_progress(trajectories: Trajectories) -> np.ndarray:
    """(P, N) the furthest (m) each block got along its goal's direction of motion: the highest lift
    on Lifting, the furthest travel along the heading on Travel."""
    block = trajectories.features("block_position")
    goal = trajectories.features("goal_position")
    direction = goal[:, :, -1] - goal[:, :, 0]
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    along = np.einsum("pntf,pnf->pnt", block - block[:, :, :1], direction)
    return along.max(axis=-1)


def discovery_timesteps(tree: ExperimentTree) -> int:
    """Env steps a tree's discovery simulated: every searched node's CEM plans and the rerun of its
    best plan (per search: a node that searched on its own after its level's shared experiment
    lists both searches' iterations), plus the rest rollout of the whole population for a deeper
    tree's novelty term or for ``rest_first`` (whose nodes split at rest reuse it)."""
    s = tree.settings
    per_plan = int(s["horizon"]) * int(s["action_repeat"])
    total = 0
    for node in tree.nodes.values():
        history = node.score_history or []
        searches = sum(entry["iteration"] == 0 for entry in history)
        plans = len(history) * int(s["num_plans"]) + searches
        total += plans * len(node.env_indices) * per_plan
    rest_reference = s.get("novelty_reference") in ("rest", "rest_shown")
    if (tree.levels > 1 and float(s.get("novelty", 0)) > 0 and rest_reference) or s.get("rest_first"):
        total += len(tree.factors) * per_plan
    return total


@dataclass
class PlanningResult:
    """What one planner run found.

    Attributes
    ----------
    planner
        One of :data:`PLANNERS`.
    curve
        One row per CEM iteration: ``iteration``, ``timesteps`` (env steps simulated so far),
        ``reward_best`` (the task reward per trajectory, mean over envs, of the plan the planner
        ranked first in that iteration), ``reward_mean`` (the same over all its plans) and
        ``reward_best_so_far`` (of the planner's best plan so far).
    best_plan
        (horizon, action_dim): the plan the planner ranks best over the run.
    action_repeat
        Env steps each action is held.
    best_reward
        Its task reward per trajectory, mean over envs.
    timesteps
        Env steps the run simulated (the rest rollout of Additive's scale included).
    progress
        Per env (population order): the furthest along the goal any plan of the run got (m).
    start_reward
        Curious: the task reward of the discovered plan it started from; None otherwise.
    additive_scale
        Additive: the curiosity's weight in reward units; None otherwise.
    """

    planner: str
    curve: list[dict[str, float]]
    best_plan: np.ndarray
    action_repeat: int
    best_reward: float
    timesteps: int
    progress: list[float]
    start_reward: float | None = None
    additive_scale: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)


def _additive_scale(population: Population, config: CEMSettings, weight: float) -> float:
    """Additive's curiosity weight in reward units: ``weight`` times the summed task error of the
    robot left at rest (the task reward's scale on this population)."""
    shape = population.single_action_space.shape
    assert shape is not None  # a Box (the Population checks it)
    rest = np.broadcast_to(population.rest_action, (1, config.horizon, shape[0]))
    rest_error = abs(float(trajectory_rewards(population.rollout(rest, config.action_repeat)).sum()))
    return weight * rest_error


class _TaskObjective:
    """The CEM's objective on a task population: the plans' mean task reward (Additive: the summed
    reward plus ``scale`` x the curiosity score). Keeps what the curve reports: the task reward of
    the last call's plans (``external``) and each env's furthest progress along its goal."""

    def __init__(
        self,
        population: Population,
        repeat: int,
        curiosity: CausalCuriosity,
        scale: float | None,
    ) -> None:
        self.population, self.repeat, self.curiosity, self.scale = population, repeat, curiosity, scale
        self.features = curiosity.features or population.default_curiosity_features
        self.best_progress = np.full(population.num_envs, -np.inf)
        self.external = np.empty(0)

    def __call__(self, plans: np.ndarray) -> np.ndarray:
        trajectories = self.population.rollout(plans, self.repeat)
        rewards = trajectory_rewards(trajectories)
        np.maximum(self.best_progress, goal_progress(trajectories).max(axis=0), out=self.best_progress)
        self.external = rewards.mean(axis=1)
        if self.scale is None:
            return rewards.mean(axis=1)
        x = trajectories.features(self.features)
        curious = np.array([self.curiosity.evaluate(x[p]).score for p in range(len(plans))])
        return rewards.sum(axis=1) + self.scale * np.where(np.isfinite(curious), curious, FLOOR_SCORE)


def _planner_cem(
    population: Population,
    planner: str,
    seed: int,
    start_plan: np.ndarray | None,
    settings: DownstreamSettings,
    config: CEMSettings,
) -> CEM:
    """The planner's CEM after the input checks (see :func:`plan_task`): Curious's starts about the
    discovered plan, the others' from the uniform box."""
    check_planner(planner)
    if "goal_position" not in population.observation_slices:
        raise ValueError(f"{population.env_id} has no goals: plan_task needs a downstream task population")
    if (planner == "curious") != (start_plan is not None):
        raise ValueError("the curious planner needs start_plan (the discovered plan), the others take none")
    cem = CEM.from_settings(config, population.single_action_space, seed=np.random.default_rng(seed))
    if start_plan is not None:
        cem.start_from(np.asarray(start_plan, dtype=np.float64), settings.curious_width)
    return cem


def _search(
    cem: CEM,
    objective: _TaskObjective,
    iterations: int,
    curious: bool,
    steps_before: int,
    description: str,
    progress: bool | ProgressFactory,
) -> tuple[list[dict[str, float]], float, float | None]:
    """The CEM run on ``objective``: the curve (one row per iteration; timesteps counted from
    ``steps_before``), the task reward of the best plan so far and (``curious``) of the start plan."""
    population = objective.population
    curve: list[dict[str, float]] = []
    bar = progress_bar(progress, description, iterations)
    best_external = -np.inf
    start_reward = None
    try:
        for iteration in range(iterations):
            plans = cem.ask()
            scores = objective(plans)
            before = cem.best_score
            cem.tell(plans, scores)
            top = int(np.argmax(np.where(np.isnan(scores), -np.inf, scores)))
            external = objective.external
            if cem.best_score > before or iteration == 0:
                best_external = external[top]
            if iteration == 0 and curious:
                start_reward = float(external[0])
            curve.append(
                {
                    "iteration": iteration,
                    "timesteps": int(population.simulated_steps - steps_before),
                    "reward_best": float(external[top]),
                    "reward_mean": float(external.mean()),
                    "reward_best_so_far": float(best_external),
                }
            )
            bar.update(1)
            bar.set_postfix_str(f"reward {best_external:.3g}")
    finally:
        bar.close()
    return curve, float(best_external), start_reward


def plan_task(
    population: Population,
    planner: str,
    seed: int = 0,
    start_plan: np.ndarray | None = None,
    settings: DownstreamSettings | None = None,
    curiosity: CausalCuriosity | None = None,
    progress: bool | ProgressFactory = True,
    **cem_settings: Any,
) -> PlanningResult:
    """Run one planner on a task population (e.g. ``make_population("CausalLifting-v0")``).

    Parameters
    ----------
    population
        Envs of a downstream task (goals in the observation); every plan runs in all of them.
    planner
        ``"curious"`` (needs ``start_plan``), ``"vanilla"`` or ``"additive"``.
    seed
        Seeds the CEM: the same seed gives the same curve for any number of workers.
    start_plan
        Curious: the discovered plan, (horizon, action_dim) of the population's experiment shape.
    settings
        Curious's width and Additive's weight (default :class:`DownstreamSettings`).
    curiosity
        Additive's curiosity score (default :class:`~cc_envs.curiosity.CausalCuriosity`, the env's
        default features).
    progress
        A progress bar per run (tqdm), a factory ``(description, total) -> bar``, or False.
    **cem_settings
        :class:`~cc_envs.core.CEMSettings` fields overriding the population's experiment defaults
        (``num_plans``, ``iterations``, ...).

    Raises
    ------
    ValueError
        For an unknown planner or CEM setting, Curious without a plan (or a plan of another shape),
        a plan given to another planner, or a population without goals.
    """
    settings = settings or DownstreamSettings()
    config: CEMSettings = population.experiment_defaults.updated(**cem_settings)
    cem = _planner_cem(population, planner, seed, start_plan, settings, config)
    repeat = config.action_repeat
    steps_before = population.simulated_steps
    scale = None
    if planner == "additive":
        scale = _additive_scale(population, config, settings.additive_weight)
    objective = _TaskObjective(population, repeat, curiosity or CausalCuriosity(), scale)
    description = f"{planner} on {population.env_id}"
    curious = start_plan is not None
    curve, best_external, start_reward = _search(
        cem, objective, config.iterations, curious, steps_before, description, progress
    )
    assert cem.best_plan is not None  # told at least one iteration
    return PlanningResult(
        planner=planner,
        curve=curve,
        best_plan=cem.best_plan.copy(),
        action_repeat=int(repeat),
        best_reward=float(best_external),
        timesteps=int(population.simulated_steps - steps_before),
        progress=[float(v) for v in objective.best_progress],
        start_reward=start_reward,
        additive_scale=scale,
        settings={**asdict(config), **settings.to_dict()},
    )


def evaluate_plan(population: Population, plan: np.ndarray, action_repeat: int) -> dict[str, Any]:
    """A plan on a population: task reward per trajectory (mean and per env), how far each block got
    along its goal and its distance from the goal at the end (m), per env."""
    trajectories = population.rollout(plan, action_repeat)
    rewards = trajectory_rewards(trajectories)[0]
    block = trajectories.features("block_position")[0, :, -1]
    goal = trajectories.features("goal_position")[0, :, -1]
    return {
        "reward": float(rewards.mean()),
        "rewards": [float(r) for r in rewards],
        "progress": [float(p) for p in goal_progress(trajectories)[0]],
        "final_distance": [float(d) for d in np.linalg.norm(block - goal, axis=-1)],
        "factors": [dict(f) for f in trajectories.factors],
    }
