"""The rollout engine's backends on one population: an executor against the batched default path.

The same work in every backend: ``--plans`` random plans (the env's experiment horizon and action
repeat) in every sub-env, each from the common start state, observations returned.

- ``default``: ``make_population(env, workers=W)`` -- for MuJoCo walkers the ``"batched"``
  backend, one ``mujoco.rollout`` call in W C threads; for block envs a pool of W processes;
- ``thread pool``: ``executor=ThreadPoolExecutor(W)``, the batched path sharded into W tasks;
- ``process pool``: ``executor=ProcessPoolExecutor(W)`` made by the caller (spawn), W tasks.

Every backend is warmed up first (envs built in its workers), then timed ``--repeats`` times in
turn; reports env steps/s (medians, with the spread) and each executor's speed as a fraction of the
default path's, measured in the same run. Results are checked bit-identical.

Usage::

    python benchmarks/bench_rollout_engine.py [--env CausalHopper-v0] [--envs 60] [--plans 30]
                                              [--repeats 5] [--workers N] [--quick] [--out x.json]

``--quick`` is a smoke run of a few seconds (2 envs, 2 plans, 2 repeats), the same backends and
output; its figures mean nothing.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import time
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import Population, make_population

# --quick: sizes that run the same backends in seconds (2 repeats, so that the spread has two ends).
QUICK = {"envs": 2, "plans": 2, "repeats": 2}


def timed(population: Population, plans: np.ndarray, repeat: int) -> tuple[float, np.ndarray]:
    start = time.perf_counter()
    observations = population.rollout(plans, action_repeat=repeat).observations
    return time.perf_counter() - start, observations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalHopper-v0")
    parser.add_argument("--envs", type=int, default=60, help="sub-envs, sampled from the training space")
    parser.add_argument("--plans", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parse_with_quick(parser, QUICK)

    w = args.workers
    executors: dict[str, Executor] = {
        "thread pool": ThreadPoolExecutor(w),
        "process pool": ProcessPoolExecutor(w, mp_context=multiprocessing.get_context("spawn")),
    }
    populations = {"default": make_population(args.env, num_envs=args.envs, seed=args.seed, workers=w)}
    for name, executor in executors.items():
        populations[name] = make_population(
            args.env, num_envs=args.envs, seed=args.seed, workers=w, executor=executor
        )
    default = populations["default"]
    defaults = default.experiment_defaults
    act_dim = default.single_action_space.shape[0]
    plans = np.random.default_rng(args.seed).uniform(-1.0, 1.0, size=(args.plans, defaults.horizon, act_dim))
    repeat = defaults.action_repeat
    env_steps = args.envs * args.plans * defaults.horizon * repeat
    samples: dict[str, list[float]] = {name: [] for name in populations}
    try:
        reference = {name: timed(p, plans, repeat)[1] for name, p in populations.items()}  # warm-up
        for name, observations in reference.items():
            if not np.array_equal(observations, reference["default"]):
                raise SystemExit(f"{name}: observations differ from the default path")
        for _ in range(args.repeats):
            for name, population in populations.items():
                samples[name].append(env_steps / timed(population, plans, repeat)[0])
    finally:
        for population in populations.values():
            population.close()
        for executor in executors.values():
            executor.shutdown()
    print(
        f"{args.env}: {args.envs} envs x {args.plans} plans x {defaults.horizon * repeat} env steps "
        f"= {env_steps} env steps, {w} workers, median of {args.repeats}; default backend: "
        f"{default.engine.backend}"
    )
    print(f"{'backend':<16}{'env steps/s':>14}{'spread':>22}{'vs default':>12}")
    ratios = {}
    for name, values in samples.items():
        ratios[name] = [v / d for v, d in zip(values, samples["default"])]
        spread = f"{min(values):.0f}-{max(values):.0f}"
        print(
            f"{name:<16}{statistics.median(values):>14.0f}{spread:>22}{statistics.median(ratios[name]):>12.2f}"
        )
    if args.out:
        write_json_atomic(
            args.out,
            {
                "env_id": args.env,
                "workers": w,
                "env_steps": env_steps,
                "samples": samples,
                "ratios": ratios,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
