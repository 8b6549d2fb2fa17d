"""The cross-entropy method over open-loop plans, with an ask/tell interface.

A plan is (horizon, action_dim) actions. Each iteration samples ``num_plans`` plans, the caller
scores them (higher is better), and the distribution is refit to the ``elites`` best.

Refits:

- ``"uniform"`` (default): per step and dimension, uniform bounds around the elites,
  ``[max - w r, min + w r]`` with r the elites' range and ``widening`` w, so the new width is
  (2w - 1) r. Three uniform samples span half the width on average, so the paper's code's
  w = (n + 2) / n (5/3 for n = 3 elites: 7/3 r, about 1.17x the old width) never shrinks by
  itself, and w = 1 (the elites' hull) halves the width every iteration and collapses before the
  planner has explored (measured on a 54-dimensional quadratic: best -8.7 after 10 iterations,
  against -6.0 for w = 1.35). The default w = 1.35 shrinks the width to about 85 % per
  iteration before selection: it keeps exploring over the paper's 10 iterations and converges.
- ``"gaussian"``: per step and dimension, the elites' mean and standard deviation (plus
  ``min_std``), samples clipped to the action bounds.

The search starts from the paper's initialisation, uniform over the action bounds, unless
:meth:`CEM.start_from` centres it on a given plan (fine-tuning a discovered experiment). With
``restarts`` > 1 it runs ``iterations`` rounds that many times, each restart from the uniform
initialisation again, and keeps the best plan of all: a search that converged on one local optimum
gets independent chances at another, for ``restarts`` times the simulation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cc_envs.checks import check_int
from cc_envs.core import CEMSettings

REFITS = ("uniform", "gaussian")
_PAPER = CEMSettings()


@dataclass
class CEMResult:
    """What :meth:`CEM.optimize` found.

    Attributes
    ----------
    best_plan
        (horizon, action_dim) the best plan seen in any iteration.
    best_score
        Its score.
    history
        Per iteration: the best score of that iteration and the mean score of its elites.
    """

    best_plan: np.ndarray
    best_score: float
    history: list[dict[str, float]] = field(default_factory=list)


class CEM:
    """Cross-entropy method over open-loop plans (paper defaults: 6 x 30 plans, top 10 %, 10 iterations).

    The defaults are :class:`~cc_envs.core.CEMSettings`' (the paper's); :meth:`from_settings`
    builds one from a ``CEMSettings`` and an action space.

    Parameters
    ----------
    action_dim
        Size of one action.
    horizon
        Actions per plan.
    num_plans
        Plans sampled per iteration.
    elite_fraction
        Fraction of plans refit to (at least 2 are kept: a refit needs a spread).
    iterations
        Iterations of :meth:`optimize`.
    refit
        ``"uniform"`` or ``"gaussian"`` (see the module docstring).
    widening
        Uniform refit only: bounds ``[max - w r, min + w r]``; ``"paper"`` for the paper's code,
        w = (n + 2) / n. Default 1.35.
    min_std
        Gaussian refit only: added to the elites' standard deviation.
    restarts
        Independent searches of ``iterations`` rounds each, every one from the uniform
        initialisation; :meth:`optimize` returns the best plan of all. Default 1.
    low, high
        Action bounds (scalars or (action_dim,) arrays).
    seed
        Seed or Generator; the global NumPy state is never used.
    """

    def __init__(
        self,
        action_dim: int,
        horizon: int = _PAPER.horizon,
        num_plans: int = _PAPER.num_plans,
        elite_fraction: float = _PAPER.elite_fraction,
        iterations: int = _PAPER.iterations,
        refit: str = _PAPER.refit,
        widening: float | str = _PAPER.widening,
        min_std: float = 0.0,
        low: float | np.ndarray = -1.0,
        high: float | np.ndarray = 1.0,
        seed: int | np.random.Generator | None = None,
        restarts: int = 1,
    ) -> None:
        for name, value, least in (
            ("action_dim", action_dim, 1),
            ("horizon", horizon, 1),
            ("num_plans", num_plans, 2),
            ("iterations", iterations, 1),
            ("restarts", restarts, 1),
        ):
            check_int(name, value, least)
        if not (0.0 < elite_fraction <= 1.0):
            raise ValueError(f"elite_fraction must be in (0, 1], got {elite_fraction!r}")
        if refit not in REFITS:
            raise ValueError(f"unknown refit {refit!r}; choose one of {REFITS}")
        self.action_dim, self.horizon = int(action_dim), int(horizon)
        self.num_plans, self.iterations, self.restarts = int(num_plans), int(iterations), int(restarts)
        self.num_elites = min(self.num_plans, max(2, round(elite_fraction * self.num_plans)))
        if widening == "paper":
            widening = (self.num_elites + 2) / self.num_elites
        if isinstance(widening, str) or not math.isfinite(widening) or widening < 0.5:
            raise ValueError(f"widening must be a number >= 0.5 or 'paper', got {widening!r}")
        self.refit, self.widening, self.min_std = refit, float(widening), float(min_std)
        shape = (self.horizon, self.action_dim)
        self.low = np.broadcast_to(np.asarray(low, dtype=np.float64), (self.action_dim,)) * np.ones(shape)
        self.high = np.broadcast_to(np.asarray(high, dtype=np.float64), (self.action_dim,)) * np.ones(shape)
        if not (self.low < self.high).all():
            raise ValueError("need low < high for every action dimension")
        self.rng = np.random.default_rng(seed)
        # Uniform bounds (both refits start uniform over the action bounds, as in the paper).
        self.lower, self.upper = self.low.copy(), self.high.copy()
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self.best_plan: np.ndarray | None = None
        self.best_score = -math.inf
        self._first: np.ndarray | None = None

    def start_from(self, plan: np.ndarray, width: float) -> None:
        """Centre the search on ``plan`` (horizon, action_dim): uniform bounds ``plan ± width`` (clipped
        to the action bounds), or mean ``plan`` and standard deviation ``width`` (Gaussian refit).
        The next :meth:`ask` returns ``plan`` itself as its first plan, so its score is known.

        Raises
        ------
        ValueError
            For a plan of another shape or outside the action bounds, or a width that is not > 0.
        """
        plan = np.asarray(plan, dtype=np.float64)
        if plan.shape != (self.horizon, self.action_dim):
            raise ValueError(f"plan must be ({self.horizon}, {self.action_dim}), got {plan.shape}")
        if not np.isfinite(plan).all() or (plan < self.low).any() or (plan > self.high).any():
            raise ValueError("plan must be finite and inside the action bounds")
        if isinstance(width, bool) or not isinstance(width, (int, float)) or not (0 < width < math.inf):
            raise ValueError(f"width must be a number > 0, got {width!r}")
        if self.refit == "uniform":
            self.lower = np.clip(plan - width, self.low, self.high)
            self.upper = np.clip(plan + width, self.low, self.high)
        else:
            self.mean, self.std = plan.copy(), np.full_like(plan, float(width))
        self._first = plan.copy()

    @classmethod
    def from_settings(
        cls,
        settings: CEMSettings,
        action_space: Any,
        seed: int | np.random.Generator | None = None,
        min_std: float = 0.0,
        restarts: int = 1,
    ) -> CEM:
        """A CEM over plans of ``settings.horizon`` actions of ``action_space`` (a ``Box``: its shape
        and bounds), with ``settings``' budget and refit (``action_repeat`` is the rollout's, not
        the planner's), run ``restarts`` times."""
        if len(action_space.shape) != 1:
            raise ValueError(f"the action space must be 1-D (a Box of shape (act_dim,)), got {action_space}")
        return cls(
            action_dim=action_space.shape[0],
            horizon=settings.horizon,
            num_plans=settings.num_plans,
            elite_fraction=settings.elite_fraction,
            iterations=settings.iterations,
            refit=settings.refit,
            widening=settings.widening,
            min_std=min_std,
            low=action_space.low,
            high=action_space.high,
            seed=seed,
            restarts=restarts,
        )

    @property
    def total_iterations(self) -> int:
        """The rounds :meth:`optimize` runs: ``iterations`` x ``restarts``."""
        return self.iterations * self.restarts

    def ask(self) -> np.ndarray:
        """Sample ``num_plans`` plans, (num_plans, horizon, action_dim), inside the bounds."""
        shape = (self.num_plans, self.horizon, self.action_dim)
        if self.mean is None:
            plans = self.rng.uniform(self.lower, self.upper, size=shape)
        else:
            assert self.std is not None  # the Gaussian refit sets mean and std together
            plans = np.clip(self.rng.normal(self.mean, self.std, size=shape), self.low, self.high)
        if self._first is not None:
            plans[0], self._first = self._first, None
        return plans

    def tell(self, plans: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """Refit to the elites of ``plans`` (P, horizon, action_dim) by ``scores`` (P,); returns elites.

        NaN scores rank lowest; ``-inf`` (a degenerate split) is a valid, worst score.
        """
        plans = np.asarray(plans, dtype=np.float64)
        scores = np.asarray(scores, dtype=np.float64)
        if plans.ndim != 3 or plans.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(f"plans must be (P, {self.horizon}, {self.action_dim}), got {plans.shape}")
        if scores.shape != (plans.shape[0],):
            raise ValueError(f"scores must be ({plans.shape[0]},), got {scores.shape}")
        ranked = np.where(np.isnan(scores), -np.inf, scores)
        # Stable sort: ties keep sampling order, so results do not depend on sort internals.
        order = np.argsort(-ranked, kind="stable")
        elites = plans[order[: self.num_elites]]
        if ranked[order[0]] > self.best_score or self.best_plan is None:
            self.best_score, self.best_plan = float(ranked[order[0]]), plans[order[0]].copy()
        if self.refit == "uniform":
            top, bottom = elites.max(axis=0), elites.min(axis=0)
            spread = top - bottom
            self.lower = np.clip(top - self.widening * spread, self.low, self.high)
            self.upper = np.clip(bottom + self.widening * spread, self.low, self.high)
        else:
            self.mean, self.std = elites.mean(axis=0), elites.std(axis=0) + self.min_std
        return elites

    def state_dict(self) -> dict[str, Any]:
        """The search's whole state as JSON-ready data (:meth:`load_state_dict` restores it): the
        generator's state, the sampling distribution and the best plan so far."""

        def array(a: np.ndarray | None) -> list[Any] | None:
            return None if a is None else a.tolist()

        return {
            "rng": self.rng.bit_generator.state,
            "lower": array(self.lower),
            "upper": array(self.upper),
            "mean": array(self.mean),
            "std": array(self.std),
            "best_plan": array(self.best_plan),
            "best_score": self.best_score if math.isfinite(self.best_score) else None,
            "first": array(self._first),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue the search saved by :meth:`state_dict` (of a CEM with the same settings)."""

        def array(a: list[Any] | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a, dtype=np.float64)

        self.rng.bit_generator.state = state["rng"]
        # The uniform bounds are always there (state_dict never saves None for them).
        self.lower = np.asarray(state["lower"], dtype=np.float64)
        self.upper = np.asarray(state["upper"], dtype=np.float64)
        self.mean, self.std = array(state["mean"]), array(state["std"])
        self.best_plan = array(state["best_plan"])
        self.best_score = -math.inf if state["best_score"] is None else float(state["best_score"])
        self._first = array(state["first"])

    def optimize(
        self,
        objective: Callable[[np.ndarray], np.ndarray],
        callback: Callable[[int, dict[str, float]], None] | None = None,
        history: list[dict[str, float]] | None = None,
    ) -> CEMResult:
        """Run ``iterations`` rounds of ask -> ``objective(plans) -> scores (P,)`` -> tell, ``restarts``
        times (each restart samples uniformly over the action bounds again; the best plan is the
        best of all rounds).

        ``history``: the entries of the iterations already run (a search restored with
        :meth:`load_state_dict`); the search continues after them and appends to the list.
        """
        history = [] if history is None else history
        for iteration in range(len(history), self.total_iterations):
            if iteration and iteration % self.iterations == 0:
                self.lower, self.upper = self.low.copy(), self.high.copy()
                self.mean = self.std = None
            plans = self.ask()
            scores = np.asarray(objective(plans), dtype=np.float64)
            elites = self.tell(plans, scores)
            ranked = np.sort(np.where(np.isnan(scores), -np.inf, scores))[::-1]
            entry = {
                "iteration": iteration,
                "best": float(ranked[0]),
                "elite_mean": float(ranked[: len(elites)].mean()),
                "best_so_far": self.best_score,
            }
            history.append(entry)
            if callback is not None:
                callback(iteration, entry)
        if self.best_plan is None:  # a full history passed to a search that was not restored
            raise ValueError(
                f"history already holds all {self.total_iterations} iterations but this search has no "
                "best plan: restore the search's state with load_state_dict first"
            )
        return CEMResult(best_plan=self.best_plan.copy(), best_score=self.best_score, history=history)
