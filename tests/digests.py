"""Digests of what every registered env does for fixed plans and seeds.

``tests/data/digests.json`` was written by ``python tests/digests.py --write`` on the code as it
stood before the causal-env contract, the multi-block scene and the rollout engine were built;
``test_digests.py`` recomputes the digests and requires them unchanged, so that those changes
leave every existing ID bit-identical (observations, rewards, episode ends). IDs registered later
are recorded when they are added (``--add``: only the cases missing from the file), as are the
TriFinger IDs on MuJoCo (``simulator="mujoco"``, cases ``<ID>/mujoco/...``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import cc_envs
import registrations

DIGEST_FILE = Path(__file__).parent / "data" / "digests.json"
ALTERNATIVES_FILE = Path(__file__).parent / "data" / "digests_alternatives.json"
"""Case -> digests that another build of the physics engines gives for the same code (see its ``_note``)."""
ENGINE_PACKAGES = ("mujoco", "mujoco-core", "dm-control", "pybullet", "numpy", "gymnasium")


def accepted() -> dict[str, set[str]]:
    """Case -> every digest accepted for it: the recorded one and its alternatives."""
    stored = json.loads(DIGEST_FILE.read_text())
    alternatives = json.loads(ALTERNATIVES_FILE.read_text()) if ALTERNATIVES_FILE.exists() else {}
    return {k: {v, *alternatives.get(k, [])} for k, v in stored.items()}


# Extra kwargs per case beyond the registered defaults: the options that change the block scene.
BLOCK_VARIANTS: dict[str, list[dict]] = {
    "CausalMass-v0": [
        {},
        {"factors": {"mass": 0.45}, "fixed_factors": {"shape": "sphere", "size": 0.08}},
        {"action_mode": "joint_torques", "frame_skip": 3},
    ],
    "CausalSizeMass-v0": [{"factors": {"size": 0.1, "mass": 0.2}}, {"normalize_observations": True}],
    "CausalShapeSizeMass-v0": [
        {"factors": {"size": 0.09, "mass": 0.1, "shape": "sphere"}},
        {"robot": "pro", "factors": {"size": 0.06, "mass": 0.5, "shape": "cube"}},
    ],
}
SEEDS = (0, 1)
ROLLOUT_CASES: dict[str, tuple[list[dict], int, int]] = {
    "CausalPendulum-v0": ([{"length": 0.6, "mass": 1.8}, {"length": 1.7, "mass": 0.6}, {}], 10, 5),
}
"""Rollout case (factors, horizon, action repeat) of a non-block ID whose factor is not ``mass_scale``."""


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def episode_digest(env_id: str, kwargs: dict, seed: int, steps: int, hold: int) -> str:
    """Reset with ``seed``, then hold random actions (drawn from ``seed``) ``hold`` steps each."""
    env = gym.make(env_id, **kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        space = env.action_space
        observations, rewards, ends = [obs], [], []
        action = None
        for t in range(steps):
            if t % hold == 0:
                action = rng.uniform(space.low, space.high).astype(space.dtype)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            rewards.append(reward)
            ends.append((terminated, truncated))
        return _digest(np.array(observations), np.array(rewards, float), np.array(ends, bool))
    finally:
        env.close()


def rollout_digest(
    env_id: str, factors: list[dict], seed: int, horizon: int, repeat: int, **env_kwargs: object
) -> str:
    """``Population.rollout`` of 2 random plans (drawn from ``seed``) on ``factors``, in-process."""
    population = cc_envs.make_population(env_id, factors=factors, workers=1, **env_kwargs)
    try:
        space = population.single_action_space
        rng = np.random.default_rng(seed)
        plans = rng.uniform(space.low, space.high, size=(2, horizon, space.shape[0]))
        return _digest(population.rollout(plans, repeat).observations)
    finally:
        population.close()


def compute() -> dict[str, str]:
    """Case name -> digest, for every registered ID."""
    out: dict[str, str] = {}
    for env_id, entry in registrations.ENV_TABLE.items():
        block = entry["entry_point"] == registrations.TRIFINGER_ENV
        variants = BLOCK_VARIANTS.get(env_id, [{}])
        for v, kwargs in enumerate(variants):
            for seed in SEEDS:
                steps, hold = (198, 33) if block else (120, 5)
                out[f"{env_id}/episode/{v}/seed{seed}"] = episode_digest(env_id, kwargs, seed, steps, hold)
        if block:
            names = cc_envs_factor_names(env_id)
            factors = [{"mass": 0.1}, {"mass": 0.5}]
            if "size" in names:
                factors = [{"mass": 0.1, "size": 0.05}, {"mass": 0.5, "size": 0.1}]
            if "block1_mass" in names:
                factors = [
                    {"block0_mass": 0.08, "block1_mass": 0.55},
                    {"block0_mass": 0.55, "block1_mass": 0.08},
                ]
            out[f"{env_id}/rollout"] = rollout_digest(env_id, factors, 3, 6, 33)
            # The same ID on MuJoCo: an episode per seed and the batched rollout (mujoco.rollout).
            mujoco = {"simulator": "mujoco"}
            for seed in SEEDS:
                out[f"{env_id}/mujoco/episode/seed{seed}"] = episode_digest(env_id, mujoco, seed, 198, 33)
            out[f"{env_id}/mujoco/rollout"] = rollout_digest(env_id, factors, 3, 6, 33, **mujoco)
        elif env_id in ROLLOUT_CASES:
            factors, horizon, repeat = ROLLOUT_CASES[env_id]
            out[f"{env_id}/rollout"] = rollout_digest(env_id, factors, 3, horizon, repeat)
        else:
            factors = [{"mass_scale": 0.6}, {"mass_scale": 1.3}, {"mass_scale": 1.0}]
            out[f"{env_id}/rollout"] = rollout_digest(env_id, factors, 3, 10, 5)
    return out


def cc_envs_factor_names(env_id: str) -> tuple[str, ...]:
    env = gym.make(env_id)
    try:
        return env.unwrapped.factor_space.names
    finally:
        env.close()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--write", action="store_true", help="record the digests (reference code only)")
    parser.add_argument("--add", action="store_true", help="record only the cases missing from the file")
    parser.add_argument(
        "--alternative",
        action="store_true",
        help="accept the digests that differ as another engine build's (only after checking that the "
        "recording commit's code gives them too)",
    )
    args = parser.parse_args()
    digests = compute()
    if args.alternative:
        from importlib.metadata import version

        known = accepted()
        record = json.loads(ALTERNATIVES_FILE.read_text()) if ALTERNATIVES_FILE.exists() else {}
        for k, v in digests.items():
            if k in known and v not in known[k]:
                record.setdefault(k, []).append(v)
        record["_versions"] = {p: version(p) for p in ENGINE_PACKAGES}
        ALTERNATIVES_FILE.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    stored = json.loads(DIGEST_FILE.read_text()) if DIGEST_FILE.exists() else {}
    if args.write or args.add:
        record = digests if args.write else {**digests, **stored}
        DIGEST_FILE.parent.mkdir(parents=True, exist_ok=True)
        DIGEST_FILE.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        stored = record
    known = accepted() if DIGEST_FILE.exists() else {}
    changed = sorted(k for k in digests if digests[k] not in known.get(k, ()))
    print(f"{len(digests)} cases, {len(changed)} differ from {DIGEST_FILE.name}: {changed}")
