"""MuJoCo locomotion envs with a hidden whole-body mass (Gymnasium v5 walkers and dm_control).

On a machine without a display, importing this package selects MuJoCo's headless EGL backend
(``MUJOCO_GL=egl``) unless ``MUJOCO_GL`` is already set (e.g. to ``osmesa``): Gymnasium's and
dm_control's renderers otherwise try GLFW first, which aborts the process without a display.
"""

import os

HEADLESS = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
"""No display: ``render_mode="human"`` is not offered and rendering goes through MUJOCO_GL."""
if HEADLESS:
    os.environ.setdefault("MUJOCO_GL", "egl")

from cc_envs.locomotion.mass import MASS_FACTORS, MASS_GRID, PAPER_CODE_MASS_GRID, MassScaler  # noqa: E402

__all__ = ["HEADLESS", "MASS_FACTORS", "MASS_GRID", "PAPER_CODE_MASS_GRID", "MassScaler"]
