"""The TriFinger scene in one pybullet client: stage, robot, a list of blocks and their goal markers.

The scene owns the simulator: it builds the world for given block properties, saves the common
start state, restores it exactly (contacts included), places blocks and goals, and reads block
states. It knows nothing of tasks, rewards or observations (:mod:`cc_envs.manipulation.block_env`).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence

import pybullet as pb

from cc_envs.factors import FactorValue
from cc_envs.manipulation.arena import build_stage, create_block, create_goal_marker, set_block_dynamics
from cc_envs.manipulation.robot import INITIAL_JOINT_POSITIONS, PHYSICS_DT, TriFinger

_PARKED_HEIGHT = 10.0
"""z (m) where blocks wait while the start state is restored, far above everything else."""


class TriFingerScene:
    """A TriFinger robot with ``len(blocks)`` blocks (and optionally one goal marker per block).

    Parameters
    ----------
    robot
        ``"edu"`` or ``"pro"``.
    fingertip_friction
        Lateral friction of the lower finger links (see :class:`~cc_envs.manipulation.robot.TriFinger`).
    start_xy
        ``(x, y)`` of each block in the start state; blocks rest on the table at z = size / 2.
    goals
        Whether each block gets a visual-only goal marker.
    """

    def __init__(
        self,
        robot: str,
        fingertip_friction: float,
        start_xy: Sequence[tuple[float, float]],
        goals: bool,
    ) -> None:
        self.robot_name = robot
        self.fingertip_friction = float(fingertip_friction)
        self.start_xy: list[tuple[float, float]] = [(float(x), float(y)) for x, y in start_xy]
        self.has_goals = bool(goals)
        self.client = pb.connect(pb.DIRECT)
        self.blocks: list[int] = []
        self.goal_markers: list[int] = []
        self.geometry: tuple[tuple[FactorValue, FactorValue], ...] = ()
        self.robot: TriFinger

    def build(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        """(Re)build the whole world for one property dict per block and save its start state."""
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        build_stage(c)
        self.robot = TriFinger(c, self.robot_name, self.fingertip_friction)
        self.blocks = [
            create_block(c, str(p["shape"]), float(p["size"]), xy) for p, xy in zip(properties, self.start_xy)
        ]
        self.geometry = tuple((p["shape"], p["size"]) for p in properties)
        self.goal_markers = (
            [create_goal_marker(c, str(p["shape"]), float(p["size"])) for p in properties]
            if self.has_goals
            else []
        )
        self.robot.reset_joints(INITIAL_JOINT_POSITIONS)
        self.set_dynamics(properties)
        self._start_state = pb.saveState(physicsClientId=c)

    def set_dynamics(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        """Set every block's mass and friction (shape and size need :meth:`build`)."""
        for block, p in zip(self.blocks, properties):
            set_block_dynamics(self.client, block, float(p["mass"]), float(p["friction"]))

    def restore_start(self) -> None:
        """Put the world back in the saved start state, as if freshly built."""
        c = self.client
        # restoreState does not drop contact manifolds that the saved state lacks, so contacts left
        # by the previous episode would warm-start the solver and make the episode depend on
        # history (measured: block trajectories 0.5 m apart). Parking the blocks far away and the
        # fingers in their start pose makes the broad phase drop every pair first, as in a fresh world.
        for i, block in enumerate(self.blocks):
            pb.resetBasePositionAndOrientation(
                block, (0.0, 0.0, _PARKED_HEIGHT + i), (0.0, 0.0, 0.0, 1.0), physicsClientId=c
            )
        self.robot.reset_joints(INITIAL_JOINT_POSITIONS)
        pb.performCollisionDetection(physicsClientId=c)
        pb.restoreState(self._start_state, physicsClientId=c)

    def place_block(self, index: int, x: float, y: float, yaw: float, size: float) -> None:
        """Put block ``index`` at rest on the table at ``(x, y)`` with heading ``yaw`` (rad)."""
        pb.resetBasePositionAndOrientation(
            self.blocks[index],
            (float(x), float(y), 0.5 * float(size)),
            pb.getQuaternionFromEuler((0.0, 0.0, float(yaw))),
            physicsClientId=self.client,
        )

    def place_goal(self, index: int, position: Sequence[float], orientation: Sequence[float]) -> None:
        """Move the goal marker of block ``index`` (visual only: it collides with nothing)."""
        pb.resetBasePositionAndOrientation(
            self.goal_markers[index], tuple(position), tuple(orientation), physicsClientId=self.client
        )

    def block_state(self, index: int) -> tuple[tuple[float, ...], ...]:
        """Position (3), quaternion (4), linear (3) and angular (3) velocity of block ``index``."""
        block, c = self.blocks[index], self.client
        position, orientation = pb.getBasePositionAndOrientation(block, physicsClientId=c)
        linear, angular = pb.getBaseVelocity(block, physicsClientId=c)
        return position, orientation, linear, angular

    # -- snapshots for pickling and copying ----------------------------------------------------
    def snapshot(self) -> bytes:
        """The complete simulator state (contact points included) as bytes (a .bullet file)."""
        with tempfile.TemporaryDirectory(prefix="cc-scene-") as folder:
            path = os.path.join(folder, "state.bullet")
            pb.saveBullet(path, physicsClientId=self.client)
            with open(path, "rb") as f:
                return f.read()

    def restore_snapshot(self, data: bytes) -> None:
        """Restore a :meth:`snapshot` into this scene (built with the same robot and blocks)."""
        with tempfile.TemporaryDirectory(prefix="cc-scene-") as folder:
            path = os.path.join(folder, "state.bullet")
            with open(path, "wb") as f:
                f.write(data)
            pb.restoreState(fileName=path, physicsClientId=self.client)

    def close(self) -> None:
        """Disconnect the pybullet client (safe to call twice)."""
        if self.client is not None:
            if pb.isConnected(self.client):
                pb.disconnect(self.client)
            self.client = None
