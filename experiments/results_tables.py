"""The results tables of docs/results.md: discovery on an env for several seeds, every level scored.

For each seed, runs ``discover`` with the defaults (the env's CEM settings, the paper's; the flags
override the novelty and curiosity settings, ``--novelty 0`` switches the novelty term off;
``--simulator mujoco`` runs the TriFinger scenes on MuJoCo), then
reports per level which factor each experiment isolates (alignment >= 0.9 with 25 % of the node's
envs on each side), whether the tree is path-disentangled and level-consistent, and the wall time.
Prints a Markdown table and, with ``--doc`` (default file: docs/results.md), replaces the block
between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` (NAME: ``--block``, default the
env ID; a new block is appended). ``--from-json`` tabulates rows saved by ``--out`` (seconds, no
simulation).

Usage::

    python experiments/results_tables.py --env CausalShapeSizeMass-v0 --levels 3 --seeds 0 1 2 3 4 \\
        --out runs/results_shape_size_mass.json --trees runs/ssm --doc
    python experiments/results_tables.py --from-json runs/results_shape_size_mass.json --doc
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from cc_agents import ExperimentTree, discover
from cc_agents.io import replace_doc_block, write_json_atomic
from cc_agents.report import node_label, node_report, tree_summary
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

NOVELTY_SETTINGS = ("novelty", "novelty_measure", "novelty_reference", "balance")
"""The settings every table states (resolved, so that a table keeps its meaning when defaults change),
with the curiosity's ``score``."""
FLAG_SETTINGS = (
    *NOVELTY_SETTINGS,
    "balance_minority",
    "split_choice",
    "consensus_margin",
    "crossing",
    "rest_first",
    "shared_experiments",
)
"""The discovery settings the command line can set; a table states the last six where they are not
the defaults'."""


def run(
    env_id: str,
    levels: int,
    seeds: list[int],
    workers: int | None,
    trees: Path | None = None,
    out: Path | None = None,
    resume: Path | None = None,
    curiosity_settings: dict | None = None,
    simulator: str | None = None,
    **settings: float,
) -> list[dict]:
    """One discovery per seed; returns per-seed rows (nodes, summary, seconds, simulated steps).
    Saves each tree as ``trees/tree_<seed>.json`` when ``trees`` is given. Seeds that ``out``
    already holds for the same env, levels and settings are kept, not rerun (a campaign cut off
    resumes). With ``resume`` (the ``--out`` JSON of a shallower run saved with ``--trees``), each
    seed's saved tree is deepened instead, and its wall time is the saved run's plus the
    deepening's. ``curiosity_settings`` are fields of the curiosity (``score``, ``resolution``);
    ``simulator`` the TriFinger scenes' (None: the default, pybullet)."""
    curiosity = CausalCuriosity(**(curiosity_settings or {}))
    given = {**settings, **(curiosity_settings or {})}
    rows = []
    if out is not None and out.exists():
        saved = json.loads(out.read_text())
        key = (saved["env_id"], saved["levels"], saved.get("settings", {}), saved.get("simulator"))
        if key == (env_id, levels, given, simulator):
            rows = [row for row in saved["rows"] if row["seed"] in seeds]
    done = {row["seed"] for row in rows}
    previous = {}
    if resume is not None:
        saved = json.loads(resume.read_text())
        previous = {row["seed"]: row["seconds"] for row in saved["rows"]}
        resume_trees = Path(saved["trees"])
    population = make_population(env_id, workers=workers, **({"simulator": simulator} if simulator else {}))
    try:
        for seed in seeds:
            if seed in done:
                continue
            shallow = None
            if resume is not None:
                if seed not in previous:
                    raise SystemExit(f"{resume} has no row for seed {seed}")
                shallow = ExperimentTree.load(resume_trees / f"tree_{seed}.json")
            start, steps = time.perf_counter(), population.simulated_steps
            tree = discover(
                population,
                levels=levels,
                seed=seed,
                curiosity=curiosity,
                progress=False,
                resume=shallow,
                **settings,
            )
            seconds = time.perf_counter() - start + previous.get(seed, 0.0)
            if trees is not None:
                tree.save(trees / f"tree_{seed}.json")
            nodes = node_report(tree, population.factor_relations)
            summary = tree_summary(nodes)
            rows.append(
                {
                    "seed": seed,
                    "seconds": seconds,
                    "simulated_steps": population.simulated_steps - steps,
                    "nodes": nodes,
                    "summary": summary,
                    "codes": tree.codes.tolist(),
                    "novelty_settings": {
                        **{k: tree.settings[k] for k in NOVELTY_SETTINGS},
                        **_choice_settings(tree.settings),
                        "score": tree.curiosity["score"],
                        "resolution": tree.curiosity["resolution"],
                    },
                }
            )
            print(f"seed {seed}: {summary} ({seconds:.0f} s)", flush=True)
            if out is not None:  # after every seed, so that a cut-off run keeps what it measured
                rows.sort(key=lambda row: row["seed"])
                saved = {"env_id": env_id, "levels": levels, "settings": given, "rows": rows}
                if simulator is not None:
                    saved["simulator"] = simulator
                if trees is not None:
                    saved["trees"] = str(trees.resolve())
                write_json_atomic(out, saved)
    finally:
        population.close()
    return rows


def _choice_settings(settings: dict) -> dict:
    """The balance minority, the split choice, the crossing charge, rest first and shared experiments
    of a tree's ``settings``, where not the defaults."""
    stated = {}
    if settings.get("balance_minority", 0.5) != 0.5:
        stated["balance_minority"] = settings["balance_minority"]
    if settings.get("split_choice", "best") != "best":
        stated["split_choice"] = settings["split_choice"]
        stated["consensus_margin"] = settings["consensus_margin"]
    if settings.get("crossing", 0):
        stated["crossing"] = settings["crossing"]
    if settings.get("rest_first"):
        stated["rest_first"] = True
    if settings.get("shared_experiments"):
        stated["shared_experiments"] = True
    return stated


def markdown(
    env_id: str, levels: int, rows: list[dict], settings: dict | None = None, simulator: str | None = None
) -> str:
    """The Markdown table of ``rows`` (``settings``: the discovery settings given, for the title;
    ``simulator``: the TriFinger scenes', where not the default)."""
    header = [
        "seed",
        *[f"level {k}: isolated (alignment)" for k in range(levels)],
        "path-disentangled",
        "level-consistent",
        "simulated steps",
        "wall time",
    ]
    # Rows record the resolved novelty settings; older rows only the settings that were given.
    stated = rows[0].get("novelty_settings", settings or {}) if rows else settings or {}
    given = ", ".join(f"{k}={v}" for k, v in stated.items())
    lines = [
        f"`{env_id}`{' on ' + simulator if simulator else ''}, {levels} level(s)"
        f"{', ' + given if given else ''}:",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for row in rows:
        cells = [str(row["seed"])]
        for level in range(levels):
            parts = []
            for n in (n for n in row["nodes"] if n["level"] == level):
                parts.append(node_label(n, unit=" envs"))
            cells.append("; ".join(parts) or "-")
        summary = tree_summary(row["nodes"])
        cells += [
            "yes" if summary["path_disentangled"] else "no",
            "yes" if summary["level_consistent"] else "no",
            f"{row['simulated_steps'] / 1e6:.2f} M" if "simulated_steps" in row else "-",
            f"{row['seconds'] / 60:.1f} min",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    verdicts = [tree_summary(r["nodes"]) for r in rows]
    path_ok = sum(v["path_disentangled"] for v in verdicts)
    level_ok = sum(v["level_consistent"] for v in verdicts)
    lines += [
        "",
        f"Path-disentangled: {path_ok} of {len(rows)} seeds; level-consistent: {level_ok} of {len(rows)}.",
    ]
    return "\n".join(lines)


def rejudge(path: Path) -> dict:
    """Recompute every row's node report and summary of the ``--out`` JSON ``path`` from its saved
    trees (the run's ``--trees`` folder), with the env's factor relations; the times and costs are
    kept. For judging rules that changed after a run. Rewrites ``path``; returns its content."""
    import gymnasium as gym

    saved = json.loads(path.read_text())
    if not saved.get("trees"):
        raise SystemExit(f"{path} was written without --trees: there is nothing to rejudge")
    env = gym.make(saved["env_id"])
    relations = dict(getattr(env.unwrapped, "factor_relations", {}))
    env.close()
    for row in saved["rows"]:
        tree = ExperimentTree.load(Path(saved["trees"]) / f"tree_{row['seed']}.json")
        row["nodes"] = node_report(tree, relations)
        row["summary"] = tree_summary(row["nodes"])
    write_json_atomic(path, saved)
    return saved


RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results.md"
"""The document the tables live in."""


def replace_block(doc: Path, block: str, text: str) -> None:
    """Replace the block of ``doc`` between the results markers named ``block`` (atomically); a block
    the document lacks is appended at its end."""
    replace_doc_block(doc, "results", block, text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="CausalShapeSizeMass-v0")
    parser.add_argument("--levels", type=int, default=3)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--simulator", default=None, help="the TriFinger scenes' (default: pybullet)")
    parser.add_argument("--novelty", type=float, default=None, help="DiscoverySettings.novelty")
    parser.add_argument("--novelty-measure", default=None, help="DiscoverySettings.novelty_measure")
    parser.add_argument("--novelty-reference", default=None, help="DiscoverySettings.novelty_reference")
    parser.add_argument("--balance", type=float, default=None, help="DiscoverySettings.balance")
    parser.add_argument(
        "--balance-minority", type=float, default=None, help="DiscoverySettings.balance_minority"
    )
    parser.add_argument("--split-choice", default=None, help="DiscoverySettings.split_choice")
    parser.add_argument(
        "--consensus-margin", type=float, default=None, help="DiscoverySettings.consensus_margin"
    )
    parser.add_argument("--crossing", type=float, default=None, help="DiscoverySettings.crossing")
    parser.add_argument(
        "--rest-first",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="DiscoverySettings.rest_first",
    )
    parser.add_argument(
        "--shared-experiments",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="DiscoverySettings.shared_experiments",
    )
    parser.add_argument("--score", default=None, help="the curiosity's score (CausalCuriosity.score)")
    parser.add_argument("--resolution", type=float, default=None, help="CausalCuriosity.resolution")
    parser.add_argument("--out", default=None, help="write the rows as JSON")
    parser.add_argument("--trees", default=None, help="save every seed's tree in this folder")
    parser.add_argument(
        "--resume", default=None, help="--out JSON of a shallower run saved with --trees: deepen its trees"
    )
    parser.add_argument("--from-json", default=None, help="tabulate rows saved by --out instead of running")
    parser.add_argument(
        "--rejudge", action="store_true", help="with --from-json: judge its saved trees anew (see rejudge)"
    )
    parser.add_argument("--block", default=None, help="results block name (default: the env ID)")
    parser.add_argument(
        "--doc", nargs="?", const=str(RESULTS), default=None, help="update this file (docs/results.md)"
    )
    args = parser.parse_args()
    if args.rejudge and not args.from_json:
        raise SystemExit("--rejudge needs --from-json (the rows and trees to judge)")
    if args.from_json:
        saved = (
            rejudge(Path(args.from_json)) if args.rejudge else json.loads(Path(args.from_json).read_text())
        )
        env_id, levels, settings, rows = (
            saved["env_id"],
            saved["levels"],
            saved.get("settings", {}),
            saved["rows"],
        )
        simulator = saved.get("simulator")
    else:
        env_id, levels = args.env, args.levels
        given = {name: getattr(args, name) for name in FLAG_SETTINGS}
        settings = {name: value for name, value in given.items() if value is not None}
        trees = Path(args.trees) if args.trees else None
        out = Path(args.out) if args.out else None
        resume = Path(args.resume) if args.resume else None
        curiosity = {k: getattr(args, k) for k in ("score", "resolution") if getattr(args, k) is not None}
        simulator = args.simulator
        rows = run(
            env_id, levels, args.seeds, args.workers, trees, out, resume, curiosity, simulator, **settings
        )
        settings.update(curiosity)
    text = markdown(env_id, levels, rows, settings, simulator)
    print(text)
    if args.doc:
        replace_block(Path(args.doc), args.block or env_id, text)


if __name__ == "__main__":
    main()
