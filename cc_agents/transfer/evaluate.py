"""Evaluate a saved transfer run zero-shot on given factor sets (``causal-curiosity evaluate``).

:func:`load_run` rebuilds what a finished run (:func:`~cc_agents.transfer.train_agent`'s folder)
evaluates with: its settings (``config.json``), the setup with the run's ``env_kwargs``, the model
(``model.zip``), the causal agent's tree (``tree.json``) and the env the policy sees (z appended as
the run's ``code``, with the shuffled control's substitutes). :func:`evaluate_run` runs the policy
on any factor sets with the zero-shot callback's own episodes and record
(:meth:`~cc_agents.callbacks.ZeroShotEvalCallback.record`): on the run's test sets, with its
``eval_episodes`` and :data:`~cc_agents.transfer.run.EVAL_SEED`, it gives the final record of the
run's ``zero_shot.json``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from cc_agents.discovery import ExperimentTree
from cc_agents.io import write_json_atomic
from cc_agents.transfer.agents import agent_label, code_substitutes, make_agent_env
from cc_agents.transfer.run import EVAL_SEED, TransferConfig, load_model, summarise
from cc_agents.transfer.setups import TransferSetup, get_setup
from cc_envs.factors import FactorValue

FactorSets = Sequence[Mapping[str, FactorValue]] | Mapping[str, Sequence[Mapping[str, FactorValue]]]
"""What :func:`evaluate_run` takes: a list of factor dicts (one set, ``"given"``), or set name ->
list of factor dicts."""
GIVEN = "given"
"""The name of the one set that a list of factor dicts makes."""


def named_factor_sets(factor_sets: FactorSets) -> dict[str, list[dict[str, Any]]]:
    """``factor_sets`` as set name -> list of factor dicts: a list becomes the one set :data:`GIVEN`.

    Only the shape is checked here (the factors' names and values by :func:`evaluate_run`, against
    the run's env). Raises ``ValueError`` for an empty list or mapping, an item that is not a
    factor dict, or a single factor dict (write it as ``[{...}]``).
    """
    if isinstance(factor_sets, Mapping):
        if factor_sets and not all(
            isinstance(v, Sequence) and not isinstance(v, (str, bytes)) for v in factor_sets.values()
        ):
            raise ValueError(
                f"factor sets must be a list of factor dicts or set name -> list of factor dicts, got the "
                f"mapping {dict(factor_sets)!r} (one factor dict? write it as [{{...}}])"
            )
        named = {str(name): list(sets) for name, sets in factor_sets.items()}
    elif isinstance(factor_sets, Sequence) and not isinstance(factor_sets, (str, bytes)):
        named = {GIVEN: list(factor_sets)} if factor_sets else {}
    else:
        raise ValueError(f"factor sets must be a list of factor dicts or a mapping, got {factor_sets!r}")
    if not named:
        raise ValueError("no factor sets given: pass at least one factor dict, e.g. [{'mass_scale': 1.3}]")
    for name, sets in named.items():
        if not sets:
            raise ValueError(f"factor set {name!r} is empty: give it at least one factor dict")
        for i, factors in enumerate(sets):
            if not isinstance(factors, Mapping):
                raise ValueError(f"factor set {name!r}[{i}] must be a factor dict, got {factors!r}")
    return {name: [dict(f) for f in sets] for name, sets in named.items()}


@dataclass
class LoadedRun:
    """A finished run, ready to evaluate (:func:`load_run`); :meth:`close` closes its env."""

    path: Path
    config: TransferConfig
    """The run's settings, as saved (every default filled in)."""
    setup: TransferSetup
    """The setup with the run's ``env_kwargs`` over its own, as :func:`train_agent` builds it."""
    model: Any
    """The trained SB3 PPO model."""
    tree: ExperimentTree | None
    """The causal agent's tree (None for the other agents)."""
    env: Any
    """A single env as the policy sees it (factors set at each reset)."""

    def close(self) -> None:
        self.env.close()


def _read_config(run: Path) -> TransferConfig:
    path = run / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no transfer run at {run}: {path} does not exist")
    try:
        return TransferConfig.from_dict(json.loads(path.read_text()))
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path} does not hold a transfer run's settings: {error}") from error


def load_run(run: str | os.PathLike) -> LoadedRun:
    """Load a finished run's settings, setup, model, tree and evaluation env.

    Nothing needs normalising: a run keeps no observation statistics (its PPO policy sees the raw
    observation, with z or the factors appended), and ``normalize_reward`` (SB3's ``VecNormalize``
    with ``norm_obs=False``) only rescales the rewards PPO trains on, which the policy's actions do
    not depend on; evaluations report the env's own rewards, as the zero-shot callback does.

    Raises
    ------
    FileNotFoundError
        Naming the missing ``config.json``, ``model.zip`` (a run still training, or interrupted,
        has only ``checkpoint.zip``) or the causal agent's ``tree.json``.
    ValueError
        If ``config.json`` holds no run's settings, or the model's observation shape is not the
        env's (the run's files do not belong together).
    """
    path = Path(run)
    config = _read_config(path)
    if not (path / "model.zip").is_file():
        hint = "it holds no finished run"
        if (path / "checkpoint.zip").is_file():
            hint = "the run is still training or was interrupted (it has checkpoint.zip only); finish it"
            hint += f" with `causal-curiosity transfer --resume --out {path}` and the run's other flags"
        raise FileNotFoundError(f"no trained model at {path / 'model.zip'}: {hint}")
    base = get_setup(config.setup)
    setup = replace(base, env_kwargs={**base.env_kwargs, **config.env_kwargs})
    tree = None
    if config.agent == "causal":
        if not (path / "tree.json").is_file():
            raise FileNotFoundError(f"no tree for the causal agent at {path / 'tree.json'}")
        tree = ExperimentTree.load(path / "tree.json")
    model = load_model(path)
    substitutes = code_substitutes(setup, config.code, config.seed)
    env = make_agent_env(setup, config.agent, tree, code=config.code, substitutes=substitutes)
    if env.observation_space.shape != model.observation_space.shape:
        env.close()
        raise ValueError(
            f"the model in {path} takes observations of shape {model.observation_space.shape}, but the "
            f"run's env ({agent_label(config.agent, config.code)}) gives {env.observation_space.shape}"
        )
    return LoadedRun(path, config, setup, model, tree, env)


def _complete(env: Any, named: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """Every factor dict checked against the env's factor space (``ValueError`` naming the set and
    the factor) and completed with the env's initial factors (a reset keeps the factors a set
    leaves out from the episode before)."""
    base = env.unwrapped
    initial = base.factors
    out: dict[str, list[dict[str, Any]]] = {}
    for name, sets in named.items():
        out[name] = []
        for i, factors in enumerate(sets):
            try:
                given = base.factor_space.validate(factors, partial=True)
            except ValueError as error:
                raise ValueError(f"factor set {name!r}[{i}] {factors}: {error}") from None
            out[name].append({**initial, **given})
    return out


def evaluate_run(
    run: str | os.PathLike,
    factor_sets: FactorSets,
    n_episodes: int | None = None,
    seed: int = EVAL_SEED,
    deterministic: bool = True,
    out: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Evaluate a finished transfer run's policy zero-shot on ``factor_sets``.

    The episodes and the record are :class:`~cc_agents.callbacks.ZeroShotEvalCallback`'s: per
    factor set ``n_episodes`` episodes reset with seeds ``seed, seed + 1, ...`` and the factors; the
    run's env, z and tree (:func:`load_run`, which also says why nothing needs normalising). A
    factor a dict leaves out takes the env's default. Torch runs on one thread, as in training.

    Parameters
    ----------
    run
        The run's folder (``config.json``, ``model.zip``, and ``tree.json`` for the causal agent).
    factor_sets
        A list of factor dicts (one set, named ``"given"``), or set name -> list of factor dicts,
        e.g. ``{"heavy": [{"mass_scale": 1.3}, {"mass_scale": 1.4}]}``.
    n_episodes
        Episodes per factor set (default: the run's ``eval_episodes``).
    seed
        Reset seed of every factor set's first episode (default: the zero-shot evaluations').
    deterministic
        Use the policy's deterministic actions (as the zero-shot evaluations do).
    out
        Where to write the result as JSON (None: nowhere).

    Returns
    -------
    dict
        The zero-shot record (``timesteps``: the model's, ``final``: True, ``sets``: name -> one row
        per factor set with ``factors``, ``returns``, ``successes``, ``goal_distances`` and, where
        the setup keeps them, ``outcomes``), with ``summary`` (:func:`~cc_agents.transfer.run.summarise`),
        ``run`` (the folder), ``setup``, ``agent`` (:func:`~cc_agents.transfer.agent_label`),
        ``n_episodes``, ``eval_seed`` and ``deterministic``.

    Raises
    ------
    FileNotFoundError
        For a folder without a finished run (:func:`load_run`).
    ValueError
        For bad factor sets (empty, not factor dicts, an unknown factor or one outside its bounds,
        named), a bad ``n_episodes`` or files that do not belong together.
    """
    named = named_factor_sets(factor_sets)
    loaded = load_run(run)
    try:
        default = loaded.config.eval_episodes or loaded.setup.eval_episodes
        episodes = default if n_episodes is None else n_episodes
        record = _zero_shot_record(loaded, _complete(loaded.env, named), episodes, int(seed), deterministic)
    finally:
        loaded.close()
    config = loaded.config
    result = {
        **record,
        "summary": summarise(record),
        "run": str(loaded.path),
        "setup": config.setup,
        "agent": agent_label(config.agent, config.code),
        "n_episodes": episodes,
        "eval_seed": int(seed),
        "deterministic": bool(deterministic),
    }
    if out is not None:
        write_json_atomic(out, result)
    return result


def _zero_shot_record(
    loaded: LoadedRun, sets: dict[str, list[dict[str, Any]]], n_episodes: int, seed: int, deterministic: bool
) -> dict[str, Any]:
    """The zero-shot callback's final record of the loaded model on ``sets``, torch on one thread
    (as in training; the previous thread count is restored)."""
    import torch

    from cc_agents.callbacks import ZeroShotEvalCallback

    evaluation = ZeroShotEvalCallback(
        loaded.env,
        sets,
        n_episodes=n_episodes,  # checked by the callback (ValueError)
        seed=seed,
        deterministic=deterministic,
        info_keys=loaded.setup.outcome_keys,
    )
    evaluation.init_callback(loaded.model)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return evaluation.record(loaded.model.num_timesteps, final=True)
    finally:
        torch.set_num_threads(threads)
