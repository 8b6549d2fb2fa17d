"""TriFinger + block environment with causal factors (pybullet).

One class serves CausalMass-v0, CausalSizeMass-v0 and CausalShapeSizeMass-v0; they share the scene
and differ only in ``task`` (which factors are causal, and the paper's experiment grid).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as pb
from gymnasium import spaces

from cc_envs.core import CEMSettings
from cc_envs.factors import FactorSpace, FactorValue
from cc_envs.manipulation.arena import BLOCK_SHAPES, build_stage, create_block, set_block_dynamics
from cc_envs.manipulation.robot import (
    FINGER_FRICTION,
    INITIAL_JOINT_POSITIONS,
    MAX_TORQUE,
    NUM_JOINTS,
    PHYSICS_DT,
    TriFinger,
)
from cc_envs.manipulation.tasks import BLOCK_FACTORS, TASKS, BlockTask

ACTION_MODES = ("joint_positions", "joint_torques")

# (name, size) of every observation part, in order (CausalWorld's structured layout, no goal).
_OBSERVATION_PARTS = (
    ("time_left", 1),
    ("joint_positions", 9),
    ("joint_velocities", 9),
    ("fingertip_positions", 9),
    ("block_type", 1),
    ("block_size", 3),
    ("block_position", 3),
    ("block_orientation", 4),
    ("block_linear_velocity", 3),
    ("block_angular_velocity", 3),
)
_GEOMETRY_FACTORS = ("shape", "size")


def block_pose(observations: np.ndarray, slices: Mapping[str, slice]) -> np.ndarray:
    """Block position and sign-canonical quaternion, (..., 7).

    ``q`` and ``-q`` are the same rotation; flipping every quaternion to ``w >= 0`` keeps a
    trajectory comparison from seeing a jump where the rotation is continuous.
    """
    position = observations[..., slices["block_position"]]
    quaternion = observations[..., slices["block_orientation"]]
    sign = np.where(quaternion[..., 3:4] < 0.0, -1.0, 1.0)
    return np.concatenate([position, sign * quaternion], axis=-1)


def block_displacement(observations: np.ndarray, slices: Mapping[str, slice]) -> np.ndarray:
    """Block position relative to its first recorded step, (..., T, 3); time is axis -2.

    The raw position carries the block's size in its height (z = size / 2 at rest), which any
    plan, even one that never touches the block, reveals; the displacement only shows what the
    experiment did to the block.
    """
    position = observations[..., slices["block_position"]]
    return position - position[..., :1, :]


def _observation_slices() -> dict[str, slice]:
    slices, start = {}, 0
    for name, size in _OBSERVATION_PARTS:
        slices[name] = slice(start, start + size)
        start += size
    return slices


class TriFingerBlockEnv(gym.Env[np.ndarray, np.ndarray]):
    """A TriFinger robot and one block (cube or rigid sphere) whose physics are causal factors.

    Physics runs at 250 Hz (4 ms); each env step holds the action for ``frame_skip`` physics steps.
    Every episode starts from the same state: the fingers raised clear of the block, the block
    resting at the centre of the arena at z = height / 2. Experiments apply open-loop action plans
    to many such envs that differ only in their factors.

    Parameters
    ----------
    task
        ``"mass"``, ``"size_mass"`` or ``"shape_size_mass"``: which block properties are causal
        factors (``factor_space``) and the paper's experiment grid.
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
        Episode length in env steps; the time-left observation counts down to 0 over it and the env
        truncates at it. Default 198, the paper's experiment (6 actions held 33 steps each).
    factors
        Initial values of the causal factors (validated; defaults fill the rest).
    fixed_factors
        Values of block properties that are not causal factors of the task (e.g. ``{"friction":
        0.5}`` or, for ``task="mass"``, ``{"shape": "sphere"}``). Validated against the block's
        validity bounds.
    render_mode
        None or ``"rgb_array"`` (pybullet's tiny renderer, fixed camera on the arena).
    render_width, render_height
        Frame size in pixels.
    fingertip_friction
        Lateral friction coefficient of the fingertips (the lower finger links). Default 0.1,
        CausalWorld's; pybullet multiplies it by the block's friction (1 by default). The limits of
        what the fingers can lift and push at 0.1, 0.5 and 1.0 are in ``docs/robot_limits.md``.

    Observation
    -----------
    A float64 vector of 45 values (``observation_slices`` names each part): time left (1, s), joint
    positions (9, rad), joint velocities (9, rad/s), fingertip positions (9 = 3 tips x xyz, m),
    block type (1: index into ("cube", "sphere")), block size (3, m: edge or diameter on each
    axis), block position (3, m, the table top is z = 0), block orientation (4, quaternion x, y, z,
    w), block linear velocity (3, m/s), block angular velocity (3, rad/s).

    Reward and episode end
    ----------------------
    The reward is 0: these are experiment environments, rewarded by the causal-curiosity score of
    a whole population. ``terminated`` is always False; ``truncated`` is True on step
    ``episode_steps``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 250}
    default_curiosity_features: tuple[str, ...] = ("block_position",)
    """Observation parts the causal-curiosity reward compares by default (the paper's code)."""
    derived_features = {"block_pose": block_pose, "block_displacement": block_displacement}
    """Features computed from observations: name -> ``f(observations, observation_slices)``."""
    experiment_defaults = CEMSettings(horizon=6, action_repeat=33)
    """The paper's experiment shape: 6 actions, each held 33 steps of 4 ms (198 steps)."""

    def __init__(
        self,
        task: str = "mass",
        robot: str = "edu",
        frame_skip: int = 1,
        action_mode: str = "joint_positions",
        normalize_observations: bool = False,
        episode_steps: int = 198,
        factors: Mapping[str, FactorValue] | None = None,
        fixed_factors: Mapping[str, FactorValue] | None = None,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        fingertip_friction: float = FINGER_FRICTION,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {action_mode!r}; choose one of {ACTION_MODES}")
        if not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip must be an int >= 1, got {frame_skip!r}")
        if not isinstance(episode_steps, (int, np.integer)) or episode_steps < 1:
            raise ValueError(f"episode_steps must be an int >= 1, got {episode_steps!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.task: BlockTask = TASKS[task]
        self.robot_name = robot
        if not (isinstance(fingertip_friction, (int, float)) and 0.0 <= fingertip_friction <= 10.0):
            raise ValueError(f"fingertip_friction must be a number in [0, 10], got {fingertip_friction!r}")
        self.fingertip_friction = float(fingertip_friction)
        self.frame_skip = int(frame_skip)
        self.action_mode = action_mode
        self.normalize_observations = bool(normalize_observations)
        self.episode_steps = int(episode_steps)
        self.render_mode = render_mode
        self.render_width, self.render_height = int(render_width), int(render_height)
        self._dt = self.frame_skip * PHYSICS_DT
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._dt}

        self.factor_space: FactorSpace = self.task.factor_space
        """The causal factors of this task with the values the simulator accepts."""
        fixed = BLOCK_FACTORS.validate(fixed_factors or {}, partial=True)
        clash = sorted(set(fixed) & set(self.factor_space.names))
        if clash:
            raise ValueError(
                f"fixed_factors {clash} are causal factors of task {task!r}; pass them in factors"
            )
        self._fixed: dict[str, FactorValue] = {**BLOCK_FACTORS.default, **fixed}
        self._factors: dict[str, FactorValue] = {
            **self.factor_space.default,
            **self.factor_space.validate(factors or {}, partial=True),
        }

        self.observation_slices: dict[str, slice] = _observation_slices()
        """Name -> slice of every part of the observation vector."""
        self.action_space = spaces.Box(-1.0, 1.0, shape=(NUM_JOINTS,), dtype=np.float32)
        self._client = pb.connect(pb.DIRECT)
        self._built_geometry: tuple[FactorValue, FactorValue] | None = None
        self._build_world()
        low, high = self._normalization_ranges()
        self._obs_center, self._obs_half = 0.5 * (high + low), 0.5 * (high - low)
        if self.normalize_observations:
            self.observation_space = spaces.Box(-1.0, 1.0, shape=low.shape, dtype=np.float64)
        else:
            # Infinite bounds for quantities with no hard limit (velocities, positions), so that
            # every observation lies inside the space.
            bounded = ("time_left", "block_type", "block_size", "block_orientation")
            for name, part in self.observation_slices.items():
                if name not in bounded:
                    low[part], high[part] = -np.inf, np.inf
            self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._elapsed_steps = 0

    # -- properties ----------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Duration of one env step in seconds (``frame_skip`` x 4 ms)."""
        return self._dt

    @property
    def factors(self) -> dict[str, FactorValue]:
        """Current values of the causal factors (a copy)."""
        return dict(self._factors)

    @property
    def block_properties(self) -> dict[str, FactorValue]:
        """Every simulated block property: the causal factors and the fixed ones."""
        return {**self._fixed, **self._factors}

    @property
    def training_space(self) -> FactorSpace:
        """The causal factors restricted to the paper's training range."""
        return self.task.training_space

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The paper's experiment grid of this task, one factor dict per environment."""
        return self.task.experiment_grid()

    # -- scene ---------------------------------------------------------------------------------
    def _build_world(self) -> None:
        """(Re)build the whole scene for the current factors and save its start state."""
        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setTimeStep(PHYSICS_DT, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        build_stage(c)
        self.robot = TriFinger(c, self.robot_name, self.fingertip_friction)
        props = self.block_properties
        self._block = create_block(c, props["shape"], props["size"])
        self._built_geometry = (props["shape"], props["size"])
        self._act_center = (0.5 * (self.robot.action_high + self.robot.action_low)).tolist()
        self._act_half = (0.5 * (self.robot.action_high - self.robot.action_low)).tolist()
        self.robot.reset_joints(INITIAL_JOINT_POSITIONS)
        set_block_dynamics(c, self._block, props["mass"], props["friction"])
        self._start_state = pb.saveState(physicsClientId=c)
        self._obs = np.zeros(sum(size for _, size in _OBSERVATION_PARTS))
        s = self.observation_slices
        self._obs[s["block_type"]] = BLOCK_SHAPES.index(props["shape"])
        self._obs[s["block_size"]] = props["size"]
        self._restore_start()

    def _restore_start(self) -> None:
        c = self._client
        # restoreState does not drop contact manifolds that the saved state lacks, so contacts left
        # by the previous episode would warm-start the solver and make the episode depend on
        # history (measured: block trajectories 0.5 m apart). Parking the block far away and the
        # fingers in their start pose makes the broad phase drop every pair first, as in a fresh world.
        pb.resetBasePositionAndOrientation(
            self._block, (0.0, 0.0, 10.0), (0.0, 0.0, 0.0, 1.0), physicsClientId=c
        )
        self.robot.reset_joints(INITIAL_JOINT_POSITIONS)
        pb.performCollisionDetection(physicsClientId=c)
        pb.restoreState(self._start_state, physicsClientId=c)
        self._q, self._dq = self.robot.read_joints()

    def set_factors(self, **values: FactorValue) -> None:
        """Intervene on causal factors: ``do(factor = value)``, lasting across resets until changed.

        Mass and friction change the running simulation at once. A change of shape or size
        rebuilds the scene, which also puts the robot and block back in the start state.

        Raises
        ------
        ValueError
            Naming the factor and its allowed range, for an unknown factor, a wrong type, NaN or an
            out-of-range value. Nothing is changed then.
        """
        new = self.factor_space.validate(values, partial=True)
        self._factors.update(new)
        props = self.block_properties
        if (props["shape"], props["size"]) != self._built_geometry:
            self._build_world()
        else:
            set_block_dynamics(self._client, self._block, props["mass"], props["friction"])

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Restore the start state; ``options={"factors": {...}}`` intervenes first.

        The start state is deterministic (no reset noise: the factors must be the only difference
        between envs of a population), so ``seed`` only seeds ``self.np_random``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        factors = options.pop("factors", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; supported: ['factors']")
        if factors is not None:
            self.set_factors(**factors)
        self._restore_start()
        self._elapsed_steps = 0
        return self._observation(), {"factors": dict(self._factors)}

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
        a = [1.0 if x > 1.0 else -1.0 if x < -1.0 else x for x in values]
        robot, c = self.robot, self._client
        if self.action_mode == "joint_positions":
            target = [m + h * x for m, h, x in zip(self._act_center, self._act_half, a)]
            for _ in range(self.frame_skip):
                robot.apply_torques(robot.pd_torques(target, self._q, self._dq))
                pb.stepSimulation(physicsClientId=c)
                self._q, self._dq = robot.read_joints()
        else:
            tau = [MAX_TORQUE * x for x in a]
            for _ in range(self.frame_skip):
                robot.apply_torques(robot.safe_torques(tau, self._dq))
                pb.stepSimulation(physicsClientId=c)
                self._q, self._dq = robot.read_joints()
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.episode_steps
        return self._observation(), 0.0, False, truncated, {"factors": dict(self._factors)}

    def hold_action(self) -> np.ndarray:
        """The action that holds the robot still in its current pose, (9,) float32 in [-1, 1].

        Gravity is balanced exactly (inverse dynamics at the current joint positions), so stepping
        it from rest leaves the robot where it is: a no-op action for users and tests.
        """
        tau_gravity = self.robot.gravity_torques(self._q)
        if self.action_mode == "joint_positions":
            return self.joint_position_action(np.asarray(self._q) + tau_gravity / self.robot.kp)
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
        o, c = self._obs, self._client
        steps = self._elapsed_steps
        o[0] = max(self.episode_steps - steps, 0) * self._dt
        o[1:19] = self._q + self._dq
        o[19:28] = self.robot.fingertip_positions(forward_kinematics=steps == 0)
        position, orientation = pb.getBasePositionAndOrientation(self._block, physicsClientId=c)
        linear, angular = pb.getBaseVelocity(self._block, physicsClientId=c)
        o[32:45] = position + orientation + linear + angular
        if self.normalize_observations:
            return np.clip((o - self._obs_center) / self._obs_half, -1.0, 1.0)
        return o.copy()

    def _normalization_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-part ranges that ``normalize_observations`` maps onto [-1, 1] (then clips).

        CausalWorld's bounds, except the block velocities (CausalWorld: 0.5 m/s and pi rad/s),
        widened so that a rolling sphere or a dropped block is not clipped.
        """
        size = BLOCK_FACTORS["size"]
        ranges = {
            "time_left": ([0.0], [self.episode_steps * self.dt]),
            "joint_positions": (self.robot.joint_lower, self.robot.joint_upper),
            "joint_velocities": ([-50.0] * 9, [50.0] * 9),
            "fingertip_positions": ([-0.5, -0.5, 0.0] * 3, [0.5, 0.5, 0.5] * 3),
            "block_type": ([0.0], [len(BLOCK_SHAPES) - 1.0]),
            "block_size": ([size.low] * 3, [size.high] * 3),
            "block_position": ([-0.5, -0.5, 0.0], [0.5, 0.5, 0.5]),
            "block_orientation": ([-1.0] * 4, [1.0] * 4),
            "block_linear_velocity": ([-2.0] * 3, [2.0] * 3),
            "block_angular_velocity": ([-50.0] * 3, [50.0] * 3),
        }
        low = np.concatenate([np.asarray(ranges[name][0], float) for name, _ in _OBSERVATION_PARTS])
        high = np.concatenate([np.asarray(ranges[name][1], float) for name, _ in _OBSERVATION_PARTS])
        return low, high

    # -- rendering and cleanup -----------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB frame (render_height, render_width, 3) uint8 from a fixed camera, or None."""
        if self.render_mode != "rgb_array":
            return None
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=(0.0, 0.0, 0.05),
            distance=0.65,
            yaw=0.0,
            pitch=-45.0,
            roll=0.0,
            upAxisIndex=2,
            physicsClientId=self._client,
        )
        aspect = self.render_width / self.render_height
        projection = pb.computeProjectionMatrixFOV(60.0, aspect, 0.01, 5.0, physicsClientId=self._client)
        _, _, rgba, _, _ = pb.getCameraImage(
            self.render_width,
            self.render_height,
            view,
            projection,
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self._client,
        )
        frame = np.asarray(rgba, dtype=np.uint8).reshape(self.render_height, self.render_width, 4)
        return frame[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the pybullet client (safe to call twice)."""
        if getattr(self, "_client", None) is not None:
            if pb.isConnected(self._client):
                pb.disconnect(self._client)
            self._client = None
