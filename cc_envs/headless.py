"""Rendering without a display: importing :mod:`cc_envs` selects MuJoCo's headless EGL backend.

On a machine without a display, ``MUJOCO_GL=egl`` is set unless ``MUJOCO_GL`` is already set (e.g.
to ``osmesa``): MuJoCo's, Gymnasium's and dm_control's renderers otherwise try GLFW first, which
fails (or aborts the process) without a display. MuJoCo reads the variable when it is first
imported, so the package sets it before any of its modules imports MuJoCo; a program that
imported MuJoCo before ``cc_envs`` keeps the backend it chose.
"""

import os

HEADLESS = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
"""No display: ``render_mode="human"`` is not offered and rendering goes through ``MUJOCO_GL``."""
if HEADLESS:
    os.environ.setdefault("MUJOCO_GL", "egl")
