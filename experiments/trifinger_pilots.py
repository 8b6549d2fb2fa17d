"""Learnability pilots on ``CausalTransferMass-v0`` (MuJoCo): which learner, reward, curriculum and
budget let the Generalist and the Oracle learn the paper's place-and-orient task at all.

Each cell of :data:`CELLS` is a variant campaign of ``experiments/transfer_campaign.py`` (its own
``--tag``, records ``experiments/records/transfer_transfer_mass_pilot_<cell>.json`` and run folders,
so a cell resumes and can span sessions) with the Generalist and the Oracle, evaluated on the
training factor sets too (``--eval-training``). *Training success* is the success rate of the
deterministic evaluation episodes on the training factor sets at the end of training; the table
gives it with the share of those episodes that end with the block placed (within 2 cm of its goal,
whatever its yaw: the position half of success), the final goal distance (m) on the training and
the unseen masses, the budget, the wall time and the env steps per second of every run.

Usage::

    python experiments/trifinger_pilots.py --cells ppo_shaped ppo_pushing [--seeds 0]
    python experiments/trifinger_pilots.py --tabulate [--doc]
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cc_envs.manipulation.transfer_tasks import POSITION_TOLERANCE

HERE = Path(__file__).resolve().parent
SETUP = "transfer_mass"
AGENTS = ("generalist", "oracle")
DOC = Path("docs/transfer.md")
BLOCK = "trifinger_pilots"


@dataclass(frozen=True)
class Cell:
    """One pilot setting: a learner and its flags, a reward, a budget, maybe a goal curriculum."""

    algo: str
    reward: str
    timesteps: int
    preset: str | None = None
    curriculum: tuple[float, float, int] | None = None
    off_policy: tuple[str, ...] = field(default=())
    """``--off-policy NAME=VALUE`` flags."""

    def flags(self) -> list[str]:
        out = ["--algo", self.algo, "--timesteps", str(self.timesteps)]
        out += ["--env-kwargs", f'{{"simulator": "mujoco", "reward": "{self.reward}"}}']
        if self.preset is not None:
            out += ["--preset", self.preset]
        if self.curriculum is not None:
            out += ["--goal-curriculum", *(str(v) for v in self.curriculum)]
        for setting in self.off_policy:
            out += ["--off-policy", setting]
        return out


CELLS: dict[str, Cell] = {
    "ppo_shaped": Cell("ppo", "shaped", 1_000_000, preset="trifinger"),
    "ppo_pushing": Cell("ppo", "pushing", 1_000_000, preset="trifinger"),
    "ppo_paper_pushing": Cell("ppo", "pushing", 1_000_000, preset="paper"),
    "ppo_pushing_curriculum": Cell(
        "ppo", "pushing", 1_000_000, preset="trifinger", curriculum=(0.02, 0.2, 500_000)
    ),
    "sac_pushing": Cell("sac", "pushing", 1_000_000),
    "tqc_pushing": Cell("tqc", "pushing", 1_000_000),
}
"""The pilot cells by name: the first round, one million steps each (about 15 min a PPO run on the
MuJoCo scene with both cores; an off-policy run costs its updates besides)."""


@functools.cache
def _campaign() -> Any:
    """``transfer_campaign.py`` as a module (loaded once)."""
    spec = importlib.util.spec_from_file_location("transfer_campaign", HERE / "transfer_campaign.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(cells: list[str], seeds: list[int], records: Path, quiet: bool, evaluation: list[str]) -> None:
    campaign = _campaign()
    for name in cells:
        argv = ["--setup", SETUP, "--agents", *AGENTS, "--seeds", *map(str, seeds)]
        argv += ["--tag", f"pilot_{name}", *CELLS[name].flags(), "--eval-training"]
        argv += ["--records", str(records), *evaluation] + (["--quiet"] if quiet else [])
        campaign.main(argv)


def _final(record: dict[str, Any], name: str, key: str) -> float | None:
    value = record["zero_shot"].get(name, {}).get(key)
    return None if value is None else float(value)


def _placed(record: dict[str, Any], name: str) -> float | None:
    """The share of the final evaluation's episodes on set ``name`` that end with the block within
    the position tolerance of its goal, whatever its yaw (the position half of success)."""
    final = next((e for e in reversed(record["evaluations"]) if e["final"]), None)
    if final is None or name not in final["sets"]:
        return None
    distances = [d for row in final["sets"][name] for d in row["goal_distances"] if d is not None]
    return sum(d <= POSITION_TOLERANCE for d in distances) / len(distances) if distances else None


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def tabulate(records_folder: Path) -> str:
    """The pilot table: one row per recorded run of every cell."""
    campaign = _campaign()
    rows = [
        "| cell | learner | reward | curriculum | budget | agent | seed | training success | "
        "training: placed | training goal distance (m) | unseen success | unseen goal distance (m) | "
        "wall | env steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, cell in CELLS.items():
        for record in campaign.load_records(campaign.records_path(records_folder, SETUP, f"pilot_{name}")):
            config = record["config"]
            learner = cell.algo + (f" ({cell.preset})" if cell.preset else "")
            curriculum = "-" if cell.curriculum is None else "{} to {} m over {:,}".format(*cell.curriculum)
            wall = float(record["wall_s"])
            trained = _cell(_final(record, "training", "success_rate"), 2)
            placed = _cell(_placed(record, "training"), 2)
            rows.append(
                f"| {name} | {learner} | {cell.reward} | {curriculum} | {config['timesteps']:,} | "
                f"{config['agent']} | {config['seed']} | {trained} | {placed} | "
                f"{_cell(_final(record, 'training', 'goal_distance'), 3)} | "
                f"{_cell(_final(record, 'unseen_mass', 'success_rate'), 2)} | "
                f"{_cell(_final(record, 'unseen_mass', 'goal_distance'), 3)} | {wall / 60:.0f} min | "
                f"{config['timesteps'] / wall:.0f} |"
            )
    return "\n".join(rows) if len(rows) > 2 else "No pilot run is recorded yet."


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", nargs="+", choices=sorted(CELLS), default=list(CELLS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--records", type=Path, default=Path("experiments/records"))
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--no-video", action="store_true", help="no policy video (default: the first seed's)")
    parser.add_argument("--eval-freq", type=int, default=None, help="evaluate every N steps (a tenth)")
    parser.add_argument("--eval-episodes", type=int, default=None, help="per factor set (the setup's)")
    parser.add_argument("--tabulate", action="store_true", help="print the pilot table, run nothing")
    parser.add_argument("--doc", action="store_true", help=f"with --tabulate: write it into {DOC}")
    args = parser.parse_args()
    if args.tabulate:
        text = tabulate(args.records)
        print(text)
        if args.doc:
            _campaign().write_block(DOC, BLOCK, text + "\n")
        return
    given = (("eval-freq", args.eval_freq), ("eval-episodes", args.eval_episodes))
    evaluation = [f"--{flag}={value}" for flag, value in given if value]
    evaluation += ["--no-video"] if args.no_video else []
    run(args.cells, args.seeds, args.records, args.quiet, evaluation)


if __name__ == "__main__":
    main()
