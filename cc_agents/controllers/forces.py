"""Fitting fingertip forces into one TriFinger finger's torque box and friction cone.

A finger of three joints applies a Cartesian fingertip force ``F`` as joint torques
``tau = g + J^T F`` (``g``: the torques that balance the finger's own weight, ``J``: the (3, 3)
translational Jacobian of its tip). Every joint is limited to :data:`TORQUE_BUDGET`; a contact
force holds without slipping while it stays inside the friction cone ``|f_t| <= mu f_n`` of the
contact normal. The functions here find how much of a wanted force fits both limits; the scripted
controllers (:class:`~cc_agents.controllers.rig.Rig`) call them every physics step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cc_envs.manipulation.robot import MAX_TORQUE

TORQUE_BUDGET = MAX_TORQUE - 0.01
"""Torque the controllers plan with (N m): a margin below the limit for the env's safety damping."""


def torque_range(g: np.ndarray, a_t: np.ndarray, a_n: np.ndarray, alpha: float) -> tuple[float, float]:
    """Interval of ``S >= 0`` with ``|g + alpha a_t + S a_n| <= TORQUE_BUDGET`` on all three joints.

    Parameters
    ----------
    g
        (3,) the finger's gravity torques (N m).
    a_t, a_n
        (3,) joint torques per unit of the two force components (``J^T`` times each direction).
    alpha
        The share of ``a_t`` applied.

    Returns
    -------
    tuple of float
        ``(lo, hi)``; ``hi`` may be inf, and ``lo > hi`` when no ``S`` fits.
    """
    lo, hi = 0.0, np.inf
    for j in range(3):
        b = g[j] + alpha * a_t[j]
        a = a_n[j]
        if abs(a) < 1e-12:
            if abs(b) > TORQUE_BUDGET:
                return 1.0, 0.0
            continue
        x1, x2 = (-TORQUE_BUDGET - b) / a, (TORQUE_BUDGET - b) / a
        if x1 > x2:
            x1, x2 = x2, x1
        lo, hi = max(lo, x1), min(hi, x2)
    return lo, hi


def allocate(
    g: np.ndarray, jac: np.ndarray, track: np.ndarray, n: np.ndarray, mu: float
) -> tuple[float, float, float]:
    """Fit a tracking force and a force along ``n`` into one finger's torque box.

    Parameters
    ----------
    g
        (3,) the finger's gravity torques (N m).
    jac
        (3, 3) the translational Jacobian of its tip.
    track
        (3,) the tracking force (N), orthogonal to ``n``.
    n
        (3,) unit direction of the second force (a contact normal, or a push direction).
    mu
        Friction coefficient of the cone ``S >= alpha |track| / mu``; ``inf`` drops the cone.

    Returns
    -------
    tuple of float
        ``(alpha, s_lo, s_hi)``: the largest share ``alpha`` in [0, 1] of ``track`` for which some
        force ``S`` along ``n`` fits (inside the cone too), and the range of such ``S``.
    """
    a_t, a_n = jac.T @ track, jac.T @ n
    t = float(np.linalg.norm(track))

    def feasible(alpha: float) -> tuple[bool, float, float]:
        lo, hi = torque_range(g, a_t, a_n, alpha)
        need = alpha * t / mu if np.isfinite(mu) else 0.0
        return hi >= max(lo, need), lo, hi

    ok, lo, hi = feasible(1.0)
    if ok:
        return 1.0, lo, hi
    a0, a1 = 0.0, 1.0
    for _ in range(12):
        mid = 0.5 * (a0 + a1)
        if feasible(mid)[0]:
            a0 = mid
        else:
            a1 = mid
    _, lo, hi = feasible(a0)
    return a0, lo, max(hi, lo)


def fit_torque(g: np.ndarray, jac: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Joint torques ``g + J^T force`` with the force part scaled down until every joint fits.

    Parameters
    ----------
    g
        (3,) the finger's gravity torques (N m).
    jac
        (3, 3) the translational Jacobian of its tip.
    force
        (3,) the wanted fingertip force (N).

    Returns
    -------
    np.ndarray
        (3,) ``g + s J^T force`` with the largest ``s`` in [0, 1] that keeps every joint within
        :data:`TORQUE_BUDGET` (a joint that gravity alone already takes past it is left so).
    """
    a = jac.T @ force
    s = 1.0
    for j in range(3):
        if abs(g[j] + a[j]) > TORQUE_BUDGET and abs(a[j]) > 1e-12:
            s = min(s, max((np.sign(a[j]) * TORQUE_BUDGET - g[j]) / a[j], 0.0))
    return g + s * a


def cone_range(force: np.ndarray, h: np.ndarray, n: np.ndarray, mu: float) -> tuple[float, float]:
    """Interval of ``S >= 0`` for which ``force + S h`` lies in the friction cone of normal ``n``.

    ``|f_t| <= mu f_n`` with ``f = force + S h`` is a quadratic inequality in ``S``.

    Parameters
    ----------
    force
        (3,) the contact force without the squeeze (N).
    h
        (3,) unit squeeze direction.
    n
        (3,) unit contact normal (into the block).
    mu
        Friction coefficient.

    Returns
    -------
    tuple of float
        ``(lo, hi)``; ``hi`` may be inf, and ``lo > hi`` when no ``S`` works.
    """
    c, d = float(force @ n), float(h @ n)
    a_vec, b_vec = force - c * n, h - d * n
    qa = float(b_vec @ b_vec) - mu * mu * d * d
    qb = 2.0 * (float(a_vec @ b_vec) - mu * mu * c * d)
    qc = float(a_vec @ a_vec) - mu * mu * c * c
    # f_n = c + S d >= 0
    lo, hi = 0.0, np.inf
    if abs(d) > 1e-12:
        if d > 0:
            lo = max(lo, -c / d)
        else:
            hi = min(hi, -c / d)
    elif c < 0:
        return 1.0, 0.0
    if abs(qa) < 1e-12:
        if abs(qb) < 1e-12:
            return (lo, hi) if qc <= 0 else (1.0, 0.0)
        root = -qc / qb
        return (max(lo, root), hi) if qb < 0 else (lo, min(hi, root))
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0:
        return (lo, hi) if qa < 0 else (1.0, 0.0)
    r1, r2 = sorted(((-qb - np.sqrt(disc)) / (2 * qa), (-qb + np.sqrt(disc)) / (2 * qa)))
    if qa > 0:
        return max(lo, r1), min(hi, r2)
    # qa < 0: the inequality holds outside (r1, r2); the cone side is the one with f_n >= 0
    if r2 <= lo:
        return lo, hi
    if r1 >= hi:
        return lo, hi
    return (max(lo, r2), hi) if d >= 0 else (lo, min(hi, r1))


def squeeze_window(
    g: np.ndarray, jac: np.ndarray, force: np.ndarray, h: np.ndarray, n: np.ndarray, mu: float
) -> tuple[float, float]:
    """Squeezes ``S`` for which the contact force ``force + S h`` of one finger is feasible.

    Feasible: inside the friction cone of the contact normal ``n`` (:func:`cone_range`) and, with
    the finger's gravity torques ``g``, inside the torque box (:func:`torque_range`).

    Parameters
    ----------
    g, jac
        (3,) gravity torques and (3, 3) tip Jacobian of the finger.
    force, h, n, mu
        As in :func:`cone_range`.

    Returns
    -------
    tuple of float
        ``(lo, hi)``; ``lo > hi`` when no squeeze is feasible.
    """
    lo_b, hi_b = torque_range(g, jac.T @ force, jac.T @ h, 1.0)
    lo_c, hi_c = cone_range(force, h, n, mu)
    return max(lo_b, lo_c), min(hi_b, hi_c)


def largest_share(test: Callable[[float], bool], steps: int = 7) -> float:
    """Largest ``a`` in [0, 1] with ``test(a)`` true, by bisection.

    Parameters
    ----------
    test
        A predicate on shares, assumed true at 0 and monotone (true below some share, false above).
    steps
        Bisection steps where ``test(1)`` fails: the result is then within ``2**-steps`` below the
        true limit.

    Returns
    -------
    float
        1.0 if ``test(1.0)``, else the last share found to pass (0.0 if none did).
    """
    if test(1.0):
        return 1.0
    a0, a1 = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (a0 + a1)
        if test(mid):
            a0 = mid
        else:
            a1 = mid
    return a0
