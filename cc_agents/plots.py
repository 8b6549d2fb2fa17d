"""Pictures of discovered experiments and trained policies: clustered trajectories, trees, learning
curves and videos of the behaviour.

Matplotlib runs headless (Agg); every picture is rendered in memory and written with
:func:`cc_agents.io.write_atomic`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from cc_agents.io import write_atomic

CLUSTER_COLOURS = ("tab:blue", "tab:red")


def plot_clustered_trajectories(
    values: np.ndarray,
    bits: Sequence[int] | np.ndarray,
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
    return _save(fig, path)


def _save(fig: Any, path: str | os.PathLike) -> Path:
    """Render ``fig`` in the format ``path``'s suffix names (e.g. PNG), write it, close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format=path.suffix.lstrip(".") or None, dpi=120)
    finally:
        plt.close(fig)
    return write_atomic(path, buffer.getvalue())


def plot_tree(nodes: Sequence[Mapping[str, Any]], path: str | os.PathLike, title: str = "") -> Path:
    """Draw the experiment tree: one box per split node with its size, isolated factor and score.

    ``nodes`` are the rows of ``report.json`` (``path``, ``num_envs``, ``isolates``, ``score``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth = max((len(n["path"]) for n in nodes), default=0) + 1
    fig, ax = plt.subplots(figsize=(2.6 * 2 ** (depth - 1) + 1, 1.6 * depth + 0.6))
    positions = {}
    for n in nodes:
        level, index = len(n["path"]), int(n["path"], 2) if n["path"] else 0
        positions[n["path"]] = ((index + 0.5) / 2**level, -level)
    for n in nodes:
        x, y = positions[n["path"]]
        parent = n["path"][:-1]
        if n["path"] and parent in positions:
            px, py = positions[parent]
            ax.plot([px, x], [py, y], color="0.6", zorder=1)
            ax.text((px + x) / 2, (py + y) / 2, f"bit {n['path'][-1]}", fontsize=7, ha="center", color="0.3")
        score = "-inf" if n["score"] is None else f"{n['score']:.3g}"
        label = f"{n['path'] or 'root'}: {n['num_envs']} envs\n{n['isolates'] or 'mixed'}\nscore {score}"
        colour = "#d9ead3" if n["isolates"] else "#f4cccc"
        ax.text(
            x,
            y,
            label,
            ha="center",
            va="center",
            fontsize=8,
            zorder=2,
            bbox={"boxstyle": "round", "facecolor": colour, "edgecolor": "0.4"},
        )
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-depth + 0.5, 0.5)
    ax.axis("off")
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_principal_components(
    features: np.ndarray, codes: np.ndarray, path: str | os.PathLike, title: str = ""
) -> Path:
    """The first two principal components of trajectories (N, T, F), coloured by binary code (N, L)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(features, dtype=np.float64).reshape(len(features), -1)
    x = x - x.mean(axis=0)
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    pcs = u[:, :2] * s[:2]
    if pcs.shape[1] < 2:
        pcs = np.column_stack([pcs, np.zeros(len(pcs))])
    from cc_agents.discovery.tree import format_code

    labels = [format_code(code) for code in np.asarray(codes)]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    cmap = plt.get_cmap("tab10")
    for k, label in enumerate(sorted(set(labels))):
        mine = [i for i, lab in enumerate(labels) if lab == label]
        ax.scatter(pcs[mine, 0], pcs[mine, 1], color=cmap(k % 10), label=f"code {label}", s=25)
    ax.set_xlabel("PC 1")
    ax.set_ylabel("PC 2")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def record_behaviour(
    env_id: str,
    env_kwargs: Mapping[str, Any],
    factors: Mapping[str, Any],
    plan: np.ndarray,
    action_repeat: int,
    path: str | os.PathLike,
    every: int | None = None,
    size: tuple[int, int] = (320, 240),
) -> Path:
    """Render ``plan`` (H, act_dim) in one env with ``factors`` to a GIF (every ``every``-th step).

    ``every`` defaults to a frame per ~1/66 of the experiment (every 3rd of TriFinger's 198 steps,
    every step of a walker's 50).
    """
    if every is None:
        every = max(1, len(plan) * action_repeat // 66)
    import gymnasium as gym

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
        # render_mode="rgb_array": every render is one (H, W, 3) frame.
        frames = [cast(np.ndarray, env.render())]
        for k, action in enumerate(np.repeat(np.asarray(plan), action_repeat, axis=0)):
            env.unwrapped.step(action)
            if (k + 1) % every == 0:
                frames.append(cast(np.ndarray, env.render()))
    finally:
        env.close()
    fps = max(1, round(1.0 / (every * env.unwrapped.dt))) if hasattr(env.unwrapped, "dt") else 20
    return write_video(frames, fps, path)


def write_video(frames: Sequence[np.ndarray], fps: float, path: str | os.PathLike) -> Path:
    """Write RGB ``frames`` (H, W, 3) as an animation in the format of ``path``'s suffix (GIF)."""
    import imageio.v3 as iio

    path = Path(path)
    video = iio.imwrite(
        "<bytes>", np.stack(frames), extension=path.suffix, duration=1000 / min(fps, 50), loop=0
    )
    return write_atomic(path, video)


def record_policy(
    policy: Any, env: Any, factors: Mapping[str, Any], path: str | os.PathLike, seed: int = 0, every: int = 1
) -> tuple[Path, float]:
    """One episode of ``policy`` (``predict(obs, deterministic=True)``, an SB3 model) in ``env``
    (made with ``render_mode="rgb_array"``) with ``factors``, as an animation; returns the path and
    the episode's return."""
    obs, _ = env.reset(seed=seed, options={"factors": dict(factors)})
    frames, total, done, k = [env.render()], 0.0, False, 0
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done, k = terminated or truncated, k + 1
        if k % every == 0 or done:
            frames.append(env.render())
    dt = getattr(env.unwrapped, "dt", 0.05)
    return write_video(frames, max(1.0, 1.0 / (every * dt)), path), total


def plot_learning_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    path: str | os.PathLike,
    title: str = "",
    ylabel: str = "episode return",
    window: int = 20,
    bands: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Path:
    """Learning curves: label -> (timesteps, returns) of every episode, smoothed over ``window`` episodes.

    ``bands``: label -> (low, high) at the same timesteps (e.g. a 95 % interval over seeds), drawn
    shaded behind the label's curve (used with ``window=1``: bands are not smoothed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for label, (steps, returns) in curves.items():
        steps, returns = np.asarray(steps, float), np.asarray(returns, float)
        if len(returns) == 0:
            continue
        k = max(1, min(window, len(returns)))
        smooth = np.convolve(returns, np.ones(k) / k, mode="valid")
        (line,) = ax.plot(steps[k - 1 :], smooth, label=label)
        if bands is not None and label in bands:
            low, high = (np.asarray(b, float) for b in bands[label])
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("training steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(curves) > 1:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
