"""PPO with the causal code z on TransferMass: the pieces of the transfer experiment in one script.

1. Discover a tree on ``CausalMass-v0`` over the training masses (a small CEM budget here).
2. Train SB3's PPO on a population of ``CausalTransferMass-v0`` through :class:`SB3VecEnv`, with
   ``CausalCode`` giving every sub-env's observation its code z, and log the training returns by
   mass and a zero-shot evaluation on the unseen masses (0.7, 0.75 kg) with the callbacks.

A demo of the API, not a result: the budget is far too small to learn the task. Usage::

    python examples/ppo_with_causal_code.py [--timesteps 3000] [--out runs/ppo_demo]
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

import gymnasium as gym
import torch
from gymnasium.vector import SyncVectorEnv
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor

import cc_envs  # noqa: F401  (registers the env IDs)
from cc_agents import CausalCode, discover
from cc_agents.callbacks import FactorStatsCallback, ZeroShotEvalCallback
from cc_agents.context import FactorSchedule
from cc_agents.sb3_bridge import SB3VecEnv
from cc_envs import make_population
from cc_envs.manipulation import SPLITS


def coded_env(tree, factor_sets, start: int) -> gym.Env:
    """One training sub-env: factors per reset round robin, z appended."""
    return CausalCode(FactorSchedule(gym.make("CausalTransferMass-v0"), factor_sets, start=start), tree)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=3000)
    parser.add_argument("--envs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/ppo_demo"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    split = SPLITS["transfer_mass"]
    experiments = make_population("CausalMass-v0", factors=list(split["train"]))
    try:
        tree = discover(experiments, levels=1, seed=0, num_plans=10, iterations=3, progress=False)
    finally:
        experiments.close()
    print(f"tree: {tree.levels} level(s); codes of the training masses: {tree.codes[:, 0].tolist()}")
    fns = [partial(coded_env, tree, list(split["train"]), i) for i in range(args.envs)]
    venv = VecMonitor(SB3VecEnv(SyncVectorEnv(fns)))
    model = PPO(
        "MlpPolicy", venv, n_steps=150, batch_size=150, policy_kwargs={"net_arch": [256, 128]}, seed=0
    )
    model.set_logger(configure(str(args.out), ["stdout", "csv"]))
    eval_env = CausalCode(gym.make("CausalTransferMass-v0"), tree)
    callbacks = [
        FactorStatsCallback(log_path=args.out),
        ZeroShotEvalCallback(
            eval_env,
            {"unseen_mass": split["unseen_mass"]},
            eval_every_timesteps=1500,
            n_episodes=1,
            log_path=args.out,
        ),
    ]
    model.learn(args.timesteps, callback=callbacks)
    venv.close()
    print(f"logs and records in {args.out}: progress.csv, factor_stats.json, zero_shot.json")


if __name__ == "__main__":
    main()
