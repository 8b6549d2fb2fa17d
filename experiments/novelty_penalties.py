"""What the novelty term charges the ideal splits of a tree's deepest nodes: a diagnostic.

For every node at ``--level`` of a saved ShapeSizeMass tree (``results_tables.py --trees`` or
``discover --out``), reruns each ancestor's experiment on the node's envs and prints how much that
ancestor already "shows" two ground-truth labellings of the node: mass (>= 0.25 kg) and the middle
size against the other two. All three novelty measures are printed: ``silhouette`` (the labelling's
silhouette on the ancestor's distances), ``neighbours`` (2 x balanced k-NN agreement - 1) and
``dependence`` (the correlation ratio with the k-neighbourhoods); with
``novelty_reference="ancestors"`` the novelty term subtracts the largest over the ancestors from
the split's own silhouette (the default reference, the population at rest, is not an ancestor).

Usage::

    python experiments/novelty_penalties.py runs/ssm/tree.json [--level 2]
"""

from __future__ import annotations

import argparse

import numpy as np

from cc_agents import ExperimentTree
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity
from cc_envs.curiosity.scores import neighbour_agreement, neighbourhood_dependence, silhouette_score


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("tree")
    parser.add_argument("--level", type=int, default=2)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    tree = ExperimentTree.load(args.tree)
    population = make_population(tree.env_id, factors=tree.factors, workers=args.workers)
    curiosity = CausalCuriosity(**tree.curiosity)
    columns = ["node", "ancestor", "labels", "silhouette", "neighbours", "dependence", "block travel (m)"]
    print("| " + " | ".join(columns) + " |")
    print("|---|---|---|---|---|---|---|")
    for path, node in sorted(tree.nodes.items()):
        if node.level != args.level:
            continue
        members = [tree.factors[i] for i in node.env_indices]
        sizes = sorted({f["size"] for f in members})
        labels = {
            "mass >= 0.25": np.array([int(f["mass"] >= 0.25) for f in members]),
            "middle size": np.array([int(f["size"] == sizes[len(sizes) // 2]) for f in members]),
        }
        name = f"{path} ({', '.join(sorted({str(f.get('shape', '')) for f in members}))})"
        k = curiosity.min_size(len(members))
        for depth in range(node.level):
            ancestor = tree.nodes[path[:depth]]
            run = population.rollout(ancestor.plan, ancestor.action_repeat, indices=node.env_indices)
            x = run.features(ancestor.features)[0]
            d = curiosity.evaluate(x).distances
            travel = np.linalg.norm(x[:, -1] - x[:, 0], axis=-1)
            for label, bits in labels.items():
                sil = silhouette_score(d, bits, 1)
                nb = 2 * neighbour_agreement(d, bits, k) - 1
                dep = neighbourhood_dependence(d, bits, k)
                print(
                    f"| {name} | {path[:depth] or 'root'} | {label} | {sil:.2f} | {nb:.2f} | {dep:.2f} "
                    f"| {travel.min():.3f}-{travel.max():.3f} |"
                )
    population.close()


if __name__ == "__main__":
    main()
