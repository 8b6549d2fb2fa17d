"""The pictures README shows: the main job's trajectory plot and a frame of what it discovered.

Runs README's main job, ``causal-curiosity discover --env CausalMass-v0 --seed 0 --out RUN`` (the
paper's Mass experiment; skipped where ``RUN`` already holds its ``report.json``), then writes into
``docs/figures/``:

- ``discovery_mass_trajectories.png``: the run's ``trajectories_root.png`` (the block's height in
  every env, coloured by the cluster the experiment put it in);
- ``discovery_mass_frames.png``: one frame of each cluster's GIF side by side, taken where the two
  envs' frames differ most (the moment the plan treats the light and the heavy block differently).

    python experiments/readme_figures.py [--run runs/readme_mass]
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path

import numpy as np

from cc_agents.io import write_atomic

REPO = Path(__file__).resolve().parents[1]
FIGURES = REPO / "docs" / "figures"
MAIN_JOB = ["discover", "--env", "CausalMass-v0", "--seed", "0"]


def run_main_job(run: Path) -> None:
    """README's main job into ``run`` (nothing to do where it finished before)."""
    if (run / "report.json").is_file():
        return
    command = [sys.executable, "-m", "cc_agents.cli", *MAIN_JOB, "--out", str(run)]
    subprocess.run(command, check=True, cwd=REPO)


def frames_side_by_side(gifs: list[Path]) -> np.ndarray:
    """One frame per GIF (all of the same length and size), at the step where they differ most,
    side by side with a white gap: (H, W, 3) uint8."""
    import imageio.v3 as iio

    videos = [np.asarray(iio.imread(gif, index=None))[..., :3] for gif in gifs]
    steps = min(len(v) for v in videos)
    difference = [np.abs(videos[0][t].astype(int) - videos[-1][t].astype(int)).sum() for t in range(steps)]
    t = int(np.argmax(difference))
    gap = np.full((videos[0].shape[1], 8, 3), 255, dtype=np.uint8)
    parts: list[np.ndarray] = []
    for video in videos:
        parts += [video[t], gap]
    return np.concatenate(parts[:-1], axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, default=REPO / "runs" / "readme_mass")
    args = parser.parse_args()
    run_main_job(args.run)
    plot = (args.run / "trajectories_root.png").read_bytes()
    write_atomic(FIGURES / "discovery_mass_trajectories.png", plot)
    gifs = sorted(args.run.glob("behaviour_root_bit*.gif"))
    if len(gifs) != 2:
        raise SystemExit(f"expected one GIF per cluster in {args.run}, found {[g.name for g in gifs]}")
    import imageio.v3 as iio

    buffer = io.BytesIO()
    iio.imwrite(buffer, frames_side_by_side(gifs), extension=".png")
    write_atomic(FIGURES / "discovery_mass_frames.png", buffer.getvalue())
    print(f"wrote {FIGURES / 'discovery_mass_trajectories.png'} and {FIGURES / 'discovery_mass_frames.png'}")


if __name__ == "__main__":
    main()
