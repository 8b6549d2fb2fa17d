"""Discover a mass-revealing experiment on each MuJoCo walker, for several seeds, and tabulate it.

For every env and seed: ``discover`` with the env's defaults (the paper's MuJoCo code: 10 random
plans, one iteration; the Ant's experiment is shorter), then the accuracy of the best threshold on
``mass_scale`` at reproducing the bits (each side holding >= 25 % of the envs), and the wall time.
``--sampled N`` uses N masses drawn from [0.5, 1.5] with the seed instead of the 10-env grid.

Usage::

    python examples/discover_walkers.py --seeds 0 1 2 [--sampled 10]
"""

from __future__ import annotations

import argparse
import time

from cc_agents import discover, factor_alignment
from cc_envs import make_population

WALKERS = ("CausalHopper-v0", "CausalHalfCheetah-v0", "CausalWalker2d-v0", "CausalAnt-v0")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=list(WALKERS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--sampled", type=int, default=None, help="sample this many masses per seed")
    args = parser.parse_args()
    print("| env | seed | mass alignment | split sizes | experiment | wall time |")
    print("| --- | ---: | ---: | --- | --- | ---: |")
    for env_id in args.envs:
        for seed in args.seeds:
            population = make_population(env_id, num_envs=args.sampled, seed=seed)
            start = time.perf_counter()
            tree = discover(population, seed=seed, progress=False)
            seconds = time.perf_counter() - start
            population.close()
            bits = tree.root.bits
            alignment = factor_alignment(bits, tree.factors, min_side_fraction=0.25)["mass_scale"]
            settings = tree.settings
            experiment = (
                f"{settings['horizon']} x {settings['action_repeat']} steps, "
                f"{settings['num_plans']} plans x {settings['iterations']}"
            )
            sizes = f"{int((bits == 0).sum())}/{int((bits == 1).sum())}"
            row = [env_id, str(seed), f"{alignment:.2f}", sizes, experiment, f"{seconds:.1f} s"]
            print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
