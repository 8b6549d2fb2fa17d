"""Block factors and the three experiment tasks of the paper, as data.

``BLOCK_FACTORS`` holds the *validity* bounds: what the simulated scene accepts (wide enough for the
paper's transfer tests: masses up to 2 kg, sizes down to 0.01 m). Each :class:`BlockTask` names the
factors it varies (its ``factor_space``), the paper's experiment grid and the training range, which
are narrower and are data, not limits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from cc_envs.factors import Factor, FactorSpace, FactorValue
from cc_envs.manipulation.arena import BLOCK_SHAPES

BLOCK_FACTORS = FactorSpace(
    [
        Factor("mass", low=0.01, high=2.0, unit="kg", default=0.3, description="block mass"),
        Factor(
            "size",
            low=0.01,
            high=0.12,
            unit="m",
            default=0.065,
            description="cube edge or sphere diameter",
        ),
        Factor("shape", choices=BLOCK_SHAPES, default="cube", description="block shape"),
        Factor(
            "friction",
            low=0.0,
            high=2.0,
            default=1.0,
            description="block lateral friction coefficient (Coulomb)",
        ),
    ]
)
"""Every block property with the bounds the simulator accepts, in factor order."""

PAPER_MASSES = (0.1, 0.2, 0.3, 0.4, 0.5)
PAPER_SIZES = (0.05, 0.06, 0.07, 0.08, 0.09, 0.10)
PAPER_SHAPES = ("cube", "sphere")


@dataclass(frozen=True)
class BlockTask:
    """One experiment task on the shared TriFinger + block scene.

    Attributes
    ----------
    name
        Short task name, the ``task`` kwarg of the env.
    varied
        The causal factors of the task (the env's ``factor_space``), in grid order.
    grid
        Factor -> values of the paper's experiment grid (full factorial over ``varied``).
    training_range
        Factor -> ``(low, high)`` range the paper trained on (continuous factors only).
    """

    name: str
    varied: tuple[str, ...]
    grid: Mapping[str, Sequence[FactorValue]] = field(default_factory=dict)
    training_range: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def factor_space(self) -> FactorSpace:
        """The varied factors with their validity bounds."""
        return BLOCK_FACTORS.subspace(self.varied)

    @property
    def training_space(self) -> FactorSpace:
        """The varied factors restricted to the paper's training range and grid choices."""
        factors = []
        for factor in self.factor_space:
            if factor.is_categorical:
                factors.append(factor.with_choices(self.grid.get(factor.name, factor.choices)))
            elif factor.name in self.training_range:
                factors.append(factor.with_bounds(*self.training_range[factor.name]))
            else:
                factors.append(factor)
        return FactorSpace(factors)

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The paper's experiment grid, one factor dict per environment."""
        return self.factor_space.grid({name: list(self.grid[name]) for name in self.varied})


TASKS: dict[str, BlockTask] = {
    "mass": BlockTask(
        name="mass",
        varied=("mass",),
        grid={"mass": PAPER_MASSES},
        training_range={"mass": (0.1, 0.5)},
    ),
    "size_mass": BlockTask(
        name="size_mass",
        varied=("mass", "size"),
        grid={"mass": PAPER_MASSES, "size": PAPER_SIZES},
        training_range={"mass": (0.1, 0.5), "size": (0.05, 0.10)},
    ),
    "shape_size_mass": BlockTask(
        name="shape_size_mass",
        varied=("mass", "size", "shape"),
        grid={"mass": PAPER_MASSES, "size": PAPER_SIZES, "shape": PAPER_SHAPES},
        training_range={"mass": (0.1, 0.5), "size": (0.05, 0.10)},
    ),
}
