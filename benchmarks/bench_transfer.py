"""PPO training throughput on TransferMass: our setup against SB3's plain single-env PPO, paired runs.

- ``plain SB3``: ``PPO("MlpPolicy", gym.make("CausalTransferMass-v0"))`` in this process, torch's
  default threads;
- ``ours``: :func:`cc_agents.transfer.make_training_vec_env` (the generalist's ``--envs`` sub-envs
  in one process per core, ``ChunkedSubprocVecEnv``) with one torch thread, as
  ``causal-curiosity transfer`` trains.

Both use the same PPO settings (the ``trifinger`` preset's, with the rollout of ``n_steps x n_envs``
steps split into the same minibatches) and train ``--steps`` env steps per run; each pair of runs is
measured back to back, ``--repeats`` times, and the script prints env steps/s (medians) and the
median of the paired ratios. It also times the cost of coding one env: ``CausalCode.code_of`` on a
new factor set (the experiment run in the twin and the tree walked).

Usage::

    python benchmarks/bench_transfer.py [--steps 6000] [--repeats 3] [--envs 4] [--quick] [--out x.json]

``--quick`` is a smoke run (one pair of runs of 64 steps on 2 sub-envs, PPO rollouts of 32 steps
per sub-env in 2 minibatches, 2 epochs), the same code path and output; its figures mean nothing.
Most of its time is starting torch, SB3 and the sub-env processes.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym

import cc_envs  # noqa: F401
from cc_agents import CausalCode, discover
from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_agents.transfer import get_setup, make_training_vec_env, ppo_preset
from cc_envs import make_population

# --quick: sizes that run the same code in seconds: the command-line sizes, and the PPO settings
# that bound how many steps one learn() call collects (the preset's rollout is 3000 steps).
QUICK = {"steps": 64, "repeats": 1, "envs": 2}
QUICK_PPO = {"n_steps": 32, "n_minibatches": 2, "n_epochs": 2}


def plain_sb3(steps: int, kwargs: dict, seed: int, threads: int) -> float:
    """Env steps/s of SB3's PPO on one env in this process (torch's default ``threads``)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(threads)
    model = PPO("MlpPolicy", gym.make("CausalTransferMass-v0"), seed=seed, device="cpu", **kwargs)
    start = time.perf_counter()
    model.learn(steps)
    rate = model.num_timesteps / (time.perf_counter() - start)
    model.env.close()
    return rate


def ours(steps: int, kwargs: dict, n_envs: int, seed: int) -> float:
    """Env steps/s of the same PPO on our training vec env, one torch thread."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    venv = make_training_vec_env(get_setup("transfer_mass"), "generalist", None, n_envs, seed)
    try:
        model = PPO("MlpPolicy", venv, seed=seed, device="cpu", **kwargs)
        start = time.perf_counter()
        model.learn(steps)
        return model.num_timesteps / (time.perf_counter() - start)
    finally:
        venv.close()


def coding_cost(repeats: int) -> float:
    """Median seconds of ``code_of`` on a new factor set (a one-level Mass tree, small CEM budget)."""
    setup = get_setup("transfer_mass")
    population = make_population(setup.experiment_env_id, factors=list(setup.train), workers=1)
    try:
        tree = discover(population, levels=1, seed=0, num_plans=4, iterations=1, progress=False)
    finally:
        population.close()
    env = CausalCode(gym.make(setup.env_id), tree)
    times = []
    for k in range(repeats):
        start = time.perf_counter()
        env.code_of({"mass": 0.6 + 0.01 * k})
        times.append(time.perf_counter() - start)
    env.close()
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the figures as JSON")
    args = parse_with_quick(parser, QUICK)
    preset = ppo_preset("trifinger", n_envs=args.envs, **(QUICK_PPO if args.quick else {}))
    kwargs = preset.sb3_kwargs()
    # The plain run collects the same rollout with one env: n_steps x n_envs steps per update.
    plain_kwargs = {**kwargs, "n_steps": preset.n_steps * preset.n_envs}
    import torch

    default_threads = torch.get_num_threads()
    pairs = []
    for r in range(args.repeats):
        a = plain_sb3(args.steps, plain_kwargs, args.seed + r, default_threads)
        b = ours(args.steps, kwargs, args.envs, args.seed + r)
        pairs.append((a, b))
        print(f"run {r}: plain SB3 {a:.0f} steps/s, ours {b:.0f} steps/s, ratio {b / a:.2f}", flush=True)
    plain = statistics.median(a for a, _ in pairs)
    fast = statistics.median(b for _, b in pairs)
    ratio = statistics.median(b / a for a, b in pairs)
    code_s = coding_cost(5)
    print(
        f"\nPPO on CausalTransferMass-v0, {args.steps} steps per run, median of {args.repeats} paired runs:"
    )
    print(f"| setup | env steps/s |\n|---|---|\n| plain SB3 (1 env, default threads) | {plain:.0f} |")
    print(f"| ours ({args.envs} sub-envs in one process per core, 1 torch thread) | {fast:.0f} |")
    print(f"speed-up (median of paired ratios): {ratio:.2f}x")
    print(f"coding one env (CausalCode.code_of, new factors): {code_s * 1000:.0f} ms")
    if args.out:
        write_json_atomic(
            args.out,
            {
                "plain": plain,
                "ours": fast,
                "ratio": ratio,
                "pairs": pairs,
                "code_s": code_s,
                "steps": args.steps,
                "quick": args.quick,
            },
        )


if __name__ == "__main__":
    main()
