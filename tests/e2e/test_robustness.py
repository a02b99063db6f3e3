"""Robustness over whole runs: infeasible QPs counted and handled (tight braking), noisy
sensing and actuation stay safe."""

from __future__ import annotations

import pandas as pd
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario


def test_tight_braking_variant_counts_and_handles_infeasible_qps(tmp_path):
    sc = load_scenario("merging-tight-braking", duration=600.0)
    assert sc.vehicle.u_min == -1.5
    summary = run(sc, tmp_path)
    steps = pd.read_parquet(tmp_path / "steps.parquet")
    veh = pd.read_parquet(tmp_path / "vehicles.parquet")
    n = summary["infeasible_qp_steps"]
    assert summary["status"] == "completed" and n > 0
    assert (steps["qp_status"] == 1).sum() == n == veh["infeasible_steps"].sum()
    assert summary["infeasible_fraction"] == pytest.approx(n / summary["controlled_steps"])
    bad = steps[steps["qp_status"] == 1]
    # The fallback was applied: within the control bounds, and the summary says where.
    assert bad["u"].between(-1.5 - 1e-9, 3.0 + 1e-9).all()
    assert summary["infeasible_x_min_m"] == pytest.approx(bad["x_m"].min())
    assert summary["infeasible_x_max_m"] == pytest.approx(bad["x_m"].max())
    assert summary["collisions"] == 0


def test_noisy_sensing_and_actuation_stay_safe(tmp_path):
    sets = ["noise.position_std_m=0.3", "noise.speed_std_mps=0.1", "noise.accel_std_mps2=0.2"]
    noisy = run(load_scenario("merging", sets, duration=300.0), tmp_path / "noisy")
    clean = run(load_scenario("merging", duration=300.0), tmp_path / "clean")
    assert noisy["robust_margin_m"] > 1.0 and clean["robust_margin_m"] == 0.0
    a = pd.read_parquet(tmp_path / "noisy" / "steps.parquet")
    b = pd.read_parquet(tmp_path / "clean" / "steps.parquet")
    assert len(a) != len(b) or (a["u"] - b["u"]).abs().max() > 1e-3  # the noise acted
    # Margins are measured on the true state with the scenario's delta.
    assert noisy["collisions"] == 0
    assert noisy["min_rear_end_margin_m"] >= -0.05
    assert noisy["min_lateral_margin_at_cp_m"] >= -0.05
