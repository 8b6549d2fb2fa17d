"""Trajectory distances against tslearn (the reference), plus properties and input validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from tslearn.metrics import dtw as ts_dtw
from tslearn.metrics import soft_dtw as ts_soft_dtw

from cc_envs.curiosity._kernels import (
    EXP2_FLOOR,
    LANES,
    LOG2_DELANNOY,
    SOFT_EXP,
    SOFT_LOG,
    SOFT_WIDE,
    WIDE_COST_LIMIT,
    WIDE_PATH_LIMIT,
    _bounds,
    _cost_bound,
    _exp2_nonpos,
    _exp2_reduced,
    _log2_1_3,
    _pack_batch,
    _solve_batch,
    exp_domain_fits,
    wide_domain_fits,
)
from cc_envs.curiosity.distances import METRICS, cross_distances, pairwise_distances

GAMMAS = (0.01, 0.5, 1.0, 10.0)
# (N, T, D): one feature, the three fused features, more features than fused (extra-cost pass).
SHAPES = ((4, 9, 1), (5, 17, 3), (3, 12, 11))


def _data(seed: int, shape: tuple[int, ...]) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal(shape)


def _ref_soft(x: np.ndarray, y: np.ndarray, gamma: float) -> np.ndarray:
    return np.array([[ts_soft_dtw(a, b, gamma=gamma) for b in y] for a in x])


def _ref_divergence(x: np.ndarray, y: np.ndarray, gamma: float) -> np.ndarray:
    sxx = np.array([ts_soft_dtw(a, a, gamma=gamma) for a in x])
    syy = np.array([ts_soft_dtw(b, b, gamma=gamma) for b in y])
    return _ref_soft(x, y, gamma) - 0.5 * (sxx[:, None] + syy[None, :])


def _assert_rel(got: np.ndarray, ref: np.ndarray, rtol: float) -> None:
    # Relative error, with an absolute floor of rtol * (largest magnitude) for entries near zero.
    assert got.shape == ref.shape
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=rtol * max(1.0, float(np.abs(ref).max())))


@njit
def _apply(f, values):
    out = np.empty_like(values)
    for i in range(values.shape[0]):
        out[i] = f(values[i])
    return out


# --- agreement with tslearn ---------------------------------------------------------------------


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("shape", SHAPES)
def test_pairwise_softdtw_matches_tslearn(shape, gamma):
    x = _data(1, shape)
    _assert_rel(pairwise_distances(x, "softdtw", gamma), _ref_soft(x, x, gamma), 1e-8)
    _assert_rel(pairwise_distances(x, "softdtw_divergence", gamma), _ref_divergence(x, x, gamma), 1e-8)


@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("d", (2, 3, 7))
def test_cross_softdtw_different_lengths_matches_tslearn(d, gamma):
    x, y = _data(2, (4, 13, d)), _data(3, (3, 21, d))
    _assert_rel(cross_distances(x, y, "softdtw", gamma), _ref_soft(x, y, gamma), 1e-8)
    _assert_rel(cross_distances(x, y, "softdtw_divergence", gamma), _ref_divergence(x, y, gamma), 1e-8)


def test_many_batches_match_tslearn():
    # More pairs than one batch per thread (uneven last batch, dynamic batch hand-out), long series.
    n = 2 * LANES + 5
    x = _data(4, (n, 60, 3))
    got = pairwise_distances(x, "softdtw_divergence", 0.5)
    idx = np.random.default_rng(5).choice(n, size=6, replace=False)
    sub = x[idx]
    _assert_rel(got[np.ix_(idx, idx)], _ref_divergence(sub, sub, 0.5), 1e-8)
    _assert_rel(
        pairwise_distances(x, "dtw")[np.ix_(idx, idx)],
        np.array([[ts_dtw(a, b) for b in sub] for a in sub]),
        1e-10,
    )


@pytest.mark.parametrize("shape", SHAPES)
def test_pairwise_dtw_matches_tslearn(shape):
    x = _data(6, shape)
    _assert_rel(pairwise_distances(x, "dtw"), np.array([[ts_dtw(a, b) for b in x] for a in x]), 1e-10)


def test_cross_dtw_different_lengths_matches_tslearn():
    x, y = _data(7, (5, 8, 4)), _data(8, (3, 19, 4))
    _assert_rel(cross_distances(x, y, "dtw"), np.array([[ts_dtw(a, b) for b in y] for a in x]), 1e-10)


def test_euclidean_matches_numpy():
    x, y = _data(9, (6, 11, 3)), _data(10, (4, 11, 3))
    ref = np.linalg.norm(x[:, None] - y[None, :], axis=(2, 3))
    _assert_rel(cross_distances(x, y, "euclidean"), ref, 1e-12)
    ref_xx = np.linalg.norm(x[:, None] - x[None, :], axis=(2, 3))
    _assert_rel(pairwise_distances(x, "euclidean"), ref_xx, 1e-12)


def test_single_step_and_single_series():
    x = _data(11, (1, 1, 2))
    y = _data(12, (2, 1, 2))
    # One time step: soft-DTW = DTW**2 = squared distance.
    sq = np.sum((x[:, None] - y[None, :]) ** 2, axis=(2, 3))
    _assert_rel(cross_distances(x, y, "softdtw", 0.3), sq, 1e-12)
    _assert_rel(cross_distances(x, y, "dtw"), np.sqrt(sq), 1e-12)
    for metric in METRICS:
        assert pairwise_distances(x, metric).shape == (1, 1)
    assert pairwise_distances(x, "softdtw_divergence")[0, 0] == 0.0


def test_integer_and_float32_input():
    x = np.random.default_rng(13).integers(-3, 4, size=(4, 10, 2))
    ref = pairwise_distances(x.astype(np.float64), "softdtw_divergence", 1.0)
    np.testing.assert_array_equal(pairwise_distances(x, "softdtw_divergence", 1), ref)
    x32 = _data(14, (3, 10, 2)).astype(np.float32)
    np.testing.assert_array_equal(
        pairwise_distances(x32, "dtw"), pairwise_distances(x32.astype(np.float64), "dtw")
    )


# --- properties ---------------------------------------------------------------------------------


@pytest.mark.parametrize("metric", METRICS)
def test_pairwise_symmetric_and_consistent_with_cross(metric):
    x = _data(15, (9, 14, 3))
    got = pairwise_distances(x, metric, 0.5)
    assert got.shape == (9, 9)
    np.testing.assert_array_equal(got, got.T)
    if metric != "softdtw":
        np.testing.assert_array_equal(np.diag(got), 0.0)
    np.testing.assert_allclose(cross_distances(x, x, metric, 0.5), got, rtol=1e-12, atol=1e-12)


def test_softdtw_diagonal_is_self_similarity():
    x = _data(16, (4, 10, 2))
    got = pairwise_distances(x, "softdtw", 2.0)
    _assert_rel(np.diag(got), np.array([ts_soft_dtw(a, a, gamma=2.0) for a in x]), 1e-8)


@pytest.mark.parametrize("gamma", GAMMAS)
def test_divergence_non_negative_with_duplicates(gamma):
    rng = np.random.default_rng(17)
    base = rng.standard_normal((3, 25, 3))
    # Exact duplicates and near-duplicates, where the divergence is at rounding level.
    x = np.concatenate([base, base[:1], base[1:2] + 1e-9 * rng.standard_normal((1, 25, 3))])
    got = pairwise_distances(x, "softdtw_divergence", gamma)
    assert (got >= 0.0).all()
    assert got[0, 3] == 0.0 and got[3, 0] == 0.0
    cross = cross_distances(x, base, "softdtw_divergence", gamma)
    assert (cross >= 0.0).all()
    assert cross[3, 0] == 0.0


# --- exp / log approximations -------------------------------------------------------------------


def test_exp2_matches_math_exp():
    log2e = 1.0 / math.log(2.0)
    # The soft-min range: exponents of e in [-40, 0] (smaller terms vanish against the 1 they join).
    x = np.linspace(-40.0, 0.0, 200_001)
    got = _apply(_exp2_nonpos, x * log2e)
    ref = np.array([math.exp(v) for v in x])
    assert np.max(np.abs(got - ref) / ref) <= 1e-13
    # The whole accepted range in base 2 (exact arguments, so only the approximation error counts).
    u = np.concatenate([np.linspace(EXP2_FLOOR, 0.0, 2_000_001), -np.logspace(-300, 0, 1001)])
    ref = np.array([math.pow(2.0, v) for v in u])
    assert np.max(np.abs(_apply(_exp2_nonpos, u) - ref) / ref) <= 1e-13
    # The exponential domain's degree-10 version, on its whole range (the scaled factors
    # 2**(alpha - cost) can be positive).
    assert np.max(np.abs(_apply(_exp2_reduced, u) - ref) / ref) <= 1e-15
    u = np.concatenate([np.linspace(0.0, 1000.0, 1_000_001), np.logspace(-300, 0, 1001)])
    ref = np.array([math.pow(2.0, v) for v in u])
    assert np.max(np.abs(_apply(_exp2_reduced, u) - ref) / ref) <= 1e-15
    assert abs(_exp2_nonpos(0.0) - 1.0) <= 1e-13
    assert _exp2_reduced(0.0) == 1.0
    # Below the floor the value is clamped, never 0/NaN (border cells pass -inf).
    clamped = _apply(_exp2_nonpos, np.array([EXP2_FLOOR - 1.0, -1e300, -np.inf]))
    np.testing.assert_array_equal(clamped, _exp2_nonpos(EXP2_FLOOR))
    assert abs(_exp2_nonpos(EXP2_FLOOR) / math.pow(2.0, EXP2_FLOOR) - 1.0) <= 1e-13


def test_log2_matches_math_log():
    s = np.linspace(1.0, 3.0, 2_000_001)
    threshold = math.sqrt(2.0)  # where the range reduction switches
    near = [np.nextafter(threshold, 0.0) + np.arange(-3, 4) * 1e-16, 1.0 + np.logspace(-15, -1, 500)]
    s = np.concatenate([s, *near])
    s = s[(s >= 1.0) & (s <= 3.0)]
    got = _apply(_log2_1_3, s)
    pos = s > 1.0
    ref = np.array([math.log2(v) for v in s[pos]])
    assert np.max(np.abs(got[pos] - ref) / ref) <= 1e-13
    # As a natural log (the soft-min's gamma * log(s) = gamma * ln 2 * log2(s)).
    ref_ln = np.array([math.log(v) for v in s[pos]])
    assert np.max(np.abs(got[pos] * math.log(2.0) - ref_ln) / ref_ln) <= 1e-13
    assert _log2_1_3(1.0) == 0.0


# --- exponential and log domains ------------------------------------------------------------------


def _delannoy(m: int, n: int) -> int:
    """Number of monotone lattice paths (steps (1, 0), (0, 1), (1, 1)) from (0, 0) to (m, n)."""
    return sum(math.comb(m, d) * math.comb(n, d) * 2**d for d in range(min(m, n) + 1))


def _constant_pair_softdtw(t1: int, t2: int, cost: float, gamma: float) -> float:
    """Exact soft-DTW of two constant series whose every local cost is ``cost``.

    Paths run from cell (1, 1) to (t1, t2); with ``a, b = t1 - 1, t2 - 1``, one with ``d`` diagonal
    steps visits ``a + b - d + 1`` cells, and there are ``(a + b - d)! / ((a - d)! (b - d)! d!)`` of
    them, so ``R = -gamma log sum_d N_d exp(-cost (a + b - d + 1) / gamma)``.
    """
    a, b = t1 - 1, t2 - 1
    logs = [
        math.lgamma(a + b - d + 1) - math.lgamma(a - d + 1) - math.lgamma(b - d + 1) - math.lgamma(d + 1)
        - cost * (a + b - d + 1) / gamma
        for d in range(min(a, b) + 1)
    ]  # fmt: skip
    top = max(logs)
    return -gamma * (top + math.log(sum(math.exp(v - top) for v in logs)))


def test_exp_domain_at_its_budget_matches_path_counts():
    # Equal constant series: every path from cell (1, 1) to (T1, T2) weighs 1, so soft-DTW =
    # -gamma log(Delannoy(T1 - 1, T2 - 1)); the largest cells reach about (1 + sqrt 2)**(T1 + T2),
    # the top of the exponential domain's range.
    gamma = 0.5
    for t1, t2 in ((700, 780), (790, 800)):
        fits = exp_domain_fits(0.0, t1, t2)
        assert fits == (t1 + t2 < 2000.0 / LOG2_DELANNOY)
        x = np.zeros((1, t1, 1))
        y = np.zeros((1, t2, 1))
        ref = -gamma * math.log(_delannoy(t1 - 1, t2 - 1))
        got = cross_distances(x, y, "softdtw", gamma)[0, 0]
        assert abs(got - ref) <= 1e-12 * abs(ref), (t1, t2, fits)
    # A constant offset: every cell costs the bound, so one-path weights reach the bottom of the range.
    t1 = t2 = 100
    for scaled_cost in (2000.0 / (t1 + t2) - LOG2_DELANNOY - 0.01, 2000.0 / (t1 + t2) - LOG2_DELANNOY + 0.01):
        offset = math.sqrt(scaled_cost * gamma * math.log(2.0))  # scaled cost = offset**2 log2(e) / gamma
        assert exp_domain_fits(offset**2 / (gamma * math.log(2.0)), t1, t2) == (scaled_cost < 8.73)
        x = np.zeros((1, t1, 1))
        y = np.full((1, t2, 1), offset)
        ref = _constant_pair_softdtw(t1, t2, offset**2, gamma)
        got = cross_distances(x, y, "softdtw", gamma)[0, 0]
        assert abs(got - ref) <= 1e-12 * abs(ref), scaled_cost


def test_wide_and_log_domains_beyond_the_exp_budget_match_path_sums():
    # Costs past the exponential domain's budget go to the wide domain (per-cell exponents), and past
    # WIDE_COST_LIMIT to the log domain; all against the closed form of constant series.
    gamma = 0.5
    assert wide_domain_fits(50.0, 100, 100) and not wide_domain_fits(WIDE_COST_LIMIT, 1, 1)
    assert not wide_domain_fits(WIDE_PATH_LIMIT / 2000.0, 1000, 1000)
    cases = (
        (100, 100, 50.0),  # wide
        (30, 70, 3.0e5),  # wide
        (40, 40, 4.0 * WIDE_COST_LIMIT),  # log: costs past the exact integer split
        (1000, 1000, WIDE_PATH_LIMIT / 1900.0),  # log: path sums past the borders' exponent margin
    )
    assert WIDE_PATH_LIMIT / 1900.0 < WIDE_COST_LIMIT
    for t1, t2, scaled_cost in cases:
        offset = math.sqrt(scaled_cost * gamma * math.log(2.0))
        x = np.zeros((1, t1, 1))
        y = np.full((1, t2, 1), offset)
        ref = _constant_pair_softdtw(t1, t2, offset**2, gamma)
        got = cross_distances(x, y, "softdtw", gamma)[0, 0]
        assert abs(got - ref) <= 1e-12 * abs(ref), scaled_cost
    # The log-domain fallback against tslearn on data that large.
    big = 1e9 * _data(22, (3, 15, 2))
    _assert_rel(pairwise_distances(big, "softdtw", 0.1), _ref_soft(big, big, 0.1), 1e-8)


@pytest.mark.slow
def test_exp_wide_and_log_domains_agree():
    # The same batch through the three recursions: random walks of block-like scale (metres), gamma 0.5.
    rng = np.random.default_rng(21)
    a = np.cumsum(0.01 * rng.standard_normal((2 * LANES, 40, 3)), axis=1)
    ia = np.arange(LANES, dtype=np.int64)
    ib = np.arange(LANES, 2 * LANES, dtype=np.int64)
    scale = math.sqrt(1.0 / (0.5 * math.log(2.0)))
    xs, yr = _pack_batch(a, a, ia, ib, 3, scale)
    lo, hi = _bounds(a)
    bound = _cost_bound(lo, hi, lo, hi, ia, ib, scale)
    assert exp_domain_fits(bound, 40, 40)
    via_log = _solve_batch(xs, yr, LANES, SOFT_LOG, bound)
    for mode in (SOFT_EXP, SOFT_WIDE):
        np.testing.assert_allclose(_solve_batch(xs, yr, LANES, mode, bound), via_log, rtol=1e-13, atol=0.0)
    ref = np.array([ts_soft_dtw(a[i], a[j], gamma=0.5) for i, j in zip(ia, ib)])
    np.testing.assert_allclose(via_log * 0.5 * math.log(2.0), ref, rtol=1e-13, atol=0.0)


# --- input validation ---------------------------------------------------------------------------

_GOOD = np.zeros((3, 5, 2))


def _with(value, index=(0, 0, 0)):
    x = _GOOD.copy()
    x[index] = value
    return x


@pytest.mark.parametrize(
    ("x", "metric", "match"),
    [
        (np.zeros((3, 5)), "softdtw_divergence", "3-D array of shape \\(N, T, D\\); got shape \\(3, 5\\)"),
        (np.zeros((3, 5, 2, 1)), "softdtw_divergence", "3-D array"),
        (np.zeros((0, 5, 2)), "softdtw_divergence", "N >= 1"),
        (np.zeros((3, 0, 2)), "dtw", "T >= 1"),
        (_with(np.nan), "softdtw_divergence", "non-finite"),
        (_with(np.inf), "softdtw", "non-finite"),
        (_with(-np.inf, (2, 4, 1)), "dtw", "non-finite"),
        (_GOOD.astype(complex), "euclidean", "real numbers"),
        (np.full((3, 5, 2), "a"), "softdtw_divergence", "real numbers"),
    ],
)
def test_bad_data_raises(x, metric, match):
    with pytest.raises(ValueError, match="^X .*" + match):
        pairwise_distances(x, metric)
    with pytest.raises(ValueError, match="^X .*" + match):
        cross_distances(x, _GOOD, metric)
    with pytest.raises(ValueError, match="^Y .*" + match):
        cross_distances(_GOOD, x, metric)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"metric": "cosine"}, "unknown metric 'cosine'; choose one of .*softdtw_divergence.*euclidean"),
        ({"gamma": 0.0}, "gamma must be a positive finite number; got 0.0"),
        ({"gamma": -1.0}, "gamma must be a positive finite number"),
        ({"gamma": np.nan}, "gamma must be a positive finite number"),
        ({"gamma": np.inf}, "gamma must be a positive finite number"),
        ({"gamma": "1"}, "gamma must be a positive finite number"),
        ({"metric": "dtw", "gamma": -2.0}, "gamma must be a positive finite number"),
    ],
)
def test_bad_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pairwise_distances(_GOOD, **kwargs)
    with pytest.raises(ValueError, match=match):
        cross_distances(_GOOD, _GOOD, **kwargs)


@pytest.mark.parametrize("metric", METRICS)
def test_cross_mismatched_features_raises(metric):
    with pytest.raises(ValueError, match="same number of features D; got 2 and 3"):
        cross_distances(_GOOD, np.zeros((2, 5, 3)), metric)


def test_cross_euclidean_needs_equal_lengths():
    with pytest.raises(ValueError, match="equal lengths T; got 5 and 6"):
        cross_distances(_GOOD, np.zeros((2, 6, 2)), "euclidean")


@pytest.mark.parametrize("metric", METRICS)
def test_duplicate_trajectories_give_the_full_computation_bit_for_bit(metric):
    # Untouched blocks give bitwise-identical trajectories; pairwise_distances solves distinct ones only.
    from cc_envs.curiosity.distances import _pairwise

    base = np.random.default_rng(5).normal(size=(7, 25, 3))
    x = base[[0, 1, 0, 2, 3, 3, 3, 4, 5, 6, 1]]
    fast = pairwise_distances(x, metric=metric, gamma=0.3)
    full = _pairwise(np.ascontiguousarray(x), metric, 0.3)
    np.testing.assert_array_equal(fast, full)
    assert fast[0, 2] == full[0, 0] and fast[4, 5] == fast[4, 4]
    # Each duplicate is as far from every other trajectory as its twin.
    np.testing.assert_array_equal(fast[0], fast[2])
