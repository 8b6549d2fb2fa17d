"""CausalStackingTower-v0: two alike cubes, per-block masses, a tower goal on either block, success."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs
import registrations
from cc_envs.manipulation import stacking_task as st
from cc_envs.manipulation.tasks import SceneState

ENV_ID = "CausalStackingTower-v0"


def _part(env: gym.Env, obs: np.ndarray, name: str) -> np.ndarray:
    return obs[env.unwrapped.observation_slices[name]]


def test_the_tower_passes_the_checkers_with_two_blocks_and_two_goals(closing) -> None:
    env = closing(gym.make(ENV_ID))
    base = env.unwrapped
    assert env.observation_space.shape == (84,)  # 27 robot + 2 x 17 blocks + 2 x 11 goals + 1 time
    assert base.frame_skip == st.FRAME_SKIP and base.episode_steps == st.EPISODE_STEPS
    assert registrations.ENV_TABLE[ENV_ID]["max_episode_steps"] == st.EPISODE_STEPS
    assert base.fingertip_friction == st.FINGERTIP_FRICTION
    # Experiments last about the paper's 0.8 s: 6 actions x 3 env steps of 40 ms.
    assert (base.experiment_defaults.horizon, base.experiment_defaults.action_repeat) == (6, 3)
    assert closing(gym.make("CausalMass-v0")).unwrapped.experiment_defaults.action_repeat == 33
    assert base.factor_space.names == ("block0_mass", "block1_mass")
    # An env made without factors is a buildable tower: block 0 light, block 1 heavy.
    assert base.factors == {"block0_mass": 0.08, "block1_mass": 0.55}
    # Both blocks are 0.065 m cubes of one look: the observation tells them apart by pose only.
    obs, _ = env.reset(seed=0)
    for part in ("type", "size"):
        np.testing.assert_array_equal(_part(env, obs, f"block0_{part}"), _part(env, obs, f"block1_{part}"))
    np.testing.assert_allclose(_part(env, obs, "block0_size"), st.CUBE_SIZE)
    check_env(base, skip_render_check=True)
    sb3_check_env(closing(gym.make(ENV_ID)), warn=False)
    assert closing(gym.make("cc_envs:CausalStackingTower-v0")).unwrapped.task.name == "stacking_tower"


def test_grid_pairs_a_light_and_a_heavy_block_in_both_orders(closing) -> None:
    grid = closing(gym.make(ENV_ID)).unwrapped.experiment_grid()
    assert grid == list(st.SPLITS["train"]) and len(grid) == 18
    for split in st.SPLITS.values():
        for pair in split:
            light, heavy = sorted(pair.values())
            assert light <= st.LIFT_LIMIT / 2 and st.LIFT_LIMIT < heavy < st.PUSH_LIMIT
        assert [st.heavier_block(f) for f in split].count(0) == len(split) // 2
    assert {frozenset(p.items()) for p in st.SPLITS["train"]}.isdisjoint(
        frozenset(p.items()) for p in st.SPLITS["unseen_pairs"]
    )
    assert st.heavier_block({"block0_mass": 0.5, "block1_mass": 0.1}) == 0
    pair = {"block0_mass": 0.08, "block1_mass": 0.55}
    assert (st.heavy_mass(pair), st.light_mass(pair), st.heavier_block(pair)) == (0.55, 0.08, 1)
    assert closing(gym.make(ENV_ID)).unwrapped.factor_relations == st.RELATIONS
    assert closing(gym.make("CausalMass-v0")).unwrapped.factor_relations == {}


def test_starts_and_goals_come_from_the_seeded_rng_and_sit_on_either_block(closing) -> None:
    env = closing(gym.make(ENV_ID))
    starts = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        p0, p1 = _part(env, obs, "block0_position"), _part(env, obs, "block1_position")
        assert np.linalg.norm(p0[:2] - p1[:2]) >= st.MIN_SEPARATION - 1e-9
        assert max(np.linalg.norm(p0[:2]), np.linalg.norm(p1[:2])) <= st.START_RADIUS + 1e-9
        for i, p in enumerate((p0, p1)):
            # Goal i: a cube resting on block i where it starts.
            np.testing.assert_allclose(
                _part(env, obs, f"goal{i}_position"), p + [0, 0, st.CUBE_SIZE], atol=1e-9
            )
        # Both towers are one block's travel away: the top block's distance from the goal above the base.
        assert info["goal_distance"] == pytest.approx(
            np.linalg.norm(p0 - p1 - [0, 0, st.CUBE_SIZE]), abs=1e-6
        )
        assert info["is_success"] is False
        starts.append(obs.copy())
    again, _ = env.reset(seed=7)
    np.testing.assert_array_equal(again, starts[7])
    assert not np.array_equal(starts[0], starts[1])


def _state(base_xyz, top_xyz, tips=None, speed=0.0, tilt=0.0) -> SceneState:
    """Block 0 at base_xyz, block 1 at top_xyz; goals on each block's start (block 0 at the origin)."""
    s = st.CUBE_SIZE
    quaternion = [np.sin(tilt / 2), 0.0, 0.0, np.cos(tilt / 2)]
    far = np.array([[0.15, 0.0, 0.2], [-0.1, 0.12, 0.2], [-0.1, -0.12, 0.2]])
    return SceneState(
        time=1.0,
        fingertip_positions=far if tips is None else np.asarray(tips, float),
        block_positions=np.array([base_xyz, top_xyz], float),
        block_orientations=np.array([quaternion, [0.0, 0.0, 0.0, 1.0]]),
        block_linear_velocities=np.array([[speed, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        block_angular_velocities=np.zeros((2, 3)),
        block_sizes=np.array([s, s]),
        goal_positions=np.array([[0.0, 0.0, 1.5 * s], [0.1, 0.0, 1.5 * s]]),
        goal_orientations=np.array([[0.0, 0.0, 0.0, 1.0]] * 2),
    )


def test_success_needs_a_still_upright_released_tower_on_either_block() -> None:
    s = st.CUBE_SIZE
    tower = _state([0.0, 0.0, s / 2], [0.005, 0.0, 1.5 * s])
    assert st.tower_stands(tower) and st.tower_distance(tower) == pytest.approx(0.005)
    assert st.dense_reward(tower, tower) == pytest.approx(-5.0)
    # The other tower: block 1 stays at its start (0.1, 0) and block 0 sits on it.
    swapped = _state([0.1, 0.0, 1.5 * s], [0.1, 0.0, s / 2])
    assert st.tower_stands(swapped) and st.tower_distance(swapped) == pytest.approx(0.0)
    assert not st.tower_stands(_state([0.0, 0.0, s / 2], [0.03, 0.0, 1.5 * s]))  # top off the goal
    assert not st.tower_stands(_state([0.03, 0.0, s / 2], [0.03, 0.0, 1.5 * s]))  # base moved
    assert not st.tower_stands(_state([0.0, 0.0, s / 2], [0.005, 0.0, 1.5 * s], speed=0.05))  # moving
    assert not st.tower_stands(_state([0.0, 0.0, s / 2], [0.005, 0.0, 1.5 * s], tilt=0.3))  # tipped
    holding = [[0.005 + s / 2 + 0.01, 0.0, 1.5 * s], [0.15, 0.0, 0.2], [-0.1, 0.12, 0.2]]
    assert not st.tower_stands(_state([0.0, 0.0, s / 2], [0.005, 0.0, 1.5 * s], tips=holding))  # held
    # Two blocks side by side: the distance is a block's travel to the nearer tower.
    apart = _state([0.0, 0.0, s / 2], [0.1, 0.0, s / 2])
    assert st.tower_distance(apart) == pytest.approx(np.hypot(0.1, s)) and not st.tower_stands(apart)


def test_discovery_experiments_share_one_start() -> None:
    population = cc_envs.make_population(
        ENV_ID, factors=list(st.SPLITS["train"][:2]) + [st.SPLITS["train"][-1]]
    )
    try:
        plans = np.zeros((1, 2, 9))
        first = population.rollout(plans, 2).features(("block0_position", "block1_position"))
    finally:
        population.close()
    start = first[0, :, 0]
    np.testing.assert_allclose(start, np.broadcast_to(start[0], start.shape), atol=1e-6)
    with pytest.raises(ValueError, match="block0_mass"):
        gym.make(ENV_ID, factors={"block0_mass": 5.0})


@pytest.mark.slow
def test_discovery_tells_which_block_is_heavy_and_infer_codes_unseen_pairs(closing) -> None:
    from cc_agents import discover, factor_alignment, infer
    from cc_agents.report import node_report

    population = cc_envs.make_population(ENV_ID, workers=1)
    try:
        tree = discover(population, levels=1, seed=0, progress=False, num_plans=10, iterations=2)
    finally:
        population.close()
    # The report judges the relations too, and names the relation where a factor ties with it.
    assert population.factor_relations == st.RELATIONS
    (root,) = node_report(tree, population.factor_relations)
    assert root["isolates"] == "heavier_block" and root["alignment"]["heavier_block"] == 1.0
    assert node_report(tree)[0]["isolates"] == "block0_mass"
    bits = tree.codes[:, 0]
    heavier = np.array([st.heavier_block(f) for f in tree.factors])
    # The root splits by which block is heavy: a threshold on either block's mass says the same.
    assert factor_alignment(bits, tree.factors, min_side_fraction=0.25) == {
        "block0_mass": 1.0,
        "block1_mass": 1.0,
    }
    assert np.array_equal(bits, heavier) or np.array_equal(bits, 1 - heavier)
    side = {int(h): int(b) for h, b in zip(heavier, bits)}
    for pair in st.SPLITS["unseen_pairs"][::3]:
        code = infer(closing(gym.make(ENV_ID, factors=pair)), tree)
        assert code.tolist() == [side[st.heavier_block(pair)]]


def test_info_says_which_block_was_moved_and_lifted_first(closing) -> None:
    import pybullet as pb

    from cc_envs.manipulation.block_env import LIFT_MARK, MOVE_MARK

    env = closing(gym.make(ENV_ID))
    base = env.unwrapped
    _, info = env.reset(seed=3)
    assert (info["first_lifted"], info["first_moved"]) == (-1, -1)
    hold = base.hold_action()
    _, _, _, _, info = env.step(hold)
    assert (info["first_lifted"], info["first_moved"]) == (-1, -1)

    def shift(block: int, dx: float, dz: float) -> None:
        client, body = base.scene.client, base.scene.blocks[block]
        position, orientation = pb.getBasePositionAndOrientation(body, physicsClientId=client)
        moved = (position[0] + dx, position[1], position[2] + dz)
        pb.resetBasePositionAndOrientation(body, moved, orientation, physicsClientId=client)

    shift(0, 1.5 * MOVE_MARK, 0.0)  # block 0 slides: moved, not lifted
    _, _, _, _, info = env.step(hold)
    assert (info["first_lifted"], info["first_moved"]) == (-1, 0)
    shift(1, 0.0, 3 * LIFT_MARK)  # then block 1 goes up: the first lifted; block 0 stays first moved
    _, _, _, _, info = env.step(hold)
    assert (info["first_lifted"], info["first_moved"]) == (1, 0)
    for _ in range(30):  # it falls back, and the record stands
        _, _, _, _, info = env.step(hold)
    assert (info["first_lifted"], info["first_moved"]) == (1, 0)
    _, info = env.reset(seed=4)
    assert (info["first_lifted"], info["first_moved"]) == (-1, -1)
    # A single-block task says nothing of the kind.
    _, info = closing(gym.make("CausalTransferMass-v0")).reset(seed=0)
    assert "first_lifted" not in info
