"""Two-cluster splits of a population from its precomputed (N, N) distance matrix.

``kmedoids`` is exhaustive 2-medoids: every pair of medoids is tried and each trajectory joins
the nearer one; the pair with the least total distance wins. O(N^3) arithmetic, deterministic, no
initialisation to go wrong: for N = 60 it is 216,000 additions.
``average`` is agglomerative average linkage cut at two clusters (scipy).
Both return canonical labels: the cluster holding trajectory 0 is cluster 0.
"""

from __future__ import annotations

import numpy as np

from cc_envs.curiosity.scores import identical_groups

CLUSTERINGS = ("kmedoids", "average", "kmeans")
"""Split methods; ``kmeans`` is tslearn's soft-DTW k-means on the raw trajectories (the paper's code)."""


def canonical_labels(labels: np.ndarray) -> np.ndarray:
    """Relabel a 0/1 assignment (N,) so that trajectory 0 is in cluster 0."""
    labels = np.asarray(labels, dtype=np.int64)
    return labels if labels[0] == 0 else 1 - labels


def two_medoids(distances: np.ndarray, min_size: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Exhaustive 2-medoids on a distance matrix (N, N).

    Trajectories that the distances show identically (:func:`~cc_envs.curiosity.scores.
    identical_groups`: at distance 0 from each other and from the same others, e.g. blocks of one
    size left at rest, after the curiosity's resolution) always join the same cluster: each such
    group joins the medoid nearer to the group as a whole. Otherwise a group equidistant from both
    medoids (the middle of three equally spaced sizes) would be cut by rounding noise.

    Parameters
    ----------
    distances
        Symmetric, non-negative, zero diagonal.
    min_size
        Smallest allowed cluster; medoid pairs whose split leaves a smaller cluster are skipped.
        If no pair qualifies, the best unconstrained pair is returned.

    Returns
    -------
    labels
        (N,) int64 in {0, 1}, canonical.
    medoids
        (2,) indices of the medoids of clusters 0 and 1.
    """
    d = np.asarray(distances, dtype=np.float64)
    n = d.shape[0]
    a, b = np.triu_indices(n, k=1)
    # (pairs, N): whether each trajectory is nearer to medoid b than to medoid a.
    nearer = d[b] - d[a]
    groups = identical_groups(d)
    if len(groups) < n:
        member = np.zeros((n, len(groups)))
        for g, rows in enumerate(groups):
            member[rows, g] = 1.0
        nearer = (nearer @ member) @ member.T  # each trajectory carries its group's sum
    to_b = nearer < 0
    cost = np.where(to_b, d[b], d[a]).sum(axis=1)
    sizes_b = to_b.sum(axis=1)
    ok = (sizes_b >= min_size) & (n - sizes_b >= min_size)
    best = int(np.argmin(np.where(ok, cost, np.inf))) if ok.any() else int(np.argmin(cost))
    labels = to_b[best].astype(np.int64)
    medoids = np.array([a[best], b[best]])
    if labels[0] == 1:
        labels, medoids = 1 - labels, medoids[::-1].copy()
    return labels, medoids


def average_linkage(distances: np.ndarray) -> np.ndarray:
    """Average-linkage agglomerative clustering cut at two clusters; canonical labels (N,)."""
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    condensed = squareform(np.asarray(distances, dtype=np.float64), checks=False)
    tree = linkage(condensed, method="average")
    return canonical_labels(fcluster(tree, t=2, criterion="maxclust") - 1)


def medoids_of(distances: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The medoid (least total distance to its cluster) of clusters 0 and 1, (2,) indices."""
    d = np.asarray(distances)
    out = []
    for k in (0, 1):
        members = np.flatnonzero(labels == k)
        if members.size == 0:
            out.append(-1)
            continue
        within = d[np.ix_(members, members)].sum(axis=1)
        out.append(int(members[np.argmin(within)]))
    return np.array(out)
