"""causal-curiosity environments: causal factors and the simulated scenes.

Importing this package registers every env ID of :mod:`registrations` with Gymnasium.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

# First, before any module that imports MuJoCo: MuJoCo reads MUJOCO_GL when it is imported.
from cc_envs.headless import HEADLESS  # noqa: F401

# isort: split
import registrations
from cc_envs.core import CausalEnv, CEMSettings
from cc_envs.factors import Factor, FactorSpace, FactorValue
from cc_envs.population import Population, Trajectories, make_population
from cc_envs.rollout import RolloutEngine

try:
    __version__ = version("causal-curiosity")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

registrations.register_envs()

__all__ = [
    "CEMSettings",
    "CausalEnv",
    "Factor",
    "FactorSpace",
    "FactorValue",
    "Population",
    "RolloutEngine",
    "Trajectories",
    "__version__",
    "make_population",
]
