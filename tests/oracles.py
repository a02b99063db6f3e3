"""Oracles: independent formulations of what the package computes, for the tests only.

Each one is written differently from the package's implementation (numpy where the package
has a compiled loop, a loop where it has a search), so that an agreement means something.
The comparisons use the tolerances of the arithmetic: integer results and IEEE-rounded
operations in the same order must agree exactly; where an operation order or a library
function differs, the tests say by how many units in the last place.
"""

from __future__ import annotations

import numpy as np

from ocbf_traffic.control.barriers import ROW_PARAMS, YIELD_MARGIN_M
from ocbf_traffic.sim.traffic import CPRows, PathTable


def rear_end_leaders_loop(table: PathTable, path: np.ndarray, lane: np.ndarray,
                          lane_pos: np.ndarray, x: np.ndarray,
                          followers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ocbf_traffic.sim.traffic.rear_end_leaders` as a loop over paths and groups
    (the numpy formulation it was compiled from)."""
    n = len(followers)
    leader = np.full(n, -1, dtype=np.int64)
    gap = np.full(n, np.inf)
    fpath = path[followers]
    for p in np.unique(fpath):
        on_p = table.lanes.offsets[p, lane] + lane_pos  # everyone's x in path p's coordinates
        valid = np.flatnonzero(np.isfinite(on_p))
        sel = np.flatnonzero(fpath == p)
        # A follower off its path's lanes (x from another lane of the edge) has no leader.
        fs = followers[sel]
        xf = np.where(np.isfinite(lane_pos[fs]) & np.isfinite(table.lanes.offsets[p, lane[fs]]),
                      x[fs], np.nan)
        join = table.join[p, path[valid], lane[valid]]
        # A candidate off its own path's lanes, on one of p's: a group of its own, last,
        # reached from anywhere (strictly nearer ones only, as every group after the first).
        off = ~np.isfinite(table.lanes.offsets[path[valid], lane[valid]])
        join = np.where(off, np.inf, join)
        for j in np.unique(join):  # one group per branch joining p (few)
            grp = valid[join == j]
            j = -np.inf if j == np.inf else j
            order = grp[np.argsort(on_p[grp], kind="stable")]
            xs = on_p[order]
            k = np.searchsorted(xs, xf + 1e-6, side="right")
            ok = (k < len(xs)) & (xf >= j)
            g = np.full(len(sel), np.inf)
            g[ok] = xs[k[ok]] - xf[ok]
            closer = g < gap[sel]
            gap[sel[closer]] = g[closer]
            leader[sel[closer]] = order[k[closer]]
        # StepVehicles of other paths just past a split of a stretch they share with p.
        for jv in range(len(x)):
            q = path[jv]
            if q == p or not np.isfinite(x[jv]) or np.isfinite(table.lanes.offsets[p, lane[jv]]):
                continue
            for k in range(table.shared.div_start.shape[2]):
                e_q = table.shared.div_end_q[p, q, k]
                if not (e_q < x[jv] <= e_q + table.shared.div_clear[p, q, k]):
                    continue
                on = x[jv] + (table.shared.div_end_p[p, q, k] - e_q)
                g = np.where((table.shared.div_start[p, q, k] <= xf) & (on > xf + 1e-6), on - xf,
                             np.inf)
                closer = g < gap[sel]
                gap[sel[closer]] = g[closer]
                leader[sel[closer]] = jv
    gap[leader < 0] = np.nan
    return leader, gap




def conflict_predecessors_reference(rows: CPRows, key: np.ndarray) -> np.ndarray:
    """:func:`ocbf_traffic.sim.traffic.conflict_predecessors` in numpy (one lexsort and
    run detection)."""
    m = len(rows.cp)
    pred = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return pred
    order = np.lexsort((key, rows.cp))
    cp_s, br_s = rows.cp[order], rows.branch[order]
    # Runs of consecutive rows with the same (CP, branch): the predecessor of every row of a
    # run is the last row of the run before it, if that run belongs to the same CP.
    new_run = np.ones(m, dtype=bool)
    new_run[1:] = (cp_s[1:] != cp_s[:-1]) | (br_s[1:] != br_s[:-1])
    run_start = np.flatnonzero(new_run)
    run_of = np.cumsum(new_run) - 1
    prev = run_start[run_of] - 1
    ok = prev >= 0
    ok[ok] = cp_s[prev[ok]] == cp_s[ok]
    pred_sorted = np.where(ok, prev, -1)
    pred[order] = np.where(pred_sorted >= 0, order[np.maximum(pred_sorted, 0)], -1)
    return pred


# --- the OCBF rows and step in numpy (the formulation before the rows were compiled) ------


def rear_end_np(gap, v, v_l, phi, delta, k):
    h = gap - phi * v - delta
    return np.full_like(h, phi), v_l - v + k * h, h


def stopping_np(gap, v, v_l, a_l, u_brake, delta, phi_s, k):
    ub = np.abs(np.asarray(u_brake, dtype=float))
    h = gap - delta - phi_s * v - (v**2 - v_l**2) / (2.0 * ub)
    return phi_s + v / ub, v_l - v + v_l * a_l / ub + k * h, h


def lateral_np(d_i, d_j, x_i, L, v_i, v_j, sigma, phi, delta, k, scale_delta):
    Phi = phi * x_i / L
    delta_term = delta * x_i / L if scale_delta else delta + 0.0 * x_i
    h = d_i - d_j - Phi * v_i - delta_term + sigma * (1.0 - x_i / L)
    dv = delta * v_i if scale_delta else 0.0 * v_i
    D = v_j - v_i - (phi * v_i**2 + dv + sigma * v_i) / L
    return Phi + 0.0 * h, D + k * h, h, D


def lateral_feasibility_np(psi, D, x_i, L, v_i, a_j, sigma, phi, delta, k, k_f, scale_delta):
    dl = delta if scale_delta else 0.0
    c = 1.0 + (2.0 * phi * v_i + dl + sigma) / L + k * phi * x_i / L
    return c, a_j + k * D + k_f * psi, psi


def curve_speed_np(v, v_lim, d, a_c, k):
    h = v_lim**2 - v**2 + 2.0 * a_c * d
    return 2.0 * v + 0.0 * h, np.where(d > 0, -2.0 * a_c * v, 0.0) + k * h, h


def ocbf_rows_np(veh, cavs, rows, pairs, limits, params):
    """:func:`ocbf_traffic.control.barriers.ocbf_rows` in numpy, on the same tables: whole
    columns at a time (``cavs.u_stop``: per CAV the stopping row's braking; the stopping
    column holds the bound that is lowest of the leader's and the yield points')."""
    x_all, v_all, a_all, path_all = veh.x, veh.v, veh.a, veh.path
    cav, leader, gap, u_brake = cavs.pos, cavs.leader, cavs.gap, cavs.u_stop
    rows_veh, rows_slot, rows_d, rows_L = rows.veh, rows.slot, rows.d, rows.L
    ri, pj, sig, stop_at = pairs.row, pairs.pred, pairs.sigma, pairs.stop_at
    seg_s, seg_e, seg_v = limits.start, limits.end, limits.v
    (phi, delta, k, k_speed, k_feas, scale_delta, feasibility, phi_s, comfort_decel,
     v_max, v_min, m_lat, dt) = params[:13]
    scale_delta, feasibility, m_lat = bool(scale_delta), bool(feasibility), int(m_lat)
    n = len(cav)
    c0 = 1 + 2 * m_lat
    A = np.zeros((n, c0 + 4))
    B = np.full((n, c0 + 4), np.inf)
    x, v, path = x_all[cav], v_all[cav], path_all[cav]
    has = leader >= 0
    lead = np.maximum(leader, 0)
    v_l, a_l, g = v_all[lead], a_all[lead], np.where(has, gap, np.inf)
    a, b, h = rear_end_np(g, v, v_l, phi, delta, k)
    A[:, 0], B[:, 0] = np.where(has, a, 0.0), np.where(has, b, np.inf)
    re_h = np.where(has, h, np.nan)
    a, b, _ = stopping_np(g, v, v_l, a_l, u_brake, delta, phi_s, k)
    A[:, c0 + 3], B[:, c0 + 3] = np.where(has, a, 0.0), np.where(has, b, np.inf)
    # speed limit here, then the most binding slower segment ahead
    s, e, sv = seg_s[path], seg_e[path], seg_v[path]
    here = (s <= x[:, None] + 1e-9) & (x[:, None] < e)
    v_lim = np.where(here, sv, np.inf).min(axis=1)
    v_lim = np.where(np.isfinite(v_lim), v_lim, v_max)
    A[:, c0], B[:, c0] = 1.0, k_speed * (v_lim - v)
    A[:, c0 + 1], B[:, c0 + 1] = -1.0, k_speed * (v - v_min)
    ahead = (s > x[:, None]) & (sv < v_lim[:, None])
    d_ahead = np.where(ahead, s - x[:, None], np.inf)
    with np.errstate(invalid="ignore"):  # comfort_decel = 0 meets the inf padding
        h_ahead = np.where(ahead, sv**2 - v[:, None] ** 2 + 2 * comfort_decel * d_ahead,
                           np.inf)
    j = np.argmin(h_ahead, axis=1)
    r = np.arange(n)
    curve = np.isfinite(h_ahead[r, j])
    a, b, _ = curve_speed_np(v, np.where(curve, sv[r, j], v_lim),
                             np.where(curve, d_ahead[r, j], 0.0), comfort_decel, k_speed)
    A[:, c0 + 2], B[:, c0 + 2] = np.where(curve, a, 0.0), np.where(curve, b, np.inf)
    lat_h = np.full(n, np.inf)
    capped = np.zeros(n, dtype=bool)
    if len(ri):
        pos_of = np.full(len(x_all), -1)
        pos_of[cav] = np.arange(n)
        i_r, col = pos_of[rows_veh[ri]], 1 + rows_slot[ri]
        x_i, L, v_i = x_all[rows_veh[ri]], rows_L[ri], v_all[rows_veh[ri]]
        a, b, h, D = lateral_np(rows_d[ri], rows_d[pj], x_i, L, v_i, v_all[rows_veh[pj]], sig,
                                phi, delta, k, scale_delta)
        A[i_r, col] = a
        np.minimum.at(lat_h, i_r, h - sig * (1.0 - L**-1 * x_i))
        # the braking cap: where the CAV can stop before the area (the yield stop's
        # barrier, written out), no lateral row asks for more than the lowest admissible u
        ub = np.abs(u_brake[i_r])
        stops = pairs.area - YIELD_MARGIN_M - dt * v_i - v_i * v_i / (2.0 * ub) >= 0.0
        u_floor = np.maximum(cavs.u_lo[i_r], -k_speed * (v_i - v_min))
        cap = np.where(stops, a * u_floor, -np.inf)
        capped = np.zeros(n, dtype=bool)
        np.logical_or.at(capped, i_r, b < cap)
        B[i_r, col] = np.maximum(b, cap)
        if feasibility:
            a, b, _ = lateral_feasibility_np(b, D, x_i, L, v_i, a_all[rows_veh[pj]], sig, phi,
                                             delta, k, k_feas, scale_delta)
            cap = np.where(stops, a * u_floor, -np.inf)
            np.logical_or.at(capped, i_r, b < cap)
            A[i_r, col + m_lat], B[i_r, col + m_lat] = a, np.maximum(b, cap)
        # a standing obstacle at each yield point, one step of reaction: the lowest bound
        y = np.isfinite(stop_at)
        a, b, _ = stopping_np(stop_at[y], v_i[y], 0.0, 0.0, u_brake[i_r[y]], YIELD_MARGIN_M,
                              dt, k)
        for q, iq in enumerate(i_r[y]):
            old = (B[iq, c0 + 3] / A[iq, c0 + 3] if A[iq, c0 + 3] > 0
                   else np.inf if B[iq, c0 + 3] >= 0 else -np.inf)
            if b[q] / a[q] < old:
                A[iq, c0 + 3], B[iq, c0 + 3] = a[q], b[q]
    return A, B, re_h, lat_h, v_lim, capped


def ocbf_step_np(veh, cavs, rows, pairs, limits, params, weights, method="exact"):
    """:func:`ocbf_traffic.control.controller.ocbf_step` from :func:`ocbf_rows_np`, the CLF
    row in numpy and the batch QP (``method``: the package's exact solver or piqp).
    Returns ``(u, s, status, bits, re_h, lat_h, v_lim, groups)``."""
    from ocbf_traffic.control.qp import solve_ocbf_batch

    u_min, u_ref, v_ref = cavs.u_lo, cavs.u_ref, cavs.v_ref
    A, B, re_h, lat_h, v_lim, _ = ocbf_rows_np(veh, cavs, rows, pairs, limits, params)
    nr = len(ROW_PARAMS)
    eps, p_s, u_max = params[nr:nr + 3]
    m_lat = int(params[11])
    c0 = 1 + 2 * m_lat
    e = veh.v[cavs.pos] - v_ref
    res = solve_ocbf_batch(u_ref, A, B, 2.0 * e, 2.0 * e * u_ref - eps * e**2, p_s, u_min,
                           u_max, method=method)
    member = np.zeros((c0 + 4, 7), dtype=np.int64)
    member[0, 0] = 1
    member[1:1 + m_lat, 1] = 1
    member[1 + m_lat:c0, 2] = 1
    member[c0:, 3:] = np.eye(4, dtype=np.int64)
    groups = ((res.active | res.unfixable) @ member) > 0
    bits = (groups @ weights[:7] + (res.u <= u_min + 1e-9) * weights[7]
            + (res.u >= u_max - 1e-9) * weights[8])
    return res.u, res.s, res.status, bits, re_h, lat_h, v_lim, groups


#: The CZ junctions of the built-in networks (as their scenario files declare them).
BUILTIN_JUNCTIONS = {"merging": ("M",), "intersection": ("C",),
                     "roundabout": ("Ee", "Ex", "Ne", "Nx", "Se", "Sx", "We", "Wx")}


def builtin_geometry(network: str, cz_length_m: float, exit_length_m: float = 0.0):
    """The CZ geometry of a built-in network around its scenario's junctions."""
    from ocbf_traffic.paths import NETWORKS_DIR
    from ocbf_traffic.sim.geometry import load_geometry

    return load_geometry(NETWORKS_DIR / network / f"{network}.net.xml",
                         BUILTIN_JUNCTIONS[network], cz_length_m, exit_length_m, name=network)


def rear_end_margin(gap: np.ndarray, v: np.ndarray, phi: float, delta: float) -> np.ndarray:
    """b_re = (x_ip - x_i) - phi*v_i - delta, numpy (NaN without a leader)."""
    return gap - phi * v - delta


def lateral_margin(rows: CPRows, pred: np.ndarray, x: np.ndarray, v: np.ndarray,
                   phi: float, delta: float, scale_delta: bool) -> np.ndarray:
    """b_lat,k = d_i - d_j - phi*(x_i/L_ik)*v_i - delta' per row, numpy (NaN without a
    predecessor); ``delta' = delta*x_i/L_ik`` when ``scale_delta``."""
    has = pred >= 0
    frac = x[rows.veh] / rows.L
    d_j = np.where(has, rows.d[np.maximum(pred, 0)], np.nan)
    dl = delta * frac if scale_delta else delta
    return rows.d - d_j - phi * frac * v[rows.veh] - dl
