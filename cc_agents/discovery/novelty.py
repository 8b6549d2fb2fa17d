"""The novelty term: how much of a split below the root a reference already shows."""

from __future__ import annotations

import math

import numpy as np

from cc_agents.discovery.settings import NOVELTY_MEASURES, NOVELTY_RESOLUTION
from cc_envs.curiosity.curiosity import CuriosityResult
from cc_envs.curiosity.scores import (
    group_dependence,
    neighbour_agreement,
    neighbourhood_dependence,
    silhouette_score,
)


def novelty_score(
    outcome: CuriosityResult,
    references: list[np.ndarray] | None,
    weight: float,
    min_size: int,
    measure: str = "dependence",
) -> float:
    """The score of a split below the root with the novelty term (see ``DiscoverySettings.novelty``).

    Parameters
    ----------
    outcome
        The curiosity's result for one plan at the node (its labels and (n, n) distances).
    references
        (n, n) distances of each reference among the node's n envs (the rest rollout, or each
        ancestor's experiment); the one that shows the split most counts. Distances up to
        ``NOVELTY_RESOLUTION`` x the mean of ``outcome.distances`` count as 0. None at the root
        (the curiosity's own score); empty below the root scores the silhouette alone.
    weight
        ``novelty``; 0 returns ``outcome.score`` unchanged.
    min_size
        The node's smallest non-degenerate cluster (also the neighbourhood size of
        ``"dependence"`` and ``"neighbours"``).
    measure
        ``novelty_measure``: how much a reference already shows the split.

    Raises
    ------
    ValueError
        For an unknown ``measure``.
    """
    if weight == 0 or references is None:
        return outcome.score
    own = silhouette_score(outcome.distances, outcome.labels, min_size)
    if not math.isfinite(own) or not references:
        return own
    references = [at_resolution(d, outcome.distances) for d in references]
    if measure == "neighbours":
        seen = max(2.0 * neighbour_agreement(d, outcome.labels, min_size) - 1.0 for d in references)
    elif measure == "dependence":
        seen = max(neighbourhood_dependence(d, outcome.labels, min_size) for d in references)
    elif measure == "silhouette":
        seen = max(silhouette_score(d, outcome.labels, 1) for d in references)
    elif measure == "groups":
        seen = max(
            max(silhouette_score(d, outcome.labels, 1), group_dependence(d, outcome.labels, max(min_size, 2)))
            for d in references
        )
    else:
        raise ValueError(f"unknown novelty_measure {measure!r}; choose one of {NOVELTY_MEASURES}")
    return own - weight * max(seen, 0.0)


def at_resolution(reference: np.ndarray, experiment: np.ndarray) -> np.ndarray:
    """``reference`` distances with those up to ``NOVELTY_RESOLUTION`` x the mean distance of the
    ``experiment`` (both (n, n), among the same envs) set to 0."""
    n = len(experiment)
    resolution = NOVELTY_RESOLUTION * experiment[np.triu_indices(n, 1)].mean()
    return np.where(reference <= resolution, 0.0, reference)


def imbalance(labels: np.ndarray) -> float:
    """1 - 4 p (1 - p) for the fraction p of ``labels`` (n,) that are 1: 0 for an even split, 0.25
    for 1:3 (the balance term's charge per unit of ``balance``)."""
    p = float(np.mean(labels))
    return 1.0 - 4.0 * p * (1.0 - p)


def balance_charge(labels: np.ndarray, minority: float = 0.5) -> float:
    """The balance term's charge per unit of ``balance``: :func:`imbalance` of ``labels`` (n,) less
    that of a split with the fraction ``minority`` on its smaller side, never below 0."""
    free = 1.0 - 4.0 * minority * (1.0 - minority)
    return max(imbalance(labels) - free, 0.0)
