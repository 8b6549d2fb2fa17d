"""How well a binary split of environments matches each ground-truth causal factor."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from cc_envs.factors import FactorValue


def threshold_alignment(
    values: Sequence[float], bits: Sequence[int], min_side_fraction: float = 0.0
) -> float:
    """Best accuracy with which one threshold on ``values`` (n,) reproduces ``bits`` (n,).

    Either side of the threshold may map to bit 1. Thresholds leaving fewer than
    ``min_side_fraction`` of the envs on a side are not considered (0.0 if none qualifies).
    """
    v = np.asarray(values, dtype=np.float64)
    b = np.asarray(bits)
    n = len(v)
    least = int(np.ceil(min_side_fraction * n))
    best = 0.0
    for t in np.unique(v)[:-1]:
        above = v > t
        if min(above.sum(), n - above.sum()) < max(least, 1):
            continue
        agree = float(np.mean(above == (b == 1)))
        best = max(best, agree, 1.0 - agree)
    return best


def category_alignment(values: Sequence[str], bits: Sequence[int], min_side_fraction: float = 0.0) -> float:
    """Best accuracy with which "value == c" for one category c reproduces ``bits`` (n,)."""
    v = np.asarray(values, dtype=object)
    b = np.asarray(bits)
    n = len(v)
    least = int(np.ceil(min_side_fraction * n))
    best = 0.0
    for c in sorted(set(v.tolist())):
        member = v == c
        if min(member.sum(), n - member.sum()) < max(least, 1):
            continue
        agree = float(np.mean(member == (b == 1)))
        best = max(best, agree, 1.0 - agree)
    return best


def factor_alignment(
    bits: Sequence[int],
    factors: Sequence[Mapping[str, FactorValue]],
    min_side_fraction: float = 0.0,
) -> dict[str, float]:
    """Alignment of a split (n,) bits with every factor of ``factors`` (n dicts), in [0.5, 1] or 0.

    Factors that take a single value among these envs are left out (nothing to align with).
    """
    if len(bits) != len(factors):
        raise ValueError(f"{len(bits)} bits for {len(factors)} factor dicts")
    out: dict[str, float] = {}
    for name in factors[0] if factors else ():
        values = [f[name] for f in factors]
        if len(set(values)) < 2:
            continue
        if isinstance(values[0], str):
            out[name] = category_alignment(values, bits, min_side_fraction)
        else:
            out[name] = threshold_alignment(values, bits, min_side_fraction)
    return out
