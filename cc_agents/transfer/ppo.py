"""PPO settings of the transfer agents: the paper's configuration as a named preset, mapped to SB3 2.x.

The paper (appendix "Implementation Details for Transfer") trained stable-baselines 2's PPO2 on 10
parallel envs with ``{"gamma": 0.9995, "n_steps": 5000, "ent_coef": 0, "learning_rate": 0.00025,
"vf_coef": 0.5, "max_grad_norm": 10, "nminibatches": 1000, "noptepochs": 4}`` and a policy of two
hidden layers (256, 128). The mapping to SB3 2.x (:meth:`PPOSettings.sb3_kwargs`):

- PPO2's ``n_steps`` is per env, as SB3's: a rollout holds ``n_steps x n_envs`` steps (50,000).
- PPO2's ``nminibatches`` splits the rollout; SB3 takes the minibatch *size*:
  ``batch_size = n_steps x n_envs / nminibatches`` (50).
- ``noptepochs`` is SB3's ``n_epochs``; ``gamma``, ``ent_coef``, ``learning_rate``, ``vf_coef`` and
  ``max_grad_norm`` keep their names; PPO2's ``lam`` 0.95 and ``cliprange`` 0.2 defaults are
  SB3's ``gae_lambda`` and ``clip_range`` defaults, and neither clips the value function.
- PPO2's MLP policy shared its hidden layers between actor and critic; SB3 2.x builds separate
  actor and critic networks of ``net_arch`` (256, 128) each.

At the budgets two cores allow (a few 10^5 steps per run) the paper's preset updates the policy a
handful of times, so every setup names its own default preset (``"trifinger"``, ``"mujoco"``);
``experiments/transfer_campaign.py`` measures both and the tables say which they use.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from cc_envs.checks import check_int


@dataclass(frozen=True)
class PPOSettings:
    """One PPO configuration (SB3 names; ``n_minibatches`` as PPO2's, see the module doc)."""

    n_envs: int = 2
    """Sub-envs, one process each (with more than one)."""
    n_steps: int = 2048
    """Steps per sub-env per rollout."""
    n_minibatches: int = 32
    """Minibatches per epoch; SB3's ``batch_size = n_steps x n_envs / n_minibatches``."""
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (256, 128)
    """Hidden layers of the actor and of the critic (the paper's 256, 128)."""
    normalize_reward: bool = False
    """Train on rewards scaled by a running estimate of the return's spread (SB3's ``VecNormalize``,
    rewards only); logged returns, curves and evaluations stay in the env's own units."""
    use_sde: bool = False
    """State-dependent exploration (gSDE, SB3's ``use_sde``) instead of independent Gaussian noise."""
    sde_sample_freq: int = -1
    """With ``use_sde``: resample the exploration matrix every this many steps (-1: per rollout)."""

    def __post_init__(self) -> None:
        for name in ("n_envs", "n_steps", "n_minibatches", "n_epochs"):
            # Stored as Python ints (config.json holds them), whatever integer type was given.
            object.__setattr__(self, name, check_int(f"PPOSettings.{name}", getattr(self, name), 1))
        if (self.n_steps * self.n_envs) % self.n_minibatches:
            raise ValueError(
                f"n_steps x n_envs ({self.n_steps * self.n_envs}) must be a multiple of "
                f"n_minibatches ({self.n_minibatches})"
            )
        if not self.net_arch or any(int(u) < 1 for u in self.net_arch):
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")

    @property
    def batch_size(self) -> int:
        """SB3's minibatch size."""
        return self.n_steps * self.n_envs // self.n_minibatches

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.PPO`` (all but the policy and the env)."""
        return {
            "n_steps": self.n_steps,
            "batch_size": self.batch_size,
            "n_epochs": self.n_epochs,
            "learning_rate": self.learning_rate,
            "gamma": self.gamma,
            "gae_lambda": self.gae_lambda,
            "clip_range": self.clip_range,
            "ent_coef": self.ent_coef,
            "vf_coef": self.vf_coef,
            "max_grad_norm": self.max_grad_norm,
            "use_sde": self.use_sde,
            "sde_sample_freq": self.sde_sample_freq,
            "policy_kwargs": {"net_arch": list(self.net_arch)},
        }

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["net_arch"] = list(self.net_arch)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOSettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown PPO setting(s) {unknown}; known: {sorted(known)}")
        data = dict(data)
        if "net_arch" in data:
            data["net_arch"] = tuple(int(u) for u in data["net_arch"])
        return cls(**data)


PPO_PRESETS: dict[str, PPOSettings] = {
    "paper": PPOSettings(
        n_envs=10,
        n_steps=5000,
        n_minibatches=1000,
        n_epochs=4,
        learning_rate=2.5e-4,
        gamma=0.9995,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=10.0,
    ),
    # TriFinger tasks at a few 10^5 steps: 10 policy updates per 10^5 steps, episodes of 150 steps
    # (gamma 0.99 looks 100 steps ahead), the paper's lr, vf_coef, max_grad_norm and ent_coef. The
    # dense reward's returns are about -1.5e4: without normalised rewards the critic's explained
    # variance stayed at 0 (value loss 2e6-3e6) over 60k steps; with them it reached 0.7-0.9
    # (experiments/records/transfer_pilots.json). Four sub-envs in two processes (two per core) step
    # faster than two (benchmarks/bench_transfer.py).
    "trifinger": PPOSettings(
        n_envs=4,
        n_steps=750,
        n_minibatches=30,
        n_epochs=10,
        learning_rate=2.5e-4,
        gamma=0.99,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=10.0,
        normalize_reward=True,
    ),
    # SB3's defaults (RL Zoo's PPO on the MuJoCo walkers runs close to them) with the paper's net.
    "mujoco": PPOSettings(n_envs=1, n_steps=2048, n_minibatches=32, n_epochs=10),
    # RL Zoo's tuned PPO for Pendulum-v1 (its hyperparams/ppo.yml: 4 envs, n_steps 1024, SB3's batch
    # size 64, gamma 0.9, lr 1e-3, gSDE resampled every 4 steps, 1e5 steps) with the paper's net.
    "pendulum": PPOSettings(
        n_envs=4,
        n_steps=1024,
        n_minibatches=64,
        n_epochs=10,
        learning_rate=1e-3,
        gamma=0.9,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.0,
        use_sde=True,
        sde_sample_freq=4,
    ),
}
"""Named PPO configurations: ``"paper"`` (the paper's, mapped to SB3 2.x) and the setups' defaults."""


def ppo_preset(name: str, **overrides: Any) -> PPOSettings:
    """The preset ``name`` with ``overrides`` (field names of :class:`PPOSettings`)."""
    if name not in PPO_PRESETS:
        raise ValueError(f"unknown PPO preset {name!r}; choose one of {sorted(PPO_PRESETS)}")
    known = {f.name for f in fields(PPOSettings)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown PPO setting(s) {unknown}; known: {sorted(known)}")
    return replace(PPO_PRESETS[name], **overrides)
