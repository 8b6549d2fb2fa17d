"""The settings of a discovery: the CEM's (one :class:`~cc_envs.core.CEMSettings`), the tree's and
the novelty term's."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from cc_envs.checks import check_int, check_number
from cc_envs.core import CEMSettings
from cc_envs.population import Population

NOVELTY_RESOLUTION = 1e-5
"""Reference distances up to this fraction of the scored experiment's mean distance count as equal
(0): the neighbourhood measures only rank distances, and a residue far below anything the
experiment does is not something the reference shows. At rest a cube and a sphere of one size
settle 0.15 mm apart (distance 2.4e-7) and blocks 1 cm apart in size 5 mm apart in height
(8.5e-3); experiments that move blocks have mean distances of about 0.1-30."""
NOVELTY_MEASURES = ("dependence", "neighbours", "silhouette", "groups", "groups_beyond_chance")
NOVELTY_REFERENCES = ("rest", "rest_shown", "ancestors")
SPLIT_CHOICES = ("best", "consensus", "support")
REST_SHOWN = 0.5
"""``novelty_reference="rest_shown"`` charges the rest reference below an ancestor whose split
depends on what the rest shows at least this much (``neighbourhood_dependence``; 1 for a split by
the resting heights, 0 for one independent of them)."""

_NUMBER_TYPES = {"int": int, "float": float, int: int, float: float}


@dataclass(frozen=True)
class DiscoverySettings:
    """Settings of :func:`~cc_agents.discovery.discover`.

    Build them for a population with :meth:`for_population`, which takes flat keywords: the
    fields below and the CEM settings by name (``horizon``, ``action_repeat``, ``num_plans``,
    ``elite_fraction``, ``iterations``, ``refit``, ``widening``), which override the population's
    ``experiment_defaults`` (a :class:`~cc_envs.core.CEMSettings`; the paper's unless the env
    declares its own: TriFinger 6 actions x 33 steps, the MuJoCo walkers 10 x 5, 10 plans, one
    iteration). :meth:`to_dict` is the flat dict a tree stores as ``settings``.
    """

    cem: CEMSettings | None = None
    """The experiments' shape and the CEM budget; None: the population's ``experiment_defaults``."""
    min_split_size: int = 4
    """Nodes with fewer envs are not split (their envs carry -1 from that level on)."""
    novelty: float = 1.0
    """Weight of the novelty term below the root (0: off, every node scored like the root). A node
    below the root scores a plan by the silhouette of its split minus ``novelty`` x how much the
    ``novelty_reference`` already shows the *same* split (``novelty_measure``, clipped at 0): a
    split along a factor that is already known -- isolated above and still varying inside the
    node -- is worth little, one along a new factor is worth its full silhouette. Both terms are
    scale-free, hence the silhouette whatever the curiosity's score (the root keeps the
    curiosity's score). Measured on SizeMass (2 levels, 5 seeds, docs/method.md): without it, the block
    height at rest (size / 2) makes most children split by size again."""
    novelty_reference: str = "rest_shown"
    """What the novelty term compares a split with: ``"rest"`` (the population left still for as
    long as an experiment lasts, i.e. what passive observation shows: the robot holds
    ``population.rest_action``), ``"rest_shown"`` (the same, but only below an ancestor whose split
    the rest shows -- dependence >= ``REST_SHOWN`` -- so that a factor visible at rest is charged
    once it has been isolated, and is free to be isolated below a root that split by another
    factor) or ``"ancestors"`` (each ancestor's experiment). An ancestor's
    experiment may show more than the factor it isolated (ShapeSizeMass: the rolling that isolates
    shape also shows mass), and ``"ancestors"`` then discounts that factor below it too; on
    ShapeSizeMass (5 seeds, docs/method.md) ``"ancestors"`` isolated mass in 4 of 20 level-2 nodes.
    ``"rest"`` can never isolate a factor visible at rest (size) below a root that split by another
    one; on the paper's grids the root isolates size and ``"rest_shown"`` is ``"rest"``."""
    balance: float = 1.0
    """Weight of the balance term: every node's score (the root's too) loses ``balance`` x
    (1 - 4 p (1 - p)), p the fraction of the node's envs in cluster 1 (0 for an even split, 0.25
    for a 1:3 split), in the units of the score (the silhouette below the root). An experiment
    that acts on one cell of two factors (it lifts the light cubes, not the light spheres) splits
    that cell off cleanly; in a population that varies both factors the cell is smaller than
    either factor's split, and among equally clean splits this term prefers the larger minority
    (docs/method.md#beyond-the-papers-grids). 0 switches it off."""
    novelty_measure: str = "groups"
    """How much the reference already shows a split. ``"dependence"``: the correlation ratio of the
    split with the reference's ``min_size``-neighbourhoods (see ``neighbourhood_dependence``); it
    charges any change of the split's proportion from one neighbourhood to another, so also a mass
    split whose threshold moves with the size the reference shows, and is 0 only for a split
    independent of what the reference shows. ``"neighbours"``: 2 x the balanced agreement of each
    env's bit with its ``min_size`` nearest neighbours' - 1 (see ``neighbour_agreement``), which
    sees splits the reference determines but not a moving threshold. ``"silhouette"``: the split's
    silhouette on the reference's distances, which only sees a split that forms two clusters there
    (not e.g. the middle of three sizes against the other two, nor a moving threshold).
    ``"groups"``: the larger of that silhouette and the correlation ratio of the split over the
    groups of at least ``min_size`` envs that the reference shows identically (see
    ``group_dependence``): the dependence where the reference ties envs (a grid's sizes at rest),
    without charging a split that among sampled factors happens to follow the reference.
    ``"groups_beyond_chance"``: ``"groups"`` with the reference's silhouette counted only beyond
    what random splits of the same sizes reach by chance (its 95th percentile over 200 of them,
    see ``chance_silhouette``): among a few sampled envs a factor can follow the size by chance
    (the spheres of a node all among its bigger blocks)."""
    balance_minority: float = 0.5
    """The balance term charges only splits more uneven than this: a split whose smaller side holds
    a fraction p of the node's envs loses ``balance`` x (imbalance(p) - imbalance(balance_minority)),
    nothing when p >= ``balance_minority``. 0.5 charges every uneven split; 1/3 lets a threshold on
    one factor fall anywhere between 1 : 2 and 2 : 1 for free while still charging the 1 : 3 cell of
    two factors. In (0, 0.5]."""
    split_choice: str = "best"
    """Which of the plans a node's CEM scored gives the node its split: ``"best"`` (the best-scoring
    one, the paper's), ``"consensus"`` (of those within ``consensus_margin`` of the best, the one
    whose split the others agree with most) or ``"support"`` (of those, the one whose split the
    CEM's first, uniformly drawn plans show most, weighted by their scores); see
    :mod:`~cc_agents.discovery.consensus`."""
    consensus_margin: float = 0.1
    """``split_choice="consensus"`` or ``"support"``: plans scoring within this much of the best are
    candidates (in the score's units: the silhouette below the root)."""
    rest_first: bool = False
    """Split by what the population shows at rest before searching an experiment: a node below no
    ancestor whose split the rest shows takes the split of the rest rollout itself (the plan that
    holds ``population.rest_action``; no CEM runs) when the rest tells its envs apart at the
    curiosity's resolution. A factor that passive observation shows (a block's size: its resting
    height) needs no experiment, and the rest's split is a threshold on it; below it the
    experiments search for the factors the rest does not show. False: every node searches (the
    paper's)."""
    crossing: float = 0.0
    """Weight of the crossing charge: every plan of a node's CEM loses ``crossing`` x the mean over
    the CEM's first, uniformly drawn plans (independent experiments), weighted by their scores
    clipped at 0, of how much its split crosses theirs while depending on them beyond chance (see
    :func:`~cc_agents.discovery.consensus.crossing`). Splits along one factor are nested in or
    independent of other experiments' splits; a split along a combination of factors (the light
    *and* small blocks) crosses them. 0 switches it off; not a default, since among a few sampled
    envs the factors covary by chance (docs/method.md)."""
    shared_experiments: bool = False
    """One experiment per level below the root: the nodes of a level that search (at least
    ``min_split_size`` envs, not split at rest) share one CEM, whose objective for a plan is the
    mean of every node's score of its own split under that plan, weighted by the node's envs (a
    node the plan splits degenerately counts as the lowest score a split can have). Every such node
    then takes its split under the best plan; a node that plan splits degenerately searches its own
    experiment. Among a node's few sampled envs a combination of factors can split as cleanly as
    one factor by chance; an experiment that must split every node of the level at once is one
    along a factor (the paper's codes mean one factor per level). The level's CEM simulates as many
    steps as the nodes' own CEMs would. Needs ``split_choice="best"``; the ``crossing`` charge then
    acts only where a node searches alone (the root, and a node the level's plan cannot split),
    where no sibling checks its split. False: every node searches its own experiment (the
    paper's)."""

    restarts: int = 1
    """Independent CEM searches per experiment (each node's, or each level's under
    ``shared_experiments``), each from the uniform initialisation; the experiment is the best plan
    of all. A search that converged on a split one env short of a factor gets another start, for
    ``restarts`` times the simulation of every searched node. 1: one search (the paper's)."""

    def __post_init__(self) -> None:
        # Stored as Python ints (a tree's JSON holds them), whatever integer type was given.
        object.__setattr__(self, "restarts", check_int("restarts", self.restarts, 1))
        if self.cem is not None and not isinstance(self.cem, CEMSettings):
            raise ValueError(f"cem must be a CEMSettings or None, got {self.cem!r}")
        object.__setattr__(self, "min_split_size", check_int("min_split_size", self.min_split_size, 2))
        for name in ("novelty", "balance", "consensus_margin", "crossing"):
            check_number(name, getattr(self, name), low=0)
        for name in ("rest_first", "shared_experiments"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.shared_experiments and self.split_choice != "best":
            raise ValueError(
                "shared_experiments searches one plan per level by its score: it needs split_choice='best', "
                f"got split_choice={self.split_choice!r}"
            )
        minority = self.balance_minority
        if isinstance(minority, bool) or not isinstance(minority, (int, float)) or not 0 < minority <= 0.5:
            raise ValueError(f"balance_minority must be a number in (0, 0.5], got {minority!r}")
        choices = {
            "novelty_reference": NOVELTY_REFERENCES,
            "novelty_measure": NOVELTY_MEASURES,
            "split_choice": SPLIT_CHOICES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; choose one of {allowed}")

    @classmethod
    def for_population(cls, population: Population, **values: Any) -> DiscoverySettings:
        """The settings of a discovery on ``population``, with ``cem`` filled in.

        ``values`` are fields of this class and CEM settings by name; the CEM settings given
        (None values are ignored) override ``cem`` if given, else the population's
        ``experiment_defaults``.

        Raises
        ------
        ValueError
            For an unknown name or an invalid value (the message names it).
        """
        cem_names = CEMSettings.field_names()
        known = {f.name for f in fields(cls)} | set(cem_names)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown discovery setting(s) {unknown}; known: {sorted(known)}")
        overrides = {name: values.pop(name) for name in cem_names if name in values}
        settings = cls(**values)
        cem = (settings.cem or population.experiment_defaults).updated(**overrides)
        return replace(settings, cem=_plain_numbers(cem))

    @property
    def experiment(self) -> CEMSettings:
        """``cem``, which :meth:`for_population` fills in (``ValueError`` while it is None)."""
        if self.cem is None:
            raise ValueError("the CEM settings are not resolved; use DiscoverySettings.for_population")
        return self.cem

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON-ready dict a tree stores: the CEM settings, then the fields of this class.

        Raises ``ValueError`` if ``cem`` is None (see :meth:`for_population`).
        """
        own = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "cem"}
        return {**asdict(self.experiment), **own}


def _plain_numbers(cem: CEMSettings) -> CEMSettings:
    """``cem`` with its int and float fields as Python ints and floats (numpy scalars are not JSON,
    and ``elite_fraction=1`` and ``1.0`` must compare equal when a saved tree is resumed)."""
    casts = {f.name: _NUMBER_TYPES[f.type] for f in fields(cem) if f.type in _NUMBER_TYPES}
    return replace(cem, **{name: cast(getattr(cem, name)) for name, cast in casts.items()})
