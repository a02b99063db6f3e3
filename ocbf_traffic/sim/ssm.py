"""SUMO's surrogate safety measures device (SSM): its options and its output read back.

:class:`SSMDevice` is what :class:`ocbf_traffic.sim.session.SumoSession` adds to SUMO's
command line to equip every vehicle; :func:`read_ssm` parses the file SUMO wrote (after
SUMO closed it) into one row per conflict, in SUMO's terms (the ego's view: both vehicles
of a pair carry a device, so a pair's encounter is written twice, once by each).

The extremal values' elements (``minTTC``, ``maxDRAC``, ``PET``) carry a time, an
encounter type and SUMO's conflict point (crossing and merging: where the follower enters
the conflict area; following: the leader's back), not a lane: where the ego was then is
in the run's own records (``steps.parquet``). The device writes no trajectories: they
cost as much again as the device itself (docs/performance.md).
"""

from __future__ import annotations

import gzip
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

#: SUMO's encounter types (MSDevice_SSM::EncounterType, SUMO 1.28), code -> name.
ENCOUNTER_TYPES = {
    0: "NOCONFLICT_AHEAD", 1: "FOLLOWING", 2: "FOLLOWING_FOLLOWER", 3: "FOLLOWING_LEADER",
    4: "ON_ADJACENT_LANES", 5: "MERGING", 6: "MERGING_LEADER", 7: "MERGING_FOLLOWER",
    8: "MERGING_ADJACENT", 9: "CROSSING", 10: "CROSSING_LEADER", 11: "CROSSING_FOLLOWER",
    12: "EGO_ENTERED_CONFLICT_AREA", 13: "FOE_ENTERED_CONFLICT_AREA",
    14: "EGO_LEFT_CONFLICT_AREA", 15: "FOE_LEFT_CONFLICT_AREA",
    16: "BOTH_ENTERED_CONFLICT_AREA", 17: "BOTH_LEFT_CONFLICT_AREA", 18: "FOLLOWING_PASSED",
    19: "MERGING_PASSED", 20: "ONCOMING", 111: "COLLISION",
}

#: The measures read: SUMO's element and the column prefix of each.
ELEMENTS = {"TTC": ("minTTC", "ttc"), "DRAC": ("maxDRAC", "drac"), "PET": ("PET", "pet")}
#: The unit suffix of each measure's value column.
VALUE_UNIT = {"ttc": "s", "drac": "mps2", "pet": "s"}

#: The columns of :func:`read_ssm`, in order (``point``: SUMO's conflict point).
COLUMNS = ["ego", "foe", "begin_s", "end_s"] + [
    f"{p}_{c}" for p in ("ttc", "drac", "pet") for c in (
        VALUE_UNIT[p], "time_s", "type", "point_x_m", "point_y_m")]


@dataclass(frozen=True)
class SSMDevice:
    """The SSM device on every vehicle: the measures, their thresholds (same order), the
    detection range (m) and the output file (``.gz``: SUMO compresses it)."""

    file: Path
    measures: Sequence[str] = ("TTC", "DRAC", "PET")
    thresholds: Sequence[float] = (3.0, 3.0, 2.0)
    range_m: float = 50.0

    def args(self) -> list[str]:
        """SUMO's options for it."""
        return ["--device.ssm.probability", "1",
                "--device.ssm.measures", " ".join(self.measures),
                "--device.ssm.thresholds", " ".join(f"{t:g}" for t in self.thresholds),
                "--device.ssm.range", f"{self.range_m:g}",
                "--device.ssm.trajectories", "false",
                "--device.ssm.file", str(self.file)]


def _number(text: str | None) -> float:
    return math.nan if text in (None, "", "NA") else float(text)


def read_ssm(path: Path) -> pd.DataFrame:
    """One row per ``<conflict>`` of SUMO's SSM output (``ego``, ``foe``, ``begin_s``,
    ``end_s``, and per measure ``ttc``/``drac``/``pet``: its value, time, encounter type
    code and conflict point ``point_x_m``, ``point_y_m``); NaN (type -1) where SUMO wrote
    NA or nothing (a measure not computed). Raises ``xml.etree.ElementTree.ParseError`` on
    a truncated file."""
    opener = gzip.open if str(path).endswith(".gz") else open
    rows = []
    with opener(path, "rb") as fh:
        for _, el in ET.iterparse(fh, events=("end",)):
            if el.tag != "conflict":
                continue
            row: dict[str, object] = {"ego": el.get("ego"), "foe": el.get("foe"),
                                      "begin_s": _number(el.get("begin")),
                                      "end_s": _number(el.get("end"))}
            for tag, p in ELEMENTS.values():
                m = el.find(tag)
                get = (m.get if m is not None else {}.get)
                xy = get("position")
                x, y = (map(float, xy.split(",")[:2]) if xy not in (None, "", "NA")
                        else (math.nan, math.nan))
                code = get("type")
                row |= {f"{p}_{VALUE_UNIT[p]}": _number(get("value")),
                        f"{p}_time_s": _number(get("time")),
                        f"{p}_type": -1 if code in (None, "", "NA") else int(code),
                        f"{p}_point_x_m": x, f"{p}_point_y_m": y}
            rows.append(row)
            el.clear()
    return pd.DataFrame(rows, columns=COLUMNS)
