"""The OCBF arm against SUMO's default on the same traffic, whole runs of each scenario."""

from __future__ import annotations

import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario
from tests.conftest import same_vehicles


@pytest.mark.parametrize("name", ["merging", "roundabout", "intersection"])
def test_ocbf_beats_sumo_default_on_the_same_traffic(tmp_path, name):
    """Default demand, one seed: no collisions, no slower, at most half the energy."""
    out = {}
    for arm in ("ocbf", "sumo"):
        sc = load_scenario(name, controller=arm, duration=400.0, seed=2)
        out[arm] = run(sc, tmp_path / arm)
    o, s = out["ocbf"], out["sumo"]
    assert same_vehicles((tmp_path / "ocbf" / "routes.rou.xml").read_text()) == same_vehicles(
        (tmp_path / "sumo" / "routes.rou.xml").read_text())
    assert o["collisions"] == 0 and o["vehicles_entered"] == s["vehicles_entered"]
    assert o["mean_travel_time_s"] <= s["mean_travel_time_s"]
    assert o["mean_energy"] <= 0.5 * s["mean_energy"]
    assert o["min_rear_end_margin_m"] >= -0.05 and o["min_lateral_margin_at_cp_m"] >= -0.05
    assert o["infeasible_fraction"] < 1e-3
