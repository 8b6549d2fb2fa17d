"""Executors for cluster engines: Ray (:class:`RayExecutor`) and Dask (:func:`dask_executor`).

Both are :class:`concurrent.futures.Executor`\\ s, the seam that ``make_population(...,
executor=...)``, ``discover`` (through its population) and the transfer evaluation take. A rollout
task is pure -- ``(env ID, kwargs, factor dicts, plans) -> observations``, every sub-env starting
from its saved start state -- so results are bit-identical to the local run for either engine and
any number of workers.

Ray has no executor of its own: :class:`RayExecutor` submits each call as a Ray remote task and
returns ``ObjectRef.future()``. A task whose worker process dies is retried on another worker up to
``max_retries`` times (Ray's own task retries), then its future raises, and the rollout engine stops
with an error naming the task.

Dask's ``Client.get_executor()`` is one already; :func:`dask_executor` passes ``pure=False`` (every
submit is its own task: with Dask's default ``pure=True`` identical calls share one key and one
result -- harmless for pure rollouts, but a retried rollout would not rerun) and ``retries``, the
number of times a task that failed is rerun. A worker that dies mid-task is rescheduled by the
scheduler itself (``distributed.scheduler.allowed-failures``, 3 by default) before the task fails
with ``KilledWorker``.

Both engines are optional extras: ``pip install "causal-curiosity[ray]"`` or ``"[dask]"``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any

from cc_envs.checks import check_int

__all__ = ["RayExecutor", "dask_executor", "executor_capacity", "executor_from_address"]


class RayExecutor(Executor):
    """A :class:`concurrent.futures.Executor` over Ray remote tasks.

    Parameters
    ----------
    address
        None: use the Ray runtime the caller started (``ray.init(...)``), or start a local one
        (``ray.init()``; ``init_kwargs`` such as ``num_cpus=2`` are passed). A cluster address
        (``"ray://host:10001"``, ``"auto"``, or ``RAY_ADDRESS``'s value) connects to it. A runtime
        this executor started is shut down by :meth:`shutdown`.
    max_retries
        Times a task whose worker died is retried on another worker (Ray's ``max_retries``).
    task_cpus
        CPUs each task reserves (1: one rollout task per core).
    init_kwargs
        Passed to ``ray.init`` when this executor starts the runtime.

    Raises
    ------
    ImportError
        If Ray is not installed (the ``ray`` extra).
    """

    def __init__(
        self, address: str | None = None, max_retries: int = 3, task_cpus: float = 1, **init_kwargs: Any
    ) -> None:
        try:
            import ray
        except ImportError as error:  # pragma: no cover - depends on the environment
            raise ImportError('RayExecutor needs Ray: pip install "causal-curiosity[ray]"') from error
        max_retries = check_int("max_retries", max_retries, 0)
        self._ray = ray
        self._owns_runtime = False
        if not ray.is_initialized():
            ray.init(address=address, **init_kwargs)
            self._owns_runtime = True
        elif address is not None or init_kwargs:
            raise ValueError("Ray is already initialised: make RayExecutor() without address or init_kwargs")
        self.max_retries, self.task_cpus = int(max_retries), task_cpus
        self._remotes: dict[Callable[..., Any], Any] = {}
        self._lock = threading.Lock()
        self._closed = False

    @property
    def max_workers(self) -> int:
        """Tasks that can run at once: the cluster's CPUs over the CPUs a task reserves."""
        cpus = self._ray.cluster_resources().get("CPU", 1)
        return max(1, int(cpus // self.task_cpus))

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Run ``fn(*args, **kwargs)`` as a Ray task; its future."""
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit to a RayExecutor after shutdown")
            remote = self._remotes.get(fn)
            if remote is None:
                remote = self._remotes[fn] = self._ray.remote(
                    num_cpus=self.task_cpus, max_retries=self.max_retries
                )(fn)
        return remote.remote(*args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Refuse new tasks; shut Ray down if this executor started it."""
        with self._lock:
            self._closed = True
        if self._owns_runtime and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns_runtime = False


def dask_executor(client: Any, retries: int = 2) -> Executor:
    """A Dask client's executor for rollouts: ``client.get_executor(pure=False, retries=retries)``
    (see the module doc)."""
    retries = check_int("retries", retries, 0)  # before the client is used
    return client.get_executor(pure=False, retries=retries)


def executor_capacity(executor: Executor | None) -> int | None:
    """How many tasks ``executor`` runs at once, where it says: a :class:`RayExecutor`'s
    ``max_workers``, a Dask executor's worker threads, a standard pool's ``_max_workers``."""
    if executor is None:
        return None
    if isinstance(executor, RayExecutor):
        return executor.max_workers
    client = getattr(executor, "_client", None)
    if client is not None and hasattr(client, "nthreads"):
        return max(1, sum(client.nthreads().values()))
    workers = getattr(executor, "_max_workers", None)
    return int(workers) if workers else None


def executor_from_address(address: str) -> tuple[Executor, Callable[[], None]]:
    """The executor an ``--executor`` flag names, and what closes it.

    ``ray://HOST:PORT`` or ``ray:auto`` connects to a Ray cluster; ``ray:local`` starts one on this
    machine. ``dask://HOST:PORT`` (or ``tcp://``) connects to a Dask scheduler; ``dask:local``
    starts a ``LocalCluster`` of one single-threaded worker process per core.
    """
    if address.startswith("ray"):
        where = address.split(":", 1)[1] if address in ("ray:auto", "ray:local") else address
        executor = RayExecutor(address=None if where == "local" else where)
        return executor, executor.shutdown
    if address.startswith(("dask", "tcp://")):
        from distributed import Client, LocalCluster

        if address == "dask:local":
            cluster = LocalCluster(threads_per_worker=1, processes=True)
            client = Client(cluster)
        else:
            cluster, client = None, Client(address.replace("dask://", "tcp://", 1))

        def close() -> None:
            client.close()
            if cluster is not None:
                cluster.close()

        return dask_executor(client), close
    raise ValueError(
        f"unknown executor {address!r}: use ray://HOST:PORT, ray:auto, ray:local, dask://HOST:PORT "
        "or dask:local"
    )
