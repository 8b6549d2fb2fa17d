"""``causal-curiosity downstream``: one planner on one downstream task (:mod:`cc_agents.downstream.run`)."""

from __future__ import annotations

import argparse
from typing import Any

from cc_agents.cli_flags import add_simulator_flag
from cc_agents.downstream.settings import PLANNERS, TASK_ENVS, DownstreamSettings
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR


def add_parser(sub: Any) -> None:
    """Add the ``downstream`` sub-command to an argparse sub-parser group."""
    from cc_agents.cli_flags import EXECUTOR_HELP, add_cem_flags

    defaults = DownstreamSettings()
    p = sub.add_parser(
        "downstream",
        help="a planner (curious, vanilla, additive) on the Lifting or Travel task",
        description="Plan open-loop on a downstream task over its population (the Mass grid): Curious "
        "fine-tunes the plan discovered on CausalMass-v0, Vanilla CEM starts from scratch, Additive "
        "maximises the task reward plus curiosity. Writes curve.csv/png, result.json and GIFs of the "
        "final plan on a light and a heavy block.",
    )
    p.add_argument("--task", required=True, choices=sorted(TASK_ENVS))
    p.add_argument("--planner", required=True, choices=PLANNERS)
    p.add_argument("--seed", type=int, default=0, help="seeds the planner (and the goal, unless --goal-seed)")
    p.add_argument(
        "--out", default=None, help="output folder (default: runs/downstream/<task>_<planner>_<seed>)"
    )
    p.add_argument(
        "--tree", default=None, help="Curious: tree.json discovered on CausalMass-v0 (default: discover)"
    )
    p.add_argument("--goal-seed", type=int, default=None, help="the task's goal (default: --seed)")
    p.add_argument(
        "--width",
        type=float,
        default=defaults.curious_width,
        help="Curious: half-width of the first search box about the plan (%(default)s)",
    )
    p.add_argument(
        "--additive-weight",
        type=float,
        default=defaults.additive_weight,
        help="Additive: curiosity's weight, in units of the rest plan's summed task error (%(default)s)",
    )
    p.add_argument("--workers", type=int, default=None, help="rollout processes (default: one per core)")
    add_simulator_flag(p)
    p.add_argument("--executor", default=None, help=EXECUTOR_HELP)
    add_cem_flags(p)
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cc_envs.executors import executor_from_address

    out = args.out or f"runs/downstream/{args.task}_{args.planner}_{args.seed}"
    executor, close = executor_from_address(args.executor) if args.executor else (None, None)
    try:
        record = _run(args, out, executor)
    finally:
        if close is not None:
            close()
    _print(args, out, record)
    return 0


def _run(args: argparse.Namespace, out: str, executor: Any) -> dict[str, Any]:
    from cc_agents.cli_flags import cem_flags
    from cc_agents.downstream.run import run_downstream

    return run_downstream(
        args.task,
        args.planner,
        out,
        seed=args.seed,
        tree=args.tree,
        goal_seed=args.goal_seed,
        settings=DownstreamSettings(curious_width=args.width, additive_weight=args.additive_weight),
        workers=args.workers,
        video=not args.no_video,
        progress=not args.quiet,
        executor=executor,
        simulator=args.simulator or DEFAULT_SIMULATOR,
        **cem_flags(args),
    )


def _print(args: argparse.Namespace, out: str, record: dict[str, Any]) -> None:
    curve = record["curve"]
    print(f"{args.planner} on {record['env_id']}, seed {args.seed}: {record['timesteps']} timesteps")
    if record["discovery"] is not None:
        print(f"discovery of the starting plan: {record['discovery']['timesteps']} timesteps")
    if record["start_reward"] is not None:
        print(f"zero-shot (the discovered plan): reward per trajectory {record['start_reward']:.3f}")
    print(f"iteration 0 best {curve[0]['reward_best']:.3f}; final best {curve[-1]['reward_best_so_far']:.3f}")
    for name, row in record["final"].items():
        print(f"final plan on {name}: reward per trajectory {row['reward']:.3f}")
    print(f"wrote {out}/curve.csv, curve.png, result.json")
