"""Lifting and Travel: goal trajectories, the paper's reward, and the three planners on real pybullet."""

from __future__ import annotations

import csv
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs  # noqa: F401
from cc_agents import discover
from cc_agents.cli import main as cli_main
from cc_agents.downstream import (
    DownstreamSettings,
    discovery_timesteps,
    evaluate_plan,
    plan_task,
    trajectory_rewards,
)
from cc_agents.downstream.run import CURVE_COLUMNS, run_downstream
from cc_envs import make_population
from cc_envs.manipulation import downstream_tasks as dt

IDS = {"CausalLifting-v0": dt.LIFT_RISE_TIME, "CausalTravel-v0": dt.TRAVEL_TIME}
TINY = {"num_plans": 4, "iterations": 2}
PAIR = [{"mass": 0.1}, {"mass": 0.5}]


def _goal(env: gym.Env, obs: np.ndarray) -> np.ndarray:
    return obs[env.unwrapped.observation_slices["goal_position"]]


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_the_tasks_pass_the_checkers_and_their_goal_moves_then_stops(env_id: str, closing) -> None:
    env = closing(gym.make(f"cc_envs:{env_id}"))
    base = env.unwrapped
    assert env.observation_space.shape == (56,)
    assert (base.frame_skip, base.episode_steps) == (1, 198)
    assert base.fingertip_friction == dt.FINGERTIP_FRICTION
    assert [f["mass"] for f in base.experiment_grid()] == [0.1, 0.2, 0.3, 0.4, 0.5]
    check_env(base, skip_render_check=True)
    sb3_check_env(closing(gym.make(env_id)), warn=False)
    obs, info = env.reset(seed=0)
    start = obs[base.observation_slices["block_position"]]
    np.testing.assert_allclose(_goal(env, obs), start)
    goals, rewards, successes = [], [], []
    for _ in range(198):
        obs, reward, terminated, truncated, info = env.step(base.rest_action())
        goals.append(_goal(env, obs))
        rewards.append(reward)
        successes.append(info["is_success"])
        block = obs[base.observation_slices["block_position"]]
        # The paper's per-step term: minus the block-goal distance.
        assert reward == pytest.approx(-np.linalg.norm(block - goals[-1]))
        assert not terminated
    assert truncated
    goals = np.array(goals)
    moving = int(round(IDS[env_id] / base.dt))  # steps until the goal stops
    steps = np.diff(goals[:moving], axis=0)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-12)  # constant speed
    np.testing.assert_allclose(goals[moving - 1 :], np.broadcast_to(goals[-1], goals[moving - 1 :].shape))
    reach = np.linalg.norm(goals[-1] - start)
    if env_id == "CausalLifting-v0":
        assert np.allclose(goals[-1][:2], start[:2]) and dt.LIFT_HEIGHTS[0] <= reach <= dt.LIFT_HEIGHTS[1]
    else:
        assert goals[-1][2] == pytest.approx(start[2])
        assert reach == pytest.approx(dt.TRAVEL_SPEED * dt.TRAVEL_TIME)
    # A block left at rest never succeeds, though it sits on the goal at the start.
    assert not any(successes)


def test_the_goal_comes_from_the_seed_or_from_goal_seed(closing) -> None:
    env = closing(gym.make("CausalTravel-v0"))
    moved = []
    for seed in (1, 2):
        env.reset(seed=seed)
        moved.append(_goal(env, env.step(env.unwrapped.rest_action())[0]))
    assert not np.allclose(*moved)
    fixed = closing(gym.make("CausalTravel-v0", goal_seed=7, factors={"mass": 0.4}))
    ends = []
    for seed in (1, 2, None):
        fixed.reset(seed=seed)
        for _ in range(198):
            obs = fixed.step(fixed.unwrapped.rest_action())[0]
        ends.append(_goal(fixed, obs))
    np.testing.assert_array_equal(ends[0], ends[1])
    np.testing.assert_array_equal(ends[0], ends[2])
    with pytest.raises(ValueError, match="goal_seed"):
        gym.make("CausalTravel-v0", goal_seed=1.5)


def test_a_pickled_env_carries_its_moving_goal_on(closing) -> None:
    env = closing(gym.make("CausalLifting-v0", goal_seed=3)).unwrapped
    env.reset(seed=0)
    rest = env.rest_action()
    for _ in range(40):
        env.step(rest)
    copy = closing(pickle.loads(pickle.dumps(env)))
    for _ in range(60):
        a, b = env.step(rest), copy.step(rest)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]


def test_trajectory_reward_is_the_episode_return_and_discovery_cost_is_counted(closing) -> None:
    population = make_population("CausalLifting-v0", factors=PAIR, workers=1, goal_seed=2)
    try:
        plan = np.random.default_rng(0).uniform(-1, 1, (6, 9))
        rewards = trajectory_rewards(population.rollout(plan, 33))
        for i, factors in enumerate(PAIR):
            env = closing(gym.make("CausalLifting-v0", factors=factors, goal_seed=2))
            env.reset(seed=0)
            total = sum(env.step(a)[1] for a in np.repeat(plan, 33, axis=0))
            assert rewards[0, i] == pytest.approx(total)
        evaluation = evaluate_plan(population, plan, 33)
        assert evaluation["rewards"] == pytest.approx(list(rewards[0]))
        assert evaluation["factors"] == PAIR
    finally:
        population.close()
    mass = make_population("CausalMass-v0", factors=PAIR + [{"mass": 0.3}, {"mass": 0.4}], workers=1)
    try:
        tree = discover(mass, levels=1, seed=0, progress=False, **TINY)
        assert discovery_timesteps(tree) == mass.simulated_steps
    finally:
        mass.close()


@pytest.mark.parametrize(
    "planner",
    [
        pytest.param("curious", marks=pytest.mark.slow),
        "vanilla",
        pytest.param("additive", marks=pytest.mark.slow),
    ],
)
def test_planners_count_their_steps_and_repeat_for_any_number_of_workers(planner: str) -> None:
    start = np.random.default_rng(5).uniform(-0.5, 0.5, (6, 9)) if planner == "curious" else None
    results = []
    for workers in (1, 2):
        population = make_population("CausalTravel-v0", factors=PAIR, workers=workers, goal_seed=0)
        try:
            results.append(plan_task(population, planner, seed=3, start_plan=start, progress=False, **TINY))
        finally:
            population.close()
    one, two = results
    assert one.curve == two.curve
    np.testing.assert_array_equal(one.best_plan, two.best_plan)
    per_iteration = 4 * len(PAIR) * 198
    rest = len(PAIR) * 198 if planner == "additive" else 0
    assert [row["timesteps"] for row in one.curve] == [rest + per_iteration, rest + 2 * per_iteration]
    assert one.timesteps == rest + 2 * per_iteration
    best = [row["reward_best_so_far"] for row in one.curve]
    if planner != "additive":  # Additive ranks by its own objective: its task reward may fall
        assert best == sorted(best) and one.best_reward == best[-1]
        assert all(row["reward_best"] >= row["reward_mean"] for row in one.curve)
    if planner == "curious":
        population = make_population("CausalTravel-v0", factors=PAIR, workers=1, goal_seed=0)
        try:
            assert one.start_reward == pytest.approx(evaluate_plan(population, start, 33)["reward"])
        finally:
            population.close()
        assert one.curve[0]["reward_best"] >= one.start_reward
    else:
        assert one.start_reward is None
    assert (one.additive_scale is not None) == (planner == "additive")


@pytest.mark.slow
def test_additive_ranks_plans_by_the_summed_reward_plus_the_weighted_curiosity() -> None:
    """One iteration of 8 plans on 4 envs: Vanilla keeps the plan of the best mean task reward,
    Additive the plan of the best summed reward + ``additive_scale`` x curiosity score, with the
    scale ``additive_weight`` times the summed task error of the robot at rest."""
    from cc_agents.cem import CEM
    from cc_envs.curiosity import CausalCuriosity

    factors = [{"mass": m} for m in (0.1, 0.2, 0.4, 0.5)]
    population = make_population("CausalTravel-v0", factors=factors, workers=1, goal_seed=0)
    try:
        shape = {"num_plans": 8, "iterations": 1}
        weight = 20.0  # large enough that the curiosity term decides the ranking (checked below)
        settings = DownstreamSettings(additive_weight=weight)
        vanilla = plan_task(population, "vanilla", seed=4, progress=False, **shape)
        additive = plan_task(population, "additive", seed=4, settings=settings, progress=False, **shape)
        config = population.experiment_defaults.updated(**shape)
        plans = CEM.from_settings(config, population.single_action_space, seed=np.random.default_rng(4)).ask()
        trajectories = population.rollout(plans, config.action_repeat)
        rewards = trajectory_rewards(trajectories)
        curiosity = CausalCuriosity()
        x = trajectories.features(population.default_curiosity_features)
        scores = np.array([curiosity.evaluate(x[p]).score for p in range(len(plans))])
        scores = np.where(np.isfinite(scores), scores, -1.0)
        rest = np.broadcast_to(population.rest_action, (1, config.horizon, 9))
        rest_error = abs(float(trajectory_rewards(population.rollout(rest, config.action_repeat)).sum()))
    finally:
        population.close()
    assert additive.additive_scale == pytest.approx(weight * rest_error, rel=1e-12)
    by_reward = int(np.argmax(rewards.mean(axis=1)))
    by_additive = int(np.argmax(rewards.sum(axis=1) + additive.additive_scale * scores))
    assert by_reward != by_additive, "the test needs the curiosity term to change the ranking"
    np.testing.assert_array_equal(vanilla.best_plan, plans[by_reward])
    np.testing.assert_array_equal(additive.best_plan, plans[by_additive])


def test_planners_refuse_bad_input() -> None:
    population = make_population("CausalLifting-v0", factors=PAIR, workers=1)
    try:
        with pytest.raises(ValueError, match="needs start_plan"):
            plan_task(population, "curious", progress=False, **TINY)
        with pytest.raises(ValueError, match="needs start_plan"):
            plan_task(population, "vanilla", start_plan=np.zeros((6, 9)), progress=False, **TINY)
        with pytest.raises(ValueError, match="unknown planner"):
            plan_task(population, "greedy", progress=False)
        with pytest.raises(ValueError, match="plan must be"):
            plan_task(population, "curious", start_plan=np.zeros((5, 9)), progress=False, **TINY)
    finally:
        population.close()
    mass = make_population("CausalMass-v0", factors=PAIR, workers=1)
    try:
        with pytest.raises(ValueError, match="no goals"):
            plan_task(mass, "vanilla", progress=False)
    finally:
        mass.close()
    with pytest.raises(ValueError, match="curious_width"):
        DownstreamSettings(curious_width=0)
    with pytest.raises(ValueError, match="unknown downstream task"):
        run_downstream("pushing", "vanilla", "/nonexistent")


@pytest.mark.slow
def test_the_cli_writes_the_curve_result_and_videos(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    code = cli_main(
        ["downstream", "--task", "lifting", "--planner", "vanilla", "--seed", "1", "--out", str(out),
         "--plans", "3", "--iterations", "2", "--workers", "2", "--quiet"]
    )
    assert code == 0
    with open(out / "curve.csv") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CURVE_COLUMNS and [int(r["iteration"]) for r in rows] == [0, 1]
    result = json.loads((out / "result.json").read_text())
    assert result["goal_seed"] == 1 and result["discovery"] is None
    assert result["timesteps"] == int(rows[-1]["timesteps"]) == 2 * 3 * 5 * 198
    assert float(rows[-1]["reward_best_so_far"]) == pytest.approx(result["final"]["train"]["reward"])
    assert [f["mass"] for f in result["final"]["unseen_mass"]["factors"]] == list(dt.UNSEEN_MASSES)
    for name in ("curve.png", "final_light.gif", "final_heavy.gif"):
        assert (out / name).stat().st_size > 0
    assert "final plan on unseen_mass" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # a finished run is never overwritten
        cli_main(["downstream", "--task", "lifting", "--planner", "vanilla", "--out", str(out)])
    assert "already holds a finished run" in capsys.readouterr().err


def test_curious_takes_a_tree_of_the_tasks_physics_only(tmp_path: Path) -> None:
    mass = make_population("CausalMass-v0", factors=PAIR, workers=1)
    try:
        tree = discover(mass, levels=1, seed=0, progress=False, **TINY)
    finally:
        mass.close()
    with pytest.raises(ValueError, match="fingertip_friction"):
        run_downstream("lifting", "curious", tmp_path / "a", tree=tree, video=False, progress=False, **TINY)
    with pytest.raises(ValueError, match="for the curious planner"):
        run_downstream("lifting", "vanilla", tmp_path / "b", tree=tree, video=False, progress=False)


def test_the_campaign_keeps_each_simulator_to_its_own_records(tmp_path: Path) -> None:
    """``--simulator mujoco`` writes files of its own and refuses a records file of pybullet runs;
    records from before the choice count as pybullet's."""
    import subprocess
    import sys

    records = tmp_path / "downstream.json"
    records.write_text(json.dumps({"runs": [{"task": "lifting", "planner": "vanilla", "seed": 0}]}))
    script = Path(__file__).resolve().parents[1] / "experiments" / "downstream_campaign.py"

    def campaign(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, str(script), *args], capture_output=True, text=True, timeout=120, check=False
        )

    mixed = campaign("--simulator", "mujoco", "--records", str(records), "--seeds", "0")
    assert mixed.returncode != 0
    assert f"{records} holds runs on ['pybullet']; --simulator mujoco needs a records file" in mixed.stderr
    empty = campaign("--simulator", "mujoco", "--tabulate", "--records", str(tmp_path / "none.json"))
    assert "no records in" in empty.stderr
    from importlib import util

    spec = util.spec_from_file_location("downstream_campaign", script)
    module = util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.suffixed(module.RECORDS, "mujoco").name == "downstream_mujoco.json"
    assert module.suffixed(module.RECORDS, "pybullet") == module.RECORDS
    figure = Path("docs/figures/downstream.png")
    assert module.task_figure(figure, "lifting").name == "downstream_lifting.png"
    on_mujoco = module.task_figure(module.suffixed(figure, "mujoco"), "travel")
    assert on_mujoco.name == "downstream_mujoco_travel.png"


def test_a_record_names_its_simulator_and_older_records_ran_on_pybullet() -> None:
    from cc_agents.cli_flags import recorded_simulator

    assert recorded_simulator({"simulator": "mujoco", "seed": 0}) == "mujoco"
    assert recorded_simulator({"seed": 0}) == "pybullet"
