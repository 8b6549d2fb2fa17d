"""An SB3 ``VecEnv`` that runs its sub-envs in a few processes, several per process.

SB3's ``SubprocVecEnv`` gives every sub-env a process of its own. On a machine with fewer cores
than sub-envs, that is one pipe round trip and one context switch per sub-env and step, and with
one sub-env per core the policy's forward pass (in the main process) is amortised over only that
many observations. :class:`ChunkedSubprocVecEnv` splits the sub-envs into ``workers`` contiguous
chunks; each worker process steps its chunk as SB3's ``DummyVecEnv`` does (same autoreset: the
next episode's first observation, ``terminal_observation`` and ``TimeLimit.truncated`` in the
info), so it behaves as a ``DummyVecEnv`` of all the sub-envs, in ``workers`` processes.

Scripts that use it need a main guard (``forkserver`` or ``spawn`` start method, as SB3's).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper


def _worker(remote: Connection, parent_remote: Connection, env_fns: CloudpickleWrapper) -> None:
    parent_remote.close()
    venv = DummyVecEnv(env_fns.var)
    try:
        while True:
            command, data = remote.recv()
            if command == "step":
                obs, rewards, dones, infos = venv.step(data)
                remote.send((obs, rewards, dones, infos, venv.reset_infos))
            elif command == "reset":
                seeds, options = data
                if seeds[0] is not None:
                    venv.seed(seeds[0])  # DummyVecEnv seeds its sub-env i with seeds[0] + i
                venv.set_options(list(options))
                obs = venv.reset()
                remote.send((obs, venv.reset_infos))
            elif command == "spaces":
                remote.send((venv.observation_space, venv.action_space, venv.render_mode))
            elif command == "has_attr":
                try:
                    venv.get_attr(data)
                    remote.send(True)
                except AttributeError:
                    remote.send(False)
            elif command == "get_attr":
                remote.send(venv.get_attr(data[0], data[1]))
            elif command == "set_attr":
                venv.set_attr(data[0], data[1], data[2])
                remote.send(None)
            elif command == "env_method":
                name, args, kwargs, indices = data
                remote.send(venv.env_method(name, *args, indices=indices, **kwargs))
            elif command == "is_wrapped":
                remote.send(venv.env_is_wrapped(data[0], data[1]))
            elif command == "render":
                remote.send(venv.get_images())
            elif command == "close":
                venv.close()
                remote.close()
                break
            else:
                raise NotImplementedError(f"unknown command {command!r}")
    except (EOFError, KeyboardInterrupt):
        venv.close()


class ChunkedSubprocVecEnv(VecEnv):
    """Sub-envs ``env_fns`` in ``workers`` processes (default: one per core, at most one per sub-env).

    Sub-env i lives in the worker of the chunk holding i (chunks are contiguous and as even as
    possible). Observation spaces must be ``Box`` or ``Discrete``.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        workers: int | None = None,
        start_method: str | None = None,
    ) -> None:
        n = len(env_fns)
        if n < 1:
            raise ValueError("ChunkedSubprocVecEnv needs at least one env function")
        workers = min(n, workers or os.cpu_count() or 1)
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        edges = np.linspace(0, n, workers + 1).round().astype(int)
        self.chunks = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
        self.remotes: list[Connection] = []
        self.processes: list[BaseProcess] = []
        self.closed = False
        self._pending: list[bool] = [False] * len(self.chunks)
        """Per worker: a reply to ``step`` not yet read (an interrupted ``step_wait`` leaves some)."""
        for a, b in self.chunks:
            remote, work_remote = ctx.Pipe()
            # typeshed's BaseContext (what get_context(str) returns) lacks the Process every
            # concrete context has.
            process = ctx.Process(  # type: ignore[attr-defined]
                target=_worker,
                args=(work_remote, remote, CloudpickleWrapper(list(env_fns[a:b]))),
                daemon=True,
            )
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self.remotes[0].send(("spaces", None))
        observation_space, action_space, render_mode = self.remotes[0].recv()
        if not isinstance(observation_space, (spaces.Box, spaces.Discrete)):
            self.close()
            raise ValueError(
                f"ChunkedSubprocVecEnv needs a Box or Discrete observation space, got {observation_space}"
            )
        super().__init__(n, observation_space, action_space)
        self.render_mode = render_mode

    @property
    def waiting(self) -> bool:
        """Whether a ``step_async`` has replies not yet read (as SB3's ``SubprocVecEnv.waiting``)."""
        return any(self._pending)

    def step_async(self, actions: np.ndarray) -> None:
        for remote, (a, b) in zip(self.remotes, self.chunks):
            remote.send(("step", actions[a:b]))
        self._pending = [True] * len(self.remotes)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        results = []
        for k, remote in enumerate(self.remotes):
            results.append(remote.recv())
            self._pending[k] = False
        obs, rewards, dones, infos, reset_infos = zip(*results)
        self.reset_infos = [info for chunk in reset_infos for info in chunk]
        flat_infos = [info for chunk in infos for info in chunk]
        return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), flat_infos

    def reset(self) -> np.ndarray:
        for remote, (a, b) in zip(self.remotes, self.chunks):
            remote.send(("reset", (self._seeds[a:b], self._options[a:b])))
        results = [remote.recv() for remote in self.remotes]
        obs, reset_infos = zip(*results)
        self.reset_infos = [info for chunk in reset_infos for info in chunk]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(obs)

    def close(self, timeout: float = 30.0) -> None:
        """Close every worker's envs and end the workers.

        After an interrupted ``step_wait`` (Ctrl-C), only the replies still pending are read, so
        a worker whose reply was already read is not waited for; a worker that does not answer or
        exit within ``timeout`` seconds (a pipe left mid-message by the interruption) is terminated.
        """
        if self.closed:
            return
        self.closed = True
        for remote, pending in zip(self.remotes, self._pending):
            try:
                if pending and remote.poll(timeout):
                    remote.recv()
                remote.send(("close", None))
            except (OSError, EOFError, ValueError, pickle.UnpicklingError):  # a worker gone, a garbled reply
                pass
        for process in self.processes:
            process.join(timeout)
            if process.is_alive():
                process.terminate()
                process.join()
        for remote in self.remotes:
            remote.close()

    def _targets(self, indices: Any) -> tuple[list[int], list[tuple[Connection, list[int], list[int]]]]:
        """The sub-envs ``indices`` names, and per worker: (remote, chunk-local indices, their
        positions in that list)."""
        wanted = list(self._get_indices(indices))
        out: list[tuple[Connection, list[int], list[int]]] = []
        for remote, (a, b) in zip(self.remotes, self.chunks):
            positions = [p for p, i in enumerate(wanted) if a <= i < b]
            if positions:
                out.append((remote, [wanted[p] - a for p in positions], positions))
        return wanted, out

    def _gather(self, command: str, make: Callable[[list[int]], Any], indices: Any) -> list[Any]:
        """Send ``(command, make(local indices))`` to every worker concerned; the replies in the order
        of ``indices``."""
        wanted, targets = self._targets(indices)
        for remote, local, _ in targets:
            remote.send((command, make(local)))
        out: list[Any] = [None] * len(wanted)
        for remote, _, positions in targets:
            for p, value in zip(positions, remote.recv()):
                out[p] = value
        return out

    def has_attr(self, attr_name: str) -> bool:
        for remote in self.remotes:
            remote.send(("has_attr", attr_name))
        return all([remote.recv() for remote in self.remotes])

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return self._gather("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        _, targets = self._targets(indices)
        for remote, local, _ in targets:
            remote.send(("set_attr", (attr_name, value, local)))
        for remote, _, _ in targets:
            remote.recv()

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return self._gather(
            "env_method", lambda local: (method_name, method_args, method_kwargs, local), indices
        )

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return self._gather("is_wrapped", lambda local: (wrapper_class, local), indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        for remote in self.remotes:
            remote.send(("render", None))
        return [image for remote in self.remotes for image in remote.recv()]
