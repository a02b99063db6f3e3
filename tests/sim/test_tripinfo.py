"""RESCO's average delay (sim/tripinfo.py) on hand-made trip records, against the rule as
../shared/nets/resco/README.md states it, worked out by hand; no SUMO."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from ocbf_traffic.sim.tripinfo import ATTRIBUTES, SUMMARY_KEYS, resco_delay, trips_table


def _records(rows: list[tuple]) -> pd.DataFrame:
    """Trip records as read_tripinfo returns them: (id, depart, departDelay, arrival,
    duration, timeLoss, waitingTime); arrival -1: unfinished."""
    out = pd.DataFrame([{"veh_id": r[0], "depart_s": r[1], "depart_delay_s": r[2],
                         "arrival_s": r[3] if r[3] >= 0 else math.nan,
                         "trip_duration_s": r[4], "route_length_m": 100.0,
                         "trip_time_loss_s": r[5], "waiting_time_s": r[6]} for r in rows],
                       columns=[col for _, col, _ in ATTRIBUTES])
    out["arrived"] = out["arrival_s"].notna()
    assert list(out.columns[:-1]) == [col for _, col, _ in ATTRIBUTES]
    return out


def _schedule(departs: dict[str, float]) -> pd.DataFrame:
    return pd.DataFrame({"veh_id": list(departs), "depart_s": list(departs.values()),
                         "vehicle_class": "cav"})


def test_resco_delay_counts_records_and_the_vehicles_after_the_last_departure() -> None:
    """a, b, c departed (c still driving at the end, 100 s); d was due before c departed and
    never did (SUMO wrote no record; RESCO's rule leaves it out, counted apart); e was due
    after the last departure (its term: end - depart); f is scheduled after the run's end
    (not due). RESCO: (a 3+1, b 10+0, c 4+5, e 100-95) / 4 trips."""
    rec = _records([("a", 10.0, 1.0, 40.0, 30.0, 3.0, 2.0),
                    ("b", 20.0, 0.0, 60.0, 40.0, 10.0, 6.0),
                    ("c", 90.0, 5.0, -1.0, 10.0, 4.0, 1.0)])
    sched = _schedule({"a": 9.0, "b": 20.0, "c": 85.0, "d": 50.0, "e": 95.0, "f": 120.0})
    t = trips_table(rec, sched, end_s=100.0).set_index("veh_id")
    assert t["departed"].tolist() == [True, True, True, False, False, False]
    assert t["due"].tolist() == [True, True, True, True, True, False]
    assert t.loc["e", "trip_delay_s"] == pytest.approx(5.0)
    assert math.isnan(t.loc["d", "trip_delay_s"]) and math.isnan(t.loc["f", "trip_delay_s"])
    s = resco_delay(t.reset_index())
    assert set(s) == set(SUMMARY_KEYS)
    assert s["trip_delay_s"] == pytest.approx((4.0 + 10.0 + 9.0 + 5.0) / 4)
    assert s["trips"] == 4 and s["trips_unfinished"] == 1 and s["trips_not_departed"] == 2
    # the other figures are means over the three records
    assert s["trip_time_loss_s"] == pytest.approx(17.0 / 3)
    assert s["depart_delay_s"] == pytest.approx(2.0)
    assert s["waiting_time_s"] == pytest.approx(3.0)
    assert s["trip_duration_s"] == pytest.approx(80.0 / 3)


def test_no_departure_at_all_counts_every_due_vehicle_to_the_end() -> None:
    """Nobody departed: every vehicle due is after the (absent) last departure."""
    t = trips_table(_records([]), _schedule({"a": 10.0, "b": 30.0, "c": 70.0}),
                    end_s=50.0)
    s = resco_delay(t)
    assert s["trips"] == 2 and s["trip_delay_s"] == pytest.approx((40.0 + 20.0) / 2)
    assert math.isnan(s["trip_time_loss_s"]) and s["trips_not_departed"] == 2
