"""The discovery loop (the paper's Algorithm 1): one CEM search per node, level by level.

:func:`discover` runs the CEM planner with the causal-curiosity score as its objective: it finds
an open-loop plan whose outcome splits the population in two, assigns each env a bit, and (for
``levels > 1``) recurses into each half with a new experiment. A node whose best plan still gives
a degenerate split (no plan told its envs apart) is left unsplit, like a node below
``min_split_size``: its envs carry -1 from its level on. With ``rest_first``, a node below no
split the rest shows takes the rest rollout's split instead of a search. With
``shared_experiments``, the nodes of a level below the root that search share one CEM: one
experiment per level. A shallower saved tree can be deepened (``resume``) with the same result as
a run from scratch.

Where the population's rollouts go to workers (a process pool, Ray, Dask), the nodes of one level
are searched at once, a thread each, so that their rollouts share the workers; every node's
planner is seeded by its path and its novelty term sees only its ancestors, so the tree is the one
a node-by-node run gives.
"""

from __future__ import annotations

import functools
import json
import math
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import fields
from typing import Any

import numpy as np

from cc_agents.cem import CEM, CEMResult
from cc_agents.discovery.checkpoint import DiscoveryCheckpoint
from cc_agents.discovery.consensus import consensus_choice, crossing_charge, support_choice
from cc_agents.discovery.novelty import at_resolution, balance_charge, novelty_score
from cc_agents.discovery.settings import REST_SHOWN, DiscoverySettings
from cc_agents.discovery.tree import ExperimentNode, ExperimentTree
from cc_agents.progress import ProgressFactory, progress_bar
from cc_envs.checks import check_int
from cc_envs.curiosity import CausalCuriosity
from cc_envs.curiosity.curiosity import curiosity_features
from cc_envs.curiosity.scores import neighbourhood_dependence
from cc_envs.features import validate_features
from cc_envs.population import Population

ExperimentDistances = dict[str, tuple[list[int], np.ndarray]]
"""Node path -> (its env indices, the (n, n) distances of its chosen experiment)."""


def discover(
    population: Population,
    levels: int = 1,
    seed: int = 0,
    curiosity: CausalCuriosity | None = None,
    progress: bool | ProgressFactory = True,
    resume: ExperimentTree | None = None,
    checkpoint: str | os.PathLike | None = None,
    executor: Executor | None = None,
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
    checkpoint
        A file rewritten atomically after every CEM iteration and every node
        (:mod:`~cc_agents.discovery.checkpoint`). If it exists, the run resumes from it -- the
        finished nodes kept, the running node's planner restored -- and gives the tree an
        uninterrupted run gives; it must come from a run with the same population, seed, levels,
        settings and curiosity.
    executor
        Run this discovery's rollouts on a :class:`concurrent.futures.Executor` (Ray's
        :class:`~cc_envs.executors.RayExecutor`, :func:`~cc_envs.executors.dask_executor`, a pool)
        instead of the population's own engine (:meth:`Population.executing_on`); the same tree.
    **settings
        Fields of :class:`DiscoverySettings` (``novelty``, ``min_split_size``, ``cem``, ...) and CEM
        settings by name (``num_plans``, ``iterations``, ``horizon``, ...), which override the
        population's ``experiment_defaults`` (see :meth:`DiscoverySettings.for_population`).

    Raises
    ------
    ValueError
        For unknown or invalid settings, ``levels < 1``, an unknown feature name, a ``resume``
        tree that does not match the population, seed, settings or curiosity, or is deeper than
        ``levels``, a ``checkpoint`` of another run, or both ``resume`` and ``checkpoint``.
    """
    with population.executing_on(executor):
        return Discovery(population, levels, seed, curiosity, progress, **settings).run(resume, checkpoint)


class Discovery:
    """One run of :func:`discover`, its state on ``self``: the settings, the nodes found so far, the
    distances of their experiments (the novelty term's references), the rest rollout, the checkpoint.

    :meth:`run` searches the tree level by level (:meth:`search_level`): each node is split by the
    rest rollout (``rest_first``, :meth:`split_at_rest`), by a level's shared experiment
    (``shared_experiments``, :meth:`run_shared_experiment`) or by its own CEM search
    (:meth:`run_experiment`), and every finished node goes to the checkpoint (:meth:`finished`).
    """

    def __init__(
        self,
        population: Population,
        levels: int = 1,
        seed: int = 0,
        curiosity: CausalCuriosity | None = None,
        progress: bool | ProgressFactory = True,
        **settings: Any,
    ) -> None:
        self.config = DiscoverySettings.for_population(population, **settings)
        self.levels = check_int("levels", levels, 1)
        self.population, self.seed, self.progress = population, seed, progress
        self.curiosity = curiosity = curiosity or CausalCuriosity()
        self.features = validate_features(
            curiosity_features(curiosity, population.default_curiosity_features),
            population.observation_slices,
            population.derived_features,
        )
        if self.config.min_split_size < 2 * curiosity.min_cluster_size:
            raise ValueError(
                f"min_split_size {self.config.min_split_size} cannot hold two clusters of min_cluster_size "
                f"{curiosity.min_cluster_size}"
            )
        self.nodes: dict[str, ExperimentNode] = {}
        self.experiment_distances: ExperimentDistances = {}
        self.saved: DiscoveryCheckpoint | None = None
        # The population left still -- (N, T, F) features, (N, N) distances -- when the novelty term
        # or rest_first uses it (run() rolls it out).
        self.rest_features: np.ndarray | None = None
        self.rest_distances: np.ndarray | None = None
        config = self.config
        self.rest_novelty = (
            config.novelty_reference in ("rest", "rest_shown") and config.novelty > 0 and self.levels > 1
        )
        # Where the rollouts go to workers, a level's nodes are searched at once, a thread each.
        self.concurrent = population.engine.backend in ("executor", "processes")

    # -- the run -----------------------------------------------------------------------------------
    def run(
        self, resume: ExperimentTree | None = None, checkpoint: str | os.PathLike | None = None
    ) -> ExperimentTree:
        """Search every level from the root (or from a shallower ``resume`` tree, or the state of a
        ``checkpoint`` file) and return the tree (see :func:`discover`)."""
        frontier = [ExperimentNode(path="", env_indices=list(range(self.population.num_envs)))]
        start = 0
        if checkpoint is not None:
            if resume is not None:
                raise ValueError("pass resume (a shallower tree) or checkpoint, not both")
            self.saved = DiscoveryCheckpoint.open(checkpoint, self.header())
        if resume is not None:
            _check_resumable(resume, self.population, self.levels, self.seed, self.config, self.curiosity)
            self.nodes, self.experiment_distances, frontier = _resumed(
                resume, self.population, self.curiosity, self.features
            )
            start = resume.levels
        if self.rest_novelty or self.config.rest_first:
            plan = _rest_plan(self.population, self.config)
            repeat = self.config.experiment.action_repeat
            self.rest_features = self.population.rollout_features(plan, self.features, repeat)[0]
            self.rest_distances = self.curiosity.distances(self.rest_features)
        for level in range(start, self.levels):
            self.search_level(level, self.pending(frontier))
            frontier = [child for node in frontier if node.is_split for child in node.children()]
        return self.tree()

    def header(self) -> dict[str, Any]:
        """What a checkpoint must match to be resumed by this run."""
        population = self.population
        return {
            "env_id": population.env_id,
            "env_kwargs": population.env_kwargs,
            "frame_skip": population.frame_skip,
            "factors": [dict(f) for f in population.factors],
            "levels": self.levels,
            "seed": int(self.seed),
            "settings": self.config.to_dict(),
            "curiosity": self.curiosity.to_dict(),
        }

    def tree(self) -> ExperimentTree:
        """The tree of the nodes found so far."""
        population = self.population
        return ExperimentTree(
            env_id=population.env_id,
            env_kwargs=population.env_kwargs,
            frame_skip=population.frame_skip,
            factors=[dict(f) for f in population.factors],
            levels=self.levels,
            seed=int(self.seed),
            settings=self.config.to_dict(),
            curiosity=self.curiosity.to_dict(),
            nodes=self.nodes,
        )

    def pending(self, frontier: list[ExperimentNode]) -> list[ExperimentNode]:
        """The frontier's nodes that need a search: not finished before an interruption (those are
        taken from the checkpoint, in place) and large enough to split."""
        pending = []
        for k, node in enumerate(frontier):
            if self.saved is not None and node.path in self.saved.finished:  # done before the interruption
                node = frontier[k] = self.nodes[node.path] = self.saved.finished[node.path]
                if node.is_split:
                    distances = _rerun(self.population, node, self.curiosity, self.features)
                    self.experiment_distances[node.path] = (node.env_indices, distances)
                continue
            self.nodes[node.path] = node
            if len(node.env_indices) < self.config.min_split_size:
                if self.saved is not None:
                    self.saved.finish(node)
                continue
            pending.append(node)
        return pending

    def search_level(self, level: int, pending: list[ExperimentNode]) -> None:
        """Split (or leave unsplit) every ``pending`` node of ``level``."""
        key = _level_key(level)
        shared = self.config.shared_experiments and level > 0 and bool(pending)
        searching: list[tuple[ExperimentNode, list[np.ndarray] | None]] = []
        if shared:
            for node in pending:
                references = self.references(node)
                distances = self.split_at_rest(node, references)
                if distances is not None:
                    self.finished(node, distances)
                else:
                    searching.append((node, references))
            # One node searches on its own, unless the level's search was under way (a resumed run).
            shared = len(searching) > 1 or (
                self.saved is not None and self.saved.running_state(key) is not None
            )
        if not shared:
            _search_level(self.search, pending, self.concurrent)
            return
        outcome, history = self.run_shared_experiment(searching, level)
        for node, _ in searching:
            if outcome[node.path] is not None:
                self.finished(node, outcome[node.path])
        own = [node for node, _ in searching if outcome[node.path] is None]
        _search_level(functools.partial(self.search, prior=history), own, self.concurrent)
        if self.saved is not None:
            self.saved.forget(key)

    def search(
        self, node: ExperimentNode, stop: threading.Event, prior: Sequence[dict[str, float]] = ()
    ) -> None:
        """Split one node: by the rest rollout, else by its own search (``prior``: the history of a
        shared search it took part in first)."""
        references = self.references(node)
        distances = self.split_at_rest(node, references)
        if distances is None:
            distances = self.run_experiment(node, references, stop)
            node.score_history = [*prior, *(node.score_history or [])]
        self.finished(node, distances)

    def finished(self, node: ExperimentNode, distances: np.ndarray | None) -> None:
        """Checkpoint a finished node and keep its experiment's distances (None: no plan split it,
        its envs carry -1 from here on)."""
        if self.saved is not None:
            self.saved.finish(node)
        if distances is not None:
            self.experiment_distances[node.path] = (node.env_indices, distances)

    # -- one node ----------------------------------------------------------------------------------
    def references(self, node: ExperimentNode) -> list[np.ndarray] | None:
        """The novelty term's reference distances among the node's envs (:func:`_references`)."""
        rest = self.rest_distances if self.rest_novelty else None
        return _references(node, self.config, self.curiosity, self.nodes, rest, self.experiment_distances)

    def split_at_rest(self, node: ExperimentNode, references: list[np.ndarray] | None) -> np.ndarray | None:
        """``rest_first``: split the node by the rest rollout unless an ancestor split what the rest
        shows; returns its distances, or None (the node untouched) if that does not apply or the
        split is degenerate. Every env starts alike, so the node's rows of the whole population's
        rest rollout are its envs' rollouts."""
        if not self.config.rest_first:
            return None
        assert self.rest_features is not None and self.rest_distances is not None  # run() made them
        if _below_rest_shown(
            node, self.curiosity, self.nodes, self.rest_distances, self.experiment_distances
        ):
            return None
        config = self.config
        with _SCORING:
            outcome = self.curiosity.evaluate(self.rest_features[node.env_indices])
            value = _plan_score(outcome, references, config, self.curiosity.min_size(len(node.env_indices)))
        if not math.isfinite(value):
            return None
        plan = _rest_plan(self.population, config)[0]
        node.record_split(plan, config.experiment.action_repeat, self.features, outcome, value, [])
        return outcome.distances

    def run_experiment(
        self, node: ExperimentNode, references: list[np.ndarray] | None, stop: threading.Event | None = None
    ) -> np.ndarray | None:
        """Run the node's CEM and record its split; returns the chosen plan's distances.

        If even the best plan's split is degenerate (a cluster below the minimum, or the clusters
        nowhere told apart at the curiosity's resolution: no plan moved the blocks differently), the
        node is left unsplit -- only its ``score`` (-inf) and ``score_history`` are set -- and None
        is returned: a forced split would send every env down one branch and code nothing."""
        search = NodeSearch(self, node, references, stop)
        description = f"experiment {node.path or 'root'} ({len(node.env_indices)} envs)"
        result = _search(
            search.cem,
            search.objective,
            search.history,
            node.path,
            self.saved,
            self.progress,
            description,
            search.extra,
            stop,
        )
        chosen = search.chosen_plan(result)
        # Re-run the chosen plan once (deterministic) for its labels and clustering model.
        repeat = self.config.experiment.action_repeat
        best = self.population.rollout_features(chosen, self.features, repeat, indices=node.env_indices)
        with _SCORING:
            outcome = self.curiosity.evaluate(best[0])
            score = float(search.charged(np.array([search.score(outcome)]), outcome.labels[None])[0])
        if not math.isfinite(score):
            node.score, node.score_history = score, result.history
            return None
        node.record_split(chosen, repeat, self.features, outcome, score, result.history)
        return outcome.distances

    def run_shared_experiment(
        self, searching: list[tuple[ExperimentNode, list[np.ndarray] | None]], level: int
    ) -> tuple[dict[str, np.ndarray | None], list[dict[str, float]]]:
        """``shared_experiments``: one CEM for the ``searching`` nodes of a level (each with its
        novelty references). Every node the best plan splits non-degenerately records that split;
        returns each node's distances under that plan (None where its split is degenerate and it
        must search on its own) and the CEM's history."""
        population, config, curiosity, features = self.population, self.config, self.curiosity, self.features
        members = [env for node, _ in searching for env in node.env_indices]
        bounds = np.cumsum([0] + [len(node.env_indices) for node, _ in searching])
        spans = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        min_sizes = [curiosity.min_size(len(node.env_indices)) for node, _ in searching]
        weights = np.diff(bounds) / bounds[-1]
        floor = -1.0 - config.novelty - config.balance  # below any non-degenerate split's score
        repeat = config.experiment.action_repeat
        key = _level_key(level)
        cem = CEM.from_settings(
            config.experiment,
            population.single_action_space,
            seed=np.random.default_rng([self.seed, level, 2**level]),
            restarts=config.restarts,
        )

        def scored(x: np.ndarray) -> list[tuple[Any, float]]:
            """Each node's outcome and score for one plan's features ``x`` (members, T, F)."""
            out = []
            for (_, references), span, min_size in zip(searching, spans, min_sizes):
                outcome = curiosity.evaluate(x[span])
                out.append((outcome, _plan_score(outcome, references, config, min_size)))
            return out

        def objective(plans: np.ndarray) -> np.ndarray:
            x = population.rollout_features(plans, features, repeat, indices=members)
            with _SCORING:
                values = [
                    [v if math.isfinite(v) else floor for _, v in scored(x[p])] for p in range(len(plans))
                ]
            return np.array(values) @ weights

        history: list[dict[str, float]] = []
        state = self.saved.running_state(key) if self.saved is not None else None
        if state is not None:
            cem.load_state_dict(state["cem"])
            history = state["history"]
        description = f"experiment level {level} ({len(searching)} nodes, {len(members)} envs)"
        result = _search(cem, objective, history, key, self.saved, self.progress, description)
        best = population.rollout_features(result.best_plan, features, repeat, indices=members)[0]
        with _SCORING:
            outcomes = scored(best)
        distances: dict[str, np.ndarray | None] = {}
        for (node, _), (outcome, value) in zip(searching, outcomes):
            distances[node.path] = None
            if math.isfinite(value):
                node.record_split(result.best_plan, repeat, features, outcome, value, result.history)
                distances[node.path] = outcome.distances
        return distances, result.history


class NodeSearch:
    """One node's CEM search (:meth:`Discovery.run_experiment`): its planner, seeded by the node's
    path; the objective (the plans' curiosity scores less the novelty and balance terms and, with
    ``crossing``, the charge of splits that cross the first plans' splits); every scored split,
    kept for ``split_choice`` ``"consensus"`` or ``"support"``; restored from a checkpoint."""

    def __init__(
        self,
        discovery: Discovery,
        node: ExperimentNode,
        references: list[np.ndarray] | None,
        stop: threading.Event | None = None,
    ) -> None:
        self.discovery, self.node, self.references, self.stop = discovery, node, references, stop
        config = self.config = discovery.config
        self.min_size = discovery.curiosity.min_size(len(node.env_indices))
        self.cem = CEM.from_settings(
            config.experiment,
            discovery.population.single_action_space,
            seed=_node_rng(discovery.seed, node.path),
            restarts=config.restarts,
        )
        # Unless split_choice="best", every scored plan with a split (its score, bits, actions, iteration).
        self.keep_scored = config.split_choice != "best"
        self.scored: dict[str, list[Any]] = {"scores": [], "labels": [], "plans": [], "iterations": []}
        # With the crossing charge, the splits and scores of the CEM's first plans (the voters).
        self.voters: dict[str, list[Any]] = {"scores": [], "labels": []}
        self.history: list[dict[str, float]] = []
        saved = discovery.saved
        state = saved.running_state(node.path) if saved is not None else None
        if state is not None:  # the node that was running when the run was interrupted
            self.cem.load_state_dict(state["cem"])
            self.history = state["history"]
            self.scored = state["extra"].get("scored", self.scored)
            self.voters = state["extra"].get("voters", self.voters)
            # Consensus checkpoints written before the iterations were kept: iteration unknown (-1).
            self.scored.setdefault("iterations", [-1] * len(self.scored["scores"]))

    def score(self, outcome: Any) -> float:
        """A plan's score before the crossing charge (:func:`_plan_score`)."""
        return _plan_score(outcome, self.references, self.config, self.min_size)

    def charged(self, values: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """``values`` (K,) less the crossing charge of their splits ``labels`` (K, n)."""
        if self.config.crossing == 0 or not self.voters["scores"]:
            return values
        charge = crossing_charge(labels, np.array(self.voters["labels"]), np.array(self.voters["scores"]))
        return np.where(np.isfinite(values), values - self.config.crossing * charge, values)

    def objective(self, plans: np.ndarray) -> np.ndarray:
        """The CEM's objective: the (charged) scores of ``plans`` (K, horizon, action_dim)."""
        if self.stop is not None and self.stop.is_set():
            raise _Stopped
        discovery, config = self.discovery, self.config
        x = discovery.population.rollout_features(
            plans, discovery.features, config.experiment.action_repeat, indices=self.node.env_indices
        )
        with _SCORING:
            outcomes = [discovery.curiosity.evaluate(x[p]) for p in range(len(plans))]
            values = np.array([self.score(o) for o in outcomes])
            labels = np.array([o.labels for o in outcomes])
            if config.crossing > 0 and not self.history and not self.voters["scores"]:
                finite = np.isfinite(values)
                self.voters["scores"] = values[finite].tolist()
                self.voters["labels"] = labels[finite].tolist()
            values = self.charged(values, labels)
        if self.keep_scored:
            for plan, outcome, value in zip(plans, outcomes, values):
                if np.isfinite(value):
                    self.scored["scores"].append(float(value))
                    self.scored["labels"].append([int(b) for b in outcome.labels])
                    self.scored["plans"].append(plan.tolist())
                    self.scored["iterations"].append(len(self.history))  # the CEM appends after scoring
        return values

    def extra(self) -> dict[str, Any] | None:
        """What the checkpoint keeps besides the planner's state: the scored splits, the voters."""
        saving: dict[str, Any] = {"scored": self.scored} if self.keep_scored else {}
        if self.config.crossing:
            saving["voters"] = self.voters
        return saving or None

    def chosen_plan(self, result: CEMResult) -> np.ndarray:
        """The CEM's best plan, or (``split_choice`` other than ``"best"``) the plan of the split
        that the scored plans agree on."""
        if self.keep_scored and self.scored["scores"]:
            return np.array(self.scored["plans"][_agreed_split(self.scored, self.config)])
        return result.best_plan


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
        # Settings added since a tree was saved take their defaults (which reproduce the old runs).
        ("settings", {**_setting_defaults(), **tree.settings}, config.to_dict()),
        ("curiosity", tree.curiosity, curiosity.to_dict()),
    ]
    for name, saved, given in checks:
        if not same(saved, given):
            raise ValueError(f"cannot resume: the tree's {name} {saved!r} differs from this run's {given!r}")
    if tree.levels > levels:
        raise ValueError(f"cannot resume a {tree.levels}-level tree to {levels} levels")


def _setting_defaults() -> dict[str, Any]:
    return {f.name: f.default for f in fields(DiscoverySettings) if f.name != "cem"}


def _resumed(
    tree: ExperimentTree,
    population: Population,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
) -> tuple[dict[str, ExperimentNode], ExperimentDistances, list[ExperimentNode]]:
    """The kept nodes, each split node's distances (its experiment rerun) and the next frontier."""
    nodes = {path: node for path, node in tree.nodes.items() if node.level < tree.levels}
    experiment_distances: ExperimentDistances = {}
    frontier = []
    for path, node in sorted(nodes.items(), key=lambda item: (len(item[0]), item[0])):
        if not node.is_split:
            continue
        experiment_distances[path] = (node.env_indices, _rerun(population, node, curiosity, features))
        if node.level == tree.levels - 1:
            frontier.extend(node.children())
    return nodes, experiment_distances, frontier


def _rerun(
    population: Population, node: ExperimentNode, curiosity: CausalCuriosity, features: tuple[str, ...]
) -> np.ndarray:
    """A finished node's experiment run again: its distances, once its bits are reproduced."""
    assert node.plan is not None and node.bits is not None  # a split node
    rerun = population.rollout_features(node.plan, features, node.action_repeat, indices=node.env_indices)
    outcome = curiosity.evaluate(rerun[0])
    if not np.array_equal(outcome.labels, node.bits):
        raise ValueError(f"cannot resume: node {node.path or 'root'!r} no longer reproduces its bits")
    return outcome.distances


class _Stopped(Exception):
    """Raised inside a node's search when another node of its level failed or the run was interrupted."""


_SCORING = threading.Lock()
"""Scoring runs in this process: concurrent nodes take turns (their rollouts still overlap), which
keeps numba's threading layers (not all of them thread-safe) to one caller at a time."""


def _search_level(
    search: Callable[[ExperimentNode, threading.Event], None], pending: list[ExperimentNode], concurrent: bool
) -> None:
    """Run ``search`` on every node of a level: one after another, or -- where the rollouts go to
    workers (a process pool or a caller's executor) -- all at once, one thread each, so that a
    node's rollouts fill the workers while another is scored (a node's result depends only on its
    path, its ancestors and the seed, never on its siblings or the order).

    The threads are daemons: on Ctrl-C (or a failure in one node) the others stop after their
    running iteration, and the process can exit without waiting for them. The first failure, in
    node order, is raised."""
    stop = threading.Event()
    if not concurrent or len(pending) < 2:
        for node in pending:
            search(node, stop)
        return
    errors: dict[str, BaseException] = {}

    def target(node: ExperimentNode) -> None:
        try:
            search(node, stop)
        except _Stopped:
            pass
        except BaseException as error:
            errors[node.path] = error
            stop.set()

    threads = [
        threading.Thread(target=target, args=(node,), daemon=True, name=f"node-{node.path or 'root'}")
        for node in pending
    ]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            while thread.is_alive():
                thread.join(0.1)  # a timed join lets Ctrl-C through to this thread
    except BaseException:
        stop.set()
        raise
    for node in pending:
        if node.path in errors:
            raise errors[node.path]


def _references(
    node: ExperimentNode,
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
    nodes: dict[str, ExperimentNode],
    rest_distances: np.ndarray | None,
    experiment_distances: ExperimentDistances,
) -> list[np.ndarray] | None:
    """The novelty term's reference distances among the node's envs (None at the root): the rest
    rollout's where it was run (for ``"rest_shown"`` only below an ancestor whose split the rest
    shows), else each ancestor's experiment's."""
    if not node.path:
        return None
    members = node.env_indices
    if rest_distances is not None:
        if config.novelty_reference == "rest_shown" and not _below_rest_shown(
            node, curiosity, nodes, rest_distances, experiment_distances
        ):
            return []
        return [rest_distances[np.ix_(members, members)]]
    references = []
    for k in range(len(node.path)):
        indices, distances = experiment_distances[node.path[:k]]
        position = {env: i for i, env in enumerate(indices)}
        rows = [position[env] for env in members]
        references.append(distances[np.ix_(rows, rows)])
    return references


def _below_rest_shown(
    node: ExperimentNode,
    curiosity: CausalCuriosity,
    nodes: dict[str, ExperimentNode],
    rest_distances: np.ndarray,
    experiment_distances: ExperimentDistances,
) -> bool:
    """Whether an ancestor of ``node`` split what the rest rollout shows (see :func:`_rest_shows`)."""
    ancestors = [nodes[node.path[:k]] for k in range(len(node.path))]
    return any(_rest_shows(a, curiosity, rest_distances, experiment_distances) for a in ancestors)


def _rest_plan(population: Population, config: DiscoverySettings) -> np.ndarray:
    """(1, horizon, action_dim): the plan that holds ``population.rest_action`` throughout."""
    shape = population.single_action_space.shape
    assert shape is not None  # a Box (the Population checks it)
    horizon, act_dim = config.experiment.horizon, shape[0]
    return np.broadcast_to(population.rest_action, (1, horizon, act_dim)).copy()


def _plan_score(
    outcome: Any, references: list[np.ndarray] | None, config: DiscoverySettings, min_size: int
) -> float:
    """A plan's score at a node before the crossing charge: the novelty score less the balance term."""
    value = novelty_score(outcome, references, config.novelty, min_size, config.novelty_measure)
    if config.balance > 0 and np.isfinite(value):
        value -= config.balance * balance_charge(outcome.labels, config.balance_minority)
    return value


def _rest_shows(
    node: ExperimentNode,
    curiosity: CausalCuriosity,
    rest_distances: np.ndarray,
    experiment_distances: ExperimentDistances,
) -> bool:
    """Whether the rest rollout shows a split node's split (dependence >= ``REST_SHOWN``), at the
    resolution of the node's experiment (see ``NOVELTY_RESOLUTION``)."""
    members, distances = experiment_distances[node.path]
    assert node.bits is not None  # a split node
    rest = at_resolution(rest_distances[np.ix_(members, members)], distances)
    return neighbourhood_dependence(rest, node.bits, curiosity.min_size(len(members))) >= REST_SHOWN


def _node_rng(seed: int, path: str) -> np.random.Generator:
    # Every node's planner is seeded from the tree seed and the node's position only, so a node's
    # result does not depend on the order in which nodes are run.
    return np.random.default_rng([seed, len(path), int(path, 2) if path else 0])


def _agreed_split(scored: dict[str, list[Any]], config: DiscoverySettings) -> int:
    """The index, among a node's ``scored`` plans, of the split that ``config.split_choice`` picks."""
    scores, labels = np.array(scored["scores"]), np.array(scored["labels"])
    if config.split_choice == "consensus":
        return consensus_choice(scores, labels, config.consensus_margin)
    # The first round of every restart samples uniformly: independent experiments.
    rounds = np.array(scored["iterations"])
    first = (rounds >= 0) & (rounds % config.experiment.iterations == 0)
    return support_choice(scores, labels, scores[first], labels[first], config.consensus_margin)


def _search(
    cem: CEM,
    objective: Callable[[np.ndarray], np.ndarray],
    history: list[dict[str, float]],
    key: str,
    saved: DiscoveryCheckpoint | None,
    progress: bool | ProgressFactory,
    description: str,
    extra: Callable[[], dict[str, Any] | None] | None = None,
    stop: threading.Event | None = None,
) -> CEMResult:
    """Run ``cem`` on ``objective`` from ``history`` (the iterations a resumed search already ran)
    with a progress bar, saving its state under ``key`` (with ``extra()``) after every iteration;
    raises ``_Stopped`` once ``stop`` is set."""
    bar = progress_bar(progress, description, cem.total_iterations)
    if history:
        bar.update(len(history))

    def callback(iteration: int, entry: dict[str, float]) -> None:
        if saved is not None:
            saved.iterated(key, cem, history, extra() if extra is not None else None)
        if stop is not None and stop.is_set():
            raise _Stopped
        bar.update(1)
        bar.set_postfix_str(f"best {entry['best_so_far']:.4g}")

    try:
        return cem.optimize(objective, callback=callback, history=history)
    finally:
        bar.close()


def _level_key(level: int) -> str:
    """The checkpoint's name for a level's shared search (no node path contains a space)."""
    return f"level {level}"
