"""The per-vehicle OCBF QPs of one step, solved as one batch.

For vehicle ``i`` the decision variables are ``(u, s)`` and the QP is

    min  1/2 (u - u_ref[i])^2 + 1/2 p_s s^2
    s.t. A[i, j] u <= B[i, j]        j = 0..m-1 (CBF rows; padding rows: A = 0, B = +inf)
         c_u[i] u - s <= c_b[i]      (relaxed CLF row)
         u_min[i] <= u <= u_max[i]

Two solvers with one result type:

- ``method="exact"``: the u-rows reduce to an interval ``[lo, hi]``; the slack is eliminated
  (``s = max(0, c_u u - c_b)`` at the optimum), leaving a 1-D convex piecewise quadratic whose
  minimiser over the interval is a clip of its unconstrained minimiser. One compiled loop
  over the vehicles (:func:`solve_exact`), which the controller's step kernel calls too.
- ``method="piqp"``: one sparse block-diagonal problem for the whole batch, solved by PIQP
  with tight tolerances; if PIQP reports the batch primal infeasible, the batch is split in
  halves recursively to find the infeasible vehicles (each block is independent).

Infeasibility is never silent: ``status`` says which vehicles had no feasible ``u`` and
``fell_back`` which ones got the fallback control (see :func:`fallback_control`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

#: Rows count as satisfied up to this violation, measured in u units: (A u - B) / |A|.
FEAS_TOL = 1e-9
#: piqp path: a run that hits max_iter with a primal residual above this is infeasible.
PIQP_STUCK_RES = 1e-6
#: A row is "active" at the solution if its normalised slack (B - A u) / |A| <= ACTIVE_TOL.
ACTIVE_TOL = 1e-7

__all__ = [
    "ACTIVE_TOL",
    "FEAS_TOL",
    "Adaptive",
    "QPBatch",
    "QPBatchResult",
    "QPSolution",
    "QPStatus",
    "fallback_control",
    "PACBF_MIN_B",
    "solve_adaptive",
    "solve_ocbf_batch",
    "solve_exact",
    "tight_piqp",
]

_INF = math.inf


class QPStatus(IntEnum):
    """Per-vehicle outcome (values stored in :attr:`QPBatchResult.status`)."""

    SOLVED = 0  #: optimal solution found
    INFEASIBLE = 1  #: no u satisfies the CBF rows and the bounds; fallback applied
    SOLVER_ERROR = 2  #: piqp only: stopped without a verdict (max iter, numerics); fallback


@dataclass(frozen=True)
class QPBatchResult:
    """Solutions of a batch of ``n`` vehicle QPs with ``m`` CBF rows each.

    ``u``, ``s``: (n,) control and CLF slack to apply (fallback control where ``fell_back``).
    ``status``: (n,) :class:`QPStatus` codes. ``fell_back``: (n,) ``status != SOLVED``.
    ``active``: (n, m) rows with ``A != 0`` whose normalised slack ``(B - A u)/|A|`` is
    ``<= ACTIVE_TOL`` at ``u`` (violated rows of fallback vehicles count as active).
    ``unfixable``: (n, m) rows with ``A = 0`` and ``B < -FEAS_TOL`` (no control can satisfy them).
    ``violation``: (n,) largest normalised violation ``max_j (A u - B)/|A|`` over rows with
    ``A != 0`` at the returned ``u`` (``<= FEAS_TOL`` for solved vehicles).
    """

    u: FloatArray
    s: FloatArray
    status: IntArray
    active: BoolArray
    unfixable: BoolArray
    violation: FloatArray
    #: (n,) largest applied penalty ``p_j`` of the adaptive rows (``adaptive`` batches only).
    p_top: FloatArray | None = None

    @property
    def fell_back(self) -> BoolArray:
        """StepVehicles whose QP had no solution and got :func:`fallback_control`."""
        return self.status != QPStatus.SOLVED

    @property
    def n_infeasible(self) -> int:
        """Number of vehicles whose QP was not solved."""
        return int(np.count_nonzero(self.fell_back))


class QPBatch(NamedTuple):
    """The QPs of ``n`` vehicles with ``m`` CBF rows each (module docstring): vehicle ``i``
    is row ``i`` of every field. Built inside the compiled code (a named tuple is free there;
    from Python it costs a few µs per call to type)."""

    A: FloatArray      #: (n, m) the CBF rows' coefficients on u (padding rows: 0)
    B: FloatArray      #: (n, m) the CBF rows' bounds (padding rows: +inf)
    u_ref: FloatArray  #: (n,) the reference control, m/s^2
    c_u: FloatArray    #: (n,) the CLF row's coefficient on u
    c_b: FloatArray    #: (n,) the CLF row's bound
    p_s: FloatArray    #: (n,) the weight of the CLF slack in the cost
    u_min: FloatArray  #: (n,) the lower control bound, m/s^2
    u_max: FloatArray  #: (n,) the upper control bound, m/s^2


class QPSolution(NamedTuple):
    """What the exact solvers write per vehicle of a :class:`QPBatch` (``n`` vehicles, ``m``
    rows; the row masks zero on entry): the fields of :class:`QPBatchResult` but the PACBF
    penalty."""

    u: FloatArray          #: (n,) the control to apply, m/s^2
    s: FloatArray          #: (n,) the CLF slack
    status: IntArray       #: (n,) 0 solved, 1 no feasible u (the fallback applied)
    violation: FloatArray  #: (n,) the largest normalised row violation at u
    active: BoolArray      #: (n, m) rows active at u
    unfixable: BoolArray   #: (n, m) rows with A = 0 and B < -FEAS_TOL


@njit(cache=True)
def new_solution(n, m):
    """An empty :class:`QPSolution` of ``n`` vehicles with ``m`` rows."""
    return QPSolution(np.empty(n), np.empty(n), np.zeros(n, dtype=np.int64), np.empty(n),
                      np.zeros((n, m), dtype=np.bool_), np.zeros((n, m), dtype=np.bool_))


class Adaptive(NamedTuple):
    """PACBF settings of a batch (:func:`solve_adaptive`); the compiled solvers take it with
    ``p_star`` one float per row, ``n_ad`` an int and ``p_max``, ``w_p`` floats."""

    H: FloatArray  #: (n, m) the rows' barrier values b (m; ignored for rows j >= n_ad)
    n_ad: int      #: rows j < n_ad adapt their penalty
    p_star: float | FloatArray  #: their constant gains p* (1/s): one for all, or per row
    p_max: float   #: the penalties' upper bound (1/s)
    w_p: float     #: the weight of (p_j - p*_j)^2 in the cost


def _prepare(
    u_ref: ArrayLike,
    A: ArrayLike,
    B: ArrayLike,
    c_u: ArrayLike,
    c_b: ArrayLike,
    p_s: ArrayLike,
    u_min: ArrayLike,
    u_max: ArrayLike,
) -> tuple[FloatArray, ...]:
    u_ref = np.atleast_1d(np.asarray(u_ref, dtype=float))
    n = u_ref.shape[0]
    A = np.ascontiguousarray(np.asarray(A, dtype=float).reshape(n, -1))
    B = np.ascontiguousarray(np.asarray(B, dtype=float).reshape(n, -1))
    if A.shape != B.shape:
        raise ValueError(f"A and B must have the same shape, got {A.shape} and {B.shape}")

    def vec(z: ArrayLike) -> FloatArray:
        z = np.asarray(z, dtype=float)
        return np.full(n, float(z)) if z.ndim == 0 else np.ascontiguousarray(z.reshape(n))

    c_u, c_b, p_s, u_min, u_max = (vec(z) for z in (c_u, c_b, p_s, u_min, u_max))
    named = (("u_ref", u_ref), ("c_u", c_u), ("c_b", c_b), ("u_min", u_min),
             ("u_max", u_max), ("p_s", p_s), ("A", A))
    # One cheap test for the hot loop; the detailed one only runs to name the culprit.
    total = u_ref.sum() + c_u.sum() + c_b.sum() + u_min.sum() + u_max.sum() + p_s.sum() + A.sum()
    if not np.isfinite(total):
        for name, z in named:
            if not np.all(np.isfinite(z)):
                raise ValueError(f"{name} must be finite, got {z[~np.isfinite(z)][0]!r}")
    if np.isnan(B).any() or (B == -np.inf).any():
        raise ValueError("B must not be NaN or -inf (use +inf for padding rows)")
    if not (p_s > 0).all():
        raise ValueError(f"p_s must be > 0, got {p_s[~(p_s > 0)][0]!r}")
    if (u_min > u_max).any():
        i = int(np.argmax(u_min > u_max))
        raise ValueError(f"u_min > u_max for vehicle {i}: {u_min[i]} > {u_max[i]}")
    return u_ref, A, B, c_u, c_b, p_s, u_min, u_max


# --- the exact solution, one vehicle at a time (compiled) -----------------------------------


@njit(cache=True)
def _interval(A, B, i, unfixable):
    """The interval ``[lo, hi]`` of u that vehicle ``i``'s rows (row ``i`` of ``A``, ``B``)
    allow (bounds not included), marking in row ``i`` of ``unfixable`` the rows with ``A = 0``
    and ``B < -FEAS_TOL`` (no control satisfies them). Returns ``(lo, hi, any_unfixable,
    ok)``; ``ok`` is False for a non-finite ``A`` or a NaN or ``-inf`` ``B``.

    The per-vehicle helpers take the batch's 2-D arrays and a row index, not row views: a
    view is an array object, and each one (and each array argument of a call that is not
    inlined) costs numba two atomic reference-count updates, which were most of the exact
    QP's time at a hundred CAVs."""
    lo, hi = -_INF, _INF
    bad_row = False
    for j in range(A.shape[1]):
        a, b = A[i, j], B[i, j]
        if not math.isfinite(a) or math.isnan(b) or b == -_INF:
            return lo, hi, bad_row, False
        if a > 0:
            r = b / a
            if r < hi:
                hi = r
        elif a < 0:
            r = b / a
            if r > lo:
                lo = r
        elif b < -FEAS_TOL:
            unfixable[i, j] = True
            bad_row = True
    return lo, hi, bad_row, True


@njit(cache=True)
def _clf_minimiser(u_ref, c_u, c_b, p_s):
    """Unconstrained minimiser of ``1/2 (u - u_ref)^2 + 1/2 p_s max(0, c_u u - c_b)^2``."""
    u_pen = (u_ref + p_s * c_u * c_b) / (1.0 + p_s * (c_u * c_u))
    return u_ref if c_u * u_ref - c_b <= 0 else u_pen


@njit(cache=True)
def _fallback(lo, hi, u_min, u_max, u_pref):
    """:func:`fallback_control` of one vehicle, given its rows' interval ``[lo, hi]``."""
    has_lo, has_hi = math.isfinite(lo), math.isfinite(hi)
    if has_lo and has_hi:
        u = 0.5 * (lo + hi)
    elif has_hi:
        u = u_min
    elif has_lo:
        u = u_max
    else:
        u = u_pref
    u = min(max(u, u_min), u_max)
    lo_b = lo if lo > u_min else u_min
    hi_b = hi if hi < u_max else u_max
    if lo_b <= hi_b:
        return min(max(u_pref, lo_b), hi_b)
    return u


@njit(cache=True)
def _finish(A, B, i, u, lo, hi, c_u, c_b, active):
    """Slack, violation and active rows of vehicle ``i``'s control ``u`` (``lo``/``hi``: its
    rows' interval). Returns ``(s, violation)``; fills row ``i`` of ``active``."""
    for j in range(A.shape[1]):
        a = A[i, j]
        if a > 0:
            active[i, j] = B[i, j] / a - u <= ACTIVE_TOL
        elif a < 0:
            active[i, j] = u - B[i, j] / a <= ACTIVE_TOL
    sl = c_u * u - c_b
    # normalised violation (A u - B)/|A|: u - B/A for upper rows, B/A - u for lower ones
    viol_hi, viol_lo = u - hi, lo - u
    return (sl if sl > 0.0 else 0.0), (viol_hi if viol_hi > viol_lo else viol_lo)


@njit(cache=True)
def solve_exact(qp, out):
    """Every vehicle's OCBF QP of the batch ``qp`` (:class:`QPBatch`), exactly: the rows
    bound ``u`` to an interval, the CLF penalty is a one-sided quadratic, so the optimum is
    its minimiser clipped to the interval. Fills ``out`` (:class:`QPSolution`; ``status``
    1: no feasible ``u``, the fallback applied). Returns the first vehicle with a non-finite
    input (not solved, nor any after it), -1 if none.

    One loop with each vehicle's solution written in it: a call per vehicle with its rows
    as arguments cost more in reference counting than the solution itself."""
    A, B = qp.A, qp.B
    for i in range(A.shape[0]):
        ur, cu, cb, lo_u, hi_u = qp.u_ref[i], qp.c_u[i], qp.c_b[i], qp.u_min[i], qp.u_max[i]
        if not (math.isfinite(ur) and math.isfinite(cu) and math.isfinite(cb)):
            return i
        lo_r, hi_r, bad_row, ok = _interval(A, B, i, out.unfixable)
        if not ok:
            return i
        lo = lo_r if lo_r > lo_u else lo_u
        hi = hi_r if hi_r < hi_u else hi_u
        feasible = (lo <= hi + FEAS_TOL) and not bad_row
        mid = 0.5 * (lo + hi)  # an empty interval within the tolerance collapses to it
        lo = lo if lo < mid else mid
        hi = hi if hi > mid else mid
        u_pref = _clf_minimiser(ur, cu, cb, qp.p_s[i])
        u = u_pref if u_pref > lo else lo
        u = u if u < hi else hi
        if not feasible:
            u = _fallback(lo_r, hi_r, lo_u, hi_u, u_pref)
        sl, viol = _finish(A, B, i, u, lo_r, hi_r, cu, cb, out.active)
        out.u[i], out.s[i], out.violation[i] = u, sl, viol
        out.status[i] = 0 if feasible else 1
    return -1


# --- the PACBF QP: adaptive penalties on some rows (issue 17) -------------------------------

#: Rows with a barrier value within this of 0 (m) keep the constant gain: ``p`` can relax
#: them by nothing (``(p - p*) b``), and ``(A/b)^2`` would overflow the cost as b -> 0.
PACBF_MIN_B = 1e-6


@njit(cache=True)
def _adaptive_minimiser(u_ref, c_u, c_b, p_s, A, B, H, i, n_ad, w_p):
    """Unconstrained minimiser of ``1/2 (u - u_ref)^2 + 1/2 p_s max(0, c_u u - c_b)^2 +
    sum_j 1/2 w_p max(0, (A_j u - B_j)/|b_j|)^2`` over the adaptive rows ``j < n_ad`` with
    ``|b_j| = |H[i, j]| > PACBF_MIN_B`` (the targets ``p*`` do not enter). Its derivative
    ``g(u) = u - u_ref + sum_t w_t a_t max(0, a_t u - c_t)`` is continuous, piecewise
    linear and increasing (slope >= 1), so the root lies between the last breakpoint
    ``c_t/a_t`` with ``g <= 0`` and the first with ``g > 0``, where the set of active terms
    is fixed and ``g`` is linear."""
    lo_bp, hi_bp = -_INF, _INF
    for t in range(n_ad + 1):
        if t == 0:
            a, c = c_u, c_b
        else:
            j = t - 1
            h = abs(H[i, j])
            if not (h > PACBF_MIN_B and math.isfinite(B[i, j])):
                continue
            a, c = A[i, j] / h, B[i, j] / h
        if a == 0.0:
            continue
        z = c / a
        g = _adaptive_slope(z, u_ref, c_u, c_b, p_s, A, B, H, i, n_ad, w_p)
        if g <= 0.0:
            if z > lo_bp:
                lo_bp = z
        elif z < hi_bp:
            hi_bp = z
    if math.isfinite(lo_bp) and math.isfinite(hi_bp):
        tp = 0.5 * (lo_bp + hi_bp)
    elif math.isfinite(lo_bp):
        tp = lo_bp + 1.0
    elif math.isfinite(hi_bp):
        tp = hi_bp - 1.0
    else:
        tp = 0.0
    num, den = u_ref, 1.0
    if c_u * tp - c_b > 0.0:
        num += p_s * c_u * c_b
        den += p_s * c_u * c_u
    for j in range(n_ad):
        h = abs(H[i, j])
        if h > PACBF_MIN_B and math.isfinite(B[i, j]):
            a, c = A[i, j] / h, B[i, j] / h
            if a * tp - c > 0.0:
                num += w_p * a * c
                den += w_p * a * a
    return num / den


@njit(cache=True)
def _adaptive_slope(u, u_ref, c_u, c_b, p_s, A, B, H, i, n_ad, w_p):
    """The derivative ``g(u)`` of :func:`_adaptive_minimiser`'s cost."""
    g = u - u_ref
    sl = c_u * u - c_b
    if sl > 0.0:
        g += p_s * c_u * sl
    for j in range(n_ad):
        h = abs(H[i, j])
        if h > PACBF_MIN_B and math.isfinite(B[i, j]):
            r = (A[i, j] * u - B[i, j]) / h
            if r > 0.0:
                g += w_p * (A[i, j] / h) * r
    return g


@njit(cache=True)
def solve_adaptive(qp, ad, i, B_eff, active, unfixable):
    """Vehicle ``i``'s QP of the batch ``qp`` (:class:`QPBatch`) with parameter-adaptive
    CBFs (PACBF, book Sect. 6.2) on the rows ``j < n_ad`` of ``ad`` (:class:`Adaptive`,
    ``P = ad.p_star`` one gain per row), exactly.

    Those rows are relative-degree-one CBF conditions ``b' + p_j b >= 0`` written with the
    constant gain ``p* = P[j]`` (``<= p_max``): ``A_j u <= B_j``, ``B_j = L_f b + p* b``,
    ``b = H[i, j]``.
    With ``p_j in [0, p_max]`` a decision variable and the cost ``1/2 w_p (p_j - p*)^2``
    added to ``1/2 (u - u_ref)^2 + 1/2 p_s s^2``, the row reads ``A_j u <= B_j + (p_j - p*)
    b``; for ``b > 0`` and a given ``u`` the best ``p_j`` is ``max(p*, p* + (A_j u - B_j)/b)``
    capped at ``p_max``. Outside the safe set (``b < 0``, after the inter-sampling effect)
    a row is relaxed by a smaller ``p``: the best is ``min(p*, p* - (A_j u - B_j)/|b|)``,
    at least 0, where ``p = 0`` asks only that ``b`` grow no more negative (``b' >= 0``)
    and ``p*`` that it return at rate ``p* |b|``. Either way the cost is ``1/2 w_p ((A_j u -
    B_j)/|b|)^2`` once the row binds, so eliminating ``p_j`` (and ``s``) leaves a 1-D
    convex piecewise quadratic (:func:`_adaptive_minimiser`) on the interval of the hard
    rows: the other rows, the adaptive ones at their most relaxed penalty (``A_j u <= B_j +
    (p_max - p*) b`` for ``b > 0``, ``A_j u <= B_j + p* |b|`` for ``b < 0``) and the control
    bounds; its minimiser over the interval is the clip of the unconstrained one. Rows with
    ``|b| <= PACBF_MIN_B`` keep ``p = p*`` (``p`` relaxes them by nothing).

    Fills row ``i`` of ``B_eff`` with the rows at the applied penalties (the adaptive ones at
    ``p_j``), of ``active`` (against ``B_eff``) and of ``unfixable``. Returns ``(u, s, infeasible,
    violation, ok, p_top)``, ``p_top`` the largest applied excess over the target
    reported on row 0's scale, ``max_j (p_j - p*_j) + P[0]`` (``P[0]`` if none adapts
    upwards); infeasible QPs get :func:`fallback_control` of the rows at their most
    relaxed penalties.
    """
    A, B, P = qp.A, qp.B, ad.p_star
    u_ref, c_u, c_b, u_min, u_max = qp.u_ref[i], qp.c_u[i], qp.c_b[i], qp.u_min[i], qp.u_max[i]
    _relaxed_rows(B, ad, i, B_eff)
    if not (math.isfinite(u_ref) and math.isfinite(c_u) and math.isfinite(c_b)):
        return 0.0, 0.0, False, 0.0, False, P[0]
    lo_r, hi_r, bad_row, ok = _interval(A, B_eff, i, unfixable)
    if not ok:
        return 0.0, 0.0, False, 0.0, False, P[0]
    lo = lo_r if lo_r > u_min else u_min
    hi = hi_r if hi_r < u_max else u_max
    feasible = (lo <= hi + FEAS_TOL) and not bad_row
    mid = 0.5 * (lo + hi)
    lo = lo if lo < mid else mid
    hi = hi if hi > mid else mid
    u_pref = _adaptive_minimiser(u_ref, c_u, c_b, qp.p_s[i], A, B, ad.H, i, ad.n_ad, ad.w_p)
    u = u_pref if u_pref > lo else lo
    u = u if u < hi else hi
    if not feasible:
        u = _fallback(lo_r, hi_r, u_min, u_max, u_pref)
    sl, viol, p_top = _adaptive_finish(qp, ad, i, u, lo_r, hi_r, B_eff, active)
    return u, sl, not feasible, viol, True, p_top


@njit(cache=True)
def _relaxed_rows(B, ad, i, B_eff):
    """Row ``i`` of ``B_eff``: vehicle ``i``'s rows ``B`` with the adaptive ones of ``ad``
    (:class:`Adaptive`) at their most relaxed penalty (``p_max`` inside the safe set, 0
    outside)."""
    H, n_ad, P, p_max = ad.H, ad.n_ad, ad.p_star, ad.p_max
    for j in range(B.shape[1]):
        B_eff[i, j] = B[i, j]
        if j < n_ad and H[i, j] > PACBF_MIN_B:
            B_eff[i, j] = B[i, j] + (p_max - P[j]) * H[i, j]
        elif j < n_ad and H[i, j] < -PACBF_MIN_B:
            B_eff[i, j] = B[i, j] - P[j] * H[i, j]


@njit(cache=True)
def _adaptive_finish(qp, ad, i, u, lo_r, hi_r, B_eff, active):
    """The penalties ``p_j`` that vehicle ``i``'s control ``u`` needs (``max(p*, p* + (A_j u
    - B_j)/b)``, capped at ``p_max``, for ``b > 0``; ``min(p*, p* - (A_j u - B_j)/|b|)``, at
    least 0, for ``b < 0``), the rows at them in ``B_eff``, the active rows, slack and
    violation (of the rows at their most relaxed penalties: ``lo_r``, ``hi_r``). Returns
    ``(s, violation, p_top)``."""
    A, B, H, n_ad, P, p_max = qp.A, qp.B, ad.H, ad.n_ad, ad.p_star, ad.p_max
    p_top = P[0]
    for j in range(n_ad):
        h = abs(H[i, j])
        if h > PACBF_MIN_B and math.isfinite(B[i, j]):
            r = (A[i, j] * u - B[i, j]) / h
            r = r if r > 0.0 else 0.0
            if H[i, j] > 0.0:
                p = P[j] + r
                p = p if p < p_max else p_max
            else:
                p = P[j] - r
                p = p if p > 0.0 else 0.0
            B_eff[i, j] = B[i, j] + (p - P[j]) * H[i, j]
            if p - P[j] + P[0] > p_top:
                p_top = p - P[j] + P[0]
    sl, viol = _finish(A, B_eff, i, u, lo_r, hi_r, qp.c_u[i], qp.c_b[i], active)
    return sl, viol, p_top


@njit(cache=True)
def _exact(u_ref, A, B, c_u, c_b, p_s, u_min, u_max):
    """:func:`solve_exact` of a validated batch."""
    n, m = A.shape
    out = new_solution(n, m)
    solve_exact(QPBatch(A, B, u_ref, c_u, c_b, p_s, u_min, u_max), out)
    return out.u, out.s, out.status, out.active, out.unfixable, out.violation


@njit(cache=True)
def _exact_adaptive(u_ref, A, B, c_u, c_b, p_s, u_min, u_max, ad):
    """:func:`solve_adaptive` for every vehicle of a validated batch (``ad``:
    :class:`Adaptive`)."""
    n, m = A.shape
    qp = QPBatch(A, B, u_ref, c_u, c_b, p_s, u_min, u_max)
    out = new_solution(n, m)
    p_top = np.empty(n)
    B_eff = np.empty((n, m))
    for i in range(n):
        u, sl, bad, viol, _, pt = solve_adaptive(qp, ad, i, B_eff, out.active, out.unfixable)
        out.u[i], out.s[i], out.status[i], out.violation[i], p_top[i] = (u, sl, 1 if bad
                                                                         else 0, viol, pt)
    return out.u, out.s, out.status, out.active, out.unfixable, out.violation, p_top


@njit(cache=True)
def _complete_adaptive(u, status, u_ref, A, B, c_u, c_b, p_s, u_min, u_max, ad):
    """:func:`_complete` for adaptive rows (``ad``: :class:`Adaptive`): fallback on the rows
    at ``p_max``, then the penalties ``u`` needs (:func:`_adaptive_finish`)."""
    n, m = A.shape
    qp = QPBatch(A, B, u_ref, c_u, c_b, p_s, u_min, u_max)
    s_out, violation, p_top = np.empty(n), np.empty(n), np.empty(n)
    active = np.zeros((n, m), dtype=np.bool_)
    unfixable = np.zeros((n, m), dtype=np.bool_)
    B_eff = np.empty((n, m))
    for i in range(n):
        _relaxed_rows(B, ad, i, B_eff)
        lo, hi, _, _ = _interval(A, B_eff, i, unfixable)
        if status[i] != 0:
            u_pref = _adaptive_minimiser(u_ref[i], c_u[i], c_b[i], p_s[i], A, B, ad.H, i,
                                         ad.n_ad, ad.w_p)
            u[i] = _fallback(lo, hi, u_min[i], u_max[i], u_pref)
        s_out[i], violation[i], p_top[i] = _adaptive_finish(qp, ad, i, u[i], lo, hi, B_eff,
                                                            active)
    return s_out, active, unfixable, violation, p_top


@njit(cache=True)
def _complete(u, status, u_ref, A, B, c_u, c_b, p_s, u_min, u_max):
    """Fallback, slack, violation and active rows for controls found by another solver
    (``status`` != 0: no solution, the fallback replaces ``u`` in place)."""
    n, m = A.shape
    s_out, violation = np.empty(n), np.empty(n)
    active = np.zeros((n, m), dtype=np.bool_)
    unfixable = np.zeros((n, m), dtype=np.bool_)
    for i in range(n):
        lo, hi, _, _ = _interval(A, B, i, unfixable)
        if status[i] != 0:
            u[i] = _fallback(lo, hi, u_min[i], u_max[i],
                             _clf_minimiser(u_ref[i], c_u[i], c_b[i], p_s[i]))
        s_out[i], violation[i] = _finish(A, B, i, u[i], lo, hi, c_u[i], c_b[i], active)
    return s_out, active, unfixable, violation


@njit(cache=True)
def _fallback_batch(A, B, u_min, u_max, u_pref):
    n, m = A.shape
    out = np.empty(n)
    scratch = np.zeros((n, m), dtype=np.bool_)
    for i in range(n):
        lo, hi, _, _ = _interval(A, B, i, scratch)
        out[i] = _fallback(lo, hi, u_min[i], u_max[i], u_pref[i])
    return out


def fallback_control(
    A: ArrayLike, B: ArrayLike, u_min: ArrayLike, u_max: ArrayLike, u_pref: ArrayLike
) -> FloatArray:
    """The control applied when a QP is infeasible (documented fallback).

    The u in ``[u_min, u_max]`` minimising the largest normalised violation
    ``max_j (A_ij u - B_ij) / |A_ij|`` over rows with ``A_ij != 0``. That function is convex
    and piecewise linear: ``max(u - hi, lo - u)`` with ``hi`` the tightest upper and ``lo``
    the tightest lower row bound, so the answer is ``(lo + hi)/2`` clipped to the bounds;
    with only upper rows it is ``u_min`` (brake hardest), with only lower rows ``u_max``.
    Rows with ``A = 0`` cannot be influenced and are ignored: if the other rows leave a
    non-empty interval within the bounds (the QP failed only on such rows), the result is
    ``u_pref`` (the QP's unconstrained minimiser) clipped to that interval.
    """
    A = np.ascontiguousarray(np.atleast_2d(np.asarray(A, dtype=float)))
    B = np.ascontiguousarray(np.atleast_2d(np.asarray(B, dtype=float)))
    n = A.shape[0]
    u_min, u_max, u_pref = (np.ascontiguousarray(np.broadcast_to(
        np.asarray(z, dtype=float), (n,))) for z in (u_min, u_max, u_pref))
    return _fallback_batch(A, B, u_min, u_max, u_pref)


def solve_ocbf_batch(
    u_ref: ArrayLike,
    A: ArrayLike,
    B: ArrayLike,
    c_u: ArrayLike,
    c_b: ArrayLike,
    p_s: ArrayLike,
    u_min: ArrayLike,
    u_max: ArrayLike,
    method: str = "exact",
    adaptive: Adaptive | None = None,
) -> QPBatchResult:
    """Solve the OCBF QPs of ``n`` vehicles (module docstring) in one call.

    ``u_ref``, ``c_u``, ``c_b``: (n,); ``A``, ``B``: (n, m) CBF rows (``B = +inf`` pads);
    ``p_s``, ``u_min``, ``u_max``: scalars or (n,). ``method``: ``"exact"`` or ``"piqp"``.
    ``adaptive``: PACBF rows (:class:`Adaptive`, :func:`solve_adaptive`); piqp then solves
    for ``(u, s, p_1..p_n_ad)`` per vehicle.
    """
    u_ref, A, B, c_u, c_b, p_s, u_min, u_max = _prepare(u_ref, A, B, c_u, c_b, p_s, u_min, u_max)
    p_top = None
    if adaptive is not None:
        H = np.ascontiguousarray(np.asarray(adaptive.H, dtype=float).reshape(A.shape))
        # a fresh array: a read-only view (broadcast_to) would be a second kernel signature
        P = np.array(np.broadcast_to(np.asarray(adaptive.p_star, dtype=float), (A.shape[1],)))
        ad = Adaptive(H, int(adaptive.n_ad), P, float(adaptive.p_max), float(adaptive.w_p))
        if not (0 <= ad.n_ad <= A.shape[1] and np.all((P >= 0) & (P <= ad.p_max))
                and ad.w_p > 0):
            raise ValueError(f"bad adaptive settings {adaptive[1:]}")
    if method == "exact":
        if adaptive is None:
            u, s, status, active, unfixable, violation = _exact(u_ref, A, B, c_u, c_b, p_s,
                                                                u_min, u_max)
        else:
            u, s, status, active, unfixable, violation, p_top = _exact_adaptive(
                u_ref, A, B, c_u, c_b, p_s, u_min, u_max, ad)
    elif method == "piqp":
        n = u_ref.shape[0]
        u = np.zeros(n)
        status = np.zeros(n, dtype=np.int64)
        _piqp_recursive(np.arange(n), u_ref, A, B, c_u, c_b, p_s, u_min, u_max, u, status,
                        None if adaptive is None else ad)
        if adaptive is None:
            s, active, unfixable, violation = _complete(u, status, u_ref, A, B, c_u, c_b, p_s,
                                                        u_min, u_max)
        else:
            s, active, unfixable, violation, p_top = _complete_adaptive(
                u, status, u_ref, A, B, c_u, c_b, p_s, u_min, u_max, ad)
    else:
        raise ValueError(f"method must be 'exact' or 'piqp', got {method!r}")
    return QPBatchResult(
        u=u, s=s, status=status, active=active, unfixable=unfixable, violation=violation,
        p_top=p_top,
    )


def warm_up() -> None:
    """Load (or compile) the batch solver's kernels (:func:`solve_exact` loads with the
    controller's step kernel), the piqp path's too (``ocbf.qp_solver = "piqp"``)."""
    f, one = np.zeros(1), np.ones((1, 1))
    _exact(f, one, one, f, f, f + 1.0, f - 1.0, f + 1.0)
    ad = Adaptive(np.ones((1, 1)), 1, np.ones(1), 5.0, 1.0)
    _exact_adaptive(f, one, one, f, f, f + 1.0, f - 1.0, f + 1.0, ad)
    status = np.zeros(1, dtype=np.int64)
    _complete(f.copy(), status, f, one, one, f, f, f + 1.0, f - 1.0, f + 1.0)
    _complete_adaptive(f.copy(), status, f, one, one, f, f, f + 1.0, f - 1.0, f + 1.0, ad)


# --- piqp path ---------------------------------------------------------------------------


def _piqp_solve_block(
    u_ref: FloatArray,
    A: FloatArray,
    B: FloatArray,
    c_u: FloatArray,
    c_b: FloatArray,
    p_s: FloatArray,
    u_min: FloatArray,
    u_max: FloatArray,
    ad: Adaptive | None = None,
) -> tuple[int, FloatArray]:
    """One stacked piqp solve; variables ``z = [u_0, s_0, (p_0j), u_1, s_1, ...]``, the
    penalties ``p_j`` of the ``n_ad`` adaptive rows only with ``ad`` (:class:`Adaptive`,
    ``H`` sliced to the block): row ``A_j u - b_j p_j <= B_j - p* b_j``, cost
    ``1/2 w_p (p_j - p*)^2``, bounds ``[0, p_max]``; rows with ``|b| <= PACBF_MIN_B`` keep
    ``p*`` (their ``p_j`` column is left out of the row, so it settles at ``p*``)."""
    import piqp
    import scipy.sparse as sp  # the piqp path only: not every run's start-up

    n, m = A.shape
    n_ad = 0 if ad is None else ad.n_ad
    w = 2 + n_ad  # variables per vehicle
    nz = w * n
    base = w * np.arange(n)
    diag = np.ones((n, w))
    diag[:, 1] = p_s
    c = np.zeros((n, w))
    c[:, 0] = -u_ref
    x_l = np.full((n, w), -np.inf)
    x_u = np.full((n, w), np.inf)
    x_l[:, 0], x_u[:, 0] = u_min, u_max
    # CBF rows: keep real rows (finite B); zero rows with finite B stay in (piqp then
    # reports infeasibility for B < 0), padding rows (B = +inf) are dropped.
    keep = np.isfinite(B)
    veh, col = np.nonzero(keep)
    k = veh.shape[0]
    h_row = B[keep]
    r_extra = c_extra = v_extra = np.zeros(0)
    if ad is not None:
        H, _, p_star, p_max, w_p = ad
        diag[:, 2:] = w_p
        c[:, 2:] = -w_p * p_star[:n_ad]
        x_l[:, 2:], x_u[:, 2:] = 0.0, p_max
        hk = H[keep]
        on = (col < n_ad) & (np.abs(hk) > PACBF_MIN_B)
        r_extra = np.flatnonzero(on)
        c_extra = base[veh[on]] + 2 + col[on]
        v_extra = -hk[on]
        h_row = h_row - np.where(on, p_star[col] * hk, 0.0)
    P = sp.diags(diag.ravel(), format="csc")
    rows = np.concatenate([np.arange(k), k + np.arange(n), k + np.arange(n), r_extra])
    cols = np.concatenate([base[veh], base, base + 1, c_extra])
    vals = np.concatenate([A[keep], c_u, -np.ones(n), v_extra])
    G = sp.csc_matrix((vals, (rows, cols)), shape=(k + n, nz))
    h_u = np.concatenate([h_row, c_b])
    h_l = np.full(k + n, -np.inf)
    c, x_l, x_u = c.ravel(), x_l.ravel(), x_u.ravel()
    solver = piqp.SparseSolver()
    tight_piqp(solver)
    solver.setup(P, c, None, None, G, h_l, h_u, x_l, x_u)
    piqp_status = solver.solve()
    if piqp_status == piqp.PIQP_SOLVED:
        return QPStatus.SOLVED, np.asarray(solver.result.x, dtype=float)[0::w]
    if piqp_status == piqp.PIQP_PRIMAL_INFEASIBLE:
        return QPStatus.INFEASIBLE, np.zeros(n)
    # piqp 0.6.4 does not always certify infeasibility of these tiny QPs: on about 1 in 5
    # infeasible random instances it runs to max_iter with the primal residual stuck at
    # the size of the gap (about 1) while the dual objective diverges. A stuck primal
    # residual is the proximal method's sign of an empty feasible set, so count it as such.
    if piqp_status == piqp.PIQP_MAX_ITER_REACHED and solver.result.info.primal_res > PIQP_STUCK_RES:
        return QPStatus.INFEASIBLE, np.zeros(n)
    return QPStatus.SOLVER_ERROR, np.zeros(n)


def tight_piqp(solver) -> None:
    """The tolerances every piqp solve of the project uses (sparse or dense solver)."""
    st = solver.settings
    # piqp's default duality-gap tolerance left u about 1e-3 off. Purely absolute 1e-10
    # tolerances cannot be met when a large CLF slack makes the objective ~1e6 (max_iter
    # was hit), so a 1e-14 relative part is added; measured: u, s within 2e-8 of exact.
    st.eps_abs = 1e-10
    st.eps_rel = 1e-14
    st.eps_duality_gap_abs = 1e-10
    st.eps_duality_gap_rel = 1e-14


def _piqp_recursive(
    idx: IntArray,
    u_ref: FloatArray,
    A: FloatArray,
    B: FloatArray,
    c_u: FloatArray,
    c_b: FloatArray,
    p_s: FloatArray,
    u_min: FloatArray,
    u_max: FloatArray,
    u_out: FloatArray,
    status_out: IntArray,
    ad: Adaptive | None = None,
) -> None:
    """Solve the blocks ``idx`` together; split in halves until infeasible ones are isolated."""
    if idx.size == 0:
        return
    sub = None if ad is None else ad._replace(H=ad.H[idx])
    code, u = _piqp_solve_block(
        u_ref[idx], A[idx], B[idx], c_u[idx], c_b[idx], p_s[idx], u_min[idx], u_max[idx], sub
    )
    if code == QPStatus.SOLVED or idx.size == 1:
        u_out[idx] = u
        status_out[idx] = code
        return
    half = idx.size // 2
    for part in (idx[:half], idx[half:]):
        _piqp_recursive(part, u_ref, A, B, c_u, c_b, p_s, u_min, u_max, u_out, status_out, ad)
