"""The learners of the transfer agents (``TransferConfig.algo``, ``--algo``): SB3's PPO (the paper's),
SB3's SAC and sb3-contrib's TQC, with the off-policy ones' settings.

CausalWorld's baselines learnt pushing with SAC and TD3 at 10 M steps where PPO needed 100 M
(``scripts/reproduce_experiments.py``), so the off-policy learners are the cheaper bet in env
steps; each of their steps costs ``gradient_steps`` updates, whatever the simulator. Every learner
trains on the same vector env, wrappers and callbacks; an off-policy run's checkpoint also keeps its
replay buffer (``replay_buffer.pkl``), so that a resumed run goes on with what it had collected.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from cc_envs.checks import check_int

ALGOS = ("ppo", "sac", "tqc")
"""The learners by name: ``ppo`` (``stable_baselines3.PPO``, :mod:`cc_agents.transfer.ppo`),
``sac`` (``stable_baselines3.SAC``), ``tqc`` (``sb3_contrib.TQC``)."""
OFF_POLICY = ("sac", "tqc")
"""The learners with a replay buffer, configured by :class:`OffPolicySettings`."""


def check_algo(algo: str) -> str:
    """``algo`` if it names a learner, else a ``ValueError`` listing them."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {ALGOS}")
    return algo


def learner_class(algo: str) -> Any:
    """The SB3 class of a learner (imports SB3, and sb3-contrib for ``tqc``, only now)."""
    check_algo(algo)
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    try:
        from sb3_contrib import TQC
    except ImportError as error:  # pragma: no cover - the rl extra installs it
        raise ImportError("--algo tqc needs sb3-contrib: pip install 'causal-curiosity[rl]'") from error
    return TQC


@dataclass(frozen=True)
class OffPolicySettings:
    """One SAC or TQC configuration (SB3's names and defaults, but ``learning_starts`` and the
    sub-envs; ``top_quantiles_to_drop_per_net`` is TQC's alone)."""

    n_envs: int = 4
    """Sub-envs, one process each (with more than one); each of their steps is a transition."""
    learning_rate: float = 3e-4
    buffer_size: int = 1_000_000
    """Transitions the replay buffer keeps."""
    batch_size: int = 256
    learning_starts: int = 10_000
    """Transitions collected with random actions before the first update."""
    tau: float = 0.005
    gamma: float = 0.99
    train_freq: int = 1
    """Collect this many steps of every sub-env between updates."""
    gradient_steps: int = 1
    """Updates after every collection (SB3's -1: as many as steps collected)."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layers of the actor and of each critic."""
    top_quantiles_to_drop_per_net: int = 2
    """TQC: the quantiles each critic drops from the top (its overestimation control)."""
    normalize_reward: bool = False
    """Train on rewards scaled by a running estimate of the return's spread (``VecNormalize``)."""

    def __post_init__(self) -> None:
        for name in ("n_envs", "buffer_size", "batch_size", "train_freq"):
            object.__setattr__(self, name, check_int(f"OffPolicySettings.{name}", getattr(self, name), 1))
        for name in ("learning_starts", "top_quantiles_to_drop_per_net"):
            object.__setattr__(self, name, check_int(f"OffPolicySettings.{name}", getattr(self, name), 0))
        steps = check_int("OffPolicySettings.gradient_steps", self.gradient_steps, -1)
        if steps == 0:
            raise ValueError("gradient_steps must be >= 1 or -1 (as many as steps collected), got 0")
        object.__setattr__(self, "gradient_steps", steps)
        if not self.net_arch or any(int(u) < 1 for u in self.net_arch):
            raise ValueError(f"net_arch must be positive layer sizes, got {self.net_arch!r}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must lie in (0, 1], got {self.tau}")

    def sb3_kwargs(self, algo: str) -> dict[str, Any]:
        """Keyword arguments of ``SAC`` or ``TQC`` (all but the policy and the env)."""
        if algo not in OFF_POLICY:
            raise ValueError(f"OffPolicySettings configure {OFF_POLICY}, not {algo!r}")
        out: dict[str, Any] = {
            "learning_rate": self.learning_rate,
            "buffer_size": self.buffer_size,
            "batch_size": self.batch_size,
            "learning_starts": self.learning_starts,
            "tau": self.tau,
            "gamma": self.gamma,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "policy_kwargs": {"net_arch": list(self.net_arch)},
        }
        if algo == "tqc":
            out["top_quantiles_to_drop_per_net"] = self.top_quantiles_to_drop_per_net
        return out

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["net_arch"] = list(self.net_arch)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OffPolicySettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown off-policy setting(s) {unknown}; known: {sorted(known)}")
        data = dict(data)
        if "net_arch" in data:
            data["net_arch"] = tuple(int(u) for u in data["net_arch"])
        return cls(**data)
