"""TriFinger + blocks environment with causal factors, on pybullet or MuJoCo.

One class serves every TriFinger ID (CausalMass-v0, CausalSizeMass-v0, CausalShapeSizeMass-v0 and
the tasks that follow); they share the scene and differ only in ``task``, a
:class:`~cc_envs.manipulation.tasks.BlockTask` (blocks, causal factors, grid, goals, reward,
success, termination). The simulator is behind :class:`~cc_envs.manipulation.scene.TriFingerScene`
(``simulator="pybullet"`` or ``"mujoco"``).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cc_envs.checks import check_int, check_number
from cc_envs.core import BatchedRollout, CausalEnv, CEMSettings, FactorDeclaration, FactorRelation
from cc_envs.factors import FactorSpace, FactorValue
from cc_envs.features import DerivedFeature
from cc_envs.horizon import length_from_make
from cc_envs.manipulation.arena import BLOCK_SHAPES
from cc_envs.manipulation.observation import (
    BOUNDED_KINDS,
    derived_features,
    normalization_ranges,
    observation_parts,
    observation_slices,
)
from cc_envs.manipulation.robot import INITIAL_JOINT_POSITIONS, MAX_TORQUE, NUM_JOINTS, PHYSICS_DT, TriFinger
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR, TriFingerScene, scene_class
from cc_envs.manipulation.tasks import (
    BlockTask,
    SceneState,
    describe_task,
    factor_prefix,
    get_task,
    part_prefix,
)

ACTION_MODES = ("joint_positions", "joint_torques")
DEFAULT_EPISODE_STEPS = 198
"""The length of an env built directly: the paper's experiment, 6 actions held 33 steps each."""
GOAL_DRAWS = 100_000
"""Draws of the task's goal sampler before a ``goal_distance`` that none meets is an error."""
PAPER_EXPERIMENT = CEMSettings(horizon=6, action_repeat=33)
"""The paper's experiment shape: 6 actions, each held 33 physics steps of 4 ms (0.8 s in all); the
``experiment_defaults`` of an env with ``frame_skip`` 1."""


def _task_with_reward(task: BlockTask, reward: str | None) -> BlockTask:
    """``task`` with the named one of its ``reward_options`` as its reward (None: its own)."""
    if reward is None:
        return task
    if reward not in task.reward_options:
        choices = sorted(task.reward_options)
        raise ValueError(f"unknown reward {reward!r} for task {task.name!r}; choose one of {choices}")
    return dataclasses.replace(task, reward=task.reward_options[reward])


def _episode_length(episode_steps: int | None) -> int:
    """The ``episode_steps`` argument resolved: the length of the ``gym.make`` call building the env
    (:mod:`cc_envs.horizon`) when none is given, else :data:`DEFAULT_EPISODE_STEPS`; one passed
    through ``gym.make`` is deprecated."""
    from_make = length_from_make()
    if episode_steps is None:
        return DEFAULT_EPISODE_STEPS if from_make is None else from_make
    if from_make is not None:
        warnings.warn(
            f"gym.make(..., episode_steps={episode_steps}) is deprecated: pass "
            f"max_episode_steps={episode_steps}, Gymnasium's episode length, which the env follows",
            DeprecationWarning,
            stacklevel=4,
        )
    return check_int("episode_steps", episode_steps, 1)


def _task_of(task: str | BlockTask) -> BlockTask:
    """A ``task`` argument as a task: a registered name (``"module:name"`` imports the module)."""
    if isinstance(task, str):
        return get_task(task)
    if not isinstance(task, BlockTask):
        raise ValueError(f"task must be a task name or a BlockTask, got {task!r}")
    return task


_BLOCK_PROPERTIES = ("mass", "size", "shape", "friction")
LIFT_MARK = 0.02
"""A block counts as lifted once its centre rose this far (m) above where the episode started it."""
MOVE_MARK = 0.02
"""A block counts as moved once its centre is this far (m) from where the episode started it."""


class TriFingerBlockEnv(CausalEnv, gym.Env[np.ndarray, np.ndarray]):
    """A TriFinger robot and one or more blocks (cubes or rigid spheres) whose physics are causal factors.

    Physics runs at 250 Hz (4 ms); each env step holds the action for ``frame_skip`` physics steps.
    Experiment tasks start every episode from the same state: the fingers raised clear of the
    blocks, each block resting on the table at z = height / 2 (a lone block at the arena centre).
    Experiments apply open-loop action plans to many such envs that differ only in their factors.
    Tasks with a ``start_sampler`` draw the blocks' start positions, and tasks with goals the goal
    poses, from ``np_random`` at every reset.

    Parameters
    ----------
    task
        A registered task's name (``"mass"``, ``"size_mass"``, ``"shape_size_mass"``,
        ``"transfer_mass"``, ``"transfer_size_mass"``, ``"stacking_tower"``, ``"lifting"``,
        ``"travel"``, or any a task module registered; ``"package.module:name"`` imports the module
        first), or a :class:`~cc_envs.manipulation.tasks.BlockTask`: the blocks,
        which of their properties are causal factors (``factor_space``), the paper's grid, and any
        goal, reward and success test.
    robot
        ``"edu"`` (CausalWorld's TriFingerEdu, default) or ``"pro"``.
    frame_skip
        Physics steps per env step (CausalWorld's ``skip_frame``). 1 gives 4 ms env steps, as in the
        paper's code.
    action_mode
        ``"joint_positions"``: 9 normalised joint targets in [-1, 1] mapped onto the robot's joint
        bounds and tracked by CausalWorld's PD loop (Kp = 10, Kd = [0.1, 0.3, 0.001] on Edu) with the
        0.36 N m torque limit and safety damping. ``"joint_torques"``: 9 normalised torques in
        [-1, 1] times 0.36 N m, through the same safety limits.
    normalize_observations
        False (default): SI units. True: every part mapped affinely from fixed bounds onto [-1, 1]
        and clipped.
    episode_steps
        Episode length in env steps: the time-left observation counts down to 0 over it and the env
        truncates at it. Through ``gym.make`` leave it out: the length is Gymnasium's
        ``max_episode_steps`` (each ID registers its own; ``gym.make(ID, max_episode_steps=N)``
        changes it) and the env takes it from the ``make`` call (:mod:`cc_envs.horizon`); passing
        it to ``gym.make`` is deprecated. Built directly: default 198, the paper's experiment (6
        actions held 33 steps each).
    factors
        Initial values of the causal factors (validated; defaults fill the rest).
    fixed_factors
        Values of block properties that are not causal factors of the task (e.g. ``{"friction":
        0.5}`` or, for ``task="mass"``, ``{"shape": "sphere"}``), named like factors. Validated
        against the block's validity bounds.
    simulator
        ``"pybullet"`` (default, the reference) or ``"mujoco"`` (the same scene in MuJoCo, faster; its
        departures from pybullet are in ``docs/environments.md``), or any name
        given to :func:`~cc_envs.manipulation.scene.register_simulator`.
    render_mode
        None or ``"rgb_array"`` (a fixed camera on the arena: pybullet's tiny renderer, MuJoCo's
        renderer with ``MUJOCO_GL=egl``).
    render_width, render_height
        Frame size in pixels.
    goal_seed
        None: tasks with goals draw them from ``np_random`` at every reset. An int: from a generator
        seeded with it at every reset instead, so every reset (and every env of a population) faces
        the same goals -- a fixed task.
    goal_distance
        None: goals as the task draws them. A distance (m): each goal is redrawn (from the same
        generator) until every block's goal lies within it of the block's start -- the task's goals
        conditioned on being that near, for a curriculum of goal distances
        (:meth:`set_goal_distance`; ``cc_agents.callbacks.GoalDistanceCurriculum``).
    reward
        None: the task's reward. Else the name of one of the task's ``reward_options`` (the
        transfer tasks: ``"dense"``, the paper's; ``"shaped"``, CausalWorld's pushing reward without its
        goal-overlap term; ``"pushing"``, with it).
    fingertip_friction
        Lateral friction coefficient of the fingertips (the lower finger links). Default: the
        task's, 0.5 (the URDF's, as on every finger link) for the experiment tasks; pybullet
        multiplies it by the block's friction (1 by default). What the fingers can lift and push at
        0.1 (CausalWorld's intended value), 0.5 and 1.0 is measured in ``docs/robot_limits.md``.

    Observation
    -----------
    A float64 vector, CausalWorld's structured layout (``observation_slices`` names each part):
    time left (1, s), joint positions (9, rad), joint velocities (9, rad/s), fingertip positions
    (9 = 3 tips x xyz, m); per block: type (1: index into ("cube", "sphere")), size (3, m: edge or
    diameter on each axis), position (3, m, the table top is z = 0), orientation (4, quaternion
    x, y, z, w), linear velocity (3, m/s), angular velocity (3, rad/s); per goal (tasks with
    goals): type (1), size (3), position (3), orientation (4). One block: 45 values; one block
    and its goal: 56.

    Reward and episode end
    ----------------------
    The task's reward, else 0: experiment envs are rewarded by the causal-curiosity score of a
    whole population. ``terminated`` is the task's termination rule, else always False;
    ``truncated`` is True on step ``episode_steps``. ``info["factors"]`` always,
    ``info["is_success"]`` for tasks with a success test and ``info["goal_distance"]`` (m, the
    task's distance from its goal -- the block-goal centre distances summed over blocks unless the
    task says otherwise -- whatever the reward) for tasks with goals. Tasks with several blocks
    also report which block the robot dealt with first: ``info["first_lifted"]``, the index of the
    first block whose centre rose :data:`LIFT_MARK` above its start in this episode, and
    ``info["first_moved"]``, the first one :data:`MOVE_MARK` away from its start (-1 while none).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 250}
    simulator: str = DEFAULT_SIMULATOR
    """The simulator behind the scene (the ``simulator`` argument; the class holds the default)."""

    def __init__(
        self,
        task: str | BlockTask = "mass",
        robot: str = "edu",
        frame_skip: int = 1,
        action_mode: str = "joint_positions",
        normalize_observations: bool = False,
        episode_steps: int | None = None,
        factors: Mapping[str, FactorValue] | None = None,
        fixed_factors: Mapping[str, FactorValue] | None = None,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        fingertip_friction: float | None = None,
        reward: str | None = None,
        goal_seed: int | None = None,
        simulator: str = DEFAULT_SIMULATOR,
        goal_distance: float | None = None,
    ) -> None:
        task = _task_with_reward(_task_of(task), reward)
        scene_type = scene_class(simulator)
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {action_mode!r}; choose one of {ACTION_MODES}")
        check_int("frame_skip", frame_skip, 1)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        if fingertip_friction is None:
            fingertip_friction = task.fingertip_friction
        check_number("fingertip_friction", fingertip_friction, 0.0, 10.0)
        if isinstance(goal_seed, bool) or not isinstance(goal_seed, (int, np.integer, type(None))):
            raise ValueError(f"goal_seed must be None or an int, got {goal_seed!r}")
        self.goal_seed = None if goal_seed is None else int(goal_seed)
        self.task: BlockTask = task
        self.goal_distance: float | None = None
        self.set_goal_distance(goal_distance)
        self.robot_name = robot
        self.simulator = simulator
        self.fingertip_friction = float(fingertip_friction)
        self.frame_skip = int(frame_skip)
        self.action_mode = action_mode
        self.normalize_observations = bool(normalize_observations)
        self.episode_steps = _episode_length(episode_steps)
        self._init_arguments[1]["episode_steps"] = self.episode_steps  # a copy keeps the length
        self.render_mode = render_mode
        self.render_width, self.render_height = int(render_width), int(render_height)
        self._dt = self.frame_skip * PHYSICS_DT
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._dt}
        self.num_blocks = task.num_blocks
        self._init_task_hooks()
        self._init_block_factors(factors, fixed_factors)
        self._init_observation_layout()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(NUM_JOINTS,), dtype=np.float32)
        has_goals = task.goal_sampler is not None
        self.scene: TriFingerScene = scene_type(robot, self.fingertip_friction, task.start_xy, has_goals)
        """The simulator world (:class:`~cc_envs.manipulation.scene.TriFingerScene`)."""
        self._build_world()
        self._observation_space_for_horizon()
        self._elapsed_steps = 0
        self._goals: np.ndarray | None = None
        self._last_state: SceneState | None = None
        self._start_positions: np.ndarray | None = None
        self._goal_path: tuple[np.ndarray, np.ndarray] | None = None
        self._first = {"first_lifted": -1, "first_moved": -1}

    def _init_task_hooks(self) -> None:
        """The contract's hooks that follow from the task and the frame skip."""
        task = self.task
        self._factor_relations: Mapping[str, FactorRelation] = MappingProxyType(dict(task.relations))
        self._experiment_defaults = PAPER_EXPERIMENT
        if self.frame_skip != 1:
            repeat = max(1, round(PAPER_EXPERIMENT.action_repeat / self.frame_skip))
            self._experiment_defaults = PAPER_EXPERIMENT.updated(action_repeat=repeat)
        self._has_objective = any(f is not None for f in (task.reward, task.success, task.termination))

    def _init_block_factors(
        self, factors: Mapping[str, FactorValue] | None, fixed_factors: Mapping[str, FactorValue] | None
    ) -> None:
        """The causal factors (validated, defaults filling the rest) and the fixed block properties."""
        task = self.task
        self.factor_space: FactorSpace = task.factor_space
        """The causal factors of this task with the values the simulator accepts."""
        scene_factors = task.scene_factors
        fixed = scene_factors.validate(fixed_factors or {}, partial=True)
        clash = sorted(set(fixed) & set(self.factor_space.names))
        if clash:
            raise ValueError(
                f"fixed_factors {clash} are causal factors of task {task.name!r}; pass them in factors"
            )
        self._fixed: dict[str, FactorValue] = {
            name: value
            for name, value in {**scene_factors.default, **fixed}.items()
            if name not in self.factor_space.names
        }
        self._init_factors(factors)

    def _init_observation_layout(self) -> None:
        """The observation's parts and slices, the derived and default curiosity features."""
        parts = observation_parts(self.num_blocks, goals=self.task.goal_sampler is not None)
        self._observation_parts = parts
        self.observation_slices: dict[str, slice] = observation_slices(parts)
        """Name -> slice of every part of the observation vector."""
        self._derived_features: Mapping[str, DerivedFeature] = MappingProxyType(
            derived_features(self.num_blocks)
        )
        self._default_curiosity_features = tuple(
            part_prefix("block", i, self.num_blocks) + "position" for i in range(self.num_blocks)
        )
        self._layout()

    def _observation_space_for_horizon(self) -> None:
        """The observation space and the normalisation, whose time-left range is the episode's."""
        parts = self._observation_parts
        low, high = normalization_ranges(
            parts, (self.scene.joint_lower, self.scene.joint_upper), self.episode_steps * self.dt
        )
        self._obs_center, self._obs_half = 0.5 * (high + low), 0.5 * (high - low)
        if self.normalize_observations:
            self.observation_space = spaces.Box(-1.0, 1.0, shape=low.shape, dtype=np.float64)
        else:
            # Infinite bounds for quantities with no hard limit (velocities, positions), so that
            # every observation lies inside the space.
            for name, kind, _ in parts:
                if kind not in BOUNDED_KINDS:
                    part = self.observation_slices[name]
                    low[part], high[part] = -np.inf, np.inf
            self.observation_space = spaces.Box(low, high, dtype=np.float64)

    def set_goal_distance(self, limit: float | None) -> None:
        """From the next reset on, draw goals within ``limit`` (m) of the blocks' starts (None: no
        limit; see the ``goal_distance`` argument). ``ValueError`` for a task without goals."""
        if limit is not None:
            if self.task.goal_sampler is None:
                raise ValueError(f"task {self.task.name!r} has no goals to bring nearer (goal_distance)")
            limit = check_number("goal_distance", limit, 0.0)
            if limit <= 0.0:
                raise ValueError(f"goal_distance must be > 0, got {limit}")
        self.goal_distance = limit
        self._init_arguments[1]["goal_distance"] = limit  # a copy keeps the limit

    def set_episode_steps(self, episode_steps: int) -> None:
        """Change the episode length of a built env: the time-left countdown, its observation bounds
        and the truncation step, from the next observation on (an env under a ``TimeLimit`` also
        needs a new limit: ``gym.make(ID, max_episode_steps=N)`` sets both at once)."""
        self.episode_steps = check_int("episode_steps", episode_steps, 1)
        self._init_arguments[1]["episode_steps"] = self.episode_steps  # a copy keeps the length
        self._observation_space_for_horizon()

    def _layout(self) -> None:
        """Slices the observation writer fills, derived once from the layout."""
        s = self.observation_slices
        self._time_index = s["time_left"].start
        self._joint_span = slice(s["joint_positions"].start, s["joint_velocities"].stop)
        self._tip_span = s["fingertip_positions"]
        self._block_spans = []
        for i in range(self.num_blocks):
            prefix = part_prefix("block", i, self.num_blocks)
            self._block_spans.append(slice(s[prefix + "position"].start, s[prefix + "angular_velocity"].stop))

    # -- properties ----------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Duration of one env step in seconds (``frame_skip`` x 4 ms)."""
        return self._dt

    @property
    def robot(self) -> TriFinger:
        """The pybullet scene's :class:`~cc_envs.manipulation.robot.TriFinger` (rebuilt with the world)."""
        return self._pybullet_scene("robot").robot

    @property
    def client(self) -> int | None:
        """The pybullet client id of this env's own simulator (None once closed)."""
        return self._pybullet_scene("client").client

    @property
    def blocks(self) -> list[int]:
        """pybullet body ids of the blocks, in block order."""
        return self._pybullet_scene("blocks").blocks

    def _pybullet_scene(self, attribute: str) -> Any:
        """The scene, which must be pybullet's for ``attribute``."""
        if not hasattr(self.scene, attribute):
            raise AttributeError(
                f"env.{attribute} is the pybullet scene's; this env runs on {self.simulator!r} "
                "(see env.scene)"
            )
        return self.scene

    @property
    def block_properties(self) -> dict[str, FactorValue]:
        """Every simulated block property, named like factors: the causal factors and the fixed ones."""
        return {**self._fixed, **self._factors}

    def _properties_per_block(self) -> list[dict[str, FactorValue]]:
        props = self.block_properties
        return [
            {p: props[factor_prefix(i, self.num_blocks) + p] for p in _BLOCK_PROPERTIES}
            for i in range(self.num_blocks)
        ]

    @property
    def training_space(self) -> FactorSpace:
        """The causal factors restricted to the paper's training range."""
        return self.task.training_space

    @property
    def default_curiosity_features(self) -> tuple[str, ...]:
        """The block positions (the paper's code: ``block_position``; ``block0_position``,
        ``block1_position``, ... where the scene has several blocks)."""
        return self._default_curiosity_features

    @property
    def derived_features(self) -> Mapping[str, DerivedFeature]:
        """Name -> function: ``block_pose``, ``block_displacement`` and ``block_turn`` of each block."""
        return self._derived_features

    @property
    def experiment_defaults(self) -> CEMSettings:
        """The paper's experiment shape (:data:`PAPER_EXPERIMENT`: 6 actions, each held 33 physics
        steps of 4 ms, 0.8 s in all). An env with ``frame_skip`` k holds each action
        ``round(33 / k)`` env steps (at least 1), so that an experiment lasts about as long
        (0.72 s at ``frame_skip`` 10)."""
        return self._experiment_defaults

    @property
    def factor_relations(self) -> Mapping[str, FactorRelation]:
        """The task's relations (:attr:`BlockTask.relations`): quantities of a factor dict that a
        split may follow (StackingTower: which block is the heavier)."""
        return self._factor_relations

    @classmethod
    def declare_factors(cls, **kwargs: Any) -> FactorDeclaration:
        """The task's factor space, training space and grid (``task`` kwarg, default ``"mass"``)."""
        return _task_of(kwargs.get("task", "mass")).declaration()

    @classmethod
    def batched_rollout_for(cls, **kwargs: Any) -> BatchedRollout | None:
        """The simulator's fast path (:meth:`TriFingerScene.batched_rollout`): MuJoCo rolls every
        plan in every env out in one threaded ``mujoco.rollout`` call; pybullet has none."""
        return scene_class(kwargs.get("simulator", DEFAULT_SIMULATOR)).batched_rollout()

    @classmethod
    def describe(cls, **kwargs: Any) -> str:
        """The task's scene, goal, factors and grid (:func:`~cc_envs.manipulation.tasks.describe_task`)."""
        return describe_task(_task_of(kwargs.get("task", "mass")))

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The paper's experiment grid of this task, one factor dict per environment."""
        return self.task.experiment_grid()

    # -- scene ---------------------------------------------------------------------------------
    def _build_world(self) -> None:
        """(Re)build the whole scene for the current factors and save its start state."""
        blocks = self._properties_per_block()
        scene = self.scene
        scene.build(blocks)
        self._act_center = (0.5 * (scene.action_high + scene.action_low)).tolist()
        self._act_half = (0.5 * (scene.action_high - scene.action_low)).tolist()
        self._obs = np.zeros(max(part.stop for part in self.observation_slices.values()))
        s = self.observation_slices
        for i, p in enumerate(blocks):
            for kind in ("block", "goal") if self.scene.has_goals else ("block",):
                prefix = part_prefix(kind, i, self.num_blocks)
                self._obs[s[prefix + "type"]] = BLOCK_SHAPES.index(p["shape"])
                self._obs[s[prefix + "size"]] = p["size"]
        self.scene.restore_start()

    def _apply_factors(self, changed: Mapping[str, FactorValue]) -> None:
        """Mass and friction change the running simulation at once; a change of shape or size
        rebuilds the scene, which also puts the robot and blocks back in the start state."""
        blocks = self._properties_per_block()
        if tuple((p["shape"], p["size"]) for p in blocks) != self.scene.geometry:
            self._build_world()
        else:
            self.scene.set_dynamics(blocks)

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Restore the start state; ``options={"factors": {...}}`` intervenes first.

        Experiment tasks have a deterministic start state (no reset noise: the factors must be the
        only difference between envs of a population), so ``seed`` only seeds ``self.np_random``;
        tasks with a start or goal sampler draw from ``np_random``.
        """
        super().reset(seed=seed)
        self._reset_options(options)
        self.scene.restore_start()
        self._elapsed_steps = 0
        task = self.task
        if task.start_sampler is not None:
            sizes = np.array([p["size"] for p in self._properties_per_block()])
            for i, (x, y, yaw) in enumerate(np.asarray(task.start_sampler(self.np_random, sizes), float)):
                self.scene.place_block(i, x, y, yaw, sizes[i])
        observation = self._observation()
        if task.goal_sampler is not None:
            rng = self.np_random if self.goal_seed is None else np.random.default_rng(self.goal_seed)
            start = self._scene_state()
            goals = self._draw_goals(rng, start)
            if task.goal_motion_time is not None:
                self._goal_path = (np.column_stack([start.block_positions, start.block_orientations]), goals)
                goals = self._goal_path[0]
            self._set_goals(goals)
            observation = self._observation()
        info = self._factor_info()
        if self._has_objective:
            self._last_state = self._scene_state()
            if task.success is not None:
                info["is_success"] = bool(task.success(self._last_state))
            if task.goal_sampler is not None:
                info["goal_distance"] = float(task.distance(self._last_state))
            if self.num_blocks > 1:
                self._start_positions = self._last_state.block_positions.copy()
                self._first = {"first_lifted": -1, "first_moved": -1}
                info.update(self._first)
        return observation, info

    def _draw_goals(self, rng: np.random.Generator, start: SceneState) -> np.ndarray:
        """The task's goals, redrawn until within :attr:`goal_distance` of the starts where set."""
        sampler, limit = self.task.goal_sampler, self.goal_distance
        assert sampler is not None
        for _ in range(GOAL_DRAWS):
            goals = np.asarray(sampler(rng, start), float)
            if limit is None or np.linalg.norm(goals[:, :3] - start.block_positions, axis=1).max() <= limit:
                return goals
        raise RuntimeError(f"no goal within goal_distance={limit} m of the start in {GOAL_DRAWS} draws")

    def _set_goals(self, goals: np.ndarray) -> None:
        if goals.shape != (self.num_blocks, 7):
            raise ValueError(f"task {self.task.name!r}: the goal sampler must return ({self.num_blocks}, 7)")
        self._goals = goals
        s = self.observation_slices
        for i, goal in enumerate(goals):
            prefix = part_prefix("goal", i, self.num_blocks)
            self._obs[s[prefix + "position"]] = goal[:3]
            self._obs[s[prefix + "orientation"]] = goal[3:]
            self.scene.place_goal(i, goal[:3], goal[3:])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``action`` (9,) in [-1, 1] for ``frame_skip`` physics steps.

        Raises
        ------
        ValueError
            If the action does not have shape (9,) or holds NaN or infinite values. Finite values
            outside [-1, 1] are clipped.
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (NUM_JOINTS,):
            raise ValueError(f"action must have shape ({NUM_JOINTS},), got {a.shape}")
        values = a.tolist()
        total = sum(values)
        # A NaN or inf makes total - total NaN; only then pay for the exact check (a huge but
        # finite action can overflow the sum).
        if total - total != 0.0 and not np.isfinite(a).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {a}")
        clipped = [1.0 if x > 1.0 else -1.0 if x < -1.0 else x for x in values]
        if self.action_mode == "joint_positions":
            target = [m + h * x for m, h, x in zip(self._act_center, self._act_half, clipped)]
            self.scene.step_joint_positions(target, self.frame_skip)
        else:
            self.scene.step_joint_torques([MAX_TORQUE * x for x in clipped], self.frame_skip)
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.episode_steps
        path, motion_time = self._goal_path, self.task.goal_motion_time
        if path is not None and motion_time is not None:
            self._move_goals(path, motion_time)
        observation = self._observation()
        info = self._factor_info()
        reward, terminated = 0.0, False
        if self._has_objective:
            task, state = self.task, self._scene_state()
            if task.reward is not None:
                # Stepped before any reset: the start is now (as for first_lifted/first_moved).
                previous = state if self._last_state is None else self._last_state
                reward = float(task.reward(previous, state))
            if task.termination is not None:
                terminated = bool(task.termination(state))
            if task.success is not None:
                info["is_success"] = bool(task.success(state))
            if task.goal_sampler is not None:
                info["goal_distance"] = float(task.distance(state))
            if self.num_blocks > 1:
                info.update(self._track_first(state))
            self._last_state = state
        return observation, reward, terminated, truncated, info

    def _move_goals(self, path: tuple[np.ndarray, np.ndarray], motion_time: float) -> None:
        """The goals of a goal trajectory ``path`` (start pose, end pose) at the current time: a
        straight line from the start pose to the end pose over ``motion_time`` (the task's
        ``goal_motion_time``), the end pose's orientation."""
        start, end = path
        fraction = min(1.0, self._elapsed_steps * self._dt / motion_time)
        goals = end.copy()
        goals[:, :3] = start[:, :3] + fraction * (end[:, :3] - start[:, :3])
        self._set_goals(goals)

    def _track_first(self, state: SceneState) -> dict[str, int]:
        """Update and return ``first_lifted`` and ``first_moved`` (see the class doc)."""
        if self._start_positions is None:  # stepped before any reset: the start is now
            self._start_positions = state.block_positions.copy()
        change = state.block_positions - self._start_positions
        for key, amount, mark in (
            ("first_lifted", change[:, 2], LIFT_MARK),
            ("first_moved", np.linalg.norm(change, axis=1), MOVE_MARK),
        ):
            # Two blocks past the mark in the same step: the one that went further came first.
            if self._first[key] < 0 and np.max(amount) >= mark:
                self._first[key] = int(np.argmax(amount))
        return dict(self._first)

    def hold_action(self) -> np.ndarray:
        """The action that holds the robot still in its current pose, (9,) float32 in [-1, 1].

        Gravity is balanced exactly (inverse dynamics at the current joint positions), so stepping
        it from rest leaves the robot where it is: a no-op action for users and tests.
        """
        return self._hold_action_at(self.scene.q)

    def rest_action(self) -> np.ndarray:
        """The action that holds the robot still in its start pose: :meth:`hold_action` after a reset."""
        return self._hold_action_at(INITIAL_JOINT_POSITIONS.tolist())

    def _hold_action_at(self, q: list[float]) -> np.ndarray:
        tau_gravity = self.scene.gravity_torques(q)
        if self.action_mode == "joint_positions":
            return self.joint_position_action(np.asarray(q) + tau_gravity / self.scene.kp)
        return np.clip(tau_gravity / MAX_TORQUE, -1.0, 1.0).astype(np.float32)

    def joint_position_action(self, joint_positions: np.ndarray) -> np.ndarray:
        """The normalised action (9,) float32 whose PD target is ``joint_positions`` (9,) rad.

        Targets outside the robot's joint-position bounds are clipped to them.
        """
        q = np.asarray(joint_positions, dtype=np.float64)
        if q.shape != (NUM_JOINTS,) or not np.isfinite(q).all():
            raise ValueError(f"joint_positions must be 9 finite values in rad, got {q}")
        action = (q - np.asarray(self._act_center)) / np.asarray(self._act_half)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    # -- observation ---------------------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        o, scene = self._obs, self.scene
        steps = self._elapsed_steps
        o[self._time_index] = max(self.episode_steps - steps, 0) * self._dt
        o[self._joint_span] = scene.q + scene.dq
        o[self._tip_span] = scene.fingertip_positions(fresh=steps == 0)
        for i, span in enumerate(self._block_spans):
            position, orientation, linear, angular = scene.block_state(i)
            o[span] = position + orientation + linear + angular
        if self.normalize_observations:
            return np.clip((o - self._obs_center) / self._obs_half, -1.0, 1.0)
        return o.copy()

    def _observations_from(
        self,
        template: np.ndarray,
        joints: np.ndarray,
        tips: np.ndarray,
        blocks: np.ndarray,
        steps: np.ndarray,
        goal_paths: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations (R, T, obs_dim) of R runs of T steps with :meth:`_observation`'s arithmetic:
        ``template`` (R, obs_dim) holds the parts that do not move (types, sizes, fixed goals),
        ``joints`` (R, T, 18) positions then velocities, ``tips`` (R, T, 9), ``blocks`` (R, T, B, 13)
        as :meth:`TriFingerScene.block_state` orders them, ``steps`` (T,) the elapsed steps and, for
        goals that move, ``goal_paths`` (R, 2, B, 7) each run's start and end poses
        (:meth:`_move_goals`)."""
        o = np.repeat(template[:, None, :], len(steps), axis=1)
        o[..., self._time_index] = np.maximum(self.episode_steps - steps, 0) * self._dt
        o[..., self._joint_span] = joints
        o[..., self._tip_span] = tips
        for i, span in enumerate(self._block_spans):
            o[..., span] = blocks[..., i, :]
        motion_time = self.task.goal_motion_time
        if goal_paths is not None and motion_time is not None:
            fraction = np.minimum(1.0, steps * self._dt / motion_time)[None, :, None, None]
            start, end = goal_paths[:, None, 0], goal_paths[:, None, 1]  # (R, 1, B, 7)
            positions = start[..., :3] + fraction * (end[..., :3] - start[..., :3])
            s = self.observation_slices
            for i in range(self.num_blocks):
                prefix = part_prefix("goal", i, self.num_blocks)
                o[..., s[prefix + "position"]] = positions[:, :, i]
                o[..., s[prefix + "orientation"]] = end[:, :, i, 3:]
        if self.normalize_observations:
            return np.clip((o - self._obs_center) / self._obs_half, -1.0, 1.0)
        return o

    def _scene_state(self) -> SceneState:
        """The task's view of the current state, read from the (unnormalised) observation."""
        o, s, n = self._obs, self.observation_slices, self.num_blocks

        def per_block(kind: str, part: str) -> np.ndarray:
            return np.array([o[s[part_prefix(kind, i, n) + part]] for i in range(n)])

        return SceneState(
            time=self._elapsed_steps * self._dt,
            fingertip_positions=o[s["fingertip_positions"]].reshape(3, 3).copy(),
            block_positions=per_block("block", "position"),
            block_orientations=per_block("block", "orientation"),
            block_linear_velocities=per_block("block", "linear_velocity"),
            block_angular_velocities=per_block("block", "angular_velocity"),
            block_sizes=per_block("block", "size")[:, 0],
            goal_positions=None if self._goals is None else self._goals[:, :3].copy(),
            goal_orientations=None if self._goals is None else self._goals[:, 3:].copy(),
        )

    # -- pickling and copying ------------------------------------------------------------------
    def _get_sim_state(self) -> dict[str, Any]:
        return {
            "simulator": self.simulator,
            "bullet": self.scene.snapshot(),
            "elapsed_steps": self._elapsed_steps,
            "goals": self._goals,
            "last_state": self._last_state,
            "start_positions": self._start_positions,
            "goal_path": self._goal_path,
            "first": dict(self._first),
        }

    def _set_sim_state(self, state: Mapping[str, Any]) -> None:
        simulator = state.get("simulator", DEFAULT_SIMULATOR)
        if simulator != self.simulator:
            raise ValueError(f"a {simulator!r} state cannot be restored into a {self.simulator!r} env")
        self.scene.restore_snapshot(state["bullet"])
        self._elapsed_steps = int(state["elapsed_steps"])
        if state["goals"] is not None:
            self._set_goals(np.array(state["goals"]))
        self._last_state = state["last_state"]
        self._start_positions = state.get("start_positions")
        self._goal_path = state.get("goal_path")
        self._first = dict(state.get("first", {"first_lifted": -1, "first_moved": -1}))

    # -- rendering and cleanup -----------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB frame (render_height, render_width, 3) uint8 from a fixed camera, or None."""
        if self.render_mode != "rgb_array":
            return None
        return self.scene.render(self.render_width, self.render_height)

    def close(self) -> None:
        """Release the simulator (safe to call twice)."""
        scene = getattr(self, "scene", None)
        if scene is not None:
            scene.close()
