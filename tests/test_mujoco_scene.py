"""The TriFinger scenes on MuJoCo (``simulator="mujoco"``): the env contract, the physics model
against the pybullet scene, and the batched rollout against stepping each env."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cc_envs  # noqa: F401  (registers the IDs)
import registrations
from cc_envs.manipulation.mujoco_model import ARM_LINKS, LOWER_LINK_IZZ, STAGE_CLEARANCE
from cc_envs.manipulation.mujoco_scene import MujocoScene, block_states
from cc_envs.manipulation.robot import INITIAL_JOINT_POSITIONS, SAFETY_KD
from cc_envs.manipulation.scene import TriFingerScene, scene_class, simulators
from cc_envs.population import make_population
from cc_envs.rollout import run_plans

TRIFINGER_IDS = [
    env_id
    for env_id, row in registrations.ENV_TABLE.items()
    if row["entry_point"] == registrations.TRIFINGER_ENV
]


def _actions(env: gym.Env, seed: int, steps: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.0, 1.0, size=(-(-steps // 5), 9)), 5, axis=0)[:steps].astype(np.float32)


def test_every_trifinger_id_is_covered() -> None:
    assert len(TRIFINGER_IDS) == 8
    assert {"CausalMass-v0", "CausalStackingTower-v0", "CausalTravel-v0"} <= set(TRIFINGER_IDS)


@pytest.mark.parametrize("env_id", TRIFINGER_IDS)
def test_checkers_pass_and_a_copy_mid_episode_continues_bit_identically(env_id: str) -> None:
    env = gym.make(env_id, simulator="mujoco")
    base = env.unwrapped
    assert isinstance(base.scene, MujocoScene) and base.simulator == "mujoco"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checkers' notes on infinite observation bounds
        check_env(base, skip_render_check=True)
        sb3_check_env(base)
    env.reset(seed=3)
    for action in _actions(env, 0, 17):
        env.step(action)
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    actions = _actions(env, 1, 12)
    expected = [env.step(a) for a in actions]
    for other in copies:
        assert other.unwrapped.scene is not base.scene
        for a, (obs, reward, terminated, truncated, info) in zip(actions, expected):
            o, r, te, tr, i = other.step(a)
            assert np.array_equal(o, obs) and r == reward and (te, tr) == (terminated, truncated)
            assert i == info
        other.close()
    env.close()


def test_a_fresh_copy_and_a_fresh_env_run_the_same_episode(closing) -> None:
    actions = _actions(closing(gym.make("CausalMass-v0")), 2, 40)
    runs = []
    for make in (
        lambda: closing(gym.make("CausalTransferMass-v0", simulator="mujoco")),
        lambda: pickle.loads(pickle.dumps(closing(gym.make("CausalTransferMass-v0", simulator="mujoco")))),
    ):
        env = make()
        obs = [env.reset(seed=5)[0]] + [env.step(a)[0] for a in actions]
        runs.append(np.array(obs))
        env.close()
    assert np.array_equal(runs[0], runs[1])


def test_the_simulator_argument_is_checked_and_named(closing) -> None:
    assert simulators()[:2] == ("pybullet", "mujoco")
    assert issubclass(scene_class("mujoco"), TriFingerScene)
    with pytest.raises(ValueError, match=r"unknown simulator 'bullet'.*pybullet.*mujoco"):
        gym.make("CausalMass-v0", simulator="bullet")
    env = closing(gym.make("CausalMass-v0", simulator="mujoco")).unwrapped
    with pytest.raises(AttributeError, match="pybullet scene's; this env runs on 'mujoco'"):
        _ = env.client
    state = closing(gym.make("CausalMass-v0")).unwrapped._get_sim_state()
    with pytest.raises(ValueError, match="'pybullet' state cannot be restored into a 'mujoco' env"):
        env._set_sim_state(state)


def test_kinematics_are_the_pybullet_scenes(closing) -> None:
    """The fingertips of both scenes at the start pose and at random joint positions (same URDF,
    same base height) agree to 1e-9 m."""
    pb_env = closing(gym.make("CausalMass-v0")).unwrapped
    mj_env = closing(gym.make("CausalMass-v0", simulator="mujoco")).unwrapped
    pb_env.reset()
    mj_env.reset()
    s = mj_env.observation_slices["fingertip_positions"]
    start_pb, start_mj = pb_env._observation()[s], mj_env._observation()[s]
    np.testing.assert_allclose(start_mj, start_pb, atol=1e-9)
    scene = mj_env.scene
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(scene.action_low, scene.action_high)
        pb_env.robot.reset_joints(q)
        scene.data.qpos[:9] = q
        np.testing.assert_allclose(
            scene.fingertip_positions(fresh=True), pb_env.robot.fingertip_positions(), atol=1e-9
        )


def test_the_model_departs_from_the_urdf_only_as_documented() -> None:
    env = gym.make("CausalMass-v0", simulator="mujoco").unwrapped
    model = env.scene.model
    # The Edu lower link's izz (0 in the URDF) is the documented one, in the link's inertial frame.
    inertia = model.body("finger_lower_link_0").inertia
    assert LOWER_LINK_IZZ * 0.99 < min(inertia) < LOWER_LINK_IZZ * 1.01
    # The safety damping is joint damping; the PD is the actuators', clamped to the torque limit.
    np.testing.assert_array_equal(model.dof_damping[:9], SAFETY_KD)
    np.testing.assert_array_equal(model.actuator_forcerange[:, 1], 0.36)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], np.tile([10.0, 10.0, 10.0], 3))
    # The pairs pybullet filters are excluded: a finger's links within two joints, bases against
    # other fingers (3 x 7 + 3 x 2 x 4 + ...), and nothing of the stage.
    excluded = {
        frozenset(
            (
                model.body(model.exclude_signature[k] >> 16).name,
                model.body(model.exclude_signature[k] & 0xFFFF).name,
            )
        )
        for k in range(model.nexclude)
    }
    assert frozenset(("finger_upper_link_0", "finger_lower_link_0")) in excluded
    assert frozenset(("finger_lower_link_0", "finger_lower_link_120")) not in excluded
    assert frozenset(("finger_base_link_0", "finger_tip_link_120")) in excluded
    assert frozenset(("finger_base_link_0", "finger_lower_link_0")) not in excluded


def _stage_distance(model: mujoco.MjModel, data: mujoco.MjData, links: list[int], stage: list[int]) -> float:
    """The least distance (m, capped at 5 cm) between any of the ``links`` geoms and the ``stage``."""
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(model, data, a, b, 0.05, fromto) for a in links for b in stage)


def test_the_arm_links_cannot_reach_the_stage_and_the_lower_links_can() -> None:
    """The rule behind :data:`ARM_LINKS`: over 1500 joint positions drawn within the joint ranges,
    the upper and middle links stay more than :data:`STAGE_CLEARANCE` from the table and every wall
    segment, while the lower links touch both (so the sample covers the reachable stage); the
    arm links' geoms indeed skip the stage and still meet the blocks and the other fingers."""
    env = gym.make("CausalMass-v0", simulator="mujoco").unwrapped
    model = env.scene.model
    data = mujoco.MjData(model)
    colliding = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    body = [model.body(model.geom_bodyid[g]).name for g in colliding]
    stage = [g for g, b in zip(colliding, body) if b == "world"]
    arm = [g for g, b in zip(colliding, body) if b.startswith(tuple(f"finger_{k}_link_" for k in ARM_LINKS))]
    lower = [g for g, b in zip(colliding, body) if b.startswith("finger_lower_link_")]
    assert len(arm) == 6 and len(lower) == 3 and len(stage) == 25
    rng = np.random.default_rng(0)
    low, high = model.jnt_range[:9, 0], model.jnt_range[:9, 1]
    arm_gap, table_gap, wall_gap = np.inf, np.inf, np.inf
    for _ in range(1500):
        data.qpos[:9] = rng.uniform(low, high)
        mujoco.mj_kinematics(model, data)
        arm_gap = min(arm_gap, _stage_distance(model, data, arm, stage))
        table_gap = min(table_gap, _stage_distance(model, data, lower, stage[:1]))
        wall_gap = min(wall_gap, _stage_distance(model, data, lower, stage[1:]))
    assert arm_gap > STAGE_CLEARANCE, arm_gap
    assert table_gap < 0 and wall_gap < 0  # the lower links reach into both
    # The filter itself: no arm geom meets the stage's bits; each meets blocks and lower links.
    def meets(a: int, b: int) -> bool:
        contype, conaffinity = model.geom_contype, model.geom_conaffinity
        return bool(contype[a] & conaffinity[b] or contype[b] & conaffinity[a])

    block = model.geom("block_0").id
    for g in arm:
        assert not any(meets(g, s) for s in stage)
        assert meets(g, block) and all(meets(g, k) for k in lower) and all(meets(g, k) for k in arm)
    env.close()


def test_contacts_slide_with_pybullets_products_of_frictions() -> None:
    """Block on table: 0.5 x the block's friction; block on fingertip: the fingertip friction
    times the block's; fingertip on table: 0.5 x the fingertip friction."""
    env = gym.make(
        "CausalMass-v0", simulator="mujoco", fingertip_friction=0.8, fixed_factors={"friction": 0.6}
    ).unwrapped
    env.reset()
    model, data = env.scene.model, env.scene.data
    seen: dict[frozenset[str], set[float]] = {}
    rng = np.random.default_rng(0)
    for _ in range(12):
        env.reset()
        action = rng.uniform(-1.0, 1.0, 9)
        for _ in range(250):
            env.step(action)
            for c in data.contact[: data.ncon]:
                names = frozenset(
                    model.body(model.geom_bodyid[g]).name
                    if model.body(model.geom_bodyid[g]).name != "world"
                    else model.geom(g).name
                    for g in (c.geom1, c.geom2)
                )
                seen.setdefault(names, set()).add(round(float(c.friction[0]), 12))
    assert seen[frozenset(("table", "block_0"))] == {0.3}
    tips = [k for k in seen if "block_0" in k and any(n.startswith("finger_lower") for n in k)]
    assert tips, "no fingertip touched the block"
    assert all(seen[k] == {0.48} for k in tips)
    on_table = [k for k in seen if "table" in k and any(n.startswith("finger_lower") for n in k)]
    assert on_table, "no fingertip touched the table"
    assert all(seen[k] == {0.4} for k in on_table)


def test_mass_and_inertia_follow_the_factor() -> None:
    env = gym.make("CausalMass-v0", simulator="mujoco").unwrapped
    body = env.scene.model.body("block_0")
    env.set_factors(mass=0.4)
    size = env.block_properties["size"]
    assert body.mass[0] == 0.4
    np.testing.assert_allclose(body.inertia, 0.4 * size**2 / 6.0)
    # The constants MuJoCo derives from masses follow too (mj_setConst), not the compiled 1 kg.
    assert env.scene.model.body_subtreemass[body.id] == pytest.approx(0.4)
    env.close()


def test_a_pushed_sphere_travels_as_on_pybullet_at_each_mass() -> None:
    """The same random pushes of a light and a heavy sphere: the light one rolls further on both
    simulators, each about as far as on pybullet (with the contact constants of a 1 kg block, both
    masses moved the same 3 cm on MuJoCo)."""
    factors = [{"mass": mass, "size": 0.06, "shape": "sphere"} for mass in (0.1, 0.5)]
    plans = np.random.default_rng(0).uniform(-1.0, 1.0, size=(12, 6, 9))
    travel = {}
    for simulator in ("pybullet", "mujoco"):
        population = make_population("CausalShapeSizeMass-v0", factors=factors, simulator=simulator)
        try:
            x = population.rollout(plans, 33).features("block_position")
        finally:
            population.close()
        travel[simulator] = np.linalg.norm(x[:, :, -1, :2] - x[:, :, 0, :2], axis=-1).mean(axis=0)
    light, heavy = travel["mujoco"]
    assert light > 1.5 * heavy
    np.testing.assert_allclose(travel["mujoco"], travel["pybullet"], rtol=0.4)


def test_block_states_match_mujocos_frames() -> None:
    """Positions, xyzw quaternions and world-frame angular velocities from qpos/qvel."""
    env = gym.make("CausalTransferMass-v0", simulator="mujoco").unwrapped
    env.reset(seed=0)
    scene = env.scene
    for action in _actions(env, 0, 60):
        env.step(action)
    data, model = scene.data, scene.model
    scene.data.qvel[9:15] = [0.1, -0.2, 0.3, 1.0, -2.0, 0.5]
    mujoco.mj_forward(model, data)
    position, quaternion, linear, angular = scene.block_state(0)
    body = model.body("block_0").id
    np.testing.assert_allclose(position, data.xpos[body])
    w, x, y, z = data.xquat[body]
    np.testing.assert_allclose(quaternion, (x, y, z, w))
    velocity = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body, velocity, 0)
    np.testing.assert_allclose(angular, velocity[:3], atol=1e-12)
    np.testing.assert_allclose(linear, [0.1, -0.2, 0.3])
    batch = block_states(np.tile(data.qpos[9:16], (4, 1)), np.tile(data.qvel[9:15], (4, 1)))
    assert np.array_equal(batch[2], np.concatenate([position, quaternion, linear, angular]))


def test_the_hold_action_holds_the_start_pose() -> None:
    env = gym.make("CausalMass-v0", simulator="mujoco").unwrapped
    env.reset()
    hold = env.rest_action()
    for _ in range(150):
        obs = env.step(hold)[0]
    np.testing.assert_allclose(
        obs[env.observation_slices["joint_positions"]], INITIAL_JOINT_POSITIONS, atol=1e-6
    )


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("CausalShapeSizeMass-v0", {}),
        ("CausalStackingTower-v0", {}),
        ("CausalTransferMass-v0", {"normalize_observations": True}),
        ("CausalMass-v0", {"action_mode": "joint_torques", "frame_skip": 3}),
    ],
)
def test_the_batched_rollout_is_stepping_each_env(env_id: str, kwargs: dict) -> None:
    """Population.rollout through mujoco.rollout gives the bits of stepping every env."""
    population = make_population(env_id, num_envs=4, seed=0, simulator="mujoco", **kwargs)
    assert population.engine.backend == "batched"
    plans = np.random.default_rng(1).uniform(-1.0, 1.0, (3, 4, 9))
    fast = population.rollout(plans, action_repeat=7).observations
    envs = [e.unwrapped for e in population.vector_env.envs]
    slow = np.stack([run_plans(env, plans, 7) for env in envs], axis=1)
    assert fast.shape == slow.shape == (3, 4, 28, envs[0].observation_space.shape[0])
    assert np.array_equal(fast, slow)
    population.close()


def test_the_batched_rollout_is_the_same_for_any_thread_count() -> None:
    plans = np.random.default_rng(2).uniform(-1.0, 1.0, (4, 3, 9))
    results = []
    for workers in (1, 2, 3):
        population = make_population(
            "CausalSizeMass-v0", num_envs=5, seed=1, simulator="mujoco", workers=workers
        )
        results.append(population.rollout(plans, action_repeat=10).observations)
        population.close()
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[0], results[2])


def test_goals_that_move_are_batched_too() -> None:
    """Travel's and Lifting's goals move with time: the batched rollout follows them, to the bit."""
    for env_id in ("CausalTravel-v0", "CausalLifting-v0"):
        population = make_population(env_id, num_envs=3, seed=0, simulator="mujoco", goal_seed=4)
        plans = np.random.default_rng(3).uniform(-1.0, 1.0, (2, 3, 9))
        fast = population.rollout(plans, action_repeat=20).observations
        envs = [e.unwrapped for e in population.vector_env.envs]
        slow = np.stack([run_plans(env, plans, 20) for env in envs], axis=1)
        goal = envs[0].observation_slices["goal_position"]
        assert not np.array_equal(slow[0, 0, 0, goal], slow[0, 0, -1, goal]), "the goal moved"
        assert np.array_equal(fast, slow)
        population.close()


def test_render_gives_a_frame_of_the_arena() -> None:
    env = gym.make(
        "CausalTransferMass-v0",
        simulator="mujoco",
        render_mode="rgb_array",
        render_width=64,
        render_height=48,
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # a scene, not a blank image
    env.close()


# -- trees and the command line ---------------------------------------------------------------
@pytest.fixture(scope="module")
def mujoco_mass_tree():
    from cc_agents import discover

    population = make_population("CausalMass-v0", simulator="mujoco")
    try:
        yield discover(population, levels=1, seed=0, progress=False)
    finally:
        population.close()


@pytest.mark.slow
def test_mass_splits_light_from_heavy_on_mujoco(mujoco_mass_tree) -> None:
    tree = mujoco_mass_tree
    masses = [f["mass"] for f in tree.factors]
    bits = tree.codes[:, 0]
    light, heavy = bits[np.argmin(masses)], bits[np.argmax(masses)]
    assert light != heavy
    # One threshold: every env lighter than the lightest of the heavy side is on the light side.
    order = np.argsort(masses)
    assert np.all(np.diff(bits[order] == heavy) >= 0)


@pytest.mark.slow
def test_a_tree_records_its_simulator_and_refuses_the_other(mujoco_mass_tree, tmp_path, closing) -> None:
    from cc_agents import CausalCode, ExperimentTree
    from cc_agents.inference import infer

    tree = ExperimentTree.load(mujoco_mass_tree.save(tmp_path / "tree.json"))
    assert tree.simulator == "mujoco" and tree.to_dict()["simulator"] == "mujoco"
    same = closing(gym.make("CausalMass-v0", simulator="mujoco", factors={"mass": 0.45}))
    assert infer(same, tree).tolist() == [tree.codes[4, 0]]
    other = closing(gym.make("CausalMass-v0", factors={"mass": 0.45}))
    with pytest.raises(ValueError, match="discovered on 'mujoco', this env runs on 'pybullet'"):
        infer(other, tree)
    with pytest.raises(ValueError, match="CausalCode: the tree was discovered on 'mujoco'"):
        CausalCode(closing(gym.make("CausalTransferMass-v0")), tree)
    # A tree written before the simulator was recorded (version 2) is pybullet's.
    old = {k: v for k, v in tree.to_dict().items() if k != "simulator"}
    old["version"], old["env_kwargs"] = 2, {}
    assert ExperimentTree.from_dict(old).simulator == "pybullet"
    walker = {**old, "env_id": "CausalHopper-v0"}
    assert ExperimentTree.from_dict(walker).simulator is None


def test_the_command_line_takes_the_simulator(tmp_path, capsys) -> None:
    from cc_agents import ExperimentTree
    from cc_agents.cli import main

    out = tmp_path / "run"
    args = ["discover", "--simulator", "mujoco", "--out", str(out), "--iterations", "1", "--plans", "4"]
    assert main([*args, "--no-video", "--quiet"]) == 0
    assert ExperimentTree.load(out / "tree.json").simulator == "mujoco"
    with pytest.raises(SystemExit) as exit_info:
        main(["discover", "--env", "CausalHopper-v0", "--simulator", "mujoco", "--out", str(tmp_path / "h")])
    assert exit_info.value.code == 2
    assert "CausalHopper-v0 runs on one simulator only" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "transfer",
                "--simulator",
                "mujoco",
                "--env-kwargs",
                '{"simulator": "pybullet"}',
                "--out",
                str(tmp_path / "t"),
            ]
        )
    assert exit_info.value.code == 2
    assert "--simulator mujoco and --env-kwargs simulator='pybullet' disagree" in capsys.readouterr().err


def test_make_vec_builds_a_mujoco_population() -> None:
    population = gym.make_vec(
        "CausalMass-v0",
        vectorization_mode="vector_entry_point",
        simulator="mujoco",
        factors=[{"mass": 0.1}, {"mass": 0.5}],
    )
    assert population.engine.backend == "batched"
    assert all(env.unwrapped.simulator == "mujoco" for env in population.vector_env.envs)
    population.close()


def test_curious_runs_downstream_on_mujoco_and_records_it(tmp_path, capsys) -> None:
    """The downstream task and Curious's tree on MuJoCo, through the command line; a tree of the
    other simulator is refused."""
    import json

    from cc_agents import ExperimentTree, discover
    from cc_agents.cli import main
    from cc_envs.manipulation.downstream_tasks import FINGERTIP_FRICTION

    trees = {}
    for simulator in ("mujoco", "pybullet"):
        kwargs = {"simulator": simulator, "fingertip_friction": FINGERTIP_FRICTION}
        factors = None if simulator == "mujoco" else [{"mass": 0.1}, {"mass": 0.5}]
        mass = make_population("CausalMass-v0", factors=factors, workers=1, **kwargs)
        tree = discover(mass, levels=1, seed=0, progress=False, num_plans=8, iterations=2)
        trees[simulator] = tree.save(tmp_path / f"{simulator}.json")
        mass.close()
    assert ExperimentTree.load(trees["mujoco"]).root.is_split
    out = tmp_path / "run"
    args = "downstream --task lifting --planner curious --simulator mujoco --plans 3 --iterations 1"
    args_list = [*args.split(), "--no-video", "--quiet"]
    assert main([*args_list, "--tree", str(trees["mujoco"]), "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["simulator"] == "mujoco" and not result["discovery"]["discovered"]
    assert result["timesteps"] == 3 * 5 * 198
    with pytest.raises(SystemExit):  # a pybullet tree for a MuJoCo task
        main([*args_list, "--tree", str(trees["pybullet"]), "--out", str(tmp_path / "other")])
    assert "on 'mujoco' (the physics of CausalLifting-v0); this tree comes from" in capsys.readouterr().err


def test_the_rollout_is_the_same_on_an_executor_of_threads_or_processes() -> None:
    """Each task rolls its share out through mujoco.rollout in its worker: the same bits as the
    batched path in this process, for a thread pool and a process pool."""
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

    plans = np.random.default_rng(5).uniform(-1.0, 1.0, (4, 3, 9))
    factors = [{"mass": 0.1, "size": 0.05}, {"mass": 0.5, "size": 0.1}, {"mass": 0.3, "size": 0.07}]
    population = make_population("CausalSizeMass-v0", factors=factors, simulator="mujoco")
    reference = population.rollout(plans, action_repeat=6).observations
    population.close()
    with ThreadPoolExecutor(2) as threads, ProcessPoolExecutor(2) as processes:
        for executor in (threads, processes):
            population = make_population(
                "CausalSizeMass-v0", factors=factors, simulator="mujoco", executor=executor, workers=2
            )
            assert population.engine.backend == "executor"
            assert np.array_equal(population.rollout(plans, action_repeat=6).observations, reference)
            population.close()


@pytest.mark.slow
def test_a_causal_transfer_run_on_mujoco(tmp_path, capsys) -> None:
    """``transfer --simulator mujoco`` with a MuJoCo tree: the task on MuJoCo, coded by the tree, PPO
    on it; a run shorter than an episode says so instead of a training return."""
    import json

    from cc_agents import discover
    from cc_agents.cli import main
    from cc_agents.context import factor_key
    from cc_agents.transfer import get_setup

    setup = get_setup("transfer_mass")
    mass = make_population(setup.experiment_env_id, factors=list(setup.train), simulator="mujoco")
    tree = discover(mass, levels=1, seed=0, progress=False, num_plans=4, iterations=1)
    mass.close()
    tree_path = tree.save(tmp_path / "tree.json")
    out = tmp_path / "run"
    args = "transfer --env transfer_mass --agent causal --simulator mujoco --timesteps 128 --eval-freq 128"
    ppo = ["--ppo", "n_envs=1", "--ppo", "n_steps=64", "--ppo", "n_minibatches=2", "--ppo", "n_epochs=1"]
    flags = ["--eval-episodes", "1", "--no-video", "--quiet", "--tree", str(tree_path), "--out", str(out)]
    assert main([*args.split(), *ppo, *flags]) == 0
    assert "training return (last 20 episodes) none (no training episode finished)" in capsys.readouterr().out
    assert json.loads((out / "config.json").read_text())["env_kwargs"] == {"simulator": "mujoco"}
    result = json.loads((out / "result.json").read_text())
    assert result["timesteps"] == 128 and set(result["zero_shot"]) == {"unseen_mass"}
    # The training masses are coded as the MuJoCo tree split them.
    expected = {factor_key(f): tree.codes[i].tolist() for i, f in enumerate(setup.train)}
    assert result["codes"]["train"] == expected
