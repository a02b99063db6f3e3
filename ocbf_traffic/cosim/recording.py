"""Recording: per-step, per-vehicle and per-run traffic statistics as Parquet.

``steps.parquet`` is streamed in row groups so that memory stays bounded on long runs;
every file is written under a temporary name and renamed once complete, so a reader never
sees a half-written file. Margins use the same definitions for both arms (module
:mod:`ocbf_traffic.sim.traffic`).

:meth:`Recorder.record` runs every step, in both arms, on a few dozen vehicles. Written in
numpy it made about 80 calls of about a microsecond each whatever their size, more than
SUMO's own step; its per-vehicle bookkeeping is therefore two compiled loops,
:func:`_classify` (before the margins) and :func:`_update` (after), which do the arithmetic
of the numpy formulation they replaced in the same order and so record the same bits (the
tests hold them to a numpy reference). The margins themselves stay the
:mod:`ocbf_traffic.sim.traffic` functions, shared with the coordinator. Compiled code is cached
next to this file (``cache=True``).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from numba import njit
from numba.experimental import structref

from ocbf_traffic.atomic import write_parquet_atomic
from ocbf_traffic.control.interface import StepColumns
from ocbf_traffic.cosim import conflicts
from ocbf_traffic.kernel_args import ArgsProxy, ArgsType
from ocbf_traffic.scenario.config import Scenario
from ocbf_traffic.sim.traffic import Fleet, PathTable, step_margins
from ocbf_traffic.sim.tripinfo import resco_delay

#: A vehicle in the CZ at the end that moved less than STUCK_M over the last
#: STUCK_WINDOW_S of the run counts as stuck (``stuck_at_end``).
STUCK_WINDOW_S = 60.0
STUCK_M = 1.0

#: Rows buffered before a row group is written (a few MB of columns).
ROW_GROUP_ROWS = 50_000

#: Rows of :attr:`Recorder.state`, the per-vehicle accumulators, and their initial values.
#: A cut-in: a vehicle's new leader came sideways from another lane of the same edge (SUMO's
#: lane changing; or of the follower's edge: off a multi-lane junction's internal edge onto
#: the follower's lane), or appeared there (SUMO inserted it ahead, inside the zone; or it
#: came from off the zone's lanes, past the blind end of the follower's path), inside its
#: safe distance (margin < 0). Until the margin is back to 0
#: (or the leader changes) the follower's margin is not its own doing: it goes to MIN_RE_CUT,
#: not MIN_RE. The same for a CAV that entered the CZ inside its safe distance (SUMO drove
#: it there: a route file's vehicle after a late lane change upstream): ENTRY_IN until its
#: margin is back to 0 (or the leader changes), MIN_RE_ENTRY its minimum meanwhile.
#: LEADER: the demand index of the leader (-1 none); PREV_LANE: lane code. STAND_T: the
#: time of the first step of the vehicle's current standstill in the CZ (NaN: moving),
#: MAX_STAND its longest standstill there (s, counted in steps).
#: FIRST_X: where the vehicle was first seen on its current pass (located after a step
#: unseen or off the paths): it crossed only the CPs before that (sim.traffic.step_margins).
#: IN_CZ: 1 while in the CZ; AGAIN: 1 once it has left the CZ. A vehicle back in the CZ
#: after it left (a route that loops back) is on a later pass, which SUMO drives for a CAV
#: too (the coordinator's rule, cz_transitions): its margins there go to MIN_RE_AGAIN and
#: LAT_CP_AGAIN, not to those of its pass under its own driver.
(ENTRY_T, ENTRY_V, EXIT_T, ENERGY, FUEL, MIN_RE, MIN_LAT, MIN_LAT_X, LAT_CP, PREV_T, PREV_X,
 PREV_V, ENTRY_RE, PREV_LANE, LEADER, CUT_IN, MIN_RE_CUT, CUT_INS, ENTRY_IN,
 MIN_RE_ENTRY, STAND_T, MAX_STAND, FIRST_X, IN_CZ, AGAIN, MIN_RE_AGAIN,
 LAT_CP_AGAIN) = range(27)
_STATE_INIT = (np.nan, np.nan, np.nan, 0.0, 0.0, np.inf, np.inf, np.nan, np.inf, np.nan,
               np.nan, np.nan, np.nan, np.nan, -1.0, 0.0, np.inf, 0.0, 0.0, np.inf, np.nan,
               0.0, np.nan, 0.0, 0.0, np.inf, np.inf)

#: Slower than this a vehicle stands (SUMO's waiting time counts below 0.1 m/s).
STAND_V = 0.1

#: The recorder's own step columns, as :func:`_update` writes them: the first rows of the
#: step writer's float64 block (block 0) and of its int32 block of codes (block 1).
_FLOAT_COLUMNS = ("time_s", "x_m", "speed_mps", "accel_mps2", "fuel_mg_s",
                  "rear_end_margin_m", "lateral_margin_m")
_CODE_COLUMNS = ("veh_id", "path", "lane", "vehicle_class")
#: Codes of the ``vehicle_class`` column.
CLASSES = ("cav", "hdv")


class StepWriter:
    """Stream of ``steps.parquet`` row groups; ``close`` renames it into place.

    Rows are buffered in two column blocks (:attr:`blocks`, :attr:`where`): one float64 2-D
    array for the float columns and one int64 array for all the others, one column per row;
    the hot loop writes a step's rows in place (:meth:`reserve`, then :meth:`commit`), and a
    row group goes to arrow without copying the floats (the integers are cast to their
    field's type there). One block per kind, not per dtype: the controller's int8 and int16
    columns go in with the codes, in the same compiled call. String columns are
    dictionary-encoded with fixed dictionaries (vehicle ids, paths, lanes): their buffers
    hold the codes.

    Parquet's own dictionary encoding is used only where values repeat: the non-float
    columns and the float columns named in ``repeating`` (the step time). On the other float
    columns, almost all distinct, it tripled the write time for a larger file; the data
    read back is the same.

    A full row group's arrow table is built in the loop's thread and written (encoded,
    compressed) by one background thread, where pyarrow releases the GIL, so the step loop
    goes on meanwhile: at about 100 vehicles in the CZ the write was a fifth of the
    recorder's cost per step. Row groups go out in order, one at a time; a write's error is
    raised by the next :meth:`flush` or by :meth:`close`.
    """

    def __init__(self, path: Path, schema: pa.Schema, dictionaries: Mapping[str, list[str]],
                 repeating: Sequence[str] = (), capacity: int | None = None):
        self.path = path
        self.tmp = path.with_name(path.name + ".part")
        self.schema = schema
        self.dictionaries = {k: pa.array(v, type=pa.string()) for k, v in dictionaries.items()}
        encode = [f.name for f in schema
                  if f.name in repeating or not pa.types.is_floating(f.type)]
        self._writer = pq.ParquetWriter(self.tmp, schema, use_dictionary=encode)
        #: field name -> (block, row): block 0 the floats, block 1 the others
        self.where: dict[str, tuple[int, int]] = {}
        dtypes = (np.dtype(np.float64), np.dtype(np.int64))
        widths = [0, 0]
        for f in schema:
            b = 0 if pa.types.is_floating(f.type) else 1
            self.where[f.name] = (b, widths[b])
            widths[b] += 1
        # A row group and a step of slack: no growing in the hot loop (np.empty only maps
        # the memory; pages are touched as rows are written).
        self.capacity = ROW_GROUP_ROWS + 1024 if capacity is None else capacity
        self.blocks = [np.empty((w, self.capacity), dt)
                       for dt, w in zip(dtypes, widths, strict=True)]
        self.rows = 0  # buffered, not yet written
        self.total_rows = 0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="steps-writer")
        self._pending: Future | None = None  # the row group being written

    def reserve(self, n: int) -> int:
        """Make room for ``n`` more rows; return the column where they go.

        :attr:`blocks` may be new arrays afterwards.
        """
        if self.rows + n > self.capacity:
            self.capacity = max(2 * self.capacity, self.rows + n)
            for i, b in enumerate(self.blocks):
                grown = np.empty((b.shape[0], self.capacity), b.dtype)
                grown[:, :self.rows] = b[:, :self.rows]
                self.blocks[i] = grown
        return self.rows

    def commit(self, n: int) -> None:
        """The ``n`` reserved rows are filled: count them, and write a full row group."""
        self.rows += n
        self.total_rows += n
        if self.rows >= ROW_GROUP_ROWS:
            self.flush()

    def flush(self) -> None:
        """Hand the buffered rows to the writer thread as one row group.

        SIGINT and SIGTERM wait until that is done: a signal handled between the hand-over
        and the reset of the buffer would make ``close`` write the same rows twice."""
        if not self.rows:
            return
        with _signals_deferred():
            self._flush()

    def _flush(self) -> None:
        # The arrow table is built here (a few ms, holding the GIL: built in the writer
        # thread, each of its Python calls waited for the loop to let go of the GIL, and
        # a write outlasted the next row group); only the write, which releases the GIL,
        # goes to the thread. The loop gets fresh buffers (the float columns written are
        # views of these).
        arrays = []
        for field in self.schema:
            b, row = self.where[field.name]
            data = self.blocks[b][row, :self.rows]
            if pa.types.is_dictionary(field.type):  # the codes, cast to the index type
                arrays.append(pa.DictionaryArray.from_arrays(
                    pa.array(data, type=field.type.index_type), self.dictionaries[field.name]))
            else:
                arrays.append(pa.array(data, type=field.type))
        table = pa.Table.from_arrays(arrays, schema=self.schema)
        self.blocks = [np.empty_like(b) for b in self.blocks]
        self.rows = 0
        self._wait()
        self._pending = self._pool.submit(self._writer.write_table, table)

    def _wait(self) -> None:
        """Until the row group being written is written (its error raised here)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def close(self) -> None:
        """Flush, close and rename the file into place (readable even after an interrupt)."""
        try:
            self.flush()
            self._wait()
        finally:
            self._pool.shutdown(wait=True)
        self._writer.close()
        os.replace(self.tmp, self.path)


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT and SIGTERM back for the block (delivered when it ends); main thread of
    a POSIX process only, elsewhere a no-op."""
    held = {signal.SIGINT, signal.SIGTERM}
    if threading.current_thread() is not threading.main_thread() or not hasattr(
            signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_DICT = pa.dictionary(pa.int32(), pa.string())
_F8, _I8 = np.dtype(np.float64), np.dtype(np.int64)
#: No controller columns (the SUMO arm): blocks of no rows for _record.
_NO_EXTRA = (np.zeros((0, 0)), np.zeros((0, 0), np.int64))


@njit(cache=True)
def _classify(veh, lane, x, prev_x, veh_path, exit_m, offsets):
    """Who is where, before the margins: (codes, lane_pos, n_known, n_cz, n_need).

    ``codes`` holds, back to back, each vehicle's path code and three ascending lists of
    positions: the vehicles whose ``x`` is known, those in the CZ, and those whose fuel is
    needed (in the CZ now or at the start of the step); one array, as each returned array
    costs about a microsecond. ``lane_pos`` = ``x - offset`` is the leaders' input, computed
    as the coordinator computes it (``offsets``: the table's ``locate_offsets``, so that a
    vehicle on another lane of its path's edge has its lane position there).
    """
    n = len(veh)
    codes = np.empty(4 * n, np.int64)
    lane_pos = np.empty(n)
    nk = nc = nn = 0
    for i in range(n):
        p = veh_path[veh[i]]
        codes[i] = p
        lane_pos[i] = x[i] - offsets[p, lane[i]]
        if math.isfinite(x[i]):
            codes[n + nk] = i
            nk += 1
    for i in range(n):
        if math.isfinite(x[i]) and x[i] >= -1e-6 and x[i] <= exit_m[codes[i]]:
            codes[n + nk + nc] = i
            nc += 1
    for i in range(n):
        px, ex = prev_x[veh[i]], exit_m[codes[i]]
        if ((math.isfinite(x[i]) and x[i] >= -1e-6 and x[i] <= ex)
                or (math.isfinite(px) and px < ex)):
            codes[n + nk + nc + nn] = i
            nn += 1
    return codes, lane_pos, nk, nc, nn


@njit(cache=True)
def _minimum(a, b):
    """``np.minimum`` of two floats: ``a`` if ``a < b`` or ``a`` is NaN, else ``b``."""
    return a if a < b or math.isnan(a) else b


@njit(cache=True)
def _remaining(state, vi, exit_x, dt):
    """Time from the last step seen to the exit, at the speed then, within one step."""
    pv = state[PREV_V, vi]
    pv = 1e-3 if pv < 1e-3 else pv
    rem = (exit_x - state[PREV_X, vi]) / pv
    return 0.0 if rem < 0.0 else (dt if rem > dt else rem)


class StepRows(NamedTuple):
    """Where one step's rows go: the step writer's blocks from column ``at`` (rows
    :data:`_FLOAT_COLUMNS` and :data:`_CODE_COLUMNS` first), and the controller's step
    columns over all the step's vehicles, to the rows from ``first_f`` / ``first_i``."""

    floats: np.ndarray   # (float rows, capacity) the writer's float64 block
    codes: np.ndarray    # (code rows, capacity) its int64 block
    at: int              # the first column of this step's rows
    extra_f: np.ndarray  # (controller float columns, vehicles of the step)
    first_f: int
    extra_i: np.ndarray  # (controller integer columns, vehicles of the step)
    first_i: int


@njit(cache=True)
def _entries(state, t, veh, v, cz):
    """The CZ's entries (time and speed of the first step in it) and who is in it now
    (``IN_CZ``), who has left it once (``AGAIN``)."""
    for i in cz:  # first step in the CZ
        if math.isnan(state[ENTRY_T, veh[i]]):
            state[ENTRY_T, veh[i]] = t
            state[ENTRY_V, veh[i]] = v[i]
        state[IN_CZ, veh[i]] += 2.0
    for i in range(len(veh)):  # 1: in the CZ at the last step only (it left); 2 or 3: now
        vi = veh[i]
        if state[IN_CZ, vi] == 1.0:
            state[AGAIN, vi] = 1.0
        state[IN_CZ, vi] = 1.0 if state[IN_CZ, vi] >= 2.0 else 0.0


@njit(cache=True)
def _integrals(c, t, veh, fleet, a, fuel, arrived):
    """Energy and fuel over the step that just ended, for the vehicles in the CZ at its
    start, and the exits: the weight is dt, or the part of it before the exit for those
    crossing it. Every vehicle adds, 0 * (its finite value) outside, as np.add.at over all
    of them did."""
    state, dt, path, x = c.state, c.dt, fleet.path, fleet.x
    exit_m, exit_start = c.lanes.exit_m, c.lanes.exit_start
    for i in range(len(veh)):
        vi = veh[i]
        px, ex = state[PREV_X, vi], exit_m[path[i]]
        w = 0.0
        if math.isfinite(px) and px < ex:
            w = dt
            if x[i] >= ex:
                step = x[i] - px
                frac = (ex - px) / (step if step > 1e-12 else 1e-12)
                w = frac * dt
                state[EXIT_T, vi] = t - dt + frac * dt
            elif math.isnan(x[i]) and px >= exit_start[path[i]]:
                # Past the end of its exit lane (an exit lane shorter than
                # cz.exit_length_m): the exit as for a vehicle that left the network.
                w = _remaining(state, vi, ex, dt)
                state[EXIT_T, vi] = state[PREV_T, vi] + w
        state[ENERGY, vi] += 0.5 * a[i] * a[i] * w
        state[FUEL, vi] += fuel[i] * w
    # Vehicles that left the network during the step without being seen past the exit
    # (np.maximum / np.clip, NaN propagating).
    for vi in arrived:
        if math.isnan(state[EXIT_T, vi]) and math.isfinite(state[PREV_X, vi]):
            state[EXIT_T, vi] = state[PREV_T, vi] + _remaining(
                state, vi, exit_m[c.veh_path[vi]], dt)


@njit(cache=True)
def _lateral(state, cp_prev, veh, rows, b_lat):
    """Lateral margins, per (vehicle, CP) row: at the CP, the margin interpolated to the
    instant the vehicle reaches it; over the CZ, the smallest over the CPs not yet reached
    (returned per vehicle of the step; only read for the vehicles in the CZ)."""
    lat = np.full(len(veh), np.inf)
    row_veh, row_slot, row_d = rows.veh, rows.slot, rows.d
    for r in range(len(row_veh)):
        i, s = row_veh[r], row_slot[r]
        vi = veh[i]
        pd_, pb, d, b = cp_prev[0, vi, s], cp_prev[1, vi, s], row_d[r], b_lat[r]
        if pd_ > 0 and d <= 0 and math.isfinite(pb) and math.isfinite(b):
            b_star = pb + pd_ / (pd_ - d) * (b - pb)
            j = LAT_CP_AGAIN if state[AGAIN, vi] == 1.0 else LAT_CP
            state[j, vi] = _minimum(state[j, vi], b_star)
        cp_prev[0, vi, s] = d
        cp_prev[1, vi, s] = b
        if d > 0 and math.isfinite(b):
            lat[i] = _minimum(lat[i], b)
    return lat


@njit(cache=True)
def _cut_in(state, lane_edge, lane, veh, i, ld, b_re, own):
    """Whether the new leader ``ld`` of vehicle ``i`` (step positions) is a cut-in: inside
    its safe distance, from another lane of its own edge, of the follower's or of any edge
    of the follower's path (``own``: its lane codes, -1 padded; one that left a multi-lane
    junction's internal edge by the lane beside the follower's and changed lanes as it came
    off it), or appeared there (SUMO inserted it, or it came from off the zone's lanes, past
    the blind end of the follower's path)."""
    if ld < 0 or not b_re < 0.0:
        return False
    pl_f = state[PREV_LANE, veh[ld]]
    if not math.isfinite(pl_f) or lane_edge[int(pl_f)] < 0:
        return True
    pl, cl, fl = int(pl_f), lane[ld], lane[i]
    if pl == cl or pl == fl:
        return False
    e = lane_edge[pl]
    if e == lane_edge[cl] or e == lane_edge[fl]:
        return True
    beside = False
    for ln in own:
        if ln < 0:
            break
        if ln == pl:
            return False  # on the follower's own lanes: it came along them
        beside = beside or lane_edge[ln] == e
    return beside


@njit(cache=True)
def _rear_end(state, veh_class, t, vi, b):
    """The rear-end margin ``b`` of vehicle ``vi`` into its running minimum: that of a later
    pass, of a cut-in, of an entry inside its safe distance, or its own
    (:data:`ENTRY_T`'s comment)."""
    if state[CUT_IN, vi] == 1.0 and not b < 0.0:  # back to 0 (or no leader)
        state[CUT_IN, vi] = 0.0
    if state[ENTRY_T, vi] == t:  # the margin it entered the CZ with
        state[ENTRY_RE, vi] = b
        if veh_class[vi] == 0 and b < 0.0 and state[CUT_IN, vi] == 0.0:
            state[ENTRY_IN, vi] = 1.0
    if state[ENTRY_IN, vi] == 1.0 and not b < 0.0:
        state[ENTRY_IN, vi] = 0.0
    if math.isfinite(b):
        if state[AGAIN, vi] == 1.0:  # a later pass
            if b < state[MIN_RE_AGAIN, vi]:
                state[MIN_RE_AGAIN, vi] = b
        elif state[CUT_IN, vi] == 1.0:
            if b < state[MIN_RE_CUT, vi]:
                state[MIN_RE_CUT, vi] = b
        elif state[ENTRY_IN, vi] == 1.0:
            if b < state[MIN_RE_ENTRY, vi]:
                state[MIN_RE_ENTRY, vi] = b
        elif b < state[MIN_RE, vi]:
            state[MIN_RE, vi] = b


@njit(cache=True)
def _minima_and_rows(c, t, veh, fleet, a, fuel, cz, m, lat, out):
    """Per vehicle in the CZ: its leader's cut-ins, the running minima of its margins, its
    standstill, and its row of the step."""
    state, dt, veh_class = c.state, c.dt, c.veh_class
    lane, x, v, path = fleet.lane, fleet.x, fleet.v, fleet.path
    floats, codes, at = out.floats, out.codes, out.at
    b_re, leader = m.b_re, m.leader
    for k in range(len(cz)):
        i = cz[k]
        vi = veh[i]
        ld = leader[k]
        nl = veh[ld] if ld >= 0 else -1
        if nl != state[LEADER, vi]:
            cut = _cut_in(state, c.lane_edge, lane, veh, i, ld, b_re[k],
                          c.lanes.order[path[i]])
            state[CUT_IN, vi] = 1.0 if cut else 0.0
            if cut:
                state[CUT_INS, vi] += 1.0
            state[LEADER, vi] = nl
            state[ENTRY_IN, vi] = 0.0
        _rear_end(state, veh_class, t, vi, b_re[k])
        if lat[i] < state[MIN_LAT, vi]:
            state[MIN_LAT, vi] = lat[i]
            state[MIN_LAT_X, vi] = x[i]
        if v[i] < STAND_V:
            if math.isnan(state[STAND_T, vi]):
                state[STAND_T, vi] = t
            state[MAX_STAND, vi] = max(state[MAX_STAND, vi], t - state[STAND_T, vi] + dt)
        else:
            state[STAND_T, vi] = np.nan
        j = at + k
        floats[0, j], floats[1, j], floats[2, j], floats[3, j] = t, x[i], v[i], a[i]
        floats[4, j], floats[5, j] = fuel[i], b_re[k]
        floats[6, j] = lat[i] if math.isfinite(lat[i]) else np.nan
        codes[0, j], codes[1, j], codes[2, j] = vi, path[i], lane[i]
        codes[3, j] = veh_class[vi]


@njit(cache=True)
def _update(c, t, veh, fleet, a, fuel, cz, arrived, m, out):
    """Advance the per-vehicle accumulators by one step and write the CZ vehicles' rows
    (``m`` the step's :class:`~ocbf_traffic.sim.traffic.Margins`, ``out`` a
    :class:`StepRows`).

    ``c.state`` (rows :data:`ENTRY_T`...) and ``c.cp_prev`` (previous distance to go and
    lateral margin per vehicle and CP slot) are updated in place. The order of operations
    is that of the numpy steps this replaced: entries, integrals and exits, margins,
    minima, rows, and the state becomes the previous one.
    """
    state = c.state
    _entries(state, t, veh, fleet.v, cz)
    _integrals(c, t, veh, fleet, a, fuel, arrived)
    lat = _lateral(state, c.cp_prev, veh, m.rows, m.b_lat)
    _minima_and_rows(c, t, veh, fleet, a, fuel, cz, m, lat, out)
    for i in range(len(veh)):
        state[PREV_T, veh[i]] = t
        state[PREV_X, veh[i]] = fleet.x[i]
        state[PREV_V, veh[i]] = fleet.v[i]
        state[PREV_LANE, veh[i]] = fleet.lane[i]


@njit(cache=True)
def _record(c, t, veh, fleet, a, fuel, known, cz, arrived, out):
    """One step after the fuel read: the margins of the vehicles in the CZ
    (:func:`ocbf_traffic.sim.traffic.step_margins`), then :func:`_update`, then the
    controller's step columns of the CZ vehicles (``out``: a :class:`StepRows`)."""
    x, state = fleet.x, c.state
    first_x = np.empty(len(veh))
    for i in range(len(veh)):  # located after a step unseen or off the paths: a new pass
        vi = veh[i]
        if math.isfinite(x[i]) and not (math.isfinite(state[PREV_X, vi])
                                        and state[PREV_T, vi] > t - 1.5 * c.dt):
            state[FIRST_X, vi] = x[i]
        first_x[i] = state[FIRST_X, vi]
    m = step_margins(c.lanes, c.shared, c.cps, fleet, cz, known, first_x, c.phi, c.delta,
                     c.scale_delta)
    _update(c, t, veh, fleet, a, fuel, cz, arrived, m, out)
    floats, codes, at = out.floats, out.codes, out.at
    for j in range(out.extra_f.shape[0]):
        for k in range(len(cz)):
            floats[out.first_f + j, at + k] = out.extra_f[j, cz[k]]
    for j in range(out.extra_i.shape[0]):
        for k in range(len(cz)):
            codes[out.first_i + j, at + k] = out.extra_i[j, cz[k]]


#: Fields of :class:`RecordArgs`: the run-constant arguments of :func:`_record`.
RECORD_ARGS = ("lanes", "shared", "cps", "dt", "phi", "delta", "scale_delta", "veh_path",
               "veh_class", "state", "cp_prev", "lane_edge")


@structref.register
class RecordArgsType(ArgsType):
    """numba's type of :class:`RecordArgs`."""


class RecordArgs(ArgsProxy):
    """The run-constant arguments of :func:`_record` (:data:`RECORD_ARGS`) as one object
    (:mod:`ocbf_traffic.kernel_args`): the path table's named tables, the margins'
    constants, and the accumulators it updates in place."""

    FIELDS = RECORD_ARGS


structref.define_proxy(RecordArgs, RecordArgsType, RECORD_ARGS)


@njit(cache=True)
def _new_record_args(*args):
    """A :class:`RecordArgs` from its fields (cached: :mod:`ocbf_traffic.kernel_args`)."""
    return RecordArgs(*args)


RecordArgs.build = staticmethod(_new_record_args)


@njit(cache=True)
def _record_of(c, t, veh, path, lane, lane_pos, x, v, a, fuel, known, cz, arrived, floats,
               codes, at, extra_f, first_f, extra_i, first_i):
    """:func:`_record` of one step with its run-constant arguments ``c``
    (:class:`RecordArgs`). Called from Python once per step, it takes the step's arrays one
    by one: a tuple argument costs about 3 us to type at the call, an array 0.2 us
    (docs/performance.md); the named tables are built here."""
    _record(c, t, veh, Fleet(path, lane, lane_pos, x, v), a, fuel, known, cz, arrived,
            StepRows(floats, codes, at, extra_f, first_f, extra_i, first_i))


def _step_schema(extra: Mapping[str, str]) -> pa.Schema:
    """The schema of ``steps.parquet``: the recorder's columns, then the controller's."""
    return pa.schema([
        pa.field("time_s", pa.float64()),
        pa.field("veh_id", _DICT),
        pa.field("path", _DICT),
        pa.field("lane", _DICT),
        pa.field("vehicle_class", _DICT),
        pa.field("x_m", pa.float64()),
        pa.field("speed_mps", pa.float64()),
        pa.field("accel_mps2", pa.float64()),
        pa.field("fuel_mg_s", pa.float64()),
        pa.field("rear_end_margin_m", pa.float64()),
        pa.field("lateral_margin_m", pa.float64()),
    ] + [pa.field(k, pa.from_numpy_dtype(np.dtype(t))) for k, t in extra.items()])


def _lane_edges(table: PathTable) -> np.ndarray:
    """Per lane code: a code of its edge (-1 for the off-path code), to tell a lane change
    (same edge, other lane) from moving on along the path."""
    edges: dict[str, int] = {}
    out = np.full(len(table.lane_code) + 1, -1, dtype=np.int64)
    for ln, c in table.lane_code.items():
        out[c] = edges.setdefault(ln.rsplit("_", 1)[0], len(edges))
    return out


class Recorder:
    """Measures and records one run, both arms alike.

    Fed once per step with the state in path coordinates (positions in the step's arrays,
    vehicle indices into the demand table), it keeps per-vehicle accumulators and streams
    per-step rows for the vehicles inside the CZ.
    """

    def __init__(self, out_dir: Path, sc: Scenario, table: PathTable, demand: pd.DataFrame,
                 veh_path: np.ndarray, free_flow_s: np.ndarray,
                 extra_step_columns: Mapping[str, str] | None = None,
                 is_cav: np.ndarray | None = None):
        """``veh_path``: each vehicle's path code (the runner's array, read as it changes
        when a route file's vehicles are matched to paths); ``free_flow_s``: per path, the
        time through the CZ at the speed limits (for the delay)."""
        self.out = out_dir
        self.sc = sc
        self.table = table
        self.demand = demand
        n = len(demand)
        self.veh_path = veh_path
        self.free_flow_s = np.asarray(free_flow_s, dtype=float)
        # Per vehicle: its class code (CLASSES; all CAVs unless told)
        self.veh_class = (np.zeros(len(demand), dtype=np.int32) if is_cav is None
                          else np.where(np.asarray(is_cav, bool), 0, 1).astype(np.int32))
        lanes = sorted(table.lane_code, key=table.lane_code.get) + ["(off path)"]
        self.extra = dict(extra_step_columns or {})

        # Per-vehicle accumulators, indexed like the demand table: the rows of one array
        # (one argument for the compiled update), each also an attribute.
        self.state = np.empty((len(_STATE_INIT), n))
        self.state[:] = np.array(_STATE_INIT)[:, None]
        (self.entry_t, self.entry_v, self.exit_t, self.energy, self.fuel, self.min_re,
         self.min_lat, self.min_lat_x, self.lat_cp, self.prev_t, self.prev_x,
         self.prev_v, self.entry_re, self.prev_lane, self.leader, self.cut_in,
         self.min_re_cut, self.cut_ins, self.entry_in, self.min_re_entry, self.stand_t,
         self.max_stand, self.first_x, self.in_cz_now, self.again, self.min_re_again,
         self.lat_cp_again) = self.state
        self.lane_edge = _lane_edges(table)
        # Previous step's distance to go and lateral margin per vehicle and CP slot.
        self.cp_prev = np.full((2, n, table.max_cps), np.nan)
        self.prev_d, self.prev_b = self.cp_prev
        self.vehicle_steps = 0
        self.t_last = -math.inf  # the time of the last step recorded
        self.collisions: list[dict[str, Any]] = []
        # the rows of passes that ended in another zone's (new_passes), and per vehicle its
        # passes before the current one
        self.closed: list[pd.DataFrame] = []
        self.passes = np.zeros(n, dtype=np.int64)
        o = sc.ocbf
        self._record_args = RecordArgs(
            table.lanes, table.shared, table.cps, sc.dt, float(o.phi), float(o.delta),
            bool(o.scale_delta), self.veh_path, self.veh_class, self.state, self.cp_prev,
            self.lane_edge)
        # Before steps.parquet.part appears: a run is interruptible once that file exists.
        self._warm_up()

        self.steps = StepWriter(out_dir / "steps.parquet", _step_schema(self.extra), {
            "veh_id": list(demand["veh_id"]), "path": list(table.names), "lane": lanes,
            "vehicle_class": list(CLASSES)},
            repeating=["time_s"])
        where = self.steps.where
        assert [where[c] for c in _FLOAT_COLUMNS + _CODE_COLUMNS] == (
            [(0, j) for j in range(len(_FLOAT_COLUMNS))]
            + [(1, j) for j in range(len(_CODE_COLUMNS))]), "the layout _update writes"
        # The controller's columns: consecutive rows of each block (schema order), which
        # _record fills from the controller's float and integer blocks.
        self._extra_names = tuple(tuple(k for k in self.extra if where[k][0] == b)
                                  for b in (0, 1))
        self._extra_first = tuple(where[names[0]][1] if names else 0
                                  for names in self._extra_names)
        for names, first in zip(self._extra_names, self._extra_first, strict=True):
            assert [where[k][1] for k in names] == list(range(first, first + len(names)))
        # Per layout of the controller's StepColumns: its blocks that are these rows.
        self._extra_fast: dict[tuple, tuple[int | None, int | None]] = {}

    def _warm_up(self) -> None:
        """Load the compiled functions now, with the step's argument types, so that the first
        step does not pay for it (tens of ms from the cache, seconds to compile after an
        edit). An empty step: nothing changes."""
        tb, none, f = self.table, np.zeros(0, np.int64), np.zeros(0)
        codes, *_ = _classify(none, none, f, self.prev_x, self.veh_path, tb.lanes.exit_m,
                              tb.lanes.offsets)
        index = codes[:0]
        _record_of(self._record_args, 0.0, none, index, none, f, f, f, f, f, index, index,
                   none, np.zeros((1, 0)), np.zeros((1, 0), np.int64), 0, _NO_EXTRA[0], 0,
                   _NO_EXTRA[1], 0)

    def record(self, t: float, veh: np.ndarray, lane: np.ndarray, x: np.ndarray,
               v: np.ndarray, a: np.ndarray,
               fuel: np.ndarray | Callable[[np.ndarray], np.ndarray], arrived: np.ndarray,
               collisions: list[dict[str, Any]],
               extra: Mapping[str, np.ndarray] | None = None) -> None:
        """Record one step. Arrays are aligned (one entry per vehicle in the network).

        ``fuel`` may be a function of positions in the arrays returning their fuel (mg/s):
        then only the vehicles that need it are read from SUMO.
        """
        tb = self.table
        # Integer positions as int64 (an empty ``arrived`` may come as float).
        veh, lane, arrived = (np.asarray(veh, np.int64), np.asarray(lane, np.int64),
                              np.asarray(arrived, np.int64))
        codes, lane_pos, nk, nc, nn = _classify(veh, lane, x, self.prev_x, self.veh_path,
                                                tb.lanes.exit_m, tb.lanes.locate)
        n = len(veh)
        path, known = codes[:n], codes[n:n + nk]
        cz, need = codes[n + nk:n + nk + nc], codes[n + nk + nc:n + nk + nc + nn]
        if callable(fuel):  # read on demand: only vehicles whose fuel is integrated or written
            fuel_all = np.zeros(n)  # 0 * w = 0 where not read
            fuel_all[need] = fuel(need)
        else:
            fuel_all = np.asarray(fuel, dtype=float)

        # Margins (sim.traffic.step_margins), the accumulators and the controller's
        # columns, in one compiled call.
        at = self.steps.reserve(nc)
        blocks = self.steps.blocks
        ef, ei = self._extra_blocks(extra, n) if self.extra and nc else _NO_EXTRA
        _record_of(self._record_args, t, veh, path, lane, lane_pos, x, np.asarray(v, float),
                   np.asarray(a, float), fuel_all, known, cz, arrived, blocks[0], blocks[1],
                   at, ef, self._extra_first[0], ei, self._extra_first[1])
        self.steps.commit(nc)
        self.vehicle_steps += nc
        self.t_last = t
        for c in collisions:
            zone = self.zone_at(c["lane"], c["pos_m"])
            self.collisions.append({"time_s": t, **c, "in_cz": bool(zone), "zone": zone})

    def zone_at(self, lane: str, pos: float) -> str:
        """The zone whose CZ holds lane position ``pos`` on ``lane`` (between the CZ entry
        and exit of some path through that lane), "" outside the CZ."""
        tb = self.table
        code = tb.lane_code.get(lane)
        if code is None:
            return ""
        x = tb.lanes.offsets[:, code] + pos
        on = np.flatnonzero((x >= 0.0) & (x <= tb.lanes.exit_m))
        return tb.zone[on[0]] if on.size else ""

    def _extra_blocks(self, extra: Mapping[str, np.ndarray] | None,
                      n: int) -> tuple[np.ndarray, np.ndarray]:
        """The controller's step columns as a float64 and an int64 block over the step's
        ``n`` vehicles (rows in the writer's order): the controller's own blocks where they
        are exactly these (:class:`ocbf_traffic.control.interface.StepColumns`), else
        stacked; none given: NaN floats and zero integers."""
        fast: tuple = (None, None)
        if type(extra) is StepColumns:  # (not isinstance: an ABC's check, every step)
            fast = self._extra_fast.get(extra.names)
            if fast is None:  # which of its blocks are exactly these rows, per layout
                fast = self._extra_fast[extra.names] = tuple(
                    next((j for j, have in enumerate(extra.names) if have == names), None)
                    for names in self._extra_names)
        out = []
        # dtype objects, not the scalar types: comparing a dtype to np.float64 converts it
        for names, dt, j in zip(self._extra_names, (_F8, _I8), fast, strict=True):
            src = extra.blocks[j] if j is not None else None
            if src is None or src.dtype != dt or not src.flags.c_contiguous:
                src = (np.full((len(names), n), np.nan if dt == _F8 else 0, dt)
                       if extra is None else
                       np.array([np.asarray(extra[k]) for k in names], dt).reshape(-1, n))
            out.append(src)
        return out[0], out[1]

    # -- results -----------------------------------------------------------------------------
    def passes_back(self, qs: np.ndarray) -> None:
        """Vehicles ``qs`` (demand indices) came back into the zone straight on from their
        last pass's exit (:meth:`~ocbf_traffic.sim.traffic.RouteMatcher.passes_back`): they
        have left it once (``AGAIN``), as a vehicle that left the CZ's lanes in between."""
        self.state[AGAIN, np.asarray(qs, dtype=np.int64)] = 1.0

    def new_passes(self, qs: np.ndarray, paths: np.ndarray,
                   extra: Mapping[str, np.ndarray]) -> None:
        """Vehicles ``qs`` (demand indices) start a pass in another zone: the rows of the
        passes they end (made on ``paths``; ``extra`` their controller's and matcher's
        columns, aligned with ``qs``) are kept for vehicles.parquet, and their figures
        start anew."""
        qs = np.asarray(qs, dtype=np.int64)
        done = np.isfinite(self.entry_t[qs])
        if done.any():
            self.closed.append(self.vehicles_frame(
                {k: np.asarray(v)[done] for k, v in extra.items()}, qs[done],
                np.asarray(paths, dtype=np.int64)[done]))
        self.state[:, qs] = np.array(_STATE_INIT)[:, None]
        self.cp_prev[:, qs] = np.nan
        self.passes[qs[done]] += 1

    def vehicles_frame(self, extra: Mapping[str, np.ndarray] | None = None,
                       rows: np.ndarray | None = None,
                       paths: np.ndarray | None = None) -> pd.DataFrame:
        """One row per vehicle that entered the CZ on its current pass (``extra``: more
        columns over every vehicle); or, given ``rows`` (demand indices) and the ``paths``
        of their passes, those rows (``extra`` aligned with them)."""
        entered = np.flatnonzero(np.isfinite(self.entry_t)) if rows is None else rows
        d = self.demand.iloc[entered]

        def fin(a: np.ndarray) -> np.ndarray:
            a = a[entered]
            return np.where(np.isfinite(a), a, np.nan)

        path = self.veh_path[entered] if paths is None else paths
        travel = self.exit_t[entered] - self.entry_t[entered]
        df = pd.DataFrame({
            "veh_id": d["veh_id"].to_numpy(),
            "vehicle_class": np.array(CLASSES, dtype=object)[self.veh_class[entered]],
            "path": np.array(self.table.names, dtype=object)[path],
            "zone": np.array(self.table.zone, dtype=object)[path],
            # its passes through zones before this one (a route through several zones)
            "zone_pass": self.passes[entered],
            "scheduled_depart_s": d["depart_s"].to_numpy(),
            "entry_time_s": self.entry_t[entered],
            # SUMO places a vehicle at its depart position one step after its depart time.
            "entry_delay_s": self.entry_t[entered] - d["depart_s"].to_numpy() - self.sc.dt,
            "entry_speed_mps": self.entry_v[entered],
            "exit_time_s": self.exit_t[entered],
            "travel_time_s": travel,
            # the time lost against driving the path at its speed limits
            "delay_s": travel - self.free_flow_s[path],
            "energy": self.energy[entered],
            "fuel_mg": self.fuel[entered],
            # without the cut-ins (a leader changing lanes into its safe distance), which
            # are counted and have their own minimum, and without a CAV's steps after it
            # entered inside its safe distance, until back to 0 (their own minimum)
            "min_rear_end_margin_m": fin(self.min_re),
            "cut_ins": self.cut_ins[entered].astype(np.int64),
            "min_rear_end_margin_cut_in_m": fin(self.min_re_cut),
            # < 0: it entered outside its rear-end safe set (a route file's vehicle that
            # SUMO brought in too close); NaN: no leader then
            "entry_rear_end_margin_m": self.entry_re[entered],
            "min_rear_end_margin_entry_m": fin(self.min_re_entry),
            "min_lateral_margin_m": fin(self.min_lat),
            "min_lateral_margin_x_m": self.min_lat_x[entered],
            "lateral_margin_at_cp_m": fin(self.lat_cp),
            # its passes after the first (a route back into the CZ; SUMO drives them)
            "min_rear_end_margin_again_m": fin(self.min_re_again),
            "lateral_margin_at_cp_again_m": fin(self.lat_cp_again),
            # the longest it stood (slower than STAND_V) in the CZ: a queue's wait
            "max_standstill_s": self.max_stand[entered],
        })
        for k, arr in (extra or {}).items():
            df[k] = arr[entered] if rows is None else arr
        return df

    def _stuck(self) -> tuple[int, int]:
        """Vehicles in the CZ at the last recorded step, and those of them that moved less
        than :data:`STUCK_M` over the last :data:`STUCK_WINDOW_S` (a deadlock or a queue
        that never clears: what a run must not end with)."""
        if not self.steps.total_rows:
            return 0, 0
        t = pq.read_table(self.steps.path, columns=["time_s"]).column(0)
        t_end = float(pc.max(t).as_py())
        if t_end < self.t_last - 1e-9:  # the CZ was empty at the last step
            return 0, 0
        last = pq.read_table(self.steps.path, columns=["veh_id", "time_s", "x_m"],
                             filters=[("time_s", ">=", t_end - STUCK_WINDOW_S - 1e-9)])
        df = last.to_pandas()
        df["veh_id"] = df["veh_id"].astype(str)
        end = set(df.loc[df["time_s"] == t_end, "veh_id"])
        g = df[df["veh_id"].isin(end)].groupby("veh_id")
        span = g["time_s"].min()
        moved = g["x_m"].max() - g["x_m"].min()
        window = t_end - span >= STUCK_WINDOW_S - 1e-6
        return len(end), int(((moved < STUCK_M) & window).sum())

    def _by_class(self, veh: pd.DataFrame, done: pd.DataFrame) -> dict[str, Any]:
        """The summary's figures per vehicle class (``<figure>_cav``, ``<figure>_hdv``; NaN
        for a class with no vehicle), and the collisions that involve a CAV and those
        between two HDVs."""
        out: dict[str, Any] = {}
        for cls in CLASSES:
            v, d = veh[veh["vehicle_class"] == cls], done[done["vehicle_class"] == cls]
            out[f"vehicles_entered_{cls}"] = len(v)
            for key, col in (("mean_travel_time_s", "travel_time_s"),
                             ("mean_delay_s", "delay_s"), ("mean_energy", "energy"),
                             ("mean_fuel_mg", "fuel_mg")):
                out[f"{key}_{cls}"] = float(d[col].mean()) if len(d) else float("nan")
            out[f"throughput_veh_per_h_{cls}"] = len(d) / self.sc.duration * 3600.0
            out[f"cut_ins_{cls}"] = int(v["cut_ins"].sum())
            out[f"max_standstill_s_{cls}"] = float(v["max_standstill_s"].max()) if len(v) \
                else float("nan")
            for key, col in (("min_rear_end_margin_m", "min_rear_end_margin_m"),
                             ("min_rear_end_margin_entry_m", "min_rear_end_margin_entry_m"),
                             ("min_lateral_margin_at_cp_m", "lateral_margin_at_cp_m")):
                x = v[col].dropna()
                out[f"{key}_{cls}"] = float(x.min()) if len(x) else float("nan")
        cls_of = self.class_of()
        with_cav = [c for c in self.collisions
                    if "cav" in (cls_of.get(c["collider"]), cls_of.get(c["victim"]))]
        out["collisions_with_cav"] = len(with_cav)
        out["collisions_hdv_only"] = len(self.collisions) - len(with_cav)
        # Where and who, by pairs of vehicles that collided (SUMO reports a record per step
        # of contact): in the CZ with a CAV involved, in the CZ between HDVs, outside it
        # (SUMO's own drivers, e.g. at another junction's signals). A pair counts where it
        # first touched.
        first: dict[tuple[str, str], dict[str, Any]] = {}
        for c in self.collisions:
            first.setdefault((c["collider"], c["victim"]), c)
        cav_pair = [("cav" in (cls_of.get(a), cls_of.get(b))) for a, b in first]
        in_cz = [c["in_cz"] for c in first.values()]
        out["collision_pairs"] = len(first)
        out["collisions_cz_cav"] = sum(z and w for z, w in zip(in_cz, cav_pair, strict=True))
        out["collisions_cz_hdv"] = sum(in_cz) - out["collisions_cz_cav"]
        out["collisions_outside_cz"] = len(first) - sum(in_cz)
        return out

    def zones_frame(self, veh: pd.DataFrame, coll: pd.DataFrame) -> pd.DataFrame:
        """One row per zone of the CZ: its passes (``veh``: the vehicles frame, a row per
        pass), their mean travel time and delay, the colliding pairs that first touched in
        it with a CAV involved (``coll``: the collision records), the CAVs' smallest
        margins, their infeasible QP steps (the OCBF arm), the longest standstill."""
        cls_of = self.class_of()
        first = coll.drop_duplicates(["collider", "victim"])
        cav_pair = (first["collider"].map(cls_of).eq("cav") | first["victim"].map(cls_of).eq("cav"))
        rows = []
        for label in self.table.zone_labels:
            v = veh[veh["zone"] == label]
            done = v[np.isfinite(v["exit_time_s"])]
            cav = v[v["vehicle_class"] == "cav"]
            row = {"zone": label, "vehicles_entered": len(v), "vehicles_exited": len(done),
                   "mean_travel_time_s": float(done["travel_time_s"].mean()),
                   "mean_delay_s": float(done["delay_s"].mean()),
                   "collisions_cz_cav": int((cav_pair & first["zone"].eq(label)).sum()),
                   "min_rear_end_margin_m_cav": float(cav["min_rear_end_margin_m"].min()),
                   "min_lateral_margin_at_cp_m_cav": float(cav["lateral_margin_at_cp_m"].min()),
                   "max_standstill_s": float(v["max_standstill_s"].max()) if len(v) else 0.0}
            for col in ("infeasible_steps", "reentries"):
                if col in v:
                    row[col] = int(v[col].sum())
            rows.append(row)
        return pd.DataFrame(rows)

    def class_of(self) -> dict[str, str]:
        """Each scheduled vehicle's class (``cav`` or ``hdv``) by id."""
        return dict(zip(self.demand["veh_id"], np.array(CLASSES)[self.veh_class], strict=True))

    def finish(self, status: str, wall_time_s: float, vehicles_extra=None,
               summary_extra: Mapping[str, Any] | None = None,
               ssm_raw: pd.DataFrame | None = None,
               trips: pd.DataFrame | None = None) -> dict[str, Any]:
        """Close the step stream, write vehicles/summary/collisions (and, given SUMO's SSM
        records ``ssm_raw``, conflicts.parquet and the ``ssm_*`` columns; given the trips of
        a route file's run, :func:`ocbf_traffic.sim.tripinfo.trips_table`, trips.parquet
        and the trip columns, RESCO's delay among them); return the summary row."""
        self.steps.close()
        in_cz_end, stuck = self._stuck()
        veh = self.vehicles_frame(vehicles_extra)
        if self.closed:  # a route through several zones: a row per pass, in time order
            veh = pd.concat([*self.closed, veh], ignore_index=True)[veh.columns].sort_values(
                ["entry_time_s", "veh_id"], kind="stable", ignore_index=True)
        write_parquet_atomic(veh, self.out / "vehicles.parquet")
        coll = pd.DataFrame(self.collisions, columns=[
            "time_s", "collider", "victim", "type", "lane", "pos_m", "collider_speed_mps",
            "victim_speed_mps", "in_cz", "zone"])
        write_parquet_atomic(coll, self.out / "collisions.parquet")
        write_parquet_atomic(self.zones_frame(veh, coll), self.out / "zones.parquet")
        done = veh[np.isfinite(veh["exit_time_s"])]
        sc = self.sc

        def mean(s: pd.Series) -> float:
            return float(s.mean()) if len(s) else float("nan")

        def nanmin(s: pd.Series) -> float:
            s = s.dropna()
            return float(s.min()) if len(s) else float("nan")

        summary = {
            "scenario": sc.name,
            "network": sc.network,
            "controller": sc.controller,
            "seed": sc.seed,
            "status": status,
            "duration_s": sc.duration,
            "vehicles_scheduled": len(self.demand),
            "vehicles_entered": len(veh),
            "vehicles_exited": len(done),
            "mean_travel_time_s": mean(done["travel_time_s"]),
            "mean_entry_delay_s": mean(veh["entry_delay_s"]),
            "mean_delay_s": mean(done["delay_s"]),
            "mean_energy": mean(done["energy"]),
            "mean_fuel_mg": mean(done["fuel_mg"]),
            "throughput_veh_per_h": len(done) / sc.duration * 3600.0,
            "collisions": len(self.collisions),
            "min_rear_end_margin_m": nanmin(veh["min_rear_end_margin_m"]),
            "cut_ins": int(veh["cut_ins"].sum()),
            "min_rear_end_margin_cut_in_m": nanmin(veh["min_rear_end_margin_cut_in_m"]),
            "entered_unsafe": int((veh["entry_rear_end_margin_m"] < -0.05).sum()),
            "min_rear_end_margin_entry_m": nanmin(veh["min_rear_end_margin_entry_m"]),
            "min_lateral_margin_m": nanmin(veh["min_lateral_margin_m"]),
            "min_lateral_margin_at_cp_m": nanmin(veh["lateral_margin_at_cp_m"]),
            "min_rear_end_margin_again_m": nanmin(veh["min_rear_end_margin_again_m"]),
            "min_lateral_margin_at_cp_again_m": nanmin(veh["lateral_margin_at_cp_again_m"]),
            "vehicles_in_cz_at_end": in_cz_end,
            "stuck_at_end": stuck,
            "max_standstill_s": float(veh["max_standstill_s"].max()) if len(veh) else 0.0,
            "zones": len(self.table.zone_labels),
            "vehicle_steps": self.vehicle_steps,
            "wall_time_s": wall_time_s,
            "vehicle_steps_per_s": self.vehicle_steps / wall_time_s if wall_time_s else 0.0,
        }
        summary.update(self._by_class(veh, done))
        if "reorder_delay_s" in veh and len(veh):  # the OCBF arm: DR's fairness figure
            worst = veh["reorder_delay_s"].idxmax()
            summary["reorder_delay_max_s"] = float(veh.at[worst, "reorder_delay_s"])
            summary["reorder_delay_max_path"] = (str(veh.at[worst, "path"])
                                                 if summary["reorder_delay_max_s"] > 0 else "")
        if ssm_raw is not None:
            where = pq.read_table(self.out / "steps.parquet",
                                  columns=["time_s", "veh_id", "lane", "x_m"]).to_pandas()
            where = where[where["veh_id"].astype(str).isin(set(ssm_raw["ego"]))]
            conf = conflicts.annotate(ssm_raw, self.class_of(), where, sc.dt)
            write_parquet_atomic(conf, self.out / "conflicts.parquet")
            summary.update(conflicts.summary_columns(conf, sc.ssm, len(veh)))
        if trips is not None:
            write_parquet_atomic(trips, self.out / "trips.parquet")
            summary.update(resco_delay(trips))
        summary.update(summary_extra or {})
        write_parquet_atomic(pd.DataFrame([summary]), self.out / "summary.parquet")
        return summary
