"""Discover the paper's Mass experiment from Python: which open-loop plan tells light from heavy?

Builds the paper's population (5 blocks of 0.1-0.5 kg), runs the CEM planner with the
causal-curiosity score as its only reward, and prints each env's bit. Run:
``python examples/discover_mass.py``.
"""

from __future__ import annotations

from cc_agents import discover, factor_alignment
from cc_envs import make_population


def main(seed: int = 0) -> None:
    population = make_population("CausalMass-v0")  # the paper's grid: 5 masses
    try:
        tree = discover(population, levels=1, seed=seed)  # horizon 6 x 33 steps, 30 plans, 10 iterations
    finally:
        population.close()
    for factors, code in zip(tree.factors, tree.codes):
        print(f"mass {factors['mass']:.1f} kg -> bit {code[0]}")
    alignment = factor_alignment(tree.codes[:, 0], tree.factors)
    print(f"score {tree.root.score:.4g}; alignment with each factor: {alignment}")
    tree.save("runs/example_mass/tree.json")


if __name__ == "__main__":
    main()
