"""The rollout engine: every backend gives the default path's observations bit for bit."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from cc_envs import make_population
from cc_envs.rollout import RolloutEngine

CASES = {
    "CausalShapeSizeMass-v0": (
        [
            {"mass": 0.1, "size": 0.05, "shape": "cube"},
            {"mass": 0.5, "size": 0.09, "shape": "sphere"},
            {"mass": 0.3, "size": 0.07, "shape": "sphere"},
        ],
        (3, 3, 9),
        4,
    ),
    "CausalHopper-v0": ([{"mass_scale": m} for m in (0.6, 0.9, 1.2, 1.4)], (3, 10, 3), 5),
}


def _default_and(env_id: str, **engine: object) -> tuple[np.ndarray, np.ndarray, str]:
    factors, shape, repeat = CASES[env_id]
    plans = np.random.default_rng(0).uniform(-1, 1, size=shape)
    default = make_population(env_id, factors=factors)
    other = make_population(env_id, factors=factors, **engine)
    try:
        expected = default.rollout(plans, repeat).observations
        got = other.rollout(plans, repeat).observations
        again = other.rollout(plans[1], repeat).observations[0]  # one plan: split by sub-envs
        np.testing.assert_array_equal(again, expected[1])
        return expected, got, other.engine.backend
    finally:
        default.close()
        other.close()


@pytest.mark.parametrize("env_id", sorted(CASES))
def test_thread_pool_executor_equals_default(env_id: str) -> None:
    with ThreadPoolExecutor(2) as pool:
        expected, got, backend = _default_and(env_id, executor=pool, workers=2)
    assert backend == "executor"
    np.testing.assert_array_equal(got, expected)
    assert np.abs(expected[:, :, -1] - expected[:, :, 0]).max() > 1e-3, "the plans must move something"


@pytest.mark.slow
@pytest.mark.parametrize("env_id", sorted(CASES))
def test_callers_process_pool_equals_default(env_id: str) -> None:
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        expected, got, backend = _default_and(env_id, executor=pool, workers=2)
    assert backend == "executor"
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("env_id", sorted(CASES))
def test_local_backend_equals_default(env_id: str) -> None:
    expected, got, backend = _default_and(env_id, workers=1)
    assert backend == ("batched" if "Hopper" in env_id else "local")
    np.testing.assert_array_equal(got, expected)


def test_more_tasks_than_plans_and_envs_in_any_split() -> None:
    factors, shape, repeat = CASES["CausalHopper-v0"]
    plans = np.random.default_rng(1).uniform(-1, 1, size=shape)
    with ThreadPoolExecutor(3) as pool:
        three = RolloutEngine("CausalHopper-v0", {}, workers=3, executor=pool)
        one = RolloutEngine("CausalHopper-v0", {}, workers=1)
        np.testing.assert_array_equal(three.run(factors, plans, repeat), one.run(factors, plans, repeat))
        np.testing.assert_array_equal(
            three.run(factors, plans[:1], repeat), one.run(factors, plans[:1], repeat)
        )
        three.close()
        one.close()


def test_bad_engine_input_raises() -> None:
    with pytest.raises(ValueError, match="workers"):
        RolloutEngine("CausalMass-v0", {}, workers=0)
    with pytest.raises(ValueError, match="executor"):
        RolloutEngine("CausalMass-v0", {}, executor="ray")


def test_failing_task_names_the_error() -> None:
    with ThreadPoolExecutor(2) as pool:
        engine = RolloutEngine("CausalMass-v0", {"frame_skip": 0}, workers=2, executor=pool)
        with pytest.raises(RuntimeError, match="frame_skip"):
            engine.run([{"mass": 0.1}, {"mass": 0.2}], np.zeros((2, 1, 9)), 1)


def test_default_backends_are_named() -> None:
    hopper = RolloutEngine("CausalHopper-v0", {}, workers=2)
    blocks = RolloutEngine("CausalMass-v0", {}, workers=2)
    assert (hopper.backend, blocks.backend) == ("batched", "processes")
    hopper.close()
    blocks.close()
