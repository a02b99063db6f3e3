"""The per-vehicle OCBF QPs of one step, solved as one batch.

For vehicle ``i`` the decision variables are ``(u, s)`` and the QP is

    min  1/2 (u - u_ref[i])^2 + 1/2 p_s s^2
    s.t. A[i, j] u <= B[i, j]        j = 0..m-1 (CBF rows; padding rows: A = 0, B = +inf)
         c_u[i] u - s <= c_b[i]      (relaxed CLF row)
         u_min[i] <= u <= u_max[i]

Two solvers with one result type:

- ``method="exact"``: the u-rows reduce to an interval ``[lo, hi]``; the slack is eliminated
  (``s = max(0, c_u u - c_b)`` at the optimum), leaving a 1-D convex piecewise quadratic whose
  minimiser over the interval is a clip of its unconstrained minimiser. Fully vectorised.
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

import numpy as np
import scipy.sparse as sp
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
    "QPBatchResult",
    "QPStatus",
    "fallback_control",
    "solve_ocbf_batch",
]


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

    @property
    def fell_back(self) -> BoolArray:
        """Vehicles whose QP had no solution and got :func:`fallback_control`."""
        return self.status != QPStatus.SOLVED

    @property
    def n_infeasible(self) -> int:
        """Number of vehicles whose QP was not solved."""
        return int(np.count_nonzero(self.fell_back))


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
    A = np.asarray(A, dtype=float).reshape(n, -1)
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if A.shape != B.shape:
        raise ValueError(f"A and B must have the same shape, got {A.shape} and {B.shape}")

    def vec(z: ArrayLike) -> FloatArray:
        z = np.asarray(z, dtype=float)
        return np.full(n, float(z)) if z.ndim == 0 else z.reshape(n)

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


def _row_interval(
    A: FloatArray, B: FloatArray
) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray, BoolArray, BoolArray]:
    """Interval ``[lo, hi]`` of u allowed by the rows alone, the unfixable rows, and the
    per-row bound ``B/A`` with the masks of upper (``A > 0``) and lower (``A < 0``) rows."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = B / A
    upper, lower = A > 0, A < 0
    lo = np.max(np.where(lower, ratio, -np.inf), axis=1, initial=-np.inf)
    hi = np.min(np.where(upper, ratio, np.inf), axis=1, initial=np.inf)
    unfixable = (A == 0) & (B < -FEAS_TOL)
    return lo, hi, unfixable, ratio, upper, lower


def _clf_minimiser(
    u_ref: FloatArray, c_u: FloatArray, c_b: FloatArray, p_s: FloatArray
) -> FloatArray:
    """Unconstrained minimiser of 1/2 (u - u_ref)^2 + 1/2 p_s max(0, c_u u - c_b)^2."""
    u_pen = (u_ref + p_s * c_u * c_b) / (1.0 + p_s * c_u**2)
    return np.where(c_u * u_ref - c_b <= 0, u_ref, u_pen)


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
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.atleast_2d(np.asarray(B, dtype=float))
    n = A.shape[0]
    u_min = np.broadcast_to(np.asarray(u_min, dtype=float), (n,))
    u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (n,))
    u_pref = np.broadcast_to(np.asarray(u_pref, dtype=float), (n,))
    lo, hi = _row_interval(A, B)[:2]
    return _fallback(lo, hi, u_min, u_max, u_pref)


def _fallback(
    lo: FloatArray, hi: FloatArray, u_min: FloatArray, u_max: FloatArray, u_pref: FloatArray
) -> FloatArray:
    has_lo, has_hi = np.isfinite(lo), np.isfinite(hi)
    with np.errstate(invalid="ignore"):
        mid = 0.5 * (lo + hi)
    u = np.where(has_lo & has_hi, mid, np.where(has_hi, u_min, np.where(has_lo, u_max, u_pref)))
    u = np.clip(u, u_min, u_max)
    lo_b, hi_b = np.maximum(lo, u_min), np.minimum(hi, u_max)
    fixable = lo_b <= hi_b
    return np.where(fixable, np.clip(u_pref, lo_b, np.maximum(lo_b, hi_b)), u)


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
) -> QPBatchResult:
    """Solve the OCBF QPs of ``n`` vehicles (module docstring) in one call.

    ``u_ref``, ``c_u``, ``c_b``: (n,); ``A``, ``B``: (n, m) CBF rows (``B = +inf`` pads);
    ``p_s``, ``u_min``, ``u_max``: scalars or (n,). ``method``: ``"exact"`` or ``"piqp"``.
    """
    if method == "exact" and _is_hot_loop_call(u_ref, A, B, c_u, c_b, p_s, u_min, u_max):
        return _solve_exact_lean(u_ref, A, B, c_u, c_b, float(p_s), float(u_min),
                                 float(u_max))
    u_ref, A, B, c_u, c_b, p_s, u_min, u_max = _prepare(u_ref, A, B, c_u, c_b, p_s, u_min, u_max)
    n = u_ref.shape[0]
    lo_r, hi_r, unfixable, ratio, upper, lower = _row_interval(A, B)
    if method == "exact":
        lo = np.maximum(lo_r, u_min)
        hi = np.minimum(hi_r, u_max)
        feasible = (lo <= hi + FEAS_TOL) & ~np.any(unfixable, axis=1)
        # Within the tolerance an empty interval collapses to its midpoint.
        lo, hi = np.minimum(lo, 0.5 * (lo + hi)), np.maximum(hi, 0.5 * (lo + hi))
        u = np.clip(_clf_minimiser(u_ref, c_u, c_b, p_s), lo, hi)
        status = np.where(feasible, QPStatus.SOLVED, QPStatus.INFEASIBLE).astype(np.int64)
    elif method == "piqp":
        u = np.zeros(n)
        status = np.zeros(n, dtype=np.int64)
        _piqp_recursive(np.arange(n), u_ref, A, B, c_u, c_b, p_s, u_min, u_max, u, status)
    else:
        raise ValueError(f"method must be 'exact' or 'piqp', got {method!r}")
    bad = status != QPStatus.SOLVED
    if np.any(bad):
        u_pref = _clf_minimiser(u_ref, c_u, c_b, p_s)
        u = np.where(bad, _fallback(lo_r, hi_r, u_min, u_max, u_pref), u)
    s = np.maximum(0.0, c_u * u - c_b)
    # normalised violation (A u - B)/|A| is u - B/A for upper rows and B/A - u for lower ones
    violation = np.maximum(u - hi_r, lo_r - u)
    uc = u[:, None]
    active = (upper & (ratio - uc <= ACTIVE_TOL)) | (lower & (uc - ratio <= ACTIVE_TOL))
    return QPBatchResult(
        u=u, s=s, status=status, active=active, unfixable=unfixable, violation=violation
    )


# --- exact path of the hot loop ---------------------------------------------------------


def _is_hot_loop_call(u_ref, A, B, c_u, c_b, p_s, u_min, u_max) -> bool:
    """The controller's call: float64 arrays of matching shapes and scalar parameters."""
    f8 = np.float64
    if not (isinstance(A, np.ndarray) and isinstance(B, np.ndarray) and A.ndim == 2
            and A.dtype == f8 and B.dtype == f8 and A.shape == B.shape and A.shape[1] > 0):
        return False
    n = A.shape[0]
    for z in (u_ref, c_u, c_b):
        if not (isinstance(z, np.ndarray) and z.dtype == f8 and z.shape == (n,)):
            return False
    return all(isinstance(z, float | int) and not isinstance(z, bool)
               for z in (p_s, u_min, u_max))


def _solve_exact_lean(u_ref: FloatArray, A: FloatArray, B: FloatArray, c_u: FloatArray,
                      c_b: FloatArray, p_s: float, u_min: float, u_max: float) -> QPBatchResult:
    """``method="exact"`` with scalar ``p_s``, ``u_min``, ``u_max``: one compiled loop.

    The same elementwise operations in the same order as the general path, so the results
    are bit-identical (:func:`ocbf_traffic.kernel.exact_qp`); the general path's fixed cost
    (about 100 numpy calls) dominated the QP time of the hot loop.
    """
    from ocbf_traffic.kernel import exact_qp

    if not p_s > 0:
        raise ValueError(f"p_s must be > 0, got {p_s!r}")
    if u_min > u_max:
        raise ValueError(f"u_min > u_max for vehicle 0: {u_min} > {u_max}")
    u, s, status, active, unfixable, violation, ok = exact_qp(
        u_ref, A, B, c_u, c_b, float(p_s), float(u_min), float(u_max))
    if not (ok and math.isfinite(p_s + u_min + u_max)):
        _prepare(u_ref, A, B, c_u, c_b, p_s, u_min, u_max)  # raises, naming the culprit
        raise ValueError("B must not be NaN or -inf (use +inf for padding rows)")
    return QPBatchResult(
        u=u, s=s, status=status, active=active, unfixable=unfixable, violation=violation
    )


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
) -> tuple[int, FloatArray]:
    """One stacked piqp solve; variables ``z = [u_0, s_0, u_1, s_1, ...]``."""
    import piqp

    n, m = A.shape
    nz = 2 * n
    P = sp.diags(np.column_stack([np.ones(n), p_s]).ravel(), format="csc")
    c = np.column_stack([-u_ref, np.zeros(n)]).ravel()
    # CBF rows: keep real rows (finite B); zero rows with finite B stay in (piqp then
    # reports infeasibility for B < 0), padding rows (B = +inf) are dropped.
    keep = np.isfinite(B)
    veh, _ = np.nonzero(keep)
    k = veh.shape[0]
    rows = np.concatenate([np.arange(k), k + np.arange(n), k + np.arange(n)])
    cols = np.concatenate([2 * veh, 2 * np.arange(n), 2 * np.arange(n) + 1])
    vals = np.concatenate([A[keep], c_u, -np.ones(n)])
    G = sp.csc_matrix((vals, (rows, cols)), shape=(k + n, nz))
    h_u = np.concatenate([B[keep], c_b])
    h_l = np.full(k + n, -np.inf)
    x_l = np.column_stack([u_min, np.full(n, -np.inf)]).ravel()
    x_u = np.column_stack([u_max, np.full(n, np.inf)]).ravel()
    solver = piqp.SparseSolver()
    st = solver.settings
    # piqp's default duality-gap tolerance left u about 1e-3 off. Purely absolute 1e-10
    # tolerances cannot be met when a large CLF slack makes the objective ~1e6 (max_iter
    # was hit), so a 1e-14 relative part is added; measured: u, s within 2e-8 of exact.
    st.eps_abs = 1e-10
    st.eps_rel = 1e-14
    st.eps_duality_gap_abs = 1e-10
    st.eps_duality_gap_rel = 1e-14
    solver.setup(P, c, None, None, G, h_l, h_u, x_l, x_u)
    piqp_status = solver.solve()
    if piqp_status == piqp.PIQP_SOLVED:
        return QPStatus.SOLVED, np.asarray(solver.result.x, dtype=float)[0::2]
    if piqp_status == piqp.PIQP_PRIMAL_INFEASIBLE:
        return QPStatus.INFEASIBLE, np.zeros(n)
    # piqp 0.6.4 does not always certify infeasibility of these tiny QPs: on about 1 in 5
    # infeasible random instances it runs to max_iter with the primal residual stuck at
    # the size of the gap (about 1) while the dual objective diverges. A stuck primal
    # residual is the proximal method's sign of an empty feasible set, so count it as such.
    if piqp_status == piqp.PIQP_MAX_ITER_REACHED and solver.result.info.primal_res > PIQP_STUCK_RES:
        return QPStatus.INFEASIBLE, np.zeros(n)
    return QPStatus.SOLVER_ERROR, np.zeros(n)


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
) -> None:
    """Solve the blocks ``idx`` together; split in halves until infeasible ones are isolated."""
    if idx.size == 0:
        return
    code, u = _piqp_solve_block(
        u_ref[idx], A[idx], B[idx], c_u[idx], c_b[idx], p_s[idx], u_min[idx], u_max[idx]
    )
    if code == QPStatus.SOLVED or idx.size == 1:
        u_out[idx] = u
        status_out[idx] = code
        return
    half = idx.size // 2
    for part in (idx[:half], idx[half:]):
        _piqp_recursive(part, u_ref, A, B, c_u, c_b, p_s, u_min, u_max, u_out, status_out)
