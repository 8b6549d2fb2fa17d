"""End to end: one level of discovery with the paper's settings, its time split by stage.

Runs ``discover(levels=1)`` on the paper's grid (default ShapeSizeMass: 60 envs, 6 actions x 33
steps of 4 ms, CEM 30 plans x 10 iterations) and times each stage by wrapping the functions the
pipeline calls: simulation (``Population.rollout`` and ``Population.rollout_features``), distances
(``pairwise_distances``), clustering (``two_medoids``), scoring (``score_split``); planner
overhead is the rest.

Usage::

    python benchmarks/bench_discovery_level.py [--env CausalShapeSizeMass-v0] [--seed 0] [--envs N]
                                               [--num-plans N] [--iterations N] [--quick] [--out x.json]

``--envs`` samples envs from the training space instead of the grid; ``--num-plans`` and
``--iterations`` replace the env's CEM budget. ``--quick`` is a smoke run of a few seconds (4
envs, 2 plans, 1 iteration), the same pipeline and output; its figures mean nothing.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict

import cc_envs.curiosity.curiosity as curiosity_module
from cc_agents import discover
from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population

# --quick: sizes that run the same pipeline in seconds (4 envs: a 2-medoids split of two and two).
QUICK = {"envs": 4, "num_plans": 2, "iterations": 1}
STAGES = ("simulation", "distances", "clustering", "scoring", "planner and overhead")

SECONDS: dict[str, float] = defaultdict(float)
CALLS: dict[str, int] = defaultdict(int)


def timed(stage: str, fn):
    """``fn`` wrapped so that its wall time adds to ``SECONDS[stage]``."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            SECONDS[stage] += time.perf_counter() - start
            CALLS[stage] += 1

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalShapeSizeMass-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--envs", type=int, default=None, help="sample this many envs (default: the paper's grid)"
    )
    parser.add_argument(
        "--num-plans", type=int, default=None, help="CEM plans per iteration (default: the env's)"
    )
    parser.add_argument("--iterations", type=int, default=None, help="CEM iterations (default: the env's)")
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parse_with_quick(parser, QUICK)
    # The CEM budget the command line gives; discover takes the env's experiment defaults for the rest.
    budget = {"num_plans": args.num_plans, "iterations": args.iterations}
    budget = {k: v for k, v in budget.items() if v is not None}

    for name, stage in (
        ("pairwise_distances", "distances"),
        ("two_medoids", "clustering"),
        ("score_split", "scoring"),
    ):
        setattr(curiosity_module, name, timed(stage, getattr(curiosity_module, name)))
    population = make_population(args.env, num_envs=args.envs, seed=args.seed, workers=args.workers)
    # Discovery simulates through rollout_features (only the features come back from the
    # workers); rollout is timed too, so that neither path can drop out of the simulation stage.
    population.rollout = timed("simulation", population.rollout)
    population.rollout_features = timed("simulation", population.rollout_features)
    start = time.perf_counter()
    try:
        tree = discover(population, levels=1, seed=args.seed, progress=False, **budget)
    finally:
        population.close()
    total = time.perf_counter() - start
    SECONDS["planner and overhead"] = total - sum(SECONDS.values())
    plans = tree.settings["num_plans"] * tree.settings["iterations"]
    print(
        f"{args.env}: one level, {population.num_envs} envs, {plans} plans of "
        f"{tree.settings['horizon']} x {tree.settings['action_repeat']} steps, seed {args.seed}"
    )
    print(f"{'stage':<24}{'seconds':>10}{'share':>8}")
    for stage in STAGES:
        print(f"{stage:<24}{SECONDS[stage]:>10.1f}{100 * SECONDS[stage] / total:>7.1f}%")
    print(f"{'total':<24}{total:>10.1f}")
    scoring = SECONDS["distances"] + SECONDS["clustering"] + SECONDS["scoring"]
    print(f"scoring per plan: {1e3 * scoring / plans:.1f} ms; score {tree.root.score:.4g}")
    if args.out:
        write_json_atomic(
            args.out,
            {
                "env_id": args.env,
                "seed": args.seed,
                "total_s": total,
                "seconds": dict(SECONDS),
                "calls": dict(CALLS),
                "plans": plans,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
