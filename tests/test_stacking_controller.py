"""The scripted tower controller of experiments/stacking_controller.py on the real simulation."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from cc_envs.manipulation import stacking_task as st

_EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture(scope="module")
def controller():
    sys.path.insert(0, str(_EXPERIMENTS))  # it imports robot_limits from beside it
    spec = importlib.util.spec_from_file_location(
        "stacking_controller", _EXPERIMENTS / "stacking_controller.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)
        sys.modules.pop("robot_limits", None)
        sys.modules.pop("campaign_stats", None)
        sys.path.remove(str(_EXPERIMENTS))


@pytest.fixture(scope="module")
def rig(controller):
    rig = controller.TowerRig("cube", st.CUBE_SIZE, st.FINGERTIP_FRICTION)
    yield rig
    rig.close()


FACTORS = {"block0_mass": 0.08, "block1_mass": 0.55}


def test_the_light_block_goes_on_the_heavy_one_and_the_heavy_one_does_not_rise(controller, rig):
    rig.reset_tower(FACTORS, seed=1001)
    ok, distance = rig.stack(0, tries=6)
    assert ok and distance < st.TOP_TOLERANCE
    state = rig.env.unwrapped._scene_state()
    assert st.tower_stands(state) and state.block_positions[0][2] > state.block_positions[1][2] + 0.05
    # The robot's time is the executed run only; the pinches thrown away count apart.
    # close 240 steps, hold 50 + 960, let go 350, wait 250: 1850 steps of 4 ms.
    assert rig.steps * controller.PHYSICS_DT == pytest.approx(7.4)
    assert (rig.planned == 0) == (rig.runs == 1)
    rig.reset_tower(FACTORS, seed=1001)
    assert not rig.probe(1), "0.55 kg is above what the fingers lift"
    np.testing.assert_allclose(rig.robot.read_joints()[0], rig.q0, atol=0.02)
    assert rig.probe(0)


def test_picks_follow_their_rule(controller, rig):
    rng = np.random.default_rng(0)
    assert controller.choose(rig, "light", FACTORS, rng, None) == 0
    assert controller.choose(rig, "heavy", FACTORS, rng, None) == 1
    picks = {controller.choose(rig, "random", FACTORS, np.random.default_rng(s), None) for s in range(8)}
    assert picks == {0, 1}
    with pytest.raises(SystemExit):
        controller.main(["--pick", "code", "--episodes", "1"])
