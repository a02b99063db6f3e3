"""Mixed traffic end to end: whole runs with CAVs among SUMO's human drivers
(``demand.cav_share``, ``[hdv]``), the cases that once collided or gridlocked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ocbf_traffic.cosim.runner import run
from ocbf_traffic.scenario.config import load_scenario
from tests.conftest import ROOT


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


LATE_OFF = "ocbf.late_merge_relaxation=false"


@pytest.mark.parametrize("scenario,share,seed,sets", [
    ("intersection", 0.75, 5, ()),  # an HDV left-turner waiting inside (was 9 collisions)
    ("roundabout", 0.25, 4, ()),    # a CAV in the junction waiting for a ring HDV (a standoff)
    ("merging", 0.5, 2, ()),        # an HDV in the merge with the right of way (a standoff)
    # high demand: main-road HDVs placed after the whole ramp queue through a leader that
    # had passed the merge (was 27 collisions, -4.7 m)
    ("merging", 0.5, 4, ("demand.scale=2.5",)),
    # a CAV creeping into the merge on the relaxation of a pair formed 30 m before it (was
    # 47 collisions, -8.2 m; with late merge pairs relaxed still 16)
    ("merging", 0.75, 3, ("demand.scale=2.5", LATE_OFF)),
    # a ring HDV placed behind a CAV that had left the junction (was -1.6 m)
    ("roundabout", 0.75, 2, ("demand.scale=1.75", LATE_OFF)),
])
def test_junction_cases_that_once_failed(scenario: str, share: float, seed: int,
                                         sets: tuple[str, ...], tmp_path: Path) -> None:
    """Whole 600 s runs of the penetration sweeps where the order with HDVs once went wrong."""
    s = run(load_scenario(scenario, [f"demand.cav_share={share}", *sets], seed=seed),
            tmp_path)
    assert s["collisions_with_cav"] == 0 and s["collisions_hdv_only"] == 0
    assert s["min_lateral_margin_at_cp_m_cav"] >= -0.05
    assert s["min_rear_end_margin_m_cav"] >= -0.05
    assert s["stuck_at_end"] == 0


def test_route_file_hdvs_that_change_lanes_take_their_new_lanes_path(tmp_path: Path) -> None:
    """A user's network and route file with mixed traffic (`city`): SUMO's drivers change
    lanes on the 3-lane approaches; the path the coordinator orders them by (and the CPs it
    gives them) is always the one through the lane they are on, and no CAV changes lanes."""
    from ocbf_traffic.cosim.runner import geometry_of

    sc = load_scenario(str(ROOT / "scenarios" / "city.toml"),
                       ["demand.cav_share=0.5"], duration=200.0, seed=1)
    s = run(sc, tmp_path)
    assert s["vehicles_entered_cav"] > 20 and s["vehicles_entered_hdv"] > 20
    steps = pd.read_parquet(tmp_path / "steps.parquet",
                            columns=["veh_id", "vehicle_class", "path", "lane", "u"])
    geom = geometry_of(sc)
    lanes = {n: set(p.lane_sequence) for n, p in geom.paths.items()}
    on = steps[steps["path"].notna() & steps["lane"].isin(set().union(*lanes.values()))]
    assert len(on) > 10_000
    assert all(ln in lanes[p] for p, ln in zip(on["path"], on["lane"], strict=True))
    hdv = steps["vehicle_class"].astype(str) == "hdv"
    assert steps.loc[hdv, "u"].isna().all()
    # the HDVs did change lanes (the case is exercised): some have more than one path
    assert (steps[hdv].groupby("veh_id")["path"].nunique() > 1).any()


@pytest.mark.parametrize("scenario,share,seed,sets", [
    # a CAV crept on the relaxation of a late crossing pair into the side of an HDV
    # left-turner standing in the junction (was 4367 collisions)
    ("intersection", 0.25, 3, ("demand.scale=2",)),
    # an HDV standing on the CAV's lane off its own path, waiting to change back to its
    # turning lane, was no CAV's leader (was 2291 collisions)
    ("intersection", 0.75, 2, ("demand.scale=2",)),
    # a CAV that SUMO moved to another lane as it entered kept its old path, with no leader
    # on the lane it was on (was 3306 collisions, -7.4 m; the -5.8 m there was an unsafe
    # entry, now counted apart)
    ("scenarios/city.toml", 0.75, 2, ()),
    # a ramp CAV on a late relaxed pair beside the main-road CAV it was to follow, into the
    # merge (was 7 collision steps): the merge's yield point
    ("merging", 0.5, 1, ("demand.scale=2.5",)),
    # a roundabout CAV inside the safe distance of a faster ring HDV entered, the HDV braked
    # and the CAV reached the merge short behind it (was 8 collision steps; share 0.5,
    # seed 5: -0.46 m)
    ("roundabout", 0.75, 3, ("demand.scale=1.75",)),
    ("roundabout", 0.5, 5, ("demand.scale=1.75",)),
    # a right-turner into the side of a CAV standing 2.6 m into the straight branch of the
    # same lane (was 14 collision steps): leaders past a split
    ("scenarios/city.toml", 0.75, 3, ()),
])
def test_high_demand_cases_that_once_collided(scenario: str, share: float, seed: int,
                                              sets: tuple[str, ...], tmp_path: Path) -> None:
    """Whole 600 s runs near capacity where a CAV collided or came too close. No CAV
    collides and its margins hold (the rear-end one without cut-ins and unsafe entries,
    counted apart; vehicles do end stuck in some: the README's open points)."""
    if scenario.endswith(".toml"):
        scenario = str(ROOT / scenario)
    s = run(load_scenario(scenario, [f"demand.cav_share={share}", *sets], seed=seed,
                          duration=600.0), tmp_path)
    assert s["collisions_with_cav"] == 0 and s["collisions_hdv_only"] == 0
    assert s["min_lateral_margin_at_cp_m_cav"] >= -0.05
    assert s["min_rear_end_margin_m_cav"] >= -0.05


@pytest.mark.parametrize("seed,stuck,throughput", [(3, 5, 1400), (1, 8, 1450)])
def test_the_gridlock_through_the_cavs_own_order_clears(seed: int, stuck: int,
                                                        throughput: float,
                                                        tmp_path: Path) -> None:
    """x2 intersection, share 0.75. Seed 3: a CAV at its stop line waited for an HDV
    left-turner, which waited inside the junction for a CAV, which waited for the one at
    the stop line (66 vehicles stuck to the end, 1056 veh/h); with a CAV inside the
    junction first (`inside_first`) the queues clear. Seed 1: a minor-road CAV standing 5 m
    before its line waited for an HDV at its own with the right of way over it, the HDV
    (SUMO's driver) for a major-road CAV standing 16 m before the junction, and that CAV,
    later in the order, for the first (23 stuck, 1332 veh/h); now the standoff there too."""
    s = run(load_scenario("intersection", ["demand.cav_share=0.75", "demand.scale=2"],
                          seed=seed, duration=600.0), tmp_path)
    assert s["collisions_with_cav"] == 0
    assert s["stuck_at_end"] <= stuck
    assert s["throughput_veh_per_h"] > throughput


@pytest.mark.parametrize("seed,stuck", [(1, 10), (2, 0)])
def test_the_city_gridlocks_clear(seed: int, stuck: int, tmp_path: Path) -> None:
    """City, share 0.5. Seed 1: an HDV left-turner at its internal stop waited for the CAVs
    creeping towards it at 1e-13 m/s, and they for it (27 vehicles stuck, 1734 veh/h); a
    CAV that stops now stands. Seed 2: a straight CAV standing 11 m into the junction
    waited at the merge for an HDV right-turner at its line, which took it for its leader
    (27 stuck, 1608 veh/h). What remains in seed 1 is a minor-road left-turner finding no
    gap, as SUMO's own drivers do there."""
    city = str(ROOT / "scenarios" / "city.toml")
    s = run(load_scenario(city, ["demand.cav_share=0.5"], seed=seed), tmp_path)
    assert s["collisions_with_cav"] == 0
    assert s["stuck_at_end"] <= stuck
    assert s["throughput_veh_per_h"] > 1900


def _longest_standstill(steps: pd.DataFrame, dt: float) -> pd.Series:
    """Per vehicle, its longest run of consecutive steps slower than 0.1 m/s (s): pandas,
    independent of the recorder's compiled accumulator."""
    out = {}
    for vid, g in steps.groupby("veh_id", observed=True):
        slow = (g["speed_mps"] < 0.1).to_numpy()
        step = np.rint(g["time_s"].to_numpy() / dt).astype(np.int64)
        best = run_len = 0
        for k in range(len(slow)):
            consecutive = k > 0 and step[k] == step[k - 1] + 1 and slow[k - 1]
            run_len = (run_len + 1 if consecutive else 1) if slow[k] else 0
            best = max(best, run_len)
        out[str(vid)] = best * dt
    return pd.Series(out)


@pytest.mark.parametrize("scenario,sets,seed,stood", [
    ("intersection", ("demand.cav_share=0.5", "demand.scale=2"), 2, 120.0),
    ("merging", ("demand.cav_share=0.75", "demand.scale=2.5"), 5, 60.0),
])
def test_the_high_demand_queues_drain_when_the_demand_ends(scenario: str, sets: tuple[str, ...],
                                                           seed: int, stood: float,
                                                           tmp_path: Path) -> None:
    """x2 intersection, share 0.5, seed 2: at 600 s nine vehicles stand behind two HDV
    left-turners that find no gap in the major road (the queue the README's high-demand
    table counts as stuck); merging x2.5, share 0.75, seed 5: the ramp's queue, and 34
    vehicles that never entered (the admission check took out each CAV SUMO inserted to let
    a held one in). With no departure after 600 s every vehicle enters and leaves the CZ by
    900 s: queues, not deadlocks."""
    s = run(load_scenario(scenario, [*sets, "demand.end_s=600"], seed=seed, duration=900.0),
            tmp_path)
    assert s["vehicles_scheduled"] == s["vehicles_entered"] == s["vehicles_exited"] > 250
    assert s["stuck_at_end"] == 0 and s["vehicles_in_cz_at_end"] == 0
    assert s["collisions_with_cav"] == 0 and s["collisions_hdv_only"] == 0
    assert s["min_lateral_margin_at_cp_m_cav"] >= -0.05
    assert s["min_rear_end_margin_m_cav"] >= -0.05
    steps = pd.read_parquet(tmp_path / "steps.parquet",
                            columns=["time_s", "veh_id", "speed_mps"])
    v = pd.read_parquet(tmp_path / "vehicles.parquet").set_index("veh_id")
    expect = _longest_standstill(steps, 0.1)
    # steps x dt against the recorder's t_end - t_start + dt: times of at most 900 s on the
    # 0.1 s grid agree to about 1e-13, so 1e-9 allows rounding and nothing else
    np.testing.assert_allclose(v.loc[expect.index, "max_standstill_s"], expect, rtol=0,
                               atol=1e-9)
    # they were real queues: vehicles stood for minutes before a gap came
    assert s["max_standstill_s"] == v["max_standstill_s"].max() > stood
    assert (v.loc[v["exit_time_s"] > 600.0, "max_standstill_s"] > 30.0).any()
