"""The paper's observation-coordinate ablation (seed section 4.1): curiosity on one block coordinate.

For each coordinate (``block_position:x``, ``:y``, ``:z``) discovers one experiment and reports the
factor it isolates and what the experiment does to the block: per env, the final displacement in x
and y and the largest rise in z (m). In the paper, x alone gave a push along x and z alone a lift.

Usage::

    python experiments/coordinate_ablation.py [--env CausalMass-v0] [--seed 0] [--workers 1]
"""

from __future__ import annotations

import argparse

from cc_agents import discover
from cc_agents.report import format_factors, node_report
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalMass-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    population = make_population(args.env, workers=args.workers)
    try:
        for coordinate in "xyz":
            feature = f"block_position:{coordinate}"
            tree = discover(
                population, seed=args.seed, curiosity=CausalCuriosity(features=(feature,)), progress=False
            )
            root = tree.root
            node = node_report(tree)[0]
            alignment = node["alignment"]
            print(f"\n{feature}: isolates {node['isolates']} (alignment {alignment}), score {root.score:.4g}")
            position = population.rollout(root.plan, root.action_repeat).features("block_position")[0]
            moved = position - position[:, :1]
            for factors, bit, d in zip(population.factors, root.bits, moved):
                print(
                    f"  {format_factors(factors):<28} bit {bit}  final dx {d[-1, 0]:+.3f}  "
                    f"dy {d[-1, 1]:+.3f}  max z rise {d[:, 2].max():.3f}"
                )
    finally:
        population.close()


if __name__ == "__main__":
    main()
