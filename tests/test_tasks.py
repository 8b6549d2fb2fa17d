"""Tasks as specifications on the TriFinger scene: goals, rewards, success, termination, two blocks."""

from __future__ import annotations

import pickle

import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs
from cc_envs.manipulation import BlockTask, SceneState, TriFingerBlockEnv

IDENTITY = (0.0, 0.0, 0.0, 1.0)


# Module-level functions: a task made of them pickles with the env.
def _start_anywhere(rng: np.random.Generator, sizes: np.ndarray) -> np.ndarray:
    xy = rng.uniform(-0.08, 0.08, (len(sizes), 2))
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(sizes))])


def _goal_nearby(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    position = start.block_positions + np.array([*rng.uniform(-0.1, 0.1, 2), 0.0])
    return np.column_stack([position, np.tile(IDENTITY, (len(position), 1))])


def _goal_at_start(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    return np.column_stack([start.block_positions, np.tile(IDENTITY, (len(start.block_positions), 1))])


def _distance(state: SceneState) -> float:
    return float(np.linalg.norm(state.block_positions - state.goal_positions, axis=1).sum())


def _reward(previous: SceneState, current: SceneState) -> float:
    return -_distance(current)


def _at_goal(state: SceneState) -> bool:
    return _distance(state) < 0.01


def _after_five_steps(state: SceneState) -> bool:
    return state.time > 0.0205


PUSH = BlockTask(
    name="push_test",
    varied=("mass",),
    grid={"mass": (0.1, 0.5)},
    start_sampler=_start_anywhere,
    goal_sampler=_goal_nearby,
    reward=_reward,
    success=_at_goal,
)
TWO_BLOCKS = BlockTask(
    name="two_blocks_test",
    varied=("block0_mass", "block1_mass"),
    grid={"block0_mass": (0.1, 0.8), "block1_mass": (0.1, 0.8)},
    num_blocks=2,
    start_xy=((-0.06, 0.0), (0.06, 0.0)),
)


def test_goal_task_layout_is_causalworlds_56_values() -> None:
    env = TriFingerBlockEnv(task=PUSH, factors={"mass": 0.2})
    obs, info = env.reset(seed=3)
    s = env.observation_slices
    assert obs.shape == (56,) and env.observation_space.shape == (56,)
    assert list(s)[-4:] == ["goal_type", "goal_size", "goal_position", "goal_orientation"]
    assert s["goal_type"].start == 45
    np.testing.assert_array_equal(obs[s["goal_size"]], obs[s["block_size"]])
    np.testing.assert_array_equal(obs[s["goal_orientation"]], IDENTITY)
    offset = obs[s["goal_position"]] - obs[s["block_position"]]
    assert np.abs(offset[:2]).max() <= 0.1 and offset[2] == pytest.approx(0.0, abs=1e-9)
    assert info["factors"] == {"mass": 0.2} and info["is_success"] is False
    env.close()


def test_start_and_goal_are_drawn_from_the_seeded_rng() -> None:
    env = TriFingerBlockEnv(task=PUSH)
    s = env.observation_slices
    parts = (s["block_position"], s["goal_position"])
    first = env.reset(seed=1)[0]
    again = env.reset(seed=1)[0]
    other = env.reset(seed=2)[0]
    np.testing.assert_array_equal(first, again)
    for part in parts:
        assert np.abs(first[part] - other[part]).max() > 1e-3
    assert first[s["block_position"]][2] == pytest.approx(0.065 / 2), "the block rests on the table"
    assert np.abs(first[s["block_position"]][:2]).max() <= 0.08
    env.close()


def test_goal_marker_is_visual_only() -> None:
    task = BlockTask(name="goal_here", varied=("mass",), grid={"mass": (0.1,)}, goal_sampler=_goal_at_start)
    env = TriFingerBlockEnv(task=task)
    env.reset(seed=0)
    marker = env.scene.goal_markers[0]
    assert pb.getCollisionShapeData(marker, -1, physicsClientId=env.client) == ()
    hold = env.hold_action()
    for _ in range(100):
        obs = env.step(hold)[0]
    assert pb.getContactPoints(bodyA=marker, physicsClientId=env.client) == ()
    s = env.observation_slices
    np.testing.assert_allclose(obs[s["block_position"]], obs[s["goal_position"]], atol=1e-4)
    env.close()


def test_reward_success_and_termination_follow_the_task() -> None:
    env = TriFingerBlockEnv(task=PUSH)
    obs, _ = env.reset(seed=5)
    s = env.observation_slices
    obs, reward, terminated, truncated, info = env.step(env.hold_action())
    distance = np.linalg.norm(obs[s["block_position"]] - obs[s["goal_position"]])
    assert reward == pytest.approx(-distance) and reward < -1e-3
    assert info["is_success"] is False and not terminated and not truncated
    env.close()

    reached = BlockTask(
        name="reached",
        varied=("mass",),
        grid={"mass": (0.1,)},
        goal_sampler=_goal_at_start,
        success=_at_goal,
        termination=_after_five_steps,
    )
    env = TriFingerBlockEnv(task=reached)
    _, info = env.reset(seed=0)
    assert info["is_success"] is True
    flags = [env.step(env.hold_action())[2] for _ in range(7)]
    assert flags == [False] * 5 + [True, True]
    env.close()


def test_experiment_tasks_keep_reward_zero_and_no_success_key() -> None:
    env = TriFingerBlockEnv(task="mass")
    _, info = env.reset(seed=0)
    _, reward, terminated, _, info = env.step(env.hold_action())
    assert reward == 0.0 and not terminated and "is_success" not in info
    env.close()


@pytest.mark.parametrize("task", [PUSH, TWO_BLOCKS], ids=lambda t: t.name)
def test_checkers_pass_on_new_tasks(task: BlockTask) -> None:
    env = TriFingerBlockEnv(task=task)
    check_env(env)
    sb3_check_env(env, warn=False)
    env.close()


def test_goal_task_copies_mid_episode_with_its_goal() -> None:
    env = TriFingerBlockEnv(task=PUSH, factors={"mass": 0.3})
    env.reset(seed=9)
    rng = np.random.default_rng(0)
    actions = np.repeat(rng.uniform(-1, 1, (4, 9)), 20, axis=0)
    for a in actions[:40]:
        env.step(a)
    copied = pickle.loads(pickle.dumps(env))
    expected = [env.step(a)[:2] for a in actions[40:]]
    got = [copied.step(a)[:2] for a in actions[40:]]
    for (o1, r1), (o2, r2) in zip(expected, got):
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    env.close()
    copied.close()


def test_two_block_scene_names_and_simulates_each_block() -> None:
    env = TriFingerBlockEnv(task=TWO_BLOCKS, factors={"block0_mass": 0.1, "block1_mass": 0.8})
    assert env.factor_space.names == ("block0_mass", "block1_mass")
    obs, info = env.reset(seed=0)
    s = env.observation_slices
    assert obs.shape == (28 + 2 * 17,)
    assert "block0_position" in s and "block1_angular_velocity" in s and "block_position" not in s
    np.testing.assert_allclose(obs[s["block0_position"]], [-0.06, 0.0, 0.0325], atol=1e-9)
    np.testing.assert_allclose(obs[s["block1_position"]], [0.06, 0.0, 0.0325], atol=1e-9)
    assert env.default_curiosity_features == ("block0_position", "block1_position")
    masses = [pb.getDynamicsInfo(b, -1, physicsClientId=env.client)[0] for b in env.blocks]
    assert masses == pytest.approx([0.1, 0.8])
    env.set_factors(block1_mass=0.3)
    masses = [pb.getDynamicsInfo(b, -1, physicsClientId=env.client)[0] for b in env.blocks]
    assert masses == pytest.approx([0.1, 0.3]) and info["factors"] == {"block0_mass": 0.1, "block1_mass": 0.8}
    with pytest.raises(ValueError, match="mass"):
        env.set_factors(mass=0.2)
    env.close()
    sized = TriFingerBlockEnv(task=TWO_BLOCKS, fixed_factors={"block1_size": 0.05, "block0_shape": "sphere"})
    obs, _ = sized.reset()
    s = sized.observation_slices
    assert obs[s["block0_type"]][0] == 1.0 and obs[s["block1_type"]][0] == 0.0
    np.testing.assert_allclose(obs[s["block1_size"]], 0.05)
    assert obs[s["block1_position"]][2] == pytest.approx(0.025)
    sized.close()


def test_two_block_population_rollout_and_derived_features() -> None:
    import gymnasium as gym

    gym.register("TwoBlocksForTest-v0", entry_point=TriFingerBlockEnv, kwargs={"task": TWO_BLOCKS})
    try:
        pop = cc_envs.make_population("TwoBlocksForTest-v0", workers=1)
        assert pop.num_envs == 4 and pop.factors[1] == {"block0_mass": 0.1, "block1_mass": 0.8}
        plan = np.random.default_rng(2).uniform(-1, 1, (2, 9))
        traj = pop.rollout(plan, action_repeat=10)
        assert traj.observations.shape == (1, 4, 20, 62)
        assert traj.features("block1_pose").shape == (1, 4, 20, 7)
        displacement = traj.features("block0_displacement")
        np.testing.assert_array_equal(displacement[..., 0, :], 0.0)
        pop.close()
    finally:
        del gym.registry["TwoBlocksForTest-v0"]


def test_bad_task_specifications_raise() -> None:
    with pytest.raises(ValueError, match="start_xy"):
        BlockTask(name="bad", varied=("block0_mass",), num_blocks=2)
    with pytest.raises(ValueError, match="unknown factor"):
        BlockTask(name="bad", varied=("block0_mass",))
    with pytest.raises(ValueError, match="task"):
        TriFingerBlockEnv(task=3)
    bad_goal = BlockTask(name="bad_goal", varied=("mass",), grid={"mass": (0.1,)}, goal_sampler=_bad_goals)
    env = TriFingerBlockEnv(task=bad_goal)
    with pytest.raises(ValueError, match="goal sampler"):
        env.reset()
    env.close()


def _bad_goals(rng: np.random.Generator, start: SceneState) -> np.ndarray:
    return np.zeros((1, 3))


def _push_distance(fingertip_friction: float) -> float:
    """Sweep finger 0 through a light block; how far the block moved (m)."""
    env = TriFingerBlockEnv(task="mass", factors={"mass": 0.1}, fingertip_friction=fingertip_friction)
    env.reset(seed=0)
    joints = np.tile([0.0, 1.2, -2.4], 3)
    joints[0:3] = [-0.8, 0.1, -0.5]
    beside = env.joint_position_action(joints)
    joints[0] = 0.4
    sweep = env.joint_position_action(joints)
    for action in [beside] * 150 + [sweep] * 200:
        obs = env.step(action)[0]
    env.close()
    return float(np.linalg.norm(obs[env.observation_slices["block_position"]][:2]))


def test_fingertip_friction_is_a_scene_setting(closing) -> None:
    env = TriFingerBlockEnv(fingertip_friction=0.8)
    robot = env.robot
    info = {link: pb.getDynamicsInfo(robot.body, link, physicsClientId=env.client) for link in robot.joints}
    assert [info[link][1] for link in robot.lower_links] == pytest.approx([0.8] * 3)
    others = [i[1] for link, i in info.items() if link not in robot.lower_links]
    assert others == pytest.approx([0.5] * len(others)), "the other links keep the URDF's friction"
    # The fingers keep the URDF's rigid contacts (contact stiffness and damping unset: -1).
    assert all(i[9] == -1.0 and i[8] == -1.0 for i in info.values())
    env.close()
    assert closing(TriFingerBlockEnv()).fingertip_friction == 0.5
    # The setting reaches the physics: the same sweep moves the block differently.
    assert abs(_push_distance(0.1) - _push_distance(1.0)) > 1e-3
    with pytest.raises(ValueError, match="fingertip_friction"):
        TriFingerBlockEnv(fingertip_friction=-1.0)
