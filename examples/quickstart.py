"""Quick start: random open-loop plans applied to the paper's Mass grid (5 blocks, 0.1-0.5 kg).

Every env starts from the same state and differs only in the block mass, so any difference in
the block trajectories is caused by the mass. Some random plans miss the block altogether; finding
plans whose outcome separates the masses is what causal curiosity does.
Run: ``python examples/quickstart.py``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import cc_envs  # noqa: F401  (registers the env IDs)

HORIZON, REPEAT = 6, 33  # the paper's plan: 6 joint targets, each held 33 steps of 4 ms


def main(seed: int = 0, plans: int = 3) -> None:
    rng = np.random.default_rng(seed)
    probe = gym.make("CausalMass-v0")
    grid = probe.unwrapped.experiment_grid()
    probe.close()
    for index in range(plans):
        plan = np.repeat(rng.uniform(-1.0, 1.0, size=(HORIZON, 9)), REPEAT, axis=0)
        print(f"plan {index}")
        run_plan(plan, grid)


def run_plan(plan: np.ndarray, grid: list[dict]) -> None:
    """Apply ``plan`` (T, 9) to one env per factor dict of ``grid`` and print the outcome."""
    print(f"{'mass (kg)':>10} {'moved (m)':>10} {'max height (m)':>15}")
    for factors in grid:
        env = gym.make("CausalMass-v0", factors=factors)
        obs, info = env.reset()
        part = env.unwrapped.observation_slices["block_position"]
        positions = [obs[part]]
        for action in plan:
            obs, _, terminated, truncated, info = env.step(action)
            positions.append(obs[part])
        positions = np.array(positions)
        moved = np.linalg.norm(positions[-1, :2] - positions[0, :2])
        print(f"{info['factors']['mass']:>10.2f} {moved:>10.4f} {positions[:, 2].max():>15.4f}")
        env.close()


if __name__ == "__main__":
    main()
