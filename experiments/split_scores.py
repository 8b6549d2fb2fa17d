"""Which split does each score prefer? Scores compared on the same random experiments of a node.

Discovery's CEM maximises a score; if the best-scoring plans of a node split along an interaction
cell (the light cubes only) rather than one factor, no budget will fix it. This script rolls a
fixed set of random plans (the CEM's first iteration: uniform over the action bounds) out once on
nodes of the *tuned* part of the population family (``cc_agents.discovery.family``) where
discovery failed, caches the features (``--cache``, one file per node), and for every score ranks
the plans: the alignment of each score's top plans with the factors tells what that score rewards,
at no further simulation cost.

Usage::

    python experiments/split_scores.py --plans 60 --cache runs/split_scores
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.discovery.consensus import crossing_charge, support_choice
from cc_agents.discovery.family import ENV_ID, FAMILY, TUNED
from cc_agents.discovery.novelty import balance_charge, imbalance, novelty_score
from cc_agents.metrics import factor_alignment, isolated_factor
from cc_agents.report import ISOLATION_THRESHOLD, MIN_SIDE_FRACTION
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity
from cc_envs.curiosity.scores import (
    WORST_SCORE,
    is_degenerate,
    paper_score,
    silhouette_score,
    silhouette_values,
)

FEATURES = ("block_position",)


def nodes() -> dict[str, list[dict[str, Any]]]:
    """Nodes of the tuned part where the baseline failed (or that it found hard), by name."""
    u = FAMILY["uneven8x2x2"].factors()
    s32 = FAMILY["sampled32"].factors()
    s20 = FAMILY["sampled20cube"].factors()
    small = sorted(f["size"] for f in s32)[len(s32) // 2 - 1]
    out = {
        "m3s2x2/root": FAMILY["m3s2x2"].factors(),
        "sampled32/root": s32,
        "sampled20cube/root": s20,
        "uneven8x2x2/size 0.05": [f for f in u if f["size"] == 0.05],
        "uneven8x2x2/size 0.05 cubes": [f for f in u if f["size"] == 0.05 and f["shape"] == "cube"],
        "uneven8x2x2/size 0.09 spheres": [f for f in u if f["size"] == 0.09 and f["shape"] == "sphere"],
        "sampled32/small half": [f for f in s32 if f["size"] <= small],
        # The level-1 node of the 17 smallest envs that rest_first's root leaves on every seed.
        "sampled32/rest 0": sorted(s32, key=lambda f: f["size"])[:17],
        # Level-2 nodes of the screened sampled32 tree of seed 1 (records/family_tuned_reduced_v1).
        "sampled32/s1-00": [s32[i] for i in (0, 3, 6, 7, 8, 16, 17, 18, 21, 23, 24, 29)],
        "sampled32/s1-10": [s32[i] for i in (1, 10, 12, 13, 14, 15, 19, 26, 27)],
        # The light child of the full-budget sampled20cube tree of seed 0 (records/family_tuned_full_v3).
        "sampled20cube/s0-0": [s20[i] for i in (0, 4, 5, 8, 10, 11, 12, 13, 14)],
    }
    assert all(name.split("/")[0] in TUNED for name in out)
    return out


def simulate(factors: list[dict[str, Any]], plans: int, seed: int, horizon: int = 6, repeat: int = 33):
    """Features (plans, N, T, F) of ``plans`` uniform random plans and (N, T, F) of the rest plan."""
    population = make_population(ENV_ID, factors=factors)
    try:
        rng = np.random.default_rng(seed)
        space = population.single_action_space
        p = rng.uniform(space.low, space.high, size=(plans, horizon, space.shape[0]))
        x = population.rollout(p, repeat).features(FEATURES)
        rest = np.broadcast_to(population.rest_action, (1, horizon, space.shape[0]))
        r = population.rollout(rest, repeat).features(FEATURES)[0]
    finally:
        population.close()
    return x, r


def load(cache: Path, name: str, factors: list[dict[str, Any]], plans: int, seed: int):
    """The node's simulated features, from ``cache`` (one .npz per node) when there."""
    path = cache / (name.replace("/", "__").replace(" ", "_") + f"_{plans}_{seed}.npz")
    if path.exists():
        with np.load(path) as data:
            return data["x"], data["rest"]
    x, rest = simulate(factors, plans, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, x=x, rest=rest)
    tmp.replace(path)
    print(f"simulated {name}: {x.shape}", flush=True)
    return x, rest


def _silhouette(o: Any, rest: np.ndarray, c: CausalCuriosity) -> float:
    return silhouette_score(o.distances, o.labels, c.min_size(len(o.labels)))


def _cluster_silhouette(o: Any, rest: np.ndarray, c: CausalCuriosity) -> float:
    """The mean over the two clusters of their mean silhouettes (each cluster weighs the same)."""
    if is_degenerate(o.labels, c.min_size(len(o.labels))):
        return WORST_SCORE
    values = silhouette_values(o.distances, o.labels)
    return float(np.mean([values[o.labels == k].mean() for k in (0, 1)]))


def _rest_charge(o: Any, rest: np.ndarray, c: CausalCuriosity, measure: str = "dependence") -> float:
    """What the rest reference charges the split (``novelty_score``'s term, by ``measure``)."""
    return _silhouette(o, rest, c) - novelty_score(o, [rest], 1.0, c.min_size(len(o.labels)), measure)


CANDIDATES = {
    "paper": lambda o, rest, c: paper_score(o.distances, o.labels, c.min_size(len(o.labels))),
    "silhouette": _silhouette,
    "silhouette - balance": lambda o, rest, c: _silhouette(o, rest, c) - imbalance(o.labels),
    "sil. - balance past 1:2": lambda o, rest, c: _silhouette(o, rest, c) - balance_charge(o.labels, 1 / 3),
    "silhouette - rest": lambda o, rest, c: _silhouette(o, rest, c) - _rest_charge(o, rest, c),
    "cluster sil. - rest": lambda o, rest, c: _cluster_silhouette(o, rest, c) - _rest_charge(o, rest, c),
    "sil. - rest - balance": lambda o, rest, c: (
        _silhouette(o, rest, c) - _rest_charge(o, rest, c) - imbalance(o.labels)
    ),
    "sil. - rest sil. - bal.": lambda o, rest, c: (
        _silhouette(o, rest, c) - _rest_charge(o, rest, c, "silhouette") - imbalance(o.labels)
    ),
    "sil. - rest groups - bal.": lambda o, rest, c: (
        _silhouette(o, rest, c) - _rest_charge(o, rest, c, "groups") - imbalance(o.labels)
    ),
    "sil. - rest groups - bal. past 1:2": lambda o, rest, c: (
        _silhouette(o, rest, c) - _rest_charge(o, rest, c, "groups") - balance_charge(o.labels, 1 / 3)
    ),
}
"""Scores of one plan's outcome at a node, given the rest reference's distances among its envs."""

CANDIDATES_FOR_SUPPORT = "sil. - rest groups - bal."
"""The score (today's default) under which the ``support`` line shows ``split_choice="support"``."""
SUPPORT_MARGINS = (0.1, 0.2, 0.3)
ORDERING_WEIGHTS = (0.5, 1.0, 2.0)
CROSSING_WEIGHTS = (0.5, 1.0, 1.5)


def ordering(distances: np.ndarray) -> np.ndarray:
    """The envs' first classical-MDS coordinate (n,): the one-dimensional outcome an experiment
    shows most, whose rank order a one-factor response shares with other experiments."""
    n = len(distances)
    centring = np.eye(n) - 1.0 / n
    values, vectors = np.linalg.eigh(-0.5 * centring @ (distances**2) @ centring)
    return vectors[:, -1] * np.sqrt(max(values[-1], 0.0))


def ordering_agreement(orders: np.ndarray, voters: np.ndarray, voter_scores: np.ndarray) -> np.ndarray:
    """Per plan (K,), the mean |Spearman correlation| of its ordering (``orders`` (K, n)) with those
    of the plans ``voters`` (V,) indexes, each weighted by its score (``voter_scores`` (V,)) clipped
    at 0; a plan is not its own voter."""
    ranks = np.argsort(np.argsort(orders, axis=1), axis=1).astype(float)
    corr = np.abs(np.corrcoef(ranks))[:, voters]
    corr[voters, np.arange(len(voters))] = 0.0
    weights = np.maximum(voter_scores, 0.0)
    return corr @ weights / max(weights.sum(), 1e-12)


def split_text(alignment: dict[str, float], isolated: str | None, labels: np.ndarray) -> str:
    """One split as the table prints it: what it isolates, its best alignment and cluster sizes."""
    best = max(alignment.items(), key=lambda kv: kv[1])
    sizes = np.bincount(labels, minlength=2)
    return f"{isolated or 'mixed'}({best[0][:2]} {best[1]:.2f}, {sizes[0]}/{sizes[1]})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plans", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--top", type=int, default=5)
    parser.add_argument("--cache", type=Path, default=Path("runs/split_scores"))
    parser.add_argument("--simulate-only", action="store_true")
    parser.add_argument("--nodes", nargs="+", default=None, help="only these nodes (default: all)")
    parser.add_argument("--resolution", type=float, default=1e-3, help="the curiosity's resolution")
    args = parser.parse_args()
    curiosity = CausalCuriosity(resolution=args.resolution)
    for name, factors in nodes().items():
        if args.nodes and name not in args.nodes:
            continue
        x, rest = load(args.cache, name, factors, args.plans, args.seed)
        if args.simulate_only:
            continue
        rest = curiosity.distances(rest)
        results = [curiosity.evaluate(x[p]) for p in range(len(x))]
        align = [factor_alignment(o.labels, factors, MIN_SIDE_FRACTION) for o in results]
        clean = [isolated_factor(a, ISOLATION_THRESHOLD) for a in align]
        labels = np.array([o.labels for o in results])
        print(
            f"\n== {name}: {len(factors)} envs, {sum(c is not None for c in clean)} of {len(x)} plans "
            f"isolate a factor ({', '.join(sorted({c for c in clean if c}))})"
        )
        for cname, fn in CANDIDATES.items():
            s = np.array([fn(o, rest, curiosity) for o in results])
            order = np.argsort(-np.where(np.isfinite(s), s, -np.inf), kind="stable")[: args.top]
            print(f"  {cname:>20}: " + "  ".join(split_text(align[p], clean[p], labels[p]) for p in order))
        # split_choice="support" among these plans: all are candidates, the first half votes.
        score = np.array([CANDIDATES[CANDIDATES_FOR_SUPPORT](o, rest, curiosity) for o in results])
        valid = np.flatnonzero(np.isfinite(score))
        voters = valid[valid < len(x) // 2]
        chosen = []
        for margin in SUPPORT_MARGINS:
            k = valid[support_choice(score[valid], labels[valid], score[voters], labels[voters], margin)]
            chosen.append(f"margin {margin}: {split_text(align[k], clean[k], labels[k])}")
        print(f"  {'support':>20}: " + "  ".join(chosen))
        # A plan's score plus w x how well independent plans share its ordering of the envs.
        orders = np.array([ordering(o.distances) for o in results])
        agreement = ordering_agreement(orders, voters, score[voters])
        chosen = []
        for weight in ORDERING_WEIGHTS:
            k = valid[np.argmax(score[valid] + weight * agreement[valid])]
            chosen.append(f"weight {weight}: {split_text(align[k], clean[k], labels[k])}")
        print(f"  {'ordering':>20}: " + "  ".join(chosen))
        # DiscoverySettings.crossing: a plan's score less w x how much its split crosses the
        # independent plans' splits while depending on them.
        charge = crossing_charge(labels, labels[voters], score[voters])
        chosen = []
        for weight in CROSSING_WEIGHTS:
            k = valid[np.argmax(score[valid] - weight * charge[valid])]
            chosen.append(f"weight {weight}: {split_text(align[k], clean[k], labels[k])}")
        print(f"  {'crossing':>20}: " + "  ".join(chosen))


if __name__ == "__main__":
    main()
