"""The ``causal-curiosity`` command line.

Sub-commands:

- ``envs``: list the registered environment IDs with their causal factors and experiment grids.
- ``discover``: discover experiments on a population (defaults: the paper's Mass experiment) and
  write ``tree.json``, ``report.json``, a plot of the clustered trajectories and GIFs of the
  discovered behaviour.
- ``infer``: the binary code of unseen envs (given factor dicts) under a saved tree.
- ``transfer``: train a PPO transfer agent on a setup and test it zero-shot
  (:mod:`cc_agents.transfer.cli`; needs the ``rl`` extra).
- ``evaluate``: a saved transfer run zero-shot on given factor sets (:mod:`cc_agents.transfer.evaluate`).
- ``downstream``: a planner (Curious, Vanilla CEM, Additive) on Lifting or Travel
  (:mod:`cc_agents.downstream.cli`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym

import cc_envs
import registrations
from cc_agents.cli_flags import (
    EXECUTOR_HELP,
    add_cem_flags,
    add_simulator_flag,
    cem_flags,
    given,
    simulator_kwargs,
)
from cc_agents.io import json_argument


def _list_envs(args: argparse.Namespace) -> int:
    from cc_envs.core import describe_env, factors_of

    rows = []
    for env_id in registrations.ENV_TABLE:  # read from the classes: no simulator is built
        declared = factors_of(env_id)
        factors = ", ".join(f"{f.name} {f.describe_range()}" for f in declared.factor_space)
        rows.append((env_id, factors, str(len(declared.experiment_grid)), describe_env(env_id)))
    header = ("id", "causal factors (validity bounds)", "grid", "description")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(3)]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[3])
    return 0


def _factor_list(text: str) -> list[dict[str, Any]]:
    """``--factors``: JSON text, or the path of a JSON file, holding a factor dict or a list of them."""
    value = json_argument(text, "--factors", "e.g. '[{\"mass\": 0.1}]'")
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise argparse.ArgumentTypeError(
            "--factors must be a JSON list of factor dicts, e.g. '[{\"mass\": 0.1}]'"
        )
    return value


def _is_checkpoint(path: str) -> bool:
    from cc_agents.discovery.checkpoint import CHECKPOINT_FORMAT

    try:
        return json.loads(Path(path).read_text()).get("format") == CHECKPOINT_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _curiosity_of(args: argparse.Namespace) -> Any:
    """The ``discover`` flags' :class:`~cc_envs.curiosity.CausalCuriosity`: the preset, overridden."""
    from cc_envs.curiosity import CausalCuriosity

    return CausalCuriosity.preset(
        args.preset,
        **given(
            metric=args.metric,
            gamma=args.gamma,
            clustering=args.clustering,
            score=args.score,
            resolution=args.resolution,
            features=tuple(args.features) if args.features else None,
        ),
    )


def _discovery_settings_of(args: argparse.Namespace) -> dict[str, Any]:
    """The CEM and discovery settings the ``discover`` flags set."""
    return cem_flags(args) | given(
        novelty=args.novelty,
        novelty_measure=args.novelty_measure,
        novelty_reference=args.novelty_reference,
        balance=args.balance,
        balance_minority=args.balance_minority,
        split_choice=args.split_choice,
        consensus_margin=args.consensus_margin,
        crossing=args.crossing,
        rest_first=args.rest_first,
        shared_experiments=args.shared_experiments,
        restarts=args.restarts,
    )


def _resume_of(args: argparse.Namespace) -> tuple[Path, Any]:
    """The run's checkpoint file and, for ``--resume`` of a tree, the shallower tree to deepen (None
    otherwise); a clear error for a checkpoint of another folder or an earlier run's left behind."""
    from cc_agents.discovery import ExperimentTree

    out = Path(args.out)
    checkpoint, shallower = out / "checkpoint.json", None
    if args.resume:
        if _is_checkpoint(args.resume):
            if Path(args.resume).resolve() != checkpoint.resolve():
                raise ValueError(f"--resume {args.resume}: a checkpoint resumes into its own folder (--out)")
        else:
            shallower = ExperimentTree.load(args.resume)
    elif checkpoint.exists():
        raise ValueError(
            f"{out} holds the checkpoint of an earlier run: continue it with --resume {checkpoint}, "
            "or choose another --out"
        )
    return checkpoint, shallower


def _discover(args: argparse.Namespace) -> int:
    from cc_agents.discovery import discover
    from cc_agents.report import write_outputs
    from cc_envs import make_population
    from cc_envs.executors import executor_from_address

    curiosity, settings = _curiosity_of(args), _discovery_settings_of(args)
    checkpoint, shallower = _resume_of(args)
    start = time.perf_counter()
    env_kwargs = simulator_kwargs(args.simulator, env_id=args.env)
    executor, close_executor = executor_from_address(args.executor) if args.executor else (None, None)
    population = make_population(
        args.env, factors=args.factors, workers=args.workers, executor=executor, **env_kwargs
    )
    try:
        tree = discover(
            population,
            levels=args.levels,
            seed=args.seed,
            curiosity=curiosity,
            progress=not args.quiet,
            resume=shallower,
            checkpoint=None if shallower is not None else checkpoint,
            **settings,
        )
        elapsed = time.perf_counter() - start
        report = write_outputs(
            tree, population, Path(args.out), wall_time_s=elapsed, videos=not args.no_video
        )
    except KeyboardInterrupt:
        print(f"\ninterrupted: continue with the same flags and --resume {checkpoint}", file=sys.stderr)
        return 130
    finally:
        population.close()
        if close_executor is not None:
            close_executor()
    print(report["table"])
    print(f"wrote {args.out}/tree.json, report.json, plots ({elapsed:.1f} s)")
    return 0


def _infer(args: argparse.Namespace) -> int:
    from cc_agents.context import causal_base
    from cc_agents.discovery import ExperimentTree
    from cc_agents.discovery.tree import format_code
    from cc_agents.inference import infer
    from cc_agents.report import format_factors

    tree = ExperimentTree.load(args.tree)
    env_id = args.env or tree.env_id
    factor_list = args.factors if args.factors is not None else [{}]
    print(f"{'factors':<40} code")
    for factors in factor_list:
        env = gym.make(env_id, factors=factors, **tree.env_kwargs)
        try:
            code = infer(env, tree)
            shown = causal_base(env, "infer").factors
        finally:
            env.close()
        print(f"{format_factors(shown):<40} {format_code(code)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``causal-curiosity`` command."""
    from cc_agents.downstream.cli import add_parser as add_downstream
    from cc_agents.transfer.cli import add_evaluate_parser
    from cc_agents.transfer.cli import add_parser as add_transfer

    parser = argparse.ArgumentParser(
        prog="causal-curiosity",
        description="Causal Curiosity (Sontakke et al., ICML 2021): environments with hidden causal "
        "factors and agents that discover experiments revealing them.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {cc_envs.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="command")
    envs = sub.add_parser("envs", help="list the environment IDs, their causal factors and grids")
    envs.set_defaults(func=_list_envs)
    add_discover_parser(sub)
    add_infer_parser(sub)
    add_transfer(sub)
    add_evaluate_parser(sub)
    add_downstream(sub)
    return parser


def add_discover_parser(sub: Any) -> None:
    """The ``discover`` sub-command: the population, the CEM, the discovery settings, the curiosity."""
    disc = sub.add_parser(
        "discover",
        help="discover experiments that split a population by its causal factors",
        description="Discover experiments (CEM over open-loop plans, causal-curiosity score). "
        "Defaults run the paper's Mass experiment: 5 masses 0.1-0.5 kg, block position as the feature.",
    )
    disc.add_argument("--env", default="CausalMass-v0", help="env ID (default: %(default)s)")
    disc.add_argument("--seed", type=int, default=0)
    disc.add_argument("--out", default="runs/mass", help="output folder (default: %(default)s)")
    disc.add_argument("--levels", type=int, default=1, help="depth of the experiment tree")
    disc.add_argument("--workers", type=int, default=None, help="rollout processes (default: one per core)")
    disc.add_argument(
        "--factors",
        type=_factor_list,
        default=None,
        help="JSON list of factor dicts, one per env, or a JSON file's path (default: the env's grid)",
    )
    disc.add_argument(
        "--resume",
        default=None,
        help="OUT/checkpoint.json of an interrupted run (the same flags): continue it; or tree.json of a "
        "shallower run with the same env, seed and settings: deepen it to --levels",
    )
    disc.add_argument("--executor", default=None, help=EXECUTOR_HELP)
    add_simulator_flag(disc)
    add_cem_flags(disc)
    add_discovery_flags(disc)
    add_curiosity_flags(disc)
    disc.add_argument("--no-video", action="store_true", help="skip the GIFs of the behaviour")
    disc.add_argument("--quiet", action="store_true", help="no progress bars")
    disc.set_defaults(func=_discover)


# Long by design: one add_argument per DiscoverySettings field, in the order --help shows them.
def add_discovery_flags(disc: argparse.ArgumentParser) -> None:
    """The flags of :class:`~cc_agents.discovery.DiscoverySettings` beyond the CEM (None when not
    given: the settings' defaults)."""
    from cc_agents.discovery.settings import NOVELTY_MEASURES, NOVELTY_REFERENCES

    disc.add_argument(
        "--novelty",
        type=float,
        default=None,
        help="below the root, penalise splits the novelty reference already shows (weight, 1; 0 off)",
    )
    disc.add_argument(
        "--novelty-measure",
        choices=NOVELTY_MEASURES,
        default=None,
        help="how much the reference already shows a split (default: groups)",
    )
    disc.add_argument(
        "--novelty-reference",
        choices=NOVELTY_REFERENCES,
        default=None,
        help="compare a split with the population at rest (always below the root, or only below a split "
        "the rest shows) or with the ancestors' experiments",
    )
    disc.add_argument(
        "--balance",
        type=float,
        default=None,
        help="weight of the penalty 1 - 4p(1-p) on a split with a fraction p of the envs on one side "
        "(1; 0 off)",
    )
    disc.add_argument(
        "--balance-minority",
        type=float,
        default=None,
        help="charge the balance penalty only on splits whose smaller side holds less than this fraction "
        "of the envs, by the excess over that split's penalty (0.5: every uneven split)",
    )
    disc.add_argument(
        "--split-choice",
        default=None,
        help="best (the best-scoring plan's split), consensus (of the plans within --consensus-margin "
        "of the best, the one whose split the others agree with most) or support (of those, the one "
        "the CEM's first, uniformly drawn plans show most, weighted by their scores)",
    )
    disc.add_argument("--consensus-margin", type=float, default=None, help="see --split-choice (0.1)")
    disc.add_argument(
        "--shared-experiments",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="below the root, search one experiment per level: the plan whose splits of all the level's "
        "nodes score best together",
    )
    disc.add_argument(
        "--rest-first",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="split a node below no split the rest shows by what the population shows at rest "
        "(a block's resting height), without an experiment, when the rest tells its envs apart",
    )
    disc.add_argument(
        "--crossing",
        type=float,
        default=None,
        help="weight of the charge on a split that crosses the CEM's first, uniformly drawn plans' splits "
        "while depending on them (a split along a combination of factors; 0: off)",
    )
    disc.add_argument(
        "--restarts",
        type=int,
        default=None,
        help="independent CEM searches per experiment, each from the uniform start; the best plan of all (1)",
    )


def add_curiosity_flags(disc: argparse.ArgumentParser) -> None:
    """The curiosity's preset and the fields it overrides (:class:`~cc_envs.curiosity.CausalCuriosity`)."""
    cur = disc.add_argument_group("curiosity")
    cur.add_argument(
        "--preset",
        default="default",
        help="named curiosity configuration: default, paper (the paper's equation), paper_code",
    )
    cur.add_argument(
        "--features",
        nargs="+",
        default=None,
        help="curiosity features, e.g. block_position or block_position:z (default: the env's)",
    )
    cur.add_argument("--metric", default=None, help="softdtw_divergence, softdtw, dtw or euclidean")
    cur.add_argument("--gamma", type=float, default=None, help="soft-DTW gamma")
    cur.add_argument("--clustering", default=None, help="kmedoids, average or kmeans")
    cur.add_argument("--score", default=None, help="silhouette (default) or paper")
    cur.add_argument(
        "--resolution",
        type=float,
        default=None,
        help="smallest feature difference told apart (default 1e-3; 0 resolves all)",
    )


def add_infer_parser(sub: Any) -> None:
    """The ``infer`` sub-command: a saved tree's codes of envs with given factors."""
    inf = sub.add_parser(
        "infer",
        help="the binary code of envs under a saved experiment tree (Algorithm 2)",
        description="Run a saved tree's experiments in fresh envs and print each env's code.",
    )
    inf.add_argument("--tree", required=True, help="tree.json written by discover")
    inf.add_argument("--env", default=None, help="env ID (default: the tree's; must match it)")
    inf.add_argument(
        "--factors",
        type=_factor_list,
        default=None,
        help="a JSON factor dict or list of dicts, e.g. '{\"mass\": 0.25}' (default: env defaults)",
    )
    inf.set_defaults(func=_infer)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as error:  # bad input: a clear message, no traceback
        parser.exit(2, f"causal-curiosity: error: {error}\n")


if __name__ == "__main__":
    sys.exit(main())
