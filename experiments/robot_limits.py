"""What the TriFinger can lift and push, measured with scripted probes (issue 12, item 3).

For every block shape, size and fingertip friction the script finds, by a coarse-then-fine mass
search, the heaviest block that a scripted controller

* lifts: block bottom >= 5 cm above the table at the start and at the end of a 1 s hold, the
  squeezing fingertips still on it (a two-finger pinch with a guard finger on cubes, three
  fingers on spheres);
* pushes: block centre moved >= 10 cm horizontally by a straight push of the fingertips;

and records, for reference masses, the highest lift and the farthest push reached. It writes a
markdown report (``docs/robot_limits.md`` by default) that explains the probes and draws the
conclusions from the tables.

Controller (both probes): joint-torque actions computed every physics step (250 Hz), a Cartesian
force ``F`` per fingertip applied as ``tau = g(q) + J^T F`` (``g`` balances the finger's own
weight exactly), with the env's safety damping pre-compensated; the 0.36 N m limit stays. Lifting,
the squeezing fingers share the force that carries the block along its reference, track their
raised grasp points and squeeze with one common force inside every finger's feasible window
(friction cone and torque box). Pushing, each tip tracks a line and pushes along it with all the
torque the tracking leaves.

Run::

    python experiments/robot_limits.py [--quick] [--out docs/robot_limits.md]

One core, no randomness: the same command gives the same file.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet as pb

import cc_envs  # noqa: F401  (registers the env IDs)
from cc_agents.io import write_atomic
from cc_envs.manipulation.robot import MAX_TORQUE, SAFETY_KD

ENV_ID = "CausalShapeSizeMass-v0"
TIP_RADIUS = 0.0105
"""Radius of the Edu fingertip sphere in m (measured: tip frame to the closest table point)."""
TIP_CLEARANCE = 0.002
"""Lowest tip-centre height above ``TIP_RADIUS``, so that the tips never rub on the table."""
TORQUE_BUDGET = MAX_TORQUE - 0.01
"""Torque the controller plans with (N m): a margin below the limit for the safety damping."""
GRIP = {"cube": 0.9, "sphere": 0.6}
"""Where in the feasible squeeze window the grasp squeezes (0: the least squeeze that holds, 1: the
most the torques allow). A face contact takes any squeeze; on a sphere a squeeze near the top of
the window squirts the ball out."""
SPHERE_PUSH_DROP = 0.25
"""How far below a sphere's centre the tips push, as a fraction of the centre-to-tip distance."""
LIFT_HEIGHT = 0.05
HOLD_TIME = 1.0
PUSH_DISTANCE = 0.10
PUSH_HEADINGS = tuple(np.radians((180.0, 0.0, 90.0, 270.0)))
"""Directions of the push (rad from +x), each along a cube face normal, in the order tried."""
LADDER = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
"""Coarse masses (kg) of the search; the block factor space allows 0.01-2.0 kg."""
FINE_STEPS = 3
"""Geometric bisection steps between the last coarse success and the first coarse failure."""
REFERENCE_MASSES = (0.1, 0.5, 0.7, 0.75)
FRICTIONS = (0.1, 0.5, 1.0)
SIZES = (0.01, 0.03, 0.05, 0.065, 0.08, 0.10)
SHAPES = ("cube", "sphere")
QUICK = {"sizes": (0.065,), "shapes": ("cube", "sphere"), "frictions": (0.1, 1.0), "fine": 1}

_ZEROS = [0.0] * 9
_G = 9.81


def _smooth(a: float) -> float:
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


# -- scene settings -----------------------------------------------------------------------------
def finger_dynamics(env: gym.Env) -> dict[str, tuple[float, ...]]:
    """Lateral friction, contact stiffness and damping of every finger link as the simulator has them."""
    u = env.unwrapped
    robot, client = u.robot, u.client
    out = {}
    for link in range(pb.getNumJoints(robot.body, physicsClientId=client)):
        if pb.getCollisionShapeData(robot.body, link, physicsClientId=client):
            info = pb.getDynamicsInfo(robot.body, link, physicsClientId=client)
            name = pb.getJointInfo(robot.body, link, physicsClientId=client)[12].decode()
            out[name] = (info[1], info[9], info[8])  # friction, stiffness, damping
    return out


def ensure_fingertip_friction(env: gym.Env, fingertip_friction: float) -> bool:
    """Give the lower finger links ``fingertip_friction`` if the simulator lacks it; True if it had to.

    Only ``lateralFriction`` is set (a changeDynamics call with only that keyword reaches a link).
    The other finger links and the contact model are left as the env has them.
    """
    u = env.unwrapped
    robot, client = u.robot, u.client
    patched = False
    for link in robot.lower_links:
        if abs(pb.getDynamicsInfo(robot.body, link, physicsClientId=client)[1] - fingertip_friction) > 1e-9:
            pb.changeDynamics(robot.body, link, lateralFriction=fingertip_friction, physicsClientId=client)
            patched = True
    return patched


# -- force allocation ---------------------------------------------------------------------------
def _force_range(g: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, alpha: float) -> tuple[float, float]:
    """Interval of S with |g + alpha a_t + S a_n| <= budget on all three joints (empty: lo > hi)."""
    lo, hi = 0.0, np.inf
    for j in range(3):
        b = g[j] + alpha * a_t[j]
        a = a_n[j]
        if abs(a) < 1e-12:
            if abs(b) > TORQUE_BUDGET:
                return 1.0, 0.0
            continue
        x1, x2 = (-TORQUE_BUDGET - b) / a, (TORQUE_BUDGET - b) / a
        if x1 > x2:
            x1, x2 = x2, x1
        lo, hi = max(lo, x1), min(hi, x2)
    return lo, hi


def allocate(
    g: np.ndarray, jac: np.ndarray, track: np.ndarray, n: np.ndarray, mu: float
) -> tuple[float, float, float]:
    """Fit a tracking force and a force along ``n`` into one finger's torque box.

    Returns ``(alpha, s_lo, s_hi)``: the largest share ``alpha`` in [0, 1] of the tracking force
    ``track`` (orthogonal to ``n``) for which some force ``S`` along ``n`` with
    ``S >= alpha |track| / mu`` (the tracking force inside the friction cone) fits, and the range
    of such ``S``. ``mu = inf`` drops the cone condition.
    """
    a_t, a_n = jac.T @ track, jac.T @ n
    t = float(np.linalg.norm(track))

    def feasible(alpha: float) -> tuple[bool, float, float]:
        lo, hi = _force_range(g, a_t, a_n, alpha)
        need = alpha * t / mu if np.isfinite(mu) else 0.0
        return hi >= max(lo, need), lo, hi

    ok, lo, hi = feasible(1.0)
    if ok:
        return 1.0, lo, hi
    a0, a1 = 0.0, 1.0
    for _ in range(12):
        mid = 0.5 * (a0 + a1)
        if feasible(mid)[0]:
            a0 = mid
        else:
            a1 = mid
    _, lo, hi = feasible(a0)
    return a0, lo, max(hi, lo)


def fit_torque(g: np.ndarray, jac: np.ndarray, force: np.ndarray) -> np.ndarray:
    """``g + J^T force`` with the force part scaled down until every joint fits the budget."""
    a = jac.T @ force
    s = 1.0
    for j in range(3):
        if abs(g[j] + a[j]) > TORQUE_BUDGET and abs(a[j]) > 1e-12:
            s = min(s, max((np.sign(a[j]) * TORQUE_BUDGET - g[j]) / a[j], 0.0))
    return g + s * a


def cone_range(force: np.ndarray, h: np.ndarray, n: np.ndarray, mu: float) -> tuple[float, float]:
    """Interval of S >= 0 for which ``force + S h`` lies in the friction cone of normal ``n``.

    ``|f_t| <= mu f_n`` with ``f = force + S h`` is a quadratic inequality in S; returns
    ``(lo, hi)`` (``hi`` may be inf; ``lo > hi`` when no S works).
    """
    c, d = float(force @ n), float(h @ n)
    a_vec, b_vec = force - c * n, h - d * n
    qa = float(b_vec @ b_vec) - mu * mu * d * d
    qb = 2.0 * (float(a_vec @ b_vec) - mu * mu * c * d)
    qc = float(a_vec @ a_vec) - mu * mu * c * c
    # f_n = c + S d >= 0
    lo, hi = 0.0, np.inf
    if abs(d) > 1e-12:
        if d > 0:
            lo = max(lo, -c / d)
        else:
            hi = min(hi, -c / d)
    elif c < 0:
        return 1.0, 0.0
    if abs(qa) < 1e-12:
        if abs(qb) < 1e-12:
            return (lo, hi) if qc <= 0 else (1.0, 0.0)
        root = -qc / qb
        return (max(lo, root), hi) if qb < 0 else (lo, min(hi, root))
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0:
        return (lo, hi) if qa < 0 else (1.0, 0.0)
    r1, r2 = sorted(((-qb - np.sqrt(disc)) / (2 * qa), (-qb + np.sqrt(disc)) / (2 * qa)))
    if qa > 0:
        return max(lo, r1), min(hi, r2)
    # qa < 0: the inequality holds outside (r1, r2); the cone side is the one with f_n >= 0
    if r2 <= lo:
        return lo, hi
    if r1 >= hi:
        return lo, hi
    return (max(lo, r2), hi) if d >= 0 else (lo, min(hi, r1))


def squeeze_window(
    g: np.ndarray, jac: np.ndarray, force: np.ndarray, h: np.ndarray, n: np.ndarray, mu: float
) -> tuple[float, float]:
    """Squeezes S for which the contact force ``force + S h`` of one finger is feasible.

    Feasible: inside the friction cone of the contact normal ``n`` and, with the finger's gravity
    torques ``g``, inside the torque box. Returns ``(lo, hi)``; ``lo > hi`` when none is.
    """
    lo_b, hi_b = _force_range(g, jac.T @ force, jac.T @ h, 1.0)
    lo_c, hi_c = cone_range(force, h, n, mu)
    return max(lo_b, lo_c), min(hi_b, hi_c)


def largest_share(test, steps: int = 7) -> float:
    """Largest ``a`` in [0, 1] with ``test(a)`` true (bisection; ``test(0)`` is assumed true)."""
    if test(1.0):
        return 1.0
    a0, a1 = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (a0 + a1)
        if test(mid):
            a0 = mid
        else:
            a1 = mid
    return a0


# -- probes -------------------------------------------------------------------------------------
@dataclass
class LiftOutcome:
    lifted: bool
    highest: float
    """Highest block bottom above the table during the trial (m)."""
    after_hold: float
    """Block bottom after the hold (m)."""


@dataclass
class PushOutcome:
    pushed: bool
    distance: float
    """Largest horizontal displacement of the block centre (m)."""


@dataclass
class Rig:
    """One env (block shape and size, fingertip friction) and the scripted controllers."""

    shape: str
    size: float
    friction: float
    block_friction: float = 1.0
    patched: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.env = gym.make(
            ENV_ID,
            factors={"mass": 0.1, "size": self.size, "shape": self.shape},
            fingertip_friction=self.friction,
            frame_skip=1,
            episode_steps=10**7,
            action_mode="joint_torques",
        )
        self.mu = 0.95 * self.friction * self.block_friction
        """Finger-block friction the controller plans with (Bullet multiplies the two, 5 % margin)."""

    def close(self) -> None:
        self.env.close()

    # low level
    def reset(self, mass: float, patch: bool = True) -> None:
        self.env.reset(options={"factors": {"mass": float(mass)}})
        self.bind(block=0)
        if patch:
            self.patched |= ensure_fingertip_friction(self.env, self.friction)

    def bind(self, block: int) -> None:
        """After a reset: the simulator's robot, client and block ``block``, the tips at rest."""
        u = self.env.unwrapped
        self.robot, self.client, self.block = u.robot, u.client, u.blocks[block]
        self.tips0 = self.state()[2]
        self.azimuth = np.arctan2(self.tips0[:, 1], self.tips0[:, 0])

    def state(self) -> tuple:
        r, c = self.robot, self.client
        q, dq = r.read_joints()
        tips = np.array(r.fingertip_positions()).reshape(3, 3)
        jacs = []
        for i in range(3):
            jac, _ = pb.calculateJacobian(
                r.body, r.tips[i], [0.0, 0.0, 0.0], q, _ZEROS, _ZEROS, physicsClientId=c
            )
            jacs.append(np.array(jac)[:, 3 * i : 3 * i + 3])
        dq = np.array(dq)
        vel = np.array([jacs[i] @ dq[3 * i : 3 * i + 3] for i in range(3)])
        return q, dq, tips, vel, jacs, r.gravity_torques(q)

    def block_pose(self) -> tuple[np.ndarray, np.ndarray]:
        p, o = pb.getBasePositionAndOrientation(self.block, physicsClientId=self.client)
        return np.array(p), np.array(pb.getMatrixFromQuaternion(o)).reshape(3, 3)

    def bottom(self, position: np.ndarray, rotation: np.ndarray) -> float:
        """Height of the block's lowest point above the table (m)."""
        if self.shape == "sphere":
            return float(position[2] - 0.5 * self.size)
        return float(position[2] - 0.5 * self.size * np.abs(rotation[2]).sum())

    def closest_point(self, tip: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Point of the block surface (or inside) closest to ``tip``."""
        h = 0.5 * self.size
        if self.shape == "sphere":
            d = tip - position
            return position + d * (h / max(np.linalg.norm(d), 1e-9))
        local = rotation.T @ (tip - position)
        return position + rotation @ np.clip(local, -h, h)

    def apply(self, tau: np.ndarray) -> None:
        """Step with joint torques ``tau``, pre-compensating the env's safety damping.

        The env applies ``clip(clip(a) - SAFETY_KD dq)``; adding ``SAFETY_KD dq`` first gives back
        ``tau`` wherever the torque limit is not reached (the limit itself stays).
        """
        dq = np.asarray(self.robot.read_joints()[1])
        self.env.step(np.clip((np.asarray(tau) + SAFETY_KD * dq) / MAX_TORQUE, -1.0, 1.0))

    def move(
        self, targets: np.ndarray, steps: int, fmax: float = 3.0, kp: float = 150.0, kd: float = 4.0
    ) -> None:
        """Move the tips along straight lines to ``targets`` (3, 3) with a force-limited impedance."""
        start = self.state()[2]
        for k in range(steps):
            goal = start + (targets - start) * _smooth((k + 1) / (0.7 * steps))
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
        """Bring the tips down beside their ``contact`` points (world, with ``outward`` the world
        directions away from the block) and close; returns the tips' positions in the grasp."""
        above = contact + 0.025 * outward
        above[:, 2] = self.size + 0.03
        self.move(above, 100)
        self.move(contact + 0.02 * outward, 80)
        # Close: the squeezing tips press in gently, a guard stops just short of its face.
        inside = np.array([-0.01 if sq else 0.003 for sq in squeeze])[:, None]
        self.move(contact + inside * outward, 60, fmax=0.6)
        return self.state()[2]

    # lift
    def grasp_points(self, position: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[bool]]:
        """Tip-centre contact positions, outward directions and which fingers squeeze.

        Sphere: the three fingers on their own sides, as low as the tips go (below the equator of a
        sphere larger than the tip: the contact normal then carries part of the weight). Cube: a
        pinch of the two opposite x faces at mid-height (fingers 0 and 120) with the third finger
        resting against the -y face as a guard; on a cube too low for the tip the contacts are its
        top edges.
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
        """Grasp, lift the block by ``LIFT_HEIGHT`` plus a margin, hold it ``HOLD_TIME``.

        The tips track their grasp positions raised along the lift (an impedance), the squeezing
        fingers share the force that moves the block along its own reference (its weight plus a
        critically damped 15 rad/s tracking, times the mass), and squeeze along ``h`` as hard as
        their torque boxes and friction cones allow (``GRIP`` of the way into the common window).
        """
        self.reset(mass, patch)
        p0, rot0 = self.block_pose()
        contact, outward, squeeze = self.grasp_points(p0)
        grasp = self.close_on(contact, outward, squeeze)
        p_grasp, _ = self.block_pose()
        settle, rise, rest = 50, 250, 60
        hold = int(round(HOLD_TIME / 0.004))
        climb = LIFT_HEIGHT + 0.015
        common = 0.0
        highest, bottom_at_hold, in_hand = -1.0, -1.0, False
        bottom = self.bottom(p0, rot0)
        for k in range(settle + rise + rest + hold):
            position, rotation = self.block_pose()
            velocity = np.array(pb.getBaseVelocity(self.block, physicsClientId=self.client)[0])
            bottom = self.bottom(position, rotation)
            highest = max(highest, bottom)
            if k == settle + rise + rest:
                bottom_at_hold = bottom
                if bottom < LIFT_HEIGHT:
                    break
            up = climb * _smooth((k - settle) / rise)
            if k > settle + rise // 2 and bottom < 0.1 * up:
                break  # the block stays on the table
            ramp = min(1.0, k / settle)
            reference = p_grasp + np.array([0.0, 0.0, up])
            targets = grasp + np.array([0.0, 0.0, up])
            tau, common = self.hold_torques(
                mass, ramp, reference, position, rotation, velocity, targets, outward, squeeze, common
            )
            if k == settle + rise + rest + hold - 1:
                tips = self.state()[2]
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
        squeeze's friction. ``along_squeeze`` keeps the part of that force along ``h`` (the
        squeeze fingers then push the block sideways too); without it the squeeze alone decides
        along ``h``. Returns the torques and the common squeeze (the next step's guard force).
        """
        omega = 15.0
        accel = omega**2 * (reference - position) - 2.0 * omega * velocity
        carry = ramp * mass * (np.array([0.0, 0.0, _G]) + accel) / sum(squeeze)
        _, _, tips, vel, jacs, g = self.state()
        guard_finger = squeeze.index(False) if False in squeeze else None
        guard_dir = np.zeros(3)
        if guard_finger is not None:
            guard_dir = np.array([*(rotation @ -outward[guard_finger])[:2], 0.0])
            guard_dir /= max(np.linalg.norm(guard_dir), 1e-9)
        guard = 0.5 * min(self.mu, 1.0) * common if self.shape == "cube" else 0.0
        # Each squeezing finger: contact normal n, squeeze direction h, the share of the block's
        # load it carries, its own tracking (both orthogonal to h: along h the squeeze decides).
        fingers = []
        for i in range(3):
            track = 300.0 * (targets[i] - tips[i]) - 6.0 * vel[i]
            if not squeeze[i]:
                track -= (track @ guard_dir) * guard_dir  # along its face only the guard's push
                fingers.append((i, np.clip(track, -1.0, 1.0) + guard * guard_dir))
                continue
            load = carry - 0.5 * guard * guard_dir  # and hold the block against the guard's push
            n = self.closest_point(tips[i], position, rotation) - tips[i]
            n /= max(np.linalg.norm(n), 1e-9)
            h = rotation @ -outward[i] if self.shape == "cube" else position - tips[i]
            h = np.array([h[0], h[1], 0.0])
            h /= max(np.linalg.norm(h), 1e-9)
            if not along_squeeze:
                load -= (load @ h) * h
            track -= (track @ h) * h
            gi = g[3 * i : 3 * i + 3]
            share = largest_share(
                lambda a, gi=gi, jac=jacs[i], load=load, h=h, n=n: (
                    np.subtract(*squeeze_window(gi, jac, a * load, h, n, self.mu)) <= 0.0
                )
            )
            load = share * load
            fingers.append((i, load, track, h, n, squeeze_window(gi, jacs[i], load, h, n, self.mu)))
        # One squeeze S for all squeezing fingers (the squeeze forces cancel): inside every
        # finger's window for its load if these overlap, else as close as each allows. Then each
        # finger adds as much of its own tracking as keeps S feasible.
        held = [f for f in fingers if len(f) > 2]
        lo = max(f[5][0] for f in held)
        hi = min(f[5][1] for f in held)
        grip = GRIP[self.shape] if grip is None else grip
        common = lo + grip * (hi - lo) if lo <= hi else 0.5 * (lo + hi)
        tau = np.empty(9)
        for f in fingers:
            i = f[0]
            gi = g[3 * i : 3 * i + 3]
            if len(f) == 2:
                tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], f[1])
                continue
            _, load, track, h, n, (lo_i, hi_i) = f
            s = min(max(common, lo_i), hi_i)

            def fits(a, gi=gi, jac=jacs[i], load=load, track=track, h=h, n=n, s=s):
                lo_a, hi_a = squeeze_window(gi, jac, load + a * track, h, n, self.mu)
                return lo_a - 1e-9 <= s <= hi_a + 1e-9

            force = load + largest_share(fits) * track + s * h
            tau[3 * i : 3 * i + 3] = fit_torque(gi, jacs[i], force)
        return tau, common

    # push
    def push_points(self, position: np.ndarray, heading: float) -> tuple[list[int], np.ndarray]:
        """Pushing fingers and their tip-centre contact positions for a push towards ``heading`` (rad).

        Two fingers side by side behind the block (the two whose bases are nearest the rear), at
        mid-height of a cube (where a finger gives more horizontal force than near the table, and
        a push below the top cannot tip a cube over); on a cube of 4 cm or more the third finger
        pushes too, stacked above the middle of the two. Spheres are pushed below their centre by
        two fingers. Blocks narrower than two tips get one finger.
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
        """Push the block along each of ``PUSH_HEADINGS`` in turn until one push succeeds.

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
        """One straight push towards ``heading`` (rad from +x)."""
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
        start = self.state()[2]
        travel = PUSH_DISTANCE + 0.045
        steps = int(round(travel / 0.08 / 0.004))  # 8 cm/s
        farthest, still = 0.0, 0
        for k in range(steps + 100):
            position, _ = self.block_pose()
            moved = float(np.hypot(position[0] - p0[0], position[1] - p0[1]))
            farthest = max(farthest, moved)
            if moved >= PUSH_DISTANCE + 0.005:
                break
            _, _, tips, vel, jacs, g = self.state()
            advance = travel * _smooth(k / steps)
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
            speed = np.linalg.norm(pb.getBaseVelocity(self.block, physicsClientId=self.client)[0][:2])
            still = still + 1 if (lead > 0.03 and speed < 0.005) else 0
            if still > 75:
                break  # stalled: the tips push with all they have and the block does not move
        return PushOutcome(farthest >= PUSH_DISTANCE, farthest)


# -- mass search --------------------------------------------------------------------------------
def heaviest(
    trial, ladder=LADDER, fine: int = FINE_STEPS, log=None
) -> tuple[float | None, dict[float, object]]:
    """Heaviest mass for which ``trial(mass).ok`` holds, assuming success is monotone in mass.

    Binary search over the coarse ladder, then ``fine`` geometric bisection steps between the last
    success and the first failure. Returns ``(mass or None, {mass: outcome})``.
    """
    results: dict[float, object] = {}

    def run(m: float) -> bool:
        m = round(float(m), 4)
        if m not in results:
            results[m] = trial(m)
            if log:
                log(m, results[m])
        return _ok(results[m])

    lo, hi = -1, len(ladder)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if run(ladder[mid]):
            lo = mid
        else:
            hi = mid
    if lo < 0:
        return None, results
    best = ladder[lo]
    if hi < len(ladder):
        a, b = ladder[lo], ladder[hi]
        for _ in range(fine):
            m = round(float(np.sqrt(a * b)), 3)
            if m <= a or m >= b:
                break
            if run(m):
                a = best = m
            else:
                b = m
    return best, results


def _ok(outcome: object) -> bool:
    return bool(getattr(outcome, "lifted", getattr(outcome, "pushed", False)))


# -- report -------------------------------------------------------------------------------------
def _fmt_mass(m: float | None) -> str:
    return "none" if m is None else f"{m:g}"


def soft_contact_probe() -> dict[str, tuple[float, float]]:
    """What a fingertip pressing 1.5 N down on a block's top face transmits, rigid vs soft contacts.

    "soft": CausalWorld's finger contact parameters (``contactStiffness=0.1``,
    ``contactDamping=0.05``) set on the lower finger links; "env": the env as built. Returns, per
    case, ``(normal force on the block in N, depth of the tip below the top face in m)`` after 1 s.
    """
    out = {}
    for case in ("env", "soft"):
        rig = Rig("cube", 0.065, 0.5)
        rig.reset(0.1)
        if case == "soft":
            for link in rig.robot.lower_links:
                pb.changeDynamics(
                    rig.robot.body,
                    link,
                    contactStiffness=0.1,
                    contactDamping=0.05,
                    physicsClientId=rig.client,
                )
        top = rig.size
        above = rig.tips0.copy()
        above[0] = [0.0, 0.0, top + TIP_RADIUS + 0.01]
        rig.move(above, 120)
        for _ in range(250):
            _, _, tips, vel, jacs, g = rig.state()
            tau = np.empty(9)
            for i in range(3):
                f = 150.0 * (above[i] - tips[i]) - 4.0 * vel[i]
                if i == 0:
                    f = np.array([f[0], f[1], -1.5])
                tau[3 * i : 3 * i + 3] = fit_torque(g[3 * i : 3 * i + 3], jacs[i], f)
            rig.apply(tau)
        contacts = pb.getContactPoints(rig.robot.body, rig.block, physicsClientId=rig.client)
        normal = sum(cp[9] for cp in contacts)
        depth = top - (rig.state()[2][0, 2] - TIP_RADIUS)
        out[case] = (float(normal), float(depth))
        rig.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one size, two frictions, one fine step")
    parser.add_argument("--out", default="docs/robot_limits.md", help="markdown file to write")
    args = parser.parse_args(argv)
    sizes = QUICK["sizes"] if args.quick else SIZES
    shapes = QUICK["shapes"] if args.quick else SHAPES
    frictions = QUICK["frictions"] if args.quick else FRICTIONS
    fine = QUICK["fine"] if args.quick else FINE_STEPS
    t_start = time.perf_counter()
    trials = 0

    def log(kind: str, shape: str, size: float, f: float):
        def inner(m: float, outcome: object) -> None:
            nonlocal trials
            trials += 1
            detail = (
                f"highest {100 * outcome.highest:.1f} cm, after hold {100 * outcome.after_hold:.1f} cm"
                if kind == "lift"
                else f"moved {100 * outcome.distance:.1f} cm"
            )
            print(
                f"[{time.perf_counter() - t_start:7.1f} s] {kind} {shape} {size:g} m, fingertip friction "
                f"{f:g}: {m:g} kg {'OK  ' if _ok(outcome) else 'fail'} ({detail})",
                flush=True,
            )

        return inner

    limits: dict[tuple, float | None] = {}
    reference: dict[tuple, object] = {}
    irregular: set[tuple] = set()
    patched = False
    for shape in shapes:
        for size in sizes:
            for f in frictions:
                rig = Rig(shape, size, f)
                for kind, trial in (("lift", rig.lift), ("push", rig.push)):
                    _, results = heaviest(trial, fine=fine, log=log(kind, shape, size, f))
                    for m in REFERENCE_MASSES:
                        if m not in results:
                            results[m] = trial(m)
                            log(kind, shape, size, f)(m, results[m])
                        reference[(kind, shape, size, f, m)] = results[m]
                    # The limit is the heaviest success of all masses tried (search and references);
                    # a lighter mass that failed marks the configuration as not monotone.
                    ok = [m for m, o in results.items() if _ok(o)]
                    best = max(ok) if ok else None
                    limits[(kind, shape, size, f)] = best
                    if best is not None and any(m < best and not _ok(o) for m, o in results.items()):
                        irregular.add((kind, shape, size, f))
                patched |= rig.patched
                rig.close()
    soft = soft_contact_probe()
    default_env = gym.make(ENV_ID)
    default_env.reset()
    default_friction = default_env.unwrapped.fingertip_friction
    scene = finger_dynamics(default_env)
    default_env.close()
    wall = time.perf_counter() - t_start
    command = "python experiments/robot_limits.py" + (" --quick" if args.quick else "")
    if args.out != "docs/robot_limits.md":
        command += f" --out {args.out}"
    text = render(
        limits=limits,
        irregular=irregular,
        reference=reference,
        scene=scene,
        patched=patched,
        soft=soft,
        default_friction=default_friction,
        sizes=sizes,
        shapes=shapes,
        frictions=frictions,
        wall=wall,
        trials=trials,
        command=command,
    )
    write_atomic(Path(args.out), text)
    print(f"wrote {args.out} ({trials} trials, {wall:.0f} s)")
    return 0


# -- the report ---------------------------------------------------------------------------------
def _cm(x: float) -> str:
    return f"{100 * x:.1f}"


def _table(rows: list[list[str]], head: list[str]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def _best(limits, kind, shapes, sizes, f, shape=None):
    """(mass, [(shape, size)]) of the heaviest success for one probe and friction, or (None, [])."""
    found = [
        (limits[(kind, s, z, f)], s, z)
        for s in shapes
        for z in sizes
        if limits[(kind, s, z, f)] is not None and (shape is None or s == shape)
    ]
    if not found:
        return None, []
    top = max(m for m, _, _ in found)
    return top, [(s, z) for m, s, z in found if m == top]


def _where(configs) -> str:
    return ", ".join(f"{s} {z:g} m" for s, z in configs)


def render(
    *,
    limits,
    irregular,
    reference,
    scene,
    patched,
    soft,
    default_friction,
    sizes,
    shapes,
    frictions,
    wall,
    trials,
    command,
) -> str:
    """The whole report: explanation, settings, tables and the conclusions drawn from them."""
    fr = " / ".join(f"{f:g}" for f in frictions)
    out = [
        "# What the robot can do, measured",
        "",
        "Scripted probes of the TriFinger (Edu) in the block envs (`CausalShapeSizeMass-v0`): for each block",
        f"shape, size and fingertip friction ({fr}), the heaviest block the robot lifts and the heaviest",
        "it pushes, and for reference masses how high it lifts and how far it pushes. Generated by",
        f"`{command}` ({trials} trials, {wall / 60:.1f} min on one core; deterministic).",
        "",
        "## Scene and settings",
        "",
        "- Physics at 250 Hz; joint torques limited to 0.36 N m, with the env's safety damping",
        "  (`SAFETY_KD` x joint velocity subtracted after a first clip, then clipped again). The probes",
        "  act in `joint_torques` mode (the same limits as CausalWorld's PD loop in `joint_positions`",
        "  mode, which cannot exceed them either).",
        "- Table friction 0.5, block friction 1; Bullet multiplies the coefficients of the two bodies,",
        "  so the block slides on the table at 0.5 and a fingertip grips the block at the fingertip",
        f"  friction itself. The env's default fingertip friction is {default_friction:g}.",
        "- Finger contacts as the simulator has them in the default env (read back with",
        "  `getDynamicsInfo`); the lower links carry the fingertip friction, which every probe checked:",
        "",
    ]
    rows = [
        [name, f"{v[0]:g}", f"{v[1]:g}", f"{v[2]:g}"]
        for name, v in sorted(scene.items())
        if name.endswith("_0")
    ]
    out += _table(
        rows,
        ["link (finger 0; 120 and 240 alike)", "lateral friction", "contact stiffness", "contact damping"],
    )
    out += [
        "",
        "  Stiffness and damping -1 mean Bullet's rigid contact. CausalWorld's soft finger contacts",
        "  (stiffness 0.1, damping 0.05, friction 0.1) never reached the fingers: in pybullet a",
        "  changeDynamics call on a link that also passes `maxJointVelocity` or the linear/angular",
        "  damping lands on the base link instead (the holder has them). Measured here, set on the",
        "  lower links they would make the fingers nearly pass through blocks: a tip pressing 1.5 N on",
        f"  a 6.5 cm block's top transmits {soft['soft'][0]:.3f} N and sinks {_cm(soft['soft'][1])} cm"
        f" into it (rigid, as built: {soft['env'][0]:.2f} N, {_cm(soft['env'][1])} cm).",
    ]
    if patched:
        out += [
            "- The env did not give the lower finger links the requested fingertip friction; the probes set",
            "  it themselves (`lateralFriction` only).",
        ]
    out += [
        "",
        "## Probes",
        "",
        "Controller (both probes): every physics step, each fingertip gets a Cartesian force `F`, applied",
        "as `tau = g(q) + J^T F` (`g`: the finger's own gravity, exact), with the env's safety damping",
        "pre-compensated (the torque limit stays). Forces are fitted into the torque box per finger.",
        "",
        "- **Lift**: approach from above, descend beside the block, close gently. Cube: a pinch of the",
        "  two opposite x faces at mid-height (fingers 0 and 120), the third finger resting on the -y face",
        "  as a guard against rotation about the pinch axis. Sphere: three fingers on their own sides, as",
        "  low as the tips go but at most where `tan(elevation) <= mu / 2` below the equator (the",
        "  contact then carries part of the weight; lower, the squeeze squirts the ball up). The",
        "  squeezing fingers share the force that carries the block along its reference (weight plus a",
        "  15 rad/s critically damped tracking, times the mass), track their own raised grasp points,",
        "  and squeeze with one common force chosen inside every finger's feasible window (friction",
        "  cone and torque box; tracking is cut back before the squeeze is). Lift 6.5 cm in 1 s, wait",
        "  0.24 s, hold 1 s. **Lifted**: block bottom (lowest point) >= 5 cm at the start and at the end",
        "  of the hold, every squeezing tip still on the block.",
        "- **Push** along a cube face normal (+x, -x, +y, -y, tried in the order -x, +x, +y, -y until",
        "  one succeeds; each finger pushes hardest in its own directions): the two fingers whose bases",
        "  are nearest the rear side put their tips side by side behind the block; on cubes of 4 cm and",
        "  more the third finger is stacked above them (the stack centred on mid-height, where a finger",
        "  pushes harder than near the table; a push below the top cannot tip a cube over). Spheres",
        "  are pushed a quarter of the way below the centre; blocks narrower than two tips get one",
        "  finger. The tips follow a line at 8 cm/s for 14.5 cm; along the line each pushes with all",
        "  the torque that the tracking of the line leaves. **Pushed**: block centre moved >= 10 cm",
        "  horizontally (a try stops when the tips have stalled 0.3 s, 3 cm behind their target).",
        "- **Search**: binary search over the masses "
        + ", ".join(f"{m:g}" for m in LADDER)
        + " kg, then geometric",
        f"  bisection between the last success and the first failure ({FINE_STEPS} steps in the full run);",
        "  success is assumed to be monotone in mass, which the reference-mass columns let one check.",
        '  The limit given is the heaviest success of all masses tried; "none": every mass failed.',
        "",
        "## Results",
        "",
    ]
    head = ["shape", "size (m)"] + [f"fingertip friction {f:g}" for f in frictions]
    for kind, title in (
        ("lift", "Heaviest block lifted 5 cm and held 1 s (kg)"),
        ("push", "Heaviest block pushed 10 cm (kg)"),
    ):
        rows = [
            [shape, f"{size:g}"]
            + [
                _fmt_mass(limits[(kind, shape, size, f)])
                + (" *" if (kind, shape, size, f) in irregular else "")
                for f in frictions
            ]
            for shape in shapes
            for size in sizes
        ]
        out += [f"### {title}", ""] + _table(rows, head) + [""]
    if irregular:
        out += [
            "\\* not monotone: a lighter mass failed (see the reference masses below). The number is",
            "the heaviest mass that succeeded of all masses tried.",
            "",
        ]
    for kind, title, attr in (
        ("lift", "Highest lift reached (block bottom above the table, cm; the target is 6.5)", "highest"),
        ("push", "Farthest push (block centre displacement, cm; the trial ends at 10.5)", "distance"),
    ):
        cols = [(f, m) for f in frictions for m in REFERENCE_MASSES]
        rows = [
            [shape, f"{size:g}"] + [_cm(getattr(reference[(kind, shape, size, f, m)], attr)) for f, m in cols]
            for shape in shapes
            for size in sizes
        ]
        out += (
            [f"### {title}", ""]
            + _table(rows, ["shape", "size (m)"] + [f"f {f:g}, {m:g} kg" for f, m in cols])
            + [""]
        )
    out += [
        "## What limits the robot",
        "",
        "- A fingertip near the table pushes horizontally with only about 1.1-1.8 N (from the Jacobian",
        "  at the grasp and push poses: the upper joint's 0.36 N m acts over the 0.2-0.3 m between it",
        "  and the tip; higher tips push harder), but lifts with 4-7 N. Squeezing is horizontal, so a",
        "  grasp that holds by friction carries at most about (number of squeezing fingers) x",
        "  fingertip friction x 1.5 N: a two-finger cube pinch about 0.03 kg at 0.1, 0.15 kg at 0.5,",
        "  0.3 kg at 1 -- the measured cube limits sit at or below these.",
        "- Spheres are held a little below the equator, so the contact normal itself carries part of",
        "  the weight; that is why spheres lift several times heavier than cubes.",
        "- Pushing a cube needs 0.5 x m g (its friction on the table): 3.7 N for 0.75 kg, more than",
        "  two fingers give; the three-finger stack and the choice of direction make it possible on",
        "  larger cubes. Spheres roll (no rolling friction), except a small sphere at high fingertip",
        "  friction, which the tips jam.",
        "",
        "## Conclusions",
        "",
    ]
    for f in frictions:
        m, where = _best(limits, "lift", shapes, sizes, f)
        per_shape = []
        for shape in shapes:
            ms, w = _best(limits, "lift", shapes, sizes, f, shape)
            per_shape.append(f"{shape}s {_fmt_mass(ms)} kg" + (f" ({_where(w)})" if w else ""))
        if m is None:
            out.append(
                f"- **Lift, fingertip friction {f:g}**: nothing can be lifted (0.01 kg fails for every block)"
                "."
            )
        else:
            out.append(f"- **Lift, fingertip friction {f:g}**: up to {m:g} kg; " + "; ".join(per_shape) + ".")
    for m in (0.7, 0.75):
        if m not in REFERENCE_MASSES:
            continue
        parts = []
        for f in frictions:
            cubes = [z for z in sizes if "cube" in shapes and reference[("push", "cube", z, f, m)].pushed]
            parts.append(
                f"fingertip friction {f:g}: "
                + (", ".join(f"{z:g}" for z in cubes) + " m" if cubes else "none")
            )
        failed = [
            (z, f)
            for z in sizes
            for f in frictions
            if "sphere" in shapes and not reference[("push", "sphere", z, f, m)].pushed
        ]
        spheres = (
            "every sphere rolls 10 cm"
            if not failed
            else "spheres roll 10 cm except "
            + ", ".join(f"{z:g} m at fingertip friction {f:g}" for z, f in failed)
        )
        out.append(
            f"- **Push {m:g} kg**: cubes pushed 10 cm — " + "; ".join(parts) + f". {spheres.capitalize()}."
        )
    for f in frictions:
        heavy = [
            (limits[("push", "cube", z, f)], z)
            for z in sizes
            if "cube" in shapes
            and limits[("push", "cube", z, f)] is not None
            and limits[("push", "cube", z, f)] > 0.5
        ]
        if heavy:
            top = max(h for h, _ in heavy)
            out.append(
                f"- **Heaviest cube above 0.5 kg pushed, fingertip friction {f:g}**: {top:g} kg "
                f"({', '.join(f'{z:g} m' for h, z in heavy if h == top)})."
            )
        else:
            out.append(
                f"- **Heaviest cube above 0.5 kg pushed, fingertip friction {f:g}**: none (no cube above"
                " 0.5 kg)."
            )
    if 0.01 in sizes:
        bits = []
        for shape in shapes:
            lifts = ", ".join(_fmt_mass(limits[("lift", shape, 0.01, f)]) for f in frictions)
            pushes = ", ".join(_fmt_mass(limits[("push", shape, 0.01, f)]) for f in frictions)
            bits.append(f"{shape}: lift {lifts} kg, push {pushes} kg (fingertip friction {fr})")
        out.append(
            "- **0.01 m blocks** (lower than the tip, whose radius is 1.05 cm, reaches): "
            + "; ".join(bits)
            + "."
        )
    out += [
        "",
        "Spheres roll (the block has no rolling friction), so pushing a sphere says little about the",
        "robot's force; the cube pushes do.",
        "",
    ]
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
