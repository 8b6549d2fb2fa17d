"""The paper's headline experiment: a 3-level experiment tree on ShapeSizeMass (60 blocks).

Each level should isolate one causal factor (mass by lifting, shape by rolling, size). Prints the
codes, the per-node alignment with every factor and the disentanglement summary, and writes the
tree, report, plots and GIFs to ``runs/shape_size_mass``. Run:
``python examples/discover_shape_size_mass.py`` (12.7-14.2 min per tree on a 2-core machine;
docs/results.md).
"""

from __future__ import annotations

import time
from pathlib import Path

from cc_agents import discover
from cc_agents.report import write_outputs
from cc_envs import make_population


def main(seed: int = 0, levels: int = 3) -> None:
    population = make_population("CausalShapeSizeMass-v0")  # the paper's grid: 5 x 6 x 2 = 60 envs
    start = time.perf_counter()
    try:
        tree = discover(population, levels=levels, seed=seed)
        report = write_outputs(tree, population, Path("runs/shape_size_mass"), time.perf_counter() - start)
    finally:
        population.close()
    print(report["table"])


if __name__ == "__main__":
    main()
