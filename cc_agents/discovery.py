"""Experiment discovery (the paper's Algorithm 1) and the experiment tree it builds.

:func:`discover` runs the CEM planner with the causal-curiosity score as its objective: it finds
an open-loop plan whose outcome splits the population in two, assigns each env a bit, and (for
``levels > 1``) recurses into each half with a new experiment. The result is an
:class:`ExperimentTree`: per node the plan, the clustering model, the envs and their bits.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.cem import CEM
from cc_envs.curiosity import CausalCuriosity, ClusterModel
from cc_envs.curiosity.curiosity import CuriosityResult, curiosity_features
from cc_envs.curiosity.distances import pairwise_distances
from cc_envs.curiosity.scores import neighbour_agreement, neighbourhood_dependence, silhouette_score
from cc_envs.factors import FactorValue
from cc_envs.features import validate_features
from cc_envs.population import Population

TREE_FORMAT = "causal-curiosity/experiment-tree"
TREE_VERSION = 1


@dataclass(frozen=True)
class DiscoverySettings:
    """Settings of :func:`discover`. A field left None takes the env's ``experiment_defaults``, else
    the paper's (appendix: horizon 6, 30 plans, top 10 %, 10 iterations). TriFinger's defaults are
    6 actions x 33 steps (the paper's code); the MuJoCo walkers' are the paper's MuJoCo code: 10
    actions x 5 steps, 10 plans, one iteration.
    """

    horizon: int | None = None
    action_repeat: int | None = None
    num_plans: int | None = None
    elite_fraction: float | None = None
    iterations: int | None = None
    refit: str = "uniform"
    widening: float | str = 1.35
    min_split_size: int = 4
    """Nodes with fewer envs are not split (their envs carry -1 from that level on)."""
    novelty: float = 1.0
    """Weight of the novelty term below the root (0: off, every node scored like the root). A node
    below the root scores a plan by the silhouette of its split minus ``novelty`` x how much the
    ``novelty_reference`` already shows the *same* split (``novelty_measure``, clipped at 0): a
    split along a factor that is already known -- isolated above and still varying inside the
    node -- is worth little, one along a new factor is worth its full silhouette. Both terms are
    scale-free, hence the silhouette whatever the curiosity's score (the root keeps the
    curiosity's score). Measured on SizeMass (2 levels, 5 seeds, README): without it, the block
    height at rest (size / 2) makes most children split by size again."""
    novelty_reference: str = "rest"
    """What the novelty term compares a split with: ``"rest"`` (the population left still for as
    long as an experiment lasts, i.e. what passive observation shows: the robot holds
    ``population.rest_action``) or ``"ancestors"`` (each ancestor's experiment). An ancestor's
    experiment may show more than the factor it isolated (ShapeSizeMass: the rolling that isolates
    shape also shows mass), and ``"ancestors"`` then discounts that factor below it too; on
    ShapeSizeMass (5 seeds, README) ``"ancestors"`` isolated mass in 4 of 20 level-2 nodes."""
    novelty_measure: str = "dependence"
    """How much the reference already shows a split. ``"dependence"``: the correlation ratio of the
    split with the reference's ``min_size``-neighbourhoods (see ``neighbourhood_dependence``); it
    charges any change of the split's proportion from one neighbourhood to another, so also a mass
    split whose threshold moves with the size the reference shows, and is 0 only for a split
    independent of what the reference shows. ``"neighbours"``: 2 x the balanced agreement of each
    env's bit with its ``min_size`` nearest neighbours' - 1 (see ``neighbour_agreement``), which
    sees splits the reference determines but not a moving threshold. ``"silhouette"``: the split's
    silhouette on the reference's distances, which only sees a split that forms two clusters there
    (not e.g. the middle of three sizes against the other two)."""

    def resolved(self, population: Population) -> DiscoverySettings:
        """Fill the None fields from the env's experiment defaults, else the paper's."""
        defaults = population.experiment_defaults
        if not (isinstance(self.novelty, (int, float)) and math.isfinite(self.novelty) and self.novelty >= 0):
            raise ValueError(f"novelty must be a finite number >= 0, got {self.novelty!r}")
        choices = {"novelty_reference": NOVELTY_REFERENCES, "novelty_measure": NOVELTY_MEASURES}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; choose one of {allowed}")
        filled = {}
        for name, cast in _ENV_DEFAULTED.items():
            value = getattr(self, name)
            if value is None:
                value = getattr(defaults, name)
            filled[name] = cast(value)
        return replace(self, **filled)


NOVELTY_RESOLUTION = 1e-5
"""Reference distances up to this fraction of the scored experiment's mean distance count as equal
(0): the neighbourhood measures only rank distances, and a residue far below anything the
experiment does is not something the reference shows. At rest a cube and a sphere of one size
settle 0.15 mm apart (distance 2.4e-7) and blocks 1 cm apart in size 5 mm apart in height
(8.5e-3); experiments that move blocks have mean distances of about 0.1-30."""
NOVELTY_MEASURES = ("dependence", "neighbours", "silhouette")
NOVELTY_REFERENCES = ("rest", "ancestors")

_PAPER_DEFAULTS: dict[str, Any] = {
    "horizon": 6,
    "action_repeat": 1,
    "num_plans": 30,
    "elite_fraction": 0.1,
    "iterations": 10,
}
_ENV_DEFAULTED = {
    "horizon": int,
    "action_repeat": int,
    "num_plans": int,
    "elite_fraction": float,
    "iterations": int,
}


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
    ) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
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
            if node.is_split and node.level < self.levels:
                codes[node.env_indices, node.level] = node.bits
        return codes

    def assign(self, trajectories_by_node: Mapping[str, np.ndarray]) -> np.ndarray:
        """Codes (M, levels) of M envs from their trajectories under each node's experiment.

        Parameters
        ----------
        trajectories_by_node
            Node path -> (M, T, F) features of all M envs under that node's plan (the node's
            ``features``). Only the nodes some env reaches are needed.

        Raises
        ------
        ValueError
            If a reached node's trajectories are missing or of the wrong shape.
        """
        if "" not in trajectories_by_node:
            raise ValueError("trajectories_by_node needs the root experiment's trajectories (path '')")
        m = len(trajectories_by_node[""])
        codes = np.full((m, self.levels), -1, dtype=np.int64)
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
                bits = node.model.assign(x[members])
                codes[members, level] = bits
                for i, bit in zip(members, bits):
                    paths[i] = path + str(int(bit))
        return codes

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
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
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
        if data.get("version") != TREE_VERSION:
            raise ValueError(
                f"unsupported tree version {data.get('version')!r}; this is version {TREE_VERSION}"
            )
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
            frame_skip=data["frame_skip"],
            factors=factors,
            levels=levels,
            seed=int(data["seed"]),
            settings=dict(data["settings"]),
            curiosity=dict(data["curiosity"]),
            nodes=nodes,
        )


def write_json_atomic(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as JSON to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=1, allow_nan=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _node_rng(seed: int, path: str) -> np.random.Generator:
    # Every node's planner is seeded from the tree seed and the node's position only, so a node's
    # result does not depend on the order in which nodes are run.
    return np.random.default_rng([seed, len(path), int(path, 2) if path else 0])


ProgressFactory = Callable[[str, int], Any]


def discover(
    population: Population,
    levels: int = 1,
    seed: int = 0,
    curiosity: CausalCuriosity | None = None,
    progress: bool | ProgressFactory = True,
    resume: ExperimentTree | None = None,
    **settings: Any,
) -> ExperimentTree:
    """Discover experiments that split ``population`` by its causal factors (Algorithm 1).

    Parameters
    ----------
    population
        The environments (at least 2), e.g. ``make_population("CausalMass-v0")``.
    levels
        Depth of the tree: 1 is one experiment for the whole population.
    seed
        Seeds every node's CEM (results are reproducible for any number of workers).
    curiosity
        Metric, clustering, score and features (default :class:`CausalCuriosity`; features
        default to the env's ``default_curiosity_features``).
    progress
        Show a progress bar per experiment (tqdm), or a callable ``(description, total)`` that
        returns an object with ``update(n)``, ``set_postfix_str(s)`` and ``close()``.
    resume
        A shallower tree from the same population, seed, settings and curiosity to deepen to
        ``levels``: its nodes are kept and only the deeper levels are searched. Its experiments are
        rerun once (for the novelty term's distances) and must reproduce its bits. Since every
        node's planner is seeded by its path, the result equals a run from scratch.
    **settings
        Fields of :class:`DiscoverySettings` (``num_plans``, ``iterations``, ``horizon``, ...).

    Raises
    ------
    ValueError
        For unknown settings, ``levels < 1``, an unknown feature name, or a ``resume`` tree that
        does not match the population, seed, settings or curiosity, or is deeper than ``levels``.
    """
    known = {f.name for f in fields(DiscoverySettings)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ValueError(f"unknown discovery setting(s) {unknown}; known: {sorted(known)}")
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 1:
        raise ValueError(f"levels must be an int >= 1, got {levels!r}")
    config = DiscoverySettings(**settings).resolved(population)
    curiosity = curiosity or CausalCuriosity()
    features = validate_features(
        curiosity_features(curiosity, population.default_curiosity_features),
        population.observation_slices,
        population.derived_features,
    )
    if config.min_split_size < 2 * curiosity.min_cluster_size:
        raise ValueError(
            f"min_split_size {config.min_split_size} cannot hold two clusters of min_cluster_size "
            f"{curiosity.min_cluster_size}"
        )
    action_space = population.single_action_space
    nodes: dict[str, ExperimentNode] = {}
    # Path -> (env indices, distances of its chosen experiment): the novelty term's ancestors.
    experiments: dict[str, tuple[list[int], np.ndarray]] = {}
    frontier = [ExperimentNode(path="", env_indices=list(range(population.num_envs)))]
    start = 0
    if resume is not None:
        _check_resumable(resume, population, levels, seed, config, curiosity)
        nodes, experiments, frontier = _resumed(resume, population, curiosity, features)
        start = resume.levels
    rest = None  # (N, N) distances of the population left still, when the novelty term uses them
    if config.novelty_reference == "rest" and config.novelty > 0 and levels > 1:
        plan = np.broadcast_to(population.rest_action, (1, config.horizon, action_space.shape[0]))
        still = population.rollout(plan, config.action_repeat).features(features)[0]
        rest = pairwise_distances(still, curiosity.metric, curiosity.gamma)
    for _ in range(start, levels):
        next_frontier = []
        for node in frontier:
            nodes[node.path] = node
            if len(node.env_indices) < config.min_split_size:
                continue
            if rest is not None:
                ancestors = [rest[np.ix_(node.env_indices, node.env_indices)]] if node.path else []
            else:
                ancestors = [
                    _restrict(*experiments[node.path[:k]], node.env_indices) for k in range(len(node.path))
                ]
            distances = _run_experiment(
                population, node, config, curiosity, features, action_space, seed, progress, ancestors
            )
            experiments[node.path] = (node.env_indices, distances)
            next_frontier.extend(_children(node))
        frontier = next_frontier
    return ExperimentTree(
        env_id=population.env_id,
        env_kwargs=population.env_kwargs,
        frame_skip=population.frame_skip,
        factors=[dict(f) for f in population.factors],
        levels=int(levels),
        seed=int(seed),
        settings=asdict(config),
        curiosity=curiosity.to_dict(),
        nodes=nodes,
    )


def _check_resumable(
    tree: ExperimentTree,
    population: Population,
    levels: int,
    seed: int,
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
) -> None:
    def same(a: Any, b: Any) -> bool:
        return json.dumps(a, sort_keys=True, default=repr) == json.dumps(b, sort_keys=True, default=repr)

    checks = [
        ("env id", tree.env_id, population.env_id),
        ("env kwargs", tree.env_kwargs, population.env_kwargs),
        ("frame_skip", tree.frame_skip, population.frame_skip),
        ("factors", tree.factors, [dict(f) for f in population.factors]),
        ("seed", tree.seed, int(seed)),
        ("settings", tree.settings, asdict(config)),
        ("curiosity", tree.curiosity, curiosity.to_dict()),
    ]
    for name, saved, given in checks:
        if not same(saved, given):
            raise ValueError(f"cannot resume: the tree's {name} {saved!r} differs from this run's {given!r}")
    if tree.levels > levels:
        raise ValueError(f"cannot resume a {tree.levels}-level tree to {levels} levels")


def _resumed(
    tree: ExperimentTree,
    population: Population,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
) -> tuple[dict[str, ExperimentNode], dict[str, tuple[list[int], np.ndarray]], list[ExperimentNode]]:
    """The kept nodes, each split node's distances (its experiment rerun) and the next frontier."""
    nodes = {path: node for path, node in tree.nodes.items() if node.level < tree.levels}
    experiments: dict[str, tuple[list[int], np.ndarray]] = {}
    frontier = []
    for path, node in sorted(nodes.items(), key=lambda item: (len(item[0]), item[0])):
        if not node.is_split:
            continue
        rerun = population.rollout(node.plan, node.action_repeat, indices=node.env_indices)
        outcome = curiosity.evaluate(rerun.features(features)[0])
        if not np.array_equal(outcome.labels, node.bits):
            raise ValueError(f"cannot resume: node {path or 'root'!r} no longer reproduces its bits")
        experiments[path] = (node.env_indices, outcome.distances)
        if node.level == tree.levels - 1:
            frontier.extend(_children(node))
    return nodes, experiments, frontier


def _children(node: ExperimentNode) -> list[ExperimentNode]:
    """The two (not yet searched) nodes below a split node: its envs of bit 0 and of bit 1."""
    return [
        ExperimentNode(
            path=node.path + str(bit),
            env_indices=[i for i, b in zip(node.env_indices, node.bits) if b == bit],
        )
        for bit in (0, 1)
    ]


def _restrict(indices: list[int], distances: np.ndarray, members: list[int]) -> np.ndarray:
    position = {env: i for i, env in enumerate(indices)}
    rows = [position[env] for env in members]
    return distances[np.ix_(rows, rows)]


def novelty_score(
    outcome: CuriosityResult,
    ancestors: list[np.ndarray],
    weight: float,
    min_size: int,
    measure: str = "dependence",
) -> float:
    """The score of a split below the root with the novelty term (see ``DiscoverySettings.novelty``).

    Parameters
    ----------
    outcome
        The curiosity's result for one plan at the node (its labels and (n, n) distances).
    ancestors
        (n, n) distances of each reference among the node's n envs (the rest rollout, or each
        ancestor's experiment); the one that shows the split most counts. Distances up to
        ``NOVELTY_RESOLUTION`` x the mean of ``outcome.distances`` count as 0.
    weight
        ``novelty``; 0 returns ``outcome.score`` unchanged.
    min_size
        The node's smallest non-degenerate cluster (also the neighbourhood size of
        ``"dependence"`` and ``"neighbours"``).
    measure
        ``novelty_measure``: how much a reference already shows the split.

    Raises
    ------
    ValueError
        For an unknown ``measure``.
    """
    if weight == 0 or not ancestors:
        return outcome.score
    own = silhouette_score(outcome.distances, outcome.labels, min_size)
    if not math.isfinite(own):
        return own
    n = len(outcome.labels)
    resolution = NOVELTY_RESOLUTION * outcome.distances[np.triu_indices(n, 1)].mean()
    ancestors = [np.where(d <= resolution, 0.0, d) for d in ancestors]
    if measure == "neighbours":
        seen = max(2.0 * neighbour_agreement(d, outcome.labels, min_size) - 1.0 for d in ancestors)
    elif measure == "dependence":
        seen = max(neighbourhood_dependence(d, outcome.labels, min_size) for d in ancestors)
    elif measure == "silhouette":
        seen = max(silhouette_score(d, outcome.labels, 1) for d in ancestors)
    else:
        raise ValueError(f"unknown novelty_measure {measure!r}; choose one of {NOVELTY_MEASURES}")
    return own - weight * max(seen, 0.0)


def _run_experiment(
    population: Population,
    node: ExperimentNode,
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
    action_space: Any,
    seed: int,
    progress: bool | ProgressFactory,
    ancestors: list[np.ndarray],
) -> np.ndarray:
    """Run the node's CEM and fill in its plan, bits and model; returns the chosen plan's distances."""
    min_size = curiosity.min_size(len(node.env_indices))
    cem = CEM(
        action_dim=action_space.shape[0],
        horizon=config.horizon,
        num_plans=config.num_plans,
        elite_fraction=config.elite_fraction,
        iterations=config.iterations,
        refit=config.refit,
        widening=config.widening,
        low=action_space.low,
        high=action_space.high,
        seed=_node_rng(seed, node.path),
    )

    def objective(plans: np.ndarray) -> np.ndarray:
        trajectories = population.rollout(plans, config.action_repeat, indices=node.env_indices)
        x = trajectories.features(features)
        return np.array(
            [
                novelty_score(
                    curiosity.evaluate(x[p]), ancestors, config.novelty, min_size, config.novelty_measure
                )
                for p in range(len(plans))
            ]
        )

    bar = _progress_bar(
        progress, f"experiment {node.path or 'root'} ({len(node.env_indices)} envs)", cem.iterations
    )

    def callback(iteration: int, entry: dict[str, float]) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"best {entry['best_so_far']:.4g}")

    try:
        result = cem.optimize(objective, callback=callback)
    finally:
        if bar is not None:
            bar.close()
    # Re-run the best plan once (deterministic) for its labels and clustering model.
    best = population.rollout(result.best_plan, config.action_repeat, indices=node.env_indices)
    outcome = curiosity.evaluate(best.features(features)[0])
    node.plan = result.best_plan
    node.action_repeat = config.action_repeat
    node.features = features
    node.model = outcome.model
    node.bits = outcome.labels
    node.score = novelty_score(outcome, ancestors, config.novelty, min_size, config.novelty_measure)
    node.score_history = result.history
    return outcome.distances


def _progress_bar(progress: bool | ProgressFactory, description: str, total: int) -> Any:
    if progress is False or progress is None:
        return None
    if callable(progress) and progress is not True:
        return progress(description, total)
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="iter", leave=True)
