"""Tasks in a registry, factors read from the classes, and a new task as one module plus one row."""

from __future__ import annotations

import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cc_envs
import registrations
from cc_agents.cli import main
from cc_envs.core import FactorDeclaration, describe_env, factors_of
from cc_envs.manipulation import BlockTask, describe_task, get_task, register_task, registered_tasks, tasks

ALL_IDS = list(registrations.ENV_TABLE)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_declared_factors_are_those_of_a_built_env(env_id: str) -> None:
    declared = factors_of(env_id)
    assert isinstance(declared, FactorDeclaration)
    env = gym.make(env_id)
    base = env.unwrapped
    assert declared.factor_space == base.factor_space
    assert declared.training_space == base.training_space
    assert [dict(f) for f in declared.experiment_grid] == base.experiment_grid()
    env.close()


def test_declared_factors_follow_the_arguments() -> None:
    assert factors_of("CausalMass-v0", task="size_mass").factor_space.names == ("mass", "size")
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        factors_of("CausalMass-v0", task="nope")


def test_every_built_in_task_is_registered_and_described() -> None:
    registered = registered_tasks()
    for env_id in ALL_IDS:
        kwargs = gym.spec(env_id).kwargs
        if gym.spec(env_id).entry_point == registrations.TRIFINGER_ENV:
            task = registered[kwargs["task"]]
            assert get_task(kwargs["task"]) is task
            assert describe_env(env_id) == describe_task(task)
    assert describe_task(registered["mass"]) == "TriFinger + cube; factors: mass 0.1-0.5 kg (grid: 5)"
    assert describe_task(registered["stacking_tower"]).startswith("TriFinger + 2 cubes: stack a tower")
    assert describe_env("CausalHopper-v0") == (
        "Gymnasium Hopper-v5 (whole-body mass); factors: mass_scale 0.5-1.5 x default (grid: 10)"
    )


def test_the_registry_refuses_a_second_task_under_a_taken_name() -> None:
    mass = get_task("mass")
    assert register_task(mass) is mass  # the same task again: a no-op
    with pytest.raises(ValueError, match="already registered as 'mass'"):
        register_task(BlockTask(name="mass", varied=("size",), grid={"size": (0.05,)}))
    with pytest.raises(TypeError, match="takes a BlockTask"):
        register_task("mass")  # type: ignore[arg-type]
    assert get_task("mass") is mass


def test_the_env_list_builds_no_simulator(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``causal-curiosity envs`` reads every ID's factors and grid from its class: building any
    simulator (pybullet scene, MuJoCo model, dm_control suite, the pendulum) would fail here."""
    import dm_control.suite
    import mujoco

    from cc_envs.classic.pendulum import CausalPendulumEnv
    from cc_envs.manipulation.pybullet_scene import PybulletScene

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a simulator was built")

    monkeypatch.setattr(PybulletScene, "__init__", refuse)
    monkeypatch.setattr(mujoco.MjModel, "from_xml_path", refuse)
    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", refuse)
    monkeypatch.setattr(dm_control.suite, "load", refuse)
    monkeypatch.setattr(CausalPendulumEnv, "__init__", refuse)
    assert main(["envs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["id", "causal", "factors"]
    rows = {line.split()[0]: line for line in lines[1:]}
    assert set(rows) == set(ALL_IDS)
    for env_id in ALL_IDS:
        grid = len(factors_of(env_id).experiment_grid)
        assert f"  {grid}  " in rows[env_id] and rows[env_id].endswith(describe_env(env_id))


NEW_TASK_MODULE = '''
"""A task outside the package: a cube whose friction is the causal factor."""
from cc_envs.manipulation.tasks import BlockTask, register_task

SLIDE = register_task(
    BlockTask(
        name="slide",
        varied=("friction",),
        grid={"friction": (0.3, 0.6, 0.9)},
        training_range={"friction": (0.3, 0.9)},
        summary="a cube of three frictions",
    )
)
'''


def test_a_new_task_is_one_module_plus_one_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "slide_task.py").write_text(textwrap.dedent(NEW_TASK_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(tasks, "_REGISTRY", dict(tasks._REGISTRY))  # forget the task afterwards
    monkeypatch.setitem(
        registrations.ENV_TABLE,
        "CausalSlide-v0",
        registrations.trifinger("slide_task:slide", max_episode_steps=40),
    )
    monkeypatch.delitem(gym.registry, "CausalSlide-v0", raising=False)
    registrations.register_envs()
    try:
        env = gym.make("CausalSlide-v0", factors={"friction": 0.6})
        base = env.unwrapped
        assert base.factor_space.names == ("friction",) and base.factors == {"friction": 0.6}
        assert base.episode_steps == 40 and base.task.name == "slide"
        env.close()
        # In this process only: the row is patched in here, so worker processes would not know the ID
        # (a row in registrations.py, which every process imports, would be).
        factors = [{"friction": 0.3}, {"friction": 0.9}]
        population = gym.make_vec(
            "CausalSlide-v0", vectorization_mode="vector_entry_point", factors=factors, workers=1
        )
        assert isinstance(population, cc_envs.Population)
        assert [f["friction"] for f in population.factors] == [0.3, 0.9]
        trajectories = population.rollout(np.zeros((1, 2, 9)), 5)
        assert trajectories.observations.shape[:3] == (1, 2, 10)
        population.close()
        assert main(["envs"]) == 0
        row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("CausalSlide-v0")]
        assert len(row) == 1 and row[0].endswith(
            "TriFinger + cube: a cube of three frictions; factors: friction 0.3-0.9 (grid: 3)"
        )
    finally:
        gym.registry.pop("CausalSlide-v0", None)
