"""StackingTower: which block is heavy? Discover it, then code unseen mass pairs with ``infer``.

Discovers a 2-level tree on the 18 pairs of ``CausalStackingTower-v0`` (or loads saved trees), then
makes each of the 8 unseen pairs with ``gym.make`` and codes it. The root bit of an unseen pair is
right if it is the bit the tree gave the training pairs whose heavier block is the same one.

Usage::

    python examples/stacking_tower.py                      # discover seed 0 (a few minutes)
    python examples/stacking_tower.py runs/tower/tree_*.json
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents import ExperimentTree, discover, infer
from cc_agents.report import node_report
from cc_envs import make_population
from cc_envs.manipulation import stacking_task as st

ENV_ID = "CausalStackingTower-v0"


def root_side(tree: ExperimentTree) -> dict[int, int]:
    """Heavier block (0 or 1) -> the root bit of the training pairs with it (the majority)."""
    heavier = np.array([st.heavier_block(f) for f in tree.factors])
    return {h: int(round(np.mean(tree.root.bits[heavier == h]))) for h in (0, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trees", nargs="*", help="saved trees (default: discover one, seed 0)")
    args = parser.parse_args()
    if args.trees:
        trees = [ExperimentTree.load(path) for path in args.trees]
    else:
        population = make_population(ENV_ID)
        try:
            trees = [discover(population, levels=2, seed=0)]
        finally:
            population.close()
    right = total = 0
    for tree in trees:
        nodes = node_report(tree, st.RELATIONS)
        print(
            f"seed {tree.seed}: "
            + "; ".join(f"{n['path'] or 'root'} isolates {n['isolates']}" for n in nodes)
        )
        side = root_side(tree)
        for pair in st.SPLITS["unseen_pairs"]:
            code = infer(gym.make(ENV_ID, factors=pair), tree)
            ok = int(code[0]) == side[st.heavier_block(pair)]
            right, total = right + ok, total + 1
            masses = f"block0 {pair['block0_mass']:.2f} kg, block1 {pair['block1_mass']:.2f} kg"
            print(f"  {masses}: code {code.tolist()}, root bit {'right' if ok else 'WRONG'}")
    print(f"unseen pairs: {right} of {total} root bits on the side of their heavier block")


if __name__ == "__main__":
    main()
