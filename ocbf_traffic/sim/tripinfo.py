"""SUMO's trip records (tripinfo) of a run, and the RESCO benchmark's average delay.

Every run on a route file writes SUMO's tripinfo output with the unfinished trips
(:data:`ARGS`): one record per vehicle that departed, written when it arrived or, for
those still driving, when SUMO closed. SUMO writes nothing for a vehicle that never
departed (its insertion was still blocked at the end), so such vehicles are counted from
the route file: :func:`resco_delay` applies the rule of the RESCO benchmark (Ault and
Sharon, NeurIPS 2021; ``resco_benchmark/utils/readXML.py``), as
``../shared/nets/resco/README.md`` states it:

    average delay = (sum over the trip records of ``timeLoss + departDelay``
                     + sum over the vehicles scheduled after the last vehicle that departed
                       of ``end_time - scheduled depart``)
                    / (number of records + number of those vehicles)

Vehicles scheduled *before* the last departure that never departed are not in that rule
(SUMO wrote no record, and they are not after the last departure); they are counted apart
(``trips_not_departed``) so that a backlog at the network's edge is not hidden.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd

#: SUMO's options: the trip records, those of vehicles still driving at the end included.
ARGS = ("--tripinfo-output.write-unfinished", "true")

#: (tripinfo attribute, column, type) of the record attributes kept.
ATTRIBUTES = (
    ("id", "veh_id", str), ("depart", "depart_s", float),
    ("departDelay", "depart_delay_s", float), ("arrival", "arrival_s", float),
    ("duration", "trip_duration_s", float), ("routeLength", "route_length_m", float),
    ("timeLoss", "trip_time_loss_s", float), ("waitingTime", "waiting_time_s", float),
)

#: The summary's trip figures: the means (RESCO's delay over the trips it counts, the
#: others over the trip records), then the counts.
MEANS = ("trip_delay_s", "trip_time_loss_s", "depart_delay_s", "waiting_time_s",
         "trip_duration_s")
SUMMARY_KEYS = (*MEANS, "trips", "trips_unfinished", "trips_not_departed")


def read_tripinfo(path: str | Path) -> pd.DataFrame:
    """SUMO's tripinfo file as one row per record (:data:`ATTRIBUTES`' columns, plus
    ``arrived``: False for a trip SUMO wrote unfinished, its ``arrival_s`` NaN)."""
    rows = [{col: typ(el.get(attr)) for attr, col, typ in ATTRIBUTES}
            for _, el in ET.iterparse(str(path)) if el.tag == "tripinfo"]
    df = pd.DataFrame(rows, columns=[col for _, col, _ in ATTRIBUTES])
    df["arrived"] = df["arrival_s"] >= 0
    df.loc[~df["arrived"], "arrival_s"] = np.nan
    return df


def trips_table(records: pd.DataFrame, scheduled: pd.DataFrame, end_s: float) -> pd.DataFrame:
    """Per scheduled vehicle (``scheduled``: ``veh_id``, ``depart_s``, ``vehicle_class``):
    its trip record's figures, ``departed``, ``due`` (scheduled before the run's end
    ``end_s``: a shorter run than the route file's demand leaves the rest out), and
    ``trip_delay_s``, its term in RESCO's delay (``timeLoss + departDelay``; ``end_s -
    depart`` for a vehicle due after the last departure that never departed; NaN for one
    due before it that never departed, which the rule leaves out, and for one not due)."""
    t = scheduled[["veh_id", "vehicle_class", "depart_s"]].rename(
        columns={"depart_s": "scheduled_depart_s"}).merge(
        records.rename(columns={"depart_s": "actual_depart_s"}), on="veh_id", how="left")
    t["departed"] = t["actual_depart_s"].notna()
    t["due"] = t["departed"] | (t["scheduled_depart_s"] < end_s)
    t["arrived"] = t["arrived"].astype("boolean").fillna(False).astype(bool)
    t["trip_delay_s"] = t["trip_time_loss_s"] + t["depart_delay_s"]
    last = t.loc[t["departed"], "actual_depart_s"].max() if t["departed"].any() else -math.inf
    after = ~t["departed"] & t["due"] & (t["scheduled_depart_s"] > last)
    t.loc[after, "trip_delay_s"] = end_s - t.loc[after, "scheduled_depart_s"]
    return t


def resco_delay(trips: pd.DataFrame) -> dict[str, float]:
    """The summary's trip figures (:data:`SUMMARY_KEYS`) of a :func:`trips_table`:
    ``trip_delay_s`` RESCO's average delay; the other means over the trip records."""
    rec = trips[trips["departed"]]
    counted = trips["trip_delay_s"].dropna()

    def mean(s: pd.Series) -> float:
        return float(s.mean()) if len(s) else math.nan

    return {
        "trip_delay_s": mean(counted),
        "trip_time_loss_s": mean(rec["trip_time_loss_s"]),
        "depart_delay_s": mean(rec["depart_delay_s"]),
        "waiting_time_s": mean(rec["waiting_time_s"]),
        "trip_duration_s": mean(rec["trip_duration_s"]),
        "trips": len(counted),
        "trips_unfinished": int((trips["departed"] & ~trips["arrived"]).sum()),
        "trips_not_departed": int((~trips["departed"] & trips["due"]).sum()),
    }
