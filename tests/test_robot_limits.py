"""The scripted probes of experiments/robot_limits.py on the real simulation (a few seconds)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "experiments" / "robot_limits.py"


@pytest.fixture(scope="module")
def robot_limits():
    spec = importlib.util.spec_from_file_location("robot_limits", _PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_cone_range_matches_the_cone(robot_limits):
    n = np.array([1.0, 0.0, 0.0])
    h = np.array([1.0, 0.0, 0.0])
    force = np.array([0.0, 0.0, 0.3])  # 0.3 N tangential: needs S >= 0.3 / mu
    lo, hi = robot_limits.cone_range(force, h, n, 0.5)
    assert lo == pytest.approx(0.6) and hi == np.inf
    # A squeeze pointing 30 degrees off the normal leaves a cone of 0.1 (5.7 degrees) at some S only
    # if the load pulls it back; with no load no squeeze fits.
    tilted = np.array([np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])
    lo, hi = robot_limits.cone_range(np.zeros(3), tilted, n, 0.1)
    assert lo > hi or hi <= 1e-9


def test_lift_light_sphere_at_high_friction_but_not_two_kilograms(robot_limits):
    rig = robot_limits.Rig("sphere", 0.065, 1.0)
    try:
        light = rig.lift(0.1)
        heavy = rig.lift(2.0)
    finally:
        rig.close()
    assert light.lifted and light.after_hold >= robot_limits.LIFT_HEIGHT
    assert not heavy.lifted and heavy.highest < 0.01


def test_push_light_cube_but_not_two_kilograms(robot_limits):
    rig = robot_limits.Rig("cube", 0.065, 0.5)
    try:
        light = rig.push_towards(0.1, robot_limits.PUSH_HEADINGS[0])
        heavy = rig.push_towards(2.0, robot_limits.PUSH_HEADINGS[0])
    finally:
        rig.close()
    assert light.pushed and light.distance >= robot_limits.PUSH_DISTANCE
    assert not heavy.pushed and heavy.distance < 0.01


def test_mass_search_brackets_a_threshold(robot_limits):
    class Outcome:
        def __init__(self, ok):
            self.lifted = ok

    best, results = robot_limits.heaviest(lambda m: Outcome(m <= 0.4))
    assert 0.3 <= best <= 0.4
    assert all(results[m].lifted == (m <= 0.4) for m in results)
    none, _ = robot_limits.heaviest(lambda m: Outcome(False))
    assert none is None
