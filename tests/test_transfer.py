"""The transfer agents: PPO presets, the envs each agent sees, and whole runs (real PPO, short)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO

import cc_envs  # noqa: F401
from cc_agents import discover, infer
from cc_agents.context import factor_key
from cc_agents.discovery import ExperimentTree
from cc_agents.transfer import (
    AGENTS,
    PPO_PRESETS,
    SETUPS,
    PPOSettings,
    TransferConfig,
    get_setup,
    load_model,
    make_agent_env,
    ppo_preset,
    train_agent,
)
from cc_agents.transfer.agents import training_sets
from cc_agents.transfer.cli import setup_name
from cc_agents.transfer.run import evaluation_sets
from cc_envs import make_population

pytestmark = pytest.mark.usefixtures("one_torch_thread")
REPO = Path(__file__).resolve().parents[1]
TINY = {"n_envs": 1, "n_steps": 64, "n_minibatches": 2, "n_epochs": 1}


@pytest.fixture(scope="module")
def hopper_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-level tree on the Hopper setup's training masses (a small CEM budget)."""
    setup = get_setup("hopper")
    population = make_population(setup.experiment_env_id, factors=list(setup.train), workers=1)
    try:
        tree = discover(population, levels=1, seed=0, num_plans=6, iterations=1, progress=False)
    finally:
        population.close()
    assert tree.root.is_split and set(tree.codes[:, 0]) == {0, 1}
    return tree.save(tmp_path_factory.mktemp("tree") / "tree.json")


def test_paper_preset_maps_ppo2_to_sb3() -> None:
    paper = PPO_PRESETS["paper"]
    kwargs = paper.sb3_kwargs()
    # PPO2: n_steps per env x 10 envs, split into 1000 minibatches -> SB3's minibatch size 50.
    assert (paper.n_envs, kwargs["n_steps"], kwargs["batch_size"], kwargs["n_epochs"]) == (10, 5000, 50, 4)
    assert (kwargs["gamma"], kwargs["ent_coef"], kwargs["learning_rate"]) == (0.9995, 0.0, 2.5e-4)
    assert (kwargs["vf_coef"], kwargs["max_grad_norm"]) == (0.5, 10.0)
    assert kwargs["policy_kwargs"] == {"net_arch": [256, 128]}
    assert PPOSettings.from_dict(paper.to_dict()) == paper


def test_ppo_settings_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="multiple of n_minibatches"):
        PPOSettings(n_envs=1, n_steps=100, n_minibatches=3)
    with pytest.raises(ValueError, match="n_steps"):
        PPOSettings(n_steps=0)
    with pytest.raises(ValueError, match="unknown PPO preset"):
        ppo_preset("fast")
    with pytest.raises(ValueError, match="unknown PPO setting"):
        ppo_preset("paper", n_step=10)


def test_sb3_builds_the_preset_network() -> None:
    env = make_agent_env(get_setup("hopper"), "generalist")
    model = PPO("MlpPolicy", env, device="cpu", **ppo_preset("mujoco").sb3_kwargs())
    layers = [m.out_features for m in model.policy.mlp_extractor.policy_net if hasattr(m, "out_features")]
    assert layers == [256, 128]
    assert model.batch_size == 64 and model.n_steps == 2048
    env.close()


def test_setups_and_agents_see_the_right_inputs(hopper_tree: Path) -> None:
    tree = ExperimentTree.load(hopper_tree)
    setup = get_setup("hopper")
    dims = {}
    for agent in AGENTS:
        env = make_agent_env(setup, agent, tree)
        dims[agent] = env.observation_space.shape[0]
        env.close()
    assert dims == {"causal": 12, "generalist": 11, "specialist": 11, "oracle": 12}
    # The Specialist trains on every test set, the others on the training sets; none overlap.
    assert training_sets(setup, "specialist") == setup.test["interpolation"] + setup.test["extrapolation"]
    assert training_sets(setup, "causal") == setup.train
    assert not set(map(str, setup.train)) & set(map(str, setup.specialist_train))
    # The paper's 57-D and 58-D inputs on the TriFinger tasks.
    for name, levels in (("transfer_mass", 1), ("transfer_size_mass", 2)):
        env = make_agent_env(SETUPS[name], "generalist")
        assert env.observation_space.shape == (56,)
        assert SETUPS[name].levels == levels
        env.close()


@pytest.mark.slow
def test_a_tower_run_codes_the_heavier_block_and_keeps_the_first_block_lifted(tmp_path: Path) -> None:
    from cc_envs.manipulation.stacking_task import heavier_block

    tree = REPO / "experiments" / "records" / "trees" / "tower_seed0.json"
    config = TransferConfig(
        "stacking_tower",
        "causal",
        seed=0,
        timesteps=128,
        ppo=ppo_preset("trifinger", **TINY),
        eval_episodes=1,
        eval_freq=128,
        tree=str(tree),
        video=False,
        env_kwargs={"max_episode_steps": 40},
    )
    result = train_agent(config, tmp_path, progress=False)
    setup = get_setup("stacking_tower")
    per_factors = result["zero_shot"]["unseen_pairs"]["per_factors"]
    assert len(per_factors) == len(setup.test["unseen_pairs"]) == 8
    for entry in per_factors.values():
        assert len(entry["outcomes"]) == 1
        assert set(entry["outcomes"][0]) == {"first_lifted", "first_moved"}
        assert entry["outcomes"][0]["first_lifted"] in (-1, 0, 1)
    # The tree's root tells which block is heavy: z[0] follows it on the unseen pairs too.
    sides = {}
    for entry in per_factors.values():
        code = result["codes"]["unseen_pairs"][factor_key(entry["factors"])]
        sides.setdefault(heavier_block(entry["factors"]), set()).add(code[0])
    assert len(sides[0]) == len(sides[1]) == 1 and sides[0] != sides[1]
    env = make_agent_env(setup, "oracle")
    assert env.observation_space.shape == (86,)  # 84 + both masses
    env.close()


def test_no_ground_truth_reaches_the_causal_or_generalist_policy(hopper_tree: Path) -> None:
    """With the same seed, two masses give the same observation except for the code (which is
    infer's on a twin); the Oracle's differs in its factor entry."""
    tree = ExperimentTree.load(hopper_tree)
    setup = get_setup("hopper")
    light, heavy = {"mass_scale": 0.5}, {"mass_scale": 1.4}
    obs = {}
    for agent in ("causal", "generalist", "oracle"):
        env = make_agent_env(setup, agent, tree)
        obs[agent] = [env.reset(seed=3, options={"factors": f})[0] for f in (light, heavy)]
        if agent == "causal":
            twin_codes = []
            for f in (light, heavy):
                twin = gym.make(tree.env_id, factors=f, **tree.env_kwargs)
                twin_codes.append(infer(twin, tree))
                twin.close()
        env.close()
    np.testing.assert_array_equal(obs["generalist"][0], obs["generalist"][1])
    np.testing.assert_array_equal(obs["causal"][0][:-1], obs["causal"][1][:-1])
    assert [o[-1] for o in obs["causal"]] == [float(c[0]) for c in twin_codes]
    assert obs["oracle"][0][-1] != obs["oracle"][1][-1]


def test_bad_input_gives_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown agent"):
        TransferConfig("hopper", "expert").resolve()
    with pytest.raises(ValueError, match="unknown transfer setup"):
        TransferConfig("cartpole", "causal").resolve()
    with pytest.raises(ValueError, match="no transfer setup"):
        setup_name("CausalMass-v0")
    assert setup_name("CausalTransferSizeMass-v0") == "transfer_size_mass"
    with pytest.raises(ValueError, match="needs the experiment tree"):
        make_agent_env(get_setup("hopper"), "causal")
    with pytest.raises(FileNotFoundError, match="no model"):
        load_model(tmp_path)
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        train_agent(TransferConfig("hopper", "generalist"), tmp_path, resume=True, progress=False)
    with pytest.raises(FileNotFoundError, match="no model to adapt"):
        train_agent(
            TransferConfig("hopper", "generalist", adapt_from=str(tmp_path)), tmp_path / "a", progress=False
        )
    with pytest.raises(ValueError, match="takes the tree of the run it adapts"):
        TransferConfig("hopper", "causal", tree="t.json", adapt_from=str(tmp_path)).resolve()
    # Factors outside the validity bounds are refused by the schedule before anything runs.
    with pytest.raises(ValueError, match="mass_scale"):
        make_agent_env(get_setup("hopper"), "generalist", factor_sets=[{"mass_scale": 3.0}])


@pytest.mark.slow
def test_a_causal_run_writes_its_model_curve_and_zero_shot_results(tmp_path: Path, hopper_tree: Path) -> None:
    config = TransferConfig(
        "hopper",
        "causal",
        seed=1,
        timesteps=256,
        ppo=ppo_preset("mujoco", **TINY),
        eval_episodes=1,
        eval_freq=128,
        tree=str(hopper_tree),
        video=True,
    )
    result = train_agent(config, tmp_path, progress=False)
    for name in (
        "config.json",
        "model.zip",
        "curve.csv",
        "curve.png",
        "zero_shot.json",
        "result.json",
        "factor_stats.json",
        "tree.json",
        "policy.gif",
        "logs/progress.csv",
    ):
        assert (tmp_path / name).is_file(), name
    assert not (tmp_path / "checkpoint.zip").exists()
    assert result["timesteps"] == 256
    assert set(result["zero_shot"]) == set(result["random_zero_shot"]) == {"interpolation", "extrapolation"}
    assert set(result["zero_shot"]["extrapolation"]["per_factors"]) == {
        f"mass_scale={m}" for m in (1.2, 1.3, 1.4, 1.5)
    }
    # The codes in the record are infer's, and the saved curve holds every training episode.
    tree = ExperimentTree.load(hopper_tree)
    for key, code in result["codes"]["train"].items():
        env = gym.make(tree.env_id, factors={"mass_scale": float(key.split("=")[1])})
        assert infer(env, tree).tolist() == code
        env.close()
    with open(tmp_path / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    stats = json.loads((tmp_path / "factor_stats.json").read_text())["episodes"]
    assert len(rows) == result["episodes"] == sum(len(v) for v in stats.values())
    steps = [int(r["timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] <= 256
    # Training factors come round robin from the setup's training sets.
    assert {r["factors"] for r in rows} <= {
        f"mass_scale={f['mass_scale']}" for f in get_setup("hopper").train
    }
    model = load_model(tmp_path)
    assert model.observation_space.shape == (12,)
    evaluations = json.loads((tmp_path / "zero_shot.json").read_text())["evaluations"]
    assert [e["timesteps"] for e in evaluations] == [128, 256, 256] and evaluations[-1]["final"]
    with pytest.raises(ValueError, match="already holds a run"):
        train_agent(config, tmp_path, progress=False)
    with pytest.raises(ValueError, match="cannot adapt"):
        train_agent(
            TransferConfig("hopper", "generalist", adapt_from=str(tmp_path)), tmp_path / "x", progress=False
        )


@pytest.mark.slow
def test_ctrl_c_leaves_a_checkpoint_that_resume_continues(tmp_path: Path) -> None:
    out = tmp_path / "run"
    command = [
        sys.executable,
        "-m",
        "cc_agents.cli",
        "transfer",
        "--env",
        "CausalHopper-v0",
        "--agent",
        "generalist",
        "--timesteps",
        "3000",
        "--checkpoint-freq",
        "64",
        "--eval-episodes",
        "1",
        "--no-video",
        "--quiet",
        "--out",
        str(out),
        "--ppo",
        "n_steps=64",
        "--ppo",
        "n_minibatches=2",
        "--ppo",
        "n_epochs=1",
        "--ppo",
        "normalize_reward=true",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # The child gets Python's own Ctrl-C handler even if an earlier test left SIGINT ignored here
    # (a child inherits an ignored signal, and Python then installs no KeyboardInterrupt).
    process = subprocess.Popen(
        command,
        cwd=REPO,
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.zip").exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "--resume" in stderr
    interrupted = PPO.load(out / "checkpoint.zip", device="cpu")
    assert 0 < interrupted.num_timesteps < 3000
    state = json.loads((out / "state.json").read_text())
    assert set(state) == {"episodes", "evaluations", "wall_s"}
    # The reward normaliser's running statistics, by SB3's VecNormalize.save (without the sub-envs).
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    hopper = DummyVecEnv([lambda: gym.make("CausalHopper-v0")])
    stats = VecNormalize.load(str(out / "vecnormalize.pkl"), hopper)
    assert stats.ret_rms.count > 1 and not stats.norm_obs and stats.norm_reward
    stats.close()
    # Checkpoints written before named the same pickle reward_norm.pkl: a resume still reads it.
    (out / "vecnormalize.pkl").rename(out / "reward_norm.pkl")
    # Resuming with other settings is refused; with the same ones it finishes the budget.
    other = [c if c != "3000" else "4000" for c in command]
    refused = subprocess.run(
        other + ["--resume"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )
    assert refused.returncode == 2 and "holds a run with other settings" in refused.stderr, refused.stderr
    assert "'timesteps': 3000" in refused.stderr  # the saved settings, named
    done = subprocess.run(
        command + ["--resume"], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    result = json.loads((out / "result.json").read_text())
    assert 3000 <= result["timesteps"] < 3000 + 64
    assert (out / "logs_resumed_1" / "progress.csv").is_file()
    running = {"checkpoint.zip", "state.json", "vecnormalize.pkl", "reward_norm.pkl"}
    assert running & {p.name for p in out.iterdir()} == set()


@pytest.mark.slow
def test_the_campaign_saves_each_run_resumes_and_tabulates(tmp_path: Path) -> None:
    """Three agents x two seeds and the adaptations on the Hopper (tiny budget): one record per run,
    a rerun does nothing new, and the table's paired differences are the records'."""
    script = REPO / "experiments" / "transfer_campaign.py"
    tiny = ["--ppo", "n_steps=64", "--ppo", "n_minibatches=2", "--ppo", "n_epochs=1"]
    command = [
        sys.executable,
        str(script),
        "--setup",
        "hopper",
        "--agents",
        "generalist",
        "specialist",
        "oracle",
        "--seeds",
        "0",
        "1",
        "--timesteps",
        "128",
        "--adapt",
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
    first = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    records = json.loads((tmp_path / "records" / "transfer_hopper.json").read_text())["runs"]
    keys = [
        (r["config"]["agent"], r["config"]["seed"], r["config"]["adapt_from"] is not None) for r in records
    ]
    assert sorted(keys) == sorted(
        [(a, s, False) for a in ("generalist", "specialist", "oracle") for s in (0, 1)]
        + [(a, s, True) for a in ("generalist", "oracle") for s in (0, 1)]
    )
    assert not any(r["config"]["video"] or (Path(r["run_dir"]) / "policy.gif").exists() for r in records)
    # An adaptation starts from its trained run and trains on the test factors.
    adapted = next(r for r in records if r["config"]["adapt_from"] and r["config"]["agent"] == "oracle")
    assert adapted["config"]["adapt_from"].endswith("oracle_" + str(adapted["config"]["seed"]))
    with open(Path(adapted["run_dir"]) / "curve.csv") as f:
        factors = {row["factors"] for row in csv.DictReader(f)}
    assert factors <= {f"mass_scale={f['mass_scale']}" for f in get_setup("hopper").specialist_train}
    again = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and again.stdout == ""
    table = subprocess.run(
        [
            sys.executable,
            str(script),
            "--setup",
            "hopper",
            "--tabulate",
            "--records",
            str(tmp_path / "records"),
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    assert table.returncode == 0, table.stderr
    assert "| generalist | 2 |" in table.stdout and "Adaptation" in table.stdout
    # No causal runs here, so no paired difference rows; the per-agent means are the records'.
    gen = [
        r["zero_shot"]["extrapolation"]["mean_return"]
        for r in records
        if r["config"]["agent"] == "generalist" and not r["config"]["adapt_from"]
    ]
    row = next(line for line in table.stdout.splitlines() if line.startswith("| generalist |"))
    assert f"{np.mean(gen):.0f} ±" in row


def test_importing_the_packages_and_the_cli_loads_neither_sb3_nor_torch() -> None:
    """The rl extra is optional: only training imports it."""
    code = (
        "import sys, cc_envs, cc_agents, cc_agents.transfer, cc_agents.cli;"
        "cc_agents.cli.build_parser();"
        "print(sorted(m for m in ('stable_baselines3', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _tiny_transfer_mass(**overrides: Any) -> TransferConfig:
    """A Generalist on TransferMass for one short rollout, evaluated once on one episode per set."""
    settings: dict[str, Any] = {
        "timesteps": 150,
        "eval_episodes": 1,
        "eval_freq": 150,
        "video": False,
        "ppo": ppo_preset("trifinger", n_envs=1, n_steps=150, n_minibatches=2, n_epochs=1),
    }
    return TransferConfig("transfer_mass", "generalist", **{**settings, **overrides})


@pytest.mark.slow
def test_env_kwargs_reach_every_env_of_a_run(tmp_path: Path) -> None:
    """CausalWorld's shaped reward on TransferMass: training, evaluation and the random baseline all
    use it (the dense reward is about -1000 x 0.1 m per step, the shaped one near 0 for random play)."""
    config = _tiny_transfer_mass(env_kwargs={"reward": "shaped"})
    result = train_agent(config, tmp_path, progress=False)
    assert result["config"]["env_kwargs"] == {"reward": "shaped"}
    assert abs(result["random_return"]) < 1000
    assert abs(result["zero_shot"]["unseen_mass"]["mean_return"]) < 1000
    with open(tmp_path / "curve.csv") as f:
        assert all(abs(float(r["return"])) < 1000 for r in csv.DictReader(f))


def test_a_run_evaluates_its_training_sets_where_asked(tmp_path: Path) -> None:
    """``eval_training``: every training factor set is evaluated like the test sets, first, as
    ``training``; the full pushing reward (with its goal overlap) on MuJoCo reaches the run."""
    setup = get_setup("transfer_mass")
    config = _tiny_transfer_mass(env_kwargs={"reward": "pushing", "simulator": "mujoco"}, eval_training=True)
    result = train_agent(config, tmp_path, progress=False)
    assert json.loads((tmp_path / "config.json").read_text())["eval_training"] is True
    final = json.loads((tmp_path / "zero_shot.json").read_text())["evaluations"][-1]
    assert list(final["sets"]) == ["training", "unseen_mass"]
    assert [row["factors"] for row in final["sets"]["training"]] == [dict(f) for f in setup.train]
    training = final["sets"]["training"]
    assert all(len(row["successes"]) == 1 and row["successes"][0] in (True, False) for row in training)
    assert 0.0 <= result["zero_shot"]["training"]["success_rate"] <= 1.0
    assert set(result["zero_shot"]) == {"training", "unseen_mass"}
    with pytest.raises(ValueError, match="names a test set 'training'"):
        evaluation_sets(dataclasses.replace(setup, test={"training": setup.train}), training=True)
    assert list(evaluation_sets(setup)) == ["unseen_mass"]


def test_a_goal_curriculum_reaches_the_training_envs_and_resumes_from_the_step_count(tmp_path: Path) -> None:
    from cc_agents.transfer.run import TransferRun

    class Probe(TransferRun):
        def learn(self, callbacks: list) -> None:
            super().learn(callbacks)
            self.seen = self.venv.get_attr("goal_distance")

    config = _tiny_transfer_mass(
        timesteps=300,
        eval_freq=300,
        ppo=ppo_preset("trifinger", n_envs=2, n_steps=75, n_minibatches=2, n_epochs=1),
        env_kwargs={"simulator": "mujoco"},
        goal_curriculum=(0.02, 0.10, 300),
    )
    run = Probe(config, tmp_path, progress=False)
    run.run()
    # Set at the start of the second and last rollout, after 150 of the 300 steps.
    assert run.seen == pytest.approx([0.06, 0.06])
    with open(tmp_path / "logs" / "progress.csv") as f:
        logged = [float(r["curriculum/goal_distance"]) for r in csv.DictReader(f)]
    assert logged == pytest.approx([0.02, 0.06])
    assert run.eval_env.unwrapped.goal_distance is None  # evaluations keep the task's own goals
    assert TransferConfig.from_dict(json.loads((tmp_path / "config.json").read_text())) == config.resolve()
    with pytest.raises(ValueError, match="goal_curriculum needs 0 < start <= end"):
        TransferConfig("transfer_mass", "generalist", goal_curriculum=(0.1, 0.05, 10)).resolve()


def test_the_pilots_run_their_cells_as_campaigns_and_tabulate_the_training_success(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A tiny cell of ``experiments/trifinger_pilots.py``: both agents run as a tagged campaign on
    MuJoCo with the pushing reward, the curriculum and the training sets evaluated; the table's row
    holds each run's training success as its record has it."""
    import importlib.util

    script = REPO / "experiments" / "trifinger_pilots.py"
    spec = importlib.util.spec_from_file_location("trifinger_pilots", script)
    assert spec is not None and spec.loader is not None
    pilots = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "trifinger_pilots", pilots)  # its dataclass looks itself up
    spec.loader.exec_module(pilots)
    monkeypatch.setattr(pilots, "HERE", REPO / "experiments")
    tiny = ("n_envs=1", "learning_starts=50", "batch_size=16", "net_arch=16,16")
    cell = pilots.Cell("sac", "pushing", 150, curriculum=(0.02, 0.1, 150), off_policy=tiny)
    monkeypatch.setattr(pilots, "CELLS", {"tiny": cell})
    monkeypatch.chdir(tmp_path)
    records = tmp_path / "records"
    argv = ["x", "--cells", "tiny", "--records", str(records), "--quiet", "--eval-freq=150"]
    argv += ["--eval-episodes=1", "--no-video"]
    monkeypatch.setattr(sys, "argv", argv)
    pilots.main()
    saved = json.loads((records / "transfer_transfer_mass_pilot_tiny.json").read_text())["runs"]
    assert sorted(r["config"]["agent"] for r in saved) == ["generalist", "oracle"]
    assert all(r["config"]["algo"] == "sac" and r["config"]["eval_training"] for r in saved)
    assert all(r["config"]["env_kwargs"] == {"simulator": "mujoco", "reward": "pushing"} for r in saved)
    assert not any(r["config"]["video"] or (Path(r["run_dir"]) / "policy.gif").exists() for r in saved)
    table = pilots.tabulate(records).splitlines()
    assert len(table) == 4
    for record in saved:
        row = next(line for line in table if f"| {record['config']['agent']} |" in line)
        assert f"| {record['zero_shot']['training']['success_rate']:.2f} |" in row
        final = record["evaluations"][-1]["sets"]["training"]
        placed = np.mean([d <= 0.02 for r in final for d in r["goal_distances"]])
        assert f" | {placed:.2f} | " in row
        assert "| 0.02 to 0.1 m over 150 |" in row


def test_binned_curve_averages_the_episodes_of_each_span() -> None:
    from cc_agents.transfer.run import binned_curve

    rows = [{"timesteps": t, "return": r} for t, r in ((5, 1.0), (10, 3.0), (20, 5.0), (95, 7.0), (100, 9.0))]
    curve = binned_curve(rows, 100, bins=10)
    # Episodes ending at 5 and 10 fall in (0, 10], 20 in (10, 20], 95 and 100 in (90, 100].
    assert curve == {"steps": [10.0, 20.0, 100.0], "returns": [2.0, 5.0, 8.0]}
    assert binned_curve([], 100) == {"steps": [], "returns": []}


@pytest.mark.parametrize(
    ("flag", "message"),
    [
        ("gamma", "--ppo takes NAME=VALUE with NAME one of"),
        ("gama=0.9", "--ppo takes NAME=VALUE with NAME one of"),
        ("n_steps=many", "--ppo n_steps: invalid literal for int"),
        ("normalize_reward=maybe", "--ppo normalize_reward takes true or false, got 'maybe'"),
        ("net_arch=64,x", "--ppo net_arch: invalid literal for int"),
        ("gamma=1.5", "gamma must lie in (0, 1], got 1.5"),
        ("n_minibatches=7", "n_minibatches"),
    ],
)
def test_bad_ppo_values_are_clear_errors_before_any_training(
    flag: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cc_agents.cli import main

    out = tmp_path / "run"
    argv = ["transfer", "--env", "hopper", "--agent", "generalist", "--timesteps", "64", "--out", str(out)]
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--ppo", flag])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())  # nothing trained, nothing written


@pytest.mark.slow
def test_the_causal_agent_without_a_tree_discovers_one_with_its_seed_and_trains_on_sub_processes(
    tmp_path: Path,
) -> None:
    """``transfer --agent causal`` without ``--tree``, 2 sub-envs in worker processes: the run saves
    the tree the setup's discovery gives for its seed, and codes every factor set by it."""
    from cc_agents.cli import main
    from cc_agents.transfer.run import setup_tree

    out = tmp_path / "run"
    tiny = ["--ppo", "n_envs=2", "--ppo", "n_steps=32", "--ppo", "n_minibatches=2", "--ppo", "n_epochs=1"]
    argv = ["transfer", "--env", "hopper", "--agent", "causal", "--seed", "3", "--timesteps", "64"]
    argv += [*tiny, "--eval-episodes", "1", "--no-video", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    saved = ExperimentTree.load(out / "tree.json")
    assert saved.to_dict() == setup_tree(get_setup("hopper"), 3, progress=False).to_dict()
    result = json.loads((out / "result.json").read_text())
    assert result["timesteps"] >= 64
    setup = get_setup("hopper")
    every = {"train": setup.train, **setup.test}
    assert set(result["codes"]) == set(every)
    for name, sets in every.items():
        assert set(result["codes"][name]) == {factor_key(f) for f in sets}
        for factors in sets:
            env = gym.make("CausalHopper-v0", factors=dict(factors))
            try:
                assert result["codes"][name][factor_key(factors)] == infer(env, saved).tolist()
            finally:
                env.close()


@pytest.mark.slow
def test_sub_envs_start_their_schedules_apart_and_autoreset_in_worker_processes() -> None:
    """3 Oracle sub-envs over the Hopper's 9 training masses in 2 worker processes: sub-env i starts
    at set 3i and takes the next set at each episode end, whose info holds the terminal observation."""
    from cc_agents.transfer.agents import make_training_vec_env

    setup = get_setup("hopper")
    sets = list(setup.train)
    oracle = make_agent_env(setup, "oracle")
    entries = [oracle.reset(seed=0, options={"factors": dict(f)})[0][-1] for f in sets]  # the true factor
    oracle.close()
    assert len(set(entries)) == len(sets)
    venv = make_training_vec_env(setup, "oracle", None, 3, 0, workers=2)

    def shown(obs: np.ndarray) -> list[int]:  # which training set each sub-env's Oracle entry names
        return [int(np.argmin(np.abs(np.asarray(entries) - v))) for v in obs[:, -1]]

    try:
        obs = venv.reset()
        seen = [[i] for i in shown(obs)]
        assert seen == [[0], [3], [6]]
        rng = np.random.default_rng(0)
        while min(len(s) for s in seen) < 3:
            obs, _, dones, infos = venv.step(rng.uniform(-1, 1, (3, 3)).astype(np.float32))
            for i in np.flatnonzero(dones):
                assert infos[i]["terminal_observation"].shape == obs[i].shape
                assert "episode" in infos[i]  # Monitor's record of the finished episode
                seen[i].append(shown(obs)[i])
    finally:
        venv.close()
    for i, visited in enumerate(seen):
        assert visited[:3] == [(3 * i + k) % len(sets) for k in range(3)]


@pytest.mark.slow
def test_ctrl_c_in_a_terminal_stops_a_run_with_worker_processes_cleanly(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group (the run and its 2 sub-env workers): the run saves
    its checkpoint and exits 130, the workers exit with it, and no worker prints a traceback."""
    import psutil

    out = tmp_path / "run"
    command = [sys.executable, "-m", "cc_agents.cli", "transfer", "--env", "CausalHopper-v0"]
    command += ["--agent", "generalist", "--timesteps", "20000", "--checkpoint-freq", "64"]
    command += ["--eval-episodes", "1", "--no-video", "--quiet", "--out", str(out)]
    command += ["--ppo", "n_envs=2", "--ppo", "n_steps=32", "--ppo", "n_minibatches=2", "--ppo", "n_epochs=1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}

    def own_group() -> None:  # a terminal's foreground job: its own group, Python's Ctrl-C handler
        os.setpgrp()
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    process = subprocess.Popen(
        command, cwd=REPO, env=env, stderr=subprocess.PIPE, text=True, preexec_fn=own_group
    )
    deadline = time.monotonic() + 180
    while not (out / "checkpoint.zip").exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    workers = [p.pid for p in psutil.Process(process.pid).children(recursive=True)]
    assert len(workers) >= 2, "the sub-envs run in worker processes"
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "--resume" in stderr and "Traceback" not in stderr, stderr
    assert 0 < PPO.load(out / "checkpoint.zip", device="cpu").num_timesteps < 20000
    time.sleep(1.0)
    alive = [pid for pid in workers if psutil.pid_exists(pid) and psutil.Process(pid).status() != "zombie"]
    assert alive == [], "worker processes outlived the run"
