"""The TriFinger scenes on MuJoCo against pybullet, side by side in one run: ratios, medians of repeats.

Sections (``--sections``, default all):

- ``physics``: raw physics steps/s of each scene, one thread each, the same joint-target plans (the
  paper's shape: 6 random targets held 33 steps, from the start state). pybullet: the loop of
  joint reads, CausalWorld's PD torques and ``stepSimulation``; MuJoCo: the PD inside ``mj_step``,
  one ``mj_step`` call per action.
- ``iteration``: one root CEM iteration of a ShapeSizeMass discovery (the paper's 60 envs x 30
  plans, 198 steps each), ``--workers`` each: the rollouts (``Population.rollout_features``: a
  process pool for pybullet, ``mujoco.rollout`` threads for MuJoCo) and the curiosity scores of
  every plan, with the scoring's share of the iteration.
- ``vector``: ``CausalTransferMass-v0``, 8 sub-envs with the transfer wrappers (the vector env PPO
  trains on), random actions: vector env steps/s.
- ``contacts``: where a MuJoCo physics step's time goes: CPU µs per step on the ``physics`` plans with
  every contact of the scene, then with the finger-wall contacts, the finger-finger contacts, both,
  or every contact the fingers make besides the block and the table (the contacts the tasks need)
  switched off, and with no contacts at all. Not a comparison of simulators: it shows what the
  scene's contacts cost, which bounds the ``physics`` ratio.
- ``ppo``: PPO with the ``trifinger`` preset on that vector env (the Generalist's), end to end, one
  torch thread: env steps/s and the share of the wall time in policy updates, which caps the ratio.

Every section alternates the simulators within each repeat, so that a drift of a shared machine
hits both alike; results are medians over ``--repeats`` with their spread. Nothing else should run.

Usage::

    python benchmarks/bench_simulators.py [--sections physics iteration vector ppo] [--repeats 3]
                                          [--workers 2] [--quick] [--out x.json]

``--quick`` is a smoke run of seconds (tiny sizes, 2 repeats); its figures mean nothing.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents.cli_flags import parse_with_quick
from cc_agents.io import write_json_atomic
from cc_envs import make_population
from cc_envs.curiosity import CausalCuriosity

SIMULATORS = ("pybullet", "mujoco")
SECTIONS = ("physics", "contacts", "iteration", "vector", "ppo")
HORIZON, REPEAT = 6, 33
# --quick: sizes that run every section in seconds (2 repeats, so that the spread has two ends).
QUICK = {"repeats": 2, "episodes": 1, "envs": 4, "plans": 2, "vector_steps": 40, "ppo_steps": 64}
# --quick: the PPO settings that bound how many steps one learn() call collects.
QUICK_PPO = {"n_steps": 32, "n_minibatches": 2, "n_epochs": 2}


def _median_and_spread(values: list[float]) -> dict[str, float | list[float]]:
    return {"median": statistics.median(values), "spread": [min(values), max(values)], "samples": values}


def _rates_table(title: str, rates: dict[str, list[float]], unit: str) -> dict:
    """Print the rates of both simulators (median, spread) and their ratio; returns them."""
    out = {sim: _median_and_spread(values) for sim, values in rates.items()}
    ratio = out["mujoco"]["median"] / out["pybullet"]["median"]
    print(title)
    for sim in SIMULATORS:
        lo, hi = out[sim]["spread"]
        print(f"  {sim:<9} {out[sim]['median']:>10,.0f}{unit}  (spread {lo:,.0f}-{hi:,.0f})")
    print(f"  mujoco / pybullet: {ratio:.1f}x")
    return {"steps_per_s": out, "ratio": ratio}


def _targets(env, seed: int) -> list[list[float]]:
    """Joint targets (rad) of a random plan, through the env's own map of [-1, 1] onto them."""
    actions = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(HORIZON, 9))
    return [(np.asarray(env._act_center) + np.asarray(env._act_half) * a).tolist() for a in actions]


def _physics_pybullet(env, targets: list[list[float]], episodes: int) -> float:
    import pybullet as pb

    scene = env.scene
    robot, client = scene.robot, scene.client
    start = time.perf_counter()
    for _ in range(episodes):
        scene.restore_start()
        for target in targets:
            for _ in range(REPEAT):
                q, dq = robot.read_joints()
                robot.apply_torques(robot.pd_torques(target, q, dq))
                pb.stepSimulation(physicsClientId=client)
    return episodes * len(targets) * REPEAT / (time.perf_counter() - start)


def _physics_mujoco(env, targets: list[list[float]], episodes: int) -> float:
    scene = env.scene
    model, data = scene.model, scene.data
    start = time.perf_counter()
    for _ in range(episodes):
        scene.restore_start()
        for target in targets:
            data.ctrl[:] = target
            mujoco.mj_step(model, data, REPEAT)
    return episodes * len(targets) * REPEAT / (time.perf_counter() - start)


def physics(repeats: int, episodes: int) -> dict:
    envs = {sim: gym.make("CausalShapeSizeMass-v0", simulator=sim).unwrapped for sim in SIMULATORS}
    loops: dict[str, Callable] = {"pybullet": _physics_pybullet, "mujoco": _physics_mujoco}
    plans = [_targets(envs["pybullet"], seed) for seed in range(episodes)]
    rates: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    for sim in SIMULATORS:  # warm-up
        loops[sim](envs[sim], plans[0], 1)
    for _ in range(repeats):
        for sim in SIMULATORS:
            total = sum(1.0 / loops[sim](envs[sim], plan, 1) for plan in plans)
            rates[sim].append(len(plans) / total)
    for env in envs.values():
        env.close()
    title = (
        f"physics steps/s, one thread, {episodes} plans of {HORIZON} x {REPEAT} steps, median of {repeats}:"
    )
    return _rates_table(title, rates, "")


def _geom_class(model: mujoco.MjModel, geom: int) -> str:
    body = model.body(model.geom_bodyid[geom]).name
    if body == "world":
        return "wall" if model.geom(geom).name.startswith("wall_") else "table"
    if body.startswith("finger_lower_link_"):
        return "lower"
    if body.startswith("finger_"):
        return "finger"  # bases, upper and middle links
    return "block"


def _without(model: mujoco.MjModel, dropped: set[frozenset[str]]) -> mujoco.MjModel:
    """A copy of ``model`` whose geoms meet as the scene's do, less the ``dropped`` class pairs: each
    class gets a bit, and a geom's affinity is the bits of the classes its class still meets."""
    geoms = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    classes = {g: _geom_class(model, g) for g in geoms}
    names = sorted(set(classes.values()))
    bit = {name: 1 << i for i, name in enumerate(names)}
    meets: dict[str, int] = {name: 0 for name in names}
    for a in geoms:
        for b in geoms:
            pair = frozenset((classes[a], classes[b]))
            type_a, type_b = model.geom_contype[a], model.geom_contype[b]
            scene = type_a & model.geom_conaffinity[b] or type_b & model.geom_conaffinity[a]
            if scene and pair not in dropped:
                meets[classes[a]] |= bit[classes[b]]
    out = copy.copy(model)
    out.body_contype[:] = 0
    out.body_conaffinity[:] = 0
    for g in geoms:
        out.geom_contype[g], out.geom_conaffinity[g] = bit[classes[g]], meets[classes[g]]
        body = model.geom_bodyid[g]
        out.body_contype[body] |= out.geom_contype[g]
        out.body_conaffinity[body] |= out.geom_conaffinity[g]
    return out


def contacts(repeats: int, episodes: int) -> dict:
    env = gym.make("CausalShapeSizeMass-v0", simulator="mujoco").unwrapped
    scene = env.scene
    model = scene.model
    walls = {frozenset(("wall", "lower")), frozenset(("wall", "finger"))}
    fingers = {frozenset(("finger", "finger")), frozenset(("finger", "lower")), frozenset(("lower",))}
    others = walls | fingers | {frozenset(("finger", "block")), frozenset(("finger", "table"))}
    variants = {
        "every contact of the scene": model,
        "without finger-wall": _without(model, walls),
        "without finger-finger": _without(model, fingers),
        "without both": _without(model, walls | fingers),
        "block and table contacts only": _without(model, others),
        "no contacts": copy.copy(model),
    }
    variants["no contacts"].opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    plans = [_targets(env, seed) for seed in range(episodes)]
    data = scene.data
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(repeats + 1):  # the first round warms up
        for name, variant in variants.items():
            start = time.process_time()
            for plan in plans:
                scene.restore_start()
                for target in plan:
                    data.ctrl[:] = target
                    mujoco.mj_step(variant, data, REPEAT)
            times[name].append(1e6 * (time.process_time() - start) / (len(plans) * HORIZON * REPEAT))
    env.close()
    out = {name: _median_and_spread(values[1:]) for name, values in times.items()}
    full = out["every contact of the scene"]["median"]
    print(f"\nMuJoCo physics step, CPU µs per step by the contacts it computes, median of {repeats}:")
    for name, row in out.items():
        print(f"  {name:<30} {row['median']:>6.2f} µs  ({row['median'] / full:.0%})")
    return {"us_per_step": out}


def iteration(repeats: int, workers: int, envs: int | None, plans_count: int) -> dict:
    sample = {} if envs is None else {"num_envs": envs, "seed": 0}
    populations = {
        sim: make_population("CausalShapeSizeMass-v0", workers=workers, simulator=sim, **sample)
        for sim in SIMULATORS
    }
    first = populations["pybullet"]
    defaults = first.experiment_defaults
    plans = np.random.default_rng(0).uniform(-1.0, 1.0, (plans_count, defaults.horizon, 9))
    features = first.default_curiosity_features
    curiosity = CausalCuriosity()
    rollout: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    scoring: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    try:
        for sim in SIMULATORS:  # warm-up: workers build their envs, numba loads its kernels
            values = populations[sim].rollout_features(plans, features, defaults.action_repeat)
            curiosity.evaluate(values[0])
        for _ in range(repeats):
            for sim in SIMULATORS:
                start = time.perf_counter()
                values = populations[sim].rollout_features(plans, features, defaults.action_repeat)
                middle = time.perf_counter()
                for p in range(plans_count):
                    curiosity.evaluate(values[p])
                rollout[sim].append(middle - start)
                scoring[sim].append(time.perf_counter() - middle)
        backends = {sim: populations[sim].engine.backend for sim in SIMULATORS}
    finally:
        for population in populations.values():
            population.close()
    steps = plans_count * first.num_envs * defaults.horizon * defaults.action_repeat
    out = {}
    print(
        f"\none ShapeSizeMass CEM iteration: {plans_count} plans x {first.num_envs} envs = {steps:,} env "
        f"steps, {workers} workers, median of {repeats}:"
    )
    print(
        f"  {'simulator':<9} {'engine':>10} {'rollout s':>10} {'scoring s':>10} {'total s':>9} {'scoring':>8}"
    )
    for sim in SIMULATORS:
        totals = [a + b for a, b in zip(rollout[sim], scoring[sim])]
        total = statistics.median(totals)
        share = statistics.median([b / (a + b) for a, b in zip(rollout[sim], scoring[sim])])
        out[sim] = {
            "backend": backends[sim],
            "rollout_s": _median_and_spread(rollout[sim]),
            "scoring_s": _median_and_spread(scoring[sim]),
            "total_s": _median_and_spread(totals),
            "scoring_share": share,
        }
        print(
            f"  {sim:<9} {backends[sim]:>10} {statistics.median(rollout[sim]):>10.2f} "
            f"{statistics.median(scoring[sim]):>10.2f} {total:>9.2f} {share:>8.1%}"
        )
    ratio = out["pybullet"]["total_s"]["median"] / out["mujoco"]["total_s"]["median"]
    rollout_ratio = out["pybullet"]["rollout_s"]["median"] / out["mujoco"]["rollout_s"]["median"]
    print(f"  pybullet / mujoco wall: {ratio:.1f}x (rollouts alone {rollout_ratio:.1f}x)")
    return {
        "steps": steps,
        "workers": workers,
        "simulators": out,
        "ratio": ratio,
        "rollout_ratio": rollout_ratio,
    }


def vector(repeats: int, steps: int) -> dict:
    from cc_agents.transfer.agents import make_training_vec_env
    from cc_agents.transfer.setups import get_setup

    rates: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    setup = get_setup("transfer_mass")
    envs = {
        # The Oracle's wrappers: a factor schedule, the visible factors, SB3's Monitor.
        sim: make_training_vec_env(
            dataclasses.replace(setup, env_kwargs={**setup.env_kwargs, "simulator": sim}),
            "oracle",
            None,
            8,
            0,
        )
        for sim in SIMULATORS
    }
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, size=(steps, 8, 9)).astype(np.float32)
    try:
        for sim in SIMULATORS:
            envs[sim].reset()
            for a in actions[:10]:  # warm-up
                envs[sim].step(a)
        for _ in range(repeats):
            for sim in SIMULATORS:
                env = envs[sim]
                start = time.perf_counter()
                for a in actions:
                    env.step(a)
                rates[sim].append(steps * 8 / (time.perf_counter() - start))
    finally:
        for env in envs.values():
            env.close()
    title = "\nCausalTransferMass-v0, 8 sub-envs with the transfer wrappers, random actions, "
    title += f"median of {repeats}:"
    return _rates_table(title, rates, " env steps/s")


def _ppo_rate(simulator: str, steps: int, quick: bool, seed: int) -> tuple[float, float]:
    """Env steps/s of PPO (the ``trifinger`` preset) on the training vec env, and the share of the
    wall time spent in policy updates (``PPO.train``)."""
    import torch
    from stable_baselines3 import PPO

    from cc_agents.transfer.agents import make_training_vec_env
    from cc_agents.transfer.ppo import ppo_preset
    from cc_agents.transfer.setups import get_setup

    torch.set_num_threads(1)
    preset = ppo_preset("trifinger", **(QUICK_PPO if quick else {}))
    setup = get_setup("transfer_mass")
    setup = dataclasses.replace(setup, env_kwargs={**setup.env_kwargs, "simulator": simulator})
    venv = make_training_vec_env(setup, "generalist", None, preset.n_envs, seed)
    try:
        model = PPO("MlpPolicy", venv, seed=seed, device="cpu", **preset.sb3_kwargs())
        updates = [0.0]
        train = model.train

        def timed_train() -> None:
            start = time.perf_counter()
            train()
            updates[0] += time.perf_counter() - start

        model.train = timed_train  # type: ignore[method-assign]
        start = time.perf_counter()
        model.learn(steps)
        wall = time.perf_counter() - start
        return model.num_timesteps / wall, updates[0] / wall
    finally:
        venv.close()


def ppo(repeats: int, steps: int, quick: bool) -> dict:
    rates: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    shares: dict[str, list[float]] = {sim: [] for sim in SIMULATORS}
    for r in range(repeats):
        for sim in SIMULATORS:
            rate, share = _ppo_rate(sim, steps, quick, seed=r)
            rates[sim].append(rate)
            shares[sim].append(share)
    out = {
        sim: {"steps_per_s": _median_and_spread(rates[sim]), "update_share": statistics.median(shares[sim])}
        for sim in SIMULATORS
    }
    ratio = out["mujoco"]["steps_per_s"]["median"] / out["pybullet"]["steps_per_s"]["median"]
    print(f"\nPPO (trifinger preset) on CausalTransferMass-v0, {steps} steps per run, median of {repeats}:")
    for sim in SIMULATORS:
        lo, hi = out[sim]["steps_per_s"]["spread"]
        rate = out[sim]["steps_per_s"]["median"]
        print(
            f"  {sim:<9} {rate:>8,.0f} env steps/s  (spread {lo:,.0f}-{hi:,.0f}), "
            f"policy updates {out[sim]['update_share']:.0%} of the wall time"
        )
    print(f"  mujoco / pybullet: {ratio:.1f}x")
    return {"simulators": out, "ratio": ratio, "steps": steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=5, help="physics: plans per repeat")
    parser.add_argument(
        "--envs", type=int, default=None, help="iteration: sample this many envs (default: the grid)"
    )
    parser.add_argument("--plans", type=int, default=30, help="iteration: plans")
    parser.add_argument("--vector-steps", type=int, default=1000, help="vector: steps per repeat")
    parser.add_argument("--ppo-steps", type=int, default=12_000, help="ppo: env steps per run")
    parser.add_argument("--out", default=None, help="also write the numbers as JSON here")
    args = parse_with_quick(parser, QUICK)
    results: dict = {"repeats": args.repeats, "quick": args.quick}
    if "physics" in args.sections:
        results["physics"] = physics(args.repeats, args.episodes)
    if "contacts" in args.sections:
        results["contacts"] = contacts(args.repeats, args.episodes)
    if "iteration" in args.sections:
        results["iteration"] = iteration(args.repeats, args.workers, args.envs, args.plans)
    if "vector" in args.sections:
        results["vector"] = vector(args.repeats, args.vector_steps)
    if "ppo" in args.sections:
        results["ppo"] = ppo(args.repeats, args.ppo_steps, args.quick)
    if args.out:
        write_json_atomic(args.out, results)


if __name__ == "__main__":
    main()
