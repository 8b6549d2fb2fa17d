"""dm_control suite domains with a hidden whole-body mass, as Gymnasium envs.

``DMCMassEnv(domain, task)`` loads the task through dm_control's own suite loader
(``dm_control.suite.load``) and exposes it with Gymnasium's API and this suite's causal-env API
(factor ``mass_scale``, applied as in :class:`~cc_envs.locomotion.mass.MassScaler`). The
observation is dm_control's observation dict flattened in its key order; ``observation_slices``
names each key.

dm_control draws a random start pose on every reset (joint angles; the cheetah then settles for
200 physics steps). For experiments every sub-env must start alike, so by default each reset draws
the start pose from the same seed (``start_seed``, set by ``reset(seed=...)``);
``random_start=True`` keeps drawing new poses from that seed's stream, for RL.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from cc_envs.factors import FactorValue
from cc_envs.locomotion import HEADLESS
from cc_envs.locomotion.mass import MassFactorMixin, MassScaler
from cc_envs.locomotion.quiet import settotalmass_warning_dropped

DMC_TASKS = {
    ("cheetah", "run"),
    ("hopper", "hop"),
    ("hopper", "stand"),
    ("walker", "walk"),
    ("walker", "run"),
}
"""(domain, task) pairs offered (the paper's bodies that dm_control has)."""


class DMCMassEnv(MassFactorMixin, gym.Env[np.ndarray, np.ndarray]):
    """A dm_control suite task with factor ``mass_scale`` in [0.5, 1.5].

    Parameters
    ----------
    domain, task
        dm_control suite names, e.g. ``"cheetah", "run"`` (observation (17,), action (6,)),
        ``"hopper", "hop"`` ((15,), (4,)), ``"walker", "walk"`` ((24,), (6,)).
    factors
        Initial causal factors (default ``mass_scale=1``).
    random_start
        Draw a new start pose on every reset (RL) instead of the same one (experiments).
    render_mode, render_width, render_height, camera_id
        ``"rgb_array"`` renders ``physics.render`` frames (H, W, 3) uint8.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        domain: str = "cheetah",
        task: str = "run",
        factors: Mapping[str, FactorValue] | None = None,
        random_start: bool = False,
        render_mode: str | None = None,
        render_width: int = 320,
        render_height: int = 240,
        camera_id: int = 0,
    ) -> None:
        if (domain, task) not in DMC_TASKS:
            raise ValueError(f"unknown dm_control task {(domain, task)!r}; choose one of {sorted(DMC_TASKS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        from dm_control import suite

        self.domain, self.task_name = domain, task
        self.random_start = bool(random_start)
        self.render_mode = render_mode
        self.render_width, self.render_height, self.camera_id = (
            int(render_width),
            int(render_height),
            camera_id,
        )
        self.start_seed = 0
        with settotalmass_warning_dropped():  # dm_control's cheetah.xml uses it
            self._dm = suite.load(
                domain, task, task_kwargs={"random": np.random.RandomState(self.start_seed)}
            )
        self.physics = self._dm.physics
        """dm_control's Physics; ``physics.model.ptr`` is the ``mujoco.MjModel``."""
        self.model, self.data = self.physics.model.ptr, self.physics.data.ptr
        self._scaler = MassScaler(self.model, self.data)
        self._init_factors(factors)

        spec = self._dm.observation_spec()
        self.observation_slices: dict[str, slice] = {}
        """dm_control observation key -> slice of the flat observation."""
        start = 0
        for key, array_spec in spec.items():
            width = int(np.prod(array_spec.shape))
            self.observation_slices[key] = slice(start, start + width)
            start += width
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(start,), dtype=np.float64)
        action = self._dm.action_spec()
        self.action_space = spaces.Box(
            action.minimum.astype(np.float32), action.maximum.astype(np.float32), dtype=np.float32
        )
        self.frame_skip = int(round(self._dm.control_timestep() / self.physics.timestep()))
        """Physics steps per env step."""
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._dm.control_timestep()}

    @property
    def dt(self) -> float:
        """Duration of one env step in seconds (dm_control's control timestep)."""
        return float(self._dm.control_timestep())

    @property
    def default_curiosity_features(self) -> tuple[str, ...]:
        """The whole observation (every dm_control observation key)."""
        return tuple(self.observation_slices)

    def _flat(self, observation: Mapping[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in observation.values()])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset to the start pose of ``start_seed`` (a new one per reset with ``random_start``).

        ``options={"factors": {...}}`` intervenes first; ``info["factors"]`` holds the factors.
        """
        super().reset(seed=seed)
        self._reset_options(options)
        if seed is not None:
            self.start_seed = int(seed)
        if seed is not None or not self.random_start:
            self._dm.task._random = np.random.RandomState(self.start_seed)
        time_step = self._dm.reset()
        return self._flat(time_step.observation), self._factor_info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One dm_control step; ``terminated`` when dm_control ends the episode with discount 0.

        Raises
        ------
        ValueError
            For an action of the wrong shape or with NaN/inf.
        """
        a = self._check_action(action)
        time_step = self._dm.step(a)
        last = time_step.last()
        terminated = bool(last and time_step.discount == 0.0)
        truncated = bool(last and not terminated)
        reward = float(time_step.reward or 0.0)
        return (
            self._flat(time_step.observation),
            reward,
            terminated,
            truncated,
            self._factor_info(),
        )

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame for ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array":
            return None
        return self.physics.render(
            height=self.render_height, width=self.render_width, camera_id=self.camera_id
        )

    def _get_sim_state(self) -> dict[str, Any]:
        dm = self._dm
        return {
            "data": self.data,
            "step_count": dm._step_count,
            "reset_next_step": dm._reset_next_step,
            "task_random": dm.task._random,
            "start_seed": self.start_seed,
        }

    def _set_sim_state(self, state: Mapping[str, Any]) -> None:
        mujoco.mj_copyData(self.data, self.model, state["data"])
        dm = self._dm
        dm._step_count = state["step_count"]
        dm._reset_next_step = state["reset_next_step"]
        dm.task._random = state["task_random"]
        self.start_seed = state["start_seed"]

    def close(self) -> None:
        """Free dm_control's physics."""
        if hasattr(self.physics, "free"):
            self.physics.free()


__all__ = ["DMC_TASKS", "DMCMassEnv", "HEADLESS"]
