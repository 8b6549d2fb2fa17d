"""ChunkedSubprocVecEnv: a DummyVecEnv of all the sub-envs, run in a few processes."""

from __future__ import annotations

import signal
import threading
import time

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import cc_envs  # noqa: F401
from cc_agents.chunked_vec_env import ChunkedSubprocVecEnv


def _hopper(mass: float) -> gym.Env:
    return Monitor(
        gym.make(
            "CausalHopper-v0",
            factors={"mass_scale": mass},
            terminate_when_unhealthy=True,
            max_episode_steps=30,
        )
    )


def _fns() -> list:
    return [lambda m=m: _hopper(m) for m in (0.5, 0.8, 1.1, 1.4, 1.5)]


def test_it_steps_exactly_as_a_dummy_vec_env() -> None:
    """Same seeds and actions: the same observations, rewards, ends, terminal observations and
    infos, sub-env by sub-env, across episode ends (30-step time limits and falls)."""
    chunked, dummy = ChunkedSubprocVecEnv(_fns(), workers=2), DummyVecEnv(_fns())
    try:
        assert chunked.chunks == [(0, 2), (2, 5)] or chunked.chunks == [(0, 3), (3, 5)]
        for venv in (chunked, dummy):
            venv.seed(7)
        obs = [chunked.reset(), dummy.reset()]
        np.testing.assert_array_equal(*obs)
        rng = np.random.default_rng(0)
        ends = 0
        for _ in range(70):
            actions = rng.uniform(-1, 1, size=(5, 3)).astype(np.float32)
            a, b = chunked.step(actions), dummy.step(actions)
            for x, y in zip(a[:3], b[:3]):
                np.testing.assert_array_equal(x, y)
            for ia, ib in zip(a[3], b[3]):
                assert ia.keys() == ib.keys()
                if "terminal_observation" in ia:
                    np.testing.assert_array_equal(ia["terminal_observation"], ib["terminal_observation"])
                    assert ia["TimeLimit.truncated"] == ib["TimeLimit.truncated"]
                    assert (ia["episode"]["r"], ia["episode"]["l"]) == (
                        ib["episode"]["r"],
                        ib["episode"]["l"],
                    )
                    ends += 1
        assert ends >= 10
        # Attributes and methods reach the right sub-envs, in the order asked for.
        masses = chunked.env_method("get_wrapper_attr", "factors", indices=[4, 0, 3])
        assert [f["mass_scale"] for f in masses] == [1.5, 0.5, 1.4]
        assert chunked.get_attr("render_mode") == [None] * 5
        assert chunked.env_is_wrapped(Monitor) == [True] * 5
    finally:
        chunked.close()
        dummy.close()


def test_it_rejects_what_it_cannot_run() -> None:
    with pytest.raises(ValueError, match="at least one"):
        ChunkedSubprocVecEnv([])


@pytest.mark.slow
def test_set_attr_reaches_only_the_named_sub_envs() -> None:
    venv = ChunkedSubprocVecEnv(_fns(), workers=2)
    try:
        venv.set_attr("tag", "x", indices=[1, 4])
        assert venv.env_method("get_wrapper_attr", "tag", indices=[4, 1]) == ["x", "x"]
        assert venv.has_attr("tag") is False  # the others have none
    finally:
        venv.close()


class _SlowStep(gym.Wrapper):
    """Steps ``delay`` seconds late: a worker whose reply is still pending when Ctrl-C comes."""

    def __init__(self, env: gym.Env, delay: float) -> None:
        super().__init__(env)
        self.delay = delay

    def step(self, action):  # noqa: ANN001, ANN201
        time.sleep(self.delay)
        return self.env.step(action)


def test_close_after_an_interrupted_step_wait_returns_and_ends_the_workers() -> None:
    """Ctrl-C inside ``step_wait`` after the first worker's reply was read and before the last's:
    ``close`` reads only the pending reply (not the one already read, which would block forever),
    and every worker exits."""
    fns = [lambda: _hopper(0.5), lambda: _hopper(0.8), lambda: Monitor(_SlowStep(_hopper(1.5).env, 2.0))]
    venv = ChunkedSubprocVecEnv(fns, workers=2)
    processes = list(venv.processes)

    def interrupt(signum, frame):  # noqa: ANN001, ANN202
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        venv.reset()
        venv.step_async(np.zeros((3, 3), dtype=np.float32))
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        with pytest.raises(KeyboardInterrupt):
            venv.step_wait()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert venv._pending == [False, True]  # the fast worker's reply was read, the slow one's not
    closer = threading.Thread(target=venv.close, daemon=True)
    closer.start()
    closer.join(20)
    assert not closer.is_alive(), "close blocked on a reply already read"
    assert venv.closed and not any(process.is_alive() for process in processes)
