"""Does an experiment that isolates mass exist for each level-2 node of ShapeSizeMass? An oracle.

A diagnostic, not a method: it runs the same CEM as ``discover`` (6 actions x 33 steps, 30 plans,
10 iterations) on one level-2 node type of the ShapeSizeMass grid (one shape, three sizes, five
masses: 15 envs), but its objective *uses the ground truth*: the mass alignment of the split the
curiosity's own clustering makes of the plan's trajectories (best threshold, 25 % a side), plus
0.01 x that split's silhouette to break ties. If even this objective finds no plan whose split
isolates mass, the experiment does not exist in this action space; if it does, the curiosity's
objective is what misses it.

Usage::

    python experiments/oracle_split.py [--seed 0] [--nodes cube:small cube:big sphere:small sphere:big]
        [--simulator mujoco]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cc_agents.cem import CEM
from cc_agents.cli_flags import add_simulator_flag, simulator_kwargs
from cc_agents.metrics import threshold_alignment
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity
from cc_envs.curiosity.scores import silhouette_score

SIZES = {"small": (0.05, 0.06, 0.07), "big": (0.08, 0.09, 0.1)}
MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)


def oracle(
    shape: str, sizes: tuple[float, ...], seed: int, workers: int | None, simulator: str | None = None
) -> dict:
    """Run the oracle CEM on one node type; returns its best split and what the blocks did."""
    factors = [{"mass": m, "size": s, "shape": shape} for s in sizes for m in MASSES]
    population = make_population(
        "CausalShapeSizeMass-v0", factors=factors, workers=workers, **simulator_kwargs(simulator)
    )
    curiosity = CausalCuriosity()
    masses = [f["mass"] for f in factors]
    space = population.single_action_space
    cem = CEM(
        action_dim=space.shape[0],
        horizon=6,
        num_plans=30,
        elite_fraction=0.1,
        iterations=10,
        low=space.low,
        high=space.high,
        seed=np.random.default_rng(seed),
    )
    best: dict = {"value": -np.inf}

    def objective(plans: np.ndarray) -> np.ndarray:
        x = population.rollout(plans, 33).features("block_position")
        values = []
        for p in range(len(plans)):
            outcome = curiosity.evaluate(x[p])
            alignment = threshold_alignment(masses, outcome.labels, 0.25)
            silhouette = silhouette_score(outcome.distances, outcome.labels, 4)
            values.append(alignment + 0.01 * silhouette)
            if values[-1] > best["value"]:
                travel = np.linalg.norm(x[p, :, -1] - x[p, :, 0], axis=-1)
                best.update(value=values[-1], alignment=alignment, silhouette=silhouette)
                best.update(bits=outcome.labels, travel=travel)
        return np.array(values)

    start = time.perf_counter()
    result = cem.optimize(objective)
    population.close()
    first = next(i for i, h in enumerate(result.history) if h["best_so_far"] >= best["value"])
    return {**best, "factors": factors, "seconds": time.perf_counter() - start, "found_at_iteration": first}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None)
    nodes = ["cube:small", "cube:big", "sphere:small", "sphere:big"]
    parser.add_argument("--nodes", nargs="+", default=nodes, help="shape:size")
    add_simulator_flag(parser)
    args = parser.parse_args()
    print("| node | mass alignment | silhouette | found at iteration | bits per size, mass 0.1-0.5 |")
    print("|---|---|---|---|---|")
    for spec in args.nodes:
        shape, size = spec.split(":")
        r = oracle(shape, SIZES[size], args.seed, args.workers, args.simulator)
        rows = " / ".join(
            "".join(str(b) for f, b in zip(r["factors"], r["bits"]) if f["size"] == s) for s in SIZES[size]
        )
        print(
            f"| {size} {shape}s | {r['alignment']:.2f} | {r['silhouette']:.2f} | {r['found_at_iteration']} "
            f"| {rows} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
