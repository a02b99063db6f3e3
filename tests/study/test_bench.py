"""The bench's plan: the demand levels and how long each runs (``bench --quick`` end to end:
tests/e2e/test_bench.py)."""

from __future__ import annotations

from ocbf_traffic.study import bench


def test_fixed_demand_levels_run_long_enough_to_time():
    """The default demand and the scale levels run 600 s (a 120 s loop there lasts about
    0.1 s: shorter than the machine's swings), the calibrated target levels the 120 s they
    were calibrated at, the variants their own; --quick 30 s everywhere."""
    cfg = bench.plan(False, ["merging", "intersection"], [0, 10, 100], (1.6,))
    got = {(lv.scenario, lv.label): bench.level_duration(cfg, lv) for lv in cfg["levels"]}
    assert got == {("merging", "default"): 600.0, ("merging", "scale 1.6"): 600.0,
                   ("merging", "10"): 120.0, ("merging", "100"): 600.0,
                   ("intersection", "default"): 600.0, ("intersection", "scale 1.6"): 600.0,
                   ("intersection", "10"): 120.0, ("intersection", "100"): 600.0}
    assert [lv.variant for lv in cfg["levels"]].count(True) == 2
    quick = bench.plan(True, ["merging"], [0, 10], (1.6,))
    assert {bench.level_duration(quick, lv) for lv in quick["levels"]} == {30.0}
