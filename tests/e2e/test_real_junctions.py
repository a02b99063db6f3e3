"""Real junctions with their real demand (the RESCO maps): ``ocbf-traffic suite`` on two
junctions of cologne3, and a CAV's view past the end of its path on ingolstadt7."""

from __future__ import annotations

import pandas as pd

from ocbf_traffic.study.suite import meets
from tests.conftest import RESCO, needs_maps


@needs_maps
def test_suite_on_two_real_junctions(tmp_path, run_cli):
    """The issue's probe (cologne3, seed 3, 900 s of its route file from 25200 s, then 300 s,
    CZ 150 m, all CAVs): at 360086 OCBF collided in the CZ and its lateral margin at a CP
    was -14.3 m (a crossing order flipped by a new lane leader's key after both vehicles
    were committed). Both junctions now meet every floor, the infeasible share's too."""
    out = tmp_path / "suite"
    r = run_cli("suite", str(RESCO / "cologne3"), "--out", str(out), "--window", "900",
                "--drain", "300", "--shares", "1", "--seeds", "3",
                "--junctions", "360082,360086", "--workers", "2", "--no-progress",
                timeout=900)
    assert r.returncode == 0, r.stderr
    df = pd.read_parquet(out / "summary.parquet")
    assert len(df) == 4 and set(df["status"]) == {"completed"}
    ocbf = df[df["controller"] == "ocbf"]
    for _, row in ocbf.iterrows():
        assert row["collisions_cz_cav"] == 0
        assert row["stuck_at_end"] == 0
        assert row["min_lateral_margin_at_cp_m_cav"] >= -0.05
        assert row["min_rear_end_margin_m_cav"] >= -0.05
        assert row["infeasible_fraction"] < 0.01
    # SUMO's own drivers collide on the map's other cluster, outside the CZ: counted apart
    assert (df["collision_pairs"] == df["collisions_cz_cav"] + df["collisions_cz_hdv"]
            + df["collisions_outside_cz"]).all()
    assert (df["collision_pairs"] <= df["collisions"]).all()  # records: a step of contact each
    assert ocbf["collisions_outside_cz"].sum() > 0
    coll = pd.read_parquet(next((out / "runs").glob("*/collisions.parquet")))
    assert "in_cz" in coll
    # the whole map's trips (RESCO's delay), every vehicle of the window departed in both arms
    assert (df["trips"] == df["vehicles_scheduled"]).all() and df["trip_delay_s"].gt(0).all()
    md = (out / "suite.md").read_text()
    assert "`360086`" in md and "OCBF runs meet every floor" in md
    assert "map's RESCO delay s (OCBF / SUMO)" in md
    assert (out / "suite.toml").is_file() and (out / "map.toml").is_file()
    assert all(meets(r) for _, r in ocbf.iterrows())


@needs_maps
def test_the_whole_map_at_once(tmp_path, run_cli):
    """``suite --whole-map`` on cologne3 (300 s of its window, then 100 s, both arms): one
    run per arm with the three signalised junctions, each its zone; vehicles of the
    corridor pass two or three zones, each pass a row of its own under OCBF; zones.parquet
    adds the passes up per zone in both arms, and suite.md shows them side by side."""
    out = tmp_path / "whole"
    r = run_cli("suite", str(RESCO / "cologne3"), "--out", str(out), "--window", "300",
                "--drain", "100", "--shares", "1", "--seeds", "3", "--whole-map",
                "--workers", "2", "--no-progress", timeout=900)
    assert r.returncode == 0, r.stderr
    df = pd.read_parquet(out / "summary.parquet")
    assert len(df) == 2 and set(df["status"]) == {"completed"} and set(df["zones"]) == {3}
    for _, row in df.iterrows():
        run = out / "runs" / row["run_id"]
        v = pd.read_parquet(run / "vehicles.parquet")
        z = pd.read_parquet(run / "zones.parquet").set_index("zone")
        assert len(z) == 3 and z["vehicles_entered"].sum() == len(v) == row["vehicles_entered"]
        assert (v["zone_pass"] >= 1).sum() > 20  # the corridor: several zones per vehicle
        srt = v.sort_values(["veh_id", "zone_pass"])
        prev = srt.groupby("veh_id")["zone"].shift()
        assert (srt["zone"] != prev)[srt["zone_pass"] >= 1].all()  # another zone each pass
        again = v[v["zone_pass"] >= 1]
        if row["controller"] == "ocbf":
            assert again["ref_travel_time_s"].notna().all()  # a reference in every zone
            assert row["collisions_cz_cav"] == 0 and row["min_lateral_margin_at_cp_m_cav"] >= -0.05
        assert row["trip_delay_s"] > 0 and row["trips"] >= 0.9 * row["vehicles_scheduled"]
    md = (out / "suite.md").read_text()
    assert "3 junctions, 3 zones" in md and "Per zone:" in md and "`360086`" in md


@needs_maps
def test_a_cav_sees_a_queue_past_the_end_of_its_path(tmp_path):
    """ingolstadt7: the exit edge of one path is 22 m long and the next junction, off the
    CZ, jams; CAVs drove at 13.9 m/s into a vehicle standing 1 m past the end of their path
    (19 colliding pairs in the CZ). They now queue behind it."""
    import ocbf_traffic as ot

    m = RESCO / "ingolstadt7"
    toml = tmp_path / "i7.toml"
    toml.write_text(f"""network = "{m / 'ingolstadt7.net.xml'}"
controller = "ocbf"
duration = 1200.0
seed = 3
[cz]
length_m = 150.0
junctions = ["cluster_274083968_cluster_1200364014_1200364088"]
[demand]
routes = "{m / 'ingolstadt7.rou.xml'}"
begin_s = 57600.0
end_s = 58500.0
cav_share = 1.0
""")
    s = ot.run(ot.load_scenario(toml), tmp_path / "run")
    assert s["collisions_cz_cav"] == 0
    assert s["stuck_at_end"] == 0 and s["vehicles_exited"] == s["vehicles_entered"]
    assert s["min_lateral_margin_at_cp_m_cav"] >= -0.05


@needs_maps
def test_dr_on_a_real_junction_meets_the_floors(tmp_path, run_cli):
    """``suite --set ocbf.sequencing=dr`` on cologne3's ``360082`` (seed 3, 900 s of its
    route file, then 300 s, OCBF only): DR reorders there, and the run meets every floor
    of the real-junction suite, as FIFO's does (docs/sequencing.md)."""
    out = tmp_path / "dr"
    r = run_cli("suite", str(RESCO / "cologne3"), "--out", str(out), "--window", "900",
                "--drain", "300", "--shares", "1", "--seeds", "3", "--junctions", "360082",
                "--arms", "ocbf", "--set", "ocbf.sequencing=dr", "--workers", "1",
                "--no-progress", timeout=900)
    assert r.returncode == 0, r.stderr
    row = pd.read_parquet(out / "summary.parquet").iloc[0]
    assert row["status"] == "completed" and row["dr_reorders"] > 0
    assert row["reorder_delay_max_s"] > 0 and row["reorder_delay_max_path"] != ""
    assert meets(row)
    assert row["collisions_cz_cav"] == 0 and row["stuck_at_end"] == 0
