"""The coordinator: who is in the control zone, in which order, following whom.

It detects CZ entries and exits, keeps the crossing order (FIFO by nominal arrival at each
CP by default, or FIFO by CZ entry time; the policy is pluggable), finds each CAV's
same-lane leader (which changes as vehicles merge in and diverge) and its conflict
predecessor at every conflict point on its path, and computes each entering CAV's
unconstrained optimal reference (math core, :mod:`ocbf_traffic.optimal`). All of it on
arrays over vehicles.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ocbf_traffic import kernel
from ocbf_traffic.optimal import beta_from_alpha, unconstrained
from ocbf_traffic.traffic import (
    CPRows,
    PathTable,
    conflict_predecessors,
    cp_rows,
    rear_end_leaders,
)

#: Crossing-order policy: (entry times of the rows' vehicles, CP distances L_ik of the rows,
#: whether the row's CP is a merging point, demand indices) -> order keys per (vehicle, CP)
#: row (smaller crosses first). Keys are only compared between rows of the same CP.
OrderPolicy = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def fifo_entry(entry_time: np.ndarray, L: np.ndarray, merge: np.ndarray,
               veh: np.ndarray) -> np.ndarray:
    """First in, first out by CZ entry time (ties broken by departure order)."""
    return entry_time + 1e-9 * veh


#: The built-in policies carry ``v_nominal`` (inf: no merge term), so the coordinator
#: computes their keys in a kernel (:func:`ocbf_traffic.kernel.fifo_predecessors`) with the
#: same bits; any other callable is called as it is.
fifo_entry.v_nominal = np.inf  # type: ignore[attr-defined]


def fifo_cp(v_nominal: float) -> OrderPolicy:
    """FIFO by nominal arrival at merging points, FIFO by entry at crossing points.

    At a merging point the key is ``t_entry + L_ik / v_nominal``, the time the CAV would
    reach it at a nominal speed: where all paths have the same distance to the point (the
    merging road) this is FIFO by entry; where they do not (a roundabout entry against ring
    traffic that entered one or two arms upstream) it orders the pair the way they would
    meet there, instead of making a new CAV fall back behind a vehicle still far away.
    Crossing points keep FIFO by entry: per-point keys there can order three or more
    movements cyclically (A before B before C before A) and deadlock the junction, which
    one global order cannot (measured: intersection seed 6).
    """
    def key(entry_time: np.ndarray, L: np.ndarray, merge: np.ndarray,
            veh: np.ndarray) -> np.ndarray:
        return entry_time + np.where(merge, L / v_nominal, 0.0) + 1e-9 * veh

    key.v_nominal = v_nominal  # type: ignore[attr-defined]
    return key


@dataclass
class Relations:
    """One step's relations for the controlled CAVs (positions index the step arrays)."""

    cavs: np.ndarray       # positions of the controlled CAVs in the step arrays
    leader: np.ndarray     # per CAV: position of its rear-end leader or -1
    gap: np.ndarray        # per CAV: front-to-front gap to that leader (m) or NaN
    rows: CPRows           # (vehicle, CP) rows of every located vehicle
    pred: np.ndarray       # per row: row of its conflict predecessor (crossing order) or -1


class Coordinator:
    """Keeps the CAVs of one run; arrays are indexed like the demand table."""

    def __init__(self, table: PathTable, n_vehicles: int, *, alpha: float, u_min: float,
                 u_max: float, policy: OrderPolicy = fifo_entry):
        self.table = table
        self.policy = policy
        self.beta = float(beta_from_alpha(alpha, u_min, u_max))
        self.cp_is_merge = np.array([k == "merge" for k in table.cp_kind] + [False])
        n = n_vehicles
        self.status = np.zeros(n, dtype=np.int8)  # 0 not yet entered, 1 in CZ, 2 exited
        self.entry_t = np.full(n, np.nan)
        # Reference u*(t) = a t + b on [0, tf], then cruise at v_f (t since entry).
        self.ref_a = np.zeros(n)
        self.ref_b = np.zeros(n)
        self.ref_v0 = np.zeros(n)
        self.ref_tf = np.full(n, np.nan)
        self.ref_vf = np.zeros(n)
        self.ref_L = np.full(n, np.nan)
        self.ref_cost = np.full(n, np.nan)
        # The entry reference is kept for the records; re-plans restart the live one from
        # the current state (plan start time t0 and position x0).
        self.entry_tf = np.full(n, np.nan)
        self.entry_cost = np.full(n, np.nan)
        self.entry_L = np.full(n, np.nan)
        self.ref_t0 = np.full(n, np.nan)
        self.ref_x0 = np.zeros(n)
        self.replans = np.zeros(n, dtype=np.int64)

    def update(self, t: float, veh: np.ndarray, path: np.ndarray, lane: np.ndarray,
               lane_pos: np.ndarray, x: np.ndarray,
               v: np.ndarray) -> tuple[np.ndarray, np.ndarray, Relations]:
        """Register entries and exits; return (entered, exited, relations).

        ``entered``/``exited`` are positions in the step arrays of the CAVs that entered the
        CZ (and need a reference) or left it this step.
        """
        tb = self.table
        entered, exited, cavs, located = kernel.cz_transitions(
            float(t), x, path, veh, tb.exit_m, self.status, self.entry_t)
        if len(entered):
            vi = veh[entered]
            self._plan(t, vi, x[entered], v[entered], tb.exit_m[path[entered]])
            self.entry_tf[vi], self.entry_cost[vi] = self.ref_tf[vi], self.ref_cost[vi]
            self.entry_L[vi] = self.ref_L[vi]
        leader, gap = rear_end_leaders(tb, path, lane, lane_pos, x, cavs)
        rows = cp_rows(tb, path, x, located)
        v_nominal = getattr(self.policy, "v_nominal", None)
        if v_nominal is not None:  # a built-in FIFO policy: keys and order in one kernel
            pred = kernel.fifo_predecessors(rows.cp, rows.branch, rows.veh, rows.L, veh,
                                            self.entry_t, self.cp_is_merge, float(v_nominal))
        else:
            rv = veh[rows.veh]
            key = self.policy(self.entry_t[rv], rows.L, self.cp_is_merge[rows.cp], rv)
            pred = conflict_predecessors(rows, key)
        return entered, exited, Relations(cavs, leader, gap, rows, pred)

    def _plan(self, t: float, vi: np.ndarray, x: np.ndarray, v: np.ndarray,
              end: np.ndarray) -> None:
        """Unconstrained optimal reference from the current state to the end point ``end``."""
        L = np.maximum(end - x, 1e-3)
        v0 = np.maximum(v, 0.0)
        # The compiled kernel gives the bits of optimal.unconstrained; that function names
        # the bad value when the kernel rejects its input.
        a, b, tf, vf, cost, ok = kernel.plan(L, v0, self.beta)
        if not ok:
            ref = unconstrained(L, v0, self.beta)
            a, b, tf, vf, cost = ref.a, ref.b, ref.tf, ref.v_final, ref.cost
        self.ref_a[vi], self.ref_b[vi] = a, b
        self.ref_v0[vi], self.ref_tf[vi], self.ref_vf[vi] = v0, tf, vf
        self.ref_L[vi], self.ref_cost[vi] = L, cost
        self.ref_t0[vi], self.ref_x0[vi] = t, x

    def replan(self, t: float, vi: np.ndarray, x: np.ndarray, v: np.ndarray,
               end: np.ndarray) -> None:
        """Restart the references of ``vi`` from their current state (event-triggered).

        Used when the constraints have made a reference unreachable (a queue, a curve): the
        analytic optimum from where the CAV is replaces one it can no longer track, instead
        of the CLF chasing the old one at full acceleration.
        """
        self._plan(t, vi, x, v, end)
        self.replans[vi] += 1

    def track(self, t: float, vi: np.ndarray, x: np.ndarray, v: np.ndarray, end: np.ndarray,
              tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u*, v*, x*) of the CAVs ``vi`` at state ``(x, v)``, re-planned first for those
        whose speed is more than ``tol`` off their reference (``tol = 0``: never) while they
        are more than 1 m before their plan's end point ``end``."""
        if tol <= 0:
            return self.reference(t, vi)
        u, v_ref, x_ref, ok = kernel.track(
            float(t), vi, x, v, end, float(tol), self.beta, self.ref_t0, self.ref_tf,
            self.ref_a, self.ref_b, self.ref_v0, self.ref_vf, self.ref_x0, self.ref_L,
            self.ref_cost, self.replans)
        if not ok:  # a re-plan's input was rejected: the numpy path names the bad value
            u, v_ref, x_ref, lost = kernel.reference_lost(
                float(t), vi, self.ref_t0, self.ref_tf, self.ref_a, self.ref_b, self.ref_v0,
                self.ref_vf, self.ref_x0, v, x, end, float(tol))
            self.replan(t, vi[lost], x[lost], v[lost], end[lost])
        return u, v_ref, x_ref

    def reference(self, t: float, vi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u*, v*, x*) of the references of demand indices ``vi`` at time ``t``.

        ``u* = a tau + b`` on the plan's interval, then 0; ``v*`` and ``x*`` its integrals
        (``tau`` = time since the plan started; :func:`ocbf_traffic.kernel.reference`).
        """
        return kernel.reference(float(t), vi, self.ref_t0, self.ref_tf, self.ref_a, self.ref_b,
                                self.ref_v0, self.ref_vf, self.ref_x0)
