"""Experiment discovery (the paper's Algorithm 1) and the experiment tree it builds.

:func:`discover` runs the CEM planner with the causal-curiosity score as its objective: it finds
an open-loop plan whose outcome splits the population in two, assigns each env a bit, and (for
``levels > 1``) recurses into each half with a new experiment. The result is an
:class:`ExperimentTree`: per node the plan, the clustering model, the envs and their bits.

Modules: :mod:`~cc_agents.discovery.settings` (:class:`DiscoverySettings`, the novelty choices),
:mod:`~cc_agents.discovery.novelty` (the novelty term), :mod:`~cc_agents.discovery.tree` (the tree
and its JSON file), :mod:`~cc_agents.discovery.loop` (:func:`discover` and resuming).
"""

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


def __getattr__(name: str) -> object:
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
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
