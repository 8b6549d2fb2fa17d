"""How the MuJoCo scene's controller tracks joint targets, beside pybullet's (docs/environments.md).

CausalWorld's loop, which the pybullet scene runs, clips the PD torque to ±0.36 N m, subtracts the
safety damping and clips again; the MuJoCo scene runs the PD as actuators clamped to ±0.36 N m and
the damping as joint damping, after the clamp and unclipped. This script applies the same random
joint-target plans (the paper's shape: 6 targets held 33 steps, ``--plans`` of them) to both
scenes, the block out of reach so that only the robot moves, and prints per simulator the tracking
error at the end of each hold (|q - target|, rad) and the two simulators' joint gap over the whole
plan.

Usage::

    python experiments/simulator_tracking.py [--plans 20] [--seed 0]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import cc_envs  # noqa: F401  (registers the IDs)

HORIZON, REPEAT = 6, 33


def joint_trajectory(simulator: str, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (H x REPEAT, 9) under ``plan`` (H, 9) and the targets (H, 9)."""
    env = gym.make("CausalMass-v0", simulator=simulator).unwrapped
    env.reset()
    env.scene.place_block(0, 0.15, 0.0, 0.0, 0.065)  # by the wall: the fingers rarely reach it
    q = []
    for action in plan:
        for _ in range(REPEAT):
            q.append(env.step(action)[0][env.observation_slices["joint_positions"]])
    targets = np.asarray(env._act_center) + np.asarray(env._act_half) * np.clip(plan, -1.0, 1.0)
    env.close()
    return np.array(q), targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plans", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    errors: dict[str, list[np.ndarray]] = {"pybullet": [], "mujoco": []}
    gaps = []
    for _ in range(args.plans):
        plan = rng.uniform(-1.0, 1.0, size=(HORIZON, 9))
        runs = {sim: joint_trajectory(sim, plan) for sim in errors}
        for sim, (q, targets) in runs.items():
            ends = q[REPEAT - 1 :: REPEAT]  # the last step of each hold
            errors[sim].append(np.abs(ends - targets))
        gaps.append(np.abs(runs["mujoco"][0] - runs["pybullet"][0]))
    print(f"{args.plans} plans of {HORIZON} joint targets held {REPEAT} steps (4 ms), block out of reach")
    print(f"{'':<9} {'tracking error at the end of a hold (rad)':>44}")
    print(f"{'':<9} {'median':>10} {'90th pct':>10} {'max':>10}")
    for sim, values in errors.items():
        e = np.concatenate(values).ravel()
        print(f"{sim:<9} {np.median(e):>10.4f} {np.percentile(e, 90):>10.4f} {e.max():>10.4f}")
    g = np.concatenate(gaps).ravel()
    print(
        f"joint gap |q_mujoco - q_pybullet| over the plans: median {np.median(g):.4f} rad, "
        f"90th percentile {np.percentile(g, 90):.4f}, max {g.max():.4f}"
    )


if __name__ == "__main__":
    main()
