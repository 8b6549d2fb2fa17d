"""Downstream tasks (the paper, §4.3): discovered experiments as pre-training for Lifting and Travel.

:mod:`~cc_agents.downstream.planners` holds the three planners (Curious, Vanilla CEM, Additive) and
the task reward; :mod:`~cc_agents.downstream.run` one whole run with its files, as the
``causal-curiosity downstream`` command runs it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cc_agents._lazy import lazy_exports

if TYPE_CHECKING:
    from cc_agents.downstream.planners import (
        PlanningResult,
        discovery_timesteps,
        evaluate_plan,
        goal_progress,
        plan_task,
        trajectory_rewards,
    )
    from cc_agents.downstream.settings import DISCOVERY_ENV, PLANNERS, TASK_ENVS, DownstreamSettings

_EXPORTS = {
    "DISCOVERY_ENV": "cc_agents.downstream.settings",
    "PLANNERS": "cc_agents.downstream.settings",
    "TASK_ENVS": "cc_agents.downstream.settings",
    "DownstreamSettings": "cc_agents.downstream.settings",
    "PlanningResult": "cc_agents.downstream.planners",
    "discovery_timesteps": "cc_agents.downstream.planners",
    "evaluate_plan": "cc_agents.downstream.planners",
    "goal_progress": "cc_agents.downstream.planners",
    "plan_task": "cc_agents.downstream.planners",
    "trajectory_rewards": "cc_agents.downstream.planners",
}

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

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
