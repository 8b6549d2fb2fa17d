"""MuJoCo locomotion envs with a hidden whole-body mass (Gymnasium v5 walkers and dm_control).

Rendering without a display goes through MuJoCo's EGL backend (:mod:`cc_envs.headless`).
"""

from cc_envs.headless import HEADLESS
from cc_envs.locomotion.mass import MASS_FACTORS, MASS_GRID, PAPER_CODE_MASS_GRID, MassScaler

__all__ = ["HEADLESS", "MASS_FACTORS", "MASS_GRID", "PAPER_CODE_MASS_GRID", "MassScaler"]
