"""Pictures of discovered experiments: clustered trajectories and videos of the behaviour.

Matplotlib runs headless (Agg); every file is written to a temporary name and renamed into place.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

CLUSTER_COLOURS = ("tab:blue", "tab:red")


def _atomic_target(path: str | os.PathLike) -> tuple[Path, Path]:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    return path, Path(tmp)


def plot_clustered_trajectories(
    values: np.ndarray,
    bits: Sequence[int],
    labels: Sequence[str],
    path: str | os.PathLike,
    dt: float = 1.0,
    ylabel: str = "block height (m)",
    title: str = "",
) -> Path:
    """One line per env of ``values`` (n, T) over time, coloured by its bit (the seed's Fig. D).

    Parameters
    ----------
    values
        (n, T) one scalar feature per step (e.g. the block's height in m).
    bits
        (n,) the env's cluster.
    labels
        (n,) legend text per env (e.g. ``"mass=0.1"``).
    dt
        Seconds per step.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.asarray(values)
    t = np.arange(1, values.shape[1] + 1) * dt
    fig, ax = plt.subplots(figsize=(7, 4))
    for row, bit, label in zip(values, bits, labels):
        ax.plot(t, row, color=CLUSTER_COLOURS[int(bit)], label=f"{label} (bit {int(bit)})", alpha=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(labels) <= 12:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path, tmp = _atomic_target(path)
    try:
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return path


def record_behaviour(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    factors: Mapping[str, Any],
    plan: np.ndarray,
    action_repeat: int,
    path: str | os.PathLike,
    every: int = 3,
    size: tuple[int, int] = (320, 240),
) -> Path:
    """Render ``plan`` (H, act_dim) in one env with ``factors`` to a GIF (every ``every``-th step)."""
    import gymnasium as gym
    import imageio.v3 as iio

    env = gym.make(
        env_id,
        factors=dict(factors),
        render_mode="rgb_array",
        render_width=size[0],
        render_height=size[1],
        **env_kwargs,
    )
    try:
        env.reset()
        frames = [env.render()]
        for k, action in enumerate(np.repeat(np.asarray(plan), action_repeat, axis=0)):
            env.unwrapped.step(action)
            if (k + 1) % every == 0:
                frames.append(env.render())
    finally:
        env.close()
    fps = max(1, round(1.0 / (every * env.unwrapped.dt))) if hasattr(env.unwrapped, "dt") else 20
    path, tmp = _atomic_target(path)
    try:
        iio.imwrite(tmp, np.stack(frames), duration=1000 / min(fps, 50), loop=0)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
