"""A node's split by consensus: of the good experiments, the one whose split the others agree with.

``DiscoverySettings.split_choice = "consensus"`` keeps every plan a node's CEM scored. Of those
within ``consensus_margin`` of the best score, the node takes the plan whose split agrees most with
the others' (the mean adjusted Rand index), the best score breaking ties. A split along one factor
is shown by many different experiments (any push that the size changes splits by size), a split
of an interaction cell by few: among splits that score about as well, the one most experiments
reproduce is the likelier to be a factor's.
"""

from __future__ import annotations

import numpy as np


def adjusted_rand(labels: np.ndarray) -> np.ndarray:
    """(K, K) adjusted Rand index between every pair of K binary splits ``labels`` (K, n) of n envs
    (1 for the same partition, whichever side is called 1; about 0 for unrelated ones)."""
    one = np.asarray(labels, dtype=np.float64)
    zero = 1.0 - one
    n = one.shape[1]

    def pairs(x: np.ndarray) -> np.ndarray:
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
