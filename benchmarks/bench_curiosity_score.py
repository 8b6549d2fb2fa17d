"""One curiosity score on real block trajectories: ours against the paper's code path, same run.

The trajectories are real: the block positions of the paper's 60-env ShapeSizeMass grid (or of
``--envs`` envs sampled from the training space) under ``--plans`` random plans from the CEM's
initial distribution (6 actions x 33 steps, 198 steps). For each plan both routes score the same
(N, 198, 3) array (N = 60 on the grid):

- ours: ``CausalCuriosity().evaluate`` (soft-DTW divergence matrix, exhaustive 2-medoids, paper score);
- the paper's code: tslearn ``TimeSeriesKMeans(n_clusters=2, metric="softdtw", gamma=0.5,
  max_iter=100, max_iter_barycenter=5, random_state=0).fit_predict`` then tslearn
  ``silhouette_score(metric="dtw")`` (the paper's own code; docs/method.md, "The default curiosity").

Prints per-plan times, the median ratio and its spread; ``--out`` writes JSON.

Usage::

    python benchmarks/bench_curiosity_score.py [--plans 5] [--envs N] [--seed 0] [--quick] [--out x.json]

``--quick`` is a smoke run (4 sampled envs, 2 plans), the same routes and output; its figures mean
nothing. Most of its time is tslearn's import and numba compilation, which tslearn does not cache.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

# --quick: sizes that run both routes in seconds (4 envs: two clusters of two can form; 2 plans:
# the spread has two ends).
QUICK = {"envs": 4, "plans": 2}


def paper_code_score(x: np.ndarray) -> float:
    """The paper's code: soft-DTW k-means refit from scratch, then the DTW silhouette (-0.99: one cluster)."""
    from tslearn.clustering import TimeSeriesKMeans, silhouette_score

    km = TimeSeriesKMeans(
        n_clusters=2,
        metric="softdtw",
        metric_params={"gamma": 0.5},
        max_iter=100,
        max_iter_barycenter=5,
        random_state=0,
    )
    labels = km.fit_predict(x)
    if len(set(labels.tolist())) < 2:
        return -0.99
    return float(silhouette_score(x, labels, metric="dtw"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalShapeSizeMass-v0")
    parser.add_argument("--plans", type=int, default=5)
    parser.add_argument(
        "--envs", type=int, default=None, help="sample this many envs (default: the paper's grid)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    args = parse_with_quick(parser, QUICK)

    rng = np.random.default_rng(args.seed)
    plans = rng.uniform(-1.0, 1.0, size=(args.plans, 6, 9))
    population = make_population(args.env, num_envs=args.envs, seed=args.seed)
    try:
        x = population.rollout(plans, action_repeat=33).features("block_position")
    finally:
        population.close()
    curiosity = CausalCuriosity()
    curiosity.evaluate(x[0])  # warm-up: numba kernels load from cache or compile
    paper_code_score(x[0][:4])  # warm-up: tslearn's numba JIT

    rows = []
    for p in range(args.plans):
        moved = float(np.abs(x[p] - x[p][:, :1]).max())
        start = time.perf_counter()
        ours = curiosity.evaluate(x[p]).score
        t_ours = time.perf_counter() - start
        start = time.perf_counter()
        theirs = paper_code_score(x[p])
        t_paper = time.perf_counter() - start
        rows.append(
            {
                "plan": p,
                "block_moved_m": moved,
                "ours_s": t_ours,
                "paper_code_s": t_paper,
                "ratio": t_paper / t_ours,
                "our_score": ours,
                "paper_code_score": theirs,
            }
        )
        print(
            f"plan {p}: block moved {moved:.3f} m; ours {1e3 * t_ours:7.1f} ms, paper's code "
            f"{t_paper:6.2f} s -> {t_paper / t_ours:6.0f}x",
            flush=True,
        )
    ratios = [r["ratio"] for r in rows]
    shape = tuple(x.shape[1:])
    print(
        f"{args.env} {shape}: median ratio {statistics.median(ratios):.0f}x "
        f"(spread {min(ratios):.0f}-{max(ratios):.0f}x) over {len(rows)} plans; "
        f"median ours {1e3 * statistics.median(r['ours_s'] for r in rows):.1f} ms, "
        f"paper's code {statistics.median(r['paper_code_s'] for r in rows):.2f} s"
    )
    if args.out:
        write_json_atomic(
            args.out, {"env_id": args.env, "shape": list(shape), "rows": rows, "quick": args.quick}
        )


if __name__ == "__main__":
    main()
