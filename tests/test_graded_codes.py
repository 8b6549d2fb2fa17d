"""Graded codes: each node's graded value, signed by the bit, -1 and +1 at the centres, growing beyond."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_agents import CausalCode, ExperimentTree, discover, infer, infer_population
from cc_agents.discovery import GRADED_CODE, GRADED_NOT_SPLIT, TREE_VERSION
from cc_envs import make_population
from cc_envs.curiosity import ClusterModel

TREES = Path(__file__).resolve().parents[1] / "experiments" / "records" / "trees"
SMALL = {"horizon": 3, "action_repeat": 4, "num_plans": 6, "iterations": 2}


def _line_model(metric: str) -> tuple[ClusterModel, np.ndarray, np.ndarray]:
    """Centres on a line of trajectories (2 steps, 2 features): c0 = 0, c1 = u (a unit direction)."""
    u = np.zeros((2, 2))
    u[:, 0] = 1.0
    centers = np.stack([np.zeros((2, 2)), u])
    return ClusterModel(centers=centers, metric=metric, gamma=0.1), centers, u


def test_euclidean_graded_value_is_the_closed_form_signed_by_the_bit() -> None:
    model, centers, u = _line_model("euclidean")
    rng = np.random.default_rng(0)
    x = rng.normal(0.5, 1.0, (200, 2, 2))
    bits, graded = model.grade(x)
    np.testing.assert_array_equal(bits, model.assign(x))
    assert set(bits) == {0, 1}
    d0 = np.linalg.norm((x - centers[0]).reshape(200, -1), axis=1)
    d1 = np.linalg.norm((x - centers[1]).reshape(200, -1), axis=1)
    separation = np.linalg.norm(u)
    expected = np.where(d1 < d0, 1.0, -1.0) * np.sqrt((d0**2 + d1**2) / separation**2)
    np.testing.assert_allclose(graded, expected, rtol=1e-12)
    # In a Euclidean space |g| >= 1/sqrt(2): 0 (the sentinel) is never a real value.
    assert (np.abs(graded) >= 2**-0.5 - 1e-12).all()


@pytest.mark.parametrize("metric", ["euclidean", "dtw", "softdtw_divergence", "softdtw"])
def test_centres_are_minus_one_and_plus_one_and_values_grow_beyond_them(metric: str) -> None:
    model, centers, u = _line_model(metric)
    _, at_centres = model.grade(centers)
    np.testing.assert_allclose(at_centres, [-1.0, 1.0], atol=1e-9)
    # Along the axis beyond either centre, and away from the heavy centre in another direction
    # (the case a projection on the axis cannot see), |g| grows and keeps its sign.
    beyond = np.stack([centers[1] + t * u for t in (0.5, 1.0, 2.0, 4.0)])
    _, g = model.grade(beyond)
    assert (g > 1.0).all() and (np.diff(g) > 0).all()
    below = np.stack([centers[0] - t * u for t in (0.5, 1.0, 2.0, 4.0)])
    _, g = model.grade(below)
    assert (g < -1.0).all() and (np.diff(g) < 0).all()
    side = np.zeros((2, 2))
    side[:, 1] = 1.0
    aside = np.stack([centers[1] + t * side for t in (0.25, 0.5, 1.0, 2.0)])
    bits, g = model.grade(aside)
    assert (bits == 1).all() and (np.diff(g) > 0).all()


@pytest.mark.parametrize("metric", ["euclidean", "dtw", "softdtw_divergence", "softdtw"])
def test_the_sign_of_the_graded_value_is_the_bit_on_random_trajectories(metric: str) -> None:
    rng = np.random.default_rng(1)
    centers = rng.normal(0, 1, (2, 5, 3))
    model = ClusterModel(centers=centers, metric=metric, gamma=0.5)
    x = rng.normal(0, 1.5, (100, 5, 3))
    bits, graded = model.grade(x)
    np.testing.assert_array_equal(bits, model.assign(x))
    np.testing.assert_array_equal(graded > 0, bits == 1)
    assert 0 < bits.sum() < 100 and (graded != GRADED_NOT_SPLIT).all()


def test_coinciding_centres_give_unit_values_with_the_bit() -> None:
    centers = np.zeros((2, 3, 1))
    model = ClusterModel(centers=centers, metric="softdtw_divergence", gamma=1.0)
    bits, graded = model.grade(np.ones((4, 3, 1)))
    np.testing.assert_array_equal(graded, np.where(bits == 1, 1.0, -1.0))


@pytest.fixture(scope="module")
def hopper_tree() -> ExperimentTree:
    masses = (0.5, 0.55, 0.6, 0.7, 0.75, 0.8, 0.9, 0.95, 1.0)
    population = make_population("CausalHopper-v0", factors=[{"mass_scale": m} for m in masses], workers=1)
    try:
        tree = discover(population, levels=2, seed=0, progress=False, **SMALL)
    finally:
        population.close()
    assert tree.root.is_split and set(tree.codes[:, 0]) == {0, 1}
    assert any(tree.nodes[p].is_split for p in ("0", "1"))
    return tree


def test_infer_graded_follows_the_bits_path_and_matches_the_population_route(hopper_tree) -> None:
    masses = [0.55, 0.75, 1.0, 1.25, 1.5]
    population = make_population("CausalHopper-v0", factors=[{"mass_scale": m} for m in masses], workers=1)
    try:
        bits_all = infer_population(population, hopper_tree)
        graded_all = infer_population(population, hopper_tree, graded=True)
    finally:
        population.close()
    assert graded_all.dtype == np.float64 and graded_all.shape == bits_all.shape == (5, 2)
    for i, m in enumerate(masses):
        env = gym.make("CausalHopper-v0", factors={"mass_scale": m})
        bits, graded = infer(env, hopper_tree), infer(env, hopper_tree, graded=True)
        np.testing.assert_array_equal(bits, bits_all[i])
        np.testing.assert_allclose(graded, graded_all[i], rtol=1e-9)
        split = bits >= 0
        np.testing.assert_array_equal(graded[split] > 0, bits[split] == 1)
        assert (graded[~split] == GRADED_NOT_SPLIT).all() and (graded[split] != 0).all()
        # The graded value is the root model's own on this env's root trajectory.
        root = hopper_tree.root
        x = population_free_features(env, root)
        np.testing.assert_allclose(graded[0], root.model.grade(x)[1][0], rtol=1e-12)


def population_free_features(env: gym.Env, node) -> np.ndarray:
    from cc_envs.features import select_features
    from cc_envs.rollout import run_plans

    base = env.unwrapped
    observations = run_plans(base, node.plan[None], node.action_repeat)[0]
    return select_features(observations, node.features, base.observation_slices, base.derived_features)


def test_an_unsplit_node_gives_the_sentinel_and_the_bits_minus_one(hopper_tree, tmp_path) -> None:
    data = hopper_tree.to_dict()
    for raw in data["nodes"]:
        if raw["path"] in ("0", "1"):
            raw.update(plan=None, model=None, bits=None)
    tree = ExperimentTree.from_dict(data)
    env = gym.make("CausalHopper-v0", factors={"mass_scale": 0.7})
    bits, graded = infer(env, tree), infer(env, tree, graded=True)
    assert bits[1] == -1 and graded[1] == GRADED_NOT_SPLIT and graded[0] != 0
    wrapped = CausalCode(gym.make("CausalHopper-v0"), tree, code="both")
    obs, _ = wrapped.reset(seed=0, options={"factors": {"mass_scale": 0.7}})
    np.testing.assert_array_equal(obs[-4:-2], bits.astype(obs.dtype))
    assert obs[-1] == GRADED_NOT_SPLIT and obs[-3] == -1.0


def test_causal_code_modes_append_bits_graded_or_both(hopper_tree) -> None:
    factors = [{"mass_scale": 0.5}, {"mass_scale": 1.4}]
    plain = gym.make("CausalHopper-v0")
    dim = plain.observation_space.shape[0]
    wrappers = {
        code: CausalCode(gym.make("CausalHopper-v0"), hopper_tree, code=code)
        for code in ("binary", "graded", "both")
    }
    assert wrappers["binary"].observation_space.shape == (dim + 2,)
    assert wrappers["graded"].observation_space.shape == (dim + 2,)
    assert wrappers["both"].observation_space.shape == (dim + 4,)
    assert np.isinf(wrappers["graded"].observation_space.high[-2:]).all()
    assert np.isinf(wrappers["graded"].observation_space.low[-2:]).all()
    assert (wrappers["binary"].observation_space.high[-2:] == 1).all()
    seen = []
    for f in factors:
        twin = gym.make("CausalHopper-v0", factors=f)
        bits, graded = infer(twin, hopper_tree), infer(twin, hopper_tree, graded=True)
        out = {code: w.reset(seed=3, options={"factors": f})[0] for code, w in wrappers.items()}
        base, _ = plain.reset(seed=3, options={"factors": f})
        for code, obs in out.items():
            np.testing.assert_array_equal(obs[:dim], base)
            assert wrappers[code].observation_space.contains(obs)
        dtype = base.dtype
        np.testing.assert_array_equal(out["binary"][dim:], bits.astype(dtype))
        np.testing.assert_array_equal(out["graded"][dim:], graded.astype(dtype))
        np.testing.assert_array_equal(out["both"][dim:], np.concatenate([bits, graded]).astype(dtype))
        seen.append(graded[0])
    # The light and the heavy body lie on either side of the root, the heavy one beyond its centre.
    assert seen[0] < 0 < 1 < seen[1]
    with pytest.raises(ValueError, match="unknown code 'grade'"):
        CausalCode(gym.make("CausalHopper-v0"), hopper_tree, code="grade")


def test_substitutes_give_a_factor_set_the_code_of_another(hopper_tree) -> None:
    light, heavy = {"mass_scale": 0.5}, {"mass_scale": 1.0}
    swapped = {json.dumps(light, sort_keys=True): heavy, json.dumps(heavy, sort_keys=True): light}
    env = CausalCode(gym.make("CausalHopper-v0"), hopper_tree, code="graded", substitutes=swapped)
    reference = CausalCode(gym.make("CausalHopper-v0"), hopper_tree, code="graded")
    np.testing.assert_array_equal(env.z_of(light), reference.z_of(heavy))
    np.testing.assert_array_equal(env.z_of(heavy), reference.z_of(light))
    assert not np.array_equal(reference.z_of(light), reference.z_of(heavy))
    other = {"mass_scale": 0.8}
    np.testing.assert_array_equal(env.z_of(other), reference.z_of(other))


def _assign_bits_directly(tree: ExperimentTree, features: dict[str, np.ndarray]) -> np.ndarray:
    """The codes by each node's ``ClusterModel.assign`` (the version-1 route), level by level."""
    m = len(features[""])
    codes = np.full((m, tree.levels), -1, dtype=np.int64)
    for i in range(m):
        path = ""
        for level in range(tree.levels):
            node = tree.nodes.get(path)
            if node is None or not node.is_split:
                break
            codes[i, level] = int(node.model.assign(features[path][i])[0])
            path += str(codes[i, level])
    return codes


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted(TREES.glob("*.json")), ids=lambda p: p.stem)
def test_trees_of_version_one_load_and_infer_their_own_bits(path: Path) -> None:
    assert json.loads(path.read_text())["version"] == 1
    tree = ExperimentTree.load(path)
    population = make_population(tree.env_id, factors=tree.factors, workers=1, **tree.env_kwargs)
    try:
        features = {
            p: population.rollout(n.plan, n.action_repeat).features(n.features)[0]
            for p, n in tree.nodes.items()
            if n.is_split
        }
    finally:
        population.close()
    bits, graded = tree.assign_both(features)
    # The bits are those the version-1 route (each model's assign) gives. They are the discovery's
    # labels too, except for one env of downstream_mass_f1_seed1 that both routes code 1 against its
    # label 0: the labels come from distances with those under the curiosity's resolution set to 0
    # and a minimum cluster of 2 (that env is 0 from all but one), assign from the raw distances.
    np.testing.assert_array_equal(bits, _assign_bits_directly(tree, features))
    assert (bits == tree.codes).mean() >= 0.8
    np.testing.assert_array_equal(graded > 0, bits == 1)
    np.testing.assert_array_equal(graded == GRADED_NOT_SPLIT, bits == -1)


def test_saved_trees_name_the_graded_code_and_refuse_another(hopper_tree, tmp_path) -> None:
    path = hopper_tree.save(tmp_path / "tree.json")
    data = json.loads(path.read_text())
    assert data["version"] == TREE_VERSION == 3 and data["graded_code"] == GRADED_CODE
    loaded = ExperimentTree.load(path)
    np.testing.assert_array_equal(loaded.codes, hopper_tree.codes)
    data["graded_code"] = "projection/9"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="unknown graded code 'projection/9'"):
        ExperimentTree.load(path)
