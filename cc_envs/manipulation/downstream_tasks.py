"""The downstream tasks: Lifting and Travel, one cube of hidden mass, a goal that moves over the experiment.

``CausalLifting-v0`` and ``CausalTravel-v0`` (the paper, §4.3 and the appendix "Implementation
Details for Pre-trained Behaviors") are the Mass scene -- one 0.065 m cube at the arena centre,
the paper's five masses 0.1-0.5 kg as the experiment grid, frame skip 1 and the paper's 198-step
episode (6 actions held 33 steps) -- with a goal trajectory, so that a plan discovered on
``CausalMass-v0`` runs on them unchanged. They differ from ``CausalMass-v0`` in the fingertip
friction, :data:`FINGERTIP_FRICTION` (the fingers lift a 0.065 m cube up to
:data:`~cc_envs.manipulation.stacking_task.LIFT_LIMIT` and push it up to
:data:`~cc_envs.manipulation.stacking_task.PUSH_LIMIT`, ``docs/robot_limits.md``): the masses
above the lift limit cannot be lifted, whatever the planner does.

Goals
-----
The goal (the ``goal_*`` part of the observation and a visual-only marker) starts on the block and
moves in a straight line to an end pose drawn at reset, over :data:`LIFT_RISE_TIME` (Lifting) or
:data:`TRAVEL_TIME` (Travel), then stays there:

- Lifting: straight up by a height uniform in :data:`LIFT_HEIGHTS`.
- Travel: along a heading uniform in [-pi, pi) at :data:`TRAVEL_SPEED` (the goal point moves
  ``TRAVEL_SPEED x TRAVEL_TIME`` over the paper's experiment).

The end pose is drawn from the env's ``np_random``, or from ``goal_seed`` when the env is made with
one: then every reset, every env of a population and every planner face the same task.

Reward, success and episode end
-------------------------------
The paper's reward, ``R = -sum_t dist(goal_t, block_t)``: after every step, minus the block
centre's distance (m) from the goal's. ``info["is_success"]``: the goal has reached its end pose and
the block centre lies within :data:`LIFT_TOLERANCE` (Lifting) or :data:`TRAVEL_TOLERANCE` (Travel) of
it. Episodes are truncated at 198 steps (Gymnasium's ``max_episode_steps``); they never terminate early.
"""

from __future__ import annotations

import numpy as np

from cc_envs.factors import FactorValue
from cc_envs.manipulation.stacking_task import FINGERTIP_FRICTION as TOWER_FRICTION
from cc_envs.manipulation.tasks import (
    BLOCK_FACTORS,
    PAPER_MASSES,
    BlockTask,
    GoalSampler,
    SceneState,
    StateTest,
    goal_distance,
    register_task,
)

FINGERTIP_FRICTION = TOWER_FRICTION
"""The tasks' fingertip friction: the StackingTower's, at which the lift and push limits were measured."""
LIFT_HEIGHTS = (0.04, 0.08)
"""Lifting: the goal rises by a height uniform in this range (m)."""
LIFT_RISE_TIME = 0.4
"""Lifting: seconds the goal takes to rise (half the paper's 0.792 s experiment), then it stays."""
LIFT_TOLERANCE = 0.02
"""Lifting success: the block centre within this distance (m) of the risen goal."""
TRAVEL_SPEED = 0.1
"""Travel: speed (m/s) of the goal point along its heading."""
TRAVEL_TIME = 0.792
"""Travel: seconds the goal point moves (the paper's experiment: 198 steps of 4 ms), then it stays."""
TRAVEL_TOLERANCE = 0.02
"""Travel success: the block centre within this distance (m) of the goal point at its end."""
UNSEEN_MASSES = (0.15, 0.25, 0.35, 0.45)
"""Masses (kg) between the grid's, for results on unseen masses."""


def lift_goal(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    """End pose of the Lifting goal: the block's start pose raised by a height from :data:`LIFT_HEIGHTS`."""
    goals = np.column_stack([start.block_positions, start.block_orientations]).astype(float)
    goals[:, 2] += rng.uniform(*LIFT_HEIGHTS, len(goals))
    return goals


def travel_goal(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    """End pose of the Travel goal: the block's start pose moved ``TRAVEL_SPEED x TRAVEL_TIME`` along
    a uniform heading."""
    goals = np.column_stack([start.block_positions, start.block_orientations]).astype(float)
    heading = rng.uniform(-np.pi, np.pi, len(goals))
    reach = TRAVEL_SPEED * TRAVEL_TIME
    goals[:, 0] += reach * np.cos(heading)
    goals[:, 1] += reach * np.sin(heading)
    return goals


def trajectory_reward(previous: SceneState, current: SceneState) -> float:
    """The paper's per-step term: minus the block-goal distance (m) after the step."""
    return -goal_distance(current)


def _at_goal(state: SceneState, motion_time: float, tolerance: float) -> bool:
    # The goal is where it ends only once it has stopped moving: a block at rest at the start
    # is on the goal at t = 0, which is no success.
    return state.time >= motion_time - 1e-9 and goal_distance(state) <= tolerance


def lifted(state: SceneState) -> bool:
    """Lifting success (see the module doc)."""
    return _at_goal(state, LIFT_RISE_TIME, LIFT_TOLERANCE)


def travelled(state: SceneState) -> bool:
    """Travel success (see the module doc)."""
    return _at_goal(state, TRAVEL_TIME, TRAVEL_TOLERANCE)


def _masses(values: tuple[float, ...]) -> tuple[dict[str, FactorValue], ...]:
    return tuple(BLOCK_FACTORS.subspace(("mass",)).grid({"mass": list(values)}))


SPLITS: dict[str, tuple[dict[str, FactorValue], ...]] = {
    "train": _masses(PAPER_MASSES),
    "unseen_mass": _masses(UNSEEN_MASSES),
}
"""``"train"``: the Mass grid the planners train on; ``"unseen_mass"``: the masses between its values."""

def _downstream_task(
    name: str, goal_sampler: GoalSampler, goal_motion_time: float, success: StateTest, summary: str
) -> BlockTask:
    """A downstream task: what Lifting and Travel share (the Mass factor and grid, the trajectory
    reward, the fingertip friction), with its own goal, success test and summary."""
    return BlockTask(
        name=name,
        goal_sampler=goal_sampler,
        goal_motion_time=goal_motion_time,
        success=success,
        summary=summary,
        varied=("mass",),
        grid={"mass": PAPER_MASSES},
        training_range={"mass": (0.1, 0.5)},
        reward=trajectory_reward,
        reward_options={"trajectory": trajectory_reward},
        fingertip_friction=FINGERTIP_FRICTION,
    )


DOWNSTREAM_TASKS: dict[str, BlockTask] = {
    "lifting": _downstream_task(
        "lifting", lift_goal, LIFT_RISE_TIME, lifted, "follow a goal that rises 4-8 cm"
    ),
    "travel": _downstream_task(
        "travel", travel_goal, TRAVEL_TIME, travelled, "follow a goal moving at 0.1 m/s"
    ),
}
"""The downstream tasks by name (the env's ``task`` argument; registered)."""
for _task in DOWNSTREAM_TASKS.values():
    register_task(_task)
