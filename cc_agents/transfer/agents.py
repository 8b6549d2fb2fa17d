"""The four transfer agents and the envs they see.

All four are SB3 PPO with the same network; they differ in their training factors and their input:

========================  ==============================  ===================================
agent                     trains on                       observation
========================  ==============================  ===================================
``"causal"``              the setup's training factors    obs ⊕ z (:class:`~cc_agents.CausalCode`;
                                                          ``code``: bits, graded values, both)
``"generalist"``          the setup's training factors    obs
``"specialist"``          the test factors (all sets)     obs
``"oracle"``              the setup's training factors    obs ⊕ true factors in [-1, 1]
========================  ==============================  ===================================

Training sub-envs change factors at every reset by a :class:`~cc_agents.context.FactorSchedule`
(``"round_robin"`` by default, sub-env i starting at i x len(sets) / n_envs, or ``"random"`` from a
seeded generator). The Oracle (CARL's visible context, beyond the paper) is the upper reference:
what the policy gains from knowing the factors exactly. No ground-truth factor reaches the
causally-curious or the Generalist policy.
"""

from __future__ import annotations

import json
import signal
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from cc_agents.code_wrapper import CODES, CausalCode
from cc_agents.context import FactorSchedule, VisibleFactors
from cc_agents.transfer.setups import FactorSet, TransferSetup

if TYPE_CHECKING:
    from cc_agents.discovery import ExperimentTree

AGENTS = ("causal", "generalist", "specialist", "oracle")
"""The agents: causally-curious (z), Generalist, Specialist and Oracle (true factors)."""
TRANSFER_CODES = (*CODES, "shuffled")
"""What the causal agent's z is (``code``): :data:`~cc_agents.code_wrapper.CODES`, or ``"shuffled"``,
a control: the graded codes with the training factor sets' codes permuted among them (seeded, no
set keeps its own), so that z varies as much as the graded code but says nothing of the factors."""


def agent_label(agent: str, code: str = "binary") -> str:
    """The name tables give a run: ``causal`` (the binary code), ``causal_graded``, ``causal_both``,
    ``causal_shuffled``; the other agents by their own name."""
    return agent if agent != "causal" or code == "binary" else f"causal_{code}"


def parse_label(label: str) -> tuple[str, str]:
    """``(agent, code)`` of an :func:`agent_label` (``ValueError`` for an unknown one)."""
    agent, _, code = label.partition("_")
    if agent == "causal" and code in TRANSFER_CODES:
        return agent, code
    if label in AGENTS:
        return label, "binary"
    known = [*AGENTS, *(agent_label("causal", c) for c in TRANSFER_CODES[1:])]
    raise ValueError(f"unknown agent {label!r}; choose one of {known}")


def code_substitutes(setup: TransferSetup, code: str, seed: int) -> dict[str, FactorSet]:
    """The factor sets whose code another set's replaces (:class:`~cc_agents.CausalCode`'s
    ``substitutes``): for ``"shuffled"`` a permutation of the training sets without a fixed point
    drawn from ``seed``; nothing for the other codes."""
    if code != "shuffled":
        return {}
    sets = list(setup.train)
    rng = np.random.default_rng(seed)
    while True:
        order = rng.permutation(len(sets))
        if len(sets) < 2 or (order != np.arange(len(sets))).all():
            break
    return {json.dumps(dict(sets[i]), sort_keys=True): dict(sets[j]) for i, j in enumerate(order)}


def check_agent(agent: str) -> str:
    """``agent``, or a ``ValueError`` naming the known agents."""
    if agent not in AGENTS:
        raise ValueError(f"unknown agent {agent!r}; choose one of {AGENTS}")
    return agent


def training_sets(setup: TransferSetup, agent: str) -> tuple[FactorSet, ...]:
    """The factor sets ``agent`` trains on: the test sets for the Specialist, else the training sets."""
    return setup.specialist_train if check_agent(agent) == "specialist" else setup.train


def make_agent_env(
    setup: TransferSetup,
    agent: str,
    tree: ExperimentTree | None = None,
    factor_sets: Sequence[FactorSet] | None = None,
    schedule: str = "round_robin",
    seed: int | None = None,
    start: int = 0,
    code: str = "binary",
    substitutes: Mapping[str, FactorSet] | None = None,
    **make_kwargs: Any,
) -> gym.Env:
    """One env as ``agent`` sees it: the setup's task, its factors scheduled, z or the factors appended.

    Parameters
    ----------
    factor_sets
        Factors per reset (a :class:`FactorSchedule`); None: no schedule (set the factors with
        ``reset(options={"factors": ...})``, as the zero-shot evaluation does).
    tree
        The causally-curious agent's tree (required for it, ignored otherwise).
    code, substitutes
        The causal agent's z (:data:`TRANSFER_CODES`; ``"shuffled"`` is the graded code with
        ``substitutes``, :func:`code_substitutes`).
    **make_kwargs
        More ``gym.make`` kwargs (e.g. ``render_mode="rgb_array"``).
    """
    check_agent(agent)
    if agent == "causal" and tree is None:
        raise ValueError("the causal agent needs the experiment tree that codes its factors")
    env = gym.make(setup.env_id, **{**setup.env_kwargs, **make_kwargs})
    if factor_sets is not None:
        env = FactorSchedule(env, factor_sets, schedule=schedule, seed=seed, start=start)
    if agent == "causal":
        assert tree is not None  # checked above
        wrapper_code = "graded" if code == "shuffled" else code
        env = CausalCode(env, tree, code=wrapper_code, substitutes=substitutes)
    elif agent == "oracle":
        env = VisibleFactors(env)
    return env


def _monitored_env(
    setup: TransferSetup,
    agent: str,
    tree: Any,
    sets: Any,
    schedule: str,
    seed: int,
    start: int,
    worker: bool,
    code: str,
    substitutes: Any,
) -> gym.Env:
    from stable_baselines3.common.monitor import Monitor

    if worker:  # Ctrl-C is the main process's to handle: it checkpoints, then closes the workers
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    env = make_agent_env(
        setup,
        agent,
        tree,
        sets,
        schedule=schedule,
        seed=seed,
        start=start,
        code=code,
        substitutes=substitutes,
    )
    return Monitor(env)


def make_training_vec_env(
    setup: TransferSetup,
    agent: str,
    tree: ExperimentTree | None,
    n_envs: int,
    seed: int,
    schedule: str = "round_robin",
    factor_sets: Sequence[FactorSet] | None = None,
    workers: int | None = None,
    code: str = "binary",
    substitutes: Mapping[str, FactorSet] | None = None,
) -> Any:
    """SB3's vec env of ``n_envs`` training sub-envs of ``agent``: in ``workers`` processes (default one
    per core; :class:`~cc_agents.chunked_vec_env.ChunkedSubprocVecEnv`, so scripts need a main guard)
    when ``n_envs > 1``, else in this process (``DummyVecEnv``).

    Every sub-env is wrapped in SB3's ``Monitor`` (``info["episode"]``); sub-env i's schedule starts
    at set ``i x len(sets) // n_envs`` (round robin) or is seeded ``seed + i`` (random). ``factor_sets``
    replaces the agent's training sets (:func:`training_sets`), e.g. the test sets to adapt on;
    ``code`` and ``substitutes`` go to :func:`make_agent_env`.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cc_agents.chunked_vec_env import ChunkedSubprocVecEnv

    sets = training_sets(setup, agent) if factor_sets is None else tuple(factor_sets)
    fns: list[Callable[[], gym.Env]] = [
        partial(
            _monitored_env,
            setup,
            agent,
            tree,
            sets,
            schedule,
            seed + i,
            i * len(sets) // n_envs,
            n_envs > 1,
            code,
            substitutes,
        )
        for i in range(n_envs)
    ]
    return ChunkedSubprocVecEnv(fns, workers=workers) if n_envs > 1 else DummyVecEnv(fns)
