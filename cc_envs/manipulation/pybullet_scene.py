"""The TriFinger scene in one pybullet client: stage, robot, a list of blocks and their goal markers.

The reference implementation of :class:`~cc_envs.manipulation.scene.TriFingerScene` (``simulator=
"pybullet"``): it builds the world for given block properties, saves the common start state,
restores it exactly (contacts included), runs CausalWorld's PD loop one physics step at a time,
places blocks and goals, and reads block states.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence

import numpy as np
import pybullet as pb

from cc_envs.factors import FactorValue
from cc_envs.manipulation.arena import build_stage, create_block, create_goal_marker, set_block_dynamics
from cc_envs.manipulation.robot import INITIAL_JOINT_POSITIONS, PHYSICS_DT, TriFinger
from cc_envs.manipulation.scene import BlockState, TriFingerScene

_PARKED_HEIGHT = 10.0
"""z (m) where blocks wait while the start state is restored, far above everything else."""


class PybulletScene(TriFingerScene):
    """A TriFinger robot with blocks (and optionally one goal marker per block) in pybullet.

    Parameters are those of :class:`~cc_envs.manipulation.scene.TriFingerScene`; the fingertip
    friction is the lower finger links' lateral friction (:class:`~cc_envs.manipulation.robot.TriFinger`).

    Attributes
    ----------
    client
        The pybullet physics client id (None once closed).
    robot
        The :class:`~cc_envs.manipulation.robot.TriFinger` of the current world (rebuilt with it).
    blocks, goal_markers
        pybullet body ids, in block order.
    """

    simulator = "pybullet"

    def __init__(
        self,
        robot: str,
        fingertip_friction: float,
        start_xy: Sequence[tuple[float, float]],
        goals: bool,
    ) -> None:
        super().__init__(robot, fingertip_friction, start_xy, goals)
        self.client = pb.connect(pb.DIRECT)
        self.blocks: list[int] = []
        self.goal_markers: list[int] = []
        self.robot: TriFinger

    def build(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        """(Re)build the whole world for one property dict per block and save its start state."""
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        build_stage(c)
        self.robot = robot = TriFinger(c, self.robot_name, self.fingertip_friction)
        self.joint_lower, self.joint_upper = robot.joint_lower, robot.joint_upper
        self.action_low, self.action_high, self.kp = robot.action_low, robot.action_high, robot.kp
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
        self.q, self.dq = self.robot.read_joints()

    def step_joint_positions(self, target: Sequence[float], steps: int) -> None:
        """CausalWorld's loop: PD torques from the last joint reading, clipped, one physics step."""
        robot, c = self.robot, self.client
        for _ in range(steps):
            robot.apply_torques(robot.pd_torques(target, self.q, self.dq))
            pb.stepSimulation(physicsClientId=c)
            self.q, self.dq = robot.read_joints()

    def step_joint_torques(self, tau: Sequence[float], steps: int) -> None:
        robot, c = self.robot, self.client
        for _ in range(steps):
            robot.apply_torques(robot.safe_torques(tau, self.dq))
            pb.stepSimulation(physicsClientId=c)
            self.q, self.dq = robot.read_joints()

    def fingertip_positions(self, fresh: bool) -> list[float]:
        return self.robot.fingertip_positions(forward_kinematics=fresh)

    def gravity_torques(self, q: Sequence[float]) -> np.ndarray:
        return self.robot.gravity_torques(q)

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

    def block_state(self, index: int) -> BlockState:
        """Position (3), quaternion (4), linear (3) and angular (3) velocity of block ``index``."""
        block, c = self.blocks[index], self.client
        position, orientation = pb.getBasePositionAndOrientation(block, physicsClientId=c)
        linear, angular = pb.getBaseVelocity(block, physicsClientId=c)
        return position, orientation, linear, angular

    # -- what the scripted controllers read ----------------------------------------------------
    def read_joints(self) -> tuple[list[float], list[float]]:
        return self.robot.read_joints()

    def fingertip_jacobians(self, q: Sequence[float]) -> list[np.ndarray]:
        robot, zeros = self.robot, [0.0] * len(q)
        jacobians = []
        for i, tip in enumerate(robot.tips):
            jacobian, _ = pb.calculateJacobian(
                robot.body, tip, [0.0, 0.0, 0.0], list(q), zeros, zeros, physicsClientId=self.client
            )
            jacobians.append(np.array(jacobian)[:, 3 * i : 3 * i + 3])
        return jacobians

    def block_pose(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        p, o = pb.getBasePositionAndOrientation(self.blocks[index], physicsClientId=self.client)
        return np.array(p), np.array(pb.getMatrixFromQuaternion(o)).reshape(3, 3)

    def set_fingertip_friction(self, friction: float) -> bool:
        """Only ``lateralFriction`` is passed: a changeDynamics call with only that keyword reaches a
        link (see :class:`~cc_envs.manipulation.robot.TriFinger`)."""
        robot, client, patched = self.robot, self.client, False
        for link in robot.lower_links:
            if abs(pb.getDynamicsInfo(robot.body, link, physicsClientId=client)[1] - friction) > 1e-9:
                pb.changeDynamics(robot.body, link, lateralFriction=friction, physicsClientId=client)
                patched = True
        return patched

    def checkpoint(self) -> object:
        return pb.saveState(physicsClientId=self.client)

    def rollback(self, token: object) -> None:
        # The joint reading of the last step is kept, as the controllers' recorded runs had it.
        pb.restoreState(token, physicsClientId=self.client)

    def release(self, token: object) -> None:
        pb.removeState(token, physicsClientId=self.client)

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
        self.q, self.dq = self.robot.read_joints()

    def render(self, width: int, height: int) -> np.ndarray:
        """pybullet's tiny renderer, a fixed camera looking down on the arena at 45 degrees."""
        c = self.client
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=(0.0, 0.0, 0.05),
            distance=0.65,
            yaw=0.0,
            pitch=-45.0,
            roll=0.0,
            upAxisIndex=2,
            physicsClientId=c,
        )
        projection = pb.computeProjectionMatrixFOV(60.0, width / height, 0.01, 5.0, physicsClientId=c)
        _, _, rgba, _, _ = pb.getCameraImage(
            width, height, view, projection, renderer=pb.ER_TINY_RENDERER, physicsClientId=c
        )
        frame = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
        return frame[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the pybullet client (safe to call twice)."""
        if self.client is not None:
            if pb.isConnected(self.client):
                pb.disconnect(self.client)
            self.client = None
