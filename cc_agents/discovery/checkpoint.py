"""The checkpoint of a running discovery: its finished nodes and the running nodes' planners.

``discover(..., checkpoint=path)`` rewrites ``path`` atomically after every CEM iteration and after
every node. Called again with the same population, seed, levels, settings and curiosity after an
interruption (Ctrl-C, a kill at any point), it keeps the finished nodes (their experiments rerun
once for the novelty term's distances, which must reproduce their bits), restores every running
node's CEM (generator state, sampling distribution, best plan, history) as it was after its last
finished iteration, and continues: the tree is the one an uninterrupted run gives. (The nodes of
one level may run concurrently, so several can be running.)

The file is JSON: ``format`` (:data:`CHECKPOINT_FORMAT`), ``header`` (what a resumed run must
match), ``nodes`` (the finished nodes, in the tree file's node format) and ``running`` (a list of
the running nodes, each its ``path``, its ``cem`` state and its ``history``; version 1 files hold
one such dict or None there, and are read as well).
"""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cc_agents.cem import CEM
from cc_agents.discovery.tree import (
    TREE_FORMAT,
    TREE_VERSION,
    ExperimentNode,
    ExperimentTree,
    json_ready_history,
)
from cc_agents.io import write_json_atomic

CHECKPOINT_FORMAT = "cc-discovery-checkpoint"
CHECKPOINT_VERSION = 2
READABLE_VERSIONS = (1, 2)


def _same(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True, default=repr) == json.dumps(b, sort_keys=True, default=repr)


@dataclass
class DiscoveryCheckpoint:
    """A discovery's checkpoint file (see the module doc)."""

    path: Path
    header: dict[str, Any]
    finished: dict[str, ExperimentNode] = field(default_factory=dict)
    running: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Node path (or ``"level k"``: a level's shared search, see ``shared_experiments``) -> its
    JSON-ready ``{"path", "cem", "history"}`` after its last finished iteration."""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    @classmethod
    def open(cls, path: str | os.PathLike, header: dict[str, Any]) -> DiscoveryCheckpoint:
        """The checkpoint at ``path``: the saved one if the file exists (its header must equal
        ``header``), else a new, empty one.

        Raises
        ------
        ValueError
            If the file is not a discovery checkpoint or was written by a run with another env,
            population, seed, levels, settings or curiosity (the message names which).
        """
        path = Path(path)
        if not path.exists():
            return cls(path, dict(header))
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"cannot read discovery checkpoint {path}: {error}") from None
        if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a discovery checkpoint (format {CHECKPOINT_FORMAT!r})")
        if data.get("version") not in READABLE_VERSIONS:
            raise ValueError(f"{path}: unsupported checkpoint version {data.get('version')!r}")
        for key, value in header.items():
            if not _same(data["header"].get(key), value):
                raise ValueError(
                    f"cannot resume {path}: its {key} {data['header'].get(key)!r} differs from this run's "
                    f"{value!r} (resume with the same flags)"
                )
        finished: dict[str, ExperimentNode] = {}
        if data["nodes"]:
            tree = ExperimentTree.from_dict(
                {"format": TREE_FORMAT, "version": TREE_VERSION, **header, "nodes": data["nodes"]}
            )
            finished = dict(tree.nodes)
        running = data.get("running") or []
        running = [running] if isinstance(running, dict) else running  # version 1: one node or None
        return cls(path, dict(header), finished, {state["path"]: state for state in running})

    def iterated(
        self, node_path: str, cem: CEM, history: list[dict[str, float]], extra: dict[str, Any] | None = None
    ) -> None:
        """Record that ``node_path``'s CEM finished an iteration (its state now, and JSON-ready
        ``extra`` state of the node's search) and write."""
        state = {"path": node_path, "cem": cem.state_dict(), "history": json_ready_history(history)}
        if extra:
            state["extra"] = extra
        with self._lock:
            self.running[node_path] = state
            self._write()

    def finish(self, node: ExperimentNode) -> None:
        """Record ``node`` as finished (no longer running) and write."""
        with self._lock:
            self.finished[node.path] = node
            self.running.pop(node.path, None)
            self._write()

    def forget(self, key: str) -> None:
        """Drop the running state saved under ``key`` (a level's shared search once all its nodes
        are finished) and write."""
        with self._lock:
            if self.running.pop(key, None) is not None:
                self._write()

    def _write(self) -> None:
        ordered = dict(sorted(self.finished.items(), key=lambda item: (len(item[0]), item[0])))
        nodes = ExperimentTree(**self.header, nodes=ordered).to_dict()["nodes"]
        write_json_atomic(
            self.path,
            {
                "format": CHECKPOINT_FORMAT,
                "version": CHECKPOINT_VERSION,
                "header": self.header,
                "nodes": nodes,
                "running": [self.running[path] for path in sorted(self.running)],
            },
        )

    def running_state(self, node_path: str) -> dict[str, Any] | None:
        """The saved CEM state and history of ``node_path`` if it was running (else None)."""
        saved = self.running.get(node_path)
        if saved is None:
            return None
        history = [{k: (-float("inf") if v is None else v) for k, v in h.items()} for h in saved["history"]]
        return {"cem": saved["cem"], "history": history, "extra": saved.get("extra", {})}

