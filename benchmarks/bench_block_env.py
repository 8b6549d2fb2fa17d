"""Env step rate of the TriFinger block envs against raw pybullet on the same scene, same run.

Three loops run the same open-loop plan (the paper's shape: 6 random joint targets held 33 steps
each, frame_skip 1) from the same start state in one process:

- ``physics``: replay of the recorded joint torques, ``setJointMotorControlArray`` +
  ``stepSimulation`` only: the engine's own cost.
- ``raw_pd``: ``getJointStates`` + CausalWorld's PD and torque limits + the two calls above: the
  least any PD-controlled TriFinger loop can do.
- ``env``: ``env.unwrapped.step`` (our Python: validation, PD, observation assembly), and
  ``gym.make`` with its wrappers for reference.

The env's Python overhead is ``1 - t_baseline / t_env``. Medians over ``--repeats`` runs, with the
spread; the second core of a shared machine is noisy, so compare ratios, not absolute times.

Usage::

    python benchmarks/bench_block_env.py [--env CausalShapeSizeMass-v0] [--repeats 5] [--episodes 10]
                                         [--quick] [--out x.json]

``--quick`` is a smoke run of a few seconds (2 repeats of 1 episode), the same loops and output;
its figures mean nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import pybullet as pb

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic

HORIZON, REPEAT = 6, 33
# --quick: sizes that run the same loops in seconds (2 repeats, so that the spread has two ends).
QUICK = {"repeats": 2, "episodes": 1}


def _plan(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.0, 1.0, size=(HORIZON, 9)), REPEAT, axis=0)


def _time_env(env: gym.Env, plan: np.ndarray, episodes: int) -> tuple[float, np.ndarray]:
    obs = None
    start = time.perf_counter()
    for _ in range(episodes):
        env.reset()
        for action in plan:
            obs = env.step(action)[0]
    return (time.perf_counter() - start) / (episodes * len(plan)), obs


def _pd_targets(env, plan: np.ndarray) -> list[list[float]]:
    """Joint-position targets of the plan's actions, the env's affine map of [-1, 1] onto the
    robot's action bounds (the same float arithmetic, so the loops simulate the same thing)."""
    robot = env.robot
    center = 0.5 * (robot.action_high + robot.action_low)
    half = 0.5 * (robot.action_high - robot.action_low)
    return [(center + half * a).tolist() for a in plan]


def _time_raw_pd(env, plan: np.ndarray, episodes: int) -> tuple[float, list[list[float]], tuple]:
    robot, client = env.robot, env.client
    targets = _pd_targets(env, plan)
    torques: list[list[float]] = []
    start = time.perf_counter()
    for episode in range(episodes):
        # The env's own reset of the scene (restoreState alone would keep the last episode's
        # contact manifolds, so the loops would not simulate the same thing; see TriFingerScene).
        env.scene.restore_start()
        for target in targets:
            q, dq = robot.read_joints()
            tau = robot.pd_torques(target, q, dq)
            pb.setJointMotorControlArray(
                robot.body, robot.joints, pb.TORQUE_CONTROL, forces=tau, physicsClientId=client
            )
            pb.stepSimulation(physicsClientId=client)
            if episode == 0:
                torques.append(tau)
    elapsed = (time.perf_counter() - start) / (episodes * len(plan))
    final = pb.getBasePositionAndOrientation(env.blocks[0], physicsClientId=client)[0]
    return elapsed, torques, final


def _time_physics(env, torques: list[list[float]], episodes: int) -> float:
    robot, client = env.robot, env.client
    start = time.perf_counter()
    for _ in range(episodes):
        env.scene.restore_start()
        for tau in torques:
            pb.setJointMotorControlArray(
                robot.body, robot.joints, pb.TORQUE_CONTROL, forces=tau, physicsClientId=client
            )
            pb.stepSimulation(physicsClientId=client)
    return (time.perf_counter() - start) / (episodes * len(torques))


def run(env_id: str, repeats: int, episodes: int, seed: int) -> dict:
    """Measure every loop ``repeats`` times; returns the figures as a dict (seconds per step)."""
    wrapped = gym.make(env_id)
    env = gym.make(env_id).unwrapped
    plan = _plan(seed)
    samples: dict[str, list[float]] = {"physics": [], "raw_pd": [], "env": [], "gym_make": []}
    # One episode of each loop in turn, so that drifts of a shared machine hit every loop alike.
    _, torques, _ = _time_raw_pd(env, plan, 1)
    for _ in range(repeats):
        totals = dict.fromkeys(samples, 0.0)
        for _ in range(episodes):
            t_env, obs = _time_env(env, plan, 1)
            t_raw, _, final = _time_raw_pd(env, plan, 1)
            t_phys = _time_physics(env, torques, 1)
            t_wrapped, _ = _time_env(wrapped, plan, 1)
            # The loops must simulate the same thing, or the comparison means nothing.
            np.testing.assert_allclose(obs[env.observation_slices["block_position"]], final, atol=1e-9)
            for key, value in zip(samples, (t_phys, t_raw, t_env, t_wrapped)):
                totals[key] += value / episodes
        for key, value in totals.items():
            samples[key].append(value)
    env.close()
    wrapped.close()
    median = {k: statistics.median(v) for k, v in samples.items()}
    overhead = {
        base: [1.0 - b / e for b, e in zip(samples[base], samples["env"])] for base in ("physics", "raw_pd")
    }
    return {
        "env_id": env_id,
        "repeats": repeats,
        "episodes": episodes,
        "steps_per_repeat": episodes * len(plan),
        "seconds_per_step": samples,
        "median_steps_per_second": {k: 1.0 / v for k, v in median.items()},
        "python_overhead_vs": {k: statistics.median(v) for k, v in overhead.items()},
        "python_overhead_spread_vs": {k: [min(v), max(v)] for k, v in overhead.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalShapeSizeMass-v0")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=10, help="198-step episodes per loop and repeat")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parse_with_quick(parser, QUICK)
    result = {**run(args.env, args.repeats, args.episodes, args.seed), "quick": args.quick}
    rates = result["median_steps_per_second"]
    print(f"{args.env}, frame_skip 1, {result['steps_per_repeat']} steps x {args.repeats} repeats (median)")
    print(f"{'loop':<40}{'steps/s':>10}{'us/step':>10}")
    names = {
        "physics": "physics (setJointMotorControlArray+step)",
        "raw_pd": "raw PD loop (+getJointStates, PD)",
        "env": "env.unwrapped.step",
        "gym_make": "gym.make(...).step (with wrappers)",
    }
    for key, name in names.items():
        print(f"{name:<40}{rates[key]:>10.0f}{1e6 / rates[key]:>10.1f}")
    for base, value in result["python_overhead_vs"].items():
        lo, hi = result["python_overhead_spread_vs"][base]
        print(
            f"env Python overhead vs {base:<8}: {100 * value:5.1f} % of the step "
            f"(spread {100 * lo:.1f}-{100 * hi:.1f} %)"
        )
    if args.out:
        write_json_atomic(args.out, result)


if __name__ == "__main__":
    main()
