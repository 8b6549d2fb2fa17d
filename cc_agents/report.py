"""The outputs of a discovery run: tree.json, report.json, plots, videos, and a printed table."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.discovery.tree import (
    ExperimentNode,
    ExperimentTree,
    finite_or_none,
    format_code,
    json_ready_history,
)
from cc_agents.io import write_json_atomic
from cc_agents.metrics import disentanglement, factor_alignment, isolated_factor, tied_factors
from cc_envs.core import FactorRelation
from cc_envs.population import Population

ISOLATION_THRESHOLD = 0.9
"""A node isolates a factor when a split on that factor reproduces its bits this well."""
MIN_SIDE_FRACTION = 0.25
"""Alignment only counts thresholds leaving at least this fraction of a node's envs on each side."""


def format_factors(factors: Mapping[str, Any]) -> str:
    """``"mass=0.1, size=0.05"``: a factor dict for tables and legends."""
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in factors.items())


def node_report(
    tree: ExperimentTree, relations: Mapping[str, FactorRelation] | None = None
) -> list[dict[str, Any]]:
    """Per split node: size, score, cluster sizes, alignment with every factor (and with every
    ``relations`` quantity: the env's ``factor_relations``; ties go to these), isolated factor."""
    relations = relations or {}
    # Relations first: where a relation and a factor align equally (the heavier block's mass is
    # block 0's in a node where block 0 is the heavier), the relation is what the node isolates.
    factors = [{**{name: rel(f) for name, rel in relations.items()}, **f} for f in tree.factors]
    rows = []
    for node in tree.nodes.values():
        if not node.is_split:
            continue
        assert node.bits is not None  # a split node has its bits
        members = [factors[i] for i in node.env_indices]
        alignment = factor_alignment(node.bits, members, min_side_fraction=MIN_SIDE_FRACTION)
        rows.append(
            {
                "path": node.path,
                "level": node.level,
                "num_envs": len(node.env_indices),
                "cluster_sizes": [int(np.sum(node.bits == 0)), int(np.sum(node.bits == 1))],
                "score": finite_or_none(node.score),
                "alignment": alignment,
                "isolates": isolated_factor(alignment, ISOLATION_THRESHOLD),
                "score_history": json_ready_history(node.score_history),
            }
        )
    return rows


def tree_summary(nodes: list[dict[str, Any]]) -> dict[str, object]:
    """:func:`~cc_agents.metrics.disentanglement` of :func:`node_report`'s rows (also of rows read
    back from a record): each node isolates the factors tied at its best alignment."""
    return disentanglement(
        {n["path"]: (n["num_envs"], tied_factors(n["alignment"], ISOLATION_THRESHOLD)) for n in nodes}
    )


def node_label(node: dict[str, Any], unit: str = "") -> str:
    """What a :func:`node_report` row isolates, for tables: ``"size (1.00, 24)"``, ``"mass = size
    (1.00, 9)"`` where factors tie, ``"mixed, best mass (0.83, 24)"`` (best alignment, envs; the
    count followed by ``unit``)."""
    name, best = max(node["alignment"].items(), key=lambda kv: kv[1], default=("-", 0.0))
    tied = tied_factors(node["alignment"], ISOLATION_THRESHOLD)
    what = " = ".join(tied) if tied else f"mixed, best {name}"
    return f"{what} ({best:.2f}, {node['num_envs']}{unit})"


def code_table(tree: ExperimentTree) -> str:
    """A text table: env index, factors, binary code (``-`` where a node was not split)."""
    codes = tree.codes
    rows = [("env", "factors", "code")]
    for i, (factors, code) in enumerate(zip(tree.factors, codes)):
        text = format_factors(factors)
        rows.append((str(i), text, format_code(code)))
    widths = [max(len(r[c]) for r in rows) for c in range(3)]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows)


def _plot_feature(population: Population) -> str:
    if "block_position" in population.observation_slices:
        return "block_position:z"
    return f"{population.default_curiosity_features[0]}:0"


def _behaviour_members(node: ExperimentNode, factors: list[dict[str, Any]]) -> list[int | None]:
    """The env to film on each side of a split: with one continuous factor (a walker's mass), the
    extremes (the lightest on the lighter side, the heaviest on the heavier); else the first."""
    assert node.bits is not None  # only split nodes are filmed, and they have their bits
    sides = [[i for i, b in zip(node.env_indices, node.bits) if b == bit] for bit in (0, 1)]
    names = list(factors[0]) if factors else []
    if len(names) == 1 and all(sides) and not isinstance(factors[0][names[0]], str):
        value = [[float(factors[i][names[0]]) for i in side] for side in sides]
        low = 0 if np.mean(value[0]) <= np.mean(value[1]) else 1
        return [
            side[int(np.argmin(v))] if bit == low else side[int(np.argmax(v))]
            for bit, (side, v) in enumerate(zip(sides, value))
        ]
    return [side[0] if side else None for side in sides]


def _node_figures(
    tree: ExperimentTree, node: ExperimentNode, population: Population, out: Path, videos: bool
) -> tuple[np.ndarray | None, list[str]]:
    """A split node's experiment run again: its trajectory plot and (``videos``) a GIF of one env of
    each cluster; returns the root's curiosity features (M, T, F; None below it) and the files."""
    from cc_agents.plots import plot_clustered_trajectories, record_behaviour

    assert node.plan is not None and node.bits is not None  # a split node
    name = node.path or "root"
    feature = _plot_feature(population)
    trajectories = population.rollout(node.plan, node.action_repeat, indices=node.env_indices)
    values = trajectories.features(feature)[0, :, :, 0]
    labels = [format_factors(f) for f in trajectories.factors]
    plot = plot_clustered_trajectories(
        values,
        node.bits,
        labels,
        out / f"trajectories_{name}.png",
        dt=population.dt or 1.0,
        ylabel=feature,
        title=f"experiment {name}: {tree.env_id}, score {node.score:.4g}",
    )
    files = [plot.name]
    if videos:
        for bit, member in enumerate(_behaviour_members(node, tree.factors)):
            if member is None:
                continue
            gif = record_behaviour(
                tree.env_id,
                tree.env_kwargs,
                tree.factors[member],
                node.plan,
                node.action_repeat,
                out / f"behaviour_{name}_bit{bit}.gif",
            )
            files.append(gif.name)
    root_features = None if node.path else trajectories.features(node.features)[0]
    return root_features, files


def write_outputs(
    tree: ExperimentTree,
    population: Population,
    out: Path,
    wall_time_s: float | None = None,
    videos: bool = True,
) -> dict[str, Any]:
    """Write tree.json, report.json, per-node trajectory plots and (optionally) GIFs into ``out``.

    Returns the report dict, with the printed ``table`` added.
    """
    from cc_agents.plots import plot_principal_components, plot_tree

    out.mkdir(parents=True, exist_ok=True)
    tree.save(out / "tree.json")
    files = ["tree.json", "report.json"]
    root_features = None
    for node in tree.nodes.values():
        if node.plan is None:  # not split
            continue
        features, written = _node_figures(tree, node, population, out, videos)
        files += written
        if not node.path:
            root_features = features
    nodes = node_report(tree, population.factor_relations)
    summary = tree_summary(nodes)
    if tree.root.is_split:
        assert root_features is not None  # set when the loop above ran the (split) root
        files.append(plot_tree(nodes, out / "tree.png", title=f"{tree.env_id}, seed {tree.seed}").name)
        pca = plot_principal_components(
            root_features,
            tree.codes,
            out / "principal_components.png",
            title="root experiment's trajectories, first two principal components",
        )
        files.append(pca.name)
    report = {
        "env_id": tree.env_id,
        "seed": tree.seed,
        "levels": tree.levels,
        "wall_time_s": wall_time_s,
        "settings": tree.settings,
        "curiosity": tree.curiosity,
        "nodes": nodes,
        "disentanglement": summary,
        "envs": [
            {"index": i, "factors": f, "code": c.tolist()}
            for i, (f, c) in enumerate(zip(tree.factors, tree.codes))
        ],
        "files": files,
    }
    write_json_atomic(out / "report.json", report)
    return {**report, "table": code_table(tree) + "\n\n" + node_table(nodes, summary)}


def node_table(nodes: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    """A text table of the experiments: path, size, score, alignment per factor, isolated factor."""
    factors = sorted({f for n in nodes for f in n["alignment"]})
    header = ["node", "envs", "sizes", "score", *[f"align {f}" for f in factors], "isolates"]
    rows = [header]
    for n in nodes:
        score = "-inf" if n["score"] is None else f"{n['score']:.4g}"
        cells = [f"{n['alignment'][f]:.2f}" if f in n["alignment"] else "-" for f in factors]
        rows.append(
            [
                n["path"] or "root",
                str(n["num_envs"]),
                "/".join(map(str, n["cluster_sizes"])),
                score,
                *cells,
                str(n["isolates"]),
            ]
        )
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    lines.append(
        f"path-disentangled: {summary['path_disentangled']}; level-consistent: {summary['level_consistent']}"
    )
    return "\n".join(lines)
