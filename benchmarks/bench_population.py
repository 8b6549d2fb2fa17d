"""Population rollout throughput against a plain loop and the raw engine, side by side in one run.

All loops simulate the same work: ``--plans`` random plans (6 actions x 33 steps) in every env of
the paper's grid (or of ``--envs`` envs sampled from the training space), each from the common
start state.

- ``plain loop``: ``gym.make`` envs in this process, ``reset`` + ``step`` one env after another;
- ``Population.rollout``: the same through ``workers`` processes (warm: pool and envs built);
- ``raw engine``: ``getJointStates`` + the PD torque arithmetic + ``setJointMotorControlArray`` +
  ``stepSimulation`` in one env, no env code around it; x ``workers`` is the machine's limit.

Reports env steps/s (medians of ``--repeats``, with the spread: a shared core moves them),
the population's speed-up over the plain loop, and each worker's rate against the raw rate.

Usage::

    python benchmarks/bench_population.py [--env CausalShapeSizeMass-v0] [--plans 2] [--repeats 5]
                                          [--envs N] [--quick] [--out x.json]

``--quick`` is a smoke run of a few seconds (2 sampled envs, 1 plan, 2 repeats), the same loops and
output; its figures mean nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import gymnasium as gym
import numpy as np
import pybullet as pb

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population

# --quick: sizes that run the same loops in seconds (2 repeats, so that the spread has two ends).
QUICK = {"envs": 2, "plans": 1, "repeats": 2}


def plain_loop(envs: list[gym.Env], plans: np.ndarray) -> float:
    """Seconds to step every plan in every env, one env at a time, through ``env.step``."""
    start = time.perf_counter()
    for env in envs:
        for plan in plans:
            env.reset()
            for action in np.repeat(plan, 33, axis=0):
                env.step(action)
    return time.perf_counter() - start


def raw_engine(env: gym.Env, plans: np.ndarray) -> float:
    """Seconds for the same plans in one env with only the pybullet calls of a PD loop."""
    base = env.unwrapped
    robot, client = base.robot, base.client
    # The env's affine map of actions in [-1, 1] onto the robot's joint-target bounds.
    center = 0.5 * (robot.action_high + robot.action_low)
    half = 0.5 * (robot.action_high - robot.action_low)
    start = time.perf_counter()
    for plan in plans:
        base.reset()
        for action in np.repeat(plan, 33, axis=0):
            target = (center + half * action).tolist()
            q, dq = robot.read_joints()
            pb.setJointMotorControlArray(
                robot.body,
                robot.joints,
                pb.TORQUE_CONTROL,
                forces=robot.pd_torques(target, q, dq),
                physicsClientId=client,
            )
            pb.stepSimulation(physicsClientId=client)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalShapeSizeMass-v0")
    parser.add_argument(
        "--envs", type=int, default=None, help="sample this many envs (default: the paper's grid)"
    )
    parser.add_argument("--plans", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parse_with_quick(parser, QUICK)

    plans = np.random.default_rng(args.seed).uniform(-1.0, 1.0, size=(args.plans, 6, 9))
    population = make_population(args.env, num_envs=args.envs, seed=args.seed, workers=args.workers)
    envs = [gym.make(args.env, factors=f).unwrapped for f in population.factors]
    steps = len(envs) * args.plans * 6 * 33
    population.rollout(plans, action_repeat=33)  # warm-up: workers spawned, their envs built
    samples: dict[str, list[float]] = {"plain": [], "population": [], "raw": []}
    try:
        for _ in range(args.repeats):
            samples["plain"].append(steps / plain_loop(envs, plans))
            start = time.perf_counter()
            population.rollout(plans, action_repeat=33)
            samples["population"].append(steps / (time.perf_counter() - start))
            # The raw rate over the same envs (scene cost varies with the block), one process.
            raw_seconds = sum(raw_engine(env, plans) for env in envs)
            samples["raw"].append(steps / raw_seconds)
    finally:
        population.close()
        for env in envs:
            env.close()
    median = {k: statistics.median(v) for k, v in samples.items()}
    speedup = [p / q for p, q in zip(samples["population"], samples["plain"])]
    per_worker = [p / args.workers / r for p, r in zip(samples["population"], samples["raw"])]
    print(
        f"{args.env}: {len(envs)} envs x {args.plans} plans x 198 steps = {steps} steps, "
        f"{args.workers} workers, median of {args.repeats}"
    )
    print(f"{'loop':<44}{'steps/s':>10}{'spread':>20}")
    for key, name in (
        ("plain", "plain loop (gym.make envs, one process)"),
        ("population", f"Population.rollout ({args.workers} workers)"),
        ("raw", "raw engine, one process"),
    ):
        lo, hi = min(samples[key]), max(samples[key])
        print(f"{name:<44}{median[key]:>10.0f}{f'{lo:.0f}-{hi:.0f}':>20}")
    print(f"{'raw engine x workers (the limit)':<44}{median['raw'] * args.workers:>10.0f}")
    print(
        f"population / plain loop: {statistics.median(speedup):.2f}x "
        f"(spread {min(speedup):.2f}-{max(speedup):.2f})"
    )
    print(
        f"per-worker rate / raw rate: {statistics.median(per_worker):.2f} "
        f"(spread {min(per_worker):.2f}-{max(per_worker):.2f})"
    )
    if args.out:
        write_json_atomic(
            args.out,
            {
                "env_id": args.env,
                "workers": args.workers,
                "steps": steps,
                "samples": samples,
                "speedup": speedup,
                "per_worker_vs_raw": per_worker,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
