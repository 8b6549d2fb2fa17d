"""Classic-control envs with hidden causal factors (pure NumPy dynamics, no simulator)."""

from cc_envs.classic.pendulum import (
    PENDULUM_FACTORS,
    PENDULUM_GRID_LENGTHS,
    PENDULUM_GRID_MASSES,
    CausalPendulumEnv,
    pendulum_batched_rollout,
)

__all__ = [
    "PENDULUM_FACTORS",
    "PENDULUM_GRID_LENGTHS",
    "PENDULUM_GRID_MASSES",
    "CausalPendulumEnv",
    "pendulum_batched_rollout",
]
