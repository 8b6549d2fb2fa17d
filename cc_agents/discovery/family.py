"""A family of populations nobody tuned discovery to: grids of ``CausalShapeSizeMass-v0`` factors.

The paper's grids are regular (5 masses x 6 sizes x 2 shapes). Users bring their own: two sizes or
six, masses unevenly spaced or with a gap, one shape or both, unbalanced counts, factors sampled
rather than gridded. Every :class:`Grid` of :data:`FAMILY` is the factor list of one population;
a tree discovered on it gets one level per factor that varies in it (:meth:`Grid.levels`).

The family is split into a part that settings may be tuned on (:data:`TUNED`) and parts held out of
all tuning (:data:`HELD_OUT` to :data:`HELD_OUT_5`, each fixed after the one before had been seen):
the held-out figures are the honest ones. :data:`PARTS` names them all. The lists were fixed in
``experiments/population_family.py`` (which runs and tabulates the campaign) and moved here
unchanged; never change them.

Example::

    from cc_agents.discovery.family import ENV_ID, FAMILY
    from cc_envs import make_population

    grid = FAMILY["m3s2x2"]
    population = make_population(ENV_ID, factors=grid.factors())
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

ENV_ID = "CausalShapeSizeMass-v0"
"""The env every grid of the family is a population of."""
BOTH = ("cube", "sphere")
"""Both block shapes."""


@dataclass(frozen=True)
class Grid:
    """One population of the family: a full factorial of ``masses x sizes x shapes`` (unbalanced
    where the sizes or masses are spaced unevenly), or ``sampled`` envs drawn uniformly from the
    training ranges with ``sample_seed``.

    Attributes
    ----------
    name, what
        Its key in :data:`FAMILY` and a one-line description.
    masses, sizes, shapes
        The factorial's values (kg, m, ``"cube"``/``"sphere"``); for a sampled grid only
        ``shapes`` is used.
    sampled, sample_seed
        Number of envs drawn (0: gridded) and the seed of the draw.
    """

    name: str
    what: str
    masses: tuple[float, ...] = ()
    sizes: tuple[float, ...] = ()
    shapes: tuple[str, ...] = BOTH
    sampled: int = 0
    sample_seed: int = 0

    def factors(self) -> list[dict[str, Any]]:
        """The factor dicts (``mass``, ``size``, ``shape``) of the population's envs, in order.

        Gridded: shape-major, then size, then mass. Sampled: ``sampled`` draws from
        ``np.random.default_rng(sample_seed)`` (masses 0.1-0.5 kg, sizes 0.05-0.10 m, rounded to
        4 decimals), the same on every call.
        """
        if self.sampled:
            rng = np.random.default_rng(self.sample_seed)
            return [
                {
                    "mass": round(float(rng.uniform(0.1, 0.5)), 4),
                    "size": round(float(rng.uniform(0.05, 0.10)), 4),
                    "shape": self.shapes[int(rng.integers(len(self.shapes)))],
                }
                for _ in range(self.sampled)
            ]
        return [
            {"mass": m, "size": s, "shape": shape}
            for shape in self.shapes
            for s in self.sizes
            for m in self.masses
        ]

    def levels(self) -> int:
        """One level per factor that takes more than one value."""
        factors = self.factors()
        return sum(len({f[name] for f in factors}) > 1 for name in ("mass", "size", "shape"))


FAMILY: dict[str, Grid] = {
    grid.name: grid
    for grid in (
        # -- the part settings may be tuned on --------------------------------------------------
        Grid(
            "uneven8x2x2",
            "8 masses (4 light, 4 heavy, uneven) x 2 sizes x 2 shapes",
            masses=(0.10, 0.13, 0.17, 0.22, 0.38, 0.41, 0.46, 0.50),
            sizes=(0.05, 0.09),
        ),
        Grid("m3s2x2", "3 masses x 2 sizes x 2 shapes", masses=(0.1, 0.3, 0.5), sizes=(0.06, 0.10)),
        Grid(
            "gap4x6cube",
            "4 masses with a gap x 6 sizes, cubes",
            masses=(0.10, 0.15, 0.40, 0.45),
            sizes=(0.05, 0.06, 0.07, 0.08, 0.09, 0.10),
            shapes=("cube",),
        ),
        Grid("sampled32", "32 envs sampled: mass, size, shape", sampled=32, sample_seed=101),
        Grid("sampled20cube", "20 cubes sampled: mass, size", shapes=("cube",), sampled=20, sample_seed=303),
        # -- held out of all tuning --------------------------------------------------------------
        Grid(
            "uneven5x3x2",
            "5 uneven masses x 3 uneven sizes x 2 shapes",
            masses=(0.10, 0.18, 0.25, 0.42, 0.50),
            sizes=(0.05, 0.065, 0.10),
        ),
        Grid(
            "m6s2sphere",
            "6 masses x 2 sizes, spheres",
            masses=(0.10, 0.18, 0.26, 0.34, 0.42, 0.50),
            sizes=(0.06, 0.09),
            shapes=("sphere",),
        ),
        Grid(
            "unbalanced4x4x2",
            "4 masses x 4 sizes (3 small, 1 big: a 3:1 size split) x 2 shapes",
            masses=(0.1, 0.2, 0.4, 0.5),
            sizes=(0.05, 0.055, 0.06, 0.10),
        ),
        Grid("sampled24cube", "24 cubes sampled: mass, size", shapes=("cube",), sampled=24, sample_seed=202),
        # -- the second held-out part ------------------------------------------------------------
        Grid("sampled28", "28 envs sampled: mass, size, shape", sampled=28, sample_seed=404),
        Grid("sampled18cube", "18 cubes sampled: mass, size", shapes=("cube",), sampled=18, sample_seed=505),
        Grid(
            "gap5x4sphere",
            "5 masses with a gap x 4 sizes with a gap, spheres",
            masses=(0.10, 0.14, 0.20, 0.42, 0.50),
            sizes=(0.05, 0.06, 0.085, 0.10),
            shapes=("sphere",),
        ),
        Grid(
            "m4s3x2",
            "4 masses x 3 sizes x 2 shapes",
            masses=(0.12, 0.24, 0.36, 0.48),
            sizes=(0.05, 0.075, 0.10),
        ),
        # -- the third held-out part -------------------------------------------------------------
        Grid("sampled30", "30 envs sampled: mass, size, shape", sampled=30, sample_seed=606),
        Grid("sampled22cube", "22 cubes sampled: mass, size", shapes=("cube",), sampled=22, sample_seed=707),
        Grid(
            "m3s5cube",
            "3 masses x 5 sizes, cubes",
            masses=(0.10, 0.25, 0.50),
            sizes=(0.05, 0.0625, 0.075, 0.0875, 0.10),
            shapes=("cube",),
        ),
        Grid(
            "m5s2x2uneven",
            "5 uneven masses x 2 sizes x 2 shapes",
            masses=(0.10, 0.12, 0.30, 0.44, 0.50),
            sizes=(0.055, 0.085),
        ),
        # -- the fourth held-out part ------------------------------------------------------------
        Grid("sampled26", "26 envs sampled: mass, size, shape", sampled=26, sample_seed=808),
        Grid("sampled25cube", "25 cubes sampled: mass, size", shapes=("cube",), sampled=25, sample_seed=909),
        Grid(
            "m4s4cube",
            "4 uneven masses x 4 sizes, cubes",
            masses=(0.10, 0.16, 0.34, 0.50),
            sizes=(0.05, 0.065, 0.08, 0.10),
            shapes=("cube",),
        ),
        Grid(
            "m6s2x2",
            "6 masses x 2 sizes x 2 shapes",
            masses=(0.10, 0.18, 0.26, 0.34, 0.42, 0.50),
            sizes=(0.06, 0.095),
        ),
        # -- the fifth held-out part -------------------------------------------------------------
        Grid("sampled34", "34 envs sampled: mass, size, shape", sampled=34, sample_seed=1010),
        Grid("sampled23cube", "23 cubes sampled: mass, size", shapes=("cube",), sampled=23, sample_seed=1111),
        Grid(
            "m5s3x2gap",
            "5 masses with a gap x 3 uneven sizes x 2 shapes",
            masses=(0.10, 0.14, 0.18, 0.40, 0.50),
            sizes=(0.05, 0.07, 0.10),
        ),
        Grid(
            "m8s2cube",
            "8 masses x 2 sizes, cubes",
            masses=(0.10, 0.16, 0.21, 0.27, 0.33, 0.39, 0.44, 0.50),
            sizes=(0.06, 0.09),
            shapes=("cube",),
        ),
    )
}
"""The family, by name."""

HELD_OUT = ("uneven5x3x2", "m6s2sphere", "unbalanced4x4x2", "sampled24cube")
"""Grids held out of all tuning (with 3 seeds: 12 trees). Never change this list."""
HELD_OUT_2 = ("sampled28", "sampled18cube", "gap5x4sphere", "m4s3x2")
"""A second held-out part (12 trees), fixed on 2026-12-18 after the first had been run with the
defaults of that day and its failures seen: run it only with settings frozen before it is run.
Never change this list."""
HELD_OUT_3 = ("sampled30", "sampled22cube", "m3s5cube", "m5s2x2uneven")
"""A third held-out part (12 trees), fixed on 2026-12-20 after the second had been run with
``novelty_measure="groups_beyond_chance"`` and before ``shared_experiments`` was screened: run it
only with settings frozen before it is run. Never change this list."""
HELD_OUT_4 = ("sampled26", "sampled25cube", "m4s4cube", "m6s2x2")
"""A fourth held-out part (12 trees), fixed on 2026-12-21 after the third had been seen and before
the ``block_turn`` feature and the crossing charge at the root under ``shared_experiments`` were
screened: run it only with settings frozen before it is run. Never change this list."""
HELD_OUT_5 = ("sampled34", "sampled23cube", "m5s3x2gap", "m8s2cube")
"""A fifth held-out part (12 trees), fixed on 2026-12-21 after the fourth had been seen and before
CEM restarts were screened: run it only with settings frozen before it is run. Never change this
list."""
PARTS: dict[str, tuple[str, ...]] = {
    "tuned": tuple(
        name for name in FAMILY if name not in HELD_OUT + HELD_OUT_2 + HELD_OUT_3 + HELD_OUT_4 + HELD_OUT_5
    ),
    "held_out": HELD_OUT,
    "held_out_2": HELD_OUT_2,
    "held_out_3": HELD_OUT_3,
    "held_out_4": HELD_OUT_4,
    "held_out_5": HELD_OUT_5,
}
"""The grids of each part, by part name."""
TUNED = PARTS["tuned"]
"""The grids settings may be tuned on."""


def part_of(grid: str) -> str:
    """The name of the part (a key of :data:`PARTS`) that holds ``grid``."""
    return next(part for part, grids in PARTS.items() if grid in grids)
