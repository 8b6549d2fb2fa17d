"""Downstream tasks (the paper, §4.3): discovered experiments as pre-training for Lifting and Travel.

:mod:`~cc_agents.downstream.planners` holds the three planners (Curious, Vanilla CEM, Additive) and
the task reward; :mod:`~cc_agents.downstream.run` one whole run with its files, as the
``causal-curiosity downstream`` command runs it.
"""

from cc_agents.downstream.planners import (
    DISCOVERY_ENV,
    PLANNERS,
    TASK_ENVS,
    DownstreamSettings,
    PlanningResult,
    discovery_timesteps,
    evaluate_plan,
    goal_progress,
    plan_task,
    trajectory_rewards,
)

__all__ = [
    "DISCOVERY_ENV",
    "PLANNERS",
    "TASK_ENVS",
    "DownstreamSettings",
    "PlanningResult",
    "discovery_timesteps",
    "evaluate_plan",
    "goal_progress",
    "plan_task",
    "trajectory_rewards",
]
