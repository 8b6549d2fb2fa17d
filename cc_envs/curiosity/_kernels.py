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

Three soft-DTW recursions compute the same value (to rounding, relative 1e-13):

- the log domain (``_soft_step``) holds ``R`` and pays two exponentials and a logarithm per cell;
- the exponential domain (``_exp_step``) holds ``E = exp(-R / gamma)``, for which the soft-min is a
  plain sum: one exponential per cell, no logarithm, all terms positive (rounding errors stay
  relative: no cancellation). Plain doubles hold it wherever a bound on the local costs (from the
  series' bounding boxes) proves that no value leaves the normal range (``exp_domain_fits``): series
  whose spread is small against ``sqrt(gamma)`` for their length, like the block trajectories of the
  discovery (60 x 198 x 3 in metres, gamma 0.5);
- the wide exponential domain (``_wide_step``) stores each cell as a mantissa and an int64 exponent,
  so any range fits; its exponent work is integer arithmetic, cheaper than the log domain's
  transcendental functions. It takes every other batch whose costs stay below ``WIDE_COST_LIMIT``
  (2**50 in units of gamma / log2(e); ``wide_domain_fits``); only batches beyond that, far past any
  real data, take the log domain.

The exponential step costs about half the log step per DP cell and the wide step a little more
than the exponential one (``benchmarks/bench_softdtw.py``; figures in ``docs/performance.md``).

Without SVML, numba's ``math.exp`` / ``math.log`` are scalar libm calls that stop
vectorisation; the soft-min uses its own branch-free ``2**u`` and ``log`` built from float arithmetic,
with near-minimax polynomial coefficients (Chebyshev fits, computed once with mpmath at 60 digits).

LLVM's default tuning for Intel cores with AVX-512 prefers 256-bit vectors (4 doubles), to spare
older parts the clock penalty of 512-bit instructions; the DP steps ask for 512-bit vectors per function
(``_prefer_512_bit_vectors``), which makes the soft-DTW matrix faster on such cores and changes no
bit of the result (no reassociation is allowed). Where AVX-512 is absent the request has no effect.

All kernels are compiled for float64 C-contiguous arrays only; ``error_model="numpy"`` removes the
zero-division checks that would otherwise block vectorisation, and ``fastmath={"contract"}`` only
allows fused multiply-adds (no reassociation, so infinities and rounding stay IEEE).
"""

from __future__ import annotations

import math
from typing import Literal, TypedDict

import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["pair_values", "euclidean_cross"]


class _JitOptions(TypedDict):
    """The keyword arguments of ``njit`` that every kernel shares."""

    cache: bool
    error_model: Literal["python", "numpy"]
    fastmath: set[str]


_FM = {"contract"}
_OPTS: _JitOptions = {"cache": True, "error_model": "numpy", "fastmath": _FM}

# Pairs per batch: 16 pairs x 198 steps x 3 features keep a batch's working set (~0.25 MB) in L2, and
# make each anti-diagonal loop long enough to amortise its setup.
LANES = 16
# Features folded into the soft-min loop itself; further features are summed in a separate pass.
FUSED_DIMS = 3

# 2**r on [-1/2, 1/2], degree 10: max relative error 3.1e-16 (Chebyshev interpolation).
_P0 = 1.0
_P1 = 0.69314718055995
_P2 = 0.24022650695910097
_P3 = 0.05550410866444772
_P4 = 0.009618129107606888
_P5 = 0.0013333558230164974
_P6 = 0.0001540353044173605
_P7 = 1.5252657260200837e-05
_P8 = 1.321544258792169e-06
_P9 = 1.0208690299958306e-07
_P10 = 7.072585949269223e-09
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
# DP modes of ``_solve_batch``.
DTW, SOFT_LOG, SOFT_EXP, SOFT_WIDE = 0, 1, 2, 3
# ``SOFT_WIDE`` splits each local cost into integer and fraction with the magic-number rounding,
# exact below 2**51, and its int64 exponents sum up to T1 + T2 such integers (see ``wide_domain_fits``).
WIDE_COST_LIMIT = 2.0**50
WIDE_PATH_LIMIT = 2.0**60
_MAGIC_BITS = np.float64(_ROUND_MAGIC).view(np.int64).item()
_MANTISSA_MASK = (1 << 52) - 1
# Exponent of the border cells (E = 0): below any reachable one (> -WIDE_PATH_LIMIT), free of int64 overflow.
_BORDER_EXPONENT = -(1 << 62)
# log2(1 + sqrt 2): Delannoy numbers (path counts) grow by at most 1 + sqrt 2 per anti-diagonal.
LOG2_DELANNOY = math.log2(1.0 + math.sqrt(2.0))
# Budget of ``exp_domain_fits``: (T1 + T2) (cost bound + LOG2_DELANNOY), i.e. 1000 octaves each side of 1.
EXP_DOMAIN_OCTAVES = 2000.0


# numba's stubs type an ``@intrinsic`` as its typing function, ``(typingctx, *args)``; jitted code calls
# it without ``typingctx``, so those calls carry ``type: ignore[call-arg]``.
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
def _split_integer(u):
    """``(r, k)`` with ``u = k + r``, ``k`` the nearest integer (int64) and ``|r| <= 1/2``; ``|u| < 2**51``.

    Adding 1.5 * 2**52 rounds ``u`` to an integer held in the low mantissa bits of the sum.
    """
    rounded = u + _ROUND_MAGIC
    r = u - (rounded - _ROUND_MAGIC)
    return r, np.float64(rounded).view(np.int64) - _MAGIC_BITS


@njit(**_OPTS)
def _exp2_poly(r):
    """``2**r`` for ``|r| <= 1/2``: the degree-10 polynomial, split into even and odd parts (two short
    dependency chains instead of one long one). Relative error <= 5e-16."""
    r2 = r * r
    even = _P10
    even = even * r2 + _P8
    even = even * r2 + _P6
    even = even * r2 + _P4
    even = even * r2 + _P2
    even = even * r2 + _P0
    odd = _P9
    odd = odd * r2 + _P7
    odd = odd * r2 + _P5
    odd = odd * r2 + _P3
    odd = odd * r2 + _P1
    return even + odd * r


@njit(**_OPTS)
def _exp2_reduced(u):
    """``2**u`` for ``-1000 <= u <= 1000``, branch-free, no clamp (the caller guarantees the range).

    ``u = k + r`` with ``|r| <= 1/2``; ``2**k`` is built directly in the exponent bits (exact for
    -1022 <= k <= 1023). Relative error <= 5e-16: the exponential-domain DP multiplies one such
    factor per cell along every path, so the error adds up over ``T1 + T2`` cells.
    """
    r, k = _split_integer(u)
    return _exp2_poly(r) * np.int64((k + 1023) << 52).view(np.float64)


@njit(**_OPTS)
def _exp2_nonpos(u):
    """``2**u`` for ``u <= 0``; ``u`` below ``EXP2_FLOOR`` (and ``-inf``) is clamped to it.

    The log domain's soft-min terms (DP borders pass ``-inf``). Relative error <= 5e-16 on
    ``[EXP2_FLOOR, 0]``. NaN is not supported (inputs are validated upstream).
    """
    return _exp2_reduced(max(u, EXP2_FLOOR))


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
def _local_cost(x0, x1, x2, y0, y1, y2, extra, t):
    """Cell ``t``'s squared distance: the three fused features plus ``extra[t]`` (the others)."""
    d0 = x0[t] - y0[t]
    d1 = x1[t] - y1[t]
    d2 = x2[t] - y2[t]
    return extra[t] + d0 * d0 + d1 * d1 + d2 * d2


@njit(**_OPTS)
def _soft_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n):
    """One anti-diagonal of soft-DTW in base-2 units, ``n`` flat cells.

    Everything is scaled by ``kf = log2(e) / gamma`` (the features by ``sqrt(kf)`` when packed), which
    turns ``softmin_gamma`` into ``m - log2(1 + 2**(m - u) + 2**(m - v))`` with ``m`` the least
    argument and ``u``, ``v`` the other two (in either order: four min/max, not a full sort), and
    saves two multiplies per cell: exponents are <= 0 and the log argument is in ``[1, 3]``.
    ``out[t] = cost[t] + softmin(diag[t], up[t], left[t])`` with ``cost`` the squared distance of the
    first three features plus ``extra[t]`` (the other features). Infinite arguments (DP borders) give
    exponent -inf, clamped inside ``_exp2_nonpos``.
    """
    _prefer_512_bit_vectors()  # type: ignore[call-arg]  # numba's stub: see the intrinsic
    for t in range(n):
        cost = _local_cost(x0, x1, x2, y0, y1, y2, extra, t)
        a = diag[t]
        b = up[t]
        e = left[t]
        lo = min(a, b)
        m = min(lo, e)
        # If e < lo the others are lo and hi = max(a, b); otherwise e and hi.
        u = max(a, b)
        v = max(lo, e)
        s = 1.0 + _exp2_nonpos(m - u) + _exp2_nonpos(m - v)
        out[t] = cost + m - _log2_1_3(s)


@njit(**_OPTS)
def _exp_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n, alpha, grow):
    """One anti-diagonal of soft-DTW in the exponential domain, ``n`` flat cells.

    Holds ``E = 2**-R`` (base-2 units as in ``_soft_step``), for which the soft-min recursion is
    linear: ``E(i, j) = 2**-cost(i, j) * (E(i-1, j-1) + E(i-1, j) + E(i, j-1))``. One ``2**u`` per
    cell instead of two and a ``log``; every term is positive, so rounding errors stay relative and
    do not grow by cancellation. Borders are ``E = 0``.

    To keep the values in range each cell is stored as ``E(i, j) * 2**(alpha (i + j))``; with
    ``grow = 2**alpha`` the recursion becomes ``2**(alpha - cost) * (grow * diag + up + left)``, so
    the scaling costs nothing per cell. ``_solve_batch`` picks ``alpha`` and uses this step only
    where ``exp_domain_fits``.
    """
    _prefer_512_bit_vectors()  # type: ignore[call-arg]  # numba's stub: see the intrinsic
    for t in range(n):
        cost = _local_cost(x0, x1, x2, y0, y1, y2, extra, t)
        out[t] = _exp2_reduced(alpha - cost) * (grow * diag[t] + (up[t] + left[t]))


@njit(**_OPTS)
def _pow2_int(d):
    """``2**d`` for an int64 ``d <= 0``, as a double; below -1000 it is clamped (a vanishing term)."""
    return np.int64((max(d, -1000) + 1023) << 52).view(np.float64)


@njit(**_OPTS)
def _wide_step(e_diag, m_diag, e_up, m_up, e_left, m_left, x0, x1, x2, y0, y1, y2, extra, out_e, out_m, n):
    """One anti-diagonal of soft-DTW in the exponential domain with a separate exponent per cell.

    Each cell holds ``E = 2**-R = m * 2**e`` as a mantissa ``m`` in ``[1, 2)`` and an int64 exponent
    ``e``, so no value can leave the range of the doubles whatever the costs. The three neighbours
    are aligned to the largest exponent (exact power-of-two scalings; terms more than 1000 octaves
    below vanish), summed, multiplied by ``2**-cost`` (the fraction of ``cost`` through the degree-10
    polynomial, its integer part straight into the exponent) and renormalised through the bits.
    Borders have ``m = 0`` and a far-negative exponent. Only where ``wide_domain_fits``.
    Most of the exponent work is integer arithmetic, which runs beside the floating-point pipe.
    """
    _prefer_512_bit_vectors()  # type: ignore[call-arg]  # numba's stub: see the intrinsic
    for t in range(n):
        cost = _local_cost(x0, x1, x2, y0, y1, y2, extra, t)
        ea = e_diag[t]
        eb = e_up[t]
        ec = e_left[t]
        top = max(ea, max(eb, ec))
        total = (
            m_diag[t] * _pow2_int(ea - top) + m_up[t] * _pow2_int(eb - top) + m_left[t] * _pow2_int(ec - top)
        )
        r, whole = _split_integer(-cost)
        bits = np.float64(total * _exp2_poly(r)).view(np.int64)
        out_e[t] = top + whole + ((bits >> 52) - 1023)
        out_m[t] = np.int64((bits & _MANTISSA_MASK) | _EXPONENT_ONE).view(np.float64)


@njit(**_OPTS)
def _hard_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n):
    """One anti-diagonal of DTW (squared costs): ``out = cost + min(diag, up, left)``."""
    _prefer_512_bit_vectors()  # type: ignore[call-arg]  # numba's stub: see the intrinsic
    for t in range(n):
        out[t] = _local_cost(x0, x1, x2, y0, y1, y2, extra, t) + min(diag[t], min(up[t], left[t]))


@njit(**_OPTS)
def _extra_cost(xs, yr, extra, n, xo, yo):
    """``extra[t] = sum_{d >= FUSED_DIMS} (xs[d, xo + t] - yr[d, yo + t])**2`` for ``t < n``."""
    _prefer_512_bit_vectors()  # type: ignore[call-arg]  # numba's stub: see the intrinsic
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


# Long by design: one compiled loop nest over the pairs and the DP cells, its four recursions inline
# (a call per cell, or per recursion, would cost numba the inlining the hot loop depends on).
@njit(**_OPTS)
def _solve_batch(xs, yr, nb, mode, cost_bound):
    """Final DP value ``R[T1, T2]`` of the ``nb`` pairs packed by ``_pack_batch``; returns ``(nb,)``.

    ``mode`` is ``DTW`` (plain squared costs) or one of three soft-DTW recursions, all in the base-2
    units of ``_soft_step``: ``SOFT_LOG``, ``SOFT_EXP`` (allowed only where
    ``exp_domain_fits(cost_bound, T1, T2)``) or ``SOFT_WIDE`` (only where ``wide_domain_fits``).
    ``cost_bound`` bounds every scaled local cost of the batch; only ``SOFT_EXP`` uses it.
    Memory: 7 buffers of ``(T1 + 1) * nb`` doubles.
    """
    n_feat = xs.shape[0]
    t1 = xs.shape[1] // nb
    t2 = yr.shape[1] // nb
    size = (t1 + 1) * nb
    # Centres the exponents of the scaled cells on 0 (see ``exp_domain_fits``).
    alpha = 0.5 * (cost_bound - LOG2_DELANNOY) if mode == SOFT_EXP else 0.0
    grow = 2.0**alpha
    # R itself (SOFT_LOG, DTW) or E = 2**-R: borders R = +inf are E = 0, and R[0, 0] = 0 is E = 1.
    holds_r = mode == SOFT_LOG or mode == DTW
    border = np.inf if holds_r else 0.0
    # Anti-diagonals k-2, k-1 and k, each indexed by i (row) then pair; rotated after each step.
    # SOFT_WIDE keeps the mantissas here and the exponents in the e* buffers.
    prev2 = np.empty(size)
    prev1 = np.empty(size)
    cur = np.empty(size)
    e_prev2 = np.empty(size if mode == SOFT_WIDE else 0, dtype=np.int64)
    e_prev1 = np.empty(size if mode == SOFT_WIDE else 0, dtype=np.int64)
    e_cur = np.empty(size if mode == SOFT_WIDE else 0, dtype=np.int64)
    extra = np.zeros(size)
    prev1[:nb] = 0.0 if holds_r else 1.0
    if mode == SOFT_WIDE:
        e_prev1[:nb] = 0
    for k in range(1, t1 + t2 + 1):
        # Borders R[0, k] and R[k, 0]; only cells that later steps read are written.
        if k <= t2:
            cur[:nb] = border
            if mode == SOFT_WIDE:
                e_cur[:nb] = _BORDER_EXPONENT
        if k <= t1:
            cur[k * nb : (k + 1) * nb] = border
            if mode == SOFT_WIDE:
                e_cur[k * nb : (k + 1) * nb] = _BORDER_EXPONENT
        i_lo = max(1, k - t2)
        i_hi = min(t1, k - 1)
        if i_lo <= i_hi:
            f0 = i_lo * nb
            n = (i_hi + 1 - i_lo) * nb
            xo = f0 - nb  # x[i - 1] and the cells (i - 1, .) of the previous diagonals
            yo = f0 + (t2 - k) * nb  # y[j - 1] = reversed y[t2 - k + i]
            if n_feat > FUSED_DIMS:
                _extra_cost(xs, yr, extra, n, xo, yo)
            # The cells (i - 1, j - 1), (i - 1, j) and (i, j - 1), and the features of x[i - 1], y[j - 1].
            diag, up, left = prev2[xo:], prev1[xo:], prev1[f0:]
            x0, x1, x2 = xs[0, xo:], xs[1, xo:], xs[2, xo:]
            y0, y1, y2 = yr[0, yo:], yr[1, yo:], yr[2, yo:]
            out = cur[f0:]
            if mode == SOFT_WIDE:
                e_diag, e_up, e_left, e_out = e_prev2[xo:], e_prev1[xo:], e_prev1[f0:], e_cur[f0:]
                _wide_step(e_diag, diag, e_up, up, e_left, left, x0, x1, x2, y0, y1, y2, extra, e_out, out, n)
            elif mode == SOFT_EXP:
                _exp_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n, alpha, grow)
            elif mode == SOFT_LOG:
                _soft_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n)
            else:
                _hard_step(diag, up, left, x0, x1, x2, y0, y1, y2, extra, out, n)
        prev2, prev1, cur = prev1, cur, prev2
        e_prev2, e_prev1, e_cur = e_prev1, e_cur, e_prev2
    last = t1 * nb
    final = prev1[last : last + nb].copy()
    if mode == SOFT_EXP:
        # The final cell was stored times 2**(alpha (T1 + T2)).
        for p in range(nb):
            final[p] = alpha * (t1 + t2) - math.log2(final[p])
    elif mode == SOFT_WIDE:
        for p in range(nb):
            final[p] = -(e_prev1[last + p] + math.log2(final[p]))
    return final


@njit(**_OPTS)
def exp_domain_fits(cost_bound, t1, t2):
    """Whether the ``SOFT_EXP`` DP of (T1, T2) series keeps every value a normal double.

    ``cost_bound`` bounds every local cost in base-2 units (``c``). A cell on anti-diagonal
    ``k = i + j`` holds ``E`` between one path's weight, ``>= 2**(-c k)``, and its number of paths
    (a Delannoy number, ``<= (1 + sqrt 2)**k = 2**(L k)``) times the largest weight, 1. Stored times
    ``2**(alpha k)`` with ``alpha = (c - L) / 2``, both ends are ``2**(+-k (c + L) / 2)``, and so are
    the partial sums and the factors ``2**(alpha - cost)``; ``EXP_DOMAIN_OCTAVES`` keeps
    ``k (c + L) / 2`` at most 1000 for ``k <= T1 + T2``, inside the normal doubles' exponents
    (-1022 to 1023) with a margin.
    """
    return (t1 + t2) * (cost_bound + LOG2_DELANNOY) <= EXP_DOMAIN_OCTAVES


@njit(**_OPTS)
def wide_domain_fits(cost_bound, t1, t2):
    """Whether ``SOFT_WIDE`` is exact for (T1, T2) series with local costs below ``cost_bound`` (base 2).

    Each cost must split into integer and fraction exactly (below ``WIDE_COST_LIMIT``), and the
    exponents, at least ``-(T1 + T2) * cost_bound``, must stay above the borders' (below
    ``WIDE_PATH_LIMIT`` in magnitude).
    """
    return cost_bound < WIDE_COST_LIMIT and cost_bound * (t1 + t2) < WIDE_PATH_LIMIT


@njit(**_OPTS)
def _cost_bound(a_lo, a_hi, b_lo, b_hi, ia, ib, scale):
    """Bound on every local cost of the pairs ``(a[ia[p]], b[ib[p]])``, times ``scale**2``.

    The squared diagonal of the bounding box of both series (``a_lo``, ``a_hi``: (NA, D) per-series
    minima and maxima from ``_bounds``; ``b_lo``, ``b_hi`` likewise), maximised over the pairs.
    """
    worst = 0.0
    for p in range(ia.shape[0]):
        c = 0.0
        for d in range(a_lo.shape[1]):
            extent = max(a_hi[ia[p], d], b_hi[ib[p], d]) - min(a_lo[ia[p], d], b_lo[ib[p], d])
            c += extent * extent
        worst = max(worst, c)
    return worst * scale * scale


@intrinsic
def _fetch_add(typingctx, counter, delta):
    """Atomically ``old = counter[0]; counter[0] += delta; return old`` (int64 array, int64)."""
    sig = types.int64(counter, delta)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], arr, [cgutils.intp_t(0)])
        return builder.atomic_rmw("add", ptr, args[1], "monotonic")

    return sig, codegen


@njit(**_OPTS)
def _bounds(x):
    """Per-series minima and maxima of ``x`` (N, T, D): two (N, D) arrays."""
    lo = np.empty((x.shape[0], x.shape[2]))
    hi = np.empty((x.shape[0], x.shape[2]))
    for n in range(x.shape[0]):
        for d in range(x.shape[2]):
            lo[n, d] = x[n, 0, d]
            hi[n, d] = x[n, 0, d]
        for t in range(1, x.shape[1]):
            for d in range(x.shape[2]):
                lo[n, d] = min(lo[n, d], x[n, t, d])
                hi[n, d] = max(hi[n, d], x[n, t, d])
    return lo, hi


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
    doubles. A soft-DTW batch runs in the exponential domain if ``exp_domain_fits`` its cost bound
    (the worst pair's), else in the log domain; the two agree to rounding (relative 1e-13).
    """
    n_pairs = ia.shape[0]
    n_feat = max(a.shape[2], FUSED_DIMS)
    out = np.empty(n_pairs)
    # soft-DTW runs in units of gamma / log2(e) (see ``_soft_step``): costs scale by kf, features by sqrt(kf).
    scale = math.sqrt(_LOG2E / gamma) if soft else 1.0
    a_lo, a_hi = _bounds(a)
    b_lo, b_hi = _bounds(b)
    per_thread = (n_pairs + n_threads * LANES - 1) // (n_threads * LANES)
    n_batches = max(1, per_thread * n_threads)
    width = (n_pairs + n_batches - 1) // n_batches
    next_batch = np.zeros(1, dtype=np.int64)
    for _ in prange(n_threads):
        while True:
            p0 = _fetch_add(next_batch, 1) * width  # type: ignore[call-arg]  # numba's stub: see _fetch_add
            if p0 >= n_pairs:
                break
            nb = min(width, n_pairs - p0)
            pa, pb = ia[p0 : p0 + nb], ib[p0 : p0 + nb]
            mode = DTW
            bound = 0.0
            if soft:
                bound = _cost_bound(a_lo, a_hi, b_lo, b_hi, pa, pb, scale)
                if exp_domain_fits(bound, a.shape[1], b.shape[1]):
                    mode = SOFT_EXP
                elif wide_domain_fits(bound, a.shape[1], b.shape[1]):
                    mode = SOFT_WIDE
                else:
                    mode = SOFT_LOG
            xs, yr = _pack_batch(a, b, pa, pb, n_feat, scale)
            out[p0 : p0 + nb] = _solve_batch(xs, yr, nb, mode, bound)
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
