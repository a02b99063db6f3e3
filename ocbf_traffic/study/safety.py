"""SUMO's surrogate safety measures against the barrier functions' margins, per vehicle.

The two speak of the same vehicles in different terms. A CZ vehicle is *SSM-flagged* when
it is the ego or the foe of a conflict in the CZ beyond a threshold in force
(:mod:`ocbf_traffic.cosim.conflicts`), and *margin-flagged* when one of its recorded
margins went below ``-tol`` (the margins' own tolerance, 0.05 m): the rear-end one for
conflicts of SUMO's following types, the lateral one at the conflict point for its merging
and crossing types. :func:`agreement` counts, per run, the vehicles each flags and the
vehicles both flag, so a table says where the two disagree.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from ocbf_traffic.cosim.conflicts import beyond
from ocbf_traffic.study.results import read_run

#: SUMO's encounter types by the margin that speaks of the same situation.
KINDS = {"rear_end": ("FOLLOWING",), "lateral": ("MERGING", "CROSSING")}
#: The margin column of vehicles.parquet for each kind.
MARGIN = {"rear_end": "min_rear_end_margin_m", "lateral": "lateral_margin_at_cp_m"}


def flagged(run: str | Path, tol: float = 0.05) -> pd.DataFrame:
    """Per CZ vehicle of a run with the SSM device: for each kind (``rear_end``,
    ``lateral``), ``ssm_<kind>`` (in a CZ conflict of that kind beyond a threshold in force)
    and ``margin_<kind>`` (its margin below ``-tol``)."""
    res = read_run(run)
    if "ssm_conflicts" not in res.summary:
        raise ValueError(f"{str(run)!r} was run without the SSM device (ssm.enabled)")
    c = res.conflicts
    c = c[c["in_cz"] & beyond(c, res.scenario().ssm)]
    types = c[["ttc_type", "drac_type", "pet_type"]].astype("string").fillna("")
    veh = res.vehicles[["veh_id", "vehicle_class"]].copy()
    for kind, prefixes in KINDS.items():
        of_kind = np.zeros(len(c), dtype=bool)
        for col in types:
            of_kind |= types[col].str.startswith(prefixes).to_numpy(dtype=bool)
        ids = set(c.loc[of_kind, "ego"]) | set(c.loc[of_kind, "foe"])
        veh[f"ssm_{kind}"] = res.vehicles["veh_id"].isin(ids).to_numpy()
        veh[f"margin_{kind}"] = (res.vehicles[MARGIN[kind]] < -tol).to_numpy()
    return veh


def agreement(runs: Iterable[str | Path], tol: float = 0.05) -> pd.DataFrame:
    """One row per run and kind: ``vehicles`` in the CZ, ``ssm`` (SSM-flagged),
    ``margin`` (margin-flagged), ``both``, ``ssm_only`` and ``margin_only``."""
    rows = []
    for run in runs:
        f = flagged(run, tol)
        for kind in KINDS:
            s, m = f[f"ssm_{kind}"], f[f"margin_{kind}"]
            rows.append({"run": str(run), "kind": kind, "vehicles": len(f),
                         "ssm": int(s.sum()), "margin": int(m.sum()), "both": int((s & m).sum()),
                         "ssm_only": int((s & ~m).sum()), "margin_only": int((m & ~s).sum())})
    return pd.DataFrame(rows)
