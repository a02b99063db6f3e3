"""Control-zone geometry of any SUMO net: the CZ, its paths, lane offsets, conflict points.

This is the one module that reads a SUMO net (``sumolib.net.readNet(..., withInternal=True)``).
Everything downstream (coordinator, demand, recorder) works with the path coordinate ``x``:
the distance driven along a path since the CZ entry, in SUMO lane-position units.

The CZ (:func:`load_geometry`) is found from the net and the ids of the junctions OCBF
coordinates (``cz.junctions``), for the lanes a passenger car may use; the procedure is in
docs/your-own-network.md: approaches walked ``cz.length_m`` upstream through merges
(shortened, and said so, where the net ends or a junction lets traffic leave), exits
``cz.exit_length_m`` into the edges leaving the CZ junctions, paths from every entry to
every exit, lane routes through a CZ junction twice left out.

Conventions
-----------
- Lengths are SUMO's ``lane.getLength()`` (the unit of ``vehicle.getLanePosition``), so
  ``x = lane_offsets[lane] + lanePosition`` is continuous along a path. A lane's length can
  differ slightly from its shape length (netconvert rounds it and may scale it); positions
  measured on a shape (crossing points) are converted with ``length / shape length``.
- Internal lanes split by an internal junction ("via" lanes, e.g. the second half of a left
  turn) are followed.
- Merge CP ``merge:<lane>``: a normal or internal lane entered by paths from at least two
  different predecessor lanes; it sits at that lane's start. Paths already sharing a lane
  before it are in rear-end relation and get no CP with each other there, but the CP is
  still theirs (each of them merges with the paths from the other predecessor).
- Crossing CP ``cross:<laneA>|<laneB>`` (lane ids sorted, ``#k`` appended for a second
  crossing of the same pair): where the centre lines of two internal lanes of different
  paths cross. Lanes that start from the same lane (diverging) or lead into the same lane
  (merging, covered by the merge CP) are not tested.
- Every CP belongs to a junction: that of its internal lane, or for a merge on a normal lane
  the junction just before it.
"""

from __future__ import annotations

import math
import pathlib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from ocbf_traffic.errors import UserError


@dataclass(frozen=True)
class ConflictPoint:
    """A merging or crossing point on one path, at ``distance_m`` from its CZ entry."""

    cp_id: str
    kind: str  # "merge" or "cross"
    distance_m: float
    lane: str = ""  # the lane of this path on which the CP lies (merge: the joined lane)
    lane_pos_m: float = 0.0  # lane position of the CP on ``lane``
    junction: str = ""  # the junction it belongs to (a merge on a normal lane: the one before)
    #: A crossing: how far before the point a vehicle's body first touches the other's, and
    #: how far past it its rear is when they last touch (:func:`body_clearance`: the larger);
    #: at a merge how far before it two cars side by side can first touch
    #: (:func:`merge_clearance`).
    clearance_m: float = 0.0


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
    #: (junction id, distance at which the path enters it) of every junction it crosses
    junctions: tuple[tuple[str, float], ...] = ()
    #: (junction id, distance at which the path leaves it) per junction crossed
    junction_exits: tuple[tuple[str, float], ...] = ()
    #: (junction id, SUMO link index of the path's connection there) per junction crossed
    links: tuple[tuple[str, int], ...] = ()
    #: (junction id, distance of the path's internal stop there) per junction where an
    #: internal junction splits its way (a left turn's wait position, where SUMO's driver
    #: yields to its foes again: the end of its first internal lane)
    internal_stops: tuple[tuple[str, float], ...] = ()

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
    zone: ZoneReport | None = None
    #: the CZ's zones (:class:`Zone`, in the order of ``cz.junctions``): one per group of
    #: CZ junctions that paths link
    zones: tuple[Zone, ...] = field(default=(), compare=False)
    design_speed: float = math.inf  # the net's fastest normal lane (m/s)
    #: per junction: ``prohibits[a][b]`` is True where SUMO's right of way makes link ``b``
    #: yield to link ``a`` (the request's response bits)
    prohibits: Mapping[str, np.ndarray] = field(default_factory=dict, compare=False)
    #: per pair of lanes that start from the same lane (a split of two paths): how far past
    #: their start their centrelines are a car's width apart (:func:`merge_clearance` on
    #: the reversed shapes)
    split_apart_m: Mapping[tuple[str, str], float] = field(default_factory=dict,
                                                           compare=False)
    #: per exit lane that ends short of ``exit_length_m`` (the map's next junction is
    #: there): the lanes a vehicle goes on to from it (each connection's first lane)
    beyond_lanes: Mapping[str, tuple[str, ...]] = field(default_factory=dict, compare=False)
    #: per such exit lane: the edges its connections lead to, the only ones a route can go
    #: on by from that lane (the edge ends in the CZ, where a CAV changes no lanes)
    onward_edges: Mapping[str, tuple[str, ...]] = field(default_factory=dict, compare=False)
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


def speed_limit(speed: float, design: float, v_max: float, lane_speeds: str) -> float:
    """The limit a lane of the net's limit ``speed`` has in both arms.

    ``lane_speeds = "net"``: its own, capped at ``v_max``. ``"v_max"``: ``v_max`` where it
    is the net's fastest (``design``), else (a curve) its own capped at ``v_max``.
    """
    if lane_speeds == "v_max" and speed >= design - 1e-6:
        return v_max
    return min(speed, v_max)


# --------------------------------------------------------------------------- the control zone

#: The vehicle class whose lanes make up the CZ (SUMO's ``passenger``).
VCLASS = "passenger"


@dataclass(frozen=True)
class Approach:
    """One upstream branch of the CZ: where it starts and how far it is from the stop line."""

    lane: str           # the lane the CZ starts on
    entry_pos_m: float  # lane position of the CZ entry on it
    stop_lane: str      # the approach lane of a CZ junction it leads to
    length_m: float     # distance from the CZ entry to that stop line
    shortened: str = ""  # why it is shorter than cz.length_m ("" if it is not)
    #: the junction upstream where it stops because movements there leave the CZ ("" else)
    blocked_by: str = ""


@dataclass(frozen=True)
class ZoneReport:
    """What the CZ is made of, and what was left out (for ``inspect`` and run.json)."""

    junctions: tuple[str, ...]
    approaches: tuple[Approach, ...]
    exits: tuple[tuple[str, float, str], ...]   # (exit lane, CZ length on it, why shorter)
    signals: tuple[str, ...]                     # traffic lights at the CZ junctions
    ignored_lanes: Mapping[str, int]             # non-passenger lanes at the CZ junctions
    loops: int                                   # lane routes through a junction twice


@dataclass(frozen=True)
class Zone:
    """One control zone of the CZ: the CZ junctions that paths link (a path through two of
    them puts both in one zone), and those paths. Between zones a vehicle is outside the
    CZ, driven by SUMO; entering the next zone is a new pass, with its own reference."""

    label: str                   #: the first junction asked for among them
    junctions: tuple[str, ...]   #: asked for and joined, in the CZ's order
    paths: tuple[str, ...]       #: the paths through them (each path is in one zone)


#: ``cz.junctions`` keywords: every signalised junction of the net, every junction with
#: conflicting movements (:func:`conflict_junctions`); each its own zone, or zones joined.
JUNCTION_KEYWORDS = ("signalised", "all")


def signalised_junctions(net_file: str | pathlib.Path) -> list[str]:
    """The ids of the net's junctions of type ``traffic_light``, sorted (read with a plain
    XML pass: a whole city's net takes seconds to load with sumolib)."""
    ids = [el.attrib["id"] for _, el in ET.iterparse(str(net_file))
           if el.tag == "junction" and el.attrib.get("type") == "traffic_light"]
    return sorted(ids)


def conflict_junctions(net) -> list[str]:
    """Ids of the junctions where two passenger-car movements conflict: SUMO's foes, or
    (at an unregulated junction, which has none) two movements into the same lane or whose
    internal lanes cross."""
    out = []
    for node in net.getNodes():
        if node.getType() in ("internal", "dead_end"):
            continue
        conns = [c for c in node.getConnections()
                 if not c.getFromLane().getID().startswith(":")
                 and c.getFromLane().allows(VCLASS) and c.getToLane().allows(VCLASS)]
        links = [c.getJunctionIndex() for c in conns if c.getJunctionIndex() >= 0]
        try:
            foes = any(node.areFoes(a, b) for a in links for b in links if a != b)
        except (KeyError, IndexError):  # a node without a request table
            foes = False
        if foes or (node.getType() == "unregulated" and _geometric_conflict(net, conns)):
            out.append(node.getID())
    return sorted(out)


def _geometric_conflict(net, conns) -> bool:
    """Two connections from different lanes into the same lane, or crossing."""
    shapes = []
    for c in conns:
        via = c.getViaLaneID()
        shape = ([(float(x), float(y)) for x, y, *_ in net.getLane(via).getShape()]
                 if via else [])
        shapes.append((c.getFromLane().getID(), c.getToLane().getID(), shape))
    for i, (fa, ta, sa) in enumerate(shapes):
        for fb, tb, sb in shapes[i + 1:]:
            if fa == fb:
                continue
            if ta == tb:
                return True
            if len(sa) > 1 and len(sb) > 1 and _segment_intersections(sa, sb):
                return True
    return False


class _Lengths(NamedTuple):
    """How far the CZ reaches: ``cz.length_m`` and ``cz.exit_length_m``, and per CZ junction
    its own (``cz.junction_length_m``, ``cz.junction_exit_length_m``)."""

    approach: float
    exit: float
    approach_at: Mapping[str, float] = MappingProxyType({})
    exit_at: Mapping[str, float] = MappingProxyType({})

    def into(self, junction: str) -> float:
        """The length of the approaches into ``junction``."""
        return self.approach_at.get(junction, self.approach)

    def out_of(self, junction: str) -> float:
        """How far the CZ reaches into the edges out of ``junction``."""
        return self.exit_at.get(junction, self.exit)


class _Zone(NamedTuple):
    """What :func:`_control_zone` finds upstream and downstream of the CZ junctions."""

    entries: dict[str, float]  # entry lane -> lane position of the CZ entry on it
    upstream: set[str]         # every lane the upstream walk passed
    approaches: tuple[Approach, ...]
    exits: list                # the (sumolib) lanes leaving the CZ junctions
    ignored: dict[str, int]    # non-passenger lanes at the CZ junctions, per kind


def _control_zone(net, junctions: Sequence[str], lengths: _Lengths, min_approach_m: float,
                  where: str) -> _Zone:
    """Entries (lane -> entry position), the lanes walked upstream, the approaches, the exit
    lanes and the lanes left out."""
    jset = set(junctions)
    approach_lanes, exits, ignored = _junction_lanes(net, jset)
    if not approach_lanes:
        raise UserError(f"{where}: cz.junctions {list(junctions)} have no incoming lane a "
                        "passenger car may use")
    entries, upstream, report = _walk_upstream(net, jset, approach_lanes, lengths)
    approaches = tuple(Approach(lid, entries[lid], r[0], r[1], r[2], r[4])
                       for lid, r in sorted(report.items()))
    for a in approaches:
        # one stopped short by a junction just upstream: the caller joins it to the CZ
        if a.length_m < min_approach_m and not a.blocked_by:
            into = net.getLane(a.stop_lane).getEdge().getToNode().getID()
            raise UserError(
                f"{where}: cz.length_m = {lengths.into(into):g} leaves approach "
                f"{a.stop_lane!r} "
                f"only {a.length_m:.2f} m ({a.shortened or 'as asked'}); an approach needs "
                f"at least {min_approach_m:g} m (one vehicle)")
    return _Zone(entries, upstream, approaches, exits, ignored)


def _junction_lanes(net, jset: set[str]) -> tuple[list, list, dict[str, int]]:
    """The passenger lanes coming into the CZ junctions from outside, those leaving them,
    and the count per kind of the other lanes (and crossings, walking areas) there."""
    approach_lanes: list = []
    exits: list = []
    ignored: dict[str, int] = {}
    for jid in sorted(jset):
        node = net.getNode(jid)
        for edge in node.getIncoming():
            if edge.getFunction() == "internal" or edge.getFromNode().getID() in jset:
                continue
            for ln in edge.getLanes():
                if ln.allows(VCLASS):
                    approach_lanes.append(ln)
                else:
                    kind = "sidewalk" if ln.allows("pedestrian") and not ln.allows(
                        "bicycle") else "bike" if ln.allows("bicycle") else "other"
                    ignored[kind] = ignored.get(kind, 0) + 1
        for edge in node.getOutgoing():
            if edge.getFunction() == "internal" or edge.getToNode().getID() in jset:
                continue
            exits.extend(ln for ln in edge.getLanes() if ln.allows(VCLASS))
    for edge in net.getEdges(withInternal=True):
        if edge.getFunction() in ("crossing", "walkingarea"):
            node = edge.getID()[1:].rsplit("_", 1)[0]
            if node in jset:
                ignored[edge.getFunction()] = ignored.get(edge.getFunction(), 0) + 1
    return approach_lanes, exits, ignored


#: Per entry lane of the upstream walk: (stop lane, approach length, why shorter, entry
#: position, blocking junction).
_EntryReport = dict[str, tuple[str, float, str, float, str]]


def _walk_upstream(net, jset: set[str], approach_lanes: Sequence, lengths: _Lengths
                   ) -> tuple[dict[str, float], set[str], _EntryReport]:
    """Walk the approach length of its junction (``lengths``) upstream from every approach
    lane's stop line through merges:
    the CZ entries (lane -> lane position; the furthest upstream where branches meet
    again), every lane passed, and per entry lane the longest approach it starts."""
    entries: dict[str, float] = {}
    upstream: set[str] = set()
    report: _EntryReport = {}

    def add_entry(lid: str, pos: float, stop_lane: str, length: float, why: str,
                  blocked: str) -> None:
        pos = max(pos, 0.0)
        if lid not in entries or pos < entries[lid]:
            entries[lid] = pos
        prev = report.get(lid)
        if prev is None or length > prev[1]:
            report[lid] = (stop_lane, length, why, pos, blocked)

    def walk(lane, remaining: float, stop_lane: str, seen: frozenset,
             cz_length_m: float) -> None:
        lid = lane.getID()
        upstream.add(lid)
        length = lane.getLength()
        if remaining <= length + 1e-9:
            add_entry(lid, length - remaining, stop_lane, cz_length_m, "", "")
            return
        node = lane.getEdge().getFromNode().getID()
        preds = [(p, g) for p, g in _predecessors(net, lane) if p.allows(VCLASS)
                 and p.getID() not in seen]
        why, blocked = "", ""
        if not preds:
            why = "the network ends"
        elif node in jset:
            why = f"junction {node} is a CZ junction"
        elif not _passable(net, node, lane.getEdge().getID()):
            why, blocked = f"junction {node} has movements that do not lead into the CZ", node
        if why:
            add_entry(lid, 0.0, stop_lane, cz_length_m - (remaining - length), why, blocked)
            return
        for p, gap in preds:
            walk(p, remaining - length - gap, stop_lane, seen | {lid}, cz_length_m)

    for ln in approach_lanes:
        into = lengths.into(ln.getEdge().getToNode().getID())
        walk(ln, into, ln.getID(), frozenset(), into)
    return entries, upstream, report


def _predecessors(net, lane) -> list[tuple[Any, float]]:
    """(upstream normal lane, length of the internal lanes between) pairs."""
    out = []
    for inc in lane.getIncoming():
        if inc.getID().startswith(":"):
            continue
        for conn in inc.getOutgoing():
            if conn.getToLane().getID() != lane.getID():
                continue
            gap, via = 0.0, conn.getViaLaneID()
            while via:
                vl = net.getLane(via)
                gap += vl.getLength()
                nxt = vl.getOutgoing()
                via = nxt[0].getViaLaneID() if nxt else ""
            out.append((inc, gap))
    return out


def _passable(net, node_id: str, edge_id: str) -> bool:
    """A junction the upstream walk may pass: every vehicle movement through it leads into
    ``edge_id`` (a merge, or a plain continuation)."""
    node = net.getNode(node_id)
    for c in node.getConnections():
        fl = c.getFromLane()
        if fl.getID().startswith(":") or not fl.allows(VCLASS):
            continue
        if c.getToLane().allows(VCLASS) and c.getTo().getID() != edge_id:
            return False
    return True


def load_geometry(
    net_file: str | pathlib.Path,
    junctions: Sequence[str],
    cz_length_m: float,
    exit_length_m: float = 0.0,
    *,
    name: str = "",
    min_approach_m: float = 1.0,
    stop_decel: float = math.inf,
    lengths: Mapping[str, float] | None = None,
    exit_lengths: Mapping[str, float] | None = None,
) -> Geometry:
    """The CZ of ``junctions`` in the SUMO net ``net_file``: its paths and conflict points.

    ``cz_length_m`` (L) is measured upstream from each approach's stop line at the CZ
    junctions along every upstream branch, through junctions whose every movement leads
    into the CZ (a merge); the CZ starts earlier where the network ends or at a junction
    with movements that leave the CZ (reported in :attr:`Geometry.zone`).
    ``exit_length_m`` is how far into each exit edge the CZ ends (at most the edge's
    length). ``name`` labels messages (the scenario's network). Raises :class:`UserError`
    for a file that is not a SUMO net, unknown junctions (listing the candidates), a
    junction without conflicts, or an approach left shorter than ``min_approach_m``.

    A junction just upstream that stops an approach short of what a vehicle needs there
    joins the CZ (until none does): ``min_approach_m``, and the distance to stop from the
    approach lane's speed limit at ``stop_decel`` (``|u_min|``), so that a CAV coming onto
    the approach can still yield at its stop line to whoever the order puts first.
    """
    path = pathlib.Path(net_file)
    label = name or str(path)
    if not path.is_file():
        raise UserError(f"network {label!r}: net file {str(path)!r} does not exist")
    net = _read_net(path)
    if not math.isfinite(cz_length_m) or cz_length_m <= 0:
        raise UserError(f"cz_length_m = {cz_length_m!r} must be a positive number of metres")
    if not math.isfinite(exit_length_m) or exit_length_m < 0:
        raise UserError(f"exit_length_m = {exit_length_m!r} must be a number >= 0")
    junctions = _cz_junctions(net, path, junctions, label)
    asked = list(junctions)
    reach = _Lengths(float(cz_length_m), float(exit_length_m),
                     MappingProxyType(dict(lengths or {})),
                     MappingProxyType(dict(exit_lengths or {})))
    for key, per in (("cz.junction_length_m", reach.approach_at),
                     ("cz.junction_exit_length_m", reach.exit_at)):
        bad = [j for j in per if j not in asked]
        if bad:
            raise UserError(f"{key}.{bad[0]}: {bad[0]!r} is not a CZ junction asked for; "
                            f"they are: {_listing(asked)}")
    where = f"network {label!r}"
    while True:
        junctions, zone = _grow_zone(net, junctions, reach, min_approach_m, stop_decel, where)
        raw, loops = _zone_paths(net, junctions, zone, where)
        names = _path_names(raw)
        zones = _zones(asked, junctions, _crossed(net, raw, names, set(junctions)))
        join = _overlaps(net, raw, names, zones, zone.entries, reach, set(junctions))
        if not join:
            break
        junctions = junctions + join
    return _build(net, path, label, junctions, zone, raw, loops, reach, zones)


def _crossed(net, raw: Sequence[_RawPath], names: Sequence[str], jset: set[str]
             ) -> dict[str, list[str]]:
    """Per path name, the junctions of ``jset`` it crosses, in order."""
    return {name: list(dict.fromkeys(
        n for n in (net.getLane(ln).getEdge().getFromNode().getID()
                    for ln in rp.lanes if ln.startswith(":")) if n in jset))
        for name, rp in zip(names, raw, strict=True)}


def _overlaps(net, raw: Sequence[_RawPath], names: Sequence[str], zones: Sequence[Zone],
              entries: Mapping[str, float], lengths: _Lengths, jset: set[str]
              ) -> list[str]:
    """The junctions that make two zones one: where one zone's exit lane is another's
    entry lane and the CZ entry on it lies before the first zone's CZ exit (the second
    zone's approach walked back to the first zone's junction, through junctions whose every
    movement leads on into it), the junctions on that approach (sorted; none: the zones do
    not overlap). Joined, they link the two zones' junctions, and the paths run through
    both: a vehicle is never in two zones at once, and a CAV leaving the first zone sees
    the vehicles of the second ahead of it as its leaders."""
    if len(zones) < 2:
        return []
    zone_of = {n: z.label for z in zones for n in z.paths}
    exit_zone = {rp.lanes[-1]: zone_of[n] for n, rp in zip(names, raw, strict=True)}
    join: set[str] = set()
    for n, rp in zip(names, raw, strict=True):
        lane = rp.lanes[0]
        up = exit_zone.get(lane)
        edge = net.getLane(lane).getEdge()
        if (up is None or up == zone_of[n] or entries[lane] >= min(
                lengths.out_of(edge.getFromNode().getID()), net.getLane(lane).getLength())):
            continue
        for ln in rp.lanes:
            if ln.startswith(":"):
                node = net.getLane(ln).getEdge().getFromNode().getID()
                if node in jset:
                    break
                join.add(node)
    return sorted(join)


def _cz_junctions(net, path: pathlib.Path, junctions: Sequence[str], label: str
                  ) -> list[str]:
    """The CZ junctions asked for, checked against the net (the net's one junction with
    conflicts where none are given; a :data:`JUNCTION_KEYWORDS` keyword: those)."""
    candidates = conflict_junctions(net)
    if len(junctions) == 1 and junctions[0] in JUNCTION_KEYWORDS:
        found = set(candidates)
        if junctions[0] == "signalised":
            found &= set(signalised_junctions(path))
        if not found:
            raise UserError(f"cz.junctions = {junctions[0]!r}: network {label!r} has no "
                            f"signalised junction with conflicting movements; junctions "
                            f"with conflicts: {_listing(candidates)}")
        return sorted(found)
    if not junctions:
        if len(candidates) == 1:
            junctions = candidates
        else:
            raise UserError(
                f"network {label!r} has {len(candidates)} junctions with conflicting vehicle "
                f"movements: set cz.junctions to some of {_listing(candidates)}")
    nodes = {n.getID() for n in net.getNodes()}
    for j in junctions:
        if j not in nodes:
            raise UserError(f"cz.junctions: junction {j!r} is not in network {label!r}; "
                            f"junctions with conflicts: {_listing(candidates)}")
    if not any(j in candidates for j in junctions):
        raise UserError(f"cz.junctions {list(junctions)}: no conflicting vehicle movements "
                        f"there in network {label!r}; junctions with conflicts: "
                        f"{_listing(candidates)}")
    return list(junctions)


def _grow_zone(net, junctions: list[str], lengths: _Lengths, min_approach_m: float,
               stop_decel: float, where: str) -> tuple[list[str], _Zone]:
    """The CZ junctions (those asked for, then those joined) and their :class:`_Zone`.

    A junction that leaves an approach shorter than a vehicle needs (a junction just
    upstream whose movements leave the CZ) joins the CZ, until every approach is long
    enough: vehicles could not be coordinated on it, nor enter the CZ without first
    crossing movements outside it, nor stop there for the order.
    """
    def needs(a: Approach) -> float:
        v = net.getLane(a.stop_lane).getSpeed()
        return max(min_approach_m, v * v / (2.0 * stop_decel))

    while True:
        zone = _control_zone(net, junctions, lengths, min_approach_m, where)
        join = sorted({a.blocked_by for a in zone.approaches
                       if a.blocked_by and a.length_m < needs(a)})
        if not join:
            return junctions, zone
        junctions += join


def _zone_paths(net, junctions: Sequence[str], zone: _Zone, where: str
                ) -> tuple[list[_RawPath], int]:
    """The lane routes from every CZ entry to an exit lane, through the lanes walked
    upstream and those between two CZ junctions; and how many went through a CZ junction
    twice (left out)."""
    exit_ids = {ln.getID() for ln in zone.exits}
    jset = set(junctions)
    links = {ln.getID() for e in net.getEdges() if e.getFromNode().getID() in jset
             and e.getToNode().getID() in jset for ln in e.getLanes() if ln.allows(VCLASS)}
    raw, loops = _enumerate_paths(net, zone.entries, zone.upstream | links, exit_ids, jset)
    if not raw:
        raise UserError(f"{where}: no lane route leads through cz.junctions "
                        f"{list(junctions)} (lane routes through a junction twice left "
                        f"out: {loops})")
    return raw, loops


def _listing(ids: Sequence[str], limit: int = 30) -> str:
    shown = ", ".join(ids[:limit])
    return (shown + f" ... ({len(ids)} in all)") if len(ids) > limit else (shown or "none")


def _read_net(path: pathlib.Path):
    """sumolib's net, or a one-line :class:`UserError` for a file that is not one."""
    import sumolib

    try:
        net = sumolib.net.readNet(str(path), withInternal=True)
    except Exception as exc:  # sumolib's parse errors come in many types
        raise UserError(f"{str(path)!r} cannot be read as a SUMO network "
                        f"({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    if not net.getEdges():
        raise UserError(f"{str(path)!r} is not a SUMO network (no edges)")
    return net


# --------------------------------------------------------------------------- internals


@dataclass
class _RawPath:
    entry_edge: str
    exit_edge: str
    lanes: list[str]  # entry lane, internal/normal lanes ..., first lane of the exit edge


def _via_chain(net, conn) -> list[str]:
    """The internal lanes of a connection (a left turn split by an internal junction has
    two), then its destination lane."""
    chain = []
    via = conn.getViaLaneID()
    while via:
        chain.append(via)
        nxt = net.getLane(via).getOutgoing()
        via = nxt[0].getViaLaneID() if nxt else ""
    chain.append(conn.getToLane().getID())
    return chain


def _enumerate_paths(net, entries: Mapping[str, float], inner: set[str], exits: set[str],
                     jset: set[str]) -> tuple[list[_RawPath], int]:
    """Depth-first over lane connections from each entry lane, through the CZ's lanes
    (``inner``) to an exit lane; lane routes through a CZ junction twice left out (and
    counted)."""
    found: list[_RawPath] = []
    loops = 0

    def walk(entry_edge: str, lanes: list[str]) -> None:
        nonlocal loops
        for conn in net.getLane(lanes[-1]).getOutgoing():
            if not (conn.getToLane().allows(VCLASS)):
                continue
            chain = _via_chain(net, conn)
            dest = chain[-1]
            if dest in lanes:  # ring closed: a full loop is not a path
                continue
            new = lanes + chain
            if dest in exits:
                # A lane route through a CZ junction twice (once round a roundabout and out
                # where it came in) is left out: a path meets each junction's points once.
                # A U-turn at one junction is a path like any other: SUMO's drivers make
                # it, and unseen on no path they stand in the junction in front of CAVs.
                nodes = [net.getLane(ln).getEdge().getToNode().getID() for ln in new[:-1]
                         if not ln.startswith(":")]
                nodes = [n for n in nodes if n in jset]
                if len(set(nodes)) < len(nodes):
                    loops += 1
                else:
                    found.append(_RawPath(entry_edge, net.getLane(dest).getEdge().getID(), new))
                continue
            if dest in inner:
                walk(entry_edge, new)

    for lane_id in sorted(entries):
        walk(net.getLane(lane_id).getEdge().getID(), [lane_id])
    return found, loops


def _path_names(raw: Sequence[_RawPath]) -> list[str]:
    """``<entry edge>_<exit edge>``; where a movement has several lane routes,
    ``<entry lane>_<exit lane>`` (``_v2``, ``_v3`` ... after the first, in lane order, where
    even those repeat)."""
    base = [f"{rp.entry_edge}_{rp.exit_edge}" for rp in raw]
    names = []
    for rp, b in zip(raw, base, strict=True):
        names.append(b if base.count(b) == 1 else f"{rp.lanes[0]}_{rp.lanes[-1]}")
    seen: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        seen.setdefault(n, []).append(i)
    for n, idx in seen.items():
        if len(idx) > 1:
            for k, i in enumerate(sorted(idx, key=lambda i: raw[i].lanes)):
                names[i] = n if k == 0 else f"{n}_v{k + 1}"
    return names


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


#: Width of every vehicle (m): SUMO's passenger default (the vTypes set none).
VEHICLE_WIDTH_M = 1.8

def _point_before_end(shape: Sequence[tuple[float, float]], s: float) -> tuple[float, float]:
    """The point of the polyline ``shape`` at shape distance ``s`` before its end (its start
    if it is shorter)."""
    for k in range(len(shape) - 1, 0, -1):
        (x1, y1), (x2, y2) = shape[k - 1][:2], shape[k][:2]
        d = math.hypot(x2 - x1, y2 - y1)
        if s <= d:
            f = s / d if d > 0 else 0.0
            return (x2 + (x1 - x2) * f, y2 + (y1 - y2) * f)
        s -= d
    return shape[0][:2]


#: Step of :func:`merge_clearance`'s walk back along the lanes (m).
MERGE_STEP_M = 0.1


def merge_clearance(shape_a: Sequence[tuple[float, float]], length_a: float,
                    shape_b: Sequence[tuple[float, float]], length_b: float,
                    width: float = VEHICLE_WIDTH_M) -> float:
    """How far before a merging point (m) two vehicles of ``width`` on the lanes ``a`` and
    ``b`` that end there can first touch side by side: walking back from the lanes' common
    end, the first distance at which their centrelines are ``width`` apart (at most the
    shorter lane's length: the junction's entry). With the shapes reversed: how far past a
    split (lanes that start together) they are apart."""
    top = min(length_a, length_b)
    sc_a = _shape_length(shape_a) / max(length_a, 1e-9)
    sc_b = _shape_length(shape_b) / max(length_b, 1e-9)
    s = 0.0
    while s < top:
        if math.dist(_point_before_end(shape_a, s * sc_a),
                     _point_before_end(shape_b, s * sc_b)) >= width:
            return s
        s += MERGE_STEP_M
    return top


#: Length of every vehicle (m) in the bodies' clearances: SUMO's passenger default.
VEHICLE_LENGTH_M = 5.0
#: Step of the fronts' positions along the paths in :func:`body_clearance` (m), and how far
#: before and past a crossing it looks for contact.
BODY_STEP_M = 0.2
BODY_REACH_M = 12.0


def path_points(lanes: Sequence[str], lengths: Mapping[str, float],
                shapes: Mapping[str, Sequence[tuple[float, float]]], xs: np.ndarray) -> np.ndarray:
    """The centreline points ``(len(xs), 2)`` of a lane sequence at path distances ``xs``
    (lane lengths, as SUMO places a vehicle: each lane's shape scaled to its length),
    continued straight beyond either end."""
    xs = np.asarray(xs, dtype=float)
    offs = np.concatenate(([0.0], np.cumsum([lengths[ln] for ln in lanes])))
    which = np.clip(np.searchsorted(offs, xs, side="right") - 1, 0, len(lanes) - 1)
    out = np.empty((len(xs), 2))
    for i, ln in enumerate(lanes):
        at = which == i
        if not at.any():
            continue
        pts = np.asarray(shapes[ln], dtype=float)[:, :2]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate(([0.0], np.cumsum(seg)))
        u = (xs[at] - offs[i]) * cum[-1] / max(lengths[ln], 1e-9)
        # within the shape: interpolated; beyond its ends: along the end segment
        k = np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(seg) - 1)
        t = (u - cum[k]) / np.maximum(seg[k], 1e-9)
        out[at] = pts[k] + (pts[k + 1] - pts[k]) * t[:, None]
    return out


def _rectangles(front: np.ndarray, back: np.ndarray, width: float) -> tuple[np.ndarray, ...]:
    """SUMO's body of a vehicle (``MSVehicle::getBoundingPoly``): the rectangle of ``width``
    about the chord from its back to its front, as (centres (n, 2), unit chord directions
    (n, 2), their normals (n, 2), half chord lengths (n,), half width)."""
    u = front - back
    half = 0.5 * np.maximum(np.linalg.norm(u, axis=1), 1e-9)
    u = u / (2.0 * half[:, None])
    return 0.5 * (front + back), u, np.stack((-u[:, 1], u[:, 0]), axis=1), half, 0.5 * width


def _overlap(ra: tuple[np.ndarray, ...], rb: tuple[np.ndarray, ...]) -> np.ndarray:
    """Which pairs of rectangles (:func:`_rectangles`) overlap: a boolean ``(na, nb)``; by
    separating axes, each rectangle's two."""
    ca, ua, na, la, wa = ra
    cb, ub, nb, lb, wb = rb
    gap = cb[None, :, :] - ca[:, None, :]  # (na, nb, 2)
    hit = np.ones((len(ca), len(cb)), dtype=bool)
    for e, own in ((ua, la), (na, np.full(len(ca), wa))):  # A's axes
        dist = np.abs(np.einsum("nmd,nd->nm", gap, e))
        reach = own[:, None] + lb[None, :] * np.abs(e @ ub.T) + wb * np.abs(e @ nb.T)
        hit &= dist <= reach
    for e, own in ((ub, lb), (nb, np.full(len(cb), wb))):  # B's axes
        dist = np.abs(np.einsum("nmd,md->nm", gap, e))
        reach = own[None, :] + la[:, None] * np.abs(ua @ e.T) + wa * np.abs(na @ e.T)
        hit &= dist <= reach
    return hit


def body_clearance(pts_a: Callable[[np.ndarray], np.ndarray], xa: float,
                   pts_b: Callable[[np.ndarray], np.ndarray], xb: float,
                   length: float = VEHICLE_LENGTH_M, width: float = VEHICLE_WIDTH_M,
                   past: bool = True) -> float:
    """How far from a crossing the two vehicles' bodies can touch (m), as SUMO's junction
    collision check sees them (:func:`_rectangles`): with fronts at ``xa`` and ``xb`` on
    their paths (``pts_*``: path distance -> centreline point, :func:`path_points`), the
    largest of how far before the point either front is when its body first overlaps the
    other's, wherever the other is within :data:`BODY_REACH_M`, and how far past the point
    either rear is when they last do. On straight lanes at angle ``a`` it is the corner's
    closed form ``(w/2)(1 + |cos a|) / sin a``; on a turn the body is the chord of the curve,
    not the lane's strip, and reaches further than a front edge square to the lane.
    ``past=False`` (a merge, where past the point the two follow each other on one lane):
    the fronts before the point only."""
    n_back = int(round(length / BODY_STEP_M))
    out = 0.0
    fronts = []
    for pts, x in ((pts_a, xa), (pts_b, xb)):
        xs = x + np.arange(-BODY_REACH_M - length, length + BODY_REACH_M + 1e-9, BODY_STEP_M)
        p = pts(xs)
        f, b = p[n_back:], p[:-n_back]
        fronts.append((xs[n_back:] - x, _rectangles(f, b, width)))
    (fa, ra), (fb, rb) = fronts
    hit = _overlap(ra, rb)
    for f, touching in ((fa, hit.any(axis=1)), (fb, hit.any(axis=0))):
        if touching.any():  # a step more: the fronts are sampled
            out = max(out, -float(f[touching].min()) + BODY_STEP_M)
            if past:
                out = max(out, float(f[touching].max()) - length + BODY_STEP_M)
    return out


def _shape_length(shape: Sequence[tuple[float, float]]) -> float:
    return sum(math.dist(shape[k], shape[k + 1]) for k in range(len(shape) - 1))


def _bbox_apart(a: Sequence[tuple[float, float]], b: Sequence[tuple[float, float]]) -> bool:
    ax, ay = zip(*a, strict=True)
    bx, by = zip(*b, strict=True)
    return (max(ax) < min(bx) or max(bx) < min(ax) or max(ay) < min(by)
            or max(by) < min(ay))


def _signals(net, jset: set[str]) -> tuple[str, ...]:
    """Traffic lights that control a movement into a CZ junction."""
    out = set()
    for tls in net.getTrafficLights():
        for in_lane, _out_lane, _link in tls.getConnections():
            if in_lane.getEdge().getToNode().getID() in jset:
                out.add(tls.getID())
    return tuple(sorted(out))


class _Lanes(NamedTuple):
    """SUMO's length, speed limit and centre line of every lane on some path."""

    lengths: dict[str, float]
    speeds: dict[str, float]
    shapes: dict[str, list[tuple[float, float]]]


class _Merge(NamedTuple):
    """A lane entered by paths from at least two different predecessor lanes."""

    lane: str                # the lane joined
    by_path: dict[str, str]  # path -> its predecessor lane
    #: how far before the lane's start the joining lanes' centre lines are a car's width
    #: apart (:func:`merge_clearance`, the largest over the pairs of joining lanes)
    touch: float


def _build(net, path: pathlib.Path, label: str, junctions: Sequence[str], zone: _Zone,
           raw: list[_RawPath], loops: int, lengths: _Lengths,
           zones: tuple[Zone, ...]) -> Geometry:
    """Offsets, conflict points and the paths' geometry from the lane routes."""
    lanes = _lane_data(net, raw)
    names = _path_names(raw)
    offsets = _lane_offsets(names, raw, zone.entries, lanes.lengths)
    cps = _ConflictPoints(net, offsets, {n: [] for n in names})
    merges = _merges(names, raw, lanes)
    apart = _splits(raw, lanes)
    bodies = _Bodies(raw, lanes)
    _add_merge_points(merges, names, bodies, cps)
    _add_crossing_points(raw, names, lanes, bodies, cps)
    exits, beyond, onward = _exit_lanes(net, raw, lanes.lengths, lengths)
    jset = set(junctions)
    paths = {name: _path_geometry(net, jset, name, rp, zone.entries[rp.lanes[0]],
                                  offsets[name], lanes, cps.per_path[name],
                                  exits[rp.lanes[-1]][1])
             for name, rp in zip(names, raw, strict=True)}
    report = ZoneReport(tuple(junctions), tuple(zone.approaches), tuple(sorted(exits.values())),
                        _signals(net, jset), MappingProxyType(dict(sorted(zone.ignored.items()))),
                        loops)
    return Geometry(
        network=label,
        net_file=path,
        paths=MappingProxyType(dict(sorted(paths.items()))),
        conflict_partners=MappingProxyType(
            {cp: tuple(sorted(v)) for cp, v in sorted(cps.partners.items())}
        ),
        cz_length_m=lengths.approach,
        exit_length_m=lengths.exit,
        zone=report,
        zones=zones,
        design_speed=max(float(ln.getSpeed()) for e in net.getEdges() for ln in e.getLanes()),
        prohibits=MappingProxyType(_prohibits(net, paths.values())),
        split_apart_m=MappingProxyType(apart),
        beyond_lanes=MappingProxyType(dict(sorted(beyond.items()))),
        onward_edges=MappingProxyType(dict(sorted(onward.items()))),
        _offset_index=MappingProxyType({(name, lane_id): o for name, off in offsets.items()
                                        for lane_id, o in off.items()}),
    )


def _zones(asked: Sequence[str], junctions: Sequence[str],
           crossed: Mapping[str, Sequence[str]]) -> tuple[Zone, ...]:
    """The CZ's zones (:class:`Zone`): the CZ junctions grouped by the paths through them
    (the classes of "a path crosses both"; ``crossed``: per path name the CZ junctions it
    crosses), each labelled by its first junction asked for, in the order of those labels
    in ``asked``."""
    parent = {j: j for j in junctions}

    def root(j: str) -> str:
        while parent[j] != j:
            parent[j] = parent[parent[j]]
            j = parent[j]
        return j

    for js in crossed.values():
        for j in js[1:]:
            parent[root(j)] = root(js[0])
    groups: dict[str, list[str]] = {}
    for j in junctions:
        groups.setdefault(root(j), []).append(j)
    rank = {j: k for k, j in enumerate(asked)}
    out = []
    for r, members in groups.items():
        first = min(members, key=lambda j: rank.get(j, len(rank)))
        names = tuple(sorted(n for n, js in crossed.items() if js and root(js[0]) == r))
        out.append(Zone(first, tuple(members), names))
    return tuple(sorted(out, key=lambda z: rank.get(z.label, len(rank))))


def _lane_data(net, raw: Sequence[_RawPath]) -> _Lanes:
    """Length, speed limit and shape of every lane of the lane routes ``raw``."""
    lanes = _Lanes({}, {}, {})
    for rp in raw:
        for lane_id in rp.lanes:
            if lane_id not in lanes.lengths:
                ln = net.getLane(lane_id)
                lanes.lengths[lane_id] = float(ln.getLength())
                lanes.speeds[lane_id] = float(ln.getSpeed())
                lanes.shapes[lane_id] = [(float(x), float(y)) for x, y, *_ in ln.getShape()]
    return lanes


def _lane_offsets(names: Sequence[str], raw: Sequence[_RawPath], entries: Mapping[str, float],
                  lengths: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """Per path, the path coordinate x of each of its lanes' start (the entry lane's:
    minus the CZ entry's lane position)."""
    offsets: dict[str, dict[str, float]] = {}
    for name, rp in zip(names, raw, strict=True):
        acc = 0.0 - entries[rp.lanes[0]]  # (not -entry_pos: avoids -0.0)
        off: dict[str, float] = {}
        for lane_id in rp.lanes:
            off[lane_id] = acc
            acc += lengths[lane_id]
        offsets[name] = off
    return offsets


@dataclass
class _ConflictPoints:
    """The conflict points collected so far: per path, and per CP the (path, distance from
    its CZ entry) of every path through it."""

    net: Any
    offsets: Mapping[str, Mapping[str, float]]  # :func:`_lane_offsets`
    per_path: dict[str, list[ConflictPoint]]
    partners: dict[str, list[tuple[str, float]]] = field(default_factory=dict)

    def add(self, cp_id: str, kind: str, pname: str, lane: str, lane_pos: float,
            clearance: float = 0.0) -> None:
        """The CP ``cp_id`` on path ``pname`` at ``lane_pos`` on ``lane``; it belongs to the
        junction ``lane`` starts from."""
        dist = self.offsets[pname][lane] + lane_pos
        node = self.net.getLane(lane).getEdge().getFromNode().getID()
        self.per_path[pname].append(ConflictPoint(cp_id, kind, dist, lane, lane_pos, node,
                                                  clearance))
        self.partners.setdefault(cp_id, []).append((pname, dist))


def _merges(names: Sequence[str], raw: Sequence[_RawPath], lanes: _Lanes) -> list[_Merge]:
    """The lanes entered from two or more different predecessor lanes."""
    preds: dict[str, dict[str, str]] = {}  # lane -> path -> predecessor lane
    for name, rp in zip(names, raw, strict=True):
        for k in range(1, len(rp.lanes)):
            preds.setdefault(rp.lanes[k], {})[name] = rp.lanes[k - 1]
    shapes, lengths = lanes.shapes, lanes.lengths
    merges = []
    for lane_id, by_path in preds.items():
        joining = sorted(set(by_path.values()))
        if len(joining) >= 2:
            touch = max(merge_clearance(shapes[a], lengths[a], shapes[b], lengths[b])
                        for k, a in enumerate(joining) for b in joining[k + 1:])
            merges.append(_Merge(lane_id, by_path, touch))
    return merges


def _splits(raw: Sequence[_RawPath], lanes: _Lanes) -> dict[tuple[str, str], float]:
    """Per ordered pair of lanes of different paths that start from the same lane, how far
    past their start they are a car's width apart (:func:`merge_clearance` on the reversed
    shapes)."""
    shapes, lengths = lanes.shapes, lanes.lengths
    apart: dict[tuple[str, str], float] = {}
    starts: dict[str, set[str]] = {}
    for rp in raw:
        for k in range(1, len(rp.lanes)):
            starts.setdefault(rp.lanes[k - 1], set()).add(rp.lanes[k])
    for nxt in starts.values():
        for a in nxt:
            for b in nxt:
                if a != b:
                    apart[(a, b)] = merge_clearance(shapes[a][::-1], lengths[a],
                                                    shapes[b][::-1], lengths[b])
    return apart


class _Bodies:
    """:func:`body_clearance` of two paths' vehicles about a point, computed once per pair
    of lane windows (paths that share the lanes within reach of the point touch alike)."""

    def __init__(self, raw: Sequence[_RawPath], lanes: _Lanes) -> None:
        self.raw = raw
        self.lanes = lanes
        self.reach = BODY_REACH_M + VEHICLE_LENGTH_M
        self.cache: dict[tuple, float] = {}

    def window(self, idx: int, lane_id: str, pos: float) -> tuple[tuple[str, ...], float]:
        """The lanes of path ``idx`` within reach of ``pos`` on ``lane_id``, and ``pos``
        measured from their start."""
        lengths = self.lanes.lengths
        lanes = self.raw[idx].lanes
        k = lanes.index(lane_id)
        lo, x, hi = k, pos, k
        while lo > 0 and x < self.reach:
            lo -= 1
            x += lengths[lanes[lo]]
        ahead = lengths[lane_id] - pos
        while hi + 1 < len(lanes) and ahead < self.reach:
            hi += 1
            ahead += lengths[lanes[hi]]
        return tuple(lanes[lo:hi + 1]), x

    def clearance(self, ia: int, la: str, pos_a: float, ib: int, lb: str, pos_b: float,
                  past: bool = True) -> float:
        """:func:`body_clearance` of paths ``ia`` and ``ib`` with the fronts at ``pos_a`` on
        ``la`` and ``pos_b`` on ``lb``."""
        lengths, shapes = self.lanes.lengths, self.lanes.shapes
        wa, xa = self.window(ia, la, pos_a)
        wb, xb = self.window(ib, lb, pos_b)
        key = (wa, round(xa, 6), wb, round(xb, 6), past)
        if key not in self.cache:
            self.cache[key] = body_clearance(
                lambda xs: path_points(wa, lengths, shapes, xs), xa,
                lambda xs: path_points(wb, lengths, shapes, xs), xb, past=past)
        return self.cache[key]


def _add_merge_points(merges: Sequence[_Merge], names: Sequence[str], bodies: _Bodies,
                      cps: _ConflictPoints) -> None:
    """A merge CP at the start of each merged lane, on every path through it.

    A merge's area reaches as far out as the bodies on the joining paths first touch (a
    turn's chord cuts towards the other lane before the centrelines are a car's width
    apart), or as the centrelines come that close, whichever is further.
    """
    index = {n: k for k, n in enumerate(names)}
    for lane_id, by_path, touch in merges:
        for pa_name, pb_name in ((a, b) for a in by_path for b in by_path):
            if by_path[pa_name] < by_path[pb_name]:
                touch = max(touch, bodies.clearance(index[pa_name], lane_id, 0.0,
                                                    index[pb_name], lane_id, 0.0, past=False))
        for pname in by_path:
            cps.add(f"merge:{lane_id}", "merge", pname, lane_id, 0.0, touch)


def _add_crossing_points(raw: Sequence[_RawPath], names: Sequence[str], lanes: _Lanes,
                         bodies: _Bodies, cps: _ConflictPoints) -> None:
    """A crossing CP where the centre lines of two internal lanes of different paths cross,
    on every path through either lane."""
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
    shapes, lengths = lanes.shapes, lanes.lengths
    for i, la in enumerate(internal):
        for lb in internal[i + 1:]:
            pa, sa = neighbours[la]
            pb, sb = neighbours[lb]
            if pa & pb or sa & sb:  # diverging or merging lanes only touch at an end
                continue
            if lb in pa or lb in sa:  # consecutive lanes of a path meet at their ends
                continue
            if _bbox_apart(shapes[la], shapes[lb]):
                continue
            hits = _segment_intersections(shapes[la], shapes[lb])
            scale_a = lengths[la] / max(_shape_length(shapes[la]), 1e-9)
            scale_b = lengths[lb] / max(_shape_length(shapes[lb]), 1e-9)
            for k, (sa_, sb_) in enumerate(sorted(hits)):
                cp_id = f"cross:{la}|{lb}" + (f"#{k + 1}" if k else "")
                # where the bodies first and last touch, as SUMO's collision check sees
                # them, on every pair of paths through the two lanes
                clear = max(bodies.clearance(ia, la, sa_ * scale_a, ib, lb, sb_ * scale_b)
                            for ia in lane_paths[la] for ib in lane_paths[lb])
                for idx in lane_paths[la]:
                    cps.add(cp_id, "cross", names[idx], la, sa_ * scale_a, clear)
                for idx in lane_paths[lb]:
                    cps.add(cp_id, "cross", names[idx], lb, sb_ * scale_b, clear)


def _exit_lanes(net, raw: Sequence[_RawPath], lengths: Mapping[str, float],
                reach: _Lengths) -> tuple[dict[str, tuple[str, float, str]],
                                          dict[str, tuple[str, ...]],
                                          dict[str, tuple[str, ...]]]:
    """Per exit lane (:attr:`ZoneReport.exits`): the lane, the CZ's length on it and why
    shorter than the exit length of the junction it leaves (``reach``); and per exit lane
    that ends short of it, the lanes a vehicle goes on to (each connection's first lane) and
    the edges they lead to."""
    exits: dict[str, tuple[str, float, str]] = {}
    beyond: dict[str, tuple[str, ...]] = {}
    onward: dict[str, tuple[str, ...]] = {}
    for rp in raw:
        exit_lane = rp.lanes[-1]
        exit_length_m = reach.out_of(net.getLane(exit_lane).getEdge().getFromNode().getID())
        on_exit = min(exit_length_m, lengths[exit_lane])
        if on_exit < exit_length_m:
            exits[exit_lane] = (exit_lane, on_exit, "the exit edge ends")
            out = net.getLane(exit_lane).getOutgoing()
            beyond[exit_lane] = tuple(sorted({c.getViaLaneID() or c.getToLane().getID()
                                              for c in out}))
            onward[exit_lane] = tuple(sorted({c.getToLane().getEdge().getID() for c in out}))
        else:
            exits.setdefault(exit_lane, (exit_lane, on_exit, ""))
    return exits, beyond, onward


def _path_geometry(net, jset: set[str], name: str, rp: _RawPath, entry_pos: float,
                   off: Mapping[str, float], lanes: _Lanes, cps: Sequence[ConflictPoint],
                   on_exit: float) -> PathGeometry:
    """The geometry of path ``name`` (lane route ``rp``, lane offsets ``off``, its conflict
    points ``cps``), the CZ ending ``on_exit`` into its exit lane."""
    lengths = lanes.lengths
    exit_lane = rp.lanes[-1]
    exit_dist = off[exit_lane] + on_exit
    route_edges: list[str] = []
    for lane_id in rp.lanes:
        if not lane_id.startswith(":"):
            route_edges.append(net.getLane(lane_id).getEdge().getID())
    stop = next(ln for ln in rp.lanes if not ln.startswith(":")
                and net.getLane(ln).getEdge().getToNode().getID() in jset)
    crossed, leaves, links, stops = _junctions_on(net, rp.lanes, off, lengths)
    return PathGeometry(
        name=name,
        entry_edge=rp.entry_edge,
        entry_lane=rp.lanes[0],
        exit_edge=rp.exit_edge,
        route_edges=tuple(route_edges),
        entry_pos_m=entry_pos,
        lane_offsets=MappingProxyType(dict(off)),
        lane_sequence=tuple(rp.lanes),
        conflict_points=tuple(sorted(cps, key=lambda c: (c.distance_m, c.cp_id))),
        junction_entry_m=off[stop] + lengths[stop],
        exit_distance_m=exit_dist,
        speed_limits=_speed_limits(rp.lanes, off, lanes, exit_dist),
        exit_lane=exit_lane,
        junctions=tuple(crossed.items()),
        junction_exits=tuple(leaves.items()),
        links=tuple(links.items()),
        internal_stops=tuple(stops.items()),
    )


def _speed_limits(route: Sequence[str], off: Mapping[str, float], lanes: _Lanes,
                  exit_dist: float) -> tuple[tuple[float, float, float], ...]:
    """(start, end, limit) of the stretches of one limit along a path, within the CZ."""
    lengths, speeds = lanes.lengths, lanes.speeds
    segs: list[list[float]] = []
    for lane_id in route:
        start = max(off[lane_id], 0.0)
        end = min(off[lane_id] + lengths[lane_id], exit_dist)
        if end <= start:
            continue
        if segs and segs[-1][2] == speeds[lane_id] and abs(segs[-1][1] - start) < 1e-9:
            segs[-1][1] = end
        else:
            segs.append([start, end, speeds[lane_id]])
    if not segs:
        segs.append([0.0, exit_dist, speeds[route[0]]])
    return tuple((s, e, v) for s, e, v in segs)


def _junctions_on(net, route: Sequence[str], off: Mapping[str, float],
                  lengths: Mapping[str, float]
                  ) -> tuple[dict[str, float], dict[str, float], dict[str, int],
                             dict[str, float]]:
    """Per junction a path crosses (in order): the distance at which it enters it, the
    distance at which it leaves it, the SUMO link index of its connection there, and where
    an internal junction splits its way there, the distance of that internal stop."""
    crossed: dict[str, float] = {}
    leaves: dict[str, float] = {}
    links: dict[str, int] = {}
    stops: dict[str, float] = {}
    for k, lane_id in enumerate(route):
        if lane_id.startswith(":"):
            node = net.getLane(lane_id).getEdge().getFromNode().getID()
            crossed.setdefault(node, off[lane_id])
            leaves[node] = off[lane_id] + lengths[lane_id]
            prev = route[k - 1]
            if (prev.startswith(":")  # the second internal lane of a split connection
                    and net.getLane(prev).getEdge().getFromNode().getID() == node):
                stops.setdefault(node, off[lane_id])
            elif node not in links:
                conn = next(c for c in net.getLane(prev).getOutgoing()
                            if c.getViaLaneID() == lane_id)
                links[node] = conn.getJunctionIndex()
    return crossed, leaves, links, stops


def _prohibits(net, paths: Iterable[PathGeometry]) -> dict[str, np.ndarray]:
    """Per junction a path has a link at: ``prohibits[a][b]``, True where SUMO's right of
    way makes link ``b`` yield to link ``a``."""
    prohibits = {}
    for node_id in sorted({j for p in paths for j, _ in p.links}):
        node = net.getNode(node_id)
        conns = {c.getJunctionIndex(): c for c in node.getConnections()
                 if not c.getFromLane().getID().startswith(":") and c.getJunctionIndex() >= 0}
        size = max(conns, default=-1) + 1
        mat = np.zeros((size, size), dtype=bool)
        for a, ca in conns.items():
            for b, cb in conns.items():
                if a != b:
                    try:
                        mat[a, b] = bool(node.forbids(ca, cb))
                    except (KeyError, IndexError):  # a junction without a request table
                        pass
        prohibits[node_id] = mat
    return prohibits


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
