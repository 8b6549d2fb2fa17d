"""MuJoCo locomotion envs: checkers, consistent mass scaling, the batched fast path, bad input."""

from __future__ import annotations

import re

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs  # noqa: F401  (registers the IDs)
from cc_envs import make_population
from cc_envs.locomotion import MASS_GRID
from cc_envs.rollout import run_plans

WALKER_IDS = ["CausalHopper-v0", "CausalHalfCheetah-v0", "CausalWalker2d-v0", "CausalAnt-v0"]
DMC_IDS = ["CausalDMCCheetah-v0", "CausalDMCHopper-v0", "CausalDMCWalker-v0"]
DERIVED = ["body_subtreemass", "body_invweight0", "dof_invweight0", "dof_M0", "actuator_acc0"]


@pytest.mark.parametrize("env_id", WALKER_IDS + DMC_IDS)
def test_checkers_pass(env_id: str) -> None:
    env = gym.make(env_id, factors={"mass_scale": 1.3})
    check_env(env.unwrapped)
    sb3_check_env(gym.make(env_id))
    env.close()


@pytest.mark.parametrize("env_id", WALKER_IDS + DMC_IDS[:1])
def test_rgb_array_frames(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 1.0  # a scene, not a blank image
    env.close()


def _scaled_xml_model(path: str, default: mujoco.MjModel, k: float, via_xml_text: bool) -> mujoco.MjModel:
    """The model compiled from the env's XML with every body's inertial written explicitly, k x."""
    # settotalmass would rescale the explicit masses back (HalfCheetah sets it).
    text = re.sub(r'\s*settotalmass="[^"]*"', "", open(path).read())
    spec = mujoco.MjSpec.from_string(text)
    for i, body in enumerate(spec.bodies):
        if i == 0:
            continue  # the world
        body.mass = k * default.body_mass[i]
        body.inertia = k * default.body_inertia[i]
        body.ipos, body.iquat = default.body_ipos[i], default.body_iquat[i]
        body.explicitinertial = True
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    if via_xml_text:
        return mujoco.MjModel.from_xml_string(spec.to_xml())
    return spec.compile()


@pytest.mark.parametrize("env_id", WALKER_IDS)
def test_mass_scaling_matches_a_model_compiled_with_scaled_inertials(env_id: str) -> None:
    default = gym.make(env_id).unwrapped
    for k in (0.5, 1.37, 1.5):
        env = gym.make(env_id, factors={"mass_scale": k}).unwrapped
        assert env.total_mass == pytest.approx(k * default.total_mass, rel=1e-12)
        np.testing.assert_allclose(env.model.body_inertia, k * default.model.body_inertia, rtol=1e-12)
        exact = _scaled_xml_model(env.fullpath, default.model, k, via_xml_text=False)
        printed = _scaled_xml_model(env.fullpath, default.model, k, via_xml_text=True)
        for field in ["body_mass", "body_inertia"] + DERIVED:
            ours = getattr(env.model, field)
            np.testing.assert_allclose(ours, getattr(exact, field), rtol=1e-10, err_msg=field)
            # The XML text prints 6 significant digits.
            np.testing.assert_allclose(ours, getattr(printed, field), rtol=2e-5, err_msg=field)
        # The derived fields really changed with the mass (they are not the default's).
        assert not np.allclose(env.model.dof_invweight0, default.model.dof_invweight0)


def test_set_factors_rescales_from_the_default_not_cumulatively() -> None:
    env = gym.make("CausalHopper-v0").unwrapped
    m0, i0 = env.model.body_mass.copy(), env.model.body_inertia.copy()
    env.set_factors(mass_scale=1.5)
    env.set_factors(mass_scale=0.5)
    np.testing.assert_allclose(env.model.body_mass, 0.5 * m0, rtol=1e-14)
    env.reset(options={"factors": {"mass_scale": 1.0}})
    np.testing.assert_allclose(env.model.body_inertia, i0, rtol=1e-14)
    assert env.factors == {"mass_scale": 1.0}


def test_dmc_mass_scaling_is_consistent() -> None:
    default = gym.make("CausalDMCWalker-v0").unwrapped
    env = gym.make("CausalDMCWalker-v0", factors={"mass_scale": 0.6}).unwrapped
    assert env.total_mass == pytest.approx(0.6 * default.total_mass, rel=1e-12)
    np.testing.assert_allclose(env.physics.model.body_inertia, 0.6 * default.model.body_inertia, rtol=1e-12)
    # dm_control's own Physics sees the scaled model (mj_setConst ran on the same MjModel).
    np.testing.assert_allclose(env.physics.model.body_subtreemass[1], 0.6 * default.model.body_subtreemass[1])


@pytest.mark.parametrize("env_id", WALKER_IDS)
def test_observations_match_the_state_formula(env_id: str) -> None:
    env = gym.make(env_id, factors={"mass_scale": 0.8})
    u = env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs = env.step(rng.uniform(-1, 1, env.action_space.shape))[0]
        np.testing.assert_array_equal(obs, u.observations_from_qpos_qvel(u.data.qpos, u.data.qvel))
    assert set(u.default_curiosity_features) == {"qpos", "qvel"}
    sizes = {name: s.stop - s.start for name, s in u.observation_slices.items()}
    assert sizes["qpos"] + sizes["qvel"] == obs.shape[0]


@pytest.mark.parametrize("env_id", WALKER_IDS)
def test_batched_rollout_equals_stepping_each_env(env_id: str) -> None:
    factors = [{"mass_scale": k} for k in (0.5, 0.9, 1.5)]
    pop = make_population(env_id, factors=factors, workers=2)
    act_dim = pop.single_action_space.shape[0]
    plans = np.random.default_rng(1).uniform(-1, 1, size=(3, 4, act_dim))
    fast = pop.rollout(plans, action_repeat=3)
    assert fast.observations.shape == (3, 3, 12, pop.single_observation_space.shape[0])
    for i, f in enumerate(factors):
        env = gym.make(env_id, factors=f).unwrapped
        np.testing.assert_array_equal(fast.observations[:, i], run_plans(env, plans, 3))
    # The bodies differ: the same plan moves light and heavy bodies differently.
    assert np.abs(fast.observations[:, 0] - fast.observations[:, 2]).max() > 0.05
    pop.close()


def test_ant_with_contact_forces_falls_back_to_the_generic_path() -> None:
    factors = [{"mass_scale": 0.6}, {"mass_scale": 1.4}]
    pop = make_population("CausalAnt-v0", factors=factors, workers=1, include_cfrc_ext_in_observation=True)
    plans = np.random.default_rng(2).uniform(-1, 1, size=(2, 2, 8))
    obs = pop.rollout(plans, action_repeat=2).observations
    assert obs.shape == (2, 2, 4, 105)
    env = gym.make("CausalAnt-v0", factors=factors[1], include_cfrc_ext_in_observation=True).unwrapped
    np.testing.assert_array_equal(obs[:, 1], run_plans(env, plans, 2))
    assert "cfrc_ext" in pop.default_curiosity_features
    pop.close()


def test_default_population_and_experiment_defaults() -> None:
    pop = make_population("CausalHopper-v0")
    assert [f["mass_scale"] for f in pop.factors] == list(MASS_GRID)
    assert MASS_GRID[0] == 0.5 and MASS_GRID[-1] == 1.5 and len(MASS_GRID) == 10
    assert pop.experiment_defaults.horizon == 10 and pop.experiment_defaults.action_repeat == 5
    assert pop.experiment_defaults.num_plans == 10 and pop.experiment_defaults.iterations == 1
    pop.close()


def test_experiment_start_is_common_and_rl_options_pass_through() -> None:
    light = gym.make("CausalHopper-v0", factors={"mass_scale": 0.5})
    heavy = gym.make("CausalHopper-v0", factors={"mass_scale": 1.5})
    np.testing.assert_array_equal(light.reset(seed=1)[0], heavy.reset(seed=2)[0])
    noisy = gym.make("CausalHopper-v0", reset_noise_scale=5e-3)
    assert not np.array_equal(noisy.reset(seed=1)[0], noisy.reset(seed=2)[0])
    np.testing.assert_array_equal(noisy.reset(seed=3)[0], noisy.reset(seed=3)[0])
    # Early termination is off for experiments and on when asked for.
    for terminate, expect in ((False, False), (True, True)):
        env = gym.make("CausalHopper-v0", terminate_when_unhealthy=terminate)
        env.reset(seed=0)
        ended = False
        for _ in range(300):
            ended = env.step(np.array([1.0, -1.0, 1.0]))[2]
            if ended:
                break
        assert ended is expect


def test_dmc_start_state_is_seeded_and_common() -> None:
    a = gym.make("CausalDMCHopper-v0", factors={"mass_scale": 0.5})
    b = gym.make("CausalDMCHopper-v0", factors={"mass_scale": 1.5})
    first = a.reset(seed=4)[0]
    np.testing.assert_array_equal(first, a.reset()[0])  # same start pose on every reset
    np.testing.assert_array_equal(first, b.reset(seed=4)[0])  # and in every env
    assert not np.array_equal(first, a.reset(seed=5)[0])
    rl = gym.make("CausalDMCHopper-v0", random_start=True)
    assert not np.array_equal(rl.reset(seed=4)[0], rl.reset()[0])


@pytest.mark.parametrize("env_id", ["CausalHopper-v0", "CausalDMCCheetah-v0"])
def test_bad_input_is_refused(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    act_dim = env.action_space.shape[0]
    with pytest.raises(ValueError, match="mass_scale"):
        env.unwrapped.set_factors(mass_scale=0.3)
    with pytest.raises(ValueError, match="mass_scale"):
        gym.make(env_id, factors={"mass_scale": float("nan")})
    with pytest.raises(ValueError, match="friction"):
        env.unwrapped.set_factors(friction=1.0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(act_dim, np.nan))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(act_dim + 1))
    with pytest.raises(ValueError, match="reset option"):
        env.reset(options={"mass": 1.0})
    assert env.unwrapped.factors == {"mass_scale": 1.0}


@pytest.mark.parametrize("env_id", WALKER_IDS)
def test_discovery_splits_light_from_heavy_with_the_paper_code_settings(env_id: str) -> None:
    from cc_agents import discover, factor_alignment

    pop = make_population(env_id)
    tree = discover(pop, seed=0, progress=False)
    assert tree.settings["num_plans"] == 10 and tree.settings["iterations"] == 1
    assert tree.settings["horizon"] == pop.experiment_defaults.horizon
    alignment = factor_alignment(tree.root.bits, tree.factors)["mass_scale"]
    assert alignment >= 0.9
    pop.close()


@pytest.mark.slow
def test_discover_cli_on_a_walker_writes_videos_of_the_lightest_and_heaviest(tmp_path) -> None:
    import imageio.v3 as iio

    from cc_agents.cli import main

    out = tmp_path / "hopper"
    assert main(["discover", "--env", "CausalHopper-v0", "--seed", "1", "--out", str(out), "--quiet"]) == 0
    report = __import__("json").loads((out / "report.json").read_text())
    assert report["nodes"][0]["isolates"] == "mass_scale"
    frames = [iio.imread(out / f"behaviour_root_bit{b}.gif") for b in (0, 1)]
    assert all(f.shape[0] == 51 and f.shape[1:] == (240, 320, 3) for f in frames)
    # Different bodies do different things: the last frames differ.
    assert np.abs(frames[0][-1].astype(int) - frames[1][-1].astype(int)).mean() > 1.0


def test_behaviour_videos_film_the_extremes_of_a_one_factor_split() -> None:
    from cc_agents.discovery import ExperimentNode
    from cc_agents.report import _behaviour_members

    factors = [{"mass_scale": k} for k in (1.4, 0.5, 1.5, 0.7, 0.6)]
    node = ExperimentNode(path="", env_indices=[0, 1, 2, 3, 4], bits=np.array([0, 1, 0, 1, 1]))
    assert _behaviour_members(node, factors) == [2, 1]  # heaviest of the heavy side, lightest of the light
    blocks = [{"mass": 0.1, "size": 0.05}, {"mass": 0.5, "size": 0.1}]
    two = ExperimentNode(path="", env_indices=[0, 1], bits=np.array([1, 0]))
    assert _behaviour_members(two, blocks) == [1, 0]  # several factors: the first member of each side
