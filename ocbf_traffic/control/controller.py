"""The OCBF controller: per step, one QP per CAV in the CZ, all solved as one batch.

    min  1/2 (u - u_ref)^2 + 1/2 p_s s^2
    s.t. CLF       2(v - v*)(u - u*) + eps (v - v*)^2 <= s
         rear-end  phi u <= v_ip - v + k b_re
         lateral   (phi x / L_k) u <= v_j - v - (phi / L_k) v^2 [- delta v / L_k] + k b_lat,k
         speed     u <= k (v_lim - v),  -u <= k (v - v_min)
         comfort   2 v u <= -2 a_c v + k (v_c^2 - v^2 + 2 a_c d)   (next slower curve)
         bounds    u_min <= u <= u_max

(design brief sect. 5). An infeasible QP is counted for that vehicle and step and resolved
by :func:`ocbf_traffic.control.qp.fallback_control` (the control within the bounds that
minimises the largest normalised CBF violation).

Per step the controller asks the coordinator for the relations and references, then one
compiled kernel (:func:`ocbf_step`) builds every CAV's rows (:func:`ocbf_traffic.control.
barriers.ocbf_rows`), its CLF row and solves the QPs (:func:`ocbf_traffic.control.qp.
solve_exact`); the admission check at the CZ entry and the entry relaxation of new lateral
pairs are compiled loops too.

The compiled loops share a handful of named tables: the step's :class:`~ocbf_traffic.
control.barriers.StepVehicles`, the :class:`~ocbf_traffic.control.barriers.CAVs` whose QPs it
solves, the CP rows (:class:`~ocbf_traffic.control.barriers.ConflictRows`), the active
lateral pairs (:class:`~ocbf_traffic.control.barriers.LateralPairs`), the QP batch and its
solution (:class:`~ocbf_traffic.control.qp.QPBatch`, :class:`~ocbf_traffic.control.qp.
QPSolution`); the run's constants (:class:`Relaxation`, :class:`YieldGeometry`,
:class:`Counts`, :class:`Entries`, ...) travel in one :class:`ControlArgs`.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.experimental import structref
from numba.extending import intrinsic
from numpy.typing import NDArray

from ocbf_traffic.control.barriers import (
    ROW_PARAMS,
    YIELD_MARGIN_M,
    CAVs,
    ConflictRows,
    LateralCBF,
    LateralPairs,
    SpeedLimits,
    StepVehicles,
    clf,
    entry_relaxation,
    lateral,
    ocbf_rows_h,
)
from ocbf_traffic.control.coordinator import (
    Coordinator,
    cycles_broken,
    fifo_cp,
    fifo_entry,
    new_commits,
    physics_overrides,
    relations,
    store_plans,
    track,
)
from ocbf_traffic.control.interface import Commands, StepColumns, StepInput
from ocbf_traffic.control.noise import robust_margin
from ocbf_traffic.control.optimal import reference
from ocbf_traffic.control.qp import (
    Adaptive,
    QPBatch,
    QPStatus,
    new_solution,
    solve_adaptive,
    solve_exact,
    solve_ocbf_batch,
)
from ocbf_traffic.kernel_args import ArgsProxy, ArgsType
from ocbf_traffic.scenario.config import Scenario
from ocbf_traffic.scenario.demand import entry_gap
from ocbf_traffic.sim.geometry import Geometry, speed_limit
from ocbf_traffic.sim.traffic import PathTable

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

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

    def __init__(self, sc: Scenario, geom: Geometry, table: PathTable, demand: pd.DataFrame,
                 admit: bool = True, is_cav: np.ndarray | None = None):
        """``admit``: hold CAVs inserted at their CZ entry outside their rear-end safe set
        (:meth:`admission`; the generated demand). A route file's vehicles reach the CZ
        under SUMO with the CAV's headway and are never held."""
        self.sc = sc
        self.admit = admit
        self.table = table
        n = len(demand)
        self.coord = self._coordinator(n, is_cav)
        self.infeasible = np.zeros(n, dtype=np.int64)  # per vehicle (its pass)
        self.closed_infeasible = 0  # earlier passes with infeasible steps (new_passes)
        # The CBFs' standstill distance: delta, a margin for the inter-sampling effect and
        # the robust margin when sensing or actuation is noisy (0 without noise).
        self.robust_margin = robust_margin(sc.noise, sc.ocbf.phi, sc.dt)
        self.delta = sc.ocbf.delta + sc.ocbf.sampling_margin_m + self.robust_margin
        self.infeasible_x: list[np.ndarray] = []  # where infeasible QPs happened
        paths = demand["path"] if admit else [table.names[0]] * n
        self.veh_path = np.array([table.code[p] for p in paths], dtype=np.int64)
        self.entry_lane_code = np.array([table.lane_code[geom.paths[p].entry_lane]
                                         for p in paths], dtype=np.int64)
        # A writable copy: a read-only array would be a second kernel signature (compiled
        # inside the timed loop).
        self.depart_v = demand["depart_speed_mps"].to_numpy(float, copy=True)
        self.pending: list[int] = []  # held at the CZ entry, in schedule order
        self.admission_holds = 0
        self.held = np.zeros(n, dtype=np.int64)
        # Entry relaxation sigma per (vehicle, CP slot), set when its predecessor pair forms.
        self.sigma = np.zeros((n, table.max_cps))
        self.sigma_pred = np.full((n, table.max_cps), -1, dtype=np.int64)
        self.max_sigma = np.zeros(n)
        #: Time spent in the coordinator (entries, exits, relations, the order), for the
        #: runner's cost split; the rest of :meth:`step` is :func:`control_step` (the
        #: references and re-plans, the QPs).
        self.coordinator_ns = 0
        self.limits = speed_limit_segments(sc, geom, table)
        yields = self._yield_codes(is_cav)
        self.step_params, self.relax_params = self._params(yields)
        self.cps = YieldGeometry(np.array(table.cps.clear, dtype=float),
                                  np.array(table.cps.touch, dtype=float), yields)
        self.bit_weights = np.array([ACTIVE_BITS[k] for k in (*GROUPS, "u_min", "u_max")])
        # vehicle.u_min over the path position: each CAV's braking limit (lower control
        # bound, stopping row, fallback) at its own x (a number: one breakpoint)
        prof = sc.vehicle.u_min_profile
        self.umin = np.array([prof.x, prof.y], dtype=float)
        self.pacbf = sc.ocbf.cbf == "pacbf"
        # What the compiled step counts (TALLY), and the largest applied PACBF penalty.
        self.tally = np.zeros(len(TALLY), dtype=np.int64)
        self.p_top_max = np.array([float(sc.ocbf.k)])
        self._control = self._control_args()
        self._exact = sc.ocbf.qp_solver == "exact"
        self._load_kernels()

    def _coordinator(self, n: int, is_cav: np.ndarray | None) -> Coordinator:
        """The run's coordinator over ``n`` demand vehicles."""
        sc, veh = self.sc, self.sc.vehicle
        o = sc.ocbf
        policy = fifo_entry if o.sequencing == "fifo_entry" else fifo_cp(veh.v_max)
        # -1 cm: rounding of a position near the entry (a route file's vehicle is located
        # upstream of it, and enters when it gets there)
        # The coordinator needs one braking limit (beta, the HDVs' braking): with a u_min
        # profile the weakest one, which every stretch of the road allows.
        return Coordinator(self.table, n, alpha=sc.ocbf.alpha, u_min=veh.u_min_weakest,
                           u_max=veh.u_max, policy=policy,
                           entry_x=-math.inf if self.admit else -0.01, is_cav=is_cav,
                           occupied_m=veh.length_m + 2.0, commit_decel=o.comfort_decel,
                           dr_depth=o.dr_depth if o.sequencing == "dr" else 0,
                           dr_phi=o.phi, dr_delta=o.delta,
                           dr_min_gain_s=o.dr_min_gain_s)

    def _yield_codes(self, is_cav: np.ndarray | None) -> np.ndarray:
        """Per CP code: 1 where a CAV that counts on being let in must be able to stop
        (:func:`yield_points`): every CP ordered by its junction's order, not the pure merges
        ordered by nominal arrival at the point (coordinator.arrival_points, only without
        HDVs), where the lateral row alone orders the merge; 0 at the padding code."""
        mixed = is_cav is not None and not np.all(is_cav)
        yields = (np.ones(len(self.table.cps.clear)) if mixed
                  else (~self.coord.cp_arrival).astype(float))
        yields[-1] = 0.0  # the padding code
        return yields

    def _params(self, yields: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The kernels' parameter vectors, by the names their layouts list: the step's
        (:data:`ROW_PARAMS` then :data:`QP_PARAMS`) and the relaxation's
        (:data:`RELAX_PARAMS`)."""
        o, veh = self.sc.ocbf, self.sc.vehicle
        params = {"phi": o.phi, "delta": self.delta, "k": o.k, "k_speed": o.k_speed,
                  "k_feas": o.k_feas, "scale_delta": o.scale_delta,
                  "feasibility": o.feasibility_constraint,
                  # the stopping-distance row's reaction time: one step; where a leader
                  # may stop abruptly (an HDV, or a CAV yielding at a point), the CAV's
                  # full headway phi, so that it can stop behind it and still keep its
                  # rear-end margin
                  "phi_s": o.phi if yields.any() else self.sc.dt,
                  "comfort_decel": o.comfort_decel, "v_max": veh.v_max,
                  "v_min": veh.v_min, "m_lat": self.table.max_cps, "dt": self.sc.dt,
                  "epsilon": o.epsilon,
                  "p_s": o.p_s, "u_max": veh.u_max,
                  "entry_brake": o.entry_brake, "pacbf": o.cbf == "pacbf",
                  "pacbf_p_max": o.pacbf_p_max, "pacbf_w_p": o.pacbf_w_p,
                  "late_merge_relaxation": o.late_merge_relaxation, "length": veh.length_m}
        return (np.array([float(params[k]) for k in (*ROW_PARAMS, *QP_PARAMS)]),
                np.array([float(params[k]) for k in RELAX_PARAMS]))

    def _control_args(self) -> ControlArgs:
        """The run-constant arguments of the compiled step (:data:`CONTROL_ARGS`) as one
        object: the same arrays as the controller's and the coordinator's attributes,
        updated in place, never replaced."""
        o, c, tb = self.sc.ocbf, self.coord, self.table
        return ControlArgs(
            tb.lanes.exit_m, float(o.replan_tol_mps), c.beta, c.ref, c.replans,
            Relaxation(self.sigma, self.sigma_pred, self.max_sigma), self.relax_params,
            self.cps, o.entry_relaxation, self.limits, self.step_params, self.bit_weights,
            self.umin, Counts(self.infeasible, self.tally, self.p_top_max),
            Entries(self.veh_path, self.entry_lane_code, self.depart_v, tb.lanes.offsets, tb.join),
            # the gap to a vehicle that may be anywhere downstream: with a u_min profile
            # the weakest braking (the generator's spacing assumes the same)
            EntryGap(float(o.phi), float(o.delta), float(o.k),
                     float(self.sc.vehicle.u_min_weakest)))

    def _load_kernels(self) -> None:
        """Load (or compile) the kernels :meth:`step` and :meth:`admission` call from Python
        on this run's path, with the step arrays' types (no vehicle), before the loop."""
        e_f, e_i = np.zeros(0), np.zeros(0, np.int64)
        if self.admit:
            admission_of(e_i, e_i.copy(), e_i, e_i, e_f, e_f, self._control)
        if self._exact:
            coordinate_control(0.0, e_f, e_f, e_f, e_i, e_i, e_i, self.coord._tables,
                               self._control)
            return
        rows_i, rows_f = np.zeros((5, 0), np.int64), np.zeros((3, 0))
        qp, _, cavs, margins, _ = control_rows(0.0, e_f, e_f, e_f, e_i, e_i, e_i, e_i, e_f,
                                               rows_i, rows_f, self._control)
        none = np.zeros(qp.A.shape, dtype=np.bool_)
        batch_columns(e_f, e_f, e_i, none, none, e_f, cavs, margins, e_f, e_i, self._control)

    # -- admission at the CZ entry ----------------------------------------------------------
    def admission(self, s: StepInput) -> tuple[np.ndarray, np.ndarray]:
        """Hold CAVs that SUMO inserted outside their rear-end safe set; release held ones.

        The schedule keeps an entry headway that assumes the leader holds its entry speed; a
        leader that slowed down (yielding at a merge) can leave less. Such a CAV waits
        upstream of the CZ entry, in schedule order per entry lane, until the gap to the last
        vehicle on its entry lane is ``phi*v + delta`` plus what maximal braking needs
        (:func:`ocbf_traffic.scenario.demand.entry_gap`). Returns (positions in the step arrays to
        take out of the network now, demand indices to insert now).
        """
        c = self.coord
        if not self.admit or not (self.pending or s.departed):
            # Generated vehicles enter the CZ at their first sight, the step SUMO inserts
            # them (a departure): without one and nobody held, there is nobody to check.
            return _NO_ROWS, _NO_ROWS
        new = np.flatnonzero((c.status[s.veh] == 0) & c.is_cav[s.veh])  # HDVs: SUMO's
        if not self.pending and not len(new):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        cand = list(self.pending) + s.veh[new].tolist()
        cand_pos = np.concatenate((np.full(len(self.pending), -1, np.int64), new))
        hold, ready = admission_of(np.array(cand, np.int64), cand_pos, s.path, s.lane, s.x,
                                   s.v, self._control)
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
        cmd = self._step_exact(s) if self._exact else self._step_batch_cmd(s)
        cmd.yields = self._yields(s, cmd.pos)
        return cmd

    def _yields(self, s: StepInput, cav: np.ndarray) -> list[tuple[str, str]]:
        """(HDV, CAV) id pairs of this step: the CAV stands and waits for that HDV at a
        point it can still stop before (:func:`~ocbf_traffic.control.coordinator.yielding`)."""
        if not len(cav):
            return []
        to = self.coord.yield_to[s.veh[cav]]
        if not (to >= 0).any():
            return []
        where = {int(q): i for i, q in enumerate(s.veh.tolist())}
        ids = s.ids
        return [(ids[where[h]], ids[i]) for i, h in zip(cav.tolist(), to.tolist(), strict=True)
                if h >= 0 and h in where]

    def _step_batch_cmd(self, s: StepInput) -> Commands:
        t0 = time.perf_counter_ns()
        entered, exited, rel = self.coord.update(s.time, s.veh, s.path, s.lane, s.x, s.v)
        self.coordinator_ns += time.perf_counter_ns() - t0
        ids = s.ids
        take = [ids[i] for i in entered] if len(entered) else []
        release = [ids[i] for i in exited] if len(exited) else []
        cav = rel.cavs
        if not len(cav):
            return Commands(take, release, cav, np.zeros(0), _columns(_no_columns(len(ids))))
        bad_before = self.tally[1]
        u, block, ints = self._step_batch(s, rel)
        if self.tally[1] != bad_before:  # infeasible QPs this step: where they were
            self.infeasible_x.append(s.x[cav][ints[0][cav] != QPStatus.SOLVED])
        return Commands(take, release, cav, u, _columns((block, ints)))

    def _step_exact(self, s: StepInput) -> Commands:
        """:meth:`step` with the exact solver: the coordinator's part and the QPs in one
        compiled call (:func:`coordinate_control`), its time split between
        :attr:`coordinator_ns` and the rest by the cycles it counted in each."""
        bad_before = self.tally[1]
        t0 = time.perf_counter_ns()
        idx, ne, nx, nc, u, block, ints, ok_plan, ok_ref, ok_qp, part = coordinate_control(
            float(s.time), s.x, s.v, s.a, s.path, s.veh, s.lane, self.coord._tables,
            self._control)
        self.coordinator_ns += int((time.perf_counter_ns() - t0) * part)
        ids = s.ids
        if not ok_plan:  # an entering CAV's plan rejected its input: named (raises)
            e = idx[:ne]
            self.coord.plan_error(s.x[e], s.v[e], self.table.lanes.exit_m[s.path[e]])
        c = ne + nx
        cav = idx[c:c + nc]
        if not ok_ref:
            self._replan_error(s, cav)
        if not ok_qp:
            raise ValueError(_bad_input(s, cav, idx[c + nc:], block[0][cav], block[2][cav]))
        take = [ids[i] for i in idx[:ne].tolist()] if ne else []
        release = [ids[i] for i in idx[ne:c].tolist()] if nx else []
        if self.tally[1] != bad_before:  # infeasible QPs this step: where they were
            self.infeasible_x.append(s.x[cav][ints[0][cav] != QPStatus.SOLVED])
        return Commands(take, release, cav, u, _columns((block, ints)))

    def _replan_error(self, s: StepInput, cav: np.ndarray) -> None:
        """A re-plan's input was rejected: the planner names the bad value (raises)."""
        o, tb = self.sc.ocbf, self.table
        self.coord.track(s.time, s.veh[cav], s.x[cav], s.v[cav], tb.lanes.exit_m[s.path[cav]],
                         o.replan_tol_mps)

    def _step_batch(self, s: StepInput, rel) -> tuple:
        """The step columns and controls of :func:`control_step` with every CAV's QP solved
        by :func:`ocbf_traffic.control.qp.solve_ocbf_batch` (``ocbf.qp_solver``, e.g. piqp)
        as one batch, on the rows of :func:`control_rows` (the exact path's rows), counted
        by :func:`batch_columns` as the exact path counts. Returns ``(u, block, ints)``."""
        o = self.sc.ocbf
        cav = rel.cavs
        qp, H, cavs, margins, ok_ref = control_rows(
            float(s.time), s.x, s.v, s.a, s.path, s.veh, cav, rel.leader, rel.gap,
            rel.rows_i, rel.rows_f, self._control)
        adaptive = None
        if self.pacbf:
            m_lat = int(self.table.max_cps)
            adaptive = Adaptive(H=H, n_ad=1 + 2 * m_lat, p_star=pacbf_targets(
                int(qp.A.shape[1]), m_lat, float(o.k), float(o.k_feas)), p_max=o.pacbf_p_max,
                w_p=o.pacbf_w_p)
        try:
            res = solve_ocbf_batch(cavs.u_ref, qp.A, qp.B, qp.c_u, qp.c_b, o.p_s, cavs.u_lo,
                                   float(self.sc.vehicle.u_max), method=o.qp_solver,
                                   adaptive=adaptive)
        except ValueError:  # a non-finite input: named as the exact path does
            if not ok_ref:
                self._replan_error(s, cav)
            raise ValueError(_bad_input(s, cav, rel.leader, cavs.u_ref, cavs.v_ref)) from None
        if not ok_ref:
            self._replan_error(s, cav)
        p_top = res.p_top if res.p_top is not None else np.full(len(cav), float(o.k))
        block, ints = batch_columns(res.u, res.s, res.status, res.active, res.unfixable, p_top,
                                    cavs, margins, s.v, s.veh, self._control)
        return res.u, block, ints

    def passes_back(self, qs: np.ndarray) -> None:
        """Vehicles ``qs`` (demand indices) came back into their zone straight on from their
        last pass's exit: the coordinator releases them (its
        :meth:`~ocbf_traffic.control.coordinator.Coordinator.passes_back`)."""
        self.coord.passes_back(qs)

    def new_passes(self, qs: np.ndarray) -> dict[str, np.ndarray]:
        """Vehicles ``qs`` (demand indices) start a pass in another zone: returns the
        :meth:`vehicle_columns` of the passes they end, which start anew (the coordinator's
        :meth:`~ocbf_traffic.control.coordinator.Coordinator.new_passes`)."""
        out = {k: np.array(v[qs]) for k, v in self.vehicle_columns().items()}
        self.closed_infeasible += int(np.count_nonzero(self.infeasible[qs]))
        self.infeasible[qs] = 0
        self.max_sigma[qs] = 0.0
        self.held[qs] = 0
        self.sigma[qs] = 0.0
        self.sigma_pred[qs] = -1
        self.coord.new_passes(qs)
        return out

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
            # DR (ocbf.sequencing = "dr"; 0 under FIFO): the delay its model predicts the
            # vehicle took from being passed, how often, and how far it moved up at entry
            "reorder_delay_s": c.seq.delay,
            "times_passed": c.seq.passed,
            "places_moved_up": c.seq.moved,
        }

    def summary(self) -> dict[str, Any]:
        controlled, infeasible = int(self.tally[0]), int(self.tally[1])
        frac = infeasible / controlled if controlled else 0.0
        out: dict[str, Any] = {
            "controlled_steps": controlled,
            "infeasible_qp_steps": infeasible,
            "infeasible_fraction": frac,
            # feasible by the braking cap of the lateral rows (barriers.braking_cap)
            "lateral_capped_steps": int(self.tally[-1]),
            "lateral_capped_fraction": int(self.tally[-1]) / controlled if controlled else 0.0,
            "beta": self.coord.beta,
            "replans": int(self.coord.replans.sum()),
            "admission_holds": self.admission_holds,
            # how often the crossing order gave way to physics (coordinator.commit_order)
            "order_physics_overrides": int(physics_overrides(self.coord.commits)),
            "order_cycles_broken": int(cycles_broken(self.coord.commits)),
            "dr_arrivals_searched": int(self.coord.seq.tally[0]),
            "dr_reorders": int(self.coord.seq.tally[1]),
        }
        xs = np.concatenate(self.infeasible_x) if self.infeasible_x else np.zeros(0)
        q = np.percentile(xs, [0, 50, 100]) if len(xs) else [np.nan] * 3
        o = self.sc.ocbf
        out.update(infeasible_x_min_m=float(q[0]), infeasible_x_median_m=float(q[1]),
                   infeasible_x_max_m=float(q[2]),
                   robust_margin_m=self.robust_margin, sampling_margin_m=o.sampling_margin_m,
                   infeasible_vehicles=int(np.count_nonzero(self.infeasible))
                   + self.closed_infeasible)
        for k in ACTIVE_BITS:  # the control bounds are never a QP's infeasible group
            out[f"infeasible_with_{k}"] = (int(self.tally[3 + GROUPS.index(k)]) if k in GROUPS
                                           else 0)
        veh = self.sc.vehicle
        if isinstance(veh.u_min, str):  # a profile (a number: summaries as they were)
            out.update(u_min_profile=veh.u_min, u_min_weakest_mps2=veh.u_min_weakest,
                       u_min_strongest_mps2=min(veh.u_min_profile.y))
        if o.cbf == "pacbf":  # only then: hocbf summaries stay as they were
            out.update(pacbf_relaxed_steps=int(self.tally[2]),
                       pacbf_p_max_applied=float(self.p_top_max[0]))
        return out


def _bad_input(s: StepInput, cav: np.ndarray, leader: np.ndarray, u_ref: np.ndarray,
               v_ref: np.ndarray) -> str:
    """Name the first non-finite value that made a CAV's QP unsolvable (``cav``: their
    positions in the step arrays, ``leader`` per CAV or -1)."""
    lead = leader[leader >= 0]
    for name, values, where in (("speed", s.v[cav], cav), ("position", s.x[cav], cav),
                                ("acceleration", s.a[cav], cav), ("u_ref", u_ref, cav),
                                ("v_ref", v_ref, cav), ("leader speed", s.v[lead], lead),
                                ("leader acceleration", s.a[lead], lead)):
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            return (f"OCBF step at t = {s.time:g} s: {name} of {s.ids[where[bad[0]]]} is "
                    f"{values[bad[0]]!r}; the QP needs finite values")
    return f"OCBF step at t = {s.time:g} s: a QP row is not finite (a degenerate CP distance?)"


_NO_ROWS = np.zeros(0, np.int64)
_NO_ROWS.setflags(write=False)  # shared: nobody may write into it
_BLOCK_NAMES = (_FLOAT_COLUMNS, ("qp_status", "active_constraints"))


def _columns(blocks: tuple[np.ndarray, np.ndarray]) -> StepColumns:
    """The step columns of :func:`step_columns` by name, kept as their blocks."""
    return StepColumns(_BLOCK_NAMES, blocks)


def _no_columns(n_all: int) -> tuple[np.ndarray, np.ndarray]:
    """The step columns of a step without CAVs: :func:`step_columns` of nobody."""
    ints = np.zeros((2, n_all), dtype=np.int64)
    ints[0] = -1
    return np.full((len(_FLOAT_COLUMNS), n_all), np.nan), ints


def speed_limit_segments(sc: Scenario, geom: Geometry, table: PathTable) -> SpeedLimits:
    """The speed-limit segments of every path of ``table``, padded (start and end inf, the
    limit ``vehicle.v_max``): the limit each lane has in SUMO (:func:`ocbf_traffic.sim.
    geometry.speed_limit`, as the session sets them)."""
    veh = sc.vehicle
    segs = [geom.paths[n].speed_limits for n in table.names]
    shape = (len(segs), max(len(p) for p in segs))
    start, end, limit = np.full(shape, np.inf), np.full(shape, np.inf), np.full(shape, np.inf)
    limit[:] = veh.v_max
    for i, p in enumerate(segs):
        for j, (a, b, v) in enumerate(p):
            start[i, j], end[i, j] = a, b
            limit[i, j] = speed_limit(v, geom.design_speed, veh.v_max, sc.lane_speeds)
    return SpeedLimits(start, end, limit)


# --- compiled loops --------------------------------------------------------------------------

#: Layout of the parameter vector of :func:`ocbf_step` after :data:`ROW_PARAMS` (the
#: braking limit is per CAV: :attr:`CAVs.u_lo`).
QP_PARAMS = ("epsilon", "p_s", "u_max", "pacbf", "pacbf_p_max", "pacbf_w_p")

#: Row groups of :func:`ocbf_step`'s ``groups`` output and ``weights`` input, in order.
GROUPS = ("rear_end", "lateral", "lateral_feasibility", "speed_max", "speed_min", "comfort",
          "stopping")

#: What :func:`tally_step` counts over the run: vehicle-steps controlled, infeasible, with
#: a PACBF penalty above its target, the infeasible ones with a row of each group, then
#: those with a lateral row capped at the hardest braking (:func:`~ocbf_traffic.control.
#: barriers.braking_cap`).
TALLY = ("controlled", "infeasible", "pacbf_relaxed", *(f"infeasible_{g}" for g in GROUPS),
         "lateral_capped")

#: A lateral pair counts as formed at the CZ entry while one of the two is at most this far
#: past its own entry (m): about a second at the design speeds.
ENTRY_PAIR_M = 20.0

#: Layout of the parameter vector of :func:`relax_pairs` and :func:`yield_points`.
RELAX_PARAMS = ("phi", "delta", "k", "k_feas", "entry_brake", "scale_delta",
                "late_merge_relaxation", "length", "dt")

#: Slower than this (m/s) a predecessor at a crossing counts as standing there
#: (:func:`yield_points`): the prediction's floor.
STANDING_V = 0.1


# The run's tables (fields of ControlArgs; the step's are in barriers and qp).


class Relaxation(NamedTuple):
    """The entry relaxations stored per (vehicle, CP slot) when the vehicle's lateral pair
    at that CP forms, kept while the pair keeps its predecessor (``n_demand`` vehicles,
    ``max_cps`` slots)."""

    sigma: FloatArray    #: (n_demand, max_cps) the pair's relaxation, m
    pred: IntArray       #: (n_demand, max_cps) the predecessor it is for (demand index), -1
    largest: FloatArray  #: (n_demand,) the vehicle's largest relaxation so far, m


class YieldGeometry(NamedTuple):
    """What the yield points need per CP code (the last code: the padding)."""

    clear: FloatArray   #: the crossing's clearance, m (NaN: a merge)
    touch: FloatArray   #: how far before the point two cars can first touch, m
    yields: FloatArray  #: 1 where a CAV that counts on being let in must be able to stop


class Counts(NamedTuple):
    """What the run's QPs add up to, counted in place by :func:`tally_step`."""

    infeasible: IntArray   #: (n_demand,) the vehicle's infeasible steps
    tally: IntArray        #: (len(TALLY),) the run's counts, :data:`TALLY`
    p_top_max: FloatArray  #: (1,) the largest PACBF penalty applied, 1/s


class Entries(NamedTuple):
    """Where each vehicle of the demand enters the CZ, and the lanes' layout
    (:func:`admission`)."""

    path: IntArray        #: (n_demand,) the vehicle's path code
    lane: IntArray        #: (n_demand,) its entry lane's code
    depart_v: FloatArray  #: (n_demand,) its departure speed, m/s
    offsets: FloatArray   #: (n_paths, n_lanes + 1) :attr:`PathTable.offsets`, m
    join: FloatArray      #: (n_paths, n_paths, n_lanes + 1) :attr:`PathTable.join`, m


class EntryGap(NamedTuple):
    """The constants of the gap a CAV needs at its CZ entry
    (:func:`ocbf_traffic.scenario.demand.entry_gap`)."""

    phi: float    #: the rear-end safe distance's reaction time, s
    delta: float  #: its standstill distance, m
    k: float      #: the rear-end CBF's class-K gain, 1/s
    u_min: float  #: the braking the gap assumes, m/s^2


#: Fields of :class:`ControlArgs`: the run-constant arguments of :func:`control_step`,
#: :func:`control_rows` and :func:`admission_of`.
CONTROL_ARGS = ("exit_m", "tol", "beta", "ref", "replans", "relaxation", "relax_params",
                "cps", "relax", "limits", "params", "weights", "umin", "counts", "entries",
                "entry_gap")


@structref.register
class ControlArgsType(ArgsType):
    """numba's type of :class:`ControlArgs`."""


class ControlArgs(ArgsProxy):
    """The run-constant arguments of the controller's kernels (:data:`CONTROL_ARGS`) as
    one object (:mod:`ocbf_traffic.kernel_args`): ``exit_m`` per path, the re-plan
    tolerance ``tol`` (m/s), the coordinator's ``beta``, references ``ref`` (rows
    ``REF_ROWS``) and ``replans``, the :class:`Relaxation`, the :data:`RELAX_PARAMS`, the
    :class:`YieldGeometry` ``cps``, whether pairs are ``relax``-ed, the
    :class:`~ocbf_traffic.control.barriers.SpeedLimits`, the step's ``params``
    (:data:`ROW_PARAMS` then :data:`QP_PARAMS`), the active-constraint ``weights`` (those of
    :data:`GROUPS`, then ``u_min`` and ``u_max``), the ``vehicle.u_min`` profile ``umin``
    (rows x, u_min), the :class:`Counts`, the :class:`Entries` and the :class:`EntryGap`."""

    FIELDS = CONTROL_ARGS


structref.define_proxy(ControlArgs, ControlArgsType, CONTROL_ARGS)


@njit(cache=True)
def _new_control_args(*args):
    """A :class:`ControlArgs` from its fields (cached: :mod:`ocbf_traffic.kernel_args`)."""
    return ControlArgs(*args)


ControlArgs.build = staticmethod(_new_control_args)


@intrinsic
def _cycles(typingctx):
    """The CPU's cycle counter (``llvm.readcyclecounter``: the TSC on x86; 0 where there
    is none), for the time split inside :func:`coordinate_control`."""
    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])
    return types.int64(), codegen


@njit(cache=True)
def coordinate_control(t, x, v, a, path, veh, lane, rc, c):
    """One step of the exact path in one call: the coordinator's relations
    (:func:`ocbf_traffic.control.coordinator.relations`, ``rc`` its
    :class:`~ocbf_traffic.control.coordinator.RelationsArgs`), the entering CAVs'
    references (:func:`~ocbf_traffic.control.coordinator.store_plans`) and
    :func:`control_step` (``c``: :class:`ControlArgs`). Returns ``(idx, ne, nx, nc, u, block,
    ints, ok_plan, ok_ref, ok_qp, part)``: ``idx``, ``ne``, ``nx``, ``nc`` as
    :func:`~ocbf_traffic.control.coordinator.relations` returns them, then what
    :func:`control_step` returns (no CAV: its columns of nobody), ``ok_plan`` False (and
    nothing after it done) if a plan rejected its input, ``part`` the share of the call's
    cycles spent before the QP step (0.5 without a cycle counter)."""
    c0 = _cycles()
    idx, ne, nx, nc, rows_i, rows_f, gap = relations(t, x, v, path, veh, lane, rc)
    if ne:
        e = idx[:ne]
        if not store_plans(t, veh[e], x[e], v[e], c.exit_m[path[e]], c.beta, c.ref, True):
            return (idx, ne, nx, nc, np.zeros(0), np.zeros((len(_FLOAT_COLUMNS), 0)),
                    np.zeros((2, 0), np.int64), False, True, True, 0.5)
    c1 = _cycles()
    k = ne + nx
    u, block, ints, ok_ref, ok_qp = control_step(t, StepVehicles(x, v, a, path, veh),
                                                 idx[k:k + nc], idx[k + nc:], gap, rows_i,
                                                 rows_f, c)
    c2 = _cycles()
    part = (c1 - c0) / (c2 - c0) if c2 > c0 else 0.5
    return idx, ne, nx, nc, u, block, ints, True, ok_ref, ok_qp, part


@njit(cache=True)
def control_step(t, veh, cav, leader, gap, rows_i, rows_f, c):
    """One step of :meth:`OCBFController.step` after the coordinator's relations, in one
    call, with the exact solver: :func:`step_inputs`, the QPs (:func:`ocbf_step`), the step
    columns (:func:`step_columns`) and the run's counts (:func:`tally_step`, in place).

    ``veh``: the step's :class:`~ocbf_traffic.control.barriers.StepVehicles`; ``cav``,
    ``leader``, ``gap``: the CAVs' positions in the step arrays, their leaders' (-1: none)
    and gaps; ``rows_i``, ``rows_f``: the CP rows packed as :class:`ocbf_traffic.control.
    coordinator.Relations` holds them (:func:`conflict_rows`); ``c``: :class:`ControlArgs`.
    Returns ``(u, block, ints, ok_ref, ok_qp)`` (the step columns: :func:`step_columns`);
    ``ok_ref`` is False if a re-plan's input was rejected (nothing of it stored: the caller
    re-runs :meth:`Coordinator.track` to name it), ``ok_qp`` if a QP row was not finite
    (nothing is counted then)."""
    rows = conflict_rows(rows_i, rows_f)
    cavs, pairs, ok_ref = step_inputs(t, veh, cav, leader, gap, rows, c)
    sol, margins, bits, p_top, groups, ok_qp = ocbf_step(veh, cavs, rows, pairs, c.limits,
                                                         c.params, c.weights)
    block, ints = step_columns(veh.x.shape[0], cavs, margins, veh.v, sol.u, sol.s,
                               sol.status, bits)
    if ok_ref and ok_qp:
        tally_step(cav, veh.veh, sol.status, groups, p_top, margins.capped, c.params,
                   c.counts)
    return sol.u, block, ints, ok_ref, ok_qp


@njit(cache=True)
def control_rows(t, x, v, a, path, veh, cav, leader, gap, rows_i, rows_f, c):
    """:func:`control_step` up to the QPs, for another solver (``ocbf.qp_solver =
    "piqp"``): :func:`step_inputs` and :func:`qp_rows` (the step arrays ``x``, ``v``, ``a``,
    ``path``, ``veh`` as :class:`~ocbf_traffic.control.barriers.StepVehicles` holds them).
    Returns ``(qp, H, cavs, margins, ok_ref)``."""
    vehicles = StepVehicles(x, v, a, path, veh)
    rows = conflict_rows(rows_i, rows_f)
    cavs, pairs, ok_ref = step_inputs(t, vehicles, cav, leader, gap, rows, c)
    qp, H, margins = qp_rows(vehicles, cavs, rows, pairs, c.limits, c.params)
    return qp, H, cavs, margins, ok_ref


@njit(cache=True)
def batch_columns(u, s, status, active, unfixable, p_top, cavs, margins, v_all, veh_all, c):
    """:func:`control_step` after the QPs, for another solver: the step columns
    (:func:`step_columns`, the groups and bits by :func:`batch_bits`) of the batch solver's
    ``u``, ``s``, ``status``, ``active``, ``unfixable`` and ``p_top`` (:class:`~ocbf_traffic.
    control.qp.QPBatchResult`), counted by :func:`tally_step`. Returns ``(block, ints)``."""
    status, bits, groups = batch_bits(u, status, active, unfixable, cavs.u_lo, c.params,
                                      c.weights)
    block, ints = step_columns(v_all.shape[0], cavs, margins, v_all, u, s, status, bits)
    tally_step(cavs.pos, veh_all, status, groups, p_top, margins.capped, c.params, c.counts)
    return block, ints


@njit(cache=True)
def conflict_rows(rows_i, rows_f):
    """The CP rows packed as :class:`ocbf_traffic.control.coordinator.Relations` holds them
    (``rows_i`` rows ``ROW_INT``, ``rows_f`` rows ``ROW_FLOAT``) as
    :class:`~ocbf_traffic.control.barriers.ConflictRows`."""
    return ConflictRows(rows_i[0], rows_i[1], rows_i[2], rows_i[4], rows_f[0], rows_f[1],
                        rows_f[2])


@njit(cache=True)
def step_inputs(t, veh, cav, leader, gap, rows, c):
    """What the QPs of a step need besides the rows: the references
    (:func:`ocbf_traffic.control.coordinator.track`, with its event-triggered re-plans), the
    lateral pairs, their entry relaxation (:func:`lateral_pairs`, :func:`relax_pairs`) and
    where the CAV must be able to stop for them (:func:`yield_points`), and every CAV's
    braking (:func:`braking`). ``veh``: :class:`~ocbf_traffic.control.barriers.StepVehicles`;
    ``cav``, ``leader``, ``gap`` as :func:`control_step` takes them; ``rows``:
    :class:`~ocbf_traffic.control.barriers.ConflictRows`; ``c``: :class:`ControlArgs`.
    Returns ``(cavs, pairs, ok_ref)``: the :class:`~ocbf_traffic.control.barriers.CAVs`,
    the :class:`~ocbf_traffic.control.barriers.LateralPairs` and False if a re-plan's
    input was rejected."""
    n = cav.shape[0]
    vi, x, v, end = np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n)
    for r in range(n):
        i = cav[r]
        vi[r], x[r], v[r], end[r] = veh.veh[i], veh.x[i], veh.v[i], c.exit_m[veh.path[i]]
    if c.tol > 0:
        u_ref, v_ref, x_ref, ok_ref = track(t, vi, x, v, end, c.tol, c.beta, c.ref, c.replans)
    else:  # ref: the rows of Coordinator.ref (REF_ROWS)
        ref = c.ref
        u_ref, v_ref, x_ref = reference(t, vi, ref[0], ref[1], ref[2], ref[3], ref[4], ref[5],
                                        ref[6])
        ok_ref = True
    pairs, new = lateral_pairs(veh.x.shape[0], cav, rows, veh.veh, c.relaxation)
    if not c.relax:
        pairs.sigma[:] = 0.0
    else:
        relax_pairs(pairs, new, rows, veh, c.relaxation, c.relax_params, c.cps.clear)
    umin_x, umin_y = c.umin[0], c.umin[1]
    yield_points(pairs, rows, c.cps, veh, umin_y.max(), c.relax_params)
    u_lo, u_stop = braking(x, v, umin_x, umin_y, c.params[7])
    return CAVs(cav, leader, gap, u_ref, v_ref, x_ref, u_lo, u_stop), pairs, ok_ref


@njit(cache=True)
def braking(x, v, umin_x, umin_y, phi_s):
    """Per CAV at ``x`` with speed ``v``: its braking limit ``u_lo`` (the ``vehicle.u_min``
    profile ``umin_x``, ``umin_y`` at its position; one breakpoint: the constant) and
    ``u_stop``, the braking its stopping row may count on: the weakest limit over the
    distance a stop can take from here (``phi_s v + v^2 / (2 |weakest u_min|)``), since a
    stop started on a stretch of strong braking can end on one of weak braking. Returns
    ``(u_lo, u_stop)``."""
    n = x.shape[0]
    u_lo = np.empty(n)
    if umin_x.shape[0] == 1:
        u_lo[:] = umin_y[0]
        return u_lo, u_lo
    u_stop = np.empty(n)
    weak = -umin_y.max()
    for r in range(n):
        u_lo[r] = np.interp(x[r], umin_x, umin_y)
        end_r = x[r] + phi_s * v[r] + v[r] * v[r] / (2.0 * weak)
        top = max(u_lo[r], np.interp(end_r, umin_x, umin_y))
        for q in range(umin_x.shape[0]):  # the maximum of a piecewise-linear function
            if x[r] < umin_x[q] < end_r and umin_y[q] > top:
                top = umin_y[q]
        u_stop[r] = top
    return u_lo, u_stop


@njit(cache=True)
def lateral_pairs(n_all, cav, rows, veh_idx, relaxation):
    """The active lateral rows of the CAVs ``cav`` (positions among the ``n_all`` of the
    step): rows (:class:`~ocbf_traffic.control.barriers.ConflictRows`) of a CAV with its CP
    still ahead and a conflict predecessor. Returns ``(pairs, new)``: the
    :class:`~ocbf_traffic.control.barriers.LateralPairs` with the entry relaxation stored for
    the pair (:class:`Relaxation`; ``veh_idx``: the step's demand indices) and no yield
    point yet (inf), and where the pair is new (its relaxation is still to be computed: the
    stored one belongs to another predecessor)."""
    is_cav = np.zeros(n_all, dtype=np.bool_)
    for i in cav:
        is_cav[i] = True
    rows_veh, pred = rows.veh, rows.pred
    m = rows_veh.shape[0]
    ri = np.empty(m, dtype=np.int64)
    k = 0
    for r in range(m):
        if is_cav[rows_veh[r]] and rows.d[r] > 0 and pred[r] >= 0:
            ri[k] = r
            k += 1
    ri = ri[:k]
    pj = np.empty(k, dtype=np.int64)
    sig = np.empty(k)
    new = np.zeros(k, dtype=np.bool_)
    for q in range(k):
        r = ri[q]
        pj[q] = pred[r]
        vi, sl = veh_idx[rows_veh[r]], rows.slot[r]
        new[q] = relaxation.pred[vi, sl] != veh_idx[rows_veh[pred[r]]]
        sig[q] = relaxation.sigma[vi, sl]
    return LateralPairs(ri, pj, sig, np.full(k, math.inf), np.full(k, math.inf)), new


@njit(cache=True)
def relax_pairs(pairs, new, rows, veh, relaxation, params, cp_clear):
    """:func:`ocbf_traffic.control.barriers.entry_relaxation` for the ``new`` pairs of
    :func:`lateral_pairs`, stored in place (the :class:`Relaxation`) and written into
    ``pairs.sigma``. ``rows``, ``veh``: the step's
    :class:`~ocbf_traffic.control.barriers.ConflictRows` and
    :class:`~ocbf_traffic.control.barriers.StepVehicles`; ``params``: :data:`RELAX_PARAMS`;
    ``cp_clear``: per CP code the crossing's clearance (NaN: a merge).

    The relaxation is for pairs that form at the CZ entry. With
    ``ocbf.late_merge_relaxation`` false (``params[6] == 0``) a pair at a merging point is
    relaxed only if it forms there, one of the two within :data:`ENTRY_PAIR_M` of its
    entry: a pair that forms later comes from a change of the order (an HDV that did not do
    as predicted), and a relaxation sized to the deficit lets the CAV creep on beside a
    vehicle it has to let go first, into the merge; without it the CAV brakes back into its
    safe set (the fallback where braking cannot). A late pair also forms when the
    predecessor ahead passes and the next one in the order is already close, which the
    relaxation resolves: hence the default true. At crossings, where a CAV that lets a
    vehicle cross first needs no distance behind it afterwards, pairs are always
    relaxed."""
    cbf = LateralCBF(params[0], params[1], params[2], params[3], params[5] != 0.0)
    u_entry, late_ok = params[4], params[6] != 0.0
    for q in range(pairs.row.shape[0]):
        if not new[q]:
            continue
        r, j = pairs.row[q], pairs.pred[q]
        i_r, i_j = rows.veh[r], rows.veh[j]
        s = 0.0
        if (late_ok or math.isfinite(cp_clear[rows.cp[r]])
                or min(veh.x[i_r], veh.x[i_j]) <= ENTRY_PAIR_M):
            s = entry_relaxation(rows.d[r], rows.d[j], veh.x[i_r], rows.L[r], veh.v[i_r],
                                 veh.v[i_j], veh.a[i_j], cbf, u_entry)
        vi, sl = veh.veh[i_r], rows.slot[r]
        relaxation.sigma[vi, sl] = s
        relaxation.pred[vi, sl] = veh.veh[i_j]
        if s > relaxation.largest[vi]:
            relaxation.largest[vi] = s
        pairs.sigma[q] = s


@njit(cache=True)
def yield_points(pairs, rows, cps, veh, u_brake, params):
    """Per lateral pair (:class:`~ocbf_traffic.control.barriers.LateralPairs`): how far
    ahead the CAV must be able to stop (:func:`ocbf_traffic.control.barriers.yield_stop`),
    inf where it need not; written into ``pairs.stop_at`` and returned. ``rows``, ``veh``:
    the step's :class:`~ocbf_traffic.control.barriers.ConflictRows` and
    :class:`~ocbf_traffic.control.barriers.StepVehicles`; ``cps``: the
    :class:`YieldGeometry`; ``u_brake``: the weakest braking; ``params``:
    :data:`RELAX_PARAMS`.

    A pair yields while its predecessor has not cleared the point (its rear, ``length``
    behind its front, less than a crossing's clearance past it) and the CAV counts on being
    let in: at a crossing its pair is relaxed (``sigma > 0``), the predecessor stands there
    (slower than :data:`STANDING_V`) or will not clear the area before the CAV reaches it;
    at a merge it is relaxed or the CAV is outside the plain lateral safe set (``h < 0``
    without relaxation). The CAV is then to be able to stop at the junction's entry (``J``)
    while it can still stop there (at ``u_brake``), where SUMO's drivers do not take it for
    a vehicle in the junction (one standing inside before a crossing blocks the HDVs whose
    way it is on, which wait for it); else before the point less ``cps.touch``, where the
    two cars can first touch. Not at the CPs whose ``cps.yields`` is 0: the pure merges of
    a run without HDVs, ordered by nominal arrival, where the lateral row alone orders the
    merge.

    Why: the relaxation lowers the lateral requirement towards the point (about ``sigma
    (1 - x/L)``), so with a predecessor that stands or starts late it lets the CAV creep
    on towards the point, into the side of a vehicle still there or beside the one it is
    to follow into a merge. At a merge a CAV outside the safe set is let go by the lateral
    row while its predecessor is faster, and it reaches the merge short behind it.
    Unrelaxed, the lateral row lets a CAV into the junction to within ``delta`` of the
    point of a vehicle standing at its internal stop, where it blocks the crossing for the
    vehicles that wait for it."""
    phi, delta, scale_delta = params[0], params[1], params[5] != 0.0
    length, dt = params[7], params[8]
    ub = abs(u_brake)
    out = pairs.stop_at
    rows_d = rows.d
    for q in range(pairs.row.shape[0]):
        out[q] = math.inf
        r, j = pairs.row[q], pairs.pred[q]
        i, c = rows.veh[r], cps.clear[rows.cp[r]]
        pairs.area[q] = rows_d[r] - cps.touch[rows.cp[r]]
        if cps.yields[rows.cp[r]] == 0.0:
            continue  # a pure merge of a run without HDVs: the lateral row orders it
        cross = math.isfinite(c)
        if rows_d[j] <= -(length + (c if cross else 0.0)):
            continue  # the predecessor is clear of the point
        v_j = veh.v[rows.veh[j]]
        v = veh.v[i]
        if cross:  # it does not clear the area before the CAV reaches it, at their speeds
            late = ((length + c + rows_d[j]) * max(v, STANDING_V)
                    > max(rows_d[r] - c, 0.0) * max(v_j, STANDING_V * 1e-3))
        if pairs.sigma[q] <= 0.0 and (not late if cross else lateral(
                rows_d[r], rows_d[j], veh.x[i], rows.L[r], v, v_j, 0.0,
                phi, delta, 0.0, scale_delta)[2] >= 0.0):
            continue
        d_in = rows_d[r] - (rows.L[r] - rows.J[r])  # to the junction's entry
        if d_in - YIELD_MARGIN_M - dt * v - v * v / (2.0 * ub) >= 0.0:
            out[q] = d_in
        else:
            out[q] = rows_d[r] - cps.touch[rows.cp[r]]
    return out


@njit(cache=True)
def qp_rows(veh, cavs, rows, pairs, limits, params):
    """Every CAV's QP data: its rows (:func:`ocbf_traffic.control.barriers.ocbf_rows_h`) and
    its CLF row ``c_u u - s <= c_b`` (:func:`clf`), for either solver (the tables as
    :func:`ocbf_step` takes them). Returns ``(qp, H, margins)``: the
    :class:`~ocbf_traffic.control.qp.QPBatch`, the rows' barrier values and the
    :class:`~ocbf_traffic.control.barriers.RowMargins`."""
    A, B, H, margins = ocbf_rows_h(veh, cavs, rows, pairs, limits, params)
    nr = len(ROW_PARAMS)
    eps, p_s, u_max = params[nr], params[nr + 1], params[nr + 2]
    n = cavs.pos.shape[0]
    c_u, c_b = np.empty(n), np.empty(n)
    for i in range(n):
        c_u[i], c_b[i], _ = clf(veh.v[cavs.pos[i]], cavs.v_ref[i], cavs.u_ref[i], eps)
    qp = QPBatch(A, B, cavs.u_ref, c_u, c_b, np.full(n, p_s), cavs.u_lo, np.full(n, u_max))
    return qp, H, margins


@njit(cache=True)
def ocbf_step(veh, cavs, rows, pairs, limits, params, weights):
    """Rows and CLF row (:func:`qp_rows`) and the exact QP of every CAV in one call.

    ``veh``, ``cavs``, ``rows``, ``pairs``, ``limits``: the step's tables
    (:class:`~ocbf_traffic.control.barriers.StepVehicles`, :class:`~ocbf_traffic.control.
    barriers.CAVs`, :class:`~ocbf_traffic.control.barriers.ConflictRows`,
    :class:`~ocbf_traffic.control.barriers.LateralPairs`, :class:`~ocbf_traffic.control.
    barriers.SpeedLimits`); ``params``: :data:`ROW_PARAMS` then :data:`QP_PARAMS`;
    ``weights``: the active-constraint bit of each of :data:`GROUPS`, then those of
    ``u_min`` and ``u_max``. Returns ``(sol, margins, bits, p_top, groups, ok)``: the
    :class:`~ocbf_traffic.control.qp.QPSolution` (its ``violation`` filled by the hocbf
    path only), the :class:`~ocbf_traffic.control.barriers.RowMargins`, the active bits,
    ``p_top[i]`` ``k`` plus the largest excess of an applied penalty over its target on
    vehicle ``i``'s rear-end, lateral and lateral feasibility rows (``k`` unless ``pacbf``:
    :func:`ocbf_traffic.control.qp.solve_adaptive`), ``groups[i, g]`` True where a row of
    group ``g`` is active (or unfixable) at vehicle ``i``'s solution, and False if a QP
    row was not finite.
    """
    qp, H, margins = qp_rows(veh, cavs, rows, pairs, limits, params)
    nr = len(ROW_PARAMS)
    pacbf, p_max, w_p, k = params[nr + 3] != 0.0, params[nr + 4], params[nr + 5], params[2]
    m_lat = int(params[11])
    n, m = qp.A.shape
    sol = new_solution(n, m)
    bits = np.zeros(n, dtype=np.int64)
    groups = np.zeros((n, 7), dtype=np.bool_)
    p_top = np.full(n, k)  # max_j (p_j - p*_j) + k
    if pacbf:
        ad = Adaptive(H, 1 + 2 * m_lat, pacbf_targets(m, m_lat, k, params[4]), p_max, w_p)
        B_eff = np.empty((n, m))
        for i in range(n):
            u, sl, bad, _, ok, p_top[i] = solve_adaptive(qp, ad, i, B_eff, sol.active,
                                                         sol.unfixable)
            if not ok:
                return sol, margins, bits, p_top, groups, False
            sol.u[i], sol.s[i], sol.status[i] = u, sl, 1 if bad else 0
    elif solve_exact(qp, sol) >= 0:
        return sol, margins, bits, p_top, groups, False
    _, bits, groups = batch_bits(sol.u, sol.status, sol.active, sol.unfixable, cavs.u_lo,
                                 params, weights)
    return sol, margins, bits, p_top, groups, True


@njit(cache=True)
def pacbf_targets(m, m_lat, k, k_feas):
    """The penalties' targets ``p*`` per column: the rear-end, lateral and lateral
    feasibility columns (``0..2 m_lat``) adapt to ``k`` resp. ``k_feas`` (the other columns
    do not adapt; ``k`` there is only a placeholder within ``[0, p_max]``)."""
    P = np.full(m, k)
    P[1 + m_lat:1 + 2 * m_lat] = k_feas
    return P


@njit(cache=True)
def batch_bits(u, status, active, unfix, u_lo, params, weights):
    """Each vehicle's row groups (``groups[i, g]`` True where a row of group ``g`` is active
    or unfixable at its control ``u[i]``) and its active-constraint bits, including the
    control bounds, from the solver's ``active`` and ``unfixable`` (:func:`ocbf_step`'s and
    those of :func:`ocbf_traffic.control.qp.solve_ocbf_batch` for ``ocbf.qp_solver =
    "piqp"``). Returns ``(status, bits, groups)``.

    One loop, nothing called per vehicle (as :func:`ocbf_traffic.control.qp.solve_exact`)."""
    n, m = active.shape
    m_lat, u_max = int(params[11]), params[len(ROW_PARAMS) + 2]
    c0 = 1 + 2 * m_lat
    bits = np.zeros(n, dtype=np.int64)
    groups = np.zeros((n, 7), dtype=np.bool_)
    for i in range(n):
        for j in range(m):
            if active[i, j] or unfix[i, j]:
                g = (0 if j == 0 else 1 if j <= m_lat else 2 if j < c0 else 3 + (j - c0))
                groups[i, g] = True
        b = 0
        for g in range(7):
            if groups[i, g]:
                b += weights[g]
        if u[i] <= u_lo[i] + 1e-9:
            b += weights[7]
        if u[i] >= u_max - 1e-9:
            b += weights[8]
        bits[i] = b
    return np.minimum(status, 1), bits, groups


@njit(cache=True)
def step_columns(n_all, cavs, margins, v_all, u, slack, status, bits):
    """The controller's step columns over all ``n_all`` vehicles of the step (NaN, status
    -1 and no active bits for those not controlled) from the
    :class:`~ocbf_traffic.control.barriers.CAVs`, their
    :class:`~ocbf_traffic.control.barriers.RowMargins`, the step's speeds and the CAVs'
    control, slack, QP status and active bits: ``(floats, ints)`` with ``floats`` the rows
    u_ref, u, v_ref, x_ref, clf_slack, rear-end margin, lateral margin and speed margin,
    ``ints`` the rows qp_status and active_constraints."""
    block = np.full((8, n_all), np.nan)
    ints = np.zeros((2, n_all), dtype=np.int64)
    ints[0] = -1
    for r in range(cavs.pos.shape[0]):
        i = cavs.pos[r]
        block[0, i], block[1, i] = cavs.u_ref[r], u[r]
        block[2, i], block[3, i] = cavs.v_ref[r], cavs.x_ref[r]
        block[4, i], block[5, i] = slack[r], margins.rear_end[r]
        lat_h = margins.lateral[r]
        block[6, i] = lat_h if math.isfinite(lat_h) else np.nan
        block[7, i] = margins.v_lim[r] - v_all[i]
        ints[0, i] = status[r]
        ints[1, i] = bits[r]
    return block, ints


@njit(cache=True)
def tally_step(cav, veh_all, status, groups, p_top, capped, params, counts):
    """Count one step's QPs into the run's :class:`Counts`, in place: :data:`TALLY`, the
    infeasible steps per demand index and the largest applied PACBF penalty ``p_top``
    (``params``: :data:`ROW_PARAMS` then :data:`QP_PARAMS`; PACBF figures only with
    ``pacbf``; ``capped``: per CAV, a lateral row capped at the hardest braking)."""
    nr = len(ROW_PARAMS)
    k, pacbf = params[2], params[nr + 3] != 0.0
    tally, p_top_max = counts.tally, counts.p_top_max
    n = cav.shape[0]
    tally[0] += n
    if pacbf:
        for r in range(n):
            if p_top[r] > k + 1e-9:
                tally[2] += 1
            if p_top[r] > p_top_max[0]:
                p_top_max[0] = p_top[r]
    for r in range(n):
        if status[r] != 0:
            counts.infeasible[veh_all[cav[r]]] += 1
            tally[1] += 1
            for g in range(groups.shape[1]):
                if groups[r, g]:
                    tally[3 + g] += 1
        if capped[r]:
            tally[3 + groups.shape[1]] += 1


@njit(cache=True)
def nearest_ahead(p, offsets, join, path, lane, x):
    """The vehicle nearest ahead of the CZ entry of path ``p`` among those on a lane ``p``
    shares from its start (``join <= 0``), at least 1 mm past the entry; ``(-1, inf)`` if
    none. Returns ``(position, distance from the entry)``."""
    best, jb = np.inf, -1
    for j in range(x.shape[0]):
        ln = lane[j]
        if join[p, path[j], ln] > 0:
            continue
        on = offsets[p, ln] + (x[j] - offsets[path[j], ln])
        if on > 1e-3 and math.isfinite(on) and on < best:
            best, jb = on, j
    return jb, best


@njit(cache=True)
def admission_of(cand, cand_pos, path, lane, x, v, c):
    """:func:`admission` with its run-constant arguments ``c`` (:class:`ControlArgs`)."""
    return admission(cand, cand_pos, path, lane, x, v, c.entries, c.entry_gap)


@njit(cache=True)
def admission(cand, cand_pos, path, lane, x, v, entries, gap):
    """The admission check of :meth:`OCBFController.admission`.

    ``cand``: demand indices in schedule order (held ones first), ``cand_pos``: their
    positions in the step arrays (-1: held outside the network); ``path``, ``lane``, ``x``,
    ``v``: the step arrays; ``entries``: :class:`Entries`; ``gap``: :class:`EntryGap`. Each
    candidate needs the gap :func:`ocbf_traffic.scenario.demand.entry_gap` to the nearest
    vehicle past its CZ entry; one entry per entry lane per step, in schedule order (a lane
    is blocked after a held or a released candidate). Returns ``(hold, ready)``: positions
    to take out of the network now and demand indices to insert now.

    A vehicle SUMO inserted this step with its gap kept stays, and a held one released
    on its lane this step waits on: taking it out again to let the held one in would give
    SUMO's own queue on that lane back to the held ones one vehicle per step, and nobody
    would enter.
    """
    offsets, join = entries.offsets, entries.join
    n = cand.shape[0]
    blocked = np.zeros(offsets.shape[1], dtype=np.bool_)
    released = np.full(offsets.shape[1], -1, dtype=np.int64)  # the lane's entry in ready
    hold = np.empty(n, dtype=np.int64)
    ready = np.empty(n, dtype=np.int64)
    nh = nr = 0
    for r in range(n):
        q, pos, ln = cand[r], cand_pos[r], entries.lane[cand[r]]
        if blocked[ln] and not (pos >= 0 and released[ln] >= 0):
            if pos >= 0:
                hold[nh] = pos
                nh += 1
            continue
        j, d = nearest_ahead(entries.path[q], offsets, join, path, lane, x)
        ok = True
        if j >= 0:
            ok = d >= entry_gap(v[j], entries.depart_v[q], gap.phi, gap.delta, gap.k,
                                gap.u_min, 0.0) - 1e-6
        if pos >= 0 and released[ln] >= 0:
            if ok:  # it stays; the held one released on its lane waits on
                ready[released[ln]] = -1
            else:
                hold[nh] = pos
                nh += 1
            released[ln] = -1
            continue
        if ok and pos < 0:
            released[ln] = nr
            ready[nr] = q
            nr += 1
        if not ok and pos >= 0:
            hold[nh] = pos
            nh += 1
        if not ok or pos < 0:
            blocked[ln] = True
    out = ready[:nr]
    return hold[:nh], out[out >= 0]


def warm_up(qp_solver: str | None = None) -> None:
    """Load (or compile) the controller's kernels that need no controller: those a run's
    summary calls on every path and, unless ``qp_solver`` is ``"exact"``, the step's with a
    :class:`ControlArgs` of one vehicle of the real field types (a controller loads those
    its run calls from Python when it is built: :meth:`OCBFController._load_kernels`)."""
    physics_overrides(new_commits())  # the summary's, on every path
    cycles_broken(new_commits())
    if qp_solver == "exact":
        return
    f, i = np.zeros(1), np.zeros(1, dtype=np.int64)
    none = np.full(1, -1, dtype=np.int64)
    c = _warm_control_args()
    admission_of(i, none, i, i, f, f, c)
    rows_i = np.array([[0], [0], [0], [0], [-1]], dtype=np.int64)
    rows_f = np.ones((3, 1))
    step = (1.0, f, f, f, i, i, i, none, f, rows_i, rows_f, c)
    qp, _, cavs, margins, _ = control_rows(*step)
    control_step(step[0], StepVehicles(*step[1:6]), *step[6:])
    mask = np.zeros(qp.A.shape, dtype=np.bool_)
    batch_columns(f, f, i, mask, mask, f, cavs, margins, f, i, c)
    pacbf_targets(1, 0, 1.0, 1.0)


def _warm_control_args() -> ControlArgs:
    """A :class:`ControlArgs` of one vehicle, one path and one CP code (a finite reference:
    a valid step), with the field types of a controller's."""
    f1, i1 = np.zeros(1), np.zeros(1, dtype=np.int64)
    f2 = np.zeros((1, 1))
    params = np.zeros(len(ROW_PARAMS) + len(QP_PARAMS))
    params[len(ROW_PARAMS):] = (1.0, 1.0, 1.0, 0.0, 5.0, 1.0)
    return ControlArgs(
        np.ones(1), 1.0, 1.0, np.ones((12, 1)), i1.copy(),
        Relaxation(f2.copy(), np.full((1, 1), -1, dtype=np.int64), f1.copy()),
        np.zeros(len(RELAX_PARAMS)), YieldGeometry(np.full(1, np.nan), f1.copy(), f1.copy()),
        True, SpeedLimits(np.full((1, 1), np.inf), np.full((1, 1), np.inf), np.ones((1, 1))),
        params, np.zeros(9, dtype=np.int64), np.full((2, 1), -1.0),
        Counts(i1.copy(), np.zeros(len(TALLY), np.int64), np.ones(1)),
        Entries(i1.copy(), i1.copy(), f1.copy(), f2.copy(), np.zeros((1, 1, 1))),
        EntryGap(1.0, 1.0, 1.0, -1.0))
