"""Scores of a two-cluster split: how cleanly the experiment separated the population.

- ``paper``: the seed's Eq. "implementation distance cost": the smallest distance between the
  clusters minus the largest distance inside each cluster.
- ``silhouette``: the mean silhouette coefficient on the precomputed distances (the paper's code
  uses tslearn's silhouette with DTW).

A degenerate split (a cluster smaller than ``min_size``, by default empty or a singleton) scores
:data:`WORST_SCORE`: the paper's score gives a one-env cluster no intra-cluster penalty, so an
optimiser would happily split off a single outlier.
"""

from __future__ import annotations

import math

import numpy as np

SCORES = ("paper", "silhouette")
WORST_SCORE = -math.inf
"""Score of a degenerate split."""


def _check(distances: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(distances, dtype=np.float64)
    labels = np.asarray(labels)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or labels.shape != (d.shape[0],):
        raise ValueError(f"need an (N, N) distance matrix and (N,) labels, got {d.shape} and {labels.shape}")
    return d, labels


def is_degenerate(labels: np.ndarray, min_size: int = 2) -> bool:
    """Whether either cluster of a 0/1 labelling (N,) has fewer than ``min_size`` members."""
    ones = int(np.sum(labels))
    return min(ones, len(labels) - ones) < min_size


def paper_score(distances: np.ndarray, labels: np.ndarray, min_size: int = 2) -> float:
    """min inter-cluster distance - max intra-cluster distance of cluster 0 - that of cluster 1."""
    d, labels = _check(distances, labels)
    if is_degenerate(labels, min_size):
        return WORST_SCORE
    in0, in1 = labels == 0, labels == 1
    inter = d[np.ix_(in0, in1)].min()
    return float(inter - d[np.ix_(in0, in0)].max() - d[np.ix_(in1, in1)].max())


def silhouette_values(distances: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The silhouette (b - a) / max(a, b) of each of the N trajectories (N,), from precomputed
    distances; as in scikit-learn, a trajectory alone in its cluster has 0."""
    d, labels = _check(distances, labels)
    values = np.zeros(len(labels))
    for k in (0, 1):
        own, other = labels == k, labels != k
        n_own = own.sum()
        if n_own < 2:
            continue
        a = d[np.ix_(own, own)].sum(axis=1) / (n_own - 1)
        b = d[np.ix_(own, other)].mean(axis=1)
        denominator = np.maximum(a, b)
        values[own] = np.divide(b - a, denominator, out=np.zeros_like(a), where=denominator > 0)
    return values


def silhouette_score(distances: np.ndarray, labels: np.ndarray, min_size: int = 2) -> float:
    """Mean silhouette over all N trajectories (:func:`silhouette_values`); :data:`WORST_SCORE`
    for a degenerate split."""
    d, labels = _check(distances, labels)
    if is_degenerate(labels, min_size):
        return WORST_SCORE
    return float(silhouette_values(d, labels).mean())


def score_split(distances: np.ndarray, labels: np.ndarray, score: str = "paper", min_size: int = 2) -> float:
    """Dispatch to :func:`paper_score` or :func:`silhouette_score` by name."""
    if score == "paper":
        return paper_score(distances, labels, min_size)
    if score == "silhouette":
        return silhouette_score(distances, labels, min_size)
    raise ValueError(f"unknown score {score!r}; choose one of {SCORES}")


def _nearest(distances: np.ndarray, labels: np.ndarray, k: int, caller: str) -> tuple[np.ndarray, np.ndarray]:
    """Checked labels (N,) and the (N, N) boolean matrix of each trajectory's ``k`` nearest others
    (ties at the k-th distance all included, itself excluded)."""
    d, labels = _check(distances, labels)
    n = len(labels)
    if not 1 <= k < n:
        raise ValueError(f"k must be in [1, {n - 1}], got {k}")
    if is_degenerate(labels, 1):
        raise ValueError(f"{caller} needs both labels present")
    d = d.copy()
    np.fill_diagonal(d, np.inf)
    kth = np.partition(d, k - 1, axis=1)[:, k - 1 : k]
    return labels, d <= kth


def neighbour_agreement(distances: np.ndarray, labels: np.ndarray, k: int) -> float:
    """How well ``distances`` predict ``labels``: the balanced leave-one-out agreement of each
    trajectory's label with its ``k`` nearest neighbours' (ties at the k-th distance all count).

    Returns the mean over the two labels of the mean fraction of neighbours sharing the label, in
    [0, 1]: about 0.5 when the distances carry no information about the labels, 1 when every
    trajectory's nearest neighbours share its label. Only ranks of distances matter, so it is
    scale-free, and unlike the silhouette it also sees a labelling that the distances determine
    without forming two clusters (e.g. the middle one of three sizes against the other two).

    Parameters
    ----------
    distances
        (N, N) symmetric distances.
    labels
        (N,) 0/1 labels with both labels present.
    k
        Neighbours per trajectory, 1 <= k < N.
    """
    labels, near = _nearest(distances, labels, k, "neighbour_agreement")
    same = labels[:, None] == labels[None, :]
    fraction = (near & same).sum(axis=1) / near.sum(axis=1)
    return float(np.mean([fraction[labels == c].mean() for c in (0, 1)]))


def neighbourhood_dependence(distances: np.ndarray, labels: np.ndarray, k: int) -> float:
    """How strongly a labelling depends on what ``distances`` show: the correlation ratio of the
    labels with their neighbourhoods.

    Each trajectory's label is averaged over its neighbourhood (itself and its ``k`` nearest
    neighbours, ties at the k-th distance all included), ``f = W x``, and the result is
    ``sqrt(sum((f - mean(x))**2) / sum((x - mean(x))**2))`` in [0, 1]: 1 when every neighbourhood
    is pure (the distances determine the labels), 0 when every neighbourhood holds the labels in
    the population's proportion (the labels are independent of what the distances show, e.g. a
    mass split that takes the same masses at every size when the distances show only size).

    Unlike :func:`neighbour_agreement`, which asks whether neighbours share labels, this asks
    whether the label *proportion* changes from one neighbourhood to another, so it also charges a
    split whose threshold on another factor moves with what the distances show (two of five
    masses light among small blocks, three among big ones: 0.19 on a 3 x 5 grid). Only ranks of
    distances matter (scale-free).

    Parameters
    ----------
    distances
        (N, N) symmetric distances.
    labels
        (N,) 0/1 labels with both labels present.
    k
        Neighbours per trajectory besides itself, 1 <= k < N.
    """
    labels, near = _nearest(distances, labels, k, "neighbourhood_dependence")
    n = len(labels)
    np.fill_diagonal(near, True)
    # In integer counts, so that a neighbourhood in the population's proportion gives exactly 0:
    # N (f_i - mean) m_i = N ones_i - N_ones m_i, and sum((x - mean)^2) = N_ones (N - N_ones) / N.
    ones = int(labels.sum())
    size = near.sum(axis=1)
    excess = (n * (near @ labels.astype(np.int64)) - ones * size) / size
    return float(np.sqrt(np.sum(excess**2) / (n * ones * (n - ones))))


def identical_groups(distances: np.ndarray) -> list[np.ndarray]:
    """The groups of trajectories that ``distances`` (N, N) show identically: each group's members
    are at distance 0 from each other and from the same others (equal zero patterns), so ties that
    only chain (a ~ b ~ c with a, c apart) do not merge. Index arrays, largest first."""
    d = np.asarray(distances, dtype=np.float64)
    zero = d == 0.0
    np.fill_diagonal(zero, True)
    _, inverse = np.unique(zero, axis=0, return_inverse=True)
    groups = [np.flatnonzero(inverse.ravel() == g) for g in range(inverse.max() + 1)]
    return sorted(groups, key=len, reverse=True)


def group_dependence(distances: np.ndarray, labels: np.ndarray, min_group: int) -> float:
    """How strongly a labelling depends on what ``distances`` show, judged only where they show
    several trajectories identically: the correlation ratio of the labels over the
    :func:`identical_groups` of at least ``min_group`` members, in [0, 1].

    On a grid, where the resting heights show one value per size, the groups are the sizes and
    this is :func:`neighbourhood_dependence` with those neighbourhoods: 0 for a mass split that
    takes the same masses at every size, 0.19 for one whose threshold moves by one mass at one of
    three sizes, 1 for a split by size (the middle size against the other two too). Among sampled
    factors nearly every trajectory is its own group, so a labelling that happens to follow the
    sizes (a few light blocks of middle size) is not charged; 0 when no group is large enough.

    Parameters
    ----------
    distances
        (N, N) symmetric distances (apply the resolution first: only exact zeros tie).
    labels
        (N,) 0/1 labels.
    min_group
        Smallest group that counts, >= 2.
    """
    d, labels = _check(distances, labels)
    if min_group < 2:
        raise ValueError(f"min_group must be >= 2, got {min_group}")
    groups = [g for g in identical_groups(d) if len(g) >= min_group]
    if not groups:
        return 0.0
    members = np.concatenate(groups)
    x = labels[members].astype(np.float64)
    mean = x.mean()
    total = float(np.sum((x - mean) ** 2))
    if total == 0.0:
        return 0.0
    between = sum(len(g) * (labels[g].mean() - mean) ** 2 for g in groups)
    return float(np.sqrt(between / total))
