"""The one table of causal-curiosity environment IDs.

Entry points are strings, resolved lazily by Gymnasium's registry, so this module imports nothing
of ``cc_envs`` and no import cycle can form. ``import cc_envs`` calls :func:`register_envs`, which is
also what makes ``gym.make("cc_envs:CausalMass-v0")`` work in a fresh interpreter.

Every ID also has Gymnasium's vector entry point: ``gym.make_vec(ID, num_envs=N,
vectorization_mode="vector_entry_point", factors=[...])`` returns a
:class:`~cc_envs.population.Population` (see :func:`cc_envs.population.population_from_registry`).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym

TRIFINGER_ENV = "cc_envs.manipulation.block_env:TriFingerBlockEnv"
EXPERIMENT_STEPS = 198
"""The paper's experiment: 6 actions, each held 33 physics steps of 4 ms (frame_skip 1)."""


def trifinger(task: str, frame_skip: int = 1, max_episode_steps: int = EXPERIMENT_STEPS) -> dict[str, Any]:
    """The row of a TriFinger ID: the block env with ``task`` (a registered task's name, or
    ``"package.module:name"`` for a task module outside this package); its time-left observation
    follows Gymnasium's ``max_episode_steps`` (:mod:`cc_envs.horizon`)."""
    return {
        "entry_point": TRIFINGER_ENV,
        "kwargs": {"task": task, "frame_skip": frame_skip},
        "max_episode_steps": max_episode_steps,
    }


ENV_TABLE: dict[str, dict[str, Any]] = {
    "CausalMass-v0": trifinger("mass"),
    "CausalSizeMass-v0": trifinger("size_mass"),
    "CausalShapeSizeMass-v0": trifinger("shape_size_mass"),
    "CausalTransferMass-v0": trifinger("transfer_mass", frame_skip=10, max_episode_steps=150),
    "CausalTransferSizeMass-v0": trifinger("transfer_size_mass", frame_skip=10, max_episode_steps=150),
    "CausalLifting-v0": trifinger("lifting"),
    "CausalTravel-v0": trifinger("travel"),
    "CausalStackingTower-v0": trifinger("stacking_tower", frame_skip=10, max_episode_steps=250),
    **{
        f"Causal{body}-v0": {
            "entry_point": f"cc_envs.locomotion.walkers:Causal{body}Env",
            "kwargs": {},
            "max_episode_steps": 1000,
            "summary": f"Gymnasium {body}-v5 (whole-body mass)",
        }
        for body in ("Hopper", "HalfCheetah", "Walker2d", "Ant")
    },
    **{
        f"CausalDMC{name}-v0": {
            "entry_point": "cc_envs.locomotion.dmc:DMCMassEnv",
            "kwargs": {"domain": domain, "task": task},
            "max_episode_steps": 1000,
            "summary": f"dm_control {domain}-{task} (whole-body mass)",
        }
        for name, domain, task in (
            ("Cheetah", "cheetah", "run"),
            ("Hopper", "hopper", "hop"),
            ("Walker", "walker", "walk"),
        )
    },
    "CausalPendulum-v0": {
        "entry_point": "cc_envs.classic.pendulum:CausalPendulumEnv",
        "kwargs": {},
        "max_episode_steps": 200,
        "summary": "Gymnasium Pendulum-v1 swing-up",
    },
}
"""Env ID -> ``gymnasium.register`` arguments (``entry_point``, ``kwargs``, ``max_episode_steps``),
and optionally a ``summary`` of what the env is, in a few words.
The one-line description of an ID is generated from its class and arguments
(:func:`cc_envs.core.describe_env`: a TriFinger task describes its blocks, goal, factors and grid), so
a new TriFinger task is its module (which registers it, ``register_task``) plus one row here."""


def make_population_vector(env_id: str, num_envs: int, **kwargs: Any) -> Any:
    """The vector entry point of ``env_id`` (bound with ``functools.partial``, which pickles with the
    spec): :func:`cc_envs.population.population_from_registry`."""
    from cc_envs.population import population_from_registry

    return population_from_registry(env_id, num_envs, **kwargs)


def register_envs() -> None:
    """Register every ID of :data:`ENV_TABLE` with Gymnasium (idempotent)."""
    for env_id, entry in ENV_TABLE.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=entry["entry_point"],
            kwargs=dict(entry["kwargs"]),
            max_episode_steps=entry["max_episode_steps"],
            vector_entry_point=partial(make_population_vector, env_id),
        )
