"""causal-curiosity agents: the CEM planner and experiment discovery."""

from cc_agents.cem import CEM, CEMResult
from cc_agents.discovery import DiscoverySettings, ExperimentNode, ExperimentTree, discover
from cc_agents.metrics import factor_alignment
from cc_envs import __version__

__all__ = [
    "CEM",
    "CEMResult",
    "DiscoverySettings",
    "ExperimentNode",
    "ExperimentTree",
    "__version__",
    "discover",
    "factor_alignment",
]
