"""Write the plain-XML sources of the three networks (``<name>.nod/edg/con.xml``).

The XML files are committed and are the sources ``ocbf-traffic build-networks`` feeds to
netconvert; this script is how they were written (the roundabout's arcs are tedious by hand).
Re-run it only to change the layout: ``.venv/bin/python networks/make_plain_xml.py``.

Variants with longer approach lanes (same node and edge ids, same junction, only the
approach edges' far nodes moved) are written elsewhere, e.g. for ``ocbf-traffic bench``:
``make_plain_xml.py --approach 2000 --out /tmp/nets merging`` writes
``/tmp/nets/merging/merging.*.xml``; :func:`ocbf_traffic.scenario.networks.build_variant` writes and
builds one in a step.

Coordinates are metres, x east, y north, junction centre at the origin (netconvert runs
with ``--offset.disable-normalization`` so the net keeps these coordinates).
Right-hand traffic throughout.
"""

from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
SPEED = 20.0  # m/s on approaches, exits and the ring (scenarios override via SUMO)
# one-lane edges lie centred on their geometry (default spreadType "right" would put the
# lane beside it, e.g. outside the ring's radius)
ONE_LANE = f'numLanes="1" speed="{SPEED}" spreadType="center"'

# The *_CUT values are what netconvert cuts off an edge at the junction (measured from a
# build); adding them makes the lanes come out at round lengths.
# merging: approach lanes of 450 m so that L = 400 leaves 50 m to insert vehicles
MERGE_APPROACH = 450.0
MERGE_CUT = 13.65
MERGE_OUT = 200.0
MERGE_OUT_CUT = 1.71
RAMP_ANGLE_DEG = 15.0

# roundabout
RING_RADIUS = 22.0
RING_HALF_GAP_DEG = 20.0  # exit node at arm-20°, entry node at arm+20° (ring runs CCW)
# ring speed: netconvert's own curve speed sqrt(a_lat * R) with a_lat = 5.5 m/s^2
RING_SPEED = round(math.sqrt(5.5 * RING_RADIUS), 1)
RB_APPROACH = 300.0
RB_OUT = 200.0
RB_CUT = 4.85

# intersection: far nodes placed so that the lanes (cut at the junction) are ~300 m
IX_APPROACH = 300.0
IX_OUT = 200.0
IX_CUT = 13.6


def _fmt(x: float) -> str:
    return f"{x:.2f}"


def _shape(points: list[tuple[float, float]]) -> str:
    return " ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in points)


def _write(path: Path, root: str, lines: list[str], note: str = "") -> None:
    body = "\n".join(f"    {line}" for line in lines)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        f'<?xml version="1.0" encoding="UTF-8"?>\n<!-- written by networks/make_plain_xml.py'
        f'{note} -->\n<{root}>\n{body}\n</{root}>\n'
    )


def _note(approach: float, default: float) -> str:
    """Header remark of a variant's files (empty for the committed default)."""
    return "" if approach == default else f" (variant: approach lanes {approach:g} m)"


def merging(out_dir: Path | None = None, approach: float = MERGE_APPROACH) -> None:
    d = out_dir or HERE / "merging"
    note = _note(approach, MERGE_APPROACH)
    a = math.radians(RAMP_ANGLE_DEG)
    one = ONE_LANE
    far = approach + MERGE_CUT
    rx, ry = -far * math.cos(a), -far * math.sin(a)
    _write(d / "merging.nod.xml", "nodes", [
        f'<node id="main_start" x="{_fmt(-far)}" y="0.00" type="priority"/>',
        f'<node id="ramp_start" x="{_fmt(rx)}" y="{_fmt(ry)}" type="priority"/>',
        '<node id="M" x="0.00" y="0.00" type="priority"/>',
        f'<node id="out_end" x="{_fmt(MERGE_OUT + MERGE_OUT_CUT)}" y="0.00" type="priority"/>',
    ], note)
    _write(d / "merging.edg.xml", "edges", [
        f'<edge id="main" from="main_start" to="M" {one} priority="2"/>',
        f'<edge id="ramp" from="ramp_start" to="M" {one} priority="1"/>',
        f'<edge id="out" from="M" to="out_end" {one} priority="2"/>',
    ], note)
    _write(d / "merging.con.xml", "connections", [
        '<connection from="main" to="out" fromLane="0" toLane="0"/>',
        '<connection from="ramp" to="out" fromLane="0" toLane="0"/>',
    ], note)


ARMS = {"E": 0.0, "N": 90.0, "W": 180.0, "S": 270.0}


def _ring_point(deg: float) -> tuple[float, float]:
    r = math.radians(deg)
    return RING_RADIUS * math.cos(r), RING_RADIUS * math.sin(r)


def roundabout(out_dir: Path | None = None, approach: float = RB_APPROACH) -> None:
    d = out_dir or HERE / "roundabout"
    note = _note(approach, RB_APPROACH)
    nodes: list[str] = []
    edges: list[str] = []
    # ring nodes in CCW order: for each arm its exit node (x) then its entry node (e)
    ring: list[tuple[str, float]] = []
    for arm in ("E", "N", "W", "S"):
        base = ARMS[arm]
        ring.append((f"{arm}x", base - RING_HALF_GAP_DEG))
        ring.append((f"{arm}e", base + RING_HALF_GAP_DEG))
    for nid, deg in ring:
        x, y = _ring_point(deg)
        nodes.append(f'<node id="{nid}" x="{_fmt(x)}" y="{_fmt(y)}" type="priority"/>')
    for arm, base in ARMS.items():
        ux, uy = math.cos(math.radians(base)), math.sin(math.radians(base))
        for kind, deg, tag in (("in", base + RING_HALF_GAP_DEG, "e"),
                               ("out", base - RING_HALF_GAP_DEG, "x")):
            # arm edges run parallel to the arm axis from their ring node outwards
            x, y = _ring_point(deg)
            length = (approach if kind == "in" else RB_OUT) + RB_CUT
            fx, fy = x + ux * length, y + uy * length
            far = f"{arm}_{kind}_end"
            nodes.append(f'<node id="{far}" x="{_fmt(fx)}" y="{_fmt(fy)}" type="priority"/>')
            if kind == "in":
                edges.append(f'<edge id="{arm}in" from="{far}" to="{arm}{tag}" {ONE_LANE} '
                             'priority="1"/>')
            else:
                edges.append(f'<edge id="{arm}out" from="{arm}{tag}" to="{far}" {ONE_LANE} '
                             'priority="1"/>')
    ring_edges = []
    for k, (nid, deg) in enumerate(ring):
        nid2, deg2 = ring[(k + 1) % len(ring)]
        if deg2 <= deg:
            deg2 += 360.0
        steps = max(2, math.ceil((deg2 - deg) / 5.0))
        pts = [_ring_point(deg + (deg2 - deg) * s / steps) for s in range(steps + 1)]
        eid = f"ring_{nid}_{nid2}"
        ring_edges.append(eid)
        edges.append(f'<edge id="{eid}" from="{nid}" to="{nid2}" numLanes="1" '
                     f'speed="{RING_SPEED}" spreadType="center" priority="3" '
                     f'shape="{_shape(pts)}"/>')
    edges.append(f'<roundabout nodes="{" ".join(n for n, _ in ring)}" '
                 f'edges="{" ".join(ring_edges)}"/>')
    _write(d / "roundabout.nod.xml", "nodes", nodes, note)
    _write(d / "roundabout.edg.xml", "edges", edges, note)
    cons = []
    for k, (nid, _) in enumerate(ring):
        prev_edge = ring_edges[k - 1]
        next_edge = ring_edges[k]
        arm, tag = nid[0], nid[1]
        cons.append(f'<connection from="{prev_edge}" to="{next_edge}" fromLane="0" toLane="0"/>')
        if tag == "e":
            cons.append(f'<connection from="{arm}in" to="{next_edge}" fromLane="0" toLane="0"/>')
        else:
            cons.append(f'<connection from="{prev_edge}" to="{arm}out" fromLane="0" toLane="0"/>')
    _write(d / "roundabout.con.xml", "connections", cons, note)


# for each approach: (right, through, left) destination arm
IX_MOVES = {"N": ("W", "S", "E"), "E": ("N", "W", "S"), "S": ("E", "N", "W"), "W": ("S", "E", "N")}


def intersection(out_dir: Path | None = None, approach: float = IX_APPROACH) -> None:
    d = out_dir or HERE / "intersection"
    note = _note(approach, IX_APPROACH)
    nodes = ['<node id="C" x="0.00" y="0.00" type="priority"/>']
    edges = []
    for arm, base in ARMS.items():
        ux, uy = math.cos(math.radians(base)), math.sin(math.radians(base))
        fi = approach + IX_CUT
        fo = IX_OUT + IX_CUT
        nodes.append(f'<node id="{arm}_in_end" x="{_fmt(ux * fi)}" y="{_fmt(uy * fi)}" '
                     f'type="priority"/>')
        nodes.append(f'<node id="{arm}_out_end" x="{_fmt(ux * fo)}" y="{_fmt(uy * fo)}" '
                     f'type="priority"/>')
        # N-S is the major road (priority 2) for SUMO's own right-of-way in the baseline arm
        prio = 2 if arm in ("N", "S") else 1
        edges.append(f'<edge id="{arm}in" from="{arm}_in_end" to="C" numLanes="3" '
                     f'speed="{SPEED}" priority="{prio}"/>')
        edges.append(f'<edge id="{arm}out" from="C" to="{arm}_out_end" numLanes="3" '
                     f'speed="{SPEED}" priority="{prio}"/>')
    # the in- and out-edge of an arm share the axis; with the default spreadType "right"
    # netconvert lays each one's lanes to the right of it, like a divided road
    cons = []
    for arm, (right, through, left) in IX_MOVES.items():
        for lane, dest in enumerate((right, through, left)):
            cons.append(f'<connection from="{arm}in" to="{dest}out" fromLane="{lane}" '
                        f'toLane="{lane}"/>')
    _write(d / "intersection.nod.xml", "nodes", nodes, note)
    _write(d / "intersection.edg.xml", "edges", edges, note)
    _write(d / "intersection.con.xml", "connections", cons, note)


#: the writer and the default approach-lane length (m) of each network
WRITERS = {"merging": merging, "roundabout": roundabout, "intersection": intersection}
APPROACH = {"merging": MERGE_APPROACH, "roundabout": RB_APPROACH, "intersection": IX_APPROACH}


def write(name: str, out_dir: Path | None = None, approach: float | None = None) -> Path:
    """Write ``name``'s plain XML into ``out_dir`` (default: ``networks/<name>``).

    ``approach`` is the length (m) of the approach (entry) lanes; only the approach edges'
    far nodes move, every node and edge id, the junction and the exits stay as they are.
    None: the committed default. Returns the folder written.
    """
    if approach is None:
        approach = APPROACH[name]
    if not (math.isfinite(approach) and approach > 0):
        raise ValueError(f"approach = {approach!r} m must be a positive number")
    d = Path(out_dir) if out_dir is not None else HERE / name
    WRITERS[name](d, float(approach))
    return d


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    p.add_argument("names", nargs="*", help=f"networks (default: all: {', '.join(WRITERS)})")
    p.add_argument("--approach", type=float,
                   help="approach-lane length (m) of a variant (default: the committed nets)")
    p.add_argument("--out", type=Path,
                   help="root folder receiving <name>/<name>.*.xml (default: networks/)")
    args = p.parse_args(argv)
    for name in args.names or list(WRITERS):
        if name not in WRITERS:
            p.error(f"unknown network {name!r}; allowed: {', '.join(WRITERS)}")
        write(name, args.out / name if args.out else None, args.approach)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
