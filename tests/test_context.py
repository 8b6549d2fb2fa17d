"""FactorSchedule and VisibleFactors: factors set per reset, the Oracle's visible factors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_agents.context import FactorSchedule, VisibleFactors
from cc_envs.manipulation import SPLITS

TRAIN = list(SPLITS["transfer_size_mass"]["train"])


def _episode_factors(env: gym.Env, resets: int, **kwargs: object) -> list[dict]:
    return [env.reset(**kwargs)[1]["factors"] for _ in range(resets)]


def test_round_robin_cycles_from_its_start_and_random_follows_its_seed(closing) -> None:
    env = FactorSchedule(closing(gym.make("CausalTransferSizeMass-v0")), TRAIN, start=3)
    got = _episode_factors(env, len(TRAIN) + 2)
    assert got == [TRAIN[(3 + i) % len(TRAIN)] for i in range(len(TRAIN) + 2)]
    draws = [
        _episode_factors(
            FactorSchedule(closing(gym.make("CausalTransferSizeMass-v0")), TRAIN, "random", seed=4), 12
        )
        for _ in range(2)
    ]
    assert draws[0] == draws[1] and all(f in TRAIN for f in draws[0]) and len({str(f) for f in draws[0]}) > 3
    other = _episode_factors(
        FactorSchedule(closing(gym.make("CausalTransferSizeMass-v0")), TRAIN, "random", seed=5), 12
    )
    assert other != draws[0]
    # A reset's own factors win for that reset; the schedule goes on.
    env = FactorSchedule(closing(gym.make("CausalTransferSizeMass-v0")), TRAIN)
    _, info = env.reset(options={"factors": {"mass": 0.7}})
    assert info["factors"] == {**TRAIN[0], "mass": 0.7}
    assert env.reset()[1]["factors"] == TRAIN[1]


def test_schedule_errors_are_clear(closing) -> None:
    with pytest.raises(ValueError, match="unknown schedule"):
        FactorSchedule(closing(gym.make("CausalTransferMass-v0")), [{"mass": 0.1}], "sweep")
    with pytest.raises(ValueError, match="at least one"):
        FactorSchedule(closing(gym.make("CausalTransferMass-v0")), [])
    with pytest.raises(ValueError, match="mass"):
        FactorSchedule(closing(gym.make("CausalTransferMass-v0")), [{"mass": 7.0}])
    with pytest.raises(ValueError, match="causal env"):
        FactorSchedule(closing(gym.make("CartPole-v1")), [{"mass": 0.1}])


def test_visible_factors_are_the_true_factors_normalised(closing) -> None:
    env = VisibleFactors(closing(gym.make("CausalTransferSizeMass-v0")))
    assert env.observation_space.shape == (58,)
    obs, _ = env.reset(seed=0, options={"factors": {"mass": 0.01, "size": 0.12}})
    np.testing.assert_allclose(obs[56:], [-1.0, 1.0])
    space = env.unwrapped.factor_space
    obs, *_ = env.step(env.action_space.sample())
    env.reset(options={"factors": {"mass": 0.7, "size": 0.065}})
    expected = [
        2 * (0.7 - space["mass"].low) / (space["mass"].high - space["mass"].low) - 1,
        2 * (0.065 - space["size"].low) / (space["size"].high - space["size"].low) - 1,
    ]
    np.testing.assert_allclose(env.normalised_factors(), expected)
    assert env.observation_space.contains(env.reset()[0])
    shapes = VisibleFactors(closing(gym.make("CausalShapeSizeMass-v0", factors={"shape": "sphere"})))
    assert shapes.reset()[0][-1] == 1.0  # the second of two choices
