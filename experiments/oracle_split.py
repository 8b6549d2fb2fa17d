"""Does an experiment that isolates mass exist for each level-2 node of ShapeSizeMass (or each
level-1 node of StackingTower)? An oracle.

A diagnostic, not a method: it runs the same CEM as ``discover`` (6 actions x 33 steps, 30 plans,
10 iterations) on one level-2 node type of the ShapeSizeMass grid (one shape, three sizes, five
masses: 15 envs), but its objective *uses the ground truth*: the mass alignment of the split the
curiosity's own clustering makes of the plan's trajectories (best threshold, 25 % a side), plus
0.01 x that split's silhouette to break ties. If even this objective finds no plan whose split
isolates mass, the experiment does not exist in this action space; if it does, the curiosity's
objective is what misses it.

``--tower``: the same on ``CausalStackingTower-v0``'s level-1 node types (the 9 training pairs whose
block 0, or block 1, is the lighter; the tree's experiment shape: 6 actions x 3 env steps of 40 ms,
both blocks' positions), the objective the better of the split's ``light_mass`` and ``heavy_mass``
alignments (either sorts the node by one mass).

Usage::

    python experiments/oracle_split.py [--seed 0] [--nodes cube:small cube:big sphere:small sphere:big]
        [--simulator mujoco]
    python experiments/oracle_split.py --tower [--simulator mujoco]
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
from cc_envs.manipulation.stacking_task import RELATIONS, SPLITS

SIZES = {"small": (0.05, 0.06, 0.07), "big": (0.08, 0.09, 0.1)}
MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)


def oracle(
    shape: str, sizes: tuple[float, ...], seed: int, workers: int | None, simulator: str | None = None
) -> dict:
    """Run the oracle CEM on one ShapeSizeMass node type; returns its best split and what the blocks did."""
    factors = [{"mass": m, "size": s, "shape": shape} for s in sizes for m in MASSES]
    masses = {"mass": [f["mass"] for f in factors]}
    return search("CausalShapeSizeMass-v0", factors, masses, ["block_position"], 33, seed, workers, simulator)


def tower_oracle(light_block: int, seed: int, workers: int | None, simulator: str | None = None) -> dict:
    """The oracle CEM on the tower's level-1 node whose block ``light_block`` is the lighter."""
    factors = [dict(f) for f in SPLITS["train"] if RELATIONS["heavier_block"](f) != light_block]
    targets = {name: [RELATIONS[name](f) for f in factors] for name in ("light_mass", "heavy_mass")}
    features = ["block0_position", "block1_position"]
    return search("CausalStackingTower-v0", factors, targets, features, 3, seed, workers, simulator)


def tower_pushes(seed: int, workers: int | None, simulator: str | None = None, plans: int = 30) -> dict:
    """How far random plans of the tree's shape move the light block 0 of each training pair
    (block 0 light), by light mass: the mean travel (m) and its spread over the plans."""
    factors = [dict(f) for f in SPLITS["train"] if RELATIONS["heavier_block"](f) == 1]
    population = make_population(
        "CausalStackingTower-v0", factors=factors, workers=workers, **simulator_kwargs(simulator)
    )
    space = population.single_action_space
    actions = np.random.default_rng(seed).uniform(space.low, space.high, size=(plans, 6, space.shape[0]))
    try:
        x = population.rollout(actions, 3).features("block0_position")
    finally:
        population.close()
    travel = np.linalg.norm(x[:, :, -1, :2] - x[:, :, 0, :2], axis=-1)  # (plans, envs)
    out = {}
    for mass in sorted({f["block0_mass"] for f in factors}):
        columns = [i for i, f in enumerate(factors) if f["block0_mass"] == mass]
        per_plan = travel[:, columns].mean(axis=1)
        out[mass] = (float(per_plan.mean()), float(per_plan.std()))
    return out


def search(
    env_id: str,
    factors: list[dict],
    targets: dict[str, list[float]],
    features: list[str],
    action_repeat: int,
    seed: int,
    workers: int | None,
    simulator: str | None,
) -> dict:
    """The oracle CEM on ``factors``: the objective is the best alignment of the curiosity's split
    with one of ``targets`` (name -> value per env), plus 0.01 x its silhouette."""
    population = make_population(env_id, factors=factors, workers=workers, **simulator_kwargs(simulator))
    curiosity = CausalCuriosity()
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
        x = population.rollout(plans, action_repeat).features(features)
        values = []
        for p in range(len(plans)):
            outcome = curiosity.evaluate(x[p])
            alignments = {n: threshold_alignment(v, outcome.labels, 0.25) for n, v in targets.items()}
            silhouette = silhouette_score(outcome.distances, outcome.labels, 4)
            values.append(max(alignments.values()) + 0.01 * silhouette)
            if values[-1] > best["value"]:
                travel = np.linalg.norm(x[p, :, -1, :3] - x[p, :, 0, :3], axis=-1)
                best.update(value=values[-1], alignments=alignments, silhouette=silhouette)
                best.update(alignment=max(alignments.values()), bits=outcome.labels, travel=travel)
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
    parser.add_argument("--tower", action="store_true", help="the tower's level-1 node types instead")
    add_simulator_flag(parser)
    args = parser.parse_args()
    if args.tower:
        print(
            "| node | light_mass alignment | heavy_mass alignment | silhouette | found at iteration | bits |"
        )
        print("|---|---|---|---|---|---|")
        for block in (0, 1):
            r = tower_oracle(block, args.seed, args.workers, args.simulator)
            order = sorted(
                range(len(r["factors"])),
                key=lambda i: (r["factors"][i]["block0_mass"], r["factors"][i]["block1_mass"]),
            )
            bits = "".join(str(r["bits"][i]) for i in order)
            a = r["alignments"]
            print(
                f"| block {block} light | {a['light_mass']:.2f} | {a['heavy_mass']:.2f} | "
                f"{r['silhouette']:.2f} | {r['found_at_iteration']} | {bits} |",
                flush=True,
            )
        pushes = tower_pushes(args.seed, args.workers, args.simulator)
        print("\nRandom plans of that shape, light block 0's travel (cm, mean ± s.d. over 30 plans):")
        print(", ".join(f"{m:g} kg: {100 * a:.2f} ± {100 * b:.2f}" for m, (a, b) in pushes.items()))
        return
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
