"""The SB3 callbacks under real PPO runs, their logs read back."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor

import cc_envs  # noqa: F401
from cc_agents.callbacks import CuriosityLogCallback, FactorStatsCallback, ZeroShotEvalCallback
from cc_agents.context import factor_key
from cc_agents.sb3_bridge import SB3VecEnv
from cc_envs import make_population
from cc_envs.curiosity import CuriosityReward

pytestmark = pytest.mark.usefixtures("one_torch_thread")


_LOGGERS: list = []
"""The CSV loggers the tests open, closed after each test (an open progress.csv is a ResourceWarning
wherever the garbage collector finds it)."""


@pytest.fixture(autouse=True)
def _close_loggers() -> Iterator[None]:
    yield
    while _LOGGERS:
        _LOGGERS.pop().close()


def _ppo(venv: object, tmp_path: Path, n_steps: int) -> PPO:
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=n_steps, n_epochs=1, seed=0, device="cpu")
    logger = configure(str(tmp_path / "log"), ["csv"])
    _LOGGERS.append(logger)
    model.set_logger(logger)
    return model


def _progress(tmp_path: Path) -> list[dict[str, str]]:
    with open(tmp_path / "log" / "progress.csv") as f:
        return list(csv.DictReader(f))


def _population() -> VecMonitor:
    population = make_population("CausalTransferMass-v0", factors=[{"mass": 0.1}, {"mass": 0.5}], workers=1)
    return VecMonitor(SB3VecEnv(population))


@pytest.mark.slow
def test_zero_shot_eval_logs_and_saves_each_test_set(tmp_path: Path, closing) -> None:
    eval_env = closing(gym.make("CausalTransferMass-v0"))
    test_sets = {"unseen_mass": [{"mass": 0.7}, {"mass": 0.75}]}
    callback = ZeroShotEvalCallback(
        eval_env, test_sets, eval_every_timesteps=300, n_episodes=1, seed=9, log_path=tmp_path
    )
    venv = _population()
    model = _ppo(venv, tmp_path, 150)
    model.learn(600, callback=callback)
    venv.close()
    saved = json.loads((tmp_path / "zero_shot.json").read_text())["evaluations"]
    # At 300 and 600 steps (before the last update), then the trained policy at the end.
    assert [(e["timesteps"], e["final"]) for e in saved] == [(300, False), (600, False), (600, True)]
    last = saved[-1]["sets"]["unseen_mass"]
    assert [row["factors"] for row in last] == test_sets["unseen_mass"]
    assert all(len(row["returns"]) == 1 and row["successes"][0] in (True, False) for row in last)
    assert all("outcomes" not in row for row in last)  # no info_keys asked for
    # The record is the trained policy's: rerunning an episode with the final model gives it again,
    # and the final goal distance is what the dense reward of the last step says (-1000 x distance).
    rerun, _, distance = callback.episode({"mass": 0.75}, 9)
    assert rerun == pytest.approx(last[1]["returns"][0])
    assert distance == pytest.approx(last[1]["goal_distances"][0]) and 0 < distance < 0.5
    logged = [
        float(r["zero_shot/unseen_mass/mean_return"])
        for r in _progress(tmp_path)
        if r.get("zero_shot/unseen_mass/mean_return")
    ]
    assert logged and logged[-1] == pytest.approx(
        np.mean([row["returns"][0] for row in saved[-2]["sets"]["unseen_mass"]])
    )
    distances = [
        float(r["zero_shot/unseen_mass/goal_distance"])
        for r in _progress(tmp_path)
        if r.get("zero_shot/unseen_mass/goal_distance")
    ]
    assert distances[-1] == pytest.approx(
        np.mean([row["goal_distances"][0] for row in saved[-2]["sets"]["unseen_mass"]])
    )
    with pytest.raises(ValueError, match="test_sets"):
        ZeroShotEvalCallback(eval_env, {"empty": []})
    with pytest.raises(ValueError, match="eval_every_timesteps must be an int >= 1"):
        ZeroShotEvalCallback(eval_env, test_sets, eval_every_timesteps=0)
    with pytest.warns(DeprecationWarning, match="pass eval_every_timesteps"):
        old = ZeroShotEvalCallback(eval_env, test_sets, eval_freq=300)
    assert old.eval_every_timesteps == 300  # the old keyword, same meaning: timesteps


def test_zero_shot_eval_keeps_the_info_keys_asked_for(tmp_path: Path, closing) -> None:
    pairs = [{"block0_mass": 0.06, "block1_mass": 0.5}, {"block0_mass": 0.6, "block1_mass": 0.1}]
    population = closing(make_population("CausalStackingTower-v0", factors=pairs, workers=1))
    venv = VecMonitor(SB3VecEnv(population))
    model = _ppo(venv, tmp_path, 50)
    eval_env = closing(gym.make("CausalStackingTower-v0", max_episode_steps=40))
    keys = ("first_lifted", "first_moved", "not_reported")
    callback = ZeroShotEvalCallback(eval_env, {"unseen_pairs": pairs}, n_episodes=2, seed=5, info_keys=keys)
    model.learn(50, callback=callback)
    venv.close()
    rows = callback.evaluations[-1]["sets"]["unseen_pairs"]
    for row, factors in zip(rows, pairs):
        assert len(row["outcomes"]) == 2
        for e, outcome in enumerate(row["outcomes"]):
            assert set(outcome) == set(keys) and outcome["not_reported"] is None
            assert outcome["first_lifted"] in (-1, 0, 1) and outcome["first_moved"] in (-1, 0, 1)
            # What the env reported at the episode's last step, rerun with the same policy.
            obs, info = eval_env.reset(seed=5 + e, options={"factors": factors})
            done = False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = eval_env.step(action)
                done = terminated or truncated
            assert outcome["first_moved"] == info["first_moved"]
            assert outcome["first_lifted"] == info["first_lifted"]
    json.dumps(callback.evaluations)  # plain values only


def test_factor_stats_group_the_training_episodes_by_factors(tmp_path: Path) -> None:
    callback = FactorStatsCallback(log_path=tmp_path)
    venv = _population()
    model = _ppo(venv, tmp_path, 150)
    model.learn(600, callback=callback)
    venv.close()
    saved = json.loads((tmp_path / "factor_stats.json").read_text())["episodes"]
    assert (
        sorted(saved)
        == ["mass=0.1", "mass=0.5"]
        == sorted(factor_key(f) for f in ({"mass": 0.5}, {"mass": 0.1}))
    )
    assert all(len(eps) == 2 and all(e["length"] == 150 for e in eps) for eps in saved.values())
    # The same returns as SB3's own episode monitor (sub-env 0 is mass 0.1).
    # (SB3 and the bridge carry rewards as float32.)
    monitored = sorted(e["r"] for e in model.ep_info_buffer)
    ours = sorted(e["return"] for eps in saved.values() for e in eps)
    assert ours == pytest.approx(monitored, rel=1e-6)
    rows = _progress(tmp_path)
    assert any(r.get("factors/mass=0.1/mean_return") for r in rows)


def test_curiosity_log_records_each_synchronised_episode(tmp_path: Path) -> None:
    experiment = make_population(
        "CausalMass-v0", factors=[{"mass": m} for m in (0.1, 0.2, 0.4, 0.5)], workers=1
    )
    venv = VecMonitor(SB3VecEnv(CuriosityReward(experiment)))
    callback = CuriosityLogCallback(log_path=tmp_path)
    model = _ppo(venv, tmp_path, 198)
    model.learn(2 * 198 * 4, callback=callback)
    venv.close()
    history = json.loads((tmp_path / "curiosity.json").read_text())["history"]
    assert [h["timesteps"] for h in history] == [198 * 4, 2 * 198 * 4]
    assert all(len(h["labels"]) == 4 and set(h["labels"]) <= {0, 1} for h in history)
    # Every sub-env's return of an episode is that episode's score (-1 where the split is degenerate).
    paid = [-1.0 if h["score"] is None else h["score"] for h in history]
    returns = [e["r"] for e in model.ep_info_buffer]
    assert returns == pytest.approx([paid[0]] * 4 + [paid[1]] * 4, abs=1e-5)


def _hopper(n_steps: int) -> tuple[object, PPO]:
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: Monitor(gym.make("CausalHopper-v0", terminate_when_unhealthy=True))])
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=n_steps, n_epochs=1, seed=0, device="cpu")
    return venv, model


def test_return_progress_bar_counts_steps_and_shows_the_return(capsys: pytest.CaptureFixture[str]) -> None:
    from cc_agents.callbacks import ReturnProgressBar

    venv, model = _hopper(64)
    bar = ReturnProgressBar(256, window=5)
    capsys.readouterr()
    model.learn(256, callback=bar)
    returns = venv.envs[0].get_episode_rewards()  # Monitor's own record of the episodes
    venv.close()
    # The bar as the user last sees it: every step counted, and the mean return of the last 5
    # Monitor episodes (the Hopper falls several times within 256 random steps).
    final = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert len(returns) > 5
    assert "256/256" in final
    assert f"return {np.mean(returns[-5:]):.1f}" in final


def test_periodic_checkpoint_saves_after_the_updates_it_covers() -> None:
    from cc_agents.callbacks import PeriodicCheckpoint

    venv, model = _hopper(64)
    saved: list[int] = []
    model.learn(512, callback=PeriodicCheckpoint(128, lambda m: saved.append(m.num_timesteps)))
    venv.close()
    # At the rollout starts after 128, 256 and 384 steps: each saved model was updated on all it counts.
    assert saved == [128, 256, 384]
    with pytest.raises(ValueError, match="every"):
        PeriodicCheckpoint(0, print)


def test_factor_stats_keep_the_envs_own_returns_under_reward_normalisation() -> None:
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    monitor = Monitor(gym.make("CausalHopper-v0", terminate_when_unhealthy=True))
    venv = VecNormalize(DummyVecEnv([lambda: monitor]), norm_obs=False, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    stats = FactorStatsCallback()
    model.learn(256, callback=stats)
    venv.close()
    returns = [e["return"] for e in stats.episodes["mass_scale=1.0"]]
    assert len(returns) >= 3
    np.testing.assert_allclose(returns, monitor.get_episode_rewards()[: len(returns)], rtol=1e-6)


def test_goal_distance_curriculum_grows_linearly_and_checks_its_arguments() -> None:
    from cc_agents.callbacks import GoalDistanceCurriculum

    curriculum = GoalDistanceCurriculum(0.02, 0.10, 400)
    grown = [curriculum.distance_at(t) for t in (0, 100, 400, 10_000)]
    assert grown == pytest.approx([0.02, 0.04, 0.10, 0.10])
    for bad in ((0.0, 0.1, 10), (0.1, 0.05, 10), (0.02, 0.1, 0)):
        with pytest.raises(ValueError):
            GoalDistanceCurriculum(*bad)
