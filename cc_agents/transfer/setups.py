"""Transfer setups: which env the agents train on, with which factors, tested on which, coded by which tree.

A :class:`TransferSetup` names the task env (with its RL kwargs), the training factor sets, the
zero-shot test sets, and the experiment env and depth of the tree whose codes z the causally-curious
agent sees. :data:`SETUPS` holds the paper's two TriFinger setups and one walker:

- ``"transfer_mass"``: ``CausalTransferMass-v0``; trains on 10 masses 0.1-0.5 kg, tests on 0.7 and
  0.75 kg; z from a one-level tree on ``CausalMass-v0`` over the training masses.
- ``"transfer_size_mass"``: ``CausalTransferSizeMass-v0``; trains on sizes {0.03, 0.05} m x masses
  0.1-0.5 kg, tests on unseen masses, an unseen size and both (``cc_envs.manipulation.SPLITS``);
  z from a two-level tree on ``CausalSizeMass-v0`` over the training factors.
- ``"hopper"``: ``CausalHopper-v0`` with Gymnasium's Hopper-v5 RL settings (reset noise 5e-3,
  termination when unhealthy, 1000-step episodes); trains on whole-body mass scales 0.5-1.0
  (nine, 0.05 apart, without 0.65 and 0.85), tests on 0.65 and 0.85 (interpolation) and 1.2-1.5
  (extrapolation); z from a two-level tree (up to four mass bins) on ``CausalHopper-v0`` over the
  training masses.
- ``"walker2d"``: ``CausalWalker2d-v0`` with Gymnasium's Walker2d-v5 RL settings and the hopper's
  design (training masses, test sets, a two-level tree).
- ``"pendulum"``: ``CausalPendulum-v0`` (random start states, RL Zoo's PPO); trains on pole
  lengths {0.75, 1.0, 1.25} m x masses {0.75, 1.0, 1.25} kg, tests on the inner combinations of
  0.875 and 1.125 (interpolation) and of 1.5 and 1.75 (extrapolation); z from a two-level tree on
  the pendulum from its fixed start. CARL's oracle experiments found the pendulum's length matters.
- ``"stacking_tower"``: ``CausalStackingTower-v0``; trains on the 18 light-heavy pairs of the
  experiment grid (both orders), tests on the 8 unseen pairs; z from a one-level tree on the tower
  itself (its root tells which block is heavy). The zero-shot records keep which block was lifted
  and moved first (``outcome_keys``).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cc_envs.factors import FactorValue
from cc_envs.manipulation import SPLITS
from cc_envs.manipulation.stacking_task import SPLITS as TOWER_SPLITS

FactorSet = dict[str, FactorValue]


@dataclass(frozen=True)
class TransferSetup:
    """One transfer experiment: training factors, test factors and the tree that codes them."""

    name: str
    env_id: str
    """The task the agents are trained and tested on."""
    train: tuple[FactorSet, ...]
    """Factor sets the causally-curious, Generalist and Oracle agents train on."""
    test: Mapping[str, tuple[FactorSet, ...]]
    """Zero-shot test sets by name; the Specialist trains on all of them together."""
    experiment_env_id: str
    """The env the tree is discovered on (the same scene as ``env_id``)."""
    levels: int
    """Depth of the tree, i.e. the length of the code z."""
    ppo_preset: str
    """The default PPO preset (:data:`~cc_agents.transfer.ppo.PPO_PRESETS`)."""
    timesteps: int
    """The default training budget (env steps)."""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """``gym.make`` kwargs of the task env."""
    eval_episodes: int = 5
    """Zero-shot episodes per test factor set."""
    outcome_keys: tuple[str, ...] = ()
    """``info`` keys of an episode's last step the zero-shot records keep (``ZeroShotEvalCallback``'s
    ``info_keys``)."""
    video_every: int = 4
    """``policy.gif`` keeps every this many env steps' frames."""

    @property
    def specialist_train(self) -> tuple[FactorSet, ...]:
        """The Specialist's training sets: every test factor set, once."""
        out: list[FactorSet] = []
        for sets in self.test.values():
            out.extend(f for f in sets if f not in out)
        return tuple(out)


def _mass_scales(*values: float) -> tuple[FactorSet, ...]:
    return tuple({"mass_scale": float(v)} for v in values)


def _walker_setup(name: str, env_id: str) -> TransferSetup:
    """A walker with Gymnasium's v5 RL settings (reset noise 5e-3, termination when unhealthy): the
    Hopper's design, nine training mass scales 0.5-1.0 (without 0.65, 0.85), interpolation and
    extrapolation tests, a two-level tree on the walker itself."""
    return TransferSetup(
        name=name,
        env_id=env_id,
        env_kwargs={"reset_noise_scale": 5e-3, "terminate_when_unhealthy": True},
        train=_mass_scales(0.5, 0.55, 0.6, 0.7, 0.75, 0.8, 0.9, 0.95, 1.0),
        test={"interpolation": _mass_scales(0.65, 0.85), "extrapolation": _mass_scales(1.2, 1.3, 1.4, 1.5)},
        experiment_env_id=env_id,
        levels=2,
        ppo_preset="mujoco",
        timesteps=500_000,
        eval_episodes=3,
    )


def _grid(**values: tuple[float, ...]) -> tuple[FactorSet, ...]:
    """Every combination of the values, the first factor varying slowest."""
    names = list(values)
    return tuple(dict(zip(names, map(float, combo))) for combo in itertools.product(*values.values()))


SETUPS: dict[str, TransferSetup] = {
    "transfer_mass": TransferSetup(
        name="transfer_mass",
        env_id="CausalTransferMass-v0",
        train=SPLITS["transfer_mass"]["train"],
        test={"unseen_mass": SPLITS["transfer_mass"]["unseen_mass"]},
        experiment_env_id="CausalMass-v0",
        levels=1,
        ppo_preset="trifinger",
        timesteps=150_000,
        video_every=3,
    ),
    "transfer_size_mass": TransferSetup(
        name="transfer_size_mass",
        env_id="CausalTransferSizeMass-v0",
        train=SPLITS["transfer_size_mass"]["train"],
        test={k: v for k, v in SPLITS["transfer_size_mass"].items() if k != "train"},
        experiment_env_id="CausalSizeMass-v0",
        levels=2,
        ppo_preset="trifinger",
        timesteps=150_000,
        eval_episodes=3,
        video_every=3,
    ),
    "hopper": _walker_setup("hopper", "CausalHopper-v0"),
    "walker2d": _walker_setup("walker2d", "CausalWalker2d-v0"),
    "pendulum": TransferSetup(
        name="pendulum",
        env_id="CausalPendulum-v0",
        env_kwargs={"random_start": True},
        train=_grid(length=(0.75, 1.0, 1.25), mass=(0.75, 1.0, 1.25)),
        test={
            "interpolation": _grid(length=(0.875, 1.125), mass=(0.875, 1.125)),
            "extrapolation": _grid(length=(1.5, 1.75), mass=(1.5, 1.75)),
        },
        experiment_env_id="CausalPendulum-v0",
        levels=2,
        ppo_preset="pendulum",
        timesteps=100_000,
        eval_episodes=5,
    ),
    "stacking_tower": TransferSetup(
        name="stacking_tower",
        env_id="CausalStackingTower-v0",
        train=TOWER_SPLITS["train"],
        test={"unseen_pairs": TOWER_SPLITS["unseen_pairs"]},
        experiment_env_id="CausalStackingTower-v0",
        levels=1,
        ppo_preset="trifinger",
        timesteps=100_000,
        eval_episodes=2,
        outcome_keys=("first_lifted", "first_moved"),
    ),
}
"""The transfer setups by name."""


def get_setup(name: str) -> TransferSetup:
    """The setup ``name`` (a clear error naming the known ones otherwise)."""
    if name not in SETUPS:
        raise ValueError(f"unknown transfer setup {name!r}; choose one of {sorted(SETUPS)}")
    return SETUPS[name]
