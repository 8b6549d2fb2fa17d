"""The causal-env contract on every registered ID: pickling and copying, make_vec, the digests."""

from __future__ import annotations

import copy
import gc
import logging
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pybullet as pb
import pytest

import cc_envs
import registrations
from cc_envs.core import CausalEnv, CEMSettings
from tests.digests import GRID, Record, Trace, compute, current_build, judge

ALL_IDS = list(registrations.ENV_TABLE)
COPIES = {"pickle": lambda env: pickle.loads(pickle.dumps(env)), "deepcopy": copy.deepcopy}


def _actions(space: gym.spaces.Box, seed: int, steps: int, hold: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(space.low, space.high, size=(-(-steps // hold), space.shape[0]))
    return np.repeat(blocks, hold, axis=0)[:steps].astype(space.dtype)


def _step_all(env: gym.Env, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    obs, rewards, ends = [], [], []
    for a in actions:
        o, r, terminated, truncated, _ = env.step(a)
        obs.append(o)
        rewards.append(r)
        ends.append((terminated, truncated))
    return np.array(obs), np.array(rewards, dtype=float), np.array(ends)


def _simulator(env: gym.Env) -> object:
    base = env.unwrapped
    return base.client if hasattr(base, "scene") else base.data


@pytest.mark.slow
def test_digests_of_todays_ids_are_unchanged() -> None:
    """Observations, rewards and episode ends of every ID, for fixed plans and seeds, pass the
    digest rule (``tests/digests.py``): bit-identical to those recorded on the recording build;
    on another build, rounding-sized where they first differ."""
    record = Record.load()
    assert record.failures(compute(), current_build()) == {}


def test_the_recorded_digests_and_references_match() -> None:
    """Every recorded case has its per-step reference (steps x 3 hashes) and the build it was recorded on."""
    record = Record.load()
    assert set(record.digests) == set(record.references) and len(record.digests) >= len(ALL_IDS)
    assert all(r.dtype == np.uint32 and r.ndim == 2 and r.shape[1] == 3 for r in record.references.values())
    assert set(record.build) == {"versions", "simd", "machine"}


def _trace(rng: np.random.Generator, steps: int = 40) -> Trace:
    obs = rng.uniform(-20, 20, size=(steps + 1, 2, 7))  # episode-like: a reset row, then the steps
    return Trace((obs, rng.normal(size=steps), np.zeros((steps, 2), bool)), (0, 0, 0))


def test_the_digest_rule_accepts_rounding_and_rejects_changes_on_another_build() -> None:
    """Where two builds first differ, rounding (1e-12 relative) passes and a change does not; on
    the recording build any difference fails; a flipped episode end fails at its step."""
    ref = _trace(np.random.default_rng(0))
    digest, hashes = ref.digest, ref.step_hashes()
    assert judge(ref, digest, hashes, same_build=True) is None

    def changed(t: int, scale: float, rounding: bool) -> Trace:
        obs = ref.arrays[0].copy()
        grow = np.geomspace(1.0, 1e3, len(obs) - t)[:, None, None]  # what follows may diverge
        obs[t:] += (scale * np.abs(obs[t:]) if rounding else scale) * grow
        return Trace((obs, *ref.arrays[1:]), ref.time_axes)

    rounded = changed(17, 1e-12, rounding=True)
    assert rounded.digest != digest
    assert judge(rounded, digest, hashes, same_build=False) is None
    assert judge(rounded, digest, hashes, same_build=True) == "digest differs on the recording build"
    moved = changed(17, 10 * GRID, rounding=False)
    assert "first differ (step 17)" in judge(moved, digest, hashes, same_build=False)
    ends = ref.arrays[2].copy()
    ends[30, 0] = True
    flipped = Trace((*ref.arrays[:2], ends), ref.time_axes)
    assert "first differ (step 30)" in judge(flipped, digest, hashes, same_build=False)
    shorter = _trace(np.random.default_rng(0), steps=39)
    assert judge(shorter, digest, hashes, same_build=False) == "40 steps, the reference has 41"


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_make_and_reset_warn_nothing(
    env_id: str, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    """No Python warning, log record or line on stderr (MuJoCo prints its compiler's warnings
    there unless dm_control routes them to its logger) at ``gym.make`` and the first reset."""
    gc.collect()  # what earlier tests left behind is finalised here, not inside the check
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        env.reset(seed=0)
        env.close()
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert capfd.readouterr().err == ""


BLOCK_IDS = [i for i in ALL_IDS if registrations.ENV_TABLE[i]["entry_point"] == registrations.TRIFINGER_ENV]


def _episode_length(env: gym.Env, limit: int) -> int:
    env.reset(seed=0)
    for step in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            return step
    return limit + 1


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_max_episode_steps_sets_the_episode_length(env_id: str, closing) -> None:
    """``gym.make(ID, max_episode_steps=N)`` gives N-step episodes; a TriFinger env's time-left
    observation and its bounds follow N, and a copy keeps it."""
    env = closing(gym.make(env_id, max_episode_steps=300))
    env.action_space.seed(0)
    assert _episode_length(env, 400) == 300
    base = env.unwrapped
    if env_id in BLOCK_IDS:
        assert base.episode_steps == 300
        t = base.observation_slices["time_left"].start
        if not base.normalize_observations:
            assert env.observation_space.high[t] == pytest.approx(300 * base.dt)
        obs, _ = env.reset(seed=1)
        assert obs[t] == pytest.approx(300 * base.dt)
        for _ in range(299):
            obs, *_ = env.step(env.action_space.sample())
        assert obs[t] == pytest.approx(base.dt)
        obs, *_ = env.step(env.action_space.sample())
        assert obs[t] == 0.0
        assert closing(pickle.loads(pickle.dumps(env))).unwrapped.episode_steps == 300


@pytest.mark.parametrize("env_id", BLOCK_IDS)
def test_the_registered_length_without_a_time_limit_and_the_deprecated_keyword(env_id: str) -> None:
    registered = gym.spec(env_id).max_episode_steps
    env = gym.make(env_id, max_episode_steps=-1)
    assert env.unwrapped.episode_steps == registered
    assert _episode_length(env, registered + 5) == registered
    env.close()
    with pytest.warns(DeprecationWarning, match="max_episode_steps=17"):
        env = gym.make(env_id, episode_steps=17)
    assert _episode_length(env, 30) == 17
    env.close()


def test_set_episode_steps_refuses_bad_lengths() -> None:
    env = gym.make("CausalMass-v0")
    for bad in (0, -3, 2.5, True, "9"):
        with pytest.raises(ValueError, match="episode_steps must be an int >= 1"):
            env.unwrapped.set_episode_steps(bad)
    env.close()


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_round_trip_mid_episode_gives_an_independent_identical_env(env_id: str, how: str) -> None:
    env = gym.make(env_id)
    base = env.unwrapped
    assert isinstance(base, CausalEnv)
    factors = base.training_space.sample(1, np.random.default_rng(7))[0]
    env.reset(seed=11, options={"factors": factors})
    fresh = COPIES[how](env)
    assert fresh.unwrapped.factors == base.factors == {**base.factor_space.default, **factors}
    actions = _actions(env.action_space, seed=3, steps=60)
    _step_all(env, actions[:30])
    copied, spare = COPIES[how](env), COPIES[how](env.unwrapped)
    assert copied.unwrapped.factors == base.factors and spare.factors == base.factors
    assert _simulator(copied) is not _simulator(env) and _simulator(spare) is not _simulator(env)
    expected = _step_all(env, actions[30:])
    got = _step_all(copied, actions[30:])
    for a, b in zip(expected, got):
        np.testing.assert_array_equal(a, b)
    # The copy made at the start of the episode replays it exactly too.
    replay = _step_all(fresh, actions)
    np.testing.assert_array_equal(replay[0][30:], expected[0])
    # Closing either leaves the other working: the spare continues exactly as the original did.
    copied.close()
    env.step(actions[0])
    env.close()
    np.testing.assert_array_equal(_step_all(spare, actions[30:])[0], expected[0])
    fresh.close()
    spare.close()


def test_block_copy_in_contact_continues_bit_identically() -> None:
    """A copy taken while a finger pushes the block (contact points in the solver) continues exactly."""
    env = gym.make("CausalMass-v0", episode_steps=400, max_episode_steps=400, factors={"mass": 0.1})
    base = env.unwrapped
    env.reset(seed=0)
    joints = np.tile([0.0, 1.2, -2.4], 3)
    joints[0:3] = [-0.8, 0.1, -0.5]  # tip beside the block
    beside = base.joint_position_action(joints)
    joints[0] = 0.4  # the tip sweeps through the block at about 2 cm height
    sweep = base.joint_position_action(joints)
    _step_all(env, np.array([beside] * 150 + [sweep] * 40))
    start = base.observation_slices["block_position"]
    copied = pickle.loads(pickle.dumps(env))
    points = pb.getContactPoints(bodyA=base.blocks[0], physicsClientId=base.client)
    assert any(p[2] == base.robot.body for p in points), "a finger must touch the block at the copy"
    expected = _step_all(env, np.array([sweep] * 100))[0]
    got = _step_all(copied, np.array([sweep] * 100))[0]
    np.testing.assert_array_equal(got, expected)
    assert np.abs(expected[-1, start] - expected[0, start]).max() > 0.02, "the block must move"
    env.close()
    copied.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_make_vec_vector_entry_point_gives_a_population(env_id: str) -> None:
    env = gym.make(env_id)
    grid = env.unwrapped.experiment_grid()[:2]
    env.close()
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", factors=grid, workers=1)
    assert isinstance(vec, cc_envs.Population)
    space = vec.factor_space
    assert vec.num_envs == 2 and vec.factors == [{**space.default, **g} for g in grid]
    assert vec.env_kwargs == {}, "the registered kwargs are not repeated as the caller's"
    obs, info = vec.reset(seed=0)
    assert obs.shape == (2, *vec.single_observation_space.shape)
    first = space.names[0]
    assert list(info["factors"][first]) == [g[first] for g in vec.factors]
    vec.close()


def test_make_vec_samples_and_passes_kwargs() -> None:
    vec = gym.make_vec(
        "CausalMass-v0", num_envs=3, vectorization_mode="vector_entry_point", seed=4, frame_skip=2, workers=1
    )
    assert vec.env_kwargs == {"frame_skip": 2} and vec.frame_skip == 2
    assert vec.factors == cc_envs.make_population("CausalMass-v0", num_envs=3, seed=4, workers=1).factors
    assert all(0.1 <= f["mass"] <= 0.5 for f in vec.factors)
    vec.close()
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("CausalMass-v0", num_envs=3, vectorization_mode="vector_entry_point", factors=[{}, {}])


def test_population_refuses_an_env_outside_the_contract() -> None:
    gym.register("PlainPendulumForContract-v0", entry_point="gymnasium.envs.classic_control:PendulumEnv")
    try:
        with pytest.raises(ValueError, match="not a causal env"):
            cc_envs.make_population("PlainPendulumForContract-v0", factors=[{}, {}])
    finally:
        del gym.registry["PlainPendulumForContract-v0"]


def test_cem_settings_validate_and_update() -> None:
    paper = CEMSettings()
    assert (paper.horizon, paper.num_plans, paper.elite_fraction, paper.iterations) == (6, 30, 0.1, 10)
    assert paper.updated(num_plans=5, horizon=None) == CEMSettings(num_plans=5)
    bad_settings = [{"horizon": 0}, {"num_plans": 1}, {"elite_fraction": 1.5}, {"refit": "median"}]
    for bad in [*bad_settings, {"widening": 0.4}]:
        with pytest.raises(ValueError, match=next(iter(bad))):
            CEMSettings(**bad)
    with pytest.raises(ValueError, match="unknown CEM setting"):
        paper.updated(plans=3)
