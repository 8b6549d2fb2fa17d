"""MuJoCo population rollouts: the batched ``mujoco.rollout`` path against a plain loop and raw ``mj_step``.

All loops simulate the same work: ``--plans`` random plans (the env's experiment horizon and
action repeat) in every env of the population, each from the common start state.

- ``plain loop``: ``gym.make`` envs (with their wrappers) in this process, ``reset`` + ``step``
  one env after another;
- ``Population.rollout``: one ``mujoco.rollout`` call over all plans x envs in ``--threads`` C
  threads (warm: envs built), observations included;
- ``raw mj_step``: one thread, per action ``data.ctrl[:] = a`` and ``mj_step(model, data, nstep)``,
  no env code around it; x ``--threads`` is the machine's limit.

Reports physics steps/s (medians of ``--repeats``, with the spread: a shared core moves them),
the batched path against the plain loop and against raw x threads.

Usage::

    python benchmarks/bench_mujoco_population.py [--env CausalHopper-v0] [--envs 60] [--plans 30]
                                                 [--repeats 5] [--threads N] [--quick] [--out x.json]

``--quick`` is a smoke run of a few seconds (2 envs, 2 plans, 2 repeats), the same loops and output;
its figures mean nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population

# --quick: sizes that run the same loops in seconds (2 repeats, so that the spread has two ends).
QUICK = {"envs": 2, "plans": 2, "repeats": 2}


def plain_loop(envs: list[gym.Env], plans: np.ndarray, repeat: int) -> float:
    """Seconds to step every plan in every env through the ``gym.make`` stack, one env at a time."""
    start = time.perf_counter()
    for env in envs:
        for plan in plans:
            env.reset()
            for action in np.repeat(plan, repeat, axis=0):
                env.step(action)
    return time.perf_counter() - start


def raw_mj_step(envs: list[gym.Env], plans: np.ndarray, repeat: int) -> float:
    """Seconds for the same physics in one thread: only ``mj_setState`` and ``mj_step`` calls."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    jobs = []
    for env in envs:
        base = env.unwrapped
        base.reset()
        state = np.empty(mujoco.mj_stateSize(base.model, spec))
        mujoco.mj_getState(base.model, base.data, state, spec)
        jobs.append((base.model, mujoco.MjData(base.model), state, repeat * base.frame_skip))
    start = time.perf_counter()
    for model, data, state, nstep in jobs:
        for plan in plans:
            mujoco.mj_setState(model, data, state, spec)
            for action in plan:
                data.ctrl[:] = action
                mujoco.mj_step(model, data, nstep=nstep)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalHopper-v0")
    parser.add_argument("--envs", type=int, default=60, help="sub-envs, masses sampled in 0.5-1.5")
    parser.add_argument("--plans", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parse_with_quick(parser, QUICK)

    population = make_population(args.env, num_envs=args.envs, seed=args.seed, workers=args.threads)
    horizon = population.experiment_defaults.horizon
    repeat = population.experiment_defaults.action_repeat
    act_dim = population.single_action_space.shape[0]
    plans = np.random.default_rng(args.seed).uniform(-1.0, 1.0, size=(args.plans, horizon, act_dim))
    envs = [gym.make(args.env, factors=f) for f in population.factors]
    frame_skip = int(population.frame_skip)
    env_steps = len(envs) * args.plans * horizon * repeat
    physics_steps = env_steps * frame_skip
    population.rollout(plans, action_repeat=repeat)  # warm-up: the envs are built
    samples: dict[str, list[float]] = {"plain": [], "batched": [], "raw": []}
    try:
        for _ in range(args.repeats):
            samples["plain"].append(physics_steps / plain_loop(envs, plans, repeat))
            start = time.perf_counter()
            population.rollout(plans, action_repeat=repeat)
            samples["batched"].append(physics_steps / (time.perf_counter() - start))
            samples["raw"].append(physics_steps / raw_mj_step(envs, plans, repeat))
    finally:
        population.close()
        for env in envs:
            env.close()
    median = {k: statistics.median(v) for k, v in samples.items()}
    vs_plain = [b / p for b, p in zip(samples["batched"], samples["plain"])]
    vs_limit = [b / (r * args.threads) for b, r in zip(samples["batched"], samples["raw"])]
    print(
        f"{args.env}: {len(envs)} envs x {args.plans} plans x {horizon * repeat} env steps x "
        f"{frame_skip} physics steps = {physics_steps} physics steps, {args.threads} threads, "
        f"median of {args.repeats}"
    )
    print(f"{'loop':<48}{'physics steps/s':>16}{'spread':>22}")
    for key, name in (
        ("plain", "plain loop (gym.make envs, one by one)"),
        ("batched", f"Population.rollout (mujoco.rollout, {args.threads} threads)"),
        ("raw", "raw mj_step, one thread"),
    ):
        lo, hi = min(samples[key]), max(samples[key])
        print(f"{name:<48}{median[key]:>16.0f}{f'{lo:.0f}-{hi:.0f}':>22}")
    print(f"{'raw mj_step x threads (the limit)':<48}{median['raw'] * args.threads:>16.0f}")
    print(
        f"batched / plain loop: {statistics.median(vs_plain):.2f}x "
        f"(spread {min(vs_plain):.2f}-{max(vs_plain):.2f})"
    )
    print(
        f"batched / (raw x threads): {statistics.median(vs_limit):.2f} "
        f"(spread {min(vs_limit):.2f}-{max(vs_limit):.2f})"
    )
    if args.out:
        write_json_atomic(
            args.out,
            {
                "env_id": args.env,
                "threads": args.threads,
                "physics_steps": physics_steps,
                "samples_physics_steps_per_s": samples,
                "batched_vs_plain": vs_plain,
                "batched_vs_raw_times_threads": vs_limit,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
