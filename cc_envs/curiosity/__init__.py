"""The causal-curiosity reward: trajectory distances, two-cluster splits, scores, and a wrapper."""

from cc_envs.curiosity.clustering import CLUSTERINGS, two_medoids
from cc_envs.curiosity.curiosity import PRESETS, CausalCuriosity, ClusterModel, CuriosityResult
from cc_envs.curiosity.distances import METRICS, cross_distances, pairwise_distances
from cc_envs.curiosity.reward import CuriosityReward
from cc_envs.curiosity.scores import SCORES, WORST_SCORE, paper_score, silhouette_score

__all__ = [
    "CLUSTERINGS",
    "METRICS",
    "PRESETS",
    "SCORES",
    "WORST_SCORE",
    "CausalCuriosity",
    "ClusterModel",
    "CuriosityResult",
    "CuriosityReward",
    "cross_distances",
    "pairwise_distances",
    "paper_score",
    "silhouette_score",
    "two_medoids",
]
