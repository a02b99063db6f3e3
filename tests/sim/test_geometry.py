"""CZ geometry: paths, lane offsets and conflict points, checked against the net and SUMO."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sumolib

from ocbf_traffic.errors import UserError
from ocbf_traffic.sim.geometry import Geometry, load_geometry
from tests.conftest import RESCO, ROOT
from tests.oracles import builtin_geometry


@pytest.fixture(scope="module")
def merging() -> Geometry:
    return builtin_geometry("merging", 400.0, exit_length_m=100.0)


@pytest.fixture(scope="module")
def roundabout() -> Geometry:
    return builtin_geometry("roundabout", 250.0, exit_length_m=50.0)


@pytest.fixture(scope="module")
def intersection() -> Geometry:
    return builtin_geometry("intersection", 300.0, exit_length_m=50.0)


def _lane_len(geo: Geometry, lane: str) -> float:
    net = sumolib.net.readNet(str(geo.net_file), withInternal=True)
    return net.getLane(lane).getLength()


def test_merging_merge_point_by_hand(merging: Geometry) -> None:
    net = sumolib.net.readNet(str(merging.net_file), withInternal=True)
    assert set(merging.paths) == {"main_out", "ramp_out"}
    assert list(merging.conflict_partners) == ["merge:out_0"]
    for name, entry in (("main_out", "main_0"), ("ramp_out", "ramp_0")):
        p = merging.paths[name]
        assert p.entry_lane == entry and p.route_edges == (name.split("_")[0], "out")
        internal = [ln for ln in p.lane_sequence if ln.startswith(":")]
        assert len(internal) == 1
        by_hand = net.getLane(entry).getLength() - p.entry_pos_m + net.getLane(
            internal[0]).getLength()
        (cp,) = p.conflict_points
        assert cp.cp_id == "merge:out_0" and cp.kind == "merge"
        assert cp.distance_m == pytest.approx(by_hand, abs=1e-9)
        assert 400.0 < cp.distance_m < 420.0  # L + a short internal lane
        assert p.junction_entry_m == 400.0
        assert p.exit_distance_m == pytest.approx(cp.distance_m + 100.0)
        assert p.lane_offsets[entry] == -p.entry_pos_m
    assert dict(merging.conflict_partners["merge:out_0"]) == {
        n: merging.paths[n].conflict_points[0].distance_m for n in merging.paths
    }


def test_cz_longer_than_the_network_starts_at_its_edge_and_says_so() -> None:
    g = builtin_geometry("merging", 999.0, 50.0)
    for a in g.zone.approaches:  # the approach lanes (450 m) have no predecessor
        assert a.shortened == "the network ends" and a.entry_pos_m == 0.0
        assert a.length_m == pytest.approx(450.0, abs=0.02)
    for p in g.paths.values():
        assert p.entry_pos_m == 0.0 and p.lane_offsets[p.entry_lane] == 0.0
    short = builtin_geometry("merging", 100.0, 500.0)  # the exit edge is 200 m long
    assert all(why == "the exit edge ends" and length == pytest.approx(200.0)
               for _, length, why in short.zone.exits)
    with pytest.raises(UserError, match=r"only 384\.64 m .* at least 400 m"):
        load_geometry(g.net_file, ["M"], 384.64, min_approach_m=400.0)


def test_bad_junctions_and_files_are_one_line_errors(tmp_path) -> None:
    net = builtin_geometry("intersection", 300.0).net_file
    with pytest.raises(UserError, match=r"junction 'X' is not in network .*conflicts: C$"):
        load_geometry(net, ["X"], 100.0)
    with pytest.raises(UserError, match=r"\['N_in_end'\]: no conflicting vehicle movements"):
        load_geometry(net, ["N_in_end"], 100.0)
    bad = tmp_path / "no.net.xml"
    bad.write_text("<routes><vehicle id='v' depart='0'/></routes>")
    with pytest.raises(UserError, match="is not a SUMO network"):
        load_geometry(bad, ["C"], 100.0)
    with pytest.raises(UserError, match="does not exist"):
        load_geometry(tmp_path / "missing.net.xml", ["C"], 100.0)


def test_roundabout_paths_and_merges(roundabout: Geometry) -> None:
    # 4 arms x 4 exits: once round the ring and out where it came in is a path too
    assert len(roundabout.paths) == 16 and roundabout.zone.loops == 0
    assert sum(p.entry_edge[0] == p.exit_edge[0] for p in roundabout.paths.values()) == 4
    merges = [cp for cp in roundabout.conflict_partners if cp.startswith("merge:")]
    assert len(merges) == 4 and len(roundabout.conflict_partners) == 4
    ring = ["E", "N", "W", "S"]  # CCW order of the arms
    for p in roundabout.paths.values():
        assert all(cp.kind == "merge" for cp in p.conflict_points)
        # a path passes its own entry's merge and those of the entries it drives past
        i, j = ring.index(p.entry_edge[0]), ring.index(p.exit_edge[0])
        quarter_turns = (j - i) % 4 or 4
        assert len(p.conflict_points) == quarter_turns
        first = p.conflict_points[0]
        assert first.lane in p.lane_sequence
        assert first.distance_m == pytest.approx(
            250.0 + _lane_len(roundabout, p.lane_sequence[1]))
    # paths from the same arm share lanes up to their diverge: no CP among themselves
    # except the common entry merge, which each of them has with the ring traffic
    for cp_id, members in roundabout.conflict_partners.items():
        arms = {name[0] for name, _ in members}
        assert len(arms) >= 2, cp_id
        assert len(members) == 10  # 4 from its entry, 3 + 2 + 1 driving past


def test_roundabout_ring_path_passes_downstream_merges(roundabout: Geometry) -> None:
    p = roundabout.paths["Nin_Eout"]  # three quarter turns: past W and S entries
    ids = [cp.cp_id for cp in p.conflict_points]
    assert ids == ["merge:ring_Ne_Wx_0", "merge:ring_We_Sx_0", "merge:ring_Se_Ex_0"]
    w = roundabout.paths["Win_Sout"]
    assert dict(roundabout.conflict_partners["merge:ring_We_Sx_0"])["Win_Sout"] == (
        w.conflict_points[0].distance_m)
    dists = [cp.distance_m for cp in p.conflict_points]
    assert dists == sorted(dists)
    assert dists[1] - dists[0] == pytest.approx(dists[2] - dists[1])  # symmetric ring


def test_intersection_crossings_only_and_rotation_symmetric(intersection: Geometry) -> None:
    g = intersection
    assert len(g.paths) == 12
    assert all(cp.startswith("cross:") for cp in g.conflict_partners)
    assert all(len(m) == 2 for m in g.conflict_partners.values())
    rot = {"N": "W", "W": "S", "S": "E", "E": "N"}  # 90° counter-clockwise
    for name, p in g.paths.items():
        a, b = name[0], name.split("_")[1][0]
        q = g.paths[f"{rot[a]}in_{rot[b]}out"]
        assert len(q.conflict_points) == len(p.conflict_points)
        np.testing.assert_allclose(
            [c.distance_m for c in q.conflict_points],
            [c.distance_m for c in p.conflict_points], atol=0.05)
    counts = {n: len(p.conflict_points) for n, p in g.paths.items()}
    # right turns cross nothing (each movement has its own target lane); throughs and lefts 4
    assert {counts[f"{a}in_{r}out"] for a, r in zip("NESW", "WNES", strict=True)} == {0}
    assert sum(counts.values()) == 2 * len(g.conflict_partners)


def test_internal_stops_are_where_the_nets_internal_junctions_split_a_way() -> None:
    """A path's internal stop at a junction (``PathGeometry.internal_stops``, the table's
    ``Junctions.stop_m``) is where an internal junction of the net splits its way (a left
    turn's wait position): the start of the via lane that the internal junction is named
    after (read here from the net's XML), the first per junction; paths without one have
    none. On the built-in intersection two left turns have one."""
    import xml.etree.ElementTree as ET

    from ocbf_traffic.paths import NETWORKS_DIR
    from ocbf_traffic.sim.traffic import PathTable

    cases = [(NETWORKS_DIR / "intersection" / "intersection.net.xml", "C", 300.0)]
    if RESCO is not None:
        cases.append((RESCO / "cologne3" / "cologne3.net.xml",
                      "cluster_2415878664_254486231_359566_359576", 150.0))
    for net_file, junction, length in cases:
        g = load_geometry(net_file, [junction], length, 50.0)
        internal = {el.get("id") for el in ET.parse(net_file).getroot().iter("junction")
                    if el.get("type") == "internal"}
        table = PathTable.from_geometry(g)
        j = table.junction_ids.index(junction)
        for n, p in g.paths.items():
            want = [p.lane_offsets[lane] for lane in p.lane_sequence if lane in internal]
            got = dict(p.internal_stops).get(junction)
            assert got == (want[0] if want else None)
            stop = table.junctions.stop_m[table.code[n], j]
            assert stop == got if want else math.isnan(stop)
    intersection = load_geometry(cases[0][0], ["C"], 300.0, 50.0)
    assert {n for n, p in intersection.paths.items() if p.internal_stops} == {
        "Nin_Eout", "Sin_Wout"}


def test_locate_is_continuous_along_paths(
    merging: Geometry, roundabout: Geometry, intersection: Geometry
) -> None:
    for geo in (merging, roundabout, intersection):
        net = sumolib.net.readNet(str(geo.net_file), withInternal=True)
        for p in geo.paths.values():
            seq = p.lane_sequence
            assert p.entry_lane == seq[0]
            assert geo.locate(p.name, seq[0], p.entry_pos_m) == pytest.approx(0.0)
            for a, b in zip(seq, seq[1:], strict=False):
                end_a = geo.locate(p.name, a, net.getLane(a).getLength())
                assert geo.locate(p.name, b, 0.0) == pytest.approx(end_a, abs=1e-9)
            lanes = list(seq)
            pos = [1.0] * len(seq)
            got = geo.locate_many([p.name] * len(seq), lanes, pos)
            np.testing.assert_allclose(got, [p.lane_offsets[ln] + 1.0 for ln in seq])
    with pytest.raises(KeyError, match="not on path 'main_out'"):
        merging.locate("main_out", "ramp_0", 3.0)
    assert math.isnan(merging.locate_many(["main_out"], ["ramp_0"], [3.0])[0])


def test_speed_limits_cover_the_cz(roundabout: Geometry) -> None:
    for p in roundabout.paths.values():
        segs = p.speed_limits
        assert segs[0][0] == 0.0 and segs[-1][1] == pytest.approx(p.exit_distance_m)
        for (_, e1, _), (s2, _, _) in zip(segs, segs[1:], strict=False):
            assert s2 == pytest.approx(e1)
        # the entry turn is slower than the ring, the ring slower than the approach
        speeds = [v for _, _, v in segs]
        assert speeds[0] == 20.0 and min(speeds) < speeds[2] < 20.0


def test_intersection_crossings_agree_with_sumo_junction_foes(intersection: Geometry) -> None:
    """Every CP is where SUMO's own conflict area is (the centre of [dist, exitDist]).

    getJunctionFoes returns, per foe, (foeId, egoDist, foeDist, egoExitDist, foeExitDist,
    egoLane, foeLane, egoResponse, foeResponse); the distances are to the start and the end
    of the conflict area (the crossing +- half the other lane's width). SUMO reports each
    crossing from one side at most, so the pairs are compared unordered, and (measured with
    SUMO 1.28) not every crossing at all: 11 of the 16 here, so completeness is checked
    against the junction's foe matrix in the next test. The vehicles drive at a constant
    8 m/s through the junction ignoring right of way, so each conflict is seen from the
    approach and from inside the junction.
    """
    import libsumo

    g = intersection
    ours = {
        frozenset(n for n, _ in members): dict(members)
        for members in g.conflict_partners.values()
    }
    assert len(ours) == len(g.conflict_partners)  # one CP per pair of movements
    seen: set[frozenset[str]] = set()
    worst = 0.0
    libsumo.start(["sumo", "-n", str(g.net_file), "--no-step-log", "--step-length", "0.1",
                   "--no-warnings", "--collision.action", "none"])
    try:
        for p in g.paths.values():
            libsumo.route.add(f"r_{p.name}", list(p.route_edges))
            libsumo.vehicle.add(p.name, f"r_{p.name}", departLane=p.entry_lane.rsplit("_")[-1],
                                departPos="260", departSpeed="8")
            libsumo.vehicle.setSpeedMode(p.name, 32)
            libsumo.vehicle.setSpeed(p.name, 8.0)
        for _ in range(100):
            libsumo.simulationStep()
            ids = libsumo.vehicle.getIDList()
            x = {v: g.locate(v, libsumo.vehicle.getLaneID(v), libsumo.vehicle.getLanePosition(v))
                 for v in ids}
            for ego in ids:
                for foe, ego_d, foe_d, ego_exit, foe_exit, *_ in libsumo.vehicle.getJunctionFoes(
                        ego, 200.0):
                    key = frozenset((ego, foe))
                    assert key in ours, f"SUMO conflict {ego} / {foe} has no CP"
                    seen.add(key)
                    worst = max(worst,
                                abs(ours[key][ego] - x[ego] - 0.5 * (ego_d + ego_exit)),
                                abs(ours[key][foe] - x[foe] - 0.5 * (foe_d + foe_exit)))
    finally:
        libsumo.close()
    assert len(seen) >= len(ours) // 2, f"SUMO reported only {len(seen)} of {len(ours)} CPs"
    assert worst < 0.25, f"largest CP distance difference to SUMO: {worst:.3f} m"


def test_intersection_cps_match_sumo_foe_matrix(intersection: Geometry) -> None:
    """Two movements have a CP exactly when SUMO's junction logic marks them as foes."""
    import xml.etree.ElementTree as ET

    root = ET.parse(intersection.net_file).getroot()
    net = sumolib.net.readNet(str(intersection.net_file), withInternal=True)
    link_path = {}  # junction link index (the request index) -> movement
    for edge in (f"{a}in" for a in "NESW"):
        for to_edge, conns in net.getEdge(edge).getOutgoing().items():
            for c in conns:
                link_path[c.getJunctionIndex()] = f"{edge}_{to_edge.getID()}"
    assert len(link_path) == 12
    sumo_pairs = set()
    for req in root.find("junction[@id='C']").findall("request"):
        i = int(req.get("index"))
        foes = req.get("foes")[::-1]  # bit j (from the right) = foe link j
        sumo_pairs |= {frozenset((link_path[i], link_path[j]))
                       for j, bit in enumerate(foes) if bit == "1"}
    ours = {frozenset(n for n, _ in m) for m in intersection.conflict_partners.values()}
    assert ours == sumo_pairs


def test_locate_follows_a_sumo_vehicle_exactly(roundabout: Geometry) -> None:
    """Vehicles driven at 8 m/s through the ring: x grows by exactly 0.8 m per 0.1 s step
    on every lane, internal ones included (lane offsets are in SUMO's length units)."""
    import libsumo

    g = roundabout
    libsumo.start(["sumo", "-n", str(g.net_file), "--no-step-log", "--step-length", "0.1",
                   "--no-warnings", "--collision.action", "none"])
    last: dict[str, float] = {}
    visited: set[tuple[str, str]] = set()
    worst = 0.0
    try:
        for p in g.paths.values():
            libsumo.route.add(f"r_{p.name}", list(p.route_edges))
            libsumo.vehicle.add(p.name, f"r_{p.name}", departPos=str(p.entry_pos_m),
                                departSpeed="8")
            libsumo.vehicle.setSpeedMode(p.name, 32)
            libsumo.vehicle.setSpeed(p.name, 8.0)
        for _ in range(650):  # same-arm vehicles are inserted one after the other
            libsumo.simulationStep()
            for v in libsumo.vehicle.getIDList():
                lane = libsumo.vehicle.getLaneID(v)
                visited.add((v, lane))
                x = g.locate(v, lane, libsumo.vehicle.getLanePosition(v))
                if v in last:
                    worst = max(worst, abs(x - last[v] - 0.8))
                last[v] = x
    finally:
        libsumo.close()
    assert worst < 1e-6
    for name, p in g.paths.items():  # every lane of the path was driven on
        assert {lane for v, lane in visited if v == name} == set(p.lane_sequence)
        assert last[name] > p.exit_distance_m


def test_path_table_locates_a_vehicle_on_another_lane_of_its_edge(intersection: Geometry) -> None:
    """A SUMO-arm vehicle that changed lanes on a multi-lane approach is still located (same
    x as on its own lane of that edge); a lane of an edge off its path is not; and such a
    vehicle has no rear-end leader (its lane position off its own lanes is NaN)."""
    from ocbf_traffic.sim.traffic import PathTable, rear_end_leaders

    tb = PathTable.from_geometry(intersection)
    name = next(n for n in tb.names if len(intersection.paths[n].lane_sequence) > 1)
    path = intersection.paths[name]
    own = path.lane_sequence[0]
    edge = own.rsplit("_", 1)[0]
    siblings = [ln for ln in tb.lane_code if ln.rsplit("_", 1)[0] == edge and ln != own]
    assert siblings, "the intersection's approaches have several lanes"
    elsewhere = next(ln for ln in tb.lane_code if not ln.startswith(":")
                     and ln.rsplit("_", 1)[0] not in {p.rsplit("_", 1)[0]
                                                      for p in path.lane_sequence})
    p = np.array([tb.code[name]] * 3)
    lanes = np.array([tb.lane_code[own], tb.lane_code[siblings[0]], tb.lane_code[elsewhere]])
    x = tb.locate(p, lanes, np.array([12.5, 12.5, 12.5]))
    assert x[0] == x[1] == path.lane_offsets[own] + 12.5
    assert np.isnan(x[2])
    # Behind the one on its own lane, on the sibling lane: no leader there.
    lane_pos = x - tb.lanes.offsets[p, lanes]
    x2 = x.copy()
    x2[0] += 20.0
    lane_pos[0] += 20.0
    leader, gap = rear_end_leaders(tb, p, lanes, lane_pos, x2, np.arange(3))
    assert leader[1] == -1 and np.isnan(gap[1])


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 45.0, 30.0, 135.0])
def test_body_clearance_on_straight_lanes_is_the_closed_form(angle_deg: float) -> None:
    """Two straight lanes crossing at angle a: the bodies first touch when the front corner
    of one reaches the other's strip, ``(w/2)(1 + |cos a|) / sin a`` before the point, and
    last touch when the rear corner leaves it as far past; sampled, from above by at most
    two steps."""
    from ocbf_traffic.sim.geometry import BODY_STEP_M, VEHICLE_WIDTH_M, body_clearance, path_points

    a = math.radians(angle_deg)
    lengths = {"a": 100.0, "b": 100.0}
    shapes = {"a": [(-50.0, 0.0), (50.0, 0.0)],  # crosses lane b at its 50 m
              "b": [(-50.0 * math.cos(a), -50.0 * math.sin(a)),
                    (50.0 * math.cos(a), 50.0 * math.sin(a))]}
    closed = 0.5 * VEHICLE_WIDTH_M * (1.0 + abs(math.cos(a))) / math.sin(a)
    got = body_clearance(lambda xs: path_points(["a"], lengths, shapes, xs), 50.0,
                         lambda xs: path_points(["b"], lengths, shapes, xs), 50.0)
    assert closed <= got <= closed + 2 * BODY_STEP_M + 1e-9


def test_bodies_overlap_as_polygons_do() -> None:
    """The rectangles' separating-axis overlap against sumolib's polygon test, on random
    bodies: the same answer for every pair."""
    from sumolib import geomhelper

    from ocbf_traffic.sim.geometry import _overlap, _rectangles

    rng = np.random.default_rng(3)
    front = rng.uniform(-6.0, 6.0, (60, 2))
    head = rng.uniform(0.0, 2 * math.pi, 60)
    back = front - 5.0 * np.stack((np.cos(head), np.sin(head)), axis=1)
    ra = _rectangles(front[:30], back[:30], 1.8)
    rb = _rectangles(front[30:], back[30:], 1.8)
    hit = _overlap(ra, rb)

    def poly(r, k, eps):
        c, u, n, hl, hw = r[0][k], r[1][k], r[2][k], r[3][k] + eps, r[4] + eps
        return [tuple(c + su * hl * u + sn * hw * n) for su, sn in
                ((1, 1), (1, -1), (-1, -1), (-1, 1))] + [tuple(c + hl * u + hw * n)]

    def overlap(i, j, eps):
        pa, pb = poly(ra, i, eps), poly(rb, j, eps)
        return (geomhelper.intersectsPolygon(pa, pb)
                or any(geomhelper.isWithin(p, pb) for p in pa[:4])
                or any(geomhelper.isWithin(p, pa) for p in pb[:4]))

    # the two tests' arithmetic differs: compared on bodies 1 um smaller and larger
    for i in range(30):
        for j in range(30):
            assert overlap(i, j, -1e-6) <= hit[i, j] <= overlap(i, j, 1e-6), (i, j)
    assert 0 < hit.sum() < hit.size


def test_a_turn_body_is_the_chord_of_its_curve() -> None:
    """On city the left turn D2C2 -> C2C1 crosses the straight B2C2 -> C2D2 on a curve:
    SUMO's body of the turning car is the rectangle about its chord, which touches the
    straight car's 3.7 m before the point (a CAV that yielded 2.9 m before it was hit,
    README), where the crossing angle's closed form says 2.2 m."""
    from ocbf_traffic.cosim.runner import geometry_of
    from ocbf_traffic.scenario.config import load_scenario

    g = geometry_of(load_scenario(str(ROOT / "scenarios/city.toml"), []))
    cp = next(c for c in g.paths["D2C2_C2C1"].conflict_points
              if c.cp_id == "cross::C2_16_2|:C2_21_0")
    assert cp.clearance_m == pytest.approx(3.7, abs=0.2)


def test_lane_positions_agree_with_sumolib():
    """LaneShapes.place against sumolib's own shape walk (positions along the shape, SUMO's
    lane lengths scaled to it) on every lane of the three networks."""
    import sumolib
    from sumolib.geomhelper import positionAtShapeOffset

    from ocbf_traffic.scenario.networks import net_file as default_net_file
    from ocbf_traffic.sim.geometry import lane_shapes

    rng = np.random.default_rng(1)
    for name in ("merging", "roundabout", "intersection"):
        f = default_net_file(name)
        shapes = lane_shapes(f)
        net = sumolib.net.readNet(str(f), withInternal=True)
        lanes = list(shapes.shapes)
        pick = [lanes[i] for i in rng.integers(0, len(lanes), 200)]
        pos = np.array([rng.uniform(0, net.getLane(ln).getLength()) for ln in pick])
        x, y, _ = shapes.place(pick, pos)
        for ln, p, xi, yi in zip(pick, pos, x, y, strict=True):
            lane = net.getLane(ln)
            shape = lane.getShape()
            length = sum(np.hypot(b[0] - a[0], b[1] - a[1])
                         for a, b in zip(shape, shape[1:], strict=False))
            want = positionAtShapeOffset(shape, p * length / lane.getLength())
            assert np.hypot(xi - want[0], yi - want[1]) < 1e-6, (name, ln, p)
