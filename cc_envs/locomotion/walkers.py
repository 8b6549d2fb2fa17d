"""Gymnasium's v5 MuJoCo walkers with a hidden whole-body mass: the paper's locomotion envs.

Each env is the Gymnasium v5 class itself (``unwrapped.model`` / ``unwrapped.data`` as usual) with
the causal-env API of this suite added: ``factor_space``, ``factors``, ``set_factors``,
``info["factors"]``, ``observation_slices``, ``default_curiosity_features`` and
``experiment_defaults``. Two defaults differ from Gymnasium's, because an experiment must start
every sub-env from the same state and keep simulating whatever the body does (the paper's code
turned ``done`` off): ``reset_noise_scale=0`` and ``terminate_when_unhealthy=False``. Both pass
through for RL use (``gym.make("CausalHopper-v0", reset_noise_scale=5e-3,
terminate_when_unhealthy=True)`` is Gymnasium's Hopper-v5 with a mass factor).

Observations are Gymnasium's: Hopper (11,), HalfCheetah (17,), Walker2d (17,), Ant (27,) -- the
Ant's 78 contact forces are off by default (``include_cfrc_ext_in_observation=False``; the paper's
mujoco-py Ant reported zeros for them), pass ``True`` for Gymnasium's (105,).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv

from cc_envs.core import BatchedRollout, CEMSettings
from cc_envs.factors import FactorValue
from cc_envs.locomotion import HEADLESS
from cc_envs.locomotion.mass import MUJOCO_EXPERIMENT, MassFactorMixin, MassScaler
from cc_envs.locomotion.quiet import settotalmass_warning_dropped

VELOCITY_CLIP = {"Hopper": 10.0, "Walker2d": 10.0, "HalfCheetah": None, "Ant": None}
"""Gymnasium clips the observed velocities of Hopper and Walker2d to [-10, 10]."""

# 3 actions held 2 steps (0.3 s) instead of the paper's 10 x 5 (2.5 s): the free-floating Ant
# under random full torques is chaotic, and over a long experiment which env flips over stops
# following its mass. Measured (clean mass splits, 10 seeds per population): 10 x 5 gave 2 of
# 10 on the grid; 3 x 5 gave 25 of 30 on sampled masses; 3 x 2 gave 69 of 70 on the grid and
# sampled masses.
ANT_EXPERIMENT = MUJOCO_EXPERIMENT.updated(horizon=3, action_repeat=2)
"""The Ant's ``experiment_defaults``: 3 actions held 2 steps, 10 random plans, one CEM iteration."""


def mujoco_batched_rollout(
    envs: Sequence[Any], plans: np.ndarray, action_repeat: int, threads: int
) -> np.ndarray | None:
    """Every plan in every env in one ``mujoco.rollout`` call; None where the fast path does not apply.

    Parameters
    ----------
    envs
        N envs of one class (same model sizes and ``frame_skip``; masses may differ).
    plans
        (P, H, act_dim) actions; each is held ``action_repeat`` env steps of ``frame_skip`` physics steps.
    threads
        C threads of the rollout.

    Returns
    -------
    np.ndarray or None
        (P, N, H x action_repeat, obs_dim) observations after every env step, the same as stepping
        each env from its reset state; None if some env's observation is not a function of
        ``qpos``/``qvel`` (the Ant's contact forces).
    """
    from mujoco import rollout

    if not all(env.observations_from_state_supported for env in envs):
        return None
    frame_skip = envs[0].frame_skip
    if any(env.frame_skip != frame_skip for env in envs):
        return None
    num_plans, horizon, _ = plans.shape
    n = len(envs)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    model0 = envs[0].model
    size = mujoco.mj_stateSize(model0, spec)
    starts = np.empty((n, size))
    for i, env in enumerate(envs):
        env.reset()
        mujoco.mj_getState(env.model, env.data, starts[i], spec)
    # Batch order: plan-major, env-minor.
    models = [env.model for _ in range(num_plans) for env in envs]
    initial = np.tile(starts, (num_plans, 1))
    physics_steps = action_repeat * frame_skip
    control = np.repeat(plans, physics_steps, axis=1)  # (P, H*repeat*fs, nu)
    control = np.repeat(control, n, axis=0)  # (P*N, steps, nu), matches `models`
    datas = [mujoco.MjData(model0) for _ in range(max(1, int(threads)))]
    state, _ = rollout.rollout(models, datas, initial, control)
    # The state after every env step: physics steps frame_skip-1, 2*frame_skip-1, ...
    state = state[:, frame_skip - 1 :: frame_skip]
    nq, nv = model0.nq, model0.nv
    qpos, qvel = state[..., 1 : 1 + nq], state[..., 1 + nq : 1 + nq + nv]
    observations = envs[0].observations_from_qpos_qvel(qpos, qvel)
    steps = horizon * action_repeat
    return observations.reshape(num_plans, n, steps, -1)


if TYPE_CHECKING:
    # For the type checker the mixin is a MujocoEnv (its model, data, reset, step, ...); at run time
    # it is a plain mixin, listed before the Gymnasium class that provides them.
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

    _MujocoBase = MujocoEnv
else:
    _MujocoBase = object


class CausalMujocoMixin(MassFactorMixin, _MujocoBase):
    """The causal-env API on top of a Gymnasium ``MujocoEnv`` subclass (listed before it).

    Each env sets ``body``, its name in :data:`VELOCITY_CLIP`.
    """

    body: str = ""
    observation_structure: dict[str, int]
    """Gymnasium's v5 walkers set it in ``__init__``: sizes of the observation's parts."""

    @classmethod
    def batched_rollout_for(cls, **kwargs: Any) -> BatchedRollout | None:
        """The rollout engine's fast path, whatever the arguments: every plan in every env in one
        ``mujoco.rollout`` call (:func:`mujoco_batched_rollout`; it declines, returning None, for
        envs whose observation holds contact forces)."""
        return mujoco_batched_rollout

    @staticmethod
    def _gymnasium_kwargs(defaults: Mapping[str, Any], kwargs: dict[str, Any]) -> dict[str, Any]:
        """``defaults`` overridden by ``kwargs``, with the suite's ``render_width``/``render_height``
        spelt as Gymnasium's ``width``/``height``."""
        out = {**defaults, **kwargs}
        for ours, theirs in (("render_width", "width"), ("render_height", "height")):
            if ours in out:
                out[theirs] = out.pop(ours)
        return out

    def _init_causal(self, factors: Mapping[str, FactorValue] | None) -> None:
        self._scaler = MassScaler(self.model, self.data)
        self.observation_slices: dict[str, slice] = self._observation_slices()
        """Name -> slice of every part of the observation (``qpos``, ``qvel``, per joint)."""
        self._init_factors(factors)
        mujoco.mj_resetData(self.model, self.data)
        if HEADLESS and self.render_mode == "human":
            raise ValueError("render_mode='human' needs a display; use 'rgb_array' on a headless machine")
        if HEADLESS:
            # "human" needs a window; offering it makes checkers open one and abort the process.
            modes = [m for m in self.metadata["render_modes"] if m != "human"]
            self.metadata = {**self.metadata, "render_modes": modes}

    @property
    def default_curiosity_features(self) -> tuple[str, ...]:
        """The whole observation vector (the paper's code compared full MuJoCo observations)."""
        return tuple(name for name in ("qpos", "qvel", "cfrc_ext") if name in self.observation_slices)

    # -- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Gymnasium's reset; ``options={"factors": {...}}`` intervenes first. ``info["factors"]``."""
        self._reset_options(options)
        observation, info = super().reset(seed=seed)
        info.update(self._factor_info())
        return observation, info

    def step(self, action: np.ndarray):
        """Gymnasium's step, with ``info["factors"]``.

        Raises
        ------
        ValueError
            If ``action`` has the wrong shape or holds NaN or inf (MuJoCo would silently reset).
        """
        a = self._check_action(action)
        observation, reward, terminated, truncated, info = super().step(a)
        info.update(self._factor_info())
        return observation, reward, terminated, truncated, info

    # -- observations --------------------------------------------------------------------------
    def _observation_slices(self) -> dict[str, slice]:
        skipped = self.observation_structure["skipped_qpos"]
        nq, nv = self.model.nq - skipped, self.model.nv
        slices = {"qpos": slice(0, nq), "qvel": slice(nq, nq + nv)}
        if self.observation_structure.get("cfrc_ext", 0):
            slices["cfrc_ext"] = slice(nq + nv, nq + nv + self.observation_structure["cfrc_ext"])
        # Per joint: its observed position and velocity coordinates.
        for j in range(self.model.njnt):
            name = self.model.joint(j).name
            qadr, vadr = int(self.model.jnt_qposadr[j]), int(self.model.jnt_dofadr[j])
            width_q = (self.model.jnt_qposadr[j + 1] if j + 1 < self.model.njnt else self.model.nq) - qadr
            width_v = (self.model.jnt_dofadr[j + 1] if j + 1 < self.model.njnt else self.model.nv) - vadr
            start = max(qadr - skipped, 0)
            stop = qadr + width_q - skipped
            if name and stop > start:
                slices[f"{name}_pos"] = slice(start, stop)
            if name:
                slices[f"{name}_vel"] = slice(nq + vadr, nq + vadr + width_v)
        return slices

    @property
    def observations_from_state_supported(self) -> bool:
        """Whether :meth:`observations_from_qpos_qvel` gives the observation (no contact forces)."""
        return "cfrc_ext" not in self.observation_slices

    def observations_from_qpos_qvel(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Observations (..., obs_dim) from joint positions (..., nq) and velocities (..., nv).

        The same numbers ``step`` returns for that state (Gymnasium's ``_get_obs``), vectorised.
        """
        skipped = self.observation_structure["skipped_qpos"]
        velocity = qvel
        clip = VELOCITY_CLIP[self.body]
        if clip is not None:
            velocity = np.clip(qvel, -clip, clip)
        return np.concatenate([qpos[..., skipped:], velocity], axis=-1)


class CausalHopperEnv(CausalMujocoMixin, HopperEnv):
    """Hopper-v5 with factor ``mass_scale``; observation (11,): qpos[1:] (5), clipped qvel (6)."""

    body = "Hopper"

    def __init__(self, factors: Mapping[str, FactorValue] | None = None, **kwargs: Any) -> None:
        defaults = {"reset_noise_scale": 0.0, "terminate_when_unhealthy": False}
        HopperEnv.__init__(self, **self._gymnasium_kwargs(defaults, kwargs))
        self._init_causal(factors)


class CausalHalfCheetahEnv(CausalMujocoMixin, HalfCheetahEnv):
    """HalfCheetah-v5 with factor ``mass_scale``; observation (17,): qpos[1:] (8), qvel (9)."""

    body = "HalfCheetah"

    def __init__(self, factors: Mapping[str, FactorValue] | None = None, **kwargs: Any) -> None:
        with settotalmass_warning_dropped():  # Gymnasium's half_cheetah.xml uses it
            HalfCheetahEnv.__init__(self, **self._gymnasium_kwargs({"reset_noise_scale": 0.0}, kwargs))
        self._init_causal(factors)


class CausalWalker2dEnv(CausalMujocoMixin, Walker2dEnv):
    """Walker2d-v5 with factor ``mass_scale``; observation (17,): qpos[1:] (8), clipped qvel (9)."""

    body = "Walker2d"

    def __init__(self, factors: Mapping[str, FactorValue] | None = None, **kwargs: Any) -> None:
        defaults = {"reset_noise_scale": 0.0, "terminate_when_unhealthy": False}
        Walker2dEnv.__init__(self, **self._gymnasium_kwargs(defaults, kwargs))
        self._init_causal(factors)


class CausalAntEnv(CausalMujocoMixin, AntEnv):
    """Ant-v5 with factor ``mass_scale``; observation (27,): qpos[2:] (13), qvel (14).

    ``include_cfrc_ext_in_observation=True`` appends Gymnasium's 78 clipped contact forces (105,).
    """

    body = "Ant"

    @property
    def experiment_defaults(self) -> CEMSettings:
        """:data:`ANT_EXPERIMENT`: 3 actions held 2 steps, the paper's MuJoCo CEM budget otherwise."""
        return ANT_EXPERIMENT

    def __init__(self, factors: Mapping[str, FactorValue] | None = None, **kwargs: Any) -> None:
        defaults = {
            "reset_noise_scale": 0.0,
            "terminate_when_unhealthy": False,
            "include_cfrc_ext_in_observation": False,
        }
        AntEnv.__init__(self, **self._gymnasium_kwargs(defaults, kwargs))
        self._init_causal(factors)
