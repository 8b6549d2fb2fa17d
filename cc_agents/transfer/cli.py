"""``causal-curiosity transfer``: train one agent on one transfer setup (:mod:`cc_agents.transfer.run`);
``causal-curiosity evaluate``: a saved run zero-shot on given factors (:mod:`cc_agents.transfer.evaluate`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from cc_agents.cli_flags import add_simulator_flag, simulator_kwargs
from cc_agents.transfer.agents import AGENTS, TRANSFER_CODES, agent_label
from cc_agents.transfer.learners import ALGOS, OFF_POLICY, OffPolicySettings
from cc_agents.transfer.ppo import PPO_PRESETS, PPOSettings, ppo_preset
from cc_agents.transfer.setups import SETUPS, get_setup


def setup_name(env: str) -> str:
    """A setup name, from itself or from its task's env ID (``CausalTransferMass-v0``)."""
    if env in SETUPS:
        return env
    by_env = {s.env_id: name for name, s in SETUPS.items()}
    if env in by_env:
        return by_env[env]
    raise ValueError(
        f"no transfer setup for {env!r}; choose a setup {sorted(SETUPS)} or an env {sorted(by_env)}"
    )


def _override(settings: type, flag: str, text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` of a field of the ``settings`` dataclass, parsed to the field's type."""
    name, sep, value = text.partition("=")
    known = {f.name for f in dataclasses.fields(settings)}
    if not sep or name not in known:
        raise argparse.ArgumentTypeError(
            f"{flag} takes NAME=VALUE with NAME one of {sorted(known)}, got {text!r}"
        )
    kind = type(getattr(settings(), name))
    if kind is bool:
        if value.lower() not in ("true", "false", "1", "0"):
            raise argparse.ArgumentTypeError(f"{flag} {name} takes true or false, got {value!r}")
        return name, value.lower() in ("true", "1")
    try:
        parsed = tuple(int(u) for u in value.split(",")) if kind is tuple else kind(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{flag} {name}: {error}") from None
    return name, parsed


def ppo_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` of a :class:`PPOSettings` field, parsed to the field's type (argparse type)."""
    return _override(PPOSettings, "--ppo", text)


def off_policy_override(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` of an :class:`OffPolicySettings` field, parsed to the field's type (argparse type)."""
    return _override(OffPolicySettings, "--off-policy", text)


def add_learner_flags(p: argparse.ArgumentParser) -> None:
    """``--algo``, ``--off-policy``, ``--goal-curriculum`` and ``--eval-training``, which ``transfer``
    and the campaign scripts share (read back by :func:`learner_kwargs`)."""
    p.add_argument(
        "--algo",
        default="ppo",
        choices=ALGOS,
        help="the learner: ppo (the paper's), sac or tqc (off-policy, with a replay buffer)",
    )
    p.add_argument(
        "--off-policy",
        type=off_policy_override,
        action="append",
        default=[],
        help="with --algo sac or tqc, override a setting: NAME=VALUE (e.g. learning_starts=5000)",
    )
    p.add_argument(
        "--goal-curriculum",
        nargs=3,
        metavar=("START", "END", "STEPS"),
        default=None,
        help="train on goals within START m of the block's start, growing to END m over STEPS env steps",
    )
    p.add_argument(
        "--eval-training",
        action="store_true",
        help="also evaluate on the training factor sets (the 'training' set of zero_shot.json)",
    )


def learner_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The :class:`TransferConfig` fields of :func:`add_learner_flags`' flags: ``algo``,
    ``off_policy``, ``goal_curriculum`` and ``eval_training`` (``SystemExit`` for flags that do not go
    together or numbers that are not)."""
    if args.off_policy and args.algo not in OFF_POLICY:
        raise SystemExit(f"--off-policy is for --algo {' or '.join(OFF_POLICY)}, not {args.algo}")
    curriculum = None
    if args.goal_curriculum is not None:
        start, end, steps = args.goal_curriculum
        try:
            curriculum = (float(start), float(end), int(steps))
        except ValueError:
            given = args.goal_curriculum
            raise SystemExit(f"--goal-curriculum takes START END STEPS (m, m, steps), got {given}") from None
    return {
        "algo": args.algo,
        "off_policy": OffPolicySettings(**dict(args.off_policy)) if args.off_policy else None,
        "goal_curriculum": curriculum,
        "eval_training": args.eval_training,
    }


def ppo_from_flags(setup: str, preset: str | None, overrides: list[tuple[str, Any]]) -> PPOSettings | None:
    """``--preset`` (default: the setup's) with the ``--ppo`` overrides; None when neither is given
    (the run then takes the setup's preset)."""
    if preset is None and not overrides:
        return None
    return ppo_preset(preset or get_setup(setup).ppo_preset, **dict(overrides))


def add_parser(sub: Any) -> None:
    """Add the ``transfer`` sub-command to an argparse sub-parser group."""
    p = sub.add_parser(
        "transfer",
        help="train a transfer agent (causal, generalist, specialist, oracle) and test it zero-shot",
        description="Train SB3 PPO on a transfer setup's training factors (the causal agent sees the "
        "code z from a discovered tree) and evaluate it zero-shot on unseen factors. Writes model.zip, "
        "curve.csv/png, zero_shot.json, result.json and policy.gif. Ctrl-C saves a checkpoint; "
        "--resume continues it.",
    )
    p.add_argument("--env", default="transfer_mass", help=f"setup or its env ID: {sorted(SETUPS)}")
    p.add_argument("--agent", default="causal", help=f"one of {AGENTS}")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="training steps (default: the setup's)")
    p.add_argument(
        "--out", default=None, help="output folder (default: runs/transfer/<setup>_<agent>_<seed>)"
    )
    p.add_argument("--preset", default=None, help=f"PPO preset {sorted(PPO_PRESETS)} (default: the setup's)")
    p.add_argument(
        "--ppo", type=ppo_override, action="append", default=[], help="override a PPO setting: NAME=VALUE"
    )
    add_learner_flags(p)
    p.add_argument(
        "--env-kwargs",
        type=json.loads,
        default={},
        help='JSON gym.make kwargs over the setup\'s, e.g. \'{"reward": "shaped"}\'',
    )
    add_simulator_flag(p)
    p.add_argument("--schedule", default="round_robin", help="factor schedule: round_robin or random")
    p.add_argument("--eval-freq", type=int, default=None, help="zero-shot evaluation every N steps")
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per test factor set")
    p.add_argument("--checkpoint-freq", type=int, default=20_000)
    p.add_argument("--tree", default=None, help="tree.json for the causal agent (default: discover one)")
    p.add_argument(
        "--code",
        default="binary",
        choices=TRANSFER_CODES,
        help="the causal agent's z: binary (the paper's bits), graded (each level's graded value), "
        "both (bits, then graded values), shuffled (a control: graded codes permuted across the "
        "training factor sets)",
    )
    p.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--executor",
        default=None,
        help="run the discovery rollouts and zero-shot evaluations on a cluster: ray://HOST:PORT, "
        "ray:auto, ray:local, dask://HOST:PORT or dask:local (training stays on this machine)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from cc_agents.transfer.run import TransferConfig, train_agent
    from cc_envs.executors import executor_from_address

    name = setup_name(args.env)
    ppo = ppo_from_flags(name, args.preset, args.ppo)
    config = TransferConfig(
        setup=name,
        agent=args.agent,
        seed=args.seed,
        timesteps=args.timesteps,
        ppo=ppo,
        schedule=args.schedule,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        tree=args.tree,
        video=not args.no_video,
        env_kwargs=simulator_kwargs(args.simulator, args.env_kwargs, get_setup(name).env_id),
        code=args.code,
        **learner_kwargs(args),
    )
    label = agent_label(args.agent, args.code)
    out = args.out or f"runs/transfer/{name}_{label}_{args.seed}"
    executor, close = executor_from_address(args.executor) if args.executor else (None, None)
    try:
        result = train_agent(config, out, resume=args.resume, progress=not args.quiet, executor=executor)
    except KeyboardInterrupt:
        print(f"\ninterrupted: checkpoint saved in {out}; continue with --resume", file=sys.stderr)
        return 130
    finally:
        if close is not None:
            close()
    steps, wall = result["timesteps"], result["wall_s"]
    print(f"{label} on {result['env_id']}, seed {args.seed}: {steps} steps in {wall:.0f} s")
    trained, random = result["final_training_return"], result["random_return"]
    shown = "none (no training episode finished)" if trained is None else f"{trained:.1f}"
    print(f"training return (last 20 episodes) {shown}; random policy {random:.1f}")
    for test, row in result["zero_shot"].items():
        success = "" if row["success_rate"] is None else f", success {row['success_rate']:.2f}"
        if row.get("goal_distance") is not None:
            success += f", final goal distance {100 * row['goal_distance']:.1f} cm"
        random = result["random_zero_shot"][test]
        print(f"zero-shot {test}: return {row['mean_return']:.1f}{success} (random policy {random:.1f})")
    print(f"wrote {out}/model.zip, curve.png, zero_shot.json, result.json")
    return 0


def factor_sets_arg(text: str) -> dict[str, list[dict[str, Any]]]:
    """``--factors``: JSON (or a JSON file's path) holding a list of factor dicts, or set name ->
    list of factor dicts (argparse type; the shape checked, the values by the run's env)."""
    from cc_agents.io import json_argument
    from cc_agents.transfer.evaluate import named_factor_sets

    example = 'e.g. \'[{"mass_scale": 1.3}]\' or \'{"heavy": [{"mass_scale": 1.4}]}\''
    value = json_argument(text, "--factors", example)
    try:
        return named_factor_sets(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"{error}; {example}") from None


def add_evaluate_parser(sub: Any) -> None:
    """Add the ``evaluate`` sub-command to an argparse sub-parser group."""
    p = sub.add_parser(
        "evaluate",
        help="evaluate a saved transfer run zero-shot on given factor sets",
        description="Load a finished transfer run (its model, tree and code) and run its policy on the "
        "given factor sets with the zero-shot evaluation's episodes and seeds; writes the same record "
        "as zero_shot.json's, with a summary.",
    )
    p.add_argument("--run", required=True, help="the run's folder (written by `causal-curiosity transfer`)")
    p.add_argument(
        "--factors",
        type=factor_sets_arg,
        required=True,
        help="JSON list of factor dicts, e.g. '[{\"mass_scale\": 1.3}]', or set name -> list, or a "
        "JSON file's path",
    )
    p.add_argument("--episodes", type=int, default=None, help="episodes per factor set (default: the run's)")
    p.add_argument("--seed", type=int, default=None, help="first episode's reset seed (default: 10000)")
    p.add_argument("--stochastic", action="store_true", help="sample the policy's actions")
    p.add_argument("--out", default=None, help="output JSON (default: <run>/evaluation.json)")
    p.set_defaults(func=evaluate)


def evaluate(args: argparse.Namespace) -> int:
    from cc_agents.transfer.evaluate import evaluate_run
    from cc_agents.transfer.run import EVAL_SEED

    out = args.out or str(Path(args.run) / "evaluation.json")
    seed = EVAL_SEED if args.seed is None else args.seed
    result = evaluate_run(
        args.run, args.factors, args.episodes, seed, deterministic=not args.stochastic, out=out
    )
    episodes = result["n_episodes"]
    print(f"{result['agent']} on {result['setup']} ({args.run}), {episodes} episodes per factor set")
    for name, row in result["summary"].items():
        line = f"{name}: return {row['mean_return']:.1f}"
        if row["success_rate"] is not None:
            line += f", success {row['success_rate']:.2f}"
        if row["goal_distance"] is not None:
            line += f", final goal distance {100 * row['goal_distance']:.1f} cm"
        print(line)
    print(f"wrote {out}")
    return 0
