"""The scripted tower controller of cc_agents.controllers.stacking on the real simulation, and the
experiments scripts that run the controllers (their command lines)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cc_agents.controllers import PICKS, TowerRig, choose_block, root_side
from cc_agents.controllers.rig import PHYSICS_DT
from cc_agents.controllers.stacking import ENV_ID as TOWER_ID
from cc_envs.manipulation import stacking_task as st

_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rig():
    rig = TowerRig()
    yield rig
    rig.close()


FACTORS = {"block0_mass": 0.08, "block1_mass": 0.55}


@pytest.mark.slow
def test_the_light_block_goes_on_the_heavy_one_and_the_heavy_one_does_not_rise(rig):
    rig.reset_tower(FACTORS, seed=1001)
    assert rig.outcome()[0] is False and rig.outcome()[1] > st.TOP_TOLERANCE  # apart at the start
    assert (rig.steps, rig.planned, rig.runs) == (0, 0, 0)
    start = rig.block_positions()
    ok, distance = rig.stack(0, tries=6)
    assert ok and distance < st.TOP_TOLERANCE
    assert rig.outcome() == (ok, distance)
    blocks = rig.block_positions()
    assert blocks.shape == (2, 3) and blocks[0][2] > blocks[1][2] + 0.05
    np.testing.assert_allclose(blocks[1], start[1], atol=st.BASE_TOLERANCE)  # the base stayed put
    np.testing.assert_allclose(blocks[0][:2], blocks[1][:2], atol=st.TOP_TOLERANCE + st.BASE_TOLERANCE)
    # The robot's time is the executed run only; the pinches thrown away count apart.
    # close 240 steps, hold 50 + 960, let go 350, wait 250: 1850 steps of 4 ms.
    assert rig.steps * PHYSICS_DT == pytest.approx(7.4)
    assert 1 <= rig.runs <= 6 and (rig.planned == 0) == (rig.runs == 1)
    rig.reset_tower(FACTORS, seed=1001)
    assert not rig.probe(1), "0.55 kg is above what the fingers lift"
    np.testing.assert_allclose(rig.scene.read_joints()[0], rig.q0, atol=0.02)
    assert rig.probe(0)


def test_pinches_are_ranked_assignments_of_three_fingers_to_faces(rig):
    rig.reset_tower(FACTORS, seed=1001)
    pinches = rig.pinches(0)
    assert len(pinches) == 24  # 3 guards x 4 guard faces x 2 orders of the pinching pair
    position = rig.block_positions()[0]
    for contact, world, squeeze, other in pinches:
        assert squeeze.count(False) == 1  # one guard, two pinching fingers
        pinching = [i for i in range(3) if squeeze[i]]
        np.testing.assert_allclose(world[pinching[0]], -world[pinching[1]], atol=1e-9)  # opposite faces
        np.testing.assert_allclose(np.linalg.norm(world, axis=1), 1.0)
        np.testing.assert_allclose(contact[:, 2], 0.5 * st.CUBE_SIZE)
        np.testing.assert_allclose(other, rig.block_positions()[1])
        np.testing.assert_allclose(
            np.linalg.norm(contact[:, :2] - position[:2], axis=1), 0.5 * st.CUBE_SIZE + 0.0105
        )
    with pytest.raises(ValueError, match="tries"):
        rig.stack(0, tries=0)


def test_picks_follow_their_rule(rig):
    rng = np.random.default_rng(0)
    assert choose_block(rig, "light", FACTORS, rng, None) == 0
    assert choose_block(rig, "heavy", FACTORS, rng, None) == 1
    picks = {choose_block(rig, "random", FACTORS, np.random.default_rng(s), None) for s in range(8)}
    assert picks == {0, 1}
    assert set(PICKS) == {"light", "heavy", "code", "random", "probe"}
    with pytest.raises(ValueError, match="tree"):
        choose_block(rig, "code", FACTORS, rng, None)
    with pytest.raises(ValueError, match="pick"):
        choose_block(rig, "heaviest", FACTORS, rng, None)


def test_the_code_pick_codes_a_twin_on_the_rig_s_simulator():
    """A tree discovered on MuJoCo picks on a MuJoCo rig (its twin env on MuJoCo too); a pybullet
    rig refuses it, naming both simulators."""
    import gymnasium as gym

    from cc_agents import discover, infer
    from cc_envs import make_population

    pairs = [{"block0_mass": 0.1, "block1_mass": 0.5}, {"block0_mass": 0.5, "block1_mass": 0.1}] * 2
    population = make_population(TOWER_ID, factors=pairs, simulator="mujoco", workers=1)
    try:
        tree = discover(population, levels=1, seed=0, num_plans=4, iterations=1, progress=False)
    finally:
        population.close()
    mujoco_rig = TowerRig(simulator="mujoco")
    try:
        picked = choose_block(mujoco_rig, "code", FACTORS, np.random.default_rng(0), tree)
    finally:
        mujoco_rig.close()
    twin = gym.make(TOWER_ID, factors=FACTORS, simulator="mujoco")
    try:
        assert picked == 1 - root_side(tree)[int(infer(twin, tree)[0])]
    finally:
        twin.close()
    pybullet_rig = TowerRig()
    try:
        with pytest.raises(ValueError, match="discovered on 'mujoco', this env runs on 'pybullet'"):
            choose_block(pybullet_rig, "code", FACTORS, np.random.default_rng(0), tree)
    finally:
        pybullet_rig.close()


def test_root_side_reads_the_majority_of_the_training_pairs():
    factors = [
        {"block0_mass": 0.1, "block1_mass": 0.5},  # heavier: 1
        {"block0_mass": 0.2, "block1_mass": 0.6},  # 1
        {"block0_mass": 0.5, "block1_mass": 0.1},  # 0
        {"block0_mass": 0.6, "block1_mass": 0.2},  # 0
        {"block0_mass": 0.7, "block1_mass": 0.3},  # 0
    ]
    tree = SimpleNamespace(factors=factors, root=SimpleNamespace(bits=np.array([1, 1, 0, 0, 1])))
    assert root_side(tree) == {0: 0, 1: 1}  # bit 1: two of three pairs have block 1 heavier


def test_a_tower_rig_takes_only_the_tower_s_blocks():
    with pytest.raises(ValueError, match="cubes"):
        TowerRig("cube", 0.05, st.FINGERTIP_FRICTION)


def _script(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=_ROOT, capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.parametrize(
    "script, words",
    [
        ("experiments/robot_limits.py", "--quick"),
        ("experiments/stacking_controller.py", "--tabulate"),
    ],
)
def test_the_controller_scripts_run_their_command_line(script, words):
    done = _script(script, "--help")
    assert done.returncode == 0, done.stderr
    assert words in done.stdout


def test_the_stacking_script_needs_a_tree_for_the_code_pick():
    done = _script("experiments/stacking_controller.py", "--pick", "code", "--episodes", "1")
    assert done.returncode == 2 and "--pick code needs --tree" in done.stderr
