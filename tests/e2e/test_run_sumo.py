"""End-to-end runs of the SUMO-default arm on real SUMO (libsumo), read back from Parquet."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import sumolib

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario

STEP_COLUMNS = {"time_s", "veh_id", "path", "lane", "x_m", "speed_mps", "accel_mps2",
                "rear_end_margin_m", "lateral_margin_m"}
VEHICLE_COLUMNS = {"veh_id", "path", "entry_time_s", "exit_time_s", "travel_time_s", "energy",
                   "fuel_mg", "min_rear_end_margin_m", "min_lateral_margin_m"}
SUMMARY_COLUMNS = {"scenario", "controller", "seed", "duration_s", "vehicles_entered",
                   "vehicles_exited", "mean_travel_time_s", "mean_energy", "mean_fuel_mg",
                   "throughput_veh_per_h", "collisions", "min_rear_end_margin_m",
                   "min_lateral_margin_m", "vehicle_steps", "wall_time_s"}


@pytest.fixture(scope="module")
def merging_runs(tmp_path_factory):
    """merging, SUMO arm, 600 s: seed 1 twice, seed 2 once."""
    outs = {}
    for label, seed in (("a", 1), ("b", 1), ("c", 2)):
        sc = load_scenario("merging", controller="sumo", duration=600.0, seed=seed)
        outs[label] = tmp_path_factory.mktemp(f"merging-{label}")
        run(sc, outs[label])
    return outs


def test_four_files_with_their_columns(merging_runs):
    out = merging_runs["a"]
    steps = pd.read_parquet(out / "steps.parquet")
    veh = pd.read_parquet(out / "vehicles.parquet")
    summ = pd.read_parquet(out / "summary.parquet")
    meta = json.loads((out / "run.json").read_text())
    assert STEP_COLUMNS <= set(steps.columns)
    assert VEHICLE_COLUMNS <= set(veh.columns)
    assert SUMMARY_COLUMNS <= set(summ.columns) and len(summ) == 1
    assert meta["status"] == "completed" and meta["seed"] == 1
    assert meta["config"]["ocbf"]["phi"] == 1.8 and meta["config"]["controller"] == "sumo"
    assert meta["versions"]["sumo"].startswith("SUMO 1.28")
    for k in ("ocbf_traffic", "numpy", "piqp", "pyarrow"):
        assert meta["versions"][k]
    # Path coordinates are sane: inside the CZ, speeds within the limit, x increasing.
    assert steps["x_m"].between(-1e-6, 466).all()
    assert steps["speed_mps"].between(0, 20 + 1e-6).all()
    dx = steps.sort_values(["veh_id", "time_s"]).groupby("veh_id", observed=True)["x_m"].diff()
    assert (dx.dropna() >= -1e-9).all()
    s = summ.iloc[0]
    assert s["vehicles_exited"] <= s["vehicles_entered"] and s["collisions"] == 0
    # The per-run minima are the minima over the recorded steps.
    assert s["min_rear_end_margin_m"] == pytest.approx(steps["rear_end_margin_m"].min())
    assert s["min_lateral_margin_m"] == pytest.approx(steps["lateral_margin_m"].min())
    # Energy is the integral of the realised 1/2 u^2 over the CZ.
    e = (0.5 * steps["accel_mps2"] ** 2 * 0.1).groupby(steps["veh_id"], observed=True).sum()
    done = veh.dropna(subset=["exit_time_s"]).set_index("veh_id")
    assert np.allclose(done["energy"], e.loc[done.index], rtol=0.05, atol=0.3)


def test_same_seed_identical_other_seed_differs(merging_runs):
    a, b, c = (merging_runs[k] for k in "abc")
    for name in ("steps.parquet", "vehicles.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(a / name), pd.read_parquet(b / name))
    sa, sb = (pd.read_parquet(p / "summary.parquet").drop(
        columns=["wall_time_s", "vehicle_steps_per_s"]) for p in (a, b))
    pd.testing.assert_frame_equal(sa, sb)
    va, vc = (pd.read_parquet(p / "vehicles.parquet") for p in (a, c))
    assert len(va) != len(vc) or not np.allclose(va["entry_time_s"], vc["entry_time_s"])


def test_travel_times_match_sumo_tripinfo(tmp_path):
    """With the CZ exit at the end of the route, CZ travel time = SUMO's trip duration."""
    net = sumolib.net.readNet("networks/merging/merging.net.xml")
    end = net.getEdge("out").getLength()
    sc = load_scenario("merging", [f"cz.exit_length_m={end}"], controller="sumo",
                       duration=600.0, seed=3)
    run(sc, tmp_path, tripinfo=True)
    veh = pd.read_parquet(tmp_path / "vehicles.parquet").set_index("veh_id")
    trips = {t.id: float(t.duration)  # (the trips SUMO wrote unfinished left out)
             for t in sumolib.xml.parse(str(tmp_path / "tripinfo.xml"), "tripinfo")
             if float(t.arrival) >= 0}
    assert len(trips) > 50
    ours = veh.loc[list(trips), "travel_time_s"].to_numpy()
    theirs = np.array(list(trips.values()))
    assert np.all(np.abs(ours - theirs) <= 0.1 + 1e-9)


@pytest.mark.parametrize("name", ["merging", "roundabout", "intersection"])
def test_each_scenario_runs_600s_and_inserts_its_demand(name, tmp_path):
    sc = load_scenario(name, controller="sumo", duration=600.0, seed=1)
    summary = run(sc, tmp_path)
    assert summary["status"] == "completed" and summary["teleports"] == 0
    expected = sum(sc.demand.flows.values()) * sc.demand.scale * 600.0 / 3600.0
    # Poisson: 4 standard deviations (arrivals delayed past the end by the entry headway
    # are few at nominal demand).
    assert abs(summary["vehicles_entered"] - expected) <= 4 * np.sqrt(expected)
    assert summary["vehicles_exited"] >= 0.8 * summary["vehicles_entered"]
    log = (tmp_path / "sumo.log").read_text()
    assert "Error" not in log and "teleport" not in log.lower()
