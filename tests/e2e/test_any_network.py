"""OCBF on networks nobody here drew, end to end: 600 s on each junction built with SUMO's
own tools (the ``junctions`` fixture of tests/conftest.py), route files, signals, lane
mismatches, a random network, and the errors a user's files can produce."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumolib

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import scenario_from_dict
from ocbf_traffic.scenario.junctions import BUILDERS, Junction
from ocbf_traffic.sim.geometry import conflict_junctions, load_geometry
from tests.conftest import cli, same_vehicles

#: The test suite of junctions (``city`` is the signalised one of the route-file tests).
SUITE = [n for n in BUILDERS if n != "city"]


def _geometry(j: Junction):
    return load_geometry(j.net_file, j.junctions, j.cz_length_m, 50.0, name=j.name)


def _scenario(j: Junction, controller: str = "ocbf", **extra) -> dict:
    g = _geometry(j)
    return {"network": str(j.net_file), "controller": controller, "duration": 600.0,
            "cz": {"junctions": list(j.junctions), "length_m": j.cz_length_m},
            # moderate: about 700 veh/h over all movements, at most 100 per movement
            "demand": {"flows": {"*": min(100.0, 700.0 / len(g.paths))},
                       "speed_min_mps": 8.0, "speed_max_mps": 12.0}, **extra}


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


def test_route_file_runs_report_rescos_delay_from_sumos_trip_records(
        junctions: dict[str, Junction], tmp_path: Path) -> None:
    """A route file whose first lane is oversubscribed (one vehicle a second on A0A1's
    right lane, 40 s of it, a 30 s run): both arms write SUMO's trip records and trips.parquet,
    one row per scheduled vehicle; the summary's ``trip_delay_s`` is RESCO's rule computed
    here afresh from tripinfo.xml with sumolib's parser: the records' ``timeLoss +
    departDelay``, plus ``end - depart`` for those due after the last departure; vehicles
    still queued for insertion that were due before it are counted apart."""
    j = junctions["cross2"]
    body = "".join(f'  <vehicle id="q{k}" depart="{k}" departLane="0" departPos="base" '
                   'departSpeed="0">\n    <route edges="A0A1 A1B1 B1C1"/>\n  </vehicle>\n'
                   for k in range(40))
    routes = tmp_path / "r.rou.xml"
    routes.write_text(f"<routes>\n{body}</routes>\n")
    for controller in ("ocbf", "sumo"):
        out = tmp_path / controller
        s = _cross2_b1_run(j, routes, controller, 30.0, out)
        trips = pd.read_parquet(out / "trips.parquet").set_index("veh_id")
        # the demand: the route file's vehicles up to the run's end (demand.end_s)
        assert sorted(trips.index) == sorted(f"q{k}" for k in range(30))
        rec = {t.id: t for t in sumolib.xml.parse(str(out / "tripinfo.xml"), "tripinfo")}
        assert set(rec) == set(trips.index[trips["departed"]])
        end = float(s["duration_s"])  # the route file starts at 0
        last = max(float(t.depart) for t in rec.values())
        terms = [float(t.timeLoss) + float(t.departDelay) for t in rec.values()]
        terms += [end - k for k in range(40) if f"q{k}" not in rec and last < k < end]
        assert s["trip_delay_s"] == pytest.approx(sum(terms) / len(terms), rel=1e-12)
        assert s["trips"] == len(terms)
        queued = [k for k in range(40) if f"q{k}" not in rec and k < end]
        assert s["trips_not_departed"] == len(queued) > 0  # the backlog is there
        assert s["trips_unfinished"] == sum(float(t.arrival) < 0 for t in rec.values())
        assert (trips.loc[trips["departed"], "depart_delay_s"] >= 0).all()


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


# --- a random network ----------------------------------------------------------------------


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


# --- several zones in one run ---------------------------------------------------------------


@pytest.fixture(scope="module")
def two_zone_runs(junctions: dict[str, Junction], tmp_path_factory) -> dict[str, Path]:
    """The 5 x 5 signalised grid with B2 and D2 as CZ junctions (C2 between them keeps its
    signal and is SUMO's): two zones; the route file's corridor flows pass both. 300 s,
    both arms."""
    root = tmp_path_factory.mktemp("zones")
    j = junctions["city"]
    # traffic that crosses and turns at B2 and at D2 too (the city flows cross at C2)
    routes = _city_routes(root, "\n".join(
        f'  <flow id="{i}" begin="0" end="3600" vehsPerHour="{q}" from="{a}" to="{b}" '
        'departLane="best" departSpeed="max"/>' for i, a, b, q in (
            ("bsn", "B0B1", "B3B4", 250), ("bns", "B4B3", "B1B0", 250),
            ("dsn", "D0D1", "D3D4", 250), ("dns", "D4D3", "D1D0", 250),
            ("bwn", "A2B2", "B3B4", 80), ("dws", "C2D2", "D1D0", 80))))
    out = {}
    for arm in ("ocbf", "sumo"):
        sc = scenario_from_dict({
            "network": str(j.net_file), "controller": arm, "duration": 300.0,
            "cz": {"junctions": ["B2", "D2"], "length_m": 150.0},
            "demand": {"routes": str(routes)}}, "zones", "zones")
        run(sc, root / arm)
        out[arm] = root / arm
    return out


def test_a_route_through_two_zones_is_a_pass_under_ocbf_in_each(
        two_zone_runs: dict[str, Path]) -> None:
    """A vehicle that leaves zone B2 and comes into zone D2 (SUMO drives it past C2's
    signal in between) starts a new pass there: under OCBF, with a reference solved at its
    entry into D2, its own row in vehicles.parquet (``zone``, ``zone_pass``), its figures
    from that entry on. zones.parquet adds up the rows per zone; both arms have the same
    passes to compare."""
    p = two_zone_runs["ocbf"]
    s = json.loads((p / "run.json").read_text())["summary"]
    assert s["zones"] == 2 and [z["label"] for z in json.loads(
        (p / "run.json").read_text())["cz"]["zones"]] == ["B2", "D2"]
    assert s["collisions_cz_cav"] == 0 and s["stuck_at_end"] == 0
    assert s["min_rear_end_margin_m"] >= -0.05 and s["min_lateral_margin_at_cp_m"] >= -0.05
    v = pd.read_parquet(p / "vehicles.parquet")
    assert v["entry_lane_mismatch"].dtype == bool  # the pass rows as the others
    second = v[v["zone_pass"] == 1]
    assert len(second) > 20 and set(second["zone"]) <= {"B2", "D2"}
    first = v[v["zone_pass"] == 0].set_index("veh_id")
    for _, r in second.iterrows():
        before = first.loc[r["veh_id"]]
        assert before["zone"] != r["zone"]
        assert before["exit_time_s"] < r["entry_time_s"]  # SUMO's stretch in between
        assert np.isfinite(r["ref_travel_time_s"])  # its reference in this zone
    steps = pd.read_parquet(p / "steps.parquet", columns=["time_s", "veh_id", "path",
                                                          "qp_status"])
    steps["veh_id"] = steps["veh_id"].astype(str)
    steps["path"] = steps["path"].astype(str)
    r = second.iloc[0]
    mine = steps[(steps["veh_id"] == r["veh_id"]) & (steps["path"] == r["path"])]
    assert (mine["qp_status"] >= 0).mean() > 0.9  # controlled in its second zone
    z = pd.read_parquet(p / "zones.parquet").set_index("zone")
    assert list(z.index) == ["B2", "D2"]
    assert z["vehicles_entered"].to_dict() == v["zone"].value_counts().to_dict()
    assert z["collisions_cz_cav"].sum() == s["collisions_cz_cav"]
    assert z["infeasible_steps"].sum() == v["infeasible_steps"].sum()
    vs = pd.read_parquet(two_zone_runs["sumo"] / "vehicles.parquet")
    assert set(vs["zone"]) == {"B2", "D2"} and (vs["zone_pass"] == 1).sum() > 20
