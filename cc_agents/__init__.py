"""causal-curiosity agents: the CEM planner, experiment discovery, inference and the code wrapper."""

from cc_agents.cem import CEM, CEMResult
from cc_agents.code_wrapper import CausalCode
from cc_agents.discovery import DiscoverySettings, ExperimentNode, ExperimentTree, discover
from cc_agents.inference import infer, infer_population
from cc_agents.metrics import disentanglement, factor_alignment
from cc_envs import __version__

__all__ = [
    "CEM",
    "CEMResult",
    "CausalCode",
    "DiscoverySettings",
    "ExperimentNode",
    "ExperimentTree",
    "__version__",
    "discover",
    "disentanglement",
    "factor_alignment",
    "infer",
    "infer_population",
]
