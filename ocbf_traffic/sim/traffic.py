"""The traffic state in path coordinates, and who follows whom (all vehicles at once).

SUMO reports each vehicle's lane and lane position; :class:`PathTable` turns them into ``x``,
the distance travelled along the vehicle's own path since its CZ entry, and finds for every
vehicle its rear-end leader (physically ahead on its path) and, for every conflict point
(CP) on its path, its conflict predecessor. Both the recorder (margins, both arms) and the
OCBF coordinator use these functions, so both arms are measured with the same definitions.
The per-step searches are compiled loops (numba, cached next to this file): a numpy call
costs about 1 µs whatever its size, and a step of a few dozen vehicles made hundreds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import repeat
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from ocbf_traffic.sim.geometry import Geometry, PathGeometry


class Lanes(NamedTuple):
    """Where each path's lanes lie (path code ``p``, lane code ``ln``; the column
    ``n_lanes`` is every lane on no path)."""

    offsets: np.ndarray     # (n_paths, n_lanes + 1) x of the lane's start on p, NaN off p
    #: ``offsets`` extended to the other lanes of p's normal edges (the same x as p's lane):
    #: where a vehicle that changed lanes on a multi-lane edge is located (SUMO's own lane
    #: changes; CAVs under control never change lanes)
    locate: np.ndarray
    #: (n_paths, longest) p's lane codes in driving order, then those every path starting on
    #: p's exit lane takes next (a route that passes the CZ again from there), -1 pad: where
    #: a follower of p looks for its rear-end leader
    order: np.ndarray
    order_x: np.ndarray     # (n_paths, longest) x of each ``order`` lane's start on p
    exit_m: np.ndarray      # (n_paths,) the CZ exit's distance on p
    exit_start: np.ndarray  # (n_paths,) where p's exit lane starts


class Shared(NamedTuple):
    """The stretches of lanes two paths share: where a vehicle of path ``q`` counts as on
    the lanes of path ``p`` (combos), and where the two split again (diverges).

    A combo ``c`` is a (path ``p``, stretch start ``g``): ``combo_id[p, q, ln]`` the combo
    of a vehicle of ``q`` on lane ``ln`` seen from ``p`` (-1 where they do not share
    ``ln``), ``combo_start[c]`` the stretch's start on ``p`` (``+inf`` at index -1, the
    padding, so that a padded slot is never reached). A diverge ``k`` of (p, q) is a shared
    stretch's start on p, its split on p and on q, and ``clear``: a leader of q that has just
    taken its own branch stays the p-follower's leader, measured as if the branches were
    straight, until its front is ``clear`` past the split: ``diverge_clear_m`` past where the
    two branches are a car's width apart (``Geometry.split_apart_m``), its rear then clear
    of the p-lane (NaN padding)."""

    combo_id: np.ndarray   # (n_paths, n_paths, n_lanes + 1)
    combo_start: np.ndarray  # (n_combos + 1,)
    div_start: np.ndarray  # (n_paths, n_paths, K)
    div_end_p: np.ndarray  # (n_paths, n_paths, K)
    div_end_q: np.ndarray  # (n_paths, n_paths, K)
    div_clear: np.ndarray  # (n_paths, n_paths, K)


class ConflictPoints(NamedTuple):
    """The conflict points: per path code its CP slots (padded to the most CPs on a path),
    per global CP code what the point is (padded with one entry: never an empty array)."""

    count: np.ndarray     # (n_paths,) CPs on the path
    index: np.ndarray     # (n_paths, max_cps) global CP code, -1 padding
    dist: np.ndarray      # (n_paths, max_cps) distance of the CP from the CZ entry
    branch: np.ndarray    # (n_paths, max_cps) lane code of the path at the CP
    clear: np.ndarray     # (n_cps + 1,) a crossing's clearance (m), NaN: a merge
    touch: np.ndarray     # (n_cps + 1,) how far before the CP two cars can touch (m)
    junction: np.ndarray  # (n_cps + 1,) junction code of the CP


class Junctions(NamedTuple):
    """The junctions with CPs (junction code ``j``) as each path passes them, and SUMO's
    right of way between their links."""

    entry_m: np.ndarray    # (n_paths, n_junctions) where the path enters j, NaN: never
    exit_m: np.ndarray     # (n_paths, n_junctions) where it leaves j, NaN
    link: np.ndarray       # (n_paths, n_junctions) its SUMO link index at j, -1
    prohibits: np.ndarray  # (n_junctions, n_links, n_links) link a makes link b yield
    foes: np.ndarray       # (n_junctions, n_links, n_links) 1 they merge, 2 they cross, 0
    stop_m: np.ndarray     # (n_paths, n_junctions) its internal stop in j, NaN: none


def one_junction(count: np.ndarray, index: np.ndarray, dist: np.ndarray, entry_m: float,
                 foes: np.ndarray) -> tuple[ConflictPoints, Junctions]:
    """The tables of a zone with a single junction (code 0) that every path enters at
    ``entry_m`` and leaves 30 m later, each path its own link, from its CP slots (``count``,
    ``index``, ``dist`` as in :class:`ConflictPoints`) and the paths' ``foes`` (SUMO's
    codes): the states that the bench and the tests build for the crossing order."""
    n_paths = count.shape[0]
    m = int(index.max()) + 2
    cps = ConflictPoints(count, index, dist, index.copy(), np.zeros(m), np.zeros(m),
                         np.zeros(m, dtype=np.int64))
    e = np.full((n_paths, 1), float(entry_m))
    junctions = Junctions(e, e + 30.0, np.arange(n_paths, dtype=np.int64)[:, None],
                          np.zeros((1, n_paths, n_paths), dtype=np.bool_),
                          foes.astype(np.int8)[None], np.full((n_paths, 1), np.nan))
    return cps, junctions


@dataclass(frozen=True)
class PathTable:
    """Dense lookup tables built once per run from the geometry: names and codes, then the
    named tables the compiled kernels take (:class:`Lanes`, :class:`Shared`,
    :class:`ConflictPoints`, :class:`Junctions`)."""

    names: tuple[str, ...]
    code: dict[str, int]             # path name -> path code
    lane_code: dict[str, int]        # lane id -> lane code (unknown lanes -> n_lanes)
    lanes: Lanes
    #: join[p, q, ln]: where (x on p) the run of consecutive lanes that p shares with q and
    #: that contains ``ln`` begins; +inf where p and q do not share ``ln`` (two roundabout
    #: paths can share two separate stretches of the ring, hence per lane)
    join: np.ndarray
    shared: Shared
    cps: ConflictPoints
    cp_ids: tuple[str, ...]          # global CP code -> cp_id
    cp_kind: tuple[str, ...]         # global CP code -> "merge" | "cross"
    junction_ids: tuple[str, ...]    # junction code -> id (the junctions with CPs)
    junctions: Junctions
    diverge_clear_m: float
    #: path code -> the label of its zone (:attr:`ocbf_traffic.sim.geometry.Geometry.zones`)
    zone: tuple[str, ...] = ()
    #: the zones' labels, each once, in the CZ's order
    zone_labels: tuple[str, ...] = ()

    @property
    def max_cps(self) -> int:
        return self.cps.index.shape[1]

    @classmethod
    def from_geometry(cls, geom: Geometry, diverge_clear_m: float = 7.0) -> PathTable:
        """Tables of ``geom``; ``diverge_clear_m``: how far past a split a leader that took
        another branch still counts (default: a 5 m vehicle plus 2 m)."""
        names = tuple(sorted(geom.paths))
        code = {n: i for i, n in enumerate(names)}
        lanes = sorted({ln for p in geom.paths.values() for ln in p.lane_offsets})
        lane_code = {ln: i for i, ln in enumerate(lanes)}
        join = _join(geom, names, lane_code)
        cp_ids = sorted({cp.cp_id for p in geom.paths.values() for cp in p.conflict_points})
        kinds = {cp.cp_id: cp.kind for p in geom.paths.values() for cp in p.conflict_points}
        junction_ids = tuple(sorted({cp.junction for p in geom.paths.values()
                                     for cp in p.conflict_points}))
        zone = _zone_of(geom, names)
        return cls(names, code, lane_code, _lanes(geom, names, code, lane_code), join,
                   _shared(geom, names, join, diverge_clear_m),
                   _conflict_points(geom, names, code, lane_code, cp_ids, junction_ids),
                   tuple(cp_ids), tuple(kinds[c] for c in cp_ids), junction_ids,
                   _junctions(geom, names, code, cp_ids, junction_ids),
                   float(diverge_clear_m), zone,
                   tuple(z.label for z in geom.zones) or tuple(dict.fromkeys(zone)))

    def lane_codes(self, lanes: list[str]) -> np.ndarray:
        """Lane codes of SUMO lane ids (lanes on no path get the NaN column)."""
        # map() over dict.get: no Python frame per vehicle
        return np.fromiter(map(self.lane_code.get, lanes, repeat(len(self.lane_code))),
                           np.int64, len(lanes))

    def locate(self, path: np.ndarray, lane: np.ndarray, lane_pos: np.ndarray) -> np.ndarray:
        """x along each vehicle's own path, also on another lane of one of its path's edges
        (NaN where its edge is not on its path)."""
        return _locate(path, lane, lane_pos, self.lanes.locate)

    def locate_vehicles(self, veh_path: np.ndarray, veh: np.ndarray, lane: np.ndarray,
                        lane_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each vehicle's path (``veh_path[veh]``) and :meth:`locate`'s x on it, in one
        compiled call (numpy's fancy indexing costs microseconds per call here)."""
        return _locate_vehicles(veh_path, veh, lane, lane_pos, self.lanes.locate)


def _lanes(geom: Geometry, names: tuple[str, ...], code: dict[str, int],
           lane_code: dict[str, int]) -> Lanes:
    """The :class:`Lanes` table of ``geom``."""
    offsets = np.full((len(names), len(lane_code) + 1), np.nan)
    for n, p in geom.paths.items():
        for ln, off in p.lane_offsets.items():
            offsets[code[n], lane_code[ln]] = off
    exit_m = np.array([geom.paths[n].exit_distance_m for n in names])
    exit_start = np.array([geom.paths[n].lane_offsets[geom.paths[n].exit_lane]
                           for n in names])
    locate = offsets.copy()
    by_edge: dict[str, list[str]] = {}
    for ln in lane_code:
        if not ln.startswith(":"):
            by_edge.setdefault(ln.rsplit("_", 1)[0], []).append(ln)
    for n, p in geom.paths.items():
        for ln, off in p.lane_offsets.items():
            for sib in by_edge.get(ln.rsplit("_", 1)[0], []) if not ln.startswith(":") else []:
                if sib not in p.lane_offsets:
                    locate[code[n], lane_code[sib]] = off
    n_lanes = offsets.shape[1] - 1
    seqs = [[(int(ln), float(row[ln]))
             for ln in sorted(np.flatnonzero(np.isfinite(row[:n_lanes])), key=row.__getitem__)]
            for row in offsets]
    for n, p in geom.paths.items():
        seqs[code[n]] += [(lane_code[ln], x) for ln, x in lanes_after(geom, p)]
    order = np.full((len(seqs), max(len(q) for q in seqs)), -1, dtype=np.int64)
    order_x = np.full(order.shape, np.nan)
    for i, q in enumerate(seqs):
        order[i, :len(q)] = [ln for ln, _ in q]
        order_x[i, :len(q)] = [x for _, x in q]
    return Lanes(offsets, locate, order, order_x, exit_m, exit_start)


def lanes_after(geom: Geometry, p: PathGeometry) -> list[tuple[str, float]]:
    """The lanes past the end of path ``p`` that every path starting on its exit lane takes
    next (their common lanes, up to where they part), with the x of each lane's start as
    seen from ``p``; none where no path starts there. A vehicle whose route passes the CZ
    again from its exit lane is still on its way: the vehicles ahead on the next path are
    its leaders before it gets onto that path (it would come onto it too close behind them
    otherwise)."""
    last = p.lane_sequence[-1]
    nxt = [q for q in geom.paths.values() if q.lane_sequence[0] == last and q.name != p.name]
    if not nxt:
        return []
    common = []
    for lanes in zip(*(q.lane_sequence[1:] for q in nxt), strict=False):
        if any(ln != lanes[0] for ln in lanes) or lanes[0] in p.lane_offsets:
            break
        common.append(lanes[0])
    shift = p.lane_offsets[last] - nxt[0].lane_offsets[last]  # (the same lanes on every one)
    return [(ln, shift + nxt[0].lane_offsets[ln]) for ln in common]


def _zone_of(geom: Geometry, names: Sequence[str]) -> tuple[str, ...]:
    """Per path (in ``names``' order) the label of its zone; the first CZ junction for a
    geometry without zones."""
    of = {n: z.label for z in geom.zones for n in z.paths}
    first = geom.zone.junctions[0] if geom.zone and geom.zone.junctions else ""
    return tuple(of.get(n, first) for n in names)


def _join(geom: Geometry, names: tuple[str, ...], lane_code: dict[str, int]) -> np.ndarray:
    """:attr:`PathTable.join` of ``geom``."""
    join = np.full((len(names), len(names), len(lane_code) + 1), np.inf)
    for a, na in enumerate(names):
        seq = geom.paths[na].lane_sequence
        for b, nb in enumerate(names):
            other = geom.paths[nb].lane_offsets
            start = None
            for ln in seq:
                if ln in other:
                    start = geom.paths[na].lane_offsets[ln] if start is None else start
                    join[a, b, lane_code[ln]] = start
                else:
                    start = None
    return join


def _combos(join: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct stretch starts of ``join`` per path as combos: ``(combo_id,
    combo_start)`` of :class:`Shared`."""
    n_paths = join.shape[0]
    ids = np.full(join.shape, -1, dtype=np.int64)
    starts: list[float] = []
    for p in range(n_paths):
        finite = np.isfinite(join[p])
        for g in np.unique(join[p][finite]):
            ids[p][finite & (join[p] == g)] = len(starts)
            starts.append(float(g))
    return ids, np.array(starts + [np.inf])


def _shared(geom: Geometry, names: tuple[str, ...], join: np.ndarray,
            diverge_clear_m: float) -> Shared:
    """The :class:`Shared` table of ``geom``: the combos of ``join`` and the diverges."""
    splits: dict[tuple[int, int], list[tuple[float, float, float, float]]] = {}
    for a, na in enumerate(names):
        seq_a, off_a = geom.paths[na].lane_sequence, geom.paths[na].lane_offsets
        for b, nb in enumerate(names):
            seq_b, off_b = geom.paths[nb].lane_sequence, geom.paths[nb].lane_offsets
            if a == b:
                continue
            i = 0
            while i < len(seq_a):
                if seq_a[i] not in off_b:
                    i += 1
                    continue
                i0 = i
                while i + 1 < len(seq_a) and seq_a[i + 1] in off_b:
                    i += 1
                last = seq_a[i]
                j = seq_b.index(last)
                if i + 1 < len(seq_a) and j + 1 < len(seq_b):  # both go on: a split
                    apart = geom.split_apart_m.get((seq_a[i + 1], seq_b[j + 1]), 0.0)
                    splits.setdefault((a, b), []).append(
                        (off_a[seq_a[i0]], off_a[seq_a[i + 1]], off_b[seq_b[j + 1]],
                         apart + diverge_clear_m))
                i += 1
    k_max = max([len(v) for v in splits.values()] + [1])
    div = np.full((4, len(names), len(names), k_max), np.nan)
    for (a, b), items in splits.items():
        for k, item in enumerate(items):
            div[:, a, b, k] = item
    return Shared(*_combos(join), div[0], div[1], div[2], div[3])


def _conflict_points(geom: Geometry, names: tuple[str, ...], code: dict[str, int],
                     lane_code: dict[str, int], cp_ids: list[str],
                     junction_ids: tuple[str, ...]) -> ConflictPoints:
    """The :class:`ConflictPoints` table of ``geom``."""
    cp_code = {c: i for i, c in enumerate(cp_ids)}
    kinds = {cp.cp_id: cp.kind for p in geom.paths.values() for cp in p.conflict_points}
    max_cps = max([len(p.conflict_points) for p in geom.paths.values()] + [1])
    count = np.zeros(len(names), dtype=np.int64)
    index = np.full((len(names), max_cps), -1, dtype=np.int64)
    dist = np.full((len(names), max_cps), np.nan)
    branch = np.full((len(names), max_cps), -1, dtype=np.int64)
    for n, p in geom.paths.items():
        i = code[n]
        count[i] = len(p.conflict_points)
        for s, cp in enumerate(p.conflict_points):
            index[i, s] = cp_code[cp.cp_id]
            dist[i, s] = cp.distance_m
            branch[i, s] = lane_code[_lane_at(p.lane_sequence, p.lane_offsets, cp.distance_m)]
    cp_node = {cp.cp_id: cp.junction for p in geom.paths.values() for cp in p.conflict_points}
    j_code = {j: i for i, j in enumerate(junction_ids)}
    clearance = {cp.cp_id: cp.clearance_m for p in geom.paths.values()
                 for cp in p.conflict_points}
    return ConflictPoints(
        count, index, dist, branch,
        np.array([clearance[c] if kinds[c] == "cross" else np.nan for c in cp_ids] + [np.nan]),
        np.array([clearance[c] for c in cp_ids] + [0.0]),
        np.array([j_code[cp_node[c]] for c in cp_ids] + [0], dtype=np.int64))


def _junctions(geom: Geometry, names: tuple[str, ...], code: dict[str, int],
               cp_ids: list[str], junction_ids: tuple[str, ...]) -> Junctions:
    """The :class:`Junctions` table of ``geom``."""
    j_code = {j: i for i, j in enumerate(junction_ids)}
    kinds = {cp.cp_id: cp.kind for p in geom.paths.values() for cp in p.conflict_points}
    shape = (len(names), max(len(junction_ids), 1))
    entry_m, exit_m = np.full(shape, np.nan), np.full(shape, np.nan)
    link = np.full(shape, -1, dtype=np.int64)
    stop_m = np.full(shape, np.nan)
    for n, p in geom.paths.items():
        for table, pairs in ((entry_m, p.junctions), (exit_m, p.junction_exits),
                             (link, p.links), (stop_m, p.internal_stops)):
            for j, value in pairs:
                if j in j_code:
                    table[code[n], j_code[j]] = value
    size = max([m.shape[0] for j, m in geom.prohibits.items() if j in j_code] + [1])
    prohibits = np.zeros((max(len(junction_ids), 1), size, size), dtype=np.bool_)
    for j, m in geom.prohibits.items():
        if j in j_code:
            prohibits[j_code[j], :m.shape[0], :m.shape[1]] = m
    # Links that meet at a CP of their junction: the pairs whose order matters there,
    # 2 where they cross (at some CP), else 1 where they merge.
    cp_links: dict[str, set[int]] = {}
    cp_node: dict[str, str] = {}
    for p in geom.paths.values():
        link_at = dict(p.links)
        for cp in p.conflict_points:
            cp_node[cp.cp_id] = cp.junction
            if link_at.get(cp.junction, -1) >= 0:
                cp_links.setdefault(cp.cp_id, set()).add(link_at[cp.junction])
    size = max([size] + [max(ls) + 1 for ls in cp_links.values()])
    foes = np.zeros((prohibits.shape[0], size, size), dtype=np.int8)
    prohibits = np.pad(prohibits, ((0, 0), (0, size - prohibits.shape[1]),
                                   (0, size - prohibits.shape[2])))
    for c, ls in cp_links.items():
        meet = 2 if kinds[c] == "cross" else 1
        for a in ls:
            for b in ls:
                if a != b:
                    j = j_code[cp_node[c]]
                    foes[j, a, b] = max(foes[j, a, b], meet)
    return Junctions(entry_m, exit_m, link, prohibits, foes, stop_m)


#: How much further than its reaction and braking distance (m) a CAV asks SUMO for a leader
#: past the end of its path's lanes.
BEYOND_MARGIN_M = 10.0


def blind_ends(geom: Geometry, table: PathTable) -> np.ndarray:
    """Per path code, where its lanes end because the exit edge does, short of
    ``cz.exit_length_m`` (the map's next junction is there): the vehicles past that point
    are on no path and no CAV's rear-end leader (:func:`see_beyond`). ``inf`` where the exit
    edge goes on past the zone's exit."""
    out = np.full(len(table.names), np.inf)
    for k, name in enumerate(table.names):
        p = geom.paths[name]
        into = p.exit_distance_m - p.lane_offsets.get(p.exit_lane, p.exit_distance_m)
        if p.exit_lane and into < geom.exit_length_m - 1e-6:
            out[k] = p.exit_distance_m
    return out


def beyond_queries(x: np.ndarray, v: np.ndarray, path: np.ndarray, cav: np.ndarray,
                   blind: np.ndarray, phi: float, brake: float) -> tuple[np.ndarray, np.ndarray]:
    """The CAVs whose reaction and braking distance (``phi v + v^2 / (2 brake)``, plus
    :data:`BEYOND_MARGIN_M`) reaches past the blind end of their path (:func:`blind_ends`),
    and how far ahead of each to ask SUMO for its leader."""
    ok = cav & np.isfinite(x) & (path >= 0)
    end = np.where(ok, blind[np.where(ok, path, 0)], np.inf)
    reach = phi * v + v * v / (2.0 * brake) + BEYOND_MARGIN_M
    q = np.flatnonzero(ok & (x <= end) & (x + reach > end))
    return q, end[q] - x[q] + reach[q]


def see_beyond(path: np.ndarray, lane: np.ndarray, x: np.ndarray, follower: np.ndarray,
               leader: np.ndarray, ahead: np.ndarray, last_lane: np.ndarray,
               blind: np.ndarray) -> np.ndarray:
    """Put each SUMO leader found past the blind end of a CAV's path (``leader``, step
    positions, -1 none) on that CAV's path, on its last lane (``last_lane`` per path code:
    the exit lane, which every path that reaches that end shares), ``ahead`` metres ahead of
    its front (in place), where it is off every path's lanes (NaN ``x``: not yet placed
    for another CAV this step) and past that end (``blind``, :func:`blind_ends`), whatever
    path it had: the CAV's rear-end constraint then holds against it as against any
    leader. For this step only. (Two paths can end in the same short exit edge: the leader
    may have left by the other.) Returns, per follower, whether its leader was placed for
    it: only such a leader's state is the view's to set (a vehicle located on a path of
    its own, a controlled CAV among them, keeps what SUMO measured)."""
    placed = np.zeros(len(follower), dtype=bool)
    for k, (f, j, a) in enumerate(zip(follower.tolist(), leader.tolist(), ahead.tolist(),
                                      strict=True)):
        if j >= 0 and not math.isfinite(x[j]) and x[f] + a > blind[path[f]]:
            path[j], lane[j], x[j] = path[f], last_lane[path[f]], x[f] + a
            placed[k] = True
    return placed


@njit(cache=True)
def _locate_vehicles(veh_path, veh, lane, lane_pos, offsets):
    path = np.empty(len(veh), np.int64)
    for i in range(len(veh)):
        path[i] = veh_path[veh[i]]
    return path, _locate(path, lane, lane_pos, offsets)


@njit(cache=True)
def _locate(path, lane, lane_pos, offsets):
    """``offsets[path, lane] + lane_pos`` (the same IEEE addition)."""
    out = np.empty(len(path))
    for i in range(len(path)):
        out[i] = offsets[path[i], lane[i]] + lane_pos[i]
    return out


def _lane_at(sequence: tuple[str, ...], offsets, distance: float) -> str:
    """The lane a path is on just before ``distance`` (a merge CP sits at a lane's start)."""
    current = sequence[0]
    for ln in sequence:
        if offsets[ln] < distance - 1e-6:
            current = ln
        else:
            break
    return current


def rear_end_leaders(table: PathTable, path: np.ndarray, lane: np.ndarray,
                     lane_pos: np.ndarray, x: np.ndarray,
                     followers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leader of each follower: the nearest vehicle ahead of it in its own lane.

    A vehicle whose lane lies ahead on the follower's path is its leader once both are on
    the lanes their paths share: a vehicle that merged in from another branch becomes the
    leader when the follower passes that merge point too; before, the two are in a lateral
    relation at the merge CP. Leaders thus change as vehicles merge in or diverge. Returns
    (leader position in the arrays or -1, front-to-front gap along the follower's path or NaN).
    A follower off its path's own lanes (located on another lane of one of its edges) has no
    leader; as a candidate it is on the lane it is on (``lane_pos``: its position there), the
    leader of a follower whose path has that lane (an HDV that changed lanes in front of a
    CAV, or stands there waiting to change back). A vehicle with a NaN ``lane_pos`` is none.

    Candidates are grouped per (follower path p, start of the shared stretch), a *combo*
    (:class:`Shared`); the closest vehicle ahead on a combo whose stretch the
    follower has reached is its leader (the earlier combo, then the lower index on ties).
    Compiled: :func:`_leaders`.
    """
    return _leaders(table.lanes, table.shared, np.asarray(path, np.int64),
                    np.asarray(lane, np.int64), np.asarray(lane_pos, float),
                    np.asarray(x, float), np.asarray(followers, np.int64))


class CPRows(NamedTuple):
    """One row per (vehicle, CP on its path) for the vehicles given (flattened)."""

    veh: np.ndarray     # position of the vehicle in the step arrays
    slot: np.ndarray    # CP slot on the vehicle's path
    cp: np.ndarray      # global CP code
    L: np.ndarray       # CP distance on the vehicle's path (L_{i,k})
    d: np.ndarray       # distance still to go to the CP (L_{i,k} - x_i; < 0 once passed)
    branch: np.ndarray  # lane code the vehicle's path is on at the CP


class Margins(NamedTuple):
    """One step's safety margins (:func:`step_margins`)."""

    b_re: np.ndarray    # per follower: rear-end margin (m), NaN without a leader
    rows: CPRows        # the (vehicle, CP) rows of the located vehicles
    b_lat: np.ndarray   # per row: lateral margin against its conflict predecessor, NaN
    leader: np.ndarray  # per follower: its rear-end leader's step position, -1 none


class Fleet(NamedTuple):
    """The step's vehicles on their paths (arrays aligned by position in the step)."""

    path: np.ndarray      # path code
    lane: np.ndarray      # lane code
    lane_pos: np.ndarray  # position on the lane (m); NaN: on none of the CZ's lanes
    x: np.ndarray         # distance from the path's CZ entry (m); NaN: on no path
    v: np.ndarray         # speed (m/s)


def cp_rows(table: PathTable, path: np.ndarray, x: np.ndarray, vehicles: np.ndarray) -> CPRows:
    """Expand vehicles into (vehicle, CP) rows, in vehicle then slot order (compiled)."""
    return _cp_rows(table.cps, np.asarray(path, np.int64), np.asarray(x, float),
                    np.asarray(vehicles, np.int64))


def conflict_predecessors(rows: CPRows, key: np.ndarray) -> np.ndarray:
    """For each row, the row of its conflict predecessor at the same CP, or -1.

    The predecessor is the nearest row before it in ``key`` order (smaller key) at the same
    CP that comes from another branch (vehicles on the same branch are in a rear-end
    relation instead). ``key`` = distance to go to the CP gives the vehicle physically
    closest ahead of it towards the CP (the order-free measure both arms are recorded
    with); ``key`` = CZ entry time gives the FIFO predecessor the coordinator uses.
    """
    return order_predecessors(rows.cp, rows.branch, np.asarray(key, dtype=float))


def margins(table: PathTable, path: np.ndarray, lane: np.ndarray, lane_pos: np.ndarray,
            x: np.ndarray, v: np.ndarray, followers: np.ndarray, located: np.ndarray,
            phi: float, delta: float, scale_delta: bool, first_x: np.ndarray | None = None):
    """The safety margins of one step, both arms alike (compiled: :func:`step_margins`).

    Rear-end, per follower: ``b_re = (x_ip - x_i) - phi*v_i - delta`` with its leader
    (:func:`rear_end_leaders`; NaN without one). Lateral, per (vehicle, CP) row of the
    ``located`` vehicles (:func:`cp_rows`): ``b_lat,k = d_i - d_j - phi*(x_i/L_ik)*v_i -
    delta'`` against ``j``, the vehicle from another branch physically closest ahead of it
    towards the CP (:func:`conflict_predecessors` by distance to go; NaN without one), with
    ``delta' = delta*x_i/L_ik`` when ``scale_delta`` (design brief sect. 9), else ``delta``.
    ``first_x`` per vehicle (default: each seen from the path's start): where it was
    first seen on its pass; at a CP it appeared past it has no row in the order (its key and
    ``b_lat`` NaN: it never crossed that CP). Returns ``(b_re, rows, b_lat)``.
    """
    first = (np.full(len(x), -np.inf) if first_x is None
             else np.asarray(first_x, float))
    fleet = Fleet(np.asarray(path, np.int64), np.asarray(lane, np.int64),
                  np.asarray(lane_pos, float), np.asarray(x, float), np.asarray(v, float))
    b_re, rows, b_lat, _ = step_margins(table.lanes, table.shared, table.cps, fleet,
                                        np.asarray(followers, np.int64),
                                        np.asarray(located, np.int64), first, float(phi),
                                        float(delta), bool(scale_delta))
    return b_re, rows, b_lat


# --- compiled loops --------------------------------------------------------------------------

_INF = math.inf


#: The combo rank :func:`_leaders` gives a candidate off its own path's lanes: after every
#: combo, so that one of them at the same position wins.
OFF_PATH = 1 << 62


@njit(cache=True)
def _leaders(lanes, shared, path, lane, lane_pos, x, followers):
    """:func:`ocbf_traffic.sim.traffic.rear_end_leaders`.

    The vehicles are bucketed by lane and sorted by lane position once; a follower of path
    ``p`` looks along ``p``'s lanes (``lanes.order``) for the nearest vehicle strictly ahead
    (1 µm slack) on a stretch it has reached (combo start ``<= x``). On equal positions the
    earlier stretch, then the lower vehicle index wins, as in the reference loop. A vehicle
    that has just left a shared stretch at a split (``shared.div_*``: start, split on p,
    split on its own path q) is a candidate too while its front is at most
    ``div_clear[p, q, k]`` past
    the split, at ``x_q + (split_p - split_q)``; it is taken only if strictly nearer
    (lowest index on ties among such).
    """
    offsets, path_lanes, lane_x = lanes.offsets, lanes.order, lanes.order_x
    combo_id, combo_start = shared.combo_id, shared.combo_start
    n, nv, n_l = followers.shape[0], path.shape[0], offsets.shape[1]
    leader = np.full(n, -1, dtype=np.int64)
    gap = np.full(n, np.nan)
    start, order = _lane_buckets(lane, lane_pos, n_l)
    n_paths, n_k = shared.div_start.shape[0], shared.div_start.shape[2]
    d_seen = np.zeros(n_paths, dtype=np.bool_)
    d_count = np.zeros(n_paths, dtype=np.int64)
    d_on = np.empty((n_paths, nv * n_k))
    d_g = np.empty((n_paths, nv * n_k))
    d_j = np.empty((n_paths, nv * n_k), dtype=np.int64)
    for r in range(n):
        f = followers[r]
        p, xf = path[f], x[f]
        if not math.isfinite(lane_pos[f]) or not math.isfinite(offsets[p, lane[f]]):
            continue  # off its path's lanes: no rear-end leader
        if not d_seen[p]:
            d_seen[p] = True
            _past_splits(shared, offsets, p, path, lane, x, d_count, d_on, d_g, d_j)
        thr = xf + 1e-6
        best_on, bc, bj = 0.0, -1, -1
        for li in range(path_lanes.shape[1]):
            ln = path_lanes[p, li]
            if ln < 0:
                break
            off = lane_x[p, li]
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
                if c < 0:  # off its own path, on p's lane: ahead on it (strictly nearer)
                    if math.isfinite(on) and (bj < 0 or on < best_on):
                        best_on, bc, bj = on, OFF_PATH, j
                    continue
                if not combo_start[c] <= xf or not math.isfinite(on):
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
def _lane_buckets(lane, lane_pos, n_l):
    """The vehicles bucketed by lane code and sorted by lane position in each: bucket ``ln``
    is ``order[start[ln]:start[ln + 1]]``. Vehicles without a finite lane position (off
    their path: x is NaN) are in none; leaving them out also keeps each bucket sorted for
    the binary search."""
    nv = lane.shape[0]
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
    return start, order


@njit(cache=True)
def _past_splits(shared, offsets, p, path, lane, x, d_count, d_on, d_g, d_j):
    """The vehicles just past a split of a stretch they shared with path ``p``, off p's
    lanes: per candidate (row ``p`` of ``d_*``, ``d_count[p]`` of them) where it is seen on
    p (``d_on``: as if the branches were straight), the stretch's start on p (``d_g``), and
    its step position (``d_j``)."""
    div_start, div_end_p, div_end_q = shared.div_start, shared.div_end_p, shared.div_end_q
    clear = shared.div_clear
    n_paths, n_k = div_start.shape[0], div_start.shape[2]
    splits = False
    for q in range(n_paths):
        for k in range(n_k):
            splits = splits or math.isfinite(div_end_q[p, q, k])
    for j in range(path.shape[0] if splits else 0):
        q = path[j]
        if q == p or not math.isfinite(x[j]) or math.isfinite(offsets[p, lane[j]]):
            continue
        for k in range(n_k):
            e_q = div_end_q[p, q, k]
            if e_q < x[j] and x[j] <= e_q + clear[p, q, k]:
                c = d_count[p]
                d_on[p, c] = x[j] + (div_end_p[p, q, k] - e_q)
                d_g[p, c] = div_start[p, q, k]
                d_j[p, c] = j
                d_count[p] = c + 1


@njit(cache=True)
def order_predecessors(cp, branch, key):
    """:func:`ocbf_traffic.sim.traffic.conflict_predecessors`: rows ordered by (CP, key, row)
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
def _cp_rows(cps, path, x, vehicles):
    """:func:`ocbf_traffic.sim.traffic.cp_rows`: one row per (vehicle, CP slot of its path), in
    vehicle then slot order (a :class:`CPRows`)."""
    cp_count, cp_index, cp_dist, cp_branch = cps.count, cps.index, cps.dist, cps.branch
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
    return CPRows(veh, slot, cp, L, d, branch)


@njit(cache=True)
def step_margins(lanes, shared, cps, fleet, followers, located, first_x, phi, delta,
                 scale_delta):
    """:func:`margins` as :class:`Margins`, the margin
    formulas evaluated in the order of their numpy formulation (``tests/oracles.py``);
    ``leader``: per follower, the position of its rear-end leader (-1: none).

    ``first_x`` per vehicle: where it was first seen on its pass. A vehicle crossed only
    the CPs it was seen before: at one it appeared past (SUMO inserted it on an exit, it
    came onto the path there) it is nobody's predecessor and has no margin (its row's key
    and ``b_lat`` NaN)."""
    path, x, v = fleet.path, fleet.x, fleet.v
    leader, gap = _leaders(lanes, shared, path, fleet.lane, fleet.lane_pos, x, followers)
    b_re = np.empty(followers.shape[0])
    for k in range(followers.shape[0]):
        b_re[k] = gap[k] - phi * v[followers[k]] - delta
    rows = _cp_rows(cps, path, x, located)
    veh, cp, L, d, branch = rows.veh, rows.cp, rows.L, rows.d, rows.branch
    key = d.copy()
    for r in range(d.shape[0]):
        if not first_x[veh[r]] < L[r]:
            key[r] = np.nan
    pred = order_predecessors(cp, branch, key)
    b_lat = np.empty(d.shape[0])
    for r in range(d.shape[0]):
        frac = x[veh[r]] / L[r]
        d_j = d[pred[r]] if pred[r] >= 0 else np.nan
        dl = delta * frac if scale_delta else delta
        b_lat[r] = d[r] - d_j - phi * frac * v[veh[r]] - dl if key[r] == key[r] else np.nan
    return Margins(b_re, rows, b_lat, leader)


def empty_tables() -> tuple[Lanes, Shared, ConflictPoints, Junctions]:
    """One-path tables of the step loop's types (for warming the kernels up)."""
    f, i = np.zeros(1), np.zeros(1, dtype=np.int64)
    f2, i2, nan3 = f.reshape(1, 1), i.reshape(1, 1), np.full((1, 1, 1), np.nan)
    return (Lanes(f2, f2, i2, f2, f, f),
            Shared(np.zeros((1, 1, 1), dtype=np.int64), np.array([0.0, _INF]), nan3, nan3,
                   nan3, nan3),
            ConflictPoints(np.ones(1, dtype=np.int64), i2, f2, i2, f, f, i),
            Junctions(f2, f2, i2, np.zeros((1, 1, 1), dtype=np.bool_),
                      np.zeros((1, 1, 1), dtype=np.int8), np.full((1, 1), np.nan)))


def warm_up() -> None:
    """Load (or compile) this module's kernels with the step loop's argument types."""
    f, i = np.zeros(1), np.zeros(1, dtype=np.int64)
    lanes, shared, cps, _ = empty_tables()
    _leaders(lanes, shared, i, i, f, f, i)
    order_predecessors(i, i, f)
    _cp_rows(cps, i, f, i)
    _locate_vehicles(i, i, i, f, f.reshape(1, 1))
    _locate(i, i, f, f.reshape(1, 1))  # a route file's vehicles (RouteMatcher)


def _continues(lanes: tuple[str, ...], here: str, ahead: tuple[str, ...]) -> bool:
    """Whether a path's normal ``lanes`` go on after ``here`` as ``ahead`` does (as far as
    both go); False off the path's normal lanes or without a continuation."""
    if here not in lanes:
        return False
    rest = lanes[lanes.index(here) + 1:]
    n = min(len(rest), len(ahead))
    return n > 0 and rest[:n] == ahead[:n]


class RouteMatcher:
    """The path of each vehicle of a route file, found from its route and lane.

    A vehicle is on no path (``x`` NaN, driven by SUMO) until it is on a lane of the CZ's
    paths. There its path is the one through its lane whose remaining edges are the rest of
    its route (the furthest along where several are; the one it is on while it still fits),
    and, for a CAV, whose exit lane leads on to the route's next edge where that lane ends
    in the CZ (:attr:`Geometry.onward_edges`). Upstream of the CZ entry this is re-evaluated every
    step, as SUMO may change its lane. A vehicle that reaches the CZ entry on a lane none of
    whose paths continue its route (a lane mismatch) takes the path of its lane that follows
    its route longest (then the first by name) and is counted; the OCBF arm re-routes it
    along that path (it cannot change lanes under control), the SUMO arm lets SUMO's lane
    changing handle it. A vehicle crosses each zone of the CZ under OCBF once: one whose
    route brings it back into the zone it left (off the CZ's lanes in between, or on from
    its path's exit lane onto a path of the zone that begins there) is located on its new
    path (the CAVs see it) but driven by SUMO, and counted (``reentries``,
    :meth:`passes_back`); one that comes into another zone (off the CZ's lanes in between,
    or past its path's CZ exit onto the next zone's entry) starts a new pass there, under
    OCBF, whose per-pass figures start anew (:meth:`closed_passes`).

    Where a lane has several connections into the same edge and more than one path fits
    (a turn into either lane of a two-lane edge), SUMO picks the connection: the path is
    the one through the lanes SUMO means to take (``lanes_ahead``, its best lanes), asked
    every step until the vehicle is past the split.
    """

    def __init__(self, geom: Geometry, table: PathTable, routes: list[tuple[str, ...]],
                 is_cav: np.ndarray | None = None):
        """``is_cav`` per vehicle (default none): a CAV keeps its path once it has entered
        the CZ on its lanes (under OCBF it changes no lanes); SUMO's drivers get the path of
        the lane they change to."""
        self.table = table
        self.is_cav = (np.zeros(len(routes), dtype=bool) if is_cav is None
                       else np.asarray(is_cav, dtype=bool))
        unique: dict[tuple[str, ...], int] = {}
        self.route_idx = np.array([unique.setdefault(tuple(r), len(unique)) for r in routes],
                                  dtype=np.int64)
        self.routes = list(unique)
        self._route_code = unique
        # routes through an edge twice (they loop back): SUMO's place on them is asked
        self.loops = np.array([len(set(r)) < len(r) for r in self.routes], dtype=bool)
        n = len(routes)
        self.assigned = np.zeros(n, dtype=bool)
        self.mismatch = np.zeros(n, dtype=bool)
        self.ambiguous = np.zeros(n, dtype=bool)  # SUMO still has a lane choice to make
        self.entered = np.zeros(n, dtype=bool)    # seen at x >= 0 on its path
        self.settled = np.zeros(n, dtype=bool)    # a CAV seen at x >= 0 on its path's lanes
        self.switches = np.zeros(n, dtype=np.int64)  # path changes after that
        self.left = np.zeros(n, dtype=bool)       # off the CZ's lanes since it entered
        self.reentries = np.zeros(n, dtype=np.int64)  # back on them (its route loops)
        # per path code its zone's code; with several zones a vehicle past its path's CZ
        # exit has left the zone (the next zone may begin on the same lane)
        self.zone_code = np.unique(np.array(table.zone or ("",) * len(table.names),
                                            dtype=object), return_inverse=True)[1]
        self.multi = len(set(table.zone)) > 1
        self._closed: list[tuple[int, int, dict[str, Any]]] = []
        self._back: list[int] = []
        # per path code: its first and last lane's codes (a path that begins on the lane
        # another ends on continues a route that passes the zone again from there)
        self.first_lane = np.array([table.lane_code[geom.paths[n].lane_sequence[0]]
                                    for n in table.names], dtype=np.int64)
        self.last_lane = np.array([table.lane_code[geom.paths[n].lane_sequence[-1]]
                                   for n in table.names], dtype=np.int64)
        self._closed_sum = dict.fromkeys(self.PASS_COLUMNS, 0)
        self.n_lanes = len(table.lane_code)
        self.normal_lanes = [tuple(ln for ln in geom.paths[name].lane_sequence
                                   if not ln.startswith(":")) for name in table.names]
        self.lane_id = {c: ln for ln, c in table.lane_code.items()}
        # per lane code: (path code, the path's edges from that lane's edge on)
        self._on_lane: dict[int, list[tuple[int, tuple[str, ...]]]] = {}
        for name, p in geom.paths.items():
            pc = table.code[name]
            k = -1
            for ln in p.lane_sequence:
                if not ln.startswith(":"):
                    k += 1
                self._on_lane.setdefault(table.lane_code[ln], []).append(
                    (pc, p.route_edges[max(k, 0):]))
        self._cache: dict[tuple[int, int, int, bool], list[tuple[int, int, bool]]] = {}
        # per path code: the edges its exit lane leads on to where that lane ends in the CZ
        self._onward = [geom.onward_edges.get(geom.paths[n].exit_lane) for n in table.names]

    #: The per-pass figures of a vehicle (:meth:`closed_passes`).
    PASS_COLUMNS = ("entry_lane_mismatch", "path_switches", "reentries")

    def pass_columns(self) -> dict[str, np.ndarray]:
        """Per vehicle, the figures of its current pass (:data:`PASS_COLUMNS`)."""
        return {"entry_lane_mismatch": self.mismatch, "path_switches": self.switches,
                "reentries": self.reentries}

    def _close_pass(self, q: int, path: int) -> None:
        """Vehicle ``q`` leaves the pass it made on ``path`` for one in another zone: its
        figures are kept for :meth:`closed_passes`, and start anew."""
        values = {k: v[q].item() for k, v in self.pass_columns().items()}
        self._closed.append((q, path, values))
        for k, v in values.items():
            self._closed_sum[k] += v
        self.left[q] = self.entered[q] = self.settled[q] = self.mismatch[q] = False
        self.switches[q] = self.reentries[q] = 0

    def totals(self) -> dict[str, int]:
        """:data:`PASS_COLUMNS` summed over every pass of every vehicle."""
        return {k: int(v.sum()) + self._closed_sum[k] for k, v in self.pass_columns().items()}

    def closed_passes(self) -> list[tuple[int, int, dict[str, Any]]]:
        """The passes closed since the last call: (vehicle, the path of the pass, its
        :data:`PASS_COLUMNS`), in the order they closed."""
        out, self._closed = self._closed, []
        return out

    def passes_back(self) -> list[int]:
        """The vehicles (demand indices) that came back into the zone they left, since the
        last call: SUMO drives them this pass (the coordinator orders them as it will, the
        recorder keeps their figures apart)."""
        out, self._back = self._back, []
        return out

    def reroute(self, q: int, route: Sequence[str]) -> None:
        """Vehicle ``q`` goes by ``route`` from now on (the OCBF arm re-routed it along its
        path): it is matched on that route later, not on the one it had."""
        r = tuple(route)
        if r not in self._route_code:
            self._route_code[r] = len(self.routes)
            self.routes.append(r)
            self.loops = np.append(self.loops, len(set(r)) < len(r))
        self.route_idx[q] = self._route_code[r]

    def _candidates(self, r: int, ln: int, at: int = 0, lanes_kept: bool = False
                    ) -> list[tuple[int, int, bool]]:
        """(path, route edges it follows, whether it fits: follows all of them and, for a
        vehicle that keeps its lane (``lanes_kept``: a CAV under OCBF), leads on to the
        route's next) for route ``r`` on lane code ``ln``, the vehicle at edge ``at`` of its
        route or later."""
        key = (r, ln, at, lanes_kept)
        got = self._cache.get(key)
        if got is None:
            route = self.routes[r]
            got = []
            for pc, rest in self._on_lane.get(ln, ()):
                score, full = 0, False
                if rest and rest[0] in route[at:]:
                    j = route.index(rest[0], at)
                    while (score < len(rest) and j + score < len(route)
                           and route[j + score] == rest[score]):
                        score += 1
                    onward = self._onward[pc] if lanes_kept else None
                    # a path whose exit lane ends in the CZ fits a CAV's route only if that
                    # goes on from that lane: it changes no lanes before the lane ends
                    # (SUMO's drivers change lanes where they need to)
                    full = score == len(rest) and (onward is None or j + score >= len(route)
                                                   or route[j + score] in onward)
                got.append((pc, score, full))
            self._cache[key] = got
        return got

    def update(self, veh: np.ndarray, lane: np.ndarray, lane_pos: np.ndarray,
               veh_path: np.ndarray, lanes_ahead: Callable[[int], tuple[str, ...]],
               route_index: Callable[[int], int] | None = None,
               ) -> tuple[np.ndarray, list[int]]:
        """Assign paths (``veh_path`` in place) for this step; returns ``x`` along each
        vehicle's path (NaN where none) and the positions of the vehicles found on a lane
        mismatch at their CZ entry this step. ``lanes_ahead(i)``: the normal lanes SUMO
        means the vehicle at position ``i`` to take after its current lane;
        ``route_index(i)``: the index of its edge in its route (the one before, on an
        internal lane), asked where the route passes an edge twice: the path follows the
        rest of the route from there, not from the edge's first visit."""
        tb = self.table
        path = veh_path[veh]
        x = tb.locate(path, lane, lane_pos)
        x[~self.assigned[veh]] = np.nan
        self.entered[veh[x >= 0]] = True  # (NaN compares False)
        off = lane >= self.n_lanes
        if self.multi:  # (NaN compares False)
            off |= x > tb.lanes.exit_m[path]
        self.left[veh[off & self.entered[veh]]] = True
        # Also an HDV off its path's own lanes (located on a sibling lane): SUMO's lane
        # changing moved it, its path (and so its CPs) is the new lane's. So is a CAV's
        # until it has entered the CZ on its path: SUMO drives it up to there, and its
        # path is the lane it is on (the one whose leaders it must see).
        own = np.isfinite(tb.lanes.offsets[path, np.minimum(lane, self.n_lanes)])
        # (a CAV under OCBF: its first pass; SUMO drives the later ones, lane changes too)
        cav = self.is_cav[veh] & (self.reentries[veh] == 0)
        self.settled[veh[cav & own & (x >= 0)]] = True  # NaN x compares False
        own |= cav & self.settled[veh]
        # Matched (again): not yet on a path, upstream, off its path's lanes, with a lane
        # choice left, or back on the CZ's lanes after it left them (the path it has is its
        # last pass's, whose turn may not be this pass's)
        need = np.flatnonzero((lane < self.n_lanes)
                              & (~self.assigned[veh] | ~np.isfinite(x) | (x < 0)
                                 | self.ambiguous[veh] | ~own | self.left[veh]))
        mismatched = []
        for i in need.tolist():
            q, ln = int(veh[i]), int(lane[i])
            r = int(self.route_idx[q])
            at = route_index(i) if route_index is not None and self.loops[r] else 0
            cands = self._candidates(r, ln, max(at, 0),
                                     bool(self.is_cav[q] and self.reentries[q] == 0))
            if not cands:
                continue
            if self.multi and self.left[q]:  # not the paths it is past the exit of
                cands = [c for c in cands
                         if tb.lanes.offsets[c[0], ln] + lane_pos[i] <= tb.lanes.exit_m[c[0]]]
                if not cands:
                    continue
            xs = [tb.lanes.offsets[pc, ln] + lane_pos[i] for pc, _, _ in cands]
            fit = [c for c, (pc, _, full) in enumerate(cands) if full]
            self.ambiguous[q] = len(fit) > 1
            if len(fit) > 1:  # SUMO picks the connection: follow its lanes
                ahead = lanes_ahead(i)
                here = self.lane_id[ln]
                agree = [c for c in fit if _continues(self.normal_lanes[cands[c][0]], here,
                                                      ahead)]
                fit = agree or fit
            if fit:
                cur = [c for c in fit if cands[c][0] == veh_path[q] and self.assigned[q]]
                best = cur[0] if cur else max(fit, key=lambda c: (xs[c], -cands[c][0]))
            elif max(xs) >= -0.01:  # entering the CZ on a lane that leaves its route
                best = max(range(len(cands)), key=lambda c: (cands[c][1], -cands[c][0]))
                if not self.mismatch[q]:
                    self.mismatch[q] = True
                    mismatched.append(i)
            else:
                continue
            if (self.entered[q] and self.assigned[q] and veh_path[q] != cands[best][0]
                    and self.first_lane[cands[best][0]] == self.last_lane[veh_path[q]]):
                # onto a path that begins on the lane its path ended on: its route passes
                # the zone again from there, so it has left (its pass ended at that exit)
                self.left[q] = True
            if self.left[q] and self.zone_code[cands[best][0]] != self.zone_code[veh_path[q]]:
                self._close_pass(q, int(veh_path[q]))  # into another zone: a new pass
            elif self.left[q]:  # back in the zone: SUMO drives it this time (counted)
                self.left[q] = False
                self.reentries[q] += 1
                self.settled[q] = False  # and its lane changes move it to other paths
                self._back.append(q)
            elif self.assigned[q] and self.entered[q] and veh_path[q] != cands[best][0]:
                self.switches[q] += 1  # SUMO took another connection than foreseen
            veh_path[q] = cands[best][0]
            self.assigned[q] = True
            x[i] = xs[best]
            if x[i] >= 0.0:
                self.entered[q] = True
        return x, mismatched
