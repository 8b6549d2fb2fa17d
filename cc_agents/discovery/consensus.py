"""A node's split by agreement: of the good experiments, the one whose split other experiments show.

A split along one factor is shown by many different experiments (any push that the size changes
splits by size), a split of an interaction cell by few: among splits that score about as well, the
one most experiments reproduce is the likelier to be a factor's. Both choices keep every plan a
node's CEM scored; the candidates are those within ``consensus_margin`` of the best score, and the
best score breaks ties.

- ``split_choice="consensus"`` (:func:`consensus_choice`): the candidate whose split agrees most
  (mean adjusted Rand index) with the other candidates'. The candidates come mostly from the CEM's
  later iterations, which sample around its elites: they are variations of a few experiments.
- ``split_choice="support"`` (:func:`support_choice`): the voters are the plans of the CEM's first
  iteration, drawn uniformly over the action bounds and so independent experiments. Each votes
  for the candidates by its agreement with them, weighted by its own score (nothing for a
  score <= 0: an experiment that shows nothing new, or shows it badly, has no say).

The crossing charge (``DiscoverySettings.crossing``, :func:`crossing_charge`) asks the same
independent experiments a different question. Two splits along one factor are nested (two
thresholds of the mass) or equal, two splits along different factors are independent (in a grid,
or among factors drawn independently); a split along a combination of two factors (the light *and*
small blocks) crosses both factors' splits while depending on them. :func:`crossing` measures
that, and the charge is its mean over the independent experiments, weighted by their scores.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def adjusted_rand(labels: np.ndarray) -> np.ndarray:
    """(K, K) adjusted Rand index between every pair of K binary splits ``labels`` (K, n) of n envs
    (1 for the same partition, whichever side is called 1; about 0 for unrelated ones)."""
    one = np.asarray(labels, dtype=np.float64)
    zero = 1.0 - one
    n = one.shape[1]

    def pairs(x: Any) -> Any:  # an array, or a float for the whole population
        return x * (x - 1.0) / 2.0

    together = sum(pairs(a @ b.T) for a in (one, zero) for b in (one, zero))
    sides = pairs(one.sum(axis=1)) + pairs(zero.sum(axis=1))
    expected = np.outer(sides, sides) / pairs(float(n))
    most = (sides[:, None] + sides[None, :]) / 2.0
    span = most - expected
    with np.errstate(divide="ignore", invalid="ignore"):
        index = np.where(span > 0, (together - expected) / np.where(span > 0, span, 1.0), 0.0)
    return index


def consensus_choice(scores: np.ndarray, labels: np.ndarray, margin: float) -> int:
    """The index of the chosen experiment among K scored ones (``scores`` (K,), all finite, and
    their splits ``labels`` (K, n)): of those within ``margin`` of the best score, the one whose
    split has the highest mean adjusted Rand index with the others'; ties go to the higher score."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) == 0 or len(scores) != len(labels):
        raise ValueError("consensus_choice needs one score per split, at least one")
    candidates = np.flatnonzero(scores >= scores.max() - margin)
    if len(candidates) < 3:
        return int(candidates[np.argmax(scores[candidates])])
    agreement = (adjusted_rand(np.asarray(labels)[candidates]).sum(axis=1) - 1.0) / (len(candidates) - 1)
    # lexsort sorts by its last key first: agreement, then score, both descending.
    order = np.lexsort((-scores[candidates], -np.round(agreement, 12)))
    return int(candidates[order[0]])


def support_choice(
    scores: np.ndarray,
    labels: np.ndarray,
    voter_scores: np.ndarray,
    voter_labels: np.ndarray,
    margin: float,
) -> int:
    """The index of the chosen experiment among K scored ones (``scores`` (K,), all finite, with
    splits ``labels`` (K, n)): of those within ``margin`` of the best score, the one with the most
    support from the V independent experiments ``voter_labels`` (V, n), each weighing its adjusted
    Rand index with the candidate (0 if below chance) by ``max(voter_score, 0)``. Without a
    positive voter, or with a single candidate, the best score wins; ties go to the higher score."""
    scores = np.asarray(scores, dtype=np.float64)
    voter_scores = np.asarray(voter_scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) == 0 or len(scores) != len(labels):
        raise ValueError("support_choice needs one score per split, at least one")
    if voter_scores.ndim != 1 or len(voter_scores) != len(voter_labels):
        raise ValueError("support_choice needs one score per voter split")
    candidates = np.flatnonzero(scores >= scores.max() - margin)
    weights = np.maximum(voter_scores, 0.0)
    if len(candidates) < 2 or not weights.sum() > 0:
        return int(candidates[np.argmax(scores[candidates])])
    both = np.concatenate([np.asarray(labels)[candidates], np.asarray(voter_labels)])
    agreement = adjusted_rand(both)[: len(candidates), len(candidates) :]
    support = np.maximum(agreement, 0.0) @ weights  # a voter that disagrees gives nothing
    order = np.lexsort((-scores[candidates], -np.round(support, 12)))
    return int(candidates[order[0]])


def crossing(labels: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(K, V) how much each of K binary splits ``labels`` (K, n) crosses each of V splits ``others``
    (V, n) of the same n envs while depending on it: 4 d r, with r the smallest ratio of a cell of
    their 2 x 2 table to its count under independence (at most 1) and d the correlation |phi| of
    the two splits' bits beyond chance, (|phi| - c) / (1 - c) and never below 0, where
    c = sqrt(2 / (pi (n - 1))) is the mean |phi| of independent splits. 0 for equal or nested splits
    (a cell is empty) and for splits no more correlated than chance; below 1, highest for two even
    splits that agree on about 3 of every 4 envs. A split with one side empty crosses nothing."""
    a = np.asarray(labels, dtype=np.float64)
    b = np.asarray(others, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(
            f"crossing needs (K, n) and (V, n) splits of the same envs, got {a.shape} and {b.shape}"
        )
    n = a.shape[1]
    a1, b1 = a.sum(axis=1)[:, None], b.sum(axis=1)[None, :]
    a0, b0 = n - a1, n - b1
    n11 = a @ b.T
    cells = np.stack([n11, a1 - n11, b1 - n11, n - a1 - b1 + n11])  # 11, 10, 01, 00
    margins = np.stack([a1 * b1, a1 * b0, a0 * b1, a0 * b0]) / n  # each cell's count if independent
    product = a1 * a0 * b1 * b0
    chance = math.sqrt(2.0 / (math.pi * max(n - 1, 1)))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.abs(cells[0] * cells[3] - cells[1] * cells[2]) / np.sqrt(product)
        beyond = np.maximum(phi - chance, 0.0) / (1.0 - chance) if chance < 1 else np.zeros_like(phi)
        ratio = np.minimum((cells / margins).min(axis=0), 1.0)
    return np.where(product > 0, 4.0 * beyond * ratio, 0.0)


def crossing_charge(labels: np.ndarray, voter_labels: np.ndarray, voter_scores: np.ndarray) -> np.ndarray:
    """(K,) the crossing charge per unit of ``crossing`` of K splits ``labels`` (K, n): their
    :func:`crossing` with the V independent experiments' splits ``voter_labels`` (V, n), averaged
    with the weights ``max(voter_scores, 0)`` (V,); 0 without a positive weight."""
    weights = np.maximum(np.asarray(voter_scores, dtype=np.float64), 0.0)
    if weights.ndim != 1 or len(weights) != len(voter_labels):
        raise ValueError("crossing_charge needs one score per voter split")
    labels = np.asarray(labels)
    if not weights.sum() > 0:
        return np.zeros(len(labels))
    return crossing(labels, np.asarray(voter_labels)) @ weights / weights.sum()
