"""Inference in unseen environments (the paper's Algorithm 2): the binary code of one env.

Run the root experiment, assign the bit with the node's clustering model, follow the branch and
repeat down the tree. ``graded=True`` returns, for the same path, each node's graded value
(:meth:`~cc_envs.curiosity.ClusterModel.grade`: signed by the bit, -1 and +1 at the node's two
cluster centres, growing beyond them) instead of the bits. Every experiment starts from the env's
common start state, so no seed is needed; the env must be the one the tree was discovered on
(same ID, kwargs and frame skip).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from cc_agents.context import causal_base
from cc_agents.discovery import GRADED_NOT_SPLIT, ExperimentTree
from cc_envs.features import select_features
from cc_envs.population import Population
from cc_envs.rollout import run_plans

# Keyword arguments that change how an env looks, not how it behaves.
_PRESENTATION_KWARGS = frozenset({"render_mode", "render_width", "render_height", "factors"})
# The simulator is compared on its own (check_simulator), its default filled in.
_COMPARED_APART = frozenset({"simulator"})


def _effective_kwargs(env_id: str, kwargs: Mapping[str, Any]) -> dict[str, Any]:
    registered = dict(gym.spec(env_id).kwargs)
    registered.update(kwargs)
    return {k: v for k, v in registered.items() if k not in _PRESENTATION_KWARGS | _COMPARED_APART}


def check_simulator(env: gym.Env, tree: ExperimentTree, user: str) -> None:
    """Raise ``ValueError`` if ``env`` runs on another simulator than the one ``tree`` was
    discovered on: its experiments and clusters describe that simulator's physics only."""
    simulator = getattr(env.unwrapped, "simulator", None)
    if simulator != tree.simulator:
        raise ValueError(
            f"{user}: the tree was discovered on {tree.simulator!r}, this env runs on {simulator!r}; "
            f"a tree's experiments and clusters hold for its simulator only (discover one with "
            f"--simulator {simulator})"
        )


def check_env_matches(env: gym.Env, tree: ExperimentTree) -> None:
    """Raise ``ValueError`` unless ``env`` is the env ``tree`` was discovered on.

    Compares the env ID, the kwargs that change its dynamics (registry defaults plus the tree's
    ``env_kwargs``; rendering options and factors may differ) and ``frame_skip``.
    """
    spec = env.spec
    if spec is None:
        raise ValueError("infer needs an env made by gym.make (its spec names the env ID and kwargs)")
    env_id = spec.id.split(":")[-1]
    if env_id != tree.env_id:
        raise ValueError(f"the tree was discovered on {tree.env_id}, not on {env_id}")
    check_simulator(env, tree, "infer")
    expected = _effective_kwargs(tree.env_id, tree.env_kwargs)
    got = _effective_kwargs(env_id, spec.kwargs)
    if expected != got:
        differing = sorted(k for k in set(expected) | set(got) if expected.get(k) != got.get(k))
        details = ", ".join(f"{k}: tree {expected.get(k)!r}, env {got.get(k)!r}" for k in differing)
        raise ValueError(f"the env's kwargs differ from the tree's: {details}")
    frame_skip = getattr(env.unwrapped, "frame_skip", None)
    if tree.frame_skip is not None and frame_skip != tree.frame_skip:
        raise ValueError(f"the tree used frame_skip {tree.frame_skip}, the env has {frame_skip}")


def infer(env: gym.Env, tree: ExperimentTree, graded: bool = False) -> np.ndarray:
    """The code of ``env``: its bits, (levels,) int64 (-1 below a node that was not split), or with
    ``graded`` its graded values, (levels,) float64 (:data:`~cc_agents.discovery.GRADED_NOT_SPLIT`,
    0.0, below a node that was not split; ``value > 0`` exactly where the bit is 1).

    Parameters
    ----------
    env
        A ``gym.make`` env of the tree's ID (wrappers such as TimeLimit are fine: the experiments
        run on ``env.unwrapped``, from its start state). Its factors are whatever it was made with.
    tree
        A discovered :class:`~cc_agents.discovery.ExperimentTree`.
    graded
        Return the graded values instead of the bits.

    Raises
    ------
    ValueError
        If the env does not match the tree (ID, dynamics kwargs, frame skip).
    """
    bits, values = infer_both(env, tree)
    return values if graded else bits


def infer_both(env: gym.Env, tree: ExperimentTree) -> tuple[np.ndarray, np.ndarray]:
    """The bits and the graded values of ``env`` (see :func:`infer`), from one run of each experiment."""
    check_env_matches(env, tree)
    base = env.unwrapped
    causal = causal_base(env, "infer")  # the same env, typed as the causal env it is
    derived = getattr(base, "derived_features", {})
    code = np.full(tree.levels, -1, dtype=np.int64)
    values = np.full(tree.levels, GRADED_NOT_SPLIT, dtype=np.float64)
    path = ""
    for level in range(tree.levels):
        node = tree.nodes.get(path)
        if node is None or node.plan is None:  # not split
            break
        assert node.model is not None  # a split node has its clustering model
        observations = run_plans(base, node.plan[None], node.action_repeat)[0]
        features = select_features(observations, node.features, causal.observation_slices, derived)
        bits, graded = node.model.grade(features)
        code[level], values[level] = int(bits[0]), float(graded[0])
        path += str(code[level])
    return code, values


def infer_population(population: Population, tree: ExperimentTree, graded: bool = False) -> np.ndarray:
    """Codes (N, levels) of every sub-env of ``population`` (the bits, or with ``graded`` the graded
    values, as :func:`infer` gives them): each split node's experiment is run once on all sub-envs,
    then :meth:`ExperimentTree.assign` follows each env's branch."""
    if population.env_id != tree.env_id:
        raise ValueError(f"the tree was discovered on {tree.env_id}, not on {population.env_id}")
    features: dict[str, np.ndarray] = {}
    for path, node in tree.nodes.items():
        if node.plan is not None:  # split
            trajectories = population.rollout(node.plan, node.action_repeat)
            features[path] = trajectories.features(node.features)[0]
    return tree.assign(features, graded=graded)
