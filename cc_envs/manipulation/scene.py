"""The simulator seam of the TriFinger envs: what a scene does, and the simulators that implement it.

:class:`~cc_envs.manipulation.block_env.TriFingerBlockEnv` -- its tasks, observation layout,
factors, rewards, success tests and goals -- is written once, above :class:`TriFingerScene`. A
scene owns one simulator world: it builds the stage, the robot and the blocks for given block
properties, applies mass and friction, steps CausalWorld's controller for a number of physics
steps, reads the robot and block state, places blocks and goals, snapshots and restores the whole
state, and renders. It knows nothing of tasks, rewards or observations.

Two simulators implement it: ``"pybullet"`` (:class:`~cc_envs.manipulation.pybullet_scene.PybulletScene`,
the default and the reference) and ``"mujoco"`` (:class:`~cc_envs.manipulation.mujoco_scene.MujocoScene`).
Another one (a GPU simulator such as MJX or MuJoCo Warp) is one more subclass and one
:func:`register_simulator` call; every env argument ``simulator=<name>`` then builds it.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence

import numpy as np

from cc_envs.core import BatchedRollout
from cc_envs.factors import FactorValue
from cc_envs.manipulation.robot import ROBOT_MODELS

BlockState = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]
"""Position (3), quaternion (x, y, z, w), linear (3) and angular (3) velocity of a block."""


class TriFingerScene(ABC):
    """One simulator world: a TriFinger robot, the stage and ``len(start_xy)`` blocks.

    Parameters
    ----------
    robot
        ``"edu"`` or ``"pro"``.
    fingertip_friction
        Friction coefficient of the lower finger links (the fingertips) in pybullet's convention:
        a contact's coefficient is the product of the two bodies' coefficients.
    start_xy
        ``(x, y)`` of each block in the start state; blocks rest on the table at z = size / 2.
    goals
        Whether each block gets a visual-only goal marker.

    Attributes
    ----------
    q, dq
        The joint positions (9, rad) and velocities (9, rad/s) after the last step or restore.
    joint_lower, joint_upper
        The joints' limits (9,) in rad.
    action_low, action_high
        The joint-position bounds (9,) onto which normalised actions map.
    kp
        The PD loop's position gains (9,).
    geometry
        ``((shape, size), ...)`` per block of the world as built.
    """

    simulator: str = ""
    """The name under which :func:`register_simulator` registered the class."""

    def __init__(
        self,
        robot: str,
        fingertip_friction: float,
        start_xy: Sequence[tuple[float, float]],
        goals: bool,
    ) -> None:
        if robot not in ROBOT_MODELS:
            raise ValueError(f"unknown robot {robot!r}; choose one of {sorted(ROBOT_MODELS)}")
        self.robot_name = robot
        self.fingertip_friction = float(fingertip_friction)
        self.start_xy: list[tuple[float, float]] = [(float(x), float(y)) for x, y in start_xy]
        self.has_goals = bool(goals)
        self.geometry: tuple[tuple[FactorValue, FactorValue], ...] = ()
        self.q: list[float] = []
        self.dq: list[float] = []
        self.joint_lower = np.zeros(0)
        self.joint_upper = np.zeros(0)
        self.action_low = np.zeros(0)
        self.action_high = np.zeros(0)
        self.kp = np.zeros(0)

    @abstractmethod
    def build(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        """(Re)build the world for one property dict per block (``mass``, ``size``, ``shape``,
        ``friction``) and save its start state; :meth:`restore_start` then enters it."""

    @abstractmethod
    def set_dynamics(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        """Set every block's mass and friction in the running world (shape and size need :meth:`build`)."""

    @abstractmethod
    def restore_start(self) -> None:
        """Put the world back in the saved start state, exactly as if freshly built."""

    @abstractmethod
    def step_joint_positions(self, target: Sequence[float], steps: int) -> None:
        """Track joint positions ``target`` (9, rad) with CausalWorld's PD loop and torque limits for
        ``steps`` physics steps of 4 ms."""

    @abstractmethod
    def step_joint_torques(self, tau: Sequence[float], steps: int) -> None:
        """Apply joint torques ``tau`` (9, N m) through CausalWorld's safety limits for ``steps``
        physics steps."""

    @abstractmethod
    def fingertip_positions(self, fresh: bool) -> list[float]:
        """World positions of the three fingertips, flattened (9, m). ``fresh=False`` may reuse
        what the last step computed (not valid after a restore or a teleport)."""

    @abstractmethod
    def block_state(self, index: int) -> BlockState:
        """Position, quaternion (x, y, z, w), linear and angular velocity of block ``index``."""

    @abstractmethod
    def place_block(self, index: int, x: float, y: float, yaw: float, size: float) -> None:
        """Put block ``index`` at rest on the table at ``(x, y)`` with heading ``yaw`` (rad)."""

    @abstractmethod
    def place_goal(self, index: int, position: Sequence[float], orientation: Sequence[float]) -> None:
        """Move the goal marker of block ``index`` (visual only: it collides with nothing)."""

    @abstractmethod
    def gravity_torques(self, q: Sequence[float]) -> np.ndarray:
        """Torques (9,) N m that balance gravity at joint positions ``q`` with zero velocity."""

    # -- what the scripted controllers read (cc_agents.controllers) ----------------------------
    @abstractmethod
    def read_joints(self) -> tuple[list[float], list[float]]:
        """The joint positions (9, rad) and velocities (9, rad/s) now, read from the simulator."""

    @abstractmethod
    def fingertip_jacobians(self, q: Sequence[float]) -> list[np.ndarray]:
        """Each fingertip's positional Jacobian (3, 3) with respect to its finger's three joints,
        at joint positions ``q`` (the current ones) and zero velocity."""

    @abstractmethod
    def block_pose(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Block ``index``'s position (3,) and rotation matrix (3, 3) in the world frame."""

    @abstractmethod
    def set_fingertip_friction(self, friction: float) -> bool:
        """Give the fingertips (the lower finger links) ``friction``; True if some link had another."""

    @abstractmethod
    def checkpoint(self) -> object:
        """Save the simulator state in memory (cheaper than :meth:`snapshot`); :meth:`rollback` to
        it, :meth:`release` it when done."""

    @abstractmethod
    def rollback(self, token: object) -> None:
        """Put the simulator back in the state a :meth:`checkpoint` saved."""

    @abstractmethod
    def release(self, token: object) -> None:
        """Free a :meth:`checkpoint`."""

    @abstractmethod
    def snapshot(self) -> bytes:
        """The complete simulator state as bytes, for pickling and copying."""

    @abstractmethod
    def restore_snapshot(self, data: bytes) -> None:
        """Restore a :meth:`snapshot` into this scene (built with the same robot and blocks)."""

    @abstractmethod
    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB frame (height, width, 3) uint8 from the fixed camera on the arena."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulator (safe to call twice)."""

    @classmethod
    def batched_rollout(cls) -> BatchedRollout | None:
        """The rollout engine's fast path for envs on this simulator
        (:meth:`cc_envs.core.CausalEnv.batched_rollout_for`), or None (the default) for stepping
        each env."""
        return None


_SIMULATORS: dict[str, str] = {}


def register_simulator(name: str, scene_class: str) -> None:
    """Make ``simulator=name`` build ``scene_class`` (``"package.module:ClassName"``, imported when
    first used, so that an unused simulator is never imported)."""
    if not name or not isinstance(name, str):
        raise ValueError(f"a simulator name must be a non-empty string, got {name!r}")
    module, _, attribute = scene_class.partition(":")
    if not module or not attribute:
        raise ValueError(f"scene_class must be 'package.module:ClassName', got {scene_class!r}")
    _SIMULATORS[name] = scene_class


def simulators() -> tuple[str, ...]:
    """The registered simulator names, the default first."""
    return tuple(_SIMULATORS)


def scene_class(simulator: str) -> type[TriFingerScene]:
    """The scene class registered as ``simulator``.

    Raises
    ------
    ValueError
        If no simulator of that name is registered.
    """
    if simulator not in _SIMULATORS:
        raise ValueError(f"unknown simulator {simulator!r}; choose one of {list(_SIMULATORS)}")
    module, _, attribute = _SIMULATORS[simulator].partition(":")
    cls = getattr(importlib.import_module(module), attribute)
    if not (isinstance(cls, type) and issubclass(cls, TriFingerScene)):
        raise TypeError(f"simulator {simulator!r}: {_SIMULATORS[simulator]} is not a TriFingerScene")
    return cls


DEFAULT_SIMULATOR = "pybullet"
register_simulator("pybullet", "cc_envs.manipulation.pybullet_scene:PybulletScene")
register_simulator("mujoco", "cc_envs.manipulation.mujoco_scene:MujocoScene")
