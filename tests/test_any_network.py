"""OCBF on networks nobody here drew: junctions built with SUMO's own tools, route files,
signals, lane mismatches, ``inspect``, and the errors a user's files can produce."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumolib

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import scenario_from_dict
from ocbf_traffic.scenario.junctions import BUILDERS, Junction, build
from ocbf_traffic.sim.geometry import _segment_intersections, conflict_junctions, load_geometry
from tests.conftest import cli, same_vehicles

#: The test suite of junctions (``city`` is the signalised one of the route-file tests).
SUITE = [n for n in BUILDERS if n != "city"]


@pytest.fixture(scope="module")
def junctions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Junction]:
    root = tmp_path_factory.mktemp("junctions")
    return {n: build(n, root) for n in BUILDERS}


def _geometry(j: Junction):
    return load_geometry(j.net_file, j.junctions, j.cz_length_m, 50.0, name=j.name)


def _scenario(j: Junction, controller: str = "ocbf", **extra) -> dict:
    g = _geometry(j)
    return {"network": str(j.net_file), "controller": controller, "duration": 600.0,
            "cz": {"junctions": list(j.junctions), "length_m": j.cz_length_m},
            # moderate: about 700 veh/h over all movements, at most 100 per movement
            "demand": {"flows": {"*": min(100.0, 700.0 / len(g.paths))},
                       "speed_min_mps": 8.0, "speed_max_mps": 12.0}, **extra}


# --- the geometry, against SUMO's own description of the junctions ---------------------------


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


# --- 600 s on each junction -----------------------------------------------------------------


@pytest.mark.parametrize("name", SUITE)
def test_ocbf_runs_600_s_safely_on_each_junction(junctions: dict[str, Junction], name: str,
                                                 tmp_path: Path) -> None:
    j = junctions[name]
    sc = scenario_from_dict(_scenario(j), name, name)
    s = run(sc, tmp_path)
    assert s["status"] == "completed" and s["vehicles_entered"] > 80
    assert s["collisions"] == 0 and s["teleports"] == 0
    assert s["min_rear_end_margin_m"] >= -0.05
    assert s["min_lateral_margin_at_cp_m"] >= -0.05
    assert s["infeasible_fraction"] < 1e-3
    assert s["stuck_at_end"] == 0  # no deadlock: every vehicle in the CZ still moves
    v = pd.read_parquet(tmp_path / "vehicles.parquet")
    assert (v["exit_time_s"].notna().sum() + s["vehicles_in_cz_at_end"]) == len(v)


# --- route files and signals ----------------------------------------------------------------

CITY_FLOWS = [("we", "A2B2", "D2E2", 500), ("ew", "E2D2", "B2A2", 500),
              ("sn", "C0C1", "C3C4", 350), ("ns", "C4C3", "C1C0", 350),
              ("wn", "A2B2", "C3C4", 100), ("ws", "A2B2", "C1C0", 100),
              ("en", "E2D2", "C3C4", 100), ("es", "E2D2", "C1C0", 100),
              ("sw", "C0C1", "B2A2", 80), ("ne", "C4C3", "D2E2", 80)]


def _city_routes(folder: Path, extra: str = "") -> Path:
    lines = ["<routes>"] + [
        f'  <flow id="{i}" begin="0" end="3600" vehsPerHour="{q}" from="{a}" to="{b}" '
        'departLane="best" departSpeed="max"/>' for i, a, b, q in CITY_FLOWS] + [extra,
                                                                                 "</routes>"]
    path = folder / "city.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def city_runs(junctions: dict[str, Junction], tmp_path_factory) -> dict[str, Path]:
    """The signalised junction, vehicles from a route file, 300 s: OCBF (signals off), SUMO
    keeping its signals, SUMO with the signals off."""
    root = tmp_path_factory.mktemp("city")
    j = junctions["city"]
    routes = _city_routes(root)
    out = {}
    for arm, controller, signals in (("ocbf", "ocbf", "keep"), ("keep", "sumo", "keep"),
                                     ("off", "sumo", "off")):
        sc = scenario_from_dict({
            "network": str(j.net_file), "controller": controller, "duration": 300.0,
            "cz": {"junctions": ["C2"], "length_m": 300.0},
            "demand": {"routes": str(routes)}, "baseline": {"signals": signals}}, "city", "city")
        run(sc, root / arm)
        out[arm] = root / arm
    return out


def test_route_file_signalised_junction_three_arms(city_runs: dict[str, Path]) -> None:
    s = {a: pd.read_parquet(p / "summary.parquet").iloc[0] for a, p in city_runs.items()}
    routes = {a: same_vehicles((p / "routes.rou.xml").read_text())
              for a, p in city_runs.items()}
    assert routes["ocbf"] == routes["keep"] == routes["off"]  # the same vehicles
    assert "<flow" not in routes["ocbf"] and routes["ocbf"].count("<vehicle ") > 150
    meta = json.loads((city_runs["ocbf"] / "run.json").read_text())
    assert meta["cz"]["signals"] == ["C2"] and meta["config"]["demand"]["routes"]
    o = s["ocbf"]
    assert o["demand_source"] == "routes" and o["vehicles_entered"] > 150
    assert o["collisions"] == 0 and o["stuck_at_end"] == 0
    assert o["min_lateral_margin_at_cp_m"] >= -0.05 and o["infeasible_fraction"] < 1e-3
    assert o["entered_unsafe"] == 0 and o["min_rear_end_margin_m"] >= -0.05
    assert o["path_switches"] == 0  # SUMO drove the lanes the matcher foresaw
    # the signals stop vehicles in the SUMO arm that keeps them: slower than without them,
    # and OCBF (signal-free) faster than both
    assert o["mean_travel_time_s"] < s["off"]["mean_travel_time_s"] < s["keep"][
        "mean_travel_time_s"]
    steps = pd.read_parquet(city_runs["keep"] / "steps.parquet", columns=["speed_mps"])
    assert (steps["speed_mps"] < 0.1).mean() > 0.05  # queues at red
    ocbf_steps = pd.read_parquet(city_runs["ocbf"] / "steps.parquet")
    assert ocbf_steps["u"].notna().mean() > 0.99  # every vehicle in the CZ is controlled
    assert o["mean_delay_s"] < s["keep"]["mean_delay_s"]


def test_route_file_window_scale_and_sumo_errors(junctions: dict[str, Junction],
                                                 tmp_path: Path) -> None:
    j = junctions["city"]
    routes = _city_routes(tmp_path)
    base = {"network": str(j.net_file), "controller": "sumo", "duration": 60.0,
            "cz": {"junctions": ["C2"], "length_m": 300.0}}
    sc = scenario_from_dict({**base, "demand": {"routes": str(routes), "begin_s": 100.0,
                                                "end_s": 130.0}}, "w", "w")
    run(sc, tmp_path / "w")
    text = (tmp_path / "w" / "routes.rou.xml").read_text()
    departs = [float(t) for t in
               pd.Series(text.split('depart="')[1:]).str.split('"').str[0]]
    assert departs and min(departs) >= 100.0 and max(departs) < 130.0
    half = scenario_from_dict({**base, "demand": {"routes": str(routes), "scale": 0.5}}, "h",
                              "h")
    full = scenario_from_dict({**base, "demand": {"routes": str(routes)}}, "f", "f")
    from ocbf_traffic.scenario.routes import expand

    n_half, n_full = len(expand(half, j.net_file)), len(expand(full, j.net_file))
    assert 0.4 * n_full <= n_half <= 0.6 * n_full
    bad = _city_routes(tmp_path, '  <trip id="t0" depart="3" from="A2B2" to="NOPE"/>')
    toml = tmp_path / "bad.toml"
    toml.write_text(f'network = "{j.net_file}"\n[cz]\njunctions = ["C2"]\nlength_m = 300\n'
                    f'[demand]\nroutes = "{bad.name}"\n')
    r = cli("run", str(toml), "--duration", "1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "The edge 'NOPE' within the route for trip 't0' is not known." in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _cross2_b1_run(j: Junction, routes: Path, controller: str, duration: float,
                   out: Path) -> dict:
    """A route file's run of cross2 with the CZ (200 m) at B1."""
    sc = scenario_from_dict({
        "network": str(j.net_file), "controller": controller, "duration": duration,
        "cz": {"junctions": ["B1"], "length_m": 200.0},
        "demand": {"routes": str(routes)}}, "m", "m")
    return run(sc, out)


def test_lane_mismatch_is_counted_rerouted_and_never_lost(junctions: dict[str, Junction],
                                                          tmp_path: Path) -> None:
    """A vehicle that appears inside the CZ on the right-hand lane of cross2's west approach,
    whose route turns left (which only the left lane allows): counted in both arms; under
    OCBF it follows its lane's path (re-routed, not lost, not teleported) and SUMO takes
    it on to its destination from the CZ exit."""
    j = junctions["cross2"]
    g = _geometry(j)
    entry = g.zone.approaches[0]
    assert entry.lane == "A1B1_0"
    routes = tmp_path / "r.rou.xml"
    routes.write_text(
        '<routes>\n  <vehicle id="lost" depart="1" departLane="0" '
        f'departPos="{entry.entry_pos_m + 20:.1f}" departSpeed="8">\n'
        '    <route edges="A1B1 B1B2 B2A2"/>\n  </vehicle>\n'
        '  <vehicle id="fine" depart="2" departLane="1" departSpeed="8">\n'
        '    <route edges="A0A1 A1B1 B1B2"/>\n  </vehicle>\n</routes>\n')
    for controller in ("ocbf", "sumo"):
        s = _cross2_b1_run(j, routes, controller, 120.0, tmp_path / controller)
        v = pd.read_parquet(tmp_path / controller / "vehicles.parquet").set_index("veh_id")
        assert s["entry_lane_mismatches"] == 1 and bool(v.loc["lost", "entry_lane_mismatch"])
        assert not v.loc["fine", "entry_lane_mismatch"]
        assert np.isfinite(v.loc["lost", "exit_time_s"]) and s["teleports"] == 0
        assert v.loc["fine", "path"] == "A1B1_B1B2"
        if controller == "ocbf":  # on the path of its lane: through, not left
            assert v.loc["lost", "path"].endswith("B1C1_0")
            assert s["reentries"] == 0 and s["path_switches"] == 0
            trip = (tmp_path / controller / "sumo.log").read_text()
            assert "lost" not in trip  # no teleport, no removal warning


def test_a_route_that_loops_back_is_matched_on_each_pass(junctions: dict[str, Junction],
                                                         tmp_path: Path) -> None:
    """A trip round the block through cross2's B1 twice, from the same approach (its via
    edges): left the first time, straight on the second. Each pass gets its own turn's
    path (the second from where SUMO is on the route, not from the approach edge's first
    visit), in both arms, and the vehicle leaves the CZ each time."""
    j = junctions["cross2"]
    routes = tmp_path / "r.rou.xml"
    routes.write_text(
        '<routes>\n  <trip id="loop" depart="1" departLane="1" departSpeed="8" from="A1B1" '
        'to="B1C1" via="B1B2 B2A2 A2A1 A1B1"/>\n</routes>\n')
    for controller in ("ocbf", "sumo"):
        s = _cross2_b1_run(j, routes, controller, 240.0, tmp_path / controller)
        steps = pd.read_parquet(tmp_path / controller / "steps.parquet")
        t = steps["time_s"].to_numpy()
        passes = np.split(steps["path"].astype(str).to_numpy(),
                          np.flatnonzero(np.diff(t) > 1.0) + 1)
        assert len(passes) == 2
        # the exit edge of each row's path (on its second pass SUMO drives it, and may
        # change its lane: another path to the same exit edge)
        exits = [{p.removesuffix("_0").removesuffix("_1").rsplit("_", 1)[-1] for p in ps}
                 for ps in passes]
        assert exits == [{"B1B2"}, {"B1C1"}], exits
        assert s["reentries"] == 1 and s["teleports"] == 0
        assert s["vehicles_exited"] == 1 and s["vehicles_in_cz_at_end"] == 0


# --- inspect -------------------------------------------------------------------------------


def test_inspect_prints_and_draws_the_cz(junctions: dict[str, Junction], tmp_path: Path) -> None:
    j = junctions["pair"]
    r = cli("inspect", str(j.net_file), "--junctions", "B1,C1", "--cz-length", "200",
            "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    g = load_geometry(j.net_file, ["B1", "C1"], 200.0, 50.0)
    assert f"paths ({len(g.paths)})" in r.stdout and "shortened: junction" in r.stdout
    d = json.loads((tmp_path / "cz.json").read_text())
    assert [p["name"] for p in d["paths"]] == list(g.paths)
    kinds = {k: sum(1 for c in g.conflict_partners if c.startswith(k + ":"))
             for k in ("merge", "cross")}
    assert d["points"]["merge"] == kinds["merge"] and d["points"]["cross"] == kinds["cross"]
    png = (tmp_path / "cz.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    r = cli("inspect", str(j.net_file), "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "--junctions" in r.stderr and "B1" in r.stderr
    r = cli("inspect", "intersection", "--out", str(tmp_path / "builtin"))
    assert r.returncode == 0 and "CZ junctions: C" in r.stdout


def test_city_scenario_files_resolve_and_its_net_is_a_fresh_netgenerate_build(
        junctions: dict[str, Junction], tmp_path: Path, monkeypatch) -> None:
    from ocbf_traffic.paths import NETWORKS_DIR, SCENARIOS_DIR
    from ocbf_traffic.scenario.config import load_scenario
    from ocbf_traffic.scenario.networks import strip_header

    sc = load_scenario("city")  # relative to the scenario file's folder
    assert Path(sc.network) == (NETWORKS_DIR / "city" / "city.net.xml").resolve()
    assert Path(sc.demand.routes) == (SCENARIOS_DIR / "routes" / "city.rou.xml").resolve()
    fresh = junctions["city"].net_file.read_text()
    assert strip_header(fresh) == strip_header(Path(sc.network).read_text())
    monkeypatch.chdir(tmp_path)  # a --set value: relative to the current folder
    (tmp_path / "n.net.xml").write_text(fresh)
    assert load_scenario("city", ["network=n.net.xml"]).network == str(tmp_path / "n.net.xml")


@pytest.mark.parametrize("seed", [1, 2])
def test_junctions_of_a_random_network(seed: int, tmp_path: Path) -> None:
    """netgenerate --rand: every junction with conflicts gets a CZ; the two with the most
    paths run 300 s under OCBF with the suite's thresholds."""
    from ocbf_traffic.scenario.junctions import random_net

    net_file = random_net(tmp_path, seed)
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    cands = conflict_junctions(net)
    assert len(cands) > 20
    geoms = sorted(((len(g.paths), j) for j in cands
                    for g in [load_geometry(net_file, [j], 100.0, 30.0, min_approach_m=5.0)]),
                   reverse=True)
    for n_paths, jid in geoms[:2]:
        sc = scenario_from_dict({
            "network": str(net_file), "duration": 300.0,
            "cz": {"junctions": [jid], "length_m": 100.0, "exit_length_m": 30.0},
            "demand": {"flows": {"*": min(100.0, 600.0 / n_paths)}, "speed_min_mps": 6.0,
                       "speed_max_mps": 10.0}}, "rand", "rand")
        s = run(sc, tmp_path / jid)
        assert s["vehicles_entered"] > 30 and s["collisions"] == 0
        assert s["min_rear_end_margin_m"] >= -0.05
        assert s["min_lateral_margin_at_cp_m"] >= -0.05
        assert s["infeasible_fraction"] < 1e-3 and s["stuck_at_end"] == 0


def test_route_file_kinds_are_expanded_by_duarouter(junctions: dict[str, Junction],
                                                    tmp_path: Path) -> None:
    """Vehicles with routes, trips, flows and route distributions: every vehicle comes out
    with its full route, ids as SUMO names them (flow ``f`` -> ``f.0``, ``f.1`` ...)."""
    from ocbf_traffic.scenario.routes import expand

    j = junctions["city"]
    routes = tmp_path / "kinds.rou.xml"
    routes.write_text("""<routes>
  <route id="r1" edges="A2B2 B2C2 C2D2"/>
  <vehicle id="v" depart="1" route="r1"/>
  <trip id="t" depart="2" from="C0C1" to="C3C4"/>
  <flow id="f" begin="0" end="60" period="20" from="E2D2" to="B2A2"/>
  <routeDistribution id="rd">
    <route id="ra" edges="C4C3 C3C2 C2C1" probability="0.5"/>
    <route id="rb" edges="C4C3 C3C2 C2B2" probability="0.5"/>
  </routeDistribution>
  <flow id="g" begin="0" end="100" period="10" route="rd"/>
</routes>
""")
    sc = scenario_from_dict({"network": str(j.net_file), "duration": 100.0,
                             "cz": {"junctions": ["C2"], "length_m": 300.0},
                             "demand": {"routes": str(routes)}}, "k", "k")
    df = expand(sc, j.net_file).set_index("veh_id")
    assert df.loc["v", "route"] == ("A2B2", "B2C2", "C2D2")
    assert df.loc["t", "route"][0] == "C0C1" and df.loc["t", "route"][-1] == "C3C4"
    assert {f"f.{i}" for i in range(3)} <= set(df.index)
    g = df[df.index.str.startswith("g.")]
    assert len(g) == 10 and set(g["route"]) <= {("C4C3", "C3C2", "C2C1"),
                                                 ("C4C3", "C3C2", "C2B2")}
    assert df["depart_s"].is_monotonic_increasing
