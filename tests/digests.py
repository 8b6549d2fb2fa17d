"""Digests of what every registered env does for fixed plans and seeds, and the rule that judges them.

``data/digests.json`` holds, per case, the SHA-256 of the arrays a case produces (observations,
rewards, episode ends of an episode; the observations of a ``Population.rollout``), and under
``_build`` the build it was recorded on: the versions of the engine packages, the CPU features NumPy
dispatches on, the machine. ``data/digest_references.npz`` holds, per case and time step, three
32-bit hashes: of the step's exact values, and of its values on two grids of cell ``GRID`` offset
by half a cell. ``test_contract.py`` recomputes every case and applies **the rule**:

- on the recording build, every digest is bit-identical;
- on another build, a case whose digest differs must, at the first step where it differs from the
  reference, still lie in the reference's cells on one of the two grids: where two builds part,
  they part by rounding. Afterwards contacts may amplify the difference as they like.

Measured: mujoco 4.1 against the recording 4.2 first differ by 1e-15 to 1e-13 on every TriFinger
case but one, and with every NumPy transcendental one ulp off all 80 cases pass; table friction
0.5 -> 0.5001, MuJoCo's kp x 1.001 or the walkers' masses x 1.0001 fail 44, 24 and 21 cases. The
case that fails on mujoco 4.1 (the tower's MuJoCo rollout, 0.04 apart from step 3) is a change of
the engine's behaviour, which the rule is there to show.

``--write`` records every case; it refuses unless every case passes the rule on this build, so a
changed result cannot be recorded over. ``--add`` records only the cases missing from the file
(a new ID) and runs only on the recording build.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import platform
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import gymnasium as gym
import numpy as np

import cc_envs
import registrations
from cc_agents.io import write_atomic, write_json_atomic

DIGEST_FILE = Path(__file__).parent / "data" / "digests.json"
REFERENCE_FILE = Path(__file__).parent / "data" / "digest_references.npz"
ENGINE_PACKAGES = ("mujoco", "mujoco-core", "dm-control", "pybullet", "numpy", "gymnasium")
GRID = 1e-9
"""What rounding may move a value by, at most, where two builds' trajectories first differ."""


def current_build() -> dict[str, object]:
    """What decides a case's floats besides our code: engine versions, NumPy's SIMD, the machine."""
    from numpy._core._multiarray_umath import __cpu_features__  # what np.show_runtime reads

    return {
        "versions": {p: version(p) for p in ENGINE_PACKAGES},
        "simd": sorted(k for k, on in __cpu_features__.items() if on),
        "machine": platform.machine(),
    }


@dataclass(frozen=True)
class Trace:
    """The arrays one case produces, each with the axis along which it runs in time."""

    arrays: tuple[np.ndarray, ...]
    time_axes: tuple[int, ...]

    @property
    def digest(self) -> str:
        h = hashlib.sha256()
        for a in self.arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def steps(self) -> int:
        return max(a.shape[axis] for a, axis in zip(self.arrays, self.time_axes))

    def step_hashes(self) -> np.ndarray:
        """Per step: a hash of its exact values and of its values on two grids of cell ``GRID``
        offset by half a cell, shape ``(steps, 3)``. Rounding that moves a value by far less than
        a cell leaves it in its cell on at least one of the grids."""
        out = np.empty((self.steps(), 3), np.uint32)
        for t in range(self.steps()):
            row = np.concatenate(
                [
                    np.take(a, t, axis=axis).astype(np.float64).ravel()
                    for a, axis in zip(self.arrays, self.time_axes)
                    if t < a.shape[axis]
                ]
            )
            finite = np.where(np.isfinite(row), row, 0.0)
            cells = [np.floor(finite / GRID + offset).astype(np.int64) for offset in (0.0, 0.5)]
            for j, data in enumerate((row, *cells)):
                out[t, j] = int.from_bytes(hashlib.blake2b(data.tobytes(), digest_size=4).digest(), "little")
        return out


def judge(trace: Trace, digest: str, reference: np.ndarray, same_build: bool) -> str | None:
    """The rule for one case: ``None`` if accepted, else why not."""
    if trace.digest == digest:
        return None
    if same_build:
        return "digest differs on the recording build"
    got = trace.step_hashes()
    if got.shape != reference.shape:
        return f"{len(got)} steps, the reference has {len(reference)}"
    differing = np.flatnonzero(got[:, 0] != reference[:, 0])
    if differing.size == 0:
        return "digest differs, yet every step's values are the reference's (their types or layout changed)"
    t = int(differing[0])
    if got[t, 1] != reference[t, 1] and got[t, 2] != reference[t, 2]:
        return f"where the trajectories first differ (step {t}) they differ by more than rounding ({GRID:g})"
    return None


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


def episode_trace(env_id: str, kwargs: dict, seed: int, steps: int, hold: int) -> Trace:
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
        return Trace((np.array(observations), np.array(rewards, float), np.array(ends, bool)), (0, 0, 0))
    finally:
        env.close()


def rollout_trace(
    env_id: str, factors: list[dict], seed: int, horizon: int, repeat: int, **env_kwargs: object
) -> Trace:
    """``Population.rollout`` of 2 random plans (drawn from ``seed``) on ``factors``, in-process."""
    population = cc_envs.make_population(env_id, factors=factors, workers=1, **env_kwargs)
    try:
        space = population.single_action_space
        rng = np.random.default_rng(seed)
        plans = rng.uniform(space.low, space.high, size=(2, horizon, space.shape[0]))
        observations = population.rollout(plans, repeat).observations  # (envs, plans, time, obs)
        return Trace((observations,), (2,))
    finally:
        population.close()


def compute() -> dict[str, Trace]:
    """Case name -> trace, for every registered ID."""
    out: dict[str, Trace] = {}
    for env_id, entry in registrations.ENV_TABLE.items():
        block = entry["entry_point"] == registrations.TRIFINGER_ENV
        variants = BLOCK_VARIANTS.get(env_id, [{}])
        for v, kwargs in enumerate(variants):
            for seed in SEEDS:
                steps, hold = (198, 33) if block else (120, 5)
                out[f"{env_id}/episode/{v}/seed{seed}"] = episode_trace(env_id, kwargs, seed, steps, hold)
        if block:
            names = _factor_names(env_id)
            factors = [{"mass": 0.1}, {"mass": 0.5}]
            if "size" in names:
                factors = [{"mass": 0.1, "size": 0.05}, {"mass": 0.5, "size": 0.1}]
            if "block1_mass" in names:
                factors = [
                    {"block0_mass": 0.08, "block1_mass": 0.55},
                    {"block0_mass": 0.55, "block1_mass": 0.08},
                ]
            out[f"{env_id}/rollout"] = rollout_trace(env_id, factors, 3, 6, 33)
            # The same ID on MuJoCo: an episode per seed and the batched rollout (mujoco.rollout).
            mujoco = {"simulator": "mujoco"}
            for seed in SEEDS:
                out[f"{env_id}/mujoco/episode/seed{seed}"] = episode_trace(env_id, mujoco, seed, 198, 33)
            out[f"{env_id}/mujoco/rollout"] = rollout_trace(env_id, factors, 3, 6, 33, **mujoco)
        elif env_id in ROLLOUT_CASES:
            factors, horizon, repeat = ROLLOUT_CASES[env_id]
            out[f"{env_id}/rollout"] = rollout_trace(env_id, factors, 3, horizon, repeat)
        else:
            factors = [{"mass_scale": 0.6}, {"mass_scale": 1.3}, {"mass_scale": 1.0}]
            out[f"{env_id}/rollout"] = rollout_trace(env_id, factors, 3, 10, 5)
    return out


def _factor_names(env_id: str) -> tuple[str, ...]:
    env = gym.make(env_id)
    try:
        return env.unwrapped.factor_space.names
    finally:
        env.close()


@dataclass(frozen=True)
class Record:
    """What is recorded: digests, references and the build they were recorded on."""

    digests: dict[str, str]
    references: dict[str, np.ndarray]
    build: dict[str, object]

    @classmethod
    def load(cls) -> Record:
        stored = json.loads(DIGEST_FILE.read_text())
        build = stored.pop("_build")
        with np.load(REFERENCE_FILE) as npz:
            references = {k: npz[k] for k in npz.files}
        return cls(stored, references, build)

    def save(self) -> None:
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **self.references)
        write_atomic(REFERENCE_FILE, buffer.getvalue())
        write_json_atomic(DIGEST_FILE, {**dict(sorted(self.digests.items())), "_build": self.build})

    def failures(self, traces: dict[str, Trace], build: dict[str, object]) -> dict[str, str]:
        """Case -> why the rule rejects it, for every case computed or recorded."""
        out = {k: "not recorded" for k in traces if k not in self.digests}
        out.update({k: "not computed" for k in self.digests if k not in traces})
        same = build == self.build
        for case in traces.keys() & self.digests.keys():
            reason = judge(traces[case], self.digests[case], self.references[case], same)
            if reason is not None:
                out[case] = reason
        return out


def record_of(traces: dict[str, Trace], build: dict[str, object]) -> Record:
    digests = {k: t.digest for k, t in traces.items()}
    return Record(digests, {k: t.step_hashes() for k, t in traces.items()}, build)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="record every case (only if all pass the rule)")
    mode.add_argument("--add", action="store_true", help="record the cases missing (recording build only)")
    args = parser.parse_args()
    traces = compute()
    build = current_build()
    recorded = Record.load() if DIGEST_FILE.exists() else None
    failed = recorded.failures(traces, build) if recorded else {k: "not recorded" for k in traces}
    missing = {k for k, why in failed.items() if why == "not recorded"}
    if args.add:
        if recorded is not None and build != recorded.build:
            raise SystemExit(f"--add runs on the recording build only: {recorded.build}, this is {build}")
        if set(failed) - missing:
            raise SystemExit(f"--add refused: recorded cases fail the rule: {sorted(set(failed) - missing)}")
        new = record_of({k: traces[k] for k in missing}, build)
        base = recorded or Record({}, {}, build)
        Record({**base.digests, **new.digests}, {**base.references, **new.references}, build).save()
        failed = {}
    elif args.write:
        if recorded is not None and set(failed) - missing:
            refused = sorted(set(failed) - missing)
            raise SystemExit(f"--write refused: recorded cases fail the rule: {refused}")
        record_of(traces, build).save()
        failed = {}
    print(f"{len(traces)} cases; rejected by the rule: {failed or 'none'}")
