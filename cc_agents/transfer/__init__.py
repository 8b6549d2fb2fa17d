"""PPO transfer with causal codes (the paper's §4.4): setups, the four agents, PPO presets and runs.

- :mod:`~cc_agents.transfer.setups`: :class:`TransferSetup` and :data:`SETUPS` (TransferMass,
  TransferSizeMass, Hopper): training factors, test sets, the tree that codes them.
- :mod:`~cc_agents.transfer.agents`: :data:`AGENTS` (causal, generalist, specialist, oracle) and
  the envs each sees.
- :mod:`~cc_agents.transfer.ppo`: :class:`PPOSettings` and :data:`PPO_PRESETS` (the paper's mapped
  to SB3 2.x).
- :mod:`~cc_agents.transfer.learners`: :data:`ALGOS` (PPO, SAC, TQC) and :class:`OffPolicySettings`.
- :mod:`~cc_agents.transfer.run`: :func:`train_agent`, one run with checkpoints, curves, zero-shot
  results and a video (``causal-curiosity transfer``).
- :mod:`~cc_agents.transfer.evaluate`: :func:`evaluate_run`, a saved run zero-shot on given factor
  sets (``causal-curiosity evaluate``).

Needs the ``rl`` extra (stable-baselines3, sb3-contrib, torch).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cc_agents._lazy import lazy_exports

if TYPE_CHECKING:
    from cc_agents.transfer.agents import (
        AGENTS,
        TRANSFER_CODES,
        agent_label,
        make_agent_env,
        make_training_vec_env,
        parse_label,
    )
    from cc_agents.transfer.evaluate import evaluate_run
    from cc_agents.transfer.learners import ALGOS, OffPolicySettings
    from cc_agents.transfer.ppo import PPO_PRESETS, PPOSettings, ppo_preset
    from cc_agents.transfer.run import TransferConfig, load_model, setup_tree, train_agent
    from cc_agents.transfer.setups import SETUPS, TransferSetup, get_setup

_EXPORTS = {
    "AGENTS": "cc_agents.transfer.agents",
    "TRANSFER_CODES": "cc_agents.transfer.agents",
    "agent_label": "cc_agents.transfer.agents",
    "make_agent_env": "cc_agents.transfer.agents",
    "make_training_vec_env": "cc_agents.transfer.agents",
    "parse_label": "cc_agents.transfer.agents",
    "evaluate_run": "cc_agents.transfer.evaluate",
    "ALGOS": "cc_agents.transfer.learners",
    "OffPolicySettings": "cc_agents.transfer.learners",
    "PPO_PRESETS": "cc_agents.transfer.ppo",
    "PPOSettings": "cc_agents.transfer.ppo",
    "ppo_preset": "cc_agents.transfer.ppo",
    "TransferConfig": "cc_agents.transfer.run",
    "load_model": "cc_agents.transfer.run",
    "setup_tree": "cc_agents.transfer.run",
    "train_agent": "cc_agents.transfer.run",
    "SETUPS": "cc_agents.transfer.setups",
    "TransferSetup": "cc_agents.transfer.setups",
    "get_setup": "cc_agents.transfer.setups",
}

__all__ = [
    "AGENTS",
    "ALGOS",
    "OffPolicySettings",
    "PPO_PRESETS",
    "TRANSFER_CODES",
    "PPOSettings",
    "SETUPS",
    "TransferConfig",
    "TransferSetup",
    "agent_label",
    "evaluate_run",
    "get_setup",
    "load_model",
    "make_agent_env",
    "make_training_vec_env",
    "parse_label",
    "ppo_preset",
    "setup_tree",
    "train_agent",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
