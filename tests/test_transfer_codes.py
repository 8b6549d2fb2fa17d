"""The causal agent's code in transfer runs: labels, the shuffled control, the config, the verdict."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cc_agents.transfer import TRANSFER_CODES, TransferConfig, agent_label, get_setup, parse_label
from cc_agents.transfer.agents import code_substitutes

# PPO campaigns of the graded and shuffled codes: slow.
pytestmark = pytest.mark.slow

# The verdict and the shares are still computed in the campaign script (it imports only the
# package): load it from its file, without putting experiments/ on the path.
_spec = importlib.util.spec_from_file_location(
    "transfer_campaign", Path(__file__).resolve().parents[1] / "experiments" / "transfer_campaign.py"
)
transfer_campaign = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(transfer_campaign)


def test_labels_name_the_causal_agent_with_its_code_and_parse_back() -> None:
    assert agent_label("causal") == "causal" and agent_label("oracle") == "oracle"
    for code in TRANSFER_CODES:
        label = agent_label("causal", code)
        assert parse_label(label) == ("causal", code)
    assert agent_label("causal", "graded") == "causal_graded"
    assert parse_label("generalist") == ("generalist", "binary")
    with pytest.raises(ValueError, match="unknown agent 'causal_fuzzy'"):
        parse_label("causal_fuzzy")


def test_shuffled_codes_permute_the_training_sets_with_no_set_keeping_its_own() -> None:
    setup = get_setup("hopper")
    keys = [json.dumps(dict(f), sort_keys=True) for f in setup.train]
    for seed in range(20):
        subs = code_substitutes(setup, "shuffled", seed)
        assert sorted(subs) == sorted(keys)
        targets = [json.dumps(v, sort_keys=True) for v in subs.values()]
        assert sorted(targets) == sorted(keys)  # a permutation
        assert all(json.dumps(subs[k], sort_keys=True) != k for k in keys)  # no fixed point
    assert code_substitutes(setup, "shuffled", 3) == code_substitutes(setup, "shuffled", 3)
    assert code_substitutes(setup, "shuffled", 3) != code_substitutes(setup, "shuffled", 4)
    assert code_substitutes(setup, "graded", 3) == {} == code_substitutes(setup, "binary", 3)


def test_the_config_records_the_code_and_refuses_bad_ones() -> None:
    config = TransferConfig("hopper", "causal", code="graded").resolve()
    assert config.code == "graded" and config.to_dict()["code"] == "graded"
    assert TransferConfig.from_dict(config.to_dict()) == config
    old = config.to_dict()
    del old["code"]  # records written before the graded codes
    assert TransferConfig.from_dict(old).code == "binary"
    with pytest.raises(ValueError, match="unknown code 'gradual'"):
        TransferConfig("hopper", "causal", code="gradual").resolve()
    with pytest.raises(ValueError, match="--code is for the causal agent, not 'oracle'"):
        TransferConfig("hopper", "oracle", code="graded").resolve()


def _record(label: str, seed: int, extrapolation: float) -> dict:
    agent, code = parse_label(label)
    return {
        "config": {"agent": agent, "code": code, "seed": seed},
        "zero_shot": {"x": {"mean_return": extrapolation}},
    }


def test_recovered_share_is_the_ratio_of_mean_paired_gains_with_a_bootstrap_interval() -> None:
    generalist = {s: 500.0 + 10 * s for s in range(6)}
    oracle = {s: 2500.0 + 30 * s for s in range(6)}
    causal = {s: generalist[s] + 0.5 * (oracle[s] - generalist[s]) for s in range(6)}
    share, low, high, n = transfer_campaign.recovered_share(causal, generalist, oracle)
    assert n == 6 and share == pytest.approx(0.5) and low == pytest.approx(0.5) and high == pytest.approx(0.5)
    rng = np.random.default_rng(0)
    noisy = {s: causal[s] + rng.normal(0, 300) for s in range(6)}
    share, low, high, _ = transfer_campaign.recovered_share(noisy, generalist, oracle)
    gains = np.mean([noisy[s] - generalist[s] for s in range(6)])
    edge = np.mean([oracle[s] - generalist[s] for s in range(6)])
    assert share == pytest.approx(gains / edge) and low < share < high
    # Only the seeds all three ran count.
    share, *_, n = transfer_campaign.recovered_share({0: 1500.0, 9: 0.0}, generalist, oracle)
    assert n == 1 and share == pytest.approx((1500 - 500) / 2000)


def test_the_verdict_reports_no_share_where_the_oracle_has_no_edge() -> None:
    setup = type("Setup", (), {"test": {"x": ()}})()
    by_agent = {
        "generalist": [_record("generalist", s, 1000.0 + s) for s in range(4)],
        "oracle": [_record("oracle", s, 1000.0 - s) for s in range(4)],
        "causal_graded": [_record("causal_graded", s, 1200.0) for s in range(4)],
    }
    rows = [line for line in transfer_campaign.verdict(by_agent, setup) if line.startswith("| `x`")]
    assert len(rows) == 1 and "no edge to recover" in rows[0]
    by_agent["oracle"] = [_record("oracle", s, 2000.0 + 5 * s) for s in range(4)]
    rows = [line for line in transfer_campaign.verdict(by_agent, setup) if line.startswith("| `x`")]
    edge = np.mean([1000.0 - s + 5 * s for s in range(4)])
    share = np.mean([200.0 - s for s in range(4)]) / edge
    assert f"{100 * share:.0f} %" in rows[0]


def test_the_pendulum_preset_explores_with_gsde_as_rl_zoo_tunes_it() -> None:
    from stable_baselines3 import PPO

    from cc_agents.transfer import make_agent_env, ppo_preset

    preset = ppo_preset("pendulum")
    assert (preset.n_envs, preset.n_steps, preset.batch_size, preset.gamma) == (4, 1024, 64, 0.9)
    env = make_agent_env(get_setup("pendulum"), "oracle")
    assert env.observation_space.shape == (5,)  # cos, sin, angular velocity, length, mass
    model = PPO("MlpPolicy", env, device="cpu", **preset.sb3_kwargs())
    assert model.use_sde and model.sde_sample_freq == 4
    env.close()
    assert not ppo_preset("mujoco").sb3_kwargs()["use_sde"]


def test_a_campaign_of_graded_and_shuffled_codes_records_what_each_policy_saw(tmp_path: Path) -> None:
    """Tiny hopper runs of causal_graded and causal_shuffled on the same tree: the shuffled z of the
    training sets is the graded z permuted (no set keeps its own), the test sets keep theirs."""
    import os
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    tiny = ["--ppo", "n_steps=64", "--ppo", "n_minibatches=2", "--ppo", "n_epochs=1"]
    command = [
        sys.executable,
        str(repo / "experiments" / "transfer_campaign.py"),
        "--setup",
        "hopper",
        "--agents",
        "causal_graded",
        "causal_shuffled",
        "--seeds",
        "0",
        "--timesteps",
        "128",
        "--eval-freq",
        "64",
        "--eval-episodes",
        "1",
        "--quiet",
        "--no-video",
        *tiny,
        "--runs",
        str(tmp_path / "runs"),
        "--records",
        str(tmp_path / "records"),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    records = json.loads((tmp_path / "records" / "transfer_hopper.json").read_text())["runs"]
    by_label = {transfer_campaign.label_of(r): r for r in records}
    assert sorted(by_label) == ["causal_graded", "causal_shuffled"]
    graded, shuffled = by_label["causal_graded"]["z"], by_label["causal_shuffled"]["z"]
    train_graded, train_shuffled = graded["train"], shuffled["train"]
    assert sorted(map(tuple, train_graded.values())) == sorted(map(tuple, train_shuffled.values()))
    assert all(train_graded[k] != train_shuffled[k] for k in train_graded)
    assert shuffled["extrapolation"] == graded["extrapolation"]
    for record in records:
        steps = record["experiment_steps"]
        assert steps["discovery"] > 0 and steps["infer"] > 0 and steps["factor_sets"] == 15
