"""``ocbf-traffic bench --quick`` end to end on a tiny configuration (no timing assertions)."""

from __future__ import annotations

import json

import pandas as pd

from tests.conftest import cli


def test_bench_quick_writes_json_and_parquet(tmp_path):
    out = tmp_path / "bench"
    res = cli("bench", "--quick", "--scenarios", "merging", "--targets", "25", "--duration",
              "5", "--memory-duration", "20", "--out", str(out), timeout=900)
    assert res.returncode == 0, res.stderr
    assert "| merging | 25 | 11 |" in res.stdout
    data = json.loads((out / "bench.json").read_text())
    assert {"command", "quick", "machine", "versions", "settings", "table", "memory",
            "markdown"} <= set(data)
    assert {"cpu", "cores"} <= set(data["machine"])
    assert data["versions"]["sumo"]
    (row,) = data["table"]
    for key in ("scenario", "target_in_cz", "scale", "mean_in_cz_ocbf", "mean_in_cz_sumo",
                "sumo_us_per_vs", "ocbf_us_per_vs", "ocbf_over_sumo", "ocbf_realtime_factor",
                "ocbf_sumo_step_us", "ocbf_state_read_us", "ocbf_coordinator_us", "ocbf_qp_us",
                "ocbf_command_us", "ocbf_recording_us", "ocbf_controller_us",
                "traci_us_per_vs", "libsumo_over_traci", "infeasible_qp_steps"):
        assert key in row, key
    assert data["memory"] and data["memory"][0]["peak_rss_mb"] > 0
    df = pd.read_parquet(out / "bench.parquet")
    assert set(df["kind"]) == {"speed", "traci", "memory"}
    assert {("sumo", "libsumo"), ("ocbf", "libsumo"), ("ocbf", "traci")} <= set(
        zip(df["controller"], df["backend"], strict=True))
    for col in ("mean_in_cz", "us_per_vehicle_step", "sumo_step_us_per_vehicle_step",
                "qp_us_per_vehicle_step", "recording_us_per_vehicle_step", "peak_rss_mb"):
        assert col in df.columns and df[col].notna().all(), col
    assert not (out / "runs").exists()  # measurement folders are cleaned up
