"""A scripted force controller of the TriFinger: grasp and lift a block, or push it along a line.

:class:`Rig` drives one block env (``CausalShapeSizeMass-v0``) in ``joint_torques`` mode at the
physics rate (``frame_skip=1``, 250 Hz). Every physics step each fingertip gets a Cartesian force
``F``, applied as ``tau = g(q) + J^T F`` (``g`` balances the finger's own weight exactly), with the
env's safety damping pre-compensated; the 0.36 N m torque limit stays. Forces are fitted into each
finger's torque box and friction cone by :mod:`cc_agents.controllers.forces`.

- Lifting (:meth:`Rig.lift`), the squeezing fingers share the force that carries the block along
  its reference, track their raised grasp points and squeeze with one common force inside every
  finger's feasible window (friction cone and torque box).
- Pushing (:meth:`Rig.push`), each tip tracks a line and pushes along it with all the torque the
  tracking leaves.

The probes of ``experiments/robot_limits.py`` (``docs/robot_limits.md``) and the stacking
controller (:class:`~cc_agents.controllers.stacking.TowerRig`) are built on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

import cc_envs  # noqa: F401  (registers the env IDs)
from cc_agents.controllers.forces import allocate, fit_torque, largest_share, squeeze_window
from cc_envs.manipulation.block_env import TriFingerBlockEnv
from cc_envs.manipulation.robot import MAX_TORQUE, SAFETY_KD
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR, TriFingerScene

ENV_ID = "CausalShapeSizeMass-v0"
"""The env a :class:`Rig` drives."""
PHYSICS_DT = 0.004
"""Seconds per physics step (the controllers act every step)."""
TIP_RADIUS = 0.0105
"""Radius of the Edu fingertip sphere in m (measured: tip frame to the closest table point)."""
TIP_CLEARANCE = 0.002
"""Lowest tip-centre height above ``TIP_RADIUS``, so that the tips never rub on the table."""
GRIP = {"cube": 0.9, "sphere": 0.6}
"""Where in the feasible squeeze window the grasp squeezes (0: the least squeeze that holds, 1: the
most the torques allow). A face contact takes any squeeze; on a sphere a squeeze near the top of
the window squirts the ball out."""
SPHERE_PUSH_DROP = 0.25
"""How far below a sphere's centre the tips push, as a fraction of the centre-to-tip distance."""
LIFT_HEIGHT = 0.05
"""Height (m) of the block bottom above the table that counts as lifted."""
HOLD_TIME = 1.0
"""Seconds a lifted block is held."""
PUSH_DISTANCE = 0.10
"""Horizontal displacement (m) of the block centre that counts as pushed."""
PUSH_HEADINGS = tuple(np.radians((180.0, 0.0, 90.0, 270.0)))
"""Directions of the push (rad from +x), each along a cube face normal, in the order tried."""

_G = 9.81


def smoothstep(a: float) -> float:
    """The smooth ramp ``3 a^2 - 2 a^3`` of ``a`` clipped to [0, 1]: 0 before, 1 after.

    Parameters
    ----------
    a
        Progress along a motion (any real number).

    Returns
    -------
    float
        In [0, 1], with zero slope at both ends.
    """
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


def trifinger_base(env: gym.Env) -> TriFingerBlockEnv:
    """``env.unwrapped``, checked to be a TriFinger block env (else a ``ValueError``).

    The controllers read its simulator through its scene
    (:class:`~cc_envs.manipulation.scene.TriFingerScene`).
    """
    base = env.unwrapped
    if not isinstance(base, TriFingerBlockEnv):
        raise ValueError(
            "the TriFinger controllers need a TriFinger block env "
            f"(a cc_envs.manipulation.block_env.TriFingerBlockEnv), got {type(base).__name__}"
        )
    return base


def ensure_fingertip_friction(env: gym.Env, fingertip_friction: float) -> bool:
    """Give the lower finger links ``fingertip_friction`` if the simulator lacks it.

    Only ``lateralFriction`` is set (a changeDynamics call with only that keyword reaches a link).
    The other finger links and the contact model are left as the env has them.

    Parameters
    ----------
    env
        A TriFinger block env, after a reset.
    fingertip_friction
        The lateral friction the lower links should have.

    Returns
    -------
    bool
        True if some link had another friction and was set.
    """
    return trifinger_base(env).scene.set_fingertip_friction(fingertip_friction)


class FingerState(NamedTuple):
    """The robot's state as the controllers read it each step (three fingers of three joints)."""

    q: np.ndarray
    """(9,) joint positions (rad)."""
    dq: np.ndarray
    """(9,) joint velocities (rad/s)."""
    tips: np.ndarray
    """(3, 3) fingertip positions, one row per finger (m)."""
    velocities: np.ndarray
    """(3, 3) fingertip velocities (m/s)."""
    jacobians: list[np.ndarray]
    """Per finger, the (3, 3) translational Jacobian of its tip over its own three joints."""
    gravity: np.ndarray
    """(9,) joint torques that balance the robot's weight at ``q`` (N m)."""


_Guarding = tuple[int, np.ndarray]
"""A guarding finger in :meth:`Rig.hold_torques`: its index and its tip force (3,)."""
_Squeezing = tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[float, float]]
"""A squeezing finger in :meth:`Rig.hold_torques`: its index, load (3,), tracking force (3,),
squeeze direction h (3,), contact normal n (3,) and squeeze window (lo, hi)."""


@dataclass
class LiftOutcome:
    """What one lift trial (:meth:`Rig.lift`) did."""

    lifted: bool
    """Block bottom >= :data:`LIFT_HEIGHT` at the start and the end of the hold, squeezing tips on it."""
    highest: float
    """Highest block bottom above the table during the trial (m)."""
    after_hold: float
    """Block bottom after the hold (m)."""


@dataclass
class PushOutcome:
    """What one push trial (:meth:`Rig.push`) did."""

    pushed: bool
    """Block centre moved >= :data:`PUSH_DISTANCE` horizontally."""
    distance: float
    """Largest horizontal displacement of the block centre (m)."""


@dataclass
class Rig:
    """One block env (block shape and size, fingertip friction) and the scripted controllers.

    Parameters
    ----------
    shape
        ``"cube"`` or ``"sphere"``.
    size
        Cube edge or sphere diameter (m).
    friction
        Fingertip friction of the env (and the one its lower finger links are checked for).
    block_friction
        The block's friction (a contact's coefficient is the product of the two bodies').
    simulator
        The env's simulator (``"pybullet"``, ``"mujoco"``).

    Attributes
    ----------
    env
        The env (``joint_torques``, ``frame_skip=1``), made at construction; :meth:`close` it.
    mu
        Finger-block friction the controller plans with: ``0.95 x friction x block_friction``.
    patched
        Whether some reset had to set the fingertip friction itself (see
        :func:`ensure_fingertip_friction`).
    scene, block, tips0, azimuth
        After a reset (:meth:`bind`): the env's scene, the bound block's index, the tips' rest
        positions (3, 3) and their azimuths (3,) (rad from +x).
    """

    shape: str
    size: float
    friction: float
    block_friction: float = 1.0
    simulator: str = DEFAULT_SIMULATOR
    patched: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.env: gym.Env = gym.make(
            ENV_ID,
            factors={"mass": 0.1, "size": self.size, "shape": self.shape},
            fingertip_friction=self.friction,
            frame_skip=1,
            max_episode_steps=10**7,
            action_mode="joint_torques",
            simulator=self.simulator,
        )
        self.mu: float = 0.95 * self.friction * self.block_friction

    def close(self) -> None:
        """Close the env."""
        self.env.close()

    # -- low level ------------------------------------------------------------------------------
    def reset(self, mass: float, patch: bool = True) -> None:
        """Reset the env with a block of ``mass`` (kg) and :meth:`bind` to it.

        With ``patch``, the fingertip friction is checked and set where the simulator lacks it.
        """
        self.env.reset(options={"factors": {"mass": float(mass)}})
        self.bind(block=0)
        if patch:
            self.patched |= ensure_fingertip_friction(self.env, self.friction)

    def bind(self, block: int) -> None:
        """After a reset: the simulator's scene and block ``block``, the tips at rest."""
        self.scene: TriFingerScene = trifinger_base(self.env).scene
        self.block: int = block
        self.tips0: np.ndarray = self.state().tips
        self.azimuth: np.ndarray = np.arctan2(self.tips0[:, 1], self.tips0[:, 0])

    def state(self) -> FingerState:
        """The robot's joints, tips, tip Jacobians and gravity torques now."""
        scene = self.scene
        q, joint_velocities = scene.read_joints()
        tips = np.array(scene.fingertip_positions(fresh=True)).reshape(3, 3)
        jacs = scene.fingertip_jacobians(q)
        dq = np.array(joint_velocities)
        vel = np.array([jacs[i] @ dq[3 * i : 3 * i + 3] for i in range(3)])
        return FingerState(np.array(q), dq, tips, vel, jacs, scene.gravity_torques(q))

    def block_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The bound block's position (3,) and rotation matrix (3, 3) in the world frame."""
        return self.scene.block_pose(self.block)

    def block_velocity(self) -> np.ndarray:
        """The bound block's linear velocity (3,) in m/s."""
        return np.array(self.scene.block_state(self.block)[2])

    def bottom(self, position: np.ndarray, rotation: np.ndarray) -> float:
        """Height (m) of the block's lowest point above the table at pose ``position``, ``rotation``."""
        if self.shape == "sphere":
            return float(position[2] - 0.5 * self.size)
        return float(position[2] - 0.5 * self.size * np.abs(rotation[2]).sum())

    def closest_point(self, tip: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Point (3,) of the block surface (or inside it) closest to ``tip`` (3,)."""
        h = 0.5 * self.size
        if self.shape == "sphere":
            d = tip - position
            return position + d * (h / max(float(np.linalg.norm(d)), 1e-9))
        local = rotation.T @ (tip - position)
        return position + rotation @ np.clip(local, -h, h)

    def apply(self, tau: np.ndarray) -> dict[str, Any]:
        """Step with joint torques ``tau`` (9,) N m, pre-compensating the env's safety damping.

        The env applies ``clip(clip(a) - SAFETY_KD dq)``; adding ``SAFETY_KD dq`` first gives back
        ``tau`` wherever the torque limit is not reached (the limit itself stays). Returns the
        step's ``info``.
        """
        dq = np.asarray(self.scene.read_joints()[1])
        return self.env.step(np.clip((np.asarray(tau) + SAFETY_KD * dq) / MAX_TORQUE, -1.0, 1.0))[4]

    def move(
        self, targets: np.ndarray, steps: int, fmax: float = 3.0, kp: float = 150.0, kd: float = 4.0
    ) -> None:
        """Move the tips along straight lines to ``targets`` (3, 3) with a force-limited impedance.

        The goal moves along a :func:`smoothstep` profile over 70 % of ``steps`` physics steps; each
        tip's force ``kp (goal - tip) - kd velocity`` is capped at ``fmax`` (N).
        """
        start = self.state().tips
        for k in range(steps):
            goal = start + (targets - start) * smoothstep((k + 1) / (0.7 * steps))
            _, _, tips, vel, jacs, g = self.state()
            tau = np.empty(9)
            for i in range(3):
                f = kp * (goal[i] - tips[i]) - kd * vel[i]
                norm = np.linalg.norm(f)
                if norm > fmax:
                    f *= fmax / norm
                tau[3 * i : 3 * i + 3] = fit_torque(g[3 * i : 3 * i + 3], jacs[i], f)
            self.apply(tau)

    def close_on(self, contact: np.ndarray, outward: np.ndarray, squeeze: list[bool]) -> np.ndarray:
        """Bring the tips down beside their contact points and close on the block.

        Parameters
        ----------
        contact
            (3, 3) tip-centre contact positions (world frame).
        outward
            (3, 3) the world directions away from the block at each contact.
        squeeze
            Per finger, whether it squeezes (it presses in gently) or guards (it stops just short
            of its face).

        Returns
        -------
        np.ndarray
            (3, 3) the tips' positions in the grasp.
        """
        above = contact + 0.025 * outward
        above[:, 2] = self.size + 0.03
        self.move(above, 100)
        self.move(contact + 0.02 * outward, 80)
        # Close: the squeezing tips press in gently, a guard stops just short of its face.
        inside = np.array([-0.01 if sq else 0.003 for sq in squeeze])[:, None]
        self.move(contact + inside * outward, 60, fmax=0.6)
        return self.state().tips

    # -- lift -----------------------------------------------------------------------------------
    def grasp_points(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[bool]]:
        """Tip-centre contact positions, outward directions and which fingers squeeze.

        Sphere: the three fingers on their own sides, as low as the tips go (below the equator of a
        sphere larger than the tip: the contact normal then carries part of the weight). Cube: a
        pinch of the two opposite x faces at mid-height (fingers 0 and 120) with the third finger
        resting against the -y face as a guard; on a cube too low for the tip the contacts are its
        top edges.

        Parameters
        ----------
        position
            (3,) the block centre.

        Returns
        -------
        tuple
            ``(contact (3, 3), outward (3, 3), squeeze)``, as :meth:`close_on` takes them.
        """
        s, r = self.size, TIP_RADIUS
        z = max(TIP_RADIUS + TIP_CLEARANCE, 0.5 * s)
        if self.shape == "sphere":
            # As low as the tips go, but no lower than where the cone of friction still holds the
            # horizontal squeeze with a margin (tan(elevation) <= mu / 2): lower, the squeeze
            # squirts the ball up.
            elevation = np.arctan(0.5 * self.mu)
            z = max(TIP_RADIUS + TIP_CLEARANCE, position[2] - (0.5 * s + r) * np.sin(elevation))
            outward = np.stack([np.cos(self.azimuth), np.sin(self.azimuth), np.zeros(3)], axis=1)
            dz = z - position[2]
            reach = np.sqrt(max((0.5 * s + r) ** 2 - dz**2, 1e-12))
            squeeze = [True, True, True]
        else:
            outward = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
            over = max(z - s, 0.0)
            reach = 0.5 * s + np.sqrt(max(r**2 - over**2, 1e-12))
            squeeze = [True, True, False]
        contact = position + outward * reach
        contact[:, 2] = z
        return contact, outward, squeeze

    def lift(self, mass: float, patch: bool = True) -> LiftOutcome:
        """Reset with a block of ``mass`` (kg), grasp it, lift it ``LIFT_HEIGHT`` plus a margin,
        hold it ``HOLD_TIME``.

        The tips track their grasp positions raised along the lift (an impedance), the squeezing
        fingers share the force that moves the block along its own reference (its weight plus a
        critically damped 15 rad/s tracking, times the mass), and squeeze as hard as their torque
        boxes and friction cones allow (``GRIP`` of the way into the common window). The trial
        stops early when the block stays on the table.
        """
        self.reset(mass, patch)
        p0, rot0 = self.block_pose()
        contact, outward, squeeze = self.grasp_points(p0)
        grasp = self.close_on(contact, outward, squeeze)
        p_grasp, _ = self.block_pose()
        settle, rise, rest = 50, 250, 60
        hold = int(round(HOLD_TIME / PHYSICS_DT))
        climb = LIFT_HEIGHT + 0.015
        common = 0.0
        highest, bottom_at_hold, in_hand = -1.0, -1.0, False
        bottom = self.bottom(p0, rot0)
        for k in range(settle + rise + rest + hold):
            position, rotation = self.block_pose()
            velocity = self.block_velocity()
            bottom = self.bottom(position, rotation)
            highest = max(highest, bottom)
            if k == settle + rise + rest:
                bottom_at_hold = bottom
                if bottom < LIFT_HEIGHT:
                    break
            up = climb * smoothstep((k - settle) / rise)
            if k > settle + rise // 2 and bottom < 0.1 * up:
                break  # the block stays on the table
            ramp = min(1.0, k / settle)
            reference = p_grasp + np.array([0.0, 0.0, up])
            targets = grasp + np.array([0.0, 0.0, up])
            tau, common = self.hold_torques(
                mass, ramp, reference, position, rotation, velocity, targets, outward, squeeze, common
            )
            if k == settle + rise + rest + hold - 1:
                tips = self.state().tips
                in_hand = all(
                    np.linalg.norm(self.closest_point(tips[i], position, rotation) - tips[i])
                    < TIP_RADIUS + 0.005
                    for i in range(3)
                    if squeeze[i]
                )
            self.apply(tau)
        lifted = bottom_at_hold >= LIFT_HEIGHT and bottom >= LIFT_HEIGHT and in_hand
        return LiftOutcome(lifted, max(highest, 0.0), max(bottom, 0.0))

    def hold_torques(
        self,
        mass: float,
        ramp: float,
        reference: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        velocity: np.ndarray,
        targets: np.ndarray,
        outward: np.ndarray,
        squeeze: list[bool],
        common: float,
        grip: float | None = None,
        along_squeeze: bool = False,
    ) -> tuple[np.ndarray, float]:
        """Joint torques of one physics step that hold the grasped block on its ``reference``.

        The tips track ``targets`` (an impedance), the squeezing fingers share the force that moves
        the block along its reference (``ramp`` x its weight plus a critically damped 15 rad/s
        tracking, times the mass), and squeeze along ``h`` (inwards, ``outward`` in the block's
        frame for a cube) with one common force, ``grip`` of the way into the window that every
        finger's torque box and friction cone allow (tracking is cut back before the squeeze is).
        The guard (the finger that does not squeeze) pushes against its face with half the
        squeeze's friction.

        Parameters
        ----------
        mass
            The block's mass (kg).
        ramp
            Share in [0, 1] of the block's load the fingers take (ramped up after the grasp).
        reference
            (3,) where the block centre should be.
        position, rotation, velocity
            The block's pose (3,), (3, 3) and linear velocity (3,) now.
        targets
            (3, 3) where the tips should be.
        outward
            (3, 3) outward face directions: in the block's frame for a cube, the world's for a sphere.
        squeeze
            Per finger, whether it squeezes or guards.
        common
            The previous step's common squeeze (N; the guard's force follows it).
        grip
            Where in the common window to squeeze; default :data:`GRIP` of the block's shape.
        along_squeeze
            Keep the part of the load along ``h`` (the squeeze fingers then push the block
            sideways too); without it the squeeze alone decides along ``h``.

        Returns
        -------
        tuple
            The torques (9,) and the common squeeze (the next step's ``common``).
        """
        accel = 15.0**2 * (reference - position) - 2.0 * 15.0 * velocity  # critically damped, 15 rad/s
        carry = ramp * mass * (np.array([0.0, 0.0, _G]) + accel) / sum(squeeze)
        _, _, tips, vel, jacs, g = self.state()
        guard, guard_dir = self._guard_push(rotation, outward, squeeze, common)
        # The guard pushes along its face; each squeezing finger carries a share of the load.
        fingers: list[_Guarding | _Squeezing] = []
        for i in range(3):
            track = 300.0 * (targets[i] - tips[i]) - 6.0 * vel[i]
            if not squeeze[i]:
                track -= (track @ guard_dir) * guard_dir  # along its face only the guard's push
                fingers.append((i, np.clip(track, -1.0, 1.0) + guard * guard_dir))
                continue
            load = carry - 0.5 * guard * guard_dir  # and hold the block against the guard's push
            fingers.append(
                self._squeezing(
                    i, load, track, tips[i], position, rotation, outward[i], jacs[i], g, along_squeeze
                )
            )
        # One squeeze S for all squeezing fingers (the squeeze forces cancel): inside every
        # finger's window for its load if these overlap, else as close as each allows. Then each
        # finger adds as much of its own tracking as keeps S feasible.
        windows = [f[5] for f in fingers if len(f) > 2]
        lo, hi = max(w[0] for w in windows), min(w[1] for w in windows)
        grip = GRIP[self.shape] if grip is None else grip
        common = lo + grip * (hi - lo) if lo <= hi else 0.5 * (lo + hi)
        return self._grasp_torques(fingers, common, jacs, g), common

    def _guard_push(
        self, rotation: np.ndarray, outward: np.ndarray, squeeze: list[bool], common: float
    ) -> tuple[float, np.ndarray]:
        """The guard's push (N; half the squeeze's friction, on a cube) and its horizontal direction
        into its face (zero where every finger squeezes)."""
        guard_finger = squeeze.index(False) if False in squeeze else None
        guard_dir = np.zeros(3)
        if guard_finger is not None:
            guard_dir = np.array([*(rotation @ -outward[guard_finger])[:2], 0.0])
            guard_dir /= max(float(np.linalg.norm(guard_dir)), 1e-9)
        return (0.5 * min(self.mu, 1.0) * common if self.shape == "cube" else 0.0), guard_dir

    def _squeezing(
        self,
        i: int,
        load: np.ndarray,
        track: np.ndarray,
        tip: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        outward: np.ndarray,
        jac: np.ndarray,
        g: np.ndarray,
        along_squeeze: bool,
    ) -> _Squeezing:
        """A squeezing finger's part of a grasp step (:meth:`hold_torques`): its contact normal n,
        squeeze direction h, the largest share of ``load`` it can carry, its tracking (both
        orthogonal to h unless ``along_squeeze``: along h the squeeze decides) and its squeeze window."""
        n = self.closest_point(tip, position, rotation) - tip
        n /= max(float(np.linalg.norm(n)), 1e-9)
        h = rotation @ -outward if self.shape == "cube" else position - tip
        h = np.array([h[0], h[1], 0.0])
        h /= max(float(np.linalg.norm(h)), 1e-9)
        if not along_squeeze:
            load = load - (load @ h) * h
        track = track - (track @ h) * h
        gi = g[3 * i : 3 * i + 3]

        def carries(a: float) -> bool:
            return bool(np.subtract(*squeeze_window(gi, jac, a * load, h, n, self.mu)) <= 0.0)

        load = largest_share(carries) * load
        return (i, load, track, h, n, squeeze_window(gi, jac, load, h, n, self.mu))

    def _grasp_torques(
        self, fingers: list[_Guarding | _Squeezing], common: float, jacs: list[np.ndarray], g: np.ndarray
    ) -> np.ndarray:
        """The joint torques (9,) of a grasp step: each guard's force as it is; each squeezing
        finger's load, the common squeeze (clipped into its window) and as much of its own
        tracking as keeps that squeeze feasible."""
        tau = np.empty(9)
        for f in fingers:
            i = f[0]
            gi = g[3 * i : 3 * i + 3]
            if len(f) == 2:
                tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], f[1])
                continue
            _, load, track, h, n, (lo_i, hi_i) = f
            s = min(max(common, lo_i), hi_i)

            def fits(
                a: float,
                gi: np.ndarray = gi,
                jac: np.ndarray = jacs[i],
                load: np.ndarray = load,
                track: np.ndarray = track,
                h: np.ndarray = h,
                n: np.ndarray = n,
                s: float = s,
            ) -> bool:
                lo_a, hi_a = squeeze_window(gi, jac, load + a * track, h, n, self.mu)
                return lo_a - 1e-9 <= s <= hi_a + 1e-9

            force = load + largest_share(fits) * track + s * h
            tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], force)
        return tau

    # -- push -----------------------------------------------------------------------------------
    def push_points(self, position: np.ndarray, heading: float) -> tuple[list[int], np.ndarray]:
        """Pushing fingers and their tip-centre contact positions for a push towards ``heading``.

        Two fingers side by side behind the block (the two whose bases are nearest the rear), at
        mid-height of a cube (where a finger gives more horizontal force than near the table, and
        a push below the top cannot tip a cube over); on a cube of 4 cm or more the third finger
        pushes too, stacked above the middle of the two. Spheres are pushed below their centre by
        two fingers. Blocks narrower than two tips get one finger.

        Parameters
        ----------
        position
            (3,) the block centre.
        heading
            Direction of the push (rad from +x).

        Returns
        -------
        tuple
            The pushing fingers' indices and their contact points (len(fingers), 3).
        """
        s, r = self.size, TIP_RADIUS
        low = TIP_RADIUS + TIP_CLEARANCE
        half_gap = r + 0.001
        rear = heading + np.pi
        gap = np.abs(np.angle(np.exp(1j * (self.azimuth - rear))))
        order = [int(i) for i in np.argsort(gap)]  # nearest the rear first
        pair = sorted(order[:2], key=lambda i: np.sin(self.azimuth[i] - rear))  # left, then right
        if self.shape == "sphere":
            # Below the centre: the push then lifts a little instead of pressing the sphere down.
            z = max(0.5 * s - SPHERE_PUSH_DROP * (0.5 * s + r), low)
            reach = np.sqrt((0.5 * s + r) ** 2 - (0.5 * s - z) ** 2)
            if reach > half_gap / np.sin(np.radians(60.0)):
                phi = np.arcsin(min(half_gap / reach, 1.0))
                ys = [reach * np.sin(phi), -reach * np.sin(phi)]
                xs = [-reach * np.cos(phi)] * 2
                fingers = pair
            else:
                xs, ys, fingers = [-reach], [0.0], order[:1]
            zs = [z] * len(fingers)
        else:
            over = max(low - s, 0.0)
            back = 0.5 * s + np.sqrt(max(r**2 - over**2, 1e-12))
            if 0.5 * s >= half_gap + 0.002:
                # The stack centred on mid-height, as high as fits (a finger pushes harder higher up).
                bottom = max(low, 0.5 * s - half_gap)
                stacked = bottom + 2 * half_gap
                if stacked <= s - 0.004:
                    fingers, ys, zs = pair + order[2:], [half_gap, -half_gap, 0.0], [bottom, bottom, stacked]
                else:
                    z = max(0.5 * s, low)
                    fingers, ys, zs = pair, [half_gap, -half_gap], [z, z]
            else:
                fingers, ys, zs = order[:1], [0.0], [low]
            xs = [-back] * len(fingers)
        c, sn = np.cos(heading), np.sin(heading)
        points = np.array(
            [[position[0] + c * x - sn * y, position[1] + sn * x + c * y, z] for x, y, z in zip(xs, ys, zs)]
        )
        return fingers, points

    def push(self, mass: float, patch: bool = True) -> PushOutcome:
        """Push a block of ``mass`` (kg) along each of ``PUSH_HEADINGS`` in turn until one succeeds.

        The fingers' force depends on the direction (each finger pushes hardest in its own
        directions), so a push that fails one way is tried the other ways; the outcome is the best.
        """
        best = PushOutcome(False, 0.0)
        for heading in PUSH_HEADINGS:
            outcome = self.push_towards(mass, heading, patch)
            if outcome.distance > best.distance:
                best = outcome
            if best.pushed:
                break
        return best

    def push_towards(self, mass: float, heading: float, patch: bool = True) -> PushOutcome:
        """Reset with a block of ``mass`` (kg) and push it once straight towards ``heading`` (rad
        from +x): the tips follow a line at 8 cm/s; a try stops once the block has moved
        ``PUSH_DISTANCE`` plus 5 mm, or when the tips have stalled 0.3 s, 3 cm behind their target."""
        self.reset(mass, patch)
        p0, _ = self.block_pose()
        fingers, points = self.push_points(p0, heading)
        d = np.array([np.cos(heading), np.sin(heading), 0.0])
        rest = self.tips0.copy()
        above = rest.copy()
        pre = rest.copy()
        for k, i in enumerate(fingers):
            above[i] = points[k] - 0.02 * d
            above[i, 2] = self.size + 0.03
            pre[i] = points[k] - 0.02 * d
        self.move(above, 110)
        self.move(pre, 90)
        start = self.state().tips
        travel = PUSH_DISTANCE + 0.045
        steps = int(round(travel / 0.08 / PHYSICS_DT))  # 8 cm/s
        farthest, still = 0.0, 0
        for k in range(steps + 100):
            position, _ = self.block_pose()
            moved = float(np.hypot(position[0] - p0[0], position[1] - p0[1]))
            farthest = max(farthest, moved)
            if moved >= PUSH_DISTANCE + 0.005:
                break
            _, _, tips, vel, jacs, g = self.state()
            advance = travel * smoothstep(k / steps)
            lead = 0.0
            tau = np.empty(9)
            for i in range(3):
                gi = g[3 * i : 3 * i + 3]
                if i not in fingers:
                    f = 150.0 * (rest[i] - tips[i]) - 4.0 * vel[i]
                    tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], np.clip(f, -2.0, 2.0))
                    continue
                target = start[i] + advance * d
                err = target - tips[i]
                lead = max(lead, float(err @ d))
                f = 300.0 * err - 6.0 * vel[i]
                along = float(f @ d)
                track = f - along * d
                alpha, lo, hi = allocate(gi, jacs[i], track, d, np.inf)
                s = min(hi, max(along, lo, 0.0))
                tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], alpha * track + s * d)
            self.apply(tau)
            speed = np.linalg.norm(self.block_velocity()[:2])
            still = still + 1 if (lead > 0.03 and speed < 0.005) else 0
            if still > 75:
                break  # stalled: the tips push with all they have and the block does not move
        return PushOutcome(farthest >= PUSH_DISTANCE, farthest)
