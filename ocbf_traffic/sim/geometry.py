"""Control-zone geometry of a network: paths, lane offsets and conflict points.

This is the one module that reads a SUMO net (``sumolib.net.readNet(..., withInternal=True)``).
Everything downstream (coordinator, demand, recorder) works with the path coordinate ``x``:
the distance driven along a path since the CZ entry, in SUMO lane-position units.

Conventions
-----------
- Lengths are SUMO's ``lane.getLength()`` (the unit of ``vehicle.getLanePosition``), so
  ``x = lane_offsets[lane] + lanePosition`` is continuous along a path. A lane's length can
  differ slightly from its shape length (netconvert rounds it and may scale it); positions
  measured on a shape (crossing points) are converted with ``length / shape length``.
- Paths: every lane-level route from a CZ entry edge through the junction(s) to an exit
  edge, U-turns excluded. Internal lanes split by an internal junction ("via" lanes, e.g.
  the second half of a left turn) are followed.
- Merge CP ``merge:<lane>``: a normal or internal lane entered by paths from at least two
  different predecessor lanes; it sits at that lane's start. Paths already sharing a lane
  before it are in rear-end relation and get no CP with each other there, but the CP is
  still theirs (each of them merges with the paths from the other predecessor).
- Crossing CP ``cross:<laneA>|<laneB>`` (lane ids sorted, ``#k`` appended for a second
  crossing of the same pair): where the centre lines of two internal lanes of different
  paths cross. Lanes that start from the same lane (diverging) or lead into the same lane
  (merging, covered by the merge CP) are not tested.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ocbf_traffic.errors import UserError
from ocbf_traffic.paths import NETWORKS_DIR

#: CZ entry edges and exit edges per network; paths go from every entry to every exit
#: except the excluded U-turn pairs.
NETWORK_EDGES: Mapping[str, tuple[tuple[str, ...], tuple[str, ...]]] = MappingProxyType({
    "merging": (("main", "ramp"), ("out",)),
    "roundabout": (("Nin", "Ein", "Sin", "Win"), ("Nout", "Eout", "Sout", "Wout")),
    "intersection": (("Nin", "Ein", "Sin", "Win"), ("Nout", "Eout", "Sout", "Wout")),
})


def _is_u_turn(entry_edge: str, exit_edge: str) -> bool:
    # arms are named <arm>in / <arm>out
    return entry_edge.endswith("in") and exit_edge == entry_edge[:-2] + "out"


@dataclass(frozen=True)
class ConflictPoint:
    """A merging or crossing point on one path, at ``distance_m`` from its CZ entry."""

    cp_id: str
    kind: str  # "merge" or "cross"
    distance_m: float
    lane: str = ""  # the lane of this path on which the CP lies (merge: the joined lane)
    lane_pos_m: float = 0.0  # lane position of the CP on ``lane``


@dataclass(frozen=True)
class PathGeometry:
    """One path through the CZ; all distances from its CZ entry along the path."""

    name: str
    entry_edge: str
    entry_lane: str
    exit_edge: str
    route_edges: tuple[str, ...]
    entry_pos_m: float
    lane_offsets: Mapping[str, float]
    lane_sequence: tuple[str, ...]
    conflict_points: tuple[ConflictPoint, ...]
    junction_entry_m: float
    exit_distance_m: float
    speed_limits: tuple[tuple[float, float, float], ...]
    exit_lane: str = ""

    def locate(self, lane_id: str, lane_pos: float) -> float:
        """Path coordinate x of a vehicle at ``lane_pos`` on ``lane_id`` (KeyError if off-path)."""
        try:
            return self.lane_offsets[lane_id] + lane_pos
        except KeyError:
            raise KeyError(
                f"lane {lane_id!r} is not on path {self.name!r} "
                f"(its lanes: {', '.join(self.lane_sequence)})"
            ) from None

    def speed_limit_at(self, x: float) -> float:
        """SUMO's speed limit at path coordinate x (clamped to the CZ)."""
        for _start, end, speed in self.speed_limits:
            if x < end:
                return speed
        return self.speed_limits[-1][2]


@dataclass(frozen=True)
class Geometry:
    """The CZ geometry of one network for a given CZ length."""

    network: str
    net_file: pathlib.Path
    paths: Mapping[str, PathGeometry]
    conflict_partners: Mapping[str, tuple[tuple[str, float], ...]]
    cz_length_m: float = 0.0
    exit_length_m: float = 0.0
    _offset_index: Mapping[tuple[str, str], float] = field(
        default_factory=dict, repr=False, compare=False
    )

    def locate(self, path: str, lane_id: str, lane_pos: float) -> float:
        """Path coordinate x of a vehicle on ``path`` at ``lane_pos`` on ``lane_id``.

        Raises KeyError naming the path and lane when the lane is not on the path.
        """
        try:
            pg = self.paths[path]
        except KeyError:
            raise KeyError(
                f"unknown path {path!r} on network {self.network!r}; "
                f"paths: {', '.join(self.paths)}"
            ) from None
        return pg.locate(lane_id, lane_pos)

    def locate_many(
        self, paths: Sequence[str], lanes: Sequence[str], lane_pos: Sequence[float] | np.ndarray
    ) -> np.ndarray:
        """Vectorised :meth:`locate`; NaN where the lane is not on the path (no exception)."""
        index = self._offset_index
        offsets = np.fromiter(
            (index.get((p, ln), math.nan) for p, ln in zip(paths, lanes, strict=True)),
            dtype=float,
            count=len(paths),
        )
        return offsets + np.asarray(lane_pos, dtype=float)

    def path_for(self, entry_edge: str, exit_edge: str) -> PathGeometry:
        """The path from ``entry_edge`` to ``exit_edge`` (KeyError if none)."""
        return self.paths[f"{entry_edge}_{exit_edge}"]


# --------------------------------------------------------------------------- internals


@dataclass
class _RawPath:
    entry_edge: str
    exit_edge: str
    lanes: list[str]  # entry lane, internal/normal lanes ..., first lane of the exit edge


def _enumerate_paths(net, entry_edges: Sequence[str], exit_edges: Sequence[str]) -> list[_RawPath]:
    """Depth-first over lane connections (following via chains) from each entry lane."""
    exits = set(exit_edges)
    found: list[_RawPath] = []

    def successors(lane) -> list[list[str]]:
        """For each outgoing connection: the via lanes then the destination lane."""
        out = []
        for conn in lane.getOutgoing():
            chain = []
            via = conn.getViaLaneID()
            while via:
                chain.append(via)
                nxt = [c for c in net.getLane(via).getOutgoing()]
                via = nxt[0].getViaLaneID() if nxt else ""
            chain.append(conn.getToLane().getID())
            out.append(chain)
        return out

    def walk(entry_edge: str, lanes: list[str]) -> None:
        last = net.getLane(lanes[-1])
        for chain in successors(last):
            dest = chain[-1]
            if dest in lanes:  # ring closed: a full loop is not a path
                continue
            new = lanes + chain
            dest_edge = net.getLane(dest).getEdge().getID()
            if dest_edge in exits:
                if not _is_u_turn(entry_edge, dest_edge):
                    found.append(_RawPath(entry_edge, dest_edge, new))
                continue
            walk(entry_edge, new)

    for entry in entry_edges:
        for lane in net.getEdge(entry).getLanes():
            walk(entry, [lane.getID()])
    return found


def _segment_intersections(
    a: Sequence[tuple[float, float]], b: Sequence[tuple[float, float]]
) -> list[tuple[float, float]]:
    """All proper crossings of polylines a and b as (shape distance on a, on b)."""
    out: list[tuple[float, float]] = []
    sa = 0.0
    for i in range(len(a) - 1):
        (x1, y1), (x2, y2) = a[i], a[i + 1]
        da = math.hypot(x2 - x1, y2 - y1)
        sb = 0.0
        for j in range(len(b) - 1):
            (x3, y3), (x4, y4) = b[j], b[j + 1]
            db = math.hypot(x4 - x3, y4 - y3)
            den = (x2 - x1) * (y4 - y3) - (y2 - y1) * (x4 - x3)
            if abs(den) > 1e-12:
                t = ((x3 - x1) * (y4 - y3) - (y3 - y1) * (x4 - x3)) / den
                u = ((x3 - x1) * (y2 - y1) - (y3 - y1) * (x2 - x1)) / den
                if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                    cand = (sa + t * da, sb + u * db)
                    # a crossing exactly at a shared vertex shows up twice
                    if not any(abs(cand[0] - o[0]) < 1e-6 and abs(cand[1] - o[1]) < 1e-6
                               for o in out):
                        out.append(cand)
            sb += db
        sa += da
    return out


def _shape_length(shape: Sequence[tuple[float, float]]) -> float:
    return sum(math.dist(shape[k], shape[k + 1]) for k in range(len(shape) - 1))


def default_net_file(network: str) -> pathlib.Path:
    """The committed net of a named network."""
    return NETWORKS_DIR / network / f"{network}.net.xml"


def load_geometry(
    network: str,
    cz_length_m: float,
    exit_length_m: float = 0.0,
    net_file: pathlib.Path | None = None,
) -> Geometry:
    """Read ``network``'s net and compute its paths and conflict points for CZ length L.

    ``cz_length_m`` (L) is measured upstream from the stop line on every approach lane;
    ``exit_length_m`` is how far into the exit edge the CZ ends. Raises :class:`UserError`
    for an unknown network, a missing net file, or an L / exit length that does not fit.
    """
    import sumolib

    if network not in NETWORK_EDGES:
        raise UserError(
            f"unknown network {network!r}; allowed: {', '.join(NETWORK_EDGES)}"
        )
    path = pathlib.Path(net_file) if net_file is not None else default_net_file(network)
    if not path.exists():
        raise UserError(
            f"net file {path} for network {network!r} does not exist; "
            "run 'ocbf-traffic build-networks'"
        )
    net = sumolib.net.readNet(str(path), withInternal=True)
    entry_edges, exit_edges = NETWORK_EDGES[network]
    lengths: dict[str, float] = {}
    speeds: dict[str, float] = {}
    shapes: dict[str, list[tuple[float, float]]] = {}

    def lane_info(lane_id: str) -> None:
        if lane_id not in lengths:
            ln = net.getLane(lane_id)
            lengths[lane_id] = float(ln.getLength())
            speeds[lane_id] = float(ln.getSpeed())
            shapes[lane_id] = [(float(x), float(y)) for x, y, *_ in ln.getShape()]

    raw = _enumerate_paths(net, entry_edges, exit_edges)
    for rp in raw:
        for lane_id in rp.lanes:
            lane_info(lane_id)

    if not math.isfinite(cz_length_m) or cz_length_m <= 0:
        raise UserError(f"cz_length_m = {cz_length_m!r} must be a positive number of metres")
    max_l = min(lengths[rp.lanes[0]] for rp in raw)
    if cz_length_m > max_l + 1e-9:
        raise UserError(
            f"cz_length_m = {cz_length_m:g} m is longer than the approach lanes of network "
            f"{network!r}; allowed maximum: {max_l:.2f} m"
        )
    max_exit = min(lengths[rp.lanes[-1]] for rp in raw)
    if not math.isfinite(exit_length_m) or not 0 <= exit_length_m <= max_exit + 1e-9:
        raise UserError(
            f"exit_length_m = {exit_length_m!r} m must lie in [0, {max_exit:.2f}] "
            f"(the shortest exit lane of network {network!r})"
        )

    names = [f"{rp.entry_edge}_{rp.exit_edge}" for rp in raw]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:  # the networks are built so that every movement has one lane sequence
        raise UserError(f"network {network!r} ({path}) has several lane routes for {dupes}")

    # offsets: x of each lane's start on each path
    offsets: dict[str, dict[str, float]] = {}
    for name, rp in zip(names, raw, strict=True):
        entry_pos = lengths[rp.lanes[0]] - cz_length_m
        acc = 0.0 - entry_pos  # (not -entry_pos: avoids -0.0)
        off: dict[str, float] = {}
        for lane_id in rp.lanes:
            off[lane_id] = acc
            acc += lengths[lane_id]
        offsets[name] = off

    cps: dict[str, list[ConflictPoint]] = {n: [] for n in names}
    partners: dict[str, list[tuple[str, float]]] = {}

    def add_cp(cp_id: str, kind: str, pname: str, lane: str, lane_pos: float) -> None:
        dist = offsets[pname][lane] + lane_pos
        cps[pname].append(ConflictPoint(cp_id, kind, dist, lane, lane_pos))
        partners.setdefault(cp_id, []).append((pname, dist))

    # merges: lanes entered from >= 2 different predecessor lanes
    preds: dict[str, dict[str, str]] = {}  # lane -> path -> predecessor lane
    for name, rp in zip(names, raw, strict=True):
        for k in range(1, len(rp.lanes)):
            preds.setdefault(rp.lanes[k], {})[name] = rp.lanes[k - 1]
    for lane_id, by_path in preds.items():
        if len(set(by_path.values())) >= 2:
            for pname in by_path:
                add_cp(f"merge:{lane_id}", "merge", pname, lane_id, 0.0)

    # crossings between internal lanes of different paths
    internal_pairs: dict[tuple[str, str], None] = {}
    lane_paths: dict[str, list[int]] = {}
    for idx, rp in enumerate(raw):
        for lane_id in rp.lanes:
            lane_paths.setdefault(lane_id, []).append(idx)
    neighbours: dict[str, tuple[set[str], set[str]]] = {}  # lane -> (preds, succs)
    for rp in raw:
        for k, lane_id in enumerate(rp.lanes):
            p, s = neighbours.setdefault(lane_id, (set(), set()))
            if k > 0:
                p.add(rp.lanes[k - 1])
            if k + 1 < len(rp.lanes):
                s.add(rp.lanes[k + 1])
    internal = sorted(lid for lid in lane_paths if lid.startswith(":"))
    for i, la in enumerate(internal):
        for lb in internal[i + 1:]:
            pa, sa = neighbours[la]
            pb, sb = neighbours[lb]
            if pa & pb or sa & sb:  # diverging or merging lanes only touch at an end
                continue
            if set(lane_paths[la]) & set(lane_paths[lb]):  # consecutive lanes of one path
                continue
            internal_pairs[(la, lb)] = None
    for la, lb in internal_pairs:
        hits = _segment_intersections(shapes[la], shapes[lb])
        scale_a = lengths[la] / max(_shape_length(shapes[la]), 1e-9)
        scale_b = lengths[lb] / max(_shape_length(shapes[lb]), 1e-9)
        for k, (sa_, sb_) in enumerate(sorted(hits)):
            cp_id = f"cross:{la}|{lb}" + (f"#{k + 1}" if k else "")
            for idx in lane_paths[la]:
                add_cp(cp_id, "cross", names[idx], la, sa_ * scale_a)
            for idx in lane_paths[lb]:
                add_cp(cp_id, "cross", names[idx], lb, sb_ * scale_b)

    paths: dict[str, PathGeometry] = {}
    offset_index: dict[tuple[str, str], float] = {}
    for name, rp in zip(names, raw, strict=True):
        off = offsets[name]
        exit_lane = rp.lanes[-1]
        exit_dist = off[exit_lane] + exit_length_m
        segs: list[list[float]] = []
        for lane_id in rp.lanes:
            start = max(off[lane_id], 0.0)
            end = min(off[lane_id] + lengths[lane_id], exit_dist)
            if end <= start:
                continue
            if segs and segs[-1][2] == speeds[lane_id] and abs(segs[-1][1] - start) < 1e-9:
                segs[-1][1] = end
            else:
                segs.append([start, end, speeds[lane_id]])
        if not segs:  # exit_length 0 and the path ends at the stop line: cannot happen
            segs.append([0.0, exit_dist, speeds[rp.lanes[0]]])
        route_edges: list[str] = []
        for lane_id in rp.lanes:
            if not lane_id.startswith(":"):
                route_edges.append(net.getLane(lane_id).getEdge().getID())
        paths[name] = PathGeometry(
            name=name,
            entry_edge=rp.entry_edge,
            entry_lane=rp.lanes[0],
            exit_edge=rp.exit_edge,
            route_edges=tuple(route_edges),
            entry_pos_m=lengths[rp.lanes[0]] - cz_length_m,
            lane_offsets=MappingProxyType(dict(off)),
            lane_sequence=tuple(rp.lanes),
            conflict_points=tuple(sorted(cps[name], key=lambda c: (c.distance_m, c.cp_id))),
            junction_entry_m=float(cz_length_m),
            exit_distance_m=exit_dist,
            speed_limits=tuple((s, e, v) for s, e, v in segs),
            exit_lane=exit_lane,
        )
        for lane_id, o in off.items():
            offset_index[(name, lane_id)] = o

    ordered = dict(sorted(paths.items()))
    return Geometry(
        network=network,
        net_file=path,
        paths=MappingProxyType(ordered),
        conflict_partners=MappingProxyType(
            {cp: tuple(sorted(v)) for cp, v in sorted(partners.items())}
        ),
        cz_length_m=float(cz_length_m),
        exit_length_m=float(exit_length_m),
        _offset_index=MappingProxyType(offset_index),
    )


# --------------------------------------------------------------------------- drawing


@dataclass(frozen=True)
class LaneShapes:
    """Every vehicle lane's centre line, for drawing a run and placing vehicles on it."""

    shapes: Mapping[str, np.ndarray]   # lane id -> (k, 2) points (m)
    widths: Mapping[str, float]        # lane id -> width (m)
    scale: Mapping[str, float]         # lane id -> shape length / SUMO length
    bounds: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max of the lanes
    junctions: tuple[np.ndarray, ...] = ()     # junction outlines (k, 2)

    def place(self, lanes: Sequence[str], pos: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(x, y, heading)`` of points at SUMO lane positions ``pos`` on ``lanes`` (the
        heading in radians, counter-clockwise from +x); NaN on lanes not in the net."""
        pos = np.asarray(pos, dtype=float)
        out = np.full((3, len(pos)), np.nan)
        lanes = np.asarray(lanes, dtype=object)
        for ln in set(lanes.tolist()):
            sel = np.flatnonzero(lanes == ln)
            pts = self.shapes.get(ln)
            if pts is None:
                continue
            seg = np.diff(pts, axis=0)
            cum = np.concatenate(([0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))))
            s = np.clip(pos[sel] * self.scale[ln], 0.0, cum[-1])
            k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
            f = (s - cum[k]) / np.maximum(cum[k + 1] - cum[k], 1e-12)
            out[0, sel] = pts[k, 0] + f * seg[k, 0]
            out[1, sel] = pts[k, 1] + f * seg[k, 1]
            out[2, sel] = np.arctan2(seg[k, 1], seg[k, 0])
        return out[0], out[1], out[2]


def lane_shapes(net_file: pathlib.Path) -> LaneShapes:
    """The shapes of the lanes a passenger car may use (internal lanes included)."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True)
    shapes, widths, scale = {}, {}, {}
    for edge in net.getEdges(withInternal=True):
        for ln in edge.getLanes():
            if not ln.allows("passenger"):
                continue
            pts = np.array([(p[0], p[1]) for p in ln.getShape()], dtype=float)
            if len(pts) < 2:
                continue
            shape_len = float(np.hypot(*np.diff(pts, axis=0).T).sum())
            shapes[ln.getID()] = pts
            widths[ln.getID()] = float(ln.getWidth())
            scale[ln.getID()] = shape_len / max(float(ln.getLength()), 1e-9)
    allpts = np.concatenate(list(shapes.values()))
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    junctions = tuple(np.array([(p[0], p[1]) for p in j.getShape()], dtype=float)
                      for j in net.getNodes() if len(j.getShape()) >= 3)
    return LaneShapes(MappingProxyType(shapes), MappingProxyType(widths),
                      MappingProxyType(scale), (lo[0], lo[1], hi[0], hi[1]), junctions)
