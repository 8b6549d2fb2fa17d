"""causal-curiosity agents: the CEM planner, experiment discovery, inference and the code wrapper.

The names below load on first use (PEP 562), so that ``import cc_agents.cli`` -- every
``causal-curiosity`` command -- pays only for what its sub-command needs, not for SciPy, numba and
the discovery stack (``causal-curiosity envs`` needs none of them).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cc_agents._lazy import lazy_exports
from cc_envs import __version__

if TYPE_CHECKING:
    from cc_agents.cem import CEM, CEMResult
    from cc_agents.code_wrapper import CausalCode
    from cc_agents.discovery import DiscoverySettings, ExperimentNode, ExperimentTree, discover
    from cc_agents.inference import infer, infer_population
    from cc_agents.metrics import disentanglement, factor_alignment

_EXPORTS = {
    "CEM": "cc_agents.cem",
    "CEMResult": "cc_agents.cem",
    "CausalCode": "cc_agents.code_wrapper",
    "DiscoverySettings": "cc_agents.discovery",
    "ExperimentNode": "cc_agents.discovery",
    "ExperimentTree": "cc_agents.discovery",
    "discover": "cc_agents.discovery",
    "infer": "cc_agents.inference",
    "infer_population": "cc_agents.inference",
    "disentanglement": "cc_agents.metrics",
    "factor_alignment": "cc_agents.metrics",
}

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


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
