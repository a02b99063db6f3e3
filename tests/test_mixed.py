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


def test_hdv_waiting_inside_the_junction_with_the_right_of_way_goes_first() -> None:
    """SUMO's left-turner waiting at its internal stop does not look at a minor-road CAV
    still approaching: where their links cross, the CAV yields to it, however slow it is."""
    from ocbf_traffic.control.coordinator import hdv_goes_first

    # HDV 4 m into the junction, standing; CAV 60 m before it at 15 m/s (not committed)
    args = dict(t=0.0, d_h=-4.0, v_h=0.0, o_h=20.0, d_c=60.0, v_c=15.0, o_c=85.0,
                hdv_must_yield=False, decel=3.0)
    assert hdv_goes_first(**args, hdv_has_priority=True, crossing=True)
    # where the CAV's link has the right of way: out of the junction first goes first (the
    # CAV, at 15 m/s against a standing HDV)
    assert not hdv_goes_first(**args, hdv_has_priority=False, crossing=True)
    # a CAV already in the junction is not held back by the rule
    inside = {**args, "d_c": -1.0, "o_c": 10.0}
    assert not hdv_goes_first(**inside, hdv_has_priority=True, crossing=True)


def test_in_a_merge_the_one_nearer_the_merge_goes_first() -> None:
    """Once either is in a merging junction nobody passes anybody: the one with less way to
    its exit goes first, however fast the other comes (a constant-speed prediction put an
    HDV creeping into the merge after a CAV 5 m behind it, which drove into its side)."""
    from ocbf_traffic.control.coordinator import hdv_goes_first

    # HDV 1 m into the merge at 1.2 m/s (14 m to go), CAV 4 m before it at 3.1 m/s (19 m)
    args = dict(t=0.0, d_h=-1.0, v_h=1.2, o_h=14.0, d_c=4.0, v_c=3.1, o_c=19.0,
                hdv_must_yield=True, hdv_has_priority=False, decel=3.0)
    assert hdv_goes_first(**args, crossing=False)
    assert not hdv_goes_first(**args, crossing=True)  # crossing: the prediction decides
    # the CAV in the merge ahead of a standing HDV: the CAV
    ahead = {**args, "d_h": 0.5, "v_h": 0.0, "o_h": 9.0, "d_c": -3.0, "o_c": 5.0}
    assert not hdv_goes_first(**ahead, crossing=False)


def test_a_leader_past_the_junction_no_longer_places_the_hdv_behind_it() -> None:
    """An HDV's key is raised behind its leader's only while that leader has the junction
    ahead: once it has left, its place there says nothing about the HDV's."""
    from numba import types
    from numba.typed import Dict

    from ocbf_traffic.control.coordinator import STREAM_GAP_S, stream_keys

    def keys(leader_x: float, leader_cav: bool) -> np.ndarray:
        # one junction, 100-120 m along every path; vehicle 0 leads vehicle 1 (an HDV);
        # vehicle 2, a CAV of another link, places the HDV. The leader entered last (its
        # nominal key is the latest).
        x = np.array([leader_x, 60.0, 40.0])
        foes = np.array([[[0, 1], [1, 0]]], dtype=np.int8)  # a lane follower: no foe
        return stream_keys(np.array([1, 2, 0]), np.array([0, -1, -1]), np.arange(3),
                           np.array([0, 0, 1]), np.array([30.0, 0.0, 10.0]),
                           np.array([[100.0], [100.0]]), 10.0,
                           np.array([leader_cav, False, True]), 40.0, x,
                           np.array([10.0, 10.0, 10.0]), np.array([[120.0], [120.0]]),
                           np.array([0, 1]).reshape(2, 1),
                           np.zeros((1, 2, 2), dtype=np.bool_), foes, 3.0,
                           Dict.empty(key_type=types.int64, value_type=types.int8))

    for cav in (True, False):
        inside = keys(110.0, cav)  # the leader still in the junction: the HDV behind it
        assert inside[1, 0] >= inside[0, 0] + STREAM_GAP_S - 1e-12
        gone = keys(125.0, cav)    # the leader out of it: the HDV placed by the CAV alone
        assert gone[1, 0] < gone[0, 0] + STREAM_GAP_S - 1e-12


def test_route_file_hdvs_that_change_lanes_take_their_new_lanes_path(tmp_path: Path) -> None:
    """A user's network and route file with mixed traffic (`city`): SUMO's drivers change
    lanes on the 3-lane approaches; the path the coordinator orders them by (and the CPs it
    gives them) is always the one through the lane they are on, and no CAV changes lanes."""
    from ocbf_traffic.study.runner import geometry_of

    sc = load_scenario(str(Path(__file__).parents[1] / "scenarios" / "city.toml"),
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


def test_a_merge_pair_that_forms_after_the_entry_is_relaxed_only_if_asked() -> None:
    """The entry relaxation is for pairs that form at the CZ entry; with
    ``ocbf.late_merge_relaxation`` false a pair that forms later at a merge (the order
    changed) gets none, at a crossing it still does."""
    from ocbf_traffic.control.controller import ENTRY_PAIR_M, RELAX_PARAMS, relax_pairs

    def sigma(x_i: float, x_j: float, merge: bool, late: bool = False) -> float:
        # row 0: the CAV, 30 m before the CP at 15 m/s; row 1: its predecessor 25 m before
        # it at 10 m/s (5 m ahead: far inside the CAV's lateral safe distance)
        params = np.array([1.8, 7.5, 1.0, 1.0, -1.0, 0.0, float(late)])
        assert len(params) == len(RELAX_PARAMS)
        sig = np.zeros(1)
        relax_pairs(np.array([0]), np.array([1]), sig, np.array([True]), np.array([0, 1]),
                    np.array([0, 0]), np.array([30.0, 25.0]), np.array([30.0 + x_i, 25.0 + x_j]),
                    np.array([0, 0]), np.array([x_i, x_j]), np.array([15.0, 10.0]),
                    np.zeros(2), np.array([0, 1]), np.zeros((2, 1)),
                    np.full((2, 1), -1, dtype=np.int64), np.zeros(2), params,
                    np.array([merge]))
        return float(sig[0])

    assert sigma(5.0, 200.0, True) > 0.0          # the CAV has just entered
    assert sigma(200.0, 5.0, True) > 0.0          # its predecessor has just entered
    late = 2 * ENTRY_PAIR_M
    assert sigma(late, late + 100.0, True) == 0.0  # both long in the CZ, at a merge
    assert sigma(late, late + 100.0, False) > 0.0  # the same at a crossing
    # the default: relaxed like any other pair
    assert sigma(late, late + 100.0, True, late=True) == sigma(late, late + 100.0, False)
