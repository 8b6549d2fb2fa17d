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

_BLOCK_ENV = "cc_envs.manipulation.block_env:TriFingerBlockEnv"
_EXPERIMENT_STEPS = 198
"""The paper's experiment: 6 actions, each held 33 physics steps of 4 ms (frame_skip 1)."""

ENV_TABLE: dict[str, dict[str, Any]] = {
    "CausalMass-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "mass", "frame_skip": 1, "episode_steps": _EXPERIMENT_STEPS},
        "max_episode_steps": _EXPERIMENT_STEPS,
        "description": "TriFinger + cube; causal factor: block mass 0.1-0.5 kg (grid: 5 masses)",
    },
    "CausalSizeMass-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "size_mass", "frame_skip": 1, "episode_steps": _EXPERIMENT_STEPS},
        "max_episode_steps": _EXPERIMENT_STEPS,
        "description": "TriFinger + cube; factors: mass 0.1-0.5 kg x size 0.05-0.10 m (grid: 30)",
    },
    "CausalShapeSizeMass-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "shape_size_mass", "frame_skip": 1, "episode_steps": _EXPERIMENT_STEPS},
        "max_episode_steps": _EXPERIMENT_STEPS,
        "description": "TriFinger + block; factors: mass x size x shape cube/sphere (grid: 60)",
    },
    "CausalTransferMass-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "transfer_mass", "frame_skip": 10, "episode_steps": 150},
        "max_episode_steps": 150,
        "description": "TriFinger + cube: place and orient at a goal pose; mass 0.1-0.5 kg, tests 0.7/0.75",
    },
    "CausalTransferSizeMass-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "transfer_size_mass", "frame_skip": 10, "episode_steps": 150},
        "max_episode_steps": 150,
        "description": "TriFinger + cube: place and orient at a goal pose; mass x size {0.03, 0.05} m",
    },
    "CausalLifting-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "lifting", "frame_skip": 1, "episode_steps": _EXPERIMENT_STEPS},
        "max_episode_steps": _EXPERIMENT_STEPS,
        "description": "TriFinger + cube: follow a goal that rises 4-8 cm; mass 0.1-0.5 kg (grid: 5)",
    },
    "CausalTravel-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "travel", "frame_skip": 1, "episode_steps": _EXPERIMENT_STEPS},
        "max_episode_steps": _EXPERIMENT_STEPS,
        "description": "TriFinger + cube: follow a goal moving at 0.1 m/s; mass 0.1-0.5 kg (grid: 5)",
    },
    "CausalStackingTower-v0": {
        "entry_point": _BLOCK_ENV,
        "kwargs": {"task": "stacking_tower", "frame_skip": 10, "episode_steps": 250},
        "max_episode_steps": 250,
        "description": "TriFinger + two alike cubes, one light, one heavy: stack a tower (grid: 18 pairs)",
    },
    **{
        f"Causal{body}-v0": {
            "entry_point": f"cc_envs.locomotion.walkers:Causal{body}Env",
            "kwargs": {},
            "max_episode_steps": 1000,
            "description": f"Gymnasium {body}-v5; factor: whole-body mass scale 0.5-1.5 (grid: 10)",
        }
        for body in ("Hopper", "HalfCheetah", "Walker2d", "Ant")
    },
    **{
        f"CausalDMC{name}-v0": {
            "entry_point": "cc_envs.locomotion.dmc:DMCMassEnv",
            "kwargs": {"domain": domain, "task": task},
            "max_episode_steps": 1000,
            "description": f"dm_control {domain}-{task}; factor: whole-body mass scale 0.5-1.5 (grid: 10)",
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
        "description": "Gymnasium Pendulum-v1 swing-up; factors: pole length x mass (grid: 4 x 4 = 16)",
    },
}
"""Env ID -> ``gymnasium.register`` arguments (plus a one-line ``description``)."""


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
