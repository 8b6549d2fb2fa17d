"""Experiment discovery (the paper's Algorithm 1) and the experiment tree it builds.

:func:`discover` runs the CEM planner with the causal-curiosity score as its objective: it finds
an open-loop plan whose outcome splits the population in two, assigns each env a bit, and (for
``levels > 1``) recurses into each half with a new experiment. The result is an
:class:`ExperimentTree`: per node the plan, the clustering model, the envs and their bits.

Modules: :mod:`~cc_agents.discovery.settings` (:class:`DiscoverySettings`, the novelty choices),
:mod:`~cc_agents.discovery.novelty` (the novelty term), :mod:`~cc_agents.discovery.tree` (the tree
and its JSON file), :mod:`~cc_agents.discovery.loop` (:func:`discover` and resuming).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from cc_agents._lazy import lazy_exports

if TYPE_CHECKING:
    from cc_agents.discovery.loop import discover
    from cc_agents.discovery.novelty import novelty_score
    from cc_agents.discovery.settings import (
        NOVELTY_MEASURES,
        NOVELTY_REFERENCES,
        NOVELTY_RESOLUTION,
        DiscoverySettings,
    )
    from cc_agents.discovery.tree import (
        GRADED_CODE,
        GRADED_NOT_SPLIT,
        TREE_FORMAT,
        TREE_VERSION,
        ExperimentNode,
        ExperimentTree,
    )

_EXPORTS = {
    "discover": "cc_agents.discovery.loop",
    "novelty_score": "cc_agents.discovery.novelty",
    "NOVELTY_MEASURES": "cc_agents.discovery.settings",
    "NOVELTY_REFERENCES": "cc_agents.discovery.settings",
    "NOVELTY_RESOLUTION": "cc_agents.discovery.settings",
    "DiscoverySettings": "cc_agents.discovery.settings",
    "GRADED_CODE": "cc_agents.discovery.tree",
    "GRADED_NOT_SPLIT": "cc_agents.discovery.tree",
    "TREE_FORMAT": "cc_agents.discovery.tree",
    "TREE_VERSION": "cc_agents.discovery.tree",
    "ExperimentNode": "cc_agents.discovery.tree",
    "ExperimentTree": "cc_agents.discovery.tree",
}

__all__ = [
    "GRADED_CODE",
    "GRADED_NOT_SPLIT",
    "NOVELTY_MEASURES",
    "NOVELTY_REFERENCES",
    "NOVELTY_RESOLUTION",
    "TREE_FORMAT",
    "TREE_VERSION",
    "DiscoverySettings",
    "ExperimentNode",
    "ExperimentTree",
    "discover",
    "novelty_score",
]


_lazy_getattr, __dir__ = lazy_exports(__name__, _EXPORTS, globals())


def __getattr__(name: str) -> Any:
    # The tree file's JSON helpers, exported here before: they live in cc_agents.discovery.tree.
    if name in ("finite_or_none", "format_code", "json_ready_history"):
        import warnings

        from cc_agents.discovery import tree

        warnings.warn(
            f"cc_agents.discovery.{name} is deprecated: import it from cc_agents.discovery.tree",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(tree, name)
    return _lazy_getattr(name)
