"""CausalPendulum-v0: Pendulum-v1's dynamics with pole length and mass as causal factors."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cc_envs  # noqa: F401  (registers the IDs)
import registrations
from cc_envs import make_population
from cc_envs.classic import CausalPendulumEnv
from cc_envs.classic.pendulum import pendulum_batched_rollout
from cc_envs.rollout import run_plans

ENV_ID = "CausalPendulum-v0"
G, DT = 10.0, 0.05


def _theta_and_speed(env: gym.Env) -> tuple[float, float]:
    theta, speed = env.unwrapped.state
    return float(theta), float(speed)


def _run(env: gym.Env, torques: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    steps = [env.step(np.array([u], dtype=np.float32)) for u in torques]
    return np.array([s[0] for s in steps]), np.array([s[1] for s in steps])


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")
@pytest.mark.parametrize("kwargs", [{}, {"random_start": True}, {"render_mode": "rgb_array"}])
def test_checkers_pass(kwargs: dict) -> None:
    env = gym.make(ENV_ID, factors={"length": 1.7, "mass": 0.6}, **kwargs)
    check_env(env.unwrapped)
    env.close()


def test_registration_spaces_and_contract_attributes() -> None:
    env = gym.make(f"cc_envs:{ENV_ID}")
    base = env.unwrapped
    assert isinstance(base, CausalPendulumEnv) and env.spec.max_episode_steps == 200
    assert registrations.ENV_TABLE[ENV_ID]["max_episode_steps"] == 200
    np.testing.assert_array_equal(env.observation_space.high, np.array([1, 1, 8], np.float32))
    assert env.observation_space.dtype == np.float32 and env.action_space.shape == (1,)
    assert (env.action_space.low[0], env.action_space.high[0]) == (-2.0, 2.0)
    assert {f.name: (f.low, f.high, f.default) for f in base.factor_space} == {
        "length": (0.5, 2.0, 1.0),
        "mass": (0.5, 2.0, 1.0),
    }
    grid = base.experiment_grid()
    assert len(grid) == 16 and {g["length"] for g in grid} == {g["mass"] for g in grid} == {
        0.75,
        1.0,
        1.25,
        1.5,
    }
    assert (base.experiment_defaults.horizon, base.experiment_defaults.action_repeat) == (6, 33)
    assert base.default_curiosity_features == ("angle", "angular_velocity")
    np.testing.assert_array_equal(base.rest_action(), [0.0])
    assert base.factor_relations["inertia"]({"length": 1.5, "mass": 2.0}) == pytest.approx(1.5)
    # Never terminated; truncated by the TimeLimit after 200 steps.
    env.reset(seed=0)
    ends = [env.step(np.array([2.0], np.float32))[2:4] for _ in range(200)]
    assert not any(t for t, _ in ends) and [tr for _, tr in ends] == [False] * 199 + [True]


def test_one_step_is_the_closed_form_update() -> None:
    length, mass = 1.7, 0.6
    env = gym.make(ENV_ID, factors={"length": length, "mass": mass}, random_start=True)
    env.reset(seed=3)
    for u in (1.3, -5.0):  # the second is clipped to the bound
        theta, speed = _theta_and_speed(env)
        action = np.array([u], dtype=np.float32)
        applied = float(np.clip(action[0], -2, 2))
        obs, reward, *_ = env.step(action)
        new_speed = np.clip(
            speed + (3 * G / (2 * length) * np.sin(theta) + 3 / (mass * length**2) * applied) * DT, -8, 8
        )
        new_theta = theta + new_speed * DT
        expected = np.array([np.cos(new_theta), np.sin(new_theta), new_speed], dtype=np.float32)
        np.testing.assert_allclose(obs, expected, rtol=2e-7, atol=1e-7)
        wrapped = (theta + np.pi) % (2 * np.pi) - np.pi
        assert reward == pytest.approx(-(wrapped**2 + 0.1 * speed**2 + 0.001 * applied**2), rel=1e-12)
        assert _theta_and_speed(env) == pytest.approx((new_theta, new_speed), rel=1e-15)


def test_default_factors_follow_gymnasium_pendulum_v1() -> None:
    ours = gym.make(ENV_ID, random_start=True)
    theirs = gym.make("Pendulum-v1")
    np.testing.assert_array_equal(ours.reset(seed=5)[0], theirs.reset(seed=5)[0])  # same start draw
    torques = np.random.default_rng(0).uniform(-2, 2, 60)
    obs, rewards = _run(ours, torques)
    expected, expected_rewards = _run(theirs, torques)
    # Pendulum-v1 multiplies the float32 torque in float32; this env works in float64.
    np.testing.assert_allclose(obs, expected, atol=1e-5)
    np.testing.assert_allclose(rewards, expected_rewards, rtol=1e-5)


@pytest.mark.parametrize("length, mass", [(0.5, 1.0), (1.0, 2.0), (2.0, 1.0), (2.0, 0.5)])
def test_small_swings_have_the_rod_period(length: float, mass: float) -> None:
    env = gym.make(ENV_ID, factors={"length": length, "mass": mass}).unwrapped
    env.reset()
    env.step(np.array([0.5], np.float32))  # a small kick; then free swings about the bottom
    sines = _run(env, np.zeros(400))[0][:, 1]
    rising = np.flatnonzero((sines[:-1] < 0) & (sines[1:] >= 0))
    crossings = rising + sines[rising] / (sines[rising] - sines[rising + 1])  # interpolated
    period = np.diff(crossings).mean() * DT
    assert len(crossings) >= 4 and np.abs(sines).max() < 0.15
    assert period == pytest.approx(2 * np.pi * np.sqrt(2 * length / (3 * G)), rel=0.02)


def test_interventions_change_the_dynamics_and_persist_across_resets() -> None:
    torques = np.random.default_rng(1).uniform(-2, 2, 40)
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    default = _run(env, torques)[0]
    env.unwrapped.set_factors(length=1.7)
    assert env.reset()[1]["factors"] == {"length": 1.7, "mass": 1.0}
    longer = _run(env, torques)[0]
    env.reset()
    np.testing.assert_array_equal(_run(env, torques)[0], longer)  # kept across a plain reset
    assert np.abs(longer - default).max() > 0.1
    obs, info = env.reset(options={"factors": {"mass": 1.9}})
    assert info["factors"] == env.unwrapped.factors == {"length": 1.7, "mass": 1.9}
    heavier = _run(env, torques)
    env.reset()
    again = _run(env, torques)
    fresh = gym.make(ENV_ID, factors={"length": 1.7, "mass": 1.9})
    fresh.reset()
    for got in (again, _run(fresh, torques)):
        np.testing.assert_array_equal(got[0], heavier[0])
        np.testing.assert_array_equal(got[1], heavier[1])
    assert np.abs(heavier[0] - longer).max() > 0.05
    assert env.step(np.zeros(1, np.float32))[4]["factors"] == {"length": 1.7, "mass": 1.9}


def test_seeded_random_starts_and_the_common_fixed_start() -> None:
    rng_state = np.random.get_state()
    rl = gym.make(ENV_ID, random_start=True)
    first = rl.reset(seed=4)[0]
    np.testing.assert_array_equal(first, gym.make(ENV_ID, random_start=True).reset(seed=4)[0])
    assert not np.array_equal(first, rl.reset(seed=5)[0])
    assert not np.array_equal(first, rl.reset()[0])  # the seeded stream goes on
    for _ in range(20):
        theta, speed = _theta_and_speed(rl)
        assert -np.pi <= theta <= np.pi and -1 <= speed <= 1
        rl.reset()
    light = gym.make(ENV_ID, factors={"length": 0.5, "mass": 0.5})
    heavy = gym.make(ENV_ID, factors={"length": 2.0, "mass": 2.0})
    start = light.reset(seed=1)[0]
    np.testing.assert_array_equal(start, heavy.reset(seed=2)[0])
    np.testing.assert_array_equal(start, np.array([np.cos(np.pi), np.sin(np.pi), 0.0], np.float32))
    assert _theta_and_speed(light) == (np.pi, 0.0)
    # At rest it stays (sin(pi) is 1.2e-16 in floating point, as in Pendulum-v1).
    np.testing.assert_allclose(light.step(light.unwrapped.rest_action())[0], start, atol=1e-12)
    assert all(np.array_equal(a, b) for a, b in zip(rng_state, np.random.get_state()))


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_copies_continue_bit_identically(how: str) -> None:
    make_copy = (lambda e: pickle.loads(pickle.dumps(e))) if how == "pickle" else copy.deepcopy
    env = gym.make(ENV_ID, factors={"length": 0.8, "mass": 1.6}, random_start=True, render_mode="rgb_array")
    env.reset(seed=9)
    torques = np.random.default_rng(2).uniform(-2, 2, 80)
    _run(env, torques[:30])
    copied, bare = make_copy(env), make_copy(env.unwrapped)
    np.testing.assert_array_equal(copied.render(), env.render())
    expected = _run(env, torques[30:])
    for other in (copied, bare):
        got = _run(other, torques[30:])
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])
    np.testing.assert_array_equal(copied.reset()[0], env.reset()[0])  # the RNG came along too


def test_batched_rollout_equals_the_generic_path(monkeypatch: pytest.MonkeyPatch) -> None:
    plans = np.random.default_rng(3).uniform(-2, 2, size=(5, 7, 1))
    plans[0, :2, 0] = [2.0, -2.0]
    for kwargs in ({}, {"random_start": True}):
        batched = make_population(ENV_ID, workers=1, **kwargs)
        assert batched.engine.backend == "batched"
        fast = batched.rollout(plans, action_repeat=6).observations
        batched.close()
        with monkeypatch.context() as patch:
            patch.setattr(CausalPendulumEnv, "batched_rollout_for", classmethod(lambda cls, **kwargs: None))
            generic = make_population(ENV_ID, workers=1, **kwargs)
            assert generic.engine.backend == "local"
            slow = generic.rollout(plans, action_repeat=6).observations
            generic.close()
        assert fast.shape == slow.shape == (5, 16, 42, 3) and fast.dtype == slow.dtype
        np.testing.assert_array_equal(fast, slow)
        assert np.abs(fast[:, 0] - fast[:, -1]).max() > 0.1  # the envs behave differently
    env = gym.make(ENV_ID, factors={"length": 1.2}).unwrapped
    nan_plans = plans.copy()
    nan_plans[1, 1, 0] = np.nan
    assert pendulum_batched_rollout([env], nan_plans, 2, 1) is None  # the generic path raises then
    with pytest.raises(ValueError, match="finite"):
        run_plans(env, nan_plans, 2)


def test_discovery_isolates_the_pole_length() -> None:
    from cc_agents import discover
    from cc_agents.metrics import factor_alignment

    population = make_population(ENV_ID)
    tree = discover(population, levels=1, seed=0, num_plans=10, iterations=3, progress=False)
    population.close()
    assert (tree.settings["horizon"], tree.settings["action_repeat"]) == (6, 33)
    alignment = factor_alignment(tree.root.bits, tree.factors)
    assert alignment["length"] >= 0.9 and alignment["length"] > alignment["mass"], alignment


def test_bad_input_is_refused() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="length"):
        env.unwrapped.set_factors(length=2.5)
    for bad in ({"mass": 0.1}, {"mass": float("nan")}, {"mass": "heavy"}):
        with pytest.raises(ValueError, match="mass"):
            gym.make(ENV_ID, factors=bad)
    with pytest.raises(ValueError, match="gravity"):
        env.unwrapped.set_factors(gravity=9.8)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="reset option"):
        env.reset(options={"x_init": 1.0})
    with pytest.raises(ValueError, match="render_mode"):
        CausalPendulumEnv(render_mode="human")  # (gym.make wraps "human" around "rgb_array")
    with pytest.raises(ValueError, match="g must"):
        gym.make(ENV_ID, g=-1.0)
    assert env.unwrapped.factors == {"length": 1.0, "mass": 1.0}
    clipped = copy.deepcopy(env)
    np.testing.assert_array_equal(env.step(np.array([7.0]))[0], clipped.step(np.array([2.0]))[0])


def test_rgb_array_frames_draw_the_pole() -> None:
    frames = {}
    for length in (0.5, 2.0):
        env = gym.make(ENV_ID, render_mode="rgb_array", factors={"length": length})
        env.reset(seed=0)
        frames[length] = env.render()
    frame = frames[2.0]
    assert frame.shape == (240, 240, 3) and frame.dtype == np.uint8
    pole = (frames[2.0] != 255).any(axis=2)
    assert pole[130:, 110:130].any() and not pole[:100].any()  # hanging down from the centre
    assert pole.sum() > 2 * (frames[0.5] != 255).any(axis=2).sum()  # a longer pole is drawn longer
    wide = gym.make(ENV_ID, render_mode="rgb_array", render_width=320, render_height=200)
    wide.reset(seed=0)
    wide.step(np.array([2.0], np.float32))
    assert wide.render().shape == (200, 320, 3)
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert env.unwrapped.render() is None
