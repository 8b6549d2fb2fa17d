"""The causal-env contract: what every environment of this suite is, and how to add one.

A causal env is a Gymnasium env whose dynamics depend on named, hidden *causal factors* (block
mass, size and shape; a walker's mass) that a user can read and intervene on. Everything else in
the suite -- populations, the rollout engine, the curiosity reward, discovery and inference -- is
written against :class:`CausalEnv` and nothing else.

Adding a causal env
-------------------
Subclass :class:`CausalEnv` *before* the Gymnasium class (``class MyEnv(CausalEnv, gym.Env)`` or
``class MyEnv(CausalEnv, SomeMujocoEnv)``), then:

In ``__init__``
    set ``self.factor_space`` (a :class:`~cc_envs.factors.FactorSpace`, unless the class has one),
    ``self.observation_slices`` (name -> slice of every observation part), the usual Gymnasium
    spaces, and call :meth:`CausalEnv._init_factors` with the ``factors`` kwarg once the simulator
    exists. Take every argument as a keyword: the constructor's arguments are recorded by
    :meth:`CausalEnv.__new__` and replayed when the env is pickled or copied.

Override
    Each hook has one kind; override it in that kind (defaults in :class:`CausalEnv`).

    Methods:

    - :meth:`_apply_factors` (required): push changed factor values into the simulator;
    - :meth:`experiment_grid` (required): the default population, one factor dict per env;
    - :meth:`_get_sim_state` / :meth:`_set_sim_state` (required for pickling and copying): the
      simulator's complete state as picklable data, and its exact restoration in a fresh env
      built with the same arguments and factors (the next steps must be bit-identical);
    - :meth:`rest_action` (optional; default: the middle of the action space).

    Class data (a class attribute, never set on an instance):

    - :attr:`reset_option_names` (optional; default none): the reset options besides
      ``"factors"`` that the env takes.

    Class methods, taking the constructor's keyword arguments (the ID's registered kwargs with the
    caller's over them) and building no simulator:

    - :meth:`declare_factors` (default: builds the env once; every env of the suite overrides it):
      the factor space, training space and experiment grid, for ``causal-curiosity envs`` and
      :func:`factors_of`;
    - :meth:`describe` (optional; default the factors and the size of the grid): one line on the
      env, for ``causal-curiosity envs``;
    - :meth:`batched_rollout_for` (optional; default None): a :data:`BatchedRollout` that rolls
      many envs built with these arguments out in one call (MuJoCo's ``mujoco.rollout``); the
      rollout engine uses it where it is not None.

    Read-only instance properties, which may depend on the constructor's arguments (compute the
    value in ``__init__``, keep it in a private attribute if needed, and override the property:
    never a class attribute or an assignment to the instance):

    - :attr:`training_space` (optional; default :attr:`factor_space`);
    - :attr:`default_curiosity_features` (optional; default every observation part);
    - :attr:`derived_features` (optional; default none: an empty read-only mapping);
    - :attr:`experiment_defaults` (optional; default the paper's :class:`CEMSettings`);
    - :attr:`factor_relations` (optional; default none: an empty read-only mapping).

In ``reset`` and ``step``
    call :meth:`_reset_options` with ``options`` (it applies ``{"factors": {...}}`` and rejects
    unknown options), check actions with :meth:`_check_action` (or an equivalent check on a hot
    path) and put :meth:`_factor_info` into every ``info``.

Every experiment starts its envs from one common state: a causal env has no reset noise by
default, so that the factors are the only difference between the envs of a population.

Simulators
----------
An env family on more than one simulator keeps its task logic in one class above a simulator
seam and takes a ``simulator`` argument; the TriFinger envs do (``"pybullet"``, ``"mujoco"``;
:mod:`cc_envs.manipulation.scene`, where a new simulator registers). A class attribute
``simulator`` holds the default, :func:`simulator_of` reads it for an ID and its kwargs, trees
record it, and inference refuses a tree of another simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from cc_envs.checks import check_int
from cc_envs.factors import FactorSpace, FactorValue
from cc_envs.features import DerivedFeature

FactorRelation = Callable[[Mapping[str, FactorValue]], FactorValue]
"""``f(factors) -> value``: a quantity of a factor dict that a split may follow (see
:attr:`CausalEnv.factor_relations`)."""
BatchedRollout = Callable[[Sequence[gym.Env], np.ndarray, int, int], "np.ndarray | None"]
"""``f(envs, plans (P, H, act_dim), action_repeat, threads) -> (P, N, H x repeat, obs_dim)`` or None
where the fast path does not apply to these envs (the generic path is used then)."""


@dataclass(frozen=True)
class CEMSettings:
    """The shape of an experiment and the CEM budget that searches for it.

    The defaults are the paper's (appendix: horizon 6, 30 plans per iteration, the top 10 % refit,
    10 iterations); envs declare their own in :attr:`CausalEnv.experiment_defaults` (TriFinger:
    the paper's code, 6 actions held 33 steps; MuJoCo walkers: the paper's MuJoCo code, 10 actions
    held 5 steps, 10 plans, one iteration).

    Attributes
    ----------
    horizon
        Actions per plan.
    action_repeat
        Env steps each action is held.
    num_plans
        Plans sampled per CEM iteration (at least 2: a refit needs a spread).
    elite_fraction
        Fraction of the plans the distribution is refit to (at least 2 are kept).
    iterations
        CEM iterations.
    refit
        ``"uniform"`` (bounds around the elites) or ``"gaussian"`` (their mean and spread).
    widening
        Uniform refit: new bounds ``[max - w r, min + w r]`` around the elites' range r (w >= 0.5);
        ``"paper"`` for the paper's code, w = (n + 2) / n. 1.35 keeps exploring over 10 iterations
        and converges (see :mod:`cc_agents.cem`).
    """

    horizon: int = 6
    action_repeat: int = 1
    num_plans: int = 30
    elite_fraction: float = 0.1
    iterations: int = 10
    refit: str = "uniform"
    widening: float | str = 1.35

    def __post_init__(self) -> None:
        for name, least in (("horizon", 1), ("action_repeat", 1), ("num_plans", 2), ("iterations", 1)):
            check_int(name, getattr(self, name), least)
        fraction = self.elite_fraction
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
            raise ValueError(f"elite_fraction must be a number in (0, 1], got {fraction!r}")
        if self.refit not in ("uniform", "gaussian"):
            raise ValueError(f"unknown refit {self.refit!r}; choose 'uniform' or 'gaussian'")
        w = self.widening
        if w != "paper" and not (
            isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0.5
        ):
            raise ValueError(f"widening must be a number >= 0.5 or 'paper', got {w!r}")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The names of the settings, in order."""
        return tuple(f.name for f in fields(cls))

    def updated(self, **values: Any) -> CEMSettings:
        """A copy with ``values`` (None values are ignored); ``ValueError`` for unknown names."""
        unknown = sorted(set(values) - set(self.field_names()))
        if unknown:
            raise ValueError(f"unknown CEM setting(s) {unknown}; known: {list(self.field_names())}")
        return replace(self, **{k: v for k, v in values.items() if v is not None})


@dataclass(frozen=True)
class FactorDeclaration:
    """What an env class says about its causal factors for given constructor arguments, read without
    building a simulator (:meth:`CausalEnv.declare_factors`, :func:`factors_of`).

    Attributes
    ----------
    factor_space
        The causal factors and the values the simulator accepts (the env's ``factor_space``).
    training_space
        The factors restricted to the range the paper trained on (the env's ``training_space``).
    experiment_grid
        The default population, one factor dict per env (the env's ``experiment_grid()``).
    """

    factor_space: FactorSpace
    training_space: FactorSpace
    experiment_grid: tuple[Mapping[str, FactorValue], ...]

    def describe(self) -> str:
        """``"factors: mass 0.1-0.5 kg, size 0.05-0.1 m (grid: 30)"``: the training ranges (choices
        of categorical factors) and the size of the grid."""
        parts = []
        for factor in self.training_space:
            if factor.choices is not None:
                parts.append(f"{factor.name} {'/'.join(str(c) for c in factor.choices)}")
            else:
                unit = f" {factor.unit}" if factor.unit else ""
                parts.append(f"{factor.name} {factor.low:g}-{factor.high:g}{unit}")
        return f"factors: {', '.join(parts)} (grid: {len(self.experiment_grid)})"


def factors_of(env_id: str, **kwargs: Any) -> FactorDeclaration:
    """The :class:`FactorDeclaration` of a registered ID made with ``kwargs``, from its entry point's
    class (:meth:`CausalEnv.declare_factors`): no simulator is built for the suite's envs.

    Raises
    ------
    ValueError
        If the ID's entry point is not a causal env.
    """
    spec = gym.spec(env_id)
    return _causal_class(env_id).declare_factors(**{**spec.kwargs, **kwargs})


def simulator_of(env_id: str, **kwargs: Any) -> str | None:
    """The simulator an env of ``env_id`` made with ``kwargs`` runs on: the ``simulator`` argument
    (the ID's registered kwargs with ``kwargs`` over them), else its class's default (the TriFinger
    envs: ``"pybullet"``); None for envs with one simulator (the walkers, the pendulum)."""
    merged = {**gym.spec(env_id).kwargs, **kwargs}
    default = getattr(_causal_class(env_id), "simulator", None)
    simulator = merged.get("simulator", default)
    return None if simulator is None else str(simulator)


def _causal_class(env_id: str) -> type[CausalEnv]:
    """The causal-env class a registered ID's entry point names (imported, not built)."""
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    entry_point = spec.entry_point
    if entry_point is not None:
        creator: object = entry_point if callable(entry_point) else load_env_creator(entry_point)
        if isinstance(creator, type) and issubclass(creator, CausalEnv):
            return creator
    raise ValueError(f"{env_id}'s entry point {entry_point!r} is not a causal env")


def describe_env(env_id: str) -> str:
    """One line on a registered ID, without building it: the row's ``summary`` in
    :data:`registrations.ENV_TABLE` (if any), then the class's :meth:`CausalEnv.describe`."""
    import registrations

    text = _causal_class(env_id).describe(**gym.spec(env_id).kwargs)
    summary = registrations.ENV_TABLE.get(env_id, {}).get("summary")
    return f"{summary}; {text}" if summary else text


_NO_DERIVED_FEATURES: Mapping[str, DerivedFeature] = MappingProxyType({})
_NO_RELATIONS: Mapping[str, FactorRelation] = MappingProxyType({})
_PAPER_EXPERIMENT = CEMSettings()


class CausalEnv:
    """Mixin that makes a Gymnasium env a causal env (see the module docstring for the recipe).

    Public API (what populations, wrappers, discovery and users rely on)
    --------------------------------------------------------------------
    factor_space
        :class:`~cc_envs.factors.FactorSpace` of the causal factors and the values the simulator
        accepts.
    factors
        Current factor values (a copy).
    set_factors(**values)
        A do()-intervention that lasts across resets until changed; ``ValueError`` names a bad
        factor or value and changes nothing.
    reset(options={"factors": {...}})
        Intervenes, then resets; ``info["factors"]`` (reset and step) carries the ground truth.
    training_space
        (property) The factor space restricted to the range the paper trained on.
    experiment_grid()
        The default population (the paper's grid), one factor dict per env.
    observation_slices
        Name -> slice of every part of the observation vector.
    derived_features
        (property) Name -> ``f(observations, observation_slices)`` for features computed from
        observations.
    default_curiosity_features
        (property) Observation parts (or derived features) the curiosity reward compares by
        default.
    rest_action()
        The action that leaves the env still after a reset (a no-op for experiments and tests).
    experiment_defaults
        (property) :class:`CEMSettings` of this env's experiments.
    factor_relations
        (property) Name -> ``f(factors) -> value``: quantities of a factor dict that a split may
        follow rather than one factor (StackingTower: which block is the heavier); the node
        reports judge a split's alignment with these too.
    reset_option_names
        (class data) The reset options besides ``"factors"`` that the env takes.
    declare_factors(**kwargs), describe(**kwargs)
        (class methods) The :class:`FactorDeclaration` and the one-line description of an env
        built with ``kwargs``, without building one.
    batched_rollout_for(**kwargs)
        (class method) None, or a :data:`BatchedRollout` for the rollout engine that rolls envs
        built with ``kwargs`` out in one call.

    The module docstring says which of these an env overrides, and how.

    Pickling and copying
    --------------------
    ``pickle`` and ``copy.deepcopy`` give an independent env with its own simulator: it is rebuilt
    from the recorded constructor arguments, given the same factors, random generator, spec and
    simulator state, so it continues the episode bit-identically, and closing either leaves the
    other working.
    """

    factor_space: FactorSpace
    observation_slices: dict[str, slice]
    _factors: dict[str, FactorValue]
    _init_arguments: tuple[tuple[Any, ...], dict[str, Any]]

    def __new__(cls, *args: Any, **kwargs: Any) -> CausalEnv:
        self = super().__new__(cls)
        # The constructor's arguments, replayed by __setstate__ (Gymnasium's EzPickle records the
        # Gymnasium parent's arguments instead, which a subclass's __init__ does not take).
        self._init_arguments = (args, dict(kwargs))
        return self

    # -- factors -----------------------------------------------------------------------------------
    @property
    def factors(self) -> dict[str, FactorValue]:
        """Current values of the causal factors (a copy)."""
        return dict(self._factors)

    def set_factors(self, **values: FactorValue) -> None:
        """Intervene on causal factors: ``do(factor = value)``, lasting across resets until changed.

        Raises
        ------
        ValueError
            Naming the factor and its allowed range, for an unknown factor, a wrong type, NaN or an
            out-of-range value. Nothing is changed then.
        """
        new = self.factor_space.validate(values, partial=True)
        self._factors.update(new)
        self._apply_factors(new)

    def _init_factors(self, factors: Mapping[str, FactorValue] | None) -> dict[str, FactorValue]:
        """Set every factor to its default, overridden by ``factors`` (validated); returns them.

        Does not call :meth:`_apply_factors`: the env builds its simulator from :attr:`factors`.
        """
        given = self.factor_space.validate(factors or {}, partial=True)
        self._factors = {**self.factor_space.default, **given}
        return self.factors

    def _apply_factors(self, changed: Mapping[str, FactorValue]) -> None:
        """Push the ``changed`` factor values (already in :attr:`factors`) into the simulator."""
        raise NotImplementedError

    def _reset_options(self, options: Mapping[str, Any] | None) -> dict[str, Any]:
        """Apply ``options["factors"]``; returns the other options the env declares it takes.

        Raises
        ------
        ValueError
            For an option that is neither ``"factors"`` nor in :attr:`reset_option_names`.
        """
        options = dict(options or {})
        factors = options.pop("factors", None)
        unknown = sorted(set(options) - set(self.reset_option_names))
        if unknown:
            supported = ["factors", *self.reset_option_names]
            raise ValueError(f"unknown reset option(s) {unknown}; supported: {supported}")
        if factors is not None:
            if not isinstance(factors, Mapping):
                raise ValueError(f"reset option 'factors' must be a dict, got {factors!r}")
            self.set_factors(**factors)
        return options

    reset_option_names: ClassVar[tuple[str, ...]] = ()
    """Reset options besides ``"factors"`` that the env takes (class data: the same for every
    instance)."""

    def _check_action(self, action: Any) -> np.ndarray:
        """``action`` as float64; ``ValueError`` for a shape other than the action space's or NaN/inf
        (simulators go on silently with them)."""
        a = np.asarray(action, dtype=np.float64)
        shape = self.action_space.shape  # type: ignore[attr-defined]
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite (no NaN or inf), got {a}")
        return a

    def _factor_info(self) -> dict[str, Any]:
        """The ``info`` entries every reset and step carry."""
        return {"factors": dict(self._factors)}

    @property
    def training_space(self) -> FactorSpace:
        """The causal factors restricted to the paper's training range (default: all of them)."""
        return self.factor_space

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The default population of experiments, one factor dict per env."""
        raise NotImplementedError

    @classmethod
    def declare_factors(cls, **kwargs: Any) -> FactorDeclaration:
        """The factor space, training space and experiment grid of an env built with ``kwargs``.

        Override it where these are data of the class or of its arguments (every env of this suite
        does), so that they can be read without a simulator: ``causal-curiosity envs`` and
        :func:`factors_of` use it. This default builds the env, reads them and closes it.
        """
        env = cls(**kwargs)
        try:
            return FactorDeclaration(env.factor_space, env.training_space, tuple(env.experiment_grid()))
        finally:
            env.close()  # type: ignore[attr-defined]

    @classmethod
    def describe(cls, **kwargs: Any) -> str:
        """One line on an env built with ``kwargs`` (default: its factors and grid,
        :meth:`FactorDeclaration.describe`); ``causal-curiosity envs`` prints it."""
        return cls.declare_factors(**kwargs).describe()

    @classmethod
    def batched_rollout_for(cls, **kwargs: Any) -> BatchedRollout | None:
        """The fast path of the rollout engine for envs of this class built with ``kwargs`` (the
        ID's registered kwargs with the caller's over them): a :data:`BatchedRollout` that rolls
        many of them out in one call, or None (the default) for the generic path, step by step.

        Override it where the simulator can roll many envs out at once (MuJoCo's
        ``mujoco.rollout``); it may depend on the arguments (``simulator=``) but builds no env.
        """
        return None

    @property
    def default_curiosity_features(self) -> tuple[str, ...]:
        """Features the curiosity reward compares by default (default: the whole observation)."""
        return tuple(self.observation_slices)

    @property
    def derived_features(self) -> Mapping[str, DerivedFeature]:
        """Name -> ``f(observations, observation_slices)``: features computed from observations
        (default: none)."""
        return _NO_DERIVED_FEATURES

    @property
    def experiment_defaults(self) -> CEMSettings:
        """The shape of this env's experiments and the CEM budget (default: the paper's)."""
        return _PAPER_EXPERIMENT

    @property
    def factor_relations(self) -> Mapping[str, FactorRelation]:
        """Name -> ``f(factors) -> value``: quantities of a factor dict that a split may follow
        rather than one factor (default: none)."""
        return _NO_RELATIONS

    def rest_action(self) -> np.ndarray:
        """The action that leaves the env still after a reset (default: the middle of the action
        space, zero torque for torque-controlled bodies)."""
        space = self.action_space  # type: ignore[attr-defined]
        return ((space.low + space.high) / 2).astype(space.dtype)

    # -- pickling and copying ------------------------------------------------------------------------
    def _get_sim_state(self) -> Any:
        """The simulator's complete state as picklable data."""
        raise NotImplementedError(f"{type(self).__name__} does not support pickling or copying")

    def _set_sim_state(self, state: Any) -> None:
        """Restore a state from :meth:`_get_sim_state` (the env has the same arguments and factors)."""
        raise NotImplementedError(f"{type(self).__name__} does not support pickling or copying")

    def __getstate__(self) -> dict[str, Any]:
        return {
            "init_arguments": self._init_arguments,
            "factors": self.factors,
            "np_random": getattr(self, "_np_random", None),
            "np_random_seed": getattr(self, "_np_random_seed", None),
            "spec": getattr(self, "spec", None),
            "sim": self._get_sim_state(),
        }

    def __setstate__(self, state: Mapping[str, Any]) -> None:
        args, kwargs = state["init_arguments"]
        self._init_arguments = (args, dict(kwargs))
        self.__init__(*args, **kwargs)  # type: ignore[misc]
        self.set_factors(**state["factors"])
        self._np_random = state["np_random"]
        self._np_random_seed = state["np_random_seed"]
        self.spec = state["spec"]
        self._set_sim_state(state["sim"])
