"""The ``causal-curiosity`` command line.

Sub-commands:

- ``envs``: list the registered environment IDs with their causal factors and experiment grids.

Experiment discovery (``discover``) and inference arrive with later releases.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import gymnasium as gym

import cc_envs
import registrations


def _list_envs(args: argparse.Namespace) -> int:
    rows = []
    for env_id, entry in registrations.ENV_TABLE.items():
        env = gym.make(env_id)
        try:
            base = env.unwrapped
            factors = ", ".join(f"{f.name} {f.describe_range()}" for f in base.factor_space)
            rows.append((env_id, factors, str(len(base.experiment_grid())), entry["description"]))
        finally:
            env.close()
    header = ("id", "causal factors (validity bounds)", "grid", "description")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(3)]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[3])
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``causal-curiosity`` command."""
    parser = argparse.ArgumentParser(
        prog="causal-curiosity",
        description="Causal Curiosity (Sontakke et al., ICML 2021): environments with hidden causal "
        "factors and agents that discover experiments revealing them.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {cc_envs.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="command")
    envs = sub.add_parser("envs", help="list the environment IDs, their causal factors and grids")
    envs.set_defaults(func=_list_envs)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
