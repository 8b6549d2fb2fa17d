"""TriFinger block envs: API checks, physics invariants, factors, seeding, rendering, bad input."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs  # noqa: F401
from cc_envs.manipulation import BLOCK_FACTORS, TriFingerBlockEnv

IDS = ("CausalMass-v0", "CausalSizeMass-v0", "CausalShapeSizeMass-v0")


def _run(env: gym.Env, actions: np.ndarray) -> np.ndarray:
    return np.array([env.step(a)[0] for a in actions])


def _hold(env: TriFingerBlockEnv, steps: int) -> np.ndarray:
    action = env.hold_action()
    return np.array([env.step(action)[0] for _ in range(steps)])


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("normalize", [False, True])
def test_gymnasium_and_sb3_checkers_pass(env_id: str, normalize: bool) -> None:
    env = gym.make(
        env_id, normalize_observations=normalize, render_mode="rgb_array", render_width=32, render_height=24
    )
    check_env(env.unwrapped)
    sb3_check_env(env.unwrapped, warn=False)
    env.close()


@pytest.mark.parametrize(
    ("env_id", "names", "grid_size"),
    [
        ("CausalMass-v0", ("mass",), 5),
        ("CausalSizeMass-v0", ("mass", "size"), 30),
        ("CausalShapeSizeMass-v0", ("mass", "size", "shape"), 60),
    ],
)
def test_factor_spaces_and_paper_grids(env_id: str, names: tuple, grid_size: int) -> None:
    env = gym.make(env_id)
    base = env.unwrapped
    assert base.factor_space.names == names
    grid = base.experiment_grid()
    assert len(grid) == grid_size and len({tuple(g.values()) for g in grid}) == grid_size
    assert sorted({g["mass"] for g in grid}) == [0.1, 0.2, 0.3, 0.4, 0.5]
    if "size" in names:
        assert sorted({g["size"] for g in grid}) == [0.05, 0.06, 0.07, 0.08, 0.09, 0.1]
    if "shape" in names:
        assert {g["shape"] for g in grid} == {"cube", "sphere"}
    # Validity bounds are wider than the experiment grid (the paper's transfer tests).
    assert base.factor_space["mass"].high >= 1.0
    assert "size" not in names or base.factor_space["size"].low <= 0.01
    assert base.training_space["mass"].low == 0.1 and base.training_space["mass"].high == 0.5
    env.close()


def test_observation_layout_and_units() -> None:
    env = gym.make("CausalShapeSizeMass-v0", factors={"size": 0.08, "shape": "sphere"})
    obs, info = env.reset(seed=0)
    s = env.unwrapped.observation_slices
    assert obs.shape == (45,) and obs.dtype == np.float64
    covered = np.zeros(45, int)
    for part in s.values():
        covered[part] += 1
    assert (covered == 1).all()
    assert obs[s["time_left"]][0] == pytest.approx(198 * 0.004)
    np.testing.assert_allclose(obs[s["joint_positions"]], np.tile([0.0, 1.2, -2.4], 3), atol=1e-12)
    assert obs[s["block_type"]][0] == 1.0
    np.testing.assert_allclose(obs[s["block_size"]], 0.08)
    np.testing.assert_allclose(obs[s["block_position"]], [0.0, 0.0, 0.04], atol=1e-12)
    np.testing.assert_allclose(obs[s["block_orientation"]], [0.0, 0.0, 0.0, 1.0], atol=1e-12)
    # The fingertips start raised above the largest valid block, so nothing touches it.
    tips = obs[s["fingertip_positions"]].reshape(3, 3)
    assert tips[:, 2].min() > BLOCK_FACTORS["size"].high + 0.05
    assert info["factors"] == {"mass": 0.3, "size": 0.08, "shape": "sphere"}
    env.close()


def test_normalized_observations_in_unit_box() -> None:
    env = gym.make("CausalMass-v0", normalize_observations=True)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    traj = np.vstack([obs, _run(env, rng.uniform(-1, 1, size=(60, 9)))])
    assert np.abs(traj).max() <= 1.0
    s = env.unwrapped.observation_slices
    assert traj[0, s["time_left"]][0] == 1.0 and traj[-1, s["time_left"]][0] < 1.0
    env.close()


@pytest.mark.parametrize("shape", ["cube", "sphere"])
@pytest.mark.parametrize("size", [0.05, 0.10])
def test_block_rests_at_half_height(shape: str, size: float) -> None:
    env = gym.make("CausalShapeSizeMass-v0", factors={"shape": shape, "size": size, "mass": 0.5})
    env.reset(seed=0)
    s = env.unwrapped.observation_slices
    traj = _hold(env.unwrapped, 500)  # 2 s at 250 Hz
    z = traj[:, s["block_position"]][:, 2]
    assert np.abs(z - size / 2).max() < 1e-3
    assert np.abs(traj[:, s["block_position"]][:, :2]).max() < 1e-3
    # The hold action is a no-op: the robot does not move.
    np.testing.assert_allclose(traj[-1, s["joint_positions"]], np.tile([0.0, 1.2, -2.4], 3), atol=1e-6)
    env.close()


def _push_distance(mass: float) -> float:
    """Sweep finger 0 through the block at 2 cm height; returns how far the block moved (m)."""
    env = TriFingerBlockEnv(task="mass", factors={"mass": mass})
    env.reset(seed=0)
    s = env.observation_slices
    joints = np.tile([0.0, 1.2, -2.4], 3)
    joints[0:3] = [-0.8, 0.1, -0.5]  # tip beside the block, x = 0.18 m, 7 cm up
    beside = env.joint_position_action(joints)
    joints[0] = 0.4  # swing the upper joint: the tip sweeps along -x at about 2 cm height
    sweep = env.joint_position_action(joints)
    traj = _run(env, np.array([beside] * 150 + [sweep] * 200))
    env.close()
    return float(np.linalg.norm(traj[-1, s["block_position"]][:2]))


def test_mass_changes_simulated_dynamics() -> None:
    light, heavy = _push_distance(0.1), _push_distance(0.5)
    assert light > 0.05, "the sweep must push the light block"
    assert light > heavy + 0.05


def test_set_factors_persists_and_changes_the_simulator() -> None:
    env = gym.make("CausalSizeMass-v0")
    base = env.unwrapped
    base.set_factors(mass=0.45, size=0.09)
    for _ in range(2):
        obs, info = env.reset()
        assert info["factors"] == {"mass": 0.45, "size": 0.09}
        assert base.factors == {"mass": 0.45, "size": 0.09}
        np.testing.assert_allclose(obs[base.observation_slices["block_size"]], 0.09)
        assert obs[base.observation_slices["block_position"]][2] == pytest.approx(0.045)
    assert pb.getDynamicsInfo(base.blocks[0], -1, physicsClientId=base.client)[0] == pytest.approx(0.45)
    _, _, _, _, info = env.step(base.hold_action())
    assert info["factors"] == {"mass": 0.45, "size": 0.09}
    obs, info = env.reset(options={"factors": {"mass": 0.15}})
    assert info["factors"] == {"mass": 0.15, "size": 0.09}
    assert pb.getDynamicsInfo(base.blocks[0], -1, physicsClientId=base.client)[0] == pytest.approx(0.15)
    env.close()


def test_intervened_env_matches_a_fresh_one_bit_for_bit() -> None:
    """Factors set after construction behave exactly like factors given at construction."""
    rng = np.random.default_rng(3)
    actions = np.repeat(rng.uniform(-1, 1, size=(4, 9)), 30, axis=0)
    target = {"mass": 0.2, "size": 0.07, "shape": "sphere"}
    fresh = gym.make("CausalShapeSizeMass-v0", factors=target)
    fresh.reset()
    expected = _run(fresh, actions)
    changed = gym.make("CausalShapeSizeMass-v0", factors={"mass": 0.4, "size": 0.1, "shape": "cube"})
    changed.reset()
    _run(changed, actions[:50])
    changed.reset(options={"factors": target})
    np.testing.assert_array_equal(_run(changed, actions), expected)
    changed.unwrapped.set_factors(mass=0.5)
    changed.reset(options={"factors": {"mass": 0.2}})
    np.testing.assert_array_equal(_run(changed, actions), expected)
    fresh.close()
    changed.close()


def test_seeded_reset_reproduces_episode_exactly() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(80, 9))
    env = gym.make("CausalShapeSizeMass-v0")
    first = np.vstack([env.reset(seed=123)[0], _run(env, actions)])
    second = np.vstack([env.reset(seed=123)[0], _run(env, actions)])
    other = gym.make("CausalShapeSizeMass-v0")
    third = np.vstack([other.reset(seed=123)[0], _run(other, actions)])
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, third)
    assert np.abs(first[-1] - first[0]).max() > 0.01, "the actions must move something"
    env.close()
    other.close()


def test_truncation_at_max_episode_steps_without_off_by_one() -> None:
    env = gym.make("CausalMass-v0")
    assert env.spec.max_episode_steps == 198 and env.unwrapped.episode_steps == 198
    env.reset(seed=0)
    action = env.unwrapped.hold_action()
    flags = [env.step(action)[2:4] for _ in range(198)]
    assert all(not terminated for terminated, _ in flags)
    assert [truncated for _, truncated in flags] == [False] * 197 + [True]
    short = gym.make("CausalMass-v0", episode_steps=5, max_episode_steps=5)
    short.reset()
    assert [short.step(action)[3] for _ in range(5)] == [False] * 4 + [True]
    env.close()
    short.close()


def test_frame_skip_and_dt() -> None:
    env = gym.make("CausalMass-v0")
    assert env.unwrapped.frame_skip == 1 and env.unwrapped.dt == pytest.approx(0.004)
    skip = gym.make("CausalMass-v0", frame_skip=3)
    assert skip.unwrapped.dt == pytest.approx(0.012)
    assert skip.metadata["render_fps"] == pytest.approx(1 / 0.012)
    # One step with frame_skip 3 equals three steps with frame_skip 1.
    action = np.full(9, 0.3)
    env.reset()
    skip.reset()
    for _ in range(3):
        expected = env.step(action)[0]
    got = skip.step(action)[0]
    s = env.unwrapped.observation_slices
    np.testing.assert_array_equal(got[1:], expected[1:])
    assert got[s["time_left"]][0] == pytest.approx((198 - 1) * 0.012)
    env.close()
    skip.close()


def test_torque_mode_and_hold_action() -> None:
    env = gym.make("CausalMass-v0", action_mode="joint_torques")
    obs, _ = env.reset()
    s = env.unwrapped.observation_slices
    held = _hold(env.unwrapped, 100)
    np.testing.assert_allclose(held[-1, s["joint_positions"]], obs[s["joint_positions"]], atol=1e-6)
    moved = _run(env, np.full((50, 9), 0.5))
    assert np.abs(moved[-1, s["joint_positions"]] - obs[s["joint_positions"]]).max() > 0.1
    env.close()


def test_pro_robot_loads_and_holds() -> None:
    env = gym.make("CausalMass-v0", robot="pro")
    obs, _ = env.reset()
    s = env.unwrapped.observation_slices
    assert obs[s["fingertip_positions"]].reshape(3, 3)[:, 2].min() > 0.15
    held = _hold(env.unwrapped, 100)
    np.testing.assert_allclose(held[-1, s["joint_positions"]], obs[s["joint_positions"]], atol=1e-6)
    env.close()


def test_render_rgb_array() -> None:
    env = gym.make("CausalMass-v0", render_mode="rgb_array", render_width=96, render_height=64)
    env.reset()
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5, "the frame shows a scene, not a blank image"
    env.step(np.full(9, -1.0))
    for _ in range(40):
        env.step(np.full(9, -1.0))
    assert np.abs(env.render().astype(int) - frame.astype(int)).sum() > 0, (
        "moving the robot changes the frame"
    )
    env.close()
    plain = gym.make("CausalMass-v0")
    plain.reset()
    assert plain.render() is None
    plain.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"factors": {"mass": -0.1}}, "mass"),
        ({"factors": {"mass": float("nan")}}, "mass"),
        ({"factors": {"size": 0.05}}, "size"),
        ({"fixed_factors": {"friction": -1.0}}, "friction"),
        ({"fixed_factors": {"mass": 0.2}}, "mass"),
        ({"task": "stacking"}, "task"),
        ({"robot": "one"}, "robot"),
        ({"action_mode": "end_effector"}, "action_mode"),
        ({"frame_skip": 0}, "frame_skip"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_constructor_input_raises(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TriFingerBlockEnv(**kwargs)


def test_bad_factor_and_action_input_raises() -> None:
    env = gym.make("CausalShapeSizeMass-v0")
    base = env.unwrapped
    env.reset()
    before = base.factors
    for bad, name in [
        ({"mass": 5.0}, "mass"),
        ({"shape": "cone"}, "shape"),
        ({"size": "big"}, "size"),
        ({"colour": 1.0}, "colour"),
        ({"mass": float("nan")}, "mass"),
    ]:
        with pytest.raises(ValueError, match=name):
            base.set_factors(**bad)
        with pytest.raises(ValueError, match=name):
            env.reset(options={"factors": bad})
    assert base.factors == before
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"goal": 1})
    for action in (np.zeros(8), np.zeros((9, 1)), np.zeros((2, 9))):
        with pytest.raises(ValueError, match="shape"):
            base.step(action)
    for value in (np.nan, np.inf, -np.inf):
        action = np.zeros(9)
        action[4] = value
        with pytest.raises(ValueError, match="finite"):
            base.step(action)
    # Huge but finite actions are clipped, not rejected.
    base.step(np.full(9, 1e308))
    env.close()


def test_make_with_module_prefix_in_fresh_interpreter() -> None:
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('cc_envs:CausalShapeSizeMass-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(obs.shape[0], sorted(info['factors']))\n"
    )
    command = [sys.executable, "-c", code]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip().splitlines()[-1] == "45 ['mass', 'shape', 'size']"


def test_close_is_idempotent() -> None:
    env = TriFingerBlockEnv()
    env.close()
    env.close()


@pytest.mark.parametrize("shape", ["cube", "sphere"])
def test_episodes_do_not_depend_on_history(shape: str) -> None:
    """A reset erases every trace of earlier episodes, contacts included: same as a fresh env."""
    rng = np.random.default_rng(1)
    factors = {"mass": 0.1, "shape": shape, "size": 0.07}
    used = gym.make("CausalShapeSizeMass-v0", factors=factors)
    moved = 0.0
    for _ in range(4):
        earlier = np.repeat(rng.uniform(-1, 1, size=(6, 9)), 33, axis=0)
        plan = np.repeat(rng.uniform(-1, 1, size=(6, 9)), 33, axis=0)
        used.reset()
        _run(used, earlier)
        used.reset()
        got = _run(used, plan)
        fresh = gym.make("CausalShapeSizeMass-v0", factors=factors)
        fresh.reset()
        np.testing.assert_array_equal(got, _run(fresh, plan))
        fresh.close()
        s = used.unwrapped.observation_slices["block_position"]
        moved = max(moved, float(np.abs(got[:, s] - got[0, s]).max()))
    assert moved > 0.01, "the plans must touch the block for the test to mean anything"
    used.close()
