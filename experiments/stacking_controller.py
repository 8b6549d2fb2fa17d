"""A scripted controller that stacks one block of ``CausalStackingTower-v0`` onto the other.

The reference controller of the StackingTower task: told which block to lift, it pinches that
block, lifts it clear of the other, carries it over the other's start, lowers it one block higher,
lets go and withdraws; the episode's ``info["is_success"]`` then says whether the tower stands. It
drives the task env in ``joint_torques`` mode at the physics rate (``frame_skip=1``), the force
controller of ``robot_limits.py`` (``Rig.hold_torques``), so the same fingers, limits and
frictions as the lift probes of docs/robot_limits.md.

Grasp: two fingers pinch two opposite faces at mid-height and the third rests against a face
between them as a guard. The 3 x 4 x 2 ways to assign fingers to faces are ranked by how much
their faces look towards the fingers' own sides and how near their contacts lie to the fingers'
rest positions (a stretched finger has little torque left to squeeze with), a guard between the
two blocks last.

Planning (``--tries N``): the best-ranked pinch alone builds the tower in 8 of 20 light-block
episodes; 7 of the 12 failures drop the block in the rise, 4 lag 2-3 cm behind the carry (a steady
lag, which neither a longer carry nor an integral term removes) and set it on the base's edge.
Which pinch works depends on the start poses, so the controller uses the simulator as its model:
it saves the physics state, runs the whole stack with the best-ranked pinch, and where the tower
does not stand restores the state and runs the next, up to N; the last run is the episode's
outcome, and its robot time is that run's alone (the discarded runs are counted apart). The
planner's copy holds the true masses, so it never chooses *which* block to lift: ``--pick`` does.

Picks (``--pick``, see :data:`PICKS`): told the light or the heavy block; ``code``, the root bit of
a discovered tree's code (``infer`` in a twin of the env, as ``CausalCode`` does), read as "block
0 or 1 is the heavier" by the training pairs that got each bit; ``random``; and ``probe``
(probe-then-pick: lift a block picked at random 3 cm with its best pinch, for real, set it down,
and stack it if it rose, else the other).

Usage::

    python experiments/stacking_controller.py --episodes 50 --tries 6 --pick light [--split unseen_pairs]
    python experiments/stacking_controller.py --episodes 50 --tries 6 --pick code \\
        --tree experiments/records/trees/tower_seed0.json --split unseen_pairs
    python experiments/stacking_controller.py --tabulate --doc

Episodes draw a factor set of the split, the random pick and the start poses from their own seeds
(``--seed`` + episode), so runs repeat exactly. Each run adds a record to ``--records``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as pb
import robot_limits as rl
from campaign_stats import wilson

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents import ExperimentTree, infer
from cc_agents.io import write_atomic, write_json_atomic
from cc_envs.manipulation import stacking_task as st

ENV_ID = "CausalStackingTower-v0"

GRIP = 0.3
"""How far into each step's feasible squeeze window the pinch squeezes (light blocks need little)."""
REACH_WEIGHT = 30.0
"""Score per metre of a contact's distance from its finger's rest position (finger assignment)."""
CARRY_HEIGHT = 0.085
"""Rise of the block centre before the carry (m): its bottom clears the other block by 2 cm."""
SETTLE, RISE, CARRY, LOWER = 50, 250, 400, 250
"""Physics steps of each phase of the carry (4 ms each)."""
PHYSICS_DT = 0.004
"""Seconds per physics step."""
PROBE_HEIGHT = 0.03
"""How high the probe of probe-then-pick lifts a block (m); it rose if it got halfway."""


class TowerRig(rl.Rig):
    """The tower env in torque mode and the stacking controller."""

    def __post_init__(self) -> None:
        self.env = gym.make(ENV_ID, frame_skip=1, episode_steps=10**7, action_mode="joint_torques")
        self.mu = 0.95 * self.friction * self.block_friction

    def reset_tower(self, factors: dict, seed: int) -> None:
        self.env.reset(seed=seed, options={"factors": factors})
        self.bind(block=0)
        self.q0 = np.array(self.robot.read_joints()[0])
        self.steps = 0  # physics steps the robot has run for real this episode
        self.planned = 0  # and in saved copies of the physics that were thrown away

    def apply(self, tau: np.ndarray) -> None:
        super().apply(tau)
        self.steps += 1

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
        if tries < 1:
            raise ValueError(f"tries must be >= 1, got {tries}")
        *planned, last = self.pinches(lift)[:tries]
        for self.runs, pinch in enumerate(planned, start=1):
            saved, steps = pb.saveState(physicsClientId=self.client), self.steps
            ok, distance = self._stack_with(pinch)
            if ok:
                pb.removeState(saved, physicsClientId=self.client)
                return ok, distance
            pb.restoreState(saved, physicsClientId=self.client)
            pb.removeState(saved, physicsClientId=self.client)
            self.planned += self.steps - steps
            self.steps = steps
        self.runs = len(planned) + 1
        return self._stack_with(last)

    def probe(self, lift: int) -> bool:
        """Try to lift block ``lift`` (for real, with the best-scored pinch) by ``PROBE_HEIGHT``, set
        it back down and let go; returns whether it rose."""
        contact, world, squeeze, _ = self.pinches(lift)[0]
        start = self.block_pose()[0]

        def path(t: int, _: np.ndarray) -> np.ndarray:
            return np.array(
                [0.0, 0.0, PROBE_HEIGHT * (rl._smooth(t / RISE) - rl._smooth((t - RISE) / LOWER))]
            )

        top = self._hold(contact, world, squeeze, path, RISE + LOWER, mark=RISE)
        self._let_go(world)
        # The tips are back at rest, but a finger may have flipped its elbow on the way: joints too.
        self.move_joints(self.q0, 300)
        return bool(top[2] - start[2] > 0.5 * PROBE_HEIGHT)

    def _stack_with(self, pinch: tuple[np.ndarray, np.ndarray, list[bool], np.ndarray]) -> tuple[bool, float]:
        """The stack with one pinch (see :meth:`pinches`)."""
        contact, world, squeeze, q = pinch

        def path(t: int, start: np.ndarray) -> np.ndarray:
            travel = q + np.array([0.0, 0.0, self.size + 0.003]) - start
            up = CARRY_HEIGHT * rl._smooth(t / RISE)
            xy = travel[:2] * rl._smooth((t - RISE) / CARRY)
            down = (CARRY_HEIGHT - travel[2]) * rl._smooth((t - RISE - CARRY) / LOWER)
            return np.array([xy[0], xy[1], up - down])

        self._hold(contact, world, squeeze, path, RISE + CARRY + LOWER + 60)
        self._let_go(world)
        for _ in range(250):
            self.apply(self.state()[5])
        return self.outcome()

    def _hold(self, contact, world, squeeze, path, steps: int, mark: int | None = None) -> np.ndarray:
        """Close on the block and hold it along ``start + path(t, start)`` (``start``: where it is
        once grasped) for ``SETTLE`` + ``steps`` physics steps; returns the block's position at step
        ``mark`` of the path (else at the end)."""
        _, rot = self.block_pose()
        outward = world @ rot  # the block's frame, as hold_torques takes it
        grasp = self.close_on(contact, world, squeeze)
        start, _ = self.block_pose()
        lift = self.env.unwrapped.blocks.index(self.block)
        mass = float(self.env.unwrapped.factors[f"block{lift}_mass"])
        common, marked = 0.0, None
        for k in range(SETTLE + steps):
            position, rotation = self.block_pose()
            if k == SETTLE + (steps if mark is None else mark) - 1:
                marked = position
            velocity = np.array(pb.getBaseVelocity(self.block, physicsClientId=self.client)[0])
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
        return marked

    def move_joints(self, target: np.ndarray, steps: int, kp: float = 2.0, kd: float = 0.05) -> None:
        """Move the joints to ``target`` (9,) along a smooth path, gravity compensated."""
        start = np.array(self.robot.read_joints()[0])
        for k in range(steps):
            goal = start + (target - start) * rl._smooth((k + 1) / (0.7 * steps))
            q, dq, *_, g = self.state()
            self.apply(g + kp * (goal - np.asarray(q)) - kd * np.asarray(dq))

    def _let_go(self, world: np.ndarray) -> None:
        """The tips back off their faces, withdraw upwards, then back to rest."""
        self.move(self.state()[2] + 0.02 * world, 80, fmax=1.0)
        up = self.state()[2]
        up[:, 2] += 0.06
        self.move(up, 120, fmax=2.0)
        self.move(self.tips0, 150)


PICKS = ("light", "heavy", "code", "random", "probe")
"""How the controller chooses the block to lift: told the light or the heavy one; by the code of a
discovered tree (``code``: the tree's experiments run in a twin env, its root bit names the heavier
block the way it did on the training pairs); at random; or by probe-then-pick (``probe``: lift a
block picked at random a little, and stack it if it rose, else the other)."""


def choose(rig: TowerRig, pick: str, factors: dict, rng: np.random.Generator, tree: Any) -> int:
    """The block to lift by ``pick`` (see :data:`PICKS`); a probe runs on the robot itself."""
    heavy = st.heavier_block(factors)
    if pick in ("light", "heavy"):
        return heavy if pick == "heavy" else 1 - heavy
    if pick == "code":
        twin = gym.make(ENV_ID, factors=factors)
        bit = int(infer(twin, tree)[0])
        twin.close()
        return 1 - root_side(tree)[bit]
    first = int(rng.integers(2))
    if pick == "random":
        return first
    return first if rig.probe(first) else 1 - first


def root_side(tree: Any) -> dict[int, int]:
    """Root bit -> the heavier block (0 or 1) of the training pairs that got it (the majority)."""
    heavier = np.array([st.heavier_block(f) for f in tree.factors])
    return {bit: int(round(np.mean(heavier[tree.root.bits == bit]))) for bit in (0, 1)}


RECORDS = Path(__file__).resolve().parent / "records" / "tower_controller.json"
DOC = Path(__file__).resolve().parents[1] / "docs" / "stacking_tower.md"
DOC_HEADER = (
    "# StackingTower: the scripted controller\n\n"
    "Generated by `python experiments/stacking_controller.py --tabulate --doc` from\n"
    "`experiments/records/tower_controller.json` (the controller and its settings are in the script's\n"
    'docstring). Success: the tower stands (`info["is_success"]` of `CausalStackingTower-v0`);\n'
    "intervals are 95 % Wilson intervals over episodes. Robot time is the simulated time the robot ran\n"
    "for real; planning in saved copies of the physics is counted apart, and so are the code pick's\n"
    "experiments (two of 6 actions x 3 steps x 40 ms, 1.44 s, run by `infer` in a twin env).\n"
    'Runs recorded before the per-episode outcomes were kept show counts only ("-" for times).\n'
    "PPO on the same task (causal, Generalist and Oracle agents): [transfer.md](transfer.md).\n\n"
)


def line(record: dict) -> str:
    """One printed line of a run."""
    k, n = sum(record["successes"]), record["episodes"]
    return (
        f"pick {record['pick']}, {record['split']}: tower stands in {k} of {n} episodes ({k / n:.2f}); "
        f"the light block lifted in {sum(record['light_lifted'])}; robot time {record['robot_s']:.1f} s "
        f"per episode (+{record['planned_s']:.1f} s in discarded plans); "
        f"{record['wall_s']:.1f} s wall per episode"
    )


def save_record(path: Path, record: dict) -> None:
    """Add ``record`` to the runs of ``path`` (a run with the same settings is replaced)."""
    key = ("pick", "split", "episodes", "seed", "tries", "tree")
    runs = json.loads(path.read_text())["runs"] if path.exists() else []
    runs = [r for r in runs if any(r.get(k) != record[k] for k in key)] + [record]
    write_json_atomic(path, {"runs": runs})


def table(runs: list[dict]) -> str:
    """A Markdown table of the runs: success with its interval, light block lifted, times."""
    rows = [
        "| pick | pairs | episodes | pinches tried | tower stands | 95 % interval | light block lifted "
        "| robot time per episode | planning per episode | wall per episode |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(runs, key=lambda r: (r["split"], PICKS.index(r["pick"]), r["tries"])):
        k, n = _count(r["successes"]), r["episodes"]
        lo, hi = wilson(k, n)
        light = _count(r.get("light_lifted"))
        pick = r["pick"] + (f" ({r['tree']})" if r["pick"] == "code" else "")
        rows.append(
            f"| {pick} | {r['split']} | {n} | {r['tries']} "
            f"| {k} ({k / n:.2f}) | {lo:.2f}-{hi:.2f} | {'-' if light is None else light} "
            f"| {_seconds(r.get('robot_s'))} | {_seconds(r.get('planned_s'))} | {r['wall_s']:.1f} s |"
        )
    return "\n".join(rows)


def _count(outcomes: list[bool] | int | None) -> int | None:
    """Successes of a run: its per-episode outcomes, or a count where only that was recorded."""
    return outcomes if outcomes is None or isinstance(outcomes, int) else sum(outcomes)


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--pick", choices=PICKS, default="light", help="how the block to lift is chosen")
    parser.add_argument("--tree", type=Path, help="a discovered tree of the tower (for --pick code)")
    parser.add_argument("--split", choices=sorted(st.SPLITS), default="train")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--verbose", action="store_true", help="print every failed episode")
    parser.add_argument(
        "--tries", type=int, default=1, help="pinches tried in a saved copy of the physics before the outcome"
    )
    parser.add_argument("--records", type=Path, default=RECORDS, help="add the run's record here (JSON)")
    parser.add_argument("--tabulate", action="store_true", help="print the table of --records, run nothing")
    parser.add_argument("--doc", action="store_true", help="with --tabulate: write it into " + str(DOC.name))
    args = parser.parse_args(argv)
    if args.tabulate:
        text = table(json.loads(args.records.read_text())["runs"])
        print(text)
        if args.doc:
            write_atomic(DOC, DOC_HEADER + text + "\n")
        return 0
    if args.pick == "code" and args.tree is None:
        parser.error("--pick code needs --tree")
    tree = ExperimentTree.load(args.tree) if args.tree else None
    if tree is not None and tree.env_id != ENV_ID:
        parser.error(f"--tree was discovered on {tree.env_id}, not on {ENV_ID}")
    rig = TowerRig("cube", st.CUBE_SIZE, st.FINGERTIP_FRICTION)
    pairs = st.SPLITS[args.split]
    successes, light, robot, planned = [], [], [], []
    start = time.perf_counter()
    for episode in range(args.episodes):
        seed = args.seed + episode
        rng = np.random.default_rng(seed)
        factors = pairs[int(rng.integers(len(pairs)))]
        rig.reset_tower(factors, seed)
        lift = choose(rig, args.pick, factors, rng, tree)
        ok, distance = rig.stack(lift, tries=args.tries)
        successes.append(ok)
        light.append(lift != st.heavier_block(factors))
        robot.append(rig.steps * PHYSICS_DT)
        planned.append(rig.planned * PHYSICS_DT)
        if args.verbose and not ok:
            print(f"episode {episode} (seed {seed}, {factors}): tower distance {distance:.3f} m")
    record = {
        "pick": args.pick,
        "split": args.split,
        "episodes": args.episodes,
        "seed": args.seed,
        "tries": args.tries,
        "tree": args.tree.name if args.tree else None,
        "successes": [bool(x) for x in successes],
        "light_lifted": [bool(x) for x in light],
        "robot_s": float(np.mean(robot)),
        "planned_s": float(np.mean(planned)),
        "wall_s": (time.perf_counter() - start) / args.episodes,
    }
    print(line(record))
    if args.records is not None:
        save_record(args.records, record)
    rig.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
