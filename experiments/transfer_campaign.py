"""The transfer campaign: every agent x seed on a setup, saved run by run, and its tables.

Each (agent, seed) run is :func:`cc_agents.transfer.train_agent` in ``<runs>/<setup>/<agent>_<seed>``;
a finished run (``result.json``) is skipped, an interrupted one (``checkpoint.zip``) resumed, so the
campaign can be stopped and restarted at will and span sessions; two campaigns on different seeds
can run side by side (one per core) and share the records file. The causal agent of seed S uses the
tree discovered with seed S (``<runs>/<setup>/trees/tree_<S>.json``, discovered once). After every
run its result is added to ``--records`` (JSON, written atomically).

``--tabulate`` reads the records and writes ``docs/transfer.md``'s block of the setup: zero-shot
return and success per test set and agent (mean and 95 % t-interval over seeds), the paired
differences causal - generalist and causal - specialist (per seed, same interval), the random
policy's return, and the learning curves (``docs/figures/transfer_<setup>.png``).

Usage::

    python experiments/transfer_campaign.py --setup hopper --seeds 0 1 2 3 4
    python experiments/transfer_campaign.py --setup hopper --tabulate --doc
"""

from __future__ import annotations

import argparse
import fcntl
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from cc_agents.cli_flags import EXECUTOR_HELP
from cc_agents.discovery import ExperimentTree
from cc_agents.io import replace_doc_block, write_json_atomic
from cc_agents.metrics import fmt_interval, interval
from cc_agents.transfer import (
    AGENTS,
    TRANSFER_CODES,
    TransferConfig,
    agent_label,
    get_setup,
    parse_label,
    setup_tree,
    train_agent,
)
from cc_agents.transfer.cli import add_learner_flags, learner_kwargs, ppo_from_flags, ppo_override
from cc_envs.executors import executor_from_address

LABELS = (*AGENTS, *(agent_label("causal", code) for code in TRANSFER_CODES[1:]))
"""Every agent a campaign can run: the four agents, and the causal agent with each other code."""
RUNS = Path("runs/campaign")
DOC = Path("docs/transfer.md")
FIGURES = Path("docs/figures")


def records_path(folder: Path, setup: str, tag: str) -> Path:
    return folder / f"transfer_{setup}{'_' + tag if tag else ''}.json"


@contextmanager
def locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``<path>.lock`` while the block runs (other campaign processes wait)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def load_records(path: Path) -> list[dict[str, Any]]:
    return json.loads(path.read_text())["runs"] if path.exists() else []


def run_campaign(args: argparse.Namespace) -> None:
    setup = get_setup(args.setup)
    root = args.runs / (setup.name + (f"_{args.tag}" if args.tag else ""))
    records = records_path(args.records, setup.name, args.tag)
    done = {_key(r) for r in load_records(records)}
    ppo = ppo_from_flags(setup.name, args.preset, args.ppo)
    executor, close = executor_from_address(args.executor) if args.executor else (None, None)
    try:
        _run_jobs(args, setup, root, records, done, ppo, executor)
    finally:
        if close is not None:
            close()


def _run_jobs(
    args: argparse.Namespace, setup: Any, root: Path, records: Path, done: set, ppo: Any, executor: Any
) -> None:
    jobs = []
    for seed in args.seeds:
        for agent in args.agents:
            jobs.append((agent, seed, False))
            # Fine-tune every trained agent but the Specialist on the test factors (the paper's Fig. D),
            # right after its training: run folders are not kept from one machine to the next.
            if args.adapt and agent != "specialist":
                jobs.append((agent, seed, True))
    for agent, seed, adapt in jobs:
        if (agent, seed, adapt) in done:
            continue
        out = root / f"{agent}_{seed}{'_adapt' if adapt else ''}"  # agent: a label (causal_graded)
        if adapt and not (root / f"{agent}_{seed}" / "model.zip").exists():
            print(
                f"skipping the adaptation of {agent} seed {seed}: its trained model is not here", flush=True
            )
            continue
        config = job_config(setup.name, agent, seed, adapt, root, args, ppo)
        if (out / "result.json").exists():
            result = json.loads((out / "result.json").read_text())
        else:
            resume = (out / "checkpoint.zip").exists()
            result = train_agent(config, out, resume=resume, progress=not args.quiet, executor=executor)
        result["run_dir"] = str(out)
        if (out / "tree.json").exists():
            tree = ExperimentTree.load(out / "tree.json")
            result["experiment_steps"] = experiment_steps(tree, result.get("codes", {}))
        result["evaluations"] = json.loads((out / "zero_shot.json").read_text())["evaluations"]
        with locked(records):  # campaigns on other seeds may share the records file
            runs = load_records(records)
            runs.append(result)
            write_json_atomic(records, {"setup": setup.name, "runs": runs})
        summary = {k: round(v["mean_return"], 1) for k, v in result["zero_shot"].items()}
        what = f"{agent}{' adapted' if adapt else ''} seed {seed}"
        print(f"{setup.name} {what}: {result['wall_s']:.0f} s, zero-shot {summary}", flush=True)


def job_config(
    setup: str, label: str, seed: int, adapt: bool, root: Path, args: argparse.Namespace, ppo: Any
) -> TransferConfig:
    """One run's config: the causal agent of seed S with tree S (discovered once, whatever its code),
    or an adaptation."""
    agent, code = parse_label(label)
    if adapt:
        # Evaluated as often as the runs from scratch, so the Specialist's curve has the same steps.
        source = root / f"{label}_{seed}"
        eval_freq = json.loads((source / "config.json").read_text())["eval_freq"]
        return TransferConfig(
            setup,
            agent,
            seed,
            code=code,
            timesteps=args.adapt,
            ppo=ppo,
            eval_freq=eval_freq,
            eval_episodes=args.eval_episodes,
            env_kwargs=args.env_kwargs,
            adapt_from=str(source),
            video=False,
            **learner_kwargs(args),
        )
    tree = None
    if agent == "causal":
        tree = root / "trees" / f"tree_{seed}.json"
        if not tree.exists():
            setup_tree(get_setup(setup), seed, progress=not args.quiet).save(tree)
    return TransferConfig(
        setup,
        agent,
        seed,
        code=code,
        timesteps=args.timesteps,
        ppo=ppo,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        env_kwargs=args.env_kwargs,
        tree=None if tree is None else str(tree),
        video=seed == args.seeds[0] and not args.no_video,
        **learner_kwargs(args),
    )


def experiment_steps(tree: ExperimentTree, codes: dict[str, dict[str, list[int]]]) -> dict[str, int]:
    """Env steps the causal agent's experiments cost: ``discovery`` (every CEM iteration's plans in
    every env of the node: iterations x plans x envs x plan steps, summed over the nodes) and
    ``infer`` (each factor set of ``codes`` -- a result's codes, split -> set -> bits -- coded once:
    the plan steps of the nodes on its path)."""
    plans = int(tree.settings["num_plans"])
    discovery = sum(
        len(n.score_history or ()) * plans * len(n.env_indices) * len(n.plan) * n.action_repeat
        for n in tree.nodes.values()
        if n.plan is not None
    )
    unique = {key: bits for sets in codes.values() for key, bits in sets.items()}
    infer = 0
    for bits in unique.values():
        path = ""
        for bit in bits:
            node = tree.nodes.get(path)
            if node is None or node.plan is None or bit < 0:
                break
            infer += len(node.plan) * node.action_repeat
            path += str(bit)
    return {"discovery": int(discovery), "infer": int(infer), "factor_sets": len(unique)}


def run_experiment_steps(record: dict[str, Any]) -> dict[str, int] | None:
    """A record's ``experiment_steps``, or computed from its run folder's tree where that is here."""
    if "experiment_steps" in record:
        return record["experiment_steps"]
    tree = Path(record.get("run_dir", "")) / "tree.json"
    if "codes" not in record or not tree.is_file():
        return None
    return experiment_steps(ExperimentTree.load(tree), record["codes"])


def label_of(record: dict[str, Any]) -> str:
    """The agent label of a record (records before the graded codes have no ``code``: binary)."""
    return agent_label(record["config"]["agent"], record["config"].get("code", "binary"))


def _key(record: dict[str, Any]) -> tuple[str, int, bool]:
    config = record["config"]
    return label_of(record), config["seed"], config.get("adapt_from") is not None


def band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and 95 % t-interval over seeds (axis 0) of per-seed curves (seeds, points)."""
    from scipy import stats

    values = np.asarray(values, float)
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, mean, mean
    half = stats.t.ppf(0.975, len(values) - 1) * values.std(axis=0, ddof=1) / np.sqrt(len(values))
    return mean, mean - half, mean + half


def curve_figures(
    by_agent: dict[str, list[dict[str, Any]]], setup: Any, steps: int, figure: Path
) -> list[str]:
    """The training curves and, per test split, the zero-shot return at every evaluation during
    training: mean over seeds with its 95 % band; returns the Markdown that shows them."""
    from cc_agents.plots import plot_learning_curves

    grid = np.linspace(0, steps, 100)
    curves, bands = {}, {}
    for agent, runs in by_agent.items():
        mean, low, high = band([np.interp(grid, r["curve"]["steps"], r["curve"]["returns"]) for r in runs])
        curves[agent], bands[agent] = (grid, mean), (low, high)
    title = f"{setup.env_id}: training return (mean, 95 % band)"
    plot_learning_curves(curves, figure, title=title, window=1, bands=bands)
    lines = [f"![learning curves]({figure.relative_to(DOC.parent).as_posix()})"]
    for test in setup.test:
        curves, bands = {}, {}
        for agent, runs in by_agent.items():
            per_run = [zero_shot_curve(r, test) for r in runs]
            points = sorted(set.intersection(*(set(c) for c in per_run)))
            if points:
                mean, low, high = band([[c[p] for p in points] for c in per_run])
                curves[agent], bands[agent] = (np.array(points), mean), (low, high)
        path = figure.with_name(f"{figure.stem}_zero_shot_{test}.png")
        title = f"{setup.env_id}: zero-shot {test} (mean, 95 % band)"
        plot_learning_curves(curves, path, title=title, ylabel="zero-shot return", window=1, bands=bands)
        lines += ["", f"![zero-shot {test}]({path.relative_to(DOC.parent).as_posix()})"]
    return lines


def zero_shot_curve(run: dict[str, Any], test: str) -> dict[int, float]:
    """Steps -> mean zero-shot return on ``test`` at every evaluation of a run (the final one too)."""
    return {
        int(e["timesteps"]): float(np.mean([x for row in e["sets"][test] for x in row["returns"]]))
        for e in run["evaluations"]
    }


def tabulate(records: list[dict[str, Any]], setup_name: str, figure: Path | None) -> str:
    setup = get_setup(setup_name)
    trained = [r for r in records if r["config"].get("adapt_from") is None]
    by_agent = {
        a: sorted([r for r in trained if label_of(r) == a], key=lambda r: r["config"]["seed"]) for a in LABELS
    }
    by_agent = {a: rs for a, rs in by_agent.items() if rs}
    any_run = next(iter(by_agent.values()))[0]
    steps = any_run["config"]["timesteps"]
    seeds = sorted({r["config"]["seed"] for rs in by_agent.values() for r in rs})
    kwargs = any_run["config"].get("env_kwargs") or {}
    lines = [
        f"### `{setup.env_id}` ({setup.name})",
        "",
        f"{steps:,} training steps per run, PPO preset `{_preset_name(any_run)}`"
        + (f", env kwargs `{json.dumps(kwargs)}`" if kwargs else "")
        + f"; seeds {seeds}. Mean ± 95 % t-interval over seeds.",
        "",
        "| agent | seeds | training return (last 20 episodes) | random policy | "
        + " | ".join(f"zero-shot `{t}`" for t in setup.test)
        + " |",
        "|---|---|---|---|" + "---|" * len(setup.test),
    ]
    for agent, runs in by_agent.items():
        cells = [
            agent,
            str(len(runs)),
            fmt_interval([r["final_training_return"] for r in runs]),
            fmt_interval([r["random_return"] for r in runs]),
        ]
        for test in setup.test:
            cell = fmt_interval([r["zero_shot"][test]["mean_return"] for r in runs])
            rates = [r["zero_shot"][test]["success_rate"] for r in runs]
            if rates[0] is not None:
                cell += f" (success {fmt_interval(rates, 2)})"
            distances = [r["zero_shot"][test].get("goal_distance") for r in runs]
            if all(d is not None for d in distances):
                cell += f" (goal distance {fmt_interval([100 * d for d in distances], 1)} cm)"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    every = [r for rs in by_agent.values() for r in rs]
    cells = ["random policy (the zero-shot episodes)", str(len(every)), "", ""]
    cells += [fmt_interval([r["random_zero_shot"][t] for r in every]) for t in setup.test]
    if any_run["zero_shot"][next(iter(setup.test))].get("goal_distance") is not None:
        # Where the task reports the outcome: 5 draws of random actions on the same episodes.
        episodes = any_run["config"]["eval_episodes"]
        cells[0] = "random policy (return: the runs' random baseline; outcomes: 5 draws of random actions)"
        keys = ("is_success", "goal_distance")
        for k, test in enumerate(setup.test):
            draws = [random_last_infos(setup, test, episodes, seed, keys) for seed in range(5)]
            success = fmt_interval([np.mean([info["is_success"] for _, info in d]) for d in draws], 2)
            distance = fmt_interval([100 * np.mean([i["goal_distance"] for _, i in d]) for d in draws], 1)
            cells[4 + k] += f" (success {success}) (goal distance {distance} cm)"
    lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Paired differences of zero-shot return (same seed):", ""]
    lines += [
        "| difference | " + " | ".join(f"`{t}`" for t in setup.test) + " |",
        "|---|" + "---|" * len(setup.test),
    ]
    for label in (a for a in by_agent if a.startswith("causal")):
        for other in ("generalist", "specialist", "oracle"):
            if other not in by_agent:
                continue
            cells = []
            for test in setup.test:
                pairs = paired(by_agent, test, label, other)
                cells.append(fmt_interval([c - o for c, o in pairs.values()]) + f" (n={len(pairs)})")
            lines.append(f"| {label} − {other} | " + " | ".join(cells) + " |")
    if "oracle" in by_agent and "generalist" in by_agent:
        lines += ["", *verdict(by_agent, setup)]
    costs = [c for rs in by_agent.values() for r in rs if (c := run_experiment_steps(r)) is not None]
    if costs:
        discovery = np.mean([c["discovery"] for c in costs])
        infer = np.mean([c["infer"] for c in costs])
        lines += [
            "",
            f"The causal agents' experiments: {discovery:,.0f} env steps of discovery per tree and "
            f"{infer:,.0f} of `infer` for its {costs[0]['factor_sets']} factor sets (mean over "
            f"{len(costs)} runs), beside {steps:,} training steps per run.",
        ]
    if setup.outcome_keys:
        lines += ["", *first_block_table(by_agent, setup)]
    if figure is not None:
        lines += ["", *curve_figures(by_agent, setup, steps, figure)]
    adapted = [r for r in records if r["config"].get("adapt_from") is not None]
    if adapted and "specialist" in by_agent:
        lines += ["", *adaptation(adapted, by_agent["specialist"], setup_name, figure)]
    return "\n".join(lines) + "\n"


def zero_shot_by_seed(runs: list[dict[str, Any]], test: str) -> dict[int, float]:
    return {r["config"]["seed"]: r["zero_shot"][test]["mean_return"] for r in runs}


def paired(by_agent: dict[str, list[dict[str, Any]]], test: str, a: str, b: str) -> dict[int, tuple]:
    """Seed -> (a's, b's) zero-shot return on ``test``, over the seeds both agents ran."""
    x, y = zero_shot_by_seed(by_agent[a], test), zero_shot_by_seed(by_agent[b], test)
    return {s: (x[s], y[s]) for s in sorted(set(x) & set(y))}


BOOTSTRAP = 10_000
"""Resamples of the seeds behind every recovered share's interval (generator seeded 0)."""


def recovered_share(
    causal: dict[int, float], generalist: dict[int, float], oracle: dict[int, float]
) -> tuple[float, float, float, int]:
    """(causal - generalist) / (oracle - generalist) of the means over the seeds all three ran, and
    the 2.5 and 97.5 percentiles of the same ratio over :data:`BOOTSTRAP` resamples of those seeds
    (a resample whose Oracle edge is not above 0 counts as no share: nan, dropped); and n."""
    seeds = sorted(set(causal) & set(generalist) & set(oracle))
    c, g, o = (np.array([d[s] for s in seeds]) for d in (causal, generalist, oracle))
    share = float((c - g).mean() / (o - g).mean())
    rng = np.random.default_rng(0)
    picks = rng.integers(0, len(seeds), (BOOTSTRAP, len(seeds)))
    edge = (o - g)[picks].mean(axis=1)
    gain = (c - g)[picks].mean(axis=1)
    ratios = np.where(edge > 0, gain / np.where(edge > 0, edge, 1.0), np.nan)
    low, high = np.nanpercentile(ratios, [2.5, 97.5])
    return share, float(low), float(high), len(seeds)


def verdict(by_agent: dict[str, list[dict[str, Any]]], setup: Any) -> list[str]:
    """The pre-registered judgement (docs/transfer.md): per test split, the Oracle's paired edge over
    the Generalist with its 95 % t-interval; where that interval lies above 0, the share of the edge
    each causal agent recovers, with its bootstrap interval over seeds."""
    lines = [
        "Verdict (the rule pre-registered in docs/transfer.md): the Oracle's edge over the Generalist "
        "(paired by seed, mean ± 95 % t-interval) and, where it is above 0, the share of it each causal "
        "agent recovers, (causal − generalist) / (oracle − generalist), with a 95 % bootstrap interval "
        "over seeds.",
        "",
        "| test split | Oracle − Generalist | "
        + " | ".join(f"share recovered by {a}" for a in by_agent if a.startswith("causal"))
        + " |",
        "|---|---|" + "---|" * sum(a.startswith("causal") for a in by_agent),
    ]
    for test in setup.test:
        edge = [o - g for o, g in paired(by_agent, test, "oracle", "generalist").values()]
        mean, half = interval(edge)
        cells = [f"`{test}`", f"{mean:.0f} ± {half:.0f} (n={len(edge)})"]
        for label in (a for a in by_agent if a.startswith("causal")):
            if mean - half <= 0:
                cells.append("— (no edge to recover)")
                continue
            share, low, high, n = recovered_share(
                *(zero_shot_by_seed(by_agent[a], test) for a in (label, "generalist", "oracle"))
            )
            cells.append(f"{100 * share:.0f} % [{100 * low:.0f}, {100 * high:.0f}] (n={n})")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def first_block_share(run: dict[str, Any], test: str, key: str) -> dict[str, float]:
    """Shares of a run's final zero-shot episodes on ``test`` whose ``key`` block (``first_lifted``
    or ``first_moved``) is the light block, the heavy block, or none."""
    episodes = [
        (entry["factors"], outcome)
        for entry in run["zero_shot"][test]["per_factors"].values()
        for outcome in entry["outcomes"]
    ]
    return _shares(episodes, key)


def _shares(episodes: list[tuple[dict[str, Any], dict[str, Any]]], key: str) -> dict[str, float]:
    from cc_envs.manipulation.stacking_task import heavier_block

    counts = {"light": 0, "heavy": 0, "none": 0}
    for factors, outcome in episodes:
        first, heavy = outcome[key], heavier_block(factors)
        counts["none" if first < 0 else "heavy" if first == heavy else "light"] += 1
    return {k: v / sum(counts.values()) for k, v in counts.items()}


def random_last_infos(
    setup: Any, test: str, episodes: int, seed: int, keys: tuple[str, ...]
) -> list[tuple[dict, dict]]:
    """(factors, the last info's ``keys``) of uniformly random actions (drawn from ``seed``) on the
    zero-shot episodes of ``test``."""
    from cc_agents.transfer.agents import make_agent_env
    from cc_agents.transfer.run import EVAL_SEED

    env = make_agent_env(setup, "generalist")
    env.action_space.seed(seed)
    out = []
    try:
        for factors in setup.test[test]:
            for e in range(episodes):
                env.reset(seed=EVAL_SEED + e, options={"factors": dict(factors)})
                done = False
                while not done:
                    _, _, terminated, truncated, info = env.step(env.action_space.sample())
                    done = terminated or truncated
                out.append((dict(factors), {k: info[k] for k in keys}))
    finally:
        env.close()
    return out


def first_block_table(by_agent: dict[str, list[dict[str, Any]]], setup: Any) -> list[str]:
    """Which block the trained policies deal with first, zero-shot: per agent, the share of episodes
    whose first lifted (first moved) block is the light one, the heavy one or none."""
    lines = [
        "Which block the policy deals with first, zero-shot (final policy; a block is lifted once it "
        "rose 2 cm, moved once 2 cm from its start): share of episodes, mean ± 95 % t-interval over seeds.",
        "",
        "| agent | test set | lifts light first | lifts heavy first | lifts none | moves light first "
        "| moves heavy first | moves none |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for agent, runs in by_agent.items():
        for test in setup.test:
            cells = []
            for key in ("first_lifted", "first_moved"):
                shares = [first_block_share(r, test, key) for r in runs]
                cells += [fmt_interval([s[k] for s in shares], 2) for k in ("light", "heavy", "none")]
            lines.append(f"| {agent} | `{test}` | " + " | ".join(cells) + " |")
    episodes = next(iter(by_agent.values()))[0]["config"]["eval_episodes"]
    for test in setup.test:
        # Five draws of random actions on the same episodes: the share a policy that knows nothing gets.
        draws = [random_last_infos(setup, test, episodes, seed, setup.outcome_keys) for seed in range(5)]
        cells = []
        for key in ("first_lifted", "first_moved"):
            shares = [_shares(d, key) for d in draws]
            cells += [fmt_interval([s[k] for s in shares], 2) for k in ("light", "heavy", "none")]
        lines.append(f"| random actions (5 draws) | `{test}` | " + " | ".join(cells) + " |")
    return lines


def pooled_curve(run: dict[str, Any]) -> dict[int, float]:
    """Steps -> mean zero-shot return over every test episode, per evaluation during training."""
    out = {}
    for e in run["evaluations"]:
        if not e["final"]:
            out[int(e["timesteps"])] = float(
                np.mean([x for rows in e["sets"].values() for row in rows for x in row["returns"]])
            )
    return out


def adaptation(
    adapted: list[dict[str, Any]], specialist: list[dict[str, Any]], setup_name: str, figure: Path | None
) -> list[str]:
    """The adaptation table: test return at every evaluation of each fine-tuned agent and of the
    Specialist from scratch (mean ± 95 % interval over seeds), and its figure."""
    curves = {"specialist (from scratch)": [pooled_curve(r) for r in specialist]}
    for agent in LABELS:
        runs = [pooled_curve(r) for r in adapted if label_of(r) == agent]
        if runs:
            curves[f"{agent} (fine-tuned)"] = runs
    steps = sorted(set.intersection(*(set(c) for runs in curves.values() for c in runs)))
    lines = [
        "Adaptation: each trained agent fine-tuned on the test factors, against the Specialist trained "
        "on them from scratch; zero-shot return over all test sets at each evaluation:",
        "",
        "| agent | " + " | ".join(f"{s:,} steps" for s in steps) + " |",
        "|---|" + "---|" * len(steps),
    ]
    for label, runs in curves.items():
        cells = [fmt_interval([c[s] for c in runs]) for s in steps]
        lines.append(f"| {label} (n={len(runs)}) | " + " | ".join(cells) + " |")
    if figure is not None:
        from cc_agents.plots import plot_learning_curves

        path = figure.with_name(figure.stem + "_adaptation.png")
        mean = {
            k: (np.array(steps), np.array([np.mean([c[s] for c in runs]) for s in steps]))
            for k, runs in curves.items()
        }
        plot_learning_curves(
            mean, path, title=f"{setup_name}: adapting on the test factors", ylabel="test return", window=1
        )
        lines += ["", f"![adaptation]({path.relative_to(DOC.parent).as_posix()})"]
    return lines


def _preset_name(run: dict[str, Any]) -> str:
    from cc_agents.transfer import PPO_PRESETS, PPOSettings

    ppo = PPOSettings.from_dict(run["config"]["ppo"])
    return next((name for name, p in PPO_PRESETS.items() if p == ppo), "custom")


def write_block(doc: Path, name: str, text: str) -> None:
    """Replace (or append) the block between ``<!-- transfer:NAME -->`` markers in ``doc``."""
    replace_doc_block(doc, "transfer", name, text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--setup", default="hopper")
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=LABELS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--timesteps", type=int, default=None, help="steps per run (default: the setup's)")
    parser.add_argument("--preset", default=None, help="PPO preset (default: the setup's)")
    parser.add_argument(
        "--ppo", type=ppo_override, action="append", default=[], help="a PPO setting: NAME=VALUE"
    )
    parser.add_argument(
        "--adapt",
        type=int,
        default=0,
        help="then fine-tune each trained agent this many steps on the test factors",
    )
    parser.add_argument(
        "--env-kwargs", type=json.loads, default={}, help="JSON gym.make kwargs, e.g. a reward"
    )
    parser.add_argument("--eval-freq", type=int, default=None, help="zero-shot evaluation every N steps")
    parser.add_argument("--eval-episodes", type=int, default=None, help="episodes per test factor set")
    add_learner_flags(parser)
    parser.add_argument("--tag", default="", help="a name for a variant campaign (its own records and runs)")
    parser.add_argument("--runs", type=Path, default=RUNS)
    parser.add_argument(
        "--records", type=Path, default=Path("experiments/records"), help="folder of the records"
    )
    parser.add_argument("--executor", default=None, help=EXECUTOR_HELP)
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--no-video", action="store_true", help="no policy video (default: the first seed's)")
    parser.add_argument("--tabulate", action="store_true", help="print the tables from the records")
    parser.add_argument("--doc", action="store_true", help="with --tabulate: update docs/transfer.md")
    args = parser.parse_args(argv)
    if args.tabulate:
        records = load_records(records_path(args.records, args.setup, args.tag))
        if not records:
            raise SystemExit(f"no records for {args.setup} yet: run the campaign first")
        name = args.setup + (f"_{args.tag}" if args.tag else "")
        text = tabulate(records, args.setup, FIGURES / f"transfer_{name}.png" if args.doc else None)
        print(text)
        if args.doc:
            write_block(DOC, name, text)
        return
    run_campaign(args)


if __name__ == "__main__":
    main()
