"""The scripted probes of cc_agents.controllers (rig, forces, limits) on the real simulation."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from cc_agents.controllers import (
    TORQUE_BUDGET,
    LiftOutcome,
    Limits,
    PushOutcome,
    Rig,
    allocate,
    cone_range,
    default_scene,
    ensure_fingertip_friction,
    finger_dynamics,
    fit_torque,
    heaviest,
    largest_share,
    measure_limits,
    smoothstep,
    soft_contact_probe,
    squeeze_window,
    succeeded,
    torque_range,
)
from cc_agents.controllers.rig import LIFT_HEIGHT, PUSH_DISTANCE, PUSH_HEADINGS, TIP_RADIUS

# -- forces (pure) ------------------------------------------------------------------------------


def test_cone_range_matches_the_cone():
    n = np.array([1.0, 0.0, 0.0])
    h = np.array([1.0, 0.0, 0.0])
    force = np.array([0.0, 0.0, 0.3])  # 0.3 N tangential: needs S >= 0.3 / mu
    lo, hi = cone_range(force, h, n, 0.5)
    assert lo == pytest.approx(0.6) and hi == np.inf
    # A squeeze pointing 30 degrees off the normal leaves a cone of 0.1 (5.7 degrees) at some S only
    # if the load pulls it back; with no load no squeeze fits.
    tilted = np.array([np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])
    lo, hi = cone_range(np.zeros(3), tilted, n, 0.1)
    assert lo > hi or hi <= 1e-9


def test_cone_range_endpoints_lie_on_the_cone():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        h = n + 0.3 * rng.normal(size=3)
        h /= np.linalg.norm(h)
        force, mu = rng.normal(size=3), rng.uniform(0.2, 1.5)
        lo, hi = cone_range(force, h, n, mu)
        if lo > hi:
            continue
        for s in (lo, hi, 0.5 * (lo + hi)) if np.isfinite(hi) else (lo, lo + 1.0):
            f = force + s * h
            fn = f @ n
            assert np.linalg.norm(f - fn * n) <= mu * fn + 1e-6
        checked += 1
    assert checked > 50


def test_torque_range_and_fit_torque_keep_the_budget():
    rng = np.random.default_rng(1)
    for _ in range(100):
        g = rng.uniform(-0.1, 0.1, 3)
        jac = rng.normal(scale=0.2, size=(3, 3))
        lo, hi = torque_range(g, np.zeros(3), jac.T @ np.array([1.0, 0.0, 0.0]), 0.0)
        assert lo <= hi  # S = 0 fits: gravity alone is inside the budget
        if np.isfinite(hi):
            tau = g + hi * (jac.T @ np.array([1.0, 0.0, 0.0]))
            assert np.max(np.abs(tau)) == pytest.approx(TORQUE_BUDGET)
        force = rng.normal(scale=20.0, size=3)
        tau = fit_torque(g, jac, force)
        assert np.all(np.abs(tau) <= TORQUE_BUDGET + 1e-9)
        # the same direction, scaled down: tau - g is parallel to J^T force, with a share in [0, 1]
        a = jac.T @ force
        share = (tau - g) @ a / (a @ a)
        assert -1e-9 <= share <= 1 + 1e-9
        np.testing.assert_allclose(tau - g, share * a, atol=1e-9)
    small = np.array([0.01, 0.0, 0.0])
    np.testing.assert_allclose(fit_torque(np.zeros(3), np.eye(3), small), small)  # fits: unchanged


def test_allocate_gives_the_largest_share_that_fits():
    g, jac = np.zeros(3), np.eye(3)
    n = np.array([0.0, 0.0, 1.0])
    alpha, lo, hi = allocate(g, jac, np.array([0.1, 0.0, 0.0]), n, np.inf)
    assert alpha == 1.0 and lo == 0.0 and hi == pytest.approx(TORQUE_BUDGET)
    # Twice the budget along x: half of it fits; the force along n is then free up to the budget.
    alpha, lo, hi = allocate(g, jac, np.array([2 * TORQUE_BUDGET, 0.0, 0.0]), n, np.inf)
    assert alpha == pytest.approx(0.5, abs=1e-3) and hi == pytest.approx(TORQUE_BUDGET)
    # With a friction cone, the normal force must be at least alpha |track| / mu.
    alpha, lo, hi = allocate(g, jac, np.array([0.3, 0.0, 0.0]), n, 1.0)
    assert alpha == pytest.approx(1.0) and hi >= alpha * 0.3 / 1.0


def test_squeeze_window_is_both_limits():
    g, jac = np.zeros(3), np.eye(3)
    n = h = np.array([1.0, 0.0, 0.0])
    load = np.array([0.0, 0.0, 0.1])
    lo, hi = squeeze_window(g, jac, load, h, n, 0.5)
    assert lo == pytest.approx(0.2) and hi == pytest.approx(TORQUE_BUDGET)
    lo, hi = squeeze_window(g, jac, np.array([0.0, 0.0, 0.3]), h, n, 0.5)  # needs 0.6 > the budget
    assert lo > hi


def test_largest_share_and_smoothstep():
    assert largest_share(lambda a: True) == 1.0
    assert largest_share(lambda a: a <= 0.3, steps=10) == pytest.approx(0.3, abs=2**-10)
    assert largest_share(lambda a: a <= 0.3, steps=10) <= 0.3
    assert largest_share(lambda a: a == 0.0) == 0.0
    assert [smoothstep(a) for a in (-1.0, 0.0, 0.5, 1.0, 2.0)] == [0.0, 0.0, 0.5, 1.0, 1.0]
    grid = np.linspace(0.0, 1.0, 101)
    assert np.all(np.diff([smoothstep(a) for a in grid]) >= 0.0)


# -- the mass search (pure) ---------------------------------------------------------------------


class _Outcome:
    def __init__(self, ok):
        self.lifted = ok


def test_mass_search_brackets_a_threshold():
    best, results = heaviest(lambda m: _Outcome(m <= 0.4))
    assert 0.3 <= best <= 0.4
    assert all(results[m].lifted == (m <= 0.4) for m in results)
    none, _ = heaviest(lambda m: _Outcome(False))
    assert none is None


def test_mass_search_logs_every_trial_once_and_succeeded_reads_both_outcomes():
    seen = []
    best, results = heaviest(lambda m: _Outcome(m <= 0.6), fine=2, log=lambda m, o: seen.append(m))
    assert seen == list(results) and len(set(seen)) == len(seen)
    assert best == max(m for m in results if m <= 0.6)
    assert heaviest(lambda m: _Outcome(True), ladder=(0.1, 0.2))[0] == 0.2
    assert succeeded(LiftOutcome(True, 0.06, 0.06)) and not succeeded(LiftOutcome(False, 0.0, 0.0))
    assert succeeded(PushOutcome(True, 0.1)) and not succeeded(PushOutcome(False, 0.02))
    assert not succeeded(object())


def test_limits_best_finds_the_heaviest_block():
    heaviest_mass = {
        ("lift", "cube", 0.05, 0.5): 0.1,
        ("lift", "cube", 0.08, 0.5): 0.3,
        ("lift", "sphere", 0.05, 0.5): 0.3,
        ("lift", "sphere", 0.08, 0.5): None,
    }
    limits = Limits(("cube", "sphere"), (0.05, 0.08), (0.5,), heaviest_mass, {}, set(), False, 0)
    assert limits.best("lift", 0.5) == (0.3, [("cube", 0.08), ("sphere", 0.05)])
    assert limits.best("lift", 0.5, "cube") == (0.3, [("cube", 0.08)])
    heaviest_mass[("lift", "sphere", 0.05, 0.5)] = None
    assert limits.best("lift", 0.5, "sphere") == (None, [])


# -- the rig on the simulation ------------------------------------------------------------------


def test_lift_light_sphere_at_high_friction_but_not_two_kilograms():
    rig = Rig("sphere", 0.065, 1.0)
    try:
        light = rig.lift(0.1)
        heavy = rig.lift(2.0)
    finally:
        rig.close()
    assert light.lifted and light.after_hold >= LIFT_HEIGHT
    assert not heavy.lifted and heavy.highest < 0.01


def test_push_light_cube_but_not_two_kilograms():
    rig = Rig("cube", 0.065, 0.5)
    try:
        light = rig.push_towards(0.1, PUSH_HEADINGS[0])
        heavy = rig.push_towards(2.0, PUSH_HEADINGS[0])
    finally:
        rig.close()
    assert light.pushed and light.distance >= PUSH_DISTANCE
    assert not heavy.pushed and heavy.distance < 0.01


@pytest.fixture(scope="module")
def cube_rig():
    rig = Rig("cube", 0.065, 0.5)
    rig.reset(0.1)
    yield rig
    rig.close()


def test_state_geometry_and_the_fingertip_friction(cube_rig):
    rig = cube_rig
    rig.reset(0.1)
    state = rig.state()
    assert state.q.shape == state.dq.shape == state.gravity.shape == (9,)
    assert state.tips.shape == state.velocities.shape == (3, 3) and len(state.jacobians) == 3
    np.testing.assert_allclose(state.tips, rig.tips0)
    for i in range(3):
        np.testing.assert_allclose(state.velocities[i], state.jacobians[i] @ state.dq[3 * i : 3 * i + 3])
    position, rotation = rig.block_pose()
    assert rig.bottom(position, rotation) == pytest.approx(0.0, abs=2e-3)  # resting on the table
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    corner = rig.closest_point(position + np.array([1.0, 1.0, 1.0]), position, rotation)
    np.testing.assert_allclose(np.abs(rotation.T @ (corner - position)), 0.0325)
    inside = position + np.array([0.01, 0.0, 0.0])
    np.testing.assert_allclose(rig.closest_point(inside, position, rotation), inside)
    # The env gives the lower links the fingertip friction; a link that lost it gets it back.
    assert not ensure_fingertip_friction(rig.env, 0.5)
    robot, client = rig.scene.robot, rig.scene.client
    link = robot.lower_links[1]
    pb.changeDynamics(robot.body, link, lateralFriction=0.2, physicsClientId=client)
    assert ensure_fingertip_friction(rig.env, 0.5)
    assert pb.getDynamicsInfo(robot.body, link, physicsClientId=client)[1] == pytest.approx(0.5)
    assert not ensure_fingertip_friction(rig.env, 0.5)


def test_grasp_and_push_points_touch_the_block(cube_rig):
    rig = cube_rig
    rig.reset(0.1)
    position, _ = rig.block_pose()
    contact, outward, squeeze = rig.grasp_points(position)
    assert squeeze == [True, True, False]  # a pinch of the x faces, a guard on -y
    np.testing.assert_allclose(contact[:, 2], 0.0325)
    reach = np.abs(((contact - position) * outward).sum(axis=1))
    np.testing.assert_allclose(reach, 0.0325 + TIP_RADIUS)
    for heading in PUSH_HEADINGS:
        fingers, points = rig.push_points(position, heading)
        assert len(fingers) == 3 == len(set(fingers))  # a 6.5 cm cube: two side by side, one on top
        behind = (points[:, :2] - position[:2]) @ np.array([np.cos(heading), np.sin(heading)])
        np.testing.assert_allclose(behind, -(0.0325 + TIP_RADIUS))
        assert np.all(points[:, 2] > TIP_RADIUS) and np.all(points[:, 2] < 0.065)


def test_move_brings_the_tips_to_their_targets(cube_rig):
    rig = cube_rig
    rig.reset(0.1)
    targets = rig.tips0 + np.array([0.0, 0.0, 0.03])
    rig.move(targets, 150)
    np.testing.assert_allclose(rig.state().tips, targets, atol=0.01)
    info = rig.apply(rig.state().gravity)
    assert info["factors"]["mass"] == pytest.approx(0.1)


# -- the measurements ---------------------------------------------------------------------------


def test_measure_limits_on_one_block():
    """The same search on either simulator: the same verdicts, from different physics."""
    runs = {}
    for simulator in ("pybullet", "mujoco"):
        trials = []
        limits = measure_limits(
            ("cube",),
            (0.065,),
            (0.5,),
            ladder=(0.1, 2.0),
            fine=0,
            reference_masses=(0.1, 2.0),
            log=lambda *trial, trials=trials: trials.append(trial[:5]),
            simulator=simulator,
        )
        assert [t[0] for t in trials] == ["lift", "lift", "push", "push"]
        assert [t[4] for t in trials] == [0.1, 2.0, 0.1, 2.0]
        assert limits.trials == 4 and limits.irregular == set() and not limits.patched
        assert limits.heaviest == {("lift", "cube", 0.065, 0.5): 0.1, ("push", "cube", 0.065, 0.5): 0.1}
        assert limits.reference[("lift", "cube", 0.065, 0.5, 0.1)].lifted
        assert not limits.reference[("push", "cube", 0.065, 0.5, 2.0)].pushed
        assert limits.best("push", 0.5) == (0.1, [("cube", 0.065)])
        runs[simulator] = limits
    lifted = [runs[s].reference[("lift", "cube", 0.065, 0.5, 0.1)].highest for s in runs]
    assert lifted[0] != lifted[1], "the probes ran on one simulator twice"


def test_the_scene_as_the_report_states_it(cube_rig):
    friction, dynamics = default_scene()
    assert friction == 0.5
    assert finger_dynamics(cube_rig.env) == dynamics  # a 0.5 env is the default one
    lower = {name: v for name, v in dynamics.items() if name.startswith("finger_lower_link")}
    assert len(lower) == 3 and all(v == (0.5, -1.0, -1.0) for v in lower.values())
    soft = soft_contact_probe()
    # Rigid contacts carry the 1.5 N press; CausalWorld's soft ones let the tip sink into the block.
    assert soft["env"][0] == pytest.approx(1.5, abs=0.1) and abs(soft["env"][1]) < 0.002
    assert soft["soft"][0] < 0.1 and soft["soft"][1] > 0.03
