"""A benchmark of populations nobody tuned discovery to: hierarchical discovery on a family of grids.

The paper's grids are regular (5 masses x 6 sizes x 2 shapes). Users bring their own: two sizes or
six, masses unevenly spaced or with a gap, one shape or both, unbalanced counts, factors sampled
rather than gridded. Every grid of :data:`FAMILY` is a ``CausalShapeSizeMass-v0`` population; a tree
gets one level per factor that varies in it, and is scored by the rules of ``cc_agents.metrics``
(each node of >= 8 envs isolates a factor when one threshold or category reproduces its split with
alignment >= 0.9, and a split that several factors reproduce equally well isolates whichever its
path allows; path-disentangled: every judged node isolates one, no factor twice on a path;
level-consistent: one factor per level).

The family is split once, here, into a part that settings may be tuned on and a part held out of all
tuning (:data:`HELD_OUT`, fixed from this file's first commit): the held-out figure is the honest
one. A second to a fifth held-out part (:data:`HELD_OUT_2`, :data:`HELD_OUT_3`,
:data:`HELD_OUT_4`, :data:`HELD_OUT_5`) were each fixed after the one before had been seen, for
settings chosen since.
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
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents import discover
from cc_agents.io import write_atomic, write_json_atomic
from cc_agents.report import node_label, node_report, tree_summary
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

ENV_ID = "CausalShapeSizeMass-v0"
BOTH = ("cube", "sphere")


@dataclass(frozen=True)
class Grid:
    """One population of the family: a full factorial of ``masses x sizes x shapes`` with each size
    repeated ``size_counts`` times in the order given (unbalanced counts), or ``sampled`` envs drawn
    uniformly from the training ranges with ``sample_seed``."""

    name: str
    what: str
    masses: tuple[float, ...] = ()
    sizes: tuple[float, ...] = ()
    shapes: tuple[str, ...] = BOTH
    sampled: int = 0
    sample_seed: int = 0

    def factors(self) -> list[dict[str, Any]]:
        if self.sampled:
            rng = np.random.default_rng(self.sample_seed)
            return [
                {
                    "mass": round(float(rng.uniform(0.1, 0.5)), 4),
                    "size": round(float(rng.uniform(0.05, 0.10)), 4),
                    "shape": self.shapes[int(rng.integers(len(self.shapes)))],
                }
                for _ in range(self.sampled)
            ]
        return [
            {"mass": m, "size": s, "shape": shape}
            for shape in self.shapes
            for s in self.sizes
            for m in self.masses
        ]

    def levels(self) -> int:
        """One level per factor that takes more than one value."""
        factors = self.factors()
        return sum(len({f[name] for f in factors}) > 1 for name in ("mass", "size", "shape"))


FAMILY: dict[str, Grid] = {
    grid.name: grid
    for grid in (
        # -- the part settings may be tuned on --------------------------------------------------
        Grid(
            "uneven8x2x2",
            "8 masses (4 light, 4 heavy, uneven) x 2 sizes x 2 shapes",
            masses=(0.10, 0.13, 0.17, 0.22, 0.38, 0.41, 0.46, 0.50),
            sizes=(0.05, 0.09),
        ),
        Grid("m3s2x2", "3 masses x 2 sizes x 2 shapes", masses=(0.1, 0.3, 0.5), sizes=(0.06, 0.10)),
        Grid(
            "gap4x6cube",
            "4 masses with a gap x 6 sizes, cubes",
            masses=(0.10, 0.15, 0.40, 0.45),
            sizes=(0.05, 0.06, 0.07, 0.08, 0.09, 0.10),
            shapes=("cube",),
        ),
        Grid("sampled32", "32 envs sampled: mass, size, shape", sampled=32, sample_seed=101),
        Grid("sampled20cube", "20 cubes sampled: mass, size", shapes=("cube",), sampled=20, sample_seed=303),
        # -- held out of all tuning --------------------------------------------------------------
        Grid(
            "uneven5x3x2",
            "5 uneven masses x 3 uneven sizes x 2 shapes",
            masses=(0.10, 0.18, 0.25, 0.42, 0.50),
            sizes=(0.05, 0.065, 0.10),
        ),
        Grid(
            "m6s2sphere",
            "6 masses x 2 sizes, spheres",
            masses=(0.10, 0.18, 0.26, 0.34, 0.42, 0.50),
            sizes=(0.06, 0.09),
            shapes=("sphere",),
        ),
        Grid(
            "unbalanced4x4x2",
            "4 masses x 4 sizes (3 small, 1 big: a 3:1 size split) x 2 shapes",
            masses=(0.1, 0.2, 0.4, 0.5),
            sizes=(0.05, 0.055, 0.06, 0.10),
        ),
        Grid("sampled24cube", "24 cubes sampled: mass, size", shapes=("cube",), sampled=24, sample_seed=202),
        # -- the second held-out part ------------------------------------------------------------
        Grid("sampled28", "28 envs sampled: mass, size, shape", sampled=28, sample_seed=404),
        Grid("sampled18cube", "18 cubes sampled: mass, size", shapes=("cube",), sampled=18, sample_seed=505),
        Grid(
            "gap5x4sphere",
            "5 masses with a gap x 4 sizes with a gap, spheres",
            masses=(0.10, 0.14, 0.20, 0.42, 0.50),
            sizes=(0.05, 0.06, 0.085, 0.10),
            shapes=("sphere",),
        ),
        Grid(
            "m4s3x2",
            "4 masses x 3 sizes x 2 shapes",
            masses=(0.12, 0.24, 0.36, 0.48),
            sizes=(0.05, 0.075, 0.10),
        ),
        # -- the third held-out part -------------------------------------------------------------
        Grid("sampled30", "30 envs sampled: mass, size, shape", sampled=30, sample_seed=606),
        Grid("sampled22cube", "22 cubes sampled: mass, size", shapes=("cube",), sampled=22, sample_seed=707),
        Grid(
            "m3s5cube",
            "3 masses x 5 sizes, cubes",
            masses=(0.10, 0.25, 0.50),
            sizes=(0.05, 0.0625, 0.075, 0.0875, 0.10),
            shapes=("cube",),
        ),
        Grid(
            "m5s2x2uneven",
            "5 uneven masses x 2 sizes x 2 shapes",
            masses=(0.10, 0.12, 0.30, 0.44, 0.50),
            sizes=(0.055, 0.085),
        ),
        # -- the fourth held-out part ------------------------------------------------------------
        Grid("sampled26", "26 envs sampled: mass, size, shape", sampled=26, sample_seed=808),
        Grid("sampled25cube", "25 cubes sampled: mass, size", shapes=("cube",), sampled=25, sample_seed=909),
        Grid(
            "m4s4cube",
            "4 uneven masses x 4 sizes, cubes",
            masses=(0.10, 0.16, 0.34, 0.50),
            sizes=(0.05, 0.065, 0.08, 0.10),
            shapes=("cube",),
        ),
        Grid(
            "m6s2x2",
            "6 masses x 2 sizes x 2 shapes",
            masses=(0.10, 0.18, 0.26, 0.34, 0.42, 0.50),
            sizes=(0.06, 0.095),
        ),
        # -- the fifth held-out part -------------------------------------------------------------
        Grid("sampled34", "34 envs sampled: mass, size, shape", sampled=34, sample_seed=1010),
        Grid("sampled23cube", "23 cubes sampled: mass, size", shapes=("cube",), sampled=23, sample_seed=1111),
        Grid(
            "m5s3x2gap",
            "5 masses with a gap x 3 uneven sizes x 2 shapes",
            masses=(0.10, 0.14, 0.18, 0.40, 0.50),
            sizes=(0.05, 0.07, 0.10),
        ),
        Grid(
            "m8s2cube",
            "8 masses x 2 sizes, cubes",
            masses=(0.10, 0.16, 0.21, 0.27, 0.33, 0.39, 0.44, 0.50),
            sizes=(0.06, 0.09),
            shapes=("cube",),
        ),
    )
}
"""The family, by name."""

HELD_OUT = ("uneven5x3x2", "m6s2sphere", "unbalanced4x4x2", "sampled24cube")
"""Grids held out of all tuning (with 3 seeds: 12 trees). Never change this list."""
HELD_OUT_2 = ("sampled28", "sampled18cube", "gap5x4sphere", "m4s3x2")
"""A second held-out part (12 trees), fixed on 2026-12-18 after the first had been run with the
defaults of that day and its failures seen: run it only with settings frozen before it is run.
Never change this list."""
HELD_OUT_3 = ("sampled30", "sampled22cube", "m3s5cube", "m5s2x2uneven")
"""A third held-out part (12 trees), fixed on 2026-12-20 after the second had been run with
``novelty_measure="groups_beyond_chance"`` and before ``shared_experiments`` was screened: run it
only with settings frozen before it is run. Never change this list."""
HELD_OUT_4 = ("sampled26", "sampled25cube", "m4s4cube", "m6s2x2")
"""A fourth held-out part (12 trees), fixed on 2026-12-21 after the third had been seen and before
the ``block_turn`` feature and the crossing charge at the root under ``shared_experiments`` were
screened: run it only with settings frozen before it is run. Never change this list."""
HELD_OUT_5 = ("sampled34", "sampled23cube", "m5s3x2gap", "m8s2cube")
"""A fifth held-out part (12 trees), fixed on 2026-12-21 after the fourth had been seen and before
CEM restarts were screened: run it only with settings frozen before it is run. Never change this
list."""
PARTS: dict[str, tuple[str, ...]] = {
    "tuned": tuple(
        name for name in FAMILY
        if name not in HELD_OUT + HELD_OUT_2 + HELD_OUT_3 + HELD_OUT_4 + HELD_OUT_5
    ),
    "held_out": HELD_OUT,
    "held_out_2": HELD_OUT_2,
    "held_out_3": HELD_OUT_3,
    "held_out_4": HELD_OUT_4,
    "held_out_5": HELD_OUT_5,
}
"""The grids of each part, by part name."""
TUNED = PARTS["tuned"]

BUDGETS: dict[str, dict[str, int]] = {
    "full": {},
    "reduced": {"num_plans": 15, "iterations": 5},
}
"""CEM budget overrides: ``full`` is the env's defaults (the paper's: 30 plans, 10 iterations)."""


CURIOSITY_SETTINGS = frozenset(f.name for f in fields(CausalCuriosity))
"""Settings of a run that are the curiosity's (the rest are discovery settings)."""


def part_of(grid: str) -> str:
    """The name of the part (a key of :data:`PARTS`) that holds ``grid``."""
    return next(part for part, grids in PARTS.items() if grid in grids)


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
