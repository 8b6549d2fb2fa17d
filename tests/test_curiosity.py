"""Clustering, scores, CausalCuriosity and the CuriosityReward wrapper on real trajectories."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity, CuriosityReward, paper_score, silhouette_score, two_medoids
from cc_envs.curiosity.scores import WORST_SCORE


def _two_groups(rng: np.random.Generator, n0: int = 3, n1: int = 4) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 1, 40)[:, None]
    a = np.sin(6 * t) + 0.02 * rng.standard_normal((n0, 40, 1))
    b = np.cos(6 * t) + 0.02 * rng.standard_normal((n1, 40, 1))
    return np.concatenate([a, b]), np.array([0] * n0 + [1] * n1)


def test_two_medoids_finds_the_obvious_split_and_respects_min_size() -> None:
    x = np.array([0.0, 0.1, 0.2, 5.0, 5.1, 9.0])
    d = np.abs(x[:, None] - x[None])
    labels, medoids = two_medoids(d)
    assert labels.tolist() == [0, 0, 0, 1, 1, 1] and labels[medoids].tolist() == [0, 1]
    outlier = np.array([0.0, 0.1, 0.2, 0.3, 50.0])
    d = np.abs(outlier[:, None] - outlier[None])
    assert two_medoids(d, min_size=1)[0].tolist() == [0, 0, 0, 0, 1]
    assert min(np.bincount(two_medoids(d, min_size=2)[0])) >= 2


def test_two_medoids_never_cuts_trajectories_it_sees_identically() -> None:
    # Three equally spaced groups of identical trajectories (three sizes at rest): the middle group
    # is equidistant from medoids in the outer ones, and rounding noise used to cut it.
    x = np.repeat([0.0, 1.0, 2.0], 4)
    for seed in range(20):
        noise = np.random.default_rng(seed).uniform(0, 1e-9, (12, 12))
        d = np.abs(x[:, None] - x[None])
        d = np.where(d > 0, d + (noise + noise.T) / 2, 0.0)
        labels, medoids = two_medoids(d, min_size=3)
        assert [len(set(labels[k : k + 4])) for k in (0, 4, 8)] == [1, 1, 1]
        assert labels[:4].tolist() != labels[8:].tolist() and labels[medoids].tolist() == [0, 1]


def test_scores_by_hand() -> None:
    x = np.array([0.0, 1.0, 10.0, 12.0])
    d = np.abs(x[:, None] - x[None])
    labels = np.array([0, 0, 1, 1])
    assert paper_score(d, labels) == pytest.approx(9.0 - 1.0 - 2.0)
    a = np.array([1.0, 1.0, 2.0, 2.0])
    b = np.array([11.0, 10.0, 9.5, 11.5])
    assert silhouette_score(d, labels) == pytest.approx(np.mean((b - a) / np.maximum(a, b)))
    from sklearn.metrics import silhouette_score as sklearn_silhouette

    rng = np.random.default_rng(0)
    points = rng.standard_normal((9, 2))
    dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
    split = np.array([0, 1, 1, 0, 1, 0, 0, 1, 0])
    assert silhouette_score(dist, split) == pytest.approx(
        sklearn_silhouette(dist, split, metric="precomputed")
    )
    assert paper_score(d, np.array([0, 0, 0, 1])) == WORST_SCORE
    assert silhouette_score(d, np.zeros(4, int)) == WORST_SCORE


@pytest.mark.parametrize("preset", ["default", pytest.param("paper_code", marks=pytest.mark.slow)])
def test_curiosity_separates_two_groups_and_assigns_new_ones(preset: str) -> None:
    rng = np.random.default_rng(0)
    x, truth = _two_groups(rng)
    result = CausalCuriosity.preset(preset).evaluate(x)
    assert result.labels.tolist() == truth.tolist()
    assert result.score > 0 and result.distances.shape == (7, 7)
    fresh, fresh_truth = _two_groups(np.random.default_rng(1), 2, 2)
    assert result.model.assign(fresh).tolist() == fresh_truth.tolist()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"metric": "cosine"}, "metric"),
        ({"clustering": "spectral"}, "clustering"),
        ({"score": "davies"}, "score"),
        ({"gamma": 0.0}, "gamma"),
        ({"min_cluster_size": 0}, "min_cluster_size"),
    ],
)
def test_bad_curiosity_settings_raise(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CausalCuriosity(**kwargs)


def test_evaluate_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        CausalCuriosity().evaluate(np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="N, T, F"):
        CausalCuriosity().evaluate(np.zeros((4, 5)))
    with pytest.raises(ValueError, match="preset"):
        CausalCuriosity.preset("nope")


def _mass_population(masses: tuple[float, ...], steps: int):
    """A one-process Mass population whose episodes last ``steps`` steps."""
    return make_population(
        "CausalMass-v0",
        factors=[{"mass": m} for m in masses],
        workers=1,
        max_episode_steps=steps,
    )


def test_curiosity_reward_in_a_plain_gymnasium_vector_loop() -> None:
    """Drive the wrapper with a plain Gymnasium loop (no CEM): reward only at the episode's end."""
    steps = 350
    pop = _mass_population((0.1, 0.15, 0.45, 0.5), steps)
    env = CuriosityReward(pop)
    assert env.features == ("block_position",)
    # A sweep of finger 0 through the block (see test_block_env): light blocks move, heavy barely.
    probe = gym.make("CausalMass-v0").unwrapped
    joints = np.tile([0.0, 1.2, -2.4], 3)
    joints[0:3] = [-0.8, 0.1, -0.5]
    beside = probe.joint_position_action(joints)
    joints[0] = 0.4
    sweep = probe.joint_position_action(joints)
    probe.close()
    env.reset(seed=0)
    rewards = []
    for t in range(steps):
        action = beside if t < 150 else sweep
        _, reward, terminated, truncated, info = env.step(np.tile(action, (4, 1)))
        rewards.append(reward)
    rewards = np.array(rewards)
    assert truncated.all()
    assert (rewards[:-1] == 0).all() and np.isfinite(rewards[-1]).all()
    assert np.all(rewards[-1] == rewards[-1][0])
    # The sweep moves the light blocks, not the heavy ones: the split is by mass, with a clear gap.
    assert info["curiosity_label"].tolist() == [0, 0, 1, 1]
    assert rewards[-1][0] > 0
    assert info["curiosity_distances"].shape == (4, 4)
    # The next step autoresets: a new episode, reward 0 again.
    _, reward, _, _, info = env.step(np.tile(beside, (4, 1)))
    assert (reward == 0).all() and "curiosity_score" not in info
    env.close()


def test_a_degenerate_split_pays_the_degenerate_reward() -> None:
    """Blocks left still are nowhere told apart (resolution): the score is -inf, the reward finite."""
    steps = 60
    pop = _mass_population((0.1, 0.2, 0.4, 0.5), steps)
    hold = np.tile(pop.rest_action, (4, 1))
    for degenerate_reward in (-1.0, -3.5):
        env = CuriosityReward(pop, degenerate_reward=degenerate_reward)
        env.reset(seed=0)
        for _ in range(steps):
            _, reward, _, truncated, info = env.step(hold)
        assert truncated.all() and info["curiosity_score"].tolist() == [-np.inf] * 4
        assert reward.tolist() == [degenerate_reward] * 4
    with pytest.raises(ValueError, match="degenerate_reward must be a finite number"):
        CuriosityReward(pop, degenerate_reward=-np.inf)
    pop.close()


def test_curiosity_reward_rejects_unknown_features() -> None:
    pop = make_population("CausalMass-v0", factors=[{"mass": 0.1}, {"mass": 0.2}], workers=1)
    with pytest.raises(ValueError, match="unknown feature"):
        CuriosityReward(pop, CausalCuriosity(features=("block_colour",)))
    pop.close()


def test_minimum_cluster_fraction_forbids_splitting_off_a_few_outliers() -> None:
    """Two far outliers among 10 trajectories: the best raw split is 2 / 8, which is degenerate."""
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 30)[:, None]
    ramp = np.concatenate([t * k for k in np.linspace(0.0, 1.0, 8)])  # a continuum, no clean gap
    x = np.concatenate([ramp.reshape(8, 30, 1), 10 + 0.01 * rng.standard_normal((2, 30, 1))])
    loose = CausalCuriosity(min_cluster_fraction=0.0).evaluate(x)
    assert sorted(np.bincount(loose.labels)) == [2, 8]
    strict = CausalCuriosity().evaluate(x)
    assert CausalCuriosity().min_size(10) == 3
    assert min(np.bincount(strict.labels)) >= 3
    with pytest.raises(ValueError, match="min_cluster_fraction"):
        CausalCuriosity(min_cluster_fraction=0.5)


def test_neighbour_agreement_measures_how_well_distances_predict_labels() -> None:
    from cc_envs.curiosity.scores import neighbour_agreement, silhouette_score

    # Three sizes on a line, five envs each (identical within a size): the middle size against the
    # other two is determined by the distances but forms no two clusters.
    position = np.repeat([0.0, 1.0, 2.0], 5)
    d = np.abs(position[:, None] - position[None, :])
    middle = (position == 1.0).astype(np.int64)
    assert neighbour_agreement(d, middle, 4) == 1.0
    assert silhouette_score(d, middle, 1) < 0.3  # the silhouette sees it only in part
    # A labelling that cuts across the sizes (a second factor) is not predicted: chance or below.
    other = np.tile([0, 0, 1, 1, 1], 3)
    assert neighbour_agreement(d, other, 4) <= 0.5
    # Scale-free, and ties at the k-th distance all count (k = 1 here sees the 4 tied envs).
    assert neighbour_agreement(1e-6 * d, middle, 1) == 1.0
    assert neighbour_agreement(d, other, 1) == neighbour_agreement(d, other, 4)
    with pytest.raises(ValueError, match="k must be"):
        neighbour_agreement(d, middle, 15)
    with pytest.raises(ValueError, match="both labels"):
        neighbour_agreement(d, np.zeros(15, dtype=np.int64), 4)


def test_group_dependence_judges_only_envs_the_distances_show_identically() -> None:
    from cc_envs.curiosity.scores import group_dependence, identical_groups, neighbourhood_dependence

    # A grid (three sizes x five masses): the groups are the sizes, and the measure is the
    # neighbourhood dependence with those neighbourhoods (exact 0, moved threshold, middle size 1).
    position = np.repeat([0.0, 1.0, 2.0], 5)
    d = np.abs(position[:, None] - position[None, :])
    mass = np.tile([0, 1, 2, 3, 4], 3)
    exact = (mass >= 2).astype(np.int64)
    moved = exact.copy()
    moved[position == 2.0] = (mass[position == 2.0] >= 3).astype(np.int64)
    middle = (position == 1.0).astype(np.int64)
    assert sorted(sorted(g.tolist()) for g in identical_groups(d)) == [
        [0, 1, 2, 3, 4],
        [5, 6, 7, 8, 9],
        [10, 11, 12, 13, 14],
    ]
    for labels in (exact, moved, middle):
        assert group_dependence(d, labels, 4) == pytest.approx(neighbourhood_dependence(d, labels, 4))
    assert group_dependence(d, moved, 4) == pytest.approx(np.sqrt(1 / 28))
    # Sampled sizes (all distinct): a split that happens to be a band of sizes, which the
    # neighbourhoods charge as much as a size threshold, is not charged; nor is anything.
    sizes = np.array([0.0647, 0.0685, 0.0699, 0.0759, 0.0764, 0.0784, 0.0785, 0.0831, 0.0834])
    ds = np.abs(sizes[:, None] - sizes[None, :])
    band = np.array([0, 0, 0, 0, 1, 1, 1, 0, 0])
    assert neighbourhood_dependence(ds, band, 3) > 0.7
    assert group_dependence(ds, band, 3) == 0.0
    # Ties that only chain (a ~ b ~ c, a and c apart) form no group; a group smaller than
    # min_group does not count.
    chain = np.abs(
        np.array([0.0, 0.5, 1.0, 3.0, 3.0])[:, None] - np.array([0.0, 0.5, 1.0, 3.0, 3.0])[None, :]
    )
    chain[chain <= 0.6] = 0.0
    assert [len(g) for g in identical_groups(chain)] == [2, 1, 1, 1]
    assert group_dependence(chain, np.array([0, 1, 0, 1, 1]), 2) == 0.0  # one pure group: no variance between
    assert group_dependence(chain, np.array([0, 1, 0, 1, 1]), 3) == 0.0
    with pytest.raises(ValueError, match="min_group"):
        group_dependence(d, exact, 1)


def test_neighbourhood_dependence_charges_a_threshold_that_moves_with_what_distances_show() -> None:
    from cc_envs.curiosity.scores import neighbour_agreement, neighbourhood_dependence

    # Three sizes (rows, identical distances within a size) x five masses, as in a level-2 node.
    position = np.repeat([0.0, 1.0, 2.0], 5)
    d = np.abs(position[:, None] - position[None, :])
    mass = np.tile([0, 1, 2, 3, 4], 3)
    exact = (mass >= 2).astype(np.int64)  # the same two masses light at every size
    assert neighbourhood_dependence(d, exact, 4) == 0.0
    # The threshold moves by one mass at the biggest size (14 of 15 still agree with mass): the
    # neighbour agreement sees no more than chance in either split, the dependence sees the row
    # proportions 0.6, 0.6, 0.4 of ones around 8/15: R^2 = 1/28.
    moved = exact.copy()
    moved[position == 2.0] = (mass[position == 2.0] >= 3).astype(np.int64)
    assert max(neighbour_agreement(d, moved, 4), neighbour_agreement(d, exact, 4)) < 0.5
    assert neighbourhood_dependence(d, moved, 4) == pytest.approx(np.sqrt(1 / 28))
    # A split the distances determine (the middle size) is fully dependent; the measure is scale-free.
    middle = (position == 1.0).astype(np.int64)
    assert neighbourhood_dependence(d, middle, 4) == pytest.approx(1.0)
    assert neighbourhood_dependence(1e-6 * d, moved, 4) == neighbourhood_dependence(d, moved, 4)
    # Ties at the k-th distance all count: with k = 1 every row-mate is still in the neighbourhood.
    assert neighbourhood_dependence(d, moved, 1) == neighbourhood_dependence(d, moved, 4)
    with pytest.raises(ValueError, match="k must be"):
        neighbourhood_dependence(d, exact, 0)
    with pytest.raises(ValueError, match="both labels"):
        neighbourhood_dependence(d, np.ones(15, dtype=np.int64), 4)


def test_differences_below_the_resolution_are_not_told_apart() -> None:
    from cc_envs.curiosity.distances import pairwise_distances, resolution_distance

    rng = np.random.default_rng(0)
    base = np.cumsum(rng.normal(0, 0.01, size=(1, 40, 3)), axis=1)
    # Eight trajectories in two groups whose positions differ by 0.03 mm (how cubes and spheres
    # settle when nothing touches them), then by 5 mm.
    for offset, resolved in ((3e-5, False), (5e-3, True)):
        x = np.repeat(base, 8, axis=0)
        x[4:, :, 2] += offset
        raw = pairwise_distances(x)
        plain = CausalCuriosity(resolution=0.0).evaluate(x)
        floored = CausalCuriosity(resolution=1e-3).evaluate(x)
        assert plain.labels.tolist() == [0] * 4 + [1] * 4 and plain.score > 0
        floor = resolution_distance(x[0], 1e-3)
        np.testing.assert_array_equal(
            CausalCuriosity(resolution=1e-3).distances(x), np.where(raw <= floor, 0.0, raw)
        )
        np.testing.assert_array_equal(CausalCuriosity(resolution=0.0).distances(x), raw)
        if resolved:
            assert floored.labels.tolist() == plain.labels.tolist()
            assert floored.score == plain.score
        else:
            assert not floored.distances.any() and floored.score == -np.inf
    # The floor is the distance of a constant shift by the resolution in one feature.
    shifted = base[0].copy()
    shifted[:, 0] += 1e-3
    pair = pairwise_distances(np.stack([base[0], shifted]), "euclidean")[0, 1]
    assert resolution_distance(base[0], 1e-3, "euclidean") == pytest.approx(pair)
    assert pair == pytest.approx(1e-3 * np.sqrt(40))
    with pytest.raises(ValueError, match="resolution"):
        CausalCuriosity(resolution=-1.0)
    # The default is the scale-free setting; the "paper" preset is the paper's equation, unfloored.
    assert (CausalCuriosity().score, CausalCuriosity().resolution) == ("silhouette", 1e-3)
    paper = CausalCuriosity.preset("paper")
    assert (paper.score, paper.resolution) == ("paper", 0.0)
