"""The experiment tree: its nodes, the binary codes they give, and its JSON file."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.io import write_json_atomic
from cc_envs.curiosity import ClusterModel, CuriosityResult
from cc_envs.factors import FactorValue

TREE_FORMAT = "causal-curiosity/experiment-tree"
TREE_VERSION = 3
"""Version 3 records the simulator the tree was discovered on; version 2 names the graded code's
definition (:data:`GRADED_CODE`). Version 1 and 2 files load as they are: their nodes hold
everything the graded code needs (the centres and the metric), and their simulator is the one
their env ran on then, its class's default (pybullet for the TriFinger envs)."""
READABLE_VERSIONS = (1, 2, 3)
GRADED_CODE = "rms-centre-distance/1"
"""The graded code of this version (:meth:`~cc_envs.curiosity.ClusterModel.grade`)."""
GRADED_NOT_SPLIT = 0.0
"""The graded value below a node that was not split: never a real graded value, which is 0 only
where an outcome equals both centres (:meth:`~cc_envs.curiosity.ClusterModel.grade`)."""


@dataclass
class ExperimentNode:
    """One experiment of the tree.

    Attributes
    ----------
    path
        Bits leading to this node from the root (``""`` is the root, ``"01"`` the second level).
    env_indices
        Population indices of the envs in this node.
    plan
        (horizon, action_dim) the discovered plan, or None if the node was not split.
    action_repeat
        Env steps each action of the plan is held.
    features
        Feature names the clustering model compares.
    model
        Assigns a new trajectory's features to bit 0 or 1 (None if not split).
    bits
        (n,) the bit of each env of ``env_indices``.
    score
        Curiosity score of the plan.
    score_history
        Per CEM iteration: best score, elite mean, best so far.
    """

    path: str
    env_indices: list[int]
    plan: np.ndarray | None = None
    action_repeat: int = 1
    features: tuple[str, ...] = ()
    model: ClusterModel | None = None
    bits: np.ndarray | None = None
    score: float = -math.inf
    score_history: list[dict[str, float]] | None = None

    @property
    def level(self) -> int:
        """Depth of the node (the root is 0)."""
        return len(self.path)

    @property
    def is_split(self) -> bool:
        """Whether an experiment split this node."""
        return self.plan is not None

    def record_split(
        self,
        plan: np.ndarray,
        action_repeat: int,
        features: tuple[str, ...],
        outcome: CuriosityResult,
        score: float,
        score_history: list[dict[str, float]],
    ) -> None:
        """Record the experiment that split this node: its plan, how it was run and compared, and
        what it gave (``outcome``'s clustering model and labels, the plan's score)."""
        self.plan, self.action_repeat, self.features = plan, int(action_repeat), tuple(features)
        self.model, self.bits = outcome.model, outcome.labels
        self.score, self.score_history = float(score), score_history

    def children(self) -> list[ExperimentNode]:
        """The two (not yet searched) nodes below a split node: its envs of bit 0 and of bit 1."""
        if self.bits is None:
            raise ValueError(f"node {self.path or 'root'!r} was not split: it has no children")
        return [
            ExperimentNode(
                path=self.path + str(bit),
                env_indices=[i for i, b in zip(self.env_indices, self.bits) if b == bit],
            )
            for bit in (0, 1)
        ]


def finite_or_none(value: float) -> float | None:
    """``value`` for JSON: None for -inf (a degenerate split) and other non-finite values."""
    return float(value) if math.isfinite(value) else None


def json_ready_history(history: list[dict[str, float]] | None) -> list[dict[str, Any]]:
    """A CEM score history with its non-finite floats as None."""
    return [
        {k: finite_or_none(v) if isinstance(v, float) else v for k, v in h.items()} for h in history or []
    ]


def format_code(code: np.ndarray) -> str:
    """A binary code as text, ``-`` where the env's node was not split (e.g. ``"01-"``)."""
    return "".join("-" if b < 0 else str(int(b)) for b in code)


class ExperimentTree:
    """The binary tree of experiments; ``codes`` holds the binary code of every env.

    Parameters
    ----------
    env_id, env_kwargs, frame_skip
        The env the experiments were discovered on (``infer`` checks them).
    simulator
        The simulator it ran on (``infer`` and ``CausalCode`` check it); None: the one ``env_id``
        with ``env_kwargs`` runs on (:func:`cc_envs.core.simulator_of`).
    factors
        Ground-truth factors of the population, in population order.
    levels
        Depth of the tree.
    seed
        Seed of the discovery.
    settings, curiosity
        The discovery settings and curiosity configuration, as dicts.
    nodes
        Path -> node.
    """

    def __init__(
        self,
        env_id: str,
        env_kwargs: Mapping[str, Any],
        frame_skip: int | None,
        factors: list[dict[str, FactorValue]],
        levels: int,
        seed: int,
        settings: Mapping[str, Any],
        curiosity: Mapping[str, Any],
        nodes: Mapping[str, ExperimentNode],
        simulator: str | None = None,
    ) -> None:
        from cc_envs.core import simulator_of

        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.simulator = simulator_of(env_id, **self.env_kwargs) if simulator is None else simulator
        self.frame_skip = frame_skip
        self.factors = factors
        self.levels = levels
        self.seed = seed
        self.settings = dict(settings)
        self.curiosity = dict(curiosity)
        self.nodes: dict[str, ExperimentNode] = dict(nodes)

    @property
    def root(self) -> ExperimentNode:
        """The first experiment, over the whole population."""
        return self.nodes[""]

    @property
    def codes(self) -> np.ndarray:
        """(N, levels) int64: each env's bits, -1 from the level where its node was not split."""
        codes = np.full((len(self.factors), self.levels), -1, dtype=np.int64)
        for node in self.nodes.values():
            if node.bits is not None and node.level < self.levels:
                codes[node.env_indices, node.level] = node.bits
        return codes

    def assign(self, trajectories_by_node: Mapping[str, np.ndarray], graded: bool = False) -> np.ndarray:
        """Codes (M, levels) of M envs from their trajectories under each node's experiment.

        Parameters
        ----------
        trajectories_by_node
            Node path -> (M, T, F) features of all M envs under that node's plan (the node's
            ``features``). Only the nodes some env reaches are needed.
        graded
            Return the graded values (float64, :data:`GRADED_NOT_SPLIT` below an unsplit node;
            their signs are the bits) instead of the bits (int64, -1 below an unsplit node).

        Raises
        ------
        ValueError
            If a reached node's trajectories are missing or of the wrong shape.
        """
        bits, values = self.assign_both(trajectories_by_node)
        return values if graded else bits

    def assign_both(self, trajectories_by_node: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The bits and the graded values (both (M, levels)) of :meth:`assign`, in one pass."""
        if "" not in trajectories_by_node:
            raise ValueError("trajectories_by_node needs the root experiment's trajectories (path '')")
        m = len(trajectories_by_node[""])
        codes = np.full((m, self.levels), -1, dtype=np.int64)
        values = np.full((m, self.levels), GRADED_NOT_SPLIT, dtype=np.float64)
        paths = [""] * m
        for level in range(self.levels):
            for path in sorted(set(paths)):
                node = self.nodes.get(path)
                if node is None or not node.is_split:
                    continue
                if path not in trajectories_by_node:
                    raise ValueError(f"envs reach node {path!r} but its trajectories are missing")
                x = np.asarray(trajectories_by_node[path])
                if x.shape[0] != m:
                    raise ValueError(f"node {path!r}: trajectories for {x.shape[0]} envs, expected {m}")
                members = [i for i in range(m) if paths[i] == path]
                assert node.model is not None  # a split node has its clustering model
                bits, graded = node.model.grade(x[members])
                codes[members, level] = bits
                values[members, level] = graded
                for i, bit in zip(members, bits):
                    paths[i] = path + str(int(bit))
        return codes, values

    def __repr__(self) -> str:
        split = sum(node.is_split for node in self.nodes.values())
        envs, levels = len(self.factors), self.levels
        return f"ExperimentTree({self.env_id}, {envs} envs, {levels} levels, {split} experiments)"

    # -- persistence ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of the whole tree (floats exact; -inf scores as null)."""
        nodes = []
        for node in self.nodes.values():
            nodes.append(
                {
                    "path": node.path,
                    "env_indices": list(map(int, node.env_indices)),
                    "plan": node.plan.tolist() if node.plan is not None else None,
                    "action_repeat": node.action_repeat,
                    "features": list(node.features),
                    "model": node.model.to_dict() if node.model is not None else None,
                    "bits": node.bits.tolist() if node.bits is not None else None,
                    "score": finite_or_none(node.score),
                    "score_history": json_ready_history(node.score_history),
                }
            )
        return {
            "format": TREE_FORMAT,
            "version": TREE_VERSION,
            "graded_code": GRADED_CODE,
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "simulator": self.simulator,
            "frame_skip": self.frame_skip,
            "factors": self.factors,
            "levels": self.levels,
            "seed": self.seed,
            "settings": self.settings,
            "curiosity": self.curiosity,
            "nodes": nodes,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the tree as JSON, atomically (a temporary file renamed into place)."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> ExperimentTree:
        """Read a tree written by :meth:`save`.

        Raises
        ------
        ValueError
            If the file is not valid JSON, not an experiment tree, of another version, or
            malformed (the message names the file and the problem).
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"cannot read experiment tree {path}: {error}") from None
        try:
            return cls.from_dict(data)
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise ValueError(f"corrupt experiment tree {path}: {error!r}") from None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ExperimentTree:
        """Inverse of :meth:`to_dict`; raises ``ValueError``/``KeyError`` for malformed data."""
        if not isinstance(data, Mapping) or data.get("format") != TREE_FORMAT:
            raise ValueError(f"not an experiment tree (format must be {TREE_FORMAT!r})")
        if data.get("version") not in READABLE_VERSIONS:
            raise ValueError(
                f"unsupported tree version {data.get('version')!r}; this is version {TREE_VERSION} "
                f"(it reads versions {READABLE_VERSIONS})"
            )
        if data.get("graded_code", GRADED_CODE) != GRADED_CODE:
            raise ValueError(f"unknown graded code {data['graded_code']!r}; this version has {GRADED_CODE!r}")
        factors = list(data["factors"])
        levels = int(data["levels"])
        nodes = {}
        for raw in data["nodes"]:
            indices = [int(i) for i in raw["env_indices"]]
            if any(i < 0 or i >= len(factors) for i in indices):
                raise ValueError(f"node {raw['path']!r} has env indices outside the population")
            bits = None if raw["bits"] is None else np.asarray(raw["bits"], dtype=np.int64)
            if bits is not None and (bits.shape != (len(indices),) or not np.isin(bits, (0, 1)).all()):
                raise ValueError(f"node {raw['path']!r}: bits must be one 0/1 per env")
            plan = None if raw["plan"] is None else np.asarray(raw["plan"], dtype=np.float64)
            if plan is not None and (plan.ndim != 2 or not np.isfinite(plan).all()):
                raise ValueError(f"node {raw['path']!r}: plan must be a finite (H, act_dim) array")
            score = raw["score"]
            node = ExperimentNode(
                path=str(raw["path"]),
                env_indices=indices,
                plan=plan,
                action_repeat=int(raw["action_repeat"]),
                features=tuple(raw["features"]),
                model=None if raw["model"] is None else ClusterModel.from_dict(raw["model"]),
                bits=bits,
                score=-math.inf if score is None else float(score),
                score_history=[
                    {k: (-math.inf if v is None else v) for k, v in h.items()} for h in raw["score_history"]
                ],
            )
            if set(node.path) - {"0", "1"}:
                raise ValueError(f"node path {node.path!r} must be made of 0 and 1")
            nodes[node.path] = node
        if "" not in nodes:
            raise ValueError("the tree has no root node")
        return cls(
            env_id=str(data["env_id"]),
            env_kwargs=dict(data["env_kwargs"]),
            simulator=data.get("simulator"),
            frame_skip=data["frame_skip"],
            factors=factors,
            levels=levels,
            seed=int(data["seed"]),
            settings=dict(data["settings"]),
            curiosity=dict(data["curiosity"]),
            nodes=nodes,
        )
