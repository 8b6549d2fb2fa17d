"""The downstream campaign: Curious, Vanilla CEM and Additive on Lifting and Travel, and its tables.

Each (task, planner, seed) run is :func:`cc_agents.downstream.run.run_downstream` in
``<runs>/<task>_<planner>_<seed>``, with the goal of seed S (``goal_seed = S``: the three planners of a
seed face the same task). Curious of seed S fine-tunes the plan of the Mass tree discovered with seed S
(``<runs>/trees/tree_<S>.json``, discovered once, used for both tasks; its cost is reported apart).
After every finished run its ``result.json`` is appended to ``experiments/records/downstream.json``, so
an interrupted campaign resumes where it stopped.

``--tabulate`` reads the records and writes ``docs/downstream.md`` (with ``--doc``) and its figures:
per task, the zero-shot reward (each planner's first iteration; for Curious also its discovered plan
alone), the final reward on the training and the unseen masses, the timesteps each planner needs to
close :data:`THRESHOLD` of the gap between the robot at rest and Vanilla CEM's final reward, the
ratio Vanilla / Curious, the paired differences behind the paper's claims, the furthest the blocks
got along the goal per mass, and the curves (mean, 95 % band and the worst seed).

    python experiments/downstream_campaign.py --seeds 0 1 2 3 4
    python experiments/downstream_campaign.py --tabulate --doc

``--simulator mujoco`` runs the same campaign on MuJoCo's scenes (its trees discovered there too),
with files of its own: ``runs/downstream_mujoco``, ``experiments/records/downstream_mujoco.json``,
``docs/downstream_mujoco.md``; the records of one file never mix simulators.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.cli_flags import add_simulator_flag, recorded_simulator
from cc_agents.downstream import PLANNERS, TASK_ENVS
from cc_agents.downstream.run import curious_tree, run_downstream
from cc_agents.io import write_atomic, write_json_atomic
from cc_agents.metrics import fmt_interval, interval
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR, simulators

RUNS = Path("runs/downstream")
RECORDS = Path("experiments/records/downstream.json")
DOC = Path("docs/downstream.md")
FIGURES = Path("docs/figures")
THRESHOLD = 0.9
"""A planner has learnt the task once its best plan closed this fraction of the gap between the
robot at rest and Vanilla CEM's final reward (same seed)."""


def load_records(path: Path) -> list[dict[str, Any]]:
    return json.loads(path.read_text())["runs"] if path.exists() else []


def suffixed(path: Path, simulator: str) -> Path:
    """``path`` for ``simulator``'s campaign: the default's name with ``_<simulator>`` for MuJoCo."""
    if simulator == DEFAULT_SIMULATOR:
        return path
    return path.with_name(f"{path.stem}_{simulator}{path.suffix}")


def task_figure(figure: Path, task: str) -> Path:
    """A task's figure beside the campaign's ``figure`` name: ``downstream[_<simulator>]_<task>.png``."""
    return figure.with_name(f"{figure.stem}_{task}{figure.suffix}")


def check_simulator(records: list[dict[str, Any]], path: Path, simulator: str) -> None:
    """Refuse records of another simulator: one records file holds one simulator's runs."""
    others = {recorded_simulator(r) for r in records} - {simulator}
    if others:
        raise SystemExit(
            f"{path} holds runs on {sorted(others)}; --simulator {simulator} needs a records "
            "file of its own (--records)"
        )


def run_campaign(args: argparse.Namespace) -> None:
    records = load_records(args.records)
    check_simulator(records, args.records, args.simulator)
    done = {(r["task"], r["planner"], r["seed"]) for r in records}
    for seed in args.seeds:
        for task in args.tasks:
            for planner in args.planners:
                if (task, planner, seed) in done:
                    continue
                out = args.runs / f"{task}_{planner}_{seed}"
                tree = None
                if planner == "curious":
                    tree = args.runs / "trees" / f"tree_{seed}.json"
                    if not tree.exists():
                        curious_tree(seed, progress=not args.quiet, simulator=args.simulator).save(tree)
                if (out / "result.json").exists():
                    record = json.loads((out / "result.json").read_text())
                else:
                    record = run_downstream(
                        task,
                        planner,
                        out,
                        seed=seed,
                        tree=tree,
                        video=seed == args.seeds[0],
                        progress=not args.quiet,
                        simulator=args.simulator,
                        **cem_overrides(args),
                    )
                runs = load_records(args.records)
                runs.append(record)
                write_json_atomic(args.records, {"runs": runs})
                final = record["final"]["train"]["reward"]
                print(
                    f"{task} {planner} seed {seed}: final reward {final:.3f}, {record['wall_s']:.0f} s",
                    flush=True,
                )


def cem_overrides(args: argparse.Namespace) -> dict[str, int]:
    return {k: v for k, v in (("num_plans", args.plans), ("iterations", args.iterations)) if v is not None}


# -- tables -----------------------------------------------------------------------------------------


def steps_to(record: dict[str, Any], target: float) -> int | None:
    """Timesteps after which the run's best-so-far reward first reached ``target`` (None: never)."""
    for row in record["curve"]:
        if row["reward_best_so_far"] >= target:
            return int(row["timesteps"])
    return None


def threshold(vanilla: dict[str, Any]) -> float:
    rest = vanilla["rest"]["train"]["reward"]
    return rest + THRESHOLD * (vanilla["final"]["train"]["reward"] - rest)


def _by(records: list[dict[str, Any]], task: str) -> dict[str, dict[int, dict[str, Any]]]:
    out: dict[str, dict[int, dict[str, Any]]] = {p: {} for p in PLANNERS}
    for r in records:
        if r["task"] == task:
            out[r["planner"]][r["seed"]] = r
    return out


def _paired(a: dict[int, dict], b: dict[int, dict], value: Any, digits: int = 3) -> str:
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return "-"
    return fmt_interval([value(a[s]) - value(b[s]) for s in seeds], digits) + f" (n={len(seeds)})"


def tabulate_task(records: list[dict[str, Any]], task: str, figure: Path | None) -> list[str]:
    runs = _by(records, task)
    runs = {p: rs for p, rs in runs.items() if rs}
    if not runs:
        return []
    any_run = next(iter(next(iter(runs.values())).values()))
    per_iteration = any_run["curve"][0]["timesteps"]
    budget = any_run["curve"][-1]["timesteps"]
    s = any_run["settings"]
    lines = [
        f"### `{TASK_ENVS[task]}`",
        "",
        f"CEM: {s['num_plans']} plans x {s['iterations']} iterations ({per_iteration:,} timesteps per "
        f"iteration over the 5 training masses, {budget:,} in all); Curious's first box ± "
        f"{s['curious_width']}, Additive's curiosity weight {s['additive_weight']} (x the rest plan's "
        "summed error). Reward per trajectory (-sum over 198 steps of the block-goal distance, m), mean over "
        "the envs; mean ± 95 % t-interval over seeds.",
        "",
        "| planner | seeds | zero-shot (first iteration's best) | discovered plan alone | final, training "
        "masses | final, unseen masses | robot at rest | timesteps to the threshold |",
        "|---|---|---|---|---|---|---|---|",
    ]
    vanilla = runs.get("vanilla", {})
    reached: dict[str, dict[int, int | None]] = {}
    for planner, by_seed in runs.items():
        rs = [by_seed[k] for k in sorted(by_seed)]
        reached[planner] = {
            seed: steps_to(r, threshold(vanilla[seed])) if seed in vanilla else None
            for seed, r in by_seed.items()
        }
        hits = [v for v in reached[planner].values() if v is not None]
        hit_text = (
            f"{fmt_interval(hits)} ({len(hits)} of {len(rs)} reach it)" if hits else f"never (0 of {len(rs)})"
        )
        alone = (
            fmt_interval([r["zero_shot"]["train"]["reward"] for r in rs], 3) if planner == "curious" else "-"
        )
        lines.append(
            f"| {planner} | {len(rs)} | {fmt_interval([r['curve'][0]['reward_best'] for r in rs], 3)} | "
            f"{alone} | "
            f"{fmt_interval([r['final']['train']['reward'] for r in rs], 3)} | "
            f"{fmt_interval([r['final']['unseen_mass']['reward'] for r in rs], 3)} | "
            f"{fmt_interval([r['rest']['train']['reward'] for r in rs], 3)} | {hit_text} |"
        )
    lines += [
        "",
        f"Threshold: the robot at rest's reward plus {THRESHOLD:.0%} of the gap to Vanilla CEM's final "
        "reward (same seed and goal).",
    ]
    if "curious" in runs and vanilla:
        lines += ["", *ratio_lines(reached, runs, budget)]
    lines += ["", "Paired differences (same seed and goal):", "", "| difference | value |", "|---|---|"]
    claims = [
        ("curious", "vanilla", "zero-shot (first iteration's best)", lambda r: r["curve"][0]["reward_best"]),
        ("curious", "vanilla", "final, training masses", lambda r: r["final"]["train"]["reward"]),
        ("curious", "vanilla", "final, unseen masses", lambda r: r["final"]["unseen_mass"]["reward"]),
        ("additive", "vanilla", "final, training masses", lambda r: r["final"]["train"]["reward"]),
        ("additive", "curious", "final, training masses", lambda r: r["final"]["train"]["reward"]),
    ]
    for a, b, what, value in claims:
        if a in runs and b in runs:
            lines.append(f"| {a} − {b}, {what} | {_paired(runs[a], runs[b], value)} |")
    lines += ["", *progress_lines(runs, task)]
    if figure is not None:
        path = task_figure(figure, task)
        plot_curves(
            runs, path, f"{TASK_ENVS[task]}: reward per trajectory (mean, 95 % band, worst seed dashed)"
        )
        lines += ["", f"![curves](figures/{path.name})"]
    return lines


def ratio_lines(reached: dict[str, dict[int, int | None]], runs: dict[str, Any], budget: int) -> list[str]:
    """Vanilla / Curious timesteps to the threshold, per seed, and the discovery's cost beside it."""
    seeds = sorted(set(reached["curious"]) & set(reached["vanilla"]))
    cells, logs = [], []
    for seed in seeds:
        c, v = reached["curious"][seed], reached["vanilla"][seed]
        if c is None:
            cells.append(f"seed {seed}: Curious never")
        else:
            v_text = f"{v:,}" if v is not None else f"> {budget:,}"
            cells.append(f"seed {seed}: {v_text} / {c:,}")
            logs.append(np.log((v if v is not None else budget) / c))
    discovery = [r["discovery"]["timesteps"] for r in runs["curious"].values() if r.get("discovery")]
    lines = ["Vanilla / Curious timesteps to the threshold: " + "; ".join(cells) + "."]
    if 0 < len(logs) < 3:
        ratios = ", ".join(f"{np.exp(v):.2f}" for v in logs)
        lines.append(f"Ratio where both reach it: {ratios} (n={len(logs)}: too few seeds for an interval).")
    elif logs:
        mean, half = interval(logs)
        lines.append(
            f"Geometric mean ratio {np.exp(mean):.2f} (95 % interval {np.exp(mean - half):.2f}-"
            f"{np.exp(mean + half):.2f}, n={len(logs)}; a Vanilla run that never reaches it counts as the "
            "budget, so the ratio is a lower bound there). The paper: about 2.5."
        )
    if discovery:
        lines.append(
            f"Curious's discovery on the Mass scene cost {np.mean(discovery):,.0f} timesteps per seed, not "
            "counted in the ratio (the paper's comparison); counted, Curious needs that many more."
        )
    return lines


def progress_lines(runs: dict[str, Any], task: str) -> list[str]:
    """The furthest any plan of a planner moved each training mass along its goal (cm)."""
    what = "highest lift" if task == "lifting" else "furthest travel along the heading"
    masses = [f["mass"] for f in next(iter(next(iter(runs.values())).values()))["final"]["train"]["factors"]]
    lines = [
        f"The {what} any plan reached during the run, per training mass "
        "(cm, mean ± 95 % interval over seeds):",
        "",
        "| planner | " + " | ".join(f"{m} kg" for m in masses) + " |",
        "|---|" + "---|" * len(masses),
    ]
    for planner, by_seed in runs.items():
        values = np.array([r["progress_train"] for r in by_seed.values()]) * 100
        lines.append(
            f"| {planner} | " + " | ".join(fmt_interval(values[:, i], 1) for i in range(len(masses))) + " |"
        )
    return lines


def plot_curves(runs: dict[str, Any], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for planner, by_seed in runs.items():
        rs = list(by_seed.values())
        steps = np.array([row["timesteps"] for row in rs[0]["curve"]])
        values = np.array([[row["reward_best_so_far"] for row in r["curve"]] for r in rs])
        mean = values.mean(axis=0)
        half = np.array([interval(values[:, i])[1] for i in range(values.shape[1])])
        (line,) = ax.plot(steps, mean, label=f"{planner} (n={len(rs)})")
        ax.fill_between(steps, mean - half, mean + half, color=line.get_color(), alpha=0.2)
        worst = values[np.argmin(values[:, -1])]
        ax.plot(steps, worst, color=line.get_color(), linestyle="--", linewidth=1)
    ax.set_xlabel("timesteps")
    ax.set_ylabel("best reward per trajectory so far")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    write_atomic(path, buffer.getvalue())


def tabulate(records: list[dict[str, Any]], figure: Path | None, simulator: str = DEFAULT_SIMULATOR) -> str:
    flag = "" if simulator == DEFAULT_SIMULATOR else f" --simulator {simulator}"
    lines = [
        "# Downstream tasks: discovered experiments as pre-training"
        + ("" if simulator == DEFAULT_SIMULATOR else f" (on {simulator})"),
        "",
        f"Generated by `python experiments/downstream_campaign.py{flag} --tabulate --doc` from "
        f"`{suffixed(RECORDS, simulator)}`. The tasks and planners: "
        "`cc_envs.manipulation.downstream_tasks`, `cc_agents.downstream` (README, Downstream tasks).",
        "",
        "The same campaign on the other simulators: "
        + ", ".join(f"[{sim}]({suffixed(DOC, sim).name})" for sim in simulators() if sim != simulator)
        + ".",
        "",
    ]
    for task in TASK_ENVS:
        block = tabulate_task(records, task, figure)
        if block:
            lines += [*block, ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASK_ENVS), choices=list(TASK_ENVS))
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument(
        "--plans", type=int, default=None, help="CEM plans per iteration (default: the paper's)"
    )
    parser.add_argument("--iterations", type=int, default=None, help="CEM iterations (default: the paper's)")
    add_simulator_flag(parser)
    parser.add_argument("--runs", type=Path, default=None, help="default: runs/downstream[_SIMULATOR]")
    parser.add_argument("--records", type=Path, default=None, help="default: the records of the simulator")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--tabulate", action="store_true", help="print the tables from the records")
    parser.add_argument("--doc", action="store_true", help="with --tabulate: write docs/downstream.md")
    parser.add_argument("--doc-path", type=Path, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--figures", type=Path, default=FIGURES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    args.simulator = args.simulator or DEFAULT_SIMULATOR
    args.runs = args.runs or suffixed(RUNS, args.simulator)
    args.records = args.records or suffixed(RECORDS, args.simulator)
    args.doc_path = args.doc_path or suffixed(DOC, args.simulator)
    if args.tabulate:
        records = load_records(args.records)
        if not records:
            raise SystemExit(f"no records in {args.records} yet: run the campaign first")
        check_simulator(records, args.records, args.simulator)
        figure = suffixed(args.figures / "downstream.png", args.simulator)
        text = tabulate(records, figure if args.doc else None, args.simulator)
        print(text)
        if args.doc:
            write_atomic(args.doc_path, text)
        return
    run_campaign(args)


if __name__ == "__main__":
    main()
