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
        return _discover(population, levels, seed, curiosity, progress, resume, checkpoint, settings)


def _discover(
    population: Population,
    levels: int,
    seed: int,
    curiosity: CausalCuriosity | None,
    progress: bool | ProgressFactory,
    resume: ExperimentTree | None,
    checkpoint: str | os.PathLike | None,
    settings: dict[str, Any],
) -> ExperimentTree:
    config = DiscoverySettings.for_population(population, **settings)
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 1:
        raise ValueError(f"levels must be an int >= 1, got {levels!r}")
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
    nodes: dict[str, ExperimentNode] = {}
    experiment_distances: ExperimentDistances = {}
    frontier = [ExperimentNode(path="", env_indices=list(range(population.num_envs)))]
    start = 0
    saved = None
    if checkpoint is not None:
        if resume is not None:
            raise ValueError("pass resume (a shallower tree) or checkpoint, not both")
        header = {
            "env_id": population.env_id,
            "env_kwargs": population.env_kwargs,
            "frame_skip": population.frame_skip,
            "factors": [dict(f) for f in population.factors],
            "levels": int(levels),
            "seed": int(seed),
            "settings": config.to_dict(),
            "curiosity": curiosity.to_dict(),
        }
        saved = DiscoveryCheckpoint.open(checkpoint, header)
    if resume is not None:
        _check_resumable(resume, population, levels, seed, config, curiosity)
        nodes, experiment_distances, frontier = _resumed(resume, population, curiosity, features)
        start = resume.levels
    # The population left still -- (N, T, F) features, (N, N) distances -- when the novelty term or
    # rest_first uses it.
    rest_features = rest_distances = None
    rest_novelty = config.novelty_reference in ("rest", "rest_shown") and config.novelty > 0 and levels > 1
    if rest_novelty or config.rest_first:
        plan = _rest_plan(population, config)
        rest_features = population.rollout_features(plan, features, config.cem.action_repeat)[0]
        rest_distances = curiosity.distances(rest_features)
    concurrent = population.engine.backend in ("executor", "processes")
    for level in range(start, levels):
        pending = []
        for k, node in enumerate(frontier):
            if saved is not None and node.path in saved.finished:  # done before the interruption
                node = frontier[k] = nodes[node.path] = saved.finished[node.path]
                if node.is_split:
                    distances = _rerun(population, node, curiosity, features)
                    experiment_distances[node.path] = (node.env_indices, distances)
                continue
            nodes[node.path] = node
            if len(node.env_indices) < config.min_split_size:
                if saved is not None:
                    saved.finish(node)
                continue
            pending.append(node)

        def references_of(node: ExperimentNode) -> list[np.ndarray] | None:
            return _references(
                node, config, curiosity, nodes, rest_distances if rest_novelty else None, experiment_distances
            )

        def at_rest(node: ExperimentNode, references: list[np.ndarray] | None) -> np.ndarray | None:
            """rest_first: the node split by the rest rollout (its distances), else None."""
            if config.rest_first and not _below_rest_shown(
                node, curiosity, nodes, rest_distances, experiment_distances
            ):
                return _split_at_rest(
                    population, node, config, curiosity, features, references, rest_features
                )
            return None

        def finished(node: ExperimentNode, distances: np.ndarray | None) -> None:
            if saved is not None:
                saved.finish(node)
            if distances is not None:  # else no plan split the node: its envs carry -1 from here on
                experiment_distances[node.path] = (node.env_indices, distances)

        def search(
            node: ExperimentNode, stop: threading.Event, prior: Sequence[dict[str, float]] = ()
        ) -> None:
            """Search the node (``prior``: the history of a shared search it took part in first)."""
            references = references_of(node)
            distances = at_rest(node, references)
            if distances is None:
                distances = _run_experiment(
                    population, node, config, curiosity, features, seed, progress, references, saved, stop
                )
                node.score_history = [*prior, *node.score_history]
            finished(node, distances)

        key = _level_key(level)
        shared = config.shared_experiments and level > 0 and bool(pending)
        if shared:
            searching = []
            for node in pending:
                references = references_of(node)
                distances = at_rest(node, references)
                if distances is not None:
                    finished(node, distances)
                else:
                    searching.append((node, references))
            # One node searches on its own, unless the level's search was under way (a resumed run).
            shared = len(searching) > 1 or (saved is not None and saved.running_state(key) is not None)
        if shared:
            outcome, history = _run_shared_experiment(
                population, searching, config, curiosity, features, seed, level, progress, saved
            )
            for node, _ in searching:
                if outcome[node.path] is not None:
                    finished(node, outcome[node.path])
            own = [node for node, _ in searching if outcome[node.path] is None]
            _search_level(functools.partial(search, prior=history), own, concurrent)
            if saved is not None:
                saved.forget(key)
        else:
            _search_level(search, pending, concurrent)
        frontier = [child for node in frontier if node.is_split for child in _children(node)]
    return ExperimentTree(
        env_id=population.env_id,
        env_kwargs=population.env_kwargs,
        frame_skip=population.frame_skip,
        factors=[dict(f) for f in population.factors],
        levels=int(levels),
        seed=int(seed),
        settings=config.to_dict(),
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
            frontier.extend(_children(node))
    return nodes, experiment_distances, frontier


def _rerun(
    population: Population, node: ExperimentNode, curiosity: CausalCuriosity, features: tuple[str, ...]
) -> np.ndarray:
    """A finished node's experiment run again: its distances, once its bits are reproduced."""
    rerun = population.rollout_features(node.plan, features, node.action_repeat, indices=node.env_indices)
    outcome = curiosity.evaluate(rerun[0])
    if not np.array_equal(outcome.labels, node.bits):
        raise ValueError(f"cannot resume: node {node.path or 'root'!r} no longer reproduces its bits")
    return outcome.distances


def _children(node: ExperimentNode) -> list[ExperimentNode]:
    """The two (not yet searched) nodes below a split node: its envs of bit 0 and of bit 1."""
    return [
        ExperimentNode(
            path=node.path + str(bit),
            env_indices=[i for i, b in zip(node.env_indices, node.bits) if b == bit],
        )
        for bit in (0, 1)
    ]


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
    horizon, act_dim = config.cem.horizon, population.single_action_space.shape[0]
    return np.broadcast_to(population.rest_action, (1, horizon, act_dim)).copy()


def _split_at_rest(
    population: Population,
    node: ExperimentNode,
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
    references: list[np.ndarray] | None,
    rest_features: np.ndarray,
) -> np.ndarray | None:
    """``rest_first``: fill in the node's plan, bits and model from the split of the rest rollout
    (``rest_features`` (N, T, F), the whole population's; every env starts alike, so its rows are
    the node's envs' rollouts) and return its distances; None (the node untouched) if that split
    is degenerate."""
    with _SCORING:
        outcome = curiosity.evaluate(rest_features[node.env_indices])
        value = _plan_score(outcome, references, config, curiosity.min_size(len(node.env_indices)))
    if not math.isfinite(value):
        return None
    node.plan, node.features = _rest_plan(population, config)[0], features
    node.action_repeat = config.cem.action_repeat
    node.model, node.bits, node.score, node.score_history = outcome.model, outcome.labels, value, []
    return outcome.distances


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
    first = (rounds >= 0) & (rounds % config.cem.iterations == 0)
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


def _run_shared_experiment(
    population: Population,
    searching: list[tuple[ExperimentNode, list[np.ndarray] | None]],
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
    seed: int,
    level: int,
    progress: bool | ProgressFactory,
    saved: DiscoveryCheckpoint | None,
) -> tuple[dict[str, np.ndarray | None], list[dict[str, float]]]:
    """``shared_experiments``: one CEM for the ``searching`` nodes of a level (each with its novelty
    references). Every node the best plan splits non-degenerately gets its plan, bits, model and
    score; returns each node's distances under that plan (None where its split is degenerate and
    it must search on its own) and the CEM's history."""
    members = [env for node, _ in searching for env in node.env_indices]
    bounds = np.cumsum([0] + [len(node.env_indices) for node, _ in searching])
    spans = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    min_sizes = [curiosity.min_size(len(node.env_indices)) for node, _ in searching]
    weights = np.diff(bounds) / bounds[-1]
    floor = -1.0 - config.novelty - config.balance  # below any non-degenerate split's score
    repeat = config.cem.action_repeat
    key = _level_key(level)
    cem = CEM.from_settings(
        config.cem,
        population.single_action_space,
        seed=np.random.default_rng([seed, level, 2**level]),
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
            values = [[v if math.isfinite(v) else floor for _, v in scored(x[p])] for p in range(len(plans))]
        return np.array(values) @ weights

    history: list[dict[str, float]] = []
    state = saved.running_state(key) if saved is not None else None
    if state is not None:
        cem.load_state_dict(state["cem"])
        history = state["history"]
    description = f"experiment level {level} ({len(searching)} nodes, {len(members)} envs)"
    result = _search(cem, objective, history, key, saved, progress, description)
    best = population.rollout_features(result.best_plan, features, repeat, indices=members)[0]
    with _SCORING:
        outcomes = scored(best)
    distances: dict[str, np.ndarray | None] = {}
    for (node, _), (outcome, value) in zip(searching, outcomes):
        distances[node.path] = None
        if math.isfinite(value):
            node.plan, node.features, node.action_repeat = result.best_plan, features, repeat
            node.model, node.bits, node.score = outcome.model, outcome.labels, float(value)
            node.score_history = result.history
            distances[node.path] = outcome.distances
    return distances, result.history


def _run_experiment(
    population: Population,
    node: ExperimentNode,
    config: DiscoverySettings,
    curiosity: CausalCuriosity,
    features: tuple[str, ...],
    seed: int,
    progress: bool | ProgressFactory,
    references: list[np.ndarray] | None,
    saved: DiscoveryCheckpoint | None = None,
    stop: threading.Event | None = None,
) -> np.ndarray | None:
    """Run the node's CEM and fill in its plan, bits and model; returns the chosen plan's distances.

    If even the best plan's split is degenerate (a cluster below the minimum, or the clusters
    nowhere told apart at the curiosity's resolution: no plan moved the blocks differently), the
    node is left unsplit -- only its ``score`` (-inf) and ``score_history`` are set -- and None is
    returned: a forced split would send every env down one branch and code nothing."""
    min_size = curiosity.min_size(len(node.env_indices))
    repeat = config.cem.action_repeat
    cem = CEM.from_settings(
        config.cem, population.single_action_space, seed=_node_rng(seed, node.path), restarts=config.restarts
    )

    def score(outcome: Any) -> float:
        return _plan_score(outcome, references, config, min_size)

    # Unless split_choice="best", every scored plan with a split (its score, bits, actions, iteration).
    keep_scored = config.split_choice != "best"
    scored: dict[str, list[Any]] = {"scores": [], "labels": [], "plans": [], "iterations": []}
    # With the crossing charge, the splits and scores of the CEM's first plans (the voters).
    voters: dict[str, list[Any]] = {"scores": [], "labels": []}
    history: list[dict[str, float]] = []

    def charged(values: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """``values`` (K,) less the crossing charge of their splits ``labels`` (K, n)."""
        if config.crossing == 0 or not voters["scores"]:
            return values
        charge = crossing_charge(labels, np.array(voters["labels"]), np.array(voters["scores"]))
        return np.where(np.isfinite(values), values - config.crossing * charge, values)

    def objective(plans: np.ndarray) -> np.ndarray:
        if stop is not None and stop.is_set():
            raise _Stopped
        x = population.rollout_features(plans, features, repeat, indices=node.env_indices)
        with _SCORING:
            outcomes = [curiosity.evaluate(x[p]) for p in range(len(plans))]
            values = np.array([score(o) for o in outcomes])
            labels = np.array([o.labels for o in outcomes])
            if config.crossing > 0 and not history and not voters["scores"]:
                finite = np.isfinite(values)
                voters["scores"] = values[finite].tolist()
                voters["labels"] = labels[finite].tolist()
            values = charged(values, labels)
        if keep_scored:
            for plan, outcome, value in zip(plans, outcomes, values):
                if np.isfinite(value):
                    scored["scores"].append(float(value))
                    scored["labels"].append([int(b) for b in outcome.labels])
                    scored["plans"].append(plan.tolist())
                    scored["iterations"].append(len(history))  # the CEM appends after scoring
        return values

    state = saved.running_state(node.path) if saved is not None else None
    if state is not None:  # the node that was running when the run was interrupted
        cem.load_state_dict(state["cem"])
        history = state["history"]
        scored = state["extra"].get("scored", scored)
        voters = state["extra"].get("voters", voters)
        # Consensus checkpoints written before the iterations were kept: iteration unknown (-1).
        scored.setdefault("iterations", [-1] * len(scored["scores"]))
    def extra() -> dict[str, Any] | None:
        saving = {"scored": scored} if keep_scored else {}
        if config.crossing:
            saving["voters"] = voters
        return saving or None

    description = f"experiment {node.path or 'root'} ({len(node.env_indices)} envs)"
    result = _search(cem, objective, history, node.path, saved, progress, description, extra, stop)
    # Re-run the best plan once (deterministic) for its labels and clustering model.
    chosen = result.best_plan
    if keep_scored and scored["scores"]:
        chosen = np.array(scored["plans"][_agreed_split(scored, config)])
    best = population.rollout_features(chosen, features, repeat, indices=node.env_indices)
    with _SCORING:
        outcome = curiosity.evaluate(best[0])
        node.score = float(charged(np.array([score(outcome)]), outcome.labels[None])[0])
    node.score_history = result.history
    if not math.isfinite(node.score):
        return None
    node.plan = chosen
    node.action_repeat = repeat
    node.features = features
    node.model = outcome.model
    node.bits = outcome.labels
    return outcome.distances
