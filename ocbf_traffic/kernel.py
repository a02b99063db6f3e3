"""Compiled kernels of the hot loop (numba): the OCBF QP rows and the batched exact QP.

A numpy call costs about 1 µs whatever its size, and one OCBF step made about 150 of them
for the rows and the QP of a few dozen CAVs. These kernels do the same elementwise
arithmetic, in the same order, in one compiled loop each, so they return the same bits as
the numpy formulation they replace: :mod:`ocbf_traffic.barriers` (the rows as the math
reads) and :func:`ocbf_traffic.qp.solve_ocbf_batch` (``method="general"`` path). The tests
check both equalities on random and on recorded inputs.

Compiled code is cached next to this file (``cache=True``), so only the first process after
an install pays the compilation (a few seconds).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Same tolerances as :mod:`ocbf_traffic.qp` (kept in one place there; imported values).
from ocbf_traffic.qp import ACTIVE_TOL, FEAS_TOL

_INF = math.inf


@njit(cache=True)
def _lateral(d_i, d_j, x_i, L, v_i, v_j, sigma, phi, delta, k, scale_delta):
    """(a, b, h, D) of :func:`ocbf_traffic.barriers.lateral_row` for one row."""
    Phi = phi * x_i / L
    delta_term = delta * x_i / L if scale_delta else delta
    h = d_i - d_j - Phi * v_i - delta_term + sigma * (1.0 - x_i / L)
    dv = delta * v_i if scale_delta else 0.0 * v_i
    D = v_j - v_i - (phi * (v_i * v_i) + dv + sigma * v_i) / L
    return Phi + 0.0 * h, D + k * h, h, D


#: Layout of the parameter vector of :func:`ocbf_rows` (one array: numba's dispatcher
#: costs about 0.5 µs per argument).
ROW_PARAMS = ("phi", "delta", "k", "k_speed", "k_feas", "scale_delta", "feasibility",
              "u_brake", "phi_s", "comfort_decel", "v_max", "v_min", "m_lat")
_NR = len(ROW_PARAMS)  # a global int is a compile-time constant for numba


@njit(cache=True)
def ocbf_rows(x_all, v_all, a_all, path_all, cav, leader, gap,
              rows_veh, rows_slot, rows_d, rows_L, ri, pj, sig,
              seg_s, seg_e, seg_v, params):
    """The OCBF rows of the CAVs ``cav`` as the controller's ``(A, B)`` block, plus margins.

    ``*_all``: the step arrays (measured x, v, a; path codes); ``cav``: positions of the
    CAVs in them; ``leader``/``gap``: per CAV its leader's position (-1: none) and gap.
    ``rows_*``: the (vehicle, CP) rows; ``ri``/``pj``: the active lateral rows and their
    predecessors' rows, ``sig`` their entry relaxation. ``seg_*``: speed-limit segments per
    path; ``params``: :data:`ROW_PARAMS`. Columns: rear-end | lateral slots | feasibility
    slots | speed max, speed min, comfort, stopping. Returns ``(A, B, re_h, lat_h, v_lim)``:
    the rear-end margin (NaN without leader), the smallest plain lateral margin (inf
    without rows) and the lane's speed limit.
    """
    phi, delta, k, k_speed, k_feas = params[0], params[1], params[2], params[3], params[4]
    scale_delta, feasibility = params[5] != 0.0, params[6] != 0.0
    u_brake, phi_s, comfort_decel = params[7], params[8], params[9]
    v_max, v_min, m_lat = params[10], params[11], int(params[12])
    n = cav.shape[0]
    c0 = 1 + 2 * m_lat
    A = np.zeros((n, c0 + 4))
    B = np.full((n, c0 + 4), _INF)
    re_h = np.full(n, np.nan)
    lat_h = np.full(n, _INF)
    v_lim_out = np.empty(n)
    ub = abs(u_brake)
    n_seg = seg_s.shape[1]
    pos_of = np.full(x_all.shape[0], -1, dtype=np.int64)
    for i in range(n):
        pos_of[cav[i]] = i
        vi = v_all[cav[i]]
        li = leader[i]
        if li >= 0:
            # rear_end_row and stopping_row
            b_re = gap[i] - phi * vi - delta
            vl = v_all[li]
            A[i, 0] = phi
            B[i, 0] = vl - vi + k * b_re
            re_h[i] = b_re
            h = gap[i] - delta - phi_s * vi - (vi * vi - vl * vl) / (2.0 * ub)
            A[i, c0 + 3] = phi_s + vi / ub
            B[i, c0 + 3] = vl - vi + vl * a_all[li] / ub + k * h
        # Speed limit of the current segment (the smallest that applies), v_max elsewhere.
        p = path_all[cav[i]]
        xi = x_all[cav[i]]
        v_lim = _INF
        for j in range(n_seg):
            if seg_s[p, j] <= xi + 1e-9 and xi < seg_e[p, j] and seg_v[p, j] < v_lim:
                v_lim = seg_v[p, j]
        if not math.isfinite(v_lim):
            v_lim = v_max
        v_lim_out[i] = v_lim
        A[i, c0] = 1.0
        B[i, c0] = k_speed * (v_lim - vi)
        A[i, c0 + 1] = -1.0
        B[i, c0 + 1] = k_speed * (vi - v_min)
        # Comfort row for the most binding slower segment ahead (first minimum).
        best = _INF
        jb = -1
        for j in range(n_seg):
            if seg_s[p, j] > xi and seg_v[p, j] < v_lim:
                hj = seg_v[p, j] * seg_v[p, j] - vi * vi + 2 * comfort_decel * (seg_s[p, j] - xi)
                if hj < best:
                    best = hj
                    jb = j
        if jb >= 0 and math.isfinite(best):
            vc = seg_v[p, jb]
            d = seg_s[p, jb] - xi
            h = vc * vc - vi * vi + 2.0 * comfort_decel * d
            rhs = (-2.0 * comfort_decel * vi if d > 0 else 0.0) + k_speed * h
            A[i, c0 + 2] = 2.0 * vi + 0.0 * h
            B[i, c0 + 2] = rhs
    dl = delta if scale_delta else 0.0
    for r in range(ri.shape[0]):
        rr, rj = ri[r], pj[r]
        i, col = pos_of[rows_veh[rr]], 1 + rows_slot[rr]
        x_i, L, v_i = x_all[rows_veh[rr]], rows_L[rr], v_all[rows_veh[rr]]
        sg = sig[r]
        a, b, h, D = _lateral(rows_d[rr], rows_d[rj], x_i, L, v_i, v_all[rows_veh[rj]], sg,
                              phi, delta, k, scale_delta)
        A[i, col] = a
        B[i, col] = b
        plain = h - sg * (1.0 - L ** -1 * x_i)  # the margin without relaxation
        if plain < lat_h[i]:
            lat_h[i] = plain
        if feasibility:
            c = 1.0 + (2.0 * phi * v_i + dl + sg) / L + k * phi * x_i / L
            A[i, col + m_lat] = c
            B[i, col + m_lat] = a_all[rows_veh[rj]] + k * D + k_feas * b
    return A, B, re_h, lat_h, v_lim_out


@njit(cache=True)
def _qp_one(A_i, B_i, u_ref, c_u, c_b, p_s, u_min, u_max, active, unfixable):
    """One vehicle's OCBF QP (the exact solution: the CBF rows bound ``u`` to an interval,
    the CLF penalty is a one-sided quadratic). Fills the row masks ``active`` and
    ``unfixable``; returns ``(u, s, infeasible, violation, ok)``."""
    lo_r, hi_r = -_INF, _INF
    bad_row = False
    if not (math.isfinite(u_ref) and math.isfinite(c_u) and math.isfinite(c_b)):
        return 0.0, 0.0, False, 0.0, False
    for j in range(A_i.shape[0]):
        a, b = A_i[j], B_i[j]
        if not math.isfinite(a) or math.isnan(b) or b == -_INF:
            return 0.0, 0.0, False, 0.0, False
        if a > 0:
            r = b / a
            if r < hi_r:
                hi_r = r
        elif a < 0:
            r = b / a
            if r > lo_r:
                lo_r = r
        elif b < -FEAS_TOL:
            unfixable[j] = True
            bad_row = True
    lo = lo_r if lo_r > u_min else u_min
    hi = hi_r if hi_r < u_max else u_max
    feasible = (lo <= hi + FEAS_TOL) and not bad_row
    mid = 0.5 * (lo + hi)  # an empty interval within the tolerance collapses to it
    lo = lo if lo < mid else mid
    hi = hi if hi > mid else mid
    u_pen = (u_ref + p_s * c_u * c_b) / (1.0 + p_s * (c_u * c_u))
    u_pref = u_ref if c_u * u_ref - c_b <= 0 else u_pen
    u = u_pref if u_pref > lo else lo
    u = u if u < hi else hi
    if not feasible:
        u = _fallback(lo_r, hi_r, u_min, u_max, u_pref)
    sl = c_u * u - c_b
    viol_hi, viol_lo = u - hi_r, lo_r - u
    for j in range(A_i.shape[0]):
        a = A_i[j]
        if a > 0:
            active[j] = B_i[j] / a - u <= ACTIVE_TOL
        elif a < 0:
            active[j] = u - B_i[j] / a <= ACTIVE_TOL
    return (u, sl if sl > 0.0 else 0.0, not feasible,
            viol_hi if viol_hi > viol_lo else viol_lo, True)


@njit(cache=True)
def exact_qp(u_ref, A, B, c_u, c_b, p_s, u_min, u_max):
    """:func:`ocbf_traffic.qp.solve_ocbf_batch` (``method="exact"``) with scalar ``p_s``,
    ``u_min``, ``u_max``, one vehicle per loop iteration.

    Returns ``(u, s, status, active, unfixable, violation, ok)``; ``ok`` is False when an
    input is NaN or infinite where it must not be (the caller then raises the numpy path's
    error).
    """
    n, m = A.shape
    u_out = np.empty(n)
    s_out = np.empty(n)
    status = np.zeros(n, dtype=np.int64)
    active = np.zeros((n, m), dtype=np.bool_)
    unfixable = np.zeros((n, m), dtype=np.bool_)
    violation = np.empty(n)
    for i in range(n):
        u, sl, bad, viol, ok = _qp_one(A[i], B[i], u_ref[i], c_u[i], c_b[i], p_s, u_min,
                                       u_max, active[i], unfixable[i])
        if not ok:
            return u_out, s_out, status, active, unfixable, violation, False
        u_out[i], s_out[i], status[i], violation[i] = u, sl, 1 if bad else 0, viol
    return u_out, s_out, status, active, unfixable, violation, True


#: Layout of the parameter vector of :func:`ocbf_step` after :data:`ROW_PARAMS`.
QP_PARAMS = ("epsilon", "p_s", "u_min", "u_max")
#: Row groups of :func:`ocbf_step`'s ``groups`` output and ``weights`` input, in order.
GROUPS = ("rear_end", "lateral", "lateral_feasibility", "speed_max", "speed_min", "comfort",
          "stopping")


@njit(cache=True)
def ocbf_step(x_all, v_all, a_all, path_all, cav, leader, gap,
              rows_veh, rows_slot, rows_d, rows_L, ri, pj, sig,
              seg_s, seg_e, seg_v, params, u_ref, v_ref, weights):
    """Rows (:func:`ocbf_rows`), CLF row and QP of every CAV in one call.

    ``params``: :data:`ROW_PARAMS` then :data:`QP_PARAMS`; ``weights``: the active-constraint
    bit of each of :data:`GROUPS`, then those of ``u_min`` and ``u_max``. Returns ``(u, s,
    status, bits, re_h, lat_h, v_lim, groups, ok)``: ``groups[i, g]`` is True where a row of
    group ``g`` is active (or unfixable) at vehicle ``i``'s solution.
    """
    A, B, re_h, lat_h, v_lim = ocbf_rows(x_all, v_all, a_all, path_all, cav, leader, gap,
                                         rows_veh, rows_slot, rows_d, rows_L, ri, pj, sig,
                                         seg_s, seg_e, seg_v, params)
    nr = _NR
    eps, p_s, u_min, u_max = params[nr], params[nr + 1], params[nr + 2], params[nr + 3]
    m_lat = int(params[12])
    c0 = 1 + 2 * m_lat
    n, m = A.shape
    u_out, s_out = np.empty(n), np.empty(n)
    status = np.zeros(n, dtype=np.int64)
    bits = np.zeros(n, dtype=np.int64)
    groups = np.zeros((n, 7), dtype=np.bool_)
    active = np.zeros(m, dtype=np.bool_)
    unfix = np.zeros(m, dtype=np.bool_)
    for i in range(n):
        # clf_row: V = (v - v*)^2, row 2 (v - v*) u - s <= 2 (v - v*) u* - eps V
        e = v_all[cav[i]] - v_ref[i]
        V = e * e
        lfv = -2.0 * e * u_ref[i]
        c_u = 2.0 * e + 0.0 * V
        c_b = -lfv - eps * V
        active[:] = False
        unfix[:] = False
        u, sl, bad, viol, ok = _qp_one(A[i], B[i], u_ref[i], c_u, c_b, p_s, u_min, u_max,
                                       active, unfix)
        if not ok:
            return u_out, s_out, status, bits, re_h, lat_h, v_lim, groups, False
        u_out[i], s_out[i], status[i] = u, sl, 1 if bad else 0
        for j in range(m):
            if active[j] or unfix[j]:
                g = (0 if j == 0 else 1 if j <= m_lat else 2 if j < c0 else 3 + (j - c0))
                groups[i, g] = True
        b = 0
        for g in range(7):
            if groups[i, g]:
                b += weights[g]
        if u <= u_min + 1e-9:
            b += weights[7]
        if u >= u_max - 1e-9:
            b += weights[8]
        bits[i] = b
    return u_out, s_out, status, bits, re_h, lat_h, v_lim, groups, True


@njit(cache=True)
def _fallback(lo, hi, u_min, u_max, u_pref):
    """:func:`ocbf_traffic.qp.fallback_control` for one vehicle (row interval given)."""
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


def warm_up() -> None:
    """Load (or compile) the kernels now, with the hot loop's argument types, so the first
    simulation step does not pay for it (about 0.3 s from the cache, some seconds to
    compile after an install or an edit of this file). The runner calls it before the step
    loop of either arm, so neither arm's loop time includes it."""
    f, i = np.zeros(1), np.zeros(1, dtype=np.int64)
    none = np.full(1, -1, dtype=np.int64)
    seg = np.full((1, 1), _INF)
    params = np.zeros(len(ROW_PARAMS) + len(QP_PARAMS))
    params[7] = -1.0  # u_brake
    params[_NR:] = (1.0, 1.0, -1.0, 1.0)
    ocbf_step(f, f, f, i, i, none, f, i, i, f, f, i[:0], i[:0], f[:0], seg, seg, seg, params,
              f, f, np.zeros(9, dtype=np.int64))
    exact_qp(f, np.ones((1, 1)), np.ones((1, 1)), f, f, 1.0, -1.0, 1.0)
    t = np.array([1.0])
    plan(t, t, 1.0)
    reference(1.0, i, t, t, t, t, t, t, t)
    nan3 = np.full((1, 1, 1), np.nan)
    leaders(np.zeros((1, 1, 1), dtype=np.int64), np.array([0.0, _INF]), f.reshape(1, 1),
            i.reshape(1, 1), nan3, nan3, nan3, 7.0, i, i, f, f, i)
    predecessors(i, i, f)
    fifo_predecessors(i, i, i, f, i, f, np.zeros(1, dtype=np.bool_), 1.0)
    one = np.ones(1, dtype=np.int64)
    cp_rows(one, i.reshape(1, 1), f.reshape(1, 1), i.reshape(1, 1), i, f, i)
    cz_transitions(0.0, f, i, i, f, np.zeros(1, dtype=np.int8), f.copy())
    lateral_pairs(1, i, i, i, f, i, i, f.reshape(1, 1), i.reshape(1, 1))
    relax_pairs(i[:0], i[:0], f[:0], np.zeros(0, dtype=np.bool_), i, i, f, t, f, f, f, i,
                f.reshape(1, 1).copy(), i.reshape(1, 1).copy(), f.copy(),
                np.zeros(len(RELAX_PARAMS)))
    nearest_ahead(0, f.reshape(1, 1), f.reshape(1, 1, 1), i, i, f)
    admission(i, none, i, i, f.reshape(1, 1), f.reshape(1, 1, 1), i, i, f, f, f, 1.0, 1.0, 1.0,
              -1.0)
    ref = [np.ones(1) for _ in range(9)]
    track(1.0, i, f, f, t, 1.0, 1.0, *ref, i.copy())
    step_columns(1, i, f, f, f, f, f, f, f, f, f, i, i)


# --- the coordinator's kernels --------------------------------------------------------------


@njit(cache=True)
def _root_s(kappa, s):
    """Safeguarded Newton for the root in (0, 1] of ``2 kappa s^4 - 3 s^2 + 12 s - 9``
    (:func:`ocbf_traffic.optimal._solve_s_numpy`, one element)."""
    lo, hi = 0.0, 1.0
    for _ in range(100):
        s2 = s * s
        g = ((2.0 * kappa * s2 - 3.0) * s + 12.0) * s - 9.0
        if g == 0:
            break
        dg = (8.0 * kappa * s2 - 6.0) * s + 12.0
        step = g / dg
        if step <= 1e-15 * s and -step <= 1e-15 * s:
            s = s - step
            break
        if g < 0:
            lo = s
        else:
            hi = s
        s_new = s - step
        s = 0.5 * (lo + hi) if (s_new <= lo or s_new >= hi) else s_new
    return s


@njit(cache=True)
def plan(L, v0, beta):
    """:func:`ocbf_traffic.optimal.unconstrained` for 1-D ``L``, ``v0`` and a scalar ``beta``.

    Returns ``(a, b, tf, v_final, cost, ok)``; ``ok`` is False for input the numpy function
    rejects (the caller then calls it for the error message).
    """
    n = L.shape[0]
    a_o, b_o, tf_o, vf_o, cost_o = (np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                                    np.empty(n))
    if not (math.isfinite(beta) and beta >= 0.0):
        return a_o, b_o, tf_o, vf_o, cost_o, False
    for i in range(n):
        d, v = L[i], v0[i]
        if not (math.isfinite(d) and d > 0.0 and math.isfinite(v) and v >= 0.0):
            return a_o, b_o, tf_o, vf_o, cost_o, False
        if v == 0.0 and beta == 0.0:
            return a_o, b_o, tf_o, vf_o, cost_o, False
        kappa = beta * (d * d) / v ** 4.0 if v > 0 else _INF
        scaled = kappa <= 1e12
        kk = kappa if scaled else 0.0
        start = (4.5 / kk) ** 0.25 if kk > 0 else _INF
        s = _root_s(kk, min(1.0 - min(kk, 1.0) / 3.0, start))
        if scaled:
            t = s * d / v
        else:
            t = (9.0 * (d * d) / (2.0 * beta)) ** 0.25
        for _ in range(6):
            f = ((2.0 * beta * (t * t) - 3.0 * (v * v)) * t + 12.0 * v * d) * t - 9.0 * (d * d)
            df = (8.0 * beta * (t * t) - 6.0 * (v * v)) * t + 12.0 * v * d
            t = t - (f / df if df > 0 else 0.0)
        vf = 0.5 * (v + math.sqrt(v * v + 2.0 * beta * (t * t)))
        a_o[i] = -beta / vf
        b_o[i] = beta * t / vf
        tf_o[i] = t
        vf_o[i] = vf
        cost_o[i] = beta * t + (beta * beta) * t ** 3.0 / (6.0 * (vf * vf))
    return a_o, b_o, tf_o, vf_o, cost_o, True


@njit(cache=True)
def reference(t, vi, t0, tf, a, b, v0, vf, x0):
    """(u*, v*, x*) at time ``t`` of the references of demand indices ``vi``
    (:meth:`ocbf_traffic.coordinator.Coordinator.reference`)."""
    n = vi.shape[0]
    u_o, v_o, x_o = np.empty(n), np.empty(n), np.empty(n)
    for r in range(n):
        i = vi[r]
        tau = t - t0[i]
        tc = min(tau, tf[i])
        ai, bi, v0i = a[i], b[i], v0[i]
        u_o[r] = ai * tc + bi if tau <= tf[i] else 0.0
        v_o[r] = v0i + bi * tc + 0.5 * ai * (tc * tc)
        x_o[r] = x0[i] + (v0i * tc + 0.5 * bi * (tc * tc) + ai * tc ** 3.0 / 6.0
                          + vf[i] * (tau - tc))
    return u_o, v_o, x_o


# --- who follows whom (ocbf_traffic.traffic) -------------------------------------------------


@njit(cache=True)
def leaders(combo_id, combo_start, offsets, path_lanes, div_start, div_end_p, div_end_q,
            clear, path, lane, lane_pos, x, followers):
    """:func:`ocbf_traffic.traffic.rear_end_leaders`.

    The vehicles are bucketed by lane and sorted by lane position once; a follower of path
    ``p`` looks along ``p``'s lanes (``path_lanes``) for the nearest vehicle strictly ahead
    (1 µm slack) on a stretch it has reached (combo start ``<= x``). On equal positions the
    earlier stretch, then the lower vehicle index wins, as in the reference loop. A vehicle
    that has just left a shared stretch at a split (``div_*``: start, split on p, split on
    its own path q) is a candidate too while its front is at most ``clear`` past the split,
    at ``x_q + (split_p - split_q)``; it is taken only if strictly nearer (lowest index on
    ties among such).
    """
    n, nv, n_l = followers.shape[0], path.shape[0], offsets.shape[1]
    leader = np.full(n, -1, dtype=np.int64)
    gap = np.full(n, np.nan)
    # Vehicles without a finite lane position (off their path: x is NaN) are never
    # candidates; leaving them out also keeps each bucket sorted for the binary search.
    start = np.zeros(n_l + 1, dtype=np.int64)
    for j in range(nv):
        if math.isfinite(lane_pos[j]):
            start[lane[j] + 1] += 1
    for ln in range(n_l):
        start[ln + 1] += start[ln]
    fill = start[:-1].copy()
    order = np.empty(nv, dtype=np.int64)
    for j in np.argsort(lane_pos, kind="mergesort"):
        if math.isfinite(lane_pos[j]):
            order[fill[lane[j]]] = j
            fill[lane[j]] += 1
    n_paths, n_k = div_start.shape[0], div_start.shape[2]
    d_seen = np.zeros(n_paths, dtype=np.bool_)
    d_count = np.zeros(n_paths, dtype=np.int64)
    d_on = np.empty((n_paths, nv * n_k))
    d_g = np.empty((n_paths, nv * n_k))
    d_j = np.empty((n_paths, nv * n_k), dtype=np.int64)
    for r in range(n):
        f = followers[r]
        p, xf = path[f], x[f]
        if not math.isfinite(lane_pos[f]):  # off its path's lanes: no rear-end leader
            continue
        if not d_seen[p]:  # vehicles just past a split of a stretch shared with p
            d_seen[p] = True
            splits = False
            for q in range(n_paths):
                for k in range(n_k):
                    splits = splits or math.isfinite(div_end_q[p, q, k])
            for j in range(nv if splits else 0):
                q = path[j]
                if q == p or not math.isfinite(x[j]) or math.isfinite(offsets[p, lane[j]]):
                    continue
                for k in range(n_k):
                    e_q = div_end_q[p, q, k]
                    if e_q < x[j] and x[j] <= e_q + clear:
                        c = d_count[p]
                        d_on[p, c] = x[j] + (div_end_p[p, q, k] - e_q)
                        d_g[p, c] = div_start[p, q, k]
                        d_j[p, c] = j
                        d_count[p] = c + 1
        thr = xf + 1e-6
        best_on, bc, bj = 0.0, -1, -1
        for li in range(path_lanes.shape[1]):
            ln = path_lanes[p, li]
            if ln < 0:
                break
            off = offsets[p, ln]
            lo, hi = start[ln], start[ln + 1]
            while lo < hi:  # first vehicle of the lane strictly ahead of thr
                mid = (lo + hi) // 2
                if off + lane_pos[order[mid]] > thr:
                    hi = mid
                else:
                    lo = mid + 1
            for k in range(lo, start[ln + 1]):
                j = order[k]
                on = off + lane_pos[j]
                if bj >= 0 and on > best_on:
                    break
                c = combo_id[p, path[j], ln]
                if c < 0 or not combo_start[c] <= xf or not math.isfinite(on):
                    continue
                if bj < 0 or on < best_on or c < bc or (c == bc and j < bj):
                    best_on, bc, bj = on, c, j
        for c in range(d_count[p]):
            on = d_on[p, c]
            if d_g[p, c] <= xf and on > thr and (bj < 0 or on < best_on):
                best_on, bc, bj = on, -1, d_j[p, c]
        if bj >= 0:
            leader[r] = bj
            gap[r] = best_on - xf
    return leader, gap


@njit(cache=True)
def fifo_predecessors(cp, branch, rows_veh, L, veh, entry_t, cp_is_merge, v_nominal):
    """:func:`predecessors` with the keys of the built-in FIFO policies
    (:mod:`ocbf_traffic.coordinator`): ``entry time + L / v_nominal`` at merging points (0
    with ``v_nominal = inf``), ``+ 1e-9 * demand index`` to break ties."""
    m = cp.shape[0]
    key = np.empty(m)
    for r in range(m):
        q = veh[rows_veh[r]]
        merge = (L[r] / v_nominal) if cp_is_merge[cp[r]] else 0.0
        key[r] = entry_t[q] + merge + 1e-9 * q
    return predecessors(cp, branch, key)


@njit(cache=True)
def predecessors(cp, branch, key):
    """:func:`ocbf_traffic.traffic.conflict_predecessors`: rows ordered by (CP, key, row)
    with NaN keys last (numpy's lexsort order: one stable sort by key, NaN last as in numpy,
    then a stable counting sort by CP), then per row the last row of the previous run of
    another branch at the same CP."""
    m = cp.shape[0]
    pred = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return pred
    by_key = np.argsort(key, kind="mergesort")
    n_cp = cp.max() + 1
    start = np.zeros(n_cp + 1, dtype=np.int64)
    for r in range(m):
        start[cp[r] + 1] += 1
    for c in range(n_cp):
        start[c + 1] += start[c]
    order = np.empty(m, dtype=np.int64)
    for r in by_key:
        order[start[cp[r]]] = r
        start[cp[r]] += 1
    cur_cp, cur_br, prev_last, last = -1, -1, -1, -1
    for t in range(m):
        r = order[t]
        if t == 0 or cp[r] != cur_cp:
            cur_cp, cur_br, prev_last = cp[r], branch[r], -1
        elif branch[r] != cur_br:
            cur_br, prev_last = branch[r], last
        pred[r] = prev_last
        last = r
    return pred


@njit(cache=True)
def cp_rows(cp_count, cp_index, cp_dist, cp_branch, path, x, vehicles):
    """:func:`ocbf_traffic.traffic.cp_rows`: one row per (vehicle, CP slot of its path), in
    vehicle then slot order. Returns ``(veh, slot, cp, L, d, branch)``."""
    m = 0
    for v in vehicles:
        m += cp_count[path[v]]
    veh = np.empty(m, dtype=np.int64)
    slot = np.empty(m, dtype=np.int64)
    cp = np.empty(m, dtype=np.int64)
    branch = np.empty(m, dtype=np.int64)
    L = np.empty(m)
    d = np.empty(m)
    r = 0
    for v in vehicles:
        p = path[v]
        for k in range(cp_count[p]):
            veh[r], slot[r], cp[r], branch[r] = v, k, cp_index[p, k], cp_branch[p, k]
            L[r] = cp_dist[p, k]
            d[r] = cp_dist[p, k] - x[v]
            r += 1
    return veh, slot, cp, L, d, branch


@njit(cache=True)
def cz_transitions(t, x, path, veh, exit_m, status, entry_t):
    """CZ entries and exits of one step (:meth:`ocbf_traffic.coordinator.Coordinator.update`).

    A located vehicle (finite ``x``) is in the CZ while ``x <= exit_m[path]``; ``status``
    (0 not entered, 1 in the CZ, 2 exited) and ``entry_t`` are updated in place. Returns
    positions in the step arrays: ``(entered, exited, cavs, located)``.
    """
    n = x.shape[0]
    entered = np.empty(n, dtype=np.int64)
    exited = np.empty(n, dtype=np.int64)
    cavs = np.empty(n, dtype=np.int64)
    located = np.empty(n, dtype=np.int64)
    ne = nx = nc = nl = 0
    for i in range(n):
        known = math.isfinite(x[i])
        if known:
            located[nl] = i
            nl += 1
        in_cz = known and x[i] <= exit_m[path[i]]
        st = status[veh[i]]
        if in_cz and st == 0:
            entered[ne] = i
            ne += 1
            status[veh[i]] = 1
            entry_t[veh[i]] = t
        elif st == 1 and not in_cz:
            exited[nx] = i
            nx += 1
            status[veh[i]] = 2
        if status[veh[i]] == 1:
            cavs[nc] = i
            nc += 1
    return entered[:ne], exited[:nx], cavs[:nc], located[:nl]


@njit(cache=True)
def lateral_pairs(n_all, cavs, rows_veh, rows_slot, rows_d, pred, veh, sigma, sigma_pred):
    """The active lateral rows of the CAVs: rows of a CAV with its CP still ahead and a
    conflict predecessor. Returns ``(ri, pj, sig, new)``: the rows, their predecessors' rows,
    the entry relaxation stored for the pair, and where the pair is new (its relaxation is
    still to be computed: the stored one belongs to another predecessor)."""
    is_cav = np.zeros(n_all, dtype=np.bool_)
    for i in cavs:
        is_cav[i] = True
    m = rows_veh.shape[0]
    ri = np.empty(m, dtype=np.int64)
    k = 0
    for r in range(m):
        if is_cav[rows_veh[r]] and rows_d[r] > 0 and pred[r] >= 0:
            ri[k] = r
            k += 1
    ri = ri[:k]
    pj = np.empty(k, dtype=np.int64)
    sig = np.empty(k)
    new = np.zeros(k, dtype=np.bool_)
    for q in range(k):
        r = ri[q]
        pj[q] = pred[r]
        vi, sl = veh[rows_veh[r]], rows_slot[r]
        new[q] = sigma_pred[vi, sl] != veh[rows_veh[pred[r]]]
        sig[q] = sigma[vi, sl]
    return ri, pj, sig, new


@njit(cache=True)
def reference_lost(t, vi, t0, tf, a, b, v0, vf, x0, v, x, end, tol):
    """:func:`reference` of ``vi`` plus the CAVs that lost theirs: the speed error is above
    ``tol`` and the CAV is more than 1 m before its plan's end point ``end``. Returns
    ``(u*, v*, x*, lost)`` (``lost``: positions in ``vi``)."""
    u_o, v_o, x_o = reference(t, vi, t0, tf, a, b, v0, vf, x0)
    n = vi.shape[0]
    lost = np.empty(n, dtype=np.int64)
    k = 0
    for r in range(n):
        if abs(v[r] - v_o[r]) > tol and x[r] < end[r] - 1.0:
            lost[k] = r
            k += 1
    return u_o, v_o, x_o, lost[:k]


@njit(cache=True)
def step_columns(n_all, cav, u_ref, u, v_ref, x_ref, slack, re_h, lat_h, v_lim, v, status,
                 bits):
    """The controller's step columns over all ``n_all`` vehicles of the step (NaN, status
    -1 and no active bits for those not controlled): ``(floats, qp_status, active)`` with
    ``floats`` the rows u_ref, u, v_ref, x_ref, clf_slack, rear-end margin, lateral margin
    and speed margin."""
    block = np.full((8, n_all), np.nan)
    qp_status = np.full(n_all, -1, dtype=np.int8)
    active = np.zeros(n_all, dtype=np.int16)
    for r in range(cav.shape[0]):
        i = cav[r]
        block[0, i], block[1, i], block[2, i], block[3, i] = u_ref[r], u[r], v_ref[r], x_ref[r]
        block[4, i], block[5, i] = slack[r], re_h[r]
        block[6, i] = lat_h[r] if math.isfinite(lat_h[r]) else np.nan
        block[7, i] = v_lim[r] - v[r]
        qp_status[i] = status[r]
        active[i] = bits[r]
    return block, qp_status, active


#: Layout of the parameter vector of :func:`relax_pairs`.
RELAX_PARAMS = ("phi", "delta", "k", "k_feas", "entry_brake", "scale_delta")


@njit(cache=True)
def relax_pairs(ri, pj, sig, new, rows_veh, rows_slot, rows_d, rows_L, x_all, v_all, a_all,
                veh, sigma, sigma_pred, max_sigma, params):
    """:func:`ocbf_traffic.barriers.lateral_entry_relaxation` for the ``new`` pairs of
    :func:`lateral_pairs`, stored in place (``sigma``/``sigma_pred`` per vehicle and CP slot,
    ``max_sigma`` per vehicle) and written into ``sig``."""
    phi, delta, k, k_f, u_entry = params[0], params[1], params[2], params[3], params[4]
    scale_delta = params[5] != 0.0
    dl = delta if scale_delta else 0.0
    for q in range(ri.shape[0]):
        if not new[q]:
            continue
        r, j = ri[q], pj[q]
        i_r, i_j = rows_veh[r], rows_veh[j]
        x_i, L, v_i = x_all[i_r], rows_L[r], v_all[i_r]
        _, _, b0, D0 = _lateral(rows_d[r], rows_d[j], x_i, L, v_i, v_all[i_j], 0.0, phi, delta,
                                k, scale_delta)
        w = 1.0 - x_i / L
        c0 = 1.0 + (2.0 * phi * v_i + dl) / L + k * phi * x_i / L
        den1 = k * w - v_i / L
        need1 = -(D0 + k * b0)
        den2 = k_f * (k * w - v_i / L) - k * v_i / L - u_entry / L
        need2 = c0 * u_entry - a_all[i_j] - k * D0 - k_f * (D0 + k * b0)
        s1 = need1 / den1 if den1 > 0 else 0.0
        s2 = need2 / den2 if den2 > 0 else 0.0
        s = max(0.0, max(s1, s2))
        vi, sl = veh[i_r], rows_slot[r]
        sigma[vi, sl] = s
        sigma_pred[vi, sl] = veh[i_j]
        if s > max_sigma[vi]:
            max_sigma[vi] = s
        sig[q] = s


@njit(cache=True)
def nearest_ahead(p, offsets, join, path, lane, x):
    """The vehicle nearest ahead of the CZ entry of path ``p`` among those on a lane ``p``
    shares from its start (``join <= 0``), at least 1 mm past the entry; ``(-1, inf)`` if
    none. Returns ``(position, distance from the entry)``."""
    best, jb = _INF, -1
    for j in range(x.shape[0]):
        ln = lane[j]
        if join[p, path[j], ln] > 0:
            continue
        on = offsets[p, ln] + (x[j] - offsets[path[j], ln])
        if on > 1e-3 and math.isfinite(on) and on < best:
            best, jb = on, j
    return jb, best


@njit(cache=True)
def track(t, vi, x, v, end, tol, beta, t0, tf, a, b, v0, vf, x0, ref_L, cost, replans):
    """:func:`reference_lost`, then :func:`plan` from the current state for the lost CAVs,
    stored in place (their reference restarts at ``t``), and their new reference. Returns
    ``(u*, v*, x*, ok)``; ``ok`` is False if a re-plan's input was rejected (nothing of that
    CAV is stored then)."""
    u_o, v_o, x_o, lost = reference_lost(t, vi, t0, tf, a, b, v0, vf, x0, v, x, end, tol)
    if lost.shape[0] == 0:
        return u_o, v_o, x_o, True
    idx = vi[lost]
    L = np.maximum(end[lost] - x[lost], 1e-3)
    v_start = np.maximum(v[lost], 0.0)
    pa, pb, ptf, pvf, pcost, ok = plan(L, v_start, beta)
    if not ok:
        return u_o, v_o, x_o, False
    for q in range(idx.shape[0]):
        i = idx[q]
        a[i], b[i], v0[i], tf[i], vf[i] = pa[q], pb[q], v_start[q], ptf[q], pvf[q]
        ref_L[i], cost[i], t0[i], x0[i] = L[q], pcost[q], t, x[lost[q]]
        replans[i] += 1
    u2, v2, x2 = reference(t, idx, t0, tf, a, b, v0, vf, x0)
    for q in range(idx.shape[0]):
        r = lost[q]
        u_o[r], v_o[r], x_o[r] = u2[q], v2[q], x2[q]
    return u_o, v_o, x_o, True


@njit(cache=True)
def admission(cand, cand_pos, veh_path, entry_lane, offsets, join, path, lane, x, v,
              depart_v, phi, delta, k, u_min):
    """The admission check of :meth:`ocbf_traffic.controller.OCBFController.admission`.

    ``cand``: demand indices in schedule order (held ones first), ``cand_pos``: their
    positions in the step arrays (-1: held outside the network). Each candidate needs the
    gap :func:`ocbf_traffic.demand.entry_gap_m` to the nearest vehicle past its CZ entry;
    one entry per entry lane per step, in schedule order (a lane is blocked after a held or
    a released candidate). Returns ``(hold, ready)``: positions to take out of the network
    now and demand indices to insert now.
    """
    n = cand.shape[0]
    blocked = np.zeros(offsets.shape[1], dtype=np.bool_)
    hold = np.empty(n, dtype=np.int64)
    ready = np.empty(n, dtype=np.int64)
    nh = nr = 0
    for r in range(n):
        q, pos, ln = cand[r], cand_pos[r], entry_lane[cand[r]]
        if blocked[ln]:
            if pos >= 0:
                hold[nh] = pos
                nh += 1
            continue
        j, gap = nearest_ahead(veh_path[q], offsets, join, path, lane, x)
        ok = True
        if j >= 0:
            closing = max(0.0, (depart_v[q] - v[j] + phi * u_min) / k)
            ok = gap >= phi * depart_v[q] + delta + 0.0 + closing - 1e-6
        if ok and pos < 0:
            ready[nr] = q
            nr += 1
        if not ok and pos >= 0:
            hold[nh] = pos
            nh += 1
        if not ok or pos < 0:
            blocked[ln] = True
    return hold[:nh], ready[:nr]
