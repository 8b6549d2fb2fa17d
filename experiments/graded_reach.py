"""What the Hopper campaign's ``causal_graded`` policies saw: the graded codes of the training masses
against those of the extrapolation masses, seed by seed, beside each seed's share of the Oracle's edge.

For every seed of the ``hopper`` campaign's ``causal_graded`` runs (``experiments/records/
transfer_hopper.json``), the tree of that seed (``runs/campaign/hopper/trees/tree_<S>.json`` where it is
kept, else rediscovered with the seed, which must give the record's bits) codes the setup's training,
interpolation and extrapolation masses (:func:`cc_agents.infer_population` with ``graded=True``).
Per seed the table gives the last level's graded value (the code's finest part) at the heaviest
training mass (1.0) and at each extrapolation mass (1.2-1.5), whether those grow past the training
range (every extrapolation value above the training maximum, increasing in the mass), and the seed's
paired share of the Oracle's edge, (causal_graded - generalist) / (oracle - generalist), on
extrapolation.

Usage::

    python experiments/graded_reach.py [--runs runs/campaign] [--doc]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from results_tables import replace_block
from scipy.stats import spearmanr

from cc_agents import ExperimentTree, infer_population
from cc_agents.transfer import get_setup
from cc_agents.transfer.run import setup_tree
from cc_envs import make_population

RECORDS = Path("experiments/records/transfer_hopper.json")
DOC = Path("docs/method.md")
BLOCK = "graded_reach"


def _by_agent(records: list[dict[str, Any]]) -> dict[str, dict[int, dict[str, Any]]]:
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for record in records:
        config = record["config"]
        if config.get("adapt_from"):
            continue
        label = config["agent"] + (f"_{config.get('code', 'binary')}" if config["agent"] == "causal" else "")
        out.setdefault(label, {})[int(config["seed"])] = record
    return out


def _tree(seed: int, runs: Path) -> ExperimentTree:
    path = runs / "hopper" / "trees" / f"tree_{seed}.json"
    if path.is_file():
        return ExperimentTree.load(path)
    return setup_tree(get_setup("hopper"), seed, progress=False)


def _codes(tree: ExperimentTree, masses: list[float], graded: bool) -> np.ndarray:
    population = make_population(tree.env_id, factors=[{"mass_scale": m} for m in masses])
    try:
        return infer_population(population, tree, graded=graded)
    finally:
        population.close()


def _seed_row(record: dict[str, Any], tree: ExperimentTree, train: list[float], extra: list[float]) -> dict:
    """One seed: its codes of the training and extrapolation masses and how far the graded value goes."""
    masses = train + extra
    bits = _codes(tree, masses, graded=False)
    graded = _codes(tree, masses, graded=True)[:, -1]
    recorded = record["codes"]
    same = all(
        bits[i].tolist() == recorded["train" if i < len(train) else "extrapolation"][f"mass_scale={m}"]
        for i, m in enumerate(masses)
    )
    n = len(train)
    g_train, g_extra = graded[:n], graded[n:]
    # The training masses coded by the same last-level node as the extrapolation masses (the same bits
    # above it): the graded value's direction and training range in that node; the heavy cluster is
    # the training masses with every bit of the heaviest's.
    node = [i for i in range(n) if (bits[i, :-1] == bits[n, :-1]).all()]
    cluster = [i for i in node if (bits[i] == bits[n - 1]).all()]
    g_node, g_cluster = g_train[node], g_train[cluster]
    direction = np.sign(g_node[-1] - g_node[0]) if len(node) > 1 else np.sign(g_node[-1])
    past = direction * g_extra > (direction * g_node).max()
    return {
        "same": same,
        "g_train": (g_train[0], g_train[-1]),
        "g_extra": g_extra,
        "grows": bool(np.all(past) and np.all(direction * np.diff(g_extra) > 0)),
        "reach": float(direction * (g_extra[-1] - g_node[-1]) / np.ptp(g_node)),
        "cluster_reach": float(direction * (g_extra[-1] - g_cluster[-1]) / np.ptp(g_cluster)),
    }


def tabulate(records: list[dict[str, Any]], runs: Path) -> str:
    """The per-seed table and its summary line."""
    setup = get_setup("hopper")
    train = sorted(float(f["mass_scale"]) for f in setup.train)
    extra = sorted(float(f["mass_scale"]) for f in setup.test["extrapolation"])
    agents = _by_agent(records)
    masses = ", ".join(f"{m:g}" for m in extra)
    rows = [
        f"| seed | bits as recorded | g at {train[0]:g}, {train[-1]:g} | g at {masses} | "
        f"grows past the training range | reach at {extra[-1]:g}: node, heavy cluster | "
        "extrapolation return: causal_graded, generalist, oracle | share of the Oracle's edge |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seeds = []
    for seed, record in sorted(agents["causal_graded"].items()):
        row = _seed_row(record, _tree(seed, runs), train, extra)
        returns = [
            by[seed]["zero_shot"]["extrapolation"]["mean_return"]
            for by in (agents["causal_graded"], agents["generalist"], agents["oracle"])
        ]
        row["share"] = (returns[0] - returns[1]) / (returns[2] - returns[1])
        seeds.append(row)
        rows.append(
            f"| {seed} | {'yes' if row['same'] else 'no'} | "
            + ", ".join(f"{g:.2f}" for g in row["g_train"])
            + " | "
            + ", ".join(f"{g:.2f}" for g in row["g_extra"])
            + f" | {'yes' if row['grows'] else 'no'} | {row['reach']:.2f}, {row['cluster_reach']:.1f} | "
            + ", ".join(f"{r:.0f}" for r in returns)
            + f" | {row['share']:.2f} |"
        )
    shares = np.array([r["share"] for r in seeds])
    grows = np.array([r["grows"] for r in seeds])
    rho = spearmanr([r["reach"] for r in seeds], shares).statistic
    rho_cluster = spearmanr([r["cluster_reach"] for r in seeds], shares).statistic
    oracle_reach = (extra[-1] - train[-1]) / (train[-1] - train[0])
    summary = (
        "\nMean share where the last level's graded value grows past the training range: "
        f"{shares[grows].mean():.2f} ({grows.sum()} seeds); where it does not: "
        + (f"{shares[~grows].mean():.2f} ({(~grows).sum()} seeds)." if (~grows).any() else "none.")
        + f" Spearman of reach against share over the {len(seeds)} seeds: node {rho:.2f}, heavy cluster"
        f" {rho_cluster:.2f}. (The Oracle's input reaches {oracle_reach:.2f} at {extra[-1]:g}: its distance"
        " past the heaviest training mass over the training range's width; a seed's reach is the same"
        " ratio for its graded value within the node that codes the heavy masses, or within the"
        " training masses that share 1.0's bits.)"
    )
    return "\n".join(rows) + "\n" + summary + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=Path, default=Path("runs/campaign"))
    parser.add_argument("--records", type=Path, default=RECORDS)
    parser.add_argument("--doc", action="store_true", help=f"write the table into {DOC}")
    args = parser.parse_args()
    text = tabulate(json.loads(args.records.read_text())["runs"], args.runs)
    print(text)
    if args.doc:
        replace_block(DOC, BLOCK, text)


if __name__ == "__main__":
    main()
