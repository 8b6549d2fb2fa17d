"""Evaluating a saved transfer run (``evaluate_run``, ``causal-curiosity evaluate``) on real short runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_agents import discover, infer
from cc_agents.cli import main
from cc_agents.code_wrapper import CausalCode
from cc_agents.transfer import TransferConfig, evaluate_run, get_setup, ppo_preset, train_agent
from cc_agents.transfer.evaluate import load_run, named_factor_sets
from cc_agents.transfer.run import EVAL_SEED, summarise
from cc_envs import make_population

# Trains PPO runs to evaluate: slow.
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("one_torch_thread")]
TINY = {"n_envs": 1, "n_steps": 64, "n_minibatches": 2, "n_epochs": 1}


@pytest.fixture(scope="module")
def graded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A causal agent with the graded code on the Hopper setup (a one-level tree, 128 PPO steps)."""
    setup = get_setup("hopper")
    population = make_population(setup.experiment_env_id, factors=list(setup.train), workers=1)
    try:
        tree = discover(population, levels=1, seed=0, num_plans=6, iterations=1, progress=False)
    finally:
        population.close()
    folder = tmp_path_factory.mktemp("graded")
    tree_path = tree.save(folder / "discovered.json")
    config = TransferConfig(
        "hopper",
        "causal",
        seed=2,
        timesteps=128,
        ppo=ppo_preset("mujoco", **TINY),
        eval_episodes=2,
        eval_freq=128,
        tree=str(tree_path),
        video=False,
        code="graded",
    )
    train_agent(config, folder / "run", progress=False)
    return folder / "run"


@pytest.fixture(scope="module")
def generalist_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Generalist trained on normalised rewards (which its evaluation does not see), 128 steps."""
    out = tmp_path_factory.mktemp("generalist") / "run"
    config = TransferConfig(
        "hopper",
        "generalist",
        seed=1,
        timesteps=128,
        ppo=ppo_preset("mujoco", normalize_reward=True, **TINY),
        eval_episodes=2,
        eval_freq=128,
        video=False,
    )
    train_agent(config, out, progress=False)
    return out


@pytest.mark.parametrize("which", ["graded_run", "generalist_run"])
def test_the_runs_own_test_sets_reproduce_its_final_zero_shot_record(
    which: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    run: Path = request.getfixturevalue(which)
    setup = get_setup("hopper")
    final = json.loads((run / "zero_shot.json").read_text())["evaluations"][-1]
    assert final["final"]
    out = tmp_path / "evaluation.json"
    result = evaluate_run(run, setup.test, n_episodes=2, seed=EVAL_SEED, out=out)
    assert {k: result[k] for k in ("timesteps", "final", "sets")} == final
    assert result["summary"] == summarise(final)
    agent = {"graded_run": "causal_graded", "generalist_run": "generalist"}[which]
    assert (result["agent"], result["run"], result["setup"]) == (agent, str(run), "hopper")
    assert (result["n_episodes"], result["eval_seed"], result["deterministic"]) == (2, EVAL_SEED, True)
    # The defaults are the run's episodes and seed; the file holds the same record.
    assert evaluate_run(run, setup.test)["sets"] == final["sets"]
    assert json.loads(out.read_text()) == result
    # Other reset seeds are other episodes.
    other = evaluate_run(run, setup.test, seed=EVAL_SEED + 2)["sets"]["extrapolation"]
    assert [r["returns"] for r in other] != [r["returns"] for r in final["sets"]["extrapolation"]]


def test_a_list_is_one_set_and_the_eval_env_appends_the_graded_code(graded_run: Path) -> None:
    result = evaluate_run(graded_run, [{"mass_scale": 1.3}, {"mass_scale": 0.5}], n_episodes=1, seed=3)
    assert list(result["sets"]) == ["given"]
    rows = result["sets"]["given"]
    assert [r["factors"] for r in rows] == [{"mass_scale": 1.3}, {"mass_scale": 0.5}]
    assert all(len(r["returns"]) == 1 for r in rows)
    assert set(result["summary"]["given"]["per_factors"]) == {"mass_scale=1.3", "mass_scale=0.5"}
    loaded = load_run(graded_run)
    try:
        assert isinstance(loaded.env, CausalCode) and loaded.env.code == "graded"
        assert loaded.env.observation_space.shape == loaded.model.observation_space.shape == (11 + 1,)
        obs, _ = loaded.env.reset(seed=0, options={"factors": {"mass_scale": 1.3}})
        twin = gym.make(loaded.tree.env_id, factors={"mass_scale": 1.3}, **loaded.tree.env_kwargs)
        graded = infer(twin, loaded.tree, graded=True)
        twin.close()
        np.testing.assert_allclose(obs[-1:], graded)
    finally:
        loaded.close()


def test_bad_factor_sets_and_folders_give_clear_errors(graded_run: Path, tmp_path: Path) -> None:
    for bad, match in (
        ([], "no factor sets"),
        ({}, "no factor sets"),
        ({"mass_scale": 1.3}, "one factor dict"),
        ([1.3], "must be a factor dict"),
        ({"heavy": []}, "'heavy' is empty"),
    ):
        with pytest.raises(ValueError, match=match):
            named_factor_sets(bad)
        with pytest.raises(ValueError, match=match):
            evaluate_run(graded_run, bad)
    with pytest.raises(ValueError, match=r"'given'\[1\].*mass_scale"):
        evaluate_run(graded_run, [{"mass_scale": 1.3}, {"mass_scale": 3.0}])
    with pytest.raises(ValueError, match="unknown factor"):
        evaluate_run(graded_run, [{"mass": 1.3}])
    with pytest.raises(FileNotFoundError, match="config.json"):
        evaluate_run(tmp_path, [{"mass_scale": 1.3}])
    training = tmp_path / "training"
    training.mkdir()
    shutil.copy(graded_run / "config.json", training / "config.json")
    (training / "checkpoint.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="model.zip.*still training"):
        evaluate_run(training, [{"mass_scale": 1.3}])
    # A run whose files do not belong together (another code than its model's) is refused.
    mixed = tmp_path / "mixed"
    shutil.copytree(graded_run, mixed)
    config = json.loads((mixed / "config.json").read_text())
    write = (mixed / "config.json").write_text
    write(json.dumps({**config, "code": "both"}))
    with pytest.raises(ValueError, match="shape"):
        evaluate_run(mixed, [{"mass_scale": 1.3}])
    (mixed / "tree.json").unlink()
    with pytest.raises(FileNotFoundError, match="tree.json"):
        evaluate_run(mixed, [{"mass_scale": 1.3}])


def test_the_cli_writes_evaluation_json(
    graded_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    shutil.copytree(graded_run, run)
    factors = json.dumps({"heavy": [{"mass_scale": 1.4}], "light": [{"mass_scale": 0.6}]})
    assert main(["evaluate", "--run", str(run), "--factors", factors, "--episodes", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("heavy: return ") for line in lines)
    assert any(line.startswith("light: return ") for line in lines)
    written = json.loads((run / "evaluation.json").read_text())
    assert list(written["sets"]) == ["heavy", "light"] and written["n_episodes"] == 1
    again = evaluate_run(run, {"heavy": [{"mass_scale": 1.4}], "light": [{"mass_scale": 0.6}]}, 1)
    assert again["sets"] == written["sets"]
    for bad in ("[{", '{"mass_scale": 1.3}', "[]"):
        with pytest.raises(SystemExit) as exit_:
            main(["evaluate", "--run", str(run), "--factors", bad])
        assert exit_.value.code == 2
        assert "--factors" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "--run", str(tmp_path / "none"), "--factors", "[{}]"])
    assert exit_.value.code == 2 and "config.json" in capsys.readouterr().err
