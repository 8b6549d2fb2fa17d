"""Checks of the graded code before any PPO: is each node's graded value monotone in the factor it isolates?

For every case (an experiment env, the training factors its trees are discovered on, held-out test
values inside and outside the training range) and every seed, the tree is discovered with the
defaults (or read from ``experiments/records/trees`` where the transfer campaigns saved it), every
test env is coded with :func:`cc_agents.infer_population` (bits and graded values), and every split
node is judged on the test envs that reach it:

- the factor the node isolates is the one whose threshold best reproduces its training bits;
- ``rho``: the smallest |Spearman| of the graded value against that factor within a group of test envs
  that share every other factor (groups with >= 3 values of the factor), over inside and outside
  values together; ``rho inside`` over the inside values alone;
- ``sign = bit``: the graded value is > 0 exactly where the bit is 1, on every test env;
- ``beyond``: the share of outside envs past the high (low) end of the training range whose |g| exceeds
  every inside env's on its side.

The records go to ``experiments/records/graded_codes.json`` (one per tree, resumable); ``--doc``
writes the table into docs/method.md (block ``graded_codes``).

Usage::

    python experiments/graded_codes.py --seeds 0 1 2
    python experiments/graded_codes.py --tabulate --doc
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from results_tables import replace_block
from scipy.stats import spearmanr

from cc_agents import ExperimentTree, discover, infer_population
from cc_agents.io import write_json_atomic
from cc_agents.metrics import factor_alignment
from cc_agents.transfer import get_setup
from cc_envs import make_population
from cc_envs.manipulation import SPLITS

RECORDS = Path("experiments/records/graded_codes.json")
TREES = Path("experiments/records/trees")
DOC = Path("docs/method.md")


@dataclass(frozen=True)
class Case:
    """An experiment env, its trees' training factors and depth, and held-out test values."""

    name: str
    env_id: str
    train: tuple[dict[str, Any], ...]
    levels: int
    inside: dict[str, tuple[float, ...]]
    """Factor -> held-out values inside the training range."""
    outside: dict[str, tuple[float, ...]]
    """Factor -> held-out values outside it."""
    saved_trees: str | None = None
    """``experiments/records/trees/<saved_trees>_seed<S>.json`` where the transfer campaign saved them."""

    def test_factors(self) -> list[dict[str, float]]:
        """Every combination of the test values (inside and outside, and the training values of
        the other factors), deduplicated, in a fixed order."""
        names = list(self.inside)
        values = {n: sorted(set(self.inside[n]) | set(self.outside[n])) for n in names}
        if len(names) == 1:
            return [{names[0]: v} for v in values[names[0]]]
        trained = {n: sorted({f[n] for f in self.train}) for n in names}
        out = []
        for n in names:  # vary one factor over its test values, the others over their training values
            others = [m for m in names if m != n]
            for v in values[n]:
                for rest in itertools.product(*(trained[m] for m in others)):
                    out.append({n: v, **dict(zip(others, rest))})
        unique = {json.dumps(f, sort_keys=True): f for f in out}
        return list(unique.values())


def _walker(env_id: str, setup: str | None = None) -> Case:
    train = tuple(dict(f) for f in get_setup(setup or "hopper").train)
    return Case(
        name=env_id,
        env_id=env_id,
        train=train,
        levels=2,
        inside={"mass_scale": (0.525, 0.575, 0.65, 0.725, 0.85, 0.925, 0.975)},
        outside={"mass_scale": (1.1, 1.2, 1.3, 1.4, 1.5)},
    )


CASES = {
    "hopper": _walker("CausalHopper-v0"),
    "walker2d": _walker("CausalWalker2d-v0", "walker2d"),
    "halfcheetah": _walker("CausalHalfCheetah-v0"),
    "ant": _walker("CausalAnt-v0"),
    "mass": Case(
        name="CausalMass-v0",
        env_id="CausalMass-v0",
        train=tuple(dict(f) for f in SPLITS["transfer_mass"]["train"]),
        levels=1,
        inside={"mass": (0.12, 0.17, 0.25, 0.3, 0.35, 0.43, 0.48)},
        outside={"mass": (0.05, 0.6, 0.7, 0.75, 0.9, 1.2)},
        saved_trees="transfer_mass",
    ),
    "size_mass": Case(
        name="CausalSizeMass-v0",
        env_id="CausalSizeMass-v0",
        train=tuple(dict(f) for f in SPLITS["transfer_size_mass"]["train"]),
        levels=2,
        inside={"mass": (0.12, 0.25, 0.35, 0.48), "size": (0.04,)},
        outside={"mass": (0.05, 0.6, 0.75), "size": (0.02, 0.06, 0.07)},
        saved_trees="transfer_size_mass",
    ),
}
"""The four walkers on the hopper setup's design, and the TriFinger trees of TransferMass and
TransferSizeMass (on CausalMass-v0 and CausalSizeMass-v0)."""


def tree_for(case: Case, seed: int) -> ExperimentTree:
    """The saved tree of the case's transfer campaign, else one discovered with the defaults."""
    if case.saved_trees is not None:
        path = TREES / f"{case.saved_trees}_seed{seed}.json"
        if path.exists():
            return ExperimentTree.load(path)
    population = make_population(case.env_id, factors=list(case.train))
    try:
        return discover(population, levels=case.levels, seed=seed, progress=False)
    finally:
        population.close()


def judge_node(
    factor: str, tests: list[dict[str, Any]], graded: np.ndarray, bits: np.ndarray, case: Case
) -> dict[str, Any]:
    """Monotonicity, the sign rule and extrapolation of one node's graded values on its test envs.

    ``rho`` is judged with the other factors at training values (the factor varies, nothing else is
    new); ``rho_other_unseen`` over the groups whose other factors are held-out values too (a
    combinatorial extrapolation, reported, not judged). ``bits_aligned``: how well one threshold on
    the factor reproduces the node's bits on these envs (1.0: the bits themselves are monotone;
    below it no value signed by the bit can be).
    """
    low, high = min(f[factor] for f in case.train), max(f[factor] for f in case.train)
    trained = {n: {f[n] for f in case.train} for n in case.inside if n != factor}
    groups: dict[str, list[int]] = {}
    for i, f in enumerate(tests):
        key = json.dumps({k: v for k, v in f.items() if k != factor}, sort_keys=True)
        groups.setdefault(key, []).append(i)
    rhos, inside_rhos, unseen_rhos = [], [], []
    for members in groups.values():
        values = np.array([tests[i][factor] for i in members])
        if len(set(values)) < 3:
            continue
        rho = abs(spearmanr(values, graded[members]).correlation)
        known = all(tests[members[0]][n] in trained[n] for n in trained)
        (rhos if known else unseen_rhos).append(rho)
        inside = [i for i in members if low <= tests[i][factor] <= high]
        if known and len({tests[i][factor] for i in inside}) >= 3:
            inside_rhos.append(abs(spearmanr([tests[i][factor] for i in inside], graded[inside]).correlation))
    beyond = []
    for i, f in enumerate(tests):
        if low <= f[factor] <= high:
            continue
        side = [j for j in range(len(tests)) if low <= tests[j][factor] <= high and bits[j] == bits[i]]
        if side:
            beyond.append(bool(abs(graded[i]) > max(abs(graded[j]) for j in side)))
    return {
        "factor": factor,
        "envs": len(tests),
        "rho": _least(rhos),
        "rho_inside": _least(inside_rhos),
        "rho_other_unseen": _least(unseen_rhos),
        "bits_aligned": factor_alignment(bits, tests)[factor]
        if len({f[factor] for f in tests}) > 1
        else None,
        "sign_is_bit": bool(np.array_equal(graded > 0, bits == 1)),
        "beyond": float(np.mean(beyond)) if beyond else None,
        "graded": [float(g) for g in graded],
        "factors": tests,
    }


def _least(rhos: list[float]) -> float | None:
    """The smallest |rho|; a group whose graded values are all equal (no order at all) counts 0."""
    return float(min(0.0 if np.isnan(r) else r for r in rhos)) if rhos else None


def check(case: Case, seed: int) -> dict[str, Any]:
    """Code the case's test envs with the seed's tree and judge every split node."""
    tree = tree_for(case, seed)
    tests = case.test_factors()
    population = make_population(case.env_id, factors=tests)
    try:
        bits = infer_population(population, tree)
        graded = infer_population(population, tree, graded=True)
    finally:
        population.close()
    nodes = {}
    for path, node in sorted(tree.nodes.items()):
        if not node.is_split:
            continue
        alignment = factor_alignment(node.bits, [tree.factors[i] for i in node.env_indices])
        factor = max(alignment, key=alignment.get)
        level = len(path)
        reach = [i for i in range(len(tests)) if all(bits[i, k] == int(path[k]) for k in range(level))]
        if len(reach) < 3:
            continue
        nodes[path] = judge_node(
            factor, [tests[i] for i in reach], graded[reach, level], bits[reach, level], case
        )
    return {"case": case.name, "seed": seed, "levels": tree.levels, "nodes": nodes}


def load_records(path: Path = RECORDS) -> list[dict[str, Any]]:
    return json.loads(path.read_text())["trees"] if path.exists() else []


def tabulate(records: list[dict[str, Any]]) -> str:
    """The table for docs/method.md: one row per tree node judged."""
    lines = [
        "Each node's graded value on held-out envs (`python experiments/graded_codes.py --tabulate`): "
        "`rho`, the smallest \\|Spearman\\| of the graded value against the factor the node isolates "
        "among test envs that share the other factors, over held-out values inside and outside the "
        "training range (`inside`: inside only), the other factors at training values; `bits aligned`: "
        "how well one threshold on the factor reproduces the node's bits on its test envs (below 1 the "
        "bits themselves are not monotone, and no value signed by them can be); `sign = bit` on every "
        "test env; `beyond`: the share of outside envs whose \\|g\\| exceeds every inside env's on their "
        "side; the last `rho`: groups whose other factors are held-out values too (not judged).",
        "",
        "| env | seed | node | factor | test envs | bits aligned | rho | rho inside | sign = bit | beyond "
        "| rho, other factors unseen | pass |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    passed = total = 0
    for r in sorted(records, key=lambda r: (r["case"], r["seed"])):
        for path, n in sorted(r["nodes"].items()):
            ok = n["rho"] is not None and n["rho"] >= 0.9 and n["sign_is_bit"]
            passed, total = passed + ok, total + 1
            cells = [
                f"`{r['case']}`",
                str(r["seed"]),
                f"`{path or 'root'}`",
                n["factor"],
                str(n["envs"]),
                _cell(n["bits_aligned"], 2),
                "—" if n["rho"] is None else f"{n['rho']:.3f}",
                "—" if n["rho_inside"] is None else f"{n['rho_inside']:.3f}",
                "yes" if n["sign_is_bit"] else "**no**",
                "—" if n["beyond"] is None else f"{n['beyond']:.2f}",
                _cell(n["rho_other_unseen"], 3),
                "yes" if ok else "**no**",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    roots = [n for r in records for p, n in r["nodes"].items() if p == ""]
    root_pass = sum(n["rho"] is not None and n["rho"] >= 0.9 and n["sign_is_bit"] for n in roots)
    lines += [
        "",
        f"{passed} of {total} nodes pass (rho ≥ 0.9 and sign = bit); roots: {root_pass} of {len(roots)}.",
    ]
    return "\n".join(lines)


def _cell(value: float | None, digits: int) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--records", type=Path, default=RECORDS)
    parser.add_argument("--tabulate", action="store_true", help="print the table from the records")
    parser.add_argument("--doc", action="store_true", help="with --tabulate: write it into docs/method.md")
    args = parser.parse_args()
    if args.tabulate:
        text = tabulate(load_records(args.records))
        print(text)
        if args.doc:
            replace_block(DOC, "graded_codes", text)
        return
    for name in args.cases:
        for seed in args.seeds:
            records = load_records(args.records)
            if any(r["case"] == CASES[name].name and r["seed"] == seed for r in records):
                continue
            record = check(CASES[name], seed)
            write_json_atomic(args.records, {"trees": [*load_records(args.records), record]})
            worst = min((n["rho"] or 0.0 for n in record["nodes"].values()), default=None)
            print(
                f"{record['case']} seed {seed}: {len(record['nodes'])} nodes, smallest rho {worst}",
                flush=True,
            )


if __name__ == "__main__":
    main()
