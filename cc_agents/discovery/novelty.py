"""The novelty term: how much of a split below the root a reference already shows."""

from __future__ import annotations

import hashlib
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
    elif measure in ("groups", "groups_beyond_chance"):

        def clustered(d: np.ndarray) -> float:
            value = silhouette_score(d, outcome.labels, 1)
            if measure == "groups_beyond_chance":
                value = _beyond(value, chance_silhouette(d, outcome.labels))
            return value

        seen = max(
            max(clustered(d), group_dependence(d, outcome.labels, max(min_size, 2))) for d in references
        )
    else:
        raise ValueError(f"unknown novelty_measure {measure!r}; choose one of {NOVELTY_MEASURES}")
    return own - weight * max(seen, 0.0)


CHANCE_DRAWS = 200
"""Random splits per split size behind :func:`chance_silhouette`."""
_CHANCE: dict[tuple[int, int, str], float] = {}
""":func:`chance_silhouette`'s cache, by node size, smaller side and the distances' digest."""


def _beyond(value: float, chance: float) -> float:
    """``value`` counted beyond ``chance`` on a scale that still ends at 1."""
    return max(value - chance, 0.0) / (1.0 - chance) if chance < 1 else 0.0


def chance_silhouette(distances: np.ndarray, labels: np.ndarray) -> float:
    """The 95th percentile of the silhouette on ``distances`` (n, n) of ``CHANCE_DRAWS`` random
    splits with as many envs on each side as ``labels`` (n,); deterministic (a fixed generator),
    and cached by the distances and the split size."""
    n, ones = len(labels), int(np.sum(labels))
    digest = hashlib.sha1(np.ascontiguousarray(distances, dtype=np.float64).tobytes()).hexdigest()
    key = (n, min(ones, n - ones), digest)
    if key not in _CHANCE:
        if len(_CHANCE) > 100_000:  # one entry per reference and split size; keep it bounded
            _CHANCE.clear()
        rng = np.random.default_rng(0)
        split = np.zeros(n, dtype=int)
        split[: key[1]] = 1
        draws = [silhouette_score(distances, rng.permutation(split), 1) for _ in range(CHANCE_DRAWS)]
        finite = [v for v in draws if math.isfinite(v)]
        _CHANCE[key] = float(np.percentile(finite, 95)) if finite else 0.0
    return _CHANCE[key]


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
