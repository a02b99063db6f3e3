"""Surrogate safety measures: SUMO's SSM conflicts as ``conflicts.parquet`` and their counts.

:func:`ocbf_traffic.sim.ssm.read_ssm` gives SUMO's records in the ego's view. Every vehicle
carries a device, so one encounter of two vehicles is written by both. The rules here:

- **A conflict is an encounter of a pair**: the records of one unordered pair of vehicles
  whose time spans overlap (or touch within a step) are one conflict (``conflict_id``); its
  TTC is the least of its records' minimum TTCs, its DRAC the greatest maximum DRAC, its
  PET the least PET.
- **In the CZ** when the ego was in the CZ (it has a row of ``steps.parquet``) at the step
  of one of its measures (PET's time falls between steps: the step it falls in). The
  ego's lane and path coordinate then come from the same row.
- **Counted at a threshold**: a conflict counts for a measure when that measure is beyond
  the threshold in force, as SUMO's device qualifies a conflict (TTC < ``ttc_s``, DRAC >
  ``drac_mps2``, PET < ``pet_s``); rates are per 1000 vehicles that entered the CZ.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from ocbf_traffic.scenario.config import SSM
from ocbf_traffic.sim.ssm import ELEMENTS, ENCOUNTER_TYPES, VALUE_UNIT

#: The stricter TTC threshold the summary also counts at (s): a "serious" conflict in the
#: traffic safety literature's common reading of TTC (issue 34).
TTC_SERIOUS_S = 1.5

_PREFIXES = [p for _, p in ELEMENTS.values()]


def conflict_ids(raw: pd.DataFrame, dt: float) -> np.ndarray:
    """The conflict (an encounter of an unordered pair) each record belongs to."""
    n = len(raw)
    if not n:
        return np.zeros(0, dtype=np.int64)
    a, b = raw["ego"].astype(str).to_numpy(), raw["foe"].astype(str).to_numpy()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    order = np.lexsort((raw["begin_s"].to_numpy(), hi, lo))
    ids = np.empty(n, dtype=np.int64)
    cid, end, pair = -1, -np.inf, None
    for i in order:
        key = (lo[i], hi[i])
        if key != pair or raw["begin_s"].iat[i] > end + dt + 1e-9:
            cid += 1
            pair, end = key, -np.inf
        end = max(end, raw["end_s"].iat[i])
        ids[i] = cid
    return ids


def annotate(raw: pd.DataFrame, class_of: Mapping[str, str], steps: pd.DataFrame,
             dt: float) -> pd.DataFrame:
    """``conflicts.parquet``: SUMO's records with ``conflict_id``, the ego's and the foe's
    class, ``in_cz``, per measure the ego's ``lane`` and path coordinate ``ego_x_m`` at its
    step (from ``steps``: ``time_s``, ``veh_id``, ``lane``, ``x_m`` of the CZ's vehicles),
    and the encounter types by name."""
    df = raw.copy()
    df.insert(0, "conflict_id", conflict_ids(raw, dt))
    df.insert(3, "ego_class", [class_of.get(v, "hdv") for v in df["ego"]])
    df.insert(4, "foe_class", [class_of.get(v, "hdv") for v in df["foe"]])
    at = pd.DataFrame({"veh_id": steps["veh_id"].astype(str).to_numpy(),
                       "k": np.rint(steps["time_s"].to_numpy(float) / dt).astype(np.int64),
                       "lane": steps["lane"].astype(str).to_numpy(),
                       "x": steps["x_m"].to_numpy(float)}).drop_duplicates(["veh_id", "k"])
    inside = np.zeros(len(df), dtype=bool)
    for p in _PREFIXES:
        t = df[f"{p}_time_s"].to_numpy(float)
        k = np.where(np.isfinite(t), np.floor(np.nan_to_num(t) / dt + 1e-6), -1)
        hit = pd.DataFrame({"veh_id": df["ego"].astype(str).to_numpy(),
                            "k": k.astype(np.int64)}).merge(at, how="left", on=["veh_id", "k"])
        df[f"{p}_lane"] = hit["lane"].to_numpy()
        df[f"{p}_ego_x_m"] = hit["x"].to_numpy(float)
        inside |= hit["lane"].notna().to_numpy()
        df[f"{p}_type"] = pd.Categorical(
            [ENCOUNTER_TYPES.get(int(c)) if c >= 0 else None for c in df[f"{p}_type"]],
            categories=list(ENCOUNTER_TYPES.values()))
    df.insert(5, "in_cz", inside)
    # One type per column whatever the run (an empty table too): the study's datasets
    # (study/dataset.py) unify the runs' schemas.
    text = ["ego", "foe", "ego_class", "foe_class", *(f"{p}_lane" for p in _PREFIXES)]
    df = df.astype({c: "str" for c in text[:4]} | {c: "string" for c in text[4:]}
                   | {c: float for c in df.columns
                      if c.endswith(("_s", "_m", "_mps2")) and c not in text})
    order = ["conflict_id", "ego", "foe", "ego_class", "foe_class", "in_cz", "begin_s",
             "end_s"] + [f"{p}_{c}" for p in _PREFIXES for c in (
                 VALUE_UNIT[p], "time_s", "type", "lane", "ego_x_m", "point_x_m", "point_y_m")]
    return df[order].sort_values(["conflict_id", "ego"], kind="stable", ignore_index=True)


def per_conflict(conflicts: pd.DataFrame) -> pd.DataFrame:
    """One row per conflict: ``in_cz``, ``with_cav``, ``ttc_s`` (least), ``drac_mps2``
    (greatest), ``pet_s`` (least); NaN where no record has the measure."""
    g = conflicts.assign(with_cav=(conflicts["ego_class"] == "cav")
                         | (conflicts["foe_class"] == "cav")).groupby("conflict_id")
    return pd.DataFrame({"in_cz": g["in_cz"].any(), "with_cav": g["with_cav"].any(),
                         "ttc_s": g[f"ttc_{VALUE_UNIT['ttc']}"].min(),
                         "drac_mps2": g[f"drac_{VALUE_UNIT['drac']}"].max(),
                         "pet_s": g[f"pet_{VALUE_UNIT['pet']}"].min()})


def exceeds(frame: pd.DataFrame, ssm: SSM) -> dict[str, pd.Series]:
    """Per measure in force (``ssm.measures``), the rows (records or conflicts: both have
    ``ttc_s``, ``drac_mps2``, ``pet_s``) strictly beyond its threshold; a value not computed
    (NaN) never is."""
    th = ssm.thresholds
    hit = {"ttc": frame["ttc_s"] < th.ttc_s, "drac": frame["drac_mps2"] > th.drac_mps2,
           "pet": frame["pet_s"] < th.pet_s}
    return {m: h for m, h in hit.items() if m.upper() in ssm.measures}


def beyond(frame: pd.DataFrame, ssm: SSM) -> pd.Series:
    """The rows beyond one threshold in force at least: what SUMO's device calls a
    conflict."""
    out = pd.Series(False, index=frame.index)
    for h in exceeds(frame, ssm).values():
        out |= h
    return out


def summary_columns(conflicts: pd.DataFrame, ssm: SSM, vehicles_entered: int) -> dict:
    """The summary's ``ssm_*`` columns: conflicts in the CZ by measure at the thresholds in
    force (and TTC < :data:`TTC_SERIOUS_S`), per 1000 vehicles that entered the CZ, and the
    extremes of the measures there."""
    c = per_conflict(conflicts)
    cz = c[c["in_cz"]]
    hit = exceeds(cz, ssm)
    any_hit = beyond(cz, ssm).to_numpy(dtype=bool)
    per_k = 1000.0 / vehicles_entered if vehicles_entered else float("nan")

    def rate(mask: pd.Series | None, m: str) -> float:
        return float(mask.sum()) * per_k if m in hit else float("nan")

    def extreme(s: pd.Series, fn: str) -> float:
        s = s.dropna()
        return float(getattr(s, fn)()) if len(s) else float("nan")

    return {
        "ssm_conflicts": int(any_hit.sum()),
        "ssm_conflicts_with_cav": int((any_hit & cz["with_cav"].to_numpy()).sum()),
        "ssm_conflicts_outside_cz": int((~c["in_cz"]).sum()),
        "ssm_ttc_per_1000_veh": rate(hit.get("ttc"), "ttc"),
        "ssm_ttc_1_5_per_1000_veh": rate(cz["ttc_s"] < TTC_SERIOUS_S, "ttc"),
        "ssm_drac_per_1000_veh": rate(hit.get("drac"), "drac"),
        "ssm_pet_per_1000_veh": rate(hit.get("pet"), "pet"),
        "ssm_min_ttc_s": extreme(cz["ttc_s"], "min"),
        "ssm_max_drac_mps2": extreme(cz["drac_mps2"], "max"),
        "ssm_min_pet_s": extreme(cz["pet_s"], "min"),
    }
