"""The OCBF controller: per step, one QP per CAV in the CZ, all solved as one batch.

    min  1/2 (u - u_ref)^2 + 1/2 p_s s^2
    s.t. CLF       2(v - v*)(u - u*) + eps (v - v*)^2 <= s
         rear-end  phi u <= v_ip - v + k b_re
         lateral   (phi x / L_k) u <= v_j - v - (phi / L_k) v^2 [- delta v / L_k] + k b_lat,k
         speed     u <= k (v_lim - v),  -u <= k (v - v_min)
         comfort   2 v u <= -2 a_c v + k (v_c^2 - v^2 + 2 a_c d)   (next slower curve)
         bounds    u_min <= u <= u_max

(design brief sect. 5). An infeasible QP is counted for that vehicle and step and resolved
by :func:`ocbf_traffic.qp.fallback_control` (the control within the bounds that minimises
the largest normalised CBF violation).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pandas as pd

from ocbf_traffic.barriers import (
    clf_row,
    curve_speed_row,
    lateral_entry_relaxation,
    lateral_feasibility_row,
    lateral_row,
    rear_end_row,
    speed_max_row,
    speed_min_row,
    stopping_row,
)
from ocbf_traffic.config import Scenario
from ocbf_traffic.coordinator import Coordinator, fifo_cp, fifo_entry
from ocbf_traffic.geometry import Geometry
from ocbf_traffic.kernel import (
    GROUPS,
    QP_PARAMS,
    RELAX_PARAMS,
    ROW_PARAMS,
    admission,
    lateral_pairs,
    ocbf_step,
    relax_pairs,
    step_columns,
)
from ocbf_traffic.noise import robust_margin
from ocbf_traffic.qp import QPStatus, solve_ocbf_batch
from ocbf_traffic.runner import Commands, StepInput
from ocbf_traffic.traffic import PathTable

#: Float step columns, in the order of the controller's column block.
_FLOAT_COLUMNS = ("u_ref", "u", "v_ref", "x_ref", "clf_slack", "ocbf_rear_end_margin_m",
                  "ocbf_lateral_margin_m", "speed_margin_mps")

#: Bits of the ``active_constraints`` step column.
ACTIVE_BITS = {"rear_end": 1, "lateral": 2, "speed_max": 4, "speed_min": 8, "comfort": 16,
               "u_min": 32, "u_max": 64, "lateral_feasibility": 128, "stopping": 256}


class OCBFController:
    """OCBF for every CAV in the CZ; SUMO drives them outside it."""

    step_columns = {
        "u_ref": "float64", "u": "float64", "v_ref": "float64", "x_ref": "float64",
        "clf_slack": "float64", "qp_status": "int8", "active_constraints": "int16",
        "ocbf_rear_end_margin_m": "float64", "ocbf_lateral_margin_m": "float64",
        "speed_margin_mps": "float64",
    }

    def __init__(self, sc: Scenario, geom: Geometry, table: PathTable, demand: pd.DataFrame):
        self.sc = sc
        self.table = table
        veh = sc.vehicle
        policy = fifo_entry if sc.ocbf.sequencing == "fifo_entry" else fifo_cp(veh.v_max)
        self.coord = Coordinator(table, len(demand), alpha=sc.ocbf.alpha, u_min=veh.u_min,
                                 u_max=veh.u_max, policy=policy)
        self.infeasible = np.zeros(len(demand), dtype=np.int64)
        # The CBFs' standstill distance: delta, a margin for the inter-sampling effect and
        # the robust margin when sensing or actuation is noisy (0 without noise).
        self.robust_margin = robust_margin(sc.noise, sc.ocbf.phi, sc.dt)
        self.delta = sc.ocbf.delta + sc.ocbf.sampling_margin_m + self.robust_margin
        self.infeasible_x: list[np.ndarray] = []  # where infeasible QPs happened
        self.veh_path = np.array([table.code[p] for p in demand["path"]], dtype=np.int64)
        self.entry_lane_code = np.array([table.lane_code[geom.paths[p].entry_lane]
                                         for p in demand["path"]], dtype=np.int64)
        # A writable copy: a read-only array would be a second kernel signature (compiled
        # inside the timed loop).
        self.depart_v = demand["depart_speed_mps"].to_numpy(float, copy=True)
        self.pending: list[int] = []  # held at the CZ entry, in schedule order
        self.admission_holds = 0
        self.held = np.zeros(len(demand), dtype=np.int64)
        # Entry relaxation sigma per (vehicle, CP slot), set when its predecessor pair forms.
        self.sigma = np.zeros((len(demand), table.max_cps))
        self.sigma_pred = np.full((len(demand), table.max_cps), -1, dtype=np.int64)
        self.max_sigma = np.zeros(len(demand))
        self.controlled_steps = 0
        #: Time spent in the coordinator (relations, references, re-plans), for the runner's
        #: cost split; the rest of :meth:`step` is QP build and solve.
        self.coordinator_ns = 0
        self.infeasible_steps = 0
        self.infeasible_by_constraint = {k: 0 for k in ACTIVE_BITS}
        # Speed-limit segments per path, padded: the limit each lane has in SUMO (curves keep
        # netconvert's curve speed, capped at v_max; the rest is v_max).
        names = table.names
        segs = [geom.paths[n].speed_limits for n in names]
        design = max(s[2] for p in segs for s in p)
        m = max(len(p) for p in segs)
        self.seg_start = np.full((len(names), m), np.inf)
        self.seg_end = np.full((len(names), m), np.inf)
        self.seg_v = np.full((len(names), m), veh.v_max)
        for i, p in enumerate(segs):
            for j, (a, b, v) in enumerate(p):
                self.seg_start[i, j], self.seg_end[i, j] = a, b
                self.seg_v[i, j] = min(v, veh.v_max) if v < design - 1e-6 else veh.v_max
        o = sc.ocbf
        # The kernels' parameter vectors, by the names their layouts list.
        params = {"phi": o.phi, "delta": self.delta, "k": o.k, "k_speed": o.k_speed,
                  "k_feas": o.k_feas, "scale_delta": o.scale_delta,
                  "feasibility": o.feasibility_constraint, "u_brake": veh.u_min,
                  "phi_s": sc.dt, "comfort_decel": o.comfort_decel, "v_max": veh.v_max,
                  "v_min": veh.v_min, "m_lat": table.max_cps, "epsilon": o.epsilon,
                  "p_s": o.p_s, "u_min": veh.u_min, "u_max": veh.u_max,
                  "entry_brake": o.entry_brake}
        self.step_params = np.array([float(params[k]) for k in (*ROW_PARAMS, *QP_PARAMS)])
        self.relax_params = np.array([float(params[k]) for k in RELAX_PARAMS])
        self.bit_weights = np.array([ACTIVE_BITS[k] for k in (*GROUPS, "u_min", "u_max")])

    # -- admission at the CZ entry ----------------------------------------------------------
    def admission(self, s: StepInput) -> tuple[np.ndarray, np.ndarray]:
        """Hold CAVs that SUMO inserted outside their rear-end safe set; release held ones.

        The schedule keeps an entry headway that assumes the leader holds its entry speed; a
        leader that slowed down (yielding at a merge) can leave less. Such a CAV waits
        upstream of the CZ entry, in schedule order per entry lane, until the gap to the last
        vehicle on its entry lane is ``phi*v + delta`` plus what maximal braking needs
        (:func:`ocbf_traffic.demand.entry_gap_m`). Returns (positions in the step arrays to
        take out of the network now, demand indices to insert now).
        """
        tb, c = self.table, self.coord
        new = np.flatnonzero(c.status[s.veh] == 0)
        if not self.pending and not len(new):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        cand = list(self.pending) + s.veh[new].tolist()
        cand_pos = np.concatenate((np.full(len(self.pending), -1, np.int64), new))
        o, veh = self.sc.ocbf, self.sc.vehicle
        hold, ready = admission(np.array(cand, np.int64), cand_pos, self.veh_path,
                                self.entry_lane_code, tb.offsets, tb.join, s.path, s.lane, s.x,
                                s.v, self.depart_v, float(o.phi), float(o.delta), float(o.k),
                                float(veh.u_min))
        if not len(hold) and not len(ready):
            return hold, ready
        ready_set = set(ready.tolist())
        held = set(s.veh[hold].tolist())
        self.pending = [q for q in self.pending if q not in ready_set] + [
            q for q in cand if q in held and q not in self.pending]
        self.admission_holds += len(hold)
        self.held[list(held)] += 1
        return hold, ready

    # -- one step ----------------------------------------------------------------------------
    def step(self, s: StepInput) -> Commands:
        o, tb = self.sc.ocbf, self.table
        t0 = time.perf_counter_ns()
        lane_pos = s.x - tb.offsets[s.path, s.lane]
        entered, exited, rel = self.coord.update(s.time, s.veh, s.path, s.lane, lane_pos, s.x,
                                                 s.v)
        self.coordinator_ns += time.perf_counter_ns() - t0
        take = [s.ids[i] for i in entered]
        release = [s.ids[i] for i in exited]
        n_all = len(s.ids)
        cav = rel.cavs
        n = len(cav)
        if n == 0:
            none, idx = np.zeros(0), np.zeros(0, np.int64)
            return Commands(take, release, cav, none, _columns(step_columns(
                n_all, cav, *([none] * 9), idx, idx)))
        t0 = time.perf_counter_ns()
        vi, x, v, path = s.veh[cav], s.x[cav], s.v[cav], s.path[cav]
        u_ref, v_ref, x_ref = self.coord.track(s.time, vi, x, v, tb.exit_m[path],
                                               o.replan_tol_mps)
        self.coordinator_ns += time.perf_counter_ns() - t0
        u, slack, status, bits, re_h, lat_h, v_lim, groups = self._solve(s, rel, x, v, path,
                                                                          u_ref, v_ref)
        self.controlled_steps += n
        if status.any():
            bad = status != QPStatus.SOLVED
            self.infeasible[vi[bad]] += 1
            self.infeasible_x.append(x[bad])
            self.infeasible_steps += int(bad.sum())
            for name, count in zip(GROUPS, groups[bad].sum(axis=0), strict=True):
                self.infeasible_by_constraint[name] += int(count)
        extra = _columns(step_columns(n_all, cav, u_ref, u, v_ref, x_ref, slack, re_h, lat_h,
                                      v_lim, v, status, bits))
        return Commands(take, release, cav, u, extra)

    #: Solve with the compiled kernel (False: the numpy formulation of
    #: :mod:`ocbf_traffic.barriers` and :func:`ocbf_traffic.qp.solve_ocbf_batch`, which gives
    #: the same bits; kept as the reference the tests compare against).
    compiled = True

    def _solve(self, s: StepInput, rel, x: np.ndarray, v: np.ndarray, path: np.ndarray,
               u_ref: np.ndarray, v_ref: np.ndarray) -> tuple[np.ndarray, ...]:
        """Build and solve the CAVs' QPs.

        Returns ``(u, s, status, bits, re_h, lat_h, v_lim, groups)``: control, CLF slack,
        QP status, ``active_constraints`` bits, rear-end margin, smallest plain lateral
        margin, speed limit, and per CAV which row groups (:data:`GROUPS`) are active.
        """
        # Lateral rows: every CP this CAV has not reached yet, against its predecessor in
        # the crossing order; placed in the CAV's CP slot.
        rows, pred = rel.rows, rel.pred
        ri, pj, sig, new = lateral_pairs(len(s.ids), rel.cavs, rows.veh, rows.slot, rows.d,
                                         pred, s.veh, self.sigma, self.sigma_pred)
        if not self.sc.ocbf.entry_relaxation:
            sig = np.zeros(len(ri))
        elif self.compiled:
            relax_pairs(ri, pj, sig, new, rows.veh, rows.slot, rows.d, rows.L, s.x, s.v, s.a,
                        s.veh, self.sigma, self.sigma_pred, self.max_sigma, self.relax_params)
        else:
            sig = self._relaxation(s, rows, ri, pj, sig, new)
        if not self.compiled:
            return self._solve_numpy(s, rel, x, v, path, u_ref, v_ref, ri, pj, sig)
        *out, ok = ocbf_step(s.x, s.v, s.a, s.path, rel.cavs, rel.leader, rel.gap, rows.veh,
                             rows.slot, rows.d, rows.L, ri, pj, sig, self.seg_start,
                             self.seg_end, self.seg_v, self.step_params, u_ref, v_ref,
                             self.bit_weights)
        if not ok:  # non-finite state: the numpy path names the bad value
            return self._solve_numpy(s, rel, x, v, path, u_ref, v_ref, ri, pj, sig)
        return tuple(out)

    def _solve_numpy(self, s: StepInput, rel, x, v, path, u_ref, v_ref, ri, pj,
                     sig) -> tuple[np.ndarray, ...]:
        """:meth:`_solve` in numpy: the rows as :mod:`ocbf_traffic.barriers` writes them,
        the batch QP of :mod:`ocbf_traffic.qp`."""
        o, veh_cfg, tb = self.sc.ocbf, self.sc.vehicle, self.table
        n = len(rel.cavs)
        rows = rel.rows
        pos_of = np.full(len(s.ids), -1, dtype=np.int64)
        pos_of[rel.cavs] = np.arange(n)
        r_i, slot = pos_of[rows.veh[ri]], rows.slot[ri]
        args, a_j = _lateral_args(s, rows, ri, pj), s.a[rows.veh[pj]]
        has_leader = rel.leader >= 0
        lead = np.maximum(rel.leader, 0)
        k = o.k
        m_lat = tb.max_cps
        c0 = 1 + 2 * m_lat
        A = np.zeros((n, c0 + 4))
        B = np.full((n, c0 + 4), np.inf)
        # Rear-end row (with the leader, whoever it is, controlled or not).
        v_lead = np.where(has_leader, s.v[lead], 0.0)
        gap = np.where(has_leader, rel.gap, np.inf)
        re = rear_end_row(gap, v, v_lead, o.phi, self.delta, k)
        A[:, 0] = np.where(has_leader, re.a, 0.0)
        B[:, 0] = np.where(has_leader, re.b, np.inf)
        # ... and its stopping-distance counterpart, which stays feasible if the leader brakes.
        a_lead = np.where(has_leader, s.a[lead], 0.0)
        sr = stopping_row(gap, v, v_lead, a_lead, veh_cfg.u_min, self.delta, self.sc.dt, k)
        A[:, c0 + 3] = np.where(has_leader, sr.a, 0.0)
        B[:, c0 + 3] = np.where(has_leader, sr.b, np.inf)
        lat_h = np.full(n, np.inf)
        if len(r_i):
            lr = lateral_row(*args, o.phi, self.delta, k, scale_delta=o.scale_delta, sigma=sig)
            col = 1 + slot
            A[r_i, col] = lr.a
            B[r_i, col] = lr.b
            # The margin reported is the plain b (no relaxation).
            np.minimum.at(lat_h, r_i, lr.h - sig * (1.0 - args[3] ** -1 * args[2]))
            if o.feasibility_constraint:
                fr = lateral_feasibility_row(*args, a_j, o.phi, self.delta, k, o.k_feas,
                                             scale_delta=o.scale_delta, sigma=sig)
                A[r_i, col + m_lat] = fr.a
                B[r_i, col + m_lat] = fr.b
        # Speed rows: the current lane's limit, and the comfort row for the most binding
        # slower segment ahead (a curve), anticipated with the comfortable deceleration.
        seg_s, seg_e, seg_v = self.seg_start[path], self.seg_end[path], self.seg_v[path]
        here = (seg_s <= x[:, None] + 1e-9) & (x[:, None] < seg_e)
        v_lim = np.where(here, seg_v, np.inf).min(axis=1)
        v_lim = np.where(np.isfinite(v_lim), v_lim, veh_cfg.v_max)
        ks = o.k_speed
        vmax = speed_max_row(v, v_lim, ks)
        vmin = speed_min_row(v, veh_cfg.v_min, ks)
        ahead = (seg_s > x[:, None]) & (seg_v < v_lim[:, None])
        d_ahead = np.where(ahead, seg_s - x[:, None], np.inf)
        h_ahead = np.where(ahead, seg_v**2 - v[:, None] ** 2 + 2 * o.comfort_decel * d_ahead,
                           np.inf)
        j = np.argmin(h_ahead, axis=1)
        has_curve = np.isfinite(h_ahead[np.arange(n), j])
        cv = curve_speed_row(v, np.where(has_curve, seg_v[np.arange(n), j], v_lim),
                             np.where(has_curve, d_ahead[np.arange(n), j], 0.0),
                             o.comfort_decel, ks)
        A[:, c0], A[:, c0 + 1], A[:, c0 + 2] = vmax.a, vmin.a, np.where(has_curve, cv.a, 0.0)
        B[:, c0], B[:, c0 + 1], B[:, c0 + 2] = vmax.b, vmin.b, np.where(has_curve, cv.b, np.inf)
        clf = clf_row(v, v_ref, u_ref, o.epsilon)
        res = solve_ocbf_batch(u_ref, A, B, clf.a_u, clf.b, o.p_s, veh_cfg.u_min,
                               veh_cfg.u_max)
        u = res.u
        # Row groups active at the solution: the (rows x groups) membership matrix.
        member = np.zeros((c0 + 4, len(GROUPS)), dtype=np.int64)
        member[0, 0] = 1
        member[1:1 + m_lat, 1] = 1
        member[1 + m_lat:c0, 2] = 1
        member[c0:, 3:] = np.eye(4, dtype=np.int64)
        groups = ((res.active | res.unfixable) @ member) > 0
        bits = (groups @ self.bit_weights[:len(GROUPS)]
                + (u <= veh_cfg.u_min + 1e-9) * ACTIVE_BITS["u_min"]
                + (u >= veh_cfg.u_max - 1e-9) * ACTIVE_BITS["u_max"])
        return (u, res.s, res.status, bits, np.where(has_leader, re.h, np.nan), lat_h, v_lim,
                groups)

    def _relaxation(self, s: StepInput, rows, ri: np.ndarray, pj: np.ndarray, sig: np.ndarray,
                    new: np.ndarray) -> np.ndarray:
        """Entry relaxation sigma of the active lateral rows ``ri`` (stored ``sig``),
        computed where the pair is ``new`` (set when a CAV gets a new predecessor)."""
        o = self.sc.ocbf
        if new.any():
            rn, pn = ri[new], pj[new]
            vi, slot = s.veh[rows.veh[rn]], rows.slot[rn]
            fresh = lateral_entry_relaxation(*_lateral_args(s, rows, rn, pn), s.a[rows.veh[pn]],
                                             o.phi, self.delta, o.k, o.k_feas, o.entry_brake,
                                             o.scale_delta)
            self.sigma[vi, slot] = fresh
            self.sigma_pred[vi, slot] = s.veh[rows.veh[pn]]
            np.maximum.at(self.max_sigma, vi, fresh)
            sig = sig.copy()
            sig[new] = fresh
        return sig

    # -- results -----------------------------------------------------------------------------
    def vehicle_columns(self) -> dict[str, np.ndarray]:
        """Per-vehicle columns: the reference next to the realised figures."""
        c = self.coord
        return {
            "ref_travel_time_s": c.entry_tf,
            "ref_cost": c.entry_cost,
            "ref_energy": c.entry_cost - c.beta * c.entry_tf,
            "ref_length_m": c.entry_L,
            "replans": c.replans,
            "infeasible_steps": self.infeasible,
            "entry_relaxation_m": self.max_sigma,
            "admission_holds": self.held,
        }

    def summary(self) -> dict[str, Any]:
        frac = self.infeasible_steps / self.controlled_steps if self.controlled_steps else 0.0
        out: dict[str, Any] = {
            "controlled_steps": self.controlled_steps,
            "infeasible_qp_steps": self.infeasible_steps,
            "infeasible_fraction": frac,
            "beta": self.coord.beta,
            "replans": int(self.coord.replans.sum()),
            "admission_holds": self.admission_holds,
        }
        xs = np.concatenate(self.infeasible_x) if self.infeasible_x else np.zeros(0)
        q = np.percentile(xs, [0, 50, 100]) if len(xs) else [np.nan] * 3
        o = self.sc.ocbf
        out.update(infeasible_x_min_m=float(q[0]), infeasible_x_median_m=float(q[1]),
                   infeasible_x_max_m=float(q[2]),
                   robust_margin_m=self.robust_margin, sampling_margin_m=o.sampling_margin_m,
                   infeasible_vehicles=int(np.count_nonzero(self.infeasible)))
        for k, val in self.infeasible_by_constraint.items():
            out[f"infeasible_with_{k}"] = val
        return out


def _lateral_args(s: StepInput, rows, ri: np.ndarray, pj: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(d_i, d_j, x_i, L_ik, v_i, v_j)`` of lateral rows ``ri`` against predecessors ``pj``."""
    vi_r, vj_r = rows.veh[ri], rows.veh[pj]
    return rows.d[ri], rows.d[pj], s.x[vi_r], rows.L[ri], s.v[vi_r], s.v[vj_r]


def _columns(cols: tuple[np.ndarray, np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
    """The step columns of :func:`ocbf_traffic.kernel.step_columns` by name."""
    block, qp_status, active = cols
    return {**dict(zip(_FLOAT_COLUMNS, block, strict=True)), "qp_status": qp_status,
            "active_constraints": active}
