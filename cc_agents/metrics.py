"""Metrics: how well a binary split of environments matches each ground-truth causal factor, and
the intervals the results tables print (t-intervals of means over seeds, Wilson intervals of rates)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats

from cc_envs.factors import FactorValue


def threshold_alignment(
    values: Sequence[float] | np.ndarray, bits: Sequence[int] | np.ndarray, min_side_fraction: float = 0.0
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


def category_alignment(
    values: Sequence[str] | np.ndarray, bits: Sequence[int] | np.ndarray, min_side_fraction: float = 0.0
) -> float:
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
    bits: Sequence[int] | np.ndarray,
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
            out[name] = category_alignment([str(v) for v in values], bits, min_side_fraction)
        else:
            out[name] = threshold_alignment([float(v) for v in values], bits, min_side_fraction)
    return out


def isolated_factor(alignment: Mapping[str, float], threshold: float = 0.9) -> str | None:
    """The factor a split isolates: the best-aligned one, if its alignment reaches ``threshold``."""
    if not alignment:
        return None
    best = max(alignment, key=alignment.__getitem__)
    return best if alignment[best] >= threshold else None


def tied_factors(alignment: Mapping[str, float], threshold: float = 0.9) -> tuple[str, ...]:
    """Every factor that aligns best, if the best reaches ``threshold`` (in ``alignment``'s order).

    Where factors happen to vary together among a node's envs (sampled factors, a few envs), one
    split can reproduce two of them equally well; it isolates either, and :func:`disentanglement`
    takes the one its path allows.
    """
    best = isolated_factor(alignment, threshold)
    if best is None:
        return ()
    return tuple(name for name, value in alignment.items() if value >= alignment[best] - 1e-12)


def disentanglement(
    nodes: Mapping[str, tuple[int, str | Sequence[str] | None]], min_node_size: int = 8
) -> dict[str, object]:
    """Does each level of a tree isolate one factor, different from the levels above?

    Parameters
    ----------
    nodes
        Path of every split node -> (number of envs, isolated factor: a name, None, or the names
        tied at the best alignment, see :func:`tied_factors`). A node with tied factors counts as
        isolating whichever of them makes the tree path-disentangled (and, among those choices,
        level-consistent), if any does.
    min_node_size
        Smaller nodes are not judged (too few envs for a meaningful alignment).

    Returns
    -------
    dict
        ``per_level``: level -> factors isolated by its judged nodes (None where none);
        ``path_disentangled``: every judged node isolates a factor and no factor repeats along any
        root-to-leaf path; ``level_consistent``: additionally, all judged nodes of a level isolate the
        same factor.
    """
    options: dict[str, tuple[str | None, ...]] = {}
    for path, (size, factor) in nodes.items():
        if size < min_node_size:
            continue
        names = (factor,) if factor is None or isinstance(factor, str) else tuple(factor)
        options[path] = names or (None,)
    paths = sorted(options, key=lambda p: (len(p), p))
    readings = itertools.islice(itertools.product(*(options[p] for p in paths)), _MAX_CHOICES)
    verdicts = [_judge(dict(zip(paths, reading))) for reading in readings]
    return max(verdicts, key=lambda v: (v["path_disentangled"], v["level_consistent"]))


_MAX_CHOICES = 4096
"""At most this many ways of reading tied nodes are tried (ties are rare; trees are small)."""


def _judge(judged: Mapping[str, str | None]) -> dict[str, object]:
    per_level: dict[int, list[str | None]] = {}
    for path in sorted(judged, key=lambda p: (len(p), p)):
        per_level.setdefault(len(path), []).append(judged[path])
    path_ok = all(factor is not None for factor in judged.values())
    for path, factor in judged.items():
        ancestors = [judged[path[:k]] for k in range(len(path)) if path[:k] in judged]
        if factor is not None and factor in ancestors:
            path_ok = False
    level_ok = path_ok and all(len(set(factors)) == 1 for factors in per_level.values())
    return {"per_level": per_level, "path_disentangled": path_ok, "level_consistent": level_ok}


# -- intervals of results ----------------------------------------------------------------------
def interval(values: Sequence[float]) -> tuple[float, float]:
    """Mean of ``values`` and the half-width of its 95 % t-interval (0 for a single value).

    Parameters
    ----------
    values
        (n,) one number per seed (or run).

    Returns
    -------
    tuple of float
        ``(mean, half_width)``: the interval is ``mean ± half_width``.
    """
    a = np.asarray(values, float)
    if len(a) < 2:
        return float(a.mean()), 0.0
    return float(a.mean()), float(stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / np.sqrt(len(a)))


def fmt_interval(values: Sequence[float], digits: int = 0) -> str:
    """``"mean ± half-width"`` of :func:`interval`, both with ``digits`` decimals."""
    mean, half = interval(values)
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate ``k / n`` (95 % at the default ``z``).

    Parameters
    ----------
    k, n
        Successes and trials (``n >= 1``).
    z
        The normal quantile of the interval's confidence.

    Returns
    -------
    tuple of float
        ``(low, high)``, within [0, 1].
    """
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
