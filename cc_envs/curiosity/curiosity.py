"""The causal-curiosity score of one experiment: distances, a two-cluster split, and its score.

:class:`CausalCuriosity` bundles the metric, the clustering, the score and the feature selection.
``evaluate`` takes the features of one plan's trajectories in every sub-env, (N, T, F), and returns
a :class:`CuriosityResult` with the score, the 0/1 labels and a :class:`ClusterModel` that assigns
new trajectories (the learnt clustering model of the paper's Algorithm 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from cc_envs.checks import check_int
from cc_envs.curiosity.clustering import (
    CLUSTERINGS,
    average_linkage,
    canonical_labels,
    medoids_of,
    two_medoids,
)
from cc_envs.curiosity.distances import METRICS, cross_distances, pairwise_distances, resolution_distance
from cc_envs.curiosity.scores import SCORES, WORST_SCORE, score_split


@dataclass(frozen=True)
class ClusterModel:
    """Assigns trajectories to the nearer of two centres (cluster 0 or 1).

    Attributes
    ----------
    centers
        (2, T, F): the medoids (or the soft-DTW barycentres of k-means) of clusters 0 and 1.
    metric, gamma
        The distance used to compare a trajectory with the centres.
    """

    centers: np.ndarray
    metric: str
    gamma: float

    def assign(self, trajectories: np.ndarray) -> np.ndarray:
        """Bits (M,) int64 of trajectories (M, T, F) or (T, F)."""
        x = self._checked(trajectories)
        d = cross_distances(x, self.centers, metric=self.metric, gamma=self.gamma)
        return (d[:, 1] < d[:, 0]).astype(np.int64)

    def grade(self, trajectories: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bits (M,) int64, the same as :meth:`assign`, and graded values (M,) float64.

        The graded value of a trajectory x is its root-mean-square distance to the two centres, in
        units of the centres' separation, signed by the bit::

            g(x) = (2 bit - 1) * sqrt((d(x, c0)^2 + d(x, c1)^2) / d(c0, c1)^2)

        with ``d`` the model's distance (the square root of the soft-DTW divergence for the
        soft-DTW metrics, whose values are in squared units; DTW and Euclidean as they are). So
        g = -1 at centre 0 and +1 at centre 1, ``g > 0`` exactly where the bit is 1, and ``|g|``
        grows without bound as an outcome lies farther from both centres -- beyond the heavy
        cluster, say. In a Euclidean space ``d(x, c0)^2 + d(x, c1)^2 = 2 |x - m|^2 + d(c0, c1)^2 / 2``
        (m the centres' midpoint): ``|g|`` is a distance from the midpoint, and at least ``1/sqrt 2``
        where the distance obeys the triangle inequality; it is 0 only if x equals both centres.
        Why this form and not a projection on the centres' axis: docs/method.md#graded-codes.
        If the two centres coincide (a degenerate split) every ``|g|`` is 1.
        """
        x = self._checked(trajectories)
        d = cross_distances(x, self.centers, metric=self.metric, gamma=self.gamma)
        bits = (d[:, 1] < d[:, 0]).astype(np.int64)
        squared = self._squared_distances(x, d)
        separation = float(self._squared_distances(self.centers[:1], None, self.centers[1:])[0, 0])
        sign = 2.0 * bits - 1.0
        if separation <= 0.0:
            return bits, sign
        return bits, sign * np.sqrt(squared.sum(axis=1) / separation)

    def _squared_distances(
        self, x: np.ndarray, d: np.ndarray | None, to: np.ndarray | None = None
    ) -> np.ndarray:
        """Squared distances (M, K) of ``x`` to ``to`` (default: the centres), from ``d`` where the
        model's metric already gives them."""
        to = self.centers if to is None else to
        if self.metric in ("dtw", "euclidean"):
            d = cross_distances(x, to, metric=self.metric, gamma=self.gamma) if d is None else d
            return d**2
        if self.metric == "softdtw_divergence" and d is not None:
            return np.maximum(d, 0.0)
        # Raw soft-DTW (the paper's k-means) is not a distance: its divergence is.
        return np.maximum(cross_distances(x, to, metric="softdtw_divergence", gamma=self.gamma), 0.0)

    def _checked(self, trajectories: np.ndarray) -> np.ndarray:
        x = np.asarray(trajectories, dtype=np.float64)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or x.shape[2] != self.centers.shape[2]:
            raise ValueError(
                f"trajectories must be (M, T, {self.centers.shape[2]}) features, got {np.shape(trajectories)}"
            )
        return x

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (floats written exactly)."""
        return {"centers": self.centers.tolist(), "metric": self.metric, "gamma": self.gamma}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ClusterModel:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` for malformed data."""
        centers = np.asarray(data["centers"], dtype=np.float64)
        if centers.ndim != 3 or centers.shape[0] != 2:
            raise ValueError(f"cluster centres must have shape (2, T, F), got {centers.shape}")
        if data["metric"] not in METRICS:
            raise ValueError(f"unknown metric {data['metric']!r} in cluster model")
        return cls(centers=centers, metric=str(data["metric"]), gamma=float(data["gamma"]))


@dataclass(frozen=True)
class CuriosityResult:
    """Outcome of :meth:`CausalCuriosity.evaluate` for one plan.

    Attributes
    ----------
    score
        The curiosity score (``-inf`` for a degenerate split).
    labels
        (N,) int64 bits, canonical: trajectory 0 is in cluster 0.
    distances
        (N, N) distances the split was computed from (the metric of the curiosity).
    model
        Assigns new trajectories to the two clusters.
    """

    score: float
    labels: np.ndarray
    distances: np.ndarray
    model: ClusterModel


@dataclass(frozen=True)
class CausalCuriosity:
    """Metric + clustering + score + features: the intrinsic reward of one experiment.

    Parameters
    ----------
    metric
        Trajectory distance: ``"softdtw_divergence"``, ``"softdtw"``, ``"dtw"`` or ``"euclidean"``.
    gamma
        Soft-DTW smoothing, in the units of the squared features (m^2 for positions).
    clustering
        ``"kmedoids"`` (exhaustive 2-medoids on the distance matrix), ``"average"`` (average
        linkage) or ``"kmeans"`` (tslearn soft-DTW k-means on the raw trajectories, the paper's code).
    score
        ``"silhouette"`` (the default: the mean silhouette, scale-free; the paper's code) or
        ``"paper"`` (the paper's equation: min inter - max intra of each cluster, in distance
        units, so that a plan which moves a few blocks far beats a clean split by millimetres;
        the ``"paper"`` preset). The paper's equation prefers a few blocks moved far on
        populations other than the paper's grids (docs/method.md#beyond-the-papers-grids).
    features
        Feature spec (see :mod:`cc_envs.features`); None uses the env's default curiosity features.
    min_cluster_size
        Smaller clusters make the split degenerate (worst score); 2 forbids singletons.
    min_cluster_fraction
        Smaller clusters, as a fraction of N, are degenerate too: the paper's score rewards
        splitting off a few outliers (measured: a SizeMass root experiment split 28 / 2 envs with
        the best score). The effective minimum is ``max(min_cluster_size, ceil(fraction N))``; 0.25
        matches the alignment metric, which only counts thresholds with 25 % of the envs a side.
    score_metric
        Distance used by the score if different from ``metric`` (the paper's code: ``"dtw"``).
    kmeans_gamma
        Soft-DTW gamma of the k-means route (the paper's code: 0.5).
    resolution
        Trajectories that differ by less than a constant ``resolution`` in one feature for the whole
        experiment (feature units: 1 mm for positions) are not told apart: distances up to that of
        such a pair count as 0, and a split whose clusters are nowhere told apart is degenerate.
        Without it a plan that never touches the blocks splits cubes from spheres by how they
        settle (0.03 mm) with a perfect silhouette. The default 1e-3 goes with the silhouette
        (docs/method.md#beyond-the-papers-grids); 0 resolves every difference.
    """

    metric: str = "softdtw_divergence"
    gamma: float = 1.0
    clustering: str = "kmedoids"
    score: str = "silhouette"
    features: tuple[str, ...] | None = None
    min_cluster_size: int = 2
    min_cluster_fraction: float = 0.25
    score_metric: str | None = None
    kmeans_gamma: float = 0.5
    resolution: float = 1e-3

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise ValueError(f"unknown metric {self.metric!r}; choose one of {METRICS}")
        if self.score_metric is not None and self.score_metric not in METRICS:
            raise ValueError(f"unknown score_metric {self.score_metric!r}; choose one of {METRICS}")
        if self.clustering not in CLUSTERINGS:
            raise ValueError(f"unknown clustering {self.clustering!r}; choose one of {CLUSTERINGS}")
        if self.score not in SCORES:
            raise ValueError(f"unknown score {self.score!r}; choose one of {SCORES}")
        if not (isinstance(self.gamma, (int, float)) and math.isfinite(self.gamma) and self.gamma > 0):
            raise ValueError(f"gamma must be a positive finite number, got {self.gamma!r}")
        check_int("min_cluster_size", self.min_cluster_size, 1)
        if not (isinstance(self.resolution, (int, float)) and math.isfinite(self.resolution)) or (
            self.resolution < 0
        ):
            raise ValueError(f"resolution must be a finite number >= 0, got {self.resolution!r}")
        if not (0.0 <= self.min_cluster_fraction < 0.5):
            raise ValueError(f"min_cluster_fraction must be in [0, 0.5), got {self.min_cluster_fraction!r}")
        if isinstance(self.features, str):
            object.__setattr__(self, "features", (self.features,))
        elif self.features is not None:
            object.__setattr__(self, "features", tuple(self.features))

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> CausalCuriosity:
        """A named configuration (see :data:`PRESETS`), with fields overridden by keyword."""
        if name not in PRESETS:
            raise ValueError(f"unknown curiosity preset {name!r}; choose one of {sorted(PRESETS)}")
        return replace(PRESETS[name], **overrides)

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a JSON-ready dict."""
        data = asdict(self)
        data["features"] = list(self.features) if self.features is not None else None
        return data

    def min_size(self, n: int) -> int:
        """Smallest non-degenerate cluster for a split of ``n`` trajectories."""
        return max(self.min_cluster_size, math.ceil(self.min_cluster_fraction * n - 1e-9))

    def distances(self, trajectories: np.ndarray, metric: str | None = None) -> np.ndarray:
        """(N, N) distances of trajectories (N, T, F) under ``metric`` (default: the curiosity's),
        with those below the ``resolution`` set to 0."""
        metric = metric or self.metric
        d = pairwise_distances(trajectories, metric=metric, gamma=self.gamma)
        if self.resolution > 0:
            floor = resolution_distance(trajectories[0], self.resolution, metric, self.gamma)
            d = np.where(d <= floor, 0.0, d)
        return d

    def evaluate(self, trajectories: np.ndarray) -> CuriosityResult:
        """Split trajectories (N, T, F) of one plan in two and score the split.

        Raises
        ------
        ValueError
            For fewer than 2 trajectories, a non-3-D array or non-finite values.
        """
        x = np.asarray(trajectories, dtype=np.float64)
        if x.ndim != 3:
            raise ValueError(f"trajectories must be (N, T, F), got shape {x.shape}")
        if x.shape[0] < 2:
            raise ValueError(f"need at least 2 trajectories to split, got {x.shape[0]}")
        min_size = self.min_size(x.shape[0])
        distances = self.distances(x)
        if self.clustering == "kmeans":
            labels, centers, model_metric, model_gamma = self._kmeans(x)
        else:
            if self.clustering == "kmedoids":
                labels, medoids = two_medoids(distances, min_size=min_size)
            else:
                labels = average_linkage(distances)
                medoids = medoids_of(distances, labels)
            # A degenerate split may leave a cluster empty: its centre is then the other medoid.
            medoids = np.where(medoids < 0, medoids.max(), medoids)
            centers, model_metric, model_gamma = x[medoids], self.metric, self.gamma
        score_distances = distances
        if self.score_metric is not None and self.score_metric != self.metric:
            score_distances = self.distances(x, self.score_metric)
        score = score_split(score_distances, labels, self.score, min_size=min_size)
        if not score_distances[np.ix_(labels == 0, labels == 1)].any():
            score = WORST_SCORE  # the clusters are nowhere told apart
        model = ClusterModel(centers=np.array(centers), metric=model_metric, gamma=model_gamma)
        return CuriosityResult(score=score, labels=labels, distances=distances, model=model)

    def _kmeans(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, str, float]:
        from tslearn.clustering import TimeSeriesKMeans

        # The paper's code: refit from scratch for every plan, deterministic initialisation.
        km = TimeSeriesKMeans(
            n_clusters=2,
            metric="softdtw",
            metric_params={"gamma": self.kmeans_gamma},
            max_iter=100,
            max_iter_barycenter=5,
            random_state=0,
        )
        raw = np.asarray(km.fit_predict(x), dtype=np.int64)
        labels = canonical_labels(raw)
        centers = km.cluster_centers_
        if raw[0] == 1:
            centers = centers[::-1]
        if centers.shape[0] < 2:  # all trajectories identical: one centre
            centers = np.repeat(centers, 2, axis=0)
        return labels, centers, "softdtw", self.kmeans_gamma


PRESETS: dict[str, CausalCuriosity] = {
    "default": CausalCuriosity(),
    # The paper's equation (min inter - max intra, in distance units), every difference resolved.
    "paper": CausalCuriosity(score="paper", resolution=0.0),
    # The paper's code: tslearn soft-DTW k-means (gamma 0.5, 100 iterations,
    # 5 barycentre iterations, random_state 0) refit per plan, scored by the DTW silhouette.
    "paper_code": CausalCuriosity(
        metric="dtw",
        clustering="kmeans",
        score="silhouette",
        score_metric="dtw",
        kmeans_gamma=0.5,
        resolution=0.0,
    ),
}
"""Named curiosity configurations for :meth:`CausalCuriosity.preset`."""


def curiosity_features(curiosity: CausalCuriosity, default: Sequence[str]) -> tuple[str, ...]:
    """The curiosity's feature names, or ``default`` (the env's) when it names none."""
    return tuple(curiosity.features) if curiosity.features is not None else tuple(default)
