"""The downstream run's names and settings: planners, tasks, what the planners do beyond the CEM.

Kept apart from :mod:`~cc_agents.downstream.planners` (which needs the discovery stack) so that the
command line can offer the choices without importing it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from cc_envs.checks import check_number

PLANNERS = ("curious", "vanilla", "additive")
"""The planners: the discovered plan fine-tuned, CEM from scratch, CEM on reward + curiosity."""
TASK_ENVS = {"lifting": "CausalLifting-v0", "travel": "CausalTravel-v0"}
"""Task name -> env ID."""
DISCOVERY_ENV = "CausalMass-v0"
"""Where Curious's plan is discovered: the Mass scene (run with the task's fingertip friction)."""


@dataclass(frozen=True)
class DownstreamSettings:
    """What the planners do beyond the CEM budget (defaults: :mod:`~cc_agents.downstream.planners`)."""

    curious_width: float = 0.25
    """Curious: half-width of the first search box about the discovered plan (action units, of 2)."""
    additive_weight: float = 1.0
    """Additive: weight of the curiosity score, in units of the rest plan's summed task error."""

    def __post_init__(self) -> None:
        for name in ("curious_width", "additive_weight"):
            if check_number(name, getattr(self, name), low=0) == 0:
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def check_planner(planner: str) -> str:
    """``planner``, or a ``ValueError`` naming the planners."""
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; choose one of {PLANNERS}")
    return planner
