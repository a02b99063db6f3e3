"""Real junctions (the RESCO maps in ../shared/nets/resco, read from there or from
$OCBF_RESCO_DIR; never copied into the project): the control zone's geometry where real
junctions made it go wrong, the view past a path's blind end, and what counts as crossed."""

from __future__ import annotations

import pytest
import sumolib

from tests.conftest import RESCO, needs_maps


@needs_maps
def test_a_junction_just_upstream_joins_the_cz():
    """ingolstadt21's junction 30503246: one approach is 0.2 m long, as junction 1840464316i
    (movements that leave the CZ) lies just upstream. That junction joins the CZ, and so
    does the next one that leaves an approach of 3.4 m, until every approach is at least a
    vehicle long; a CZ that needs no join is left as asked."""
    from ocbf_traffic.sim.geometry import load_geometry

    net = RESCO / "ingolstadt21" / "ingolstadt21.net.xml"
    g = load_geometry(net, ["30503246"], 150.0, 50.0, min_approach_m=5.0)
    assert g.zone.junctions == ("30503246", "1840464316i", "311487344")
    assert min(a.length_m for a in g.zone.approaches) >= 5.0
    assert g.zone.signals == ("30503246",)
    g = load_geometry(RESCO / "cologne3" / "cologne3.net.xml", ["360086"], 150.0, 50.0,
                      min_approach_m=5.0)
    assert g.zone.junctions == ("360086",)


@needs_maps
def test_a_junction_that_leaves_no_room_to_stop_joins_the_cz():
    """ingolstadt7's cluster_cluster_1833965782...: approaches of 10.1 m and 26.8 m (at
    13.9 m/s, 32 m to stop at 3 m/s^2) between it and junctions upstream whose movements
    leave the CZ. CAVs came on at 13.8 m/s and could not yield at the stop line (4
    colliding pairs, a lateral margin of -25.9 m). With the stopping distance as the
    approaches' floor, both upstream junctions join; the approach that ends with the
    network stays as it is."""
    from ocbf_traffic.sim.geometry import load_geometry

    net = RESCO / "ingolstadt7" / "ingolstadt7.net.xml"
    j = "cluster_cluster_1833965782_cluster_32564118_371775504_cluster_1833965806_371781950"
    g = load_geometry(net, [j], 150.0, 50.0, min_approach_m=5.0)
    assert g.zone.junctions == (j,)
    assert min(a.length_m for a in g.zone.approaches) == pytest.approx(10.07, abs=0.01)
    g = load_geometry(net, [j], 150.0, 50.0, min_approach_m=5.0, stop_decel=3.0)
    assert set(g.zone.junctions) == {j, "1205464844", "cluster_1833965795_1833965819"}
    for a in g.zone.approaches:
        v = 13.89  # every approach lane's speed limit here
        assert a.length_m >= v * v / 6.0 or a.shortened == "the network ends"


def test_beyond_the_blind_end_of_a_path():
    """Where a map's exit edge ends short of cz.exit_length_m, the vehicles past its end are
    on no path: a CAV near that end asks SUMO for its leader, which is placed on the CAV's
    path (its last lane) for the step, if it is off every path's lanes and past that end,
    whatever path it left by (two paths can end in the same short exit edge)."""
    import numpy as np

    from ocbf_traffic.sim.traffic import beyond_queries, see_beyond

    blind = np.array([180.0, np.inf])
    x = np.array([150.0, 50.0, 150.0, 150.0, np.nan, np.nan, np.nan, 190.0])
    v = np.array([13.0, 13.0, 13.0, 13.0, 0.0, 0.0, 0.0, 0.0])
    path = np.array([0, 0, 1, 0, -1, 1, 0, 1])
    cav = np.array([True, True, True, False, True, True, True, False])
    q, dist = beyond_queries(x, v, path, cav, blind, 1.8, 3.0)
    # only the CAV whose reaction and braking distance reaches past its path's end
    assert q.tolist() == [0]
    assert dist[0] == pytest.approx(30.0 + 1.8 * 13.0 + 13.0**2 / 6.0 + 10.0)
    lane = np.array([3, 3, 7, 3, 9, 9, 9, 7])
    last_lane = np.array([5, 8])
    for j, ahead, placed in ((4, 40.0, True),    # on no path: placed
                             (5, 40.0, True),    # left by another path: placed
                             (6, 40.0, True),    # of the same path, past its end
                             (4, 20.0, False),   # before the end: not the blind part
                             (3, 40.0, False),   # on a path (x known): as it is
                             (7, 40.0, False)):  # on a path, exactly where the gap says
        p, ln, xx = path.copy(), lane.copy(), x.copy()
        got = see_beyond(p, ln, xx, np.array([0]), np.array([j]), np.array([ahead]),
                         last_lane, blind)
        # what was placed is said: a vehicle on its own path whose x the gap matches
        # (ingolstadt7: a CAV queued behind another) is not, and keeps SUMO's speed
        assert got.tolist() == [placed]
        assert (xx[j] == 150.0 + ahead) == (placed or j == 7)
        assert np.isfinite(xx[j]) == (placed or np.isfinite(x[j]))
        if placed:
            assert (p[j], ln[j], xx[j]) == (0, 5, 150.0 + ahead)


def test_a_vehicle_that_appears_past_a_conflict_point_never_crossed_it():
    """SUMO inserts vehicles on exit edges, past the CPs of the paths through them: such a
    vehicle is nobody's predecessor at those CPs (it never crossed them), so a crossing
    vehicle's margin there does not count it. Seen from before the CP, it does."""
    import numpy as np

    from ocbf_traffic.sim.traffic import PathTable, margins
    from tests.oracles import builtin_geometry

    tb = PathTable.from_geometry(builtin_geometry("intersection", 100.0, 50.0))
    # two paths of different branches at one CP: j 6 m past it, i 12 m before it
    p_i, k_i = next((p, k) for p in range(len(tb.names)) for k in range(tb.cps.count[p]))
    cp = tb.cps.index[p_i, k_i]
    p_j, k_j = next((q, k) for q in range(len(tb.names)) for k in range(tb.cps.count[q])
                    if tb.cps.index[q, k] == cp and tb.cps.branch[q, k] != tb.cps.branch[p_i, k_i])
    path = np.array([p_i, p_j])
    x = np.array([tb.cps.dist[p_i, k_i] - 12.0, tb.cps.dist[p_j, k_j] + 6.0])
    off = tb.lanes.offsets
    lane = np.array([int(np.nanargmax(np.where(off[p, :-1] <= xx, off[p, :-1], -np.inf)))
                     for p, xx in zip(path, x, strict=True)])
    lane_pos = x - tb.lanes.locate[path, lane]
    v = np.array([10.0, 10.0])

    def b_lat_of_i(first_x):
        _, rows, b = margins(tb, path, lane, lane_pos, x, v, np.arange(2), np.arange(2),
                             1.8, 7.5, True, first_x)
        r = np.flatnonzero((rows.veh == 0) & (rows.cp == cp))[0]
        return b[r]

    seen_before = b_lat_of_i(np.array([0.0, 0.0]))
    assert np.isfinite(seen_before) and seen_before < 0  # 18 m apart at 10 m/s
    assert np.isnan(b_lat_of_i(np.array([0.0, x[1]])))   # it appeared there
    assert np.isfinite(b_lat_of_i(np.array([0.0, x[1] - 6.5])))  # seen before the CP


def _sumo_contacts(geom, standing: str, crossing: str, cp_id: str, before: float) -> int:
    """SUMO's junction collisions when a car stands on path ``standing`` with its front
    ``before`` metres before the crossing ``cp_id`` and another drives along ``crossing``
    through it at 1 m/s (0.1 m a step: SUMO checks at steps)."""
    import libsumo

    from ocbf_traffic.sim.session import sumo_binary

    pa, pb = geom.paths[standing], geom.paths[crossing]
    x = next(c for c in pa.conflict_points if c.cp_id == cp_id).distance_m - before
    lane = max((ln for ln in pa.lane_sequence if pa.lane_offsets[ln] <= x),
               key=lambda ln: pa.lane_offsets[ln])
    first = sumolib.net.readNet(str(geom.net_file)).getEdge(pb.route_edges[0])
    libsumo.start([sumo_binary(), "-n", str(geom.net_file), "--step-length", "0.1",
                   "--collision.check-junctions", "true", "--collision.action", "warn",
                   "--collision.mingap-factor", "0", "--time-to-teleport", "-1",
                   "--no-step-log", "true", "--no-warnings", "true"])
    try:
        v = libsumo.vehicle
        libsumo.route.add("ra", list(pa.route_edges))
        libsumo.route.add("rb", list(pb.route_edges))
        v.add("a", "ra", departSpeed="0")
        v.add("b", "rb", departSpeed="0", departPos=str(max(first.getLength() - 40.0, 0.0)))
        libsumo.simulationStep()
        v.moveTo("a", lane, x - pa.lane_offsets[lane])
        for i, speed in (("a", 0.0), ("b", 1.0)):
            v.setSpeedMode(i, 0)
            v.setSpeed(i, speed)
        hits = 0
        for _ in range(1500):
            libsumo.simulationStep()
            hits += len(libsumo.simulation.getCollisions())
        return hits
    finally:
        libsumo.close()


@needs_maps
def test_a_crossings_area_is_where_sumo_finds_the_bodies_touching():
    """cologne8 247379907: the left-turner that stood 2.5 m before its crossing and was hit
    (the front edge square to the lane said 2.0 m): SUMO finds contact there, and none with
    the car standing at the edge of the area the bodies give (the CP's clearance)."""
    from ocbf_traffic.sim.geometry import load_geometry

    g = load_geometry(RESCO / "cologne8" / "cologne8.net.xml", ["247379907"], 150.0, 50.0)
    standing, crossing = "-22917421#14_186623965#17", "186623965#15_22917421#5"
    cp = "cross::247379907_20_0|:247379907_22_0"
    clear = next(c for c in g.paths[standing].conflict_points if c.cp_id == cp).clearance_m
    assert clear > 2.5
    assert _sumo_contacts(g, standing, crossing, cp, 2.5) > 0
    assert _sumo_contacts(g, standing, crossing, cp, clear) == 0


@needs_maps
def test_a_u_turn_is_a_path():
    """cologne8 `cluster_1098574052…`: SUMO's drivers turn round there (the connection
    `-28675510#11` -> `28675510#7` through `:…_15_0`). Left out, such a driver stood in the
    junction on no path, unseen, and CAVs turning left from the same lane drove into it: it
    is a path, with the left turn it shares its lane with as its split partner."""
    from ocbf_traffic.sim.geometry import load_geometry

    j = "cluster_1098574052_1098574061_247379905"
    g = load_geometry(RESCO / "cologne8" / "cologne8.net.xml", [j], 150.0, 50.0)
    u = f":{j}_15_0"
    turns = [n for n, p in g.paths.items() if u in p.lane_sequence]
    assert turns and g.zone.loops == 0
    p = g.paths[turns[0]]
    assert p.entry_edge == "-28675510#11" and p.exit_edge == "28675510#7"


@needs_maps
def test_a_merges_area_reaches_where_the_bodies_touch():
    """ingolstadt21 `243641585` (with `cluster_1840209209_268417350` joined): two CAVs met
    on the cluster's internal lanes with their fronts 10.2 and 8.1 m before the merge point,
    outside the 7.6 m at which the centrelines are a car's width apart. The merge's area is
    where the bodies first touch (SUMO's rectangles about the chord): beyond both."""
    from ocbf_traffic.sim.geometry import load_geometry, merge_clearance

    g = load_geometry(RESCO / "ingolstadt21" / "ingolstadt21.net.xml",
                      ["243641585", "cluster_1840209209_268417350"], 150.0, 50.0)
    a, b = g.paths["-201201945#0_201201950#0"], g.paths["176550249#4_2_201201950#0_2"]
    cp = "merge:201201950#0_2"
    (ca,) = [c for c in a.conflict_points if c.cp_id == cp]
    (cb,) = [c for c in b.conflict_points if c.cp_id == cp]
    assert ca.clearance_m == cb.clearance_m > 10.2
    la, lb = a.lane_sequence[a.lane_sequence.index(ca.lane) - 1], b.lane_sequence[-2]
    net = sumolib.net.readNet(str(RESCO / "ingolstadt21" / "ingolstadt21.net.xml"),
                              withInternal=True)
    sa, sb = net.getLane(la), net.getLane(lb)
    centre = merge_clearance(sa.getShape(), sa.getLength(), sb.getShape(), sb.getLength())
    assert 7.0 < centre < 8.1


@needs_maps
@pytest.mark.parametrize("name", ["cologne3", "ingolstadt7"])
def test_signalised_junctions_each_their_zone(name):
    """``cz.junctions = "signalised"`` asks for every signalised junction of the map. The
    zones are the classes of CZ junctions that a path crosses together: every path is in
    exactly one zone, its CZ junctions are that zone's, and each zone is labelled by its
    first signalised junction, holding the junctions that joined it."""
    from ocbf_traffic.sim.geometry import load_geometry, signalised_junctions

    net = RESCO / name / f"{name}.net.xml"
    g = load_geometry(net, ["signalised"], 150.0, 50.0, min_approach_m=5.0, stop_decel=3.0)
    signals = signalised_junctions(net)
    assert set(signals) <= set(g.zone.junctions)
    assert [z.label for z in g.zones] == sorted(z.label for z in g.zones)
    assert {z.label for z in g.zones} <= set(signals)
    assert sorted(p for z in g.zones for p in z.paths) == sorted(g.paths)
    owner = {j: z.label for z in g.zones for j in z.junctions}
    assert sorted(owner) == sorted(g.zone.junctions)  # every CZ junction in one zone
    for z in g.zones:
        for p in z.paths:
            assert {owner[j] for j, _ in g.paths[p].junctions if j in owner} == {z.label}
    # two signalised junctions a path links are one zone (cologne3: none; ingolstadt7: the
    # clusters of its corridor)
    assert len(g.zones) == {"cologne3": 3, "ingolstadt7": 3}[name]


@needs_maps
def test_zones_that_would_overlap_are_one():
    """ingolstadt7: the 22 m exit lanes of cluster_1041665625...'s zone are the entry lanes
    of cluster_306484187...'s (its approach walks back through junction 1200363973, whose
    every movement leads on into it). Split, a CAV leaving the first zone was blind to the
    queue of the second just ahead (49 colliding pairs in a whole-map run); so the junction
    between them joins and the two are one zone whose paths run through both clusters. No
    lane position is then in two zones."""
    from ocbf_traffic.sim.geometry import load_geometry

    net = RESCO / "ingolstadt7" / "ingolstadt7.net.xml"
    g = load_geometry(net, ["signalised"], 150.0, 50.0, min_approach_m=5.0, stop_decel=3.0)
    a = "cluster_1041665625_cluster_1387938793_1387938796_cluster_1757124361_1757124367_32564126"
    b = next(j for j in g.zone.junctions if j.startswith("cluster_306484187"))
    zone = next(z for z in g.zones if a in z.junctions)
    assert b in zone.junctions and "1200363973" in zone.junctions
    assert any({a, b} <= {j for j, _ in g.paths[n].junctions} for n in zone.paths)
    assert len(g.zones) == 3
    net_lanes = sumolib.net.readNet(str(net), withInternal=True)
    zone_of = {p: z.label for z in g.zones for p in z.paths}
    span: dict[str, dict[str, list[float]]] = {}  # lane -> zone -> [from, to] on the lane
    for name, pg in g.paths.items():
        for ln, off in pg.lane_offsets.items():
            length = net_lanes.getLane(ln).getLength()
            lo, hi = max(0.0, -off), min(length, pg.exit_distance_m - off)
            if hi > lo:
                s = span.setdefault(ln, {}).setdefault(zone_of[name], [lo, hi])
                s[0], s[1] = min(s[0], lo), max(s[1], hi)
    for zs in span.values():
        if len(zs) > 1:
            (_, a1), (b0, _) = sorted(zs.values())
            assert a1 <= b0 + 1e-9
    # one zone alone is as it was: nothing joins it
    one = load_geometry(net, [a], 150.0, 50.0, min_approach_m=5.0, stop_decel=3.0)
    assert b not in one.zone.junctions


def test_junction_keywords_on_a_net_without_signals(tmp_path):
    """``"all"`` is every junction with conflicting movements; ``"signalised"`` on a net
    without a traffic light is a one-line error that says what else to ask for."""
    from ocbf_traffic.errors import UserError
    from ocbf_traffic.paths import NETWORKS_DIR
    from ocbf_traffic.sim.geometry import load_geometry

    net = NETWORKS_DIR / "intersection" / "intersection.net.xml"
    g = load_geometry(net, ["all"], 100.0, 20.0)
    assert [z.label for z in g.zones] == list(g.zone.junctions)
    with pytest.raises(UserError, match="no signalised junction") as e:
        load_geometry(net, ["signalised"], 100.0, 20.0)
    assert "\n" not in str(e.value) and "junctions with conflicts: " in str(e.value)


@needs_maps
def test_a_zone_of_its_own_length():
    """``cz.junction_length_m`` / ``cz.junction_exit_length_m``: the approaches into a
    junction, and the CZ into the edges out of it, reach as far as that junction's own
    figure; the other junctions keep ``cz.length_m`` and ``cz.exit_length_m``. A key that
    is not a CZ junction asked for is a one-line error that lists them."""
    import sumolib as sl

    from ocbf_traffic.errors import UserError
    from ocbf_traffic.sim.geometry import load_geometry

    net_file = RESCO / "cologne3" / "cologne3.net.xml"
    net = sl.net.readNet(str(net_file))
    g = load_geometry(net_file, ["360082", "360086"], 150.0, 50.0, min_approach_m=5.0,
                      lengths={"360082": 250.0}, exit_lengths={"360086": 20.0})
    into = {a.stop_lane: net.getLane(a.stop_lane).getEdge().getToNode().getID()
            for a in g.zone.approaches}
    for a in g.zone.approaches:
        cap = 250.0 if into[a.stop_lane] == "360082" else 150.0
        assert a.length_m <= cap + 1e-6
        assert a.shortened or a.length_m == pytest.approx(cap)
    assert any(a.length_m > 150.0 for a in g.zone.approaches)  # one that reaches 250 m
    for lane, length, _ in g.zone.exits:
        leaves = net.getLane(lane).getEdge().getFromNode().getID()
        cap = 20.0 if leaves == "360086" else 50.0
        assert length == pytest.approx(min(cap, net.getLane(lane).getLength()))
    with pytest.raises(UserError, match="'X' is not a CZ junction asked for") as e:
        load_geometry(net_file, ["360082"], 150.0, 50.0, lengths={"X": 100.0})
    assert "\n" not in str(e.value) and "360082" in str(e.value)


#: ingolstadt7's joined cluster: its exit 104010460#1 (10.7 m) leads back into it by
#: junction 1200363932, and the approach that begins there starts on that exit lane.
C306 = ("cluster_306484187_cluster_1200363791_1200363826_1200363834_1200363898_1200363927_"
        "1200363938_1200363947_1200364074_1200364103_1507566554_1507566556_255882157_306484190")


def _c306():
    from ocbf_traffic.sim.geometry import load_geometry
    from ocbf_traffic.sim.traffic import PathTable

    g = load_geometry(RESCO / "ingolstadt7" / "ingolstadt7.net.xml", [C306], 150.0, 50.0,
                      min_approach_m=5.0, stop_decel=3.0)
    return g, PathTable.from_geometry(g)


@needs_maps
def test_a_path_that_ends_where_another_begins_sees_its_leaders_on_it():
    """ingolstadt7's cluster: a path ends on 104010460#1_1 (the edge ends 10.7 m on), where
    the paths back into the cluster begin. A CAV on its way there came onto them 9 m behind
    a vehicle at 5 m/s, -7.4 m inside its safe distance, as it never saw it. Its rear-end
    leaders are now also looked for on the lanes those paths all take next, at the x they
    have seen from its own path (the lane lengths of the net)."""
    import numpy as np

    from ocbf_traffic.sim.traffic import lanes_after, rear_end_leaders

    g, tb = _c306()
    a = g.paths["104010475#0_2_104010460#1_1"]
    nxt = [p for p in g.paths.values() if p.lane_sequence[0] == a.lane_sequence[-1]]
    assert nxt
    after = lanes_after(g, a)
    net = sumolib.net.readNet(str(RESCO / "ingolstadt7" / "ingolstadt7.net.xml"),
                              withInternal=True)
    # the lanes they all take, each starting where the one before it ends
    expect, x = [], a.lane_offsets[a.lane_sequence[-1]]
    for ln in nxt[0].lane_sequence:
        if ln == a.lane_sequence[-1]:
            x += net.getLane(ln).getLength()
            continue
        if not all(ln in p.lane_offsets for p in nxt):
            break
        expect.append((ln, x))
        x += net.getLane(ln).getLength()
    assert [ln for ln, _ in after] == [ln for ln, _ in expect]
    assert [x for _, x in after] == pytest.approx([x for _, x in expect], abs=0.05)
    # a follower on the exit lane, a vehicle of the next path 5 m into the first of those
    first, x_first = after[0]
    b = nxt[0]
    follower_x = a.exit_distance_m - 2.0
    lane = np.array([tb.lane_code[a.lane_sequence[-1]], tb.lane_code[first]])
    lane_pos = np.array([follower_x - a.lane_offsets[a.lane_sequence[-1]], 5.0])
    path = np.array([tb.code[a.name], tb.code[b.name]])
    x = np.array([follower_x, b.lane_offsets[first] + 5.0])
    leader, gap = rear_end_leaders(tb, path, lane, lane_pos, x, np.array([0]))
    assert leader.tolist() == [1]
    assert gap[0] == pytest.approx(x_first + 5.0 - follower_x)
    # without a path beginning on its exit lane, a path looks along its own lanes only
    alone = [p for p in g.paths.values()
             if not any(q.lane_sequence[0] == p.lane_sequence[-1] for q in g.paths.values())]
    assert alone and all(lanes_after(g, p) == [] for p in alone)


@needs_maps
def test_straight_on_into_a_path_that_begins_where_the_last_ended_is_a_pass_back():
    """A route through the cluster, out by 104010460#1 and back in: the vehicle never leaves
    the CZ's lanes, yet its route passes the zone again. It is a pass back (SUMO's, counted,
    told once), not another connection through the same junction."""
    import numpy as np

    from ocbf_traffic.sim.traffic import RouteMatcher

    g, tb = _c306()
    a = g.paths["104010475#0_2_104010460#1_1"]
    b = next(p for p in g.paths.values() if p.lane_sequence[0] == a.lane_sequence[-1])
    route = a.route_edges + b.route_edges[1:]
    m = RouteMatcher(g, tb, [route], is_cav=np.array([True]))
    path = np.full(1, -1, dtype=np.int64)
    veh = np.array([0])

    def step(lane_id: str, pos: float, edge_index: int) -> float:
        x, _ = m.update(veh, np.array([tb.lane_code[lane_id]]), np.array([pos]), path,
                        lambda i: (), lambda i: edge_index)
        return float(x[0])

    assert step(a.entry_lane, a.entry_pos_m + 1.0, 0) == pytest.approx(1.0)
    assert path[0] == tb.code[a.name]
    last = a.lane_sequence[-1]
    step(last, 1.0, len(a.route_edges) - 1)
    assert m.passes_back() == []
    inner = b.lane_sequence[1]
    x = step(inner, 1.0, len(a.route_edges) - 1)
    assert path[0] == tb.code[b.name] and x == pytest.approx(b.lane_offsets[inner] + 1.0)
    assert m.passes_back() == [0] and m.passes_back() == []
    assert m.totals()["reentries"] == 1 and m.totals()["path_switches"] == 0


@needs_maps
def test_a_path_fits_a_route_only_if_its_exit_lane_leads_on_where_it_ends_in_the_cz():
    """201963535 leaves the cluster and ends 17 m on; only its lane 1 turns right. A CAV
    came in on lane 2 bound right: its path fitted every edge of the zone, it could not
    change lanes under OCBF, and it stood at the end of lane 2 for 495 s ("no connection to
    the next edge"). Its lane's paths now do not fit that route (a lane mismatch, re-routed
    by the OCBF arm); a route straight on fits them, and so do both for SUMO's drivers, who
    change lanes where they need to."""
    import numpy as np

    from ocbf_traffic.sim.traffic import RouteMatcher

    g, tb = _c306()
    p = g.paths["285716192#0_2_201963535_2"]
    net = sumolib.net.readNet(str(RESCO / "ingolstadt7" / "ingolstadt7.net.xml"))
    onward = {c.getTo().getID() for c in net.getLane(p.exit_lane).getOutgoing()}
    assert set(g.onward_edges[p.exit_lane]) == onward
    right = [e.getID() for e in net.getEdge("201963535").getOutgoing()
             if e.getID() not in onward]
    assert right
    for after, cav, mismatch in ((right[0], True, True), (sorted(onward)[0], True, False),
                                 (right[0], False, False)):
        route = p.route_edges + (after,)
        m = RouteMatcher(g, tb, [route], is_cav=np.array([cav]))
        path = np.full(1, -1, dtype=np.int64)
        _, mismatched = m.update(np.array([0]), np.array([tb.lane_code[p.entry_lane]]),
                                 np.array([p.entry_pos_m + 0.5]), path, lambda i: (),
                                 lambda i: 0)
        assert (mismatched == [0]) == mismatch
        assert path[0] == tb.code[p.name]  # its lane's path either way (re-routed if not)
