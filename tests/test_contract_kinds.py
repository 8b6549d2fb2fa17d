"""The kinds of the contract's hooks (cc_envs/core.py's manual) on every registered ID's class, and
the batched-rollout hook, which may depend on an env's arguments, as the rollout engine uses it."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401  (registers the IDs)
import registrations
from cc_envs import make_population
from cc_envs.classic.pendulum import CausalPendulumEnv, pendulum_batched_rollout
from cc_envs.core import BatchedRollout, CausalEnv, CEMSettings, _causal_class
from cc_envs.factors import FactorSpace
from cc_envs.locomotion.walkers import mujoco_batched_rollout
from cc_envs.rollout import RolloutEngine

ALL_IDS = list(registrations.ENV_TABLE)
CLASSES = sorted({_causal_class(i) for i in ALL_IDS}, key=lambda c: f"{c.__module__}.{c.__qualname__}")

CLASS_DATA, CLASS_METHOD, PROPERTY = "class data", "class method", "read-only property"
HOOKS = {
    "reset_option_names": CLASS_DATA,
    "declare_factors": CLASS_METHOD,
    "describe": CLASS_METHOD,
    "batched_rollout_for": CLASS_METHOD,
    "training_space": PROPERTY,
    "default_curiosity_features": PROPERTY,
    "derived_features": PROPERTY,
    "experiment_defaults": PROPERTY,
    "factor_relations": PROPERTY,
}
"""Every hook of the contract and its kind (the manual in cc_envs/core.py's module docstring)."""

WALKER_IDS = ["CausalHopper-v0", "CausalHalfCheetah-v0", "CausalWalker2d-v0", "CausalAnt-v0"]


def _kind(attribute: object) -> str:
    if isinstance(attribute, property):
        return PROPERTY if attribute.fset is None and attribute.fdel is None else "settable property"
    if isinstance(attribute, classmethod):
        return CLASS_METHOD
    if isinstance(attribute, staticmethod) or inspect.isfunction(attribute):
        return "method"
    return CLASS_DATA


def test_the_contract_declares_every_hook_with_a_default() -> None:
    assert {name: _kind(inspect.getattr_static(CausalEnv, name)) for name in HOOKS} == HOOKS
    assert CausalEnv.reset_option_names == ()
    assert CausalEnv.batched_rollout_for() is None
    assert not hasattr(CausalEnv, "batched_rollout")  # replaced by batched_rollout_for


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_every_class_keeps_the_kind_of_every_hook(cls: type[CausalEnv]) -> None:
    """Wherever a class in the MRO defines a hook, it is of the declared kind: no class attribute
    shadows a property or a class method, and no hook is turned into another kind."""
    for name, kind in HOOKS.items():
        assert _kind(inspect.getattr_static(cls, name)) == kind, f"{cls.__name__}.{name}"
        for klass in cls.__mro__:
            if name in vars(klass):
                assert _kind(vars(klass)[name]) == kind, f"{klass.__qualname__}.{name}"
    names = cls.reset_option_names
    assert isinstance(names, tuple) and all(isinstance(n, str) for n in names)
    assert not hasattr(cls, "batched_rollout")


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_instances_read_the_hooks_and_set_none_of_them(env_id: str) -> None:
    env = gym.make(env_id)
    base = env.unwrapped
    try:
        assert isinstance(base, CausalEnv)
        assert not set(HOOKS) & set(vars(base)), "a hook assigned to the instance"
        assert isinstance(base.training_space, FactorSpace)
        assert isinstance(base.experiment_defaults, CEMSettings)
        for mapping in (base.derived_features, base.factor_relations):
            assert isinstance(mapping, MappingProxyType)  # read-only: no env's state to mutate
            assert all(isinstance(k, str) and callable(f) for k, f in mapping.items())
        features = base.default_curiosity_features
        assert isinstance(features, tuple) and features
        assert set(features) <= set(base.observation_slices) | set(base.derived_features)
        for name, kind in HOOKS.items():
            if kind == PROPERTY:
                with pytest.raises(AttributeError):
                    setattr(base, name, getattr(base, name))
        declared = type(base).declare_factors(**gym.spec(env_id).kwargs)
        assert declared.training_space == base.training_space
    finally:
        env.close()


def test_the_defaults_of_the_mappings_are_immutable_and_shared_by_no_one() -> None:
    env = gym.make("CausalHopper-v0")  # overrides neither
    try:
        base = env.unwrapped
        for mapping in (base.derived_features, base.factor_relations):
            assert mapping == {}
            with pytest.raises(TypeError):
                mapping["x"] = len  # type: ignore[index]
    finally:
        env.close()


@pytest.mark.parametrize("env_id", WALKER_IDS)
def test_walkers_declare_their_batched_rollout_and_the_engine_uses_it(env_id: str) -> None:
    cls = _causal_class(env_id)
    assert cls.batched_rollout_for(**gym.spec(env_id).kwargs) is mujoco_batched_rollout
    engine = RolloutEngine(env_id, {}, workers=2)
    try:
        assert engine.backend == "batched"
    finally:
        engine.close()


def test_the_pendulum_declares_its_batched_rollout() -> None:
    kwargs = gym.spec("CausalPendulum-v0").kwargs
    assert CausalPendulumEnv.batched_rollout_for(**kwargs) is pendulum_batched_rollout
    assert _causal_class("CausalMass-v0").batched_rollout_for(task="mass") is None


class _ArgumentPendulum(CausalPendulumEnv):
    """A pendulum whose batched rollout depends on its ``batched`` argument; records the calls."""

    calls: ClassVar[list[dict[str, Any]]] = []

    def __init__(self, batched: bool = False, **kwargs: Any) -> None:
        super().__init__(**kwargs)

    @classmethod
    def batched_rollout_for(cls, **kwargs: Any) -> BatchedRollout | None:
        cls.calls.append(dict(kwargs))
        return pendulum_batched_rollout if kwargs.get("batched") else None


ARGUMENT_ID = "ArgumentPendulumForContract-v0"


@pytest.fixture
def argument_pendulum() -> Any:
    gym.register(ARGUMENT_ID, entry_point=_ArgumentPendulum, kwargs={"g": 9.0}, max_episode_steps=200)
    _ArgumentPendulum.calls.clear()
    try:
        yield _ArgumentPendulum.calls
    finally:
        del gym.registry[ARGUMENT_ID]


def _calls_with(calls: list[Mapping[str, Any]], batched: bool) -> list[Mapping[str, Any]]:
    return [c for c in calls if c == {"g": 9.0, "batched": batched}]


def test_the_engine_asks_the_hook_with_the_ids_kwargs_and_the_populations(argument_pendulum: Any) -> None:
    """The backend follows the env's arguments (registered kwargs with the population's over them),
    and the executor's tasks ask the hook the same way, where they run; results are identical."""
    calls = argument_pendulum
    factors = [{"length": 0.75}, {"length": 1.5}, {"length": 1.0, "mass": 2.0}]
    plans = np.random.default_rng(5).uniform(-2, 2, size=(3, 4, 1))
    batched = make_population(ARGUMENT_ID, factors=factors, workers=1, batched=True)
    generic = make_population(ARGUMENT_ID, factors=factors, workers=1, batched=False)
    try:
        assert (batched.engine.backend, generic.engine.backend) == ("batched", "local")
        assert _calls_with(calls, True) and _calls_with(calls, False)
        fast = batched.rollout(plans, action_repeat=3).observations
        slow = generic.rollout(plans, action_repeat=3).observations
    finally:
        batched.close()
        generic.close()
    np.testing.assert_array_equal(fast, slow)
    calls.clear()
    with ThreadPoolExecutor(2) as pool:
        remote = make_population(ARGUMENT_ID, factors=factors, workers=2, executor=pool, batched=True)
        try:
            assert remote.engine.backend == "executor"
            np.testing.assert_array_equal(remote.rollout(plans, action_repeat=3).observations, fast)
        finally:
            remote.close()
    assert len(_calls_with(calls, True)) == 2  # one per task, in the task
