"""The transfer tasks: goals from the seeded RNG, the paper's and CausalWorld's rewards, success, splits."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs
import registrations
from cc_envs.manipulation import SPLITS, SceneState
from cc_envs.manipulation import transfer_tasks as tt

IDS = {"CausalTransferMass-v0": "transfer_mass", "CausalTransferSizeMass-v0": "transfer_size_mass"}


def _parts(env: gym.Env, obs: np.ndarray, name: str) -> np.ndarray:
    return obs[env.unwrapped.observation_slices[name]]


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_transfer_ids_pass_the_checkers_with_a_56d_observation(env_id: str, closing) -> None:
    env = closing(gym.make(env_id))
    assert env.observation_space.shape == (56,)
    assert env.unwrapped.frame_skip == tt.FRAME_SKIP and env.unwrapped.episode_steps == tt.EPISODE_STEPS
    assert registrations.ENV_TABLE[env_id]["max_episode_steps"] == tt.EPISODE_STEPS
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(closing(gym.make(env_id)), warn=False)


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_goals_and_starts_come_from_the_seeded_rng(env_id: str, closing) -> None:
    env = closing(gym.make(env_id))
    first, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    other, _ = env.reset(seed=4)
    np.testing.assert_array_equal(first, again)
    for name in ("goal_position", "block_position"):
        assert not np.allclose(_parts(env, first, name), _parts(env, other, name))
    goals = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        goal, size = _parts(env, obs, "goal_position"), _parts(env, obs, "block_size")[0]
        q = _parts(env, obs, "goal_orientation")
        assert np.hypot(*goal[:2]) <= tt.GOAL_RADIUS and goal[2] == pytest.approx(size / 2)
        assert q[:2] == pytest.approx([0.0, 0.0]) and np.linalg.norm(q) == pytest.approx(1.0)
        assert np.hypot(*_parts(env, obs, "block_position")[:2]) <= tt.START_RADIUS + 1e-3
        goals.append(tt.yaw_of(q[None])[0])
    assert np.ptp(goals) > np.pi  # yaws spread over the circle


def test_dense_reward_is_minus_1000_times_the_goal_distance_and_shaped_is_causalworlds(closing) -> None:
    dense = closing(gym.make("CausalTransferMass-v0"))
    shaped = closing(gym.make("CausalTransferMass-v0", reward="shaped"))
    rng = np.random.default_rng(0)
    obs_d, info = dense.reset(seed=5)
    obs_s, _ = shaped.reset(seed=5)
    np.testing.assert_array_equal(obs_d, obs_s)

    def goal_distance(o: np.ndarray) -> float:
        return float(np.linalg.norm(_parts(dense, o, "block_position") - _parts(dense, o, "goal_position")))

    # info["goal_distance"] reports the outcome whatever the reward.
    assert info["goal_distance"] == pytest.approx(goal_distance(obs_d), abs=1e-6)
    for _ in range(5):
        action = rng.uniform(-1, 1, 9).astype(np.float32)
        before = obs_s
        obs_d, r_dense, *_, info_d = dense.step(action)
        obs_s, r_shaped, *_, info_s = shaped.step(action)
        distance = goal_distance(obs_d)
        assert r_dense == pytest.approx(-1000.0 * distance)
        assert info_d["goal_distance"] == info_s["goal_distance"] == pytest.approx(distance, abs=1e-6)

        def tip_and_goal(o: np.ndarray) -> tuple[float, float]:
            block = _parts(shaped, o, "block_position")
            tips = _parts(shaped, o, "fingertip_positions").reshape(3, 3)
            return np.linalg.norm(tips - block), np.linalg.norm(block - _parts(shaped, o, "goal_position"))

        (t0, g0), (t1, g1) = tip_and_goal(before), tip_and_goal(obs_s)
        assert r_shaped == pytest.approx(750.0 * (t0 - t1) + 250.0 * (g0 - g1))
    with pytest.raises(ValueError, match="unknown reward 'sparse'.*dense.*shaped"):
        gym.make("CausalTransferMass-v0", reward="sparse")
    with pytest.raises(ValueError, match="unknown reward"):
        gym.make("CausalMass-v0", reward="dense")
    _, info = closing(gym.make("CausalMass-v0")).reset(seed=0)
    assert "goal_distance" not in info  # no goals, no goal distance


def _state(position: np.ndarray, yaw: float, goal_yaw: float) -> SceneState:
    def quaternion(a: float) -> np.ndarray:
        return np.array([[0.0, 0.0, np.sin(a / 2), np.cos(a / 2)]])

    return SceneState(
        time=0.0,
        fingertip_positions=np.zeros((3, 3)),
        block_positions=np.asarray(position, float)[None],
        block_orientations=quaternion(yaw),
        block_linear_velocities=np.zeros((1, 3)),
        block_angular_velocities=np.zeros((1, 3)),
        block_sizes=np.array([0.065]),
        goal_positions=np.array([[0.0, 0.0, 0.0325]]),
        goal_orientations=quaternion(goal_yaw),
    )


def test_success_needs_position_and_yaw_modulo_a_quarter_turn(closing) -> None:
    at = np.array([0.0, 0.0, 0.0325])
    assert tt.cube_at_goal(_state(at + [0.015, 0.0, 0.0], 0.3, 0.3))
    assert not tt.cube_at_goal(_state(at + [0.025, 0.0, 0.0], 0.3, 0.3))
    # A cube turned by a quarter turn (or three) is at its goal; 45 degrees off is not.
    assert tt.cube_at_goal(_state(at, 0.3 + np.pi / 2, 0.3))
    assert tt.cube_at_goal(_state(at, -2.9, -2.9 + 1.5 * np.pi + np.deg2rad(15)))
    assert not tt.cube_at_goal(_state(at, 0.3 + np.pi / 4, 0.3))
    assert not tt.cube_at_goal(_state(at, 0.3, 0.3 + np.deg2rad(25)))
    env = closing(gym.make("CausalTransferMass-v0"))
    _, info = env.reset(seed=0)
    assert info["is_success"] is False


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_splits_train_on_the_grid_and_test_outside_it(env_id: str, closing) -> None:
    env = closing(gym.make(env_id)).unwrapped
    split = SPLITS[IDS[env_id]]
    assert list(split["train"]) == env.experiment_grid()
    space, training = env.factor_space, env.training_space
    for name, sets in split.items():
        assert sets, name
        for factors in sets:
            space.validate(factors)  # inside the validity bounds
            inside = all(training[k].low <= v <= training[k].high for k, v in factors.items())
            assert inside == (name == "train"), (name, factors)
    masses = {f["mass"] for f in split["train"]}
    assert min(masses) == 0.1 and max(masses) == 0.5
    assert {f["mass"] for f in split["unseen_mass"]} == {0.7, 0.75}
    env.reset(seed=0, options={"factors": split["unseen_mass"][-1]})
    assert env.factors["mass"] == 0.75


def test_experiments_on_a_transfer_population_share_one_start_and_repeat() -> None:
    population = cc_envs.make_population(
        "CausalTransferSizeMass-v0",
        factors=[{"mass": 0.1, "size": 0.03}, {"mass": 0.5, "size": 0.05}],
        workers=1,
    )
    try:
        space = population.single_action_space
        plans = np.random.default_rng(1).uniform(space.low, space.high, size=(2, 2, space.shape[0]))
        first = population.rollout(plans, 3).features(("block_position",))
        again = population.rollout(plans, 3).features(("block_position",))
    finally:
        population.close()
    np.testing.assert_array_equal(first, again)
    # Same start (x, y) in both envs and for both plans: only the factors differ.
    start = first[:, :, 0, :2]
    np.testing.assert_allclose(start, np.broadcast_to(start[0, 0], start.shape), atol=2e-3)


def test_experiments_in_a_users_env_leave_its_rng_as_it_was(closing) -> None:
    from cc_envs.rollout import run_plans

    env = closing(gym.make("CausalTransferMass-v0"))
    env.reset(seed=5)
    state = env.unwrapped.np_random.bit_generator.state
    run_plans(env, np.zeros((2, 2, 9)), 2)
    assert env.unwrapped.np_random.bit_generator.state == state and env.unwrapped.np_random_seed == 5
    obs, _ = env.reset()
    twin = closing(gym.make("CausalTransferMass-v0"))
    twin.reset(seed=5)
    np.testing.assert_array_equal(obs, twin.reset()[0])  # the episode after the experiments is unchanged


def _yaw_quaternion(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2.0), np.cos(angle / 2.0)])


def _pose_state(position, orientation, goal, goal_orientation, size=0.065) -> SceneState:
    """A one-block state at a block pose and a goal pose; orientations as yaws (rad) or quaternions."""

    def quaternion(o) -> np.ndarray:
        return (_yaw_quaternion(o) if np.ndim(o) == 0 else np.asarray(o, float))[None]

    return SceneState(
        time=0.0,
        fingertip_positions=np.zeros((3, 3)),
        block_positions=np.array([position], float),
        block_orientations=quaternion(orientation),
        block_linear_velocities=np.zeros((1, 3)),
        block_angular_velocities=np.zeros((1, 3)),
        block_sizes=np.array([size]),
        goal_positions=np.array([goal], float),
        goal_orientations=quaternion(goal_orientation),
    )


def test_goal_overlap_is_causalworlds_bounding_box_fraction() -> None:
    s, z = 0.065, 0.0325
    assert tt.goal_overlap(_pose_state([0.02, 0.01, z], 0.3, [0.02, 0.01, z], 0.3)) == pytest.approx(1.0)
    assert tt.goal_overlap(_pose_state([s / 4, 0.0, z], 0.0, [0.0, 0.0, z], 0.0)) == pytest.approx(0.75)
    assert tt.goal_overlap(_pose_state([s / 2, s / 2, z], 0.0, [0.0, 0.0, z], 0.0)) == pytest.approx(0.25)
    assert tt.goal_overlap(_pose_state([0.1, 0.0, z], 0.0, [0.0, 0.0, z], 0.0)) == 0.0
    # A turned cube's box is wider (edge x (|cos| + |sin|)): at 45 degrees on an upright goal box at
    # the same place it covers all of it; one edge beside it, it still reaches in (sqrt 2 - 1) / 2 edges.
    assert tt.goal_overlap(_pose_state([0.0, 0.0, z], np.pi / 4, [0.0, 0.0, z], 0.0)) == pytest.approx(1.0)
    beside = tt.goal_overlap(_pose_state([s, 0.0, z], np.pi / 4, [0.0, 0.0, z], 0.0))
    assert beside == pytest.approx((np.sqrt(2.0) - 1.0) / 2.0)


def test_the_pushing_reward_is_shaped_plus_the_goal_overlap(closing) -> None:
    shaped = closing(gym.make("CausalTransferMass-v0", reward="shaped"))
    pushing = closing(gym.make("CausalTransferMass-v0", reward="pushing"))
    shaped.reset(seed=2)
    pushing.reset(seed=2)
    rng = np.random.default_rng(1)
    e = shaped.unwrapped
    overlaps = []
    for _ in range(4):
        action = rng.uniform(-1, 1, 9).astype(np.float32)
        obs, r_shaped, *_ = shaped.step(action)
        _, r_pushing, *_ = pushing.step(action)
        state = _pose_state(
            _parts(e, obs, "block_position"),
            _parts(e, obs, "block_orientation"),
            _parts(e, obs, "goal_position"),
            _parts(e, obs, "goal_orientation"),
        )
        overlaps.append(tt.goal_overlap(state))
        assert r_pushing - r_shaped == pytest.approx(tt.OVERLAP_WEIGHT * overlaps[-1], abs=1e-4)
    assert max(overlaps) > 0.1  # seed 2 starts the block partly on its goal


def test_goals_drawn_within_a_goal_distance_of_the_start(closing) -> None:
    env = closing(gym.make("CausalTransferMass-v0", goal_distance=0.03))
    assert env.unwrapped.goal_distance == 0.03
    seen = []
    for seed in range(15):
        obs, _ = env.reset(seed=seed)
        gap = np.linalg.norm(_parts(env, obs, "goal_position") - _parts(env, obs, "block_position"))
        assert gap <= 0.03 + 1e-6
        seen.append(gap)
    assert max(seen) > 0.015  # the limit conditions the task's goals; it does not pin them
    again = closing(gym.make("CausalTransferMass-v0", goal_distance=0.03))
    np.testing.assert_array_equal(again.reset(seed=4)[0], env.reset(seed=4)[0])
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    assert copy.goal_distance == 0.03
    copy.close()
    env.unwrapped.set_goal_distance(None)
    plain = closing(gym.make("CausalTransferMass-v0"))
    np.testing.assert_array_equal(env.reset(seed=4)[0], plain.reset(seed=4)[0])
    with pytest.raises(ValueError, match="has no goals"):
        gym.make("CausalMass-v0", goal_distance=0.05)
    with pytest.raises(ValueError, match="goal_distance must be > 0"):
        env.unwrapped.set_goal_distance(0.0)
