"""The geometry of junctions nobody here drew (built with SUMO's own tools), against
SUMO's own description of them: movements, foes, upstream merges, clusters."""

from __future__ import annotations

import itertools

import pytest
import sumolib

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.junctions import Junction
from ocbf_traffic.sim.geometry import _segment_intersections, conflict_junctions, load_geometry


def _geometry(j: Junction):
    return load_geometry(j.net_file, j.junctions, j.cz_length_m, 50.0, name=j.name)


@pytest.mark.parametrize("name", ["t", "merge_upstream", "cross2", "spider5", "cluster"])
def test_paths_are_the_junctions_movements(junctions: dict[str, Junction], name: str) -> None:
    """One CZ junction: the paths' (approach lane, exit lane) pairs are exactly SUMO's
    passenger connections from the junction's approach lanes, and each path
    is a chain of SUMO connections."""
    j = junctions[name]
    g = _geometry(j)
    net = sumolib.net.readNet(str(j.net_file), withInternal=True)
    (jid,) = j.junctions
    conns = {(c.getFromLane().getID(), c.getToLane().getID())
             for c in net.getNode(jid).getConnections()
             if not c.getFromLane().getID().startswith(":")
             and c.getFromLane().allows("passenger")}
    ours = set()
    for p in g.paths.values():
        normal = [ln for ln in p.lane_sequence if not ln.startswith(":")]
        ours.add((normal[-2], normal[-1]))
        for a, b in zip(p.lane_sequence, p.lane_sequence[1:], strict=False):
            assert b in {c.getViaLaneID() or c.getToLane().getID()
                         for c in net.getLane(a).getOutgoing()}, (p.name, a, b)
        stop = next(a for a in g.zone.approaches if a.stop_lane == normal[-2])
        assert p.junction_entry_m == pytest.approx(stop.length_m, abs=1e-6)
    assert ours == conns
    assert len(set(g.paths)) == len(g.paths)


@pytest.mark.parametrize("name", ["t", "merge_upstream", "cross2", "cluster"])
def test_conflict_points_are_sumo_foes(junctions: dict[str, Junction], name: str) -> None:
    """Two movements share a CP only where SUMO's right-of-way logic makes them foes; the
    foes without a CP are movements into two different lanes of one edge whose internal
    lanes do not cross (side by side, no conflict point to order)."""
    j = junctions[name]
    g = _geometry(j)
    net = sumolib.net.readNet(str(j.net_file), withInternal=True)
    (jid,) = j.junctions
    node = net.getNode(jid)
    links = {c.getJunctionIndex(): c for c in node.getConnections()
             if not c.getFromLane().getID().startswith(":") and c.getJunctionIndex() >= 0}
    via = {i: c.getViaLaneID() for i, c in links.items()}
    paths_of = {i: {n for n, p in g.paths.items() if via[i] in p.lane_sequence} for i in links}
    ours = set()
    at = {c.cp_id for p in g.paths.values() for c in p.conflict_points if c.junction == jid}
    for cp, members in g.conflict_partners.items():
        if cp not in at:  # an upstream merge belongs to its own junction
            continue
        names = {n for n, _ in members}
        for a, b in itertools.combinations(sorted(links), 2):
            if paths_of[a] & names and paths_of[b] & names and not paths_of[a] & paths_of[b]:
                ours.add(frozenset((a, b)))
    sumo = {frozenset((a, b)) for a, b in itertools.combinations(sorted(links), 2)
            if node.areFoes(a, b)}
    assert ours and ours <= sumo
    for pair in sumo - ours:
        a, b = sorted(pair)
        ca, cb = links[a], links[b]
        assert ca.getTo() == cb.getTo() and ca.getToLane() != cb.getToLane(), (via[a], via[b])
        sa = [(x, y) for x, y, *_ in net.getLane(via[a]).getShape()]
        sb = [(x, y) for x, y, *_ in net.getLane(via[b]).getShape()]
        assert not _segment_intersections(sa, sb)


def test_upstream_merge_is_part_of_the_cz(junctions: dict[str, Junction]) -> None:
    """A merge node 60 m upstream: the CZ goes on through it on both branches (L = 150 m from
    the stop line on each) and its merging point is a CP of the paths of both branches."""
    g = _geometry(junctions["merge_upstream"])
    net = sumolib.net.readNet(str(junctions["merge_upstream"].net_file), withInternal=True)
    west = [a for a in g.zone.approaches if a.stop_lane == "MC_0"]
    assert {a.lane for a in west} == {"W1M_0", "W2M_0"}
    for a in west:
        p = next(p for p in g.paths.values() if p.entry_lane == a.lane)
        by_hand = (net.getLane(a.lane).getLength() - a.entry_pos_m
                   + sum(net.getLane(ln).getLength() for ln in p.lane_sequence[1:-1]
                         if ln.startswith(":M_")) + net.getLane("MC_0").getLength())
        assert by_hand == pytest.approx(150.0, abs=1e-6) and not a.shortened
    merge = g.conflict_partners["merge:MC_0"]
    assert {n.split("_")[0] for n, _ in merge} == {"W1M", "W2M"}


def test_two_junction_cz_and_shortened_approaches(junctions: dict[str, Junction]) -> None:
    """``pair``: paths through both junctions; the approaches that start at a junction whose
    other movements leave the CZ are shortened there and say why; two candidates without
    cz.junctions is an error listing them."""
    j = junctions["pair"]
    g = _geometry(j)
    both = [p for p in g.paths.values() if {"B1", "C1"} <= {jn for jn, _ in p.junctions}]
    assert both and all(len(p.junctions) == 2 for p in both)
    short = [a for a in g.zone.approaches if a.shortened]
    assert short and all("movements that do not lead into the CZ" in a.shortened
                         for a in short)
    assert all(a.length_m < j.cz_length_m for a in short)
    cands = conflict_junctions(sumolib.net.readNet(str(j.net_file), withInternal=True))
    with pytest.raises(UserError, match="set cz.junctions to some of " + ", ".join(cands)):
        load_geometry(j.net_file, (), 100.0)


def test_joined_cluster_and_two_lane_roundabout(junctions: dict[str, Junction]) -> None:
    cluster = _geometry(junctions["cluster"])
    assert cluster.zone.junctions[0].startswith("cluster_")
    assert {cp.split(":")[0] for cp in cluster.conflict_partners} == {"merge", "cross"}
    ring = _geometry(junctions["roundabout2"])
    # 4 arms x 2 lanes x 3 exits; the way back out of the same arm passes its ring node
    # twice (each arm meets the ring at one node): left out, a lane route through a CZ
    # junction twice
    assert len(ring.paths) == 24 and ring.zone.loops == 8
    for p in ring.paths.values():
        lane = p.entry_lane[-1]
        assert all(ln.endswith("_" + lane) for ln in p.lane_sequence
                   if not ln.startswith(":"))  # each keeps its lane through the ring
