"""SB3VecEnv: SB3 trains on Gymnasium vector envs (a population, CuriosityReward on top)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import cc_envs  # noqa: F401
from cc_agents.sb3_bridge import SB3VecEnv, unbatch_info
from cc_envs import make_population
from cc_envs.curiosity import CuriosityReward

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_unbatch_info_follows_the_masks_and_nests() -> None:
    info = {
        "a": np.array([1, 2, 3]),
        "_a": np.array([True, False, True]),
        "final_info": {"b": np.array([0.5, 0.0, 0.0]), "_b": np.array([True, False, False])},
        "_final_info": np.array([True, False, False]),
    }
    assert unbatch_info(info, 3) == [{"a": 1, "final_info": {"b": 0.5}}, {}, {"a": 3}]


def test_episode_ends_follow_sb3_with_next_step_autoreset(closing) -> None:
    population = closing(
        make_population("CausalTransferMass-v0", factors=[{"mass": 0.1}, {"mass": 0.5}], workers=1)
    )
    venv = SB3VecEnv(population)
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (2, 56) and [i["factors"]["mass"] for i in venv.reset_infos] == [0.1, 0.5]
    twin = closing(gym.make("CausalTransferMass-v0", factors={"mass": 0.5}))
    twin_obs, _ = twin.reset(seed=4)
    np.testing.assert_array_equal(obs[1], twin_obs)
    action = np.zeros((2, 9), dtype=np.float32)
    for t in range(150):
        obs, rewards, dones, infos = venv.step(action)
        twin_obs, twin_reward, *_ = twin.step(action[1])
        if t < 149:
            assert not dones.any()
            np.testing.assert_array_equal(obs[1], twin_obs)
    # Episode end: the last observation is the terminal one, a time limit, and the returned
    # observation is the next episode's first (time left full again).
    assert dones.all() and rewards[1] == pytest.approx(twin_reward)
    np.testing.assert_array_equal(infos[1]["terminal_observation"], twin_obs)
    assert infos[1]["TimeLimit.truncated"] is True and infos[1]["is_success"] in (True, False)
    time_left = population.observation_slices["time_left"]
    assert (
        obs[0, time_left][0] == pytest.approx(150 * 0.04)
        and infos[0]["terminal_observation"][time_left][0] == 0
    )
    venv.close()


def test_episode_ends_follow_sb3_with_same_step_autoreset_and_unequal_episodes(closing) -> None:
    # Time limits put around made envs: gym.make(ID, max_episode_steps=n) would give each env its own
    # time-left range, and vector envs need one observation space.
    fns = [lambda n=n: gym.wrappers.TimeLimit(closing(gym.make("CausalTransferMass-v0")), n) for n in (3, 5)]
    venv = SB3VecEnv(SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP))
    venv.reset()
    ends = []
    for _ in range(6):
        _, _, dones, infos = venv.step(np.zeros((2, 9), dtype=np.float32))
        ends.append(dones.tolist())
        for i in np.flatnonzero(dones):
            assert infos[i]["terminal_observation"].shape == (56,) and "is_success" in infos[i]
    assert ends == [
        [False, False],
        [False, False],
        [True, False],
        [False, False],
        [False, True],
        [True, False],  # the 3-step env ends again
    ]
    # Next-step autoreset with unequal episodes cannot be mapped: a clear error at the step.
    unequal = SB3VecEnv(SyncVectorEnv(fns))
    unequal.reset()
    with pytest.raises(RuntimeError, match="end together"):
        for _ in range(3):
            unequal.step(np.zeros((2, 9), dtype=np.float32))
    with pytest.raises(ValueError, match="VectorEnv"):
        SB3VecEnv(closing(gym.make("CausalTransferMass-v0")))  # type: ignore[arg-type]


@pytest.mark.slow
def test_ppo_trains_on_a_population_and_under_the_curiosity_reward() -> None:
    population = make_population("CausalTransferMass-v0", factors=[{"mass": 0.1}, {"mass": 0.5}], workers=1)
    venv = VecMonitor(SB3VecEnv(population))
    model = PPO("MlpPolicy", venv, n_steps=150, batch_size=100, n_epochs=1, seed=0, device="cpu")
    model.learn(600)
    assert model.num_timesteps == 600 and len(model.ep_info_buffer) == 4
    assert all(e["l"] == 150 and e["r"] < 0 for e in model.ep_info_buffer)  # the dense reward is negative
    venv.close()
    # The curiosity reward pays each sub-env the population's score at the synchronised end.
    experiment = make_population(
        "CausalMass-v0", factors=[{"mass": m} for m in (0.1, 0.2, 0.4, 0.5)], workers=1
    )
    curious = VecMonitor(SB3VecEnv(CuriosityReward(experiment)))
    model = PPO("MlpPolicy", curious, n_steps=198, batch_size=198, n_epochs=1, seed=0, device="cpu")
    model.learn(2 * 198 * 4)
    returns = [e["r"] for e in model.ep_info_buffer]
    assert len(returns) == 8 and all(np.isfinite(returns))
    # Every sub-env of one episode gets the same score, so the returns come in groups of 4.
    assert np.allclose(returns[:4], returns[0]) and np.allclose(returns[4:], returns[4])
    curious.close()
