"""Gymnasium's Pendulum-v1 swing-up with the pole's length and mass as hidden causal factors.

The dynamics are Pendulum-v1's (a uniform rod on a frictionless pivot, semi-implicit Euler with
``dt = 0.05`` s), written here in closed form so that one function steps a single env or a whole
population of envs for every plan at once (:func:`pendulum_batched_rollout`, the rollout engine's
fast path). See :class:`CausalPendulumEnv` for the manual.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cc_envs.checks import check_int
from cc_envs.core import BatchedRollout, CausalEnv, CEMSettings, FactorDeclaration, FactorRelation
from cc_envs.factors import Factor, FactorSpace, FactorValue

PENDULUM_FACTORS = FactorSpace(
    [
        Factor("length", low=0.5, high=2.0, default=1.0, unit="m", description="the pole's length"),
        Factor("mass", low=0.5, high=2.0, default=1.0, unit="kg", description="the pole's mass"),
    ]
)
"""The causal factors of ``CausalPendulum-v0`` and the values the dynamics accept."""

PENDULUM_GRID_LENGTHS = (0.75, 1.0, 1.25, 1.5)
"""Pole lengths (m) of the default experiment grid."""

PENDULUM_GRID_MASSES = (0.75, 1.0, 1.25, 1.5)
"""Pole masses (kg) of the default experiment grid."""

PENDULUM_TRAINING_FACTORS = FactorSpace(
    [PENDULUM_FACTORS["length"].with_bounds(0.75, 1.5), PENDULUM_FACTORS["mass"].with_bounds(0.75, 1.5)]
)
"""The span of the default grid: what sampled populations (``make_population(num_envs=N)``) draw from."""


def pole_inertia(factors: Mapping[str, FactorValue]) -> float:
    """The pole's moment of inertia about the pivot, ``m l^2 / 3`` (kg m^2): what sets the response
    to a torque, and a quantity a split may follow rather than one factor."""
    return float(factors["mass"]) * float(factors["length"]) ** 2 / 3.0


PENDULUM_RELATIONS: Mapping[str, FactorRelation] = MappingProxyType({"inertia": pole_inertia})
"""The env's ``factor_relations``: the pole's inertia, which mixes both factors."""

# Experiments: 6 torques each held 33 steps, 198 steps (9.9 s, inside the 200-step episode)
# from rest. A torque held 1.65 s, about one small-angle period (1.40-1.99 s for the grid's
# 0.75-1.5 m), starts a swing about a shifted equilibrium whose timing at the next switch is
# set by the length alone (its size by mass and length): the trajectories part by length.
# Shorter holds pump the swing in resonance and the split follows the inertia m l^2, which
# mixes both factors. Measured on the grid, root split aligned >= 0.9 with length (10 plans, 3
# CEM iterations, 20 seeds): 6 x 33 in 20 (always the 0.75 m poles apart), 4 x 33 in 20,
# 5 x 40 in 17, 10 x 10 in 12 (with the inertia in 20), 4 x 25 in 2; 8 x 25 split by mass in
# 7 and by length in 6. 6 x 33 also isolates length on 10 of 10 sampled populations of 16, and
# with the paper's CEM budget (30 plans, 10 iterations) in 10 of 10 seeds (10 x 10: 5).
PENDULUM_EXPERIMENT = CEMSettings(horizon=6, action_repeat=33)
"""The env's ``experiment_defaults``: 6 torques each held 33 steps, the paper's CEM budget."""


def angle_normalize(theta: np.ndarray) -> np.ndarray:
    """``theta`` wrapped into [-pi, pi)."""
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def pendulum_gains(g: float, length: float, mass: float) -> tuple[float, float]:
    """``(3 g / (2 l), 3 / (m l^2))``: the angular acceleration per unit ``sin(theta)`` (gravity on a
    uniform rod, ``m g l/2 sin(theta) / I``) and per N m of torque (``1 / I``), ``I = m l^2 / 3``."""
    return 3.0 * g / (2.0 * length), 3.0 / (mass * length**2)


def pendulum_update(
    theta: np.ndarray,
    speed: np.ndarray,
    torque: np.ndarray,
    gains: tuple[Any, Any],
    dt: float,
    max_speed: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One semi-implicit Euler step of Pendulum-v1 (``theta = 0`` upright), elementwise.

    Parameters
    ----------
    theta, speed
        Angles (rad) and angular velocities (rad/s), arrays of one shape (or broadcastable).
    torque
        Torques (N m), already clipped to the action bounds.
    gains
        :func:`pendulum_gains` (floats, or arrays broadcastable to ``theta``).
    dt, max_speed
        Step (s) and the speed bound (rad/s) the new speed is clipped to.

    Returns
    -------
    tuple of np.ndarray
        The new angles and speeds: the speed is updated first, then the angle with the new speed.
    """
    gravity_gain, torque_gain = gains
    acceleration = gravity_gain * np.sin(theta) + torque_gain * torque
    speed = np.clip(speed + acceleration * dt, -max_speed, max_speed)
    return theta + speed * dt, speed


def pendulum_observations(theta: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Observations (..., 3) float32, ``(cos theta, sin theta, theta_dot)``, of states (...)."""
    return np.stack([np.cos(theta), np.sin(theta), speed], axis=-1).astype(np.float32)


def pendulum_batched_rollout(
    envs: Sequence[gym.Env], plans: np.ndarray, action_repeat: int, threads: int
) -> np.ndarray | None:
    """Every plan in every env at once, vectorised over (plan, env); None where it does not apply.

    Parameters
    ----------
    envs
        N :class:`CausalPendulumEnv` (unwrapped; factors and ``g`` may differ).
    plans
        (P, H, 1) torques; each is held ``action_repeat`` steps.
    action_repeat
        Env steps each action is held.
    threads
        Unused (one vectorised NumPy loop is faster than threads at these sizes).

    Returns
    -------
    np.ndarray or None
        (P, N, H x action_repeat, 3) observations after every step, bit-identical to stepping each
        env from its start state (a reset with :data:`cc_envs.rollout.EXPERIMENT_SEED`, the env's
        RNG left as it was); None for envs of another class or with other step constants, or plans
        of another shape or with NaN or inf (the generic path then runs and raises for those).
    """
    first = envs[0]
    constants = ("dt", "max_speed", "max_torque")
    pendulums = [env for env in envs if type(env) is type(first) and isinstance(env, CausalPendulumEnv)]
    if len(pendulums) != len(envs):
        return None
    if any(getattr(env, c) != getattr(first, c) for env in pendulums for c in constants):
        return None
    first = pendulums[0]
    plans = np.asarray(plans, dtype=np.float64)
    if plans.ndim != 3 or plans.shape[2:] != first.action_space.shape or not np.isfinite(plans).all():
        return None
    num_plans, horizon, _ = plans.shape
    starts = np.array([env.experiment_start_state() for env in pendulums])  # (N, 2)
    gains = np.array([pendulum_gains(env.g, env.length, env.mass) for env in pendulums])  # (N, 2)
    shape = (num_plans, len(envs))
    theta = np.ascontiguousarray(np.broadcast_to(starts[:, 0], shape))
    speed = np.ascontiguousarray(np.broadcast_to(starts[:, 1], shape))
    out = np.empty((num_plans, len(envs), horizon * action_repeat, 3))
    torques = np.clip(plans[:, :, 0], -first.max_torque, first.max_torque)  # (P, H)
    t = 0
    for h in range(horizon):
        torque = np.ascontiguousarray(torques[:, h : h + 1])  # (P, 1), broadcast over the envs
        for _ in range(action_repeat):
            theta, speed = pendulum_update(
                theta, speed, torque, (gains[:, 0], gains[:, 1]), first.dt, first.max_speed
            )
            out[:, :, t] = pendulum_observations(theta, speed)
            t += 1
    return out


class CausalPendulumEnv(CausalEnv, gym.Env[np.ndarray, np.ndarray]):
    """Pendulum-v1 swing-up with hidden causal factors ``length`` (m) and ``mass`` (kg).

    Description
    -----------
    Gymnasium's inverted pendulum: a uniform rod of length ``l`` and mass ``m`` turns about a
    frictionless pivot at one end, under gravity ``g``; a torque at the pivot swings it up. Its
    angle ``theta`` is 0 upright and pi hanging down, positive anticlockwise. Each step is one
    semi-implicit Euler step of ``dt = 0.05`` s::

        theta_dot' = clip(theta_dot + (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt, -8, 8)
        theta'     = theta + theta_dot' dt

    The torque limit (2 N m) is below the rod's gravity torque ``m g l / 2`` (5 N m at the
    defaults), so a swing-up must pump. The small-angle period about the bottom is
    ``2 pi sqrt(2 l / (3 g))``: it follows the length alone, while the response to a torque,
    ``1 / I`` with ``I = m l^2 / 3``, follows mass and length (``factor_relations["inertia"]``).

    Action space
    ------------
    ``Box(-2, 2, (1,), float32)``: the torque (N m). Values outside are clipped; a wrong shape, NaN
    or inf raises ``ValueError``.

    Observation space
    -----------------
    ``Box([-1, -1, -8], [1, 1, 8], (3,), float32)``: ``cos(theta)``, ``sin(theta)`` and
    ``theta_dot`` (rad/s). ``observation_slices`` names ``cos``, ``sin``, ``angle`` (both) and
    ``angular_velocity``; the curiosity reward compares the whole observation (``angle`` and
    ``angular_velocity``).

    Rewards
    -------
    ``-(theta_n^2 + 0.1 theta_dot^2 + 0.001 u^2)`` of the state before the step, ``theta_n`` the
    angle wrapped into [-pi, pi) and ``u`` the clipped torque: 0 at best, about -16.27 at worst.

    Starting state
    --------------
    Hanging down at rest, ``theta = pi``, ``theta_dot = 0``, on every reset: a causal env has no
    reset noise, so every env of an experiment starts alike. ``random_start=True`` draws
    ``theta`` in [-pi, pi] and ``theta_dot`` in [-1, 1] uniformly from the env's seeded
    ``np_random`` at every reset (Pendulum-v1's distribution, for RL).

    Episode end
    -----------
    Never terminated; ``CausalPendulum-v0`` is truncated after 200 steps (Gymnasium's
    ``TimeLimit``), 10 s.

    Parameters
    ----------
    factors
        Initial causal factors, validated (default ``length=1``, ``mass=1``: Pendulum-v1).
    render_mode
        None or ``"rgb_array"``: (240, 240, 3) uint8 frames drawn with NumPy, the pole as a thick
        line whose drawn length follows ``length`` and whose width follows ``mass``, and a bar at
        the bottom for the last torque.
    render_width, render_height
        The frame's size in pixels (default 240 x 240).
    random_start
        Draw the start state at every reset (RL) instead of hanging at rest (experiments).
    g
        Gravity (m/s^2), Pendulum-v1's ``g``; finite and >= 0.

    Attributes
    ----------
    data
        The state (theta, theta_dot), float64 (2,), updated in place; writing into it sets the state
        the next step starts from. ``state`` is a copy of it.

    Causal factors
    --------------
    ``length`` in [0.5, 2.0] m and ``mass`` in [0.5, 2.0] kg (validity bounds), set with
    ``factors=``, ``set_factors`` or ``reset(options={"factors": ...})`` (lasting across resets,
    taking effect at the next step); ``info["factors"]`` carries them. The default population
    (``experiment_grid()``) is 16 envs, length 0.75, 1.0, 1.25, 1.5 m x mass 0.75, 1.0, 1.25,
    1.5 kg; ``training_space`` is its span, [0.75, 1.5] for both.

    Experiments
    -----------
    ``experiment_defaults``: 6 torques each held 33 steps (9.9 s) from rest, the paper's CEM
    budget otherwise; the root split of the grid then isolates the length (the 0.75 m poles
    apart). ``rest_action()`` is zero torque.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # 1 / dt: frames in real time
    factor_space = PENDULUM_FACTORS
    dt = 0.05
    max_speed = 8.0
    max_torque = 2.0

    def __init__(
        self,
        factors: Mapping[str, FactorValue] | None = None,
        render_mode: str | None = None,
        random_start: bool = False,
        g: float = 10.0,
        render_width: int = 240,
        render_height: int = 240,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not math.isfinite(g) or g < 0:
            raise ValueError(f"g must be a finite number >= 0, got {g!r}")
        for name, size in (("render_width", render_width), ("render_height", render_height)):
            check_int(name, size, 16)
        self.render_mode = render_mode
        self.render_width, self.render_height = int(render_width), int(render_height)
        self.random_start = bool(random_start)
        self.g = float(g)
        high = np.array([1.0, 1.0, self.max_speed], dtype=np.float32)
        self.observation_space = spaces.Box(low=-high, high=high, dtype=np.float32)
        self.action_space = spaces.Box(-self.max_torque, self.max_torque, shape=(1,), dtype=np.float32)
        self.observation_slices: dict[str, slice] = {
            "cos": slice(0, 1),
            "sin": slice(1, 2),
            "angle": slice(0, 2),
            "angular_velocity": slice(2, 3),
        }
        """Name -> slice of every part of the observation (``angle`` is ``cos`` and ``sin``)."""
        self._init_factors(factors)
        self._gains = self._compute_gains()
        self.data = np.array([np.pi, 0.0])
        """The simulator's state, (theta, theta_dot) float64, updated in place by ``reset`` and
        ``step`` (writing into it sets the state for the next step)."""
        self._last_torque: float | None = None

    # -- causal factors --------------------------------------------------------------------------
    @property
    def length(self) -> float:
        """The pole's length (m), the causal factor ``length``."""
        return float(self._factors["length"])

    @property
    def mass(self) -> float:
        """The pole's mass (kg), the causal factor ``mass``."""
        return float(self._factors["mass"])

    def _compute_gains(self) -> tuple[float, float]:
        return pendulum_gains(self.g, self.length, self.mass)

    def _apply_factors(self, changed: Mapping[str, FactorValue]) -> None:
        """``do(length = l, mass = m)`` changes the dynamics from the next step on; the state stays."""
        self._gains = self._compute_gains()

    @property
    def training_space(self) -> FactorSpace:
        """Length and mass in [0.75, 1.5]: the span of :meth:`experiment_grid`."""
        return PENDULUM_TRAINING_FACTORS

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The default population: 16 envs, length 0.75-1.5 m x mass 0.75-1.5 kg (4 x 4)."""
        return [{"length": ln, "mass": m} for ln in PENDULUM_GRID_LENGTHS for m in PENDULUM_GRID_MASSES]

    @classmethod
    def declare_factors(cls, **kwargs: Any) -> FactorDeclaration:
        """Length and mass, their training span and the 4 x 4 grid, whatever the arguments."""
        grid = tuple({"length": ln, "mass": m} for ln in PENDULUM_GRID_LENGTHS for m in PENDULUM_GRID_MASSES)
        return FactorDeclaration(PENDULUM_FACTORS, PENDULUM_TRAINING_FACTORS, grid)

    @classmethod
    def batched_rollout_for(cls, **kwargs: Any) -> BatchedRollout | None:
        """The rollout engine's fast path, whatever the arguments: every plan in every env in one
        vectorised NumPy loop (:func:`pendulum_batched_rollout`)."""
        return pendulum_batched_rollout

    @property
    def default_curiosity_features(self) -> tuple[str, ...]:
        """The whole observation: ``angle`` (cos, sin) and ``angular_velocity``."""
        return ("angle", "angular_velocity")

    @property
    def experiment_defaults(self) -> CEMSettings:
        """:data:`PENDULUM_EXPERIMENT`: 6 torques each held 33 steps (9.9 s) from rest."""
        return PENDULUM_EXPERIMENT

    @property
    def factor_relations(self) -> Mapping[str, FactorRelation]:
        """:data:`PENDULUM_RELATIONS`: ``inertia``, the pole's ``m l^2 / 3``."""
        return PENDULUM_RELATIONS

    def rest_action(self) -> np.ndarray:
        """Zero torque: the pendulum hangs still from its start state."""
        return np.zeros(1, dtype=np.float32)

    def experiment_start_state(self) -> np.ndarray:
        """(theta, theta_dot) after the reset every experiment starts from (one with
        :data:`cc_envs.rollout.EXPERIMENT_SEED`); the env's RNG and state are left as they were."""
        from cc_envs.rollout import EXPERIMENT_SEED

        saved_rng = self._np_random, self._np_random_seed
        saved_state = self._get_sim_state()
        try:
            self.reset(seed=EXPERIMENT_SEED)
            return self.data.copy()
        finally:
            self._np_random, self._np_random_seed = saved_rng
            self._set_sim_state(saved_state)

    # -- gymnasium API ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start hanging at rest (or drawn, ``random_start``); ``options={"factors": {...}}``
        intervenes first. ``info["factors"]`` carries the factors."""
        self._reset_options(options)
        super().reset(seed=seed)
        if self.random_start:
            high = np.array([np.pi, 1.0])
            self.data[:] = self.np_random.uniform(low=-high, high=high)
        else:
            self.data[:] = (np.pi, 0.0)
        self._last_torque = None
        return self._observation(), self._factor_info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of ``dt``; the torque is clipped to [-2, 2] N m.

        Raises
        ------
        ValueError
            If ``action`` does not have shape (1,) or holds NaN or inf.
        """
        torque = np.clip(self._check_action(action), -self.max_torque, self.max_torque)
        theta, speed = self.data[0:1], self.data[1:2]
        cost = angle_normalize(theta) ** 2 + 0.1 * speed**2 + 0.001 * torque**2
        theta, speed = pendulum_update(theta, speed, torque, self._gains, self.dt, self.max_speed)
        self.data[0], self.data[1] = theta[0], speed[0]
        self._last_torque = float(torque[0])
        return self._observation(), -float(cost[0]), False, False, self._factor_info()

    def _observation(self) -> np.ndarray:
        return pendulum_observations(self.data[0:1], self.data[1:2])[0]

    @property
    def state(self) -> np.ndarray:
        """(theta, theta_dot), a copy; ``theta`` is not wrapped (as in Pendulum-v1)."""
        return self.data.copy()

    # -- pickling and copying ----------------------------------------------------------------------
    def _get_sim_state(self) -> Any:
        return {"data": self.data.copy(), "last_torque": self._last_torque}

    def _set_sim_state(self, state: Any) -> None:
        self.data[:] = state["data"]
        self._last_torque = state["last_torque"]

    # -- rendering ---------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """An RGB frame (render_height, render_width, 3) uint8 for ``render_mode="rgb_array"``, else
        None (with Gymnasium's warning)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode; "
                "pass render_mode='rgb_array' to make the env."
            )
            return None
        return draw_pendulum(
            float(self.data[0]),
            self.length,
            self.mass,
            self._last_torque,
            self.max_torque,
            self.render_width,
            self.render_height,
        )


def draw_pendulum(
    theta: float, length: float, mass: float, torque: float | None, max_torque: float, width: int, height: int
) -> np.ndarray:
    """A (height, width, 3) uint8 picture: the pivot at the centre, the pole of ``length`` (the
    longest valid pole, 2 m, reaches 90 % of the half-side of the frame's shorter side) at angle
    ``theta`` (0 up, anticlockwise), its width growing with ``mass``, and the torque as a bar along
    the bottom (rightwards: anticlockwise)."""
    frame = np.full((height, width, 3), 255, dtype=np.uint8)
    rows, cols = np.mgrid[0:height, 0:width].astype(np.float64)
    side = min(width, height)
    centre_col, centre_row = (width - 1) / 2.0, (height - 1) / 2.0
    reach = 0.45 * side * length / PENDULUM_FACTORS["length"].bounds[1]
    d_col, d_row = -reach * math.sin(theta), -reach * math.cos(theta)  # pivot -> tip
    # Distance of every pixel from the segment pivot -> tip.
    x, y = cols - centre_col, rows - centre_row
    along = np.clip((x * d_col + y * d_row) / max(d_col**2 + d_row**2, 1e-12), 0.0, 1.0)
    distance = np.hypot(x - along * d_col, y - along * d_row)
    frame[distance <= side * (0.012 + 0.012 * mass)] = (204, 77, 77)
    frame[np.hypot(x, y) <= 0.02 * side] = (40, 40, 40)
    if torque:
        bar = int(round(0.45 * side * abs(torque) / max_torque))
        middle = int(centre_col)
        lo, hi = (middle, middle + bar) if torque > 0 else (middle - bar, middle)
        frame[height - int(0.06 * side) : height - int(0.03 * side), lo : hi + 1] = (77, 77, 204)
    return frame
