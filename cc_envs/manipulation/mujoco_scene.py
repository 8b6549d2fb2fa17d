"""The TriFinger scene in MuJoCo: the same stage, robot and blocks as the pybullet scene.

:class:`MujocoScene` implements :class:`~cc_envs.manipulation.scene.TriFingerScene` for
``simulator="mujoco"``. The model (:mod:`cc_envs.manipulation.mujoco_model`) runs CausalWorld's
PD loop inside ``mj_step``, so one env step is one ``mj_step`` call of ``frame_skip`` steps and a
population can step in ``mujoco.rollout``. The start state is MuJoCo's whole integration state
(warm start included), so a restored world continues exactly as a freshly built one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from cc_envs.core import BatchedRollout
from cc_envs.factors import FactorValue
from cc_envs.manipulation.mujoco_model import (
    FINGER_ANGLES,
    JOINT_NAMES,
    build_spec,
    set_block_dynamics,
    set_friction,
)
from cc_envs.manipulation.robot import INITIAL_JOINT_POSITIONS, NUM_JOINTS, ROBOT_MODELS
from cc_envs.manipulation.scene import BlockState, TriFingerScene


def block_states(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Blocks' observed state (..., 13) from their free joints' ``qpos`` (..., 7) and ``qvel`` (..., 6):
    position, quaternion (x, y, z, w), linear velocity and angular velocity in the world frame, as
    pybullet reports them (MuJoCo's free-joint angular velocity is in the body frame).

    Elementwise arithmetic only, so that one block and a batch of them give the same bits.
    """
    w, x, y, z = qpos[..., 3], qpos[..., 4], qpos[..., 5], qpos[..., 6]
    a, b, c = qvel[..., 3], qvel[..., 4], qvel[..., 5]
    out = np.empty(qpos.shape[:-1] + (13,))
    out[..., 0:3] = qpos[..., 0:3]
    out[..., 3], out[..., 4], out[..., 5], out[..., 6] = x, y, z, w
    out[..., 7:10] = qvel[..., 0:3]
    out[..., 10] = (1.0 - 2.0 * (y * y + z * z)) * a + 2.0 * (x * y - w * z) * b + 2.0 * (x * z + w * y) * c
    out[..., 11] = 2.0 * (x * y + w * z) * a + (1.0 - 2.0 * (x * x + z * z)) * b + 2.0 * (y * z - w * x) * c
    out[..., 12] = 2.0 * (x * z - w * y) * a + 2.0 * (y * z + w * x) * b + (1.0 - 2.0 * (x * x + y * y)) * c
    return out


STATE = mujoco.mjtState.mjSTATE_INTEGRATION
"""What a snapshot holds: everything ``mj_step`` reads (positions, velocities, controls, mocap
poses, the solver's warm start)."""
ROLLOUT_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
"""The state ``mujoco.rollout`` starts from and records (time first, then ``qpos``, ``qvel``, ...)."""
_CAMERA = {"lookat": (0.0, 0.0, 0.05), "distance": 0.65, "azimuth": 90.0, "elevation": -45.0}


class MujocoScene(TriFingerScene):
    """A TriFinger robot with blocks (and optionally one goal marker per block) in MuJoCo.

    Parameters are those of :class:`~cc_envs.manipulation.scene.TriFingerScene`.

    Attributes
    ----------
    model, data
        The compiled ``mujoco.MjModel`` and its ``MjData`` (rebuilt with the world).
    """

    simulator = "mujoco"

    def __init__(
        self,
        robot: str,
        fingertip_friction: float,
        start_xy: Sequence[tuple[float, float]],
        goals: bool,
    ) -> None:
        super().__init__(robot, fingertip_friction, start_xy, goals)
        self.model: mujoco.MjModel
        self.data: mujoco.MjData
        self._renderer: mujoco.Renderer | None = None
        self._render_data: mujoco.MjData | None = None
        self._torque_mode = False
        self._block_frictions: list[float] = []

    def build(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        spec = build_spec(self.robot_name, self.fingertip_friction, properties, self.start_xy, self.has_goals)
        model = spec.compile()
        self.model, self.data = model, mujoco.MjData(model)
        self._scratch = mujoco.MjData(model)  # gravity_torques' inverse dynamics, at zero velocity
        self._render_data = None
        self._close_renderer()
        self._torque_mode = False
        self.geometry = tuple((p["shape"], p["size"]) for p in properties)
        joints = [model.joint(name) for name in JOINT_NAMES]
        first = np.arange(NUM_JOINTS)
        if not (
            np.array_equal([j.qposadr[0] for j in joints], first)
            and np.array_equal([j.dofadr[0] for j in joints], first)
        ):
            raise RuntimeError("the robot's joints must come first in the MuJoCo model")
        self.joint_lower = model.jnt_range[[j.id for j in joints], 0].copy()
        self.joint_upper = model.jnt_range[[j.id for j in joints], 1].copy()
        robot = ROBOT_MODELS[self.robot_name]
        self.action_low, self.action_high = np.tile(robot.action_low, 3), np.tile(robot.action_high, 3)
        self.kp = np.tile(robot.kp, 3)
        self._kd = np.tile(robot.kd, 3)
        self._tips = [model.site(f"tip_{angle}").id for angle in FINGER_ANGLES]
        blocks = [model.joint(f"block_{i}") for i in range(len(properties))]
        self._block_qpos = [int(j.qposadr[0]) for j in blocks]
        self._block_qvel = [int(j.dofadr[0]) for j in blocks]
        goals = range(len(properties)) if self.has_goals else range(0)
        self._goal_mocap = [int(model.body(f"goal_{i}").mocapid[0]) for i in goals]
        self.set_dynamics(properties)
        data = self.data
        data.qpos[:NUM_JOINTS] = INITIAL_JOINT_POSITIONS
        data.ctrl[:] = INITIAL_JOINT_POSITIONS
        mujoco.mj_forward(model, data)
        self._start = np.empty(mujoco.mj_stateSize(model, STATE))
        mujoco.mj_getState(model, data, self._start, STATE)

    def set_dynamics(self, properties: Sequence[Mapping[str, FactorValue]]) -> None:
        self._block_frictions = [float(p["friction"]) for p in properties]
        set_block_dynamics(self.model, self._scratch, properties, self.fingertip_friction)

    def restore_start(self) -> None:
        self._set_state(self._start)

    def _set_state(self, state: np.ndarray) -> None:
        """Set MuJoCo's integration state (:data:`STATE`) and recompute what it implies."""
        model, data = self.model, self.data
        mujoco.mj_setState(model, data, state, STATE)
        mujoco.mj_forward(model, data)
        self._read_joints()

    def _read_joints(self) -> None:
        data = self.data
        self.q = data.qpos[:NUM_JOINTS].tolist()
        self.dq = data.qvel[:NUM_JOINTS].tolist()

    # -- control -------------------------------------------------------------------------------
    def set_torque_mode(self, torque: bool) -> None:
        """The actuators as motors (``torque``: the control is the torque) or as CausalWorld's PD
        loop (the control is the joint target); the steps set it themselves."""
        if torque == self._torque_mode:
            return
        model = self.model
        if torque:
            model.actuator_gainprm[:, 0] = 1.0
            model.actuator_biasprm[:, :3] = 0.0
        else:
            model.actuator_gainprm[:, 0] = self.kp
            model.actuator_biasprm[:, 1] = -self.kp
            model.actuator_biasprm[:, 2] = -self._kd
        self._torque_mode = torque

    def step_joint_positions(self, target: Sequence[float], steps: int) -> None:
        if self._torque_mode:
            self.set_torque_mode(False)
        self.data.ctrl[:] = target
        mujoco.mj_step(self.model, self.data, steps)
        self._read_joints()

    def step_joint_torques(self, tau: Sequence[float], steps: int) -> None:
        if not self._torque_mode:
            self.set_torque_mode(True)
        self.data.ctrl[:] = tau
        mujoco.mj_step(self.model, self.data, steps)
        self._read_joints()

    # -- state ---------------------------------------------------------------------------------
    def fingertip_positions(self, fresh: bool) -> list[float]:
        # mj_step leaves the frames of the state before its last integration: recompute them.
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self._tips].ravel().tolist()

    def block_state(self, index: int) -> BlockState:
        a, v = self._block_qpos[index], self._block_qvel[index]
        # block_states' arithmetic on Python floats, operation for operation (the same bits; NumPy
        # on arrays of 7 values costs more than the arithmetic).
        px, py, pz, w, x, y, z = self.data.qpos[a : a + 7].tolist()
        vx, vy, vz, wa, wb, wc = self.data.qvel[v : v + 6].tolist()
        angular = (
            (1.0 - 2.0 * (y * y + z * z)) * wa + 2.0 * (x * y - w * z) * wb + 2.0 * (x * z + w * y) * wc,
            2.0 * (x * y + w * z) * wa + (1.0 - 2.0 * (x * x + z * z)) * wb + 2.0 * (y * z - w * x) * wc,
            2.0 * (x * z - w * y) * wa + 2.0 * (y * z + w * x) * wb + (1.0 - 2.0 * (x * x + y * y)) * wc,
        )
        return (px, py, pz), (x, y, z, w), (vx, vy, vz), angular

    def block_states_from(self, qpos: np.ndarray, qvel: np.ndarray, index: int) -> np.ndarray:
        """:func:`block_states` of block ``index`` from whole ``qpos`` (..., nq) and ``qvel`` (..., nv)."""
        a, v = self._block_qpos[index], self._block_qvel[index]
        return block_states(qpos[..., a : a + 7], qvel[..., v : v + 6])

    def rollout_start(self) -> tuple[np.ndarray, np.ndarray]:
        """The current state as ``mujoco.rollout`` takes it: the full physics state and the warm start."""
        state = np.empty(mujoco.mj_stateSize(self.model, ROLLOUT_STATE))
        mujoco.mj_getState(self.model, self.data, state, ROLLOUT_STATE)
        return state, self.data.qacc_warmstart.copy()

    @classmethod
    def batched_rollout(cls) -> BatchedRollout | None:
        """Every plan in every env in one threaded ``mujoco.rollout`` call
        (:func:`~cc_envs.manipulation.mujoco_rollout.rollout_mujoco_envs`)."""
        from cc_envs.manipulation.mujoco_rollout import rollout_mujoco_envs

        return rollout_mujoco_envs

    def place_block(self, index: int, x: float, y: float, yaw: float, size: float) -> None:
        data = self.data
        a, v = self._block_qpos[index], self._block_qvel[index]
        half = 0.5 * float(yaw)
        data.qpos[a : a + 3] = (float(x), float(y), 0.5 * float(size))
        data.qpos[a + 3 : a + 7] = (math.cos(half), 0.0, 0.0, math.sin(half))
        data.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def place_goal(self, index: int, position: Sequence[float], orientation: Sequence[float]) -> None:
        k = self._goal_mocap[index]
        x, y, z, w = (float(value) for value in orientation)
        self.data.mocap_pos[k] = [float(value) for value in position]
        self.data.mocap_quat[k] = (w, x, y, z)

    def gravity_torques(self, q: Sequence[float]) -> np.ndarray:
        model, scratch = self.model, self._scratch
        scratch.qpos[:] = self.data.qpos
        scratch.qpos[:NUM_JOINTS] = [float(v) for v in q]
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        bias = np.zeros(model.nv)
        mujoco.mj_rne(model, scratch, 0, bias)
        return bias[:NUM_JOINTS].copy()

    # -- what the scripted controllers read ----------------------------------------------------
    def read_joints(self) -> tuple[list[float], list[float]]:
        return self.data.qpos[:NUM_JOINTS].tolist(), self.data.qvel[:NUM_JOINTS].tolist()

    def fingertip_jacobians(self, q: Sequence[float]) -> list[np.ndarray]:
        model, data = self.model, self.data
        if not np.array_equal(np.asarray(q, dtype=float), data.qpos[:NUM_JOINTS]):
            raise ValueError("fingertip_jacobians: MuJoCo's Jacobians are the current joint positions'")
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jacobian = np.empty((3, model.nv))
        out = []
        for i, site in enumerate(self._tips):
            mujoco.mj_jacSite(model, data, jacobian, None, site)
            out.append(jacobian[:, 3 * i : 3 * i + 3].copy())
        return out

    def block_pose(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        a = self._block_qpos[index]
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, self.data.qpos[a + 3 : a + 7])
        return self.data.qpos[a : a + 3].copy(), rotation.reshape(3, 3)

    def set_fingertip_friction(self, friction: float) -> bool:
        if friction == self.fingertip_friction:
            return False
        self.fingertip_friction = float(friction)
        set_friction(self.model, self.fingertip_friction, self._block_frictions)
        return True

    def checkpoint(self) -> object:
        state = np.empty(mujoco.mj_stateSize(self.model, STATE))
        mujoco.mj_getState(self.model, self.data, state, STATE)
        return state

    def rollback(self, token: object) -> None:
        self._set_state(np.asarray(token))

    def release(self, token: object) -> None:
        pass

    # -- snapshots -----------------------------------------------------------------------------
    def snapshot(self) -> bytes:
        state = np.empty(mujoco.mj_stateSize(self.model, STATE))
        mujoco.mj_getState(self.model, self.data, state, STATE)
        return state.tobytes()

    def restore_snapshot(self, data: bytes) -> None:
        state = np.frombuffer(data, dtype=np.float64)
        if state.size != mujoco.mj_stateSize(self.model, STATE):
            raise ValueError("the snapshot is of another MuJoCo scene (its state size differs)")
        self._set_state(state.copy())

    # -- rendering -----------------------------------------------------------------------------
    def render(self, width: int, height: int) -> np.ndarray:
        """MuJoCo's renderer (``MUJOCO_GL=egl`` without a display), the pybullet scene's camera."""
        model = self.model
        renderer = self._renderer
        if renderer is None or (renderer.width, renderer.height) != (width, height):
            self._close_renderer()
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, height)
            renderer = self._renderer = mujoco.Renderer(model, height, width)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
                renderer.scene.flags[flag] = 0  # a quarter of a frame's time, and no use here
        camera = mujoco.MjvCamera()
        camera.lookat[:] = _CAMERA["lookat"]
        camera.distance, camera.azimuth, camera.elevation = (
            _CAMERA["distance"],
            _CAMERA["azimuth"],
            _CAMERA["elevation"],
        )
        # The frame of the current positions and goal markers (mj_step leaves the derived quantities
        # of the step's start in ``data``), computed on a copy so that a frame changes nothing else.
        view = self._render_data
        if view is None:
            view = self._render_data = mujoco.MjData(model)
        data = self.data
        view.qpos[:], view.mocap_pos[:], view.mocap_quat[:] = data.qpos, data.mocap_pos, data.mocap_quat
        mujoco.mj_kinematics(model, view)
        renderer.update_scene(view, camera)
        return renderer.render().copy()

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        self._close_renderer()
