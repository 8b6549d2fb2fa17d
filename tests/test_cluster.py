"""Rollouts and discovery on real engines (a local Ray runtime, a Dask LocalCluster), lost workers, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_agents import discover
from cc_envs import make_population
from cc_envs.executors import RayExecutor, dask_executor, executor_capacity, executor_from_address

# Real Ray and Dask clusters, killed workers and CLI runs on them: slow (the quick loop skips it).
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
BLOCKS = [{"mass": m} for m in (0.1, 0.2, 0.3, 0.4, 0.5)]
WALKERS = [{"mass_scale": s} for s in (0.5, 0.8, 1.1, 1.4)]
SMALL = {"num_plans": 4, "iterations": 2}


def _plans(act_dim: int, count: int, horizon: int) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, (count, horizon, act_dim))


CASES = {
    "CausalMass-v0": ("CausalMass-v0", {}, BLOCKS, _plans(9, 5, 3), 10),
    "CausalMass-v0/mujoco": ("CausalMass-v0", {"simulator": "mujoco"}, BLOCKS, _plans(9, 5, 3), 10),
    "CausalHopper-v0": ("CausalHopper-v0", {}, WALKERS, _plans(3, 5, 10), 5),
}
"""Case -> (env ID, its kwargs, factors, plans, action repeat)."""


def _local(case: str) -> tuple[np.ndarray, np.ndarray]:
    """The local rollout's observations and its default curiosity features."""
    env_id, kwargs, factors, plans, repeat = CASES[case]
    population = make_population(env_id, factors=factors, workers=1, **kwargs)
    try:
        trajectories = population.rollout(plans, repeat)
        return trajectories.observations, trajectories.features(population.default_curiosity_features)
    finally:
        population.close()


@pytest.fixture(scope="module")
def ray_executor():
    """A local Ray runtime of 2 CPUs, started by the executor (which shuts it down)."""
    executor = RayExecutor(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield executor
    executor.shutdown()


@pytest.fixture(scope="module")
def dask_client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.mark.parametrize("case", sorted(CASES))
def test_rollouts_through_ray_and_dask_equal_the_local_ones(case: str, ray_executor, dask_client) -> None:
    expected, expected_features = _local(case)
    env_id, kwargs, factors, plans, repeat = CASES[case]
    assert executor_capacity(ray_executor) == 2 and executor_capacity(dask_executor(dask_client)) == 2
    for executor in (ray_executor, dask_executor(dask_client)):
        for workers in (1, 2, 4):
            population = make_population(
                env_id, factors=factors, workers=workers, executor=executor, **kwargs
            )
            try:
                assert population.engine.backend == "executor"
                np.testing.assert_array_equal(population.rollout(plans, repeat).observations, expected)
                # Only the features travel back, computed in the workers: the same values.
                features = population.rollout_features(plans, population.default_curiosity_features, repeat)
                assert features.shape[-1] < expected.shape[-1] or env_id == "CausalHopper-v0"  # all of it
                np.testing.assert_array_equal(features, expected_features)
            finally:
                population.close()


TWO_LEVELS = {**SMALL, "horizon": 2, "action_repeat": 40}
DISCOVERY_CASES = {
    "CausalMass-v0": [{"mass": m} for m in (0.1, 0.15, 0.2, 0.25, 0.35, 0.4, 0.45, 0.5)],
    "CausalHopper-v0": [{"mass_scale": s} for s in (0.5, 0.6, 0.7, 0.8, 1.1, 1.2, 1.3, 1.4)],
}


@pytest.mark.parametrize("env_id", sorted(DISCOVERY_CASES))
def test_a_tree_through_ray_and_dask_is_the_local_tree(env_id: str, ray_executor, dask_client) -> None:
    def tree(executor, workers: int) -> dict:
        population = make_population(
            env_id, factors=DISCOVERY_CASES[env_id], workers=workers, executor=executor
        )
        try:
            return discover(population, levels=2, seed=4, progress=False, **TWO_LEVELS).to_dict()
        finally:
            population.close()

    expected = tree(None, 1)
    assert sum(node["bits"] is not None for node in expected["nodes"]) >= 2  # below the root too
    for executor in (ray_executor, dask_executor(dask_client)):
        for workers in (1, 2, 4):
            assert tree(executor, workers) == expected
    # discover(..., executor=) runs a local population's rollouts there for one discovery.
    population = make_population(env_id, factors=DISCOVERY_CASES[env_id], workers=1)
    try:
        on_ray = discover(population, levels=2, seed=4, progress=False, executor=ray_executor, **TWO_LEVELS)
        assert population.engine.backend != "executor"  # its own engine is back
        assert on_ray.to_dict() == expected
    finally:
        population.close()


def test_a_zero_shot_evaluation_through_ray_and_dask_equals_the_local_one(
    ray_executor, dask_client, closing
) -> None:
    from stable_baselines3 import PPO

    from cc_agents.callbacks import ZeroShotEvalCallback
    from cc_agents.transfer import get_setup, make_agent_env

    population = make_population("CausalMass-v0", factors=BLOCKS, workers=1)
    try:
        tree = discover(population, levels=1, seed=0, progress=False, **SMALL)
    finally:
        population.close()
    setup = get_setup("transfer_mass")
    env = closing(make_agent_env(setup, "causal", tree))
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=0, device="cpu")
    model.learn(64)
    evaluations = []
    for executor in (None, ray_executor, dask_executor(dask_client)):
        callback = ZeroShotEvalCallback(
            closing(make_agent_env(setup, "causal", tree)),
            setup.test,
            n_episodes=2,
            seed=5,
            executor=executor,
        )
        callback.init_callback(model)
        evaluations.append(callback.evaluate()["sets"])
    rows = evaluations[0]["unseen_mass"]
    assert [row["factors"] for row in rows] == [{"mass": 0.7}, {"mass": 0.75}]
    assert all(len(row["returns"]) == 2 and row["returns"][0] != row["returns"][1] for row in rows)
    assert evaluations[1] == evaluations[0] and evaluations[2] == evaluations[0]


def _hopper_rollout(executor) -> np.ndarray:
    env_id, kwargs, factors, plans, repeat = CASES["CausalHopper-v0"]
    population = make_population(env_id, factors=factors, workers=2, executor=executor, **kwargs)
    try:
        return population.rollout(plans, repeat).observations
    finally:
        population.close()


def test_executor_addresses_reach_their_clusters(ray_executor) -> None:
    """``dask://HOST:PORT`` and ``tcp://HOST:PORT`` name a Dask scheduler, ``dask:local`` starts a
    cluster of its own, ``ray:local`` uses the Ray runtime already running (and leaves it up)."""
    import ray
    from distributed import LocalCluster

    expected, _ = _local("CausalHopper-v0")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        tcp = cluster.scheduler_address
        assert tcp.startswith("tcp://")
        for address in (tcp.replace("tcp://", "dask://", 1), tcp):
            executor, close = executor_from_address(address)
            try:
                assert executor_capacity(executor) == 1  # that cluster's one worker
                np.testing.assert_array_equal(_hopper_rollout(executor), expected)
            finally:
                close()
        assert len(cluster.scheduler_info["workers"]) == 1  # closing the client leaves the cluster up
    executor, close = executor_from_address("dask:local")
    try:
        assert executor_capacity(executor) == os.cpu_count()  # a single-threaded worker per core
        np.testing.assert_array_equal(_hopper_rollout(executor), expected)
    finally:
        close()
    executor, close = executor_from_address("ray:local")
    try:
        assert executor_capacity(executor) == 2  # the fixture's runtime of 2 CPUs
        np.testing.assert_array_equal(_hopper_rollout(executor), expected)
    finally:
        close()
    assert ray.is_initialized()  # not this executor's to shut down


def test_the_executor_flag_runs_a_command_on_a_cluster(tmp_path: Path) -> None:
    """``causal-curiosity discover --executor dask://...`` writes the tree the local run writes."""
    from distributed import LocalCluster

    from cc_agents.cli import main

    def discover_cli(out: Path, *extra: str) -> dict:
        argv = ["discover", "--env", "CausalHopper-v0", "--levels", "2", "--plans", "4", "--iterations", "2"]
        argv += ["--horizon", "2", "--action-repeat", "40", "--seed", "4", "--no-video", "--quiet"]
        argv += ["--factors", json.dumps(DISCOVERY_CASES["CausalHopper-v0"]), "--out", str(out), *extra]
        assert main(argv) == 0
        return json.loads((out / "tree.json").read_text())

    expected = discover_cli(tmp_path / "local")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        address = cluster.scheduler_address.replace("tcp://", "dask://", 1)
        assert discover_cli(tmp_path / "dask", "--executor", address) == expected


def test_executor_addresses_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown executor"):
        executor_from_address("spark://x")
    with pytest.raises(ValueError, match="retries"):
        dask_executor(object(), retries=-1)


def _discover_cli(out: Path, *extra: str, workers: int = 1) -> list[str]:
    return [
        sys.executable,
        "-m",
        "cc_agents.cli",
        "discover",
        "--env",
        "CausalSizeMass-v0",
        "--levels",
        "2",
        "--factors",
        json.dumps([{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2),
        "--plans",
        "4",
        "--iterations",
        "3",
        "--seed",
        "1",
        "--workers",
        str(workers),
        "--no-video",
        "--quiet",
        "--out",
        str(out),
        *extra,
    ]


def _checkpointed(path: Path, finished: int) -> bool:
    """Whether ``path`` holds a checkpoint with at least ``finished`` finished nodes."""
    try:
        return len(json.loads(path.read_text())["nodes"]) >= finished
    except (OSError, ValueError, KeyError):  # not written yet
        return False


@pytest.mark.slow
def test_discovery_killed_at_any_point_resumes_to_the_uninterrupted_tree(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    subprocess.run(_discover_cli(whole), check=True, cwd=REPO, capture_output=True, timeout=600)
    expected = json.loads((whole / "tree.json").read_text())
    rng = np.random.default_rng(0)
    # With 2 workers (a process pool) the two nodes of level 1 run at once: both can be cut mid-search.
    cuts = [(signal.SIGKILL, 1), (signal.SIGINT, 2), (signal.SIGKILL, 2)]
    for k, (how, workers) in enumerate(cuts):
        out = tmp_path / f"cut{k}"
        process = subprocess.Popen(
            _discover_cli(out, workers=workers),
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # see test_transfer's Ctrl-C
        )
        # Wait for the first checkpoint (with 2 workers: for the root to be finished), then stop the
        # run at a random moment after it.
        deadline = time.monotonic() + 120
        while not _checkpointed(out / "checkpoint.json", workers - 1) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(float(rng.uniform(0.0, 1.5)))
        process.send_signal(how)
        _, stderr = process.communicate(timeout=60)
        # Stopped mid-run: Ctrl-C exits 130 with a hint, a kill leaves no chance to say anything.
        assert process.returncode == (130 if how == signal.SIGINT else -signal.SIGKILL), stderr
        if how == signal.SIGINT:
            assert b"--resume" in stderr
        resumed = subprocess.run(
            _discover_cli(out, "--resume", str(out / "checkpoint.json"), workers=3 - workers),
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert resumed.returncode == 0, resumed.stderr
        assert json.loads((out / "tree.json").read_text()) == expected
    # A folder with a checkpoint is not silently restarted.
    again = subprocess.run(_discover_cli(whole), cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--resume" in again.stderr


def test_a_downstream_planner_through_ray_and_dask_gives_the_local_curve(ray_executor, dask_client) -> None:
    from cc_agents.downstream import plan_task

    curves = []
    for executor in (None, ray_executor, dask_executor(dask_client)):
        population = make_population(
            "CausalTravel-v0",
            factors=BLOCKS[:2],
            workers=1 if executor is None else 2,
            executor=executor,
            goal_seed=3,
        )
        try:
            curves.append(plan_task(population, "vanilla", seed=2, progress=False, **SMALL).curve)
        finally:
            population.close()
    assert curves[1] == curves[0] and curves[2] == curves[0]
