"""SSM conflicts (cosim/conflicts.py): a conflict per encounter of a pair, counted at the
thresholds in force, strictly beyond each as SUMO qualifies a conflict; pure tables, no SUMO."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ocbf_traffic.cosim.conflicts import annotate, conflict_ids, per_conflict, summary_columns
from ocbf_traffic.scenario.config import SSM, SSMThresholds
from ocbf_traffic.sim.ssm import COLUMNS


def records(*rows: dict) -> pd.DataFrame:
    """SUMO-like records (read_ssm's columns): NaN / -1 where not given."""
    base = {c: math.nan for c in COLUMNS} | {f"{p}_type": -1 for p in ("ttc", "drac", "pet")}
    return pd.DataFrame([base | r for r in rows], columns=COLUMNS)


def view(ego: str, foe: str, begin: float, end: float, at: float = 2.0, **m) -> dict:
    """A record whose measures all fall at time ``at``."""
    return {"ego": ego, "foe": foe, "begin_s": begin, "end_s": end, "ttc_time_s": at,
            "drac_time_s": at, "pet_time_s": at, "ttc_type": 1, **m}


def steps(*rows: tuple[str, float, str, float]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["veh_id", "time_s", "lane", "x_m"])


def test_both_views_of_an_encounter_are_one_conflict_and_a_later_one_another() -> None:
    raw = records(view("a", "b", 10.0, 20.0), view("b", "a", 10.1, 19.9),
                  view("a", "b", 40.0, 45.0), view("a", "c", 12.0, 18.0),
                  view("b", "a", 20.05, 30.0))  # touches the first within a step: the same
    ids = conflict_ids(raw, dt=0.1)
    assert ids[0] == ids[1] == ids[4]
    assert len({ids[0], ids[2], ids[3]}) == 3


def test_counts_are_strictly_beyond_the_thresholds_per_1000_vehicles_in_the_cz() -> None:
    raw = records(
        view("a", "b", 0, 5, ttc_s=2.9, drac_mps2=3.0),   # TTC at 3 s only; DRAC = 3: not >
        view("b", "a", 0, 5, ttc_s=3.0, drac_mps2=2.0),   # the pair's least TTC is 2.9
        view("c", "d", 0, 5, ttc_s=1.2, drac_mps2=3.5),   # TTC at both thresholds, DRAC
        view("e", "f", 0, 5, at=2.05, pet_s=1.0),         # PET, between two steps
        view("g", "h", 0, 5, ttc_s=3.0),                   # TTC = 3: not <
        view("x", "y", 0, 5, ttc_s=0.5),                   # x is not in the CZ at 2 s
    )
    cls = {"a": "cav", "c": "hdv", "d": "hdv"}
    cz = steps(*[(v, 2.0, "in_0", 10.0) for v in "abcdgh"], ("e", 2.0, "in_1", 3.0),
               ("e", 2.1, "in_1", 4.0), ("x", 1.0, "in_0", 1.0))
    conf = annotate(raw, cls, cz, dt=0.1)
    assert (conf["in_cz"] == (conf["ego"] != "x")).all()
    e = conf[conf["ego"] == "e"].iloc[0]  # PET at 2.05 s: the step of 2.0 s
    assert (e["pet_lane"], e["pet_ego_x_m"]) == ("in_1", 3.0)
    assert set(conf.loc[conf["ego"] == "a", "ego_class"]) == {"cav"}
    assert set(conf.loc[conf["ego"] == "g", "foe_class"]) == {"hdv"}  # not scheduled: hdv
    s = summary_columns(conf, SSM(enabled=True), vehicles_entered=200)
    assert s["ssm_ttc_per_1000_veh"] == 2 * 5.0      # a-b, c-d
    assert s["ssm_ttc_1_5_per_1000_veh"] == 1 * 5.0  # c-d
    assert s["ssm_drac_per_1000_veh"] == 1 * 5.0     # c-d
    assert s["ssm_pet_per_1000_veh"] == 1 * 5.0      # e-f
    assert s["ssm_conflicts"] == 3 and s["ssm_conflicts_with_cav"] == 1
    assert s["ssm_conflicts_outside_cz"] == 1
    assert (s["ssm_min_ttc_s"], s["ssm_max_drac_mps2"], s["ssm_min_pet_s"]) == (1.2, 3.5, 1.0)
    # stricter thresholds count fewer; a measure not computed has no rate
    tight = SSM(enabled=True, measures=("TTC",), thresholds=SSMThresholds(ttc_s=2.0))
    s = summary_columns(conf, tight, vehicles_entered=200)
    assert s["ssm_ttc_per_1000_veh"] == 5.0 and s["ssm_conflicts"] == 1
    assert math.isnan(s["ssm_drac_per_1000_veh"]) and math.isnan(s["ssm_pet_per_1000_veh"])


def test_a_run_without_conflicts_has_zero_counts_and_typed_columns() -> None:
    conf = annotate(records().iloc[:0], {}, steps(), dt=0.1)
    assert len(conf) == 0 and conf["ego_class"].dtype == conf["ego"].dtype
    assert conf["ttc_s"].dtype == np.float64 and conf["in_cz"].dtype == bool
    s = summary_columns(conf, SSM(enabled=True), vehicles_entered=10)
    assert s["ssm_conflicts"] == 0 and s["ssm_ttc_per_1000_veh"] == 0.0
    assert math.isnan(s["ssm_min_ttc_s"])
    assert per_conflict(conf).empty
