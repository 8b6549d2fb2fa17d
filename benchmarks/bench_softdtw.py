"""Soft-DTW divergence matrix: ``pairwise_distances`` against tslearn's ``cdist_soft_dtw``, same run.

For each case (N, T, D and a kind of data) the script times, on the same random-walk trajectories:

- ``tslearn``: ``cdist_soft_dtw(X, gamma=g)`` with ``n_jobs=None`` and with ``n_jobs=2``. It already
  computes the diagonal self terms, so the divergence needs nothing else; only the cdist is timed.
- ``ours``: ``pairwise_distances(X, "softdtw_divergence", gamma=g)`` (the whole call, validation and
  assembly included).

Both sides solve N(N+1)/2 DPs of T*T cells; the table reports median wall times over ``--repeats``,
the speed-up of ours against each tslearn setting, and DP cells per second. Everything is warmed up
first (numba compilation, joblib workers), so only steady-state calls are timed. The maximum relative
difference between our divergence and the one built from tslearn's matrix is printed per case. The
second core of a shared machine is noisy: compare the ratios, not absolute times.

Our speed depends on the values, tslearn's does not: the kinds of data are

- ``walk``: random walks with steps of 0.1 (features of unit scale): every pair has local costs too
  spread for plain doubles, so our kernels run the wide exponential domain (mantissa + exponent);
- ``block``: random walks with steps of 0.005, the scale of the block positions in metres (blocks
  move up to about 0.2 m): every pair fits the plain exponential domain.

The ``domain`` column gives the share of pairs whose own cost bound fits the plain exponential domain.

Usage::

    python benchmarks/bench_softdtw.py [--cases 60x198x3:walk,60x198x3:block] [--repeats 3]
                                       [--gamma 0.5] [--quick] [--out results.json]

``--quick`` is a smoke run (one call per setting of two 4 x 100 x 3 cases, one per kind of data,
so that both exponential domains run), the same code path and output; its figures mean nothing.
Most of its time is tslearn's import and numba compilation, which tslearn does not cache.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numba
import numpy as np
import tslearn
from tslearn.metrics import cdist_soft_dtw

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs.curiosity._kernels import _bounds, _cost_bound, exp_domain_fits
from cc_envs.curiosity.distances import pairwise_distances

# Random-walk step per kind of data (see the module docstring).
STEPS = {"walk": 0.1, "block": 0.005}
DEFAULT_CASES = (
    ((60, 198, 3), "walk"),
    ((10, 50, 11), "walk"),
    ((200, 198, 3), "walk"),
    ((60, 198, 3), "block"),
)
# --quick: sizes that run the same code in seconds. At T = 100 every pair of these walks leaves the
# plain exponential domain (at T = 50 most still fit), so the quick cases run both of our domains.
QUICK = {"cases": [((4, 100, 3), "walk"), ((4, 100, 3), "block")], "repeats": 1}


def _parse_cases(text: str) -> list[tuple[tuple[int, int, int], str]]:
    cases = []
    for item in text.split(","):
        shape_text, _, kind = item.partition(":")
        kind = kind or "walk"
        parts = shape_text.lower().split("x")
        if len(parts) != 3 or kind not in STEPS:
            raise argparse.ArgumentTypeError(f"case {item!r} is not NxTxD[:{'|'.join(STEPS)}]")
        cases.append((tuple(int(p) for p in parts), kind))
    return cases


def _cells(shape: tuple[int, int, int]) -> float:
    n, t, _ = shape
    return t * t * n * (n + 1) / 2


def _median_time(repeats: int, fn, *args, **kwargs) -> tuple[float, object]:
    """Median wall time of ``fn(*args, **kwargs)`` over ``repeats`` calls, and the last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def _trajectories(shape: tuple[int, int, int], kind: str, seed: int) -> np.ndarray:
    # Random walks: smooth like recorded trajectories.
    return np.cumsum(np.random.default_rng(seed).normal(scale=STEPS[kind], size=shape), axis=1)


def _exp_domain_share(x: np.ndarray, gamma: float) -> float:
    """Share of the N(N+1)/2 pairs whose own cost bound fits the plain exponential domain."""
    lo, hi = _bounds(x)
    scale = np.sqrt(1.0 / (gamma * np.log(2.0)))  # the kernels' base-2 feature scaling
    iu, ju = (v.astype(np.int64) for v in np.triu_indices(len(x)))
    t = x.shape[1]
    fits = [
        exp_domain_fits(_cost_bound(lo, hi, lo, hi, iu[p : p + 1], ju[p : p + 1], scale), t, t)
        for p in range(len(iu))
    ]
    return float(np.mean(fits))


def _max_rel_diff(ours: np.ndarray, cdist: np.ndarray) -> float:
    diag = np.diag(cdist)
    ref = cdist - 0.5 * (diag[:, None] + diag[None, :])
    off = ~np.eye(len(ref), dtype=bool)
    if not off.any():
        return 0.0
    return float(np.max(np.abs(ours[off] - ref[off]) / np.abs(ref[off])))


def run(cases, repeats: int, gamma: float, seed: int) -> list[dict]:
    rows = []
    for shape, kind in cases:
        x = _trajectories(shape, kind, seed)
        cells = _cells(shape)
        # Warm-up: numba compilation / cache load of both sides, joblib worker start-up.
        pairwise_distances(x, "softdtw_divergence", gamma=gamma)
        cdist_soft_dtw(x[:2], gamma=gamma)
        cdist_soft_dtw(x[:4], gamma=gamma, n_jobs=2)
        t_ours, ours = _median_time(repeats, pairwise_distances, x, "softdtw_divergence", gamma=gamma)
        t_ts1, cdist = _median_time(repeats, cdist_soft_dtw, x, gamma=gamma)
        t_ts2, _ = _median_time(repeats, cdist_soft_dtw, x, gamma=gamma, n_jobs=2)
        rows.append(
            {
                "shape": list(shape),
                "data": kind,
                "exp_domain_share": _exp_domain_share(x, gamma),
                "dp_cells": cells,
                "tslearn_njobs_none_s": t_ts1,
                "tslearn_njobs_2_s": t_ts2,
                "ours_s": t_ours,
                "speedup_vs_njobs_none": t_ts1 / t_ours,
                "speedup_vs_njobs_2": t_ts2 / t_ours,
                "cells_per_s_tslearn_njobs_none": cells / t_ts1,
                "cells_per_s_tslearn_njobs_2": cells / t_ts2,
                "cells_per_s_ours": cells / t_ours,
                "max_rel_diff_vs_tslearn": _max_rel_diff(ours, cdist),
            }
        )
    return rows


def _print_table(rows: list[dict]) -> None:
    head = (
        f"{'shape (N,T,D)':>15} {'data':>5} {'domain':>8} "
        f"{'tslearn 1 [s]':>13} {'tslearn 2 [s]':>13} {'ours [s]':>10} "
        f"{'x vs 1':>7} {'x vs 2':>7} {'Mcell/s ts1':>11} {'Mcell/s ts2':>11} {'Mcell/s ours':>12} "
        f"{'max rel diff':>12}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        shape = "x".join(str(v) for v in r["shape"])
        domain = f"exp {100 * r['exp_domain_share']:.0f}%"
        print(
            f"{shape:>15} {r['data']:>5} {domain:>8} "
            f"{r['tslearn_njobs_none_s']:13.4f} {r['tslearn_njobs_2_s']:13.4f} "
            f"{r['ours_s']:10.4f} {r['speedup_vs_njobs_none']:7.1f} {r['speedup_vs_njobs_2']:7.1f} "
            f"{r['cells_per_s_tslearn_njobs_none'] / 1e6:11.1f} "
            f"{r['cells_per_s_tslearn_njobs_2'] / 1e6:11.1f} "
            f"{r['cells_per_s_ours'] / 1e6:12.1f} {r['max_rel_diff_vs_tslearn']:12.2e}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument(
        "--cases",
        type=_parse_cases,
        default=list(DEFAULT_CASES),
        help="e.g. 60x198x3:walk,10x50x11:walk,60x198x3:block (kind defaults to walk)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per setting (median reported)")
    parser.add_argument("--gamma", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="write the results as JSON to this file")
    args = parse_with_quick(parser, QUICK)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")

    start = time.perf_counter()
    pairwise_distances(np.zeros((2, 3, 1)))
    first_call = time.perf_counter() - start
    print(
        f"numba {numba.__version__} ({numba.threading_layer()}, {numba.get_num_threads()} threads), "
        f"tslearn {tslearn.__version__}, {os.cpu_count()} CPUs; first call (compile or cache load) "
        f"{first_call:.2f} s; gamma {args.gamma}, median of {args.repeats}"
    )
    rows = run(args.cases, args.repeats, args.gamma, args.seed)
    _print_table(rows)
    if args.out:
        write_json_atomic(
            args.out,
            {
                "gamma": args.gamma,
                "repeats": args.repeats,
                "seed": args.seed,
                "first_call_s": first_call,
                "numba": numba.__version__,
                "numba_threads": numba.get_num_threads(),
                "threading_layer": numba.threading_layer(),
                "tslearn": tslearn.__version__,
                "cpu_count": os.cpu_count(),
                "machine": platform.processor() or platform.machine(),
                "rows": rows,
                "quick": args.quick,
            },
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
