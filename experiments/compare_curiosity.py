"""Which curiosity configuration reproduces the paper's splits? Discovery under several configurations.

For every configuration and seed, runs ``discover`` (level 1, the paper's CEM settings) and reports
how well a threshold on each factor reproduces the discovered bits, the score, and the wall time.
This is the measurement behind the default configuration (docs/method.md, "The default curiosity").

Usage::

    python experiments/compare_curiosity.py --env CausalMass-v0 --seeds 0 1 2 3 4 --out runs/compare.json
"""

from __future__ import annotations

import argparse
import statistics
import time

from cc_agents import discover, factor_alignment
from cc_agents.io import write_json_atomic
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

PAPER = {"score": "paper", "resolution": 0.0}
"""The paper's equation, every difference resolved (the configurations of the paper's score)."""

CONFIGS = {
    "divergence+kmedoids+silhouette, 1 mm resolution (default)": CausalCuriosity(),
    "divergence+kmedoids+paper": CausalCuriosity(**PAPER),
    "divergence+kmedoids+silhouette": CausalCuriosity(resolution=0.0),
    "divergence(gamma=1e-4)+kmedoids+paper": CausalCuriosity(gamma=1e-4, **PAPER),
    "dtw+kmedoids+paper": CausalCuriosity(metric="dtw", **PAPER),
    "euclidean+kmedoids+paper": CausalCuriosity(metric="euclidean", **PAPER),
    "divergence+average+paper": CausalCuriosity(clustering="average", **PAPER),
    "paper_code (kmeans+dtw silhouette)": CausalCuriosity.preset("paper_code"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalMass-v0")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), help="names from CONFIGS")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="sample a new population of this size per seed (from the training range) "
        "instead of the paper's grid",
    )
    parser.add_argument("--out", default=None, help="write all results as JSON")
    args = parser.parse_args()
    rows = []
    for seed in args.seeds:
        if args.num_envs:
            population = make_population(
                args.env, num_envs=args.num_envs, seed=1000 + seed, workers=args.workers
            )
        else:
            population = make_population(args.env, workers=args.workers)
        try:
            for name in args.configs:
                start = time.perf_counter()
                tree = discover(population, seed=seed, curiosity=CONFIGS[name], progress=False)
                seconds = time.perf_counter() - start
                alignment = factor_alignment(tree.codes[:, 0], tree.factors)
                rows.append(
                    {
                        "config": name,
                        "seed": seed,
                        "alignment": alignment,
                        "score": tree.root.score,
                        "seconds": seconds,
                        "bits": tree.codes[:, 0].tolist(),
                        "factors": tree.factors,
                    }
                )
                print(
                    f"{name:<40} seed {seed}: {alignment} bits {tree.codes[:, 0].tolist()} ({seconds:.0f} s)",
                    flush=True,
                )
        finally:
            population.close()
    print()
    factors = sorted({k for r in rows for k in r["alignment"]})
    print(
        f"{'configuration':<40}"
        + "".join(f"{'mean ' + f:>16}" for f in factors)
        + f"{'exact':>8}{'s/run':>8}"
    )
    for name in args.configs:
        mine = [r for r in rows if r["config"] == name]
        means = [statistics.mean(r["alignment"].get(f, 0.0) for r in mine) for f in factors]
        exact = sum(max(r["alignment"].values(), default=0.0) == 1.0 for r in mine)
        seconds = statistics.mean(r["seconds"] for r in mine)
        print(
            f"{name:<40}"
            + "".join(f"{m:>16.3f}" for m in means)
            + f"{exact:>5}/{len(mine):<2}{seconds:>8.0f}"
        )
    if args.out:
        write_json_atomic(args.out, {"env_id": args.env, "rows": rows})


if __name__ == "__main__":
    main()
