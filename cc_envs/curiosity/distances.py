"""Distances between trajectories: soft-DTW divergence, soft-DTW, DTW and Euclidean.

All metrics use the squared Euclidean local cost ``c(i, j) = ||x_i - y_j||**2`` between time steps.

- ``"softdtw"``: the soft-DTW value ``R(T1, T2)`` of Cuturi & Blondel (2017), the DP
  ``R(i, j) = c(i, j) + softmin_gamma(R(i-1, j-1), R(i-1, j), R(i, j-1))`` with
  ``softmin_gamma(a, b, c) = -gamma log(exp(-a / gamma) + exp(-b / gamma) + exp(-c / gamma))``;
  equal to ``tslearn.metrics.soft_dtw``. Not a distance: it is negative for similar series and
  ``softdtw(x, x) != 0``.
- ``"softdtw_divergence"``: ``D(x, y) = sdtw(x, y) - (sdtw(x, x) + sdtw(y, y)) / 2`` (Blondel, Mensch
  & Vert, 2021): symmetric, ``D(x, x) = 0``, and non-negative for this cost.
- ``"dtw"``: square root of the minimal accumulated squared cost (``tslearn.metrics.dtw``).
- ``"euclidean"``: Frobenius norm of ``x - y`` over ``(T, D)``; needs equal lengths.

Units are those of the trajectories: ``dtw`` and ``euclidean`` in the units of ``x``, ``softdtw``
and ``softdtw_divergence`` in squared units (``gamma`` too).

The DPs run in numba kernels (``_kernels``) that solve many pairs at once in SIMD lanes, with
their own vectorisable ``exp``/``log`` (soft-DTW in the exponential domain: one ``exp`` per cell
and no ``log``), on numba's threads (all cores unless ``numba.set_num_threads``
says otherwise; small jobs use fewer). The first call in a new process loads the compiled kernels
from numba's on-disk cache (or compiles them once, which takes seconds).
"""

from __future__ import annotations

import numba
import numpy as np

from cc_envs.curiosity._kernels import euclidean_cross, pair_values

__all__ = ["METRICS", "cross_distances", "pairwise_distances", "resolution_distance"]

METRICS = ("softdtw_divergence", "softdtw", "dtw", "euclidean")

_EPS = np.finfo(np.float64).eps
# A million DP cells per thread: a few milliseconds of soft-DTW, enough to pay for a thread.
_MIN_CELLS_PER_THREAD = 1_000_000


def _as_dataset(x: np.ndarray, name: str) -> np.ndarray:
    """Validate a batch of trajectories and return it as C-contiguous float64 (N, T, D)."""
    arr = np.asarray(x)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name} must hold real numbers; got dtype {arr.dtype}")
    if arr.ndim != 3:
        raise ValueError(f"{name} must be a 3-D array of shape (N, T, D); got shape {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{name} must hold at least one trajectory (N >= 1); got shape {arr.shape}")
    if arr.shape[1] < 1 or arr.shape[2] < 1:
        raise ValueError(f"{name} needs T >= 1 time steps and D >= 1 features; got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf)")
    return arr


def _check_options(metric: str, gamma: float) -> float:
    """Validate ``metric`` and ``gamma``; return ``gamma`` as a Python float."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose one of {METRICS}")
    if isinstance(gamma, (bool, np.bool_)) or not isinstance(gamma, (int, float, np.integer, np.floating)):
        raise ValueError(f"gamma must be a positive finite number; got {gamma!r}")
    gamma = float(gamma)
    if not np.isfinite(gamma) or gamma <= 0.0:
        raise ValueError(f"gamma must be a positive finite number; got {gamma!r}")
    return gamma


def _dp_values(
    a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray, gamma: float, soft: bool
) -> np.ndarray:
    """(P,) soft-DTW (``soft``) or DTW values of the pairs ``(a[ia[p]], b[ib[p]])``.

    Uses numba's threads, but at most one per ``_MIN_CELLS_PER_THREAD`` DP cells: a parallel region
    waits for its slowest thread, and on a loaded machine a thread can be descheduled for a whole
    time slice, far longer than a small job takes on one core.
    """
    n_threads = numba.get_num_threads()
    cells = len(ia) * a.shape[1] * b.shape[1]
    workers = int(max(1, min(n_threads, cells // _MIN_CELLS_PER_THREAD)))
    if workers == n_threads:
        return pair_values(a, b, ia, ib, gamma, soft, n_threads)
    numba.set_num_threads(workers)
    try:
        return pair_values(a, b, ia, ib, gamma, soft, workers)
    finally:
        numba.set_num_threads(n_threads)


def _divergence(sxy: np.ndarray, sxx: np.ndarray, syy: np.ndarray, gamma: float, steps: int) -> np.ndarray:
    """``sxy - (sxx[:, None] + syy[None, :]) / 2``, with rounding-level negatives set to 0.

    The divergence is >= 0 in exact arithmetic; each soft-DTW value carries a rounding error of at
    most about ``eps * steps * (|R| + gamma * steps)`` (``steps = T1 + T2`` cells on a path, each
    adding one rounding of values of that size). Negatives within 4x that bound are rounding and
    become 0; anything more negative is left as computed, so it stays visible.
    """
    half = 0.5 * (sxx[:, None] + syy[None, :])
    div = sxy - half
    scale = np.abs(sxy) + 0.5 * (np.abs(sxx)[:, None] + np.abs(syy)[None, :]) + gamma * steps
    tol = 4.0 * _EPS * steps * scale
    div[(div < 0.0) & (div >= -tol)] = 0.0
    return div


def pairwise_distances(X: np.ndarray, metric: str = "softdtw_divergence", gamma: float = 1.0) -> np.ndarray:
    """Symmetric matrix of distances between all trajectories of ``X``.

    Parameters
    ----------
    X : np.ndarray, shape (N, T, D)
        N trajectories of T time steps with D features (real numbers, finite; converted to float64).
    metric : str
        One of ``METRICS``: ``"softdtw_divergence"`` (default), ``"softdtw"``, ``"dtw"``,
        ``"euclidean"``.
    gamma : float
        Soft-min smoothing of the soft-DTW metrics, > 0, in squared units of ``X``. Validated for
        every metric, used only by the soft-DTW ones.

    Returns
    -------
    np.ndarray, shape (N, N), float64
        ``out[i, j] = d(X[i], X[j])``, exactly symmetric. The diagonal is 0 for
        ``softdtw_divergence``, ``dtw`` and ``euclidean``, and ``sdtw(X[i], X[i])`` for ``softdtw``.
        Only the upper triangle (plus, for the soft-DTW metrics, the N self terms: N(N+1)/2 DPs in
        all) of the distinct trajectories is computed.

    Raises
    ------
    ValueError
        If ``X`` is not a non-empty 3-D real array of finite values, ``metric`` is unknown, or
        ``gamma`` is not a positive finite number.
    """
    x = _as_dataset(X, "X")
    gamma = _check_options(metric, gamma)
    # Bitwise-identical trajectories (blocks a plan never touched, of one size and shape) have
    # identical rows: solve the distinct ones only. Every pair's arithmetic is independent of the
    # others', so the result is bit-for-bit the full computation's.
    # Keyed by the rows' bytes: ``np.unique(axis=0)`` compares through a structured dtype with one
    # field per value, which alone cost more than the (10, 50, 11) matrix.
    rows = x.reshape(x.shape[0], -1)
    first: dict[bytes, int] = {}
    inverse = np.array([first.setdefault(row.tobytes(), len(first)) for row in rows], dtype=np.intp)
    if len(first) < x.shape[0]:
        keep = np.unique(inverse, return_index=True)[1]
        out = _pairwise(np.ascontiguousarray(x[keep]), metric, gamma)
        return out[np.ix_(inverse, inverse)]
    return _pairwise(x, metric, gamma)


def _pairwise(x: np.ndarray, metric: str, gamma: float) -> np.ndarray:
    n, n_t = x.shape[0], x.shape[1]
    if metric == "euclidean":
        flat = x.reshape(n, -1)
        return euclidean_cross(flat, flat)
    soft = metric != "dtw"
    # DTW(x, x) = 0 exactly, so DTW skips the diagonal; soft-DTW needs the self terms.
    iu, ju = np.triu_indices(n, k=0 if soft else 1)
    iu, ju = iu.astype(np.int64), ju.astype(np.int64)
    vals = _dp_values(x, x, iu, ju, gamma, soft)
    out = np.zeros((n, n))
    out[iu, ju] = vals
    out[ju, iu] = vals
    if metric == "softdtw_divergence":
        self_terms = np.diag(out).copy()
        out = _divergence(out, self_terms, self_terms, gamma, 2 * n_t)
        np.fill_diagonal(out, 0.0)
    return out


def cross_distances(
    X: np.ndarray, Y: np.ndarray, metric: str = "softdtw_divergence", gamma: float = 1.0
) -> np.ndarray:
    """Distances from every trajectory of ``X`` to every trajectory of ``Y`` (e.g. cluster centres).

    Parameters
    ----------
    X : np.ndarray, shape (N, T, D)
        N trajectories of T time steps with D features (real, finite; converted to float64).
    Y : np.ndarray, shape (M, T2, D)
        M trajectories with the same D; T2 may differ from T except for ``"euclidean"``.
    metric : str
        One of ``METRICS`` (see ``pairwise_distances``).
    gamma : float
        Soft-min smoothing, > 0, in squared units; validated for every metric.

    Returns
    -------
    np.ndarray, shape (N, M), float64
        ``out[i, j] = d(X[i], Y[j])``. ``cross_distances(X, X)`` equals ``pairwise_distances(X)``.
        The divergence costs N*M + N + M DPs.

    Raises
    ------
    ValueError
        On invalid ``X``/``Y`` (see ``pairwise_distances``), different feature counts D, different
        lengths for ``"euclidean"``, an unknown ``metric`` or a bad ``gamma``.
    """
    x = _as_dataset(X, "X")
    y = _as_dataset(Y, "Y")
    gamma = _check_options(metric, gamma)
    if x.shape[2] != y.shape[2]:
        raise ValueError(
            f"X and Y must have the same number of features D; got {x.shape[2]} and {y.shape[2]}"
        )
    n, m = x.shape[0], y.shape[0]
    if metric == "euclidean":
        if x.shape[1] != y.shape[1]:
            raise ValueError(
                f"metric 'euclidean' needs equal lengths T; got {x.shape[1]} and {y.shape[1]} "
                "(use a DTW metric for series of different lengths)"
            )
        return euclidean_cross(x.reshape(n, -1), y.reshape(m, -1))
    soft = metric != "dtw"
    ia = np.repeat(np.arange(n, dtype=np.int64), m)
    ib = np.tile(np.arange(m, dtype=np.int64), n)
    out = _dp_values(x, y, ia, ib, gamma, soft).reshape(n, m)
    if metric == "softdtw_divergence":
        sxx = _dp_values(x, x, np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64), gamma, True)
        syy = _dp_values(y, y, np.arange(m, dtype=np.int64), np.arange(m, dtype=np.int64), gamma, True)
        out = _divergence(out, sxx, syy, gamma, x.shape[1] + y.shape[1])
    return out


def resolution_distance(
    trajectory: np.ndarray, resolution: float, metric: str = "softdtw_divergence", gamma: float = 1.0
) -> float:
    """The distance between ``trajectory`` (T, D) and itself shifted by ``resolution`` in its first
    feature for the whole of it: the smallest difference a metric should resolve."""
    x = _as_dataset(np.asarray(trajectory)[None], "trajectory")
    shifted = x.copy()
    shifted[..., 0] += resolution
    return float(pairwise_distances(np.concatenate([x, shifted]), metric, gamma)[0, 1])
