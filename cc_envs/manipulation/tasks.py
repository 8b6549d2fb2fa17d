"""Tasks on the TriFinger scene, as specifications: blocks, factors, grids, goals, reward, success.

A :class:`BlockTask` says everything that differs between the scene's tasks: how many blocks
there are and where they start, which block properties are causal factors, the paper's experiment
grid and training range, and -- for tasks with an external objective -- a goal sampler, a reward,
a success test and a termination rule. The scene (:mod:`cc_envs.manipulation.scene`) and the env
(:mod:`cc_envs.manipulation.block_env`) never change for a new task.

Factor names
------------
Every block has the properties of :data:`BLOCK_FACTORS` (``mass``, ``size``, ``shape``,
``friction``). In a scene with one block the factor is the property's name (``"mass"``); with
several blocks it is prefixed by the block's index (``"block0_mass"``, ``"block1_mass"``). The same
scheme names the observation parts (``"block_position"`` or ``"block1_position"``) and the goals
(``"goal_position"`` or ``"goal1_position"``); :func:`factor_prefix` and :func:`part_prefix` give
the prefixes.

``BLOCK_FACTORS`` holds the *validity* bounds: what the simulated scene accepts (wide enough for the
paper's transfer tests: masses up to 2 kg, sizes down to 0.01 m). A task's grid and training range
are narrower and are data, not limits.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cc_envs.core import FactorDeclaration
from cc_envs.factors import Factor, FactorSpace, FactorValue
from cc_envs.manipulation.arena import BLOCK_SHAPES
from cc_envs.manipulation.robot import URDF_FINGER_FRICTION

BLOCK_FACTORS = FactorSpace(
    [
        Factor("mass", low=0.01, high=2.0, unit="kg", default=0.3, description="block mass"),
        Factor(
            "size",
            low=0.01,
            high=0.12,
            unit="m",
            default=0.065,
            description="cube edge or sphere diameter",
        ),
        Factor("shape", choices=BLOCK_SHAPES, default="cube", description="block shape"),
        Factor(
            "friction",
            low=0.0,
            high=2.0,
            default=1.0,
            description="block lateral friction coefficient (Coulomb)",
        ),
    ]
)
"""Every property of one block with the bounds the simulator accepts, in factor order."""

PAPER_MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)
PAPER_SIZES = (0.05, 0.06, 0.07, 0.08, 0.09, 0.10)
PAPER_SHAPES = ("cube", "sphere")


def part_prefix(kind: str, index: int, num_blocks: int) -> str:
    """The observation-part prefix of block or goal ``index``: ``"block_"`` (``"goal_"``) in a scene
    with one block, else ``"block{index}_"`` (``"goal{index}_"``)."""
    return f"{kind}{index}_" if num_blocks > 1 else f"{kind}_"


def factor_prefix(index: int, num_blocks: int) -> str:
    """The factor-name prefix of block ``index``: ``""`` for a lone block, else ``"block{index}_"``."""
    return f"block{index}_" if num_blocks > 1 else ""


def scene_factors(num_blocks: int) -> FactorSpace:
    """Every block property of a scene with ``num_blocks`` blocks, named by the scheme above."""
    factors = []
    for i in range(num_blocks):
        prefix = factor_prefix(i, num_blocks)
        for f in BLOCK_FACTORS:
            label = f"block {i} " if num_blocks > 1 else ""
            factors.append(
                Factor(
                    prefix + f.name,
                    low=f.low,
                    high=f.high,
                    unit=f.unit,
                    choices=f.choices,
                    default=f.default,
                    description=label + f.description,
                )
            )
    return FactorSpace(factors)


@dataclass(frozen=True)
class SceneState:
    """What a task's reward, success test and termination rule see after a reset or a step.

    Attributes (B blocks; SI units, the table top is z = 0)
    ----------
    time
        Seconds since the reset.
    fingertip_positions
        (3, 3) one row per fingertip.
    block_positions, block_orientations
        (B, 3) and (B, 4) quaternions x, y, z, w.
    block_linear_velocities, block_angular_velocities
        (B, 3) each.
    block_sizes
        (B,) cube edge or sphere diameter.
    goal_positions, goal_orientations
        (B, 3) and (B, 4): the goal of each block, or None for a task without goals.
    """

    time: float
    fingertip_positions: np.ndarray
    block_positions: np.ndarray
    block_orientations: np.ndarray
    block_linear_velocities: np.ndarray
    block_angular_velocities: np.ndarray
    block_sizes: np.ndarray
    goal_positions: np.ndarray | None = None
    goal_orientations: np.ndarray | None = None

    def goals(self) -> tuple[np.ndarray, np.ndarray]:
        """``(goal_positions, goal_orientations)``; ``ValueError`` for a state without goals."""
        if self.goal_positions is None or self.goal_orientations is None:
            raise ValueError("this state has no goals (a task with a goal_sampler has them)")
        return self.goal_positions, self.goal_orientations


def goal_distance(state: SceneState) -> float:
    """Distance (m) of the block centres from their goals, summed over blocks."""
    if state.goal_positions is None:
        raise ValueError("goal_distance needs a state with goals (a task with a goal_sampler)")
    return float(np.linalg.norm(state.block_positions - state.goal_positions, axis=1).sum())


GoalSampler = Callable[[np.random.Generator, SceneState], np.ndarray]
"""``f(rng, start) -> (B, 7)``: a goal pose (position, quaternion x, y, z, w) per block, drawn at
every reset from the env's ``np_random`` after the blocks are placed."""
StartSampler = Callable[[np.random.Generator, np.ndarray], np.ndarray]
"""``f(rng, block_sizes (B,)) -> (B, 3)``: start ``(x, y, yaw)`` of each block; the scene puts each
block on the table (z = size / 2)."""
Reward = Callable[[SceneState, SceneState], float]
"""``f(previous, current) -> float``: the reward of one env step."""
StateTest = Callable[[SceneState], bool]
"""``f(state) -> bool``: a success test or termination rule."""
StateMetric = Callable[[SceneState], float]
"""``f(state) -> float``: a measure of a state (the goal distance)."""


@dataclass(frozen=True)
class BlockTask:
    """One task on the shared TriFinger scene.

    Attributes
    ----------
    name
        Short task name, the ``task`` kwarg of the env.
    varied
        The causal factors of the task (the env's ``factor_space``), in grid order, named by the
        scheme of this module.
    grid
        Factor -> values of the paper's experiment grid (full factorial over ``varied``).
    grid_factors
        The experiment grid as explicit factor sets, for grids that are not a full factorial
        (two masses in both orders); overrides ``grid``'s product when given.
    defaults
        Factor -> the task's default value where it differs from :data:`BLOCK_FACTORS`' (an env
        made without ``factors`` gets these).
    relations
        The env's ``factor_relations``: quantities of a factor dict a split may follow.
    training_range
        Factor -> ``(low, high)`` range the paper trained on (continuous factors only).
    num_blocks
        Blocks in the scene.
    start_xy
        ``(x, y)`` of each block in the common start state (m; the arena centre is the origin).
    start_sampler
        None: every episode starts from the common start state (experiments). Else episodes draw
        the blocks' start positions from the env's ``np_random``.
    goal_sampler
        None: no goals. Else every block has a goal: a visual-only marker and an 11-D goal part of
        the observation (type, size, position, quaternion; CausalWorld's layout).
    goal_motion_time
        None: the goals stay where the sampler put them. Else each goal starts on its block's start
        pose and moves in a straight line to the sampled pose over this many seconds, then stays
        (a goal trajectory: the downstream tasks).
    reward
        None: reward 0 (experiment envs are rewarded by the curiosity of a whole population).
    reward_options
        Named alternative rewards, chosen by the env's ``reward`` argument (``reward`` is the
        default).
    success
        None: no ``info["is_success"]``. Else the test that sets it after every reset and step.
    termination
        None: episodes end only by truncation. Else ``terminated`` is this test after every step.
    distance
        For tasks with goals, the ``info["goal_distance"]`` of a state (m): by default
        :func:`goal_distance`, each block's distance from its own goal.
    fingertip_friction
        The task's default fingertip friction (the env's ``fingertip_friction`` overrides it).
    summary
        What the robot is asked to do, in a few words (``"place and orient the cube at a goal
        pose"``); empty for the experiment tasks. :func:`describe_task` builds the one-line
        description of an env ID from it, the blocks, the factors and the grid.
    """

    name: str
    varied: tuple[str, ...]
    grid: Mapping[str, Sequence[FactorValue]] = field(default_factory=dict)
    training_range: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    num_blocks: int = 1
    start_xy: tuple[tuple[float, float], ...] = ((0.0, 0.0),)
    start_sampler: StartSampler | None = None
    goal_sampler: GoalSampler | None = None
    goal_motion_time: float | None = None
    reward: Reward | None = None
    reward_options: Mapping[str, Reward] = field(default_factory=dict)
    success: StateTest | None = None
    termination: StateTest | None = None
    distance: StateMetric = goal_distance
    fingertip_friction: float = URDF_FINGER_FRICTION
    grid_factors: tuple[Mapping[str, FactorValue], ...] | None = None
    defaults: Mapping[str, FactorValue] = field(default_factory=dict)
    relations: Mapping[str, Callable[[Mapping[str, FactorValue]], FactorValue]] = field(default_factory=dict)
    summary: str = ""

    def __post_init__(self) -> None:
        if self.num_blocks < 1 or len(self.start_xy) != self.num_blocks:
            raise ValueError(
                f"task {self.name!r}: start_xy needs one (x, y) per block ({self.num_blocks}), "
                f"got {len(self.start_xy)}"
            )
        unknown = sorted(set(self.varied) - set(self.scene_factors.names))
        if unknown:
            raise ValueError(
                f"task {self.name!r}: unknown factor(s) {unknown}; known: {list(self.scene_factors.names)}"
            )

    @property
    def scene_factors(self) -> FactorSpace:
        """Every block property of the task's scene (causal or fixed)."""
        return scene_factors(self.num_blocks)

    @property
    def factor_space(self) -> FactorSpace:
        """The varied factors with their validity bounds and the task's defaults."""
        space = self.scene_factors.subspace(self.varied)
        if not self.defaults:
            return space
        defaults = space.validate(self.defaults, partial=True)
        return FactorSpace([replace(f, default=defaults.get(f.name, f.default)) for f in space])

    @property
    def training_space(self) -> FactorSpace:
        """The varied factors restricted to the paper's training range and grid choices."""
        factors = []
        for factor in self.factor_space:
            if factor.choices is not None:
                factors.append(factor.with_choices(self.grid.get(factor.name, factor.choices)))
            elif factor.name in self.training_range:
                factors.append(factor.with_bounds(*self.training_range[factor.name]))
            else:
                factors.append(factor)
        return FactorSpace(factors)

    def declaration(self) -> FactorDeclaration:
        """The factor space, training space and grid of an env of this task."""
        return FactorDeclaration(self.factor_space, self.training_space, tuple(self.experiment_grid()))

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The paper's experiment grid, one factor dict per environment."""
        if self.grid_factors is not None:
            return [self.factor_space.validate(dict(f)) for f in self.grid_factors]
        return self.factor_space.grid({name: list(self.grid[name]) for name in self.varied})


_REGISTRY: dict[str, BlockTask] = {}


def register_task(task: BlockTask) -> BlockTask:
    """Add ``task`` to the registry under ``task.name`` and return it (a task module calls it for
    each of its tasks, at import). Registering the same task again is a no-op; another task under a
    taken name is refused."""
    if not isinstance(task, BlockTask):
        raise TypeError(f"register_task takes a BlockTask, got {task!r}")
    known = _REGISTRY.get(task.name)
    if known is not None and known is not task:
        raise ValueError(f"a different task is already registered as {task.name!r}")
    _REGISTRY[task.name] = task
    return task


def get_task(name: str) -> BlockTask:
    """The registered task ``name``; ``"package.module:name"`` imports that module first (which
    registers its tasks), so a task defined outside this package can be named in an env's kwargs.

    Raises
    ------
    ValueError
        If no task of that name is registered (the message lists the registered names).
    """
    if not isinstance(name, str):
        raise ValueError(f"task must be a task name or a BlockTask, got {name!r}")
    if ":" in name:
        module, _, name = name.partition(":")
        importlib.import_module(module)
    if name not in _REGISTRY:
        raise ValueError(f"unknown task {name!r}; choose one of {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def registered_tasks() -> dict[str, BlockTask]:
    """Every registered task by name (a copy), in registration order."""
    return dict(_REGISTRY)


def describe_task(task: BlockTask) -> str:
    """One line on an env of ``task``: the scene, what the robot is asked, the factors' training
    ranges and the size of the grid, e.g. ``"TriFinger + cube; factors: mass 0.1-0.5 kg (grid: 5)"``."""
    declaration = task.declaration()
    shapes = set()
    for factors in declaration.experiment_grid:
        for i in range(task.num_blocks):
            shapes.add(factors.get(factor_prefix(i, task.num_blocks) + "shape"))
    shapes.discard(None)
    fixed_shape = task.scene_factors.default[factor_prefix(0, task.num_blocks) + "shape"]
    blocks = "block" if len(shapes) > 1 else str(shapes.pop() if shapes else fixed_shape)
    scene = f"TriFinger + {blocks}" if task.num_blocks == 1 else f"TriFinger + {task.num_blocks} {blocks}s"
    what = f": {task.summary}" if task.summary else ""
    return f"{scene}{what}; {declaration.describe()}"


TASKS: dict[str, BlockTask] = {
    "mass": BlockTask(
        name="mass",
        varied=("mass",),
        grid={"mass": PAPER_MASSES},
        training_range={"mass": (0.1, 0.5)},
    ),
    "size_mass": BlockTask(
        name="size_mass",
        varied=("mass", "size"),
        grid={"mass": PAPER_MASSES, "size": PAPER_SIZES},
        training_range={"mass": (0.1, 0.5), "size": (0.05, 0.10)},
    ),
    "shape_size_mass": BlockTask(
        name="shape_size_mass",
        varied=("mass", "size", "shape"),
        grid={"mass": PAPER_MASSES, "size": PAPER_SIZES, "shape": PAPER_SHAPES},
        training_range={"mass": (0.1, 0.5), "size": (0.05, 0.10)},
    ),
}
"""The paper's experiment tasks by name (registered)."""
for _task in TASKS.values():
    register_task(_task)
