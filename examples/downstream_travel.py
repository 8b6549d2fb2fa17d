"""Downstream planning: fine-tune the experiment discovered on Mass for Travel, against CEM from scratch.

Discovers the Mass experiment (``CausalMass-v0`` at the Travel task's fingertip friction), then
runs the Curious planner (starting from that plan) and Vanilla CEM (from scratch) with the same
budget on ``CausalTravel-v0`` over the 5 training masses, the same goal for both, and prints their
reward per trajectory after every iteration. ``--iterations`` and ``--plans`` shrink the budget.

Usage::

    python examples/downstream_travel.py [--seed 0] [--iterations 4] [--plans 12]
"""

from __future__ import annotations

import argparse

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents.downstream import plan_task
from cc_agents.downstream.run import curious_tree
from cc_envs import make_population


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--plans", type=int, default=12)
    args = parser.parse_args()
    tree = curious_tree(args.seed)  # the paper's pre-training: causal curiosity alone
    population = make_population("CausalTravel-v0", goal_seed=args.seed)
    try:
        budget = {"iterations": args.iterations, "num_plans": args.plans}
        curious = plan_task(population, "curious", args.seed, start_plan=tree.root.plan, **budget)
        vanilla = plan_task(population, "vanilla", args.seed, **budget)
    finally:
        population.close()
    print(f"discovered plan alone: reward per trajectory {curious.start_reward:.3f}")
    print(f"{'timesteps':>10} {'curious':>9} {'vanilla':>9}")
    for c, v in zip(curious.curve, vanilla.curve):
        print(f"{c['timesteps']:>10,} {c['reward_best_so_far']:>9.3f} {v['reward_best_so_far']:>9.3f}")


if __name__ == "__main__":
    main()
