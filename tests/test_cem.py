"""CEM: seeding, bounds, refits, convergence, ask/tell and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from cc_agents.cem import CEM


def _quadratic(target: np.ndarray):
    def objective(plans: np.ndarray) -> np.ndarray:
        return -((plans - target) ** 2).sum(axis=(1, 2))

    return objective


def test_paper_defaults_and_seeding() -> None:
    cem = CEM(action_dim=9, seed=0)
    assert (cem.horizon, cem.num_plans, cem.num_elites, cem.iterations) == (6, 30, 3, 10)
    a, b = CEM(action_dim=9, seed=1).ask(), CEM(action_dim=9, seed=1).ask()
    np.testing.assert_array_equal(a, b)
    assert a.shape == (30, 6, 9) and a.min() >= -1 and a.max() <= 1
    assert not np.array_equal(a, CEM(action_dim=9, seed=2).ask())


@pytest.mark.parametrize("refit", ["uniform", "gaussian"])
def test_default_refits_converge_to_the_optimum(refit: str) -> None:
    target = np.random.default_rng(100).uniform(-0.8, 0.8, size=(2, 2))
    cem = CEM(action_dim=2, horizon=2, iterations=30, refit=refit, seed=0)
    result = cem.optimize(_quadratic(target))
    width = cem.upper - cem.lower if refit == "uniform" else cem.std
    assert width.max() < 0.05, "the sampling distribution must shrink"
    # CEM with 3 elites may settle a little off the optimum, but far nearer than its start.
    assert np.abs(result.best_plan - target).max() < 0.25
    # The objective is negative: the best plan ends at least four times nearer its maximum (0) than
    # the first iteration's best (a search that stopped refitting keeps the first iteration's spread).
    assert abs(result.best_score) < 0.25 * abs(result.history[0]["best"])
    scores = [h["best_so_far"] for h in result.history]
    assert scores == sorted(scores) and len(scores) == 30


def test_paper_widening_does_not_shrink_by_itself() -> None:
    """Without a selection signal the paper's (n + 2) / n widening keeps the bounds wide; ours shrink.

    Measured over 10 seeds: mean width 0.84 (paper) against 0.20 (default) after 10 iterations.
    """
    noise = np.random.default_rng(7)

    def uninformative(plans: np.ndarray) -> np.ndarray:
        return noise.standard_normal(len(plans))

    paper = CEM(action_dim=9, widening="paper", seed=0)
    assert paper.widening == pytest.approx(5 / 3)
    paper.optimize(uninformative)
    ours = CEM(action_dim=9, seed=0)
    ours.optimize(uninformative)
    assert (paper.upper - paper.lower).mean() > 0.5
    assert (ours.upper - ours.lower).mean() < 0.35
    # With a signal the default improves on the uniform initialisation within 10 iterations.
    target = np.random.default_rng(100).uniform(-0.8, 0.8, size=(6, 9))
    history = CEM(action_dim=9, seed=0).optimize(_quadratic(target)).history
    assert history[-1]["best_so_far"] > history[0]["best"] + 1.0


def test_tell_tracks_the_best_plan_and_handles_degenerate_scores() -> None:
    cem = CEM(action_dim=2, horizon=3, num_plans=4, widening=1.0, seed=0)
    plans = cem.ask()
    scores = np.array([-np.inf, 0.5, np.nan, 0.2])
    elites = cem.tell(plans, scores)
    np.testing.assert_array_equal(elites[0], plans[1])
    np.testing.assert_array_equal(cem.best_plan, plans[1])
    assert cem.best_score == 0.5
    # Bounds hug the elites (uniform refit, widening 1).
    np.testing.assert_allclose(cem.lower, np.minimum(plans[1], plans[3]))
    cem.tell(cem.ask(), np.full(4, -np.inf))
    assert cem.best_score == 0.5


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_dim": 0}, "action_dim"),
        ({"action_dim": 2, "horizon": 0}, "horizon"),
        ({"action_dim": 2, "num_plans": 1}, "num_plans"),
        ({"action_dim": 2, "elite_fraction": 0.0}, "elite_fraction"),
        ({"action_dim": 2, "refit": "cma"}, "refit"),
        ({"action_dim": 2, "widening": 0.1}, "widening"),
        ({"action_dim": 2, "low": 1.0, "high": -1.0}, "low < high"),
    ],
)
def test_bad_settings_raise(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CEM(**kwargs)


def test_tell_rejects_wrong_shapes() -> None:
    cem = CEM(action_dim=2, horizon=3, num_plans=4)
    with pytest.raises(ValueError, match="plans"):
        cem.tell(np.zeros((4, 3, 5)), np.zeros(4))
    with pytest.raises(ValueError, match="scores"):
        cem.tell(np.zeros((4, 3, 2)), np.zeros(3))


def test_from_settings_takes_the_envs_experiment_defaults_and_action_bounds() -> None:
    import gymnasium as gym

    from cc_envs.core import CEMSettings

    env = gym.make("cc_envs:CausalMass-v0")
    settings = env.unwrapped.experiment_defaults
    cem = CEM.from_settings(settings, env.action_space, seed=3)
    env.close()
    assert (cem.horizon, cem.num_plans, cem.iterations, cem.num_elites) == (6, 30, 10, 3)
    assert cem.refit == settings.refit and cem.widening == settings.widening
    np.testing.assert_array_equal(cem.ask(), CEM(action_dim=9, seed=3).ask())
    # The bounds come from the space, per dimension; the budget and refit from the settings.
    box = gym.spaces.Box(np.array([-1.0, -2.0]), np.array([1.0, 0.5]), dtype=np.float64)
    given = CEMSettings(horizon=4, num_plans=8, elite_fraction=0.5, iterations=3, refit="gaussian")
    cem = CEM.from_settings(given, box, seed=0)
    assert (cem.horizon, cem.num_plans, cem.num_elites, cem.refit) == (4, 8, 4, "gaussian")
    plans = cem.ask()
    assert plans.shape == (8, 4, 2) and (plans >= box.low).all() and (plans <= box.high).all()
    assert plans[..., 1].min() < -1.0, "the second dimension's wider bound is used"
    assert len(cem.optimize(lambda p: -np.abs(p).sum(axis=(1, 2))).history) == 3
    paper = CEM.from_settings(CEMSettings(widening="paper"), box)
    assert paper.widening == pytest.approx(5 / 3)
    with pytest.raises(ValueError, match="1-D"):
        CEM.from_settings(given, gym.spaces.Box(-1.0, 1.0, shape=(2, 2)))


def test_the_defaults_are_the_papers_cem_settings() -> None:
    from cc_envs.core import CEMSettings

    paper, cem = CEMSettings(), CEM(action_dim=2)
    assert (cem.horizon, cem.num_plans, cem.iterations) == (paper.horizon, paper.num_plans, paper.iterations)
    assert (cem.refit, cem.widening) == (paper.refit, paper.widening)
    assert cem.num_elites == round(paper.elite_fraction * paper.num_plans)


@pytest.mark.parametrize("refit", ["uniform", "gaussian"])
def test_start_from_centres_the_search_and_asks_the_plan_first(refit: str) -> None:
    plan = np.full((6, 9), 0.5)
    plan[0] = 0.95  # near the upper bound: the box is clipped there
    cem = CEM(action_dim=9, horizon=6, num_plans=200, refit=refit, seed=1)
    cem.start_from(plan, 0.1)
    first = cem.ask()
    np.testing.assert_array_equal(first[0], plan)
    rest = first[1:]
    assert rest.min() >= -1.0 and rest.max() <= 1.0
    if refit == "uniform":
        assert np.all(np.abs(rest - plan) <= 0.1 + 1e-12)
    else:
        assert abs(float(np.std(rest[:, 1:] - plan[1:])) - 0.1) < 0.01
    # Only the first ask returns it; the search then refits as usual.
    cem.tell(first, -np.abs(first - 0.5).sum(axis=(1, 2)))
    assert not np.any(np.all(cem.ask() == plan, axis=(1, 2)))
    with pytest.raises(ValueError, match="plan must be"):
        cem.start_from(np.zeros((5, 9)), 0.1)
    with pytest.raises(ValueError, match="inside the action bounds"):
        cem.start_from(np.full((6, 9), 2.0), 0.1)
    with pytest.raises(ValueError, match="width"):
        cem.start_from(plan, 0.0)


@pytest.mark.parametrize("refit", ["uniform", "gaussian"])
def test_a_search_saved_midway_continues_to_the_same_result(refit: str) -> None:
    import json

    target = np.random.default_rng(3).uniform(-0.8, 0.8, size=(3, 2))
    whole = CEM(action_dim=2, horizon=3, iterations=8, refit=refit, seed=4).optimize(_quadratic(target))
    first = CEM(action_dim=2, horizon=3, iterations=8, refit=refit, seed=4)
    history: list = []

    def stop_at_three(iteration: int, entry: dict) -> None:
        if iteration == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        first.optimize(_quadratic(target), callback=stop_at_three, history=history)
    saved = json.loads(json.dumps(first.state_dict()))  # through a JSON file
    again = CEM(action_dim=2, horizon=3, iterations=8, refit=refit, seed=99)
    again.load_state_dict(saved)
    result = again.optimize(_quadratic(target), history=json.loads(json.dumps(history)))
    # The same search as one uninterrupted run.
    np.testing.assert_array_equal(result.best_plan, whole.best_plan)
    assert result.history == whole.history
    assert len(result.history) == 8 and [h["iteration"] for h in result.history] == list(range(8))


def test_restarts_search_again_from_the_uniform_start_and_keep_the_best_of_all() -> None:
    asked: list[np.ndarray] = []
    target = np.full((2, 2), 0.9)

    def objective(plans: np.ndarray) -> np.ndarray:
        asked.append(plans.copy())
        return _quadratic(target)(plans)

    cem = CEM(action_dim=2, horizon=2, num_plans=20, iterations=4, seed=0, restarts=3)
    assert cem.total_iterations == 12
    result = cem.optimize(objective)
    assert len(result.history) == 12 == len(asked)
    assert [h["iteration"] for h in result.history] == list(range(12))
    # Each restart's first round spreads over the whole action box again; later rounds narrow.
    for first in (0, 4, 8):
        assert asked[first].min() < -0.6 and asked[first].max() > 0.6
        assert np.ptp(asked[first + 3]) < np.ptp(asked[first])
    # The best plan is the best of every round, and best_so_far never drops at a restart.
    every = np.concatenate(asked)
    scores = _quadratic(target)(every)
    np.testing.assert_array_equal(result.best_plan, every[np.argmax(scores)])
    assert result.best_score == scores.max()
    so_far = [h["best_so_far"] for h in result.history]
    assert so_far == sorted(so_far)
    # One restart is the plain search.
    one = CEM(action_dim=2, horizon=2, num_plans=20, iterations=4, seed=0, restarts=1)
    one = one.optimize(_quadratic(target))
    np.testing.assert_array_equal(one.best_plan, every[:80][np.argmax(scores[:80])])
    with pytest.raises(ValueError, match="restarts"):
        CEM(action_dim=2, restarts=0)


def test_a_search_with_restarts_saved_at_a_restart_continues_to_the_same_result() -> None:
    import json

    target = np.random.default_rng(5).uniform(-0.8, 0.8, size=(3, 2))
    kwargs = {"action_dim": 2, "horizon": 3, "iterations": 3, "restarts": 2}
    whole = CEM(**kwargs, seed=6).optimize(_quadratic(target))
    first = CEM(**kwargs, seed=6)
    history: list = []

    def stop_before_the_restart(iteration: int, entry: dict) -> None:
        if iteration == 2:  # the last round of the first search
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        first.optimize(_quadratic(target), callback=stop_before_the_restart, history=history)
    again = CEM(**kwargs, seed=99)
    again.load_state_dict(json.loads(json.dumps(first.state_dict())))
    result = again.optimize(_quadratic(target), history=json.loads(json.dumps(history)))
    np.testing.assert_array_equal(result.best_plan, whole.best_plan)
    assert result.history == whole.history and len(result.history) == 6
