"""The coordinator: who is in the control zone, in which order, following whom.

It detects CZ entries and exits, keeps the crossing order (FIFO by nominal arrival at each
CP by default, or FIFO by CZ entry time; the policy is pluggable), finds each CAV's
same-lane leader (which changes as vehicles merge in and diverge) and its conflict
predecessor at every conflict point on its path, and computes each entering CAV's
unconstrained optimal reference (math core, :mod:`ocbf_traffic.control.optimal`). All of it on
arrays over vehicles; the per-step work runs in compiled loops (numba, cached next to this
file): the CZ transitions, the crossing-order keys, and tracking with event-triggered
re-planning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref
from numba.typed import Dict

from ocbf_traffic.control.optimal import beta_from_alpha, plan, reference, unconstrained
from ocbf_traffic.control.sequencing import Resequencing, forget, resequence, resequencing
from ocbf_traffic.kernel_args import ArgsProxy, ArgsType
from ocbf_traffic.sim.traffic import (
    CPRows,
    Junctions,
    PathTable,
    _cp_rows,
    _leaders,
    empty_tables,
    order_predecessors,
)


class Vehicles(NamedTuple):
    """The step's vehicles as the ordering kernels read them (aligned by step position)."""

    veh: np.ndarray   # demand index
    path: np.ndarray  # path code
    x: np.ndarray     # distance from the path's CZ entry (m); NaN: not located
    v: np.ndarray     # speed (m/s)


@dataclass(frozen=True)
class Fifo:
    """First in, first out, by CZ entry time plus ``L_ik / v_nominal`` at merging points.

    With ``v_nominal = inf`` (:data:`fifo_entry`) it is FIFO by entry everywhere. With the
    speed limit (:func:`fifo_cp`) the key at a merging point is the time the CAV would reach
    it at that speed: where all paths have the same distance to the point (the merging
    road) this is FIFO by entry; where they do not (a roundabout entry against ring traffic
    that entered one or two arms upstream) it orders the pair the way they would meet there,
    instead of making a new CAV fall back behind a vehicle still far away. That per-point
    key is used only at merging points that no path with a crossing point passes
    (:func:`arrival_points`). Everywhere else a vehicle has one key per junction: the time
    it would reach the junction at ``v_nominal`` from its CZ entry (entry time plus the
    distance to the junction over ``v_nominal``), raised to just after that of the vehicle
    ahead of it in its lane, which it cannot pass (:func:`stream_keys`). Per-point keys at
    crossings can order three or more movements cyclically (A before B before C before A),
    and so can a merge key next to crossing keys, or a vehicle ordered before its own
    leader's predecessor: the junction deadlocks. Plain entry times would give a vehicle
    far from the junction precedence over a nearer one. One key per vehicle and junction
    that grows along every wait (behind a leader, after a predecessor) cannot close a
    cycle of waits inside a junction. Ties are broken by departure order.
    """

    v_nominal: float = math.inf


#: FIFO by CZ entry time at every CP (the design brief's order).
fifo_entry = Fifo()


def fifo_cp(v_nominal: float) -> Fifo:
    """FIFO by nominal arrival at merging points, FIFO by entry at crossing points."""
    return Fifo(v_nominal)


def arrival_points(table: PathTable) -> np.ndarray:
    """Per CP code (plus a False for padding): a merging point none of whose paths has a
    crossing point. Only there does :class:`Fifo` order by nominal arrival; where merges
    and crossings meet, per-point keys of both kinds can order three vehicles cyclically
    (A before B at a merge, B before C and C before A at crossings of one junction): a
    deadlock, which one key per vehicle cannot close."""
    crossing = np.zeros(len(table.names), dtype=bool)
    for p in range(len(table.names)):
        for s in range(table.cps.count[p]):
            if table.cp_kind[table.cps.index[p, s]] == "cross":
                crossing[p] = True
    out = np.array([k == "merge" for k in table.cp_kind] + [False])
    for p in np.flatnonzero(crossing):
        for s in range(table.cps.count[p]):
            out[table.cps.index[p, s]] = False
    return out


@njit(cache=True)
def fifo_keys(rows, veh, stream, cp_arrival, c):
    """:class:`Fifo`'s keys of the ``rows`` (:class:`CPRows`; ``veh`` the demand index per
    step position): ``entry time + L / v_nominal`` at the ``cp_arrival`` points (per CP
    code; 0 with ``v_nominal = inf``), elsewhere the stream key of the CP's junction
    (``stream`` by step position and junction, :func:`stream_keys`); ``+ 1e-9 * demand
    index`` to break ties."""
    rows_veh, L, cp = rows.veh, rows.L, rows.cp
    entry_t, cp_junction, v_nominal = c.entry_t, c.cps.junction, c.v_nominal
    shift = c.seq.shift
    m = cp.shape[0]
    key = np.empty(m)
    for r in range(m):
        i = rows_veh[r]
        q = veh[i]
        if cp_arrival[cp[r]]:
            key[r] = entry_t[q] + shift[q] + L[r] / v_nominal + 1e-9 * q
        else:
            key[r] = stream[i, cp_junction[cp[r]]] + 1e-9 * q
    return key


#: How much later than its leader's a follower's stream key is at least (s): more than
#: the tie-break of :func:`fifo_keys` can reorder.
STREAM_GAP_S = 1e-6

#: How near its junction's entry (m) a vehicle counts as waiting at the stop line, and for
#: how many steps a CAV waits there for an HDV standing at its own (3 s at the default dt)
#: before it goes (:func:`stream_keys`).
STOP_LINE_M = 1.0
STANDOFF_STEPS = 30

#: The slowest speed the arrival prediction assumes (m/s): a vehicle standing at the stop
#: line is predicted to take a while, not forever (it may go at any moment).
PREDICT_V_MIN = 0.1


@njit(cache=True)
def predicted_arrival(t, d, v):
    """When a vehicle ``d`` metres before a point, at speed ``v``, gets there at constant
    speed (at least :data:`PREDICT_V_MIN`); ``t`` once it is there or past."""
    return t + (d / max(v, PREDICT_V_MIN) if d > 0.0 else 0.0)


#: The gap (s) by which a CAV must be predicted to reach a junction before an HDV that has
#: the right of way over it, for the CAV to go first: SUMO's drivers on the major road do
#: not brake for a vehicle that should yield; 2 s is twice SUMO's minor-road gap
#: acceptance (jmTimegapMinor, 1 s).
PRIORITY_GAP_S = 2.0

#: The share of its acceleration limit a CAV is predicted to use on its way to and through
#: a junction (its reference accelerates more gently than the limit; a CAV is not a
#: driver: it goes when the order lets it).
CAV_PREDICT_ACCEL = 0.5


@njit(cache=True)
def cav_arrival(t, d, v, accel, v_top):
    """When a CAV ``d`` metres before a point, at ``v``, gets there accelerating at
    ``accel`` up to ``v_top`` (``t`` once there): a CAV standing at the stop line can go at
    once, where a constant-speed prediction (:func:`predicted_arrival`) would have it there
    only in ``d / PREDICT_V_MIN`` seconds, after every HDV still coming."""
    if d <= 0.0:
        return t
    v = min(v, v_top)
    d_acc = (v_top * v_top - v * v) / (2.0 * accel)
    if d <= d_acc:
        return t + (math.sqrt(v * v + 2.0 * accel * d) - v) / accel
    return t + (v_top - v) / accel + (d - d_acc) / v_top


class Approach(NamedTuple):
    """A vehicle's way into and through a junction, for :func:`hdv_goes_first`."""

    d: float  # distance to the junction's entry (m); <= 0 once in it
    v: float  # speed (m/s)
    o: float  # distance to where it has left the junction (m)


@njit(cache=True)
def hdv_goes_first(t, hdv, cav, hdv_must_yield, hdv_has_priority, crossing, decel, accel,
                   v_top, h_touch=math.nan, c_clear=math.nan):
    """Whether an HDV (``hdv``, an :class:`Approach`: ``d`` m before the junction, ``o``
    before it has left it, at ``v``) crosses it before a CAV (``cav``), as SUMO's driver
    will.

    An HDV in the junction whose link crosses (``crossing``) and has the right of way over
    the CAV's goes first while the CAV is not yet in it: SUMO's driver waiting inside (a
    left turn at its internal stop) checks the foe lanes inside the junction and the
    approaches it must yield to, not a minor-road CAV still approaching. Otherwise, where
    either is in the junction: where they only merge, the one nearer the merge (its way
    out, ``o``) goes first, as no vehicle can pass another there (a prediction at constant
    speed would put an HDV creeping into the merge after a CAV just behind it, which would
    drive into its side); where they cross, the one predicted to be out of it first.
    Otherwise one that can no longer stop before it (at ``decel``) goes first (both: the
    one predicted there first); the HDV never goes first while SUMO's right of way makes it
    yield to the CAV's link (``hdv_must_yield``); where it has the right of way
    (``hdv_has_priority``) unless the CAV is predicted there :data:`PRIORITY_GAP_S`
    earlier and, where they cross, out of it before the HDV is; else when it is predicted
    there first. (At a merge the CAV need not be out of the junction before the HDV
    arrives: so late a test flips the order when the CAV can only just stop, and it creeps
    into the merge and goes first again, in front of the HDV.)
    The HDV's prediction is :func:`predicted_arrival`, the CAV's (but where both are
    committed) :func:`cav_arrival` (``accel``, ``v_top``): predicted at constant speed, a
    CAV waiting at the stop line would come after every HDV still coming and wait there
    for good, and one standing in the junction would come after an HDV that waits at its
    internal stop for it: each would wait for the other.

    Given the area the two paths share (``c_clear`` finite: the CAV's way until its body is
    clear of it; ``h_touch`` the HDV's until the bodies touch; :func:`crossing_area`), an
    HDV in the junction against a CAV before it at a crossing is judged there instead:
    the CAV goes first only if it is clear before the HDV, moving off now, touches it."""
    d_h, v_h, o_h = hdv.d, hdv.v, hdv.o
    d_c, v_c, o_c = cav.d, cav.v, cav.o
    if d_h <= 0.0 < d_c and hdv_has_priority and crossing:
        return True
    if d_h <= 0.0 or d_c <= 0.0:
        if not crossing:
            return o_h <= o_c
        if d_h <= 0.0 < d_c and math.isfinite(c_clear):
            # An HDV in the junction, a CAV still before it: SUMO's driver past its line
            # waits only for what is in its way there and then goes on (it had stood for
            # the CAV ahead of this one, and moved off as that one cleared). The CAV goes
            # first only if its body is clear of their area before the HDV, moving off
            # now, reaches where the bodies touch.
            return (cav_arrival(t, c_clear, v_c, accel, v_top)
                    > cav_arrival(t, h_touch, v_h, accel, v_top))
        # an HDV moving in the junction is predicted as the CAV is (one that had waited
        # at its internal stop goes on once it moves: at constant speed it would be first
        # only once the CAV could no longer stop before the area)
        p_h = (cav_arrival(t, o_h, v_h, accel, v_top) if v_h >= PREDICT_V_MIN
               else predicted_arrival(t, o_h, v_h))
        return p_h <= cav_arrival(t, o_c, v_c, accel, v_top)
    # moving too fast to stop before the junction: committed
    hdv_in, cav_in = d_h < v_h * v_h / (2.0 * decel), d_c < v_c * v_c / (2.0 * decel)
    if hdv_in or cav_in:
        if hdv_in and cav_in:
            return predicted_arrival(t, d_h, v_h) <= predicted_arrival(t, d_c, v_c)
        return hdv_in
    if hdv_must_yield:
        return False
    p_h = predicted_arrival(t, d_h, v_h)
    # a CAV at a merge is predicted as an HDV is: there the one that comes goes, and a CAV
    # that counted on its acceleration would be put after the HDV only once it could just
    # stop, then creep into the merge and go first again
    p_c = cav_arrival(t, d_c, v_c, accel, v_top) if crossing else predicted_arrival(t, d_c,
                                                                                    v_c)
    if hdv_has_priority:
        # where they cross, also out of the junction before the HDV is: a slow CAV there
        # first may still be on the conflict point when the HDV reaches it
        if crossing and cav_arrival(t, o_c, v_c, accel, v_top) > predicted_arrival(t, o_h,
                                                                                   v_h):
            return True
        return p_c + PRIORITY_GAP_S > p_h
    return p_h <= p_c


@njit(cache=True)
def stream_keys(t, vs, followers, leader, c):
    """Per step position and junction: the time the vehicle reaches the junction, raised
    for the ``followers`` to just after that of the vehicle ahead in their lane
    (``leader``, per follower) where that is later, along the whole chain of leaders
    (where an HDV is leader or follower, only while the leader has not left the junction):
    :func:`nominal_keys`, :func:`place_hdvs`, :func:`raise_behind_leaders`. ``vs`` the
    step's :class:`Vehicles`, ``c`` the :class:`RelationsArgs`.

    A CAV's time is the nominal one: entry time plus the distance to the junction over
    ``v_nominal``. An HDV does not follow the order: it is placed among the CAVs of the
    junction (in their order) just after the last one it will let go first
    (:func:`hdv_goes_first`: SUMO's right of way, ``prohibits[j, a, b]`` where link ``a``
    makes link ``b`` yield, and the predicted arrivals), re-placed every step, so that the
    CAVs yield to an HDV that will not yield to them. Only the CAVs whose link meets the
    HDV's at a CP of the junction (``foes``) place it: the others, its own lane followers
    among them, do not cross its way there. NaN where the path does not cross the
    junction."""
    is_cav, veh = c.is_cav, vs.veh
    k = nominal_keys(vs, c)
    any_hdv = False
    for r in range(followers.shape[0]):
        any_hdv = any_hdv or not is_cav[veh[followers[r]]]
    if any_hdv:
        place_hdvs(t, vs, followers, k, c)
    raise_behind_leaders(k, vs, followers, leader, c)
    return k


@njit(cache=True)
def nominal_keys(vs, c):
    """Per step position and junction: the vehicle's CZ entry time plus the distance from
    its CZ entry to the junction over ``c.v_nominal`` (NaN where its path does not cross
    the junction)."""
    veh, path = vs.veh, vs.path
    entry_t, junction_m, v_nominal = c.entry_t, c.junctions.entry_m, c.v_nominal
    shift = c.seq.shift
    n, nj = veh.shape[0], junction_m.shape[1]
    k = np.empty((n, nj))
    for i in range(n):
        for j in range(nj):
            d = junction_m[path[i], j]
            k[i, j] = (entry_t[veh[i]] + shift[veh[i]]
                       + (d / v_nominal if d > 0.0 else 0.0 * d))
    return k


@njit(cache=True)
def place_hdvs(t, vs, followers, k, c):
    """The keys of the HDVs among the ``followers`` (in place on ``k``, by step position and
    junction): at each junction they cross, just after the last CAV, in the CAVs' order,
    that lets the HDV go first (:func:`last_cav_first`); HDVs in one slot by their
    predicted arrival."""
    veh, path, x, v = vs.veh, vs.path, vs.x, vs.v
    is_cav, junction_m = c.is_cav, c.junctions.entry_m
    n, nj = veh.shape[0], junction_m.shape[1]
    cav_pos = np.empty(n, dtype=np.int64)
    for j in range(nj):
        nc = 0  # every located CAV of the junction, also those past it already
        for i in range(n):
            if is_cav[veh[i]] and math.isfinite(k[i, j]) and math.isfinite(x[i]):
                cav_pos[nc] = i
                nc += 1
        cs = cav_pos[:nc][np.argsort(k[cav_pos[:nc], j])]  # the CAVs in their order
        for r in range(followers.shape[0]):
            h = followers[r]
            if is_cav[veh[h]] or not math.isfinite(k[h, j]):
                continue
            d_h = junction_m[path[h], j] - x[h]
            last = last_cav_first(t, vs, h, j, d_h, cs, c)
            p_h = predicted_arrival(t, d_h, v[h]) - t
            tie = 1e-7 * p_h / (1.0 + p_h)  # HDVs in one slot: by their prediction
            if nc == 0:
                k[h, j] = t + p_h
            elif last < 0:
                k[h, j] = k[cs[0], j] - 1e-3 + tie
            elif last == nc - 1:
                k[h, j] = k[cs[last], j] + 1e-3 + tie
            else:
                lo, hi = k[cs[last], j], k[cs[last + 1], j]
                k[h, j] = lo + min(1e-3, 0.5 * (hi - lo)) * (0.5 + tie)


@njit(cache=True)
def last_cav_first(t, vs, h, j, d_h, cs, c):
    """The last of the CAVs ``cs`` (step positions, in their order at junction ``j``) that
    goes before the HDV at step position ``h`` (``d_h`` before the junction), -1 none; the
    pair's order is :func:`hdv_goes_first`'s, kept or overridden in ``c.decided`` by
    :func:`pair_order`. CAVs whose link does not meet the HDV's there (``foes`` 0) do not
    count."""
    veh, path, x, v = vs.veh, vs.path, vs.x, vs.v
    jn = c.junctions
    junction_m, junction_out, junction_link = jn.entry_m, jn.exit_m, jn.link
    prohibits, foes, junction_stop = jn.prohibits, jn.foes, jn.stop_m
    decel, accel, v_nominal, decided = c.decel, c.accel, c.v_nominal, c.decided
    cps, occupied_m = c.cps, c.occupied_m
    n_demand = c.entry_t.shape[0]
    lh = junction_link[path[h], j]
    hdv = Approach(d_h, v[h], junction_out[path[h], j] - x[h])
    last = -1
    # From the last CAV of the order to the first: ``waits_later`` once a CAV later in the
    # order, standing before the junction, goes before the HDV.
    waits_later = False
    for q in range(cs.shape[0] - 1, -1, -1):
        i = cs[q]
        lc = junction_link[path[i], j]
        meet = foes[j, lh, lc] if lh >= 0 and lc >= 0 else np.int8(1)
        d_c = junction_m[path[i], j] - x[i]
        if meet == 0:
            continue  # they do not meet here (a lane follower: its chain)
        must = lh >= 0 and lc >= 0 and prohibits[j, lc, lh]
        prio = lh >= 0 and lc >= 0 and prohibits[j, lh, lc]
        cav = Approach(d_c, v[i], junction_out[path[i], j] - x[i])
        h_touch = c_clear = math.nan
        if meet == 2 and d_h <= 0.0 < d_c and not x[h] <= junction_stop[path[h], j]:
            # the HDV in the junction, past its internal stop if it has one (NaN: none):
            # judged at the area it shares with the CAV (pair rule 1)
            a_h, z_c = crossing_area(path[h], path[i], j, cps, x[h], occupied_m)
            h_touch, c_clear = a_h - x[h], z_c + occupied_m - x[i]
        first = hdv_goes_first(t, hdv, cav, must, prio, meet == 2, decel, accel, v_nominal,
                               h_touch, c_clear)
        committed = d_c < v[i] * v[i] / (2.0 * decel)
        pair = veh[h] * n_demand + veh[i]
        first, keep = pair_order(first, decided.get(pair, np.int8(0)), meet, hdv, cav,
                                 junction_out[path[h], j] > x[h], committed, waits_later)
        if keep != 0:
            decided[pair] = keep
        if not first:
            last = max(last, q)
            waits_later = waits_later or (v[i] < PREDICT_V_MIN and d_c > 0.0)
    return last


@njit(cache=True)
def crossing_area(ph, pc, j, cps, x_h, occupied_m):
    """Where paths ``ph`` (an HDV's, at ``x_h``) and ``pc`` (a CAV's) share space at
    junction ``j`` (``cps``: :class:`ConflictPoints`), over the crossing points they share
    there that the HDV's body has not cleared (its front ``occupied_m`` past the point's
    clearance): on ``ph``, where the bodies first touch at the earliest (its distance less
    ``touch``); on ``pc``, where its body is clear of the latest (its distance plus
    ``clear``). NaN, NaN where there is none (merges are not crossings)."""
    h_touch, c_clear = math.inf, -math.inf
    for s in range(cps.count[ph]):
        g = cps.index[ph, s]
        if (cps.junction[g] != j or not math.isfinite(cps.clear[g])
                or x_h > cps.dist[ph, s] + cps.clear[g] + occupied_m):
            continue
        for q in range(cps.count[pc]):
            if cps.index[pc, q] == g:
                h_touch = min(h_touch, cps.dist[ph, s] - cps.touch[g])
                c_clear = max(c_clear, cps.dist[pc, q] + cps.clear[g])
    if c_clear == -math.inf:
        return math.nan, math.nan
    return h_touch, c_clear


@njit(cache=True)
def pair_order(first, old, meet, hdv, cav, hdv_not_out, committed, waits_later):
    """Whether the HDV goes before the CAV (``hdv``, ``cav``: :class:`Approach`), from
    :func:`hdv_goes_first`'s ``first`` and the pair's ``old`` value in ``decided`` (0 none,
    1 the HDV, 2 the CAV, 3 on: the HDV, both waiting at their stop lines for that many
    steps less 2); ``meet`` 1 where their links merge, 2 where they cross;
    ``hdv_not_out``: the HDV has not left the junction; ``committed``: the CAV can no
    longer stop before it; ``waits_later``: a CAV later in the order, standing before the
    junction, goes before the HDV. Returns ``(first, value)``, ``value`` the pair's new
    value in ``decided`` (0: left as it is)."""
    d_h, v_h, d_c, v_c = hdv.d, hdv.v, cav.d, cav.v
    # Once the CAV cannot stop before the junction, the pair's order stays as it was
    # then: a late flip would leave it no way to yield. But a CAV in the junction does
    # not wait for an HDV standing before it (SUMO's driver waits for the CAV there: a
    # standoff), nor for one standing in it that the prediction now puts after it.
    if (meet == 2 and v_c < PREDICT_V_MIN <= v_h and d_h < STOP_LINE_M and hdv_not_out):
        # A CAV standing, an HDV moving off its stop line or in the junction: SUMO's
        # driver goes as it sees the CAV stand (it is told 0: HOLD_V), and the CAV waits
        # until it is through.
        return True, np.int8(1)
    if (meet == 1 and d_h <= 0.0 < d_c and PREDICT_V_MIN <= v_h and hdv_not_out
            and not committed):
        # At a merge an HDV moving in the junction goes before a CAV that can still stop
        # before it: SUMO's driver in the junction does not yield to a vehicle not yet in
        # it, and a standing CAV's short way to the merge says nothing of when it gets there
        # (put first, it creeps into the HDV's side). Not where they cross: there a CAV
        # held for such an HDV went later in front of a major-road driver whose gap pair
        # rule 4 misjudged (city's drain test).
        return True, np.int8(1)
    if meet == 1 and (d_c <= 0.0 or d_h <= 0.0):
        # In a merge the order is where they are (nothing to keep): a CAV held to an HDV
        # now behind it would stop in the junction, and the HDV wait for it. An HDV
        # standing before the junction waits for a CAV in it: SUMO's driver takes it for
        # its leader there.
        if d_c <= 0.0 < d_h and v_h < PREDICT_V_MIN:
            first = False
        return first, np.int8(1) if first else np.int8(2)
    if (d_c <= 0.0 and v_h < PREDICT_V_MIN and old != 0 and old != 2
            and (d_h > 0.0 or not first)):
        # The CAV in the junction, the HDV standing (before it, or in it and predicted
        # after the CAV): the CAV goes, whatever was decided (held to an HDV that waits
        # for it, each would wait for the other).
        return False, np.int8(2)
    if (old != 2 and first and 0.0 < d_c and (d_c < STOP_LINE_M or waits_later)
            and 0.0 < d_h < STOP_LINE_M and v_c < PREDICT_V_MIN and v_h < PREDICT_V_MIN):
        # Both waiting, the HDV at its stop line, the CAV for the HDV at its own, or
        # anywhere before the junction where the HDV lets a standing CAV later in the
        # order go first: after STANDOFF_STEPS the CAV goes (the HDV waits for someone
        # else, and through the CAVs' own order that is the CAV, or the later CAV that
        # waits for this one: a standoff otherwise). The value counts the steps from 3
        # on (still the HDV first).
        waited = (old - 2 if old >= 3 else 0) + 1
        if waited >= STANDOFF_STEPS:
            return False, np.int8(2)
        return True, np.int8(waited + 2)
    if old == 2 and first and v_h < PREDICT_V_MIN and 0.0 < d_h < STOP_LINE_M:
        return False, np.int8(0)  # the HDV still waits at its line: the CAV goes on
    if committed and old != 0:
        return old != 2, np.int8(0)
    return first, np.int8(1) if first else np.int8(2)


@njit(cache=True)
def lane_leaders(n, followers, leader):
    """Per step position (``n`` of them): the position of its lane leader (``leader`` per
    ``followers`` row), -1 none."""
    lead = np.full(n, -1, dtype=np.int64)
    for r in range(followers.shape[0]):
        lead[followers[r]] = leader[r]
    return lead


@njit(cache=True)
def raise_behind_leaders(k, vs, followers, leader, c):
    """The keys of the ``followers`` raised (in place on ``k``) to just after their lane
    leader's (``leader`` per follower; :data:`STREAM_GAP_S`) where that is later, along
    the whole chain of leaders, front first; where an HDV is leader or follower, only at
    the junctions the leader has not left."""
    veh, path, x = vs.veh, vs.path, vs.x
    is_cav, junction_out = c.is_cav, c.junctions.exit_m
    n, nj = veh.shape[0], k.shape[1]
    lead = lane_leaders(n, followers, leader)
    done = np.zeros(n, dtype=np.bool_)
    for f in front_first(lead, followers):
        ld = lead[f]
        if ld >= 0 and done[ld]:
            # A leader that has left the junction raises no HDV there, and no vehicle
            # behind an HDV: its key there is moot (an HDV is placed by the CAVs it met,
            # also those it has passed), and it would put a main-road HDV after the
            # whole ramp queue, whose CAVs would then drive into the merge in front of
            # it. Among CAVs the chain stays (their keys are nominal).
            human = not (is_cav[veh[ld]] and is_cav[veh[f]])
            for j in range(nj):
                if human and x[ld] >= junction_out[path[ld], j]:
                    continue
                if k[ld, j] + STREAM_GAP_S > k[f, j]:  # False where either is NaN
                    k[f, j] = k[ld, j] + STREAM_GAP_S
        done[f] = True


@dataclass
class Relations:
    """One step's relations for the controlled CAVs (positions index the step arrays), as
    :func:`relations` packs them (one array per dtype and length: each array a compiled
    call returns costs about 0.35 us)."""

    cavs: np.ndarray       # positions of the controlled CAVs in the step arrays
    leader: np.ndarray     # per CAV: position of its rear-end leader or -1
    gap: np.ndarray        # per CAV: front-to-front gap to that leader (m) or NaN
    rows_i: np.ndarray     # (ROW_INT, m): the (vehicle, CP) rows of every located vehicle
    rows_f: np.ndarray     # (ROW_FLOAT, m): CP distance L, distance to go d, junction entry J

    @property
    def rows(self) -> CPRows:
        """The rows as :class:`ocbf_traffic.sim.traffic.CPRows`."""
        veh, slot, cp, branch, _ = self.rows_i
        return CPRows(veh, slot, cp, self.rows_f[0], self.rows_f[1], branch)

    @property
    def pred(self) -> np.ndarray:
        """Per row: the row of its conflict predecessor (crossing order) or -1."""
        return self.rows_i[4]


#: Rows of :attr:`Relations.rows_i` and :attr:`Relations.rows_f`.
ROW_INT = ("veh", "slot", "cp", "branch", "pred")
ROW_FLOAT = ("L", "d", "J")

#: Rows of :attr:`Coordinator.ref`: the live reference (plan start time and position,
#: u* = a tau + b on [0, tf], then cruise at vf; its length and cost), then the entry
#: reference kept for the records.
REF_ROWS = ("t0", "tf", "a", "b", "v0", "vf", "x0", "L", "cost", "entry_tf", "entry_cost",
            "entry_L")
_REF_INIT = (np.nan, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0, np.nan, np.nan, np.nan, np.nan, np.nan)


class Coordinator:
    """Keeps the CAVs of one run; arrays are indexed like the demand table."""

    def __init__(self, table: PathTable, n_vehicles: int, *, alpha: float, u_min: float,
                 u_max: float, policy: Fifo = fifo_entry, entry_x: float = -math.inf,
                 is_cav: np.ndarray | None = None, occupied_m: float = 7.0,
                 commit_decel: float = 1.5, dr_depth: int = 0, dr_phi: float = 0.0,
                 dr_delta: float = 0.0,
                 dr_min_gain_s: float = 0.0):
        """``entry_x``: a located vehicle enters the CZ once its (measured) ``x`` is at least
        this: ``-inf`` where vehicles are inserted at their CZ entry (the generated demand:
        the first sight is the entry, whatever the sensing noise), about 0 where they come
        from upstream (a route file's vehicles, located before they reach the CZ).
        ``dr_depth > 0``: dynamic resequencing of the ``policy``'s order
        (:mod:`ocbf_traffic.control.sequencing`), meeting vehicles ``dr_phi v + dr_delta``
        apart, a reorder taken where it saves more than ``dr_min_gain_s`` seconds' worth of
        the objective (``beta`` times it)."""
        self.table = table
        self.entry_x = float(entry_x)
        # Braking of the HDVs' SUMO type (the CAVs' limit): within that distance of a
        # junction an HDV can no longer stop before it.
        self.hdv_decel = -float(u_min)
        # An HDV within this of a CP's far side (its length and 2 m) still occupies it.
        self.occupied_m = float(occupied_m)
        # Above this braking a CAV is not re-ordered (commit_order): a comfortable one.
        self.commit_decel = float(commit_decel)
        # Per demand index: True for a CAV (the others are SUMO's drivers); a CAV back in a
        # zone it left is SUMO's for that pass (cz_transitions clears it here), a CAV again
        # in the next zone (new_passes).
        self.is_cav = (np.ones(n_vehicles, dtype=np.bool_) if is_cav is None
                       else np.asarray(is_cav, dtype=np.bool_).copy())
        self._cav0 = self.is_cav.copy()
        # Per (HDV, CAV) pair, keyed HDV * n + CAV by demand index: who goes first at their
        # junction (1 the HDV, 2 the CAV; 3 on: the HDV, both waiting at their stop lines
        # for that many steps less 2), kept once the CAV is committed; under negative keys
        # -(s n + r) - 1 the CAV pairs of :func:`inside_first` (CAV s inside the junction
        # before CAV r). A dict: only the pairs that meet, whatever the number of vehicles.
        self.decided = new_decided()
        # The commit order of every (vehicle, CP) (:func:`commit_order`).
        self.commits = new_commits()
        # Per CAV (demand index): the HDV it waits for this step (:func:`yielding`), -1 none.
        self.yield_to = np.full(n_vehicles, -1, dtype=np.int64)
        self.policy = policy
        self.beta = float(beta_from_alpha(alpha, u_min, u_max))
        self.cp_arrival = arrival_points(table)
        n = n_vehicles
        # DR's places (a shift of each CAV's keys) and what it did; FIFO with depth 0.
        self.seq: Resequencing = resequencing(
            n, depth=dr_depth, beta=self.beta, phi=dr_phi, delta=dr_delta, brake=self.commit_decel,
            gain=self.beta * dr_min_gain_s,
            v_nominal=float(policy.v_nominal))
        # 0 not yet entered, 1 in CZ, 2 exited, 3 to leave at the next step (passes_back)
        self.status = np.zeros(n, dtype=np.int8)
        self.entry_t = np.full(n, np.nan)
        # The references (REF_ROWS): rows of one array, one argument for the compiled step,
        # each also an attribute. Re-plans restart the live one from the current state.
        self.ref = np.array(_REF_INIT)[:, None].repeat(n, axis=1)
        (self.ref_t0, self.ref_tf, self.ref_a, self.ref_b, self.ref_v0, self.ref_vf,
         self.ref_x0, self.ref_L, self.ref_cost, self.entry_tf, self.entry_cost,
         self.entry_L) = self.ref
        self.replans = np.zeros(n, dtype=np.int64)
        # The run-constant arguments of :func:`relations`, built once, as one object
        # (:data:`RELATIONS_ARGS`), loaded here with the step arrays' types (an empty step).
        self._tables = RelationsArgs(
            self.status, self.entry_t, self.entry_x, self.is_cav, table.lanes, table.shared,
            table.cps, table.junctions, self.cp_arrival, float(policy.v_nominal),
            self.hdv_decel, CAV_PREDICT_ACCEL * float(u_max), self.occupied_m, self.decided,
            self.commits, self.commit_decel, self.yield_to, self.seq)
        e_f, e_i = np.zeros(0), np.zeros(0, dtype=np.int64)
        relations(0.0, e_f, e_f, e_i, e_i, e_i, self._tables)

    def new_passes(self, qs: np.ndarray) -> None:
        """Vehicles ``qs`` (demand indices) start a pass in another zone: not entered there
        yet (their entry, reference and order are made anew), CAVs again if they were,
        their re-plans counted anew and the right of way decided with HDVs forgotten."""
        self.status[qs] = 0
        self.entry_t[qs] = np.nan  # (a key from the last zone's entry would put it first)
        self.is_cav[qs] = self._cav0[qs]
        self.replans[qs] = 0
        self.yield_to[qs] = -1
        forget(self.seq, qs)
        forget_pairs(self.decided, np.asarray(qs, dtype=np.int64), self.status.shape[0])

    def passes_back(self, qs: np.ndarray) -> None:
        """Vehicles ``qs`` (demand indices) came back into the zone they are in, straight on
        from their last pass's exit (:meth:`~ocbf_traffic.sim.traffic.RouteMatcher.
        passes_back`): those still in it leave it at the next step (:func:`cz_transitions`;
        a CAV is released) and are back in it, driven by SUMO."""
        qs = np.asarray(qs, dtype=np.int64)
        self.status[qs[self.status[qs] == 1]] = 3

    def update(self, t: float, veh: np.ndarray, path: np.ndarray, lane: np.ndarray,
               x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, Relations]:
        """Register entries and exits; return (entered, exited, relations).

        ``entered``/``exited`` are positions in the step arrays of the CAVs that entered the
        CZ (and need a reference) or left it this step.
        """
        # One compiled call (:func:`relations`): transitions, leaders, CP rows, the order.
        idx, ne, nx, nc, rows_i, rows_f, gap = relations(float(t), x, v, path, veh, lane,
                                                         self._tables)
        entered, exited = idx[:ne], idx[ne:ne + nx]
        if ne:
            tb = self.table
            self._plan(t, veh[entered], x[entered], v[entered], tb.lanes.exit_m[path[entered]],
                       entry=True)
        c = ne + nx
        return entered, exited, Relations(idx[c:c + nc], idx[c + nc:], gap, rows_i, rows_f)

    def _plan(self, t: float, vi: np.ndarray, x: np.ndarray, v: np.ndarray,
              end: np.ndarray, entry: bool = False) -> None:
        """Unconstrained optimal reference from the current state to the end point ``end``
        (:func:`store_plans`; ``entry``: also the entry reference)."""
        x, v, end = (np.asarray(a, dtype=float) for a in (x, v, end))
        if not store_plans(float(t), np.asarray(vi, dtype=np.int64), x, v, end, self.beta,
                           self.ref, entry):
            self.plan_error(x, v, end)

    def plan_error(self, x: np.ndarray, v: np.ndarray, end: np.ndarray) -> None:
        """A plan's input was rejected (:func:`store_plans`): the planner names the bad
        value (raises)."""
        unconstrained(np.maximum(end - x, 1e-3), np.maximum(v, 0.0), self.beta)
        raise AssertionError("plan rejected an input that unconstrained accepts")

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
        u, v_ref, x_ref, ok = track(float(t), vi, x, v, end, float(tol), self.beta, self.ref,
                                    self.replans)
        if not ok:  # a re-plan's input was rejected: the planner names the bad value
            u, v_ref, x_ref, lost = reference_lost(float(t), vi, self.ref, v, x, end,
                                                   float(tol))
            self.replan(t, vi[lost], x[lost], v[lost], end[lost])
        return u, v_ref, x_ref

    def reference(self, t: float, vi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u*, v*, x*) of the references of demand indices ``vi`` at time ``t``.

        ``u* = a tau + b`` on the plan's interval, then 0; ``v*`` and ``x*`` its integrals
        (``tau`` = time since the plan started; :func:`ocbf_traffic.control.optimal.reference`).
        """
        return reference(float(t), vi, self.ref_t0, self.ref_tf, self.ref_a, self.ref_b,
                                self.ref_v0, self.ref_vf, self.ref_x0)


# --- compiled loops --------------------------------------------------------------------------


@njit(cache=True)
def cz_transitions(t, x, path, veh, c):
    """CZ entries and exits of one step (:meth:`Coordinator.update`; ``c`` the
    :class:`RelationsArgs`).

    A located vehicle (finite ``x``) is in the CZ while ``c.entry_x <= x <=
    c.lanes.exit_m[path]``; ``c.status`` (0 not entered, 1 in the CZ, 2 exited, 3 leaving
    now: :meth:`Coordinator.passes_back`) and ``c.entry_t`` are updated in place for every
    vehicle, CAV or not (``c.is_cav`` per demand index). A vehicle back in the CZ after it
    left is driven by SUMO: it counts as an HDV from then on (``is_cav`` in place). Returns
    positions in the step arrays: ``(entered, exited, cavs, located, hdvs)``: the CAVs that
    entered, left, are in the CZ, every located vehicle, the HDVs in the CZ.
    """
    exit_m, status, entry_t, entry_x, is_cav = (c.lanes.exit_m, c.status, c.entry_t,
                                                c.entry_x, c.is_cav)
    n = x.shape[0]
    entered = np.empty(n, dtype=np.int64)
    exited = np.empty(n, dtype=np.int64)
    cavs = np.empty(n, dtype=np.int64)
    located = np.empty(n, dtype=np.int64)
    hdvs = np.empty(n, dtype=np.int64)
    ne = nx = nc = nl = nh = 0
    for i in range(n):
        known = math.isfinite(x[i])
        if known:
            located[nl] = i
            nl += 1
        in_cz = known and x[i] >= entry_x and x[i] <= exit_m[path[i]]
        q = veh[i]
        st = status[q]
        cav = is_cav[q]
        if st == 3:  # its pass ended at its path's exit, where the next began
            if cav:
                exited[nx] = i
                nx += 1
            status[q] = st = 2
        if in_cz and st == 0:
            if cav:
                entered[ne] = i
                ne += 1
            status[q] = 1
            entry_t[q] = t
        elif st == 1 and not in_cz:
            if cav:
                exited[nx] = i
                nx += 1
            status[q] = 2
        elif st == 2 and in_cz and cav:
            # back in the CZ (a route that comes back): SUMO drives it, so it is ordered as
            # SUMO will make it go, as an HDV (is_cav cleared in place), not by its old key
            is_cav[q] = False
            cav = False
        if status[q] == 1 or (status[q] == 2 and in_cz):
            if cav:
                cavs[nc] = i
                nc += 1
            else:
                hdvs[nh] = i
                nh += 1
    return entered[:ne], exited[:nx], cavs[:nc], located[:nl], hdvs[:nh]


@njit(cache=True)
def reference_lost(t, vi, ref, v, x, end, tol):
    """:func:`reference` of ``vi`` (from ``ref``, rows :data:`REF_ROWS`) plus the CAVs that
    lost theirs: the speed error is above ``tol`` and the CAV is more than 1 m before its
    plan's end point ``end``. Returns ``(u*, v*, x*, lost)`` (``lost``: positions in
    ``vi``)."""
    u_o, v_o, x_o = reference(t, vi, ref[0], ref[1], ref[2], ref[3], ref[4], ref[5], ref[6])
    n = vi.shape[0]
    lost = np.empty(n, dtype=np.int64)
    k = 0
    for r in range(n):
        if abs(v[r] - v_o[r]) > tol and x[r] < end[r] - 1.0:
            lost[k] = r
            k += 1
    return u_o, v_o, x_o, lost[:k]


@njit(cache=True)
def track(t, vi, x, v, end, tol, beta, ref, replans):
    """:func:`reference_lost`, then :func:`plan` from the current state for the lost CAVs,
    stored in place in ``ref`` (rows :data:`REF_ROWS`; their reference restarts at ``t``),
    and their new reference. Returns ``(u*, v*, x*, ok)``; ``ok`` is False if a re-plan's
    input was rejected (nothing of that CAV is stored then)."""
    t0, tf, a, b, v0, vf, x0, ref_L, cost = (ref[0], ref[1], ref[2], ref[3], ref[4], ref[5],
                                             ref[6], ref[7], ref[8])
    u_o, v_o, x_o, lost = reference_lost(t, vi, ref, v, x, end, tol)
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
def store_plans(t, vi, x, v, end, beta, ref, entry):
    """:func:`plan` for the vehicles ``vi`` (demand indices) from ``(x, v)`` to ``end``
    (``L = max(end - x, 1e-3)``, ``v0 = max(v, 0)``), stored in ``ref`` (rows
    :data:`REF_ROWS`) as their live reference starting at ``t`` and, with ``entry``, as
    their entry reference too. Returns False (nothing stored) for input :func:`plan`
    rejects."""
    n = vi.shape[0]
    L, v0 = np.empty(n), np.empty(n)
    for q in range(n):
        d, w = end[q] - x[q], v[q]
        L[q] = 1e-3 if d <= 1e-3 else d  # np.maximum's: NaN kept, and v0 -0.0 -> 0.0
        v0[q] = 0.0 if w <= 0.0 else w
    a, b, tf, vf, cost, ok = plan(L, v0, beta)
    if not ok:
        return False
    for q in range(n):
        i = vi[q]
        ref[0, i], ref[1, i], ref[2, i], ref[3, i] = t, tf[q], a[q], b[q]
        ref[4, i], ref[5, i], ref[6, i], ref[7, i], ref[8, i] = v0[q], vf[q], x[q], L[q], cost[q]
        if entry:
            ref[9, i], ref[10, i], ref[11, i] = tf[q], cost[q], L[q]
    return True


@njit(cache=True)
def new_decided():
    """An empty :attr:`Coordinator.decided`, by a cached function: ``Dict.empty`` called
    from Python compiles the dict's constructor in every process (about 0.1 s)."""
    return Dict.empty(key_type=types.int64, value_type=types.int8)


@njit(cache=True)
def forget_pairs(decided, qs, n):
    """Drop every pair of :attr:`Coordinator.decided` that involves one of the vehicles
    ``qs`` (keys ``HDV * n + CAV``, and ``-(s n + r) - 1``)."""
    gone = set()
    for q in qs:
        gone.add(q)
    drop = []
    for key in decided:
        k = -key - 1 if key < 0 else key
        if k // n in gone or k % n in gone:
            drop.append(key)
    for key in drop:
        del decided[key]


@njit(cache=True)
def new_commits():
    """An empty :attr:`Coordinator.commits` (cached, as :func:`new_decided`)."""
    return Dict.empty(key_type=types.int64, value_type=types.float64)


#: How close (m) before a CP an HDV always counts as occupying it (more where the bodies
#: touch further out: the CP's ``cp_touch``).
OCCUPY_AHEAD_M = 2.0


@njit(cache=True)
def occupied_points(pred, rows, vs, c):
    """A CAV never passes a CP that an HDV from another branch occupies (its front within
    :data:`OCCUPY_AHEAD_M` before the point, or its rear not yet past it: ``d`` down to
    ``-occupied_m``), whatever the order says: that HDV becomes the CAV's predecessor
    there (in place), where it is the more restrictive one. An HDV may stop on a point
    (a left turn waiting inside the junction) or go against its predicted place.

    For a CAV that can still stop before the point's area (its bodies' touch distance
    ``cp_touch``, at ``decel``) the HDV occupies the point once its body is in that area:
    SUMO's internal stop of a left-turner may lie inside it, and SUMO holds it there for
    the CAV as much as for any other foe, so the CAV that drives on hits it. ``rows`` the
    step's :class:`CPRows`, ``vs`` its :class:`Vehicles`, ``c`` the :class:`RelationsArgs`
    (``occupied_m``, ``cps.touch``, ``decel``)."""
    r_veh, r_cp, r_branch, r_d = rows.veh, rows.cp, rows.branch, rows.d
    veh, v = vs.veh, vs.v
    is_cav, occupied_m, cp_touch, decel = c.is_cav, c.occupied_m, c.cps.touch, c.decel
    m = r_cp.shape[0]
    for r in range(m):
        i = r_veh[r]
        if not is_cav[veh[i]] or r_d[r] <= 0.0:
            continue
        before_area = _can_stop(r_d[r], cp_touch[r_cp[r]], v[i], decel)
        best = -1
        for s in range(m):
            area = max(OCCUPY_AHEAD_M, cp_touch[r_cp[s]]) if before_area else OCCUPY_AHEAD_M
            if (r_cp[s] != r_cp[r] or r_branch[s] == r_branch[r] or is_cav[veh[r_veh[s]]]
                    or r_d[s] > area or r_d[s] < -occupied_m):
                continue
            if best < 0 or r_d[s] > r_d[best]:
                best = s
        if best >= 0 and (pred[r] < 0 or r_d[best] > r_d[pred[r]]):
            pred[r] = best


#: Where the keys of committed CAVs start (:func:`commit_order`): below every other key (an
#: entry time, >= 0 s), with places resolved to well below :data:`LEADER_PLACE`.
COMMIT_BASE = -1e9

#: Below every key: how a row whose vehicle has passed its point is sorted, before those
#: still coming, the furthest past first (:func:`commit_order` for the CAVs that commit
#: there, :func:`crossing_keys` with HDVs in the CZ).
PASSED_KEY = -1e12

#: How much earlier a place (:func:`commit_order`) a CAV takes than the committed CAV
#: behind it in its lane: less than the 1 between two commits, for chains of up to 1000.
LEADER_PLACE = 1e-3

#: The key of :attr:`Coordinator.commits` that counts the times the order gave way to
#: physics (:func:`commit_order`).
PHYSICS_KEY = -2


@njit(cache=True)
def physics_overrides(commits) -> float:
    """How often :func:`commit_order` gave way to physics (compiled: a typed dict's ``get``
    from Python would compile at every run's start)."""
    return commits.get(PHYSICS_KEY, 0.0)


@njit(cache=True)
def cycles_broken(commits) -> float:
    """How many circles of waits :func:`break_wait_cycles` broke (compiled, as above)."""
    return commits.get(CYCLE_KEY, 0.0)


@njit(cache=True)
def _can_stop(d, touch, v, brake):
    """Whether a vehicle ``d`` metres before a point, at ``v``, can still stop before the
    point's area (``touch`` metres before it; NaN: the point) braking at ``brake``."""
    c = touch if math.isfinite(touch) else 0.0
    return d > 0.0 and d - c >= v * v / (2.0 * brake)


@njit(cache=True)
def row_starts(r_veh, n):
    """Each vehicle's rows (grouped by vehicle, as :func:`_cp_rows` gives them): those of
    step position ``i`` are ``first[i]`` to ``first[i + 1]``."""
    m = r_veh.shape[0]
    first = np.full(n + 1, m, dtype=np.int64)
    for r in range(m - 1, -1, -1):
        first[r_veh[r]] = r
    for i in range(n - 1, -1, -1):
        if first[i] == m or first[i] > first[i + 1]:
            first[i] = first[i + 1]
    return first


@njit(cache=True)
def close_commitment(want, seed, rows, first, cp_touch, reach):
    """Commitment carries on along a path (in place on ``want``, per row of ``rows``): a CAV
    committed at a CP (``seed``) is committed as well at the CPs after it, on its path, that
    are less than ``reach`` (a car's length and a margin) plus their own touch distance
    (``cp_touch`` per CP code) further on: stopping there it would still stand in the first
    one's area. ``first``: each vehicle's first row (:func:`row_starts`)."""
    r_veh, r_cp, r_L = rows.veh, rows.cp, rows.L
    for r in range(want.shape[0]):
        if not (seed[r] or want[r]):  # also what this loop committed: the rule carries on
            continue
        i = r_veh[r]
        for s in range(first[i], first[i + 1]):
            if s == r or want[s] or r_L[s] <= r_L[r]:
                continue
            c = cp_touch[r_cp[s]]
            c = c if math.isfinite(c) else 0.0
            if r_L[s] - r_L[r] < reach + c:
                want[s] = True


@njit(cache=True)
def commit_order(key, rows, vs, followers, leader, c):
    """The physical part of the crossing order (in place on the ``rows``' ``key``), in the
    steps without HDVs in the CZ (with them, :func:`committed_first` per step: the places
    would sort a committed CAV before an HDV that SUMO's right of way sends first). ``vs``
    the step's :class:`Vehicles`, ``c`` the :class:`RelationsArgs`.

    A CAV *commits* at a junction (``c.cps.junction`` per CP code) once it can no longer
    stop before the conflict area of one of its CPs there at ``c.commit_decel``, a
    comfortable deceleration (``d - touch < v^2 / (2 commit_decel)``, ``c.cps.touch`` how
    far before the point two cars can touch; also once in the area or past the point): a
    later change of the order would make it brake harder than that. It then takes the next
    *place* there and goes at every CP of that junction by it, before every CAV that has
    not committed there; the others follow by key. Every CAV ahead of a committed one in
    its lane (its chain of ``leader`` s, per ``followers`` row) that crosses that junction
    too takes a place just before it (:data:`LEADER_PLACE`): it cannot be passed. One
    exception, physics: a CAV that commits already unable to stop before a CP's area even
    at ``c.decel`` (``|u_min|``; it appeared inside the zone at speed) takes a place just
    before the committed CAVs there that still could stop at that braking; one that commits
    at a point it has already passed (it had no place there: steps with HDVs order by their
    own rule) just before every committed CAV still coming to it, which would otherwise
    lose it as its lateral predecessor. Nor at the ``c.cp_arrival`` points (the pure merges
    of :func:`arrival_points`), ordered by nominal arrival there.

    Invariants (``tests/control/test_commit_order.py``): a CAV that cannot stop before a CP is
    committed at every CP of that junction; its place only ever moves earlier, and only to
    stay behind a lane leader or by the physics exception; no CAV is behind one that
    committed there after it (but by that exception), nor behind one that has not
    committed; a committed CAV's lane leaders are before it. One place orders the committed
    CAVs at every point of a junction and their lane leaders are before them, so at each
    junction the one with the first place waits for nobody there: it can go, and so the
    next (no cycle of committed CAVs waiting for one another at a junction). Per junction
    and not for the whole zone: a CAV committed at a junction 150 m before the next would
    have every CAV that can barely stop at the next one yield.

    ``c.commits`` holds each place under ``q * n_junction + j`` (demand index ``q``,
    junction code ``j``), at ``-1`` the next place, at :data:`PHYSICS_KEY` how often the
    physics exception applied."""
    r_cp, arrival = rows.cp, c.cp_arrival
    slot, place_r = held_places(rows, vs, c)
    want = commits_wanted(key, rows, vs, place_r, c)
    take_places(want, rows, vs, slot, place_r, c)
    leaders_before(rows, vs, followers, leader, slot, place_r, c)
    for r in range(key.shape[0]):
        if math.isfinite(place_r[r]) and not arrival[r_cp[r]]:
            key[r] = COMMIT_BASE + place_r[r]


@njit(cache=True)
def held_places(rows, vs, c):
    """Per row of ``rows``: its (vehicle, junction) key in ``c.commits`` (``q * n_junction
    + j``), and the place a CAV holds there (NaN: none yet); :func:`commit_order`."""
    r_veh, r_cp, veh = rows.veh, rows.cp, vs.veh
    is_cav, cp_junction, commits = c.is_cav, c.cps.junction, c.commits
    n_junction = c.junctions.entry_m.shape[1]
    m = r_veh.shape[0]
    slot = np.empty(m, dtype=np.int64)
    place_r = np.full(m, np.nan)
    for r in range(m):
        slot[r] = veh[r_veh[r]] * n_junction + cp_junction[r_cp[r]]
        if is_cav[veh[r_veh[r]]] and slot[r] in commits:
            place_r[r] = commits[slot[r]]
    return slot, place_r


@njit(cache=True)
def commits_wanted(key, rows, vs, place_r, c):
    """The (CAV, junction) pairs that commit now (:func:`commit_order`), per step position
    and junction code: the lowest ``key`` of the pair's rows, where the CAV, without a
    place there yet (``place_r`` per row), can no longer stop before a point's area at
    ``c.commit_decel`` (past a point: :data:`PASSED_KEY` plus its distance, before those
    still coming, the furthest past first); inf elsewhere."""
    r_veh, r_cp, r_d, veh, v = rows.veh, rows.cp, rows.d, vs.veh, vs.v
    is_cav, arrival, cp_touch, cp_junction = c.is_cav, c.cp_arrival, c.cps.touch, c.cps.junction
    decel, n_junction = c.commit_decel, c.junctions.entry_m.shape[1]
    want = np.full((v.shape[0], n_junction), np.inf)
    for r in range(key.shape[0]):
        i = r_veh[r]
        if not is_cav[veh[i]] or arrival[r_cp[r]] or math.isfinite(place_r[r]):
            continue
        ct = cp_touch[r_cp[r]]
        ct = ct if math.isfinite(ct) else 0.0
        if r_d[r] <= 0.0 or r_d[r] - ct < v[i] * v[i] / (2.0 * decel):
            jn = cp_junction[r_cp[r]]
            # past a point: before those still coming, the furthest past first
            want[i, jn] = min(want[i, jn], key[r] if r_d[r] > 0.0 else PASSED_KEY + r_d[r])
    return want


@njit(cache=True)
def take_places(want, rows, vs, slot, place_r, c):
    """The pairs of ``want`` (:func:`commits_wanted`) take the next places in
    ``c.commits``, by their keys (ties by vehicle, then junction), and their rows those
    places (``place_r``, in place; ``slot`` per row from :func:`held_places`); then the
    physics exception (:func:`physics_place`)."""
    r_veh, r_cp, veh = rows.veh, rows.cp, vs.veh
    cp_junction, commits = c.cps.junction, c.commits
    n_junction = c.junctions.entry_m.shape[1]
    wi, wj = np.nonzero(np.isfinite(want))
    if wi.shape[0] == 0:
        return
    new = np.empty(wi.shape[0], dtype=np.int64)
    new_key = np.empty(wi.shape[0])
    for q in range(wi.shape[0]):
        new[q], new_key[q] = veh[wi[q]] * n_junction + wj[q], want[wi[q], wj[q]]
    new = new[np.argsort(new_key, kind="mergesort")]
    nxt = commits.get(-1, 0.0)
    for k in new:
        commits[k] = nxt
        nxt += 1.0
    commits[-1] = nxt
    for r in range(r_veh.shape[0]):
        if np.isfinite(want[r_veh[r], cp_junction[r_cp[r]]]):
            place_r[r] = commits[slot[r]]
    for k in new:
        physics_place(k, rows, vs, slot, place_r, c)


@njit(cache=True)
def physics_place(k, rows, vs, slot, place_r, c):
    """The physics exception of :func:`commit_order` for the pair that just committed under
    ``k`` in ``c.commits``: unable to stop before a point's area at ``c.decel``, it moves
    just before the committed CAVs there that still could (past the point: before every
    committed CAV still coming to it), and the move is counted under
    :data:`PHYSICS_KEY` (``place_r`` per row, in place)."""
    r_veh, r_cp, r_d, v = rows.veh, rows.cp, rows.d, vs.v
    arrival, cp_touch, brake, commits = c.cp_arrival, c.cps.touch, c.decel, c.commits
    m = r_veh.shape[0]
    target = commits[k]
    for r in range(m):
        if (slot[r] != k or arrival[r_cp[r]]
                or _can_stop(r_d[r], cp_touch[r_cp[r]], v[r_veh[r]], brake)):
            continue
        past = r_d[r] <= 0.0
        lo, hi = -np.inf, np.inf
        for s in range(m):
            if (r_cp[s] == r_cp[r] and r_veh[s] != r_veh[r] and math.isfinite(place_r[s])
                    and (r_d[s] <= r_d[r] if past else
                         not _can_stop(r_d[s], cp_touch[r_cp[s]], v[r_veh[s]], brake))):
                lo = max(lo, place_r[s])
        for s in range(m):
            if (r_cp[s] == r_cp[r] and r_veh[s] != r_veh[r] and place_r[s] > lo
                    and (r_d[s] > r_d[r] if past else
                         _can_stop(r_d[s], cp_touch[r_cp[s]], v[r_veh[s]], brake))):
                hi = min(hi, place_r[s])
        if hi < target:
            target = 0.5 * (lo + hi) if math.isfinite(lo) else hi - 1.0
    if target < commits[k]:
        commits[k] = target
        commits[PHYSICS_KEY] = commits.get(PHYSICS_KEY, 0.0) + 1.0
        for r in range(m):
            if slot[r] == k:
                place_r[r] = target


@njit(cache=True)
def leaders_before(rows, vs, followers, leader, slot, place_r, c):
    """Lane leaders just before a committed CAV, at the junctions they cross too
    (:func:`commit_order`): walking from each committed (CAV, junction) pair along its
    chain of CAV lane leaders (``leader`` per ``followers`` row), each one that crosses the
    junction and has no earlier place there takes one :data:`LEADER_PLACE` before the
    vehicle behind it (``c.commits`` and ``place_r``, in place)."""
    r_veh, r_cp, veh = rows.veh, rows.cp, vs.veh
    is_cav, cp_junction, commits = c.is_cav, c.cps.junction, c.commits
    n_junction = c.junctions.entry_m.shape[1]
    n = vs.v.shape[0]
    lead = lane_leaders(n, followers, leader)
    first = row_starts(r_veh, n)
    for r in range(r_veh.shape[0]):
        if not math.isfinite(place_r[r]) or (r > first[r_veh[r]] and slot[r - 1] == slot[r]):
            continue  # one walk per (CAV, junction): from its first row there
        p, jn = place_r[r], cp_junction[r_cp[r]]
        ld = lead[r_veh[r]]
        top = 0
        while ld >= 0 and top < n and is_cav[veh[ld]]:
            k_l = veh[ld] * n_junction + jn
            crosses = False
            for s in range(first[ld], first[ld + 1]):
                crosses = crosses or cp_junction[r_cp[s]] == jn
            if not crosses or commits.get(k_l, np.inf) < p:
                break
            p -= LEADER_PLACE
            commits[k_l] = p
            for s in range(first[ld], first[ld + 1]):
                if slot[s] == k_l:
                    place_r[s] = p
            ld = lead[ld]
            top += 1


#: The key of :attr:`Coordinator.commits` that counts the waits in a circle the order broke
#: (:func:`break_wait_cycles`).
CYCLE_KEY = -3

#: Slower than this a CAV stands, for :func:`break_wait_cycles`.
WAIT_V = 0.1

#: Where :func:`break_wait_cycles` marks the (CAV, junction) pairs it committed: at
#: ``CYCLE_MARK - (q * n_junction + j)`` in ``commits`` (with HDVs in the CZ
#: :func:`committed_first` counts them as committed there).
CYCLE_MARK = -10


@njit(cache=True)
def break_wait_cycles(pred, rows, vs, lead, c):
    """Standing vehicles that wait for one another in a circle, across the junctions of a
    zone (each junction's places order its own points only): at one of the points of the
    circle where a CAV waits for a CAV not committed at that point's junction and still
    outside the point's area, the waiting one takes a place there (commits, for the next
    step), before the other (all stand: either may go; where several could, the one whose
    other is furthest behind it). Returns how many circles were broken (also counted under
    :data:`CYCLE_KEY` in ``commits``).

    A wait is a lateral predecessor at a point still ahead; an HDV's are the order's
    (SUMO's right of way, as far as the order knows it). A vehicle standing behind a
    standing lane leader (``lead``, per step position) waits for that leader, and its own
    waits at the points the leader has still ahead are the leader's: only a queue's head
    can take a place (one behind its leader would be ordered before the vehicles its
    leader waits for, which wait for it: a circle the place itself closes). A circle needs
    a lateral wait: vehicles in a congested ring of lanes stand in a circle for a moment,
    which is a queue, not a deadlock; nor is a pure merge's order (``cp_arrival``, the
    sequence the vehicles arrive in) a wait to break. Nor a circle within one junction: its
    places cannot close one (:func:`commit_order`), and one through SUMO's right of way is
    SUMO's to resolve. Across junctions places can close a circle, each junction's order
    being its own."""
    if c.junctions.entry_m.shape[1] < 2:  # (a circle must span two junctions)
        return 0
    r_veh, r_cp, r_d, v = rows.veh, rows.cp, rows.d, vs.v
    n = v.shape[0]
    stand = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        stand[i] = v[i] < WAIT_V
    first = row_starts(r_veh, n)
    # out-edges per standing vehicle: its rows r with a standing predecessor (row pred[r])
    # at points its standing leader has not still ahead, then its standing leader (-1)
    state = np.zeros(n, dtype=np.int8)  # 0 new, 1 on the path, 2 done
    par_node = np.full(n, -1, dtype=np.int64)
    par_row = np.full(n, -1, dtype=np.int64)
    nxt = np.zeros(n, dtype=np.int64)  # next edge to try: a row index, then the leader
    broken = 0
    for root in range(n):
        if not stand[root] or state[root] != 0:
            continue
        stack = [root]
        state[root] = 1
        nxt[root] = first[root]
        while len(stack):
            u = stack[-1]
            w, via = -1, -1
            ld = lead[u] if lead[u] >= 0 and stand[lead[u]] else -1
            while nxt[u] < first[u + 1]:
                e = nxt[u]
                nxt[u] += 1
                s = pred[e]
                if (r_d[e] > 0.0 and s >= 0 and stand[r_veh[s]] and r_veh[s] != u
                        and not (ld >= 0 and ahead_at(ld, r_cp[e], rows, first))):
                    w, via = r_veh[s], e
                    break
            if w < 0 and nxt[u] == first[u + 1] and ld >= 0:
                nxt[u] += 1
                w = ld
            if w < 0:
                state[u] = 2
                stack.pop()
                continue
            if state[w] == 0:
                state[w] = 1
                par_node[w], par_row[w] = u, via
                nxt[w] = first[w]
                stack.append(w)
            elif state[w] == 1:  # a circle: w ... u -> w
                best, across = circle_waiter(u, via, w, pred, rows, vs, par_node, par_row, c)
                if best >= 0 and across:  # (within one junction: its own rules' business)
                    commit_waiter(best, pred, rows, vs, c)
                    broken += 1
    return broken


@njit(cache=True)
def ahead_at(i, cp, rows, first):
    """Whether step position ``i`` has point ``cp`` still ahead (a row with ``d > 0``;
    ``first``: :func:`row_starts`)."""
    for r in range(first[i], first[i + 1]):
        if rows.cp[r] == cp and rows.d[r] > 0.0:
            return True
    return False


@njit(cache=True)
def circle_waiter(u, via, w, pred, rows, vs, par_node, par_row, c):
    """The row where a circle of waits (from ``u``'s wait ``via`` back along ``par_node`` and
    ``par_row`` to ``w``; a row -1 is a wait for the lane leader) is broken by
    :func:`break_wait_cycles`, -1 none: a CAV waiting for a CAV not committed at that
    point's junction (or committed there only by an earlier circle, which this one shows
    to be stale) and still outside the point's area, not at a pure merge
    (``c.cp_arrival``), the one whose other is furthest behind it. Returns ``(row,
    across)``, ``across`` whether the circle's points span two junctions."""
    r_veh, r_cp, r_d, veh = rows.veh, rows.cp, rows.d, vs.veh
    is_cav, cp_touch, cp_junction, cp_arrival = c.is_cav, c.cps.touch, c.cps.junction, c.cp_arrival
    commits, n_junction = c.commits, c.junctions.entry_m.shape[1]
    best, gain = -1, -np.inf
    node, row = u, via
    j0, across = -1, False
    while True:
        if row >= 0:
            jn = cp_junction[r_cp[row]]
            across = across or (j0 >= 0 and jn != j0)
            j0 = jn if j0 < 0 else j0
            if (is_cav[veh[r_veh[row]]] and is_cav[veh[r_veh[pred[row]]]]
                    and not cp_arrival[r_cp[row]]):
                s = pred[row]
                ct = cp_touch[r_cp[row]]
                ct = ct if math.isfinite(ct) else 0.0
                ks = veh[r_veh[s]] * n_junction + jn
                if ((ks not in commits or (CYCLE_MARK - ks) in commits)
                        and r_d[s] > ct and r_d[s] - r_d[row] > gain):
                    best, gain = row, r_d[s] - r_d[row]
        if node == w:
            break
        row, node = par_row[node], par_node[node]
    return best, across


@njit(cache=True)
def commit_waiter(best, pred, rows, vs, c):
    """The CAV of row ``best`` takes a place at that row's junction in ``c.commits`` (the
    next one, or the one it holds there already: before the one it waits for), marked
    under :data:`CYCLE_MARK` and counted under :data:`CYCLE_KEY`
    (:func:`break_wait_cycles`). The place the one it waited for (row ``pred[best]``) had
    there from an earlier circle is given up: standing outside the area it can still wait,
    and that place closed this circle."""
    r_veh, r_cp, veh = rows.veh, rows.cp, vs.veh
    cp_junction, commits, nj = c.cps.junction, c.commits, c.junctions.entry_m.shape[1]
    k = veh[r_veh[best]] * nj + cp_junction[r_cp[best]]
    ks = veh[r_veh[pred[best]]] * nj + cp_junction[r_cp[best]]
    if (CYCLE_MARK - ks) in commits:
        del commits[ks]
        del commits[CYCLE_MARK - ks]
    place = commits.get(-1, 0.0)
    if k in commits:  # committed there already: before the one it waits for
        place = commits[k]
    commits[k] = place
    commits[CYCLE_MARK - k] = 1.0
    commits[-1] = max(commits.get(-1, 0.0), place + 1.0)
    commits[CYCLE_KEY] = commits.get(CYCLE_KEY, 0.0) + 1.0


@njit(cache=True)
def committed_first(key, rows, vs, c):
    """A CAV that can no longer stop before the conflict area (at ``c.decel``;
    ``c.cps.touch`` how far before the point two cars can touch, at crossings and merges),
    or that stands in a point's area and could not wait after it clear of that area
    (:func:`close_commitment` from the points whose area its body is in, ``reach`` =
    ``c.occupied_m``), goes before every CAV of another branch that is not committed
    there: its key is moved just before theirs (in place; the rows' keys before the
    predecessors).

    With HDVs about the junction's keys move (an HDV re-placed or changing lanes, a
    leader's key no longer raising the CAVs behind it once through): without this rule
    the order of two CAVs at a crossing or a merge can flip when one of them can no longer
    stop before the area; it brakes to a stop inside the area, and the other, first now,
    drives into it. Committed too: a CAV that :func:`break_wait_cycles` committed at that junction
    (``c.commits``)."""
    r_veh, r_cp, r_branch, r_d = rows.veh, rows.cp, rows.branch, rows.d
    veh, v = vs.veh, vs.v
    is_cav, cp_touch, decel, reach = c.is_cav, c.cps.touch, c.decel, c.occupied_m
    cp_junction, n_junction, commits = c.cps.junction, c.junctions.entry_m.shape[1], c.commits
    m = r_cp.shape[0]
    held = np.zeros(m, dtype=np.bool_)
    inside = np.zeros(m, dtype=np.bool_)  # its body in the point's area
    for r in range(m):
        ct = cp_touch[r_cp[r]]
        i = r_veh[r]
        held[r] = is_cav[veh[i]] and (r_d[r] <= 0.0 or (
            math.isfinite(ct) and r_d[r] - ct < v[i] * v[i] / (2.0 * decel)))
        inside[r] = is_cav[veh[i]] and -reach < r_d[r] < (ct if math.isfinite(ct) else 0.0)
    committed = np.zeros(m, dtype=np.bool_)
    close_commitment(committed, inside, rows, row_starts(r_veh, v.shape[0]), cp_touch, reach)
    committed |= held
    for r in range(m):
        k = veh[r_veh[r]] * n_junction + cp_junction[r_cp[r]]
        if is_cav[veh[r_veh[r]]] and (CYCLE_MARK - k) in commits:
            committed[r] = True
    for r in range(m):
        if not committed[r] or r_d[r] <= 0.0:
            continue
        for s in range(m):
            if (r_cp[s] != r_cp[r] or r_branch[s] == r_branch[r] or not is_cav[veh[r_veh[s]]]
                    or r_d[s] <= 0.0 or not key[s] < key[r] or committed[s]):
                continue
            key[r] = key[s] - 1e-6


@njit(cache=True)
def inside_first(key, rows, vs, c):
    """At a crossing, a CAV in the junction goes before a CAV of another branch that
    stands before the junction (slower than :data:`PREDICT_V_MIN`) though the order put
    that one first: its key is moved just before the other's (in place), and stays so until
    it has passed the point (``decided``, under the negative key ``-(s n + r) - 1`` of the
    two demand indices: once the standing CAV moves it still yields to the one inside, at
    its junction's entry; no flip of the two).

    With HDVs about, a circle of waits closes otherwise: a CAV at its stop line waits for
    an HDV left-turner to clear its area, the HDV, inside the junction, for a CAV going
    straight, and that CAV, inside too, for the one at the stop line. ``rows`` the step's
    :class:`CPRows`, ``vs`` its :class:`Vehicles`, ``c`` the :class:`RelationsArgs`."""
    r_veh, r_cp, r_branch, r_d = rows.veh, rows.cp, rows.branch, rows.d
    veh, path, x, v = vs.veh, vs.path, vs.x, vs.v
    is_cav, junction_m, decided, n_demand = (c.is_cav, c.junctions.entry_m, c.decided,
                                             c.entry_t.shape[0])
    cp_junction, cp_clear = c.cps.junction, c.cps.clear
    m = r_cp.shape[0]
    for s in range(m):
        j = r_veh[s]
        if not is_cav[veh[j]] or r_d[s] <= 0.0 or not math.isfinite(cp_clear[r_cp[s]]):
            continue
        jc = cp_junction[r_cp[s]]
        inside = x[j] >= junction_m[path[j], jc]
        for r in range(m):
            i = r_veh[r]
            if (r_cp[r] != r_cp[s] or r_branch[r] == r_branch[s] or not is_cav[veh[i]]
                    or r_d[r] <= 0.0 or not key[r] < key[s]):
                continue
            pair = -(veh[j] * n_demand + veh[i]) - 1
            if pair in decided or (inside and v[i] < PREDICT_V_MIN
                                   and x[i] < junction_m[path[i], jc]):
                decided[pair] = np.int8(1)
                key[s] = key[r] - 1e-6


@njit(cache=True)
def hdv_first_points(pred, key, rows, vs, c):
    """A CAV's predecessor at a crossing is an HDV that goes first there
    (:func:`hdv_goes_first`, this step's ``decided``) though the junction's single order put
    it after the CAV, where it is the more restrictive one (in place).

    The order is one key per vehicle and junction; an HDV is placed after the last CAV
    (in the CAVs' order) that goes first, so before that one every CAV goes first too. But
    CAVs whose ways do not cross pass in any order: a CAV late in the order but already in
    the junction puts a major-road HDV after a CAV still waiting at the stop line, which
    would then drive into the junction in front of it.
    ``rows`` the step's :class:`CPRows`, ``vs`` its :class:`Vehicles`, ``c`` the
    :class:`RelationsArgs`."""
    r_veh, r_cp, r_branch, r_d, veh = rows.veh, rows.cp, rows.branch, rows.d, vs.veh
    is_cav, decided, n_demand, cp_clear = (c.is_cav, c.decided, c.entry_t.shape[0],
                                           c.cps.clear)
    m = r_cp.shape[0]
    for s in range(m):
        if is_cav[veh[r_veh[s]]] or not math.isfinite(cp_clear[r_cp[s]]):
            continue
        h = veh[r_veh[s]]
        for r in range(m):
            if (r_cp[r] != r_cp[s] or r_branch[r] == r_branch[s] or r_d[r] <= 0.0
                    or not is_cav[veh[r_veh[r]]] or not key[s] > key[r]):
                continue
            got = decided.get(h * n_demand + veh[r_veh[r]], np.int8(0))
            if got == 0 or got == 2:  # not the HDV first (1, or 3 on: waiting)
                continue
            if pred[r] < 0 or r_d[s] > r_d[pred[r]]:
                pred[r] = s


#: Below this speed (m/s) a CAV that waits for an HDV stands (:func:`yielding`): SUMO's
#: halting speed. Only a standing CAV is one SUMO's driver may go in front of: a CAV still
#: moving may be sent first by the next step's order, into the HDV that was told to go.
YIELD_STANDING_MPS = 0.1


@njit(cache=True)
def yielding(pred, rows, vs, cavs, c):
    """Per CAV in the CZ (``cavs``, positions; ``c.yield_to`` by demand index, in place):
    the HDV it waits for, the conflict predecessor (``pred``, per row of ``rows``) at its
    nearest CP where the CAV can still stop before the point's area (at ``c.decel``) and
    that has not cleared the point yet (its rear less than ``c.occupied_m`` past it: one
    long gone waits for nobody), where the CAV stands (:data:`YIELD_STANDING_MPS`), -1
    none.
    SUMO's driver need not wait for that CAV, and must not: where SUMO holds it for the
    CAV (the CAV's link has the right of way, or it is already in the junction) the two
    would wait for each other (:meth:`ocbf_traffic.sim.session.SumoSession.yield_to`)."""
    r_veh, r_cp, r_d, veh, v = rows.veh, rows.cp, rows.d, vs.veh, vs.v
    is_cav, cp_touch, decel, occupied_m = c.is_cav, c.cps.touch, c.decel, c.occupied_m
    yield_to = c.yield_to
    for k in range(cavs.shape[0]):
        yield_to[veh[cavs[k]]] = -1
    best, last = math.inf, -1  # a vehicle's rows are consecutive (_cp_rows)
    for r in range(r_cp.shape[0]):
        if r_veh[r] != last:
            best, last = math.inf, r_veh[r]
        q, s = veh[r_veh[r]], pred[r]
        if (s < 0 or not is_cav[q] or is_cav[veh[r_veh[s]]] or r_d[r] >= best
                or r_d[s] < -occupied_m or not v[r_veh[r]] < YIELD_STANDING_MPS
                or not _can_stop(r_d[r], cp_touch[r_cp[r]], v[r_veh[r]], decel)):
            continue
        best = r_d[r]
        yield_to[q] = veh[r_veh[s]]


@njit(cache=True)
def relations(t, x, v, path, veh, lane, c):
    """One step of :meth:`Coordinator.update` in one call, ``c`` its run-constant arguments
    (:class:`RelationsArgs`): :func:`cz_transitions`, the
    rear-end leaders of the CAVs (and of the HDVs in the CZ, for their place in the order),
    the (vehicle, CP) rows of the located vehicles, the :class:`Fifo` keys and the conflict
    predecessors (the kernels of :mod:`ocbf_traffic.sim.traffic`). Returns ``(idx, ne, nx,
    nc, rows_i, rows_f, gap)``: ``idx`` the positions of the CAVs that entered (``ne``),
    left (``nx``), are in the CZ (``nc``) and of those CAVs' leaders, back to back;
    ``rows_i`` and ``rows_f`` the rows' columns :data:`ROW_INT` and :data:`ROW_FLOAT`;
    ``gap`` per CAV. The lane positions are ``x`` less the lane's offset on the path (or,
    on another lane of one of its edges, that lane's: ``lanes.locate``), as the recorder
    computes them."""
    locate_offsets = c.lanes.locate
    n = x.shape[0]
    lane_pos = np.empty(n)
    for i in range(n):
        lane_pos[i] = x[i] - locate_offsets[path[i], lane[i]]
    entered, exited, cavs, located, hdvs = cz_transitions(t, x, path, veh, c)
    followers = np.concatenate((cavs, hdvs)) if hdvs.shape[0] else cavs
    leader, gap = _leaders(c.lanes, c.shared, path, lane, lane_pos, x, followers)
    # The order's lane leaders are those on the follower's path: one met past its end (on
    # the next path's lanes, or placed past a blind end) has left the follower's junctions
    # (it may be on its way back into them, a later pass): the follower keeps its distance
    # to it, not a place behind it.
    ahead = leader.copy()
    exit_m = c.lanes.exit_m
    for r in range(followers.shape[0]):
        if ahead[r] >= 0 and x[followers[r]] + gap[r] > exit_m[path[followers[r]]]:
            ahead[r] = -1
    lead = lane_leaders(n, followers, ahead)
    if c.seq.depth > 0 and entered.shape[0] > 0:  # DR: the entering CAVs' places
        resequence(t, entered, veh, path, x, v, lead, c.entry_t, c.status, c.is_cav,
                   c.junctions, c.cps, c.commits, c.seq)
    rows = _cp_rows(c.cps, path, x, located)
    vs = Vehicles(veh, path, x, v)
    with_hdvs = hdvs.shape[0] > 0
    key = crossing_keys(t, vs, rows, followers, ahead, lead, with_hdvs, c)
    pred = crossing_predecessors(key, rows, vs, with_hdvs, c)
    # (for the next step: a CAV committed to break a circle keeps its place)
    break_wait_cycles(pred, rows, vs, lead, c)
    yielding(pred, rows, vs, cavs, c)
    return packed_relations(entered, exited, cavs, leader, gap, rows, pred, vs, c)


@njit(cache=True)
def crossing_keys(t, vs, rows, followers, leader, lead, with_hdvs, c):
    """The crossing order's key per row of ``rows`` (:func:`relations`): the
    :class:`Fifo` keys over the junction keys of :func:`stream_keys`, then, ``with_hdvs``
    (HDVs in the CZ), the passed points first, :func:`inside_first` and
    :func:`committed_first`, else :func:`commit_order`; last :func:`keep_lane_order`
    (``lead``: the lane leader per step position, :func:`lane_leaders`)."""
    stream = stream_keys(t, vs, followers, leader, c)
    # With HDVs in the CZ every point is ordered by the junction keys: those are the ones
    # kept behind each vehicle's leader, HDVs included (an HDV placed by prediction at a
    # merge could otherwise be ordered behind the CAV queued behind it).
    arrival = c.cp_arrival if not with_hdvs else np.zeros_like(c.cp_arrival)
    key = fifo_keys(rows, vs.veh, stream, arrival, c)
    if with_hdvs:
        # The HDVs move in the order, and with them the CAVs behind them: a vehicle that
        # has passed a point must stay before those still coming (the most recent last).
        r_d = rows.d
        for r in range(key.shape[0]):
            if r_d[r] <= 0.0:
                key[r] = PASSED_KEY + r_d[r]
        inside_first(key, rows, vs, c)
        # With HDVs in the CZ, the per-step rule among CAVs only: commit_order's places sit
        # below every HDV key, and a committed CAV must not go before an HDV that SUMO's
        # right of way sends first.
        committed_first(key, rows, vs, c)
    else:
        commit_order(key, rows, vs, followers, leader, c)
    keep_lane_order(key, rows, lead)
    return key


@njit(cache=True)
def keep_lane_order(key, rows, lead):
    """Every row's key raised (in place) to just after that of its vehicle's lane leader
    (``lead``, per step position) at the same point, where the leader has it still ahead,
    along the whole chain of leaders, front first. The order's invariant: no vehicle is
    ordered before its own lane leader at a point (it cannot pass it there). The places
    (:func:`commit_order`, :func:`committed_first`, :func:`break_wait_cycles`) move one
    vehicle's keys and may break it: a follower placed before the vehicles its leader waits
    for, and those waiting for it, stand in a circle."""
    r_veh, r_cp, r_d = rows.veh, rows.cp, rows.d
    n = lead.shape[0]
    first = row_starts(r_veh, n)
    done = np.zeros(n, dtype=np.bool_)
    for f in front_first(lead, np.arange(n)):
        ld = lead[f]
        if ld >= 0 and done[ld]:
            for r in range(first[f], first[f + 1]):
                if r_d[r] <= 0.0:
                    continue
                for s in range(first[ld], first[ld + 1]):
                    if r_cp[s] == r_cp[r] and r_d[s] > 0.0:
                        if key[s] + STREAM_GAP_S > key[r]:
                            key[r] = key[s] + STREAM_GAP_S
                        break
        done[f] = True


@njit(cache=True)
def front_first(lead, starts):
    """The step positions on the chains of lane leaders (``lead``, -1 none) from ``starts``,
    each chain walked to its front and listed back from it, every vehicle once: each after
    its leader, but where the leaders close a ring (the ring's first listed is after none).
    The order in which a follower's keys are raised behind its leader's."""
    n = lead.shape[0]
    state = np.zeros(n, dtype=np.int8)  # 0 to do, 1 on the chain being walked, 2 listed
    chain = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    m = 0
    for r in range(starts.shape[0]):
        top = 0
        i = starts[r]
        while i >= 0 and state[i] == 0:  # walk to the front (or a vehicle already listed)
            state[i] = 1
            chain[top] = i
            top += 1
            i = lead[i]
        for q in range(top - 1, -1, -1):  # back again, each after its leader
            order[m] = chain[q]
            m += 1
            state[chain[q]] = 2
    return order[:m]


@njit(cache=True)
def crossing_predecessors(key, rows, vs, with_hdvs, c):
    """Per row of ``rows``: the row of its conflict predecessor by ``key``
    (:func:`ocbf_traffic.sim.traffic.order_predecessors`), ``with_hdvs`` then overridden
    where an HDV goes first (:func:`hdv_first_points`) or occupies the point
    (:func:`occupied_points`)."""
    pred = order_predecessors(rows.cp, rows.branch, key)
    if with_hdvs:
        hdv_first_points(pred, key, rows, vs, c)
        occupied_points(pred, rows, vs, c)
    return pred


@njit(cache=True)
def packed_relations(entered, exited, cavs, leader, gap, rows, pred, vs, c):
    """:func:`relations`' result: ``(idx, ne, nx, nc, rows_i, rows_f, gap)``, the step
    positions of the CAVs that ``entered``, ``exited``, are in the CZ (``cavs``) and of
    those CAVs' leaders back to back in ``idx``; the ``rows`` with their predecessors
    ``pred`` as :data:`ROW_INT` and :data:`ROW_FLOAT`; ``gap`` per CAV."""
    r_veh, r_slot, r_cp, r_L, r_d, r_branch = rows
    path, junction_m, cp_junction = vs.path, c.junctions.entry_m, c.cps.junction
    ne, nx, nc = entered.shape[0], exited.shape[0], cavs.shape[0]
    idx = np.empty(ne + nx + 2 * nc, dtype=np.int64)
    idx[:ne] = entered
    idx[ne:ne + nx] = exited
    idx[ne + nx:ne + nx + nc] = cavs
    idx[ne + nx + nc:] = leader[:nc]
    m = r_veh.shape[0]
    rows_i = np.empty((len(ROW_INT), m), dtype=np.int64)
    rows_i[0], rows_i[1], rows_i[2], rows_i[3], rows_i[4] = r_veh, r_slot, r_cp, r_branch, pred
    rows_f = np.empty((len(ROW_FLOAT), m))
    rows_f[0], rows_f[1] = r_L, r_d
    for r in range(m):  # where the row's path enters the CP's junction
        rows_f[2, r] = junction_m[path[r_veh[r]], cp_junction[r_cp[r]]]
    return idx, ne, nx, nc, rows_i, rows_f, gap[:nc]


#: Fields of :class:`RelationsArgs`: the run-constant arguments of :func:`relations`.
RELATIONS_ARGS = ("status", "entry_t", "entry_x", "is_cav", "lanes", "shared", "cps",
                  "junctions", "cp_arrival", "v_nominal", "decel", "accel", "occupied_m",
                  "decided", "commits", "commit_decel", "yield_to", "seq")


@structref.register
class RelationsArgsType(ArgsType):
    """numba's type of :class:`RelationsArgs`."""


class RelationsArgs(ArgsProxy):
    """The run-constant arguments of :func:`relations` (:data:`RELATIONS_ARGS`) as one
    object (:mod:`ocbf_traffic.kernel_args`): the per-vehicle state the coordinator keeps,
    the path table's named tables, the ordering rules' constants and memories."""

    FIELDS = RELATIONS_ARGS


structref.define_proxy(RelationsArgs, RelationsArgsType, RELATIONS_ARGS)


@njit(cache=True)
def _new_relations_args(*args):
    """A :class:`RelationsArgs` from its fields (cached: :mod:`ocbf_traffic.kernel_args`)."""
    return RelationsArgs(*args)


RelationsArgs.build = staticmethod(_new_relations_args)


def relations_args(n_demand: int = 1, n_junctions: int = 1, **fields) -> RelationsArgs:
    """A :class:`RelationsArgs` of the step loop's types over one-path tables (warm-ups, and
    tests of the kernels that take one): ``n_demand`` vehicles (all CAVs, none entered),
    ``n_junctions`` junctions that the path does not cross, no CP an arrival point, a
    deceleration of 3 m/s^2; ``fields`` (names of :data:`RELATIONS_ARGS`) replace those
    values."""
    lanes, shared, cps, _ = empty_tables()
    nan2 = np.full((1, n_junctions), np.nan)
    no_links = np.zeros((n_junctions, 1, 1), dtype=np.bool_)
    junctions = Junctions(nan2, nan2.copy(), np.full((1, n_junctions), -1, dtype=np.int64),
                          no_links, no_links.astype(np.int8), nan2.copy())
    args = dict(status=np.zeros(n_demand, dtype=np.int8), entry_t=np.zeros(n_demand),
                entry_x=0.0, is_cav=np.ones(n_demand, dtype=np.bool_), lanes=lanes,
                shared=shared, cps=cps, junctions=junctions,
                cp_arrival=np.zeros(1, dtype=np.bool_), v_nominal=1.0, decel=3.0, accel=1.5,
                occupied_m=7.0, decided=new_decided(), commits=new_commits(),
                commit_decel=1.5, yield_to=np.full(n_demand, -1, dtype=np.int64),
                seq=resequencing(n_demand))
    unknown = set(fields) - set(args)
    if unknown:
        raise TypeError(f"not fields of RelationsArgs: {sorted(unknown)}")
    args.update(fields)
    for name in ("entry_x", "v_nominal", "decel", "accel", "occupied_m", "commit_decel"):
        args[name] = float(args[name])
    return RelationsArgs(*(args[name] for name in RELATIONS_ARGS))


def warm_up() -> None:
    """Load (or compile) the coordinator's kernels with the step loop's argument types."""
    f, i = np.zeros(1), np.zeros(1, dtype=np.int64)
    t = np.array([1.0])
    relations(0.0, f, f, i, i, i, relations_args())
    track(1.0, i, f, f, t, 1.0, 1.0, np.ones((len(REF_ROWS), 1)), i.copy())
    store_plans(1.0, i, f, t, t + 1.0, 1.0, np.ones((len(REF_ROWS), 1)), True)
