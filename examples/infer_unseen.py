"""Algorithm 2 on unseen environments: does ``infer`` give each new env the matching side everywhere?

For every split node of a saved tree that isolates a factor cleanly (a threshold or the category
reproduces all of its members' bits), the members define a side rule: on a continuous factor the
bit of the values up to the largest member value of one side, and of the values from the smallest
member value of the other; on a categorical one the bit of each category. Values strictly between
the two sides are ambiguous and not judged (nor is anything below them). Then each unseen env, with
factor values inside the training range but off the training grid, is made with ``gym.make`` and
coded by :func:`cc_agents.infer`; every bit that a rule judges is compared with the bit of the side
the env's factors fall on, following the expected branch.

Usage::

    python examples/infer_unseen.py runs/ssm/tree_0.json [more trees] \\
        [--values '{"size": [0.055, 0.065, 0.085, 0.095], "mass": [0.15, 0.35, 0.45]}']
"""

from __future__ import annotations

import argparse
import itertools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

import cc_envs  # noqa: F401  (registers the env IDs)
from cc_agents import ExperimentTree, infer
from cc_agents.discovery import ExperimentNode
from cc_envs.factors import FactorValue

DEFAULT_VALUES = {
    "size": [0.055, 0.065, 0.085, 0.095],
    "mass": [0.15, 0.35, 0.45],
    "shape": ["cube", "sphere"],
}
"""Off-grid values inside the paper's training range (grid: sizes 0.05-0.10 m, masses 0.1-0.5 kg)."""


def side_rule(
    node: ExperimentNode, factors: Sequence[Mapping[str, FactorValue]]
) -> tuple[str, object] | None:
    """The factor a node splits cleanly by and its rule, or None if no factor reproduces every bit.

    Returns ``(name, rule)``: for a continuous factor ``rule = (low_max, high_min, low_bit)`` (the
    largest value of the low side, the smallest of the high side, and the low side's bit); for a
    categorical one a dict category -> bit.
    """
    bits = np.asarray(node.bits)
    members = [factors[i] for i in node.env_indices]
    for name in members[0]:
        values = [m[name] for m in members]
        if isinstance(values[0], str):
            mapping = {}
            for value, bit in zip(values, bits):
                mapping.setdefault(value, set()).add(int(bit))
            if (
                all(len(b) == 1 for b in mapping.values())
                and len({next(iter(b)) for b in mapping.values()}) == 2
            ):
                return name, {value: next(iter(b)) for value, b in mapping.items()}
            continue
        values = np.asarray(values, dtype=float)
        for low_bit in (0, 1):
            low, high = values[bits == low_bit], values[bits != low_bit]
            if len(low) and len(high) and low.max() < high.min():
                return name, (float(low.max()), float(high.min()), low_bit)
    return None


def expected_code(
    tree: ExperimentTree, rules: Mapping[str, tuple[str, object]], factors: Mapping
) -> list[int]:
    """The bits the side rules give ``factors`` from the root down (-1 once a bit is not judged)."""
    code, path = [], ""
    for _ in range(tree.levels):
        node = tree.nodes.get(path)
        if node is None or not node.is_split or path not in rules:
            break
        name, rule = rules[path]
        value = factors[name]
        if isinstance(rule, dict):
            if value not in rule:
                break
            bit = rule[value]
        else:
            low_max, high_min, low_bit = rule
            if low_max < value < high_min:
                break  # between the two sides: ambiguous
            bit = low_bit if value <= low_max else 1 - low_bit
        code.append(bit)
        path += str(bit)
    return code + [-1] * (tree.levels - len(code))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trees", nargs="+")
    parser.add_argument(
        "--values", default=None, help="JSON factor -> off-grid values (default: %(default)s)"
    )
    args = parser.parse_args()
    grid_values = json.loads(args.values) if args.values else DEFAULT_VALUES
    totals = {"bits": 0, "matching": 0, "envs": 0, "whole": 0}
    for tree_path in args.trees:
        tree = ExperimentTree.load(tree_path)
        names = list(tree.factors[0])
        rules = {
            path: r
            for path, node in tree.nodes.items()
            if node.is_split and (r := side_rule(node, tree.factors))
        }
        judged = matching = whole = 0
        combos = list(
            itertools.product(*(grid_values.get(n, sorted({f[n] for f in tree.factors})) for n in names))
        )
        for combo in combos:
            factors = dict(zip(names, combo))
            env = gym.make(tree.env_id, factors=factors, **tree.env_kwargs)
            try:
                code = infer(env, tree)
            finally:
                env.close()
            expected = expected_code(tree, rules, factors)
            # A wrong bit sends the env down another branch; bits below it are not comparable.
            ok = 0
            for got, want in zip(code, expected):
                if want < 0 or got != want:
                    break
                ok += 1
            n_judged = sum(w >= 0 for w in expected)
            judged += n_judged
            matching += ok
            whole += ok == n_judged
        print(
            f"{Path(tree_path).name}: {len(combos)} unseen envs; {matching} of {judged} judged bits on the "
            f"matching side; {whole} of {len(combos)} envs with every judged bit right; rules: "
            + ", ".join(
                f"{p or 'root'}={r[0]}" for p, r in sorted(rules.items(), key=lambda kv: (len(kv[0]), kv[0]))
            )
        )
        totals["bits"] += judged
        totals["matching"] += matching
        totals["envs"] += len(combos)
        totals["whole"] += whole
    print(
        f"all trees: {totals['matching']} of {totals['bits']} judged bits match; "
        f"{totals['whole']} of {totals['envs']} envs fully right"
    )


if __name__ == "__main__":
    main()
