"""CausalCode: the code z appended to the observation is infer's on a twin, never the factors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_agents import CausalCode, ExperimentTree, discover, infer
from cc_envs import make_population
from cc_envs.manipulation import SPLITS

SMALL = {"horizon": 3, "action_repeat": 40, "num_plans": 6, "iterations": 2}


@pytest.fixture(scope="module")
def mass_tree() -> ExperimentTree:
    population = make_population("CausalMass-v0", factors=list(SPLITS["transfer_mass"]["train"]), workers=1)
    try:
        tree = discover(population, levels=2, seed=1, progress=False, **SMALL)
    finally:
        population.close()
    # Codes that say something: the root splits the masses, and one child splits again.
    assert tree.root.is_split and set(tree.codes[:, 0]) == {0, 1} and (tree.codes[:, 1] >= 0).any()
    return tree


def test_code_is_infer_on_a_twin_for_training_and_unseen_factors(mass_tree: ExperimentTree, closing) -> None:
    env = closing(CausalCode(gym.make("CausalTransferMass-v0"), mass_tree))
    assert env.observation_space.shape == (56 + mass_tree.levels,)
    bare = closing(gym.make("CausalTransferMass-v0"))
    for factors in [*SPLITS["transfer_mass"]["train"][:3], *SPLITS["transfer_mass"]["unseen_mass"]]:
        obs, _ = env.reset(seed=2, options={"factors": factors})
        plain, _ = bare.reset(seed=2, options={"factors": factors})
        twin = closing(gym.make("CausalMass-v0", factors=factors))
        expected = infer(twin, mass_tree)
        # The env's own observation is unchanged; only the code follows, and it is infer's.
        np.testing.assert_array_equal(obs[:56], plain)
        np.testing.assert_array_equal(obs[56:], expected.astype(float))
        assert set(obs[56:]) <= {0.0, 1.0, -1.0}
        assert env.observation_space.contains(obs)
        step_obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(step_obs[56:], obs[56:])
    # Each distinct factor set is coded once.
    assert len(env.codes) == 5


def test_code_changes_with_the_factors_between_resets(mass_tree: ExperimentTree, closing) -> None:
    env = closing(CausalCode(gym.make("CausalTransferMass-v0"), mass_tree))
    light, heavy = {"mass": 0.1}, {"mass": 0.5}
    got = []
    for factors in (light, heavy, light):
        obs, _ = env.reset(seed=0, options={"factors": factors})
        got.append(obs[56:])
    # The tree splits light from heavy at its root: the code changes with the factors and back.
    assert got[0][0] != got[1][0]
    np.testing.assert_array_equal(got[0], got[2])
    # Both masses are training factors: each gets the code the discovery gave it.
    codes = {f["mass"]: code for f, code in zip(mass_tree.factors, mass_tree.codes)}
    np.testing.assert_array_equal(got[0], codes[0.1].astype(float))
    np.testing.assert_array_equal(got[1], codes[0.5].astype(float))


def test_trees_that_cannot_code_the_env_are_clear_errors(mass_tree: ExperimentTree, closing) -> None:
    with pytest.raises(ValueError, match=r"cannot code factor\(s\) \['size'\]"):
        CausalCode(closing(gym.make("CausalTransferSizeMass-v0")), mass_tree)
    population = make_population(
        "CausalHopper-v0", factors=[{"mass_scale": 0.6}, {"mass_scale": 1.4}], workers=1
    )
    try:
        hopper_tree = discover(population, levels=1, seed=0, progress=False, **SMALL)
    finally:
        population.close()
    with pytest.raises(ValueError, match="another scene"):
        CausalCode(closing(gym.make("CausalTransferMass-v0")), hopper_tree)
    with pytest.raises(ValueError, match="ExperimentTree"):
        CausalCode(closing(gym.make("CausalTransferMass-v0")), "tree.json")  # type: ignore[arg-type]
    env = closing(CausalCode(gym.make("CausalTransferMass-v0"), mass_tree))
    with pytest.raises(ValueError, match="mass"):
        env.code_of({"mass": 5.0})
