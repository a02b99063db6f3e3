"""Mixed traffic: CAVs among SUMO's human drivers (``demand.cav_share``, ``[hdv]``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.errors import UserError
from ocbf_traffic.scenario.config import load_scenario
from ocbf_traffic.scenario.demand import vehicle_classes
from ocbf_traffic.study.runner import run


def test_classes_are_drawn_per_vehicle_and_nested() -> None:
    n = 2000
    draws = {s: vehicle_classes(load_scenario("merging", [f"demand.cav_share={s}"]), n)
             for s in (0.0, 0.25, 0.5, 0.75, 1.0)}
    assert not draws[0.0].any() and draws[1.0].all()
    for lo, hi in ((0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0)):
        assert (draws[hi] | ~draws[lo]).all()  # a CAV at a lower share is one at a higher
    assert abs(draws[0.5].mean() - 0.5) < 0.04
    other = vehicle_classes(load_scenario("merging", ["demand.cav_share=0.5"], seed=2), n)
    assert (other != draws[0.5]).any()  # the seed decides
    with pytest.raises(UserError, match=r"demand.cav_share = 1.5 is not allowed"):
        load_scenario("merging", ["demand.cav_share=1.5"])
    with pytest.raises(UserError, match="hdv.model = 'Wiedemann' is not allowed"):
        load_scenario("merging", ["hdv.model=Wiedemann"])


def test_share_zero_is_the_sumo_arm(tmp_path: Path) -> None:
    """No CAV: the OCBF arm's vehicles drive exactly as the SUMO arm's (every step)."""
    runs = {}
    for arm, over in (("sumo", []), ("ocbf", ["demand.cav_share=0"])):
        sc = load_scenario("merging", over, controller=arm, duration=120.0)
        run(sc, tmp_path / arm)
        runs[arm] = pd.read_parquet(tmp_path / arm / "steps.parquet")
    a, b = runs["sumo"], runs["ocbf"]
    assert len(a) > 2000 and set(b["vehicle_class"].astype(str)) == {"hdv"}
    pd.testing.assert_frame_equal(a, b[a.columns], check_exact=True)
    assert b["u"].isna().all()  # nobody controlled


@pytest.mark.parametrize("scenario", ["merging", "roundabout", "intersection"])
def test_half_cavs_stay_collision_free(scenario: str, tmp_path: Path) -> None:
    sc = load_scenario(scenario, ["demand.cav_share=0.5"], duration=300.0, seed=1)
    s = run(sc, tmp_path)
    v = pd.read_parquet(tmp_path / "vehicles.parquet")
    steps = pd.read_parquet(tmp_path / "steps.parquet", columns=["vehicle_class", "u"])
    assert {"cav", "hdv"} <= set(v["vehicle_class"])
    assert s["vehicles_entered_cav"] > 10 and s["vehicles_entered_hdv"] > 10
    # the HDVs are SUMO's: never controlled; the CAVs are
    hdv = steps["vehicle_class"].astype(str) == "hdv"
    assert steps.loc[hdv, "u"].isna().all() and steps.loc[~hdv, "u"].notna().mean() > 0.99
    assert s["collisions_with_cav"] == 0 and s["collisions_hdv_only"] == 0
    assert s["min_lateral_margin_at_cp_m_cav"] >= -0.05
    assert s["min_rear_end_margin_m_cav"] >= -0.05  # with any leader, CAV or HDV
    assert s["stuck_at_end"] == 0
    for cls in ("cav", "hdv"):
        assert np.isfinite(s[f"mean_travel_time_s_{cls}"])
