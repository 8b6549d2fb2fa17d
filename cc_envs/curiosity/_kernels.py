"""Numba kernels for batched soft-DTW / DTW between many pairs of time series.

Layout and why
--------------
A batch of ``nb`` pairs is solved together. The DP matrix of every pair is swept by anti-diagonals
``k = i + j``; the cells of one anti-diagonal depend only on the two previous anti-diagonals, so all
cells of an anti-diagonal of all ``nb`` pairs are independent. They are stored flat, ``i``-major and
pair-minor (index ``i * nb + b``), so one anti-diagonal of the batch is one contiguous, branch-free
loop that LLVM vectorises (8 doubles per AVX-512 register) with no loop-carried dependence. A
row-by-row sweep would chain every cell to its left neighbour, which keeps only ``nb / 8`` vectors in
flight and leaves the core waiting on latency.

The series of a batch are packed feature-major, ``xs[d, t * nb + b]``; the second series of each pair
is stored time-reversed so that, along an anti-diagonal, both ``x[i - 1]`` and ``y[j - 1]`` are read
at increasing, contiguous addresses.

numba has no SVML here, so ``math.exp`` / ``math.log`` would be scalar libm calls and stop
vectorisation; the soft-min uses its own branch-free ``2**u`` and ``log`` built from float arithmetic,
with near-minimax polynomial coefficients (Chebyshev fits, computed once with mpmath at 60 digits).

LLVM's default tuning for Intel cores with AVX-512 prefers 256-bit vectors (4 doubles), to spare
older parts the clock penalty of 512-bit instructions; the DP steps ask for 512-bit vectors per function
(``_prefer_512_bit_vectors``), which makes the soft-DTW matrix about 1.2x faster here and changes no
bit of the result (no reassociation is allowed). Where AVX-512 is absent the request has no effect.

All kernels are compiled for float64 C-contiguous arrays only; ``error_model="numpy"`` removes the
zero-division checks that would otherwise block vectorisation, and ``fastmath={"contract"}`` only
allows fused multiply-adds (no reassociation, so infinities and rounding stay IEEE).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["pair_values", "euclidean_cross"]

_FM = {"contract"}
_OPTS = {"cache": True, "error_model": "numpy", "fastmath": _FM}

# Pairs per batch: 16 pairs x 198 steps x 3 features keep a batch's working set (~0.25 MB) in L2, and
# make each anti-diagonal loop long enough to amortise its setup.
LANES = 16
# Features folded into the soft-min loop itself; further features are summed in a separate pass.
FUSED_DIMS = 3

# 2**r on [-1/2, 1/2], degree 9: max relative error 2e-14 (degree 10 would give 3e-16 for ~7% more time).
_P0 = 1.0000000000000135
_P1 = 0.6931471805599462
_P2 = 0.2402265069564034
_P3 = 0.05550410866465167
_P4 = 0.009618129193934313
_P5 = 0.0013333558200794592
_P6 = 0.0001540343375125101
_P7 = 1.5252672924850737e-05
_P8 = 1.325964524488711e-06
_P9 = 1.0205905413765595e-07
# 2 * atanh(sqrt(w)) / sqrt(w) on [0, 0.04], degree 7: max relative error 1.5e-17.
_LN_COEFS = (
    2.0,
    0.6666666666667537,
    0.3999999999543685,
    0.2857142948152904,
    0.22222133251303575,
    0.18186527068251934,
    0.15247352914447826,
    0.15387002998272473,
)
_LN2 = math.log(2.0)
_LOG2E = 1.0 / _LN2
# The same series for log2 = log2(e) * ln.
_L0, _L1, _L2, _L3, _L4, _L5, _L6, _L7 = (_LOG2E * v for v in _LN_COEFS)
_SQRT2 = math.sqrt(2.0)
# Adding 1.5 * 2**52 rounds |u| < 2**51 to an integer that sits in the low mantissa bits.
_ROUND_MAGIC = 6755399441055744.0
_EXPONENT_ONE = 1023 << 52
# 2**-1000 is still a normal double; below it the term is far under the rounding of the 1 it is added to.
EXP2_FLOOR = -1000.0


@intrinsic
def _prefer_512_bit_vectors(typingctx):
    """Mark the calling kernel with LLVM's ``"prefer-vector-width"="512"`` function attribute.

    llvmlite validates function attributes against a list of flag attributes that has no key-value
    ones, so the string attribute goes into its attribute set directly; should a future llvmlite
    refuse that, the kernel keeps LLVM's default width (same results, slower).
    """
    sig = types.void()

    def codegen(context, builder, signature, args):
        try:
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        except (AttributeError, TypeError):
            pass
        return context.get_dummy_value()

    return sig, codegen


@njit(**_OPTS)
def _exp2_nonpos(u):
    """``2**u`` for ``u <= 0``, branch-free; ``u`` below ``EXP2_FLOOR`` is clamped to it.

    ``u = k + r`` with ``k`` the nearest integer (rounded by the magic-number addition) and
    ``|r| <= 1/2``; ``2**r`` is an even/odd split polynomial (two short dependency chains instead of
    one long one), ``2**k`` is built directly in the exponent bits. Relative error <= 2e-14 on
    ``[EXP2_FLOOR, 0]``. NaN is not supported (inputs are validated upstream).
    """
    u = max(u, EXP2_FLOOR)
    t = u + _ROUND_MAGIC
    r = u - (t - _ROUND_MAGIC)
    r2 = r * r
    even = _P8
    even = even * r2 + _P6
    even = even * r2 + _P4
    even = even * r2 + _P2
    even = even * r2 + _P0
    odd = _P9
    odd = odd * r2 + _P7
    odd = odd * r2 + _P5
    odd = odd * r2 + _P3
    odd = odd * r2 + _P1
    # The low bits of t hold k (two's complement); shifting them into the exponent field and adding
    # the bias gives the double 2**k exactly for -1022 <= k <= 0.
    scale = np.int64((np.float64(t).view(np.int64) << 52) + _EXPONENT_ONE).view(np.float64)
    return (even + odd * r) * scale


@njit(**_OPTS)
def _log2_1_3(s):
    """``log2(s)`` for ``s`` in ``[1, 3]``, branch-free.

    ``s > sqrt(2)`` is halved (``+ 1``), leaving ``s'`` in ``[1/sqrt(2), 3/2]``; then
    ``ln(s') = 2 atanh(z)``, ``z = (s' - 1) / (s' + 1) = (s - h) / (s + h)`` with ``h`` in ``{1, 2}``
    (exact subtraction, no multiply), so ``|z| <= 0.2``, ``z**2 <= 0.04``. Relative error <= 1e-15.
    """
    big = s > _SQRT2
    h = 2.0 if big else 1.0
    offset = 1.0 if big else 0.0
    z = (s - h) / (s + h)
    w = z * z
    q = _L7
    q = q * w + _L6
    q = q * w + _L5
    q = q * w + _L4
    q = q * w + _L3
    q = q * w + _L2
    q = q * w + _L1
    q = q * w + _L0
    return z * q + offset


@njit(**_OPTS)
def _soft_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n):
    """One anti-diagonal of soft-DTW in base-2 units, ``n`` flat cells.

    Everything is scaled by ``kf = log2(e) / gamma`` (the features by ``sqrt(kf)`` when packed), which
    turns ``softmin_gamma`` into ``m - log2(1 + 2**(m - med) + 2**(m - M))`` with ``m <= med <= M`` the
    sorted arguments and saves two multiplies per cell: exponents are <= 0 and the log argument is in
    ``[1, 3]``. ``out[t] = cost[t] + softmin(diag[t], up[t], left[t])`` with ``cost`` the squared
    distance of the first three features plus ``extra[t]`` (the other features). Infinite arguments
    (DP borders) give exponent -inf, clamped inside ``_exp2_nonpos``.
    """
    _prefer_512_bit_vectors()
    for t in range(n):
        d0 = x0[t] - y0[t]
        d1 = x1[t] - y1[t]
        d2 = x2[t] - y2[t]
        cost = extra[t] + d0 * d0 + d1 * d1 + d2 * d2
        a = diag[t]
        b = up[t]
        e = left[t]
        lo = min(a, b)
        hi = max(a, b)
        m = min(lo, e)
        med = max(lo, min(hi, e))
        big = max(hi, e)
        s = 1.0 + _exp2_nonpos(m - med) + _exp2_nonpos(m - big)
        out[t] = cost + m - _log2_1_3(s)


@njit(**_OPTS)
def _hard_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n):
    """One anti-diagonal of DTW (squared costs): ``out = cost + min(diag, up, left)``."""
    _prefer_512_bit_vectors()
    for t in range(n):
        d0 = x0[t] - y0[t]
        d1 = x1[t] - y1[t]
        d2 = x2[t] - y2[t]
        out[t] = extra[t] + d0 * d0 + d1 * d1 + d2 * d2 + min(diag[t], min(up[t], left[t]))


@njit(**_OPTS)
def _extra_cost(xs, yr, extra, n, xo, yo):
    """``extra[t] = sum_{d >= FUSED_DIMS} (xs[d, xo + t] - yr[d, yo + t])**2`` for ``t < n``."""
    _prefer_512_bit_vectors()
    for t in range(n):
        extra[t] = 0.0
    for d in range(FUSED_DIMS, xs.shape[0]):
        xd = xs[d, xo : xo + n]
        yd = yr[d, yo : yo + n]
        for t in range(n):
            diff = xd[t] - yd[t]
            extra[t] += diff * diff


@njit(**_OPTS)
def _pack_batch(a, b, ia, ib, n_feat, scale):
    """Pack the pairs ``(a[ia[p]], b[ib[p]])`` of one batch for ``_solve_batch``, times ``scale``.

    Returns ``xs`` (n_feat, T1 * nb) with ``xs[d, t * nb + p] = scale * a[ia[p], t, d]`` and ``yr``
    (n_feat, T2 * nb) with ``yr[d, t * nb + p] = scale * b[ib[p], T2 - 1 - t, d]`` (time-reversed);
    features beyond D are zero.
    """
    nb = ia.shape[0]
    t1, t2 = a.shape[1], b.shape[1]
    xs = np.zeros((n_feat, t1 * nb))
    yr = np.zeros((n_feat, t2 * nb))
    for p in range(nb):
        for t in range(t1):
            for d in range(a.shape[2]):
                xs[d, t * nb + p] = scale * a[ia[p], t, d]
        for t in range(t2):
            for d in range(b.shape[2]):
                yr[d, t * nb + p] = scale * b[ib[p], t2 - 1 - t, d]
    return xs, yr


@njit(**_OPTS)
def _solve_batch(xs, yr, nb, soft):
    """Final DP value ``R[T1, T2]`` of the ``nb`` pairs packed by ``_pack_batch``; returns ``(nb,)``.

    ``soft`` selects the soft-DTW step (costs in the base-2 units of ``_soft_step``) or the DTW step
    (plain squared costs). Memory: 4 buffers of ``(T1 + 1) * nb`` doubles.
    """
    n_feat = xs.shape[0]
    t1 = xs.shape[1] // nb
    t2 = yr.shape[1] // nb
    size = (t1 + 1) * nb
    # Anti-diagonals k-2, k-1 and k, each indexed by i (row) then pair; rotated after each step.
    prev2 = np.empty(size)
    prev1 = np.empty(size)
    cur = np.empty(size)
    extra = np.zeros(size)
    prev1[:nb] = 0.0  # R[0, 0]
    for k in range(1, t1 + t2 + 1):
        # Borders R[0, k] and R[k, 0] are +inf; only cells that later steps read are written.
        if k <= t2:
            cur[:nb] = np.inf
        if k <= t1:
            cur[k * nb : (k + 1) * nb] = np.inf
        i_lo = max(1, k - t2)
        i_hi = min(t1, k - 1)
        if i_lo <= i_hi:
            f0 = i_lo * nb
            n = (i_hi + 1 - i_lo) * nb
            xo = f0 - nb  # x[i - 1] and the cells (i - 1, .) of the previous diagonals
            yo = f0 + (t2 - k) * nb  # y[j - 1] = reversed y[t2 - k + i]
            if n_feat > FUSED_DIMS:
                _extra_cost(xs, yr, extra, n, xo, yo)
            if soft:
                _soft_step(
                    prev2[xo:], prev1[xo:], prev1[f0:],
                    xs[0, xo:], xs[1, xo:], xs[2, xo:], yr[0, yo:], yr[1, yo:], yr[2, yo:],
                    extra, cur[f0:], n,
                )  # fmt: skip
            else:
                _hard_step(
                    prev2[xo:], prev1[xo:], prev1[f0:],
                    xs[0, xo:], xs[1, xo:], xs[2, xo:], yr[0, yo:], yr[1, yo:], yr[2, yo:],
                    extra, cur[f0:], n,
                )  # fmt: skip
        prev2, prev1, cur = prev1, cur, prev2
    return prev1[t1 * nb : (t1 + 1) * nb].copy()


@intrinsic
def _fetch_add(typingctx, counter, delta):
    """Atomically ``old = counter[0]; counter[0] += delta; return old`` (int64 array, int64)."""
    sig = types.int64(counter, delta)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], arr, [cgutils.intp_t(0)])
        return builder.atomic_rmw("add", ptr, args[1], "monotonic")

    return sig, codegen


@njit(parallel=True, **_OPTS)
def pair_values(a, b, ia, ib, gamma, soft, n_threads):
    """soft-DTW (``soft``) or DTW between ``a[ia[p]]`` and ``b[ib[p]]`` for every pair ``p``.

    Parameters
    ----------
    a : (NA, T1, D) float64, C-contiguous
    b : (NB, T2, D) float64, C-contiguous
    ia, ib : (P,) int64
        Pair indices into ``a`` and ``b``.
    gamma : float
        Soft-min smoothing (> 0); ignored for DTW.
    soft : bool
        soft-DTW value ``R[T1, T2]`` if True, DTW distance if False.
    n_threads : int
        Worker count, normally ``numba.get_num_threads()`` (passed in because calling it inside the
        kernel would make the kernel uncacheable).

    Returns
    -------
    (P,) float64

    Notes
    -----
    The pairs are cut into batches of at most ``LANES`` pairs, as many per thread and as equal as
    possible. numba's ``prange`` hands out iterations statically, so one slow (shared) core would
    hold up the whole call; instead each thread takes the next batch from an atomic counter until
    none are left. Memory per thread: one batch, at most ``LANES * (max(D, 3) * (T1 + T2) + 4 * (T1 + 1))``
    doubles.
    """
    n_pairs = ia.shape[0]
    n_feat = max(a.shape[2], FUSED_DIMS)
    out = np.empty(n_pairs)
    # soft-DTW runs in units of gamma / log2(e) (see ``_soft_step``): costs scale by kf, features by sqrt(kf).
    scale = math.sqrt(_LOG2E / gamma) if soft else 1.0
    per_thread = (n_pairs + n_threads * LANES - 1) // (n_threads * LANES)
    n_batches = max(1, per_thread * n_threads)
    width = (n_pairs + n_batches - 1) // n_batches
    next_batch = np.zeros(1, dtype=np.int64)
    for _ in prange(n_threads):
        while True:
            p0 = _fetch_add(next_batch, 1) * width
            if p0 >= n_pairs:
                break
            nb = min(width, n_pairs - p0)
            xs, yr = _pack_batch(a, b, ia[p0 : p0 + nb], ib[p0 : p0 + nb], n_feat, scale)
            out[p0 : p0 + nb] = _solve_batch(xs, yr, nb, soft)
    if soft:
        return out * (gamma * _LN2)  # back from base-2 units: R = R2 / kf
    return np.sqrt(out)


@njit(parallel=True, cache=True, error_model="numpy", fastmath={"contract", "reassoc"})
def euclidean_cross(x, y):
    """Frobenius distances between the rows of ``x`` (N, F) and ``y`` (M, F); returns (N, M).

    ``reassoc`` lets the per-pair sum of squares vectorise; it only reorders a sum of non-negative
    terms, and ``x_i - y_j`` squares to the same value as ``y_j - x_i``, so ``euclidean_cross(x, x)``
    is exactly symmetric with a zero diagonal.
    """
    n, m, f = x.shape[0], y.shape[0], x.shape[1]
    out = np.empty((n, m))
    for i in prange(n):
        for j in range(m):
            acc = 0.0
            for k in range(f):
                diff = x[i, k] - y[j, k]
                acc += diff * diff
            out[i, j] = math.sqrt(acc)
    return out
