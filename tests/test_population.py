"""Population: construction, the vector-env API, open-loop rollouts, workers, bad input."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest

import cc_envs
from cc_envs import make_population

MASSES = [{"mass": 0.1}, {"mass": 0.3}, {"mass": 0.5}]


def _plans(seed: int, num: int, horizon: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(num, horizon, 9))


def test_default_population_is_the_paper_grid() -> None:
    pop = make_population("CausalShapeSizeMass-v0", workers=1)
    assert pop.num_envs == 60 and pop.factors == pop_grid()
    assert pop.single_action_space.shape == (9,) and pop.action_space.shape == (60, 9)
    assert pop.observation_space.shape == (60, 45)
    assert pop.default_curiosity_features == ("block_position",)
    assert (pop.experiment_defaults.horizon, pop.experiment_defaults.action_repeat) == (6, 33)
    pop.close()


def pop_grid() -> list[dict]:
    env = gym.make("CausalShapeSizeMass-v0")
    grid = env.unwrapped.experiment_grid()
    env.close()
    return grid


def test_block_turn_accumulates_rotation_times_half_size() -> None:
    from cc_envs.manipulation.observation import block_turn, observation_parts, observation_slices

    slices = observation_slices(observation_parts(1, goals=False))
    t = np.arange(50)
    # One block of size 0.06 turning 0.1 rad a step about z, then back: the accumulated turn
    # keeps growing while the angle from the start returns to 0.
    angle = np.where(t < 25, 0.1 * t, 0.1 * (50 - t))
    obs = np.zeros((2, 50, slices["block_angular_velocity"].stop))
    obs[:, :, slices["block_size"]] = 0.06
    q = np.stack([0 * angle, 0 * angle, np.sin(angle / 2), np.cos(angle / 2)], axis=-1)
    obs[0, :, slices["block_orientation"]] = q
    obs[1, :, slices["block_orientation"]] = [0.0, 0.0, 0.0, 1.0]
    turn = block_turn(obs, slices)
    assert turn.shape == (2, 50, 1)
    expected = 0.03 * np.concatenate([[0.0], np.cumsum(np.abs(np.diff(angle)))])
    np.testing.assert_allclose(turn[0, :, 0], expected, atol=1e-6)
    assert (turn[1] == 0).all()
    # q and -q are the same rotation: a sign flip mid-trajectory adds no turn.
    obs[0, 30:, slices["block_orientation"]] *= -1
    np.testing.assert_allclose(block_turn(obs, slices)[0, :, 0], expected, atol=1e-6)


def test_sampled_population_is_seeded_and_in_training_range() -> None:
    a = make_population("CausalSizeMass-v0", num_envs=7, seed=3, workers=1)
    b = make_population("CausalSizeMass-v0", num_envs=7, seed=3, workers=1)
    assert a.factors == b.factors and len(a.factors) == 7
    assert all(0.1 <= f["mass"] <= 0.5 and 0.05 <= f["size"] <= 0.10 for f in a.factors)
    assert a.factors != make_population("CausalSizeMass-v0", num_envs=7, seed=4, workers=1).factors


def test_rollout_shapes_features_and_ground_truth() -> None:
    pop = make_population("CausalMass-v0", factors=MASSES, workers=1)
    plans = _plans(0, 2)
    traj = pop.rollout(plans, action_repeat=4)
    assert traj.observations.shape == (2, 3, 12, 45)
    assert traj.features("block_position").shape == (2, 3, 12, 3)
    assert traj.features(["block_position", "block_orientation"]).shape == (2, 3, 12, 7)
    np.testing.assert_array_equal(
        traj.features("block_position:z")[..., 0],
        traj.observations[..., pop.observation_slices["block_position"]][..., 2],
    )
    displacement = traj.features("block_displacement")
    assert displacement.shape == (2, 3, 12, 3) and (displacement[:, :, 0] == 0).all()
    np.testing.assert_array_equal(
        displacement[:, :, 5],
        traj.features("block_position")[:, :, 5] - traj.features("block_position")[:, :, 0],
    )
    pose = traj.features("block_pose")
    assert pose.shape == (2, 3, 12, 7) and (pose[..., 6] >= 0).all()
    turn = traj.features("block_turn")
    assert turn.shape == (2, 3, 12, 1) and (turn[:, :, 0] == 0).all() and (np.diff(turn, axis=2) >= 0).all()
    assert [f["mass"] for f in traj.factors] == [0.1, 0.3, 0.5]
    # Each action is held action_repeat steps: the time-left channel counts down by 4 ms a step.
    time_left = traj.features("time_left")[0, 0, :, 0]
    np.testing.assert_allclose(np.diff(time_left), -0.004)
    single = pop.rollout(plans[0], action_repeat=4)
    np.testing.assert_array_equal(single.observations[0], traj.observations[0])
    subset = pop.rollout(plans, action_repeat=4, indices=[2, 0])
    np.testing.assert_array_equal(subset.observations, traj.observations[:, [2, 0]])
    # The cost so far: 2 plans x 3 envs, 1 plan x 3 envs, 2 plans x 2 envs, 12 steps each.
    assert pop.simulated_steps == (6 + 3 + 4) * 12
    pop.close()


def test_rollout_matches_stepping_one_env_and_only_factors_differ() -> None:
    """Sub-envs start from one common state: same plan, same factors -> identical trajectories."""
    pop = make_population("CausalMass-v0", factors=[{"mass": 0.2}, {"mass": 0.2}, {"mass": 0.5}], workers=1)
    plan = _plans(5, 1, horizon=6)[0]
    traj = pop.rollout(plan, action_repeat=10)
    np.testing.assert_array_equal(traj.observations[0, 0], traj.observations[0, 1])
    env = gym.make("CausalMass-v0", factors={"mass": 0.5})
    env.reset(seed=123)
    expected = np.array([env.step(a)[0] for a in np.repeat(plan, 10, axis=0)])
    np.testing.assert_array_equal(traj.observations[0, 2], expected)
    env.close()
    pop.close()


def test_results_are_bit_identical_for_any_number_of_workers() -> None:
    factors = [{"mass": m} for m in (0.1, 0.2, 0.3, 0.4, 0.5)]
    plans = _plans(1, 3)
    one = make_population("CausalMass-v0", factors=factors, workers=1)
    two = make_population("CausalMass-v0", factors=factors, workers=2)
    a = one.rollout(plans, action_repeat=5).observations
    b = two.rollout(plans, action_repeat=5).observations
    c = two.rollout(plans, action_repeat=5).observations  # cached worker envs restore their state
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    # One plan is split over sub-envs instead of plans: the same again.
    np.testing.assert_array_equal(two.rollout(plans[1], action_repeat=5).observations[0], a[1])
    one.close()
    two.close()


def _kill_children() -> None:
    """SIGKILL every child process of this one (the population's pool workers) and wait until gone."""
    children = [p.pid for p in multiprocessing.active_children()]
    assert children, "the population must have started worker processes"
    for pid in children:
        os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 30
    while any(_running(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)


@pytest.mark.slow
def test_crashed_workers_are_replaced_or_raise_instead_of_hanging() -> None:
    pop = make_population("CausalMass-v0", factors=MASSES, workers=2)
    assert pop.engine.backend == "processes" and pop.engine.retries == 2
    expected = pop.rollout(_plans(0, 1), action_repeat=1).observations
    # Dead workers: the rollout runs again in a new pool, and gives the same result.
    _kill_children()
    np.testing.assert_array_equal(pop.rollout(_plans(0, 1), action_repeat=1).observations, expected)
    _kill_children()
    time.sleep(2.0)  # once the pool has noticed the dead workers, submitting itself raises: the same
    np.testing.assert_array_equal(pop.rollout(_plans(0, 1), action_repeat=1).observations, expected)
    # Without retries the rollout raises, naming the task; a new pool is started on the next call.
    pop.engine.retries = 0
    _kill_children()
    with pytest.raises(RuntimeError, match=r"worker: task 1 of \d \(CausalMass-v0"):
        pop.rollout(_plans(0, 1), action_repeat=1)
    assert pop.rollout(_plans(0, 1), action_repeat=1).observations.shape == (1, 3, 3, 45)
    pop.close()


@pytest.mark.slow
def test_workers_exit_when_their_parent_is_killed() -> None:
    import subprocess
    import sys

    script = (
        "import multiprocessing\n"
        "import numpy as np\n"
        "from cc_envs import make_population\n"
        "if __name__ == '__main__':\n"
        "    pop = make_population('CausalMass-v0', factors=[{'mass': 0.1}, {'mass': 0.5}], workers=2)\n"
        "    pop.rollout(np.zeros((2, 1, 9)), action_repeat=1)\n"
        "    print(*[p.pid for p in multiprocessing.active_children()], flush=True)\n"
        "    time.sleep(60)\n"
    ).replace("import numpy", "import time\nimport numpy")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    workers = [int(pid) for pid in parent.stdout.readline().split()]
    assert len(workers) == 2
    parent.kill()  # SIGKILL: no cleanup runs in the parent
    parent.wait()
    deadline = time.monotonic() + 15
    alive = workers
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [pid for pid in alive if _running(pid)]
    assert not alive, f"workers {alive} outlived their parent"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by init) counts as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_vector_env_api_keeps_factors_through_autoreset() -> None:
    pop = make_population("CausalMass-v0", factors=MASSES, workers=1, episode_steps=3, max_episode_steps=3)
    obs, info = pop.reset(seed=0)
    assert obs.shape == (3, 45)
    np.testing.assert_array_equal(info["factors"]["mass"], [0.1, 0.3, 0.5])
    actions = np.zeros((3, 9))
    for _ in range(3):
        obs, reward, terminated, truncated, info = pop.step(actions)
    assert truncated.all() and not terminated.any()
    obs, reward, terminated, truncated, info = pop.step(actions)  # autoreset step
    np.testing.assert_allclose(obs[:, 0], 3 * 0.004)
    np.testing.assert_array_equal(info["factors"]["mass"], [0.1, 0.3, 0.5])
    pop.close()


@pytest.mark.parametrize(
    ("plans", "repeat", "message"),
    [
        (np.zeros((3, 8)), 1, "shape"),
        (np.zeros((2, 3, 10)), 1, "shape"),
        (np.zeros((2, 0, 9)), 1, "shape"),
        (np.full((3, 9), np.nan), 1, "finite"),
        (np.full((3, 9), 1.5), 1, "action space"),
        (np.zeros((3, 9)), 0, "action_repeat"),
        (np.zeros((3, 9)), 1.5, "action_repeat"),
    ],
)
def test_bad_rollout_input_raises(plans: np.ndarray, repeat: object, message: str) -> None:
    pop = make_population("CausalMass-v0", factors=MASSES, workers=1)
    with pytest.raises(ValueError, match=message):
        pop.rollout(plans, action_repeat=repeat)
    with pytest.raises(ValueError, match="indices"):
        pop.rollout(np.zeros((3, 9)), indices=[5])
    pop.close()


def test_bad_population_input_raises() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        make_population("CausalMass-v0", factors=[{"mass": 0.2}])
    with pytest.raises(ValueError, match="mass"):
        make_population("CausalMass-v0", factors=[{"mass": 0.2}, {"mass": -1.0}])
    with pytest.raises(ValueError, match="size"):
        make_population("CausalMass-v0", factors=[{"mass": 0.2}, {"size": 0.1}])
    with pytest.raises(ValueError, match="num_envs"):
        make_population("CausalMass-v0", num_envs=1)
    with pytest.raises(ValueError, match="num_envs"):
        make_population("CausalMass-v0", factors=MASSES, num_envs=4)
    with pytest.raises(ValueError, match="list of factor dicts"):
        make_population("CausalMass-v0", factors={"mass": 0.2})
    with pytest.raises(ValueError, match="workers"):
        make_population("CausalMass-v0", factors=MASSES, workers=0)
    assert cc_envs.Population is type(make_population("CausalMass-v0", factors=MASSES, workers=1))


def test_rollout_features_equal_the_rollouts_features_on_every_backend_and_are_counted() -> None:
    plans = _plans(4, 3)
    features = ("block_position", "block_displacement")
    local = make_population("CausalMass-v0", factors=MASSES, workers=1)
    pool = make_population("CausalMass-v0", factors=MASSES, workers=2)
    try:
        expected = local.rollout(plans, 5, indices=[2, 0]).features(features)
        assert expected.shape == (3, 2, 15, 6)
        for pop in (local, pool):
            before = pop.simulated_steps
            values = pop.rollout_features(plans, features, 5, indices=[2, 0])
            np.testing.assert_array_equal(values, expected)
            assert pop.simulated_steps - before == 3 * 2 * 15
        assert pool.engine.backend == "processes"
        with pytest.raises(ValueError, match="unknown feature 'wheel'"):
            local.rollout_features(plans, "wheel", 5)
        with pytest.raises(ValueError, match="action_repeat"):
            local.rollout_features(plans, features, 0)
    finally:
        local.close()
        pool.close()
