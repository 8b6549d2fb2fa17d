"""Workers SIGKILLed mid-rollout (a process pool, a Ray runtime, a Dask cluster): retried, and the
result unchanged. Each test that kills runs on a runtime or cluster of its own."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

import cc_envs  # noqa: F401
from cc_envs import make_population
from cc_envs.executors import RayExecutor, dask_executor
from cc_envs.rollout import RolloutEngine

pytestmark = pytest.mark.slow

BLOCKS = [{"mass": m} for m in (0.1, 0.2, 0.3, 0.4, 0.5)]


def _plans(act_dim: int, count: int, horizon: int) -> np.ndarray:
    return np.random.default_rng(1).uniform(-1, 1, (count, horizon, act_dim))


def _cpu_seconds(pid: int) -> float | None:
    import psutil

    try:
        times = psutil.Process(pid).cpu_times()
    except psutil.Error:  # exited, or not ours to read
        return None
    return times.user + times.system


def _kill_a_worker_during(run, workers) -> np.ndarray:
    """Run ``run()`` in a thread and SIGKILL the first of ``workers()`` (pids) seen stepping it: its
    CPU time 0.2 s above what it had when the run started (idle warmed-up workers use none), while
    the run is still going. A run that ends before any worker is seen working fails the test
    instead of passing without a kill."""
    out: dict = {}

    def target() -> None:
        try:
            out["result"] = run()
        except Exception as error:  # re-raised in the test's thread
            out["error"] = error

    baseline = {pid: _cpu_seconds(pid) for pid in workers()}
    thread = threading.Thread(target=target)
    thread.start()
    victim = None
    deadline = time.monotonic() + 120
    while victim is None and thread.is_alive() and time.monotonic() < deadline:
        for pid in workers():
            now = _cpu_seconds(pid)
            before = baseline.setdefault(pid, now)
            if now is not None and before is not None and now - before >= 0.2:
                victim = pid
                break
        time.sleep(0.02)
    assert victim is not None and thread.is_alive(), "no worker was seen stepping the rollout while it ran"
    os.kill(victim, signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive(), "the rollout hung after a worker died"
    if "error" in out:
        raise out["error"]
    return out["result"]


LONG = (BLOCKS, _plans(9, 24, 6), 33)
"""A rollout long enough (24 plans of 198 steps in 5 envs, seconds per worker) to kill a worker in."""
WARM_UP = (_plans(9, 1, 1), 1)
"""One step of one plan: starts the workers and builds their envs before a kill test's rollout."""


def _local_long() -> np.ndarray:
    factors, plans, repeat = LONG
    local = make_population("CausalMass-v0", factors=factors, workers=1)
    try:
        return local.rollout(plans, repeat).observations
    finally:
        local.close()


def _kill_during_rollout(executor, workers) -> None:
    """A worker of ``executor`` (its pid one of ``workers()``) SIGKILLed mid-rollout: the same result."""
    factors, plans, repeat = LONG
    want = _local_long()
    population = make_population("CausalMass-v0", factors=factors, workers=2, executor=executor)
    try:
        population.rollout(*WARM_UP)
        got = _kill_a_worker_during(lambda: population.rollout(plans, repeat).observations, workers)
        np.testing.assert_array_equal(got, want)
    finally:
        population.close()


def _new_children(action) -> list[int]:
    """The pids of this process's children that ``action()`` started (a process pool's workers)."""
    import psutil

    before = {p.pid for p in psutil.Process().children()}
    action()
    return [p.pid for p in psutil.Process().children() if p.pid not in before]


def _kill_a_pool_worker(retries: int) -> np.ndarray:
    """The long rollout on a 2-worker process pool with ``retries``, one worker SIGKILLed mid-way."""
    factors, plans, repeat = LONG
    engine = RolloutEngine("CausalMass-v0", {}, workers=2, retries=retries)
    try:
        pool = _new_children(lambda: engine.run(factors, *WARM_UP))
        assert len(pool) >= 2  # the two workers (and the pool's resource tracker, which idles)
        return _kill_a_worker_during(lambda: engine.run(factors, plans, repeat), lambda: pool)
    finally:
        engine.close()


@pytest.mark.slow
def test_a_pool_worker_killed_mid_rollout_is_retried_and_changes_nothing() -> None:
    np.testing.assert_array_equal(_kill_a_pool_worker(retries=1), _local_long())
    # Without retries the rollout stops with an error naming the task, and never hangs.
    with pytest.raises(RuntimeError, match=r"task \d of 2 \(CausalMass-v0"):
        _kill_a_pool_worker(retries=0)


@pytest.mark.slow
def test_a_ray_worker_killed_mid_rollout_is_retried_and_changes_nothing() -> None:
    import psutil
    import ray

    # A runtime of its own, so that no other test sees the restarted worker.
    assert not ray.is_initialized()
    ray_executor = RayExecutor(num_cpus=2, include_dashboard=False, log_to_driver=False)

    def ray_workers() -> list[int]:
        # Ray's task workers are this process's grandchildren, named ray::<task> (ray::IDLE between tasks).
        pids = []
        for process in psutil.Process().children(recursive=True):
            try:
                if process.cmdline()[:1] and process.cmdline()[0].startswith("ray::"):
                    pids.append(process.pid)
            except psutil.Error:  # exited while listed
                continue
        return pids

    try:
        _kill_during_rollout(ray_executor, ray_workers)
    finally:
        ray_executor.shutdown()
    assert not ray.is_initialized()


@pytest.mark.slow
def test_a_dask_worker_killed_mid_rollout_is_rescheduled_and_changes_nothing() -> None:
    from distributed import Client, LocalCluster

    # A cluster of its own: the kill leaves a restarted worker behind.
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            executor = dask_executor(client)

            def workers() -> list[int]:
                return list(client.run(os.getpid).values())

            _kill_during_rollout(executor, workers)
