"""The transfer runs' learners: PPO, SAC and TQC through the same run, checkpoint and resume."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from sb3_contrib import TQC
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

from cc_agents.transfer import ALGOS, OffPolicySettings, TransferConfig, evaluate_run, get_setup, load_model
from cc_agents.transfer.learners import learner_class
from cc_agents.transfer.run import REPLAY_BUFFER_FILE, TransferRun

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TINY = OffPolicySettings(n_envs=1, buffer_size=2_000, batch_size=16, learning_starts=40, net_arch=(16, 16))


def test_off_policy_settings_map_to_sb3_and_reject_bad_values() -> None:
    sac = TINY.sb3_kwargs("sac")
    assert sac["learning_starts"] == 40 and sac["policy_kwargs"] == {"net_arch": [16, 16]}
    assert "top_quantiles_to_drop_per_net" not in sac
    assert TINY.sb3_kwargs("tqc")["top_quantiles_to_drop_per_net"] == 2
    assert OffPolicySettings.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match="configure"):
        TINY.sb3_kwargs("ppo")
    for bad in ({"gradient_steps": 0}, {"tau": 0.0}, {"net_arch": ()}, {"batch_size": 0}, {"gamma": 1.5}):
        with pytest.raises(ValueError):
            OffPolicySettings(**bad)
    assert OffPolicySettings(gradient_steps=-1).gradient_steps == -1
    with pytest.raises(ValueError, match="unknown off-policy setting"):
        OffPolicySettings.from_dict({"n_steps": 5})
    assert ALGOS == ("ppo", "sac", "tqc")
    assert learner_class("sac") is SAC and learner_class("tqc") is TQC
    with pytest.raises(ValueError, match="unknown algo 'dqn'"):
        learner_class("dqn")


def test_a_config_names_one_learner_and_its_settings() -> None:
    sac = TransferConfig("pendulum", "generalist", algo="sac").resolve()
    assert sac.ppo is None and sac.off_policy == OffPolicySettings()
    assert TransferConfig.from_dict(json.loads(json.dumps(sac.to_dict()))) == sac
    ppo = TransferConfig("pendulum", "generalist").resolve()
    assert ppo.algo == "ppo" and ppo.ppo is not None and ppo.off_policy is None
    with pytest.raises(ValueError, match="unknown algo"):
        TransferConfig("pendulum", "generalist", algo="dqn").resolve()
    with pytest.raises(ValueError, match="PPO settings"):
        TransferConfig("pendulum", "generalist", algo="tqc", ppo=ppo.ppo).resolve()
    with pytest.raises(ValueError, match="off-policy settings"):
        TransferConfig("pendulum", "generalist", off_policy=TINY).resolve()


class _Interrupt(BaseCallback):
    """Ctrl-C once training passed ``at`` steps."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise KeyboardInterrupt
        return True


class _InterruptedRun(TransferRun):
    def make_callbacks(self) -> list[Any]:
        return [*super().make_callbacks(), _Interrupt(120)]


@pytest.mark.parametrize("algo", ["sac", "tqc"])
def test_an_interrupted_off_policy_run_resumes_with_its_replay_buffer(algo: str, tmp_path: Path) -> None:
    config = TransferConfig(
        "pendulum",
        "generalist",
        timesteps=240,
        algo=algo,
        off_policy=TINY,
        eval_episodes=1,
        eval_freq=240,
        checkpoint_freq=60,
        video=False,
    )
    with pytest.raises(KeyboardInterrupt):
        _InterruptedRun(config, tmp_path, progress=False).run()
    saved = learner_class(algo).load(tmp_path / "checkpoint.zip", device="cpu")
    saved.load_replay_buffer(tmp_path / REPLAY_BUFFER_FILE)
    # SB3 calls the callbacks between a step and storing its transition: the Ctrl-C step's is lost.
    assert saved.num_timesteps == 120 and saved.replay_buffer.size() == 119
    resumed = TransferRun(config, tmp_path, resume=True, progress=False)
    result = resumed.run()
    assert result["config"]["algo"] == algo
    assert resumed.model.replay_buffer.size() == 119 + 120  # the saved transitions, then its own
    model = load_model(tmp_path)
    assert isinstance(model, learner_class(algo)) and model.num_timesteps == 240
    assert not (tmp_path / REPLAY_BUFFER_FILE).exists() and not (tmp_path / "checkpoint.zip").exists()
    assert set(result["zero_shot"]) == {"interpolation", "extrapolation"}
    # evaluate_run loads it by its learner: the final zero-shot episodes again, the same returns.
    again = evaluate_run(tmp_path, {"interpolation": list(get_setup("pendulum").test["interpolation"])})
    assert again["timesteps"] == 240
    assert again["summary"]["interpolation"]["mean_return"] == pytest.approx(
        result["zero_shot"]["interpolation"]["mean_return"]
    )


def test_the_command_line_takes_the_learner_and_its_settings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cc_agents.cli import main

    out = tmp_path / "run"
    argv = ["transfer", "--env", "pendulum", "--agent", "generalist", "--timesteps", "60", "--out", str(out)]
    small = ["--off-policy", "n_envs=1", "--off-policy", "learning_starts=20", "--off-policy", "batch_size=8"]
    assert main([*argv, "--algo", "tqc", *small, "--eval-episodes", "1", "--no-video", "--quiet"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == "tqc" and config["ppo"] is None
    assert config["off_policy"]["learning_starts"] == 20 and config["off_policy"]["batch_size"] == 8
    with pytest.raises(SystemExit, match="--off-policy is for"):
        main([*argv[:-1], str(tmp_path / "other"), *small])
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--algo", "sac", "--off-policy", "n_steps=4"])
    assert exit_info.value.code == 2 and "--off-policy takes NAME=VALUE" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--goal-curriculum takes START END STEPS"):
        main([*argv[:-1], str(tmp_path / "third"), "--goal-curriculum", "0.02", "0.1", "many"])
