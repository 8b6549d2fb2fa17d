"""A benchmark of populations nobody tuned discovery to: hierarchical discovery on a family of grids.

The paper's grids are regular (5 masses x 6 sizes x 2 shapes). Users bring their own: two sizes or
six, masses unevenly spaced or with a gap, one shape or both, unbalanced counts, factors sampled
rather than gridded. Every grid of the family (:data:`cc_agents.discovery.family.FAMILY`, where the
grids and their parts are defined) is a ``CausalShapeSizeMass-v0`` population; a tree
gets one level per factor that varies in it, and is scored by the rules of ``cc_agents.metrics``
(each node of >= 8 envs isolates a factor when one threshold or category reproduces its split with
alignment >= 0.9, and a split that several factors reproduce equally well isolates whichever its
path allows; path-disentangled: every judged node isolates one, no factor twice on a path;
level-consistent: one factor per level).

The family is split once into a part that settings may be tuned on and a part held out of all
tuning (``HELD_OUT``, fixed from this file's first commit, and kept unchanged in
``cc_agents/discovery/family.py`` since): the held-out figure is the honest one. A second to a fifth
held-out part (``HELD_OUT_2``, ``HELD_OUT_3``, ``HELD_OUT_4``, ``HELD_OUT_5``) were each fixed after
the one before had been seen, for settings chosen since.
Screen settings at ``--budget reduced`` on the tuned part; run the held-out parts at ``--budget
full`` (the env's defaults, the paper's).

Every finished tree is one record in ``--out`` (rewritten atomically after each), keyed by grid,
seed, budget and settings; a rerun with the same ``--out`` skips what is there, so a campaign can be
cut off and resumed, also across sessions.

Usage::

    python experiments/population_family.py --part tuned --budget reduced --seeds 0 1 2 \\
        --out runs/family_tuned_reduced.json
    python experiments/population_family.py --part held_out --budget full --seeds 0 1 2 \\
        --out runs/family_held_out.json
    python experiments/population_family.py --tabulate runs/family_*.json --doc
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents import discover
from cc_agents.discovery.family import ENV_ID, FAMILY, PARTS, TUNED, Grid, part_of
from cc_agents.io import write_atomic, write_json_atomic
from cc_agents.report import node_label, node_report, tree_summary
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

BUDGETS: dict[str, dict[str, int]] = {
    "full": {},
    "reduced": {"num_plans": 15, "iterations": 5},
}
"""CEM budget overrides: ``full`` is the env's defaults (the paper's: 30 plans, 10 iterations)."""


CURIOSITY_SETTINGS = frozenset(f.name for f in fields(CausalCuriosity))
"""Settings of a run that are the curiosity's (the rest are discovery settings)."""


PART_TITLES = {
    "held_out": "Held out of all tuning",
    "held_out_2": "Second held-out part (fixed after the first had been seen)",
    "held_out_3": "Third held-out part (fixed after the second had been seen)",
    "held_out_4": "Fourth held-out part (fixed after the third had been seen)",
    "held_out_5": "Fifth held-out part (fixed after the fourth had been seen)",
    "tuned": "Tuned part",
}


def record_key(grid: str, seed: int, budget: str, settings: dict[str, Any]) -> str:
    return json.dumps([grid, seed, budget, settings], sort_keys=True)


def run_tree(grid: Grid, seed: int, budget: str, settings: dict[str, Any], workers: int | None) -> dict:
    """Discover one tree on ``grid`` and score it; the record of the run."""
    population = make_population(ENV_ID, factors=grid.factors(), workers=workers)
    discovery = {k: v for k, v in settings.items() if k not in CURIOSITY_SETTINGS}
    curiosity = CausalCuriosity(**{k: v for k, v in settings.items() if k in CURIOSITY_SETTINGS})
    try:
        start = time.perf_counter()
        tree = discover(
            population,
            levels=grid.levels(),
            seed=seed,
            curiosity=curiosity,
            progress=False,
            **BUDGETS[budget],
            **discovery,
        )
        seconds = time.perf_counter() - start
    finally:
        population.close()
    nodes = node_report(tree)
    summary = tree_summary(nodes)
    return {
        "grid": grid.name,
        "held_out": grid.name not in TUNED,
        "part": part_of(grid.name),
        "seed": seed,
        "budget": budget,
        "settings": settings,
        "resolved_settings": tree.settings,
        "curiosity": tree.curiosity,
        "num_envs": len(tree.factors),
        "levels": tree.levels,
        "seconds": seconds,
        "simulated_steps": population.simulated_steps,
        "nodes": nodes,
        "summary": summary,
        "codes": tree.codes.tolist(),
    }


def campaign(
    grids: list[str], seeds: list[int], budget: str, settings: dict[str, Any], out: Path, workers: int | None
) -> list[dict]:
    """Run every (grid, seed) not yet recorded in ``out``; returns all records of ``out``."""
    records = json.loads(out.read_text())["records"] if out.exists() else []
    done = {record_key(r["grid"], r["seed"], r["budget"], r["settings"]) for r in records}
    for name in grids:
        for seed in seeds:
            if record_key(name, seed, budget, settings) in done:
                continue
            record = run_tree(FAMILY[name], seed, budget, settings, workers)
            records.append(record)
            write_json_atomic(out, {"env_id": ENV_ID, "records": records})
            s = record["summary"]
            print(
                f"{name} seed {seed}: path-disentangled {s['path_disentangled']}, level-consistent "
                f"{s['level_consistent']} ({record['seconds']:.0f} s)",
                flush=True,
            )
    return records


def _settings_text(record: dict) -> str:
    """The settings that tell the methods apart, resolved (records written before the curiosity
    was recorded ran the then-default paper score, without a resolution or a balance term)."""
    resolved, curiosity = record["resolved_settings"], record.get("curiosity", {})
    return (
        f"score={curiosity.get('score', 'paper')}, resolution={curiosity.get('resolution', 0)}, "
        f"reference={resolved['novelty_reference']}, measure={resolved['novelty_measure']}, "
        f"balance={resolved.get('balance', 0)}"
        + (
            f", balance_minority={minority:.3g}"
            if (minority := resolved.get("balance_minority", 0.5)) != 0.5
            else ""
        )
        + (
            f", split={choice} (margin {resolved.get('consensus_margin', 0.1):.3g})"
            if (choice := resolved.get("split_choice", "best")) != "best"
            else ""
        )
        + (f", crossing={weight:.3g}" if (weight := resolved.get("crossing", 0)) else "")
        + (", rest first" if resolved.get("rest_first") else "")
        + (", shared experiments" if resolved.get("shared_experiments") else "")
        + (f", restarts={restarts}" if (restarts := resolved.get("restarts", 1)) != 1 else "")
        + (f", features={'+'.join(names)}" if (names := curiosity.get("features")) else "")
    )


def summary_table(records: list[dict]) -> list[str]:
    """One row per part, budget and settings: trees path-disentangled and level-consistent, cost."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((part_of(r["grid"]), r["budget"], _settings_text(r)), []).append(r)
    lines = [
        "| part | budget | settings | trees | path-disentangled | level-consistent "
        "| simulated steps per tree | wall time per tree |",
        "|---|---|---|---|---|---|---|---|",
    ]
    order = list(PART_TITLES)
    for (part, budget, given), rows in sorted(
        groups.items(), key=lambda g: (order.index(g[0][0]), *g[0][1:])
    ):
        verdicts = [tree_summary(r["nodes"]) for r in rows]
        ok = sum(v["path_disentangled"] for v in verdicts)
        level = sum(v["level_consistent"] for v in verdicts)
        steps = [r["simulated_steps"] for r in rows if "simulated_steps" in r]
        cost = f"{np.mean(steps) / 1e6:.2f} M" if len(steps) == len(rows) else "-"
        lines.append(
            f"| {part.replace('_', ' ')} | {budget} | {given} | {len(rows)} "
            f"| {ok} ({100 * ok / len(rows):.0f} %) | {level} | {cost} "
            f"| {np.mean([r['seconds'] for r in rows]) / 60:.1f} min |"
        )
    return lines


def markdown(records: list[dict]) -> str:
    """A summary, then tables of the held-out and the tuned part, one row per tree."""
    lines = ["### Summary", "", *summary_table(records), ""]
    for part in PART_TITLES:
        rows = [r for r in records if part_of(r["grid"]) == part]
        if not rows:
            continue
        lines += [
            f"### {PART_TITLES[part]}",
            "",
            "| grid | envs | seed | budget | settings | per node: isolated (alignment, envs) "
            "| path-disentangled | level-consistent | wall time |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in sorted(rows, key=lambda r: (r["budget"], _settings_text(r), r["grid"], r["seed"])):
            nodes = [f"{n['path'] or 'root'}: {node_label(n)}" for n in r["nodes"]]
            s = tree_summary(r["nodes"])
            lines.append(
                f"| {r['grid']} | {r['num_envs']} | {r['seed']} | {r['budget']} | {_settings_text(r)} "
                f"| {'; '.join(nodes)} | "
                f"{'yes' if s['path_disentangled'] else 'no'} | {'yes' if s['level_consistent'] else 'no'} | "
                f"{r['seconds'] / 60:.1f} min |"
            )
        lines.append("")
    return "\n".join(lines)


DOC = Path(__file__).resolve().parents[1] / "docs" / "population_family.md"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", choices=tuple(PARTS), help="run this part's grids")
    parser.add_argument("--grids", nargs="+", default=None, help="a subset of the part's grids")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--budget", choices=sorted(BUDGETS), default="full")
    parser.add_argument("--novelty", type=float, default=None)
    parser.add_argument("--novelty-measure", default=None)
    parser.add_argument("--novelty-reference", default=None)
    parser.add_argument("--balance", type=float, default=None)
    parser.add_argument("--balance-minority", type=float, default=None)
    parser.add_argument("--split-choice", default=None)
    parser.add_argument("--consensus-margin", type=float, default=None)
    parser.add_argument("--crossing", type=float, default=None)
    parser.add_argument("--rest-first", action=argparse.BooleanOptionalAction, default=None)
    parser.add_argument("--shared-experiments", action=argparse.BooleanOptionalAction, default=None)
    parser.add_argument("--restarts", type=int, default=None)
    parser.add_argument("--score", default=None, help="the curiosity's score (its default if not given)")
    parser.add_argument("--resolution", type=float, default=None, help="the curiosity's resolution")
    parser.add_argument(
        "--features", nargs="+", default=None, help="the curiosity's features (default: the env's)"
    )
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", type=Path, help="the records (JSON) of --part, resumed if present")
    parser.add_argument(
        "--tabulate", type=Path, nargs="+", default=[], help="record files to tabulate too (no runs)"
    )
    parser.add_argument("--doc", nargs="?", const=DOC, type=Path, default=None, help="write the tables here")
    args = parser.parse_args()
    records = [r for path in args.tabulate for r in json.loads(path.read_text())["records"]]
    if args.part is not None:
        if args.out is None:
            raise SystemExit("--part needs --out (the records file)")
        records += run_part(args)
    elif not records:
        raise SystemExit("give --part and --out to run, or --tabulate FILES")
    text = markdown(records)
    print(text)
    if args.doc is not None:
        header = (
            "# Discovery on a family of populations\n\n"
            "Generated by `experiments/population_family.py` (the grids, the held-out parts and the rules\n"
            "are in its docstring). Budgets: `full` is the env's defaults, `reduced` 15 plans x 5\n"
            "iterations.\n\n"
        )
        write_atomic(args.doc, header + text + "\n")


def run_part(args: argparse.Namespace) -> list[dict]:
    """Run (or resume) ``args.part``'s campaign; returns the records of ``args.out``."""
    part = PARTS[args.part]
    grids = args.grids or list(part)
    outside = sorted(set(grids) - set(part))
    if outside:
        raise SystemExit(f"grids {outside} are not in the {args.part} part {list(part)}")
    settings = {
        k: v
        for k, v in {
            "novelty": args.novelty,
            "novelty_measure": args.novelty_measure,
            "novelty_reference": args.novelty_reference,
            "balance": args.balance,
            "balance_minority": args.balance_minority,
            "split_choice": args.split_choice,
            "consensus_margin": args.consensus_margin,
            "crossing": args.crossing,
            "rest_first": args.rest_first,
            "shared_experiments": args.shared_experiments,
            "restarts": args.restarts,
            "score": args.score,
            "resolution": args.resolution,
            "features": args.features,
        }.items()
        if v is not None
    }
    return campaign(grids, args.seeds, args.budget, settings, args.out, args.workers)


if __name__ == "__main__":
    main()
