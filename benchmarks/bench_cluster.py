"""One ShapeSizeMass CEM iteration through Ray and Dask against the local process pool, and a scaling model.

The work is one CEM iteration of the root of a ShapeSizeMass discovery: ``--plans`` plans (the
paper's 30; 6 actions held 33 steps) in each of the 60 envs of the paper's grid (or of ``--envs``
envs sampled from the training space), from the common start state. Three engines on this
machine's cores, each warmed up first (its workers build their envs), then timed ``--repeats``
times in turn:

- ``process pool``: the default path, ``make_population(..., workers=W)``;
- ``ray``: :class:`cc_envs.executors.RayExecutor` over a local runtime of W CPUs;
- ``dask``: :func:`cc_envs.executors.dask_executor` over a ``LocalCluster`` of W single-threaded
  worker processes.

Every engine runs the iteration as discovery does, ``Population.rollout_features`` (only the
curiosity features travel back); the process pool also runs it returning the whole observations
(``Population.rollout``), the path before features were computed in the workers.

Reported: env steps/s (median, with the spread), each engine's throughput as a fraction of the
process pool's in the same run (the acceptance bar is 0.8), results checked bit-identical; and, for
the scaling model, the tasks per iteration, the bytes each task moves (arguments pickled out,
features or observations back), and the serial part of an iteration (the curiosity scores of the
30 plans, run in the driver) measured here, from which Amdahl's law gives the speed-up W workers
can reach.

Usage::

    python benchmarks/bench_cluster.py [--plans 30] [--repeats 3] [--workers 2] [--envs N] [--quick]
                                       [--out x.json]

``--quick`` is a smoke run (4 sampled envs, 2 plans, 1 repeat), the same engines and output; its
figures mean nothing. Most of its time is the start of the local Ray runtime and Dask cluster.
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import time

import numpy as np

from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity
from cc_envs.executors import RayExecutor, dask_executor

ENV = "CausalShapeSizeMass-v0"
# --quick: sizes that run the same engines in seconds (as many plans as the 2 workers of a 2-core
# machine, so that every worker gets a task).
QUICK = {"envs": 4, "plans": 2, "repeats": 1}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plans", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--envs", type=int, default=None, help="sample this many envs (default: the paper's grid)"
    )
    parser.add_argument("--out", default=None, help="also write the numbers as JSON here")
    args = parse_with_quick(parser, QUICK)
    w = args.workers

    import ray
    from distributed import Client, LocalCluster

    ray_executor = RayExecutor(num_cpus=w, include_dashboard=False, log_to_driver=False)
    cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    sample = {"num_envs": args.envs, "seed": 0}
    populations = {
        "process pool": make_population(ENV, workers=w, **sample),
        "ray": make_population(ENV, workers=w, executor=ray_executor, **sample),
        "dask": make_population(ENV, workers=w, executor=dask_executor(client), **sample),
    }
    first = populations["process pool"]
    repeat = first.experiment_defaults.action_repeat
    horizon = first.experiment_defaults.horizon
    act_dim = first.single_action_space.shape[0]
    plans = np.random.default_rng(0).uniform(-1, 1, (args.plans, horizon, act_dim))
    steps = args.plans * first.num_envs * horizon * repeat
    features = first.default_curiosity_features
    runs = {name: (population, True) for name, population in populations.items()}
    runs["process pool, whole observations"] = (first, False)

    def run(population, only_features: bool) -> np.ndarray:
        if only_features:
            return population.rollout_features(plans, features, repeat)
        return population.rollout(plans, repeat).features(features)

    try:
        reference = None
        for name, (population, only_features) in runs.items():  # warm-up: every worker builds its envs
            values = run(population, only_features)
            if reference is None:
                reference = values
            assert np.array_equal(values, reference), f"{name} differs from the process pool"
        whole_bytes = first.rollout(plans[:1], repeat).observations.nbytes * args.plans
        times: dict[str, list[float]] = {name: [] for name in runs}
        for _ in range(args.repeats):
            for name, (population, only_features) in runs.items():
                start = time.perf_counter()
                run(population, only_features)
                times[name].append(time.perf_counter() - start)
        # The serial part: the driver scores the plans' outcomes (soft-DTW distances, 2-medoids).
        curiosity = CausalCuriosity()
        # Warm-up: the first call loads (or compiles) the numba kernels, a one-off cost per process
        # that is no part of an iteration's serial work.
        curiosity.evaluate(reference[0])
        start = time.perf_counter()
        for p in range(args.plans):
            curiosity.evaluate(reference[p])
        serial = time.perf_counter() - start
    finally:
        for population in populations.values():
            population.close()
        ray_executor.shutdown()
        client.close()
        cluster.close()
        if ray.is_initialized():
            ray.shutdown()

    base = statistics.median(times["process pool"])
    results = {}
    print(
        f"{ENV}: one CEM iteration, {args.plans} plans x {first.num_envs} envs = {steps:,} env steps, "
        f"{w} workers"
    )
    print(f"{'engine':<34} {'steps/s':>10} {'spread':>16} {'vs process pool':>16}")
    for name, values in times.items():
        median = statistics.median(values)
        results[name] = {"seconds": values, "steps_per_s": steps / median, "ratio": base / median}
        spread = f"{steps / max(values):,.0f}-{steps / min(values):,.0f}"
        print(f"{name:<34} {steps / median:>10,.0f} {spread:>16} {base / median:>16.2f}")
    task = (ENV, {}, first.factors, plans[: -(-args.plans // w)], repeat, tuple(features))
    per_task_args = len(pickle.dumps(task))
    per_task_back, per_task_whole = reference.nbytes // w, whole_bytes // w
    iteration = base + serial
    fraction = serial / iteration
    print(f"\nscaling model: {w} tasks per iteration here (plans split across workers)")
    print(
        f"bytes per task: {per_task_args:,} out (env spec, {first.num_envs} factor dicts, plans, "
        f"feature names), "
        f"{per_task_back:,} back ({per_task_whole:,} with the whole observations)"
    )
    print(
        f"serial part (curiosity scores in the driver): {serial:.2f} s of {iteration:.2f} s ({fraction:.1%})"
    )
    for n in (2, 4, 8, 16, 32, 64):
        speedup = 1.0 / (fraction + (1.0 - fraction) * w / n)
        print(
            f"  {n:>3} workers: iteration about {iteration / speedup:.2f} s ({speedup:.1f}x this machine's)"
        )
    if args.out:
        write_json_atomic(
            args.out,
            {
                "steps": steps,
                "workers": w,
                "engines": results,
                "serial_s": serial,
                "bytes_out": per_task_args,
                "bytes_back": per_task_back,
                "bytes_back_whole_observations": per_task_whole,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
