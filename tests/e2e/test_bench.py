"""``ocbf-traffic bench --quick`` end to end on a tiny configuration (no timing assertions)."""

from __future__ import annotations

import json

import pandas as pd

from ocbf_traffic.study import bench
from tests.conftest import cli


def test_bench_quick_writes_json_and_parquet(tmp_path):
    out = tmp_path / "bench"
    res = cli("bench", "--quick", "--scenarios", "merging", "--targets", "25,100",
              "--duration", "5", "--memory-duration", "20", "--out", str(out), timeout=900)
    assert res.returncode == 0, res.stderr
    assert f"| merging | 25 | {bench.SCALES['merging'][25]:g} | 384.64 | 5 |" in res.stdout
    long = bench.LONG_SCALES["merging"][100]
    assert f"| merging | 100 | {long:g} | 2000 (variant) | 5 |" in res.stdout
    data = json.loads((out / "bench.json").read_text())
    assert {"command", "quick", "machine", "versions", "settings", "table", "memory",
            "markdown"} <= set(data)
    assert {"cpu", "cores"} <= set(data["machine"])
    assert data["versions"]["sumo"]
    low, high = data["table"]
    for key in ("scenario", "target_in_cz", "scale", "mean_in_cz_ocbf", "mean_in_cz_sumo",
                "sumo_us_per_vs", "ocbf_us_per_vs", "ocbf_over_sumo", "ocbf_realtime_factor",
                "ocbf_sumo_step_us", "ocbf_state_read_us", "ocbf_coordinator_us", "ocbf_qp_us",
                "ocbf_command_us", "ocbf_recording_us", "ocbf_controller_us",
                "infeasible_qp_steps", "network", "cz_length_m", "approach_m", "duration_s",
                "ocbf_outside_loop_s", "sumo_outside_loop_s"):
        assert key in low and key in high, key
    assert (low["network"], low["cz_length_m"], low["approach_m"]) == ("committed", 384.64, 450)
    v = bench.VARIANTS["merging"]
    assert (high["network"], high["cz_length_m"], high["approach_m"]) == (
        "variant", v.cz_length_m, v.approach_m)
    assert "traci_us_per_vs" in high and "libsumo_over_traci" in high  # closest to 100
    net = out / "networks" / "merging" / "merging.net.xml"  # built once, kept with the results
    assert data["variants"]["merging"]["net_file"] == str(net.resolve()) and net.exists()
    assert data["memory"] and data["memory"][0]["peak_rss_mb"] > 0
    assert data["state_exchange"] == ["bridge", "traci"]  # the TraCI runs: "traci"
    # the probe: both ways after every step of a SUMO-arm run, one row per level
    probe = data["exchange"]
    assert [p["target"] for p in probe] == [25, 100]
    for p in probe:
        assert p["probe_exchange"] == "bridge" and p["probe_vehicles_per_step"] > 0
        for way in ("getters", "bridge", "fuel_getters", "fuel_bridge"):
            assert p[f"probe_{way}_us_per_step"] > 0, way
    assert "| merging | 25 | " in res.stdout.split("State exchange")[1]
    df = pd.read_parquet(out / "bench.parquet")
    assert set(df["kind"]) == {"speed", "traci", "memory", "exchange"}
    assert {("sumo", "libsumo"), ("ocbf", "libsumo"), ("ocbf", "traci")} <= set(
        zip(df["controller"], df["backend"], strict=True))
    df = df[df["kind"] != "exchange"]  # probe runs: their own columns
    for col in ("mean_in_cz", "us_per_vehicle_step", "sumo_step_us_per_vehicle_step",
                "qp_us_per_vehicle_step", "recording_us_per_vehicle_step", "peak_rss_mb",
                "cz_length_m", "approach_m", "network"):
        assert col in df.columns and df[col].notna().all(), col
    speed = df[df["kind"] == "speed"]
    # a run's process: its loop and, outside it, at least the run's own set-up and writes
    assert (speed["process_s"] > speed["wall_s"]).all()
    assert (speed["outside_loop_s"] > speed["wall_s"] - speed["loop_s"]).all()
    assert low["ocbf_outside_loop_s"] > 0 and low["sumo_outside_loop_s"] > 0
    # both arms of a level ran on the same network and CZ
    assert speed.groupby("target")["network_file"].nunique().eq(1).all()
    assert set(speed[speed["target"] == 100]["network_file"]) == {str(net.resolve())}
    assert set(speed[speed["target"] == 25]["network_file"]) == {""}
    assert not (out / "runs").exists()  # measurement folders are cleaned up
