"""Flags that several ``causal-curiosity`` sub-commands share: the rollout executor and the CEM.

The sub-commands' own modules (:mod:`cc_agents.cli`, :mod:`cc_agents.transfer.cli`,
:mod:`cc_agents.downstream.cli`) import these; none of them imports another.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

EXECUTOR_HELP = (
    "run rollouts on a cluster: ray://HOST:PORT, ray:auto, ray:local, dask://HOST:PORT or dask:local "
    "(default: a process pool on this machine; docs/cluster.md)"
)


def add_simulator_flag(parser: argparse.ArgumentParser) -> None:
    """``--simulator``: the TriFinger scenes' simulator (dest ``simulator``, None when not given)."""
    from cc_envs.manipulation.scene import simulators

    parser.add_argument(
        "--simulator",
        choices=simulators(),
        default=None,
        help="the TriFinger scenes' simulator (default: pybullet; mujoco: the same scenes, faster)",
    )


def recorded_simulator(record: Mapping[str, Any]) -> str:
    """The simulator a run's record names; records written before the choice existed ran on the
    default (pybullet)."""
    from cc_envs.manipulation.scene import DEFAULT_SIMULATOR

    return str(record.get("simulator", DEFAULT_SIMULATOR))


def simulator_kwargs(
    simulator: str | None, env_kwargs: dict[str, Any] | None = None, env_id: str | None = None
) -> dict[str, Any]:
    """``env_kwargs`` with ``--simulator`` added, or a ``ValueError`` where they disagree (an
    ``--env-kwargs`` naming another simulator) or the env has no simulator to choose."""
    out = dict(env_kwargs or {})
    if simulator is None:
        return out
    if "simulator" in out and out["simulator"] != simulator:
        raise ValueError(
            f"--simulator {simulator} and --env-kwargs simulator={out['simulator']!r} disagree: give one"
        )
    if env_id is not None:
        from cc_envs.core import simulator_of

        if simulator_of(env_id) is None:
            raise ValueError(f"--simulator: {env_id} runs on one simulator only, there is none to choose")
    out["simulator"] = simulator
    return out


def add_cem_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per :class:`~cc_envs.core.CEMSettings` field (dest: the field's name, None when not
    given): ``--horizon``, ``--action-repeat``, ``--plans``, ``--elite-fraction``, ``--iterations``,
    ``--refit``, ``--widening``."""
    from cc_agents.cem import REFITS
    from cc_envs.core import CEMSettings

    paper = CEMSettings()
    cem = parser.add_argument_group(
        "CEM", "defaults: the env's experiment_defaults, else the paper's (shown)"
    )
    cem.add_argument("--horizon", type=int, help=f"actions per plan ({paper.horizon})")
    cem.add_argument("--action-repeat", type=int, help=f"env steps per action ({paper.action_repeat})")
    cem.add_argument("--plans", dest="num_plans", type=int, help=f"plans per iteration ({paper.num_plans})")
    cem.add_argument("--elite-fraction", type=float, help=f"fraction refit to ({paper.elite_fraction})")
    cem.add_argument("--iterations", type=int, help=f"CEM iterations ({paper.iterations})")
    cem.add_argument("--refit", choices=REFITS, help=f"({paper.refit})")
    cem.add_argument(
        "--widening",
        type=lambda v: v if v == "paper" else float(v),
        help=f"uniform refit widening w, or 'paper' for (n+2)/n ({paper.widening})",
    )


def cem_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The CEM settings the user gave with :func:`add_cem_flags`' flags."""
    from cc_envs.core import CEMSettings

    return given(**{name: getattr(args, name) for name in CEMSettings.field_names()})



def given(**options: Any) -> dict[str, Any]:
    """The options the user set (argparse leaves the others None); values as argparse parsed them."""
    return {k: v for k, v in options.items() if v is not None}


def parse_with_quick(parser: argparse.ArgumentParser, quick: dict[str, Any]) -> argparse.Namespace:
    """Parse the command line with a ``--quick`` flag: a smoke run in seconds whose sizes ``quick``
    replace only the defaults, so that a size given on the command line still wins (the benchmarks'
    quick mode)."""
    parser.add_argument("--quick", action="store_true", help=f"smoke run in seconds: {quick} unless given")
    args = parser.parse_args()
    if args.quick:
        parser.set_defaults(**quick)
        args = parser.parse_args()
    return args
