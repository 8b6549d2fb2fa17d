"""A scripted controller that stacks one block of ``CausalStackingTower-v0`` onto the other.

The reference controller of the StackingTower task: told which block to lift, it pinches that
block, lifts it clear of the other, carries it over the other's start, lowers it one block higher,
lets go and withdraws; the episode's ``info["is_success"]`` then says whether the tower stands. It
drives the task env in ``joint_torques`` mode at the physics rate (``frame_skip=1``), the force
controller of ``robot_limits.py`` (``Rig.hold_torques``), so the same fingers, limits and
frictions as the lift probes of docs/robot_limits.md.

Grasp: two fingers pinch two opposite faces at mid-height and the third rests against a face
between them as a guard. Of the 3 x 4 x 2 ways to assign fingers to faces it takes the one whose
faces look most towards the fingers' own sides and whose contacts lie nearest the fingers' rest
positions (a stretched finger has little torque left to squeeze with), never with the guard
between the two blocks.

Usage::

    python experiments/stacking_controller.py --episodes 50 --lift light [--split unseen_pairs]

Episodes draw a factor set of the split and the start poses from their own seeds
(``--seed`` + episode), so runs repeat exactly.

Status (work in progress): lifting the light block builds the tower in 8 of 20 episodes
(``--episodes 20``, the training pairs; 13 of 20 on another sample of starts), short of the 0.8
the StackingTower issue asks for. Where the 12 failures of ``--episodes 20`` go wrong (the block's
offset from the controller's reference at the end of each phase):

- 7 drop the block during the rise at its start pose (it ends 3-7 cm below the reference); in 2
  of them a finger touches the other block while closing, in the other 5 the pinch slips alone.
- 5 lift it: 1 drops it during the carry, 4 lag 2-3 cm behind the carry reference and set it
  down on the base's edge. The lag is steady: 300 extra steps at the end of the carry do not
  shrink it. An integral term on the block's position (reference + 0.01 x the summed error per
  step) cut one episode's lag from 2.6 to 0.6 cm and still missed the 1.5 cm tolerance, and made
  two other episodes drop the block.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import pybullet as pb
import robot_limits as rl

import cc_envs  # noqa: F401  (registers the IDs)
from cc_envs.manipulation import stacking_task as st

GRIP = 0.3
"""How far into each step's feasible squeeze window the pinch squeezes (light blocks need little)."""
REACH_WEIGHT = 30.0
"""Score per metre of a contact's distance from its finger's rest position (finger assignment)."""
CARRY_HEIGHT = 0.085
"""Rise of the block centre before the carry (m): its bottom clears the other block by 2 cm."""
SETTLE, RISE, CARRY, LOWER = 50, 250, 400, 250
"""Physics steps of each phase of the carry (4 ms each)."""


class TowerRig(rl.Rig):
    """The tower env in torque mode and the stacking controller."""

    def __post_init__(self) -> None:
        self.env = gym.make(
            "CausalStackingTower-v0", frame_skip=1, episode_steps=10**7, action_mode="joint_torques"
        )
        self.mu = 0.95 * self.friction * self.block_friction

    def reset_tower(self, factors: dict, seed: int) -> None:
        self.env.reset(seed=seed, options={"factors": factors})
        self.bind(block=0)

    def outcome(self) -> tuple[bool, float]:
        """The task's success test and tower distance (m) now."""
        state = self.env.unwrapped._scene_state()
        return st.tower_stands(state), st.tower_distance(state)

    def pinches(self, lift: int) -> list[tuple[np.ndarray, np.ndarray, list[bool], np.ndarray]]:
        """The finger assignments of a pinch of block ``lift``, best-scored first: for each, the tip
        contact positions, outward face normals (both in the world frame), which fingers squeeze,
        and the other block's position."""
        self.block = self.env.unwrapped.blocks[lift]
        p, rot = self.block_pose()
        q = np.array(
            pb.getBasePositionAndOrientation(
                self.env.unwrapped.blocks[1 - lift], physicsClientId=self.client
            )[0]
        )
        to_other = (q[:2] - p[:2]) / np.linalg.norm(q[:2] - p[:2])
        sides = 0.2 * np.column_stack([np.cos(self.azimuth), np.sin(self.azimuth)])
        normals = [rot[:2, 0], -rot[:2, 0], rot[:2, 1], -rot[:2, 1]]
        reach = 0.5 * self.size + rl.TIP_RADIUS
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
        """Put block ``lift`` on the other; returns the success test and the tower distance.

        With ``tries`` > 1 the controller plans with the simulator as its model: it saves the
        physics state, runs the stack with the best-scored pinch, and if the tower does not stand
        restores the state and runs the next pinch, up to ``tries``; the last run is the outcome.
        """
        pinches = self.pinches(lift)[:tries]
        for k, pinch in enumerate(pinches):
            saved = pb.saveState(physicsClientId=self.client)
            ok, distance = self._stack_with(pinch)
            self.runs = k + 1
            if ok or k == len(pinches) - 1:
                pb.removeState(saved, physicsClientId=self.client)
                return ok, distance
            pb.restoreState(saved, physicsClientId=self.client)
            pb.removeState(saved, physicsClientId=self.client)
        raise AssertionError("unreachable")

    def _stack_with(self, pinch: tuple[np.ndarray, np.ndarray, list[bool], np.ndarray]) -> tuple[bool, float]:
        """The stack with one pinch (see :meth:`pinches`)."""
        contact, world, squeeze, q = pinch
        _, rot = self.block_pose()
        outward = world @ rot  # the block's frame, as hold_torques takes it
        grasp = self.close_on(contact, world, squeeze)
        start, _ = self.block_pose()
        travel = q + np.array([0.0, 0.0, self.size + 0.003]) - start
        lift = self.env.unwrapped.blocks.index(self.block)
        mass = float(self.env.unwrapped.factors[f"block{lift}_mass"])
        common = 0.0
        for k in range(SETTLE + RISE + CARRY + LOWER + 60):
            position, rotation = self.block_pose()
            velocity = np.array(pb.getBaseVelocity(self.block, physicsClientId=self.client)[0])
            t = k - SETTLE
            up = CARRY_HEIGHT * rl._smooth(t / RISE)
            xy = travel[:2] * rl._smooth((t - RISE) / CARRY)
            down = (CARRY_HEIGHT - travel[2]) * rl._smooth((t - RISE - CARRY) / LOWER)
            offset = np.array([xy[0], xy[1], up - down])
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
        # Let go (the tips back off their faces), withdraw upwards, then back to rest and wait.
        self.move(self.state()[2] + 0.02 * world, 80, fmax=1.0)
        up = self.state()[2]
        up[:, 2] += 0.06
        self.move(up, 120, fmax=2.0)
        self.move(self.tips0, 150)
        for _ in range(250):
            self.apply(self.state()[5])
        return self.outcome()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--lift", choices=("light", "heavy"), default="light")
    parser.add_argument("--split", choices=sorted(st.SPLITS), default="train")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--verbose", action="store_true", help="print every failed episode")
    parser.add_argument(
        "--tries", type=int, default=1, help="pinches tried in a saved copy of the physics before the outcome"
    )
    args = parser.parse_args(argv)
    rig = TowerRig("cube", st.CUBE_SIZE, st.FINGERTIP_FRICTION)
    pairs = st.SPLITS[args.split]
    successes, runs = [], []
    start = time.perf_counter()
    for episode in range(args.episodes):
        seed = args.seed + episode
        factors = pairs[int(np.random.default_rng(seed).integers(len(pairs)))]
        heavy = st.heavier_block(factors)
        rig.reset_tower(factors, seed)
        ok, distance = rig.stack(1 - heavy if args.lift == "light" else heavy, tries=args.tries)
        successes.append(ok)
        runs.append(rig.runs)
        if args.verbose and not ok:
            print(f"episode {episode} (seed {seed}, {factors}): tower distance {distance:.3f} m")
    seconds = (time.perf_counter() - start) / args.episodes
    print(
        f"lift the {args.lift} block, {args.split}: tower stands in {sum(successes)} of {args.episodes} "
        f"episodes ({np.mean(successes):.2f}), {seconds:.1f} s per episode, "
        f"{np.mean(runs):.1f} pinches run per episode (at most {args.tries})"
    )
    rig.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
