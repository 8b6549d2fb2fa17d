"""The TriFinger robot in pybullet: the official model, CausalWorld's PD loop and torque limits.

The URDFs and meshes come from the robot makers' package ``robot-properties-fingers``. Its Python
module imports Pinocchio at import time, which we do not need, so the files are located through the
package's import spec without executing it.

Joint order everywhere is finger 0, 120, 240, each (upper, middle, lower): 9 joints.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

NUM_JOINTS = 9
PHYSICS_DT = 1.0 / 250.0
"""Physics time step in seconds (250 Hz, as in CausalWorld)."""

MAX_TORQUE = 0.36
"""Joint torque limit in N m (CausalWorld's safety limit)."""

SAFETY_KD = np.tile([0.08, 0.08, 0.04], 3)
"""Velocity damping subtracted after the first torque clip, in N m s / rad (CausalWorld)."""
_SAFETY_KD = SAFETY_KD.tolist()

URDF_FINGER_FRICTION = 0.5
"""Lateral friction of the finger links as the URDF gives it, and the default fingertip friction.
pybullet multiplies the two bodies' coefficients, so a finger on a block of friction 1 slides at 0.5."""

INITIAL_JOINT_POSITIONS = np.tile([0.0, 1.2, -2.4], 3)
"""Reset pose in rad: the tips hang about 0.21 m above the table, clear of a 0.12 m block."""


@dataclass(frozen=True)
class RobotModel:
    """Static description of one TriFinger variant.

    Attributes
    ----------
    urdf
        Path of the URDF inside ``robot_properties_fingers/urdf``.
    base_height
        z of the URDF origin above the table top in m. Chosen so that the fingertips are 1 cm
        above the table with all joints at 0, as in CausalWorld's stage.
    kp, kd
        PD gains per joint of one finger (N m / rad, N m s / rad).
    action_low, action_high
        Joint-position bounds of one finger in rad; normalised actions map [-1, 1] onto them.
    """

    urdf: str
    base_height: float
    kp: tuple[float, float, float]
    kd: tuple[float, float, float]
    action_low: tuple[float, float, float]
    action_high: tuple[float, float, float]


ROBOT_MODELS: dict[str, RobotModel] = {
    # Edu: CausalWorld's robot, gains and joint-position bounds.
    "edu": RobotModel(
        urdf="edu/trifingeredu.urdf",
        base_height=0.047,
        kp=(10.0, 10.0, 10.0),
        kd=(0.1, 0.3, 0.001),
        action_low=(-1.57, -1.2, -3.0),
        action_high=(1.0, 1.57, 3.0),
    ),
    # Pro: the real robot's soft joint limits. trifinger_simulation's Pro gains (Kp 15/15/9,
    # Kd 0.5/1.0/0.5) are tuned for 1 kHz and chatter at 250 Hz (measured: 0.05 rad hold error,
    # oscillating), so the Pro uses CausalWorld's gains too (hold error < 1e-7 rad).
    "pro": RobotModel(
        urdf="pro/trifingerpro.urdf",
        base_height=0.040,
        kp=(10.0, 10.0, 10.0),
        kd=(0.1, 0.3, 0.001),
        action_low=(-0.33, 0.0, -2.7),
        action_high=(1.0, 1.57, 0.0),
    ),
}

_FINGER_ANGLES = (0, 120, 240)


def urdf_path(robot: str) -> Path:
    """Absolute path of the official URDF for ``robot`` (``"edu"`` or ``"pro"``)."""
    if robot not in ROBOT_MODELS:
        raise ValueError(f"unknown robot {robot!r}; choose one of {sorted(ROBOT_MODELS)}")
    spec = importlib.util.find_spec("robot_properties_fingers")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("robot-properties-fingers is not installed: pip install robot-properties-fingers")
    path = Path(next(iter(spec.submodule_search_locations))) / "urdf" / ROBOT_MODELS[robot].urdf
    if not path.is_file():
        raise FileNotFoundError(f"TriFinger URDF not found at {path}")
    return path


def touching_link_pairs() -> list[tuple[str, str]]:
    """The robot's link pairs (URDF link names) whose contacts the scenes filter: links within two
    joints of each other on one finger, and each finger's base against the other fingers' links
    (see :meth:`TriFinger._filter_self_collisions`)."""
    chain = ("base", "upper", "middle", "lower", "tip")
    fingers = [[f"finger_{part}_link_{angle}" for part in chain] for angle in _FINGER_ANGLES]
    pairs = []
    for finger in fingers:
        pairs += [(finger[i], finger[j]) for i in range(5) for j in range(i + 1, min(i + 3, 5))]
    for a, finger_a in enumerate(fingers):
        for finger_b in fingers[a + 1 :]:
            pairs += [(finger_a[0], link) for link in finger_b] + [
                (link, finger_b[0]) for link in finger_a[1:]
            ]
    return pairs


class TriFinger:
    """A TriFinger loaded into one pybullet client, with CausalWorld's low-level control.

    Parameters
    ----------
    client
        pybullet physics client id.
    robot
        ``"edu"`` (CausalWorld's robot) or ``"pro"``.
    fingertip_friction
        Lateral friction of the lower finger links, whose meshes end in the fingertips (the real
        robot's tips are rubber-like); the other links keep :data:`URDF_FINGER_FRICTION`.
    """

    def __init__(
        self, client: int, robot: str = "edu", fingertip_friction: float = URDF_FINGER_FRICTION
    ) -> None:
        self.client = client
        self.fingertip_friction = float(fingertip_friction)
        path = urdf_path(robot)
        self.model = ROBOT_MODELS[robot]
        self.body = pb.loadURDF(
            str(path),
            basePosition=[0.0, 0.0, self.model.base_height],
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_SELF_COLLISION,
            physicsClientId=client,
        )
        link_index = {}
        for j in range(pb.getNumJoints(self.body, physicsClientId=client)):
            info = pb.getJointInfo(self.body, j, physicsClientId=client)
            link_index[info[12].decode()] = j
        names = [
            f"finger_{part}_link_{angle}" for angle in _FINGER_ANGLES for part in ("upper", "middle", "lower")
        ]
        self.joints = [link_index[n] for n in names]
        self.tips = [link_index[f"finger_tip_link_{angle}"] for angle in _FINGER_ANGLES]
        self.joint_lower = np.array(
            [pb.getJointInfo(self.body, j, physicsClientId=client)[8] for j in self.joints]
        )
        self.joint_upper = np.array(
            [pb.getJointInfo(self.body, j, physicsClientId=client)[9] for j in self.joints]
        )
        self.kp = np.tile(self.model.kp, 3)
        self.kd = np.tile(self.model.kd, 3)
        self._kp, self._kd = self.kp.tolist(), self.kd.tolist()
        self.action_low = np.tile(self.model.action_low, 3)
        self.action_high = np.tile(self.model.action_high, 3)
        self.lower_links = [link_index[f"finger_lower_link_{angle}"] for angle in _FINGER_ANGLES]
        self._configure_dynamics()
        self._filter_self_collisions(link_index)

    def _filter_self_collisions(self, link_index: dict[str, int]) -> None:
        """Keep the self-collisions that can happen; drop those that cannot.

        Links within two joints of each other on one finger touch by construction (their meshes
        stay inside the contact margin), and the finger base links are mounted apart on the
        holder. Checking those pairs costs about 10x the rest of the physics step and produces
        no forces, so they are filtered; the fingers still collide with each other (upper,
        middle, lower links and tips) and a folded finger still hits its own base.
        """
        for name_a, name_b in touching_link_pairs():
            link_a, link_b = link_index[name_a], link_index[name_b]
            pb.setCollisionFilterPair(self.body, self.body, link_a, link_b, 0, physicsClientId=self.client)

    def _configure_dynamics(self) -> None:
        c = self.client
        # Torque control needs the default velocity motors switched off.
        pb.setJointMotorControlArray(
            self.body, self.joints, pb.VELOCITY_CONTROL, forces=[0.0] * NUM_JOINTS, physicsClientId=c
        )
        # The holder (base link): CausalWorld's / trifinger_simulation's contact and damping parameters.
        pb.changeDynamics(
            self.body,
            -1,
            maxJointVelocity=1e3,
            restitution=0.8,
            jointDamping=0.0,
            lateralFriction=0.1,
            spinningFriction=0.1,
            rollingFriction=0.1,
            linearDamping=0.5,
            angularDamping=0.5,
            contactStiffness=0.1,
            contactDamping=0.05,
            physicsClientId=c,
        )
        # The finger links: pybullet (3.2.7) applies a changeDynamics call on a link that also passes
        # maxJointVelocity (or linear/angular damping) to the base link instead, so CausalWorld's
        # parameters, once passed that way for every link, never reached the fingers. They keep the
        # URDF's contact model -- lateral friction 0.5, rigid contacts, no link damping -- which every
        # experiment of this suite has run with; the fingertip friction is set in a call of its own,
        # which reaches the lower links.
        for link in self.lower_links:
            pb.changeDynamics(self.body, link, lateralFriction=self.fingertip_friction, physicsClientId=c)

    def reset_joints(self, positions: Sequence[float] | np.ndarray) -> None:
        """Teleport the joints to ``positions`` (9,) rad with zero velocity."""
        for j, q in zip(self.joints, positions):
            pb.resetJointState(self.body, j, float(q), 0.0, physicsClientId=self.client)

    # The control loop below runs once per physics step. It works on Python lists of 9 floats:
    # NumPy calls on 9-element arrays cost more than the arithmetic itself, and pybullet takes and
    # returns sequences anyway.
    def read_joints(self) -> tuple[list[float], list[float]]:
        """Joint positions (9, rad) and velocities (9, rad/s)."""
        states = pb.getJointStates(self.body, self.joints, physicsClientId=self.client)
        return [s[0] for s in states], [s[1] for s in states]

    def pd_torques(self, target: Sequence[float], q: Sequence[float], dq: Sequence[float]) -> list[float]:
        """Safe PD torques (9, N m) towards joint positions ``target`` (CausalWorld's loop).

        ``tau = Kp (target - q) - Kd dq``, then the safety check of :meth:`safe_torques`.
        """
        # Fused with the safety check rather than calling safe_torques: one pass, no temporary list.
        m = MAX_TORQUE
        out = []
        for t, qi, di, kp, kd, sd in zip(target, q, dq, self._kp, self._kd, _SAFETY_KD):
            tau = kp * (t - qi) - kd * di
            tau = (m if tau > m else -m if tau < -m else tau) - sd * di
            out.append(m if tau > m else -m if tau < -m else tau)
        return out

    @staticmethod
    def safe_torques(tau: Sequence[float], dq: Sequence[float]) -> list[float]:
        """CausalWorld's safety check on torques (9, N m): clip, subtract ``SAFETY_KD * dq``, clip."""
        m = MAX_TORQUE
        out = []
        for t, di, sd in zip(tau, dq, _SAFETY_KD):
            t = (m if t > m else -m if t < -m else t) - sd * di
            out.append(m if t > m else -m if t < -m else t)
        return out

    def apply_torques(self, tau: Sequence[float]) -> None:
        """Command joint torques (9, N m) for the next physics step."""
        pb.setJointMotorControlArray(
            self.body, self.joints, pb.TORQUE_CONTROL, forces=tau, physicsClientId=self.client
        )

    def fingertip_positions(self, forward_kinematics: bool = True) -> list[float]:
        """World positions of the three fingertips, flattened (9 = 3 tips x xyz, m).

        ``forward_kinematics=False`` reads the link frames cached by the last ``stepSimulation``
        (identical right after a step, and cheaper); they are stale after a state restore.
        """
        states = pb.getLinkStates(
            self.body, self.tips, computeForwardKinematics=forward_kinematics, physicsClientId=self.client
        )
        return [*states[0][4], *states[1][4], *states[2][4]]

    def gravity_torques(self, q: Sequence[float]) -> np.ndarray:
        """Torques (9,) N m that balance gravity at joint positions ``q`` with zero velocity."""
        zeros = [0.0] * NUM_JOINTS
        q = [float(v) for v in q]
        tau = pb.calculateInverseDynamics(self.body, q, zeros, zeros, physicsClientId=self.client)
        return np.asarray(tau, dtype=float)
