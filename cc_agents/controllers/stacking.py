"""A scripted controller that stacks one block of ``CausalStackingTower-v0`` onto the other.

The reference controller of the StackingTower task (:class:`TowerRig`): told which block to lift,
it pinches that block, lifts it clear of the other, carries it over the other's start, lowers it
one block higher, lets go and withdraws; the task's success test then says whether the tower
stands. It drives the task env in ``joint_torques`` mode at the physics rate (``frame_skip=1``)
with the force controller of :meth:`Rig.hold_torques <cc_agents.controllers.rig.Rig.hold_torques>`,
so the same fingers, limits and frictions as the lift probes of ``docs/robot_limits.md``.

Grasp: two fingers pinch two opposite faces at mid-height and the third rests against a face
between them as a guard. The 3 x 4 x 2 ways to assign fingers to faces are ranked by how much
their faces look towards the fingers' own sides and how near their contacts lie to the fingers'
rest positions (a stretched finger has little torque left to squeeze with), a guard between the
two blocks last (:meth:`TowerRig.pinches`).

Planning (``tries``): which pinch works depends on the start poses, so the controller can use the
simulator as its model: it saves the physics state, runs the whole stack with the best-ranked
pinch, and where the tower does not stand restores the state and runs the next, up to ``tries``;
the last run is the outcome, and its robot time is that run's alone (the discarded runs are
counted apart). The planner's copy holds the true masses, so it never chooses *which* block to
lift: :func:`choose_block` does, by one of :data:`PICKS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from cc_agents.controllers.rig import TIP_RADIUS, Rig, smoothstep, trifinger_base
from cc_agents.discovery.tree import ExperimentTree
from cc_agents.inference import infer
from cc_envs.factors import FactorValue
from cc_envs.manipulation import stacking_task as st

ENV_ID = "CausalStackingTower-v0"
"""The env a :class:`TowerRig` drives."""
GRIP = 0.3
"""How far into each step's feasible squeeze window the pinch squeezes (light blocks need little)."""
REACH_WEIGHT = 30.0
"""Score per metre of a contact's distance from its finger's rest position (finger assignment)."""
CARRY_HEIGHT = 0.085
"""Rise of the block centre before the carry (m): its bottom clears the other block by 2 cm."""
SETTLE, RISE, CARRY, LOWER = 50, 250, 400, 250
"""Physics steps of each phase of the carry (4 ms each)."""
PROBE_HEIGHT = 0.03
"""How high the probe of probe-then-pick lifts a block (m); it rose if it got halfway."""
PICKS = ("light", "heavy", "code", "random", "probe")
"""How the controller chooses the block to lift: told the light or the heavy one; by the code of a
discovered tree (``code``: the tree's experiments run in a twin env, its root bit names the heavier
block the way it did on the training pairs); at random; or by probe-then-pick (``probe``: lift a
block picked at random a little, and stack it if it rose, else the other)."""

Pinch = tuple[np.ndarray, np.ndarray, list[bool], np.ndarray]
"""One finger assignment of a pinch: tip contact positions (3, 3), outward face normals (3, 3)
(both in the world frame), which fingers squeeze, and the other block's position (3,)."""


@dataclass
class TowerRig(Rig):
    """The tower env (``CausalStackingTower-v0``) in torque mode and the stacking controller.

    The tower's blocks are cubes of :data:`~cc_envs.manipulation.stacking_task.CUBE_SIZE` and its
    fingertip friction is :data:`~cc_envs.manipulation.stacking_task.FINGERTIP_FRICTION`: the
    defaults, and the only values a TowerRig takes.

    Attributes
    ----------
    info
        The ``info`` of the env's last reset or step: ``info["is_success"]`` (the tower stands) and
        ``info["goal_distance"]`` (the tower distance) are the task's verdict on the state now.
    q0
        (9,) the joint positions after :meth:`reset_tower`.
    steps
        Physics steps the robot has run for real since :meth:`reset_tower`.
    planned
        Physics steps run in saved copies of the physics that were thrown away.
    runs
        Stacks run by the last :meth:`stack` (1 + the plans thrown away).
    """

    shape: str = "cube"
    size: float = st.CUBE_SIZE
    friction: float = st.FINGERTIP_FRICTION

    def __post_init__(self) -> None:
        if (self.shape, self.size, self.friction) != ("cube", st.CUBE_SIZE, st.FINGERTIP_FRICTION):
            raise ValueError(
                f"the tower has cubes of {st.CUBE_SIZE} m at fingertip friction {st.FINGERTIP_FRICTION}, "
                f"got a {self.shape} of {self.size} m at {self.friction}"
            )
        self.env: gym.Env = gym.make(
            ENV_ID,
            frame_skip=1,
            max_episode_steps=10**7,
            action_mode="joint_torques",
            simulator=self.simulator,
        )
        self.mu: float = 0.95 * self.friction * self.block_friction
        self.steps, self.planned, self.runs = 0, 0, 0

    def reset_tower(self, factors: dict[str, FactorValue], seed: int) -> None:
        """Reset the tower with ``factors`` (``block0_mass``, ``block1_mass``) and start poses drawn
        with ``seed``; the step counters restart."""
        _, self.info = self.env.reset(seed=seed, options={"factors": factors})
        self.bind(block=0)
        self.q0: np.ndarray = np.array(self.scene.read_joints()[0])
        self.steps = 0
        self.planned = 0
        self.runs = 0

    def apply(self, tau: np.ndarray) -> dict[str, Any]:
        """:meth:`Rig.apply`, counting the step and keeping its ``info``."""
        self.info = super().apply(tau)
        self.steps += 1
        return self.info

    def outcome(self) -> tuple[bool, float]:
        """The task's success test (the tower stands) and tower distance (m) after the last step."""
        return bool(self.info["is_success"]), float(self.info["goal_distance"])

    def block_positions(self) -> np.ndarray:
        """(2, 3) the centres of block 0 and block 1 now."""
        return np.array([self.scene.block_state(i)[0] for i in range(2)])

    def pinches(self, lift: int) -> list[Pinch]:
        """The finger assignments of a pinch of block ``lift`` (0 or 1), best-scored first.

        Also binds the rig to that block (``self.block``).
        """
        self.block = lift
        p, rot = self.block_pose()
        q = np.array(self.scene.block_state(1 - lift)[0])
        to_other = (q[:2] - p[:2]) / np.linalg.norm(q[:2] - p[:2])
        sides = 0.2 * np.column_stack([np.cos(self.azimuth), np.sin(self.azimuth)])
        normals = [rot[:2, 0], -rot[:2, 0], rot[:2, 1], -rot[:2, 1]]
        reach = 0.5 * self.size + TIP_RADIUS
        scored = []
        for guard in range(3):
            a, b = [i for i in range(3) if i != guard]
            for g_face in range(4):
                perp = [k for k in range(4) if abs(normals[k] @ normals[g_face]) < 0.5]
                for fa in perp:
                    fb = next(k for k in perp if k != fa)
                    score = -3.0 if normals[g_face] @ to_other > 0.5 else 0.0
                    for finger, face in ((guard, g_face), (a, fa), (b, fb)):
                        side = sides[finger] - p[:2]
                        score += normals[face] @ (side / np.linalg.norm(side))
                        contact = p[:2] + normals[face] * reach
                        score -= REACH_WEIGHT * np.linalg.norm(contact - self.tips0[finger, :2])
                    scored.append((score, {guard: g_face, a: fa, b: fb}, guard))
        scored.sort(key=lambda item: -item[0])
        out = []
        for _, faces, guard in scored:
            world = np.zeros((3, 3))
            for finger, face in faces.items():
                world[finger, :2] = normals[face]
            contact = p + world * reach
            contact[:, 2] = 0.5 * self.size
            out.append((contact, world, [i != guard for i in range(3)], q))
        return out

    def stack(self, lift: int, tries: int = 1) -> tuple[bool, float]:
        """Put block ``lift`` on the other; returns the success test and the tower distance (m).

        With ``tries`` > 1 the controller plans with the simulator as its model: it saves the
        physics state, runs the stack with the best-scored pinch, and if the tower does not stand
        restores the state and runs the next pinch, up to ``tries``; the last run is the outcome.

        Raises
        ------
        ValueError
            If ``tries`` < 1.
        """
        if tries < 1:
            raise ValueError(f"tries must be >= 1, got {tries}")
        *planned, last = self.pinches(lift)[:tries]
        for self.runs, pinch in enumerate(planned, start=1):
            saved, steps = self.scene.checkpoint(), self.steps
            ok, distance = self._stack_with(pinch)
            if ok:
                self.scene.release(saved)
                return ok, distance
            self.scene.rollback(saved)
            self.scene.release(saved)
            self.planned += self.steps - steps
            self.steps = steps
        self.runs = len(planned) + 1
        return self._stack_with(last)

    def probe(self, lift: int) -> bool:
        """Try to lift block ``lift`` (for real, with the best-scored pinch) by ``PROBE_HEIGHT``, set
        it back down, let go and bring the joints back to ``q0``; returns whether it rose."""
        contact, world, squeeze, _ = self.pinches(lift)[0]
        start = self.block_pose()[0]

        def path(t: int, _: np.ndarray) -> np.ndarray:
            return np.array(
                [0.0, 0.0, PROBE_HEIGHT * (smoothstep(t / RISE) - smoothstep((t - RISE) / LOWER))]
            )

        top = self._hold(contact, world, squeeze, path, RISE + LOWER, mark=RISE)
        self._let_go(world)
        # The tips are back at rest, but a finger may have flipped its elbow on the way: joints too.
        self.move_joints(self.q0, 300)
        return bool(top[2] - start[2] > 0.5 * PROBE_HEIGHT)

    def move_joints(self, target: np.ndarray, steps: int, kp: float = 2.0, kd: float = 0.05) -> None:
        """Move the joints to ``target`` (9,) rad along a smooth path, gravity compensated."""
        start = np.array(self.scene.read_joints()[0])
        for k in range(steps):
            goal = start + (target - start) * smoothstep((k + 1) / (0.7 * steps))
            q, dq, *_, g = self.state()
            self.apply(g + kp * (goal - np.asarray(q)) - kd * np.asarray(dq))

    def _stack_with(self, pinch: Pinch) -> tuple[bool, float]:
        """The stack with one pinch (see :meth:`pinches`)."""
        contact, world, squeeze, q = pinch

        def path(t: int, start: np.ndarray) -> np.ndarray:
            travel = q + np.array([0.0, 0.0, self.size + 0.003]) - start
            up = CARRY_HEIGHT * smoothstep(t / RISE)
            xy = travel[:2] * smoothstep((t - RISE) / CARRY)
            down = (CARRY_HEIGHT - travel[2]) * smoothstep((t - RISE - CARRY) / LOWER)
            return np.array([xy[0], xy[1], up - down])

        self._hold(contact, world, squeeze, path, RISE + CARRY + LOWER + 60)
        self._let_go(world)
        for _ in range(250):
            self.apply(self.state().gravity)
        return self.outcome()

    def _hold(
        self,
        contact: np.ndarray,
        world: np.ndarray,
        squeeze: list[bool],
        path: Callable[[int, np.ndarray], np.ndarray],
        steps: int,
        mark: int | None = None,
    ) -> np.ndarray:
        """Close on the block and hold it along ``start + path(t, start)`` (``start``: where it is
        once grasped) for ``SETTLE`` + ``steps`` physics steps; returns the block's position at step
        ``mark`` of the path (else at the end)."""
        _, rot = self.block_pose()
        outward = world @ rot  # the block's frame, as hold_torques takes it
        grasp = self.close_on(contact, world, squeeze)
        start, _ = self.block_pose()
        lift = self.block
        mass = float(trifinger_base(self.env).factors[f"block{lift}_mass"])
        common, marked = 0.0, None
        for k in range(SETTLE + steps):
            position, rotation = self.block_pose()
            if k == SETTLE + (steps if mark is None else mark) - 1:
                marked = position
            velocity = self.block_velocity()
            offset = path(k - SETTLE, start)
            tau, common = self.hold_torques(
                mass,
                min(1.0, k / SETTLE),
                start + offset,
                position,
                rotation,
                velocity,
                grasp + offset,
                outward,
                squeeze,
                common,
                grip=GRIP,
                along_squeeze=True,
            )
            self.apply(tau)
        assert marked is not None, f"mark {mark} lies outside the path's {steps} steps"
        return marked

    def _let_go(self, world: np.ndarray) -> None:
        """The tips back off their faces, withdraw upwards, then back to rest."""
        self.move(self.state().tips + 0.02 * world, 80, fmax=1.0)
        up = self.state().tips
        up[:, 2] += 0.06
        self.move(up, 120, fmax=2.0)
        self.move(self.tips0, 150)


def choose_block(
    rig: TowerRig,
    pick: str,
    factors: dict[str, FactorValue],
    rng: np.random.Generator,
    tree: ExperimentTree | None = None,
) -> int:
    """The block (0 or 1) to lift, by ``pick`` (one of :data:`PICKS`).

    Parameters
    ----------
    rig
        The rig, reset to ``factors``; a ``probe`` pick runs on it (for real).
    pick
        ``"light"``, ``"heavy"``: told; ``"code"``: the root bit of ``tree``'s code of a twin env
        with ``factors`` (see :func:`root_side`); ``"random"``: drawn from ``rng``; ``"probe"``: a
        block drawn from ``rng`` is probed (:meth:`TowerRig.probe`), lifted if it rose, else the other.
    factors
        The tower's factors (``block0_mass``, ``block1_mass``).
    rng
        Draws the ``random`` and ``probe`` picks (one integer).
    tree
        A tree discovered on ``CausalStackingTower-v0``, for ``pick="code"``.

    Raises
    ------
    ValueError
        If ``pick`` is not one of :data:`PICKS`, or is ``"code"`` without a tree.
    """
    if pick not in PICKS:
        raise ValueError(f"pick must be one of {PICKS}, got {pick!r}")
    heavy = st.heavier_block(factors)
    if pick in ("light", "heavy"):
        return heavy if pick == "heavy" else 1 - heavy
    if pick == "code":
        if tree is None:
            raise ValueError('pick "code" needs a tree')
        twin = gym.make(ENV_ID, factors=factors, simulator=rig.simulator)
        try:
            bit = int(infer(twin, tree)[0])
        finally:
            twin.close()
        return 1 - root_side(tree)[bit]
    first = int(rng.integers(2))
    if pick == "random":
        return first
    return first if rig.probe(first) else 1 - first


def root_side(tree: ExperimentTree) -> dict[int, int]:
    """Root bit -> the heavier block (0 or 1) of the training pairs that got it (the majority).

    Parameters
    ----------
    tree
        A tree discovered on ``CausalStackingTower-v0`` (its ``factors`` hold ``block0_mass`` and
        ``block1_mass``).
    """
    heavier = np.array([st.heavier_block(f) for f in tree.factors])
    return {bit: int(round(np.mean(heavier[tree.root.bits == bit]))) for bit in (0, 1)}
