"""The whole-body mass factor of the locomotion envs, applied consistently to a MuJoCo model.

Scaling ``body_mass`` alone leaves every derived constant stale (``body_subtreemass``,
``dof_invweight0``, ``actuator_acc0``, ...; mujoco #609, #764), and a body whose mass grows k times
at the same shape has k times the rotational inertia. :class:`MassScaler` therefore scales masses
*and* inertias of every body by the same factor and recomputes the derived constants with
``mujoco.mj_setConst``, which matches a model compiled from an XML with the scaled inertials.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from cc_envs.core import CausalEnv, CEMSettings, FactorDeclaration
from cc_envs.factors import Factor, FactorSpace, FactorValue

MASS_FACTORS = FactorSpace(
    [
        Factor(
            "mass_scale",
            low=0.5,
            high=1.5,
            default=1.0,
            unit="x default",
            description="every body's mass and inertia, relative to the default model",
        )
    ]
)
"""The causal factor of every locomotion env: one whole-body mass scale."""

MASS_GRID = tuple(float(k) for k in np.round(np.linspace(0.5, 1.5, 10), 12))
"""Default experiment grid: 10 envs spanning 0.5x-1.5x (the paper's text)."""

PAPER_CODE_MASS_GRID = tuple(round(0.5 + 0.1 * i, 10) for i in range(10))
"""The paper's code: 0.5, 0.6, ..., 1.4."""

MUJOCO_EXPERIMENT = CEMSettings(horizon=10, action_repeat=5, num_plans=10, iterations=1)
"""The paper's code for MuJoCo: 10 actions held 5 steps, 10 random plans, one CEM iteration (the
``experiment_defaults`` of the locomotion envs but the Ant's)."""


class MassScaler:
    """Scales every body of ``model`` relative to the masses and inertias it had when created.

    Parameters
    ----------
    model, data
        A compiled model at its default masses, and a data of it (``mj_setConst`` needs one).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data
        self.default_mass = model.body_mass.copy()
        self.default_inertia = model.body_inertia.copy()
        self.scale = 1.0

    def apply(self, scale: float) -> None:
        """Set masses (nbody,) and inertias (nbody, 3) to ``scale`` x the defaults, then ``mj_setConst``.

        ``mj_setConst`` recomputes the constants that depend on masses at ``qpos0``; it leaves the
        data's state as it is (reset the env afterwards for a clean start).
        """
        scale = float(scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"mass scale must be a positive finite number, got {scale!r}")
        self.model.body_mass[:] = self.default_mass * scale
        self.model.body_inertia[:] = self.default_inertia * scale
        mujoco.mj_setConst(self.model, self.data)
        self.scale = scale

    @property
    def total_mass(self) -> float:
        """Total mass of the model (kg)."""
        return float(self.model.body_mass.sum())


class MassFactorMixin(CausalEnv):
    """The causal-env contract for a MuJoCo env whose one factor is ``mass_scale``.

    The env sets ``self._scaler`` (a :class:`MassScaler`) and calls :meth:`_init_factors`. A copy
    gets the whole ``MjData`` (state, warm start and the derived quantities that rewards read, such
    as body positions), so it continues bit-identically.
    """

    factor_space: FactorSpace = MASS_FACTORS
    _scaler: MassScaler

    def _init_factors(self, factors: Mapping[str, FactorValue] | None) -> dict[str, FactorValue]:
        values = super()._init_factors(factors)
        self._scaler.apply(float(self._factors["mass_scale"]))
        return values

    @property
    def training_space(self) -> FactorSpace:
        """The factors the paper trained on: mass scale 0.5-1.5."""
        return MASS_FACTORS

    @property
    def experiment_defaults(self) -> CEMSettings:
        """The paper's code for MuJoCo (:data:`MUJOCO_EXPERIMENT`): 10 actions held 5 steps, 10
        random plans, one CEM iteration."""
        return MUJOCO_EXPERIMENT

    def experiment_grid(self) -> list[dict[str, FactorValue]]:
        """The default population: 10 mass scales spanning 0.5x-1.5x."""
        return [{"mass_scale": k} for k in MASS_GRID]

    @classmethod
    def declare_factors(cls, **kwargs: Any) -> FactorDeclaration:
        """Mass scale 0.5-1.5 and the 10-scale grid, whatever the arguments."""
        return FactorDeclaration(MASS_FACTORS, MASS_FACTORS, tuple({"mass_scale": k} for k in MASS_GRID))

    def _apply_factors(self, changed: Mapping[str, FactorValue]) -> None:
        """``do(mass_scale = k)`` scales every body's mass and inertia by k, at once in the running
        simulation; call ``reset`` for a clean start state."""
        self._scaler.apply(float(self._factors["mass_scale"]))

    @property
    def total_mass(self) -> float:
        """Total body mass (kg) at the current scale."""
        return self._scaler.total_mass

    def _get_sim_state(self) -> Any:
        return {"data": self._scaler.data}  # MjData pickles and deep-copies with its arrays

    def _set_sim_state(self, state: Any) -> None:
        mujoco.mj_copyData(self._scaler.data, self._scaler.model, state["data"])
